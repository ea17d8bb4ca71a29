//! Writing gray frames to a video file (vsbench's renders, `--save` of rendered runs).

use std::path::Path;

use opencv::core::Size;
use opencv::prelude::*;
use opencv::videoio;

use crate::io::image::mat_from_gray;
use crate::io::source::SourceError;
use crate::vision::image::GrayImage;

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
