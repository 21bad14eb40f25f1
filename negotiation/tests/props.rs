//! Random fleets on the bus: the invariants hold whatever the layout, the speakers'
//! delays, vanishing members and one-way pose links.

#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;

use cape_negotiation::Config;
use common::{id, Bus};
use proptest::prelude::*;

#[derive(Debug, Clone)]
struct Scenario {
    agents: Vec<(f64, f64, Option<u64>)>,
    blocked: Vec<(usize, usize)>,
    vanish: Option<(usize, u64)>,
    held: Vec<Vec<bool>>,
}

fn scenario() -> impl Strategy<Value = Scenario> {
    (2usize..=5).prop_flat_map(|n| {
        (
            proptest::collection::vec(
                (
                    0.0f64..1500.0,
                    0.0f64..1500.0,
                    prop_oneof![1 => Just(None), 4 => (0u64..2600).prop_map(Some)],
                ),
                n,
            ),
            proptest::collection::vec((0..n, 0..n), 0..3),
            proptest::option::of((0..n, 0u64..4000)),
            proptest::collection::vec(proptest::collection::vec(any::<bool>(), n), 0..8),
        )
            .prop_map(|(agents, blocked, vanish, held)| Scenario {
                agents,
                blocked,
                vanish,
                held,
            })
    })
}

fn name(i: usize) -> String {
    format!("car_{i}")
}

fn run(s: &Scenario) -> Bus {
    let cfg = Config {
        max_hold_steps: 3,
        ..Config::default()
    };
    let names: Vec<String> = (0..s.agents.len()).map(name).collect();
    let layout: Vec<(&str, f64, f64)> = s
        .agents
        .iter()
        .zip(&names)
        .map(|(a, n)| (n.as_str(), a.0, a.1))
        .collect();
    let mut bus = Bus::new(&cfg, &layout);
    for (i, a) in s.agents.iter().enumerate() {
        bus.agent_mut(&name(i)).reply_ms = a.2;
    }
    for &(a, b) in &s.blocked {
        if a != b {
            bus.blocked.insert((id(&name(a)), id(&name(b))));
        }
    }
    bus.announce_poses();
    match s.vanish {
        Some((who, at)) => {
            bus.run_for(at);
            bus.vanish(&name(who));
            bus.run_for(30_000);
        }
        None => bus.run_for(30_000),
    }
    for held in &s.held {
        bus.execution_step(|a| {
            let i: usize = a.as_str()[4..].parse().unwrap();
            held[i]
        });
        bus.run_for(30_000);
    }
    bus
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn invariants_hold(s in scenario()) {
        // The bus itself asserts: a member joins a session only after its previous one
        // ended (one session at a time), every round ends within members x turn deadline
        // of joining, and every outcome or abandonment matches the session held for.
        let bus = run(&s);

        // All members of a session that completed it agree on everything they can have
        // heard alike (the bus delivers session traffic to everyone, in order).
        let mut seen = BTreeMap::new();
        for (who, a) in &bus.agents {
            for (_, o) in &a.outcomes {
                prop_assert!(o.members.contains(who));
                prop_assert_eq!(&o.priority, &cape_protocol::session::turn_order(&o.members, o.round));
                let key = (o.round, o.members.clone(), o.priority.clone(), o.utterances.clone(), o.skipped.clone());
                if let Some(prev) = seen.insert(o.session.clone(), key.clone()) {
                    prop_assert_eq!(prev, key, "members disagree on {}", o.session);
                }
                // Utterances in turn order, by the right speakers; nobody both spoke and
                // was skipped.
                for u in &o.utterances {
                    prop_assert_eq!(&o.priority[u.turn as usize], &u.speaker);
                    prop_assert!(!o.skipped.contains(&u.speaker));
                }
                prop_assert!(o.utterances.windows(2).all(|w| w[0].turn < w[1].turn));
                prop_assert_eq!(o.utterances.len() + o.skipped.len(), o.members.len());
            }
        }

        // Nobody is left negotiating once everything has settled.
        for (who, a) in &bus.agents {
            if !a.vanished {
                prop_assert!(!a.neg.is_negotiating(), "{} still negotiating", who);
            }
        }

        // Progress: without one-way links or vanishing, an agent with a peer in range
        // negotiates at least once.
        if s.blocked.iter().all(|(a, b)| a == b) && s.vanish.is_none() {
            for (i, a) in s.agents.iter().enumerate() {
                let near = s.agents.iter().enumerate().any(|(j, b)| {
                    j != i && (a.0 - b.0).hypot(a.1 - b.1) <= 700.0
                });
                if near {
                    prop_assert!(!bus.agent(&name(i)).outcomes.is_empty(), "{} never negotiated", name(i));
                }
            }
        }
    }

    #[test]
    fn runs_repeat_exactly(s in scenario()) {
        prop_assert_eq!(run(&s).trace, run(&s).trace);
    }
}
