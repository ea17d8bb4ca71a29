//! ROS 2 in and out, in pure Rust over DDS (`ros2-client` on RustDDS): no ROS installation
//! is needed to build or run it. Owns the node ([`Ros2Node`]: its DDS participant, the
//! environment a stock ROS 2 node honours, the discovery spinner), camera images as a frame
//! source ([`ImageTopic`]), and the publishers and services the run uses. What the run does
//! with them (which twist, when) is `run::ros2`'s.
//!
//! Environment, as rcl reads it: `ROS_DOMAIN_ID` (0–232), `ROS_AUTOMATIC_DISCOVERY_RANGE`
//! (`LOCALHOST`: discovery on loopback only; `SUBNET`/unset: every interface) and, where that
//! is unset, Humble's `ROS_LOCALHOST_ONLY=1`; `RMW_IMPLEMENTATION=rmw_cyclonedds_cpp` selects
//! CycloneDDS's mapping of services (Fast DDS's otherwise); `ROS_DISTRO` (or
//! `--ros2-distro`) the distribution's wire where they differ ([`Distro`]): Humble's 24-byte
//! GIDs in `ros_discovery_info` beside the 16-byte ones of Iron and later (see
//! [`discovery`]), and which generation of MoveIt Servo's interface ([`servo`]).

pub mod detections;
pub mod discovery;
pub mod image;
pub mod msg;
pub mod servo;
pub mod tf;

use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::rustdds::{DomainParticipant, DomainParticipantBuilder};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Client, Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Server, ServiceMapping,
    ServiceTypeName, Subscription,
};

use crate::core::camera::Intrinsics;
use crate::io::notice::Notices;
use crate::io::source::{Frame, FrameSource, SourceError};
use crate::vision::image::GrayImage;
use msg::{CameraInfo, CompressedImage, Header, Image, RosType};

/// Why the node or one of its endpoints could not be made.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("ROS_DOMAIN_ID={0:?}: not a domain id (an integer 0–232)")]
    BadDomain(String),
    #[error("ROS_DISTRO={0:?}: not a ROS 2 distribution vservo knows (humble, jazzy, kilted, and foxy, galactic, iron, lyrical, rolling as the nearest of them); give --ros2-distro")]
    BadDistro(String),
    #[error("{what} {name:?}: not a valid ROS 2 name ({why})")]
    BadName { what: &'static str, name: String, why: String },
    #[error("ROS 2: cannot {what}: {why}")]
    Dds { what: String, why: String },
}

fn dds(what: impl Into<String>) -> impl FnOnce(ros2_client::error::CreateError) -> Ros2Error {
    let what = what.into();
    move |e| Ros2Error::Dds { what, why: format!("{e:?}") }
}

/// How DDS discovery is confined, from the environment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DiscoveryRange {
    /// Loopback only (`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`, or `ROS_LOCALHOST_ONLY=1`).
    Localhost,
    /// Every interface (the default).
    Subnet,
}

/// The ROS 2 distribution whose wire the node speaks where distributions differ: the GIDs in
/// `ros_discovery_info` (Humble's 24 bytes, 16 from Iron on) and MoveIt Servo's interface
/// (Humble's `start_servo` and an `std_msgs/Int8` status; Jazzy's `switch_command_type` and
/// `moveit_msgs/ServoStatus`). Messages, topics and services are the same on all three.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Distro {
    /// Humble Hawksbill (2022 LTS).
    Humble,
    /// Jazzy Jalisco (2024 LTS).
    Jazzy,
    /// Kilted Kaiju (2025).
    Kilted,
}

impl Distro {
    pub fn name(self) -> &'static str {
        match self {
            Distro::Humble => "humble",
            Distro::Jazzy => "jazzy",
            Distro::Kilted => "kilted",
        }
    }

    /// The distribution a `ROS_DISTRO` value names, older and newer ones as the nearest whose
    /// wire is theirs (foxy, galactic: Humble's; iron: Jazzy's; lyrical, rolling: Kilted's).
    pub fn from_ros_distro(v: &str) -> Option<Self> {
        Some(match v.trim().to_ascii_lowercase().as_str() {
            "foxy" | "galactic" | "humble" => Distro::Humble,
            "iron" | "jazzy" => Distro::Jazzy,
            "kilted" | "lyrical" | "rolling" => Distro::Kilted,
            _ => return None,
        })
    }

    /// Whether `ros_discovery_info` carries 24-byte GIDs (rmw_dds_common's Gid.msg before Iron).
    pub fn gids_of_24_bytes(self) -> bool {
        self == Distro::Humble
    }
}

/// The node's settings: its name and namespace, and what the environment says.
#[derive(Clone, Debug)]
pub struct NodeSettings {
    pub name: String,
    pub namespace: String,
    pub domain_id: u16,
    pub range: DiscoveryRange,
    pub service_mapping: ServiceMapping,
    /// The distribution's wire (from `ROS_DISTRO`, Jazzy's where it is unset).
    pub distro: Distro,
    /// Where [`Self::distro`] came from: "ROS_DISTRO=humble", "--ros2-distro", "default".
    pub distro_from: String,
}

impl NodeSettings {
    /// `name` in `namespace`, the rest read from the environment as rcl reads it.
    pub fn from_env(name: &str, namespace: &str) -> Result<Self, Ros2Error> {
        Self::from_vars(name, namespace, |k| std::env::var(k).ok())
    }

    /// As [`Self::from_env`], the variables from `var` (for tests).
    pub fn from_vars(name: &str, namespace: &str, var: impl Fn(&str) -> Option<String>) -> Result<Self, Ros2Error> {
        let domain_id = match var("ROS_DOMAIN_ID").map(|s| s.trim().to_string()).filter(|s| !s.is_empty()) {
            None => 0,
            Some(s) => match s.parse::<u16>() {
                Ok(d) if d <= 232 => d,
                _ => return Err(Ros2Error::BadDomain(s)),
            },
        };
        let range = match var("ROS_AUTOMATIC_DISCOVERY_RANGE").map(|s| s.trim().to_ascii_uppercase()).as_deref() {
            Some("LOCALHOST") | Some("OFF") => DiscoveryRange::Localhost,
            Some("SUBNET") | Some("SYSTEM_DEFAULT") => DiscoveryRange::Subnet,
            _ if var("ROS_LOCALHOST_ONLY").is_some_and(|v| v.trim() == "1") => DiscoveryRange::Localhost,
            _ => DiscoveryRange::Subnet,
        };
        let service_mapping = match var("RMW_IMPLEMENTATION").as_deref() {
            Some(r) if r.contains("cyclone") => ServiceMapping::Cyclone,
            _ => ServiceMapping::Enhanced,
        };
        let (distro, distro_from) = match var("ROS_DISTRO").filter(|v| !v.trim().is_empty()) {
            None => (Distro::Jazzy, "default".to_string()),
            Some(v) => match Distro::from_ros_distro(&v) {
                Some(d) => (d, format!("ROS_DISTRO={}", v.trim())),
                None => return Err(Ros2Error::BadDistro(v)),
            },
        };
        let namespace = if namespace.starts_with('/') { namespace.to_string() } else { format!("/{namespace}") };
        NodeName::new(&namespace, name).map_err(|e| Ros2Error::BadName {
            what: "node",
            name: format!("{}/{name}", namespace.trim_end_matches('/')),
            why: format!("{e:?}"),
        })?;
        Ok(Self { name: name.to_string(), namespace, domain_id, range, service_mapping, distro, distro_from })
    }

    /// The distribution given on the command line (`--ros2-distro`), over `ROS_DISTRO`.
    pub fn with_distro(mut self, distro: Option<Distro>) -> Self {
        if let Some(d) = distro {
            (self.distro, self.distro_from) = (d, "--ros2-distro".to_string());
        }
        self
    }

    /// A topic or service name made absolute (a relative one in the node's namespace).
    pub fn resolve(&self, name: &str) -> String {
        if name.starts_with('/') {
            name.to_string()
        } else {
            format!("{}/{name}", self.namespace.trim_end_matches('/'))
        }
    }

    /// The node's own namespace for its private names (`~/record` → `/vservo/record`).
    pub fn private(&self, base: &str) -> String {
        format!("{}/{}/{base}", self.namespace.trim_end_matches('/'), self.name)
    }
}

/// A ROS 2 node on its own DDS participant, its discovery spinner on a thread.
pub struct Ros2Node {
    node: Node,
    pub settings: NodeSettings,
    context: Context,
    /// The camera's frame as the images name it (`header.frame_id`), once one does: what the
    /// mount from TF is looked up from.
    pub camera_frame: Arc<Mutex<Option<String>>>,
    /// Humble's 24-byte `ros_discovery_info` beside ros2-client's own (with `--ros2-distro humble`).
    _humble: Option<discovery::HumbleAnnouncer>,
    /// Where what the node's parts have to say goes (the library does not print).
    pub notices: Notices,
}

/// The QoS of a camera subscription: best effort, which matches both sensor-data (best
/// effort) and reliable publishers; the newest few frames kept.
pub fn camera_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 2 })
}

/// The QoS of a command topic: reliable, keep-last 10 (MoveIt Servo's subscription).
pub fn command_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Fail)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// A topic or service name as given (absolute, or relative to the node's namespace).
fn name(what: &'static str, topic: &str, settings: &NodeSettings) -> Result<Name, Ros2Error> {
    let bad = |why: String| Ros2Error::BadName { what, name: topic.to_string(), why };
    if topic.starts_with('/') {
        Name::parse(topic).map_err(|e| bad(format!("{e:?}")))
    } else {
        Name::new(&settings.namespace, topic).map_err(|e| bad(format!("{e:?}")))
    }
}

/// The QoS of services, both ends: reliable, keep last 10 (rcl's default for services).
fn service_qos() -> QosProfile {
    QosProfile::publisher_default().reliability_reliable(WhenFull::DEFAULT).history(History::KeepLast { depth: 10 })
}

impl Ros2Node {
    /// Joins the domain and starts the node (with its spinner, so that graph tools list it).
    pub fn open(settings: NodeSettings, notices: Notices) -> Result<Self, Ros2Error> {
        let mut builder = DomainParticipantBuilder::new(settings.domain_id);
        if settings.range == DiscoveryRange::Localhost {
            builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        }
        let participant = builder.build().map_err(|e| Ros2Error::Dds {
            what: format!("join DDS domain {}", settings.domain_id),
            why: format!("{e:?}"),
        })?;
        let context = Context::from_domain_participant(participant).map_err(dds("start the ROS 2 context"))?;
        let node_name = NodeName::new(&settings.namespace, &settings.name).map_err(|e| Ros2Error::BadName {
            what: "node",
            name: settings.name.clone(),
            why: format!("{e:?}"),
        })?;
        let mut node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(false).start_parameter_services(false))
            .map_err(|e| Ros2Error::Dds { what: "create the node".into(), why: format!("{e:?}") })?;
        let spinner = node.spinner().map_err(dds("start the node's spinner"))?;
        std::thread::Builder::new()
            .name("vservo-ros2-spin".into())
            .spawn(move || {
                let _ = futures::executor::block_on(spinner.spin());
            })
            .map_err(|e| Ros2Error::Dds { what: "start the spinner thread".into(), why: e.to_string() })?;
        let humble =
            settings.distro.gids_of_24_bytes().then(|| discovery::HumbleAnnouncer::start(&context)).transpose()?;
        Ok(Self { node, settings, context, camera_frame: Arc::new(Mutex::new(None)), _humble: humble, notices })
    }

    /// The node's DDS participant (a handle: what it discovered, its GUID).
    pub fn participant(&self) -> DomainParticipant {
        self.context.domain_participant()
    }

    /// The DDS topic of message type `M` at a ROS name.
    fn topic<M: RosType>(
        &mut self,
        topic: &str,
        qos: &QosProfile,
    ) -> Result<ros2_client::dds::rustdds::Topic, Ros2Error> {
        let n = name("topic", topic, &self.settings)?;
        let (pkg, ty) = M::TYPE;
        self.node.create_topic(&n, MessageTypeName::new(pkg, ty), qos).map_err(dds(format!("create topic {topic}")))
    }

    /// A publisher of `M` on `topic` with `qos`.
    pub fn publisher<M: RosType + serde::Serialize + 'static>(
        &mut self,
        topic: &str,
        qos: QosProfile,
    ) -> Result<Publisher<M>, Ros2Error> {
        let t = self.topic::<M>(topic, &qos)?;
        self.node.create_publisher(&t, Some(qos)).map_err(dds(format!("publish on {topic}")))
    }

    /// A subscription to `M` on `topic` with `qos`.
    pub fn subscription<M: RosType + 'static>(
        &mut self,
        topic: &str,
        qos: QosProfile,
    ) -> Result<Subscription<M>, Ros2Error> {
        let t = self.topic::<M>(topic, &qos)?;
        self.node.create_subscription(&t, Some(qos)).map_err(dds(format!("subscribe to {topic}")))
    }

    /// A service server of type `pkg/ty` at `service`.
    pub fn server<Req, Resp>(&mut self, service: &str, (pkg, ty): (&str, &str)) -> Result<Server<Req, Resp>, Ros2Error>
    where
        Req: ros2_client::Message + Clone + 'static,
        Resp: ros2_client::Message + 'static,
    {
        let n = name("service", service, &self.settings)?;
        let qos = service_qos();
        self.node
            .create_server(self.settings.service_mapping, &n, &ServiceTypeName::new(pkg, ty), qos.clone(), qos)
            .map_err(dds(format!("offer service {service}")))
    }

    /// A service client of type `pkg/ty` for `service`.
    pub fn client<Req, Resp>(&mut self, service: &str, (pkg, ty): (&str, &str)) -> Result<Client<Req, Resp>, Ros2Error>
    where
        Req: ros2_client::Message + Clone + 'static,
        Resp: ros2_client::Message + 'static,
    {
        let n = name("service", service, &self.settings)?;
        let qos = service_qos();
        self.node
            .create_client(self.settings.service_mapping, &n, &ServiceTypeName::new(pkg, ty), qos.clone(), qos)
            .map_err(dds(format!("call service {service}")))
    }

    /// Subscriptions matched to `topic`'s publisher on this node.
    pub fn subscribers_of<M: serde::Serialize>(&self, p: &Publisher<M>) -> usize {
        p.get_subscription_count(&self.node)
    }
}

/// Whether a DDS participant has discovered a server of `service` (an absolute ROS name): a
/// reader of its requests and a writer of its replies (`rq/…Request`, `rr/…Reply`).
pub fn service_offered(participant: &DomainParticipant, service: &str) -> bool {
    let base = service.trim_start_matches('/');
    let (rq, rr) = (format!("rq/{base}Request"), format!("rr/{base}Reply"));
    participant.discovered_readers().iter().any(|r| r.subscription_topic_data.topic_name == rq)
        && participant.discovered_writers().iter().any(|w| w.publication_topic_data.topic_name == rr)
}

/// Which message type an image topic carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum ImageType {
    /// sensor_msgs/Image.
    Raw,
    /// sensor_msgs/CompressedImage (image_transport's `…/compressed`: jpeg, png).
    Compressed,
}

impl ImageType {
    /// image_transport's convention: a topic whose name ends in `/compressed` carries
    /// CompressedImage, any other Image.
    pub fn of_topic(topic: &str) -> Self {
        if topic.trim_end_matches('/').ends_with("/compressed") || topic == "compressed" {
            ImageType::Compressed
        } else {
            ImageType::Raw
        }
    }

    pub fn type_name(self) -> &'static str {
        match self {
            ImageType::Raw => "sensor_msgs/msg/Image",
            ImageType::Compressed => "sensor_msgs/msg/CompressedImage",
        }
    }
}

/// The subscription of an image topic, of either type.
enum Images {
    Raw(Subscription<Image>),
    Compressed(Subscription<CompressedImage>),
}

/// One message taken from an image topic.
enum ImageMsg {
    Raw(Image),
    Compressed(CompressedImage),
}

impl ImageMsg {
    fn header(&self) -> &Header {
        match self {
            ImageMsg::Raw(m) => &m.header,
            ImageMsg::Compressed(m) => &m.header,
        }
    }

    /// The encoding (raw) or format (compressed), as the message says it.
    fn encoding(&self) -> &str {
        match self {
            ImageMsg::Raw(m) => &m.encoding,
            ImageMsg::Compressed(m) => &m.format,
        }
    }
}

impl Images {
    /// The next message, or why it did not decode as the topic's type.
    fn take(&self) -> Result<Option<ImageMsg>, String> {
        match self {
            Images::Raw(s) => s.take().map(|m| m.map(|(m, _)| ImageMsg::Raw(m))).map_err(|e| format!("{e:?}")),
            Images::Compressed(s) => {
                s.take().map(|m| m.map(|(m, _)| ImageMsg::Compressed(m))).map_err(|e| format!("{e:?}"))
            }
        }
    }
}

/// Images that could not be read, by kind (counted, each kind said once).
#[derive(Debug, Default)]
struct Unreadable {
    /// Kind → (count, the first one's reason).
    kinds: BTreeMap<String, (u64, String)>,
    /// Since when only unreadable images came (none readable in between).
    since: Option<Instant>,
    /// The encoding of the last unreadable image.
    encoding: String,
    /// All images for --stall-timeout were unreadable: said, and further ones held back
    /// (the source's stall watch sees no frames, as for a silent camera).
    stalled: bool,
    total: u64,
}

/// Camera images from a `sensor_msgs/Image` or `sensor_msgs/CompressedImage` topic, the
/// newest first; the camera's `CameraInfo` checked against the plan's camera when it arrives.
/// A frame's time is its `header.stamp` (the receipt time when a driver leaves it zero), from
/// the first frame's. An image that cannot be read (its encoding, size, step or data, a
/// compressed image that does not decode, a message that is not of the topic's type) is a lost
/// frame, never the run's end; each kind is said once and counted at the end; a topic whose
/// every image is unreadable for the stall timeout is said to be, and then held back as a
/// stalled camera is (the commands zero) until a readable image comes.
pub struct ImageTopic {
    topic: String,
    info_topic: String,
    images: Images,
    info: Option<Subscription<CameraInfo>>,
    plan_camera: Intrinsics,
    poll: Poll,
    events: Events,
    /// Times from the stamps, counted from the first frame's.
    clock: StampClock,
    index: u64,
    spare: Vec<GrayImage>,
    opened: Instant,
    /// Images passed over for a newer one in the same wait (dropped frames).
    superseded: u64,
    /// An image came (the wait for the first is said once, after 2 s), and the last one's time.
    received: bool,
    last_time: f64,
    waiting_said: bool,
    info_said: bool,
    stop: Option<Arc<AtomicBool>>,
    stall_timeout: Duration,
    unreadable: Unreadable,
    /// The images' `header.frame_id` (the camera's optical frame in TF), once one says it.
    camera_frame: Arc<Mutex<Option<String>>>,
    notices: Notices,
}

impl ImageTopic {
    /// Subscribes to `topic` (of `kind`) and to `info_topic` (None: no CameraInfo is read).
    /// `stall_timeout`: how long only unreadable images may come before the topic is said to
    /// carry nothing vservo reads.
    pub fn open(
        node: &mut Ros2Node,
        topic: &str,
        kind: ImageType,
        info_topic: Option<&str>,
        plan_camera: Intrinsics,
        stall_timeout: Duration,
    ) -> Result<Self, Ros2Error> {
        let mut images = match kind {
            ImageType::Raw => Images::Raw(node.subscription::<Image>(topic, camera_qos())?),
            ImageType::Compressed => Images::Compressed(node.subscription::<CompressedImage>(topic, camera_qos())?),
        };
        let mut info = match info_topic {
            Some(t) => Some(node.subscription::<CameraInfo>(t, camera_qos_for_info())?),
            None => None,
        };
        let poll = Poll::new().map_err(|e| Ros2Error::Dds { what: "poll".into(), why: e.to_string() })?;
        let registered = match &mut images {
            Images::Raw(s) => poll.registry().register(s, Token(0), Interest::READABLE),
            Images::Compressed(s) => poll.registry().register(s, Token(0), Interest::READABLE),
        };
        registered.map_err(|e| Ros2Error::Dds { what: format!("wait on {topic}"), why: e.to_string() })?;
        if let Some(i) = info.as_mut() {
            poll.registry()
                .register(i, Token(1), Interest::READABLE)
                .map_err(|e| Ros2Error::Dds { what: "wait on camera_info".into(), why: e.to_string() })?;
        }
        Ok(Self {
            topic: node.settings.resolve(topic),
            info_topic: info_topic.unwrap_or_default().to_string(),
            images,
            info,
            plan_camera,
            poll,
            events: Events::with_capacity(16),
            clock: StampClock::default(),
            index: 0,
            spare: Vec::new(),
            opened: Instant::now(),
            superseded: 0,
            received: false,
            last_time: 0.0,
            waiting_said: false,
            info_said: false,
            stop: None,
            stall_timeout,
            unreadable: Unreadable::default(),
            camera_frame: node.camera_frame.clone(),
            notices: node.notices.clone(),
        })
    }

    /// Where the images' `header.frame_id` is kept (None until an image names its frame).
    pub fn camera_frame(&self) -> Arc<Mutex<Option<String>>> {
        self.camera_frame.clone()
    }

    /// The CameraInfo messages that arrived: the first checked (a conflict ends the run).
    fn take_info(&mut self) -> Result<(), SourceError> {
        match &self.info {
            Some(sub) => take_camera_info(sub, &mut self.info_said, &self.info_topic, &self.plan_camera, &self.notices),
            None => Ok(()),
        }
    }

    fn stopped(&self) -> bool {
        self.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed))
    }

    /// An image that cannot be read, of `kind`: counted, said the first time of its kind; the
    /// lost frame to hand on, or None once only unreadable images came for the stall timeout.
    fn unreadable(&mut self, kind: String, why: String, encoding: &str, t: f64) -> Option<SourceError> {
        let u = &mut self.unreadable;
        u.total += 1;
        u.encoding = encoding.to_string();
        let since = *u.since.get_or_insert_with(Instant::now);
        let entry = u.kinds.entry(kind.clone()).or_insert((0, why.clone()));
        entry.0 += 1;
        if entry.0 == 1 {
            self.notices.warn(format!(
                "{}: the first unreadable image of its kind ({kind}): {why}; images like it are lost frames too, counted at the end",
                self.topic
            ));
        }
        if !u.stalled && since.elapsed() >= self.stall_timeout {
            u.stalled = true;
            self.notices.warn(format!(
                "{}: every image for {:.1} s (--stall-timeout) was unreadable (encoding {:?}: {why}): \
                 nothing vservo reads comes on this topic; commands are zero, as in a stall, until a readable image comes",
                self.topic,
                since.elapsed().as_secs_f64(),
                u.encoding
            ));
        }
        if u.stalled {
            return None;
        }
        let k = self.index;
        self.index += 1;
        Some(SourceError::BadFrame { index: k, time_secs: t, label: self.topic.clone(), why })
    }

    /// A readable image came: the run of unreadable ones (if any) ended.
    fn readable(&mut self) {
        let u = &mut self.unreadable;
        if u.since.take().is_some() && std::mem::take(&mut u.stalled) {
            self.notices.info(format!("{}: readable images again", self.topic));
        }
    }

    /// The stream time of a message: its stamp (or now where it is zero) from the first one's.
    fn time_of(&mut self, header: &Header) -> f64 {
        self.clock.time_of(header)
    }
}

/// Stream times from messages' `header.stamp`, counted from the first message's (the receipt
/// time where a publisher leaves the stamp zero).
#[derive(Debug, Default)]
pub(crate) struct StampClock {
    /// The first message's stamp, nanoseconds.
    origin_ns: Option<i128>,
}

impl StampClock {
    pub(crate) fn time_of(&mut self, header: &Header) -> f64 {
        let stamp_ns = if header.stamp.is_zero() {
            let d = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
            d.as_nanos() as i128
        } else {
            header.stamp.sec as i128 * 1_000_000_000 + header.stamp.nanosec as i128
        };
        let origin = *self.origin_ns.get_or_insert(stamp_ns);
        (stamp_ns - origin) as f64 / 1e9
    }
}

/// The CameraInfo messages that arrived on `sub`: the first is checked against the plan's
/// camera (`said` then set): another camera ends the run, a smaller difference is a warning.
pub(crate) fn take_camera_info(
    sub: &Subscription<CameraInfo>,
    said: &mut bool,
    topic: &str,
    plan_camera: &Intrinsics,
    notices: &Notices,
) -> Result<(), SourceError> {
    let mut newest = None;
    while let Ok(Some((m, _))) = sub.take() {
        newest = Some(m);
    }
    let Some(info) = newest else { return Ok(()) };
    if std::mem::replace(said, true) {
        return Ok(());
    }
    match image::check_camera_info(&info, plan_camera) {
        image::CameraCheck::Agrees => Ok(()),
        image::CameraCheck::Differs(m) => {
            notices.warn(format!("{topic}: {m}"));
            Ok(())
        }
        image::CameraCheck::Conflicts(m) => Err(SourceError::Stream {
            name: topic.to_string(),
            why: format!("{m} (the plan's camera must be this camera)"),
        }),
    }
}

impl Drop for ImageTopic {
    /// The unreadable images by kind, said once at the end.
    fn drop(&mut self) {
        let u = &self.unreadable;
        if u.total > 0 {
            let kinds: Vec<String> = u.kinds.iter().map(|(k, (n, _))| format!("{n} × {k}")).collect();
            self.notices.info(format!(
                "{}: {} unreadable images (lost frames): {}",
                self.topic,
                u.total,
                kinds.join(", ")
            ));
        }
    }
}

/// CameraInfo: reliable and transient-local publishers (latched, as some drivers publish
/// it) are matched by a best-effort volatile reader too.
pub(crate) fn camera_qos_for_info() -> QosProfile {
    camera_qos().history(History::KeepLast { depth: 1 })
}

impl FrameSource for ImageTopic {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        loop {
            if self.stopped() {
                return Ok(None);
            }
            self.take_info()?;
            // The newest image that arrived; older ones are passed over (a live camera).
            let mut newest = None;
            loop {
                match self.images.take() {
                    Ok(Some(m)) => {
                        // An older image passed over for this newer one: a dropped frame.
                        self.superseded += newest.replace(m).is_some() as u64;
                    }
                    Ok(None) => break,
                    Err(e) => {
                        let (t, what) = (self.last_time, self.images_type());
                        let why = format!("a message that does not decode as {what}: {e}");
                        match self.unreadable("undecodable message".into(), why, "", t) {
                            Some(err) => return Err(err),
                            None => continue,
                        }
                    }
                }
            }
            if let Some(msg) = newest {
                let t = self.time_of(msg.header());
                (self.received, self.last_time) = (true, t);
                if !msg.header().frame_id.is_empty() {
                    let mut f = self.camera_frame.lock().unwrap_or_else(|e| e.into_inner());
                    if f.as_deref() != Some(msg.header().frame_id.as_str()) {
                        *f = Some(msg.header().frame_id.clone());
                    }
                }
                let decoded = match &msg {
                    ImageMsg::Raw(m) => {
                        let mut img = self.spare.pop().unwrap_or_else(|| GrayImage::new(0, 0, 0));
                        match image::gray_from_image(m, &mut img) {
                            Ok(()) => Ok(img),
                            Err(e) => {
                                self.spare.push(img);
                                Err(e)
                            }
                        }
                    }
                    ImageMsg::Compressed(m) => image::gray_from_compressed(m),
                };
                match decoded {
                    Ok(img) => {
                        self.readable();
                        let k = self.index;
                        self.index += 1;
                        return Ok(Some(Frame::decoded(k, t, img)));
                    }
                    Err(e) => {
                        let encoding = msg.encoding().to_string();
                        if let Some(err) = self.unreadable(e.kind(), e.to_string(), &encoding, t) {
                            return Err(err);
                        }
                        continue;
                    }
                }
            }
            // Nothing yet (a stall is the decoder's to see: it watches every live source).
            if !self.received && !self.waiting_said && self.opened.elapsed() > Duration::from_secs(2) {
                self.waiting_said = true;
                self.notices.info(format!("waiting for images on {} (nothing received in 2 s)", self.topic));
            }
            let _ = self.poll.poll(&mut self.events, Some(Duration::from_millis(20)));
        }
    }

    fn dropped(&self) -> u64 {
        self.superseded
    }

    fn describe(&self) -> String {
        format!("ROS 2 topic {} ({})", self.topic, self.images_type())
    }

    fn recycle(&mut self, image: GrayImage) {
        if self.spare.len() < 6 {
            self.spare.push(image);
        }
    }

    fn stop_flag(&mut self, stop: Arc<AtomicBool>) {
        self.stop = Some(stop);
    }
}

impl ImageTopic {
    fn images_type(&self) -> &'static str {
        match self.images {
            Images::Raw(_) => ImageType::Raw.type_name(),
            Images::Compressed(_) => ImageType::Compressed.type_name(),
        }
    }
}

/// The sibling `camera_info` topic of an image topic (image_transport's convention):
/// `/camera/image_raw` → `/camera/camera_info`.
pub fn camera_info_topic(image_topic: &str) -> String {
    match image_topic.rfind('/') {
        Some(i) => format!("{}/camera_info", &image_topic[..i]),
        None => "camera_info".to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
    }

    #[test]
    fn the_environment_is_read_as_rcl_reads_it() {
        let s = NodeSettings::from_vars("vservo", "/", vars(&[])).unwrap();
        assert_eq!((s.domain_id, s.range, s.service_mapping), (0, DiscoveryRange::Subnet, ServiceMapping::Enhanced));
        let s = NodeSettings::from_vars("vservo", "/", vars(&[("ROS_DOMAIN_ID", "42"), ("ROS_LOCALHOST_ONLY", "1")]))
            .unwrap();
        assert_eq!((s.domain_id, s.range), (42, DiscoveryRange::Localhost));
        // The newer variable wins over Humble's.
        let s = NodeSettings::from_vars(
            "vservo",
            "/",
            vars(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET"), ("ROS_LOCALHOST_ONLY", "1")]),
        )
        .unwrap();
        assert_eq!(s.range, DiscoveryRange::Subnet);
        let s =
            NodeSettings::from_vars("vservo", "/", vars(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "localhost")])).unwrap();
        assert_eq!(s.range, DiscoveryRange::Localhost);
        let s = NodeSettings::from_vars("vservo", "/", vars(&[("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")])).unwrap();
        assert_eq!(s.service_mapping, ServiceMapping::Cyclone);
        for bad in ["233", "-1", "x"] {
            let e = NodeSettings::from_vars("vservo", "/", vars(&[("ROS_DOMAIN_ID", bad)])).unwrap_err();
            assert!(e.to_string().contains(bad), "{e}");
        }
        assert!(NodeSettings::from_vars("bad name", "/", vars(&[])).is_err());
        // The distribution's wire: ROS_DISTRO as a ROS installation sets it, the flag over it.
        let s = NodeSettings::from_vars("vservo", "/", vars(&[])).unwrap();
        assert_eq!((s.distro, s.distro_from.as_str()), (Distro::Jazzy, "default"));
        let s = NodeSettings::from_vars("vservo", "/", vars(&[("ROS_DISTRO", "humble")])).unwrap();
        assert_eq!((s.distro, s.distro_from.as_str()), (Distro::Humble, "ROS_DISTRO=humble"));
        assert!(s.distro.gids_of_24_bytes());
        let s = s.with_distro(Some(Distro::Kilted));
        assert_eq!((s.distro, s.distro_from.as_str()), (Distro::Kilted, "--ros2-distro"));
        assert_eq!(Distro::from_ros_distro("rolling"), Some(Distro::Kilted));
        assert_eq!(Distro::from_ros_distro("iron"), Some(Distro::Jazzy));
        let e = NodeSettings::from_vars("vservo", "/", vars(&[("ROS_DISTRO", "melodic")])).unwrap_err();
        assert!(e.to_string().contains("melodic") && e.to_string().contains("--ros2-distro"), "{e}");
    }

    #[test]
    fn compressed_topics_are_known_by_their_name() {
        assert_eq!(ImageType::of_topic("/camera/image_raw/compressed"), ImageType::Compressed);
        assert_eq!(ImageType::of_topic("/camera/image_raw"), ImageType::Raw);
        assert_eq!(ImageType::of_topic("/camera/compressed_image"), ImageType::Raw);
    }

    #[test]
    fn private_names_and_the_camera_info_sibling() {
        let s = NodeSettings::from_vars("vservo", "/", |_| None).unwrap();
        assert_eq!(s.private("record"), "/vservo/record");
        let s = NodeSettings::from_vars("vs", "arm1", |_| None).unwrap();
        assert_eq!(s.private("restart"), "/arm1/vs/restart");
        assert_eq!(camera_info_topic("/camera/image_raw"), "/camera/camera_info");
        assert_eq!(camera_info_topic("/image"), "/camera_info");
        assert_eq!(camera_info_topic("image"), "camera_info");
    }
}
