//! Camera-in-hand extension: (47)–(49).

use super::{ae_lv, Command, Desired, Estimates, Gains, Measurement};
use crate::core::camera::Intrinsics;
use crate::core::geometry::so3::{l_omega_inverse, skew};
use crate::core::signals;
use nalgebra::Vector3;

/// The camera-in-hand controller: the camera A and the gains (Γ_2 unused).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInHand {
    pub camera: Intrinsics,
    pub gains: Gains,
}

impl CameraInHand {
    /// The command for the current estimates, without updating them.
    pub fn command(&self, est: &Estimates, m: &Measurement, d: &Desired) -> Command {
        let g = &self.gains;
        let e_v = signals::e_v(&signals::p_e(&m.p1_px, m.alpha1), &d.p_ed); // (16)
        let e_w = signals::e_omega(&m.theta, &d.theta_d); // (18)
                                                          // (47): ω_c = L_ω⁻¹ (K_ω e_ω − Θ̇_d)
        let omega = l_omega_inverse(&m.theta) * (g.k_omega.component_mul(&e_w) - d.theta_d_dot);
        let (ael, m1) = ae_lv(&self.camera, &m.p1_px);
        let ael_inv = ael.try_inverse().unwrap_or_else(nalgebra::Matrix3::zeros); // Remark 4: invertible
        let m1x_w = skew(&m1) * omega; // [m_1]× ω_c
                                       // (48): v_c = (1/α_1)(A_e L_v)⁻¹(K_v e_v − ẑ_1* ṗ_ed) + (1/α_1)[m_1]× ω_c ẑ_1*
        let v = (1.0 / m.alpha1) * (ael_inv * (g.k_v.component_mul(&e_v) - est.z1_star * d.p_ed_dot))
            + (est.z1_star / m.alpha1) * m1x_w;
        // (49): dẑ_1*/dt = γ_1 e_vᵀ (A_e L_v [m_1]× ω_c − ṗ_ed)
        let z1_star_rate = g.gamma1 * e_v.dot(&(ael * m1x_w - d.p_ed_dot));
        Command { v, omega, e_v, e_omega: e_w, z1_star_rate, s1_rate: Vector3::zeros() }
    }

    /// One step: the command, then ẑ_1* integrated over `dt_secs` (explicit Euler).
    pub fn step(&self, est: &mut Estimates, m: &Measurement, d: &Desired, dt_secs: f64) -> Command {
        let c = self.command(est, m, d);
        est.advance(&c, dt_secs);
        c
    }
}
