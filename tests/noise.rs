//! The paper's noise experiments (Section VIII): ideal features at 1 kHz and images at
//! 30 frames/s, 1 px of corner noise, the third-order 10 rad/s Butterworth, gains (60). Where
//! the filter acts decides it: on the image coordinates its lag trails the planned motion;
//! on the residual against the plan's desired corners it does not. Truth RMS over 10–20 s.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::path::Path;
use std::process::Command;

/// True RMS of ‖e_v(u,v)‖ (px) and ‖e_ω‖ (°) over 10–20 s, and the frames not tracked.
fn run(plan: &Path, out: &Path, args: &[&str]) -> (f64, f64, usize) {
    let o = Command::new(env!("CARGO_BIN_EXE_vsrun"))
        .arg("--plan")
        .arg(plan)
        .arg("--synthetic")
        .args(args)
        .arg("--jsonl")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "vsrun {args:?}: {}", String::from_utf8_lossy(&o.stderr));
    let (mut ev, mut ew, mut n, mut lost) = (0.0, 0.0, 0.0, 0);
    for line in std::fs::read_to_string(out).unwrap().lines() {
        let r: serde_json::Value = serde_json::from_str(line).unwrap();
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
    // returns (session 5's 1.44°).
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
    let o = Command::new(env!("CARGO_BIN_EXE_vsrun"))
        .arg("--plan")
        .arg(&plan)
        .args(["--synthetic", "--features", "ideal", "--fps", "1000", "--duration", "2"])
        .arg("--jsonl")
        .arg(&out)
        .arg("--save")
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let recs: Vec<serde_json::Value> =
        std::fs::read_to_string(&out).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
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
        let o = Command::new(env!("CARGO_BIN_EXE_vsrun"))
            .arg("--plan")
            .arg(&plan)
            .arg("--synthetic")
            .args(args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
    }
}

/// The observer whose model is the command (`--filter-on command`) does not delay the
/// start's transient: the residual Butterworth lets the −190 px initial error through
/// ~0.2 s late, the loop overshoots by over 100 px; the observer follows the commanded
/// motion and overshoots a third as far.
#[test]
fn the_command_observer_does_not_delay_the_start() {
    let dir = common::out_dir().join("observer");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = common::fit_plan();
    let overshoot = |on: &str| -> (f64, usize) {
        let out = dir.join(format!("{on}.jsonl"));
        let o = Command::new(env!("CARGO_BIN_EXE_vsrun"))
            .arg("--plan")
            .arg(&plan)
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
            .arg("--jsonl")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let recs: Vec<serde_json::Value> =
            std::fs::read_to_string(&out).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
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
    // (Part of what is left is the adaptive estimates' own transient from ẑ_1*(0) = 0.)
    assert!(residual > 100.0 && command < 0.4 * residual, "residual {residual} px, command {command} px");
}
