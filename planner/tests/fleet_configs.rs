//! Loads and validates every file under `fleet_configs/`.
//!
//! Each file is classified by where it is and how its name ends, and checked by the loader
//! for its kind:
//!
//! | file | check |
//! |---|---|
//! | `maps/*.toml` | [`Map::load`] |
//! | `*.toml` at the top level | [`Fleet::load`] (which loads its map too) |
//! | `scenes/*.json` | [`Scene::load`] (which loads its map too) |
//! | `suites/*.toml` | [`Suite::load`] (which loads its fleet and draws every generated episode); the simulator's footprint checks of each episode are `cape-sim bench`'s |
//! | `zenoh/*.json5` | skipped here: Zenoh configs are checked by `cape-agent`, which owns the Zenoh dependency |
//! | `*.md`, `*.txt` anywhere | skipped: documentation |
//!
//! Any other file fails the test: add a rule here when you add a new kind of file.

use cape_planner::fleet::Fleet;
use cape_planner::map::Map;
use cape_planner::scene::Scene;
use cape_planner::suite::{Suite, SuiteOptions};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fleet_configs")
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Map,
    Fleet,
    Scene,
    Suite,
    Skip(&'static str),
}

/// The kind of a file, from its path relative to `fleet_configs/`; `None` when no rule
/// covers it.
fn classify(rel: &Path) -> Option<Kind> {
    let ext = rel.extension().and_then(|e| e.to_str()).unwrap_or("");
    let dirs: Vec<&str> = rel
        .parent()
        .map(|p| p.iter().filter_map(|c| c.to_str()).collect())
        .unwrap_or_default();
    if matches!(ext, "md" | "txt") {
        return Some(Kind::Skip("documentation"));
    }
    match (dirs.as_slice(), ext) {
        ([], "toml") => Some(Kind::Fleet),
        (["maps"], "toml") => Some(Kind::Map),
        (["scenes"], "json") => Some(Kind::Scene),
        (["suites"], "toml") => Some(Kind::Suite),
        (["zenoh"], "json5") => Some(Kind::Skip("Zenoh config, checked by cape-agent")),
        (["systemd"], "service" | "env") => Some(Kind::Skip("systemd unit, checked by cape-agent")),
        _ => None,
    }
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("readable directory entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, out);
        } else {
            out.push(p);
        }
    }
}

fn check_suite(path: &Path) -> Result<(), String> {
    Suite::load(path, SuiteOptions::default())
        .map(|_| ())
        .map_err(|e| e.to_string())
}

#[test]
fn every_file_loads() {
    let root = root();
    let mut files = Vec::new();
    walk(&root, &mut files);
    let mut failures = Vec::new();
    let mut loaded = Vec::new();
    for path in &files {
        let rel = path.strip_prefix(&root).unwrap().to_path_buf();
        let result = match classify(&rel) {
            None => Err("no rule for this file: add one to planner/tests/fleet_configs.rs".into()),
            Some(Kind::Skip(_)) => continue,
            Some(Kind::Map) => Map::load(path).map(|_| ()).map_err(|e| e.to_string()),
            Some(Kind::Fleet) => Fleet::load(path).map(|_| ()).map_err(|e| e.to_string()),
            Some(Kind::Scene) => Scene::load(path).map(|_| ()).map_err(|e| e.to_string()),
            Some(Kind::Suite) => check_suite(path),
        };
        match result {
            Ok(()) => loaded.push(rel),
            Err(e) => failures.push(format!("{}: {e}", rel.display())),
        }
    }
    assert!(failures.is_empty(), "failed:\n{}", failures.join("\n"));
    // The files this crate ships are all there and were checked.
    for want in [
        "maps/parking_lot.toml",
        "parking_lot_2car.toml",
        "parking_lot_3car.toml",
        "parking_lot_6car.toml",
        "scenes/head_on_aisle.json",
        "scenes/aisle_end_crossing.json",
        "scenes/back_out.json",
        "suites/two_car.toml",
        "suites/three_car.toml",
        "suites/six_car.toml",
        "suites/scale.toml",
    ] {
        assert!(
            loaded.iter().any(|p| p == Path::new(want)),
            "{want} was not loaded"
        );
    }
}

#[test]
fn classification_rules() {
    let c = |p: &str| classify(Path::new(p));
    assert_eq!(c("maps/parking_lot.toml"), Some(Kind::Map));
    assert_eq!(c("parking_lot_2car.toml"), Some(Kind::Fleet));
    assert_eq!(c("scenes/back_out.json"), Some(Kind::Scene));
    assert_eq!(c("suites/two_car.toml"), Some(Kind::Suite));
    assert!(matches!(c("zenoh/laptop.json5"), Some(Kind::Skip(_))));
    assert!(matches!(c("scenes/README.md"), Some(Kind::Skip(_))));
    assert_eq!(c("maps/parking_lot.json"), None);
    assert_eq!(c("scenes/deep/x.json"), None);
    assert_eq!(c("notes.yaml"), None);
}

#[test]
fn shipped_fleets() {
    let root = root();
    for (file, n) in [
        ("parking_lot_2car.toml", 2),
        ("parking_lot_3car.toml", 3),
        ("parking_lot_6car.toml", 6),
    ] {
        let f = Fleet::load(root.join(file)).unwrap();
        assert_eq!(f.name, "lot");
        assert_eq!(f.map.name, "parking_lot");
        assert_eq!(f.agents.len(), n, "{file}");
        assert!(!f.language.uses_openai(), "{file}");
        assert_eq!(f.world.trigger_radius, 700.0);
        assert_eq!(f.world.cooldown_steps, 3);
        assert_eq!(f.world.max_hold_steps, 10);
        for (i, a) in f.agents.iter().enumerate() {
            assert_eq!(a.id, format!("car_{}", i + 1), "{file}");
        }
    }
    // The 2-car fleet is head-on: on one aisle line, facing each other (car_1 west of car_2
    // facing east), each heading past the other.
    let f = Fleet::load(root.join("parking_lot_2car.toml")).unwrap();
    let (a, b) = (&f.agents[0], &f.agents[1]);
    assert_eq!(a.start_pose.y, b.start_pose.y);
    assert!(a.start_pose.x < b.start_pose.x);
    assert_eq!((a.start_pose.theta, b.start_pose.theta), (0.0, 180.0));
    assert!(a.goal_pose.x >= b.start_pose.x && b.goal_pose.x <= a.start_pose.x);
}

#[test]
fn shipped_scenes() {
    let dir = root().join("scenes");
    let s = Scene::load(dir.join("head_on_aisle.json")).unwrap();
    assert_eq!(s.peers.len(), 1);
    assert_eq!(s.agent.pose.y, s.peers[0].pose.y);
    let s = Scene::load(dir.join("back_out.json")).unwrap();
    assert_eq!(s.agent.pose, s.map.place("5").unwrap().pose);
    assert!(matches!(
        s.peers[0].intent,
        cape_planner::scene::PeerIntent::Path(_)
    ));
    assert_eq!(s.peers[1].intent, cape_planner::scene::PeerIntent::Stay);
    let s = Scene::load(dir.join("aisle_end_crossing.json")).unwrap();
    assert_eq!(
        s.map.place_kind("8"),
        Some(cape_planner::map::PlaceKind::Exit)
    );
    assert_eq!(s.agent.goal_pose, s.map.place("8").unwrap().pose);
}
