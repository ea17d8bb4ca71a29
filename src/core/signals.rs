//! The error signals of Section IV: p_e, p_ed (17), e_v (16), e_ω (18), and the axis-angle
//! vectors Θ, Θ_d (19) kept continuous along a sequence.
//!
//! Owns: pure functions. Never touches: I/O, OpenCV, AprilTag, Rerun.

use nalgebra::{Point2, Rotation3, Vector3};

use crate::core::geometry::so3;

/// p_e = [u_1, v_1, −ln α_1]ᵀ (17); the same formula gives p_ed from (u_d1, v_d1, α_d1).
pub fn p_e(p1_px: &Point2<f64>, alpha1: f64) -> Vector3<f64> {
    Vector3::new(p1_px.x, p1_px.y, -alpha1.ln())
}

/// e_v = p_e − p_ed (16).
pub fn e_v(p_e: &Vector3<f64>, p_ed: &Vector3<f64>) -> Vector3<f64> {
    p_e - p_ed
}

/// e_ω = Θ − Θ_d (18).
pub fn e_omega(theta: &Vector3<f64>, theta_d: &Vector3<f64>) -> Vector3<f64> {
    theta - theta_d
}

/// Θ = uθ (19) of `r`, chosen among the equivalent vectors uθ and u(θ − 2π) to be the
/// closest to `previous` (no jump of the axis when θ passes near π along a sequence).
/// Without a previous value this is [`so3::log`], θ ∈ [0, π] as in (20)–(21).
pub fn axis_angle_continuous(r: &Rotation3<f64>, previous: Option<&Vector3<f64>>) -> Vector3<f64> {
    let t = so3::log(r);
    let Some(prev) = previous else { return t };
    let theta = t.norm();
    if theta < 1e-9 {
        return t;
    }
    let alt = t * ((theta - 2.0 * std::f64::consts::PI) / theta);
    if (alt - prev).norm() < (t - prev).norm() {
        alt
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn p_e_uses_minus_log_alpha() {
        let p = p_e(&Point2::new(10.0, 20.0), std::f64::consts::E);
        assert_relative_eq!(p, Vector3::new(10.0, 20.0, -1.0));
    }

    #[test]
    fn continuity_avoids_axis_flip_through_pi() {
        let u = Vector3::new(0.0, 0.6, 0.8);
        let pi = std::f64::consts::PI;
        let before = u * (pi - 0.01);
        let after_rot = so3::exp(&(u * (pi + 0.01)));
        let naive = so3::log(&after_rot);
        assert!((naive - before).norm() > 6.0, "log alone flips the axis");
        let cont = axis_angle_continuous(&after_rot, Some(&before));
        assert!((cont - before).norm() < 0.03);
        assert_relative_eq!(*so3::exp(&cont).matrix(), *after_rot.matrix(), epsilon = 1e-12);
    }
}
