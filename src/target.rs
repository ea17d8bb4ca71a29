//! The target: coplanar points s_i in the target frame F (3), (53).
//!
//! For an AprilTag the points are the **outer black-border corners**, in the paper's order
//! s_1 = [h, −h, 0], s_2 = [h, h, 0], s_3 = [−h, h, 0], s_4 = [−h, −h, 0] with h = size/2,
//! and the tag "size" is that border's edge length (0.2 m in the paper). In the tag image
//! as printed (x to the right, y down, z into the tag), s_1 is the bottom-right corner,
//! s_2 the top-right... see `detect` for how image corners are mapped to this order.
//! Never touches: I/O, OpenCV, AprilTag, Rerun.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Target points on one plane, z = 0 in F.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// s_i in metres; the controller's O_1 is `points[0]`.
    pub points: Vec<Vector3<f64>>,
}

impl Target {
    /// The square of (53) with edge `size_m`: s_1..s_4 in the paper's order.
    pub fn square(size_m: f64) -> Self {
        let h = size_m / 2.0;
        Self {
            points: vec![Vector3::new(h, -h, 0.0), Vector3::new(h, h, 0.0), Vector3::new(-h, h, 0.0), Vector3::new(-h, -h, 0.0)],
        }
    }

    /// The paper's 0.2 m square (53).
    pub fn paper() -> Self {
        Self::square(0.2)
    }
}
