//! Simulation: the paper's scenario (52)–(58), a camera-in-hand scenario of the same
//! scale, a rigid-body plant integrating the commanded velocities on SE(3), and the
//! closed loop with ideal (exactly projected) features.
//!
//! Never touches: OpenCV, AprilTag, Rerun, files.

pub mod degrade;
pub mod ideal;
pub mod plant;
pub mod render;
pub mod scenario;

pub use plant::Plant;
pub use scenario::Scenario;
