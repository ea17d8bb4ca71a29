//! Pixels to corners: the gray image, AprilTag detection (the only user of libapriltag),
//! the sub-pixel corner refinement, and the tracking window.
//!
//! `image` and `corners` are plain Rust and always built; `detect` and `track` need the
//! `vision` feature (libapriltag). Imports only `core`.

pub mod corners;
#[cfg(feature = "vision")]
pub mod detect;
pub mod image;
#[cfg(feature = "vision")]
pub mod track;
