//! Whole episodes with scripted stand-in agents, in-process and as child processes: the
//! lockstep clock, the run folder, collisions, determinism and the real-time clock.

mod harness;

use cape_sim::launch::AgentLaunch;
use cape_sim::scripted::Script;
use cape_sim::world::{EndReason, Outcome};
use cape_sim::ClockMode;
use harness::*;
use std::path::PathBuf;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_cars_in_process_arrive() {
    let out = temp_dir("two");
    let opts = scripted_opts(&fixture("open_2car.toml"), all(Script::default()), &out);
    let r = run(&opts).await.expect("run");
    assert!(r.metrics.success, "{:?}", r.metrics);
    assert_eq!(r.metrics.end, EndReason::AllDone);
    assert!(r.metrics.collisions.is_empty());
    for v in &r.metrics.vehicles {
        assert_eq!(v.outcome, Outcome::Arrived);
        assert_eq!(v.steps, 16);
        assert_eq!(v.optimal_steps, Some(16));
        assert_eq!(v.missed, 0);
    }
    // The run folder.
    for f in [
        "metrics.json",
        "trace.jsonl",
        "decisions.jsonl",
        "replay.html",
        "fleet.toml",
        "zenoh-agents.json5",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let trace = jsonl(&out.join("trace.jsonl"));
    assert_eq!(trace.len(), 17, "one line per step, 0..=16");
    assert_eq!(trace[0]["step"], 0);
    assert_eq!(trace[16]["vehicles"][0]["status"], "arrived");
    // The agents announced their poses: the trace shows them, equal to the truth.
    assert_eq!(
        trace[3]["vehicles"][1]["announced"][0],
        trace[3]["vehicles"][1]["x"]
    );
    let m = metrics(&out);
    assert_eq!(m["success"], true);
    assert_eq!(m["steps"], 16);
    assert_eq!(m["tokens"], 0);
    for key in [
        "id",
        "outcome",
        "steps",
        "optimal_steps",
        "collisions",
        "negotiations",
        "decision_ms_mean",
    ] {
        assert!(m["vehicles"][0].get(key).is_some(), "vehicles[].{key}");
    }
    assert!(m["collisions"].as_array().is_some_and(|c| c.is_empty()));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn three_cars_in_process_with_decisions() {
    let out = temp_dir("three");
    let script = Script {
        decision: true,
        ..Script::default()
    };
    let r = run(&scripted_opts(
        &fixture("open_3car.toml"),
        all(script),
        &out,
    ))
    .await
    .expect("run");
    assert!(r.metrics.success, "{:?}", r.metrics);
    assert_eq!(r.metrics.vehicles[2].outcome, Outcome::Exited);
    // car_3 exits at X and leaves: 21 steps; the others park after 16.
    assert_eq!(r.metrics.steps, 21);
    let decisions = jsonl(&out.join("decisions.jsonl"));
    assert_eq!(decisions.len(), 3);
    for d in &decisions {
        for key in [
            "id",
            "step",
            "session",
            "utterances",
            "inferred_goals",
            "instruction",
            "program",
            "backend",
            "report",
        ] {
            assert!(d.get(key).is_some(), "decision.{key}: {d}");
        }
    }
    // Sorted by step, then agent.
    let ids: Vec<&str> = decisions.iter().filter_map(|d| d["id"].as_str()).collect();
    assert_eq!(ids, ["car_1", "car_2", "car_3"]);
    let m = metrics(&out);
    assert_eq!(
        m["negotiations"], 1,
        "one (fake) session shared by all three"
    );
    assert_eq!(m["vehicles"][0]["negotiations"], 1);
    assert_eq!(m["vehicles"][0]["decision_ms_mean"], 2.0);
}

fn scripted_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_cape-scripted-agent"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn three_cars_as_child_processes() {
    let out = temp_dir("procs");
    let mut opts = scripted_opts(&fixture("open_3car.toml"), all(Script::default()), &out);
    opts.agents = AgentLaunch::Processes {
        program: scripted_bin(),
    };
    let r = run(&opts).await.expect("run");
    assert!(r.metrics.success, "{:?}", r.metrics);
    for id in ["car_1", "car_2", "car_3"] {
        assert!(out.join("agents").join(format!("{id}.log")).is_file());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_head_on_collision_ends_the_episode() {
    let out = temp_dir("crash");
    let r = run(&scripted_opts(
        &fixture("open_crash.toml"),
        all(Script::default()),
        &out,
    ))
    .await
    .expect("run");
    assert!(!r.metrics.success);
    assert_eq!(r.metrics.end, EndReason::Collision);
    assert_eq!(r.metrics.collisions.len(), 1);
    let c = &r.metrics.collisions[0];
    assert_eq!((c.a.as_str(), c.b.as_str()), ("car_1", "car_2"));
    // 2800 between the centres, 450 long each: they touch when they have closed 2350, at
    // 300 a step: during step 8.
    assert_eq!(c.step, 8);
    assert_eq!(r.metrics.steps, 8);
    for v in &r.metrics.vehicles {
        assert_eq!(v.outcome, Outcome::Collided);
        assert_eq!(v.collisions, 1);
    }
    let m = metrics(&out);
    assert_eq!(m["collisions"][0]["a"], "car_1");
    assert_eq!(m["collisions"][0]["b"], "car_2");
    let trace = jsonl(&out.join("trace.jsonl"));
    assert_eq!(trace.last().unwrap()["collisions"][0]["step"], 8);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn same_seed_same_trace() {
    let mut traces = Vec::new();
    for seed in [7, 7] {
        let out = temp_dir("det");
        let mut opts = scripted_opts(
            &fixture("open_3car.toml"),
            all(Script {
                wait_steps: 2,
                ..Script::default()
            }),
            &out,
        );
        opts.seed = Some(seed);
        run(&opts).await.expect("run");
        traces.push(std::fs::read_to_string(out.join("trace.jsonl")).expect("trace"));
    }
    assert_eq!(traces[0], traces[1]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_real_time_clock_runs_at_step_hz() {
    let out = temp_dir("rt");
    let mut opts = scripted_opts(&fixture("open_2car.toml"), all(Script::default()), &out);
    opts.clock.mode = ClockMode::Realtime { step_hz: 20.0 };
    let started = std::time::Instant::now();
    let r = run(&opts).await.expect("run");
    let took = started.elapsed().as_secs_f64();
    assert!(r.metrics.success, "{:?}", r.metrics);
    // 16 steps at 20 Hz take at least 0.75 s of ticking (plus start-up).
    assert!(took >= 0.75, "{took}");
    assert_eq!(r.metrics.clock, "realtime");
    assert!(r.metrics.steps >= 16);
}
