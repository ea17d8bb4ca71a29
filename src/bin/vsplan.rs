//! vsplan — turn a folder of prerecorded desired images into a plan for `vsrun`
//! (the desired trajectory of Chen et al. 2005, Remark 3), or generate a dataset.

mod common;

use std::path::{Path, PathBuf};
use std::time::Instant;

/// `println!` through `common::say`: a closed or full standard output is no panic.
macro_rules! say {
    ($($t:tt)*) => { common::say(format_args!($($t)*)) };
}

use clap::{Parser, Subcommand};
use common::{bad, runtime, Failure};
use nalgebra::Vector3;
use vservo::core::desired::Smoothing;
use vservo::io::image;
use vservo::io::plan::RStarSource;
use vservo::io::source::{self, FrameSource};
use vservo::run::desired::{DesiredError, FitInputs, FolderFit, Recording, ResolvedInputs};

#[derive(Parser, Debug)]
#[command(
    name = "vsplan",
    version,
    allow_negative_numbers = true,
    about = "Fit a visual-servo tracking plan from prerecorded desired images",
    long_about = "Fit a visual-servo tracking plan from prerecorded desired images.\n\n\
For each desired image the tag's four border corners p_di are detected, the projective homography G_d \
against the reference image (15) is computed and decomposed into (α_di, R̄_d, x̄_hd, n*), the solution \
is chosen by the known normal n* and by continuity, and the signals p_ed = [u_d1, v_d1, −ln α_d1] (17) \
and Θ_d = u_d θ_d (19) are fitted with cubic smoothing splines (Remark 3) for the feed-forward terms \
ṗ_ed, Θ̇_d of (28)–(31): the weight of each is set from the samples' own noise, so the derivatives do not \
differentiate detection noise; --interpolate passes through every sample instead (not-a-knot, as the \
paper's MATLAB `spline`)."
)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Fit a plan from a folder of desired images.
    Fit(FitArgs),
    /// Render a dataset (reference, desired sequence, current video, ground truth) with vservo's renderer.
    Dataset(DatasetArgs),
    /// Teach by showing: record a desired image sequence from a camera or a video file (the
    /// frames as PNG with timestamps.txt, the format `vsplan fit` reads), printing whether
    /// the tag is found as you move it along the desired path. Ends at the source's end, on
    /// Ctrl-C / SIGTERM, or after --duration.
    Record(RecordArgs),
    /// Calibrate a camera from views of a board (OpenCV calib3d): writes an OpenCV
    /// FileStorage YAML (camera_matrix, distortion_coefficients, image_width, image_height,
    /// avg_reprojection_error) that `--camera` and `vsplan fit` read. Move the board over the
    /// whole image, tilted, in 15–30 views.
    Calibrate(CalibrateArgs),
    /// Write a board file for a ROWSxCOLS grid of tags (several tags on one plane: more points,
    /// a better homography). `vsplan fit --board FILE` uses it; O_1 is the first tag's s_1
    /// (its bottom-right border corner; the top-left tag's).
    Board(BoardArgs),
    /// Write a tag as printed, its white margin included, to a PNG: to print (scale it so that
    /// the border square is --tag-size across: the black border of tag16h5/25h9/36h11, the
    /// white ring's outer edge of the others) or to texture a simulator's target with.
    Tag(TagArgs),
}

#[derive(clap::Args, Debug)]
struct TagArgs {
    /// The tag, FAMILY:ID (e.g. tag36h11:0, tagCircle21h7:3).
    #[arg(value_parser = common::parse_tag)]
    tag: (vservo::core::target::TagFamily, u32),
    /// Pixels per cell of the tag (tag36h11: 10 cells across with the margin, the black border
    /// 8 of them; tagStandard41h12: 11 with the margin, the border square 5).
    #[arg(long, default_value_t = 32)]
    cell_px: u32,
    #[arg(short, long, default_value = "tag.png")]
    output: PathBuf,
}

#[derive(clap::Args, Debug)]
struct BoardArgs {
    /// Grid size, ROWSxCOLS (e.g. 2x2).
    grid: String,
    /// Edge of each tag's border square (the black border of tag16h5/25h9/36h11, the white
    /// ring's outer edge of the others), metres.
    #[arg(long)]
    tag_size: f64,
    /// Between neighbouring tags' border squares, metres (default: what lies beyond the square
    /// in the printed tag on both sides: two cells for tag36h11, its white margin; six for
    /// tagStandard41h12, its data bits and margin. Whole cells keep the board renderable).
    #[arg(long)]
    gap: Option<f64>,
    #[arg(long, default_value = "tag36h11")]
    family: vservo::core::target::TagFamily,
    /// Id of the top-left tag; the others follow row by row.
    #[arg(long, default_value_t = 0)]
    first_id: u32,
    #[arg(short, long, default_value = "board.json")]
    output: PathBuf,
}

#[derive(clap::Args, Debug)]
struct CalibrateArgs {
    /// Folder of images of the board.
    images_dir: PathBuf,
    /// The board: chessboard:COLSxROWS:SQUARE_M (inner corners, square side in metres) or
    /// circles:COLSxROWS:SPACING_M (a symmetric circle grid).
    #[arg(long, value_parser = |s: &str| s.parse::<vservo::io::calibrate::Board>())]
    board: vservo::io::calibrate::Board,
    /// Output camera file (YAML; .xml or .json for those formats).
    #[arg(short, long, default_value = "camera.yml")]
    output: PathBuf,
}

#[derive(clap::Args, Debug)]
struct RecordArgs {
    /// A camera (index, e.g. 0, or a device, e.g. /dev/video0), a video file, a rosbag2 (a bag
    /// folder with metadata.yaml, or one .mcap or .db3 file: its image topic, timed by the
    /// stamps), or "-": a YUV4MPEG2 stream on standard input (a simulator, `ffmpeg -f
    /// yuv4mpegpipe`), frame k at k / rate unless its FRAME header says `XTIME=<seconds>`.
    source: String,
    /// A bag's image topic; default: its only sensor_msgs/Image or CompressedImage topic.
    #[arg(help_heading = "Recording", long, value_name = "TOPIC")]
    bag_topic: Option<String>,
    /// Output folder (created; must not hold images already).
    out_dir: PathBuf,
    /// The tag to look for, FAMILY:ID.
    #[arg(help_heading = "Recording", long, default_value = "tag36h11:0", value_parser = common::parse_tag)]
    tag: (vservo::core::target::TagFamily, u32),
    /// Stop after this many seconds of stream time.
    #[arg(help_heading = "Recording", long)]
    duration: Option<f64>,
    /// Also save frame N (0: the first) as reference.png beside the output folder (in its
    /// parent, where `vsplan fit` looks for it, as in datasets/paper). Never overwrites.
    #[arg(help_heading = "Recording", long)]
    reference: Option<u64>,
    /// Show the recording live in a running Rerun viewer (e.g. rerun+http://127.0.0.1:9876/proxy;
    /// start one with `rerun`): the frames, the tag's outline when found, found or not over
    /// time. Checked at the start: when nothing listens there, a warning and no view.
    #[arg(help_heading = "Live view (Rerun)", long, conflicts_with_all = ["save", "spawn"])]
    connect: Option<String>,
    /// Spawn a Rerun viewer for the live view.
    #[arg(help_heading = "Live view (Rerun)", long, conflicts_with = "save")]
    spawn: bool,
    /// Save the same view to an .rrd file.
    #[arg(help_heading = "Live view (Rerun)", long)]
    save: Option<PathBuf>,
    /// Frames shown per second of stream time in the view (the outline and the found series
    /// are logged every frame).
    #[arg(help_heading = "Live view (Rerun)", long, default_value_t = 10.0)]
    view_fps: f64,
}

#[derive(clap::Args, Debug)]
struct FitArgs {
    /// Folder of desired images (PNG, JPEG, PGM, BMP, TIFF), in natural name order; or a
    /// rosbag2 recording (a bag folder with metadata.yaml, or one .mcap or .db3 file): its
    /// image topic's frames, timed by their stamps, the camera from its CameraInfo unless
    /// --camera is given (then checked against it).
    desired_dir: PathBuf,
    /// A bag's image topic; default: its only sensor_msgs/Image or CompressedImage topic.
    #[arg(help_heading = "Inputs", long, value_name = "TOPIC")]
    bag_topic: Option<String>,
    /// The reference image (p_i*, the pose F*). Default: a `reference.*` in the folder or its
    /// parent, else the first image.
    #[arg(help_heading = "Inputs", long)]
    reference: Option<PathBuf>,
    /// Camera file, told apart by content: vservo JSON (fu_px, fv_px, u0_px, v0_px,
    /// skew_angle_rad, width_px, height_px[, distortion_coefficients]), OpenCV FileStorage
    /// YAML/XML/JSON (camera_matrix, distortion_coefficients, image_width, image_height) or
    /// ROS camera_info YAML. Corners are undistorted with its coefficients. Default:
    /// camera.{json,yml,yaml,xml} in the folder or its parent.
    #[arg(help_heading = "Inputs", long)]
    camera: Option<PathBuf>,
    /// Tag as FAMILY:ID; families: tag16h5, tag25h9, tag36h11, tagCircle21h7, tagCircle49h12,
    /// tagCustom48h12, tagStandard41h12, tagStandard52h13 (libapriltag's names).
    #[arg(help_heading = "Target", long, default_value = "tag36h11:0", value_parser = common::parse_tag)]
    tag: (vservo::core::target::TagFamily, u32),
    /// A board of several tags (a file from `vsplan board`, or written by hand): every tag of
    /// it seen in an image enters the homography; --tag and --tag-size are then the board's.
    #[arg(help_heading = "Target", long, conflicts_with_all = ["tag", "tag_size"])]
    board: Option<PathBuf>,
    /// Edge of the tag's border square, metres (the paper's target: 0.2): the outer black border
    /// of tag16h5, tag25h9 and tag36h11; for the circle, standard and custom families the white
    /// ring's outer edge (their data bits lie outside it).
    #[arg(help_heading = "Target", long, default_value_t = 0.2)]
    tag_size: f64,
    /// Frame rate of the desired images (times t_k = k / fps).
    #[arg(help_heading = "Inputs", long, conflicts_with = "timestamps")]
    fps: Option<f64>,
    /// Timestamps file: lines "t" or "name t" (seconds). Default: timestamps.txt in the folder if present, else --fps 30.
    #[arg(help_heading = "Inputs", long)]
    timestamps: Option<PathBuf>,
    /// R* (57), row-major 9 numbers. Default: estimated from the reference image by planar PnP with --tag-size.
    #[arg(help_heading = "Reference pose", long, value_parser = common::parse_rotation, conflicts_with = "r_star_rotvec", allow_hyphen_values = true)]
    r_star: Option<nalgebra::Rotation3<f64>>,
    /// R* as a rotation vector uθ (radians), "x,y,z".
    #[arg(help_heading = "Reference pose", long, value_parser = common::parse_vec3, allow_hyphen_values = true)]
    r_star_rotvec: Option<[f64; 3]>,
    /// Interpolate the samples (the paper's MATLAB `spline`) instead of smoothing them.
    /// Default: smoothing splines whose weight is set from the samples' own noise, so that
    /// the feed-forward derivatives ṗ_ed, Θ̇_d do not differentiate measurement noise.
    #[arg(help_heading = "Splines", long)]
    interpolate: bool,
    /// Output plan file.
    #[arg(help_heading = "Output", short, long, default_value = "plan.json")]
    output: PathBuf,
    /// Also record the plan to a Rerun .rrd file (images, corners, samples and splines).
    #[arg(help_heading = "Output", long)]
    save: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
struct DatasetArgs {
    /// Output folder.
    out: PathBuf,
    /// Camera scale: 1 = the paper's 512×512 camera (52); 4 = a 2048×2048 camera with 4× focal
    /// length (the 0.2 m tag spans ~250 px).
    #[arg(help_heading = "Camera", long, default_value_t = 1.0)]
    scale: f64,
    #[arg(help_heading = "Target", long, default_value = "tag36h11:0", value_parser = common::parse_tag)]
    tag: (vservo::core::target::TagFamily, u32),
    #[arg(help_heading = "Trajectory", long, default_value_t = 30.0)]
    fps: f64,
    #[arg(help_heading = "Trajectory", long, default_value_t = 20.0)]
    duration: f64,
    /// Render through a lens: OpenCV's distortion coefficients k1,k2,p1,p2[,k3[,k4,k5,k6]]
    /// (e.g. -0.3,0.12,0,0), written into camera.json. Ground truth stays in ideal pinhole terms.
    #[arg(help_heading = "Camera", long, value_name = "K1,K2,P1,P2[,...]")]
    distortion: Option<String>,
    /// Render a board of several tags (a `vsplan board` file) instead of the one tag.
    #[arg(help_heading = "Target", long, conflicts_with = "tag")]
    board: Option<PathBuf>,
}

fn fit(a: FitArgs) -> Result<(), Failure> {
    let start = Instant::now();
    if !(a.tag_size.is_finite() && a.tag_size > 0.0) {
        return Err(bad(anyhow::anyhow!("--tag-size must be positive, got {}", a.tag_size)));
    }
    let inputs = FitInputs {
        input: a.desired_dir.clone(),
        bag_topic: a.bag_topic.clone(),
        fps: a.fps,
        timestamps: a.timestamps.clone(),
        camera: a.camera.clone(),
        reference: a.reference.clone(),
    };
    let ResolvedInputs { frames, camera, reference, notes } = inputs.resolve().map_err(bad)?;
    for n in notes {
        match n.strip_prefix("warning: ") {
            Some(w) => eprintln!("vsplan: warning: {w}"),
            None => say!("vsplan: {n}"),
        }
    }
    let board = match &a.board {
        Some(p) => Some(common::read_board(p)?),
        None => None,
    };
    let job = FolderFit {
        frames,
        camera,
        tag: a.tag,
        tag_size_m: a.tag_size,
        board,
        reference,
        r_star: a.r_star.or(a.r_star_rotvec.map(|v| vservo::core::geometry::so3::exp(&Vector3::from(v)))),
        smoothing: if a.interpolate { Smoothing::Interpolate } else { Smoothing::Auto },
    };
    let mut progress = None;
    let plan = job
        .run(|n| match n {
            Some(n) => progress = common::progress(Some(n)),
            None => {
                if let Some(p) = &progress {
                    p.inc(1)
                }
            }
        })
        .map_err(|e| match e {
            DesiredError::Plan(_) => runtime(e),
            e => bad(e),
        })?;
    if let Some(p) = progress {
        p.finish_and_clear();
    }
    plan.save(&a.output).map_err(runtime)?;
    let r = &plan.residuals;
    // The noise σ comes from third differences: it needs 4 samples.
    let sigma = if plan.samples.len() >= 4 {
        // Where the noise varies along the path (core::spline::local_noise_weights).
        let varying = |r: &[vservo::core::spline::SmoothingReport]| {
            let worst = r.iter().max_by(|a, b| a.noise_max_ratio.total_cmp(&b.noise_max_ratio))?;
            (worst.noisier_fraction > 0.0).then(|| {
                format!(
                    " (up to {:.1}× that in places: {:.0} % of the samples weighted down)",
                    worst.noise_max_ratio,
                    100.0 * worst.noisier_fraction
                )
            })
        };
        format!(
            "noise σ of the samples: p_ed {:.3} px{}, Θ_d {:.3}°{}",
            rms3(&plan.fit_report[0..2]),
            varying(&plan.fit_report[0..2]).unwrap_or_default(),
            rms3(&plan.fit_report[3..6]).to_degrees(),
            varying(&plan.fit_report[3..6]).unwrap_or_default()
        )
    } else {
        format!("noise σ not estimated ({} samples; 4 needed), the samples interpolated", plan.samples.len())
    };
    say!(
        "vsplan: {} desired images used, {} skipped; {:.2} s of trajectory; R* from {}; {}; {sigma}; residuals against the splines: p_ed {:.3} px RMS ({:.3} max), Θ_d {:.3}° RMS ({:.3}° max); wrote {} in {:.2} s",
        plan.samples.len(), plan.skipped.len(), plan.trajectory.end() - plan.trajectory.start(),
        match plan.reference.r_star_source { RStarSource::Given => "--r-star", RStarSource::PlanarPnp => "planar PnP on the reference image" },
        match plan.smoothing { Smoothing::Interpolate => "interpolating splines", Smoothing::Auto => "smoothing splines" },
        r.p_ed_uv_rms_px, r.p_ed_uv_max_px, r.theta_d_rms_rad.to_degrees(), r.theta_d_max_rad.to_degrees(),
        a.output.display(), start.elapsed().as_secs_f64()
    );
    for s in plan.skipped.iter().take(10) {
        say!("  skipped {} (t = {:.3} s): {}", s.image, s.time_secs, s.reason);
    }
    // What `vsrun --gains auto` (its default) will use on this plan.
    match plan.task_scale() {
        Some(sc) => {
            let tc = vservo::core::control::TimeConstants::default();
            let fixed = tc.gains(&sc, vservo::core::control::Configuration::FixedCamera);
            let hand = tc.gains(&sc, vservo::core::control::Configuration::CameraInHand);
            let limits = tc.limits(&sc);
            say!(
                "vsplan: vsrun's default gains here (τ_v {} s, τ_ω {} s, adaptation {} s; z_1* {:.3} m, f {:.0} px, |ṗ_ed| {:.1} px/s, |Θ̇_d| {:.3} rad/s): K_v {:.3}, K_ω {:.3}, γ_1 {:.3e} (fixed camera) / {:.3e} (in hand), Γ_2 {:.3e}; ẑ_1*(0) = {:.3} m; acceleration limits {:.3} m/s², {:.3} rad/s²",
                tc.tau_v, tc.tau_omega, tc.tau_z, sc.z1_star_m, sc.focal_px, sc.p_dot_rms, sc.theta_dot_rms,
                fixed.k_v.x, fixed.k_omega.x, fixed.gamma1, hand.gamma1, fixed.gamma2.x, sc.z1_star_m,
                limits.a_max, limits.alpha_max
            );
        }
        None => {
            say!("vsplan: no reference depth (R* given, no x_f*): vsrun will use the paper's gains and zero estimates")
        }
    }
    if let Some(rrd) = &a.save {
        let unread = vservo::viz::log_plan(&plan, &job.frames, rrd).map_err(runtime)?;
        if let Some(first) = unread.first() {
            eprintln!("vsplan: warning: {} desired image(s) could not be read again for the recording, which lacks them (the first: {first})", unread.len());
        }
        say!("vsplan: recorded {}", rrd.display());
    }
    Ok(())
}

/// √(Σσ²) over some components' noise estimates.
fn rms3(r: &[vservo::core::spline::SmoothingReport]) -> f64 {
    r.iter().map(|x| x.noise_sigma * x.noise_sigma).sum::<f64>().sqrt()
}

fn dataset(a: DatasetArgs) -> Result<(), Failure> {
    if !(a.scale > 0.0 && a.scale <= 8.0) {
        return Err(bad(anyhow::anyhow!("--scale must be in (0, 8], got {}", a.scale)));
    }
    let sc = vservo::sim::Scenario::paper();
    let mut scenario = if a.scale == 1.0 { sc } else { sc.scaled_camera(a.scale) };
    if let Some(d) = &a.distortion {
        let k: Vec<f64> = d
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| bad(anyhow::anyhow!("--distortion {d:?}: {e}")))?;
        scenario.camera.distortion = vservo::core::distortion::Distortion::from_coefficients(&k)
            .map_err(|e| bad(anyhow::anyhow!("--distortion {d:?}: {e}")))?;
        scenario.camera.validate().map_err(|e| bad(anyhow::anyhow!("--distortion {d:?}: {e}")))?;
    }
    let board = match &a.board {
        Some(p) => Some(common::read_board(p)?),
        None => None,
    };
    let spec = vservo::io::dataset::DatasetSpec {
        scenario,
        family: a.tag.0,
        tag_id: a.tag.1,
        tag_size_m: 0.2,
        fps: a.fps,
        duration_secs: a.duration,
        approach_secs: 2.0,
        board,
    };
    vservo::io::dataset::generate(&a.out, &spec).map_err(runtime)?;
    say!("vsplan: wrote dataset to {}", a.out.display());
    Ok(())
}

fn tag(a: TagArgs) -> Result<(), Failure> {
    let (family, id) = a.tag;
    if !(1..=512).contains(&a.cell_px) {
        return Err(bad(anyhow::anyhow!("--cell-px must be in 1..=512, got {}", a.cell_px)));
    }
    let bitmap = vservo::vision::bitmap::tag_bitmap(family, id).map_err(bad)?;
    // The bitmap and a white margin of `m` cells (none for the families whose bitmap has one).
    let (t, c) = (bitmap.total_width, a.cell_px);
    let n = family.printed_cells();
    let m = (n - t) / 2;
    let mut img = vservo::vision::image::GrayImage::new(n * c, n * c, 255);
    for y in m * c..(m + t) * c {
        for x in m * c..(m + t) * c {
            img.pixels[(y * n * c + x) as usize] = bitmap.cells[((y / c - m) * t + x / c - m) as usize];
        }
    }
    image::write_gray(&a.output, &img).map_err(runtime)?;
    eprintln!(
        "vsplan: {} — {family}:{id}, {n}×{n} cells of {c} px; the border square (--tag-size) is {} cells ({} px) across",
        a.output.display(),
        bitmap.width_at_border,
        bitmap.width_at_border * c
    );
    Ok(())
}

fn board(a: BoardArgs) -> Result<(), Failure> {
    let (r, c) = common::parse_pair(&a.grid, 1..=1000, "ROWSxCOLS")
        .ok()
        .filter(|&(r, c)| r.checked_mul(c).is_some_and(|n| n <= 1000))
        .ok_or_else(|| {
            bad(anyhow::anyhow!("grid: expected ROWSxCOLS of at most 1000 tags (e.g. 2x2), got {:?}", a.grid))
        })?;
    if !(a.tag_size.is_finite() && a.tag_size > 0.0) {
        return Err(bad(anyhow::anyhow!("--tag-size must be positive metres, got {}", a.tag_size)));
    }
    let f = a.family;
    let gap = a.gap.unwrap_or((f.printed_cells() as f64 - f.border_cells()) * a.tag_size / f.border_cells());
    if !(gap.is_finite() && gap >= 0.0) {
        return Err(bad(anyhow::anyhow!("--gap must be ≥ 0 metres, got {gap}")));
    }
    if a.first_id.checked_add(r * c - 1).is_none() {
        return Err(bad(anyhow::anyhow!(
            "--first-id {}: the board's {} ids would pass {}",
            a.first_id,
            r * c,
            u32::MAX
        )));
    }
    let b = vservo::core::board::Board::grid(a.family, r, c, a.tag_size, gap, a.first_id);
    b.validate().map_err(|e| bad(anyhow::anyhow!(e)))?;
    std::fs::write(&a.output, serde_json::to_string_pretty(&b).map_err(runtime)?)
        .map_err(|e| runtime(anyhow::anyhow!("{}: {e}", a.output.display())))?;
    say!(
        "vsplan: wrote {} ({r}×{c} tags {}–{}, {} m, {gap} m apart)",
        a.output.display(),
        a.first_id,
        a.first_id + r * c - 1,
        a.tag_size
    );
    Ok(())
}

fn record(a: RecordArgs) -> Result<(), Failure> {
    use vservo::io::source::{LiveCamera, VideoFile};
    if let Some(d) = a.duration {
        if !(d > 0.0) {
            return Err(bad(anyhow::anyhow!("--duration must be > 0 s, got {d}")));
        }
    }
    let path = Path::new(&a.source);
    let mut src: Box<dyn FrameSource> = if a.source == "-" {
        Box::new(vservo::run::config::stdin_stream().map_err(bad)?)
    } else if path.exists() && vservo::io::bag::looks_like_bag(path) {
        Box::new(vservo::io::bag::BagSource::open(path, a.bag_topic.as_deref(), false).map_err(bad)?)
    } else if path.is_file() {
        Box::new(VideoFile::open(path).map_err(bad)?)
    } else if a.source.parse::<i32>().is_ok() || a.source.starts_with("/dev/") {
        Box::new(LiveCamera::open(&a.source).map_err(bad)?)
    } else {
        return Err(bad(anyhow::anyhow!(
            "{}: neither a video file, a rosbag2 nor a camera (an index such as 0, or /dev/videoN)",
            a.source
        )));
    };
    let job = Recording { out_dir: a.out_dir.clone(), tag: a.tag, duration_secs: a.duration, reference: a.reference };
    job.prepare().map_err(bad)?;
    if !(a.view_fps >= 0.0 && a.view_fps.is_finite()) {
        return Err(bad(anyhow::anyhow!("--view-fps must be ≥ 0, got {}", a.view_fps)));
    }
    if let Some(u) = &a.connect {
        vservo::viz::viewer_address(u).map_err(|e| bad(anyhow::anyhow!("--connect {e}")))?;
    }
    let sink = vservo::viz::Sink::from_args(a.save.as_deref(), a.connect.as_deref(), a.spawn).unwrap_or_else(|e| {
        eprintln!("vsplan: warning: no Rerun viewer at {} ({}); recording without the live view", e.url, e.why);
        None
    });
    let mut view = match &sink {
        Some(s) => Some(vservo::viz::RecordView::open(s, a.view_fps).map_err(runtime)?),
        None => None,
    };
    let stop = vservo::run::stop::install().map_err(|e| runtime(anyhow::anyhow!("signal handlers: {e}")))?;
    let (family, id) = a.tag;
    let (mut window_found, mut window_n, mut next_report) = (0u64, 0u64, 0.0);
    let sum = job.run(
        src.as_mut(),
        &stop,
        |f| {
            if let Some(v) = &mut view {
                if let Err(e) = v.frame(f.n, f.time_secs, f.image, f.tag.as_ref().map(|c| &c[..])) {
                    eprintln!("vsplan: warning: the live view failed ({e:#}); recording goes on without it");
                    view = None;
                }
            }
            window_found += f.tag.is_some() as u64;
            window_n += 1;
            // What the user needs while moving the tag: is it seen? Once a second.
            if f.time_secs >= next_report {
                say!(
                    "vsplan: t = {:6.2} s: tag {family}:{id} {} ({window_found}/{window_n} frames this second)",
                    f.time_secs,
                    if f.tag.is_some() { "found" } else { "NOT FOUND" }
                );
                (window_found, window_n, next_report) = (0, 0, next_report + 1.0);
            }
        },
        |e| eprintln!("vsplan: warning: {e} (not recorded)"),
        &a.source,
    );
    if let Some(v) = view {
        if let Err(e) = v.finish() {
            eprintln!("vsplan: warning: {e:#}; the last frames may be missing from the view");
        }
    }
    let sum = sum.map_err(runtime)?;
    if a.reference.is_some() && sum.reference.is_none() {
        eprintln!(
            "vsplan: warning: --reference {} is beyond the {} frames recorded; no reference.png",
            a.reference.unwrap_or(0),
            sum.frames
        );
    }
    say!(
        "vsplan: recorded {} frames to {} (tag found in {}){}{}{}",
        sum.frames,
        a.out_dir.display(),
        sum.found,
        if sum.unreadable > 0 { format!(", {} unreadable skipped", sum.unreadable) } else { String::new() },
        match &sum.reference {
            Some(r) => format!(", reference {}", r.display()),
            None => String::new(),
        },
        match vservo::run::stop::signal_name() {
            Some(s) => format!(" (stopped by {s})"),
            None => String::new(),
        },
    );
    Ok(())
}

fn calibrate(a: CalibrateArgs) -> Result<(), Failure> {
    let files = image::list_images(&a.images_dir).map_err(bad)?;
    if files.is_empty() {
        return Err(bad(source::SourceError::EmptyFolder(a.images_dir.clone())));
    }
    let mut images = Vec::new();
    for f in &files {
        let name = f.file_name().unwrap_or_default().to_string_lossy().into_owned();
        match image::read_gray(f) {
            Ok(img) => images.push((name, img)),
            Err(e) => eprintln!("vsplan: warning: {e} (left out)"),
        }
    }
    let cal = vservo::io::calibrate::calibrate(&images, &a.board)
        .map_err(|e| runtime(anyhow::anyhow!("{}: {e}", a.images_dir.display())))?;
    for v in &cal.views {
        match v.rms_px {
            Some(e) => say!("  {:<32} {e:.3} px", v.name),
            None => say!("  {:<32} board not found (left out)", v.name),
        }
    }
    let used = cal.views.iter().filter(|v| v.rms_px.is_some()).count();
    if cal.coverage < 0.75 {
        eprintln!("vsplan: warning: the board covered {:.0} % of the image (4×4 cells); the distortion is poorly known where it never was: add views near the edges and corners", 100.0 * cal.coverage);
    }
    vservo::io::camera_file::write_opencv(&a.output, &cal.camera, &[("avg_reprojection_error", cal.rms_px)])
        .map_err(|e| runtime(anyhow::anyhow!(e)))?;
    let c = &cal.camera;
    say!(
        "vsplan: calibrated from {used} of {} views: RMS reprojection {:.3} px; fx {:.2}, fy {:.2}, cx {:.2}, cy {:.2} px; distortion {:?}; coverage {:.0} %; wrote {}",
        cal.views.len(), cal.rms_px, c.fu_px, c.fv_px, c.u0_px, c.v0_px, c.distortion.coefficients(), 100.0 * cal.coverage, a.output.display()
    );
    Ok(())
}

fn main() {
    let args = Args::parse();
    let r = match args.command {
        Command::Fit(a) => fit(a),
        Command::Dataset(a) => dataset(a),
        Command::Board(a) => board(a),
        Command::Tag(a) => tag(a),
        Command::Record(a) => record(a),
        Command::Calibrate(a) => calibrate(a),
    };
    common::exit_with("vsplan", r)
}
