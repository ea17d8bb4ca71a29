//! Sub-pixel refinement of a tag's four outer corners by fitting straight lines to its
//! border edges.
//!
//! The detector's corners come from a quad fitted to a segmented outline; each side of a
//! tag's black border, though, is a straight edge tens of pixels long (a pinhole camera maps
//! lines to lines). Sampling that edge at every pixel along the side, locating it on each
//! intensity profile across the side (by the area between the profile and the dark level,
//! which is unbiased for an area-sampled or symmetrically blurred step),
//! fitting a line by total least squares and intersecting neighbouring lines averages the
//! localization noise of some 40 samples per side at the paper's scale. Rotation from the
//! homography of a small target is very sensitive to corner noise (NOTES.md), so this matters.
//!
//! Never touches: I/O, OpenCV, AprilTag, Rerun.

use nalgebra::{Point2, Vector2};

use crate::image::GrayImage;

/// How the edges are sampled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeRefineConfig {
    /// Half-length of each profile across the edge, as a fraction of the side length
    /// (clamped to [1, 4] px): well inside the tag's one-cell black border and quiet zone.
    pub search_fraction: f64,
    /// Fraction of each side left out at both ends (the corners' own neighbourhoods).
    pub end_margin: f64,
    /// Least dark-to-bright step, in gray levels, for a profile to count.
    pub min_contrast: f64,
    /// A refined corner further than this from the detector's is rejected (pixels).
    pub max_shift_px: f64,
}

impl Default for EdgeRefineConfig {
    fn default() -> Self {
        Self { search_fraction: 0.05, end_margin: 0.12, min_contrast: 30.0, max_shift_px: 1.5 }
    }
}

/// Bilinear intensity at (u, v), pixel centres at integers; None outside the image.
fn bilinear(img: &GrayImage, u: f64, v: f64) -> Option<f64> {
    let (w, h) = (img.width as f64, img.height as f64);
    if !(u >= 0.0 && v >= 0.0 && u <= w - 1.0 && v <= h - 1.0) {
        return None;
    }
    let (c0, r0) = (u.floor() as u32, v.floor() as u32);
    let (c1, r1) = ((c0 + 1).min(img.width - 1), (r0 + 1).min(img.height - 1));
    let (fu, fv) = (u - c0 as f64, v - r0 as f64);
    let g = |c, r| img.get(c, r) as f64;
    Some((1.0 - fv) * ((1.0 - fu) * g(c0, r0) + fu * g(c1, r0)) + fv * ((1.0 - fu) * g(c0, r1) + fu * g(c1, r1)))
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
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in pts {
        let d = p - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    // Direction = principal eigenvector of the scatter; the normal is perpendicular.
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let n = Vector2::new(-angle.sin(), angle.cos());
    Some(Line { n, c: n.dot(&mean) })
}

fn intersect(a: &Line, b: &Line) -> Option<Vector2<f64>> {
    let det = a.n.x * b.n.y - a.n.y * b.n.x;
    if det.abs() < 1e-9 {
        return None;
    }
    Some(Vector2::new((a.c * b.n.y - b.c * a.n.y) / det, (a.n.x * b.c - b.n.x * a.c) / det))
}

/// Edge points of the side from `a` to `b` of a dark quad on a bright surround; `outward`
/// is the unit normal pointing away from the quad.
fn edge_points(img: &GrayImage, a: Vector2<f64>, b: Vector2<f64>, outward: Vector2<f64>, cfg: &EdgeRefineConfig) -> Vec<Vector2<f64>> {
    let side = b - a;
    let len = side.norm();
    let dir = side / len;
    let half = (cfg.search_fraction * len).clamp(1.0, 4.0);
    // Fine steps: the trapezoid rule on the interpolated profile errs at the kinks of the
    // bilinear interpolant (pixel centres), by O(step²).
    let step = 0.0625;
    let n_prof = (2.0 * half / step).round() as usize + 1;
    let mut out = Vec::new();
    let mut t = cfg.end_margin * len;
    let mut profile = vec![0.0; n_prof];
    while t <= (1.0 - cfg.end_margin) * len {
        let base = a + dir * t;
        t += 1.0;
        let mut ok = true;
        for (k, p) in profile.iter_mut().enumerate() {
            let s = -half + k as f64 * step;
            let q = base + outward * s;
            match bilinear(img, q.x, q.y) {
                Some(v) => *p = v,
                None => {
                    ok = false;
                    break;
                }
            }
        }
        if !ok {
            continue;
        }
        // Plateaus: the first and last eighth of a pixel of the profile.
        let dark = profile[0].min(profile[1]).min(profile[2]);
        let bright = profile[n_prof - 1].max(profile[n_prof - 2]).max(profile[n_prof - 3]);
        if bright - dark < cfg.min_contrast {
            continue;
        }
        let mid = 0.5 * (dark + bright);
        // A clean step crosses the mid level exactly once, upwards; profiles with more
        // crossings (clutter, data bits) are dropped.
        let (mut rising, mut falling) = (0, 0);
        for w in profile.windows(2) {
            let (p0, p1) = (w[0] - mid, w[1] - mid);
            if p0 < 0.0 && p1 >= 0.0 {
                rising += 1;
            } else if p0 >= 0.0 && p1 < 0.0 {
                falling += 1;
            }
        }
        if (rising, falling) == (1, 0) {
            // Where the edge is: the area estimator. For a step from `dark` (s < s*) to
            // `bright` over [−half, half], ∫ (v − dark) ds = (bright − dark)(half − s*), for
            // any symmetric blur, pixel-area sampling included. (The mid-level crossing of
            // interpolated pixel values is biased by up to ~0.1 px with the edge's phase
            // against the pixel grid, which does not average out along an edge close to a
            // pixel axis or a diagonal.)
            let area: f64 = profile.windows(2).map(|w| 0.5 * (w[0] + w[1] - 2.0 * dark) * step).sum();
            let s = half - area / (bright - dark);
            out.push(base + outward * s);
        }
    }
    out
}

/// Refines the four corners of a dark-bordered quad (in order around it, as a detector
/// returns them). Returns None when a side has too few clean edge samples or a corner
/// would move more than `max_shift_px`; the caller then keeps the detector's corners.
pub fn refine_quad(img: &GrayImage, corners: &[Point2<f64>; 4], cfg: &EdgeRefineConfig) -> Option<[Point2<f64>; 4]> {
    let c: Vec<Vector2<f64>> = corners.iter().map(|p| p.coords).collect();
    let centroid = c.iter().fold(Vector2::zeros(), |a, p| a + p) / 4.0;
    let mut lines = Vec::with_capacity(4);
    for i in 0..4 {
        let (a, b) = (c[i], c[(i + 1) % 4]);
        let dir = (b - a).try_normalize(1e-9)?;
        let mut normal = Vector2::new(-dir.y, dir.x);
        if normal.dot(&(0.5 * (a + b) - centroid)) < 0.0 {
            normal = -normal;
        }
        let pts = edge_points(img, a, b, normal, cfg);
        if (pts.len() as f64) < 0.3 * (b - a).norm() * (1.0 - 2.0 * cfg.end_margin) {
            return None;
        }
        let mut line = fit_line(&pts)?;
        // One pass of outlier rejection at 3× the median residual (at least 0.1 px).
        let mut res: Vec<f64> = pts.iter().map(|p| (line.n.dot(p) - line.c).abs()).collect();
        res.sort_by(f64::total_cmp);
        let cut = (3.0 * res[res.len() / 2]).max(0.1);
        let kept: Vec<Vector2<f64>> = pts.into_iter().filter(|p| (line.n.dot(p) - line.c).abs() <= cut).collect();
        line = fit_line(&kept)?;
        lines.push(line);
    }
    let mut out = *corners;
    for i in 0..4 {
        // Corner i joins side i − 1 (from corner i − 1) and side i (to corner i + 1).
        let p = intersect(&lines[(i + 3) % 4], &lines[i])?;
        if (p - c[i]).norm() > cfg.max_shift_px || !p.iter().all(|x| x.is_finite()) {
            return None;
        }
        out[i] = Point2::from(p);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An area-sampled dark square (corners given) on a bright background.
    fn square_image(w: u32, quad: &[Vector2<f64>; 4]) -> GrayImage {
        let inside = |x: f64, y: f64| {
            (0..4).all(|i| {
                let (a, b) = (quad[i], quad[(i + 1) % 4]);
                (b.x - a.x) * (y - a.y) - (b.y - a.y) * (x - a.x) <= 0.0
            })
        };
        let mut img = GrayImage::new(w, w, 0);
        let n = 16;
        for r in 0..w {
            for col in 0..w {
                let mut acc = 0.0;
                for j in 0..n {
                    for i in 0..n {
                        let x = col as f64 - 0.5 + (i as f64 + 0.5) / n as f64;
                        let y = r as f64 - 0.5 + (j as f64 + 0.5) / n as f64;
                        acc += if inside(x, y) { 20.0 } else { 230.0 };
                    }
                }
                img.pixels[(r * w + col) as usize] = (acc / (n * n) as f64).round() as u8;
            }
        }
        img
    }

    #[test]
    fn recovers_corners_of_a_rotated_square_from_perturbed_guesses() {
        let quad = [Vector2::new(30.3, 20.7), Vector2::new(22.1, 70.2), Vector2::new(71.6, 78.45), Vector2::new(79.9, 28.9)];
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

    #[test]
    fn declines_a_flat_image() {
        let img = GrayImage::new(50, 50, 128);
        let q = [Point2::new(10.0, 10.0), Point2::new(10.0, 40.0), Point2::new(40.0, 40.0), Point2::new(40.0, 10.0)];
        assert!(refine_quad(&img, &q, &EdgeRefineConfig::default()).is_none());
    }
}
