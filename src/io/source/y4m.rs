//! A YUV4MPEG2 stream (vsrun's standard input, `--video -`): the plant's frames over a pipe.

use super::{Frame, FramePool, FrameSource, SourceError};
use crate::vision::image::GrayImage;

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

/// Widens the pipe on standard input, when it is one, to the most the system allows
/// (`/proc/sys/fs/pipe-max-size`, 1 MiB by default; at most 4 MiB): with Linux's 64 KiB a
/// 512² frame (256 KiB) goes through in four pieces, the writer blocked and woken, and the
/// reader woken, for each — a handful of thread wake-ups a frame, each a scheduling delay on a
/// busy machine; a frame that fits goes in one write and is read in one go.
pub fn widen_stdin_pipe() {
    #[cfg(target_os = "linux")]
    {
        let max = std::fs::read_to_string("/proc/sys/fs/pipe-max-size")
            .ok()
            .and_then(|s| s.trim().parse::<i32>().ok())
            .unwrap_or(1 << 20)
            .min(4 << 20);
        // SAFETY: fstat and fcntl on standard input's descriptor, which outlives the call;
        // a failure leaves the pipe as it was.
        unsafe {
            let mut st: libc::stat = std::mem::zeroed();
            if libc::fstat(0, &mut st) == 0 && st.st_mode & libc::S_IFMT == libc::S_IFIFO {
                libc::fcntl(0, libc::F_SETPIPE_SZ, max);
            }
        }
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
