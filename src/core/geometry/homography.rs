//! Homographies between the reference image and a current (or desired) image, (10)–(15):
//! estimation of the projective G from point correspondences, the Euclidean
//! H = A⁻¹ G A, the depth ratios α_i, the decomposition H = R̄ + x̄_h n*ᵀ into every
//! physically valid solution, and the choice of one of them.
//!
//! Owns: pure linear algebra on correspondences. Never touches: I/O, OpenCV, AprilTag, Rerun.
//!
//! Direction convention: p_i ∝ G p_i* (reference → current), as in (15).

use nalgebra::{DMatrix, Matrix3, Point2, Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use super::so3;
use crate::core::camera::Intrinsics;

/// Why a homography could not be computed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum HomographyError {
    #[error("need at least 4 correspondences, got {0}")]
    TooFewPoints(usize),
    #[error("reference and current point lists differ in length ({reference} vs {current})")]
    LengthMismatch { reference: usize, current: usize },
    #[error("a point coordinate is not finite")]
    NotFinite,
    #[error("the points are degenerate (collinear or coincident): no unique homography")]
    Degenerate,
}

/// Hartley normalization: translate to the centroid, scale to a mean distance of √2.
fn hartley(points: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    let n = points.len() as f64;
    let c = points.iter().fold(nalgebra::Vector2::zeros(), |a, p| a + p.coords) / n;
    let mean_d = points.iter().map(|p| (p.coords - c).norm()).sum::<f64>() / n;
    if !(mean_d > 1e-12) {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_d;
    Some(Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0))
}

/// The point a homography maps `p` to (pixels to pixels).
pub fn apply(t: &Matrix3<f64>, p: &Point2<f64>) -> Point2<f64> {
    let q = t * Vector3::new(p.x, p.y, 1.0);
    Point2::new(q.x / q.z, q.y / q.z)
}

/// The projective homography G with p_i ∝ G p_i* (15), from n ≥ 4 correspondences,
/// by the Hartley-normalized DLT (least squares in the algebraic error beyond 4 points).
/// Equivalent to OpenCV's `findHomography(reference, current, method = 0)` up to scale;
/// returned with ‖G‖_F = 1 and g33 ≥ 0.
pub fn estimate(reference: &[Point2<f64>], current: &[Point2<f64>]) -> Result<Matrix3<f64>, HomographyError> {
    if reference.len() != current.len() {
        return Err(HomographyError::LengthMismatch { reference: reference.len(), current: current.len() });
    }
    let n = reference.len();
    if n < 4 {
        return Err(HomographyError::TooFewPoints(n));
    }
    if reference.iter().chain(current).any(|p| !(p.x.is_finite() && p.y.is_finite())) {
        return Err(HomographyError::NotFinite);
    }
    let tr = hartley(reference).ok_or(HomographyError::Degenerate)?;
    let tc = hartley(current).ok_or(HomographyError::Degenerate)?;
    let rows = (2 * n).max(9);
    let mut a = DMatrix::<f64>::zeros(rows, 9);
    for i in 0..n {
        let p = apply(&tr, &reference[i]);
        let q = apply(&tc, &current[i]);
        let (x, y, u, v) = (p.x, p.y, q.x, q.y);
        // q × (G p) = 0, two independent rows per point.
        let r0 = [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v];
        let r1 = [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u];
        for j in 0..9 {
            a[(2 * i, j)] = r0[j];
            a[(2 * i + 1, j)] = r1[j];
        }
    }
    let svd = a.svd(false, true);
    let vt = svd.v_t.ok_or(HomographyError::Degenerate)?;
    let sv = &svd.singular_values;
    let mut order: Vec<usize> = (0..sv.len()).collect();
    order.sort_by(|&i, &j| sv[i].total_cmp(&sv[j]));
    let (smallest, second) = (sv[order[0]], sv[order[1]]);
    // A second (near-)null vector means the 8 constraints do not pin G down.
    if second <= 1e-10 * sv[order[sv.len() - 1]] || !(smallest.is_finite()) {
        return Err(HomographyError::Degenerate);
    }
    let h = vt.row(order[0]);
    let gn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let tc_inv = tc.try_inverse().ok_or(HomographyError::Degenerate)?;
    let mut g = tc_inv * gn * tr;
    let norm = g.norm();
    if !(norm > 0.0) || !norm.is_finite() {
        return Err(HomographyError::Degenerate);
    }
    g /= norm;
    if g[(2, 2)] < 0.0 {
        g = -g;
    }
    Ok(g)
}

/// The Euclidean homography H = A⁻¹ G A of (15), scaled so that its middle singular value
/// is 1 (then H = R̄ + x̄_h n*ᵀ exactly, (10)) and signed so that the depth ratios
/// α_i = z_i*/z_i are positive for the given reference points (normalized coordinates).
pub fn euclidean(
    g: &Matrix3<f64>,
    camera: &Intrinsics,
    reference_normalized: &[Vector3<f64>],
) -> Result<Matrix3<f64>, HomographyError> {
    let h = camera.inverse() * g * camera.matrix();
    let sv = h.svd(false, false).singular_values;
    let mut s: Vec<f64> = sv.iter().copied().collect();
    s.sort_by(|a, b| b.total_cmp(a));
    if !(s[1] > 0.0) || !s[1].is_finite() {
        return Err(HomographyError::Degenerate);
    }
    let mut h = h / s[1];
    // Third row of H m* is 1/α_i (10): make it positive on average.
    let sum: f64 = reference_normalized.iter().map(|m| (h * m).z).sum();
    if sum < 0.0 {
        h = -h;
    }
    Ok(h)
}

/// Depth ratios α_i = z_i*/z_i (10): m_i = α_i H m_i*, so α_i = 1 / (e3ᵀ H m_i*).
pub fn depth_ratios(h: &Matrix3<f64>, reference_normalized: &[Vector3<f64>]) -> Vec<f64> {
    reference_normalized.iter().map(|m| 1.0 / (h * m).z).collect()
}

/// One physically valid decomposition of H = R̄ + x̄_h n*ᵀ (10).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// R̄ (fixed camera: R R*ᵀ (5); camera-in-hand: R of (40)).
    pub rotation: Rotation3<f64>,
    /// x̄_h = x̄_f / d* (12) (camera-in-hand: x_h (42)).
    pub translation_over_depth: Vector3<f64>,
    /// n*, the unit normal of π* in the reference camera frame, with n*ᵀ m̄* = d* > 0 (2).
    pub normal: Unit<Vector3<f64>>,
}

/// Decomposes a normalized Euclidean homography (middle singular value 1) into every
/// solution (R̄, x̄_h, n*) with all reference points in front of the plane's camera
/// (n*ᵀ m_i* > 0). Mirrors the SVD construction of Faugeras as written by Ma, Soatto,
/// Košecká and Sastry (An Invitation to 3-D Vision, §5.3): two solutions in general, one
/// when H is a pure rotation (then x̄_h = 0 and n* is not observable: `fallback_normal`
/// is returned in its place), and that one too when noise leaves no split with every point
/// in front (H within noise of a rotation).
pub fn decompose(
    h: &Matrix3<f64>,
    reference_normalized: &[Vector3<f64>],
    fallback_normal: Unit<Vector3<f64>>,
) -> Vec<Candidate> {
    let hth = h.transpose() * h;
    let eig = hth.symmetric_eigen();
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let s1 = eig.eigenvalues[idx[0]].max(0.0);
    let s3 = eig.eigenvalues[idx[2]].max(0.0);
    let v1: Vector3<f64> = eig.eigenvectors.column(idx[0]).into_owned();
    let v2: Vector3<f64> = eig.eigenvectors.column(idx[1]).into_owned();
    let v3: Vector3<f64> = eig.eigenvectors.column(idx[2]).into_owned();

    if s1 - s3 < 1e-12 {
        // Pure rotation (x̄_h = 0): H itself is R̄.
        let r = so3::nearest_rotation(h);
        return vec![Candidate { rotation: r, translation_over_depth: Vector3::zeros(), normal: fallback_normal }];
    }
    let a = (1.0 - s3).max(0.0).sqrt();
    let b = (s1 - 1.0).max(0.0).sqrt();
    let c = (s1 - s3).sqrt();
    let u1 = (a * v1 + b * v3) / c;
    let u2 = (a * v1 - b * v3) / c;
    let mut out = Vec::with_capacity(2);
    for u in [u1, u2] {
        let uu = Matrix3::from_columns(&[v2, u, v2.cross(&u)]);
        let hv2 = h * v2;
        let hu = h * u;
        let ww = Matrix3::from_columns(&[hv2, hu, hv2.cross(&hu)]);
        let r = so3::nearest_rotation(&(ww * uu.transpose()));
        let n = v2.cross(&u);
        let t = (h - r.matrix()) * n;
        // (R, n, t) and (R, −n, −t) give the same H: keep the one with the points in front.
        for sign in [1.0, -1.0] {
            let n_s = n * sign;
            if reference_normalized.iter().all(|m| n_s.dot(m) > 0.0) {
                out.push(Candidate { rotation: r, translation_over_depth: t * sign, normal: Unit::new_normalize(n_s) });
            }
        }
    }
    if out.is_empty() {
        // Neither split has every point in front: near the reference pose (x̄_h ≈ 0) noise
        // turns the normal of the split at random and it can cut through the points. H is
        // then within noise of a rotation: the same answer as the exact pure-rotation case.
        out.push(Candidate {
            rotation: so3::nearest_rotation(h),
            translation_over_depth: Vector3::zeros(),
            normal: fallback_normal,
        });
    }
    out
}

/// What is known when choosing among the candidates.
#[derive(Clone, Debug, Default)]
pub struct Prior {
    /// The known normal n* (fixed camera: n* = −R* e3, from R* (57)).
    pub normal: Option<Unit<Vector3<f64>>>,
    /// The solution chosen for the previous frame of the same sequence.
    pub previous: Option<Candidate>,
    /// With a known normal, also fit (R̄, x̄_h) with n* held fixed; the result is
    /// `Reconstruction::refined`.
    pub normal_fit: NormalFit,
    /// Further rotations R̄ to start the pixel fit from (e.g. the plan's desired R̄_d(t)); the
    /// best fit in pixels of all starts is kept.
    pub starts: Vec<Rotation3<f64>>,
}

/// How the decomposition with n* held fixed is fitted (see [`Prior::normal_fit`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NormalFit {
    /// No known-normal fit: the chosen candidate of the SVD decomposition.
    #[default]
    None,
    /// [`decompose_with_normal`]: closest in the Frobenius norm of H. Forgiving when n* is
    /// only roughly known (a coarse R*), since it does not force the pixels onto a wrong plane.
    Frobenius,
    /// [`decompose_with_normal`] then [`refine_with_normal_in_pixels`]: least squares in
    /// pixels, the estimate for an accurately known n* (several times less tilt noise on a
    /// small target).
    Pixels,
}

/// The decomposition with n* known: the (R̄, x̄_h) minimizing ‖H − R̄ − x̄_h n*ᵀ‖_F.
/// For any R̄ the best x̄_h is (H − R̄) n*, leaving ‖(H − R̄)(I − n*n*ᵀ)‖², which is
/// smallest for the rotation closest to H (I − n*n*ᵀ) (orthogonal Procrustes). Exact on
/// noise-free H; with noisy corners it spends no degrees of freedom on n*, which is where
/// the SVD decomposition's out-of-plane error comes from (docs/equations.md).
pub fn decompose_with_normal(h: &Matrix3<f64>, normal: &Unit<Vector3<f64>>) -> Candidate {
    let n = normal.into_inner();
    let p = Matrix3::identity() - n * n.transpose();
    let r = so3::nearest_rotation(&(h * p));
    let t = (h - r.matrix()) * n;
    Candidate { rotation: r, translation_over_depth: t, normal: *normal }
}

/// The decomposition with n* known, fitted to the pixels: the (R̄, x̄_h) whose homography
/// H = R̄ + x̄_h n*ᵀ (10) maps the reference points `reference_normalized` (m_i*, z = 1)
/// closest, in pixels, to `current_px` (p_i = A m_i (13)). Gauss–Newton over the six
/// parameters (a left rotation increment and x̄_h) from `start`.
///
/// The homography of four points has eight degrees of freedom; with n* known the model has
/// six. [`decompose_with_normal`] removes the two extra ones in the Frobenius metric of H,
/// where the perspective terms that carry the plane's tilt weigh little; here they are
/// removed where the noise is, in the pixels (the least-squares estimate for Gaussian
/// corner noise), which is what a small target's tilt needs.
pub fn refine_with_normal_in_pixels(
    start: &Candidate,
    camera: &Intrinsics,
    reference_normalized: &[Vector3<f64>],
    current_px: &[Point2<f64>],
) -> Candidate {
    fit_in_pixels(start, camera, reference_normalized, current_px).0
}

/// [`refine_with_normal_in_pixels`] and the fit's [`pixel_cost`].
fn fit_in_pixels(
    start: &Candidate,
    camera: &Intrinsics,
    reference_normalized: &[Vector3<f64>],
    current_px: &[Point2<f64>],
) -> (Candidate, f64) {
    let k = camera.matrix();
    let n = start.normal.into_inner();
    let (mut r, mut x) = (start.rotation, start.translation_over_depth);
    let cost_of = |r: &Rotation3<f64>, x: &Vector3<f64>| {
        pixel_cost(
            &Candidate { rotation: *r, translation_over_depth: *x, normal: start.normal },
            camera,
            reference_normalized,
            current_px,
        )
    };
    let mut cost = cost_of(&r, &x);
    if !cost.is_finite() {
        return (start.clone(), cost);
    }
    for _ in 0..10 {
        let mut jtj = nalgebra::Matrix6::<f64>::zeros();
        let mut jtr = nalgebra::Vector6::<f64>::zeros();
        for (m, p) in reference_normalized.iter().zip(current_px) {
            let q = r * m + x * n.dot(m);
            let kq = k * q;
            let (u, v) = (kq.x / kq.z, kq.y / kq.z);
            // d(u, v)/dq, with the last row of A = (0, 0, 1).
            let du = (k.row(0).transpose() - Vector3::z() * u) / kq.z;
            let dv = (k.row(1).transpose() - Vector3::z() * v) / kq.z;
            // dq/dδθ = −[R̄ m]× (R̄ ← exp(δθ) R̄), dq/dx̄_h = (n*ᵀ m) I.
            let dq_dtheta = -so3::skew(&(r * m));
            for (d, res) in [(du, u - p.x), (dv, v - p.y)] {
                let jt = dq_dtheta.transpose() * d;
                let jx = d * n.dot(m);
                let j = nalgebra::Vector6::new(jt.x, jt.y, jt.z, jx.x, jx.y, jx.z);
                jtj += j * j.transpose();
                jtr += j * res;
            }
        }
        let Some(step) = jtj.cholesky().map(|c| c.solve(&(-jtr))) else { break };
        let r_new = so3::exp(&Vector3::new(step[0], step[1], step[2])) * r;
        let x_new = x + Vector3::new(step[3], step[4], step[5]);
        match cost_of(&r_new, &x_new) {
            c if c <= cost => {
                let done = cost - c <= 1e-12 * cost.max(1e-300);
                r = r_new;
                x = x_new;
                cost = c;
                if done || step.norm() < 1e-12 {
                    break;
                }
            }
            _ => break,
        }
    }
    (Candidate { rotation: r, translation_over_depth: x, normal: start.normal }, cost)
}

/// Σ‖p_i − A (R̄ + x̄_h n*ᵀ) m_i*‖² in pixels (infinite when a point falls behind).
pub fn pixel_cost(
    c: &Candidate,
    camera: &Intrinsics,
    reference_normalized: &[Vector3<f64>],
    current_px: &[Point2<f64>],
) -> f64 {
    let k = camera.matrix();
    let n = c.normal.into_inner();
    reference_normalized
        .iter()
        .zip(current_px)
        .map(|(m, p)| {
            let q = k * (c.rotation * m + c.translation_over_depth * n.dot(m));
            if q.z > 0.0 {
                (q.x / q.z - p.x).powi(2) + (q.y / q.z - p.y).powi(2)
            } else {
                f64::INFINITY
            }
        })
        .sum()
}

/// Why a candidate was chosen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "rule", rename_all = "snake_case")]
pub enum ChoiceReason {
    /// Only one physically valid solution.
    Single,
    /// Closest normal to the known n*; the angles (rad) of the chosen and the runner-up.
    KnownNormal { chosen_rad: f64, other_rad: f64 },
    /// Closest (rotation, normal) to the previous frame's choice; distances in rad.
    Continuity { chosen_rad: f64, other_rad: f64 },
    /// No information to tell the solutions apart: the first was taken.
    Arbitrary,
}

/// The chosen candidate and why.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Choice {
    pub index: usize,
    pub reason: ChoiceReason,
}

/// Chooses one candidate: by the known normal when one is given, otherwise by continuity
/// with the previous frame (rotation angle + normal angle), otherwise the first.
pub fn choose(candidates: &[Candidate], prior: &Prior) -> Option<Choice> {
    match candidates.len() {
        0 => return None,
        1 => return Some(Choice { index: 0, reason: ChoiceReason::Single }),
        _ => {}
    }
    let best = |score: &dyn Fn(&Candidate) -> f64| {
        let mut s: Vec<(usize, f64)> = candidates.iter().enumerate().map(|(i, c)| (i, score(c))).collect();
        s.sort_by(|a, b| a.1.total_cmp(&b.1));
        (s[0].0, s[0].1, s[1].1)
    };
    if let Some(n) = prior.normal {
        let (index, chosen_rad, other_rad) = best(&|c: &Candidate| c.normal.dot(&n).clamp(-1.0, 1.0).acos());
        return Some(Choice { index, reason: ChoiceReason::KnownNormal { chosen_rad, other_rad } });
    }
    if let Some(p) = &prior.previous {
        let (index, chosen_rad, other_rad) = best(&|c: &Candidate| {
            so3::angle_between(&c.rotation, &p.rotation) + c.normal.dot(&p.normal).clamp(-1.0, 1.0).acos()
        });
        return Some(Choice { index, reason: ChoiceReason::Continuity { chosen_rad, other_rad } });
    }
    Some(Choice { index: 0, reason: ChoiceReason::Arbitrary })
}

/// Everything the homography step yields for one image, (10)–(15).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reconstruction {
    /// Projective G, p_i ∝ G p_i* (15), ‖G‖_F = 1.
    pub g: Matrix3<f64>,
    /// Euclidean H = A⁻¹ G A, normalized (10).
    pub h: Matrix3<f64>,
    /// α_i for each point (10).
    pub alphas: Vec<f64>,
    pub candidates: Vec<Candidate>,
    pub choice: Choice,
    /// The known-normal fit, when asked for ([`Prior::normal_fit`]).
    pub refined: Option<Candidate>,
}

impl Reconstruction {
    /// The chosen SVD candidate.
    pub fn chosen(&self) -> &Candidate {
        &self.candidates[self.choice.index]
    }

    /// What the controller should use: the known-normal fit if made, else the chosen candidate.
    pub fn best(&self) -> &Candidate {
        self.refined.as_ref().unwrap_or_else(|| self.chosen())
    }
}

/// G, H, α_i and the chosen decomposition from pixel correspondences.
pub fn reconstruct(
    camera: &Intrinsics,
    reference_px: &[Point2<f64>],
    current_px: &[Point2<f64>],
    prior: &Prior,
) -> Result<Reconstruction, HomographyError> {
    let g = estimate(reference_px, current_px)?;
    let refn: Vec<Vector3<f64>> = reference_px.iter().map(|p| camera.ray_from_pixel(p)).collect();
    let h = euclidean(&g, camera, &refn)?;
    let alphas = depth_ratios(&h, &refn);
    if alphas.iter().any(|a| !(a.is_finite() && *a > 0.0)) {
        return Err(HomographyError::Degenerate);
    }
    let fallback = prior.normal.or(prior.previous.as_ref().map(|c| c.normal)).unwrap_or(Vector3::z_axis());
    let candidates = decompose(&h, &refn, fallback);
    let choice = choose(&candidates, prior).ok_or(HomographyError::Degenerate)?;
    let refined = match (prior.normal_fit, prior.normal) {
        (NormalFit::Frobenius, Some(n)) => Some(decompose_with_normal(&h, &n)),
        (NormalFit::Pixels, Some(n)) => {
            // A small target has two nearby minima in pixels (the tilt's sign): start from the
            // Frobenius fit and from each of `prior.starts`, keep the best fit. (Starting from
            // the previous frame's answer instead locks onto a wrong minimum once noise has
            // put it there: 14.7° against 3.2° from the desired R̄_d(t), unfiltered 1 px noise.)
            let (mut best, mut best_cost) = fit_in_pixels(&decompose_with_normal(&h, &n), camera, &refn, current_px);
            for r in &prior.starts {
                let start =
                    Candidate { rotation: *r, translation_over_depth: (h - r.matrix()) * n.into_inner(), normal: n };
                let (other, c) = fit_in_pixels(&start, camera, &refn, current_px);
                if c < best_cost {
                    best = other;
                    best_cost = c;
                }
            }
            Some(best)
        }
        _ => None,
    };
    Ok(Reconstruction { g, h, alphas, candidates, choice, refined })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn dlt_recovers_exact_homography_from_four_and_more_points() {
        let g_true = Matrix3::new(1.1, 0.05, 12.0, -0.03, 0.95, -7.0, 1e-4, -2e-4, 1.0);
        let pts: Vec<Point2<f64>> =
            [(10.0, 20.0), (300.0, 25.0), (290.0, 310.0), (15.0, 280.0), (150.0, 140.0), (60.0, 200.0)]
                .iter()
                .map(|&(x, y)| Point2::new(x, y))
                .collect();
        for n in [4, 6] {
            let cur: Vec<Point2<f64>> = pts[..n].iter().map(|p| apply(&g_true, p)).collect();
            let g = estimate(&pts[..n], &cur).unwrap();
            let gt = g_true / g_true.norm();
            assert_relative_eq!(g, gt, epsilon = 1e-10);
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let p = vec![Point2::new(0.0, 0.0); 4];
        assert_eq!(estimate(&p[..3], &p[..3]), Err(HomographyError::TooFewPoints(3)));
        assert_eq!(estimate(&p, &p[..3]).unwrap_err(), HomographyError::LengthMismatch { reference: 4, current: 3 });
        assert_eq!(estimate(&p, &p), Err(HomographyError::Degenerate));
        let collinear: Vec<Point2<f64>> = (0..4).map(|i| Point2::new(i as f64, 2.0 * i as f64)).collect();
        assert_eq!(estimate(&collinear, &collinear), Err(HomographyError::Degenerate));
        let mut nan = collinear.clone();
        nan[0].x = f64::NAN;
        assert_eq!(estimate(&nan, &collinear), Err(HomographyError::NotFinite));
    }

    /// Near the reference pose with noise, the split's normal can cut through the points
    /// (both signs fail the in-front test): the decomposition still answers, with H's
    /// nearest rotation, instead of leaving no candidate (a frame lost as "degenerate").
    #[test]
    fn no_valid_split_falls_back_to_the_nearest_rotation() {
        let r = so3::exp(&Vector3::new(0.02, -0.01, 0.3));
        // A tiny translation along a normal at right angles to the points' mean ray.
        let h = r.matrix() + Vector3::new(1e-4, 0.0, 0.0) * Vector3::new(1.0, 0.0, 0.0).transpose();
        let refn = vec![
            Vector3::new(-0.1, 0.0, 1.0),
            Vector3::new(0.1, 0.0, 1.0),
            Vector3::new(0.1, 0.1, 1.0),
            Vector3::new(-0.1, 0.1, 1.0),
        ];
        let h = h / h.svd(false, false).singular_values[1];
        let c = decompose(&h, &refn, Vector3::z_axis());
        assert!(!c.is_empty());
        assert!(so3::angle_between(&c[0].rotation, &r) < 1e-3, "{}", so3::angle_between(&c[0].rotation, &r));
    }

    #[test]
    fn pure_rotation_gives_one_candidate() {
        let r = so3::exp(&Vector3::new(0.1, -0.2, 0.05));
        let refn = vec![Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.1, 0.0, 1.0)];
        let c = decompose(r.matrix(), &refn, Vector3::z_axis());
        assert_eq!(c.len(), 1);
        assert_relative_eq!(*c[0].rotation.matrix(), *r.matrix(), epsilon = 1e-9);
    }

    #[test]
    fn known_normal_fit_is_exact_on_exact_h() {
        let r = so3::exp(&Vector3::new(0.4, -0.9, 1.3));
        let n = Unit::new_normalize(Vector3::new(0.1, -0.2, 0.97));
        let x = Vector3::new(0.05, -0.3, 0.2);
        let h = r.matrix() + x * n.transpose();
        let c = decompose_with_normal(&h, &n);
        assert_relative_eq!(*c.rotation.matrix(), *r.matrix(), epsilon = 1e-12);
        assert_relative_eq!(c.translation_over_depth, x, epsilon = 1e-12);
    }
}

/// Planar pose from one image (Zhang's homography method): the pose `cam_from_target`
/// (m̄ = R s + x) of a plane z = 0 whose points `plane_xy` (metres, in F) are seen at
/// `pixels`. Used to estimate R* (Remark 1) from the reference image and the tag size.
pub fn planar_pose(
    camera: &Intrinsics,
    plane_xy: &[Point2<f64>],
    pixels: &[Point2<f64>],
) -> Result<nalgebra::Isometry3<f64>, HomographyError> {
    let g = estimate(plane_xy, pixels)?;
    let m = camera.inverse() * g; // ∝ [r1 r2 t]
    let (h1, h2, h3) = (m.column(0).into_owned(), m.column(1).into_owned(), m.column(2).into_owned());
    let scale = 2.0 / (h1.norm() + h2.norm());
    let sign = if h3.z >= 0.0 { 1.0 } else { -1.0 };
    let (r1, r2, t) = (h1 * scale * sign, h2 * scale * sign, h3 * scale * sign);
    let r = so3::nearest_rotation(&Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]));
    Ok(nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::from(t),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    ))
}

#[cfg(test)]
mod pose_tests {
    use super::*;

    #[test]
    fn planar_pose_recovers_the_pose_from_exact_corners() {
        let cam = Intrinsics::paper();
        let pose = nalgebra::Isometry3::new(Vector3::new(0.2, 0.1, 4.0), Vector3::new(3.0, 0.1, -0.2));
        let xy: Vec<Point2<f64>> =
            [(0.1, -0.1), (0.1, 0.1), (-0.1, 0.1), (-0.1, -0.1)].iter().map(|&(x, y)| Point2::new(x, y)).collect();
        let px: Vec<Point2<f64>> =
            xy.iter().map(|p| cam.project(&(pose * nalgebra::Point3::new(p.x, p.y, 0.0)).coords).unwrap()).collect();
        let est = planar_pose(&cam, &xy, &px).unwrap();
        assert!((est.translation.vector - pose.translation.vector).norm() < 1e-9);
        assert!(est.rotation.angle_to(&pose.rotation) < 1e-9);
    }
}
