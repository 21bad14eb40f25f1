//! Goal inference by inverse planning over the map's places, combined with utterance cues.
//!
//! For a vehicle observed moving from `start` to `now` (its pose history), each place `g` is
//! scored by how efficient the observed motion is for reaching it:
//!
//! `excess(g) = travelled + C(now → g) − C(start → g)`
//!
//! with `C` the grid cost-to-go of [`cape_planner::costmap`] and `travelled` the length of
//! the observed track. A vehicle heading for `g` along a shortest route has an excess near 0;
//! every detour away from `g` adds to it. The log-score of `g` is `−excess(g) / temperature`
//! plus the cue terms (a destination kind or a spot name the vehicle said, the direction it
//! said, as seen from where it is) and two priors (a vehicle is not heading for the place it
//! started from, nor for a place another vehicle occupies); a softmax over places gives the
//! probabilities.
//!
//! Invariants: deterministic, no I/O, total: a track with non-finite poses, a map without
//! places or an unreachable place never panics (unreachable places get probability 0).

use super::utterance::{Intent, UtteranceCues};
use cape_planner::costmap::CostMap;
use cape_planner::geom::{heading_deg, Point, Pose};
use cape_planner::map::{Map, PlaceKind};
use serde::{Deserialize, Serialize};

/// The weights of goal inference. The defaults were measured on the generated trajectories
/// of `negotiation/tests/offline_goals.rs`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GoalParams {
    /// Map units of excess driving that cost one nat of log-probability.
    pub temperature: f64,
    /// Log-weight added to places of a kind the vehicle said it is heading to.
    pub kind_weight: f64,
    /// Log-weight added to a place the vehicle named as its destination.
    pub place_weight: f64,
    /// Log-weight times the cosine between the said direction and the place's bearing.
    pub direction_weight: f64,
    /// Log-weight removed from the place the vehicle started at or said it comes from.
    pub origin_penalty: f64,
    /// Log-weight removed from a parking or charging place another vehicle stands on.
    pub occupied_penalty: f64,
    /// How close (map units) a pose must be to a place to count as standing on it.
    pub on_place_radius: f64,
    /// Weight of the trip-length likelihood `−ln(travelled + C(now → g))`: if the moment of
    /// observation is uniform over a trip, having travelled this far is `1 / length` likely,
    /// so of two equally efficient goals the nearer one is likelier (the size principle).
    pub trip_length_weight: f64,
}

impl Default for GoalParams {
    fn default() -> Self {
        GoalParams {
            temperature: 60.0,
            kind_weight: 4.0,
            place_weight: 8.0,
            direction_weight: 6.0,
            origin_penalty: 6.0,
            occupied_penalty: 4.0,
            on_place_radius: 200.0,
            trip_length_weight: 1.0,
        }
    }
}

/// The outcome of inferring one vehicle's goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalEstimate {
    /// `(place index in the map, probability)` for every reachable place, best first;
    /// ties keep the map's place order.
    pub ranking: Vec<(usize, f64)>,
    /// True when the vehicle said it stays where it is; the ranking is then still filled
    /// in, but the goal is its current pose.
    pub staying: bool,
    /// The point the vehicle said it is heading to, when it said one in metres from where it
    /// stands and named no place ("a point 40 m to the right"): that point, facing the way
    /// from here to there. It is the goal then, whatever the ranking says.
    pub point: Option<Pose>,
}

impl GoalEstimate {
    /// The most likely place and its probability.
    pub fn best(&self) -> Option<(usize, f64)> {
        self.ranking.first().copied()
    }
}

/// Infers where the vehicle with pose history `track` (oldest first, last = now) is
/// heading, from the places of `map` scored on `costmap`, the cues of what it said, and the
/// poses of the other vehicles (`others`, for the occupied-place prior).
pub fn infer_goal(
    map: &Map,
    costmap: &CostMap,
    track: &[Pose],
    cues: Option<&UtteranceCues>,
    others: &[Pose],
    params: &GoalParams,
) -> GoalEstimate {
    infer_goal_with(
        map,
        |p| costmap.costs_to_places(p),
        track,
        cues,
        others,
        params,
    )
}

/// [`infer_goal`] with the costs from a point to every place (in the map's place order, as
/// [`CostMap::costs_to_places`] gives them) from `costs_from`, so a caller that asks about the
/// same points again and again can remember them.
pub fn infer_goal_with<C: AsRef<[Option<f64>]>>(
    map: &Map,
    costs_from: impl Fn(&Point) -> C,
    track: &[Pose],
    cues: Option<&UtteranceCues>,
    others: &[Pose],
    params: &GoalParams,
) -> GoalEstimate {
    let track: Vec<Pose> = track.iter().copied().filter(Pose::is_finite).collect();
    let staying = cues.is_some_and(|c| c.intent == Some(Intent::Stay));
    let (Some(start), Some(now)) = (track.first().copied(), track.last().copied()) else {
        return GoalEstimate {
            ranking: vec![],
            staying,
            point: None,
        };
    };
    let point = cues
        .filter(|c| !staying && c.kinds.is_empty() && c.places.is_empty())
        .and_then(|c| said_point(map, &now, c.offset_m?));
    let travelled: f64 = track.windows(2).map(|w| w[0].distance(&w[1])).sum();
    let temperature = if params.temperature.is_finite() && params.temperature > 0.0 {
        params.temperature
    } else {
        GoalParams::default().temperature
    };
    let mut scores: Vec<(usize, f64)> = vec![];
    let from_now = costs_from(&now.point());
    let from_start = costs_from(&start.point());
    for (i, place) in map.places.iter().enumerate() {
        let (Some(&Some(c_now)), Some(&Some(c_start))) =
            (from_now.as_ref().get(i), from_start.as_ref().get(i))
        else {
            continue;
        };
        let excess = (travelled + c_now - c_start).max(0.0);
        let mut s = -excess / temperature;
        let trip = (travelled + c_now).max(100.0);
        s -= params.trip_length_weight * trip.ln();
        let at_start = start.distance(&place.pose) < params.on_place_radius;
        let moved_off = now.distance(&place.pose) >= params.on_place_radius;
        if at_start && moved_off {
            s -= params.origin_penalty;
        } else if at_start && track.len() == 1 {
            // Standing on it and not moving yet: it is where the vehicle is, not its goal.
            s -= params.origin_penalty;
        }
        if place.kind != PlaceKind::Exit
            && others
                .iter()
                .any(|o| o.is_finite() && o.distance(&place.pose) < params.on_place_radius)
        {
            s -= params.occupied_penalty;
        }
        if let Some(c) = cues {
            if c.kinds.contains(&place.kind) {
                s += params.kind_weight;
            }
            if c.names_place(&place.name) {
                s += params.place_weight;
            }
            if c.origins.iter().any(|o| *o == place.name.to_lowercase()) {
                s -= params.origin_penalty;
            }
            if let Some([dx, dy]) = c.direction {
                let (px, py) = (place.pose.x - now.x, place.pose.y - now.y);
                let len = px.hypot(py);
                if len > 1.0 && len.is_finite() {
                    s += params.direction_weight * (px * dx + py * dy) / len;
                }
            }
        }
        if s.is_finite() {
            scores.push((i, s));
        }
    }
    let max = scores
        .iter()
        .map(|(_, s)| *s)
        .fold(f64::NEG_INFINITY, f64::max);
    let mut total = 0.0;
    for (_, s) in scores.iter_mut() {
        *s = (*s - max).exp();
        total += *s;
    }
    if total > 0.0 && total.is_finite() {
        for (_, s) in scores.iter_mut() {
            *s /= total;
        }
    }
    // Stable: equal probabilities keep the map's order.
    scores.sort_by(|a, b| b.1.total_cmp(&a.1));
    GoalEstimate {
        ranking: scores,
        staying,
        point,
    }
}

/// The pose `offset_m` metres (map frame) from `from`, facing from `from` towards it (or as
/// `from` faces, for a zero offset); `None` when it is not finite.
fn said_point(map: &Map, from: &Pose, offset_m: [f64; 2]) -> Option<Pose> {
    let upm = map.metre();
    let (dx, dy) = (offset_m[0] * upm, offset_m[1] * upm);
    let to = Point::new(from.x + dx, from.y + dy);
    let theta = heading_deg(&from.point(), &to).unwrap_or(from.theta);
    let pose = Pose::new(to.x, to.y, theta);
    pose.is_finite().then_some(pose)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::offline::utterance::parse_utterance;
    use cape_planner::geom::VehicleParams;
    use cape_planner::map::Place;

    fn open_map() -> Map {
        let place = |name: &str, kind, x, y| Place {
            name: String::from(name),
            kind,
            pose: Pose::new(x, y, 0.0),
        };
        Map {
            name: "open".into(),
            width: 3000.0,
            height: 2000.0,
            units_per_meter: 100.0,
            obstacles: vec![],
            places: vec![
                place("W", PlaceKind::Parking, 300.0, 1000.0),
                place("E", PlaceKind::Exit, 2700.0, 1000.0),
                place("N", PlaceKind::Charging, 1500.0, 300.0),
                place("S", PlaceKind::Parking, 1500.0, 1700.0),
            ],
        }
    }

    #[test]
    fn motion_towards_a_place_picks_it() {
        let map = open_map();
        let cm = CostMap::new(&map, &VehicleParams::default());
        let track: Vec<Pose> = (0..5)
            .map(|k| Pose::new(1500.0 + 150.0 * k as f64, 1000.0, 0.0))
            .collect();
        let g = infer_goal(&map, &cm, &track, None, &[], &GoalParams::default());
        assert_eq!(g.best().map(|b| b.0), Some(1), "{g:?}");
        assert!(g.best().map(|b| b.1).unwrap_or(0.0) > 0.9);
        let sum: f64 = g.ranking.iter().map(|r| r.1).sum();
        assert!((sum - 1.0).abs() < 1e-9);
    }

    #[test]
    fn cues_decide_when_motion_does_not() {
        let map = open_map();
        let cm = CostMap::new(&map, &VehicleParams::default());
        let track = [Pose::new(1500.0, 1000.0, 0.0)];
        let p = GoalParams::default();
        let c = parse_utterance("I need to charge.");
        let g = infer_goal(&map, &cm, &track, Some(&c), &[], &p);
        assert_eq!(g.best().map(|b| b.0), Some(2));
        let c = parse_utterance("heading down, to the bottom");
        let g = infer_goal(&map, &cm, &track, Some(&c), &[], &p);
        assert_eq!(g.best().map(|b| b.0), Some(3));
        let c = parse_utterance("Going to spot w");
        let g = infer_goal(&map, &cm, &track, Some(&c), &[], &p);
        assert_eq!(g.best().map(|b| b.0), Some(0));
        // Occupied: S is taken by another vehicle, so "parking, lower" still points at S
        // only weakly, and W (also parking) competes.
        let c = parse_utterance("I'm staying here");
        assert!(infer_goal(&map, &cm, &track, Some(&c), &[], &p).staying);
    }

    #[test]
    fn a_said_point_is_the_goal_unless_a_place_is_named() {
        let map = open_map();
        let cm = CostMap::new(&map, &VehicleParams::default());
        let track = [Pose::new(1500.0, 1000.0, 0.0)];
        let p = GoalParams::default();
        // The exit E lies to the right too; the point is 8 m short of it.
        let c = parse_utterance("Heading to a point 4 m to the right. I will go first.");
        let g = infer_goal(&map, &cm, &track, Some(&c), &[], &p);
        assert_eq!(g.point, Some(Pose::new(1900.0, 1000.0, 0.0)), "{g:?}");
        assert_eq!(
            g.best().map(|b| b.0),
            Some(1),
            "the ranking is still filled in"
        );
        let c = parse_utterance("Going to the exit, 12 m to the right");
        assert_eq!(infer_goal(&map, &cm, &track, Some(&c), &[], &p).point, None);
        let c = parse_utterance("Staying here, 3 m to the left of spot W");
        let g = infer_goal(&map, &cm, &track, Some(&c), &[], &p);
        assert!(g.staying && g.point.is_none(), "{g:?}");
        let c = parse_utterance("a point 5 m up");
        let g = infer_goal(&map, &cm, &track, Some(&c), &[], &p);
        assert_eq!(g.point, Some(Pose::new(1500.0, 500.0, -90.0)), "{g:?}");
    }

    #[test]
    fn hostile_tracks_do_not_panic() {
        let map = open_map();
        let cm = CostMap::new(&map, &VehicleParams::default());
        let p = GoalParams::default();
        assert!(infer_goal(&map, &cm, &[], None, &[], &p).ranking.is_empty());
        let bad = [Pose::new(f64::NAN, 1.0, 0.0), Pose::new(1e308, -1e308, 0.0)];
        let g = infer_goal(
            &map,
            &cm,
            &bad,
            None,
            &[Pose::new(f64::INFINITY, 0.0, 0.0)],
            &p,
        );
        assert!(g.ranking.is_empty());
    }
}
