//! Properties of the instruction rule (design §7, properties 5, 8, 9): for any member list,
//! any utterances and any conflict relation, every member derives the same plan, no two
//! members wait for each other, and no two members in conflict both go. Also: the cue parser
//! and the instruction parser never panic on any text, and the instruction each member reads
//! back from its text is the plan's.

use cape_negotiation::offline::instruction::{derive_plan, instruction_text, parse_instruction};
use cape_negotiation::offline::utterance::{parse_utterance, UtteranceCues};
use proptest::prelude::*;

const PHRASES: &[&str] = &[
    "I will wait for you to pass.",
    "I will go first, please wait.",
    "I will back out and let you pass.",
    "Heading to the exit on the right.",
    "Staying where I am.",
    "please wait",
    "after you",
    "let me pass",
    "You go first, I'll wait",
    "I will keep to my left.",
    "I won't wait",
    "coming through!",
    "",
    "¿qué? 🚗 wait-for-me; GO FIRST!!",
];

fn members_strategy() -> impl Strategy<Value = Vec<String>> {
    prop::collection::vec(0usize..8, 1..7)
        .prop_map(|ids| ids.into_iter().map(|i| format!("car_{i}")).collect())
}

/// Utterances: for some members, a random mix of phrases (and random junk).
fn utterances_strategy() -> impl Strategy<Value = Vec<(usize, Vec<usize>, String)>> {
    prop::collection::vec(
        (
            0usize..8,
            prop::collection::vec(0usize..PHRASES.len(), 0..3),
            ".{0,40}",
        ),
        0..8,
    )
}

fn build(members: &[String], raw: &[(usize, Vec<usize>, String)]) -> Vec<(String, UtteranceCues)> {
    raw.iter()
        .map(|(who, phrases, junk)| {
            let id = format!("car_{who}");
            let mut text: String = phrases
                .iter()
                .map(|p| PHRASES[*p])
                .collect::<Vec<_>>()
                .join(" ");
            text.push_str(junk);
            (id, parse_utterance(&text))
        })
        .filter(|(id, _)| members.contains(id))
        .collect()
}

/// A symmetric conflict relation from a bit mask over member-name pairs.
fn conflict_fn(mask: u64) -> impl Fn(&str, &str) -> bool {
    move |a: &str, b: &str| {
        let n = |s: &str| s.trim_start_matches("car_").parse::<u64>().unwrap_or(0);
        let (x, y) = (n(a).min(n(b)), n(a).max(n(b)));
        x != y && (mask >> (x * 8 + y)) & 1 == 1
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn plan_is_acyclic_and_resolves_every_conflict(members in members_strategy(), raw in utterances_strategy(), mask in any::<u64>()) {
        let cues = build(&members, &raw);
        let conflict = conflict_fn(mask);
        let plan = derive_plan(&members, &cues, &conflict);
        let mut unique = members.clone();
        unique.dedup();
        let mut distinct: Vec<String> = vec![];
        for m in &members { if !distinct.contains(m) { distinct.push(m.clone()); } }
        prop_assert_eq!(plan.order.len(), distinct.len());
        for a in &distinct {
            for b in &distinct {
                if a == b { continue; }
                let a_waits_b = plan.waits_for(a).contains(b);
                let b_waits_a = plan.waits_for(b).contains(a);
                prop_assert!(!(a_waits_b && b_waits_a), "{} and {} wait for each other", a, b);
                if conflict(a, b) {
                    prop_assert!(a_waits_b || b_waits_a, "{} and {} in conflict both go", a, b);
                } else {
                    prop_assert!(!a_waits_b && !b_waits_a);
                }
            }
        }
        // Someone always goes.
        prop_assert!(plan.order.first().is_some_and(|m| plan.waits_for(m).is_empty()));
    }

    #[test]
    fn every_member_agrees_and_reads_its_own_instruction(members in members_strategy(), raw in utterances_strategy(), mask in any::<u64>()) {
        let cues = build(&members, &raw);
        // Each member computes the plan on its own (same inputs, fresh computation) ...
        let plans: Vec<_> = members.iter().map(|_| derive_plan(&members, &cues, conflict_fn(mask))).collect();
        for p in &plans { prop_assert_eq!(p, &plans[0]); }
        let plan = &plans[0];
        // ... and the text it writes for itself reads back as the plan's decision.
        for m in &members {
            let text = instruction_text(plan, m);
            let read = parse_instruction(&text, m, &members);
            let mut want: Vec<String> = plan.waits_for(m).iter().map(|s| s.to_lowercase()).collect();
            want.sort();
            let mut got = read.wait_for.clone();
            got.sort();
            prop_assert_eq!(got, want, "{}: {}", m, text);
            prop_assert_eq!(read.go, plan.waits_for(m).is_empty(), "{}: {}", m, text);
            prop_assert_eq!(read.lateral, plan.side_of(m));
        }
    }

    #[test]
    fn parsers_never_panic(text in "\\PC{0,300}", me in "[a-z_0-9]{0,8}") {
        let _ = parse_utterance(&text);
        let names = vec![me.clone(), "car_1".to_string()];
        let _ = parse_instruction(&text, &me, &names);
    }

    #[test]
    fn parsers_never_panic_on_bytes(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = parse_utterance(&text);
        let _ = parse_instruction(&text, "car_1", &["car_1".to_string(), "car_2".to_string()]);
    }
}

#[test]
fn huge_input_is_capped() {
    let text = "wait for me ".repeat(100_000);
    let c = parse_utterance(&text);
    assert!(c.intent.is_some());
}
