//! vsbench — the pieces of `scripts/bench.sh`: benchmark clips rendered by vservo's own
//! renderer, and the decode-only baseline (an OpenCV read loop) that vsrun is measured
//! against.

mod common;

use std::path::PathBuf;
use std::time::Instant;

/// `println!` through `common::say`: a closed or full standard output is no panic.
macro_rules! say {
    ($($t:tt)*) => { common::say(format_args!($($t)*)) };
}

use clap::{Parser, Subcommand, ValueEnum};
use common::{bad, runtime, Failure};
use opencv::prelude::*;
use opencv::videoio;
use vservo::core::target::TagFamily;
use vservo::io::dataset::{current_path, DatasetSpec};
use vservo::io::video_writer::VideoSink;
use vservo::sim::render::{Background, RenderSettings, Renderer};
use vservo::sim::Scenario;
use vservo::vision::bitmap::tag_bitmap;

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
    /// A scene scaled from the paper's for the any-scene study (scripts/gains_study.sh): the paper's camera scaled to the
    /// frame height, every position scaled by DEPTH / 3.7 m, a tag TAG metres wide. Writes
    /// OUT/plan.json (the desired corners projected exactly, 30 per second over 20 s) and
    /// OUT/start.txt (the paper's start pose scaled, for `vsrun --synthetic --start-pose`).
    Scene {
        out: PathBuf,
        /// Frame size, WIDTHxHEIGHT.
        #[arg(long, default_value = "512x512")]
        size: String,
        /// The start's distance, metres (the paper: 3.7).
        #[arg(long, default_value_t = 3.7)]
        depth: f64,
        /// The tag's border, metres (the paper: 0.2).
        #[arg(long, default_value_t = 0.2)]
        tag: f64,
    },
    /// Decode a video with OpenCV and nothing else; prints frames and frames/s.
    Decode { video: PathBuf },
    /// The corner study (docs/corners.md): tag36h11 renders degraded one way at a time (blur, a PSF off the
    /// pixel, bilinear texture sampling, JPEG, a Bayer sensor, shot and read noise,
    /// vignetting, ink spread, bent paper, a lit or dark surround, tags of 20–80 px), over
    /// random poses; prints per case the corner RMS of libapriltag's corners, of the edge
    /// fits, and of what vservo uses, against the printed corners' projections.
    Study {
        /// Poses per case.
        #[arg(long, default_value_t = 24)]
        poses: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Only the cases whose name contains this.
        #[arg(long)]
        only: Option<String>,
        /// Any of libapriltag's families (tag36h11, tagStandard41h12, tag25h9, …).
        #[arg(long, default_value = "tag36h11")]
        family: TagFamily,
    },
    /// Every tag of a family in still images, one JSON line per tag: libapriltag's corners
    /// (`library`), vservo's (`corners`) and which of them vservo used with the quality that
    /// chose it (`quality`). Corners are s_1..s_4 (the printed tag's bottom-right, then
    /// counter-clockwise as seen), pixel centres at integers. For scripts/corners_*.py.
    Corners {
        /// Image files (any format OpenCV reads; colour is converted to gray).
        #[arg(required = true)]
        images: Vec<PathBuf>,
        /// Any of libapriltag's families (tag36h11, tagStandard41h12, tag25h9, …).
        #[arg(long, default_value = "tag36h11")]
        family: TagFamily,
    },
}

fn parse_size(s: &str) -> Result<(u32, u32), Failure> {
    common::parse_pair(s, 16..=8192, "WIDTHxHEIGHT in pixels").map_err(|e| bad(anyhow::anyhow!("--size: {e}")))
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

/// A scaled scene's plan and start pose (see `Command::Scene`).
fn scene(out: PathBuf, size: &str, depth: f64, tag: f64) -> Result<(), Failure> {
    let (w, h) = parse_size(size)?;
    if !(depth.is_finite() && (0.01..=1000.0).contains(&depth) && tag.is_finite() && (0.001..=100.0).contains(&tag)) {
        return Err(bad(anyhow::anyhow!("--depth must be 0.01–1000 m and --tag 0.001–100 m")));
    }
    let sc = clip_scenario(w, h).scaled_scene(depth, tag);
    std::fs::create_dir_all(&out).map_err(|e| bad(anyhow::anyhow!("{}: {e}", out.display())))?;
    let plan = vservo::io::plan::projected(&sc, 30.0, 20.0).map_err(bad)?;
    plan.save(&out.join("plan.json")).map_err(runtime)?;
    let r = sc.initial.rotation.scaled_axis();
    let x = sc.initial.translation.vector;
    std::fs::write(out.join("start.txt"), format!("{},{},{},{},{},{}\n", r.x, r.y, r.z, x.x, x.y, x.z))
        .map_err(|e| runtime(anyhow::anyhow!("{}: {e}", out.display())))?;
    eprintln!("vsbench: {} — a {w}×{h} scene, tag {tag} m, start {depth} m away", out.display());
    Ok(())
}

fn decode(video: PathBuf) -> Result<(), Failure> {
    let t0 = Instant::now();
    if video.exists() && vservo::io::bag::looks_like_bag(&video) {
        // A bag's decoding: its storage read, CDR decoded, the image converted to gray.
        use vservo::io::source::FrameSource;
        let mut src = vservo::io::bag::BagSource::open(&video, None, false).map_err(bad)?;
        let mut n = 0u64;
        while let Some(f) = src.next_frame().map_err(runtime)? {
            src.recycle(f.image);
            n += 1;
        }
        let s = t0.elapsed().as_secs_f64();
        say!("{{\"frames\": {n}, \"seconds\": {s:.6}, \"frames_per_sec\": {:.2}}}", n as f64 / s);
        return Ok(());
    }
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
    say!("{{\"frames\": {n}, \"seconds\": {s:.6}, \"frames_per_sec\": {:.2}}}", n as f64 / s);
    Ok(())
}

/// One way of forming the image (the corner study).
#[derive(Clone, Copy)]
struct Case {
    name: &'static str,
    /// The border square's side, px (about).
    size_px: f64,
    sampling: vservo::sim::degrade::Sampling,
    psf: vservo::sim::degrade::Psf,
    ink_spread: f64,
    curvature: f64,
    surround: f64,
    vignette: f64,
    bayer: bool,
    /// Full well and read noise, electrons.
    noise: Option<(f64, f64)>,
    jpeg: Option<i32>,
}

const SHARP: Case = Case {
    name: "sharp (area-sampled)",
    size_px: 50.0,
    sampling: vservo::sim::degrade::Sampling::Area(12),
    psf: vservo::sim::degrade::Psf { sigma_px: 0.0, streak_px: 0.0 },
    ink_spread: 0.0,
    curvature: 0.0,
    surround: 128.0,
    vignette: 0.0,
    bayer: false,
    noise: None,
    jpeg: None,
};

fn study_cases() -> Vec<Case> {
    use vservo::sim::degrade::{Psf, Sampling};
    let blur = |s: f64| Psf { sigma_px: s, streak_px: 0.0 };
    let c = |name, f: &dyn Fn(&mut Case)| {
        let mut k = Case { name, ..SHARP };
        f(&mut k);
        k
    };
    vec![
        SHARP,
        c("blur σ 0.5 px", &|k| k.psf = blur(0.5)),
        c("blur σ 0.7 px", &|k| k.psf = blur(0.7)),
        c("blur σ 1.0 px", &|k| k.psf = blur(1.0)),
        c("blur σ 1.5 px", &|k| k.psf = blur(1.5)),
        c("blur σ 2.5 px", &|k| k.psf = blur(2.5)),
        c("PSF off the pixel (σ 0.7 + 1.5 px streak)", &|k| k.psf = Psf { sigma_px: 0.7, streak_px: 1.5 }),
        c("bilinear texture, one texel a cell", &|k| k.sampling = Sampling::BilinearTexture),
        c("bilinear texture, one texel a cell, + blur σ 0.7", &|k| {
            k.sampling = Sampling::BilinearTexture;
            k.psf = blur(0.7)
        }),
        c("JPEG 90", &|k| k.jpeg = Some(90)),
        c("JPEG 75", &|k| k.jpeg = Some(75)),
        c("JPEG 50", &|k| k.jpeg = Some(50)),
        c("Bayer RGGB, bilinear demosaic", &|k| k.bayer = true),
        c("shot + read noise (2000 e⁻, 5 e⁻)", &|k| k.noise = Some((2000.0, 5.0))),
        c("low light (300 e⁻, 8 e⁻)", &|k| k.noise = Some((300.0, 8.0))),
        c("vignetting 0.5", &|k| k.vignette = 0.5),
        c("ink spread 0.1 cell", &|k| k.ink_spread = 0.1),
        c("ink spread 0.25 cell", &|k| k.ink_spread = 0.25),
        c("ink spread 0.25 cell + blur σ 0.7", &|k| {
            k.ink_spread = 0.25;
            k.psf = blur(0.7)
        }),
        c("ink spread 0.25 cell + blur σ 0.7, surround as paper", &|k| {
            k.ink_spread = 0.25;
            k.psf = blur(0.7);
            k.surround = 235.0
        }),
        c("paper bent (sag 1 mm over 0.2 m)", &|k| k.curvature = 0.2),
        c("paper bent (sag 4 mm over 0.2 m)", &|k| k.curvature = 0.8),
        c("lit surround (250)", &|k| k.surround = 250.0),
        c("dark surround (25)", &|k| k.surround = 25.0),
        c("tag 20 px", &|k| k.size_px = 20.0),
        c("tag 30 px", &|k| k.size_px = 30.0),
        c("tag 80 px", &|k| k.size_px = 80.0),
        c("tag 20 px, blur σ 1.0", &|k| {
            k.size_px = 20.0;
            k.psf = blur(1.0)
        }),
        c("camera: blur 0.8, Bayer, noise, vignetting, JPEG 85", &|k| {
            k.psf = blur(0.8);
            k.bayer = true;
            k.noise = Some((2000.0, 5.0));
            k.vignette = 0.3;
            k.jpeg = Some(85)
        }),
    ]
}

fn study(poses: usize, seed: u64, only: Option<&str>, family: TagFamily) -> Result<(), Failure> {
    use vservo::sim::degrade::{bayer, quantise, random_pose, sensor_noise, study_camera, vignette, Print};
    use vservo::vision::detect::{DetectorConfig, TagDetector};
    use vservo::vision::tag::Detection;
    let camera = study_camera();
    let (w, h) = (640usize, 480usize);
    let bitmap = tag_bitmap(family, 0).map_err(bad)?;
    let config = DetectorConfig { family, ..Default::default() };
    let mut lib = TagDetector::new(DetectorConfig { subpixel_edges: false, ..config.clone() }).map_err(bad)?;
    let mut ours = TagDetector::new(config).map_err(bad)?;
    say!(
        "{:<52} | {:>9} | {:>9} | {:>9} | {:>5} | {:>5} | {:>6} | {:>6} | {:>15} | {:>8}",
        format!("case ({family}, 640×480, f 700 px)"),
        "library",
        "edge fit",
        "vservo",
        "found",
        "fits",
        "blur",
        "resid.",
        "inner edges L/V",
        "fit out."
    );
    // Cases both detectors find, and those where vservo's corners are at or below libapriltag's.
    let (mut both, mut at_or_below) = (0usize, 0usize);
    for case in study_cases().into_iter().filter(|c| only.is_none_or(|o| c.name.contains(o))) {
        let print = Print {
            ink_spread_cells: case.ink_spread,
            curvature_per_m: case.curvature,
            surround: case.surround,
            ..Print::tag(bitmap.clone(), 0.2)
        };
        let mut rng = vservo::core::rng::Rng::new(seed);
        let (mut se_lib, mut se_fit, mut se_ours, mut n, mut n_fit, mut found) =
            (0.0, 0.0, 0.0, 0usize, 0usize, 0usize);
        let (mut blurs, mut resid) = (Vec::new(), Vec::new());
        let (mut inner_lib, mut inner_ours) = ((0.0, 0usize), (0.0, 0usize));
        let mut out_fit = 0.0;
        for _ in 0..poses {
            let pose = random_pose(&mut rng, &camera, 0.2, case.size_px, 40f64.to_radians());
            let Some(truth) = print.corners_in_image(&camera, &pose) else { continue };
            let shift = case.psf.centroid();
            let mut buf = print.render(&camera, &pose, case.sampling);
            case.psf.apply(&mut buf, w, h);
            if case.vignette > 0.0 {
                vignette(&mut buf, w, h, case.vignette);
            }
            if case.bayer {
                bayer(&mut buf, w, h, [0.55, 1.0, 0.75]);
            }
            if let Some((well, read)) = case.noise {
                sensor_noise(&mut buf, well, read, &mut rng);
            }
            let mut img = quantise(&buf, w, h);
            if let Some(q) = case.jpeg {
                img = vservo::io::image::jpeg_round_trip(&img, q).map_err(runtime)?;
            }
            let (Detection::Found(a), Detection::Found(b)) =
                (lib.detect(&img).map_err(runtime)?, ours.detect(&img).map_err(runtime)?)
            else {
                continue;
            };
            found += 1;
            let err = |p: &nalgebra::Point2<f64>| {
                truth.iter().map(|t| (p - (t.coords + shift)).coords.norm_squared()).fold(f64::INFINITY, f64::min)
            };
            se_lib += a.corners.iter().map(err).sum::<f64>();
            se_ours += b.corners.iter().map(err).sum::<f64>();
            // The edge fits' error along the tag's diagonals (+: outwards), to tell a bias
            // from scatter.
            let centre = truth.iter().fold(nalgebra::Vector2::zeros(), |a, t| a + t.coords) / 4.0;
            if let Some(q) = &b.quality {
                for p in &q.fitted {
                    let t = truth.iter().min_by(|x, y| (p - *x).norm().total_cmp(&(p - *y).norm())).unwrap();
                    out_fit += (p.coords - (t.coords + shift)).dot(&(t.coords - centre).normalize());
                }
            }
            n += 4;
            // The photos' truth-free check on the same images (scripts/corners_photos.sh): the
            // RMS offset of the border's inner edges from each corner set's prediction.
            for (c, acc) in [(&a.corners, &mut inner_lib), (&b.corners, &mut inner_ours)] {
                let d = vservo::vision::edge_check::inner_edge_offsets(
                    &img,
                    c,
                    &bitmap.cells,
                    bitmap.total_width as usize,
                    bitmap.width_at_border as usize,
                );
                acc.0 += d.iter().map(|x| x * x).sum::<f64>();
                acc.1 += d.len();
            }
            if let Some(q) = &b.quality {
                blurs.push(q.fit.blur_px);
                resid.push(q.fit.residual_px);
                se_fit += q.fitted.iter().map(err).sum::<f64>();
                n_fit += 4;
            }
        }
        let med = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        let rms = |s: f64, n: usize| if n > 0 { format!("{:.4}", (s / n as f64).sqrt()) } else { "–".into() };
        if n > 0 {
            both += 1;
            at_or_below += (se_ours <= se_lib) as usize;
        }
        say!(
            "{:<52} | {:>9} | {:>9} | {:>9} | {:>5} | {:>5} | {:>6.3} | {:>6.3} | {:>15} | {:>+8.4}",
            case.name,
            rms(se_lib, n),
            rms(se_fit, n_fit),
            rms(se_ours, n),
            found,
            n_fit / 4,
            med(&mut blurs),
            med(&mut resid),
            format!("{} / {}", rms(inner_lib.0, inner_lib.1), rms(inner_ours.0, inner_ours.1)),
            out_fit / n_fit.max(1) as f64
        );
    }
    say!("{family}: vservo's corners at or below libapriltag's in {at_or_below} of the {both} cases both find");
    Ok(())
}

fn corners(images: &[PathBuf], family: TagFamily) -> Result<(), Failure> {
    use vservo::vision::detect::{DetectorConfig, TagDetector};
    let config = DetectorConfig { family, ..Default::default() };
    let mut refined = TagDetector::new(config.clone()).map_err(bad)?;
    let mut library = TagDetector::new(DetectorConfig { subpixel_edges: false, ..config }).map_err(bad)?;
    let xy = |c: &[nalgebra::Point2<f64>; 4]| c.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>();
    for path in images {
        let img = vservo::io::image::read_gray(path).map_err(bad)?;
        let (ours, _) = refined.detect_all(&img).map_err(runtime)?;
        let (theirs, _) = library.detect_all(&img).map_err(runtime)?;
        for t in &ours {
            // The same tag in libapriltag's list: of the same id (a photo may show one id many
            // times), the nearest.
            let apart = |l: &&vservo::vision::tag::TagCorners| {
                l.corners.iter().zip(&t.corners).map(|(a, b)| (a - b).norm()).sum::<f64>()
            };
            let Some(lib) = theirs.iter().filter(|l| l.id == t.id).min_by(|a, b| apart(a).total_cmp(&apart(b))) else {
                continue;
            };
            // Where each corner set puts the border's inner edges, against the image's.
            let bitmap = tag_bitmap(family, t.id).map_err(bad)?;
            let check = |c: &[nalgebra::Point2<f64>; 4]| {
                let d = vservo::vision::edge_check::inner_edge_offsets(
                    &img,
                    c,
                    &bitmap.cells,
                    bitmap.total_width as usize,
                    bitmap.width_at_border as usize,
                );
                let n = d.len().max(1) as f64;
                let mean = d.iter().sum::<f64>() / n;
                serde_json::json!({
                    "points": d.len(),
                    "rms_px": (d.iter().map(|x| x * x).sum::<f64>() / n).sqrt(),
                    "mean_px": mean,
                })
            };
            let line = serde_json::json!({
                "image": path.display().to_string(),
                "family": family.name(),
                "id": t.id,
                "decision_margin": t.decision_margin,
                "library": xy(&lib.corners),
                "corners": xy(&t.corners),
                "refined": t.refined,
                "quality": t.quality,
                "inner_edges": {"library": check(&lib.corners), "corners": check(&t.corners)},
            });
            say!("{line}");
        }
    }
    Ok(())
}

fn main() {
    let a = Args::parse();
    let r = match a.command {
        Command::Clip { out, size, scene, seconds, fps } => clip(out, &size, scene, seconds, fps),
        Command::Decode { video } => decode(video),
        Command::Plan { out, size } => plan(out, &size),
        Command::Scene { out, size, depth, tag } => scene(out, &size, depth, tag),
        Command::Corners { images, family } => corners(&images, family),
        Command::Study { poses, seed, only, family } => study(poses, seed, only.as_deref(), family),
    };
    common::exit_with("vsbench", r)
}
