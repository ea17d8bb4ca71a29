//! MoveIt Servo's ROS interface, both generations, as vservo uses it: the start handshake, the
//! pause, and the status.
//!
//! - **Jazzy and later** (moveit_servo's `servo_node.hpp`): Servo ignores every command until
//!   its command type is set: `~/switch_command_type` (`moveit_msgs/srv/ServoCommandType`:
//!   `int8 command_type` JOINT_JOG 0, TWIST 1, POSE 2 → `bool success`); `~/pause_servo`
//!   (`std_srvs/srv/SetBool`, true pauses); `~/status` (`moveit_msgs/msg/ServoStatus`:
//!   `int8 code`, `string message`) with the codes of `moveit_servo::StatusCode` in
//!   `utils/datatypes.hpp`.
//! - **Humble** (`servo_node.h`, `status_codes.h`): `~/start_servo`, `~/pause_servo` and
//!   `~/unpause_servo` (`std_srvs/srv/Trigger`); `~/status` (`std_msgs/msg/Int8`) with that
//!   generation's codes (collision and joint bound numbered differently).
//!
//! A call waits for the server to be discovered (a reader of `rq/<service>Request`, a writer
//! of `rr/<service>Reply`), sends the request and waits a second for the answer, sending it
//! again while none comes (a request written before the server's reader matched is lost:
//! both sides are volatile); the requests vservo sends are idempotent.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ros2_client::dds::rustdds::DomainParticipant;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Client, QosProfile, Subscription};

use super::msg::{
    Int8Msg, ServoCommandTypeRequest, ServoCommandTypeResponse, ServoStatus, SetBoolRequest, SuccessResponse,
    TriggerRequest,
};
use super::{service_offered, Distro, Ros2Error, Ros2Node};

/// Which generation of Servo's interface.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Generation {
    /// Humble's: `start_servo`, Trigger pause/unpause, an Int8 status.
    Humble,
    /// Jazzy's and later: `switch_command_type`, SetBool pause, ServoStatus.
    Jazzy,
}

impl Generation {
    pub fn of(distro: Distro) -> Self {
        match distro {
            Distro::Humble => Generation::Humble,
            Distro::Jazzy | Distro::Kilted => Generation::Jazzy,
        }
    }

    /// MoveIt's name for a status code of this generation.
    pub fn code_name(self, code: i8) -> &'static str {
        match (self, code) {
            (_, -1) => "INVALID",
            (_, 0) => "NO_WARNING",
            (_, 1) => "DECELERATE_FOR_APPROACHING_SINGULARITY",
            (_, 2) => "HALT_FOR_SINGULARITY",
            (Generation::Jazzy, 3) => "DECELERATE_FOR_LEAVING_SINGULARITY",
            (Generation::Jazzy, 4) => "DECELERATE_FOR_COLLISION",
            (Generation::Jazzy, 5) => "HALT_FOR_COLLISION",
            (Generation::Jazzy, 6) => "JOINT_BOUND",
            (Generation::Jazzy, 7) => "POSE_ACHIEVED",
            (Generation::Humble, 3) => "DECELERATE_FOR_COLLISION",
            (Generation::Humble, 4) => "HALT_FOR_COLLISION",
            (Generation::Humble, 5) => "JOINT_BOUND",
            (Generation::Humble, 6) => "DECELERATE_FOR_LEAVING_SINGULARITY",
            _ => "UNKNOWN",
        }
    }

    /// Whether a code means Servo stopped the arm (a singularity, a collision, a joint bound):
    /// the arm does not follow the twists while it lasts.
    pub fn is_halt(self, code: i8) -> bool {
        matches!(self.code_name(code), "HALT_FOR_SINGULARITY" | "HALT_FOR_COLLISION" | "JOINT_BOUND")
    }
}

/// How a call went.
#[derive(Debug)]
pub enum Call<R> {
    /// The server answered.
    Answer(R),
    /// No server of the service was discovered in time.
    Absent,
    /// A server was there but did not answer in time.
    NoAnswer,
}

fn call<Req, Resp>(
    participant: &DomainParticipant,
    service: &str,
    client: &Client<Req, Resp>,
    request: Req,
    wait: Duration,
    stop: &AtomicBool,
) -> Call<Resp>
where
    Req: ros2_client::Message + Clone + 'static,
    Resp: ros2_client::Message + 'static,
{
    let deadline = Instant::now() + wait;
    let mut seen = false;
    while Instant::now() < deadline && !stop.load(Ordering::SeqCst) {
        if !service_offered(participant, service) {
            std::thread::sleep(Duration::from_millis(50));
            continue;
        }
        seen = true;
        let Ok(id) = client.send_request(request.clone()) else {
            std::thread::sleep(Duration::from_millis(50));
            continue;
        };
        let answer_by = (Instant::now() + Duration::from_secs(1)).min(deadline.max(Instant::now()));
        while Instant::now() < answer_by {
            match client.receive_response() {
                Ok(Some((rid, resp))) if rid == id => return Call::Answer(resp),
                Ok(Some(_)) => {}
                _ => std::thread::sleep(Duration::from_millis(10)),
            }
        }
    }
    if seen {
        Call::NoAnswer
    } else {
        Call::Absent
    }
}

enum Start {
    SwitchCommandType(Client<ServoCommandTypeRequest, ServoCommandTypeResponse>),
    StartServo(Client<TriggerRequest, SuccessResponse>),
}

enum Pause {
    SetBool(Client<SetBoolRequest, SuccessResponse>),
    Triggers { pause: Client<TriggerRequest, SuccessResponse>, unpause: Client<TriggerRequest, SuccessResponse> },
}

enum Status {
    Jazzy(Subscription<ServoStatus>),
    Humble(Subscription<Int8Msg>),
}

/// vservo's side of one MoveIt Servo node.
pub struct ServoClient {
    /// The node's absolute name (`/servo_node`).
    pub node: String,
    pub generation: Generation,
    participant: DomainParticipant,
    start: Start,
    pause: Pause,
    status: Status,
}

/// The QoS of Servo's status (its publisher: system defaults, i.e. reliable, volatile).
fn status_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

impl ServoClient {
    /// The clients and the status subscription for the Servo node `node` (absolute, or in the
    /// node's namespace), of the generation the node's distribution has.
    pub fn open(ros: &mut Ros2Node, node: &str) -> Result<Self, Ros2Error> {
        let node = ros.settings.resolve(node).trim_end_matches('/').to_string();
        let generation = Generation::of(ros.settings.distro);
        let srv = |s: &str| format!("{node}/{s}");
        let (start, pause, status) = match generation {
            Generation::Jazzy => (
                Start::SwitchCommandType(ros.client(&srv("switch_command_type"), ("moveit_msgs", "ServoCommandType"))?),
                Pause::SetBool(ros.client(&srv("pause_servo"), ("std_srvs", "SetBool"))?),
                Status::Jazzy(ros.subscription::<ServoStatus>(&srv("status"), status_qos())?),
            ),
            Generation::Humble => (
                Start::StartServo(ros.client(&srv("start_servo"), ("std_srvs", "Trigger"))?),
                Pause::Triggers {
                    pause: ros.client(&srv("pause_servo"), ("std_srvs", "Trigger"))?,
                    unpause: ros.client(&srv("unpause_servo"), ("std_srvs", "Trigger"))?,
                },
                Status::Humble(ros.subscription::<Int8Msg>(&srv("status"), status_qos())?),
            ),
        };
        Ok(Self { node, generation, participant: ros.participant(), start, pause, status })
    }

    /// The start service's name.
    pub fn start_service(&self) -> String {
        match self.start {
            Start::SwitchCommandType(_) => format!("{}/switch_command_type", self.node),
            Start::StartServo(_) => format!("{}/start_servo", self.node),
        }
    }

    /// Jazzy: the command type set to TWIST; Humble: Servo started. Ok(what was said back),
    /// or Err(why not), both one line.
    pub fn start(&self, wait: Duration, stop: &AtomicBool) -> Result<String, String> {
        let service = self.start_service();
        match &self.start {
            Start::SwitchCommandType(c) => {
                let req = ServoCommandTypeRequest { command_type: ServoCommandTypeRequest::TWIST };
                match call(&self.participant, &service, c, req, wait, stop) {
                    Call::Answer(r) if r.success => Ok(format!("{service}: command type TWIST (answered success)")),
                    Call::Answer(_) => {
                        Err(format!("{service}: TWIST refused (success false): Servo ignores the twists"))
                    }
                    Call::NoAnswer => {
                        Err(format!("{service}: offered but no answer within {:.1} s", wait.as_secs_f64()))
                    }
                    Call::Absent => Err(self.absent(&service, wait)),
                }
            }
            Start::StartServo(c) => match call(&self.participant, &service, c, TriggerRequest::default(), wait, stop) {
                Call::Answer(r) if r.success => Ok(format!("{service}: started ({:?})", r.message)),
                Call::Answer(r) => Err(format!("{service}: refused ({:?})", r.message)),
                Call::NoAnswer => Err(format!("{service}: offered but no answer within {:.1} s", wait.as_secs_f64())),
                Call::Absent => Err(self.absent(&service, wait)),
            },
        }
    }

    fn absent(&self, service: &str, wait: Duration) -> String {
        let other = match self.generation {
            Generation::Jazzy => "--ros2-distro humble for Humble's start_servo",
            Generation::Humble => "--ros2-distro jazzy for Jazzy's switch_command_type",
        };
        format!(
            "{service}: no such service within {:.1} s (--ros2-wait): is MoveIt Servo running as {}? ({other}; --ros2-servo none when there is no Servo)",
            wait.as_secs_f64(),
            self.node
        )
    }

    /// Pauses Servo (or resumes it); None when the service is not there, else what to say.
    pub fn pause(&self, paused: bool, wait: Duration, stop: &AtomicBool) -> Option<Result<String, String>> {
        let verb = if paused { "paused" } else { "resumed" };
        let (service, answer) = match &self.pause {
            Pause::SetBool(c) => {
                let service = format!("{}/pause_servo", self.node);
                let a = call(&self.participant, &service, c, SetBoolRequest { data: paused }, wait, stop);
                (service, a)
            }
            Pause::Triggers { pause, unpause } => {
                let (service, c) = if paused {
                    (format!("{}/pause_servo", self.node), pause)
                } else {
                    (format!("{}/unpause_servo", self.node), unpause)
                };
                let a = call(&self.participant, &service, c, TriggerRequest::default(), wait, stop);
                (service, a)
            }
        };
        match answer {
            Call::Absent => None,
            Call::Answer(r) if r.success => Some(Ok(format!("{service}: Servo {verb} ({:?})", r.message))),
            Call::Answer(r) => Some(Err(format!("{service}: refused ({:?})", r.message))),
            Call::NoAnswer => Some(Err(format!("{service}: no answer"))),
        }
    }

    /// The newest status that came (code, message), if any.
    pub fn status(&self) -> Option<(i8, String)> {
        let mut newest = None;
        match &self.status {
            Status::Jazzy(s) => {
                while let Ok(Some((m, _))) = s.take() {
                    newest = Some((m.code, m.message));
                }
            }
            Status::Humble(s) => {
                while let Ok(Some((m, _))) = s.take() {
                    newest = Some((m.data, String::new()));
                }
            }
        }
        newest
    }
}

/// The Servo node whose twist topic this is: `/servo_node/delta_twist_cmds` → `/servo_node`
/// (any topic `…/NODE/delta_twist_cmds`), None for another topic.
pub fn servo_of_twist_topic(topic: &str) -> Option<String> {
    let node = topic.trim_end_matches('/').strip_suffix("/delta_twist_cmds")?;
    (!node.is_empty() && !node.ends_with('/')).then(|| node.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_have_moveits_names_in_each_generation() {
        let (j, h) = (Generation::Jazzy, Generation::Humble);
        assert_eq!(j.code_name(2), "HALT_FOR_SINGULARITY");
        assert_eq!((j.code_name(5), h.code_name(4)), ("HALT_FOR_COLLISION", "HALT_FOR_COLLISION"));
        assert_eq!((j.code_name(6), h.code_name(5)), ("JOINT_BOUND", "JOINT_BOUND"));
        let halts = |g: Generation| (-1..=8).filter(|&c| g.is_halt(c)).collect::<Vec<i8>>();
        assert_eq!(halts(j), vec![2, 5, 6]);
        assert_eq!(halts(h), vec![2, 4, 5]);
        assert!(!j.is_halt(1) && !j.is_halt(4) && !j.is_halt(7) && !h.is_halt(3));
        assert_eq!(Generation::of(Distro::Kilted), j);
    }

    #[test]
    fn the_servo_node_of_a_twist_topic() {
        assert_eq!(servo_of_twist_topic("/servo_node/delta_twist_cmds").as_deref(), Some("/servo_node"));
        assert_eq!(servo_of_twist_topic("/arm/servo/delta_twist_cmds").as_deref(), Some("/arm/servo"));
        assert_eq!(servo_of_twist_topic("/delta_twist_cmds"), None);
        assert_eq!(servo_of_twist_topic("/cmd_vel"), None);
    }
}
