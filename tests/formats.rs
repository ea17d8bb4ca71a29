//! docs/formats.md documents the JSON record field by field: every key a record carries — on
//! a video, and on the synthetic loop with a robot frame and the truth — has its row there.
#![cfg(all(feature = "vision", feature = "viz", feature = "cli"))]

mod common;

use std::collections::BTreeSet;

use common::Bin;

fn keys_of(extra: &[&str]) -> BTreeSet<String> {
    let d = common::out_dir().join("formats");
    std::fs::create_dir_all(&d).unwrap();
    let out = d.join(format!("{}.jsonl", extra.join("_").replace(['-', '/', '.'], "")));
    Bin::vsrun().plan(common::fit_plan()).jsonl(&out).args(["--duration", "1"]).args(extra).ok();
    let mut keys = BTreeSet::new();
    for v in common::records(&out) {
        keys.extend(v.as_object().unwrap().keys().cloned());
    }
    keys
}

#[test]
fn every_field_of_the_record_has_its_row_in_formats_md() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/formats.md")).unwrap();
    let video = common::dataset().join("current.mp4");
    let mut keys = keys_of(&["--video", video.to_str().unwrap()]);
    keys.extend(keys_of(&["--synthetic", "--command-frame", "camera"]));
    assert!(keys.len() > 25, "too few keys seen: {keys:?}");
    let missing: Vec<&String> = keys.iter().filter(|k| !doc.contains(&format!("`{k}`"))).collect();
    assert!(missing.is_empty(), "record fields without a row in docs/formats.md: {missing:?}");
}
