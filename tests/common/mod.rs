//! Helpers shared by the integration tests that compare with OpenCV.
#![allow(dead_code)]

use nalgebra::{Matrix3, Vector3};
use opencv::core::Mat;
use opencv::prelude::*;

/// A 3×3 f64 Mat of a matrix.
pub fn mat3(m: &Matrix3<f64>) -> Mat {
    let rows: Vec<Vec<f64>> = (0..3).map(|r| (0..3).map(|c| m[(r, c)]).collect()).collect();
    Mat::from_slice_2d(&rows).unwrap()
}

/// A 3×3 f64 Mat back to a matrix.
pub fn to_mat3(m: &Mat) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| *m.at_2d::<f64>(r as i32, c as i32).unwrap())
}

/// A 3×1 f64 Mat to a vector.
pub fn to_vec3(m: &Mat) -> Vector3<f64> {
    Vector3::new(*m.at_2d::<f64>(0, 0).unwrap(), *m.at_2d::<f64>(1, 0).unwrap(), *m.at_2d::<f64>(2, 0).unwrap())
}
