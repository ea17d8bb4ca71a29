//! A check of corners that needs no truth (real photographs): the inner edges of a tag's
//! border ring as its corners' homography predicts them, against the image's own. Used by
//! `vsbench photos` and `scripts/corners_photos.sh`; not on the command's path.

use nalgebra::{Point2, Vector2};

use crate::vision::image::GrayImage;

/// A check of a tag's corners that needs no truth: where the homography of its four corners
/// puts the inner edges of its border ring (the ring's boundary with every inner cell of the
/// other shade), against where the image has them. Per such cell, the signed distance (px)
/// along the edge's normal from the predicted edge to the image's mid-level crossing (the
/// level half-way between the two cells' centres). `cells` is the tag's bitmap (`total`
/// cells across, row-major, < 128 dark), the quad `quad` cells across centred in it, and
/// `corners` s_1..s_4 (the quad's bottom-right, top-right, top-left, bottom-left in the
/// printed tag). Errors in the corners show as offsets; a perfect set leaves the image's own
/// noise and blur.
pub fn inner_edge_offsets(
    img: &GrayImage,
    corners: &[Point2<f64>; 4],
    cells: &[u8],
    total: usize,
    quad: usize,
) -> Vec<f64> {
    if quad < 4 || quad > total || (total - quad) % 2 != 0 || cells.len() != total * total {
        return Vec::new();
    }
    let o = ((total - quad) / 2) as f64;
    let w = quad as f64;
    let plane = [Point2::new(o + w, o + w), Point2::new(o + w, o), Point2::new(o, o), Point2::new(o, o + w)];
    let Ok(h) = crate::core::geometry::homography::estimate(&plane, corners) else { return Vec::new() };
    let map = |x: f64, y: f64| crate::core::geometry::homography::apply(&h, &Point2::new(x, y)).coords;
    let dark = |r: usize, c: usize| cells[r * total + c] < 128;
    let sample = |p: Vector2<f64>| -> Option<f64> {
        let (x, y) = (p.x, p.y);
        if !(x >= 0.0 && y >= 0.0 && x < img.width as f64 - 1.0 && y < img.height as f64 - 1.0) {
            return None;
        }
        let (c, r) = (x.floor() as u32, y.floor() as u32);
        let (fx, fy) = (x - c as f64, y - r as f64);
        let g = |c: u32, r: u32| img.get(c, r) as f64;
        Some(
            (1.0 - fy) * ((1.0 - fx) * g(c, r) + fx * g(c + 1, r))
                + fy * ((1.0 - fx) * g(c, r + 1) + fx * g(c + 1, r + 1)),
        )
    };
    let (q0, q1) = (o as usize, o as usize + quad - 1);
    let mut out = Vec::new();
    // (ring cell, inner cell, the boundary's point in cell coordinates, the normal's direction
    // in cell coordinates from the ring into the inner cell).
    let mut edges = Vec::new();
    for k in q0 + 1..q1 {
        let y = k as f64 + 0.5;
        edges.push(((k, q1), (k, q1 - 1), (q1 as f64, y), (-1.0, 0.0)));
        edges.push(((k, q0), (k, q0 + 1), (q0 as f64 + 1.0, y), (1.0, 0.0)));
        edges.push(((q0, k), (q0 + 1, k), (y, q0 as f64 + 1.0), (0.0, 1.0)));
        edges.push(((q1, k), (q1 - 1, k), (y, q1 as f64), (0.0, -1.0)));
    }
    for ((rr, rc), (ir, ic), (bx, by), (dx, dy)) in edges {
        if dark(rr, rc) == dark(ir, ic) {
            continue;
        }
        let p = map(bx, by);
        let (ring, inner) = (map(bx - 0.5 * dx, by - 0.5 * dy), map(bx + 0.5 * dx, by + 0.5 * dy));
        let across = inner - ring;
        let Some(n) = across.try_normalize(1e-9) else { continue };
        let reach = 0.5 * across.norm();
        let (Some(a), Some(b)) = (sample(p - n * reach), sample(p + n * reach)) else { continue };
        if (a - b).abs() < 20.0 {
            continue;
        }
        let mid = 0.5 * (a + b);
        // The crossing of the mid level nearest the prediction, by 0.05 px steps.
        let steps = (reach / 0.05).ceil() as i64;
        let mut best: Option<f64> = None;
        let mut prev: Option<(f64, f64)> = None;
        for s in -steps..=steps {
            let t = s as f64 * reach / steps as f64;
            let Some(v) = sample(p + n * t) else { continue };
            if let Some((tp, vp)) = prev {
                if (vp - mid) * (v - mid) <= 0.0 && vp != v {
                    let tc = tp + (t - tp) * (mid - vp) / (v - vp);
                    if best.is_none_or(|b| tc.abs() < b.abs()) {
                        best = Some(tc);
                    }
                }
            }
            prev = Some((t, v));
        }
        if let Some(t) = best {
            out.push(t);
        }
    }
    out
}
