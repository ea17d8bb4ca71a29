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
//! slow viewer delays a command.

use std::io::Write;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::io::source::{Frame, FrameSource, SourceError, Synthetic};
use crate::run::step::{FrameRecord, Runner, Status};
use crate::sim::Scenario;
use crate::vision::detect::{Detection, TagCorners};
use crate::vision::image::GrayImage;
use crate::vision::track::{FoundBy, Tracker};

/// How decoded frames reach the command's path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Feed {
    /// Every frame, in order, through a bounded queue of two (files: nothing is lost).
    Queue,
    /// Only the newest frame (live cameras: an old frame is worth less than a new one).
    Latest,
}

/// Time spent, and how often.
#[derive(Clone, Copy, Debug, Default)]
pub struct Stage {
    pub total: Duration,
    pub count: u64,
}

impl Stage {
    pub fn add(&mut self, d: Duration) {
        self.total += d;
        self.count += 1;
    }
    /// Mean in microseconds (0 when never run).
    pub fn mean_us(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.total.as_secs_f64() * 1e6 / self.count as f64
        }
    }
}

struct Slot {
    frame: Option<Result<Frame, SourceError>>,
    ended: bool,
}

enum Channel {
    Queue(mpsc::Receiver<Result<Frame, SourceError>>),
    Latest(Arc<(Mutex<Slot>, Condvar)>),
}

/// A source decoding on its own thread.
pub struct Decoder {
    channel: Channel,
    recycle: mpsc::Sender<GrayImage>,
    dropped: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Stage>>,
    len_hint: Option<u64>,
    video_asset: Option<std::path::PathBuf>,
}

impl Decoder {
    pub fn spawn(mut source: Box<dyn FrameSource + Send>, feed: Feed) -> Self {
        let (recycle, recycled) = mpsc::channel::<GrayImage>();
        let dropped = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let len_hint = source.len_hint();
        let video_asset = source.video_asset().map(|p| p.to_path_buf());
        let (channel, tx_queue, slot) = match feed {
            Feed::Queue => {
                let (tx, rx) = mpsc::sync_channel(2);
                (Channel::Queue(rx), Some(tx), None)
            }
            Feed::Latest => {
                let s = Arc::new((Mutex::new(Slot { frame: None, ended: false }), Condvar::new()));
                (Channel::Latest(s.clone()), None, Some(s))
            }
        };
        source.stop_flag(stop.clone());
        let (d, st) = (dropped.clone(), stop.clone());
        let handle = std::thread::Builder::new()
            .name("vservo-decode".into())
            .spawn(move || {
                let mut decode = Stage::default();
                while !st.load(Ordering::Relaxed) {
                    while let Ok(img) = recycled.try_recv() {
                        source.recycle(img);
                    }
                    let t0 = Instant::now();
                    let next = source.next_frame();
                    decode.add(t0.elapsed());
                    let (item, last) = match next {
                        Ok(Some(f)) => (Ok(f), false),
                        Ok(None) => break,
                        // One bad frame: the stream goes on.
                        Err(e) => {
                            let last = !e.is_bad_frame();
                            (Err(e), last)
                        }
                    };
                    if let Some(tx) = &tx_queue {
                        if tx.send(item).is_err() {
                            break;
                        }
                    } else if let Some(s) = &slot {
                        let mut g = s.0.lock().unwrap_or_else(|e| e.into_inner());
                        if let Some(Ok(old)) = g.frame.replace(item) {
                            d.fetch_add(1, Ordering::Relaxed);
                            source.recycle(old.image);
                        }
                        s.1.notify_one();
                    }
                    if last {
                        break;
                    }
                }
                if let Some(s) = &slot {
                    s.0.lock().unwrap_or_else(|e| e.into_inner()).ended = true;
                    s.1.notify_one();
                }
                decode
            })
            .expect("spawn the decode thread");
        Self { channel, recycle, dropped, stop, handle: Some(handle), len_hint, video_asset }
    }

    /// The next frame (blocking), an error, or None at the end.
    pub fn next(&mut self) -> Option<Result<Frame, SourceError>> {
        self.next_unless(&AtomicBool::new(false))
    }

    /// The next frame, an error, or None at the end or once `stop` is set (checked every
    /// 50 ms while waiting: a stalled camera does not keep a stop waiting).
    pub fn next_unless(&mut self, stop: &AtomicBool) -> Option<Result<Frame, SourceError>> {
        const POLL: Duration = Duration::from_millis(50);
        match &self.channel {
            Channel::Queue(rx) => loop {
                match rx.recv_timeout(POLL) {
                    Ok(f) => return Some(f),
                    Err(mpsc::RecvTimeoutError::Disconnected) => return None,
                    Err(mpsc::RecvTimeoutError::Timeout) if stop.load(Ordering::SeqCst) => return None,
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                }
            },
            Channel::Latest(s) => {
                let mut g = s.0.lock().unwrap_or_else(|e| e.into_inner());
                loop {
                    if let Some(f) = g.frame.take() {
                        return Some(f);
                    }
                    if g.ended || stop.load(Ordering::SeqCst) {
                        return None;
                    }
                    g = s.1.wait_timeout(g, POLL).unwrap_or_else(|e| e.into_inner()).0;
                }
            }
        }
    }

    /// A recycler for frame buffers (any thread may hand buffers back).
    pub fn recycler(&self) -> mpsc::Sender<GrayImage> {
        self.recycle.clone()
    }

    /// Frames the live feed dropped because a newer one arrived first.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Stops the thread and returns the decoding time.
    pub fn finish(mut self) -> Stage {
        self.stop.store(true, Ordering::Relaxed);
        // Unblock a thread waiting to queue a frame.
        if let Channel::Queue(rx) = &self.channel {
            while rx.try_recv().is_ok() {}
        }
        let h = self.handle.take();
        drop(self.channel);
        // A thread blocked reading (a pipe whose writer stays open, a stalled stream) is left
        // behind after a second rather than holding up the end of the run.
        match h {
            Some(h) if finished_within(&h, Duration::from_secs(1)) => h.join().unwrap_or_default(),
            _ => Stage::default(),
        }
    }
}

/// Where frames come from.
pub enum Input {
    Decoded(Decoder),
    /// The renderer closing the loop (on the command's path).
    Synthetic(Box<Synthetic>),
}

impl Input {
    pub fn len_hint(&self) -> Option<u64> {
        match self {
            Input::Decoded(d) => d.len_hint,
            Input::Synthetic(s) => s.len_hint(),
        }
    }
    /// Where frame buffers go back for reuse.
    pub fn recycler(&self) -> mpsc::Sender<GrayImage> {
        match self {
            Input::Decoded(d) => d.recycler(),
            Input::Synthetic(s) => s.recycler(),
        }
    }
    /// An MP4 the viewer plays itself (logged as an asset, frames as references).
    pub fn video_asset(&self) -> Option<&std::path::Path> {
        match self {
            Input::Decoded(d) => d.video_asset.as_deref(),
            Input::Synthetic(_) => None,
        }
    }
}

/// What a JSON-lines writer or a logger returns when it ends.
#[derive(Debug, Default)]
pub struct SinkReport {
    /// A file sink stopped early (its disk full, or another write error): the run's exit code
    /// says so.
    pub file_cut: bool,
    pub busy: Stage,
    /// Decoded → written, microseconds, per record.
    pub latency_us: Vec<f32>,
    pub error: Option<String>,
}

/// The JSON-lines writer: one record a line, each written with one write (whole lines even
/// when the process is killed), flushed per record when `flush_each`.
pub struct JsonlSink {
    tx: mpsc::Sender<(Arc<FrameRecord>, Instant)>,
    handle: JoinHandle<SinkReport>,
    /// Set when the reader went away (a broken pipe: the plant reading standard output ended).
    reader_gone: Arc<AtomicBool>,
    /// Set when a stream that carries commands (not a file, which is cut back and the run
    /// goes on) failed otherwise: the run ends, since its reader gets no more commands.
    failed: Arc<Mutex<Option<String>>>,
}

impl JsonlSink {
    /// Lines to any writer (standard output: `flush_each`, so a plant reads each at once).
    pub fn spawn(out: Box<dyn Write + Send>, flush_each: bool) -> Self {
        Self::spawn_with(out, flush_each, None)
    }

    /// Lines to a file. When a write fails (a full disk), the file is cut back to its last
    /// whole record, the error says after which frame, and the sink stops; the run goes on.
    pub fn spawn_file(file: std::fs::File, path: &std::path::Path) -> Self {
        let keep = file.try_clone().ok().map(|f| (f, path.to_path_buf()));
        Self::spawn_with(Box::new(file), false, keep)
    }

    fn spawn_with(
        mut out: Box<dyn Write + Send>,
        flush_each: bool,
        keep: Option<(std::fs::File, std::path::PathBuf)>,
    ) -> Self {
        let (tx, rx) = mpsc::channel::<(Arc<FrameRecord>, Instant)>();
        let reader_gone = Arc::new(AtomicBool::new(false));
        let gone = reader_gone.clone();
        let failed = Arc::new(Mutex::new(None::<String>));
        let fail = failed.clone();
        let handle = std::thread::Builder::new()
            .name("vservo-jsonl".into())
            .spawn(move || {
                let mut rep = SinkReport::default();
                let mut line = Vec::with_capacity(8192);
                // Bytes of whole records written, and the last record's frame.
                let (mut whole, mut last_frame) = (0u64, None::<u64>);
                for (rec, decoded_at) in rx {
                    if rep.error.is_some() {
                        continue;
                    }
                    let t0 = Instant::now();
                    line.clear();
                    let r = serde_json::to_writer(&mut line, &*rec).map_err(std::io::Error::other).and_then(|_| {
                        line.push(b'\n');
                        out.write_all(&line)?;
                        if flush_each {
                            out.flush()
                        } else {
                            Ok(())
                        }
                    });
                    if r.as_ref().is_err_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe) {
                        gone.store(true, Ordering::SeqCst);
                    }
                    rep.busy.add(t0.elapsed());
                    rep.latency_us.push(decoded_at.elapsed().as_secs_f64() as f32 * 1e6);
                    match r {
                        Ok(()) => {
                            whole += line.len() as u64;
                            last_frame = Some(rec.frame);
                        }
                        Err(e) => {
                            let after =
                                last_frame.map_or("before the first frame".to_string(), |f| format!("after frame {f}"));
                            rep.error = Some(match &keep {
                                Some((file, path)) => {
                                    // Cut a half-written record off: the file ends on a whole line.
                                    let cut = match file.set_len(whole) {
                                        Ok(()) => "the file ends on the last whole record".to_string(),
                                        Err(e2) => format!("and could not be cut back to its last whole record: {e2}"),
                                    };
                                    format!("{}: {e}; stopped {after} ({cut})", path.display())
                                }
                                None => {
                                    let why = format!("{e}; commands stopped {after}");
                                    if e.kind() != std::io::ErrorKind::BrokenPipe {
                                        *fail.lock().unwrap_or_else(|p| p.into_inner()) = Some(why.clone());
                                    }
                                    why
                                }
                            });
                            rep.file_cut = keep.is_some();
                        }
                    }
                }
                if let Err(e) = out.flush() {
                    rep.error.get_or_insert(e.to_string());
                }
                rep
            })
            .expect("spawn the JSON-lines writer");
        Self { tx, handle, reader_gone, failed }
    }

    /// Why the stream of commands failed (not a broken pipe, not a file), if it did.
    pub fn failed(&self) -> Option<String> {
        self.failed.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Whether the reader of these lines went away (its pipe broke).
    pub fn reader_gone(&self) -> bool {
        self.reader_gone.load(Ordering::SeqCst)
    }

    pub fn finish(self) -> SinkReport {
        drop(self.tx);
        joined(self.handle)
    }
}

/// Waits at most `limit` for a thread to end; whether it did.
fn finished_within<T>(handle: &JoinHandle<T>, limit: Duration) -> bool {
    let deadline = Instant::now() + limit;
    while !handle.is_finished() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    handle.is_finished()
}

/// A sink thread's report; a thread that panicked reports that, not success.
fn joined(handle: JoinHandle<SinkReport>) -> SinkReport {
    handle.join().unwrap_or_else(|panic| {
        let why = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into());
        SinkReport {
            error: Some(format!("its thread panicked ({why}); what it was writing may be incomplete")),
            ..Default::default()
        }
    })
}

/// One frame for the logger: the record, and the pixels when an image is due.
pub struct VizFrame {
    pub record: Arc<FrameRecord>,
    pub image: Option<GrayImage>,
}

/// Anything that logs frames on the logger thread (the Rerun recording, in `viz`).
pub trait FrameLogger: Send {
    fn log(&mut self, frame: &VizFrame) -> anyhow::Result<()>;
    /// Ends the recording (complete file / flushed stream).
    fn finish(self: Box<Self>) -> anyhow::Result<()>;
}

/// The logger thread.
pub struct VizSink {
    tx: mpsc::Sender<VizFrame>,
    queued: Arc<AtomicUsize>,
    logged: Arc<AtomicU64>,
    /// Frames not handed over because the logger was `MAX_VIZ_QUEUE` frames behind.
    refused: AtomicU64,
    handle: JoinHandle<SinkReport>,
    /// How long `finish` waits for the recording's end (None: as long as it takes).
    finish_within: Option<Duration>,
    what: String,
}

/// Frames the logger may be behind before new ones are not logged (a viewer that stalls
/// must not grow the process without bound).
pub const MAX_VIZ_QUEUE: usize = 4096;

impl VizSink {
    /// Logs on its own thread; pixel buffers go back through `recycle` once logged.
    /// `finish_within` bounds the wait for the end of the recording (a viewer over the
    /// network that went away); `what` names the destination in warnings.
    pub fn spawn(
        mut logger: Box<dyn FrameLogger>,
        recycle: mpsc::Sender<GrayImage>,
        finish_within: Option<Duration>,
        what: &str,
    ) -> Self {
        let (tx, rx) = mpsc::channel::<VizFrame>();
        let queued = Arc::new(AtomicUsize::new(0));
        let logged = Arc::new(AtomicU64::new(0));
        let (q, n) = (queued.clone(), logged.clone());
        let handle = std::thread::Builder::new()
            .name("vservo-viz".into())
            .spawn(move || {
                lower_priority(10);
                let mut rep = SinkReport::default();
                for mut f in rx {
                    q.fetch_sub(1, Ordering::Relaxed);
                    if rep.error.is_none() {
                        let t0 = Instant::now();
                        if let Err(e) = logger.log(&f) {
                            rep.error = Some(format!("{e:#}"));
                        }
                        rep.busy.add(t0.elapsed());
                        n.fetch_add(1, Ordering::Relaxed);
                    }
                    if let Some(img) = f.image.take() {
                        let _ = recycle.send(img);
                    }
                }
                if let Err(e) = logger.finish() {
                    rep.error.get_or_insert(format!("{e:#}"));
                }
                rep
            })
            .expect("spawn the logger");
        Self { tx, queued, logged, refused: AtomicU64::new(0), handle, finish_within, what: what.to_string() }
    }

    /// Frames handed over and not yet logged.
    pub fn backlog(&self) -> usize {
        self.queued.load(Ordering::Relaxed)
    }

    /// Hands a frame over; returns it (for its buffer) when the logger is too far behind.
    pub fn send(&self, f: VizFrame) -> Option<VizFrame> {
        if self.backlog() >= MAX_VIZ_QUEUE {
            self.refused.fetch_add(1, Ordering::Relaxed);
            return Some(f);
        }
        self.queued.fetch_add(1, Ordering::Relaxed);
        match self.tx.send(f) {
            Ok(()) => None,
            Err(mpsc::SendError(f)) => {
                self.queued.fetch_sub(1, Ordering::Relaxed);
                Some(f)
            }
        }
    }

    /// Ends the recording: waits for the logger (at most `finish_within`, then leaves it
    /// behind with an error saying what may not have arrived).
    pub fn finish(self) -> SinkReport {
        let Self { tx, queued, logged, refused, handle, finish_within, what } = self;
        drop(tx);
        let refused = refused.into_inner();
        let mut rep = match finish_within {
            None => joined(handle),
            Some(limit) => {
                if finished_within(&handle, limit) {
                    joined(handle)
                } else {
                    let (done, behind) = (logged.load(Ordering::Relaxed), queued.load(Ordering::Relaxed));
                    SinkReport {
                        error: Some(format!(
                            "{what} did not take the end of the recording within {:.1} s ({done} frames logged, {behind} not yet); left behind, it may lack the last frames",
                            limit.as_secs_f64()
                        )),
                        ..Default::default()
                    }
                }
            }
        };
        if refused > 0 {
            rep.error.get_or_insert(format!(
                "{what}: {refused} frames not logged (the logger was {MAX_VIZ_QUEUE} frames behind)"
            ));
        }
        rep
    }
}

/// Lowers the calling thread's scheduling priority by `nice` (Linux threads each have
/// their own): on a machine with fewer cores than busy threads the logger then yields to
/// the decoder and the command's path instead of preempting them when woken. Best effort.
fn lower_priority(nice: i32) {
    #[cfg(target_os = "linux")]
    // SAFETY: plain syscalls on the calling thread's own id.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        let now = libc::getpriority(libc::PRIO_PROCESS, tid);
        libc::setpriority(libc::PRIO_PROCESS, tid, now + nice);
    }
    #[cfg(not(target_os = "linux"))]
    let _ = nice;
}

/// A sink that carries commands to a robot on the command's path (a ROS 2 twist
/// publisher): each record is handed over as soon as its command exists, and a sink that
/// cannot deliver ends the run (commands must never stop silently).
pub trait CommandSink: Send {
    /// One frame's command (its record, with `command_in` in the run's command frame).
    fn command(&mut self, record: &FrameRecord) -> Result<(), String>;
    /// The run ends: a last zero command, and whatever the sink says of itself.
    fn finish(&mut self) -> Result<(), String>;
}

/// Switches set from outside the run (ROS 2 services), read once a frame.
#[derive(Debug, Default)]
pub struct Remote {
    /// Cleared: zero commands, estimates held, the plan's clock stopped.
    pub disabled: AtomicBool,
    /// Set: the next frame starts the plan from t = 0 with the initial estimates.
    pub restart: AtomicBool,
}

/// The sinks of a run.
#[derive(Default)]
pub struct Outputs {
    pub jsonl: Option<JsonlSink>,
    pub viz: Option<VizSink>,
    /// Sinks on the command's path, in order.
    pub commands: Vec<Box<dyn CommandSink>>,
    /// Images to the logger at most this often (per second of stream time); 0: none.
    /// (Video assets need none: the logger refers to the file's frames.)
    pub image_fps: f64,
    /// Images are skipped while the logger is this many frames behind.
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

/// Running sums for an RMS of ‖e_v(u,v)‖ (px) and ‖e_ω‖ (°).
#[derive(Clone, Copy, Debug, Default)]
pub struct ErrorRms {
    pub px2: f64,
    pub w2: f64,
    pub n: u64,
}

impl ErrorRms {
    pub fn add(&mut self, e_v: &nalgebra::Vector3<f64>, e_omega: &nalgebra::Vector3<f64>) {
        self.px2 += e_v.xy().norm_squared();
        self.w2 += e_omega.norm_squared();
        self.n += 1;
    }
    /// (px, °), None without samples.
    pub fn rms(&self) -> Option<(f64, f64)> {
        (self.n > 0).then(|| ((self.px2 / self.n as f64).sqrt(), (self.w2 / self.n as f64).sqrt().to_degrees()))
    }
}

/// Per-stage cost of a run.
#[derive(Clone, Debug, Default)]
pub struct Profile {
    /// Waiting for the next frame (decoder slower than the command's path).
    pub wait: Stage,
    /// Rendering (synthetic) — on the command's path.
    pub render: Stage,
    pub detect_window: Stage,
    pub detect_full: Stage,
    /// Measure + control + the plant step (synthetic).
    pub control: Stage,
    /// Handing the record to the sinks.
    pub handoff: Stage,
    /// Decoding + gray conversion, on the decoder's thread.
    pub decode: Stage,
    pub jsonl: Stage,
    pub viz: Stage,
}

impl Profile {
    /// Every stage: its key (in `--stats`), what it is, its times.
    pub fn stages(&self) -> [(&'static str, &'static str, &Stage); 9] {
        [
            ("decode", "decode + gray (decoder thread)", &self.decode),
            ("wait", "wait for a frame", &self.wait),
            ("render", "render (synthetic)", &self.render),
            ("detect_window", "detect, window", &self.detect_window),
            ("detect_full", "detect, full frame", &self.detect_full),
            ("control", "measure + control (+ plant)", &self.control),
            ("handoff", "hand-off to the sinks", &self.handoff),
            ("jsonl", "JSON lines (writer thread)", &self.jsonl),
            ("viz", "Rerun (logger thread)", &self.viz),
        ]
    }
}

/// What a run did.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    pub frames: u64,
    pub lost: u64,
    pub found_by_window: u64,
    pub found_full: u64,
    /// Frames the live feed dropped (a newer one was there first).
    pub dropped: u64,
    /// Images not logged because the logger was behind.
    pub images_skipped: u64,
    pub interrupted: bool,
    /// Frames that could not be read or decoded (each also counted as lost).
    pub unreadable: u64,
    pub first_unreadable: Option<String>,
    /// Lost frames on which the last command was held (`--hold-frames`).
    pub holding: u64,
    /// Frames while disabled from outside (zero commands; not counted as lost).
    pub paused: u64,
    /// Stalls of a live source (each one record, counted as lost).
    pub stalls: u64,
    /// Restarts asked for from outside.
    pub restarts: u64,
    /// Frames after the plan's end (the desired held at its final value).
    pub past_plan_end: u64,
    /// Frames whose time step was bounded (non-positive, or a gap of many periods).
    pub dt_bounded: u64,
    pub measured: ErrorRms,
    pub truth: ErrorRms,
    /// Final ‖e_v(u,v)‖ (px), ‖e_ω‖ (rad) of the last tracked frame, and its frame.
    pub last_tracked: Option<(u64, f64, f64)>,
    pub last_truth: Option<(f64, f64)>,
    /// Decoded → command handed to the sinks, µs: frames found in the window, and the others.
    pub latency_window_us: Vec<f32>,
    pub latency_full_us: Vec<f32>,
    /// Decoded → JSON line written, µs.
    pub latency_written_us: Vec<f32>,
    /// First frame requested → sinks finished.
    pub wall: Duration,
    pub profile: Profile,
    pub sink_errors: Vec<String>,
    /// The run ended because the reader of the JSON lines went away (a broken pipe).
    pub reader_gone: bool,
    /// Output files that stopped before the run's end (each also in `sink_errors`).
    pub files_cut: Vec<String>,
}

impl Summary {
    /// Counts one frame's record into the sums (`latency`: decoded → command handed over, µs).
    fn count(&mut self, record: &FrameRecord, latency: f32) {
        self.frames += 1;
        match record.found_by {
            Some(FoundBy::Window) => {
                self.found_by_window += 1;
                self.latency_window_us.push(latency);
            }
            Some(FoundBy::Full) => {
                self.found_full += 1;
                self.latency_full_us.push(latency);
            }
            // An unreadable frame: nothing was searched.
            None => {}
        }
        if record.status == Status::Paused {
            self.paused += 1;
        } else if record.status != Status::Tracking {
            self.lost += 1;
        }
        if record.status == Status::Holding {
            self.holding += 1;
        }
        if record.past_plan_end {
            self.past_plan_end += 1;
        }
        if record.dt_bounded.is_some() {
            self.dt_bounded += 1;
        }
        if let (Some(ev), Some(ew)) = (record.e_v, record.e_omega) {
            self.measured.add(&ev, &ew);
            self.last_tracked = Some((record.frame, ev.xy().norm(), ew.norm()));
        }
        if let Some(t) = &record.truth {
            self.truth.add(&t.e_v, &t.e_omega);
            self.last_truth = Some((t.e_v.xy().norm(), t.e_omega.norm()));
        }
    }
}

/// The `p`-quantile (0..1) of `v`, None when empty.
pub fn percentile(v: &[f32], p: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f32::total_cmp);
    Some(s[((s.len() - 1) as f64 * p).round() as usize] as f64)
}

impl Summary {
    pub fn frames_per_sec(&self) -> f64 {
        self.frames as f64 / self.wall.as_secs_f64().max(1e-9)
    }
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
    ) -> Result<Summary, anyhow::Error> {
        let start = Instant::now();
        let mut sum = Summary::default();
        let cap = input.len_hint().unwrap_or(1024).min(1 << 20) as usize;
        sum.latency_window_us.reserve(cap);
        let mut schedule = Schedule { image: f64::NEG_INFINITY, log: f64::NEG_INFINITY };
        // Frame buffers go back to the source from the command's path and the logger.
        let recycler = input.recycler();
        let mut failure: Option<anyhow::Error> = None;
        let mut clock = PlanClock::default();
        // The index the source's next frame will have (a stall's record borrows it).
        let mut next_index = 0u64;
        while !stop.load(Ordering::SeqCst) {
            if outputs.jsonl.as_ref().is_some_and(|j| j.reader_gone()) {
                // The plant reading the commands went away: nobody to command.
                sum.reader_gone = true;
                break;
            }
            if let Some(why) = outputs.jsonl.as_ref().and_then(|j| j.failed()) {
                // Commands no longer reach their reader, and it cannot tell: end the run.
                failure = Some(anyhow::anyhow!("the JSON lines to standard output failed: {why}"));
                break;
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
                    (record.unreadable, record.stalled) = (!stalled, stalled);
                    let (record, undelivered) =
                        hand_off(&mut sum, record, t0, None, &mut outputs, &mut schedule, &recycler);
                    on_frame(&record);
                    if let Some(e) = undelivered {
                        failure = Some(anyhow::anyhow!(e));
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
            let paused = self.paused();
            let restart = self.remote.as_ref().is_some_and(|r| r.restart.swap(false, Ordering::SeqCst));
            if restart {
                self.runner = Runner::new(self.runner.plan.clone(), self.runner.settings.clone());
                sum.restarts += 1;
            }
            fr.time_secs = clock.at(fr.time_secs, paused, restart);
            let stepped =
                if paused { Ok(self.runner.step_paused(fr.index, fr.time_secs)) } else { self.step(&fr, &mut sum) };
            let (mut record, command) = match stepped {
                Ok(x) => x,
                Err(e) => {
                    failure = Some(e);
                    break;
                }
            };
            let t2 = Instant::now();
            if let Input::Synthetic(s) = &mut input {
                if let Some(sc) = &self.scenario {
                    record.truth = sc.tracking_truth(&s.truth(), fr.time_secs);
                }
                // Zero-order hold: the plant moves under this command until the next frame.
                s.feedback(&command, record.command_in.as_ref());
            }
            sum.profile.control.total += t2.elapsed();
            let image = fr.ideal.is_none().then_some(fr.image);
            let (record, undelivered) =
                hand_off(&mut sum, record, fr.decoded_at, image, &mut outputs, &mut schedule, &recycler);
            on_frame(&record);
            if let Some(e) = undelivered {
                failure = Some(anyhow::anyhow!(e));
                break;
            }
        }
        sum.interrupted = stop.load(Ordering::SeqCst);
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
                sum.sink_errors.push(e);
            }
        }
        if let Some(v) = outputs.viz.take() {
            let rep = v.finish();
            sum.profile.viz = rep.busy;
            sum.sink_errors.extend(rep.error.map(|e| format!("Rerun: {e}")));
        }
        sum.wall = start.elapsed();
        if failure.is_none() && sum.frames > 0 && sum.unreadable == sum.frames {
            return Err(anyhow::anyhow!(
                "no frame could be read ({} unreadable; the first: {})",
                sum.unreadable,
                sum.first_unreadable.clone().unwrap_or_default()
            ));
        }
        match failure {
            Some(e) if sum.frames == 0 => Err(e),
            Some(e) => Err(e.context(format!("after {} frames", sum.frames))),
            None => Ok(sum),
        }
    }

    /// Whether the run is disabled from outside now.
    fn paused(&self) -> bool {
        self.remote.as_ref().is_some_and(|r| r.disabled.load(Ordering::SeqCst))
    }

    /// Detect and control one frame.
    fn step(
        &mut self,
        fr: &Frame,
        sum: &mut Summary,
    ) -> Result<(FrameRecord, crate::core::control::Command), anyhow::Error> {
        if let Some(ideal) = &fr.ideal {
            // Ideal features: the exact projections are the detection.
            let t2 = Instant::now();
            let (record, command) = self.runner.step_exact(fr.index, fr.time_secs, ideal.points());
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
        enum Detected {
            Tag(Detection),
            Tags(Vec<TagCorners>),
        }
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
        record.found_by = Some(found_by);
        record.window = window.map(|r| [r.x0 as f64 - shift, r.y0 as f64 - shift, r.width as f64, r.height as f64]);
        record.fallback = fallback;
        sum.profile.control.add(t2.elapsed());
        Ok((record, command))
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
    Failed(anyhow::Error),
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
/// `image`: the frame's pixels (None for a frame that could not be read). Also returns why
/// a command sink could not deliver the command, if one could not (the run then ends).
fn hand_off(
    sum: &mut Summary,
    mut record: FrameRecord,
    decoded_at: Instant,
    mut image: Option<GrayImage>,
    outputs: &mut Outputs,
    due: &mut Schedule,
    recycler: &mpsc::Sender<GrayImage>,
) -> (Arc<FrameRecord>, Option<String>) {
    let t3 = Instant::now();
    record.issued_unix_s =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    record.frame_age_ms = decoded_at.elapsed().as_secs_f64() * 1e3;
    let record = Arc::new(record);
    let mut undelivered = None;
    for c in &mut outputs.commands {
        if let Err(e) = c.command(&record) {
            undelivered.get_or_insert(format!("the command for frame {} was not delivered: {e}", record.frame));
        }
    }
    if let Some(j) = &outputs.jsonl {
        let _ = j.tx.send((record.clone(), decoded_at));
    }
    let latency = decoded_at.elapsed().as_secs_f64() as f32 * 1e6;
    let time_secs = record.time_secs;
    let log_due = time_secs >= due.log - 1e-9;
    if log_due && outputs.log_fps.is_finite() && outputs.log_fps > 0.0 {
        due.log = time_secs.max(due.log) + 1.0 / outputs.log_fps;
    }
    if let (Some(v), true) = (&outputs.viz, log_due) {
        let image_due = image.is_some() && outputs.image_fps > 0.0 && time_secs >= due.image - 1e-9;
        let img = if image_due {
            due.image = time_secs.max(due.image) + 1.0 / outputs.image_fps;
            if v.backlog() < outputs.max_backlog.max(1) {
                image.take()
            } else {
                sum.images_skipped += 1;
                None
            }
        } else {
            None
        };
        if let Some(back) = v.send(VizFrame { record: record.clone(), image: img }) {
            if let Some(img) = back.image {
                let _ = recycler.send(img);
            }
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
