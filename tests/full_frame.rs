//! The tracker's whole-frame search: decimated as far as the tag's last known size allows, the
//! tag then found again undecimated around where it was found, so that its corners are an
//! undecimated search's — at 1080p on clutter, at the paper's 512², on degraded images; a tag that comes back smaller than it left, too small for
//! the decimated search, is found by the fine looks (the frame in undecimated tiles) within a
//! few frames. (How long a search takes: scripts/fullframe_bench.sh, not a test.)
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

use nalgebra::{Isometry3, Point2};
use vservo::core::target::TagFamily;
use vservo::io::dataset::{current_path, DatasetSpec};
use vservo::sim::render::{Background, RenderSettings, Renderer};
use vservo::sim::Scenario;
use vservo::vision::bitmap::tag_bitmap;
use vservo::vision::detect::{DetectorConfig, TagDetector};
use vservo::vision::tag::{Detection, FoundBy};
use vservo::vision::track::{Tracker, TrackerConfig};

fn detector() -> TagDetector {
    TagDetector::new(DetectorConfig { family: TagFamily::Tag36h11, tag_id: 0, ..Default::default() }).unwrap()
}

/// The paper's scene seen by a camera of `w × h` pixels (the paper's image scaled to the
/// height, widened about its centre), as scripts/bench.sh's clips are.
fn scene(w: u32, h: u32) -> Scenario {
    let paper = Scenario::paper();
    let k = h as f64 / paper.camera.height_px as f64;
    let mut sc = paper.scaled_camera(k);
    sc.camera.u0_px += (w as f64 - sc.camera.width_px as f64) / 2.0;
    sc.camera.width_px = w;
    sc.camera.height_px = h;
    sc
}

fn spec(sc: &Scenario) -> DatasetSpec {
    DatasetSpec {
        scenario: sc.clone(),
        family: TagFamily::Tag36h11,
        tag_id: 0,
        tag_size_m: 0.2,
        fps: 30.0,
        duration_secs: 20.0,
        approach_secs: 2.0,
        board: None,
    }
}

fn renderer(sc: &Scenario, background: Background) -> Renderer {
    Renderer::new(
        sc.camera,
        tag_bitmap(TagFamily::Tag36h11, 0).unwrap(),
        0.2,
        RenderSettings { background, ..Default::default() },
    )
}

fn corners(d: &Detection) -> Option<[Point2<f64>; 4]> {
    match d {
        Detection::Found(t) => Some(t.corners),
        _ => None,
    }
}

#[test]
fn decimated_whole_frame_searches_give_the_undecimated_corners() {
    for (name, w, h, frames, step, want_dec) in
        [("1920×1080 clutter", 1920, 1080, 30, 20, 4.0), ("512×512 clutter", 512, 512, 60, 10, 2.0)]
    {
        let sc = scene(w, h);
        let sp = spec(&sc);
        let mut r = renderer(&sc, Background::Clutter(3));
        // Tracking off: every frame is a whole-frame search.
        let mut tracker = Tracker::new(detector(), TrackerConfig { enabled: false, ..Default::default() });
        let mut full = detector();
        let (mut worst, mut decimations) = (0.0f64, vec![]);
        for k in (0..frames).map(|k| k * step) {
            let t = k as f64 / 30.0;
            let img = r.render(&current_path(&sp, t));
            let tr = tracker.detect(&img, t).unwrap();
            assert_eq!(tr.found_by, FoundBy::Full);
            let (Some(a), Some(b)) = (corners(&tr.detection), corners(&full.detect(&img).unwrap())) else {
                panic!("{name}, frame {k}: tracker {:?}", tr.detection);
            };
            worst = worst.max((0..4).map(|i| (a[i] - b[i]).norm()).fold(0.0, f64::max));
            decimations.push(tr.full_search.unwrap().1);
        }
        println!("{name}: {frames} whole-frame searches at decimation {decimations:?}; corners against undecimated ≤ {worst:.2e} px");
        assert!(worst <= 1e-6, "{name}: {worst} px");
        // The first look at the frame's own (2 at 1080p, 1 at 512²), then as the tag grows.
        assert!(decimations[1..].iter().all(|&d| d >= want_dec - 1.0), "{name}: {decimations:?}");
        assert_eq!(decimations.last(), Some(&want_dec), "{name}");
    }
}

#[test]
fn a_tag_back_smaller_than_it_left_is_found_by_the_fine_looks() {
    let sc = scene(1920, 1080);
    let sp = spec(&sc);
    let mut r = renderer(&sc, Background::Clutter(5));
    let cfg = TrackerConfig::default();
    let mut tracker = Tracker::new(detector(), cfg);
    let mut k = 0usize;
    let mut next = |tracker: &mut Tracker, img: &vservo::vision::image::GrayImage| {
        k += 1;
        tracker.detect(img, k as f64 / 30.0).unwrap()
    };
    // Seen at about 130 px for a few frames...
    let pose = current_path(&sp, 5.0);
    let img = r.render(&pose);
    for _ in 0..3 {
        assert!(corners(&next(&mut tracker, &img).detection).is_some());
    }
    // ...hidden for 10 frames (searched in full at decimation 4)...
    let blank = r.render(&Isometry3::translation(100.0, 0.0, 4.0));
    for _ in 0..10 {
        let tr = next(&mut tracker, &blank);
        assert!(corners(&tr.detection).is_none());
    }
    // ...then back five times as far: about 26 px, which an undecimated search finds.
    let mut far = pose;
    far.translation.vector *= 5.0;
    let small = r.render(&far);
    let truth = corners(&detector().detect(&small).unwrap()).expect("an undecimated search finds the small tag");
    let side = (truth[0] - truth[1]).norm();
    let mut waited = 0;
    let found = loop {
        let tr = next(&mut tracker, &small);
        waited += 1;
        if let Some(c) = corners(&tr.detection) {
            break (c, tr.full_search.unwrap());
        }
        assert!(waited < 30, "not found in {waited} frames");
    };
    println!(
        "a {side:.0} px tag back after a 130 px one: found after {waited} frames, by {:?} at decimation {}",
        found.1 .0, found.1 .1
    );
    assert!((0..4).all(|i| (found.0[i] - truth[i]).norm() <= 0.01));
    // At most the fine looks' cycle (every 3rd miss: the frame at 2, then four tiles), counted
    // from the misses it already had.
    assert!(waited <= 3 * 5, "{waited} frames");
}

/// The corner study's ways of forming an image (blur, sensor noise, JPEG, a Bayer camera,
/// bilinear texture sampling) on 640×480 frames, a tag of about 100 px at random poses: the
/// tracker's whole-frame search, decimated for the size it saw the frame before (3 here),
/// against an undecimated search of the same frame, both against the printed corners'
/// projections: the same, to 0.1 %. (Without the undecimated search around the tag, the decimated quad's
/// corners, blended in where the edge fits are uncertain, gave 0.067 px against 0.059 with noise.)
#[test]
fn decimated_whole_frame_corners_are_as_accurate_on_degraded_images() {
    use vservo::sim::degrade::{bayer, quantise, random_pose, sensor_noise, study_camera, Print, Psf, Sampling};
    let camera = study_camera();
    let (w, h) = (640usize, 480usize);
    let print = Print::tag(tag_bitmap(TagFamily::Tag36h11, 0).unwrap(), 0.2);
    let blur = |s: f64| Psf { sigma_px: s, streak_px: 0.0 };
    let sharp = Psf::default();
    #[rustfmt::skip]
    let cases: [(&str, Sampling, Psf, bool, Option<(f64, f64)>, Option<i32>); 6] = [
        ("sharp", Sampling::Area(8), sharp, false, None, None),
        ("blur σ 1.5", Sampling::Area(8), blur(1.5), false, None, None),
        ("noise", Sampling::Area(8), sharp, false, Some((2000.0, 5.0)), None),
        ("JPEG 70", Sampling::Area(8), sharp, false, None, Some(70)),
        ("blur 0.8, Bayer, noise, JPEG 85", Sampling::Area(8), blur(0.8), true, Some((2000.0, 5.0)), Some(85)),
        ("bilinear texture", Sampling::BilinearTexture, sharp, false, None, None),
    ];
    for (name, sampling, psf, bay, noise, jpeg) in cases {
        let mut rng = vservo::core::rng::Rng::new(7);
        let (mut se_track, mut se_full, mut n, mut decimated) = (0.0, 0.0, 0usize, 0usize);
        // For comparison, the tracking window's corners on the same frame (decimated for the
        // tag as it is, no search again undecimated: the per-frame path stays cheap).
        let (mut se_window, mut n_window) = (0.0, 0usize);
        for _ in 0..16 {
            let pose = random_pose(&mut rng, &camera, 0.2, 100.0, 40f64.to_radians());
            let Some(truth) = print.corners_in_image(&camera, &pose) else { continue };
            let mut buf = print.render(&camera, &pose, sampling);
            psf.apply(&mut buf, w, h);
            if bay {
                bayer(&mut buf, w, h, [0.55, 1.0, 0.75]);
            }
            if let Some((well, read)) = noise {
                sensor_noise(&mut buf, well, read, &mut rng);
            }
            let mut img = quantise(&buf, w, h);
            if let Some(q) = jpeg {
                img = vservo::io::image::jpeg_round_trip(&img, q).unwrap();
            }
            let mut tracker = Tracker::new(detector(), TrackerConfig { enabled: false, ..Default::default() });
            tracker.detect(&img, 0.0).unwrap(); // learns the tag's size
            let tr = tracker.detect(&img, 0.1).unwrap();
            let (Some(a), Some(b)) = (corners(&tr.detection), corners(&detector().detect(&img).unwrap())) else {
                continue;
            };
            decimated += (tr.full_search.unwrap().1 > 1.0) as usize;
            let err = |p: &Point2<f64>| truth.iter().map(|t| (p - t).norm_squared()).fold(f64::INFINITY, f64::min);
            let mut windowed = Tracker::new(detector(), TrackerConfig::default());
            windowed.detect(&img, 0.0).unwrap();
            let tw = windowed.detect(&img, 1.0 / 30.0).unwrap();
            if let (FoundBy::Window, Some(c)) = (tw.found_by, corners(&tw.detection)) {
                se_window += c.iter().map(err).sum::<f64>();
                n_window += 4;
            }
            se_track += a.iter().map(err).sum::<f64>();
            se_full += b.iter().map(err).sum::<f64>();
            n += 4;
        }
        let (rt, rf) = ((se_track / n as f64).sqrt(), (se_full / n as f64).sqrt());
        println!(
            "{name}: {} tags ({decimated} searched decimated): corner RMS {rt:.4} px decimated, {rf:.4} px undecimated; a tracking window's {:.4} px ({} tags)",
            n / 4,
            (se_window / n_window.max(1) as f64).sqrt(),
            n_window / 4
        );
        assert!(n >= 40 && decimated * 4 == n, "{name}: {n} corners, {decimated} decimated");
        assert!(rt <= 1.001 * rf + 1e-6, "{name}: {rt} against {rf}");
    }
}
