//! A full disk under the sinks, on a 256 KiB tmpfs made for the test
//! (root only: CI runs as root): the JSON lines end on a whole record, the reason is said once,
//! no command is lost from the sinks that still work, and the exit code says a file was cut.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{Bin, Ran};

/// A small tmpfs, unmounted when dropped.
struct Tiny(PathBuf);

impl Tiny {
    fn new(name: &str) -> Self {
        Self::of_size(name, "256k")
    }

    /// A tmpfs of `size` (mount's size=, e.g. "1m").
    fn of_size(name: &str, size: &str) -> Self {
        let dir = common::out_dir().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir)
            .output()
            .unwrap();
        assert!(o.status.success(), "mount a tmpfs (needs root): {}", String::from_utf8_lossy(&o.stderr));
        Tiny(dir)
    }

    /// A tmpfs of 4 MiB (the recording's margin) and half the size of `file`.
    fn margin_and_half_of(name: &str, file: &Path) -> Self {
        let size = std::fs::metadata(file).unwrap().len();
        Self::of_size(name, &format!("{}k", (4 << 10) + (size >> 10) / 2))
    }
}

/// `rerun rrd verify` on `rrd`: whether it passed, and what it said.
fn verify(rrd: &Path) -> (bool, String) {
    let v = Command::new("rerun").args(["rrd", "verify"]).arg(rrd).output().expect("the rerun CLI on PATH");
    (v.status.success(), format!("{}{}", String::from_utf8_lossy(&v.stdout), String::from_utf8_lossy(&v.stderr)))
}

/// The bundled clip re-encoded by ffmpeg with `codec` (its flags) into `name`, once; it must
/// be larger than `min` bytes (`why` says what for).
fn reencoded(name: &str, codec: &[&str], min: u64, why: &str) -> PathBuf {
    let out = common::out_dir().join(name);
    if !out.exists() {
        let o = Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-i"])
            .arg(common::dataset().join("current.mp4"))
            .args(codec)
            .args(["-pix_fmt", "yuv420p"])
            .arg(&out)
            .output()
            .expect("ffmpeg");
        assert!(o.status.success(), "ffmpeg: {}", String::from_utf8_lossy(&o.stderr));
    }
    let size = std::fs::metadata(&out).unwrap().len();
    assert!(size > min, "{why}: {size} bytes");
    out
}

/// The bundled clip re-encoded as an MP4 (H.264, which Rerun plays: vsrun logs it as the
/// recording's video asset) of about 1.3 MB, larger than a 1 MiB disk.
fn large_mp4() -> PathBuf {
    reencoded("large-asset.mp4", &["-c:v", "libx264", "-b:v", "600k"], 1 << 20, "the clip is larger than the disk")
}

/// The bundled clip re-encoded as H.264 without B-frames (about 2.4 MB, larger than a 1 MiB
/// disk): vsrun logs it as a video stream, a sample a frame.
fn large_stream_mp4() -> PathBuf {
    let codec = ["-c:v", "libx264", "-bf", "0", "-b:v", "1000k"];
    reencoded("large-stream.mp4", &codec, 2 << 20, "the clip is larger than the disk's margin")
}

impl Drop for Tiny {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// vsrun on the fitted plan's ideal features at 1000 frames/s for 1 s (1001 frames).
fn ideal_1000() -> Bin {
    Bin::vsrun().plan(common::fit_plan()).args([
        "--synthetic",
        "--features",
        "ideal",
        "--fps",
        "1000",
        "--duration",
        "1",
    ])
}

fn run(jsonl: &Path, rrd: &Path) -> Ran {
    ideal_1000().jsonl(jsonl).save(rrd).output()
}

/// vsrun on `video`, its JSON lines on standard output and its recording saved to `rrd`.
fn run_video(video: &Path, rrd: &Path) -> Ran {
    Bin::vsrun().plan(common::fit_plan()).arg("--video").arg(video).jsonl("-").save(rrd).output()
}

#[test]
fn a_full_disk_cuts_the_json_lines_at_a_whole_record_and_says_so() {
    let tiny = Tiny::new("fulldisk-jsonl");
    let elsewhere = common::out_dir().join("fulldisk-elsewhere.rrd");
    let jsonl = tiny.0.join("run.jsonl");
    let o = run(&jsonl, &elsewhere);
    let err = &o.stderr;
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
    let (ok, said) = verify(&elsewhere);
    assert!(ok, "{said}");
}

#[test]
fn a_full_disk_under_the_recording_loses_no_command_and_says_so() {
    let tiny = Tiny::new("fulldisk-rrd");
    let o = ideal_1000().jsonl("-").save(tiny.0.join("run.rrd")).output();
    let err = &o.stderr;
    assert_eq!(o.status.code(), Some(1), "{err}");
    // Closed while there was room, not cut.
    assert_eq!(err.matches("the recording was closed at frame").count(), 1, "{err}");
    assert!(!err.contains("probably cut") && !err.contains("panicked"), "{err}");
    let lines = o.stdout;
    assert_eq!(lines.lines().count(), 1001, "every command reached standard output");
    let (ok, said) = verify(&tiny.0.join("run.rrd"));
    assert!(ok, "the recording verifies: {said}");
}

/// A disk that fills while the run records images. The recording is closed
/// before the disk is full — it verifies, and holds the frames up to its close — the reason is
/// said once with the frame, and every command is still issued (exit 1: the recording stopped
/// before the run's end).
#[test]
fn a_recording_whose_disk_fills_mid_run_is_closed_whole_and_the_run_goes_on() {
    let tiny = Tiny::of_size("fulldisk-midrun", "8m");
    let rrd = tiny.0.join("run.rrd");
    let o = Bin::vsrun()
        .plan(common::fit_plan())
        .args(["--synthetic", "--duration", "20", "--image-fps", "30"])
        .jsonl("-")
        .save(&rrd)
        .output();
    let err = &o.stderr;
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked") && !err.contains("probably cut"), "{err}");
    assert_eq!(err.matches("the recording was closed at frame").count(), 1, "{err}");
    let records: Vec<serde_json::Value> = o.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(records.len(), 601, "every command was issued");
    let said: Vec<&serde_json::Value> =
        records.iter().filter(|r| r["warning"].as_str().is_some_and(|w| w.contains("recording was closed"))).collect();
    assert_eq!(said.len(), 1, "said once, in a record too");
    let closed_at: u64 = err.split("closed at frame ").nth(1).unwrap().split(',').next().unwrap().parse().unwrap();
    assert!(closed_at > 30 && closed_at < 600, "closed at frame {closed_at}: mid-run");
    let (ok, said) = verify(&rrd);
    assert!(ok, "the recording verifies: {said}");
    let free = vservo::io::disk::free_bytes(&rrd).unwrap();
    assert!(free > 1 << 20, "room was kept: {free} bytes free");
}

/// The JSON lines on standard output, redirected to a full disk. The plant
/// that reads them would see commands stop: the run ends there (exit 1, one line saying so,
/// the summary and the recording closed) rather than go on commanding nobody.
#[test]
fn stdout_on_a_full_disk_ends_the_run_with_exit_1() {
    let tiny = Tiny::new("fulldisk-stdout");
    let out = tiny.0.join("stdout.jsonl");
    let rrd = common::out_dir().join("fulldisk-stdout.rrd");
    let o = ideal_1000().jsonl("-").save(&rrd).stdout(std::fs::File::create(&out).unwrap()).output();
    let err = &o.stderr;
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("standard output") && err.contains("No space left on device"), "{err}");
    assert!(!err.contains("1001 frames"), "the run went on commanding nobody: {err}");
    let (ok, said) = verify(&rrd);
    assert!(ok, "the recording is closed: {said}");
    // A regular file under standard output is cut back to its last whole
    // record, as a --jsonl file is.
    let bytes = std::fs::read(&out).unwrap();
    assert!(
        !bytes.is_empty() && bytes.ends_with(b"\n"),
        "half a record at the end: {:?}",
        String::from_utf8_lossy(&bytes[bytes.len().saturating_sub(80)..])
    );
    let n = std::str::from_utf8(&bytes)
        .unwrap()
        .lines()
        .inspect(|l| drop(serde_json::from_str::<serde_json::Value>(l).unwrap()))
        .count();
    assert!(n > 10 && n < 1001, "{n} records");
    assert!(err.contains("the file ends on the last whole record"), "{err}");
}

/// Standard output appended to (`>>`) or opened at a non-zero offset, on a
/// disk that fills: what the file held before stays, and it ends on a whole record (cut back to
/// where the last whole record ended, not to the count of bytes vsrun wrote).
#[test]
fn stdout_appended_to_on_a_full_disk_keeps_what_was_there_and_ends_on_a_whole_record() {
    use std::io::{Seek, Write};
    let tiny = Tiny::new("fulldisk-stdout-append");
    let before: String = (0..200).map(|k| format!("{{\"before\": {k}, \"pad\": \"{}\"}}\n", "x".repeat(100))).collect();
    for append in [true, false] {
        let out = tiny.0.join(format!("stdout-{append}.jsonl"));
        std::fs::write(&out, &before).unwrap();
        let mut f = std::fs::OpenOptions::new().append(append).write(true).open(&out).unwrap();
        if !append {
            // Where a shell's `1<>file` after a first writer leaves it: at the end, not appending.
            f.seek(std::io::SeekFrom::End(0)).unwrap();
        }
        f.flush().unwrap();
        let o = ideal_1000().jsonl("-").stdout(f).output();
        let err = &o.stderr;
        assert_eq!(o.status.code(), Some(1), "append {append}: {err}");
        let bytes = std::fs::read(&out).unwrap();
        assert!(bytes.starts_with(before.as_bytes()), "append {append}: what the file held before was cut");
        let ours = &bytes[before.len()..];
        assert!(
            ours.is_empty() || ours.ends_with(b"\n"),
            "append {append}: half a record at the end: {:?}",
            String::from_utf8_lossy(&ours[ours.len().saturating_sub(80)..])
        );
        let n = std::str::from_utf8(ours)
            .unwrap()
            .lines()
            .inspect(|l| assert!(serde_json::from_str::<serde_json::Value>(l).unwrap()["frame"].is_u64(), "{l}"))
            .count();
        assert!(n > 10 && n < 1001, "append {append}: {n} records");
        assert!(
            err.contains("No space left on device") && err.contains("the file ends on the last whole record"),
            "{err}"
        );
        // Room again for the next case.
        std::fs::remove_file(&out).unwrap();
    }
}

/// A disk smaller than the video asset (an MP4 the recording holds as its
/// video, written first). Found before writing: the recording is made without the asset (its
/// frames as images, said in one line) and, the disk's margin gone, closed at its first frame
/// with its footer: the real `rerun rrd verify` passes, and no message claims a check it did
/// not make. Every command is issued.
#[test]
fn a_disk_smaller_than_the_video_asset_gets_a_recording_that_verifies() {
    let video = large_mp4();
    let tiny = Tiny::of_size("fulldisk-asset", "1m");
    let rrd = tiny.0.join("run.rrd");
    let o = run_video(&video, &rrd);
    let err = &o.stderr;
    assert!(!err.contains("panicked"), "{err}");
    let (ok, said) = verify(&rrd);
    assert!(ok, "the recording verifies: {said}\n{err}");
    assert!(!err.contains("verify` passes") && !err.contains("verify passes"), "a check claimed, not made: {err}");
    assert_eq!(err.matches("too little for the video").count(), 1, "said once: {err}");
    assert!(err.contains("as JPEG images instead of the video"), "{err}");
    assert_eq!(err.matches("the recording was closed at frame 0,").count(), 1, "{err}");
    assert!(err.contains("footer written"), "{err}");
    // The recording stopped before the run's end: exit 1, and every command was issued.
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(o.stdout.lines().count(), 601, "{err}");
}

/// A disk with room for some frames but not for the video asset and the
/// margin: the recording is made without the asset, its frames as JPEG images, until the
/// margin is reached; closed with its footer there, it verifies and holds images.
#[test]
fn without_room_for_the_video_asset_the_recording_holds_images_and_verifies() {
    let video = large_mp4();
    // The asset and 4 MiB would not fit; 4 MiB and some frames do.
    let tiny = Tiny::margin_and_half_of("fulldisk-asset-images", &video);
    let rrd = tiny.0.join("run.rrd");
    let o = run_video(&video, &rrd);
    let err = &o.stderr;
    assert!(!err.contains("panicked") && !err.contains("verify` passes"), "{err}");
    assert_eq!(err.matches("too little for the video").count(), 1, "said once: {err}");
    let rows = common::rrd_rows(&rrd);
    let images = rows("/world/camera/image", "EncodedImage:blob");
    assert!(images > 0, "frames logged as images: {err}");
    assert_eq!(rows("/world/camera/image", "VideoFrameReference"), 0, "no video references without the video");
    assert_eq!(o.stdout.lines().count(), 601, "{err}");
}

/// A disk with room for the recording's margin and part of a video logged as a stream: said
/// before the run (once), the recording is made as a stream all the same and closed whole,
/// with its footer, when the margin is reached: it verifies and holds the samples of the first
/// frames, not of all. Every command is issued.
#[test]
fn without_room_for_the_whole_video_stream_the_recording_holds_its_first_frames_and_verifies() {
    let video = large_stream_mp4();
    let tiny = Tiny::margin_and_half_of("fulldisk-stream", &video);
    let rrd = tiny.0.join("run.rrd");
    let o = run_video(&video, &rrd);
    let err = &o.stderr;
    assert!(!err.contains("panicked") && !err.contains("verify` passes"), "{err}");
    assert_eq!(err.matches("too little for the video").count(), 1, "said once: {err}");
    assert!(err.contains("closed, with its footer, when the room runs out"), "{err}");
    assert_eq!(err.matches("the recording was closed at frame").count(), 1, "{err}");
    let rows = common::rrd_rows(&rrd);
    let samples = rows("/world/camera/image", "VideoStream:sample");
    assert!(samples > 0 && samples < 601, "the first frames' samples: {samples}\n{err}");
    assert_eq!(rows("/world/camera/image", "VideoStream:codec"), 1, "{err}");
    assert_eq!(rows("/world/camera/image", "EncodedImage:blob"), 0, "no images beside the stream");
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(o.stdout.lines().count(), 601, "{err}");
}

/// A disk smaller than the margin: the stream's recording is closed at its first frame, with
/// its footer, and verifies.
#[test]
fn a_disk_smaller_than_the_video_stream_gets_a_recording_that_verifies() {
    let video = large_stream_mp4();
    let tiny = Tiny::of_size("fulldisk-stream-tiny", "1m");
    let rrd = tiny.0.join("run.rrd");
    let o = run_video(&video, &rrd);
    let err = &o.stderr;
    assert!(!err.contains("panicked"), "{err}");
    let (ok, said) = verify(&rrd);
    assert!(ok, "the recording verifies: {said}\n{err}");
    assert_eq!(err.matches("too little for the video").count(), 1, "said once: {err}");
    assert_eq!(err.matches("the recording was closed at frame 0,").count(), 1, "{err}");
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(o.stdout.lines().count(), 601, "{err}");
}
