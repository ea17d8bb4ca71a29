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
    "src/vision/edge_check.rs",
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

/// Every top-level module a file names, with its line: `crate::X` and `vservo::X`, each name
/// of a grouped import (`use crate::{X::…, Y::{…}}`), and `super::` paths that climb to the
/// crate root (`super::super::X` from a file two modules deep). `module_depth`: how many
/// modules down the file is (`src/viz/run.rs`: 2, viz and run; `src/viz/mod.rs`: 1).
fn references(text: &str, module_depth: usize) -> Vec<(usize, String)> {
    let ident = |s: &str| -> String { s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect() };
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut at = |name: String| {
            if !name.is_empty() {
                out.push((n + 1, name))
            }
        };
        for prefix in ["crate::", "vservo::", "super::"] {
            let mut rest = line;
            while let Some(i) = rest.find(prefix) {
                let before = rest[..i].chars().last();
                let after = &rest[i + prefix.len()..];
                rest = after;
                if before
                    .is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$' || (prefix == "super::" && c == ':'))
                {
                    continue;
                }
                let mut path = after;
                if prefix == "super::" {
                    // Climb: one module per `super::`; below the root it names no layer.
                    let mut ups = 1;
                    while let Some(p) = path.strip_prefix("super::") {
                        ups += 1;
                        path = p;
                    }
                    if ups < module_depth {
                        continue;
                    }
                }
                match path.strip_prefix('{') {
                    // A group: the first name of each comma-separated item at its top level.
                    Some(group) => {
                        let mut depth = 0;
                        let mut item_start = true;
                        for (k, c) in group.char_indices() {
                            match c {
                                '{' => depth += 1,
                                '}' if depth == 0 => break,
                                '}' => depth -= 1,
                                ',' if depth == 0 => item_start = true,
                                c if item_start && !c.is_whitespace() => {
                                    item_start = false;
                                    at(ident(&group[k..]));
                                }
                                _ => {}
                            }
                        }
                    }
                    None => at(ident(path)),
                }
            }
        }
    }
    out
}

/// How many modules down a source file is (`src/lib.rs` 0, `src/io/plan.rs` 2,
/// `src/io/source/mod.rs` 2).
fn module_depth(rel: &str) -> usize {
    let parts: Vec<&str> = rel.split('/').skip(1).collect();
    match parts.last() {
        Some(&"lib.rs") => 0,
        Some(&"mod.rs") => parts.len() - 1,
        _ => parts.len(),
    }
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
        for (line, name) in references(&text, module_depth(&rel)) {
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
    let refs = references("use crate::viz::Sink; let x = my_crate::run; // vservo::io::plan", 1);
    let names: Vec<&str> = refs.iter().map(|(_, n)| n.as_str()).collect();
    assert_eq!(names, ["viz", "io"]);
    // Grouped imports, nested groups, and `super::` climbing to the root.
    let refs = references("use crate::{viz::{Sink, style}, run::step::Runner, io};", 2);
    let names: Vec<&str> = refs.iter().map(|(_, n)| n.as_str()).collect();
    assert_eq!(names, ["viz", "run", "io"]);
    let names = |text: &str, depth| references(text, depth).into_iter().map(|(_, n)| n).collect::<Vec<_>>();
    assert_eq!(names("use super::super::viz::Sink;", 2), ["viz"]);
    assert_eq!(names("use super::{run::x, viz};", 1), ["run", "viz"]);
    assert!(names("use super::sinks::joined;", 2).is_empty(), "super:: within a layer names no layer");
    assert_eq!(module_depth("src/io/source/mod.rs"), 2);
    assert_eq!(module_depth("src/viz/run.rs"), 2);
    assert!(rank("viz") > rank("core"));
    assert_eq!(layer_of("src/core/control/mod.rs"), "core");
    assert_eq!(layer_of("src/lib.rs"), "lib");
}
