//! The pipe protocol on its own, with a small test plant and no simulator: YUV4MPEG2 frames
//! into `vsrun --video -`, one JSON line out per frame. Lockstep (each line read before the
//! next frame is written), the plant's own clock (`XTIME`), the 4:2:0 and 10-bit layouts, end
//! of input, the plant gone mid-run, a malformed header and a short frame; `vsplan record -`.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

use vservo::io::plan::Plan;
use vservo::sim::render::{RenderSettings, Renderer};
use vservo::vision::bitmap::tag_bitmap;
use vservo::vision::image::GrayImage;

/// The plan's desired image at time t, rendered: what a plant following the plan shows.
struct Frames {
    renderer: Renderer,
    scenario: vservo::sim::Scenario,
}

impl Frames {
    fn new(plan: &Plan) -> Self {
        let bitmap = tag_bitmap(plan.tag.family, plan.tag.id).unwrap();
        let renderer = Renderer::new(plan.camera.clone(), bitmap, plan.tag.size_m, RenderSettings::default());
        Self { renderer, scenario: plan.scenario(0.01).expect("the bundled plan knows its reference pose") }
    }
    fn at(&mut self, t: f64) -> GrayImage {
        self.renderer.render(&self.scenario.desired_pose(t))
    }
}

fn vsrun(plan: &std::path::Path, extra: &[&str]) -> Child {
    common::Bin::vsrun().plan(plan).args(["--video", "-"]).jsonl("-").args(extra).stdin(Stdio::piped()).spawn()
}

fn header(img: &GrayImage, colour: &str) -> String {
    format!("YUV4MPEG2 W{} H{} F30:1 Ip A1:1 {colour}\n", img.width, img.height)
}

/// One frame in the layout of `colour` (luma = the image; chroma neutral).
fn frame_bytes(img: &GrayImage, colour: &str, xtime: Option<f64>) -> Vec<u8> {
    let mut out = match xtime {
        Some(t) => format!("FRAME XTIME={t:.6}\n").into_bytes(),
        None => b"FRAME\n".to_vec(),
    };
    let n = img.pixels.len();
    match colour {
        "Cmono" => out.extend_from_slice(&img.pixels),
        "C420jpeg" => {
            out.extend_from_slice(&img.pixels);
            let c = (img.width as usize).div_ceil(2) * (img.height as usize).div_ceil(2);
            out.extend(std::iter::repeat_n(128u8, 2 * c));
        }
        "C444p10" => {
            for &p in &img.pixels {
                out.extend_from_slice(&((p as u16) << 2).to_le_bytes());
            }
            out.extend(std::iter::repeat_n([0u8, 2u8], 2 * n).flatten());
        }
        other => panic!("{other}"),
    }
    out
}

fn stderr_of(child: &mut Child) -> String {
    let mut s = String::new();
    child.stderr.take().unwrap().read_to_string(&mut s).unwrap();
    s
}

/// Writes frame k, reads its line: the plant's lockstep.
fn exchange(stdin: &mut ChildStdin, out: &mut BufReader<ChildStdout>, bytes: &[u8]) -> (serde_json::Value, Duration) {
    let t0 = Instant::now();
    stdin.write_all(bytes).unwrap();
    stdin.flush().unwrap();
    let mut line = String::new();
    assert!(out.read_line(&mut line).unwrap() > 0, "vsrun answered nothing");
    (serde_json::from_str(&line).unwrap(), t0.elapsed())
}

#[test]
fn lockstep_one_line_per_frame_on_the_plants_clock() {
    let plan_path = common::fit_plan();
    let plan = Plan::load(plan_path).unwrap();
    let mut frames = Frames::new(&plan);
    for colour in ["Cmono", "C420jpeg", "C444p10"] {
        let mut child = vsrun(plan_path, &[]);
        let mut stdin = child.stdin.take().unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let first = frames.at(0.0);
        stdin.write_all(header(&first, colour).as_bytes()).unwrap();
        let mut ages = Vec::new();
        for k in 0..12u64 {
            // The plant's own clock: 40 ms a frame, not the header's 30 frames/s.
            let t = 0.04 * k as f64;
            let (r, took) = exchange(&mut stdin, &mut out, &frame_bytes(&frames.at(t), colour, Some(t)));
            assert_eq!(r["frame"], k, "{colour}");
            assert!((r["time_secs"].as_f64().unwrap() - t).abs() < 1e-6, "{colour}: {r}");
            assert_eq!(r["status"], "tracking", "{colour} frame {k}: {}", r["reason"]);
            let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
            let issued = r["issued_unix_s"].as_f64().unwrap();
            assert!(issued <= now + 1e-3 && now - issued < took.as_secs_f64() + 0.05, "issued {issued}, now {now}");
            ages.push(r["frame_age_ms"].as_f64().unwrap());
        }
        // The desired image itself: the errors are the plan's own residuals, small.
        drop(stdin);
        let mut rest = String::new();
        out.read_to_string(&mut rest).unwrap();
        assert!(rest.is_empty(), "lines after the last frame: {rest}");
        let status = child.wait().unwrap();
        let err = stderr_of(&mut child);
        assert!(status.success(), "{colour}: {err}");
        assert!(err.contains("12 frames, 0 lost"), "{colour}: {err}");
        assert!(ages.iter().all(|a| (0.0..1000.0).contains(a)), "{ages:?}");
    }
}

#[test]
fn without_xtime_frame_k_is_at_k_over_the_rate_and_end_of_input_ends_the_run() {
    let plan_path = common::fit_plan();
    let plan = Plan::load(plan_path).unwrap();
    let mut frames = Frames::new(&plan);
    let mut child = vsrun(plan_path, &[]);
    let mut stdin = child.stdin.take().unwrap();
    let img = frames.at(1.0);
    let mut all = header(&img, "Cmono").into_bytes();
    for _ in 0..5 {
        all.extend(frame_bytes(&img, "Cmono", None));
    }
    // Not lockstep: the whole stream at once, as a recorded stream piped in.
    stdin.write_all(&all).unwrap();
    drop(stdin);
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let times: Vec<f64> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["time_secs"].as_f64().unwrap())
        .collect();
    assert_eq!(times.len(), 5);
    for (k, t) in times.iter().enumerate() {
        assert!((t - k as f64 / 30.0).abs() < 1e-9, "{times:?}");
    }
}

#[test]
fn a_plant_gone_mid_run_ends_it_cleanly_with_a_whole_recording() {
    let plan_path = common::fit_plan();
    let plan = Plan::load(plan_path).unwrap();
    let mut frames = Frames::new(&plan);
    let rrd = common::out_dir().join("pipe-gone.rrd");
    let mut child = vsrun(plan_path, &["--save", rrd.to_str().unwrap()]);
    let mut stdin = child.stdin.take().unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    stdin.write_all(header(&frames.at(0.0), "Cmono").as_bytes()).unwrap();
    for k in 0..5 {
        exchange(&mut stdin, &mut out, &frame_bytes(&frames.at(k as f64 / 30.0), "Cmono", None));
    }
    // The plant stops reading the commands but keeps its end of the frames open and writes
    // on: vsrun must notice the closed pipe, end, and close the recording.
    drop(out);
    let t0 = Instant::now();
    let mut k = 5;
    while child.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(20) {
        if stdin.write_all(&frame_bytes(&frames.at(k as f64 / 30.0), "Cmono", None)).is_err() {
            break;
        }
        k += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "vsrun did not end after its reader went away");
        std::thread::sleep(Duration::from_millis(20));
    };
    drop(stdin);
    let err = stderr_of(&mut child);
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(err.contains("the reader of the JSON lines went away"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let verify = Command::new("rerun").args(["rrd", "verify"]).arg(&rrd).output().unwrap();
    assert!(verify.status.success(), "rrd verify: {}", String::from_utf8_lossy(&verify.stderr));
}

#[test]
fn a_malformed_header_or_a_short_frame_is_a_one_line_error() {
    let plan_path = common::fit_plan();
    let plan = Plan::load(plan_path).unwrap();
    let img = Frames::new(&plan).at(0.0);
    let mut short = header(&img, "Cmono").into_bytes();
    short.extend(frame_bytes(&img, "Cmono", None));
    short.extend(b"FRAME\n");
    short.extend(&img.pixels[..1000]);
    let mut bad_time = header(&img, "Cmono").into_bytes();
    bad_time.extend(b"FRAME XTIME=soon\n");
    bad_time.extend(&img.pixels);
    let cases: [(&str, Vec<u8>, i32, &str); 5] = [
        ("not Y4M", b"P5\n512 512\n255\n".to_vec(), 2, "not a YUV4MPEG2 stream"),
        ("empty", Vec::new(), 2, "the stream is empty"),
        ("odd colour space", b"YUV4MPEG2 W512 H512 F30:1 Cxyz\n".to_vec(), 2, "colour space"),
        ("short frame", short, 1, "frame 1: the stream ended inside the frame"),
        ("bad XTIME", bad_time, 1, "frame 0: XTIME=\"soon\" is not a number"),
    ];
    for (what, bytes, code, says) in cases {
        let mut child = vsrun(plan_path, &[]);
        let mut stdin = child.stdin.take().unwrap();
        let _ = stdin.write_all(&bytes);
        drop(stdin);
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{what}: {err}");
        assert!(err.contains(says), "{what}: {err}");
        let last = err.lines().last().unwrap_or("");
        assert!(last.starts_with("vsrun: ") && !err.contains("panicked"), "{what}: {err}");
    }
}

#[test]
fn vsplan_records_a_piped_stream_with_its_times() {
    let plan = Plan::load(common::fit_plan()).unwrap();
    let mut frames = Frames::new(&plan);
    let dir = common::out_dir().join("pipe-record");
    let _ = std::fs::remove_dir_all(&dir);
    let mut child = common::Bin::vsplan()
        .args(["record", "-"])
        .arg(dir.join("desired"))
        .args(["--reference", "0"])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .spawn();
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(header(&frames.at(0.0), "C420jpeg").as_bytes()).unwrap();
    for k in 0..8 {
        let t = 10.0 + 0.05 * k as f64;
        stdin.write_all(&frame_bytes(&frames.at(0.05 * k as f64), "C420jpeg", Some(t))).unwrap();
    }
    drop(stdin);
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stamps = std::fs::read_to_string(dir.join("desired/timestamps.txt")).unwrap();
    let times: Vec<f64> = stamps.lines().map(|l| l.split_whitespace().nth(1).unwrap().parse().unwrap()).collect();
    assert_eq!(times.len(), 8, "{stamps}");
    // Times from the first frame's, on the plant's clock.
    assert!(times.iter().enumerate().all(|(k, t)| (t - 0.05 * k as f64).abs() < 1e-5), "{times:?}");
    assert!(dir.join("reference.png").is_file());
}

/// A free-running plant (`--latest-only`) that stops writing for 1.5 s is a
/// stall — one record "stalled" with the zero command, said when it starts and when it ends
/// with its length — and the run goes on; a queued pipe (lockstep) never calls a pause one.
#[test]
fn a_free_running_plant_that_pauses_is_a_stall_with_its_length() {
    let plan_path = common::fit_plan();
    let plan = Plan::load(plan_path).unwrap();
    let mut frames = Frames::new(&plan);
    let mut child = vsrun(plan_path, &["--latest-only"]);
    let mut stdin = child.stdin.take().unwrap();
    let img = frames.at(1.0);
    stdin.write_all(header(&img, "Cmono").as_bytes()).unwrap();
    let frame = frame_bytes(&img, "Cmono", None);
    let paced = |stdin: &mut ChildStdin, n: usize| {
        for _ in 0..n {
            stdin.write_all(&frame).unwrap();
            stdin.flush().unwrap();
            std::thread::sleep(Duration::from_millis(33));
        }
    };
    paced(&mut stdin, 30);
    std::thread::sleep(Duration::from_millis(1500));
    paced(&mut stdin, 30);
    drop(stdin);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let rs: Vec<serde_json::Value> =
        String::from_utf8(o.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let stalled: Vec<&serde_json::Value> = rs.iter().filter(|r| r["stalled"] == true).collect();
    assert_eq!(stalled.len(), 1, "{err}");
    assert_eq!(stalled[0]["v"], serde_json::json!([0.0, 0.0, 0.0]));
    let ended: Vec<f64> = rs.iter().filter_map(|r| r["after_stall_secs"].as_f64()).collect();
    assert!(ended.len() == 1 && (1.3..2.2).contains(&ended[0]), "{ended:?}: {err}");
    assert_eq!(err.matches("the camera stalled").count(), 1, "{err}");
    assert_eq!(err.matches("frames again after a stall of").count(), 1, "{err}");
    assert!(err.contains("1 stalls of the source"), "{err}");
}
