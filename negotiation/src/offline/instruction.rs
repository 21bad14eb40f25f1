//! The instruction rule: one global plan that every member derives identically, and each
//! member's instruction text from it; and the parser that reads any instruction text back.
//!
//! # The rule
//! 1. The *go order* starts from the session's turn order (the priority order, index 0
//!    first) and honours what the members proposed, as a stable partition: first those who
//!    said they go first, then those who proposed nothing (or only a side to keep to), then
//!    those who said they yield, back out or stay; inside each group the turn order is kept.
//!    Two members who both claim to go first are thus resolved by priority, and a member
//!    who offers to yield is honoured even when it has priority.
//! 2. A member *waits for* every member before it in the go order that is in its way (the
//!    caller's symmetric conflict relation; the offline backend uses the coarse routes of
//!    [`routes_conflict`]).
//!
//! Because waiting only ever points backwards in one total order, no two members ever wait
//! for each other (no cycle of waits at all), and of any two members in conflict exactly
//! one waits for the other (never both go). The plan depends only on the member list, the
//! utterances and the conflict relation, so members that compute it from the same inputs
//! agree on it, whoever computes it.
//!
//! Invariants: deterministic, no I/O, total on any text.

use super::utterance::{
    clauses, find_verbs, join_names, negated, Intent, Side, UtteranceCues, Verb,
};
use cape_planner::geom::Point;
use serde::{Deserialize, Serialize};

/// The plan every member derives: who goes in which order, who waits for whom, and the
/// lateral or backing moves members announced.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct GlobalPlan {
    /// The go order: earlier members have the way.
    pub order: Vec<String>,
    /// For each member in go order, the earlier members it waits for (in go order).
    pub waits_for: Vec<(String, Vec<String>)>,
    /// Members that said they keep to a side, with the side.
    pub lateral: Vec<(String, Side)>,
    /// Members that said they back out of the way.
    pub back_out: Vec<String>,
}

impl GlobalPlan {
    /// The members `id` waits for (empty for one that goes, or is not in the plan).
    pub fn waits_for(&self, id: &str) -> &[String] {
        self.waits_for
            .iter()
            .find(|(m, _)| m == id)
            .map(|(_, w)| w.as_slice())
            .unwrap_or(&[])
    }

    /// The members that wait for `id`, in go order.
    pub fn waited_by(&self, id: &str) -> Vec<String> {
        self.waits_for
            .iter()
            .filter(|(_, w)| w.iter().any(|x| x == id))
            .map(|(m, _)| m.clone())
            .collect()
    }

    /// The position of `id` in the go order.
    pub fn rank(&self, id: &str) -> Option<usize> {
        self.order.iter().position(|m| m == id)
    }

    /// The members before `id` in the go order (all of them for one not in the plan).
    pub fn before(&self, id: &str) -> &[String] {
        match self.rank(id) {
            Some(r) => &self.order[..r],
            None => &self.order,
        }
    }

    /// The side `id` said it keeps to.
    pub fn side_of(&self, id: &str) -> Option<Side> {
        self.lateral.iter().find(|(m, _)| m == id).map(|(_, s)| *s)
    }
}

/// The members, deduplicated, first occurrence kept.
fn dedup(members: &[String]) -> Vec<String> {
    let mut out: Vec<String> = vec![];
    for m in members {
        if !out.contains(m) {
            out.push(m.clone());
        }
    }
    out
}

/// The go order: `members` (turn order) stably partitioned into those whose cues say go
/// first, those with no proposal, and those who yield, back out or stay. `cues` pairs a
/// member with the cues of its latest utterance; members without cues proposed nothing.
pub fn go_order(members: &[String], cues: &[(String, UtteranceCues)]) -> Vec<String> {
    let members = dedup(members);
    let intent_of = |m: &str| {
        cues.iter()
            .rev()
            .find(|(id, _)| id == m)
            .and_then(|(_, c)| c.intent)
    };
    let group = |m: &str| match intent_of(m) {
        Some(Intent::GoFirst) => 0,
        None => 1,
        Some(_) => 2,
    };
    let mut out = members.clone();
    out.sort_by_key(|m| group(m));
    out
}

/// Derives the global plan (see the module docs) from the members in turn order, the cues
/// of their latest utterances and a conflict relation (`in_conflict(a, b)`: are `a` and `b`
/// in each other's way; it is asked both ways and either answer counts).
pub fn derive_plan(
    members: &[String],
    cues: &[(String, UtteranceCues)],
    in_conflict: impl Fn(&str, &str) -> bool,
) -> GlobalPlan {
    let order = go_order(members, cues);
    let latest = |m: &str| cues.iter().rev().find(|(id, _)| id == m).map(|(_, c)| c);
    let mut waits_for = vec![];
    for (i, m) in order.iter().enumerate() {
        let w: Vec<String> = order[..i]
            .iter()
            .filter(|e| in_conflict(e, m) || in_conflict(m, e))
            .cloned()
            .collect();
        waits_for.push((m.clone(), w));
    }
    let lateral = order
        .iter()
        .filter_map(|m| latest(m).and_then(|c| c.lateral).map(|s| (m.clone(), s)))
        .collect();
    let back_out = order
        .iter()
        .filter(|m| latest(m).is_some_and(|c| c.intent == Some(Intent::BackOut)))
        .cloned()
        .collect();
    GlobalPlan {
        order,
        waits_for,
        lateral,
        back_out,
    }
}

/// My instruction from the plan, in the offline controlled English:
/// - `"Go first; car_2 waits for you."`
/// - `"Wait for car_1 to pass, then go."` (`"Back out and wait for …"` for one that said
///   it backs out)
/// - `"Go ahead; nobody is in your way."`
///
/// followed by `" Keep to your left."` when I said I keep to a side.
pub fn instruction_text(plan: &GlobalPlan, me: &str) -> String {
    let waits = plan.waits_for(me);
    let waited = plan.waited_by(me);
    let mut out = if !waits.is_empty() {
        let names = join_names(waits);
        if plan.back_out.iter().any(|m| m == me) {
            format!("Back out and wait for {names} to pass, then go.")
        } else {
            format!("Wait for {names} to pass, then go.")
        }
    } else if !waited.is_empty() {
        let verb = if waited.len() == 1 { "waits" } else { "wait" };
        format!("Go first; {} {verb} for you.", join_names(&waited))
    } else {
        "Go ahead; nobody is in your way.".to_string()
    };
    if let Some(side) = plan.side_of(me) {
        out.push_str(" Keep to your ");
        out.push_str(side.word());
        out.push('.');
    }
    out
}

/// What an instruction tells me to do, as read by [`parse_instruction`].
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct InstructionCues {
    /// I am told to go (first, ahead, proceed).
    pub go: bool,
    /// The peers I am told to wait for (let pass), lower-cased as in `names`.
    pub wait_for: Vec<String>,
    /// I am told to wait without being told for whom: wait for everyone in my way.
    pub wait_all: bool,
    /// I am told to back out.
    pub back_out: bool,
    /// The side I am told to keep to.
    pub lateral: Option<Side>,
    /// A candidate path the instruction names ("take path 1"), as written (0-based, as in
    /// the DSL).
    pub path: Option<usize>,
    /// Peers the instruction says wait for me.
    pub waited_by: Vec<String>,
}

impl InstructionCues {
    /// True when I am to wait for someone.
    pub fn waits(&self) -> bool {
        self.wait_all || !self.wait_for.is_empty()
    }
}

/// Reads an instruction addressed to `me`, from any backend, tolerantly. `names` are the
/// agents that may be mentioned (the members); they are matched case-insensitively. When the
/// text has lines of the form `name: …`, only the lines for `me` are read.
///
/// The subject of each verb decides who it is about: an imperative or "you" is about me; a
/// named agent is about that agent ("car_2 waits for you": car_2 waits for me; "car_1 goes
/// first" or "let car_1 pass": I wait for car_1).
pub fn parse_instruction(text: &str, me: &str, names: &[String]) -> InstructionCues {
    let mine = lines_for(text, me, names);
    let names: Vec<String> = names
        .iter()
        .map(|n| n.to_lowercase())
        .filter(|n| *n != me.to_lowercase() && !n.is_empty())
        .collect();
    let mut out = InstructionCues::default();
    // Lists of names ("car_1, car_3 and car_4") were cut into clauses: join them back.
    let mut joined: Vec<Vec<String>> = vec![];
    for c in clauses(&mine) {
        let continues = joined
            .last()
            .and_then(|prev| prev.last())
            .is_some_and(|t| names.contains(t))
            && c.first().is_some_and(|t| names.contains(t));
        match joined.last_mut() {
            Some(prev) if continues => prev.extend(c),
            _ => joined.push(c),
        }
    }
    for c in joined {
        let w = |i: usize| c.get(i).map(String::as_str).unwrap_or("");
        let mentioned: Vec<String> = names
            .iter()
            .filter(|n| c.iter().any(|t| t == *n))
            .cloned()
            .collect();
        // Lateral: keep/stay/hug … (to) (your|the) left/right; "my" would be the speaker's.
        for i in 0..c.len() {
            if !matches!(
                w(i),
                "keep" | "stay" | "hug" | "pass" | "drive" | "move" | "veer" | "steer" | "pull"
            ) {
                continue;
            }
            for j in i + 1..(i + 5).min(c.len()) {
                match w(j) {
                    "to" | "on" | "the" | "your" | "over" | "a" | "bit" | "little" | "far"
                    | "towards" | "toward" => {}
                    "left" => {
                        out.lateral = Some(Side::Left);
                        break;
                    }
                    "right" => {
                        out.lateral = Some(Side::Right);
                        break;
                    }
                    _ => break,
                }
            }
        }
        // Paths: "path 2", "route 1", "candidate 0".
        for i in 0..c.len() {
            if matches!(w(i), "path" | "route" | "candidate") {
                if let Ok(k) = w(i + 1).parse::<usize>() {
                    if k < 1000 {
                        out.path = Some(k);
                    }
                }
            }
        }
        for hit in find_verbs(&c) {
            if negated(&c, hit.at) {
                continue;
            }
            // The subject: the nearest name (with the names listed right before it) or
            // pronoun before the verb.
            let mut subject: Option<String> = None;
            let mut group: Vec<String> = vec![];
            for (k, t) in c[..hit.at].iter().enumerate().rev() {
                if names.contains(t) {
                    subject = Some(t.clone());
                    group.push(t.clone());
                    for u in c[..k].iter().rev() {
                        if names.contains(u) {
                            group.push(u.clone());
                        } else {
                            break;
                        }
                    }
                    group.reverse();
                    break;
                }
                if matches!(t.as_str(), "you" | "your" | "please") {
                    break;
                }
                if matches!(t.as_str(), "i" | "we" | "me" | "us") {
                    subject = Some(String::new());
                    break;
                }
            }
            // "after car_1" / "let car_1 pass" name who goes before me.
            let objects: Vec<String> = mentioned
                .iter()
                .filter(|n| Some((*n).clone()) != subject)
                .cloned()
                .collect();
            match (hit.verb, subject) {
                // The instruction's writer speaking of itself: not about me.
                (_, Some(s)) if s.is_empty() => {}
                (Verb::Wait, None) => {
                    if hit.forced.is_some() {
                        // "after car_1": I wait for those named.
                        push_all(&mut out.wait_for, &objects);
                        if objects.is_empty() {
                            out.wait_all = true;
                        }
                    } else if objects.is_empty() {
                        out.wait_all = true;
                    } else {
                        push_all(&mut out.wait_for, &objects);
                    }
                }
                (Verb::Wait, Some(_)) => push_all(&mut out.waited_by, &group),
                (Verb::Go, None) => out.go = true,
                (Verb::Go, Some(_)) => push_all(&mut out.wait_for, &group),
                (Verb::Back, None) => out.back_out = true,
                (Verb::Back, Some(_)) | (Verb::Stay, _) => {}
            }
        }
    }
    out
}

fn push_all(list: &mut Vec<String>, items: &[String]) {
    for i in items {
        if !list.contains(i) {
            list.push(i.clone());
        }
    }
}

/// The part of `text` addressed to `me`: when some lines start with `name:` for a known
/// name, the lines for `me`; otherwise all of it.
fn lines_for(text: &str, me: &str, names: &[String]) -> String {
    let text: String = text
        .chars()
        .take(super::utterance::MAX_PARSE_CHARS)
        .collect();
    let lower_me = me.to_lowercase();
    let addressed = |line: &str| -> Option<String> {
        let l = line
            .trim_start()
            .trim_start_matches(['-', '*', ' '])
            .to_lowercase();
        let (head, _) = l.split_once(':')?;
        let head = head.trim().trim_matches('*').trim();
        names
            .iter()
            .map(|n| n.to_lowercase())
            .chain(std::iter::once(lower_me.clone()))
            .find(|n| n == head)
    };
    let any = text.lines().any(|l| addressed(l).is_some());
    if !any {
        return text;
    }
    text.lines()
        .filter(|l| addressed(l).as_deref() == Some(lower_me.as_str()))
        .map(|l| l.split_once(':').map(|(_, r)| r).unwrap_or(l))
        .collect::<Vec<_>>()
        .join("\n")
}

/// True when two coarse routes (points in time order, one per step) come closer than
/// `threshold` anywhere, at any times: a spatial, time-free test, so conservative.
pub fn routes_conflict(a: &[Point], b: &[Point], threshold: f64) -> bool {
    if a.is_empty() || b.is_empty() {
        return false;
    }
    // Routes whose bounding boxes are `threshold` apart have no two points closer (most
    // pairs of a large session): no need to look at every pair of segments.
    let (la, ha) = bounds(a);
    let (lb, hb) = bounds(b);
    if la.x - hb.x >= threshold
        || lb.x - ha.x >= threshold
        || la.y - hb.y >= threshold
        || lb.y - ha.y >= threshold
    {
        return false;
    }
    let seg = |p: &[Point], i: usize| (p[i], p[(i + 1).min(p.len() - 1)]);
    for i in 0..a.len() {
        let (a0, a1) = seg(a, i);
        for j in 0..b.len() {
            let (b0, b1) = seg(b, j);
            if segment_distance(&a0, &a1, &b0, &b1) < threshold {
                return true;
            }
        }
    }
    false
}

/// True when a vehicle standing at `at` is in the way of `route` (points in time order):
/// the route passes closer than `threshold` to it, beyond the route's first point (where its
/// owner stands now, beside whoever is near).
pub fn stands_in_the_way(route: &[Point], at: &Point, threshold: f64) -> bool {
    route
        .windows(2)
        .skip(1)
        .any(|w| segment_distance(at, at, &w[0], &w[1]) < threshold)
}

/// The corners of the smallest axis-aligned box around `points` (not empty).
fn bounds(points: &[Point]) -> (Point, Point) {
    points.iter().fold(
        (
            Point::new(f64::INFINITY, f64::INFINITY),
            Point::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        ),
        |(lo, hi), p| {
            (
                Point::new(lo.x.min(p.x), lo.y.min(p.y)),
                Point::new(hi.x.max(p.x), hi.y.max(p.y)),
            )
        },
    )
}

/// Distance between two segments.
fn segment_distance(a0: &Point, a1: &Point, b0: &Point, b1: &Point) -> f64 {
    use cape_planner::collision::{point_segment_distance, segments_intersect};
    if segments_intersect(a0, a1, b0, b1) {
        return 0.0;
    }
    point_segment_distance(a0, b0, b1)
        .min(point_segment_distance(a1, b0, b1))
        .min(point_segment_distance(b0, a0, a1))
        .min(point_segment_distance(b1, a0, a1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::offline::utterance::parse_utterance;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn proposals_reorder_stably() {
        let members = s(&["a", "b", "c"]);
        let cues = vec![
            (
                "a".to_string(),
                parse_utterance("I will wait for you to pass."),
            ),
            (
                "c".to_string(),
                parse_utterance("I will go first, please wait."),
            ),
        ];
        assert_eq!(go_order(&members, &cues), s(&["c", "b", "a"]));
        let plan = derive_plan(&members, &cues, |_, _| true);
        assert_eq!(plan.waits_for("c"), &[] as &[String]);
        assert_eq!(plan.waits_for("a"), &s(&["c", "b"])[..]);
        assert_eq!(
            instruction_text(&plan, "c"),
            "Go first; b and a wait for you."
        );
        assert_eq!(instruction_text(&plan, "b"), "Wait for c to pass, then go.");
        assert_eq!(
            instruction_text(&plan, "a"),
            "Wait for c and b to pass, then go."
        );
        let none = derive_plan(&members, &cues, |_, _| false);
        assert_eq!(
            instruction_text(&none, "a"),
            "Go ahead; nobody is in your way."
        );
    }

    #[test]
    fn instruction_texts_parse_back() {
        let names = s(&["car_1", "car_2", "car_3"]);
        let c = parse_instruction("Go first; car_2 waits for you.", "car_1", &names);
        assert!(c.go && !c.waits());
        assert_eq!(c.waited_by, s(&["car_2"]));
        let c = parse_instruction("Go first; car_2 and car_3 wait for you.", "car_1", &names);
        assert_eq!(c.waited_by, s(&["car_2", "car_3"]));
        let c = parse_instruction(
            "Wait for car_3, car_1 and car_2 to pass, then go.",
            "car_4",
            &s(&["car_1", "car_2", "car_3", "car_4"]),
        );
        assert_eq!(c.wait_for, s(&["car_1", "car_2", "car_3"]));
        let c = parse_instruction(
            "Wait for car_1 and car_3 to pass, then go. Keep to your left.",
            "car_2",
            &names,
        );
        assert_eq!(c.wait_for, s(&["car_1", "car_3"]));
        assert_eq!(c.lateral, Some(Side::Left));
        let c = parse_instruction(
            "Back out and wait for car_1 to pass, then go.",
            "car_2",
            &names,
        );
        assert!(c.back_out);
        assert_eq!(c.wait_for, s(&["car_1"]));
        let c = parse_instruction("Go ahead; nobody is in your way.", "car_2", &names);
        assert!(c.go && !c.waits());
    }

    #[test]
    fn free_form_instructions() {
        let names = s(&["car_1", "car_2"]);
        let c = parse_instruction(
            "car_1: proceed, take path 1\ncar_2: Let CAR_1 pass first, then take path 2.",
            "car_2",
            &names,
        );
        assert_eq!(c.wait_for, s(&["car_1"]));
        assert_eq!(c.path, Some(2));
        let c = parse_instruction("Yield to the other car.", "car_2", &names);
        assert!(c.wait_all);
        let c = parse_instruction("car_1 goes first.", "car_2", &names);
        assert_eq!(c.wait_for, s(&["car_1"]));
        let c = parse_instruction("Don't wait, just go ahead.", "car_2", &names);
        assert!(c.go && !c.waits());
        let c = parse_instruction("", "car_2", &names);
        assert_eq!(c, InstructionCues::default());
    }

    #[test]
    fn standing_in_a_route() {
        let route: Vec<Point> = (0..6).map(|i| Point::new(150.0 * i as f64, 0.0)).collect();
        assert!(stands_in_the_way(&route, &Point::new(600.0, 100.0), 320.0));
        assert!(!stands_in_the_way(&route, &Point::new(600.0, 400.0), 320.0));
        // Beside the route's owner, not ahead of it: not in its way.
        assert!(!stands_in_the_way(&route, &Point::new(-200.0, 0.0), 320.0));
    }

    #[test]
    fn coarse_routes() {
        let a = [Point::new(0.0, 0.0), Point::new(1000.0, 0.0)];
        let b = [Point::new(500.0, -500.0), Point::new(500.0, 500.0)];
        let c = [Point::new(0.0, 400.0), Point::new(1000.0, 400.0)];
        assert!(routes_conflict(&a, &b, 300.0));
        assert!(!routes_conflict(&a, &c, 300.0));
        assert!(routes_conflict(&a, &c, 500.0));
        assert!(!routes_conflict(&a, &[], 500.0));
    }

    fn route() -> impl proptest::strategy::Strategy<Value = Vec<Point>> {
        use proptest::prelude::*;
        proptest::collection::vec((-2000.0..2000.0f64, -2000.0..2000.0f64), 1..8)
            .prop_map(|v| v.into_iter().map(|(x, y)| Point::new(x, y)).collect())
    }

    proptest::proptest! {
        /// The bounding-box shortcut never changes the answer: two routes conflict exactly
        /// when some pair of their segments comes closer than the threshold.
        #[test]
        fn the_box_shortcut_agrees_with_every_segment_pair(
            a in route(),
            b in route(),
            threshold in 0.0..1500.0f64,
        ) {
            let seg = |p: &[Point], i: usize| (p[i], p[(i + 1).min(p.len() - 1)]);
            let brute = (0..a.len()).any(|i| {
                (0..b.len()).any(|j| {
                    let ((a0, a1), (b0, b1)) = (seg(&a, i), seg(&b, j));
                    segment_distance(&a0, &a1, &b0, &b1) < threshold
                })
            });
            proptest::prop_assert_eq!(routes_conflict(&a, &b, threshold), brute);
        }
    }
}
