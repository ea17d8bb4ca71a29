//! Commands in the robot's frames (`--command-frame`): the synthetic plant driven by the
//! converted twist, moved through its own kinematics (the tool carrying the target or the
//! camera), follows the trajectory the paper's command gives.
//!
//! Body twists (tool) give the same trajectory to rounding. Twists in the camera's or base's
//! axes, held for a frame period, move the tool's origin on a straight line where the body
//! twist moves it on a helix: a real difference of the zero-order hold that shrinks with the
//! frame period (checked: 4× the rate, under a third of the difference).
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::path::Path;

use common::Bin;

const BASE_FROM_CAMERA: &str = "2.0,-0.3,0.4,1.0,0.5,0.8";
const TOOL_FROM_TARGET: &str = "0.1,2.5,-0.2,0.02,-0.05,0.15";
const TOOL_FROM_CAMERA: &str = "0,0,1.5,0.03,0,0.1";

/// The paper's gains and zero initial estimates: the bounds below are on the hold's effect
/// with the paper's (slower) loop.
fn run(plan: &Path, out: &Path, args: &[&str]) -> Vec<serde_json::Value> {
    let in_hand = args.contains(&"camera-in-hand");
    Bin::vsrun()
        .plan(plan)
        .args(["--synthetic", "--duration", "3", "--z1-star0", "0", "--s1-hat0", "0,0,0", "--gains"])
        .arg(if in_hand { "in-hand" } else { "paper59" })
        .jsonl(out)
        .args(args)
        .ok();
    let recs = common::records(out);
    assert!(recs.len() >= 91, "3 s at 30 frames/s or more: {} records", recs.len());
    recs
}

fn v3(x: &serde_json::Value) -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(x[0].as_f64().unwrap(), x[1].as_f64().unwrap(), x[2].as_f64().unwrap())
}

/// The largest distance between the true corners of two runs, frame by frame (px).
fn max_corner_gap(a: &[serde_json::Value], b: &[serde_json::Value]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| {
            let (p, q) = (x["truth"]["corners"].as_array().unwrap(), y["truth"]["corners"].as_array().unwrap());
            p.iter()
                .zip(q)
                .map(|(p, q)| {
                    (p[0].as_f64().unwrap() - q[0].as_f64().unwrap())
                        .hypot(p[1].as_f64().unwrap() - q[1].as_f64().unwrap())
                })
                .collect::<Vec<_>>()
        })
        .fold(0.0, f64::max)
}

#[test]
fn converted_commands_drive_the_plant_along_the_same_trajectory() {
    let dir = common::out_dir().join("robot-frames");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = common::fit_plan();
    let j = |n: &str| dir.join(format!("{n}.jsonl"));
    let paper = run(&plan, &j("paper"), &[]);
    assert!(paper.iter().all(|r| r.get("command_in").is_none()), "the paper's frame adds nothing");
    assert!(paper.iter().filter(|r| r["status"] == "tracking").count() > 85);

    // Fixed camera, the tool's body twist: the same trajectory.
    let tool = run(&plan, &j("tool"), &["--command-frame", "tool", "--tool-from-target", TOOL_FROM_TARGET]);
    let gap = max_corner_gap(&paper, &tool);
    println!("fixed camera, tool frame: largest true-corner gap {gap:.2e} px");
    // docs/experiments.md: the paper-frame run's trajectory to 1e-10 px (held within 2×).
    assert!(gap < 2e-10, "{gap}");
    let r = &tool[30];
    assert_eq!(r["command_in"]["frame"], "tool");
    assert_eq!(r["command_in"]["point"], "tool");
    assert!((v3(&r["command_in"]["v"]) - v3(&r["v"])).norm() > 0.01, "a different twist: {r}");

    // Base axes, uncorrected for the hold (--hold none): the same trajectory up to the hold
    // (a body twist and a twist in the base's axes, each kept over a frame, move the target
    // differently), which shrinks with the frame period.
    let base_args =
        ["--command-frame", "base", "--base-from-camera", BASE_FROM_CAMERA, "--tool-from-target", TOOL_FROM_TARGET];
    let none = |n: &str, a: &[&str]| run(&plan, &j(n), &[&["--hold", "none"], a].concat());
    let base = none("base", &base_args);
    assert_eq!(base[30]["command_in"]["frame"], "base");
    let gap30 = max_corner_gap(&none("paper-none", &[]), &base);
    let fast = |n: &str, a: &[&str]| none(n, &[&["--fps", "120"], a].concat());
    let gap120 = max_corner_gap(&fast("paper120", &[]), &fast("base120", &base_args));
    println!("fixed camera, base frame, --hold none: largest true-corner gap {gap30:.3} px at 30 fps, {gap120:.3} px at 120 fps");
    // docs/experiments.md: at most 3.2 px at 30 fps, 0.8 px at 120 fps (the same every run).
    common::holds("base frame, --hold none: largest gap at 30 fps, px", gap30, "3.2", 0.05);
    common::holds("base frame, --hold none: largest gap at 120 fps, px", gap120, "0.8", 0.05);
    assert!(gap120 < gap30 / 3.0, "the gap is the hold's: {gap30} → {gap120}");
    // Each corrected for its own hold (the default: body for the paper's frame, spatial for
    // the base's), both move the target as the continuous law asks: the gap all but closes.
    let corrected = max_corner_gap(&paper, &run(&plan, &j("base-held"), &base_args));
    println!("fixed camera, base frame, each command corrected for its hold: {corrected:.3} px at 30 fps");
    // (0.059 px, measured 2026-12-20; held within 2×.)
    assert!(corrected < gap30 / 10.0 && corrected < 0.12, "{corrected} against {gap30} uncorrected");

    // Camera-in-hand, the tool carrying the camera.
    let hpaper = run(&plan, &j("hpaper"), &["--config", "camera-in-hand"]);
    let htool = run(
        &plan,
        &j("htool"),
        &["--config", "camera-in-hand", "--command-frame", "tool", "--tool-from-camera", TOOL_FROM_CAMERA],
    );
    let gap = max_corner_gap(&hpaper, &htool);
    println!("camera in hand, tool frame: largest true-corner gap {gap:.2e} px");
    assert!(gap < 2e-10, "{gap}");
    assert_eq!(htool[30]["command_in"]["point"], "tool");
}

#[test]
fn frames_that_cannot_be_formed_are_refused() {
    let dir = common::out_dir().join("robot-frames-bad");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = dir.join("missing-plan.json");
    let matrix = dir.join("not-rigid.txt");
    std::fs::write(&matrix, "2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
    for (args, says) in [
        (&["--command-frame", "base"][..], "needs --base-from-camera"),
        (&["--command-frame", "tool"][..], "needs --tool-from-target"),
        (&["--config", "camera-in-hand", "--command-frame", "base"][..], "forward kinematics"),
        (
            &["--config", "camera-in-hand", "--tool-from-target", TOOL_FROM_TARGET][..],
            "--tool-from-target is for --config fixed-camera",
        ),
        (&["--tool-from-camera", TOOL_FROM_CAMERA][..], "hand–eye"),
        (&["--command-frame", "base", "--base-from-camera", "1,2,3"][..], "3 numbers"),
        (&["--command-frame", "base", "--base-from-camera", matrix.to_str().unwrap()][..], "not a rotation"),
    ] {
        let err = Bin::vsrun().plan(&plan).arg("--synthetic").args(args).exits(2).stderr;
        assert!(err.contains(says) && err.lines().count() == 1, "{args:?}: {err}");
    }
}
