//! Every tag family of libapriltag 3.3, end to end: a render of each at known poses is found by
//! the real library with the right id and its corners in the order of s_1..s_4 (the border
//! square's, `--tag-size` its edge) against the render's truth; the tag `vsplan tag` prints is
//! found in its PNG; `FAMILY:ID` parses for every family and refuses an id out of range; an
//! unknown family's error names them all; boards of a reversed-border family render and are
//! found tag by tag; and the synthetic closed loop converges with tag25h9, tagCircle21h7,
//! tagStandard41h12 and tagCircle49h12, tracked in windows that hold the data bits.
//! Prints the corner errors (run with `--nocapture`).
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use common::Bin;
use nalgebra::{Isometry3, Point2, Vector3};
use vservo::core::board::Board;
use vservo::core::geometry::so3;
use vservo::core::rng::Rng;
use vservo::core::target::TagFamily;
use vservo::sim::render::{Background, RenderSettings, Renderer};
use vservo::sim::Scenario;
use vservo::vision::bitmap::{board_bitmap, tag_bitmap};
use vservo::vision::detect::{DetectorConfig, TagDetector};
use vservo::vision::tag::Detection;

/// The reference pose turned about the tag's normal by `turn` and tilted by `tilt` (rad, about
/// an axis in the tag's plane), shifted by `shift` (m).
fn pose(sc: &Scenario, turn: f64, tilt: [f64; 2], shift: [f64; 3]) -> Isometry3<f64> {
    let r = sc.reference.rotation.to_rotation_matrix()
        * so3::exp(&Vector3::new(tilt[0], tilt[1], 0.0))
        * so3::exp(&Vector3::new(0.0, 0.0, turn));
    Isometry3::from_parts(
        nalgebra::Translation3::from(sc.reference.translation.vector + Vector3::from(shift)),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Ids to try in a family: the first, one inside and the last.
fn ids(family: TagFamily) -> [u32; 3] {
    [0, (family.count() / 2).min(7), family.count() - 1]
}

#[test]
fn every_family_is_found_with_its_id_and_corners_in_the_order_of_s1_to_s4() {
    let sc = Scenario::paper();
    let mut rng = Rng::new(7);
    // The reference view, turned (each of the four corners once at the top), tilted and moved.
    let poses: Vec<Isometry3<f64>> = (0..8)
        .map(|k| {
            let turn = k as f64 * std::f64::consts::FRAC_PI_2 + rng.range(-0.3, 0.3);
            let tilt = if k < 4 { [0.0, 0.0] } else { [rng.range(-0.5, 0.5), rng.range(-0.5, 0.5)] };
            pose(&sc, turn, tilt, [rng.range(-0.2, 0.2), rng.range(-0.2, 0.2), rng.range(-0.5, 0.3)])
        })
        .collect();
    for family in TagFamily::ALL {
        for id in ids(family) {
            let bitmap = tag_bitmap(family, id).unwrap();
            let mut r = Renderer::new(
                sc.camera,
                bitmap,
                0.2,
                RenderSettings { background: Background::Texture, seed: id as u64, ..Default::default() },
            );
            let mut det = TagDetector::new(DetectorConfig { family, tag_id: id, ..Default::default() }).unwrap();
            let (mut sum2, mut n, mut worst) = (0.0, 0, 0.0f64);
            for p in &poses {
                let img = r.render(p);
                let truth = sc.project(p).unwrap();
                let found = match det.detect(&img).unwrap() {
                    Detection::Found(t) => t,
                    other => panic!("{family}:{id} not found at {p}: {other:?}"),
                };
                assert_eq!(found.id, id);
                for (k, (c, t)) in found.corners.iter().zip(&truth).enumerate() {
                    let e = (c - t).norm();
                    // A corner a cell (~10 px) off, or the order turned, is far beyond this.
                    assert!(e < 0.5, "{family}:{id}: s_{} detected at {c}, rendered at {t} ({e:.3} px)", k + 1);
                    sum2 += e * e;
                    worst = worst.max(e);
                    n += 1;
                }
            }
            println!(
                "{family}:{id}: {} poses, corner error RMS {:.4} px, max {worst:.4} px",
                poses.len(),
                (sum2 / n as f64).sqrt()
            );
        }
    }
}

#[test]
fn the_printed_png_of_every_family_is_found_with_its_corners_at_the_border_square() {
    let dir = common::out_dir().join("families-png");
    std::fs::create_dir_all(&dir).unwrap();
    for family in TagFamily::ALL {
        let id = ids(family)[1];
        let png = dir.join(format!("{}.png", family.name()));
        let o = Bin::vsplan().args(["tag", &format!("{family}:{id}"), "--cell-px", "12", "-o"]).arg(&png).ok();
        let n = family.printed_cells();
        assert!(o.stderr.contains(&format!("{n}×{n} cells")), "{}", o.stderr);
        let img = vservo::io::image::read_gray(&png).unwrap();
        assert_eq!(img.width, n * 12);
        // The image's border: paper all round (the white margin).
        let w = img.width as usize;
        assert!((0..w).all(|k| img.pixels[k] == 255 && img.pixels[(w - 1) * w + k] == 255), "{family}: margin");
        let mut det = TagDetector::new(DetectorConfig { family, tag_id: id, ..Default::default() }).unwrap();
        let Detection::Found(t) = det.detect(&img).unwrap() else { panic!("{family}:{id}: not found in {png:?}") };
        // The border square, cells m..m + width_at_border of the image; pixel centres at integers.
        let m = (n as f64 - family.border_cells()) / 2.0 * 12.0 - 0.5;
        let e = m + family.border_cells() * 12.0;
        let want = [Point2::new(e, e), Point2::new(e, m), Point2::new(m, m), Point2::new(m, e)];
        for (k, (c, w)) in t.corners.iter().zip(&want).enumerate() {
            assert!((c - w).norm() < 0.6, "{family}: s_{} at {c}, the border square's corner at {w}", k + 1);
        }
    }
}

#[test]
fn family_and_id_parse_for_every_family_and_ids_out_of_range_are_refused() {
    let dir = common::out_dir().join("families-cli");
    std::fs::create_dir_all(&dir).unwrap();
    for family in TagFamily::ALL {
        let last = family.count() - 1;
        Bin::vsplan().args(["tag", &format!("{}:{last}", family.name()), "-o"]).arg(dir.join("t.png")).ok();
        let e = Bin::vsplan()
            .args(["tag", &format!("{}:{}", family.name(), family.count()), "-o"])
            .arg(dir.join("t.png"))
            .exits(2)
            .stderr;
        let want = format!("tag id {} is out of range for {} (0..{})", family.count(), family.name(), family.count());
        assert!(e.contains(&want), "{e}");
        // The same in the plan-making commands.
        let e = Bin::vsplan().args(["fit", "/tmp", "--tag", &format!("{family}:{}", family.count())]).exits(2).stderr;
        assert!(e.contains(&want), "{e}");
    }
    let e = Bin::vsplan().args(["tag", "tag36h10:0", "-o"]).arg(dir.join("t.png")).exits(2).stderr;
    for family in TagFamily::ALL {
        assert!(e.contains(family.name()), "the error lists {family}: {e}");
    }
    assert!(e.contains("unknown tag family \"tag36h10\""), "{e}");
}

#[test]
fn boards_of_reversed_border_families_render_with_their_data_bits_and_are_found() {
    let dir = common::out_dir().join("families-board");
    std::fs::create_dir_all(&dir).unwrap();
    let sc = Scenario::paper();
    for family in [TagFamily::TagCircle21h7, TagFamily::TagStandard41h12, TagFamily::Tag16h5] {
        // `vsplan board`'s default gap: the printed tags side by side.
        let file = dir.join(format!("{}.json", family.name()));
        // Each printed tag 0.2 m across: cells of 18–25 mm, 6–8 px at the reference's 4 m.
        let size = 0.2 * family.border_cells() / family.printed_cells() as f64;
        Bin::vsplan()
            .args(["board", "2x2", "--tag-size", &size.to_string(), "--family", family.name(), "-o"])
            .arg(&file)
            .ok();
        let board = Board::from_json(&std::fs::read_to_string(&file).unwrap()).unwrap();
        let (bm, edge) = board_bitmap(&board).unwrap();
        let mut r = Renderer::new(
            sc.camera,
            bm,
            edge,
            RenderSettings { background: Background::Plain(150), ..Default::default() },
        );
        let p = pose(&sc, 0.3, [0.2, -0.1], [-0.1, -0.05, -0.6]);
        let img = r.render(&p);
        let mut det = TagDetector::new(DetectorConfig { family, ..Default::default() }).unwrap();
        let (found, _) = det.detect_all(&img).unwrap();
        let mut got: Vec<u32> = found.iter().map(|t| t.id).collect();
        got.sort_unstable();
        assert_eq!(got, vec![0, 1, 2, 3], "{family}: the board's tags");
        // Each tag's corners where the board file puts them.
        let plane = board.points();
        for t in &found {
            let k = board.index_of(t.id).unwrap();
            for (i, c) in t.corners.iter().enumerate() {
                let want = sc.camera.project(&(p * nalgebra::Point3::from(plane[k + i])).coords).unwrap();
                assert!((c - want).norm() < 0.5, "{family}: tag {} s_{} at {c}, board at {want}", t.id, i + 1);
            }
        }
        // Gaps too small for the data bits outside the border square: refused.
        if family.reversed_border() {
            let tight = Board::grid(family, 2, 2, size, 2.0 * size / family.border_cells(), 0);
            let e = board_bitmap(&tight).unwrap_err().to_string();
            assert!(e.contains("overlap"), "{e}");
        }
    }
}

/// `vsplan dataset` of `family:id`, `vsplan fit`, then `vsrun --synthetic` from an offset start:
/// every frame tracked, the true e_v and e_ω small at the end.
fn closed_loop(family: TagFamily, id: u32) {
    let dir = common::out_dir().join(format!("families-loop-{}", family.name()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let tag = format!("{family}:{id}");
    Bin::vsplan().arg("dataset").arg(dir.join("ds")).args(["--fps", "5", "--duration", "20", "--tag", &tag]).ok();
    let plan = dir.join("plan.json");
    Bin::vsplan().arg("fit").arg(dir.join("ds/desired")).args(["--tag", &tag, "-o"]).arg(&plan).ok();
    let p = vservo::io::plan::Plan::load(&plan).unwrap();
    assert_eq!((p.tag.family, p.tag.id), (family, id));
    let jsonl = dir.join("run.jsonl");
    let o = Bin::vsrun()
        .plan(&plan)
        .args(["--synthetic", "--duration", "10", "--start-offset", "0.03,-0.02,0.1,0.03,-0.02,0.1"])
        .jsonl(&jsonl)
        .ok();
    println!("{tag}: {}", o.stderr.trim());
    let recs = common::records(&jsonl);
    assert_eq!(recs.len(), 301, "10 s at 30 frames/s");
    let lost = recs.iter().filter(|r| r["status"] != "tracking").count();
    assert_eq!(lost, 0, "{tag}: frames lost");
    // Found in the window around the last detection after the first frame (its data bits
    // outside the border square inside the window too), not by a search of the whole frame.
    let windowed = recs.iter().filter(|r| r["found_by"] == "window").count();
    assert!(windowed + 3 >= recs.len(), "{tag}: {windowed} of {} frames in the window", recs.len());
    // ‖e_v(u,v)‖ (px) and ‖e_ω‖ (°), true.
    let norm = |v: &serde_json::Value, n: usize| (0..n).map(|i| v[i].as_f64().unwrap().powi(2)).sum::<f64>().sqrt();
    let (first, last) = (&recs[0], recs.last().unwrap());
    let (ev0, ev1) = (norm(&first["truth"]["e_v"], 2), norm(&last["truth"]["e_v"], 2));
    let (ew0, ew1) =
        (norm(&first["truth"]["e_omega"], 3).to_degrees(), norm(&last["truth"]["e_omega"], 3).to_degrees());
    println!("{tag}: true ‖e_v‖ {ev0:.2} → {ev1:.3}, ‖e_ω‖ {ew0:.2}° → {ew1:.3}° over 10 s");
    assert!(ev1 < 0.25 * ev0 && ev1 < 3.0, "{tag}: e_v {ev0} → {ev1}");
    assert!(ew1 < 0.25 * ew0 && ew1 < 1.0, "{tag}: e_ω {ew0}° → {ew1}°");
}

#[test]
fn the_synthetic_loop_converges_with_tag25h9() {
    closed_loop(TagFamily::Tag25h9, 3);
}

#[test]
fn the_synthetic_loop_converges_with_tag_circle21h7() {
    closed_loop(TagFamily::TagCircle21h7, 5);
}

#[test]
fn the_synthetic_loop_converges_with_tag_standard41h12_and_tag_circle49h12_tracked_in_windows() {
    // The families whose bits reach furthest beyond the square (two and three cells of five).
    closed_loop(TagFamily::TagStandard41h12, 5);
    closed_loop(TagFamily::TagCircle49h12, 5);
}

#[test]
fn decode_tables_the_library_could_not_allocate_are_refused_before_it_is_asked() {
    use vservo::vision::detect::{decode_table, DetectError};
    // The classic families' tables as before (tag36h11 correcting 3 bits: 1.2 GB).
    for (family, bits) in [(TagFamily::Tag36h11, 3), (TagFamily::TagStandard41h12, 3), (TagFamily::TagStandard52h13, 1)]
    {
        let (bytes, fits) = decode_table(family, bits);
        assert!(fits && bytes < 8 << 30, "{family} at {bits}: {bytes} bytes");
    }
    for family in [TagFamily::TagStandard52h13, TagFamily::TagCircle49h12, TagFamily::TagCustom48h12] {
        let e = TagDetector::new(DetectorConfig { family, max_hamming: 3, ..Default::default() }).unwrap_err();
        assert!(matches!(e, DetectError::DecodeTableTooLarge { bits: 3, .. }), "{family}: {e}");
        assert!(e.to_string().contains("MiB"), "{e}");
    }
}
