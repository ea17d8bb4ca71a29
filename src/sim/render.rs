//! A renderer of synthetic frames: an AprilTag (its bit pattern as plain data, with a white
//! quiet zone) on the plane z = 0 of the target frame F, seen through the camera A of (52)
//! at a pose `cam_from_target`, anti-aliased by supersampling each pixel's area.
//!
//! Conventions: pixel (col, row) covers [col − ½, col + ½] × [row − ½, row + ½] (centre at
//! integers, see `camera`). In F, x is to the right of the printed tag, y up, z out of the
//! tag towards the viewer; the tag's outer black-border square spans [−size/2, size/2]².
//! Never touches: I/O, OpenCV, AprilTag (the bitmap is handed in), Rerun.

use nalgebra::{Isometry3, Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::core::camera::Intrinsics;
use crate::core::rng::Rng;
use crate::vision::image::{GrayImage, TagBitmap};

/// What lies around the tag's quiet zone.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Background {
    /// A uniform gray level.
    Plain(u8),
    /// A smooth, low-contrast procedural texture (fixed to the image for a fixed camera,
    /// fixed to the target plane for camera-in-hand).
    Texture,
    /// Clutter fixed to the image, as a real scene has behind a tag: hundreds of sharp-edged
    /// rectangles, frames and bars of every gray level (from this seed), which give the
    /// detector's segmentation as much to do as a photograph does.
    Clutter(u64),
}

/// The clutter background of `w × h` pixels (see [`Background::Clutter`]).
pub fn clutter(w: u32, h: u32, seed: u64) -> Vec<f32> {
    let (wi, hi) = (w as i64, h as i64);
    let mut img = vec![128f32; (w as usize) * (h as usize)];
    let mut rng = Rng::new(seed);
    let n = 150 + (w as u64 * h as u64 / 1500) as usize;
    let big = (w.min(h) as f64 / 5.0).max(8.0);
    for k in 0..n {
        let rw = rng.range(3.0, big) as i64;
        let rh = rng.range(3.0, big) as i64;
        let x0 = rng.range(-(rw as f64), w as f64) as i64;
        let y0 = rng.range(-(rh as f64), h as f64) as i64;
        let level = rng.range(10.0, 245.0) as f32;
        // Every third shape is a frame (a dark or bright outline: quad-like to the detector).
        let frame = k % 3 == 0;
        let thick = rng.range(1.0, 4.0) as i64;
        for y in y0.max(0)..(y0 + rh).min(hi) {
            for x in x0.max(0)..(x0 + rw).min(wi) {
                let edge = x - x0 < thick || y - y0 < thick || x0 + rw - 1 - x < thick || y0 + rh - 1 - y < thick;
                if !frame || edge {
                    img[y as usize * w as usize + x as usize] = level;
                }
            }
        }
    }
    img
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderSettings {
    /// n × n samples per pixel (area sampling on a sheared grid).
    pub supersample: u32,
    pub background: Background,
    /// Background attached to the target plane (camera-in-hand) instead of the image.
    pub background_on_plane: bool,
    /// Quiet zone beyond the tag bitmap, in cells.
    pub quiet_zone_cells: f64,
    /// Gaussian blur σ in pixels (0: none).
    pub blur_sigma_px: f64,
    /// Additive Gaussian pixel noise σ in gray levels (0: none).
    pub noise_sigma: f64,
    pub seed: u64,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            supersample: 8,
            background: Background::Texture,
            background_on_plane: false,
            quiet_zone_cells: 1.0,
            blur_sigma_px: 0.0,
            noise_sigma: 0.0,
            seed: 1,
        }
    }
}

/// Renders frames of one tag.
#[derive(Clone, Debug)]
pub struct Renderer {
    pub camera: Intrinsics,
    pub bitmap: TagBitmap,
    /// Edge of the black-border square in metres (the paper's 0.2 m).
    pub tag_size_m: f64,
    pub settings: RenderSettings,
    rng: Rng,
    /// The image-fixed texture background, computed on the first render.
    background_cache: Option<Vec<f32>>,
    /// The image-fixed background as pixels, for renders that draw only the tag's box.
    background_pixels: Option<Vec<u8>>,
    /// Per-pixel values before rounding, reused from frame to frame.
    scratch: Vec<f32>,
    /// Through a lens: for the camera it was made for, the ideal pixel of every pixel corner
    /// (col − ½, row − ½), as offsets from it; samples between corners are interpolated.
    lens_map: Option<(Intrinsics, Vec<[f32; 2]>)>,
}

/// The ideal pixel of each pixel corner of `camera`'s image (offsets, NaN where the lens
/// model cannot be inverted).
fn lens_map(camera: &Intrinsics) -> Vec<[f32; 2]> {
    let (w, h) = (camera.width_px as usize, camera.height_px as usize);
    let mut out = Vec::with_capacity((w + 1) * (h + 1));
    for j in 0..=h {
        for i in 0..=w {
            let p = nalgebra::Point2::new(i as f64 - 0.5, j as f64 - 0.5);
            out.push(match camera.ideal_from_seen(&p) {
                Some(q) => [(q.x - p.x) as f32, (q.y - p.y) as f32],
                None => [f32::NAN, f32::NAN],
            });
        }
    }
    out
}

/// The ideal pixel of the seen pixel (u, v) by bilinear interpolation in the lens map
/// (the distortion is smooth: its second derivatives are ~1e-3 px per px², so the error is
/// ~1e-4 px); None outside the map or next to a point the model could not invert.
fn ideal_from_map(map: &[[f32; 2]], w: usize, h: usize, u: f64, v: f64) -> Option<(f64, f64)> {
    let (gx, gy) = (u + 0.5, v + 0.5);
    let (i, j) = (gx.floor(), gy.floor());
    if !(i >= 0.0 && j >= 0.0 && (i as usize) < w && (j as usize) < h) {
        return None;
    }
    let (i, j, fx, fy) = (i as usize, j as usize, gx - i, gy - j);
    let at = |a: usize, b: usize| map[b * (w + 1) + a];
    let (p00, p10, p01, p11) = (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1));
    let mix = |k: usize| {
        (1.0 - fy) * ((1.0 - fx) * p00[k] as f64 + fx * p10[k] as f64)
            + fy * ((1.0 - fx) * p01[k] as f64 + fx * p11[k] as f64)
    };
    let (dx, dy) = (mix(0), mix(1));
    (dx.is_finite() && dy.is_finite()).then_some((u + dx, v + dy))
}

fn texture(x: f64, y: f64) -> f64 {
    // Smooth blobs, 60..200 gray: no sharp corners the detector could mistake for a tag.
    130.0 + 35.0 * (0.043 * x + 0.5).sin() * (0.031 * y - 0.2).cos() + 25.0 * (0.017 * (x + 2.0 * y)).sin()
}

/// The pixels holding the corners of the squares of half-sides `halves` (m) on the target at
/// pose (r, t), as the lens images them.
fn corner_pixels(
    camera: &Intrinsics,
    r: &nalgebra::Rotation3<f64>,
    t: &Vector3<f64>,
    halves: &[f64],
) -> Vec<(i64, i64)> {
    let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
    let mut out = Vec::with_capacity(4 * halves.len());
    for &half in halves {
        for (sx, sy) in corners {
            if let Some(p) =
                camera.project(&(r * Vector3::new(sx * half, sy * half, 0.0) + t)).map(|p| camera.seen_from_ideal(&p))
            {
                out.push(((p.x + 0.5).floor() as i64, (p.y + 0.5).floor() as i64));
            }
        }
    }
    out
}

/// The pixels the target's quiet-zone square (half-side `half` m, at pose (r, t)) covers in the
/// camera's image, (c0, r0, c1, r1) with a 2–3 px border, clamped to the image: its edges'
/// points as the lens images them (with no lens, the corners decide); the whole image when
/// part of the square is behind the camera. Where `render_into` supersamples.
fn image_box(
    camera: &Intrinsics,
    r: &nalgebra::Rotation3<f64>,
    t: &Vector3<f64>,
    half_quiet: f64,
    lens: bool,
) -> (u32, u32, u32, u32) {
    let (w, h) = (camera.width_px, camera.height_px);
    let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
    let mut bb = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    let mut all_front = true;
    let steps = if lens { 32 } else { 1 };
    for (k, &(sx, sy)) in corners.iter().enumerate() {
        let (ex, ey) = corners[(k + 1) % 4];
        for j in 0..steps {
            let f = j as f64 / steps as f64;
            let (x, y) = (sx + f * (ex - sx), sy + f * (ey - sy));
            let pc = r * Vector3::new(x * half_quiet, y * half_quiet, 0.0) + t;
            match camera.project(&pc) {
                Some(p) => {
                    let p = camera.seen_from_ideal(&p);
                    bb = (bb.0.min(p.x), bb.1.min(p.y), bb.2.max(p.x), bb.3.max(p.y));
                }
                None => all_front = false,
            }
        }
    }
    if !(bb.0.is_finite() && bb.1.is_finite() && bb.2.is_finite() && bb.3.is_finite()) {
        all_front = false;
    }
    if !all_front {
        bb = (0.0, 0.0, w as f64, h as f64);
    }
    let c0 = (bb.0.floor() as i64 - 2).clamp(0, w as i64) as u32;
    let r0 = (bb.1.floor() as i64 - 2).clamp(0, h as i64) as u32;
    let c1 = (bb.2.ceil() as i64 + 3).clamp(0, w as i64) as u32;
    let r1 = (bb.3.ceil() as i64 + 3).clamp(0, h as i64) as u32;
    (c0, r0, c1, r1)
}

impl Renderer {
    pub fn new(camera: Intrinsics, bitmap: TagBitmap, tag_size_m: f64, settings: RenderSettings) -> Self {
        let rng = Rng::new(settings.seed);
        Self {
            camera,
            bitmap,
            tag_size_m,
            settings,
            rng,
            background_cache: None,
            background_pixels: None,
            scratch: Vec::new(),
            lens_map: None,
        }
    }

    /// Cell edge in metres.
    pub fn cell_m(&self) -> f64 {
        self.tag_size_m / self.bitmap.width_at_border as f64
    }

    /// Renders the tag at `cam_from_target` (m̄ = R s + x, (3)).
    pub fn render(&mut self, cam_from_target: &Isometry3<f64>) -> GrayImage {
        let mut img = GrayImage::new(0, 0, 0);
        self.render_into(cam_from_target, &mut img);
        img
    }

    /// Whether a frame can be drawn as the cached background plus the tag's box: the
    /// background is fixed to the image, and no blur or pixel noise touches the rest.
    pub fn draws_box_only(&self) -> bool {
        let s = &self.settings;
        s.blur_sigma_px == 0.0
            && s.noise_sigma == 0.0
            && !(s.background_on_plane && s.background == Background::Texture)
    }

    /// Renders into `img`, reusing its buffer. When [`Self::draws_box_only`], only the
    /// tag's bounding box is rendered onto a copy of the cached background (the same
    /// pixels as a full render).
    pub fn render_into(&mut self, cam_from_target: &Isometry3<f64>, img: &mut GrayImage) {
        let (w, h) = (self.camera.width_px, self.camera.height_px);
        let box_only = self.draws_box_only();
        let mut out = std::mem::take(&mut self.scratch);
        out.resize(w as usize * h as usize, 0.0);
        let r = cam_from_target.rotation.to_rotation_matrix();
        let t = cam_from_target.translation.vector;
        // Plane → pixel homography: p ∝ A [r1 r2 t] (X, Y, 1).
        let hp = self.camera.matrix()
            * Matrix3::from_columns(&[r.matrix().column(0).into_owned(), r.matrix().column(1).into_owned(), t]);
        let hinv = hp.try_inverse().unwrap_or_else(Matrix3::zeros);
        let a_inv = self.camera.inverse();
        let normal = r.matrix().column(2).into_owned();
        let nt = normal.dot(&t);
        let cell = self.cell_m();
        let half_bitmap = cell * self.bitmap.total_width as f64 / 2.0;
        let half_quiet = half_bitmap + cell * self.settings.quiet_zone_cells;

        let lens = !self.camera.distortion.is_none();
        let camera = self.camera;
        if lens && self.lens_map.as_ref().is_none_or(|(c, _)| *c != camera) {
            self.lens_map = Some((camera, lens_map(&camera)));
        }
        let map: &[[f32; 2]] = self.lens_map.as_ref().map(|(_, m)| m.as_slice()).unwrap_or(&[]);
        let (mw, mh) = (w as usize, h as usize);
        let (c0, r0, c1, r1) = image_box(&camera, &r, &t, half_quiet, lens);

        let bg_plain = match self.settings.background {
            Background::Plain(v) => Some(v as f64),
            Background::Texture | Background::Clutter(_) => None,
        };
        // Clutter is fixed to the image whatever the configuration.
        let clutter_seed = match self.settings.background {
            Background::Clutter(seed) => Some(seed),
            _ => None,
        };
        let on_plane = self.settings.background_on_plane && clutter_seed.is_none();
        // The image-fixed background is the same every frame: computed once.
        let fixed_texture = bg_plain.is_none() && !on_plane;
        if fixed_texture && self.background_cache.as_ref().map(|b| b.len()) != Some(out.len()) {
            self.background_cache = Some(match clutter_seed {
                Some(seed) => clutter(w, h, seed),
                None => (0..h).flat_map(|r| (0..w).map(move |c| texture(c as f64, r as f64) as f32)).collect(),
            });
        }
        let clutter_cache = if clutter_seed.is_some() { self.background_cache.as_deref() } else { None };
        let n_cells = self.bitmap.total_width as i64;
        // Which part of the target a sample at pixel coordinates (u, v) sees: a bitmap cell
        // (≥ 0), the quiet zone (−1) or beyond it / off the plane (−2), and the plane point.
        let region = |u: f64, v: f64| -> (i64, f64, f64) {
            // A pixel as the lens images it → the ideal pinhole pixel the plane maps to.
            let (u, v) = if lens {
                match ideal_from_map(map, mw, mh, u, v)
                    .or_else(|| camera.ideal_from_seen(&nalgebra::Point2::new(u, v)).map(|p| (p.x, p.y)))
                {
                    Some(p) => p,
                    None => return (-2, f64::INFINITY, f64::INFINITY),
                }
            } else {
                (u, v)
            };
            let d = a_inv * Vector3::new(u, v, 1.0);
            let nd = normal.dot(&d);
            if !(nd.abs() > 1e-15 && nt / nd > 0.0) {
                return (-2, f64::INFINITY, f64::INFINITY);
            }
            let q = hinv * Vector3::new(u, v, 1.0);
            let (x, y) = (q.x / q.z, q.y / q.z);
            if x.abs() <= half_quiet && y.abs() <= half_quiet {
                if x.abs() < half_bitmap && y.abs() < half_bitmap {
                    let col = ((x + half_bitmap) / cell).floor() as i64;
                    let row = ((half_bitmap - y) / cell).floor() as i64;
                    if (0..n_cells).contains(&col) && (0..n_cells).contains(&row) {
                        return (row * n_cells + col, x, y);
                    }
                }
                return (-1, x, y);
            }
            (-2, x, y)
        };
        let cells = &self.bitmap.cells;
        let level = |id: i64| if id >= 0 { cells[id as usize] as f64 } else { 255.0 };
        let background = |u: f64, v: f64, x: f64, y: f64| -> f64 {
            match bg_plain {
                Some(g) => g,
                None if on_plane && x.is_finite() => texture(x / cell * 6.0, y / cell * 6.0),
                // Clutter: the nearest pixel of the cached image.
                None if clutter_seed.is_some() => match &clutter_cache {
                    Some(b) => {
                        b[(v.round().clamp(0.0, h as f64 - 1.0) as usize) * w as usize
                            + u.round().clamp(0.0, w as f64 - 1.0) as usize] as f64
                    }
                    None => 128.0,
                },
                None => texture(u, v),
            }
        };
        // Gray level of one sample at pixel coordinates (u, v).
        let sample = |u: f64, v: f64| -> f64 {
            let (id, x, y) = region(u, v);
            if id >= -1 {
                level(id)
            } else {
                background(u, v, x, y)
            }
        };
        if box_only && self.background_pixels.as_ref().map(|b| b.len()) != Some(out.len()) {
            self.background_pixels = Some(match (&self.background_cache, bg_plain) {
                (Some(b), None) => b.iter().map(|&v| v.round().clamp(0.0, 255.0) as u8).collect(),
                _ => vec![bg_plain.unwrap_or(0.0).round().clamp(0.0, 255.0) as u8; out.len()],
            });
        }
        for row in (0..h).filter(|_| !box_only) {
            for col in 0..w {
                if row >= r0 && row < r1 && col >= c0 && col < c1 {
                    continue;
                }
                let i = row as usize * w as usize + col as usize;
                out[i] = match (&self.background_cache, fixed_texture) {
                    (Some(b), true) => b[i],
                    _ => sample(col as f64, row as f64) as f32,
                };
            }
        }
        // Inside it: the regions seen at the pixel corners decide. A pixel whose four corners
        // see the same cell lies wholly in it (a cell and the pixel's image on the plane are
        // convex): one value. Otherwise n × n samples on a sheared grid (all n² samples
        // have distinct u and distinct v, so an axis-aligned edge is resolved to 1/n² px).
        let n = self.settings.supersample.max(1);
        let step = 1.0 / n as f64;
        let gw = (c1 - c0 + 1) as usize;
        let mut grid = Vec::with_capacity(gw * (r1 - r0 + 1) as usize);
        for gr in r0..=r1 {
            for gc in c0..=c1 {
                grid.push(region(gc as f64 - 0.5, gr as f64 - 0.5).0);
            }
        }
        // The quiet zone and the outside are not convex: a pixel holding a corner of the
        // bitmap or quiet-zone square is always supersampled.
        let corner_pixels = corner_pixels(&camera, &r, &t, &[half_bitmap, half_quiet]);
        for row in r0..r1 {
            for col in c0..c1 {
                let g = (row - r0) as usize * gw + (col - c0) as usize;
                let ids = [grid[g], grid[g + 1], grid[g + gw], grid[g + gw + 1]];
                let uniform = ids.iter().all(|&x| x == ids[0])
                    && (ids[0] >= 0 || !corner_pixels.contains(&(col as i64, row as i64)));
                let val = if uniform && ids[0] >= -1 {
                    level(ids[0])
                } else if uniform && bg_plain.is_some() {
                    bg_plain.unwrap_or(0.0)
                } else if let (true, true, Some(b)) = (uniform, fixed_texture, &self.background_cache) {
                    // Wholly background, fixed to the image: as outside the box, one value.
                    b[row as usize * w as usize + col as usize] as f64
                } else {
                    let mut acc = 0.0;
                    for j in 0..n {
                        for i in 0..n {
                            let u = col as f64 - 0.5 + (i as f64 + (j as f64 + 0.5) * step) * step;
                            let v = row as f64 - 0.5 + (j as f64 + (i as f64 + 0.5) * step) * step;
                            acc += sample(u, v);
                        }
                    }
                    acc / (n * n) as f64
                };
                out[row as usize * w as usize + col as usize] = val as f32;
            }
        }
        if self.settings.blur_sigma_px > 0.0 {
            gaussian_blur(&mut out, w as usize, h as usize, self.settings.blur_sigma_px);
        }
        self.write_image(&out, box_only.then_some((c0, r0, c1, r1)), img);
        self.scratch = out;
    }

    /// The rendered gray levels `out` into `img` as 8-bit pixels: only the target's box over
    /// the cached background (`within`), or the whole image with the sensor noise added.
    fn write_image(&mut self, out: &[f32], within: Option<(u32, u32, u32, u32)>, img: &mut GrayImage) {
        let (w, h) = (self.camera.width_px, self.camera.height_px);
        img.width = w;
        img.height = h;
        img.pixels.clear();
        match within {
            Some((c0, r0, c1, r1)) => {
                img.pixels.extend_from_slice(self.background_pixels.as_deref().unwrap_or(&[]));
                for row in r0..r1 {
                    let a = row as usize * w as usize;
                    for i in a + c0 as usize..a + c1 as usize {
                        img.pixels[i] = out[i].round().clamp(0.0, 255.0) as u8;
                    }
                }
            }
            None => {
                let noise = self.settings.noise_sigma;
                img.pixels.extend(out.iter().map(|&v| {
                    let v = if noise > 0.0 { v as f64 + noise * self.rng.normal() } else { v as f64 };
                    v.round().clamp(0.0, 255.0) as u8
                }));
            }
        }
    }
}

/// Separable Gaussian blur with clamped borders.
pub fn gaussian_blur(buf: &mut [f32], w: usize, h: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as i64;
    let kernel: Vec<f64> = (-radius..=radius).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f64 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| (k / sum) as f32).collect();
    let mut tmp = vec![0f32; buf.len()];
    convolve_1d(buf, &mut tmp, w, h, &kernel, true);
    convolve_1d(&tmp, buf, w, h, &kernel, false);
}

/// One pass of a separable filter along rows (`along_rows`) or columns, borders clamped.
fn convolve_1d(src: &[f32], dst: &mut [f32], w: usize, h: usize, kernel: &[f32], along_rows: bool) {
    let radius = (kernel.len() / 2) as i64;
    let (len, step) = if along_rows { (w as i64, 1) } else { (h as i64, w) };
    for r in 0..h {
        for c in 0..w {
            let pos = if along_rows { c as i64 } else { r as i64 };
            let base = r * w + c - pos as usize * step;
            let mut acc = 0.0;
            for (k, kv) in kernel.iter().enumerate() {
                let q = (pos + k as i64 - radius).clamp(0, len - 1) as usize;
                acc += kv * src[base + q * step];
            }
            dst[r * w + c] = acc;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker() -> TagBitmap {
        // 4×4 with a 2×2 "border" square: white ring, black centre.
        let mut cells = vec![255u8; 16];
        for (r, c) in [(1, 1), (1, 2), (2, 1), (2, 2)] {
            cells[r * 4 + c] = 0;
        }
        TagBitmap { total_width: 4, width_at_border: 2, cells }
    }

    #[test]
    fn black_square_area_matches_projection() {
        // Fronto-parallel: the black square's rendered area equals its projected area.
        let cam = Intrinsics::paper();
        let mut r = Renderer::new(
            cam,
            checker(),
            0.2,
            RenderSettings { background: Background::Plain(255), ..Default::default() },
        );
        let pose = Isometry3::new(Vector3::new(0.0123, -0.0071, 4.0), Vector3::new(std::f64::consts::PI, 0.0, 0.0));
        let img = r.render(&pose);
        let dark: f64 = img.pixels.iter().map(|&p| (255.0 - p as f64) / 255.0).sum();
        let side = 0.2 * cam.fu_px / 4.0;
        assert!((dark - side * side).abs() / (side * side) < 0.005, "dark area {dark} vs {}", side * side);
        // Its centroid is the projected centre (unbiased anti-aliasing).
        let (mut cx, mut cy) = (0.0, 0.0);
        for (i, &p) in img.pixels.iter().enumerate() {
            let wgt = (255.0 - p as f64) / 255.0;
            cx += wgt * (i % 512) as f64;
            cy += wgt * (i / 512) as f64;
        }
        let c = cam.project(&pose.translation.vector).unwrap();
        assert!(
            (cx / dark - c.x).abs() < 0.01 && (cy / dark - c.y).abs() < 0.01,
            "centroid ({}, {}) vs {c}",
            cx / dark,
            cy / dark
        );
    }
}
