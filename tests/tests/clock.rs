//! Clock exchanges between live agents (`cape/<fleet>/agent/<id>/clock`): a live agent pings
//! its peers about once a second and answers every ping at once, echoing the pinger's own
//! reading and adding its pose clock's; what it cannot use is dropped and counted, never
//! answered. A stand-in peer on its own Zenoh session plays the other side.

#![allow(clippy::unwrap_used)] // test code

use cape_agent::{run_agent, AgentOptions, BodyKind, Method};
use cape_planner::fleet::Fleet;
use cape_protocol::{decode, encode, keys, AgentId, ClockSync, FleetId};
use cape_tests::{fleet_configs, open_hub, open_peer, within};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

fn one_car_fleet() -> Fleet {
    let path = fleet_configs().join("parking_lot_2car.toml");
    let mut text = std::fs::read_to_string(&path).unwrap();
    let cut = text.find("[[agent]]").unwrap();
    text.truncate(cut);
    text.push_str("[[agent]]\nid = \"car_1\"\nstart = [1200, 905, 0]\ngoal = \"4\"\n");
    Fleet::from_toml_str(&text, "one car", &fleet_configs()).unwrap()
}

/// car_1 of `fleet`, live on a kinematic body, on `session`, until `stop` turns true.
fn spawn_live_car_1(
    fleet: &Arc<Fleet>,
    session: zenoh::Session,
    mut stop: tokio::sync::watch::Receiver<bool>,
) -> tokio::task::JoinHandle<Result<cape_agent::AgentReport, cape_agent::AgentError>> {
    let opts = AgentOptions {
        fleet: fleet.clone(),
        id: AgentId::new("car_1").unwrap(),
        body: BodyKind::Kinematic,
        method: Method::Cape,
        languages: None,
        seed: 0,
        clock: None,
        robot_keys: None,
    };
    tokio::spawn(run_agent(opts, session, async move {
        let _ = stop.wait_for(|s| *s).await;
    }))
}

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_millis() as u64
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_live_agent_pings_its_peers_and_answers_their_pings() {
    cape_tests::init_logging();
    let fleet = Arc::new(one_car_fleet());
    let fleet_id = FleetId::new(&fleet.name).unwrap();
    let (hub, endpoints) = open_hub().await;

    // The stand-in peer records whatever the agent puts on its clock key.
    let peer = open_peer(&endpoints).await;
    let heard: Arc<Mutex<Vec<(Instant, ClockSync)>>> = Arc::default();
    let h = heard.clone();
    let car_1 = AgentId::new("car_1").unwrap();
    let _sub = peer
        .declare_subscriber(keys::clock(&fleet_id, &car_1))
        .callback(move |sample| {
            let m: ClockSync = decode(&sample.payload().to_bytes(), Some("car_1")).unwrap();
            h.lock().unwrap().push((Instant::now(), m));
        })
        .await
        .unwrap();

    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let agent = spawn_live_car_1(&fleet, open_peer(&endpoints).await, stop_rx.clone());

    // Its own pings: about one a second, unanswering, stamped on its pose clock.
    within("three pings", async {
        while heard
            .lock()
            .unwrap()
            .iter()
            .filter(|(_, m)| m.echo.is_none())
            .count()
            < 3
        {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    {
        let pings: Vec<(Instant, ClockSync)> = heard
            .lock()
            .unwrap()
            .iter()
            .filter(|(_, m)| m.echo.is_none())
            .cloned()
            .collect();
        for w in pings.windows(2) {
            let gap = w[1].0 - w[0].0;
            assert!(
                gap >= Duration::from_millis(700) && gap <= Duration::from_millis(1_500),
                "pings {gap:?} apart"
            );
            assert!(w[1].1.seq > w[0].1.seq && w[1].1.ping_ms > w[0].1.ping_ms);
        }
        let stamp = pings[pings.len() - 1].1.stamp_ms;
        assert!(
            unix_ms().abs_diff(stamp) < 5_000,
            "stamp {stamp} is not its clock"
        );
    }

    // Garbage and a spoofed ping on the stand-in's key: dropped, never answered.
    let tester = AgentId::new("tester").unwrap();
    let my_key = keys::clock(&fleet_id, &tester);
    peer.put(
        &my_key,
        b"{\"v\":1,\"id\":\"tester\",\"ping_ms\":\"soon\"}".to_vec(),
    )
    .await
    .unwrap();
    let spoofed = ClockSync::ping(AgentId::new("car_9").unwrap(), 1, 111, unix_ms());
    peer.put(&my_key, encode(&spoofed)).await.unwrap();
    // An answer meant for someone else: not answered either.
    let elsewhere = ClockSync::ping(tester.clone(), 2, 222, unix_ms())
        .answering(AgentId::new("car_7").unwrap(), 5);
    peer.put(&my_key, encode(&elsewhere)).await.unwrap();

    // A real ping: answered at once, echoing my reading, with the agent's pose clock.
    let sent = Instant::now();
    let before = unix_ms();
    let ping = ClockSync::ping(tester.clone(), 3, 987_654, before);
    peer.put(&my_key, encode(&ping)).await.unwrap();
    let answer = within("the answer", async {
        loop {
            let found = heard
                .lock()
                .unwrap()
                .iter()
                .find(|(_, m)| m.echo.as_ref().is_some_and(|e| e.to == tester))
                .cloned();
            if let Some(a) = found {
                return a;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await;
    let after = unix_ms();
    let echo = answer.1.echo.clone().unwrap();
    assert_eq!(echo.ping_ms, 987_654, "{answer:?}");
    assert!(
        (before..=after).contains(&answer.1.stamp_ms),
        "answer stamped {} outside [{before}, {after}]",
        answer.1.stamp_ms
    );
    assert!(
        answer.0 - sent < Duration::from_millis(500),
        "answered after {:?}",
        answer.0 - sent
    );
    // Nothing but that one answer went to anyone.
    let answers: Vec<ClockSync> = heard
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, m)| m.echo.is_some())
        .map(|(_, m)| m.clone())
        .collect();
    assert_eq!(answers.len(), 1, "{answers:?}");

    let _ = stop_tx.send(true);
    let report = within("agent stop", agent).await.unwrap().unwrap();
    assert!(report.drops.malformed >= 1, "{:?}", report.drops);
    assert!(report.drops.spoofed >= 1, "{:?}", report.drops);
    let _ = within("peer close", peer.close()).await;
    let _ = within("hub close", hub.close()).await;
}

/// A live agent whose session is a client and loses its router holds until a router is
/// back: it can no longer hear its peers, and they, which lose it too, soon take it for
/// stopped where they last saw it. Then it goes on and parks.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_live_client_cut_off_from_its_router_holds_until_it_is_back() {
    cape_tests::init_logging();
    let fleet = Arc::new(one_car_fleet());
    let router_config = |listen: &str| {
        cape_agent::zenoh_config::parse(
            &format!(
                r#"{{ mode: "router", listen: {{ endpoints: ["{listen}"] }},
                      scouting: {{ multicast: {{ enabled: false }} }} }}"#
            ),
            "test router",
        )
        .unwrap()
    };
    let router = within(
        "open the router",
        zenoh::open(router_config("tcp/127.0.0.1:0")),
    )
    .await
    .unwrap();
    let endpoints = cape_agent::zenoh_config::listen_endpoints(&router).await;
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let config = cape_agent::zenoh_config::loopback_client(&endpoints).unwrap();
    let session = within("open the client", zenoh::open(config))
        .await
        .unwrap();
    let agent = spawn_live_car_1(&fleet, session, stop_rx);
    // On its way (5 steps a second), then the router goes: the client's link closes.
    tokio::time::sleep(Duration::from_millis(600)).await;
    within("close the router", router.close()).await.unwrap();
    // Seven steps without a router, then one on the same address: the client reconnects.
    tokio::time::sleep(Duration::from_millis(1_400)).await;
    let back = within(
        "reopen the router",
        zenoh::open(router_config(&endpoints[0])),
    )
    .await
    .unwrap();
    // It parks (its goal is 2 s of driving away), which it could not have while holding.
    tokio::time::sleep(Duration::from_millis(5_000)).await;
    let _ = stop_tx.send(true);
    let report = within("agent stop", agent).await.unwrap().unwrap();
    assert!(
        report.cut_off_holds >= 5,
        "held {} steps without a router: {report:?}",
        report.cut_off_holds
    );
    assert_eq!(report.outcome, cape_agent::Outcome::Arrived, "{report:?}");
    let _ = within("router close", back.close()).await;
}
