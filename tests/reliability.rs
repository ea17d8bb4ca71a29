//! Failure paths of `vsrun` end to end, as a user meets them: signals (SIGINT, SIGTERM,
//! SIGHUP) mid-run, a viewer that is not there or is killed mid-run, a clip longer than the
//! plan, unreadable and odd-sized images in a folder, damaged frames in a video, a lost tag
//! with `--hold-frames`, a time gap; and the runner's time-step bounds on times no source produces.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{dataset, fit_plan, out_dir, rrd_rows, vsrun, Bin, Ran};

fn records(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not a whole JSON record ({e}): {l}")))
        .collect()
}

/// The frame count of the summary line ("vsrun: N frames, …").
fn summary_frames(stderr: &str) -> usize {
    let line = stderr.lines().find(|l| l.contains(" frames, ")).unwrap_or_else(|| panic!("no summary line: {stderr}"));
    line.trim_start_matches("vsrun: ")
        .split(' ')
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{line}"))
}

/// A free TCP port on loopback (nothing listens there once this returns).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

#[test]
fn each_signal_ends_the_run_with_whole_records_and_a_complete_recording() {
    // The camera-in-hand loop renders every pixel (≈ 20–30 frames/s here): still running
    // when the signal comes. The three runs go side by side.
    let runs: Vec<_> = ["INT", "TERM", "HUP"]
        .iter()
        .map(|sig| {
            let dir = out_dir().join(format!("signal-{sig}"));
            std::fs::create_dir_all(&dir).unwrap();
            let (jsonl, rrd) = (dir.join("cmd.jsonl"), dir.join("run.rrd"));
            let child = vsrun(fit_plan(), &jsonl, &rrd).args(["--synthetic", "--config", "camera-in-hand"]).spawn();
            (sig, child, jsonl, rrd)
        })
        .collect();
    std::thread::sleep(Duration::from_secs(3));
    for (sig, child, ..) in &runs {
        assert!(Command::new("kill").arg(format!("-{sig}")).arg(child.id().to_string()).status().unwrap().success());
    }
    for (sig, child, jsonl, rrd) in runs {
        let o = Ran::of(child.wait_with_output().unwrap());
        let stderr = &o.stderr;
        assert!(o.status.success(), "SIG{sig}: the run should end normally: {stderr}");
        assert!(stderr.contains(&format!("(interrupted by SIG{sig})")), "SIG{sig}: {stderr}");
        let frames = summary_frames(&stderr);
        assert!(frames > 0 && frames < 601, "SIG{sig}: stopped early: {frames}");
        assert_eq!(records(&jsonl).len(), frames, "SIG{sig}: every processed frame is a whole JSON line");
        assert!(std::fs::read(&jsonl).unwrap().ends_with(b"\n"));
        // The footer is written: the real CLI verifies the file, and it holds every frame.
        assert_eq!(rrd_rows(&rrd)("/signals/e_v/u", "Scalars:scalars"), frames, "SIG{sig}");
    }
}

#[test]
fn an_absent_viewer_is_a_warning_or_with_require_viewer_an_error() {
    let url = format!("rerun+http://127.0.0.1:{}/proxy", free_port());
    let video = dataset().join("current.mp4");
    let t0 = Instant::now();
    let video_run = || Bin::vsrun().plan(fit_plan()).arg("--video").arg(&video);
    let o = video_run().args(["--duration", "3", "--connect", &url]).output();
    let stderr = &o.stderr;
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("warning: no Rerun viewer at {url}")) && stderr.contains("running without it"),
        "{stderr}"
    );
    assert_eq!(summary_frames(&stderr), 91);
    assert!(t0.elapsed() < Duration::from_secs(20), "an absent viewer must not hold the run: {:?}", t0.elapsed());
    let o = video_run().args(["--connect", &url, "--require-viewer"]).output();
    let stderr = &o.stderr;
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("--require-viewer"), "{stderr}");
    // A URL that is not one is bad input.
    let o = video_run().args(["--connect", "localhost:9876"]).output();
    assert_eq!(o.status.code(), Some(2), "{}", o.stderr);
}

#[test]
fn a_viewer_killed_mid_run_delays_neither_commands_nor_the_exit() {
    use std::os::unix::process::CommandExt;
    let port = free_port();
    // The real viewer's gRPC server, headless, in its own process group (the `rerun` on PATH
    // is a wrapper that starts the binary as a child).
    let mut server = Command::new("rerun")
        .args(["--serve-grpc", "--port", &port.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .process_group(0)
        .spawn()
        .expect("the rerun CLI (scripts/test.sh installs it)");
    /// Kills the server's process group however the test ends.
    struct Group(i32);
    impl Drop for Group {
        fn drop(&mut self) {
            // SAFETY: a signal to the process group the server leads.
            unsafe { libc::kill(-self.0, libc::SIGKILL) };
        }
    }
    let _group = Group(server.id() as i32);
    let up = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(up.elapsed() < Duration::from_secs(30), "the viewer did not start");
        std::thread::sleep(Duration::from_millis(100));
    }
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let mut run = Bin::vsrun()
        .plan(fit_plan())
        .args(["--synthetic", "--config", "camera-in-hand", "--duration", "5", "--jsonl", "-", "--connect", &url])
        .spawn();
    // Commands arrive on stdout as they are made; the last one's arrival is the last frame.
    let stdout = run.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let (mut n, mut last) = (0usize, Instant::now());
        for l in std::io::BufReader::new(stdout).lines() {
            serde_json::from_str::<serde_json::Value>(&l.unwrap()).expect("whole records");
            n += 1;
            last = Instant::now();
        }
        // End of stdout: the process has exited.
        (n, last, Instant::now())
    });
    std::thread::sleep(Duration::from_millis(2000));
    // SAFETY: a signal to the process group the server leads.
    assert_eq!(unsafe { libc::kill(-(server.id() as i32), libc::SIGKILL) }, 0);
    let _ = server.wait();
    let (n, last, eof) = reader.join().unwrap();
    let o = Ran::of(run.wait_with_output().unwrap());
    let exit_after = eof - last;
    let stderr = &o.stderr;
    assert!(o.status.success(), "{stderr}");
    assert_eq!(n, 151, "every command of the 5 s run was written: {stderr}");
    assert_eq!(summary_frames(&stderr), 151);
    assert!(exit_after < Duration::from_secs(2), "exited {exit_after:?} after the last command");
    assert!(
        stderr.contains("warning: Rerun:") && stderr.contains("may be missing"),
        "says what was not delivered: {stderr}"
    );
}

#[test]
fn a_clip_longer_than_the_plan_runs_to_its_end_with_the_desired_held() {
    // A 5 s plan from the first 150 desired images, against the 20 s video.
    let dir = out_dir().join("short-plan");
    common::short_desired(&dir, 150, true);
    let plan = dir.join("plan.json");
    // Run from the dataset's folder with a relative path: camera.json and reference.png are
    // found in the images' parent folder all the same.
    Bin::vsplan().current_dir(&dir).args(["fit", "desired", "-o"]).arg(&plan).ok();
    let (jsonl, rrd) = (dir.join("cmd.jsonl"), dir.join("run.rrd"));
    let o = vsrun(&plan, &jsonl, &rrd).arg("--video").arg(dataset().join("current.mp4")).output();
    let stderr = &o.stderr;
    assert!(o.status.success(), "{stderr}");
    let recs = records(&jsonl);
    assert_eq!(recs.len(), 601, "the whole clip, not cut at the plan's end");
    let past: Vec<&serde_json::Value> = recs.iter().filter(|r| r["past_plan_end"] == true).collect();
    let end = 149.0 / 30.0;
    assert!(
        recs.iter().all(|r| (r["past_plan_end"] == true) == (r["time_secs"].as_f64().unwrap() > end + 1e-6)),
        "past_plan_end after {end} s"
    );
    assert_eq!(past.len(), 601 - 150);
    assert!(stderr.contains(&format!("{} past the plan's end", past.len())), "{stderr}");
    assert!(
        past.windows(2).all(|w| w[0]["desired_corners"] == w[1]["desired_corners"]),
        "the desired corners hold their final value"
    );
    // --duration still stops earlier.
    let o =
        vsrun(&plan, &jsonl, &rrd).arg("--video").arg(dataset().join("current.mp4")).args(["--duration", "2"]).output();
    assert!(o.status.success());
    assert_eq!(records(&jsonl).len(), 61);
}

/// A folder of the first `n` bundled desired images as a "current" sequence.
fn image_folder(name: &str, n: usize) -> PathBuf {
    let dir = out_dir().join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for k in 0..n {
        std::fs::copy(
            dataset().join("desired").join(format!("desired_{k:04}.png")),
            dir.join(format!("frame_{k:04}.png")),
        )
        .unwrap();
    }
    dir
}

#[test]
fn unreadable_images_are_lost_frames_and_only_an_unreadable_folder_fails() {
    let dir = image_folder("bad-frames", 30);
    std::fs::write(dir.join("frame_0010.png"), b"this is not a PNG").unwrap();
    let png = std::fs::read(dir.join("frame_0011.png")).unwrap();
    std::fs::write(dir.join("frame_0011.png"), &png[..png.len() / 3]).unwrap();
    vservo::io::image::write_gray(&dir.join("frame_0020.png"), &vservo::vision::image::GrayImage::new(100, 80, 0))
        .unwrap();
    let (jsonl, rrd) = (dir.join("../bad-frames.jsonl"), dir.join("../bad-frames.rrd"));
    let o = vsrun(fit_plan(), &jsonl, &rrd).arg("--images").arg(&dir).output();
    let stderr = &o.stderr;
    assert!(o.status.success(), "{stderr}");
    let recs = records(&jsonl);
    assert_eq!(recs.len(), 30, "every frame has a record");
    for k in [10, 11, 20] {
        let r = &recs[k];
        assert!(
            r["unreadable"] == true && r["status"] == "lost" && r["v"] == serde_json::json!([0.0, 0.0, 0.0]),
            "{r}"
        );
        assert!(r["reason"].as_str().unwrap().contains(&format!("frame_{k:04}.png")), "{r}");
        assert!(stderr.contains(&format!("warning: frame {k} (frame_{k:04}.png) unreadable")), "{stderr}");
    }
    assert_eq!(recs.iter().filter(|r| r["status"] == "tracking").count(), 27);
    assert!(stderr.contains("3 lost (3 unreadable)"), "{stderr}");
    assert_eq!(rrd_rows(&rrd)("/signals/e_v/u", "Scalars:scalars"), 27);
    // Nothing readable at all: a runtime failure with one line.
    let none = out_dir().join("all-bad");
    std::fs::create_dir_all(&none).unwrap();
    for k in 0..3 {
        std::fs::write(none.join(format!("{k}.jpg")), b"garbage").unwrap();
    }
    let o = Bin::vsrun().plan(fit_plan()).arg("--images").arg(&none).output();
    let stderr = &o.stderr;
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.lines().last().unwrap().contains("no frame could be read (3 unreadable"), "{stderr}");
}

#[test]
fn hold_frames_holds_the_last_command_then_zero_with_the_estimates_frozen() {
    let dir = image_folder("hold", 30);
    // The tag leaves the view for frames 12–16 (a blank frame of the same size).
    let img = vservo::io::image::read_gray(&dir.join("frame_0000.png")).unwrap();
    for k in 12..17 {
        let blank = vservo::vision::image::GrayImage::new(img.width, img.height, 128);
        vservo::io::image::write_gray(&dir.join(format!("frame_{k:04}.png")), &blank).unwrap();
    }
    let (jsonl, rrd) = (dir.join("../hold.jsonl"), dir.join("../hold.rrd"));
    let o = vsrun(fit_plan(), &jsonl, &rrd).arg("--images").arg(&dir).args(["--hold-frames", "3"]).output();
    let stderr = &o.stderr;
    assert!(o.status.success(), "{stderr}");
    let r = records(&jsonl);
    assert_eq!(r[11]["status"], "tracking");
    for k in 12..15 {
        assert_eq!(r[k]["status"], "holding", "{}", r[k]);
        assert_eq!((&r[k]["v"], &r[k]["omega"]), (&r[11]["v"], &r[11]["omega"]), "the last command held");
    }
    for k in 15..17 {
        assert_eq!(r[k]["status"], "lost");
        assert_eq!(r[k]["v"], serde_json::json!([0.0, 0.0, 0.0]));
    }
    assert_eq!(r[17]["status"], "tracking", "found again");
    // The estimates do not move without a measurement (records carry the estimate the
    // frame's command was computed with).
    for k in 13..18 {
        assert_eq!(r[k]["z1_star_hat"], r[12]["z1_star_hat"]);
        assert_eq!(r[k]["s1_hat"], r[12]["s1_hat"]);
    }
    assert!(stderr.contains("5 lost") && stderr.contains("last command held on 3 lost frames"), "{stderr}");
}

#[test]
fn a_gap_in_the_timestamps_is_bounded_and_reported() {
    let dir = image_folder("gap", 20);
    // 30 frames/s with a 2 s gap before frame 10 (a camera that stalled).
    let times: String = (0..20).map(|k| format!("{}\n", k as f64 / 30.0 + if k >= 10 { 2.0 } else { 0.0 })).collect();
    std::fs::write(dir.join("timestamps.txt"), times).unwrap();
    let (jsonl, rrd) = (dir.join("../gap.jsonl"), dir.join("../gap.rrd"));
    let o = vsrun(fit_plan(), &jsonl, &rrd).arg("--images").arg(&dir).output();
    let stderr = &o.stderr;
    assert!(o.status.success(), "{stderr}");
    let r = records(&jsonl);
    assert!(
        (r[10]["time_secs"].as_f64().unwrap() - (2.0 + 10.0 / 30.0)).abs() < 1e-9,
        "timestamps.txt beside the images is read"
    );
    assert!((r[10]["dt_secs"].as_f64().unwrap() - 5.0 / 30.0).abs() < 1e-6, "{}", r[10]);
    assert!(r[10]["dt_bounded"].as_str().unwrap().contains("frame periods"), "{}", r[10]);
    assert!(r.iter().enumerate().all(|(k, x)| (k == 10) == x.get("dt_bounded").is_some()));
    assert!(stderr.contains("time step bounded on 1 frames"), "{stderr}");
}

#[test]
fn the_runner_bounds_time_steps_no_source_produces() {
    use vservo::run::settings::RunSettings;
    use vservo::run::step::Runner;
    use vservo::vision::tag::{Detection, TagCorners};
    let plan = vservo::io::plan::Plan::load(fit_plan()).unwrap();
    let settings = RunSettings::default();
    let mut runner = Runner::new(plan.clone(), settings);
    let period = 1.0 / 30.0;
    // Repeated, backwards and far-ahead clocks.
    let times = [0.0, period, 2.0 * period, 2.0 * period, 1.5 * period, 3.0 * period, 4.0 * period, 60.0];
    let mut out = Vec::new();
    for (k, &t) in times.iter().enumerate() {
        let c = plan.desired_corners(t);
        let det = Detection::Found(TagCorners {
            id: plan.tag.id,
            hamming: 0,
            decision_margin: 100.0,
            corners: [c[0], c[1], c[2], c[3]],
            refined: true,
            quality: None,
        });
        let (rec, cmd) = runner.step(k as u64, t, &det);
        assert!(cmd.v.iter().chain(cmd.omega.iter()).all(|x| x.is_finite()));
        out.push((rec.dt_secs, rec.dt_bounded.clone(), rec.past_plan_end));
    }
    for (k, (dt, why, _)) in out.iter().enumerate() {
        assert!(*dt > 0.0 && *dt <= 5.0 * period + 1e-12, "frame {k}: dt {dt}");
        let expect = matches!(k, 3 | 4 | 7);
        assert_eq!(why.is_some(), expect, "frame {k}: {why:?}");
    }
    assert!(out[3].1.as_deref().unwrap().contains("not positive"));
    assert!((out[7].0 - 5.0 * period).abs() < 1e-9 && out[7].2, "60 s: bounded, past the 20 s plan");
}

#[test]
fn a_video_with_damaged_frames_runs_on_past_them() {
    // 60 frames of MJPG; the JPEG data of frames 20 and 21 overwritten with noise.
    let dir = out_dir().join("damaged-video");
    std::fs::create_dir_all(&dir).unwrap();
    let video = dir.join("clip.avi");
    let first = vservo::io::image::read_gray(&dataset().join("desired/desired_0000.png")).unwrap();
    let mut w = vservo::io::video_writer::VideoSink::create(&video, 30.0, first.width, first.height).unwrap();
    for k in 0..60 {
        w.write(&vservo::io::image::read_gray(&dataset().join(format!("desired/desired_{k:04}.png"))).unwrap())
            .unwrap();
    }
    w.finish().unwrap();
    let mut bytes = std::fs::read(&video).unwrap();
    let soi: Vec<usize> =
        bytes.windows(3).enumerate().filter(|(_, w)| w == &[0xFF, 0xD8, 0xFF]).map(|(i, _)| i).collect();
    assert_eq!(soi.len(), 60, "one JPEG per frame");
    let mut x = 12345u32;
    for f in [20, 21] {
        for b in &mut bytes[soi[f]..soi[f] + 600] {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
            *b = (x >> 16) as u8;
        }
    }
    std::fs::write(&video, &bytes).unwrap();
    let (jsonl, rrd) = (dir.join("cmd.jsonl"), dir.join("run.rrd"));
    let o = vsrun(fit_plan(), &jsonl, &rrd).arg("--video").arg(&video).output();
    let stderr = &o.stderr;
    println!("{stderr}");
    assert!(o.status.success(), "{stderr}");
    let recs = records(&jsonl);
    let tracked: Vec<u64> =
        recs.iter().filter(|r| r["status"] == "tracking").map(|r| r["frame"].as_u64().unwrap()).collect();
    println!(
        "{} records, {} tracked; not tracked: {:?}",
        recs.len(),
        tracked.len(),
        recs.iter()
            .filter(|r| r["status"] != "tracking")
            .map(|r| (r["frame"].as_u64(), r["reason"].as_str().map(str::to_string)))
            .collect::<Vec<_>>()
    );
    // Whatever the decoder makes of the damage (a skipped, concealed or failed frame), the
    // run goes on to the clip's end and tracks the frames after it.
    // (Debian 12's FFmpeg fails to decode the two: they are unreadable, lost frames.)
    assert_eq!(recs.len(), 60, "a record per frame of the clip");
    assert!(
        recs.iter().all(|r| r["status"] == "tracking" || (20..=22).contains(&r["frame"].as_u64().unwrap())),
        "only the damaged frames are not tracked"
    );
    assert!(tracked.len() >= 57);
    for r in recs.iter().filter(|r| r["unreadable"] == true) {
        assert!(r["status"] == "lost" && stderr.contains(&format!("warning: frame {} unreadable", r["frame"])), "{r}");
    }
}

/// A recorded source has no deadline, so its recording holds every frame and
/// every due image, however far behind the logger is: here a 3005-frame video (MPEG-4 Part 2 in
/// Matroska, a codec the viewer's video stream does not take, so its frames go in as JPEG, each
/// one due at --image-fps 1000), whose JPEG logging is slower than the tracking (it used to
/// leave 161 images out of a run like this: "images not logged"). The same video in H.264
/// without B-frames goes in as a video stream: a sample for every frame.
#[test]
fn a_recorded_video_leaves_no_frame_or_image_out_of_its_recording() {
    let dir = out_dir().join("every-image");
    std::fs::create_dir_all(&dir).unwrap();
    for (name, codec, pixels) in [
        ("long.mkv", ["-c:v", "mpeg4", "-q:v", "4"], "EncodedImage:blob"),
        ("long-h264.mkv", ["-c:v", "libx264", "-preset", "ultrafast"], "VideoStream:sample"),
    ] {
        let video = dir.join(name);
        let o = Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-stream_loop", "4", "-i"])
            .arg(dataset().join("current.mp4"))
            .args(codec)
            .args(["-pix_fmt", "yuv420p"])
            .arg(&video)
            .output()
            .expect("ffmpeg");
        assert!(o.status.success(), "ffmpeg: {}", String::from_utf8_lossy(&o.stderr));
        let (jsonl, rrd) = (dir.join("cmd.jsonl"), dir.join("run.rrd"));
        let o = vsrun(fit_plan(), &jsonl, &rrd)
            .arg("--video")
            .arg(&video)
            .args(["--image-fps", "1000", "--profile"])
            .output();
        let stderr = &o.stderr;
        assert!(o.status.success(), "{stderr}");
        let frames = summary_frames(&stderr);
        assert_eq!(frames, 3005, "{stderr}");
        assert!(!stderr.contains("not logged"), "{stderr}");
        assert_eq!(records(&jsonl).len(), frames);
        let rows = rrd_rows(&rrd);
        assert_eq!(rows("/world/camera/image", pixels), frames, "{name}: {pixels} per frame: {stderr}");
        assert_eq!(rows("/world/camera/image/desired", "Points2D:positions"), frames, "overlays per frame");
        assert_eq!(
            rows("/signals/e_v/u", "Scalars:scalars"),
            frames - records(&jsonl).iter().filter(|r| r["e_v"].is_null()).count()
        );
    }
}
