//! Corners from the lab's own detector: christianrauch/apriltag_ros publishes, for every image,
//! an `apriltag_msgs/msg/AprilTagDetectionArray` (christianrauch/apriltag_msgs: `std_msgs/Header
//! header` — the image's —, `AprilTagDetection[] detections`), each detection libapriltag's
//! own (`family`, `id`, `hamming`, `decision_margin`, `centre`, `Point[4] corners`, `float64[9]
//! homography`). With `--ros2-detections TOPIC` these are the frames: no image is read, the
//! plan's tag is picked out of each message and its corners go to the runner exactly as the
//! tracker's do ([`crate::io::source::Detected`]).
//!
//! The corners are mapped to s_1..s_4 in one place, [`corners_from_library`]. A message
//! without the plan's tag (another family or id only, or none at all) is a lost frame, as a
//! frame where vservo's own detector finds no tag; a detection of the plan's tag that cannot
//! be used (a corner that is not a finite number) is an unreadable frame, each kind said once
//! and counted at the end.

use std::collections::BTreeMap;
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nalgebra::Point2;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::{Durability, History};
use ros2_client::{QosProfile, Subscription};

use crate::core::camera::Intrinsics;
use crate::core::target::TagFamily;
use crate::io::notice::Notices;
use crate::io::plan::Plan;
use crate::io::source::{Detected, Frame, FrameSource, SourceError};
use crate::vision::image::GrayImage;
use crate::vision::tag::{Detection, TagCorners};

use super::msg::{AprilTagDetection, AprilTagDetectionArray, AprilTagPoint, CameraInfo};
use super::{camera_qos_for_info, take_camera_info, Ros2Error, Ros2Node, StampClock};

/// libapriltag's corners `p[0..3]` (apriltag_ros copies `apriltag_detection_t::p` into
/// `corners` as it is) → the images of s_1..s_4 in vservo's pixels.
///
/// libapriltag (`apriltag.c`, where it fills `det->p` from the tag's homography) puts p[i]
/// at the tag coordinates (−1, 1), (1, 1), (1, −1), (−1, −1), counter-clockwise as
/// `apriltag.h` says; s_1..s_4 are p[1], p[2], p[3], p[0], the mapping vservo's own detector
/// (`vision::detect`) makes. libapriltag's pixel centres are at half-integers and vservo's at
/// integers: 0.5 px off each coordinate, as there.
pub fn corners_from_library(p: &[AprilTagPoint; 4]) -> [Point2<f64>; 4] {
    let at = |k: usize| Point2::new(p[k].x - 0.5, p[k].y - 0.5);
    [at(1), at(2), at(3), at(0)]
}

/// The tags of the plan: its one tag, or a board's tags, of the plan's family.
#[derive(Clone, Debug, PartialEq)]
pub struct Wanted {
    pub family: TagFamily,
    pub ids: Vec<u32>,
    /// A board plan: every tag of it seen goes to the runner.
    pub board: bool,
}

impl Wanted {
    pub fn of_plan(plan: &Plan) -> Self {
        match &plan.board {
            Some(b) => Self { family: plan.tag.family, ids: b.tags.iter().map(|t| t.id).collect(), board: true },
            None => Self { family: plan.tag.family, ids: vec![plan.tag.id], board: false },
        }
    }

    /// "tag36h11 id 0", "tag36h11 ids 0, 1, 2, 3".
    pub fn name(&self) -> String {
        let ids: Vec<String> = self.ids.iter().map(|i| i.to_string()).collect();
        let s = if ids.len() == 1 { "" } else { "s" };
        format!("{} id{s} {}", self.family.name(), ids.join(", "))
    }

    /// Whether a detection is one of the plan's tags (the family as libapriltag names it,
    /// "tag36h11", or as apriltag_ros's parameter does, "36h11").
    pub fn is_ours(&self, d: &AprilTagDetection) -> bool {
        TagFamily::from_str(&d.family).is_ok_and(|f| f == self.family)
            && u32::try_from(d.id).is_ok_and(|id| self.ids.contains(&id))
    }
}

/// A detection of the plan's tag that cannot be used: its kind (said once, counted) and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Unusable {
    pub kind: String,
    pub why: String,
}

/// One message → the detection the runner takes: the plan's tag found, not found (`others`:
/// the message's other detections) or seen twice; a board's tags seen. A corner of the plan's
/// tag that is not finite makes the message unusable.
pub fn select(msg: &AprilTagDetectionArray, wanted: &Wanted) -> Result<Detected, Unusable> {
    let mut ours = Vec::new();
    for d in msg.detections.iter().filter(|d| wanted.is_ours(d)) {
        if let Some((k, p)) = d.corners.iter().enumerate().find(|(_, p)| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(Unusable {
                kind: "non-finite corner".into(),
                why: format!("{} id {}: corner p[{k}] is ({}, {}), not a point in pixels", d.family, d.id, p.x, p.y),
            });
        }
        ours.push(TagCorners {
            id: d.id as u32,
            hamming: d.hamming.max(0) as u32,
            decision_margin: d.decision_margin,
            corners: corners_from_library(&d.corners),
            refined: false,
            quality: None,
        });
    }
    if wanted.board {
        return Ok(Detected::Tags(ours));
    }
    let others = msg.detections.len() - ours.len();
    Ok(Detected::Tag(match ours.len() {
        0 => Detection::NotFound { others },
        1 => Detection::Found(ours.remove(0)),
        count => Detection::Ambiguous { count },
    }))
}

/// Whether a selection holds the plan's tag (seen twice counts: it was seen).
fn has_ours(d: &Detected) -> bool {
    match d {
        Detected::Tag(Detection::NotFound { .. }) => false,
        Detected::Tag(_) => true,
        Detected::Tags(t) => !t.is_empty(),
    }
}

/// The QoS of the detections' subscription: best effort (apriltag_ros publishes reliable,
/// keep-last 1; a best-effort reader matches reliable and best-effort writers), the newest
/// few kept.
fn detections_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 4 })
}

/// The frames of a run on another detector's corners: `apriltag_msgs/AprilTagDetectionArray`
/// messages, the newest first, each one frame at its `header.stamp` (from the first's); no
/// image. The camera's `CameraInfo`, where a topic is given, is checked against the plan's
/// camera as with images.
pub struct DetectionTopic {
    topic: String,
    sub: Subscription<AprilTagDetectionArray>,
    info: Option<Subscription<CameraInfo>>,
    info_topic: String,
    info_said: bool,
    plan_camera: Intrinsics,
    wanted: Wanted,
    poll: Poll,
    events: Events,
    clock: StampClock,
    index: u64,
    opened: Instant,
    superseded: u64,
    received: bool,
    waiting_said: bool,
    stop: Option<Arc<AtomicBool>>,
    stall_timeout: Duration,
    camera_frame: Arc<Mutex<Option<String>>>,
    notices: Notices,
    /// Since when no message carried the plan's tag (None: the last one did), and whether
    /// that was said (after the stall timeout).
    without_since: Option<Instant>,
    without_said: bool,
    /// What messages without the plan's tag held instead: "family id N" → count.
    seen_instead: BTreeMap<String, u64>,
    messages: u64,
    without: u64,
    /// Unusable detections by kind: (count, the first one's reason).
    unusable: BTreeMap<String, (u64, String)>,
}

impl DetectionTopic {
    /// Subscribes to `topic` and to `info_topic` (None: none; the plan's camera stands).
    pub fn open(
        node: &mut Ros2Node,
        topic: &str,
        info_topic: Option<&str>,
        plan_camera: Intrinsics,
        wanted: Wanted,
        stall_timeout: Duration,
    ) -> Result<Self, Ros2Error> {
        let mut sub = node.subscription::<AprilTagDetectionArray>(topic, detections_qos())?;
        let mut info = match info_topic {
            Some(t) => Some(node.subscription::<CameraInfo>(t, camera_qos_for_info())?),
            None => None,
        };
        let poll = Poll::new().map_err(|e| Ros2Error::Dds { what: "poll".into(), why: e.to_string() })?;
        poll.registry()
            .register(&mut sub, Token(0), Interest::READABLE)
            .map_err(|e| Ros2Error::Dds { what: format!("wait on {topic}"), why: e.to_string() })?;
        if let Some(i) = info.as_mut() {
            poll.registry()
                .register(i, Token(1), Interest::READABLE)
                .map_err(|e| Ros2Error::Dds { what: "wait on camera_info".into(), why: e.to_string() })?;
        }
        Ok(Self {
            topic: node.settings.resolve(topic),
            sub,
            info,
            info_topic: info_topic.unwrap_or_default().to_string(),
            info_said: false,
            plan_camera,
            wanted,
            poll,
            events: Events::with_capacity(16),
            clock: StampClock::default(),
            index: 0,
            opened: Instant::now(),
            superseded: 0,
            received: false,
            waiting_said: false,
            stop: None,
            stall_timeout,
            camera_frame: node.camera_frame.clone(),
            notices: node.notices.clone(),
            without_since: None,
            without_said: false,
            seen_instead: BTreeMap::new(),
            messages: 0,
            without: 0,
            unusable: BTreeMap::new(),
        })
    }

    fn stopped(&self) -> bool {
        self.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed))
    }

    /// A frame's message without the plan's tag or with it: counted, and a run of them
    /// longer than the stall timeout said once (and its end).
    fn note(&mut self, msg: &AprilTagDetectionArray, ours: bool) {
        if ours {
            if self.without_since.take().is_some() && std::mem::take(&mut self.without_said) {
                self.notices.info(format!("{}: {} detected again", self.topic, self.wanted.name()));
            }
            return;
        }
        self.without += 1;
        for d in &msg.detections {
            *self.seen_instead.entry(format!("{} id {}", d.family, d.id)).or_insert(0) += 1;
        }
        let since = *self.without_since.get_or_insert_with(Instant::now);
        if !self.without_said && since.elapsed() >= self.stall_timeout {
            self.without_said = true;
            let seen: Vec<String> = msg.detections.iter().map(|d| format!("{} id {}", d.family, d.id)).collect();
            let seen = if seen.is_empty() { "no tag".to_string() } else { seen.join(", ") };
            self.notices.warn(format!(
                "{}: no detection of {} for {:.1} s (--stall-timeout); the detector sees {seen}: \
                 lost frames, commands zero until it is seen",
                self.topic,
                self.wanted.name(),
                since.elapsed().as_secs_f64()
            ));
        }
    }

    /// A message whose detection of the plan's tag cannot be used: counted, said the first
    /// time of its kind; the lost frame to hand on.
    fn unusable(&mut self, u: Unusable, t: f64) -> SourceError {
        let entry = self.unusable.entry(u.kind.clone()).or_insert((0, u.why.clone()));
        entry.0 += 1;
        if entry.0 == 1 {
            self.notices.warn(format!(
                "{}: the first unusable detection of its kind ({}): {}; detections like it are lost frames too, counted at the end",
                self.topic, u.kind, u.why
            ));
        }
        let k = self.index;
        self.index += 1;
        SourceError::BadFrame { index: k, time_secs: t, label: self.topic.clone(), why: u.why }
    }
}

impl Drop for DetectionTopic {
    /// What the messages held, said once at the end.
    fn drop(&mut self) {
        if self.messages == 0 {
            return;
        }
        let mut line = format!(
            "{}: {} detection messages, {} without {}",
            self.topic,
            self.messages,
            self.without,
            self.wanted.name()
        );
        if self.without > 0 {
            let seen: Vec<String> = self.seen_instead.iter().map(|(k, n)| format!("{n} × {k}")).collect();
            line += &format!(
                " (lost frames; seen instead: {})",
                if seen.is_empty() { "nothing".to_string() } else { seen.join(", ") }
            );
        }
        if !self.unusable.is_empty() {
            let n: u64 = self.unusable.values().map(|(n, _)| n).sum();
            let kinds: Vec<String> = self.unusable.iter().map(|(k, (n, _))| format!("{n} × {k}")).collect();
            line += &format!(", {n} unusable (lost frames): {}", kinds.join(", "));
        }
        self.notices.info(line);
    }
}

impl FrameSource for DetectionTopic {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        loop {
            if self.stopped() {
                return Ok(None);
            }
            if let Some(sub) = &self.info {
                take_camera_info(sub, &mut self.info_said, &self.info_topic, &self.plan_camera, &self.notices)?;
            }
            // The newest message; older ones are passed over (a live detector).
            let mut newest = None;
            loop {
                match self.sub.take() {
                    Ok(Some((m, _))) => self.superseded += newest.replace(m).is_some() as u64,
                    Ok(None) => break,
                    Err(e) => {
                        let why = format!(
                            "a message that does not decode as apriltag_msgs/msg/AprilTagDetectionArray: {e:?}"
                        );
                        let t = self.clock.time_of(&Default::default());
                        return Err(self.unusable(Unusable { kind: "undecodable message".into(), why }, t));
                    }
                }
            }
            if let Some(msg) = newest {
                let t = self.clock.time_of(&msg.header);
                self.received = true;
                self.messages += 1;
                if !msg.header.frame_id.is_empty() {
                    let mut f = self.camera_frame.lock().unwrap_or_else(|e| e.into_inner());
                    if f.as_deref() != Some(msg.header.frame_id.as_str()) {
                        *f = Some(msg.header.frame_id.clone());
                    }
                }
                return match select(&msg, &self.wanted) {
                    Ok(detected) => {
                        self.note(&msg, has_ours(&detected));
                        let k = self.index;
                        self.index += 1;
                        Ok(Some(Frame { detected: Some(detected), ..Frame::decoded(k, t, GrayImage::new(0, 0, 0)) }))
                    }
                    Err(u) => Err(self.unusable(u, t)),
                };
            }
            if !self.received && !self.waiting_said && self.opened.elapsed() > Duration::from_secs(2) {
                self.waiting_said = true;
                self.notices.info(format!("waiting for detections on {} (nothing received in 2 s)", self.topic));
            }
            let _ = self.poll.poll(&mut self.events, Some(Duration::from_millis(20)));
        }
    }

    fn dropped(&self) -> u64 {
        self.superseded
    }

    fn describe(&self) -> String {
        format!("ROS 2 topic {} (apriltag_msgs/msg/AprilTagDetectionArray, {})", self.topic, self.wanted.name())
    }

    fn stop_flag(&mut self, stop: Arc<AtomicBool>) {
        self.stop = Some(stop);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::target::Target;

    fn det(family: &str, id: i32, corners: [AprilTagPoint; 4]) -> AprilTagDetection {
        AprilTagDetection { family: family.into(), id, corners, ..Default::default() }
    }

    /// A tag seen face-on, its centre at (cu, cv) and its half-side `h` px, with image axes
    /// along the plan's target axes (x right, y down; s_1..s_4 from `core::target`).
    fn face_on(cu: f64, cv: f64, h: f64) -> ([Point2<f64>; 4], [AprilTagPoint; 4]) {
        let s = Target::square(2.0 * h).points;
        let seen: Vec<Point2<f64>> = s.iter().map(|p| Point2::new(cu + p.x, cv + p.y)).collect();
        // libapriltag's p[i] at its tag coordinates (tx, ty) = (−1, 1), (1, 1), (1, −1),
        // (−1, −1): the target's (x, y) = (h·tx, −h·ty) (libapriltag's tag y is the target's
        // −y: apriltag.c flips y between the quad and the tag), pixel centres at half-integers.
        let lib = [(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]
            .map(|(tx, ty): (f64, f64)| AprilTagPoint { x: cu + h * tx + 0.5, y: cv - h * ty + 0.5 });
        ([seen[0], seen[1], seen[2], seen[3]], lib)
    }

    #[test]
    fn libapriltags_corners_map_to_s1_to_s4_in_vservos_pixels() {
        let (want, lib) = face_on(320.0, 240.0, 50.0);
        let got = corners_from_library(&lib);
        for k in 0..4 {
            assert!((got[k] - want[k]).norm() < 1e-12, "s_{}: {} against {}", k + 1, got[k], want[k]);
        }
        // And as written in the order itself: p[1], p[2], p[3], p[0], less half a pixel.
        let p = [(1.5, 2.5), (3.5, 4.5), (5.5, 6.5), (7.5, 8.5)].map(|(x, y)| AprilTagPoint { x, y });
        let s = corners_from_library(&p);
        assert_eq!(s, [Point2::new(3.0, 4.0), Point2::new(5.0, 6.0), Point2::new(7.0, 8.0), Point2::new(1.0, 2.0)]);
    }

    #[test]
    fn the_plans_tag_is_picked_out_of_a_message_others_ignored() {
        let wanted = Wanted { family: TagFamily::Tag36h11, ids: vec![0], board: false };
        let (want, lib) = face_on(100.0, 80.0, 20.0);
        let (_, other) = face_on(300.0, 80.0, 20.0);
        let msg = |d: Vec<AprilTagDetection>| AprilTagDetectionArray { detections: d, ..Default::default() };
        // Ours among another id and another family of the same id.
        let m = msg(vec![det("tag36h11", 1, other), det("tagStandard41h12", 0, other), det("tag36h11", 0, lib)]);
        match select(&m, &wanted).unwrap() {
            Detected::Tag(Detection::Found(t)) => {
                assert_eq!(t.id, 0);
                assert_eq!(t.corners, want);
            }
            d => panic!("{d:?}"),
        }
        // apriltag_ros's parameter spelling of the family is the same family.
        assert!(wanted.is_ours(&det("36h11", 0, lib)));
        // Others only: not found, with how many others; none at all: not found.
        let m = msg(vec![det("tag36h11", 1, other), det("tagStandard41h12", 0, lib)]);
        assert_eq!(select(&m, &wanted).unwrap(), Detected::Tag(Detection::NotFound { others: 2 }));
        assert_eq!(select(&msg(vec![]), &wanted).unwrap(), Detected::Tag(Detection::NotFound { others: 0 }));
        assert!(!wanted.is_ours(&det("tag36h11", -1, lib)));
        // Twice: ambiguous.
        let m = msg(vec![det("tag36h11", 0, lib), det("tag36h11", 0, other)]);
        assert_eq!(select(&m, &wanted).unwrap(), Detected::Tag(Detection::Ambiguous { count: 2 }));
        // A NaN corner of ours is unusable; of another tag, ignored.
        let mut bad = lib;
        bad[2].y = f64::NAN;
        let u = select(&msg(vec![det("tag36h11", 0, bad)]), &wanted).unwrap_err();
        assert_eq!(u.kind, "non-finite corner");
        assert!(u.why.contains("p[2]"), "{}", u.why);
        assert!(select(&msg(vec![det("tag36h11", 5, bad), det("tag36h11", 0, lib)]), &wanted).is_ok());
        // A board: every tag of it seen, in the message's order.
        let board = Wanted { family: TagFamily::Tag36h11, ids: vec![0, 1, 2, 3], board: true };
        match select(&msg(vec![det("tag36h11", 2, other), det("tag36h11", 9, lib), det("tag36h11", 0, lib)]), &board)
            .unwrap()
        {
            Detected::Tags(t) => assert_eq!(t.iter().map(|t| t.id).collect::<Vec<_>>(), [2, 0]),
            d => panic!("{d:?}"),
        }
        assert_eq!(board.name(), "tag36h11 ids 0, 1, 2, 3");
    }
}
