//! rosbag2 recordings in and out, against an independent library: every bag vservo reads here
//! is written by `rosbags` (PyPI, pure Python: scripts/bags/write_bag.py, bad_bags.py), and
//! every bag vservo writes is read back by it (scripts/bags/read_bag.py). A plan from a bag
//! equals the plan from the same images as a folder; `vsrun --bag` answers every image with the
//! command `vsrun --video -` gives on the same bytes and times; raw mono8, rgb8 and bgr8,
//! compressed jpeg and png, split bags, other topics beside, both storages; bad bags are exit 2
//! with one line and nothing written.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli", feature = "ros2"))]

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use common::{Bin, Ran};

use serde_json::Value;

/// The Python with rosbags (scripts/setup.sh's robot venv).
fn python() -> String {
    let p = std::env::var("VSERVO_ROS_PYTHON").unwrap_or_else(|_| {
        format!("{}/.cache/vservo/robot-venv/bin/python", std::env::var("HOME").unwrap_or_default())
    });
    let ok = Command::new(&p).args(["-c", "import rosbags"]).output().map(|o| o.status.success()).unwrap_or(false);
    assert!(ok, "{p} has no rosbags: run the tests through scripts/test.sh, which installs it");
    p
}

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/bags").join(name)
}

fn scratch(name: &str) -> PathBuf {
    let d = common::out_dir().join("bags").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The first `n` bundled desired images in their own folder (and the reference, camera.json).
fn images(dir: &Path, n: usize) -> PathBuf {
    common::short_desired(dir, n, true)
}

/// The bundled camera as write_bag.py's --camera-info.
fn camera_info_arg() -> String {
    let c: Value =
        serde_json::from_str(&std::fs::read_to_string(common::dataset().join("camera.json")).unwrap()).unwrap();
    format!("{},{},{},{}", c["fu_px"], c["fv_px"], c["u0_px"], c["v0_px"])
}

/// A bag written by rosbags from `imgs`; `extra`: write_bag.py's flags.
fn write_bag(out: &Path, imgs: &Path, extra: &[&str]) -> Value {
    let o = Command::new(python())
        .arg(script("write_bag.py"))
        .arg(out)
        .arg("--images")
        .arg(imgs)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "write_bag.py: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(o.stdout.split(|&b| b == b'\n').find(|l| !l.is_empty()).unwrap()).unwrap()
}

/// A bag read back by rosbags.
fn read_bag(bag: &Path) -> Value {
    let o = Command::new(python()).arg(script("read_bag.py")).arg(bag).output().unwrap();
    assert!(o.status.success(), "rosbags could not read {}: {}", bag.display(), String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `vsrun --plan P --bag BAG`, to which a test adds its flags.
fn vsrun_bag(bag: &Path) -> Bin {
    Bin::vsrun().plan(common::fit_plan()).arg("--bag").arg(bag)
}

fn jsonl(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// `vsrun --plan P --bag BAG --jsonl OUT` plus `extra`; the records.
fn run_bag(bag: &Path, out: &Path, extra: &[&str]) -> Vec<Value> {
    vsrun_bag(bag).jsonl(out).args(extra).ok();
    jsonl(out)
}

/// What a frame's command and measurement are (not when it was issued).
fn essence(r: &Value) -> Value {
    let mut m = serde_json::Map::new();
    for k in ["frame", "status", "corners", "e_v", "e_omega", "v", "omega", "z1_star_hat", "s1_hat", "g"] {
        m.insert(k.into(), r[k].clone());
    }
    m.insert("time_secs".into(), Value::from((r["time_secs"].as_f64().unwrap() * 1e6).round() / 1e6));
    Value::Object(m)
}

fn assert_same_commands(what: &str, a: &[Value], b: &[Value]) {
    assert_eq!(a.len(), b.len(), "{what}: {} records against {}", a.len(), b.len());
    assert!(!a.is_empty(), "{what}: no records");
    for (x, y) in a.iter().zip(b) {
        assert_eq!(essence(x), essence(y), "{what}: frame {} differs", x["frame"]);
    }
    assert!(a.iter().filter(|r| r["status"] == "tracking").count() > a.len() / 2, "{what}: the tag was not tracked");
}

/// The same images as a YUV4MPEG2 stream into `vsrun --video -`, frame k at k / 30 s.
fn run_pipe(imgs: &Path, n: usize, out: &Path) -> Vec<Value> {
    let mut child =
        Bin::vsrun().plan(common::fit_plan()).args(["--video", "-"]).jsonl(out).stdin(Stdio::piped()).spawn();
    let mut stdin = child.stdin.take().unwrap();
    for k in 0..n {
        let img = vservo::io::image::read_gray(&imgs.join(format!("desired_{k:04}.png"))).unwrap();
        if k == 0 {
            write!(stdin, "YUV4MPEG2 W{} H{} F30:1 Ip A1:1 Cmono\n", img.width, img.height).unwrap();
        }
        write!(stdin, "FRAME XTIME={:.9}\n", k as f64 / 30.0).unwrap();
        stdin.write_all(&img.pixels).unwrap();
    }
    drop(stdin);
    let o = Ran::of(child.wait_with_output().unwrap());
    assert!(o.status.success(), "vsrun --video -: {}", o.stderr);
    jsonl(out)
}

#[test]
fn vsrun_on_a_bag_commands_what_the_pipe_commands_on_the_same_bytes_and_times() {
    let d = scratch("same");
    let n = 45;
    let imgs = images(&d, n);
    let pipe = run_pipe(&imgs, n, &d.join("pipe.jsonl"));
    let ci = camera_info_arg();
    for (name, flags) in [
        ("mono8-mcap", vec!["--encoding", "mono8", "--camera-info", &ci]),
        ("mono8-sqlite3", vec!["--encoding", "mono8", "--storage", "sqlite3"]),
        ("rgb8", vec!["--encoding", "rgb8"]),
        ("bgr8-sqlite3", vec!["--encoding", "bgr8", "--storage", "sqlite3"]),
        ("png", vec!["--encoding", "png", "--camera-info", &ci]),
        ("split-extra", vec!["--split", "16", "--extra-topics", "--camera-info", &ci]),
        ("split-sqlite3", vec!["--split", "20", "--storage", "sqlite3", "--extra-topics"]),
        ("zero-stamps", vec!["--zero-stamps"]),
    ] {
        let bag = d.join(name);
        let mut f = vec!["--fps", "30"];
        f.extend(flags.iter().copied());
        let w = write_bag(&bag, &imgs, &f);
        if name.starts_with("split") {
            assert!(w["files"].as_array().unwrap().len() >= 3, "{name}: not split: {w}");
        }
        let got = run_bag(&bag, &d.join(format!("{name}.jsonl")), &[]);
        assert_same_commands(name, &got, &pipe);
    }
}

#[test]
fn a_single_mcap_file_is_a_bag_too() {
    let d = scratch("single");
    let n = 20;
    let imgs = images(&d, n);
    let pipe = run_pipe(&imgs, n, &d.join("pipe.jsonl"));
    let w = write_bag(&d.join("bag"), &imgs, &["--fps", "30"]);
    let one = PathBuf::from(w["files"][0].as_str().unwrap());
    let one = if one.is_absolute() { one } else { d.join("bag").join(one) };
    assert_eq!(one.extension().and_then(|e| e.to_str()), Some("mcap"), "{w}");
    let got = run_bag(&one, &d.join("one-file.jsonl"), &[]);
    assert_same_commands("a single .mcap", &got, &pipe);
}

#[test]
fn compressed_jpeg_in_a_bag_is_what_a_folder_of_the_same_jpegs_gives() {
    let d = scratch("jpeg");
    let n = 30;
    let imgs = images(&d, n);
    let jpegs = d.join("jpegs");
    write_bag(&d.join("bag"), &imgs, &["--fps", "30", "--encoding", "jpeg", "--jpeg-dir", jpegs.to_str().unwrap()]);
    // The folder's times as the bag's stamps give them (whole nanoseconds from the first).
    let times: String = (0..n).map(|k| format!("{:.9}\n", k as f64 / 30.0)).collect();
    std::fs::write(jpegs.join("timestamps.txt"), times).unwrap();
    Bin::vsrun().plan(common::fit_plan()).arg("--images").arg(&jpegs).jsonl(d.join("folder.jsonl")).ok();
    let got = run_bag(&d.join("bag"), &d.join("bag.jsonl"), &[]);
    assert_same_commands("jpeg", &got, &jsonl(&d.join("folder.jsonl")));
}

#[test]
fn a_plan_from_a_bag_equals_the_plan_from_the_same_images_as_a_folder() {
    let d = scratch("plan");
    let imgs = images(&d, 60);
    let fit = |input: &Path, out: &Path, extra: &[&str]| {
        let o = Bin::vsplan()
            .arg("fit")
            .arg(input)
            .arg("--reference")
            .arg(d.join("reference.png"))
            .arg("-o")
            .arg(out)
            .args(extra)
            .ok();
        (vservo::io::plan::Plan::load(out).unwrap(), o.stdout)
    };
    let (folder, _) = fit(&imgs, &d.join("folder.json"), &["--camera", d.join("camera.json").to_str().unwrap()]);
    let ci = camera_info_arg();
    for storage in ["mcap", "sqlite3"] {
        let bag = d.join(format!("bag-{storage}"));
        write_bag(&bag, &imgs, &["--fps", "30", "--storage", storage, "--camera-info", &ci]);
        // No --camera: the bag's CameraInfo is the camera.
        let (p, said) = fit(
            &bag,
            &d.join(format!("{storage}.json")),
            &["--save", d.join(format!("{storage}.rrd")).to_str().unwrap()],
        );
        assert!(said.contains("CameraInfo"), "{said}");
        assert_eq!(p.camera.fu_px, folder.camera.fu_px);
        assert_eq!(
            (p.camera.width_px, p.camera.u0_px, p.camera.v0_px),
            (folder.camera.width_px, folder.camera.u0_px, folder.camera.v0_px)
        );
        assert_eq!(p.samples.len(), folder.samples.len(), "{storage}");
        assert_eq!(p.samples.len(), 60);
        for (a, b) in p.samples.iter().zip(&folder.samples) {
            assert!((a.time_secs - b.time_secs).abs() < 1e-8, "{storage}: t {} vs {}", a.time_secs, b.time_secs);
            assert_eq!(a.corners, b.corners, "{storage}: the same pixels give the same corners");
            assert_eq!(a.p_ed, b.p_ed);
            assert_eq!(a.theta_d, b.theta_d);
        }
        for k in 0..=40 {
            let t = k as f64 * 0.05;
            let (x, y) = (p.trajectory.at(t), folder.trajectory.at(t));
            assert!((x.p_ed - y.p_ed).norm() < 1e-5 && (x.theta_d - y.theta_d).norm() < 1e-7, "{storage} at t {t}");
        }
        // The plan's recording holds the bag's images, one per sample, whole.
        let rows = common::rrd_rows(&d.join(format!("{storage}.rrd")));
        assert_eq!(rows("/world/camera/image", "buffer"), 60, "{storage}: images in the plan's recording");
    }
}

#[test]
fn vsrun_writes_a_bag_that_rosbags_reads_whole_with_the_commands_of_its_json_lines() {
    let d = scratch("out");
    let imgs = images(&d, 30);
    let src = d.join("src");
    write_bag(&src, &imgs, &["--fps", "30", "--camera-info", &camera_info_arg()]);
    let out = d.join("recorded");
    let recs = run_bag(
        &src,
        &d.join("run.jsonl"),
        &["--record-bag", out.to_str().unwrap(), "--record-bag-images", "--save", d.join("run.rrd").to_str().unwrap()],
    );
    assert!(out.join("metadata.yaml").is_file());
    let back = read_bag(&out);
    let topics = &back["topics"];
    assert_eq!(topics["/servo_node/delta_twist_cmds"]["type"], "geometry_msgs/msg/TwistStamped");
    assert_eq!(topics["/vservo/record"]["type"], "std_msgs/msg/String");
    assert_eq!(topics["/camera/image_raw"]["type"], "sensor_msgs/msg/Image");
    assert_eq!(topics["/camera/camera_info"]["type"], "sensor_msgs/msg/CameraInfo");
    let n = recs.len() as u64;
    assert_eq!(n, 30);
    // Every frame's twist, then the node's last: zero.
    assert_eq!(topics["/servo_node/delta_twist_cmds"]["count"], n + 1);
    assert_eq!(topics["/vservo/record"]["count"], n);
    assert_eq!(topics["/camera/image_raw"]["count"], n);
    let msgs = back["messages"].as_array().unwrap();
    let twists: Vec<&Value> = msgs.iter().filter(|m| m["topic"] == "/servo_node/delta_twist_cmds").collect();
    for (t, r) in twists.iter().zip(&recs) {
        let c = if r["command_in"].is_null() {
            (&r["v"], &r["omega"])
        } else {
            (&r["command_in"]["v"], &r["command_in"]["omega"])
        };
        assert_eq!((&t["linear"], &t["angular"]), c, "frame {}", r["frame"]);
        assert_eq!(t["frame_id"], "camera_optical_frame");
    }
    assert_eq!(twists.last().unwrap()["linear"], serde_json::json!([0.0, 0.0, 0.0]));
    let records: Vec<Value> = msgs
        .iter()
        .filter(|m| m["topic"] == "/vservo/record")
        .map(|m| serde_json::from_str(m["data"].as_str().unwrap()).unwrap())
        .collect();
    assert_eq!(records, recs, "the records in the bag are the JSON lines");
    // A second reader, Foxglove's, decodes every message by the definitions the bag carries
    // (no type store of its own): the schemas vservo writes are whole and right.
    let o = Command::new(python()).arg(script("decode_mcap.py")).arg(out.join("recorded_0.mcap")).output().unwrap();
    assert!(o.status.success(), "mcap-ros2-support could not decode vservo's bag: {}", stderr(&o));
    let fox: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(fox["profile"], "ros2");
    assert_eq!(fox["counts"]["/servo_node/delta_twist_cmds"], n + 1);
    assert_eq!(fox["counts"]["/camera/camera_info"], n);
    assert_eq!(fox["first_twist"]["linear"], twists[0]["linear"]);
    let image = msgs.iter().find(|m| m["topic"] == "/camera/image_raw").unwrap();
    assert_eq!(
        (&image["width"], &image["height"], &image["encoding"]),
        (&Value::from(512), &Value::from(512), &Value::from("mono8"))
    );
    // The run's recording holds every frame's image (a bag is offline: nothing dropped).
    let rows = common::rrd_rows(&d.join("run.rrd"));
    assert!(rows("/world/camera/image", "") >= 30, "images in the run's recording");
    // A bag is never written over.
    let again = vsrun_bag(&src).arg("--record-bag").arg(&out).output();
    assert_eq!(again.status.code(), Some(2), "{}", again.stderr);
    assert!(again.stderr.contains("already"), "{}", again.stderr);
}

#[test]
fn bad_bags_are_one_line_and_exit_2_with_nothing_written() {
    let d = scratch("bad");
    let imgs = images(&d, 20);
    let o = Command::new(python())
        .arg(script("bad_bags.py"))
        .arg(d.join("made"))
        .arg("--images")
        .arg(&imgs)
        .output()
        .unwrap();
    assert!(o.status.success(), "bad_bags.py: {}", stderr(&o));
    let made: Value = serde_json::from_slice(&o.stdout).unwrap();
    for (name, says) in [
        ("truncated", "cut short"),
        ("corrupt_chunk", "corrupt chunk"),
        ("corrupt_chunk_uncompressed", "corrupt chunk"),
        ("db3_no_image", "no image topic"),
        ("no_metadata", "no metadata.yaml"),
        ("wrong_metadata", "metadata.yaml"),
        ("metadata_missing_file", "not there"),
        ("unknown_type", "acme_msgs/msg/Frame"),
        ("float_image", "32FC1"),
    ] {
        let bag = PathBuf::from(made[name].as_str().unwrap_or_else(|| panic!("bad_bags.py made no {name}: {made}")));
        let out = d.join(format!("{name}.jsonl"));
        let rrd = d.join(format!("{name}.rrd"));
        let o = vsrun_bag(&bag).jsonl(&out).save(&rrd).output();
        let e = o.stderr;
        assert_eq!(o.status.code(), Some(2), "{name}: {e}");
        let last = e.lines().last().unwrap_or_default();
        assert!(last.starts_with("vsrun: ") && last.contains(says), "{name}: {e}");
        assert!(!e.contains("panicked"), "{name}: {e}");
        if name.starts_with("corrupt_chunk") && out.exists() {
            // Damaged past some frames: what was written is whole.
            let text = std::fs::read_to_string(&out).unwrap();
            assert!(text.is_empty() || text.ends_with('\n'));
            let _ = common::rrd_rows(&rrd);
        } else {
            assert!(!out.exists() && !rrd.exists(), "{name}: outputs written for a bag that cannot be read");
        }
        let fit = Bin::vsplan().arg("fit").arg(&bag).arg("-o").arg(d.join("p.json")).output();
        assert_eq!(fit.status.code(), Some(2), "vsplan fit {name}: {}", fit.stderr);
        assert!(!fit.stderr.contains("panicked"));
    }
}

#[test]
fn several_image_topics_are_named_and_one_is_picked_by_flag() {
    let d = scratch("topics");
    let imgs = images(&d, 10);
    let bag = d.join("two");
    write_bag(&bag, &imgs, &["--fps", "30", "--second-image-topic", "/left/image_raw"]);
    let o = vsrun_bag(&bag).output();
    let e = o.stderr;
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("/camera/image_raw") && e.contains("/left/image_raw") && e.contains("--bag-topic"), "{e}");
    let recs = run_bag(&bag, &d.join("left.jsonl"), &["--bag-topic", "/left/image_raw"]);
    assert_eq!(recs.len(), 10);
    let o = vsrun_bag(&bag).args(["--bag-topic", "/nope"]).output();
    assert_eq!(o.status.code(), Some(2));
    assert!(o.stderr.contains("no topic /nope"), "{}", o.stderr);
}

#[test]
fn vsplan_records_teaching_by_showing_from_a_bag() {
    let d = scratch("record");
    let imgs = images(&d, 15);
    let bag = d.join("taught");
    write_bag(&bag, &imgs, &["--fps", "15", "--encoding", "rgb8"]);
    let out = d.join("desired-out");
    Bin::vsplan().arg("record").arg(&bag).arg(&out).ok();
    let times = std::fs::read_to_string(out.join("timestamps.txt")).unwrap();
    let t: Vec<f64> = times.lines().map(|l| l.split_whitespace().nth(1).unwrap().parse().unwrap()).collect();
    assert_eq!(t.len(), 15);
    assert!((t[14] - 14.0 / 15.0).abs() < 1e-6, "{t:?}");
    let first = vservo::io::image::read_gray(&out.join("frame_00000.png")).unwrap();
    let orig = vservo::io::image::read_gray(&imgs.join("desired_0000.png")).unwrap();
    assert_eq!(first.pixels, orig.pixels, "rgb8 of a gray image back to the same gray");
}
