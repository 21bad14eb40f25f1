//! Each vehicle's `optimal_steps` (design §10): its steps when alone on the map, i.e. the
//! step count of the shortest candidate of the homotopy-aware RRT
//! ([`cape_planner::rrt::plan_candidates`], K = 3, the episode's seed) with no other vehicle
//! on the map. Deterministic for a given seed.
//!
//! Should the planner find no path, [`grid_estimate`] stands in (logged as a warning): the
//! shortest grid route of the planner's cost map (`cape_planner::costmap`), shortcut along
//! lines of sight, cut into `max_step` segments, plus a step per 90° the ends must turn.

use cape_planner::collision::World;
use cape_planner::costmap::{Cell, CostMap, OccupancyGrid};
use cape_planner::fleet::Fleet;
use cape_planner::geom::{angle_diff_deg, heading_deg, steps_needed, Point, Pose};
use cape_planner::rrt::{plan_candidates, PlanParams};
use std::collections::BTreeMap;

/// Each vehicle's steps when alone on the map, by id; `None` when no path was found.
pub fn optimal_steps_alone(fleet: &Fleet, seed: u64) -> BTreeMap<String, Option<u64>> {
    let world = World::new(&fleet.map, fleet.vehicle);
    let mut costs: Option<CostMap> = None;
    fleet
        .agents
        .iter()
        .map(|a| {
            let params = PlanParams {
                seed,
                ..PlanParams::default()
            };
            let steps = match plan_candidates(&world, a.start_pose, a.goal_pose, &[], &params) {
                Ok(c) => c
                    .iter()
                    .map(|c| c.path.len().saturating_sub(1) as u64)
                    .min(),
                Err(e) => {
                    tracing::warn!(agent = %a.id, error = %e, "no RRT path alone: using the grid estimate");
                    let costs =
                        costs.get_or_insert_with(|| CostMap::new(&fleet.map, &fleet.vehicle));
                    grid_estimate(costs, a.start_pose, a.goal_pose, fleet.vehicle.max_step)
                }
            };
            (a.id.clone(), steps)
        })
        .collect()
}

/// Steps along the cost map's shortest grid route from `start` to `goal`, `max_step` long
/// each, with the turns in place the ends need (see the module docs). `None` when the goal
/// cannot be reached on the grid.
pub fn grid_estimate(costs: &CostMap, start: Pose, goal: Pose, max_step: f64) -> Option<u64> {
    let field = costs.field_to(goal.point(), 0.0);
    let grid: &OccupancyGrid = costs.grid();
    let route: Vec<Point> = shortcut(grid, &field.route(grid, &start.point())?);
    let length: f64 = route.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let mut steps = steps_needed(length, max_step) as u64;
    // Heading changes at the ends, where the vehicle may have to turn before it can drive.
    let first = route
        .windows(2)
        .find_map(|w| heading_deg(&w[0], &w[1]))
        .unwrap_or(start.theta);
    let last = route
        .windows(2)
        .rev()
        .find_map(|w| heading_deg(&w[0], &w[1]))
        .unwrap_or(goal.theta);
    let turn = |a: f64, b: f64| {
        // The footprint is symmetric under a half turn: driving backwards needs no turn.
        let d = angle_diff_deg(a, b).abs();
        d.min(180.0 - d)
    };
    steps += (turn(first, start.theta) / 90.0).floor() as u64;
    steps += (turn(goal.theta, last) / 90.0).floor() as u64;
    Some(steps.max(1))
}

/// Greedy line-of-sight shortcuts of a grid route: from each kept point, jump to the
/// furthest later point reachable in a straight line through cells that are not lethal (the
/// grid metric is up to about 3 % longer than the straight one).
fn shortcut(grid: &OccupancyGrid, route: &[Point]) -> Vec<Point> {
    let clear = |a: &Point, b: &Point| {
        let d = (b - a).norm();
        let n = (d / (0.5 * grid.cell_size()).max(1.0)).ceil().max(1.0) as usize;
        (0..=n).all(|k| {
            let p = a + (b - a) * (k as f64 / n as f64);
            grid.cell_of(&p)
                .and_then(|(i, j)| grid.get(i, j))
                .is_some_and(|c| c != Cell::Lethal)
        })
    };
    let mut out = Vec::with_capacity(route.len());
    let mut i = 0;
    while let Some(p) = route.get(i) {
        out.push(*p);
        if i + 1 >= route.len() {
            break;
        }
        let mut j = route.len() - 1;
        while j > i + 1 && !clear(p, &route[j]) {
            j -= 1;
        }
        i = j;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_clear_straight_line_is_its_own_length() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");
        let f = Fleet::load(Path::new(dir).join("open_2car.toml")).unwrap();
        // 2400 straight, 150 per step.
        assert_eq!(optimal_steps_alone(&f, 0)["car_1"], Some(16));
        let costs = CostMap::new(&f.map, &f.vehicle);
        let a = &f.agents[0];
        assert_eq!(
            grid_estimate(&costs, a.start_pose, a.goal_pose, 150.0),
            Some(16)
        );
    }

    #[test]
    fn every_vehicle_of_the_shipped_fleets_has_an_estimate() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../fleet_configs");
        for name in [
            "parking_lot_2car.toml",
            "parking_lot_3car.toml",
            "parking_lot_6car.toml",
        ] {
            let f = Fleet::load(Path::new(dir).join(name)).unwrap();
            let o = optimal_steps_alone(&f, 0);
            for a in &f.agents {
                let s = o[&a.id].unwrap_or_else(|| panic!("{name}: {} has no path", a.id));
                let straight = a.start_pose.distance(&a.goal_pose) / f.vehicle.max_step;
                assert!(s as f64 >= straight.ceil(), "{name} {}: {s}", a.id);
                assert!((s as f64) < 4.0 * straight + 10.0, "{name} {}: {s}", a.id);
            }
        }
    }
}
