//! Whole fleets of in-process agents over real Zenoh sessions on loopback (multicast off,
//! OS-chosen ports), with kinematic bodies and the offline backend.
//!
//! Each test asserts the sessions (members and turn order), the utterances, that every
//! vehicle reaches its goal, and the closest approach of the vehicles: where the test
//! clock's bodies truly stood, swept through each step. (Not the published poses: the
//! observer pairs each vehicle's latest pose with the others' latest, and a pose delivered
//! late is paired with a neighbour's from a later step, a gap that never was.) Timing: the bodies step at 20 Hz on the wall clock, and every wait has a generous
//! limit; nothing asserts on how long something took.

use cape_agent::Method;
use cape_planner::fleet::Fleet;
use cape_protocol::{encode, AgentId, SessionMsg, PROTOCOL_VERSION};
use cape_tests::{fleet_configs, pose_key, within, InProcessFleet, Seen};
use std::time::{Duration, Instant};

/// Generous: an episode takes a few seconds, but each round with a silent member waits
/// out its turn deadline (5 s in lockstep) on the wall clock, and a loaded CI machine runs
/// the rest several times slower. (Below the harness's watchdog, `FLEET_WATCHDOG`.)
const EPISODE: Duration = Duration::from_secs(300);

/// A shipped fleet file with its bodies stepping at 20 Hz, or an inline fleet.
fn fleet(file: &str, agents: Option<&str>) -> Fleet {
    let path = fleet_configs().join(file);
    let mut text = std::fs::read_to_string(&path).expect("fleet file");
    text = text.replace("step_hz = 5 ", "step_hz = 20 ");
    if let Some(agents) = agents {
        let cut = text.find("[[agent]]").expect("agents");
        text.truncate(cut);
        text.push_str(agents);
    }
    Fleet::from_toml_str(&text, file, &fleet_configs()).expect("valid fleet")
}

/// The sessions that were opened, with their members and turn order.
fn opens(seen: &Seen) -> Vec<cape_protocol::SessionOpen> {
    let mut out: Vec<cape_protocol::SessionOpen> = vec![];
    for m in &seen.sessions {
        if let SessionMsg::Open(o) = m {
            if !out.iter().any(|x| x.session == o.session) {
                out.push(o.clone());
            }
        }
    }
    out
}

/// Utterances of one session, in the order they were published.
fn utterances(seen: &Seen, session: &cape_protocol::SessionId) -> Vec<cape_protocol::Utterance> {
    seen.sessions
        .iter()
        .filter_map(|m| match m {
            SessionMsg::Utterance(u) if &u.session == session => Some(u.clone()),
            _ => None,
        })
        .collect()
}

/// Checks every session: members agree, each utterance comes from the member whose turn it
/// is, and no turn is spoken twice. (Arrival order at the observer is not checked: Zenoh
/// orders each publisher's messages, not several publishers' against each other, and a turn
/// skipped at its deadline lets the next speaker go before a late one is heard.)
fn assert_sessions_well_formed(seen: &Seen) {
    for open in opens(seen) {
        let us = utterances(seen, &open.session);
        let mut turns = std::collections::BTreeSet::new();
        for u in &us {
            let speaker = open.turn_order.get(u.turn as usize);
            assert_eq!(
                Some(&u.id),
                speaker,
                "turn {} of {} spoken by {}",
                u.turn,
                open.session,
                u.id
            );
            assert!(
                turns.insert(u.turn),
                "turn {} of {} spoken twice",
                u.turn,
                open.session
            );
            assert!(!u.text.trim().is_empty());
        }
        let mut sorted = open.turn_order.clone();
        sorted.sort();
        assert_eq!(
            sorted, open.members,
            "turn order is a permutation of the members"
        );
    }
}

/// The closest approach of the fleet's vehicles so far (infinite for fewer than two).
fn closest_gap(run: &InProcessFleet) -> f64 {
    let approach = run.closest_approach();
    if let Some(a) = &approach {
        eprintln!(
            "closest approach: {:.1} between {} and {} in step {}",
            a.gap, a.between.0, a.between.1, a.step
        );
    }
    approach.map_or(f64::INFINITY, |a| a.gap)
}

/// The smallest gap between the poses the observer heard: for a peer the test clock does
/// not move (it announces its own poses).
fn heard_gap(seen: &Seen) -> f64 {
    if let Some((g, a, b)) = &seen.min_gap {
        eprintln!("smallest gap heard: {g:.1} between {a} and {b}");
    }
    seen.min_gap.as_ref().map_or(f64::INFINITY, |(g, _, _)| *g)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn head_on_in_an_aisle() {
    let f = fleet("parking_lot_2car.toml", None);
    let separation = f.vehicle.separation;
    let run = InProcessFleet::start(f, &[], Method::Cape).await;
    run.wait_for_goals(&["car_1", "car_2"], EPISODE).await;
    let (sessions, decisions) = run.observer.with(|s| {
        assert_sessions_well_formed(s);
        (opens(s), s.decisions.len())
    });
    let gap = closest_gap(&run);
    let reports = run.stop().await;
    assert!(!sessions.is_empty(), "the two cars negotiated");
    let first = &sessions[0];
    let ids: Vec<&str> = first.members.iter().map(|m| m.as_str()).collect();
    assert_eq!(ids, ["car_1", "car_2"]);
    assert!(gap > 0.0, "vehicles touched: gap {gap}");
    assert!(
        gap >= separation * 0.5,
        "vehicles came within {gap:.1} of each other (separation {separation})"
    );
    assert!(decisions >= 2, "every member logged its decisions");
    for r in reports.values() {
        assert!(r.negotiations >= 1, "{} negotiated", r.id);
        assert_eq!(
            r.drops.total(),
            0,
            "{} dropped nothing: {:?}",
            r.id,
            r.drops
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn crossing_at_an_aisle_end() {
    // car_1 drives east along the north aisle to the exit side; car_2 comes up the east
    // cross aisle towards spot 4: their routes cross where the aisles meet.
    let f = fleet(
        "parking_lot_2car.toml",
        Some(
            "[[agent]]\nid = \"car_1\"\nstart = [2600, 905, 0]\ngoal = \"7\"\n\n\
             [[agent]]\nid = \"car_2\"\nstart = [3645, 2000, -90]\ngoal = \"4\"\n",
        ),
    );
    let run = InProcessFleet::start(f, &[], Method::Cape).await;
    run.wait_for_goals(&["car_1", "car_2"], EPISODE).await;
    let sessions = run.observer.with(|s| {
        assert_sessions_well_formed(s);
        opens(s)
    });
    let gap = closest_gap(&run);
    run.stop().await;
    assert!(!sessions.is_empty(), "the crossing cars negotiated");
    assert!(gap > 0.0, "vehicles touched: gap {gap}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn three_cars() {
    let f = fleet("parking_lot_3car.toml", None);
    let run = InProcessFleet::start(f, &[], Method::Cape).await;
    run.wait_for_goals(&["car_1", "car_2", "car_3"], EPISODE)
        .await;
    run.observer.with(assert_sessions_well_formed);
    let gap = closest_gap(&run);
    run.stop().await;
    assert!(gap > 0.0, "vehicles touched: gap {gap}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_peer_killed_mid_session() {
    // Two cars one behind the other in the north aisle, both driving west, within the
    // trigger radius from the start. The killed car stays where it died (the others plan
    // around its last pose), so it dies behind car_1, not across car_1's way to its goal.
    let f = fleet(
        "parking_lot_2car.toml",
        Some(
            "[[agent]]\nid = \"car_1\"\nstart = [1900, 905, 180]\ngoal = \"1\"\n\n\
             [[agent]]\nid = \"car_2\"\nstart = [2500, 905, 180]\ngoal = \"2\"\n",
        ),
    );
    let mut run = InProcessFleet::start(f, &[], Method::Cape).await;
    // Wait for the first open, then kill car_2 at once: car_1 must finish anyway.
    within("first session", async {
        loop {
            if run.observer.with(|s| !opens(s).is_empty()) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await;
    run.kill("car_2");
    let at_kill = run.observer.with(|s| format!("{:?}", s.latest));
    eprintln!("car_2 killed at step {}; last poses {at_kill}", run.step());
    run.wait_for_goals(&["car_1"], EPISODE).await;
    let sessions = run.observer.with(|s| {
        assert_sessions_well_formed(s);
        opens(s)
    });
    // The killed car stands where it died, in the record as on the lot.
    let gap = closest_gap(&run);
    let reports = run.stop().await;
    assert!(
        sessions
            .iter()
            .any(|o| o.members.iter().any(|m| m.as_str() == "car_2")),
        "car_2 was in a session when it was killed"
    );
    assert!(gap > 0.0, "vehicles touched: gap {gap}");
    assert!(
        reports["car_1"].negotiations >= 1,
        "car_1 finished its round"
    );
    assert!(!reports.contains_key("car_2"), "car_2 was killed");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_peer_that_never_answers() {
    let f = fleet("parking_lot_2car.toml", None);
    let fleet_name = f.name.clone();
    let run = InProcessFleet::start_paused(f, &["car_1"], Method::Cape).await;
    // A silent car_2: alive and announcing a pose near car_1's route, never speaking.
    let mute = cape_tests::open_peer(&run.endpoints).await;
    let fid = cape_protocol::FleetId::new(&fleet_name).expect("fleet");
    let id = AgentId::new("car_2").expect("id");
    let token = within(
        "token",
        mute.liveliness()
            .declare_token(cape_protocol::keys::alive(&fid, &id)),
    )
    .await
    .expect("token");
    let stop = tokio::sync::watch::channel(false);
    let mut stopped = stop.1.clone();
    let key = pose_key(&fleet_name, "car_2");
    let m2 = mute.clone();
    let announcer = tokio::spawn(async move {
        let mut seq = 0;
        while !*stopped.borrow() {
            seq += 1;
            let p = cape_protocol::Pose::new(id.clone(), seq, 2000.0, 1130.0, 180.0).stamped(seq);
            let _ = m2.put(&key, encode(&p)).await;
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_millis(50)) => {}
                _ = stopped.changed() => {}
            }
        }
    });
    run.go().await;
    run.wait_for_goals(&["car_1"], EPISODE).await;
    // The silent peer is not on the test clock: its poses are what there is (and it stands
    // still, so a late one is still where it stood).
    let (sessions, gap, reannounced) = run.observer.with(|s| {
        assert_sessions_well_formed(s);
        (opens(s), heard_gap(s), reannounced_gaps(s, "car_1"))
    });
    let _ = stop.0.send(true);
    let _ = within("announcer", announcer).await;
    // The silent peer leaves before the fleet stops (its session closed while the hub it
    // came through is still up).
    drop(token);
    let _ = within("mute close", mute.close()).await;
    run.stop().await;
    assert!(
        sessions
            .iter()
            .any(|o| o.members.iter().any(|m| m.as_str() == "car_2")),
        "car_1 opened a session with the silent peer"
    );
    assert!(gap > 0.0, "car_1 touched the silent peer: gap {gap}");
    // car_1 held its step through the silent peer's turn (5 s): past its pose barrier, it
    // announced that step's pose again now and then, not every 50 ms.
    assert!(
        reannounced.len() >= 5,
        "car_1 re-announced a held step's pose: {reannounced:?}"
    );
    let quickest = reannounced.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(
        quickest >= 150.0,
        "re-announced past the barrier every {quickest:.0} ms (expected about 250)"
    );
}

/// The gaps, ms, between successive arrivals of `id`'s pose for one and the same step.
fn reannounced_gaps(seen: &Seen, id: &str) -> Vec<f64> {
    let mut last: Option<(u64, Instant)> = None;
    let mut gaps = vec![];
    for (p, at) in seen.poses.iter().zip(&seen.pose_times) {
        if p.id.as_str() != id {
            continue;
        }
        let Some(step) = p.step else { continue };
        if let Some((s, t)) = last {
            if s == step {
                gaps.push(at.duration_since(t).as_secs_f64() * 1000.0);
            }
        }
        last = Some((step, *at));
    }
    gaps
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn hostile_publishers_are_dropped_and_counted() {
    let f = fleet("parking_lot_2car.toml", None);
    let fleet_name = f.name.clone();
    let run = InProcessFleet::start_paused(f, &["car_1"], Method::Cape).await;
    let foreign = cape_tests::open_peer(&run.endpoints).await;
    let key = pose_key(&fleet_name, "intruder");
    let spoof = cape_protocol::Pose::new(AgentId::new("car_9").expect("id"), 1, 1300.0, 905.0, 0.0);
    let mut bad_version = serde_json::to_value(cape_protocol::Pose::new(
        AgentId::new("intruder").expect("id"),
        2,
        1300.0,
        905.0,
        0.0,
    ))
    .expect("json");
    bad_version["v"] = serde_json::json!(PROTOCOL_VERSION + 1);
    let batch: Vec<Vec<u8>> = vec![
        b"{not json".to_vec(),
        bad_version.to_string().into_bytes(),
        vec![b' '; cape_protocol::MAX_MESSAGE_BYTES + 10],
        encode(&spoof),
    ];
    // The foreign node keeps sending, before the start and all through the episode, so
    // the agent meets garbage while it negotiates and drives, and no fixed wait has to
    // guess when the Zenoh routes between the two are complete. Puts block rather than
    // drop when the link is congested: every one that is sent reaches the agent.
    let (stop_tx, mut stop_rx) = tokio::sync::watch::channel(false);
    let sender = {
        let foreign = foreign.clone();
        tokio::spawn(async move {
            let mut batches = 0u32;
            while !*stop_rx.borrow() {
                for payload in &batch {
                    within(
                        "put",
                        foreign
                            .put(&key, payload.clone())
                            .congestion_control(zenoh::qos::CongestionControl::Block),
                    )
                    .await
                    .expect("put");
                }
                batches += 1;
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_millis(100)) => {}
                    _ = stop_rx.changed() => {}
                }
            }
            batches
        })
    };
    run.go().await;
    run.wait_for_goals(&["car_1"], EPISODE).await;
    // Parked at its goal, car_1 keeps listening until stopped: a few more batches.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let _ = stop_tx.send(true);
    let batches = within("hostile sender", sender).await.expect("sender");
    let reports = run.stop().await;
    let d = reports["car_1"].drops;
    eprintln!("{batches} hostile batches sent; car_1 dropped {d:?}");
    assert!(d.malformed >= 3, "{d:?}");
    assert!(d.unknown_version >= 3, "{d:?}");
    assert!(d.oversized >= 3, "{d:?}");
    assert!(d.spoofed >= 3, "{d:?}");
    let _ = within("foreign close", foreign.close()).await;
}
