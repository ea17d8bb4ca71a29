//! A video file through OpenCV's FFmpeg backend: frame times from the container, a few
//! undecodable frames skipped as lost ones, MP4s the Rerun viewer plays logged as an asset.

use std::path::{Path, PathBuf};

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio;

use super::{Frame, FramePool, FrameSource, SourceError};
use crate::io::image::gray_into;
use crate::vision::image::GrayImage;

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
