//! The paper's Section VIII scenario, with its R(0) corrected (docs/equations.md, "The paper's
//! scenario, corrected").

use nalgebra::{Isometry3, Matrix3, Point2, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::core::camera::Intrinsics;
use crate::core::geometry::{normal_from_r_star, so3};
use crate::core::target::Target;

/// Desired motion of the form (58): target body velocities v_ed = v_amp sin t,
/// ω_ed = ω_amp sin t, expressed in F_d (ẋ_fd = R_d v_ed, Ṙ_d = R_d [ω_ed]×).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SinusoidalMotion {
    pub v_amp: Vector3<f64>,
    pub omega_amp: Vector3<f64>,
}

impl SinusoidalMotion {
    /// (58): v_ed = [0.2 sin t, 0.3 sin t, 0] m/s, ω_ed = [0, 0, 0.52 sin t] rad/s.
    pub fn paper() -> Self {
        Self { v_amp: Vector3::new(0.2, 0.3, 0.0), omega_amp: Vector3::new(0.0, 0.0, 0.52) }
    }

    /// The pose reached from `start` at time t, in closed form. With φ(t) = 1 − cos t,
    /// R_d(t) = R_d(0) exp([ω_amp φ]×) and x_fd(t) = x_fd(0) + R_d(0) ∫₀^φ exp([ω_amp w]×) v_amp dw.
    pub fn pose_at(&self, start: &Isometry3<f64>, t: f64) -> Isometry3<f64> {
        let phi = 1.0 - t.cos();
        let w = self.omega_amp.norm();
        let integral = if w < 1e-12 {
            self.v_amp * phi
        } else {
            let k = so3::skew(&(self.omega_amp / w));
            (Matrix3::identity() * phi + (1.0 - (w * phi).cos()) / w * k + (phi - (w * phi).sin() / w) * (k * k))
                * self.v_amp
        };
        let r0 = start.rotation.to_rotation_matrix();
        let r = r0 * so3::exp(&(self.omega_amp * phi));
        let x = start.translation.vector + r0 * integral;
        Isometry3::from_parts(Translation3::from(x), UnitQuaternion::from_rotation_matrix(&r))
    }

    /// Body velocities (v_ed, ω_ed) at t.
    pub fn velocity_at(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        (self.v_amp * t.sin(), self.omega_amp * t.sin())
    }
}

/// A complete simulation scenario. Poses are `cam_from_target`: a target point s maps to
/// camera coordinates m̄ = R s + x (3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    pub name: String,
    pub camera: Intrinsics,
    pub target: Target,
    /// (x_f(0), R(0)).
    pub initial: Isometry3<f64>,
    /// (x_f*, R*): the pose of the reference image.
    pub reference: Isometry3<f64>,
    /// (x_fd(0), R_d(0)).
    pub desired_start: Isometry3<f64>,
    pub desired_motion: SinusoidalMotion,
    /// Desired poses sampled in time (a plan's trajectory): when given, [`Scenario::desired_pose`]
    /// interpolates them (position linearly, rotation by slerp, held beyond the ends)
    /// instead of integrating `desired_motion`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub desired_table: Option<Vec<(f64, Isometry3<f64>)>>,
}

fn iso(x: Vector3<f64>, r: Rotation3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(x), UnitQuaternion::from_rotation_matrix(&r))
}

/// R(0) of (55) with its first row replaced by row2 × row3 (the printed first row makes
/// the matrix singular-ish, det 0.42: a typo; see docs/equations.md), then orthonormalized.
pub fn paper_r0_corrected() -> Rotation3<f64> {
    let r2 = Vector3::new(-0.6477, 0.4698, -0.5997);
    let r3 = Vector3::new(0.5997, -0.1710, -0.7817);
    let r1 = r2.cross(&r3);
    so3::nearest_rotation(&Matrix3::from_rows(&[r1.transpose(), r2.transpose(), r3.transpose()]))
}

/// R* of (57), orthonormalized (printed to 4 decimals).
pub fn paper_r_star() -> Rotation3<f64> {
    so3::nearest_rotation(&Matrix3::new(0.9865, 0.0872, -0.1386, 0.0738, -0.9924, -0.0984, -0.1462, 0.0868, -0.9854))
}

impl Scenario {
    /// Section VIII: camera (52), target (53), poses (54)–(57) with R(0) corrected and
    /// R_d(0) = R* Rz(20°) (reproduces (56) and the printed p_di(0)), motion (58).
    pub fn paper() -> Self {
        let r_star = paper_r_star();
        let rd0 = r_star * Rotation3::from_axis_angle(&Vector3::z_axis(), 20f64.to_radians());
        Self {
            name: "paper".into(),
            camera: Intrinsics::paper(),
            target: Target::paper(),
            initial: iso(Vector3::new(-0.3, -0.1, 3.7), paper_r0_corrected()),
            reference: iso(Vector3::new(0.2, 0.1, 4.0), r_star),
            desired_start: iso(Vector3::new(0.2, 0.1, 4.0), rd0),
            desired_motion: SinusoidalMotion::paper(),
            desired_table: None,
        }
    }

    /// The paper's scene scaled to another size: every position and the desired motion's
    /// velocities scaled by `depth_m / 3.7` (the paper's start is 3.7 m away; the reference
    /// and the desired poses keep their place in the image), the tag's border `tag_m` wide
    /// (the paper's 0.2 m), rotations as they are. With `tag_m = 0.2 · depth_m / 3.7` every
    /// image is the paper's; another tag size shows it larger or smaller.
    pub fn scaled_scene(mut self, depth_m: f64, tag_m: f64) -> Self {
        let k = depth_m / 3.7;
        let scale = |p: &mut Isometry3<f64>| p.translation.vector *= k;
        scale(&mut self.initial);
        scale(&mut self.reference);
        scale(&mut self.desired_start);
        self.desired_motion.v_amp *= k;
        if let Some(t) = &mut self.desired_table {
            t.iter_mut().for_each(|(_, p)| scale(p));
        }
        self.target = Target::square(tag_m);
        self.name = format!("{}-{depth_m}m-{tag_m}m", self.name);
        self
    }

    /// The same geometry scaled so the target spans `factor` times as many pixels
    /// (focal length × factor, image size × factor, principal point scaled).
    pub fn scaled_camera(mut self, factor: f64) -> Self {
        let c = &mut self.camera;
        c.fu_px *= factor;
        c.fv_px *= factor;
        c.u0_px = (c.u0_px + 0.5) * factor - 0.5;
        c.v0_px = (c.v0_px + 0.5) * factor - 0.5;
        c.width_px = (c.width_px as f64 * factor).round() as u32;
        c.height_px = (c.height_px as f64 * factor).round() as u32;
        self.name = format!("{}-x{factor}", self.name);
        self
    }

    /// R* = rotation of the reference pose.
    pub fn r_star(&self) -> Rotation3<f64> {
        self.reference.rotation.to_rotation_matrix()
    }

    /// n*: the unit normal of π* in the camera frame with n*ᵀ m̄* = d* > 0 (2): −R* e3 when
    /// the target faces the camera.
    pub fn n_star(&self) -> Unit<Vector3<f64>> {
        normal_from_r_star(&self.r_star(), &self.reference.translation.vector)
    }

    /// z_1*: depth of O_1 in the reference pose.
    pub fn z1_star(&self) -> f64 {
        (self.reference * nalgebra::Point3::from(self.target.points[0])).z
    }

    /// The desired pose at t, (58) integrated from (x_fd(0), R_d(0)).
    pub fn desired_pose(&self, t: f64) -> Isometry3<f64> {
        match self.desired_table.as_deref() {
            Some(table) if !table.is_empty() => {
                let k = table.partition_point(|(tk, _)| *tk <= t);
                if k == 0 {
                    return table[0].1;
                }
                if k == table.len() {
                    return table[k - 1].1;
                }
                let ((t0, a), (t1, b)) = (table[k - 1], table[k]);
                let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
                Isometry3::from_parts(
                    Translation3::from(a.translation.vector.lerp(&b.translation.vector, f)),
                    a.rotation.slerp(&b.rotation, f),
                )
            }
            _ => self.desired_motion.pose_at(&self.desired_start, t),
        }
    }

    /// Projects the target at `cam_from_target` (pixels; None if behind the camera).
    pub fn project(&self, cam_from_target: &Isometry3<f64>) -> Option<Vec<Point2<f64>>> {
        self.target
            .points
            .iter()
            .map(|s| self.camera.project(&(cam_from_target * nalgebra::Point3::from(*s)).coords))
            .collect()
    }
}

/// Where the plant truly is against where the paper's desired trajectory truly is, at one
/// time: the same signals the controller forms, but from exact geometry.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrackingTruth {
    /// x_f (m) and the rotation vector of R, the true pose of F in the camera frame.
    pub x_f: Vector3<f64>,
    pub rotation_vector: Vector3<f64>,
    /// The exact projections p_i of s_i.
    pub corners: Vec<Point2<f64>>,
    /// p_e(true) − p_ed(true) (16)–(17): u, v in pixels, −ln α_1 with α_1 = z_1*/z_1 (10).
    pub e_v: Vector3<f64>,
    /// Θ(true) − Θ_d(true) (18), Θ of R̄ = R R*ᵀ (5).
    pub e_omega: Vector3<f64>,
}

impl Scenario {
    /// The true tracking errors of `cam_from_target` against the desired pose at `t`
    /// (None if a point is behind the camera).
    pub fn tracking_truth(&self, cam_from_target: &Isometry3<f64>, t: f64) -> Option<TrackingTruth> {
        let desired = self.desired_pose(t);
        let r_star_t = self.reference.rotation.inverse();
        let z1_star = self.z1_star();
        let p_e = |pose: &Isometry3<f64>| -> Option<(Vector3<f64>, Vector3<f64>, Vec<Point2<f64>>)> {
            let px = self.project(pose)?;
            let z1 = (pose * nalgebra::Point3::from(self.target.points[0])).z;
            let theta = crate::core::geometry::so3::log(&(pose.rotation * r_star_t).to_rotation_matrix());
            Some((crate::core::signals::p_e(&px[0], z1_star / z1), theta, px))
        };
        let (pe, theta, corners) = p_e(cam_from_target)?;
        let (ped, theta_d, _) = p_e(&desired)?;
        Some(TrackingTruth {
            x_f: cam_from_target.translation.vector,
            rotation_vector: cam_from_target.rotation.scaled_axis(),
            corners,
            e_v: pe - ped,
            e_omega: theta - theta_d,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corrected_r0_is_a_rotation_and_keeps_printed_rows() {
        let r = paper_r0_corrected();
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
        assert!((r[(1, 1)] - 0.4698).abs() < 1e-3 && (r[(2, 2)] + 0.7817).abs() < 1e-3);
        assert!((r[(0, 0)] + 0.4698).abs() < 1e-3 && (r[(0, 1)] + 0.8659).abs() < 1e-3);
    }

    #[test]
    fn projection_reproduces_the_printed_pixels() {
        let s = Scenario::paper();
        let close = |got: &[Point2<f64>], want: [(f64, f64); 4], what: &str| {
            for (g, w) in got.iter().zip(want) {
                // The paper prints whole pixels: each coordinate within rounding (+0.1 px).
                let e = (g.x - w.0).abs().max((g.y - w.1).abs());
                assert!(e < 0.6, "{what}: got ({:.2}, {:.2}), paper ({}, {}), {e:.2} px", g.x, g.y, w.0, w.1);
            }
        };
        close(&s.project(&s.initial).unwrap(), [(170., 182.), (110., 213.), (138., 257.), (199., 224.)], "p_i(0)");
        close(
            &s.project(&s.desired_pose(0.0)).unwrap(),
            [(359., 307.), (343., 246.), (282., 263.), (298., 324.)],
            "p_di(0)",
        );
        close(&s.project(&s.reference).unwrap(), [(349., 319.), (355., 256.), (292., 251.), (286., 314.)], "p_i*");
    }

    #[test]
    fn desired_rd0_matches_56_and_normal_matches_notes() {
        let s = Scenario::paper();
        let rd0 = s.desired_start.rotation.to_rotation_matrix();
        let printed = Matrix3::new(0.9568, -0.2555, -0.1386, -0.2700, -0.9578, -0.0984, -0.1077, 0.1316, -0.9854);
        assert!((rd0.matrix() - printed).abs().max() < 2e-3);
        let n = s.n_star();
        assert!((n.into_inner() - Vector3::new(0.1386, 0.0984, 0.9854)).norm() < 1e-3);
    }

    #[test]
    fn closed_form_desired_motion_matches_numerical_integration() {
        let s = Scenario::paper();
        let m = s.desired_motion;
        let dt = 1e-4;
        let mut pose = s.desired_start;
        let mut t = 0.0;
        while t < 3.0 - 1e-12 {
            // midpoint rule on SE(3)
            let (v, w) = m.velocity_at(t + dt / 2.0);
            let r = pose.rotation.to_rotation_matrix();
            let rmid = r * so3::exp(&(w * dt / 2.0));
            let x = pose.translation.vector + rmid * v * dt;
            let rn = r * so3::exp(&(w * dt));
            pose = iso(x, rn);
            t += dt;
        }
        let exact = s.desired_pose(3.0);
        assert!((exact.translation.vector - pose.translation.vector).norm() < 1e-7);
        assert!(exact.rotation.angle_to(&pose.rotation) < 1e-7);
    }

    /// At the paper's scale (a 63 px tag, 4 m away) the tilt is what noise spoils: fitted
    /// in pixels, the known-normal decomposition's rotation error is several times smaller
    /// than fitted in the Frobenius norm of H, and both are exact without noise.
    #[test]
    fn known_normal_fit_in_pixels_beats_the_frobenius_fit_under_noise() {
        use crate::core::geometry::homography::*;
        use crate::core::geometry::so3;
        use nalgebra::{Point2, Rotation3, Vector3};
        let sc = Scenario::paper();
        let reference_px = sc.project(&sc.reference).unwrap();
        let refn: Vec<Vector3<f64>> = reference_px.iter().map(|p| sc.camera.ray_from_pixel(p)).collect();
        let normal = crate::core::geometry::normal_from_r_star(&sc.r_star(), &sc.reference.translation.vector);
        let pose = sc.desired_pose(12.0);
        let truth = pose.rotation.to_rotation_matrix() * sc.reference.rotation.to_rotation_matrix().inverse();
        let px = sc.project(&pose).unwrap();
        let fit = |p: &[Point2<f64>]| {
            let h = euclidean(&estimate(&reference_px, p).unwrap(), &sc.camera, &refn).unwrap();
            let f = decompose_with_normal(&h, &normal);
            let q = refine_with_normal_in_pixels(&f, &sc.camera, &refn, p);
            (so3::angle_between(&f.rotation, &truth), so3::angle_between(&q.rotation, &truth))
        };
        let (f0, q0) = fit(&px);
        assert!(f0 < 1e-8 && q0 < 1e-8, "{f0} {q0}");
        let mut rng = crate::core::rng::Rng::new(3);
        let (mut f2, mut q2) = (0.0, 0.0);
        for _ in 0..2000 {
            let noisy: Vec<Point2<f64>> =
                px.iter().map(|p| Point2::new(p.x + 0.04 * rng.normal(), p.y + 0.04 * rng.normal())).collect();
            let (f, q) = fit(&noisy);
            f2 += f * f;
            q2 += q * q;
        }
        let (f, q) = ((f2 / 2000.0).sqrt().to_degrees(), (q2 / 2000.0).sqrt().to_degrees());
        assert!(q < f / 2.5, "pixels {q:.3}°, Frobenius {f:.3}°");
        // Extra starts (here a rotation near the truth, as the plan's R̄_d is when tracking
        // works): the kept fit is never worse in pixels, and at more noise, where the tilt's
        // two minima compete, it is nearer the truth.
        let prior = |starts: Vec<Rotation3<f64>>| Prior {
            normal: Some(normal),
            previous: None,
            normal_fit: NormalFit::Pixels,
            starts,
        };
        let near = so3::exp(&Vector3::new(0.01, -0.01, 0.0)) * truth;
        let (mut plain2, mut started2) = (0.0, 0.0);
        for _ in 0..2000 {
            let noisy: Vec<Point2<f64>> =
                px.iter().map(|p| Point2::new(p.x + 0.3 * rng.normal(), p.y + 0.3 * rng.normal())).collect();
            let a = reconstruct(&sc.camera, &reference_px, &noisy, &prior(vec![])).unwrap();
            let b = reconstruct(&sc.camera, &reference_px, &noisy, &prior(vec![near])).unwrap();
            let (a, b) = (a.best(), b.best());
            assert!(pixel_cost(b, &sc.camera, &refn, &noisy) <= pixel_cost(a, &sc.camera, &refn, &noisy) + 1e-9);
            plain2 += so3::angle_between(&a.rotation, &truth).powi(2);
            started2 += so3::angle_between(&b.rotation, &truth).powi(2);
        }
        assert!(
            started2 < 0.8 * plain2,
            "with a start near the truth {:.2}°, without {:.2}°",
            (started2 / 2000.0).sqrt().to_degrees(),
            (plain2 / 2000.0).sqrt().to_degrees()
        );
    }
}
