//! Timelines: where a vehicle is after each step, and how close two timelines come.
//!
//! A timeline is a [`Path`] read as time: entry `k` is the pose after `k` steps, a repeated
//! pose is a step spent waiting, and after its last entry the vehicle stays at its last pose
//! (design §3, §12 `timeline`). Step `k` (for `k ≥ 1`) is the move from entry `k − 1` to
//! entry `k`; both vehicles move through a step at the same time, by the motion model of
//! [`Pose::lerp`], and their gap over it is [`step_separation`].
//!
//! Invariants: deterministic, no I/O, total (empty timelines give no conflicts).

use cape_planner::collision::{step_clear, step_separation, timelines_apart, SEPARATION_TOLERANCE};
use cape_planner::geom::{steps_needed, Footprint, Path, Pose};
use cape_planner::map::{Map, PlaceKind};
use std::collections::BTreeMap;

/// The pose after `k` steps (the last pose once the timeline has ended).
pub fn pose_at(timeline: &[Pose], k: usize) -> Option<Pose> {
    timeline
        .get(k.min(timeline.len().saturating_sub(1)))
        .copied()
}

/// `path` with the vehicle holding at its first pose for `n` more steps first.
pub fn hold(path: &[Pose], n: usize) -> Path {
    let mut out = Vec::with_capacity(path.len() + n);
    if let Some(first) = path.first() {
        out.extend(std::iter::repeat_n(*first, n));
    }
    out.extend_from_slice(path);
    out
}

/// True when a timeline ends at one of the map's exits (within a quarter of the vehicle
/// length `reach`): its vehicle then leaves the world when it arrives.
pub fn ends_at_exit(map: &Map, timeline: &[Pose], reach: f64) -> bool {
    timeline.last().is_some_and(|last| {
        map.places
            .iter()
            .any(|p| p.kind == PlaceKind::Exit && p.pose.distance(last) <= reach)
    })
}

/// How two timelines meet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encounter {
    /// Steps whose gap is below the separation.
    pub conflict_steps: usize,
    /// The first such step (`k`: the move into entry `k`), if any.
    pub first: Option<usize>,
    /// The smallest gap over all steps, map units (∞ for an empty timeline): exact below the
    /// separation; a step clear of the other counts as exactly the separation.
    pub min_gap: f64,
}

impl Encounter {
    /// No step below the separation.
    pub fn is_clear(&self) -> bool {
        self.conflict_steps == 0
    }
}

/// Compares two timelines step by step, until both have ended (a one-pose pair is compared
/// standing still); each vehicle stays at its last pose after its timeline ends. A gap below
/// `separation` is a conflict.
pub fn encounter(
    mine: &[Pose],
    fa: &Footprint,
    other: &[Pose],
    fb: &Footprint,
    separation: f64,
) -> Encounter {
    encounter_leaving(mine, false, fa, other, false, fb, separation)
}

/// As [`encounter`], but a timeline marked as leaving (its vehicle reaches the exit and
/// leaves the world, design §3) is not compared after its last step.
pub fn encounter_leaving(
    mine: &[Pose],
    mine_leaves: bool,
    fa: &Footprint,
    other: &[Pose],
    other_leaves: bool,
    fb: &Footprint,
    separation: f64,
) -> Encounter {
    let mut e = Encounter {
        conflict_steps: 0,
        first: None,
        min_gap: f64::INFINITY,
    };
    if mine.is_empty() || other.is_empty() {
        return e;
    }
    let threshold = separation + SEPARATION_TOLERANCE;
    if timelines_apart(fa, mine, fb, other, threshold) {
        // Never near, whatever the timing: every step is clear, and a clear step counts as
        // `separation` (see below).
        e.min_gap = separation;
        return e;
    }
    let horizon = mine.len().max(other.len()) - 1;
    let mut check = |k: usize, a0: Pose, a1: Pose, b0: Pose, b1: Pose| {
        // Clear steps (most of them) are settled by a cheap bound and count as `separation`,
        // a lower bound of their gap: only gaps below it are measured exactly.
        let clear = step_clear(fa, &a0, &a1, fb, &b0, &b1, threshold);
        let g = if clear {
            separation
        } else {
            step_separation(fa, &a0, &a1, fb, &b0, &b1)
        };
        let g = if g.is_nan() { 0.0 } else { g };
        e.min_gap = e.min_gap.min(g);
        if g < separation {
            e.conflict_steps += 1;
            if e.first.is_none() {
                e.first = Some(k);
            }
        }
    };
    if horizon == 0 {
        let (a, b) = (mine[0], other[0]);
        check(0, a, a, b, b);
        return e;
    }
    for k in 1..=horizon {
        if (mine_leaves && k >= mine.len()) || (other_leaves && k >= other.len()) {
            continue;
        }
        let (Some(a0), Some(a1), Some(b0), Some(b1)) = (
            pose_at(mine, k - 1),
            pose_at(mine, k),
            pose_at(other, k - 1),
            pose_at(other, k),
        ) else {
            break;
        };
        check(k, a0, a1, b0, b1);
    }
    e
}

/// Applies waits and waypoint moves to a path, by the DSL's semantics (design §5): steps
/// index the path's original waypoints; `moves[s] = (dx, dy)` shifts waypoint `s` keeping
/// its heading, and a segment next to a moved waypoint that grows beyond `max_step` is split
/// into the fewest equal steps; `waits[s] = t` holds `t` more steps after reaching waypoint
/// `s`. Returns the timeline and, for each original waypoint, its index in the timeline
/// (where the vehicle first reaches it).
pub fn apply(
    path: &[Pose],
    waits: &BTreeMap<usize, usize>,
    moves: &BTreeMap<usize, (f64, f64)>,
    max_step: f64,
) -> (Path, Vec<usize>) {
    let pts: Vec<Pose> = path
        .iter()
        .enumerate()
        .map(|(k, p)| match moves.get(&k) {
            Some((dx, dy)) => Pose::new(p.x + dx, p.y + dy, p.theta),
            None => *p,
        })
        .collect();
    let mut out: Path = vec![];
    let mut index = vec![];
    for (k, p) in pts.iter().enumerate() {
        if k > 0 {
            let prev = pts[k - 1];
            let edited = moves.contains_key(&k) || moves.contains_key(&(k - 1));
            let n = if edited {
                steps_needed(prev.distance(p), max_step).min(1000)
            } else {
                1
            };
            for i in 1..n {
                out.push(prev.lerp(p, i as f64 / n as f64));
            }
        }
        index.push(out.len());
        out.push(*p);
        let t = waits.get(&k).copied().unwrap_or(0).min(10_000);
        out.extend(std::iter::repeat_n(*p, t));
    }
    (out, index)
}

/// The original waypoint the vehicle is at or has last passed at timeline entry `entry`.
pub fn waypoint_at(index: &[usize], entry: usize) -> usize {
    match index.binary_search(&entry) {
        Ok(k) => k,
        Err(k) => k.saturating_sub(1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cape_planner::geom::VehicleParams;

    fn line(x0: f64, dx: f64, n: usize, y: f64, theta: f64) -> Path {
        (0..n)
            .map(|k| Pose::new(x0 + dx * k as f64, y, theta))
            .collect()
    }

    #[test]
    fn apply_waits_and_moves() {
        let p = line(0.0, 150.0, 5, 0.0, 0.0);
        let mut waits = BTreeMap::new();
        waits.insert(1, 2);
        let (tl, idx) = apply(&p, &waits, &BTreeMap::new(), 150.0);
        assert_eq!(tl.len(), 7);
        assert_eq!(idx, vec![0, 1, 4, 5, 6]);
        assert_eq!(tl[2], tl[1]);
        assert_eq!(waypoint_at(&idx, 3), 1);
        let mut moves = BTreeMap::new();
        moves.insert(2, (0.0, 100.0));
        let (tl, idx) = apply(&p, &BTreeMap::new(), &moves, 150.0);
        // Both segments next to waypoint 2 grow to ~180: two steps each.
        assert_eq!(tl.len(), 7);
        assert_eq!(idx, vec![0, 1, 3, 5, 6]);
        assert_eq!(tl[3].y, 100.0);
        assert_eq!(tl[3].theta, 0.0);
    }

    #[test]
    fn encounter_counts_head_on() {
        let v = VehicleParams::default();
        let fp = v.footprint;
        let a = line(0.0, 150.0, 8, 0.0, 0.0);
        let b = line(1800.0, -150.0, 8, 0.0, 180.0);
        let e = encounter(&a, &fp, &b, &fp, v.separation);
        assert!(e.conflict_steps > 0 && e.first.is_some() && e.min_gap == 0.0);
        let c = line(1800.0, -150.0, 8, 600.0, 180.0);
        let e = encounter(&a, &fp, &c, &fp, v.separation);
        assert!(e.is_clear(), "{e:?}");
        assert!(encounter(&[], &fp, &c, &fp, 60.0).is_clear());
        assert_eq!(hold(&a, 3).len(), a.len() + 3);
    }
}
