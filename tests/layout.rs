//! The tree's architecture, held as a test: no two source files import each other through a
//! chain of `crate::` paths (a cycle means neither can be understood or changed alone), and
//! `recipe::vision` is a leaf library that imports nothing else of the crate.
//!
//! Imports are read from the source text: every `crate::a::b::...` path outside comments and
//! test modules names the file of its longest module prefix. Parent and child modules that
//! refer to each other through `super::` or a re-export are one unit and are not counted.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Module path (`recipe::graph`) → file, for every `.rs` file under `src/`.
fn modules(src: &Path) -> BTreeMap<String, PathBuf> {
    let mut out = BTreeMap::new();
    let mut dirs = vec![src.to_path_buf()];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                dirs.push(path);
                continue;
            }
            if path.extension().and_then(|e| e.to_str()) != Some("rs") {
                continue;
            }
            let rel = path.strip_prefix(src).unwrap().with_extension("");
            let mut parts: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            if matches!(
                parts.last().map(String::as_str),
                Some("mod" | "lib" | "main")
            ) {
                parts.pop();
            }
            out.insert(parts.join("::"), path);
        }
    }
    out
}

/// The modules a file imports through `crate::` paths.
fn imports(text: &str, own: &str, known: &BTreeMap<String, PathBuf>) -> BTreeSet<String> {
    let code = text.split("#[cfg(test)]").next().unwrap_or("");
    let mut out = BTreeSet::new();
    for line in code.lines().filter(|l| !l.trim_start().starts_with("//")) {
        let mut rest = line;
        while let Some(at) = rest.find("crate::") {
            rest = &rest[at + "crate::".len()..];
            let path: Vec<&str> = rest
                .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == ':'))
                .next()
                .unwrap_or("")
                .split("::")
                .take_while(|s| !s.is_empty() && s.starts_with(|c: char| c.is_ascii_lowercase()))
                .collect();
            if let Some(module) = (1..=path.len())
                .rev()
                .map(|k| path[..k].join("::"))
                .find(|m| known.contains_key(m))
            {
                if module != own {
                    out.insert(module);
                }
            }
        }
    }
    out
}

fn import_graph() -> BTreeMap<String, BTreeSet<String>> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let known = modules(&src);
    known
        .iter()
        .map(|(module, path)| {
            let text = std::fs::read_to_string(path).unwrap();
            (module.clone(), imports(&text, module, &known))
        })
        .collect()
}

/// The strongly connected components of more than one module (Tarjan).
fn cycles(graph: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    struct Walk<'a> {
        graph: &'a BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        found: Vec<Vec<String>>,
    }
    fn visit<'a>(w: &mut Walk<'a>, v: &'a str) {
        let n = w.index.len();
        w.index.insert(v, n);
        w.low.insert(v, n);
        w.stack.push(v);
        for u in &w.graph[v] {
            let u = u.as_str();
            if !w.index.contains_key(u) {
                visit(w, u);
                let low = w.low[u].min(w.low[v]);
                w.low.insert(v, low);
            } else if w.stack.contains(&u) {
                let low = w.index[u].min(w.low[v]);
                w.low.insert(v, low);
            }
        }
        if w.low[v] == w.index[v] {
            let at = w.stack.iter().position(|&m| m == v).unwrap();
            let component: Vec<String> = w.stack.drain(at..).map(String::from).collect();
            if component.len() > 1 {
                w.found.push(component);
            }
        }
    }
    let mut walk = Walk {
        graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        found: Vec::new(),
    };
    for v in graph.keys() {
        if !walk.index.contains_key(v.as_str()) {
            visit(&mut walk, v);
        }
    }
    walk.found
}

#[test]
fn no_source_files_import_each_other_in_a_circle() {
    let graph = import_graph();
    assert!(graph.len() > 40, "only {} modules found", graph.len());
    let found = cycles(&graph);
    assert!(found.is_empty(), "import cycles: {found:?}");
}

#[test]
fn the_cycle_finder_finds_a_circle() {
    // The check above is only as good as its finder: a three-file circle must be reported.
    let graph: BTreeMap<String, BTreeSet<String>> = [("a", "b"), ("b", "c"), ("c", "a")]
        .into_iter()
        .map(|(m, d)| (m.to_string(), BTreeSet::from([d.to_string()])))
        .collect();
    assert_eq!(cycles(&graph).len(), 1);
}

#[test]
fn vision_is_a_leaf_library() {
    for (module, deps) in import_graph() {
        if module.starts_with("recipe::vision") {
            let outside: Vec<_> = deps
                .iter()
                .filter(|d| !d.starts_with("recipe::vision"))
                .collect();
            assert!(outside.is_empty(), "{module} imports {outside:?}");
        }
    }
}

#[test]
fn imports_are_read_from_code_not_comments() {
    let known: BTreeMap<String, PathBuf> = ["config", "link", "link::protocol"]
        .into_iter()
        .map(|m| (m.to_string(), PathBuf::new()))
        .collect();
    let text = "//! see [`crate::config`]\nuse crate::link::protocol::{Frame, Message};\nfn f() { crate::link::open(); }\n#[cfg(test)]\nmod tests { use crate::config::Config; }\n";
    let found = imports(text, "sink", &known);
    assert_eq!(
        found,
        BTreeSet::from(["link".to_string(), "link::protocol".to_string()])
    );
}
