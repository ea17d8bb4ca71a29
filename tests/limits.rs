//! Command limits a robot can take: speed, acceleration, a soft start, each
//! validated; and the initial estimate ẑ_1*(0) from the plan's reference depth.

mod common;

use common::Bin;

fn run(extra: &[&str]) -> (Vec<serde_json::Value>, String) {
    let dir = common::out_dir().join("limits");
    std::fs::create_dir_all(&dir).unwrap();
    let jsonl = dir.join(format!("{}.jsonl", extra.join("_").replace(['-', '.'], "")));
    let err = Bin::vsrun()
        .plan(common::fit_plan())
        .args(["--synthetic", "--duration", "3"])
        .jsonl(&jsonl)
        .args(extra)
        .ok()
        .stderr;
    let recs = common::records(&jsonl);
    assert_eq!(recs.len(), 91, "{extra:?}: 3 s at 30 frames/s");
    (recs, err)
}

fn vec3(v: &serde_json::Value) -> nalgebra::Vector3<f64> {
    let a = v.as_array().unwrap();
    nalgebra::Vector3::new(a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap())
}

/// The largest change of v and ω between tracked frames, per unit time (a lost tag commands
/// zero at once, by design).
fn worst_rates(recs: &[serde_json::Value]) -> (f64, f64) {
    let mut w = (0.0f64, 0.0f64);
    for p in recs.windows(2).filter(|p| p[1]["status"] == "tracking") {
        let dt = p[1]["dt_secs"].as_f64().unwrap();
        w.0 = w.0.max((vec3(&p[1]["v"]) - vec3(&p[0]["v"])).norm() / dt);
        w.1 = w.1.max((vec3(&p[1]["omega"]) - vec3(&p[0]["omega"])).norm() / dt);
    }
    w
}

/// The limit vsrun's opening line says for `what` ("‖v̇‖" or "‖ω̇‖"), if any.
fn said_limit(err: &str, what: &str) -> Option<f64> {
    let line = err.lines().find(|l| l.contains("command's acceleration limited to"))?;
    line.split(what).nth(1)?.split_whitespace().next()?.parse().ok()
}

#[test]
fn the_default_limits_follow_the_scene_and_bound_the_command() {
    let (free, _) = run(&["--a-max", "inf", "--alpha-max", "inf"]);
    let (auto, err) = run(&[]);
    let (a_max, alpha_max) = (said_limit(&err, "‖v̇‖").unwrap(), said_limit(&err, "‖ω̇‖").unwrap());
    // The bundled plan: z_1* ≈ 4 m, 512² at f 1268 px (the image's corner at 0.29 f): z reach/τ_v², π/τ_ω²
    // (docs/equations.md: 12.7 m/s², 6.41 rad/s²).
    common::holds("the bundled plan's a_max, m/s²", a_max, "12.7", 0.01);
    common::holds("the bundled plan's α_max, rad/s²", alpha_max, "6.41", 0.01);
    assert!((alpha_max - std::f64::consts::PI / 0.49).abs() < 1e-3, "{err}");
    // (The line says them to 3 decimals.)
    let (a, alpha) = worst_rates(&auto);
    assert!(a <= a_max + 1e-3 && alpha <= alpha_max + 1e-3, "{a} {alpha} against {a_max} {alpha_max}");
    // From rest the first command is within a_max·dt of zero; without the limits it is a step far above.
    let dt0 = auto[0]["dt_secs"].as_f64().unwrap();
    let (v0, w0) = (vec3(&free[0]["v"]).norm(), vec3(&free[0]["omega"]).norm());
    assert!(v0 > 2.0 * a_max * dt0 && w0 > 2.0 * alpha_max * dt0, "free start {v0} m/s, {w0} rad/s");
    assert!(vec3(&auto[0]["v"]).norm() <= (a_max + 1e-3) * dt0);
    assert!(vec3(&auto[0]["omega"]).norm() <= (alpha_max + 1e-3) * dt0);
    // Ramped over a few frames, the start converges as fast: within 1 % of the free run's error at 3 s.
    let last = |r: &[serde_json::Value]| vec3(&r.last().unwrap()["e_v"]).xy().norm();
    assert!(
        last(&auto) < 1.0 && (last(&auto) - last(&free)).abs() < 0.01 * last(&free) + 0.05,
        "{} {}",
        last(&auto),
        last(&free)
    );
    // Given gains: the paper's law as written, no limits unless asked.
    let (_, err) = run(&["--gains", "paper59"]);
    assert!(said_limit(&err, "‖v̇‖").is_none() && err.contains("‖v̇‖ none"), "{err}");
}

#[test]
fn acceleration_limits_and_the_soft_start_bound_the_command() {
    let (free, _) = run(&["--a-max", "inf", "--alpha-max", "inf"]);
    let (a_free, alpha_free) = worst_rates(&free);
    // The paper's start is a step: far above what the limits below allow.
    assert!(a_free > 2.0 && alpha_free > 1.0, "{a_free} {alpha_free}");
    let (lim, _) = run(&["--a-max", "1.5", "--alpha-max", "0.5"]);
    let (a, alpha) = worst_rates(&lim);
    // From rest: the first command is also within a_max · dt of zero.
    let dt0 = lim[0]["dt_secs"].as_f64().unwrap();
    assert!(vec3(&lim[0]["v"]).norm() <= 1.5 * dt0 + 1e-12);
    assert!(a <= 1.5 + 1e-9 && alpha <= 0.5 + 1e-9, "{a} {alpha}");
    assert!(lim.iter().filter(|r| r["status"] == "tracking").count() > 20, "too few tracked frames to judge");
    let (soft, _) = run(&["--soft-start", "1"]);
    assert_eq!(vec3(&soft[0]["v"]).norm(), 0.0, "the ramp starts at zero");
    // One frame in (the plant has barely moved either way): a thirtieth of the law's command.
    let n0 = vec3(&free[1]["v"]).norm();
    let n = vec3(&soft[1]["v"]).norm();
    assert!(n > 0.0 && n < 0.1 * n0, "one frame up the ramp: {n} against {n0}");
}

#[test]
fn limits_that_make_no_sense_are_bad_input() {
    for (flag, v) in [
        ("--v-max", "-0.01"),
        ("--omega-max", "nan"),
        ("--a-max", "0"),
        ("--alpha-max", "-1"),
        ("--soft-start", "-1"),
        ("--z1-star0", "inf"),
        ("--stall-timeout", "0"),
        ("--stall-timeout", "nan"),
    ] {
        let err = Bin::vsrun().plan(common::fit_plan()).args(["--synthetic", flag, v]).exits(2).stderr;
        assert!(err.contains(flag) && err.lines().count() == 1, "{flag} {v}: {err}");
    }
}

#[test]
fn the_initial_depth_estimate_comes_from_the_plan_and_says_so() {
    let plan: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(common::fit_plan()).unwrap()).unwrap();
    let plan: vservo::io::plan::Plan = serde_json::from_value(plan).unwrap();
    let z = plan.reference_depth().unwrap();
    // The paper's scene: the tag some 4 m away.
    assert!((3.0..5.0).contains(&z), "{z}");
    let (recs, err) = run(&[]);
    let first = &recs[0]["initial_estimates"];
    assert!((first["z1_star"].as_f64().unwrap() - z).abs() < 1e-12);
    assert!(first["from"].as_str().unwrap().contains("reference depth"));
    assert!(recs[1].get("initial_estimates").is_none());
    assert!(err.contains("ẑ_1*(0) = ") && err.contains("the plan's reference depth"), "{err}");
    let (recs, err) = run(&["--z1-star0", "0"]);
    assert_eq!(recs[0]["initial_estimates"]["z1_star"], 0.0);
    assert!(err.contains("--z1-star0 0"), "{err}");
}

/// A scene and its copy scaled by ½ (every position, velocity and the tag) look the same to
/// the camera; with the gains from time constants and the estimates from the plan, the loop
/// runs the same in pixels and commands half the velocity (docs/equations.md).
#[test]
fn a_scene_and_its_scaled_copy_give_the_same_error_history() {
    let dir = common::out_dir().join("scaled");
    let run = |depth: &str, tag: &str, features: &str| -> Vec<serde_json::Value> {
        let d = dir.join(format!("{depth}-{tag}"));
        Bin::vsbench().arg("scene").arg(&d).args(["--size", "640x480", "--depth", depth, "--tag", tag]).ok();
        let start = std::fs::read_to_string(d.join("start.txt")).unwrap();
        let jsonl = d.join(format!("{features}.jsonl"));
        Bin::vsrun()
            .plan(d.join("plan.json"))
            .args(["--synthetic", "--duration", "6", "--features", features, "--start-pose", start.trim()])
            .jsonl(&jsonl)
            .ok();
        common::records(&jsonl)
    };
    for features in ["ideal", "images"] {
        let (a, b) = (run("3.7", "0.2", features), run("1.85", "0.1", features));
        assert_eq!(a.len(), b.len());
        assert!(a.len() >= 181, "{features}: 6 s at 30 frames/s or more, {} records", a.len());
        let (mut ev, mut v) = (0.0f64, 0.0f64);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x["status"], y["status"]);
            if x["status"] != "tracking" {
                continue;
            }
            ev = ev.max((vec3(&x["e_v"]) - vec3(&y["e_v"])).norm());
            v = v.max((vec3(&x["v"]) * 0.5 - vec3(&y["v"])).norm() / vec3(&x["v"]).norm().max(1e-3));
        }
        // The same history to rounding, with images too (docs/equations.md: exactly, under a
        // pure scaling of the scene; measured 0 px and 2·10⁻¹⁶).
        assert!(ev <= 1e-9 && v <= 1e-9, "{features}: e_v differs by {ev} px, v (relative, halved) by {v}");
        println!("scaled copy, {features}: e_v within {ev:e} px, v/2 within {v:e} (relative)");
    }
}

/// The hold between frames (core::hold): at 30 frames/s the command corrected for the twist
/// it is held as tracks several times closer than the continuous-time law as written
/// (`--hold none`), in both configurations and for a twist in the camera's axes (spatial).
/// On the study's paper scene (`vsbench scene`, 640×480, from the paper's start scaled) with
/// vsrun's defaults: the rows of `scripts/gains_study.sh` that docs/experiments.md gives.
#[test]
fn the_command_corrected_for_the_hold_tracks_closer_at_30_fps() {
    let d = common::out_dir().join("hold-scene");
    Bin::vsbench().arg("scene").arg(&d).args(["--size", "640x480", "--depth", "3.7", "--tag", "0.2"]).ok();
    let start = std::fs::read_to_string(d.join("start.txt")).unwrap();
    // Truth over 10–20 s: RMS and worst of |e_v(u,v)| (px) and |e_ω| (°).
    let truth = |name: &str, args: &[&str]| -> [f64; 4] {
        let jsonl = d.join(format!("{name}.jsonl"));
        let err = Bin::vsrun()
            .plan(d.join("plan.json"))
            .args(["--synthetic", "--duration", "20", "--start-pose", start.trim()])
            .jsonl(&jsonl)
            .args(args)
            .ok()
            .stderr;
        let said = if args.contains(&"none") { "hold none" } else { "hold " };
        assert!(err.contains(said), "vsrun says its hold: {err}");
        let e: Vec<(f64, f64)> = common::records(&jsonl)
            .into_iter()
            .filter(|r| r["time_secs"].as_f64().unwrap() >= 10.0)
            .map(|r| {
                assert_eq!(r["status"], "tracking", "{name}: {r}");
                let (v, w) = (vec3(&r["truth"]["e_v"]), vec3(&r["truth"]["e_omega"]));
                (v.x.hypot(v.y), w.norm().to_degrees())
            })
            .collect();
        assert_eq!(e.len(), 301, "{name}: 10–20 s at 30 frames/s");
        let rms = |f: fn(&(f64, f64)) -> f64| (e.iter().map(|x| f(x).powi(2)).sum::<f64>() / e.len() as f64).sqrt();
        let worst = |f: fn(&(f64, f64)) -> f64| e.iter().map(f).fold(0.0, f64::max);
        [rms(|x| x.0), worst(|x| x.0), rms(|x| x.1), worst(|x| x.1)]
    };
    // docs/experiments.md, "Any scene without tuning": tag 0.2 m at 3.7 m, 640×480, e_v RMS /
    // worst (px), e_ω RMS / worst (°); the same every run (to the last digit, or 5 %).
    let doc = [("fixed", ["0.009", "0.023", "0.007", "0.017"]), ("in-hand", ["0.010", "0.027", "0.006", "0.014"])];
    for (name, args) in [
        ("fixed", &[][..]),
        ("in-hand", &["--config", "camera-in-hand"][..]),
        ("camera-frame", &["--command-frame", "camera"][..]),
    ] {
        let held = truth(name, args);
        let plain = truth(&format!("{name}-none"), &[args, &["--hold", "none"]].concat());
        println!(
            "{name}: truth e_v RMS over 10–20 s {:.3} px corrected for the hold, {:.3} px as written; {held:?} {plain:?}",
            held[0], plain[0]
        );
        assert!(
            held[0] < 0.3 * plain[0] && held[0] < 0.15,
            "{name}: {} px against {} px uncorrected",
            held[0],
            plain[0]
        );
        // docs/equations.md, "The hold between frames": as written → corrected.
        let (written, corrected) = match name {
            "fixed" => ("0.208", "0.009"),
            "in-hand" => ("0.199", "0.010"),
            _ => ("0.035", "0.010"),
        };
        common::holds(&format!("{name}: as written, e_v RMS px"), plain[0], written, 0.05);
        common::holds(&format!("{name}: corrected, e_v RMS px"), held[0], corrected, 0.05);
        if let Some((_, cells)) = doc.iter().find(|(n, _)| *n == name) {
            for (k, (value, cell)) in held.iter().zip(cells).enumerate() {
                common::holds(&format!("{name}, column {k}"), *value, cell, 0.05);
            }
        }
    }
}
