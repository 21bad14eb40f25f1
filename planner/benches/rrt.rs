//! RRT benchmarks on the parking lot (`fleet_configs/maps/parking_lot.toml`; the inline lot
//! of `tests/rrt_fixture.rs` if the file cannot be loaded).
//!
//! - `rrt/k3_far_1_to_C/seed_0`: `k = 3` candidates between the far spots `1` (north-west
//!   bay) and `C` (south-east bay), one fixed seed. Target: median ≤ 1 ms.
//! - `rrt/k3_far_1_to_C/64_seeds`: the same query cycling through 64 seeds, so a sample's
//!   time is the mean over seeds (tails included).
//! - `rrt/k3_far_9_to_4/64_seeds`: the other diagonal, south-west bay to north-east bay.
//! - `predict/2_peers`: predictions for two peers with goals (one crossing the lot, one
//!   leaving by the exit), each planned around the other.
//!
//! The world (and its clearance grid, built on first use) is made once, outside the timing.
//! Run with `cargo bench -p cape-planner --bench rrt`.

#![allow(missing_docs)] // criterion_group! generates an undocumented function.

#[path = "../tests/rrt_fixture.rs"]
mod fixture;

use cape_planner::collision::World;
use cape_planner::geom::VehicleParams;
use cape_planner::predict::{predict_peers, PeerInput};
use cape_planner::rrt::{plan_candidates, PlanParams};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn bench_rrt(c: &mut Criterion) {
    let map = fixture::parking_lot();
    let world = World::new(&map, VehicleParams::default());
    let mut group = c.benchmark_group("rrt");
    for (from, to, cycle) in [("1", "C", false), ("1", "C", true), ("9", "4", true)] {
        let (start, goal) = (fixture::spot(&map, from), fixture::spot(&map, to));
        let name = format!(
            "k3_far_{from}_to_{to}/{}",
            if cycle { "64_seeds" } else { "seed_0" }
        );
        // Warm the world's clearance grid.
        let _ = plan_candidates(&world, start, goal, &[], &PlanParams::default());
        let mut seed = 0u64;
        group.bench_function(name, |b| {
            b.iter(|| {
                let params = PlanParams {
                    k: 3,
                    seed,
                    ..PlanParams::default()
                };
                if cycle {
                    seed = (seed + 1) % 64;
                }
                black_box(plan_candidates(
                    black_box(&world),
                    start,
                    goal,
                    &[],
                    &params,
                ))
            })
        });
    }
    group.finish();
}

fn bench_predict(c: &mut Criterion) {
    let map = fixture::parking_lot();
    let world = World::new(&map, VehicleParams::default());
    let peers = vec![
        PeerInput {
            id: "car_2".into(),
            pose: fixture::spot(&map, "4"),
            goal: Some(fixture::spot(&map, "9")),
            path: None,
        },
        PeerInput {
            id: "car_3".into(),
            pose: fixture::spot(&map, "A"),
            goal: Some(fixture::spot(&map, "8")),
            path: None,
        },
    ];
    let _ = predict_peers(&world, &peers, 0);
    c.bench_function("predict/2_peers", |b| {
        b.iter(|| black_box(predict_peers(black_box(&world), &peers, 7)))
    });
}

criterion_group!(benches, bench_rrt, bench_predict);
criterion_main!(benches);
