//! `vsrun --record-bag`: the run as a rosbag2 (MCAP), on its own thread like the JSON lines:
//! each frame's twist (`geometry_msgs/TwistStamped` on the topic the node would publish, with
//! the node's frame id, stamped when issued as the node stamps it), its record
//! (`std_msgs/String`, the JSON line), and, when asked, the gray image (`mono8`) and the
//! plan's camera as `CameraInfo`, logged when the frame was decoded. A zero twist ends it, as
//! the node's last. Every frame is written (the queue is bounded: the run waits for a slow
//! disk rather than leave a frame out); a write that fails stops the recording, said.

use std::path::PathBuf;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use super::SinkReport;
use crate::core::camera::Intrinsics;
use crate::io::bag::{BagError, BagTopic, BagWriter};
use crate::io::ros2::msg::{CameraInfo, Header, Image, StringMsg, Time, Twist, TwistStamped, Vector3};
use crate::run::record::FrameRecord;
use crate::vision::image::GrayImage;

/// What goes into the bag, and on which topics.
#[derive(Clone, Debug)]
pub struct BagRecordSettings {
    pub dir: PathBuf,
    pub twist_topic: String,
    pub twist_frame_id: String,
    pub record_topic: String,
    /// The images too.
    pub images: Option<BagImages>,
}

/// The images' topics and camera.
#[derive(Clone, Debug)]
pub struct BagImages {
    pub image_topic: String,
    pub info_topic: String,
    pub frame_id: String,
    pub camera: Intrinsics,
}

struct Item {
    record: Arc<FrameRecord>,
    image: Option<GrayImage>,
}

/// The bag's writer thread.
pub struct BagSink {
    tx: mpsc::SyncSender<Item>,
    handle: JoinHandle<SinkReport>,
    images: bool,
    recycle: Mutex<Option<mpsc::Sender<GrayImage>>>,
    error: Arc<Mutex<Option<String>>>,
}

fn time_of(unix_s: f64) -> Time {
    let s = unix_s.max(0.0);
    Time { sec: s.floor().min(i32::MAX as f64) as i32, nanosec: ((s - s.floor()) * 1e9).min(999_999_999.0) as u32 }
}

fn ns_of(t: Time) -> u64 {
    t.sec.max(0) as u64 * 1_000_000_000 + t.nanosec as u64
}

/// The plan's camera as a CameraInfo (K; D of the lens model, plumb_bob or rational).
pub fn camera_info_of(c: &Intrinsics, header: Header) -> CameraInfo {
    // K is A of (52), row-major (a right angle's skew term, ~1e-13, written as the 0 it is).
    let a = c.matrix();
    let mut k = [0.0; 9];
    for (i, v) in k.iter_mut().enumerate() {
        let x = a[(i / 3, i % 3)];
        *v = if x.abs() < 1e-9 { 0.0 } else { x };
    }
    let d = c.distortion.coefficients();
    let model = if d.len() > 5 { "rational_polynomial" } else { "plumb_bob" };
    let mut d5 = d.clone();
    d5.resize(if d.len() > 5 { 8 } else { 5 }, 0.0);
    CameraInfo {
        header,
        height: c.height_px,
        width: c.width_px,
        distortion_model: model.into(),
        d: d5,
        k,
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, 0.0, 0.0, 1.0, 0.0],
        ..Default::default()
    }
}

struct Topics {
    twist: BagTopic,
    record: BagTopic,
    image: Option<(BagTopic, BagTopic)>,
}

impl BagSink {
    /// Creates the bag (the folder must not exist) and starts its thread; frames' pixel
    /// buffers go back through `recycle` once written.
    pub fn spawn(settings: BagRecordSettings, recycle: Option<mpsc::Sender<GrayImage>>) -> Result<Self, BagError> {
        let mut w = BagWriter::create(&settings.dir)?;
        let topics = Topics {
            twist: w.topic::<TwistStamped>(&settings.twist_topic)?,
            record: w.topic::<StringMsg>(&settings.record_topic)?,
            image: match &settings.images {
                Some(i) => Some((w.topic::<Image>(&i.image_topic)?, w.topic::<CameraInfo>(&i.info_topic)?)),
                None => None,
            },
        };
        let (tx, rx) = mpsc::sync_channel::<Item>(64);
        let error = Arc::new(Mutex::new(None::<String>));
        let err = error.clone();
        let back = recycle.clone();
        let images = settings.images.is_some();
        let handle = std::thread::Builder::new()
            .name("vservo-bag".into())
            .spawn(move || {
                let mut rep = SinkReport::default();
                let mut w = Some(w);
                let say = |e: BagError| {
                    let why = e.to_string();
                    *err.lock().unwrap_or_else(|p| p.into_inner()) = Some(why.clone());
                    why
                };
                for item in rx {
                    let t0 = std::time::Instant::now();
                    if let Some(writer) = w.as_mut() {
                        if let Err(e) = write_frame(writer, &topics, &settings, &item) {
                            rep.error = Some(format!("{} (stopped at frame {})", say(e), item.record.frame));
                            rep.file_cut = true;
                            w = None;
                        }
                    }
                    rep.busy.add(t0.elapsed());
                    if let (Some(img), Some(b)) = (item.image, &back) {
                        let _ = b.send(img);
                    }
                }
                if let Some(mut writer) = w {
                    // The node's last twist: zero.
                    let stamp = Time::now();
                    let zero = TwistStamped {
                        header: Header { stamp, frame_id: settings.twist_frame_id.clone() },
                        twist: Twist::default(),
                    };
                    let end = writer.write(topics.twist, ns_of(stamp), &zero).and_then(|_| writer.finish());
                    if let Err(e) = end {
                        rep.error = Some(say(e));
                        rep.file_cut = true;
                    }
                }
                rep
            })
            .expect("spawn the bag writer");
        Ok(Self { tx, handle, images, recycle: Mutex::new(recycle), error })
    }

    /// Whether the images go into the bag (the caller hands over a copy of each).
    pub fn wants_images(&self) -> bool {
        self.images
    }

    /// Hands a frame over; waits while 64 frames are queued.
    pub fn send(&self, record: Arc<FrameRecord>, image: Option<GrayImage>) {
        if let Err(mpsc::SendError(item)) = self.tx.send(Item { record, image }) {
            if let (Some(img), Some(b)) = (item.image, &*self.recycle.lock().unwrap_or_else(|p| p.into_inner())) {
                let _ = b.send(img);
            }
        }
    }

    /// Why writing stopped, if it did.
    pub fn error(&self) -> Option<String> {
        self.error.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Closes the bag (its MCAP summary, then metadata.yaml).
    pub fn finish(self) -> SinkReport {
        drop(self.tx);
        self.handle.join().unwrap_or_else(|_| SinkReport {
            error: Some("the bag writer's thread panicked; the bag may be incomplete".into()),
            file_cut: true,
            ..Default::default()
        })
    }
}

fn write_frame(w: &mut BagWriter, topics: &Topics, s: &BagRecordSettings, item: &Item) -> Result<(), BagError> {
    let r = &item.record;
    if let (Some(img), Some((image, info)), Some(i)) = (&item.image, topics.image, &s.images) {
        let stamp = time_of(r.issued_unix_s - r.frame_age_ms / 1e3);
        let header = Header { stamp, frame_id: i.frame_id.clone() };
        let msg = Image {
            header: header.clone(),
            height: img.height,
            width: img.width,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step: img.width,
            data: img.pixels.clone(),
        };
        w.write(image, ns_of(stamp), &msg)?;
        w.write(info, ns_of(stamp), &camera_info_of(&i.camera, header))?;
    }
    let (v, omega) = match &r.command_in {
        Some(c) => (c.v, c.omega),
        None => (r.v, r.omega),
    };
    let stamp = time_of(r.issued_unix_s);
    let twist = TwistStamped {
        header: Header { stamp, frame_id: s.twist_frame_id.clone() },
        twist: Twist { linear: Vector3::from(v), angular: Vector3::from(omega) },
    };
    w.write(topics.twist, ns_of(stamp), &twist)?;
    let data = serde_json::to_string(&**r).map_err(|e| BagError::Write { path: s.dir.clone(), why: e.to_string() })?;
    w.write(topics.record, ns_of(stamp), &StringMsg { data })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::ros2::image::intrinsics_from_info;

    #[test]
    fn the_plan_camera_round_trips_through_camera_info() {
        let mut c = Intrinsics::paper();
        c.distortion = crate::core::distortion::Distortion::from_coefficients(&[-0.2, 0.05, 0.001, 0.0]).unwrap();
        let info = camera_info_of(&c, Header::default());
        let back = intrinsics_from_info(&info).unwrap();
        assert!((back.fu_px - c.fu_px).abs() < 1e-9 && (back.fv_px - c.fv_px).abs() < 1e-9, "{back:?} vs {c:?}");
        assert!((back.skew_angle_rad - c.skew_angle_rad).abs() < 1e-12);
        assert_eq!(back.distortion.coefficients()[..4], c.distortion.coefficients()[..4]);
        assert_eq!(ns_of(time_of(12.5)), 12_500_000_000);
    }
}
