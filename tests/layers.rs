//! The layering of ARCHITECTURE.md, checked: every `crate::<module>` path in the code of src/
//! (comments, line and block, excluded), grouped ones too (`use crate::{sim::X, model::Y}`), must
//! name a module on an earlier line of the list between the `<!-- layers -->` markers of
//! ARCHITECTURE.md, or the file's own module. The list is read from the document, so the document
//! and this check cannot drift apart. And the engine core (`src/model/`) names no dependency of
//! Cargo.toml but nalgebra: "nalgebra and std only".
//!
//! Checked once each: a `crate::sim` path added to src/model/pose.rs fails the first test, naming
//! the file, line and layers; so does `use crate::{sim::request::ControllerKind};` there, which
//! the scan before this one skipped, while `/* crate::sim */` there does not; and a function
//! returning `serde_json::Value` there fails the second, naming its line (the same line commented
//! out does not). The second found `serde::Serialize` on `model::spine_chain::SpineProperties`,
//! which nothing serialised, and it was taken off.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

fn rs_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rs_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Module name -> layer (0 lowest), from ARCHITECTURE.md.
fn layers(root: &Path) -> HashMap<String, usize> {
    let text = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let start = text
        .find("<!-- layers -->")
        .expect("ARCHITECTURE.md has the layers list");
    let end = text.find("<!-- /layers -->").expect("the list ends");
    let mut out = HashMap::new();
    let mut rank = 0;
    for line in text[start..end].lines().skip(1) {
        // "3. `io`: ..." -> the backquoted names before the colon.
        let Some(head) = line.trim().split(':').next() else {
            continue;
        };
        let names: Vec<String> = head
            .split('`')
            .enumerate()
            .filter(|(i, _)| i % 2 == 1)
            .map(|(_, n)| n.to_string())
            .collect();
        if names.is_empty() {
            continue;
        }
        for n in names {
            out.insert(n, rank);
        }
        rank += 1;
    }
    out
}

/// The source with its comments blanked (line comments, nested block comments; string and char
/// literals kept as they are, so a `//` inside a string is not a comment). Newlines are kept, so
/// line numbers still hold.
fn code_of(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let (mut i, mut depth, mut in_str) = (0, 0usize, false);
    while i < b.len() {
        let (c, next) = (b[i], b.get(i + 1).copied());
        if depth > 0 {
            if c == b'*' && next == Some(b'/') {
                depth -= 1;
                out.extend_from_slice(b"  ");
                i += 2;
            } else if c == b'/' && next == Some(b'*') {
                depth += 1;
                out.extend_from_slice(b"  ");
                i += 2;
            } else {
                out.push(if c == b'\n' { b'\n' } else { b' ' });
                i += 1;
            }
            continue;
        }
        if in_str {
            if c == b'\\' {
                out.push(c);
                if let Some(n) = next {
                    out.push(n);
                }
                i += 2;
                continue;
            }
            in_str = c != b'"';
            out.push(c);
            i += 1;
            continue;
        }
        match (c, next) {
            (b'"', _) => {
                in_str = true;
                out.push(c);
                i += 1;
            }
            // A char literal holding a quote ('"') does not open a string.
            (b'\'', Some(b'"')) if b.get(i + 2) == Some(&b'\'') => {
                out.extend_from_slice(b"' '");
                i += 3;
            }
            (b'/', Some(b'/')) => {
                while i < b.len() && b[i] != b'\n' {
                    out.push(b' ');
                    i += 1;
                }
            }
            (b'/', Some(b'*')) => {
                depth = 1;
                out.extend_from_slice(b"  ");
                i += 2;
            }
            _ => {
                out.push(c);
                i += 1;
            }
        }
    }
    String::from_utf8(out).expect("blanking keeps UTF-8 (only ASCII is replaced)")
}

/// The top-level names a path after `crate::` reaches: `sim` for `sim::X`, and `sim`, `model` for
/// `{sim::X, model::{Y, Z}}` (`self` left out).
fn crate_paths(after: &str) -> Vec<String> {
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let Some(group) = after.strip_prefix('{') else {
        return vec![ident(after)];
    };
    // The group's top-level entries, split at commas outside nested braces.
    let (mut depth, mut start, mut names) = (0usize, 0usize, Vec::new());
    for (i, c) in group.char_indices() {
        match c {
            '{' => depth += 1,
            '}' if depth == 0 => {
                names.push(ident(group[start..i].trim_start()));
                break;
            }
            '}' => depth -= 1,
            ',' if depth == 0 => {
                names.push(ident(group[start..i].trim_start()));
                start = i + 1;
            }
            _ => {}
        }
    }
    names.retain(|n| !n.is_empty() && n != "self");
    names
}

fn line_of(text: &str, at: usize) -> usize {
    text[..at].matches('\n').count() + 1
}

#[test]
fn the_scan_sees_grouped_paths_and_skips_comments() {
    let code = code_of(
        "use crate::{sim::X, model::{a, b}};\n/* crate::studio */ let s = \"// crate::x\"; // crate::cli\n",
    );
    assert!(!code.contains("studio") && !code.contains("cli"), "{code}");
    assert!(code.contains("\"// crate::x\""), "{code}");
    assert_eq!(code.lines().count(), 2);
    let i = code.find("crate::").unwrap();
    assert_eq!(crate_paths(&code[i + 7..]), ["sim", "model"]);
    assert_eq!(crate_paths("io::x"), ["io"]);
    assert_eq!(crate_paths("{self, plan::{A, B}, sim}"), ["plan", "sim"]);
}

#[test]
fn modules_use_only_the_layers_below_them() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let rank = layers(root);
    assert!(rank.len() >= 10, "the list names the modules: {rank:?}");
    let mut files = Vec::new();
    rs_files(&root.join("src"), &mut files);
    let mut edges = Vec::new();
    let mut violations = Vec::new();
    for f in &files {
        let rel = f.strip_prefix(root.join("src")).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        let module = first.trim_end_matches(".rs").to_string();
        if module == "lib" || module == "main" {
            continue;
        }
        let own = *rank
            .get(&module)
            .unwrap_or_else(|| panic!("src/{module} is not in ARCHITECTURE.md's layers"));
        let code = code_of(&std::fs::read_to_string(f).unwrap());
        for (at, _) in code.match_indices("crate::") {
            for name in crate_paths(&code[at + 7..]) {
                if name == module || name.is_empty() {
                    continue;
                }
                let line = line_of(&code, at);
                let Some(&used) = rank.get(&name) else {
                    panic!(
                        "{}:{line}: crate::{name} is not in the layers",
                        rel.display()
                    );
                };
                edges.push((module.clone(), name.clone()));
                if used >= own {
                    violations.push(format!(
                        "src/{}:{line}: {module} (layer {own}) uses {name} (layer {used})",
                        rel.display()
                    ));
                }
            }
        }
    }
    assert!(
        edges.len() > 50,
        "the scan must see the code's edges: {}",
        edges.len()
    );
    assert!(
        violations.is_empty(),
        "edges against ARCHITECTURE.md's layers:\n{}",
        violations.join("\n")
    );
}

/// The dependencies Cargo.toml declares ([dependencies] and its target tables), as Rust names
/// them (`ply-rs-bw` -> `ply_rs_bw`).
fn dependencies(root: &Path) -> Vec<String> {
    let manifest: toml::Table = std::fs::read_to_string(root.join("Cargo.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let mut out: Vec<String> = Vec::new();
    let mut add = |t: Option<&toml::Value>| {
        for (name, spec) in t.and_then(|t| t.as_table()).into_iter().flatten() {
            let package = spec.get("package").and_then(|p| p.as_str()).unwrap_or(name);
            out.push(name.replace('-', "_"));
            out.push(package.replace('-', "_"));
        }
    };
    add(manifest.get("dependencies"));
    if let Some(targets) = manifest.get("target").and_then(|t| t.as_table()) {
        for t in targets.values() {
            add(t.get("dependencies"));
        }
    }
    out.sort();
    out.dedup();
    out
}

#[test]
fn the_engine_core_names_no_dependency_but_nalgebra() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let deps = dependencies(root);
    assert!(
        deps.iter().any(|d| d == "nalgebra") && deps.len() > 10,
        "Cargo.toml's dependencies are read: {deps:?}"
    );
    let mut files = Vec::new();
    rs_files(&root.join("src/model"), &mut files);
    assert!(files.len() > 10, "src/model is scanned: {}", files.len());
    let mut violations = Vec::new();
    for f in &files {
        let code = code_of(&std::fs::read_to_string(f).unwrap());
        let b = code.as_bytes();
        for dep in deps.iter().filter(|d| *d != "nalgebra") {
            for (at, _) in code.match_indices(&format!("{dep}::")) {
                // A path's first segment: not the tail of a longer name or of another path.
                let before = at.checked_sub(1).map(|i| b[i]);
                let inside = before.is_some_and(|c| c.is_ascii_alphanumeric() || c == b'_');
                let after_path = at >= 2 && &code[at - 2..at] == "::";
                if !inside && !after_path {
                    violations.push(format!(
                        "{}:{}: {dep}",
                        f.strip_prefix(root).unwrap().display(),
                        line_of(&code, at)
                    ));
                }
            }
        }
    }
    assert!(
        violations.is_empty(),
        "src/model is nalgebra and std only (ARCHITECTURE.md):\n{}",
        violations.join("\n")
    );
}
