//! A full disk under the sinks (issue 20, item 2), on a 256 KiB tmpfs made for the test
//! (root only: CI runs as root): the JSON lines end on a whole record, the reason is said once,
//! no command is lost from the sinks that still work, and the exit code says a file was cut.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

/// A small tmpfs, unmounted when dropped.
struct Tiny(PathBuf);

impl Tiny {
    fn new(name: &str) -> Self {
        let dir = common::out_dir().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let o = Command::new("mount").args(["-t", "tmpfs", "-o", "size=256k", "tmpfs"]).arg(&dir).output().unwrap();
        assert!(o.status.success(), "mount a tmpfs (needs root): {}", String::from_utf8_lossy(&o.stderr));
        Tiny(dir)
    }
}

impl Drop for Tiny {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn run(jsonl: &Path, rrd: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vsrun"))
        .args(["--plan"])
        .arg(common::fit_plan())
        .args(["--synthetic", "--features", "ideal", "--fps", "1000", "--duration", "1", "--jsonl"])
        .arg(jsonl)
        .arg("--save")
        .arg(rrd)
        .output()
        .unwrap()
}

#[test]
fn a_full_disk_cuts_the_json_lines_at_a_whole_record_and_says_so() {
    let tiny = Tiny::new("fulldisk-jsonl");
    let elsewhere = common::out_dir().join("fulldisk-elsewhere.rrd");
    let jsonl = tiny.0.join("run.jsonl");
    let o = run(&jsonl, &elsewhere);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.matches("No space left on device").count(), 1, "{err}");
    assert!(err.contains("stopped after frame") && err.contains("ends on the last whole record"), "{err}");
    assert!(err.contains("1001 frames"), "the run went on: {err}");
    let text = std::fs::read_to_string(&jsonl).unwrap();
    assert!(!text.is_empty() && text.ends_with('\n'), "half a record at the end");
    let n = text.lines().inspect(|l| drop(serde_json::from_str::<serde_json::Value>(l).unwrap())).count();
    assert!(n > 10 && n < 1001, "{n} records");
    // The recording on a disk with room is whole.
    let v = Command::new("rerun").args(["rrd", "verify"]).arg(&elsewhere).output().unwrap();
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
}

#[test]
fn a_full_disk_under_the_recording_loses_no_command_and_says_so() {
    let tiny = Tiny::new("fulldisk-rrd");
    let o = Command::new(env!("CARGO_BIN_EXE_vsrun"))
        .args(["--plan"])
        .arg(common::fit_plan())
        .args(["--synthetic", "--features", "ideal", "--fps", "1000", "--duration", "1", "--jsonl", "-", "--save"])
        .arg(tiny.0.join("run.rrd"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    // Issue 27, item 3: closed while there was room, not cut.
    assert_eq!(err.matches("the recording was closed at frame").count(), 1, "{err}");
    assert!(!err.contains("probably cut") && !err.contains("panicked"), "{err}");
    let lines = String::from_utf8(o.stdout).unwrap();
    assert_eq!(lines.lines().count(), 1001, "every command reached standard output");
    let v = Command::new("rerun").args(["rrd", "verify"]).arg(tiny.0.join("run.rrd")).output().unwrap();
    assert!(v.status.success(), "the recording verifies: {}", String::from_utf8_lossy(&v.stderr));
}

/// Issue 27, item 3: a disk that fills while the run records images. The recording is closed
/// before the disk is full — it verifies, and holds the frames up to its close — the reason is
/// said once with the frame, and every command is still issued (exit 1: the recording stopped
/// before the run's end).
#[test]
fn a_recording_whose_disk_fills_mid_run_is_closed_whole_and_the_run_goes_on() {
    let dir = common::out_dir().join("fulldisk-midrun");
    std::fs::create_dir_all(&dir).unwrap();
    let o = Command::new("mount").args(["-t", "tmpfs", "-o", "size=8m", "tmpfs"]).arg(&dir).output().unwrap();
    assert!(o.status.success(), "mount a tmpfs (needs root): {}", String::from_utf8_lossy(&o.stderr));
    let tiny = Tiny(dir);
    let rrd = tiny.0.join("run.rrd");
    let o = Command::new(env!("CARGO_BIN_EXE_vsrun"))
        .args(["--plan"])
        .arg(common::fit_plan())
        .args(["--synthetic", "--duration", "20", "--image-fps", "30", "--jsonl", "-", "--save"])
        .arg(&rrd)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked") && !err.contains("probably cut"), "{err}");
    assert_eq!(err.matches("the recording was closed at frame").count(), 1, "{err}");
    let records: Vec<serde_json::Value> =
        String::from_utf8(o.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(records.len(), 601, "every command was issued");
    let said: Vec<&serde_json::Value> =
        records.iter().filter(|r| r["warning"].as_str().is_some_and(|w| w.contains("recording was closed"))).collect();
    assert_eq!(said.len(), 1, "said once, in a record too");
    let closed_at: u64 = err.split("closed at frame ").nth(1).unwrap().split(',').next().unwrap().parse().unwrap();
    assert!(closed_at > 30 && closed_at < 600, "closed at frame {closed_at}: mid-run");
    let v = Command::new("rerun").args(["rrd", "verify"]).arg(&rrd).output().unwrap();
    assert!(v.status.success(), "the recording verifies: {}", String::from_utf8_lossy(&v.stderr));
    let free = vservo::io::disk::free_bytes(&rrd).unwrap();
    assert!(free > 1 << 20, "room was kept: {free} bytes free");
}

/// Issue 27, item 1: the JSON lines on standard output, redirected to a full disk. The plant
/// that reads them would see commands stop: the run ends there (exit 1, one line saying so,
/// the summary and the recording closed) rather than go on commanding nobody.
#[test]
fn stdout_on_a_full_disk_ends_the_run_with_exit_1() {
    let tiny = Tiny::new("fulldisk-stdout");
    let out = tiny.0.join("stdout.jsonl");
    let rrd = common::out_dir().join("fulldisk-stdout.rrd");
    let o = Command::new(env!("CARGO_BIN_EXE_vsrun"))
        .args(["--plan"])
        .arg(common::fit_plan())
        .args(["--synthetic", "--features", "ideal", "--fps", "1000", "--duration", "1", "--jsonl", "-", "--save"])
        .arg(&rrd)
        .stdout(std::fs::File::create(&out).unwrap())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("standard output") && err.contains("No space left on device"), "{err}");
    assert!(!err.contains("1001 frames"), "the run went on commanding nobody: {err}");
    let v = Command::new("rerun").args(["rrd", "verify"]).arg(&rrd).output().unwrap();
    assert!(v.status.success(), "the recording is closed: {}", String::from_utf8_lossy(&v.stderr));
}
