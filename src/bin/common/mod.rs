//! What the three binaries share, process-level: exit codes and the one-line failure, printing
//! to a standard output that may close, the progress bar, argument parsers for clap, the
//! (Each binary uses a part of it.)
#![allow(dead_code)]

use std::path::Path;

use vservo::core::camera::Intrinsics;
use vservo::core::target::TagFamily;

/// A failure with the exit code it deserves: 2 for bad input, 1 for a runtime failure.
#[derive(Debug)]
pub enum Failure {
    BadInput(anyhow::Error),
    Runtime(anyhow::Error),
}

impl Failure {
    pub fn code(&self) -> i32 {
        match self {
            Failure::BadInput(_) => 2,
            Failure::Runtime(_) => 1,
        }
    }
    pub fn error(&self) -> &anyhow::Error {
        match self {
            Failure::BadInput(e) | Failure::Runtime(e) => e,
        }
    }
}

pub fn bad(e: impl Into<anyhow::Error>) -> Failure {
    Failure::BadInput(e.into())
}

pub fn runtime(e: impl Into<anyhow::Error>) -> Failure {
    Failure::Runtime(e.into())
}

/// Writes a line to standard output. When the reader has gone (`| head`), the process ends
/// quietly with 0, as Unix tools do; another write error (a full disk) ends it with 1 and says
/// so — never a panic.
pub fn say(args: std::fmt::Arguments) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_fmt(args).and_then(|_| out.write_all(b"\n")) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("standard output: {e}");
        std::process::exit(1);
    }
}

/// Prints `prog: reason` on one line and exits with the failure's code.
pub fn exit_with(prog: &str, r: Result<(), Failure>) -> ! {
    match r {
        Ok(()) => std::process::exit(0),
        Err(f) => {
            eprintln!("{prog}: {:#}", f.error());
            std::process::exit(f.code())
        }
    }
}

/// Reads a camera file: vservo JSON, OpenCV FileStorage (YAML/XML/JSON) or ROS camera_info.
pub fn read_camera(path: &Path) -> Result<Intrinsics, Failure> {
    vservo::io::camera_file::read(path).map(|(c, _)| c).map_err(bad)
}

/// Reads and checks a board file ([`vservo::core::board::Board`]).
pub fn read_board(path: &Path) -> Result<vservo::core::board::Board, Failure> {
    let text = std::fs::read_to_string(path).map_err(|e| bad(anyhow::anyhow!("{}: {e}", path.display())))?;
    vservo::core::board::Board::from_json(&text).map_err(|e| bad(anyhow::anyhow!("{}: {e}", path.display())))
}

/// Parses "family:id", e.g. "tag36h11:0".
pub fn parse_tag(s: &str) -> Result<(TagFamily, u32), String> {
    let (f, id) = s.split_once(':').ok_or_else(|| format!("expected FAMILY:ID (e.g. tag36h11:0), got {s:?}"))?;
    let family: TagFamily = f.parse().map_err(|e: vservo::core::target::UnknownFamily| e.to_string())?;
    let id: u32 = id.parse().map_err(|_| format!("tag id {id:?} is not a number"))?;
    if id >= family.count() {
        return Err(format!("tag id {id} is out of range for {family} (0..{})", family.count()));
    }
    Ok((family, id))
}

/// Parses "a,b,c" into three numbers.
pub fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("expected three numbers a,b,c, got {s:?}"))?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("expected three finite numbers a,b,c, got {s:?}"));
    }
    Ok([v[0], v[1], v[2]])
}

/// Parses nine comma-separated numbers (row-major) into a rotation, checking it is one.
pub fn parse_rotation(s: &str) -> Result<nalgebra::Rotation3<f64>, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("expected 9 numbers (row-major), got {s:?}"))?;
    if v.len() != 9 {
        return Err(format!("expected 9 numbers (row-major), got {}", v.len()));
    }
    let m = nalgebra::Matrix3::from_row_slice(&v);
    if (m * m.transpose() - nalgebra::Matrix3::identity()).abs().max() > 1e-2 || m.determinant() < 0.9 {
        return Err(format!("not a rotation matrix (RRᵀ ≠ I or det ≠ 1): {s}"));
    }
    Ok(vservo::core::geometry::so3::nearest_rotation(&m))
}

/// "AxB" (or "AXB"): two counts, each within `range`, for a grid's ROWSxCOLS or a size's
/// WIDTHxHEIGHT; `what` names the form in the error.
pub fn parse_pair(s: &str, range: std::ops::RangeInclusive<u32>, what: &str) -> Result<(u32, u32), String> {
    let p = |v: &str| v.trim().parse::<u32>().ok().filter(|n| range.contains(n));
    match s.split_once(['x', 'X']).map(|(a, b)| (p(a), p(b))) {
        Some((Some(a), Some(b))) => Ok((a, b)),
        Some(_) => Err(format!("expected {what}, each {}..={}, got {s:?}", range.start(), range.end())),
        None => Err(format!("expected {what} (e.g. 2x2), got {s:?}")),
    }
}

/// A progress bar on stderr when it is a terminal; nothing otherwise (quiet in pipes and CI).
pub fn progress(len: Option<u64>) -> Option<indicatif::ProgressBar> {
    std::io::IsTerminal::is_terminal(&std::io::stderr()).then(|| indicatif::ProgressBar::new(len.unwrap_or(0)))
}
