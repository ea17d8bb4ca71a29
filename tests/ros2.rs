//! vsrun as a ROS 2 node against stock ROS 2: rclpy on Fast DDS (PyPI wheels,
//! scripts/setup.sh) publishes the bundled video's frames as sensor_msgs/Image and reads the
//! twists back (scripts/ros2/peer.py). Every DDS participant runs inside a private network
//! namespace (`unshare -n`, loopback only): DDS discovery multicasts on every interface.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

/// The first `n` frames of the bundled video as a gray YUV4MPEG2 file whose frame k says
/// `XTIME` = round(k·10⁹/30) ns: the times peer.py stamps it with (integer nanoseconds).
fn frames_y4m(n: usize) -> PathBuf {
    let dir = common::out_dir().join("ros2");
    std::fs::create_dir_all(&dir).unwrap();
    let raw = dir.join(format!("raw{n}.y4m"));
    let out = dir.join(format!("frames{n}.y4m"));
    if out.is_file() {
        return out;
    }
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(common::dataset().join("current.mp4"))
        .args(["-frames:v", &n.to_string(), "-pix_fmt", "gray", "-f", "yuv4mpegpipe", "-strict", "-1"])
        .arg(&raw)
        .output()
        .unwrap();
    assert!(o.status.success(), "ffmpeg: {}", String::from_utf8_lossy(&o.stderr));
    let data = std::fs::read(&raw).unwrap();
    let nl = data.iter().position(|&b| b == b'\n').unwrap();
    let header = String::from_utf8_lossy(&data[..nl]).to_string();
    let w: usize = header.split(' ').find_map(|f| f.strip_prefix('W')).unwrap().parse().unwrap();
    let h: usize = header.split(' ').find_map(|f| f.strip_prefix('H')).unwrap().parse().unwrap();
    let mut bytes = data[..=nl].to_vec();
    let mut i = nl + 1;
    let mut k = 0u64;
    while i < data.len() {
        let e = i + data[i..].iter().position(|&b| b == b'\n').unwrap();
        let ns = (k as f64 * 1e9 / 30.0).round() as u64;
        bytes.extend_from_slice(format!("FRAME XTIME={}.{:09}\n", ns / 1_000_000_000, ns % 1_000_000_000).as_bytes());
        bytes.extend_from_slice(&data[e + 1..e + 1 + w * h]);
        i = e + 1 + w * h;
        k += 1;
    }
    assert_eq!(k as usize, n);
    std::fs::write(&out, bytes).unwrap();
    out
}

fn python() -> String {
    std::env::var("VSERVO_ROS_PYTHON").expect(
        "VSERVO_ROS_PYTHON is unset: run the suite with scripts/test.sh, which installs rclpy (scripts/setup.sh)",
    )
}

/// What one run inside a namespace gave.
struct Run {
    peer: Value,
    records: Vec<Value>,
    stderr: String,
    vsrun_exit: i32,
}

/// vsrun with `vsrun_args` and peer.py with `peer_args` in one private network namespace;
/// vsrun is stopped by SIGTERM once the peer is done.
fn run_in_netns(name: &str, vsrun_args: &[&str], peer_args: &[&str]) -> Run {
    let dir = common::out_dir().join("ros2").join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let (jsonl, err, peer_out) = (dir.join("run.jsonl"), dir.join("vsrun.err"), dir.join("peer.json"));
    let q = common::sh_quote;
    let vsrun: Vec<String> = vsrun_args.iter().map(|s| q(s)).collect();
    let peer: Vec<String> = peer_args.iter().map(|s| q(s)).collect();
    let script = format!(
        "{vsrun_bin} --plan {plan} --jsonl {jsonl} --ros2-wait 30 {vsrun} 2> {err} & pid=$!\n\
         {py} {peer_py} --camera {plan} --out {peer_out} --stop-pid $pid {peer}; peer=$?\n\
         kill -TERM $pid 2>/dev/null; wait $pid; echo \"vsrun_exit=$?\"; exit $peer",
        vsrun_bin = q(env!("CARGO_BIN_EXE_vsrun")),
        plan = q(common::fit_plan().to_str().unwrap()),
        jsonl = q(jsonl.to_str().unwrap()),
        err = q(err.to_str().unwrap()),
        py = q(&python()),
        peer_py = q(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/ros2/peer.py").to_str().unwrap()),
        peer_out = q(peer_out.to_str().unwrap()),
        vsrun = vsrun.join(" "),
        peer = peer.join(" "),
    );
    let o = common::in_netns(&script).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    let stderr = std::fs::read_to_string(&err).unwrap_or_default();
    assert!(
        o.status.success(),
        "{name}: the peer failed ({:?}): {}\nvsrun: {stderr}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    let vsrun_exit =
        stdout.lines().find_map(|l| l.strip_prefix("vsrun_exit=")).and_then(|s| s.trim().parse().ok()).unwrap_or(-1);
    let peer: Value = serde_json::from_str(&std::fs::read_to_string(&peer_out).unwrap()).unwrap();
    let text = std::fs::read_to_string(&jsonl).unwrap();
    assert!(text.is_empty() || text.ends_with('\n'), "{name}: the JSON lines end mid-record");
    let records = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    Run { peer, records, stderr, vsrun_exit }
}

/// `vsrun --video -` on the same frames: its records.
fn pipe_records(y4m: &Path, extra: &[&str]) -> Vec<Value> {
    let jsonl = y4m.with_extension(format!("pipe{}.jsonl", extra.len()));
    let o = Command::new(env!("CARGO_BIN_EXE_vsrun"))
        .arg("--plan")
        .arg(common::fit_plan())
        .args(["--video", "-", "--jsonl"])
        .arg(&jsonl)
        .args(extra)
        .stdin(std::fs::File::open(y4m).unwrap())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read_to_string(&jsonl).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap();
    [a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap()]
}

/// The twists of a lockstep run equal the pipe's commands frame by frame; returns the largest
/// difference.
fn assert_twists_equal_pipe(run: &Run, pipe: &[Value], frame_id: &str) -> f64 {
    let twists = run.peer["twists"].as_array().unwrap();
    let n = pipe.len();
    assert_eq!(run.records.len(), n, "every frame processed: {}", run.stderr);
    // One twist a frame, then the zero at the end.
    assert_eq!(twists.len(), n + 1, "{}", run.stderr);
    let mut worst = 0.0f64;
    for (k, (t, p)) in twists.iter().zip(pipe).enumerate() {
        assert_eq!(t["frame_id"], frame_id);
        let r = &run.records[k];
        assert!((r["time_secs"].as_f64().unwrap() - p["time_secs"].as_f64().unwrap()).abs() < 1e-12, "frame {k}");
        let c = &p["command_in"];
        for (a, b) in vec3(&t["v"]).iter().zip(vec3(&c["v"])).chain(vec3(&t["omega"]).iter().zip(vec3(&c["omega"]))) {
            worst = worst.max((a - b).abs());
        }
        // Stamped when issued: the twist arrived within 0.1 s of its stamp.
        let age = t["received"].as_f64().unwrap() - t["stamp"].as_f64().unwrap();
        assert!((-0.01..0.1).contains(&age), "frame {k}: twist stamp {age} s from its arrival");
    }
    let last = twists.last().unwrap();
    assert_eq!(vec3(&last["v"]), [0.0; 3], "a zero twist at the end");
    assert!(worst <= 1e-9, "twists differ from the pipe's commands by {worst:e}");
    worst
}

#[test]
fn twists_over_ros2_equal_the_pipe_path_mono8_sensor_qos_and_rgb8_reliable() {
    let y4m = frames_y4m(90);
    let pipe = pipe_records(&y4m, &["--command-frame", "camera"]);
    assert_eq!(pipe.len(), 90);
    let y = y4m.to_str().unwrap();
    for (name, enc, qos) in [("mono8", "mono8", "sensor"), ("rgb8", "rgb8", "reliable")] {
        let run =
            run_in_netns(name, &["--ros2-image", "/camera/image_raw"], &["--y4m", y, "--encoding", enc, "--qos", qos]);
        assert_eq!(run.vsrun_exit, 0, "{name}: {}", run.stderr);
        let worst = assert_twists_equal_pipe(&run, &pipe, "camera_optical_frame");
        // The publisher on the graph: node vservo, reliable.
        let graph = run.peer["graph"].as_array().unwrap();
        assert!(
            graph.iter().any(|g| g["node"] == "vservo" && g["reliability"].as_str().unwrap().contains("RELIABLE")),
            "{name}: {graph:?}"
        );
        let lat: Vec<f64> = run.peer["latency_ms"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let mut s = lat.clone();
        s.sort_by(f64::total_cmp);
        println!(
            "ros2 {name}/{qos}: {} twists equal the pipe's (worst {worst:e}); image → twist p50 {:.2} ms, max {:.2} ms",
            lat.len(),
            s[s.len() / 2],
            s[s.len() - 1]
        );
        // The record topic carries the JSON lines as they are.
        let recs = run.peer["records"].as_array().unwrap();
        assert_eq!(recs.len(), 90);
        assert_eq!(recs[42]["frame"], run.records[42]["frame"]);
        assert_eq!(recs[42]["v"], run.records[42]["v"]);
        assert!(run.stderr.contains("interrupted by SIGTERM"), "{}", run.stderr);
    }
}

#[test]
fn services_pause_and_restart_the_controller() {
    let y4m = frames_y4m(90);
    let run = run_in_netns(
        "services",
        &["--ros2-image", "/camera/image_raw", "--command-frame", "camera"],
        &["--y4m", y4m.to_str().unwrap(), "--disable-at", "30", "--enable-at", "45", "--restart-at", "60"],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    let services = run.peer["services"].as_array().unwrap();
    assert_eq!(services.len(), 3, "{services:?}");
    assert!(services.iter().all(|s| s["success"] == true), "{services:?}");
    let recs = &run.records;
    assert_eq!(recs.len(), 90, "{}", run.stderr);
    let status = |k: usize| recs[k]["status"].as_str().unwrap().to_string();
    for k in 30..45 {
        assert_eq!(status(k), "paused", "frame {k}");
        assert_eq!(vec3(&recs[k]["v"]), [0.0; 3]);
        // Estimates held.
        assert_eq!(recs[k]["z1_star_hat"], recs[30]["z1_star_hat"]);
    }
    assert_eq!(status(29), "tracking");
    assert_eq!(status(45), "tracking");
    // The plan's clock waited while paused: frame 45 is one period after frame 29.
    let t = |k: usize| recs[k]["time_secs"].as_f64().unwrap();
    assert!((t(45) - t(29) - 1.0 / 30.0).abs() < 1e-6, "{} {}", t(29), t(45));
    // Restarted: the plan from t = 0 with the initial estimates.
    assert_eq!(t(60), 0.0);
    assert_eq!(recs[60]["z1_star_hat"], recs[0]["z1_star_hat"]);
    let twists = run.peer["twists"].as_array().unwrap();
    assert!(twists[30..45].iter().all(|t| vec3(&t["v"]) == [0.0; 3] && vec3(&t["omega"]) == [0.0; 3]));
    assert!(run.stderr.contains("15 paused") && run.stderr.contains("1 restarts"), "{}", run.stderr);
}

#[test]
fn a_camera_that_stalls_for_two_seconds_is_said_and_commands_go_to_zero() {
    let y4m = frames_y4m(60);
    let run = run_in_netns(
        "stall",
        &["--ros2-image", "/camera/image_raw"],
        &["--y4m", y4m.to_str().unwrap(), "--rate", "30", "--stall", "20:2"],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    // Said once when it starts and once when it ends, with its length. (The camera's end, when
    // the peer stops, may be taken for a second stall on a loaded machine: it is one.)
    assert_eq!(run.stderr.matches("frames again after a stall of").count(), 1, "{}", run.stderr);
    let after = run.stderr.split("frames again after a stall of ").nth(1).unwrap();
    let secs: f64 = after.split(' ').next().unwrap().parse().unwrap();
    assert!((1.5..3.0).contains(&secs), "stall of {secs} s reported for a 2 s pause");
    let stalled: Vec<&Value> = run.records.iter().filter(|r| r["stalled"] == true).collect();
    assert!(!stalled.is_empty() && stalled.len() <= 2, "{}", run.stderr);
    assert_eq!(run.stderr.matches("the camera stalled").count(), stalled.len(), "{}", run.stderr);
    // The first one after frame 20, with the zero command.
    assert_eq!(stalled[0]["frame"], 21);
    assert_eq!(vec3(&stalled[0]["v"]), [0.0; 3]);
    assert!(stalled[0]["reason"].as_str().unwrap().contains("stalled"));
    // The stall's zero twist reached the peer, and every twist was fresh.
    let twists = run.peer["twists"].as_array().unwrap();
    let gap = twists.windows(2).map(|w| w[1]["received"].as_f64().unwrap() - w[0]["received"].as_f64().unwrap());
    assert!(gap.fold(0.0, f64::max) > 1.5, "the stall shows in the twists' arrivals");
    for t in twists {
        let age = t["received"].as_f64().unwrap() - t["stamp"].as_f64().unwrap();
        assert!(age < 0.1, "a twist {age} s old on arrival");
    }
    // Frames after the stall tracked again.
    let last_frame = run.records.iter().rev().find(|r| r["stalled"] != true).unwrap();
    assert_eq!(last_frame["status"], "tracking", "{}", run.stderr);
}

#[test]
fn ros2_flags_that_cannot_work_are_bad_input() {
    let plan = common::fit_plan();
    let o = Command::new(env!("CARGO_BIN_EXE_vsrun"))
        .arg("--plan")
        .arg(plan)
        .args(["--ros2-image", "/camera/image_raw", "--command-frame", "paper"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no ROS frame"));
    let o = Command::new(env!("CARGO_BIN_EXE_vsrun"))
        .arg("--plan")
        .arg(plan)
        .args(["--ros2-image", "/camera/image_raw"])
        .env("ROS_DOMAIN_ID", "999")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("ROS_DOMAIN_ID=\"999\""));
    let o = Command::new(env!("CARGO_BIN_EXE_vsrun"))
        .arg("--plan")
        .arg(plan)
        .args(["--synthetic", "--ros2-frame-id", "x"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_second_dds_vendor_cyclonedds_reads_the_twists_of_a_synthetic_run() {
    let dir = common::out_dir().join("ros2").join("cyclone");
    std::fs::create_dir_all(&dir).unwrap();
    let (jsonl, got) = (dir.join("run.jsonl"), dir.join("cyclone.json"));
    let q = |p: &Path| common::sh_quote(p.to_str().unwrap());
    let script = format!(
        "{py} {listener} --seconds 8 --out {got} & l=$!\n\
         {vsrun} --plan {plan} --synthetic --duration 3 --ros2-twist /servo_node/delta_twist_cmds \
           --command-frame camera --ros2-wait 6 --jsonl {jsonl} || exit 91\n\
         wait $l",
        py = common::sh_quote(&python()),
        listener = q(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/ros2/cyclone_listener.py")),
        got = q(&got),
        vsrun = q(Path::new(env!("CARGO_BIN_EXE_vsrun"))),
        plan = q(common::fit_plan()),
        jsonl = q(&jsonl),
    );
    let o = common::in_netns(&script).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("no subscriber"), "CycloneDDS's reader was not matched: {stderr}");
    let twists: Value = serde_json::from_str(&std::fs::read_to_string(&got).unwrap()).unwrap();
    let twists = twists["twists"].as_array().unwrap();
    let records: Vec<Value> =
        std::fs::read_to_string(&jsonl).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(twists.len(), records.len() + 1, "one twist a frame and the final zero");
    for (t, r) in twists.iter().zip(&records) {
        assert_eq!(t["frame_id"], "camera_optical_frame");
        assert_eq!(vec3(&t["v"]), vec3(&r["command_in"]["v"]));
        assert_eq!(vec3(&t["omega"]), vec3(&r["command_in"]["omega"]));
    }
    assert_eq!(vec3(&twists.last().unwrap()["v"]), [0.0; 3]);
}

#[test]
fn a_camera_info_of_another_camera_or_an_unknown_encoding_ends_the_run_saying_why() {
    let y4m = frames_y4m(90);
    let y = y4m.to_str().unwrap();
    let run = run_in_netns(
        "other-camera",
        &["--ros2-image", "/camera/image_raw"],
        &["--y4m", y, "--frames", "3", "--focal-scale", "1.5"],
    );
    assert_eq!(run.vsrun_exit, 1, "{}", run.stderr);
    assert!(run.stderr.contains("/camera/camera_info") && run.stderr.contains("50 %"), "{}", run.stderr);
    let near = run_in_netns(
        "near-camera",
        &["--ros2-image", "/camera/image_raw"],
        &["--y4m", y, "--frames", "20", "--focal-scale", "1.03"],
    );
    assert_eq!(near.vsrun_exit, 0, "{}", near.stderr);
    assert_eq!(near.stderr.matches("3.0 % off").count(), 1, "said once: {}", near.stderr);
    let yuv = run_in_netns(
        "yuv422",
        &["--ros2-image", "/camera/image_raw"],
        &["--y4m", y, "--frames", "3", "--encoding", "yuv422"],
    );
    assert_eq!(yuv.vsrun_exit, 1, "{}", yuv.stderr);
    assert!(yuv.stderr.contains("\"yuv422\"") && yuv.stderr.contains("mono8"), "{}", yuv.stderr);
}
