//! The layering of `src/`: each layer imports only the layers below it, and the layers
//! that `--no-default-features` builds name no OpenCV, AprilTag or Rerun item. Reads the
//! sources as text, so it fails on a new `use` that crosses a layer before anything links.

use std::path::{Path, PathBuf};

/// Bottom to top. `bin` is the binaries; `lib` is `src/lib.rs`.
const LAYERS: [&str; 8] = ["core", "vision", "sim", "io", "run", "viz", "lib", "bin"];

/// Modules that build without the default features: no foreign crate of the heavy three.
const LIGHT: &[&str] = &[
    "src/core/",
    "src/sim/",
    "src/vision/image.rs",
    "src/vision/tag.rs",
    "src/vision/corners.rs",
    "src/io/plan.rs",
    "src/run/step.rs",
    "src/run/settings.rs",
];

fn rank(layer: &str) -> usize {
    LAYERS.iter().position(|l| *l == layer).unwrap_or_else(|| panic!("unknown layer {layer:?}"))
}

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, out)
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p)
        }
    }
}

/// The layer of a source file, from its path under `src/`.
fn layer_of(rel: &str) -> &str {
    match rel.split('/').nth(1) {
        Some("lib.rs") => "lib",
        Some(first) => first.trim_end_matches(".rs"),
        None => panic!("{rel}"),
    }
}

/// Every `crate::X` (or `vservo::X`) a file names, X a top-level module, with its line.
fn references(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        for prefix in ["crate::", "vservo::"] {
            let mut rest = line;
            while let Some(i) = rest.find(prefix) {
                let before = rest[..i].chars().last();
                rest = &rest[i + prefix.len()..];
                if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$') {
                    continue;
                }
                let name: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                if !name.is_empty() {
                    out.push((n + 1, name));
                }
            }
        }
    }
    out
}

fn all_sources() -> Vec<(String, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    sources(&root.join("src"), &mut files);
    files.sort();
    assert!(files.len() > 20, "found only {} sources", files.len());
    files
        .into_iter()
        .map(|p| {
            (p.strip_prefix(root).unwrap().to_string_lossy().replace('\\', "/"), std::fs::read_to_string(&p).unwrap())
        })
        .collect()
}

#[test]
fn every_layer_imports_only_the_layers_below_it() {
    let mut crossings = Vec::new();
    for (rel, text) in all_sources() {
        let own = layer_of(&rel);
        for (line, name) in references(&text) {
            if !LAYERS.contains(&name.as_str()) {
                crossings.push(format!("{rel}:{line}: names crate::{name}, which is not a layer"));
            } else if rank(&name) > rank(own) {
                crossings.push(format!("{rel}:{line}: `{own}` names `{name}`, a layer above it"));
            }
        }
    }
    assert!(crossings.is_empty(), "layering broken:\n{}", crossings.join("\n"));
}

#[test]
fn the_light_layers_name_no_opencv_apriltag_or_rerun() {
    let mut found = Vec::new();
    for (rel, text) in all_sources() {
        if !LIGHT.iter().any(|l| rel.starts_with(l)) {
            continue;
        }
        for (n, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for krate in ["opencv::", "apriltag::", "apriltag_sys", "rerun::", "re_sdk"] {
                if code.contains(krate) {
                    found.push(format!("{rel}:{}: {}", n + 1, line.trim()));
                }
            }
        }
    }
    assert!(found.is_empty(), "heavy crates in the light layers:\n{}", found.join("\n"));
}

#[test]
fn the_checker_sees_a_crossing() {
    // The reference scan itself: a use of a higher layer is seen, a lookalike is not.
    let refs = references("use crate::viz::Sink; let x = my_crate::run; // vservo::io::plan");
    let names: Vec<&str> = refs.iter().map(|(_, n)| n.as_str()).collect();
    assert_eq!(names, ["viz", "io"]);
    assert!(rank("viz") > rank("core"));
    assert_eq!(layer_of("src/core/control/mod.rs"), "core");
    assert_eq!(layer_of("src/lib.rs"), "lib");
}
