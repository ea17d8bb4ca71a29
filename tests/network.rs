//! Network cameras against real ffmpeg servers on 127.0.0.1 (and only there): an H.264 stream
//! over TCP whose server is killed for 2 s mid-run and started again (the run goes on, the gap
//! is lost frames with the reason, nothing panics, the password in the URL appears nowhere),
//! and an MJPEG stream over HTTP.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::{records, Bin};

/// A free TCP port on 127.0.0.1 (bound, read, released).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// ffmpeg serving the bundled clip, in real time and looped, as a camera sends it (parameter
/// sets repeated, a key frame every 15).
fn serve(args: &[&str], url: &str) -> Child {
    Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-re", "-stream_loop", "-1", "-i"])
        .arg(common::dataset().join("current.mp4"))
        .args(args)
        .arg(url)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("ffmpeg")
}

fn h264_tcp(port: u16) -> Child {
    let x264 = ["-c:v", "libx264", "-preset", "ultrafast", "-tune", "zerolatency", "-g", "15"];
    let args: Vec<&str> = x264.into_iter().chain(["-x264-params", "repeat-headers=1", "-f", "mpegts"]).collect();
    serve(&args, &format!("tcp://127.0.0.1:{port}?listen=1"))
}

#[test]
fn a_tcp_stream_killed_for_two_seconds_is_reconnected_and_the_run_goes_on() {
    let plan = common::fit_plan();
    let port = free_port();
    let dir = common::out_dir().join("network-tcp");
    std::fs::create_dir_all(&dir).unwrap();
    let (jsonl, rrd) = (dir.join("run.jsonl"), dir.join("run.rrd"));
    let mut server = h264_tcp(port);
    std::thread::sleep(Duration::from_millis(800));
    let url = format!("tcp://operator:s3cr3t-pw@127.0.0.1:{port}");
    let run = Bin::vsrun().plan(plan).jsonl(&jsonl).save(&rrd).args(["--camera", &url, "--duration", "9"]).spawn();
    std::thread::sleep(Duration::from_secs(3));
    server.kill().unwrap();
    server.wait().unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let mut server = h264_tcp(port);
    let o = run.wait_with_output().unwrap();
    server.kill().unwrap();
    let _ = server.wait();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let rs = records(&jsonl);
    let gap: Vec<&serde_json::Value> = rs.iter().filter(|r| r["unreadable"] == true).collect();
    assert!(!gap.is_empty(), "no lost frame for the gap: {err}");
    assert!(gap.iter().all(|r| r["reason"].as_str().unwrap().contains("stream")), "{gap:?}");
    assert!(gap.iter().all(|r| r["status"] != "tracking" && r["v"] == serde_json::json!([0.0, 0.0, 0.0])), "{gap:?}");
    // Frames before and after the gap were tracked.
    let last_gap = gap.last().unwrap()["frame"].as_u64().unwrap();
    let first_gap = gap[0]["frame"].as_u64().unwrap();
    let tracked = |f: &dyn Fn(u64) -> bool| {
        rs.iter().filter(|r| f(r["frame"].as_u64().unwrap()) && r["status"] == "tracking").count()
    };
    assert!(tracked(&|k| k < first_gap) > 20, "{err}");
    assert!(tracked(&|k| k > last_gap) > 20, "after the reconnection: {err}");
    // The password: not in messages, records or the recording.
    let rrd_bytes = std::fs::read(&rrd).unwrap();
    assert!(!err.contains("s3cr3t"), "{err}");
    assert!(!std::fs::read_to_string(&jsonl).unwrap().contains("s3cr3t"));
    assert!(!rrd_bytes.windows(6).any(|w| w == b"s3cr3t"));
    let v = Command::new("rerun").args(["rrd", "verify"]).arg(&rrd).output().unwrap();
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
}

/// A camera sending H.264 over UDP to 127.0.0.1 (vsrun binds the port), paused for 2 s with
/// SIGSTOP and resumed: the stall is an event — said when it starts and when it ends with its
/// length, a record with "stalled" and the zero command, counted in the summary.
#[test]
fn a_udp_stream_paused_for_two_seconds_is_a_stall_said_with_its_length() {
    let plan = common::fit_plan();
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let dir = common::out_dir().join("network-udp");
    std::fs::create_dir_all(&dir).unwrap();
    let (jsonl, rrd) = (dir.join("run.jsonl"), dir.join("run.rrd"));
    let x264 = ["-c:v", "libx264", "-preset", "ultrafast", "-tune", "zerolatency", "-g", "15"];
    let args: Vec<&str> = x264.into_iter().chain(["-x264-params", "repeat-headers=1", "-f", "mpegts"]).collect();
    let mut server = serve(&args, &format!("udp://127.0.0.1:{port}?pkt_size=1316"));
    let run = Bin::vsrun()
        .plan(plan)
        .jsonl(&jsonl)
        .save(&rrd)
        .args(["--camera", &format!("udp://127.0.0.1:{port}?overrun_nonfatal=1&fifo_size=1000000"), "--duration", "8"])
        .spawn();
    std::thread::sleep(Duration::from_secs(3));
    let pid = server.id().to_string();
    assert!(Command::new("kill").args(["-STOP", &pid]).status().unwrap().success());
    std::thread::sleep(Duration::from_secs(2));
    assert!(Command::new("kill").args(["-CONT", &pid]).status().unwrap().success());
    let o = run.wait_with_output().unwrap();
    server.kill().unwrap();
    let _ = server.wait();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let rs = records(&jsonl);
    let stalled: Vec<&serde_json::Value> = rs.iter().filter(|r| r["stalled"] == true).collect();
    // One pause, one stall (a second, brief one while the decoder catches up is tolerated).
    assert!((1..=2).contains(&stalled.len()), "{} stalls: {err}", stalled.len());
    assert_eq!(err.matches("the camera stalled").count(), stalled.len(), "{err}");
    assert!(stalled.iter().all(|r| r["v"] == serde_json::json!([0.0, 0.0, 0.0]) && r["status"] != "tracking"));
    let ended: Vec<f64> = rs.iter().filter_map(|r| r["after_stall_secs"].as_f64()).collect();
    assert_eq!(ended.len(), stalled.len(), "every stall ends in a record: {err}");
    assert!(ended.iter().any(|s| (1.5..3.5).contains(s)), "stall lengths {ended:?} for a 2 s pause");
    assert_eq!(err.matches("frames again after a stall of").count(), stalled.len(), "{err}");
    assert!(err.contains(&format!("{} stalls of the source", stalled.len())), "{err}");
}

#[test]
fn an_mjpeg_stream_over_http_is_tracked() {
    let plan = common::fit_plan();
    let port = free_port();
    let dir = common::out_dir().join("network-http");
    std::fs::create_dir_all(&dir).unwrap();
    let (jsonl, rrd) = (dir.join("run.jsonl"), dir.join("run.rrd"));
    let url = format!("http://127.0.0.1:{port}/cam.mjpg");
    let mut server = serve(&["-c:v", "mjpeg", "-q:v", "3", "-f", "mpjpeg", "-listen", "1"], &url);
    std::thread::sleep(Duration::from_millis(800));
    let o = Bin::vsrun().plan(plan).jsonl(&jsonl).save(&rrd).args(["--camera", &url, "--duration", "3"]).output();
    server.kill().unwrap();
    let _ = server.wait();
    let err = o.stderr;
    assert!(o.status.success(), "{err}");
    let rs = records(&jsonl);
    assert!(rs.len() > 30 && rs.iter().filter(|r| r["status"] == "tracking").count() > 30, "{err}");
}

#[test]
fn a_url_with_nothing_serving_is_a_one_line_error_without_its_password() {
    let plan = common::fit_plan();
    let port = free_port();
    let err = Bin::vsrun()
        .plan(plan)
        .args(["--camera", &format!("rtsp://me:pa55word@127.0.0.1:{port}/live")])
        .exits(2)
        .stderr;
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("rtsp://me:***@127.0.0.1") && !err.contains("pa55word"), "{err}");
}
