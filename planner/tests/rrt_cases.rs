//! Example cases of the candidate planner and the peer prediction on the parking lot:
//! determinism, the single-path switch, the routes the lot has, blockers, prediction.

#[path = "rrt_fixture.rs"]
mod fixture;

use cape_planner::collision::World;
use cape_planner::geom::{Pose, VehicleParams};
use cape_planner::homotopy::HomotopySpace;
use cape_planner::map::Map;
use cape_planner::predict::{predict_peers, PeerInput};
use cape_planner::rrt::{plan_candidates, PlanError, PlanParams};

fn lot() -> (Map, World) {
    let map = fixture::parking_lot();
    let world = World::new(&map, VehicleParams::default());
    (map, world)
}

#[test]
fn same_seed_same_candidates() {
    let (map, world) = lot();
    let (a, b) = (fixture::spot(&map, "1"), fixture::spot(&map, "C"));
    for seed in [0, 1, 42] {
        let params = PlanParams {
            seed,
            ..PlanParams::default()
        };
        let first = plan_candidates(&world, a, b, &[], &params).expect("plan");
        let again = plan_candidates(&world, a, b, &[], &params).expect("plan");
        assert_eq!(first, again, "seed {seed}");
        // A fresh world (its own grid) gives the same answer too.
        let fresh = World::new(&map, VehicleParams::default());
        assert_eq!(
            plan_candidates(&fresh, a, b, &[], &params).expect("plan"),
            first
        );
    }
}

#[test]
fn single_path_returns_one() {
    let (map, world) = lot();
    let (a, b) = (fixture::spot(&map, "9"), fixture::spot(&map, "4"));
    let params = PlanParams {
        single_path: true,
        ..PlanParams::default()
    };
    let c = plan_candidates(&world, a, b, &[], &params).expect("plan");
    assert_eq!(c.len(), 1);
    assert_eq!(c[0].index, 0);
    let k1 = PlanParams {
        k: 1,
        ..PlanParams::default()
    };
    assert_eq!(
        plan_candidates(&world, a, b, &[], &k1).expect("plan").len(),
        1
    );
}

#[test]
fn a_neighbouring_bay_is_reached_with_every_seed() {
    // Two bays of one row, with the cars facing the same way: the car backs out, and must end
    // facing into the other bay. String pulling draws the path tight against the row, where
    // no half turn fits; these seeds (each of them failed once, of 79 200 plans between every
    // pair of places) found only that tight path of the one short class, and gave up on it.
    let (map, world) = lot();
    for (from, to, seed) in [
        ("2", "3", 2),
        ("2", "3", 30),
        ("2", "3", 238),
        ("3", "2", 27),
        ("4", "2", 27),
        ("3", "4", 42),
        ("6", "5", 27),
        ("5", "6", 93),
        ("C", "A", 4),
        ("B", "C", 96),
    ] {
        let (a, b) = (fixture::spot(&map, from), fixture::spot(&map, to));
        for k in 1..=3 {
            let params = PlanParams {
                k,
                seed,
                ..PlanParams::default()
            };
            let c = plan_candidates(&world, a, b, &[], &params)
                .unwrap_or_else(|e| panic!("{from}->{to} seed {seed} k {k}: {e}"));
            let last = c[0].path.last().copied();
            assert_eq!(
                last,
                Some(b),
                "{from}->{to} seed {seed}: ends at the goal pose"
            );
            assert!(
                world.check_path(&c[0].path).is_ok(),
                "{from}->{to} seed {seed}"
            );
        }
    }
}

#[test]
fn the_lot_has_two_routes_round_the_middle_block() {
    // The bay rows in the middle are one hole (cars and curbs no car fits between); the
    // north row and the corner islands hang off the fences. So between far spots there are
    // exactly two routes: west of the block and east of it.
    let (map, world) = lot();
    let space = HomotopySpace::new(&world);
    assert_eq!(space.hole_count(), 1);
    assert!(space.is_exact());
    for (from, to) in [("1", "C"), ("9", "4"), ("2", "8")] {
        let (a, b) = (fixture::spot(&map, from), fixture::spot(&map, to));
        let mut seen = Vec::new();
        for seed in 0..4 {
            let params = PlanParams {
                seed,
                ..PlanParams::default()
            };
            let c = plan_candidates(&world, a, b, &[], &params).expect("plan");
            assert!(c.len() <= 2, "{from}->{to}: {} candidates", c.len());
            assert!(!c.is_empty());
            for cand in &c {
                // West of the block means x < 680 beside it, east means x > 3320.
                let beside = |p: &&Pose| p.y > 1220.0 && p.y < 2340.0;
                let west = cand.path.iter().filter(beside).any(|p| p.x < 680.0);
                let east = cand.path.iter().filter(beside).any(|p| p.x > 3320.0);
                assert!(west != east, "{from}->{to}: a route goes both ways round");
                seen.push((west, cand.class.to_string()));
            }
        }
        // Over a few seeds both routes show up, each always with the same class string.
        let west: Vec<_> = seen.iter().filter(|s| s.0).map(|s| &s.1).collect();
        let east: Vec<_> = seen.iter().filter(|s| !s.0).map(|s| &s.1).collect();
        assert!(
            !west.is_empty() && !east.is_empty(),
            "{from}->{to}: {seen:?}"
        );
        assert!(west.iter().all(|c| *c == west[0]));
        assert!(east.iter().all(|c| *c == east[0]));
        assert_ne!(west[0], east[0]);
    }
}

#[test]
fn a_parked_peer_closes_a_route() {
    // A car standing across the west cross aisle leaves only the east route from bay 1 to
    // bay 9 (which opens on the south aisle).
    let (map, world) = lot();
    let (a, b) = (fixture::spot(&map, "1"), fixture::spot(&map, "9"));
    let free = plan_candidates(&world, a, b, &[], &PlanParams::default()).expect("plan");
    assert!(free.iter().any(|c| c.path.iter().any(|p| p.x < 680.0)));
    let blocker = Pose::new(355.0, 1500.0, 0.0);
    let blocked = plan_candidates(&world, a, b, &[blocker], &PlanParams::default()).expect("plan");
    let with = world.with_vehicles(&[blocker]);
    for c in &blocked {
        assert!(with.check_path(&c.path).is_ok());
        assert!(c
            .path
            .iter()
            .all(|p| p.x > 680.0 || p.y < 1200.0 || p.y > 1800.0));
    }
}

#[test]
fn a_blocker_touching_the_start_is_ignored() {
    let (map, world) = lot();
    let (a, b) = (fixture::spot(&map, "2"), fixture::spot(&map, "3"));
    // Right next to the start, closer than the separation.
    let too_close = Pose::new(a.x + 230.0, a.y, a.theta);
    let c = plan_candidates(&world, a, b, &[too_close], &PlanParams::default()).expect("plan");
    assert!(!c.is_empty());
    assert!(world.check_path(&c[0].path).is_ok());
}

#[test]
fn typed_errors() {
    let (map, world) = lot();
    let ok = fixture::spot(&map, "1");
    let in_car = Pose::new(1200.0, 310.0, 90.0); // parked_car_1
    let p = PlanParams::default();
    match plan_candidates(&world, in_car, ok, &[], &p) {
        Err(PlanError::StartInCollision { what, .. }) => assert_eq!(what, "obstacle parked_car_1"),
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        plan_candidates(&world, ok, in_car, &[], &p),
        Err(PlanError::GoalInCollision { .. })
    ));
    let outside = Pose::new(-500.0, 100.0, 0.0);
    assert!(matches!(
        plan_candidates(&world, outside, ok, &[], &p),
        Err(PlanError::StartInCollision { .. })
    ));
    let e = plan_candidates(&world, ok, Pose::new(f64::NAN, 1.0, 0.0), &[], &p);
    assert!(matches!(
        e,
        Err(PlanError::InvalidPose { which: "goal", .. })
    ));
    assert!(e
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default()
        .contains("goal"));
    let bad = PlanParams {
        goal_bias: 2.0,
        ..PlanParams::default()
    };
    assert!(matches!(
        plan_candidates(&world, ok, fixture::spot(&map, "2"), &[], &bad),
        Err(PlanError::InvalidParams { .. })
    ));
    // Bay 1 boxed in by cars standing in its mouth: no path.
    let boxed = [Pose::new(880.0, 905.0, 0.0), Pose::new(880.0, 700.0, 0.0)];
    let tiny = PlanParams {
        max_iterations: 300,
        ..PlanParams::default()
    };
    assert_eq!(
        plan_candidates(&world, ok, fixture::spot(&map, "C"), &boxed, &tiny),
        Err(PlanError::NoPath { iterations: 300 })
    );
}

#[test]
fn leaving_a_bay_backwards_and_parking_nose_in() {
    // Bay 1 faces north (-90): the car backs out south, and parks nose-in at bay C
    // (facing north) by driving in forwards, with no half turn inside either bay.
    let (map, world) = lot();
    let (a, b) = (fixture::spot(&map, "1"), fixture::spot(&map, "C"));
    let c = plan_candidates(&world, a, b, &[], &PlanParams::default()).expect("plan");
    for cand in &c {
        let p = &cand.path;
        // Still in the bay (y < 590): heading stays north.
        for w in p.iter().take_while(|w| w.y < 590.0) {
            assert!((w.theta + 90.0).abs() < 1e-6, "{w:?}");
        }
        let in_bay = |w: &&Pose| w.y > 1780.0 && w.y < 2340.0 && (w.x - b.x).abs() < 160.0;
        for w in p.iter().rev().take_while(in_bay) {
            assert!((w.theta + 90.0).abs() < 1e-6, "{w:?}");
        }
    }
}

#[test]
fn prediction_follows_goals_paths_and_stays() {
    let (map, world) = lot();
    let given = vec![
        fixture::spot(&map, "3"),
        Pose::new(2160.0, 460.0, -90.0),
        Pose::new(2160.0, 610.0, -90.0),
    ];
    let peers = vec![
        PeerInput {
            id: "car_2".into(),
            pose: fixture::spot(&map, "4"),
            goal: Some(fixture::spot(&map, "9")),
            path: None,
        },
        PeerInput {
            id: "car_3".into(),
            pose: given[0],
            goal: None,
            path: Some(given.clone()),
        },
        PeerInput {
            id: "car_4".into(),
            pose: fixture::spot(&map, "A"),
            goal: None,
            path: None,
        },
    ];
    let p = predict_peers(&world, &peers, 3);
    assert_eq!(
        p.iter().map(|x| x.id.as_str()).collect::<Vec<_>>(),
        ["car_2", "car_3", "car_4"]
    );
    let w = &p[0].waypoints;
    assert_eq!(w[0], peers[0].pose);
    assert_eq!(w.last().copied(), peers[0].goal);
    // Planned around the other peers where they stand.
    let others = world.with_vehicles(&[peers[1].pose, peers[2].pose]);
    assert!(others.check_path(w).is_ok());
    assert_eq!(p[1].waypoints, given);
    assert_eq!(p[2].waypoints, vec![peers[2].pose]);
    assert_eq!(predict_peers(&world, &peers, 3), p, "deterministic");
    // The shortest route (k = 1 returns the direct one): no longer than the best of k = 3.
    let best = plan_candidates(
        &world,
        peers[0].pose,
        fixture::spot(&map, "9"),
        &[peers[1].pose, peers[2].pose],
        &PlanParams::default(),
    )
    .expect("plan");
    let len = |p: &[Pose]| p.windows(2).map(|w| w[0].distance(&w[1])).sum::<f64>();
    assert!(
        len(w) <= best[0].length * 1.25,
        "{} vs {}",
        len(w),
        best[0].length
    );
}

#[test]
fn prediction_falls_back_without_blockers_then_stays() {
    let (map, world) = lot();
    // car_2's goal is bay 9, whose mouth car_3 stands in: planned without the others.
    let goal = fixture::spot(&map, "9");
    let peers = vec![
        PeerInput {
            id: "car_2".into(),
            pose: fixture::spot(&map, "1"),
            goal: Some(goal),
            path: None,
        },
        PeerInput {
            id: "car_3".into(),
            pose: Pose::new(880.0, 2500.0, 0.0),
            goal: None,
            path: None,
        },
        // A goal inside a parked car: stays put.
        PeerInput {
            id: "car_4".into(),
            pose: fixture::spot(&map, "B"),
            goal: Some(Pose::new(1200.0, 310.0, 0.0)),
            path: None,
        },
    ];
    let p = predict_peers(&world, &peers, 0);
    assert_eq!(p[0].waypoints.last().copied(), Some(goal));
    assert!(world.check_path(&p[0].waypoints).is_ok());
    assert_eq!(p[2].waypoints, vec![peers[2].pose]);
}
