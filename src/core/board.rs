//! Boards of several tags on one plane (the paper's footnote 1: more points, a better
//! homography). A board lists, per tag, its id and its four outer-border corners s_1..s_4 in
//! the target plane (metres, x right, y up, as [`crate::core::target`] orders a tag's corners). The
//! target points are all the tags' corners in the file's order; O_1 is the first tag's s_1.
//! Every visible tag's corners enter the homography; the others are completed through it, so
//! that the controller, the filter and the plan always see the full list.
//!
//! Never touches: I/O, OpenCV, AprilTag, Rerun.

use nalgebra::{Point2, Vector3};
use serde::{Deserialize, Serialize};

use crate::core::target::TagFamily;

/// One tag of a board.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoardTag {
    pub id: u32,
    /// s_1..s_4 (bottom-right, top-right, top-left, bottom-left of the printed tag), metres.
    pub corners: [[f64; 2]; 4],
}

/// Several tags of one family on one plane.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Board {
    pub family: TagFamily,
    pub tags: Vec<BoardTag>,
}

impl Board {
    /// An R × C grid of square tags of edge `tag_size_m` (their black borders), `gap_m` apart,
    /// centred on the origin; ids from `first_id`, row by row from the top left.
    pub fn grid(family: TagFamily, rows: u32, cols: u32, tag_size_m: f64, gap_m: f64, first_id: u32) -> Self {
        let pitch = tag_size_m + gap_m;
        let (w, h) = (cols as f64 * pitch - gap_m, rows as f64 * pitch - gap_m);
        let mut tags = Vec::new();
        for r in 0..rows {
            for c in 0..cols {
                let (x0, y1) = (-w / 2.0 + c as f64 * pitch, h / 2.0 - r as f64 * pitch);
                let (x1, y0) = (x0 + tag_size_m, y1 - tag_size_m);
                tags.push(BoardTag { id: first_id + r * cols + c, corners: [[x1, y0], [x1, y1], [x0, y1], [x0, y0]] });
            }
        }
        Self { family, tags }
    }

    /// Checks ids (in the family, unique), corners (finite, a non-degenerate quad each).
    pub fn validate(&self) -> Result<(), BoardError> {
        if self.tags.is_empty() {
            return Err(BoardError::NoTags);
        }
        let mut ids: Vec<u32> = self.tags.iter().map(|t| t.id).collect();
        ids.sort_unstable();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            return Err(BoardError::DuplicateId(w[0]));
        }
        for t in &self.tags {
            if t.id >= self.family.count() {
                return Err(BoardError::IdNotInFamily { id: t.id, family: self.family });
            }
            if t.corners.iter().flatten().any(|v| !v.is_finite() || v.abs() > 1e3) {
                return Err(BoardError::BadCorners(t.id));
            }
            let p: Vec<Point2<f64>> = t.corners.iter().map(|c| Point2::new(c[0], c[1])).collect();
            let area = 0.5 * (0..4).map(|i| p[i].x * p[(i + 1) % 4].y - p[(i + 1) % 4].x * p[i].y).sum::<f64>();
            if !(area.abs() > 1e-8) {
                return Err(BoardError::NoArea(t.id));
            }
        }
        Ok(())
    }

    /// All target points (every tag's s_1..s_4 in order), z = 0; O_1 first.
    pub fn points(&self) -> Vec<Vector3<f64>> {
        self.tags.iter().flat_map(|t| t.corners.iter().map(|c| Vector3::new(c[0], c[1], 0.0))).collect()
    }

    /// The same in the plane (x, y).
    pub fn plane_points(&self) -> Vec<Point2<f64>> {
        self.tags.iter().flat_map(|t| t.corners.iter().map(|c| Point2::new(c[0], c[1]))).collect()
    }

    /// Where tag `id`'s corners are in [`Board::points`].
    pub fn index_of(&self, id: u32) -> Option<usize> {
        self.tags.iter().position(|t| t.id == id).map(|k| 4 * k)
    }

    /// The board among a frame's tags (id and corners each, in any order; tags of other ids are
    /// ignored): its points seen, as (index into [`Board::points`], pixel), the ids used
    /// (sorted) and which of `tags` they are. The one rule vsplan and the runner share.
    pub fn match_tags(&self, tags: &[(u32, [Point2<f64>; 4])]) -> Result<BoardView, BoardMatch> {
        let mut view = BoardView::default();
        for (n, (id, corners)) in tags.iter().enumerate() {
            if let Some(k) = self.index_of(*id) {
                if view.ids.contains(id) {
                    return Err(BoardMatch::SeenTwice(*id));
                }
                view.ids.push(*id);
                view.used.push(n);
                view.seen.extend(corners.iter().enumerate().map(|(i, p)| (k + i, *p)));
            }
        }
        if view.ids.is_empty() {
            return Err(BoardMatch::NoneSeen { others: tags.len() });
        }
        view.ids.sort_unstable();
        Ok(view)
    }

    /// Edge of the first tag (its s_1 → s_2), metres.
    pub fn first_tag_size(&self) -> f64 {
        let c = &self.tags[0].corners;
        (c[1][0] - c[0][0]).hypot(c[1][1] - c[0][1])
    }

    /// Parses and checks a board file's text.
    pub fn from_json(text: &str) -> Result<Self, BoardError> {
        let b: Board = serde_json::from_str(text).map_err(|e| BoardError::Json(e.to_string()))?;
        b.validate()?;
        Ok(b)
    }
}

/// A board file that is not one (its JSON, or what it says).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BoardError {
    /// Not a board's JSON (serde's words).
    #[error("{0}")]
    Json(String),
    #[error("the board has no tags")]
    NoTags,
    #[error("tag id {0} appears twice")]
    DuplicateId(u32),
    #[error("tag id {id} is not in {family} (0..{})", family.count())]
    IdNotInFamily { id: u32, family: crate::core::target::TagFamily },
    #[error("tag {0}: corners must be finite metres")]
    BadCorners(u32),
    #[error("tag {0}: its corners enclose no area")]
    NoArea(u32),
}

/// A board's tags found in one frame ([`Board::match_tags`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BoardView {
    /// (index into the board's points, pixel) of every corner of every board tag seen.
    pub seen: Vec<(usize, Point2<f64>)>,
    /// The ids of the board's tags seen, sorted.
    pub ids: Vec<u32>,
    /// Which of the frame's tags those are (indices into what was matched).
    pub used: Vec<usize>,
}

/// Why a frame's tags do not measure a board.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BoardMatch {
    #[error("tag {0} seen twice")]
    SeenTwice(u32),
    #[error("no tag of the board seen ({others} other tags)")]
    NoneSeen { others: usize },
}

/// Every point of a plane seen at `pixels[i]` for the points `seen[i]` (indices into
/// `plane`), completed through the plane-to-image homography fitted to the seen ones (at
/// least 4). The seen points keep their own pixels.
pub fn complete(plane: &[Point2<f64>], seen: &[(usize, Point2<f64>)]) -> Option<Vec<Point2<f64>>> {
    if seen.len() < 4 || seen.iter().any(|(i, _)| *i >= plane.len()) {
        return None;
    }
    let src: Vec<Point2<f64>> = seen.iter().map(|(i, _)| plane[*i]).collect();
    let dst: Vec<Point2<f64>> = seen.iter().map(|(_, p)| *p).collect();
    let h = crate::core::geometry::homography::estimate(&src, &dst).ok()?;
    let mut out: Vec<Point2<f64>> = plane
        .iter()
        .map(|q| {
            let v = h * Vector3::new(q.x, q.y, 1.0);
            Point2::new(v.x / v.z, v.y / v.z)
        })
        .collect();
    for (i, p) in seen {
        out[*i] = *p;
    }
    out.iter().all(|p| p.x.is_finite() && p.y.is_finite()).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grid_is_centred_and_ordered_like_a_tag() {
        let b = Board::grid(TagFamily::Tag36h11, 2, 2, 0.08, 0.02, 10);
        b.validate().unwrap();
        assert_eq!(b.tags.iter().map(|t| t.id).collect::<Vec<_>>(), vec![10, 11, 12, 13]);
        let p = b.points();
        let centre = p.iter().fold(Vector3::zeros(), |a, q| a + q) / p.len() as f64;
        assert!(centre.norm() < 1e-12);
        // Tag 10 is top-left; its s_1 is its bottom-right corner.
        assert!((p[0] - Vector3::new(-0.01, 0.01, 0.0)).norm() < 1e-12, "{}", p[0]);
        assert!((b.first_tag_size() - 0.08).abs() < 1e-12);
        assert_eq!(b.index_of(13), Some(12));
    }

    #[test]
    fn bad_boards_are_refused() {
        let mut b = Board::grid(TagFamily::Tag36h11, 1, 2, 0.1, 0.02, 0);
        b.tags[1].id = 0;
        assert!(b.validate().unwrap_err().to_string().contains("twice"));
        b.tags[1].id = 9999;
        assert!(b.validate().unwrap_err().to_string().contains("not in"));
        b.tags[1].id = 1;
        b.tags[1].corners = [[0.0, 0.0]; 4];
        assert!(b.validate().unwrap_err().to_string().contains("no area"));
        assert!(Board::from_json("{\"family\": \"tag36h11\", \"tags\": []}")
            .unwrap_err()
            .to_string()
            .contains("no tags"));
    }

    #[test]
    fn completion_recovers_hidden_points() {
        let b = Board::grid(TagFamily::Tag36h11, 2, 2, 0.08, 0.02, 0);
        let plane = b.plane_points();
        let h = nalgebra::Matrix3::new(900.0, 30.0, 250.0, -20.0, 880.0, 260.0, 0.05, -0.08, 1.0);
        let img: Vec<Point2<f64>> = plane
            .iter()
            .map(|q| {
                let v = h * Vector3::new(q.x, q.y, 1.0);
                Point2::new(v.x / v.z, v.y / v.z)
            })
            .collect();
        // Only the last tag seen.
        let seen: Vec<(usize, Point2<f64>)> = (12..16).map(|i| (i, img[i])).collect();
        let all = complete(&plane, &seen).unwrap();
        for (a, b) in all.iter().zip(&img) {
            assert!((a - b).norm() < 1e-6, "{a} vs {b}");
        }
        assert!(complete(&plane, &seen[..3]).is_none());
    }
}
