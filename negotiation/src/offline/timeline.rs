//! Timelines: where a vehicle is after each step, and how close two timelines come.
//!
//! A timeline is a [`Path`] read as time: entry `k` is the pose after `k` steps, a repeated
//! pose is a step spent waiting, and after its last entry the vehicle stays at its last pose
//! (design §3, §12 `timeline`). Step `k` (for `k ≥ 1`) is the move from entry `k − 1` to
//! entry `k`; both vehicles move through a step at the same time, by the motion model of
//! [`Pose::lerp`], and their gap over it is [`step_separation`].
//!
//! Invariants: deterministic, no I/O, total (empty timelines give no conflicts).

use cape_planner::collision::{
    centre_min_distance, step_clear, step_separation, TimelineBounds, World, SEPARATION_TOLERANCE,
};
use cape_planner::geom::{steps_needed, Footprint, Path, Pose};
use cape_planner::map::{Map, PlaceKind};
use rustc_hash::FxHashMap;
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
    let track = |poses, f, leaves| Track {
        poses,
        delay: 0,
        leaves,
        bounds: TimelineBounds::of(f, poses),
    };
    let threshold = separation + SEPARATION_TOLERANCE;
    compare(
        &track(mine, fa, mine_leaves),
        &track(other, fb, other_leaves),
        separation,
        usize::MAX,
        |a0, a1, b0, b1| measure_step(fa, a0, a1, fb, b0, b1, separation, threshold),
    )
}

/// A timeline as [`encounter`] reads it, with what the comparison needs of it worked out
/// once: whether its vehicle leaves at its end, and its [`TimelineBounds`]. `delay` steps
/// spent holding at the first pose come before `poses` without being copied (a held
/// timeline has the bounds of the one it holds on).
#[derive(Debug, Clone, Copy)]
pub struct Track<'a> {
    poses: &'a [Pose],
    delay: usize,
    leaves: bool,
    bounds: Option<TimelineBounds>,
}

impl Track<'_> {
    /// Entries, holds included (0 for an empty timeline).
    pub fn len(&self) -> usize {
        if self.poses.is_empty() {
            0
        } else {
            self.poses.len() + self.delay
        }
    }

    /// True for an empty timeline.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// `poses` as this timeline re-timed: the same poses in the same order, holds added or
    /// taken away (as waits do), so the same bounds and the same end.
    pub fn retimed<'b>(&self, poses: &'b [Pose]) -> Track<'b> {
        Track {
            poses,
            delay: 0,
            leaves: self.leaves,
            bounds: self.bounds,
        }
    }

    /// This timeline held `n` more steps at its first pose (as [`hold`]).
    pub fn held(&self, n: usize) -> Self {
        Self {
            delay: self.delay + n,
            ..*self
        }
    }

    /// The pose after `k` steps (the last pose once the timeline has ended).
    fn at(&self, k: usize) -> Option<Pose> {
        pose_at(self.poses, k.saturating_sub(self.delay))
    }
}

/// The gaps between the steps of vehicles of one world's vehicle type, each step pair
/// measured once. The synthesizer compares the same steps over and over (every hold length,
/// every wait it tries and every candidate shift the same poses against the same peers), and
/// a step's gap depends only on its four poses, so the gap is kept under their exact bits.
/// Pairs whose centres stay clearly apart are settled without the memo: that bound is
/// cheaper than the lookup.
pub struct StepGaps<'w> {
    world: &'w World,
    threshold: f64,
    memo: FxHashMap<[u64; 12], f64>,
}

impl<'w> StepGaps<'w> {
    /// An empty memo for `world`'s vehicle type and separation.
    pub fn new(world: &'w World) -> Self {
        Self {
            world,
            threshold: world.vehicle().separation + SEPARATION_TOLERANCE,
            memo: FxHashMap::default(),
        }
    }

    /// The world whose vehicle type this measures.
    pub fn world(&self) -> &'w World {
        self.world
    }

    /// `poses` read as a timeline of this world's vehicle type (leaving when it ends at one
    /// of the map's exits).
    pub fn track<'a>(&self, poses: &'a [Pose]) -> Track<'a> {
        let fp = self.world.vehicle().footprint;
        Track {
            poses,
            delay: 0,
            leaves: ends_at_exit(self.world.map(), poses, 0.25 * fp.length),
            bounds: TimelineBounds::of(&fp, poses),
        }
    }

    /// [`encounter_leaving`] of two tracks, with the count of conflicting steps stopping
    /// once it reaches `limit` (then `first` and `min_gap` are of the steps compared so far):
    /// a search that only needs to know whether a trial beats its best so far stops there.
    pub fn encounter(&mut self, mine: &Track<'_>, other: &Track<'_>, limit: usize) -> Encounter {
        let v = *self.world.vehicle();
        let (fp, separation, threshold) = (v.footprint, v.separation, self.threshold);
        let radius = fp.circumradius();
        let memo = &mut self.memo;
        compare(mine, other, separation, limit, |a0, a1, b0, b1| {
            // The first test of `step_clear`, term for term.
            if centre_min_distance(a0, a1, b0, b1) - radius - radius >= threshold {
                return separation;
            }
            let key = [
                a0.x, a0.y, a0.theta, a1.x, a1.y, a1.theta, b0.x, b0.y, b0.theta, b1.x, b1.y,
                b1.theta,
            ]
            .map(f64::to_bits);
            *memo
                .entry(key)
                .or_insert_with(|| measure_step(&fp, a0, a1, &fp, b0, b1, separation, threshold))
        })
    }
}

/// One step's gap as an [`Encounter`] counts it: steps clear of each other (most of them)
/// are settled by a cheap bound and count as `separation`, a lower bound of their gap; only
/// gaps below it are measured exactly. An unmeasurable gap counts as 0.
#[allow(clippy::too_many_arguments)]
fn measure_step(
    fa: &Footprint,
    a0: &Pose,
    a1: &Pose,
    fb: &Footprint,
    b0: &Pose,
    b1: &Pose,
    separation: f64,
    threshold: f64,
) -> f64 {
    let g = if step_clear(fa, a0, a1, fb, b0, b1, threshold) {
        separation
    } else {
        step_separation(fa, a0, a1, fb, b0, b1)
    };
    if g.is_nan() {
        0.0
    } else {
        g
    }
}

/// The step-by-step comparison behind [`encounter_leaving`] and [`StepGaps::encounter`],
/// with `gap` measuring one step and the conflict count stopping at `limit`.
fn compare(
    mine: &Track<'_>,
    other: &Track<'_>,
    separation: f64,
    limit: usize,
    mut gap: impl FnMut(&Pose, &Pose, &Pose, &Pose) -> f64,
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
    if let (Some(a), Some(b)) = (&mine.bounds, &other.bounds) {
        if a.apart(b, threshold) {
            // Never near, whatever the timing: every step is clear, and a clear step counts
            // as `separation`.
            e.min_gap = separation;
            return e;
        }
    }
    let (mine_len, other_len) = (mine.len(), other.len());
    let horizon = mine_len.max(other_len) - 1;
    let mut check = |k: usize, a0: Pose, a1: Pose, b0: Pose, b1: Pose| {
        let g = gap(&a0, &a1, &b0, &b1);
        e.min_gap = e.min_gap.min(g);
        if g < separation {
            e.conflict_steps += 1;
            if e.first.is_none() {
                e.first = Some(k);
            }
        }
        e.conflict_steps < limit
    };
    if horizon == 0 {
        if let (Some(a), Some(b)) = (mine.at(0), other.at(0)) {
            check(0, a, a, b, b);
        }
        return e;
    }
    for k in 1..=horizon {
        if (mine.leaves && k >= mine_len) || (other.leaves && k >= other_len) {
            continue;
        }
        let (Some(a0), Some(a1), Some(b0), Some(b1)) =
            (mine.at(k - 1), mine.at(k), other.at(k - 1), other.at(k))
        else {
            break;
        };
        if !check(k, a0, a1, b0, b1) {
            break;
        }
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

    /// A random walk of up to 12 poses near the origin, so that pairs meet often.
    fn walk() -> impl proptest::strategy::Strategy<Value = Path> {
        use proptest::prelude::*;
        (
            (-400.0..400.0f64, -400.0..400.0f64, -180.0..180.0f64),
            proptest::collection::vec((-150.0..150.0f64, -150.0..150.0f64, -30.0..30.0f64), 0..12),
        )
            .prop_map(|((x, y, t), moves)| {
                let mut p = vec![Pose::new(x, y, t)];
                for (dx, dy, dt) in moves {
                    let last = p[p.len() - 1];
                    p.push(Pose::new(last.x + dx, last.y + dy, last.theta + dt));
                }
                p
            })
    }

    proptest::proptest! {
        /// The memo changes nothing: held or not, with a limit or not, the encounter of
        /// two tracks is the plain one (the count cut at the limit).
        #[test]
        fn memoised_encounters_are_the_plain_ones(
            a in walk(),
            b in walk(),
            hold_a in 0usize..6,
            limit in 1usize..8,
        ) {
            let map = Map {
                name: "open".into(),
                width: 4000.0,
                height: 3000.0,
                units_per_meter: 100.0,
                obstacles: vec![],
                places: vec![],
            };
            let v = VehicleParams::default();
            let world = World::new(&map, v);
            let mut gaps = StepGaps::new(&world);
            let fp = v.footprint;
            let held = hold(&a, hold_a);
            let plain = encounter(&held, &fp, &b, &fp, v.separation);
            let (ta, tb) = (gaps.track(&a).held(hold_a), gaps.track(&b));
            // Twice: measured, then from the memo.
            for _ in 0..2 {
                let memo = gaps.encounter(&ta, &tb, usize::MAX);
                proptest::prop_assert_eq!(memo, plain);
                let cut = gaps.encounter(&ta, &tb, limit);
                proptest::prop_assert_eq!(cut.conflict_steps, plain.conflict_steps.min(limit));
                proptest::prop_assert_eq!(cut.first, plain.first);
            }
            let retimed = gaps.track(&a).retimed(&held);
            proptest::prop_assert_eq!(gaps.encounter(&retimed, &tb, usize::MAX), plain);
        }
    }
}
