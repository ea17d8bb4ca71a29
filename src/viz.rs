//! The Rerun recording: entity layout, styling and the default blueprint. The only module
//! that touches `rerun`.
//!
//! Entities: `world/camera` (Pinhole, RDF) with `world/camera/image` (the frame) and
//! overlays `.../corners` (current), `.../desired`, `.../reference`, `.../track`;
//! `signals/e_v/{u,v,log_alpha}`, `signals/e_omega/{x,y,z}`, `command/v/*`,
//! `command/omega/*`, `estimate/z1_star`, `estimate/s1/*`, `truth/*`; for plans
//! `plan/p_ed/*`, `plan/theta_d/*` (samples as points, the spline as a line).
//! Timelines: `frame` (sequence) and `time` (seconds).

use std::path::Path;

use nalgebra::Point2;

use rerun::blueprint::{Blueprint, Horizontal, Spatial2DView, TimeSeriesView, Vertical};
use rerun::RecordingStream;

use crate::camera::Intrinsics;
use crate::image::GrayImage;
use crate::plan::Plan;
use crate::run::FrameRecord;

pub const GREEN: [u8; 3] = [40, 200, 80];
pub const ORANGE: [u8; 3] = [250, 150, 30];
pub const BLUE: [u8; 3] = [60, 130, 250];
pub const AXES: [[u8; 3]; 3] = [[230, 60, 60], [60, 180, 60], [60, 110, 230]];

/// Where the recording goes.
#[derive(Clone, Debug)]
pub enum Sink {
    Save(std::path::PathBuf),
    Connect(String),
    Spawn,
}

fn blueprint_run() -> Blueprint {
    Blueprint::new(Horizontal::new([
        Spatial2DView::new("camera image").with_origin("world/camera/image").into(),
        Vertical::new([
            TimeSeriesView::new("e_v (pixels, −ln α)").with_origin("signals/e_v").into(),
            TimeSeriesView::new("e_ω (rad)").with_origin("signals/e_omega").into(),
            TimeSeriesView::new("commands").with_origin("command").into(),
            TimeSeriesView::new("estimates").with_origin("estimate").into(),
        ])
        .into(),
    ]))
}

fn blueprint_plan() -> Blueprint {
    Blueprint::new(Horizontal::new([
        Spatial2DView::new("desired image").with_origin("world/camera/image").into(),
        Vertical::new([
            TimeSeriesView::new("p_ed (Fig. 3)").with_origin("plan/p_ed").into(),
            TimeSeriesView::new("Θ_d (Fig. 4)").with_origin("plan/theta_d").into(),
        ])
        .into(),
    ]))
}

/// Opens a recording with the run blueprint (or the plan blueprint).
pub fn open(sink: &Sink, for_plan: bool) -> anyhow::Result<RecordingStream> {
    let bp = if for_plan { blueprint_plan() } else { blueprint_run() };
    let b = rerun::RecordingStreamBuilder::new("vservo").with_blueprint(bp);
    Ok(match sink {
        Sink::Save(p) => b.save(p)?,
        Sink::Connect(url) => b.connect_grpc_opts(url.clone())?,
        Sink::Spawn => b.spawn()?,
    })
}

/// Static setup: camera pinhole and series styles.
pub fn log_camera(rec: &RecordingStream, cam: &Intrinsics) -> anyhow::Result<()> {
    rec.log_static("world/camera", &rerun::ViewCoordinates::RDF())?;
    rec.log_static(
        "world/camera/image",
        &rerun::Pinhole::from_focal_length_and_resolution([cam.fu_px as f32, cam.fv_px as f32], [cam.width_px as f32, cam.height_px as f32])
            .with_principal_point([cam.u0_px as f32 + 0.5, cam.v0_px as f32 + 0.5]),
    )?;
    Ok(())
}

pub fn style(rec: &RecordingStream, path: &str, name: &str, color: [u8; 3]) -> anyhow::Result<()> {
    rec.log_static(path, &rerun::SeriesLines::new().with_names([name]).with_colors([color]))?;
    Ok(())
}

pub fn set_time(rec: &RecordingStream, frame: u64, t: f64) {
    rec.set_time_sequence("frame", frame as i64);
    rec.set_duration_secs("time", t);
}

pub fn scalar(rec: &RecordingStream, path: &str, v: f64) -> anyhow::Result<()> {
    rec.log(path, &rerun::Scalars::single(v))?;
    Ok(())
}

/// Image pixels (vservo: centre at integers) → Rerun 2D (centre at +0.5).
fn pts(p: &[Point2<f64>]) -> Vec<[f32; 2]> {
    p.iter().map(|q| [q.x as f32 + 0.5, q.y as f32 + 0.5]).collect()
}

pub fn image(rec: &RecordingStream, img: &GrayImage) -> anyhow::Result<()> {
    rec.log("world/camera/image", &rerun::Image::from_l8(img.pixels.clone(), [img.width, img.height]))?;
    Ok(())
}

pub fn corners(rec: &RecordingStream, path: &str, p: &[Point2<f64>], color: [u8; 3]) -> anyhow::Result<()> {
    let labels: Vec<String> = (1..=p.len()).map(|i| format!("{i}")).collect();
    let mut strip = pts(p);
    if let Some(first) = strip.first().copied() {
        strip.push(first);
    }
    rec.log(path, &rerun::Points2D::new(pts(p)).with_colors([color]).with_radii([2.0f32]).with_labels(labels))?;
    rec.log(format!("{path}/outline"), &rerun::LineStrips2D::new([strip]).with_colors([color]))?;
    Ok(())
}

/// The reference corners p_i*, static.
pub fn reference(rec: &RecordingStream, p: &[Point2<f64>]) -> anyhow::Result<()> {
    rec.log_static("world/camera/image/reference", &rerun::Points2D::new(pts(p)).with_colors([BLUE]).with_radii([2.0f32]))?;
    Ok(())
}

/// Static setup of a `vsrun` recording: the camera, the reference corners, the series styles.
pub fn setup_run(rec: &RecordingStream, cam: &Intrinsics, reference_corners: &[Point2<f64>]) -> anyhow::Result<()> {
    log_camera(rec, cam)?;
    reference(rec, reference_corners)?;
    for (i, (p, n)) in [("u", "e_v u (px)"), ("v", "e_v v (px)"), ("log_alpha", "e_v −ln α")].iter().enumerate() {
        style(rec, &format!("signals/e_v/{p}"), n, AXES[i])?;
    }
    for (i, ax) in ["x", "y", "z"].iter().enumerate() {
        style(rec, &format!("signals/e_omega/{ax}"), &format!("e_ω {ax}"), AXES[i])?;
        style(rec, &format!("command/v/{ax}"), &format!("v {ax}"), AXES[i])?;
        style(rec, &format!("command/omega/{ax}"), &format!("ω {ax}"), AXES[i])?;
        style(rec, &format!("estimate/s1/{ax}"), &format!("ŝ_1 {ax}"), AXES[i])?;
    }
    style(rec, "estimate/z1_star", "ẑ_1*", ORANGE)
}

/// One `vsrun` frame: the image, current and desired corners, and (when tracking) every
/// signal, command and estimate.
pub fn log_frame(rec: &RecordingStream, img: &GrayImage, r: &FrameRecord) -> anyhow::Result<()> {
    set_time(rec, r.frame, r.time_secs);
    image(rec, img)?;
    if let Some(c) = &r.corners {
        corners(rec, "world/camera/image/corners", c, GREEN)?;
    }
    corners(rec, "world/camera/image/desired", &r.desired_corners, ORANGE)?;
    if let (Some(ev), Some(ew)) = (r.e_v, r.e_omega) {
        for (i, p) in ["u", "v", "log_alpha"].iter().enumerate() {
            scalar(rec, &format!("signals/e_v/{p}"), ev[i])?;
        }
        for (i, ax) in ["x", "y", "z"].iter().enumerate() {
            scalar(rec, &format!("signals/e_omega/{ax}"), ew[i])?;
            scalar(rec, &format!("command/v/{ax}"), r.v[i])?;
            scalar(rec, &format!("command/omega/{ax}"), r.omega[i])?;
            scalar(rec, &format!("estimate/s1/{ax}"), r.s1_hat[i])?;
        }
        scalar(rec, "estimate/z1_star", r.z1_star_hat)?;
    }
    Ok(())
}

/// Records a plan: each desired image with its corners, the samples and the fitted curves.
pub fn log_plan(plan: &Plan, dir: &Path, rrd: &Path) -> anyhow::Result<()> {
    let rec = open(&Sink::Save(rrd.to_path_buf()), true)?;
    log_camera(&rec, &plan.camera)?;
    for (i, n) in ["u_d1", "v_d1", "−ln α_d1"].iter().enumerate() {
        style(&rec, &format!("plan/p_ed/{}/spline", ["u", "v", "log_alpha"][i]), &format!("{n} spline"), AXES[i])?;
        rec.log_static(format!("plan/p_ed/{}/sample", ["u", "v", "log_alpha"][i]), &rerun::SeriesPoints::new().with_names([format!("{n} sample")]).with_colors([AXES[i]]))?;
    }
    for i in 0..3 {
        let a = ["x", "y", "z"][i];
        style(&rec, &format!("plan/theta_d/{a}/spline"), &format!("Θ_d{a} spline"), AXES[i])?;
        rec.log_static(format!("plan/theta_d/{a}/sample"), &rerun::SeriesPoints::new().with_names([format!("Θ_d{a} sample")]).with_colors([AXES[i]]))?;
    }
    reference(&rec, &plan.reference.corners)?;
    for (k, s) in plan.samples.iter().enumerate() {
        set_time(&rec, k as u64, s.time_secs);
        if let Ok(img) = crate::source::read_gray(&dir.join(&s.image)) {
            image(&rec, &img)?;
        }
        corners(&rec, "world/camera/image/desired", &s.corners, ORANGE)?;
        for i in 0..3 {
            scalar(&rec, &format!("plan/p_ed/{}/sample", ["u", "v", "log_alpha"][i]), s.p_ed[i])?;
            scalar(&rec, &format!("plan/theta_d/{}/sample", ["x", "y", "z"][i]), s.theta_d[i])?;
        }
        // The spline, evaluated between samples too.
        let next = plan.samples.get(k + 1).map(|n| n.time_secs).unwrap_or(s.time_secs);
        for j in 0..4 {
            let t = s.time_secs + (next - s.time_secs) * j as f64 / 4.0;
            rec.set_duration_secs("time", t);
            let d = plan.trajectory.at(t);
            for i in 0..3 {
                scalar(&rec, &format!("plan/p_ed/{}/spline", ["u", "v", "log_alpha"][i]), d.p_ed[i])?;
                scalar(&rec, &format!("plan/theta_d/{}/spline", ["x", "y", "z"][i]), d.theta_d[i])?;
            }
            if next == s.time_secs {
                break;
            }
        }
    }
    rec.flush_blocking()?;
    Ok(())
}
