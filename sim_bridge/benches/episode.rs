//! Whole lockstep episodes over Zenoh on loopback, with in-process scripted agents (each its
//! own session): the simulator's overhead per step, without any planning. Throughput is in
//! steps (elements/s = steps/s).
//!
//! `cargo bench -p cape-sim --bench episode` (criterion); on a 2-core box pin it with
//! `taskset -c 0,1`.

#![allow(missing_docs)] // criterion_group! generates an undocumented function.

use cape_sim::launch::{AgentLaunch, RunOptions};
use cape_sim::scripted::ScriptedRunner;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

fn opts(file: &str, out: &Path) -> RunOptions {
    let mut o = RunOptions::new(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(file),
    );
    o.out = Some(out.to_path_buf());
    o.agents = AgentLaunch::InProcess(Arc::new(ScriptedRunner::default()));
    o
}

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let out = std::env::temp_dir().join(format!("cape-sim-bench-{}", std::process::id()));
    let mut g = c.benchmark_group("episode_lockstep");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    for (name, file) in [
        ("3 scripted", "open_3car.toml"),
        ("24 scripted", "open_24car.toml"),
    ] {
        let o = opts(file, &out);
        // Steps of one episode, for the throughput.
        let steps = rt
            .block_on(cape_sim::run(&o, |_| {}, std::future::pending()))
            .expect("episode")
            .metrics
            .steps;
        g.throughput(Throughput::Elements(steps));
        g.bench_function(name, |b| {
            b.iter(|| {
                let r = rt
                    .block_on(cape_sim::run(&o, |_| {}, std::future::pending()))
                    .expect("episode");
                assert!(r.metrics.success);
                r.metrics.steps
            })
        });
    }
    g.finish();
    let _ = std::fs::remove_dir_all(&out);
}

criterion_group!(benches, bench);
criterion_main!(benches);
