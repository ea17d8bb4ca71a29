//! Tracking detection: look for the tag where it is about to be, not in the whole frame.
//!
//! AprilTag's cost is its whole-image segmentation, while a servoed tag covers a few percent
//! of the frame and moves little between frames. The tracker predicts the tag's quad from
//! the last two detections (constant velocity in the image), searches a window around the
//! prediction (the window's pixels only, copied once into the detector's buffer; large tags
//! decimated in it so the cost stays flat), maps the corners back and refines them at full
//! resolution as a full-frame search does. It falls back to the full frame, on the same
//! frame, when the window misses the tag, finds it twice, its corners do not refine, or its
//! decision margin drops; it
//! searches the full frame while the tag is near the image border, on the first frame and
//! while the tag is lost — so a tag that appears or comes back is found in the first frame
//! it is fully visible.
//!
//! Windows start and end at multiples of 4 pixels (times the decimation): the library's
//! adaptive threshold works on 4 × 4 tiles counted from the image origin, so inside the
//! window it sees the same thresholded pixels as a full-frame search, and (undecimated)
//! finds the same quad.
//!
//! The whole frame is searched decimated too, for the tag's last known size (the smallest side
//! it had when last seen, kept while it is lost), and the tag found there is found again
//! undecimated in a window around it: its corners are an undecimated search's (`tests/full_frame.rs`),
//! for some 5–10 % of the whole frame's cost. A tag of unknown
//! size is first looked for at the decimation that brings the frame to
//! [`TrackerConfig::first_look_pixels`] (1080p: 2; 720p and less: 1). While the tag stays lost,
//! every [`TrackerConfig::fine_look_every`]-th search looks finer instead, in turn: the whole
//! frame at that first-look decimation, then undecimated tiles of it (overlapping by more than
//! the tags the first look can miss), so that a tag that came back smaller than it left is found
//! too, within a few frames, while no search costs more than a first look or one tile.
//!
//! A board is tracked the same way, its window around the box of its tags seen last and
//! decimated for the smallest of them ([`Tracker::detect_board`]).
//!
//! [`plan_window`] is the prediction and window geometry alone (no FFI); [`Tracker`] drives
//! the detector.

use nalgebra::{Point2, Vector2};

use crate::vision::detect::{DetectError, Region, TagDetector};
use crate::vision::image::GrayImage;
use crate::vision::tag::{Detection, Fallback, FoundBy, TagCorners};

/// Tracker settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerConfig {
    /// Search windows at all (false: every frame is a full-frame search).
    pub enabled: bool,
    /// Window margin around the predicted quad, as a fraction of the tag's side...
    pub margin_fraction: f64,
    /// ...and at least this many pixels.
    pub min_margin_px: f64,
    /// More margin for a tag whose data bits lie outside its quad (the reversed-border
    /// families), as a fraction of the tag's side: the detector decodes them, so the window
    /// must hold them. 0 for tag16h5, tag25h9 and tag36h11; [`Tracker::new`] raises it to
    /// [`outside_fraction`] of the detector's family.
    pub outside_fraction: f64,
    /// The prediction's error allowance, as a fraction of the predicted motion.
    pub motion_allowance: f64,
    /// Full frame when the predicted quad comes this close to the image border (pixels).
    pub border_px: f64,
    /// Decimate in the window so that the tag's side is at least this many pixels in the
    /// decimated image (a tag36h11 cell ≥ 3.75 px there, as the library finds reliably): the
    /// segmentation costs a quarter or less, and large tags cost what small ones do.
    pub decimated_side_px: f64,
    pub max_decimation: u32,
    /// Full frame when the window's decision margin falls below this fraction of its
    /// running mean.
    pub margin_drop: f32,
    /// Predictions older than this (seconds since the last detection) are not trusted.
    pub max_gap_secs: f64,
    /// A window covering more than this fraction of the frame is not worth it: full frame.
    pub max_window_fraction: f64,
    /// Decimate whole-frame searches (false: every whole frame undecimated, as before; the
    /// corners are the same either way, the search at 1080p some 5–10 times slower).
    pub decimate_full_frames: bool,
    /// A whole-frame search of a tag of unknown size segments at most this many pixels
    /// (decimated to it), and an undecimated fine look covers the frame in tiles of about this.
    pub first_look_pixels: f64,
    /// While the tag is lost, every this-many-th whole-frame search is a finer look (0: never).
    pub fine_look_every: u32,
    /// The library's threads for whole-frame searches (windows use the detector's own):
    /// two, on a machine that has them.
    pub full_frame_threads: u8,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            margin_fraction: 0.3,
            min_margin_px: 16.0,
            outside_fraction: 0.0,
            motion_allowance: 0.5,
            border_px: 3.0,
            decimated_side_px: 30.0,
            max_decimation: 4,
            margin_drop: 0.5,
            max_gap_secs: 0.5,
            max_window_fraction: 0.5,
            decimate_full_frames: true,
            first_look_pixels: 1.0e6,
            fine_look_every: 3,
            full_frame_threads: std::thread::available_parallelism().map_or(1, |n| n.get().min(2) as u8),
        }
    }
}

/// A detected quad and when.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Seen {
    pub time_secs: f64,
    pub corners: [Point2<f64>; 4],
}

impl std::fmt::Display for Fallback {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.text())
    }
}

/// The window to search at time `t`, with its decimation, from the last (and the one
/// before) detection; or why the full frame must be searched.
pub fn plan_window(
    last: Option<&Seen>,
    before: Option<&Seen>,
    t: f64,
    width: u32,
    height: u32,
    cfg: &TrackerConfig,
) -> Result<(Region, f32), Fallback> {
    plan_window_for(last, before, t, width, height, cfg, None)
}

/// [`plan_window`] for a quad that holds several tags (a board's seen tags' bounding box):
/// the decimation is chosen for the smallest tag's side `tag_side`, not the quad's.
pub fn plan_window_for(
    last: Option<&Seen>,
    before: Option<&Seen>,
    t: f64,
    width: u32,
    height: u32,
    cfg: &TrackerConfig,
    tag_side: Option<f64>,
) -> Result<(Region, f32), Fallback> {
    if !cfg.enabled {
        return Err(Fallback::TrackingOff);
    }
    let last = last.ok_or(Fallback::NoPrevious)?;
    let gap = t - last.time_secs;
    if !(gap >= 0.0 && gap <= cfg.max_gap_secs) {
        return Err(Fallback::TooOld);
    }
    // Constant velocity in the image: q(t) = q_k + (q_k − q_{k−1}) (t − t_k) / (t_k − t_{k−1}).
    let mut predicted = last.corners;
    if let Some(b) = before {
        let dt = last.time_secs - b.time_secs;
        if dt > 0.0 && last.time_secs - b.time_secs <= cfg.max_gap_secs {
            let s = gap / dt;
            for i in 0..4 {
                predicted[i] = last.corners[i] + (last.corners[i] - b.corners[i]) * s;
            }
        }
    }
    let motion = (0..4).map(|i| (predicted[i] - last.corners[i]).norm()).fold(0.0, f64::max);
    let side = (0..4).map(|i| (predicted[(i + 1) % 4] - predicted[i]).norm()).fold(0.0, f64::max);
    if !(side.is_finite() && motion.is_finite()) || side < 4.0 {
        return Err(Fallback::DegeneratePrediction);
    }
    let (w, h) = (width as f64, height as f64);
    let (lo, hi) = bounds(predicted.iter());
    if lo.x < cfg.border_px || lo.y < cfg.border_px || hi.x > w - 1.0 - cfg.border_px || hi.y > h - 1.0 - cfg.border_px
    {
        return Err(Fallback::NearBorder);
    }
    // The window holds the last and the predicted quad, a margin and the motion allowance.
    let (lo, hi) = bounds(predicted.iter().chain(last.corners.iter()));
    let pad = (cfg.margin_fraction * side).max(cfg.min_margin_px)
        + cfg.outside_fraction * tag_side.unwrap_or(side)
        + cfg.motion_allowance * motion;
    let decimation =
        ((tag_side.unwrap_or(side) / cfg.decimated_side_px).floor() as u32).clamp(1, cfg.max_decimation.max(1));
    let align = 4.0 * decimation as f64;
    let x0 = ((lo.x - pad) / align).floor().max(0.0) * align;
    let y0 = ((lo.y - pad) / align).floor().max(0.0) * align;
    let x1 = (((hi.x + pad) / align).ceil() * align).min(w);
    let y1 = (((hi.y + pad) / align).ceil() * align).min(h);
    let region = Region { x0: x0 as u32, y0: y0 as u32, width: (x1 - x0) as u32, height: (y1 - y0) as u32 };
    if region.area() as f64 > cfg.max_window_fraction * w * h {
        return Err(Fallback::WindowTooLarge);
    }
    Ok((region, decimation as f32))
}

/// How far a family's printed cells reach beyond the quad the detector finds, as a fraction of
/// the quad's side, covering the tag at any turn in the image: the data bits' cells beyond the
/// square and half a cell more, times √2 (a square turned by 45° reaches that much further
/// along the image's axes than its quad). 0 when nothing is decoded outside the quad (tag16h5,
/// tag25h9, tag36h11). Without it a window around a tagStandard41h12 of 63 px missed it in
/// 185 of 301 frames of the synthetic loop (searched again in the full frame).
pub fn outside_fraction(family: crate::core::target::TagFamily) -> f64 {
    if !family.reversed_border() {
        return 0.0;
    }
    let beyond = (family.total_cells() as f64 - family.border_cells()) / 2.0 + 0.5;
    std::f64::consts::SQRT_2 * beyond / family.border_cells()
}

/// The axis-aligned box of `points`: its lowest and highest corner.
fn bounds<'a>(points: impl Iterator<Item = &'a Point2<f64>>) -> (Vector2<f64>, Vector2<f64>) {
    points.fold((Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY)), |(lo, hi), p| {
        (lo.inf(&p.coords), hi.sup(&p.coords))
    })
}

/// The decimation for a whole-frame search of a tag whose smallest side was `side` px, as a
/// window is decimated: the tag's decimated side at least `decimated_side_px`.
fn side_decimation(side: f64, cfg: &TrackerConfig) -> u32 {
    let d = (side / cfg.decimated_side_px).floor();
    if d.is_finite() {
        (d.max(1.0) as u32).min(cfg.max_decimation.max(1))
    } else {
        1
    }
}

/// The first look's decimation: the one that brings a `width × height` frame to at most
/// `first_look_pixels` (1 for frames no larger).
pub fn first_look_decimation(width: u32, height: u32, cfg: &TrackerConfig) -> u32 {
    let d = (width as f64 * height as f64 / cfg.first_look_pixels).sqrt().ceil();
    if d.is_finite() {
        (d.max(1.0) as u32).min(cfg.max_decimation.max(1))
    } else {
        1
    }
}

/// The whole-frame searches for a tag last seen with smallest side `known_side` (px), each a
/// region with its decimation: the usual one (the frame, decimated as much as the tag's size
/// allows but never finer than a first look; a first look when the size is not known), and the
/// finer looks taken in turn while the tag stays lost — the frame at the first look's
/// decimation (when the usual one is coarser: for frames no larger than `first_look_pixels`, the
/// whole frame undecimated), then, for larger frames, the frame undecimated in tiles of about
/// `first_look_pixels` each (with `decimate_full_frames` off: the frame undecimated, no
/// other look). Tiles start at multiples of 4
/// pixels (the library's threshold tiles, as windows do) and overlap by more than a tag the
/// first look can miss (side < `decimated_side_px` × its decimation) measures even turned by
/// 45°, so such a tag lies wholly in one of them.
pub fn full_frame_looks(
    width: u32,
    height: u32,
    known_side: Option<f64>,
    cfg: &TrackerConfig,
) -> ((Region, f32), Vec<(Region, f32)>) {
    let full = Region { x0: 0, y0: 0, width, height };
    if !cfg.decimate_full_frames {
        return ((full, 1.0), vec![]);
    }
    let d0 = first_look_decimation(width, height, cfg);
    let usual = known_side.map_or(d0, |s| side_decimation(s, cfg).max(d0));
    let mut fine = Vec::new();
    if usual > d0 {
        fine.push((full, d0 as f32));
    }
    if d0 > 1 {
        let half = (cfg.decimated_side_px * d0 as f64 * std::f64::consts::SQRT_2 / 2.0).ceil() as u32;
        let span = |i: u32, n: u32, len: u32| {
            let lo = (i * len / n).saturating_sub(half) / 4 * 4;
            let hi = ((i + 1) * len / n + half).min(len);
            (lo, hi - lo)
        };
        for j in 0..d0 {
            for i in 0..d0 {
                let ((x0, w), (y0, h)) = (span(i, d0, width), span(j, d0, height));
                fine.push((Region { x0, y0, width: w, height: h }, 1.0));
            }
        }
    }
    ((full, usual as f32), fine)
}

/// An undecimated window around `corners`: their box, the window margin around it, on the
/// library's 4-pixel tiles.
fn around(corners: &[Point2<f64>; 4], width: u32, height: u32, cfg: &TrackerConfig) -> Region {
    let (lo, hi) = bounds(corners.iter());
    let side = (0..4).map(|i| (corners[(i + 1) % 4] - corners[i]).norm()).fold(0.0, f64::max);
    let pad = (cfg.margin_fraction * side).max(cfg.min_margin_px) + cfg.outside_fraction * side;
    let x0 = ((lo.x - pad) / 4.0).floor().clamp(0.0, width as f64 / 4.0) as u32 * 4;
    let y0 = ((lo.y - pad) / 4.0).floor().clamp(0.0, height as f64 / 4.0) as u32 * 4;
    let x1 = ((((hi.x + pad) / 4.0).ceil() * 4.0).clamp(0.0, width as f64) as u32).max(x0);
    let y1 = ((((hi.y + pad) / 4.0).ceil() * 4.0).clamp(0.0, height as f64) as u32).max(y0);
    Region { x0, y0, width: x1 - x0, height: y1 - y0 }
}

/// What the tracker found in one frame (`D`: the one tag's [`Detection`], or a board's
/// tags) and where it looked.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracked<D = Detection> {
    pub detection: D,
    pub found_by: FoundBy,
    /// The window searched first, if any (also when the search then fell back).
    pub window: Option<Region>,
    /// The window's decimation (1 when none).
    pub decimation: f32,
    /// Why the full frame was searched, if it was.
    pub fallback: Option<Fallback>,
    /// Where the full-frame search looked (the frame, or a tile of a fine look) and at which
    /// decimation, if it ran.
    pub full_search: Option<(Region, f32)>,
}

/// What the tracker found of a board in one frame: the board's tags seen (and any other
/// accepted tag in the searched area), and where they were looked for.
pub type TrackedTags = Tracked<Vec<TagCorners>>;

/// The axis-aligned box of the board's seen corners, as a quad (for [`plan_window_for`]),
/// and the smallest seen tag's longest side.
fn board_quad(tags: &[TagCorners], ids: &[u32]) -> Option<([Point2<f64>; 4], f64)> {
    let mine: Vec<&TagCorners> = tags.iter().filter(|t| ids.contains(&t.id)).collect();
    if mine.is_empty() {
        return None;
    }
    let pts = mine.iter().flat_map(|t| t.corners.iter());
    let (lo, hi) = bounds(pts);
    let side = mine
        .iter()
        .map(|t| (0..4).map(|i| (t.corners[(i + 1) % 4] - t.corners[i]).norm()).fold(0.0, f64::max))
        .fold(f64::INFINITY, f64::min);
    Some(([Point2::new(hi.x, hi.y), Point2::new(hi.x, lo.y), Point2::new(lo.x, lo.y), Point2::new(lo.x, hi.y)], side))
}

/// The tag detector with a memory of where the tag was.
pub struct Tracker {
    pub detector: TagDetector,
    pub config: TrackerConfig,
    last: Option<Seen>,
    before: Option<Seen>,
    margin_mean: f32,
    scratch: Vec<TagCorners>,
    /// For a board: the smallest seen tag's side (the window's decimation is chosen for it).
    board_tag_side: Option<f64>,
    /// The tag's smallest side when last seen, kept while it is lost: how far a whole-frame
    /// search may decimate.
    known_side: Option<f64>,
    /// Whole-frame searches in a row that did not find the tag, and the fine look due next.
    misses: u32,
    fine_next: usize,
}

impl Tracker {
    pub fn new(detector: TagDetector, mut config: TrackerConfig) -> Self {
        config.outside_fraction = config.outside_fraction.max(outside_fraction(detector.config.family));
        Self {
            detector,
            config,
            last: None,
            before: None,
            margin_mean: 0.0,
            scratch: Vec::with_capacity(8),
            board_tag_side: None,
            known_side: None,
            misses: 0,
            fine_next: 0,
        }
    }

    /// Forgets the tag, its size too (the next frame is searched in full, as a first look).
    pub fn reset(&mut self) {
        self.lose();
        self.known_side = None;
        self.misses = 0;
        self.fine_next = 0;
    }

    /// The tag is not where it was (the next frame is searched in full; its size is kept).
    fn lose(&mut self) {
        self.last = None;
        self.before = None;
        self.board_tag_side = None;
    }

    fn remember(&mut self, t: f64, tc: &TagCorners) {
        self.known_side =
            Some((0..4).map(|i| (tc.corners[(i + 1) % 4] - tc.corners[i]).norm()).fold(f64::INFINITY, f64::min));
        self.before = self.last.take();
        self.last = Some(Seen { time_secs: t, corners: tc.corners });
        self.margin_mean =
            if self.before.is_none() { tc.decision_margin } else { 0.8 * self.margin_mean + 0.2 * tc.decision_margin };
    }

    /// A board's tags (ids `ids`) in `img` at time `t`: searched in a window around the box
    /// of the tags seen in the last frames (predicted at constant velocity), decimated for
    /// the smallest tag; the full frame when no tag of the board is there (or their corners
    /// did not refine), and on the first frame, near the border, after a loss. Tags hidden
    /// at the last detection and showing again outside the window are found by the next
    /// full-frame search only.
    pub fn detect_board(&mut self, img: &GrayImage, t: f64, ids: &[u32]) -> Result<TrackedTags, DetectError> {
        let (window, decimation, fallback) = match plan_window_for(
            self.last.as_ref(),
            self.before.as_ref(),
            t,
            img.width,
            img.height,
            &self.config,
            self.board_tag_side,
        ) {
            Ok((region, decimation)) => {
                let mut found = Vec::new();
                self.detector.detect_in(img, region, decimation, None, &mut found)?;
                let must_refine = self.detector.config.subpixel_edges;
                let mine = found.iter().filter(|t| ids.contains(&t.id));
                let why = if mine.clone().next().is_none() {
                    Fallback::NoBoardTag
                } else if must_refine && mine.clone().any(|t| !t.refined) {
                    Fallback::NotRefined
                } else {
                    self.remember_board(t, &found, ids);
                    return Ok(TrackedTags {
                        detection: found,
                        found_by: FoundBy::Window,
                        window: Some(region),
                        decimation,
                        fallback: None,
                        full_search: None,
                    });
                };
                (Some(region), decimation, why)
            }
            Err(why) => (None, 1.0, why),
        };
        // The board's tags may be small: the whole frame undecimated (the detector's own), on
        // the whole-frame threads.
        self.detector.set_threads(self.config.full_frame_threads);
        let all = self.detector.detect_all(img);
        self.detector.set_threads(self.detector.config.threads);
        let (tags, _) = all?;
        if !self.remember_board(t, &tags, ids) {
            self.reset();
        }
        let full_search = Some((Region::full(img), self.detector.config.decimation));
        Ok(TrackedTags {
            detection: tags,
            found_by: FoundBy::Full,
            window,
            decimation,
            fallback: Some(fallback),
            full_search,
        })
    }

    /// Remembers where the board's seen tags are; false when none of them is among `tags`.
    fn remember_board(&mut self, t: f64, tags: &[TagCorners], ids: &[u32]) -> bool {
        let Some((quad, side)) = board_quad(tags, ids) else { return false };
        self.before = self.last.take();
        self.last = Some(Seen { time_secs: t, corners: quad });
        self.board_tag_side = Some(side);
        true
    }

    /// The configured tag in `img` at time `t` (seconds).
    pub fn detect(&mut self, img: &GrayImage, t: f64) -> Result<Tracked, DetectError> {
        let want = self.detector.config.tag_id;
        let (window, decimation, fallback) =
            match plan_window(self.last.as_ref(), self.before.as_ref(), t, img.width, img.height, &self.config) {
                Ok((region, decimation)) => {
                    self.scratch.clear();
                    self.detector.detect_in(img, region, decimation, Some(want), &mut self.scratch)?;
                    let must_refine = self.detector.config.subpixel_edges;
                    let why = match self.detector.select(&self.scratch) {
                        // Decimated quads can be off by pixels; only corners that refined at full
                        // resolution are taken from a window.
                        Detection::Found(tc) if must_refine && !tc.refined => Fallback::NotRefined,
                        Detection::Found(tc) if tc.decision_margin >= self.config.margin_drop * self.margin_mean => {
                            self.remember(t, &tc);
                            return Ok(Tracked {
                                detection: Detection::Found(tc),
                                found_by: FoundBy::Window,
                                window: Some(region),
                                decimation,
                                fallback: None,
                                full_search: None,
                            });
                        }
                        Detection::Found(_) => Fallback::MarginDropped,
                        Detection::NotFound { .. } => Fallback::NotFound,
                        Detection::Ambiguous { .. } => Fallback::SeenTwice,
                    };
                    (Some(region), decimation, why)
                }
                Err(why) => (None, 1.0, why),
            };
        let (detection, look) = self.search_full(img)?;
        match &detection {
            Detection::Found(tc) => self.remember(t, tc),
            _ => self.lose(),
        }
        Ok(Tracked {
            detection,
            found_by: FoundBy::Full,
            window,
            decimation,
            fallback: Some(fallback),
            full_search: Some(look),
        })
    }

    /// The whole-frame search for the configured tag ([`full_frame_looks`]): the usual look,
    /// or a fine one when its turn has come in a run of misses; a tag found decimated is found
    /// again undecimated around its corners. Returns what was found and where it looked.
    fn search_full(&mut self, img: &GrayImage) -> Result<(Detection, (Region, f32)), DetectError> {
        let want = self.detector.config.tag_id;
        let (usual, fine) = full_frame_looks(img.width, img.height, self.known_side, &self.config);
        let every = self.config.fine_look_every;
        let (region, decimation) = if every > 0 && self.misses % every == every - 1 && !fine.is_empty() {
            let look = fine[self.fine_next % fine.len()];
            self.fine_next = (self.fine_next + 1) % fine.len();
            look
        } else {
            usual
        };
        // The detector's own decimation, if set, is the least any search uses.
        let decimation = decimation.max(self.detector.config.decimation);
        self.detector.set_threads(self.config.full_frame_threads);
        let searched = self.search_full_at(img, region, decimation, want);
        self.detector.set_threads(self.detector.config.threads);
        let detection = searched?;
        if matches!(detection, Detection::Found(_)) {
            self.misses = 0;
            self.fine_next = 0;
        } else {
            self.misses = self.misses.saturating_add(1);
        }
        Ok((detection, (region, decimation)))
    }

    fn search_full_at(
        &mut self,
        img: &GrayImage,
        region: Region,
        decimation: f32,
        want: u32,
    ) -> Result<Detection, DetectError> {
        self.scratch.clear();
        self.detector.detect_in(img, region, decimation, Some(want), &mut self.scratch)?;
        let detection = self.detector.select(&self.scratch);
        if let Detection::Found(tc) = &detection {
            if decimation > 1.0 {
                // Found decimated: searched again undecimated around it, which gives what an
                // undecimated search of the whole frame gives there (the same 4-pixel tiles).
                // The decimated quad's corners are worse, and where the edge fits are uncertain
                // (noise) the corners blend them in: 0.067 against 0.059 px RMS at 2000 e⁻.
                let around = around(&tc.corners, img.width, img.height, &self.config);
                self.scratch.clear();
                self.detector.detect_in(img, around, 1.0, Some(want), &mut self.scratch)?;
                if let found @ Detection::Found(_) = self.detector.select(&self.scratch) {
                    return Ok(found);
                }
            }
        }
        Ok(detection)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(cx: f64, cy: f64, side: f64) -> [Point2<f64>; 4] {
        let h = side / 2.0;
        [
            Point2::new(cx + h, cy + h),
            Point2::new(cx + h, cy - h),
            Point2::new(cx - h, cy - h),
            Point2::new(cx - h, cy + h),
        ]
    }

    #[test]
    fn window_follows_the_predicted_motion_and_is_tile_aligned() {
        let cfg = TrackerConfig::default();
        let before = Seen { time_secs: 0.0, corners: square(200.0, 200.0, 60.0) };
        let last = Seen { time_secs: 0.1, corners: square(210.0, 200.0, 60.0) };
        let (r, d) = plan_window(Some(&last), Some(&before), 0.2, 512, 512, &cfg).unwrap();
        // A 60 px tag is searched at half resolution, the window on 8-pixel boundaries.
        assert_eq!(d, 2.0);
        assert_eq!((r.x0 % 8, r.y0 % 8, r.width % 8, r.height % 8), (0, 0, 0, 0));
        // Predicted at 220: the window holds [180 − pad, 250 + pad] horizontally.
        let pad = 18.0 + 0.5 * 10.0;
        assert!(r.x0 as f64 <= 180.0 - pad && (r.x0 + r.width) as f64 >= 250.0 + pad, "{r:?}");
        assert!(r.x0 as f64 > 180.0 - pad - 8.0 && ((r.x0 + r.width) as f64) < 250.0 + pad + 8.0, "{r:?}");
        assert!(r.y0 as f64 <= 170.0 - pad && (r.y0 + r.height) as f64 >= 230.0 + pad);
    }

    #[test]
    fn falls_back_near_the_border_when_stale_or_without_history() {
        let cfg = TrackerConfig::default();
        let last = Seen { time_secs: 1.0, corners: square(30.0, 200.0, 60.0) };
        assert_eq!(plan_window(Some(&last), None, 1.03, 512, 512, &cfg), Err(Fallback::NearBorder));
        let last = Seen { time_secs: 1.0, corners: square(200.0, 200.0, 60.0) };
        assert!(plan_window(Some(&last), None, 1.03, 512, 512, &cfg).is_ok());
        assert_eq!(plan_window(Some(&last), None, 2.0, 512, 512, &cfg), Err(Fallback::TooOld));
        assert_eq!(plan_window(None, None, 0.0, 512, 512, &cfg), Err(Fallback::NoPrevious));
        let off = TrackerConfig { enabled: false, ..cfg };
        assert_eq!(plan_window(Some(&last), None, 1.03, 512, 512, &off), Err(Fallback::TrackingOff));
    }

    #[test]
    fn a_board_window_holds_every_seen_tag_and_is_decimated_for_the_smallest() {
        let tag = |id: u32, cx: f64, cy: f64, side: f64| TagCorners {
            id,
            hamming: 0,
            decision_margin: 50.0,
            corners: square(cx, cy, side),
            refined: true,
            quality: None,
        };
        // Two 28 px tags 40 px apart, and a stranger far away.
        let tags = [tag(0, 200.0, 200.0, 28.0), tag(1, 240.0, 200.0, 28.0), tag(9, 450.0, 450.0, 60.0)];
        let (quad, side) = board_quad(&tags, &[0, 1]).unwrap();
        assert_eq!(side, 28.0);
        let (lo, hi) = bounds(quad.iter());
        assert_eq!((lo.x, lo.y, hi.x, hi.y), (186.0, 186.0, 254.0, 214.0));
        let last = Seen { time_secs: 0.0, corners: quad };
        let cfg = TrackerConfig::default();
        // The box's 68 px side alone would decimate by 2, where 28 px tags are 14 px: not by tags.
        assert_eq!(plan_window(Some(&last), None, 0.03, 512, 512, &cfg).unwrap().1, 2.0);
        let (r, d) = plan_window_for(Some(&last), None, 0.03, 512, 512, &cfg, Some(side)).unwrap();
        assert_eq!(d, 1.0);
        assert!(
            r.x0 as f64 <= 186.0
                && (r.x0 + r.width) as f64 >= 254.0
                && r.y0 as f64 <= 186.0
                && (r.y0 + r.height) as f64 >= 214.0,
            "{r:?}"
        );
        assert!(board_quad(&tags, &[5]).is_none());
    }

    #[test]
    fn whole_frames_are_searched_as_decimated_as_the_tag_allows_and_finer_in_turn() {
        let cfg = TrackerConfig::default();
        // 1080p, the tag's size unknown: a first look at 2; the fine looks are four
        // undecimated tiles that cover the frame, on 4-pixel tiles, overlapping by more than
        // a 60 px tag turned 45° (85 px).
        let (usual, fine) = full_frame_looks(1920, 1080, None, &cfg);
        assert_eq!(usual, (Region { x0: 0, y0: 0, width: 1920, height: 1080 }, 2.0));
        assert_eq!(fine.len(), 4);
        for (r, d) in &fine {
            assert_eq!((d, r.x0 % 4, r.y0 % 4), (&1.0, 0, 0));
            assert!(r.area() as f64 <= 0.7e6, "{r:?}");
        }
        let (a, b) = (fine[0].0, fine[1].0);
        assert!(a.x0 + a.width >= b.x0 + 85, "{a:?} {b:?}");
        assert_eq!((fine[3].0.x0 + fine[3].0.width, fine[3].0.y0 + fine[3].0.height), (1920, 1080));
        // A 130 px tag seen: the frame at 4, the first look's 2 first among the fine looks.
        let (usual, fine) = full_frame_looks(1920, 1080, Some(130.0), &cfg);
        assert_eq!(usual.1, 4.0);
        assert_eq!(fine[0], (usual.0, 2.0));
        assert_eq!(fine.len(), 5);
        // A tag smaller than a first look finds is looked for at it, never finer.
        assert_eq!(full_frame_looks(1920, 1080, Some(20.0), &cfg).0 .1, 2.0);
        // 512²: undecimated at first; a 63 px tag at 2, then the whole frame at 1 in turn.
        assert_eq!(
            full_frame_looks(512, 512, None, &cfg),
            ((Region { x0: 0, y0: 0, width: 512, height: 512 }, 1.0), vec![])
        );
        let (usual, fine) = full_frame_looks(512, 512, Some(63.0), &cfg);
        assert_eq!((usual.1, fine), (2.0, vec![(usual.0, 1.0)]));
        // Decimation off: the frame undecimated, always.
        let off = TrackerConfig { decimate_full_frames: false, ..cfg };
        assert_eq!(full_frame_looks(1920, 1080, Some(130.0), &off).1, vec![]);
        assert_eq!(full_frame_looks(1920, 1080, Some(130.0), &off).0 .1, 1.0);
    }

    #[test]
    fn large_tags_are_decimated_with_aligned_windows() {
        let cfg = TrackerConfig::default();
        let last = Seen { time_secs: 0.0, corners: square(960.0, 540.0, 330.0) };
        let (r, d) = plan_window(Some(&last), None, 0.033, 1920, 1080, &cfg).unwrap();
        assert_eq!(d, 4.0);
        assert_eq!((r.x0 % 16, r.y0 % 16), (0, 0));
    }
}
