//! A plan's recording (`vsplan fit --save`): the desired images, corners and poses, p_ed and
//! Θ_d with their splines.

use super::VizError;
use std::path::Path;

use super::sink::{open_plan, Sink};
use super::style::{corner_shapes, corners_style, reference_pose, target_outline};
use super::style::{log_camera, reference, scalar, set_time, style, target_pose, AXES, BLUE, ORANGE};
use crate::io::plan::Plan;
use crate::run::desired::DesiredFrames;

/// Records a plan: each desired image with its corners, the samples and the fitted curves.
pub fn log_plan(plan: &Plan, frames: &DesiredFrames, rrd: &Path) -> Result<Vec<String>, VizError> {
    let rec = open_plan(&Sink::Save(rrd.to_path_buf()), plan)?;
    log_camera(&rec, &plan.camera)?;
    for (i, n) in ["u_d1", "v_d1", "−ln α_d1"].iter().enumerate() {
        style(&rec, &format!("plan/p_ed/{}/spline", ["u", "v", "log_alpha"][i]), &format!("{n} spline"), AXES[i])?;
        rec.log_static(
            format!("plan/p_ed/{}/sample", ["u", "v", "log_alpha"][i]),
            &rerun::SeriesPoints::new().with_names([format!("{n} sample")]).with_colors([AXES[i]]),
        )?;
    }
    for i in 0..3 {
        let a = ["x", "y", "z"][i];
        style(&rec, &format!("plan/theta_d/{a}/spline"), &format!("Θ_d{a} spline"), AXES[i])?;
        rec.log_static(
            format!("plan/theta_d/{a}/sample"),
            &rerun::SeriesPoints::new().with_names([format!("Θ_d{a} sample")]).with_colors([AXES[i]]),
        )?;
    }
    reference(&rec, &plan.reference.corners)?;
    for (p, c) in [("world/target/desired", ORANGE), ("world/target/reference", BLUE)] {
        target_outline(&rec, p, plan.tag.size_m, c)?;
    }
    reference_pose(&rec, plan)?;
    // Desired images that could not be read again for the recording (the caller says so).
    let mut unread = Vec::new();
    // A bag's frames are read again in order, each matched to its sample by its label.
    let mut bag = match frames {
        DesiredFrames::Folder { .. } => None,
        #[cfg(feature = "ros2")]
        DesiredFrames::Bag { .. } => match frames.open() {
            Ok(src) => Some(src),
            Err(e) => {
                unread.push(e.to_string());
                None
            }
        },
    };
    corners_style(&rec, "world/camera/image/desired", ORANGE)?;
    for (k, s) in plan.samples.iter().enumerate() {
        set_time(&rec, k as u64, s.time_secs);
        match (frames, &mut bag) {
            // The file's own bytes (PNG, JPEG, …): no decoding, no re-encoding.
            (DesiredFrames::Folder { dir, .. }, _) => match std::fs::read(dir.join(&s.image)) {
                Ok(bytes) => rec.log("world/camera/image", &rerun::EncodedImage::from_file_contents(bytes))?,
                Err(e) => unread.push(format!("{}: {e}", dir.join(&s.image).display())),
            },
            (_, Some(src)) => loop {
                match src.next_frame() {
                    Ok(Some(f)) if f.label == s.image => {
                        rec.log(
                            "world/camera/image",
                            &rerun::Image::from_l8(f.image.pixels, [f.image.width, f.image.height]),
                        )?;
                        break;
                    }
                    Ok(Some(f)) => src.recycle(f.image),
                    Err(e) if e.is_bad_frame() => {}
                    Ok(None) | Err(_) => {
                        unread.push(format!("{} in {}", s.image, frames.path().display()));
                        break;
                    }
                }
            },
            _ => unread.push(format!("{} in {}", s.image, frames.path().display())),
        }
        corner_shapes(&rec, "world/camera/image/desired", &s.corners)?;
        // The desired pose reconstructed from the image (where the reference pose is known).
        if let (Some(c), Some(&alpha1)) = (s.candidates.get(s.choice.index), s.alphas.first()) {
            if let Some(p) = plan.reconstruct_pose(&s.corners[0], alpha1, &c.rotation) {
                target_pose(&rec, "world/target/desired", &p.x_f, &p.rotation_vector)?;
            }
        }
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
    Ok(unread)
}
