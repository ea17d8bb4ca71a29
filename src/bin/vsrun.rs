//! vsrun — run the adaptive visual servo tracking controller of Chen et al. (2005) on a
//! current image stream against a plan, streaming everything to Rerun and the commands as
//! JSON lines.

mod common;

use std::path::PathBuf;

use clap::{Parser, ValueEnum};
use common::{bad, runtime, Failure};
use vservo::core::control::Configuration;
use vservo::core::control::{AccelLimits, AdaptationGate, Estimates, Gains};
use vservo::core::geometry::homography::NormalFit;
use vservo::core::hold::Hold;
use vservo::core::robot::{CommandFrame, Mounting};
use vservo::io::bag::BagSource;
use vservo::io::plan::Plan;
use vservo::io::ros2::{ImageTopic, NodeSettings, Ros2Node};
use vservo::io::source::{Features, FrameSource, ImageFolder, LiveCamera, NetworkCamera, Synthetic, Timing, VideoFile};
use vservo::run::pipeline::{BagImages, BagRecordSettings, BagSink};
use vservo::run::pipeline::{Decoder, Feed, Input, JsonlSink, Outputs, Pipeline, Summary, VizSink};
use vservo::run::ros2::{Ros2OutputSettings, Ros2Outputs};
use vservo::run::settings::{auto_gate, auto_limits, choose_gains, GainsFrom};
use vservo::run::settings::{FilterOn, RunSettings};
use vservo::run::step::Runner;
use vservo::sim::Scenario;
use vservo::vision::detect::{DetectorConfig, TagDetector};
use vservo::vision::track::{Tracker, TrackerConfig};
use vservo::viz;

#[derive(Parser, Debug)]
#[command(
    name = "vsrun",
    version,
    allow_negative_numbers = true,
    about = "Track a prerecorded desired image trajectory with the adaptive homography-based visual servo controller",
    long_about = "Track a prerecorded desired image trajectory (a plan from `vsplan fit`) with the adaptive \
homography-based visual servo controller of Chen, Dawson, Dixon and Behal (2005).\n\n\
Per frame: the tag's corners p_i, the homography G against the reference (15) and its decomposition, \
the errors e_v = p_e − p_ed (16) and e_ω = Θ − Θ_d (18), the commanded velocities (fixed camera: ω_e (28), \
v_e (29); camera-in-hand: ω_c (47), v_c (48)) and the adaptive estimates ẑ_1* (30)/(49), ŝ_1 (31).\n\n\
Exactly one source: --video, --images, --bag (a rosbag2), --camera, --ros2-image or --synthetic (which renders the plant's \
pose and closes the loop through images). With --ros2-image or --ros2-twist vsrun is a ROS 2 node (no ROS \
installation needed): twists out to MoveIt Servo, records on ~/record, services ~/set_enabled and ~/restart.\n\n\
Ctrl-C, SIGTERM and SIGHUP end the run after the frame in hand: the JSON lines end on a whole record and \
the recording is complete (a second signal ends at once). Exit codes: 0 done (also when stopped by a \
signal), 1 runtime failure (no frame readable, a sink failed to open, a required viewer absent), 2 bad input."
)]
struct Args {
    /// The plan (from `vsplan fit`).
    #[arg(long, help_heading = "Source")]
    plan: PathBuf,
    /// Current stream from a video file (times from the container), or "-": a YUV4MPEG2
    /// stream on standard input from another process (a simulator, `ffmpeg -f
    /// yuv4mpegpipe`, GStreamer's y4menc): mono, 4:2:0, 4:2:2 or 4:4:4, the luma used; frame
    /// k's time is k / rate unless its FRAME header says `XTIME=<seconds>`. Each frame's JSON
    /// line is written and flushed as soon as its command exists, so a plant can run in
    /// lockstep (write a frame, read its line, move, render the next).
    #[arg(long, group = "source", help_heading = "Source")]
    video: Option<PathBuf>,
    /// With --video -: keep only the newest frame when frames arrive faster than they are
    /// processed (a free-running plant or a live stream; the dropped ones are counted), instead
    /// of every frame in order (lockstep, or a recorded stream piped in).
    #[arg(long, help_heading = "Source")]
    latest_only: bool,
    /// Current stream from a rosbag2 recording: a bag folder (metadata.yaml beside its .mcap
    /// or .db3 files, split bags too) or one .mcap or .db3 file. Every image in order, none
    /// dropped, as fast as vsrun goes (--realtime: at the bag's clock); sensor_msgs/Image (the
    /// encodings --ros2-image reads) or CompressedImage (jpeg, png); a frame's time is its
    /// header.stamp (the log time where that is zero), from the first image's. The topic's
    /// sibling camera_info (/camera/image_raw → /camera/camera_info) is checked against the
    /// plan's camera: another camera is exit 2.
    #[arg(long, group = "source", value_name = "BAG", help_heading = "Source")]
    bag: Option<PathBuf>,
    /// --bag: the image topic; default: the bag's only sensor_msgs/Image or CompressedImage topic.
    #[arg(long, value_name = "TOPIC", requires = "bag", help_heading = "Source")]
    bag_topic: Option<String>,
    /// --bag: frames at the bag's own pace (its stamps) instead of as fast as vsrun goes.
    #[arg(long, requires = "bag", help_heading = "Source")]
    realtime: bool,
    /// Current stream from an image folder (times from --fps).
    #[arg(long, group = "source", help_heading = "Source")]
    images: Option<PathBuf>,
    /// Live camera: index (0) or device (/dev/video0) through V4L2; or a network camera, a URL
    /// through OpenCV's FFmpeg backend (rtsp://, http(s):// MJPEG, udp://, tcp://, rtmp://,
    /// srt://), or a GStreamer pipeline ("… ! appsink") where OpenCV has GStreamer. Newest frame
    /// only. A camera that drops (a read error, or --stall-timeout without a frame) is reopened
    /// with backoff (0.25 s doubling to 2 s); the gap shows as lost frames with the reason and
    /// the run goes on. Passwords in the URL are never printed or recorded.
    #[arg(long, group = "source", help_heading = "Source")]
    camera: Option<String>,
    /// Live sources (a camera, --latest-only on a pipe, a ROS 2 topic): no frame for 5 frame
    /// periods (at least 0.25 s) is a stall, said on stderr when it starts and when it ends, a
    /// record with "stalled": true and the zero command, and counted in the summary; a camera
    /// silent for this many seconds is taken to have dropped and is reopened.
    #[arg(long, default_value_t = 3.0, value_name = "SECS", help_heading = "Source")]
    stall_timeout: f64,
    /// Current stream from a ROS 2 image topic (sensor_msgs/Image: mono8, mono16, rgb8, bgr8,
    /// rgba8, bgra8, 8-bit Bayer), e.g. /camera/image_raw; newest frame only, best-effort QoS
    /// (which matches sensor-data and reliable publishers). A frame's time is its
    /// header.stamp. The camera's CameraInfo (the sibling camera_info topic) is checked
    /// against the plan's camera. Twists go out on --ros2-twist's topic.
    #[arg(long, group = "source", value_name = "TOPIC", help_heading = "ROS 2")]
    ros2_image: Option<String>,
    /// The CameraInfo topic; default: camera_info beside --ros2-image's topic
    /// (/camera/image_raw → /camera/camera_info); "none" reads none.
    #[arg(long, value_name = "TOPIC", requires = "ros2_image", help_heading = "ROS 2")]
    ros2_camera_info: Option<String>,
    /// Publish every command as geometry_msgs/TwistStamped on this topic (reliable, keep-last
    /// 10), with any source; default with --ros2-image: /servo_node/delta_twist_cmds (MoveIt
    /// Servo's). In the axes --command-frame names (camera unless given), stamped when issued;
    /// zero when lost past --hold-frames, when disabled, and once at the end. Each record also
    /// goes to ~/record (std_msgs/String); services ~/set_enabled (std_srvs/SetBool) and
    /// ~/restart (std_srvs/Trigger).
    #[arg(long, value_name = "TOPIC", help_heading = "ROS 2")]
    ros2_twist: Option<String>,
    /// header.frame_id of the twists. Default from --command-frame: base → base_link, tool →
    /// tool0, camera → camera_optical_frame.
    #[arg(long, value_name = "FRAME", help_heading = "ROS 2")]
    ros2_frame_id: Option<String>,
    /// The node's name.
    #[arg(long, value_name = "NAME", default_value = "vservo", help_heading = "ROS 2")]
    ros2_node: String,
    /// The node's namespace (relative topic names resolve in it).
    #[arg(long, value_name = "NS", default_value = "/", help_heading = "ROS 2")]
    ros2_namespace: String,
    /// Before the first frame, wait at most this long for a subscriber of the twists (0: do
    /// not wait; the first twists may reach nobody while DDS discovery runs).
    #[arg(long, value_name = "SECS", default_value_t = 0.0, help_heading = "ROS 2")]
    ros2_wait: f64,
    /// Synthetic closed loop: render the target at the plant's pose, move the plant with the
    /// commands. Starts from the paper's initial pose (54)–(55, corrected) unless
    /// --start-pose or --start-offset; the truth is against the plan's desired poses.
    #[arg(long, group = "source", help_heading = "Source")]
    synthetic: bool,
    /// Synthetic: also detect the tag up to this many pixels beyond the camera's bounds (a
    /// larger sensor with the same focal length; frames still show the camera's view). The
    /// paper's simulation has ideal features and no image boundary; 0 keeps the boundary.
    #[arg(long, default_value_t = 0, help_heading = "Source")]
    margin: u32,
    /// --synthetic: the start pose of F in the camera frame, "rx,ry,rz,x,y,z" (rotation
    /// vector in rad, position in m) or a file with that or a 4×4 matrix.
    #[arg(
        long,
        value_name = "POSE",
        conflicts_with = "start_offset",
        requires = "synthetic",
        allow_hyphen_values = true,
        help_heading = "Source"
    )]
    start_pose: Option<String>,
    /// --synthetic: start this far from the plan's first desired pose, "rx,ry,rz,x,y,z" in the
    /// camera's axes (the rotation applied on the left, the translation added); e.g.
    /// 0,0,0.2,0.05,0,0 starts 0.2 rad about the optical axis and 5 cm to the right.
    #[arg(long, value_name = "OFFSET", requires = "synthetic", allow_hyphen_values = true, help_heading = "Source")]
    start_offset: Option<String>,
    /// Who moves.
    #[arg(long, value_enum, default_value = "fixed-camera", help_heading = "Controller")]
    config: Configuration,
    /// Gains: auto (the default: from the time constants below, for this plan's camera, depth
    /// and motion, and the configuration; said once the first frame is in), paper59 (the paper's
    /// noise-free (59)), paper60 (noisy (60)), in-hand, or a JSON file {k_v, k_omega, gamma1,
    /// gamma2}.
    #[arg(long, help_heading = "Controller")]
    gains: Option<String>,
    /// --gains auto: the time constant of e_v, seconds (K_v = z_1*/τ_v).
    #[arg(long, value_name = "SECS", default_value_t = 0.3, help_heading = "Controller")]
    tau_v: f64,
    /// --gains auto: the time constant of e_ω, seconds (K_ω = 1/τ_ω).
    #[arg(long, value_name = "SECS", default_value_t = 0.7, help_heading = "Controller")]
    tau_omega: f64,
    /// --gains auto: the time constant of the adaptation of ẑ_1* and ŝ_1, seconds.
    #[arg(long, value_name = "SECS", default_value_t = 2.0, help_heading = "Controller")]
    tau_adapt: f64,
    /// Initial estimate ŝ_1(0) (fixed camera), "x,y,z" in metres. Default: the plan's s_1 (the
    /// tag's first corner in F, from its size), which the estimate converges to anyway;
    /// "0,0,0" is the paper's start, as scripts/experiments.sh runs it.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, help_heading = "Controller")]
    s1_hat0: Option<String>,
    /// Gaussian noise on each measured corner coordinate, σ in pixels (the paper: 1).
    #[arg(long, default_value_t = 0.0, help_heading = "Controller")]
    noise: f64,
    /// Third-order Butterworth low-pass on the image data, cutoff in rad/s (the paper: 10).
    #[arg(long, help_heading = "Controller")]
    filter: Option<f64>,
    /// What --filter acts on: residual (the corners' departure from the plan's desired
    /// corners p_di(t), which are added back: the planned motion is not delayed), image
    /// (the corner coordinates, as the paper's Section VIII says; its lag trails the plan),
    /// or command (an observer: the corners predicted from the last pose estimate moved by
    /// the command, corrected towards the measured ones at the cutoff; no lag for commanded
    /// motion either, the start's transient included; needs the plan's x_f*).
    #[arg(long, value_enum, default_value = "residual", requires = "filter", help_heading = "Controller")]
    filter_on: FilterOn,
    /// --synthetic: what the loop measures: images (render, detect) or ideal (the target
    /// points projected exactly, as the paper's simulation: no rendering, no image boundary,
    /// any --fps, e.g. 1000).
    #[arg(long, value_enum, default_value = "images", help_heading = "Source")]
    features: Features,
    /// Use the coarse R* = diag{1, −1, −1} in (5) instead of the plan's.
    #[arg(long, help_heading = "Controller")]
    coarse_r_star: bool,
    /// How R̄ is taken from the homography with n* known: pixels (least squares in the
    /// corners' pixels: the estimate for an accurate n*, several times less tilt noise on a
    /// small tag), frobenius (closest in H's Frobenius norm: forgiving of a rough n*), svd
    /// (the chosen candidate of the SVD decomposition, n* only choosing); auto: pixels, or
    /// frobenius with --coarse-r-star.
    #[arg(long, value_enum, default_value = "auto", help_heading = "Controller")]
    normal_fit: NormalFitArg,
    /// Limit on ‖v‖ (m/s).
    #[arg(long, default_value_t = f64::INFINITY, help_heading = "Controller")]
    v_max: f64,
    /// Limit on ‖ω‖ (rad/s).
    #[arg(long, default_value_t = f64::INFINITY, help_heading = "Controller")]
    omega_max: f64,
    /// Limit on how fast the commanded v may change, m/s² (between frames: ‖Δv‖ ≤ a_max·dt),
    /// or inf. auto: with --gains auto, z_1*·reach/τ_v² for this plan's scene (the largest
    /// command the law gives, for O_1 at the image's farthest corner, reached from rest in
    /// τ_v: it ramps the first frames' step from rest and the stop at the plan's end over a
    /// few frames); none with given gains. A lost tag still commands zero at once.
    #[arg(long, value_name = "M/S²", default_value = "auto", value_parser = parse_limit, help_heading = "Controller")]
    a_max: Limit,
    /// Limit on how fast the commanded ω may change, rad/s², or inf. auto: with --gains
    /// auto, π/τ_ω² (a half turn's command reached from rest in τ_ω); none with given gains.
    #[arg(long, value_name = "RAD/S²", default_value = "auto", value_parser = parse_limit, help_heading = "Controller")]
    alpha_max: Limit,
    /// Ramp the command from zero to the law's over this many seconds after the start and
    /// after a restart (0: none), so the first frames do not command a step to full speed.
    #[arg(long, value_name = "SECS", default_value_t = 0.0, help_heading = "Controller")]
    soft_start: f64,
    /// Stop after this much stream time, seconds. Default: a video, folder or camera runs
    /// to its end — past the plan's end the desired holds its final value with zero
    /// feed-forward, and records say `"past_plan_end": true`; --synthetic runs the plan's length.
    #[arg(long, help_heading = "Source")]
    duration: Option<f64>,
    /// When the tag is lost (or a frame unreadable, or the homography fails): hold the last
    /// command for this many frames, then command zero. 0 commands zero at once. The
    /// adaptive estimates do not move while there is no measurement.
    #[arg(long, default_value_t = 0, help_heading = "Controller")]
    hold_frames: u32,
    /// Frame rate of --synthetic, and of --images without timestamps.
    #[arg(long, default_value_t = 30.0, help_heading = "Source")]
    fps: f64,
    /// --images: a timestamps file, lines "t" or "name t" (seconds; the format vsplan fit
    /// reads). Default: timestamps.txt in the folder when there is one, else --fps.
    #[arg(long, requires = "images", help_heading = "Source")]
    timestamps: Option<PathBuf>,
    /// Evaluate the feed-forward rates ṗ_ed, Θ̇_d this many frame periods after the frame
    /// (the command is held until the next frame: ½ is the hold's midpoint; 0 is the
    /// continuous-time law evaluated at the frame time).
    #[arg(long, default_value_t = 0.5, help_heading = "Controller")]
    ff_lead: f64,
    /// How the robot keeps a command until the next frame, which the command is corrected
    /// for: over a frame the moving body turns by ω·T, and a twist held in its own axes turns
    /// with it (on the paper's scene at 30 frames/s that alone is 0.3 px of e_v).
    /// body: the twist is kept in the moving body's axes (the paper's and the tool frame's
    /// commands, a tool-frame twist servoed by the robot; the camera in hand). spatial: kept
    /// in fixed outer axes (a fixed camera's camera or base frame: a Cartesian velocity
    /// interface, MoveIt Servo with a static command frame). none: the continuous-time law
    /// as the paper writes it. auto: body, or spatial for a fixed camera's camera and base frames.
    #[arg(long, value_enum, default_value_t = Hold::Auto, help_heading = "Controller")]
    hold: Hold,
    /// Scale the adaptation (30), (31), (49) down while the error is large:
    /// 1/(1 + (|e_v|/(2 % of f))² + (|e_ω|/0.05 rad)²), so a far start's transient does not
    /// drive the estimates the plan gave away from it (the laws' premise is an error made by
    /// the estimates, not a start 200 px off). auto: with --gains auto; none: the paper's
    /// rates (with given gains auto is none too).
    #[arg(long, value_enum, default_value_t = GateArg::Auto, help_heading = "Controller")]
    adapt_gate: GateArg,
    /// Initial estimate ẑ_1*(0), metres. Default: the plan's reference depth z_1* (known when
    /// the plan has x_f*, from planar PnP with the tag's size), which the estimate converges
    /// to anyway; 0 where the plan does not know it. `--z1-star0 0` is the paper's start
    /// (it states none; its simulation starts from zero), as scripts/experiments.sh runs it.
    #[arg(long, help_heading = "Controller")]
    z1_star0: Option<f64>,
    /// Also give each command in a robot frame (the record's `command_in`, beside the paper's
    /// `v`, `omega`): paper (none); camera (the moving body's velocity in the camera's axes);
    /// base (the tool's velocity and angular velocity in the robot base's axes: fixed
    /// camera, needs --base-from-camera); tool (the tool's body twist: needs
    /// --tool-from-target or, in hand, --tool-from-camera). Twists of the tool are of its
    /// origin; without --tool-from-target the fixed camera's are of the target's origin O_F.
    /// With --synthetic the plant is moved by this twist, through its own kinematics.
    /// Default: paper; camera when twists go to ROS 2.
    #[arg(long, value_enum, help_heading = "Robot frames")]
    command_frame: Option<CommandFrame>,
    /// The fixed camera's pose in the robot base: "rx,ry,rz,tx,ty,tz" (rotation vector, rad;
    /// translation, m) or a file with that or a 4×4 matrix (row-major, numpy/JSON style).
    #[arg(long, value_name = "TRANSFORM", allow_hyphen_values = true, help_heading = "Robot frames")]
    base_from_camera: Option<String>,
    /// Fixed camera: the target frame F (its origin O_F, z along the tag's normal) in the tool
    /// frame, as --base-from-camera.
    #[arg(long, value_name = "TRANSFORM", allow_hyphen_values = true, help_heading = "Robot frames")]
    tool_from_target: Option<String>,
    /// Camera-in-hand: the camera in the tool frame (the hand–eye transform), as --base-from-camera.
    #[arg(long, value_name = "TRANSFORM", allow_hyphen_values = true, help_heading = "Robot frames")]
    tool_from_camera: Option<String>,
    /// Commands as JSON lines to this file ("-" for stdout).
    #[arg(long, help_heading = "Outputs")]
    jsonl: Option<PathBuf>,
    /// Also write the run as a rosbag2 (MCAP, with its metadata.yaml) into this new folder:
    /// each twist as the node would publish it (geometry_msgs/TwistStamped on --ros2-twist's
    /// topic, default /servo_node/delta_twist_cmds; frame id as --ros2-frame-id; stamped when
    /// issued; a zero twist last) and each record (std_msgs/String on /vservo/record, the
    /// node's ~/record). `ros2 bag info` and `ros2 bag play` read it.
    #[arg(long, value_name = "DIR", help_heading = "Outputs")]
    record_bag: Option<PathBuf>,
    /// --record-bag: also each frame's gray image (sensor_msgs/Image mono8 on
    /// /camera/image_raw) and the plan's camera (CameraInfo on /camera/camera_info), stamped
    /// when the frame was decoded.
    #[arg(long, requires = "record_bag", help_heading = "Outputs")]
    record_bag_images: bool,
    /// Save the Rerun recording to this .rrd file.
    #[arg(long, conflicts_with_all = ["connect", "spawn"], help_heading = "Rerun viewer")]
    save: Option<PathBuf>,
    /// Stream to a running Rerun viewer (e.g. rerun+http://127.0.0.1:9876/proxy). Checked at
    /// the start: when nothing listens there the run goes on without it (a warning), unless
    /// --require-viewer. A viewer never delays a command; at the end vsrun waits at most
    /// 2 s for it to take the rest of the recording.
    #[arg(long, help_heading = "Rerun viewer")]
    connect: Option<String>,
    /// With --connect: fail (exit 1) when the viewer cannot be reached at the start.
    #[arg(long, requires = "connect", help_heading = "Rerun viewer")]
    require_viewer: bool,
    /// Spawn a Rerun viewer.
    #[arg(long, help_heading = "Rerun viewer")]
    spawn: bool,
    /// Name the recording's plots after the paper's figures this run reproduces: noise-free
    /// (Figs 5–10), noise (11–16), coarse-r-star (17–18), e.g. "Fig. 11 translation error".
    #[arg(long, value_enum, help_heading = "Rerun viewer")]
    figures: Option<viz::Figures>,
    /// Rerun: frames of sources other than an MP4 video (H.264/H.265/AV1, logged as the video
    /// asset plus one frame reference per frame, never re-encoded) are logged as JPEG at most
    /// this often (per second of stream time; the default keeps every frame of a 30 fps
    /// stream); 0 logs no images. Overlays and signals are logged every frame regardless.
    #[arg(long, default_value_t = 30.0, help_heading = "Rerun viewer")]
    image_fps: f64,
    /// Rerun: frames logged per second of stream time (the JSON lines keep every frame).
    /// Default: every frame, or 100 a second with --features ideal (a 1 kHz loop outruns the
    /// logger).
    #[arg(long, help_heading = "Rerun viewer")]
    log_fps: Option<f64>,
    /// Seed for the corner noise.
    #[arg(long, default_value_t = 1, help_heading = "Controller")]
    seed: u64,
    /// Search every frame in full instead of a window around the tag's predicted quad
    /// (the tracker falls back to the full frame by itself when the window misses).
    #[arg(long, help_heading = "Diagnostics")]
    no_track: bool,
    /// Print what each stage of the per-frame path costs and the latency from frame decoded
    /// to command (tracking and full-frame frames apart).
    #[arg(long, help_heading = "Diagnostics")]
    profile: bool,
    /// Write the run's figures (frames, frames/s, latency percentiles, stage costs) to this
    /// JSON file (what scripts/bench.sh reads).
    #[arg(long, help_heading = "Outputs")]
    stats: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum NormalFitArg {
    Auto,
    Pixels,
    Frobenius,
    Svd,
}

/// The gains: from time constants for this plan's scene (the default, or `--gains auto`),
/// a paper preset, or a JSON file; and a line saying which and what they are.
/// And the adaptation gate and the acceleration limits that go with them (`--adapt-gate`,
/// `--a-max`, `--alpha-max`).
fn gains(a: &Args, plan: &Plan) -> Result<(Gains, String, Option<AdaptationGate>, Option<AccelLimits>), Failure> {
    let tc = vservo::core::control::TimeConstants {
        tau_v: a.tau_v,
        tau_omega: a.tau_omega,
        tau_z: a.tau_adapt,
        tau_s: a.tau_adapt,
    };
    tc.validate().map_err(|e| bad(anyhow::anyhow!("--tau-v, --tau-omega, --tau-adapt: {e}")))?;
    let from = match a.gains.as_deref() {
        None | Some("auto") => GainsFrom::Auto(tc),
        Some(s) => match Gains::preset(s) {
            Some(gains) => GainsFrom::Given { gains, from: format!("preset {s}") },
            None => {
                let text = std::fs::read_to_string(s).map_err(|e| {
                    bad(anyhow::anyhow!(
                        "--gains {s:?}: not a preset (auto, paper59, paper60, in-hand) nor a readable file: {e}"
                    ))
                })?;
                let gains = serde_json::from_str(&text).map_err(|e| bad(anyhow::anyhow!("--gains {s}: {e}")))?;
                GainsFrom::Given { gains, from: format!("file {s}") }
            }
        },
    };
    let (g, line) = choose_gains(plan, a.config, &from).map_err(bad)?;
    let gate = match a.adapt_gate {
        GateArg::Auto => auto_gate(plan, &from),
        GateArg::None => None,
    };
    Ok((g, line, gate, auto_limits(plan, &from)))
}

/// An acceleration limit: `auto` (what goes with the gains) or a number (`inf`: none).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Limit {
    Auto,
    Value(f64),
}

fn parse_limit(s: &str) -> Result<Limit, String> {
    match s {
        "auto" => Ok(Limit::Auto),
        _ => s.parse().map(Limit::Value).map_err(|_| format!("not auto nor a number: {s:?}")),
    }
}

impl Limit {
    /// The limit, `auto` taken from the derived one (infinite where none goes with the gains).
    fn or(self, auto: Option<f64>) -> f64 {
        match self {
            Limit::Auto => auto.unwrap_or(f64::INFINITY),
            Limit::Value(v) => v,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum GateArg {
    Auto,
    None,
}

fn run(a: Args) -> Result<(), Failure> {
    check_flags(&a)?;
    let (configuration, command_frame, mounting, hold) = robot_frames(&a)?;
    let plan = Plan::load(&a.plan).map_err(bad)?;
    let (g, gains_line, gate, auto_limits) = gains(&a, &plan)?;
    let limits = AccelLimits {
        a_max: a.a_max.or(auto_limits.map(|l| l.a_max)),
        alpha_max: a.alpha_max.or(auto_limits.map(|l| l.alpha_max)),
    };
    check_numbers(&a)?;
    // A decoded stream runs to its end unless told; the synthetic loop runs the plan.
    let duration = a.duration.unwrap_or(if a.synthetic { plan.trajectory.end() } else { f64::INFINITY });
    let (plan_scenario, scenario) = start_scenario(&a, &plan)?;
    let mut node = open_ros2_node(&a)?;
    let input = open_input(&a, &plan, &scenario, configuration, &mounting, duration, node.as_mut())?;
    let det = TagDetector::new(DetectorConfig {
        family: plan.tag.family,
        tag_id: plan.tag.id,
        camera: Some(plan.camera),
        ..Default::default()
    })
    .map_err(bad)?;
    let tracker = Tracker::new(det, TrackerConfig { enabled: !a.no_track, ..Default::default() });
    let (estimates, from) = initial_estimates(&a, &plan, configuration)?;
    // Said once the first frame is in (a run that fails before it says only why).
    let hold_line = match hold {
        Hold::Spatial => "spatial: the command corrected for a twist kept in fixed outer axes until the next frame",
        Hold::None => "none: the continuous-time law as written, uncorrected for the hold",
        _ => "body: the command corrected for a twist kept in the moving body's axes until the next frame",
    };
    let gate_line = match gate {
        Some(g) => {
            format!("gated by the error (|e_v| {:.1} px, |e_ω| {} rad: rates ×½ there)", g.e_v_px, g.e_omega_rad)
        }
        None => "at the laws' own rates (no gate)".to_string(),
    };
    let limits_line = limits_line(&a, &limits);
    let mut intro = Some(format!(
        "vsrun: {gains_line}\nvsrun: initial estimates {from}\nvsrun: hold {hold_line}\nvsrun: adaptation {gate_line}\nvsrun: {limits_line}"
    ));
    let settings =
        run_settings(&a, configuration, (g, gate, limits), (command_frame, mounting, hold), (estimates, from));
    let mut outputs = open_outputs(&a, &plan, &input)?;
    outputs.bag = open_bag_output(&a, &plan, command_frame, &input)?;
    let remote = std::sync::Arc::new(vservo::run::pipeline::Remote::default());
    if let Some(node) = node {
        outputs.commands.push(open_ros2_outputs(&a, node, command_frame, remote.clone())?);
    }
    let stop = vservo::run::stop::install()
        .map_err(|e| runtime(anyhow::anyhow!("cannot install the signal handlers: {e}")))?;
    let truth = plan_scenario.map(|_| scenario);
    let mut pipeline = Pipeline {
        tracker,
        runner: Runner::new(plan, settings),
        scenario: truth,
        duration_secs: duration,
        remote: Some(remote),
    };
    let progress = common::progress(input.len_hint());
    let mut warned = 0u32;
    let sum = pipeline.run(input, outputs, stop, |r| {
        // A line on stderr, above the progress bar when there is one.
        let tell = |m: String| match &progress {
            Some(p) => p.println(m),
            None => eprintln!("{m}"),
        };
        if let Some(m) = intro.take() {
            tell(m);
        }
        if r.unreadable {
            warned += 1;
            match warned {
                1..=5 => tell(format!(
                    "vsrun: warning: {} (a lost frame)",
                    r.reason.as_deref().unwrap_or("frame unreadable")
                )),
                6 => tell("vsrun: warning: more unreadable frames (counted in the summary)".to_string()),
                _ => {}
            }
        }
        if r.stalled {
            tell(format!(
                "vsrun: warning: {}; the camera stalled: commands are zero until frames come back",
                r.reason.as_deref().unwrap_or("no frame")
            ));
        } else if let Some(s) = r.after_stall_secs {
            tell(format!("vsrun: frames again after a stall of {s:.2} s (frame {})", r.frame));
        }
        if let Some(w) = &r.warning {
            tell(format!("vsrun: warning: {w}"));
        }
        if let Some(p) = &progress {
            p.inc(1);
        }
    });
    if let Some(p) = progress {
        p.finish_and_clear();
    }
    let sum = sum.map_err(|e| {
        if e.is_other_camera() {
            bad(anyhow::Error::new(e).context(format!("--plan {}", a.plan.display())))
        } else if e.is_bad_input() {
            bad(e)
        } else {
            runtime(e)
        }
    })?;
    report(&a, sum)
}

/// The flags' own checks, before anything is read.
fn check_flags(a: &Args) -> Result<(), Failure> {
    if a.margin > 0 && !a.synthetic {
        return Err(bad(anyhow::anyhow!("--margin applies to --synthetic only")));
    }
    if let Some(d) = a.duration {
        if !(d > 0.0) {
            return Err(bad(anyhow::anyhow!("--duration must be > 0 s, got {d}")));
        }
    }
    if a.features == Features::Ideal && !a.synthetic {
        return Err(bad(anyhow::anyhow!("--features ideal applies to --synthetic only")));
    }
    if a.features == Features::Ideal && a.margin > 0 {
        return Err(bad(anyhow::anyhow!(
            "--margin has no meaning with --features ideal (ideal features have no image boundary)"
        )));
    }
    if !(a.fps.is_finite() && a.fps > 0.0 && a.fps <= 100_000.0) {
        return Err(bad(anyhow::anyhow!("--fps must be in (0, 100000], got {}", a.fps)));
    }
    if a.margin > 4096 {
        return Err(bad(anyhow::anyhow!("--margin {} px is too large (at most 4096)", a.margin)));
    }
    Ok(())
}

/// Who moves, the frame commands are given in, and how the robot carries the target or camera.
/// And the hold the robot gives the command (`--hold` made definite for the frame).
fn robot_frames(a: &Args) -> Result<(Configuration, CommandFrame, Mounting, Hold), Failure> {
    let transform = |flag: &str, s: &Option<String>| s.as_deref().map(|s| common::read_transform(flag, s)).transpose();
    let mounting = Mounting {
        base_from_camera: transform("--base-from-camera", &a.base_from_camera)?,
        tool_from_target: transform("--tool-from-target", &a.tool_from_target)?,
        tool_from_camera: transform("--tool-from-camera", &a.tool_from_camera)?,
    };
    let ros2_twists = a.ros2_twist.is_some() || a.ros2_image.is_some();
    let command_frame = match a.command_frame {
        Some(CommandFrame::Paper) if ros2_twists => {
            return Err(bad(anyhow::anyhow!(
                "--command-frame paper has no ROS frame for the twists: give camera, base (with --base-from-camera) or tool"
            )))
        }
        Some(f) => f,
        None if ros2_twists => CommandFrame::Camera,
        None => CommandFrame::Paper,
    };
    let configuration = a.config;
    vservo::core::robot::check(configuration, command_frame, &mounting).map_err(|e| bad(anyhow::anyhow!(e)))?;
    let hold = a.hold.resolve(configuration, command_frame).map_err(|e| bad(anyhow::anyhow!(e)))?;
    Ok((configuration, command_frame, mounting, hold))
}

/// The opening line on the acceleration limits: each value and where it came from.
fn limits_line(a: &Args, l: &AccelLimits) -> String {
    let one = |value: f64, arg: Limit, unit: &str, auto_why: &str| match (arg, value.is_finite()) {
        (_, false) => "none".to_string(),
        (Limit::Auto, true) => format!("{value:.3} {unit} (auto: {auto_why})"),
        (Limit::Value(_), true) => format!("{value:.3} {unit} (given)"),
    };
    let v = one(l.a_max, a.a_max, "m/s²", "z_1*·reach/τ_v², the largest command from rest in τ_v");
    let w = one(l.alpha_max, a.alpha_max, "rad/s²", "π/τ_ω², a half turn's command from rest in τ_ω");
    // Why auto gave none (not said when both were given as inf).
    let auto_none =
        a.a_max == Limit::Auto && !l.a_max.is_finite() || a.alpha_max == Limit::Auto && !l.alpha_max.is_finite();
    let none_why = if auto_none { " (auto limits go with --gains auto and a plan that knows its depth)" } else { "" };
    format!("command's acceleration limited to ‖v̇‖ {v}, ‖ω̇‖ {w}{none_why}")
}

/// The numbers that need no plan to be checked (after the plan and gains, as always).
fn check_numbers(a: &Args) -> Result<(), Failure> {
    for (flag, v) in [
        ("--v-max", a.v_max),
        ("--omega-max", a.omega_max),
        ("--a-max", a.a_max.or(None)),
        ("--alpha-max", a.alpha_max.or(None)),
    ] {
        // A negative limit would reverse the command; NaN would let anything through.
        if !(v > 0.0) {
            return Err(bad(anyhow::anyhow!("{flag} must be > 0 (or inf for no limit), got {v}")));
        }
    }
    if !(a.soft_start.is_finite() && a.soft_start >= 0.0) {
        return Err(bad(anyhow::anyhow!("--soft-start must be ≥ 0 s, got {}", a.soft_start)));
    }
    if a.z1_star0.is_some_and(|z| !(z.is_finite() && z.abs() <= 1e6)) {
        return Err(bad(anyhow::anyhow!("--z1-star0 must be a finite depth in metres")));
    }
    if !(a.noise >= 0.0 && a.noise.is_finite()) {
        return Err(bad(anyhow::anyhow!("--noise must be ≥ 0, got {}", a.noise)));
    }
    if !(a.ff_lead.is_finite() && (0.0..=2.0).contains(&a.ff_lead)) {
        return Err(bad(anyhow::anyhow!("--ff-lead must be in [0, 2] frame periods, got {}", a.ff_lead)));
    }
    if a.log_fps.is_some_and(|f| !(f > 0.0)) {
        return Err(bad(anyhow::anyhow!("--log-fps must be > 0")));
    }
    if !(a.image_fps >= 0.0 && a.image_fps.is_finite()) {
        return Err(bad(anyhow::anyhow!("--image-fps must be ≥ 0, got {}", a.image_fps)));
    }
    if !(a.stall_timeout.is_finite() && (0.1..=3600.0).contains(&a.stall_timeout)) {
        return Err(bad(anyhow::anyhow!("--stall-timeout must be in [0.1, 3600] s, got {}", a.stall_timeout)));
    }
    Ok(())
}

/// The synthetic loop's scenario: the plan's desired poses when it knows the reference pose
/// (the first, the truth's), and the start pose from the flags (the second, always there).
fn start_scenario(a: &Args, plan: &Plan) -> Result<(Option<Scenario>, Scenario), Failure> {
    // The synthetic loop's truth: the plan's own desired poses (reconstructed from its
    // trajectory, 100 per second), when the plan knows the reference pose.
    let plan_scenario = if a.synthetic { plan.scenario(0.01) } else { None };
    if a.synthetic && plan_scenario.is_none() {
        eprintln!("vsrun: warning: the plan does not know the reference pose (x_f*: R* was given, not estimated), so the synthetic run has no truth");
    }
    let mut scenario = plan_scenario.clone().unwrap_or(Scenario { camera: plan.camera, ..Scenario::paper() });
    if let Some(s) = &a.start_pose {
        scenario.initial = common::read_transform("--start-pose", s)?;
    }
    if let Some(s) = &a.start_offset {
        if plan_scenario.is_none() {
            return Err(bad(anyhow::anyhow!("--start-offset needs the plan's desired poses, and this plan does not know the reference pose (x_f*); give --start-pose")));
        }
        let off = common::read_transform("--start-offset", s)?;
        let d0 = scenario.desired_pose(plan.trajectory.start());
        scenario.initial = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::from(d0.translation.vector + off.translation.vector),
            off.rotation * d0.rotation,
        );
    }
    if a.synthetic {
        // Where the start pose puts the target: in front of the camera, in the view.
        let seen = scenario.project(&scenario.initial);
        let (w, h) = (plan.camera.width_px as f64, plan.camera.height_px as f64);
        match seen {
            None => return Err(bad(anyhow::anyhow!("the start pose puts the target behind the camera"))),
            Some(p)
                if a.features == Features::Images
                    && !p.iter().all(|q| q.x >= 0.0 && q.y >= 0.0 && q.x < w && q.y < h)
                    && a.margin == 0 =>
            {
                eprintln!("vsrun: warning: the start pose puts the target partly outside the {w}×{h} view (give --start-pose or --start-offset)");
            }
            _ => {}
        }
    }
    Ok((plan_scenario, scenario))
}

/// ẑ_1*(0) and ŝ_1(0): from the flags, else what the plan knows (its reference depth, the
/// tag's first corner), else the paper's zeros; and a line saying which.
fn initial_estimates(a: &Args, plan: &Plan, configuration: Configuration) -> Result<(Estimates, String), Failure> {
    let s1 = match &a.s1_hat0 {
        Some(text) => {
            let v: Vec<f64> = text
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| bad(anyhow::anyhow!("--s1-hat0 {text:?}: not three numbers x,y,z (metres)")))?;
            if v.len() != 3 || v.iter().any(|x| !(x.is_finite() && x.abs() <= 1e6)) {
                return Err(bad(anyhow::anyhow!("--s1-hat0 {text:?}: not three finite numbers x,y,z (metres)")));
            }
            Some((nalgebra::Vector3::new(v[0], v[1], v[2]), format!("--s1-hat0 {text}")))
        }
        None => None,
    };
    let z1 = a.z1_star0.map(|z| (z, format!("--z1-star0 {z}")));
    Ok(vservo::run::settings::initial_estimates(
        plan,
        configuration,
        z1.as_ref().map(|(z, by)| (*z, by.as_str())),
        s1.as_ref().map(|(v, by)| (*v, by.as_str())),
    ))
}

/// A ROS 2 failure: a name that is not valid is bad input, the rest a runtime failure.
fn ros2_failure(e: vservo::io::ros2::Ros2Error) -> Failure {
    match e {
        vservo::io::ros2::Ros2Error::BadName { .. } => bad(e),
        e => runtime(e),
    }
}

/// The ROS 2 node, when images come from or twists go to ROS 2.
fn open_ros2_node(a: &Args) -> Result<Option<Ros2Node>, Failure> {
    if a.ros2_twist.is_none() && a.ros2_image.is_none() {
        if a.ros2_frame_id.is_some() || a.ros2_wait != 0.0 {
            return Err(bad(anyhow::anyhow!("--ros2-frame-id and --ros2-wait need --ros2-twist or --ros2-image")));
        }
        return Ok(None);
    }
    if !(a.ros2_wait.is_finite() && (0.0..=3600.0).contains(&a.ros2_wait)) {
        return Err(bad(anyhow::anyhow!("--ros2-wait must be in [0, 3600] s, got {}", a.ros2_wait)));
    }
    let settings = NodeSettings::from_env(&a.ros2_node, &a.ros2_namespace).map_err(bad)?;
    Ros2Node::open(settings).map(Some).map_err(runtime)
}

/// The twists' topic: --ros2-twist's, else MoveIt Servo's.
fn twist_topic(a: &Args) -> String {
    a.ros2_twist.clone().unwrap_or_else(|| "/servo_node/delta_twist_cmds".to_string())
}

/// header.frame_id of the twists: --ros2-frame-id, else the command frame's usual name.
fn twist_frame_id(a: &Args, frame: CommandFrame) -> Result<String, Failure> {
    let frame_id = a.ros2_frame_id.clone().unwrap_or_else(|| {
        match frame {
            CommandFrame::Base => "base_link",
            CommandFrame::Tool => "tool0",
            CommandFrame::Camera | CommandFrame::Paper => "camera_optical_frame",
        }
        .to_string()
    });
    if frame_id.trim().is_empty() {
        return Err(bad(anyhow::anyhow!("--ros2-frame-id must not be empty")));
    }
    Ok(frame_id)
}

/// The rosbag2 the run is written into (`--record-bag`).
fn open_bag_output(a: &Args, plan: &Plan, frame: CommandFrame, input: &Input) -> Result<Option<BagSink>, Failure> {
    let Some(dir) = &a.record_bag else { return Ok(None) };
    let ns = a.ros2_namespace.trim_end_matches('/');
    let settings = BagRecordSettings {
        dir: dir.clone(),
        twist_topic: twist_topic(a),
        twist_frame_id: twist_frame_id(a, frame)?,
        record_topic: format!("{ns}/{}/record", a.ros2_node),
        images: a.record_bag_images.then(|| BagImages {
            image_topic: "/camera/image_raw".into(),
            info_topic: "/camera/camera_info".into(),
            frame_id: "camera_optical_frame".into(),
            camera: plan.camera,
        }),
    };
    BagSink::spawn(settings, Some(input.recycler())).map(Some).map_err(bad)
}

/// The twist and record publishers and the services, on the node.
fn open_ros2_outputs(
    a: &Args,
    node: Ros2Node,
    frame: CommandFrame,
    remote: std::sync::Arc<vservo::run::pipeline::Remote>,
) -> Result<Box<dyn vservo::run::pipeline::CommandSink>, Failure> {
    let settings = Ros2OutputSettings { twist_topic: twist_topic(a), frame_id: twist_frame_id(a, frame)? };
    let out = Ros2Outputs::open(node, &settings, remote).map_err(ros2_failure)?;
    if a.ros2_wait > 0.0 && !out.wait_for_subscriber(std::time::Duration::from_secs_f64(a.ros2_wait)) {
        eprintln!(
            "vsrun: warning: no subscriber of {} within --ros2-wait {} s; going on",
            settings.twist_topic, a.ros2_wait
        );
    }
    Ok(Box::new(out))
}

/// The source the flags name, decoding on its own thread (or the renderer on the command's path).
fn open_input(
    a: &Args,
    plan: &Plan,
    scenario: &Scenario,
    configuration: Configuration,
    mounting: &Mounting,
    duration: f64,
    node: Option<&mut Ros2Node>,
) -> Result<Input, Failure> {
    let decoded = |src: Box<dyn FrameSource + Send>, feed| Input::Decoded(Decoder::spawn(src, feed));
    if a.latest_only && a.video.as_deref() != Some(std::path::Path::new("-")) {
        return Err(bad(anyhow::anyhow!(
            "--latest-only applies to --video - only (a live camera always keeps the newest frame)"
        )));
    }
    let input = if a.video.as_deref().is_some_and(|v| v.as_os_str() == "-") {
        let feed = if a.latest_only { Feed::Latest } else { Feed::Queue };
        decoded(Box::new(common::stdin_stream().map_err(bad)?), feed)
    } else if let Some(v) = &a.video {
        decoded(Box::new(VideoFile::open(v).map_err(bad)?), Feed::Queue)
    } else if let Some(b) = &a.bag {
        let src = BagSource::open(b, a.bag_topic.as_deref(), a.realtime).map_err(bad)?;
        if let Some(info) = src.camera_info() {
            use vservo::io::ros2::image::{check_camera_info, CameraCheck};
            match check_camera_info(info, &plan.camera) {
                CameraCheck::Agrees => eprintln!("vsrun: {}: its CameraInfo agrees with the plan's camera", src.describe()),
                CameraCheck::Differs(m) => eprintln!("vsrun: warning: {}: {m}", src.describe()),
                CameraCheck::Conflicts(m) => return Err(bad(anyhow::anyhow!("{}: {m}", src.describe()))),
            }
        }
        decoded(Box::new(src), Feed::Queue)
    } else if let Some(d) = &a.images {
        let beside = d.join("timestamps.txt");
        let timing = match &a.timestamps {
            Some(p) => Timing::File(p.clone()),
            None if beside.is_file() => Timing::File(beside),
            None => Timing::Fps(a.fps),
        };
        decoded(Box::new(ImageFolder::open(d, &timing).map_err(bad)?), Feed::Queue)
    } else if let Some(c) = &a.camera {
        let timeout = std::time::Duration::from_secs_f64(a.stall_timeout);
        if vservo::io::source::is_stream_spec(c) {
            decoded(Box::new(NetworkCamera::open_with(c, timeout).map_err(bad)?), Feed::Latest)
        } else {
            decoded(Box::new(LiveCamera::open_with(c, timeout).map_err(bad)?), Feed::Latest)
        }
    } else if let (Some(topic), Some(node)) = (&a.ros2_image, node) {
        let info = match a.ros2_camera_info.as_deref() {
            Some("none") => None,
            Some(t) => Some(t.to_string()),
            None => Some(vservo::io::ros2::camera_info_topic(topic)),
        };
        let src = ImageTopic::open(node, topic, info.as_deref(), plan.camera).map_err(ros2_failure)?;
        decoded(Box::new(src), Feed::Latest)
    } else if a.synthetic {
        let mut s = Synthetic::for_plan(plan, scenario.initial, configuration, a.fps, duration)
            .map_err(|e| bad(anyhow::Error::new(e).context("--synthetic")))?
            .with_margin(a.margin);
        s.mounting = mounting.clone();
        s.features = a.features;
        Input::Synthetic(Box::new(s))
    } else {
        return Err(bad(anyhow::anyhow!(
            "no source: pass one of --video, --images, --bag, --camera, --ros2-image, --synthetic"
        )));
    };
    Ok(input)
}

/// The runner's settings from the flags.
fn run_settings(
    a: &Args,
    configuration: Configuration,
    (g, adaptation_gate, limits): (Gains, Option<AdaptationGate>, AccelLimits),
    (command_frame, mounting, hold): (CommandFrame, Mounting, Hold),
    (initial_estimates, initial_from): (Estimates, String),
) -> RunSettings {
    RunSettings {
        configuration,
        gains: g,
        noise_sigma_px: a.noise,
        filter_cutoff_rad_s: a.filter,
        filter_on: a.filter_on,
        r_star_override: a.coarse_r_star.then(|| {
            nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(
                1.0, -1.0, -1.0,
            )))
        }),
        v_max: a.v_max,
        omega_max: a.omega_max,
        a_max: limits.a_max,
        alpha_max: limits.alpha_max,
        soft_start_secs: a.soft_start,
        seed: a.seed,
        initial_estimates,
        initial_from,
        feedforward_lead: a.ff_lead,
        hold,
        adaptation_gate,
        hold_frames: a.hold_frames,
        command_frame,
        mounting,
        normal_fit: match a.normal_fit {
            NormalFitArg::Auto => None,
            NormalFitArg::Pixels => Some(NormalFit::Pixels),
            NormalFitArg::Frobenius => Some(NormalFit::Frobenius),
            NormalFitArg::Svd => Some(NormalFit::None),
        },
    }
}

/// The JSON-lines writer and the Rerun logger the flags ask for, each on its own thread.
fn open_outputs(a: &Args, plan: &Plan, input: &Input) -> Result<Outputs, Failure> {
    let jsonl = match &a.jsonl {
        Some(p) if p.as_os_str() == "-" => Some(JsonlSink::spawn_stdout()),
        Some(p) => {
            let f = std::fs::File::create(p).map_err(|e| bad(anyhow::anyhow!("{}: {e}", p.display())))?;
            Some(JsonlSink::spawn_file(f, p))
        }
        None => None,
    };
    if let Some(u) = &a.connect {
        viz::viewer_address(u).map_err(|e| bad(anyhow::anyhow!("--connect {e}")))?;
    }
    let sink = match viz::Sink::from_args(a.save.as_deref(), a.connect.as_deref(), a.spawn) {
        Ok(s) => s,
        Err(e) if a.require_viewer => {
            return Err(runtime(anyhow::anyhow!(
                "no Rerun viewer at {} ({}) and --require-viewer was given",
                e.url,
                e.why
            )))
        }
        Err(e) => {
            eprintln!("vsrun: warning: no Rerun viewer at {} ({}); running without it", e.url, e.why);
            None
        }
    };
    let viz = match &sink {
        Some(s) => {
            let figures = a.figures;
            let rec = viz::open_run(s, figures, &plan).map_err(runtime)?;
            viz::setup_run(&rec, &plan).map_err(runtime)?;
            let mut video = input.video_asset().map(|p| p.to_path_buf());
            // A disk without room for the asset (written first): the frames go in as images.
            if let Some(Err(why)) = video.as_deref().map(|p| viz::room_for_video_asset(s, p)) {
                eprintln!("vsrun: warning: {why}");
                video = None;
            }
            if let Some(p) = &video {
                viz::video_asset(&rec, p).map_err(runtime)?;
            }
            let recycle = input.recycler();
            let mut logger =
                viz::RunLogger::new(rec, plan.camera, video.is_some(), (2.0 * a.fps.max(1.0)).round() as usize);
            // A viewer over the network may vanish: bound the wait for its final flush
            // (the logger's own flush gives up 0.5 s before the logger is left behind).
            logger = logger.with_series_rows(s.series_rows());
            let (within, what) = (s.flush_bound(), s.describe());
            if let Some(w) = within {
                logger = logger.with_flush_timeout(w - std::time::Duration::from_millis(500));
            }
            if let viz::Sink::Save(p) = s {
                logger = logger.with_disk_watch(p);
            }
            Some(VizSink::spawn(Box::new(logger), recycle, within, &what))
        }
        None => None,
    };
    let log_fps = a.log_fps.unwrap_or(if a.features == Features::Ideal { 100.0 } else { f64::INFINITY });
    Ok(Outputs { jsonl, viz, bag: None, commands: Vec::new(), image_fps: a.image_fps, max_backlog: 8, log_fps })
}

/// What the run did, on stderr (and --stats); a file cut short is a runtime failure.
fn report(a: &Args, sum: Summary) -> Result<(), Failure> {
    let mut sum = sum;
    if let Some(p) = &a.save {
        // The recording's writer does not report a full disk; a disk left full does. The
        // logger closes the recording itself before the disk fills; a disk that filled faster
        // than it looks (another writer) is caught here.
        if let Some(free) = vservo::io::disk::free_bytes(p).filter(|&f| f < 1 << 20 && !sum.recording_closed) {
            sum.sink_errors.push(format!(
                "Rerun: {}: its filesystem is full ({free} bytes free): the recording is probably cut (`rerun rrd verify` tells)",
                p.display()
            ));
            sum.files_cut.push(format!("the recording {}", p.display()));
        }
    }
    for e in &sum.sink_errors {
        eprintln!("vsrun: warning: {e}");
    }
    eprintln!("vsrun: {}", sum.line());
    if a.profile {
        eprintln!("{}", sum.profile_text());
    }
    if let Some(p) = &a.stats {
        std::fs::write(p, serde_json::to_string_pretty(&sum.to_json()).map_err(runtime)?)
            .map_err(|e| runtime(anyhow::anyhow!("{}: {e}", p.display())))?;
    }
    if !sum.files_cut.is_empty() {
        // Every command was issued; what was written stopped early: a runtime failure.
        return Err(runtime(anyhow::anyhow!(
            "{} stopped before the run's end (see the warnings above)",
            sum.files_cut.join(" and ")
        )));
    }
    Ok(())
}

fn main() {
    common::exit_with("vsrun", run(Args::parse()))
}
