//! A short loop of each MuJoCo configuration (scripts/robot/vsrobot.py: the arm taught by
//! showing through `vsplan record -`, the plan fitted, then driven by `vsrun --video -` in
//! lockstep through damped least squares on MuJoCo's Jacobian). Needs the virtual
//! environment scripts/setup.sh makes (`VSERVO_ROBOT_PYTHON`).
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::path::PathBuf;
use std::process::Command;

fn python() -> PathBuf {
    let p = std::env::var_os("VSERVO_ROBOT_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(std::env::var("HOME").unwrap()).join(".cache/vservo/robot-venv/bin/python"));
    assert!(p.is_file(), "{}: no MuJoCo environment; run scripts/setup.sh first", p.display());
    p
}

/// scripts/robot/vsrobot.py's figures for both configurations over 6 s, over ROS 2 (in a
/// private network namespace) or the pipe.
fn arm(ros2: bool) -> Vec<serde_json::Value> {
    let bin = common::bin_dir();
    let out = common::out_dir().join(if ros2 { "robot-ros2" } else { "robot" });
    let figures = out.join("figures.json");
    // Python runs the binaries (vsrobot.py --bin), not the test: a raw Command of it.
    let mut c = if ros2 {
        let mut c = common::in_netns("exec \"$@\"");
        c.arg("bash").arg(python());
        c
    } else {
        Command::new(python())
    };
    c.arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scripts/robot/vsrobot.py"))
        .arg("--bin")
        .arg(&bin)
        .arg("--out")
        .arg(&out)
        .args(["--scene", "both", "--seconds", "6", "--json"])
        .arg(&figures)
        .env("MUJOCO_GL", "egl");
    if ros2 {
        c.arg("--ros2");
    }
    let o = c.output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    println!("{text}");
    assert!(o.status.success(), "{text}\n{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(&figures).unwrap()).unwrap()
}

/// The pipe's figures, run once for both tests that read them.
fn arm_over_the_pipe() -> &'static [serde_json::Value] {
    static PIPE: std::sync::OnceLock<Vec<serde_json::Value>> = std::sync::OnceLock::new();
    PIPE.get_or_init(|| arm(false))
}

#[test]
fn both_configurations_converge_on_mujoco_through_the_pipe() {
    let results = arm_over_the_pipe();
    assert_eq!(results.len(), 2);
    for r in results {
        let scene = r["scene"].as_str().unwrap();
        let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
        assert_eq!(r["exit"], 0, "{scene}: {r}");
        assert_eq!(r["lost"], 0, "{scene}: {r}");
        assert_eq!(r["limits"], 0, "{scene}: {r}");
        // A real start error, removed: the truth over the second half (MuJoCo's pose of the tag
        // against the plan's desired signals) is small and a fraction of where it started.
        assert!(f("ev_start") > 10.0, "{scene}: {r}");
        assert!(f("ev_rms") < 2.0 && f("ev_rms") < f("ev_start") / 5.0, "{scene}: {r}");
        assert!(f("ew_rms") < 1.0 && f("ew_rms") < f("ew_start") / 3.0, "{scene}: {r}");
        // The camera model from MuJoCo's field of view agrees with the renderer.
        assert!(f("ref_offset_px") < 0.2, "{scene}: {r}");
        let rrd = r["rrd"].as_str().unwrap();
        let v = Command::new("rerun").args(["rrd", "verify", rrd]).output().unwrap();
        assert!(v.status.success(), "{scene}: rrd verify {rrd}: {}", String::from_utf8_lossy(&v.stderr));
    }
}

/// The same arm through ROS 2 (`vsrobot.py --ros2`: an rclpy node publishes Image +
/// CameraInfo, vsrun's node answers with TwistStamped and the arm moves by the twist as
/// received), in a private network namespace: the same truth as over the pipe, within 10 %.
#[test]
fn both_configurations_converge_on_mujoco_over_ros2_as_over_the_pipe() {
    let (pipe, ros) = (arm_over_the_pipe(), arm(true));
    assert_eq!(ros.len(), 2);
    for (p, r) in pipe.iter().zip(&ros) {
        let scene = r["scene"].as_str().unwrap();
        let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
        assert_eq!(r["exit"], 0, "{scene}: {r}");
        assert_eq!(r["lost"], 0, "{scene}: {r}");
        assert_eq!(r["limits"], 0, "{scene}: {r}");
        for k in ["ev_rms", "ew_rms"] {
            let (a, b) = (f(r, k), f(p, k));
            assert!((a - b).abs() <= 0.1 * b + 1e-3, "{scene} {k}: ROS 2 {a} against the pipe's {b}");
        }
        assert!(r["summary"].as_str().unwrap().contains("0 lost"), "{scene}: {r}");
    }
}
