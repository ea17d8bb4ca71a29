//! vsbench — the pieces of `scripts/bench.sh`: benchmark clips rendered by vservo's own
//! renderer, and the decode-only baseline (an OpenCV read loop) that vsrun is measured
//! against.

use std::path::PathBuf;
use std::time::Instant;

use clap::{Parser, Subcommand, ValueEnum};
use opencv::prelude::*;
use opencv::videoio;
use vservo::core::target::TagFamily;
use vservo::io::dataset::{current_path, DatasetSpec};
use vservo::io::source::VideoSink;
use vservo::run::cli::{bad, runtime, Failure};
use vservo::sim::render::{Background, RenderSettings, Renderer};
use vservo::sim::Scenario;
use vservo::vision::detect::tag_bitmap;

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Scene {
    /// A uniform gray background.
    Plain,
    /// Sharp-edged clutter of every gray level behind the tag (as a real scene has).
    Clutter,
}

#[derive(Parser, Debug)]
#[command(name = "vsbench", version, about = "Benchmark clips and the decode-only baseline (used by scripts/bench.sh)")]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// A plan for the clips of one size (their camera, the desired corners projected
    /// exactly): what vsrun needs to run on them.
    Plan {
        out: PathBuf,
        /// Frame size, WIDTHxHEIGHT.
        #[arg(long, default_value = "512x512")]
        size: String,
    },
    /// Render a clip of tag36h11:0 (0.2 m) moving as the bundled dataset's current stream
    /// does (the paper's scenario (53)–(58)), seen by the paper's camera scaled to the frame
    /// height, written as H.264 MP4 (or MJPG .avi).
    Clip {
        out: PathBuf,
        /// Frame size, WIDTHxHEIGHT.
        #[arg(long, default_value = "512x512")]
        size: String,
        #[arg(long, value_enum, default_value = "plain")]
        scene: Scene,
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
    },
    /// Decode a video with OpenCV and nothing else; prints frames and frames/s.
    Decode { video: PathBuf },
}

fn parse_size(s: &str) -> Result<(u32, u32), Failure> {
    let (w, h) =
        s.split_once(['x', 'X']).ok_or_else(|| bad(anyhow::anyhow!("--size: expected WIDTHxHEIGHT, got {s:?}")))?;
    let p = |v: &str| v.trim().parse::<u32>().ok().filter(|&n| (16..=8192).contains(&n));
    match (p(w), p(h)) {
        (Some(w), Some(h)) => Ok((w, h)),
        _ => Err(bad(anyhow::anyhow!("--size: each side must be 16..8192 pixels, got {s:?}"))),
    }
}

fn clip(out: PathBuf, size: &str, scene: Scene, seconds: f64, fps: f64) -> Result<(), Failure> {
    let (w, h) = parse_size(size)?;
    if !(seconds > 0.0 && seconds.is_finite() && fps > 0.0 && fps.is_finite()) {
        return Err(bad(anyhow::anyhow!("--seconds and --fps must be positive")));
    }
    let scenario = clip_scenario(w, h);
    let camera = scenario.camera;
    let spec = DatasetSpec {
        scenario,
        family: TagFamily::Tag36h11,
        tag_id: 0,
        tag_size_m: 0.2,
        fps,
        duration_secs: seconds,
        approach_secs: 2.0,
        board: None,
    };
    let background = match scene {
        Scene::Plain => Background::Plain(150),
        Scene::Clutter => Background::Clutter(7),
    };
    let bitmap = tag_bitmap(TagFamily::Tag36h11, 0).map_err(runtime)?;
    let mut r = Renderer::new(camera, bitmap, 0.2, RenderSettings { background, ..Default::default() });
    let mut sink = VideoSink::create(&out, fps, w, h).map_err(bad)?;
    let n = (seconds * fps).round() as usize;
    let mut img = vservo::vision::image::GrayImage::new(0, 0, 0);
    for f in 0..n {
        r.render_into(&current_path(&spec, f as f64 / fps), &mut img);
        sink.write(&img).map_err(runtime)?;
    }
    sink.finish().map_err(runtime)?;
    eprintln!("vsbench: {} — {n} frames {w}×{h}, {scene:?}", out.display());
    Ok(())
}

/// The paper's scenario seen by the paper's camera scaled to the frame height, then widened
/// about its centre: the camera of a `clip` of that size.
fn clip_scenario(w: u32, h: u32) -> Scenario {
    let paper = Scenario::paper();
    let k = h as f64 / paper.camera.height_px as f64;
    let mut scenario = paper.scaled_camera(k);
    let camera = &mut scenario.camera;
    camera.u0_px += (w as f64 - camera.width_px as f64) / 2.0;
    camera.width_px = w;
    camera.height_px = h;
    scenario
}

/// A plan for the clips of one size: the desired corners projected exactly (30 per second
/// over 20 s), fitted as `vsplan fit` fits detected ones.
fn plan(out: PathBuf, size: &str) -> Result<(), Failure> {
    let (w, h) = parse_size(size)?;
    let plan = vservo::io::plan::projected(&clip_scenario(w, h), 30.0, 20.0).map_err(runtime)?;
    plan.save(&out).map_err(runtime)?;
    eprintln!("vsbench: {} — a plan for {w}×{h} clips", out.display());
    Ok(())
}

fn decode(video: PathBuf) -> Result<(), Failure> {
    let t0 = Instant::now();
    let mut cap = videoio::VideoCapture::from_file(&video, videoio::CAP_FFMPEG).map_err(runtime)?;
    if !cap.is_opened().unwrap_or(false) {
        return Err(bad(anyhow::anyhow!("{}: cannot open as video", video.display())));
    }
    let mut m = opencv::core::Mat::default();
    let mut n = 0u64;
    while cap.read(&mut m).map_err(runtime)? && !m.empty() {
        n += 1;
    }
    let s = t0.elapsed().as_secs_f64();
    println!("{{\"frames\": {n}, \"seconds\": {s:.6}, \"frames_per_sec\": {:.2}}}", n as f64 / s);
    Ok(())
}

fn main() {
    let a = Args::parse();
    let r = match a.command {
        Command::Clip { out, size, scene, seconds, fps } => clip(out, &size, scene, seconds, fps),
        Command::Decode { video } => decode(video),
        Command::Plan { out, size } => plan(out, &size),
    };
    vservo::run::cli::exit_with("vsbench", r)
}
