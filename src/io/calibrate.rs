//! Camera calibration from views of a board through OpenCV's calib3d (the only user of it
//! here): chessboard corners by `findChessboardCornersSB` refined by `cornerSubPix`, or a
//! symmetric circle grid by `findCirclesGrid`, then `calibrateCamera` (fx, fy, cx, cy;
//! k1, k2, p1, p2, k3). Per view the reprojection RMS; views where the board is not found are
//! reported and left out; how much of the image the corners cover is measured.

use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, Vector};
use opencv::prelude::*;

use crate::core::camera::Intrinsics;
use crate::core::distortion::Distortion;
use crate::vision::image::GrayImage;

/// A calibration board.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Board {
    /// `cols × rows` inner corners, squares of `square_m`.
    Chessboard { cols: u32, rows: u32, square_m: f64 },
    /// `cols × rows` circles, centres `spacing_m` apart.
    Circles { cols: u32, rows: u32, spacing_m: f64 },
}

/// A calibration that could not be made (too few views, OpenCV refused, a camera that is not one).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CalibrateError {
    /// A board description that does not parse.
    #[error(
        "{0:?}: expected chessboard:COLSxROWS:SQUARE_M or circles:COLSxROWS:SPACING_M (e.g. chessboard:9x6:0.025)"
    )]
    BoardSyntax(String),
    /// A board of too few or too many points, or a size that is not metres.
    #[error("{0:?}: at least 2×2 (at most 100×100) points and a size in metres in (0, 10)")]
    BoardRange(String),
    #[error("no images")]
    NoImages,
    /// The images are not all of one size.
    #[error("{name} is {width}×{height}, the first image {first_width}×{first_height}")]
    SizeDiffers { name: String, width: u32, height: u32, first_width: u32, first_height: u32 },
    /// The board was found in too few views.
    #[error("the board was found in {found} of {images} images; at least 3 views are needed")]
    TooFewViews { found: usize, images: usize },
    /// OpenCV refused (its message on one line).
    #[error("{0}")]
    OpenCv(String),
    /// The estimate is not a camera (non-positive focal lengths, coefficients out of range).
    #[error("the calibration is not a usable camera: {0}")]
    NotACamera(String),
}

impl std::str::FromStr for Board {
    type Err = CalibrateError;
    /// "chessboard:9x6:0.025" or "circles:7x5:0.03".
    fn from_str(s: &str) -> Result<Self, CalibrateError> {
        Self::parse(s)
    }
}

impl Board {
    fn parse(s: &str) -> Result<Self, CalibrateError> {
        let usage = || CalibrateError::BoardSyntax(s.to_string());
        let parts: Vec<&str> = s.split(':').collect();
        let [kind, dims, size] = parts.as_slice() else { return Err(usage()) };
        let (c, r) = dims.split_once(['x', 'X']).ok_or_else(usage)?;
        let (cols, rows): (u32, u32) = (c.parse().map_err(|_| usage())?, r.parse().map_err(|_| usage())?);
        let m: f64 = size.parse().map_err(|_| usage())?;
        if !(cols >= 2 && rows >= 2 && cols <= 100 && rows <= 100 && m > 0.0 && m < 10.0) {
            return Err(CalibrateError::BoardRange(s.to_string()));
        }
        match *kind {
            "chessboard" => Ok(Board::Chessboard { cols, rows, square_m: m }),
            "circles" => Ok(Board::Circles { cols, rows, spacing_m: m }),
            _ => Err(usage()),
        }
    }
}

impl Board {
    fn pattern(&self) -> (u32, u32, f64) {
        match *self {
            Board::Chessboard { cols, rows, square_m } => (cols, rows, square_m),
            Board::Circles { cols, rows, spacing_m } => (cols, rows, spacing_m),
        }
    }

    /// The board's points in its plane (metres), row by row as OpenCV orders them.
    fn object_points(&self) -> Vector<Point3f> {
        let (cols, rows, s) = self.pattern();
        (0..rows)
            .flat_map(|r| (0..cols).map(move |c| Point3f::new((c as f64 * s) as f32, (r as f64 * s) as f32, 0.0)))
            .collect()
    }

    /// The board's points in one image, or None when it is not found.
    fn find(&self, img: &Mat) -> Result<Option<Vector<Point2f>>, opencv::Error> {
        let (cols, rows, _) = self.pattern();
        let size = Size::new(cols as i32, rows as i32);
        let mut pts = Vector::<Point2f>::new();
        let found = match self {
            Board::Chessboard { .. } => {
                let found = opencv::calib3d::find_chessboard_corners_sb(
                    img,
                    size,
                    &mut pts,
                    opencv::calib3d::CALIB_CB_EXHAUSTIVE | opencv::calib3d::CALIB_CB_ACCURACY,
                )?;
                if found {
                    // The sector-based finder's corners carry a bias that depends on the
                    // board's tilt (measured on renders: focal lengths 0.2 % long, a ray 3 px
                    // off at the image's corners); the saddle-point refinement removes it
                    // (0.01 %). Its window: a third of the closest corner spacing, so that it
                    // never reaches the next corner.
                    let half = (closest_spacing(&pts, cols as usize) / 3.0).floor().clamp(2.0, 10.0) as i32;
                    let criteria = TermCriteria::new(
                        opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
                        100,
                        1e-6,
                    )?;
                    opencv::imgproc::corner_sub_pix(img, &mut pts, Size::new(half, half), Size::new(-1, -1), criteria)?;
                }
                found
            }
            Board::Circles { .. } => {
                opencv::calib3d::find_circles_grid(img, size, &mut pts, opencv::calib3d::CALIB_CB_SYMMETRIC_GRID, None)?
            }
        };
        Ok(found.then_some(pts))
    }
}

/// The shortest distance between neighbouring board points in one view (px), `cols` a row.
fn closest_spacing(pts: &Vector<Point2f>, cols: usize) -> f64 {
    let p: Vec<Point2f> = pts.iter().collect();
    let d = |a: Point2f, b: Point2f| ((a.x - b.x) as f64).hypot((a.y - b.y) as f64);
    let mut best = f64::INFINITY;
    for i in 0..p.len() {
        if (i + 1) % cols != 0 && i + 1 < p.len() {
            best = best.min(d(p[i], p[i + 1]));
        }
        if i + cols < p.len() {
            best = best.min(d(p[i], p[i + cols]));
        }
    }
    best
}

/// One view's outcome.
#[derive(Clone, Debug)]
pub struct View {
    pub name: String,
    /// Reprojection RMS of the view's points (px) when the board was found and used.
    pub rms_px: Option<f64>,
}

/// A calibration and how well it fits.
#[derive(Clone, Debug)]
pub struct Calibration {
    pub camera: Intrinsics,
    /// RMS reprojection error over all points (px), as calibrateCamera reports it.
    pub rms_px: f64,
    pub views: Vec<View>,
    /// Fraction of a 4 × 4 grid of image cells in which some board point was seen.
    pub coverage: f64,
}

fn cv(e: opencv::Error) -> CalibrateError {
    CalibrateError::OpenCv(e.message.split_whitespace().collect::<Vec<_>>().join(" "))
}

/// Calibrates from named gray images of one size.
pub fn calibrate(images: &[(String, GrayImage)], board: &Board) -> Result<Calibration, CalibrateError> {
    let Some((_, first)) = images.first() else { return Err(CalibrateError::NoImages) };
    let (w, h) = (first.width, first.height);
    let object = board.object_points();
    let (mut obj_all, mut img_all) = (Vector::<Vector<Point3f>>::new(), Vector::<Vector<Point2f>>::new());
    let mut views = Vec::new();
    let mut used = Vec::new();
    let mut cells = [false; 16];
    for (name, img) in images {
        if (img.width, img.height) != (w, h) {
            return Err(CalibrateError::SizeDiffers {
                name: name.clone(),
                width: img.width,
                height: img.height,
                first_width: w,
                first_height: h,
            });
        }
        let mat = crate::io::image::mat_from_gray(img).map_err(|e| CalibrateError::OpenCv(e.to_string()))?;
        if let Some(pts) = board.find(&mat).map_err(cv)? {
            for p in pts.iter() {
                let (cx, cy) = (
                    ((p.x as f64 / w as f64) * 4.0).clamp(0.0, 3.0) as usize,
                    ((p.y as f64 / h as f64) * 4.0).clamp(0.0, 3.0) as usize,
                );
                cells[cy * 4 + cx] = true;
            }
            obj_all.push(object.clone());
            img_all.push(pts);
            used.push(views.len());
        }
        views.push(View { name: name.clone(), rms_px: None });
    }
    if used.len() < 3 {
        return Err(CalibrateError::TooFewViews { found: used.len(), images: images.len() });
    }
    let (mut k, mut d) = (Mat::default(), Mat::default());
    let (mut rvecs, mut tvecs) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let criteria =
        TermCriteria::new(opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS, 100, f64::EPSILON)
            .map_err(cv)?;
    let rms = opencv::calib3d::calibrate_camera(
        &obj_all,
        &img_all,
        Size::new(w as i32, h as i32),
        &mut k,
        &mut d,
        &mut rvecs,
        &mut tvecs,
        opencv::calib3d::CALIB_FIX_K3,
        criteria,
    )
    .map_err(cv)?;
    // Per-view reprojection RMS.
    for (j, &vi) in used.iter().enumerate() {
        let mut proj = Vector::<Point2f>::new();
        opencv::calib3d::project_points_def(
            &obj_all.get(j).map_err(cv)?,
            &rvecs.get(j).map_err(cv)?,
            &tvecs.get(j).map_err(cv)?,
            &k,
            &d,
            &mut proj,
        )
        .map_err(cv)?;
        let seen = img_all.get(j).map_err(cv)?;
        let s: f64 = proj
            .iter()
            .zip(seen.iter())
            .map(|(a, b)| ((a.x - b.x) as f64).powi(2) + ((a.y - b.y) as f64).powi(2))
            .sum();
        views[vi].rms_px = Some((s / seen.len().max(1) as f64).sqrt());
    }
    let at = |r: i32, c: i32| -> Result<f64, CalibrateError> { k.at_2d::<f64>(r, c).map(|x| *x).map_err(cv) };
    let coeffs: Vec<f64> =
        (0..d.total() as i32).map(|i| d.at::<f64>(i).map(|x| *x).map_err(cv)).collect::<Result<_, _>>()?;
    let (fu, fv, u0, v0) = (at(0, 0)?, at(1, 1)?, at(0, 2)?, at(1, 2)?);
    let camera = Intrinsics {
        fu_px: fu,
        fv_px: fv,
        u0_px: u0,
        v0_px: v0,
        skew_angle_rad: std::f64::consts::FRAC_PI_2,
        width_px: w,
        height_px: h,
        distortion: Distortion::from_coefficients(&coeffs).map_err(|e| CalibrateError::NotACamera(e.to_string()))?,
    };
    camera.validate().map_err(|e| CalibrateError::NotACamera(e.to_string()))?;
    Ok(Calibration { camera, rms_px: rms, views, coverage: cells.iter().filter(|&&c| c).count() as f64 / 16.0 })
}
