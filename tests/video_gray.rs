//! The video source's gray (libavcodec's luma plane) against the path it
//! replaced (OpenCV's FFmpeg backend: the frame converted to BGR, then BGR → gray), frame by
//! frame on the same files: the bundled H.264 clip, what vservo's own writer makes (MPEG-4 in
//! MP4, MJPG in AVI) and clips ffmpeg encodes in other pixel formats (colour, full range, RGB,
//! 10 bits, gray). Equal frame counts, rates and times; the gray differs by the round trip's
//! rounding only. Prints the differences per clip.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

use std::path::{Path, PathBuf};
use std::process::Command;

use opencv::prelude::*;
use opencv::videoio;
use vservo::io::source::{FrameSource, VideoFile};
use vservo::io::video_writer::VideoSink;
use vservo::vision::image::GrayImage;

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vservo-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Every frame as OpenCV's backend reads it (BGR, then gray), with its time as the OpenCV
/// source took it: CAP_PROP_POS_MSEC, or the nominal rate where that is unusable (OpenCV gives
/// 0 for the frames the decoder hands out at the end of the file).
fn opencv_frames(path: &Path) -> (f64, f64, Vec<(f64, GrayImage)>) {
    let mut cap = videoio::VideoCapture::from_file(path.to_str().unwrap(), videoio::CAP_FFMPEG).unwrap();
    assert!(cap.is_opened().unwrap());
    let fps = cap.get(videoio::CAP_PROP_FPS).unwrap();
    let count = cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap();
    let mut m = opencv::core::Mat::default();
    let mut out: Vec<(f64, GrayImage)> = vec![];
    while cap.read(&mut m).unwrap() && !m.empty() {
        let mut g = GrayImage::new(0, 0, 0);
        vservo::io::image::gray_into(&m, &mut g).unwrap();
        let last = out.last().map_or(f64::NEG_INFINITY, |f| f.0);
        let mut t = cap.get(videoio::CAP_PROP_POS_MSEC).unwrap() / 1000.0;
        if !(t.is_finite() && t >= 0.0) || t <= last {
            t = (out.len() as f64 / if fps > 0.0 { fps } else { 30.0 }).max(last + 1e-6);
        }
        out.push((t, g));
    }
    (fps, count, out)
}

#[derive(Debug, Default)]
struct Diff {
    frames: usize,
    max: u8,
    differing: u64,
    pixels: u64,
    sum: u64,
}

fn compare(path: &Path) -> Diff {
    let (fps, count, want) = opencv_frames(path);
    let mut v = VideoFile::open(path).unwrap();
    let name = path.file_name().unwrap().to_string_lossy().to_string();
    assert!((v.fps() - fps).abs() < 1e-9, "{name}: fps {} against OpenCV's {fps}", v.fps());
    assert_eq!(v.len_hint(), (count > 0.0).then_some(count as u64), "{name}: frame count");
    let mut d = Diff::default();
    while let Some(f) = v.next_frame().unwrap() {
        let k = f.index as usize;
        let (t, g) = &want[k];
        assert!((f.time_secs - t).abs() < 1e-6, "{name}: frame {k} at {} s, OpenCV {t} s", f.time_secs);
        assert_eq!((f.image.width, f.image.height), (g.width, g.height), "{name}: frame {k}");
        for (&a, &b) in f.image.pixels.iter().zip(&g.pixels) {
            let e = a.abs_diff(b);
            d.max = d.max.max(e);
            d.differing += (e > 0) as u64;
            d.sum += e as u64;
        }
        d.pixels += g.pixels.len() as u64;
        d.frames += 1;
    }
    assert_eq!(d.frames, want.len(), "{name}: frames decoded");
    println!(
        "{name}: {} frames, gray against OpenCV's BGR → gray: max |Δ| {}, {:.3} % of pixels differ, mean |Δ| {:.4}",
        d.frames,
        d.max,
        100.0 * d.differing as f64 / d.pixels as f64,
        d.sum as f64 / d.pixels as f64
    );
    d
}

fn dataset() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/paper")
}

fn ffmpeg(out: &Path, source: &str, args: &[&str]) {
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "lavfi", "-i", source])
        .args(args)
        .arg(out)
        .output()
        .expect("ffmpeg");
    assert!(o.status.success(), "ffmpeg: {}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn the_luma_plane_is_the_bgr_round_trip_within_its_rounding() {
    // The bundled clip: H.264, limited range, gray content (the tag and its scene).
    let d = compare(&dataset().join("current.mp4"));
    assert!(d.max <= 1, "{d:?}");

    // vservo's own writer: MPEG-4 part 2 in MP4 and MJPG (full-range JPEG) in AVI.
    let dir = tmpdir("video-gray");
    for ext in ["mp4", "avi"] {
        let p = dir.join(format!("sink.{ext}"));
        let first = vservo::io::image::read_gray(&dataset().join("desired/desired_0000.png")).unwrap();
        let mut w = VideoSink::create(&p, 30.0, first.width, first.height).unwrap();
        for k in 0..20 {
            let img = vservo::io::image::read_gray(&dataset().join(format!("desired/desired_{k:04}.png"))).unwrap();
            w.write(&img).unwrap();
        }
        w.finish().unwrap();
        let d = compare(&p);
        assert!(d.max <= 1, "{ext}: {d:?}");
    }

    // Colour: the luma is what BGR → gray weighs (BT.601 both), but the round trip rounds
    // the colour channels and clips those out of gamut, and upsamples the chroma.
    let colour = "testsrc2=size=320x240:rate=25:duration=0.4";
    for (name, args) in [
        ("h264-yuv420p.mp4", &["-c:v", "libx264", "-pix_fmt", "yuv420p"][..]),
        ("mjpeg-yuvj422p.avi", &["-c:v", "mjpeg", "-pix_fmt", "yuvj422p"][..]),
        ("ffv1-yuv444p.mkv", &["-c:v", "ffv1", "-pix_fmt", "yuv444p"][..]),
    ] {
        let d = compare(&{
            let p = dir.join(name);
            ffmpeg(&p, colour, args);
            p
        });
        assert!(d.sum as f64 / d.pixels as f64 <= 1.0, "{name}: {d:?}");
    }
    // Gray content in the formats that go through libswscale (RGB, 10 bits) or none (gray),
    // losslessly coded: each also against the gray it was made from (the gray clip's frames).
    let gray = "testsrc2=size=320x240:rate=25:duration=0.4,format=gray";
    let mut truth = vec![];
    for (name, args) in [
        ("ffv1-gray.mkv", &["-c:v", "ffv1", "-pix_fmt", "gray"][..]),
        ("rgb24.avi", &["-c:v", "rawvideo", "-pix_fmt", "rgb24"][..]),
        ("ffv1-yuv420p10.mkv", &["-c:v", "ffv1", "-pix_fmt", "yuv420p10le"][..]),
    ] {
        let p = dir.join(name);
        ffmpeg(&p, gray, args);
        let d = compare(&p);
        // 10 bits: OpenCV's way reads about 1 level darker than the gray coded (below).
        assert!(d.max <= 2, "{name}: {d:?}");
        let mut v = VideoFile::open(&p).unwrap();
        let (mut sum, mut n) = (0i64, 0i64);
        while let Some(f) = v.next_frame().unwrap() {
            if truth.len() <= f.index as usize {
                truth.push(f.image);
                continue;
            }
            let t = &truth[f.index as usize];
            sum += f.image.pixels.iter().zip(&t.pixels).map(|(&a, &b)| a as i64 - b as i64).sum::<i64>();
            n += t.pixels.len() as i64;
        }
        if n > 0 {
            let mean = sum as f64 / n as f64;
            println!(
                "{name}: against the gray coded, mean Δ {mean:+.4} (and OpenCV's way against it, mean |Δ| {:.4})",
                d.sum as f64 / d.pixels as f64
            );
            assert!(mean.abs() < 0.1, "{name}: mean Δ {mean}");
        }
    }
}
