//! vservo — homography-based adaptive visual servo tracking after Chen, Dawson, Dixon and
//! Behal, "Adaptive Homography-Based Visual Servo Tracking for a Fixed Camera Configuration
//! With a Camera-in-Hand Extension", IEEE TCST 13(5), 2005. Equation numbers in the docs
//! are the paper's.
//!
//! The math core (`camera`, `distortion`, `geometry`, `signals`, `measure`, `control`, `spline`,
//! `filter`, `desired`, `target`, `board`, `robot`, `sim`) depends on nalgebra only: no OpenCV, AprilTag or
//! Rerun, no files.

pub mod board;
pub mod calibrate;
pub mod camera;
pub mod camera_file;
pub mod cli;
pub mod control;
pub mod dataset;
pub mod desired;
pub mod corners;
pub mod detect;
pub mod distortion;
pub mod filter;
pub mod geometry;
pub mod image;
pub mod measure;
pub mod pipeline;
pub mod plan;
pub mod rng;
pub mod robot;
pub mod run;
pub mod signals;
pub mod source;
pub mod sim;
pub mod spline;
pub mod stop;
pub mod target;
pub mod track;
pub mod viz;
