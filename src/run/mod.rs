//! The run: the one-frame step (measure → control → record), the pipeline's threads and
//! sinks, ROS 2 twists out and services in, rosbag2 out, ending on a signal.
//!
//! `step` (the [`step::Runner`]) is plain Rust and always built; the rest needs the `vision`
//! feature. Imports `core`, `vision`, `sim`, `io`.

#[cfg(feature = "ros2")]
pub mod config;
#[cfg(feature = "vision")]
pub mod desired;
#[cfg(feature = "vision")]
pub mod pipeline;
pub mod record;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod settings;
pub mod step;
#[cfg(feature = "vision")]
pub mod stop;
