//! Helpers shared by the integration tests: OpenCV matrix conversions (for the tests that
//! compare with OpenCV), scratch folders, the bundled dataset, a fitted plan, the binaries
//! run from a test ([`Bin`]) and their JSON lines read back ([`records`]), .rrd checks with
//! the real `rerun` CLI, the private network namespace every DDS participant of the tests
//! runs in, and documented figures held ([`holds`]).
#![allow(dead_code)]

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};

use nalgebra::{Matrix3, Vector3};
use opencv::core::Mat;
use opencv::prelude::*;

/// A 3×3 f64 Mat of a matrix.
pub fn mat3(m: &Matrix3<f64>) -> Mat {
    let rows: Vec<Vec<f64>> = (0..3).map(|r| (0..3).map(|c| m[(r, c)]).collect()).collect();
    Mat::from_slice_2d(&rows).unwrap()
}

/// A 3×3 f64 Mat back to a matrix.
pub fn to_mat3(m: &Mat) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| *m.at_2d::<f64>(r as i32, c as i32).unwrap())
}

/// A 3×1 f64 Mat to a vector.
pub fn to_vec3(m: &Mat) -> Vector3<f64> {
    Vector3::new(*m.at_2d::<f64>(0, 0).unwrap(), *m.at_2d::<f64>(1, 0).unwrap(), *m.at_2d::<f64>(2, 0).unwrap())
}

pub fn out_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("vservo-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn dataset() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/paper")
}

/// `vsplan fit` on the bundled desired images (with `--save`), once per test binary: every
/// test of it reads the same plan.
pub fn fit_plan() -> &'static Path {
    static PLAN: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    PLAN.get_or_init(|| {
        let dir = out_dir().join("paper-plan");
        std::fs::create_dir_all(&dir).unwrap();
        let plan = dir.join("plan.json");
        let rrd = dir.join("plan.rrd");
        let o = Bin::vsplan().arg("fit").arg(dataset().join("desired")).arg("-o").arg(&plan).save(&rrd).ok();
        println!("{}", o.stdout);
        plan
    })
}

/// `vsrun --plan PLAN --jsonl JSONL --save RRD`, to which a test adds the source.
pub fn vsrun(plan: &Path, jsonl: &Path, rrd: &Path) -> Bin {
    Bin::vsrun().plan(plan).jsonl(jsonl).save(rrd)
}

/// One run of a vservo binary from a test: [`Bin::vsrun`], [`Bin::vsplan`] or [`Bin::vsbench`],
/// the arguments added (`plan`, `jsonl`, `save` for the usual ones; `env`, `current_dir`,
/// `stdin`, `stdout` where the test needs them), then [`Bin::ok`] (it must succeed),
/// [`Bin::exits`] (with that code), [`Bin::output`] (whatever it does) — each waits for it and
/// gives its output as text, and a failure's message says the command line and its standard
/// error — or [`Bin::spawn`] for a test that feeds, reads or signals it while it runs (its
/// [`Ran`] from [`Ran::of`]).
pub struct Bin {
    cmd: Command,
    line: String,
    /// Whether the test set its standard output ([`Bin::spawn`] pipes it otherwise).
    stdout_set: bool,
}

/// What a [`Bin`] run gave.
pub struct Ran {
    pub status: ExitStatus,
    pub stdout: String,
    pub stderr: String,
}

/// The folder the test's vservo binaries are built in (for a script that runs them itself).
pub fn bin_dir() -> PathBuf {
    Path::new(VSRUN).parent().unwrap().to_path_buf()
}

/// vsrun's path, for a shell script that starts it beside other processes (in a network
/// namespace, say); anything else runs it through [`Bin::vsrun`].
pub const VSRUN: &str = env!("CARGO_BIN_EXE_vsrun");

impl Ran {
    /// A finished child's output as text ([`Bin::spawn`]'s `wait_with_output`).
    pub fn of(o: Output) -> Self {
        Ran {
            status: o.status,
            stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
            stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
        }
    }
}

impl Bin {
    fn new(path: &str, name: &str) -> Self {
        Self { cmd: Command::new(path), line: name.to_string(), stdout_set: false }
    }

    pub fn vsrun() -> Self {
        Self::new(VSRUN, "vsrun")
    }

    pub fn vsplan() -> Self {
        Self::new(env!("CARGO_BIN_EXE_vsplan"), "vsplan")
    }

    pub fn vsbench() -> Self {
        Self::new(env!("CARGO_BIN_EXE_vsbench"), "vsbench")
    }

    pub fn arg(mut self, a: impl AsRef<OsStr>) -> Self {
        self.line += &format!(" {}", a.as_ref().to_string_lossy());
        self.cmd.arg(a);
        self
    }

    pub fn args<S: AsRef<OsStr>>(mut self, args: impl IntoIterator<Item = S>) -> Self {
        for a in args {
            self = self.arg(a);
        }
        self
    }

    /// `--plan PLAN`.
    pub fn plan(self, plan: impl AsRef<OsStr>) -> Self {
        self.arg("--plan").arg(plan)
    }

    /// `--jsonl PATH` (`-`: standard output).
    pub fn jsonl(self, path: impl AsRef<OsStr>) -> Self {
        self.arg("--jsonl").arg(path)
    }

    /// `--save RRD`.
    pub fn save(self, rrd: impl AsRef<OsStr>) -> Self {
        self.arg("--save").arg(rrd)
    }

    pub fn env(mut self, key: impl AsRef<OsStr>, value: impl AsRef<OsStr>) -> Self {
        self.cmd.env(key, value);
        self
    }

    /// Runs it from `dir` (relative paths in its arguments are from there).
    pub fn current_dir(mut self, dir: impl AsRef<Path>) -> Self {
        self.cmd.current_dir(dir);
        self
    }

    /// Its standard input (a file, or [`Stdio::piped`] to write to the spawned child's).
    pub fn stdin(mut self, s: impl Into<Stdio>) -> Self {
        self.cmd.stdin(s);
        self
    }

    /// Its standard output (a file: then [`Ran::stdout`] is empty).
    pub fn stdout(mut self, s: impl Into<Stdio>) -> Self {
        self.cmd.stdout(s);
        self.stdout_set = true;
        self
    }

    /// Starts it with its standard error piped, its standard output too unless set (and its
    /// input as set): for a test that writes to it, reads it as it runs or signals it, then
    /// waits with `wait_with_output` (its [`Ran`] through [`Ran::of`]).
    pub fn spawn(mut self) -> Child {
        if !self.stdout_set {
            self.cmd.stdout(Stdio::piped());
        }
        self.cmd.stderr(Stdio::piped());
        self.cmd.spawn().unwrap_or_else(|e| panic!("{}: {e}", self.line))
    }

    /// Runs it to its end, whatever it exits with.
    pub fn output(mut self) -> Ran {
        Ran::of(self.cmd.output().unwrap_or_else(|e| panic!("{}: {e}", self.line)))
    }

    /// Runs it to its end; it must succeed.
    pub fn ok(self) -> Ran {
        let line = self.line.clone();
        let r = self.output();
        assert!(r.status.success(), "{line}: {}\n{}", r.status, r.stderr);
        r
    }

    /// Runs it to its end; it must exit with `code`.
    pub fn exits(self, code: i32) -> Ran {
        let line = self.line.clone();
        let r = self.output();
        assert_eq!(r.status.code(), Some(code), "{line}: {}\n{}", r.status, r.stderr);
        r
    }
}

/// A JSON-lines file's records, in order.
pub fn records(path: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .enumerate()
        .map(|(k, l)| serde_json::from_str(l).unwrap_or_else(|e| panic!("{} line {}: {e}", path.display(), k + 1)))
        .collect()
}

/// Checks an .rrd with the real `rerun rrd verify`, then counts rows per entity and column
/// from `rerun rrd print`'s chunk summaries.
pub fn rrd_rows(rrd: &Path) -> impl Fn(&str, &str) -> usize {
    let on_path = Command::new("rerun").arg("--version").output().map(|o| o.status.success()).unwrap_or(false);
    assert!(on_path, "the rerun CLI is not on PATH: run the tests through scripts/test.sh, which installs it");
    let v = Command::new("rerun").args(["rrd", "verify"]).arg(rrd).output().unwrap();
    assert!(v.status.success(), "rerun rrd verify: {}", String::from_utf8_lossy(&v.stderr));
    let p = Command::new("rerun").args(["rrd", "print"]).arg(rrd).output().unwrap();
    let printed = String::from_utf8_lossy(&p.stdout).into_owned();
    move |entity: &str, column: &str| -> usize {
        printed
            .lines()
            .filter(|l| l.contains(&format!(" - {entity} - ")) && l.contains(column))
            .filter_map(|l| l.split(" with ").nth(1)?.split(' ').next()?.parse::<usize>().ok())
            .sum()
    }
}

/// The opening eye of the recording's 3D view, as the real `rerun rrd print -vvv` shows its
/// blueprint: (position, look target, up), after checking that the property sits below a
/// view of class 3D.
pub fn rrd_eye(rrd: &Path) -> ([f64; 3], [f64; 3], [f64; 3]) {
    let p = Command::new("rerun").args(["rrd", "print", "-vvv"]).arg(rrd).output().unwrap();
    assert!(p.status.success(), "rerun rrd print: {}", String::from_utf8_lossy(&p.stderr));
    let text = String::from_utf8_lossy(&p.stdout).into_owned();
    let lines: Vec<&str> = text.lines().collect();
    let header = |suffix: &str| {
        lines.iter().position(|l| l.starts_with("Chunk(") && l.trim_end().ends_with(&format!("{suffix} -")))
    };
    let eye_at = lines
        .iter()
        .position(|l| l.starts_with("Chunk(") && l.contains("/EyeControls3D -"))
        .expect("an EyeControls3D property in the blueprint");
    let view = lines[eye_at].split(" - ").nth(1).unwrap().trim().trim_end_matches("/EyeControls3D").to_string();
    let view_at = header(&format!(" - {view}")).unwrap_or_else(|| panic!("no blueprint for {view}"));
    let row = |from: usize| *lines[from..].iter().find(|l| l.contains("│ │ row_")).unwrap();
    assert!(row(view_at).contains("[3D]"), "{view} is not a 3D view: {}", row(view_at));
    // Columns in the order printed: eye_up, look_target, position.
    let nums: Vec<f64> = row(eye_at)
        .split("[[")
        .skip(1)
        .flat_map(|c| {
            c.split("]]").next().unwrap().split(", ").map(|x| x.trim().parse::<f64>().unwrap()).collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(nums.len(), 9, "{}", row(eye_at));
    let v = |k: usize| [nums[3 * k], nums[3 * k + 1], nums[3 * k + 2]];
    let header_line =
        lines[eye_at..].iter().find(|l| l.contains("EyeControls3D:eye_up") && l.contains("RowId")).unwrap();
    let order: Vec<usize> = ["EyeControls3D:eye_up", "EyeControls3D:look_target", "EyeControls3D:position"]
        .iter()
        .map(|c| header_line.find(c).unwrap())
        .collect();
    assert!(order[0] < order[1] && order[1] < order[2], "columns not in the expected order: {header_line}");
    (v(2), v(1), v(0))
}

/// A short desired sequence: the first `n` bundled desired images in `dir/desired`, the
/// reference image beside it (and `camera.json` too when `with_camera`). Returns the
/// images' folder.
pub fn short_desired(dir: &Path, n: usize, with_camera: bool) -> PathBuf {
    let desired = dir.join("desired");
    std::fs::create_dir_all(&desired).unwrap();
    for k in 0..n {
        let name = format!("desired_{k:04}.png");
        std::fs::copy(dataset().join("desired").join(&name), desired.join(&name)).unwrap();
    }
    std::fs::copy(dataset().join("reference.png"), dir.join("reference.png")).unwrap();
    if with_camera {
        std::fs::copy(dataset().join("camera.json"), dir.join("camera.json")).unwrap();
    }
    desired
}

/// `bash -c SCRIPT` in a new network namespace where only loopback exists (multicast on, so
/// DDS discovery works there, and nowhere else): every DDS participant of the tests (rclpy,
/// Cyclone DDS, vservo's node) runs in one. Arguments added to the command are the script's
/// `$0`, `$1`, …; the namespace failing to come up is exit 90.
pub fn in_netns(script: &str) -> Command {
    let mut c = Command::new("unshare");
    c.args([
        "-n",
        "bash",
        "-c",
        &format!(
            "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo || exit 90\n{script}"
        ),
    ]);
    c
}

/// Checks that `value` holds a figure the docs give, `documented` as written there ("0.0043",
/// "-0.0002", "1.1e-4"): within `rel` of it, or within half its last written digit where
/// that is wider (what the figure's rounding allows). Prints both.
pub fn holds(what: &str, value: f64, documented: &str, rel: f64) {
    let doc: f64 = documented.parse().unwrap_or_else(|_| panic!("not a number: {documented}"));
    let (mantissa, exp) = match documented.find(['e', 'E']) {
        Some(i) => (&documented[..i], documented[i + 1..].parse::<i32>().unwrap()),
        None => (documented, 0),
    };
    let decimals = mantissa.find('.').map_or(0, |i| mantissa.len() - i - 1) as i32;
    let tol = (rel * doc.abs()).max(0.5 * 10f64.powi(exp - decimals)) * (1.0 + 1e-9);
    println!("{what}: {value:.6} (documented {documented})");
    assert!((value - doc).abs() <= tol, "{what}: {value} against the documented {documented} (±{tol:.2e})");
}

/// `s` as one single-quoted shell word.
pub fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}
