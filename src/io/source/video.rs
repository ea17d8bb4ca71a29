//! A video file through libavformat and libavcodec (the `ffmpeg-next` binding on the system's
//! FFmpeg): frame times from the container, a few undecodable frames skipped as lost ones, MP4s
//! the Rerun viewer plays logged as an asset.
//!
//! The gray image is the decoder's own luma plane (Y of Y'CbCr), read straight from the decoded
//! frame: no conversion to colour and back (OpenCV's FFmpeg backend always converts to BGR, and
//! BGR → gray costs as much again — together about as much as decoding at 1080p). Limited-range
//! ("TV", 16–235) luma is stretched to 0–255 as that round trip does, so the gray is the same
//! within its rounding (tests/video_gray.rs measures it against the OpenCV path). Frames in
//! formats with no 8-bit luma plane (RGB, palette, more than 8 bits) go through libswscale to
//! 8-bit gray.

use std::path::{Path, PathBuf};

use ff::format::Pixel;
use ffmpeg_next as ff;

use super::{Frame, FramePool, FrameSource, SourceError};
use crate::vision::image::GrayImage;

/// A video file decoded by libavcodec; times from the container.
pub struct VideoFile {
    path: PathBuf,
    input: ff::format::context::Input,
    decoder: ff::decoder::Video,
    stream: usize,
    /// Seconds per tick of the stream's clock, and its first tick.
    time_base: f64,
    start: i64,
    index: u64,
    fps: f64,
    frames: Option<u64>,
    last_time: f64,
    /// MP4-family container with a codec the Rerun viewer decodes.
    rerun_playable: bool,
    /// The decoder's output, reused.
    decoded: ff::frame::Video,
    /// Formats with no 8-bit luma plane: to gray through libswscale (made on first need).
    scaler: Option<Scaler>,
    spare: FramePool,
    /// Reads in a row that gave no frame.
    failures: u32,
    /// All packets read and the decoder told so (it then drains its last frames).
    eof_sent: bool,
}

/// Decode errors in a row after which a video is taken to end early.
const MAX_VIDEO_FAILURES: u32 = 8;

/// libswscale's context to 8-bit gray for one input format and size.
struct Scaler {
    from: (Pixel, u32, u32),
    ctx: ff::software::scaling::Context,
    out: ff::frame::Video,
}

// SAFETY: the context is only ever used by the thread that owns the `VideoFile` (the source is
// moved to its decoder thread whole); libswscale keeps no thread-local state.
unsafe impl Send for Scaler {}

/// Formats whose first plane is 8-bit luma, and whether it is full range by the format itself
/// (the JPEG variants and plain gray; the others are limited range unless the frame says not).
fn luma_plane(format: Pixel) -> Option<bool> {
    use Pixel as P;
    match format {
        P::YUVJ420P | P::YUVJ422P | P::YUVJ444P | P::YUVJ440P | P::YUVJ411P | P::GRAY8 => Some(true),
        P::YUV420P
        | P::YUV422P
        | P::YUV444P
        | P::YUV440P
        | P::YUV411P
        | P::YUV410P
        | P::YUVA420P
        | P::YUVA422P
        | P::YUVA444P
        | P::NV12
        | P::NV21
        | P::NV16
        | P::NV24
        | P::NV42 => Some(false),
        _ => None,
    }
}

/// Limited-range luma (16 = black, 235 = white) stretched to 0–255: round((y − 16) · 255 / 219),
/// clamped. In 16-bit lanes (the compiler vectorises the constant division), exact.
#[inline]
fn stretch(y: u8) -> u8 {
    let v = y.saturating_sub(16) as u16;
    ((v * 255 + 109) / 219).min(255) as u8
}

/// Copies (full range) or stretches (limited range) a plane of `width × height` bytes at
/// `stride` into `out`.
fn plane_into(data: &[u8], stride: usize, width: u32, height: u32, full_range: bool, out: &mut GrayImage) {
    let (w, h) = (width as usize, height as usize);
    out.width = width;
    out.height = height;
    out.pixels.resize(w * h, 0);
    for (r, dst) in out.pixels.chunks_exact_mut(w.max(1)).take(h).enumerate() {
        let src = &data[r * stride..r * stride + w];
        if full_range {
            dst.copy_from_slice(src);
        } else {
            for (o, &y) in dst.iter_mut().zip(src) {
                *o = stretch(y);
            }
        }
    }
}

fn open_error(path: &Path, why: impl std::fmt::Display) -> SourceError {
    SourceError::VideoOpen { path: path.to_path_buf(), why: why.to_string() }
}

fn rate(r: ff::Rational) -> f64 {
    if r.numerator() > 0 && r.denominator() > 0 {
        r.numerator() as f64 / r.denominator() as f64
    } else {
        0.0
    }
}

impl VideoFile {
    pub fn open(path: &Path) -> Result<Self, SourceError> {
        if !path.exists() {
            return Err(SourceError::Missing(path.to_path_buf()));
        }
        static INIT: std::sync::Once = std::sync::Once::new();
        INIT.call_once(|| {
            let _ = ff::init();
            // Damaged frames are reported as lost frames, not as the library's own lines.
            ff::util::log::set_level(ff::util::log::Level::Quiet);
        });
        let input = ff::format::input(&path).map_err(|e| open_error(path, e))?;
        let st = input.streams().best(ff::media::Type::Video).ok_or_else(|| open_error(path, "no video stream"))?;
        let stream = st.index();
        let mut ctx = ff::codec::context::Context::from_parameters(st.parameters()).map_err(|e| open_error(path, e))?;
        // Frame threads on every core, as OpenCV's backend asks for.
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        ctx.set_threading(ff::threading::Config {
            kind: ff::threading::Type::Frame,
            count: cores,
            ..Default::default()
        });
        let decoder =
            ctx.decoder().video().map_err(|e| open_error(path, format!("no decodable video stream ({e})")))?;
        let time_base = rate(st.time_base());
        let start = if st.start_time() == ff::ffi::AV_NOPTS_VALUE { 0 } else { st.start_time() };
        // The rate and the frame count as OpenCV's backend gives them (CAP_PROP_FPS,
        // CAP_PROP_FRAME_COUNT): the average rate, else the guessed one; the stream's count,
        // else duration × rate.
        let fps = Some(rate(st.avg_frame_rate())).filter(|f| *f > 0.0).unwrap_or_else(|| rate(st.rate()));
        let frames = if st.frames() > 0 {
            Some(st.frames() as u64)
        } else {
            let mut secs = input.duration() as f64 / ff::ffi::AV_TIME_BASE as f64;
            if !(secs > 0.0) && st.duration() > 0 {
                secs = st.duration() as f64 * time_base;
            }
            let n = (secs * fps + 0.5).floor();
            (n > 0.0 && n.is_finite()).then_some(n as u64)
        };
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        // Rerun's video asset plays H.264, H.265 and AV1 in an MP4-family container.
        use ff::codec::Id;
        let codec = st.parameters().id();
        let rerun_playable =
            ["mp4", "m4v", "mov"].contains(&ext.as_str()) && matches!(codec, Id::H264 | Id::HEVC | Id::AV1);
        Ok(Self {
            path: path.to_path_buf(),
            input,
            decoder,
            stream,
            time_base,
            start,
            index: 0,
            fps,
            frames,
            last_time: f64::NEG_INFINITY,
            rerun_playable,
            decoded: ff::frame::Video::empty(),
            scaler: None,
            spare: FramePool::default(),
            failures: 0,
            eof_sent: false,
        })
    }

    fn nominal_time(&self, index: u64) -> f64 {
        index as f64 / if self.fps > 0.0 { self.fps } else { 30.0 }
    }

    /// The container's nominal frame rate (0 if unknown).
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// The next decoded frame in `self.decoded`: Ok(true), Ok(false) at the end, or a decode
    /// error (one frame lost).
    fn decode_next(&mut self) -> Result<bool, String> {
        loop {
            match self.decoder.receive_frame(&mut self.decoded) {
                Ok(()) => return Ok(true),
                Err(ff::Error::Eof) => return Ok(false),
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => {}
                Err(e) => return Err(e.to_string()),
            }
            if self.eof_sent {
                return Ok(false);
            }
            // The decoder wants input: the next packet of the video stream.
            loop {
                let mut packet = ff::Packet::empty();
                match packet.read(&mut self.input) {
                    Ok(()) if packet.stream() == self.stream => {
                        if let Err(e) = self.decoder.send_packet(&packet) {
                            return Err(e.to_string());
                        }
                        break;
                    }
                    Ok(()) => continue,
                    Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => continue,
                    // The end of the file (or a container that cannot be read further: what
                    // is decoded so far is drained, then the video ends).
                    Err(_) => {
                        self.eof_sent = true;
                        let _ = self.decoder.send_eof();
                        break;
                    }
                }
            }
        }
    }

    /// The decoded frame's gray image.
    fn gray_into(&mut self, out: &mut GrayImage) -> Result<(), String> {
        let f = &self.decoded;
        let (w, h, format) = (f.width(), f.height(), f.format());
        if let Some(full) = luma_plane(format) {
            let full = full || f.color_range() == ff::util::color::Range::JPEG;
            plane_into(f.data(0), f.stride(0), w, h, full, out);
            return Ok(());
        }
        if self.scaler.as_ref().is_none_or(|s| s.from != (format, w, h)) {
            let ctx = ff::software::scaling::Context::get(
                format,
                w,
                h,
                Pixel::GRAY8,
                w,
                h,
                ff::software::scaling::Flags::POINT | ff::software::scaling::Flags::ACCURATE_RND,
            )
            .map_err(|e| format!("no conversion from {format:?} to gray: {e}"))?;
            self.scaler = Some(Scaler { from: (format, w, h), ctx, out: ff::frame::Video::empty() });
        }
        let s = self.scaler.as_mut().expect("made above");
        s.ctx.run(&self.decoded, &mut s.out).map_err(|e| format!("conversion to gray: {e}"))?;
        plane_into(s.out.data(0), s.out.stride(0), w, h, true, out);
        Ok(())
    }
}

impl FrameSource for VideoFile {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let decoded = self.decode_next().and_then(|more| {
            if !more {
                return Ok(None);
            }
            let mut img = self.spare.take();
            match self.gray_into(&mut img) {
                Ok(()) => Ok(Some(img)),
                Err(why) => {
                    self.spare.keep(img);
                    Err(why)
                }
            }
        });
        let img = match decoded {
            Ok(Some(img)) => img,
            Ok(None) => return Ok(None),
            Err(why) => {
                // A frame that did not decode: skipped as a lost frame, a few times in a row
                // at most (then the file is taken to end here).
                if self.failures >= MAX_VIDEO_FAILURES {
                    return Ok(None);
                }
                self.failures += 1;
                let k = self.index;
                self.index += 1;
                let t = self.nominal_time(k).max(self.last_time + 1e-6);
                self.last_time = t;
                return Err(SourceError::BadFrame { index: k, time_secs: t, label: String::new(), why });
            }
        };
        self.failures = 0;
        // The frame's presentation time from the stream's start (what OpenCV's backend gives
        // as CAP_PROP_POS_MSEC: the frame's pts, else its packet's dts).
        let ts = self.decoded.pts().or_else(|| self.decoded.timestamp());
        let mut t = ts.map_or(f64::NAN, |ts| (ts - self.start) as f64 * self.time_base);
        if !(t.is_finite() && t >= 0.0) || t <= self.last_time {
            // Containers without usable timestamps: fall back to the nominal rate.
            t = self.nominal_time(self.index);
            if t <= self.last_time {
                t = self.last_time + 1e-6;
            }
        }
        self.last_time = t;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limited_range_luma_is_stretched_with_exact_rounding() {
        for y in 0..=255u8 {
            let want = ((y.max(16) as f64 - 16.0) * 255.0 / 219.0).round().min(255.0) as u8;
            assert_eq!(stretch(y), want, "y = {y}");
        }
        assert_eq!((stretch(16), stretch(235), stretch(255)), (0, 255, 255));
    }
}
