//! The paper's signals and matrices written out by hand, for the unit tests of both laws: a
//! skewed camera with O_1 off its principal point, and the terms (14)–(27) the two laws share,
//! computed here from the equations and not through the laws' code.

use nalgebra::{Matrix3, Vector3};

use super::{Desired, Gains, Measurement};
use crate::core::camera::Intrinsics;

/// [x]× written out.
pub fn cross(x: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -x.z, x.y, x.z, 0.0, -x.x, -x.y, x.x, 0.0)
}

/// L_ω of (23) for Θ = u θ.
pub fn l_omega_23(theta: &Vector3<f64>) -> Matrix3<f64> {
    let th = theta.norm();
    let ux = cross(&(theta / th));
    let sinc = |x: f64| x.sin() / x;
    Matrix3::identity() - ux * (th / 2.0) + ux * ux * (1.0 - sinc(th) / sinc(th / 2.0).powi(2))
}

/// `a` equals the hand-computed `b` to 1e-12 of its size.
pub fn close(a: &Vector3<f64>, b: &Vector3<f64>, what: &str) {
    assert!((a - b).norm() <= 1e-12 * b.norm().max(1e-300), "{what}: {a:?} against (hand) {b:?}");
}

/// A camera skewed by φ = 1.45 rad, its principal point off the image centre.
pub fn skewed_camera() -> Intrinsics {
    Intrinsics {
        fu_px: 1210.0,
        fv_px: 1190.0,
        u0_px: 301.0,
        v0_px: 247.0,
        skew_angle_rad: 1.45,
        width_px: 640,
        height_px: 480,
        distortion: Default::default(),
    }
}

/// Unequal gains on every axis, with the adaptation gains γ_1 and Γ_2 given.
pub fn gains(gamma1: f64, gamma2: Vector3<f64>) -> Gains {
    Gains { k_v: Vector3::new(6.0, 8.0, 5.0), k_omega: Vector3::new(0.6, 0.8, 0.7), gamma1, gamma2 }
}

/// The terms both laws are made of, by hand.
pub struct Terms {
    /// A_e (26).
    pub a_e: Matrix3<f64>,
    /// m_1 (14).
    pub m1: Vector3<f64>,
    /// L_v (27).
    pub l_v: Matrix3<f64>,
    /// e_v (16).
    pub e_v: Vector3<f64>,
    /// e_ω (18).
    pub e_w: Vector3<f64>,
    /// K_v.
    pub k_v: Matrix3<f64>,
    /// K_ω.
    pub k_w: Matrix3<f64>,
}

pub fn terms(camera: &Intrinsics, gains: &Gains, m: &Measurement, d: &Desired) -> Terms {
    let (fu, fv, u0, v0, phi) = (camera.fu_px, camera.fv_px, camera.u0_px, camera.v0_px, camera.skew_angle_rad);
    let a = Matrix3::new(fu, -fu * phi.cos() / phi.sin(), u0, 0.0, fv / phi.sin(), v0, 0.0, 0.0, 1.0); // (52)
    let a_e = a - Matrix3::new(0.0, 0.0, u0, 0.0, 0.0, v0, 0.0, 0.0, 0.0); // (26)
    let m1 = a.try_inverse().unwrap() * Vector3::new(m.p1_px.x, m.p1_px.y, 1.0); // (14)
    let l_v = Matrix3::new(1.0, 0.0, -m1.x / m1.z, 0.0, 1.0, -m1.y / m1.z, 0.0, 0.0, 1.0); // (27)
    let p_e = Vector3::new(m.p1_px.x, m.p1_px.y, -m.alpha1.ln()); // (17)
    let e_v = p_e - d.p_ed; // (16)
    let e_w = m.theta - d.theta_d; // (18)
    let k_v = Matrix3::from_diagonal(&gains.k_v);
    let k_w = Matrix3::from_diagonal(&gains.k_omega);
    Terms { a_e, m1, l_v, e_v, e_w, k_v, k_w }
}
