//! Fixed camera, target on the end-effector: (28)–(31).

use nalgebra::{Rotation3, Vector3};

use super::{ae_lv, Command, Desired, Estimates, Gains, Measurement};
use crate::core::camera::Intrinsics;
use crate::core::geometry::so3::{l_omega_inverse, skew};
use crate::core::signals;

/// The fixed-camera controller: the camera A, the gains and the (possibly coarse) R* used
/// to form R = R̄ R* from (5).
#[derive(Clone, Debug, PartialEq)]
pub struct FixedCamera {
    pub camera: Intrinsics,
    pub gains: Gains,
    pub r_star: Rotation3<f64>,
}

impl FixedCamera {
    /// The command for the current estimates, without updating them.
    pub fn command(&self, est: &Estimates, m: &Measurement, d: &Desired) -> Command {
        let g = &self.gains;
        let kv = g.k_v;
        let kw = g.k_omega;
        let r = m.rotation_bar * self.r_star; // R = R̄ R* (5)
        let rt = r.transpose();
        let e_v = signals::e_v(&signals::p_e(&m.p1_px, m.alpha1), &d.p_ed); // (16)
        let e_w = signals::e_omega(&m.theta, &d.theta_d); // (18)
                                                          // (28): ω_e = Rᵀ L_ω⁻¹ (Θ̇_d − K_ω e_ω)
        let omega = rt * (l_omega_inverse(&m.theta) * (d.theta_d_dot - kw.component_mul(&e_w)));
        // (29): v_e = −(1/α_1) Rᵀ (A_e L_v)⁻¹ (K_v e_v − ẑ_1* ṗ_ed) − [ω_e]× ŝ_1
        let (ael, _) = ae_lv(&self.camera, &m.p1_px);
        let ael_inv = ael.try_inverse().unwrap_or_else(nalgebra::Matrix3::zeros); // Remark 4: invertible
        let v = -(1.0 / m.alpha1) * (rt * (ael_inv * (kv.component_mul(&e_v) - est.z1_star * d.p_ed_dot)))
            - omega.cross(&est.s1);
        // (30): dẑ_1*/dt = −γ_1 e_vᵀ ṗ_ed
        let z1_star_rate = -g.gamma1 * e_v.dot(&d.p_ed_dot);
        // (31): dŝ_1/dt = −α_1 Γ_2 [ω_e]× Rᵀ L_vᵀ A_eᵀ e_v   (A_e L_v)ᵀ = L_vᵀ A_eᵀ
        let s1_rate: Vector3<f64> =
            -m.alpha1 * g.gamma2.component_mul(&(skew(&omega) * (rt * (ael.transpose() * e_v))));
        Command { v, omega, e_v, e_omega: e_w, z1_star_rate, s1_rate }
    }

    /// One step: the command, then the estimates integrated over `dt_secs` (explicit Euler).
    pub fn step(&self, est: &mut Estimates, m: &Measurement, d: &Desired, dt_secs: f64) -> Command {
        let c = self.command(est, m, d);
        est.advance(&c, dt_secs);
        c
    }
}
