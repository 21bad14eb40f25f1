//! One negotiator driven by hand: inputs, errors, timers.

#![allow(clippy::unwrap_used)]

mod common;

use cape_negotiation::{
    Action, Config, ConfigError, IgnoreReason, Millis, Negotiator, SubmitError,
};
use cape_protocol::{AgentId, Pose, SessionMsg, SessionOpen, Utterance, PROTOCOL_VERSION};
use common::{id, Bus};

fn pose(who: &AgentId, x: f64, step: u64) -> Pose {
    Pose::new(who.clone(), step, x, 0.0, 0.0).at_step(step)
}

fn utter(from: &str, open: &SessionOpen, turn: u32, text: &str) -> SessionMsg {
    SessionMsg::Utterance(Utterance {
        v: PROTOCOL_VERSION,
        id: id(from),
        seq: 0,
        session: open.session.clone(),
        turn,
        text: text.into(),
    })
}

/// car_2 joined a three-member session opened by car_1 at time 0.
fn joined() -> (Negotiator, SessionOpen) {
    let mut n = Negotiator::new(id("car_2"), Config::default()).unwrap();
    let open = SessionOpen::new(
        id("car_1"),
        0,
        0,
        [id("car_2"), id("car_3")],
        Some(7),
        None,
        2000,
    );
    let acts = n.on_session_message(&SessionMsg::Open(open.clone()), Millis(0));
    assert!(matches!(acts[0], Action::Hold { .. }));
    (n, open)
}

#[test]
fn config_is_validated() {
    let bad = |c: Config| Negotiator::new(id("a"), c).unwrap_err();
    assert!(matches!(
        bad(Config {
            trigger_radius: f64::NAN,
            ..Config::default()
        }),
        ConfigError::TriggerRadius(_)
    ));
    assert!(matches!(
        bad(Config {
            turn_deadline_ms: 0,
            ..Config::default()
        }),
        ConfigError::TurnDeadline { got: 0 }
    ));
    assert!(matches!(
        bad(Config {
            max_members: 1,
            ..Config::default()
        }),
        ConfigError::MaxMembers { got: 1 }
    ));
    let c: Config =
        serde_json::from_str(r#"{"trigger_radius": 500, "cooldown_steps": 5}"#).unwrap();
    assert_eq!(
        (c.trigger_radius, c.cooldown_steps, c.turn_deadline_ms),
        (500.0, 5, 2000)
    );
    assert!(serde_json::from_str::<Config>(r#"{"trigger_raduis": 500}"#).is_err());
}

#[test]
fn idle_agent_has_no_wakeup_and_ignores_ticks() {
    let mut n = Negotiator::new(id("car_1"), Config::default()).unwrap();
    assert_eq!(n.next_wakeup(), None);
    assert!(n.tick(Millis(1_000_000)).is_empty());
    // A peer without our own pose triggers nothing.
    assert!(n
        .on_peer_pose(&pose(&id("car_2"), 10.0, 0), Millis(5))
        .is_empty());
    assert_eq!(n.next_wakeup(), None);
}

#[test]
fn submit_errors() {
    let mut n = Negotiator::new(id("car_2"), Config::default()).unwrap();
    let (_, open) = joined();
    let sid = open.session.clone();
    assert_eq!(
        n.submit_utterance(&sid, 0, "hi", Millis(0))
            .map_err(|r| r.error),
        Err(SubmitError::NotInSession {
            session: sid.clone()
        })
    );

    let (mut n, open) = joined();
    let mine = open.turn_of(&id("car_2")).unwrap();
    assert_eq!(mine, 2, "this arrangement: car_2 speaks last");
    assert_eq!(
        n.submit_utterance(&sid, mine, "too early", Millis(1))
            .map_err(|r| r.error),
        Err(SubmitError::NotYourTurn { current: 0, mine })
    );
    assert_eq!(
        n.submit_utterance(&sid, 0, "not my turn", Millis(1))
            .map_err(|r| r.error),
        Err(SubmitError::NotYourTurn { current: 0, mine })
    );
    // The two earlier turns pass in silence; ours runs until 6000.
    let acts = n.tick(Millis(4000));
    assert!(matches!(&acts[..], [Action::Speak(r)] if r.turn == 2 && r.deadline == Millis(6000)));
    assert!(n
        .submit_utterance(&sid, mine, "in time", Millis(5999))
        .is_ok());

    let (mut n, _) = joined();
    n.tick(Millis(4000));
    // Late: the deadline, processed first, ends the round, so the session is gone too;
    // the round's end comes back with the refusal (a caller that dropped it would wait
    // for a round that already ended).
    let refused = n
        .submit_utterance(&sid, mine, "too late", Millis(6000))
        .unwrap_err();
    assert_eq!(
        refused.error,
        SubmitError::NotInSession {
            session: sid.clone()
        }
    );
    assert!(
        matches!(&refused.actions[..], [.., Action::RoundComplete(o)] if o.session == sid),
        "{:?}",
        refused.actions
    );
    assert!(n.tick(Millis(6001)).is_empty(), "reported once");
}

#[test]
fn speaking_publishes_and_cannot_repeat() {
    let (mut n, open) = joined();
    let mine = open.turn_of(&id("car_2")).unwrap();
    // Hear the turns before ours.
    let mut t = 1;
    for k in 0..mine {
        let who = open.turn_order[k as usize].to_string();
        let acts = n.on_session_message(&utter(&who, &open, k, "after you"), Millis(t));
        t += 1;
        if k + 1 == mine {
            assert!(
                matches!(&acts[..], [Action::Speak(r)] if r.turn == mine && r.heard.len() == mine as usize)
            );
        }
    }
    let long = "é".repeat(5000); // 10000 bytes, cut at a char boundary
    let acts = n
        .submit_utterance(&open.session, mine, &long, Millis(t))
        .unwrap();
    let Action::Publish(SessionMsg::Utterance(u)) = &acts[0] else {
        panic!("{acts:?}")
    };
    assert_eq!(u.turn, mine);
    assert!(u.text.len() <= cape_protocol::MAX_TEXT_BYTES && u.text.chars().all(|c| c == 'é'));
    assert!(matches!(
        n.submit_utterance(&open.session, mine, "again", Millis(t + 1))
            .map_err(|r| r.error),
        Err(SubmitError::Late { .. }) | Err(SubmitError::NotInSession { .. })
    ));
}

/// The session of [`joined`], as seen by `who`. Its turn order is car_3, car_1, car_2.
fn member(who: &str) -> (Negotiator, SessionOpen) {
    let mut n = Negotiator::new(id(who), Config::default()).unwrap();
    let open = SessionOpen::new(
        id("car_1"),
        0,
        0,
        [id("car_2"), id("car_3")],
        Some(7),
        None,
        2000,
    );
    assert_eq!(open.turn_order, [id("car_3"), id("car_1"), id("car_2")]);
    if who == "car_2" {
        n.on_session_message(&SessionMsg::Open(open.clone()), Millis(0));
    }
    (n, open)
}

#[test]
fn a_later_turn_moves_the_round_on_and_a_late_one_is_kept() {
    let (mut n, open) = member("car_2");
    // car_1 (turn 1) speaks before car_3 (turn 0): on car_1's clock turn 0 was over.
    // Turn 0 is skipped and it is car_2's turn.
    let acts = n.on_session_message(&utter("car_1", &open, 1, "second"), Millis(10));
    assert!(matches!(&acts[..], [Action::Speak(r)] if r.turn == 2 && r.heard.len() == 1));
    // car_3's turn-0 utterance arrives late: it is still kept.
    assert!(n
        .on_session_message(&utter("car_3", &open, 0, "first"), Millis(20))
        .is_empty());
    let acts = n
        .submit_utterance(&open.session, 2, "third", Millis(30))
        .unwrap();
    let Some(Action::RoundComplete(o)) = acts.last() else {
        panic!("{acts:?}")
    };
    let texts: Vec<_> = o.utterances.iter().map(|u| u.text.as_str()).collect();
    assert_eq!(texts, ["first", "second", "third"]);
    assert!(o.skipped.is_empty());
}

#[test]
fn catch_up_can_skip_this_agents_own_turn() {
    let (mut n, open) = member("car_3");
    let acts = n.on_session_message(&SessionMsg::Open(open.clone()), Millis(0));
    // car_3 speaks first; it is asked at once.
    assert!(matches!(&acts[..], [Action::Hold { .. }, Action::Speak(r)] if r.turn == 0));
    // car_2 (turn 2) speaks while car_3's backend is still thinking: turns 0 and 1 are over.
    let acts = n.on_session_message(&utter("car_2", &open, 2, "third"), Millis(5));
    let Some(Action::RoundComplete(o)) = acts.last() else {
        panic!("{acts:?}")
    };
    assert_eq!(o.utterances.len(), 1);
    assert_eq!(o.skipped, [id("car_3"), id("car_1")]);
    assert!(matches!(
        n.submit_utterance(&open.session, 0, "too late", Millis(6))
            .map_err(|r| r.error),
        Err(SubmitError::NotInSession { .. })
    ));
}

#[test]
fn the_larger_id_opens_after_the_grace_when_the_smaller_does_not() {
    // car_2 hears car_1, car_1 does not hear car_2 (a one-way pose link).
    let mut bus = Bus::new(
        &Config::default(),
        &[("car_1", 0.0, 0.0), ("car_2", 500.0, 0.0)],
    );
    bus.blocked.insert((id("car_2"), id("car_1")));
    bus.announce_poses();
    bus.run_for(10_000);
    assert_eq!(bus.opens.len(), 1);
    assert_eq!(bus.opens[0].0, Millis(100 + 500));
    assert_eq!(bus.opens[0].1, id("car_2"));
    // car_1 joins on the open even though it never saw car_2's pose.
    assert_eq!(bus.agent("car_1").outcomes.len(), 1);
    bus.assert_outcomes_agree();
}

#[test]
fn invalid_and_echoed_messages() {
    let mut n = Negotiator::new(id("car_2"), Config::default()).unwrap();
    let mut open = SessionOpen::new(id("car_1"), 0, 0, [id("car_2")], Some(1), None, 2000);
    open.turn_order.reverse();
    let acts = n.on_session_message(&SessionMsg::Open(open), Millis(0));
    assert!(matches!(
        &acts[..],
        [Action::Ignored {
            reason: IgnoreReason::InvalidOpen,
            ..
        }]
    ));
    // Our own open echoed back by the transport is ignored.
    let mine = SessionOpen::new(id("car_2"), 0, 0, [id("car_1")], Some(1), None, 2000);
    assert!(n
        .on_session_message(&SessionMsg::Open(mine), Millis(0))
        .is_empty());
    assert!(!n.is_negotiating());
}

#[test]
fn clock_never_goes_backwards() {
    let (mut n, _open) = joined();
    let wake = n.next_wakeup().unwrap();
    assert_eq!(wake, Millis(2000));
    n.tick(Millis(1500));
    // An earlier reading afterwards is treated as 1500: the deadline does not move.
    n.tick(Millis(10));
    assert_eq!(n.next_wakeup(), Some(wake));
}

#[test]
fn the_core_is_sans_io() {
    for (name, src) in [
        ("negotiator.rs", include_str!("../src/negotiator.rs")),
        ("rules.rs", include_str!("../src/rules.rs")),
        ("action.rs", include_str!("../src/action.rs")),
        ("time.rs", include_str!("../src/time.rs")),
        ("config.rs", include_str!("../src/config.rs")),
    ] {
        for banned in [
            "std::thread",
            "std::net",
            "std::time",
            "sleep(",
            "Instant::now",
            "SystemTime",
            "tokio",
            "zenoh",
            "HashMap",
            "rand::",
        ] {
            assert!(!src.contains(banned), "{name} mentions {banned}");
        }
    }
    // The planner is a dependency on purpose (goal inference and the offline synthesizer
    // plan); the network and the clock are not.
    let manifest = include_str!("../Cargo.toml");
    for banned in ["zenoh", "tokio", "reqwest", "rand"] {
        assert!(!manifest.contains(banned), "Cargo.toml depends on {banned}");
    }
}

#[test]
fn a_steps_poses_at_once_open_one_session_with_the_whole_group() {
    // car_1 at 0; at step 5 car_2 comes within 700 and car_3 within 700 of car_2. Fed one
    // by one, car_1 would judge the trigger on a half-updated view; fed at once, the group
    // is the step's.
    let cfg = Config {
        settle_ms: 0,
        ..Config::default()
    };
    let mut n = Negotiator::new(id("car_1"), cfg).unwrap();
    let far = n.on_step_poses(
        &pose(&id("car_1"), 0.0, 4),
        [
            &pose(&id("car_2"), 900.0, 4),
            &pose(&id("car_3"), 1600.0, 4),
        ],
        [],
        None,
        Millis(0),
    );
    assert!(far.is_empty(), "{far:?}");
    let acts = n.on_step_poses(
        &pose(&id("car_1"), 0.0, 5),
        [
            &pose(&id("car_2"), 600.0, 5),
            &pose(&id("car_3"), 1200.0, 5),
        ],
        [],
        None,
        Millis(10),
    );
    let open = acts
        .iter()
        .find_map(|a| match a {
            Action::Publish(SessionMsg::Open(o)) => Some(o.clone()),
            _ => None,
        })
        .expect("car_1, the smaller id of the trigger pair, opens");
    assert_eq!(open.members, vec![id("car_1"), id("car_2"), id("car_3")]);
    assert_eq!(open.step, Some(5));
}

#[test]
fn a_peer_gone_with_the_steps_poses_is_not_grouped() {
    let cfg = Config {
        settle_ms: 0,
        ..Config::default()
    };
    let mut n = Negotiator::new(id("car_1"), cfg).unwrap();
    let car_2 = pose(&id("car_2"), 600.0, 5);
    let acts = n.on_step_poses(
        &pose(&id("car_1"), 0.0, 5),
        [&car_2],
        [&id("car_2")],
        None,
        Millis(0),
    );
    assert!(
        acts.is_empty(),
        "car_2 left this step: nobody to negotiate with: {acts:?}"
    );
}

#[test]
fn a_steps_poses_count_the_step_before() {
    let mut n = Negotiator::new(id("car_1"), Config::default()).unwrap();
    let far = pose(&id("car_2"), 5000.0, 1);
    n.on_step_poses(&pose(&id("car_1"), 0.0, 1), [&far], [], None, Millis(0));
    assert_eq!(n.hold_streak(), 0, "no step passed yet");
    for step in 2..5 {
        let far = pose(&id("car_2"), 5000.0, step);
        n.on_step_poses(
            &pose(&id("car_1"), 0.0, step),
            [&far],
            [],
            Some(true),
            Millis(step * 100),
        );
    }
    assert_eq!(n.hold_streak(), 3);
    let far = pose(&id("car_2"), 5000.0, 5);
    n.on_step_poses(
        &pose(&id("car_1"), 0.0, 5),
        [&far],
        [],
        Some(false),
        Millis(500),
    );
    assert_eq!(n.hold_streak(), 0, "a step that moved ends the streak");
}

#[test]
fn a_parked_smaller_id_is_not_waited_for_as_the_opener() {
    // In lockstep car_2 meets car_1, whose pose is of an earlier step: car_1 is parked and
    // no longer ticked, so it opens at no barrier. car_2 opens at once rather than waiting
    // out the open grace for it.
    let cfg = Config {
        settle_ms: 0,
        open_grace_ms: 10_000,
        ..Config::default()
    };
    let mut n = Negotiator::new(id("car_2"), cfg.clone()).unwrap();
    let parked = pose(&id("car_1"), 0.0, 40);
    let acts = n.on_step_poses(
        &pose(&id("car_2"), 500.0, 50),
        [&parked],
        [],
        None,
        Millis(0),
    );
    assert!(
        matches!(&acts[..], [Action::Publish(SessionMsg::Open(o)), ..] if o.id == id("car_2")),
        "{acts:?}"
    );

    // The same meeting with car_1 stepping too: car_1 (the smaller id) is the opener, so
    // car_2 waits for it, up to the grace.
    let mut n = Negotiator::new(id("car_2"), cfg).unwrap();
    let stepping = pose(&id("car_1"), 0.0, 50);
    let acts = n.on_step_poses(
        &pose(&id("car_2"), 500.0, 50),
        [&stepping],
        [],
        None,
        Millis(0),
    );
    assert!(acts.is_empty(), "{acts:?}");
    assert!(n.awaiting_open());
    assert_eq!(n.next_wakeup(), Some(Millis(10_000)));
}
