//! vservo — homography-based adaptive visual servo tracking after Chen, Dawson, Dixon and
//! Behal, "Adaptive Homography-Based Visual Servo Tracking for a Fixed Camera Configuration
//! With a Camera-in-Hand Extension", IEEE TCST 13(5), 2005. Equation numbers in the docs
//! are the paper's.
//!
//! Layers, each importing only those below it (`tests/layers.rs` keeps it so):
//!
//! | layer    | what                                                                    | needs |
//! |----------|-------------------------------------------------------------------------|-------|
//! | `viz`    | Rerun: entities, blueprint, sinks                                       | feature `viz` (rerun) |
//! | `run`    | the settings and the one-frame step (`Runner`), the pipeline's threads and sinks, ROS 2 out, stop | settings, step: nothing; the rest: `vision` |
//! | `io`     | plan file; camera files, frame sources, calibration, datasets           | plan: nothing; the rest: `vision` (OpenCV) |
//! | `sim`    | the paper's scenario, the plant, ideal features, the renderer           | nothing |
//! | `vision` | gray images, corner refinement; AprilTag detection, tracking window     | detect, track: `vision` (libapriltag) |
//! | `core`   | camera + lens, SO(3), homography, signals, control laws, splines, filters, boards, robot frames | nalgebra, serde |
//!
//! `cargo build --no-default-features` builds `core`, `sim`, `vision::{image, tag, corners}`,
//! `io::plan` and `run::step` without OpenCV, AprilTag or Rerun: the control laws, the
//! homography and its decomposition, the plan file, the splines, the synthetic plant and the
//! runner that turns detections into commands (lost-tag hold, time-step bounding, filters,
//! boards).

pub mod core;
pub mod io;
pub mod run;
pub mod sim;
pub mod vision;
#[cfg(feature = "viz")]
pub mod viz;
