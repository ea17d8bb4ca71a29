//! Real AprilTag detection on real rendered pixels: at ≥ 50 random poses over the
//! workspace, at the paper's scale (the 0.2 m tag at ~4 m spans ~63 px) and at a larger
//! scale (≳ 250 px), the tag is found every time, corners come in the order of s_1..s_4,
//! and their error against the projected s_i is unbiased and small. Then the
//! render → detect → homography → decomposition chain against truth, next to OpenCV's
//! findHomography + decomposeHomographyMat on the same corners. Prints the numbers.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use common::{holds, mat3, to_mat3, to_vec3};
use nalgebra::{Isometry3, Point2, Vector3};
use opencv::core::{Mat, Vector};
use vservo::core::geometry::homography::{self, Prior};
use vservo::core::geometry::so3;
use vservo::core::rng::Rng;
use vservo::core::target::TagFamily;
use vservo::sim::render::{Background, RenderSettings, Renderer};
use vservo::sim::Scenario;
use vservo::vision::bitmap::tag_bitmap;
use vservo::vision::detect::{DetectorConfig, TagDetector};
use vservo::vision::image::GrayImage;
use vservo::vision::tag::Detection;

/// A random pose of the target over the paper's workspace: around the reference pose,
/// shifted and tilted (up to ~35°) and turned about its normal.
fn random_pose(rng: &mut Rng, sc: &Scenario) -> Isometry3<f64> {
    loop {
        let base = sc.reference;
        let shift = Vector3::new(rng.range(-0.5, 0.3), rng.range(-0.4, 0.4), rng.range(-0.6, 0.6));
        let turn = so3::exp(&(Vector3::new(0.0, 0.0, 1.0) * rng.range(-3.1, 3.1)));
        let tilt = so3::exp(&(Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 0.0) * 0.6));
        let r = base.rotation.to_rotation_matrix() * tilt * turn;
        let pose = Isometry3::from_parts(
            nalgebra::Translation3::from(base.translation.vector + shift),
            nalgebra::UnitQuaternion::from_rotation_matrix(&r),
        );
        let Some(px) = sc.project(&pose) else { continue };
        let (w, h) = (sc.camera.width_px as f64, sc.camera.height_px as f64);
        if px.iter().all(|p| p.x > 20.0 && p.y > 20.0 && p.x < w - 20.0 && p.y < h - 20.0) {
            return pose;
        }
    }
}

struct Stats {
    ex: Vec<f64>,
    ey: Vec<f64>,
}

impl Stats {
    fn mean(v: &[f64]) -> f64 {
        v.iter().sum::<f64>() / v.len() as f64
    }
    fn rms(&self) -> f64 {
        ((self.ex.iter().map(|e| e * e).sum::<f64>() + self.ey.iter().map(|e| e * e).sum::<f64>())
            / (2 * self.ex.len()) as f64)
            .sqrt()
    }
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn detect_one(det: &mut TagDetector, img: &GrayImage) -> [Point2<f64>; 4] {
    match det.detect(img).unwrap() {
        Detection::Found(t) => t.corners,
        other => panic!("tag not found: {other:?}"),
    }
}

fn run_scale(
    scale: f64,
    family: TagFamily,
    poses: usize,
    subpixel_edges: bool,
) -> (Stats, Vec<(Vec<Point2<f64>>, Vec<Point2<f64>>, Isometry3<f64>)>) {
    let sc = if scale == 1.0 { Scenario::paper() } else { Scenario::paper().scaled_camera(scale) };
    let bitmap = tag_bitmap(family, 7).unwrap();
    let mut r =
        Renderer::new(sc.camera, bitmap, 0.2, RenderSettings { background: Background::Texture, ..Default::default() });
    let mut det = TagDetector::new(DetectorConfig { family, tag_id: 7, subpixel_edges, ..Default::default() }).unwrap();
    let mut rng = Rng::new(42 + scale as u64);
    let mut st = Stats { ex: vec![], ey: vec![] };
    let mut pairs = vec![];
    for _ in 0..poses {
        let pose = random_pose(&mut rng, &sc);
        let img = r.render(&pose);
        let corners = detect_one(&mut det, &img);
        let truth = sc.project(&pose).unwrap();
        for (c, t) in corners.iter().zip(&truth) {
            let (dx, dy) = (c.x - t.x, c.y - t.y);
            assert!(dx.abs() < 1.5 && dy.abs() < 1.5, "corner order or accuracy broken: detected {c}, projected {t}");
            st.ex.push(dx);
            st.ey.push(dy);
        }
        pairs.push((corners.to_vec(), truth, pose));
    }
    (st, pairs)
}

#[test]
fn corners_are_unbiased_and_accurate_at_paper_scale_and_large_scale() {
    for (scale, family) in [(1.0, TagFamily::Tag36h11), (4.0, TagFamily::Tag36h11), (1.0, TagFamily::TagStandard41h12)]
    {
        let (st, _) = run_scale(scale, family, 60, true);
        let (bx, by, rms) = (Stats::mean(&st.ex), Stats::mean(&st.ey), st.rms());
        let max = st.ex.iter().chain(&st.ey).fold(0.0f64, |m, e| m.max(e.abs()));
        println!(
            "detection {family} x{scale}: 60 poses, bias ({bx:+.4}, {by:+.4}) px, RMS {rms:.4} px, max {max:.3} px"
        );
        // README and docs/experiments.md: paper scale bias (−0.0000, −0.0002) px, RMS 0.0043 px,
        // max 0.056 px (libapriltag's corners alone 0.062 px); ×4 RMS 0.0019 px (alone 0.048);
        // tagStandard41h12 0.0043 px. Seeded poses and renders, the same every run: held to
        // the figures' last digit (or 10 %).
        let what = format!("detection {family} x{scale}");
        let (doc_rms, doc_lib) = if scale == 1.0 { ("0.0043", "0.062") } else { ("0.0019", "0.048") };
        holds(&format!("{what}: RMS px"), rms, doc_rms, 0.1);
        if scale == 1.0 {
            holds(&format!("{what}: bias u px"), bx, "-0.0000", 0.1);
            holds(&format!("{what}: bias v px"), by, "-0.0002", 0.1);
            holds(&format!("{what}: max px"), max, "0.056", 0.1);
        }
        if family == TagFamily::Tag36h11 {
            // The border-edge line fits beat the library's quad corners (36h11 has a white
            // surround to fit against; 41h12's border is framed by data bits and keeps them).
            let (lib, _) = run_scale(scale, family, 60, false);
            println!("detection {family} x{scale}: library corners alone RMS {:.4} px", lib.rms());
            holds(&format!("{what}: library corners alone RMS px"), lib.rms(), doc_lib, 0.1);
        }
    }
}

#[test]
fn render_detect_homography_decomposition_chain() {
    for scale in [1.0, 4.0] {
        let sc = if scale == 1.0 { Scenario::paper() } else { Scenario::paper().scaled_camera(scale) };
        let bitmap = tag_bitmap(TagFamily::Tag36h11, 7).unwrap();
        let mut r = Renderer::new(sc.camera, bitmap, 0.2, RenderSettings::default());
        let mut det = TagDetector::new(DetectorConfig { tag_id: 7, ..Default::default() }).unwrap();
        let mut lib =
            TagDetector::new(DetectorConfig { tag_id: 7, subpixel_edges: false, ..Default::default() }).unwrap();
        let ref_img = r.render(&sc.reference);
        let ref_px = detect_one(&mut det, &ref_img).to_vec();
        let ref_lib = detect_one(&mut lib, &ref_img).to_vec();
        let ref_true = sc.project(&sc.reference).unwrap();
        let mut rng = Rng::new(9);
        let (mut rot_err, mut alpha_err, mut cv_rot_err, mut refined_err) = (vec![], vec![], vec![], vec![]);
        let mut lib_rot_err = vec![];
        let n_star = sc.n_star();
        let k = mat3(&sc.camera.matrix());
        for _ in 0..50 {
            let pose = random_pose(&mut rng, &sc);
            let img = r.render(&pose);
            let cur = detect_one(&mut det, &img).to_vec();
            let rec = homography::reconstruct(
                &sc.camera,
                &ref_px,
                &cur,
                &Prior {
                    normal: Some(n_star),
                    previous: None,
                    normal_fit: homography::NormalFit::Pixels,
                    starts: vec![],
                },
            )
            .unwrap();
            let r_bar_true = pose.rotation.to_rotation_matrix() * sc.r_star().transpose();
            rot_err.push(so3::angle_between(&rec.chosen().rotation, &r_bar_true).to_degrees());
            // The same chain on libapriltag's corners alone (the decomposition's choice by n*).
            let cur_lib = detect_one(&mut lib, &img).to_vec();
            let prior = Prior {
                normal: Some(n_star),
                previous: None,
                normal_fit: homography::NormalFit::Pixels,
                starts: vec![],
            };
            let rec_lib = homography::reconstruct(&sc.camera, &ref_lib, &cur_lib, &prior).unwrap();
            lib_rot_err.push(so3::angle_between(&rec_lib.chosen().rotation, &r_bar_true).to_degrees());
            refined_err.push(so3::angle_between(&rec.best().rotation, &r_bar_true).to_degrees());
            // α_i true = z_i*/z_i.
            let z = |iso: &Isometry3<f64>, i: usize| (iso * nalgebra::Point3::from(sc.target.points[i])).z;
            for i in 0..4 {
                alpha_err.push((rec.alphas[i] - z(&sc.reference, i) / z(&pose, i)).abs());
            }
            // OpenCV on the same corners: findHomography(method 0) + decomposeHomographyMat, same n* rule.
            let src: Vector<opencv::core::Point2f> =
                ref_px.iter().map(|p| opencv::core::Point2f::new(p.x as f32, p.y as f32)).collect();
            let dst: Vector<opencv::core::Point2f> =
                cur.iter().map(|p| opencv::core::Point2f::new(p.x as f32, p.y as f32)).collect();
            let g = opencv::calib3d::find_homography(&src, &dst, &mut Mat::default(), 0, 3.0).unwrap();
            let (mut rs, mut ts, mut ns) = (Vector::<Mat>::new(), Vector::<Mat>::new(), Vector::<Mat>::new());
            opencv::calib3d::decompose_homography_mat(&g, &k, &mut rs, &mut ts, &mut ns).unwrap();
            let mut best = (f64::INFINITY, 0usize);
            for j in 0..ns.len() {
                let nv = to_vec3(&ns.get(j).unwrap());
                let a = nv.dot(&n_star).clamp(-1.0, 1.0).acos();
                if a < best.0 {
                    best = (a, j);
                }
            }
            let rcv = to_mat3(&rs.get(best.1).unwrap());
            cv_rot_err.push(
                so3::angle_between(&vservo::core::geometry::so3::nearest_rotation(&rcv), &r_bar_true).to_degrees(),
            );
        }
        let ref_err = ref_px.iter().zip(&ref_true).map(|(a, b)| (a - b).norm()).fold(0.0f64, f64::max);
        println!(
            "chain x{scale}: R̄ error median {:.3}°, 95th {:.3}° | known-n* fit median {:.3}°, 95th {:.3}° | OpenCV median {:.3}°, 95th {:.3}° | α error median {:.2e}, 95th {:.2e} | reference corners max error {ref_err:.3} px",
            percentile(&mut rot_err.clone(), 0.5), percentile(&mut rot_err.clone(), 0.95),
            percentile(&mut refined_err.clone(), 0.5), percentile(&mut refined_err.clone(), 0.95),
            percentile(&mut cv_rot_err.clone(), 0.5), percentile(&mut cv_rot_err.clone(), 0.95),
            percentile(&mut alpha_err.clone(), 0.5), percentile(&mut alpha_err.clone(), 0.95)
        );
        // docs/experiments.md ("Render → detect → homography → decomposition"): R̄ error median
        // 0.141° (95th 0.34°) at paper scale, 0.017° (0.043°) at ×4, libapriltag's corners alone
        // 3.94° and 0.52°; the known-n* fit in pixels 0.010° (95th 0.034°) / 0.001°; OpenCV's the
        // same as ours; α_i error median 1.1·10⁻⁴ / 1.2·10⁻⁵. Seeded, the same every run: held
        // to the figures' last digit (or 10 %).
        let x = |doc: [&'static str; 2]| if scale == 1.0 { doc[0] } else { doc[1] };
        let what = format!("chain x{scale}");
        let med = percentile(&mut rot_err.clone(), 0.5);
        holds(&format!("{what}: R̄ median °"), med, x(["0.141", "0.017"]), 0.1);
        holds(&format!("{what}: R̄ 95th °"), percentile(&mut rot_err, 0.95), x(["0.34", "0.043"]), 0.1);
        holds(
            &format!("{what}: libapriltag alone, R̄ median °"),
            percentile(&mut lib_rot_err, 0.5),
            x(["3.94", "0.52"]),
            0.1,
        );
        let med_refined = percentile(&mut refined_err.clone(), 0.5);
        holds(&format!("{what}: known-n* fit median °"), med_refined, x(["0.010", "0.001"]), 0.1);
        if scale == 1.0 {
            holds(&format!("{what}: known-n* fit 95th °"), percentile(&mut refined_err, 0.95), "0.034", 0.1);
        }
        let cv = percentile(&mut cv_rot_err, 0.5);
        holds(&format!("{what}: OpenCV's R̄ median °"), cv, x(["0.141", "0.017"]), 0.1);
        holds(&format!("{what}: α median"), percentile(&mut alpha_err, 0.5), x(["1.1e-4", "1.2e-5"]), 0.1);
    }
}

#[test]
fn not_found_and_ambiguous_are_values() {
    let mut det = TagDetector::new(DetectorConfig { tag_id: 3, ..Default::default() }).unwrap();
    // Blank image: not found.
    let blank = GrayImage::new(200, 150, 128);
    assert!(matches!(det.detect(&blank).unwrap(), Detection::NotFound { .. }));
    // Two copies of tag 3 side by side: ambiguous.
    let sc = Scenario::paper();
    let mut r = Renderer::new(
        sc.camera,
        tag_bitmap(TagFamily::Tag36h11, 3).unwrap(),
        0.2,
        RenderSettings { background: Background::Plain(255), ..Default::default() },
    );
    let left = Isometry3::new(Vector3::new(-0.3, 0.0, 3.0), Vector3::new(std::f64::consts::PI, 0.0, 0.0));
    let right = Isometry3::new(Vector3::new(0.3, 0.0, 3.0), Vector3::new(std::f64::consts::PI, 0.0, 0.0));
    let (a, b) = (r.render(&left), r.render(&right));
    let both = GrayImage {
        width: a.width,
        height: a.height,
        pixels: a.pixels.iter().zip(&b.pixels).map(|(x, y)| (*x).min(*y)).collect(),
    };
    assert_eq!(det.detect(&both).unwrap(), Detection::Ambiguous { count: 2 });
    // A different id is not the target.
    let mut det5 = TagDetector::new(DetectorConfig { tag_id: 5, ..Default::default() }).unwrap();
    assert!(matches!(det5.detect(&a).unwrap(), Detection::NotFound { others: 1 }));
    // Empty image and bad settings are errors, not panics.
    assert!(det.detect(&GrayImage::new(0, 0, 0)).is_err());
    assert!(TagDetector::new(DetectorConfig { tag_id: 100_000, ..Default::default() }).is_err());
    assert!(TagDetector::new(DetectorConfig { max_hamming: 9, ..Default::default() }).is_err());
    assert!("tag99x".parse::<TagFamily>().is_err());
}

/// The image through JPEG at quality `q` (OpenCV's encoder and decoder).
fn jpeg(img: &GrayImage, q: i32) -> GrayImage {
    vservo::io::image::jpeg_round_trip(img, q).unwrap()
}

/// Vignetting: brightness falling off as 1 − strength·(r/r_max)² about (cx, cy).
fn vignette(img: &mut GrayImage, strength: f64, cx: f64, cy: f64) {
    let (w, h) = (img.width as usize, img.height as usize);
    let r2max = (w * w + h * h) as f64 / 4.0;
    for y in 0..h {
        for x in 0..w {
            let r2 = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)) / r2max;
            let p = &mut img.pixels[y * w + x];
            *p = (*p as f64 * (1.0 - strength * r2)).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// docs/experiments.md's "Corners on degraded images": per case, (libapriltag, refined) RMS at
/// tag ≈ 63 px, then at ≈ 32 px, as written there.
const DEGRADED_DOC: [(&str, [(&str, &str); 2]); 8] = [
    ("clean", [("0.090", "0.0091"), ("0.070", "0.0089")]),
    ("blur 1.2", [("0.055", "0.010"), ("0.126", "0.103")]),
    ("blur 1.6", [("0.059", "0.018"), ("0.271", "0.220")]),
    ("blur 2.0", [("0.082", "0.061"), ("0.429", "0.386")]),
    ("noise 8", [("0.097", "0.052"), ("0.073", "0.035")]),
    ("vignetting 0.5", [("0.084", "0.011"), ("0.071", "0.009")]),
    ("JPEG 50", [("0.090", "0.051"), ("0.083", "0.048")]),
    ("blur 1.5, noise 5, vign., JPEG 70", [("0.086", "0.051"), ("0.231", "0.218")]),
];

/// On realistically degraded images (blur, noise, vignetting, JPEG, and all of them
/// together) the refined corners are at least as accurate as libapriltag's own, at the
/// paper's scale (tag ≈ 63 px, cell ≈ 8 px) and at half of it (≈ 32 px, a 4 px border cell,
/// where blur couples the border's edges with the data bits'). RMS over 20 poses of the
/// desired trajectory against the true projections; prints the table.
#[test]
fn refined_corners_beat_the_librarys_on_degraded_images() {
    // name, blur σ (px), noise σ (gray levels), vignetting strength, JPEG quality (0: none)
    let cases = [
        ("clean", 0.0, 0.0, 0.0, 0),
        ("blur 0.7", 0.7, 0.0, 0.0, 0),
        ("blur 1.2", 1.2, 0.0, 0.0, 0),
        ("blur 1.6", 1.6, 0.0, 0.0, 0),
        ("blur 2.0", 2.0, 0.0, 0.0, 0),
        ("noise 3", 0.0, 3.0, 0.0, 0),
        ("noise 8", 0.0, 8.0, 0.0, 0),
        ("vignetting 0.5", 0.0, 0.0, 0.5, 0),
        ("JPEG 75", 0.0, 0.0, 0.0, 75),
        ("JPEG 50", 0.0, 0.0, 0.0, 50),
        ("blur 1, noise 3, vign., JPEG 80", 1.0, 3.0, 0.4, 80),
        ("blur 1.5, noise 5, vign., JPEG 70", 1.5, 5.0, 0.5, 70),
    ];
    for scale in [1.0, 0.5] {
        let sc = Scenario::paper().scaled_camera(scale);
        println!(
            "tag ≈ {:.0} px | libapriltag RMS (outward bias) | refined RMS (outward bias) | not refined",
            63.0 * scale
        );
        for (name, blur, noise, vign, q) in cases {
            let settings = RenderSettings {
                background: Background::Texture,
                blur_sigma_px: blur,
                noise_sigma: noise,
                ..Default::default()
            };
            let mut r = Renderer::new(sc.camera, tag_bitmap(TagFamily::Tag36h11, 0).unwrap(), 0.2, settings);
            let mut lib = TagDetector::new(DetectorConfig { subpixel_edges: false, ..Default::default() }).unwrap();
            let mut ours = TagDetector::new(DetectorConfig::default()).unwrap();
            let (mut sl, mut so, mut bl, mut bo, mut n, mut declined) = (0.0, 0.0, 0.0, 0.0, 0, 0);
            for k in 0..20 {
                let pose = sc.desired_pose(k as f64);
                let truth = sc.project(&pose).unwrap();
                let mut img = r.render(&pose);
                if vign > 0.0 {
                    vignette(&mut img, vign, sc.camera.u0_px + 100.0 * scale, sc.camera.v0_px - 80.0 * scale);
                }
                if q > 0 {
                    img = jpeg(&img, q);
                }
                let (Detection::Found(a), Detection::Found(b)) =
                    (lib.detect(&img).unwrap(), ours.detect(&img).unwrap())
                else {
                    continue;
                };
                declined += !b.refined as usize;
                let centre = truth.iter().fold(Vector3::zeros().xy(), |s, p| s + p.coords) / 4.0;
                for i in 0..4 {
                    let out = (truth[i].coords - centre).normalize();
                    let (dl, dr) = (a.corners[i] - truth[i], b.corners[i] - truth[i]);
                    sl += dl.norm_squared();
                    so += dr.norm_squared();
                    bl += dl.dot(&out);
                    bo += dr.dot(&out);
                    n += 1;
                }
            }
            assert!(n >= 40, "{name}: the tag found in only {} images", n / 4);
            let (rl, ro) = ((sl / n as f64).sqrt(), (so / n as f64).sqrt());
            println!(
                "{name:<34} | {rl:.4} px ({:+.4}) | {ro:.4} px ({:+.4}) | {declined}",
                bl / n as f64,
                bo / n as f64
            );
            // docs/experiments.md's table "Corners on degraded images": libapriltag → refined
            // (held to the figures' last digit, or 5 %: seeded renders, the same every run).
            let doc =
                DEGRADED_DOC.iter().find(|(n, _)| *n == name).map(|(_, d)| if scale == 1.0 { d[0] } else { d[1] });
            if let Some((doc_lib, doc_ref)) = doc {
                holds(&format!("{name}, tag ≈ {:.0} px: libapriltag px", 63.0 * scale), rl, doc_lib, 0.05);
                holds(&format!("{name}, tag ≈ {:.0} px: refined px", 63.0 * scale), ro, doc_ref, 0.05);
            }
            if scale == 0.5 && ["blur 1.2", "blur 1.6", "blur 2.0"].contains(&name) {
                // docs/experiments.md: under blur libapriltag's corners too are pulled outwards,
                // +0.07 to +0.21 px at 32 px.
                let out = bl / n as f64;
                assert!((0.065..0.215).contains(&out), "{name}: libapriltag's outward bias {out:+.4} px");
            }
            assert!(ro <= rl * 1.02, "{name}, scale {scale}: refined {ro:.4} px vs the library's {rl:.4} px");
        }
    }
}

/// The cells inside the border that the refinement's grouped line fit relies on are where
/// the renderer puts them: sampled on a large clean render through the detected corners.
#[test]
fn inner_dark_cells_match_the_rendered_tag() {
    let sc = Scenario::paper().scaled_camera(4.0);
    for id in [0u32, 7, 123] {
        let bitmap = tag_bitmap(TagFamily::Tag36h11, id).unwrap();
        let mask = vservo::vision::bitmap::inner_dark_cells(&bitmap).expect("a plain one-cell border");
        let mut r = Renderer::new(
            sc.camera,
            bitmap.clone(),
            0.2,
            RenderSettings { background: Background::Plain(200), ..Default::default() },
        );
        let img = r.render(&sc.desired_pose(3.0));
        let mut det = TagDetector::new(DetectorConfig { tag_id: id, ..Default::default() }).unwrap();
        let c = detect_one(&mut det, &img);
        // Bilinear interpolation between the corners (fine for a near-frontal view at the
        // centre of a cell): side i runs from corner i to corner i + 1; "inside" is towards
        // the opposite side, 1.5 cells in from this one.
        for side in 0..4 {
            let (a, b) = (c[side].coords, c[(side + 1) % 4].coords);
            let (d, e) = (c[(side + 3) % 4].coords, c[(side + 2) % 4].coords);
            for k in 0..8 {
                let f = (k as f64 + 0.5) / 8.0;
                let g = 1.5 / 8.0;
                let p = (a + (b - a) * f) * (1.0 - g) + (d + (e - d) * f) * g;
                let v = img.pixels[p.y.round() as usize * img.width as usize + p.x.round() as usize];
                let dark = mask[side] & (1 << k) != 0;
                assert_eq!(v < 128, dark, "id {id}, side {side}, cell {k}: pixel {v} at {p}");
            }
        }
    }
}

/// On images formed other ways than area sampling (tests/../src/sim/degrade.rs),
/// the corners vservo uses are never worse than libapriltag's, and the edge fits' gain on
/// sharp renders stays; tagStandard41h12 is refined too. RMS over 10 random poses per case
/// against the printed corners' projections (the full table: scripts/corners_study.sh).
#[test]
fn chosen_corners_are_never_worse_than_the_librarys_on_images_formed_other_ways() {
    use vservo::sim::degrade::{quantise, random_pose, sensor_noise, study_camera, Print, Psf, Sampling};
    use vservo::vision::tag::CornerSource;
    let camera = study_camera();
    // name, family, side (px), sampling, blur σ, curvature (1/m), sensor noise (full well, read e⁻), JPEG
    let cases: [(&str, TagFamily, f64, Sampling, f64, f64, Option<(f64, f64)>, Option<i32>); 8] = [
        ("sharp", TagFamily::Tag36h11, 50.0, Sampling::Area(12), 0.0, 0.0, None, None),
        ("sharp 41h12", TagFamily::TagStandard41h12, 50.0, Sampling::Area(12), 0.0, 0.0, None, None),
        ("bilinear texture", TagFamily::Tag36h11, 50.0, Sampling::BilinearTexture, 0.0, 0.0, None, None),
        // One texel a cell: tagStandard41h12's one-cell ring becomes a ramp a cell wide.
        ("bilinear 41h12", TagFamily::TagStandard41h12, 50.0, Sampling::BilinearTexture, 0.0, 0.0, None, None),
        ("low light", TagFamily::Tag36h11, 50.0, Sampling::Area(8), 0.0, 0.0, Some((300.0, 8.0)), None),
        ("JPEG 60", TagFamily::Tag36h11, 50.0, Sampling::Area(8), 0.0, 0.0, None, Some(60)),
        ("bent paper", TagFamily::Tag36h11, 70.0, Sampling::Area(8), 0.0, 0.8, None, None),
        ("tag of 20 px", TagFamily::Tag36h11, 20.0, Sampling::Area(12), 0.0, 0.0, None, None),
    ];
    for (name, family, side, sampling, blur, curvature, noise, q) in cases {
        let print = Print { curvature_per_m: curvature, ..Print::tag(tag_bitmap(family, 0).unwrap(), 0.2) };
        let config = DetectorConfig { family, ..Default::default() };
        let mut lib = TagDetector::new(DetectorConfig { subpixel_edges: false, ..config.clone() }).unwrap();
        let mut ours = TagDetector::new(config).unwrap();
        let mut rng = vservo::core::rng::Rng::new(7);
        let (mut sl, mut so, mut n, mut refined) = (0.0, 0.0, 0, 0);
        for _ in 0..10 {
            let pose = random_pose(&mut rng, &camera, 0.2, side, 0.6);
            let truth = print.corners_in_image(&camera, &pose).unwrap();
            let mut buf = print.render(&camera, &pose, sampling);
            Psf { sigma_px: blur, streak_px: 0.0 }.apply(&mut buf, 640, 480);
            if let Some((well, read)) = noise {
                sensor_noise(&mut buf, well, read, &mut rng);
            }
            let mut img = quantise(&buf, 640, 480);
            if let Some(q) = q {
                img = jpeg(&img, q);
            }
            let (Detection::Found(a), Detection::Found(b)) = (lib.detect(&img).unwrap(), ours.detect(&img).unwrap())
            else {
                continue;
            };
            let err =
                |p: &nalgebra::Point2<f64>| truth.iter().map(|t| (p - t).norm_squared()).fold(f64::INFINITY, f64::min);
            sl += a.corners.iter().map(err).sum::<f64>();
            so += b.corners.iter().map(err).sum::<f64>();
            n += 4;
            refined += b.quality.is_some_and(|q| q.used == CornerSource::Refined) as usize;
        }
        assert!(n >= 32, "{name}: found in {} of 10", n / 4);
        let (rl, ro) = ((sl / n as f64).sqrt(), (so / n as f64).sqrt());
        println!("{name:<18} libapriltag {rl:.4} px, vservo {ro:.4} px, refined alone in {refined} of {}", n / 4);
        // At or below libapriltag's, as README says of the study (scripts/corners_study.sh
        // prints its count: all 55 cases both find).
        assert!(ro <= rl, "{name}: vservo {ro:.4} px against libapriltag's {rl:.4}");
        if name.starts_with("sharp") {
            // The sharp-render gain: an order of magnitude, on the fits' corners alone.
            assert!(ro < 0.2 * rl && refined == n / 4, "{name}: {ro:.4} px, {refined} refined");
        }
        if name == "bilinear 41h12" {
            // The re-centring window widened over the ramp (0.35 against 0.49 px in the study).
            assert!(ro < 0.85 * rl, "bilinear 41h12: the ramps' window widened ({ro:.4} against {rl:.4})");
        }
        if name == "bent paper" {
            // 70 px: sides of 30 edge points or more, where bows are looked for.
            assert!(ro < 0.6 * rl, "bent paper: the bowed sides followed ({ro:.4} against {rl:.4})");
        }
    }
}
