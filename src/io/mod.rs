//! Files and devices: the plan file, camera files, frame sources (image folders, videos,
//! live and network cameras, pipes, ROS 2 image topics, rosbag2 recordings), calibration,
//! generated datasets.
//!
//! `plan` is plain Rust (serde_json) and always built; the rest needs the `vision` feature
//! (OpenCV's imgcodecs, videoio and calib3d, libapriltag). Imports `core`, `vision`, `sim`.

#[cfg(feature = "ros2")]
pub mod bag;
#[cfg(feature = "vision")]
pub mod calibrate;
#[cfg(feature = "vision")]
pub mod camera_file;
#[cfg(feature = "vision")]
pub mod dataset;
pub mod disk;
#[cfg(feature = "vision")]
pub mod image;
pub mod notice;
pub mod plan;
#[cfg(feature = "ros2")]
pub mod ros2;
#[cfg(feature = "vision")]
pub mod source;
#[cfg(feature = "vision")]
pub mod video_writer;
