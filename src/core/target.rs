//! The target: coplanar points s_i in the target frame F (3), (53).
//!
//! For an AprilTag the points are the corners of the square the detector finds (libapriltag's
//! `width_at_border` square: the **outer black-border corners** of tag16h5, tag25h9 and
//! tag36h11; for the reversed-border families, where that square is light inside a dark
//! ring, the corners between that white ring and the black ring around it), in the paper's
//! order s_1 = [h, −h, 0], s_2 = [h, h, 0], s_3 = [−h, h, 0], s_4 = [−h, −h, 0] with
//! h = size/2, and the tag "size" is that square's edge length (0.2 m in the paper). In the
//! tag image as printed (x to the right, y down, z into the tag), s_1 is the bottom-right
//! corner, s_2 the top-right... see `detect` for how image corners are mapped to this order.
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

/// The tag families of libapriltag 3.3, by the library's names (also their serde names).
///
/// Per family, what its `apriltag_family_t` says: the codes (valid ids are 0..count), the
/// cells across the square the detector finds (`width_at_border`), across the whole bitmap
/// (`total_width`) and whether that square is light inside a dark ring (`reversed_border`).
/// They are stated here (src/core holds no FFI) and held against the library's own structs by
/// a unit test in the vision layer's bitmap module.
///
/// In every family the target points s_1..s_4 are the corners of the `width_at_border` square
/// (see the module header): for tag16h5, tag25h9 and tag36h11 the outer edge of the black
/// border; for the circle, standard and custom families (reversed border) the edge between
/// the white ring and the black ring around it, with data bits outside that square too. The
/// tag size is that square's edge (as libapriltag and apriltag_ros measure it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum TagFamily {
    #[serde(rename = "tag16h5")]
    Tag16h5,
    #[serde(rename = "tag25h9")]
    Tag25h9,
    #[default]
    #[serde(rename = "tag36h11")]
    Tag36h11,
    #[serde(rename = "tagCircle21h7")]
    TagCircle21h7,
    #[serde(rename = "tagCircle49h12")]
    TagCircle49h12,
    #[serde(rename = "tagCustom48h12")]
    TagCustom48h12,
    #[serde(rename = "tagStandard41h12")]
    TagStandard41h12,
    #[serde(rename = "tagStandard52h13")]
    TagStandard52h13,
}

/// One family's numbers: (name, codes, width_at_border, total_width, reversed_border, bits).
type Layout = (&'static str, u32, u32, u32, bool, u32);

impl TagFamily {
    /// Every family, in the order of [`UnknownFamily`]'s list.
    pub const ALL: [TagFamily; 8] = [
        TagFamily::Tag16h5,
        TagFamily::Tag25h9,
        TagFamily::Tag36h11,
        TagFamily::TagCircle21h7,
        TagFamily::TagCircle49h12,
        TagFamily::TagCustom48h12,
        TagFamily::TagStandard41h12,
        TagFamily::TagStandard52h13,
    ];

    /// The numbers of libapriltag 3.3's family struct (checked against it in a unit test).
    fn layout(&self) -> Layout {
        match self {
            TagFamily::Tag16h5 => ("tag16h5", 30, 6, 8, false, 16),
            TagFamily::Tag25h9 => ("tag25h9", 35, 7, 9, false, 25),
            TagFamily::Tag36h11 => ("tag36h11", 587, 8, 10, false, 36),
            TagFamily::TagCircle21h7 => ("tagCircle21h7", 38, 5, 9, true, 21),
            TagFamily::TagCircle49h12 => ("tagCircle49h12", 65535, 5, 11, true, 49),
            TagFamily::TagCustom48h12 => ("tagCustom48h12", 42211, 6, 10, true, 48),
            TagFamily::TagStandard41h12 => ("tagStandard41h12", 2115, 5, 9, true, 41),
            TagFamily::TagStandard52h13 => ("tagStandard52h13", 48714, 6, 10, true, 52),
        }
    }

    /// libapriltag's name of the family.
    pub fn name(&self) -> &'static str {
        self.layout().0
    }

    /// Number of codes in the family (valid ids are 0..count).
    pub fn count(&self) -> u32 {
        self.layout().1
    }

    /// The quad the detector finds is light inside a dark ring (libapriltag's
    /// `reversed_border`), not a dark square on light.
    pub fn reversed_border(&self) -> bool {
        self.layout().4
    }

    /// Cells across the square the detector finds (width_at_border): the tag size's cells.
    pub fn border_cells(&self) -> f64 {
        self.layout().2 as f64
    }

    /// Cells across the library's whole bitmap (total_width): for the reversed-border
    /// families more than `border_cells() + 2`, the data bits lying outside the square.
    pub fn total_cells(&self) -> u32 {
        self.layout().3
    }

    /// Data bits per code (nbits).
    pub fn bits(&self) -> u32 {
        self.layout().5
    }

    /// Cells across the tag as printed, with a white margin of one cell beyond its outermost
    /// dark cells: the bitmap for tag16h5, tag25h9 and tag36h11 (theirs is the margin), the
    /// bitmap and one cell on each side for the others.
    pub fn printed_cells(&self) -> u32 {
        self.total_cells() + if self.reversed_border() { 2 } else { 0 }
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
        // libapriltag's name or it without "tag" ("standard41h12"), in any case, or its last
        // part ("41h12").
        TagFamily::ALL
            .into_iter()
            .find(|f| {
                let name = f.name();
                let short = &name[3..];
                let digits = short.trim_start_matches(|c: char| c.is_ascii_alphabetic());
                s.eq_ignore_ascii_case(name) || s.eq_ignore_ascii_case(short) || s == digits
            })
            .ok_or_else(|| UnknownFamily(s.to_string()))
    }
}

/// A tag family's name that vservo does not know.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("unknown tag family {name:?} (known: {known})", name = .0, known = known_families())]
pub struct UnknownFamily(pub String);

/// Every family's name, comma-separated.
fn known_families() -> String {
    TagFamily::ALL.iter().map(|f| f.name()).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_family_parses_by_name_and_short_forms_and_round_trips_through_serde() {
        for f in TagFamily::ALL {
            assert_eq!(f.name().parse::<TagFamily>(), Ok(f));
            assert_eq!(serde_json::to_string(&f).unwrap(), format!("\"{}\"", f.name()));
            assert_eq!(serde_json::from_str::<TagFamily>(&format!("\"{}\"", f.name())).unwrap(), f);
            assert_eq!(f.to_string(), f.name());
        }
        for (short, f) in [
            ("36h11", TagFamily::Tag36h11),
            ("16h5", TagFamily::Tag16h5),
            ("standard41h12", TagFamily::TagStandard41h12),
            ("41h12", TagFamily::TagStandard41h12),
            ("circle21h7", TagFamily::TagCircle21h7),
            ("52h13", TagFamily::TagStandard52h13),
            ("custom48h12", TagFamily::TagCustom48h12),
        ] {
            assert_eq!(short.parse::<TagFamily>(), Ok(f), "{short}");
        }
        let e = "tag36h10".parse::<TagFamily>().unwrap_err().to_string();
        for f in TagFamily::ALL {
            assert!(e.contains(f.name()), "{e}");
        }
        assert_eq!("tagcircle21h7".parse::<TagFamily>(), Ok(TagFamily::TagCircle21h7));
        assert!("21h8".parse::<TagFamily>().is_err() && "tag".parse::<TagFamily>().is_err());
    }
}
