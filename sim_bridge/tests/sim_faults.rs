//! Agents that crash, hang, vanish, send garbage or never start: the simulator never hangs,
//! ends the episode cleanly and reports what happened.

mod harness;

use cape_sim::launch::AgentLaunch;
use cape_sim::scripted::{Script, ScriptedRunner};
use cape_sim::world::{EndReason, Outcome};
use cape_sim::{BridgeError, RunError};
use harness::*;
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn scripts(pairs: &[(&str, Script)]) -> ScriptedRunner {
    ScriptedRunner {
        default: Script::default(),
        by_id: pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect(),
    }
}

fn vehicle<'a>(r: &'a cape_sim::RunOutcome, id: &str) -> &'a cape_sim::record::VehicleMetrics {
    r.metrics
        .vehicles
        .iter()
        .find(|v| v.id == id)
        .expect("vehicle")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_hung_agent_is_given_up_on_and_reported() {
    let out = temp_dir("stall");
    let runner = scripts(&[(
        "car_2",
        Script {
            stall_at: Some(3),
            ..Script::default()
        },
    )]);
    let mut opts = scripted_opts(&fixture("open_3car.toml"), runner, &out);
    opts.clock.deadline = Duration::from_millis(200);
    opts.clock.silent_after = 3;
    let started = Instant::now();
    let r = run(&opts).await.expect("run");
    // Three deadlines of waiting, then no more.
    assert!(started.elapsed() < Duration::from_secs(20));
    assert_eq!(r.metrics.end, EndReason::AllDone);
    assert!(!r.metrics.success);
    let v = vehicle(&r, "car_2");
    assert_eq!(v.outcome, Outcome::Crashed);
    assert_eq!(v.missed, 3, "missed three deadlines, then unresponsive");
    assert_eq!(v.moves, 3);
    assert_eq!(vehicle(&r, "car_1").outcome, Outcome::Arrived);
    assert_eq!(vehicle(&r, "car_3").outcome, Outcome::Exited);
    // It stayed where it stopped, as an obstacle, and the trace says why it held.
    let trace = jsonl(&out.join("trace.jsonl"));
    let last = trace.last().unwrap();
    assert_eq!(last["vehicles"][1]["status"], "crashed");
    assert_eq!(last["vehicles"][1]["x"], 600.0 + 3.0 * 150.0);
    assert_eq!(last["vehicles"][1]["hold"], "agent unresponsive");
    assert_eq!(
        trace[4]["vehicles"][1]["hold"],
        "no command before the deadline"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_vanished_agent_holds_and_the_episode_ends() {
    let out = temp_dir("vanish");
    let runner = scripts(&[(
        "car_1",
        Script {
            vanish_at: Some(4),
            ..Script::default()
        },
    )]);
    let r = run(&scripted_opts(&fixture("open_2car.toml"), runner, &out))
        .await
        .expect("run");
    assert_eq!(r.metrics.end, EndReason::AllDone);
    let v = vehicle(&r, "car_1");
    assert_eq!(v.outcome, Outcome::Crashed);
    assert_eq!(v.moves, 4);
    assert_eq!(vehicle(&r, "car_2").outcome, Outcome::Arrived);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn every_agent_gone_ends_the_episode_at_once() {
    let out = temp_dir("allgone");
    let s = Script {
        vanish_at: Some(2),
        ..Script::default()
    };
    let r = run(&scripted_opts(&fixture("open_2car.toml"), all(s), &out))
        .await
        .expect("run");
    assert_eq!(r.metrics.end, EndReason::AllDone);
    assert!(r.metrics.steps <= 3, "{}", r.metrics.steps);
    assert!(r
        .metrics
        .vehicles
        .iter()
        .all(|v| v.outcome == Outcome::Crashed));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn garbage_is_dropped_counted_and_rejected() {
    let out = temp_dir("garbage");
    let s = Script {
        garbage: true,
        ..Script::default()
    };
    let r = run(&scripted_opts(&fixture("open_2car.toml"), all(s), &out))
        .await
        .expect("run");
    // Every other step's real answer is a move three times too long: rejected, so the
    // vehicles take twice as long but still arrive.
    assert!(r.metrics.success, "{:?}", r.metrics);
    let m = &r.metrics.messages;
    assert!(
        m.malformed > 0 && m.oversized > 0 && m.unknown_version > 0,
        "{m:?}"
    );
    assert!(
        m.spoofed > 0 && m.unknown_agent > 0 && m.late_commands > 0,
        "{m:?}"
    );
    assert!(m.rejected_commands >= 15, "{m:?}");
    for v in &r.metrics.vehicles {
        // 15 answers too long: each rejected, or (on a loaded machine) its deadline missed
        // before it came, which holds the vehicle just the same.
        assert!(v.rejected + v.missed >= 15 && v.rejected >= 10, "{v:?}");
        assert_eq!(v.moves, 16, "{v:?}");
        // Every step it did not move was a rejected command or, on a loaded machine, a
        // deadline the scripted agent missed (31 steps when it misses none).
        assert_eq!(v.holds, v.rejected + v.missed, "{v:?}");
        assert_eq!(v.steps, v.moves + v.holds, "{v:?}");
    }
    let trace = jsonl(&out.join("trace.jsonl"));
    let hold = trace[2]["vehicles"][0]["hold"].as_str().unwrap_or("");
    assert!(
        hold.starts_with("command rejected: move of 450.0 exceeds max_step"),
        "{hold}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn agents_that_never_come_are_reported_by_name() {
    let out = temp_dir("nobody");
    let mut opts = scripted_opts(&fixture("open_2car.toml"), all(Script::default()), &out);
    opts.agents = AgentLaunch::External;
    opts.start_timeout = Duration::from_millis(500);
    let e = run(&opts).await.expect_err("nobody came");
    match &e {
        RunError::Bridge(BridgeError::AgentsMissing { missing, .. }) => {
            assert_eq!(missing, &["car_1", "car_2"]);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(e.exit_code(), 1);
    assert!(e.to_string().contains("car_1, car_2"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_agent_process_that_dies_at_start_is_reported() {
    let out = temp_dir("dies");
    let mut opts = scripted_opts(&fixture("open_2car.toml"), all(Script::default()), &out);
    // A program that exits at once with status 1, whatever its arguments.
    opts.agents = AgentLaunch::Processes {
        program: PathBuf::from("/bin/false"),
    };
    let started = Instant::now();
    let e = run(&opts).await.expect_err("the agents die");
    assert!(matches!(e, RunError::AgentExited { .. }), "{e:?}");
    assert!(e.to_string().contains("exited"), "{e}");
    assert!(e.to_string().contains("agents/car_"), "names the log: {e}");
    assert!(
        started.elapsed() < Duration::from_secs(10),
        "no wait for the start timeout"
    );
}

/// A real crash: the agent processes are started outside the simulator, and one is killed
/// (SIGKILL) mid-episode. Its vehicle holds from then on, the episode ends cleanly and the
/// metrics say `crashed`.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_agent_process_killed_mid_episode() {
    let out = temp_dir("kill");
    let fleet = fixture("open_2car.toml");
    let mut opts = scripted_opts(&fleet, all(Script::default()), &out);
    opts.agents = AgentLaunch::External;
    let sim = tokio::spawn({
        let opts = opts.clone();
        async move { run(&opts).await }
    });
    // The simulator writes the agents' config once it listens.
    let cfg = out.join("zenoh-agents.json5");
    let t0 = Instant::now();
    while !cfg.is_file() {
        assert!(t0.elapsed() < Duration::from_secs(20), "no agent config");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(50)).await;
    let spawn = |id: &str| {
        tokio::process::Command::new(env!("CARGO_BIN_EXE_cape-scripted-agent"))
            .args(["run", "--body", "sim", "--delay-ms", "30", "--id", id])
            .arg("--fleet")
            .arg(&fleet)
            .arg("--zenoh")
            .arg(&cfg)
            .kill_on_drop(true)
            .spawn()
            .expect("spawn")
    };
    let mut victim = spawn("car_1");
    let mut other = spawn("car_2");
    // Watch the clock and kill car_1's process at step 5.
    let session = zenoh::open(
        cape_agent::zenoh_config::parse(&std::fs::read_to_string(&cfg).unwrap(), "cfg").unwrap(),
    )
    .await
    .expect("observer session");
    let fid = cape_protocol::FleetId::new("open").unwrap();
    let sub = session
        .declare_subscriber(cape_protocol::keys::sim_clock(&fid))
        .await
        .expect("subscribe");
    loop {
        let s = tokio::time::timeout(Duration::from_secs(30), sub.recv_async())
            .await
            .expect("ticks")
            .expect("sample");
        let t: cape_protocol::Tick =
            cape_protocol::decode(&s.payload().to_bytes(), None).expect("tick");
        if t.step >= 5 {
            break;
        }
    }
    victim.kill().await.expect("kill");
    let r = tokio::time::timeout(EPISODE, sim)
        .await
        .expect("the episode ended")
        .expect("join")
        .expect("run");
    other.kill().await.expect("kill car_2");
    let _ = session.close().await;
    assert_eq!(r.metrics.end, EndReason::AllDone);
    let v = vehicle(&r, "car_1");
    assert_eq!(v.outcome, Outcome::Crashed);
    assert!((5..=7).contains(&v.moves), "{}", v.moves);
    assert_eq!(vehicle(&r, "car_2").outcome, Outcome::Arrived);
    let trace = jsonl(&out.join("trace.jsonl"));
    assert_eq!(trace.last().unwrap()["vehicles"][0]["status"], "crashed");
}
