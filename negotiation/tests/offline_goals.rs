//! Goal inference accuracy on generated trajectories in the parking lot fixture.
//!
//! Trajectories run from random starts (random free points, and random places) to random
//! places along grid shortest paths of a *finer* grid than the one inference uses (so the
//! true goal is not trivially exact), observed for a prefix of 30-60 % of their length,
//! one pose per `max_step`. Top-1 accuracy is reported without cues, with the cues of the
//! offline utterance that names no spot (kind + direction), and with the full offline
//! utterance (which names the spot); also with position noise.
//!
//! Run with `cargo test -p cape-negotiation --test offline_goals -- --nocapture` to see the
//! figures.

mod offline_support;

use cape_negotiation::offline::goals::{infer_goal, GoalParams};
use cape_negotiation::offline::utterance::{compose_utterance, parse_utterance, Proposal};
use cape_planner::costmap::{Cell, CostMap};
use cape_planner::geom::{Point, Pose, VehicleParams};
use cape_planner::map::Map;
use cape_planner::rng::Rng;
use offline_support::{parking_lot, resample};

/// The shipped parking lot (`fleet_configs/maps/parking_lot.toml`).
fn shipped_lot() -> Map {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fleet_configs/maps/parking_lot.toml"
    );
    Map::load(path).expect("the shipped parking lot loads")
}

struct Sample {
    track: Vec<Pose>,
    goal: usize,
}

/// `n` trajectories; `from_places` starts them at places instead of random free points.
fn generate(map: &Map, n: usize, seed: u64, from_places: bool, noise: f64) -> Vec<Sample> {
    let vehicle = VehicleParams::default();
    let fine = CostMap::with_cell(map, &vehicle, 37.0);
    let grid = fine.grid();
    let mut rng = Rng::new(seed);
    let mut out = vec![];
    let mut guard = 0;
    while out.len() < n && guard < n * 100 {
        guard += 1;
        let start = if from_places {
            map.places[rng.index(map.places.len())].pose.point()
        } else {
            let p = Point::new(rng.range(0.0, map.width), rng.range(0.0, map.height));
            match grid.cell_of(&p).and_then(|(i, j)| grid.get(i, j)) {
                Some(Cell::Free) => p,
                _ => continue,
            }
        };
        let goal = rng.index(map.places.len());
        if (map.places[goal].pose.point() - start).norm() < 800.0 {
            continue;
        }
        let Some(route) = fine.route_to_place(goal, &start) else {
            continue;
        };
        let poses = resample(&route, vehicle.max_step, 0.0);
        if poses.len() < 6 {
            continue;
        }
        let frac = rng.range(0.3, 0.6);
        let k = ((poses.len() - 1) as f64 * frac).round().max(1.0) as usize;
        let mut track: Vec<Pose> = poses[..=k].to_vec();
        if noise > 0.0 {
            for p in track.iter_mut() {
                p.x += rng.range(-noise, noise);
                p.y += rng.range(-noise, noise);
            }
        }
        out.push(Sample { track, goal });
    }
    out
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Cues {
    None,
    KindAndDirection,
    Full,
}

/// Top-1 and top-3 accuracy, percent.
fn accuracy(map: &Map, samples: &[Sample], cues: Cues) -> (f64, f64) {
    let params = GoalParams::default();
    let vehicle = VehicleParams::default();
    let cm = CostMap::new(map, &vehicle);
    let (mut hits, mut top3) = (0usize, 0usize);
    for s in samples {
        let now = s.track[s.track.len() - 1];
        let place = &map.places[s.goal];
        let parsed = match cues {
            Cues::None => None,
            Cues::KindAndDirection => Some(parse_utterance(&compose_utterance(
                Some(place),
                &now,
                &Proposal::CarryOn,
                None,
                false,
            ))),
            Cues::Full => Some(parse_utterance(&compose_utterance(
                Some(place),
                &now,
                &Proposal::CarryOn,
                None,
                true,
            ))),
        };
        let est = infer_goal(map, &cm, &s.track, parsed.as_ref(), &[], &params);
        if est.best().map(|b| b.0) == Some(s.goal) {
            hits += 1;
        }
        if est.ranking.iter().take(3).any(|r| r.0 == s.goal) {
            top3 += 1;
        }
    }
    let n = samples.len().max(1) as f64;
    (100.0 * hits as f64 / n, 100.0 * top3 as f64 / n)
}

/// Floors sit about 8 points (over 3 standard errors at n = 400) under the figures measured
/// when they were set: fixture free starts 51.0 % (top-3 92.2 %) / kind+direction 72.2 %;
/// fixture place starts 32.8 % (92.0 %) / 68.2 %; fixture with noise 59.5 % (96.2 %) /
/// 80.0 %; full utterances 100 % everywhere. Without language the lot is ambiguous: routes
/// to most places share the same aisles for the observed 30-60 %, so top-1 cannot be high.
#[test]
fn accuracy_on_generated_trajectories() {
    let fixture = parking_lot();
    let shipped = shipped_lot();
    let sets = [
        (
            "fixture lot, free starts",
            &fixture,
            generate(&fixture, 400, 11, false, 0.0),
        ),
        (
            "fixture lot, place starts",
            &fixture,
            generate(&fixture, 400, 12, true, 0.0),
        ),
        (
            "fixture lot, free starts, +-40 noise",
            &fixture,
            generate(&fixture, 400, 13, false, 40.0),
        ),
        (
            "shipped lot, free starts",
            &shipped,
            generate(&shipped, 400, 14, false, 0.0),
        ),
        (
            "shipped lot, place starts",
            &shipped,
            generate(&shipped, 400, 15, true, 0.0),
        ),
    ];
    let mut table = vec![];
    for (name, map, set) in &sets {
        assert_eq!(set.len(), 400, "{name}");
        let a0 = accuracy(map, set, Cues::None);
        let a1 = accuracy(map, set, Cues::KindAndDirection);
        let a2 = accuracy(map, set, Cues::Full);
        println!(
            "goal inference [{name}, n={}]: top-1 (top-3) no cues {:.1} % ({:.1} %), kind+direction {:.1} % ({:.1} %), full utterance {:.1} % ({:.1} %)",
            set.len(), a0.0, a0.1, a1.0, a1.1, a2.0, a2.1
        );
        table.push((a0, a1, a2));
    }
    // Floors: (top-1 no cues, top-3 no cues, top-1 kind+direction, top-1 full).
    let floors = [
        (42.0, 80.0, 64.0, 95.0),
        (25.0, 80.0, 60.0, 95.0),
        (50.0, 85.0, 70.0, 95.0),
        (FLOOR_SHIPPED.0, FLOOR_SHIPPED.1, FLOOR_SHIPPED.2, 95.0),
        (
            FLOOR_SHIPPED_PLACES.0,
            FLOOR_SHIPPED_PLACES.1,
            FLOOR_SHIPPED_PLACES.2,
            95.0,
        ),
    ];
    for (row, (f0, f3, f1, f2)) in table.iter().zip(floors) {
        assert!(
            row.0 .0 >= f0 && row.0 .1 >= f3 && row.1 .0 >= f1 && row.2 .0 >= f2,
            "{row:?} below {:?}",
            (f0, f3, f1, f2)
        );
    }
}

/// Shipped lot, free starts: measured 46.8 % (89.5 %), 78.0 %.
const FLOOR_SHIPPED: (f64, f64, f64) = (38.0, 80.0, 70.0);
/// Shipped lot, place starts: measured 42.5 % (88.2 %), 78.5 %.
const FLOOR_SHIPPED_PLACES: (f64, f64, f64) = (34.0, 78.0, 70.0);
