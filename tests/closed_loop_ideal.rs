//! The paper's Section VIII loop with ideal features (no images): convergence figures,
//! the Lyapunov function (36), bounded estimates — fixed camera with gains (59), and the
//! camera-in-hand extension (47)–(49) on a scenario of the same scale.
//!
//! Prints the measured numbers (run with `--nocapture` to see them).

use vservo::core::control::Configuration;
use vservo::core::control::Gains;
use vservo::sim::ideal::{self, IdealLoopConfig, LoopSample};

fn at(samples: &[LoopSample], t: f64) -> &LoopSample {
    samples.iter().min_by(|a, b| (a.time_secs - t).abs().total_cmp(&(b.time_secs - t).abs())).unwrap()
}

fn pixel_err(s: &LoopSample) -> f64 {
    (s.command.e_v.x.powi(2) + s.command.e_v.y.powi(2)).sqrt()
}

fn report(name: &str, samples: &[LoopSample]) {
    for t in [0.0, 5.0, 10.0, 15.0, 20.0] {
        let s = at(samples, t);
        println!(
            "{name}: t = {t:4.1} s  |e_v(u,v)| = {:9.4} px  |e_v3| = {:.2e}  |e_w| = {:8.4} deg  z1* = {:.4}  s1 = [{:.4}, {:.4}, {:.4}]  V = {:.4e}",
            pixel_err(s), s.command.e_v.z.abs(), s.command.e_omega.norm().to_degrees(), s.estimates.z1_star,
            s.estimates.s1.x, s.estimates.s1.y, s.estimates.s1.z, s.lyapunov
        );
    }
}

/// `value` within 5 % of the figure `doc` docs/experiments.md gives for it (the loop is
/// exact arithmetic, the same every run: 5 % is the figures' rounding and a little more).
fn holds(what: &str, value: f64, doc: f64) {
    println!("{what}: {value:.4} (documented {doc})");
    assert!((value / doc - 1.0).abs() <= 0.05, "{what}: {value:.4}, documented {doc}");
}

/// docs/experiments.md's row for a case: ‖e_v(u,v)‖ (px) at 5, 10, 20 s, ‖e_ω‖ (°) at 5, 10 s.
fn holds_row(name: &str, samples: &[LoopSample], doc: [f64; 5]) {
    for (k, t) in [5.0, 10.0, 20.0].into_iter().enumerate() {
        holds(&format!("{name}: ‖e_v(u,v)‖ at {t} s, px"), pixel_err(at(samples, t)), doc[k]);
    }
    for (k, t) in [5.0, 10.0].into_iter().enumerate() {
        holds(&format!("{name}: ‖e_ω‖ at {t} s, °"), at(samples, t).command.e_omega.norm().to_degrees(), doc[3 + k]);
    }
}

/// What both configurations share: e_ω's exponential (32)/(50), the documented row, the
/// Lyapunov function (36) never rising by more than `max_rise_allowed` in a step, bounded estimates.
fn check_common(name: &str, cfg: &IdealLoopConfig, samples: &[LoopSample], doc: [f64; 5], max_rise_allowed: f64) {
    report(name, samples);
    let e0 = samples[0].command.e_omega;
    let kw = cfg.gains.k_omega;
    // (32)/(50): ė_ω = −K_ω e_ω, so each axis follows e_ω(0) exp(−K_ω t).
    let mut worst: f64 = 0.0;
    for s in samples {
        for i in 0..3 {
            let want = e0[i] * (-kw[i] * s.time_secs).exp();
            worst = worst.max((s.command.e_omega[i] - want).abs());
        }
    }
    println!(
        "{name}: max per-axis deviation of e_w from e_w(0) exp(-K_w t) = {:.3e} rad ({:.4} of |e_w(0)|)",
        worst,
        worst / e0.norm()
    );
    // docs/experiments.md: within 3.7·10⁻⁴ rad (0.02 % of ‖e_ω(0)‖), the explicit Euler step's.
    assert!(worst < 4.1e-4 && worst < 2.1e-4 * e0.norm(), "{name}: e_omega leaves the exponential envelope by {worst}");
    holds_row(name, samples, doc);

    // (38): V̇ = −e_ωᵀK_ωe_ω − e_vᵀK_ve_v ≤ 0. Allow the Euler step's O(dt²) growth.
    let mut max_rise: f64 = 0.0;
    for w in samples.windows(2) {
        max_rise = max_rise.max((w[1].lyapunov - w[0].lyapunov) / w[0].lyapunov.max(1e-12));
    }
    println!(
        "{name}: V(0) = {:.4e}, V(end) = {:.4e}, largest relative one-step rise = {:.2e}",
        samples[0].lyapunov,
        samples.last().unwrap().lyapunov,
        max_rise
    );
    assert!(max_rise < max_rise_allowed, "{name}: V rose by a relative {max_rise} in one step");
    assert!(samples.last().unwrap().lyapunov < samples[0].lyapunov);

    for s in samples {
        assert!(s.estimates.z1_star.is_finite() && s.estimates.z1_star.abs() < 100.0);
        assert!(s.estimates.s1.norm() < 10.0);
        assert!(s.command.v.iter().chain(s.command.omega.iter()).all(|x| x.is_finite()));
    }
}

#[test]
fn fixed_camera_paper_gains_59() {
    let cfg = IdealLoopConfig::paper(Configuration::FixedCamera);
    let samples = ideal::run(&cfg).expect("loop runs");
    // docs/experiments.md: 9.61 px, 0.178 px, 0.019 px; 3.50°, 0.133°; V never rises by more
    // than 9.2·10⁻¹³ (relative, one step: rounding, V ≈ 2.6·10⁶ dominated by z̃_1*²/2γ_1), held within 2×.
    check_common("fixed camera (59)", &cfg, &samples, [9.61, 0.178, 0.019, 3.50, 0.133], 1.8e-12);
    // Against the independent reference simulation (Euler, 1 ms, 30 Hz splined desired):
    // |e_v(u,v)| ≈ 9.6 px at 5 s, 0.18 px at 10 s, 0.014 px at 20 s; |e_w| ≈ 3.5° at 5 s, 0.13° at 10 s.
    let e5 = pixel_err(at(&samples, 5.0));
    let w5 = at(&samples, 5.0).command.e_omega.norm().to_degrees();
    let w10 = at(&samples, 10.0).command.e_omega.norm().to_degrees();
    assert!((e5 / 9.6 - 1.0).abs() < 0.3, "|e_v| at 5 s = {e5} px, reference 9.6");
    assert!((w5 / 3.5 - 1.0).abs() < 0.2, "|e_w| at 5 s = {w5} deg, reference 3.5");
    assert!((w10 / 0.13 - 1.0).abs() < 0.3, "|e_w| at 10 s = {w10} deg, reference 0.13");
}

#[test]
fn camera_in_hand_same_scale() {
    let cfg = IdealLoopConfig::paper(Configuration::CameraInHand);
    let samples = ideal::run(&cfg).expect("loop runs");
    // docs/experiments.md: 0.20 px, 0.033 px, 0.013 px; 3.50°, 0.133°. V of (36) without the
    // s̃_1 term rises by at most 2.3·10⁻³ in a step here (measured 2026-12-20; held within 2×).
    check_common("camera in hand (59)", &cfg, &samples, [0.20, 0.033, 0.013, 3.50, 0.133], 4.6e-3);
    // With the fixed camera's γ_1 = 3·10⁻⁶ in hand, ẑ_1* is learnt too slowly: 45 px at 20 s
    // (docs/experiments.md, `Gains::camera_in_hand`).
    let slow = IdealLoopConfig { gains: Gains::paper_noise_free(), ..cfg };
    let samples = ideal::run(&slow).expect("loop runs");
    holds("camera in hand, γ_1 = 3·10⁻⁶: ‖e_v(u,v)‖ at 20 s, px", pixel_err(at(&samples, 20.0)), 45.0);
}

#[test]
fn fixed_camera_coarse_r_star_stays_bounded() {
    // Section VIII's robustness case: R* replaced by diag{1, −1, −1} in (5).
    let mut cfg = IdealLoopConfig::paper(Configuration::FixedCamera);
    cfg.r_star_used = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_diagonal(
        &nalgebra::Vector3::new(1.0, -1.0, -1.0),
    ));
    cfg.gains = Gains::paper_noise_free();
    let samples = ideal::run(&cfg).expect("loop runs");
    report("fixed camera, coarse R*", &samples);
    // With the wrong R*, (32) no longer holds exactly: the errors stay bounded and small
    // (the paper's Figs 17–18) instead of converging to zero.
    let tail = samples.iter().filter(|s| s.time_secs >= 15.0);
    let (mut w, mut p) = (0.0f64, 0.0f64);
    for s in tail {
        w = w.max(s.command.e_omega.norm().to_degrees());
        p = p.max(pixel_err(s));
    }
    println!("fixed camera, coarse R*: max over 15-20 s: |e_w| = {w:.3} deg, |e_v(u,v)| = {p:.3} px");
    // docs/experiments.md's row: 11.8 px, 2.6 px, 1.8 px; 5.5°, 2.0°; and over 15–20 s at
    // most 2.86 px and 4.61° (measured 2026-12-20, the same every run).
    holds_row("fixed camera, coarse R*", &samples, [11.8, 2.6, 1.8, 5.5, 2.0]);
    holds("fixed camera, coarse R*: largest ‖e_ω‖ over 15-20 s, °", w, 4.61);
    holds("fixed camera, coarse R*: largest ‖e_v(u,v)‖ over 15-20 s, px", p, 2.86);
}
