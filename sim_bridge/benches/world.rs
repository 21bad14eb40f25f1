//! The world's step, sans-IO: every vehicle moves `max_step`, then the swept contact checks
//! (every pair, every mover against the statics) and arrival.
//!
//! `cargo bench -p cape-sim --bench world`

#![allow(missing_docs)] // criterion_group! generates an undocumented function.

use cape_planner::fleet::Fleet;
use cape_planner::geom::Pose;
use cape_sim::world::{Action, SimWorld};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use std::collections::BTreeMap;
use std::path::Path;

fn fixture(name: &str) -> Fleet {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    Fleet::load(&p).expect("fixture fleet")
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("world_step");
    for (name, file) in [
        ("3 vehicles", "open_3car.toml"),
        ("24 vehicles", "open_24car.toml"),
        (
            "parking lot, 6",
            "../../../fleet_configs/parking_lot_6car.toml",
        ),
    ] {
        let fleet = fixture(file);
        let world = SimWorld::from_fleet(&fleet).expect("world");
        // One step east (parking lot: one step towards the goal, straight).
        let actions: BTreeMap<_, _> = world
            .vehicles()
            .iter()
            .map(|v| {
                let d = v.pose.distance(&v.goal).max(1e-9);
                let f = (fleet.vehicle.max_step / d).min(1.0);
                let to = Pose::new(
                    v.pose.x + (v.goal.x - v.pose.x) * f,
                    v.pose.y + (v.goal.y - v.pose.y) * f,
                    v.pose.theta,
                );
                (v.id.clone(), Action::Move(to))
            })
            .collect();
        g.throughput(Throughput::Elements(1));
        g.bench_function(name, |b| {
            b.iter_batched(
                || world.clone(),
                |mut w| w.apply(&actions),
                BatchSize::SmallInput,
            )
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
