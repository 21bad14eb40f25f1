//! Peer path prediction (§4): what each peer is expected to do, from what this vehicle knows
//! of it.
//!
//! - A peer with a given path follows it as given.
//! - A peer with a known or inferred goal follows the shortest class the planner finds to it
//!   (K = 1), treating the other vehicles' current poses as obstacles; if no such path
//!   exists, without them; if still none, it stays where it is.
//! - A peer with neither stays where it is (a one-waypoint path).

use crate::collision::World;
use crate::geom::{Path, Pose};
use crate::rrt::{plan_candidates, PlanParams};

/// What is known of one peer.
#[derive(Debug, Clone, PartialEq)]
pub struct PeerInput {
    /// The peer's id.
    pub id: String,
    /// Its current pose, map frame.
    pub pose: Pose,
    /// Its goal, known or inferred.
    pub goal: Option<Pose>,
    /// Its path, when given (used as is; takes precedence over `goal`).
    pub path: Option<Path>,
}

/// One peer's predicted path.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictedPath {
    /// The peer's id.
    pub id: String,
    /// Waypoint k is where it is expected after k steps; it stays at the last one.
    pub waypoints: Path,
}

/// Predicts every peer's path (see the module docs). Deterministic for a seed; never fails.
pub fn predict_peers(world: &World, peers: &[PeerInput], seed: u64) -> Vec<PredictedPath> {
    peers
        .iter()
        .enumerate()
        .map(|(i, p)| PredictedPath {
            id: p.id.clone(),
            waypoints: predict_one(world, peers, i, seed),
        })
        .collect()
}

fn predict_one(world: &World, peers: &[PeerInput], i: usize, seed: u64) -> Path {
    let peer = &peers[i];
    if let Some(path) = &peer.path {
        if !path.is_empty() {
            return path.clone();
        }
    }
    let Some(goal) = peer.goal else {
        return vec![peer.pose];
    };
    let params = PlanParams {
        k: 1,
        single_path: true,
        seed: seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        ..PlanParams::default()
    };
    let others: Vec<Pose> = peers
        .iter()
        .enumerate()
        .filter(|(j, _)| *j != i)
        .map(|(_, o)| o.pose)
        .collect();
    for blockers in [others.as_slice(), &[]] {
        if let Ok(c) = plan_candidates(world, peer.pose, goal, blockers, &params) {
            if let Some(first) = c.into_iter().next() {
                return first.path;
            }
        }
    }
    vec![peer.pose]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::VehicleParams;
    use crate::map::Map;

    fn open_world() -> World {
        let map = Map {
            name: "open".into(),
            width: 3000.0,
            height: 2000.0,
            units_per_meter: 100.0,
            obstacles: vec![],
            places: vec![],
        };
        World::new(&map, VehicleParams::default())
    }

    #[test]
    fn given_goal_and_nothing() {
        let w = open_world();
        let peers = vec![
            PeerInput {
                id: "a".into(),
                pose: Pose::new(500.0, 1000.0, 0.0),
                goal: Some(Pose::new(2500.0, 1000.0, 0.0)),
                path: None,
            },
            PeerInput {
                id: "b".into(),
                pose: Pose::new(1500.0, 400.0, 90.0),
                goal: None,
                path: None,
            },
            PeerInput {
                id: "c".into(),
                pose: Pose::new(1500.0, 1600.0, 0.0),
                goal: Some(Pose::new(500.0, 1600.0, 0.0)),
                path: Some(vec![Pose::new(1500.0, 1600.0, 0.0), Pose::new(1600.0, 1600.0, 0.0)]),
            },
        ];
        let out = predict_peers(&w, &peers, 7);
        assert_eq!(out.len(), 3);
        let a = &out[0].waypoints;
        assert_eq!(a[0], peers[0].pose);
        assert!(a.last().is_some_and(|l| l.distance(&Pose::new(2500.0, 1000.0, 0.0)) < 1e-6));
        assert!(w.check_path(a).is_ok());
        assert_eq!(out[1].waypoints, vec![peers[1].pose], "no goal: stays");
        assert_eq!(out[2].waypoints.len(), 2, "a given path is used as given");
        assert_eq!(predict_peers(&w, &peers, 7), out, "deterministic");
    }

    #[test]
    fn unreachable_goal_stays() {
        let w = open_world();
        let peers = vec![PeerInput {
            id: "a".into(),
            pose: Pose::new(500.0, 1000.0, 0.0),
            goal: Some(Pose::new(-500.0, 1000.0, 0.0)),
            path: None,
        }];
        assert_eq!(predict_peers(&w, &peers, 1)[0].waypoints, vec![peers[0].pose]);
    }
}
