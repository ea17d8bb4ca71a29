//! The math core: the paper's geometry, signals, control laws, splines and filters, and the
//! plain data they work on (cameras and lenses, targets and boards, robot frames).
//!
//! Depends on nalgebra and serde only: no OpenCV, AprilTag or Rerun, no files, no threads.
//! Imports nothing from the layers above it (`vision`, `sim`, `io`, `run`, `viz`).

pub mod board;
pub mod camera;
pub mod control;
pub mod desired;
pub mod distortion;
pub mod filter;
pub mod geometry;
pub mod hold;
pub mod measure;
pub mod rng;
pub mod robot;
pub mod signals;
pub mod spline;
pub mod target;
