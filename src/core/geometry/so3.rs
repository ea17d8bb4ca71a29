//! Rotations in the paper's parameterization: skew matrices, the exponential map (63),
//! the axis-angle Θ = uθ of (19)–(21), the Jacobian L_ω of (23), its closed-form inverse
//! and its determinant (24).
//!
//! Owns: pure functions on 3×3 rotations. Never touches: I/O, OpenCV, AprilTag, Rerun.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// [x]× such that [x]× y = x × y.
pub fn skew(x: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -x.z, x.y, x.z, 0.0, -x.x, -x.y, x.x, 0.0)
}

/// The vector of a skew-symmetric matrix (inverse of [`skew`]), from its antisymmetric part.
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    0.5 * Vector3::new(m[(2, 1)] - m[(1, 2)], m[(0, 2)] - m[(2, 0)], m[(1, 0)] - m[(0, 1)])
}

/// sin(x)/x, exact at 0.
pub fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        1.0 - x * x / 6.0 + x.powi(4) / 120.0
    } else {
        x.sin() / x
    }
}

/// The exponential map (63): R = exp([Θ]×) = I + sin θ [u]× + 2 sin²(θ/2) [u]×²,
/// written with sinc so that it is exact as θ → 0.
pub fn exp(theta_u: &Vector3<f64>) -> Rotation3<f64> {
    let theta = theta_u.norm();
    let k = skew(theta_u);
    let half = sinc(theta / 2.0);
    let m = Matrix3::identity() + sinc(theta) * k + 0.5 * half * half * (k * k);
    Rotation3::from_matrix_unchecked(m)
}

/// The left Jacobian of SO(3), J(φ) = I + (1 − cos θ)/θ² [φ]× + (θ − sin θ)/θ³ [φ]×²: a body
/// moving with constant (v, ω) for a time t is displaced by J(ω t) v t (in its starting axes).
pub fn left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let k = skew(phi);
    let half = sinc(theta / 2.0);
    // (θ − sin θ)/θ³, by its series near 0 where the difference cancels.
    let c = if theta < 1e-3 { 1.0 / 6.0 - theta * theta / 120.0 } else { (theta - theta.sin()) / theta.powi(3) };
    Matrix3::identity() + 0.5 * half * half * k + c * (k * k)
}

/// The axis-angle vector Θ = uθ of a rotation, (19)–(21), with θ ∈ [0, π].
///
/// (21) divides by sin θ; here θ = atan2(‖vee(R − Rᵀ)‖, (tr R − 1)/2) and the axis comes
/// from the antisymmetric part away from π and from the symmetric part near π, so the
/// result is accurate for θ → 0 and for θ → π.
pub fn log(r: &Rotation3<f64>) -> Vector3<f64> {
    let m = r.matrix();
    let w = vee(m); // = sin θ · u
    let sin_t = w.norm();
    let cos_t = ((m.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    let theta = sin_t.atan2(cos_t);
    if cos_t > -0.5 {
        // θ < 120°: θ/sin θ is well conditioned.
        let scale = if theta < 1e-8 { 1.0 + theta * theta / 6.0 } else { theta / sin_t };
        return w * scale;
    }
    // Near π: u uᵀ = (R + Rᵀ − 2 cos θ I) / (2 (1 − cos θ)), from (63) with (67).
    let s = (m + m.transpose() - 2.0 * cos_t * Matrix3::identity()) / (2.0 * (1.0 - cos_t));
    let i = (0..3).max_by(|&a, &b| s[(a, a)].total_cmp(&s[(b, b)])).unwrap_or(0);
    let mut u: Vector3<f64> = s.column(i).into_owned() / s[(i, i)].max(1e-300).sqrt();
    u.normalize_mut();
    if u.dot(&w) < 0.0 {
        u = -u;
    }
    u * theta
}

/// L_ω of (23), Θ̇ = L_ω · (angular velocity in the fixed frame), as in (22) and (75):
/// L_ω = I − (θ/2)[u]× + (1 − sinc θ / sinc²(θ/2)) [u]×².
pub fn l_omega(theta_u: &Vector3<f64>) -> Matrix3<f64> {
    let theta = theta_u.norm();
    let k = skew(theta_u);
    // (1 − sinc θ / sinc²(θ/2)) / θ², → 1/12 as θ → 0.
    let c2 = if theta < 1e-3 {
        1.0 / 12.0 + theta * theta / 720.0
    } else {
        let h = sinc(theta / 2.0);
        (1.0 - sinc(theta) / (h * h)) / (theta * theta)
    };
    Matrix3::identity() - 0.5 * k + c2 * (k * k)
}

/// L_ω⁻¹ in closed form: I + (θ/2) sinc²(θ/2) [u]× + (1 − sinc θ) [u]×².
/// (Equivalent to inverting (23); checked against it in the tests.) Used by (28) and (47).
pub fn l_omega_inverse(theta_u: &Vector3<f64>) -> Matrix3<f64> {
    let theta = theta_u.norm();
    let k = skew(theta_u);
    let h = sinc(theta / 2.0);
    // (1 − sinc θ) / θ², → 1/6 as θ → 0.
    let d2 = if theta < 1e-3 { 1.0 / 6.0 - theta * theta / 120.0 } else { (1.0 - sinc(theta)) / (theta * theta) };
    Matrix3::identity() + 0.5 * h * h * k + d2 * (k * k)
}

/// det(L_ω) = 1 / sinc²(θ/2), (24).
pub fn l_omega_det(theta_u: &Vector3<f64>) -> f64 {
    let h = sinc(theta_u.norm() / 2.0);
    1.0 / (h * h)
}

/// Angle of the rotation between `a` and `b`, radians in [0, π].
pub fn angle_between(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    log(&(a.transpose() * b)).norm()
}

/// The nearest rotation (Frobenius) to a 3×3 matrix, by SVD. Used to clean printed,
/// rounded matrices such as (55)–(57).
pub fn nearest_rotation(m: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Rotation3::from_matrix_unchecked(u * d * vt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn axes() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.3, -0.5, 0.81).normalize(),
            Vector3::new(-0.7, 0.1, 0.2).normalize(),
            Vector3::new(0.0, 0.0, -1.0),
        ]
    }

    #[test]
    fn exp_log_round_trip_including_near_zero_and_near_pi() {
        let pi = std::f64::consts::PI;
        for u in axes() {
            for &theta in &[0.0, 1e-12, 1e-7, 1e-3, 0.5, 2.0, 2.5, pi - 1e-3, pi - 1e-6] {
                let t = u * theta;
                let r = exp(&t);
                assert_relative_eq!(r.matrix() * r.matrix().transpose(), Matrix3::identity(), epsilon = 1e-12);
                let back = log(&r);
                assert_relative_eq!(back, t, epsilon = 1e-9);
                // Same as nalgebra's own exponential map.
                assert_relative_eq!(*r.matrix(), *Rotation3::from_scaled_axis(t).matrix(), epsilon = 1e-12);
            }
        }
    }

    #[test]
    fn exp_matches_63_literally() {
        let u = Vector3::new(0.2, 0.4, -0.3).normalize();
        let th: f64 = 1.3;
        let k = skew(&u);
        let lit = Matrix3::identity() + th.sin() * k + 2.0 * (th / 2.0).sin().powi(2) * k * k;
        assert_relative_eq!(*exp(&(u * th)).matrix(), lit, epsilon = 1e-14);
    }

    #[test]
    fn l_omega_matches_23_literally_and_its_inverse_and_det_24() {
        for u in axes() {
            for &theta in &[1e-9, 1e-4, 0.3, 1.0, 2.0, 3.0] {
                let t = u * theta;
                let k = skew(&u);
                let lit =
                    Matrix3::identity() - theta / 2.0 * k + (1.0 - sinc(theta) / sinc(theta / 2.0).powi(2)) * k * k;
                assert_relative_eq!(l_omega(&t), lit, epsilon = 1e-12);
                assert_relative_eq!(l_omega(&t) * l_omega_inverse(&t), Matrix3::identity(), epsilon = 1e-12);
                assert_relative_eq!(l_omega(&t).determinant(), l_omega_det(&t), epsilon = 1e-10, max_relative = 1e-12);
                assert_relative_eq!(l_omega_det(&t), 1.0 / sinc(theta / 2.0).powi(2), epsilon = 1e-12);
            }
        }
    }

    #[test]
    fn l_omega_maps_fixed_frame_rate_to_theta_rate() {
        // (75): with Ṙ Rᵀ = [ω]×, dΘ/dt = L_ω ω. Finite differences on R(t) = exp(ω t) R0.
        let r0 = exp(&Vector3::new(0.4, -1.1, 0.7));
        let w = Vector3::new(0.3, 0.2, -0.5);
        let h = 1e-6;
        let rp = exp(&(w * h)) * r0;
        let rm = exp(&(-w * h)) * r0;
        let numeric = (log(&rp) - log(&rm)) / (2.0 * h);
        assert_relative_eq!(numeric, l_omega(&log(&r0)) * w, epsilon = 1e-7);
    }

    #[test]
    fn nearest_rotation_fixes_rounding() {
        let m = *exp(&Vector3::new(0.1, 0.2, 0.3)).matrix() + Matrix3::repeat(1e-4);
        let r = nearest_rotation(&m);
        assert_relative_eq!(r.matrix().determinant(), 1.0, epsilon = 1e-12);
        assert!((r.matrix() - m).norm() < 1e-3);
    }
}
