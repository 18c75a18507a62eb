//! The architecture's rules, enforced (ARCHITECTURE.md, "Dependency rules" and "No import
//! circles"):
//! - what each workspace crate may not reach by any path of normal dependencies, on the
//!   resolved graph of `cargo metadata` (dev- and build-dependencies do not count: they never
//!   reach a shipped binary);
//! - no circle among the modules of any crate, on the graph of `crate::` paths in its sources.

use pair_tests::assert_ok;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Each workspace crate and what it may not reach (workspace crates and external packages).
const RULES: &[(&str, &[&str])] = &[
    // Wire types: nothing but iceoryx2 (checked exactly in `msgs_depends_on_iceoryx2_only`).
    (
        "msgs",
        &["tokio", "nalgebra", "plant-model", "bus", "zenoh"],
    ),
    (
        "settings",
        &[
            "iceoryx2", "msgs", "tokio", "nalgebra", "clap", "plotters", "zenoh",
        ],
    ),
    (
        "bus",
        &[
            "zenoh",
            "plant-model",
            "plant-sim",
            "gain-table",
            "design",
            "runtime",
            "report",
            "controller",
            "tokio",
            "nalgebra",
            "clap",
        ],
    ),
    (
        "plant-model",
        &[
            "zenoh",
            "iceoryx2",
            "msgs",
            "bus",
            "plant-sim",
            "gain-table",
            "design",
            "runtime",
            "report",
            "controller",
            "tokio",
            "clap",
            "plotters",
            "tracing",
        ],
    ),
    (
        "plant-sim",
        &[
            "zenoh",
            "gain-table",
            "design",
            "runtime",
            "report",
            "controller",
            "tokio",
            "plotters",
            "clarabel",
            "foxglove",
        ],
    ),
    (
        "gain-table",
        &[
            "zenoh",
            "iceoryx2",
            "msgs",
            "bus",
            "plant-model",
            "plant-sim",
            "design",
            "runtime",
            "report",
            "controller",
            "tokio",
            "clap",
            "plotters",
            "nalgebra",
            "tracing",
        ],
    ),
    (
        "design",
        &[
            "zenoh",
            "iceoryx2",
            "msgs",
            "bus",
            "plant-sim",
            "runtime",
            "report",
            "controller",
            "tokio",
            "clap",
            "plotters",
            "tracing",
            // Progress is drawn by the CLI from the design's meters.
            "indicatif",
            "foxglove",
        ],
    ),
    (
        "runtime",
        &[
            "zenoh",
            "plant-model",
            "plant-sim",
            "design",
            "report",
            "controller",
            "tokio",
            "clap",
            "plotters",
            "clarabel",
            "indicatif",
            // The loop's threads are its own: no pool under it.
            "rayon",
            // The live view and trace.mcap are the daemon's sink (`controller::feed`).
            "foxglove",
            "mcap",
        ],
    ),
    (
        "report",
        &[
            "zenoh",
            "plant-sim",
            "controller",
            "tokio",
            "clap",
            "foxglove",
            "mcap",
        ],
    ),
    // The client side of the control plane, shared by `controller ctl` and the bridge: no
    // bus, no tokio, no network.
    (
        "plane",
        &[
            "iceoryx2",
            "msgs",
            "bus",
            "plant-model",
            "plant-sim",
            "gain-table",
            "design",
            "runtime",
            "report",
            "controller",
            "robotctl-bridge",
            "tokio",
            "nalgebra",
            "zenoh",
        ],
    ),
    // The daemon and CLI is the top: nothing in the workspace depends on it but the tests. The
    // network bridge is a process of its own.
    ("controller", &["zenoh", "robotctl-bridge"]),
    // The fleet bridge talks to the daemons through their control sockets only: no bus, no
    // loop, no models.
    (
        "robotctl-bridge",
        &[
            "iceoryx2",
            "msgs",
            "bus",
            "plant-model",
            "plant-sim",
            "gain-table",
            "design",
            "runtime",
            "report",
            "controller",
            "nalgebra",
            "foxglove",
        ],
    ),
];

struct Graph {
    /// Package id -> name.
    names: BTreeMap<String, String>,
    /// Package id -> ids of its normal dependencies.
    normal: BTreeMap<String, Vec<String>>,
    /// Workspace members: name -> id.
    members: BTreeMap<String, String>,
}

fn metadata() -> Graph {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let out = Command::new(cargo)
        .current_dir(root)
        .args(["metadata", "--format-version", "1", "--locked"])
        .output()
        .expect("run cargo metadata");
    assert_ok(&out, "cargo metadata failed");
    let v: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata JSON");
    let mut names = BTreeMap::new();
    for p in v["packages"].as_array().unwrap() {
        names.insert(
            p["id"].as_str().unwrap().to_string(),
            p["name"].as_str().unwrap().to_string(),
        );
    }
    let mut normal = BTreeMap::new();
    for n in v["resolve"]["nodes"].as_array().unwrap() {
        let deps = n["deps"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| {
                d["dep_kinds"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|k| k["kind"].is_null())
            })
            .map(|d| d["pkg"].as_str().unwrap().to_string())
            .collect();
        normal.insert(n["id"].as_str().unwrap().to_string(), deps);
    }
    let members = v["workspace_members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|id| {
            let id = id.as_str().unwrap().to_string();
            (names[&id].clone(), id)
        })
        .collect();
    Graph {
        names,
        normal,
        members,
    }
}

impl Graph {
    /// Every package `from` reaches by normal dependencies, with one path to each.
    fn closure(&self, from: &str) -> BTreeMap<String, Vec<String>> {
        let start = &self.members[from];
        let mut seen: BTreeMap<String, Vec<String>> = BTreeMap::new();
        let mut stack = vec![(start.clone(), vec![from.to_string()])];
        while let Some((id, path)) = stack.pop() {
            for d in &self.normal[&id] {
                let name = self.names[d].clone();
                if seen.contains_key(&name) {
                    continue;
                }
                let mut p = path.clone();
                p.push(name.clone());
                seen.insert(name, p.clone());
                stack.push((d.clone(), p));
            }
        }
        seen
    }
}

#[test]
fn every_crate_keeps_its_dependency_rules() {
    let g = metadata();
    let mut broken = Vec::new();
    for (krate, forbidden) in RULES {
        assert!(g.members.contains_key(*krate), "no workspace crate {krate}");
        let reach = g.closure(krate);
        for f in *forbidden {
            if let Some(path) = reach.get(*f) {
                broken.push(format!("{krate} reaches {f}: {}", path.join(" -> ")));
            }
        }
    }
    // Every member has a rule (a new crate gets one).
    for m in g.members.keys() {
        if m != "pair-tests" {
            assert!(
                RULES.iter().any(|(k, _)| k == m),
                "the workspace crate {m} has no dependency rule here"
            );
        }
    }
    // Nothing depends on the daemon (binaries are thin over libraries, and it is the top).
    for m in g.members.keys() {
        if m != "controller" && m != "pair-tests" && g.closure(m).contains_key("controller") {
            broken.push(format!("{m} depends on the daemon crate controller"));
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

#[test]
fn msgs_depends_on_iceoryx2_only() {
    let g = metadata();
    let direct: BTreeSet<_> = g.normal[&g.members["msgs"]]
        .iter()
        .map(|d| g.names[d].as_str())
        .collect();
    assert_eq!(direct, BTreeSet::from(["iceoryx2"]));
}

#[test]
fn the_rules_see_a_forbidden_path() {
    // Positive control: the daemon reaches tokio and the design crate reaches nalgebra, so the
    // closure is not trivially empty.
    let g = metadata();
    assert!(g.closure("controller").contains_key("tokio"));
    assert!(g.closure("design").contains_key("nalgebra"));
    assert!(g.closure("robotctl-bridge").contains_key("zenoh"));
    let path = &g.closure("runtime")["iceoryx2"];
    assert_eq!(path.first().map(String::as_str), Some("runtime"));
    assert_eq!(path.last().map(String::as_str), Some("iceoryx2"));
}

// --- import circles ---

/// The source directory of each workspace library crate.
fn crate_sources() -> Vec<(String, PathBuf)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    [
        ("msgs", "msgs/src"),
        ("settings", "msgs/settings/src"),
        ("bus", "msgs/bus/src"),
        ("plant-model", "plant-sim/model/src"),
        ("plant-sim", "plant-sim/src"),
        ("gain-table", "controller/table/src"),
        ("design", "controller/design/src"),
        ("runtime", "controller/runtime/src"),
        ("report", "controller/report/src"),
        ("controller", "controller/src"),
        ("plane", "msgs/plane/src"),
        ("robotctl-bridge", "bridge/src"),
    ]
    .into_iter()
    .map(|(n, d)| (n.to_string(), root.join(d)))
    .collect()
}

/// The module path of a source file (`a/b.rs` and `a/b/mod.rs` -> `a::b`; `lib.rs` -> ``).
fn module_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).ok()?;
    if rel.starts_with("bin") {
        return None;
    }
    let mut parts: Vec<String> = rel
        .iter()
        .map(|c| c.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop()?;
    let stem = last.strip_suffix(".rs")?;
    if stem != "mod" && stem != "lib" {
        parts.push(stem.to_string());
    }
    Some(parts.join("::"))
}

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

/// The non-test code of a file: everything before its `#[cfg(test)]` module, without comments.
fn code_of(text: &str) -> String {
    let cut = text.find("#[cfg(test)]\nmod ").unwrap_or(text.len());
    text[..cut]
        .lines()
        .filter(|l| {
            let t = l.trim_start();
            !(t.starts_with("//"))
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The `crate::a::b::…` paths of a file, grouped imports expanded one level
/// (`use crate::{a, b::c}`).
fn crate_paths(code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let bytes = code.as_bytes();
    let mut i = 0;
    while let Some(off) = code[i..].find("crate::") {
        let at = i + off;
        i = at + "crate::".len();
        // A word boundary before `crate` (not `$crate` or `some_crate`).
        if at > 0 {
            let b = bytes[at - 1];
            if b.is_ascii_alphanumeric() || b == b'_' || b == b'$' {
                continue;
            }
        }
        if code[i..].starts_with('{') {
            let end = code[i..].find('}').map_or(code.len(), |e| i + e);
            for item in code[i + 1..end].split(',') {
                let segs = segments(item.trim());
                if !segs.is_empty() {
                    out.push(segs);
                }
            }
            continue;
        }
        let segs = segments(&code[i..]);
        if !segs.is_empty() {
            out.push(segs);
        }
    }
    out
}

fn segments(s: &str) -> Vec<String> {
    let mut segs = Vec::new();
    let mut rest = s;
    loop {
        let n = rest
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .unwrap_or(rest.len());
        if n == 0 {
            break;
        }
        segs.push(rest[..n].to_string());
        if rest[n..].starts_with("::") && !rest[n + 2..].starts_with('{') {
            rest = &rest[n + 2..];
        } else {
            break;
        }
    }
    segs
}

/// For each crate, the module graph (file modules; a path names the deepest module it enters).
fn module_graphs() -> Vec<(String, BTreeMap<String, BTreeSet<String>>)> {
    let mut graphs = Vec::new();
    for (name, src) in crate_sources() {
        let mut files = Vec::new();
        rs_files(&src, &mut files);
        let modules: BTreeMap<String, PathBuf> = files
            .iter()
            .filter_map(|f| module_of(&src, f).map(|m| (m, f.clone())))
            .collect();
        let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (m, f) in &modules {
            let code = code_of(&std::fs::read_to_string(f).unwrap());
            let deps = edges.entry(m.clone()).or_default();
            for p in crate_paths(&code) {
                // The deepest prefix of the path that is a module file.
                let target = (1..=p.len())
                    .rev()
                    .map(|k| p[..k].join("::"))
                    .find(|cand| modules.contains_key(cand));
                if let Some(t) = target
                    && &t != m
                    && !t.is_empty()
                    // A parent module re-exporting or declaring its child is not a use.
                    && !t.starts_with(&format!("{m}::"))
                    && !m.is_empty()
                {
                    deps.insert(t);
                }
            }
        }
        graphs.push((name, edges));
    }
    graphs
}

/// One circle of a graph, if it has any.
fn find_circle(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        New,
        Open,
        Done,
    }
    fn visit(
        n: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        mark: &mut BTreeMap<String, Mark>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        mark.insert(n.to_string(), Mark::Open);
        stack.push(n.to_string());
        for d in edges.get(n).into_iter().flatten() {
            match mark.get(d.as_str()).copied().unwrap_or(Mark::New) {
                Mark::Open => {
                    let from = stack.iter().position(|s| s == d).unwrap();
                    let mut c = stack[from..].to_vec();
                    c.push(d.clone());
                    return Some(c);
                }
                Mark::New => {
                    if let Some(c) = visit(d, edges, mark, stack) {
                        return Some(c);
                    }
                }
                Mark::Done => {}
            }
        }
        stack.pop();
        mark.insert(n.to_string(), Mark::Done);
        None
    }
    let mut mark = BTreeMap::new();
    for n in edges.keys() {
        if mark.get(n.as_str()).copied().unwrap_or(Mark::New) == Mark::New
            && let Some(c) = visit(n, edges, &mut mark, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

#[test]
fn no_crate_has_an_import_circle() {
    let mut circles = Vec::new();
    for (name, edges) in module_graphs() {
        if let Some(c) = find_circle(&edges) {
            circles.push(format!("{name}: {}", c.join(" -> ")));
        }
    }
    assert!(
        circles.is_empty(),
        "import circles:\n{}",
        circles.join("\n")
    );
}

#[test]
fn the_circle_check_sees_a_circle() {
    // Positive control on a made-up graph, and on the parser.
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    g.entry("a".into()).or_default().insert("b".into());
    g.entry("b".into()).or_default().insert("c".into());
    g.entry("c".into()).or_default().insert("a".into());
    assert_eq!(
        find_circle(&g),
        Some(vec!["a".into(), "b".into(), "c".into(), "a".into()])
    );
    g.get_mut("c").unwrap().clear();
    assert_eq!(find_circle(&g), None);
    let p = crate_paths(
        "use crate::tick::{Phase, TraceRow};\nuse crate::{a::B, c};\nx = $crate::d::E;",
    );
    assert_eq!(
        p,
        vec![
            vec!["tick".to_string()],
            vec!["a".to_string(), "B".to_string()],
            vec!["c".to_string()],
        ]
    );
    // Every crate's graph has modules that use others (the scan reads the sources).
    let graphs = module_graphs();
    let runtime = &graphs.iter().find(|(n, _)| n == "runtime").unwrap().1;
    assert!(runtime.values().any(|d| !d.is_empty()));
}
