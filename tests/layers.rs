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
                    Some(group) => group_heads(group).into_iter().for_each(&mut at),
                    None => at(ident(path)),
                }
            }
        }
    }
    out
}

/// The first name of each comma-separated item at a `{…}` group's top level (the text after
/// its opening brace).
fn group_heads(group: &str) -> Vec<String> {
    let ident = |s: &str| -> String { s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect() };
    let (mut out, mut depth, mut item_start) = (Vec::new(), 0, true);
    for (k, c) in group.char_indices() {
        match c {
            '{' => depth += 1,
            '}' if depth == 0 => break,
            '}' => depth -= 1,
            ',' if depth == 0 => item_start = true,
            c if item_start && !c.is_whitespace() => {
                item_start = false;
                out.push(ident(&group[k..]));
            }
            _ => {}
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

/// The rooms of a layer one file names: `crate::L::R` (with `crate::L::{R, S::…}` groups)
/// and, from a room's own files, `super::R` (from `src/L/x.rs`) or `super::super::R` (from
/// `src/L/x/y.rs`). The layer's root (`mod.rs`, which re-exports its rooms) is no room.
fn rooms_named(rel: &str, text: &str) -> Vec<String> {
    let layer = layer_of(rel);
    let ident = |s: &str| -> String { s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect() };
    let depth = module_depth(rel);
    let mut prefixes = vec![format!("crate::{layer}::"), format!("vservo::{layer}::")];
    match depth {
        2 if !rel.ends_with("/mod.rs") => prefixes.push("super::".into()),
        3 if !rel.ends_with("/mod.rs") => prefixes.push("super::super::".into()),
        3 => prefixes.push("super::".into()),
        _ => {}
    }
    let mut out = Vec::new();
    for line in text.lines() {
        let code = line.split("//").next().unwrap_or("");
        for prefix in &prefixes {
            let mut rest = code;
            while let Some(i) = rest.find(prefix.as_str()) {
                let before = rest[..i].chars().last();
                let after = &rest[i + prefix.len()..];
                rest = after;
                if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') || after.starts_with("super::") {
                    continue;
                }
                match after.strip_prefix('{') {
                    Some(group) => out.extend(group_heads(group)),
                    None => out.push(ident(after)),
                }
            }
        }
    }
    out.retain(|r| !r.is_empty() && r != "self");
    out
}

/// A file's room: `io/source` for src/io/source/video.rs, `io/image` for src/io/image.rs;
/// None for a layer's root.
fn room_of(rel: &str) -> Option<String> {
    let parts: Vec<&str> = rel.split('/').skip(1).collect();
    match parts[..] {
        [_] | [_, "mod.rs"] => None,
        [layer, room, ..] => Some(format!("{layer}/{}", room.trim_end_matches(".rs"))),
        _ => None,
    }
}

#[test]
fn no_two_rooms_of_a_layer_import_each_other() {
    use std::collections::{BTreeMap, BTreeSet};
    let files = all_sources();
    let rooms: BTreeSet<String> = files.iter().filter_map(|(rel, _)| room_of(rel)).collect();
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (rel, text) in &files {
        let Some(from) = room_of(rel) else { continue };
        let layer = layer_of(rel);
        for r in rooms_named(rel, text) {
            let to = format!("{layer}/{r}");
            if to != from && rooms.contains(&to) {
                edges.entry(from.clone()).or_default().insert(to);
            }
        }
    }
    // A circle: a room that reaches itself.
    let mut circles = Vec::new();
    for start in &rooms {
        let (mut seen, mut todo) = (BTreeSet::new(), vec![start.clone()]);
        while let Some(r) = todo.pop() {
            for n in edges.get(&r).into_iter().flatten() {
                if n == start {
                    circles.push(format!("{start} → {r} → {start}"));
                }
                if seen.insert(n.clone()) {
                    todo.push(n.clone());
                }
            }
        }
    }
    assert!(edges.values().map(|e| e.len()).sum::<usize>() > 10, "the scan found too few imports: {edges:?}");
    assert!(circles.is_empty(), "rooms that import each other:\n{}", circles.join("\n"));
}

#[test]
fn the_room_scan_sees_a_circle() {
    assert_eq!(
        rooms_named("src/viz/blueprint.rs", "use super::sink::APP; use super::{style, run::x};"),
        ["sink", "style", "run"]
    );
    assert_eq!(rooms_named("src/io/source/video.rs", "use crate::io::image::gray_into; use super::Frame;"), ["image"]);
    assert_eq!(rooms_named("src/io/source/video.rs", "use super::super::plan::Plan;"), ["plan"]);
    assert_eq!(room_of("src/io/source/video.rs").as_deref(), Some("io/source"));
    assert_eq!(room_of("src/viz/mod.rs"), None);
}
