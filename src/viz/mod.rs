//! The Rerun recording: entity layout, styling and the default blueprint. The only module
//! that touches `rerun`.
//!
//! Entities: `world` is the camera frame (RDF). `world/camera/image` holds the Pinhole
//! (the frustum in 3D) and the frame — a video asset plus per-frame references for MP4
//! videos, else JPEG at a chosen rate — with overlays `.../corners` (current, green),
//! `.../desired` (orange), `.../reference` (blue), `.../truth` (exact projections, synthetic),
//! `.../track` (the current corners' last 2 s).
//! `world/target/{estimate,truth,reference}`: the target's pose (transform + tag outline).
//! Series: `signals/e_v/{u,v,log_alpha}`, `signals/e_omega/{x,y,z}`, `command/v/*`,
//! `command/omega/*`, `estimate/z1_star`, `estimate/s1/*`, `truth/e_v/*`, `truth/e_omega/*`;
//! for plans `plan/p_ed/*`, `plan/theta_d/*` (samples as points, the spline as a line).
//! Timelines: `frame` (sequence) and `time` (seconds).
//!
//! Rooms: `sink` (where a recording goes, opening it), `blueprint` (the layouts), `style`
//! (colours and the shapes drawn), `run` (a vsrun recording and its logger), `columns` (its
//! per-frame entities, sent as columns), `plan` (a
//! plan's recording), `record` (`vsplan record`'s live view).

/// Why a recording or a viewer failed.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// A `--connect` URL that is not a viewer's.
    #[error("{0}")]
    Url(String),
    /// Nothing answers at a viewer's address.
    #[error("{0}")]
    Unreachable(String),
    #[error(transparent)]
    Stream(#[from] rerun::RecordingStreamError),
    #[error(transparent)]
    Serialize(#[from] rerun::SerializationError),
    #[error(transparent)]
    Image(#[from] crate::io::image::ImageError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Flush(#[from] rerun::sink::SinkFlushError),
    #[error("{0}")]
    Other(String),
}

/// A [`VizError::Other`] from a format string.
macro_rules! viz_error {
    ($($t:tt)*) => { $crate::viz::VizError::Other(format!($($t)*)) };
}

/// The application id of every recording vservo writes.
const APP: &str = "vservo";

mod blueprint;
mod columns;
mod outputs;
mod plan;
mod record;
mod run;
mod sink;
mod style;

pub use blueprint::{scene_eye, Figures};
pub use outputs::{run_logger, ViewerError};
pub use plan::log_plan;
pub use record::RecordView;
pub use run::{room_for_video_asset, room_for_video_stream, setup_run, video_asset, video_stream};
pub use run::{CornerTracks, RunLogger, SeriesBatch, Video};
pub use sink::{
    check_viewer, ends_with_rrd_footer, open_plan, open_run, spawn_options, viewer_address, NoViewer, Sink,
    FILE_BATCHING,
};
pub use style::{
    corners, log_camera, reference, scalar, set_time, style, target_pose, AXES, BLUE, GRAY, GREEN, ORANGE, WINDOW,
};
