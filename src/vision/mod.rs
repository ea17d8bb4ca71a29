//! Pixels to corners: the gray image, what a detection is (`tag`: corners, their source and
//! the rule that chooses them, how the tag was found), AprilTag detection (`detect`, the only
//! user of libapriltag's detector), the tag bit patterns (`bitmap`), the sub-pixel corner
//! refinement (`corners`), a truth-free check of corners (`edge_check`), and the tracking window
//! (`track`).
//!
//! `image`, `tag`, `corners` and `edge_check` are plain Rust and always built; `detect`,
//! `bitmap` and `track` need the `vision` feature (libapriltag). Imports only `core`.

#[cfg(feature = "vision")]
pub mod bitmap;
pub mod corners;
#[cfg(feature = "vision")]
pub mod detect;
pub mod edge_check;
pub mod image;
pub mod tag;
#[cfg(feature = "vision")]
pub mod track;
