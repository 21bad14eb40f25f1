//! The homotopy-aware RRT that proposes a vehicle's candidate paths (design §4).
//!
//! [`plan_candidates`] grows two trees in (x, y), one from the start and one from the goal
//! (bidirectional RRT-Connect whose connect step is a straight link between the trees).
//! Every node carries the homotopy word of its tree path ([`crate::homotopy`]). When a new
//! node can be linked straight to a node of the other tree, the class of the joined path is
//! computed *before* any collision check, and a class already found is skipped: classes
//! found are blocked, so every accepted link is a path in a new class. The search goes on
//! until it has `k` classes or its budget is spent.
//!
//! # Search
//! - The straight line from start to goal is tried first.
//! - Each root is seeded with straight moves along its heading, both ways (the way out of a
//!   parking bay, where the vehicle cannot turn yet).
//! - Samples are uniform over the map, redrawn a few times when the clearance grid says they
//!   are cramped; with probability `goal_bias` a tree steers towards a node of the other.
//! - A tree lives in the covering space: nodes reached by different routes (words) are kept
//!   apart, and with probability `class_bias` a tree grows from the nearest node of a random
//!   one of its words, so a region already reached one way can be reached the other way too.
//!   A tree path whose word names a hole twice (winding round it) is not grown.
//! - A new node tries links to the nearest node of the other tree for each distinct joined
//!   class (the other node's word and the cuts the link crosses), nearest first, within
//!   `connect_radius`.
//! - Joined words that wind are never accepted. With no hole there is one class and with one
//!   hole two (left and right), so the search stops there; otherwise it stops after
//!   `stall_iterations` without a new candidate, or at `max_iterations`.
//!
//! # Collision model
//! The footprint is a rectangle, symmetric under a half turn, so what collides depends on the
//! heading modulo 180°: the vehicle may drive backwards. An edge is checked with the footprint
//! along the edge's direction; at every node the turn in place between the incoming and the
//! outgoing direction (the smaller of the two turns that align the footprint, at most 90°) is
//! checked, and so are the turn from the start heading and the turn to the goal heading.
//! Other vehicles (`blockers`) are obstacles kept `separation` away, and holes of the
//! homotopy space like any obstacle.
//!
//! # From a tree path to a candidate
//! 1. **Loops**: where the joined path crosses itself, the loop is cut out (if the turn at
//!    the crossing is safe); the class is then recomputed and must still be new.
//! 2. **Shortcuts**: greedy string pulling over the path cut into `max_step` pieces (the
//!    farthest point a straight, safe, class-keeping shortcut reaches, found by exponential
//!    and binary search), then `smoothing_attempts` random shortcuts between points on the
//!    path, then dropping vertices that lie in line. A shortcut is kept only when its edge
//!    and the turns at both ends are safe and the class is unchanged. A result that crosses
//!    itself is dropped.
//! 3. **Headings**: each segment is driven facing its direction or its opposite, whichever is
//!    closer to the previous heading (the start heading for the first). When that leaves the
//!    vehicle more than 90° from the goal heading at the goal, the heading is flipped once,
//!    where that turns the least and is checked safe: the long way round at a corner, the
//!    long turn at the goal, or a half turn in place at a roomy point along the way.
//! 4. **Resampling**: each segment is cut into the fewest equal steps no longer than
//!    `max_step`. Waypoint 0 is the start pose exactly and the last waypoint the goal pose
//!    exactly. A corner's first step moves and turns together (the motion model); where that
//!    step is not safe, the vehicle turns in place first (an extra waypoint with the same x, y
//!    and the new θ), and a goal turn that is not safe while moving is made in place at the
//!    goal.
//! 5. **Check**: the path must pass [`World::check_path`] under the exact motion model (with
//!    the blockers).
//! 6. **Looser paths**: when steps 3–5 fail on the smoothed path, they are tried on the path
//!    only string-pulled, then on the loop-cut tree path. A tight path can leave no corner
//!    roomy enough for the half turn that makes the vehicle end facing the goal's way (two
//!    bays side by side, the path pulled against the row), while the tree's own path, seeded
//!    straight out of the bay to the aisle's centre line, has one. When all three fail the
//!    class is dropped.
//!
//! Candidates are sorted by length (index 0 the shortest, ties by class). The same inputs
//! and seed give the same output, bit for bit: the only randomness is [`Rng`], and nothing
//! depends on time or hashing.
//!
//! # Cost
//! The map's clearance grid is built on the first query of a [`World`] (about a millisecond
//! for the parking lot; [`World::prepare`] builds it up front) and shared by every later
//! query and clone. The homotopy space is rebuilt per query (tens of microseconds), since
//! it depends on the blockers. After that, `k = 3` between the parking lot's far spots
//! takes about 0.6 ms (median over seeds; see `benches/rrt.rs`).

use crate::collision::{footprint_gap, segments_intersect, World};
use crate::geom::{angle_diff_deg, heading_deg, normalize_deg, path_length, steps_needed};
use crate::geom::{Path, Point, Pose};
use crate::homotopy::{Crossing, HomotopyClass, HomotopySpace};
use crate::rng::Rng;

/// Parameters of [`plan_candidates`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlanParams {
    /// How many candidates (distinct homotopy classes) to look for; at least 1.
    pub k: usize,
    /// Seed of the sampler: the same seed gives the same candidates.
    pub seed: u64,
    /// Return one candidate only (the ablation switch of design §4).
    pub single_path: bool,
    /// Budget: how many tree extensions to try before giving up.
    pub max_iterations: usize,
    /// Longest tree edge, map units; `None` for 3 × the vehicle's `max_step`.
    pub step_length: Option<f64>,
    /// Probability of steering a tree towards a node of the other tree instead of a uniform
    /// sample, in [0, 1].
    pub goal_bias: f64,
    /// How many nodes of the other tree (the nearest for each joined class) a new node
    /// considers linking to.
    pub connect_neighbours: usize,
    /// Longest link between the trees, map units; `None` for 2 × the step length.
    pub connect_radius: Option<f64>,
    /// Probability of growing a tree from the nearest node of a random one of its words
    /// (routes) instead of the nearest node overall, in [0, 1].
    pub class_bias: f64,
    /// How many of those links may be collision-checked per new node (links whose class is
    /// already found cost no collision check).
    pub connect_checks: usize,
    /// How many steps the other tree may also grow greedily towards a new node that found
    /// no link (the classic RRT-Connect extension; 0 by default, where direct links do
    /// better).
    pub connect_steps: usize,
    /// Samples are redrawn (up to `sample_tries` times) when nearer than this to a map
    /// obstacle; `None` for half the width plus the margin plus half a `max_step`.
    pub sample_room: Option<f64>,
    /// How many draws a sample may take to find room (1: plain uniform sampling).
    pub sample_tries: usize,
    /// Once a candidate is found, stop after this many iterations without a new class
    /// (there may be no more classes worth having).
    pub stall_iterations: usize,
    /// Random shortcut attempts per candidate after the string pulling.
    pub smoothing_attempts: usize,
}

impl Default for PlanParams {
    fn default() -> Self {
        PlanParams {
            k: 3,
            seed: 0,
            single_path: false,
            max_iterations: 3000,
            step_length: None,
            goal_bias: 0.15,
            connect_neighbours: 6,
            connect_radius: None,
            class_bias: 0.5,
            connect_checks: 2,
            connect_steps: 0,
            stall_iterations: 800,
            sample_room: None,
            sample_tries: 8,
            smoothing_attempts: 48,
        }
    }
}

/// One candidate path.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Position in the sorted list: 0 is the shortest.
    pub index: usize,
    /// The waypoints: waypoint 0 the start pose, the last the goal pose, every segment at
    /// most `max_step` long.
    pub path: Path,
    /// Its homotopy class (in the [`HomotopySpace`] of the world with the blockers).
    pub class: HomotopyClass,
    /// Length of the polyline through its positions, map units.
    pub length: f64,
}

/// Why no candidate could be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The start or goal pose has a non-finite coordinate.
    #[error("the {which} pose ({x}, {y}, {theta}) is not finite", x = pose.x, y = pose.y, theta = pose.theta)]
    InvalidPose {
        /// `start` or `goal`.
        which: &'static str,
        /// The pose given.
        pose: Pose,
    },
    /// A parameter (of the call or of the vehicle) is out of range.
    #[error("invalid planner parameter: {reason}")]
    InvalidParams {
        /// What is wrong.
        reason: String,
    },
    /// The vehicle at its start pose is closer than the safety margin to an obstacle or
    /// outside the map.
    #[error("start pose ({x:.1}, {y:.1}, {theta:.1}) is in collision with {what}: clearance {clearance:.1} < margin {margin:.1}", x = pose.x, y = pose.y, theta = pose.theta)]
    StartInCollision {
        /// The start pose.
        pose: Pose,
        /// What it is too close to, e.g. `obstacle island_1`.
        what: String,
        /// Its clearance, map units.
        clearance: f64,
        /// The margin required.
        margin: f64,
    },
    /// The vehicle at its goal pose would be closer than the safety margin to an obstacle or
    /// outside the map.
    #[error("goal pose ({x:.1}, {y:.1}, {theta:.1}) is in collision with {what}: clearance {clearance:.1} < margin {margin:.1}", x = pose.x, y = pose.y, theta = pose.theta)]
    GoalInCollision {
        /// The goal pose.
        pose: Pose,
        /// What it is too close to.
        what: String,
        /// Its clearance, map units.
        clearance: f64,
        /// The margin required.
        margin: f64,
    },
    /// No collision-free path was found within the iteration budget.
    #[error("no collision-free path found within {iterations} iterations")]
    NoPath {
        /// The budget that was spent.
        iterations: usize,
    },
}

/// Plans up to `params.k` collision-free candidate paths from `start` to `goal`, pairwise in
/// distinct homotopy classes, sorted by length (see the module docs).
///
/// `blockers` are other vehicles' current poses, treated as obstacles the footprint keeps
/// `separation` from (they are holes of the homotopy space too). A blocker already closer
/// than `separation` to the start or the goal pose is ignored, since no path could keep
/// clear of it.
///
/// # Errors
/// [`PlanError::InvalidPose`], [`PlanError::InvalidParams`],
/// [`PlanError::StartInCollision`], [`PlanError::GoalInCollision`] for bad input, and
/// [`PlanError::NoPath`] when the budget ran out before any path was found. Fewer than `k`
/// candidates is not an error.
pub fn plan_candidates(
    world: &World,
    start: Pose,
    goal: Pose,
    blockers: &[Pose],
    params: &PlanParams,
) -> Result<Vec<Candidate>, PlanError> {
    plan(world, start, goal, blockers, params, Classes::Wanted)
}

/// The one path [`plan_candidates`] plans with `k = 1`, without its homotopy class (for
/// predicting where another vehicle drives). Where the straight line is free, that is the
/// path, found without building the homotopy space of the world and its blockers: the costly
/// part of a query among many vehicles, and only needed to tell classes apart.
///
/// # Errors
/// As [`plan_candidates`].
pub fn plan_path(
    world: &World,
    start: Pose,
    goal: Pose,
    blockers: &[Pose],
    params: &PlanParams,
) -> Result<Path, PlanError> {
    let one = PlanParams {
        k: 1,
        ..params.clone()
    };
    let found = plan(world, start, goal, blockers, &one, Classes::NotWanted)?;
    found
        .into_iter()
        .next()
        .map(|c| c.path)
        .ok_or(PlanError::NoPath {
            iterations: one.max_iterations,
        })
}

/// Whether the caller needs the candidates' homotopy classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Classes {
    Wanted,
    NotWanted,
}

fn plan(
    world: &World,
    start: Pose,
    goal: Pose,
    blockers: &[Pose],
    params: &PlanParams,
    classes: Classes,
) -> Result<Vec<Candidate>, PlanError> {
    validate(world, &start, &goal, params)?;
    let vehicle = *world.vehicle();
    let fp = vehicle.footprint;
    let kept: Vec<Pose> = blockers
        .iter()
        .filter(|b| {
            b.is_finite()
                && footprint_gap(&fp, &start, &fp, b) >= vehicle.separation
                && footprint_gap(&fp, &goal, &fp, b) >= vehicle.separation
        })
        .copied()
        .collect();
    let owned;
    let w: &World = if kept.is_empty() {
        world
    } else {
        owned = world.with_vehicles(&kept);
        &owned
    };
    let margin = vehicle.safety_margin;
    let c = w.pose_clearance(&start);
    if c.distance < margin {
        return Err(PlanError::StartInCollision {
            pose: start,
            what: w.describe(c.nearest),
            clearance: c.distance,
            margin,
        });
    }
    let c = w.pose_clearance(&goal);
    if c.distance < margin {
        return Err(PlanError::GoalInCollision {
            pose: goal,
            what: w.describe(c.nearest),
            clearance: c.distance,
            margin,
        });
    }
    let one_path = params.single_path || params.k <= 1;
    if classes == Classes::NotWanted && one_path {
        // The straight cases need no classes: tried in a space without holes, where every
        // path is in the one class, they give the same path as in the real space.
        let m = w.map();
        let no_holes =
            HomotopySpace::from_shapes(m.width, m.height, &[], vehicle.footprint.width, margin);
        let mut probe = Planner::new(w, &no_holes, start, goal, params, 1);
        if probe.straight() {
            return sorted(probe.candidates, params);
        }
    }
    let space = HomotopySpace::new(w);
    // Without holes every path is in the one class; round one hole there are two routes
    // that do not wind round it (left and right), whatever the endpoints.
    let k = match (params.single_path, space.hole_count()) {
        (true, _) | (_, 0) => 1,
        (false, 1) => params.k.min(2),
        _ => params.k,
    };
    let mut planner = Planner::new(w, &space, start, goal, params, k);
    planner.run();
    sorted(planner.candidates, params)
}

/// The candidates found, shortest first (equal lengths by class), indexed; none found is
/// [`PlanError::NoPath`].
fn sorted(candidates: Vec<Candidate>, params: &PlanParams) -> Result<Vec<Candidate>, PlanError> {
    let mut out = candidates;
    if out.is_empty() {
        return Err(PlanError::NoPath {
            iterations: params.max_iterations,
        });
    }
    out.sort_by(|a, b| {
        a.length
            .total_cmp(&b.length)
            .then_with(|| a.class.cmp(&b.class))
    });
    for (i, c) in out.iter_mut().enumerate() {
        c.index = i;
    }
    Ok(out)
}

fn validate(
    world: &World,
    start: &Pose,
    goal: &Pose,
    params: &PlanParams,
) -> Result<(), PlanError> {
    for (which, pose) in [("start", start), ("goal", goal)] {
        if !pose.is_finite() {
            return Err(PlanError::InvalidPose { which, pose: *pose });
        }
    }
    let bad = |reason: String| Err(PlanError::InvalidParams { reason });
    if params.k == 0 {
        return bad("k must be at least 1".into());
    }
    let v = world.vehicle();
    if !(v.max_step.is_finite() && v.max_step > 0.0) {
        return bad(format!("max_step must be positive, got {}", v.max_step));
    }
    let fp = v.footprint;
    if !(fp.length.is_finite() && fp.width.is_finite() && fp.length >= 0.0 && fp.width >= 0.0) {
        return bad(format!(
            "footprint [{}, {}] is not a size",
            fp.length, fp.width
        ));
    }
    if !(v.safety_margin.is_finite() && v.separation.is_finite()) {
        return bad("safety_margin and separation must be finite".into());
    }
    if let Some(s) = params.step_length {
        if !(s.is_finite() && s > 0.0) {
            return bad(format!("step_length must be positive, got {s}"));
        }
    }
    for (name, v) in [
        ("goal_bias", params.goal_bias),
        ("class_bias", params.class_bias),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return bad(format!("{name} must be in [0, 1], got {v}"));
        }
    }
    if let Some(r) = params.connect_radius {
        if !(r.is_finite() && r > 0.0) {
            return bad(format!("connect_radius must be positive, got {r}"));
        }
    }
    if let Some(r) = params.sample_room {
        if !r.is_finite() {
            return bad(format!("sample_room must be finite, got {r}"));
        }
    }
    let m = world.map();
    if !(m.width.is_finite() && m.height.is_finite() && m.width > 0.0 && m.height > 0.0) {
        return bad(format!("map size {} x {} is not usable", m.width, m.height));
    }
    Ok(())
}

/// `dir` or `dir + 180°`, whichever is the smaller turn from `prev` (forwards on a tie).
fn closest_parity(dir: f64, prev: f64) -> f64 {
    let a = normalize_deg(dir);
    let b = normalize_deg(dir + 180.0);
    if angle_diff_deg(a, prev).abs() <= angle_diff_deg(b, prev).abs() {
        a
    } else {
        b
    }
}

fn pose(p: &Point, theta: f64) -> Pose {
    Pose::new(p.x, p.y, theta)
}

/// Collision questions the planner asks, in terms of the vehicle's motion.
struct Checker<'a> {
    world: &'a World,
}

impl Checker<'_> {
    /// The footprint driving straight from `a` to `b` facing `heading` (or its opposite).
    fn edge(&self, a: &Point, b: &Point, heading: f64) -> bool {
        self.world
            .step_is_safe(&pose(a, heading), &pose(b, heading))
    }

    /// Turning in place at `p` from `from` to `to` (the shorter way).
    fn turn(&self, p: &Point, from: f64, to: f64) -> bool {
        if angle_diff_deg(to, from).abs() < 1e-9 {
            return true;
        }
        self.world.step_is_safe(&pose(p, from), &pose(p, to))
    }

    /// The smaller turn at `p` that aligns the footprint from direction `from` to `to`.
    fn align(&self, p: &Point, from: f64, to: f64) -> bool {
        self.turn(p, from, closest_parity(to, from))
    }
}

/// A tree node.
struct Node {
    p: Point,
    /// Index of the parent; `usize::MAX` at the root.
    parent: usize,
    /// The footprint's heading at this node (mod 180° is what matters): the root pose's
    /// heading at the root, the incoming edge's direction elsewhere.
    heading: f64,
    /// The homotopy word of the tree path from the root to this node, as an index into
    /// [`Tree::words`].
    word: usize,
}

/// One of the two trees. Nodes reached by different routes (different words) are kept
/// apart: a tree lives in the covering space, so a region can be reached both ways.
struct Tree {
    nodes: Vec<Node>,
    /// The distinct words of the nodes, in order of first appearance.
    words: Vec<HomotopyClass>,
    /// Node positions, words and cut sides ([`HomotopySpace::side_mask`]) again, packed
    /// for the nearest-node scans.
    xs: Vec<f64>,
    ys: Vec<f64>,
    ws: Vec<u32>,
    sides: Vec<Option<u64>>,
}

impl Tree {
    fn new(root: &Pose, space: &HomotopySpace) -> Tree {
        Tree {
            nodes: vec![Node {
                p: root.point(),
                parent: usize::MAX,
                heading: root.theta,
                word: 0,
            }],
            words: vec![HomotopyClass::empty()],
            xs: vec![root.x],
            ys: vec![root.y],
            ws: vec![0],
            sides: vec![space.side_mask(&root.point())],
        }
    }

    fn push(&mut self, node: Node, space: &HomotopySpace) -> usize {
        self.xs.push(node.p.x);
        self.ys.push(node.p.y);
        self.ws.push(node.word as u32);
        self.sides.push(space.side_mask(&node.p));
        self.nodes.push(node);
        self.nodes.len() - 1
    }

    fn intern(&mut self, w: HomotopyClass) -> usize {
        match self.words.iter().position(|x| *x == w) {
            Some(i) => i,
            None => {
                self.words.push(w);
                self.words.len() - 1
            }
        }
    }

    /// The nearest node to `p`, among those with word `word` when given.
    fn nearest(&self, p: &Point, word: Option<usize>) -> Option<usize> {
        let mut best = None;
        let mut best_d = f64::INFINITY;
        match word {
            None => {
                for (i, (x, y)) in self.xs.iter().zip(&self.ys).enumerate() {
                    let d = (x - p.x) * (x - p.x) + (y - p.y) * (y - p.y);
                    if d < best_d {
                        best_d = d;
                        best = Some(i);
                    }
                }
            }
            Some(w) => {
                let w = w as u32;
                for (i, ((x, y), nw)) in self.xs.iter().zip(&self.ys).zip(&self.ws).enumerate() {
                    let d = (x - p.x) * (x - p.x) + (y - p.y) * (y - p.y);
                    if *nw == w && d < best_d {
                        best_d = d;
                        best = Some(i);
                    }
                }
            }
        }
        best
    }

    /// The nearest node within `radius` of `p` for every distinct pair of (the node's word,
    /// the cuts a straight segment from it to `p` crosses): for linking, each pair is one
    /// class of joined path; for growing, each is one sheet of the covering space `p` can
    /// be reached in. Nearest first, as (squared distance, node).
    fn nearest_per_join(
        &self,
        p: &Point,
        radius: f64,
        space: &HomotopySpace,
        scratch: &mut Vec<Crossing>,
        keys: &mut Vec<(u32, u64, f64, usize)>,
        out: &mut Vec<(f64, usize)>,
    ) {
        keys.clear();
        let r2 = radius * radius;
        let p_side = space.side_mask(p);
        for (i, ((x, y), w)) in self.xs.iter().zip(&self.ys).zip(&self.ws).enumerate() {
            let d = (x - p.x) * (x - p.x) + (y - p.y) * (y - p.y);
            if d > r2 {
                continue;
            }
            let link = if p_side.is_some() && self.sides[i] == p_side {
                // Same side of every cut's line: the link crosses nothing.
                0
            } else {
                scratch.clear();
                space.segment_crossings(&Point::new(*x, *y), p, scratch);
                match pack_word(scratch) {
                    Some(k) => k,
                    None => continue,
                }
            };
            match keys.iter_mut().find(|k| k.0 == *w && k.1 == link) {
                Some(k) => {
                    if d < k.2 {
                        k.2 = d;
                        k.3 = i;
                    }
                }
                None => keys.push((*w, link, d, i)),
            }
        }
        out.clear();
        out.extend(keys.iter().map(|k| (k.2, k.3)));
        out.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    }

    /// The points from the root to node `i`, root first.
    fn points_to(&self, mut i: usize) -> Vec<Point> {
        let mut v = Vec::new();
        while i < self.nodes.len() {
            v.push(self.nodes[i].p);
            i = self.nodes[i].parent;
        }
        v.reverse();
        v
    }
}

/// A short word packed into a number (up to four letters); `None` for longer words.
fn pack_word(w: &[Crossing]) -> Option<u64> {
    if w.len() > 4 {
        return None;
    }
    let mut key = 0u64;
    for c in w {
        let letter = u64::from(c.hole).checked_mul(2)? + u64::from(c.clockwise) + 1;
        if letter >= 1 << 16 {
            return None;
        }
        key = (key << 16) | letter;
    }
    Some(key)
}

/// True when a reduced word names some hole twice: the path winds round it (or spirals
/// round several), which no useful route does.
fn winds(w: &[Crossing]) -> bool {
    w.iter()
        .enumerate()
        .any(|(i, c)| w[..i].iter().any(|d| d.hole == c.hole))
}

/// Appends `c` to the word `w`, cancelling it against an inverse last letter.
fn push_reduced(w: &mut Vec<Crossing>, c: Crossing) {
    if w.last() == Some(&c.inverse()) {
        w.pop();
    } else {
        w.push(c);
    }
}

struct Planner<'a> {
    world: &'a World,
    check: Checker<'a>,
    space: &'a HomotopySpace,
    start: Pose,
    goal: Pose,
    params: &'a PlanParams,
    k: usize,
    step: f64,
    rng: Rng,
    /// Tree 0 grows from the start, tree 1 from the goal.
    trees: [Tree; 2],
    found: Vec<HomotopyClass>,
    candidates: Vec<Candidate>,
    /// Sampling box for the centre (it can never be nearer the boundary than half a width
    /// plus the margin).
    lo: Point,
    hi: Point,
    scratch: Vec<Crossing>,
    near: Vec<(f64, usize)>,
    keys: Vec<(u32, u64, f64, usize)>,
    /// How far from obstacles a preferred sample is.
    room: f64,
    iteration: usize,
    /// The iteration that last found a new class.
    last_progress: usize,
}

impl<'a> Planner<'a> {
    fn new(
        world: &'a World,
        space: &'a HomotopySpace,
        start: Pose,
        goal: Pose,
        params: &'a PlanParams,
        k: usize,
    ) -> Planner<'a> {
        let v = world.vehicle();
        let step = params.step_length.unwrap_or(3.0 * v.max_step);
        let m = world.map();
        let inset = (0.5 * v.footprint.width + v.safety_margin).max(0.0);
        let (mut lo, mut hi) = (
            Point::new(inset, inset),
            Point::new(m.width - inset, m.height - inset),
        );
        if lo.x > hi.x {
            lo.x = 0.5 * m.width;
            hi.x = lo.x;
        }
        if lo.y > hi.y {
            lo.y = 0.5 * m.height;
            hi.y = lo.y;
        }
        Planner {
            world,
            check: Checker { world },
            space,
            start,
            goal,
            params,
            k,
            step,
            rng: Rng::new(params.seed),
            trees: [Tree::new(&start, space), Tree::new(&goal, space)],
            found: Vec::new(),
            candidates: Vec::new(),
            lo,
            hi,
            scratch: Vec::new(),
            near: Vec::new(),
            keys: Vec::new(),
            room: params
                .sample_room
                .unwrap_or(0.5 * v.footprint.width + v.safety_margin + 0.5 * v.max_step),
            iteration: 0,
            last_progress: 0,
        }
    }

    fn run(&mut self) {
        if self.straight() {
            return;
        }
        self.seed_root(0);
        self.seed_root(1);
        let mut side = 0usize;
        for iteration in 0..self.params.max_iterations {
            if self.candidates.len() >= self.k {
                break;
            }
            self.iteration = iteration;
            if !self.candidates.is_empty()
                && iteration - self.last_progress > self.params.stall_iterations
            {
                break;
            }
            let target = if self.rng.unit() < self.params.goal_bias {
                let other = &self.trees[1 - side];
                other.nodes[self.rng.index(other.nodes.len())].p
            } else {
                self.sample()
            };
            let e = self.extend(side, &target);
            if let Some(i) = e {
                let linked = self.connect(side, i);
                if !linked && self.candidates.len() < self.k {
                    // RRT-Connect: the other tree grows greedily towards the new node.
                    let other = 1 - side;
                    let target = self.trees[side].nodes[i].p;
                    let Some(mut from) = self.trees[other].nearest(&target, None) else {
                        continue;
                    };
                    for _ in 0..self.params.connect_steps {
                        let Some(j) = self.extend_from(other, from, &target) else {
                            break;
                        };
                        if self.connect(other, j) || self.candidates.len() >= self.k {
                            break;
                        }
                        from = j;
                    }
                }
            }
            side = 1 - side;
        }
    }

    /// The cases that need no search: the start at the goal, and the straight line, when it
    /// is free the shortest path of its class. True when the search is over (the start at
    /// the goal, or `k` candidates found).
    fn straight(&mut self) -> bool {
        let (s, g) = (self.start.point(), self.goal.point());
        if (s - g).norm() < 1e-6 {
            self.same_place();
            return true;
        }
        let dir = heading_deg(&s, &g).unwrap_or(self.start.theta);
        if self.check.edge(&s, &g, dir)
            && self.check.align(&s, self.start.theta, dir)
            && self.check.align(&g, dir, self.goal.theta)
        {
            let class = self.space.segment_class(&s, &g);
            self.accept(vec![s, g], class);
        }
        self.candidates.len() >= self.k
    }

    /// A uniform sample of the map, preferring (a few tries) points with room around them:
    /// at least `sample_room` from every map obstacle by the clearance grid.
    fn sample(&mut self) -> Point {
        let mut p = Point::origin();
        for _ in 0..self.params.sample_tries.max(1) {
            p = Point::new(
                self.rng.range(self.lo.x, self.hi.x.max(self.lo.x + 1e-9)),
                self.rng.range(self.lo.y, self.hi.y.max(self.lo.y + 1e-9)),
            );
            if self
                .world
                .static_distance_hint(&p)
                .is_none_or(|d| d >= self.room)
            {
                break;
            }
        }
        p
    }

    /// Start and goal at the same place: turn in place, if that is safe.
    fn same_place(&mut self) {
        let path = if angle_diff_deg(self.goal.theta, self.start.theta).abs() < 1e-9 {
            vec![self.start]
        } else {
            vec![self.start, self.goal]
        };
        if self.world.check_path(&path).is_ok() {
            self.candidates.push(Candidate {
                index: 0,
                length: 0.0,
                path,
                class: HomotopyClass::empty(),
            });
        }
    }

    /// Grows tree `side` one step towards `target`; the new node's index. Usually from the
    /// nearest node; with probability `class_bias` from the nearest node of a random one of
    /// the routes (sheets of the covering space) by which the tree can reach the target, so
    /// a region already reached one way is reached the other way too.
    fn extend(&mut self, side: usize, target: &Point) -> Option<usize> {
        let tree = &self.trees[side];
        let u = self.rng.unit();
        let ni = if u < 0.5 * self.params.class_bias && tree.words.len() > 1 {
            // A random route of the tree, from its node nearest the target.
            let w = self.rng.index(tree.words.len());
            tree.nearest(target, Some(w))
        } else if self.space.hole_count() > 0 && u < self.params.class_bias {
            let mut near = std::mem::take(&mut self.near);
            let mut keys = std::mem::take(&mut self.keys);
            let mut scratch = std::mem::take(&mut self.scratch);
            tree.nearest_per_join(
                target,
                f64::INFINITY,
                self.space,
                &mut scratch,
                &mut keys,
                &mut near,
            );
            // Only sheets a tree may grow into: the word there must not wind.
            let words = &tree.words;
            near.retain(|&(_, i)| {
                let n = &tree.nodes[i];
                scratch.clear();
                self.space.segment_crossings(&n.p, target, &mut scratch);
                if scratch.is_empty() {
                    return true;
                }
                let mut w = words[n.word].word().to_vec();
                for &c in scratch.iter() {
                    push_reduced(&mut w, c);
                }
                !winds(&w)
            });
            let pick = near.get(self.rng.index(near.len())).map(|x| x.1);
            self.near = near;
            self.keys = keys;
            self.scratch = scratch;
            pick
        } else {
            tree.nearest(target, None)
        }?;
        self.extend_from(side, ni, target)
    }

    /// Grows tree `side` from node `ni` one step towards `target`; the new node's index.
    fn extend_from(&mut self, side: usize, ni: usize, target: &Point) -> Option<usize> {
        let n = &self.trees[side].nodes[ni];
        let d = target - n.p;
        let dist = d.norm();
        if dist < 1e-6 {
            return None;
        }
        let q = if dist > self.step {
            n.p + d * (self.step / dist)
        } else {
            *target
        };
        let dir = heading_deg(&n.p, &q)?;
        let heading = closest_parity(dir, n.heading);
        if !self.check.edge(&n.p, &q, heading) {
            return None;
        }
        if !self.check.turn(&n.p, n.heading, heading) {
            return None;
        }
        self.scratch.clear();
        self.space.segment_crossings(&n.p, &q, &mut self.scratch);
        let n_word = n.word;
        let space = self.space;
        let tree = &mut self.trees[side];
        let word = if self.scratch.is_empty() {
            n_word
        } else {
            let mut w = tree.words[n_word].clone();
            w.extend(&self.scratch);
            if winds(w.word()) {
                // A tree path that goes round a hole twice leads nowhere useful.
                return None;
            }
            tree.intern(w)
        };
        Some(tree.push(
            Node {
                p: q,
                parent: ni,
                heading,
                word,
            },
            space,
        ))
    }

    /// Seeds tree `side` with straight moves from its root along the root's heading, both
    /// ways, one `max_step` at a time: the way out of a parking spot, where a turn is not
    /// possible yet.
    fn seed_root(&mut self, side: usize) {
        let root = &self.trees[side].nodes[0];
        let (p, theta) = (root.p, root.heading);
        let max_step = self.world.vehicle().max_step;
        let reach = (2.0 * self.step).max(2.0 * max_step);
        let count = (reach / max_step).ceil().max(1.0) as usize;
        for sign in [1.0, -1.0] {
            let (sn, cs) = theta.to_radians().sin_cos();
            let dir = nalgebra::Vector2::new(cs, sn) * sign;
            let mut from = 0usize;
            for i in 1..=count {
                let target = p + dir * (reach * i as f64 / count as f64);
                match self.extend_from(side, from, &target) {
                    Some(n) => from = n,
                    None => break,
                }
            }
        }
    }

    /// Tries to link node `i` of tree `side` straight to a node of the other tree (the
    /// nearest for each joined class, nearest first), in a class not found yet; true when a
    /// link made a new path.
    fn connect(&mut self, side: usize, i: usize) -> bool {
        let other = 1 - side;
        let mut near = std::mem::take(&mut self.near);
        let radius = self.params.connect_radius.unwrap_or(2.0 * self.step);
        let ap = self.trees[side].nodes[i].p;
        let mut scratch = std::mem::take(&mut self.scratch);
        let mut keys = std::mem::take(&mut self.keys);
        self.trees[other].nearest_per_join(
            &ap,
            radius,
            self.space,
            &mut scratch,
            &mut keys,
            &mut near,
        );
        self.scratch = scratch;
        self.keys = keys;
        let mut checks = 0usize;
        let mut linked = false;
        let mut joined: Vec<Crossing> = Vec::new();
        for &(_, j) in near.iter().take(self.params.connect_neighbours) {
            if checks >= self.params.connect_checks {
                break;
            }
            let a = &self.trees[side].nodes[i];
            let b = &self.trees[other].nodes[j];
            // The joined path, start to goal: start tree to its node, the link, then the
            // goal tree's path walked backwards.
            let (s_node, g_node) = if side == 0 { (a, b) } else { (b, a) };
            joined.clear();
            joined.extend_from_slice(self.trees[0].words[s_node.word].word());
            self.scratch.clear();
            self.space
                .segment_crossings(&s_node.p, &g_node.p, &mut self.scratch);
            for &c in &self.scratch {
                push_reduced(&mut joined, c);
            }
            for &c in self.trees[1].words[g_node.word].word().iter().rev() {
                push_reduced(&mut joined, c.inverse());
            }
            if winds(&joined) || self.found.iter().any(|f| f.word() == joined.as_slice()) {
                continue;
            }
            checks += 1;
            let ok = match heading_deg(&a.p, &b.p) {
                Some(dir) => {
                    let h = closest_parity(dir, a.heading);
                    self.check.edge(&a.p, &b.p, h)
                        && self.check.turn(&a.p, a.heading, h)
                        && self.check.align(&b.p, h, b.heading)
                }
                // The same point: only the turn between the two trees' headings.
                None => self.check.align(&a.p, a.heading, b.heading),
            };
            if !ok {
                continue;
            }
            let (si, gi) = if side == 0 { (i, j) } else { (j, i) };
            let mut points = self.trees[0].points_to(si);
            let mut back = self.trees[1].points_to(gi);
            back.reverse();
            points.extend(back);
            let class = HomotopyClass::from_word(&joined);
            self.accept(points, class);
            linked = true;
            break;
        }
        self.near = near;
        linked
    }

    /// A raw path of a new class: smooth it, make it a candidate if it passes.
    fn accept(&mut self, points: Vec<Point>, class: HomotopyClass) {
        self.found.push(class.clone());
        let points = dedup(points);
        // A path that crosses itself has a loop round some hole; cut it out, which gives a
        // simpler class (often one not found yet).
        let Some(points) = self.cut_loops(points) else {
            return;
        };
        let class = {
            let c = self.space.class_of_points(&points);
            if c != class {
                if self.found.contains(&c) {
                    return;
                }
                self.found.push(c.clone());
            }
            c
        };
        // The tighter the path, the less room its corners leave; where the tight one cannot
        // end facing the goal's way (no half turn fits near it), a looser one of the same
        // class may: the tree's own path often passes an aisle's centre line, where one fits.
        let pulled = self.pull(points.clone());
        let smoothed = self.shortcut(pulled.clone());
        let Some(path) = [smoothed, pulled, points]
            .iter()
            .filter(|p| first_crossing(p).is_none())
            .find_map(|p| self.build_path(p))
        else {
            return;
        };
        let final_class = self.space.class_of(&path);
        if final_class != class {
            // Cannot happen (every edit keeps the class); never report a duplicate.
            if self.found.contains(&final_class) {
                return;
            }
            self.found.push(final_class.clone());
        }
        let length = path_length(&path);
        self.last_progress = self.iteration;
        self.candidates.push(Candidate {
            index: 0,
            path,
            class: final_class,
            length,
        });
    }

    /// Cuts every loop out of a polyline: where two segments cross, the path jumps from the
    /// first to the second at the crossing (turning there, which must be safe). `None` when
    /// a loop cannot be cut.
    fn cut_loops(&self, mut pts: Vec<Point>) -> Option<Vec<Point>> {
        for _ in 0..pts.len() {
            let Some((i, j, x)) = first_crossing(&pts) else {
                return Some(pts);
            };
            let din = heading_deg(&pts[i], &pts[i + 1])?;
            let dout = heading_deg(&pts[j], &pts[j + 1])?;
            if !self.check.align(&x, din, dout) {
                return None;
            }
            let mut next = Vec::with_capacity(pts.len());
            next.extend_from_slice(&pts[..=i]);
            next.push(x);
            next.extend_from_slice(&pts[j + 1..]);
            pts = dedup(next);
        }
        None
    }

    /// The heading the vehicle has arriving at vertex `i` (the start heading at 0).
    fn incoming(&self, pts: &[Point], i: usize) -> f64 {
        if i == 0 {
            self.start.theta
        } else {
            heading_deg(&pts[i - 1], &pts[i]).unwrap_or(self.start.theta)
        }
    }

    /// The heading the vehicle leaves vertex `i` with (the goal heading at the last).
    fn outgoing(&self, pts: &[Point], i: usize) -> f64 {
        if i + 1 >= pts.len() {
            self.goal.theta
        } else {
            heading_deg(&pts[i], &pts[i + 1]).unwrap_or(self.goal.theta)
        }
    }

    /// The class word of the polyline `pts` (not reduced against anything else).
    fn word_of(&mut self, pts: &[Point]) -> HomotopyClass {
        let mut c = HomotopyClass::empty();
        for w in pts.windows(2) {
            self.scratch.clear();
            self.space
                .segment_crossings(&w[0], &w[1], &mut self.scratch);
            c.extend(&self.scratch);
        }
        c
    }

    /// Can the stretch `pts[i..=j]` be replaced by the straight segment `pts[i]`–`pts[j]`
    /// (same class, edge and both turns safe)? `incoming`/`outgoing` are the headings
    /// before `pts[i]` and after `pts[j]`.
    fn shortcut_ok(
        &mut self,
        pts: &[Point],
        i: usize,
        j: usize,
        incoming: f64,
        outgoing: f64,
    ) -> bool {
        let (a, b) = (pts[i], pts[j]);
        let Some(dir) = heading_deg(&a, &b) else {
            return false;
        };
        let old = self.word_of(&pts[i..=j]);
        let new = self.space.segment_class(&a, &b);
        if old != new {
            return false;
        }
        self.check.edge(&a, &b, dir)
            && self.check.align(&a, incoming, dir)
            && self.check.align(&b, dir, outgoing)
    }

    /// Greedy string pulling: the path is cut into pieces no longer than `max_step`; from
    /// each chosen point the next is the farthest one that a straight, safe,
    /// class-preserving shortcut reaches (exponential then binary search, so a few checks
    /// per jump), backtracking to a shorter jump when no way on is safe (the original
    /// path is always a way on, so this ends).
    fn pull(&mut self, pts: Vec<Point>) -> Vec<Point> {
        let piece = self.world.vehicle().max_step.max(1.0);
        let mut dense: Vec<Point> = Vec::with_capacity(pts.len() * 4);
        // Where each original vertex lands in `dense`.
        let mut is_vertex: Vec<bool> = Vec::with_capacity(pts.len() * 4);
        for (k, w) in pts.windows(2).enumerate() {
            if k == 0 {
                dense.push(w[0]);
                is_vertex.push(true);
            }
            let n = steps_needed((w[1] - w[0]).norm(), piece);
            for s in 1..=n {
                dense.push(if s == n {
                    w[1]
                } else {
                    lerp(&w[0], &w[1], s as f64 / n as f64)
                });
                is_vertex.push(s == n);
            }
        }
        let n = dense.len();
        if n < 3 {
            return pts;
        }
        // Crossings of each dense segment, for the class test of a shortcut.
        let mut seg_words: Vec<Vec<Crossing>> = Vec::with_capacity(n - 1);
        for w in dense.windows(2) {
            let mut v = Vec::new();
            self.space.segment_crossings(&w[0], &w[1], &mut v);
            seg_words.push(v);
        }
        let mut chosen: Vec<usize> = vec![0];
        let mut limit: Vec<usize> = vec![n - 1];
        let mut budget = 8 * n + 64;
        while let Some(&i) = chosen.last() {
            if i == n - 1 {
                break;
            }
            if budget == 0 {
                return pts;
            }
            let inc = match chosen.len() {
                1 => self.start.theta,
                l => heading_deg(&dense[chosen[l - 2]], &dense[i]).unwrap_or(self.start.theta),
            };
            let hi = limit.last().copied().unwrap_or(n - 1);
            let mut ok = |j: usize, me: &mut Self| -> bool {
                budget = budget.saturating_sub(1);
                me.pull_ok(&dense, &seg_words, &is_vertex, i, j, inc)
            };
            // Exponential probe, then binary search between the last success and the first
            // failure after it.
            let mut best: Option<usize> = None;
            let mut fail: Option<usize> = None;
            let mut step = 1usize;
            while i + step <= hi {
                let j = i + step;
                if ok(j, self) {
                    best = Some(j);
                } else if best.is_some() {
                    fail = Some(j);
                    break;
                }
                step *= 2;
            }
            if best.is_some() && fail.is_none() && best != Some(hi) && ok(hi, self) {
                best = Some(hi);
            }
            if let (Some(mut lo), Some(mut f)) = (best, fail) {
                while f - lo > 1 {
                    let mid = lo + (f - lo) / 2;
                    if ok(mid, self) {
                        lo = mid;
                    } else {
                        f = mid;
                    }
                }
                best = Some(lo);
            }
            match best {
                Some(j) => {
                    chosen.push(j);
                    limit.push(n - 1);
                }
                None => {
                    chosen.pop();
                    limit.pop();
                    match limit.last_mut() {
                        Some(l) => *l = i - 1,
                        None => return pts,
                    }
                }
            }
        }
        chosen.into_iter().map(|i| dense[i]).collect()
    }

    /// Can the pulled path jump from `dense[i]` (arrived at facing `inc`) straight to
    /// `dense[j]`?
    fn pull_ok(
        &mut self,
        dense: &[Point],
        seg_words: &[Vec<Crossing>],
        is_vertex: &[bool],
        i: usize,
        j: usize,
        inc: f64,
    ) -> bool {
        let (a, b) = (dense[i], dense[j]);
        let Some(dir) = heading_deg(&a, &b) else {
            return false;
        };
        // Along the original path (no vertex in between) the edge and class are known.
        let original = (i + 1..j).all(|k| !is_vertex[k]);
        if !original {
            let mut old: Vec<Crossing> = Vec::new();
            for w in &seg_words[i..j] {
                for &c in w {
                    push_reduced(&mut old, c);
                }
            }
            self.scratch.clear();
            self.space.segment_crossings(&a, &b, &mut self.scratch);
            let mut new: Vec<Crossing> = Vec::new();
            for &c in &self.scratch {
                push_reduced(&mut new, c);
            }
            if old != new || !self.check.edge(&a, &b, dir) {
                return false;
            }
        }
        if !self.check.align(&a, inc, dir) {
            return false;
        }
        j + 1 < dense.len() || self.check.align(&b, dir, self.goal.theta)
    }

    /// Class-preserving, collision-free random shortcuts of a pulled path, then a vertex
    /// pass.
    fn shortcut(&mut self, mut pts: Vec<Point>) -> Vec<Point> {
        // Random shortcuts between points on segments.
        for _ in 0..self.params.smoothing_attempts {
            if pts.len() < 3 {
                break;
            }
            let total = polyline_length(&pts);
            if total <= 0.0 {
                break;
            }
            let mut s1 = self.rng.range(0.0, total);
            let mut s2 = self.rng.range(0.0, total);
            if s1 > s2 {
                std::mem::swap(&mut s1, &mut s2);
            }
            let (Some((i1, t1)), Some((i2, t2))) = (locate(&pts, s1), locate(&pts, s2)) else {
                continue;
            };
            if i1 >= i2 {
                continue; // both on one segment: nothing to cut
            }
            let q1 = lerp(&pts[i1], &pts[i1 + 1], t1);
            let q2 = lerp(&pts[i2], &pts[i2 + 1], t2);
            // The stretch q1, pts[i1+1..=i2], q2, as a local polyline.
            let mut local = Vec::with_capacity(i2 - i1 + 2);
            local.push(q1);
            local.extend_from_slice(&pts[i1 + 1..=i2]);
            local.push(q2);
            let inc = heading_deg(&pts[i1], &pts[i1 + 1]).unwrap_or(self.start.theta);
            let out = heading_deg(&pts[i2], &pts[i2 + 1]).unwrap_or(self.goal.theta);
            let last = local.len() - 1;
            if self.shortcut_ok(&local, 0, last, inc, out) {
                let mut next = Vec::with_capacity(pts.len());
                next.extend_from_slice(&pts[..=i1]);
                next.push(q1);
                next.push(q2);
                next.extend_from_slice(&pts[i2 + 1..]);
                pts = dedup(next);
            }
        }
        // A last vertex pass cleans up the points random shortcuts left in a line.
        let mut i = 1;
        while i + 1 < pts.len() {
            let inc = self.incoming(&pts, i - 1);
            let out = self.outgoing(&pts, i + 1);
            if self.shortcut_ok(&pts, i - 1, i + 1, inc, out) {
                pts.remove(i);
            } else {
                i += 1;
            }
        }
        pts
    }

    /// Headings, resampling and the exact check (see the module docs).
    fn build_path(&self, pts: &[Point]) -> Option<Path> {
        let m = pts.len().checked_sub(1)?;
        if m == 0 {
            return None;
        }
        let dirs: Vec<f64> = (0..m)
            .map(|i| heading_deg(&pts[i], &pts[i + 1]))
            .collect::<Option<Vec<f64>>>()?;
        // Greedy headings: each segment faces whichever way is closer to the last heading.
        let mut segs: Vec<(Point, Point, f64)> = Vec::with_capacity(m + 1);
        let mut prev = self.start.theta;
        for (i, d) in dirs.iter().enumerate() {
            let x = closest_parity(*d, prev);
            segs.push((pts[i], pts[i + 1], x));
            prev = x;
        }
        let goal_turn = angle_diff_deg(self.goal.theta, prev).abs();
        if goal_turn > 90.0 + 1e-9 && !self.flip_once(&mut segs, goal_turn) {
            return None;
        }
        let max_step = self.world.vehicle().max_step;
        let mut path: Path = vec![self.start];
        let count = segs.len();
        for (i, &(a, b, h)) in segs.iter().enumerate() {
            let n = steps_needed((b - a).norm(), max_step);
            for s in 1..=n {
                let last_of_path = i + 1 == count && s == n;
                let to = if last_of_path {
                    self.goal
                } else if s == n {
                    pose(&b, h)
                } else {
                    pose(&lerp(&a, &b, s as f64 / n as f64), h)
                };
                let from = *path.last()?;
                let turns_at_start = angle_diff_deg(h, from.theta).abs() > 1e-9;
                if (s == 1 && turns_at_start) || last_of_path {
                    self.emit_step(&mut path, from, to, h);
                } else {
                    path.push(to);
                }
            }
        }
        // Safe by construction; the exact check is the guarantee.
        self.world.check_path(&path).is_ok().then_some(path)
    }

    /// The greedy headings leave the vehicle more than 90° off the goal heading: flip the
    /// heading of travel once, where that turns the least and is safe. The options: at a
    /// corner, the long way round (`180° - t` instead of `t`); at the goal, the long turn;
    /// or a half turn in place at a roomy point along a segment. False when none is safe.
    fn flip_once(&self, segs: &mut Vec<(Point, Point, f64)>, goal_turn: f64) -> bool {
        #[derive(Clone, Copy)]
        enum Flip {
            Corner(usize),
            Goal,
            Along(usize, Point),
        }
        let mut options: Vec<(f64, Flip)> = Vec::with_capacity(segs.len() + 8);
        options.push((goal_turn, Flip::Goal));
        for c in 0..segs.len() {
            let before = if c == 0 {
                self.start.theta
            } else {
                segs[c - 1].2
            };
            let t = angle_diff_deg(segs[c].2, before).abs();
            options.push((180.0 - t, Flip::Corner(c)));
        }
        // Roomy points: where the grid shows space for a half turn.
        let v = self.world.vehicle();
        let room = v.footprint.circumradius() + v.safety_margin;
        let mut roomy: Vec<(f64, usize, Point)> = Vec::new();
        let spacing = (0.25 * v.footprint.width).max(1.0);
        for (i, &(a, b, _)) in segs.iter().enumerate() {
            let len = (b - a).norm();
            let n = (len / spacing).floor() as usize;
            for k in 1..n {
                let p = lerp(&a, &b, k as f64 / n as f64);
                if let Some(d) = self.world.static_distance_hint(&p) {
                    if d >= room {
                        roomy.push((d, i, p));
                    }
                }
            }
        }
        roomy.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
        for &(_, i, p) in roomy.iter().take(4) {
            options.push((180.0, Flip::Along(i, p)));
        }
        options.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut pending: Vec<(f64, Flip)> = options;
        // Mid-segment points last resort: any point along the way, nearest the middle of
        // its segment, when the grid found no roomy one.
        if roomy.is_empty() {
            for (i, &(a, b, _)) in segs.iter().enumerate() {
                pending.push((181.0, Flip::Along(i, lerp(&a, &b, 0.5))));
            }
        }
        for (_, opt) in pending {
            match opt {
                Flip::Goal => {
                    let last = segs[segs.len() - 1];
                    if self.check.turn(&last.1, last.2, self.goal.theta) {
                        return true;
                    }
                }
                Flip::Corner(c) => {
                    let before = if c == 0 {
                        self.start.theta
                    } else {
                        segs[c - 1].2
                    };
                    let flipped = normalize_deg(segs[c].2 + 180.0);
                    if self.check.turn(&segs[c].0, before, flipped) {
                        for x in &mut segs[c..] {
                            x.2 = normalize_deg(x.2 + 180.0);
                        }
                        return true;
                    }
                }
                Flip::Along(i, p) => {
                    let h = segs[i].2;
                    let flipped = normalize_deg(h + 180.0);
                    if self.check.turn(&p, h, flipped) {
                        let (a, b, _) = segs[i];
                        segs[i] = (a, p, h);
                        segs.insert(i + 1, (p, b, flipped));
                        for x in &mut segs[i + 2..] {
                            x.2 = normalize_deg(x.2 + 180.0);
                        }
                        return true;
                    }
                }
            }
        }
        false
    }

    /// One step from `from` to `to` travelling with heading `travel`: moving and turning
    /// together when that is safe; otherwise turning in place to `travel` first, then
    /// driving (and, at the goal, turning in place to the goal heading last if turning
    /// while driving is not safe either).
    fn emit_step(&self, path: &mut Path, from: Pose, to: Pose, travel: f64) {
        if self.world.step_is_safe(&from, &to) {
            path.push(to);
            return;
        }
        let mut cur = from;
        if angle_diff_deg(travel, from.theta).abs() > 1e-9 {
            cur = Pose::new(from.x, from.y, travel);
            path.push(cur);
        }
        if angle_diff_deg(to.theta, travel).abs() > 1e-9 && !self.world.step_is_safe(&cur, &to) {
            path.push(Pose::new(to.x, to.y, travel));
        }
        path.push(to);
    }
}

/// The first pair of non-adjacent segments `i < j` of a polyline that cross, and where.
fn first_crossing(pts: &[Point]) -> Option<(usize, usize, Point)> {
    let n = pts.len();
    for j in 2..n.saturating_sub(1) {
        for i in 0..j - 1 {
            if let Some(x) = segment_intersection(&pts[i], &pts[i + 1], &pts[j], &pts[j + 1]) {
                return Some((i, j, x));
            }
        }
    }
    None
}

/// Where segments `p0`–`p1` and `q0`–`q1` meet, if they do (one point of it when they
/// overlap along a line).
fn segment_intersection(p0: &Point, p1: &Point, q0: &Point, q1: &Point) -> Option<Point> {
    if !segments_intersect(p0, p1, q0, q1) {
        return None;
    }
    let r = p1 - p0;
    let s = q1 - q0;
    let denom = r.x * s.y - r.y * s.x;
    if denom.abs() < 1e-12 {
        // Collinear overlap: a shared endpoint will do.
        for c in [q0, q1] {
            if crate::collision::point_segment_distance(c, p0, p1) < 1e-9 {
                return Some(*c);
            }
        }
        return Some(*p1);
    }
    let w = q0 - p0;
    let t = ((w.x * s.y - w.y * s.x) / denom).clamp(0.0, 1.0);
    Some(p0 + r * t)
}

fn lerp(a: &Point, b: &Point, t: f64) -> Point {
    a + (b - a) * t
}

fn polyline_length(pts: &[Point]) -> f64 {
    pts.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// The segment index and fraction at arc length `s` along the polyline.
fn locate(pts: &[Point], mut s: f64) -> Option<(usize, f64)> {
    for i in 0..pts.len().saturating_sub(1) {
        let l = (pts[i + 1] - pts[i]).norm();
        if s <= l && l > 0.0 {
            return Some((i, (s / l).clamp(0.0, 1.0)));
        }
        s -= l;
    }
    None
}

/// Drops consecutive points closer than a thousandth of a unit (keeping the first and the
/// last point as they are).
fn dedup(pts: Vec<Point>) -> Vec<Point> {
    let mut out: Vec<Point> = Vec::with_capacity(pts.len());
    let n = pts.len();
    for (i, p) in pts.into_iter().enumerate() {
        match out.last() {
            Some(l) if (p - l).norm() < 1e-3 => {
                if i + 1 == n {
                    // Keep the exact goal position.
                    if let Some(l) = out.last_mut() {
                        *l = p;
                    }
                }
            }
            _ => out.push(p),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::VehicleParams;
    use crate::map::{Map, Obstacle, ObstacleKind};

    fn rect(x: f64, y: f64, w: f64, h: f64) -> Vec<Point> {
        vec![
            Point::new(x, y),
            Point::new(x + w, y),
            Point::new(x + w, y + h),
            Point::new(x, y + h),
        ]
    }

    fn world(obstacles: Vec<Vec<Point>>) -> World {
        let map = Map {
            name: "test".into(),
            width: 3000.0,
            height: 2000.0,
            units_per_meter: 100.0,
            obstacles: obstacles
                .into_iter()
                .enumerate()
                .map(|(i, p)| Obstacle {
                    name: format!("o{i}"),
                    kind: ObstacleKind::Curb,
                    polygon: p,
                })
                .collect(),
            places: vec![],
        };
        World::new(&map, VehicleParams::default())
    }

    #[test]
    fn parity_prefers_the_smaller_turn() {
        assert_eq!(closest_parity(90.0, 0.0), 90.0);
        assert_eq!(closest_parity(170.0, 0.0), -10.0);
        assert_eq!(closest_parity(-90.0, 80.0), 90.0);
    }

    #[test]
    fn open_map_is_one_straight_candidate_when_k_is_one() {
        let w = world(vec![]);
        let start = Pose::new(500.0, 1000.0, 0.0);
        let goal = Pose::new(2500.0, 1000.0, 0.0);
        let params = PlanParams {
            k: 1,
            ..PlanParams::default()
        };
        let c = plan_candidates(&w, start, goal, &[], &params).expect("plan");
        assert_eq!(c.len(), 1);
        assert!((c[0].length - 2000.0).abs() < 1e-6);
        assert_eq!(c[0].path.len(), 15);
        assert_eq!(c[0].path[0], start);
        assert_eq!(*c[0].path.last().expect("last"), goal);
    }

    #[test]
    fn island_gives_two_classes() {
        let w = world(vec![rect(1200.0, 700.0, 600.0, 600.0)]);
        let start = Pose::new(500.0, 1000.0, 0.0);
        let goal = Pose::new(2500.0, 1000.0, 180.0);
        let c = plan_candidates(&w, start, goal, &[], &PlanParams::default()).expect("plan");
        assert!(c.len() >= 2, "{c:?}");
        assert_ne!(c[0].class, c[1].class);
        for cand in &c {
            assert!(w.check_path(&cand.path).is_ok());
        }
        // The two shortest go round the island, one each side.
        let ys: Vec<bool> = c[..2]
            .iter()
            .map(|cand| cand.path.iter().any(|p| p.y < 700.0))
            .collect();
        assert_ne!(ys[0], ys[1]);
    }

    #[test]
    fn errors_are_typed() {
        let w = world(vec![rect(1200.0, 700.0, 600.0, 600.0)]);
        let ok = Pose::new(500.0, 1000.0, 0.0);
        let inside = Pose::new(1500.0, 1000.0, 0.0);
        let p = PlanParams::default();
        assert!(matches!(
            plan_candidates(&w, inside, ok, &[], &p),
            Err(PlanError::StartInCollision { .. })
        ));
        assert!(matches!(
            plan_candidates(&w, ok, inside, &[], &p),
            Err(PlanError::GoalInCollision { .. })
        ));
        assert!(matches!(
            plan_candidates(&w, Pose::new(f64::NAN, 0.0, 0.0), ok, &[], &p),
            Err(PlanError::InvalidPose { which: "start", .. })
        ));
        let k0 = PlanParams { k: 0, ..p.clone() };
        assert!(matches!(
            plan_candidates(&w, ok, ok, &[], &k0),
            Err(PlanError::InvalidParams { .. })
        ));
        // A goal walled off: no path.
        let walled = world(vec![rect(2000.0, 0.0, 100.0, 2000.0)]);
        let tiny = PlanParams {
            max_iterations: 50,
            ..p
        };
        let e = plan_candidates(&walled, ok, Pose::new(2500.0, 1000.0, 0.0), &[], &tiny);
        assert_eq!(e, Err(PlanError::NoPath { iterations: 50 }));
        let msg = plan_candidates(&w, inside, ok, &[], &PlanParams::default())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(msg.contains("obstacle o0"), "{msg}");
    }

    #[test]
    fn same_place_turns_in_place() {
        let w = world(vec![]);
        let a = Pose::new(1500.0, 1000.0, 0.0);
        let b = Pose::new(1500.0, 1000.0, 90.0);
        let c = plan_candidates(&w, a, b, &[], &PlanParams::default()).expect("plan");
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].path, vec![a, b]);
        let c = plan_candidates(&w, a, a, &[], &PlanParams::default()).expect("plan");
        assert_eq!(c[0].path, vec![a]);
    }

    #[test]
    fn drives_backwards_rather_than_turning_round() {
        // Start facing away from the goal: it reverses instead of turning 180°.
        let w = world(vec![]);
        let start = Pose::new(500.0, 1000.0, 180.0);
        let goal = Pose::new(1500.0, 1000.0, 180.0);
        let c = plan_candidates(
            &w,
            start,
            goal,
            &[],
            &PlanParams {
                k: 1,
                ..PlanParams::default()
            },
        )
        .expect("plan");
        assert!(
            c[0].path.iter().all(|p| (p.theta - 180.0).abs() < 1e-9),
            "{:?}",
            c[0].path
        );
    }
}
