//! The paper's Section VIII loop with images in it: `vsplan fit` on the bundled desired
//! images, then `vsrun --synthetic` renders the target at the plant's pose, detects the tag,
//! measures, commands and moves the plant, 30 frames/s for 20 s. Fixed camera with gains
//! (59) and camera-in-hand. Compared with the ideal-feature loop (no images) sampled at the
//! same 30 Hz, and checked against the run's own ground truth.
//!
//! Prints the measured numbers (run with `--nocapture` to see them).
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::path::{Path, PathBuf};

use common::Bin;
use vservo::core::control::Configuration;
use vservo::sim::ideal::{self, IdealLoopConfig};

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("vservo-loop-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn plan(dir: &Path) -> PathBuf {
    let p = dir.join("plan.json");
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/paper/desired");
    Bin::vsplan().arg("fit").arg(&data).arg("-o").arg(&p).ok();
    p
}

/// RMS over [10, 20] s of ‖e_v(u,v)‖ (px) and ‖e_ω‖ (°), measured and true, and lost frames.
struct Window {
    ev: f64,
    ew: f64,
    ev_true: f64,
    ew_true: f64,
    lost: usize,
    frames: usize,
}

/// `vsrun --synthetic --config CONFIG` with `extra` options, its JSON lines in `out`.
fn run(plan: &Path, config: &str, extra: &[&str], out: &Path) -> Window {
    let stderr = Bin::vsrun().plan(plan).args(["--synthetic", "--config", config]).args(extra).jsonl(out).ok().stderr;
    println!("{config} {extra:?}: {}", stderr.trim());
    let text = std::fs::read_to_string(out).unwrap();
    let (mut w, mut n) = (Window { ev: 0.0, ew: 0.0, ev_true: 0.0, ew_true: 0.0, lost: 0, frames: 0 }, 0.0);
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        w.frames += 1;
        if v["status"] != "tracking" {
            w.lost += 1;
            continue;
        }
        let t = v["time_secs"].as_f64().unwrap();
        if t < 10.0 {
            continue;
        }
        let f = |x: &serde_json::Value, i: usize| x[i].as_f64().unwrap();
        let (ev, ew) = (&v["e_v"], &v["e_omega"]);
        let (tv, tw) = (&v["truth"]["e_v"], &v["truth"]["e_omega"]);
        w.ev += f(ev, 0).powi(2) + f(ev, 1).powi(2);
        w.ew += f(ew, 0).powi(2) + f(ew, 1).powi(2) + f(ew, 2).powi(2);
        w.ev_true += f(tv, 0).powi(2) + f(tv, 1).powi(2);
        w.ew_true += f(tw, 0).powi(2) + f(tw, 1).powi(2) + f(tw, 2).powi(2);
        n += 1.0;
    }
    w.ev = (w.ev / n).sqrt();
    w.ew = (w.ew / n).sqrt().to_degrees();
    w.ev_true = (w.ev_true / n).sqrt();
    w.ew_true = (w.ew_true / n).sqrt().to_degrees();
    w
}

/// The same window of the ideal-feature loop, controlled at 30 Hz like the camera.
fn ideal_at_30hz(configuration: Configuration) -> (f64, f64) {
    let mut cfg = IdealLoopConfig::paper(configuration);
    cfg.dt_secs = 1.0 / 30.0;
    let s = ideal::run(&cfg).unwrap();
    let win: Vec<_> = s.iter().filter(|x| x.time_secs >= 10.0).collect();
    let n = win.len() as f64;
    let ev = (win.iter().map(|x| x.command.e_v.xy().norm_squared()).sum::<f64>() / n).sqrt();
    let ew = (win.iter().map(|x| x.command.e_omega.norm_squared()).sum::<f64>() / n).sqrt().to_degrees();
    (ev, ew)
}

/// `scripts/experiments.sh`'s options for the paper's rows: ẑ_1*(0) = 0, ŝ_1(0) = 0 and the
/// law uncorrected for the hold, images at 30 frames/s, noise seed 1.
const PAPER: [&str; 11] =
    ["--features", "images", "--fps", "30", "--z1-star0", "0", "--s1-hat0", "0,0,0", "--hold", "none", "--seed"];

/// `value` within `rel` of the figure `doc` gives for it.
fn holds(what: &str, value: f64, doc: f64, rel: f64) {
    println!("{what}: {value:.4} (documented {doc})");
    assert!((value / doc - 1.0).abs() <= rel, "{what}: {value:.4}, documented {doc} (within {:.0} %)", rel * 100.0);
}

#[test]
fn the_papers_experiments_through_images_hold_the_documented_figures() {
    let d = dir();
    let plan = plan(&d);
    // README's results and docs/experiments.md's rows "noise-free, gains (59)" and
    // "camera-in-hand (Section VII)", images at 30 fps: truth RMS over 10–20 s and measured
    // (px, °), frames lost. The loop renders, detects and integrates the same way every run
    // (seed 1): 5 % holds the figures to their last digit's rounding and a little more.
    let rows = [
        ("fixed-camera", "paper59", [0.140, 0.061, 0.140, 0.069]),
        ("camera-in-hand", "in-hand", [0.354, 0.060, 0.355, 0.060]),
    ];
    for (config, gains, doc) in rows {
        let mut args = PAPER.to_vec();
        args.extend(["1", "--gains", gains]);
        let w = run(&plan, config, &args, &d.join(format!("paper-{config}.jsonl")));
        assert_eq!((w.frames, w.lost), (601, 0), "{config}: one record per frame, none lost");
        holds(&format!("{config}: true ‖e_v(u,v)‖ px"), w.ev_true, doc[0], 0.05);
        holds(&format!("{config}: true ‖e_ω‖ °"), w.ew_true, doc[1], 0.05);
        holds(&format!("{config}: measured ‖e_v(u,v)‖ px"), w.ev, doc[2], 0.05);
        holds(&format!("{config}: measured ‖e_ω‖ °"), w.ew, doc[3], 0.05);
    }
}

#[test]
fn synthetic_loop_through_images_tracks_like_the_ideal_loop() {
    let d = dir();
    let plan = plan(&d);
    for (config, configuration) in
        [("fixed-camera", Configuration::FixedCamera), ("camera-in-hand", Configuration::CameraInHand)]
    {
        // vsrun's defaults (gains from time constants, estimates from the plan, the hold
        // corrected, the gate, the limits).
        let w = run(&plan, config, &[], &d.join(format!("{config}.jsonl")));
        let (ideal_ev, ideal_ew) = ideal_at_30hz(configuration);
        println!(
            "images in the loop, {config}, 10–20 s RMS: |e_v(u,v)| {:.3} px (true {:.3}), |e_ω| {:.3}° (true {:.3}°); ideal features at 30 Hz: {ideal_ev:.3} px, {ideal_ew:.3}°; {} of {} frames lost",
            w.ev, w.ev_true, w.ew, w.ew_true, w.lost, w.frames
        );
        assert_eq!(w.frames, 601, "one record per frame");
        assert_eq!(w.lost, 0, "the tag stays detected");
        // Measured and true pixel errors agree (corners are accurate to ~0.01 px).
        assert!((w.ev - w.ev_true).abs() < 0.02, "measured {} vs true {}", w.ev, w.ev_true);
        // The foundation's convergence figures with images in the loop (docs/experiments.md):
        // ‖e_v(u,v)‖ under 0.5 px RMS over 10–20 s and ‖e_ω‖ under 0.5°, measured and true,
        // which the defaults beat by far (measured 2026-12-20: true 0.011 px, 0.065° fixed,
        // 0.012 px, 0.065° in hand; held within 2×); and no worse than the ideal-feature loop
        // controlled at the same rate.
        assert!(w.ev < 0.025 && w.ev_true < 0.025, "{config}: e_v {} px (true {})", w.ev, w.ev_true);
        assert!(w.ew < 0.13 && w.ew_true < 0.13, "{config}: e_ω {}° (true {}°)", w.ew, w.ew_true);
        assert!(w.ev < ideal_ev, "{config}: e_v {} px vs ideal {ideal_ev}", w.ev);
        if configuration == Configuration::FixedCamera {
            // docs/experiments.md: ideal features sampled at 30 Hz, 0.62 px and 0.31° (the
            // ideal loop is exact arithmetic on the same scenario: 2 % covers the rounding).
            holds("ideal features at 30 Hz, fixed camera: ‖e_v(u,v)‖ px", ideal_ev, 0.62, 0.02);
            holds("ideal features at 30 Hz, fixed camera: ‖e_ω‖ °", ideal_ew, 0.31, 0.02);
        }
    }
}
