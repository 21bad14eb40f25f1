//! The DSL parser's, editor's and verifier's invariants (target `dsl_verify`; mirrored by
//! `planner/tests/dsl_fuzz_mirror.rs`), on one fixed scene of the shipped parking lot
//! (`fleet_configs/maps/parking_lot.toml`).
//!
//! The scene ([`scene`]): `car_1` stands in the north aisle at (1200, 905) facing east with
//! four candidates: straight along the aisle's centre line, a move to its north lane, a
//! run to the east cross aisle with a quarter turn on the spot and on south, and the
//! one-waypoint path (standing still). `car_2` drives west along the same aisle, head-on
//! (candidate 0 already conflicts with it); `car_3` stands in the west cross aisle.
//!
//! For a program text, [`check`] asserts:
//!
//! - parser: bounded output (at most `max_lines` lines, `2 max_lines + 1` rejections), and
//!   the canonical printing parses back without rejections to the same edits and prints the
//!   same text again (a fixed point);
//! - editor: [`apply_with_limits`] and the unchecked verifier (`no_verify`) agree on the
//!   selection, the timeline and every line's outcome, and the unchecked report lists an
//!   obstacle violation exactly when the timeline has an unsafe step;
//! - verifier: the timeline is finite, starts at the selected candidate's start and ends at
//!   its goal, moves at most `max_step` per step, is no longer than `max_timeline_steps`,
//!   has no unsafe step ([`World::check_path`]) and no obstacle violation; it has no peer
//!   conflict the selected candidate did not have, none closer, none for more steps; every
//!   source line that is not blank, a comment or a fence is reported once, in order, a line
//!   rejected exactly when it has a reason, parse rejections and other agents' lines
//!   rejected; the canonical printing verifies to the same selection, timeline, conflicts
//!   and line outcomes; and the report prints.

use std::collections::HashMap;
use std::sync::OnceLock;

use cape_planner::collision::World;
use cape_planner::dsl::{apply_with_limits, parse, Limits, LineStatus, ParsedProgram, Program};
use cape_planner::geom::{heading_deg, subdivide, Path, Pose, VehicleParams};
use cape_planner::map::Map;
use cape_planner::verify::{verify, Conflict, PeerPath, Verified, VerifyOptions};

/// The agent whose program is verified.
pub const AGENT: &str = "car_1";

/// The fixed scene every program is verified on, built once.
pub struct Scene {
    /// The parking lot for the default car.
    pub world: World,
    /// `car_1`'s candidates (all safe).
    pub candidates: Vec<Path>,
    /// `car_2` (head-on, moving) and `car_3` (standing).
    pub peers: Vec<PeerPath>,
    /// Per candidate, the verifier's report of `select_path(i)` alone: the conflicts a
    /// program on that candidate may keep but not worsen.
    pub base: Vec<Verified>,
}

/// A path through `waypoints` (x, y, theta), split into steps of at most `max_step`.
fn path(waypoints: &[(f64, f64, f64)], max_step: f64) -> Path {
    let poses: Vec<Pose> = waypoints
        .iter()
        .map(|&(x, y, t)| Pose::new(x, y, t))
        .collect();
    subdivide(&poses, max_step)
}

/// The scene (see the module docs); panics if the shipped map does not load or a
/// candidate is not safe on it, since every invariant below assumes safe candidates.
pub fn scene() -> &'static Scene {
    static SCENE: OnceLock<Scene> = OnceLock::new();
    SCENE.get_or_init(|| {
        let text = include_str!("../../fleet_configs/maps/parking_lot.toml");
        let map = match Map::from_toml_str(text, "fleet_configs/maps/parking_lot.toml") {
            Ok(m) => m,
            Err(e) => panic!("the shipped parking lot does not load: {e}"),
        };
        let vehicle = VehicleParams::default();
        let world = World::new(&map, vehicle);
        let step = vehicle.max_step;
        let start = (1200.0, 905.0, 0.0);
        let lane = (1500.0, 780.0);
        let to_lane = heading_deg(
            &Pose::new(start.0, start.1, 0.0).point(),
            &Pose::new(lane.0, lane.1, 0.0).point(),
        )
        .unwrap_or(0.0);
        let candidates = vec![
            path(&[start, (3000.0, 905.0, 0.0)], step),
            path(
                &[start, (lane.0, lane.1, to_lane), (3000.0, 780.0, 0.0)],
                step,
            ),
            path(
                &[
                    start,
                    (3645.0, 905.0, 0.0),
                    (3645.0, 905.0, 90.0),
                    (3645.0, 2000.0, 90.0),
                ],
                step,
            ),
            vec![Pose::new(start.0, start.1, start.2)],
        ];
        for (i, c) in candidates.iter().enumerate() {
            if let Err(v) = world.check_path(c) {
                panic!("fuzz scene candidate {i} is not safe: {v:?}");
            }
        }
        let footprint = vehicle.footprint;
        let peers = vec![
            PeerPath {
                id: "car_2".into(),
                footprint,
                timeline: (0..=12)
                    .map(|k| Pose::new(2800.0 - 150.0 * f64::from(k), 905.0, 180.0))
                    .collect(),
            },
            PeerPath {
                id: "car_3".into(),
                footprint,
                timeline: vec![Pose::new(355.0, 1500.0, 90.0)],
            },
        ];
        let base = (0..candidates.len())
            .map(|i| {
                let p = parse(&format!("select_path({i}, \"{AGENT}\")"), Limits::default());
                verify(
                    &world,
                    &candidates,
                    &p,
                    AGENT,
                    &peers,
                    VerifyOptions::default(),
                )
            })
            .collect();
        Scene {
            world,
            candidates,
            peers,
            base,
        }
    })
}

/// Per peer: the smallest gap and the number of conflict steps.
fn conflict_stats(conflicts: &[Conflict]) -> HashMap<&str, (f64, usize)> {
    let mut m: HashMap<&str, (f64, usize)> = HashMap::new();
    for c in conflicts {
        let e = m.entry(c.peer.as_str()).or_insert((f64::INFINITY, 0));
        e.0 = e.0.min(c.distance);
        e.1 += c.to_step + 1 - c.from_step;
    }
    m
}

/// Same agents and operations, line for line (line numbers and source text aside).
fn same_edits(a: &Program, b: &Program) -> bool {
    a.lines.len() == b.lines.len()
        && a.lines
            .iter()
            .zip(&b.lines)
            .all(|(x, y)| x.agent == y.agent && x.op == y.op)
}

/// Checks every invariant of the module docs on one program text; panics on the first that
/// breaks. Returns the verified report.
pub fn check(text: &str) -> Verified {
    let s = scene();
    let limits = Limits::default();
    let parsed = parse(text, limits);
    check_parser(&parsed, limits);
    check_editor(s, &parsed, limits);
    let v = check_verifier(s, &parsed, limits, text);

    // The canonical printing verifies the same way.
    let canonical = parse(&parsed.program.to_string(), limits);
    let w = verify(
        &s.world,
        &s.candidates,
        &canonical,
        AGENT,
        &s.peers,
        VerifyOptions::default(),
    );
    assert_eq!(w.selected, v.selected, "canonical form selects otherwise");
    assert_eq!(w.timeline, v.timeline, "canonical form verifies otherwise");
    assert_eq!(w.unresolved_conflicts, v.unresolved_conflicts);
    let program_lines: Vec<_> = parsed.program.lines.iter().map(|l| l.line).collect();
    let outcomes = |r: &Verified, lines: Option<&[usize]>| -> Vec<(LineStatus, Option<String>)> {
        r.lines
            .iter()
            .filter(|l| lines.is_none_or(|ls| ls.binary_search(&l.line).is_ok()))
            .map(|l| (l.status, l.reason.clone()))
            .collect()
    };
    assert_eq!(
        outcomes(&w, None),
        outcomes(&v, Some(&program_lines)),
        "canonical form's lines fare otherwise"
    );
    v
}

fn check_parser(parsed: &ParsedProgram, limits: Limits) {
    assert!(parsed.program.lines.len() <= limits.max_lines);
    assert!(parsed.rejections.len() <= 2 * limits.max_lines + 1);
    let printed = parsed.program.to_string();
    let again = parse(&printed, limits);
    assert!(
        again.rejections.is_empty(),
        "canonical form rejected: {:?}\n{printed}",
        again.rejections
    );
    assert!(
        same_edits(&again.program, &parsed.program),
        "canonical form parses to other edits:\n{printed}\n{}",
        again.program
    );
    assert_eq!(
        again.program.to_string(),
        printed,
        "printing is not a fixed point"
    );
}

fn check_editor(s: &Scene, parsed: &ParsedProgram, limits: Limits) {
    let max_step = s.world.vehicle().max_step;
    let applied = apply_with_limits(&s.candidates, &parsed.program, AGENT, max_step, &limits);
    let unchecked = verify(
        &s.world,
        &s.candidates,
        parsed,
        AGENT,
        &s.peers,
        VerifyOptions { no_verify: true },
    );
    assert!(!unchecked.verified);
    assert_eq!(applied.selected, unchecked.selected);
    assert_eq!(
        applied.timeline, unchecked.timeline,
        "apply and no_verify differ"
    );
    for l in &applied.lines {
        let r = unchecked.lines.iter().find(|r| r.line == l.line);
        assert_eq!(
            r,
            Some(l),
            "apply and no_verify judge line {} otherwise",
            l.line
        );
    }
    assert_eq!(
        s.world.check_path(&unchecked.timeline).is_ok(),
        unchecked.obstacle_violations.is_empty(),
        "no_verify report: {:?}",
        unchecked.obstacle_violations
    );
}

fn check_verifier(s: &Scene, parsed: &ParsedProgram, limits: Limits, text: &str) -> Verified {
    let v = verify(
        &s.world,
        &s.candidates,
        parsed,
        AGENT,
        &s.peers,
        VerifyOptions::default(),
    );
    assert!(v.verified);
    let sel = &s.candidates[v.selected];
    let tl = &v.timeline;
    // Hard constraints, physical timing and anchoring.
    assert!(
        tl.iter().all(Pose::is_finite),
        "non-finite timeline\n{text}\n{v}"
    );
    assert_eq!(
        tl.first(),
        sel.first(),
        "timeline does not start at the start"
    );
    assert_eq!(tl.last(), sel.last(), "timeline does not end at the goal");
    let max_step = s.world.vehicle().max_step;
    for (k, w) in tl.windows(2).enumerate() {
        let d = w[0].distance(&w[1]);
        assert!(
            d <= max_step + 1e-6,
            "step {} moves {d}\n{text}\n{v}",
            k + 1
        );
    }
    assert!(tl.len().saturating_sub(1) <= limits.max_timeline_steps.max(sel.len()));
    if let Err(e) = s.world.check_path(tl) {
        panic!("verified timeline is unsafe: {e:?}\n{text}\n{v}");
    }
    assert!(v.obstacle_violations.is_empty(), "{text}\n{v}");
    // Peers: nothing new, closer or longer than the candidate's own conflicts.
    let before = conflict_stats(&s.base[v.selected].unresolved_conflicts);
    for (peer, (gap, steps)) in conflict_stats(&v.unresolved_conflicts) {
        let Some(&(was_gap, was_steps)) = before.get(peer) else {
            panic!("new conflict with {peer}\n{text}\n{v}");
        };
        assert!(
            gap >= was_gap - 1e-9,
            "{peer} closer: {gap} < {was_gap}\n{text}\n{v}"
        );
        assert!(
            steps <= was_steps,
            "{peer} longer: {steps} > {was_steps}\n{text}\n{v}"
        );
    }
    // The report: every counted line once, in order; rejected exactly when it has a reason.
    assert_eq!(
        v.lines.len(),
        parsed.program.lines.len() + parsed.rejections.len()
    );
    assert!(v.lines.windows(2).all(|w| w[0].line < w[1].line), "{v}");
    for l in &v.lines {
        assert_eq!(
            l.status == LineStatus::Rejected,
            l.reason.is_some(),
            "line {}",
            l.line
        );
    }
    for r in &parsed.rejections {
        let l = v.lines.iter().find(|l| l.line == r.line);
        assert_eq!(
            l.and_then(|l| l.reason.clone()),
            Some(r.reason.to_string()),
            "parse rejection of line {} not reported",
            r.line
        );
    }
    for line in parsed.program.lines.iter().filter(|l| l.agent != AGENT) {
        let l = v.lines.iter().find(|l| l.line == line.line);
        assert_eq!(l.map(|l| l.status), Some(LineStatus::Rejected));
    }
    assert!(!v.to_string().is_empty());
    v
}
