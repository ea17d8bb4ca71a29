//! The closed loop with ideal features (no images): exact projections of the target
//! → homography against the reference (15) → decomposition chosen by n* → e_v, e_ω
//! → controller → plant, with the desired trajectory sampled at a prerecorded rate from
//! the scenario's motion (58) and splined (Remark 3).

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::{Plant, Scenario};
use crate::core::control::Configuration;
use crate::core::control::{self, CameraInHand, Command, Estimates, FixedCamera, Gains};
use crate::core::desired::{DesiredSample, DesiredTrajectory};
use crate::core::geometry::homography::{HomographyError, NormalFit, Prior};
use crate::core::measure::measure;
use crate::core::signals;

#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error("target not visible at t = {0:.3} s (a point is behind the camera)")]
    NotVisible(f64),
    #[error("homography failed at t = {t:.3} s: {source}")]
    Homography { t: f64, source: HomographyError },
    #[error("desired trajectory: {0}")]
    Spline(#[from] crate::core::spline::SplineError),
}

/// Settings of an ideal-feature run.
#[derive(Clone, Debug)]
pub struct IdealLoopConfig {
    pub scenario: Scenario,
    pub configuration: Configuration,
    pub gains: Gains,
    pub duration_secs: f64,
    /// Integration and control period (the reference simulation: 1 ms, Euler).
    pub dt_secs: f64,
    /// Rate of the "prerecorded" desired samples.
    pub desired_rate_hz: f64,
    /// The R* the controller uses in (5): the true one, or a coarse guess.
    pub r_star_used: Rotation3<f64>,
    pub initial_estimates: Estimates,
}

impl IdealLoopConfig {
    /// The paper's noise-free case: gains (59), 20 s, 1 ms, desired at 30 Hz, ẑ(0) = ŝ(0) = 0.
    /// Camera-in-hand: the same scenario with the camera moving, gains [`Gains::camera_in_hand`].
    pub fn paper(configuration: Configuration) -> Self {
        let scenario = Scenario::paper();
        let gains = match configuration {
            Configuration::FixedCamera => Gains::paper_noise_free(),
            Configuration::CameraInHand => Gains::camera_in_hand(),
        };
        Self {
            r_star_used: scenario.r_star(),
            scenario,
            configuration,
            gains,
            duration_secs: 20.0,
            dt_secs: 1e-3,
            desired_rate_hz: 30.0,
            initial_estimates: Estimates::default(),
        }
    }
}

/// One control step of the loop.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LoopSample {
    pub time_secs: f64,
    pub command: Command,
    pub estimates: Estimates,
    /// V of (36) (camera-in-hand: without the s̃ term).
    pub lyapunov: f64,
}

/// Samples the scenario's desired motion at `rate_hz` over [0, duration] (plus one sample
/// beyond, so the spline covers the run), measures each ideal image against the reference
/// and fits the splines of p_ed and Θ_d.
pub fn desired_from_scenario(
    scenario: &Scenario,
    rate_hz: f64,
    duration_secs: f64,
    prior: &Prior,
) -> Result<DesiredTrajectory, LoopError> {
    let reference_px = scenario.project(&scenario.reference).ok_or(LoopError::NotVisible(0.0))?;
    let n = (duration_secs * rate_hz).ceil() as usize + 1;
    let mut samples = Vec::with_capacity(n + 1);
    let mut prev: Option<Vector3<f64>> = None;
    for k in 0..=n {
        let t = k as f64 / rate_hz;
        let px = scenario.project(&scenario.desired_pose(t)).ok_or(LoopError::NotVisible(t))?;
        let (m, _) = measure(&scenario.camera, &reference_px, &px, prior, prev.as_ref())
            .map_err(|source| LoopError::Homography { t, source })?;
        prev = Some(m.theta);
        samples.push(DesiredSample { time_secs: t, p_ed: signals::p_e(&m.p1_px, m.alpha1), theta_d: m.theta });
    }
    Ok(DesiredTrajectory::fit(&samples)?)
}

/// Runs the ideal-feature closed loop; one sample per control step.
pub fn run(cfg: &IdealLoopConfig) -> Result<Vec<LoopSample>, LoopError> {
    let sc = &cfg.scenario;
    let prior = Prior {
        normal: Some(crate::core::geometry::normal_from_r_star(&cfg.r_star_used, &sc.reference.translation.vector)),
        previous: None,
        normal_fit: NormalFit::None,
        starts: vec![],
    };
    let desired = desired_from_scenario(sc, cfg.desired_rate_hz, cfg.duration_secs, &prior)?;
    let reference_px = sc.project(&sc.reference).ok_or(LoopError::NotVisible(0.0))?;
    let mut plant = Plant::new(sc.initial, cfg.configuration);
    let mut est = cfg.initial_estimates;
    let fixed = FixedCamera { camera: sc.camera, gains: cfg.gains, r_star: cfg.r_star_used };
    let in_hand = CameraInHand { camera: sc.camera, gains: cfg.gains };
    let z1_star = sc.z1_star();
    let s1 = sc.target.points[0];
    let steps = (cfg.duration_secs / cfg.dt_secs).round() as usize;
    let mut out = Vec::with_capacity(steps + 1);
    let mut prev_theta: Option<Vector3<f64>> = None;
    for k in 0..=steps {
        let t = k as f64 * cfg.dt_secs;
        let px = sc.project(&plant.cam_from_target).ok_or(LoopError::NotVisible(t))?;
        let (m, _) = measure(&sc.camera, &reference_px, &px, &prior, prev_theta.as_ref())
            .map_err(|source| LoopError::Homography { t, source })?;
        prev_theta = Some(m.theta);
        let d = desired.at(t);
        let before = est;
        let (c, s1_true) = match cfg.configuration {
            Configuration::FixedCamera => (fixed.step(&mut est, &m, &d, cfg.dt_secs), Some(&s1)),
            Configuration::CameraInHand => (in_hand.step(&mut est, &m, &d, cfg.dt_secs), None),
        };
        let lyapunov = control::lyapunov(&cfg.gains, &c.e_omega, &c.e_v, z1_star, s1_true, &before);
        out.push(LoopSample { time_secs: t, command: c, estimates: before, lyapunov });
        plant.step(&c.v, &c.omega, cfg.dt_secs);
    }
    Ok(out)
}
