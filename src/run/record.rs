//! The record of one frame (its JSON line): what the runner measured and commanded, and
//! what the pipeline alone knows (how the tag was searched, a stall's end, the logger's
//! warnings, the issue time) added through the methods here. Every field is documented in
//! docs/formats.md. Never touches: OpenCV, Rerun.

use std::time::Instant;

use nalgebra::{Point2, Vector3};
use serde::Serialize;

use crate::core::geometry::homography::Candidate;
use crate::core::robot::RobotTwist;
use crate::vision::tag::{Fallback, FoundBy};

/// What the controller did with a frame (the record's `status`, in JSON "tracking",
/// "holding" or "lost"). The adaptive estimates do not move unless tracking.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Measured and commanded.
    Tracking,
    /// No measurement (tag not found, frame unreadable or homography failed), the last
    /// command held (`hold_frames`).
    Holding,
    /// No measurement, zero command.
    Lost,
    /// Disabled from outside (ROS 2's `set_enabled` false): zero command, the estimates
    /// held, the plan's clock stopped.
    Paused,
}

/// The estimates a run starts from, and why those.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct InitialEstimates {
    pub z1_star: f64,
    pub s1: Vector3<f64>,
    pub from: String,
}

/// One tag's corners in a frame: whose they are and what chose them
/// ([`crate::vision::tag::choose`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TagCornerSource {
    pub id: u32,
    /// "refined" (the edge fits'), "blend" or "library" (libapriltag's).
    pub used: crate::vision::tag::CornerSource,
    /// The edge fits' weight in the corners (1 refined, 0 libapriltag's).
    pub weight: f64,
    /// How the edge fits went (absent when they declined: too few clean edge points, or a
    /// corner that would have moved over 1.5 px; or when refinement is off).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub fit: Option<crate::vision::corners::EdgeFit>,
}

impl TagCornerSource {
    pub fn of(tc: &crate::vision::tag::TagCorners) -> Self {
        match &tc.quality {
            Some(q) => Self { id: tc.id, used: q.used, weight: q.weight, fit: Some(q.fit) },
            None => Self { id: tc.id, used: crate::vision::tag::CornerSource::Library, weight: 0.0, fit: None },
        }
    }
}

/// What one frame produced (also the JSON-lines record).
#[derive(Clone, Debug, Serialize)]
pub struct FrameRecord {
    /// The frame's time on its source's clock, seconds: the container's timestamp, the
    /// plant's `XTIME`, k / rate, or the wall clock since a live camera opened.
    pub time_secs: f64,
    pub frame: u64,
    /// When this command was issued (handed to the outputs), seconds since the Unix epoch on
    /// this machine's clock: a driver drops commands older than its timeout
    /// (now − issued_unix_s).
    pub issued_unix_s: f64,
    /// From the frame received (decoded, read from the pipe, or rendered) to the command
    /// issued, milliseconds.
    pub frame_age_ms: f64,
    pub status: Status,
    pub reason: Option<String>,
    /// The time step the controller integrated over (s).
    pub dt_secs: f64,
    /// Why the time step was bounded (a non-positive step, or a gap of many frame periods).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt_bounded: Option<String>,
    /// After the plan's end: the desired held at its final value, zero feed-forward.
    pub past_plan_end: bool,
    /// The frame could not be read or decoded (a lost frame; `reason` says why).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub unreadable: bool,
    /// No frame: the live source stalled (`reason` says for how long so far); this record
    /// carries the zero command sent meanwhile. Its `frame` is the source's next index.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub stalled: bool,
    /// The first frame after a stall: how long the stall lasted (from the frame before it to
    /// this one), seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub after_stall_secs: Option<f64>,
    /// Measured corners after noise and filter, as the lens images them (serialized as
    /// [u, v] pairs, like all vectors here).
    pub corners: Option<Vec<Point2<f64>>>,
    /// The same corners as ideal pinhole pixels (distortion removed): what the homography
    /// used. Only for cameras with distortion (else equal to `corners`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub corners_ideal: Option<Vec<Point2<f64>>>,
    pub desired_corners: Vec<Point2<f64>>,
    /// A board plan: the ids of the tags seen (their corners measured; the others' completed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tags_used: Option<Vec<u32>>,
    /// Per tag measured, whose corners these are — the edge fits', libapriltag's or a blend —
    /// and the quality of the fits that chose them (absent for exact points).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub corners_from: Option<Vec<TagCornerSource>>,
    /// G (15), the projective homography from the reference corners to these, with
    /// ‖G‖_F = 1 and g_33 ≥ 0 (when tracking).
    pub g: Option<nalgebra::Matrix3<f64>>,
    pub e_v: Option<Vector3<f64>>,
    pub e_omega: Option<Vector3<f64>>,
    pub v: Vector3<f64>,
    pub omega: Vector3<f64>,
    /// The same command in the robot frame asked for (`--command-frame`; absent for the
    /// paper's), converted with this frame's R = R̄ R* (the last measured one while holding).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub command_in: Option<RobotTwist>,
    pub z1_star_hat: f64,
    /// The first record of a run (and after a restart): the initial estimates and where they
    /// came from.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_estimates: Option<InitialEstimates>,
    pub s1_hat: Vector3<f64>,
    /// Every physically valid decomposition of G (R̄, x̄_h, n*) and which one was chosen, why.
    pub candidates: Vec<Candidate>,
    pub choice: Option<crate::core::geometry::homography::Choice>,
    /// What the controller used: p_1, α_1 (10), Θ (19) and R̄ — with a known n* the chosen
    /// candidate refined with the normal held fixed, so it may differ from `candidates`.
    pub measurement: Option<crate::core::control::Measurement>,
    /// The target's pose reconstructed from this frame, when the plan knows the reference
    /// pose (R* and x_f* by planar PnP): R = R̄ R* (5), m̄_1 = (z_1*/α_1) m_1 (10),
    /// x_f = m̄_1 − R s_1 (3).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pose_estimate: Option<crate::io::plan::PoseEstimate>,
    /// How the tag was looked for: "window" (around the predicted quad) or "full" (frame).
    pub found_by: Option<FoundBy>,
    /// The window searched first, `[u0, v0, width, height]` in pixels (its top-left pixel's
    /// outer corner at (u0 − ½, v0 − ½)), when there was one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub window: Option<[f64; 4]>,
    /// Why the full frame was searched.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fallback: Option<Fallback>,
    /// Something the run could not do as asked, said once on the frame where it happened.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
    /// Synthetic runs: the true pose and the true tracking errors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<crate::sim::scenario::TrackingTruth>,
}

impl FrameRecord {
    /// How the tag was looked for: the search, its window (in the camera's pixels, `shift`
    /// being the margin of a larger rendering it was searched on) and why the full frame was.
    pub fn searched(&mut self, found_by: FoundBy, window: Option<[f64; 4]>, shift: f64, fallback: Option<Fallback>) {
        self.found_by = Some(found_by);
        self.window = window.map(|[u, v, w, h]| [u - shift, v - shift, w, h]);
        self.fallback = fallback;
    }

    /// No frame came: the live source stalled (not a frame that could not be read).
    pub fn stalled_source(&mut self) {
        (self.unreadable, self.stalled) = (false, true);
    }

    /// The first frame after a live source stalled: how long the stall lasted.
    pub fn after_stall(&mut self, secs: Option<f64>) {
        self.after_stall_secs = secs;
    }

    /// Why a paused frame is paused, when something other than `set_enabled` holds it.
    pub fn held_because(&mut self, reason: String) {
        self.reason = Some(reason);
    }

    /// A warning said with this frame (joined to one already there).
    pub fn warn(&mut self, m: String) {
        self.warning = Some(match self.warning.take() {
            Some(w) => format!("{w}; {m}"),
            None => m,
        });
    }

    /// Synthetic runs: the true pose and tracking errors at this frame.
    pub fn with_truth(&mut self, truth: Option<crate::sim::scenario::TrackingTruth>) {
        self.truth = truth;
    }

    /// Handed to the outputs now: the issue time and the frame's age since `decoded_at`.
    pub fn issued(&mut self, decoded_at: Instant) {
        self.issued_unix_s =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
        self.frame_age_ms = decoded_at.elapsed().as_secs_f64() * 1e3;
    }
}
