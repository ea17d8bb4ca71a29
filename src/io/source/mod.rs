//! Frame sources behind one interface yielding (time, frame index, gray image): this file
//! owns the interface (`Frame`, `FrameSource`, `SourceError`) and the frame-buffer pool; each
//! source is a file of its own: an image folder (`folder`), a video file (`video`), a live
//! V4L2 or network camera (`camera`), a YUV4MPEG2 stream (`y4m`), and the synthetic renderer
//! driven by the plant (`synthetic`), closing the loop through images.

use std::path::{Path, PathBuf};

use crate::vision::image::GrayImage;

mod camera;
mod folder;
mod synthetic;
mod video;
mod y4m;

pub use camera::{is_stream_spec, redact_url, LiveCamera, NetworkCamera};
pub use folder::{parse_timestamps, read_timestamps, ImageFolder, TimestampError, Timing};
pub use synthetic::{Features, Synthetic};
pub use video::{VideoFile, VIDEO_ASSET_MAX_BYTES};
pub use y4m::{widen_stdin_pipe, Y4mStream};

use crate::io::image::IMAGE_EXTENSIONS;

/// One frame of any source.
#[derive(Clone, Debug)]
pub struct Frame {
    pub index: u64,
    pub time_secs: f64,
    pub image: GrayImage,
    /// The image's file name (image folders; empty for other sources: `index` says it).
    pub label: String,
    /// Synthetic runs with a margin: a larger rendering around `image` (the camera's view);
    /// the tag is detected on it, so that it is found beyond the camera's bounds as in a
    /// simulation with ideal features.
    pub sensor: Option<Sensor>,
    /// When the frame was decoded (or rendered): the start of its latency.
    pub decoded_at: std::time::Instant,
    /// Synthetic runs with ideal features: no image (`image` is empty), the target points'
    /// exact projections instead. `None` for every frame that has pixels.
    pub ideal: Option<IdealPoints>,
    /// Tags another detector found (`--ros2-detections`: apriltag_ros's messages): no image
    /// (`image` is empty), the detection the runner takes in place of vservo's own.
    pub detected: Option<Detected>,
    /// The frame's own encoded sample, from a video whose stream the Rerun viewer takes as it
    /// is ([`FrameSource::video_stream`]); `None` otherwise.
    pub sample: Option<EncodedSample>,
}

/// What a frame's detection gives the runner: the plan's one tag (found, not found, seen
/// twice), or the tags of a board plan seen (the runner completes the board from them).
#[derive(Clone, Debug, PartialEq)]
pub enum Detected {
    Tag(crate::vision::tag::Detection),
    Tags(Vec<crate::vision::tag::TagCorners>),
}

/// A codec whose samples the Rerun viewer decodes as a video stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StreamCodec {
    H264,
    H265,
    Av1,
}

/// One frame's encoded data as the demuxer read it: H.264 / H.265 in Annex B (start codes; a
/// keyframe carrying its parameter sets), AV1 as OBUs (a keyframe carrying the sequence
/// header).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EncodedSample {
    pub bytes: Vec<u8>,
    pub keyframe: bool,
}

/// The target points of a frame with ideal features (the paper's simulation).
#[derive(Clone, Debug, PartialEq)]
pub enum IdealPoints {
    /// Their exact projections, as the lens images them.
    Seen(Vec<nalgebra::Point2<f64>>),
    /// A point is behind the camera: no projection.
    Behind,
}

impl IdealPoints {
    /// The projections, when there are.
    pub fn points(&self) -> Option<&[nalgebra::Point2<f64>]> {
        match self {
            IdealPoints::Seen(p) => Some(p),
            IdealPoints::Behind => None,
        }
    }
}

/// A rendering larger than the camera's view by `margin_px` on every side.
#[derive(Clone, Debug)]
pub struct Sensor {
    pub image: GrayImage,
    pub margin_px: u32,
}

impl Frame {
    /// A frame of pixels just decoded (or read, or rendered): no label, no larger sensor
    /// image, no ideal points.
    pub fn decoded(index: u64, time_secs: f64, image: GrayImage) -> Self {
        Self {
            index,
            time_secs,
            image,
            label: String::new(),
            sensor: None,
            decoded_at: std::time::Instant::now(),
            ideal: None,
            detected: None,
            sample: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("{0}: no such file or folder")]
    Missing(PathBuf),
    #[error("{0}: the folder holds no images (looked for {exts})", exts = IMAGE_EXTENSIONS.join(", "))]
    EmptyFolder(PathBuf),
    #[error("{0}: not a readable image")]
    NotAnImage(PathBuf),
    #[error("{path}: is {got_w}×{got_h}, but the sequence is {want_w}×{want_h}")]
    SizeMismatch { path: PathBuf, got_w: u32, got_h: u32, want_w: u32, want_h: u32 },
    #[error("{path}: cannot open as video ({why})")]
    VideoOpen { path: PathBuf, why: String },
    #[error("{name}: {why}")]
    Stream { name: String, why: String },
    /// A recording that is damaged past some frame (a corrupt chunk, a file cut short): bad
    /// input, not a failure of the run.
    #[error("{name}: {why}")]
    Damaged { name: String, why: String },
    #[error("camera {0}: cannot open ({1})")]
    CameraOpen(String, String),
    #[error("timestamps {path}: line {line}: {why}")]
    Timestamps { path: PathBuf, line: usize, why: String },
    #[error("frame rate must be positive, got {0}")]
    BadFps(f64),
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("{0}: {1}")]
    Io(PathBuf, std::io::Error),
    /// One frame could not be read or decoded; the stream goes on after it (the run counts
    /// it as a lost frame).
    #[error("frame {index} ({label}) unreadable: {why}")]
    BadFrame { index: u64, time_secs: f64, label: String, why: String },
    /// A live source gave no frame for `secs` (said once per stall, by the source, when it
    /// starts; the run commands zero and goes on waiting).
    #[error("{label}: stalled, no frame for {secs:.2} s")]
    Stalled { time_secs: f64, label: String, secs: f64 },
    /// The plan's target cannot be drawn for a synthetic run.
    #[error("the target cannot be drawn: {0}")]
    Target(String),
    /// The source's own code panicked (a bug): the run ends with its message.
    #[error("the frame source ({label}) panicked: {message}")]
    Panicked { label: String, message: String },
}

impl From<crate::io::image::ImageError> for SourceError {
    fn from(e: crate::io::image::ImageError) -> Self {
        use crate::io::image::ImageError;
        match e {
            ImageError::Missing(p) => SourceError::Missing(p),
            ImageError::NotAnImage(p) => SourceError::NotAnImage(p),
            ImageError::Io(p, e) => SourceError::Io(p, e),
            ImageError::OpenCv(e) => SourceError::OpenCv(e),
        }
    }
}

impl SourceError {
    /// Whether the stream goes on after this error (one bad frame, not a broken source).
    pub fn is_bad_frame(&self) -> bool {
        matches!(self, SourceError::BadFrame { .. } | SourceError::Stalled { .. })
    }
}

/// Anything that yields frames in order.
pub trait FrameSource {
    /// The next frame, or `None` at the end.
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError>;
    /// Number of frames, when known.
    fn len_hint(&self) -> Option<u64> {
        None
    }
    /// A video file the Rerun viewer can play itself (MP4 with H.264, H.265 or AV1): logged
    /// once as an asset, each frame then as a reference to its timestamp (`Frame::time_secs`).
    fn video_asset(&self) -> Option<&Path> {
        None
    }
    /// A video whose encoded samples the Rerun viewer decodes as they are (H.264, H.265 or AV1
    /// without reordered frames, which the viewer's video stream cannot take): its codec. Each
    /// frame then carries its sample ([`Frame::sample`]), logged with the frame, so that a
    /// recording holds the video a frame at a time, never the whole file at once. With the
    /// file's path (its size: the room the recording needs).
    fn video_stream(&self) -> Option<(StreamCodec, &Path)> {
        None
    }
    fn describe(&self) -> String;
    /// Whether frames come from the world as it happens (a camera, a network stream, a
    /// topic): a run keeps up with it by dropping, counted, what it cannot take (frames for
    /// newer ones, images the logger is too far behind for). A recorded source (a file, a
    /// folder, a lockstep pipe, a bag, the synthetic loop) has no deadline: the run waits for
    /// its slowest output instead, and its recording holds every frame.
    fn is_live(&self) -> bool {
        false
    }
    /// Hands back a frame's pixel buffer for reuse (sources that decode or render into
    /// buffers keep a few spare, so that steady-state decoding allocates nothing).
    fn recycle(&mut self, _image: GrayImage) {}
    /// Frames the source itself passed over for newer ones before decoding them (a
    /// subscription that keeps only the newest); counted with the feed's own drops.
    fn dropped(&self) -> u64 {
        0
    }
    /// The flag the decoder sets when the run ends: a source that waits for frames by
    /// itself (a subscription) checks it and returns `Ok(None)`.
    fn stop_flag(&mut self, _stop: std::sync::Arc<std::sync::atomic::AtomicBool>) {}
}

/// Frame buffers handed back for reuse: enough for the frames in flight (the queue of two,
/// the one being processed, one being logged), so that steady-state decoding neither
/// allocates nor frees (large buffers are mapped and unmapped by the allocator each time).
#[derive(Default)]
struct FramePool(Vec<GrayImage>);

impl FramePool {
    /// A buffer to decode into (empty when none is spare).
    fn take(&mut self) -> GrayImage {
        self.0.pop().unwrap_or_else(|| GrayImage::new(0, 0, 0))
    }
    fn keep(&mut self, image: GrayImage) {
        if self.0.len() < 6 {
            self.0.push(image);
        }
    }
}
