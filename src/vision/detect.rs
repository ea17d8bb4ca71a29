//! AprilTag detection through libapriltag (with `bitmap`, the only modules that touch it): the
//! detector, its settings, whole frames or windows of them, and the chosen tag's four
//! border-square corners **in the order of the target points s_1..s_4** (see `target`), refined
//! by the edge fits and chosen by [`crate::vision::tag::choose`].
//!
//! Corner convention: the C library reports corners with pixel centres at half-integers
//! (pixel (c, r) spans [c, c+1]); vservo puts pixel centres at integers, so 0.5 px is
//! subtracted here (measured: without it every corner is biased by +0.5 px on both axes).

use std::ptr::NonNull;

use apriltag::{Detector, DetectorBuilder, Family};
use apriltag_sys as sys;
use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use crate::core::target::{TagFamily, UnknownFamily};
use crate::vision::bitmap::{quad_cells, tag_bitmap, QuadCells};
use crate::vision::image::GrayImage;
use crate::vision::tag::{choose, CornerSource, Detection, TagCorners};

/// The library's family for a [`TagFamily`].
fn library(family: TagFamily) -> Family {
    match family {
        TagFamily::Tag16h5 => Family::tag_16h5(),
        TagFamily::Tag25h9 => Family::tag_25h9(),
        TagFamily::Tag36h11 => Family::tag_36h11(),
        TagFamily::TagCircle21h7 => Family::tag_circle_21h7(),
        TagFamily::TagCircle49h12 => Family::tag_circle_49h12(),
        TagFamily::TagCustom48h12 => Family::tag_custom_48h12(),
        TagFamily::TagStandard41h12 => Family::tag_standard_41h12(),
        TagFamily::TagStandard52h13 => Family::tag_standard_52h13(),
    }
}

/// Bytes of the table libapriltag builds to decode `family` correcting up to `bits` bits
/// (its `quick_decode_init`: per code 1 + n + n(n−1) + n(n−1)(n−2) entries up to `bits`
/// terms, n the code's bits, three slots an entry, 16 bytes a slot), and whether its slot
/// count fits the library's `int`. The library exits the process when the allocation fails.
pub fn decode_table(family: TagFamily, bits: u32) -> (u64, bool) {
    let (codes, n) = (family.count() as u64, family.bits() as u64);
    let terms = [1, n, n * (n - 1), n * (n - 1) * (n - 2)];
    let per_code: u64 = terms.iter().take(bits as usize + 1).sum();
    let slots = 3 * codes * per_code;
    (16 * slots, slots <= i32::MAX as u64)
}

/// The largest decode table a detector may ask libapriltag for (bytes).
const MAX_DECODE_TABLE_BYTES: u64 = 8 << 30;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DetectError {
    /// A board that cannot be drawn as one bitmap (not a grid of equal tags).
    #[error("{0}")]
    Board(String),
    #[error(transparent)]
    UnknownFamily(#[from] UnknownFamily),
    #[error("tag id {id} is out of range for {family} (0..{count})")]
    IdOutOfRange { family: TagFamily, id: u32, count: u32 },
    #[error("max Hamming distance {0} is too large (at most 3 supported by the library's tables)")]
    MaxHammingTooLarge(u32),
    #[error(
        "{family} with max Hamming distance {bits} needs a decode table of {mib} MiB (at most {} MiB): correct fewer bits",
        MAX_DECODE_TABLE_BYTES >> 20
    )]
    DecodeTableTooLarge { family: TagFamily, bits: u32, mib: u64 },
    #[error("decimation must be ≥ 1, got {0}")]
    BadDecimation(f32),
    #[error("the AprilTag library could not create a detector: {0}")]
    Library(String),
    #[error("image of {width}×{height} is empty")]
    EmptyImage { width: u32, height: u32 },
}

impl From<crate::vision::bitmap::BitmapError> for DetectError {
    fn from(e: crate::vision::bitmap::BitmapError) -> Self {
        use crate::vision::bitmap::BitmapError;
        match e {
            BitmapError::Board(why) => DetectError::Board(why),
            BitmapError::IdOutOfRange { family, id, count } => DetectError::IdOutOfRange { family, id, count },
            BitmapError::Library(why) => DetectError::Library(why),
        }
    }
}

/// Detector settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DetectorConfig {
    pub family: TagFamily,
    /// The tag whose corners are the target points.
    pub tag_id: u32,
    /// quad_decimate: 1 = full resolution (most accurate corners).
    pub decimation: f32,
    /// quad_sigma: Gaussian blur before quad fitting (0 = none; ~0.8 for noisy images).
    pub blur_sigma: f32,
    pub refine_edges: bool,
    pub threads: u8,
    /// Reject detections with more corrected bits than this.
    pub max_hamming: u32,
    /// Reject detections with a lower decision margin.
    pub min_decision_margin: f32,
    /// Refine the four outer corners by line fits to the border edges ([`crate::vision::corners`]);
    /// a tag whose edges do not refine cleanly keeps the library's corners.
    pub subpixel_edges: bool,
    /// The camera, when its lens distorts: edges are fitted as straight lines in its ideal
    /// pinhole pixels ([`crate::vision::corners::refine_quad_through`]).
    pub camera: Option<crate::core::camera::Intrinsics>,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            family: TagFamily::Tag36h11,
            tag_id: 0,
            decimation: 1.0,
            blur_sigma: 0.0,
            refine_edges: true,
            threads: 1,
            max_hamming: 1,
            min_decision_margin: 20.0,
            subpixel_edges: true,
            camera: None,
        }
    }
}

/// The C detector, owned. (The crate's `Detector::detect` takes only whole images; vservo
/// hands it windows of a frame, so it calls `apriltag_detector_detect` itself.)
struct RawDetector(NonNull<sys::apriltag_detector_t>);

impl Drop for RawDetector {
    fn drop(&mut self) {
        // SAFETY: the pointer came from `Detector::into_raw` and is released once.
        drop(unsafe { Detector::from_raw(self.0.as_ptr()) });
    }
}

/// A rectangle of an image in pixels: columns `x0..x0 + width`, rows `y0..y0 + height`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Region {
    pub x0: u32,
    pub y0: u32,
    pub width: u32,
    pub height: u32,
}

impl Region {
    pub fn full(img: &GrayImage) -> Self {
        Self { x0: 0, y0: 0, width: img.width, height: img.height }
    }
    pub fn area(&self) -> u64 {
        self.width as u64 * self.height as u64
    }
}

/// A configured detector. Not `Send` (the C detector is not).
pub struct TagDetector {
    raw: RawDetector,
    pub config: DetectorConfig,
    /// The detector's input: one copy of the searched pixels, reused from call to call
    /// (the C detector may blur its input in place, so it never sees the frame itself).
    buf: Vec<u8>,
    decimation: f32,
    /// The library's worker threads as set now (`config.threads`, or what [`Self::set_threads`] asked).
    threads: u8,
    /// Per tag id, its quad's polarity and clean cells ([`quad_cells`]), looked up once.
    inner_dark: std::collections::HashMap<u32, Option<QuadCells>>,
}

impl std::fmt::Debug for TagDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TagDetector").field("config", &self.config).finish()
    }
}

impl TagDetector {
    pub fn new(config: DetectorConfig) -> Result<Self, DetectError> {
        if config.tag_id >= config.family.count() {
            return Err(DetectError::IdOutOfRange {
                family: config.family,
                id: config.tag_id,
                count: config.family.count(),
            });
        }
        if config.max_hamming > 3 {
            return Err(DetectError::MaxHammingTooLarge(config.max_hamming));
        }
        if !(config.decimation >= 1.0) {
            return Err(DetectError::BadDecimation(config.decimation));
        }
        let bits = config.max_hamming.max(1);
        let (bytes, fits) = decode_table(config.family, bits);
        if !fits || bytes > MAX_DECODE_TABLE_BYTES {
            return Err(DetectError::DecodeTableTooLarge { family: config.family, bits, mib: bytes >> 20 });
        }
        let mut inner = DetectorBuilder::new()
            .add_family_bits(library(config.family), bits as usize)
            .build()
            .map_err(|e| DetectError::Library(format!("{e:?}")))?;
        inner.set_decimation(config.decimation);
        inner.set_sigma(config.blur_sigma);
        inner.set_refine_edges(config.refine_edges);
        inner.set_thread_number(config.threads.max(1));
        let decimation = config.decimation;
        let threads = config.threads.max(1);
        Ok(Self {
            raw: RawDetector(inner.into_raw()),
            config,
            buf: Vec::new(),
            decimation,
            threads,
            inner_dark: std::collections::HashMap::new(),
        })
    }

    /// The library's worker threads for the searches from now on (≥ 1; its pool is made anew
    /// on the next search when the number changes). A whole large frame segments faster on
    /// two; a window of a few thousand pixels is quicker on one than the threads' hand-off.
    pub fn set_threads(&mut self, threads: u8) {
        let threads = threads.max(1);
        if threads != self.threads {
            // SAFETY: the detector is owned; nthreads is a plain field read per call.
            unsafe { (*self.raw.0.as_ptr()).nthreads = threads as i32 };
            self.threads = threads;
        }
    }

    /// All accepted detections of the family (any id), corners in s_1..s_4 order, and the
    /// number of raw detections. A design for several tags on one plane builds its point
    /// list from these.
    pub fn detect_all(&mut self, img: &GrayImage) -> Result<(Vec<TagCorners>, usize), DetectError> {
        let mut out = Vec::new();
        let total = self.detect_in(img, Region::full(img), self.config.decimation, None, &mut out)?;
        Ok((out, total))
    }

    /// Detects in `region` of `img` only (its pixels copied once into the detector's
    /// buffer), at quad decimation `decimation` (≥ 1; the corners are refined at full
    /// resolution either way), appending the accepted detections to `out` with corners in
    /// `img`'s pixels; with `refine_only`, only that id's corners are refined (the others
    /// keep the library's). Returns the number of raw detections. For results equal to a
    /// full-frame search, start the region at multiples of 4 pixels: the library's
    /// adaptive threshold works on 4 × 4 tiles counted from the image's origin.
    pub fn detect_in(
        &mut self,
        img: &GrayImage,
        region: Region,
        decimation: f32,
        refine_only: Option<u32>,
        out: &mut Vec<TagCorners>,
    ) -> Result<usize, DetectError> {
        if img.width == 0 || img.height == 0 {
            return Err(DetectError::EmptyImage { width: img.width, height: img.height });
        }
        if !(decimation >= 1.0) {
            return Err(DetectError::BadDecimation(decimation));
        }
        let x0 = region.x0.min(img.width - 1) as usize;
        let y0 = region.y0.min(img.height - 1) as usize;
        let w = (region.width as usize).min(img.width as usize - x0);
        let h = (region.height as usize).min(img.height as usize - y0);
        if w < 8 || h < 8 {
            return Ok(0);
        }
        // Rows padded to 16 bytes, as the library's own images are.
        let stride = w.div_ceil(16) * 16;
        if self.buf.len() < stride * h {
            self.buf.resize(stride * h, 0);
        }
        let iw = img.width as usize;
        for r in 0..h {
            let src = (y0 + r) * iw + x0;
            self.buf[r * stride..r * stride + w].copy_from_slice(&img.pixels[src..src + w]);
        }
        let first = out.len();
        let mut im =
            sys::image_u8_t { width: w as i32, height: h as i32, stride: stride as i32, buf: self.buf.as_mut_ptr() };
        if decimation != self.decimation {
            // SAFETY: the detector is owned; quad_decimate is a plain field read per call.
            unsafe { (*self.raw.0.as_ptr()).quad_decimate = decimation };
            self.decimation = decimation;
        }
        // SAFETY: `im` describes `self.buf` (stride × h bytes, alive for the call); the
        // returned zarray holds `apriltag_detection_t*` and is destroyed with them below.
        let (dx, dy) = (x0 as f64 - 0.5, y0 as f64 - 0.5);
        let total = unsafe {
            let za = sys::apriltag_detector_detect(self.raw.0.as_ptr(), &mut im);
            if za.is_null() {
                return Err(DetectError::Library("apriltag_detector_detect returned null".into()));
            }
            let n = (*za).size.max(0) as usize;
            let data = (*za).data as *const *const sys::apriltag_detection_t;
            for i in 0..n {
                let d = &**data.add(i);
                if d.hamming as u32 > self.config.max_hamming || d.decision_margin < self.config.min_decision_margin {
                    continue;
                }
                // Library order: (−1,1), (1,1), (1,−1), (−1,−1) in tag coordinates =
                // bottom-left, bottom-right, top-right, top-left of the printed tag. s_1 is
                // bottom-right. Window pixels → image pixels, pixel centres at integers.
                let p = |k: usize| Point2::new(d.p[k][0] + dx, d.p[k][1] + dy);
                out.push(TagCorners {
                    id: d.id as u32,
                    hamming: d.hamming as u32,
                    decision_margin: d.decision_margin,
                    corners: [p(1), p(2), p(3), p(0)],
                    refined: false,
                    quality: None,
                });
            }
            sys::apriltag_detections_destroy(za);
            n
        };
        if self.config.subpixel_edges {
            let family = self.config.family;
            for t in out[first..].iter_mut().filter(|t| refine_only.is_none_or(|id| t.id == id)) {
                let inner_dark = *self
                    .inner_dark
                    .entry(t.id)
                    .or_insert_with(|| tag_bitmap(family, t.id).ok().and_then(|b| quad_cells(&b)));
                let cfg = crate::vision::corners::EdgeRefineConfig {
                    inner_dark: inner_dark.map(|q| q.clean),
                    reversed: inner_dark.is_some_and(|q| q.reversed) || family.reversed_border(),
                    border_cells: family.border_cells(),
                    ..Default::default()
                };
                if let Some((r, fit)) =
                    crate::vision::corners::refine_quad_fit(img, &t.corners, &cfg, self.config.camera.as_ref())
                {
                    let (corners, quality) = choose(&t.corners, &r, fit);
                    t.corners = corners;
                    t.refined = quality.used != CornerSource::Library;
                    t.quality = Some(quality);
                }
            }
        }
        Ok(total)
    }

    /// The configured tag: found, not found, or ambiguous.
    pub fn detect(&mut self, img: &GrayImage) -> Result<Detection, DetectError> {
        let mut all = Vec::new();
        self.detect_in(img, Region::full(img), self.config.decimation, Some(self.config.tag_id), &mut all)?;
        Ok(self.select(&all))
    }

    /// The configured tag among accepted detections: found (a copy), not found, ambiguous.
    pub fn select(&self, all: &[TagCorners]) -> Detection {
        let want = self.config.tag_id;
        let mut hits = all.iter().filter(|t| t.id == want);
        match (hits.next(), hits.next()) {
            (None, _) => Detection::NotFound { others: all.len() },
            (Some(t), None) => Detection::Found(t.clone()),
            (Some(_), Some(_)) => Detection::Ambiguous { count: 2 + hits.count() },
        }
    }
}
