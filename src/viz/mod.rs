//! The Rerun recording: entity layout, styling and the default blueprint. The only module
//! that touches `rerun`.
//!
//! Entities: `world` is the camera frame (RDF). `world/camera/image` holds the Pinhole
//! (the frustum in 3D) and the frame — a video asset plus per-frame references for MP4
//! videos, else JPEG at a chosen rate — with overlays `.../corners` (current, green),
//! `.../desired` (orange), `.../reference` (blue), `.../truth` (exact projections, synthetic),
//! `.../track` (the current corners' last 2 s).
//! `world/target/{estimate,truth,reference}`: the target's pose (transform + tag outline).
//! Series: `signals/e_v/{u,v,log_alpha}`, `signals/e_omega/{x,y,z}`, `command/v/*`,
//! `command/omega/*`, `estimate/z1_star`, `estimate/s1/*`, `truth/e_v/*`, `truth/e_omega/*`;
//! for plans `plan/p_ed/*`, `plan/theta_d/*` (samples as points, the spline as a line).
//! Timelines: `frame` (sequence) and `time` (seconds).

use std::path::Path;

use nalgebra::{Point2, UnitQuaternion, Vector3};

use rerun::blueprint::components::{PanelState, PlayState};
use rerun::blueprint::{
    Blueprint, BlueprintPanel, Horizontal, SelectionPanel, Spatial2DView, Spatial3DView, TimePanel, TimeSeriesView,
    Vertical,
};
use rerun::RecordingStream;

use crate::core::camera::Intrinsics;
use crate::io::plan::Plan;
use crate::run::step::FrameRecord;

pub const GREEN: [u8; 3] = [40, 200, 80];
pub const ORANGE: [u8; 3] = [250, 150, 30];
pub const BLUE: [u8; 3] = [60, 130, 250];
pub const GRAY: [u8; 3] = [200, 200, 200];
/// The tracker's search window.
pub const WINDOW: [u8; 3] = [230, 210, 60];
pub const AXES: [[u8; 3]; 3] = [[230, 60, 60], [60, 180, 60], [60, 110, 230]];

/// Where the recording goes.
#[derive(Clone, Debug)]
pub enum Sink {
    Save(std::path::PathBuf),
    Connect(String),
    Spawn,
}

/// A `--connect` URL at which no viewer answered.
#[derive(Clone, Debug)]
pub struct NoViewer {
    pub url: String,
    pub why: String,
}

impl Sink {
    /// The sink the command line asks for (`--save` before `--connect` before `--spawn`),
    /// with a `--connect` URL checked first (a TCP connection within 1 s): a viewer that is
    /// not there is an error the caller may refuse on or go on without.
    pub fn from_args(save: Option<&Path>, connect: Option<&str>, spawn: bool) -> Result<Option<Sink>, NoViewer> {
        Ok(match (save, connect, spawn) {
            (Some(p), _, _) => Some(Sink::Save(p.to_path_buf())),
            (_, Some(u), _) => {
                check_viewer(u, std::time::Duration::from_secs(1))
                    .map_err(|why| NoViewer { url: u.to_string(), why })?;
                Some(Sink::Connect(u.to_string()))
            }
            (_, _, true) => Some(Sink::Spawn),
            _ => None,
        })
    }

    /// How long the final flush may wait: as long as it takes for a file, 2 s for a viewer
    /// (one over the network may vanish, and Rerun 0.36's gRPC sink never finishes its
    /// flush when nobody listens).
    pub fn flush_bound(&self) -> Option<std::time::Duration> {
        match self {
            Sink::Save(_) => None,
            Sink::Connect(_) | Sink::Spawn => Some(std::time::Duration::from_secs(2)),
        }
    }

    /// How many frames of the time series go into one `send_columns`: for a viewer few, so
    /// that its plots follow the run; for a file many (see [`FILE_BATCHING`]).
    pub fn series_rows(&self) -> usize {
        match self {
            Sink::Save(_) => 1024,
            Sink::Connect(_) | Sink::Spawn => 64,
        }
    }

    /// What the sink is, for messages.
    pub fn describe(&self) -> String {
        match self {
            Sink::Save(p) => format!("recording {}", p.display()),
            Sink::Connect(u) => format!("the Rerun viewer at {u}"),
            Sink::Spawn => "the spawned Rerun viewer".to_string(),
        }
    }
}

fn series(name: &str, contents: &[&str]) -> rerun::blueprint::ContainerLike {
    TimeSeriesView::new(name).with_origin("/").with_contents(contents.iter().map(|c| c.to_string())).into()
}

/// Panels for a recording: the layout speaks for itself, start at the end of the data.
fn compact(bp: Blueprint) -> Blueprint {
    bp.with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(
            TimePanel::new()
                .with_state(PanelState::Collapsed)
                .with_timeline("time")
                .with_play_state(PlayState::Following),
        )
}

/// A blueprint and where its 3D view's blueprint lives (its properties, such as the eye,
/// are logged below that path).
struct Layout {
    blueprint: Blueprint,
    scene: rerun::EntityPath,
}

/// The camera image above the 3D scene (camera frame = world), and the scene view's path.
fn camera_views(image_title: &str, scene_title: &str) -> (rerun::blueprint::ContainerLike, rerun::EntityPath) {
    let scene: rerun::blueprint::ContainerLike = Spatial3DView::new(scene_title).with_origin("world").into();
    let path = match &scene {
        rerun::blueprint::ContainerLike::View(v) => v.blueprint_path(),
        _ => unreachable!("a Spatial3DView converts to ContainerLike::View"),
    };
    (Vertical::new([Spatial2DView::new(image_title).with_origin("world/camera/image").into(), scene]).into(), path)
}

/// Where the 3D view's eye opens: the camera at the origin (RDF: up is −y) and the
/// target at `target` both in view. The eye orbits the middle of the camera–target
/// segment, looking at it nearly side-on and a little from above, about one segment's
/// length away (the viewer's default eye frames the scene's bounding box, whose frustum
/// line makes the target tiny).
pub fn scene_eye(target: &Vector3<f64>) -> Option<(Vector3<f64>, Vector3<f64>, Vector3<f64>)> {
    let d = target.norm();
    if !(d.is_finite() && d > 1e-6) {
        return None;
    }
    let forward = target / d;
    let up0 = Vector3::new(0.0, -1.0, 0.0);
    // Up orthogonal to the line of sight; if the target lies straight up or down, any side.
    let up = {
        let u = up0 - forward * forward.dot(&up0);
        if u.norm() > 1e-3 {
            u.normalize()
        } else {
            forward.cross(&Vector3::x()).normalize()
        }
    };
    let side = forward.cross(&up).normalize();
    let look = target / 2.0;
    let eye = look + (forward * -0.1 + up * 0.5 + side * 0.85) * d;
    Some((eye, look, up0))
}

/// Where the target is, in the camera frame, for framing the 3D view: the plan's x_f*
/// when known, else the reference corners' centre at the depth their size implies.
fn scene_target(plan: &Plan) -> Vector3<f64> {
    if let Some(x) = plan.reference.x_f_star {
        return x;
    }
    let c = &plan.camera;
    let p = &plan.reference.corners;
    let n = p.len().max(1) as f64;
    let (su, sv) = p.iter().fold((0.0, 0.0), |(a, b), q| (a + q.x, b + q.y));
    let (mu, mv) = (su / n, sv / n);
    let side =
        if p.len() >= 2 { (0..p.len()).map(|i| (p[(i + 1) % p.len()] - p[i]).norm()).sum::<f64>() / n } else { 0.0 };
    let z = if side > 1e-6 { c.fu_px * plan.tag.size_m / side } else { 1.0 };
    Vector3::new((mu - c.u0_px) / c.fu_px * z, (mv - c.v0_px) / c.fv_px * z, z)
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

impl Figures {
    /// Figure numbers of: translation error, rotation error, ẑ_1*, ŝ_1, ω, v.
    fn numbers(self) -> [Option<u32>; 6] {
        match self {
            Figures::NoiseFree => [Some(5), Some(6), Some(7), Some(8), Some(9), Some(10)],
            Figures::Noise => [Some(11), Some(12), Some(13), Some(14), Some(15), Some(16)],
            Figures::CoarseRStar => [Some(17), Some(18), None, None, None, None],
        }
    }
}

fn blueprint_run(figures: Option<Figures>) -> Layout {
    let n = figures.map(|f| f.numbers()).unwrap_or([None; 6]);
    let t = |k: usize, title: &str| match n[k] {
        Some(f) => format!("Fig. {f} {title}"),
        None => title.to_string(),
    };
    let (views, scene) = camera_views(
        "camera: current (green), desired (orange), reference (blue), true (gray) corners",
        "3D: camera frustum, target estimate (green), truth (gray), reference (blue)",
    );
    let blueprint = compact(Blueprint::new(Horizontal::new([
        views,
        Vertical::new([
            series(
                &t(0, "translation error e_v u, v (px) — measured; true lighter"),
                &["/signals/e_v/u", "/signals/e_v/v", "/truth/e_v/u", "/truth/e_v/v"],
            ),
            series(
                &t(0, "translation error e_v3 = −ln α_1 — measured; true lighter"),
                &["/signals/e_v/log_alpha", "/truth/e_v/log_alpha"],
            ),
            series(
                &t(1, "rotation error e_ω (rad) — measured; true lighter"),
                &["/signals/e_omega/**", "/truth/e_omega/**"],
            ),
        ])
        .into(),
        Vertical::new([
            series(&t(5, "linear velocity v (m/s)"), &["/command/v/**"]),
            series(&t(4, "angular velocity ω (rad/s)"), &["/command/omega/**"]),
            series(&t(2, "estimate ẑ_1* (m)"), &["/estimate/z1_star"]),
            series(&t(3, "estimates ŝ_1 (m)"), &["/estimate/s1/**"]),
            series(
                "corners: the edge fits' weight (1 refined, 0 libapriltag's), their residual (px)",
                &["/corners/**"],
            ),
        ])
        .into(),
    ])));
    Layout { blueprint, scene }
}

fn blueprint_plan() -> Layout {
    let (views, scene) = camera_views(
        "desired image: corners (orange), reference (blue)",
        "3D: camera, desired pose (orange), reference pose (blue)",
    );
    let blueprint = compact(Blueprint::new(Horizontal::new([
        views,
        Vertical::new([
            TimeSeriesView::new("p_ed (Fig. 3)").with_origin("plan/p_ed").into(),
            TimeSeriesView::new("Θ_d (Fig. 4)").with_origin("plan/theta_d").into(),
        ])
        .into(),
    ])));
    Layout { blueprint, scene }
}

fn blueprint_record() -> Blueprint {
    compact(Blueprint::new(Vertical::new([
        Spatial2DView::new("recording: the tag's outline when found (green)").with_origin("record/image").into(),
        TimeSeriesView::new("tag found (1) or not (0)").with_origin("record/found").into(),
    ])))
}

/// The live view of `vsplan record`: the frames (as JPEG, at most `image_fps` a second of
/// stream time), the tag's outline where it is found, and a found/not-found series, so that
/// whoever moves the tag along the desired path sees that it is seen.
pub struct RecordView {
    rec: RecordingStream,
    flush_within: Option<std::time::Duration>,
    image_every: f64,
    next_image: f64,
}

impl RecordView {
    /// The final flush waits as long as the sink allows ([`Sink::flush_bound`]).
    pub fn open(sink: &Sink, image_fps: f64) -> anyhow::Result<Self> {
        let rec = start(rerun::RecordingStreamBuilder::new(APP).with_blueprint(blueprint_record()), sink)?;
        rec.log_static("record/found", &rerun::SeriesLines::new().with_names(["tag found"]).with_colors([GREEN]))?;
        Ok(Self {
            rec,
            flush_within: sink.flush_bound(),
            image_every: if image_fps > 0.0 { 1.0 / image_fps } else { f64::INFINITY },
            next_image: 0.0,
        })
    }

    pub fn frame(
        &mut self,
        frame: u64,
        t: f64,
        img: &crate::vision::image::GrayImage,
        tag: Option<&[Point2<f64>]>,
    ) -> anyhow::Result<()> {
        set_time(&self.rec, frame, t);
        if t + 1e-9 >= self.next_image {
            self.rec.log(
                "record/image",
                &rerun::EncodedImage::from_file_contents(crate::io::image::encode_jpeg(img, 85)?)
                    .with_media_type(rerun::MediaType::JPEG),
            )?;
            self.next_image = if self.next_image + self.image_every > t {
                self.next_image + self.image_every
            } else {
                t + self.image_every
            };
        }
        match tag {
            Some(c) => corners(&self.rec, "record/image/tag", c, GREEN)?,
            None => self.rec.log("record/image/tag", &rerun::Clear::recursive())?,
        }
        scalar(&self.rec, "record/found", tag.is_some() as u8 as f64)
    }

    /// Flushes (bounded for a viewer) and closes the recording.
    pub fn finish(self) -> anyhow::Result<()> {
        if let Some(d) = self.flush_within {
            self.rec
                .flush_with_timeout(d)
                .map_err(|e| anyhow::anyhow!("the viewer did not take the whole recording ({e})"))?;
        } else {
            self.rec.flush_blocking()?;
        }
        Ok(())
    }
}

/// Where a `--connect` URL (`rerun+http://host:port/proxy`, `rerun://…`, `rerun+https://…`)
/// listens: host and port (9876 when the URL names none).
pub fn viewer_address(url: &str) -> Result<(String, u16), String> {
    let rest = ["rerun+http://", "rerun+https://", "rerun://", "http://", "https://"]
        .iter()
        .find_map(|s| url.strip_prefix(s))
        .ok_or_else(|| format!("{url:?}: a viewer URL starts with rerun+http://, rerun+https:// or rerun:// (e.g. rerun+http://127.0.0.1:9876/proxy)"))?;
    let authority = rest.split('/').next().unwrap_or("");
    if authority.is_empty() {
        return Err(format!("{url:?}: no host"));
    }
    // [v6 address]:port, or host:port.
    let (host, port) = match authority.strip_prefix('[') {
        Some(v6) => {
            let (h, after) = v6.split_once(']').ok_or_else(|| format!("{url:?}: unclosed '['"))?;
            (h, after.strip_prefix(':'))
        }
        None => match authority.rsplit_once(':') {
            Some((h, p)) => (h, Some(p)),
            None => (authority, None),
        },
    };
    let port = match port {
        None => 9876,
        Some(p) => p.parse::<u16>().map_err(|_| format!("{url:?}: port {p:?} is not a number"))?,
    };
    Ok((host.to_string(), port))
}

/// Whether something listens at the viewer URL: a TCP connection within `timeout`.
pub fn check_viewer(url: &str, timeout: std::time::Duration) -> Result<(), String> {
    use std::net::ToSocketAddrs;
    let (host, port) = viewer_address(url)?;
    let addrs: Vec<_> = (host.as_str(), port).to_socket_addrs().map_err(|e| format!("{host}:{port}: {e}"))?.collect();
    let mut last = format!("{host}:{port}: no address");
    for a in addrs {
        match std::net::TcpStream::connect_timeout(&a, timeout) {
            Ok(_) => return Ok(()),
            Err(e) => last = format!("{a}: {e}"),
        }
    }
    Err(last)
}

/// Opens a plan's recording, its 3D view framed on the camera and the plan's target.
pub fn open_plan(sink: &Sink, plan: &Plan) -> anyhow::Result<RecordingStream> {
    open_with(sink, blueprint_plan(), &scene_target(plan))
}

/// A run's recording whose plots carry the numbers of the paper's `figures`, its 3D view
/// framed on the camera and the plan's target.
pub fn open_run(sink: &Sink, figures: Option<Figures>, plan: &Plan) -> anyhow::Result<RecordingStream> {
    open_with(sink, blueprint_run(figures), &scene_target(plan))
}

const APP: &str = "vservo";

/// How a recording to a file is cut into chunks. Rerun's file sink keeps, for the footer it
/// writes at the end, a row per chunk with a column for every (timeline, component) of the
/// recording: its memory grows by some kilobytes a chunk for as long as the run lasts. The
/// SDK's default (a chunk per entity every 200 ms) makes several chunks a frame at 30 frames/s;
/// nobody watches a file live, so here an entity's rows go out every 1024 rows or 1 MiB (some
/// twenty JPEG frames) and at least every 10 s. What is held meanwhile is bounded by those
/// (measured: a 10 000-frame synthetic run peaks at 123 MB, flat from 2 000 frames on, against
/// 110 → 130 MB and growing with the SDK's default).
pub const FILE_BATCHING: rerun::log::ChunkBatcherConfig = rerun::log::ChunkBatcherConfig {
    flush_tick: std::time::Duration::from_secs(10),
    flush_num_bytes: 1 << 20,
    flush_num_rows: 1024,
    ..rerun::log::ChunkBatcherConfig::DEFAULT
};

/// The recording `builder` makes for `sink`.
fn start(builder: rerun::RecordingStreamBuilder, sink: &Sink) -> anyhow::Result<RecordingStream> {
    let rec = match sink {
        // Rerun's RERUN_FLUSH_TICK_SECS, _NUM_BYTES and _NUM_ROWS still override it.
        Sink::Save(p) => builder.batcher_config(FILE_BATCHING.apply_env().unwrap_or(FILE_BATCHING)).save(p)?,
        Sink::Connect(url) => builder.connect_grpc_opts(url.clone())?,
        Sink::Spawn => builder.spawn_opts(&spawn_options())?,
    };
    // The recording's clocks are `frame` and `time`; Rerun's wall-clock `log_time` would be a
    // third timeline in every chunk (and in every row of a file's footer).
    rec.set_log_time_enabled(false);
    Ok(rec)
}

/// How `--spawn` starts the viewer: listening on this machine alone. The Rerun CLI binds every
/// interface by default, which would offer the camera's stream to the whole network; to share a
/// viewer on purpose, start one yourself (`rerun --bind 0.0.0.0`) and `--connect` to it.
pub fn spawn_options() -> rerun::SpawnOptions {
    rerun::SpawnOptions { extra_args: vec!["--bind".into(), "127.0.0.1".into()], ..Default::default() }
}

fn open_with(sink: &Sink, layout: Layout, target: &Vector3<f64>) -> anyhow::Result<RecordingStream> {
    let rec = start(rerun::RecordingStreamBuilder::new(APP), sink)?;
    send_blueprint(&rec, &layout.blueprint, scene_eye(target).map(|e| (layout.scene, e)))?;
    Ok(rec)
}

/// Sends `bp` (active and default) with, when given, the opening eye of its 3D view.
///
/// Rerun 0.36's Rust blueprint builder cannot set a 3D view's eye, so the blueprint's
/// messages are made on a scratch stream, the `EyeControls3D` property is logged on a
/// blueprint stream of the same id below the view's path (where the viewer looks for
/// view properties), and both go out as one blueprint before its activation.
fn send_blueprint(
    rec: &RecordingStream,
    bp: &Blueprint,
    eye: Option<(rerun::EntityPath, (Vector3<f64>, Vector3<f64>, Vector3<f64>))>,
) -> anyhow::Result<()> {
    use rerun::external::re_log_types::LogMsg;
    use rerun::external::re_sdk_types::blueprint::archetypes::EyeControls3D;
    let activation = rerun::blueprint::BlueprintActivation { make_active: true, make_default: true };
    let (scratch, storage) = rerun::RecordingStreamBuilder::new(APP).send_properties(false).memory()?;
    bp.send(&scratch, activation)?;
    let mut msgs = Vec::new();
    let mut command = None;
    for m in storage.take() {
        match m {
            LogMsg::BlueprintActivationCommand(c) => command = Some(c),
            m if m.store_id().kind() == rerun::StoreKind::Blueprint => msgs.push(m),
            _ => {}
        }
    }
    drop(scratch);
    let command = command.ok_or_else(|| anyhow::anyhow!("the blueprint produced no activation"))?;
    if let Some((view, (position, look, up))) = eye {
        let f = |v: Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
        let (extra, storage) = rerun::RecordingStreamBuilder::new(APP)
            .recording_id(command.blueprint_id.recording_id().clone())
            .blueprint()
            .memory()?;
        extra.set_time_sequence("blueprint", 0);
        extra.log(
            view.join(&rerun::EntityPath::from_single_string("EyeControls3D")),
            &EyeControls3D::new().with_position(f(position)).with_look_target(f(look)).with_eye_up(f(up)),
        )?;
        msgs.extend(storage.take().into_iter().filter(|m| !matches!(m, LogMsg::SetStoreInfo(_))));
        drop(extra);
    }
    rec.send_blueprint(msgs, command);
    Ok(())
}

/// Static setup: camera pinhole and series styles.
pub fn log_camera(rec: &RecordingStream, cam: &Intrinsics) -> anyhow::Result<()> {
    rec.log_static("world/camera", &rerun::ViewCoordinates::RDF())?;
    rec.log_static(
        "world/camera/image",
        &rerun::Pinhole::from_focal_length_and_resolution(
            [cam.fu_px as f32, cam.fv_px as f32],
            [cam.width_px as f32, cam.height_px as f32],
        )
        .with_principal_point([cam.u0_px as f32 + 0.5, cam.v0_px as f32 + 0.5])
        .with_image_plane_distance(1.0),
    )?;
    Ok(())
}

pub fn style(rec: &RecordingStream, path: &str, name: &str, color: [u8; 3]) -> anyhow::Result<()> {
    rec.log_static(path, &rerun::SeriesLines::new().with_names([name]).with_colors([color]))?;
    Ok(())
}

/// A true curve beside its measured one: the same hue, lighter and thinner.
fn style_truth(rec: &RecordingStream, path: &str, name: &str, color: [u8; 3]) -> anyhow::Result<()> {
    let light = color.map(|c| (c as u16 + (255 - c as u16) * 11 / 20) as u8);
    rec.log_static(path, &rerun::SeriesLines::new().with_names([name]).with_colors([light]).with_widths([0.75f32]))?;
    Ok(())
}

pub fn set_time(rec: &RecordingStream, frame: u64, t: f64) {
    rec.set_time_sequence("frame", frame as i64);
    rec.set_duration_secs("time", t);
}

pub fn scalar(rec: &RecordingStream, path: &str, v: f64) -> anyhow::Result<()> {
    rec.log(path, &rerun::Scalars::single(v))?;
    Ok(())
}

/// Image pixels (vservo: centre at integers) → Rerun 2D (centre at +0.5).
fn px(q: &Point2<f64>) -> [f32; 2] {
    [q.x as f32 + 0.5, q.y as f32 + 0.5]
}

fn pts(p: &[Point2<f64>]) -> Vec<[f32; 2]> {
    p.iter().map(px).collect()
}

pub fn corners(rec: &RecordingStream, path: &str, p: &[Point2<f64>], color: [u8; 3]) -> anyhow::Result<()> {
    corners_style(rec, path, color)?;
    corner_shapes(rec, path, p)
}

/// The colour and size of the corners at `path` (and of their outline), static: logged once,
/// they need no column in every frame.
fn corners_style(rec: &RecordingStream, path: &str, color: [u8; 3]) -> anyhow::Result<()> {
    rec.log_static(path, &rerun::Points2D::update_fields().with_colors([color]).with_radii([2.0f32]))?;
    rec.log_static(format!("{path}/outline"), &rerun::LineStrips2D::update_fields().with_colors([color]))?;
    Ok(())
}

/// Corners numbered 1–4 and their outline, styled by [`corners_style`].
fn corner_shapes(rec: &RecordingStream, path: &str, p: &[Point2<f64>]) -> anyhow::Result<()> {
    let labels: Vec<String> = (1..=p.len()).map(|i| format!("{i}")).collect();
    let mut strip = pts(p);
    if let Some(first) = strip.first().copied() {
        strip.push(first);
    }
    rec.log(path, &rerun::Points2D::new(pts(p)).with_labels(labels))?;
    rec.log(format!("{path}/outline"), &rerun::LineStrips2D::new([strip]))?;
    Ok(())
}

/// The reference corners p_i*, static.
pub fn reference(rec: &RecordingStream, p: &[Point2<f64>]) -> anyhow::Result<()> {
    rec.log_static(
        "world/camera/image/reference",
        &rerun::Points2D::new(pts(p)).with_colors([BLUE]).with_radii([2.0f32]),
    )?;
    Ok(())
}

/// What to show as the frame's pixels.
pub enum Pixels {
    /// A frame of the video asset logged by [`video_asset`], at this presentation time.
    VideoFrame { time_secs: f64 },
    /// An encoded (JPEG) image, handed over to the recording.
    Encoded(Vec<u8>),
    /// Nothing this frame (image rate limit).
    Skip,
}

/// Logs an MP4 video once as an asset; frames then refer to it ([`Pixels::VideoFrame`]).
pub fn video_asset(rec: &RecordingStream, path: &Path) -> anyhow::Result<()> {
    rec.log_static("world/camera/image", &rerun::AssetVideo::from_file_path(path)?)?;
    Ok(())
}

/// A pose of F in the camera (= world) frame, with the tag's outline drawn in F.
pub fn target_pose(
    rec: &RecordingStream,
    path: &str,
    x_f: &Vector3<f64>,
    rotation_vector: &Vector3<f64>,
) -> anyhow::Result<()> {
    rec.log(path, &transform(x_f, rotation_vector))?;
    Ok(())
}

fn transform(x_f: &Vector3<f64>, rotation_vector: &Vector3<f64>) -> rerun::Transform3D {
    let c = UnitQuaternion::from_scaled_axis(*rotation_vector).coords;
    rerun::Transform3D::from_translation_rotation(
        [x_f.x as f32, x_f.y as f32, x_f.z as f32],
        rerun::Quaternion::from_xyzw([c.x as f32, c.y as f32, c.z as f32, c.w as f32]),
    )
}

/// The reference pose (x_f*, R*), static, when the plan knows it.
fn reference_pose(rec: &RecordingStream, plan: &Plan) -> anyhow::Result<()> {
    if let Some(x) = plan.reference.x_f_star {
        rec.log_static("world/target/reference", &transform(&x, &plan.reference.r_star.scaled_axis()))?;
    }
    Ok(())
}

fn target_outline(rec: &RecordingStream, path: &str, size_m: f64, color: [u8; 3]) -> anyhow::Result<()> {
    let h = (size_m / 2.0) as f32;
    let square = vec![[h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0], [-h, -h, 0.0], [h, -h, 0.0]];
    let normal = vec![[0.0, 0.0, 0.0], [0.0, 0.0, h]];
    rec.log_static(format!("{path}/outline"), &rerun::LineStrips3D::new([square, normal]).with_colors([color]))?;
    Ok(())
}

/// Static setup of a `vsrun` recording: the camera, the reference corners (and the
/// reference pose when known), the series styles, the target outlines.
pub fn setup_run(rec: &RecordingStream, plan: &Plan) -> anyhow::Result<()> {
    log_camera(rec, &plan.camera)?;
    let seen: Vec<Point2<f64>> = plan.reference.corners.iter().map(|p| plan.camera.seen_from_ideal(p)).collect();
    reference(rec, &seen)?;
    let size = plan.tag.size_m;
    for (p, c) in [("world/target/estimate", GREEN), ("world/target/truth", GRAY), ("world/target/reference", BLUE)] {
        target_outline(rec, p, size, c)?;
    }
    reference_pose(rec, plan)?;
    // Per-frame overlays carry their geometry alone; how they look is said once here.
    corners_style(rec, "world/camera/image/corners", GREEN)?;
    corners_style(rec, "world/camera/image/desired", ORANGE)?;
    rec.log_static("world/camera/image/window", &rerun::Boxes2D::update_fields().with_colors([WINDOW]))?;
    rec.log_static(
        "world/camera/image/truth",
        &rerun::Points2D::update_fields().with_colors([GRAY]).with_radii([1.5f32]),
    )?;
    rec.log_static(
        "world/camera/image/track",
        &rerun::LineStrips2D::update_fields().with_colors([GREEN]).with_radii([0.5f32]),
    )?;
    for (i, (p, n)) in [("u", "e_v u (px)"), ("v", "e_v v (px)"), ("log_alpha", "e_v −ln α")].iter().enumerate() {
        style(rec, &format!("signals/e_v/{p}"), n, AXES[i])?;
        style_truth(rec, &format!("truth/e_v/{p}"), &format!("true {n}"), AXES[i])?;
    }
    for (i, ax) in ["x", "y", "z"].iter().enumerate() {
        style(rec, &format!("signals/e_omega/{ax}"), &format!("e_ω {ax}"), AXES[i])?;
        style_truth(rec, &format!("truth/e_omega/{ax}"), &format!("true e_ω {ax} (rad)"), AXES[i])?;
        style(rec, &format!("command/v/{ax}"), &format!("v {ax}"), AXES[i])?;
        style(rec, &format!("command/omega/{ax}"), &format!("ω {ax}"), AXES[i])?;
        style(rec, &format!("estimate/s1/{ax}"), &format!("ŝ_1 {ax}"), AXES[i])?;
    }
    style(rec, "corners/fit_weight", "edge fits' weight in the corners", GREEN)?;
    style(rec, "corners/edge_residual_px", "edge fit residual (px)", ORANGE)?;
    style(rec, "estimate/z1_star", "ẑ_1*", ORANGE)
}

/// The recent path of each current corner in the image (`world/camera/image/track`).
pub struct CornerTracks {
    history: std::collections::VecDeque<Vec<Point2<f64>>>,
    length: usize,
}

impl CornerTracks {
    /// Keeps the last `length` frames.
    pub fn new(length: usize) -> Self {
        Self { history: std::collections::VecDeque::with_capacity(length + 1), length }
    }

    /// Adds this frame's corners (or forgets the track when the tag is lost) and logs it.
    pub fn log(&mut self, rec: &RecordingStream, corners: Option<&[Point2<f64>]>) -> anyhow::Result<()> {
        match corners {
            Some(c) => {
                self.history.push_back(c.to_vec());
                if self.history.len() > self.length {
                    self.history.pop_front();
                }
            }
            None => self.history.clear(),
        }
        let n = self.history.front().map(|c| c.len()).unwrap_or(0);
        let strips: Vec<Vec<[f32; 2]>> =
            (0..n).map(|i| self.history.iter().filter_map(|c| c.get(i)).map(px).collect()).collect();
        rec.log("world/camera/image/track", &rerun::LineStrips2D::new(strips))?;
        Ok(())
    }
}

/// One `vsrun` frame's pixels, overlays (current and desired corners, the searched window,
/// the true corners) and poses. The series go through [`SeriesBatch`].
pub fn log_frame(rec: &RecordingStream, pixels: Pixels, r: &FrameRecord, camera: &Intrinsics) -> anyhow::Result<()> {
    set_time(rec, r.frame, r.time_secs);
    match pixels {
        // +1 µs: the viewer shows the latest frame at or before the reference.
        Pixels::VideoFrame { time_secs } => rec.log(
            "world/camera/image",
            &rerun::VideoFrameReference::new(rerun::components::VideoTimestamp::from_nanos(
                (time_secs * 1e9).round() as i64 + 1000,
            )),
        )?,
        Pixels::Encoded(bytes) => rec.log(
            "world/camera/image",
            &rerun::EncodedImage::from_file_contents(bytes).with_media_type(rerun::MediaType::JPEG),
        )?,
        Pixels::Skip => {}
    }
    if let Some(c) = &r.corners {
        corner_shapes(rec, "world/camera/image/corners", c)?;
        if let Some(label) = corners_label(r) {
            rec.log("world/camera/image/corners/outline", &rerun::LineStrips2D::update_fields().with_labels([label]))?;
        }
    }
    // The plan's corners are ideal pinhole pixels: drawn where the lens images them.
    let desired: Vec<Point2<f64>> = r.desired_corners.iter().map(|p| camera.seen_from_ideal(p)).collect();
    corner_shapes(rec, "world/camera/image/desired", &desired)?;
    match &r.window {
        Some([u0, v0, w, h]) => rec.log(
            "world/camera/image/window",
            &rerun::Boxes2D::from_mins_and_sizes([[*u0 as f32, *v0 as f32]], [[*w as f32, *h as f32]]).with_labels([
                if r.found_by == Some(crate::vision::track::FoundBy::Window) {
                    "window"
                } else {
                    "window (missed: full frame)"
                },
            ]),
        )?,
        None => rec.log("world/camera/image/window", &rerun::Clear::flat())?,
    }
    if let Some(p) = &r.pose_estimate {
        target_pose(rec, "world/target/estimate", &p.x_f, &p.rotation_vector)?;
    }
    if let Some(t) = &r.truth {
        target_pose(rec, "world/target/truth", &t.x_f, &t.rotation_vector)?;
        rec.log("world/camera/image/truth", &rerun::Points2D::new(pts(&t.corners)))?;
    }
    Ok(())
}

/// Whose the frame's corners are, for the outline's label: "refined", "blend 0.63",
/// "libapriltag" (a board: how many tags each).
fn corners_label(r: &FrameRecord) -> Option<String> {
    use crate::vision::detect::CornerSource;
    let from = r.corners_from.as_ref()?;
    let name = |s: &crate::run::step::TagCornerSource| match s.used {
        CornerSource::Refined => "refined".to_string(),
        CornerSource::Blend => format!("blend {:.2}", s.weight),
        CornerSource::Library => "libapriltag".to_string(),
    };
    match from.as_slice() {
        [] => None,
        [one] => Some(name(one)),
        many => {
            let count = |u: CornerSource| many.iter().filter(|s| s.used == u).count();
            Some(format!(
                "{} refined, {} blended, {} libapriltag",
                count(CornerSource::Refined),
                count(CornerSource::Blend),
                count(CornerSource::Library)
            ))
        }
    }
}

/// Series with values on the same rows (frames), buffered and sent as columns.
struct SeriesGroup {
    paths: &'static [&'static str],
    frames: Vec<i64>,
    times: Vec<f64>,
    /// One column per path.
    values: Vec<Vec<f64>>,
}

impl SeriesGroup {
    fn new(paths: &'static [&'static str], rows: usize) -> Self {
        Self {
            paths,
            frames: Vec::with_capacity(rows),
            times: Vec::with_capacity(rows),
            values: vec![Vec::with_capacity(rows); paths.len()],
        }
    }

    fn push(&mut self, frame: u64, time_secs: f64, values: &[f64]) {
        self.frames.push(frame as i64);
        self.times.push(time_secs);
        for (col, &v) in self.values.iter_mut().zip(values) {
            col.push(v);
        }
    }

    fn send(&mut self, rec: &RecordingStream) -> anyhow::Result<()> {
        if self.frames.is_empty() {
            return Ok(());
        }
        let frames = rerun::TimeColumn::new_sequence("frame", self.frames.drain(..));
        let times = rerun::TimeColumn::new_duration_secs("time", self.times.drain(..));
        for (path, col) in self.paths.iter().zip(self.values.iter_mut()) {
            rec.send_columns(
                *path,
                [frames.clone(), times.clone()],
                rerun::Scalars::new(col.drain(..)).columns_of_unit_batches()?,
            )?;
        }
        Ok(())
    }
}

/// The run's time series, sent as columns (`send_columns`, ~20× cheaper than a row per
/// value) every `rows` frames and at the end: the measured signals, commands and estimates
/// of tracked frames, and the truth of synthetic frames.
pub struct SeriesBatch {
    rows: usize,
    tracked: SeriesGroup,
    truth: SeriesGroup,
    quality: SeriesGroup,
}

impl SeriesBatch {
    const TRACKED: [&'static str; 16] = [
        "signals/e_v/u",
        "signals/e_v/v",
        "signals/e_v/log_alpha",
        "signals/e_omega/x",
        "signals/e_omega/y",
        "signals/e_omega/z",
        "command/v/x",
        "command/v/y",
        "command/v/z",
        "command/omega/x",
        "command/omega/y",
        "command/omega/z",
        "estimate/s1/x",
        "estimate/s1/y",
        "estimate/s1/z",
        "estimate/z1_star",
    ];
    /// The edge fits' weight in the corners (the mean over tags) and their largest RMS
    /// residual, on frames whose tags were fitted.
    const QUALITY: [&'static str; 2] = ["corners/fit_weight", "corners/edge_residual_px"];
    const TRUTH: [&'static str; 6] =
        ["truth/e_v/u", "truth/e_v/v", "truth/e_v/log_alpha", "truth/e_omega/x", "truth/e_omega/y", "truth/e_omega/z"];

    pub fn new(rows: usize) -> Self {
        let rows = rows.max(1);
        Self {
            rows,
            tracked: SeriesGroup::new(&Self::TRACKED, rows),
            truth: SeriesGroup::new(&Self::TRUTH, rows),
            quality: SeriesGroup::new(&Self::QUALITY, rows),
        }
    }

    pub fn add(&mut self, rec: &RecordingStream, r: &FrameRecord) -> anyhow::Result<()> {
        if let (Some(ev), Some(ew)) = (r.e_v, r.e_omega) {
            self.tracked.push(
                r.frame,
                r.time_secs,
                &[
                    ev[0],
                    ev[1],
                    ev[2],
                    ew[0],
                    ew[1],
                    ew[2],
                    r.v[0],
                    r.v[1],
                    r.v[2],
                    r.omega[0],
                    r.omega[1],
                    r.omega[2],
                    r.s1_hat[0],
                    r.s1_hat[1],
                    r.s1_hat[2],
                    r.z1_star_hat,
                ],
            );
        }
        if let Some(t) = &r.truth {
            self.truth.push(
                r.frame,
                r.time_secs,
                &[t.e_v[0], t.e_v[1], t.e_v[2], t.e_omega[0], t.e_omega[1], t.e_omega[2]],
            );
        }
        if let Some(from) = r.corners_from.as_ref().filter(|f| f.iter().any(|s| s.fit.is_some())) {
            let weight = from.iter().map(|s| s.weight).sum::<f64>() / from.len() as f64;
            let residual = from.iter().filter_map(|s| s.fit.map(|f| f.residual_px)).fold(0.0, f64::max);
            self.quality.push(r.frame, r.time_secs, &[weight, residual]);
        }
        if self.tracked.frames.len() >= self.rows
            || self.truth.frames.len() >= self.rows
            || self.quality.frames.len() >= self.rows
        {
            self.flush(rec)?;
        }
        Ok(())
    }

    pub fn flush(&mut self, rec: &RecordingStream) -> anyhow::Result<()> {
        self.tracked.send(rec)?;
        self.truth.send(rec)?;
        self.quality.send(rec)
    }
}

/// The Rerun side of a `vsrun`: the recording, the corner tracks, the series batch. Runs on
/// the logger thread ([`crate::run::pipeline::VizSink`]).
pub struct RunLogger {
    rec: Option<RecordingStream>,
    /// Where overlays of ideal pixels are drawn (through the lens's distortion).
    camera: Intrinsics,
    tracks: CornerTracks,
    series: SeriesBatch,
    video: bool,
    jpeg_quality: i32,
    /// Streams to a viewer: how long the final flush may wait for it.
    flush_within: Option<std::time::Duration>,
}

impl RunLogger {
    /// Bounds the final flush (a viewer over the network): what has not reached the viewer
    /// by then is reported as an error instead of waited for.
    pub fn with_flush_timeout(mut self, d: std::time::Duration) -> Self {
        self.flush_within = Some(d);
        self
    }

    /// Frames of the time series per `send_columns` ([`Sink::series_rows`]).
    pub fn with_series_rows(mut self, rows: usize) -> Self {
        self.series = SeriesBatch::new(rows);
        self
    }

    /// `video`: the source is the video asset already logged ([`video_asset`]); frames are
    /// then references to it. `track_frames`: length of the corner tracks.
    pub fn new(rec: RecordingStream, camera: Intrinsics, video: bool, track_frames: usize) -> Self {
        Self {
            rec: Some(rec),
            camera,
            tracks: CornerTracks::new(track_frames),
            series: SeriesBatch::new(64),
            video,
            jpeg_quality: 90,
            flush_within: None,
        }
    }
}

impl crate::run::pipeline::FrameLogger for RunLogger {
    fn log(&mut self, f: &crate::run::pipeline::VizFrame) -> anyhow::Result<()> {
        let Some(rec) = &self.rec else { return Ok(()) };
        let r = &f.record;
        let pixels = if self.video {
            Pixels::VideoFrame { time_secs: r.time_secs }
        } else if let Some(img) = &f.image {
            Pixels::Encoded(crate::io::image::encode_jpeg(img, self.jpeg_quality)?)
        } else {
            Pixels::Skip
        };
        log_frame(rec, pixels, r, &self.camera)?;
        self.tracks.log(rec, r.corners.as_deref())?;
        self.series.add(rec, r)
    }

    fn finish(mut self: Box<Self>) -> anyhow::Result<()> {
        if let Some(rec) = self.rec.take() {
            self.series.flush(&rec)?;
            if let Some(d) = self.flush_within {
                if let Err(e) = rec.flush_with_timeout(d) {
                    return Err(anyhow::anyhow!(
                        "the viewer did not take the whole recording ({e}); the last frames may be missing there"
                    ));
                }
            }
            // The .rrd footer is written when the last clone of the stream is dropped.
            drop(rec);
        }
        Ok(())
    }
}

/// Records a plan: each desired image with its corners, the samples and the fitted curves.
pub fn log_plan(plan: &Plan, dir: &Path, rrd: &Path) -> anyhow::Result<Vec<String>> {
    let rec = open_plan(&Sink::Save(rrd.to_path_buf()), plan)?;
    log_camera(&rec, &plan.camera)?;
    for (i, n) in ["u_d1", "v_d1", "−ln α_d1"].iter().enumerate() {
        style(&rec, &format!("plan/p_ed/{}/spline", ["u", "v", "log_alpha"][i]), &format!("{n} spline"), AXES[i])?;
        rec.log_static(
            format!("plan/p_ed/{}/sample", ["u", "v", "log_alpha"][i]),
            &rerun::SeriesPoints::new().with_names([format!("{n} sample")]).with_colors([AXES[i]]),
        )?;
    }
    for i in 0..3 {
        let a = ["x", "y", "z"][i];
        style(&rec, &format!("plan/theta_d/{a}/spline"), &format!("Θ_d{a} spline"), AXES[i])?;
        rec.log_static(
            format!("plan/theta_d/{a}/sample"),
            &rerun::SeriesPoints::new().with_names([format!("Θ_d{a} sample")]).with_colors([AXES[i]]),
        )?;
    }
    reference(&rec, &plan.reference.corners)?;
    for (p, c) in [("world/target/desired", ORANGE), ("world/target/reference", BLUE)] {
        target_outline(&rec, p, plan.tag.size_m, c)?;
    }
    reference_pose(&rec, plan)?;
    // Desired images that could not be read again for the recording (the caller says so).
    let mut unread = Vec::new();
    corners_style(&rec, "world/camera/image/desired", ORANGE)?;
    for (k, s) in plan.samples.iter().enumerate() {
        set_time(&rec, k as u64, s.time_secs);
        // The file's own bytes (PNG, JPEG, …): no decoding, no re-encoding.
        match std::fs::read(dir.join(&s.image)) {
            Ok(bytes) => rec.log("world/camera/image", &rerun::EncodedImage::from_file_contents(bytes))?,
            Err(e) => unread.push(format!("{}: {e}", dir.join(&s.image).display())),
        }
        corner_shapes(&rec, "world/camera/image/desired", &s.corners)?;
        // The desired pose reconstructed from the image (where the reference pose is known).
        if let (Some(c), Some(&alpha1)) = (s.candidates.get(s.choice.index), s.alphas.first()) {
            if let Some(p) = plan.reconstruct_pose(&s.corners[0], alpha1, &c.rotation) {
                target_pose(&rec, "world/target/desired", &p.x_f, &p.rotation_vector)?;
            }
        }
        for i in 0..3 {
            scalar(&rec, &format!("plan/p_ed/{}/sample", ["u", "v", "log_alpha"][i]), s.p_ed[i])?;
            scalar(&rec, &format!("plan/theta_d/{}/sample", ["x", "y", "z"][i]), s.theta_d[i])?;
        }
        // The spline, evaluated between samples too.
        let next = plan.samples.get(k + 1).map(|n| n.time_secs).unwrap_or(s.time_secs);
        for j in 0..4 {
            let t = s.time_secs + (next - s.time_secs) * j as f64 / 4.0;
            rec.set_duration_secs("time", t);
            let d = plan.trajectory.at(t);
            for i in 0..3 {
                scalar(&rec, &format!("plan/p_ed/{}/spline", ["u", "v", "log_alpha"][i]), d.p_ed[i])?;
                scalar(&rec, &format!("plan/theta_d/{}/spline", ["x", "y", "z"][i]), d.theta_d[i])?;
            }
            if next == s.time_secs {
                break;
            }
        }
    }
    rec.flush_blocking()?;
    Ok(unread)
}
