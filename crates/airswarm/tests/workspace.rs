//! The workspace's layout as the README states it: the crate table lists every crate, each
//! after every crate it depends on, and the front ends link no simulator.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

fn workspace() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

/// Each crate folder's normal dependencies on other crates of the workspace (their keys are
/// their folder names).
fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let mut out = BTreeMap::new();
    for entry in std::fs::read_dir(workspace().join("crates")).unwrap() {
        let dir = entry.unwrap().path();
        let Ok(text) = std::fs::read_to_string(dir.join("Cargo.toml")) else {
            continue;
        };
        let manifest: toml::Table = text.parse().unwrap();
        let name = dir.file_name().unwrap().to_string_lossy().to_string();
        let deps = manifest
            .get("dependencies")
            .and_then(|d| d.as_table())
            .map(|t| {
                t.keys()
                    .filter(|k| workspace().join("crates").join(k).is_dir())
                    .cloned()
                    .collect()
            })
            .unwrap_or_default();
        out.insert(name, deps);
    }
    out
}

fn reaches(graph: &BTreeMap<String, BTreeSet<String>>, from: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![from.to_string()];
    while let Some(n) = todo.pop() {
        for d in graph.get(&n).into_iter().flatten() {
            if seen.insert(d.clone()) {
                todo.push(d.clone());
            }
        }
    }
    seen
}

#[test]
fn the_readme_lists_every_crate_below_what_it_depends_on() {
    let readme = std::fs::read_to_string(workspace().join("README.md")).unwrap();
    let table: Vec<String> = readme
        .lines()
        .filter_map(|l| l.strip_prefix("| `crates/"))
        .filter_map(|l| l.split('`').next())
        .map(str::to_string)
        .collect();
    let graph = graph();
    let listed: BTreeSet<String> = table.iter().cloned().collect();
    let crates: BTreeSet<String> = graph.keys().cloned().collect();
    assert_eq!(listed, crates, "the README's crate table against crates/");
    for (row, name) in table.iter().enumerate() {
        for dep in &graph[name] {
            let at = table.iter().position(|t| t == dep).unwrap();
            assert!(
                at < row,
                "{name} depends on {dep}, which the README lists below it"
            );
        }
    }
}

#[test]
fn the_front_ends_link_no_simulator_and_ros_no_driver() {
    let graph = graph();
    for front in ["dashboard", "ros", "station", "swarm"] {
        assert!(
            !reaches(&graph, front).contains("sim"),
            "{front} links the simulator"
        );
    }
    assert!(!reaches(&graph, "ros").contains("driver"));
    for unwanted in ["encircle", "config"] {
        assert!(!graph["swarm"].contains(unwanted), "swarm uses {unwanted}");
    }
}

/// Every `.rs` file under `dir`.
fn sources(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Each public type name is defined once in the workspace's libraries and binary, so that a
/// name means one thing wherever it is read. Two families keep the names their owners gave
/// them: Parrot's ARSDK messages, generated from Parrot's XML into one module per feature (as
/// Olympe names them), and `ros::msg::Pose`, the mirror of `geometry_msgs/Pose` beside
/// `geometry::Pose`.
#[test]
fn public_type_names_are_unique() {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(workspace().join("crates")).unwrap() {
        sources(&entry.unwrap().path().join("src"), &mut files);
    }
    let mut defined: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for f in files
        .iter()
        .filter(|f| !f.ends_with("anafi/src/generated.rs"))
    {
        let text = std::fs::read_to_string(f).unwrap();
        for line in text.lines() {
            let words: Vec<&str> = line.split_whitespace().collect();
            if let [pub_, kind, name, ..] = words[..] {
                if pub_ == "pub" && ["struct", "enum", "trait", "type"].contains(&kind) {
                    let name: String = name
                        .chars()
                        .take_while(|c| c.is_alphanumeric() || *c == '_')
                        .collect();
                    let at = f
                        .strip_prefix(workspace())
                        .unwrap_or(f)
                        .display()
                        .to_string();
                    defined.entry(name).or_default().push(at);
                }
            }
        }
    }
    let clashes: Vec<String> = defined
        .iter()
        .filter(|(name, at)| at.len() > 1 && name.as_str() != "Pose")
        .map(|(name, at)| format!("{name}: {}", at.join(", ")))
        .collect();
    assert!(
        clashes.is_empty(),
        "defined more than once:\n{}",
        clashes.join("\n")
    );
    assert_eq!(defined["Pose"].len(), 2, "{:?}", defined["Pose"]);
}
