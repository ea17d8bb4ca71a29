//! README's "The core in your own code", run: the plan file and vsrun's runner (its defaults
//! for the plan, lost-tag hold, time-step bounding) on corners from one's own detector, and
//! underneath it the measurement and the fixed-camera law (28)–(31) alone. The suite runs it
//! with the default features off (`cargo test --no-default-features`), so it proves the core
//! builds and works without OpenCV, AprilTag or Rerun.

use vservo::core::control::{Configuration, Estimates, FixedCamera, Gains};
use vservo::core::geometry::homography::Prior;
use vservo::core::measure::measure;
use vservo::io::plan::Plan;
use vservo::run::settings::RunSettings;
use vservo::run::step::{Runner, Status};
use vservo::sim::{Plant, Scenario};
use vservo::vision::tag::{Detection, TagCorners};

#[test]
fn the_readme_runner_tracks_at_30_fps_with_the_core_alone() {
    let sc = Scenario::paper();
    let path = std::env::temp_dir().join(format!("vservo-core-runner-{}.json", std::process::id()));
    vservo::io::plan::projected(&sc, 30.0, 20.0).unwrap().save(&path).unwrap();

    // The README's example: a plan, vsrun's defaults for it, one step a frame.
    let plan = Plan::load(&path).unwrap();
    let settings = RunSettings::for_plan(&plan, Configuration::FixedCamera);
    let mut runner = Runner::new(plan, settings);

    // The robot: the paper's plant, a camera at 30 frames/s whose corners come from "another
    // detector" (exact projections), with frames 100–102 missing (the tag hidden).
    let mut plant = Plant::new(sc.initial, Configuration::FixedCamera);
    let fps = 30.0;
    let (mut first, mut last, mut lost) = (f64::NAN, 0.0, 0);
    for frame in 0..=(20.0 * fps) as u64 {
        let t = frame as f64 / fps;
        let detection = match sc.project(&plant.cam_from_target) {
            Some(p) if !(100..103).contains(&frame) => Detection::Found(TagCorners::new(0, [p[0], p[1], p[2], p[3]])),
            _ => Detection::NotFound { others: 0 },
        };
        let (record, command) = runner.step(frame, t, &detection);
        lost += (record.status == Status::Lost) as u32;
        for _ in 0..10 {
            plant.step(&command.v, &command.omega, 1.0 / (10.0 * fps));
        }
        let e = command.e_v.fixed_rows::<2>(0).norm();
        if frame == 0 {
            first = e;
        }
        last = e;
    }
    let _ = std::fs::remove_file(&path);
    assert_eq!(lost, 3, "the three hidden frames are lost, no other");
    assert!(first > 50.0, "e_v(0) = {first} px");
    println!("the runner at 30 fps: ‖e_v(u,v)‖ {first:.2} px at 0 s, {last:.5} px at 20 s");
    // docs/architecture.md: from 227 px to 0.012 px in 20 s (0.50 px before the hold correction
    // and the adaptation gate). Exact arithmetic on exact corners, the same every run: held to
    // the figures' rounding.
    assert!((first - 227.0).abs() < 0.5, "‖e_v(u,v)‖ at 0 s = {first} px");
    assert!((last - 0.012).abs() < 0.0006, "‖e_v(u,v)‖ at 20 s = {last} px");
    assert!(runner.estimates.z1_star > 0.0);
}

#[test]
fn the_readme_loop_converges_with_the_core_alone() {
    let sc = Scenario::paper();
    let path = std::env::temp_dir().join(format!("vservo-core-example-{}.json", std::process::id()));
    vservo::io::plan::projected(&sc, 30.0, 20.0).unwrap().save(&path).unwrap();

    // The README's example: a plan from a file, a law, estimates; one step per frame.
    let plan = Plan::load(&path).unwrap();
    let law =
        FixedCamera { camera: plan.camera.clone(), gains: Gains::paper_noise_free(), r_star: plan.reference.r_star };
    let mut estimates = Estimates::default();
    let prior = Prior { normal: Some(plan.reference.n_star), ..Default::default() };

    // The robot: the paper's plant from its initial pose (54)–(55), seen exactly.
    let mut plant = Plant::new(sc.initial, Configuration::FixedCamera);
    let dt = 1e-3;
    let (mut first, mut last) = (0.0, 0.0);
    for k in 0..=20_000 {
        let t = k as f64 * dt;
        let corners = sc.project(&plant.cam_from_target).expect("the target stays in view");
        let (m, _) = measure(&plan.camera, &plan.reference.corners, &corners, &prior, None).unwrap();
        let command = law.step(&mut estimates, &m, &plan.trajectory.at(t), dt);
        plant.step(&command.v, &command.omega, dt);
        let e = command.e_v.fixed_rows::<2>(0).norm();
        if k == 0 {
            first = e;
        }
        last = e;
    }
    let _ = std::fs::remove_file(&path);
    // The paper's loop: docs/architecture.md, 227 px at the start, 0.092 px after 20 s (on the
    // plan's splines fitted to desired corners at 30 Hz; held to the figure's rounding).
    println!("the bare law at 1 kHz: ‖e_v(u,v)‖ {first:.2} px at 0 s, {last:.5} px at 20 s");
    assert!((first - 227.0).abs() < 0.5, "e_v(0) = {first} px");
    assert!((last - 0.092).abs() < 0.001, "‖e_v(u,v)‖ at 20 s = {last} px");
    assert!(estimates.z1_star > 0.0, "ẑ_1* learnt nothing: {}", estimates.z1_star);
}
