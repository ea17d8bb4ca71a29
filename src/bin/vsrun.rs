//! vsrun — run the adaptive visual servo tracking controller of Chen et al. (2005) on a
//! current image stream against a plan, streaming everything to Rerun and the commands as
//! JSON lines.

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use clap::{Parser, ValueEnum};
use vservo::cli::{self, bad, runtime, Failure};
use vservo::control::{Estimates, Gains};
use vservo::detect::{tag_bitmap, DetectorConfig, TagDetector};
use vservo::plan::Plan;
use vservo::run::{RunSettings, Runner};
use vservo::sim::render::{RenderSettings, Renderer};
use vservo::sim::{Configuration, Plant, Scenario};
use vservo::source::{FrameSource, ImageFolder, LiveCamera, Synthetic, Timing, VideoFile};
use vservo::viz;

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Config {
    /// Fixed camera, the target on the end-effector moves: (28)–(31).
    FixedCamera,
    /// Camera on the end-effector, the target is fixed: (47)–(49).
    CameraInHand,
}

#[derive(Parser, Debug)]
#[command(name = "vsrun", version, about = "Track a prerecorded desired image trajectory with the adaptive homography-based visual servo controller",
    long_about = "Track a prerecorded desired image trajectory (a plan from `vsplan fit`) with the adaptive \
homography-based visual servo controller of Chen, Dawson, Dixon and Behal (2005).\n\n\
Per frame: the tag's corners p_i, the homography G against the reference (15) and its decomposition, \
the errors e_v = p_e − p_ed (16) and e_ω = Θ − Θ_d (18), the commanded velocities (fixed camera: ω_e (28), \
v_e (29); camera-in-hand: ω_c (47), v_c (48)) and the adaptive estimates ẑ_1* (30)/(49), ŝ_1 (31).\n\n\
Exactly one source: --video, --images, --camera or --synthetic (which renders the plant's pose and \
closes the loop through images).")]
struct Args {
    /// The plan (from `vsplan fit`).
    #[arg(long)]
    plan: PathBuf,
    /// Current stream from a video file (times from the container).
    #[arg(long, group = "source")]
    video: Option<PathBuf>,
    /// Current stream from an image folder (times from --fps).
    #[arg(long, group = "source")]
    images: Option<PathBuf>,
    /// Live camera: index (0) or device (/dev/video0).
    #[arg(long, group = "source")]
    camera: Option<String>,
    /// Synthetic closed loop: render the target at the plant's pose from the paper's
    /// initial pose (54)–(55, corrected), move the plant with the commands.
    #[arg(long, group = "source")]
    synthetic: bool,
    /// Synthetic: also detect the tag up to this many pixels beyond the camera's bounds (a
    /// larger sensor with the same focal length; frames still show the camera's view). The
    /// paper's simulation has ideal features and no image boundary; 0 keeps the boundary.
    #[arg(long, default_value_t = 0)]
    margin: u32,
    /// Who moves.
    #[arg(long, value_enum, default_value = "fixed-camera")]
    config: Config,
    /// Gains: paper59 (noise-free), paper60 (noisy), in-hand, or a JSON file {k_v, k_omega, gamma1, gamma2}.
    #[arg(long)]
    gains: Option<String>,
    /// Gaussian noise on each measured corner coordinate, σ in pixels (the paper: 1).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// Third-order Butterworth low-pass on the corner coordinates, cutoff in rad/s (the paper: 10).
    #[arg(long)]
    filter: Option<f64>,
    /// Use the coarse R* = diag{1, −1, −1} in (5) instead of the plan's.
    #[arg(long)]
    coarse_r_star: bool,
    /// Limit on ‖v‖ (m/s).
    #[arg(long, default_value_t = f64::INFINITY)]
    v_max: f64,
    /// Limit on ‖ω‖ (rad/s).
    #[arg(long, default_value_t = f64::INFINITY)]
    omega_max: f64,
    /// Duration, seconds (synthetic: default the plan's length; others: stop early).
    #[arg(long)]
    duration: Option<f64>,
    /// Frame rate of --images and --synthetic.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Evaluate the feed-forward rates ṗ_ed, Θ̇_d this many frame periods after the frame
    /// (the command is held until the next frame: ½ is the hold's midpoint; 0 is the
    /// continuous-time law evaluated at the frame time).
    #[arg(long, default_value_t = 0.5)]
    ff_lead: f64,
    /// Initial estimate ẑ_1*(0) (the paper does not state it).
    #[arg(long, default_value_t = 0.0)]
    z1_star0: f64,
    /// Commands as JSON lines to this file ("-" for stdout).
    #[arg(long)]
    jsonl: Option<PathBuf>,
    /// Save the Rerun recording to this .rrd file.
    #[arg(long, conflicts_with_all = ["connect", "spawn"])]
    save: Option<PathBuf>,
    /// Stream to a running Rerun viewer (e.g. rerun+http://127.0.0.1:9876/proxy).
    #[arg(long)]
    connect: Option<String>,
    /// Spawn a Rerun viewer.
    #[arg(long)]
    spawn: bool,
    /// Rerun: frames of sources other than an MP4 video (H.264/H.265/AV1, logged as the video
    /// asset plus one frame reference per frame, never re-encoded) are logged as JPEG at most
    /// this often (per second of stream time; the default keeps every frame of a 30 fps
    /// stream); 0 logs no images. Overlays and signals are logged every frame regardless.
    #[arg(long, default_value_t = 30.0)]
    image_fps: f64,
    /// Seed for the corner noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn gains(spec: Option<&str>, config: Config) -> Result<Gains, Failure> {
    let g = match spec {
        None => match config {
            Config::FixedCamera => Gains::paper_noise_free(),
            Config::CameraInHand => Gains::camera_in_hand(),
        },
        Some(s) => match Gains::preset(s) {
            Some(g) => g,
            None => {
                let text = std::fs::read_to_string(s).map_err(|e| bad(anyhow::anyhow!("--gains {s:?}: not a preset (paper59, paper60, in-hand) nor a readable file: {e}")))?;
                serde_json::from_str(&text).map_err(|e| bad(anyhow::anyhow!("--gains {s}: {e}")))?
            }
        },
    };
    g.validate().map_err(bad)?;
    Ok(g)
}

/// Sums for the summary's RMS of ‖e_v(u,v)‖ (px) and ‖e_ω‖ (°).
#[derive(Default)]
struct ErrorRms {
    px2: f64,
    w2: f64,
    n: u64,
}

impl ErrorRms {
    fn add(&mut self, e_v: &nalgebra::Vector3<f64>, e_omega: &nalgebra::Vector3<f64>) {
        self.px2 += e_v.xy().norm_squared();
        self.w2 += e_omega.norm_squared();
        self.n += 1;
    }

    fn rms(&self) -> (f64, f64) {
        let n = self.n.max(1) as f64;
        ((self.px2 / n).sqrt(), (self.w2 / n).sqrt().to_degrees())
    }
}

fn run(a: Args) -> Result<(), Failure> {
    let start = Instant::now();
    if a.margin > 0 && !a.synthetic {
        return Err(bad(anyhow::anyhow!("--margin applies to --synthetic only")));
    }
    if a.margin > 4096 {
        return Err(bad(anyhow::anyhow!("--margin {} px is too large (at most 4096)", a.margin)));
    }
    let plan = Plan::load(&a.plan).map_err(bad)?;
    let g = gains(a.gains.as_deref(), a.config)?;
    if !(a.noise >= 0.0 && a.noise.is_finite()) {
        return Err(bad(anyhow::anyhow!("--noise must be ≥ 0, got {}", a.noise)));
    }
    if !(a.ff_lead.is_finite() && (0.0..=2.0).contains(&a.ff_lead)) {
        return Err(bad(anyhow::anyhow!("--ff-lead must be in [0, 2] frame periods, got {}", a.ff_lead)));
    }
    if !(a.image_fps >= 0.0 && a.image_fps.is_finite()) {
        return Err(bad(anyhow::anyhow!("--image-fps must be ≥ 0, got {}", a.image_fps)));
    }
    let configuration = match a.config {
        Config::FixedCamera => Configuration::FixedCamera,
        Config::CameraInHand => Configuration::CameraInHand,
    };
    let duration = a.duration.unwrap_or(plan.trajectory.end());
    // The synthetic source renders the paper's scenario (54)–(58) (the bundled datasets are
    // of it); its truth is compared with that scenario's desired trajectory.
    let scenario = Scenario { camera: plan.camera, ..Scenario::paper() };
    let mut source: Box<dyn FrameSource> = if let Some(v) = &a.video {
        Box::new(VideoFile::open(v).map_err(bad)?)
    } else if let Some(d) = &a.images {
        Box::new(ImageFolder::open(d, &Timing::Fps(a.fps)).map_err(bad)?)
    } else if let Some(c) = &a.camera {
        Box::new(LiveCamera::open(c).map_err(bad)?)
    } else if a.synthetic {
        let sc = &scenario;
        let bitmap = tag_bitmap(plan.tag.family, plan.tag.id).map_err(bad)?;
        let settings = RenderSettings { background_on_plane: configuration == Configuration::CameraInHand, ..Default::default() };
        let renderer = Renderer::new(plan.camera, bitmap, plan.tag.size_m, settings);
        Box::new(Synthetic::new(renderer, Plant::new(sc.initial, configuration), a.fps, duration).map_err(bad)?.with_margin(a.margin))
    } else {
        return Err(bad(anyhow::anyhow!("no source: pass one of --video, --images, --camera, --synthetic")));
    };
    let mut det = TagDetector::new(DetectorConfig { family: plan.tag.family, tag_id: plan.tag.id, ..Default::default() }).map_err(bad)?;
    let settings = RunSettings {
        configuration, gains: g, noise_sigma_px: a.noise, filter_cutoff_rad_s: a.filter,
        r_star_override: a.coarse_r_star.then(|| nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, -1.0, -1.0)))),
        v_max: a.v_max, omega_max: a.omega_max, seed: a.seed, initial_estimates: Estimates { z1_star: a.z1_star0, ..Default::default() },
        feedforward_lead: a.ff_lead,
    };
    let sink = if let Some(p) = &a.save { Some(viz::Sink::Save(p.clone())) } else if let Some(u) = &a.connect { Some(viz::Sink::Connect(u.clone())) } else if a.spawn { Some(viz::Sink::Spawn) } else { None };
    let rec = match &sink {
        Some(s) => Some(viz::open(s, false).map_err(runtime)?),
        None => None,
    };
    let video_asset = source.video_asset().map(|p| p.to_path_buf());
    if let Some(r) = &rec {
        viz::setup_run(r, &plan).map_err(runtime)?;
        if let Some(p) = &video_asset {
            viz::video_asset(r, p).map_err(runtime)?;
        }
    }
    let mut next_image_time = f64::NEG_INFINITY;
    let mut tracks = viz::CornerTracks::new((2.0 * a.fps.max(1.0)).round() as usize);
    let mut out: Option<Box<dyn Write>> = match &a.jsonl {
        Some(p) if p.as_os_str() == "-" => Some(Box::new(std::io::stdout())),
        Some(p) => Some(Box::new(std::io::BufWriter::new(std::fs::File::create(p).map_err(|e| bad(anyhow::anyhow!("{}: {e}", p.display())))?))),
        None => None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let s = stop.clone();
        let _ = ctrlc::set_handler(move || s.store(true, Ordering::SeqCst));
    }
    let mut runner = Runner::new(plan, settings);
    let (mut frames, mut lost) = (0u64, 0u64);
    let (mut measured, mut true_errors) = (ErrorRms::default(), ErrorRms::default());
    let mut last: Option<vservo::run::FrameRecord> = None;
    let progress = cli::progress(source.len_hint());
    while !stop.load(Ordering::SeqCst) {
        let fr = match source.next_frame() {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => return Err(runtime(e)),
        };
        if fr.time_secs > duration + 1e-9 {
            break;
        }
        let detection = match &fr.sensor {
            // Detected on the larger rendering: corners back into the camera's pixels.
            Some((big, m)) => det.detect(big).map_err(runtime)?.shifted_back(*m as f64, *m as f64),
            None => det.detect(&fr.image).map_err(runtime)?,
        };
        let (mut record, cmd) = runner.step(fr.index, fr.time_secs, &detection);
        if let Some(pose) = source.truth() {
            record.truth = scenario.tracking_truth(&pose, fr.time_secs);
            if let Some(tr) = &record.truth {
                true_errors.add(&tr.e_v, &tr.e_omega);
            }
        }
        source.feedback(&cmd);
        frames += 1;
        if record.status != "tracking" { lost += 1; }
        if let (Some(ev), Some(ew)) = (record.e_v, record.e_omega) {
            measured.add(&ev, &ew);
        }
        if let Some(r) = &rec {
            let pixels = if video_asset.is_some() {
                viz::Pixels::VideoFrame { time_secs: fr.time_secs }
            } else if a.image_fps > 0.0 && fr.time_secs >= next_image_time - 1e-9 {
                next_image_time = fr.time_secs.max(next_image_time) + 1.0 / a.image_fps;
                viz::Pixels::Encoded(vservo::source::encode_jpeg(&fr.image, 90).map_err(runtime)?)
            } else {
                viz::Pixels::Skip
            };
            viz::log_frame(r, pixels, &record).map_err(runtime)?;
            tracks.log(r, record.corners.as_deref()).map_err(runtime)?;
        }
        if let Some(o) = &mut out {
            serde_json::to_writer(&mut *o, &record).map_err(runtime)?;
            o.write_all(b"\n").map_err(runtime)?;
        }
        if let Some(p) = &progress { p.inc(1); }
        last = Some(record);
    }
    if let Some(p) = progress { p.finish_and_clear(); }
    if let Some(o) = &mut out { o.flush().map_err(runtime)?; }
    drop(rec);
    let secs = start.elapsed().as_secs_f64();
    let (fe_px, fe_w) = last.as_ref().and_then(|l| Some((l.e_v?.xy().norm(), l.e_omega?.norm()))).unwrap_or((f64::NAN, f64::NAN));
    let truth = if true_errors.n > 0 {
        let (ft_px, ft_w) = last.as_ref().and_then(|l| l.truth.as_ref()).map(|t| (t.e_v.xy().norm(), t.e_omega.norm())).unwrap_or((f64::NAN, f64::NAN));
        let (r_px, r_w) = true_errors.rms();
        format!("; truth: final |e_v(u,v)| = {ft_px:.3} px, |e_ω| = {:.3}°, RMS {r_px:.3} px, {r_w:.3}°", ft_w.to_degrees())
    } else {
        String::new()
    };
    let (rms_px, rms_w) = measured.rms();
    eprintln!(
        "vsrun: {frames} frames, {lost} lost{}; final |e_v(u,v)| = {fe_px:.3} px, |e_ω| = {:.3}°; RMS |e_v(u,v)| = {rms_px:.3} px, RMS |e_ω| = {rms_w:.3}°{truth}; {:.1} frames/s",
        if stop.load(Ordering::SeqCst) { " (interrupted)" } else { "" },
        fe_w.to_degrees(), frames as f64 / secs
    );
    Ok(())
}

fn main() {
    cli::exit_with("vsrun", run(Args::parse()))
}
