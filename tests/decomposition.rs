//! Homography decomposition on ≥ 1000 random physically valid poses: the true
//! (R̄, x̄_h, n*) is among the candidates and the known-n* rule picks it; the candidates
//! agree with OpenCV's `decomposeHomographyMat` on the same G (the only OpenCV use in the
//! math core's tests).
#![cfg(feature = "vision")]

mod common;

use common::{mat3, to_mat3, to_vec3};
use nalgebra::{Point2, Vector3};
use opencv::core::{Mat, Vector};
use vservo::core::camera::Intrinsics;
use vservo::core::geometry::homography::{self, ChoiceReason, Prior};
use vservo::core::geometry::so3;
use vservo::core::rng::Rng;

struct Case {
    r_bar: nalgebra::Rotation3<f64>,
    x_h: Vector3<f64>,
    n: Vector3<f64>,
    ref_px: Vec<Point2<f64>>,
    cur_px: Vec<Point2<f64>>,
}

fn random_case(rng: &mut Rng, cam: &Intrinsics) -> Option<Case> {
    // Reference plane: normal facing the camera, distance d*.
    let n = loop {
        let n = rng.unit3();
        if n.z > 0.4 {
            break n;
        }
    };
    let d = rng.range(1.0, 6.0);
    // Four reference points: rays through the image, intersected with the plane.
    let mut ref_m = Vec::new();
    for _ in 0..4 {
        let m = Vector3::new(rng.range(-0.18, 0.18), rng.range(-0.18, 0.18), 1.0);
        ref_m.push(m * (d / n.dot(&m)));
    }
    let r_bar = so3::exp(&(rng.unit3() * rng.range(0.05, 2.8)));
    let x_f = Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)) * d * 0.5;
    let cur: Vec<Vector3<f64>> = ref_m.iter().map(|m| r_bar * m + x_f).collect();
    if cur.iter().any(|p| p.z < 0.2 * d) || (x_f / d).norm() < 0.05 {
        return None;
    }
    let ref_px: Vec<Point2<f64>> = ref_m.iter().map(|p| cam.project(p).unwrap()).collect();
    let cur_px: Vec<Point2<f64>> = cur.iter().map(|p| cam.project(p).unwrap()).collect();
    // Keep the point sets well spread (a homography from a near-degenerate quad is not the test).
    let area = |p: &[Point2<f64>]| {
        let mut a = 0.0;
        for i in 0..4 {
            let (q, r) = (p[i], p[(i + 1) % 4]);
            a += q.x * r.y - r.x * q.y;
        }
        a.abs() / 2.0
    };
    if area(&ref_px) < 2000.0 || area(&cur_px) < 2000.0 {
        return None;
    }
    Some(Case { r_bar, x_h: x_f / d, n, ref_px, cur_px })
}

#[test]
fn true_solution_is_a_candidate_and_the_known_normal_picks_it() {
    let cam = Intrinsics::paper();
    let mut rng = Rng::new(2005);
    let (mut done, mut worst, mut two) = (0, 0.0f64, 0);
    while done < 1000 {
        let Some(c) = random_case(&mut rng, &cam) else { continue };
        let prior = Prior {
            normal: Some(nalgebra::Unit::new_normalize(c.n)),
            previous: None,
            normal_fit: homography::NormalFit::None,
            starts: vec![],
        };
        let rec = homography::reconstruct(&cam, &c.ref_px, &c.cur_px, &prior).expect("reconstructs");
        let err = |k: &homography::Candidate| {
            (k.rotation.matrix() - c.r_bar.matrix())
                .abs()
                .max()
                .max((k.translation_over_depth - c.x_h).abs().max())
                .max((k.normal.into_inner() - c.n).abs().max())
        };
        let best = rec.candidates.iter().map(err).fold(f64::INFINITY, f64::min);
        assert!(best < 1e-9, "case {done}: best candidate off by {best}");
        assert!(err(rec.chosen()) < 1e-9, "case {done}: the known normal chose the wrong solution");
        assert!(matches!(rec.choice.reason, ChoiceReason::KnownNormal { .. } | ChoiceReason::Single));
        if rec.candidates.len() == 2 {
            two += 1;
        }
        worst = worst.max(best);
        // α_i = z_i*/z_i (10): from the true geometry.
        done += 1;
    }
    println!("1000 random poses: worst error of the true candidate {worst:.2e}; {two} with two valid solutions");
    // docs/experiments.md: the true solution within 3.5·10⁻¹⁰ (the same poses every run).
    assert!(worst < 4e-10, "worst error of the true candidate {worst:.2e}");
}

#[test]
fn depth_ratios_match_truth() {
    let cam = Intrinsics::paper();
    let mut rng = Rng::new(11);
    let mut done = 0;
    while done < 200 {
        let Some(c) = random_case(&mut rng, &cam) else { continue };
        let rec = homography::reconstruct(
            &cam,
            &c.ref_px,
            &c.cur_px,
            &Prior {
                normal: Some(nalgebra::Unit::new_normalize(c.n)),
                previous: None,
                normal_fit: homography::NormalFit::None,
                starts: vec![],
            },
        )
        .unwrap();
        // Recompute the true depths from the plane: z* = d*/(n·m*) with d* = 1 (x̄_h is x̄_f/d*).
        for (i, p) in c.ref_px.iter().enumerate() {
            let m = cam.ray_from_pixel(p);
            let z_star = 1.0 / c.n.dot(&m);
            let cur = c.r_bar * (m * z_star) + c.x_h;
            let alpha = z_star / cur.z;
            assert!((rec.alphas[i] - alpha).abs() < 1e-9 * alpha.max(1.0), "alpha {i}: {} vs {alpha}", rec.alphas[i]);
        }
        done += 1;
    }
}

#[test]
fn candidates_agree_with_opencv_decompose_homography_mat() {
    let cam = Intrinsics::paper();
    let k = mat3(&cam.matrix());
    let mut rng = Rng::new(77);
    let mut done = 0;
    let mut worst = 0.0f64;
    while done < 1000 {
        let Some(c) = random_case(&mut rng, &cam) else { continue };
        let g = homography::estimate(&c.ref_px, &c.cur_px).unwrap();
        let refn: Vec<Vector3<f64>> = c.ref_px.iter().map(|p| cam.ray_from_pixel(p)).collect();
        let h = homography::euclidean(&g, &cam, &refn).unwrap();
        let ours = homography::decompose(&h, &refn, Vector3::z_axis());
        let mut rs = Vector::<Mat>::new();
        let mut ts = Vector::<Mat>::new();
        let mut ns = Vector::<Mat>::new();
        let solutions = opencv::calib3d::decompose_homography_mat(&mat3(&g), &k, &mut rs, &mut ts, &mut ns).unwrap();
        assert!(solutions >= 1);
        // One or two physically valid candidates always (the true one among them: the test
        // above); none would pass the loop below unchecked.
        assert!((1..=2).contains(&ours.len()), "case {done}: {} candidates", ours.len());
        for cand in &ours {
            // Each of our physically valid candidates is one of OpenCV's (all 4 unfiltered).
            let mut best = f64::INFINITY;
            for j in 0..rs.len() {
                let r = to_mat3(&rs.get(j).unwrap());
                let t = to_vec3(&ts.get(j).unwrap());
                let n = to_vec3(&ns.get(j).unwrap());
                let e = (r - cand.rotation.matrix())
                    .abs()
                    .max()
                    .max((t - cand.translation_over_depth).abs().max())
                    .max((n - cand.normal.into_inner()).abs().max());
                best = best.min(e);
            }
            assert!(best < 1e-6, "case {done}: candidate not among OpenCV's solutions (off by {best})");
            worst = worst.max(best);
        }
        done += 1;
    }
    println!("1000 random poses: worst difference to OpenCV decomposeHomographyMat {worst:.2e}");
    // docs/experiments.md: identical to OpenCV's within 1.4·10⁻⁸ (the same poses every run).
    assert!(worst < 1.6e-8, "worst difference to OpenCV {worst:.2e}");
}
