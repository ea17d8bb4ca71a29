//! The adaptive controllers of the paper: the fixed-camera law (28)–(31) and the
//! camera-in-hand extension (47)–(49), the gain presets (59)/(60), the adaptive estimates
//! and the Lyapunov function (36).
//!
//! Owns: the control laws as pure steps `step(&self, &mut Estimates, &Measurement,
//! &Desired, dt) -> Command`. Never touches: I/O, OpenCV, AprilTag, Rerun.

#[cfg(test)]
mod by_hand;
mod camera_in_hand;
mod fixed_camera;
mod gains;

pub use camera_in_hand::CameraInHand;
pub use fixed_camera::FixedCamera;
pub use gains::{AccelLimits, Gains, GainsError, TaskScale, TimeConstants};

use nalgebra::{Matrix3, Point2, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::core::camera::Intrinsics;

/// Who moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Configuration {
    /// Fixed camera, the target (end-effector) moves with (v_e, ω_e) expressed in F:
    /// ẋ_f = R v_e, Ṙ = R [ω_e]× (61), (77).
    #[default]
    FixedCamera,
    /// Camera-in-hand, the camera moves with (v_c, ω_c) expressed in its own frame:
    /// ṁ̄ = −v_c + [m̄]× ω_c (45), [ω_c]× = −Ṙ Rᵀ (44).
    CameraInHand,
}

/// What one image tells the controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// p_1: pixel coordinates of target point O_1 (13).
    pub p1_px: Point2<f64>,
    /// α_1 = z_1*/z_1 (10).
    pub alpha1: f64,
    /// Θ = uθ of R̄ (19) (camera-in-hand: of R (40)).
    pub theta: Vector3<f64>,
    /// R̄ itself (fixed camera: R = R̄ R* is formed from it with the configured R* (5)).
    pub rotation_bar: Rotation3<f64>,
}

/// The desired signals and their feed-forward derivatives at one instant (Remark 3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Desired {
    pub p_ed: Vector3<f64>,
    pub p_ed_dot: Vector3<f64>,
    pub theta_d: Vector3<f64>,
    pub theta_d_dot: Vector3<f64>,
}

/// The adaptive estimates ẑ_1* and ŝ_1 (ŝ_1 is unused by the camera-in-hand law).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimates {
    pub z1_star: f64,
    pub s1: Vector3<f64>,
}

impl Estimates {
    /// The estimates moved by a command's rates, (30)–(31) or (49), over `dt_secs` (explicit
    /// Euler; the camera-in-hand command's ŝ_1 rate is zero).
    pub fn advance(&mut self, c: &Command, dt_secs: f64) {
        self.z1_star += c.z1_star_rate * dt_secs;
        self.s1 += c.s1_rate * dt_secs;
    }
}

impl Default for Estimates {
    /// ẑ_1*(0) = 0, ŝ_1(0) = 0: the paper states no initial estimates; zero assumes nothing.
    fn default() -> Self {
        Self { z1_star: 0.0, s1: Vector3::zeros() }
    }
}

/// The output of one control step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Linear velocity: v_e (29) in F (fixed camera) or v_c (48) in the camera frame.
    pub v: Vector3<f64>,
    /// Angular velocity: ω_e (28) or ω_c (47).
    pub omega: Vector3<f64>,
    /// e_v (16).
    pub e_v: Vector3<f64>,
    /// e_ω (18).
    pub e_omega: Vector3<f64>,
    /// ẑ_1* rate used for the update, (30) or (49).
    pub z1_star_rate: f64,
    /// ŝ_1 rate used for the update, (31) (zero for camera-in-hand).
    pub s1_rate: Vector3<f64>,
}

/// Adaptation gated by the error (ours, not the paper's): the rates (30), (31), (49) scaled by
/// g = 1 / (1 + (|e_v(u,v)| / e_v_px)² + (|e_ω| / e_omega_rad)²). The updates are gradients
/// whose premise is tracking — an error made by the estimates' own error, e_v ≈ z̃_1 Y / K_v —
/// and a far start's error is not that: with ω large and e_v hundreds of pixels, (31) and (49)
/// drive estimates that the plan gave almost exactly (ẑ_1*(0), ŝ_1(0)) far off, and the second
/// half of a run is spent winning them back (0.3 m scene: 0.088 px with the plain rates, 0.017
/// without adaptation). Near the plan (errors of a few pixels) g ≈ 1 and the laws are the
/// paper's. The price: the Lyapunov function (36) no longer has V̇ ≤ 0 while g < 1 (the
/// cross term (1 − g) z̃_1 e_vᵀ Y remains); the feedback alone decays that transient.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdaptationGate {
    pub e_v_px: f64,
    pub e_omega_rad: f64,
}

impl AdaptationGate {
    /// For a camera of focal length `focal_px`: 2 % of it (12 px at f = 580 px) and 0.05 rad (2.9°).
    pub fn for_focal(focal_px: f64) -> Self {
        Self { e_v_px: 0.02 * focal_px.max(1.0), e_omega_rad: 0.05 }
    }

    /// g for the errors (16), (18).
    pub fn factor(&self, e_v: &Vector3<f64>, e_omega: &Vector3<f64>) -> f64 {
        let v = e_v.x.hypot(e_v.y) / self.e_v_px;
        let w = e_omega.norm() / self.e_omega_rad;
        1.0 / (1.0 + v * v + w * w)
    }
}

/// L_v of (27) from the normalized coordinates of O_1 (m_1 = A⁻¹ p_1).
pub fn l_v(m1x: f64, m1y: f64) -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, -m1x, 0.0, 1.0, -m1y, 0.0, 0.0, 1.0)
}

/// A_e L_v (Remark 4: invertible upper triangular) and m_1 for a pixel p_1.
pub(crate) fn ae_lv(camera: &Intrinsics, p1: &Point2<f64>) -> (Matrix3<f64>, Vector3<f64>) {
    let m = camera.ray_from_pixel(p1);
    (camera.matrix_e() * l_v(m.x, m.y), m)
}

/// The Lyapunov function (36):
/// V = ½ e_ωᵀe_ω + (z_1*/2) e_vᵀe_v + z̃_1*²/(2γ_1) + ½ s̃_1ᵀ Γ_2⁻¹ s̃_1,
/// with z̃ = z_1* − ẑ_1*, s̃ = s_1 − ŝ_1 (34). Pass `s1_true = None` for the camera-in-hand
/// form (Section VII: the s̃_1 term removed).
pub fn lyapunov(
    gains: &Gains,
    e_omega: &Vector3<f64>,
    e_v: &Vector3<f64>,
    z1_star_true: f64,
    s1_true: Option<&Vector3<f64>>,
    est: &Estimates,
) -> f64 {
    let zt = z1_star_true - est.z1_star;
    let mut v = 0.5 * e_omega.dot(e_omega) + 0.5 * z1_star_true * e_v.dot(e_v) + zt * zt / (2.0 * gains.gamma1);
    if let Some(s1) = s1_true {
        let st = s1 - est.s1;
        v += 0.5 * st.component_div(&gains.gamma2).dot(&st);
    }
    v
}
