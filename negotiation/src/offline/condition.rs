//! Peer predictions conditioned on what the peers said (design §7.8).
//!
//! The planner predicts each peer on its own shortest path, moving at once. What was said
//! changes that: a peer that said it yields (waits, backs out) is predicted *holding where it
//! is* until those it yields to have passed, then following its path; one that said it goes
//! first is predicted moving at once; one that said it stays is predicted standing still.
//!
//! [`condition_predictions`] applies this through the [`GlobalPlan`]: every member yields
//! to the members before it in the go order, holding the fewest steps that keep its path
//! clear of theirs (0 when their paths never meet). Since every member derives the same plan
//! and the same hold lengths, the two sides' verifiers check against the same joint plan.
//!
//! Invariants: deterministic, no I/O, total.

use super::instruction::GlobalPlan;
use super::timeline::{hold, StepGaps, Track};
use super::utterance::Intent;
use cape_planner::collision::World;
use cape_planner::geom::{Path, Pose};

/// The most steps a peer is predicted to hold.
pub const MAX_HOLD: usize = 200;

/// The fewest steps `waiter` must hold at its first pose so that following its path after
/// that keeps at least the separation from every passer's timeline (a passer that ends at
/// an exit leaves the world there). When no hold clears them all, the hold with the fewest
/// conflicting steps (the smallest among equals), at most until every passer's timeline has
/// ended.
pub fn hold_steps(waiter: &[Pose], passers: &[&[Pose]], world: &World) -> usize {
    hold_steps_measured(&mut StepGaps::new(world), waiter, passers)
}

/// [`hold_steps`] with the step gaps measured through `gaps`.
pub(crate) fn hold_steps_measured(
    gaps: &mut StepGaps<'_>,
    waiter: &[Pose],
    passers: &[&[Pose]],
) -> usize {
    let cap = passers
        .iter()
        .map(|p| p.len())
        .max()
        .unwrap_or(0)
        .min(MAX_HOLD);
    let waiter = gaps.track(waiter);
    let passers: Vec<Track<'_>> = passers.iter().map(|p| gaps.track(p)).collect();
    let mut best = (usize::MAX, 0usize);
    for n in 0..=cap {
        let held = waiter.held(n);
        // Counting stops as soon as this hold cannot beat the best one so far.
        let mut conflicts = 0usize;
        for p in &passers {
            conflicts += gaps.encounter(&held, p, best.0 - conflicts).conflict_steps;
            if conflicts >= best.0 {
                break;
            }
        }
        if conflicts < best.0 {
            best = (conflicts, n);
        }
        if conflicts == 0 {
            break;
        }
    }
    best.1
}

/// One peer's prediction conditioned on what it said: holding (see [`hold_steps`]) against
/// `passers` for a yield or a back-out, standing still for a stay, unchanged for go-first or
/// nothing said.
pub fn condition_prediction(
    predicted: &[Pose],
    intent: Option<Intent>,
    passers: &[&[Pose]],
    world: &World,
) -> Path {
    match intent {
        Some(Intent::Yield) | Some(Intent::BackOut) => {
            hold(predicted, hold_steps(predicted, passers, world))
        }
        Some(Intent::Stay) => predicted.first().map(|p| vec![*p]).unwrap_or_default(),
        Some(Intent::GoFirst) | None => predicted.to_vec(),
    }
}

/// Every peer's prediction conditioned on the plan: in go order, each member holds until the
/// members before it (me on `my_timeline` included) are clear, using the already conditioned
/// timelines of those before it. Peers not in the plan keep their predicted path. The result
/// keeps the order of `predicted`.
pub fn condition_predictions(
    plan: &GlobalPlan,
    me: &str,
    my_timeline: &[Pose],
    predicted: &[(String, Path)],
    world: &World,
) -> Vec<(String, Path)> {
    condition_predictions_measured(&mut StepGaps::new(world), plan, me, my_timeline, predicted)
}

/// [`condition_predictions`] with the step gaps measured through `gaps`.
pub(crate) fn condition_predictions_measured(
    gaps: &mut StepGaps<'_>,
    plan: &GlobalPlan,
    me: &str,
    my_timeline: &[Pose],
    predicted: &[(String, Path)],
) -> Vec<(String, Path)> {
    let mut done: Vec<(String, Path)> = vec![];
    for m in &plan.order {
        let path = if m == me {
            my_timeline.to_vec()
        } else {
            match predicted.iter().find(|(id, _)| id == m) {
                Some((_, p)) => {
                    let passers: Vec<&[Pose]> = done.iter().map(|(_, t)| t.as_slice()).collect();
                    if passers.is_empty() {
                        p.clone()
                    } else {
                        hold(p, hold_steps_measured(gaps, p, &passers))
                    }
                }
                None => continue,
            }
        };
        done.push((m.clone(), path));
    }
    predicted
        .iter()
        .map(|(id, p)| {
            let conditioned = done
                .iter()
                .find(|(m, _)| m == id && m != me)
                .map(|(_, t)| t.clone());
            (id.clone(), conditioned.unwrap_or_else(|| p.clone()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::offline::instruction::derive_plan;
    use crate::offline::timeline::encounter;
    use crate::offline::utterance::parse_utterance;
    use cape_planner::geom::VehicleParams;
    use cape_planner::map::Map;

    fn line(x0: f64, y0: f64, dx: f64, dy: f64, n: usize, theta: f64) -> Path {
        (0..n)
            .map(|k| Pose::new(x0 + dx * k as f64, y0 + dy * k as f64, theta))
            .collect()
    }

    #[test]
    fn a_yielder_holds_until_the_crossing_is_clear() {
        let v = VehicleParams::default();
        let map = Map {
            name: "open".into(),
            width: 4000.0,
            height: 3000.0,
            units_per_meter: 100.0,
            obstacles: vec![],
            places: vec![],
        };
        let world = World::new(&map, v);
        // car_1 drives east along y = 1000; car_2 drives south across it at x = 2000.
        let c1 = line(800.0, 1000.0, 150.0, 0.0, 17, 0.0);
        let c2 = line(2000.0, 200.0, 0.0, 150.0, 12, 90.0);
        let n = hold_steps(&c2, &[&c1], &world);
        assert!(n > 0);
        let fp = v.footprint;
        assert!(encounter(&hold(&c2, n), &fp, &c1, &fp, v.separation).is_clear());
        assert!(!encounter(&hold(&c2, n - 1), &fp, &c1, &fp, v.separation).is_clear());
        let y = condition_prediction(&c2, Some(Intent::Yield), &[&c1], &world);
        assert_eq!(y.len(), c2.len() + n);
        assert_eq!(
            condition_prediction(&c2, Some(Intent::GoFirst), &[&c1], &world),
            c2
        );
        assert_eq!(
            condition_prediction(&c2, Some(Intent::Stay), &[&c1], &world).len(),
            1
        );

        let members = vec!["car_1".to_string(), "car_2".to_string()];
        let cues = vec![(
            "car_2".to_string(),
            parse_utterance("I will wait for you to pass."),
        )];
        let plan = derive_plan(&members, &cues, |_, _| true);
        let out = condition_predictions(
            &plan,
            "car_1",
            &c1,
            &[("car_2".to_string(), c2.clone())],
            &world,
        );
        assert_eq!(out[0].1.len(), c2.len() + n);
        // Seen from car_2, car_1 goes first: moving at once.
        let out = condition_predictions(
            &plan,
            "car_2",
            &c2,
            &[("car_1".to_string(), c1.clone())],
            &world,
        );
        assert_eq!(out[0].1, c1);
    }
}
