//! Suite files: parsing, validation with file and line, and the generators' promises
//! (deterministic per seed, close conflicting starts for `two_car_challenge`, distinct
//! reachable goals for `random`).

use cape_planner::collision::{footprint_gap, step_clear, World};
use cape_planner::fleet::Fleet;
use cape_planner::geom::Pose;
use cape_planner::map::PlaceKind;
use cape_planner::rrt::{plan_candidates, PlanParams};
use cape_planner::suite::{Suite, SuiteError, SuiteOptions};
use std::path::{Path, PathBuf};

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fleet_configs")
}

/// Writes a suite file naming the shipped fleet `fleet` and returns its path.
fn suite_file(test: &str, fleet: &str, body: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cape-suite-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("suite.toml");
    let fleet = configs().join(fleet);
    std::fs::write(
        &path,
        format!(
            "name = \"t\"\nfleet = {:?}\n{body}",
            fleet.display().to_string()
        ),
    )
    .expect("write the suite");
    path
}

fn load(path: &Path) -> Result<Suite, SuiteError> {
    Suite::load(path, SuiteOptions::default())
}

fn err(test: &str, body: &str) -> String {
    let p = suite_file(test, "parking_lot_2car.toml", body);
    match load(&p) {
        Ok(s) => panic!("{test}: loaded {} episodes", s.episodes.len()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn explicit_episodes_load_in_file_order_with_their_names() {
    let p = suite_file(
        "explicit",
        "parking_lot_2car.toml",
        r#"
[[episode]]
name = "first"
agents = [{id = "car_1", start = "1", goal = "C"}, {id = "car_2", start = "A", goal = "3"}]
[[episode]]
agents = [{id = "a", start = [1200, 905, 0], goal = "8"}]
"#,
    );
    let s = load(&p).unwrap();
    let names: Vec<&str> = s.episodes.iter().map(|e| e.name.as_str()).collect();
    assert_eq!(names, ["first", "ep-002"]);
    assert_eq!(s.episodes[0].agents[1].id, "car_2");
    assert_eq!(
        s.episodes[1].agents[0].start_pose,
        Pose::new(1200.0, 905.0, 0.0)
    );
    assert_eq!(s.episodes[0].at.line, 4);
    // The episode's fleet: the suite's fleet with these agents, loadable from anywhere.
    let text = s.episode_fleet_toml(&s.episodes[0]).unwrap();
    let f = Fleet::from_toml_str(&text, "episode", Path::new("/nonexistent")).unwrap();
    assert_eq!(f.agents.len(), 2);
    assert_eq!(f.agents[0].goal_pose, s.fleet.map.place("C").unwrap().pose);
    assert_eq!(f.world.max_steps, s.fleet.world.max_steps);
}

#[test]
fn bad_suites_are_refused_with_file_line_and_reason() {
    let e = err("gen", "generator = \"spiral\"\nepisodes = 3\n");
    assert!(
        e.contains("suite.toml:3") && e.contains("unknown generator \"spiral\""),
        "{e}"
    );
    assert!(e.contains("two_car_challenge, random"), "{e}");

    let e = err("key", "colour = 1\n");
    assert!(e.contains("suite.toml:3") && e.contains("colour"), "{e}");

    let e = err("count", "generator = \"random\"\nvehicles = 2\n");
    assert!(e.contains("needs `episodes`"), "{e}");

    let e = err(
        "zero",
        "generator = \"random\"\nvehicles = 2\nepisodes = 0\n",
    );
    assert!(e.contains("suite.toml:5") && e.contains("episodes"), "{e}");

    let e = err("novehicles", "generator = \"random\"\nepisodes = 2\n");
    assert!(e.contains("needs `vehicles`"), "{e}");

    let e = err(
        "twocar3",
        "generator = \"two_car_challenge\"\nepisodes = 2\nvehicles = 3\n",
    );
    assert!(e.contains("exactly 2"), "{e}");

    let e = err("orphan", "seed = 4\n");
    assert!(
        e.contains("suite.toml:3") && e.contains("no `generator`"),
        "{e}"
    );

    let e = err("empty", "");
    assert!(e.contains("no episodes"), "{e}");

    // An impossible explicit episode: an unknown place, named by line, episode, agent, key.
    let e = err(
        "place",
        "[[episode]]\nname = \"bad\"\nagents = [\n  {id = \"car_1\", start = \"1\", goal = \"Z9\"},\n]\n",
    );
    assert!(e.contains("suite.toml:6"), "{e}");
    assert!(
        e.contains("episode \"bad\", agent \"car_1\": key goal"),
        "{e}"
    );
    assert!(e.contains("unknown place \"Z9\""), "{e}");

    let e = err(
        "shared",
        "[[episode]]\nagents = [{id = \"a\", start = \"1\", goal = \"2\"}, {id = \"b\", start = \"1\", goal = \"3\"}]\n",
    );
    assert!(e.contains("starts where agent \"a\" starts"), "{e}");

    let e = err(
        "inside",
        "[[episode]]\nagents = [{id = \"a\", start = [350, 300, 0], goal = \"2\"}]\n",
    );
    assert!(e.contains("inside obstacle \"island_nw\""), "{e}");

    // A fleet that does not load: its own error, after the suite's line.
    let dir = std::env::temp_dir().join(format!("cape-suite-{}-nofleet", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("s.toml");
    std::fs::write(&p, "name = \"t\"\nfleet = \"missing.toml\"\n").unwrap();
    let e = load(&p).unwrap_err().to_string();
    assert!(e.contains("s.toml:2") && e.contains("missing.toml"), "{e}");
}

fn alone(world: &World, start: Pose, goal: Pose, seed: u64) -> Vec<Pose> {
    let params = PlanParams {
        seed,
        ..PlanParams::default()
    };
    let c = plan_candidates(world, start, goal, &[], &params).expect("a path alone");
    c.into_iter()
        .min_by_key(|c| c.path.len())
        .map(|c| c.path)
        .expect("a candidate")
}

#[test]
fn two_car_challenge_draws_close_starts_whose_paths_conflict() {
    let p = suite_file(
        "challenge",
        "parking_lot_2car.toml",
        "generator = \"two_car_challenge\"\nepisodes = 4\nseed = 11\n",
    );
    let s = load(&p).unwrap();
    assert_eq!(s.episodes.len(), 4);
    let v = s.fleet.vehicle;
    let world = World::new(&s.fleet.map, v);
    for e in &s.episodes {
        let [a, b] = e.agents.as_slice() else {
            panic!("{}: {} agents", e.name, e.agents.len());
        };
        let d = a.start_pose.distance(&b.start_pose);
        assert!(
            d <= 3.0 * v.footprint.length + 1.0,
            "{}: starts {d} apart",
            e.name
        );
        assert!(
            footprint_gap(&v.footprint, &a.start_pose, &v.footprint, &b.start_pose) >= v.separation
        );
        // Each can reach its goal alone (planned as the simulator plans optimal steps), and
        // driven at once the two shortest paths meet.
        let seed = s.fleet.world.seed;
        let (pa, pb) = (
            alone(&world, a.start_pose, a.goal_pose, seed),
            alone(&world, b.start_pose, b.goal_pose, seed),
        );
        let at = |p: &[Pose], k: usize| p[k.min(p.len() - 1)];
        let n = pa.len().max(pb.len()) - 1;
        let exits = |g: &cape_planner::fleet::AgentSpec| {
            g.goal_place(&s.fleet.map)
                .is_some_and(|p| p.kind == PlaceKind::Exit)
        };
        let meets = (0..n).any(|k| {
            let gone = (exits(a) && k + 1 >= pa.len()) || (exits(b) && k + 1 >= pb.len());
            !gone
                && !step_clear(
                    &v.footprint,
                    &at(&pa, k),
                    &at(&pa, k + 1),
                    &v.footprint,
                    &at(&pb, k),
                    &at(&pb, k + 1),
                    v.separation,
                )
        });
        assert!(meets, "{}: the planner-only paths never meet", e.name);
    }
}

#[test]
fn generators_are_deterministic_per_seed_and_a_prefix_is_stable() {
    let body = |n: u32, seed: u64| {
        format!("generator = \"random\"\nvehicles = 3\nepisodes = {n}\nseed = {seed}\n")
    };
    let a = load(&suite_file("det_a", "parking_lot_3car.toml", &body(3, 5))).unwrap();
    let b = load(&suite_file("det_b", "parking_lot_3car.toml", &body(3, 5))).unwrap();
    let c = load(&suite_file("det_c", "parking_lot_3car.toml", &body(2, 5))).unwrap();
    let d = load(&suite_file("det_d", "parking_lot_3car.toml", &body(3, 6))).unwrap();
    let agents = |s: &Suite| -> Vec<Vec<cape_planner::fleet::AgentSpec>> {
        s.episodes.iter().map(|e| e.agents.clone()).collect()
    };
    assert_eq!(agents(&a), agents(&b));
    assert_eq!(agents(&a)[..2], agents(&c)[..]);
    assert_ne!(agents(&a), agents(&d));
    // --seed overrides the file's seed.
    let e = Suite::load(
        suite_file("det_e", "parking_lot_3car.toml", &body(3, 5)),
        SuiteOptions { seed: Some(6) },
    )
    .unwrap();
    assert_eq!(agents(&e), agents(&d));
}

#[test]
fn random_draws_distinct_starts_and_parked_goals() {
    let p = suite_file(
        "random",
        "parking_lot_6car.toml",
        "generator = \"random\"\nvehicles = [6, 4]\nepisodes = 4\nseed = 3\n",
    );
    let s = load(&p).unwrap();
    let counts: Vec<usize> = s.episodes.iter().map(|e| e.agents.len()).collect();
    assert_eq!(counts, [6, 4, 6, 4]);
    let map = &s.fleet.map;
    for e in &s.episodes {
        for (i, a) in e.agents.iter().enumerate() {
            assert_eq!(a.id, format!("car_{}", i + 1));
            for b in &e.agents[..i] {
                assert_ne!(a.start_pose, b.start_pose, "{}", e.name);
                let parks = |x: &cape_planner::fleet::AgentSpec| {
                    x.goal_place(map).is_some_and(|p| p.kind != PlaceKind::Exit)
                };
                if parks(a) && parks(b) {
                    assert_ne!(a.goal_pose, b.goal_pose, "{}", e.name);
                }
            }
            for b in &e.agents {
                if a.goal_place(map).is_some_and(|p| p.kind != PlaceKind::Exit) {
                    assert_ne!(a.goal_pose, b.start_pose, "{}: a goal on a start", e.name);
                }
            }
        }
    }
}
