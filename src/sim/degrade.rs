//! Images formed the ways real ones are (the corner study, docs/corners.md): a printed tag (ink spread, paper
//! that is not flat) seen by a pinhole camera, sampled by area (a sensor's pixels) or by a
//! renderer's bilinear texture lookup, then the optics (a Gaussian PSF, optionally smeared to
//! one side), the sensor (vignetting, a Bayer mosaic demosaicked bilinearly, shot and read
//! noise) and quantisation. JPEG is the caller's (it needs an encoder).
//!
//! Every degradation is a plain function of the image, so that a study can take one axis at a
//! time. The truth that goes with an image is [`Print::corners_in_image`]: the printed
//! border's corners, through the same geometry (and moved by the PSF's centroid).
//!
//! Never touches: OpenCV, AprilTag, Rerun, files.

use nalgebra::{Isometry3, Point2, Point3, Vector2};

use crate::core::camera::Intrinsics;
use crate::core::rng::Rng;
use crate::vision::image::{GrayImage, TagBitmap};

/// A tag as printed and mounted.
#[derive(Clone, Debug)]
pub struct Print {
    pub bitmap: TagBitmap,
    /// Edge of the border square as designed (metres).
    pub border_m: f64,
    /// Ink spread: every dark region grows by this fraction of a cell on each side.
    pub ink_spread_cells: f64,
    /// The paper bent about the target's y axis into a cylinder of this curvature (1/m):
    /// z = κ x² / 2 in the target frame (0: flat).
    pub curvature_per_m: f64,
    /// Gray level of the paper and of the ink.
    pub paper: f64,
    pub ink: f64,
    /// Paper beyond the bitmap (cells; tag36h11's bitmap has its white margin, a
    /// tagStandard41h12 needs one), then this surround.
    pub margin_cells: f64,
    pub surround: f64,
}

/// How a pixel's value is taken from the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sampling {
    /// The mean over n × n points of the pixel (a sensor's pixel).
    Area(u32),
    /// The scene at the pixel's centre, the bitmap looked up as a texture of one texel per
    /// cell with bilinear interpolation: a small tag image magnified by a renderer's texture
    /// lookup, as simulators do with a tag PNG (ViSP's benchmark images are not this: their
    /// texture is finer than the pixels and their edges sharp).
    BilinearTexture,
}

impl Print {
    /// A flat print of `bitmap` with its border square `border_m` across: gray 235 paper, 25
    /// ink, a one-cell white margin (tag36h11's bitmap has its own; others get one), a 128 gray
    /// surround.
    pub fn tag(bitmap: TagBitmap, border_m: f64) -> Self {
        let n = bitmap.total_width as usize;
        let margin = if bitmap.cells.iter().take(n).all(|&c| c >= 128) { 0.0 } else { 1.0 };
        Print {
            bitmap,
            border_m,
            ink_spread_cells: 0.0,
            curvature_per_m: 0.0,
            margin_cells: margin,
            paper: 235.0,
            ink: 25.0,
            surround: 128.0,
        }
    }

    fn cell_m(&self) -> f64 {
        self.border_m / self.bitmap.width_at_border as f64
    }

    /// The target-frame point of the paper at plane coordinates (x, y).
    fn surface(&self, x: f64, y: f64) -> Point3<f64> {
        Point3::new(x, y, 0.5 * self.curvature_per_m * x * x)
    }

    /// The printed border square's corners (ink spread included), projected.
    pub fn corners_in_image(&self, camera: &Intrinsics, pose: &Isometry3<f64>) -> Option<[Point2<f64>; 4]> {
        // Ink grows a dark quad outwards, a light one (in a dark ring) inwards.
        let (n, w) = (self.bitmap.total_width as usize, self.bitmap.width_at_border as usize);
        let o = (n - w.min(n)) / 2;
        let grow = if self.bitmap.cells[o * n + o] < 128 { 1.0 } else { -1.0 };
        let h = self.border_m / 2.0 + grow * self.ink_spread_cells * self.cell_m();
        let mut out = [Point2::origin(); 4];
        for (k, (sx, sy)) in [(1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0)].iter().enumerate() {
            out[k] = camera.project(&(pose * self.surface(sx * h, sy * h)).coords)?;
        }
        Some(out)
    }

    /// The printed gray level at plane point (x, y) (metres), sharp.
    fn printed(&self, x: f64, y: f64) -> f64 {
        let cell = self.cell_m();
        let n = self.bitmap.total_width as i64;
        let half = cell * n as f64 / 2.0;
        let dark = |row: i64, col: i64| {
            (0..n).contains(&row) && (0..n).contains(&col) && self.bitmap.cells[(row * n + col) as usize] < 128
        };
        let (fc, fr) = ((x + half) / cell, (half - y) / cell);
        let m = self.margin_cells;
        if !(fc >= -m && fc <= n as f64 + m && fr >= -m && fr <= n as f64 + m) {
            return self.surround;
        }
        let (col, row) = (fc.floor() as i64, fr.floor() as i64);
        if dark(row, col) {
            return self.ink;
        }
        let s = self.ink_spread_cells;
        if s > 0.0 {
            // Within s of a dark neighbour (the dilation of the dark cells by a square).
            let (u, v) = (fc - col as f64, fr - row as f64);
            for dr in -1..=1i64 {
                for dc in -1..=1i64 {
                    if (dr, dc) == (0, 0) || !dark(row + dr, col + dc) {
                        continue;
                    }
                    let gap_u = match dc {
                        -1 => u,
                        1 => 1.0 - u,
                        _ => 0.0,
                    };
                    let gap_v = match dr {
                        -1 => v,
                        1 => 1.0 - v,
                        _ => 0.0,
                    };
                    if gap_u <= s && gap_v <= s {
                        return self.ink;
                    }
                }
            }
        }
        self.paper
    }

    /// The bitmap as a texture of one texel per cell (texel centres at cell centres, a white
    /// margin, then the surround), interpolated bilinearly at plane point (x, y).
    fn texture(&self, x: f64, y: f64) -> f64 {
        let cell = self.cell_m();
        let n = self.bitmap.total_width as i64;
        let half = cell * n as f64 / 2.0;
        let (fc, fr) = ((x + half) / cell - 0.5, (half - y) / cell - 0.5);
        let m = self.margin_cells.round() as i64;
        let texel = |row: i64, col: i64| {
            if (0..n).contains(&row) && (0..n).contains(&col) {
                if self.bitmap.cells[(row * n + col) as usize] < 128 {
                    self.ink
                } else {
                    self.paper
                }
            } else if (-m..n + m).contains(&row) && (-m..n + m).contains(&col) {
                self.paper
            } else {
                self.surround
            }
        };
        let (c0, r0) = (fc.floor(), fr.floor());
        let (a, b) = (fc - c0, fr - r0);
        let (c0, r0) = (c0 as i64, r0 as i64);
        (1.0 - b) * ((1.0 - a) * texel(r0, c0) + a * texel(r0, c0 + 1))
            + b * ((1.0 - a) * texel(r0 + 1, c0) + a * texel(r0 + 1, c0 + 1))
    }

    /// The plane point (x, y) seen at pixel (u, v) (None off the paper's side facing the
    /// camera): exact for flat paper, a few Newton steps from it on bent paper.
    fn plane_at(&self, camera: &Intrinsics, pose: &Isometry3<f64>, u: f64, v: f64) -> Option<(f64, f64)> {
        let r = pose.rotation.to_rotation_matrix();
        let t = pose.translation.vector;
        let hp = camera.matrix()
            * nalgebra::Matrix3::from_columns(&[
                r.matrix().column(0).into_owned(),
                r.matrix().column(1).into_owned(),
                t,
            ]);
        let q = hp.try_inverse()? * nalgebra::Vector3::new(u, v, 1.0);
        if q.z.abs() < 1e-15 {
            return None;
        }
        let (mut x, mut y) = (q.x / q.z, q.y / q.z);
        if self.curvature_per_m != 0.0 {
            let at = |x: f64, y: f64| camera.project(&(pose * self.surface(x, y)).coords).map(|p| p.coords);
            for _ in 0..4 {
                let p = at(x, y)?;
                let e = 1e-6;
                let jx = (at(x + e, y)? - p) / e;
                let jy = (at(x, y + e)? - p) / e;
                let j = nalgebra::Matrix2::from_columns(&[jx, jy]);
                let d = j.try_inverse()? * (Vector2::new(u, v) - p);
                x += d.x;
                y += d.y;
                if d.norm() < 1e-9 {
                    break;
                }
            }
        }
        // The side facing the camera: the ray meets the plane in front of it.
        let pc = pose * self.surface(x, y);
        (pc.z > 0.0).then_some((x, y))
    }

    /// The image of the print, before optics and sensor (values 0–255, unquantised).
    pub fn render(&self, camera: &Intrinsics, pose: &Isometry3<f64>, sampling: Sampling) -> Vec<f32> {
        let (w, h) = (camera.width_px as usize, camera.height_px as usize);
        let mut out = vec![self.surround as f32; w * h];
        // Only the pixels round the print (its bitmap and margin) differ from the surround.
        let cell = self.cell_m();
        let reach = cell * (self.bitmap.total_width as f64 / 2.0 + self.margin_cells + 1.0);
        let mut bb = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (sx, sy) in [(1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0)] {
            let Some(p) = camera.project(&(pose * self.surface(sx * reach, sy * reach)).coords) else {
                return out;
            };
            bb = (bb.0.min(p.x), bb.1.min(p.y), bb.2.max(p.x), bb.3.max(p.y));
        }
        let c0 = (bb.0.floor() as i64 - 2).clamp(0, w as i64) as usize;
        let r0 = (bb.1.floor() as i64 - 2).clamp(0, h as i64) as usize;
        let c1 = (bb.2.ceil() as i64 + 3).clamp(0, w as i64) as usize;
        let r1 = (bb.3.ceil() as i64 + 3).clamp(0, h as i64) as usize;
        for row in r0..r1 {
            for col in c0..c1 {
                let value = match sampling {
                    Sampling::BilinearTexture => match self.plane_at(camera, pose, col as f64, row as f64) {
                        Some((x, y)) => self.texture(x, y),
                        None => self.surround,
                    },
                    Sampling::Area(n) => {
                        let n = n.max(1);
                        let mut acc = 0.0;
                        for j in 0..n {
                            for i in 0..n {
                                let u = col as f64 - 0.5 + (i as f64 + 0.5) / n as f64;
                                let v = row as f64 - 0.5 + (j as f64 + 0.5) / n as f64;
                                acc += match self.plane_at(camera, pose, u, v) {
                                    Some((x, y)) => self.printed(x, y),
                                    None => self.surround,
                                };
                            }
                        }
                        acc / (n * n) as f64
                    }
                };
                out[row * w + col] = value as f32;
            }
        }
        out
    }
}

/// The study's camera: 640×480, f = 700 px (ViSP's AprilTag test camera), the principal
/// point at the centre.
pub fn study_camera() -> Intrinsics {
    Intrinsics {
        fu_px: 700.0,
        fv_px: 700.0,
        u0_px: 319.5,
        v0_px: 239.5,
        width_px: 640,
        height_px: 480,
        ..Intrinsics::paper()
    }
}

/// A random pose of a tag whose border square, `border_m` across, is about `side_px` across in
/// `camera`: tilted up to `max_tilt_rad` about an axis in its plane, turned anywhere about its
/// normal, facing the camera, its centre within ±150 × ±100 px of the principal point.
pub fn random_pose(
    rng: &mut Rng,
    camera: &Intrinsics,
    border_m: f64,
    side_px: f64,
    max_tilt_rad: f64,
) -> Isometry3<f64> {
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    let axis = Vector3::new(rng.normal(), rng.normal(), 0.0).normalize();
    let tilt = UnitQuaternion::from_scaled_axis(axis * rng.range(0.0, max_tilt_rad));
    let turn = UnitQuaternion::from_scaled_axis(Vector3::z() * rng.range(0.0, std::f64::consts::TAU));
    let z = camera.fu_px * border_m / side_px;
    let (u, v) = (rng.range(-150.0, 150.0), rng.range(-100.0, 100.0));
    Isometry3::from_parts(
        Translation3::new(u * z / camera.fu_px, v * z / camera.fv_px, z),
        // Facing the camera: the target's z axis towards it (its y up in the image).
        tilt * turn * UnitQuaternion::from_scaled_axis(Vector3::x() * std::f64::consts::PI),
    )
}

/// A point spread function: a Gaussian of σ px, smeared `streak_px` along +u (a one-sided
/// box; 0: none) — a PSF whose centroid is off the pixel it belongs to.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Psf {
    pub sigma_px: f64,
    pub streak_px: f64,
}

impl Psf {
    /// Where the PSF moves a point's image (its centroid), px.
    pub fn centroid(&self) -> Vector2<f64> {
        Vector2::new(self.streak_px / 2.0, 0.0)
    }

    /// Convolves the image with the PSF (borders clamped).
    pub fn apply(&self, buf: &mut [f32], w: usize, h: usize) {
        if self.sigma_px > 0.0 {
            crate::sim::render::gaussian_blur(buf, w, h, self.sigma_px);
        }
        if self.streak_px > 0.0 {
            // Box from 0 to L along +u: each output pixel averages the scene at u − s,
            // s ∈ [0, L] (the image of a point spread towards +u), by linear interpolation.
            let steps = (self.streak_px * 8.0).ceil().max(1.0) as usize;
            let src = buf.to_vec();
            for r in 0..h {
                for c in 0..w {
                    let mut acc = 0.0;
                    for k in 0..steps {
                        let s = self.streak_px * (k as f64 + 0.5) / steps as f64;
                        let x = (c as f64 - s).clamp(0.0, w as f64 - 1.0);
                        let (x0, f) = (x.floor() as usize, x - x.floor());
                        let x1 = (x0 + 1).min(w - 1);
                        acc += (1.0 - f) * src[r * w + x0] as f64 + f * src[r * w + x1] as f64;
                    }
                    buf[r * w + c] = (acc / steps as f64) as f32;
                }
            }
        }
    }
}

/// Brightness falling off as 1 − strength·(r/r_max)² about the image centre.
pub fn vignette(buf: &mut [f32], w: usize, h: usize, strength: f64) {
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let r2max = cx * cx + cy * cy;
    for y in 0..h {
        for x in 0..w {
            let r2 = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)) / r2max;
            buf[y * w + x] *= (1.0 - strength * r2) as f32;
        }
    }
}

/// A colour sensor behind an RGGB Bayer mosaic whose channels see a neutral scene with these
/// gains, demosaicked bilinearly (each missing colour the mean of its nearest same-colour
/// neighbours) and turned to luma (0.299 R + 0.587 G + 0.114 B), white-balanced back.
pub fn bayer(buf: &mut [f32], w: usize, h: usize, gains: [f64; 3]) {
    let colour = |r: usize, c: usize| match (r % 2, c % 2) {
        (0, 0) => 0,
        (1, 1) => 2,
        _ => 1,
    };
    let raw: Vec<f64> = (0..w * h).map(|i| buf[i] as f64 * gains[colour(i / w, i % w)]).collect();
    let at = |r: i64, c: i64| raw[(r.clamp(0, h as i64 - 1) as usize) * w + c.clamp(0, w as i64 - 1) as usize];
    for r in 0..h as i64 {
        for c in 0..w as i64 {
            let mut rgb = [0.0; 3];
            for (ch, value) in rgb.iter_mut().enumerate() {
                let (mut s, mut n) = (0.0, 0.0);
                for dr in -1..=1i64 {
                    for dc in -1..=1i64 {
                        let (rr, cc) = (r + dr, c + dc);
                        if rr < 0 || cc < 0 || rr >= h as i64 || cc >= w as i64 {
                            continue;
                        }
                        if colour(rr as usize, cc as usize) == ch {
                            // The pixel itself when it is of this colour, else its neighbours.
                            if colour(r as usize, c as usize) == ch && (dr, dc) != (0, 0) {
                                continue;
                            }
                            s += at(rr, cc);
                            n += 1.0;
                        }
                    }
                }
                *value = if n > 0.0 { s / n / gains[ch] } else { 0.0 };
            }
            buf[r as usize * w + c as usize] = (0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]) as f32;
        }
    }
}

/// Shot noise (Poisson, approximated as Gaussian) for a sensor whose full well is reached at
/// gray 255, and read noise, both in electrons.
pub fn sensor_noise(buf: &mut [f32], full_well_e: f64, read_e: f64, rng: &mut Rng) {
    let gain = full_well_e / 255.0;
    for v in buf.iter_mut() {
        let e = (*v as f64).max(0.0) * gain;
        let sigma = (e + read_e * read_e).sqrt();
        *v = ((e + sigma * rng.normal()) / gain) as f32;
    }
}

/// Rounds to 8 bits.
pub fn quantise(buf: &[f32], w: usize, h: usize) -> GrayImage {
    GrayImage {
        width: w as u32,
        height: h as u32,
        pixels: buf.iter().map(|v| v.round().clamp(0.0, 255.0) as u8).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bitmap() -> TagBitmap {
        // A 4 × 4 bitmap: white margin, a 2 × 2 dark square.
        let mut cells = vec![255u8; 16];
        for (r, c) in [(1, 1), (1, 2), (2, 1), (2, 2)] {
            cells[r * 4 + c] = 0;
        }
        TagBitmap { total_width: 4, width_at_border: 2, cells }
    }

    fn print() -> Print {
        Print {
            bitmap: bitmap(),
            border_m: 0.1,
            ink_spread_cells: 0.0,
            curvature_per_m: 0.0,
            margin_cells: 1.0,
            paper: 240.0,
            ink: 20.0,
            surround: 128.0,
        }
    }

    fn camera() -> Intrinsics {
        Intrinsics {
            width_px: 120,
            height_px: 120,
            fu_px: 300.0,
            fv_px: 300.0,
            u0_px: 60.0,
            v0_px: 60.0,
            ..Intrinsics::paper()
        }
    }

    #[test]
    fn area_sampling_conserves_the_dark_area() {
        // Frontal at 1 m: the 0.1 m square is 30 px wide, 900 px² of ink.
        let pose = Isometry3::translation(0.0013, -0.0021, 1.0);
        let img = print().render(&camera(), &pose, Sampling::Area(16));
        let dark: f64 = img.iter().map(|&v| (240.0 - v as f64).max(0.0) / 220.0).sum::<f64>();
        // The margin's paper (240) and the surround beyond (128) are both in the image: count
        // only inside the margin, where paper is the only light.
        let c = print().corners_in_image(&camera(), &pose).unwrap();
        assert!((c[0].x - c[2].x).abs() > 29.9 && (c[0].x - c[2].x).abs() < 30.1);
        let inside: f64 = (30..90)
            .flat_map(|r| (30..90).map(move |col| (r, col)))
            .map(|(r, col)| (240.0 - img[r * 120 + col] as f64) / 220.0)
            .sum();
        assert!((inside - 900.0).abs() < 1.0, "ink area {inside} px² (all dark-ish {dark})");
    }

    #[test]
    fn ink_spread_and_bending_move_the_truth() {
        let pose = Isometry3::translation(0.0, 0.0, 1.0);
        let flat = print().corners_in_image(&camera(), &pose).unwrap();
        let spread = Print { ink_spread_cells: 0.1, ..print() }.corners_in_image(&camera(), &pose).unwrap();
        // 0.1 of a 15 px cell outward on each axis.
        assert!(((spread[0] - flat[0]).norm() - 1.5 * 2f64.sqrt()).abs() < 0.05);
        let bent = Print { curvature_per_m: 2.0, ..print() }.corners_in_image(&camera(), &pose).unwrap();
        // z = κx²/2 = 2.5 mm further: the corners come in.
        assert!(bent[0].x < flat[0].x && bent[0].x > flat[0].x - 0.1);
    }

    #[test]
    fn a_streak_moves_an_edge_by_its_centroid() {
        let (w, h) = (64usize, 4usize);
        let mut buf: Vec<f32> = (0..w * h).map(|i| if (i % w) < 32 { 0.0 } else { 200.0 }).collect();
        Psf { sigma_px: 0.0, streak_px: 3.0 }.apply(&mut buf, w, h);
        // The half-level crossing of a step smeared by a box [0, 3] moves by 1.5 px.
        let row = &buf[w..2 * w];
        let k = row.iter().position(|&v| v >= 100.0).unwrap();
        let x = (k - 1) as f64 + (100.0 - row[k - 1] as f64) / (row[k] - row[k - 1]) as f64;
        assert!((x - (31.5 + 1.5)).abs() < 0.1, "crossing at {x}");
    }
}
