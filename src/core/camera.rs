//! Pinhole intrinsics of the paper: A (52), A_e (26), and the pixel ↔ normalized maps (14).
//!
//! Owns: the calibration matrix and its (de)serialization as plain numbers.
//! Never touches: OpenCV, AprilTag, Rerun, files.
//!
//! Pixel convention (used everywhere in vservo): u grows to the right, v grows down,
//! and the **centre** of the pixel in column `c`, row `r` is at (u, v) = (c, r).
//! Its area spans [c − ½, c + ½] × [r − ½, r + ½] (OpenCV's convention).

use nalgebra::{Matrix3, Point2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::core::distortion::Distortion;

/// Intrinsic parameters in the form of (52).
///
/// `A = [[f k_u, −f k_u cot φ, u0], [0, f k_v / sin φ, v0], [0, 0, 1]]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// f·k_u in pixels.
    pub fu_px: f64,
    /// f·k_v in pixels.
    pub fv_px: f64,
    /// Principal point u0 in pixels.
    pub u0_px: f64,
    /// Principal point v0 in pixels.
    pub v0_px: f64,
    /// Angle φ between the camera axes, radians (π/2: no skew).
    #[serde(default = "right_angle")]
    pub skew_angle_rad: f64,
    /// Image width and height in pixels (not part of A; used by renderers and sources).
    pub width_px: u32,
    pub height_px: u32,
    /// Lens distortion (OpenCV's model, coefficients in its order); none by default.
    #[serde(default, rename = "distortion_coefficients", skip_serializing_if = "Distortion::is_none")]
    pub distortion: Distortion,
}

fn right_angle() -> f64 {
    std::f64::consts::FRAC_PI_2
}

/// Why an `Intrinsics` value cannot be used.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    #[error("focal lengths must lie in [1, 1e7] px, got fu = {fu}, fv = {fv}")]
    BadFocal { fu: f64, fv: f64 },
    #[error("principal point must be finite and within 1e7 px, got ({u0}, {v0})")]
    BadPrincipalPoint { u0: f64, v0: f64 },
    #[error("skew angle φ must lie in [0.1, π − 0.1] rad (π/2: no skew), got {0} rad")]
    BadSkew(f64),
    #[error("image size must be 1..=100000 px each way, got {0}×{1}")]
    BadSize(u32, u32),
}

impl Intrinsics {
    /// The camera of the paper's Section VIII: f = 12.5 mm, k_u = k_v = 101.4 px/mm,
    /// u0 = 257, v0 = 253, φ = 90°, on a 512×512 image.
    pub fn paper() -> Self {
        let f = 12.5 * 101.4;
        Self {
            fu_px: f,
            fv_px: f,
            u0_px: 257.0,
            v0_px: 253.0,
            skew_angle_rad: right_angle(),
            width_px: 512,
            height_px: 512,
            distortion: Distortion::default(),
        }
    }

    /// Checks that A is invertible and describes a real camera.
    pub fn validate(&self) -> Result<(), CameraError> {
        // Bounds far beyond any real camera, so that A (52), A⁻¹ and the homographies built
        // with them stay finite.
        let focal = |f: f64| (1.0..=1e7).contains(&f);
        if !(focal(self.fu_px) && focal(self.fv_px)) {
            return Err(CameraError::BadFocal { fu: self.fu_px, fv: self.fv_px });
        }
        if !(self.u0_px.abs() <= 1e7 && self.v0_px.abs() <= 1e7) {
            return Err(CameraError::BadPrincipalPoint { u0: self.u0_px, v0: self.v0_px });
        }
        let phi = self.skew_angle_rad;
        if !(phi >= 0.1 && phi <= std::f64::consts::PI - 0.1) {
            return Err(CameraError::BadSkew(phi));
        }
        if self.width_px == 0 || self.height_px == 0 || self.width_px > 100_000 || self.height_px > 100_000 {
            return Err(CameraError::BadSize(self.width_px, self.height_px));
        }
        Ok(())
    }

    /// The calibration matrix A of (52).
    pub fn matrix(&self) -> Matrix3<f64> {
        let phi = self.skew_angle_rad;
        let cot = phi.cos() / phi.sin();
        Matrix3::new(self.fu_px, -self.fu_px * cot, self.u0_px, 0.0, self.fv_px / phi.sin(), self.v0_px, 0.0, 0.0, 1.0)
    }

    /// A⁻¹ in closed form (A is upper triangular).
    pub fn inverse(&self) -> Matrix3<f64> {
        let a = self.matrix();
        let (a11, a12, a13, a22, a23) = (a[(0, 0)], a[(0, 1)], a[(0, 2)], a[(1, 1)], a[(1, 2)]);
        Matrix3::new(
            1.0 / a11,
            -a12 / (a11 * a22),
            (a12 * a23 - a13 * a22) / (a11 * a22),
            0.0,
            1.0 / a22,
            -a23 / a22,
            0.0,
            0.0,
            1.0,
        )
    }

    /// A_e of (26): A with the principal point removed from its last column.
    pub fn matrix_e(&self) -> Matrix3<f64> {
        let mut a = self.matrix();
        a[(0, 2)] = 0.0;
        a[(1, 2)] = 0.0;
        a
    }

    /// p = A m (14): normalized coordinates m = (x/z, y/z, 1) → pixel (u, v).
    pub fn pixel_from_normalized(&self, m: &Vector2<f64>) -> Point2<f64> {
        let p = self.matrix() * Vector3::new(m.x, m.y, 1.0);
        Point2::new(p.x, p.y)
    }

    /// m = A⁻¹ p (14): pixel (u, v) → normalized coordinates (x/z, y/z).
    pub fn normalized_from_pixel(&self, p: &Point2<f64>) -> Vector2<f64> {
        self.ray_from_pixel(p).xy()
    }

    /// m = A⁻¹ p as the homogeneous ray (x/z, y/z, 1) of (7)–(9), (14).
    pub fn ray_from_pixel(&self, p: &Point2<f64>) -> Vector3<f64> {
        self.inverse() * Vector3::new(p.x, p.y, 1.0)
    }

    /// A pixel as the lens images it → the ideal pinhole pixel p = A m (14) the paper's
    /// equations take (None where the distortion model cannot be inverted).
    pub fn ideal_from_seen(&self, p: &Point2<f64>) -> Option<Point2<f64>> {
        if self.distortion.is_none() {
            return Some(*p);
        }
        let m = self.distortion.undistort(&self.normalized_from_pixel(p))?;
        Some(self.pixel_from_normalized(&m))
    }

    /// The ideal pinhole pixel → where the lens images it.
    pub fn seen_from_ideal(&self, p: &Point2<f64>) -> Point2<f64> {
        if self.distortion.is_none() {
            return *p;
        }
        self.pixel_from_normalized(&self.distortion.distort(&self.normalized_from_pixel(p)))
    }

    /// Projects a point given in camera coordinates (z forward) to pixels, or `None`
    /// if it is not in front of the camera.
    pub fn project(&self, point_cam: &Vector3<f64>) -> Option<Point2<f64>> {
        if point_cam.z <= 0.0 || !point_cam.z.is_finite() {
            return None;
        }
        Some(self.pixel_from_normalized(&Vector2::new(point_cam.x / point_cam.z, point_cam.y / point_cam.z)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn inverse_is_inverse_with_skew() {
        let mut k = Intrinsics::paper();
        k.skew_angle_rad = 1.4;
        assert_relative_eq!(k.matrix() * k.inverse(), Matrix3::identity(), epsilon = 1e-12);
    }

    #[test]
    fn pixel_round_trip() {
        let k = Intrinsics::paper();
        let p = Point2::new(349.2, 318.7);
        let back = k.pixel_from_normalized(&k.normalized_from_pixel(&p));
        assert_relative_eq!(p, back, epsilon = 1e-10);
    }

    #[test]
    fn a_e_drops_principal_point() {
        let k = Intrinsics::paper();
        let ae = k.matrix_e();
        assert_eq!(ae[(0, 2)], 0.0);
        assert_eq!(ae[(1, 2)], 0.0);
        assert_eq!(ae[(0, 0)], k.fu_px);
    }

    #[test]
    fn validate_rejects_bad_values() {
        let mut k = Intrinsics::paper();
        k.fu_px = -1.0;
        assert!(k.validate().is_err());
        let mut k = Intrinsics::paper();
        k.skew_angle_rad = 0.0;
        assert!(k.validate().is_err());
        assert!(Intrinsics::paper().validate().is_ok());
    }
}
