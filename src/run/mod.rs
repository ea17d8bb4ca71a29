//! The run: the one-frame step (measure → control → record), the pipeline's threads and
//! sinks, ROS 2 twists out and services in, ending on a signal, and the pieces the command-line front ends share.
//!
//! Needs the `vision` feature. Imports `core`, `vision`, `sim`, `io`.

pub mod cli;
pub mod pipeline;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod step;
pub mod stop;
