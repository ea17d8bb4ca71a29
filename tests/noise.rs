//! The paper's noise experiments (Section VIII): ideal features at 1 kHz and images at
//! 30 frames/s, 1 px of corner noise, the third-order 10 rad/s Butterworth, gains (60). Where
//! the filter acts decides it: on the image coordinates its lag trails the planned motion;
//! on the residual against the plan's desired corners it does not. Truth RMS over 10–20 s.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::path::Path;

use common::Bin;

/// True RMS of ‖e_v(u,v)‖ (px) and ‖e_ω‖ (°) over 10–20 s, and the frames not tracked.
fn run(plan: &Path, out: &Path, args: &[&str]) -> (f64, f64, usize) {
    Bin::vsrun().plan(plan).arg("--synthetic").args(args).jsonl(out).ok();
    let (mut ev, mut ew, mut n, mut lost) = (0.0, 0.0, 0.0, 0);
    for r in common::records(out) {
        if r["status"] != "tracking" {
            lost += 1;
            continue;
        }
        if r["time_secs"].as_f64().unwrap() >= 10.0 {
            let f = |k: &str, i: usize| r["truth"][k][i].as_f64().unwrap();
            ev += f("e_v", 0).powi(2) + f("e_v", 1).powi(2);
            ew += f("e_omega", 0).powi(2) + f("e_omega", 1).powi(2) + f("e_omega", 2).powi(2);
            n += 1.0;
        }
    }
    if n == 0.0 {
        return (f64::INFINITY, f64::INFINITY, lost);
    }
    ((ev / n).sqrt(), (ew / n).sqrt().to_degrees(), lost)
}

#[test]
fn the_noise_case_tracks_with_the_filter_on_the_residual() {
    let dir = common::out_dir().join("noise");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = common::fit_plan();
    let j = |n: &str| dir.join(format!("{n}.jsonl"));
    let ideal = ["--features", "ideal", "--fps", "1000", "--gains", "paper60", "--noise", "1", "--filter", "10"];
    let (rv, rw, rl) = run(&plan, &j("residual"), &ideal);
    let (iv, iw, il) = run(&plan, &j("image"), &[&ideal[..], &["--filter-on", "image"]].concat());
    let (nv, nw, _) = run(&plan, &j("none"), &ideal[..8]);
    // R̄ fitted in H's Frobenius norm rather than in pixels: the small tag's tilt noise
    // returns (1.44° when it was the default).
    let (_, fw, _) = run(&plan, &j("frobenius"), &[&ideal[..], &["--normal-fit", "frobenius"]].concat());
    assert!(rw < 0.8 && fw > 1.5 * rw, "pixels {rw}°, Frobenius {fw}°");
    println!("ideal features, 1 kHz, 1 px noise, gains (60): residual filter {rv:.3} px {rw:.3}°; image filter {iv:.3} px {iw:.3}°; no filter {nv:.3} px {nw:.3}°");
    assert_eq!((rl, il), (0, 0));
    // The independent simulation: 1.48 px / 0.78° (residual), 20.8 px (image: the lag), 9.4 px (none).
    assert!(rv < 1.5 && rw < 0.8, "residual filter: {rv} px, {rw}°");
    assert!(iv > 15.0, "the image filter's lag trails the plan: {iv} px");
    // Without a filter the pixel noise reaches the decomposition whole: the rotation is
    // several times worse (and the translation worse too).
    assert!(nw > 3.0 * rw && nv > rv, "no filter: {nv} px {nw}°");
    // Images in the loop at 30 frames/s: the tag is never lost (≤ 7 px, ≤ 4°).
    let (mv, mw, ml) = run(&plan, &j("images"), &["--gains", "paper60", "--noise", "1", "--filter", "10"]);
    println!("images, 30 fps, 1 px noise, gains (60), residual filter: {mv:.3} px {mw:.3}°, {ml} frames lost");
    assert_eq!(ml, 0, "the tag was lost");
    assert!(mv <= 7.0 && mw <= 4.0, "{mv} px, {mw}°");
}

#[test]
fn ideal_features_run_at_any_rate_without_images() {
    let dir = common::out_dir().join("ideal");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = common::fit_plan();
    let rrd = dir.join("ideal.rrd");
    let out = dir.join("ideal.jsonl");
    Bin::vsrun()
        .plan(plan)
        .args(["--synthetic", "--features", "ideal", "--fps", "1000", "--duration", "2"])
        .jsonl(&out)
        .save(&rrd)
        .ok();
    let recs = common::records(&out);
    assert_eq!(recs.len(), 2001, "every millisecond a record");
    // The exact projections are the measurement: the corners are the true ones.
    let r = &recs[500];
    for i in 0..4 {
        for k in 0..2 {
            assert!(
                (r["corners"][i][k].as_f64().unwrap() - r["truth"]["corners"][i][k].as_f64().unwrap()).abs() < 1e-9,
                "{r}"
            );
        }
    }
    // The recording holds 100 frames a second and no image.
    let rows = common::rrd_rows(&rrd);
    let logged = rows("/signals/e_v/u", "Scalars:scalars");
    assert!((195..=205).contains(&logged), "{logged} frames logged");
    assert_eq!(rows("/world/camera/image", "EncodedImage:blob"), 0);
    // The 3D view opens on the camera (the origin) and the target (x_f*, 4 m away): both
    // well inside the eye's field, the eye looking at the segment's middle.
    let (eye, look, up) = common::rrd_eye(&rrd);
    let x_star: Vec<f64> = serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&plan).unwrap()).unwrap()
        ["reference"]["x_f_star"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let v = |a: [f64; 3]| nalgebra::Vector3::new(a[0], a[1], a[2]);
    let (eye, look, target) = (v(eye), v(look), v([x_star[0], x_star[1], x_star[2]]));
    assert!((look - target / 2.0).norm() < 1e-3, "looks at {look}");
    assert_eq!(up, [0.0, -1.0, 0.0], "RDF: up is −y");
    for (what, p) in [("camera", nalgebra::Vector3::zeros()), ("target", target)] {
        let angle = (p - eye).angle(&(look - eye)).to_degrees();
        assert!(angle < 30.0, "the {what} is {angle:.1}° off the eye's axis");
    }
    assert!((eye - look).norm() < 1.5 * target.norm(), "the eye is {} m away", (eye - look).norm());
    // Refused where it makes no sense.
    for args in [&["--features", "ideal", "--margin", "10"][..], &["--fps", "0"][..]] {
        Bin::vsrun().plan(plan).arg("--synthetic").args(args).exits(2);
    }
}

/// The observer whose model is the command (`--filter-on command`) does not delay the
/// start's transient: the residual Butterworth lets the −190 px initial error through
/// ~0.2 s late, the loop overshoots by over 100 px; the observer follows the commanded
/// motion and overshoots a seventh as far.
#[test]
fn the_command_observer_does_not_delay_the_start() {
    let dir = common::out_dir().join("observer");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = common::fit_plan();
    let overshoot = |on: &str| -> (f64, usize) {
        let out = dir.join(format!("{on}.jsonl"));
        Bin::vsrun()
            .plan(plan)
            .args([
                "--synthetic",
                "--duration",
                "3",
                "--gains",
                "paper60",
                "--noise",
                "1",
                "--filter",
                "10",
                "--filter-on",
                on,
            ])
            .jsonl(&out)
            .ok();
        let recs = common::records(&out);
        assert_eq!(recs.len(), 91, "3 s at 30 frames/s");
        let lost = recs.iter().filter(|r| r["status"] != "tracking").count();
        // The first 0.5 s close the initial error; after it, how far the truth swings past.
        let after = recs.iter().filter(|r| r["time_secs"].as_f64().unwrap() > 0.5);
        let worst = after
            .map(|r| r["truth"]["e_v"][0].as_f64().unwrap().hypot(r["truth"]["e_v"][1].as_f64().unwrap()))
            .fold(0.0, f64::max);
        (worst, lost)
    };
    let (residual, _) = overshoot("residual");
    let (command, lost) = overshoot("command");
    println!("after 0.5 s, worst true |e_v(u,v)|: residual filter {residual:.1} px, command observer {command:.1} px");
    assert_eq!(lost, 0);
    assert!(residual > 100.0 && command < 0.4 * residual, "residual {residual} px, command {command} px");
    // docs/experiments.md: the truth swings 20 px past zero instead of 138 px (seed 1, the
    // same every run: to 2 %).
    common::holds("overshoot after 0.5 s, residual filter, px", residual, "138", 0.02);
    common::holds("overshoot after 0.5 s, command observer, px", command, "20", 0.02);
}

/// One ideal-feature row of docs/experiments.md's table of the paper's experiments, run as
/// `scripts/experiments.sh` runs it (ẑ_1*(0) = 0, ŝ_1(0) = 0, the law uncorrected for the
/// hold, 1 kHz, noise seeds 1..N): per seed the truth and measured RMS over 10–20 s of
/// ‖e_v(u,v)‖ (px) and ‖e_ω‖ (°), the frames lost and the frames.
fn paper_row(plan: &Path, out: &Path, opts: &str, seeds: u64) -> Vec<([f64; 4], usize, usize)> {
    let rms = |xs: &[f64]| (xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64).sqrt();
    let mode = ["--features", "ideal", "--fps", "1000", "--image-fps", "0"];
    let paper = ["--z1-star0", "0", "--s1-hat0", "0,0,0", "--hold", "none"];
    (1..=seeds)
        .map(|seed| {
            Bin::vsrun()
                .plan(plan)
                .arg("--synthetic")
                .args(mode)
                .args(paper)
                .args(opts.split_whitespace())
                .args(["--seed", &seed.to_string()])
                .jsonl(out)
                .ok();
            let recs = common::records(out);
            let lost = recs.iter().filter(|r| r["status"] != "tracking").count();
            let w: Vec<&serde_json::Value> =
                recs.iter().filter(|r| r["status"] == "tracking" && r["time_secs"].as_f64().unwrap() >= 10.0).collect();
            assert!(w.len() > 9000, "{opts}, seed {seed}: {} tracked records over 10–20 s", w.len());
            let uv = |v: &serde_json::Value| v[0].as_f64().unwrap().hypot(v[1].as_f64().unwrap());
            let norm = |v: &serde_json::Value| (0..3).map(|i| v[i].as_f64().unwrap().powi(2)).sum::<f64>().sqrt();
            let cells = [
                rms(&w.iter().map(|r| uv(&r["truth"]["e_v"])).collect::<Vec<_>>()),
                rms(&w.iter().map(|r| norm(&r["truth"]["e_omega"])).collect::<Vec<_>>()).to_degrees(),
                rms(&w.iter().map(|r| uv(&r["e_v"])).collect::<Vec<_>>()),
                rms(&w.iter().map(|r| norm(&r["e_omega"])).collect::<Vec<_>>()).to_degrees(),
            ];
            (cells, lost, recs.len())
        })
        .collect()
}

/// docs/experiments.md's table of the paper's experiments, read from the file: every row with
/// ideal features on the one tag is run as its last column says and each cell held — the
/// median over the seeds and, in brackets, the worst (deterministic: to 1 % or the last
/// digit). README's 1.368 px, 0.527° is its noise row. (The board's rows need their own
/// plan, and each row with images at 30 fps takes minutes: `bash scripts/experiments.sh
/// --seeds 3` prints them; tests/closed_loop_images.rs holds the noise-free two.)
#[test]
fn the_papers_ideal_feature_rows_are_what_the_docs_say() {
    let dir = common::out_dir().join("paper-rows");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = common::fit_plan();
    let doc = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/experiments.md")).unwrap();
    let mut held = 0;
    for line in doc.lines().filter(|l| l.starts_with("| ") && l.contains(" | ideal, 1 kHz")) {
        let c: Vec<&str> = line.trim().trim_matches('|').split(" | ").map(str::trim).collect();
        assert_eq!(c.len(), 8, "a row of eight cells: {line}");
        if c[0].contains("board") {
            continue;
        }
        let seeds = if c[1].contains("3 seeds") { 3 } else { 1 };
        let runs = paper_row(plan, &dir.join(format!("row{held}.jsonl")), c[7].trim_matches('`'), seeds);
        for (k, cell) in c[2..6].iter().enumerate() {
            // "1.368 px (1.390)" or "0.527° (0.589)": the median, then the worst.
            let mut words = cell.split_whitespace();
            let median = words.next().unwrap().trim_end_matches('°');
            let mut xs: Vec<f64> = runs.iter().map(|r| r.0[k]).collect();
            xs.sort_by(f64::total_cmp);
            common::holds(&format!("{}, column {}: median", c[0], k + 3), xs[xs.len() / 2], median, 0.01);
            if let Some(worst) = cell.split_once('(').map(|(_, w)| w.trim_end_matches(')')) {
                common::holds(&format!("{}, column {}: worst", c[0], k + 3), xs[xs.len() - 1], worst, 0.01);
            }
        }
        let (lost, frames): (usize, usize) = runs.iter().fold((0, 0), |a, r| (a.0 + r.1, a.1 + r.2));
        assert_eq!(format!("{lost} / {frames}"), c[6], "{}: frames lost", c[0]);
        held += 1;
    }
    // The one tag's nine rows: noise-free, 1 px noise with each filter and none, the observer,
    // coarse R* with noise (two filters) and without, camera-in-hand.
    assert_eq!(held, 9, "ideal-feature rows found in docs/experiments.md");
}
