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

#[cfg(test)]
mod tests {
    //! One step of (28)–(31) against the equations written out here from the paper, on
    //! inputs chosen so that every term counts (a skewed camera, O_1 off the principal
    //! point, a rotation of about a radian, non-zero feed-forward and estimates).
    use super::*;
    use crate::core::control::by_hand::{close, cross, gains, l_omega_23, skewed_camera, terms, Terms};
    use nalgebra::{Matrix3, Point2};

    #[test]
    fn one_step_is_the_papers_28_to_31() {
        let (camera, gains) = (skewed_camera(), gains(2e-4, Vector3::new(4.2e-3, 5.6e-3, 2.8e-3)));
        let r_star = Rotation3::from_euler_angles(2.9, 0.12, -0.3);
        let law = FixedCamera { camera: camera.clone(), gains: gains.clone(), r_star };
        let theta = Vector3::new(0.3, -0.5, 0.9);
        let m =
            Measurement { p1_px: Point2::new(352.5, 198.25), alpha1: 0.93, theta, rotation_bar: Rotation3::new(theta) };
        let d = Desired {
            p_ed: Vector3::new(340.0, 221.0, 0.05),
            p_ed_dot: Vector3::new(12.0, -7.0, 0.02),
            theta_d: Vector3::new(0.25, -0.45, 0.8),
            theta_d_dot: Vector3::new(0.05, 0.02, -0.1),
        };
        let est0 = Estimates { z1_star: 3.9, s1: Vector3::new(0.1, -0.1, 0.02) };
        let dt = 0.01;
        let mut est = est0;
        let c = law.step(&mut est, &m, &d, dt);

        // The paper's signals and matrices, by hand.
        let Terms { a_e, l_v, e_v, e_w, k_v, k_w, .. } = terms(&camera, &gains, &m, &d);
        let r = (Rotation3::new(theta) * r_star).into_inner(); // (5)
        let omega = r.transpose() * l_omega_23(&theta).try_inverse().unwrap() * (d.theta_d_dot - k_w * e_w); // (28)
        let v = -(1.0 / m.alpha1)
            * r.transpose()
            * (a_e * l_v).try_inverse().unwrap()
            * (k_v * e_v - est0.z1_star * d.p_ed_dot)
            - cross(&omega) * est0.s1; // (29)
        let z_rate = -gains.gamma1 * e_v.dot(&d.p_ed_dot); // (30)
        let s_rate = -m.alpha1
            * Matrix3::from_diagonal(&gains.gamma2)
            * cross(&omega)
            * r.transpose()
            * l_v.transpose()
            * a_e.transpose()
            * e_v; // (31)

        close(&c.e_v, &e_v, "e_v (16)");
        close(&c.e_omega, &e_w, "e_ω (18)");
        close(&c.omega, &omega, "ω_e (28)");
        close(&c.v, &v, "v_e (29)");
        assert!((c.z1_star_rate - z_rate).abs() <= 1e-12 * z_rate.abs(), "(30): {} against {z_rate}", c.z1_star_rate);
        close(&c.s1_rate, &s_rate, "dŝ_1/dt (31)");
        // The step integrates the estimates over dt (explicit Euler).
        assert!((est.z1_star - (est0.z1_star + z_rate * dt)).abs() < 1e-15);
        close(&est.s1, &(est0.s1 + s_rate * dt), "ŝ_1 after the step");
        // Every term is in play: none of the rates or velocities is negligible.
        assert!(z_rate.abs() > 1e-3 && s_rate.norm() > 1e-4 && (cross(&omega) * est0.s1).norm() > 1e-3);

        // And the closed loops the laws are designed for: (22) with (28) gives (32),
        // ė_ω = −K_ω e_ω; (25) with (29) gives (33), z_1* ė_v = −K_v e_v + α_1 A_e L_v R [ω_e]× s̃_1
        // − z̃_1* ṗ_ed, for a true z_1* and s_1 other than the estimates.
        let e_w_dot = l_omega_23(&theta) * r * omega - d.theta_d_dot; // (22)
        close(&e_w_dot, &(-(k_w * e_w)), "(32)");
        let (z1, s1) = (4.2, Vector3::new(0.1, -0.08, 0.0));
        let z_e_v_dot = m.alpha1 * a_e * l_v * r * (v + cross(&omega) * s1) - z1 * d.p_ed_dot; // (25)
        let want =
            -(k_v * e_v) + m.alpha1 * a_e * l_v * r * cross(&omega) * (s1 - est0.s1) - (z1 - est0.z1_star) * d.p_ed_dot;
        close(&z_e_v_dot, &want, "(33)");
    }
}
