//! The run on ROS 2: each command published as `geometry_msgs/TwistStamped` (MoveIt Servo's
//! input), each record as `std_msgs/String` on `~/record`, and the controller switched from
//! outside by `std_srvs/SetBool` on `~/set_enabled` and `std_srvs/Trigger` on `~/restart`.
//! The node and its endpoints are `io::ros2`'s; this module decides what goes out when.
//!
//! The twist: `command_in` (the run's `--command-frame`), stamped with the time it is
//! issued (MoveIt Servo's `incoming_command_timeout` is measured from `header.stamp`, so a
//! stamp of the frame's capture would make every command look older than it is), zero when
//! the tag is lost past the hold, when paused, and once at the end.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Publisher, QosProfile, WriteError};

use crate::io::ros2::msg::{
    Header, SetBoolRequest, StringMsg, SuccessResponse, Time, TriggerRequest, Twist, TwistStamped, Vector3,
};
use crate::io::ros2::{command_qos, Ros2Error, Ros2Node};
use crate::run::pipeline::{CommandSink, Remote, SinkError};
use crate::run::step::FrameRecord;

/// Commands and records out, services in; the node lives as long as this does.
pub struct Ros2Outputs {
    twist: Publisher<TwistStamped>,
    record: Publisher<StringMsg>,
    frame_id: String,
    /// Twists a slow reader's full window refused (reliable, keep-last 10): counted, said at
    /// the end; a reader that takes nothing for that long is MoveIt Servo halted anyway.
    refused: u64,
    published: u64,
    services_stop: Arc<AtomicBool>,
    services: Option<std::thread::JoinHandle<()>>,
    twist_topic: String,
    node: Ros2Node,
}

/// What to publish where.
#[derive(Clone, Debug)]
pub struct Ros2OutputSettings {
    /// The twist topic (MoveIt Servo's default `/servo_node/delta_twist_cmds`).
    pub twist_topic: String,
    /// `header.frame_id` of each twist: the frame the command's axes are.
    pub frame_id: String,
}

impl Ros2Outputs {
    /// The publishers and the services on `node`; `remote` is what the services switch.
    pub fn open(mut node: Ros2Node, settings: &Ros2OutputSettings, remote: Arc<Remote>) -> Result<Self, Ros2Error> {
        let twist = node.publisher::<TwistStamped>(&settings.twist_topic, command_qos())?;
        let record_qos = QosProfile::publisher_default()
            .reliability_reliable(WhenFull::Fail)
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: 10 });
        let record = node.publisher::<StringMsg>(&node.settings.private("record"), record_qos)?;
        let set_enabled = node.server::<SetBoolRequest, SuccessResponse>(
            &node.settings.private("set_enabled"),
            ("std_srvs", "SetBool"),
        )?;
        let restart =
            node.server::<TriggerRequest, SuccessResponse>(&node.settings.private("restart"), ("std_srvs", "Trigger"))?;
        let services_stop = Arc::new(AtomicBool::new(false));
        let stop = services_stop.clone();
        let services = std::thread::Builder::new()
            .name("vservo-ros2-srv".into())
            .spawn(move || serve(set_enabled, restart, remote, stop))
            .map_err(|e| Ros2Error::Dds { what: "start the services' thread".into(), why: e.to_string() })?;
        Ok(Self {
            twist,
            record,
            frame_id: settings.frame_id.clone(),
            refused: 0,
            published: 0,
            services_stop,
            services: Some(services),
            twist_topic: settings.twist_topic.clone(),
            node,
        })
    }

    /// Waits at most `limit` for a subscriber of the twists (e.g. before the first frame of
    /// a test); whether one is there.
    pub fn wait_for_subscriber(&self, limit: Duration) -> bool {
        let until = std::time::Instant::now() + limit;
        while self.node.subscribers_of(&self.twist) == 0 {
            if std::time::Instant::now() > until {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        true
    }

    fn publish_twist(&mut self, v: [f64; 3], w: [f64; 3]) -> Result<(), SinkError> {
        let msg = TwistStamped {
            header: Header { stamp: Time::now(), frame_id: self.frame_id.clone() },
            twist: Twist {
                linear: Vector3 { x: v[0], y: v[1], z: v[2] },
                angular: Vector3 { x: w[0], y: w[1], z: w[2] },
            },
        };
        match self.twist.publish(msg) {
            Ok(()) => {
                self.published += 1;
                Ok(())
            }
            Err(WriteError::WouldBlock { .. }) => {
                self.refused += 1;
                Ok(())
            }
            Err(e) => Err(SinkError(format!("ROS 2 twist on {}: {e}", self.twist_topic))),
        }
    }
}

impl CommandSink for Ros2Outputs {
    fn command(&mut self, record: &FrameRecord) -> Result<(), SinkError> {
        let (v, w) = match &record.command_in {
            Some(c) => (c.v, c.omega),
            None => (record.v, record.omega),
        };
        self.publish_twist(v.into(), w.into())?;
        // The record after the twist: the command is not kept waiting for its JSON.
        if let Ok(data) = serde_json::to_string(record) {
            let _ = self.record.publish(StringMsg { data });
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<(), SinkError> {
        self.services_stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.services.take() {
            let _ = h.join();
        }
        let zero = self.publish_twist([0.0; 3], [0.0; 3]);
        // Reliable delivery of the last twists takes a moment; the process may exit next.
        std::thread::sleep(Duration::from_millis(100));
        zero?;
        if self.refused > 0 {
            return Err(SinkError(format!(
                "ROS 2: {} of {} twists on {} not sent (the subscriber's window was full: it took nothing for 10 commands)",
                self.refused,
                self.refused + self.published,
                self.twist_topic
            )));
        }
        Ok(())
    }
}

/// Answers `set_enabled` and `restart` until `stop`.
fn serve(
    mut set_enabled: ros2_client::Server<SetBoolRequest, SuccessResponse>,
    mut restart: ros2_client::Server<TriggerRequest, SuccessResponse>,
    remote: Arc<Remote>,
    stop: Arc<AtomicBool>,
) {
    let Ok(mut poll) = Poll::new() else { return };
    let _ = poll.registry().register(&mut set_enabled, Token(0), Interest::READABLE);
    let _ = poll.registry().register(&mut restart, Token(1), Interest::READABLE);
    let mut events = Events::with_capacity(8);
    while !stop.load(Ordering::SeqCst) {
        let _ = poll.poll(&mut events, Some(Duration::from_millis(50)));
        while let Ok(Some((id, req))) = set_enabled.receive_request() {
            remote.disabled.store(!req.data, Ordering::SeqCst);
            let message = if req.data {
                "enabled: tracking resumes at the next frame".to_string()
            } else {
                "disabled: zero twists, estimates and the plan's clock held".to_string()
            };
            eprintln!("vsrun: ROS 2 set_enabled {}: {message}", req.data);
            let _ = set_enabled.send_response(id, SuccessResponse { success: true, message });
        }
        while let Ok(Some((id, _))) = restart.receive_request() {
            remote.restart.store(true, Ordering::SeqCst);
            let message = "restarting: the plan from t = 0, estimates reset, at the next frame".to_string();
            eprintln!("vsrun: ROS 2 restart: {message}");
            let _ = restart.send_response(id, SuccessResponse { success: true, message });
        }
    }
}
