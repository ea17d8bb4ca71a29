//! A run's per-frame entities (the frame's pixels, the overlays, the poses), buffered and sent
//! as columns: one chunk per entity every so many frames, instead of a row per entity per frame
//! through the SDK's batcher, whose cost a row (the row's own arrays, the hand-over to the
//! batching thread, its grouping there) was the logger's largest part. The recording holds the
//! same components at the same times: a row of a column is what `log` of the archetype at that
//! frame would have written.

use super::VizError;
use nalgebra::{Point2, UnitQuaternion, Vector3};
use rerun::{EntityPath, RecordingStream, TimeColumn};

use super::style::px;

/// The frames (rows) of one entity's columns.
#[derive(Default)]
struct Rows {
    frames: Vec<i64>,
    times: Vec<f64>,
}

impl Rows {
    fn push(&mut self, frame: u64, time_secs: f64) {
        self.frames.push(frame as i64);
        self.times.push(time_secs);
    }

    fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    fn len(&self) -> usize {
        self.frames.len()
    }

    /// The `frame` and `time` columns of the rows, emptied.
    fn take(&mut self) -> [TimeColumn; 2] {
        [
            TimeColumn::new_sequence("frame", self.frames.drain(..)),
            TimeColumn::new_duration_secs("time", self.times.drain(..)),
        ]
    }
}

/// Points a row, numbered 1, 2, … when `numbered` (as the corners are).
struct PointsColumn {
    path: EntityPath,
    rows: Rows,
    points: Vec<[f32; 2]>,
    lengths: Vec<usize>,
    numbered: bool,
}

impl PointsColumn {
    fn new(path: &str, numbered: bool) -> Self {
        Self { path: path.into(), rows: Rows::default(), points: Vec::new(), lengths: Vec::new(), numbered }
    }

    fn push(&mut self, frame: u64, t: f64, p: &[Point2<f64>]) {
        self.rows.push(frame, t);
        self.points.extend(p.iter().map(px));
        self.lengths.push(p.len());
    }

    fn send(&mut self, rec: &RecordingStream) -> Result<(), VizError> {
        if self.rows.is_empty() {
            return Ok(());
        }
        let mut points = rerun::Points2D::update_fields().with_positions(self.points.drain(..));
        if self.numbered {
            let labels: Vec<String> = self.lengths.iter().flat_map(|&n| (1..=n).map(|i| i.to_string())).collect();
            points = points.with_labels(labels);
        }
        rec.send_columns(
            self.path.clone(),
            self.rows.take(),
            points.columns(self.lengths.drain(..).collect::<Vec<_>>())?,
        )?;
        Ok(())
    }
}

/// Line strips a row (an outline: one; the corner tracks: one per corner, none when lost).
struct StripsColumn {
    path: EntityPath,
    rows: Rows,
    strips: Vec<Vec<[f32; 2]>>,
    lengths: Vec<usize>,
}

impl StripsColumn {
    fn new(path: &str) -> Self {
        Self { path: path.into(), rows: Rows::default(), strips: Vec::new(), lengths: Vec::new() }
    }

    fn push(&mut self, frame: u64, t: f64, strips: impl IntoIterator<Item = Vec<[f32; 2]>>) {
        self.rows.push(frame, t);
        let before = self.strips.len();
        self.strips.extend(strips);
        self.lengths.push(self.strips.len() - before);
    }

    fn send(&mut self, rec: &RecordingStream) -> Result<(), VizError> {
        if self.rows.is_empty() {
            return Ok(());
        }
        let strips = rerun::LineStrips2D::update_fields().with_strips(self.strips.drain(..));
        rec.send_columns(
            self.path.clone(),
            self.rows.take(),
            strips.columns(self.lengths.drain(..).collect::<Vec<_>>())?,
        )?;
        Ok(())
    }
}

/// One label a row on line strips (the corners' outline: whose corners they are).
struct LabelColumn {
    path: EntityPath,
    rows: Rows,
    labels: Vec<String>,
}

impl LabelColumn {
    fn send(&mut self, rec: &RecordingStream) -> Result<(), VizError> {
        if self.rows.is_empty() {
            return Ok(());
        }
        let labels = rerun::LineStrips2D::update_fields().with_labels(self.labels.drain(..));
        rec.send_columns(self.path.clone(), self.rows.take(), labels.columns_of_unit_batches()?)?;
        Ok(())
    }
}

/// The searched window, a box a row with its label, and the frames without one (cleared).
struct WindowColumn {
    path: EntityPath,
    rows: Rows,
    centers: Vec<[f32; 2]>,
    half_sizes: Vec<[f32; 2]>,
    labels: Vec<&'static str>,
    cleared: Rows,
}

impl WindowColumn {
    /// `[u0, v0, w, h]`: the box's corner and size, as `Boxes2D::from_mins_and_sizes` takes them.
    fn push(&mut self, frame: u64, t: f64, window: Option<&[f64; 4]>, label: &'static str) {
        match window {
            Some([u0, v0, w, h]) => {
                self.rows.push(frame, t);
                let half = [*w as f32 / 2.0, *h as f32 / 2.0];
                self.centers.push([*u0 as f32 + half[0], *v0 as f32 + half[1]]);
                self.half_sizes.push(half);
                self.labels.push(label);
            }
            None => self.cleared.push(frame, t),
        }
    }

    fn send(&mut self, rec: &RecordingStream) -> Result<(), VizError> {
        if !self.rows.is_empty() {
            let boxes = rerun::Boxes2D::update_fields()
                .with_centers(self.centers.drain(..))
                .with_half_sizes(self.half_sizes.drain(..))
                .with_labels(self.labels.drain(..));
            rec.send_columns(self.path.clone(), self.rows.take(), boxes.columns_of_unit_batches()?)?;
        }
        if !self.cleared.is_empty() {
            let n = self.cleared.len();
            let clear = rerun::Clear::update_fields().with_many_is_recursive(std::iter::repeat_n(false, n));
            rec.send_columns(self.path.clone(), self.cleared.take(), clear.columns_of_unit_batches()?)?;
        }
        Ok(())
    }
}

/// A pose a row: translation and rotation (as a quaternion), as [`super::style::transform`].
struct PoseColumn {
    path: EntityPath,
    rows: Rows,
    translations: Vec<[f32; 3]>,
    rotations: Vec<rerun::Quaternion>,
}

impl PoseColumn {
    fn new(path: &str) -> Self {
        Self { path: path.into(), rows: Rows::default(), translations: Vec::new(), rotations: Vec::new() }
    }

    fn push(&mut self, frame: u64, t: f64, x_f: &Vector3<f64>, rotation_vector: &Vector3<f64>) {
        self.rows.push(frame, t);
        let c = UnitQuaternion::from_scaled_axis(*rotation_vector).coords;
        self.translations.push([x_f.x as f32, x_f.y as f32, x_f.z as f32]);
        self.rotations.push(rerun::Quaternion::from_xyzw([c.x as f32, c.y as f32, c.z as f32, c.w as f32]));
    }

    fn send(&mut self, rec: &RecordingStream) -> Result<(), VizError> {
        if self.rows.is_empty() {
            return Ok(());
        }
        let pose = rerun::Transform3D::update_fields()
            .with_many_translation(self.translations.drain(..))
            .with_many_quaternion(self.rotations.drain(..));
        rec.send_columns(self.path.clone(), self.rows.take(), pose.columns_of_unit_batches()?)?;
        Ok(())
    }
}

/// The frame's pixels from a video: references into the asset, or the stream's samples.
struct VideoColumn {
    path: EntityPath,
    references: Rows,
    timestamps: Vec<i64>,
    samples: Rows,
    bytes: Vec<Vec<u8>>,
    keyframes: Vec<bool>,
}

impl VideoColumn {
    fn send(&mut self, rec: &RecordingStream) -> Result<(), VizError> {
        if !self.references.is_empty() {
            let refs = rerun::VideoFrameReference::update_fields()
                .with_many_timestamp(self.timestamps.drain(..).map(rerun::components::VideoTimestamp::from_nanos));
            rec.send_columns(self.path.clone(), self.references.take(), refs.columns_of_unit_batches()?)?;
        }
        if !self.samples.is_empty() {
            let samples = rerun::VideoStream::update_fields()
                .with_many_sample(self.bytes.drain(..))
                .with_many_is_keyframe(self.keyframes.drain(..));
            rec.send_columns(self.path.clone(), self.samples.take(), samples.columns_of_unit_batches()?)?;
        }
        Ok(())
    }
}

/// Every per-frame entity of a run's recording, buffered until [`FrameColumns::due`].
pub(super) struct FrameColumns {
    video: VideoColumn,
    corners: PointsColumn,
    corners_outline: StripsColumn,
    corners_label: LabelColumn,
    desired: PointsColumn,
    desired_outline: StripsColumn,
    window: WindowColumn,
    estimate: PoseColumn,
    truth: PoseColumn,
    truth_points: PointsColumn,
    track: StripsColumn,
    /// Frames buffered, and about how many bytes (the samples' and the points').
    frames: usize,
    bytes: usize,
    /// When the oldest buffered frame came (a viewer's overlays stay at most that late).
    since: Option<std::time::Instant>,
}

/// What a frame's columns may hold before they go: for a file [`super::FILE_BATCHING`]'s
/// bytes (what the batcher held before; [`super::run::DISK_MARGIN`] counts it).
const MAX_BYTES: usize = 1 << 20;

impl FrameColumns {
    pub(super) fn new() -> Self {
        const IMAGE: &str = "world/camera/image";
        Self {
            video: VideoColumn {
                path: IMAGE.into(),
                references: Rows::default(),
                timestamps: Vec::new(),
                samples: Rows::default(),
                bytes: Vec::new(),
                keyframes: Vec::new(),
            },
            corners: PointsColumn::new("world/camera/image/corners", true),
            corners_outline: StripsColumn::new("world/camera/image/corners/outline"),
            corners_label: LabelColumn {
                path: "world/camera/image/corners/outline".into(),
                rows: Rows::default(),
                labels: Vec::new(),
            },
            desired: PointsColumn::new("world/camera/image/desired", true),
            desired_outline: StripsColumn::new("world/camera/image/desired/outline"),
            window: WindowColumn {
                path: "world/camera/image/window".into(),
                rows: Rows::default(),
                centers: Vec::new(),
                half_sizes: Vec::new(),
                labels: Vec::new(),
                cleared: Rows::default(),
            },
            estimate: PoseColumn::new("world/target/estimate"),
            truth: PoseColumn::new("world/target/truth"),
            truth_points: PointsColumn::new("world/camera/image/truth", false),
            track: StripsColumn::new("world/camera/image/track"),
            frames: 0,
            bytes: 0,
            since: None,
        }
    }

    fn started(&mut self, bytes: usize) {
        self.bytes += bytes;
        self.since.get_or_insert_with(std::time::Instant::now);
    }

    /// A frame of the video asset, at its presentation time (+1 µs: the viewer shows the
    /// latest frame at or before the reference).
    pub(super) fn video_frame(&mut self, frame: u64, t: f64, time_secs: f64) {
        self.video.references.push(frame, t);
        self.video.timestamps.push((time_secs * 1e9).round() as i64 + 1000);
        self.started(8);
    }

    /// The frame's sample of the video stream.
    pub(super) fn sample(&mut self, frame: u64, t: f64, s: &crate::io::source::EncodedSample) {
        self.video.samples.push(frame, t);
        self.video.bytes.push(s.bytes.clone());
        self.video.keyframes.push(s.keyframe);
        self.started(s.bytes.len());
    }

    /// The current corners, numbered, their outline closed, and whose they are.
    pub(super) fn corners(&mut self, frame: u64, t: f64, c: &[Point2<f64>], label: Option<String>) {
        self.corners.push(frame, t, c);
        self.corners_outline.push(frame, t, [closed(c)]);
        if let Some(l) = label {
            self.corners_label.rows.push(frame, t);
            self.corners_label.labels.push(l);
        }
        self.started(24 * c.len());
    }

    /// The desired corners (as the lens images them), numbered, their outline closed.
    pub(super) fn desired(&mut self, frame: u64, t: f64, c: &[Point2<f64>]) {
        self.desired.push(frame, t, c);
        self.desired_outline.push(frame, t, [closed(c)]);
        self.started(24 * c.len());
    }

    pub(super) fn window(&mut self, frame: u64, t: f64, window: Option<&[f64; 4]>, label: &'static str) {
        self.window.push(frame, t, window, label);
        self.started(24);
    }

    pub(super) fn estimate(&mut self, frame: u64, t: f64, x_f: &Vector3<f64>, rotation_vector: &Vector3<f64>) {
        self.estimate.push(frame, t, x_f, rotation_vector);
        self.started(28);
    }

    /// The true pose and the true corners (synthetic frames).
    pub(super) fn truth(&mut self, frame: u64, t: f64, x_f: &Vector3<f64>, rv: &Vector3<f64>, c: &[Point2<f64>]) {
        self.truth.push(frame, t, x_f, rv);
        self.truth_points.push(frame, t, c);
        self.started(28 + 8 * c.len());
    }

    /// The corner tracks: a strip per corner (none while the tag is lost).
    pub(super) fn track(&mut self, frame: u64, t: f64, strips: Vec<Vec<[f32; 2]>>) {
        let points: usize = strips.iter().map(|s| s.len()).sum();
        self.track.push(frame, t, strips);
        self.started(8 * points + 8);
    }

    /// One frame more is in; whether the columns are due: `rows` frames, [`MAX_BYTES`], or
    /// the oldest frame `age` old.
    pub(super) fn due(&mut self, rows: usize, age: std::time::Duration) -> bool {
        self.frames += 1;
        self.frames >= rows || self.bytes >= MAX_BYTES || self.since.is_some_and(|s| s.elapsed() >= age)
    }

    /// Sends what is buffered, each entity's rows as one chunk.
    pub(super) fn send(&mut self, rec: &RecordingStream) -> Result<(), VizError> {
        self.frames = 0;
        self.bytes = 0;
        self.since = None;
        self.video.send(rec)?;
        self.corners.send(rec)?;
        self.corners_outline.send(rec)?;
        self.corners_label.send(rec)?;
        self.desired.send(rec)?;
        self.desired_outline.send(rec)?;
        self.window.send(rec)?;
        self.estimate.send(rec)?;
        self.truth.send(rec)?;
        self.truth_points.send(rec)?;
        self.track.send(rec)
    }
}

/// A closed outline through the points.
fn closed(p: &[Point2<f64>]) -> Vec<[f32; 2]> {
    let mut strip: Vec<[f32; 2]> = Vec::with_capacity(p.len() + 1);
    strip.extend(p.iter().map(px));
    if let Some(first) = strip.first().copied() {
        strip.push(first);
    }
    strip
}
