//! Frame sources behind one interface yielding (time, frame index, gray image): an image
//! folder, a video file, a live camera (the only users of OpenCV's imgcodecs / videoio),
//! and the synthetic renderer driven by the plant (closing the loop through images).

use std::path::{Path, PathBuf};

use opencv::core::{Mat, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc, videoio};

use crate::core::control::Command;
use crate::sim::render::Renderer;
use crate::sim::Plant;
use crate::vision::image::GrayImage;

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
    fn describe(&self) -> String;
    /// Hands back a frame's pixel buffer for reuse (sources that decode or render into
    /// buffers keep a few spare, so that steady-state decoding allocates nothing).
    fn recycle(&mut self, _image: GrayImage) {}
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

pub const IMAGE_EXTENSIONS: [&str; 9] = ["png", "jpg", "jpeg", "pgm", "ppm", "pnm", "bmp", "tif", "tiff"];

/// Is this an image file by its extension?
pub fn is_image_path(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .map(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        .unwrap_or(false)
}

/// Natural order: digit runs compare by value ("img2" < "img10").
pub fn natural_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    let (mut ai, mut bi) = (a.chars().peekable(), b.chars().peekable());
    loop {
        match (ai.peek().copied(), bi.peek().copied()) {
            (None, None) => return std::cmp::Ordering::Equal,
            (None, _) => return std::cmp::Ordering::Less,
            (_, None) => return std::cmp::Ordering::Greater,
            (Some(x), Some(y)) if x.is_ascii_digit() && y.is_ascii_digit() => {
                let mut na = String::new();
                while let Some(c) = ai.peek().copied().filter(char::is_ascii_digit) {
                    na.push(c);
                    ai.next();
                }
                let mut nb = String::new();
                while let Some(c) = bi.peek().copied().filter(char::is_ascii_digit) {
                    nb.push(c);
                    bi.next();
                }
                let (ta, tb) = (na.trim_start_matches('0'), nb.trim_start_matches('0'));
                let ord = ta.len().cmp(&tb.len()).then_with(|| ta.cmp(tb)).then_with(|| na.len().cmp(&nb.len()));
                if ord != std::cmp::Ordering::Equal {
                    return ord;
                }
            }
            (Some(x), Some(y)) => {
                if x != y {
                    return x.cmp(&y);
                }
                ai.next();
                bi.next();
            }
        }
    }
}

/// Lists the images of a folder in natural order.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, SourceError> {
    if !dir.exists() {
        return Err(SourceError::Missing(dir.to_path_buf()));
    }
    let rd = std::fs::read_dir(dir).map_err(|e| SourceError::Io(dir.to_path_buf(), e))?;
    let mut v: Vec<PathBuf> =
        rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_file() && is_image_path(p)).collect();
    v.sort_by(|a, b| {
        natural_cmp(
            &a.file_name().unwrap_or_default().to_string_lossy(),
            &b.file_name().unwrap_or_default().to_string_lossy(),
        )
    });
    Ok(v)
}

/// Converts an OpenCV Mat (gray, BGR or BGRA, 8-bit) to a [`GrayImage`].
pub fn gray_from_mat(m: &Mat) -> Result<GrayImage, SourceError> {
    // Convert only what needs converting; a continuous 8-bit gray Mat is copied once.
    let mut converted = Mat::default();
    let gray: &Mat = match m.channels() {
        1 => m,
        3 | 4 => {
            let code = if m.channels() == 3 { imgproc::COLOR_BGR2GRAY } else { imgproc::COLOR_BGRA2GRAY };
            imgproc::cvt_color(m, &mut converted, code, 0)?;
            &converted
        }
        _ => return Err(SourceError::OpenCv(opencv::Error::new(opencv::core::StsBadArg, "unsupported channel count"))),
    };
    let mut g8 = Mat::default();
    let gray: &Mat = if gray.depth() != opencv::core::CV_8U {
        let scale = if gray.depth() == opencv::core::CV_16U { 1.0 / 256.0 } else { 1.0 };
        gray.convert_to(&mut g8, opencv::core::CV_8U, scale, 0.0)?;
        &g8
    } else {
        gray
    };
    let (w, h) = (gray.cols() as u32, gray.rows() as u32);
    let pixels =
        if gray.is_continuous() { gray.data_bytes()?.to_vec() } else { gray.try_clone()?.data_bytes()?.to_vec() };
    Ok(GrayImage { width: w, height: h, pixels })
}

/// Converts an 8-bit gray, BGR or BGRA Mat into `out`, reusing its buffer: the colour
/// conversion writes straight into it (one pass over the pixels, no intermediate copy).
pub fn gray_into(m: &Mat, out: &mut GrayImage) -> Result<(), SourceError> {
    let (w, h) = (m.cols().max(0) as u32, m.rows().max(0) as u32);
    let code = match (m.channels(), m.depth()) {
        (1, opencv::core::CV_8U) => None,
        (3, opencv::core::CV_8U) => Some(imgproc::COLOR_BGR2GRAY),
        (4, opencv::core::CV_8U) => Some(imgproc::COLOR_BGRA2GRAY),
        _ => {
            *out = gray_from_mat(m)?;
            return Ok(());
        }
    };
    out.width = w;
    out.height = h;
    out.pixels.resize(w as usize * h as usize, 0);
    let want = out.pixels.as_ptr();
    let mut dst = Mat::new_rows_cols_with_data_mut(h as i32, w as i32, out.pixels.as_mut_slice())?;
    match code {
        Some(c) => imgproc::cvt_color(m, &mut dst, c, 0)?,
        None => m.copy_to(&mut dst)?,
    }
    if dst.data() != want {
        // OpenCV reallocated (it should not for a matching 8-bit gray header): copy back.
        let bytes = dst.data_bytes()?.to_vec();
        drop(dst);
        out.pixels.copy_from_slice(&bytes);
    }
    Ok(())
}

/// An OpenCV Mat view of a gray image (copied).
pub fn mat_from_gray(img: &GrayImage) -> Result<Mat, SourceError> {
    let m = Mat::new_rows_cols_with_data(img.height as i32, img.width as i32, &img.pixels)?;
    Ok(m.try_clone()?)
}

/// Reads one image file as gray.
pub fn read_gray(path: &Path) -> Result<GrayImage, SourceError> {
    if !path.exists() {
        return Err(SourceError::Missing(path.to_path_buf()));
    }
    let m = imgcodecs::imread(path, imgcodecs::IMREAD_UNCHANGED)
        .map_err(|_| SourceError::NotAnImage(path.to_path_buf()))?;
    if m.empty() {
        return Err(SourceError::NotAnImage(path.to_path_buf()));
    }
    gray_from_mat(&m)
}

/// Writes a gray image (format by extension).
/// JPEG bytes of a gray image (quality 1–100), for compact image logging.
pub fn encode_jpeg(img: &GrayImage, quality: i32) -> Result<Vec<u8>, SourceError> {
    let m = mat_from_gray(img)?;
    let mut buf = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, quality.clamp(1, 100)]);
    imgcodecs::imencode(".jpg", &m, &mut buf, &params)?;
    Ok(buf.to_vec())
}

/// A gray image through JPEG at quality 1–100 and back (OpenCV's codec): what a camera's or a
/// stream's compression does to it.
pub fn jpeg_round_trip(img: &GrayImage, quality: i32) -> Result<GrayImage, SourceError> {
    let bytes = encode_jpeg(img, quality)?;
    let m = imgcodecs::imdecode(&Vector::<u8>::from_slice(&bytes), imgcodecs::IMREAD_GRAYSCALE)?;
    gray_from_mat(&m)
}

pub fn write_gray(path: &Path, img: &GrayImage) -> Result<(), SourceError> {
    let m = mat_from_gray(img)?;
    let ok = imgcodecs::imwrite(path, &m, &Vector::new())?;
    if !ok {
        return Err(SourceError::NotAnImage(path.to_path_buf()));
    }
    Ok(())
}

/// Frame times: a constant rate, or a file.
#[derive(Clone, Debug)]
pub enum Timing {
    Fps(f64),
    /// One time in seconds per image, in order (lines "t" or "name t"; `#` comments).
    File(PathBuf),
}

/// Reads a timestamps file: for each line "t" or "name t".
pub fn read_timestamps(path: &Path) -> Result<Vec<(Option<String>, f64)>, SourceError> {
    let text = std::fs::read_to_string(path).map_err(|e| SourceError::Io(path.to_path_buf(), e))?;
    parse_timestamps(&text).map_err(|(line, why)| SourceError::Timestamps { path: path.to_path_buf(), line, why })
}

/// Parses timestamps: per line "t" or "name t" (seconds; whitespace or a comma between;
/// `#` starts a comment), strictly increasing and finite. Errors carry the line number.
pub fn parse_timestamps(text: &str) -> Result<Vec<(Option<String>, f64)>, (usize, String)> {
    let mut out: Vec<(Option<String>, f64)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let parts: Vec<&str> = line.split(|c: char| c.is_whitespace() || c == ',').filter(|s| !s.is_empty()).collect();
        let (name, t) = match parts.as_slice() {
            [t] => (None, *t),
            [n, t] => (Some(n.to_string()), *t),
            _ => return Err((i + 1, format!("expected \"t\" or \"name t\", got {line:?}"))),
        };
        let t: f64 = t.parse().map_err(|_| (i + 1, format!("{t:?} is not a number")))?;
        if !t.is_finite() {
            return Err((i + 1, "time is not finite".into()));
        }
        if let Some(&(_, prev)) = out.last() {
            if t <= prev {
                return Err((i + 1, format!("time {t} does not increase (previous {prev})")));
            }
        }
        out.push((name, t));
    }
    Ok(out)
}

/// A folder of images in natural order.
pub struct ImageFolder {
    dir: PathBuf,
    files: Vec<PathBuf>,
    times: Vec<f64>,
    next: usize,
    size: Option<(u32, u32)>,
}

impl ImageFolder {
    /// Opens `dir`: its images in natural order.
    pub fn open(dir: &Path, timing: &Timing) -> Result<Self, SourceError> {
        let files = list_images(dir)?;
        if files.is_empty() {
            return Err(SourceError::EmptyFolder(dir.to_path_buf()));
        }
        let times = match timing {
            Timing::Fps(fps) => {
                if !(fps.is_finite() && *fps > 0.0) {
                    return Err(SourceError::BadFps(*fps));
                }
                (0..files.len()).map(|k| k as f64 / fps).collect()
            }
            Timing::File(p) => {
                let ts = read_timestamps(p)?;
                let named = ts.iter().any(|(n, _)| n.is_some());
                if named {
                    let map: std::collections::HashMap<String, f64> =
                        ts.iter().filter_map(|(n, t)| n.clone().map(|n| (n, *t))).collect();
                    let mut v = Vec::new();
                    for f in &files {
                        let name = f.file_name().unwrap_or_default().to_string_lossy().to_string();
                        match map.get(&name) {
                            Some(t) => v.push(*t),
                            None => {
                                return Err(SourceError::Timestamps {
                                    path: p.clone(),
                                    line: 0,
                                    why: format!("no time for {name}"),
                                })
                            }
                        }
                    }
                    v
                } else {
                    if ts.len() != files.len() {
                        return Err(SourceError::Timestamps {
                            path: p.clone(),
                            line: ts.len(),
                            why: format!("{} times for {} images", ts.len(), files.len()),
                        });
                    }
                    ts.into_iter().map(|(_, t)| t).collect()
                }
            }
        };
        Ok(Self { dir: dir.to_path_buf(), files, times, next: 0, size: None })
    }

    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

impl FrameSource for ImageFolder {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let Some(path) = self.files.get(self.next).cloned() else { return Ok(None) };
        let k = self.next;
        self.next += 1;
        let label = path.file_name().unwrap_or_default().to_string_lossy().into_owned();
        // One unreadable or odd-sized image is one lost frame, not the end of the run.
        let bad = |why: String| SourceError::BadFrame {
            index: k as u64,
            time_secs: self.times[k],
            label: label.clone(),
            why,
        };
        let img = read_gray(&path).map_err(|e| bad(e.to_string()))?;
        match self.size {
            None => self.size = Some((img.width, img.height)),
            Some((w, h)) if (w, h) != (img.width, img.height) => {
                return Err(bad(SourceError::SizeMismatch {
                    path,
                    got_w: img.width,
                    got_h: img.height,
                    want_w: w,
                    want_h: h,
                }
                .to_string()));
            }
            _ => {}
        }
        Ok(Some(Frame { label, ..Frame::decoded(k as u64, self.times[k], img) }))
    }
    fn len_hint(&self) -> Option<u64> {
        Some(self.files.len() as u64)
    }
    fn describe(&self) -> String {
        format!("image folder {} ({} images)", self.dir.display(), self.files.len())
    }
}

/// A video file through OpenCV's FFmpeg backend; times from the container.
pub struct VideoFile {
    path: PathBuf,
    cap: videoio::VideoCapture,
    index: u64,
    fps: f64,
    frames: Option<u64>,
    last_time: f64,
    /// MP4-family container with a codec the Rerun viewer decodes.
    rerun_playable: bool,
    /// The decoder's output (BGR), reused.
    decoded: Mat,
    spare: FramePool,
    /// Reads in a row that gave no frame.
    failures: u32,
}

/// Reads in a row that may fail before a video is taken to end early.
const MAX_VIDEO_FAILURES: u32 = 8;

/// FourCCs of the codecs Rerun's video asset plays (in an MP4 container).
const RERUN_CODECS: [&str; 6] = ["avc1", "h264", "hev1", "hvc1", "hevc", "av01"];

fn fourcc_text(code: f64) -> String {
    let c = code as u32;
    (0..4).map(|i| char::from(((c >> (8 * i)) & 0xff) as u8)).collect::<String>().to_ascii_lowercase()
}

impl VideoFile {
    pub fn open(path: &Path) -> Result<Self, SourceError> {
        if !path.exists() {
            return Err(SourceError::Missing(path.to_path_buf()));
        }
        let cap = videoio::VideoCapture::from_file(path, videoio::CAP_FFMPEG)
            .map_err(|e| SourceError::VideoOpen { path: path.to_path_buf(), why: e.message.clone() })?;
        if !cap.is_opened().unwrap_or(false) {
            return Err(SourceError::VideoOpen { path: path.to_path_buf(), why: "no decodable video stream".into() });
        }
        let fps = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
        let n = cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap_or(0.0);
        let fourcc = fourcc_text(cap.get(videoio::CAP_PROP_FOURCC).unwrap_or(0.0));
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        let rerun_playable = ["mp4", "m4v", "mov"].contains(&ext.as_str()) && RERUN_CODECS.contains(&fourcc.as_str());
        Ok(Self {
            path: path.to_path_buf(),
            cap,
            index: 0,
            fps,
            frames: (n > 0.0).then_some(n as u64),
            last_time: f64::NEG_INFINITY,
            rerun_playable,
            decoded: Mat::default(),
            spare: FramePool::default(),
            failures: 0,
        })
    }

    fn nominal_time(&self, index: u64) -> f64 {
        index as f64 / if self.fps > 0.0 { self.fps } else { 30.0 }
    }

    /// The container's nominal frame rate (0 if unknown).
    pub fn fps(&self) -> f64 {
        self.fps
    }
}

impl FrameSource for VideoFile {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let (ok, read_error) = match self.cap.read(&mut self.decoded) {
            Ok(ok) => (ok && !self.decoded.empty(), None),
            Err(e) => (false, Some(e.message)),
        };
        if !ok {
            // Before the container's frame count: a frame that did not decode. Skip it as a
            // lost frame, a few times in a row at most (then the file is taken to end here).
            let more = self.frames.is_some_and(|n| self.index + 1 < n);
            if more && self.failures < MAX_VIDEO_FAILURES {
                self.failures += 1;
                let k = self.index;
                self.index += 1;
                let t = self.nominal_time(k).max(self.last_time + 1e-6);
                self.last_time = t;
                let why = read_error.unwrap_or_else(|| "the decoder returned no frame".into());
                return Err(SourceError::BadFrame { index: k, time_secs: t, label: String::new(), why });
            }
            return Ok(None);
        }
        self.failures = 0;
        let ms = self.cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(f64::NAN);
        let mut t = if ms.is_finite() && ms >= 0.0 { ms / 1000.0 } else { f64::NAN };
        if !t.is_finite() || t <= self.last_time {
            // Containers without usable timestamps: fall back to the nominal rate.
            t = self.nominal_time(self.index);
            if t <= self.last_time {
                t = self.last_time + 1e-6;
            }
        }
        self.last_time = t;
        let mut img = self.spare.take();
        gray_into(&self.decoded, &mut img)?;
        let k = self.index;
        self.index += 1;
        Ok(Some(Frame::decoded(k, t, img)))
    }
    fn recycle(&mut self, image: GrayImage) {
        self.spare.keep(image);
    }
    fn len_hint(&self) -> Option<u64> {
        self.frames
    }
    fn video_asset(&self) -> Option<&Path> {
        self.rerun_playable.then_some(self.path.as_path())
    }
    fn describe(&self) -> String {
        format!("video {} ({:.2} fps)", self.path.display(), self.fps)
    }
}

/// What a live source (a V4L2 or network camera) keeps between frames: its clock (frame
/// times from the wall clock since opening), the next index, the decoded BGR frame and spare
/// gray buffers.
struct Live {
    start: std::time::Instant,
    index: u64,
    decoded: Mat,
    spare: FramePool,
}

impl Live {
    fn new() -> Self {
        Self { start: std::time::Instant::now(), index: 0, decoded: Mat::default(), spare: FramePool::default() }
    }

    /// The frame just read into `decoded`, in gray, stamped now.
    fn frame(&mut self) -> Result<Frame, SourceError> {
        let t = self.start.elapsed().as_secs_f64();
        let k = self.index;
        self.index += 1;
        let mut img = self.spare.take();
        gray_into(&self.decoded, &mut img)?;
        Ok(Frame::decoded(k, t, img))
    }
}

/// A URL with its password (or token) hidden: `rtsp://user:secret@host/…` →
/// `rtsp://user:***@host/…`, and `?password=…`-style query values too. What messages,
/// records and recordings show of a network camera.
pub fn redact_url(url: &str) -> String {
    let mut out = url.to_string();
    if let Some(scheme_end) = out.find("://") {
        let rest = scheme_end + 3;
        let authority_end = out[rest..].find(['/', '?', '#']).map_or(out.len(), |i| rest + i);
        if let Some(at) = out[rest..authority_end].rfind('@') {
            let userinfo = &out[rest..rest + at];
            let shown = match userinfo.find(':') {
                Some(c) => format!("{}:***", &userinfo[..c]),
                None => "***".to_string(),
            };
            out.replace_range(rest..rest + at, &shown);
        }
    }
    if let Some(q) = out.find('?') {
        let (head, query) = out.split_at(q + 1);
        let hidden: Vec<String> = query
            .split('&')
            .map(|kv| match kv.split_once('=') {
                Some((k, _))
                    if ["password", "passwd", "pass", "pwd", "token", "key", "secret", "auth"]
                        .contains(&k.to_ascii_lowercase().as_str()) =>
                {
                    format!("{k}=***")
                }
                _ => kv.to_string(),
            })
            .collect();
        out = format!("{head}{}", hidden.join("&"));
    }
    out
}

/// Whether a `--camera` argument is a network stream or a GStreamer pipeline rather than
/// a V4L2 device: a URL with a scheme (rtsp://, http(s)://, udp://, tcp://, rtmp://, srt://)
/// or a pipeline (elements joined by `!`).
pub fn is_stream_spec(spec: &str) -> bool {
    spec.contains("://") || spec.contains(" ! ")
}

/// How long a network stream may stay silent (opening, or between frames) before it is taken
/// to have dropped.
const STREAM_TIMEOUT_MS: i32 = 3000;
/// Reconnection backoff: first retry after this, doubling up to `RECONNECT_MAX_S`.
const RECONNECT_FIRST_S: f64 = 0.25;
const RECONNECT_MAX_S: f64 = 2.0;

/// A network camera through OpenCV's FFmpeg backend (rtsp://, http(s):// MJPEG, udp://,
/// tcp://, …) or a GStreamer pipeline through OpenCV's GStreamer backend (where Debian's
/// OpenCV has it); times from the wall clock since opening. A stream that drops (a read
/// error, or no frame for 3 s) is reopened with backoff (0.25 s, doubling to 2 s); while it is
/// down each attempt is reported as a lost frame with the reason, and the run goes on. The
/// URL's credentials never appear in what it reports ([`redact_url`]).
pub struct NetworkCamera {
    url: String,
    shown: String,
    cap: Option<videoio::VideoCapture>,
    live: Live,
    /// Failed reconnection attempts in a row, and when the next is due.
    attempts: u32,
    next_attempt: std::time::Instant,
}

impl NetworkCamera {
    pub fn open(url: &str) -> Result<Self, SourceError> {
        let shown = redact_url(url);
        if shown != url {
            // FFmpeg's own messages quote the URL whole ("Connection to rtsp://user:secret@…
            // failed"): with credentials in it, FFmpeg is kept quiet (OpenCV reads these when
            // it first loads FFmpeg, which a run with a network camera has not done yet);
            // vservo's own messages say what failed, with the URL redacted.
            std::env::set_var("OPENCV_FFMPEG_DEBUG", "1");
            std::env::set_var("OPENCV_FFMPEG_LOGLEVEL", "-8");
        }
        let cap = Self::connect(url).map_err(|why| SourceError::Stream { name: shown.clone(), why })?;
        let live = Live::new();
        let next_attempt = live.start;
        Ok(Self { url: url.to_string(), shown, cap: Some(cap), live, attempts: 0, next_attempt })
    }

    fn connect(url: &str) -> Result<videoio::VideoCapture, String> {
        // A pipeline's elements may hold URLs ("rtspsrc location=rtsp://… ! …"); a URL never
        // holds " ! ".
        let pipeline = url.contains(" ! ");
        let api = if pipeline { videoio::CAP_GSTREAMER } else { videoio::CAP_FFMPEG };
        let params = Vector::<i32>::from_slice(&[
            videoio::CAP_PROP_OPEN_TIMEOUT_MSEC,
            STREAM_TIMEOUT_MS,
            videoio::CAP_PROP_READ_TIMEOUT_MSEC,
            STREAM_TIMEOUT_MS,
        ]);
        let cap = videoio::VideoCapture::from_file_with_params(url, api, &params).map_err(|e| hide(&e.message, url))?;
        if !cap.is_opened().unwrap_or(false) {
            let backend = if pipeline { "GStreamer" } else { "FFmpeg" };
            return Err(format!("cannot open the stream through OpenCV's {backend} backend (nothing serving there, refused, or no decodable video within {} s)", STREAM_TIMEOUT_MS / 1000));
        }
        Ok(cap)
    }

    /// The next lost-frame report while the stream is down: waits for the next attempt, tries.
    fn reconnect(&mut self) -> Result<Option<Frame>, SourceError> {
        let wait = self.next_attempt.saturating_duration_since(std::time::Instant::now());
        std::thread::sleep(wait);
        match Self::connect(&self.url) {
            Ok(cap) => {
                self.cap = Some(cap);
                self.attempts = 0;
                self.next_frame()
            }
            Err(why) => {
                self.attempts += 1;
                let delay = (RECONNECT_FIRST_S * 2f64.powi(self.attempts as i32 - 1)).min(RECONNECT_MAX_S);
                self.next_attempt = std::time::Instant::now() + std::time::Duration::from_secs_f64(delay);
                Err(self.lost(format!(
                    "stream down: reconnection attempt {} failed ({why}); next in {delay:.2} s",
                    self.attempts
                )))
            }
        }
    }

    fn lost(&mut self, why: String) -> SourceError {
        let k = self.live.index;
        self.live.index += 1;
        SourceError::BadFrame {
            index: k,
            time_secs: self.live.start.elapsed().as_secs_f64(),
            label: String::new(),
            why,
        }
    }
}

/// `message` with `url` (as OpenCV may quote it) replaced by its redacted form.
fn hide(message: &str, url: &str) -> String {
    message.replace(url, &redact_url(url))
}

impl FrameSource for NetworkCamera {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let Some(cap) = self.cap.as_mut() else { return self.reconnect() };
        let read = cap.read(&mut self.live.decoded);
        let ok = matches!(read, Ok(true)) && !self.live.decoded.empty();
        if !ok {
            let why = match read {
                Err(e) => hide(&e.message, &self.url),
                _ => format!("no frame within {} s, or the stream ended", STREAM_TIMEOUT_MS / 1000),
            };
            self.cap = None;
            self.next_attempt = std::time::Instant::now() + std::time::Duration::from_secs_f64(RECONNECT_FIRST_S);
            return Err(self.lost(format!("stream dropped: {why}; reconnecting")));
        }
        self.live.frame().map(Some)
    }
    fn recycle(&mut self, image: GrayImage) {
        self.live.spare.keep(image);
    }
    fn describe(&self) -> String {
        format!("network camera {}", self.shown)
    }
}

/// A live camera (V4L2) by index or device path; times from the wall clock since opening.
pub struct LiveCamera {
    name: String,
    cap: videoio::VideoCapture,
    live: Live,
}

impl LiveCamera {
    pub fn open(spec: &str) -> Result<Self, SourceError> {
        let device = match spec.parse::<i32>() {
            Ok(i) => PathBuf::from(format!("/dev/video{i}")),
            Err(_) => PathBuf::from(spec),
        };
        if !device.exists() {
            return Err(SourceError::CameraOpen(
                spec.to_string(),
                format!("{} does not exist: no such V4L2 device", device.display()),
            ));
        }
        let cap = if let Ok(i) = spec.parse::<i32>() {
            videoio::VideoCapture::new(i, videoio::CAP_V4L2)
        } else {
            videoio::VideoCapture::from_file(spec, videoio::CAP_V4L2)
        }
        .map_err(|e| SourceError::CameraOpen(spec.to_string(), format!("OpenCV: {}", e.message)))?;
        if !cap.is_opened().unwrap_or(false) {
            let why = match std::fs::OpenOptions::new().read(true).write(true).open(&device) {
                Err(e) => format!("{}: {e}", device.display()),
                Ok(_) => format!(
                    "{} opens, but OpenCV's V4L2 backend found no capture stream on it (busy, or not a capture device)",
                    device.display()
                ),
            };
            return Err(SourceError::CameraOpen(spec.to_string(), why));
        }
        Ok(Self { name: spec.to_string(), cap, live: Live::new() })
    }
}

impl FrameSource for LiveCamera {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        if !self.cap.read(&mut self.live.decoded)? || self.live.decoded.empty() {
            return Ok(None);
        }
        self.live.frame().map(Some)
    }
    fn recycle(&mut self, image: GrayImage) {
        self.live.spare.keep(image);
    }
    fn describe(&self) -> String {
        format!("camera {}", self.name)
    }
}

/// Frames from a YUV4MPEG2 stream: what `ffmpeg -f yuv4mpegpipe`, GStreamer's `y4menc` or a
/// simulator writes to vsrun's standard input (`--video -`). Mono, 4:2:0 (every siting),
/// 4:2:2 and 4:4:4 at 8 bits, or 10/12 bits (little-endian, scaled to 8); the luma plane is
/// used. Frame k's time is k / rate from the header (`F30:1`), unless its FRAME header
/// carries `XTIME=<seconds>`: the plant's own clock (a Y4M application parameter).
///
/// A stream that ends between frames ends the run normally; one that ends inside a frame,
/// or a malformed header, is an error that says which frame and why.
pub struct Y4mStream {
    name: String,
    decoder: y4m::Decoder<Box<dyn std::io::Read + Send>>,
    rate: f64,
    depth: usize,
    index: u64,
    spare: FramePool,
    /// Bytes read from the stream so far (the y4m crate reports a frame cut short as a plain
    /// end of input; a count that moved since the last frame tells the two apart).
    read: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

/// A reader that counts what it hands on.
struct Counted {
    inner: Box<dyn std::io::Read + Send>,
    read: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl std::io::Read for Counted {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read.fetch_add(n as u64, std::sync::atomic::Ordering::Relaxed);
        Ok(n)
    }
}

/// The largest frame a stream may declare (its luma and chroma planes), 256 MiB: a
/// 16384×16384 mono frame; beyond it a header is taken as malformed, not allocated.
const Y4M_MAX_FRAME_BYTES: usize = 256 << 20;

impl Y4mStream {
    /// Reads the stream header from `reader` (blocks until the writer sends it). `name`
    /// says where the stream comes from in messages ("standard input").
    pub fn open(reader: Box<dyn std::io::Read + Send>, name: &str) -> Result<Self, SourceError> {
        let bad = |why: String| SourceError::Stream { name: name.to_string(), why };
        let read = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let reader: Box<dyn std::io::Read + Send> = Box::new(Counted { inner: reader, read: read.clone() });
        let decoder = y4m::Decoder::new_with_limits(reader, y4m::Limits { bytes: Y4M_MAX_FRAME_BYTES }).map_err(|e| {
            bad(match e {
                y4m::Error::EOF => "no YUV4MPEG2 header: the stream is empty".to_string(),
                y4m::Error::IoError(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => "no YUV4MPEG2 header: the stream is empty".to_string(),
                y4m::Error::UnknownColorspace => "the YUV4MPEG2 header names a colour space vservo does not read (mono, mono12, 420, 420jpeg, 420paldv, 420mpeg2, 420p10, 420p12, 422, 422p10, 422p12, 444, 444p10, 444p12)".to_string(),
                y4m::Error::OutOfMemory => format!("the YUV4MPEG2 header declares frames larger than {} MiB", Y4M_MAX_FRAME_BYTES >> 20),
                y4m::Error::IoError(e) => format!("cannot read the YUV4MPEG2 header: {e}"),
                _ => "not a YUV4MPEG2 stream (it must start with \"YUV4MPEG2 W<width> H<height> F<rate>\", as ffmpeg -f yuv4mpegpipe writes)".to_string(),
            })
        })?;
        let r = decoder.get_framerate();
        let rate = if r.num > 0 && r.den > 0 { r.num as f64 / r.den as f64 } else { 0.0 };
        if !(rate > 0.0 && rate.is_finite()) {
            return Err(bad(format!("the YUV4MPEG2 header's frame rate F{}:{} is not positive", r.num, r.den)));
        }
        if decoder.get_width() > u32::MAX as usize || decoder.get_height() > u32::MAX as usize {
            return Err(bad("the YUV4MPEG2 header's frame size is too large".into()));
        }
        let depth = decoder.get_bit_depth();
        Ok(Self { name: name.to_string(), decoder, rate, depth, index: 0, spare: FramePool::default(), read })
    }

    /// The header's frame rate, frames per second.
    pub fn fps(&self) -> f64 {
        self.rate
    }
}

/// The value of `XTIME=` among a FRAME header's parameters, when there is one.
fn y4m_frame_time(params: Option<&[u8]>) -> Result<Option<f64>, String> {
    let Some(params) = params else { return Ok(None) };
    for p in params.split(|&b| b == b' ') {
        if let Some(v) = p.strip_prefix(b"XTIME=") {
            let s = std::str::from_utf8(v).map_err(|_| "XTIME is not text".to_string())?;
            let t: f64 = s.parse().map_err(|_| format!("XTIME={s:?} is not a number of seconds"))?;
            if !t.is_finite() {
                return Err(format!("XTIME={s} is not finite"));
            }
            return Ok(Some(t));
        }
    }
    Ok(None)
}

impl FrameSource for Y4mStream {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let k = self.index;
        let (w, h) = (self.decoder.get_width(), self.decoder.get_height());
        let depth = self.depth;
        let name = self.name.clone();
        let before = self.read.load(std::sync::atomic::Ordering::Relaxed);
        let frame = match self.decoder.read_frame() {
            Ok(f) => f,
            // Nothing of a next frame: the end of the stream.
            Err(y4m::Error::EOF) if self.read.load(std::sync::atomic::Ordering::Relaxed) == before => return Ok(None),
            Err(y4m::Error::EOF) => {
                return Err(SourceError::Stream { name, why: format!("frame {k}: the stream ended inside the frame (a {w}×{h} frame or its FRAME header is cut short)") });
            }
            Err(y4m::Error::IoError(e)) => return Err(SourceError::Stream { name, why: format!("frame {k}: {e}") }),
            Err(_) => return Err(SourceError::Stream { name, why: format!("frame {k}: malformed FRAME header (each frame must start with \"FRAME\", optional parameters and a newline)") }),
        };
        let t = match y4m_frame_time(frame.get_raw_params()) {
            Ok(Some(t)) => t,
            Ok(None) => k as f64 / self.rate,
            Err(why) => return Err(SourceError::Stream { name, why: format!("frame {k}: {why}") }),
        };
        let mut img = self.spare.take();
        img.width = w as u32;
        img.height = h as u32;
        img.pixels.clear();
        let y = frame.get_y_plane();
        if depth > 8 {
            // Little-endian samples of `depth` bits: keep the top eight.
            img.pixels
                .extend(y.chunks_exact(2).map(|b| (u16::from_le_bytes([b[0], b[1]]) >> (depth - 8)).min(255) as u8));
        } else {
            img.pixels.extend_from_slice(y);
        }
        self.index += 1;
        Ok(Some(Frame::decoded(k, t, img)))
    }
    fn recycle(&mut self, image: GrayImage) {
        self.spare.keep(image);
    }
    fn describe(&self) -> String {
        format!(
            "YUV4MPEG2 stream on {} ({}×{}, {:.2} fps)",
            self.name,
            self.decoder.get_width(),
            self.decoder.get_height(),
            self.rate
        )
    }
}

/// What the synthetic loop measures.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Features {
    /// Render the target and detect it (the default).
    #[default]
    Images,
    /// The target points projected exactly (the paper's simulation): no rendering, no image
    /// boundary, any frame rate.
    Ideal,
}

/// The renderer looking at the plant: each frame is rendered at the plant's current pose;
/// the commanded velocities move the plant (closing the loop through images).
pub struct Synthetic {
    pub renderer: Renderer,
    pub plant: Plant,
    pub fps: f64,
    /// Plant integration steps per frame (the plant runs finer than the camera).
    pub substeps: u32,
    pub frames: u64,
    /// How the robot carries the target or camera (used when commands come in a robot frame).
    pub mounting: crate::core::robot::Mounting,
    /// Rendered images, or ideal features.
    pub features: Features,
    /// The target points projected with ideal features (s_1..s_4 of the tag, or a board's).
    pub target_points: Vec<nalgebra::Vector3<f64>>,
    index: u64,
    rendered_at: nalgebra::Isometry3<f64>,
    margin_px: u32,
    /// The camera's own image size.
    view: (u32, u32),
    spare: FramePool,
    /// Frame buffers handed back from other threads (the logger).
    returned: (std::sync::mpsc::Sender<GrayImage>, std::sync::mpsc::Receiver<GrayImage>),
}

impl Synthetic {
    pub fn new(renderer: Renderer, plant: Plant, fps: f64, duration_secs: f64) -> Result<Self, SourceError> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(SourceError::BadFps(fps));
        }
        let frames = (duration_secs * fps).round().max(0.0) as u64 + 1;
        let rendered_at = plant.cam_from_target;
        let view = (renderer.camera.width_px, renderer.camera.height_px);
        let target_points = crate::core::target::Target::square(renderer.tag_size_m).points;
        Ok(Self {
            renderer,
            plant,
            fps,
            substeps: 10,
            frames,
            mounting: Default::default(),
            features: Features::Images,
            target_points,
            index: 0,
            rendered_at,
            margin_px: 0,
            view,
            spare: FramePool::default(),
            returned: std::sync::mpsc::channel(),
        })
    }

    /// Where other threads hand frame buffers back (see [`FrameSource::recycle`]).
    pub fn recycler(&self) -> std::sync::mpsc::Sender<GrayImage> {
        self.returned.0.clone()
    }

    /// Renders `margin_px` beyond the camera's bounds on every side (same focal length,
    /// principal point shifted) for detection; frames still show the camera's view.
    pub fn with_margin(mut self, margin_px: u32) -> Self {
        let c = &mut self.renderer.camera;
        c.u0_px += margin_px as f64;
        c.v0_px += margin_px as f64;
        c.width_px = self.view.0 + 2 * margin_px;
        c.height_px = self.view.1 + 2 * margin_px;
        self.margin_px = margin_px;
        self
    }

    /// The command applied until the next frame: the plant moves under it (a zero-order
    /// hold). `robot`: the same command in a robot frame, when one was asked for (the plant
    /// then moves by it, through its own kinematics).
    pub fn feedback(&mut self, command: &Command, robot: Option<&crate::core::robot::RobotTwist>) {
        // Zero-order hold over one frame period.
        let n = self.substeps.max(1);
        let dt = 1.0 / (self.fps * n as f64);
        for _ in 0..n {
            match robot {
                Some(tw) => self.plant.step_robot(tw, &self.mounting, dt),
                None => self.plant.step(&command.v, &command.omega, dt),
            }
        }
    }

    /// The true pose of the target in the camera frame at the last frame.
    pub fn truth(&self) -> nalgebra::Isometry3<f64> {
        self.rendered_at
    }
}

impl FrameSource for Synthetic {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        if self.index >= self.frames {
            return Ok(None);
        }
        let k = self.index;
        self.index += 1;
        self.rendered_at = self.plant.cam_from_target;
        if self.features == Features::Ideal {
            let cam = &self.renderer.camera;
            let pose = self.rendered_at;
            let seen: Option<Vec<nalgebra::Point2<f64>>> = self
                .target_points
                .iter()
                .map(|s| cam.project(&(pose * nalgebra::Point3::from(*s)).coords).map(|p| cam.seen_from_ideal(&p)))
                .collect();
            let ideal = seen.map_or(IdealPoints::Behind, IdealPoints::Seen);
            return Ok(Some(Frame {
                ideal: Some(ideal),
                ..Frame::decoded(k, k as f64 / self.fps, GrayImage::new(0, 0, 0))
            }));
        }
        while let Ok(img) = self.returned.1.try_recv() {
            self.recycle(img);
        }
        let mut img = self.spare.take();
        self.renderer.render_into(&self.rendered_at, &mut img);
        let (image, sensor) = match self.margin_px {
            0 => (img, None),
            m => (img.crop(m, m, self.view.0, self.view.1), Some(Sensor { image: img, margin_px: m })),
        };
        Ok(Some(Frame { sensor, ..Frame::decoded(k, k as f64 / self.fps, image) }))
    }
    fn recycle(&mut self, image: GrayImage) {
        if self.margin_px == 0 {
            self.spare.keep(image);
        }
    }
    fn len_hint(&self) -> Option<u64> {
        Some(self.frames)
    }
    fn describe(&self) -> String {
        format!("synthetic render ({:.1} fps, {} frames)", self.fps, self.frames)
    }
}

/// Writes gray frames to a video file (codec by extension: .mp4 → H.264 (avc1), .avi → MJPG).
pub struct VideoSink {
    writer: videoio::VideoWriter,
}

impl VideoSink {
    pub fn create(path: &Path, fps: f64, width: u32, height: u32) -> Result<Self, SourceError> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        let fourcc = match ext.as_str() {
            "avi" => videoio::VideoWriter::fourcc('M', 'J', 'P', 'G')?,
            _ => videoio::VideoWriter::fourcc('a', 'v', 'c', '1')?,
        };
        let writer = videoio::VideoWriter::new_with_backend(
            path,
            videoio::CAP_FFMPEG,
            fourcc,
            fps,
            Size::new(width as i32, height as i32),
            false,
        )?;
        if !writer.is_opened()? {
            return Err(SourceError::VideoOpen {
                path: path.to_path_buf(),
                why: "the FFmpeg backend cannot write this format".into(),
            });
        }
        Ok(Self { writer })
    }

    pub fn write(&mut self, img: &GrayImage) -> Result<(), SourceError> {
        let m = mat_from_gray(img)?;
        self.writer.write(&m)?;
        Ok(())
    }

    pub fn finish(mut self) -> Result<(), SourceError> {
        self.writer.release()?;
        Ok(())
    }
}
