//! Where a recording goes (a file, a viewer at a URL, a spawned viewer), checked before the
//! run; the recording stream opened with the batching a file wants.

use super::VizError;
use std::path::Path;

use nalgebra::Vector3;
use rerun::RecordingStream;

use super::blueprint::{blueprint_plan, blueprint_run, scene_target, send_blueprint, Layout};
use super::blueprint::{scene_eye, Figures};
use crate::io::plan::Plan;

/// Where the recording goes.
#[derive(Clone, Debug)]
pub enum Sink {
    Save(std::path::PathBuf),
    Connect(String),
    Spawn,
}

/// A `--connect` URL at which no viewer answered.
#[derive(Clone, Debug)]
pub struct NoViewer {
    pub url: String,
    pub why: String,
}

impl Sink {
    /// The sink the command line asks for (`--save` before `--connect` before `--spawn`),
    /// with a `--connect` URL checked first (a TCP connection within 1 s): a viewer that is
    /// not there is an error the caller may refuse on or go on without.
    pub fn from_args(save: Option<&Path>, connect: Option<&str>, spawn: bool) -> Result<Option<Sink>, NoViewer> {
        Ok(match (save, connect, spawn) {
            (Some(p), _, _) => Some(Sink::Save(p.to_path_buf())),
            (_, Some(u), _) => {
                check_viewer(u, std::time::Duration::from_secs(1))
                    .map_err(|e| NoViewer { url: u.to_string(), why: e.to_string() })?;
                Some(Sink::Connect(u.to_string()))
            }
            (_, _, true) => Some(Sink::Spawn),
            _ => None,
        })
    }

    /// How long the final flush may wait: as long as it takes for a file, 2 s for a viewer
    /// (one over the network may vanish, and Rerun 0.36's gRPC sink never finishes its
    /// flush when nobody listens).
    pub fn flush_bound(&self) -> Option<std::time::Duration> {
        match self {
            Sink::Save(_) => None,
            Sink::Connect(_) | Sink::Spawn => Some(std::time::Duration::from_secs(2)),
        }
    }

    /// How many frames of the time series go into one `send_columns`: for a viewer few, so
    /// that its plots follow the run; for a file many (see [`FILE_BATCHING`]).
    pub fn series_rows(&self) -> usize {
        match self {
            Sink::Save(_) => 1024,
            Sink::Connect(_) | Sink::Spawn => 64,
        }
    }

    /// How many frames of pixels, overlays and poses go into one chunk an entity, and how
    /// late the oldest of them may go (besides a MiB of them): for a file as
    /// [`FILE_BATCHING`] batches rows, for a viewer few and soon, so that its view follows
    /// the run.
    pub fn frame_rows(&self) -> (usize, std::time::Duration) {
        match self {
            Sink::Save(_) => (FILE_BATCHING.flush_num_rows as usize, FILE_BATCHING.flush_tick),
            Sink::Connect(_) | Sink::Spawn => (4, std::time::Duration::from_millis(100)),
        }
    }

    /// What the sink is, for messages.
    pub fn describe(&self) -> String {
        match self {
            Sink::Save(p) => format!("recording {}", p.display()),
            Sink::Connect(u) => format!("the Rerun viewer at {u}"),
            Sink::Spawn => "the spawned Rerun viewer".to_string(),
        }
    }
}

/// Where a `--connect` URL (`rerun+http://host:port/proxy`, `rerun://…`, `rerun+https://…`)
/// listens: host and port (9876 when the URL names none).
pub fn viewer_address(url: &str) -> Result<(String, u16), VizError> {
    const SCHEMES: [&str; 5] = ["rerun+http", "rerun+https", "rerun", "http", "https"];
    let bad = |why: &str| VizError::Url(format!("{url:?}: {why}"));
    let parsed = url::Url::parse(url).map_err(|e| match e {
        url::ParseError::RelativeUrlWithoutBase => bad("a viewer URL starts with rerun+http://, rerun+https:// or rerun:// (e.g. rerun+http://127.0.0.1:9876/proxy)"),
        url::ParseError::InvalidPort => bad("its port is not a number of 0–65535"),
        url::ParseError::EmptyHost => bad("no host"),
        e => bad(&e.to_string()),
    })?;
    if !SCHEMES.contains(&parsed.scheme()) {
        return Err(bad("a viewer URL starts with rerun+http://, rerun+https:// or rerun:// (e.g. rerun+http://127.0.0.1:9876/proxy)"));
    }
    let host = match parsed.host() {
        Some(url::Host::Ipv6(a)) => a.to_string(),
        Some(h) => h.to_string(),
        None => return Err(bad("no host")),
    };
    if host.is_empty() {
        return Err(bad("no host"));
    }
    // Rerun's own schemes have no default port in the url crate; http(s) have 80/443, but a
    // viewer listens on 9876 unless told.
    Ok((host, parsed.port().unwrap_or(9876)))
}

/// Whether something listens at the viewer URL: a TCP connection within `timeout`.
pub fn check_viewer(url: &str, timeout: std::time::Duration) -> Result<(), VizError> {
    use std::net::ToSocketAddrs;
    let (host, port) = viewer_address(url)?;
    let addrs: Vec<_> = (host.as_str(), port)
        .to_socket_addrs()
        .map_err(|e| VizError::Unreachable(format!("{host}:{port}: {e}")))?
        .collect();
    let mut last = format!("{host}:{port}: no address");
    for a in addrs {
        match std::net::TcpStream::connect_timeout(&a, timeout) {
            Ok(_) => return Ok(()),
            Err(e) => last = format!("{a}: {e}"),
        }
    }
    Err(VizError::Unreachable(last))
}

/// Opens a plan's recording, its 3D view framed on the camera and the plan's target.
pub fn open_plan(sink: &Sink, plan: &Plan) -> Result<RecordingStream, VizError> {
    open_with(sink, blueprint_plan(), &scene_target(plan))
}

/// A run's recording whose plots carry the numbers of the paper's `figures`, its 3D view
/// framed on the camera and the plan's target.
pub fn open_run(sink: &Sink, figures: Option<Figures>, plan: &Plan) -> Result<RecordingStream, VizError> {
    open_with(sink, blueprint_run(figures), &scene_target(plan))
}

use super::APP;

/// How a recording to a file is cut into chunks. Rerun's file sink keeps, for the footer it
/// writes at the end, a row per chunk with a column for every (timeline, component) of the
/// recording: its memory grows by some kilobytes a chunk for as long as the run lasts. The
/// SDK's default (a chunk per entity every 200 ms) makes several chunks a frame at 30 frames/s;
/// nobody watches a file live, so here an entity's rows go out every 1024 rows or 1 MiB (some
/// twenty JPEG frames) and at least every 10 s. What is held meanwhile is bounded by those
/// (measured: a 10 000-frame synthetic run peaks at 123 MB, flat from 2 000 frames on, against
/// 110 → 130 MB and growing with the SDK's default).
pub const FILE_BATCHING: rerun::log::ChunkBatcherConfig = rerun::log::ChunkBatcherConfig {
    flush_tick: std::time::Duration::from_secs(10),
    flush_num_bytes: 1 << 20,
    flush_num_rows: 1024,
    ..rerun::log::ChunkBatcherConfig::DEFAULT
};

/// The recording `builder` makes for `sink`.
pub(super) fn start(builder: rerun::RecordingStreamBuilder, sink: &Sink) -> Result<RecordingStream, VizError> {
    if let Sink::Save(_) = sink {
        fixed_mmap_threshold();
    }
    let rec = match sink {
        // Rerun's RERUN_FLUSH_TICK_SECS, _NUM_BYTES and _NUM_ROWS still override it.
        Sink::Save(p) => builder.batcher_config(FILE_BATCHING.apply_env().unwrap_or(FILE_BATCHING)).save(p)?,
        Sink::Connect(url) => builder.connect_grpc_opts(url.clone())?,
        Sink::Spawn => builder.spawn_opts(&spawn_options())?,
    };
    // The recording's clocks are `frame` and `time`; Rerun's wall-clock `log_time` would be a
    // third timeline in every chunk (and in every row of a file's footer).
    rec.set_log_time_enabled(false);
    Ok(rec)
}

/// Keeps glibc's malloc from holding on to a recording's freed chunks. Its threshold above
/// which blocks are mapped (and unmapped when freed) starts at 128 KiB but rises to the
/// largest mapped block freed, up to 32 MiB: once a batch of video samples (up to
/// [`FILE_BATCHING`]'s 1 MiB) has been freed, blocks of that size come from the heap of each
/// thread that allocates them (the logger's, the batcher's, the file writer's) and stay there:
/// measured, peak memory grew by 16 MB from a 1 MB to a 146 MB video, 6 MB with the threshold
/// held at 128 KiB (`scripts/memory_bench.sh`'s clips: +7 MB from 1 to 116 MB). Left alone
/// when MALLOC_MMAP_THRESHOLD_ is set.
fn fixed_mmap_threshold() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            if std::env::var_os("MALLOC_MMAP_THRESHOLD_").is_none() {
                // SAFETY: mallopt only sets an allocator parameter; any thread may call it.
                unsafe {
                    libc::mallopt(libc::M_MMAP_THRESHOLD, 128 << 10);
                }
            }
        });
    }
}

/// Whether the file at `path` ends as a finished .rrd does: with Rerun's stream footer (the
/// last 32 bytes: one entry, the span of the RRD footer before it, then "RRF2", "FOOT" and
/// the entry count, 1). The writer puts it there last, when the recording is closed; a file
/// whose writes failed (a full disk) or that is still being written lacks it. This reads
/// the end only; `rerun rrd verify` checks the whole file.
pub fn ends_with_rrd_footer(path: &Path) -> std::io::Result<bool> {
    use std::io::{Read, Seek, SeekFrom};
    const SIZE: u64 = 32;
    let mut f = std::fs::File::open(path)?;
    let len = f.metadata()?.len();
    if len < SIZE {
        return Ok(false);
    }
    f.seek(SeekFrom::Start(len - SIZE))?;
    let mut b = [0u8; SIZE as usize];
    f.read_exact(&mut b)?;
    let u64_at = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
    let (start, span) = (u64_at(0), u64_at(8));
    let entries = u32::from_le_bytes(b[28..32].try_into().expect("4 bytes"));
    Ok(&b[20..24] == b"RRF2"
        && &b[24..28] == b"FOOT"
        && entries == 1
        && start.checked_add(span).is_some_and(|end| end <= len - SIZE))
}

/// How `--spawn` starts the viewer: listening on this machine alone. The Rerun CLI binds every
/// interface by default, which would offer the camera's stream to the whole network; to share a
/// viewer on purpose, start one yourself (`rerun --bind 0.0.0.0`) and `--connect` to it.
pub fn spawn_options() -> rerun::SpawnOptions {
    rerun::SpawnOptions { extra_args: vec!["--bind".into(), "127.0.0.1".into()], ..Default::default() }
}

pub(super) fn open_with(sink: &Sink, layout: Layout, target: &Vector3<f64>) -> Result<RecordingStream, VizError> {
    let rec = start(rerun::RecordingStreamBuilder::new(APP), sink)?;
    send_blueprint(&rec, &layout.blueprint, scene_eye(target).map(|e| (layout.scene, e)))?;
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::viewer_address;

    #[test]
    fn a_closed_recording_ends_with_its_footer_and_a_cut_one_does_not() {
        let dir = std::env::temp_dir().join(format!("vservo-footer-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let rrd = dir.join("run.rrd");
        let sink = super::Sink::Save(rrd.clone());
        let rec = super::start(rerun::RecordingStreamBuilder::new(super::APP), &sink).unwrap();
        rec.log("x", &rerun::Scalars::single(1.0)).unwrap();
        drop(rec);
        assert!(super::ends_with_rrd_footer(&rrd).unwrap(), "closed: the footer is there");
        let len = std::fs::metadata(&rrd).unwrap().len();
        std::fs::OpenOptions::new().write(true).open(&rrd).unwrap().set_len(len - 1).unwrap();
        assert!(!super::ends_with_rrd_footer(&rrd).unwrap(), "cut by a byte");
        std::fs::write(&rrd, b"RRF2").unwrap();
        assert!(!super::ends_with_rrd_footer(&rrd).unwrap(), "too short");
        assert!(super::ends_with_rrd_footer(&dir.join("none.rrd")).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn viewer_urls_give_host_and_port() {
        let ok = |u: &str| viewer_address(u).unwrap();
        assert_eq!(ok("rerun+http://127.0.0.1:9876/proxy"), ("127.0.0.1".into(), 9876));
        assert_eq!(ok("rerun+http://viewer.lab:9000/proxy"), ("viewer.lab".into(), 9000));
        assert_eq!(ok("rerun://10.0.0.2/proxy"), ("10.0.0.2".into(), 9876));
        assert_eq!(ok("rerun+http://[::1]:9877/proxy"), ("::1".into(), 9877));
        for bad in ["localhost:9876", "rerun+http://127.0.0.1:99999/proxy", "rerun+http:///proxy", "ftp://h/x", "x"] {
            assert!(viewer_address(bad).is_err(), "{bad}");
        }
    }
}
