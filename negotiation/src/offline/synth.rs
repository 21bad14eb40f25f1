//! The offline program synthesizer: from my instruction, my candidate paths and the
//! predicted peer paths, a CaPE DSL program (design §5).
//!
//! For every candidate:
//! 1. The peers' predictions are conditioned on the plan and on this candidate
//!    ([`condition_predictions`]): those after me in the go order hold until I have passed.
//! 2. *Waits*: against the peers I must give way to (those before me in the go order, those
//!    the instruction names, everyone if it says "wait" without names), the first step
//!    where my timeline comes closer than `separation` to one of theirs is found, and a
//!    `wait(step, t)` is placed at a waypoint before it with the smallest `t` that clears the
//!    conflict (the latest such waypoint among the few just before it; further back, down to
//!    the start, only when none of those clears it, e.g. before a one-lane aisle); repeated
//!    for the next conflict, up to [`SynthParams::max_wait_lines`] lines.
//! 3. *Lateral edits*: when the instruction says keep left or right, the waypoints where a
//!    peer is near are moved sideways (`modify_translation`) by the largest of
//!    [`SynthParams::lateral_offsets`] that keeps the path clear of obstacles and does not
//!    bring any peer closer.
//! 4. The candidate is scored by remaining conflict steps with any peer, then whether the
//!    instruction named it, then arrival time (steps including waits), then index; the best
//!    is selected.
//!
//! The output is canonical DSL text: `select_path` first, then waits, then translations,
//! each in step order, integers where the value is whole. The edits are evaluated with the
//! DSL's semantics ([`apply`]); the verifier (elsewhere) remains the authority.
//!
//! Invariants: deterministic, no I/O, total: no candidates, empty or non-finite paths and
//! unknown peers give a program (at worst `select_path(0, …)`), never a panic.

use super::condition::condition_predictions_measured;
use super::instruction::{GlobalPlan, InstructionCues};
use super::timeline::{apply, waypoint_at, Encounter, StepGaps, Track};
use super::utterance::Side;
use cape_planner::collision::World;
use cape_planner::geom::{Path, Pose};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Knobs of the synthesizer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthParams {
    /// The longest single wait, steps.
    pub max_wait: usize,
    /// The most `wait` lines in a program.
    pub max_wait_lines: usize,
    /// How many waypoints before a conflict a wait is looked for first (further back only
    /// when none of those clears it).
    pub search_back: usize,
    /// Sideways offsets tried for keep-left/right, map units, largest first.
    pub lateral_offsets: Vec<f64>,
    /// A peer within this distance (map units) at the same step makes a waypoint part of
    /// the encounter that a lateral edit moves.
    pub encounter_radius: f64,
}

impl Default for SynthParams {
    fn default() -> Self {
        SynthParams {
            max_wait: 60,
            max_wait_lines: 4,
            search_back: 8,
            lateral_offsets: vec![100.0, 60.0, 30.0],
            encounter_radius: 900.0,
        }
    }
}

/// One edit line after `select_path`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Edit {
    /// `wait(step, t, agent)`.
    Wait {
        /// Original waypoint index.
        step: usize,
        /// Extra steps to stay.
        t: usize,
    },
    /// `modify_translation(step, dx, dy, agent)`.
    Translate {
        /// Original waypoint index.
        step: usize,
        /// Shift along +x, map units.
        dx: f64,
        /// Shift along +y (down), map units.
        dy: f64,
    },
}

/// A conflict left in the synthesized program.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unresolved {
    /// The peer.
    pub peer: String,
    /// The first step below the separation.
    pub step: usize,
    /// The smallest gap, map units.
    pub gap: f64,
}

/// The synthesizer's result: the program and what it was based on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Synthesis {
    /// The selected candidate.
    pub selected: usize,
    /// The edits after `select_path`, in program order.
    pub edits: Vec<Edit>,
    /// The canonical program text.
    pub text: String,
    /// My timeline under the program (by [`apply`]).
    pub timeline: Path,
    /// The conditioned peer predictions the program was checked against; give the same to
    /// the verifier.
    pub predictions: Vec<(String, Path)>,
    /// Conflicts the program could not remove.
    pub unresolved: Vec<Unresolved>,
    /// Readable notes on the choices made.
    pub notes: Vec<String>,
}

/// Formats a number for DSL text: an integer when whole, else one decimal.
fn num(x: f64) -> String {
    if (x - x.round()).abs() < 1e-9 && x.abs() < 1e15 {
        format!("{}", x.round() as i64)
    } else {
        format!("{x:.1}")
    }
}

/// The agent name as a DSL string literal.
fn quoted(agent: &str) -> String {
    let mut s = String::from("\"");
    for ch in agent.chars() {
        if ch == '"' || ch == '\\' {
            s.push('\\');
        }
        s.push(ch);
    }
    s.push('"');
    s
}

/// The canonical DSL text of a program: `select_path(selected, agent)` then the edits, one
/// per line, each line ending in a newline.
pub fn program_text(agent: &str, selected: usize, edits: &[Edit]) -> String {
    let a = quoted(agent);
    let mut out = format!("select_path({selected}, {a})\n");
    for e in edits {
        match e {
            Edit::Wait { step, t } => out.push_str(&format!("wait({step}, {t}, {a})\n")),
            Edit::Translate { step, dx, dy } => out.push_str(&format!(
                "modify_translation({step}, {}, {}, {a})\n",
                num(*dx),
                num(*dy)
            )),
        }
    }
    out
}

/// The summed encounter of my timeline with several peers' timelines, the conflict count
/// stopping once it reaches `limit` (see [`StepGaps::encounter`]).
fn total(
    gaps: &mut StepGaps<'_>,
    mine: &Track<'_>,
    peers: &[Track<'_>],
    limit: usize,
) -> Encounter {
    let mut t = Encounter {
        conflict_steps: 0,
        first: None,
        min_gap: f64::INFINITY,
    };
    for p in peers {
        let e = gaps.encounter(mine, p, limit - t.conflict_steps);
        t.conflict_steps += e.conflict_steps;
        t.min_gap = t.min_gap.min(e.min_gap);
        t.first = match (t.first, e.first) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        if t.conflict_steps >= limit {
            break;
        }
    }
    t
}

/// [`total`] of plain timelines, every conflict counted.
fn total_of(gaps: &mut StepGaps<'_>, mine: &[Pose], peers: &[&Path]) -> Encounter {
    let mine = gaps.track(mine);
    let peers: Vec<Track<'_>> = peers.iter().map(|p| gaps.track(p)).collect();
    total(gaps, &mine, &peers, usize::MAX)
}

/// A candidate worked out.
struct Worked {
    index: usize,
    waits: BTreeMap<usize, usize>,
    moves: BTreeMap<usize, (f64, f64)>,
    timeline: Path,
    predictions: Vec<(String, Path)>,
    conflicts: usize,
    notes: Vec<String>,
}

/// Writes my program. `plan` is the global plan (the go order and who yields), when known;
/// `instruction` my parsed instruction; `predicted` the planner's unconditioned peer paths.
pub fn synthesize(
    me: &str,
    instruction: &InstructionCues,
    plan: Option<&GlobalPlan>,
    candidates: &[Path],
    predicted: &[(String, Path)],
    world: &World,
    params: &SynthParams,
) -> Synthesis {
    let predicted: Vec<(String, Path)> = predicted
        .iter()
        .filter(|(id, p)| id != me && !p.is_empty() && p.iter().all(Pose::is_finite))
        .cloned()
        .collect();
    // Whom I give way to.
    let mut targets: Vec<String> = vec![];
    let mut add = |id: &str| {
        if id != me && !targets.iter().any(|t| t == id) {
            targets.push(id.to_string());
        }
    };
    if let Some(p) = plan {
        for id in p.before(me) {
            add(id);
        }
    }
    for n in &instruction.wait_for {
        if let Some((id, _)) = predicted.iter().find(|(id, _)| id.to_lowercase() == *n) {
            add(id);
        }
    }
    if instruction.wait_all {
        for (id, _) in &predicted {
            add(id);
        }
    }
    // One memo for every candidate: they share the peers' steps.
    let mut gaps = StepGaps::new(world);
    let mut best: Option<Worked> = None;
    for (index, cand) in candidates.iter().enumerate() {
        if cand.is_empty() || !cand.iter().all(Pose::is_finite) {
            continue;
        }
        let w = work_candidate(
            &mut gaps,
            me,
            index,
            cand,
            instruction,
            plan,
            &targets,
            &predicted,
            params,
        );
        let key = |w: &Worked| {
            (
                w.conflicts,
                instruction.path != Some(w.index),
                w.timeline.len(),
                w.index,
            )
        };
        if best.as_ref().is_none_or(|b| key(&w) < key(b)) {
            best = Some(w);
        }
    }
    let Some(w) = best else {
        return Synthesis {
            selected: 0,
            edits: vec![],
            text: program_text(me, 0, &[]),
            timeline: vec![],
            predictions: predicted,
            unresolved: vec![],
            notes: vec!["no usable candidate: selecting candidate 0 unedited".to_string()],
        };
    };
    let mut edits: Vec<Edit> = w
        .waits
        .iter()
        .filter(|(_, t)| **t > 0)
        .map(|(s, t)| Edit::Wait { step: *s, t: *t })
        .collect();
    edits.extend(w.moves.iter().map(|(s, (dx, dy))| Edit::Translate {
        step: *s,
        dx: *dx,
        dy: *dy,
    }));
    let unresolved = w
        .predictions
        .iter()
        .filter_map(|(id, p)| {
            let e = total_of(&mut gaps, &w.timeline, &[p]);
            e.first.map(|step| Unresolved {
                peer: id.clone(),
                step,
                gap: e.min_gap,
            })
        })
        .collect();
    let mut notes = w.notes;
    notes.insert(
        0,
        format!(
            "selected candidate {} ({} steps with waits); giving way to: {}",
            w.index,
            w.timeline.len().saturating_sub(1),
            if targets.is_empty() {
                "nobody".to_string()
            } else {
                targets.join(", ")
            }
        ),
    );
    Synthesis {
        selected: w.index,
        text: program_text(me, w.index, &edits),
        edits,
        timeline: w.timeline,
        predictions: w.predictions,
        unresolved,
        notes,
    }
}

#[allow(clippy::too_many_arguments)]
fn work_candidate(
    gaps: &mut StepGaps<'_>,
    me: &str,
    index: usize,
    cand: &Path,
    instruction: &InstructionCues,
    plan: Option<&GlobalPlan>,
    targets: &[String],
    predicted: &[(String, Path)],
    params: &SynthParams,
) -> Worked {
    let v = *gaps.world().vehicle();
    let conditioned = |gaps: &mut StepGaps<'_>, timeline: &[Pose]| match plan {
        Some(p) => condition_predictions_measured(gaps, p, me, timeline, predicted),
        None => predicted.to_vec(),
    };
    let preds = conditioned(gaps, cand);
    // The timelines of those I give way to: conditioned ones for those before me in the
    // plan (they do not depend on me), as predicted for the others.
    let before: &[String] = plan.map(|p| p.before(me)).unwrap_or(&[]);
    let target_tls: Vec<Path> = targets
        .iter()
        .filter_map(|t| {
            let source = if before.contains(t) {
                &preds
            } else {
                predicted
            };
            source
                .iter()
                .find(|(id, _)| id == t)
                .map(|(_, p)| p.clone())
        })
        .collect();
    let target_refs: Vec<&Path> = target_tls.iter().collect();
    let mut notes = vec![];
    let waits = resolve_waits(gaps, cand, &target_refs, params);
    let no_moves = BTreeMap::new();
    let (mut timeline, mut idx) = apply(cand, &waits, &no_moves, v.max_step);
    let mut moves = BTreeMap::new();
    if let Some(side) = instruction.lateral {
        let preds_now = conditioned(gaps, &timeline);
        match lateral(
            gaps,
            cand,
            &waits,
            &timeline,
            &idx,
            &preds_now,
            &target_refs,
            side,
            params,
        ) {
            Some((m, tl, ix)) => {
                moves = m;
                timeline = tl;
                idx = ix;
                notes.push(format!("keeping to the {} near peers", side.word()));
            }
            None => notes.push(format!(
                "keeping to the {} was not possible safely",
                side.word()
            )),
        }
    }
    let _ = idx;
    let predictions = conditioned(gaps, &timeline);
    let all: Vec<&Path> = predictions.iter().map(|(_, p)| p).collect();
    let conflicts = total_of(gaps, &timeline, &all).conflict_steps;
    Worked {
        index,
        waits,
        moves,
        timeline,
        predictions,
        conflicts,
        notes,
    }
}

/// Greedy waits against `targets` (see the module docs).
fn resolve_waits(
    gaps: &mut StepGaps<'_>,
    cand: &Path,
    targets: &[&Path],
    params: &SynthParams,
) -> BTreeMap<usize, usize> {
    let v = *gaps.world().vehicle();
    let mut waits: BTreeMap<usize, usize> = BTreeMap::new();
    if targets.is_empty() || cand.len() < 2 {
        return waits;
    }
    let no_moves = BTreeMap::new();
    let cap = targets
        .iter()
        .map(|p| p.len())
        .max()
        .unwrap_or(0)
        .min(params.max_wait);
    let last = cand.len() - 1;
    // Waits only re-time the candidate: every trial has its bounds and its end.
    let base = gaps.track(cand);
    let targets: Vec<Track<'_>> = targets.iter().map(|p| gaps.track(p)).collect();
    for _ in 0..params.max_wait_lines {
        let (tl, idx) = apply(cand, &waits, &no_moves, v.max_step);
        let cur = total(gaps, &base.retimed(&tl), &targets, usize::MAX);
        let Some(first) = cur.first else { break };
        let o = waypoint_at(&idx, first.saturating_sub(1)).min(last.saturating_sub(1));
        let lo = o.saturating_sub(params.search_back);
        // (conflicts, t, reverse s) — fewest conflicts, then shortest wait, then latest.
        // The window just before the conflict first; further back only when nothing there
        // clears it (e.g. the conflict is inside a one-lane aisle: wait before entering).
        let mut best: Option<(usize, usize, usize)> = None;
        let window = (lo..=o).rev().chain((0..lo).rev());
        for s in window {
            if s < lo && best.is_some_and(|(c, _, _)| c == 0) {
                break;
            }
            let t_cap = match best {
                Some((0, t, _)) => t.saturating_sub(1),
                _ => cap,
            };
            for t in 1..=t_cap {
                let mut trial = waits.clone();
                *trial.entry(s).or_insert(0) += t;
                let (tl2, _) = apply(cand, &trial, &no_moves, v.max_step);
                // Counting stops where the trial can no longer be taken.
                let limit = match best {
                    Some((bc, _, _)) => cur.conflict_steps.min(bc + 1),
                    None => cur.conflict_steps,
                };
                let c = total(gaps, &base.retimed(&tl2), &targets, limit).conflict_steps;
                if c < cur.conflict_steps && best.is_none_or(|(bc, bt, _)| (c, t) < (bc, bt)) {
                    best = Some((c, t, s));
                }
                if c == 0 {
                    break;
                }
            }
        }
        match best {
            Some((_, t, s)) => *waits.entry(s).or_insert(0) += t,
            None => break,
        }
    }
    waits
}

/// Sideways moves of the waypoints near peers, if one of the offsets is safe and no worse.
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn lateral(
    gaps: &mut StepGaps<'_>,
    cand: &Path,
    waits: &BTreeMap<usize, usize>,
    timeline: &[Pose],
    idx: &[usize],
    preds: &[(String, Path)],
    targets: &[&Path],
    side: Side,
    params: &SynthParams,
) -> Option<(BTreeMap<usize, (f64, f64)>, Path, Vec<usize>)> {
    let world = gaps.world();
    let v = world.vehicle();
    let last = cand.len().checked_sub(1)?;
    let mut window: Vec<usize> = vec![];
    for (j, p) in timeline.iter().enumerate() {
        let near = preds.iter().any(|(_, q)| {
            super::timeline::pose_at(q, j).is_some_and(|q| q.distance(p) < params.encounter_radius)
        });
        if near {
            let s = waypoint_at(idx, j);
            if s > 0 && s < last && !window.contains(&s) {
                window.push(s);
            }
        }
    }
    if window.is_empty() {
        return None;
    }
    // The peers' tracks stay the same for every offset tried: worked out once.
    let all: Vec<Track<'_>> = preds.iter().map(|(_, p)| gaps.track(p)).collect();
    let targets: Vec<Track<'_>> = targets.iter().map(|p| gaps.track(p)).collect();
    let mine = gaps.track(timeline);
    let before = total(gaps, &mine, &all, usize::MAX);
    let before_targets = total(gaps, &mine, &targets, usize::MAX).conflict_steps;
    for d in &params.lateral_offsets {
        if !(d.is_finite() && *d > 0.0) {
            continue;
        }
        let moves: BTreeMap<usize, (f64, f64)> = window
            .iter()
            .map(|s| {
                let [x, y] = side.vector(cand[*s].theta);
                (*s, ((x * d).round(), (y * d).round()))
            })
            .collect();
        let (tl, ix) = apply(cand, waits, &moves, v.max_step);
        if world.check_path(&tl).is_err() {
            continue;
        }
        let moved = gaps.track(&tl);
        let after = total(gaps, &moved, &all, usize::MAX);
        if after.conflict_steps <= before.conflict_steps
            && after.min_gap >= before.min_gap
            && total(gaps, &moved, &targets, usize::MAX).conflict_steps <= before_targets
        {
            return Some((moves, tl, ix));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_text() {
        let t = program_text(
            "car_1",
            1,
            &[
                Edit::Wait { step: 3, t: 4 },
                Edit::Translate {
                    step: 5,
                    dx: 0.0,
                    dy: -80.0,
                },
                Edit::Translate {
                    step: 6,
                    dx: 12.25,
                    dy: 1.0,
                },
            ],
        );
        assert_eq!(
            t,
            "select_path(1, \"car_1\")\nwait(3, 4, \"car_1\")\nmodify_translation(5, 0, -80, \"car_1\")\nmodify_translation(6, 12.2, 1, \"car_1\")\n"
        );
        assert_eq!(program_text("a\"b", 0, &[]), "select_path(0, \"a\\\"b\")\n");
    }
}
