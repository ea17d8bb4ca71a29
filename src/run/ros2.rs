//! The run on ROS 2: each command published as `geometry_msgs/TwistStamped` (MoveIt Servo's
//! input), each record as `std_msgs/String` on `~/record`, and the controller switched from
//! outside by `std_srvs/SetBool` on `~/set_enabled` and `std_srvs/Trigger` on `~/restart`.
//! The node and its endpoints are `io::ros2`'s; this module decides what goes out when.
//!
//! The twist: `command_in` (the run's `--command-frame`), stamped with the time it is
//! issued (MoveIt Servo's `incoming_command_timeout` is measured from `header.stamp`, so a
//! stamp of the frame's capture would make every command look older than it is), zero when
//! the tag is lost past the hold, when paused, and once at the end.
//!
//! MoveIt Servo ([`ServoLink`]): at the start its command type is set to TWIST (Jazzy and
//! later) or it is started (Humble), said in one line; `set_enabled false` pauses it too; each
//! change of its status code is said with MoveIt's name, and while it reports a halt the run
//! holds its estimates and the plan's clock as when disabled, resuming when the halt clears.
//! The mount from TF ([`MountFromTf`]): the transforms the command frame needs, between the
//! images' frame and the robot's base or tool frame, read from `/tf_static` and `/tf`; until
//! they are there the run holds the same way.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Publisher, QosProfile, Subscription, WriteError};

use crate::core::control::Configuration;
use crate::core::robot::Mounting;
use crate::io::notice::Notices;
use crate::io::ros2::msg::{
    Header, SetBoolRequest, StringMsg, SuccessResponse, TfMessage, Time, TriggerRequest, Twist, TwistStamped, Vector3,
};
use crate::io::ros2::servo::ServoClient;
use crate::io::ros2::tf::TfTree;
use crate::io::ros2::{command_qos, Ros2Error, Ros2Node};
use crate::run::pipeline::{CommandSink, Held, Remote, SinkError};
use crate::run::record::FrameRecord;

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
    servo: Option<ServoLink>,
    tf: Option<MountFromTf>,
    node: Ros2Node,
}

/// What to publish where.
#[derive(Clone, Debug)]
pub struct Ros2OutputSettings {
    /// The twist topic (MoveIt Servo's default `/servo_node/delta_twist_cmds`).
    pub twist_topic: String,
    /// `header.frame_id` of each twist: the frame the command's axes are.
    pub frame_id: String,
    /// MoveIt Servo's node to start, pause and listen to (None: none).
    pub servo: Option<String>,
    /// What the command frame needs from TF (None: nothing).
    pub tf: Option<TfNeeds>,
    /// How long Servo's services and the transforms may take to appear before their absence
    /// is said.
    pub discovery_wait: Duration,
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
        let servo = match &settings.servo {
            Some(n) => {
                let notices = node.notices.clone();
                Some(ServoLink::start(
                    ServoClient::open(&mut node, n)?,
                    remote.clone(),
                    settings.discovery_wait,
                    notices,
                )?)
            }
            None => None,
        };
        let tf = match &settings.tf {
            Some(needs) => Some(MountFromTf::start(&mut node, needs.clone(), remote.clone(), settings.discovery_wait)?),
            None => None,
        };
        let stop = services_stop.clone();
        let pauses = servo.as_ref().map(|s| s.pauses.clone());
        let notices = node.notices.clone();
        let services = std::thread::Builder::new()
            .name("vservo-ros2-srv".into())
            .spawn(move || serve(set_enabled, restart, remote, pauses, stop, notices))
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
            servo,
            tf,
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
            Err(e) => Err(SinkError::Refused {
                transport: "ROS 2 twist",
                topic: self.twist_topic.clone(),
                why: e.to_string(),
            }),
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
        if let Some(s) = self.servo.take() {
            s.finish();
        }
        if let Some(t) = self.tf.take() {
            t.finish();
        }
        let zero = self.publish_twist([0.0; 3], [0.0; 3]);
        // Reliable delivery of the last twists takes a moment; the process may exit next.
        std::thread::sleep(Duration::from_millis(100));
        zero?;
        if self.refused > 0 {
            return Err(SinkError::Dropped {
                transport: "ROS 2",
                topic: self.twist_topic.clone(),
                dropped: self.refused,
                total: self.refused + self.published,
            });
        }
        Ok(())
    }
}

/// Answers `set_enabled` and `restart` until `stop`.
fn serve(
    mut set_enabled: ros2_client::Server<SetBoolRequest, SuccessResponse>,
    mut restart: ros2_client::Server<TriggerRequest, SuccessResponse>,
    remote: Arc<Remote>,
    servo_pauses: Option<mpsc::Sender<bool>>,
    stop: Arc<AtomicBool>,
    notices: Notices,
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
            notices.info(format!("ROS 2 set_enabled {}: {message}", req.data));
            let _ = set_enabled.send_response(id, SuccessResponse { success: true, message });
            // MoveIt Servo paused too, where it can be (its thread calls it: a service call
            // waits for its answer).
            if let Some(p) = &servo_pauses {
                let _ = p.send(!req.data);
            }
        }
        while let Ok(Some((id, _))) = restart.receive_request() {
            remote.restart.store(true, Ordering::SeqCst);
            let message = "restarting: the plan from t = 0, estimates reset, at the next frame".to_string();
            notices.info(format!("ROS 2 restart: {message}"));
            let _ = restart.send_response(id, SuccessResponse { success: true, message });
        }
    }
}

/// How long a pause of Servo may take to be answered.
const PAUSE_WAIT: Duration = Duration::from_secs(2);

/// MoveIt Servo from vservo's side, on its own thread: the start handshake, the pauses that
/// `set_enabled` asks for, and the status, which holds the run while Servo reports a halt.
pub struct ServoLink {
    /// true: pause Servo; false: resume it.
    pauses: mpsc::Sender<bool>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ServoLink {
    pub fn start(
        client: ServoClient,
        remote: Arc<Remote>,
        wait: Duration,
        notices: Notices,
    ) -> Result<Self, Ros2Error> {
        let (pauses, requests) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("vservo-ros2-servo".into())
            .spawn(move || servo_thread(client, remote, wait, requests, flag, notices))
            .map_err(|e| Ros2Error::Dds { what: "start MoveIt Servo's thread".into(), why: e.to_string() })?;
        Ok(Self { pauses, stop, thread: Some(thread) })
    }

    fn finish(mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The line a change of Servo's status code gets, and the hold it means (None: none).
pub fn status_change(
    generation: crate::io::ros2::servo::Generation,
    code: i8,
    message: &str,
    was_halted: bool,
) -> (String, Option<Held>) {
    let name = generation.code_name(code);
    let words = if message.is_empty() { String::new() } else { format!(": {message:?}") };
    if generation.is_halt(code) {
        let line = format!(
            "MoveIt Servo status {name} ({code}){words}: the arm is halted; vservo holds its estimates and the plan's clock (zero twists) until it clears"
        );
        (line, Some(Held::ServoHalt(format!("{name}{words}"))))
    } else if was_halted {
        (format!("MoveIt Servo status {name} ({code}){words}: the halt cleared; tracking resumes"), None)
    } else {
        (format!("MoveIt Servo status {name} ({code}){words}"), None)
    }
}

fn servo_thread(
    client: ServoClient,
    remote: Arc<Remote>,
    wait: Duration,
    pauses: mpsc::Receiver<bool>,
    stop: Arc<AtomicBool>,
    notices: Notices,
) {
    match client.start(wait, &stop) {
        Ok(line) => notices.info(format!("MoveIt Servo {line}")),
        Err(_) if stop.load(Ordering::SeqCst) => {
            notices.warn(format!("MoveIt Servo {}: not reached before the run ended", client.start_service()))
        }
        Err(line) => notices.warn(format!("MoveIt Servo {line}")),
    }
    let mut code: Option<i8> = None;
    let mut no_pause_said = false;
    while !stop.load(Ordering::SeqCst) {
        if let Some((c, message)) = client.status() {
            if code != Some(c) {
                let was_halted = code.is_some_and(|p| client.generation.is_halt(p));
                let (line, hold) = status_change(client.generation, c, &message, was_halted);
                notices.info(line);
                let mut h = remote.hold.lock().unwrap_or_else(|e| e.into_inner());
                match hold {
                    Some(held) => *h = Some(held),
                    // Cleared: only a hold of Servo's own (the mount's stays).
                    None if matches!(*h, Some(Held::ServoHalt(_))) => *h = None,
                    None => {}
                }
                code = Some(c);
            }
        }
        while let Ok(paused) = pauses.try_recv() {
            match client.pause(paused, PAUSE_WAIT, &stop) {
                Some(Ok(line)) => notices.info(format!("MoveIt Servo {line}")),
                Some(Err(line)) => notices.warn(format!("MoveIt Servo {line}")),
                None if !no_pause_said => {
                    no_pause_said = true;
                    notices.info(format!(
                        "MoveIt Servo {}: no pause_servo service; Servo is not paused (vservo's twists are zero meanwhile)",
                        client.node
                    ));
                }
                None => {}
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// What the command frame needs from TF: which transforms, between which frames.
#[derive(Clone, Debug, PartialEq)]
pub struct TfNeeds {
    pub configuration: Configuration,
    /// The robot's base frame (`--ros2-base-frame`).
    pub base_frame: String,
    /// The tool frame (`--ros2-tool-frame`).
    pub tool_frame: String,
    /// The mounting the flags gave (what TF does not replace).
    pub given: Mounting,
    /// base ← camera: the fixed camera's extrinsics, or (in hand) the camera's pose in the
    /// base as the arm moves.
    pub base_from_camera: bool,
    /// tool ← camera: the hand–eye transform.
    pub tool_from_camera: bool,
}

impl TfNeeds {
    /// The transforms named as `target ← source` (for what is said).
    pub fn names(&self, camera: &str) -> Vec<String> {
        let mut v = Vec::new();
        if self.base_from_camera {
            v.push(format!("{} ← {camera}", self.base_frame));
        }
        if self.tool_from_camera {
            v.push(format!("{} ← {camera}", self.tool_frame));
        }
        v
    }

    /// The mounting from the tree, when every needed transform is there; and whether they
    /// are all static.
    pub fn resolve(&self, tree: &TfTree, camera: &str) -> Option<(Mounting, bool)> {
        let mut m = self.given;
        let mut all_static = true;
        if self.base_from_camera {
            let f = tree.lookup(&self.base_frame, camera)?;
            m.base_from_camera = Some(f.target_from_source);
            all_static &= f.is_static;
        }
        if self.tool_from_camera {
            let f = tree.lookup(&self.tool_frame, camera)?;
            m.tool_from_camera = Some(f.target_from_source);
            all_static &= f.is_static;
        }
        Some((m, all_static))
    }
}

/// A transform as said: translation (m) and rotation vector (rad).
fn transform_text(iso: &nalgebra::Isometry3<f64>) -> String {
    let (t, r) = (iso.translation.vector, iso.rotation.scaled_axis());
    format!("t ({:.4}, {:.4}, {:.4}) m, r ({:.4}, {:.4}, {:.4}) rad", t.x, t.y, t.z, r.x, r.y, r.z)
}

/// The mount from TF, on its own thread: `/tf_static` (reliable, transient local: what was
/// published before vservo started comes too) and `/tf` (reliable, volatile) into a tree; the
/// transforms [`TfNeeds`] names between the images' frame and the robot's frames, handed to
/// the run as they change (a camera in hand follows the tool as the arm moves). Until they are
/// all there the run holds, and past the discovery wait that is said.
pub struct MountFromTf {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

fn tf_static_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 100 })
}

fn tf_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 100 })
}

impl MountFromTf {
    pub fn start(node: &mut Ros2Node, needs: TfNeeds, remote: Arc<Remote>, wait: Duration) -> Result<Self, Ros2Error> {
        let statics = node.subscription::<TfMessage>("/tf_static", tf_static_qos())?;
        let dynamic = node.subscription::<TfMessage>("/tf", tf_qos())?;
        let camera = node.camera_frame.clone();
        let notices = node.notices.clone();
        // Held from the first frame until the transforms are there.
        remote.set_hold(Some(Held::AwaitingMount(needs.names("the images' frame").join(", "))));
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("vservo-ros2-tf".into())
            .spawn(move || tf_thread(statics, dynamic, camera, needs, remote, wait, flag, notices))
            .map_err(|e| Ros2Error::Dds { what: "start the TF thread".into(), why: e.to_string() })?;
        Ok(Self { stop, thread: Some(thread) })
    }

    fn finish(mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn tf_thread(
    mut statics: Subscription<TfMessage>,
    mut dynamic: Subscription<TfMessage>,
    camera: Arc<Mutex<Option<String>>>,
    needs: TfNeeds,
    remote: Arc<Remote>,
    wait: Duration,
    stop: Arc<AtomicBool>,
    notices: Notices,
) {
    let Ok(mut poll) = Poll::new() else { return };
    let _ = poll.registry().register(&mut statics, Token(0), Interest::READABLE);
    let _ = poll.registry().register(&mut dynamic, Token(1), Interest::READABLE);
    let mut events = Events::with_capacity(8);
    let mut tree = TfTree::default();
    let started = Instant::now();
    let (mut found_said, mut absent_said) = (false, false);
    let mut last: Option<Mounting> = None;
    while !stop.load(Ordering::SeqCst) {
        let _ = poll.poll(&mut events, Some(Duration::from_millis(20)));
        let mut changed = false;
        while let Ok(Some((m, _))) = statics.take() {
            changed |= tree.insert(&m.transforms, true) > 0;
        }
        while let Ok(Some((m, _))) = dynamic.take() {
            changed |= tree.insert(&m.transforms, false) > 0;
        }
        let cam = camera.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let resolved = cam.as_deref().and_then(|c| needs.resolve(&tree, c).map(|r| (c.to_string(), r)));
        match resolved {
            Some((c, (m, all_static))) => {
                if last != Some(m) || changed {
                    *remote.mounting.lock().unwrap_or_else(|e| e.into_inner()) = Some(m);
                    last = Some(m);
                }
                {
                    let mut h = remote.hold.lock().unwrap_or_else(|e| e.into_inner());
                    if matches!(*h, Some(Held::AwaitingMount(_))) {
                        *h = None;
                    }
                }
                if !found_said {
                    found_said = true;
                    let mut parts = Vec::new();
                    if needs.base_from_camera {
                        parts.push(format!(
                            "{} ← {c}: {}",
                            needs.base_frame,
                            transform_text(&m.base_from_camera.unwrap_or_else(nalgebra::Isometry3::identity))
                        ));
                    }
                    if needs.tool_from_camera {
                        parts.push(format!(
                            "{} ← {c}: {}",
                            needs.tool_frame,
                            transform_text(&m.tool_from_camera.unwrap_or_else(nalgebra::Isometry3::identity))
                        ));
                    }
                    let how = if all_static { "from /tf_static" } else { "from /tf, followed as the robot moves" };
                    notices.info(format!("mount from TF ({how}): {}", parts.join("; ")));
                }
            }
            None => {
                if !found_said {
                    let mut h = remote.hold.lock().unwrap_or_else(|e| e.into_inner());
                    if h.is_none() {
                        let what = needs.names(cam.as_deref().unwrap_or("the images' frame")).join(", ");
                        *h = Some(Held::AwaitingMount(what));
                    }
                }
                if !absent_said && started.elapsed() >= wait {
                    absent_said = true;
                    let what = match cam.as_deref() {
                        Some(c) => needs.names(c).join(" and "),
                        None => format!(
                            "{} (no image has named its frame in header.frame_id yet)",
                            needs.names("the images' frame").join(" and ")
                        ),
                    };
                    let flags = if needs.tool_from_camera { "--tool-from-camera" } else { "--base-from-camera" };
                    notices.warn(format!(
                        "mount from TF: no transform {what} on /tf_static or /tf within {:.1} s (--ros2-wait): \
                         twists are zero until it comes (or give {flags} by hand)",
                        wait.as_secs_f64()
                    ));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::ros2::msg::{Header, Transform, TransformStamped};
    use crate::io::ros2::servo::Generation;

    #[test]
    fn a_halt_holds_and_its_clearing_resumes_a_deceleration_does_not_hold() {
        let (line, hold) = status_change(Generation::Jazzy, 6, "Close to a joint bound", false);
        assert!(line.contains("JOINT_BOUND (6)") && line.contains("holds"), "{line}");
        assert_eq!(hold, Some(Held::ServoHalt("JOINT_BOUND: \"Close to a joint bound\"".into())));
        let (line, hold) = status_change(Generation::Jazzy, 0, "", true);
        assert!(line.contains("NO_WARNING (0)") && line.contains("cleared"), "{line}");
        assert_eq!(hold, None);
        let (line, hold) = status_change(Generation::Humble, 3, "", false);
        assert!(line.contains("DECELERATE_FOR_COLLISION (3)") && !line.contains("cleared"), "{line}");
        assert_eq!(hold, None);
    }

    #[test]
    fn the_needs_resolve_from_the_tree_keeping_what_the_flags_gave() {
        let iso = |x: f64| nalgebra::Isometry3::translation(x, 0.0, 0.0);
        let edge = |p: &str, c: &str, x: f64| TransformStamped {
            header: Header { frame_id: p.into(), ..Default::default() },
            child_frame_id: c.into(),
            transform: Transform::from_isometry(&iso(x)),
        };
        let given = Mounting { tool_from_camera: Some(iso(9.0)), ..Default::default() };
        let needs = TfNeeds {
            configuration: Configuration::CameraInHand,
            base_frame: "base_link".into(),
            tool_frame: "tool0".into(),
            given,
            base_from_camera: true,
            tool_from_camera: false,
        };
        let mut tree = TfTree::default();
        assert!(needs.resolve(&tree, "cam").is_none());
        tree.insert(&[edge("tool0", "cam", 0.1)], true);
        tree.insert(&[edge("base_link", "tool0", 0.5)], false);
        let (m, all_static) = needs.resolve(&tree, "cam").unwrap();
        assert!(!all_static);
        assert!((m.base_from_camera.unwrap().translation.vector.x - 0.6).abs() < 1e-12);
        assert_eq!(m.tool_from_camera, given.tool_from_camera, "the flag's hand–eye transform kept");
        assert_eq!(needs.names("cam"), vec!["base_link ← cam".to_string()]);
    }
}
