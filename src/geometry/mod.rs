//! Geometry of the paper: rotations (so3) and homographies (homography).
//! Never touches: I/O, OpenCV, AprilTag, Rerun.
pub mod homography;
pub mod so3;
