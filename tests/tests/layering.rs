//! The layering of DESIGN.md §2, checked on the resolved dependency graph in `Cargo.lock`:
//! `protocol` and `planner` know nothing of Zenoh, tokio or HTTP, and `negotiation`'s core
//! opens no sockets of its own.

use std::collections::{BTreeMap, BTreeSet};

/// Every package in the lock file with its direct dependencies (names only).
fn lock_graph() -> BTreeMap<String, Vec<String>> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.lock");
    let text = std::fs::read_to_string(path).expect("Cargo.lock at the workspace root");
    let lock: toml::Value = toml::from_str(&text).expect("Cargo.lock is TOML");
    let mut graph = BTreeMap::new();
    for pkg in lock["package"].as_array().expect("package list") {
        let name = pkg["name"].as_str().expect("name").to_string();
        let deps = pkg
            .get("dependencies")
            .and_then(|d| d.as_array())
            .map(|d| {
                d.iter()
                    .filter_map(|v| v.as_str())
                    // "name version" when several versions exist: keep the name.
                    .map(|s| s.split(' ').next().unwrap_or(s).to_string())
                    .collect::<Vec<String>>()
            })
            .unwrap_or_default();
        graph.entry(name).or_insert_with(Vec::new).extend(deps);
    }
    graph
}

/// Everything `root` pulls in, transitively. The lock file lists a package's normal, build
/// and dev dependencies together, so this over-approximates: a clean result is a guarantee.
fn closure(graph: &BTreeMap<String, Vec<String>>, root: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut stack = vec![root.to_string()];
    while let Some(n) = stack.pop() {
        if seen.insert(n.clone()) {
            if let Some(deps) = graph.get(&n) {
                stack.extend(deps.iter().cloned());
            }
        }
    }
    seen
}

const NETWORK_CRATES: &[&str] = &["zenoh", "tokio", "reqwest", "hyper", "mio"];

fn assert_free_of_network(krate: &str) {
    let graph = lock_graph();
    assert!(graph.contains_key(krate), "{krate} is not in Cargo.lock");
    let deps = closure(&graph, krate);
    let bad: Vec<_> = NETWORK_CRATES
        .iter()
        .filter(|n| deps.contains(**n))
        .collect();
    assert!(bad.is_empty(), "{krate} depends on {bad:?}");
}

#[test]
fn protocol_knows_no_network() {
    assert_free_of_network("cape-protocol");
}

#[test]
fn planner_knows_no_network() {
    assert_free_of_network("cape-planner");
}

#[test]
fn negotiation_knows_no_network() {
    // Sans-IO: the openai backend's prompts and parsing live here, its HTTP client in the
    // agent (behind `ChatTransport`).
    assert_free_of_network("cape-negotiation");
}

#[test]
fn agent_does_pull_in_zenoh_and_http() {
    // The checks above can fail: the same closure on the agent finds Zenoh and reqwest.
    let graph = lock_graph();
    let deps = closure(&graph, "cape-agent");
    assert!(deps.contains("zenoh"));
    assert!(deps.contains("reqwest"));
}
