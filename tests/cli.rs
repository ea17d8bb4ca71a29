//! The two binaries end to end on the bundled dataset: `vsplan fit` makes a plan whose
//! smoothing splines follow its samples and the ground truth; `vsrun` on the bundled H.264 video writes one JSON
//! line per frame without NaN and an .rrd that the real `rerun` CLI verifies and prints
//! with one row per frame; bad input exits 2 with a one-line reason (signals, viewers
//! and bad frames: `reliability.rs`).
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use common::{dataset, fit_plan, out_dir, rrd_rows, Bin};
use vservo::io::plan::Plan;

fn rotation_rows(v: &serde_json::Value) -> nalgebra::Rotation3<f64> {
    let r = |i: usize, j: usize| v[i][j].as_f64().unwrap();
    nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_fn(r))
}

#[test]
fn vsplan_fit_makes_a_plan_whose_splines_follow_the_samples_and_the_truth() {
    let dir = out_dir().join("fit");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = Plan::load(&fit_plan()).expect("plan parses");
    assert_eq!(plan.samples.len(), 601, "every desired image used");
    assert!(plan.skipped.is_empty());
    assert_eq!(plan.fit_report.len(), 6);
    // The smoothing splines follow the samples to about their noise σ: RMS residual ≤ 1.5σ
    // and few beyond 4σ (the robust fit lets the odd bad sample go), away from the ends,
    // which a natural smoothing spline bends towards g'' = 0.
    let inner: Vec<_> = plan.samples.iter().filter(|s| s.time_secs > 0.5 && s.time_secs < 19.5).collect();
    for c in 0..6 {
        let sigma = plan.fit_report[c].noise_sigma;
        let res: Vec<f64> = inner
            .iter()
            .map(|s| {
                let d = plan.trajectory.at(s.time_secs);
                let (fit, got) = (
                    [d.p_ed.x, d.p_ed.y, d.p_ed.z, d.theta_d.x, d.theta_d.y, d.theta_d.z],
                    [s.p_ed.x, s.p_ed.y, s.p_ed.z, s.theta_d.x, s.theta_d.y, s.theta_d.z],
                );
                assert!(d.p_ed_dot.iter().chain(d.theta_d_dot.iter()).all(|x| x.is_finite()));
                fit[c] - got[c]
            })
            .collect();
        let rms = (res.iter().map(|r| r * r).sum::<f64>() / res.len() as f64).sqrt();
        let far = res.iter().filter(|r| r.abs() > 4.0 * sigma).count();
        assert!(
            rms <= 1.5 * sigma && far * 33 < res.len(),
            "component {c}: RMS residual {rms}, {far} beyond 4σ (σ {sigma})"
        );
    }
    // …and are closer to the true Θ_d (from the dataset's ground-truth poses: R̄_d = R_d R*ᵀ (5))
    // than the samples are, with a derivative Θ̇_d near the true one.
    let truth: Vec<serde_json::Value> = std::fs::read_to_string(dataset().join("desired/truth.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let reference: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dataset().join("reference.json")).unwrap()).unwrap();
    let r_star = rotation_rows(&reference["r_star"]);
    let theta_true: Vec<nalgebra::Vector3<f64>> = truth
        .iter()
        .map(|t| vservo::core::geometry::so3::log(&(rotation_rows(&t["rotation"]) * r_star.transpose())))
        .collect();
    let (mut e_sample, mut e_spline, mut e_rate, mut n) = (0.0, 0.0, 0.0, 0.0);
    for k in 1..plan.samples.len() - 1 {
        let s = &plan.samples[k];
        let d = plan.trajectory.at(s.time_secs);
        e_sample += (s.theta_d - theta_true[k]).norm_squared();
        e_spline += (d.theta_d - theta_true[k]).norm_squared();
        let rate_true = (theta_true[k + 1] - theta_true[k - 1]) / (2.0 / 30.0);
        e_rate += (d.theta_d_dot - rate_true).norm_squared();
        n += 1.0;
    }
    let (e_sample, e_spline, e_rate) = ((e_sample / n).sqrt(), (e_spline / n).sqrt(), (e_rate / n).sqrt());
    println!(
        "plan vs truth: Θ_d samples {:.3}° RMS, spline {:.3}° RMS; Θ̇_d {:.4} rad/s RMS",
        e_sample.to_degrees(),
        e_spline.to_degrees(),
        e_rate
    );
    // The samples' noise is small since the known-normal fit is made in pixels (0.086° RMS
    // against the truth, most of it the plan's R* — a bias no smoothing removes): the spline
    // must not be worse than the samples, and close to the truth. docs/experiments.md: the
    // samples' noise σ p_ed 0.004 px, Θ_d 0.024° (as vsplan says them); against the truth the
    // samples 0.086°, the spline 0.080°, Θ̇_d 0.0069 rad/s (the same every run: to the last
    // digit, or 5 %).
    let sigma =
        |r: &[vservo::core::spline::SmoothingReport]| r.iter().map(|x| x.noise_sigma.powi(2)).sum::<f64>().sqrt();
    common::holds("plan: noise σ of p_ed, px", sigma(&plan.fit_report[0..2]), "0.004", 0.05);
    common::holds("plan: noise σ of Θ_d, °", sigma(&plan.fit_report[3..6]).to_degrees(), "0.024", 0.05);
    common::holds("plan: Θ_d samples against the truth, °", e_sample.to_degrees(), "0.086", 0.05);
    common::holds("plan: Θ_d spline against the truth, °", e_spline.to_degrees(), "0.080", 0.05);
    common::holds("plan: Θ̇_d against the truth, rad/s", e_rate, "0.0069", 0.05);
    assert!(
        e_spline <= e_sample && e_spline < 0.15f64.to_radians(),
        "smoothing does not approach the truth: spline {e_spline} vs samples {e_sample}"
    );
    assert!(e_rate < 0.1, "Θ̇_d error {e_rate} rad/s against a 0.52 rad/s signal");
    // Θ_d is continuous: no axis flips between neighbours.
    for w in plan.samples.windows(2) {
        assert!((w[1].theta_d - w[0].theta_d).norm() < 0.5, "Θ_d jumps at {}", w[1].time_secs);
    }
}

#[test]
fn vsrun_on_the_bundled_video_writes_jsonl_and_a_verified_rrd() {
    let dir = out_dir().join("run");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = fit_plan();
    let jsonl = dir.join("cmd.jsonl");
    let rrd = dir.join("run.rrd");
    let stderr =
        Bin::vsrun().plan(plan).jsonl(&jsonl).save(&rrd).arg("--video").arg(dataset().join("current.mp4")).ok().stderr;
    println!("{stderr}");
    assert!(stderr.contains("601 frames"), "{stderr}");
    let text = std::fs::read_to_string(&jsonl).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 601, "one JSON line per frame");
    let mut tracking = 0;
    let mut apart = Vec::new();
    for l in &lines {
        assert!(!l.contains("NaN") && !l.contains("null,\"e_omega\":null") || l.contains("\"lost\""), "{l}");
        let v: serde_json::Value = serde_json::from_str(l).expect("valid JSON");
        if v["status"] == "tracking" {
            tracking += 1;
            for k in ["e_v", "e_omega", "v", "omega", "g"] {
                assert!(
                    v[k].as_array().unwrap().iter().all(|x| x.as_f64().map(f64::is_finite).unwrap_or(false)),
                    "{k} in {l}"
                );
            }
            // What the controller used: Θ is the rotation vector of the R̄ recorded beside
            // it, and that R̄ (the known-normal fit in pixels) is near the chosen candidate of
            // the SVD decomposition (the noisier one: 1.4° apart at the median, 8° at most).
            let m = &v["measurement"];
            let r_bar = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_iterator(
                m["rotation_bar"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()),
            ));
            let theta =
                nalgebra::Vector3::from_iterator(m["theta"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()));
            assert!(
                (r_bar.scaled_axis() - theta).norm() < 1e-9 || (r_bar.angle() - std::f64::consts::PI).abs() < 1e-3,
                "Θ is uθ of R̄: {l}"
            );
            let chosen = &v["candidates"][v["choice"]["index"].as_u64().unwrap() as usize]["rotation"];
            let r_c = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_iterator(
                chosen.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()),
            ));
            assert!(r_bar.angle_to(&r_c).to_degrees() < 12.0, "R̄ used vs chosen candidate: {l}");
            apart.push(r_bar.angle_to(&r_c).to_degrees());
            assert!(
                m["alpha1"].as_f64().is_some_and(|a| a > 0.0) && v["dt_secs"].as_f64().is_some_and(|d| d > 0.0),
                "{l}"
            );
        }
    }
    assert!(tracking >= 590, "tracked {tracking} of 601 frames");
    apart.sort_by(f64::total_cmp);
    assert!(apart[apart.len() / 2] < 3.0, "R̄ used vs chosen candidate: median {}°", apart[apart.len() / 2]);
    // The tag is tracked in a window after the first frame's full-frame search.
    let by_window = lines.iter().filter(|l| l.contains("\"found_by\":\"window\"")).count();
    assert!(lines[0].contains("\"found_by\":\"full\"") && by_window >= 590, "{by_window} of 601 found in the window");
    let rows = rrd_rows(&rrd);
    assert!(rows("/world/camera/image/window", "Boxes2D:half_sizes") >= by_window, "the window in the viewer");
    for e in [
        "/signals/e_v/u",
        "/signals/e_omega/x",
        "/command/v/x",
        "/command/omega/z",
        "/estimate/z1_star",
        "/estimate/s1/y",
    ] {
        assert_eq!(rows(e, "Scalars:scalars"), tracking, "{e}: one row per tracked frame");
    }
    // The H.264 MP4 is logged once as a video asset, each frame as a reference into it.
    assert_eq!(rows("/world/camera/image", "AssetVideo:blob"), 1, "one video asset");
    assert_eq!(rows("/world/camera/image", "VideoFrameReference:timestamp"), 601, "one frame reference per frame");
    assert_eq!(rows("/world/camera/image/corners", "Points2D:positions"), tracking);
    assert_eq!(rows("/world/camera/image/track", "LineStrips2D:strips"), 601, "corner tracks every frame");
    assert_eq!(rows("/world/target/estimate", "Transform3D:"), tracking, "a reconstructed pose per tracked frame");
    assert!(std::fs::metadata(&rrd).unwrap().len() < 20_000_000, "no raw frames in the recording");
}

#[test]
fn vsrun_synthetic_records_jpeg_frames_and_the_truth() {
    let dir = out_dir().join("synthetic");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = fit_plan();
    let (jsonl, rrd) = (dir.join("cmd.jsonl"), dir.join("run.rrd"));
    let stderr = Bin::vsrun()
        .plan(plan)
        .jsonl(&jsonl)
        .save(&rrd)
        .args(["--synthetic", "--duration", "2", "--image-fps", "15"])
        .ok()
        .stderr;
    assert!(stderr.contains("61 frames, 0 lost") && stderr.contains("truth:"), "{stderr}");
    let lines = common::records(&jsonl);
    assert_eq!(lines.len(), 61);
    for v in &lines {
        assert!(v["truth"]["e_v"].as_array().map(|a| a.len() == 3).unwrap_or(false), "truth in every synthetic record");
    }
    // Whose corners each frame's are, and the fit quality that chose them: sharp
    // renders keep the edge fits alone.
    let mut refined = 0;
    for v in lines.iter().filter(|v| v["status"] == "tracking") {
        let from = &v["corners_from"][0];
        assert_eq!(from["id"], 0, "{v}");
        assert!(from["residual_px"].as_f64().is_some_and(|r| r > 0.0 && r < 0.05), "{from}");
        assert!(from["cell_px"].as_f64().is_some_and(|c| c > 4.0), "{from}");
        refined += (from["used"] == "refined" && from["weight"] == 1.0) as usize;
    }
    assert!(refined >= 55, "{refined} of 61 frames on the edge fits' corners");
    let rows = rrd_rows(&rrd);
    assert!(rows("/corners/fit_weight", "Scalars:scalars") >= 55, "the fits' weight plotted");
    // JPEG at 15 of the 30 frames/s, every one of them: the synthetic loop has no deadline,
    // so the run waits for a logger that is behind (a live source would
    // leave such an image out, counted as "images not logged").
    assert!(!stderr.contains("not logged"), "{stderr}");
    assert_eq!(rows("/world/camera/image", "EncodedImage:blob"), 31, "JPEG at 15 of the 30 frames/s: {stderr}");
    assert_eq!(rows("/truth/e_v/u", "Scalars:scalars"), 61);
    assert_eq!(rows("/world/target/truth", "Transform3D:"), 61);
    assert_eq!(rows("/world/camera/image/truth", "Points2D:positions"), 61);
}

#[test]
fn bad_input_exits_2_with_one_line() {
    let e = Bin::vsrun().args(["--plan", "/no/such/plan.json", "--synthetic"]).exits(2).stderr;
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(e.contains("/no/such/plan.json"));
    let empty = out_dir().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    Bin::vsplan().arg("fit").arg(&empty).exits(2);
    Bin::vsplan().args(["fit", "/tmp", "--tag", "tag36h11:99999"]).exits(2);
    let video = dataset().join("current.mp4");
    let e = Bin::vsrun().args(["--plan", "/no/such/plan.json", "--margin", "8", "--video"]).arg(&video).exits(2).stderr;
    assert!(e.contains("--margin applies to --synthetic only"), "{e}");
}

#[test]
fn vsplan_record_from_a_video_makes_a_sequence_vsplan_fit_reads() {
    let dir = out_dir().join("record");
    let _ = std::fs::remove_dir_all(&dir);
    let desired = dir.join("desired");
    let rrd = dir.join("record.rrd");
    let stdout = Bin::vsplan()
        .arg("record")
        .arg(dataset().join("current.mp4"))
        .arg(&desired)
        .args(["--duration", "1.5", "--reference", "3", "--save"])
        .arg(&rrd)
        .ok()
        .stdout;
    // The live view, saved: the frames at 10 a second, the outline and the found series every frame.
    let rows = common::rrd_rows(&rrd);
    let (images, found, outline) = (
        rows("/record/image", "EncodedImage:blob"),
        rows("/record/found", "Scalars:scalars"),
        rows("/record/image/tag/outline", "LineStrips2D:strips"),
    );
    assert!(
        (15..=17).contains(&images) && found == 46 && outline == 46,
        "images {images}, found {found}, outlines {outline}"
    );
    assert!(stdout.contains("tag tag36h11:0 found") && stdout.contains("recorded 46 frames"), "{stdout}");
    let times = std::fs::read_to_string(desired.join("timestamps.txt")).unwrap();
    assert_eq!(times.lines().count(), 46);
    assert!(times.lines().nth(45).unwrap().starts_with("frame_00045.png 1.5"), "{times}");
    let pngs = std::fs::read_dir(&desired)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "png"))
        .count();
    assert_eq!(pngs, 46);
    // The reference beside the folder is frame 3's pixels.
    let (r, f3) = (
        vservo::io::image::read_gray(&dir.join("reference.png")).unwrap(),
        vservo::io::image::read_gray(&desired.join("frame_00003.png")).unwrap(),
    );
    assert_eq!(r, f3);
    // vsplan fit takes the folder as it is (with the camera beside it).
    std::fs::copy(dataset().join("camera.json"), dir.join("camera.json")).unwrap();
    let plan = dir.join("plan.json");
    Bin::vsplan().arg("fit").arg(&desired).arg("-o").arg(&plan).ok();
    let p = Plan::load(&plan).unwrap();
    assert_eq!(p.samples.len(), 46);
    assert!((p.trajectory.end() - 1.5).abs() < 1e-6);
    // Into a folder that holds images already, or over an existing reference: refused.
    Bin::vsplan().arg("record").arg(dataset().join("current.mp4")).arg(&desired).exits(2);
    Bin::vsplan()
        .arg("record")
        .arg(dataset().join("current.mp4"))
        .arg(dir.join("other"))
        .args(["--reference", "0"])
        .exits(2);
}

#[test]
fn frames_from_another_camera_are_refused() {
    // The ×4 dataset's 2048² video against a plan of the 512² camera: one line, exit 2,
    // before any command is given.
    let dir = out_dir().join("wrong-camera");
    std::fs::create_dir_all(&dir).unwrap();
    let desired = common::short_desired(&dir, 8, true);
    let plan = dir.join("plan.json");
    Bin::vsplan().arg("fit").arg(&desired).arg("-o").arg(&plan).ok();
    let jsonl = dir.join("run.jsonl");
    let video = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/large/current.mp4");
    let err = Bin::vsrun().plan(&plan).arg("--video").arg(&video).jsonl(&jsonl).exits(2).stderr;
    assert!(err.trim().lines().count() == 1 && err.contains("2048×2048") && err.contains("512×512"), "{err}");
    assert_eq!(
        std::fs::read_to_string(&jsonl).unwrap_or_default().lines().count(),
        0,
        "no command for a frame of another camera"
    );
}
