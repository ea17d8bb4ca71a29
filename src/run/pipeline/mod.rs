//! The per-frame path of `vsrun` as a library type: source → tracker (detect) → runner
//! (measure, control) → sinks.
//!
//! Threads: a decoded source (video file, image folder, live camera) runs on its own
//! thread ([`Decoder`]) that decodes and converts to gray into recycled buffers, feeding a
//! bounded queue of two frames — or, for a live camera, a slot that keeps only the newest
//! frame (older ones are dropped and counted, never queued). The synthetic source renders
//! on the command's path, since its next frame depends on the command. The JSON-lines
//! writer and the Rerun logger each run on their own thread ([`Outputs`]): the command for
//! frame k is handed to them before frame k + 1 is detected, and neither a slow disk nor a
//! slow viewer delays a command. A recorded source ([`Input::is_live`] false: a file, a
//! folder, a lockstep pipe, the synthetic loop) has no deadline, so before its next frame the
//! run waits for a logger that is behind rather than leave a frame or an image out of the
//! recording; a live one drops images instead, counted.
//!
//! Rooms: `decoder` (the source's thread and its queue or newest-frame slot), `sinks` (the
//! JSON-lines and Rerun threads, the command sinks' interface), `summary` (what a run
//! measured); this file holds the loop.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use crate::core::robot::Mounting;

use crate::io::source::{Detected, Frame, FrameSource, SourceError};
use crate::run::record::FrameRecord;
use crate::run::step::Runner;
use crate::sim::Scenario;
use crate::vision::image::GrayImage;
use crate::vision::tag::FoundBy;
use crate::vision::track::Tracker;

#[cfg(feature = "ros2")]
mod bag;
mod decoder;
mod sinks;
mod summary;

#[cfg(feature = "ros2")]
pub use bag::{camera_info_of, BagImages, BagRecordSettings, BagSink};

pub use decoder::{Decoder, Feed, Input, Stage};
pub use sinks::{
    CommandSink, FrameLogger, JsonlSink, LogError, SinkError, SinkReport, VizFrame, VizSink, MAX_VIZ_QUEUE,
};
pub use summary::{percentile, ErrorRms, Profile, Summary};

/// Switches set from outside the run (ROS 2 services, MoveIt Servo's status, TF), read once
/// a frame.
#[derive(Debug, Default)]
pub struct Remote {
    /// Cleared: zero commands, estimates held, the plan's clock stopped.
    pub disabled: AtomicBool,
    /// Set: the next frame starts the plan from t = 0 with the initial estimates.
    pub restart: AtomicBool,
    /// Set while the run holds as when disabled for the robot's reason (MoveIt Servo reports
    /// a halt; the camera's mount is not yet in TF): zero commands, estimates and the plan's
    /// clock held, the reason in each such frame's record; cleared, the run resumes.
    pub hold: Mutex<Option<Held>>,
    /// A new mounting (from TF, as the arm moves), taken for the next frame's command.
    pub mounting: Mutex<Option<Mounting>>,
}

/// Why the run holds without being disabled.
#[derive(Clone, Debug, PartialEq)]
pub enum Held {
    /// MoveIt Servo reports a halt (a singularity, a collision, a joint bound): its words.
    ServoHalt(String),
    /// The transform the command frame needs is not yet in TF: which one.
    AwaitingMount(String),
}

impl Held {
    /// The record's reason.
    pub fn reason(&self) -> String {
        match self {
            Held::ServoHalt(why) => format!("held: MoveIt Servo halted ({why})"),
            Held::AwaitingMount(which) => format!("held: waiting for the transform {which} from TF"),
        }
    }
}

impl Remote {
    /// Holds for `why` (None: resumes).
    pub fn set_hold(&self, why: Option<Held>) {
        *self.hold.lock().unwrap_or_else(|e| e.into_inner()) = why;
    }
}

/// The sinks of a run.
#[derive(Default)]
pub struct Outputs {
    pub jsonl: Option<JsonlSink>,
    pub viz: Option<VizSink>,
    /// The run as a rosbag2 (`--record-bag`).
    #[cfg(feature = "ros2")]
    pub bag: Option<BagSink>,
    /// Sinks on the command's path, in order.
    pub commands: Vec<Box<dyn CommandSink>>,
    /// Images to the logger at most this often (per second of stream time); 0: none.
    /// (Video assets need none: the logger refers to the file's frames.)
    pub image_fps: f64,
    /// Images in flight to the logger at most: from a live source, images are skipped
    /// (counted) while the logger is this many frames behind; from a recorded one the run
    /// waits for it instead.
    pub max_backlog: usize,
    /// Frames to the logger at most this often (per second of stream time; infinite: every
    /// frame). A 1 kHz ideal-feature loop outruns the logger by ten times.
    pub log_fps: f64,
}

/// When the next image and the next frame go to the logger (stream time).
struct Schedule {
    image: f64,
    log: f64,
}

/// Tracker + runner, and the truth of synthetic runs.
pub struct Pipeline {
    pub tracker: Tracker,
    pub runner: Runner,
    /// Synthetic runs: truth against this scenario's desired trajectory.
    pub scenario: Option<Scenario>,
    /// Frames after this stream time are not processed.
    pub duration_secs: f64,
    /// Switches from outside (None: none).
    pub remote: Option<Arc<Remote>>,
}

/// The plan's clock against the stream's: the plan's time is the stream's less `offset`,
/// which grows while the run is paused (the plan waits) and jumps on a restart.
#[derive(Clone, Copy, Debug, Default)]
struct PlanClock {
    offset: f64,
    last_stream: Option<f64>,
}

impl PlanClock {
    /// The plan's time of a frame at stream time `t`; `paused`: the plan does not advance
    /// since the previous frame; `restart`: this frame is the plan's t = 0.
    fn at(&mut self, t: f64, paused: bool, restart: bool) -> f64 {
        if restart {
            self.offset = t;
        } else if let (true, Some(prev)) = (paused, self.last_stream) {
            self.offset += (t - prev).max(0.0);
        }
        self.last_stream = Some(t);
        t - self.offset
    }
}

impl Pipeline {
    /// Runs until the input ends, `duration_secs` passes or `stop` is set. `on_frame` is
    /// called after each frame's command was handed to the sinks (e.g. a progress bar).
    pub fn run(
        &mut self,
        mut input: Input,
        mut outputs: Outputs,
        stop: &AtomicBool,
        mut on_frame: impl FnMut(&FrameRecord),
    ) -> Result<Summary, RunError> {
        let start = Instant::now();
        let mut sum = Summary::default();
        let cap = input.len_hint().unwrap_or(1024).min(1 << 20) as usize;
        sum.latency_window_us.reserve(cap);
        let mut schedule = Schedule { image: f64::NEG_INFINITY, log: f64::NEG_INFINITY };
        // Frame buffers go back to the source from the command's path and the logger.
        let recycler = input.recycler();
        let mut failure: Option<RunError> = None;
        let mut clock = PlanClock::default();
        // The index the source's next frame will have (a stall's record borrows it).
        let mut next_index = 0u64;
        // A recorded source has no deadline: the run waits for the logger rather than leave a
        // frame or an image out of the recording (a live one drops them, counted).
        let wait_for_logger = (!input.is_live()).then_some(stop);
        // Frames' encoded samples go to the logger only when the recording is a video stream
        // (not from a live feed, whose left-out frames would break the stream's decoding).
        let stream = input.video_stream().is_some();
        // Frames held for MoveIt Servo's halts and for the mount from TF (counted as paused
        // by the summary's count, moved to their own counts at the end).
        let (mut servo_halted, mut mount_awaited) = (0u64, 0u64);
        let mut mount_grace = true;
        while !stop.load(Ordering::SeqCst) {
            match sinks_health(&outputs) {
                Health::Good => {}
                Health::ReaderGone => {
                    // The plant reading the commands went away: nobody to command.
                    sum.reader_gone = true;
                    break;
                }
                Health::Failed(e) => {
                    failure = Some(e);
                    break;
                }
            }
            let t0 = Instant::now();
            let mut fr = match next_input(&mut input, stop, &mut sum, t0) {
                Next::Frame(f) => f,
                Next::NoFrame { index, time_secs, what } => {
                    // A frame that did not decode (`index` its own), or none for a while from a
                    // stalled live source (no index: the source's next one is borrowed): a lost
                    // frame, the command the lost-tag policy gives, a record that says why.
                    let stalled = index.is_none();
                    if !stalled && time_secs > self.duration_secs + 1e-9 {
                        break;
                    }
                    if stalled {
                        sum.stalls += 1;
                    } else {
                        sum.unreadable += 1;
                        sum.first_unreadable.get_or_insert(what.clone());
                    }
                    let t = clock.at(time_secs, self.paused(), false);
                    let (mut record, _) = self.runner.step_unreadable(index.unwrap_or(next_index), t, what);
                    if stalled {
                        record.stalled_source();
                    }
                    let (record, undelivered) = hand_off(
                        &mut sum,
                        record,
                        t0,
                        (None, None),
                        &mut outputs,
                        &mut schedule,
                        &recycler,
                        wait_for_logger,
                    );
                    on_frame(&record);
                    if let Some(e) = undelivered {
                        failure = Some(e);
                        break;
                    }
                    continue;
                }
                Next::End => break,
                Next::Failed(e) => {
                    failure = Some(e);
                    break;
                }
            };
            if fr.time_secs > self.duration_secs + 1e-9 {
                let _ = recycler.send(fr.image);
                break;
            }
            next_index = fr.index + 1;
            let mut held = self.held();
            if let (Some(Held::AwaitingMount(_)), Some(r), true) =
                (&held, &self.remote, std::mem::take(&mut mount_grace))
            {
                // The first image names the camera's frame: its transform is looked up now, a
                // moment's wait (once) rather than a first frame held for want of it.
                let until = Instant::now() + std::time::Duration::from_millis(250);
                while Instant::now() < until
                    && matches!(*r.hold.lock().unwrap_or_else(|e| e.into_inner()), Some(Held::AwaitingMount(_)))
                {
                    std::thread::sleep(std::time::Duration::from_millis(5));
                }
                held = self.held();
            }
            let paused = held.is_some() || self.remote.as_ref().is_some_and(|r| r.disabled.load(Ordering::SeqCst));
            if let Some(m) =
                self.remote.as_ref().and_then(|r| r.mounting.lock().unwrap_or_else(|e| e.into_inner()).take())
            {
                self.runner.settings.mounting = m;
            }
            let restart = self.remote.as_ref().is_some_and(|r| r.restart.swap(false, Ordering::SeqCst));
            if restart {
                self.runner = Runner::new(self.runner.plan.clone(), self.runner.settings.clone());
                sum.restarts += 1;
            }
            fr.time_secs = clock.at(fr.time_secs, paused, restart);
            let stepped = if paused {
                let (mut record, command) = self.runner.step_paused(fr.index, fr.time_secs);
                match &held {
                    Some(h @ Held::ServoHalt(_)) => {
                        record.held_because(h.reason());
                        servo_halted += 1;
                    }
                    Some(h @ Held::AwaitingMount(_)) => {
                        record.held_because(h.reason());
                        mount_awaited += 1;
                    }
                    None => {}
                }
                Ok((record, command))
            } else {
                self.step(&fr, &mut sum)
            };
            let (mut record, command) = match stepped {
                Ok(x) => x,
                Err(e) => {
                    failure = Some(e);
                    break;
                }
            };
            if let Input::Decoded(d) = &mut input {
                record.after_stall(d.take_stall_end());
            }
            // The logger closed the recording (its disk about to fill): said with this frame.
            for m in outputs.viz.as_ref().map(|v| v.take_notices()).unwrap_or_default() {
                record.warn(m);
            }
            let t2 = Instant::now();
            if let Input::Synthetic(s) = &mut input {
                if let Some(sc) = &self.scenario {
                    record.with_truth(sc.tracking_truth(&s.truth(), fr.time_secs));
                }
                // Zero-order hold: the plant moves under this command until the next frame.
                s.feedback(&command, record.command_in.as_ref());
            }
            sum.profile.control.total += t2.elapsed();
            let image = (fr.ideal.is_none() && fr.detected.is_none()).then_some(fr.image);
            let (record, undelivered) = hand_off(
                &mut sum,
                record,
                fr.decoded_at,
                (image, fr.sample.filter(|_| stream)),
                &mut outputs,
                &mut schedule,
                &recycler,
                wait_for_logger,
            );
            on_frame(&record);
            if let Some(e) = undelivered {
                failure = Some(e);
                break;
            }
        }
        sum.interrupted = stop.load(Ordering::SeqCst);
        sum.paused = sum.paused.saturating_sub(servo_halted + mount_awaited);
        (sum.servo_halted, sum.mount_awaited) = (servo_halted, mount_awaited);
        close(input, outputs, &mut sum);
        sum.wall = start.elapsed();
        if failure.is_none() && sum.frames > 0 && sum.unreadable == sum.frames {
            return Err(RunError::NothingReadable {
                count: sum.unreadable,
                first: sum.first_unreadable.clone().unwrap_or_default(),
            });
        }
        match failure {
            Some(e) if sum.frames == 0 => Err(e),
            Some(e) => Err(RunError::After { frames: sum.frames, error: Box::new(e) }),
            None => Ok(sum),
        }
    }

    /// Whether the run is disabled from outside now, or holds for the robot's reason.
    fn paused(&self) -> bool {
        self.remote.as_ref().is_some_and(|r| {
            r.disabled.load(Ordering::SeqCst) || r.hold.lock().unwrap_or_else(|e| e.into_inner()).is_some()
        })
    }

    /// Why the run holds when it is not disabled (MoveIt Servo's halt, the mount awaited).
    fn held(&self) -> Option<Held> {
        let r = self.remote.as_ref()?;
        if r.disabled.load(Ordering::SeqCst) {
            return None;
        }
        r.hold.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// Detect and control one frame.
    fn step(
        &mut self,
        fr: &Frame,
        sum: &mut Summary,
    ) -> Result<(FrameRecord, crate::core::control::Command), RunError> {
        if let Some(ideal) = &fr.ideal {
            // Ideal features: the exact projections are the detection.
            let t2 = Instant::now();
            let (record, command) = self.runner.step_exact(fr.index, fr.time_secs, ideal.points());
            sum.profile.control.add(t2.elapsed());
            return Ok((record, command));
        }
        if let Some(detected) = &fr.detected {
            // Another detector's corners (already in s_1..s_4 order, vservo's pixels): the
            // runner takes them as it takes the tracker's.
            let t2 = Instant::now();
            let (record, command) = match detected {
                Detected::Tag(d) => self.runner.step(fr.index, fr.time_secs, d),
                Detected::Tags(tags) => self.runner.step_tags(fr.index, fr.time_secs, tags),
            };
            sum.profile.control.add(t2.elapsed());
            return Ok((record, command));
        }
        let cam = &self.runner.plan.camera;
        if (fr.image.width, fr.image.height) != (cam.width_px, cam.height_px) {
            return Err(FrameSizeMismatch {
                frame: fr.index,
                size: (fr.image.width, fr.image.height),
                camera: (cam.width_px, cam.height_px),
            }
            .into());
        }
        let t1 = Instant::now();
        let (img, shift) = match &fr.sensor {
            // Detected on the larger rendering: corners back into the camera's pixels.
            Some(s) => (&s.image, s.margin_px as f64),
            None => (&fr.image, 0.0),
        };
        // One tag, or a board's tags: looked for in a window around where they were, else in
        // the full frame; what was searched and why goes into the record either way.
        let (found_by, window, fallback, detected) = match &self.runner.plan.board {
            Some(board) => {
                let ids: Vec<u32> = board.tags.iter().map(|t| t.id).collect();
                let mut tracked = self.tracker.detect_board(img, fr.time_secs, &ids)?;
                for t in &mut tracked.detection {
                    t.shift_back(shift, shift);
                }
                (tracked.found_by, tracked.window, tracked.fallback, Detected::Tags(tracked.detection))
            }
            None => {
                let tracked = self.tracker.detect(img, fr.time_secs)?;
                let detection =
                    if shift != 0.0 { tracked.detection.shifted_back(shift, shift) } else { tracked.detection };
                (tracked.found_by, tracked.window, tracked.fallback, Detected::Tag(detection))
            }
        };
        match found_by {
            FoundBy::Window => sum.profile.detect_window.add(t1.elapsed()),
            FoundBy::Full => sum.profile.detect_full.add(t1.elapsed()),
        }
        let t2 = Instant::now();
        let (mut record, command) = match &detected {
            Detected::Tag(d) => self.runner.step(fr.index, fr.time_secs, d),
            Detected::Tags(tags) => self.runner.step_tags(fr.index, fr.time_secs, tags),
        };
        record.searched(
            found_by,
            window.map(|r| [r.x0 as f64, r.y0 as f64, r.width as f64, r.height as f64]),
            shift,
            fallback,
        );
        sum.profile.control.add(t2.elapsed());
        let held = self.runner.take_hold_limits_time();
        if !held.is_zero() {
            sum.profile.hold_limits.add(held);
        }
        Ok((record, command))
    }
}

/// What the sinks say of themselves before a frame: go on, or end the run.
enum Health {
    Good,
    /// The reader of the JSON lines on standard output went away (a broken pipe).
    ReaderGone,
    Failed(RunError),
}

fn sinks_health(outputs: &Outputs) -> Health {
    if outputs.jsonl.as_ref().is_some_and(|j| j.reader_gone()) {
        return Health::ReaderGone;
    }
    if let Some(why) = outputs.viz.as_ref().and_then(|v| v.failed()) {
        return Health::Failed(RunError::SinkDied(why));
    }
    // Commands no longer reach their reader, and it cannot tell: end the run.
    match outputs.jsonl.as_ref().and_then(|j| j.failed()) {
        Some(why) => Health::Failed(RunError::Jsonl(why)),
        None => Health::Good,
    }
}

/// The end of a run: the decoder stopped, every sink finished (the command sinks' last zero
/// twist, the JSON lines and the recording closed), what they report into the summary.
fn close(input: Input, mut outputs: Outputs, sum: &mut Summary) {
    if let Input::Decoded(d) = input {
        sum.dropped = d.dropped();
        sum.profile.decode = d.finish();
    }
    if let Some(j) = outputs.jsonl.take() {
        let rep = j.finish();
        sum.profile.jsonl = rep.busy;
        sum.latency_written_us = rep.latency_us;
        if rep.file_cut {
            sum.files_cut.push("the JSON lines".into());
        }
        sum.sink_errors.extend(rep.error.map(|e| format!("JSON lines: {e}")));
    }
    for c in &mut outputs.commands {
        if let Err(e) = c.finish() {
            sum.sink_errors.push(e.to_string());
        }
    }
    #[cfg(feature = "ros2")]
    if let Some(b) = outputs.bag.take() {
        let rep = b.finish();
        if rep.file_cut {
            sum.files_cut.push("the bag".into());
        }
        sum.profile.bag = rep.busy;
        sum.sink_errors.extend(rep.error.map(|e| format!("rosbag2: {e}")));
    }
    if let Some(v) = outputs.viz.take() {
        let what = v.what().to_string();
        let rep = v.finish();
        if rep.file_cut {
            sum.files_cut.push(what);
            sum.recording_closed = true;
        }
        sum.sink_errors.extend(rep.notes);
        sum.profile.viz = rep.busy;
        sum.sink_errors.extend(rep.error.map(|e| format!("Rerun: {e}")));
    }
}

/// What the input gave next.
enum Next {
    Frame(Frame),
    /// A frame that could not be read or decoded (`index` its index), or a live source that
    /// stalled, giving no frame for a while (`index` None); the stream goes on either way.
    NoFrame {
        index: Option<u64>,
        time_secs: f64,
        what: String,
    },
    End,
    Failed(RunError),
}

/// The next frame of `input` (waiting for a decoded one, rendering a synthetic one), with the
/// time it took in the profile.
fn next_input(input: &mut Input, stop: &AtomicBool, sum: &mut Summary, t0: Instant) -> Next {
    match input {
        Input::Decoded(d) => match d.next_unless(stop) {
            Some(Ok(f)) => {
                sum.profile.wait.add(t0.elapsed());
                Next::Frame(f)
            }
            Some(Err(SourceError::BadFrame { index, time_secs, label, why })) => {
                let what = if label.is_empty() {
                    format!("frame {index} unreadable: {why}")
                } else {
                    format!("frame {index} ({label}) unreadable: {why}")
                };
                Next::NoFrame { index: Some(index), time_secs, what }
            }
            Some(Err(SourceError::Stalled { time_secs, label, secs })) => Next::NoFrame {
                index: None,
                time_secs,
                what: format!("stalled: no frame from {label} for {secs:.2} s"),
            },
            Some(Err(e)) => Next::Failed(e.into()),
            None => Next::End,
        },
        Input::Synthetic(s) => match s.next_frame() {
            Ok(Some(f)) => {
                sum.profile.render.add(t0.elapsed());
                Next::Frame(f)
            }
            Ok(None) => Next::End,
            Err(e) => Next::Failed(e.into()),
        },
    }
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    FrameSize(#[from] FrameSizeMismatch),
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error(transparent)]
    Detect(#[from] crate::vision::detect::DetectError),
    /// Commands no longer reach the reader of the JSON lines (standard output failed, or the
    /// writer's thread died).
    #[error("{0}")]
    Jsonl(String),
    /// A sink's thread died (a panic: a bug).
    #[error("{0}")]
    SinkDied(String),
    /// A command sink (ROS 2) could not deliver a command.
    #[error("the command for frame {frame} was not delivered: {error}")]
    Undelivered { frame: u64, error: SinkError },
    #[error("no frame could be read ({count} unreadable; the first: {first})")]
    NothingReadable { count: u64, first: String },
    /// A failure after some frames were commanded.
    #[error("after {frames} frames: {error}")]
    After { frames: u64, error: Box<RunError> },
}

impl RunError {
    /// Whether the frames are of another camera than the plan's (the plan is the question).
    pub fn is_other_camera(&self) -> bool {
        match self {
            RunError::FrameSize(_) => true,
            RunError::After { error, .. } => error.is_other_camera(),
            _ => false,
        }
    }

    /// Whether the input is at fault (frames of another camera, a damaged recording) rather
    /// than the run.
    pub fn is_bad_input(&self) -> bool {
        match self {
            RunError::FrameSize(_) | RunError::Source(SourceError::Damaged { .. }) => true,
            RunError::After { error, .. } => error.is_bad_input(),
            _ => false,
        }
    }
}

/// The frames are not from the plan's camera: its pixels would be read with another camera's
/// intrinsics (bad input, not a failure of the run).
#[derive(Debug, thiserror::Error)]
#[error("frame {frame} is {}×{} px but the plan's camera is {}×{} px (its image width × height): these frames are not from the camera the plan was fitted with", size.0, size.1, camera.0, camera.1)]
pub struct FrameSizeMismatch {
    pub frame: u64,
    pub size: (u32, u32),
    pub camera: (u32, u32),
}

/// The rest of a frame after its command: to the sinks, into the sums, buffers back.
/// `pixels`: the frame's pixels (None for a frame that could not be read) and its encoded
/// sample (a video stream's). Also returns why
/// a command sink could not deliver the command, if one could not (the run then ends).
/// `wait_for_logger`: a recorded source (the run's stop flag): every due frame and image is
/// handed to the logger, waiting for room; None (live): what the logger is too far behind
/// for is left out, counted.
#[allow(clippy::too_many_arguments)]
fn hand_off(
    sum: &mut Summary,
    mut record: FrameRecord,
    decoded_at: Instant,
    pixels: (Option<GrayImage>, Option<crate::io::source::EncodedSample>),
    outputs: &mut Outputs,
    due: &mut Schedule,
    recycler: &mpsc::Sender<GrayImage>,
    wait_for_logger: Option<&AtomicBool>,
) -> (Arc<FrameRecord>, Option<RunError>) {
    let t3 = Instant::now();
    let (mut image, sample) = pixels;
    record.issued(decoded_at);
    let record = Arc::new(record);
    let mut undelivered = None;
    for c in &mut outputs.commands {
        if let Err(e) = c.command(&record) {
            undelivered.get_or_insert(RunError::Undelivered { frame: record.frame, error: e });
        }
    }
    if let Some(j) = &outputs.jsonl {
        let _ = j.tx.send((record.clone(), decoded_at));
    }
    #[cfg(feature = "ros2")]
    if let Some(b) = &outputs.bag {
        let copy = if b.wants_images() { image.clone() } else { None };
        b.send(record.clone(), copy);
    }
    let latency = decoded_at.elapsed().as_secs_f64() as f32 * 1e6;
    let time_secs = record.time_secs;
    let log_due = time_secs >= due.log - 1e-9;
    if log_due && outputs.log_fps.is_finite() && outputs.log_fps > 0.0 {
        due.log = time_secs.max(due.log) + 1.0 / outputs.log_fps;
    }
    if let (Some(v), true) = (&outputs.viz, log_due || sample.is_some()) {
        let image_due =
            log_due && image.is_some() && v.wants_images() && outputs.image_fps > 0.0 && time_secs >= due.image - 1e-9;
        let img = if image_due {
            due.image = time_secs.max(due.image) + 1.0 / outputs.image_fps;
            if wait_for_logger.is_some() || v.backlog() < outputs.max_backlog.max(1) {
                image.take()
            } else {
                sum.images_skipped += 1;
                None
            }
        } else {
            None
        };
        let frame = VizFrame { record: record.clone(), image: img, sample, sample_only: !log_due };
        let back = match wait_for_logger {
            Some(stop) => {
                // Images and video samples in flight stay as few as a live run's (memory
                // independent of the video's size); records alone up to the queue's bound.
                let pixels = frame.image.is_some() || frame.sample.is_some();
                let bound = if pixels { outputs.max_backlog } else { MAX_VIZ_QUEUE };
                let (back, waited) = v.send_waiting(frame, bound, stop);
                if !waited.is_zero() {
                    sum.profile.viz_wait.add(waited);
                }
                back
            }
            None => v.send(frame),
        };
        if let Some(img) = back.and_then(|b| b.image) {
            let _ = recycler.send(img);
        }
    }
    if let Some(img) = image {
        let _ = recycler.send(img);
    }
    sum.profile.handoff.add(t3.elapsed());
    sum.count(&record, latency);
    (record, undelivered)
}

#[cfg(test)]
mod tests {
    use super::sinks::joined;
    use super::*;

    #[test]
    fn the_plan_clock_waits_while_paused_and_restarts_at_zero() {
        let mut c = PlanClock::default();
        assert_eq!(c.at(10.0, false, false), 10.0);
        assert_eq!(c.at(11.0, false, false), 11.0);
        // Paused for two seconds: the plan stays where it was.
        assert_eq!(c.at(12.0, true, false), 11.0);
        assert_eq!(c.at(13.0, true, false), 11.0);
        assert_eq!(c.at(14.0, false, false), 12.0);
        assert_eq!(c.at(20.0, false, true), 0.0);
        assert_eq!(c.at(20.5, false, false), 0.5);
    }

    #[test]
    fn a_sink_thread_that_panicked_reports_it() {
        let h = std::thread::spawn(|| -> SinkReport { panic!("disk on fire") });
        let rep = joined(h);
        assert!(
            rep.error.as_deref().is_some_and(|e| e.contains("panicked") && e.contains("disk on fire")),
            "{:?}",
            rep.error
        );
        let ok = joined(std::thread::spawn(SinkReport::default));
        assert!(ok.error.is_none());
    }
}
