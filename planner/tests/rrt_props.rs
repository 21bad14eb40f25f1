//! Property tests of the candidate planner: on the shipped parking lot, the inline lot and
//! random maps, every candidate is collision-free under the exact motion model, made of
//! steps no longer than `max_step`, starts at the start pose and ends at the goal pose, and
//! the candidates are in pairwise distinct homotopy classes (the class each reports being
//! the class of its own path). Case counts are modest so the suite stays quick in debug.

#[path = "rrt_fixture.rs"]
mod fixture;

use cape_planner::collision::{footprint_gap, World};
use cape_planner::geom::{Point, Pose, VehicleParams};
use cape_planner::homotopy::HomotopySpace;
use cape_planner::map::{Map, Obstacle, ObstacleKind};
use cape_planner::rrt::{plan_candidates, plan_path, Candidate, PlanError, PlanParams};
use proptest::prelude::*;
use std::sync::OnceLock;

/// The shipped lot and the inline lot, each with its world (built once: the clearance grid
/// is shared by every case).
fn lots() -> &'static [(Map, World)] {
    static LOTS: OnceLock<Vec<(Map, World)>> = OnceLock::new();
    LOTS.get_or_init(|| {
        [fixture::parking_lot(), fixture::inline_parking_lot()]
            .into_iter()
            .map(|m| {
                let w = World::new(&m, VehicleParams::default());
                (m, w)
            })
            .collect()
    })
}

/// Checks every promise a candidate list makes, for a world with these blockers.
fn check_candidates(
    world: &World,
    start: Pose,
    goal: Pose,
    blockers: &[Pose],
    k: usize,
    cands: &[Candidate],
) -> Result<(), TestCaseError> {
    let v = *world.vehicle();
    let with = world.with_vehicles(blockers);
    let space = HomotopySpace::new(&with);
    prop_assert!(
        !cands.is_empty() && cands.len() <= k,
        "{} candidates",
        cands.len()
    );
    for (i, c) in cands.iter().enumerate() {
        prop_assert_eq!(c.index, i);
        prop_assert_eq!(c.path[0], start, "waypoint 0 is the start");
        prop_assert_eq!(
            c.path.last().copied(),
            Some(goal),
            "last waypoint is the goal"
        );
        for (s, w) in c.path.windows(2).enumerate() {
            let d = w[0].distance(&w[1]);
            prop_assert!(
                d <= v.max_step * (1.0 + 1e-9) + 1e-9,
                "candidate {} step {} is {} long",
                i,
                s + 1,
                d
            );
        }
        prop_assert!(
            world.check_path(&c.path).is_ok(),
            "candidate {} collides: {:?}",
            i,
            world.check_path(&c.path)
        );
        prop_assert!(
            with.check_path(&c.path).is_ok(),
            "candidate {} comes within separation of a blocker: {:?}",
            i,
            with.check_path(&c.path)
        );
        for b in blockers {
            for p in &c.path {
                prop_assert!(
                    footprint_gap(&v.footprint, p, &v.footprint, b) >= v.separation - 1e-6
                );
            }
        }
        prop_assert_eq!(
            &space.class_of(&c.path),
            &c.class,
            "reported class is the path's"
        );
        let len: f64 = c.path.windows(2).map(|w| w[0].distance(&w[1])).sum();
        prop_assert!((len - c.length).abs() < 1e-6);
        if i > 0 {
            prop_assert!(cands[i - 1].length <= c.length, "sorted by length");
        }
        for d in &cands[..i] {
            prop_assert_ne!(&d.class, &c.class, "two candidates in one class");
            prop_assert_ne!(d.class.to_string(), c.class.to_string());
        }
    }
    Ok(())
}

/// A pose the vehicle may stand at near (x, y): the first free one, heading `theta` or
/// square to it, on a spiral out to 500 units (or `None`).
fn free_pose(world: &World, x: f64, y: f64, theta: f64) -> Option<Pose> {
    let margin = world.vehicle().safety_margin;
    for ring in 0..=10 {
        let r = 50.0 * ring as f64;
        let around = if ring == 0 { 1 } else { 8 * ring };
        for k in 0..around {
            let a = std::f64::consts::TAU * k as f64 / around as f64;
            for t in [theta, theta + 90.0] {
                let p = Pose::new(x + r * a.cos(), y + r * a.sin(), t);
                if world.pose_clearance(&p).distance >= margin {
                    return Some(p);
                }
            }
        }
    }
    None
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, .. ProptestConfig::default() })]

    /// Between any two places of either lot.
    #[test]
    fn between_places(lot in 0usize..2, a in 0usize..12, b in 0usize..12, seed in any::<u64>(), k in 1usize..4) {
        let (map, world) = &lots()[lot];
        prop_assume!(a != b);
        let (start, goal) = (map.places[a].pose, map.places[b].pose);
        let params = PlanParams { k, seed, ..PlanParams::default() };
        let cands = plan_candidates(world, start, goal, &[], &params);
        prop_assert!(cands.is_ok(), "{:?}", cands.err());
        check_candidates(world, start, goal, &[], k, &cands.unwrap())?;
    }

    /// Between random free poses, with another vehicle standing somewhere as a blocker.
    #[test]
    fn random_poses_with_a_blocker(
        lot in 0usize..2,
        s in (300.0..3700.0f64, 300.0..2700.0f64, -180.0..180.0f64),
        g in (300.0..3700.0f64, 300.0..2700.0f64, -180.0..180.0f64),
        blocker in (300.0..3700.0f64, 300.0..2700.0f64, -180.0..180.0f64),
        seed in any::<u64>(),
    ) {
        let (_, world) = &lots()[lot];
        let start = free_pose(world, s.0, s.1, s.2);
        let goal = free_pose(world, g.0, g.1, g.2);
        let blocker = free_pose(world, blocker.0, blocker.1, blocker.2);
        prop_assume!(start.is_some() && goal.is_some() && blocker.is_some());
        let (start, goal, blocker) = (start.unwrap(), goal.unwrap(), blocker.unwrap());
        let v = world.vehicle();
        // A blocker the planner would ignore (touching start or goal) is no test of it.
        prop_assume!(footprint_gap(&v.footprint, &start, &v.footprint, &blocker) >= v.separation);
        prop_assume!(footprint_gap(&v.footprint, &goal, &v.footprint, &blocker) >= v.separation);
        let params = PlanParams { seed, ..PlanParams::default() };
        match plan_candidates(world, start, goal, &[blocker], &params) {
            Ok(c) => check_candidates(world, start, goal, &[blocker], 3, &c)?,
            // A random pose may be boxed in (say, in a bay whose mouth the blocker closes).
            Err(PlanError::NoPath { .. }) => {}
            Err(e) => prop_assert!(false, "{e}"),
        }
    }

    /// The one path without its class is the path of the one candidate with it: the same
    /// path (or the same error) between random free poses among random blockers, whether
    /// the straight line is free (no homotopy space built) or not (the full search).
    #[test]
    fn the_path_without_its_class_is_the_first_candidate(
        lot in 0usize..2,
        s in (300.0..3700.0f64, 300.0..2700.0f64, -180.0..180.0f64),
        g in (300.0..3700.0f64, 300.0..2700.0f64, -180.0..180.0f64),
        blockers in prop::collection::vec((300.0..3700.0f64, 300.0..2700.0f64, -180.0..180.0f64), 0..4),
        straight in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let (_, world) = &lots()[lot];
        let start = free_pose(world, s.0, s.1, s.2);
        prop_assume!(start.is_some());
        let start = start.unwrap();
        // Half the cases drive straight along the start's heading, where the line is often free.
        let goal = if straight {
            let (dx, dy) = (start.theta.to_radians().cos(), start.theta.to_radians().sin());
            free_pose(world, start.x + 900.0 * dx, start.y + 900.0 * dy, start.theta)
        } else {
            free_pose(world, g.0, g.1, g.2)
        };
        prop_assume!(goal.is_some());
        let goal = goal.unwrap();
        let blockers: Vec<Pose> = blockers
            .iter()
            .filter_map(|&(x, y, t)| free_pose(world, x, y, t))
            .collect();
        let params = PlanParams { k: 1, seed, max_iterations: 600, ..PlanParams::default() };
        let with_class = plan_candidates(world, start, goal, &blockers, &params)
            .map(|c| c.into_iter().next().map(|c| c.path));
        let without = plan_path(world, start, goal, &blockers, &params).map(Some);
        prop_assert_eq!(without, with_class);
    }

    /// Random maps of rectangles and triangles: whatever comes back is valid, and nothing
    /// panics.
    #[test]
    fn random_maps(
        obstacles in prop::collection::vec((100.0..2900.0f64, 100.0..1900.0f64, 20.0..600.0f64, 20.0..600.0f64, any::<bool>()), 0..8),
        s in (200.0..2800.0f64, 200.0..1800.0f64, -180.0..180.0f64),
        g in (200.0..2800.0f64, 200.0..1800.0f64, -180.0..180.0f64),
        seed in any::<u64>(),
    ) {
        let map = Map {
            name: "random".into(),
            width: 3000.0,
            height: 2000.0,
            units_per_meter: 100.0,
            obstacles: obstacles
                .iter()
                .enumerate()
                .map(|(i, &(x, y, w, h, tri))| Obstacle {
                    name: format!("o{i}"),
                    kind: ObstacleKind::Pillar,
                    polygon: if tri {
                        vec![Point::new(x, y), Point::new(x + w, y), Point::new(x, y + h)]
                    } else {
                        fixture::rect(x, y, w, h)
                    },
                })
                .collect(),
            places: vec![],
        };
        let world = World::new(&map, VehicleParams::default());
        let start = free_pose(&world, s.0, s.1, s.2);
        let goal = free_pose(&world, g.0, g.1, g.2);
        prop_assume!(start.is_some() && goal.is_some());
        let (start, goal) = (start.unwrap(), goal.unwrap());
        let params = PlanParams { seed, max_iterations: 1500, ..PlanParams::default() };
        match plan_candidates(&world, start, goal, &[], &params) {
            Ok(c) => check_candidates(&world, start, goal, &[], 3, &c)?,
            Err(PlanError::NoPath { .. }) => {}
            Err(e) => prop_assert!(false, "{e}"),
        }
    }

    /// Garbage in: an error or a valid answer, never a panic.
    #[test]
    fn garbage_in(
        s in (prop_oneof![Just(f64::NAN), Just(f64::INFINITY), -1e9..1e9f64], -1e9..1e9f64, -1e4..1e4f64),
        g in (-1e9..1e9f64, prop_oneof![Just(f64::NEG_INFINITY), -1e9..1e9f64], -1e4..1e4f64),
        blockers in prop::collection::vec((-1e5..1e5f64, -1e5..1e5f64, prop_oneof![Just(f64::NAN), -360.0..360.0f64]), 0..3),
        k in 0usize..5,
        step in prop_oneof![Just(None), Just(Some(f64::NAN)), Just(Some(-1.0)), (1.0..2000.0f64).prop_map(Some)],
    ) {
        let (_, world) = &lots()[0];
        let blockers: Vec<Pose> = blockers.iter().map(|&(x, y, t)| Pose { x, y, theta: t }).collect();
        let params = PlanParams { k, step_length: step, max_iterations: 200, ..PlanParams::default() };
        let start = Pose { x: s.0, y: s.1, theta: s.2 };
        let goal = Pose { x: g.0, y: g.1, theta: g.2 };
        if let Ok(c) = plan_candidates(world, start, goal, &blockers, &params) {
            prop_assert!(!c.is_empty());
            for cand in &c {
                prop_assert!(world.check_path(&cand.path).is_ok());
            }
        }
    }
}
