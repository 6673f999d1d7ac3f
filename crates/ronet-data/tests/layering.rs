//! No two source files of a crate import each other: within every `crates/*/src`, a module that names
//! another (`crate::a::b`, `super::b`) is never named back by it. Comment lines do not count; a
//! parent module declaring its children (`mod b;`) does not either.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Every `.rs` file under `dir`, recursively.
fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// `a/b/mod.rs` and `a/b.rs` → `a::b`; `lib.rs` → ``.
fn module_of(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).unwrap().with_extension("");
    let parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .filter(|p| p != "mod" && p != "lib")
        .collect();
    parts.join("::")
}

/// The paths after `prefix` in `text` (`crate::a::b::C` → `a::b::C`).
fn paths_after<'a>(text: &'a str, prefix: &'a str) -> impl Iterator<Item = String> + 'a {
    text.match_indices(prefix).filter_map(move |(at, _)| {
        let before = text[..at].chars().next_back();
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            return None;
        }
        let rest = &text[at + prefix.len()..];
        let end = rest
            .find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
            .unwrap_or(rest.len());
        let path = rest[..end].trim_end_matches(':');
        (!path.is_empty()).then(|| path.to_owned())
    })
}

/// The longest module prefix of `path` that is a file of the crate.
fn resolve(modules: &BTreeSet<String>, path: &str) -> Option<String> {
    let parts: Vec<&str> = path.split("::").collect();
    (1..=parts.len())
        .rev()
        .map(|n| parts[..n].join("::"))
        .find(|m| modules.contains(m))
}

#[test]
fn no_two_source_files_import_each_other() {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut circles = Vec::new();
    for krate in std::fs::read_dir(&crates).unwrap() {
        let src = krate.unwrap().path().join("src");
        if !src.is_dir() {
            continue;
        }
        let mut files = Vec::new();
        sources(&src, &mut files);
        let files: BTreeMap<String, PathBuf> = files
            .into_iter()
            .filter(|f| !f.strip_prefix(&src).unwrap().starts_with("bin"))
            .map(|f| (module_of(&src, &f), f))
            .collect();
        let modules: BTreeSet<String> = files.keys().cloned().collect();
        let mut imports: BTreeMap<&str, BTreeSet<String>> = BTreeMap::new();
        for (module, file) in &files {
            let text: String = std::fs::read_to_string(file)
                .unwrap()
                .lines()
                .filter(|l| !l.trim_start().starts_with("//"))
                .collect::<Vec<_>>()
                .join("\n");
            let parent = module.rsplit_once("::").map_or("", |(p, _)| p);
            let named =
                paths_after(&text, "crate::").chain(paths_after(&text, "super::").map(|p| {
                    if parent.is_empty() {
                        p
                    } else {
                        format!("{parent}::{p}")
                    }
                }));
            let targets = imports.entry(module).or_default();
            targets.extend(
                named
                    .filter_map(|p| resolve(&modules, &p))
                    .filter(|t| t != module),
            );
        }
        for (a, targets) in &imports {
            for b in targets {
                if a < &b.as_str() && imports.get(b.as_str()).is_some_and(|t| t.contains(*a)) {
                    circles.push(format!("{}: {a} <-> {b}", src.display()));
                }
            }
        }
    }
    assert!(
        circles.is_empty(),
        "files that import each other:\n{}",
        circles.join("\n")
    );
}
