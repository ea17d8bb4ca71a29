//! vsrun as a ROS 2 node against stock ROS 2: rclpy on Fast DDS (PyPI wheels,
//! scripts/setup.sh) publishes the bundled video's frames as sensor_msgs/Image and reads the
//! twists back (scripts/ros2/peer.py). Every DDS participant runs inside a private network
//! namespace (`unshare -n`, loopback only): DDS discovery multicasts on every interface.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

use common::Bin;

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
    run_lab(name, "", vsrun_args, peer_args, &[])
}

/// A peer script of scripts/ros2 with the robot venv's Python, as one shell word each.
fn side(script: &str, args: &[&str]) -> String {
    let q = common::sh_quote;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/ros2").join(script);
    let args: Vec<String> = args.iter().map(|s| q(s)).collect();
    format!("{} {} {}", q(&python()), q(path.to_str().unwrap()), args.join(" "))
}

/// The scratch folder of a lab run.
fn lab_dir(name: &str) -> PathBuf {
    let dir = common::out_dir().join("ros2").join(name);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A lab's `script` in a private network namespace: it must succeed (it exits with the
/// peer's code). The peer's JSON from `peer_out`, vsrun's standard error from `err` and its
/// exit code from the script's `vsrun_exit=` line (-1 without one).
fn run_script(name: &str, script: &str, err: &Path, peer_out: &Path) -> (Value, String, i32) {
    let o = common::in_netns(script).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    let stderr = std::fs::read_to_string(err).unwrap_or_default();
    assert!(
        o.status.success(),
        "{name}: the peer failed ({:?}): {}\nvsrun: {stderr}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    let vsrun_exit =
        stdout.lines().find_map(|l| l.strip_prefix("vsrun_exit=")).and_then(|s| s.trim().parse().ok()).unwrap_or(-1);
    let peer: Value = serde_json::from_str(&std::fs::read_to_string(peer_out).unwrap()).unwrap();
    (peer, stderr, vsrun_exit)
}

/// As [`run_in_netns`], with `env` before vsrun (e.g. `RMW_IMPLEMENTATION=…`) and `sides`
/// (shell commands of other peers) started in the background first and waited for at the end.
fn run_lab(name: &str, env: &str, vsrun_args: &[&str], peer_args: &[&str], sides: &[String]) -> Run {
    let dir = common::out_dir().join("ros2").join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let (jsonl, err, peer_out) = (dir.join("run.jsonl"), dir.join("vsrun.err"), dir.join("peer.json"));
    let q = common::sh_quote;
    let vsrun: Vec<String> = vsrun_args.iter().map(|s| q(s)).collect();
    let peer: Vec<String> = peer_args.iter().map(|s| q(s)).collect();
    let sides: String = sides.iter().map(|c| format!("{c} & sides=\"$sides $!\"\n")).collect();
    // A shell script, not a Bin: vsrun runs in the background beside the peers, in the namespace.
    let script = format!(
        "{sides}{env} {vsrun_bin} --plan {plan} --jsonl {jsonl} {wait} {vsrun} 2> {err} & pid=$!\n\
         {py} {peer_py} --camera {plan} --out {peer_out} --stop-pid $pid {peer}; peer=$?\n\
         kill -TERM $pid 2>/dev/null; wait $pid; echo \"vsrun_exit=$?\"; for s in $sides; do wait $s; done; exit $peer",
        vsrun_bin = q(common::VSRUN),
        plan = q(common::fit_plan().to_str().unwrap()),
        jsonl = q(jsonl.to_str().unwrap()),
        err = q(err.to_str().unwrap()),
        py = q(&python()),
        peer_py = q(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/ros2/peer.py").to_str().unwrap()),
        peer_out = q(peer_out.to_str().unwrap()),
        vsrun = vsrun.join(" "),
        peer = peer.join(" "),
        wait = if vsrun_args.contains(&"--ros2-wait") { "" } else { "--ros2-wait 30" },
    );
    let (peer, stderr, vsrun_exit) = run_script(name, &script, &err, &peer_out);
    let text = std::fs::read_to_string(&jsonl).unwrap();
    assert!(text.is_empty() || text.ends_with('\n'), "{name}: the JSON lines end mid-record");
    let records = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    Run { peer, records, stderr, vsrun_exit }
}

/// `vsrun --video -` on the same frames: its records.
fn pipe_records(y4m: &Path, extra: &[&str]) -> Vec<Value> {
    let jsonl = y4m.with_extension(format!("pipe{}.jsonl", extra.len()));
    Bin::vsrun()
        .plan(common::fit_plan())
        .args(["--video", "-"])
        .jsonl(&jsonl)
        .args(extra)
        .stdin(std::fs::File::open(y4m).unwrap())
        .ok();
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
    let o = Bin::vsrun().plan(plan).args(["--ros2-image", "/camera/image_raw", "--command-frame", "paper"]).output();
    assert_eq!(o.status.code(), Some(2));
    assert!(o.stderr.contains("no ROS frame"));
    let o = Bin::vsrun().plan(plan).args(["--ros2-image", "/camera/image_raw"]).env("ROS_DOMAIN_ID", "999").output();
    assert_eq!(o.status.code(), Some(2));
    assert!(o.stderr.contains("ROS_DOMAIN_ID=\"999\""));
    let o = Bin::vsrun().plan(plan).args(["--synthetic", "--ros2-frame-id", "x"]).output();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_second_dds_vendor_cyclonedds_reads_the_twists_of_a_synthetic_run() {
    let dir = common::out_dir().join("ros2").join("cyclone");
    std::fs::create_dir_all(&dir).unwrap();
    let (jsonl, got) = (dir.join("run.jsonl"), dir.join("cyclone.json"));
    let q = |p: &Path| common::sh_quote(p.to_str().unwrap());
    // A shell script, not a Bin: vsrun beside a DDS peer in the one network namespace.
    let script = format!(
        "{py} {listener} --seconds 8 --out {got} & l=$!\n\
         {vsrun} --plan {plan} --synthetic --duration 3 --ros2-twist /servo_node/delta_twist_cmds \
           --command-frame camera --ros2-wait 6 --jsonl {jsonl} || exit 91\n\
         wait $l",
        py = common::sh_quote(&python()),
        listener = q(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/ros2/cyclone_listener.py")),
        got = q(&got),
        vsrun = q(Path::new(common::VSRUN)),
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
fn a_camera_info_of_another_camera_ends_the_run_and_a_topic_of_nothing_readable_is_exit_1() {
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

// ---------------------------------------------------------------------------------------------
// As labs run ROS 2: MoveIt Servo's handshake and status, Humble's graph, the mount from TF, compressed
// images and messages that never end the run. The peers of the types no wheel here has
// (moveit_msgs, tf2_msgs, rmw_dds_common's Humble layout) are written with the cyclonedds
// binding from the messages' published definitions (scripts/ros2/fake_servo.py, tf_pub.py);
// the camera is rclpy on Fast DDS (peer.py).

fn json_of(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// The records held for MoveIt Servo's halt: (first, last) index, checked contiguous, zero,
/// with the estimates held.
fn held_for_servo(run: &Run, name: &str) -> (usize, usize) {
    let held: Vec<usize> = (0..run.records.len())
        .filter(|&k| run.records[k]["reason"].as_str().is_some_and(|r| r.starts_with("held: MoveIt Servo halted")))
        .collect();
    assert!(held.len() >= 2, "held frames {held:?}: {}", run.stderr);
    let (a, b) = (held[0], *held.last().unwrap());
    assert_eq!(b - a + 1, held.len(), "one halt, held throughout: {held:?}");
    for &k in &held {
        let r = &run.records[k];
        assert_eq!(r["status"], "paused");
        assert!(r["reason"].as_str().unwrap().contains(name), "{}", r["reason"]);
        assert_eq!(vec3(&r["v"]), [0.0; 3]);
        assert_eq!(r["z1_star_hat"], run.records[a]["z1_star_hat"], "estimates held");
    }
    assert!(b + 1 < run.records.len(), "the halt cleared and tracking resumed");
    assert_eq!(run.records[b + 1]["status"], "tracking", "{}", run.stderr);
    assert!(
        run.stderr.contains(&format!("{} held while MoveIt Servo halted", held.len())),
        "counted in the summary: {}",
        run.stderr
    );
    (a, b)
}

#[test]
fn moveit_servo_jazzy_is_switched_to_twist_paused_with_set_enabled_and_its_halt_holds_the_run() {
    let y4m = frames_y4m(120);
    let dir = lab_dir("servo-jazzy");
    let out = dir.join("servo.json");
    let servo = side(
        "fake_servo.py",
        &["--generation", "jazzy", "--seconds", "25", "--halt", "2", "--halt-from", "30", "--halt-for", "20"]
            .iter()
            .copied()
            .chain(["--disable-at", "75", "--enable-at", "76", "--out", out.to_str().unwrap()])
            .collect::<Vec<_>>(),
    );
    let run = run_lab(
        "servo-jazzy",
        "RMW_IMPLEMENTATION=rmw_cyclonedds_cpp",
        &["--ros2-image", "/camera/image_raw"],
        &["--y4m", y4m.to_str().unwrap()],
        &[servo],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    let servo = json_of(&out);
    let events = servo["events"].as_array().unwrap();
    let first_call = events.iter().find(|e| e["what"] != "status").unwrap();
    assert_eq!(first_call["what"], "switch_command_type", "{events:?}");
    assert_eq!((first_call["command_type"].as_i64(), first_call["success"].as_bool()), (Some(1), Some(true)));
    assert!(
        run.stderr.contains("MoveIt Servo /servo_node/switch_command_type: command type TWIST (answered success)"),
        "{}",
        run.stderr
    );
    assert!(servo["accepted"].as_array().unwrap().len() > 100, "Servo took the twists once switched");
    // Each change of code said once, with MoveIt's name.
    assert_eq!(run.stderr.matches("MoveIt Servo status HALT_FOR_SINGULARITY (2)").count(), 1, "{}", run.stderr);
    assert_eq!(run.stderr.matches("the halt cleared; tracking resumes").count(), 1, "{}", run.stderr);
    let (a, b) = held_for_servo(&run, "HALT_FOR_SINGULARITY");
    // The plan's clock waited: the frame after the halt is one period after the one before.
    let t = |k: usize| run.records[k]["time_secs"].as_f64().unwrap();
    assert!((t(b + 1) - t(a - 1) - 1.0 / 30.0).abs() < 1e-6, "{} {}", t(a - 1), t(b + 1));
    // set_enabled false paused Servo too, true resumed it (the calls came from this peer).
    let pauses: Vec<bool> =
        events.iter().filter(|e| e["what"] == "pause_servo").map(|e| e["data"].as_bool().unwrap()).collect();
    assert_eq!(pauses, vec![true, false], "{events:?}");
    assert!(events.iter().any(|e| e["what"] == "set_enabled false" && e["success"] == true), "{events:?}");
    assert!(run.stderr.contains("/servo_node/pause_servo: Servo paused"), "{}", run.stderr);
    println!(
        "servo jazzy: switched to TWIST, {} twists accepted, {} ignored before; halt held {} frames",
        servo["accepted"].as_array().unwrap().len(),
        servo["ignored"],
        b - a + 1
    );
}

#[test]
fn moveit_servo_humble_is_started_and_humbles_graph_reads_the_node_with_24_byte_gids() {
    let y4m = frames_y4m(90);
    let dir = lab_dir("servo-humble");
    let out = dir.join("servo.json");
    let servo = side(
        "fake_servo.py",
        &[
            "--generation",
            "humble",
            "--seconds",
            "25",
            "--halt",
            "4",
            "--halt-from",
            "25",
            "--halt-for",
            "15",
            "--discovery",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let run = run_lab(
        "servo-humble",
        "RMW_IMPLEMENTATION=rmw_cyclonedds_cpp",
        &["--ros2-image", "/camera/image_raw", "--ros2-distro", "humble"],
        &["--y4m", y4m.to_str().unwrap()],
        &[servo],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    assert!(run.stderr.contains("ROS 2 wire: humble (--ros2-distro)"), "{}", run.stderr);
    let servo = json_of(&out);
    let events = servo["events"].as_array().unwrap();
    assert_eq!(events.iter().find(|e| e["what"] != "status").unwrap()["what"], "start_servo", "{events:?}");
    assert!(run.stderr.contains("/servo_node/start_servo: started"), "{}", run.stderr);
    // Humble numbers its codes its own way: 4 is HALT_FOR_COLLISION there.
    assert_eq!(run.stderr.matches("MoveIt Servo status HALT_FOR_COLLISION (4)").count(), 1, "{}", run.stderr);
    held_for_servo(&run, "HALT_FOR_COLLISION");
    // Humble's graph: ros_discovery_info in Humble's layout names node vservo, its GIDs the DDS
    // GUIDs of its endpoints then 8 zero bytes; the twists' writer among them.
    let graph = servo["graph"].as_array().unwrap();
    // The newest sample (each change of the node's endpoints is a new one).
    let entry = graph
        .iter()
        .rev()
        .find(|g| g["nodes"].as_array().is_some_and(|n| n.iter().any(|n| n["name"] == "vservo")))
        .unwrap_or_else(|| panic!("no Humble-layout sample names vservo: {graph:?}"));
    let gid = entry["gid"].as_str().unwrap();
    assert_eq!(gid.len(), 48, "24 bytes");
    assert!(gid.ends_with(&"0".repeat(16)), "{gid}");
    let node = entry["nodes"].as_array().unwrap().iter().find(|n| n["name"] == "vservo").unwrap();
    assert_eq!(node["namespace"], "/");
    // Every writer GID of the node is the GUID of a writer DDS discovery announced (Cyclone's
    // DCPSPublication), then 8 zeros; the participant's GUID prefix in front.
    let pubs = servo["publications"].as_object().unwrap();
    let writers: Vec<&str> = node["writers"].as_array().unwrap().iter().map(|w| w.as_str().unwrap()).collect();
    assert!(writers.len() >= 3, "the twists, the records, the services' replies: {writers:?}");
    for w in &writers {
        assert_eq!(w.len(), 48, "{w}");
        assert!(w.ends_with(&"0".repeat(16)) && pubs.contains_key(&w[..32]), "{w} not a discovered writer: {pubs:?}");
        assert_eq!(&w[..24], &gid[..24], "the participant's GUID prefix");
    }
    println!("servo humble: started, halt held; Humble's graph: node /vservo with {} writers", writers.len());
}

#[test]
fn a_servo_that_is_not_there_is_said_after_the_wait_and_the_run_goes_on() {
    let y4m = frames_y4m(60);
    let run = run_in_netns(
        "servo-absent",
        &["--ros2-image", "/camera/image_raw", "--ros2-wait", "1"],
        &["--y4m", y4m.to_str().unwrap(), "--rate", "30", "--loops", "4"],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    assert!(
        run.stderr.contains("/servo_node/switch_command_type: no such service within 5.0 s (--ros2-wait)"),
        "{}",
        run.stderr
    );
    assert!(run.records.iter().filter(|r| r["status"] == "tracking").count() > 150, "{}", run.stderr);
}

/// The bundled camera fixed 1.2 m in front of the base, looking back at it (the paper's
/// fixed camera), as "rx,ry,rz,x,y,z".
const BASE_FROM_CAMERA: &str = "0.3,-2.1,0.2,1.2,0.05,0.5";

#[test]
fn the_mount_from_tf_static_gives_the_base_link_twists_the_flag_gives() {
    let y4m = frames_y4m(60);
    let pipe = pipe_records(&y4m, &["--command-frame", "base", "--base-from-camera", BASE_FROM_CAMERA]);
    let tf = side(
        "tf_pub.py",
        &["--static", &format!("base_link:camera_optical_frame:{BASE_FROM_CAMERA}"), "--seconds", "20"],
    );
    let run = run_lab(
        "tf-static",
        "",
        &["--ros2-image", "/camera/image_raw", "--command-frame", "base", "--ros2-servo", "none"],
        &["--y4m", y4m.to_str().unwrap()],
        &[tf],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    assert_eq!(
        run.stderr.matches("vsrun: mount from TF (from /tf_static): base_link ← camera_optical_frame").count(),
        1,
        "{}",
        run.stderr
    );
    assert!(
        !run.records.iter().any(|r| r["status"] == "paused"),
        "TF was there before the first frame: {}",
        run.stderr
    );
    let worst = assert_twists_equal_pipe(&run, &pipe, "base_link");
    println!("tf static: twists in base_link equal the pipe's with --base-from-camera (worst {worst:e})");
}

#[test]
fn a_mount_absent_from_tf_is_said_and_the_twists_stay_zero_until_it_comes() {
    let y4m = frames_y4m(90);
    let tf = side(
        "tf_pub.py",
        &[
            "--static",
            &format!("base_link:camera_optical_frame:{BASE_FROM_CAMERA}"),
            "--delay",
            "6.5",
            "--seconds",
            "20",
        ],
    );
    let run = run_lab(
        "tf-late",
        "",
        &["--ros2-image", "/camera/image_raw", "--command-frame", "base", "--ros2-wait", "1", "--ros2-servo", "none"],
        &["--y4m", y4m.to_str().unwrap(), "--rate", "30", "--loops", "3"],
        &[tf],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    let absent = "mount from TF: no transform base_link ← camera_optical_frame on /tf_static or /tf within 5.0 s";
    assert_eq!(run.stderr.matches(absent).count(), 1, "{}", run.stderr);
    assert_eq!(run.stderr.matches("vsrun: mount from TF (from /tf_static)").count(), 1, "{}", run.stderr);
    let held: Vec<&Value> = run
        .records
        .iter()
        .filter(|r| r["reason"].as_str().is_some_and(|s| s.starts_with("held: waiting for the transform")))
        .collect();
    assert!(held.len() > 100, "held until TF came: {}", held.len());
    assert!(held.iter().all(|r| vec3(&r["command_in"]["v"]) == [0.0; 3]));
    assert!(run.stderr.contains(&format!("{} held waiting for the mount from TF", held.len())), "{}", run.stderr);
    let after = run.records.iter().skip_while(|r| r["status"] == "paused").collect::<Vec<_>>();
    assert!(after.len() > 30 && after.iter().filter(|r| r["status"] == "tracking").count() > 30, "{}", run.stderr);
    assert_eq!(after[0]["command_in"]["frame"], "base");
}

#[test]
fn a_camera_in_hand_follows_the_tool_frame_from_tf_as_the_arm_moves() {
    use nalgebra::{Isometry3, Rotation3, Vector3};
    let y4m = frames_y4m(90);
    let (tc, pa, pb) = ("0,0,1.5708,0,0.05,0.1", "0.2,-0.3,0.1,0.4,0.1,0.6", "-0.4,0.5,0.9,0.5,0.0,0.5");
    let tf = side(
        "tf_pub.py",
        &[
            "--static",
            &format!("tool0:camera_optical_frame:{tc}"),
            "--moving",
            &format!("base_link:tool0:{pa}:{pb}:4.0"),
            "--seconds",
            "20",
        ],
    );
    let run = run_lab(
        "tf-in-hand",
        "",
        &[
            "--ros2-image",
            "/camera/image_raw",
            "--config",
            "camera-in-hand",
            "--command-frame",
            "base",
            "--ros2-servo",
            "none",
        ],
        &["--y4m", y4m.to_str().unwrap(), "--rate", "30", "--loops", "3"],
        &[tf],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    assert!(run.stderr.contains("mount from TF (from /tf, followed as the robot moves)"), "{}", run.stderr);
    let iso = |s: &str| vservo::core::robot::parse_transform(s).unwrap();
    let tool_cam = iso(tc);
    let expect = |base_tool: &Isometry3<f64>, r: &Value| {
        let m = vservo::core::robot::Mounting {
            base_from_camera: Some(base_tool * tool_cam),
            tool_from_camera: Some(tool_cam),
            ..Default::default()
        };
        let (v, w) = (Vector3::from(vec3(&r["v"])), Vector3::from(vec3(&r["omega"])));
        vservo::core::robot::to_frame(
            vservo::core::control::Configuration::CameraInHand,
            vservo::core::robot::CommandFrame::Base,
            &m,
            &v,
            &w,
            &Rotation3::identity(),
        )
    };
    let (a, b) = (iso(pa), iso(pb));
    let mut seen = Vec::new();
    for r in run.records.iter().filter(|r| r["status"] == "tracking") {
        let got = (Vector3::from(vec3(&r["command_in"]["v"])), Vector3::from(vec3(&r["command_in"]["omega"])));
        let close = |t: vservo::core::robot::RobotTwist| (t.v - got.0).norm() + (t.omega - got.1).norm() < 1e-9;
        match (close(expect(&a, r)), close(expect(&b, r))) {
            (true, false) => seen.push('A'),
            (false, true) => seen.push('B'),
            other => panic!("frame {}: command_in {got:?} is neither pose's ({other:?})", r["frame"]),
        }
    }
    let text: String = seen.iter().collect();
    assert!(text.contains('A') && text.contains('B') && !text.contains("BA"), "the tool's poses in turn: {text}");
    println!(
        "tf in hand: {} frames under the first pose, {} under the second",
        text.matches('A').count(),
        text.matches('B').count()
    );
}

#[test]
fn compressed_images_jpeg_and_png_give_the_twists_a_folder_of_those_files_gives() {
    for (fmt, ext) in [("jpeg", "jpg"), ("png", "png")] {
        let dir = lab_dir(&format!("compressed-{fmt}"));
        let files = dir.join("files");
        let _ = std::fs::remove_dir_all(&files);
        std::fs::create_dir_all(&files).unwrap();
        let o = Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-i"])
            .arg(common::dataset().join("current.mp4"))
            .args(["-frames:v", "60", "-q:v", "3"])
            .arg(files.join(format!("f%03d.{ext}")))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        // The times peer.py stamps (integer nanoseconds of k/30 s), for the folder run.
        let names: Vec<String> = {
            let mut v: Vec<String> =
                std::fs::read_dir(&files).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
            v.sort();
            v
        };
        let ts: String = names
            .iter()
            .enumerate()
            .map(|(k, n)| {
                let ns = (k as f64 * 1e9 / 30.0).round() as u64;
                format!("{n} {}.{:09}\n", ns / 1_000_000_000, ns % 1_000_000_000)
            })
            .collect();
        let ts_path = dir.join("timestamps.txt");
        std::fs::write(&ts_path, ts).unwrap();
        let jsonl = dir.join("folder.jsonl");
        Bin::vsrun()
            .plan(common::fit_plan())
            .arg("--images")
            .arg(&files)
            .arg("--timestamps")
            .arg(&ts_path)
            .args(["--command-frame", "camera"])
            .jsonl(&jsonl)
            .ok();
        let folder: Vec<Value> =
            std::fs::read_to_string(&jsonl).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        let y4m = frames_y4m(60);
        let run = run_in_netns(
            &format!("compressed-{fmt}-ros"),
            &["--ros2-image", "/camera/image_raw/compressed", "--ros2-servo", "none"],
            &["--y4m", y4m.to_str().unwrap(), "--compressed", files.to_str().unwrap(), "--format", fmt],
        );
        assert_eq!(run.vsrun_exit, 0, "{fmt}: {}", run.stderr);
        assert!(run.stderr.contains("(sensor_msgs/msg/CompressedImage)"), "{}", run.stderr);
        let worst = assert_twists_equal_pipe(&run, &folder, "camera_optical_frame");
        let lat: Vec<f64> = run.peer["latency_ms"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let mut s = lat.clone();
        s.sort_by(f64::total_cmp);
        println!(
            "ros2 compressed {fmt}: {} twists equal the folder's (worst {worst:e}); image → twist p50 {:.2} ms",
            lat.len(),
            s[s.len() / 2]
        );
    }
}

#[test]
fn bad_images_between_good_frames_are_lost_frames_said_once_per_kind_and_the_run_goes_on() {
    let y4m = frames_y4m(90);
    let kinds =
        ["32FC1@10", "yuv422_yuy2@20", "short_step@30", "short_data@40", "zero_height@50", "huge@60", "32FC1@70"];
    let mut peer = vec!["--y4m", y4m.to_str().unwrap()];
    for k in &kinds {
        peer.extend(["--bad", k]);
    }
    let run = run_in_netns("bad-between", &["--ros2-image", "/camera/image_raw", "--ros2-servo", "none"], &peer);
    assert_eq!(run.vsrun_exit, 0, "the node stays: {}", run.stderr);
    assert_eq!(run.records.len(), 90, "{}", run.stderr);
    for k in [10, 20, 30, 40, 50, 60, 70] {
        assert_eq!(run.records[k]["unreadable"], true, "frame {k}");
        assert_eq!(run.records[k + 1]["status"], "tracking", "frame {}", k + 1);
    }
    assert_eq!(run.stderr.matches("the first unreadable image of its kind").count(), 6, "{}", run.stderr);
    for said in ["\"32FC1\"", "\"yuv422_yuy2\"", "shorter than a row", "claims 60000×60000 px", "512×0 px"] {
        assert!(run.stderr.contains(said), "{said}: {}", run.stderr);
    }
    assert!(run.stderr.contains("7 unreadable images (lost frames): "), "{}", run.stderr);
    assert!(run.stderr.contains("2 × encoding \"32FC1\""), "{}", run.stderr);
    assert!(run.stderr.contains("interrupted by SIGTERM"), "{}", run.stderr);

    // A topic with nothing readable for --stall-timeout: said with its encoding, then the
    // readable images that follow are tracked.
    let run = run_in_netns(
        "bad-topic",
        &["--ros2-image", "/camera/image_raw", "--stall-timeout", "1", "--ros2-servo", "none"],
        &["--y4m", y4m.to_str().unwrap(), "--rate", "30", "--bad", "32FC1@0-59"],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    assert_eq!(run.stderr.matches("was unreadable (encoding \"32FC1\"").count(), 1, "{}", run.stderr);
    assert!(run.stderr.contains("every image for 1.0 s (--stall-timeout)"), "{}", run.stderr);
    assert!(run.stderr.contains("readable images again"), "{}", run.stderr);
    let unreadable = run.records.iter().filter(|r| r["unreadable"] == true).count();
    assert!((20..=45).contains(&unreadable), "lost frames until the stall timeout, then held back: {unreadable}");
    assert!(run.records.iter().filter(|r| r["status"] == "tracking").count() > 15, "{}", run.stderr);
    assert!(run.peer["twists"].as_array().unwrap().iter().take(5).all(|t| vec3(&t["v"]) == [0.0; 3]));
}

#[test]
fn a_servo_that_comes_late_ignores_the_twists_until_vservo_switches_it_to_twist() {
    let y4m = frames_y4m(90);
    let dir = lab_dir("servo-late");
    let out = dir.join("servo.json");
    let servo = side("fake_servo.py", &["--generation", "jazzy", "--seconds", "12", "--out", out.to_str().unwrap()]);
    let run = run_lab(
        "servo-late",
        "RMW_IMPLEMENTATION=rmw_cyclonedds_cpp",
        &["--ros2-twist", "/servo_node/delta_twist_cmds", "--ros2-image", "/camera/image_raw"],
        &["--y4m", y4m.to_str().unwrap(), "--rate", "30", "--loops", "3"],
        &[format!("sleep 3; {servo}")],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    let servo = json_of(&out);
    let switched = servo["events"].as_array().unwrap().iter().find(|e| e["what"] == "switch_command_type").cloned();
    assert_eq!(switched.as_ref().and_then(|e| e["success"].as_bool()), Some(true), "{servo}");
    assert!(run.stderr.contains("command type TWIST (answered success)"), "{}", run.stderr);
    let (ignored, accepted) = (servo["ignored"].as_u64().unwrap(), servo["accepted"].as_array().unwrap().len());
    assert!(accepted > 60, "accepted once switched: {accepted}");
    println!("servo late: {ignored} twists ignored before the switch, {accepted} accepted after");
    // Without the handshake (--ros2-servo none) this Servo, as Jazzy's, takes none of them.
    let out = dir.join("servo-none.json");
    let servo = side("fake_servo.py", &["--generation", "jazzy", "--seconds", "8", "--out", out.to_str().unwrap()]);
    let run = run_lab(
        "servo-none",
        "RMW_IMPLEMENTATION=rmw_cyclonedds_cpp",
        &["--ros2-image", "/camera/image_raw", "--ros2-servo", "none"],
        &["--y4m", y4m.to_str().unwrap(), "--rate", "30"],
        &[servo],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    let servo = json_of(&out);
    assert!(servo["ignored"].as_u64().unwrap() > 60 && servo["accepted"].as_array().unwrap().is_empty(), "{servo}");
    assert!(!run.stderr.contains("MoveIt Servo"), "{}", run.stderr);
}

#[test]
fn moveit_servo_humble_on_rclpy_fast_dds_is_started_and_its_halt_held() {
    // 3 s at 50 Hz: the halt comes after the status reader is matched (rclpy_servo.py halts
    // no sooner than 1.5 s after the start) and clears before the end.
    let y4m = frames_y4m(150);
    let dir = lab_dir("servo-humble-rclpy");
    let out = dir.join("servo.json");
    let servo = side(
        "rclpy_servo.py",
        &["--seconds", "25", "--halt", "4", "--halt-from", "25", "--halt-for", "15", "--out", out.to_str().unwrap()],
    );
    let run = run_lab(
        "servo-humble-rclpy",
        "",
        &["--ros2-image", "/camera/image_raw", "--ros2-distro", "humble"],
        &["--y4m", y4m.to_str().unwrap(), "--rate", "50"],
        // Fast DDS sends a fixed-size type (std_msgs/Int8) to a reader on the same host through
        // data sharing unless told not to, and RustDDS does not read shared memory: the
        // status never came without this profile (docs/ros2.md).
        &[format!(
            "FASTDDS_DEFAULT_PROFILES_FILE={} {servo}",
            common::sh_quote(
                Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("scripts/ros2/fastdds_no_data_sharing.xml")
                    .to_str()
                    .unwrap()
            )
        )],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    let servo = json_of(&out);
    let events = servo["events"].as_array().unwrap();
    assert_eq!(events.iter().find(|e| e["what"] != "status").unwrap()["what"], "start_servo", "{events:?}");
    assert!(run.stderr.contains("/servo_node/start_servo: started (\"start_servo\")"), "{}", run.stderr);
    assert!(run.stderr.contains("MoveIt Servo status HALT_FOR_COLLISION (4)"), "{}", run.stderr);
    held_for_servo(&run, "HALT_FOR_COLLISION");
    assert!(servo["accepted"].as_u64().unwrap() > 60, "{servo}");
}

/// vsrun on `--ros2-detections /apriltag/detections` against `detections_pub.py` (apriltag_ros's
/// messages on Cyclone DDS, corners projected from the bundled video's true poses) in one
/// private network namespace; vsrun is stopped by SIGTERM once the peer is done.
fn run_detections(name: &str, vsrun_args: &[&str], peer_args: &[&str]) -> Run {
    let dir = lab_dir(name);
    let (jsonl, err, peer_out) = (dir.join("run.jsonl"), dir.join("vsrun.err"), dir.join("peer.json"));
    let q = common::sh_quote;
    let plan = common::fit_plan().to_str().unwrap();
    let truth = common::dataset().join("current_truth.jsonl");
    let vsrun: Vec<String> = vsrun_args.iter().map(|s| q(s)).collect();
    let mut peer = vec!["--plan", plan, "--truth", truth.to_str().unwrap(), "--out", peer_out.to_str().unwrap()];
    peer.extend(peer_args);
    // A shell script, not a Bin: vsrun beside a DDS peer in the one network namespace.
    let script = format!(
        "{vsrun_bin} --plan {plan} --jsonl {jsonl} --ros2-detections /apriltag/detections --ros2-servo none \
         --ros2-wait 30 {vsrun} 2> {err} & pid=$!\n\
         {peer} --stop-pid $pid; peer=$?\n\
         kill -TERM $pid 2>/dev/null; wait $pid; echo \"vsrun_exit=$?\"; exit $peer",
        vsrun_bin = q(common::VSRUN),
        plan = q(plan),
        jsonl = q(jsonl.to_str().unwrap()),
        err = q(err.to_str().unwrap()),
        vsrun = vsrun.join(" "),
        peer = side("detections_pub.py", &peer),
    );
    let (peer, stderr, vsrun_exit) = run_script(name, &script, &err, &peer_out);
    let records = common::records(&jsonl);
    Run { peer, records, stderr, vsrun_exit }
}

fn points(v: &Value) -> Vec<[f64; 2]> {
    v.as_array().unwrap().iter().map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()]).collect()
}

/// apriltag_msgs/AprilTagDetectionArray (christianrauch/apriltag_msgs) as apriltag_ros publishes
/// it: the peer's corners are in libapriltag's order and pixel convention (p[0] at the tag's
/// (−1, 1), half-integer pixel centres), beside a tag of another id and one of another family.
/// vservo's records must hold the plan's tag's corners as s_1..s_4 exactly (the peer's own
/// projection of s_1..s_4, 1e-9 px), within a few tenths of a pixel of what vservo's own
/// detector finds in the video frames of those poses (a half pixel off, or another order, is
/// far outside), and the controller's e_v, e_ω and command equal the library's runner fed those
/// corners in-process.
#[test]
fn apriltag_ros_detections_drive_the_controller_with_their_corners_as_s1_to_s4() {
    use vservo::core::control::Configuration;
    use vservo::io::plan::Plan;
    use vservo::run::{settings::RunSettings, step::Runner};
    use vservo::vision::tag::{Detection, TagCorners};

    let n = 60;
    let run = run_detections("detections", &[], &["--frames", &n.to_string()]);
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    assert_eq!(run.peer["matched"], true);
    let published = run.peer["published"].as_array().unwrap();
    let frames: Vec<&Value> = run.records.iter().filter(|r| r["stalled"] != true).collect();
    assert_eq!(frames.len(), n, "every message a frame: {}", run.stderr);
    assert!(run.stderr.contains(&format!("{n} detection messages, 0 without tag36h11 id 0")), "{}", run.stderr);

    let own = pipe_records(&frames_y4m(n), &[]);
    let plan = Plan::load(common::fit_plan()).unwrap();
    // vsrun's defaults for the plan, the twists in the camera's axes as with ROS 2.
    let mut settings = RunSettings::for_plan(&plan, Configuration::FixedCamera);
    settings.command_frame = vservo::core::robot::CommandFrame::Camera;
    let mut runner = Runner::new(plan.clone(), settings);
    let (mut exact, mut to_own, mut law) = (0.0f64, 0.0f64, 0.0f64);
    let twists = run.peer["twists"].as_array().unwrap();
    for (k, r) in frames.iter().enumerate() {
        assert_eq!(r["frame"], k as u64);
        assert_eq!(r["status"], "tracking", "frame {k}: {r}");
        assert_eq!(r["corners_from"][0]["id"], plan.tag.id);
        // The frame's time is its stamp, from the first's.
        let t = r["time_secs"].as_f64().unwrap();
        let stamp = (published[k]["stamp_ns"].as_i64().unwrap() - published[0]["stamp_ns"].as_i64().unwrap()) as f64;
        assert!((t - stamp / 1e9).abs() < 1e-12, "frame {k}: t {t}");
        let got = points(&r["corners"]);
        let s = points(&published[k]["s"]);
        let seen = points(&own[k]["corners"]);
        for i in 0..4 {
            exact = exact.max((got[i][0] - s[i][0]).abs().max((got[i][1] - s[i][1]).abs()));
            to_own = to_own.max(((got[i][0] - seen[i][0]).powi(2) + (got[i][1] - seen[i][1]).powi(2)).sqrt());
        }
        let corners = [0, 1, 2, 3].map(|i| nalgebra::Point2::new(s[i][0], s[i][1]));
        let (mine, _) = runner.step(k as u64, t, &Detection::Found(TagCorners::new(plan.tag.id, corners)));
        let twist = mine.command_in.unwrap();
        for (field, ours) in [
            ("e_v", mine.e_v.unwrap()),
            ("e_omega", mine.e_omega.unwrap()),
            ("v", mine.v),
            ("omega", mine.omega),
            ("command_in.v", twist.v),
            ("command_in.omega", twist.omega),
        ] {
            let theirs = match field.strip_prefix("command_in.") {
                Some(f) => vec3(&r["command_in"][f]),
                None => vec3(&r[field]),
            };
            for j in 0..3 {
                law = law.max((theirs[j] - ours[j]).abs());
            }
        }
        // The twist of the frame is its record's command_in.
        let c = &r["command_in"];
        for (a, b) in vec3(&twists[k]["v"])
            .iter()
            .zip(vec3(&c["v"]))
            .chain(vec3(&twists[k]["omega"]).iter().zip(vec3(&c["omega"])))
        {
            assert!((a - b).abs() < 1e-12, "frame {k}: twist {a} against command_in {b}");
        }
    }
    assert!(exact < 1e-9, "corners against the peer's s_1..s_4: {exact:e} px");
    assert!(to_own < 0.35, "corners against vservo's own detection of the video: {to_own} px");
    assert!(law < 1e-9, "e_v, e_ω, v, ω and the twist against the runner on the same corners: {law:e}");
    println!("detections: corners exact to {exact:e} px, {to_own:.3} px from vservo's own detection, law {law:e}");
}

/// Messages without the plan's tag (another id, another family) are lost frames with the
/// zero command, counted, and a run of them past --stall-timeout said once; a NaN corner of
/// the plan's tag is an unreadable frame, said once for its kind and counted, the frames
/// around it tracked.
#[test]
fn detections_without_the_plans_tag_are_lost_frames_and_a_nan_corner_is_said_once() {
    let run = run_detections(
        "detections-others",
        &["--stall-timeout", "1"],
        &["--others-only", "--frames", "75", "--rate", "30"],
    );
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    let frames: Vec<&Value> = run.records.iter().filter(|r| r["stalled"] != true).collect();
    assert!(frames.len() >= 60, "{} frames: {}", frames.len(), run.stderr);
    for r in &frames {
        assert_eq!(r["status"], "lost", "{r}");
        assert_eq!(r["reason"], "tag not found (2 other tags)", "{r}");
        assert!(r["corners"].is_null());
    }
    assert!(run.peer["twists"]
        .as_array()
        .unwrap()
        .iter()
        .all(|t| vec3(&t["v"]) == [0.0; 3] && vec3(&t["omega"]) == [0.0; 3]));
    let said = "no detection of tag36h11 id 0 for 1.0 s (--stall-timeout); the detector sees tag36h11 id 1, tagStandard41h12 id 0";
    assert_eq!(run.stderr.matches(said).count(), 1, "{}", run.stderr);
    let m = frames.len();
    assert!(
        run.stderr.contains(&format!(
            "{m} detection messages, {m} without tag36h11 id 0 (lost frames; seen instead: {m} × tag36h11 id 1, {m} × tagStandard41h12 id 0)"
        )),
        "{}",
        run.stderr
    );

    let run = run_detections("detections-nan", &[], &["--frames", "45", "--nan", "10", "--nan", "20", "--nan", "30"]);
    assert_eq!(run.vsrun_exit, 0, "{}", run.stderr);
    let frames: Vec<&Value> = run.records.iter().filter(|r| r["stalled"] != true).collect();
    assert_eq!(frames.len(), 45, "{}", run.stderr);
    for k in [10, 20, 30] {
        assert_eq!(frames[k]["unreadable"], true, "frame {k}: {}", frames[k]);
        assert!(frames[k]["reason"].as_str().unwrap().contains("corner p[2] is (NaN"), "{}", frames[k]);
        assert_eq!(frames[k + 1]["status"], "tracking", "frame {}", k + 1);
    }
    assert_eq!(frames.iter().filter(|r| r["status"] == "tracking").count(), 42);
    assert_eq!(
        run.stderr.matches("the first unusable detection of its kind (non-finite corner)").count(),
        1,
        "{}",
        run.stderr
    );
    assert!(
        run.stderr.contains(
            "45 detection messages, 0 without tag36h11 id 0, 3 unusable (lost frames): 3 × non-finite corner"
        ),
        "{}",
        run.stderr
    );

    // Flags that cannot work: another source beside it, a CameraInfo topic without ROS 2 input.
    let plan = common::fit_plan();
    let o = Bin::vsrun()
        .plan(plan)
        .args(["--ros2-detections", "/apriltag/detections", "--ros2-image", "/camera/image_raw"])
        .output();
    assert_eq!(o.status.code(), Some(2), "{}", o.stderr);
    let o = Bin::vsrun().plan(plan).args(["--synthetic", "--ros2-camera-info", "/camera/camera_info"]).output();
    assert_eq!(o.status.code(), Some(2));
    assert!(o.stderr.contains("--ros2-camera-info needs --ros2-image or --ros2-detections"));
}
