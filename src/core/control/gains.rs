//! Gain sets: K_v, K_ω (diagonal), γ_1 and Γ_2 (diagonal), with the paper's presets.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Control and adaptation gains of (28)–(31) / (47)–(49). Diagonal matrices are stored as
/// their diagonals.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    pub k_v: Vector3<f64>,
    pub k_omega: Vector3<f64>,
    pub gamma1: f64,
    pub gamma2: Vector3<f64>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GainsError {
    #[error("gain {name} must be finite and positive, got {value}")]
    NotPositive { name: &'static str, value: f64 },
}

impl Gains {
    /// The noise-free gains (59): K_v = diag{6, 8, 5}, K_ω = diag{0.6, 0.8, 0.7},
    /// γ_1 = 3·10⁻⁶, Γ_2 = 10⁻⁵·diag{4.2, 5.6, 2.8}.
    pub fn paper_noise_free() -> Self {
        Self {
            k_v: Vector3::new(6.0, 8.0, 5.0),
            k_omega: Vector3::new(0.6, 0.8, 0.7),
            gamma1: 3e-6,
            gamma2: Vector3::new(4.2e-5, 5.6e-5, 2.8e-5),
        }
    }

    /// The noise-injected gains (60): K_v = diag{17, 11, 9}, K_ω = diag{0.4, 0.4, 0.4},
    /// γ_1 = 5·10⁻⁷, Γ_2 = 10⁻⁵·diag{2.4, 3.2, 1.6}.
    pub fn paper_noisy() -> Self {
        Self {
            k_v: Vector3::new(17.0, 11.0, 9.0),
            k_omega: Vector3::new(0.4, 0.4, 0.4),
            gamma1: 5e-7,
            gamma2: Vector3::new(2.4e-5, 3.2e-5, 1.6e-5),
        }
    }

    /// Camera-in-hand (our choice; the paper simulates only the fixed camera): K_v, K_ω of
    /// (59) and γ_1 = 10⁻³. Without ŝ_1 the feed-forward ẑ_1* ṗ_ed must be learned by
    /// (49) alone; with γ_1 = 3·10⁻⁶ it would take minutes (measured: 45 px error at 20 s,
    /// against 0.02 px with 10⁻³; see tests/closed_loop_ideal.rs).
    pub fn camera_in_hand() -> Self {
        Self { gamma1: 1e-3, ..Self::paper_noise_free() }
    }

    /// A preset by name: `paper59` / `noise-free`, `paper60` / `noisy`, `in-hand`.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "paper59" | "noise-free" | "59" => Some(Self::paper_noise_free()),
            "paper60" | "noisy" | "60" => Some(Self::paper_noisy()),
            "in-hand" | "camera-in-hand" => Some(Self::camera_in_hand()),
            _ => None,
        }
    }

    /// All gains must be positive (Section V-B).
    pub fn validate(&self) -> Result<(), GainsError> {
        let named = [
            ("k_v[0]", self.k_v.x),
            ("k_v[1]", self.k_v.y),
            ("k_v[2]", self.k_v.z),
            ("k_omega[0]", self.k_omega.x),
            ("k_omega[1]", self.k_omega.y),
            ("k_omega[2]", self.k_omega.z),
            ("gamma1", self.gamma1),
            ("gamma2[0]", self.gamma2.x),
            ("gamma2[1]", self.gamma2.y),
            ("gamma2[2]", self.gamma2.z),
        ];
        for (name, value) in named {
            if !(value.is_finite() && value > 0.0) {
                return Err(GainsError::NotPositive { name, value });
            }
        }
        Ok(())
    }
}

/// What a plan's scene is like, in the units the gains act on: the depth z_1* of O_1 at the
/// reference (m), the focal length (px), and the RMS rates of the desired signals over the
/// plan, |ṗ_ed| (px/s, the log-depth component with them, as the laws take it) and |Θ̇_d|
/// (rad/s). docs/equations.md derives how the gains follow from them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskScale {
    pub z1_star_m: f64,
    pub focal_px: f64,
    pub p_dot_rms: f64,
    pub theta_dot_rms: f64,
    /// RMS distance of the desired p_1 from the principal point, px.
    pub offset_px: f64,
    /// How far off the image lets a point be seen: the farthest image corner from the
    /// principal point over the focal length (the tangent of that ray's angle to the axis).
    pub reach: f64,
}

impl TaskScale {
    /// The scale of a desired trajectory, given by samples of it (e.g. at 200 midpoints over
    /// the plan: [`crate::core::desired::DesiredTrajectory::task_scale`]), seen by `camera`
    /// with the target's first point at depth `z1_star_m` at the reference.
    pub fn of(
        samples: impl ExactSizeIterator<Item = super::Desired>,
        camera: &crate::core::camera::Intrinsics,
        z1_star_m: f64,
    ) -> Self {
        let n = samples.len().max(1);
        let (mut p2, mut w2, mut o2) = (0.0, 0.0, 0.0);
        for d in samples {
            p2 += d.p_ed_dot.norm_squared();
            w2 += d.theta_d_dot.norm_squared();
            o2 += (d.p_ed.x - camera.u0_px).powi(2) + (d.p_ed.y - camera.v0_px).powi(2);
        }
        Self {
            z1_star_m,
            focal_px: (camera.fu_px * camera.fv_px).sqrt(),
            p_dot_rms: (p2 / n as f64).sqrt(),
            theta_dot_rms: (w2 / n as f64).sqrt(),
            offset_px: (o2 / n as f64).sqrt(),
            reach: image_reach(camera),
        }
    }
}

/// The farthest corner of `camera`'s image from its principal point, over the focal length.
fn image_reach(camera: &crate::core::camera::Intrinsics) -> f64 {
    let (w, h) = (camera.width_px as f64, camera.height_px as f64);
    let du = camera.u0_px.abs().max((w - camera.u0_px).abs()) / camera.fu_px;
    let dv = camera.v0_px.abs().max((h - camera.v0_px).abs()) / camera.fv_px;
    du.hypot(dv)
}

/// Limits on how fast the command may change between frames: ‖Δv‖ ≤ a_max·Δt (m/s²) and
/// ‖Δω‖ ≤ α_max·Δt (rad/s²).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AccelLimits {
    pub a_max: f64,
    pub alpha_max: f64,
}

/// Gains as closed-loop time constants, seconds: of e_v (τ_v) and e_ω (τ_ω), and of the
/// adaptation of ẑ_1* (τ_z) and ŝ_1 (τ_s). [`TimeConstants::gains`] turns them into K_v, K_ω,
/// γ_1, Γ_2 for a scene, so that the same time constants behave the same whatever the
/// camera's pixel scale, the target's depth and the configuration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimeConstants {
    pub tau_v: f64,
    pub tau_omega: f64,
    pub tau_z: f64,
    pub tau_s: f64,
}

impl Default for TimeConstants {
    /// τ_v 0.3 s (nine frame periods at 30 frames/s), τ_ω 0.7 s (the paper's K_ω (59) is
    /// 1.25–1.67 s; 0.5 s loses the tag from the paper's start: a fast rotation loop swings
    /// ω, and with it the ŝ_1 update (31), far in a start that far off), 2 s for the
    /// adaptation. Chosen on the paper's scene and the MuJoCo arm's (docs/experiments.md).
    fn default() -> Self {
        Self { tau_v: 0.3, tau_omega: 0.7, tau_z: 2.0, tau_s: 2.0 }
    }
}

impl TimeConstants {
    /// The gains for `scale` and `configuration` (docs/equations.md, "Gains from time
    /// constants"): K_v = z_1*/τ_v from z_1* ė_v = −K_v e_v (33); K_ω = 1/τ_ω from
    /// ė_ω = −K_ω e_ω; γ_1 = K_v/(τ_z Y²) with Y the RMS regressor of (30)/(49) (|ṗ_ed|, and
    /// in hand also f |Θ̇_d| from A_e L_v [m_1]× ω); Γ_2 = K_v/(τ_s f² |Θ̇_d|²) for (31).
    /// Rates below 1 % of the focal length per second (px/s) or 0.02 rad/s count as those
    /// floors (a plan that hardly moves: adaptation then has little to learn from anyway).
    pub fn gains(&self, scale: &TaskScale, configuration: super::Configuration) -> Gains {
        let f = scale.focal_px.max(1.0);
        let p = scale.p_dot_rms.max(0.01 * f);
        let w = scale.theta_dot_rms.max(0.02);
        let k_v = scale.z1_star_m.max(1e-3) / self.tau_v;
        let y2 = regressor2(scale, configuration, p, w);
        let gamma2 = k_v / (self.tau_s * f * f * w * w);
        Gains {
            k_v: Vector3::repeat(k_v),
            k_omega: Vector3::repeat(1.0 / self.tau_omega),
            gamma1: k_v / (self.tau_z * y2),
            gamma2: Vector3::repeat(gamma2),
        }
    }

    /// The acceleration limits that go with these time constants on `scale` (docs/equations.md,
    /// "Acceleration limits"): the command may reach the largest the laws give from rest in
    /// one time constant. The largest e_v the camera can see is O_1 at the image's farthest
    /// corner, |m_1 − m_1d| ≈ reach, which K_v = z_1*/τ_v turns into ‖v‖ ≈ z_1* reach/τ_v;
    /// the largest e_ω a half turn, ‖ω‖ ≈ π/τ_ω. So a_max = z_1* reach/τ_v², α_max = π/τ_ω².
    /// The laws' own exponential decay changes the command at 1/τ of its size per second, so
    /// within these limits; what they bound is the step from rest at the first frame (the
    /// paper's start: 2 m/s and 2.8 rad/s in one frame period on its scene) and the stop at
    /// the plan's end, which they ramp over a few frames.
    pub fn limits(&self, scale: &TaskScale) -> AccelLimits {
        AccelLimits {
            a_max: scale.z1_star_m.max(1e-3) * scale.reach.max(1e-3) / (self.tau_v * self.tau_v),
            alpha_max: std::f64::consts::PI / (self.tau_omega * self.tau_omega),
        }
    }

    pub fn validate(&self) -> Result<(), GainsError> {
        for (name, value) in
            [("tau_v", self.tau_v), ("tau_omega", self.tau_omega), ("tau_z", self.tau_z), ("tau_s", self.tau_s)]
        {
            if !(value.is_finite() && value > 0.0 && value <= 1e6) {
                return Err(GainsError::NotPositive { name, value });
            }
        }
        Ok(())
    }
}

/// The mean square of the regressor that multiplies e_v in the ẑ_1* update: ṗ_ed in (30);
/// A_e L_v [m_1]× ω_c − ṗ_ed in (49), where A_e L_v [m_1]× ω is about |Θ̇_d| times O_1's
/// distance from the principal point in pixels (m_1 × ω for m_1 = (x/z, y/z, 1)).
fn regressor2(scale: &TaskScale, configuration: super::Configuration, p: f64, w: f64) -> f64 {
    match configuration {
        super::Configuration::FixedCamera => p * p,
        super::Configuration::CameraInHand => p * p + (w * scale.offset_px) * (w * scale.offset_px),
    }
}

impl Gains {
    /// The time constants these gains give on `scale` (the inverse of [`TimeConstants::gains`],
    /// per axis the slowest).
    pub fn time_constants(&self, scale: &TaskScale, configuration: super::Configuration) -> TimeConstants {
        let f = scale.focal_px.max(1.0);
        let p = scale.p_dot_rms.max(0.01 * f);
        let w = scale.theta_dot_rms.max(0.02);
        let k_v = self.k_v.min();
        let y2 = regressor2(scale, configuration, p, w);
        TimeConstants {
            tau_v: scale.z1_star_m / k_v,
            tau_omega: 1.0 / self.k_omega.min(),
            tau_z: k_v / (self.gamma1 * y2),
            tau_s: k_v / (self.gamma2.min() * f * f * w * w),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_constants_scale_with_depth_and_pixels_as_the_laws_do() {
        let tc = TimeConstants::default();
        let cfg = super::super::Configuration::FixedCamera;
        let s = TaskScale {
            z1_star_m: 3.7,
            focal_px: 1267.5,
            p_dot_rms: 60.0,
            theta_dot_rms: 0.3,
            offset_px: 90.0,
            reach: 0.3,
        };
        let g = tc.gains(&s, cfg);
        // A scene k times larger (depths and motions): K_v, γ_1, Γ_2 k times larger, K_ω the same.
        let big = tc.gains(&TaskScale { z1_star_m: 3.7 * 4.0, ..s }, cfg);
        assert!((big.k_v.x / g.k_v.x - 4.0).abs() < 1e-12 && big.k_omega == g.k_omega);
        assert!((big.gamma1 / g.gamma1 - 4.0).abs() < 1e-12 && (big.gamma2.x / g.gamma2.x - 4.0).abs() < 1e-12);
        // A camera c times finer (pixels and pixel rates c times larger): K the same, γ 1/c².
        let fine = tc.gains(&TaskScale { focal_px: 1267.5 * 3.0, p_dot_rms: 180.0, offset_px: 270.0, ..s }, cfg);
        assert_eq!(fine.k_v, g.k_v);
        assert!(
            (fine.gamma1 * 9.0 / g.gamma1 - 1.0).abs() < 1e-12
                && (fine.gamma2.x * 9.0 / g.gamma2.x - 1.0).abs() < 1e-12
        );
        // And back: the time constants asked for.
        let back = g.time_constants(&s, cfg);
        for (a, b) in
            [(back.tau_v, tc.tau_v), (back.tau_omega, tc.tau_omega), (back.tau_z, tc.tau_z), (back.tau_s, tc.tau_s)]
        {
            assert!((a - b).abs() < 1e-9, "{a} {b}");
        }
        assert!(g.validate().is_ok());
        // The limits: a_max with depth, nothing with pixels (the reach is a ratio), α_max with neither.
        let (l, l_big) = (tc.limits(&s), tc.limits(&TaskScale { z1_star_m: 3.7 * 4.0, ..s }));
        assert!((l_big.a_max / l.a_max - 4.0).abs() < 1e-12 && l_big.alpha_max == l.alpha_max);
        assert!((l.a_max - 3.7 * 0.3 / 0.09).abs() < 1e-9 && (l.alpha_max - std::f64::consts::PI / 0.49).abs() < 1e-9);
        assert!(TimeConstants { tau_v: -1.0, ..tc }.validate().is_err());
        assert!(TimeConstants { tau_z: f64::NAN, ..tc }.validate().is_err());
    }

    #[test]
    fn presets_are_valid_and_distinct() {
        assert!(Gains::paper_noise_free().validate().is_ok());
        assert!(Gains::paper_noisy().validate().is_ok());
        assert_ne!(Gains::preset("paper59"), Gains::preset("paper60"));
        assert!(Gains::preset("nope").is_none());
        let mut g = Gains::paper_noise_free();
        g.gamma1 = 0.0;
        assert!(g.validate().is_err());
    }
}
