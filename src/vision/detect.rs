//! AprilTag detection: the chosen tag's four outer-border corners, **in the order of the
//! target points s_1..s_4** (see `target`), with id, Hamming distance and decision margin;
//! and the tag bit patterns for the renderer. The only module that touches `apriltag`.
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
use crate::vision::image::GrayImage;
use crate::vision::image::TagBitmap;

/// The library's family for a [`TagFamily`].
fn library(family: TagFamily) -> Family {
    match family {
        TagFamily::Tag36h11 => Family::tag_36h11(),
        TagFamily::TagStandard41h12 => Family::tag_standard_41h12(),
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DetectError {
    #[error(transparent)]
    UnknownFamily(#[from] UnknownFamily),
    #[error("tag id {id} is out of range for {family} (0..{count})")]
    IdOutOfRange { family: TagFamily, id: u32, count: u32 },
    #[error("max Hamming distance {0} is too large (at most 3 supported by the library's tables)")]
    MaxHammingTooLarge(u32),
    #[error("decimation must be ≥ 1, got {0}")]
    BadDecimation(f32),
    #[error("the AprilTag library could not create a detector: {0}")]
    Library(String),
    #[error("image of {width}×{height} is empty")]
    EmptyImage { width: u32, height: u32 },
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

/// One accepted tag detection, corners ordered as s_1..s_4.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TagCorners {
    pub id: u32,
    pub hamming: u32,
    pub decision_margin: f32,
    /// Corners in pixels (vservo convention), `corners[i]` is the image of s_{i+1}.
    pub corners: [Point2<f64>; 4],
    /// The corners were refined by the edge fits (else they are the library's).
    #[serde(default)]
    pub refined: bool,
    /// How the edge fits went, when they ran to the end, and which corners that chose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quality: Option<CornerQuality>,
}

/// Whose corners a tag's are.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CornerSource {
    /// The edge fits' ([`crate::vision::corners`]).
    Refined,
    /// A weighted mean of the edge fits' and libapriltag's.
    Blend,
    /// libapriltag's.
    Library,
}

/// What the edge fits of one tag measured and what it chose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CornerQuality {
    pub used: CornerSource,
    /// The edge fits' weight in the corners used (1: refined, 0: libapriltag's).
    pub weight: f64,
    #[serde(flatten)]
    pub fit: crate::vision::corners::EdgeFit,
    /// The edge fits' corners, whatever was used.
    #[serde(skip, default = "no_corners")]
    pub fitted: [Point2<f64>; 4],
}

fn no_corners() -> [Point2<f64>; 4] {
    [Point2::origin(); 4]
}

/// The least libapriltag's corner σ is taken to be (px): its error where the fits are not
/// clean — 0.09–0.10 px RMS under sensor noise, demosaicking and low light in the study, 0.089
/// on the bundled H.264 clip (0.07 on sharp renders, where the fits stand alone anyway). At
/// 0.07 the blend leaned on libapriltag more than its error earns: the clip's R̄ p90 0.567°
/// against 0.496° with the fits alone, the study's Bayer case 0.080 px against the fits' 0.061.
pub const LIBRARY_SIGMA_PX: f64 = 0.1;

/// The edge fits' corner error as their residuals predict it (px): 1.5 × the RMS residual of
/// the edge points (the study's ratio of corner error to residual is 0.9–1.5 wherever noise,
/// compression or demosaicking dominate; JPEG's blocks correlate the residuals most).
pub fn fit_sigma_px(fit: &crate::vision::corners::EdgeFit) -> f64 {
    // Residuals up to 0.02 px are a clean image's (sharp renders: 0.004–0.018 px, their
    // corners good to 0.003–0.006 px whatever the residual): no error is read into them, and
    // the full reading is reached at 0.04 px.
    let r = fit.residual_px;
    1.5 * r * ((r - CLEAN_RESIDUAL_PX) / CLEAN_RESIDUAL_PX).clamp(0.0, 1.0)
}

/// Edge-fit residuals (px RMS) up to which an image counts as clean ([`fit_sigma_px`]).
pub const CLEAN_RESIDUAL_PX: f64 = 0.02;

/// Cells narrower than this (px, [`EdgeFit::cell_px`]: across the side where the tag is
/// narrowest) leave no room for the edge profiles (±2 px about the edge, re-centred in
/// ±1.5 px) inside the border cell: the fits are not used (the study: tag36h11 of 20 px,
/// 2.5 px cells, 0.35 px RMS against libapriltag's 0.12; 30 px, 3.75 px cells, 0.01; a photo's
/// tag seen obliquely, 45 by 21 px, its cells 2.6 px across its long sides, beside a cube's
/// edge: its fits moved a corner 1.1 px).
///
/// [`EdgeFit::cell_px`]: crate::vision::corners::EdgeFit::cell_px
pub const MIN_CELL_PX: f64 = 2.75;

/// The corners to use from libapriltag's and the edge fits': their inverse-variance mean.
/// The fits' variance is [`fit_sigma_px`]²; the library's is what is left of the two's mean
/// squared disagreement once twice the fits' variance is taken out (their errors are
/// independent — quad fitting on a segmentation against line fits to gray levels — but a fit
/// whose residuals are large is the likelier cause of a disagreement), at least
/// [`LIBRARY_SIGMA_PX`]². A weight within 5 % of 1 or 0 uses one of them alone; cells under
/// [`MIN_CELL_PX`] use libapriltag's.
pub fn choose(
    library: &[Point2<f64>; 4],
    fitted: &[Point2<f64>; 4],
    fit: crate::vision::corners::EdgeFit,
) -> ([Point2<f64>; 4], CornerQuality) {
    let d2 = (0..4).map(|i| (fitted[i] - library[i]).norm_squared()).sum::<f64>() / 4.0;
    let sf2 = fit_sigma_px(&fit).powi(2);
    let sl2 = (d2 - 2.0 * sf2).max(LIBRARY_SIGMA_PX * LIBRARY_SIGMA_PX);
    let mut weight = if fit.cell_px < MIN_CELL_PX { 0.0 } else { sl2 / (sl2 + sf2) };
    let used = if weight >= 0.95 {
        weight = 1.0;
        CornerSource::Refined
    } else if weight <= 0.05 {
        weight = 0.0;
        CornerSource::Library
    } else {
        CornerSource::Blend
    };
    let mut out = *library;
    for i in 0..4 {
        out[i] = library[i] + (fitted[i] - library[i]) * weight;
    }
    (out, CornerQuality { used, weight, fit, fitted: *fitted })
}

impl TagCorners {
    /// Moves the corners by (−du, −dv) (see [`Detection::shifted_back`]).
    pub fn shift_back(&mut self, du: f64, dv: f64) {
        for p in &mut self.corners {
            p.x -= du;
            p.y -= dv;
        }
    }
}

/// Result of looking for the configured tag in one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Detection {
    Found(TagCorners),
    /// The tag was not seen; `others` tags of the family were (rejected or other ids).
    NotFound {
        others: usize,
    },
    /// The id was seen `count` times: which one is the target is unknown.
    Ambiguous {
        count: usize,
    },
}

impl Detection {
    /// The same detection with its corners moved by (−du, −dv): from the pixels of an image
    /// whose (du, dv) is this camera's (0, 0) (a larger synthetic sensor) into the camera's.
    pub fn shifted_back(self, du: f64, dv: f64) -> Self {
        match self {
            Detection::Found(mut t) => {
                t.shift_back(du, dv);
                Detection::Found(t)
            }
            other => other,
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
        let mut inner = DetectorBuilder::new()
            .add_family_bits(library(config.family), config.max_hamming.max(1) as usize)
            .build()
            .map_err(|e| DetectError::Library(format!("{e:?}")))?;
        inner.set_decimation(config.decimation);
        inner.set_sigma(config.blur_sigma);
        inner.set_refine_edges(config.refine_edges);
        inner.set_thread_number(config.threads.max(1));
        let decimation = config.decimation;
        Ok(Self {
            raw: RawDetector(inner.into_raw()),
            config,
            buf: Vec::new(),
            decimation,
            inner_dark: std::collections::HashMap::new(),
        })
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

/// Which cells along a tag's quad leave its edges clean (see
/// [`crate::vision::corners::EdgeRefineConfig::inner_dark`]), and the quad's polarity.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QuadCells {
    /// Light inside a dark ring (tagStandard41h12), not dark on light (tag36h11).
    pub reversed: bool,
    /// Per side s_1 → s_2 → s_3 → s_4 → s_1, bit k for the k-th cell from the side's first
    /// corner: the cell just inside the quad's ring is of the ring's shade and the cell beyond
    /// the ring outside it (if the bitmap has one) of that ring's shade.
    pub clean: [u16; 4],
}

/// The quad the detector finds in `bitmap` (its `width_at_border` cells, centred) and which
/// cells along it are clean. `None` when the quad's ring or the ring outside it is not of one
/// shade all round (then nothing is known about the edges' surroundings).
pub fn quad_cells(bitmap: &TagBitmap) -> Option<QuadCells> {
    let (t, w) = (bitmap.total_width as usize, bitmap.width_at_border as usize);
    if w < 3 || w > t || w > 16 || (t - w) % 2 != 0 {
        return None;
    }
    let o = (t - w) / 2;
    let dark = |row: i64, col: i64| -> Option<bool> {
        ((0..t as i64).contains(&row) && (0..t as i64).contains(&col))
            .then(|| bitmap.cells[row as usize * t + col as usize] < 128)
    };
    let (o, w) = (o as i64, w as i64);
    let ring = |r: i64| -> Vec<Option<bool>> {
        // The square ring r cells out from the quad's own (r = 0), all round.
        let (lo, hi) = (o - r, o + w - 1 + r);
        (lo..=hi).flat_map(|k| [dark(lo, k), dark(hi, k), dark(k, lo), dark(k, hi)]).collect()
    };
    let shade = |r: i64| -> Option<Option<bool>> {
        let cells = ring(r);
        let first = cells[0];
        cells.iter().all(|c| *c == first).then_some(first)
    };
    // The quad's ring is dark (light outside: the margin or the image) or light in a dark ring.
    let reversed = match (shade(0)?, shade(1)) {
        (Some(true), _) => false,
        (Some(false), Some(Some(true))) => true,
        _ => return None,
    };
    let inner = !reversed;
    let outer = reversed;
    // Rows run top to bottom of the printed tag; s_1 is its bottom-right corner. Per side:
    // the cell k along it, one inside the ring, and two outside it (beyond the outer ring).
    let cells = |side: usize, k: i64| -> (Option<bool>, Option<bool>) {
        match side {
            0 => (dark(o + w - 1 - k, o + w - 2), dark(o + w - 1 - k, o + w + 1)), // right, bottom → top
            1 => (dark(o + 1, o + w - 1 - k), dark(o - 2, o + w - 1 - k)),         // top, right → left
            2 => (dark(o + k, o + 1), dark(o + k, o - 2)),                         // left, top → bottom
            _ => (dark(o + w - 2, o + k), dark(o + w + 1, o + k)),                 // bottom, left → right
        }
    };
    let mut clean = [0u16; 4];
    for (side, m) in clean.iter_mut().enumerate() {
        for k in 0..w {
            let (i, b) = cells(side, k);
            if i == Some(inner) && b.is_none_or(|b| b == outer) {
                *m |= 1 << k;
            }
        }
    }
    Some(QuadCells { reversed, clean })
}

/// Per side of the quad s_1 → s_2 → s_3 → s_4 → s_1, which cells along it just inside the
/// black border are dark (bit k: the k-th cell from the side's first corner), for a tag whose
/// quad is a dark ring on light ([`quad_cells`]; `None` otherwise).
pub fn inner_dark_cells(bitmap: &TagBitmap) -> Option<[u16; 4]> {
    quad_cells(bitmap).filter(|q| !q.reversed).map(|q| q.clean)
}

/// A grid-aligned board ([`crate::core::board::Board`]) as one bitmap for the renderer: every tag's
/// border square painted onto white, one white cell around, padded to a square about the
/// board's centre; and the edge (metres) the renderer is to give its border square. Needs
/// axis-aligned tags of one size at whole cells from each other, the board centred on F's
/// origin (as `Board::grid` makes them).
pub fn board_bitmap(board: &crate::core::board::Board) -> Result<(TagBitmap, f64), String> {
    let family = board.family;
    let w = family.border_cells() as usize;
    let s = board.first_tag_size();
    let cell = s / w as f64;
    let pts = board.plane_points();
    let (xmin, xmax) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.x), b.max(p.x)));
    let (ymin, ymax) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
    let whole = |v: f64| ((v / cell).round() - v / cell).abs() < 1e-6;
    if (xmin + xmax).abs() > 1e-9 || (ymin + ymax).abs() > 1e-9 {
        return Err("the renderer draws boards centred on the target frame's origin".into());
    }
    let (nx, ny) = (((xmax - xmin) / cell).round() as usize, ((ymax - ymin) / cell).round() as usize);
    if nx % 2 != ny % 2 {
        return Err(
            "the board's width and height in cells differ in parity: it cannot be padded to a centred square".into()
        );
    }
    let side = nx.max(ny) + 2;
    let (ox, oy) = ((side - nx) / 2, (side - ny) / 2);
    let mut cells = vec![255u8; side * side];
    for t in &board.tags {
        let c = &t.corners;
        let axis = (c[1][0] - c[0][0]).abs() < 1e-9
            && (c[2][1] - c[1][1]).abs() < 1e-9
            && c[0][1] < c[1][1]
            && c[2][0] < c[1][0];
        let (x0, y1) = (c[2][0], c[2][1]);
        if !axis || ((c[1][1] - c[0][1]) - s).abs() > 1e-9 || !whole(x0 - xmin) || !whole(ymax - y1) {
            return Err(format!(
                "tag {}: the renderer draws axis-aligned tags of one size at whole cells ({cell} m) apart",
                t.id
            ));
        }
        let bm = tag_bitmap(family, t.id).map_err(|e| e.to_string())?;
        let (tw, off) = (bm.total_width as usize, (bm.total_width as usize - w) / 2);
        let (col0, row0) = (ox + ((x0 - xmin) / cell).round() as usize, oy + ((ymax - y1) / cell).round() as usize);
        for r in 0..w {
            for k in 0..w {
                cells[(row0 + r) * side + col0 + k] = bm.cells[(off + r) * tw + off + k];
            }
        }
    }
    Ok((TagBitmap { total_width: side as u32, width_at_border: (side - 2) as u32, cells }, cell * (side - 2) as f64))
}

/// The printed cells of tag `id` of `family` (from the library's `apriltag_to_image`).
pub fn tag_bitmap(family: TagFamily, id: u32) -> Result<TagBitmap, DetectError> {
    if id >= family.count() {
        return Err(DetectError::IdOutOfRange { family, id, count: family.count() });
    }
    // SAFETY: the family is created and destroyed here; apriltag_to_image returns a new
    // image_u8 that we copy and destroy.
    unsafe {
        let fam = match family {
            TagFamily::Tag36h11 => sys::tag36h11_create(),
            TagFamily::TagStandard41h12 => sys::tagStandard41h12_create(),
        };
        if fam.is_null() {
            return Err(DetectError::Library("family create failed".into()));
        }
        let width_at_border = (*fam).width_at_border as u32;
        let im = sys::apriltag_to_image(fam, id as i32);
        let result = if im.is_null() {
            Err(DetectError::Library("apriltag_to_image failed".into()))
        } else {
            let (w, h, stride) = ((*im).width as usize, (*im).height as usize, (*im).stride as usize);
            let mut cells = Vec::with_capacity(w * h);
            for r in 0..h {
                let row = std::slice::from_raw_parts((*im).buf.add(r * stride), w);
                cells.extend(row.iter().map(|&v| if v > 127 { 255 } else { 0 }));
            }
            sys::image_u8_destroy(im);
            Ok(TagBitmap { total_width: w as u32, width_at_border, cells })
        };
        match family {
            TagFamily::Tag36h11 => sys::tag36h11_destroy(fam),
            TagFamily::TagStandard41h12 => sys::tagStandard41h12_destroy(fam),
        }
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::corners::EdgeFit;

    fn quad(d: f64) -> [Point2<f64>; 4] {
        [
            Point2::new(60.0 + d, 60.0),
            Point2::new(60.0, 10.0 - d),
            Point2::new(10.0 - d, 10.0),
            Point2::new(10.0, 60.0 + d),
        ]
    }

    fn fit(residual_px: f64, cell_px: f64) -> EdgeFit {
        EdgeFit { residual_px, cell_px, side_px: 8.0 * cell_px, points: 120, ..Default::default() }
    }

    #[test]
    fn clean_fits_are_used_alone_and_small_cells_not_at_all() {
        let (lib, fitted) = (quad(0.1), quad(0.0));
        let (c, q) = choose(&lib, &fitted, fit(0.01, 6.0));
        assert_eq!((q.used, q.weight), (CornerSource::Refined, 1.0));
        assert_eq!(c, fitted);
        let (c, q) = choose(&lib, &fitted, fit(0.01, 2.5));
        assert_eq!((q.used, q.weight), (CornerSource::Library, 0.0));
        assert_eq!(c, lib);
    }

    #[test]
    fn noisy_fits_are_blended_by_inverse_variance() {
        // Residual 0.08 px: σ_fit 0.12 px; the sets 0.1 px apart, so libapriltag's σ is its floor.
        let (lib, fitted) = (quad(0.1), quad(0.0));
        let (c, q) = choose(&lib, &fitted, fit(0.08, 6.0));
        let want = LIBRARY_SIGMA_PX.powi(2) / (LIBRARY_SIGMA_PX.powi(2) + 0.12f64.powi(2));
        assert_eq!(q.used, CornerSource::Blend);
        assert!((q.weight - want).abs() < 1e-12, "{} against {want}", q.weight);
        for i in 0..4 {
            assert!(((c[i] - lib[i]).norm() - want * (fitted[i] - lib[i]).norm()).abs() < 1e-12);
        }
        // Far apart with clean fits: libapriltag's is the one off, the fits are used.
        let (_, q) = choose(&quad(1.0), &fitted, fit(0.03, 6.0));
        assert_eq!(q.used, CornerSource::Refined);
    }
}
