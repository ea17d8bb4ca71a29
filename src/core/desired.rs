//! The desired trajectory as the controller sees it: splines through the prerecorded
//! samples of p_ed (17) and Θ_d (19), giving p_ed, ṗ_ed, Θ_d, Θ̇_d at any t (Remark 3).
//!
//! Before the first sample and after the last one the trajectory holds: the end value,
//! zero derivative (a plan never extrapolates a cubic). Never touches: I/O.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::core::control::Desired;
use crate::core::spline::{noise_sigma, CubicSpline, SmoothingReport, SplineError};

/// How the splines follow the samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Smoothing {
    /// Through every sample (not-a-knot), as the paper's MATLAB `spline`.
    Interpolate,
    /// Smoothing splines with λ set from the samples' own noise level (measured samples).
    #[default]
    Auto,
}

/// One prerecorded desired sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DesiredSample {
    pub time_secs: f64,
    pub p_ed: Vector3<f64>,
    pub theta_d: Vector3<f64>,
}

/// Splines of p_ed (3) and Θ_d (3) in one 6-dimensional spline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DesiredTrajectory {
    pub spline: CubicSpline,
}

fn columns(samples: &[DesiredSample]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let times = samples.iter().map(|s| s.time_secs).collect();
    let values =
        samples.iter().map(|s| vec![s.p_ed.x, s.p_ed.y, s.p_ed.z, s.theta_d.x, s.theta_d.y, s.theta_d.z]).collect();
    (times, values)
}

/// Per component (p_ed u, v, −ln α; Θ_d x, y, z) the samples' noise σ, for splines that
/// interpolate them (λ = 0, no residual).
pub fn noise_report(samples: &[DesiredSample]) -> Vec<SmoothingReport> {
    let (_, values) = columns(samples);
    (0..6)
        .map(|c| {
            let y: Vec<f64> = values.iter().map(|v| v[c]).collect();
            SmoothingReport {
                noise_sigma: noise_sigma(&y),
                lambda: 0.0,
                residual_rms: 0.0,
                noisier_fraction: 0.0,
                noise_max_ratio: 1.0,
            }
        })
        .collect()
}

impl DesiredTrajectory {
    /// Interpolating splines through every sample (the paper's Remark 3; right for exact samples).
    pub fn fit(samples: &[DesiredSample]) -> Result<Self, SplineError> {
        let (times, values) = columns(samples);
        Ok(Self { spline: CubicSpline::fit(&times, &values)? })
    }

    /// Smoothing splines ([`CubicSpline::fit_smoothing`]): for samples measured from images,
    /// whose noise an interpolating spline would pass on, differentiated, into the
    /// feed-forward terms ṗ_ed, Θ̇_d. One report per component (p_ed u, v, −ln α; Θ_d x, y, z).
    pub fn fit_smoothing(samples: &[DesiredSample]) -> Result<(Self, Vec<SmoothingReport>), SplineError> {
        let (times, values) = columns(samples);
        let (spline, reports) = CubicSpline::fit_smoothing(&times, &values)?;
        Ok((Self { spline }, reports))
    }

    pub fn start(&self) -> f64 {
        self.spline.start()
    }

    pub fn end(&self) -> f64 {
        self.spline.end()
    }

    /// p_ed, ṗ_ed, Θ_d, Θ̇_d at `t` (held outside the sampled interval).
    /// The task's scale for the gains (`control::TaskScale`): the rates at 200 midpoints
    /// over the trajectory (they are zero outside it), seen by `camera`, the target's first
    /// point at depth `z1_star_m` at the reference.
    pub fn task_scale(
        &self,
        camera: &crate::core::camera::Intrinsics,
        z1_star_m: f64,
    ) -> crate::core::control::TaskScale {
        let (t0, t1, n) = (self.start(), self.end(), 200);
        let samples = (0..n).map(|k| self.at(t0 + (t1 - t0) * (k as f64 + 0.5) / n as f64));
        crate::core::control::TaskScale::of(samples, camera, z1_star_m)
    }

    pub fn at(&self, t: f64) -> Desired {
        let inside = t >= self.start() && t <= self.end();
        let p = self.spline.eval(t.clamp(self.start(), self.end()));
        let d = |i: usize| if inside { p.d1[i] } else { 0.0 };
        Desired {
            p_ed: Vector3::new(p.value[0], p.value[1], p.value[2]),
            p_ed_dot: Vector3::new(d(0), d(1), d(2)),
            theta_d: Vector3::new(p.value[3], p.value[4], p.value[5]),
            theta_d_dot: Vector3::new(d(3), d(4), d(5)),
        }
    }
}
