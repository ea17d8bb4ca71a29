//! The sinks' threads: JSON lines (a file or standard output) and the Rerun logger, each
//! off the command's path; and the interface of sinks on it (a robot's command topic).

use std::io::Write;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::run::record::FrameRecord;
use crate::vision::image::GrayImage;

use super::Stage;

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
    /// What the sink said of itself that was not yet taken when it ended.
    pub notes: Vec<String>,
}

/// The JSON-lines writer: one record a line, each written with one write (whole lines even
/// when the process is killed), flushed per record when `flush_each`.
pub struct JsonlSink {
    pub(super) tx: mpsc::Sender<(Arc<FrameRecord>, Instant)>,
    handle: JoinHandle<SinkReport>,
    /// Set when the reader went away (a broken pipe: the plant reading standard output ended).
    reader_gone: Arc<AtomicBool>,
    /// Set when a stream that carries commands (not a file, which is cut back and the run
    /// goes on) failed otherwise: the run ends, since its reader gets no more commands.
    failed: Arc<Mutex<Option<String>>>,
}

/// The file under a JSON-lines sink, kept to cut a half-written record off.
struct Kept {
    file: std::fs::File,
    /// For messages: its path, or "standard output".
    name: String,
    /// A failed write ends the run (standard output: whoever reads it gets no more commands).
    ends_run: bool,
    /// Opened for appending (`>>`): each write lands at the file's end, wherever the offset is.
    append: bool,
}

impl Kept {
    fn new(file: std::fs::File, name: String, ends_run: bool) -> Self {
        use std::os::fd::AsRawFd;
        // SAFETY: F_GETFL on a descriptor this value owns.
        let flags = unsafe { libc::fcntl(file.as_raw_fd(), libc::F_GETFL) };
        Self { file, name, ends_run, append: flags >= 0 && flags & libc::O_APPEND != 0 }
    }

    /// Where the next write lands: the offset (shared with whoever else holds the
    /// descriptor), or the file's end when appending; `otherwise` when it cannot be told.
    fn end(&self, otherwise: u64) -> u64 {
        use std::io::Seek;
        let at = if self.append { self.file.metadata().map(|m| m.len()) } else { (&self.file).stream_position() };
        at.unwrap_or(otherwise)
    }
}

impl JsonlSink {
    /// Lines to any writer (standard output: `flush_each`, so a plant reads each at once).
    pub fn spawn(out: Box<dyn Write + Send>, flush_each: bool) -> Self {
        Self::spawn_with(out, flush_each, None)
    }

    /// Lines to a file. When a write fails (a full disk), the file is cut back to its last
    /// whole record, the error says after which frame, and the sink stops; the run goes on.
    pub fn spawn_file(file: std::fs::File, path: &std::path::Path) -> Self {
        let keep = file.try_clone().ok().map(|f| Kept::new(f, path.display().to_string(), false));
        Self::spawn_with(Box::new(file), false, keep)
    }

    /// Lines to standard output, each written at once (a plant reads each as it comes). When
    /// standard output is a regular file (a redirect), a write that fails (a full disk) cuts
    /// it back to where its last whole record ended, as a `--jsonl` file is cut, whatever the
    /// file held before and wherever it was opened (`>>`); the run still ends there, as on any
    /// standard output that fails.
    pub fn spawn_stdout() -> Self {
        use std::os::fd::AsFd;
        let file = std::io::stdout().as_fd().try_clone_to_owned().map(std::fs::File::from);
        match file {
            Ok(f) if f.metadata().is_ok_and(|m| m.file_type().is_file()) => match f.try_clone() {
                Ok(k) => Self::spawn_with(Box::new(f), false, Some(Kept::new(k, "standard output".into(), true))),
                Err(_) => Self::spawn(Box::new(f), false),
            },
            _ => Self::spawn(Box::new(std::io::stdout()), true),
        }
    }

    fn spawn_with(mut out: Box<dyn Write + Send>, flush_each: bool, keep: Option<Kept>) -> Self {
        let (tx, rx) = mpsc::channel::<(Arc<FrameRecord>, Instant)>();
        let reader_gone = Arc::new(AtomicBool::new(false));
        let gone = reader_gone.clone();
        let failed = Arc::new(Mutex::new(None::<String>));
        let fail = failed.clone();
        let panicked = failed.clone();
        let handle = std::thread::Builder::new()
            .name("vservo-jsonl".into())
            .spawn(move || {
                caught(&panicked, "the JSON-lines writer", move || {
                    let mut rep = SinkReport::default();
                    let mut line = Vec::with_capacity(8192);
                    // Where the file's last whole record ends, and the last record's frame.
                    let mut whole = keep.as_ref().map(|k| k.end(0));
                    let mut last_frame = None::<u64>;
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
                                if let (Some(k), Some(w)) = (&keep, whole.as_mut()) {
                                    *w = k.end(*w + line.len() as u64);
                                }
                                last_frame = Some(rec.frame);
                            }
                            Err(e) => {
                                let after = last_frame
                                    .map_or("before the first frame".to_string(), |f| format!("after frame {f}"));
                                rep.error = Some(match (&keep, whole) {
                                    (Some(k), Some(whole)) => {
                                        // Cut a half-written record off: the file ends on a whole line.
                                        let cut = match k.file.set_len(whole) {
                                            Ok(()) => "the file ends on the last whole record".to_string(),
                                            Err(e2) => {
                                                format!("and could not be cut back to its last whole record: {e2}")
                                            }
                                        };
                                        let why = format!("{}: {e}; stopped {after} ({cut})", k.name);
                                        if k.ends_run {
                                            *fail.lock().unwrap_or_else(|p| p.into_inner()) =
                                                Some(format!("the JSON lines to {why}"));
                                        }
                                        why
                                    }
                                    _ => {
                                        let why = format!("{e}; commands stopped {after}");
                                        if e.kind() != std::io::ErrorKind::BrokenPipe {
                                            *fail.lock().unwrap_or_else(|p| p.into_inner()) =
                                                Some(format!("the JSON lines to standard output failed: {why}"));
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

/// A sink thread's body, its panic (a bug) caught: said in `failed` at once (the command's
/// path sees it and ends the run) and in the report, never a thread that dies unseen.
fn caught(failed: &Mutex<Option<String>>, what: &str, body: impl FnOnce() -> SinkReport) -> SinkReport {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(body)).unwrap_or_else(|p| {
        let why = format!("{what}'s thread panicked: {}", panic_text(p.as_ref()));
        *failed.lock().unwrap_or_else(|e| e.into_inner()) = Some(why.clone());
        SinkReport { error: Some(why), ..Default::default() }
    })
}

/// A panic's message, whatever its payload.
pub(super) fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    match (payload.downcast_ref::<&str>(), payload.downcast_ref::<String>()) {
        (Some(s), _) => s.to_string(),
        (_, Some(s)) => s.clone(),
        _ => "a panic without a message".to_string(),
    }
}

/// Waits at most `limit` for a thread to end; whether it did.
pub(super) fn finished_within<T>(handle: &JoinHandle<T>, limit: Duration) -> bool {
    let deadline = Instant::now() + limit;
    while !handle.is_finished() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    handle.is_finished()
}

/// A sink thread's report; a thread that panicked reports that, not success.
pub(super) fn joined(handle: JoinHandle<SinkReport>) -> SinkReport {
    handle.join().unwrap_or_else(|panic| {
        let why = panic_text(panic.as_ref());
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
    /// The frame's encoded sample (a video stream's: every frame's, the next ones decode
    /// from it).
    pub sample: Option<crate::io::source::EncodedSample>,
    /// Only the sample is due, not the frame (the logging rate's limit): the stream stays
    /// whole while the overlays thin out.
    pub sample_only: bool,
}

/// What a logger says went wrong: its own error, whatever its type (the Rerun recording's
/// in `viz`, a layer above this one).
pub type LogError = Box<dyn std::error::Error + Send + Sync>;

/// Anything that logs frames on the logger thread (the Rerun recording, in `viz`).
pub trait FrameLogger: Send {
    fn log(&mut self, frame: &VizFrame) -> Result<(), LogError>;
    /// Ends the recording (complete file / flushed stream).
    fn finish(self: Box<Self>) -> Result<(), LogError>;
    /// The recording was closed before the run's end (its disk about to fill), once: why,
    /// to be said with the frame in hand; the run goes on without it.
    fn closed_early(&mut self) -> Option<String> {
        None
    }
    /// Whether frames' pixels are of use to it (not when it refers to a video file's own
    /// frames): images are then not handed over at all.
    fn wants_images(&self) -> bool {
        true
    }
}

/// The logger thread.
pub struct VizSink {
    pub(super) tx: mpsc::Sender<VizFrame>,
    queued: Arc<AtomicUsize>,
    /// Notified each time the logger takes a frame off the queue (a run waiting for room).
    taken: Arc<(Mutex<()>, Condvar)>,
    logged: Arc<AtomicU64>,
    /// Frames not handed over because the logger was `MAX_VIZ_QUEUE` frames behind (live
    /// sources only: a recorded one waits instead, [`VizSink::send_waiting`]).
    refused: AtomicU64,
    handle: JoinHandle<SinkReport>,
    /// How long `finish` waits for the recording's end (None: as long as it takes).
    finish_within: Option<Duration>,
    what: String,
    /// What the logger said of itself meanwhile (the recording closed early), not yet taken.
    notices: Arc<Mutex<Vec<String>>>,
    /// [`FrameLogger::wants_images`].
    wants_images: bool,
    /// Set when the logger's thread panicked.
    failed: Arc<Mutex<Option<String>>>,
}

/// Frames the logger may be behind before new ones are not logged, or, from a recorded
/// source, before the run waits for it (a viewer that stalls must not grow the process
/// without bound).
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
        let wants_images = logger.wants_images();
        let queued = Arc::new(AtomicUsize::new(0));
        let taken = Arc::new((Mutex::new(()), Condvar::new()));
        let logged = Arc::new(AtomicU64::new(0));
        let (q, n, took) = (queued.clone(), logged.clone(), taken.clone());
        let notices = Arc::new(Mutex::new(Vec::new()));
        let said = notices.clone();
        let failed = Arc::new(Mutex::new(None::<String>));
        let panicked = failed.clone();
        let handle = std::thread::Builder::new()
            .name("vservo-viz".into())
            .spawn(move || {
                caught(&panicked, "the Rerun logger", move || {
                    lower_priority(10);
                    let mut rep = SinkReport::default();
                    for mut f in rx {
                        q.fetch_sub(1, Ordering::Relaxed);
                        {
                            let _g = took.0.lock().unwrap_or_else(|e| e.into_inner());
                            took.1.notify_all();
                        }
                        if rep.error.is_none() {
                            let t0 = Instant::now();
                            if let Err(e) = logger.log(&f) {
                                rep.error = Some(format!("{e:#}"));
                            }
                            if let Some(m) = logger.closed_early() {
                                rep.file_cut = true;
                                said.lock().unwrap_or_else(|e| e.into_inner()).push(m);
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
            })
            .expect("spawn the logger");
        Self {
            tx,
            queued,
            taken,
            logged,
            refused: AtomicU64::new(0),
            handle,
            finish_within,
            what: what.to_string(),
            notices,
            wants_images,
            failed,
        }
    }

    /// Whether the logger uses frames' pixels ([`FrameLogger::wants_images`]).
    pub fn wants_images(&self) -> bool {
        self.wants_images
    }

    /// Why the logger's thread died (a panic: a bug), if it did: the run ends.
    pub fn failed(&self) -> Option<String> {
        self.failed.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// What the logger said of itself since last asked (the recording closed early).
    pub fn take_notices(&self) -> Vec<String> {
        std::mem::take(&mut *self.notices.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// What the recording goes to, for messages.
    pub fn what(&self) -> &str {
        &self.what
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

    /// Hands a frame over once the logger is fewer than `bound` frames behind, waiting for it
    /// meanwhile (a recorded source has no deadline: every frame goes into the recording,
    /// and what waits for the logger stays bounded). The wait ends early when `stop` is set or
    /// the logger's thread has ended. Returns the frame (for its buffer) when the logger is
    /// gone, and how long the wait was.
    pub fn send_waiting(&self, f: VizFrame, bound: usize, stop: &AtomicBool) -> (Option<VizFrame>, Duration) {
        let t0 = Instant::now();
        let bound = bound.clamp(1, MAX_VIZ_QUEUE);
        if self.backlog() >= bound {
            let mut g = self.taken.0.lock().unwrap_or_else(|e| e.into_inner());
            while self.backlog() >= bound && !stop.load(Ordering::SeqCst) && !self.handle.is_finished() {
                g = self.taken.1.wait_timeout(g, Duration::from_millis(20)).unwrap_or_else(|e| e.into_inner()).0;
            }
        }
        let waited = t0.elapsed();
        self.queued.fetch_add(1, Ordering::Relaxed);
        match self.tx.send(f) {
            Ok(()) => (None, waited),
            Err(mpsc::SendError(f)) => {
                self.queued.fetch_sub(1, Ordering::Relaxed);
                (Some(f), waited)
            }
        }
    }

    /// Ends the recording: waits for the logger (at most `finish_within`, then leaves it
    /// behind with an error saying what may not have arrived).
    pub fn finish(self) -> SinkReport {
        let Self { tx, queued, logged, refused, handle, finish_within, what, notices, .. } = self;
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
        rep.notes = std::mem::take(&mut *notices.lock().unwrap_or_else(|e| e.into_inner()));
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
pub(super) fn lower_priority(nice: i32) {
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
    fn command(&mut self, record: &FrameRecord) -> Result<(), SinkError>;
    /// The run ends: a last zero command, and whatever the sink says of itself.
    fn finish(&mut self) -> Result<(), SinkError>;
}

/// A command sink that could not deliver.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SinkError {
    /// The transport refused a command (its words).
    #[error("{transport} on {topic}: {why}")]
    Refused { transport: &'static str, topic: String, why: String },
    /// Commands were dropped because the receiver took none for a while.
    #[error("{transport}: {dropped} of {total} twists on {topic} not sent (the subscriber's window was full: it took nothing for 10 commands)")]
    Dropped { transport: &'static str, topic: String, dropped: u64, total: u64 },
}
