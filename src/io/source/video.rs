//! A video file through libavformat and libavcodec (the `ffmpeg-next` binding on the system's
//! FFmpeg): frame times from the container, a few undecodable frames skipped as lost ones; for
//! the Rerun viewer, each frame's own encoded sample (H.264 / H.265 in Annex B, AV1) when the
//! stream has no reordered frames, else small MP4s it plays as an asset.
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

use super::{EncodedSample, Frame, FramePool, FrameSource, SourceError, StreamCodec};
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
    /// MP4-family container with a codec the Rerun viewer decodes, reordered frames in the
    /// stream, and at most [`VIDEO_ASSET_MAX_BYTES`]: logged whole as an asset.
    rerun_playable: bool,
    /// A stream the viewer takes sample by sample: its samples, paired with the frames.
    samples: Option<Samples>,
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

/// The largest video logged whole as a Rerun asset (a stream with reordered frames, which the
/// viewer's video stream cannot take): the asset is one blob, held in memory while it is
/// written; beyond this the frames go into the recording as images, a frame at a time.
pub const VIDEO_ASSET_MAX_BYTES: u64 = 4 << 20;

/// The encoded samples of a stream the Rerun viewer decodes as it is: each packet sent to the
/// decoder, in Annex B (H.264, H.265: FFmpeg's `*_mp4toannexb` filter, which puts the
/// parameter sets before each keyframe) or as read (AV1, the sequence header put before each
/// keyframe that lacks it), waits here for the frame it decodes to.
struct Samples {
    codec: StreamCodec,
    annexb: Option<AnnexB>,
    /// AV1's configuration OBUs (the sequence header), from the container.
    av1_config: Vec<u8>,
    /// (pts, sample) in decode order.
    pending: std::collections::VecDeque<(Option<i64>, EncodedSample)>,
    last_pts: Option<i64>,
    /// A packet came with an earlier pts than the one before (reordered frames the container
    /// did not declare): the viewer's stream cannot take them, no further samples are given.
    reordered: bool,
    /// Waiting samples at most (a decoder that gives no frame for many packets).
    max_pending: usize,
}

/// libavcodec's AVCC → Annex B bitstream filter.
struct AnnexB(*mut ff::ffi::AVBSFContext);

// SAFETY: used only by the thread that owns the `VideoFile`, like `Scaler`.
unsafe impl Send for AnnexB {}

impl Drop for AnnexB {
    fn drop(&mut self) {
        // SAFETY: allocated by av_bsf_alloc, freed once.
        unsafe { ff::ffi::av_bsf_free(&mut self.0) }
    }
}

impl AnnexB {
    fn new(name: &str, par: &ff::codec::Parameters, time_base: ff::Rational) -> Result<Self, String> {
        let cname = std::ffi::CString::new(name).expect("no NUL");
        // SAFETY: FFmpeg's documented sequence (get, alloc, copy parameters, init); the
        // context is freed by Drop whatever fails after its allocation.
        unsafe {
            let filter = ff::ffi::av_bsf_get_by_name(cname.as_ptr());
            if filter.is_null() {
                return Err(format!("FFmpeg has no {name} filter"));
            }
            let mut ctx = std::ptr::null_mut();
            if ff::ffi::av_bsf_alloc(filter, &mut ctx) < 0 {
                return Err(format!("{name}: cannot allocate"));
            }
            let me = AnnexB(ctx);
            if ff::ffi::avcodec_parameters_copy((*ctx).par_in, par.as_ptr()) < 0 {
                return Err(format!("{name}: cannot copy the stream's parameters"));
            }
            (*ctx).time_base_in = time_base.into();
            if ff::ffi::av_bsf_init(ctx) < 0 {
                return Err(format!("{name}: cannot start"));
            }
            Ok(me)
        }
    }

    /// The packet in Annex B (one packet in, one out for these filters).
    fn filter(&mut self, packet: &ff::Packet) -> Result<Vec<EncodedSample>, String> {
        use ff::packet::{Mut, Ref};
        let mut input = ff::Packet::empty();
        let mut out = Vec::new();
        // SAFETY: a new reference to the packet's data goes into the filter (which takes it);
        // what comes out is read, then unreferenced by `Packet`'s Drop.
        unsafe {
            if ff::ffi::av_packet_ref(input.as_mut_ptr(), packet.as_ptr()) < 0 {
                return Err("cannot reference the packet".into());
            }
            if ff::ffi::av_bsf_send_packet(self.0, input.as_mut_ptr()) < 0 {
                return Err("the Annex B filter refused a packet".into());
            }
            loop {
                let mut p = ff::Packet::empty();
                if ff::ffi::av_bsf_receive_packet(self.0, p.as_mut_ptr()) < 0 {
                    break;
                }
                out.push(EncodedSample { bytes: p.data().unwrap_or_default().to_vec(), keyframe: p.is_key() });
            }
        }
        Ok(out)
    }
}

/// Whether AV1 OBUs hold a sequence header (OBU type 1). Sizes as leb128 (the low-overhead
/// format: every OBU but a last one has its size).
fn av1_has_sequence_header(mut b: &[u8]) -> bool {
    while let Some(&h) = b.first() {
        let (kind, ext, has_size) = ((h >> 3) & 0xF, h & 4 != 0, h & 2 != 0);
        if kind == 1 {
            return true;
        }
        let mut i = 1 + ext as usize;
        if !has_size {
            return false;
        }
        let (mut size, mut shift) = (0usize, 0);
        loop {
            let Some(&c) = b.get(i) else { return false };
            size |= ((c & 0x7F) as usize) << shift;
            i += 1;
            shift += 7;
            if c & 0x80 == 0 || shift > 56 {
                break;
            }
        }
        b = b.get(i + size..).unwrap_or_default();
    }
    false
}

impl Samples {
    /// The samples of `packet` (read in decode order), kept until their frames come out.
    fn sent(&mut self, packet: &ff::Packet) {
        if self.reordered {
            return;
        }
        let pts = packet.pts();
        if let (Some(p), Some(last)) = (pts, self.last_pts) {
            if p <= last {
                self.reordered = true;
                self.pending.clear();
                return;
            }
        }
        self.last_pts = pts.or(self.last_pts);
        let samples = match &mut self.annexb {
            Some(f) => f.filter(packet).unwrap_or_default(),
            None => {
                let keyframe = packet.is_key();
                let mut bytes = packet.data().unwrap_or_default().to_vec();
                if self.codec == StreamCodec::Av1 && keyframe && !av1_has_sequence_header(&bytes) {
                    bytes.splice(0..0, self.av1_config.iter().copied());
                }
                vec![EncodedSample { bytes, keyframe }]
            }
        };
        for s in samples {
            if self.pending.len() >= self.max_pending {
                self.pending.pop_front();
            }
            self.pending.push_back((pts, s));
        }
    }

    /// The sample of the frame decoded at `pts`: earlier ones (packets that gave no frame)
    /// are passed over.
    fn take(&mut self, pts: Option<i64>) -> Option<EncodedSample> {
        if self.reordered {
            return None;
        }
        if let Some(p) = pts {
            while self.pending.front().is_some_and(|(q, _)| q.is_some_and(|q| q < p)) {
                self.pending.pop_front();
            }
            if self.pending.front().is_some_and(|(q, _)| q.is_some_and(|q| q > p)) {
                return None;
            }
        }
        self.pending.pop_front().map(|(_, s)| s)
    }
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
        use ff::codec::Id;
        let par = st.parameters();
        let codec = par.id();
        // SAFETY: the stream's own parameters, read while the input is open.
        let (reorders, extradata) = unsafe {
            let p = &*par.as_ptr();
            let extra = if p.extradata.is_null() || p.extradata_size <= 0 {
                Vec::new()
            } else {
                std::slice::from_raw_parts(p.extradata, p.extradata_size as usize).to_vec()
            };
            (p.video_delay > 0, extra)
        };
        // Rerun's video stream takes H.264, H.265 and AV1 samples in decode order, each at its
        // presentation time: a stream whose frames are reordered (B-frames) it cannot take.
        let stream_codec = match codec {
            Id::H264 => Some(StreamCodec::H264),
            Id::HEVC => Some(StreamCodec::H265),
            Id::AV1 => Some(StreamCodec::Av1),
            _ => None,
        }
        .filter(|_| !reorders);
        let samples = match stream_codec {
            Some(c) => {
                let filter = match c {
                    StreamCodec::H264 => Some("h264_mp4toannexb"),
                    StreamCodec::H265 => Some("hevc_mp4toannexb"),
                    StreamCodec::Av1 => None,
                };
                match filter.map(|f| AnnexB::new(f, &par, st.time_base())).transpose() {
                    Ok(annexb) => Some(Samples {
                        codec: c,
                        annexb,
                        av1_config: extradata.get(4..).unwrap_or_default().to_vec(),
                        pending: Default::default(),
                        last_pts: None,
                        reordered: false,
                        max_pending: 4 * cores + 16,
                    }),
                    // No filter: the frames go to the viewer as images.
                    Err(_) => None,
                }
            }
            None => None,
        };
        // Rerun's video asset plays H.264, H.265 and AV1 in an MP4-family container; a video
        // the stream cannot carry goes whole, when small.
        let small = std::fs::metadata(path).is_ok_and(|m| m.len() <= VIDEO_ASSET_MAX_BYTES);
        let rerun_playable = samples.is_none()
            && small
            && ["mp4", "m4v", "mov"].contains(&ext.as_str())
            && matches!(codec, Id::H264 | Id::HEVC | Id::AV1);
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
            samples,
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
                        if let Some(s) = &mut self.samples {
                            s.sent(&packet);
                        }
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
        let sample = self.samples.as_mut().and_then(|s| s.take(ts));
        Ok(Some(Frame { sample, ..Frame::decoded(k, t, img) }))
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
    fn video_stream(&self) -> Option<(StreamCodec, &Path)> {
        self.samples.as_ref().map(|s| (s.codec, self.path.as_path()))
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
