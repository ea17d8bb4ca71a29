//! From corner pixels to the controller's [`Measurement`]: the homography against the
//! reference corners (15), its decomposition and choice, α_1 (10), Θ (19)–(21).
//!
//! Never touches: I/O, OpenCV, AprilTag, Rerun.

use nalgebra::{Point2, Vector3};

use crate::core::camera::Intrinsics;
use crate::core::control::Measurement;
use crate::core::geometry::homography::{self, HomographyError, Prior, Reconstruction};
use crate::core::signals;

/// Measures one image: `current_px[i]` corresponds to `reference_px[i]`, point 0 is O_1.
/// `previous_theta` keeps Θ continuous along a sequence.
pub fn measure(
    camera: &Intrinsics,
    reference_px: &[Point2<f64>],
    current_px: &[Point2<f64>],
    prior: &Prior,
    previous_theta: Option<&Vector3<f64>>,
) -> Result<(Measurement, Reconstruction), HomographyError> {
    let rec = homography::reconstruct(camera, reference_px, current_px, prior)?;
    let chosen = rec.best();
    let theta = signals::axis_angle_continuous(&chosen.rotation, previous_theta);
    // p_1: with more than four points (a board) the least-squares homography's image of
    // p_1* (15), which all points inform, rather than O_1's own noisy corner; with four the
    // homography is exact and the two are the same.
    let p1_px = if current_px.len() > 4 { homography::apply(&rec.g, &reference_px[0]) } else { current_px[0] };
    let m = Measurement { p1_px, alpha1: rec.alphas[0], theta, rotation_bar: chosen.rotation };
    Ok((m, rec))
}
