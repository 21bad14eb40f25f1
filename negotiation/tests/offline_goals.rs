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
use cape_planner::rng::Rng;
use offline_support::{parking_lot, resample};

struct Sample {
    track: Vec<Pose>,
    goal: usize,
}

/// `n` trajectories; `from_places` starts them at places instead of random free points.
fn generate(n: usize, seed: u64, from_places: bool, noise: f64) -> Vec<Sample> {
    let map = parking_lot();
    let vehicle = VehicleParams::default();
    let fine = CostMap::with_cell(&map, &vehicle, 37.0);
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
fn accuracy(samples: &[Sample], cues: Cues) -> (f64, f64) {
    let params = GoalParams::default();
    let map = parking_lot();
    let vehicle = VehicleParams::default();
    let cm = CostMap::new(&map, &vehicle);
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
        let est = infer_goal(&map, &cm, &s.track, parsed.as_ref(), &[], &params);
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

/// Floors, each about 8 points (3 standard errors at n = 400) under the measured figure
/// (measured: see the printout; DESIGN notes in the offline module docs).
#[test]
fn accuracy_on_generated_trajectories() {
    let free = generate(400, 11, false, 0.0);
    let places = generate(400, 12, true, 0.0);
    let noisy = generate(400, 13, false, 40.0);
    assert!(free.len() == 400 && places.len() == 400 && noisy.len() == 400);
    let mut table = vec![];
    for (name, set) in [
        ("free starts", &free),
        ("place starts", &places),
        ("free starts, +-40 noise", &noisy),
    ] {
        let a0 = accuracy(set, Cues::None);
        let a1 = accuracy(set, Cues::KindAndDirection);
        let a2 = accuracy(set, Cues::Full);
        println!(
            "goal inference [{name}, n={}]: top-1 (top-3) no cues {:.1} % ({:.1} %), kind+direction {:.1} % ({:.1} %), full utterance {:.1} % ({:.1} %)",
            set.len(), a0.0, a0.1, a1.0, a1.1, a2.0, a2.1
        );
        table.push((a0, a1, a2));
    }
    // free starts
    assert!(table[0].0 .0 >= 42.0, "{:?}", table[0]);
    assert!(table[0].0 .1 >= 80.0, "{:?}", table[0]);
    assert!(table[0].1 .0 >= 64.0, "{:?}", table[0]);
    assert!(table[0].2 .0 >= 95.0, "{:?}", table[0]);
    // place starts
    assert!(table[1].0 .0 >= 25.0, "{:?}", table[1]);
    assert!(table[1].1 .0 >= 60.0, "{:?}", table[1]);
    assert!(table[1].2 .0 >= 95.0, "{:?}", table[1]);
    // noisy
    assert!(table[2].0 .0 >= 50.0, "{:?}", table[2]);
    assert!(table[2].1 .0 >= 70.0, "{:?}", table[2]);
    assert!(table[2].2 .0 >= 95.0, "{:?}", table[2]);
}
