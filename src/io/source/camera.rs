//! Live cameras: a V4L2 device and a network stream (URL or GStreamer pipeline) through
//! OpenCV's videoio, stamped by the wall clock; the network camera's reconnection with
//! backoff and its URL redaction (credentials never appear in what vservo says).

use std::path::PathBuf;

use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use opencv::videoio;

use super::{Frame, FramePool, FrameSource, SourceError};
use crate::io::image::gray_into;
use crate::vision::image::GrayImage;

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

    /// A lost frame while the camera is down, with why.
    fn lost(&mut self, why: String) -> SourceError {
        let k = self.index;
        self.index += 1;
        SourceError::BadFrame { index: k, time_secs: self.start.elapsed().as_secs_f64(), label: String::new(), why }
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
/// (Hand-written rather than on the url crate: it also hides credentials in URLs inside
/// GStreamer pipelines, which are not URLs, and in strings the url crate refuses to parse.)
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

/// How long a live camera may stay silent (opening, or between frames) before it is taken to
/// have dropped and is reopened, unless told otherwise (vsrun's `--stall-timeout`).
pub const STALL_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(3);
/// Reconnection backoff: first retry after this, doubling up to `RECONNECT_MAX_S`.
const RECONNECT_FIRST_S: f64 = 0.25;
const RECONNECT_MAX_S: f64 = 2.0;

/// Reopening a live camera that dropped: attempts with backoff (0.25 s, doubling to 2 s).
struct Backoff {
    /// Failed attempts in a row, and when the next is due.
    attempts: u32,
    next_attempt: std::time::Instant,
}

impl Backoff {
    fn new() -> Self {
        Self { attempts: 0, next_attempt: std::time::Instant::now() }
    }
    /// The camera just dropped: the first attempt after the first delay.
    fn dropped(&mut self) {
        self.attempts = 0;
        self.next_attempt = std::time::Instant::now() + std::time::Duration::from_secs_f64(RECONNECT_FIRST_S);
    }
    fn wait(&self) {
        std::thread::sleep(self.next_attempt.saturating_duration_since(std::time::Instant::now()));
    }
    /// An attempt failed: the delay to the next.
    fn failed(&mut self) -> f64 {
        self.attempts += 1;
        let delay = (RECONNECT_FIRST_S * 2f64.powi(self.attempts as i32 - 1)).min(RECONNECT_MAX_S);
        self.next_attempt = std::time::Instant::now() + std::time::Duration::from_secs_f64(delay);
        delay
    }
}

/// A live capture that is reopened when it drops (a failed read, or nothing within the stall
/// timeout): while it is down each attempt is a lost frame with the reason, with backoff.
struct Reopened {
    cap: Option<videoio::VideoCapture>,
    backoff: Backoff,
    /// What it is, in the lost frames' reasons ("stream", "camera").
    noun: &'static str,
}

impl Reopened {
    fn new(cap: videoio::VideoCapture, noun: &'static str) -> Self {
        Self { cap: Some(cap), backoff: Backoff::new(), noun }
    }

    /// The next frame into `live`; `open` reopens the capture, `why` says why a read gave
    /// nothing (the read's error, if it had one).
    fn next_frame(
        &mut self,
        live: &mut Live,
        open: impl FnOnce() -> Result<videoio::VideoCapture, String>,
        why: impl FnOnce(Option<opencv::Error>) -> String,
    ) -> Result<Option<Frame>, SourceError> {
        let cap = match &mut self.cap {
            Some(cap) => cap,
            None => {
                self.backoff.wait();
                match open() {
                    Ok(cap) => {
                        self.backoff.attempts = 0;
                        self.cap.insert(cap)
                    }
                    Err(e) => {
                        let delay = self.backoff.failed();
                        return Err(live.lost(format!(
                            "{} down: reopening attempt {} failed ({e}); next in {delay:.2} s",
                            self.noun, self.backoff.attempts
                        )));
                    }
                }
            }
        };
        let read = cap.read(&mut live.decoded);
        if !matches!(read, Ok(true)) || live.decoded.empty() {
            let why = why(read.err());
            self.cap = None;
            self.backoff.dropped();
            return Err(live.lost(format!("{} dropped: {why}; reopening", self.noun)));
        }
        live.frame().map(Some)
    }
}

/// A network camera through OpenCV's FFmpeg backend (rtsp://, http(s):// MJPEG, udp://,
/// tcp://, …) or a GStreamer pipeline through OpenCV's GStreamer backend (where Debian's
/// OpenCV has it); times from the wall clock since opening. A stream that drops (a read
/// error, or no frame for the stall timeout, 3 s unless told) is reopened with backoff (0.25 s,
/// doubling to 2 s); while it is down each attempt is reported as a lost frame with the reason,
/// and the run goes on. The URL's credentials never appear in what it reports ([`redact_url`]).
pub struct NetworkCamera {
    url: String,
    shown: String,
    capture: Reopened,
    live: Live,
    timeout_ms: i32,
}

impl NetworkCamera {
    pub fn open(url: &str) -> Result<Self, SourceError> {
        Self::open_with(url, STALL_TIMEOUT)
    }

    /// Opens `url`; a stream silent for `stall_timeout` (opening, or between frames) is
    /// taken to have dropped and reopened.
    pub fn open_with(url: &str, stall_timeout: std::time::Duration) -> Result<Self, SourceError> {
        let shown = redact_url(url);
        if shown != url {
            // FFmpeg's own messages quote the URL whole ("Connection to rtsp://user:secret@…
            // failed"): with credentials in it, FFmpeg is kept quiet (OpenCV reads these when
            // it first loads FFmpeg, which a run with a network camera has not done yet);
            // vservo's own messages say what failed, with the URL redacted.
            std::env::set_var("OPENCV_FFMPEG_DEBUG", "1");
            std::env::set_var("OPENCV_FFMPEG_LOGLEVEL", "-8");
        }
        let timeout_ms = stall_timeout.as_millis().clamp(100, i32::MAX as u128) as i32;
        let cap = Self::connect(url, timeout_ms).map_err(|why| SourceError::Stream { name: shown.clone(), why })?;
        Ok(Self { url: url.to_string(), shown, capture: Reopened::new(cap, "stream"), live: Live::new(), timeout_ms })
    }

    fn connect(url: &str, timeout_ms: i32) -> Result<videoio::VideoCapture, String> {
        // A pipeline's elements may hold URLs ("rtspsrc location=rtsp://… ! …"); a URL never
        // holds " ! ".
        let pipeline = url.contains(" ! ");
        let api = if pipeline { videoio::CAP_GSTREAMER } else { videoio::CAP_FFMPEG };
        let params = Vector::<i32>::from_slice(&[
            videoio::CAP_PROP_OPEN_TIMEOUT_MSEC,
            timeout_ms,
            videoio::CAP_PROP_READ_TIMEOUT_MSEC,
            timeout_ms,
        ]);
        let cap = videoio::VideoCapture::from_file_with_params(url, api, &params).map_err(|e| hide(&e.message, url))?;
        if !cap.is_opened().unwrap_or(false) {
            let backend = if pipeline { "GStreamer" } else { "FFmpeg" };
            return Err(format!("cannot open the stream through OpenCV's {backend} backend (nothing serving there, refused, or no decodable video within {:.1} s)", timeout_ms as f64 / 1000.0));
        }
        Ok(cap)
    }
}

/// `message` with `url` (as OpenCV may quote it) replaced by its redacted form.
fn hide(message: &str, url: &str) -> String {
    message.replace(url, &redact_url(url))
}

impl FrameSource for NetworkCamera {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let (url, timeout_ms) = (&self.url, self.timeout_ms);
        self.capture.next_frame(
            &mut self.live,
            || Self::connect(url, timeout_ms),
            |e| match e {
                Some(e) => hide(&e.message, url),
                None => format!("no frame within {:.1} s, or the stream ended", timeout_ms as f64 / 1000.0),
            },
        )
    }
    fn recycle(&mut self, image: GrayImage) {
        self.live.spare.keep(image);
    }
    fn describe(&self) -> String {
        format!("network camera {}", self.shown)
    }
    fn is_live(&self) -> bool {
        true
    }
}

/// A live camera (V4L2) by index or device path; times from the wall clock since opening. A
/// camera that fails a read (unplugged, a driver reset) is reopened with backoff as a network
/// camera is, each attempt a lost frame with the reason; the run goes on.
pub struct LiveCamera {
    name: String,
    capture: Reopened,
    live: Live,
    timeout_ms: i32,
}

impl LiveCamera {
    pub fn open(spec: &str) -> Result<Self, SourceError> {
        Self::open_with(spec, STALL_TIMEOUT)
    }

    /// Opens the device; a read that gives nothing within `stall_timeout` (where the backend
    /// takes a read timeout) or fails drops it, and it is reopened.
    pub fn open_with(spec: &str, stall_timeout: std::time::Duration) -> Result<Self, SourceError> {
        let timeout_ms = stall_timeout.as_millis().clamp(100, i32::MAX as u128) as i32;
        let cap = Self::capture(spec, timeout_ms).map_err(|why| SourceError::CameraOpen(spec.to_string(), why))?;
        Ok(Self { name: spec.to_string(), capture: Reopened::new(cap, "camera"), live: Live::new(), timeout_ms })
    }

    fn capture(spec: &str, timeout_ms: i32) -> Result<videoio::VideoCapture, String> {
        let device = match spec.parse::<i32>() {
            Ok(i) => PathBuf::from(format!("/dev/video{i}")),
            Err(_) => PathBuf::from(spec),
        };
        if !device.exists() {
            return Err(format!("{} does not exist: no such V4L2 device", device.display()));
        }
        let mut cap = if let Ok(i) = spec.parse::<i32>() {
            videoio::VideoCapture::new(i, videoio::CAP_V4L2)
        } else {
            videoio::VideoCapture::from_file(spec, videoio::CAP_V4L2)
        }
        .map_err(|e| format!("OpenCV: {}", e.message))?;
        if !cap.is_opened().unwrap_or(false) {
            return Err(match std::fs::OpenOptions::new().read(true).write(true).open(&device) {
                Err(e) => format!("{}: {e}", device.display()),
                Ok(_) => format!(
                    "{} opens, but OpenCV's V4L2 backend found no capture stream on it (busy, or not a capture device)",
                    device.display()
                ),
            });
        }
        // Where the backend takes a read timeout; where not, its own (V4L2's select) holds.
        let _ = cap.set(videoio::CAP_PROP_READ_TIMEOUT_MSEC, timeout_ms as f64);
        Ok(cap)
    }
}

impl FrameSource for LiveCamera {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let (name, timeout_ms) = (&self.name, self.timeout_ms);
        self.capture.next_frame(
            &mut self.live,
            || Self::capture(name, timeout_ms),
            |e| e.map_or_else(|| "the device gave no frame".to_string(), |e| e.message),
        )
    }
    fn recycle(&mut self, image: GrayImage) {
        self.live.spare.keep(image);
    }
    fn describe(&self) -> String {
        format!("camera {}", self.name)
    }
    fn is_live(&self) -> bool {
        true
    }
}
