//! The synthetic loop for any plan: its truth comes from the plan's own desired poses, and
//! it starts where it is told (`--start-pose`, `--start-offset`).
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use common::Bin;
use vservo::core::geometry::so3;
use vservo::io::plan::Plan;
use vservo::sim::Scenario;

#[test]
fn the_plans_desired_poses_agree_with_the_papers_scenario() {
    let dir = common::out_dir().join("plan-truth");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = Plan::load(&common::fit_plan()).unwrap();
    let from_plan = plan.scenario(0.01).expect("the bundled plan knows x_f*");
    let paper = Scenario::paper();
    let (mut dx, mut dr, mut dv) = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..=40 {
        let t = k as f64 * 0.5;
        let (a, b) = (from_plan.desired_pose(t), paper.desired_pose(t));
        dx = dx.max((a.translation.vector - b.translation.vector).norm());
        dr = dr.max(so3::angle_between(&a.rotation.to_rotation_matrix(), &b.rotation.to_rotation_matrix()));
        // The truth of one pose against both: the same errors up to the plan's own error.
        let pose = b * nalgebra::Isometry3::new(
            nalgebra::Vector3::new(0.02, -0.01, 0.05),
            nalgebra::Vector3::new(0.0, 0.0, 0.1),
        );
        let (ta, tb) = (from_plan.tracking_truth(&pose, t).unwrap(), paper.tracking_truth(&pose, t).unwrap());
        dv = dv.max((ta.e_v.xy() - tb.e_v.xy()).norm());
    }
    println!(
        "plan-derived desired poses vs the paper's: ≤ {:.2} mm, ≤ {:.3}°; truth e_v(u,v) differs ≤ {dv:.3} px",
        dx * 1e3,
        dr.to_degrees()
    );
    // Within the plan's own error (its Θ_d samples are ~0.2° off the truth, up to ~2° at worst
    // before smoothing).
    assert!(dx < 0.02 && dr.to_degrees() < 1.0 && dv < 0.5, "{dx} m, {dr} rad, {dv} px");
}

#[test]
fn a_synthetic_loop_runs_on_a_plan_of_another_camera() {
    let dir = common::out_dir().join("plan-1280x720");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = dir.join("plan.json");
    Bin::vsbench().arg("plan").arg(&plan).args(["--size", "1280x720"]).ok();
    let jsonl = dir.join("run.jsonl");
    let o = Bin::vsrun()
        .plan(&plan)
        .args(["--synthetic", "--duration", "8", "--start-offset", "0,0,0.15,0.04,-0.03,0.1"])
        .jsonl(&jsonl)
        .ok();
    println!("{}", o.stderr.trim());
    let recs = common::records(&jsonl);
    assert_eq!(recs.len(), 241, "8 s at 30 frames/s");
    assert!(
        recs.iter().all(|r| r["status"] == "tracking"),
        "frames lost: {}",
        recs.iter().filter(|r| r["status"] != "tracking").count()
    );
    let first = &recs[0]["truth"]["e_v"];
    let last = &recs.last().unwrap()["truth"]["e_v"];
    let n = |v: &serde_json::Value| v[0].as_f64().unwrap().hypot(v[1].as_f64().unwrap());
    let w0 = &recs[0]["truth"]["e_omega"];
    assert!(n(first) > 5.0 && w0[2].as_f64().unwrap().abs() > 0.1, "the start is off the desired pose: {first} {w0}");
    assert!(n(last) < 1.0, "converged onto the plan's trajectory: {last}");
    // The start pose, as given, is where the first frame's truth is.
    let o = Bin::vsrun()
        .plan(&plan)
        .args(["--synthetic", "--duration", "0.1", "--start-pose", "0.05,3.0,0.1,0.1,0.05,4.2"])
        .jsonl("-")
        .ok();
    let r: serde_json::Value = serde_json::from_str(o.stdout.lines().next().unwrap()).unwrap();
    let x = &r["truth"]["x_f"];
    assert!((x[0].as_f64().unwrap() - 0.1).abs() < 1e-9 && (x[2].as_f64().unwrap() - 4.2).abs() < 1e-9, "{x}");
}

/// Numbers may be negative in every option, written the way a calibrated pose comes:
/// `--start-pose -0.1,…`, `--start-offset -0.01,…`, `--base-from-camera -1.2,…`,
/// `--z1-star0 -0.5` (clap took a leading '-' for a flag; only `--opt=value` worked).
#[test]
fn options_take_negative_numbers() {
    let plan = common::fit_plan();
    let runs: [&[&str]; 4] = [
        &["--start-pose", "-0.05,0.02,-0.1,-0.3,-0.1,3.7"],
        &["--start-offset", "-0.01,0,0,-0.02,0,0"],
        &["--command-frame", "base", "--base-from-camera", "-1.2,0.3,-0.2,-0.5,0.1,0.2"],
        &["--z1-star0", "-0.5"],
    ];
    for extra in runs {
        let o =
            Bin::vsrun().plan(plan).args(["--synthetic", "--features", "ideal", "--duration", "0.2"]).args(extra).ok();
        assert!(!o.stderr.contains("unexpected argument"), "{extra:?}: {}", o.stderr);
    }
    // vsplan's rotations too.
    let dir = common::out_dir().join("negative-r-star");
    Bin::vsplan()
        .arg("fit")
        .arg(common::short_desired(&dir, 8, true))
        .args(["--r-star-rotvec", "-3.0,0.1,-0.05", "-o"])
        .arg(dir.join("plan.json"))
        .ok();
}
