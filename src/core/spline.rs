//! Cubic interpolating splines with not-a-knot end conditions — what MATLAB's `spline`
//! does, which the paper used to fit the prerecorded desired signals (Remark 3,
//! Section VIII) — on vector-valued samples, evaluated with first and second derivatives.
//!
//! Owns: fitting and evaluation. Never touches: I/O, OpenCV, AprilTag, Rerun.

use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SplineError {
    /// A spline read from a file that is not one.
    #[error("{0}")]
    Invalid(String),
    #[error("a spline needs at least 2 samples, got {0}")]
    TooFewSamples(usize),
    #[error("sample times must be finite and strictly increasing (at index {0})")]
    TimesNotIncreasing(usize),
    #[error("sample {index} has {got} values, expected {expected}")]
    WrongDimension { index: usize, got: usize, expected: usize },
    #[error("sample {0} has a value that is not finite")]
    NotFinite(usize),
}

/// A fitted spline: knots t_k, values y_k and second derivatives M_k at the knots
/// (the "moments"), row-major `n × dim`. Serializable so that a plan carries it whole.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CubicSpline {
    pub dim: usize,
    pub knots: Vec<f64>,
    pub values: Vec<f64>,
    pub moments: Vec<f64>,
}

/// How one component of a smoothing spline was fitted.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SmoothingReport {
    /// The samples' noise σ estimated by [`noise_sigma`] (units of the component).
    pub noise_sigma: f64,
    /// The smoothing weight λ (0: interpolated).
    pub lambda: f64,
    /// RMS of sample − spline.
    pub residual_rms: f64,
    /// The fraction of the samples whose local noise ([`local_noise_weights`]) is over twice
    /// σ, which were weighted down by (σ/σ_local)².
    #[serde(default)]
    pub noisier_fraction: f64,
    /// The largest local noise over σ.
    #[serde(default)]
    pub noise_max_ratio: f64,
}

/// Value and derivatives at one time.
#[derive(Clone, Debug, PartialEq)]
pub struct SplinePoint {
    pub value: Vec<f64>,
    pub d1: Vec<f64>,
    pub d2: Vec<f64>,
}

impl CubicSpline {
    /// Fits the not-a-knot interpolating cubic through `(t_k, y_k)`: the third derivative
    /// is continuous at the second and the second-to-last knots. With 2 samples the
    /// spline is the line, with 3 the parabola through them (as MATLAB).
    pub fn fit(times: &[f64], samples: &[Vec<f64>]) -> Result<Self, SplineError> {
        let dim = check_samples(times, samples)?;
        let n = times.len();
        let values: Vec<f64> = samples.iter().flatten().copied().collect();
        let mut moments = vec![0.0; n * dim];
        for c in 0..dim {
            let y: Vec<f64> = (0..n).map(|k| values[k * dim + c]).collect();
            let m = moments_not_a_knot(times, &y);
            for k in 0..n {
                moments[k * dim + c] = m[k];
            }
        }
        Ok(Self { dim, knots: times.to_vec(), values, moments })
    }

    /// Fits a cubic *smoothing* spline per component: the natural cubic g minimizing
    /// Σ_k w_k (y_k − g(t_k))² + λ ∫ g''(t)² dt (Reinsch), with λ chosen per component so that
    /// the weighted RMS residual equals the noise σ estimated from the samples themselves
    /// ([`noise_sigma`], Morozov's discrepancy principle). The weights w_k = (σ/σ_k)² follow
    /// the noise where it is locally over twice σ ([`local_noise_weights`]; 1 elsewhere): the
    /// noise of Θ_d from a homography is not the same along a path (measured: ten times σ
    /// near a fronto-parallel reference, where the tilt is least determined), and one λ
    /// for the whole path left that stretch's noise in Θ̇_d. A component whose σ is zero
    /// (exact samples) is interpolated with not-a-knot ends, as [`CubicSpline::fit`].
    ///
    /// Why: the feed-forward terms ṗ_ed and Θ̇_d of (28)–(31) are derivatives of the fit; an
    /// interpolating spline through samples with noise σ at rate 1/h differentiates that
    /// noise into ~σ/h (at the paper's scale Θ_d from decomposition is several degrees
    /// noisy, which makes Θ̇_d ~2 rad/s of noise against a 0.52 rad/s signal).
    pub fn fit_smoothing(times: &[f64], samples: &[Vec<f64>]) -> Result<(Self, Vec<SmoothingReport>), SplineError> {
        let dim = check_samples(times, samples)?;
        let n = times.len();
        let mut values = vec![0.0; n * dim];
        let mut moments = vec![0.0; n * dim];
        let mut reports = Vec::with_capacity(dim);
        for c in 0..dim {
            let y: Vec<f64> = samples.iter().map(|s| s[c]).collect();
            let sigma = noise_sigma(&y);
            let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
            let exact = n < 4 || sigma <= 1e-12 * scale;
            let w = if exact { vec![1.0; n] } else { local_noise_weights(&y, sigma) };
            let (g, gamma, lambda) = if exact {
                (y.clone(), moments_not_a_knot(times, &y), 0.0)
            } else {
                let (g, gamma, lambda) = smooth_to_residual(times, &y, sigma, &w);
                let mut full = vec![0.0; n];
                full[1..n - 1].copy_from_slice(&gamma);
                (g, full, lambda)
            };
            let rms = (y.iter().zip(&g).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / n as f64).sqrt();
            for k in 0..n {
                values[k * dim + c] = g[k];
                moments[k * dim + c] = gamma[k];
            }
            reports.push(SmoothingReport {
                noise_sigma: sigma,
                lambda,
                residual_rms: rms,
                noisier_fraction: w.iter().filter(|&&w| w < 1.0).count() as f64 / n as f64,
                noise_max_ratio: w.iter().fold(1.0f64, |m, &w| m.max(w.sqrt().recip())),
            });
        }
        Ok((Self { dim, knots: times.to_vec(), values, moments }, reports))
    }

    pub fn start(&self) -> f64 {
        self.knots[0]
    }

    pub fn end(&self) -> f64 {
        *self.knots.last().unwrap_or(&0.0)
    }

    /// Value, first and second derivative at `t`. Outside the knots the end pieces are
    /// extended (as MATLAB's `ppval`); callers that must not extrapolate clamp `t`.
    /// Checks a spline read from a file: knots finite and strictly increasing (at least
    /// two), values and second derivatives `dim` per knot, all finite.
    pub fn validate(&self) -> Result<(), SplineError> {
        let n = self.knots.len();
        if self.dim == 0 || n < 2 {
            return Err(SplineError::Invalid(format!(
                "needs at least 2 knots and 1 component, has {n} knots of {} components",
                self.dim
            )));
        }
        if self.values.len() != n * self.dim || self.moments.len() != n * self.dim {
            return Err(SplineError::Invalid(format!(
                "{n} knots of {} components need {} values and second derivatives, got {} and {}",
                self.dim,
                n * self.dim,
                self.values.len(),
                self.moments.len()
            )));
        }
        // Times within 1e9 s, at least 1 µs apart: the segment lengths h divide in `eval`.
        if let Some(w) =
            self.knots.windows(2).find(|w| !(w[1] - w[0] >= 1e-6) || !(w[0].abs() <= 1e9 && w[1].abs() <= 1e9))
        {
            return Err(SplineError::Invalid(format!(
                "knots must be times within 1e9 s, increasing by at least 1 µs ({} then {})",
                w[0], w[1]
            )));
        }
        // Bounded so that evaluation cannot overflow.
        if let Some(x) = self.values.iter().chain(&self.moments).find(|x| !(x.abs() <= 1e12)) {
            return Err(SplineError::Invalid(format!("value {x} is not finite or beyond 1e12")));
        }
        Ok(())
    }

    pub fn eval(&self, t: f64) -> SplinePoint {
        let n = self.knots.len();
        let k = match self.knots.partition_point(|&x| x <= t) {
            0 => 0,
            i if i >= n => n - 2,
            i => i - 1,
        };
        let (t0, t1) = (self.knots[k], self.knots[k + 1]);
        let h = t1 - t0;
        let (a, b) = (t1 - t, t - t0);
        let d = self.dim;
        let mut p = SplinePoint { value: vec![0.0; d], d1: vec![0.0; d], d2: vec![0.0; d] };
        for c in 0..d {
            let (y0, y1) = (self.values[k * d + c], self.values[(k + 1) * d + c]);
            let (m0, m1) = (self.moments[k * d + c], self.moments[(k + 1) * d + c]);
            p.value[c] = m0 * a * a * a / (6.0 * h)
                + m1 * b * b * b / (6.0 * h)
                + (y0 / h - m0 * h / 6.0) * a
                + (y1 / h - m1 * h / 6.0) * b;
            p.d1[c] =
                -m0 * a * a / (2.0 * h) + m1 * b * b / (2.0 * h) - (y0 / h - m0 * h / 6.0) + (y1 / h - m1 * h / 6.0);
            p.d2[c] = (m0 * a + m1 * b) / h;
        }
        p
    }
}

fn check_samples(times: &[f64], samples: &[Vec<f64>]) -> Result<usize, SplineError> {
    let n = times.len();
    if n < 2 || samples.len() != n {
        return Err(SplineError::TooFewSamples(n.min(samples.len())));
    }
    let dim = samples[0].len();
    for (i, s) in samples.iter().enumerate() {
        if s.len() != dim {
            return Err(SplineError::WrongDimension { index: i, got: s.len(), expected: dim });
        }
        if s.iter().any(|v| !v.is_finite()) {
            return Err(SplineError::NotFinite(i));
        }
    }
    for i in 0..n {
        if !times[i].is_finite() || (i > 0 && times[i] <= times[i - 1]) {
            return Err(SplineError::TimesNotIncreasing(i));
        }
    }
    Ok(dim)
}

/// The white-noise σ of a sampled smooth signal, from its third differences
/// y_{k+3} − 3y_{k+2} + 3y_{k+1} − y_k (variance 20σ² for white noise, nearly blind to a
/// signal that is smooth at the sample rate), robustly by the median absolute value
/// (σ = median|Δ³y| / 0.6745 / √20), so that a few outliers do not inflate it.
pub fn noise_sigma(y: &[f64]) -> f64 {
    if y.len() < 4 {
        return 0.0;
    }
    sigma_of_third_differences(&mut third_differences(y))
}

/// |y_{k+3} − 3y_{k+2} + 3y_{k+1} − y_k| for every k.
fn third_differences(y: &[f64]) -> Vec<f64> {
    y.windows(4).map(|w| (w[3] - 3.0 * w[2] + 3.0 * w[1] - w[0]).abs()).collect()
}

/// The white-noise σ that third differences `d` (sorted here) give: median / 0.6745 / √20.
fn sigma_of_third_differences(d: &mut [f64]) -> f64 {
    d.sort_by(f64::total_cmp);
    let m = d.len();
    let med = if m % 2 == 1 { d[m / 2] } else { 0.5 * (d[m / 2 - 1] + d[m / 2]) };
    med / 0.6745 / 20f64.sqrt()
}

/// Half the window over which [`local_noise_weights`] takes the local noise, samples.
const LOCAL_HALF_WINDOW: usize = 15;

/// Weights for samples whose noise varies along the signal: the local σ_k is [`noise_sigma`]'s
/// estimate over the 30 third differences centred within ±15 samples of k (a second at 30
/// frames/s); where σ_k > 2σ (σ the whole signal's), w_k = (σ/σ_k)², else 1. For noise the
/// same everywhere, the 30-sample median is within 2σ almost always (its spread is ~20 %),
/// so the weights are all 1 and the fit is the plain one.
pub fn local_noise_weights(y: &[f64], sigma: f64) -> Vec<f64> {
    let n = y.len();
    if n < 4 || !(sigma > 0.0) {
        return vec![1.0; n];
    }
    let d = third_differences(y);
    let mut window = Vec::with_capacity(2 * LOCAL_HALF_WINDOW);
    (0..n)
        .map(|k| {
            // Third difference j spans samples j..j+3 (centre j + 1.5): the 2·15 whose centres
            // are within 15 of k, the window shifted inwards at the ends to keep its length.
            let len = (2 * LOCAL_HALF_WINDOW).min(d.len());
            let start = (k as isize - LOCAL_HALF_WINDOW as isize - 1).clamp(0, (d.len() - len) as isize) as usize;
            window.clear();
            window.extend_from_slice(&d[start..start + len]);
            let local = sigma_of_third_differences(&mut window);
            if local > 2.0 * sigma {
                (sigma / local).powi(2)
            } else {
                1.0
            }
        })
        .collect()
}

/// The Reinsch smoothing spline for one λ and sample weights w (minimizing
/// Σ w_k (y_k − g_k)² + λ ∫ g''²): solves (R + λ QᵀW⁻¹Q) γ = Qᵀy (banded, width 2) for the
/// second derivatives γ at the interior knots and returns g = y − λ W⁻¹Q γ.
/// Q (n × n−2) and R (n−2 × n−2) as in Green & Silverman, *Nonparametric Regression and
/// Generalized Linear Models*, §2.1.2; the pair (g, γ) satisfies Qᵀg = Rγ, so it is the
/// natural cubic spline with values g and moments (0, γ, 0).
fn smooth_once(t: &[f64], y: &[f64], w: &[f64], lambda: f64) -> (Vec<f64>, Vec<f64>) {
    let n = t.len();
    let m = n - 2;
    let h: Vec<f64> = (0..n - 1).map(|i| t[i + 1] - t[i]).collect();
    // Column j of Q (interior knot i = j + 1) has a_j, c_j, d_j in rows i − 1, i, i + 1.
    let a: Vec<f64> = (0..m).map(|j| 1.0 / h[j]).collect();
    let d: Vec<f64> = (0..m).map(|j| 1.0 / h[j + 1]).collect();
    let c: Vec<f64> = (0..m).map(|j| -a[j] - d[j]).collect();
    // Band of B = R + λQᵀQ: b[j] = [B_jj, B_j,j−1, B_j,j−2].
    let mut b = vec![[0.0f64; 3]; m];
    let mut rhs = vec![0.0; m];
    for j in 0..m {
        let i = j + 1;
        // QᵀW⁻¹Q: rows i − 1, i, i + 1 of column j weighted by 1/w.
        b[j][0] =
            (h[i - 1] + h[i]) / 3.0 + lambda * (a[j] * a[j] / w[i - 1] + c[j] * c[j] / w[i] + d[j] * d[j] / w[i + 1]);
        if j >= 1 {
            b[j][1] = h[i - 1] / 6.0 + lambda * (c[j - 1] * a[j] / w[i - 1] + d[j - 1] * c[j] / w[i]);
        }
        if j >= 2 {
            b[j][2] = lambda * d[j - 2] * a[j] / w[i - 1];
        }
        rhs[j] = a[j] * y[i - 1] + c[j] * y[i] + d[j] * y[i + 1];
    }
    // Banded Cholesky B = L Lᵀ, l[j][k] = L_{j, j−k}.
    let mut l = vec![[0.0f64; 3]; m];
    for j in 0..m {
        for k in (0..=2.min(j)).rev() {
            let i = j - k;
            let mut s = b[j][k];
            // Σ_{q < i} L_{j,q} L_{i,q}, q within both bands.
            for q in j.saturating_sub(2)..i {
                s -= l[j][j - q] * l[i][i - q];
            }
            l[j][k] = if k == 0 { s.max(1e-300).sqrt() } else { s / l[i][0] };
        }
    }
    let mut z = rhs;
    for j in 0..m {
        for k in 1..=2.min(j) {
            z[j] -= l[j][k] * z[j - k];
        }
        z[j] /= l[j][0];
    }
    for j in (0..m).rev() {
        for k in 1..=2 {
            if j + k < m {
                z[j] -= l[j + k][k] * z[j + k];
            }
        }
        z[j] /= l[j][0];
    }
    let gamma = z;
    let mut g = y.to_vec();
    for j in 0..m {
        let i = j + 1;
        g[i - 1] -= lambda * a[j] * gamma[j] / w[i - 1];
        g[i] -= lambda * c[j] * gamma[j] / w[i];
        g[i + 1] -= lambda * d[j] * gamma[j] / w[i + 1];
    }
    (g, gamma)
}

/// Bisects log λ so that the RMS residual of [`smooth_once`], weighted by the noise weights
/// `noise_w`, equals `sigma` (it grows monotonically with λ, towards the least-squares line's).
fn smooth_to_residual(t: &[f64], y: &[f64], sigma: f64, noise_w: &[f64]) -> (Vec<f64>, Vec<f64>, f64) {
    let n = t.len() as f64;
    let hbar = (t[t.len() - 1] - t[0]) / (n - 1.0);
    let rms = |g: &[f64]| (y.iter().zip(g).zip(noise_w).map(|((a, b), w)| w * (a - b).powi(2)).sum::<f64>() / n).sqrt();
    // λ ~ h³ smooths over a few samples; search 10 decades below to 16 above.
    let (mut lo, mut hi) = ((hbar.powi(3)).ln() - 23.0, (hbar.powi(3)).ln() + 37.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        let (g, _) = smooth_once(t, y, noise_w, mid.exp());
        if rms(&g) > sigma {
            hi = mid
        } else {
            lo = mid
        }
    }
    let lambda = lo.exp();
    // Robustness: a few reweighting passes (Huber weights at 2.5σ) so that the odd wrong
    // sample (a decomposition picked badly) pulls the curve less than its neighbours do.
    let mut w = noise_w.to_vec();
    let (mut g, mut gamma) = smooth_once(t, y, &w, lambda);
    for _ in 0..3 {
        for k in 0..t.len() {
            // Against the sample's own noise, σ/√w_k.
            let r = (y[k] - g[k]).abs() * noise_w[k].sqrt();
            w[k] = noise_w[k] * if r <= 2.5 * sigma { 1.0 } else { 2.5 * sigma / r };
        }
        (g, gamma) = smooth_once(t, y, &w, lambda);
    }
    (g, gamma, lambda)
}

/// Second derivatives at the knots for the not-a-knot spline, by a tridiagonal solve.
fn moments_not_a_knot(t: &[f64], y: &[f64]) -> Vec<f64> {
    let n = t.len();
    if n == 2 {
        return vec![0.0, 0.0];
    }
    let h: Vec<f64> = (0..n - 1).map(|i| t[i + 1] - t[i]).collect();
    let slope: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
    if n == 3 {
        // The parabola through the three points: constant second derivative.
        let m = 2.0 * (slope[1] - slope[0]) / (h[0] + h[1]);
        return vec![m; 3];
    }
    // Interior equations i = 1..n−2: h_{i−1} M_{i−1} + 2(h_{i−1}+h_i) M_i + h_i M_{i+1} = 6 (s_i − s_{i−1}).
    // Not-a-knot: M_0 = (1 + h0/h1) M_1 − (h0/h1) M_2, and symmetrically at the end;
    // substituted into the first and last interior equations.
    let m = n - 2;
    let mut lower = vec![0.0; m];
    let mut diag = vec![0.0; m];
    let mut upper = vec![0.0; m];
    let mut rhs = vec![0.0; m];
    for j in 0..m {
        let i = j + 1;
        lower[j] = h[i - 1];
        diag[j] = 2.0 * (h[i - 1] + h[i]);
        upper[j] = h[i];
        rhs[j] = 6.0 * (slope[i] - slope[i - 1]);
    }
    let (h0, h1) = (h[0], h[1]);
    diag[0] += h0 * (1.0 + h0 / h1);
    upper[0] -= h0 * h0 / h1;
    let (hl, hp) = (h[n - 2], h[n - 3]);
    diag[m - 1] += hl * (1.0 + hl / hp);
    lower[m - 1] -= hl * hl / hp;
    // Thomas algorithm.
    for j in 1..m {
        let w = lower[j] / diag[j - 1];
        diag[j] -= w * upper[j - 1];
        rhs[j] -= w * rhs[j - 1];
    }
    let mut inner = vec![0.0; m];
    inner[m - 1] = rhs[m - 1] / diag[m - 1];
    for j in (0..m - 1).rev() {
        inner[j] = (rhs[j] - upper[j] * inner[j + 1]) / diag[j];
    }
    let mut out = vec![0.0; n];
    out[1..n - 1].copy_from_slice(&inner);
    out[0] = (1.0 + h0 / h1) * out[1] - (h0 / h1) * out[2];
    out[n - 1] = (1.0 + hl / hp) * out[n - 2] - (hl / hp) * out[n - 3];
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_on_cubics_with_uneven_knots() {
        let f = |t: f64| 2.0 * t * t * t - 3.0 * t * t + 0.5 * t - 7.0;
        let df = |t: f64| 6.0 * t * t - 6.0 * t + 0.5;
        let ddf = |t: f64| 12.0 * t - 6.0;
        let times = [0.0, 0.3, 0.35, 1.0, 1.7, 2.0, 2.9];
        let samples: Vec<Vec<f64>> = times.iter().map(|&t| vec![f(t), -f(t)]).collect();
        let s = CubicSpline::fit(&times, &samples).unwrap();
        for i in 0..=100 {
            let t = 2.9 * i as f64 / 100.0;
            let p = s.eval(t);
            assert!((p.value[0] - f(t)).abs() < 1e-9, "value at {t}");
            assert!((p.value[1] + f(t)).abs() < 1e-9);
            assert!((p.d1[0] - df(t)).abs() < 1e-8, "d1 at {t}");
            assert!((p.d2[0] - ddf(t)).abs() < 1e-7, "d2 at {t}");
        }
    }

    #[test]
    fn derivative_of_sin_sampled_at_30hz() {
        let times: Vec<f64> = (0..=600).map(|k| k as f64 / 30.0).collect();
        let samples: Vec<Vec<f64>> = times.iter().map(|&t| vec![t.sin()]).collect();
        let s = CubicSpline::fit(&times, &samples).unwrap();
        let mut worst: f64 = 0.0;
        for i in 0..20000 {
            let t = 20.0 * i as f64 / 20000.0;
            worst = worst.max((s.eval(t).d1[0] - t.cos()).abs());
        }
        assert!(worst < 1e-4, "max |d/dt error| = {worst}");
    }

    #[test]
    fn passes_through_samples_and_handles_two_and_three_points() {
        let s = CubicSpline::fit(&[0.0, 1.0], &[vec![1.0], vec![3.0]]).unwrap();
        assert!((s.eval(0.5).value[0] - 2.0).abs() < 1e-12);
        let s = CubicSpline::fit(&[0.0, 1.0, 3.0], &[vec![0.0], vec![1.0], vec![9.0]]).unwrap();
        assert!((s.eval(2.0).value[0] - 4.0).abs() < 1e-12); // y = t²
        assert!((s.eval(2.0).d1[0] - 4.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_samples() {
        assert_eq!(CubicSpline::fit(&[0.0], &[vec![1.0]]), Err(SplineError::TooFewSamples(1)));
        assert_eq!(CubicSpline::fit(&[0.0, 0.0], &[vec![1.0], vec![2.0]]), Err(SplineError::TimesNotIncreasing(1)));
        assert!(matches!(
            CubicSpline::fit(&[0.0, 1.0], &[vec![1.0], vec![2.0, 3.0]]),
            Err(SplineError::WrongDimension { .. })
        ));
        assert_eq!(CubicSpline::fit(&[0.0, 1.0], &[vec![f64::NAN], vec![2.0]]), Err(SplineError::NotFinite(0)));
    }

    #[test]
    fn smoothing_spline_is_a_c2_spline_and_removes_noise() {
        // sin t at 30 Hz with σ = 0.05 noise: the smoothing spline's derivative is far
        // closer to cos t than the interpolating one's.
        let times: Vec<f64> = (0..=600).map(|k| k as f64 / 30.0).collect();
        let mut rng = crate::core::rng::Rng::new(7);
        let sigma = 0.05;
        let samples: Vec<Vec<f64>> = times.iter().map(|&t| vec![t.sin() + sigma * rng.normal(), 2.0 * t]).collect();
        let (s, rep) = CubicSpline::fit_smoothing(&times, &samples).unwrap();
        assert!((rep[0].noise_sigma - sigma).abs() < 0.15 * sigma, "σ estimate {}", rep[0].noise_sigma);
        assert!((rep[0].residual_rms - rep[0].noise_sigma).abs() < 1e-3 * sigma);
        assert_eq!(rep[1].lambda, 0.0, "exact samples are interpolated");
        let interp = CubicSpline::fit(&times, &samples).unwrap();
        let (mut e_s, mut e_i) = (0.0f64, 0.0f64);
        for k in 30..570 {
            let t = k as f64 / 30.0 + 0.013;
            e_s = e_s.max((s.eval(t).d1[0] - t.cos()).abs());
            e_i = e_i.max((interp.eval(t).d1[0] - t.cos()).abs());
            assert!((s.eval(t).d1[1] - 2.0).abs() < 1e-9);
        }
        assert!(e_s < 0.25 && e_s < 0.1 * e_i, "max derivative error: smoothing {e_s}, interpolating {e_i}");
        // C¹ continuity across knots: the value and slope from both sides agree.
        for k in 1..600 {
            let t = times[k];
            let (l, r) = (s.eval(t - 1e-9), s.eval(t + 1e-9));
            assert!((l.value[0] - r.value[0]).abs() < 1e-7 && (l.d1[0] - r.d1[0]).abs() < 1e-5, "kink at {t}");
        }
    }

    #[test]
    fn noise_that_varies_along_the_signal_is_smoothed_where_it_is() {
        // sin t at 30 Hz, σ = 0.002 but ten times that over the last three seconds (as Θ_d near
        // a fronto-parallel reference): the weighted fit's derivative there is far closer to
        // cos t than one λ for the whole signal gives, and no worse elsewhere.
        let times: Vec<f64> = (0..=600).map(|k| k as f64 / 30.0).collect();
        let mut rng = crate::core::rng::Rng::new(11);
        let sigma = |t: f64| if t >= 17.0 { 0.02 } else { 0.002 };
        let y: Vec<f64> = times.iter().map(|&t| t.sin() + sigma(t) * rng.normal()).collect();
        let samples: Vec<Vec<f64>> = y.iter().map(|&v| vec![v]).collect();
        let (s, rep) = CubicSpline::fit_smoothing(&times, &samples).unwrap();
        let w = local_noise_weights(&y, rep[0].noise_sigma);
        let noisy = (510..=600).filter(|&k| w[k] < 1.0).count();
        assert!(noisy > 80 && w[..480].iter().all(|&w| w == 1.0), "{noisy} weighted down");
        assert!((5.0..20.0).contains(&rep[0].noise_max_ratio), "{rep:?}");
        assert!((rep[0].noisier_fraction - 90.0 / 601.0).abs() < 0.03, "{rep:?}");
        let (g, gamma, _) = smooth_to_residual(&times, &y, rep[0].noise_sigma, &vec![1.0; y.len()]);
        let mut moments = vec![0.0; y.len()];
        moments[1..y.len() - 1].copy_from_slice(&gamma);
        let plain = CubicSpline { dim: 1, knots: times.clone(), values: g, moments };
        let err = |sp: &CubicSpline, lo: f64, hi: f64| {
            let ts: Vec<f64> = (0..200).map(|i| lo + (hi - lo) * i as f64 / 199.0).collect();
            (ts.iter().map(|&t| (sp.eval(t).d1[0] - t.cos()).powi(2)).sum::<f64>() / ts.len() as f64).sqrt()
        };
        let (noisy_w, noisy_p) = (err(&s, 17.5, 19.5), err(&plain, 17.5, 19.5));
        let (quiet_w, quiet_p) = (err(&s, 2.0, 15.0), err(&plain, 2.0, 15.0));
        eprintln!("varying noise: Θ̇ RMS error {noisy_w:.4} (weighted) / {noisy_p:.4} (one λ) where noisy, {quiet_w:.4} / {quiet_p:.4} elsewhere");
        assert!(noisy_w < 0.4 * noisy_p, "derivative RMS error where noisy: {noisy_w} weighted, {noisy_p} plain");
        assert!(quiet_w < 1.2 * quiet_p + 1e-3, "where quiet: {quiet_w} weighted, {quiet_p} plain");
        // Noise the same everywhere: every weight 1, the plain fit.
        let even: Vec<f64> = times.iter().map(|&t| t.sin() + 0.002 * rng.normal()).collect();
        assert!(local_noise_weights(&even, noise_sigma(&even)).iter().all(|&w| w == 1.0));
    }

    #[test]
    fn noise_estimate_ignores_smooth_signal_and_outliers() {
        let y: Vec<f64> = (0..300).map(|k| 50.0 * (k as f64 / 30.0).sin()).collect();
        assert!(noise_sigma(&y) < 1e-3);
        let mut rng = crate::core::rng::Rng::new(3);
        let mut z: Vec<f64> = y.iter().map(|v| v + 0.1 * rng.normal()).collect();
        for k in (0..300).step_by(50) {
            z[k] += 30.0;
        }
        let s = noise_sigma(&z);
        assert!((s - 0.1).abs() < 0.03, "σ with outliers {s}");
    }
}
