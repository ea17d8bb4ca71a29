//! An image topic of a bag as a frame source: every image in the bag's order, none dropped
//! (a bag is offline), as fast as the run takes them or paced at the bag's own clock. Frame
//! times from `header.stamp` (the log time where a driver left the stamp zero), relative to
//! the first image. The topic's sibling `camera_info` is read once, for the caller to check.

use std::path::Path;
use std::time::{Duration, Instant};

use super::{Bag, BagError, Messages};
use crate::io::ros2::image::{gray_from_compressed, gray_from_image};
use crate::io::ros2::msg::{from_cdr, CameraInfo, CompressedImage, Image, Time};
use crate::io::source::{Frame, FrameSource, SourceError};
use crate::vision::image::GrayImage;

/// Raw or compressed images.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageKind {
    /// sensor_msgs/msg/Image.
    Raw,
    /// sensor_msgs/msg/CompressedImage (jpeg, png).
    Compressed,
}

impl ImageKind {
    pub fn of_type(type_name: &str) -> Option<Self> {
        match type_name {
            "sensor_msgs/msg/Image" => Some(ImageKind::Raw),
            "sensor_msgs/msg/CompressedImage" => Some(ImageKind::Compressed),
            _ => None,
        }
    }
}

/// The CameraInfo topic beside an image topic: `/cam/image_raw` and
/// `/cam/image_raw/compressed` both have `/cam/camera_info`.
pub fn camera_info_topic_of(image_topic: &str, kind: ImageKind) -> String {
    let base = match kind {
        ImageKind::Compressed => image_topic.rsplit_once('/').map_or(image_topic, |(b, _)| b),
        ImageKind::Raw => image_topic,
    };
    crate::io::ros2::camera_info_topic(base)
}

/// One image message decoded: the gray pixels and the stamp.
fn decode(kind: ImageKind, data: &[u8], out: &mut GrayImage) -> Result<Time, String> {
    match kind {
        ImageKind::Raw => {
            let msg: Image = from_cdr(data).map_err(|e| format!("a message that is not a sensor_msgs/Image: {e}"))?;
            gray_from_image(&msg, out).map_err(|e| e.to_string())?;
            Ok(msg.header.stamp)
        }
        ImageKind::Compressed => {
            let msg: CompressedImage =
                from_cdr(data).map_err(|e| format!("a message that is not a sensor_msgs/CompressedImage: {e}"))?;
            *out = gray_from_compressed(&msg).map_err(|e| e.to_string())?;
            Ok(msg.header.stamp)
        }
    }
}

/// A bag's image topic, frame by frame.
pub struct BagSource {
    bag: Bag,
    topic: String,
    kind: ImageKind,
    messages: Messages,
    /// The first frame, decoded at open (to say at once when the topic cannot be read).
    first: Option<Frame>,
    index: u64,
    origin_ns: Option<i128>,
    last_time: f64,
    camera_info: Option<CameraInfo>,
    /// Pace frames at the bag's clock from this instant (the first frame's).
    realtime: Option<Option<Instant>>,
    spare: Vec<GrayImage>,
    len: Option<u64>,
}

impl BagSource {
    /// The bag at `path`, its image topic `topic` or the only one; `realtime`: frames at the
    /// bag's own pace (else as fast as they are taken). Reads the first image, so that a topic
    /// vservo cannot read (its encoding) is said here, before anything is written.
    pub fn open(path: &Path, topic: Option<&str>, realtime: bool) -> Result<Self, BagError> {
        let bag = Bag::open(path)?;
        let (t, kind) = bag.image_topic(topic)?;
        let (topic, len) = (t.name.clone(), t.count);
        let info_topic = camera_info_topic_of(&topic, kind);
        let camera_info = match bag.topic(&info_topic) {
            Some(i) if i.type_name == "sensor_msgs/msg/CameraInfo" => match bag.messages(&i.name).next() {
                Some(Ok(m)) => Some(from_cdr::<CameraInfo>(&m.data).map_err(|why| BagError::Unreadable {
                    bag: bag.path.clone(),
                    topic: i.name.clone(),
                    why: format!("a message that is not a sensor_msgs/CameraInfo: {why}"),
                })?),
                Some(Err(e)) => return Err(e),
                None => None,
            },
            _ => None,
        };
        let messages = bag.messages(&topic);
        let mut s = Self {
            bag,
            topic,
            kind,
            messages,
            first: None,
            index: 0,
            origin_ns: None,
            last_time: 0.0,
            camera_info,
            realtime: realtime.then_some(None),
            spare: Vec::new(),
            len,
        };
        let unreadable =
            |s: &Self, why: String| BagError::Unreadable { bag: s.bag.path.clone(), topic: s.topic.clone(), why };
        s.first = match s.read() {
            Ok(Some(f)) => Some(f),
            Ok(None) => return Err(BagError::EmptyTopic { bag: s.bag.path.clone(), topic: s.topic.clone() }),
            Err(SourceError::BadFrame { why, .. }) => return Err(unreadable(&s, format!("its first image: {why}"))),
            Err(SourceError::Stream { why, .. } | SourceError::Damaged { why, .. }) => return Err(unreadable(&s, why)),
            Err(e) => return Err(unreadable(&s, e.to_string())),
        };
        Ok(s)
    }

    /// The bag's CameraInfo for this topic (its first message), if it has one.
    pub fn camera_info(&self) -> Option<&CameraInfo> {
        self.camera_info.as_ref()
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }

    pub fn kind(&self) -> ImageKind {
        self.kind
    }

    pub fn bag(&self) -> &Bag {
        &self.bag
    }

    /// The next message decoded into a frame.
    fn read(&mut self) -> Result<Option<Frame>, SourceError> {
        let m = match self.messages.next() {
            None => return Ok(None),
            Some(Err(e)) => return Err(SourceError::Damaged { name: self.topic.clone(), why: e.to_string() }),
            Some(Ok(m)) => m,
        };
        let k = self.index;
        self.index += 1;
        let mut img = self.spare.pop().unwrap_or_else(|| GrayImage::new(0, 0, 0));
        match decode(self.kind, &m.data, &mut img) {
            Ok(stamp) => {
                let ns = if stamp.is_zero() {
                    m.log_time_ns as i128
                } else {
                    stamp.sec as i128 * 1_000_000_000 + stamp.nanosec as i128
                };
                let origin = *self.origin_ns.get_or_insert(ns);
                self.last_time = (ns - origin) as f64 / 1e9;
                let mut f = Frame::decoded(k, self.last_time, img);
                f.label = format!("{}[{k}]", self.topic);
                Ok(Some(f))
            }
            Err(why) => {
                self.spare.push(img);
                if why.contains("encoding") && k == 0 {
                    return Err(SourceError::Stream { name: self.describe(), why });
                }
                Err(SourceError::BadFrame {
                    index: k,
                    time_secs: self.last_time,
                    label: format!("{}[{k}]", self.topic),
                    why,
                })
            }
        }
    }
}

impl FrameSource for BagSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let f = match self.first.take() {
            Some(f) => Some(f),
            None => self.read()?,
        };
        if let (Some(f), Some(start)) = (&f, &mut self.realtime) {
            let t0 = *start.get_or_insert_with(Instant::now);
            let due = t0 + Duration::from_secs_f64(f.time_secs.max(0.0));
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        Ok(f)
    }

    fn len_hint(&self) -> Option<u64> {
        self.len
    }

    fn describe(&self) -> String {
        format!("rosbag2 {} ({}, {})", self.bag.path.display(), self.topic, self.bag.storage.name())
    }

    fn recycle(&mut self, image: GrayImage) {
        if self.spare.len() < 6 {
            self.spare.push(image);
        }
    }
}
