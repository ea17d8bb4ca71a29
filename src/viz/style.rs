//! How the entities look (colours, series styles) and the shapes drawn for them: corners,
//! outlines, poses, the camera.

use super::VizError;
use nalgebra::{Point2, UnitQuaternion, Vector3};
use rerun::RecordingStream;

use crate::core::camera::Intrinsics;
use crate::io::plan::Plan;

pub const GREEN: [u8; 3] = [40, 200, 80];
pub const ORANGE: [u8; 3] = [250, 150, 30];
pub const BLUE: [u8; 3] = [60, 130, 250];
pub const GRAY: [u8; 3] = [200, 200, 200];
/// The tracker's search window.
pub const WINDOW: [u8; 3] = [230, 210, 60];
pub const AXES: [[u8; 3]; 3] = [[230, 60, 60], [60, 180, 60], [60, 110, 230]];

/// Static setup: camera pinhole and series styles.
pub fn log_camera(rec: &RecordingStream, cam: &Intrinsics) -> Result<(), VizError> {
    rec.log_static("world/camera", &rerun::ViewCoordinates::RDF())?;
    rec.log_static(
        "world/camera/image",
        &rerun::Pinhole::from_focal_length_and_resolution(
            [cam.fu_px as f32, cam.fv_px as f32],
            [cam.width_px as f32, cam.height_px as f32],
        )
        .with_principal_point([cam.u0_px as f32 + 0.5, cam.v0_px as f32 + 0.5])
        .with_image_plane_distance(1.0),
    )?;
    Ok(())
}

pub fn style(rec: &RecordingStream, path: &str, name: &str, color: [u8; 3]) -> Result<(), VizError> {
    rec.log_static(path, &rerun::SeriesLines::new().with_names([name]).with_colors([color]))?;
    Ok(())
}

/// A true curve beside its measured one: the same hue, lighter and thinner.
pub(super) fn style_truth(rec: &RecordingStream, path: &str, name: &str, color: [u8; 3]) -> Result<(), VizError> {
    let light = color.map(|c| (c as u16 + (255 - c as u16) * 11 / 20) as u8);
    rec.log_static(path, &rerun::SeriesLines::new().with_names([name]).with_colors([light]).with_widths([0.75f32]))?;
    Ok(())
}

pub fn set_time(rec: &RecordingStream, frame: u64, t: f64) {
    rec.set_time_sequence("frame", frame as i64);
    rec.set_duration_secs("time", t);
}

pub fn scalar(rec: &RecordingStream, path: &str, v: f64) -> Result<(), VizError> {
    rec.log(path, &rerun::Scalars::single(v))?;
    Ok(())
}

/// Image pixels (vservo: centre at integers) → Rerun 2D (centre at +0.5).
pub(super) fn px(q: &Point2<f64>) -> [f32; 2] {
    [q.x as f32 + 0.5, q.y as f32 + 0.5]
}

pub(super) fn pts(p: &[Point2<f64>]) -> Vec<[f32; 2]> {
    p.iter().map(px).collect()
}

pub fn corners(rec: &RecordingStream, path: &str, p: &[Point2<f64>], color: [u8; 3]) -> Result<(), VizError> {
    corners_style(rec, path, color)?;
    corner_shapes(rec, path, p)
}

/// The colour and size of the corners at `path` (and of their outline), static: logged once,
/// they need no column in every frame.
pub(super) fn corners_style(rec: &RecordingStream, path: &str, color: [u8; 3]) -> Result<(), VizError> {
    rec.log_static(path, &rerun::Points2D::update_fields().with_colors([color]).with_radii([2.0f32]))?;
    rec.log_static(format!("{path}/outline"), &rerun::LineStrips2D::update_fields().with_colors([color]))?;
    Ok(())
}

/// Corners numbered 1–4 and their outline, styled by [`corners_style`].
pub(super) fn corner_shapes(rec: &RecordingStream, path: &str, p: &[Point2<f64>]) -> Result<(), VizError> {
    let labels: Vec<String> = (1..=p.len()).map(|i| format!("{i}")).collect();
    let mut strip = pts(p);
    if let Some(first) = strip.first().copied() {
        strip.push(first);
    }
    rec.log(path, &rerun::Points2D::new(pts(p)).with_labels(labels))?;
    rec.log(format!("{path}/outline"), &rerun::LineStrips2D::new([strip]))?;
    Ok(())
}

/// The reference corners p_i*, static.
pub fn reference(rec: &RecordingStream, p: &[Point2<f64>]) -> Result<(), VizError> {
    rec.log_static(
        "world/camera/image/reference",
        &rerun::Points2D::new(pts(p)).with_colors([BLUE]).with_radii([2.0f32]),
    )?;
    Ok(())
}

/// A pose of F in the camera (= world) frame, with the tag's outline drawn in F.
pub fn target_pose(
    rec: &RecordingStream,
    path: &str,
    x_f: &Vector3<f64>,
    rotation_vector: &Vector3<f64>,
) -> Result<(), VizError> {
    rec.log(path, &transform(x_f, rotation_vector))?;
    Ok(())
}

pub(super) fn transform(x_f: &Vector3<f64>, rotation_vector: &Vector3<f64>) -> rerun::Transform3D {
    let c = UnitQuaternion::from_scaled_axis(*rotation_vector).coords;
    rerun::Transform3D::from_translation_rotation(
        [x_f.x as f32, x_f.y as f32, x_f.z as f32],
        rerun::Quaternion::from_xyzw([c.x as f32, c.y as f32, c.z as f32, c.w as f32]),
    )
}

/// The reference pose (x_f*, R*), static, when the plan knows it.
pub(super) fn reference_pose(rec: &RecordingStream, plan: &Plan) -> Result<(), VizError> {
    if let Some(x) = plan.reference.x_f_star {
        rec.log_static("world/target/reference", &transform(&x, &plan.reference.r_star.scaled_axis()))?;
    }
    Ok(())
}

pub(super) fn target_outline(rec: &RecordingStream, path: &str, size_m: f64, color: [u8; 3]) -> Result<(), VizError> {
    let h = (size_m / 2.0) as f32;
    let square = vec![[h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0], [-h, -h, 0.0], [h, -h, 0.0]];
    let normal = vec![[0.0, 0.0, 0.0], [0.0, 0.0, h]];
    rec.log_static(format!("{path}/outline"), &rerun::LineStrips3D::new([square, normal]).with_colors([color]))?;
    Ok(())
}
