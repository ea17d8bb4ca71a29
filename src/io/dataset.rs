//! Generates the bundled datasets with vservo's own renderer: a reference image, the
//! prerecorded desired sequence (trajectory (58)), a current-stream video of the target on
//! another path, ground truth for all, and the camera file. See datasets/README.md.

use std::io::Write;
use std::path::Path;

use nalgebra::{Isometry3, UnitQuaternion};
use serde::Serialize;

use crate::core::target::TagFamily;
use crate::io::image::write_gray;
use crate::io::video_writer::VideoSink;
use crate::sim::render::{Background, RenderSettings, Renderer};
use crate::sim::Scenario;
use crate::vision::bitmap::tag_bitmap;

/// What to generate.
#[derive(Clone, Debug)]
pub struct DatasetSpec {
    pub scenario: Scenario,
    pub family: TagFamily,
    pub tag_id: u32,
    pub tag_size_m: f64,
    pub fps: f64,
    pub duration_secs: f64,
    /// Time constant of the current path's approach from (x_f(0), R(0)) to the desired one.
    pub approach_secs: f64,
    /// A board of several tags rendered instead of the one tag (`family`, `tag_id` and
    /// `tag_size_m` then unused).
    pub board: Option<crate::core::board::Board>,
}

#[derive(Serialize)]
struct TruthRow<'a> {
    frame: usize,
    time_secs: f64,
    image: &'a str,
    /// x_f (metres) and R (row-major) of cam_from_target, (3).
    x_f: [f64; 3],
    rotation: [[f64; 3]; 3],
}

fn rows(iso: &Isometry3<f64>) -> ([f64; 3], [[f64; 3]; 3]) {
    let r = iso.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = iso.translation.vector;
    (
        [t.x, t.y, t.z],
        [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]],
    )
}

/// The current stream's path: from the initial pose toward the desired trajectory,
/// closing the gap as 1 − exp(−t/τ) (translation interpolated, rotation slerped).
pub fn current_path(spec: &DatasetSpec, t: f64) -> Isometry3<f64> {
    let sc = &spec.scenario;
    let d = sc.desired_pose(t);
    let s = 1.0 - (-t / spec.approach_secs).exp();
    let x = sc.initial.translation.vector * (1.0 - s) + d.translation.vector * s;
    let q: UnitQuaternion<f64> = sc.initial.rotation.slerp(&d.rotation, s);
    Isometry3::from_parts(nalgebra::Translation3::from(x), q)
}

/// Why a dataset could not be written.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Detect(#[from] crate::vision::detect::DetectError),
    #[error(transparent)]
    Image(#[from] crate::io::image::ImageError),
    #[error(transparent)]
    Bitmap(#[from] crate::vision::bitmap::BitmapError),
    #[error(transparent)]
    Source(#[from] crate::io::source::SourceError),
    #[error(transparent)]
    Plan(#[from] crate::io::plan::PlanError),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    OpenCv(#[from] opencv::Error),
}

/// Writes `out/{camera.json, reference.png, reference.json, desired/*.png,
/// desired/truth.jsonl, desired/timestamps.txt, current.mp4, current_truth.jsonl}`.
pub fn generate(out: &Path, spec: &DatasetSpec) -> Result<(), DatasetError> {
    let sc = &spec.scenario;
    std::fs::create_dir_all(out.join("desired"))?;
    let (bitmap, size_m) = match &spec.board {
        Some(b) => crate::vision::bitmap::board_bitmap(b)?,
        None => (tag_bitmap(spec.family, spec.tag_id)?, spec.tag_size_m),
    };
    let settings = RenderSettings { background: Background::Plain(150), ..Default::default() };
    let mut r = Renderer::new(sc.camera, bitmap, size_m, settings);
    std::fs::write(out.join("camera.json"), serde_json::to_string_pretty(&sc.camera)?)?;
    write_gray(&out.join("reference.png"), &r.render(&sc.reference))?;
    let (x, rot) = rows(&sc.reference);
    std::fs::write(
        out.join("reference.json"),
        serde_json::to_string_pretty(
            &serde_json::json!({"image": "reference.png", "x_f_star": x, "r_star": rot, "tag": {"family": spec.family.name(), "id": spec.tag_id, "size_m": spec.tag_size_m}}),
        )?,
    )?;
    let n = (spec.duration_secs * spec.fps).round() as usize;
    let mut truth = std::io::BufWriter::new(std::fs::File::create(out.join("desired/truth.jsonl"))?);
    let mut stamps = std::io::BufWriter::new(std::fs::File::create(out.join("desired/timestamps.txt"))?);
    writeln!(stamps, "# image time_secs")?;
    for k in 0..=n {
        let t = k as f64 / spec.fps;
        let pose = sc.desired_pose(t);
        let name = format!("desired_{k:04}.png");
        write_gray(&out.join("desired").join(&name), &r.render(&pose))?;
        let (x, rot) = rows(&pose);
        serde_json::to_writer(&mut truth, &TruthRow { frame: k, time_secs: t, image: &name, x_f: x, rotation: rot })?;
        writeln!(truth)?;
        writeln!(stamps, "{name} {t:.6}")?;
    }
    let mut video = VideoSink::create(&out.join("current.mp4"), spec.fps, sc.camera.width_px, sc.camera.height_px)?;
    let mut truth = std::io::BufWriter::new(std::fs::File::create(out.join("current_truth.jsonl"))?);
    for k in 0..=n {
        let t = k as f64 / spec.fps;
        let pose = current_path(spec, t);
        video.write(&r.render(&pose))?;
        let (x, rot) = rows(&pose);
        serde_json::to_writer(
            &mut truth,
            &TruthRow { frame: k, time_secs: t, image: "current.mp4", x_f: x, rotation: rot },
        )?;
        writeln!(truth)?;
    }
    video.finish()?;
    Ok(())
}
