//! One typed configuration of a run — source, ROS 2, controller, limits, robot frames,
//! outputs, diagnostics — with its defaults, its checks, and what it builds: the plan's gains,
//! the runner's settings, the start pose, the input and the outputs below the viewer. `vsrun`
//! parses its arguments into a [`RunConfig`] (with the `cli` feature each part is a
//! `clap::Args`, the help text the fields' own) and runs it; code builds one with
//! [`RunConfig::new`] and sets the fields it needs. What a step has to say (a warning, which
//! gains) is returned to the caller, which prints it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::core::control::{AccelLimits, AdaptationGate, Configuration, Estimates, Gains, TimeConstants};
use crate::core::geometry::homography::NormalFit;
use crate::core::hold::Hold;
use crate::core::robot::{CommandFrame, Mounting};
use crate::io::bag::{BagError, BagSource};
use crate::io::notice::Notices;
use crate::io::plan::{Plan, PlanError};
use crate::io::ros2::detections::{DetectionTopic, Wanted};
use crate::io::ros2::{Distro, ImageTopic, ImageType, NodeSettings, Ros2Error, Ros2Node};
use crate::io::source::{
    Features, FrameSource, ImageFolder, LiveCamera, NetworkCamera, SourceError, Synthetic, Timing, VideoFile, Y4mStream,
};
use crate::run::pipeline::{
    BagImages, BagRecordSettings, BagSink, CommandSink, Decoder, Feed, Input, JsonlSink, Remote,
};
use crate::run::ros2::{Ros2OutputSettings, Ros2Outputs, TfNeeds};
use crate::run::settings::{auto_gate, auto_limits, choose_gains, FilterOn, GainsFrom, RunSettings};
use crate::sim::Scenario;

/// A run's whole configuration.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct RunConfig {
    /// The plan (from `vsplan fit`).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Source"))]
    pub plan: PathBuf,
    #[cfg_attr(feature = "cli", command(flatten))]
    pub source: SourceConfig,
    #[cfg_attr(feature = "cli", command(flatten))]
    pub ros2: Ros2Config,
    #[cfg_attr(feature = "cli", command(flatten))]
    pub controller: ControllerConfig,
    #[cfg_attr(feature = "cli", command(flatten))]
    pub limits: LimitsConfig,
    #[cfg_attr(feature = "cli", command(flatten))]
    pub robot: RobotConfig,
    #[cfg_attr(feature = "cli", command(flatten))]
    pub outputs: OutputConfig,
    #[cfg_attr(feature = "cli", command(flatten))]
    pub diagnostics: DiagnosticsConfig,
}

/// Where the frames come from, and how long the run is.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct SourceConfig {
    /// Current stream from a video file (times from the container), or "-": a YUV4MPEG2
    /// stream on standard input from another process (a simulator, `ffmpeg -f
    /// yuv4mpegpipe`, GStreamer's y4menc): mono, 4:2:0, 4:2:2 or 4:4:4, the luma used; frame
    /// k's time is k / rate unless its FRAME header says `XTIME=<seconds>`. Each frame's JSON
    /// line is written and flushed as soon as its command exists, so a plant can run in
    /// lockstep (write a frame, read its line, move, render the next).
    #[cfg_attr(feature = "cli", arg(long, group = "source", help_heading = "Source"))]
    pub video: Option<PathBuf>,
    /// With --video -: keep only the newest frame when frames arrive faster than they are
    /// processed (a free-running plant or a live stream; the dropped ones are counted), instead
    /// of every frame in order (lockstep, or a recorded stream piped in).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Source"))]
    pub latest_only: bool,
    /// Current stream from a rosbag2 recording: a bag folder (metadata.yaml beside its .mcap
    /// or .db3 files, split bags too) or one .mcap or .db3 file. Every image in order, none
    /// dropped, as fast as vsrun goes (--realtime: at the bag's clock); sensor_msgs/Image (the
    /// encodings --ros2-image reads) or CompressedImage (jpeg, png); a frame's time is its
    /// header.stamp (the log time where that is zero), from the first image's. The topic's
    /// sibling camera_info (/camera/image_raw → /camera/camera_info) is checked against the
    /// plan's camera: another camera is exit 2.
    #[cfg_attr(feature = "cli", arg(long, group = "source", value_name = "BAG", help_heading = "Source"))]
    pub bag: Option<PathBuf>,
    /// --bag: the image topic; default: the bag's only sensor_msgs/Image or CompressedImage topic.
    #[cfg_attr(feature = "cli", arg(long, value_name = "TOPIC", requires = "bag", help_heading = "Source"))]
    pub bag_topic: Option<String>,
    /// --bag: frames at the bag's own pace (its stamps) instead of as fast as vsrun goes.
    #[cfg_attr(feature = "cli", arg(long, requires = "bag", help_heading = "Source"))]
    pub realtime: bool,
    /// Current stream from an image folder (times from --fps).
    #[cfg_attr(feature = "cli", arg(long, group = "source", help_heading = "Source"))]
    pub images: Option<PathBuf>,
    /// Live camera: index (0) or device (/dev/video0) through V4L2; or a network camera, a URL
    /// through OpenCV's FFmpeg backend (rtsp://, http(s):// MJPEG, udp://, tcp://, rtmp://,
    /// srt://), or a GStreamer pipeline ("… ! appsink") where OpenCV has GStreamer. Newest frame
    /// only. A camera that drops (a read error, or --stall-timeout without a frame) is reopened
    /// with backoff (0.25 s doubling to 2 s); the gap shows as lost frames with the reason and
    /// the run goes on. Passwords in the URL are never printed or recorded.
    #[cfg_attr(feature = "cli", arg(long, group = "source", help_heading = "Source"))]
    pub camera: Option<String>,
    /// Live sources (a camera, --latest-only on a pipe, a ROS 2 topic): no frame for 5 frame
    /// periods (at least 0.25 s) is a stall, said on stderr when it starts and when it ends, a
    /// record with "stalled": true and the zero command, and counted in the summary; a camera
    /// silent for this many seconds is taken to have dropped and is reopened.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 3.0, value_name = "SECS", help_heading = "Source"))]
    pub stall_timeout: f64,
    /// Synthetic closed loop: render the target at the plant's pose, move the plant with the
    /// commands. Starts from the paper's initial pose (54)–(55, corrected) unless
    /// --start-pose or --start-offset; the truth is against the plan's desired poses.
    #[cfg_attr(feature = "cli", arg(long, group = "source", help_heading = "Source"))]
    pub synthetic: bool,
    /// Synthetic: also detect the tag up to this many pixels beyond the camera's bounds (a
    /// larger sensor with the same focal length; frames still show the camera's view). The
    /// paper's simulation has ideal features and no image boundary; 0 keeps the boundary.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 0, help_heading = "Source"))]
    pub margin: u32,
    /// --synthetic: the start pose of F in the camera frame, "rx,ry,rz,x,y,z" (rotation
    /// vector in rad, position in m) or a file with that or a 4×4 matrix.
    #[cfg_attr(
        feature = "cli",
        arg(
            long,
            value_name = "POSE",
            conflicts_with = "start_offset",
            requires = "synthetic",
            allow_hyphen_values = true,
            help_heading = "Source"
        )
    )]
    pub start_pose: Option<String>,
    /// --synthetic: start this far from the plan's first desired pose, "rx,ry,rz,x,y,z" in the
    /// camera's axes (the rotation applied on the left, the translation added); e.g.
    /// 0,0,0.2,0.05,0,0 starts 0.2 rad about the optical axis and 5 cm to the right.
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "OFFSET", requires = "synthetic", allow_hyphen_values = true, help_heading = "Source")
    )]
    pub start_offset: Option<String>,
    /// --synthetic: what the loop measures: images (render, detect) or ideal (the target
    /// points projected exactly, as the paper's simulation: no rendering, no image boundary,
    /// any --fps, e.g. 1000).
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value = "images", help_heading = "Source"))]
    pub features: Features,
    /// Stop after this much stream time, seconds. Default: a video, folder or camera runs
    /// to its end — past the plan's end the desired holds its final value with zero
    /// feed-forward, and records say `"past_plan_end": true`; --synthetic runs the plan's length.
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Source"))]
    pub duration: Option<f64>,
    /// Frame rate of --synthetic (default 30), and of --images: given, it times the images
    /// even where the folder has a timestamps.txt (as `vsplan fit` does); else the folder's
    /// timestamps.txt, else 30.
    #[cfg_attr(feature = "cli", arg(long, value_name = "FPS", help_heading = "Source"))]
    pub fps: Option<f64>,
    /// --images: a timestamps file, lines "t" or "name t" (seconds; the format vsplan fit
    /// reads). Default: timestamps.txt in the folder when there is one, else --fps.
    #[cfg_attr(feature = "cli", arg(long, requires = "images", help_heading = "Source"))]
    pub timestamps: Option<PathBuf>,
}

/// ROS 2: the node, its image topic in and its twists out.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct Ros2Config {
    /// Current stream from a ROS 2 image topic: sensor_msgs/Image (mono8, mono16, rgb8, bgr8,
    /// rgba8, bgra8, 8-bit Bayer), e.g. /camera/image_raw, or sensor_msgs/CompressedImage (jpeg,
    /// png; a topic ending in /compressed, as image_transport names it, e.g.
    /// /camera/image_raw/compressed); newest frame only, best-effort QoS (which matches
    /// sensor-data and reliable publishers). A frame's time is its header.stamp. The camera's
    /// CameraInfo (the sibling camera_info topic) is checked against the plan's camera: another
    /// camera ends the run. An image vservo cannot read (its encoding, size, step, data) is a
    /// lost frame, each kind said once and counted; a topic with nothing readable for
    /// --stall-timeout is said to be, and the twists are zero as in a stall. Twists go out on
    /// --ros2-twist's topic.
    #[cfg_attr(feature = "cli", arg(long, group = "source", value_name = "TOPIC", help_heading = "ROS 2"))]
    pub ros2_image: Option<String>,
    /// Current stream from another detector: apriltag_msgs/msg/AprilTagDetectionArray on this
    /// topic, as christianrauch/apriltag_ros publishes it (e.g. /apriltag/detections), one
    /// message a frame at its header.stamp, newest only. The plan's tag (its family and id, or
    /// a board's tags) is picked out of each message and its corners (libapriltag's, mapped to
    /// s_1..s_4) go to the controller in place of vservo's own detection; other tags are
    /// ignored, and a message without the plan's tag is a lost frame. No image topic is read.
    /// The plan's camera stands for the intrinsics (--ros2-camera-info TOPIC checks it against
    /// the detector's camera). Twists go out on --ros2-twist's topic.
    #[cfg_attr(feature = "cli", arg(long, group = "source", value_name = "TOPIC", help_heading = "ROS 2"))]
    pub ros2_detections: Option<String>,
    /// The message type of --ros2-image's topic; default: compressed when its name ends in
    /// /compressed, else raw.
    #[cfg_attr(
        feature = "cli",
        arg(long, value_enum, value_name = "TYPE", requires = "ros2_image", help_heading = "ROS 2")
    )]
    pub ros2_image_type: Option<ImageType>,
    /// The CameraInfo topic; default: camera_info beside --ros2-image's topic
    /// (/camera/image_raw → /camera/camera_info), none with --ros2-detections; "none" reads none.
    #[cfg_attr(feature = "cli", arg(long, value_name = "TOPIC", help_heading = "ROS 2"))]
    pub ros2_camera_info: Option<String>,
    /// Publish every command as geometry_msgs/TwistStamped on this topic (reliable, keep-last
    /// 10), with any source; default with --ros2-image: /servo_node/delta_twist_cmds (MoveIt
    /// Servo's). In the axes --command-frame names (camera unless given), stamped when issued;
    /// zero when lost past --hold-frames, when disabled, and once at the end. Each record also
    /// goes to ~/record (std_msgs/String); services ~/set_enabled (std_srvs/SetBool) and
    /// ~/restart (std_srvs/Trigger).
    #[cfg_attr(feature = "cli", arg(long, value_name = "TOPIC", help_heading = "ROS 2"))]
    pub ros2_twist: Option<String>,
    /// header.frame_id of the twists. Default from --command-frame: base → --ros2-base-frame,
    /// tool → --ros2-tool-frame, camera → camera_optical_frame.
    #[cfg_attr(feature = "cli", arg(long, value_name = "FRAME", help_heading = "ROS 2"))]
    pub ros2_frame_id: Option<String>,
    /// The robot's base frame in TF (the twists' frame with --command-frame base). With
    /// --ros2-image and --command-frame base but no --base-from-camera, the camera's pose in
    /// it is read from TF (/tf_static, /tf): the transform from the images' header.frame_id,
    /// said once when found; the twists are zero until it is there. With the camera in hand
    /// (--config camera-in-hand) it is followed as the arm moves.
    #[cfg_attr(feature = "cli", arg(long, value_name = "FRAME", default_value = "base_link", help_heading = "ROS 2"))]
    pub ros2_base_frame: String,
    /// The tool frame in TF (the twists' frame with --command-frame tool). With --ros2-image,
    /// the camera in hand and no --tool-from-camera, the hand–eye transform is read from TF:
    /// this frame ← the images' header.frame_id.
    #[cfg_attr(feature = "cli", arg(long, value_name = "FRAME", default_value = "tool0", help_heading = "ROS 2"))]
    pub ros2_tool_frame: String,
    /// MoveIt Servo's node, e.g. /servo_node; "none": no Servo. Default: the node whose
    /// delta_twist_cmds the twists go to (/servo_node for /servo_node/delta_twist_cmds), else
    /// none. At the start: Jazzy and later, NODE/switch_command_type TWIST (Servo ignores
    /// twists until then), the answer checked; Humble, NODE/start_servo. Said in one line, or
    /// that the service is not there within --ros2-wait. ~/set_enabled false also pauses Servo
    /// (NODE/pause_servo). NODE/status is followed: each change said with MoveIt's name for the
    /// code; while Servo reports a halt (a singularity, a collision, a joint bound) vservo holds
    /// its estimates and the plan's clock as when disabled, and resumes when it clears.
    #[cfg_attr(feature = "cli", arg(long, value_name = "NODE", help_heading = "ROS 2"))]
    pub ros2_servo: Option<String>,
    /// The ROS 2 distribution whose wire to speak where they differ: humble (24-byte GIDs in
    /// ros_discovery_info, so that Humble's graph tools name the node; Humble's MoveIt Servo
    /// interface), jazzy, kilted (16-byte GIDs; Jazzy's Servo). Default: ROS_DISTRO as a ROS
    /// installation sets it, else jazzy.
    #[cfg_attr(feature = "cli", arg(long, value_enum, value_name = "DISTRO", help_heading = "ROS 2"))]
    pub ros2_distro: Option<Distro>,
    /// The node's name.
    #[cfg_attr(feature = "cli", arg(long, value_name = "NAME", default_value = "vservo", help_heading = "ROS 2"))]
    pub ros2_node: String,
    /// The node's namespace (relative topic names resolve in it).
    #[cfg_attr(feature = "cli", arg(long, value_name = "NS", default_value = "/", help_heading = "ROS 2"))]
    pub ros2_namespace: String,
    /// Before the first frame, wait at most this long for a subscriber of the twists (0: do
    /// not wait; the first twists may reach nobody while DDS discovery runs). Also how long
    /// MoveIt Servo's services and the mount's transforms may take to appear before their
    /// absence is said (at least 5 s: discovery takes a moment).
    #[cfg_attr(feature = "cli", arg(long, value_name = "SECS", default_value_t = 0.0, help_heading = "ROS 2"))]
    pub ros2_wait: f64,
}

/// The control laws: who moves, the gains, the estimates, measurement and filtering.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct ControllerConfig {
    /// Who moves.
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value = "fixed-camera", help_heading = "Controller"))]
    pub config: Configuration,
    /// Gains: auto (the default: from the time constants below, for this plan's camera, depth
    /// and motion, and the configuration; said once the first frame is in), paper59 (the paper's
    /// noise-free (59)), paper60 (noisy (60)), in-hand, or a JSON file {k_v, k_omega, gamma1,
    /// gamma2}.
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Controller"))]
    pub gains: Option<String>,
    /// --gains auto: the time constant of e_v, seconds (K_v = z_1*/τ_v).
    #[cfg_attr(feature = "cli", arg(long, value_name = "SECS", default_value_t = 0.3, help_heading = "Controller"))]
    pub tau_v: f64,
    /// --gains auto: the time constant of e_ω, seconds (K_ω = 1/τ_ω).
    #[cfg_attr(feature = "cli", arg(long, value_name = "SECS", default_value_t = 0.7, help_heading = "Controller"))]
    pub tau_omega: f64,
    /// --gains auto: the time constant of the adaptation of ẑ_1* and ŝ_1, seconds.
    #[cfg_attr(feature = "cli", arg(long, value_name = "SECS", default_value_t = 2.0, help_heading = "Controller"))]
    pub tau_adapt: f64,
    /// Initial estimate ŝ_1(0) (fixed camera), "x,y,z" in metres. Default: the plan's s_1 (the
    /// tag's first corner in F, from its size), which the estimate converges to anyway;
    /// "0,0,0" is the paper's start, as scripts/experiments.sh runs it.
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, help_heading = "Controller")
    )]
    pub s1_hat0: Option<String>,
    /// Gaussian noise on each measured corner coordinate, σ in pixels (the paper: 1).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 0.0, help_heading = "Controller"))]
    pub noise: f64,
    /// Third-order Butterworth low-pass on the image data, cutoff in rad/s (the paper: 10).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Controller"))]
    pub filter: Option<f64>,
    /// What --filter acts on: residual (the corners' departure from the plan's desired
    /// corners p_di(t), which are added back: the planned motion is not delayed), image
    /// (the corner coordinates, as the paper's Section VIII says; its lag trails the plan),
    /// or command (an observer: the corners predicted from the last pose estimate moved by
    /// the command, corrected towards the measured ones at the cutoff; no lag for commanded
    /// motion either, the start's transient included; needs the plan's x_f*).
    #[cfg_attr(
        feature = "cli",
        arg(long, value_enum, default_value = "residual", requires = "filter", help_heading = "Controller")
    )]
    pub filter_on: FilterOn,
    /// Use the coarse R* = diag{1, −1, −1} in (5) instead of the plan's.
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Controller"))]
    pub coarse_r_star: bool,
    /// How R̄ is taken from the homography with n* known: pixels (least squares in the
    /// corners' pixels: the estimate for an accurate n*, several times less tilt noise on a
    /// small tag), frobenius (closest in H's Frobenius norm: forgiving of a rough n*), svd
    /// (the chosen candidate of the SVD decomposition, n* only choosing); auto: pixels, or
    /// frobenius with --coarse-r-star.
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value = "auto", help_heading = "Controller"))]
    pub normal_fit: NormalFitChoice,
    /// When the tag is lost (or a frame unreadable, or the homography fails): hold the last
    /// command for this many frames, then command zero. 0 commands zero at once. The
    /// adaptive estimates do not move while there is no measurement.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 0, help_heading = "Controller"))]
    pub hold_frames: u32,
    /// Evaluate the feed-forward rates ṗ_ed, Θ̇_d this many frame periods after the frame
    /// (the command is held until the next frame: ½ is the hold's midpoint; 0 is the
    /// continuous-time law evaluated at the frame time).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 0.5, help_heading = "Controller"))]
    pub ff_lead: f64,
    /// How the robot keeps a command until the next frame, which the command is corrected
    /// for: over a frame the moving body turns by ω·T, and a twist held in its own axes turns
    /// with it (on the paper's scene at 30 frames/s that alone is 0.3 px of e_v).
    /// body: the twist is kept in the moving body's axes (the paper's and the tool frame's
    /// commands, a tool-frame twist servoed by the robot; the camera in hand). spatial: kept
    /// in fixed outer axes (a fixed camera's camera or base frame: a Cartesian velocity
    /// interface, MoveIt Servo with a static command frame). none: the continuous-time law
    /// as the paper writes it. auto: body, or spatial for a fixed camera's camera and base frames.
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value_t = Hold::Auto, help_heading = "Controller"))]
    pub hold: Hold,
    /// Scale the adaptation (30), (31), (49) down while the error is large:
    /// 1/(1 + (|e_v|/(2 % of f))² + (|e_ω|/0.05 rad)²), so a far start's transient does not
    /// drive the estimates the plan gave away from it (the laws' premise is an error made by
    /// the estimates, not a start 200 px off). auto: with --gains auto; none: the paper's
    /// rates (with given gains auto is none too).
    #[cfg_attr(feature = "cli", arg(long, value_enum, default_value_t = GateChoice::Auto, help_heading = "Controller"))]
    pub adapt_gate: GateChoice,
    /// Initial estimate ẑ_1*(0), metres. Default: the plan's reference depth z_1* (known when
    /// the plan has x_f*, from planar PnP with the tag's size), which the estimate converges
    /// to anyway; 0 where the plan does not know it. `--z1-star0 0` is the paper's start
    /// (it states none; its simulation starts from zero), as scripts/experiments.sh runs it.
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Controller"))]
    pub z1_star0: Option<f64>,
    /// Seed for the corner noise.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 1, help_heading = "Controller"))]
    pub seed: u64,
}

/// Limits on the command and its rate of change.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct LimitsConfig {
    /// Limit on ‖v‖ (m/s).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = f64::INFINITY, help_heading = "Limits"))]
    pub v_max: f64,
    /// Limit on ‖ω‖ (rad/s).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = f64::INFINITY, help_heading = "Limits"))]
    pub omega_max: f64,
    /// Limit on how fast the commanded v may change, m/s² (between frames: ‖Δv‖ ≤ a_max·dt),
    /// or inf. auto: with --gains auto, z_1*·reach/τ_v² for this plan's scene (the largest
    /// command the law gives, for O_1 at the image's farthest corner, reached from rest in
    /// τ_v: it ramps the first frames' step from rest and the stop at the plan's end over a
    /// few frames); none with given gains. A lost tag still commands zero at once.
    #[cfg_attr(feature = "cli", arg(long, value_name = "M/S²", default_value = "auto", value_parser = parse_limit, help_heading = "Limits"))]
    pub a_max: Limit,
    /// Limit on how fast the commanded ω may change, rad/s², or inf. auto: with --gains
    /// auto, π/τ_ω² (a half turn's command reached from rest in τ_ω); none with given gains.
    #[cfg_attr(feature = "cli", arg(long, value_name = "RAD/S²", default_value = "auto", value_parser = parse_limit, help_heading = "Limits"))]
    pub alpha_max: Limit,
    /// Ramp the command from zero to the law's over this many seconds after the start and
    /// after a restart (0: none), so the first frames do not command a step to full speed.
    #[cfg_attr(feature = "cli", arg(long, value_name = "SECS", default_value_t = 0.0, help_heading = "Limits"))]
    pub soft_start: f64,
}

/// The frame commands are given in and how the robot carries the target or the camera.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct RobotConfig {
    /// Also give each command in a robot frame (the record's `command_in`, beside the paper's
    /// `v`, `omega`): paper (none); camera (the moving body's velocity in the camera's axes);
    /// base (the tool's velocity and angular velocity in the robot base's axes: fixed
    /// camera, needs --base-from-camera); tool (the tool's body twist: needs
    /// --tool-from-target or, in hand, --tool-from-camera). Twists of the tool are of its
    /// origin; without --tool-from-target the fixed camera's are of the target's origin O_F.
    /// With --synthetic the plant is moved by this twist, through its own kinematics.
    /// Default: paper; camera when twists go to ROS 2.
    #[cfg_attr(feature = "cli", arg(long, value_enum, help_heading = "Robot frames"))]
    pub command_frame: Option<CommandFrame>,
    /// The fixed camera's pose in the robot base: "rx,ry,rz,tx,ty,tz" (rotation vector, rad;
    /// translation, m) or a file with that or a 4×4 matrix (row-major, numpy/JSON style).
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "TRANSFORM", allow_hyphen_values = true, help_heading = "Robot frames")
    )]
    pub base_from_camera: Option<String>,
    /// Fixed camera: the target frame F (its origin O_F, z along the tag's normal) in the tool
    /// frame, as --base-from-camera.
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "TRANSFORM", allow_hyphen_values = true, help_heading = "Robot frames")
    )]
    pub tool_from_target: Option<String>,
    /// Camera-in-hand: the camera in the tool frame (the hand–eye transform), as --base-from-camera.
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "TRANSFORM", allow_hyphen_values = true, help_heading = "Robot frames")
    )]
    pub tool_from_camera: Option<String>,
}

/// Where the run goes: JSON lines, a rosbag2, the figures, the Rerun viewer.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct OutputConfig {
    /// Commands as JSON lines to this file ("-" for stdout).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Outputs"))]
    pub jsonl: Option<PathBuf>,
    /// Also write the run as a rosbag2 (MCAP, with its metadata.yaml) into this new folder:
    /// each twist as the node would publish it (geometry_msgs/TwistStamped on --ros2-twist's
    /// topic, default /servo_node/delta_twist_cmds; frame id as --ros2-frame-id; stamped when
    /// issued; a zero twist last) and each record (std_msgs/String on /vservo/record, the
    /// node's ~/record). `ros2 bag info` and `ros2 bag play` read it.
    #[cfg_attr(feature = "cli", arg(long, value_name = "DIR", help_heading = "Outputs"))]
    pub record_bag: Option<PathBuf>,
    /// --record-bag: also each frame's gray image (sensor_msgs/Image mono8 on
    /// /camera/image_raw) and the plan's camera (CameraInfo on /camera/camera_info), stamped
    /// when the frame was decoded.
    #[cfg_attr(feature = "cli", arg(long, requires = "record_bag", help_heading = "Outputs"))]
    pub record_bag_images: bool,
    /// Write the run's figures (frames, frames/s, latency percentiles, stage costs) to this
    /// JSON file (what scripts/bench.sh reads).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Outputs"))]
    pub stats: Option<PathBuf>,
    /// Save the Rerun recording to this .rrd file.
    #[cfg_attr(feature = "cli", arg(long, conflicts_with_all = ["connect", "spawn"], help_heading = "Rerun viewer"))]
    pub save: Option<PathBuf>,
    /// Stream to a running Rerun viewer (e.g. rerun+http://127.0.0.1:9876/proxy). Checked at
    /// the start: when nothing listens there the run goes on without it (a warning), unless
    /// --require-viewer. A viewer never delays a command; at the end vsrun waits at most
    /// 2 s for it to take the rest of the recording.
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Rerun viewer"))]
    pub connect: Option<String>,
    /// With --connect: fail (exit 1) when the viewer cannot be reached at the start.
    #[cfg_attr(feature = "cli", arg(long, requires = "connect", help_heading = "Rerun viewer"))]
    pub require_viewer: bool,
    /// Spawn a Rerun viewer.
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Rerun viewer"))]
    pub spawn: bool,
    /// Name the recording's plots after the paper's figures this run reproduces: noise-free
    /// (Figs 5–10), noise (11–16), coarse-r-star (17–18), e.g. "Fig. 11 translation error".
    #[cfg_attr(feature = "cli", arg(long, value_enum, help_heading = "Rerun viewer"))]
    pub figures: Option<Figures>,
    /// Rerun: frames of sources other than an MP4 video (H.264/H.265/AV1, logged as the video
    /// asset plus one frame reference per frame, never re-encoded) are logged as JPEG at most
    /// this often (per second of stream time; the default keeps every frame of a 30 fps
    /// stream); 0 logs no images. Overlays and signals are logged every frame regardless.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 30.0, help_heading = "Rerun viewer"))]
    pub image_fps: f64,
    /// Rerun: frames logged per second of stream time (the JSON lines keep every frame).
    /// Default: every frame, or 100 a second with --features ideal (a 1 kHz loop outruns the
    /// logger).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Rerun viewer"))]
    pub log_fps: Option<f64>,
}

/// What helps to find out what a run does.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct DiagnosticsConfig {
    /// Search every frame in full instead of a window around the tag's predicted quad
    /// (the tracker falls back to the full frame by itself when the window misses).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Diagnostics"))]
    pub no_track: bool,
    /// Print what each stage of the per-frame path costs and the latency from frame decoded
    /// to command (tracking and full-frame frames apart).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Diagnostics"))]
    pub profile: bool,
    /// The corners as libapriltag gives them, without vservo's sub-pixel edge fit: for
    /// timing the fit (`scripts/stage_profile.sh`), not for servoing (the corners are worse).
    #[cfg_attr(feature = "cli", arg(long, help_heading = "Diagnostics"))]
    pub no_edge_fit: bool,
}

/// How R̄ is taken from the homography (`--normal-fit`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum NormalFitChoice {
    Auto,
    Pixels,
    Frobenius,
    Svd,
}

/// Whether the adaptation is gated by the error (`--adapt-gate`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum GateChoice {
    Auto,
    None,
}

impl std::fmt::Display for GateChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            GateChoice::Auto => "auto",
            GateChoice::None => "none",
        })
    }
}

/// An acceleration limit: `auto` (what goes with the gains) or a number (`inf`: none).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Limit {
    Auto,
    Value(f64),
}

/// Parses `auto` or a number.
pub fn parse_limit(s: &str) -> Result<Limit, String> {
    match s {
        "auto" => Ok(Limit::Auto),
        _ => s.parse().map(Limit::Value).map_err(|_| format!("not auto nor a number: {s:?}")),
    }
}

impl Limit {
    /// The limit, `auto` taken from the derived one (infinite where none goes with the gains).
    pub fn or(self, auto: Option<f64>) -> f64 {
        match self {
            Limit::Auto => auto.unwrap_or(f64::INFINITY),
            Limit::Value(v) => v,
        }
    }
}

/// Which of the paper's figures a run reproduces: its plots carry their numbers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Figures {
    /// Figs 5–10, the noise-free case.
    NoiseFree,
    /// Figs 11–16, the noise-injected case.
    Noise,
    /// Figs 17–18, noise with the coarse R*.
    CoarseRStar,
}

impl RunConfig {
    /// The defaults (as `vsrun --plan PLAN` has them) for a run of `plan`; a source is still to
    /// be chosen (`source.video`, `.images`, `.bag`, `.camera`, `.synthetic`, or `ros2.ros2_image`).
    pub fn new(plan: impl Into<PathBuf>) -> Self {
        Self {
            plan: plan.into(),
            source: SourceConfig {
                video: None,
                latest_only: false,
                bag: None,
                bag_topic: None,
                realtime: false,
                images: None,
                camera: None,
                stall_timeout: 3.0,
                synthetic: false,
                margin: 0,
                start_pose: None,
                start_offset: None,
                features: Features::Images,
                duration: None,
                fps: None,
                timestamps: None,
            },
            ros2: Ros2Config {
                ros2_image: None,
                ros2_detections: None,
                ros2_image_type: None,
                ros2_camera_info: None,
                ros2_twist: None,
                ros2_frame_id: None,
                ros2_base_frame: "base_link".into(),
                ros2_tool_frame: "tool0".into(),
                ros2_servo: None,
                ros2_distro: None,
                ros2_node: "vservo".into(),
                ros2_namespace: "/".into(),
                ros2_wait: 0.0,
            },
            controller: ControllerConfig {
                config: Configuration::FixedCamera,
                gains: None,
                tau_v: 0.3,
                tau_omega: 0.7,
                tau_adapt: 2.0,
                s1_hat0: None,
                noise: 0.0,
                filter: None,
                filter_on: FilterOn::Residual,
                coarse_r_star: false,
                normal_fit: NormalFitChoice::Auto,
                hold_frames: 0,
                ff_lead: 0.5,
                hold: Hold::Auto,
                adapt_gate: GateChoice::Auto,
                z1_star0: None,
                seed: 1,
            },
            limits: LimitsConfig {
                v_max: f64::INFINITY,
                omega_max: f64::INFINITY,
                a_max: Limit::Auto,
                alpha_max: Limit::Auto,
                soft_start: 0.0,
            },
            robot: RobotConfig {
                command_frame: None,
                base_from_camera: None,
                tool_from_target: None,
                tool_from_camera: None,
            },
            outputs: OutputConfig {
                jsonl: None,
                record_bag: None,
                record_bag_images: false,
                stats: None,
                save: None,
                connect: None,
                require_viewer: false,
                spawn: false,
                figures: None,
                image_fps: 30.0,
                log_fps: None,
            },
            diagnostics: DiagnosticsConfig { no_track: false, profile: false, no_edge_fit: false },
        }
    }
}

/// Why a configuration cannot run.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A flag's value, or flags that do not go together.
    #[error("{0}")]
    Flag(String),
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error(transparent)]
    Bag(#[from] BagError),
    /// A frame source that cannot be opened for another reason than its input (standard input
    /// a terminal, a target that cannot be drawn).
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Ros2(#[from] Ros2Error),
    /// A file that cannot be created.
    #[error("{path}: {why}")]
    Create { path: PathBuf, why: String },
}

impl ConfigError {
    /// Bad input (exit 2) rather than a runtime failure (exit 1): everything but a ROS 2 node
    /// that cannot start (a name, ROS_DOMAIN_ID or ROS_DISTRO that is not valid is bad input).
    pub fn is_bad_input(&self) -> bool {
        match self {
            ConfigError::Ros2(e) => {
                matches!(e, Ros2Error::BadName { .. } | Ros2Error::BadDomain(_) | Ros2Error::BadDistro(_))
            }
            _ => true,
        }
    }
}

fn flag(why: impl Into<String>) -> ConfigError {
    ConfigError::Flag(why.into())
}

/// Who moves, the frame commands are given in, how the robot carries the target or camera,
/// and the hold the robot gives the command (`--hold` made definite).
#[derive(Clone, Debug)]
pub struct RobotFrames {
    pub configuration: Configuration,
    pub command_frame: CommandFrame,
    pub mounting: Mounting,
    pub hold: Hold,
    /// What the mounting still needs from TF (with --ros2-image and no mounting flag for it).
    pub tf: Option<TfNeeds>,
}

/// The gains and what goes with them.
#[derive(Clone, Debug)]
pub struct GainChoice {
    pub gains: Gains,
    /// Which gains and what they are, to be said.
    pub line: String,
    pub gate: Option<AdaptationGate>,
    /// The acceleration limits `auto` stands for (none with given gains).
    pub auto_limits: Option<AccelLimits>,
}

/// The start of a synthetic loop: the plan's desired poses when it knows the reference pose
/// (the truth), and the start pose from the flags (always there).
#[derive(Clone, Debug)]
pub struct Start {
    pub plan_scenario: Option<Scenario>,
    pub scenario: Scenario,
    /// What to say (the start's warnings).
    pub notes: Vec<String>,
}

/// ẑ_1*(0), ŝ_1(0), and where they come from.
#[derive(Clone, Debug)]
pub struct InitialEstimates {
    pub estimates: Estimates,
    pub from: String,
}

/// A rigid transform from a flag: inline "rx,ry,rz,tx,ty,tz" or a file holding that or a
/// 4×4 matrix (see [`crate::core::robot::parse_transform`]).
pub fn read_transform(name: &str, arg: &str) -> Result<nalgebra::Isometry3<f64>, ConfigError> {
    let path = Path::new(arg);
    let (text, from) = if path.is_file() {
        (
            std::fs::read_to_string(path).map_err(|e| flag(format!("{name} {arg}: {e}")))?,
            format!("{name} {}", path.display()),
        )
    } else {
        (arg.to_string(), format!("{name} {arg:?}"))
    };
    crate::core::robot::parse_transform(&text).map_err(|e| {
        let hint = if path.is_file() || arg.contains(',') { "" } else { " (nor a readable file)" };
        flag(format!("{from}: {e}{hint}"))
    })
}

/// The YUV4MPEG2 stream on standard input (`--video -`, `vsplan record -`). Refuses a
/// terminal: frames come from another process, e.g. `ffmpeg -i in.mp4 -f yuv4mpegpipe -pix_fmt
/// gray - | vsrun --video - …`.
pub fn stdin_stream() -> Result<Y4mStream, ConfigError> {
    // SAFETY: isatty only reads the descriptor's state.
    if unsafe { libc::isatty(0) } == 1 {
        return Err(ConfigError::Input("-: standard input is a terminal; pipe a YUV4MPEG2 stream into it (e.g. ffmpeg -i in.mp4 -f yuv4mpegpipe -pix_fmt gray - | …)".into()));
    }
    crate::io::source::widen_stdin_pipe();
    Ok(Y4mStream::open(Box::new(std::io::stdin()), "standard input")?)
}

impl RunConfig {
    /// The flags' own checks, before anything is read.
    pub fn check_flags(&self) -> Result<(), ConfigError> {
        let s = &self.source;
        if s.margin > 0 && !s.synthetic {
            return Err(flag("--margin applies to --synthetic only"));
        }
        if let Some(d) = s.duration {
            if !(d > 0.0) {
                return Err(flag(format!("--duration must be > 0 s, got {d}")));
            }
        }
        if s.features == Features::Ideal && !s.synthetic {
            return Err(flag("--features ideal applies to --synthetic only"));
        }
        if s.features == Features::Ideal && s.margin > 0 {
            return Err(flag("--margin has no meaning with --features ideal (ideal features have no image boundary)"));
        }
        let fps = self.fps();
        if !(fps.is_finite() && fps > 0.0 && fps <= 100_000.0) {
            return Err(flag(format!("--fps must be in (0, 100000], got {fps}")));
        }
        if s.margin > 4096 {
            return Err(flag(format!("--margin {} px is too large (at most 4096)", s.margin)));
        }
        if self.ros2.ros2_camera_info.is_some() && !self.ros2_input() {
            return Err(flag("--ros2-camera-info needs --ros2-image or --ros2-detections"));
        }
        Ok(())
    }

    /// The numbers that need no plan to be checked (after the plan and gains, as always).
    pub fn check_numbers(&self) -> Result<(), ConfigError> {
        let (c, l, o) = (&self.controller, &self.limits, &self.outputs);
        for (name, v) in [
            ("--v-max", l.v_max),
            ("--omega-max", l.omega_max),
            ("--a-max", l.a_max.or(None)),
            ("--alpha-max", l.alpha_max.or(None)),
        ] {
            // A negative limit would reverse the command; NaN would let anything through.
            if !(v > 0.0) {
                return Err(flag(format!("{name} must be > 0 (or inf for no limit), got {v}")));
            }
        }
        if !(l.soft_start.is_finite() && l.soft_start >= 0.0) {
            return Err(flag(format!("--soft-start must be ≥ 0 s, got {}", l.soft_start)));
        }
        if c.z1_star0.is_some_and(|z| !(z.is_finite() && z.abs() <= 1e6)) {
            return Err(flag("--z1-star0 must be a finite depth in metres"));
        }
        if !(c.noise >= 0.0 && c.noise.is_finite()) {
            return Err(flag(format!("--noise must be ≥ 0, got {}", c.noise)));
        }
        if !(c.ff_lead.is_finite() && (0.0..=2.0).contains(&c.ff_lead)) {
            return Err(flag(format!("--ff-lead must be in [0, 2] frame periods, got {}", c.ff_lead)));
        }
        if o.log_fps.is_some_and(|f| !(f > 0.0)) {
            return Err(flag("--log-fps must be > 0"));
        }
        if !(o.image_fps >= 0.0 && o.image_fps.is_finite()) {
            return Err(flag(format!("--image-fps must be ≥ 0, got {}", o.image_fps)));
        }
        let st = self.source.stall_timeout;
        if !(st.is_finite() && (0.1..=3600.0).contains(&st)) {
            return Err(flag(format!("--stall-timeout must be in [0.1, 3600] s, got {st}")));
        }
        Ok(())
    }

    /// The frame rate of a synthetic loop (and of a folder without times): --fps, else 30.
    pub fn fps(&self) -> f64 {
        self.source.fps.unwrap_or(30.0)
    }

    /// Whether twists go to ROS 2.
    pub fn ros2_twists(&self) -> bool {
        self.ros2.ros2_twist.is_some() || self.ros2_input()
    }

    /// Whether the frames come from ROS 2 (images, or another detector's tags).
    pub fn ros2_input(&self) -> bool {
        self.ros2.ros2_image.is_some() || self.ros2.ros2_detections.is_some()
    }

    /// Who moves, the frame commands are given in, the mounting and the hold.
    pub fn robot_frames(&self) -> Result<RobotFrames, ConfigError> {
        let r = &self.robot;
        let transform = |name: &str, s: &Option<String>| s.as_deref().map(|s| read_transform(name, s)).transpose();
        let mounting = Mounting {
            base_from_camera: transform("--base-from-camera", &r.base_from_camera)?,
            tool_from_target: transform("--tool-from-target", &r.tool_from_target)?,
            tool_from_camera: transform("--tool-from-camera", &r.tool_from_camera)?,
        };
        let command_frame = match r.command_frame {
            Some(CommandFrame::Paper) if self.ros2_twists() => {
                return Err(flag(
                    "--command-frame paper has no ROS frame for the twists: give camera, base (with --base-from-camera) or tool",
                ))
            }
            Some(f) => f,
            None if self.ros2_twists() => CommandFrame::Camera,
            None => CommandFrame::Paper,
        };
        let configuration = self.controller.config;
        if configuration == Configuration::CameraInHand && mounting.base_from_camera.is_some() {
            return Err(flag("--base-from-camera is the fixed camera's extrinsics; with the camera in hand it moves"));
        }
        let tf = self.tf_needs(configuration, command_frame, &mounting);
        // What TF will give stands in for the check (the run holds until it is there).
        let mut checked = mounting;
        if let Some(t) = &tf {
            if t.base_from_camera {
                checked.base_from_camera.get_or_insert_with(nalgebra::Isometry3::identity);
            }
            if t.tool_from_camera {
                checked.tool_from_camera.get_or_insert_with(nalgebra::Isometry3::identity);
            }
        }
        crate::core::robot::check(configuration, command_frame, &checked).map_err(|e| flag(e.to_string()))?;
        let hold = self.controller.hold.resolve(configuration, command_frame).map_err(|e| flag(e.to_string()))?;
        Ok(RobotFrames { configuration, command_frame, mounting, hold, tf })
    }

    /// What TF is to give: with --ros2-image or --ros2-detections (whose headers name the
    /// camera's frame), the transforms the command frame needs that no flag gave.
    fn tf_needs(&self, configuration: Configuration, frame: CommandFrame, m: &Mounting) -> Option<TfNeeds> {
        if !self.ros2_input() {
            return None;
        }
        let (base_from_camera, tool_from_camera) = match (configuration, frame) {
            (Configuration::FixedCamera, CommandFrame::Base) => (m.base_from_camera.is_none(), false),
            (Configuration::CameraInHand, CommandFrame::Tool) => (false, m.tool_from_camera.is_none()),
            (Configuration::CameraInHand, CommandFrame::Base) => (true, m.tool_from_camera.is_none()),
            _ => (false, false),
        };
        (base_from_camera || tool_from_camera).then(|| TfNeeds {
            configuration,
            base_frame: self.ros2.ros2_base_frame.clone(),
            tool_frame: self.ros2.ros2_tool_frame.clone(),
            given: *m,
            base_from_camera,
            tool_from_camera,
        })
    }

    /// The gains: from time constants for this plan's scene (the default, or `--gains auto`),
    /// a paper preset, or a JSON file; and the adaptation gate and the acceleration limits
    /// that go with them (`--adapt-gate`, `--a-max`, `--alpha-max`).
    pub fn gains(&self, plan: &Plan) -> Result<GainChoice, ConfigError> {
        let c = &self.controller;
        let tc = TimeConstants { tau_v: c.tau_v, tau_omega: c.tau_omega, tau_z: c.tau_adapt, tau_s: c.tau_adapt };
        tc.validate().map_err(|e| flag(format!("--tau-v, --tau-omega, --tau-adapt: {e}")))?;
        let from = match c.gains.as_deref() {
            None | Some("auto") => GainsFrom::Auto(tc),
            Some(s) => {
                match Gains::preset(s) {
                    Some(gains) => GainsFrom::Given { gains, from: format!("preset {s}") },
                    None => {
                        let text = std::fs::read_to_string(s).map_err(|e| {
                        flag(format!("--gains {s:?}: not a preset (auto, paper59, paper60, in-hand) nor a readable file: {e}"))
                    })?;
                        let gains = serde_json::from_str(&text).map_err(|e| flag(format!("--gains {s}: {e}")))?;
                        GainsFrom::Given { gains, from: format!("file {s}") }
                    }
                }
            }
        };
        let (gains, line) = choose_gains(plan, c.config, &from).map_err(|e| flag(e.to_string()))?;
        let gate = match c.adapt_gate {
            GateChoice::Auto => auto_gate(plan, &from),
            GateChoice::None => None,
        };
        Ok(GainChoice { gains, line, gate, auto_limits: auto_limits(plan, &from) })
    }

    /// The acceleration limits: given, or `auto`'s.
    pub fn accel_limits(&self, auto: Option<AccelLimits>) -> AccelLimits {
        AccelLimits {
            a_max: self.limits.a_max.or(auto.map(|l| l.a_max)),
            alpha_max: self.limits.alpha_max.or(auto.map(|l| l.alpha_max)),
        }
    }

    /// What the acceleration limits are and where they come from, to be said.
    pub fn limits_line(&self, l: &AccelLimits) -> String {
        let one = |value: f64, arg: Limit, unit: &str, auto_why: &str| match (arg, value.is_finite()) {
            (_, false) => "none".to_string(),
            (Limit::Auto, true) => format!("{value:.3} {unit} (auto: {auto_why})"),
            (Limit::Value(_), true) => format!("{value:.3} {unit} (given)"),
        };
        let (a_max, alpha_max) = (self.limits.a_max, self.limits.alpha_max);
        let v = one(l.a_max, a_max, "m/s²", "z_1*·reach/τ_v², the largest command from rest in τ_v");
        let w = one(l.alpha_max, alpha_max, "rad/s²", "π/τ_ω², a half turn's command from rest in τ_ω");
        // Why auto gave none (not said when both were given as inf).
        let auto_none =
            a_max == Limit::Auto && !l.a_max.is_finite() || alpha_max == Limit::Auto && !l.alpha_max.is_finite();
        let none_why =
            if auto_none { " (auto limits go with --gains auto and a plan that knows its depth)" } else { "" };
        format!("command's acceleration limited to ‖v̇‖ {v}, ‖ω̇‖ {w}{none_why}")
    }

    /// How long the run goes: --duration, else a decoded stream to its end and the synthetic
    /// loop the plan's length.
    pub fn duration(&self, plan: &Plan) -> f64 {
        self.source.duration.unwrap_or(if self.source.synthetic { plan.trajectory.end() } else { f64::INFINITY })
    }

    /// The synthetic loop's scenario: the plan's desired poses when it knows the reference
    /// pose (the truth), and the start pose from the flags.
    pub fn start(&self, plan: &Plan) -> Result<Start, ConfigError> {
        let s = &self.source;
        let mut notes = Vec::new();
        // The synthetic loop's truth: the plan's own desired poses (reconstructed from its
        // trajectory, 100 per second), when the plan knows the reference pose.
        let plan_scenario = if s.synthetic { plan.scenario(0.01) } else { None };
        if s.synthetic && plan_scenario.is_none() {
            notes.push("the plan does not know the reference pose (x_f*: R* was given, not estimated), so the synthetic run has no truth".to_string());
        }
        let mut scenario = plan_scenario.clone().unwrap_or(Scenario { camera: plan.camera, ..Scenario::paper() });
        if let Some(p) = &s.start_pose {
            scenario.initial = read_transform("--start-pose", p)?;
        }
        if let Some(o) = &s.start_offset {
            if plan_scenario.is_none() {
                return Err(flag("--start-offset needs the plan's desired poses, and this plan does not know the reference pose (x_f*); give --start-pose"));
            }
            let off = read_transform("--start-offset", o)?;
            let d0 = scenario.desired_pose(plan.trajectory.start());
            scenario.initial = nalgebra::Isometry3::from_parts(
                nalgebra::Translation3::from(d0.translation.vector + off.translation.vector),
                off.rotation * d0.rotation,
            );
        }
        if s.synthetic {
            // Where the start pose puts the target: in front of the camera, in the view.
            let seen = scenario.project(&scenario.initial);
            let (w, h) = (plan.camera.width_px as f64, plan.camera.height_px as f64);
            match seen {
                None => return Err(flag("the start pose puts the target behind the camera")),
                Some(p)
                    if s.features == Features::Images
                        && !p.iter().all(|q| q.x >= 0.0 && q.y >= 0.0 && q.x < w && q.y < h)
                        && s.margin == 0 =>
                {
                    notes.push(format!("the start pose puts the target partly outside the {w}×{h} view (give --start-pose or --start-offset)"));
                }
                _ => {}
            }
        }
        Ok(Start { plan_scenario, scenario, notes })
    }

    /// ẑ_1*(0) and ŝ_1(0): from the flags, else what the plan knows (its reference depth, the
    /// tag's first corner), else the paper's zeros; and a line saying which.
    pub fn initial_estimates(
        &self,
        plan: &Plan,
        configuration: Configuration,
    ) -> Result<InitialEstimates, ConfigError> {
        let c = &self.controller;
        let s1 = match &c.s1_hat0 {
            Some(text) => {
                let v: Vec<f64> = text
                    .split(',')
                    .map(|x| x.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| flag(format!("--s1-hat0 {text:?}: not three numbers x,y,z (metres)")))?;
                if v.len() != 3 || v.iter().any(|x| !(x.is_finite() && x.abs() <= 1e6)) {
                    return Err(flag(format!("--s1-hat0 {text:?}: not three finite numbers x,y,z (metres)")));
                }
                Some((nalgebra::Vector3::new(v[0], v[1], v[2]), format!("--s1-hat0 {text}")))
            }
            None => None,
        };
        let z1 = c.z1_star0.map(|z| (z, format!("--z1-star0 {z}")));
        let (estimates, from) = crate::run::settings::initial_estimates(
            plan,
            configuration,
            z1.as_ref().map(|(z, by)| (*z, by.as_str())),
            s1.as_ref().map(|(v, by)| (*v, by.as_str())),
        );
        Ok(InitialEstimates { estimates, from })
    }

    /// The runner's settings.
    pub fn settings(
        &self,
        frames: &RobotFrames,
        gains: &GainChoice,
        limits: AccelLimits,
        initial: InitialEstimates,
    ) -> RunSettings {
        let (c, l) = (&self.controller, &self.limits);
        RunSettings {
            configuration: frames.configuration,
            gains: gains.gains,
            noise_sigma_px: c.noise,
            filter_cutoff_rad_s: c.filter,
            filter_on: c.filter_on,
            // The coarse R* = diag{1, −1, −1} of (5).
            r_star_override: c.coarse_r_star.then(|| {
                nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(
                    1.0, -1.0, -1.0,
                )))
            }),
            v_max: l.v_max,
            omega_max: l.omega_max,
            a_max: limits.a_max,
            alpha_max: limits.alpha_max,
            soft_start_secs: l.soft_start,
            seed: c.seed,
            initial_estimates: initial.estimates,
            initial_from: initial.from,
            feedforward_lead: c.ff_lead,
            hold: frames.hold,
            adaptation_gate: gains.gate,
            hold_frames: c.hold_frames,
            command_frame: frames.command_frame,
            mounting: frames.mounting.clone(),
            normal_fit: match c.normal_fit {
                NormalFitChoice::Auto => None,
                NormalFitChoice::Pixels => Some(NormalFit::Pixels),
                NormalFitChoice::Frobenius => Some(NormalFit::Frobenius),
                NormalFitChoice::Svd => Some(NormalFit::None),
            },
        }
    }

    /// The ROS 2 node, when images come from or twists go to ROS 2.
    pub fn ros2_node(&self, notices: Notices) -> Result<Option<Ros2Node>, ConfigError> {
        let r = &self.ros2;
        if !self.ros2_twists() {
            if r.ros2_frame_id.is_some() || r.ros2_wait != 0.0 || r.ros2_servo.is_some() || r.ros2_distro.is_some() {
                return Err(flag(
                    "--ros2-frame-id, --ros2-wait, --ros2-servo and --ros2-distro need --ros2-twist, --ros2-image or --ros2-detections",
                ));
            }
            return Ok(None);
        }
        if !(r.ros2_wait.is_finite() && (0.0..=3600.0).contains(&r.ros2_wait)) {
            return Err(flag(format!("--ros2-wait must be in [0, 3600] s, got {}", r.ros2_wait)));
        }
        for (name, f) in [("--ros2-base-frame", &r.ros2_base_frame), ("--ros2-tool-frame", &r.ros2_tool_frame)] {
            if f.trim().is_empty() {
                return Err(flag(format!("{name} must not be empty")));
            }
        }
        let settings = NodeSettings::from_env(&r.ros2_node, &r.ros2_namespace)?.with_distro(r.ros2_distro);
        Ok(Some(Ros2Node::open(settings, notices)?))
    }

    /// The twists' topic: --ros2-twist's, else MoveIt Servo's.
    pub fn twist_topic(&self) -> String {
        self.ros2.ros2_twist.clone().unwrap_or_else(|| "/servo_node/delta_twist_cmds".to_string())
    }

    /// header.frame_id of the twists: --ros2-frame-id, else the command frame's name in TF.
    pub fn twist_frame_id(&self, frame: CommandFrame) -> Result<String, ConfigError> {
        let frame_id = self.ros2.ros2_frame_id.clone().unwrap_or_else(|| match frame {
            CommandFrame::Base => self.ros2.ros2_base_frame.clone(),
            CommandFrame::Tool => self.ros2.ros2_tool_frame.clone(),
            CommandFrame::Camera | CommandFrame::Paper => "camera_optical_frame".to_string(),
        });
        if frame_id.trim().is_empty() {
            return Err(flag("--ros2-frame-id must not be empty"));
        }
        Ok(frame_id)
    }

    /// MoveIt Servo's node: --ros2-servo (none: no Servo), else the one whose
    /// delta_twist_cmds the twists go to.
    pub fn servo_node(&self) -> Option<String> {
        match self.ros2.ros2_servo.as_deref() {
            Some("none") => None,
            Some(n) => Some(n.to_string()),
            None => crate::io::ros2::servo::servo_of_twist_topic(&self.twist_topic()),
        }
    }

    /// The twist and record publishers, the services, MoveIt Servo's handshake and status and
    /// the mount from TF, on the node; and what to say ("warning: …" ones as warnings: no
    /// subscriber within --ros2-wait).
    pub fn ros2_outputs(
        &self,
        node: Ros2Node,
        frames: &RobotFrames,
        remote: Arc<Remote>,
    ) -> Result<(Box<dyn CommandSink>, Vec<String>), ConfigError> {
        let mut notes = Vec::new();
        let s = &node.settings;
        if s.distro_from != "default" {
            let wire = if s.distro.gids_of_24_bytes() {
                "24-byte GIDs in ros_discovery_info beside the 16-byte ones; Humble's MoveIt Servo interface"
            } else {
                "16-byte GIDs in ros_discovery_info; Jazzy's MoveIt Servo interface"
            };
            notes.push(format!("ROS 2 wire: {} ({}): {wire}", s.distro.name(), s.distro_from));
        }
        let wait = self.ros2.ros2_wait;
        let settings = Ros2OutputSettings {
            twist_topic: self.twist_topic(),
            frame_id: self.twist_frame_id(frames.command_frame)?,
            servo: self.servo_node(),
            tf: frames.tf.clone(),
            discovery_wait: std::time::Duration::from_secs_f64(wait.max(5.0)),
        };
        let out = Ros2Outputs::open(node, &settings, remote)?;
        if wait > 0.0 && !out.wait_for_subscriber(std::time::Duration::from_secs_f64(wait)) {
            notes.push(format!(
                "warning: no subscriber of {} within --ros2-wait {wait} s; going on",
                settings.twist_topic
            ));
        }
        Ok((Box::new(out), notes))
    }

    /// The rosbag2 the run is written into (`--record-bag`).
    pub fn bag_output(&self, plan: &Plan, frame: CommandFrame, input: &Input) -> Result<Option<BagSink>, ConfigError> {
        let Some(dir) = &self.outputs.record_bag else { return Ok(None) };
        let ns = self.ros2.ros2_namespace.trim_end_matches('/');
        let settings = BagRecordSettings {
            dir: dir.clone(),
            twist_topic: self.twist_topic(),
            twist_frame_id: self.twist_frame_id(frame)?,
            record_topic: format!("{ns}/{}/record", self.ros2.ros2_node),
            images: self.outputs.record_bag_images.then(|| BagImages {
                image_topic: "/camera/image_raw".into(),
                info_topic: "/camera/camera_info".into(),
                frame_id: "camera_optical_frame".into(),
                camera: plan.camera,
            }),
        };
        Ok(Some(BagSink::spawn(settings, Some(input.recycler()))?))
    }

    /// The JSON-lines writer (`--jsonl`), on its own thread.
    pub fn jsonl_output(&self) -> Result<Option<JsonlSink>, ConfigError> {
        Ok(match &self.outputs.jsonl {
            Some(p) if p.as_os_str() == "-" => Some(JsonlSink::spawn_stdout()),
            Some(p) => {
                let f = std::fs::File::create(p)
                    .map_err(|e| ConfigError::Create { path: p.clone(), why: e.to_string() })?;
                Some(JsonlSink::spawn_file(f, p))
            }
            None => None,
        })
    }

    /// Frames to the logger per second of stream time.
    pub fn log_fps(&self) -> f64 {
        self.outputs.log_fps.unwrap_or(if self.source.features == Features::Ideal { 100.0 } else { f64::INFINITY })
    }

    /// The source the configuration names, decoding on its own thread (or the renderer on the
    /// command's path); and what to say of it (a bag's CameraInfo against the plan's camera).
    pub fn open_input(
        &self,
        plan: &Plan,
        start: &Start,
        frames: &RobotFrames,
        duration: f64,
        mut node: Option<&mut Ros2Node>,
    ) -> Result<(Input, Vec<String>), ConfigError> {
        let s = &self.source;
        let mut notes = Vec::new();
        let decoded = |src: Box<dyn FrameSource + Send>, feed| Input::Decoded(Decoder::spawn(src, feed));
        if s.latest_only && s.video.as_deref() != Some(Path::new("-")) {
            return Err(flag("--latest-only applies to --video - only (a live camera always keeps the newest frame)"));
        }
        let input = if s.video.as_deref().is_some_and(|v| v.as_os_str() == "-") {
            let feed = if s.latest_only { Feed::Latest } else { Feed::Queue };
            decoded(Box::new(stdin_stream()?), feed)
        } else if let Some(v) = &s.video {
            decoded(Box::new(VideoFile::open(v)?), Feed::Queue)
        } else if let Some(b) = &s.bag {
            let src = BagSource::open(b, s.bag_topic.as_deref(), s.realtime)?;
            if let Some(info) = src.camera_info() {
                use crate::io::ros2::image::{check_camera_info, CameraCheck};
                match check_camera_info(info, &plan.camera) {
                    CameraCheck::Agrees => {
                        notes.push(format!("{}: its CameraInfo agrees with the plan's camera", src.describe()))
                    }
                    CameraCheck::Differs(m) => notes.push(format!("warning: {}: {m}", src.describe())),
                    CameraCheck::Conflicts(m) => return Err(ConfigError::Input(format!("{}: {m}", src.describe()))),
                }
            }
            decoded(Box::new(src), Feed::Queue)
        } else if let Some(d) = &s.images {
            let timing = Timing::for_folder(d, s.fps, s.timestamps.as_deref());
            decoded(Box::new(ImageFolder::open(d, &timing)?), Feed::Queue)
        } else if let Some(c) = &s.camera {
            let timeout = std::time::Duration::from_secs_f64(s.stall_timeout);
            if crate::io::source::is_stream_spec(c) {
                decoded(Box::new(NetworkCamera::open_with(c, timeout)?), Feed::Latest)
            } else {
                decoded(Box::new(LiveCamera::open_with(c, timeout)?), Feed::Latest)
            }
        } else if let (Some(topic), Some(node)) = (&self.ros2.ros2_image, node.as_deref_mut()) {
            let kind = self.ros2.ros2_image_type.unwrap_or_else(|| ImageType::of_topic(topic));
            // image_transport's …/compressed is a transport of the base topic, whose sibling
            // the camera_info is: /camera/image_raw/compressed → /camera/camera_info.
            let base = match kind {
                ImageType::Compressed => topic.trim_end_matches('/').strip_suffix("/compressed").unwrap_or(topic),
                ImageType::Raw => topic.as_str(),
            };
            let info = match self.ros2.ros2_camera_info.as_deref() {
                Some("none") => None,
                Some(t) => Some(t.to_string()),
                None => Some(crate::io::ros2::camera_info_topic(base)),
            };
            let timeout = std::time::Duration::from_secs_f64(s.stall_timeout);
            let src = ImageTopic::open(node, topic, kind, info.as_deref(), plan.camera, timeout)?;
            notes.push(format!("images from {}", src.describe()));
            decoded(Box::new(src), Feed::Latest)
        } else if let (Some(topic), Some(node)) = (&self.ros2.ros2_detections, node.as_deref_mut()) {
            // apriltag_ros has no sibling camera_info of its own topic: the plan's camera
            // stands unless a topic is named.
            let info = self.ros2.ros2_camera_info.as_deref().filter(|t| *t != "none");
            let timeout = std::time::Duration::from_secs_f64(s.stall_timeout);
            let wanted = Wanted::of_plan(plan);
            let src = DetectionTopic::open(node, topic, info, plan.camera, wanted, timeout)?;
            notes.push(format!(
                "tags from {}: no image read, the detector's corners go to the controller",
                src.describe()
            ));
            decoded(Box::new(src), Feed::Latest)
        } else if s.synthetic {
            let mut syn = Synthetic::for_plan(plan, start.scenario.initial, frames.configuration, self.fps(), duration)
                .map_err(|e| ConfigError::Input(format!("--synthetic: {e}")))?
                .with_margin(s.margin);
            syn.mounting = frames.mounting.clone();
            syn.features = s.features;
            Input::Synthetic(Box::new(syn))
        } else {
            return Err(flag("no source: pass one of --video, --images, --bag, --camera, --ros2-image, --ros2-detections, --synthetic"));
        };
        Ok((input, notes))
    }
}

#[cfg(all(test, feature = "cli"))]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        config: RunConfig,
    }

    #[test]
    fn the_defaults_in_code_are_the_command_lines() {
        let parsed = Cli::try_parse_from(["vsrun", "--plan", "p.json"]).unwrap().config;
        assert_eq!(parsed, RunConfig::new("p.json"));
        let mut c = RunConfig::new("p.json");
        c.source.synthetic = true;
        c.limits.a_max = Limit::Value(2.0);
        c.controller.adapt_gate = GateChoice::None;
        let parsed =
            Cli::try_parse_from(["vsrun", "--plan", "p.json", "--synthetic", "--a-max", "2", "--adapt-gate", "none"])
                .unwrap();
        assert_eq!(parsed.config, c);
    }

    #[test]
    fn moveit_servo_and_the_mount_from_tf_are_found_without_flags() {
        let mut c = RunConfig::new("p.json");
        c.ros2.ros2_image = Some("/camera/image_raw".into());
        assert_eq!(c.servo_node().as_deref(), Some("/servo_node"));
        c.ros2.ros2_twist = Some("/arm/servo_node/delta_twist_cmds".into());
        assert_eq!(c.servo_node().as_deref(), Some("/arm/servo_node"));
        c.ros2.ros2_twist = Some("/cmd".into());
        assert_eq!(c.servo_node(), None);
        c.ros2.ros2_servo = Some("/my_servo".into());
        assert_eq!(c.servo_node().as_deref(), Some("/my_servo"));
        c.ros2.ros2_servo = Some("none".into());
        assert_eq!(c.servo_node(), None);
        // Base frame, no --base-from-camera: from TF, and the twists in --ros2-base-frame.
        c.robot.command_frame = Some(CommandFrame::Base);
        c.ros2.ros2_base_frame = "world".into();
        let f = c.robot_frames().unwrap();
        let tf = f.tf.unwrap();
        assert!(tf.base_from_camera && !tf.tool_from_camera && f.mounting.base_from_camera.is_none());
        assert_eq!(tf.names("cam"), vec!["world ← cam".to_string()]);
        assert_eq!(c.twist_frame_id(CommandFrame::Base).unwrap(), "world");
        // Given by hand: no TF.
        c.robot.base_from_camera = Some("0,0,0,1,0,0".into());
        assert!(c.robot_frames().unwrap().tf.is_none());
        // In hand, base frame: the tool's pose as the arm moves and the hand–eye transform.
        let mut h = RunConfig::new("p.json");
        h.ros2.ros2_image = Some("/camera/image_raw".into());
        h.controller.config = Configuration::CameraInHand;
        h.robot.command_frame = Some(CommandFrame::Base);
        let tf = h.robot_frames().unwrap().tf.unwrap();
        assert!(tf.base_from_camera && tf.tool_from_camera);
        // Without ROS 2 images there is no TF to read.
        h.ros2.ros2_image = None;
        h.ros2.ros2_twist = Some("/t".into());
        assert!(h.robot_frames().unwrap_err().to_string().contains("forward kinematics"));
    }

    #[test]
    fn checks_name_the_flag_and_the_value() {
        let mut c = RunConfig::new("p.json");
        c.source.margin = 3;
        assert_eq!(c.check_flags().unwrap_err().to_string(), "--margin applies to --synthetic only");
        let mut c = RunConfig::new("p.json");
        c.limits.v_max = -1.0;
        assert!(c.check_numbers().unwrap_err().to_string().contains("--v-max must be > 0"));
        let mut c = RunConfig::new("p.json");
        c.source.stall_timeout = 0.0;
        assert!(c.check_numbers().unwrap_err().to_string().contains("--stall-timeout"));
        assert!(RunConfig::new("p").check_flags().is_ok() && RunConfig::new("p").check_numbers().is_ok());
        assert_eq!(parse_limit("auto"), Ok(Limit::Auto));
        assert_eq!(parse_limit("inf").unwrap().or(Some(1.0)), f64::INFINITY);
        assert_eq!(Limit::Auto.or(Some(2.5)), 2.5);
        assert!(parse_limit("fast").is_err());
    }

    #[test]
    fn robot_frames_default_to_the_papers_and_to_the_cameras_with_ros2() {
        let c = RunConfig::new("p.json");
        let f = c.robot_frames().unwrap();
        assert_eq!((f.command_frame, f.configuration), (CommandFrame::Paper, Configuration::FixedCamera));
        let mut c = RunConfig::new("p.json");
        c.ros2.ros2_twist = Some("/t".into());
        assert_eq!(c.robot_frames().unwrap().command_frame, CommandFrame::Camera);
        assert_eq!(c.twist_frame_id(CommandFrame::Base).unwrap(), "base_link");
        c.robot.command_frame = Some(CommandFrame::Paper);
        assert!(c.robot_frames().unwrap_err().to_string().contains("--command-frame paper"));
        let mut c = RunConfig::new("p.json");
        c.robot.base_from_camera = Some("1,2".into());
        assert!(c.robot_frames().unwrap_err().to_string().starts_with("--base-from-camera \"1,2\""));
    }
}
