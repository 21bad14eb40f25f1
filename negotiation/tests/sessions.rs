//! Several negotiators on an in-memory bus under a fake clock: the properties of design §7.

#![allow(clippy::unwrap_used)]

mod common;

use cape_negotiation::{AbandonReason, Action, Config, IgnoreReason, Millis, Negotiator};
use cape_protocol::{session, SessionMsg, Utterance, PROTOCOL_VERSION};
use common::{id, Bus};

fn cfg() -> Config {
    Config::default()
}

#[test]
fn two_agents_negotiate_once_and_agree() {
    let mut bus = Bus::new(&cfg(), &[("car_1", 0.0, 0.0), ("car_2", 500.0, 0.0)]);
    bus.announce_poses();
    bus.run_for(10_000);

    // Exactly one open, by the smaller id, after the settle delay.
    assert_eq!(bus.opens.len(), 1, "{:#?}", bus.trace);
    let (t, opener, sid) = bus.opens[0].clone();
    assert_eq!((t, opener), (Millis(100), id("car_1")));

    for name in ["car_1", "car_2"] {
        let a = bus.agent(name);
        assert_eq!(a.outcomes.len(), 1, "{name}");
        let o = &a.outcomes[0].1;
        assert_eq!(o.session, sid);
        assert_eq!(o.members, [id("car_1"), id("car_2")]);
        assert_eq!(o.priority, session::turn_order(&o.members, 0));
        assert_eq!(o.utterances.len(), 2);
        assert!(o.skipped.is_empty());
        // Utterances in turn order, each by its turn's speaker.
        for (k, u) in o.utterances.iter().enumerate() {
            assert_eq!(u.turn as usize, k);
            assert_eq!(u.speaker, o.priority[k]);
        }
        assert!(!a.neg.is_negotiating());
        let peer = if name == "car_1" { "car_2" } else { "car_1" };
        assert_eq!(a.neg.cooldown_with(&id(peer)), 3);
        assert_eq!(a.neg.sessions_with(&id(peer)), 1);
    }
    bus.assert_outcomes_agree();
    // Two replies of 10 ms each after the open at 100 ms.
    assert_eq!(bus.agent("car_1").outcomes[0].0, Millis(120));
}

#[test]
fn agents_out_of_range_never_negotiate() {
    let mut bus = Bus::new(&cfg(), &[("car_1", 0.0, 0.0), ("car_2", 700.5, 0.0)]);
    for _ in 0..5 {
        bus.announce_poses();
        bus.run_for(1000);
        bus.execution_step(|_| false);
    }
    assert!(bus.opens.is_empty());
    assert!(bus.agent("car_1").neg.next_wakeup().is_none());
}

#[test]
fn three_agents_in_a_chain_form_one_group() {
    // car_1 - car_2 - car_3: car_1 and car_3 are 1200 apart, linked through car_2.
    let mut bus = Bus::new(
        &cfg(),
        &[
            ("car_1", 0.0, 0.0),
            ("car_2", 600.0, 0.0),
            ("car_3", 1200.0, 0.0),
        ],
    );
    bus.announce_poses();
    bus.run_for(10_000);

    // car_1 (pair 1-2) and car_2 (pair 2-3) both open, for the same group at the same
    // step: the same session id, hence one session.
    let openers: Vec<_> = bus.opens.iter().map(|o| o.1.clone()).collect();
    assert_eq!(openers, [id("car_1"), id("car_2")]);
    assert_eq!(bus.opens[0].2, bus.opens[1].2);
    assert_eq!(bus.completed_sessions().len(), 1);
    for name in ["car_1", "car_2", "car_3"] {
        let o = &bus.agent(name).outcomes[0].1;
        assert_eq!(o.members, [id("car_1"), id("car_2"), id("car_3")]);
        assert_eq!(o.utterances.len(), 3);
    }
    bus.assert_outcomes_agree();
}

#[test]
fn a_silent_member_is_skipped_at_its_deadline() {
    let mut bus = Bus::new(
        &cfg(),
        &[
            ("car_1", 0.0, 0.0),
            ("car_2", 300.0, 0.0),
            ("car_3", 0.0, 300.0),
        ],
    );
    bus.agent_mut("car_3").reply_ms = None;
    bus.announce_poses();
    bus.run_for(20_000);

    bus.assert_outcomes_agree();
    let (done, o) = bus.agent("car_1").outcomes[0].clone();
    assert_eq!(o.skipped, [id("car_3")]);
    assert_eq!(o.utterances.len(), 2);
    assert!(o.utterances.iter().all(|u| u.speaker != id("car_3")));
    // The silent turn costs exactly one deadline; the two others 10 ms each.
    assert_eq!(done, Millis(100 + 2000 + 20));
    // Within members × turn deadline of the open.
    assert!(done.since(Millis(100)) <= 3 * 2000);
}

#[test]
fn a_slow_speaker_is_late_and_skipped() {
    let mut bus = Bus::new(&cfg(), &[("car_1", 0.0, 0.0), ("car_2", 300.0, 0.0)]);
    bus.agent_mut("car_1").reply_ms = Some(2500);
    bus.agent_mut("car_2").reply_ms = Some(2500);
    bus.announce_poses();
    bus.run_for(20_000);
    bus.assert_outcomes_agree();
    let o = &bus.agent("car_1").outcomes[0].1;
    assert_eq!(o.skipped.len(), 2);
    assert!(o.utterances.is_empty());
    assert_eq!(
        bus.agent("car_1").late_submits + bus.agent("car_2").late_submits,
        2
    );
    // Nothing but the open and the completion close went out.
    assert!(!bus.trace.iter().any(|l| l.contains("Publish(Utterance")));
}

#[test]
fn a_vanished_member_is_skipped_at_once() {
    let mut bus = Bus::new(
        &cfg(),
        &[
            ("car_1", 0.0, 0.0),
            ("car_2", 300.0, 0.0),
            ("car_3", 0.0, 300.0),
        ],
    );
    for a in ["car_1", "car_2", "car_3"] {
        bus.agent_mut(a).reply_ms = Some(500);
    }
    bus.announce_poses();
    bus.run_for(150); // the session is open, nobody has spoken yet
    let sid = bus.agent("car_1").neg.session().unwrap().session.clone();
    bus.vanish("car_3");
    bus.run_for(10_000);

    bus.assert_outcomes_agree();
    let (done, o) = bus.agent("car_1").outcomes[0].clone();
    assert_eq!(o.session, sid);
    assert_eq!(o.skipped, [id("car_3")]);
    assert_eq!(o.utterances.len(), 2);
    // car_3 speaks first in this group: its turn ends when it vanishes at 150 ms, then two
    // 500 ms replies; no deadline is waited for.
    assert_eq!(o.priority[0], id("car_3"));
    assert_eq!(done, Millis(150 + 500 + 500));
    assert!(bus.agent("car_3").outcomes.is_empty());
}

#[test]
fn simultaneous_triggers_with_equal_views_are_one_session() {
    // A chain of four: every adjacent pair triggers; car_1, car_2 and car_3 all open.
    let mut bus = Bus::new(
        &cfg(),
        &[
            ("car_1", 0.0, 0.0),
            ("car_2", 600.0, 0.0),
            ("car_3", 1200.0, 0.0),
            ("car_4", 1800.0, 0.0),
        ],
    );
    bus.announce_poses();
    bus.run_for(20_000);
    assert_eq!(bus.opens.len(), 3);
    assert_eq!(bus.completed_sessions().len(), 1);
    for a in bus.agents.values() {
        assert_eq!(a.outcomes.len(), 1);
        assert_eq!(a.outcomes[0].1.members.len(), 4);
        assert!(a.abandoned.is_empty());
    }
    bus.assert_outcomes_agree();
}

fn overlapping_views() -> Bus {
    // The same chain, but car_1 and car_2 do not hear car_4: they open for {1,2,3} while
    // car_3 opens for {1,2,3,4}. Two different sessions share members.
    let mut bus = Bus::new(
        &cfg(),
        &[
            ("car_1", 0.0, 0.0),
            ("car_2", 600.0, 0.0),
            ("car_3", 1200.0, 0.0),
            ("car_4", 1800.0, 0.0),
        ],
    );
    bus.blocked.insert((id("car_4"), id("car_1")));
    bus.blocked.insert((id("car_4"), id("car_2")));
    bus.announce_poses();
    bus.run_for(20_000);
    bus
}

#[test]
fn overlapping_triggers_resolve_to_one_winner() {
    let bus = overlapping_views();
    let ids: std::collections::BTreeSet<_> = bus.opens.iter().map(|o| o.2.clone()).collect();
    assert_eq!(ids.len(), 2, "two different sessions were opened");
    let winner = ids.iter().next().unwrap().clone(); // equal rounds: the smaller id wins
    let loser = ids.iter().nth(1).unwrap().clone();

    // Every member of the winner completed it and only it; nobody completed the loser.
    assert_eq!(bus.completed_sessions(), [winner.clone()].into());
    bus.assert_outcomes_agree();
    let members = bus.agent("car_3").outcomes[0].1.members.clone();
    // Here the winner is car_1's {1,2,3}: car_3, which had opened {1,2,3,4}, left its own
    // session for it, and car_4 abandoned it on car_3's close.
    assert_eq!(members, [id("car_1"), id("car_2"), id("car_3")]);
    assert_eq!(bus.agent("car_3").abandoned, std::slice::from_ref(&loser));
    for m in &members {
        let a = &bus.agents[m];
        assert_eq!(a.outcomes.len(), 1, "{m}");
        assert_eq!(a.outcomes[0].1.session, winner);
    }
    // Whoever was in the loser and not the winner abandoned it as superseded.
    for (name, a) in &bus.agents {
        if !members.contains(name) {
            assert!(a.outcomes.is_empty());
            assert_eq!(a.abandoned, std::slice::from_ref(&loser), "{name}");
        }
    }
}

#[test]
fn runs_are_deterministic() {
    let a = overlapping_views();
    let b = overlapping_views();
    assert_eq!(a.trace, b.trace);
    assert!(a.trace.len() > 20);
}

#[test]
fn the_loser_retries_after_the_winner() {
    let mut bus = overlapping_views();
    // Whoever was left out negotiates once the winner is over and a new step is taken.
    bus.blocked.clear();
    for _ in 0..4 {
        bus.execution_step(|_| true);
        bus.run_for(20_000);
    }
    for (name, a) in &bus.agents {
        assert!(!a.outcomes.is_empty(), "{name} never completed a round");
    }
    bus.assert_outcomes_agree();
}

#[test]
fn cooldown_blocks_the_same_members_for_three_steps() {
    let mut bus = Bus::new(&cfg(), &[("car_1", 0.0, 0.0), ("car_2", 500.0, 0.0)]);
    bus.announce_poses();
    bus.run_for(10_000);
    assert_eq!(bus.opens.len(), 1);

    let mut opened_at_step = Vec::new();
    for _ in 0..9 {
        let before = bus.opens.len();
        bus.execution_step(|_| false);
        bus.run_for(10_000);
        if bus.opens.len() > before {
            opened_at_step.push(bus.step);
        }
    }
    // Sessions at steps 0, 3, 6, 9: three execution steps of cooldown after each.
    assert_eq!(opened_at_step, [3, 6, 9]);
    assert_eq!(bus.agent("car_1").outcomes.len(), 4);
    bus.assert_outcomes_agree();
}

#[test]
fn cooldown_is_per_pair() {
    let mut bus = Bus::new(
        &cfg(),
        &[
            ("car_1", 0.0, 0.0),
            ("car_2", 500.0, 0.0),
            ("car_3", 5000.0, 0.0),
        ],
    );
    bus.announce_poses();
    bus.run_for(10_000);
    assert_eq!(bus.opens.len(), 1);
    // car_3 arrives next to car_2 while car_1 and car_2 are cooling down: the pair 2-3
    // triggers, and the group is everyone linked, car_1 included.
    bus.agent_mut("car_3").x = 1000.0;
    bus.execution_step(|_| false);
    bus.run_for(10_000);
    assert_eq!(bus.opens.len(), 2);
    assert_eq!(bus.opens[1].1, id("car_2"));
    let o = &bus.agent("car_3").outcomes[0].1;
    assert_eq!(o.members, [id("car_1"), id("car_2"), id("car_3")]);
    bus.assert_outcomes_agree();
}

/// A pair that deadlocks under a fixed priority: the agent that has priority in round 0 is
/// physically blocked by the other, which yields to it. Both hold, every step.
fn deadlock_pair(max_hold_steps: u32, steps: usize) -> (Bus, Vec<usize>) {
    let cfg = Config {
        max_hold_steps,
        ..Config::default()
    };
    let mut bus = Bus::new(&cfg, &[("car_1", 0.0, 0.0), ("car_2", 400.0, 0.0)]);
    bus.announce_poses();
    bus.run_for(10_000);
    let first = bus.agent("car_1").outcomes[0].1.priority[0].clone();
    let mut moved_at = Vec::new();
    for k in 0..steps {
        // The priority of the latest round decides: it goes, the other yields.
        let latest = bus.agent("car_1").outcomes.last().unwrap().1.clone();
        let goes = latest.priority[0].clone();
        let moves = goes != first; // `first` is blocked; the other can go
        let blocked_first = first.clone();
        let held = move |a: &cape_protocol::AgentId| !(moves && *a == goes && *a != blocked_first);
        if moves {
            moved_at.push(k);
        }
        bus.execution_step(held);
        bus.run_for(10_000);
    }
    bus.assert_outcomes_agree();
    (bus, moved_at)
}

#[test]
fn without_liveness_a_pair_deadlocks() {
    let (bus, moved) = deadlock_pair(0, 40);
    assert!(moved.is_empty());
    // Every round keeps the same priority.
    let o = &bus.agent("car_1").outcomes;
    assert!(o.len() > 10);
    assert!(o
        .iter()
        .all(|(_, x)| x.priority == o[0].1.priority && x.round == 0 && !x.rotated));
}

#[test]
fn liveness_rotates_the_priority_and_breaks_the_deadlock() {
    let (bus, moved) = deadlock_pair(5, 40);
    let o = &bus.agent("car_1").outcomes;
    // Held since step 0, sessions every 3 steps (0, 3, 6): at step 6 the hold streak has
    // reached 5, the cooldown is over, and the round is raised: the priority rotates.
    let first_rotation = o
        .iter()
        .find(|(_, o)| o.rotated)
        .map(|(_, o)| o.clone())
        .unwrap();
    assert_eq!(first_rotation.step, Some(6));
    assert_eq!(first_rotation.round, 1);
    assert_ne!(first_rotation.priority, o[0].1.priority);
    assert_eq!(moved.first(), Some(&6));
    // The rule is applied by whoever holds: once the yielding agent has waited 5 steps it
    // gets the priority back. So progress comes in windows, and no stretch without
    // movement is longer than the hold limit plus the cooldown: nobody waits forever.
    let gaps: Vec<usize> = moved.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(gaps.iter().all(|&g| g <= 5 + 3), "{moved:?}");
    assert!(moved.len() >= 15, "{moved:?}");
    // Each rotation raises the round by exactly one, and between rotations the priority
    // stays put.
    for w in o.windows(2) {
        let (a, b) = (&w[0].1, &w[1].1);
        assert!(b.round == a.round || b.round == a.round + 1);
        assert_eq!(b.rotated, b.round > a.round);
        if b.round == a.round {
            assert_eq!(a.priority, b.priority);
        }
    }
}

#[test]
fn wrong_speaker_and_foreign_closes_are_ignored() {
    let mut bus = Bus::new(&cfg(), &[("car_1", 0.0, 0.0), ("car_2", 500.0, 0.0)]);
    bus.agent_mut("car_1").reply_ms = Some(1000);
    bus.agent_mut("car_2").reply_ms = Some(1000);
    bus.announce_poses();
    bus.run_for(150);
    let open = bus.agent("car_1").neg.session().unwrap().clone();
    let second = open.turn_order[1].clone();
    // The second speaker tries to speak in the first turn.
    let fake = SessionMsg::Utterance(Utterance {
        v: PROTOCOL_VERSION,
        id: second.clone(),
        seq: 99,
        session: open.session.clone(),
        turn: 0,
        text: "I go first, obviously.".into(),
    });
    let first = open.turn_order[0].clone();
    let acts = bus
        .agents
        .get_mut(&first)
        .unwrap()
        .neg
        .on_session_message(&fake, bus.now);
    assert!(acts.iter().any(|a| matches!(
        a,
        Action::Ignored {
            reason: IgnoreReason::WrongSpeaker,
            ..
        }
    )));
    bus.run_for(10_000);
    let o = &bus.agent("car_1").outcomes[0].1;
    assert!(o.utterances.iter().all(|u| !u.text.contains("obviously")));
    bus.assert_outcomes_agree();
}

#[test]
fn close_before_open_and_late_traffic_are_harmless() {
    let c = Config::default();
    let me = id("car_2");
    let mut n = Negotiator::new(me.clone(), c).unwrap();
    let open =
        cape_protocol::SessionOpen::new(id("car_1"), 0, 0, [me.clone()], Some(1), None, 2000);
    let close = SessionMsg::Close(cape_protocol::SessionClose {
        v: PROTOCOL_VERSION,
        id: id("car_1"),
        seq: 1,
        session: open.session.clone(),
        reason: cape_protocol::CloseReason::Superseded,
        detail: None,
    });
    assert!(n.on_session_message(&close, Millis(0)).is_empty());
    // The open arriving after its close is ignored: nothing to hold for.
    assert!(n
        .on_session_message(&SessionMsg::Open(open), Millis(1))
        .is_empty());
    assert!(!n.is_negotiating());
}

#[test]
fn a_superseding_close_from_a_member_abandons_the_session() {
    let mut n = Negotiator::new(id("car_2"), Config::default()).unwrap();
    let open =
        cape_protocol::SessionOpen::new(id("car_1"), 0, 0, [id("car_2")], Some(1), None, 2000);
    let acts = n.on_session_message(&SessionMsg::Open(open.clone()), Millis(0));
    assert!(matches!(acts[0], Action::Hold { .. }));
    let close = SessionMsg::Close(cape_protocol::SessionClose {
        v: PROTOCOL_VERSION,
        id: id("car_1"),
        seq: 1,
        session: open.session.clone(),
        reason: cape_protocol::CloseReason::Superseded,
        detail: None,
    });
    let acts = n.on_session_message(&close, Millis(5));
    assert!(matches!(
        &acts[0],
        Action::SessionAbandoned {
            reason: AbandonReason::Closed { .. },
            ..
        }
    ));
    assert!(!n.is_negotiating());
}

#[test]
fn a_liveness_open_beats_an_ordinary_one_made_at_the_same_time() {
    let cfg = Config {
        max_hold_steps: 4,
        ..Config::default()
    };
    let mut bus = Bus::new(&cfg, &[("car_1", 0.0, 0.0), ("car_2", 400.0, 0.0)]);
    bus.announce_poses();
    bus.run_for(10_000);
    let p0 = bus.agent("car_1").outcomes[0].1.priority.clone();
    // car_2 holds every step, car_1 never does. At step 3 the cooldown is over: car_1
    // (smaller id) opens an ordinary round-0 session, car_2 (held 3 < 4) does nothing.
    // At step 6 car_2 has held 6 >= 4 steps: both open at the same instant, car_1 with
    // round 0 and car_2 with round 1.
    for _ in 0..6 {
        bus.execution_step(|a| *a == id("car_2"));
        bus.run_for(10_000);
    }
    let last_two: Vec<_> = bus.opens.iter().rev().take(2).cloned().collect();
    assert_eq!(last_two.len(), 2);
    assert_eq!(last_two[0].0, last_two[1].0, "opened at the same instant");
    let outcomes = &bus.agent("car_1").outcomes;
    let last = &outcomes.last().unwrap().1;
    assert_eq!(last.round, 1, "the raised round won");
    assert!(last.rotated);
    assert_ne!(last.priority, p0);
    assert_eq!(
        bus.agent("car_1").abandoned.len(),
        1,
        "car_1 left its own open"
    );
    assert_eq!(bus.agent("car_2").outcomes.last().unwrap().1, *last);
    assert_eq!(
        bus.agent("car_2").neg.hold_streak(),
        0,
        "a rotation resets the streak"
    );
    bus.assert_outcomes_agree();
}

#[test]
fn members_of_a_running_session_are_busy_for_others() {
    let mut bus = Bus::new(
        &cfg(),
        &[
            ("car_1", 0.0, 0.0),
            ("car_2", 500.0, 0.0),
            ("car_3", 5000.0, 0.0),
        ],
    );
    for a in ["car_1", "car_2"] {
        bus.agent_mut(a).reply_ms = Some(1000);
    }
    bus.announce_poses();
    bus.run_for(300);
    assert_eq!(bus.opens.len(), 1);
    // car_3 pulls up next to car_2 in the middle of the session.
    bus.agent_mut("car_3").x = 1000.0;
    bus.announce_poses();
    bus.run_for(1500);
    assert_eq!(bus.opens.len(), 1, "nobody opens with a busy agent");
    bus.run_for(10_000);
    // Once it is over car_2 (2 < 3, and no cooldown with car_3) opens for the whole group.
    assert_eq!(bus.opens.len(), 2);
    let (t_open, opener, sid) = bus.opens[1].clone();
    assert_eq!(opener, id("car_2"));
    let first_done = bus.agent("car_1").outcomes[0].0;
    assert_eq!(t_open, first_done + 100, "after the settle delay");
    let o = &bus.agent("car_3").outcomes[0].1;
    assert_eq!(o.session, sid);
    assert_eq!(o.members, [id("car_1"), id("car_2"), id("car_3")]);
    bus.assert_outcomes_agree();
}

#[test]
fn an_aborting_member_is_skipped_and_the_rest_finish() {
    let mut bus = Bus::new(
        &cfg(),
        &[
            ("car_1", 0.0, 0.0),
            ("car_2", 300.0, 0.0),
            ("car_3", 0.0, 300.0),
        ],
    );
    for a in ["car_1", "car_2", "car_3"] {
        bus.agent_mut(a).reply_ms = Some(400);
    }
    bus.announce_poses();
    bus.run_for(150);
    let acts = bus.agent_mut("car_1").neg.abort(Millis(150));
    assert!(matches!(
        &acts[1],
        Action::SessionAbandoned {
            reason: AbandonReason::Aborted,
            ..
        }
    ));
    let who = id("car_1");
    bus.handle(&who, acts);
    bus.deliver();
    // car_1 stays out: the others are busy until their session ends.
    bus.run_for(10_000);
    assert!(bus.agent("car_1").outcomes.is_empty());
    let o = bus.agent("car_2").outcomes[0].1.clone();
    assert_eq!(o.skipped, [id("car_1")]);
    assert_eq!(o.utterances.len(), 2);
    // Once it is over, car_1 is triggered again, but the same group at the same step and
    // round would be the same session id, which has ended: it waits for the next step.
    assert_eq!(bus.opens.len(), 2);
    bus.execution_step(|_| true);
    bus.run_for(10_000);
    assert_eq!(bus.opens.len(), 3);
    assert_eq!(bus.opens[2].1, id("car_1"));
    let again = &bus.agent("car_1").outcomes[0].1;
    assert_eq!(again.step, Some(1));
    assert_eq!(again.members, o.members);
    bus.assert_outcomes_agree();
}
