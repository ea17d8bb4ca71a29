//! The decoding thread: a source decoded and converted to gray into recycled buffers, fed to
//! a bounded queue of two frames or, for a live source, a slot that keeps only the newest.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::io::source::{Frame, FrameSource, SourceError, Synthetic};
use crate::vision::image::GrayImage;

use super::sinks::{finished_within, panic_text};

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
    video_stream: Option<(crate::io::source::StreamCodec, std::path::PathBuf)>,
    /// A live source ([`FrameSource::is_live`], or one fed newest-only): what the run cannot
    /// take is dropped, counted; otherwise the run waits for its outputs.
    live: bool,
    /// What the source is, for stall reports.
    label: String,
    watch: StallWatch,
}

/// Stalls of a live feed (the newest-frame one; a queued file waits for the decoder, not for
/// the world), seen from the command's path: no frame for [`STALL_PERIODS`] frame
/// periods (at least [`STALL_MIN`]) is one stall, reported once when it starts and once when
/// frames come back, with its length.
#[derive(Debug)]
struct StallWatch {
    /// When the last frame arrived, and its time.
    last: Option<(Instant, f64)>,
    /// The inter-arrival time, smoothed.
    period: f64,
    /// A stall was reported and frames have not come back yet.
    stalled: bool,
    /// A stall that just ended: its length, for the next frame's record.
    ended: Option<f64>,
}

/// A stall is this many frame periods without a frame …
pub const STALL_PERIODS: f64 = 5.0;
/// … and at least this long.
pub const STALL_MIN: Duration = Duration::from_millis(250);

impl StallWatch {
    fn limit(&self) -> Duration {
        STALL_MIN.max(Duration::from_secs_f64(STALL_PERIODS * self.period))
    }

    /// A frame arrived now.
    fn frame(&mut self, time_secs: f64) {
        let now = Instant::now();
        if let Some((at, _)) = self.last {
            let dt = now.duration_since(at).as_secs_f64();
            if std::mem::take(&mut self.stalled) {
                self.ended = Some(dt);
            } else if dt > 0.0 && dt < 1.0 {
                self.period += 0.1 * (dt - self.period);
            }
        }
        self.last = Some((now, time_secs));
    }

    /// Whether the wait since the last frame is now a stall (once per stall): its start's
    /// time on the source's clock and the limit passed.
    fn check(&mut self) -> Option<(f64, f64)> {
        let (at, t) = self.last?;
        let waited = at.elapsed();
        if self.stalled || waited <= self.limit() {
            return None;
        }
        self.stalled = true;
        Some((t + waited.as_secs_f64(), self.limit().as_secs_f64()))
    }
}

impl Decoder {
    pub fn spawn(mut source: Box<dyn FrameSource + Send>, feed: Feed) -> Self {
        let (recycle, recycled) = mpsc::channel::<GrayImage>();
        let dropped = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let len_hint = source.len_hint();
        let video_asset = source.video_asset().map(|p| p.to_path_buf());
        // Newest-only is a live feed whatever the source (a pipe with --latest-only).
        let live = source.is_live() || feed == Feed::Latest;
        // A stream with frames left out does not decode: a live feed's frames go as images.
        let video_stream = source.video_stream().filter(|_| !live).map(|(c, p)| (c, p.to_path_buf()));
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
        let label = source.describe();
        let (d, st, thread_label) = (dropped.clone(), stop.clone(), label.clone());
        let handle = std::thread::Builder::new()
            .name("vservo-decode".into())
            .spawn(move || {
                let mut decode = Stage::default();
                let mut own_dropped = 0u64;
                while !st.load(Ordering::Relaxed) {
                    // A panic in the source's code (a bug) is caught here and becomes the
                    // stream's last item, an error: the run ends with its message, exit 1,
                    // instead of taking the thread's end for the video's.
                    let next = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        while let Ok(img) = recycled.try_recv() {
                            source.recycle(img);
                        }
                        let t0 = Instant::now();
                        let next = source.next_frame();
                        decode.add(t0.elapsed());
                        // Frames the source passed over itself count with the feed's drops.
                        let own = source.dropped();
                        d.fetch_add(own.saturating_sub(own_dropped), Ordering::Relaxed);
                        own_dropped = own;
                        next
                    }))
                    .unwrap_or_else(|p| {
                        Err(SourceError::Panicked { label: thread_label.clone(), message: panic_text(p.as_ref()) })
                    });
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
        let watch = StallWatch { last: None, period: 1.0 / 30.0, stalled: false, ended: None };
        Self {
            channel,
            recycle,
            dropped,
            stop,
            handle: Some(handle),
            len_hint,
            video_asset,
            video_stream,
            live,
            label,
            watch,
        }
    }

    /// The length of a stall that ended with the frame just returned (once), seconds.
    pub fn take_stall_end(&mut self) -> Option<f64> {
        self.watch.ended.take()
    }

    /// The next frame (blocking), an error, or None at the end.
    pub fn next(&mut self) -> Option<Result<Frame, SourceError>> {
        self.next_unless(&AtomicBool::new(false))
    }

    /// The next frame, an error, or None at the end or once `stop` is set (checked every
    /// 50 ms while waiting: a stalled camera does not keep a stop waiting). A live feed that
    /// gives no frame for a while returns one [`SourceError::Stalled`] per stall.
    pub fn next_unless(&mut self, stop: &AtomicBool) -> Option<Result<Frame, SourceError>> {
        const POLL: Duration = Duration::from_millis(20);
        let next = match &self.channel {
            Channel::Queue(rx) => loop {
                match rx.recv_timeout(POLL) {
                    Ok(f) => break Some(f),
                    Err(mpsc::RecvTimeoutError::Disconnected) => break None,
                    Err(mpsc::RecvTimeoutError::Timeout) if stop.load(Ordering::SeqCst) => break None,
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                }
            },
            Channel::Latest(s) => {
                let mut g = s.0.lock().unwrap_or_else(|e| e.into_inner());
                loop {
                    if let Some(f) = g.frame.take() {
                        break Some(f);
                    }
                    if g.ended || stop.load(Ordering::SeqCst) {
                        break None;
                    }
                    if let Some((time_secs, secs)) = self.watch.check() {
                        break Some(Err(SourceError::Stalled { time_secs, label: self.label.clone(), secs }));
                    }
                    g = s.1.wait_timeout(g, POLL).unwrap_or_else(|e| e.into_inner()).0;
                }
            }
        };
        if let Some(Ok(f)) = &next {
            self.watch.frame(f.time_secs);
        }
        next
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
        self.stop_thread()
    }

    fn stop_thread(&mut self) -> Stage {
        self.stop.store(true, Ordering::Relaxed);
        // Unblock a thread waiting to queue a frame.
        if let Channel::Queue(rx) = &self.channel {
            while rx.try_recv().is_ok() {}
        }
        let h = self.handle.take();
        // Our end of the channel dropped: a thread that queues again gets an error and ends.
        self.channel = Channel::Queue(mpsc::sync_channel(0).1);
        // A thread blocked reading (a pipe whose writer stays open, a stalled stream) is left
        // behind after a second rather than holding up the end of the run.
        match h {
            Some(h) if finished_within(&h, Duration::from_secs(1)) => h.join().unwrap_or_default(),
            _ => Stage::default(),
        }
    }
}

impl Drop for Decoder {
    /// A run that fails after its input opened (a viewer that must be there is not, an output
    /// that cannot be created) stops the decoding thread too: left running inside OpenCV while
    /// the process exits, it met the C++ runtime's teardown ("pure virtual method called", an
    /// abort instead of exit 1, seen under load in tests/reliability.rs).
    fn drop(&mut self) {
        if self.handle.is_some() {
            self.stop_thread();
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
    /// Whether the frames come live (a camera, a stream, a topic, a newest-only pipe): the run
    /// then drops what it cannot take, counted. Otherwise (a file, a folder, a lockstep pipe,
    /// the synthetic loop) nothing has a deadline and the run waits for its outputs: the
    /// recording holds every frame.
    pub fn is_live(&self) -> bool {
        match self {
            Input::Decoded(d) => d.live,
            Input::Synthetic(_) => false,
        }
    }
    /// An MP4 the viewer plays itself (logged as an asset, frames as references).
    pub fn video_asset(&self) -> Option<&std::path::Path> {
        match self {
            Input::Decoded(d) => d.video_asset.as_deref(),
            Input::Synthetic(_) => None,
        }
    }
    /// A video whose frames carry their encoded samples ([`FrameSource::video_stream`]): the
    /// codec and the file.
    pub fn video_stream(&self) -> Option<(crate::io::source::StreamCodec, &std::path::Path)> {
        match self {
            Input::Decoded(d) => d.video_stream.as_ref().map(|(c, p)| (*c, p.as_path())),
            Input::Synthetic(_) => None,
        }
    }
}
