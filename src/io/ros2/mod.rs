//! ROS 2 in and out, in pure Rust over DDS (`ros2-client` on RustDDS): no ROS installation
//! is needed to build or run it. Owns the node ([`Ros2Node`]: its DDS participant, the
//! environment a stock ROS 2 node honours, the discovery spinner), camera images as a frame
//! source ([`ImageTopic`]), and the publishers and services the run uses. What the run does
//! with them (which twist, when) is `run::ros2`'s.
//!
//! Environment, as rcl reads it: `ROS_DOMAIN_ID` (0–232), `ROS_AUTOMATIC_DISCOVERY_RANGE`
//! (`LOCALHOST`: discovery on loopback only; `SUBNET`/unset: every interface) and, where that
//! is unset, Humble's `ROS_LOCALHOST_ONLY=1`; `RMW_IMPLEMENTATION=rmw_cyclonedds_cpp` selects
//! CycloneDDS's mapping of services (Fast DDS's otherwise). Built for Jazzy's wire format
//! (16-byte GIDs in `ros_discovery_info`, the same from Iron on); topics and services are the
//! same on Humble, whose graph tools may not list the node's name.

pub mod image;
pub mod msg;

use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Server, ServiceMapping,
    ServiceTypeName, Subscription,
};

use crate::core::camera::Intrinsics;
use crate::io::source::{Frame, FrameSource, SourceError};
use crate::vision::image::GrayImage;
use msg::{CameraInfo, Image, RosType};

/// Why the node or one of its endpoints could not be made.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("ROS_DOMAIN_ID={0:?}: not a domain id (an integer 0–232)")]
    BadDomain(String),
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

/// The node's settings: its name and namespace, and what the environment says.
#[derive(Clone, Debug)]
pub struct NodeSettings {
    pub name: String,
    pub namespace: String,
    pub domain_id: u16,
    pub range: DiscoveryRange,
    pub service_mapping: ServiceMapping,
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
        let namespace = if namespace.starts_with('/') { namespace.to_string() } else { format!("/{namespace}") };
        NodeName::new(&namespace, name).map_err(|e| Ros2Error::BadName {
            what: "node",
            name: format!("{}/{name}", namespace.trim_end_matches('/')),
            why: format!("{e:?}"),
        })?;
        Ok(Self { name: name.to_string(), namespace, domain_id, range, service_mapping })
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
    _context: Context,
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

impl Ros2Node {
    /// Joins the domain and starts the node (with its spinner, so that graph tools list it).
    pub fn open(settings: NodeSettings) -> Result<Self, Ros2Error> {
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
        Ok(Self { node, settings, _context: context })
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
        let qos = QosProfile::publisher_default()
            .reliability_reliable(WhenFull::DEFAULT)
            .history(History::KeepLast { depth: 10 });
        self.node
            .create_server(self.settings.service_mapping, &n, &ServiceTypeName::new(pkg, ty), qos.clone(), qos)
            .map_err(dds(format!("offer service {service}")))
    }

    /// Subscriptions matched to `topic`'s publisher on this node.
    pub fn subscribers_of<M: serde::Serialize>(&self, p: &Publisher<M>) -> usize {
        p.get_subscription_count(&self.node)
    }
}

/// Camera images from a `sensor_msgs/Image` topic, the newest first; the camera's
/// `CameraInfo` checked against the plan's camera when it arrives. A frame's time is its
/// `header.stamp` (the receipt time when a driver leaves it zero), from the first frame's.
pub struct ImageTopic {
    topic: String,
    info_topic: String,
    images: Subscription<Image>,
    info: Option<Subscription<CameraInfo>>,
    plan_camera: Intrinsics,
    poll: Poll,
    events: Events,
    /// The first frame's stamp, nanoseconds (times count from it).
    origin_ns: Option<i128>,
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
}

impl ImageTopic {
    /// Subscribes to `topic` and to `info_topic` (None: no CameraInfo is read).
    pub fn open(
        node: &mut Ros2Node,
        topic: &str,
        info_topic: Option<&str>,
        plan_camera: Intrinsics,
    ) -> Result<Self, Ros2Error> {
        let mut images = node.subscription::<Image>(topic, camera_qos())?;
        let mut info = match info_topic {
            Some(t) => Some(node.subscription::<CameraInfo>(t, camera_qos_for_info())?),
            None => None,
        };
        let poll = Poll::new().map_err(|e| Ros2Error::Dds { what: "poll".into(), why: e.to_string() })?;
        poll.registry()
            .register(&mut images, Token(0), Interest::READABLE)
            .map_err(|e| Ros2Error::Dds { what: format!("wait on {topic}"), why: e.to_string() })?;
        if let Some(i) = info.as_mut() {
            poll.registry()
                .register(i, Token(1), Interest::READABLE)
                .map_err(|e| Ros2Error::Dds { what: "wait on camera_info".into(), why: e.to_string() })?;
        }
        Ok(Self {
            topic: topic.to_string(),
            info_topic: info_topic.unwrap_or_default().to_string(),
            images,
            info,
            plan_camera,
            poll,
            events: Events::with_capacity(16),
            origin_ns: None,
            index: 0,
            spare: Vec::new(),
            opened: Instant::now(),
            superseded: 0,
            received: false,
            last_time: 0.0,
            waiting_said: false,
            info_said: false,
            stop: None,
        })
    }

    /// The CameraInfo messages that arrived: the first checked (a conflict ends the run).
    fn take_info(&mut self) -> Result<(), SourceError> {
        let Some(sub) = &self.info else { return Ok(()) };
        let mut newest = None;
        while let Ok(Some((m, _))) = sub.take() {
            newest = Some(m);
        }
        let Some(info) = newest else { return Ok(()) };
        if self.info_said {
            return Ok(());
        }
        self.info_said = true;
        match image::check_camera_info(&info, &self.plan_camera) {
            image::CameraCheck::Agrees => Ok(()),
            image::CameraCheck::Differs(m) => {
                eprintln!("vsrun: warning: {}: {m}", self.info_topic);
                Ok(())
            }
            image::CameraCheck::Conflicts(m) => Err(SourceError::Stream {
                name: self.info_topic.clone(),
                why: format!("{m} (the plan's camera must be this camera)"),
            }),
        }
    }

    fn stopped(&self) -> bool {
        self.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed))
    }
}

/// CameraInfo: reliable and transient-local publishers (latched, as some drivers publish
/// it) are matched by a best-effort volatile reader too.
fn camera_qos_for_info() -> QosProfile {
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
                    Ok(Some((m, _))) => {
                        // An older image passed over for this newer one: a dropped frame.
                        self.superseded += newest.replace(m).is_some() as u64;
                    }
                    Ok(None) => break,
                    Err(e) => {
                        let k = self.index;
                        self.index += 1;
                        return Err(SourceError::BadFrame {
                            index: k,
                            time_secs: self.last_time,
                            label: self.topic.clone(),
                            why: format!("a message that does not decode as sensor_msgs/Image: {e:?}"),
                        });
                    }
                }
            }
            if let Some(msg) = newest {
                let stamp_ns = if msg.header.stamp.is_zero() {
                    let d = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
                    d.as_nanos() as i128
                } else {
                    msg.header.stamp.sec as i128 * 1_000_000_000 + msg.header.stamp.nanosec as i128
                };
                let origin = *self.origin_ns.get_or_insert(stamp_ns);
                let t = (stamp_ns - origin) as f64 / 1e9;
                (self.received, self.last_time) = (true, t);
                let k = self.index;
                self.index += 1;
                let mut img = self.spare.pop().unwrap_or_else(|| GrayImage::new(0, 0, 0));
                return match image::gray_from_image(&msg, &mut img) {
                    Ok(()) => Ok(Some(Frame::decoded(k, t, img))),
                    Err(image::ImageError(why)) => {
                        self.spare.push(img);
                        if why.contains("encoding") {
                            // Every frame of this topic will be the same: the run cannot go on.
                            Err(SourceError::Stream { name: self.topic.clone(), why })
                        } else {
                            Err(SourceError::BadFrame { index: k, time_secs: t, label: self.topic.clone(), why })
                        }
                    }
                };
            }
            // Nothing yet (a stall is the decoder's to see: it watches every live source).
            if !self.received && !self.waiting_said && self.opened.elapsed() > Duration::from_secs(2) {
                self.waiting_said = true;
                eprintln!("vsrun: waiting for images on {} (nothing received in 2 s)", self.topic);
            }
            let _ = self.poll.poll(&mut self.events, Some(Duration::from_millis(20)));
        }
    }

    fn dropped(&self) -> u64 {
        self.superseded
    }

    fn describe(&self) -> String {
        format!("ROS 2 topic {}", self.topic)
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
