//! Real cameras: the calibration files users have (OpenCV FileStorage YAML/XML/JSON written
//! by OpenCV itself, ROS camera_info, vservo JSON) read to the same camera; errors name the
//! key; the lens model agrees with OpenCV's projectPoints; the runner measures on
//! undistorted corners.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use nalgebra::Point2;
use opencv::core::{Mat, Point3d, Vector};
use opencv::prelude::*;

use vservo::core::camera::Intrinsics;
use vservo::core::distortion::Distortion;
use vservo::io::camera_file::{self, CameraFormat};

fn camera() -> Intrinsics {
    let mut c = Intrinsics::paper();
    c.skew_angle_rad = 1.55;
    c.distortion = Distortion::from_coefficients(&[-0.3, 0.12, 0.0012, -0.0007, -0.02]).unwrap();
    c
}

fn close(a: &Intrinsics, b: &Intrinsics) {
    let d = |x: f64, y: f64| assert!((x - y).abs() < 1e-9 * (1.0 + x.abs()), "{a:?} vs {b:?}");
    d(a.fu_px, b.fu_px);
    d(a.fv_px, b.fv_px);
    d(a.u0_px, b.u0_px);
    d(a.v0_px, b.v0_px);
    d(a.skew_angle_rad, b.skew_angle_rad);
    assert_eq!((a.width_px, a.height_px), (b.width_px, b.height_px));
    for (x, y) in a.distortion.coefficients().iter().zip(b.distortion.coefficients()) {
        d(*x, y);
    }
}

#[test]
fn files_written_by_opencv_read_back_to_the_same_camera() {
    let dir = common::out_dir().join("camera-files");
    std::fs::create_dir_all(&dir).unwrap();
    let cam = camera();
    for ext in ["yml", "xml", "json"] {
        let p = dir.join(format!("camera.{ext}"));
        camera_file::write_opencv(&p, &cam, &[("rms_reprojection_error_px", 0.12)]).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains("camera_matrix") && text.contains("distortion_coefficients"), "{text}");
        let (back, format) = camera_file::read(&p).unwrap_or_else(|e| panic!("{ext}: {e}"));
        assert_eq!(format, CameraFormat::OpenCv, "{ext}");
        close(&cam, &back);
    }
    // vservo's own JSON carries the coefficients too.
    let json = serde_json::to_string(&cam).unwrap();
    assert!(json.contains("\"distortion_coefficients\":[-0.3,0.12,0.0012,-0.0007,-0.02]"), "{json}");
    let (back, format) = camera_file::parse(&json).unwrap();
    assert_eq!(format, CameraFormat::VservoJson);
    close(&cam, &back);
}

const ROS: &str = "image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [612.5, 0, 321.25, 0, 610.75, 238.5, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.21, 0.05, 0.001, -0.002, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [612.5, 0, 321.25, 0, 0, 610.75, 238.5, 0, 0, 0, 1, 0]
";

#[test]
fn a_ros_camera_info_file_is_read() {
    let (c, format) = camera_file::parse(ROS).unwrap();
    assert_eq!(format, CameraFormat::RosCameraInfo);
    assert_eq!((c.fu_px, c.fv_px, c.u0_px, c.v0_px, c.width_px, c.height_px), (612.5, 610.75, 321.25, 238.5, 640, 480));
    assert!((c.skew_angle_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert_eq!(c.distortion.coefficients(), vec![-0.21, 0.05, 0.001, -0.002]);
    let rational = ROS.replace("plumb_bob", "rational_polynomial").replace(
        "cols: 5\n  data: [-0.21, 0.05, 0.001, -0.002, 0]",
        "cols: 8\n  data: [-0.21, 0.05, 0.001, -0.002, 0.01, 0.1, 0.02, 0.003]",
    );
    assert_eq!(camera_file::parse(&rational).unwrap().0.distortion.coefficients().len(), 8);
}

#[test]
fn a_bad_camera_file_is_one_line_naming_the_key() {
    let cases = [
        (ROS.replace("camera_matrix:", "camera_matrixx:"), "\"camera_matrix\""),
        (
            ROS.replace(
                "data: [612.5, 0, 321.25, 0, 610.75, 238.5, 0, 0, 1]",
                "data: [0, 0, 321.25, 0, 0, 238.5, 0, 0, 1]",
            ),
            "singular",
        ),
        (ROS.replace("image_width: 640\n", ""), "\"image_width\""),
        (ROS.replace("plumb_bob", "equidistant"), "\"distortion_model\""),
        (
            ROS.replace("cols: 5\n  data: [-0.21, 0.05, 0.001, -0.002, 0]", "cols: 3\n  data: [-0.21, 0.05, 0.001]"),
            "\"distortion_coefficients\"",
        ),
        ("not a camera at all: [".to_string(), "camera"),
    ];
    for (text, key) in cases {
        let e = camera_file::parse(&text).expect_err(key).to_string();
        assert!(e.contains(key) && !e.contains('\n'), "{key}: {e}");
    }
    let e = camera_file::read(std::path::Path::new("/no/such/camera.yml")).unwrap_err();
    assert!(matches!(e, camera_file::CameraFileError::Unreadable { .. }), "{e:?}");
    let e = e.to_string();
    assert!(e.contains("/no/such/camera.yml"), "{e}");
}

#[test]
fn the_lens_model_agrees_with_opencv_project_points() {
    // (OpenCV's projectPoints ignores K's skew term; calibrations have none.)
    let mut cam = camera();
    cam.skew_angle_rad = std::f64::consts::FRAC_PI_2;
    let a = cam.matrix();
    let rows: Vec<Vec<f64>> = (0..3).map(|r| (0..3).map(|c| a[(r, c)]).collect()).collect();
    let k = Mat::from_slice_2d(&rows).unwrap();
    let d = Mat::from_slice(&cam.distortion.coefficients()).unwrap().try_clone().unwrap();
    let mut object = Vector::<Point3d>::new();
    for i in -8..=8 {
        for j in -8..=8 {
            object.push(Point3d::new(i as f64 * 0.03, j as f64 * 0.03, 1.0));
        }
    }
    let zero = Mat::from_slice(&[0.0f64, 0.0, 0.0]).unwrap().try_clone().unwrap();
    let mut image = Vector::<opencv::core::Point2d>::new();
    opencv::calib3d::project_points_def(&object, &zero, &zero, &k, &d, &mut image).unwrap();
    let mut worst = 0.0f64;
    for (o, p) in object.iter().zip(image.iter()) {
        let ideal = cam.pixel_from_normalized(&nalgebra::Vector2::new(o.x, o.y));
        let seen = cam.seen_from_ideal(&ideal);
        worst = worst.max((seen - Point2::new(p.x, p.y)).norm());
        let back = cam.ideal_from_seen(&Point2::new(p.x, p.y)).unwrap();
        assert!((back - ideal).norm() < 1e-7, "undistorted {back} vs {ideal}");
    }
    assert!(worst < 1e-9, "distorted pixels differ from OpenCV's by {worst} px");
}

#[test]
fn the_runner_measures_on_undistorted_corners() {
    use vservo::vision::tag::{Detection, TagCorners};
    let dir = common::out_dir().join("lens-plan");
    std::fs::create_dir_all(&dir).unwrap();
    let mut plan = vservo::io::plan::Plan::load(&common::fit_plan()).unwrap();
    // A strong lens for this narrow camera (a wide-angle lens's bending at the image's edge).
    plan.camera.distortion = Distortion::from_coefficients(&[-3.0, 5.0, 0.001, -0.001]).unwrap();
    let settings = vservo::run::settings::RunSettings::default();
    let mut pinhole = plan.clone();
    pinhole.camera.distortion = Distortion::default();
    let mut lens = vservo::run::step::Runner::new(plan.clone(), settings.clone());
    let mut ideal_runner = vservo::run::step::Runner::new(pinhole, settings);
    // Ideal corners off the desired ones; the lens images them elsewhere.
    let t = 7.0;
    let ideal: Vec<Point2<f64>> = plan.desired_corners(t).iter().map(|p| Point2::new(p.x + 9.0, p.y - 4.0)).collect();
    let seen: Vec<Point2<f64>> = ideal.iter().map(|p| plan.camera.seen_from_ideal(p)).collect();
    assert!((seen[0] - ideal[0]).norm() > 1.0, "the lens moves the corner");
    let det = |q: &[Point2<f64>]| {
        Detection::Found(TagCorners {
            id: plan.tag.id,
            hamming: 0,
            decision_margin: 80.0,
            corners: [q[0], q[1], q[2], q[3]],
            refined: true,
            quality: None,
        })
    };
    let (rec, _) = lens.step(0, t, &det(&seen));
    let (want, _) = ideal_runner.step(0, t, &det(&ideal));
    assert_eq!(rec.status, vservo::run::record::Status::Tracking);
    assert!(
        (rec.e_v.unwrap() - want.e_v.unwrap()).norm() < 1e-6
            && (rec.e_omega.unwrap() - want.e_omega.unwrap()).norm() < 1e-8,
        "{:?} {:?} vs {:?} {:?}",
        rec.e_v,
        rec.e_omega,
        want.e_v,
        want.e_omega
    );
    assert!((rec.v - want.v).norm() < 1e-6 * (1.0 + want.v.norm()));
    let used = rec.corners_ideal.as_ref().expect("corners_ideal for a lens with distortion");
    assert!((used[0] - ideal[0]).norm() < 1e-6);
    assert_eq!(rec.corners.as_ref().unwrap()[0], seen[0], "corners stay as seen");
    assert!(want.corners_ideal.is_none());
}

#[test]
fn vsplan_takes_an_opencv_yaml_camera_beside_the_images() {
    let dir = common::out_dir().join("yaml-camera");
    let desired = common::short_desired(&dir, 12, false);
    let cam = camera_file::read(&common::dataset().join("camera.json")).unwrap().0;
    camera_file::write_opencv(&dir.join("camera.yml"), &cam, &[]).unwrap();
    let plan = dir.join("plan.json");
    common::Bin::vsplan().arg("fit").arg(&desired).arg("-o").arg(&plan).ok();
    let p = vservo::io::plan::Plan::load(&plan).unwrap();
    close(&cam, &p.camera);
    assert_eq!(p.samples.len(), 12);
    // A camera file that does not fit the images is one line naming it.
    let mut wrong = cam;
    wrong.width_px = 640;
    camera_file::write_opencv(&dir.join("camera.yml"), &wrong, &[]).unwrap();
    let e = common::Bin::vsplan().arg("fit").arg(&desired).arg("-o").arg(&plan).exits(2).stderr;
    assert!(e.trim().lines().count() == 1 && e.contains("640"), "{e}");
}

/// Corner RMS (px, ideal pixels) of render → detect → undistort against the true
/// projections, along the paper's desired trajectory, for a camera with `lens`; and the
/// RMS when the lens is ignored (the detected corners taken as ideal).
fn corner_rms(lens: Distortion, scale: f64) -> (f64, f64) {
    use vservo::core::target::TagFamily;
    use vservo::sim::render::{RenderSettings, Renderer};
    use vservo::vision::bitmap::tag_bitmap;
    use vservo::vision::detect::{DetectorConfig, TagDetector};
    use vservo::vision::tag::Detection;
    let mut sc = vservo::sim::Scenario::paper().scaled_camera(scale);
    sc.camera.distortion = lens;
    let mut renderer =
        Renderer::new(sc.camera, tag_bitmap(TagFamily::Tag36h11, 0).unwrap(), 0.2, RenderSettings::default());
    let mut det = TagDetector::new(DetectorConfig { camera: Some(sc.camera), ..Default::default() }).unwrap();
    let (mut sum, mut ignored, mut n) = (0.0, 0.0, 0);
    for k in 0..40 {
        let pose = sc.desired_pose(k as f64 * 0.5);
        let truth = sc.project(&pose).unwrap();
        let img = renderer.render(&pose);
        let Detection::Found(t) = det.detect(&img).unwrap() else { panic!("tag not found at pose {k}") };
        for (seen, want) in t.corners.iter().zip(&truth) {
            let ideal = sc.camera.ideal_from_seen(seen).unwrap();
            sum += (ideal - want).norm_squared();
            ignored += (seen - want).norm_squared();
            n += 2;
        }
    }
    ((sum / n as f64).sqrt(), (ignored / n as f64).sqrt())
}

#[test]
fn corners_through_a_lens_are_undistorted_to_the_true_ideal_pixels() {
    // The study's lens (k1 = −0.3, k2 = 0.12) on the paper's camera. (A wide-angle lens,
    // k1 = −3, k2 = 5 on the ×4 camera, measured once — 50 s of rendering: 0.0014 px
    // undistorted, 18.6 px ignored, 0.0022 px without a lens; 0.57 px when the edges were
    // still fitted as straight lines in the image.)
    for (name, lens, scale) in [("paper camera, k1 −0.3 k2 0.12", [-0.3, 0.12, 0.0, 0.0], 1.0)] {
        let (without, _) = corner_rms(Distortion::default(), scale);
        let (with, ignored) = corner_rms(Distortion::from_coefficients(&lens).unwrap(), scale);
        println!("{name}: corner RMS {with:.4} px through the lens, undistorted ({ignored:.3} px with the lens ignored); {without:.4} px without a lens");
        // Edges fitted as straight lines in ideal pixels: as accurate as with no lens (issue
        // 9's target: within 1.3×), a small fraction of what ignoring the lens costs.
        assert!(
            with < 1.3 * without && with < 0.05 * ignored,
            "{name}: {with} px through the lens ({ignored} ignored, {without} without)"
        );
        // docs/experiments.md: 0.0031 px through the lens, 0.0050 px with none, 0.48 px with the
        // lens ignored (seeded renders, the same every run: to the last digit, or 10 %).
        common::holds(&format!("{name}: through the lens, px"), with, "0.0031", 0.1);
        common::holds(&format!("{name}: no lens, px"), without, "0.0050", 0.1);
        common::holds(&format!("{name}: lens ignored, px"), ignored, "0.48", 0.1);
    }
}

/// The wide-angle lens of docs/experiments.md (k1 = −3, k2 = 5 on the ×4 camera): 50 s of
/// rendering, so not in the suite (`cargo test --release --test cameras -- --ignored`).
#[test]
#[ignore]
fn corners_through_a_wide_angle_lens() {
    let (without, _) = corner_rms(Distortion::default(), 4.0);
    let (with, ignored) = corner_rms(Distortion::from_coefficients(&[-3.0, 5.0, 0.0, 0.0]).unwrap(), 4.0);
    println!("wide angle: corner RMS {with:.4} px through the lens ({ignored:.3} px ignored); {without:.4} px without a lens");
    common::holds("wide angle: through the lens, px", with, "0.0014", 0.1);
    common::holds("wide angle: lens ignored, px", ignored, "18.6", 0.1);
    common::holds("wide angle: no lens, px", without, "0.0022", 0.1);
}

/// A 10 × 7-square chessboard (9 × 6 inner corners) of 3 cm squares as the renderer's
/// bitmap: 10 × 10 cells, the last three rows white.
fn chessboard() -> vservo::vision::image::TagBitmap {
    let cells = (0..10).flat_map(|r| (0..10).map(move |c| if r >= 7 || (r + c) % 2 == 1 { 255 } else { 0 })).collect();
    vservo::vision::image::TagBitmap { total_width: 10, width_at_border: 10, cells }
}

#[test]
fn vsplan_calibrate_recovers_a_known_camera_from_rendered_chessboards() {
    use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
    use vservo::sim::render::{Background, RenderSettings, Renderer};
    let truth = Intrinsics {
        fu_px: 600.0,
        fv_px: 605.0,
        u0_px: 322.0,
        v0_px: 236.5,
        skew_angle_rad: std::f64::consts::FRAC_PI_2,
        width_px: 640,
        height_px: 480,
        distortion: Distortion::from_coefficients(&[-0.25, 0.08, 0.001, -0.0005]).unwrap(),
    };
    let settings = RenderSettings {
        supersample: 4,
        background: Background::Plain(180),
        quiet_zone_cells: 1.0,
        ..Default::default()
    };
    let mut renderer = Renderer::new(truth, chessboard(), 0.3, settings);
    let dir = common::out_dir().join("calibration-views");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut rng = vservo::core::rng::Rng::new(7);
    let mut views = 0;
    while views < 20 {
        // Facing the camera (F's z towards it), tilted up to ~35°, turned; the inner corners'
        // centre (0, 0.045) on the plane) seen in the view's own cell of a 5 × 4 grid over
        // the image, so that the views cover it to its corners, as a calibration should.
        let r = Rotation3::from_euler_angles(
            std::f64::consts::PI + rng.range(-0.6, 0.6),
            rng.range(-0.6, 0.6),
            rng.range(-0.4, 0.4),
        );
        let cell = Point2::new((views % 5) as f64 + rng.range(0.0, 1.0), (views / 5) as f64 + rng.range(0.0, 1.0));
        let ray = truth.ray_from_pixel(&Point2::new(cell.x * 128.0, cell.y * 120.0));
        let t = ray * rng.range(0.45, 0.8) - r * Vector3::new(0.0, 0.045, 0.0);
        let pose = Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&r));
        // Every inner corner well inside the image (cell 0.03 m; the board's origin is its centre).
        let inside = (1..10).all(|c| {
            (1..7).all(|row| {
                let s = Vector3::new(-0.15 + 0.03 * c as f64, 0.15 - 0.03 * row as f64, 0.0);
                truth
                    .project(&(pose * nalgebra::Point3::from(s)).coords)
                    .map(|p| truth.seen_from_ideal(&p))
                    .is_some_and(|p| p.x > 15.0 && p.y > 15.0 && p.x < 625.0 && p.y < 465.0)
            })
        });
        if !inside {
            continue;
        }
        vservo::io::image::write_gray(&dir.join(format!("view_{views:02}.png")), &renderer.render(&pose)).unwrap();
        views += 1;
    }
    // One image without the board: reported and left out.
    vservo::io::image::write_gray(&dir.join("view_99.png"), &vservo::vision::image::GrayImage::new(640, 480, 180))
        .unwrap();
    let out = common::out_dir().join("calibrated.yml");
    let o =
        common::Bin::vsplan().arg("calibrate").arg(&dir).args(["--board", "chessboard:9x6:0.03", "-o"]).arg(&out).ok();
    let stdout = o.stdout;
    println!("{stdout}{}", o.stderr);
    assert!(
        stdout.contains("view_99.png")
            && stdout.contains("board not found (left out)")
            && stdout.contains("from 20 of 21 views"),
        "{stdout}"
    );
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("avg_reprojection_error"), "{text}");
    let (cam, _) = camera_file::read(&out).unwrap();
    let rel = |a: f64, b: f64| (a - b).abs() / b;
    println!(
        "fx {:.3} ({:.4} %), fy {:.3} ({:.4} %), cx {:.3}, cy {:.3}, distortion {:?}",
        cam.fu_px,
        100.0 * rel(cam.fu_px, truth.fu_px),
        cam.fv_px,
        100.0 * rel(cam.fv_px, truth.fv_px),
        cam.u0_px,
        cam.v0_px,
        cam.distortion.coefficients()
    );
    assert!(rel(cam.fu_px, truth.fu_px) < 0.003 && rel(cam.fv_px, truth.fv_px) < 0.003, "focal lengths");
    assert!((cam.u0_px - truth.u0_px).abs() < 1.0 && (cam.v0_px - truth.v0_px).abs() < 1.0, "principal point");
    // docs/experiments.md: fx +0.026 %, fy +0.004 % (the targets above: 0.3 %, 1 px), the
    // principal point within 0.25 px, RMS reprojection 0.063 px. Seeded views and OpenCV's
    // calibration, the same every run: held to the figures' last digit (or 10 %).
    common::holds("calibration: fx error %", 100.0 * (cam.fu_px / truth.fu_px - 1.0), "0.026", 0.1);
    common::holds("calibration: fy error %", 100.0 * (cam.fv_px / truth.fv_px - 1.0), "0.004", 0.1);
    let pp = (cam.u0_px - truth.u0_px).abs().max((cam.v0_px - truth.v0_px).abs());
    common::holds("calibration: principal point, largest error px", pp, "0.25", 0.1);
    let reprojection: f64 = stdout
        .split("RMS reprojection ")
        .nth(1)
        .and_then(|r| r.split(" px").next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("no RMS reprojection in {stdout}"));
    common::holds("calibration: RMS reprojection px", reprojection, "0.063", 0.1);
    // Over the image: the undistortion (where each seen pixel is moved to, ideal − seen)
    // against the true lens's, and the ray through each pixel (which adds the principal
    // point's and focal lengths' errors), in pixels of the true focal length.
    let (mut worst_map, mut worst_ray) = (0.0f64, 0.0f64);
    for i in 0..=16 {
        for j in 0..=12 {
            let p = Point2::new(i as f64 * 639.0 / 16.0, j as f64 * 479.0 / 12.0);
            if let (Some(a), Some(b)) = (cam.ideal_from_seen(&p), truth.ideal_from_seen(&p)) {
                worst_map = worst_map.max(((a - p) - (b - p)).norm());
                worst_ray = worst_ray
                    .max((cam.normalized_from_pixel(&a) - truth.normalized_from_pixel(&b)).norm() * truth.fu_px);
            }
        }
    }
    println!("undistortion: worst difference {worst_map:.4} px over the image; the ray through a pixel: worst {worst_ray:.4} px");
    // The undistortion within 0.3 px anywhere in the image (the target).
    assert!(worst_map < 0.3, "undistortion differs by {worst_map} px");
    assert!(worst_ray < 1.0, "rays differ by {worst_ray} px");
    // docs/experiments.md: 0.17 px and 0.41 px (before the corners' saddle-point refinement
    // 3.1 px of ray error from focal lengths 0.2 % long; with views that left the image's
    // corners uncovered, 0.68 px of undistortion there).
    common::holds("calibration: undistortion, worst px", worst_map, "0.17", 0.1);
    common::holds("calibration: the ray through a pixel, worst px", worst_ray, "0.41", 0.1);
}

/// Θ_d, R̄, e_v through a lens (the lens figures): a dataset rendered with no lens and one
/// through the paper camera with k1 = −0.3, k2 = 0.12, each fitted and run (vsplan fit on
/// the desired images, vsrun on the H.264 current clip), measured against ground truth by
/// scripts/lens_figures.py. At 5 fps here; scripts/lens.sh gives the 30 fps figures.
#[test]
fn theta_d_rotation_bar_and_e_v_through_a_lens_are_as_good_as_without() {
    use std::process::Command;
    let dir = common::out_dir().join("lens-figures");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    use common::Bin;
    for (name, lens) in [("nolens", None), ("lens", Some("--distortion=-0.3,0.12,0,0"))] {
        Bin::vsplan().arg("dataset").arg(dir.join(name)).args(["--fps", "5", "--duration", "20"]).args(lens).ok();
    }
    let figures = |name: &str, ds: &str, extra: &[&std::ffi::OsStr]| -> serde_json::Value {
        let (plan, run) = (dir.join(format!("{name}.plan.json")), dir.join(format!("{name}.jsonl")));
        Bin::vsplan().arg("fit").arg(dir.join(ds).join("desired")).arg("-o").arg(&plan).args(extra).ok();
        Bin::vsrun().plan(&plan).arg("--video").arg(dir.join(ds).join("current.mp4")).jsonl(&run).ok();
        let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/lens_figures.py");
        let o = Command::new("python3").arg(script).arg(dir.join(ds)).arg(&plan).arg(&run).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let f: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        println!("{name}: {f}");
        assert_eq!(f["samples"], 101);
        assert!(f["frames"].as_u64().unwrap() >= 98, "{f}");
        f
    };
    let pinhole = dir.join("nolens/camera.json");
    let (none, given, ignored) = (
        figures("nolens", "nolens", &[]),
        figures("lens", "lens", &[]),
        figures("ignored", "lens", &["--camera".as_ref(), pinhole.as_os_str()]),
    );
    let median = |f: &serde_json::Value, k: &str| f[k][0].as_f64().unwrap();
    // With the lens handled, each figure within 1.3× of the lens-free one (plus a
    // hair for 101 samples' scatter); ignoring the lens costs several times that in Θ_d.
    for (k, floor) in [("theta_d_deg", 0.01), ("rotation_bar_deg", 0.05), ("e_v_px", 0.003)] {
        assert!(
            median(&given, k) <= 1.3 * median(&none, k) + floor,
            "{k}: {} through the lens vs {} without",
            median(&given, k),
            median(&none, k)
        );
    }
    assert!(
        median(&ignored, "theta_d_deg") > 3.0 * median(&given, "theta_d_deg"),
        "the lens matters: {ignored} vs {given}"
    );

    // The closed loop through the lens (the renderer draws the plant's pose through it, the
    // detector undistorts): tracks as well as without one. True RMS over 10–20 s.
    let window = |name: &str| -> (f64, f64) {
        let jsonl = dir.join(format!("{name}.synthetic.jsonl"));
        Bin::vsrun().plan(dir.join(format!("{name}.plan.json"))).arg("--synthetic").jsonl(&jsonl).ok();
        let (mut ev, mut ew, mut n) = (0.0, 0.0, 0.0);
        let recs = common::records(&jsonl);
        assert_eq!(recs.len(), 601, "{name}: 20 s at 30 frames/s");
        for r in recs {
            assert_eq!(r["status"], "tracking", "{name}: frame {} lost", r["frame"]);
            if r["time_secs"].as_f64().unwrap() >= 10.0 {
                let (v, w) = (&r["truth"]["e_v"], &r["truth"]["e_omega"]);
                let f = |x: &serde_json::Value, i: usize| x[i].as_f64().unwrap();
                ev += f(v, 0).powi(2) + f(v, 1).powi(2);
                ew += f(w, 0).powi(2) + f(w, 1).powi(2) + f(w, 2).powi(2);
                n += 1.0;
            }
        }
        ((ev / n).sqrt(), (ew / n).sqrt().to_degrees())
    };
    let ((pv, pw), (lv, lw)) = (window("nolens"), window("lens"));
    println!("closed loop, true RMS over 10–20 s: no lens {pv:.3} px, {pw:.3}°; through the lens {lv:.3} px, {lw:.3}°");
    assert!(lv <= 1.3 * pv + 0.05 && lw <= 1.3 * pw + 0.02, "through the lens {lv} px {lw}° vs {pv} px {pw}°");
    // docs/experiments.md: 0.013 px / 0.068° through the lens, 0.010 px / 0.064° without (the
    // same every run: to the last digit, or 10 %).
    common::holds("closed loop through the lens: e_v px", lv, "0.013", 0.1);
    common::holds("closed loop through the lens: e_ω °", lw, "0.068", 0.1);
    common::holds("closed loop without a lens: e_v px", pv, "0.010", 0.1);
    common::holds("closed loop without a lens: e_ω °", pw, "0.064", 0.1);
}
