//! Boards of several tags (the paper's footnote 1): a 2×2 board of the single tag's overall
//! size (0.2 m), rendered along the paper's trajectory, fitted with `vsplan fit --board`,
//! run on its video and in the synthetic loop; tracking goes on while one tag is seen.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::Bin;
use nalgebra::Point2;
use vservo::io::plan::Plan;
use vservo::run::settings::RunSettings;
use vservo::run::step::Runner;
use vservo::vision::tag::TagCorners;

/// A 2×2 board of 0.2 m overall (tags of 16/18 × 0.1 m, two cells apart), its dataset at
/// `fps`, and the plan fitted from it.
fn board_plan(dir: &Path, fps: &str) -> (PathBuf, PathBuf) {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    let board = dir.join("board.json");
    Bin::vsplan().args(["board", "2x2", "--tag-size", &format!("{}", 0.2 * 8.0 / 18.0), "-o"]).arg(&board).ok();
    Bin::vsplan()
        .arg("dataset")
        .arg(dir.join("ds"))
        .args(["--fps", fps, "--duration", "20", "--board"])
        .arg(&board)
        .ok();
    let plan = dir.join("plan.json");
    Bin::vsplan().arg("fit").arg(dir.join("ds/desired")).arg("--board").arg(&board).arg("-o").arg(&plan).ok();
    (plan, dir.join("ds"))
}

fn figures(ds: &Path, plan: &Path, run: &Path) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/lens_figures.py");
    let o = Command::new("python3").arg(script).arg(ds).arg(plan).arg(run).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn a_board_fits_runs_and_beats_one_tag_of_its_size() {
    let dir = common::out_dir().join("board");
    let (plan, ds) = board_plan(&dir, "5");
    let p = Plan::load(&plan).unwrap();
    let board = p.board.as_ref().expect("the plan keeps its board");
    assert_eq!(p.reference.corners.len(), 16);
    assert_eq!(p.samples.len(), 101);
    assert!(p.samples.iter().all(|s| s.corners.len() == 16));
    assert_eq!(p.tag.id, board.tags[0].id);
    // On its video: every frame with all four tags.
    let run = dir.join("video.jsonl");
    Bin::vsrun().plan(&plan).arg("--video").arg(ds.join("current.mp4")).jsonl(&run).ok();
    let recs = common::records(&run);
    assert_eq!(recs.len(), 101, "one record per frame of the 20 s video at 5 frames/s");
    assert!(
        recs.iter().all(|r| r["status"] == "tracking" && r["tags_used"] == serde_json::json!([0, 1, 2, 3])),
        "{}",
        recs[0]
    );
    assert_eq!(recs[0]["corners"].as_array().unwrap().len(), 16);
    let with_board = figures(&ds, &plan, &run);
    // One tag of the board's overall size, same trajectory, same rate.
    let single = dir.join("single");
    Bin::vsplan().arg("dataset").arg(&single).args(["--fps", "5", "--duration", "20"]).ok();
    let splan = dir.join("single.plan.json");
    Bin::vsplan().arg("fit").arg(single.join("desired")).arg("-o").arg(&splan).ok();
    let srun = dir.join("single.jsonl");
    Bin::vsrun().plan(&splan).arg("--video").arg(single.join("current.mp4")).jsonl(&srun).ok();
    let one_tag = figures(&single, &splan, &srun);
    println!("2×2 board: {with_board}\none tag:   {one_tag}");
    let m = |f: &serde_json::Value, k: &str| f[k][0].as_f64().unwrap();
    // More points, a better homography: R̄ (the noisiest) better with the board. Θ_d: since
    // the known-normal fit is made in pixels the one tag's samples are as good (0.084° against
    // the board's 0.100° of four 28 px tags, median); the board stays within 1.3×.
    assert!(
        m(&with_board, "rotation_bar_deg") < m(&one_tag, "rotation_bar_deg"),
        "R̄: board {with_board} vs one tag {one_tag}"
    );
    assert!(
        m(&with_board, "theta_d_deg") < 1.3 * m(&one_tag, "theta_d_deg"),
        "Θ_d: board {with_board} vs one tag {one_tag}"
    );

    // The synthetic loop through the board's images, and the noise case with ideal features.
    let syn = dir.join("synthetic.jsonl");
    let o = Bin::vsrun().plan(&plan).args(["--synthetic", "--duration", "6"]).jsonl(&syn).ok();
    println!("{}", o.stderr.trim());
    let recs = common::records(&syn);
    assert_eq!(recs.len(), 181, "6 s at 30 frames/s");
    let last = recs.last().unwrap();
    let ev = last["truth"]["e_v"][0].as_f64().unwrap().hypot(last["truth"]["e_v"][1].as_f64().unwrap());
    assert!(ev < 3.0 && last["status"] == "tracking", "{last}");
    // The board is tracked in a window after the first frame's full-frame search, every
    // tag of it in the window.
    let windowed = recs.iter().filter(|r| r["found_by"] == "window").count();
    assert!(
        recs[0]["found_by"] == "full" && windowed + 2 >= recs.len(),
        "{windowed} of {} frames in the window",
        recs.len()
    );
    assert!(recs
        .iter()
        .filter(|r| r["found_by"] == "window")
        .all(|r| r["tags_used"].as_array().map(|a| a.len()) == Some(4) && r["window"].is_array()));
}

#[test]
fn tracking_goes_on_while_one_tag_is_seen() {
    let dir = common::out_dir().join("board-occlusion");
    let (plan, _) = board_plan(&dir, "2");
    let plan = Plan::load(&plan).unwrap();
    let board = plan.board.clone().unwrap();
    let sc = plan.scenario(0.01).unwrap();
    let settings = RunSettings::default();
    // The exact projections of every tag at a pose off the desired one.
    let t = 6.0;
    let pose = sc.desired_pose(t)
        * nalgebra::Isometry3::new(nalgebra::Vector3::new(0.02, -0.01, 0.03), nalgebra::Vector3::new(0.05, -0.03, 0.1));
    let px = sc.project(&pose).unwrap();
    let tags: Vec<TagCorners> = board
        .tags
        .iter()
        .zip(px.chunks(4))
        .map(|(b, c)| TagCorners {
            id: b.id,
            hamming: 0,
            decision_margin: 100.0,
            corners: [c[0], c[1], c[2], c[3]],
            refined: true,
            quality: None,
        })
        .collect();
    let (all, _) = Runner::new(plan.clone(), settings.clone()).step_tags(0, t, &tags);
    assert_eq!(all.status, vservo::run::record::Status::Tracking);
    for keep in [vec![3usize], vec![1, 2], vec![0]] {
        let seen: Vec<TagCorners> = keep.iter().map(|&k| tags[k].clone()).collect();
        let (r, _) = Runner::new(plan.clone(), settings.clone()).step_tags(0, t, &seen);
        assert_eq!(r.status, vservo::run::record::Status::Tracking, "{keep:?}: {:?}", r.reason);
        assert_eq!(r.tags_used.as_deref(), Some(&keep.iter().map(|&k| board.tags[k].id).collect::<Vec<_>>()[..]));
        // The hidden tags' corners completed to where they are, and the same errors.
        let c = r.corners.as_ref().unwrap();
        assert_eq!(c.len(), 16, "{keep:?}: every corner of the board");
        let worst = c.iter().zip(&px).map(|(a, b): (&Point2<f64>, &Point2<f64>)| (a - b).norm()).fold(0.0, f64::max);
        assert!(worst < 1e-6, "{keep:?}: completed corners off by {worst} px");
        assert!(
            (r.e_v.unwrap() - all.e_v.unwrap()).norm() < 1e-6
                && (r.e_omega.unwrap() - all.e_omega.unwrap()).norm() < 1e-6,
            "{keep:?}"
        );
    }
    // No tag of the board: lost, with the reason.
    let other = TagCorners { id: 77, ..tags[0].clone() };
    let (r, _) = Runner::new(plan, settings).step_tags(0, t, &[other]);
    assert_eq!(r.status, vservo::run::record::Status::Lost);
    assert!(r.reason.unwrap().contains("no tag of the board"));
}

#[test]
fn boards_the_renderer_cannot_draw_are_refused() {
    use vservo::core::board::Board;
    use vservo::core::target::TagFamily;
    use vservo::vision::bitmap::board_bitmap;
    let ok = Board::grid(TagFamily::Tag36h11, 2, 3, 0.08, 0.02, 0);
    let (bm, size) = board_bitmap(&ok).unwrap();
    assert_eq!(bm.total_width, bm.width_at_border + 2);
    assert!((size - 0.01 * bm.width_at_border as f64).abs() < 1e-12);
    // Tag 0 (top left) as the bitmap holds it: its own border square, cell for cell.
    let tag0 = vservo::vision::bitmap::tag_bitmap(TagFamily::Tag36h11, 0).unwrap();
    let w = bm.total_width as usize;
    let row0 = (w - 2 - 18) / 2 + 1; // 2 rows of 8 cells, a gap of 2: 18 cells, centred
    for r in 0..8 {
        for k in 0..8 {
            assert_eq!(bm.cells[(row0 + r) * w + 1 + k], tag0.cells[(1 + r) * 10 + 1 + k], "cell {r}, {k}");
        }
    }
    // A gap that is not whole cells, or a rotated tag: refused.
    assert!(board_bitmap(&Board::grid(TagFamily::Tag36h11, 2, 2, 0.08, 0.015, 0))
        .unwrap_err()
        .to_string()
        .contains("whole cells"));
    let mut turned = ok.clone();
    turned.tags[0].corners.rotate_left(1);
    assert!(board_bitmap(&turned).is_err());
}
