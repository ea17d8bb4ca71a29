//! Sub-pixel refinement of a tag's four outer corners by fitting straight lines to its
//! border edges.
//!
//! The detector's corners come from a quad fitted to a segmented outline; each side of a
//! tag's black border, though, is a straight edge tens of pixels long (a pinhole camera maps
//! lines to lines). Sampling that edge in every pixel row (or column) it crosses, locating it
//! on each row's pixels by the area between them and the dark level (exact for an
//! area-sampled or symmetrically blurred straight step, whatever its phase on the grid),
//! fitting a line by total least squares and intersecting neighbouring lines averages the
//! localization noise of some 40 samples per side at the paper's scale. Rotation from the
//! homography of a small target is very sensitive to corner noise (docs/equations.md), so this matters.
//!
//! Real images blur. Each edge location is then re-centred in a window symmetric about it
//! (the centroid of the step's differences: the same estimate for a sharp step, and one that
//! keeps both of a blurred step's tails). And the border is one cell wide: under a blur of a
//! third of a cell or more, a light data cell one cell inside pulls the border's edge
//! outwards (libapriltag's corners too, by 0.07–0.2 px on 32 px tags). Where the tag's code
//! is known, profiles in front of light cells get their own offset in the line fit, so the
//! line is placed by those in front of dark cells. Measured on degraded renders (blur, noise,
//! vignetting, JPEG; tests/detection.rs): never worse than the library's corners.
//!
//! Never touches: I/O, OpenCV, AprilTag, Rerun.

use nalgebra::{Point2, Vector2};

use crate::vision::image::GrayImage;

/// How the edges are sampled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeRefineConfig {
    /// Half-length of each profile across the edge, as a fraction of the side length
    /// (rounded to whole pixels, clamped to [2, 4]): inside the tag's one-cell black border
    /// and quiet zone.
    pub search_fraction: f64,
    /// Fraction of each side left out at both ends (the corners' own neighbourhoods).
    pub end_margin: f64,
    /// Least dark-to-bright step, in gray levels, for a profile to count.
    pub min_contrast: f64,
    /// A refined corner further than this from the detector's is rejected (pixels).
    pub max_shift_px: f64,
    /// Half-width of the window the edge is re-centred in, as a fraction of the side length
    /// (clamped to [1.5, 6] px; widened up to half a cell where the step is a ramp that fills
    /// it); 0: no re-centring.
    pub window_fraction: f64,
    /// The side of the quad in cells (the tag's black border square: 8 for tag36h11).
    pub border_cells: f64,
    /// Per side (from corner i to corner i + 1), bit k set when the k-th cell along it is
    /// "clean": the cell just inside the quad's ring is of the ring's shade, and the cell
    /// beyond the ring outside it (when the bitmap has one there) of that ring's shade. Under
    /// blur a data cell of the other shade one cell away pulls the edge towards it; profiles
    /// in front of such cells get their own offset in the line fit (see [`fit_line_grouped`]).
    pub inner_dark: Option<[u16; 4]>,
    /// The quad is light inside a dark ring (tagStandard41h12's "reversed border"), not dark
    /// on a light surround.
    pub reversed: bool,
}

impl Default for EdgeRefineConfig {
    fn default() -> Self {
        Self {
            search_fraction: 0.05,
            end_margin: 0.12,
            min_contrast: 30.0,
            max_shift_px: 1.5,
            window_fraction: 0.06,
            inner_dark: None,
            reversed: false,
            border_cells: 8.0,
        }
    }
}

/// How the edge fits of one quad went: what tells refined corners that can be trusted from
/// ones that cannot ([`crate::vision::tag::CornerQuality`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EdgeFit {
    /// RMS distance of the edge points kept from their sides' lines (px).
    pub residual_px: f64,
    /// The edges' spread: the median over profiles of the RMS width of the step's gray-level
    /// differences about the edge (px). A sharp area-sampled step: under 0.5; a Gaussian
    /// blur of σ px: about √(σ² + 1/12).
    pub blur_px: f64,
    /// Edge points kept, over the four sides.
    pub points: usize,
    /// The largest move of a corner from the detector's (px).
    pub shift_px: f64,
    /// The quad's shortest side (px).
    pub side_px: f64,
    /// The quad's cells (px), where they are narrowest: its least width across a side (from
    /// the side's line to the opposite side's midpoint) over its cells across. A tag seen
    /// obliquely has cells narrow across its long sides, where the profiles run.
    pub cell_px: f64,
    /// Sides whose edge points bow off a straight line (paper that is not flat), followed to
    /// the corners.
    #[serde(default)]
    pub bowed_sides: u8,
}

/// A line n·x = c with unit normal n.
#[derive(Clone, Copy, Debug)]
struct Line {
    n: Vector2<f64>,
    c: f64,
}

/// Total least squares line through points.
fn fit_line(pts: &[Vector2<f64>]) -> Option<Line> {
    if pts.len() < 3 {
        return None;
    }
    let mean = pts.iter().fold(Vector2::zeros(), |a, p| a + p) / pts.len() as f64;
    let n = scatter_normal(pts.iter().map(|p| p - mean));
    Some(Line { n, c: n.dot(&mean) })
}

/// The unit normal of the total least squares line through points given by their offsets
/// from the line's point: the direction is the scatter's principal eigenvector.
fn scatter_normal(offsets: impl Iterator<Item = Vector2<f64>>) -> Vector2<f64> {
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for d in offsets {
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Vector2::new(-angle.sin(), angle.cos())
}

/// The smallest offset of the light cells' edge points that the grouped line fit acts on (px).
const MIN_GROUP_OFFSET_PX: f64 = 0.1;

/// A line fitted to edge points of which some ("light": in front of a light data cell) may
/// sit `offset` off it along its normal.
#[derive(Clone, Copy, Debug)]
struct GroupedLine {
    line: Line,
    offset: f64,
}

impl GroupedLine {
    fn residual(&self, p: &Vector2<f64>, clean: bool) -> f64 {
        self.line.n.dot(p) - self.line.c - if clean { 0.0 } else { self.offset }
    }
}

/// Total least squares line through clean points and, offset from it by one common amount,
/// the other points: the direction from both groups' scatter about their own means, the
/// line through the clean points' mean. The offset is kept only where the data show it (over
/// three standard errors and [`MIN_GROUP_OFFSET_PX`]); otherwise, and when either group has fewer than 3 points, one
/// line through all points ([`fit_line`]).
fn fit_line_grouped(pts: &[(Vector2<f64>, bool)]) -> Option<GroupedLine> {
    let plain = |pts: &[(Vector2<f64>, bool)]| {
        let all: Vec<Vector2<f64>> = pts.iter().map(|(p, _)| *p).collect();
        fit_line(&all).map(|line| GroupedLine { line, offset: 0.0 })
    };
    let (nc, nl) = pts.iter().fold((0usize, 0usize), |(c, l), (_, clean)| if *clean { (c + 1, l) } else { (c, l + 1) });
    if nc < 3 || nl < 3 {
        return plain(pts);
    }
    let mean = |want: bool| {
        pts.iter().filter(|(_, c)| *c == want).fold(Vector2::zeros(), |a, (p, _)| a + p)
            / if want { nc } else { nl } as f64
    };
    let (mc, ml) = (mean(true), mean(false));
    let n = scatter_normal(pts.iter().map(|(p, clean)| p - if *clean { mc } else { ml }));
    let g = GroupedLine { line: Line { n, c: n.dot(&mc) }, offset: n.dot(&ml) - n.dot(&mc) };
    let ss: f64 = pts.iter().map(|(p, clean)| g.residual(p, *clean).powi(2)).sum();
    let sigma = (ss / (pts.len() as f64 - 3.0).max(1.0)).sqrt();
    let se = sigma * (1.0 / nc as f64 + 1.0 / nl as f64).sqrt();
    // Three standard errors: at two, noise alone (8 gray levels, JPEG) admitted offsets often
    // enough to cost more than the blur's bias they remove (tests/detection.rs). And at least
    // MIN_GROUP_OFFSET_PX: H.264's artefacts along the edges passed 3 standard errors with
    // smaller offsets (R̄ median 1.76° on a clip against 1.48° without the grouped fit).
    if g.offset.abs() > (3.0 * se).max(MIN_GROUP_OFFSET_PX) {
        Some(g)
    } else {
        plain(pts)
    }
}

/// A side's edge points bowed off its line (paper that is not flat: a tag bent about one axis
/// images its sides across the bend as conics): the residuals about the line as
/// a + b·τ + k·τ², τ the distance along the line from the points' mean.
#[derive(Clone, Copy, Debug, Default)]
struct Bow {
    mean_along: f64,
    a: f64,
    b: f64,
    k: f64,
}

impl Bow {
    /// The side's offset from its line at `p`.
    fn offset_at(&self, line: &Line, p: &Vector2<f64>) -> f64 {
        let t = Vector2::new(-line.n.y, line.n.x).dot(p) - self.mean_along;
        self.a + self.b * t + self.k * t * t
    }
}

/// The bow of a side's edge points about `line` when the data show one: a quadratic term over
/// four standard errors whose sag over the points' span is at least [`MIN_SAG_PX`] and that
/// takes at least half of the residuals' sum of squares. None when straight.
fn bow(line: &GroupedLine, pts: &[(Vector2<f64>, bool)]) -> Option<Bow> {
    if pts.len() < MIN_BOW_POINTS {
        return None;
    }
    let tangent = Vector2::new(-line.line.n.y, line.line.n.x);
    let along: Vec<f64> = pts.iter().map(|(p, _)| tangent.dot(p)).collect();
    let mean_along = along.iter().sum::<f64>() / along.len() as f64;
    // (τ, residual about the line) per point; least squares for (a, b, k) on (1, τ, τ²).
    let tr: Vec<(f64, f64)> =
        pts.iter().zip(&along).map(|((p, clean), s)| (s - mean_along, line.residual(p, *clean))).collect();
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atr = nalgebra::Vector3::<f64>::zeros();
    for &(t, r) in &tr {
        let row = nalgebra::Vector3::new(1.0, t, t * t);
        ata += row * row.transpose();
        atr += row * r;
    }
    let inv = ata.try_inverse()?;
    let x = inv * atr;
    let ss: f64 = tr.iter().map(|&(t, r)| (r - x[0] - x[1] * t - x[2] * t * t).powi(2)).sum();
    let ss_line: f64 = tr.iter().map(|&(_, r)| r * r).sum();
    let sigma2 = ss / (pts.len() as f64 - 3.0);
    let se_k = (sigma2 * inv[(2, 2)]).sqrt();
    let half = tr.iter().map(|&(t, _)| t.abs()).fold(0.0, f64::max);
    // A bow that is the residuals' main structure (noise, compression and aliasing leave
    // residuals a parabola explains little of).
    let explains = ss <= 0.5 * ss_line;
    (explains && x[2].abs() > 4.0 * se_k && x[2].abs() * half * half >= MIN_SAG_PX).then_some(Bow {
        mean_along,
        a: x[0],
        b: x[1],
        k: x[2],
    })
}

/// The least edge points on a side for a bow to be looked for: on shorter sides (tags under
/// ~40 px) JPEG's ringing and a lens's own bending are as large as a sheet's, and following
/// them made the photos' corners agree worse with their tags' inner edges.
const MIN_BOW_POINTS: usize = 30;

/// The least sag over a side's points (px) taken for a bow: a flat tag's sides, fitted on
/// renders and through a lens model, bow by up to ~0.1 px (area sampling's and the lens
/// mapping's own patterns); 1 mm of sag on a 0.2 m tag seen at 50 px is ~0.15 px.
const MIN_SAG_PX: f64 = 0.12;

/// The largest edge spread ([`EdgeFit::blur_px`]) at which bowed sides are followed (px).
const MAX_BOW_SPREAD_PX: f64 = 1.2;

/// The cells of a quad where they are narrowest ([`EdgeFit::cell_px`]).
fn narrowest_cell_px(c: &[Vector2<f64>], cells: f64) -> f64 {
    (0..4)
        .map(|i| {
            let (a, b) = (c[i], c[(i + 1) % 4]);
            let far = 0.5 * (c[(i + 2) % 4] + c[(i + 3) % 4]);
            let e = b - a;
            (e.x * (far.y - a.y) - e.y * (far.x - a.x)).abs() / e.norm().max(f64::MIN_POSITIVE)
        })
        .fold(f64::INFINITY, f64::min)
        / cells.max(1.0)
}

/// Where two sides meet, following their bows when they have them (a few fixed-point steps
/// from the lines' intersection: each moves the lines by their sides' offsets there).
fn meet(a: &Line, bow_a: Option<&Bow>, b: &Line, bow_b: Option<&Bow>) -> Option<Vector2<f64>> {
    let mut p = intersect(a, b)?;
    if bow_a.is_none() && bow_b.is_none() {
        return Some(p);
    }
    for _ in 0..5 {
        let shift = |l: &Line, w: Option<&Bow>| Line { n: l.n, c: l.c + w.map_or(0.0, |w| w.offset_at(l, &p)) };
        p = intersect(&shift(a, bow_a), &shift(b, bow_b))?;
    }
    Some(p)
}

fn intersect(a: &Line, b: &Line) -> Option<Vector2<f64>> {
    let det = a.n.x * b.n.y - a.n.y * b.n.x;
    if det.abs() < 1e-9 {
        return None;
    }
    Some(Vector2::new((a.c * b.n.y - b.c * a.n.y) / det, (a.n.x * b.c - b.n.x * a.c) / det))
}

/// One border edge of the quad, from corner `a` to corner `b`.
#[derive(Clone, Copy)]
struct Edge<'a> {
    a: Vector2<f64>,
    b: Vector2<f64>,
    /// The unit normal pointing out of the tag.
    outward: Vector2<f64>,
    /// The edge's image through a lens (points along it), when there is one.
    curve: Option<&'a [Vector2<f64>]>,
    /// The tag's inner dark cells along this edge, as a mask, when known.
    inner_dark: Option<u16>,
}

/// Re-centred: the centroid of the step's differences in a window symmetric about
/// the edge. For an area-sampled step this is the same estimate (summation by
/// parts); for a blurred one the symmetric window keeps the blur's tails of
/// both sides, where the fixed profile cut one of them short.
/// The window widens (by half, up to three times, to at most half a cell) while
/// the step fills it: its differences as large at the window's ends as in its
/// middle and their spread over 0.45 of its reach — a ramp wider than the window,
/// as a tag texture of one texel a cell magnified bilinearly gives. The centroid
/// of a straight ramp cut by a window is the window's centre, wherever the edge
/// is. A Gaussian blur's step tapers within the window and does not widen it,
/// where neighbouring edges would enter.
///
/// `p(k)`: the profile's pixel k; `t_edge`: the first estimate; (dark, bright): the step's
/// levels; `bright_up`: whether the bright side is at larger k; `len`: the side's length;
/// `n_t`: the profile's length. Returns the edge and the step's width (its differences'
/// spread; NaN when no window was measured).
fn recentre(
    p: impl Fn(i64) -> f64,
    mut t_edge: f64,
    (dark, bright): (f64, f64),
    bright_up: bool,
    len: f64,
    n_t: i64,
    cfg: &EdgeRefineConfig,
) -> (f64, f64) {
    let mut width = f64::NAN;
    let mut wv = (cfg.window_fraction * len).clamp(1.5, 6.0);
    let wv_max = wv.max(0.5 * len / cfg.border_cells.max(1.0));
    let sign = if bright_up { 1.0 } else { -1.0 };
    // Three centroid steps at each window, at most three widenings.
    let (mut steps, mut widenings) = (0, 0);
    while steps < 3 {
        steps += 1;
        let (lo, hi) = ((t_edge - wv - 0.5).floor() as i64, (t_edge + wv + 0.5).ceil() as i64);
        if lo < 0 || hi + 1 >= n_t {
            break;
        }
        // The window stops short of the next edge of the other sign on either side (a
        // narrow quiet zone's far edge under blur, a data cell's): symmetrically, so a
        // symmetric step stays centred.
        let opposite = -0.1 * (bright - dark);
        let mut reach = wv;
        for k in lo..=hi {
            let x = k as f64 + 0.5;
            if sign * (p(k + 1) - p(k)) < opposite {
                reach = reach.min((x - t_edge).abs() - 1.0);
            }
        }
        let reach = reach.max(1.0);
        let (mut sw, mut swx, mut swxx) = (0.0, 0.0, 0.0);
        // The differences' mean in the window's middle third and in its outer thirds.
        let (mut mid_d, mut mid_n, mut out_d, mut out_n) = (0.0, 0.0, 0.0, 0.0);
        for k in lo..=hi {
            let x = k as f64 + 0.5;
            let wgt = (reach + 0.5 - (x - t_edge).abs()).clamp(0.0, 1.0);
            if wgt > 0.0 {
                let d = sign * (p(k + 1) - p(k));
                sw += wgt * d;
                swx += wgt * d * x;
                swxx += wgt * d * x * x;
                let r = (x - t_edge).abs() / reach;
                if r <= 1.0 / 3.0 {
                    (mid_d, mid_n) = (mid_d + wgt * d, mid_n + wgt);
                } else if r >= 2.0 / 3.0 {
                    (out_d, out_n) = (out_d + wgt * d, out_n + wgt);
                }
            }
        }
        if sw < 0.5 * (bright - dark) {
            break;
        }
        let next = swx / sw;
        width = (swxx / sw - next * next).max(0.0).sqrt();
        if (next - t_edge).abs() > 1.0 {
            break;
        }
        t_edge = next;
        // Flat: the step rises at the window's ends at least 0.8 as fast as in its
        // middle (a Gaussian the window cuts at ±1.2σ: 0.6 as fast).
        let flat = mid_n > 0.0 && out_n > 0.0 && out_d / out_n > 0.8 * (mid_d / mid_n);
        if reach >= wv && flat && width > 0.45 * reach && wv < wv_max && widenings < 3 {
            wv = (1.5 * wv).min(wv_max);
            (steps, widenings) = (0, widenings + 1);
        }
    }
    (t_edge, width)
}

/// Edge points of the side from `a` to `b` of a dark quad on a bright surround; `outward`
/// is the unit normal pointing away from the quad. Appended to `out`.
///
/// Each profile runs along a pixel row (for a side steeper than 45°) or column (otherwise)
/// across the side, over whole pixels: for an area-sampled straight edge, the pixels of a
/// row strip sum to the strip's bright area, so the distance from the edge to the bright
/// end is Σ (P − dark) / (bright − dark) pixel lengths — exactly, with no interpolation, for
/// any phase of the edge against the grid (and for any symmetric blur). The point found is
/// the edge's crossing at the strip's centre. Which rows (columns) and which pixels of them
/// are used is a whole-pixel choice, so a slightly different initial quad gives the same
/// samples and the same refined corners.
/// `curve`: where the edge is expected between `a` and `b` when it is not straight in the
/// image (a lens bends it), as a polyline from a to b; profiles are centred on it.
fn edge_points(
    img: &GrayImage,
    edge: &Edge,
    cfg: &EdgeRefineConfig,
    out: &mut Vec<(Vector2<f64>, bool)>,
    widths: &mut Vec<f64>,
) {
    let Edge { a, b, outward, curve, inner_dark } = *edge;
    let side = b - a;
    let len = side.norm();
    // rows: t = u along the profile, s = v indexes the profiles; columns: the other way.
    let rows = side.y.abs() >= side.x.abs();
    let t_s = |p: Vector2<f64>| if rows { (p.x, p.y) } else { (p.y, p.x) };
    let ((ta, sa), (tb, sb)) = (t_s(a), t_s(b));
    let (n_t, n_s) = if rows { (img.width as i64, img.height as i64) } else { (img.height as i64, img.width as i64) };
    // The bright side: outside the quad, or inside it for a reversed border.
    let bright_up = (if rows { outward.x > 0.0 } else { outward.y > 0.0 }) != cfg.reversed;
    let half = (cfg.search_fraction * len).round().clamp(2.0, 4.0) as i64;
    let (s0, s1) = (sa + cfg.end_margin * (sb - sa), sa + (1.0 - cfg.end_margin) * (sb - sa));
    let (s_lo, s_hi) = (s0.min(s1).ceil() as i64, s0.max(s1).floor() as i64);
    let w = img.width as usize;
    let px = |t: i64, s: i64| -> f64 {
        let (c, r) = if rows { (t, s) } else { (s, t) };
        img.pixels[r as usize * w + c as usize] as f64
    };
    let cells = cfg.border_cells.round().max(1.0) as i64;
    for sv in s_lo.max(0)..=s_hi.min(n_s - 1) {
        // Clean: the cells just inside the border here are dark (and a third of a cell
        // away from light ones).
        let clean = inner_dark.is_none_or(|dark| {
            let f = (sv as f64 - sa) / (sb - sa) * cells as f64;
            let is_dark = |k: i64| k < 0 || k >= cells || dark & (1 << k) != 0;
            let k = f.floor() as i64;
            let frac = f - k as f64;
            is_dark(k) && !(frac < 0.33 && !is_dark(k - 1)) && !(frac > 0.67 && !is_dark(k + 1))
        });
        let t_line = match curve {
            None => ta + (tb - ta) * (sv as f64 - sa) / (sb - sa),
            // The polyline's crossing of this row (or column).
            Some(poly) => poly
                .windows(2)
                .find_map(|w| {
                    let ((t0, s0), (t1, s1)) = (t_s(w[0]), t_s(w[1]));
                    let sv = sv as f64;
                    ((s0 <= sv && sv <= s1) || (s1 <= sv && sv <= s0)).then(|| {
                        if s1 == s0 {
                            t0
                        } else {
                            t0 + (t1 - t0) * (sv - s0) / (s1 - s0)
                        }
                    })
                })
                .unwrap_or(f64::NAN),
        };
        if !t_line.is_finite() {
            continue;
        }
        let c = t_line.round() as i64;
        let (c0, c1) = (c - half, c + half);
        if c0 < 0 || c1 >= n_t {
            continue;
        }
        let (dark_end, bright_end) = if bright_up { (c0, c1) } else { (c1, c0) };
        let (dark, bright) = (px(dark_end, sv), px(bright_end, sv));
        if bright - dark < cfg.min_contrast {
            continue;
        }
        // A clean step rises through the mid level once, from the dark end to the bright
        // end; profiles with more crossings (clutter, data bits) are dropped.
        let mid = 0.5 * (dark + bright);
        let (mut rising, mut falling, mut sum) = (0, 0, 0.0);
        let mut prev = dark;
        for k in 0..=2 * half {
            let t = if bright_up { c0 + k } else { c1 - k };
            let v = px(t, sv);
            if prev < mid && v >= mid {
                rising += 1;
            } else if prev >= mid && v < mid {
                falling += 1;
            }
            prev = v;
            sum += v - dark;
        }
        if (rising, falling) != (1, 0) {
            continue;
        }
        let bright_len = sum / (bright - dark);
        let mut t_edge = if bright_up { c1 as f64 + 0.5 - bright_len } else { c0 as f64 - 0.5 + bright_len };
        let mut width = f64::NAN;
        if cfg.window_fraction > 0.0 {
            (t_edge, width) = recentre(|k| px(k, sv), t_edge, (dark, bright), bright_up, len, n_t, cfg);
        }
        out.push((if rows { Vector2::new(t_edge, sv as f64) } else { Vector2::new(sv as f64, t_edge) }, clean));
        if width.is_finite() {
            widths.push(width);
        }
    }
}

/// Refines the four corners of a dark-bordered quad (in order around it, as a detector
/// returns them). Returns None when a side has too few clean edge samples or a corner
/// would move more than `max_shift_px`; the caller then keeps the detector's corners.
pub fn refine_quad(img: &GrayImage, corners: &[Point2<f64>; 4], cfg: &EdgeRefineConfig) -> Option<[Point2<f64>; 4]> {
    refine_quad_through(img, corners, cfg, None)
}

/// As [`refine_quad`], for a camera whose lens distorts: the border's edges are straight in
/// ideal pinhole pixels, not in the image, so the edge points are taken along the curves the
/// lens makes of them, mapped to ideal pixels, fitted with lines there and intersected; the
/// corners are returned as seen (where the lens images the intersections).
pub fn refine_quad_through(
    img: &GrayImage,
    corners: &[Point2<f64>; 4],
    cfg: &EdgeRefineConfig,
    camera: Option<&crate::core::camera::Intrinsics>,
) -> Option<[Point2<f64>; 4]> {
    refine_quad_fit(img, corners, cfg, camera).map(|(c, _)| c)
}

/// As [`refine_quad_through`], with how the fits went.
pub fn refine_quad_fit(
    img: &GrayImage,
    corners: &[Point2<f64>; 4],
    cfg: &EdgeRefineConfig,
    camera: Option<&crate::core::camera::Intrinsics>,
) -> Option<([Point2<f64>; 4], EdgeFit)> {
    let c: Vec<Vector2<f64>> = corners.iter().map(|p| p.coords).collect();
    // With a distorting lens: the camera and the corners in its ideal pixels.
    let lens: Option<(&crate::core::camera::Intrinsics, Vec<Vector2<f64>>)> = match camera
        .filter(|c| !c.distortion.is_none())
    {
        Some(cam) => {
            Some((cam, corners.iter().map(|p| cam.ideal_from_seen(p).map(|q| q.coords)).collect::<Option<Vec<_>>>()?))
        }
        None => None,
    };
    let centroid = c.iter().fold(Vector2::zeros(), |a, p| a + p) / 4.0;
    let mut lines = Vec::with_capacity(4);
    let mut bows: Vec<Option<Bow>> = Vec::with_capacity(4);
    let (mut widths, mut ss, mut kept) = (Vec::with_capacity(256), Vec::with_capacity(4), 0usize);
    for i in 0..4 {
        let (a, b) = (c[i], c[(i + 1) % 4]);
        let dir = (b - a).try_normalize(1e-9)?;
        let mut normal = Vector2::new(-dir.y, dir.x);
        if normal.dot(&(0.5 * (a + b) - centroid)) < 0.0 {
            normal = -normal;
        }
        let mut pts = Vec::with_capacity(64);
        let curve: Option<Vec<Vector2<f64>>> = lens.as_ref().map(|(cam, q)| {
            let (qa, qb) = (q[i], q[(i + 1) % 4]);
            let n = ((b - a).norm().ceil() as usize).clamp(2, 4096);
            (0..=n).map(|k| cam.seen_from_ideal(&Point2::from(qa + (qb - qa) * (k as f64 / n as f64))).coords).collect()
        });
        let edge = Edge { a, b, outward: normal, curve: curve.as_deref(), inner_dark: cfg.inner_dark.map(|m| m[i]) };
        edge_points(img, &edge, cfg, &mut pts, &mut widths);
        if let Some((cam, _)) = &lens {
            // Straight in ideal pixels: fit there.
            pts = pts
                .iter()
                .filter_map(|(p, clean)| cam.ideal_from_seen(&Point2::from(*p)).map(|q| (q.coords, *clean)))
                .collect();
        }
        // Profiles are one per pixel row or column: |Δv| or |Δu| of them, whichever is larger.
        let spanned = (b - a).x.abs().max((b - a).y.abs());
        if (pts.len() as f64) < 0.3 * spanned * (1.0 - 2.0 * cfg.end_margin) {
            return None;
        }
        let mut line = fit_line_grouped(&pts)?;
        // One pass of outlier rejection at 3× the median residual (at least 0.1 px).
        let mut res: Vec<f64> = pts.iter().map(|(p, clean)| line.residual(p, *clean).abs()).collect();
        res.sort_by(f64::total_cmp);
        let cut = (3.0 * res[res.len() / 2]).max(0.1);
        pts.retain(|(p, clean)| line.residual(p, *clean).abs() <= cut);
        line = fit_line_grouped(&pts)?;
        let bowed = bow(&line, &pts);
        // The side's residuals about its line, and about its bow when it has one: which of
        // them counts is known once the bows' gate below has been passed.
        let about = |w: Option<&Bow>| -> f64 {
            pts.iter()
                .map(|(p, clean)| (line.residual(p, *clean) - w.map_or(0.0, |w| w.offset_at(&line.line, p))).powi(2))
                .sum()
        };
        ss.push((about(None), bowed.as_ref().map(|w| about(Some(w)))));
        kept += pts.len();
        lines.push(line.line);
        bows.push(bowed);
    }
    widths.sort_by(f64::total_cmp);
    let spread = widths.get(widths.len() / 2).copied().unwrap_or(f64::NAN);
    // Bows are followed on edges whose profiles stay within one edge: a spread over 1.2 px
    // mixes in the next cells' edges, whose pattern a parabola half explains (the study:
    // bilinear textures, σ 2.5 px blur).
    if !(spread <= MAX_BOW_SPREAD_PX) {
        bows.iter_mut().for_each(|b| *b = None);
    }
    // The residuals about what the corners are made of: the bow where it is followed.
    let ss: f64 =
        ss.iter().zip(&bows).map(|(&(line, bowed), b)| if b.is_some() { bowed.unwrap_or(line) } else { line }).sum();
    let sides: Vec<f64> = (0..4).map(|i| (c[(i + 1) % 4] - c[i]).norm()).collect();
    let mut fit = EdgeFit {
        residual_px: (ss / kept.max(1) as f64).sqrt(),
        blur_px: spread,
        points: kept,
        shift_px: 0.0,
        side_px: sides.iter().copied().fold(f64::INFINITY, f64::min),
        cell_px: narrowest_cell_px(&c, cfg.border_cells),
        bowed_sides: bows.iter().filter(|b| b.is_some()).count() as u8,
    };
    let mut out = *corners;
    for i in 0..4 {
        // Corner i joins side i − 1 (from corner i − 1) and side i (to corner i + 1).
        let (j, k) = ((i + 3) % 4, i);
        let p = meet(&lines[j], bows[j].as_ref(), &lines[k], bows[k].as_ref())?;
        let p = match &lens {
            Some((cam, _)) => cam.seen_from_ideal(&Point2::from(p)).coords,
            None => p,
        };
        if (p - c[i]).norm() > cfg.max_shift_px || !p.iter().all(|x| x.is_finite()) {
            return None;
        }
        fit.shift_px = fit.shift_px.max((p - c[i]).norm());
        out[i] = Point2::from(p);
    }
    Some((out, fit))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A w × w image of `shade` (gray level at a point), each pixel the mean over n × n
    /// points of it (area sampling).
    fn area_sampled(w: u32, n: u32, shade: impl Fn(f64, f64) -> f64) -> GrayImage {
        let mut img = GrayImage::new(w, w, 0);
        for r in 0..w {
            for col in 0..w {
                let mut acc = 0.0;
                for j in 0..n {
                    for i in 0..n {
                        let x = col as f64 - 0.5 + (i as f64 + 0.5) / n as f64;
                        let y = r as f64 - 0.5 + (j as f64 + 0.5) / n as f64;
                        acc += shade(x, y);
                    }
                }
                img.pixels[(r * w + col) as usize] = (acc / (n * n) as f64).round() as u8;
            }
        }
        img
    }

    /// An area-sampled dark square (corners given) on a bright background.
    fn square_image(w: u32, quad: &[Vector2<f64>; 4]) -> GrayImage {
        let inside = |x: f64, y: f64| {
            (0..4).all(|i| {
                let (a, b) = (quad[i], quad[(i + 1) % 4]);
                (b.x - a.x) * (y - a.y) - (b.y - a.y) * (x - a.x) <= 0.0
            })
        };
        area_sampled(w, 16, |x, y| if inside(x, y) { 20.0 } else { 230.0 })
    }

    #[test]
    fn recovers_corners_of_a_rotated_square_from_perturbed_guesses() {
        let quad =
            [Vector2::new(30.3, 20.7), Vector2::new(22.1, 70.2), Vector2::new(71.6, 78.45), Vector2::new(79.9, 28.9)];
        let img = square_image(100, &quad);
        let guess = [
            Point2::new(quad[0].x + 0.4, quad[0].y - 0.3),
            Point2::new(quad[1].x - 0.35, quad[1].y + 0.2),
            Point2::new(quad[2].x + 0.3, quad[2].y + 0.4),
            Point2::new(quad[3].x - 0.2, quad[3].y - 0.45),
        ];
        let out = refine_quad(&img, &guess, &EdgeRefineConfig::default()).expect("refined");
        for i in 0..4 {
            let e = (out[i].coords - quad[i]).norm();
            assert!(e < 0.05, "corner {i} off by {e} px");
        }
    }

    /// A dark square whose edges are linear ramps `ramp` px wide (a texture of one texel a
    /// cell, magnified with bilinear interpolation), area-sampled.
    fn ramp_square_image(w: u32, quad: &[Vector2<f64>; 4], ramp: f64) -> GrayImage {
        // The signed distance inside the quad's nearest side (positive inside).
        let depth = |x: f64, y: f64| {
            (0..4)
                .map(|i| {
                    let (a, b) = (quad[i], quad[(i + 1) % 4]);
                    let e = b - a;
                    -(e.x * (y - a.y) - e.y * (x - a.x)) / e.norm()
                })
                .fold(f64::INFINITY, f64::min)
        };
        area_sampled(w, 8, |x, y| 230.0 - 210.0 * (0.5 + depth(x, y) / ramp).clamp(0.0, 1.0))
    }

    #[test]
    fn finds_an_edge_that_ramps_wider_than_the_window() {
        // A 5-cell quad (tagStandard41h12's) of ~50 px, its edges ramps of a cell (10 px):
        // the first window (±3 px) sees a straight ramp, whose centroid is the window's
        // centre wherever it is; widened to half a cell it sees the whole step.
        let quad =
            [Vector2::new(30.3, 25.7), Vector2::new(27.1, 75.2), Vector2::new(76.6, 78.45), Vector2::new(79.9, 28.9)];
        let img = ramp_square_image(110, &quad, 10.0);
        let guess = [
            Point2::new(quad[0].x + 0.5, quad[0].y - 0.4),
            Point2::new(quad[1].x - 0.45, quad[1].y + 0.3),
            Point2::new(quad[2].x + 0.4, quad[2].y + 0.5),
            Point2::new(quad[3].x - 0.3, quad[3].y - 0.5),
        ];
        let cfg = EdgeRefineConfig { border_cells: 5.0, ..Default::default() };
        let out = refine_quad(&img, &guess, &cfg).expect("refined");
        for i in 0..4 {
            let e = (out[i].coords - quad[i]).norm();
            assert!(e < 0.1, "corner {i} off by {e} px (guessed {} px off)", (guess[i].coords - quad[i]).norm());
        }
    }

    #[test]
    fn cells_are_measured_where_the_tag_is_narrowest() {
        // Seen obliquely: 45 px tall, 21 px wide, sheared — its cells are narrow across the
        // long sides, whatever the mean side says.
        let q = [Vector2::new(0.0, 0.0), Vector2::new(2.0, 45.0), Vector2::new(23.0, 47.0), Vector2::new(21.0, 2.0)];
        // Across the long sides: 20.89 px (from the side (0, 0)–(2, 45) to (22, 24.5)), 8 cells;
        // the mean side (33 px) would say 4.1 px.
        let c = narrowest_cell_px(&q, 8.0);
        assert!((c - 20.89 / 8.0).abs() < 0.002, "{c} px");
        let square =
            [Vector2::new(0.0, 0.0), Vector2::new(0.0, 40.0), Vector2::new(40.0, 40.0), Vector2::new(40.0, 0.0)];
        assert!((narrowest_cell_px(&square, 8.0) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn declines_a_flat_image() {
        let img = GrayImage::new(50, 50, 128);
        let q = [Point2::new(10.0, 10.0), Point2::new(10.0, 40.0), Point2::new(40.0, 40.0), Point2::new(40.0, 10.0)];
        assert!(refine_quad(&img, &q, &EdgeRefineConfig::default()).is_none());
    }
}
