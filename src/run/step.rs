//! One frame of `vsrun`: detected corners → (noise, filter) → homography against the plan's
//! reference → e_v, e_ω → the fixed-camera (28)–(31) or camera-in-hand (47)–(49) command,
//! with velocity limits and a hold when the tag is lost. Never touches: OpenCV, Rerun.

use nalgebra::{Point2, Rotation3, Vector3};

use crate::core::control::Configuration;
use crate::core::control::{CameraInHand, Command, Estimates, FixedCamera};
use crate::core::filter::Butterworth3;
use crate::core::geometry::homography::{Candidate, NormalFit, Prior};
use crate::core::geometry::normal_from_r_star;
use crate::core::hold::{self, Hold};
use crate::core::measure::measure;
use crate::core::rng::Rng;
use crate::core::robot::{CommandFrame, RobotTwist};
use crate::io::plan::Plan;
pub use crate::run::record::{FrameRecord, InitialEstimates, Status, TagCornerSource};
use crate::run::settings::{FilterOn, RunSettings};
use crate::vision::tag::Detection;

/// A time step longer than this many frame periods (dropped frames, a camera clock that
/// jumped) is bounded to it before it enters the adaptive update laws (30), (31), (49).
pub const MAX_STEP_PERIODS: f64 = 5.0;

/// Time steps whose median is the frame period.
const STEPS_KEPT: usize = 31;

pub struct Runner {
    pub plan: Plan,
    pub settings: RunSettings,
    pub estimates: Estimates,
    fixed: FixedCamera,
    in_hand: CameraInHand,
    prior_normal: nalgebra::Unit<Vector3<f64>>,
    /// Pixels for the plan's n*; Frobenius for a normal from a coarse R* override.
    normal_fit: NormalFit,
    prev_theta: Option<Vector3<f64>>,
    prev_cand: Option<Candidate>,
    filter: Option<Butterworth3>,
    /// The filter asked for could not be made (e.g. a cutoff above the stream's Nyquist
    /// rate): said once, in that frame's record, and the run goes on unfiltered.
    filter_refused: bool,
    /// `FilterOn::Command`: the corners (ideal pixels) predicted for the next frame.
    predicted: Option<Vec<Point2<f64>>>,
    rng: Rng,
    last_time: Option<f64>,
    /// Recent positive time steps (their median is the frame period).
    steps: std::collections::VecDeque<f64>,
    last_command: Option<Command>,
    /// Frames since the last tracked one.
    lost_streak: u32,
    /// R = R̄ R* (5) of the last measurement (converts commands to the robot's frames).
    last_r: Rotation3<f64>,
    /// The command last sent (v, ω), for the rate limits; zero before the first.
    sent: (Vector3<f64>, Vector3<f64>),
    /// The time of the runner's first command (the soft start counts from it).
    first_time: Option<f64>,
    /// The settings' hold made definite for the command frame.
    hold: Hold,
    /// Time spent on the hold's correction and the limits since last taken (the profile).
    hold_limits_time: std::time::Duration,
}

/// `v` moved towards `target` by at most `max_step` (the whole way when it is infinite).
fn rate_limited(from: Vector3<f64>, target: Vector3<f64>, max_step: f64) -> Vector3<f64> {
    let d = target - from;
    let n = d.norm();
    if max_step.is_finite() && n > max_step {
        from + d * (max_step / n)
    } else {
        target
    }
}

impl Command {
    /// No motion, no adaptation.
    fn zero() -> Self {
        Self {
            v: Vector3::zeros(),
            omega: Vector3::zeros(),
            e_v: Vector3::zeros(),
            e_omega: Vector3::zeros(),
            z1_star_rate: 0.0,
            s1_rate: Vector3::zeros(),
        }
    }
}

fn clamp_norm(v: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = v.norm();
    if max.is_finite() && n > max {
        v * (max / n)
    } else {
        v
    }
}

impl Runner {
    pub fn new(plan: Plan, settings: RunSettings) -> Self {
        let r_star = settings.r_star_override.unwrap_or(plan.reference.r_star);
        let x = plan.reference.x_f_star.unwrap_or(Vector3::new(0.0, 0.0, 1.0));
        let prior_normal =
            if settings.r_star_override.is_some() { normal_from_r_star(&r_star, &x) } else { plan.reference.n_star };
        // A normal from an override is a guess (the paper's coarse R* is 10° off n*): a fit
        // in pixels would force the corners onto the wrong plane (9.9° RMS rotation error
        // in the coarse-R* noise case, 3.6° with the Frobenius fit).
        let normal_fit = settings.normal_fit.unwrap_or(if settings.r_star_override.is_some() {
            NormalFit::Frobenius
        } else {
            NormalFit::Pixels
        });
        let fixed = FixedCamera { camera: plan.camera, gains: settings.gains, r_star };
        let in_hand = CameraInHand { camera: plan.camera, gains: settings.gains };
        // vsrun refuses a hold the command frame cannot have before it gets here.
        let hold = settings.hold.resolve(settings.configuration, settings.command_frame).unwrap_or(Hold::Body);
        Self {
            hold,
            hold_limits_time: std::time::Duration::ZERO,
            estimates: settings.initial_estimates,
            rng: Rng::new(settings.seed),
            fixed,
            in_hand,
            prior_normal,
            normal_fit,
            prev_theta: None,
            prev_cand: None,
            filter: None,
            filter_refused: false,
            predicted: None,
            last_time: None,
            steps: std::collections::VecDeque::with_capacity(STEPS_KEPT + 1),
            last_command: None,
            lost_streak: 0,
            last_r: r_star,
            sent: (Vector3::zeros(), Vector3::zeros()),
            first_time: None,
            plan,
            settings,
        }
    }

    /// The frame period: the median of the recent positive time steps (1/30 s before any).
    /// Time spent on the hold's correction and the command's limits (a measured frame's
    /// last steps) since last taken: zero for frames without a measurement.
    pub fn take_hold_limits_time(&mut self) -> std::time::Duration {
        std::mem::take(&mut self.hold_limits_time)
    }

    pub fn period(&self) -> f64 {
        let n = self.steps.len();
        if n == 0 {
            return 1.0 / 30.0;
        }
        // On the stack: this runs every frame.
        let mut v = [0.0f64; STEPS_KEPT];
        for (d, s) in v.iter_mut().zip(&self.steps) {
            *d = *s;
        }
        *v[..n].select_nth_unstable_by(n / 2, f64::total_cmp).1
    }

    /// The time step since the previous frame, bounded to (0, MAX_STEP_PERIODS periods],
    /// and why it was bounded.
    fn time_step(&mut self, t: f64) -> (f64, Option<String>) {
        let prev = self.last_time.replace(t);
        let Some(p) = prev else { return (self.period(), None) };
        let dt = t - p;
        let period = self.period();
        if !(dt > 0.0) {
            return (
                period,
                Some(format!("time step {dt:.6} s is not positive: {period:.6} s (the frame period) used")),
            );
        }
        if self.steps.len() == STEPS_KEPT {
            self.steps.pop_front();
        }
        self.steps.push_back(dt);
        let max = MAX_STEP_PERIODS * period;
        if dt > max && self.steps.len() > 1 {
            return (
                max,
                Some(format!("time step {dt:.4} s is {:.1} frame periods: bounded to {max:.4} s", dt / period)),
            );
        }
        (dt, None)
    }

    /// The corners `now` (ideal pixels) one frame period later: moved by the image motion
    /// of the target's points when the pose `pose` is moved by the command `c` held (the
    /// plant's own model: T ← T Δ for the fixed camera, Δ⁻¹ T in hand). Only the motion is
    /// taken from the model, so the plan's own small errors in x_f*, R* and the tag's size
    /// (which put the model's corners ~0.5 px off the measured ones) do not enter.
    fn predict_corners(
        &self,
        now: &[Point2<f64>],
        pose: &crate::io::plan::PoseEstimate,
        c: &Command,
    ) -> Option<Vec<Point2<f64>>> {
        let points = self.plan.target().points;
        let before = nalgebra::Isometry3::new(pose.x_f, pose.rotation_vector);
        let mut plant = crate::sim::Plant::new(before, self.settings.configuration);
        plant.step(&c.v, &c.omega, self.period());
        let cam = &self.plan.camera;
        points
            .iter()
            .zip(now)
            .map(|(s, p)| {
                let s = nalgebra::Point3::from(*s);
                Some(p + (cam.project(&(plant.cam_from_target * s).coords)? - cam.project(&(before * s).coords)?))
            })
            .collect()
    }

    /// The law's command within the limits: the soft start's ramp, the speed limits, then
    /// the rate limits against the command last sent.
    fn limited(&mut self, v: Vector3<f64>, omega: Vector3<f64>, t: f64, dt: f64) -> (Vector3<f64>, Vector3<f64>) {
        let s = &self.settings;
        let t0 = *self.first_time.get_or_insert(t);
        let ramp = if s.soft_start_secs > 0.0 { ((t - t0) / s.soft_start_secs).clamp(0.0, 1.0) } else { 1.0 };
        let v = clamp_norm(v * ramp, s.v_max);
        let omega = clamp_norm(omega * ramp, s.omega_max);
        let v = rate_limited(self.sent.0, v, s.a_max * dt);
        let omega = rate_limited(self.sent.1, omega, s.alpha_max * dt);
        self.sent = (v, omega);
        (v, omega)
    }

    /// No measurement this frame: hold the last command for `hold_frames` frames, then zero.
    fn without_measurement(&mut self, mut rec: FrameRecord, reason: String) -> (FrameRecord, Command) {
        self.lost_streak += 1;
        self.predicted = None;
        rec.reason = Some(reason);
        let zero = Command::zero();
        match self.last_command {
            Some(c) if self.lost_streak <= self.settings.hold_frames => {
                self.sent = (c.v, c.omega);
                rec.status = Status::Holding;
                rec.v = c.v;
                rec.omega = c.omega;
                rec.command_in = self.in_robot_frame(&c);
                (rec, Command { z1_star_rate: 0.0, s1_rate: Vector3::zeros(), ..c })
            }
            _ => {
                self.sent = (Vector3::zeros(), Vector3::zeros());
                rec.status = Status::Lost;
                rec.command_in = self.in_robot_frame(&zero);
                (rec, zero)
            }
        }
    }

    /// The command in the robot frame of the settings (none for the paper's).
    fn in_robot_frame(&self, c: &Command) -> Option<RobotTwist> {
        let s = &self.settings;
        (s.command_frame != CommandFrame::Paper).then(|| {
            let twist = crate::core::robot::to_frame(
                s.configuration,
                s.command_frame,
                &s.mounting,
                &c.v,
                &c.omega,
                &self.last_r,
            );
            match self.hold {
                Hold::Spatial => hold::spatial(&twist, &s.mounting, &self.last_r, &self.estimates, self.period()),
                _ => twist,
            }
        })
    }

    /// A frame's record before its measurement: time step, desired corners, estimates.
    fn begin(&mut self, frame: u64, t: f64) -> FrameRecord {
        let first = self.last_time.is_none();
        let (dt, dt_bounded) = self.time_step(t);
        FrameRecord {
            time_secs: t,
            frame,
            warning: None,
            // Stamped when the command is handed to the outputs.
            issued_unix_s: 0.0,
            frame_age_ms: 0.0,
            status: Status::Lost,
            reason: None,
            dt_secs: dt,
            dt_bounded,
            past_plan_end: t > self.plan.trajectory.end() + 1e-9,
            unreadable: false,
            stalled: false,
            after_stall_secs: None,
            corners: None,
            corners_ideal: None,
            desired_corners: self.plan.desired_corners(t),
            tags_used: None,
            corners_from: None,
            g: None,
            e_v: None,
            e_omega: None,
            v: Vector3::zeros(),
            omega: Vector3::zeros(),
            command_in: None,
            z1_star_hat: self.estimates.z1_star,
            initial_estimates: first.then(|| InitialEstimates {
                z1_star: self.settings.initial_estimates.z1_star,
                s1: self.settings.initial_estimates.s1,
                from: self.settings.initial_from.clone(),
            }),
            s1_hat: self.estimates.s1,
            candidates: Vec::new(),
            choice: None,
            measurement: None,
            pose_estimate: None,
            found_by: None,
            window: None,
            fallback: None,
            truth: None,
        }
    }

    /// A frame that could not be read or decoded: a lost frame (the lost-tag policy's
    /// command), its record saying why.
    pub fn step_unreadable(&mut self, frame: u64, t: f64, why: String) -> (FrameRecord, Command) {
        let mut rec = self.begin(frame, t);
        rec.unreadable = true;
        self.without_measurement(rec, why)
    }

    /// A frame while the controller is disabled: zero command, the estimates held, and no
    /// command to hold afterwards (a resumed run starts from its next measurement).
    pub fn step_paused(&mut self, frame: u64, t: f64) -> (FrameRecord, Command) {
        let mut rec = self.begin(frame, t);
        rec.status = Status::Paused;
        rec.reason = Some("paused (disabled from outside)".into());
        self.last_command = None;
        self.sent = (Vector3::zeros(), Vector3::zeros());
        self.predicted = None;
        let zero = Command::zero();
        rec.command_in = self.in_robot_frame(&zero);
        (rec, zero)
    }

    /// Processes one frame's detection at time `t` (seconds since the run started).
    pub fn step(&mut self, frame: u64, t: f64, detection: &Detection) -> (FrameRecord, Command) {
        let mut rec = self.begin(frame, t);
        let corners = match detection {
            Detection::Found(tc) => {
                rec.corners_from = Some(vec![TagCornerSource::of(tc)]);
                tc.corners.iter().copied().enumerate().collect()
            }
            Detection::NotFound { others } => {
                return self.without_measurement(rec, format!("tag not found ({others} other tags)"))
            }
            Detection::Ambiguous { count } => {
                return self.without_measurement(rec, format!("tag id seen {count} times"))
            }
        };
        self.step_points(rec, corners)
    }

    /// Ideal features: every target point's exact pixel, in the plan's order (None: a point
    /// is behind the camera).
    pub fn step_exact(&mut self, frame: u64, t: f64, points: Option<&[Point2<f64>]>) -> (FrameRecord, Command) {
        let mut rec = self.begin(frame, t);
        match points {
            Some(p) if p.len() == self.plan.reference.corners.len() => {
                rec.tags_used = self.plan.board.as_ref().map(|b| {
                    let mut ids: Vec<u32> = b.tags.iter().map(|t| t.id).collect();
                    ids.sort_unstable();
                    ids
                });
                self.step_points(rec, p.iter().copied().enumerate().collect())
            }
            Some(p) => self.without_measurement(
                rec,
                format!("{} exact points for the plan's {}", p.len(), self.plan.reference.corners.len()),
            ),
            None => self.without_measurement(rec, "a target point is behind the camera".into()),
        }
    }

    /// A board plan's frame: every detected tag of the board (others are ignored; a tag seen
    /// twice makes the frame ambiguous). At least one tag must be seen.
    pub fn step_tags(&mut self, frame: u64, t: f64, tags: &[crate::vision::tag::TagCorners]) -> (FrameRecord, Command) {
        let mut rec = self.begin(frame, t);
        let Some(board) = &self.plan.board else { return self.without_measurement(rec, "not a board plan".into()) };
        let found: Vec<(u32, [Point2<f64>; 4])> = tags.iter().map(|t| (t.id, t.corners)).collect();
        let view = match board.match_tags(&found) {
            Ok(v) => v,
            Err(e) => return self.without_measurement(rec, e.to_string()),
        };
        let mut sources: Vec<TagCornerSource> = view.used.iter().map(|&n| TagCornerSource::of(&tags[n])).collect();
        sources.sort_by_key(|s| s.id);
        rec.tags_used = Some(view.ids);
        rec.corners_from = Some(sources);
        let seen = view.seen;
        self.step_points(rec, seen)
    }

    /// The desired signals for a frame at `t` whose command is held for `dt` (zero-order hold):
    /// the feed-forward rates ṗ_ed, Θ̇_d taken `feedforward_lead` periods ahead (½: their mean
    /// over the hold to second order), p_ed and Θ_d at the frame's own time (Remark 3).
    fn desired_at(&self, t: f64, dt: f64) -> crate::core::control::Desired {
        let mut desired = self.plan.trajectory.at(t);
        if self.settings.feedforward_lead != 0.0 {
            let ahead = self.plan.trajectory.at(t + self.settings.feedforward_lead * dt);
            desired.p_ed_dot = ahead.p_ed_dot;
            desired.theta_d_dot = ahead.theta_d_dot;
        }
        desired
    }

    /// Whether the filter is the observer on the command (`--filter-on command`, which needs the
    /// plan's x_f* to predict from).
    fn observing(&self) -> bool {
        self.settings.filter_on == FilterOn::Command
            && self.settings.filter_cutoff_rad_s.is_some()
            && self.plan.reference.x_f_star.is_some()
    }

    /// The filter on the image data (ideal pixels): the observer on the command, or the
    /// Butterworth on the residual against the plan's desired corners or on the corners.
    fn filter_corners(&mut self, mut pts: Vec<Point2<f64>>, rec: &mut FrameRecord) -> Vec<Point2<f64>> {
        let dt = rec.dt_secs;
        if let (Some(fc), true) = (self.settings.filter_cutoff_rad_s, self.observing()) {
            if let Some(pred) = self.predicted.take().filter(|p| p.len() == pts.len()) {
                let gain = 1.0 - (-fc * dt).exp();
                pts = pred.iter().zip(&pts).map(|(p, z)| p + (z - p) * gain).collect();
            }
        } else if let Some(fc) = self.settings.filter_cutoff_rad_s {
            let residual = self.settings.filter_on != FilterOn::Image;
            let mut flat: Vec<f64> = pts
                .iter()
                .zip(&rec.desired_corners)
                .flat_map(|(p, d)| if residual { [p.x - d.x, p.y - d.y] } else { [p.x, p.y] })
                .collect();
            // Designed for the frame period once one is measured (the first frame passes
            // unfiltered): designed for the 1/30 s default, it would be 33× too wide at 1 kHz.
            if self.filter.is_none() && !self.filter_refused && !self.steps.is_empty() {
                match Butterworth3::new(fc, self.period(), flat.len()) {
                    Ok(f) => self.filter = Some(f),
                    Err(e) => {
                        let why = format!(
                            "--filter {fc} rad/s: {e} (this stream's frame period {:.4} s); running unfiltered",
                            self.period()
                        );
                        rec.warning = Some(why);
                        self.filter_refused = true;
                    }
                }
            }
            if let Some(f) = &mut self.filter {
                flat = f.filter(&flat);
            }
            pts = flat
                .chunks(2)
                .zip(&rec.desired_corners)
                .map(|(c, d)| if residual { Point2::new(c[0] + d.x, c[1] + d.y) } else { Point2::new(c[0], c[1]) })
                .collect();
        }
        pts
    }

    /// Every target point of a frame from the corners found (`(index, pixel)`, as the lens
    /// images them): with the corner noise added, in ideal pinhole pixels (the paper's p_i
    /// (14)), hidden ones of a board completed; and all of them as the lens images them.
    fn all_corners(
        &mut self,
        corners: Vec<(usize, Point2<f64>)>,
    ) -> Result<(Vec<Point2<f64>>, Vec<Point2<f64>>), String> {
        // Corner noise (the paper's noise case).
        let mut seen = corners;
        if self.settings.noise_sigma_px > 0.0 {
            for (_, p) in &mut seen {
                p.x += self.settings.noise_sigma_px * self.rng.normal();
                p.y += self.settings.noise_sigma_px * self.rng.normal();
            }
        }
        // The paper's p_i are ideal pinhole pixels (14): the lens's distortion removed.
        let lens = !self.plan.camera.distortion.is_none();
        let ideal_seen: Vec<(usize, Point2<f64>)> = if !lens {
            seen.clone()
        } else {
            match seen
                .iter()
                .map(|(i, p)| self.plan.camera.ideal_from_seen(p).map(|q| (*i, q)))
                .collect::<Option<Vec<_>>>()
            {
                Some(ideal) => ideal,
                None => return Err("a corner is beyond where the lens model can be inverted".into()),
            }
        };
        // A board: the hidden tags' corners through the plane's homography (in ideal pixels,
        // where the plane maps to the image by a homography).
        let n = self.plan.reference.corners.len();
        let pts: Vec<Point2<f64>> = if ideal_seen.len() == n && ideal_seen.iter().enumerate().all(|(k, (i, _))| k == *i)
        {
            ideal_seen.into_iter().map(|(_, p)| p).collect()
        } else {
            match self.plan.board.as_ref().and_then(|b| crate::core::board::complete(&b.plane_points(), &ideal_seen)) {
                Some(all) => all,
                None => return Err("the seen corners do not determine the board's homography".into()),
            }
        };
        // As the lens images them: the measured ones as they were, the completed ones through
        // the lens.
        let mut measured: Vec<Option<Point2<f64>>> = vec![None; n];
        for (i, p) in seen {
            measured[i] = Some(p);
        }
        let seen: Vec<Point2<f64>> = measured
            .iter()
            .zip(&pts)
            .map(|(m, p)| m.unwrap_or_else(|| if lens { self.plan.camera.seen_from_ideal(p) } else { *p }))
            .collect();
        Ok((pts, seen))
    }

    /// The measurement and command from target points seen at pixels (`(index, pixel)`;
    /// indices into the plan's reference corners; for a board, the others are completed
    /// through the homography of the seen ones).
    fn step_points(&mut self, mut rec: FrameRecord, corners: Vec<(usize, Point2<f64>)>) -> (FrameRecord, Command) {
        let t = rec.time_secs;
        let dt = rec.dt_secs;
        let desired = self.desired_at(t, dt);
        let (mut pts, mut seen) = match self.all_corners(corners) {
            Ok(x) => x,
            Err(why) => return self.without_measurement(rec, why),
        };
        let lens = !self.plan.camera.distortion.is_none();
        pts = self.filter_corners(pts, &mut rec);
        if self.settings.filter_cutoff_rad_s.is_some() {
            // The filtered corners as the lens images them.
            seen = if lens { pts.iter().map(|p| self.plan.camera.seen_from_ideal(p)).collect() } else { pts.clone() };
        }
        rec.corners = Some(seen);
        if lens {
            rec.corners_ideal = Some(pts.clone());
        }
        // The pixel fit also starts from the plan's R̄_d(t) = exp(Θ_d(t)) (19): near it when
        // tracking works, so the right one of a small target's two tilt minima is found
        // (images at 30 fps, 1 px noise, seeds 1–3: 1.6–2.4° true RMS instead of 3.0–5.4°).
        let starts = vec![crate::core::geometry::so3::exp(&desired.theta_d)];
        let prior = Prior {
            normal: Some(self.prior_normal),
            previous: self.prev_cand.clone(),
            normal_fit: self.normal_fit,
            starts,
        };
        let (m, recon) =
            match measure(&self.plan.camera, &self.plan.reference.corners, &pts, &prior, self.prev_theta.as_ref()) {
                Ok(x) => x,
                Err(e) => return self.without_measurement(rec, format!("homography: {e}")),
            };
        self.prev_theta = Some(m.theta);
        self.last_r = m.rotation_bar * self.fixed.r_star;
        self.prev_cand = Some(recon.best().clone());
        let mut c = match self.settings.configuration {
            Configuration::FixedCamera => self.fixed.command(&self.estimates, &m, &desired),
            Configuration::CameraInHand => self.in_hand.command(&self.estimates, &m, &desired),
        };
        // The estimates over the step as the laws' `step` moves them, the rates gated by the
        // error where the settings ask (control::AdaptationGate).
        let g = self.settings.adaptation_gate.map_or(1.0, |gate| gate.factor(&c.e_v, &c.e_omega));
        self.estimates.advance(&c, g * dt);
        let timed = std::time::Instant::now();
        if self.hold == Hold::Body {
            // Held over the next frame period in the moving body's axes (core::hold).
            let h = self.period();
            c.v = match self.settings.configuration {
                Configuration::FixedCamera => hold::body_fixed_camera(&c, &self.estimates, h),
                Configuration::CameraInHand => hold::body_in_hand(&c, &self.plan.camera, &m, &self.estimates, h),
            };
        }
        let (v, omega) = self.limited(c.v, c.omega, t, dt);
        c.v = v;
        c.omega = omega;
        self.hold_limits_time += timed.elapsed();
        self.lost_streak = 0;
        self.last_command = Some(c);
        rec.status = Status::Tracking;
        rec.e_v = Some(c.e_v);
        rec.e_omega = Some(c.e_omega);
        rec.v = c.v;
        rec.omega = c.omega;
        rec.command_in = self.in_robot_frame(&c);
        rec.pose_estimate = self.plan.reconstruct_pose(&m.p1_px, m.alpha1, &m.rotation_bar);
        if self.observing() {
            // Only once the frame period is measured (the first frame's is a guess).
            self.predicted = if self.steps.is_empty() {
                None
            } else {
                rec.pose_estimate.as_ref().and_then(|pose| self.predict_corners(&pts, pose, &c))
            };
        }
        rec.g = Some(recon.g);
        rec.candidates = recon.candidates;
        rec.choice = Some(recon.choice);
        rec.measurement = Some(m);
        (rec, c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::control::Configuration;
    use crate::sim::Scenario;
    use crate::vision::tag::TagCorners;

    /// The paper's scenario as a plan (exact desired corners, 30 per second for 20 s), made once.
    fn plan() -> Plan {
        static PLAN: std::sync::OnceLock<Plan> = std::sync::OnceLock::new();
        PLAN.get_or_init(|| crate::io::plan::projected(&Scenario::paper(), 30.0, 20.0).unwrap()).clone()
    }

    /// The tag seen exactly from the paper's initial pose (54)–(55): ~200 px from the plan.
    fn seen() -> Detection {
        let p = Scenario::paper().project(&Scenario::paper().initial).unwrap();
        Detection::Found(TagCorners::new(0, [p[0], p[1], p[2], p[3]]))
    }

    const MISSING: Detection = Detection::NotFound { others: 0 };

    #[test]
    fn a_lost_tag_holds_the_last_command_for_hold_frames_then_commands_zero() {
        let settings = RunSettings { hold_frames: 2, ..RunSettings::for_plan(&plan(), Configuration::FixedCamera) };
        let (a_max, dt) = (settings.a_max, 1.0 / 30.0);
        assert!(a_max.is_finite(), "the plan's defaults limit the acceleration");
        let mut r = Runner::new(plan(), settings);
        let (first, _) = r.step(0, 0.0, &seen());
        let (last, _) = r.step(1, dt, &seen());
        assert_eq!((first.status, last.status), (Status::Tracking, Status::Tracking));
        assert!(last.v.norm() > 0.0 && last.omega.norm() > 0.0);
        let est = r.estimates;
        for k in 2..4 {
            let (rec, c) = r.step(k, k as f64 * dt, &MISSING);
            assert_eq!(rec.status, Status::Holding, "frame {k}");
            assert_eq!(rec.reason.as_deref(), Some("tag not found (0 other tags)"));
            assert_eq!((rec.v, rec.omega, c.v, c.omega), (last.v, last.omega, last.v, last.omega), "frame {k}");
            // Held, not adapted: the estimates stay where the last measurement left them.
            assert_eq!((c.z1_star_rate, c.s1_rate), (0.0, Vector3::zeros()));
            assert_eq!(r.estimates, est);
            assert!(rec.e_v.is_none() && rec.measurement.is_none());
        }
        // The third frame without the tag: zero at once (no acceleration limit on a stop).
        let (rec, c) = r.step(4, 4.0 * dt, &Detection::Ambiguous { count: 2 });
        assert_eq!(rec.status, Status::Lost);
        assert_eq!(rec.reason.as_deref(), Some("tag id seen 2 times"));
        assert_eq!(
            (rec.v, rec.omega, c.v, c.omega),
            (Vector3::zeros(), Vector3::zeros(), Vector3::zeros(), Vector3::zeros())
        );
        assert_eq!(r.estimates, est);
        // Found again: tracking, and the command starts from rest within the limit.
        let (rec, _) = r.step(5, 5.0 * dt, &seen());
        assert_eq!(rec.status, Status::Tracking);
        assert!(rec.v.norm() <= a_max * dt * (1.0 + 1e-12), "{} after a stop", rec.v.norm());
        // A frame that cannot be read is lost like a missing tag: held, then zero.
        let (rec, c) = r.step_unreadable(6, 6.0 * dt, "decode failed".into());
        assert!(rec.unreadable && rec.status == Status::Holding && c.v == rec.v);
        assert_eq!(rec.reason.as_deref(), Some("decode failed"));
        // With no hold, zero at the first missing frame.
        let mut r = Runner::new(plan(), RunSettings::default());
        r.step(0, 0.0, &seen());
        let (rec, c) = r.step(1, dt, &MISSING);
        assert_eq!((rec.status, c.v, c.omega), (Status::Lost, Vector3::zeros(), Vector3::zeros()));
    }

    #[test]
    fn time_steps_are_bounded_before_they_enter_the_adaptation() {
        let mut r = Runner::new(plan(), RunSettings::default());
        // The first frame: the default period, nothing to bound.
        let (rec, _) = r.step(0, 0.0, &seen());
        assert_eq!((rec.dt_secs, rec.dt_bounded.is_none()), (1.0 / 30.0, true));
        for k in 1..=3 {
            let (rec, _) = r.step(k, 0.1 * k as f64, &seen());
            assert!((rec.dt_secs - 0.1).abs() < 1e-12 && rec.dt_bounded.is_none(), "{rec:?}");
        }
        assert!((r.period() - 0.1).abs() < 1e-12);
        // The same time again, then one before it: not positive, the frame period used.
        for (k, t) in [(4, 0.3), (5, 0.25)] {
            let (rec, _) = r.step(k, t, &seen());
            assert!((rec.dt_secs - 0.1).abs() < 1e-12, "{rec:?}");
            assert!(rec.dt_bounded.as_deref().is_some_and(|w| w.contains("is not positive")), "{:?}", rec.dt_bounded);
        }
        // A gap of 20 frame periods is bounded to MAX_STEP_PERIODS of them, and the estimates
        // move by the bounded step only.
        let before = r.estimates;
        let (rec, c) = r.step(6, 2.25, &seen());
        assert!((rec.dt_secs - MAX_STEP_PERIODS * 0.1).abs() < 1e-12, "{rec:?}");
        assert_eq!(rec.dt_bounded.as_deref(), Some("time step 2.0000 s is 20.0 frame periods: bounded to 0.5000 s"));
        assert!(c.z1_star_rate != 0.0 && c.s1_rate != Vector3::zeros());
        assert!((r.estimates.z1_star - (before.z1_star + c.z1_star_rate * 0.5)).abs() < 1e-15);
        assert!((r.estimates.s1 - (before.s1 + c.s1_rate * 0.5)).norm() < 1e-15);
        // The median of the steps is robust to that gap.
        assert!((r.period() - 0.1).abs() < 1e-12);
        // The first measured step is the period itself: not bounded however long.
        let mut r = Runner::new(plan(), RunSettings::default());
        r.step(0, 0.0, &seen());
        let (rec, _) = r.step(1, 1.0, &seen());
        assert_eq!((rec.dt_secs, rec.dt_bounded), (1.0, None));
    }

    #[test]
    fn the_first_record_carries_the_initial_estimates() {
        let plan = plan();
        let settings = RunSettings::for_plan(&plan, Configuration::FixedCamera);
        let z = plan.reference_depth().unwrap();
        assert!((settings.initial_estimates.z1_star - z).abs() < 1e-15 && z > 3.0);
        assert_eq!(settings.initial_estimates.s1, plan.target().points[0]);
        let want = InitialEstimates {
            z1_star: settings.initial_estimates.z1_star,
            s1: settings.initial_estimates.s1,
            from: settings.initial_from.clone(),
        };
        assert!(want.from.contains("the plan's reference depth") && want.from.contains("the tag's first corner"));
        // Whatever the first frame brings (a missing tag too), it says where the run starts from.
        for first in [seen(), MISSING] {
            let mut r = Runner::new(plan.clone(), settings.clone());
            let (rec, _) = r.step(0, 0.0, &first);
            assert_eq!(rec.initial_estimates.as_ref(), Some(&want));
            assert_eq!((rec.z1_star_hat, rec.s1_hat), (want.z1_star, want.s1));
            let (rec, _) = r.step(1, 1.0 / 30.0, &seen());
            assert_eq!(rec.initial_estimates, None, "only the first record");
        }
        // The paper's: zeros, said so.
        let mut r = Runner::new(plan, RunSettings::default());
        let rec = r.step(0, 0.0, &seen()).0.initial_estimates.unwrap();
        assert_eq!((rec.z1_star, rec.s1, rec.from.as_str()), (0.0, Vector3::zeros(), "the paper's ẑ_1*(0) = 0"));
    }

    #[test]
    fn limits_bound_speed_and_acceleration_and_the_soft_start_ramps() {
        let dt = 1.0 / 30.0;
        let free = |settings: RunSettings| {
            let mut r = Runner::new(plan(), settings);
            (0..4).map(|k| r.step(k, k as f64 * dt, &seen()).0).collect::<Vec<_>>()
        };
        let base = free(RunSettings::default());
        let (v0, w0) = (base[0].v, base[0].omega);
        assert!(v0.norm() > 1.0 && w0.norm() > 1.0, "the paper's start is a step: {v0:?} {w0:?}");
        // Speed limits: the norm clamped, the direction kept.
        let capped = free(RunSettings { v_max: 0.1, omega_max: 0.2, ..RunSettings::default() });
        for (c, b) in capped.iter().zip(&base) {
            assert!((c.v.norm() - 0.1).abs() < 1e-12 && (c.omega.norm() - 0.2).abs() < 1e-12);
            assert!(
                (c.v.normalize() - b.v.normalize()).norm() < 1e-9
                    && (c.omega.normalize() - b.omega.normalize()).norm() < 1e-9
            );
        }
        // Acceleration limits: from rest, then each frame within a_max dt of the last one sent.
        let (a_max, alpha_max) = (3.0, 2.0);
        let limited = free(RunSettings { a_max, alpha_max, ..RunSettings::default() });
        let mut sent = (Vector3::zeros(), Vector3::zeros());
        for (k, rec) in limited.iter().enumerate() {
            let (dv, dw) = ((rec.v - sent.0).norm(), (rec.omega - sent.1).norm());
            // Binding: the law asks for far more than the limit allows in a frame.
            assert!((dv - a_max * rec.dt_secs).abs() < 1e-9, "frame {k}: ‖Δv‖ {dv}");
            assert!((dw - alpha_max * rec.dt_secs).abs() < 1e-9, "frame {k}: ‖Δω‖ {dw}");
            sent = (rec.v, rec.omega);
        }
        // The soft start: the law's command scaled by (t − t_0) / T, zero at the first frame.
        let soft = free(RunSettings { soft_start_secs: 4.0 * dt, ..RunSettings::default() });
        for (k, (s, b)) in soft.iter().zip(&base).enumerate() {
            let ramp = k as f64 / 4.0;
            assert!((s.v - b.v * ramp).norm() < 1e-12 && (s.omega - b.omega * ramp).norm() < 1e-12, "frame {k}");
        }
    }
}
