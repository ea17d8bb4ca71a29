//! A `vsrun` recording: its static setup, each frame's pixels and overlays, the time series
//! in columns, and the logger the pipeline's logger thread drives.

use super::VizError;
use std::path::Path;

use nalgebra::Point2;
use rerun::RecordingStream;

use super::columns::FrameColumns;
use super::style::{corners_style, px, reference_pose, style_truth, target_outline};
use super::style::{log_camera, reference, set_time, style, AXES, BLUE, GRAY, GREEN, ORANGE, WINDOW};
use crate::core::camera::Intrinsics;
use crate::io::plan::Plan;
use crate::run::record::FrameRecord;

/// Whether a recording to `sink` has room for the video asset at `asset`, which is written
/// first: on a file's disk, the asset's size and [`DISK_MARGIN`] free. When not, why, in
/// one line: the recording is then made without the asset, its frames logged as JPEG images
/// as from any other source (and closed whole if even their room runs out). A viewer, or a
/// disk whose free space cannot be told, has room.
pub fn room_for_video_asset(sink: &super::Sink, asset: &Path) -> Result<(), String> {
    room_for_video(sink, asset, "the recording holds the frames as JPEG images instead of the video")
}

/// Whether a recording to `sink` has room for a video logged as a stream, a sample a frame
/// ([`video_stream`]): on a file's disk, the video's size and [`DISK_MARGIN`] free. When not,
/// why, in one line: the recording is made all the same and closed whole, with its footer, when
/// the disk's margin is reached ([`RunLogger::with_disk_watch`]), holding the frames up to there.
pub fn room_for_video_stream(sink: &super::Sink, video: &Path) -> Result<(), String> {
    room_for_video(sink, video, "the recording is closed, with its footer, when the room runs out")
}

/// The check both share: `video`'s size and [`DISK_MARGIN`] free on the recording's disk, else
/// a line ending in `then` (what the recording does about it).
fn room_for_video(sink: &super::Sink, video: &Path, then: &str) -> Result<(), String> {
    let super::Sink::Save(rrd) = sink else { return Ok(()) };
    let (Some(free), Ok(size)) = (crate::io::disk::free_bytes(rrd), std::fs::metadata(video).map(|m| m.len())) else {
        return Ok(());
    };
    if free >= size.saturating_add(DISK_MARGIN) {
        return Ok(());
    }
    Err(format!(
        "the disk holding {} has {:.2} MB free, too little for the video {} ({:.2} MB) with {:.1} MB to spare: {then}",
        rrd.display(),
        free as f64 / 1e6,
        video.display(),
        size as f64 / 1e6,
        DISK_MARGIN as f64 / 1e6
    ))
}

/// Starts a video stream: its codec, once; each frame then logs its own sample
/// (into the frame columns), so that the recording never holds more of the video than the batcher
/// does (unlike an asset, which is the whole file in one blob).
pub fn video_stream(rec: &RecordingStream, codec: crate::io::source::StreamCodec) -> Result<(), VizError> {
    use crate::io::source::StreamCodec;
    use rerun::components::VideoCodec;
    let codec = match codec {
        StreamCodec::H264 => VideoCodec::H264,
        StreamCodec::H265 => VideoCodec::H265,
        StreamCodec::Av1 => VideoCodec::AV1,
    };
    rec.log_static("world/camera/image", &rerun::VideoStream::new(codec))?;
    Ok(())
}

/// Logs an MP4 video once as an asset; frames then refer to it (`VideoFrameReference`).
/// On a recording to a file, see [`room_for_video_asset`] first.
pub fn video_asset(rec: &RecordingStream, path: &Path) -> Result<(), VizError> {
    rec.log_static("world/camera/image", &rerun::AssetVideo::from_file_path(path)?)?;
    Ok(())
}

/// Static setup of a `vsrun` recording: the camera, the reference corners (and the
/// reference pose when known), the series styles, the target outlines.
pub fn setup_run(rec: &RecordingStream, plan: &Plan) -> Result<(), VizError> {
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

    /// Adds this frame's corners (or forgets the track when the tag is lost): the track's
    /// strips, one per corner.
    pub fn strips(&mut self, corners: Option<&[Point2<f64>]>) -> Vec<Vec<[f32; 2]>> {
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
        (0..n).map(|i| self.history.iter().filter_map(|c| c.get(i)).map(px).collect()).collect()
    }
}

/// One `vsrun` frame's pixels, overlays (current and desired corners, the searched window,
/// the true corners), poses and corner tracks, into the columns (JPEG images at once, as
/// rows: they are large and few). The series go through [`SeriesBatch`].
fn add_frame(
    rec: &RecordingStream,
    cols: &mut FrameColumns,
    tracks: &mut CornerTracks,
    f: &crate::run::pipeline::VizFrame,
    video: Video,
    jpeg_quality: i32,
    camera: &Intrinsics,
) -> Result<(), VizError> {
    let r = &f.record;
    let (n, t) = (r.frame, r.time_secs);
    match (video, &f.sample, &f.image) {
        (Video::Asset, _, _) => cols.video_frame(n, t, t),
        (Video::Stream, Some(s), _) => cols.sample(n, t, s),
        (Video::Images, _, Some(img)) => {
            set_time(rec, n, t);
            rec.log(
                "world/camera/image",
                &rerun::EncodedImage::from_file_contents(crate::io::image::encode_jpeg(img, jpeg_quality)?)
                    .with_media_type(rerun::MediaType::JPEG),
            )?;
        }
        _ => {}
    }
    if let Some(c) = &r.corners {
        cols.corners(n, t, c, corners_label(r));
    }
    // The plan's corners are ideal pinhole pixels: drawn where the lens images them.
    let desired: Vec<Point2<f64>> = r.desired_corners.iter().map(|p| camera.seen_from_ideal(p)).collect();
    cols.desired(n, t, &desired);
    let label =
        if r.found_by == Some(crate::vision::tag::FoundBy::Window) { "window" } else { "window (missed: full frame)" };
    cols.window(n, t, r.window.as_ref(), label);
    if let Some(p) = &r.pose_estimate {
        cols.estimate(n, t, &p.x_f, &p.rotation_vector);
    }
    if let Some(tr) = &r.truth {
        cols.truth(n, t, &tr.x_f, &tr.rotation_vector, &tr.corners);
    }
    cols.track(n, t, tracks.strips(r.corners.as_deref()));
    Ok(())
}

/// Whose the frame's corners are, for the outline's label: "refined", "blend 0.63",
/// "libapriltag" (a board: how many tags each).
pub(super) fn corners_label(r: &FrameRecord) -> Option<String> {
    use crate::vision::tag::CornerSource;
    let from = r.corners_from.as_ref()?;
    let name = |s: &crate::run::record::TagCornerSource| match s.used {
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

    fn send(&mut self, rec: &RecordingStream) -> Result<(), VizError> {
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

    pub fn add(&mut self, rec: &RecordingStream, r: &FrameRecord) -> Result<(), VizError> {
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

    pub fn flush(&mut self, rec: &RecordingStream) -> Result<(), VizError> {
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
    /// The frames' pixels, overlays and poses, sent every `frame_rows` frames (or sooner:
    /// [`FrameColumns::due`]).
    frames: FrameColumns,
    frame_rows: (usize, std::time::Duration),
    video: Video,
    jpeg_quality: i32,
    /// Streams to a viewer: how long the final flush may wait for it.
    flush_within: Option<std::time::Duration>,
    /// A recording to a file: its path, watched for the free space on its disk.
    disk: Option<DiskWatch>,
}

/// Where a recording's pixels come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Video {
    /// The frames' gray images, as JPEG.
    Images,
    /// The video asset already logged ([`video_asset`]): frames refer to it.
    Asset,
    /// The video stream begun ([`video_stream`]): frames bring their samples.
    Stream,
}

/// The free space under a recording, looked at every few frames: below [`DISK_MARGIN`] the
/// recording is closed (its last chunks and footer written while there is room, and the
/// file's end read back for the footer), and the run goes on without it.
struct DiskWatch {
    path: std::path::PathBuf,
    frames: u32,
    /// Why the recording was closed, not yet said.
    closed: Option<String>,
}

/// The room kept on a recording's disk: what the batcher and the frame columns may hold (1 MiB
/// each, [`FILE_BATCHING`]; the series kept for columns), the footer (a row per chunk) and a few frames in flight.
///
/// [`FILE_BATCHING`]: super::FILE_BATCHING
pub const DISK_MARGIN: u64 = 4 << 20;

impl RunLogger {
    /// Bounds the final flush (a viewer over the network): what has not reached the viewer
    /// by then is reported as an error instead of waited for.
    pub fn with_flush_timeout(mut self, d: std::time::Duration) -> Self {
        self.flush_within = Some(d);
        self
    }

    /// Watches the free space on the disk holding `path` (the recording's file): the
    /// recording is closed whole before the disk fills.
    pub fn with_disk_watch(mut self, path: &std::path::Path) -> Self {
        self.disk = Some(DiskWatch { path: path.to_path_buf(), frames: 0, closed: None });
        self
    }

    /// Frames of the time series per `send_columns` ([`Sink::series_rows`]).
    pub fn with_series_rows(mut self, rows: usize) -> Self {
        self.series = SeriesBatch::new(rows);
        self
    }

    /// Frames of pixels and overlays per chunk, and the oldest's age at most ([`Sink::frame_rows`]).
    ///
    /// [`Sink::frame_rows`]: super::Sink::frame_rows
    pub fn with_frame_rows(mut self, (rows, age): (usize, std::time::Duration)) -> Self {
        self.frame_rows = (rows.max(1), age);
        self
    }

    /// `video`: where the frames' pixels come from. `track_frames`: length of the corner
    /// tracks.
    pub fn new(rec: RecordingStream, camera: Intrinsics, video: Video, track_frames: usize) -> Self {
        Self {
            rec: Some(rec),
            camera,
            tracks: CornerTracks::new(track_frames),
            series: SeriesBatch::new(64),
            frames: FrameColumns::new(),
            frame_rows: (1, std::time::Duration::ZERO),
            video,
            jpeg_quality: 90,
            flush_within: None,
            disk: None,
        }
    }
}

impl crate::run::pipeline::FrameLogger for RunLogger {
    fn log(&mut self, f: &crate::run::pipeline::VizFrame) -> Result<(), crate::run::pipeline::LogError> {
        Ok(self.log_frame(f)?)
    }

    fn finish(self: Box<Self>) -> Result<(), crate::run::pipeline::LogError> {
        Ok(self.close()?)
    }

    fn closed_early(&mut self) -> Option<String> {
        self.disk.as_mut().and_then(|d| d.closed.take())
    }

    fn wants_images(&self) -> bool {
        // Frames of a video asset or stream come with the video's own pixels.
        self.video == Video::Images
    }
}

impl RunLogger {
    /// Closes the recording while its disk has room, when that room is running out.
    fn watch_disk(&mut self, frame: u64) -> Result<(), VizError> {
        let Some(d) = &mut self.disk else { return Ok(()) };
        d.frames += 1;
        if self.rec.is_none() || d.frames % 4 != 1 {
            return Ok(());
        }
        let Some(free) = crate::io::disk::free_bytes(&d.path) else { return Ok(()) };
        if free >= DISK_MARGIN {
            return Ok(());
        }
        let closed = format!(
            "the disk holding {} has {:.1} MB left: the recording was closed at frame {frame}",
            d.path.display(),
            free as f64 / 1e6
        );
        let flushed = match self.rec.take() {
            Some(rec) => {
                let flushed = self.frames.send(&rec).and_then(|()| self.series.flush(&rec));
                // The footer is written when the last clone of the stream goes (its writer
                // thread joined): the file is complete, or cut, once this returns.
                drop(rec);
                flushed
            }
            None => Ok(()),
        };
        // What reached the disk, read back: a file whose writes failed lacks the footer.
        d.closed = Some(match super::sink::ends_with_rrd_footer(&d.path) {
            Ok(true) => format!("{closed}, its last chunks and footer written while there was room (the file ends with the RRD footer); the run goes on without it"),
            Ok(false) => format!("{closed}, but its end did not reach the disk: the file lacks the RRD footer (it is cut); the run goes on without it"),
            Err(e) => format!("{closed}; its end could not be read back ({e}), it may be cut; the run goes on without it"),
        });
        flushed
    }

    fn log_frame(&mut self, f: &crate::run::pipeline::VizFrame) -> Result<(), VizError> {
        self.watch_disk(f.record.frame)?;
        let Some(rec) = &self.rec else { return Ok(()) };
        let r = &f.record;
        if f.sample_only {
            if let Some(s) = &f.sample {
                self.frames.sample(r.frame, r.time_secs, s);
            }
        } else {
            add_frame(rec, &mut self.frames, &mut self.tracks, f, self.video, self.jpeg_quality, &self.camera)?;
            self.series.add(rec, r)?;
        }
        if self.frames.due(self.frame_rows.0, self.frame_rows.1) {
            self.frames.send(rec)?;
        }
        Ok(())
    }

    fn close(mut self: Box<Self>) -> Result<(), VizError> {
        if let Some(rec) = self.rec.take() {
            self.frames.send(&rec)?;
            self.series.flush(&rec)?;
            if let Some(d) = self.flush_within {
                if let Err(e) = rec.flush_with_timeout(d) {
                    return Err(viz_error!(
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
