//! The plan: what `vsplan fit` makes from a folder of prerecorded desired images and
//! `vsrun` follows. Per desired image the corners p_di, G_d against the reference, the
//! decomposition (α_di, R̄_d, x̄_hd, n*) and its choice, the signals p_ed (17) and Θ_d (19);
//! the splines through them (Remark 3) and through the corners (for overlays).
//!
//! Owns: the plan's content, its fitting from detected corners, and its file format
//! (JSON, `"format": "vservo-plan"`, versioned, written atomically).
//! Never touches: OpenCV, AprilTag, Rerun.

use std::path::Path;

use nalgebra::{Matrix3, Point2, Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use crate::core::camera::Intrinsics;
use crate::core::desired::{DesiredSample, DesiredTrajectory, Smoothing};
use crate::core::geometry::homography::{Candidate, Choice, NormalFit, Prior};
use crate::core::measure::measure;
use crate::core::signals;
use crate::core::spline::{CubicSpline, SmoothingReport};
use crate::core::target::TagFamily;

pub const FORMAT: &str = "vservo-plan";
/// 2: smoothing splines (`smoothing`, `fit_report`), residuals against the fitted splines.
pub const VERSION: u32 = 2;

/// The tag whose border corners are the target points.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TagSpec {
    pub family: TagFamily,
    pub id: u32,
    /// Edge of the outer black border, metres.
    pub size_m: f64,
}

/// A pose of F in the camera frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoseEstimate {
    pub x_f: Vector3<f64>,
    pub rotation_vector: Vector3<f64>,
}

/// Where R* came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RStarSource {
    /// Given by the user (Remark 1: "obtained a priori").
    Given,
    /// Estimated from the reference image with the known tag size (planar PnP).
    PlanarPnp,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// The reference image's file name.
    pub image: String,
    /// p_i* (13), i = 1..4, pixels.
    pub corners: Vec<Point2<f64>>,
    /// R* (57): rotation of F* in the camera frame.
    pub r_star: Rotation3<f64>,
    pub r_star_source: RStarSource,
    /// x_f* estimated by planar PnP (metres), when R* was estimated.
    pub x_f_star: Option<Vector3<f64>>,
    /// n*, with n*ᵀ m̄_i* > 0 (2).
    pub n_star: Unit<Vector3<f64>>,
}

/// One used desired image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanSample {
    pub time_secs: f64,
    pub image: String,
    /// p_di, i = 1..4.
    pub corners: Vec<Point2<f64>>,
    /// G_d (15).
    pub g: Matrix3<f64>,
    /// α_di (11).
    pub alphas: Vec<f64>,
    pub candidates: Vec<Candidate>,
    pub choice: Choice,
    /// p_ed (17).
    pub p_ed: Vector3<f64>,
    /// Θ_d (19), kept continuous along the sequence.
    pub theta_d: Vector3<f64>,
}

/// A desired image that was left out, and why.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Skipped {
    pub time_secs: f64,
    pub image: String,
    pub reason: String,
}

/// Residuals of the samples against the fitted splines (zero when interpolated).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitResiduals {
    pub p_ed_uv_rms_px: f64,
    pub p_ed_uv_max_px: f64,
    pub theta_d_rms_rad: f64,
    pub theta_d_max_rad: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub format: String,
    pub version: u32,
    pub created_by: String,
    pub camera: Intrinsics,
    pub tag: TagSpec,
    pub reference: Reference,
    pub samples: Vec<PlanSample>,
    pub skipped: Vec<Skipped>,
    /// Splines of p_ed and Θ_d: p_ed, ṗ_ed, Θ_d, Θ̇_d at any t.
    pub trajectory: DesiredTrajectory,
    pub smoothing: Smoothing,
    /// Per component of the trajectory (p_ed u, v, −ln α; Θ_d x, y, z): the samples' noise σ,
    /// the smoothing weight λ and the RMS residual.
    pub fit_report: Vec<SmoothingReport>,
    /// Spline of the 8 corner coordinates (u_d1, v_d1, …, u_d4, v_d4), for overlays.
    pub corners_spline: CubicSpline,
    pub residuals: FitResiduals,
    /// A board of several tags ([`crate::core::board`]): then `reference.corners`, the samples'
    /// corners and `corners_spline` hold every tag's corners in the board's order (hidden
    /// ones completed through the homography), and `tag` is the board's first tag.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board: Option<crate::core::board::Board>,
}

#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// A plan file that is not one, or not one vsrun can follow.
    #[error("{0}")]
    Invalid(String),
    #[error("need at least 2 usable desired images, got {used} ({skipped} skipped)")]
    TooFewSamples { used: usize, skipped: usize },
    #[error("reference corners: {0}")]
    Reference(String),
    #[error("spline: {0}")]
    Spline(#[from] crate::core::spline::SplineError),
    #[error("{path}: {why}")]
    File { path: String, why: String },
}

/// A detected desired image handed to [`fit`].
pub struct DesiredInput {
    pub time_secs: f64,
    pub image: String,
    /// Corners in s_1..s_4 order, or why there are none.
    pub corners: Result<Vec<Point2<f64>>, NoCorners>,
}

/// Why a desired image has no corners (the sample is skipped, with this reason).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum NoCorners {
    /// The image could not be read or decoded.
    #[error("{0}")]
    Unreadable(String),
    /// The image is not the camera's size.
    #[error("image is {width}×{height}, camera is {camera_width}×{camera_height}")]
    WrongSize { width: u32, height: u32, camera_width: u32, camera_height: u32 },
    /// The tag is not in the image.
    #[error("tag not found ({others} other tags seen)")]
    TagNotFound { others: usize },
    /// The tag's id is seen more than once.
    #[error("tag id seen {count} times (ambiguous)")]
    Ambiguous { count: usize },
    /// The detector failed, or the tags seen are not the board's (its words).
    #[error("{0}")]
    Detector(String),
    /// A corner the lens model cannot undistort.
    #[error("corner ({x:.1}, {y:.1}) is beyond where the lens model can be inverted")]
    BeyondLens { x: f64, y: f64 },
    /// Too few of the board's tags are seen to place the others.
    #[error("the seen corners do not determine the board's homography")]
    BoardUndetermined,
}

/// A plan of a simulated scenario without images: the reference and the desired corners
/// projected exactly (`fps` per second over the scenario's duration, `seconds`), fitted as
/// [`fit`] fits detected ones. For benchmarks, and for using the core without a camera.
pub fn projected(sc: &crate::sim::Scenario, fps: f64, seconds: f64) -> Result<Plan, PlanError> {
    let project = |pose| {
        sc.project(&pose).ok_or_else(|| {
            PlanError::Reference(format!(
                "the desired trajectory leaves the view of the {}×{} camera",
                sc.camera.width_px, sc.camera.height_px
            ))
        })
    };
    let r_star = sc.reference.rotation.to_rotation_matrix();
    let x = sc.reference.translation.vector;
    let n_star = crate::core::geometry::normal_from_r_star(&r_star, &x);
    let reference = Reference {
        image: "reference (projected)".into(),
        corners: project(sc.reference)?,
        r_star,
        r_star_source: RStarSource::Given,
        x_f_star: Some(x),
        n_star,
    };
    let frames = (seconds * fps).round() as usize;
    let inputs = (0..=frames)
        .map(|k| {
            Ok(DesiredInput {
                time_secs: k as f64 / fps,
                image: format!("projected_{k:04}"),
                corners: Ok(project(sc.desired_pose(k as f64 / fps))?),
            })
        })
        .collect::<Result<Vec<_>, PlanError>>()?;
    fit(
        sc.camera.clone(),
        TagSpec { family: TagFamily::Tag36h11, id: 0, size_m: (sc.target.points[1] - sc.target.points[0]).norm() },
        reference,
        inputs,
        Smoothing::Auto,
    )
}

/// Fits a plan: homography of each desired image against the reference, decomposition
/// chosen by n* (and continuity), signals, splines.
pub fn fit(
    camera: Intrinsics,
    tag: TagSpec,
    reference: Reference,
    inputs: Vec<DesiredInput>,
    smoothing: Smoothing,
) -> Result<Plan, PlanError> {
    if reference.corners.len() < 4 {
        return Err(PlanError::Reference(format!("need 4 corners, got {}", reference.corners.len())));
    }
    let mut samples: Vec<PlanSample> = Vec::new();
    let mut skipped = Vec::new();
    let mut prev: Option<(Vector3<f64>, Candidate)> = None;
    for inp in inputs {
        let corners = match inp.corners {
            Ok(c) => c,
            Err(why) => {
                skipped.push(Skipped { time_secs: inp.time_secs, image: inp.image, reason: why.to_string() });
                continue;
            }
        };
        let prior = Prior {
            normal: Some(reference.n_star),
            previous: prev.as_ref().map(|p| p.1.clone()),
            normal_fit: NormalFit::Pixels,
            starts: vec![],
        };
        match measure(&camera, &reference.corners, &corners, &prior, prev.as_ref().map(|p| &p.0)) {
            Ok((m, rec)) => {
                prev = Some((m.theta, rec.best().clone()));
                samples.push(PlanSample {
                    time_secs: inp.time_secs,
                    image: inp.image,
                    corners,
                    g: rec.g,
                    alphas: rec.alphas,
                    candidates: rec.candidates,
                    choice: rec.choice,
                    p_ed: signals::p_e(&m.p1_px, m.alpha1),
                    theta_d: m.theta,
                });
            }
            Err(e) => {
                skipped.push(Skipped { time_secs: inp.time_secs, image: inp.image, reason: format!("homography: {e}") })
            }
        }
    }
    if samples.len() < 2 {
        return Err(PlanError::TooFewSamples { used: samples.len(), skipped: skipped.len() });
    }
    let ds: Vec<DesiredSample> =
        samples.iter().map(|s| DesiredSample { time_secs: s.time_secs, p_ed: s.p_ed, theta_d: s.theta_d }).collect();
    let times: Vec<f64> = samples.iter().map(|s| s.time_secs).collect();
    let corner_vals: Vec<Vec<f64>> =
        samples.iter().map(|s| s.corners.iter().flat_map(|p| [p.x, p.y]).collect()).collect();
    let (trajectory, fit_report, corners_spline) = match smoothing {
        Smoothing::Interpolate => (
            DesiredTrajectory::fit(&ds)?,
            crate::core::desired::noise_report(&ds),
            CubicSpline::fit(&times, &corner_vals)?,
        ),
        Smoothing::Auto => {
            let (tr, report) = DesiredTrajectory::fit_smoothing(&ds)?;
            (tr, report, CubicSpline::fit_smoothing(&times, &corner_vals)?.0)
        }
    };
    let residuals = residuals(&ds, &trajectory);
    Ok(Plan {
        format: FORMAT.into(),
        version: VERSION,
        created_by: format!("vsplan {}", env!("CARGO_PKG_VERSION")),
        camera,
        tag,
        reference,
        samples,
        skipped,
        trajectory,
        smoothing,
        fit_report,
        corners_spline,
        residuals,
        board: None,
    })
}

fn residuals(ds: &[DesiredSample], tr: &DesiredTrajectory) -> FitResiduals {
    let (mut su, mut mu, mut st, mut mt) = (0.0, 0.0f64, 0.0, 0.0f64);
    for s in ds {
        let d = tr.at(s.time_secs);
        let eu = (d.p_ed.xy() - s.p_ed.xy()).norm();
        let et = (d.theta_d - s.theta_d).norm();
        su += eu * eu;
        st += et * et;
        mu = mu.max(eu);
        mt = mt.max(et);
    }
    let n = ds.len().max(1) as f64;
    FitResiduals {
        p_ed_uv_rms_px: (su / n).sqrt(),
        p_ed_uv_max_px: mu,
        theta_d_rms_rad: (st / n).sqrt(),
        theta_d_max_rad: mt,
    }
}

impl Plan {
    /// The target's points s_i in F, in the order of the plan's corners: the tag's square
    /// (53), or every tag's corners of the board.
    pub fn target(&self) -> crate::core::target::Target {
        match &self.board {
            Some(b) => crate::core::target::Target { points: b.points() },
            None => crate::core::target::Target::square(self.tag.size_m),
        }
    }

    /// z_1*, the depth of the target's first point O_1 in the reference camera frame
    /// ((R* s_1 + x_f*)_z, (3) at the reference), when the plan knows x_f* (planar PnP with
    /// the tag's size): what the adaptive estimate ẑ_1* (30)/(49) converges to.
    pub fn reference_depth(&self) -> Option<f64> {
        let x_star = self.reference.x_f_star?;
        let z = (self.reference.r_star * self.target().points[0] + x_star).z;
        (z.is_finite() && z > 0.0).then_some(z)
    }

    /// The scene's scale for gains in the task's units ([`crate::core::control::TimeConstants`]),
    /// when the plan knows its reference depth.
    pub fn task_scale(&self) -> Option<crate::core::control::TaskScale> {
        Some(self.trajectory.task_scale(&self.camera, self.reference_depth()?))
    }

    /// The target's pose from one image's measurement, when the reference pose is known
    /// (R* and x_f* by planar PnP): R = R̄ R* (5), m̄_1 = (z_1*/α_1) m_1 (10), x_f = m̄_1 − R s_1 (3).
    pub fn reconstruct_pose(
        &self,
        p1_px: &Point2<f64>,
        alpha1: f64,
        rotation_bar: &Rotation3<f64>,
    ) -> Option<PoseEstimate> {
        let x_star = self.reference.x_f_star?;
        let r_star = self.reference.r_star;
        let s1 = self.target().points[0];
        let z1_star = (r_star * s1 + x_star).z;
        let r = rotation_bar * r_star;
        let x_f = self.camera.ray_from_pixel(p1_px) * (z1_star / alpha1) - r * s1;
        Some(PoseEstimate { x_f, rotation_vector: r.scaled_axis() })
    }

    /// The scenario this plan describes, for a synthetic loop and its truth: the plan's camera
    /// and tag, the reference pose (R*, x_f*), and the desired poses reconstructed from the
    /// trajectory every `step_secs` (R_d = R̄_d R* (5) with R̄_d = exp(Θ_d); O_1 at
    /// (z_1*/α_d1) A⁻¹ p_d1 (10), x_fd = m̄_d1 − R_d s_1 (3)). The start pose is the paper's
    /// initial one (54)–(55); set `initial` for another. None when the plan does not know
    /// x_f* (R* given rather than estimated from the reference image).
    pub fn scenario(&self, step_secs: f64) -> Option<crate::sim::Scenario> {
        let x_star = self.reference.x_f_star?;
        let (t0, t1) = (self.trajectory.start(), self.trajectory.end());
        let n = (((t1 - t0) / step_secs).ceil() as usize).clamp(1, 10_000_000);
        let mut table = Vec::with_capacity(n + 1);
        for k in 0..=n {
            let t = t0 + (t1 - t0) * k as f64 / n as f64;
            let d = self.trajectory.at(t);
            let pose = self.reconstruct_pose(
                &Point2::new(d.p_ed.x, d.p_ed.y),
                (-d.p_ed.z).exp(),
                &crate::core::geometry::so3::exp(&d.theta_d),
            )?;
            table.push((t, nalgebra::Isometry3::new(pose.x_f, pose.rotation_vector)));
        }
        let reference = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::from(x_star),
            nalgebra::UnitQuaternion::from_rotation_matrix(&self.reference.r_star),
        );
        Some(crate::sim::Scenario {
            name: "plan".into(),
            camera: self.camera,
            target: self.target(),
            reference,
            desired_start: table[0].1,
            desired_table: Some(table),
            ..crate::sim::Scenario::paper()
        })
    }

    /// Desired corners p_di at t (held outside the sampled interval).
    pub fn desired_corners(&self, t: f64) -> Vec<Point2<f64>> {
        let t = t.clamp(self.corners_spline.start(), self.corners_spline.end());
        let v = self.corners_spline.eval(t).value;
        v.chunks(2).map(|c| Point2::new(c[0], c[1])).collect()
    }

    /// Writes the plan as JSON, atomically (temporary file + rename).
    pub fn save(&self, path: &Path) -> Result<(), PlanError> {
        let err = |why: String| PlanError::File { path: path.display().to_string(), why };
        let text = serde_json::to_string_pretty(self).map_err(|e| err(e.to_string()))?;
        let tmp = path.with_extension("json.partial");
        std::fs::write(&tmp, text).map_err(|e| err(e.to_string()))?;
        std::fs::rename(&tmp, path).map_err(|e| err(e.to_string()))?;
        Ok(())
    }

    /// Reads and checks a plan file.
    pub fn load(path: &Path) -> Result<Self, PlanError> {
        let err = |why: String| PlanError::File { path: path.display().to_string(), why };
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        Self::from_json(&text).map_err(|e| err(e.to_string()))
    }

    /// Parses and checks a plan: format and version, then everything vsrun relies on —
    /// the camera, the tag, the reference (corners, R* a rotation, n* a unit vector), and
    /// the splines' shapes, knots and values.
    pub fn from_json(text: &str) -> Result<Self, PlanError> {
        Self::from_json_text(text).map_err(PlanError::Invalid)
    }

    fn from_json_text(text: &str) -> Result<Self, String> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
        if v.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
            return Err(format!("not a vservo plan (\"format\" is not \"{FORMAT}\")"));
        }
        let ver = v.get("version").and_then(|x| x.as_u64()).unwrap_or(0);
        if ver != VERSION as u64 {
            return Err(format!("plan version {ver} is not supported (this vsrun reads version {VERSION})"));
        }
        let plan: Plan = serde_json::from_value(v).map_err(|e| format!("malformed plan: {e}"))?;
        plan.camera.validate().map_err(|e| format!("camera: {e}"))?;
        if plan.tag.id >= plan.tag.family.count() {
            return Err(format!("tag id {} is out of range for {}", plan.tag.id, plan.tag.family));
        }
        if !(plan.tag.size_m > 0.0 && plan.tag.size_m <= 1e3) {
            return Err(format!("tag size {} m must lie in (0, 1000]", plan.tag.size_m));
        }
        let r = &plan.reference;
        let want = match &plan.board {
            Some(b) => {
                b.validate().map_err(|e| format!("board: {e}"))?;
                4 * b.tags.len()
            }
            None => 4,
        };
        if r.corners.len() != want {
            return Err(format!("the reference needs {want} corners (4 per tag), has {}", r.corners.len()));
        }
        if r.corners.iter().any(|p| !(p.x.abs() <= 1e7 && p.y.abs() <= 1e7)) {
            return Err("reference corners must be finite pixels".into());
        }
        let m = r.r_star.matrix();
        if !((m * m.transpose() - nalgebra::Matrix3::identity()).abs().max() < 1e-6
            && (m.determinant() - 1.0).abs() < 1e-6)
        {
            return Err("reference r_star is not a rotation matrix".into());
        }
        if !((r.n_star.norm() - 1.0).abs() < 1e-6) {
            return Err("reference n_star is not a unit vector".into());
        }
        if r.x_f_star.is_some_and(|x| !(x.norm() <= 1e6)) {
            return Err("reference x_f_star must be finite".into());
        }
        plan.trajectory.spline.validate().map_err(|e| format!("trajectory spline: {e}"))?;
        plan.corners_spline.validate().map_err(|e| format!("corners spline: {e}"))?;
        if plan.trajectory.spline.dim != 6 || plan.corners_spline.dim != 2 * r.corners.len() {
            return Err("spline dimensions do not match (6 signals; 2 per corner)".into());
        }
        Ok(plan)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{json, Value};

    /// The paper's scenario as a plan, made once.
    fn plan() -> Plan {
        static PLAN: std::sync::OnceLock<Plan> = std::sync::OnceLock::new();
        PLAN.get_or_init(|| projected(&crate::sim::Scenario::paper(), 30.0, 20.0).unwrap()).clone()
    }

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("vservo-plan-unit-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(name)
    }

    /// The largest relative difference between two JSON values' numbers (their shapes, keys
    /// and strings equal).
    fn differ(a: &Value, b: &Value, at: &str) -> f64 {
        match (a, b) {
            (Value::Number(x), Value::Number(y)) => {
                let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
                if x == y {
                    0.0
                } else {
                    (x - y).abs() / x.abs().max(y.abs())
                }
            }
            (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
                x.iter().zip(y).enumerate().map(|(i, (x, y))| differ(x, y, &format!("{at}[{i}]"))).fold(0.0, f64::max)
            }
            (Value::Object(x), Value::Object(y)) if x.len() == y.len() => x
                .iter()
                .map(|(k, x)| differ(x, y.get(k).unwrap_or_else(|| panic!("{at}.{k} missing")), &format!("{at}.{k}")))
                .fold(0.0, f64::max),
            _ => {
                assert_eq!(a, b, "{at}");
                0.0
            }
        }
    }

    #[test]
    fn a_saved_plan_loads_back_equal() {
        let plan = plan();
        assert_eq!((plan.format.as_str(), plan.version, plan.samples.len()), (FORMAT, VERSION, 601));
        let path = scratch("round-trip.json");
        plan.save(&path).unwrap();
        // Written whole by a rename: no partial file left beside it.
        assert!(!path.with_extension("json.partial").exists());
        let back = Plan::load(&path).unwrap();
        // serde_json reads a number back to within an ulp of what it wrote.
        let worst = differ(&serde_json::to_value(&back).unwrap(), &serde_json::to_value(&plan).unwrap(), "plan");
        println!("largest relative difference after a round trip: {worst:e}");
        assert!(worst <= 4.0 * f64::EPSILON, "{worst:e}");
        // The same signals at any time, between the knots too.
        for t in [0.0, 0.0123, 7.77, 19.99] {
            let (a, b) = (back.trajectory.at(t), plan.trajectory.at(t));
            assert!((a.p_ed - b.p_ed).norm() < 1e-12 && (a.theta_d_dot - b.theta_d_dot).norm() < 1e-12, "t = {t}");
        }
        // Saved over: replaced, and still the same plan.
        Plan::load(&path).unwrap().save(&path).unwrap();
        let again = Plan::load(&path).unwrap();
        assert!(
            differ(&serde_json::to_value(&again).unwrap(), &serde_json::to_value(&plan).unwrap(), "plan")
                <= 4.0 * f64::EPSILON
        );
        std::fs::remove_file(&path).unwrap();
        // A file that is not there: the path and why.
        let missing = scratch("missing.json");
        let e = Plan::load(&missing).unwrap_err();
        assert!(matches!(&e, PlanError::File { path, .. } if *path == missing.display().to_string()), "{e}");
    }

    /// The loader's reason for the bundled plan's JSON as `edit` leaves it.
    fn refused(edit: impl FnOnce(&mut Value)) -> String {
        let mut v = serde_json::to_value(plan()).unwrap();
        edit(&mut v);
        match Plan::from_json(&v.to_string()) {
            Err(PlanError::Invalid(why)) => why,
            Err(e) => panic!("not refused as invalid: {e}"),
            Ok(_) => panic!("accepted: {v:.200}"),
        }
    }

    /// Every number in `v` times `k`.
    fn scale(v: &mut Value, k: f64) {
        match v {
            Value::Number(n) => *v = json!(n.as_f64().unwrap() * k),
            Value::Array(a) => a.iter_mut().for_each(|x| scale(x, k)),
            _ => panic!("not numbers: {v}"),
        }
    }

    #[test]
    fn the_loader_refuses_each_kind_of_bad_plan_saying_why() {
        assert!(Plan::from_json(&serde_json::to_string(&plan()).unwrap()).is_ok());
        let why = match Plan::from_json("{\"format\": ") {
            Err(PlanError::Invalid(w)) => w,
            other => panic!("{other:?}"),
        };
        assert!(why.starts_with("not JSON: "), "{why}");
        let cases: Vec<(Box<dyn FnOnce(&mut Value)>, &str)> = vec![
            (
                Box::new(|v| v["format"] = json!("something-else")),
                "not a vservo plan (\"format\" is not \"vservo-plan\")",
            ),
            (Box::new(|v| v["version"] = json!(1)), "plan version 1 is not supported (this vsrun reads version 2)"),
            (Box::new(|v| v["version"] = json!("2")), "plan version 0 is not supported (this vsrun reads version 2)"),
            (Box::new(|v| drop(v.as_object_mut().unwrap().remove("camera"))), "malformed plan: missing field `camera`"),
            (
                Box::new(|v| v["camera"]["fu_px"] = json!(0.5)),
                "camera: focal lengths must lie in [1, 1e7] px, got fu = 0.5, fv = 1267.5",
            ),
            (Box::new(|v| v["tag"]["id"] = json!(587)), "tag id 587 is out of range for tag36h11"),
            (Box::new(|v| v["tag"]["size_m"] = json!(0.0)), "tag size 0 m must lie in (0, 1000]"),
            (
                Box::new(|v| drop(v["reference"]["corners"].as_array_mut().unwrap().pop())),
                "the reference needs 4 corners (4 per tag), has 3",
            ),
            (Box::new(|v| v["reference"]["corners"][2][0] = json!(1e300)), "reference corners must be finite pixels"),
            (Box::new(|v| scale(&mut v["reference"]["r_star"], 1.01)), "reference r_star is not a rotation matrix"),
            (Box::new(|v| scale(&mut v["reference"]["n_star"], 1.01)), "reference n_star is not a unit vector"),
            (Box::new(|v| v["reference"]["x_f_star"][2] = json!(1e300)), "reference x_f_star must be finite"),
            (
                Box::new(|v| drop(v["trajectory"]["spline"]["values"].as_array_mut().unwrap().pop())),
                "trajectory spline: ",
            ),
            (Box::new(|v| v["corners_spline"]["knots"][1] = json!(-5.0)), "corners spline: "),
            (
                Box::new(|v| v["corners_spline"] = v["trajectory"]["spline"].clone()),
                "spline dimensions do not match (6 signals; 2 per corner)",
            ),
            (Box::new(|v| v["board"] = json!({"family": "tag36h11", "tags": []})), "board: the board has no tags"),
        ];
        for (edit, want) in cases {
            let why = refused(edit);
            assert!(why.starts_with(want) && (want.ends_with(": ") || why == want), "{why:?}, wanted {want:?}");
        }
        // Through a file: its path, then the same reason.
        let path = scratch("version-1.json");
        let mut v = serde_json::to_value(plan()).unwrap();
        v["version"] = json!(1);
        std::fs::write(&path, v.to_string()).unwrap();
        let e = Plan::load(&path).unwrap_err().to_string();
        assert_eq!(e, format!("{}: plan version 1 is not supported (this vsrun reads version 2)", path.display()));
        std::fs::remove_file(&path).unwrap();
    }
}
