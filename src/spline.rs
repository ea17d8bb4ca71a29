//! Cubic interpolating splines with not-a-knot end conditions — what MATLAB's `spline`
//! does, which the paper used to fit the prerecorded desired signals (Remark 3,
//! Section VIII) — on vector-valued samples, evaluated with first and second derivatives.
//!
//! Owns: fitting and evaluation. Never touches: I/O, OpenCV, AprilTag, Rerun.

use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SplineError {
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

    pub fn start(&self) -> f64 {
        self.knots[0]
    }

    pub fn end(&self) -> f64 {
        *self.knots.last().unwrap_or(&0.0)
    }

    /// Value, first and second derivative at `t`. Outside the knots the end pieces are
    /// extended (as MATLAB's `ppval`); callers that must not extrapolate clamp `t`.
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
            p.value[c] = m0 * a * a * a / (6.0 * h) + m1 * b * b * b / (6.0 * h) + (y0 / h - m0 * h / 6.0) * a + (y1 / h - m1 * h / 6.0) * b;
            p.d1[c] = -m0 * a * a / (2.0 * h) + m1 * b * b / (2.0 * h) - (y0 / h - m0 * h / 6.0) + (y1 / h - m1 * h / 6.0);
            p.d2[c] = (m0 * a + m1 * b) / h;
        }
        p
    }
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
        assert!(matches!(CubicSpline::fit(&[0.0, 1.0], &[vec![1.0], vec![2.0, 3.0]]), Err(SplineError::WrongDimension { .. })));
        assert_eq!(CubicSpline::fit(&[0.0, 1.0], &[vec![f64::NAN], vec![2.0]]), Err(SplineError::NotFinite(0)));
    }
}
