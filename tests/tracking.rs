//! The tracking detector on real rendered pixels and real libapriltag: along the bundled
//! dataset's current path (the paper's scenario), the tag is found in the predicted window
//! nearly every frame, and wherever both find it, the window's corners agree with a
//! full-frame search to 0.01 px — at the paper's scale, on clutter, and for a large tag
//! decimated in its window. A tag that appears, or comes back after being hidden, is found
//! in the first frame it is fully visible.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

use nalgebra::{Isometry3, Point2};
use vservo::core::target::TagFamily;
use vservo::io::dataset::{current_path, DatasetSpec};
use vservo::sim::render::{Background, RenderSettings, Renderer};
use vservo::sim::Scenario;
use vservo::vision::bitmap::tag_bitmap;
use vservo::vision::detect::{DetectorConfig, TagDetector};
use vservo::vision::image::GrayImage;
use vservo::vision::tag::Detection;
use vservo::vision::tag::FoundBy;
use vservo::vision::track::{Tracker, TrackerConfig};

fn spec(sc: Scenario) -> DatasetSpec {
    DatasetSpec {
        scenario: sc,
        family: TagFamily::Tag36h11,
        tag_id: 0,
        tag_size_m: 0.2,
        fps: 30.0,
        duration_secs: 20.0,
        approach_secs: 2.0,
        board: None,
    }
}

fn detector() -> TagDetector {
    TagDetector::new(DetectorConfig { family: TagFamily::Tag36h11, tag_id: 0, ..Default::default() }).unwrap()
}

fn corners(d: &Detection) -> Option<[Point2<f64>; 4]> {
    match d {
        Detection::Found(t) => Some(t.corners),
        _ => None,
    }
}

/// Runs the tracker along the current path (every `step`-th frame of 30 fps), comparing with
/// a full-frame search each frame. Returns (frames found by window, frames, worst corner
/// difference in px, the largest window decimation).
fn along_the_path(sc: Scenario, background: Background, frames: usize, step: usize) -> (usize, usize, f64, f32) {
    let sp = spec(sc.clone());
    let mut r = Renderer::new(
        sc.camera,
        tag_bitmap(TagFamily::Tag36h11, 0).unwrap(),
        0.2,
        RenderSettings { background, ..Default::default() },
    );
    let mut tracker = Tracker::new(detector(), TrackerConfig::default());
    let mut full = detector();
    let (mut by_window, mut worst, mut max_dec) = (0, 0.0f64, 1.0f32);
    for k in (0..frames).map(|k| k * step) {
        let t = k as f64 / 30.0;
        let img = r.render(&current_path(&sp, t));
        let tr = tracker.detect(&img, t).unwrap();
        let f = full.detect(&img).unwrap();
        let (Some(a), Some(b)) = (corners(&tr.detection), corners(&f)) else {
            panic!("frame {k}: tracker {:?}, full {:?}", tr.detection, f);
        };
        if tr.found_by == FoundBy::Window {
            by_window += 1;
            max_dec = max_dec.max(tr.decimation);
            let d = (0..4).map(|i| (a[i] - b[i]).norm()).fold(0.0, f64::max);
            worst = worst.max(d);
        }
    }
    (by_window, frames, worst, max_dec)
}

#[test]
fn window_and_full_frame_corners_agree_along_the_path() {
    // docs/experiments.md: found in the window in 149 of 150 frames on texture and on clutter,
    // 38 of 40 with the ×4 camera (windows decimated up to 4×); window and full-frame corners
    // agree within 0.004 px. Seeded renders, the same every run.
    for (name, sc, bg, frames, step, want_dec, want_w) in [
        ("paper scale, texture", Scenario::paper(), Background::Texture, 150, 4, 1.0, 149),
        ("paper scale, clutter", Scenario::paper(), Background::Clutter(3), 150, 4, 1.0, 149),
        (
            "x4 camera (decimated windows)",
            Scenario::paper().scaled_camera(4.0),
            Background::Plain(150),
            40,
            15,
            2.0,
            38,
        ),
    ] {
        let (w, n, worst, dec) = along_the_path(sc, bg, frames, step);
        println!("tracking {name}: {w} of {n} frames found in the window, window vs full frame ≤ {worst:.2e} px, decimation up to {dec}");
        assert_eq!(w, want_w, "{name}: {w} of {n} frames in the window");
        assert!(worst < 0.0045, "{name}: window and full-frame corners differ by {worst} px");
        assert!(dec >= want_dec, "{name}: decimation {dec}");
    }
}

#[test]
fn a_tag_that_appears_or_comes_back_is_found_in_its_first_visible_frame() {
    let sc = Scenario::paper();
    let sp = spec(sc.clone());
    let mut r = Renderer::new(
        sc.camera,
        tag_bitmap(TagFamily::Tag36h11, 0).unwrap(),
        0.2,
        RenderSettings { background: Background::Texture, ..Default::default() },
    );
    let blank = {
        // The same background with the tag far outside the view: nothing to find.
        let away = Isometry3::translation(100.0, 0.0, 4.0);
        r.render(&away)
    };
    let mut tracker = Tracker::new(detector(), TrackerConfig::default());
    let frame = |r: &mut Renderer, k: usize| -> GrayImage { r.render(&current_path(&sp, k as f64 / 30.0)) };
    let mut k = 0;
    for _ in 0..5 {
        assert!(corners(&tracker.detect(&blank, k as f64 / 30.0).unwrap().detection).is_none());
        k += 1;
    }
    // Appears at frame 5: found at once (full frame while lost), then tracked in windows.
    for j in 0..10 {
        let tr = tracker.detect(&frame(&mut r, k), k as f64 / 30.0).unwrap();
        assert!(corners(&tr.detection).is_some(), "frame {k} (visible for {j} frames): {:?}", tr.detection);
        assert_eq!(tr.found_by, if j == 0 { FoundBy::Full } else { FoundBy::Window }, "frame {k}");
        k += 1;
    }
    // Hidden for 20 frames while it moves on, then back elsewhere: found in that frame.
    for _ in 0..20 {
        let tr = tracker.detect(&blank, k as f64 / 30.0).unwrap();
        assert!(corners(&tr.detection).is_none());
        k += 1;
    }
    let tr = tracker.detect(&frame(&mut r, k + 60), (k + 60) as f64 / 30.0).unwrap();
    assert!(corners(&tr.detection).is_some(), "back after hiding: {:?}", tr.detection);
    assert_eq!(tr.found_by, FoundBy::Full);
}

#[test]
fn a_window_that_misses_falls_back_to_the_full_frame_in_the_same_frame() {
    let sc = Scenario::paper();
    let sp = spec(sc.clone());
    let mut r = Renderer::new(
        sc.camera,
        tag_bitmap(TagFamily::Tag36h11, 0).unwrap(),
        0.2,
        RenderSettings { background: Background::Texture, ..Default::default() },
    );
    let mut tracker = Tracker::new(detector(), TrackerConfig::default());
    tracker.detect(&r.render(&current_path(&sp, 0.0)), 0.0).unwrap();
    tracker.detect(&r.render(&current_path(&sp, 1.0 / 30.0)), 1.0 / 30.0).unwrap();
    // The tag jumps far from where it is predicted (a 4 s jump in one frame period).
    let tr = tracker.detect(&r.render(&current_path(&sp, 4.0)), 2.0 / 30.0).unwrap();
    let far = sc.project(&current_path(&sp, 4.0)).unwrap();
    let c = corners(&tr.detection).expect("found by the full-frame fallback");
    assert!((c[0] - far[0]).norm() < 1.0);
    assert_eq!((tr.found_by, tr.fallback), (FoundBy::Full, Some(vservo::vision::tag::Fallback::NotFound)));
    assert!(tr.window.is_some());
}
