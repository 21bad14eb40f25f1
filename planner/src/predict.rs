//! Peer path prediction (design §4): what the other vehicles are expected to do, for the
//! program synthesizer and the verifier.
//!
//! - A peer with a known path (given, or announced) follows it as given.
//! - A peer with a known or inferred goal follows one planned path there: the first class
//!   [`plan_candidates`] finds with `k = 1`, by [`plan_path`] (it tries the straight line
//!   first and grows its trees towards each other, so this is the direct route; the class is
//!   not needed, so a free straight line costs no homotopy space), planned with the *other*
//!   vehicles' current poses as obstacles; if that fails, without them; if that fails too,
//!   the peer is predicted to stay put.
//! - A peer with neither stays where it is: a one-waypoint path.
//!
//! Frame and units: the map frame, map units, headings in degrees.

use crate::collision::World;
use crate::geom::{Path, Pose};
#[cfg(doc)]
use crate::rrt::plan_candidates;
use crate::rrt::{plan_path, PlanParams};
use serde::{Deserialize, Serialize};

/// What is known about one peer.
#[derive(Debug, Clone, PartialEq)]
pub struct PeerInput {
    /// The peer's id, e.g. `car_2`.
    pub id: String,
    /// Its current pose.
    pub pose: Pose,
    /// Its goal, when known or inferred.
    pub goal: Option<Pose>,
    /// Its path, when known (takes precedence over `goal`).
    pub path: Option<Path>,
}

/// One peer's predicted path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredictedPath {
    /// The peer's id.
    pub id: String,
    /// Waypoint k is where the peer is expected after k steps; waypoint 0 its current pose
    /// (for a planned prediction; a given path is kept as it was given).
    pub waypoints: Path,
}

/// Predicts every peer's path, in input order (see the module docs). Deterministic for a
/// seed: peer `i` is planned with a seed derived from `seed` and `i`.
pub fn predict_peers(world: &World, peers: &[PeerInput], seed: u64) -> Vec<PredictedPath> {
    peers
        .iter()
        .enumerate()
        .map(|(i, peer)| PredictedPath {
            id: peer.id.clone(),
            waypoints: predict_one(world, peers, i, peer_seed(seed, i)),
        })
        .collect()
}

/// The seed for peer `i`: distinct per peer, fixed for a given `seed`.
fn peer_seed(seed: u64, i: usize) -> u64 {
    seed ^ (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

fn predict_one(world: &World, peers: &[PeerInput], i: usize, seed: u64) -> Path {
    let peer = &peers[i];
    if let Some(path) = &peer.path {
        if !path.is_empty() {
            return path.clone();
        }
    }
    let stay = vec![peer.pose];
    let Some(goal) = peer.goal else {
        return stay;
    };
    let params = PlanParams {
        k: 1,
        seed,
        ..PlanParams::default()
    };
    let others: Vec<Pose> = peers
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != i)
        .map(|(_, p)| p.pose)
        .collect();
    let first = |blockers: &[Pose]| plan_path(world, peer.pose, goal, blockers, &params).ok();
    first(&others)
        .or_else(|| if others.is_empty() { None } else { first(&[]) })
        .unwrap_or(stay)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::{Point, VehicleParams};
    use crate::map::{Map, Obstacle, ObstacleKind};

    fn world() -> World {
        let wall = vec![
            Point::new(1400.0, 0.0),
            Point::new(1600.0, 0.0),
            Point::new(1600.0, 1300.0),
            Point::new(1400.0, 1300.0),
        ];
        let map = Map {
            name: "t".into(),
            width: 3000.0,
            height: 2000.0,
            units_per_meter: 100.0,
            obstacles: vec![Obstacle {
                name: "wall".into(),
                kind: ObstacleKind::Fence,
                polygon: wall,
            }],
            places: vec![],
        };
        World::new(&map, VehicleParams::default())
    }

    #[test]
    fn the_three_kinds_of_peer() {
        let w = world();
        let given = vec![Pose::new(500.0, 1600.0, 0.0), Pose::new(600.0, 1600.0, 0.0)];
        let peers = vec![
            PeerInput {
                id: "walker".into(),
                pose: Pose::new(500.0, 500.0, 90.0),
                goal: Some(Pose::new(2500.0, 500.0, -90.0)),
                path: None,
            },
            PeerInput {
                id: "given".into(),
                pose: given[0],
                goal: Some(Pose::new(2500.0, 1600.0, 0.0)),
                path: Some(given.clone()),
            },
            PeerInput {
                id: "idle".into(),
                pose: Pose::new(2500.0, 1000.0, 0.0),
                goal: None,
                path: None,
            },
        ];
        let p = predict_peers(&w, &peers, 7);
        assert_eq!(p.len(), 3);
        assert_eq!(p[0].id, "walker");
        assert_eq!(p[0].waypoints[0], peers[0].pose);
        assert_eq!(p[0].waypoints.last().copied(), peers[0].goal);
        assert!(w.check_path(&p[0].waypoints).is_ok());
        assert_eq!(p[1].waypoints, given);
        assert_eq!(p[2].waypoints, vec![peers[2].pose]);
        assert_eq!(predict_peers(&w, &peers, 7), p);
    }

    #[test]
    fn an_unreachable_goal_means_staying_put() {
        let w = world();
        let peers = vec![PeerInput {
            id: "stuck".into(),
            pose: Pose::new(500.0, 500.0, 0.0),
            // Inside the wall.
            goal: Some(Pose::new(1500.0, 500.0, 0.0)),
            path: None,
        }];
        let p = predict_peers(&w, &peers, 1);
        assert_eq!(p[0].waypoints, vec![peers[0].pose]);
    }
}
