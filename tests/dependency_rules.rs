//! The workspace's dependency rules, checked mechanically from `cargo metadata` so they
//! cannot silently break:
//! - `srt-core` depends on no GUI, ONNX or ROS crate (not even transitively) and on no other
//!   workspace crate;
//! - widgets depend on egui and core only: no rendering backend, ONNX, ROS or app crate;
//! - the runtime (`srt-runtime`) depends on no GUI, no simulator and no particular backend
//!   (no ROS or DDS crate: backends come from a factory), and on core and the policy
//!   runtime only;
//! - the screen (`srt-screen`) depends on no simulator and no backend, only on core, the
//!   runtime, the policy runtime and widgets;
//! - the policy runtime (`srt-policy`) depends on core only: not on the console, the
//!   runtime or any GUI;
//! - only the binary's crate (`srt-console`) wires the simulator in.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

use serde_json::Value;

/// egui's own crates: widgets may use them, the core may not.
const EGUI: &[&str] = &["egui", "epaint", "emath", "ecolor"];

/// Crate-name prefixes neither the core nor widgets may pull in: application shells,
/// rendering, windowing, input devices, cameras, physics, ONNX runtimes, ROS and DDS.
const BACKENDS: &[&str] = &[
    "eframe",
    "wgpu",
    "winit",
    "glow",
    "glutin",
    "gilrs",
    "nokhwa",
    "rapier",
    "ort",
    "onnx",
    "tract",
    "openvino",
    "ros2",
    "rustdds",
    "roslibrust",
    "r2r",
    "rclrs",
    "cyclonedds",
];

/// The simulator's own engines (rendering, physics): only the binary may pull them in.
const SIMULATOR: &[&str] = &["rapier", "parry", "wgpu", "naga"];

/// ROS and DDS: only a dVRK backend crate may pull them in.
const ROS: &[&str] = &[
    "ros2",
    "rustdds",
    "roslibrust",
    "r2r",
    "rclrs",
    "cyclonedds",
];

/// GUI shells and windowing.
const WINDOWING: &[&str] = &["eframe", "winit", "glow", "glutin"];

/// What the core may not pull in: no GUI, no ONNX, no ROS.
fn core_forbidden() -> Vec<&'static str> {
    EGUI.iter().chain(BACKENDS).copied().collect()
}

/// The resolved dependency graph: package id → (name, normal/build dependency ids).
struct Graph {
    names: BTreeMap<String, String>,
    deps: BTreeMap<String, Vec<String>>,
    workspace: BTreeSet<String>,
}

impl Graph {
    fn from_metadata(meta: &Value) -> Graph {
        let mut names = BTreeMap::new();
        for p in meta["packages"].as_array().expect("packages") {
            names.insert(
                p["id"].as_str().unwrap().to_owned(),
                p["name"].as_str().unwrap().to_owned(),
            );
        }
        let workspace = meta["workspace_members"]
            .as_array()
            .expect("workspace_members")
            .iter()
            .map(|v| v.as_str().unwrap().to_owned())
            .collect();
        let mut deps = BTreeMap::new();
        for node in meta["resolve"]["nodes"].as_array().expect("resolve.nodes") {
            let id = node["id"].as_str().unwrap().to_owned();
            let mut out = vec![];
            for d in node["deps"].as_array().unwrap() {
                // Dev-dependencies (tests, benches) are not part of what ships.
                let shipped = d["dep_kinds"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|k| k["kind"].is_null() || k["kind"] == "build");
                if shipped {
                    out.push(d["pkg"].as_str().unwrap().to_owned());
                }
            }
            deps.insert(id, out);
        }
        Graph {
            names,
            deps,
            workspace,
        }
    }

    fn id_of(&self, name: &str) -> Option<&String> {
        self.workspace.iter().find(|id| self.names[*id] == name)
    }

    /// Every package reachable from `root` through shipped dependencies, with one path to it.
    fn reachable(&self, root: &str) -> BTreeMap<String, Vec<String>> {
        let mut seen: BTreeMap<String, Vec<String>> = BTreeMap::new();
        let mut stack = vec![(root.to_owned(), vec![self.names[root].clone()])];
        while let Some((id, path)) = stack.pop() {
            for dep in self.deps.get(&id).into_iter().flatten() {
                if !seen.contains_key(dep) {
                    let mut p = path.clone();
                    p.push(self.names[dep].clone());
                    seen.insert(dep.clone(), p.clone());
                    stack.push((dep.clone(), p));
                }
            }
        }
        seen
    }

    /// Violations of "no crate named with one of `forbidden` reachable from `crate_name`, and
    /// no workspace crate outside `allowed_internal`".
    fn violations(
        &self,
        crate_name: &str,
        forbidden: &[&str],
        allowed_internal: &[&str],
    ) -> Vec<String> {
        let Some(root) = self.id_of(crate_name) else {
            return vec![];
        };
        let mut out = vec![];
        for (id, path) in self.reachable(root) {
            let name = &self.names[&id];
            let base = name.trim_start_matches("r-");
            if forbidden.iter().any(|f| {
                base == *f
                    || base.starts_with(&format!("{f}-"))
                    || base.starts_with(&format!("{f}_"))
            }) {
                out.push(format!(
                    "{crate_name} must not depend on `{name}`: {}",
                    path.join(" → ")
                ));
            }
            if self.workspace.contains(&id) && !allowed_internal.contains(&name.as_str()) {
                out.push(format!(
                    "{crate_name} may depend on workspace crates {allowed_internal:?} only, not `{name}`: {}",
                    path.join(" → ")
                ));
            }
        }
        out
    }
}

fn metadata() -> Value {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--locked"])
        .current_dir(srt_tests::workspace_root())
        .output()
        .expect("run cargo metadata");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("cargo metadata JSON")
}

#[test]
fn core_depends_on_no_gui_onnx_or_ros_crate() {
    let graph = Graph::from_metadata(&metadata());
    let core = graph
        .id_of("srt-core")
        .expect("srt-core is a workspace member");
    let reachable: BTreeSet<String> = graph
        .reachable(core)
        .keys()
        .map(|id| graph.names[id].clone())
        .collect();
    // The walk must see the core's real dependencies, or the check below proves nothing.
    for expected in ["nalgebra", "serde", "thiserror"] {
        assert!(
            reachable.contains(expected),
            "walk missed {expected}: {reachable:?}"
        );
    }
    let violations = graph.violations("srt-core", &core_forbidden(), &[]);
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn every_crate_with_a_rule_keeps_it() {
    // (crate, forbidden prefixes, workspace crates it may use). Crates that do not exist
    // yet are skipped; the core always exists, so at least one rule always applies.
    let core = core_forbidden();
    let runtime: Vec<&str> = EGUI
        .iter()
        .chain(WINDOWING)
        .chain(SIMULATOR)
        .chain(ROS)
        .copied()
        .collect();
    let screen: Vec<&str> = WINDOWING
        .iter()
        .chain(SIMULATOR)
        .chain(ROS)
        .copied()
        .collect();
    let policy: Vec<&str> = EGUI
        .iter()
        .chain(WINDOWING)
        .chain(SIMULATOR)
        .chain(ROS)
        .copied()
        .collect();
    let rules: &[(&str, &[&str], &[&str])] = &[
        ("srt-core", &core, &[]),
        ("srt-widgets", BACKENDS, &["srt-core"]),
        ("srt-runtime", &runtime, &["srt-core", "srt-policy"]),
        (
            "srt-screen",
            &screen,
            &["srt-core", "srt-runtime", "srt-policy", "srt-widgets"],
        ),
        ("srt-policy", &policy, &["srt-core"]),
    ];
    let graph = Graph::from_metadata(&metadata());
    let mut applied = 0;
    let mut violations = vec![];
    for (name, forbidden, internal) in rules {
        if graph.id_of(name).is_some() {
            applied += 1;
            violations.extend(graph.violations(name, forbidden, internal));
        }
    }
    assert_eq!(
        applied,
        rules.len(),
        "a crate with a rule is no longer a workspace member: rename the rule with it"
    );
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn only_the_binary_wires_the_simulator_in() {
    let graph = Graph::from_metadata(&metadata());
    let sim = graph
        .id_of("srt-sim")
        .expect("srt-sim is a workspace member")
        .clone();
    // The simulator's own crates reach it by being it or under it.
    let allowed = [
        "srt-console",
        "srt-sim",
        "srt-render",
        "srt-xpbd",
        "srt-tests",
    ];
    let mut users = vec![];
    let mut violations = vec![];
    for id in &graph.workspace {
        let name = &graph.names[id];
        if let Some(path) = graph.reachable(id).get(&sim) {
            users.push(name.clone());
            if !allowed.contains(&name.as_str()) {
                violations.push(format!(
                    "{name} must not depend on the simulator: {}",
                    path.join(" → ")
                ));
            }
        }
    }
    // The walk must see the binary's real edge, or the check proves nothing.
    assert!(users.contains(&"srt-console".to_owned()), "{users:?}");
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn the_checker_catches_a_forbidden_edge() {
    // A synthetic graph: core → nalgebra, core → egui-kit → epaint, core → srt-sim.
    let meta = serde_json::json!({
        "packages": [
            {"id": "core", "name": "srt-core"},
            {"id": "na", "name": "nalgebra"},
            {"id": "kit", "name": "egui-kit"},
            {"id": "ep", "name": "epaint"},
            {"id": "sim", "name": "srt-sim"},
            {"id": "ortx", "name": "ort-sys"},
            {"id": "sorter", "name": "sorted-vec"},
        ],
        "workspace_members": ["core", "sim"],
        "resolve": {"nodes": [
            {"id": "core", "deps": [
                {"pkg": "na", "dep_kinds": [{"kind": null}]},
                {"pkg": "kit", "dep_kinds": [{"kind": null}]},
                {"pkg": "sim", "dep_kinds": [{"kind": null}]},
                {"pkg": "ortx", "dep_kinds": [{"kind": "dev"}]},
                {"pkg": "sorter", "dep_kinds": [{"kind": "build"}]},
            ]},
            {"id": "kit", "deps": [{"pkg": "ep", "dep_kinds": [{"kind": null}]}]},
            {"id": "na", "deps": []}, {"id": "ep", "deps": []}, {"id": "sim", "deps": []},
            {"id": "ortx", "deps": []}, {"id": "sorter", "deps": []},
        ]}
    });
    let graph = Graph::from_metadata(&meta);
    let v = graph.violations("srt-core", &core_forbidden(), &[]);
    assert!(v.iter().any(|s| s.contains("`egui-kit`")), "{v:?}");
    assert!(
        v.iter()
            .any(|s| s.contains("`epaint`: srt-core → egui-kit → epaint")),
        "{v:?}"
    );
    assert!(v.iter().any(|s| s.contains("`srt-sim`")), "{v:?}");
    // Dev-dependencies do not ship; a name merely starting with "ort" is not ONNX Runtime.
    assert!(
        !v.iter()
            .any(|s| s.contains("ort-sys") || s.contains("sorted-vec")),
        "{v:?}"
    );
    assert_eq!(v.len(), 3, "{v:?}");
}
