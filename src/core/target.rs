//! The target: coplanar points s_i in the target frame F (3), (53).
//!
//! For an AprilTag the points are the **outer black-border corners**, in the paper's order
//! s_1 = [h, −h, 0], s_2 = [h, h, 0], s_3 = [−h, h, 0], s_4 = [−h, −h, 0] with h = size/2,
//! and the tag "size" is that border's edge length (0.2 m in the paper). In the tag image
//! as printed (x to the right, y down, z into the tag), s_1 is the bottom-right corner,
//! s_2 the top-right... see `detect` for how image corners are mapped to this order.
//! Never touches: I/O, OpenCV, AprilTag, Rerun.

use std::str::FromStr;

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
            points: vec![
                Vector3::new(h, -h, 0.0),
                Vector3::new(h, h, 0.0),
                Vector3::new(-h, h, 0.0),
                Vector3::new(-h, -h, 0.0),
            ],
        }
    }

    /// The paper's 0.2 m square (53).
    pub fn paper() -> Self {
        Self::square(0.2)
    }
}

/// Supported tag families.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum TagFamily {
    #[default]
    #[serde(rename = "tag36h11")]
    Tag36h11,
    #[serde(rename = "tagStandard41h12")]
    TagStandard41h12,
}

impl TagFamily {
    pub fn name(&self) -> &'static str {
        match self {
            TagFamily::Tag36h11 => "tag36h11",
            TagFamily::TagStandard41h12 => "tagStandard41h12",
        }
    }

    /// Number of codes in the family (valid ids are 0..count).
    pub fn count(&self) -> u32 {
        match self {
            TagFamily::Tag36h11 => 587,
            TagFamily::TagStandard41h12 => 2115,
        }
    }

    /// The quad the detector finds is light inside a dark ring (libapriltag's
    /// `reversed_border`), not a dark square on light.
    pub fn reversed_border(&self) -> bool {
        matches!(self, TagFamily::TagStandard41h12)
    }

    /// Cells across the black border square (width_at_border).
    pub fn border_cells(&self) -> f64 {
        match self {
            TagFamily::Tag36h11 => 8.0,
            TagFamily::TagStandard41h12 => 5.0,
        }
    }
}

impl std::fmt::Display for TagFamily {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for TagFamily {
    type Err = UnknownFamily;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "tag36h11" | "36h11" => Ok(TagFamily::Tag36h11),
            "tagStandard41h12" | "standard41h12" | "41h12" => Ok(TagFamily::TagStandard41h12),
            other => Err(UnknownFamily(other.to_string())),
        }
    }
}

/// A tag family's name that vservo does not know.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("unknown tag family {0:?} (known: tag36h11, tagStandard41h12)")]
pub struct UnknownFamily(pub String);
