//! A run's Rerun logger from its configuration (`--save`, `--connect`, `--spawn`): the
//! recording opened and laid out, the video asset when the source has one and the disk room
//! for it, the logger on its own thread.

use crate::io::plan::Plan;
use crate::run::config::RunConfig;
use crate::run::pipeline::{Input, VizSink};

use super::{open_run, room_for_video_asset, room_for_video_stream, setup_run, video_asset, video_stream};
use super::{viewer_address, RunLogger, Sink, Video, VizError};

/// Why the run's viewer or recording cannot be had.
#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    /// `--connect` names no viewer's address (bad input).
    #[error("--connect {0}")]
    BadAddress(VizError),
    /// `--require-viewer`, and nothing answers.
    #[error("no Rerun viewer at {url} ({why}) and --require-viewer was given")]
    Required { url: String, why: String },
    #[error(transparent)]
    Recording(#[from] VizError),
}

impl ViewerError {
    pub fn is_bad_input(&self) -> bool {
        matches!(self, ViewerError::BadAddress(_))
    }
}

/// The logger the configuration asks for (None: no recording, no viewer), and what to say
/// (no viewer answering, no room for the video asset).
pub fn run_logger(cfg: &RunConfig, plan: &Plan, input: &Input) -> Result<(Option<VizSink>, Vec<String>), ViewerError> {
    let o = &cfg.outputs;
    let mut notes = Vec::new();
    if let Some(u) = &o.connect {
        viewer_address(u).map_err(ViewerError::BadAddress)?;
    }
    let sink = match Sink::from_args(o.save.as_deref(), o.connect.as_deref(), o.spawn) {
        Ok(s) => s,
        Err(e) if o.require_viewer => return Err(ViewerError::Required { url: e.url, why: e.why }),
        Err(e) => {
            notes.push(format!("warning: no Rerun viewer at {} ({}); running without it", e.url, e.why));
            None
        }
    };
    let Some(s) = &sink else { return Ok((None, notes)) };
    let rec = open_run(s, o.figures, plan)?;
    setup_run(&rec, plan)?;
    let video = if let Some((codec, p)) = input.video_stream() {
        // Written a sample a frame: a disk without room for all of it gets the frames that
        // fit (the disk watch closes the recording whole), said before the run.
        if let Err(why) = room_for_video_stream(s, p) {
            notes.push(format!("warning: {why}"));
        }
        video_stream(&rec, codec)?;
        Video::Stream
    } else if let Some(p) = input.video_asset() {
        // A disk without room for the asset (written first): the frames go in as images.
        match room_for_video_asset(s, p) {
            Ok(()) => {
                video_asset(&rec, p)?;
                Video::Asset
            }
            Err(why) => {
                notes.push(format!("warning: {why}"));
                Video::Images
            }
        }
    } else {
        Video::Images
    };
    let recycle = input.recycler();
    let mut logger = RunLogger::new(rec, plan.camera, video, (2.0 * cfg.fps().max(1.0)).round() as usize);
    // A viewer over the network may vanish: bound the wait for its final flush (the logger's
    // own flush gives up 0.5 s before the logger is left behind).
    logger = logger.with_series_rows(s.series_rows()).with_frame_rows(s.frame_rows());
    let (within, what) = (s.flush_bound(), s.describe());
    if let Some(w) = within {
        logger = logger.with_flush_timeout(w - std::time::Duration::from_millis(500));
    }
    if let Sink::Save(p) = s {
        logger = logger.with_disk_watch(p);
    }
    Ok((Some(VizSink::spawn(Box::new(logger), recycle, within, &what)), notes))
}
