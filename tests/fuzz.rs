//! Property-based fuzzing (proptest) of what vservo reads and what it computes from
//! arbitrary corners: the plan, camera-file and timestamps parsers, and homography →
//! decomposition → measure → control on arbitrary corner sets (collinear, coincident, huge,
//! tiny, NaN, ±∞). Properties: never a panic; whatever a call returns as a success is
//! finite (and, for the parsers, usable by what comes next).
//!
//! Case counts are bounded for the suite; `PROPTEST_CASES=N` runs longer (README: how long
//! it ran and what it found).
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::path::PathBuf;
use std::sync::OnceLock;

use nalgebra::Point2;
use proptest::prelude::*;
use proptest::test_runner::Config;
use serde_json::Value;

use vservo::core::geometry::homography::{NormalFit, Prior};
use vservo::io::plan::Plan;
use vservo::run::settings::RunSettings;
use vservo::run::step::Runner;
use vservo::vision::tag::{Detection, TagCorners};

/// The suite's case count, or `PROPTEST_CASES` when set.
fn cases(default: u32) -> Config {
    let n = std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default);
    Config { cases: n, failure_persistence: None, ..Config::default() }
}

/// A small real plan (the first 12 bundled desired images), as JSON text.
fn plan_text() -> &'static str {
    static TEXT: OnceLock<String> = OnceLock::new();
    TEXT.get_or_init(|| {
        let dir = common::out_dir().join("fuzz-plan");
        let desired = common::short_desired(&dir, 12, true);
        let out: PathBuf = dir.join("plan.json");
        common::Bin::vsplan().arg("fit").arg(&desired).arg("-o").arg(&out).ok();
        std::fs::read_to_string(out).unwrap()
    })
}

fn plan() -> &'static Plan {
    static PLAN: OnceLock<Plan> = OnceLock::new();
    PLAN.get_or_init(|| Plan::from_json(plan_text()).expect("the fitted plan parses"))
}

fn settings() -> RunSettings {
    RunSettings::default()
}

/// Every number of a record is finite, and a tracking record has what it should.
fn assert_finite_record(r: &vservo::run::record::FrameRecord) {
    let v = serde_json::to_value(r).unwrap();
    fn walk(v: &Value, path: &str) {
        match v {
            Value::Number(n) => assert!(n.as_f64().is_some_and(f64::is_finite), "{path}: {n}"),
            Value::Array(a) => a.iter().enumerate().for_each(|(i, x)| walk(x, &format!("{path}[{i}]"))),
            Value::Object(o) => o.iter().for_each(|(k, x)| walk(x, &format!("{path}.{k}"))),
            _ => {}
        }
    }
    walk(&v, "record");
    // serde_json writes a non-finite f64 as null: the numeric fields are never null.
    for k in ["time_secs", "dt_secs", "v", "omega", "z1_star_hat", "s1_hat", "desired_corners"] {
        assert!(!v[k].is_null(), "{k} is null (not finite) in {v}");
    }
    if r.status == vservo::run::record::Status::Tracking {
        for k in ["e_v", "e_omega", "g", "corners", "measurement"] {
            assert!(!v[k].is_null(), "{k} is null while tracking: {v}");
        }
    }
}

/// A leaf replacement for the structure-aware plan mutations.
fn leaf() -> impl Strategy<Value = Value> {
    prop_oneof![
        prop::sample::select(vec![0.0, -0.0, -1.0, 1.0, 1e-300, -1e-300, 1e300, -1e300, 1e12, 3.0e7, 0.5])
            .prop_map(|x| serde_json::json!(x)),
        (-1e4f64..1e4).prop_map(|x| serde_json::json!(x)),
        any::<i64>().prop_map(|x| serde_json::json!(x)),
        Just(serde_json::json!(u64::MAX)),
        Just(Value::Null),
        Just(serde_json::json!([])),
        Just(serde_json::json!([1.0])),
        Just(serde_json::json!({})),
        Just(serde_json::json!("")),
        Just(serde_json::json!(true)),
    ]
}

/// Paths to every leaf and every array of a JSON value (JSON pointers).
fn pointers(v: &Value, at: String, out: &mut Vec<String>) {
    match v {
        Value::Array(a) => {
            out.push(at.clone());
            for (i, x) in a.iter().enumerate() {
                pointers(x, format!("{at}/{i}"), out);
            }
        }
        Value::Object(o) => {
            for (k, x) in o {
                pointers(x, format!("{at}/{}", k.replace('~', "~0").replace('/', "~1")), out);
            }
        }
        _ => out.push(at),
    }
}

fn plan_pointers() -> &'static Vec<String> {
    static P: OnceLock<Vec<String>> = OnceLock::new();
    P.get_or_init(|| {
        let v: Value = serde_json::from_str(plan_text()).unwrap();
        let mut out = Vec::new();
        pointers(&v, String::new(), &mut out);
        out
    })
}

/// What vsrun does with a plan it loaded: a runner, and steps on the desired corners,
/// before, inside and past the plan, and on shifted corners.
fn exercise(plan: Plan) {
    let (start, end) = (plan.trajectory.start(), plan.trajectory.end());
    let mut runner = Runner::new(plan.clone(), settings());
    for (k, t) in [start - 1.0, start, 0.5 * (start + end), end, end + 5.0].into_iter().enumerate() {
        let d = plan.trajectory.at(t);
        for x in d.p_ed.iter().chain(d.p_ed_dot.iter()).chain(d.theta_d.iter()).chain(d.theta_d_dot.iter()) {
            assert!(x.is_finite(), "desired at {t}: {d:?}");
        }
        let c = plan.desired_corners(t);
        assert!(c.iter().all(|p| p.x.is_finite() && p.y.is_finite()));
        let shift = k as f64 * 3.0;
        let quad = [c[0], c[1], c[2], c[3]].map(|p| Point2::new(p.x + shift, p.y - shift));
        let (rec, cmd) = runner.step(
            k as u64,
            t,
            &Detection::Found(TagCorners {
                id: plan.tag.id,
                hamming: 0,
                decision_margin: 50.0,
                corners: quad,
                refined: true,
                quality: None,
            }),
        );
        assert!(cmd.v.iter().chain(cmd.omega.iter()).all(|x| x.is_finite()));
        assert_finite_record(&rec);
    }
}

proptest! {
    #![proptest_config(cases(300))]

    /// Structure-aware: one to three leaves or arrays of a real plan replaced.
    #[test]
    fn a_mutated_plan_is_refused_in_words_or_works(edits in prop::collection::vec((any::<prop::sample::Index>(), leaf()), 1..4)) {
        let mut v: Value = serde_json::from_str(plan_text()).unwrap();
        let ptrs = plan_pointers();
        for (i, new) in edits {
            if let Some(slot) = v.pointer_mut(&ptrs[i.index(ptrs.len())]) {
                *slot = new;
            }
        }
        match Plan::from_json(&v.to_string()) {
            Ok(p) => exercise(p),
            Err(e) => {
                let e = e.to_string();
                prop_assert!(!e.is_empty() && !e.contains('\n') || e.starts_with("malformed"), "{e}")
            }
        }
    }

    /// Byte-level: truncated, or bytes overwritten.
    #[test]
    fn a_damaged_plan_file_is_refused_or_works(cut in any::<prop::sample::Index>(), flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..4)) {
        let mut bytes = plan_text().as_bytes().to_vec();
        for (i, b) in flips {
            let k = i.index(bytes.len());
            bytes[k] = b;
        }
        bytes.truncate(cut.index(bytes.len() + 1).max(1));
        if let Ok(text) = std::str::from_utf8(&bytes) {
            if let Ok(p) = Plan::from_json(text) {
                exercise(p);
            }
        }
    }
}

fn camera_field() -> impl Strategy<Value = Value> {
    prop_oneof![
        (-1e4f64..1e4).prop_map(|x| serde_json::json!(x)),
        prop::sample::select(vec![0.0, -1.0, 1e-300, 1e300, 1e7, 1.5707963267948966, 3.14159, 0.1])
            .prop_map(|x| serde_json::json!(x)),
        (0u64..200_000).prop_map(|x| serde_json::json!(x)),
        Just(Value::Null),
        Just(serde_json::json!("512")),
    ]
}

proptest! {
    #![proptest_config(cases(2000))]

    /// Camera files: any mix of field values; a camera that parses gives a finite,
    /// invertible A (52) and projections that round-trip.
    #[test]
    fn a_camera_file_is_refused_or_gives_a_usable_camera(fields in prop::collection::vec(camera_field(), 7), drop in prop::option::of(0usize..7)) {
        let keys = ["fu_px", "fv_px", "u0_px", "v0_px", "skew_angle_rad", "width_px", "height_px"];
        let mut o = serde_json::Map::new();
        for (i, (k, v)) in keys.iter().zip(fields).enumerate() {
            if Some(i) != drop {
                o.insert(k.to_string(), v);
            }
        }
        if let Ok(cam) = vservo::io::camera_file::parse(&Value::Object(o).to_string()).map(|(c, _)| c) {
            let (a, ai) = (cam.matrix(), cam.inverse());
            prop_assert!(a.iter().chain(ai.iter()).all(|x| x.is_finite()));
            prop_assert!(((a * ai) - nalgebra::Matrix3::identity()).abs().max() < 1e-6);
            let p = Point2::new(cam.width_px as f64 * 0.3, cam.height_px as f64 * 0.7);
            let q = cam.pixel_from_normalized(&cam.normalized_from_pixel(&p));
            prop_assert!((p - q).norm() < 1e-6 * (1.0 + p.coords.norm()));
        }
    }

    /// Timestamps: arbitrary lines of digits, signs, names, separators, comments, nan/inf.
    #[test]
    fn timestamps_are_refused_with_a_line_or_increase(text in "([ \t]*([a-z_]{1,6}\\.png[ ,\t]+)?-?[0-9]{0,4}(\\.[0-9]{0,3})?(e-?[0-9]{1,3})?[ \t]*(#[a-z ]*)?\n|nan\n|inf\n|-inf\n|1 2 3\n|\n){0,12}") {
        match vservo::io::source::parse_timestamps(&text) {
            Ok(ts) => {
                prop_assert!(ts.iter().all(|(_, t)| t.is_finite()));
                prop_assert!(ts.windows(2).all(|w| w[1].1 > w[0].1));
            }
            Err(vservo::io::source::TimestampError { line, why }) => {
                prop_assert!(line >= 1 && line <= text.lines().count(), "line {line} of {text:?}");
                prop_assert!(!why.is_empty());
            }
        }
    }
}

/// A coordinate: ordinary, near another, huge, tiny, or not a number at all.
fn coordinate() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -200.0f64..700.0,
        1 => prop::sample::select(vec![0.0, 1e-12, -1e-12, 1e9, -1e9, 1e15, 1e300, -1e300, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MIN_POSITIVE]),
    ]
}

/// Four corners: free, collinear, with coincident points, or a tiny or huge quad.
fn corner_set() -> impl Strategy<Value = [Point2<f64>; 4]> {
    let free = prop::array::uniform4((coordinate(), coordinate())).prop_map(|a| a.map(|(x, y)| Point2::new(x, y)));
    let collinear =
        ((coordinate(), coordinate()), (-10.0f64..10.0, -10.0f64..10.0), prop::array::uniform4(-50.0f64..50.0))
            .prop_map(|((x, y), (dx, dy), s)| s.map(|k| Point2::new(x + k * dx, y + k * dy)));
    let coincident =
        (prop::array::uniform3((coordinate(), coordinate())), 0usize..4, 0usize..4).prop_map(|(a, i, j)| {
            let mut q = [
                Point2::new(a[0].0, a[0].1),
                Point2::new(a[1].0, a[1].1),
                Point2::new(a[2].0, a[2].1),
                Point2::new(a[0].0, a[0].1),
            ];
            q[i] = q[j];
            q
        });
    let scaled = (prop::sample::select(vec![1e-9, 1e-4, 1.0, 1e4, 1e9]), 0.0f64..500.0, 0.0f64..500.0, -0.3f64..0.3)
        .prop_map(|(s, cx, cy, w)| {
            [(-1.0, -1.0), (1.0, -1.0 + w), (1.0, 1.0), (-1.0, 1.0)].map(|(x, y)| Point2::new(cx + s * x, cy + s * y))
        });
    prop_oneof![free, collinear, coincident, scaled]
}

proptest! {
    #![proptest_config(cases(3000))]

    /// Homography → decomposition → measure on arbitrary corners: an error, or finite
    /// outputs with α_1 > 0 and R̄ a rotation.
    #[test]
    fn measure_on_arbitrary_corners_errs_or_is_finite(q in corner_set()) {
        let plan = plan();
        let prior = Prior { normal: Some(plan.reference.n_star), previous: None, normal_fit: NormalFit::Pixels, starts: vec![] };
        if let Ok((m, rec)) = vservo::core::measure::measure(&plan.camera, &plan.reference.corners, &q, &prior, None) {
            prop_assert!(m.alpha1.is_finite() && m.alpha1 > 0.0, "α_1 = {}", m.alpha1);
            prop_assert!(m.theta.iter().all(|x| x.is_finite()) && m.p1_px.x.is_finite() && m.p1_px.y.is_finite());
            let r = m.rotation_bar.matrix();
            prop_assert!((r * r.transpose() - nalgebra::Matrix3::identity()).abs().max() < 1e-6, "R̄ not a rotation: {r}");
            prop_assert!(rec.g.iter().all(|x| x.is_finite()));
            for c in &rec.candidates {
                prop_assert!(c.rotation.matrix().iter().chain(c.translation_over_depth.iter()).chain(c.normal.iter()).all(|x| x.is_finite()));
            }
            prop_assert!(rec.alphas.iter().all(|a| a.is_finite()));
        }
    }

    /// The runner on a sequence of arbitrary detections: never a non-finite command or record.
    #[test]
    fn the_runner_on_arbitrary_corners_commands_finite_velocities(seq in prop::collection::vec(corner_set(), 1..6)) {
        let plan = plan();
        let mut runner = Runner::new(plan.clone(), settings());
        for (k, q) in seq.into_iter().enumerate() {
            let (rec, cmd) = runner.step(k as u64, k as f64 / 30.0, &Detection::Found(TagCorners { id: plan.tag.id, hamming: 0, decision_margin: 50.0, corners: q, refined: true, quality: None }));
            prop_assert!(cmd.v.iter().chain(cmd.omega.iter()).all(|x| x.is_finite()), "{cmd:?}");
            assert_finite_record(&rec);
        }
    }
}

/// What the fuzzers found, kept as regressions: a plan whose last knot is 1e300 (its
/// desired corners were NaN) and a camera with fv = 1e-300 (A⁻¹ overflowed); and what
/// review found beside them: knots closer than 1 µs, a spline whose values were emptied
/// (an index out of bounds in `eval` before plans were checked).
#[test]
fn fuzz_findings_are_refused() {
    let base: Value = serde_json::from_str(plan_text()).unwrap();
    let edit = |ptr: &str, new: Value| {
        let mut v = base.clone();
        *v.pointer_mut(ptr).unwrap_or_else(|| panic!("{ptr}")) = new;
        Plan::from_json(&v.to_string()).map_err(|e| e.to_string())
    };
    let n = base["corners_spline"]["knots"].as_array().unwrap().len();
    let e = edit(&format!("/corners_spline/knots/{}", n - 1), serde_json::json!(1e300)).unwrap_err();
    assert!(e.contains("corners spline: knots"), "{e}");
    let t0 = base["trajectory"]["spline"]["knots"][0].as_f64().unwrap();
    let e = edit("/trajectory/spline/knots/1", serde_json::json!(t0 + 1e-9)).unwrap_err();
    assert!(e.contains("trajectory spline: knots"), "{e}");
    let e = edit("/trajectory/spline/values", serde_json::json!([])).unwrap_err();
    assert!(e.contains("values"), "{e}");
    let e = edit("/camera/fv_px", serde_json::json!(1e-300)).unwrap_err();
    assert!(e.contains("camera: focal lengths"), "{e}");
    let e = vservo::io::camera_file::parse(
        r#"{"fu_px": 1, "fv_px": 1e-300, "u0_px": 0, "v0_px": 0, "width_px": 1, "height_px": 1}"#,
    )
    .unwrap_err();
    assert!(matches!(e, vservo::io::camera_file::CameraFileError::VservoJson(_)), "{e:?}");
    let e = e.to_string();
    assert!(e.contains("focal"), "{e}");
}
