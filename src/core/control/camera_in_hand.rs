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

#[cfg(test)]
mod tests {
    //! One step of (47)–(49) against the equations written out here from the paper, on
    //! inputs chosen so that every term counts (a skewed camera, O_1 off the principal
    //! point, a rotation of about a radian, non-zero feed-forward and ẑ_1*).
    use super::*;
    use crate::core::control::by_hand::{close, cross, gains, l_omega_23, skewed_camera, terms, Terms};
    use crate::core::control::{Desired, Measurement};
    use nalgebra::{Point2, Rotation3};

    #[test]
    fn one_step_is_the_papers_47_to_49() {
        let (camera, gains) = (skewed_camera(), gains(1e-3, Vector3::new(4.2e-5, 5.6e-5, 2.8e-5)));
        let law = CameraInHand { camera: camera.clone(), gains: gains.clone() };
        let theta = Vector3::new(-0.4, 0.6, 0.7);
        let m =
            Measurement { p1_px: Point2::new(352.5, 198.25), alpha1: 1.08, theta, rotation_bar: Rotation3::new(theta) };
        let d = Desired {
            p_ed: Vector3::new(340.0, 221.0, -0.05),
            p_ed_dot: Vector3::new(12.0, -7.0, 0.02),
            theta_d: Vector3::new(-0.35, 0.5, 0.75),
            theta_d_dot: Vector3::new(0.05, 0.02, -0.1),
        };
        // ŝ_1 is not part of (47)–(49): a non-zero one must change nothing.
        let est0 = Estimates { z1_star: 0.45, s1: Vector3::new(0.3, -0.2, 0.1) };
        let dt = 0.01;
        let mut est = est0;
        let c = law.step(&mut est, &m, &d, dt);

        // The paper's signals and matrices, by hand.
        let Terms { a_e, m1, l_v, e_v, e_w, k_v, k_w } = terms(&camera, &gains, &m, &d);
        let omega = l_omega_23(&theta).try_inverse().unwrap() * (k_w * e_w - d.theta_d_dot); // (47)
        let ael = a_e * l_v;
        let v = (1.0 / m.alpha1) * ael.try_inverse().unwrap() * (k_v * e_v - est0.z1_star * d.p_ed_dot)
            + (1.0 / m.alpha1) * cross(&m1) * omega * est0.z1_star; // (48)
        let z_rate = gains.gamma1 * e_v.dot(&(ael * cross(&m1) * omega - d.p_ed_dot)); // (49)

        close(&c.e_v, &e_v, "e_v (16)");
        close(&c.e_omega, &e_w, "e_ω (18)");
        close(&c.omega, &omega, "ω_c (47)");
        close(&c.v, &v, "v_c (48)");
        assert!((c.z1_star_rate - z_rate).abs() <= 1e-12 * z_rate.abs(), "(49): {} against {z_rate}", c.z1_star_rate);
        assert_eq!(c.s1_rate, Vector3::zeros(), "no ŝ_1 in hand");
        assert!((est.z1_star - (est0.z1_star + z_rate * dt)).abs() < 1e-15);
        assert_eq!(est.s1, est0.s1);
        // Every term is in play.
        assert!(z_rate.abs() > 1e-3 && (cross(&m1) * omega * est0.z1_star).norm() > 1e-3);

        // The closed loops: (43) with (47) gives (50), ė_ω = −K_ω e_ω; (46) with (48) gives (51),
        // z_1* ė_v = −K_v e_v + (A_e L_v [m_1]× ω_c − ṗ_ed) z̃_1*, for a true z_1* other than ẑ_1*.
        let e_w_dot = -l_omega_23(&theta) * omega - d.theta_d_dot; // (43)
        close(&e_w_dot, &(-(k_w * e_w)), "(50)");
        let z1 = 0.5;
        let z_e_v_dot = -m.alpha1 * ael * v + (ael * cross(&m1) * omega - d.p_ed_dot) * z1; // (46)
        let want = -(k_v * e_v) + (ael * cross(&m1) * omega - d.p_ed_dot) * (z1 - est0.z1_star);
        close(&z_e_v_dot, &want, "(51)");
    }
}
