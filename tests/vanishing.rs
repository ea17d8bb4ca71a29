//! Errors that used to vanish: each is now said, with its real reason, and
//! a spawned viewer listens on this machine only (item 5).
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use common::Bin;

#[test]
fn a_filter_cutoff_above_nyquist_is_said_once_and_the_run_goes_on() {
    let plan = common::fit_plan();
    let dir = common::out_dir().join("vanishing-filter");
    std::fs::create_dir_all(&dir).unwrap();
    let jsonl = dir.join("run.jsonl");
    let err = Bin::vsrun()
        .plan(plan)
        .args(["--synthetic", "--features", "ideal", "--fps", "30", "--duration", "2", "--filter", "1000"])
        .jsonl(&jsonl)
        .ok()
        .stderr;
    let warnings: Vec<&str> = err.lines().filter(|l| l.contains("--filter 1000")).collect();
    assert_eq!(warnings.len(), 1, "{err}");
    assert!(warnings[0].contains("Nyquist") && warnings[0].contains("unfiltered"), "{err}");
    let text = std::fs::read_to_string(&jsonl).unwrap();
    assert_eq!(text.lines().filter(|l| l.contains("\"warning\"")).count(), 1);
}

#[test]
fn a_camera_that_does_not_exist_says_so() {
    let err = Bin::vsrun().plan(common::fit_plan()).args(["--camera", "57"]).exits(2).stderr;
    assert!(err.contains("/dev/video57 does not exist"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn a_desired_image_gone_before_the_recording_is_reported() {
    let plan_path = common::fit_plan();
    let mut plan = vservo::io::plan::Plan::load(plan_path).unwrap();
    plan.samples.truncate(5);
    plan.samples[2].image = "no-such-image.png".into();
    let rrd = common::out_dir().join("vanishing-plan.rrd");
    let frames = vservo::run::desired::DesiredFrames::Folder {
        dir: common::dataset().join("desired"),
        timing: vservo::io::source::Timing::Fps(30.0),
    };
    let unread = vservo::viz::log_plan(&plan, &frames, &rrd).unwrap();
    assert_eq!(unread.len(), 1, "{unread:?}");
    assert!(unread[0].contains("no-such-image.png"), "{unread:?}");
}

#[test]
fn spawn_starts_a_viewer_bound_to_this_machine_only() {
    // A stand-in `rerun` first on PATH: it writes down how it was started.
    let dir = common::out_dir().join("vanishing-spawn");
    std::fs::create_dir_all(&dir).unwrap();
    let args = dir.join("args.txt");
    let fake = dir.join("rerun");
    std::fs::write(&fake, format!("#!/bin/sh\necho \"$@\" > {}\nsleep 1\n", args.display())).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!("{}:{}", dir.display(), std::env::var("PATH").unwrap());
    let o = Bin::vsrun()
        .plan(common::fit_plan())
        .args(["--synthetic", "--features", "ideal", "--duration", "0.2", "--spawn"])
        .env("PATH", path)
        .output();
    let started = std::fs::read_to_string(&args).unwrap_or_else(|e| panic!("{e}: {}", o.stderr));
    assert!(started.contains("--bind 127.0.0.1"), "{started}");
}
