//! A negotiation round among three agents over loopback Zenoh, from the session's open to
//! the moment all three have published their decisions (each executes from its next step).
//!
//! `cargo bench -p cape-tests --bench negotiation`
//!
//! Each iteration starts a fresh fleet: a hub session, three in-process agents (each with
//! its own Zenoh session, kinematic bodies, the offline backend) standing within trigger
//! radius of one another in the parking lot's north aisle. The time is measured by the
//! observer on the hub: from the arrival of the `SessionOpen` to the arrival of the third
//! `Decision` of that session. Set-up and tear-down are not timed.

use cape_agent::Method;
use cape_planner::fleet::Fleet;
use cape_protocol::SessionMsg;
use cape_tests::{fleet_configs, InProcessFleet};
use criterion::{criterion_group, criterion_main, Criterion};
use std::time::{Duration, Instant};

const FLEET: &str = r#"
fleet = "bench"
map = "maps/parking_lot.toml"
[world]
max_steps = 400
step_hz = 20
[vehicle]
footprint = [450, 200]
max_step = 150
safety_margin = 30
separation = 60
[language]
backend = "offline"
[[agent]]
id = "car_1"
start = [1200, 905, 0]
goal = "4"
[[agent]]
id = "car_2"
start = [1750, 905, 180]
goal = "1"
[[agent]]
id = "car_3"
start = [2300, 905, 180]
goal = "A"
"#;

/// One round: returns the time from the open to the last of the three decisions.
async fn one_round() -> Option<Duration> {
    let fleet = Fleet::from_toml_str(FLEET, "bench.toml", &fleet_configs()).expect("fleet");
    let run = InProcessFleet::start(fleet, &[], Method::Cape).await;
    let deadline = Instant::now() + Duration::from_secs(10);
    let elapsed = loop {
        let done = run.observer.with(|s| {
            let (open, members) = s.sessions.iter().find_map(|m| match m {
                SessionMsg::Open(o) if o.members.len() == 3 => {
                    Some((o.session.clone(), o.members.len()))
                }
                _ => None,
            })?;
            let opened =
                s.received_at(|m| matches!(m, SessionMsg::Open(o) if o.session == open))?;
            let decided: Vec<Instant> = s
                .decision_times
                .iter()
                .zip(&s.decisions)
                .filter(|(_, d)| d.session.as_ref() == Some(&open))
                .map(|(t, _)| *t)
                .collect();
            (decided.len() >= members)
                .then(|| decided.iter().max().map(|t| *t - opened))
                .flatten()
        });
        if let Some(d) = done {
            break d;
        }
        if Instant::now() > deadline {
            // The first session paired two of the three (one's pose was not in yet): that
            // round is not the one measured. Try again with a fresh fleet.
            run.stop().await;
            return None;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    };
    run.stop().await;
    Some(elapsed)
}

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let mut group = c.benchmark_group("negotiation");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(20));
    group.bench_function("three_agents_open_to_all_decided", |b| {
        b.iter_custom(|iters| {
            rt.block_on(async {
                let mut total = Duration::ZERO;
                let mut done = 0;
                let mut tries = 0;
                while done < iters {
                    tries += 1;
                    assert!(
                        tries < iters * 5 + 5,
                        "three-member rounds keep failing to form"
                    );
                    if let Some(d) = one_round().await {
                        total += d;
                        done += 1;
                    }
                }
                total
            })
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
