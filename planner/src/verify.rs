//! The verifier (design §6): runs a parsed CaPE program line by line and drops every line
//! that would make the path unsafe.
//!
//! Each line is applied on top of the lines accepted so far ([`EditSet::with`]) and the
//! resulting timeline is checked:
//!
//! - **Obstacles and the map boundary are hard constraints.** Every step of the timeline,
//!   the footprint swept along it by the motion model, must keep the safety margin
//!   ([`World::step_is_safe`]). A line that breaks this is rejected, naming the obstacle,
//!   the step and the distance. Steps are cached by their two poses, so only the steps a line
//!   actually changes are measured.
//! - **Peers.** Each peer's predicted timeline is compared with ours step by step with
//!   [`step_separation`] (a peer stays at its last pose after its timeline ends, and so do
//!   we). A *conflict step* is one where the gap is below the vehicle's `separation`. Per
//!   peer, a line is rejected when it creates a conflict where the path before it had none,
//!   makes an existing conflict worse (a smaller smallest gap), or makes it last more steps.
//!   Conflicts are compared per peer rather than step for step, so a `wait` that shifts an
//!   existing conflict in time while making it shorter and wider is accepted.
//!
//! Every accepted prefix therefore keeps every obstacle step the selected candidate kept, and
//! never brings any peer closer or for longer than the candidate did: the final timeline is
//! safe by construction whenever the selected candidate was. Conflicts the selected candidate
//! already had, and that the accepted lines did not remove, are reported as unresolved.
//!
//! Distances are map units; steps are timeline indices (step `k` moves from entry `k - 1` to
//! entry `k`).

use crate::collision::{
    centre_min_distance, step_clear, step_separation, Nearest, World, SEPARATION_TOLERANCE,
};
use crate::dsl::{resolve_selection, EditSet, Judged, ParsedProgram};
/// The per-line report types, defined with the DSL and shared with [`crate::dsl::apply`].
pub use crate::dsl::{LineReport, LineStatus};
use crate::geom::{Footprint, Path, Pose};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::collections::{HashMap, HashSet};
use std::fmt;
use std::hash::{BuildHasherDefault, Hash, Hasher};

/// A peer's predicted motion, as the verifier compares it with ours.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeerPath {
    /// The peer's agent id.
    pub id: String,
    /// Its footprint.
    pub footprint: Footprint,
    /// Entry `k` is its predicted pose after `k` steps; after the last entry it stays there.
    pub timeline: Vec<Pose>,
}

/// Switches for [`verify`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct VerifyOptions {
    /// The ablation: apply every parsable line without any safety check.
    pub no_verify: bool,
}

/// A stretch of consecutive steps where our timeline comes closer to a peer than the
/// separation threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Conflict {
    /// The peer's id.
    pub peer: String,
    /// The step of the smallest gap.
    pub step: usize,
    /// The smallest gap, map units, rounded to 0.1 (0 when the footprints overlap).
    pub distance: f64,
    /// The first step of the stretch.
    pub from_step: usize,
    /// The last step of the stretch.
    pub to_step: usize,
}

/// A stretch of consecutive steps of the final timeline that break the safety margin to an
/// obstacle or the map boundary (only possible when the selected candidate already did, or
/// with `no_verify`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleViolation {
    /// The step of the smallest clearance.
    pub step: usize,
    /// What it is too close to: `obstacle fence_north` or `map boundary`.
    pub what: String,
    /// The smallest clearance, map units, rounded to 0.1.
    pub distance: f64,
    /// The first step of the stretch.
    pub from_step: usize,
    /// The last step of the stretch.
    pub to_step: usize,
}

/// The verifier's result: the report and the final path. Serialises to the
/// `cape-plan edit --json` object of design §12 (`lines`, `selected`, `timeline`,
/// `unresolved_conflicts`), with `obstacle_violations`, `verified` and `notes` besides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verified {
    /// One report per source line that is not blank, a comment or a fence, in source order;
    /// parse rejections included.
    pub lines: Vec<LineReport>,
    /// The candidate the timeline was built from.
    pub selected: usize,
    /// Entry `k` is the pose after `k` execution steps (waits repeat a pose).
    pub timeline: Vec<Pose>,
    /// Conflicts with peers that the final timeline still has.
    pub unresolved_conflicts: Vec<Conflict>,
    /// Obstacle and boundary violations of the final timeline.
    pub obstacle_violations: Vec<ObstacleViolation>,
    /// False when the lines were applied unchecked (`no_verify`).
    pub verified: bool,
    /// Remarks: the default selection, an unsafe candidate, pre-existing conflicts, peers
    /// without a prediction.
    pub notes: Vec<String>,
}

impl Verified {
    /// How many lines were accepted.
    pub fn accepted(&self) -> usize {
        self.lines
            .iter()
            .filter(|l| l.status == LineStatus::Accepted)
            .count()
    }
}

impl fmt::Display for Verified {
    /// A readable report: one line per program line, then conflicts, violations and notes.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "candidate {} selected; {} of {} lines accepted; {} steps ({})",
            self.selected,
            self.accepted(),
            self.lines.len(),
            self.timeline.len().saturating_sub(1),
            if self.verified {
                "verified"
            } else {
                "NOT verified: no_verify"
            }
        )?;
        for l in &self.lines {
            match (&l.status, &l.reason) {
                (LineStatus::Accepted, _) => writeln!(f, "  {:>3} ok        {}", l.line, l.text)?,
                (LineStatus::Rejected, reason) => {
                    writeln!(f, "  {:>3} REJECTED  {}", l.line, l.text)?;
                    if let Some(r) = reason {
                        writeln!(f, "                {r}")?;
                    }
                }
            }
        }
        if !self.unresolved_conflicts.is_empty() {
            writeln!(f, "unresolved conflicts:")?;
            for c in &self.unresolved_conflicts {
                writeln!(
                    f,
                    "  {}: gap {} at step {} (steps {}-{})",
                    c.peer,
                    gap_text(c.distance),
                    c.step,
                    c.from_step,
                    c.to_step
                )?;
            }
        }
        if !self.obstacle_violations.is_empty() {
            writeln!(f, "obstacle violations:")?;
            for v in &self.obstacle_violations {
                writeln!(
                    f,
                    "  {}: clearance {} at step {} (steps {}-{})",
                    v.what, v.distance, v.step, v.from_step, v.to_step
                )?;
            }
        }
        for n in &self.notes {
            writeln!(f, "note: {n}")?;
        }
        if let (Some(a), Some(b)) = (self.timeline.first(), self.timeline.last()) {
            writeln!(
                f,
                "path: ({:.0}, {:.0}, {:.0}°) → ({:.0}, {:.0}, {:.0}°)",
                a.x, a.y, a.theta, b.x, b.y, b.theta
            )?;
        }
        Ok(())
    }
}

/// Verifies `program` for `agent_id` against the static world and the peers' predicted
/// paths, and returns the report and the final timeline (see the module docs for the rules).
/// The vehicle's footprint, `max_step`, `safety_margin` and `separation` come from
/// `world.vehicle()`. Never panics, whatever the program says.
pub fn verify(
    world: &World,
    candidates: &[Path],
    program: &ParsedProgram,
    agent_id: &str,
    peers: &[PeerPath],
    opts: VerifyOptions,
) -> Verified {
    let vehicle = *world.vehicle();
    let limits = program.limits;
    let lines = &program.program.lines;
    let selection = resolve_selection(candidates.len(), &program.program, agent_id);
    let mut notes: Vec<String> = selection.note.iter().cloned().collect();
    if opts.no_verify {
        notes.push("no_verify: every parsable line applied without safety checks".to_string());
    }
    if candidates.is_empty() {
        notes.push("no candidate paths: nothing to edit".to_string());
    }
    let base: &[Pose] = candidates
        .get(selection.index)
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    if base.iter().any(|p| !p.is_finite()) {
        notes.push(format!(
            "candidate {} has non-finite poses",
            selection.index
        ));
    }
    let mut edits = EditSet::new(base, vehicle.max_step, &limits);
    let mut timeline = edits.timeline();
    let mut checker = Checker::new(world, peers, &timeline);
    notes.extend(checker.base_notes(selection.index, &timeline));

    let mut reports: Vec<LineReport> = Vec::with_capacity(lines.len() + program.rejections.len());
    for (i, line) in lines.iter().enumerate() {
        let judged = selection.judge(i, line, agent_id, candidates.len());
        let report = match judged {
            Err(e) => LineReport::rejected(line, e),
            Ok(Judged::Selects) => LineReport::accepted(line),
            Ok(Judged::Edit(op)) => match edits.with(op) {
                Err(e) => LineReport::rejected(line, e),
                Ok(trial) => {
                    let tl = trial.timeline();
                    let verdict = if opts.no_verify {
                        Ok(None)
                    } else {
                        checker.check(&tl).map(Some)
                    };
                    match verdict {
                        Ok(stats) => {
                            if let Some(stats) = stats {
                                checker.stats = stats;
                            }
                            edits = trial;
                            timeline = tl;
                            LineReport::accepted(line)
                        }
                        Err(reason) => LineReport::rejected(line, reason),
                    }
                }
            },
        };
        reports.push(report);
    }
    for r in &program.rejections {
        reports.push(LineReport {
            line: r.line,
            text: r.text.clone(),
            status: LineStatus::Rejected,
            reason: Some(r.reason.to_string()),
        });
    }
    reports.sort_by_key(|r| r.line);

    let unresolved_conflicts = checker.conflicts(&timeline);
    let obstacle_violations = checker.violations(&timeline);
    Verified {
        lines: reports,
        selected: selection.index,
        timeline,
        unresolved_conflicts,
        obstacle_violations,
        verified: !opts.no_verify,
        notes,
    }
}

/// A gap for a message: rounded to 0.1, or "0 (overlap)".
fn gap_text(d: f64) -> String {
    if d <= 0.0 {
        "0 (overlap)".to_string()
    } else {
        round1(d).to_string()
    }
}

/// Rounds a reported distance to 0.1 map units.
fn round1(d: f64) -> f64 {
    (d * 10.0).round() / 10.0
}

/// One step of a timeline, by its two poses' bits: the cache key for obstacle checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Seg([u64; 6]);

impl Seg {
    fn new(a: &Pose, b: &Pose) -> Seg {
        Seg([
            a.x.to_bits(),
            a.y.to_bits(),
            a.theta.to_bits(),
            b.x.to_bits(),
            b.y.to_bits(),
            b.theta.to_bits(),
        ])
    }
}

impl Hash for Seg {
    fn hash<H: Hasher>(&self, state: &mut H) {
        for w in self.0 {
            state.write_u64(w);
        }
    }
}

/// A small fast hasher for [`Seg`] keys (multiply-rotate, as in rustc's FxHash). The keys
/// come from our own arithmetic, not from a party that could choose collisions.
#[derive(Default)]
struct Fx(u64);

impl Hasher for Fx {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut b = [0u8; 8];
            b[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(b));
        }
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
}

type FxBuild = BuildHasherDefault<Fx>;

/// A peer's conflict with one timeline: how many conflict steps, and the closest.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PeerStats {
    count: usize,
    min: f64,
    min_step: usize,
}

impl PeerStats {
    const NONE: PeerStats = PeerStats {
        count: 0,
        min: f64::INFINITY,
        min_step: 0,
    };
}

/// The verifier's state: the world, the peers, the obstacle-step cache, and the peer conflict
/// stats of the accepted timeline.
struct Checker<'w> {
    world: &'w World,
    peers: &'w [PeerPath],
    footprint: Footprint,
    separation: f64,
    margin: f64,
    /// Steps already measured: safe or not.
    safe: HashMap<Seg, bool, FxBuild>,
    /// Bounding boxes `[min x, min y, max x, max y]` of the obstacles, for [`Checker::clearly_safe`].
    boxes: Vec<[f64; 4]>,
    /// Unsafe steps of the selected candidate, which lines may keep but not add to.
    tolerated: HashSet<Seg, FxBuild>,
    /// Per peer, the conflict of the accepted timeline.
    stats: Vec<PeerStats>,
    /// Peer steps that needed more than the centre-distance test: our step, the peer and the
    /// step index → the gap when it is a conflict. Lines that leave a stretch of the timeline
    /// as it was find its steps here.
    near: RefCell<HashMap<NearKey, Option<f64>, FxBuild>>,
}

/// The cache key of one step of our timeline against one peer at one step index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct NearKey {
    seg: Seg,
    peer_step: u64,
}

impl Hash for NearKey {
    fn hash<H: Hasher>(&self, state: &mut H) {
        self.seg.hash(state);
        state.write_u64(self.peer_step);
    }
}

impl<'w> Checker<'w> {
    fn new(world: &'w World, peers: &'w [PeerPath], base: &[Pose]) -> Checker<'w> {
        let v = world.vehicle();
        let mut c = Checker {
            world,
            peers,
            footprint: v.footprint,
            separation: v.separation,
            margin: v.safety_margin,
            safe: HashMap::with_capacity_and_hasher(base.len() * 4, FxBuild::default()),
            boxes: world
                .map()
                .obstacles
                .iter()
                .map(|o| {
                    o.polygon.iter().fold(
                        [
                            f64::INFINITY,
                            f64::INFINITY,
                            f64::NEG_INFINITY,
                            f64::NEG_INFINITY,
                        ],
                        |b, p| [b[0].min(p.x), b[1].min(p.y), b[2].max(p.x), b[3].max(p.y)],
                    )
                })
                .collect(),
            tolerated: HashSet::default(),
            stats: Vec::new(),
            near: RefCell::new(HashMap::default()),
        };
        for (a, b) in steps(base) {
            let key = Seg::new(a, b);
            if !c.step_safe(key, a, b) {
                c.tolerated.insert(key);
            }
        }
        c.stats = (0..peers.len()).map(|i| c.peer_stats(base, i)).collect();
        c
    }

    /// Notes on the selected candidate as it was selected: unsafe steps, existing conflicts,
    /// peers without a prediction.
    fn base_notes(&self, index: usize, base: &[Pose]) -> Vec<String> {
        let mut notes = Vec::new();
        if let Some(v) = self.violations(base).first() {
            notes.push(format!(
                "candidate {index} is not safe as given: clearance {} to {} at step {} (safety margin {}); lines may keep but not add unsafe steps",
                v.distance, v.what, v.step, self.margin
            ));
        }
        for (p, s) in self.peers.iter().zip(&self.stats) {
            if p.timeline.is_empty() {
                notes.push(format!("peer {} has no predicted path: not checked", p.id));
            } else if s.count > 0 {
                notes.push(format!(
                    "candidate {index} already comes within {} of {} at step {} ({} steps under separation {})",
                    gap_text(s.min),
                    p.id,
                    s.min_step,
                    s.count,
                    self.separation
                ));
            }
        }
        notes
    }

    /// Whether one step keeps the safety margin, measured once per distinct step.
    fn step_safe(&mut self, key: Seg, a: &Pose, b: &Pose) -> bool {
        if let Some(&s) = self.safe.get(&key) {
            return s;
        }
        let s = self.clearly_safe(a, b) || self.world.step_is_safe(a, b);
        self.safe.insert(key, s);
        s
    }

    /// A cheap sufficient test for [`World::step_is_safe`]: a step that does not turn sweeps
    /// exactly the convex hull of its two end footprints, which lies inside the box around
    /// their corners; when that box keeps the safety margin from the map edges and from every
    /// obstacle's box, the step is safe. Never says safe when `step_is_safe` would not.
    fn clearly_safe(&self, a: &Pose, b: &Pose) -> bool {
        if a.theta != b.theta {
            return false;
        }
        let mut bx = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for p in self
            .footprint
            .corners(a)
            .iter()
            .chain(&self.footprint.corners(b))
        {
            bx = [
                bx[0].min(p.x),
                bx[1].min(p.y),
                bx[2].max(p.x),
                bx[3].max(p.y),
            ];
        }
        let m = self.margin;
        let map = self.world.map();
        let inside = bx[0] >= m && bx[1] >= m && map.width - bx[2] >= m && map.height - bx[3] >= m;
        inside
            && self.boxes.iter().all(|o| {
                let dx = (o[0] - bx[2]).max(bx[0] - o[2]).max(0.0);
                let dy = (o[1] - bx[3]).max(bx[1] - o[3]).max(0.0);
                dx.hypot(dy) >= m
            })
    }

    /// Checks a trial timeline: every step safe (or an unsafe step of the candidate), and no
    /// peer conflict new, worse or longer. Returns the trial's peer stats, or the reason.
    fn check(&mut self, tl: &[Pose]) -> Result<Vec<PeerStats>, String> {
        for (k, (a, b)) in steps(tl).enumerate() {
            let key = Seg::new(a, b);
            if !self.step_safe(key, a, b) && !self.tolerated.contains(&key) {
                let step = if tl.len() == 1 { 0 } else { k + 1 };
                return Err(self.obstacle_reason(step, a, b));
            }
        }
        let mut out = Vec::with_capacity(self.peers.len());
        for (i, (peer, cur)) in self.peers.iter().zip(&self.stats).enumerate() {
            let new = self.peer_stats(tl, i);
            let sep = self.separation;
            if new.count > 0 {
                if cur.count == 0 {
                    return Err(if new.min <= 0.0 {
                        format!(
                            "overlaps {} at execution step {}; the path before this line kept the separation ({sep})",
                            peer.id, new.min_step
                        )
                    } else {
                        format!(
                            "comes within {} of {} at execution step {} (separation {sep}); the path before this line did not",
                            round1(new.min),
                            peer.id,
                            new.min_step
                        )
                    });
                }
                if new.min < cur.min - 1e-6 {
                    return Err(format!(
                        "brings {} closer: {} at execution step {}, was {} at step {} (separation {sep})",
                        peer.id,
                        gap_text(new.min),
                        new.min_step,
                        gap_text(cur.min),
                        cur.min_step
                    ));
                }
                if new.count > cur.count {
                    return Err(format!(
                        "keeps {} within the separation ({sep}) for {} steps, was {} (closest {} at execution step {})",
                        peer.id,
                        new.count,
                        cur.count,
                        gap_text(new.min),
                        new.min_step
                    ));
                }
            }
            out.push(new);
        }
        Ok(out)
    }

    /// The rejection reason for an unsafe step.
    fn obstacle_reason(&self, step: usize, a: &Pose, b: &Pose) -> String {
        let c = self.world.step_clearance(a, b);
        let what = self.world.describe(c.nearest);
        if c.distance <= 0.0 && c.nearest == Nearest::Boundary {
            format!("takes the vehicle off the map at execution step {step} (map boundary)")
        } else if c.distance <= 0.0 {
            format!("makes the vehicle hit {what} at execution step {step}")
        } else {
            format!(
                "brings the vehicle within {} of {what} at execution step {step} (safety margin {})",
                round1(c.distance),
                self.margin
            )
        }
    }

    /// Calls `f(step, gap)` for every conflict step of `tl` with peer `pi`.
    fn for_each_conflict(&self, tl: &[Pose], pi: usize, mut f: impl FnMut(usize, f64)) {
        let Some(peer) = self.peers.get(pi) else {
            return;
        };
        let pt = &peer.timeline;
        let (Some(a_last), Some(b_last)) = (tl.len().checked_sub(1), pt.len().checked_sub(1))
        else {
            return;
        };
        let horizon = tl.len().max(pt.len()).max(2) - 1;
        // Beyond this centre distance the footprints are at least `separation` apart even
        // allowing for step_separation's tolerance, so the exact gap is not needed.
        let reach = self.footprint.circumradius()
            + peer.footprint.circumradius()
            + self.separation
            + SEPARATION_TOLERANCE;
        let threshold = self.separation + SEPARATION_TOLERANCE;
        for k in 1..=horizon {
            let a0 = &tl[(k - 1).min(a_last)];
            let a1 = &tl[k.min(a_last)];
            let b0 = &pt[(k - 1).min(b_last)];
            let b1 = &pt[k.min(b_last)];
            if centre_min_distance(a0, a1, b0, b1) >= reach {
                continue;
            }
            let key = NearKey {
                seg: Seg::new(a0, a1),
                peer_step: ((pi as u64) << 32) ^ k as u64,
            };
            let cached = self.near.borrow().get(&key).copied();
            let gap = cached.unwrap_or_else(|| {
                let gap = if step_clear(&self.footprint, a0, a1, &peer.footprint, b0, b1, threshold)
                {
                    None
                } else {
                    let d = step_separation(&self.footprint, a0, a1, &peer.footprint, b0, b1);
                    (d < self.separation).then_some(d)
                };
                self.near.borrow_mut().insert(key, gap);
                gap
            });
            if let Some(d) = gap {
                f(k, d);
            }
        }
    }

    fn peer_stats(&self, tl: &[Pose], pi: usize) -> PeerStats {
        let mut s = PeerStats::NONE;
        self.for_each_conflict(tl, pi, |k, d| {
            s.count += 1;
            if d < s.min {
                s.min = d;
                s.min_step = k;
            }
        });
        s
    }

    /// The conflict stretches of `tl` with every peer.
    fn conflicts(&self, tl: &[Pose]) -> Vec<Conflict> {
        let mut out = Vec::new();
        for (pi, peer) in self.peers.iter().enumerate() {
            let mut run: Option<Conflict> = None;
            self.for_each_conflict(tl, pi, |k, d| {
                let d = round1(d);
                match &mut run {
                    Some(c) if c.to_step + 1 == k => {
                        c.to_step = k;
                        if d < c.distance {
                            c.distance = d;
                            c.step = k;
                        }
                    }
                    _ => {
                        if let Some(c) = run.take() {
                            out.push(c);
                        }
                        run = Some(Conflict {
                            peer: peer.id.clone(),
                            step: k,
                            distance: d,
                            from_step: k,
                            to_step: k,
                        });
                    }
                }
            });
            out.extend(run);
        }
        out
    }

    /// The stretches of `tl` that break the safety margin.
    fn violations(&self, tl: &[Pose]) -> Vec<ObstacleViolation> {
        let mut out: Vec<ObstacleViolation> = Vec::new();
        for (k, (a, b)) in steps(tl).enumerate() {
            let key = Seg::new(a, b);
            let known = self.safe.get(&key).copied();
            let safe = known.unwrap_or_else(|| self.world.step_is_safe(a, b));
            if safe {
                continue;
            }
            let step = if tl.len() == 1 { 0 } else { k + 1 };
            let c = self.world.step_clearance(a, b);
            let what = self.world.describe(c.nearest);
            let d = round1(c.distance);
            match out.last_mut() {
                Some(v) if v.to_step + 1 == step && v.what == what => {
                    v.to_step = step;
                    if d < v.distance {
                        v.distance = d;
                        v.step = step;
                    }
                }
                _ => out.push(ObstacleViolation {
                    step,
                    what,
                    distance: d,
                    from_step: step,
                    to_step: step,
                }),
            }
        }
        out
    }
}

/// The steps of a timeline as pose pairs; a timeline of one pose is one step standing still.
fn steps(tl: &[Pose]) -> impl Iterator<Item = (&Pose, &Pose)> {
    let single = match tl {
        [only] => Some((only, only)),
        _ => None,
    };
    single
        .into_iter()
        .chain(tl.windows(2).map(|w| (&w[0], &w[1])))
}

/// True when the two footprints certainly stay at least `threshold` apart through the step
/// (both moving by the motion model); false when that is not proven cheaply.
///
#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsl::{parse, Limits};
    use crate::geom::{Point, VehicleParams};
    use crate::map::{Map, Obstacle, ObstacleKind};

    /// A 3000 × 1000 lot with one block in the middle of the top half.
    fn world() -> World {
        let map = Map {
            name: "test".into(),
            width: 3000.0,
            height: 1000.0,
            units_per_meter: 100.0,
            obstacles: vec![Obstacle {
                name: "block".into(),
                kind: ObstacleKind::Building,
                polygon: vec![
                    Point::new(1400.0, 0.0),
                    Point::new(1600.0, 0.0),
                    Point::new(1600.0, 300.0),
                    Point::new(1400.0, 300.0),
                ],
            }],
            places: vec![],
        };
        World::new(&map, VehicleParams::default())
    }

    /// Along y = 600 from x = 300 to 2700 in steps of 150, facing +x.
    fn lane(y: f64) -> Path {
        (0..=16)
            .map(|i| Pose::new(300.0 + 150.0 * i as f64, y, 0.0))
            .collect()
    }

    fn run(text: &str, peers: &[PeerPath]) -> Verified {
        let w = world();
        let cands = vec![lane(600.0), lane(800.0)];
        for c in &cands {
            assert!(w.check_path(c).is_ok());
        }
        let p = parse(text, Limits::default());
        verify(&w, &cands, &p, "car_1", peers, VerifyOptions::default())
    }

    fn reason(v: &Verified, line: usize) -> String {
        v.lines
            .iter()
            .find(|l| l.line == line)
            .and_then(|l| l.reason.clone())
            .unwrap_or_default()
    }

    #[test]
    fn accepts_safe_edits() {
        let v = run(
            "select_path(1, \"car_1\")\nwait(0, 2, \"car_1\")\nmodify_translation(5, 0, -50, \"car_1\")",
            &[],
        );
        assert_eq!(v.accepted(), 3, "{v}");
        assert_eq!(v.selected, 1);
        // 17 waypoints, 2 waits, and the moved waypoint's two segments split in two.
        assert_eq!(v.timeline.len(), 17 + 2 + 2);
        assert!(world().check_path(&v.timeline).is_ok());
        assert!(v.verified);
    }

    #[test]
    fn rejects_obstacle_and_boundary() {
        // Waypoint 8 is (1500, 600): 300 up puts the car into the block.
        let v = run(
            "modify_translation(8, 0, -300, \"car_1\")\nmodify_translation(3, 0, 450, \"car_1\")\ninsert_waypoint(2, 1500, 430, \"car_1\")",
            &[],
        );
        assert_eq!(v.accepted(), 0, "{v}");
        let r1 = reason(&v, 1);
        assert!(
            r1.contains("obstacle block") && r1.contains("execution step"),
            "{r1}"
        );
        let r2 = reason(&v, 2);
        assert!(
            r2.contains("off the map") || r2.contains("map boundary"),
            "{r2}"
        );
        let r3 = reason(&v, 3);
        assert!(r3.contains("obstacle block"), "{r3}");
        // Within the margin but not touching: the distance is named.
        let v = run("modify_translation(8, 0, -190, \"car_1\")", &[]);
        assert_eq!(
            reason(&v, 1),
            "brings the vehicle within 10 of obstacle block at execution step 9 (safety margin 30)"
        );
        assert_eq!(v.timeline, lane(600.0));
        assert!(v.notes.iter().any(|n| n.contains("candidate 0")));
    }

    fn peer(timeline: Vec<Pose>) -> PeerPath {
        PeerPath {
            id: "car_2".into(),
            footprint: VehicleParams::default().footprint,
            timeline,
        }
    }

    #[test]
    fn rejects_new_peer_conflict() {
        // A peer parked below lane 600, at x = 1500.
        let parked = peer(vec![Pose::new(1500.0, 880.0, 0.0)]);
        // Candidate 0 (y = 600) is 280 away centre to centre: a 80 gap, above 60.
        let v = run(
            "modify_translation(8, 0, 60, \"car_1\")\nmodify_translation(4, 0, 60, \"car_1\")",
            &[parked],
        );
        let r1 = reason(&v, 1);
        assert!(r1.contains("car_2") && r1.contains("did not"), "{r1}");
        assert_eq!(v.lines[1].status, LineStatus::Accepted, "{v}");
        assert!(v.unresolved_conflicts.is_empty());
    }

    #[test]
    fn existing_conflict_reported_and_not_worsened() {
        // A peer driving down across lane 600 at x = 1200, where we are at step 6.
        let crossing: Vec<Pose> = (0..=12)
            .map(|i| Pose::new(1200.0, -300.0 + 150.0 * i as f64, 90.0))
            .collect();
        let base = run("", &[peer(crossing.clone())]);
        assert!(!base.unresolved_conflicts.is_empty(), "{base}");
        assert!(base
            .notes
            .iter()
            .any(|n| n.contains("already comes within")));
        let before = base.unresolved_conflicts[0].clone();
        assert_eq!(before.peer, "car_2");

        // Waiting at the start long enough lets the peer pass: accepted, conflict gone.
        let v = run("wait(0, 12, \"car_1\")", &[peer(crossing.clone())]);
        assert_eq!(v.accepted(), 1, "{v}");
        assert!(v.unresolved_conflicts.is_empty(), "{v}");

        assert_eq!(before.from_step, 4);

        // A peer parked 50 below lane 600 at x = 1500: a conflict the candidate already has.
        let parked = || vec![peer(vec![Pose::new(1500.0, 850.0, 0.0)])];
        let base = run("", &parked());
        let c = &base.unresolved_conflicts[0];
        // step_separation reports up to its tolerance (0.5) below the true gap.
        assert_eq!((c.distance, c.step), (49.5, 5), "{base}");
        let v = run(
            "modify_translation(8, 0, 20, \"car_1\")\nwait(8, 3, \"car_1\")\nmodify_translation(8, 0, -20, \"car_1\")\nwait(1, 3, \"car_1\")",
            &parked(),
        );
        let r1 = reason(&v, 1);
        assert!(r1.contains("brings car_2 closer: 29.5"), "{v}");
        let r2 = reason(&v, 2);
        assert!(r2.contains("keeps car_2 within the separation"), "{v}");
        // Moving waypoint 8 away splits its two segments (151 > max_step), so the car spends
        // two more steps beside the peer: a longer conflict, rejected.
        assert!(reason(&v, 3).contains("for 10 steps, was 8"), "{v}");
        // Waiting before the conflict only shifts it: accepted.
        assert_eq!(v.lines[3].status, LineStatus::Accepted, "{v}");
        assert_eq!(v.unresolved_conflicts.len(), 1);
        assert_eq!(v.unresolved_conflicts[0].distance, 49.5);
    }

    #[test]
    fn parse_rejections_in_report_order() {
        let v = run(
            "Sure! Here it is:\n```python\nselect_path(1, \"car_1\")\nwait(0, -1, \"car_1\")\nwait(0, 1, \"car_2\")\n```",
            &[],
        );
        let lines: Vec<usize> = v.lines.iter().map(|l| l.line).collect();
        assert_eq!(lines, vec![1, 3, 4, 5]);
        assert!(reason(&v, 1).contains("not a DSL call"));
        assert!(reason(&v, 4).contains("negative"));
        assert!(reason(&v, 5).contains("car_2"));
    }

    #[test]
    fn no_verify_applies_unchecked() {
        let w = world();
        let cands = vec![lane(600.0)];
        let p = parse(
            "modify_translation(8, 0, -300, \"car_1\")",
            Limits::default(),
        );
        let v = verify(
            &w,
            &cands,
            &p,
            "car_1",
            &[],
            VerifyOptions { no_verify: true },
        );
        assert_eq!(v.accepted(), 1);
        assert!(!v.verified);
        assert!(!v.obstacle_violations.is_empty());
        assert!(v.obstacle_violations[0].what.contains("block"));
        assert!(v.to_string().contains("NOT verified"));
    }

    #[test]
    fn unsafe_candidate_is_reported_and_not_made_worse() {
        let w = world();
        // Passes under the block too close: y = 400 (footprint top at 300).
        let bad = lane(400.0);
        assert!(w.check_path(&bad).is_err());
        let p = parse(
            "wait(0, 1, \"car_1\")\nmodify_translation(2, 0, -350, \"car_1\")",
            Limits::default(),
        );
        let v = verify(&w, &[bad], &p, "car_1", &[], VerifyOptions::default());
        assert!(
            v.notes.iter().any(|n| n.contains("not safe as given")),
            "{v}"
        );
        assert!(!v.obstacle_violations.is_empty());
        assert_eq!(v.lines[0].status, LineStatus::Accepted, "{v}");
        assert_eq!(v.lines[1].status, LineStatus::Rejected, "{v}");
    }

    #[test]
    fn empty_inputs_do_not_panic() {
        let w = world();
        let p = parse(
            "select_path(0, \"car_1\")\nwait(0, 1, \"car_1\")",
            Limits::default(),
        );
        let v = verify(
            &w,
            &[],
            &p,
            "car_1",
            &[peer(vec![])],
            VerifyOptions::default(),
        );
        assert!(v.timeline.is_empty());
        assert_eq!(v.accepted(), 0);
        let v = verify(
            &w,
            &[vec![]],
            &p,
            "car_1",
            &[peer(vec![])],
            VerifyOptions::default(),
        );
        assert!(v.timeline.is_empty());
        let one = vec![vec![Pose::new(500.0, 600.0, 0.0)]];
        let v = verify(
            &w,
            &one,
            &p,
            "car_1",
            &[peer(vec![])],
            VerifyOptions::default(),
        );
        assert_eq!(v.timeline.len(), 2, "{v}");
        assert!(v.notes.iter().any(|n| n.contains("no predicted path")));
    }

    #[test]
    fn json_shape() {
        let v = run("select_path(1, \"car_1\")", &[]);
        let j = serde_json::to_value(&v).unwrap_or_default();
        for k in ["lines", "selected", "timeline", "unresolved_conflicts"] {
            assert!(j.get(k).is_some(), "{k}");
        }
        assert_eq!(j["lines"][0]["status"], "accepted");
        assert!(j["lines"][0]["reason"].is_null());
        assert_eq!(j["timeline"][0], serde_json::json!([300.0, 800.0, 0.0]));
    }
}
