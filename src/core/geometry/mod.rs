//! Geometry of the paper: rotations (so3) and homographies (homography).
//! Never touches: I/O, OpenCV, AprilTag, Rerun.
pub mod homography;
pub mod so3;

use nalgebra::{Rotation3, Unit, Vector3};

/// n* = ∓R* e3, the sign making d* = n*ᵀ x_f* positive (2).
pub fn normal_from_r_star(r_star: &Rotation3<f64>, x_f_star: &Vector3<f64>) -> Unit<Vector3<f64>> {
    let n = r_star * Vector3::z();
    Unit::new_normalize(if n.dot(x_f_star) > 0.0 { n } else { -n })
}
