//! Whole episodes with the real agent (`cape_agent`, offline backend) on the shipped parking
//! lot fleets: in-process (`run_agent` tasks) and as `cape-agent` child processes. Each
//! succeeds with no collision; the same seed gives the same trace; a simulator killed with
//! SIGKILL leaves no agent process behind.
//!
//! The episodes run one at a time ([`ONE_AT_A_TIME`]): in lockstep what the agents decide
//! does not depend on timing, but their negotiation turns still have wall-clock deadlines
//! (generous ones), and a machine loaded with several episodes at once could reach them.

mod harness;

use cape_sim::agent::CapeAgentRunner;
use cape_sim::launch::{AgentLaunch, RunOptions};
use cape_sim::world::EndReason;
use harness::*;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

/// Serialises the episodes of this file.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn in_process(fleet: &Path, out: &Path) -> RunOptions {
    let mut o = RunOptions::new(fleet);
    o.out = Some(out.to_path_buf());
    o.agents = AgentLaunch::InProcess(Arc::new(CapeAgentRunner::default()));
    o.start_timeout = Duration::from_secs(30);
    o
}

/// The `cape-agent` binary, built on demand next to this test's target directory.
fn cape_agent_bin() -> PathBuf {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = std::process::Command::new(cargo)
        .args(["build", "-q", "-p", "cape-agent", "--bin", "cape-agent"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .expect("cargo runs");
    assert!(status.success(), "building cape-agent");
    cape_sim::launch::find_agent_binary("cape-agent").expect("cape-agent next to the tests")
}

fn assert_clean_success(r: &cape_sim::RunOutcome) {
    let m = &r.metrics;
    assert!(m.collisions.is_empty(), "collisions: {:?}", m.collisions);
    assert!(m.success, "{:#?}", m.vehicles);
    assert_eq!(m.end, EndReason::AllDone);
    for v in &m.vehicles {
        assert!(v.optimal_steps.is_some(), "{}", v.id);
        // A rejected command is a move the vehicle cannot make: an agent bug.
        assert_eq!(v.rejected, 0, "{}: commands rejected", v.id);
        // A missed deadline is the machine's load (the simulator held the vehicle): shown.
        if v.missed > 0 {
            eprintln!("{}: {} deadlines missed", v.id, v.missed);
        }
    }
    assert!(r.folder.join("episode.png").is_file());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_cars_in_process() {
    let _one = ONE_AT_A_TIME.lock().await;
    let out = temp_dir("agents2");
    let r = run(&in_process(&shipped("parking_lot_2car.toml"), &out))
        .await
        .expect("run");
    assert_clean_success(&r);
    assert!(r.metrics.negotiations >= 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn three_cars_in_process() {
    let _one = ONE_AT_A_TIME.lock().await;
    let out = temp_dir("agents3");
    let r = run(&in_process(&shipped("parking_lot_3car.toml"), &out))
        .await
        .expect("run");
    assert_clean_success(&r);
    assert!(r.metrics.negotiations >= 1);
    assert!(r.metrics.decisions >= 3);
    let decisions = jsonl(&out.join("decisions.jsonl"));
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
            assert!(d.get(key).is_some(), "decision.{key}");
        }
        assert!(d["report"].get("timeline").is_some(), "report.timeline");
    }
    // What the replay draws at a decision: the candidates and the predicted peer paths.
    let nonempty = |v: &serde_json::Value| v.as_array().is_some_and(|a| !a.is_empty());
    assert!(
        decisions.iter().any(|d| d["session"].is_string()
            && nonempty(&d["report"]["candidates"])
            && nonempty(&d["report"]["predicted"])),
        "a negotiated decision shows its candidates and predicted peer paths"
    );
}

/// 24 cars in two columns of twelve rows on a lot whose only place is the exit, every goal
/// a bare pose 40 m ahead: each car says its goal as a point in metres and its peers infer
/// that point (not the exit), and a car parked at its goal says it stays, so nobody waits
/// for it. All 24 arrive.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn bare_pose_goals_are_told_and_inferred_on_a_crowded_lot() {
    let _one = ONE_AT_A_TIME.lock().await;
    let fleet = fixture("open_24car.toml");
    let out = temp_dir("agents_open24");
    let r = run(&in_process(&fleet, &out)).await.expect("run");
    assert_clean_success(&r);
    let decisions = jsonl(&out.join("decisions.jsonl"));
    // car_1 starts at (400, 200) bound for (4400, 200): 40 m to the right.
    let told = decisions.iter().any(|d| {
        d["utterances"].as_array().is_some_and(|u| {
            u.iter().any(|u| {
                u["speaker"] == "car_1"
                    && u["text"]
                        .as_str()
                        .is_some_and(|t| t.starts_with("Heading to a point 40 m to the right."))
            })
        })
    });
    assert!(told, "car_1 tells its goal in metres");
    let inferred: Vec<&serde_json::Value> = decisions
        .iter()
        .flat_map(|d| d["inferred_goals"].as_array().into_iter().flatten())
        .filter(|g| g["peer"] == "car_1")
        .collect();
    assert!(!inferred.is_empty(), "car_1's goal is inferred");
    // Inferred as a point, not the exit (`X`), to the tenth of a metre it was told in; or,
    // once it has parked there, as staying (no goal).
    let mut as_the_point = 0;
    for g in inferred {
        if g["goal"].is_null() {
            continue;
        }
        let xy: Option<Vec<f64>> = g["goal"]
            .as_str()
            .and_then(|t| serde_json::from_str(t).ok());
        let near = xy.is_some_and(|p| {
            p.len() == 2 && (p[0] - 4400.0).abs() <= 5.0 && (p[1] - 200.0).abs() <= 5.0
        });
        assert!(near, "{g}");
        as_the_point += 1;
    }
    assert!(as_the_point > 0, "car_1's goal is inferred while it drives");
}

/// Two cars that block each other at the exit's mouth (the six-car suite's `gen-013`): the
/// one with the way cannot turn into the exit without sweeping the other, which waits for
/// it and cannot step out of its reach. Once both have stood `STALLED_STEPS`, the rotated
/// priority order decides between them rather than the geometry, and every car gets home.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_pair_blocking_each_other_at_the_exit_goes_by_the_rotated_order() {
    let _one = ONE_AT_A_TIME.lock().await;
    let out = temp_dir("agents_exit_mouth");
    let r = run(&in_process(&fixture("exit_mouth_6car.toml"), &out))
        .await
        .expect("run");
    assert_clean_success(&r);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_cars_as_processes() {
    let _one = ONE_AT_A_TIME.lock().await;
    let out = temp_dir("agents2p");
    let mut o = in_process(&shipped("parking_lot_2car.toml"), &out);
    o.agents = AgentLaunch::Processes {
        program: cape_agent_bin(),
    };
    let r = run(&o).await.expect("run");
    assert_clean_success(&r);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn three_cars_as_processes() {
    let _one = ONE_AT_A_TIME.lock().await;
    let out = temp_dir("agents3p");
    let mut o = in_process(&shipped("parking_lot_3car.toml"), &out);
    o.agents = AgentLaunch::Processes {
        program: cape_agent_bin(),
    };
    let r = run(&o).await.expect("run");
    assert_clean_success(&r);
    for id in ["car_1", "car_2", "car_3"] {
        assert!(out.join("agents").join(format!("{id}.log")).is_file());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_same_seed_gives_the_same_trace_with_real_agents() {
    let _one = ONE_AT_A_TIME.lock().await;
    let mut traces = Vec::new();
    for _ in 0..2 {
        let out = temp_dir("agentsdet");
        let mut o = in_process(&shipped("parking_lot_3car.toml"), &out);
        o.seed = Some(5);
        // A vehicle held at a missed deadline would change the trace: on a loaded machine
        // wait as long as it takes.
        o.clock.deadline = Duration::from_secs(60);
        run(&o).await.expect("run");
        traces.push(std::fs::read_to_string(out.join("trace.jsonl")).expect("trace"));
    }
    if let Some((i, (a, b))) = traces[0]
        .lines()
        .zip(traces[1].lines())
        .enumerate()
        .find(|(_, (a, b))| a != b)
    {
        panic!("the traces differ from line {}:\n{a}\n{b}", i + 1);
    }
    assert_eq!(traces[0].len(), traces[1].len(), "one trace is longer");
}

/// The live processes whose parent is `parent` (from `/proc`; zombies count as gone).
fn children_of(parent: u32) -> Vec<u32> {
    let mut out = vec![];
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in dir.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // `pid (comm) state ppid …`: comm may hold spaces, so read after the last ')'.
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else {
            continue;
        };
        let mut f = rest.split_whitespace();
        let (state, ppid) = (f.next(), f.next().and_then(|p| p.parse::<u32>().ok()));
        if ppid == Some(parent) && state != Some("Z") {
            out.push(pid);
        }
    }
    out
}

/// True while `/proc/<pid>` is a live (not zombie) process.
fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            s.rsplit_once(')')
                .map(|(_, r)| r.trim_start().starts_with('Z'))
        })
        .is_some_and(|zombie| !zombie)
}

#[test]
fn a_killed_simulator_leaves_no_agent_behind() {
    if !Path::new("/proc/self/stat").exists() {
        eprintln!("skipped: no /proc to find child processes in");
        return;
    }
    let _one = ONE_AT_A_TIME.blocking_lock();
    let agent = cape_agent_bin();
    let out = temp_dir("orphans");
    // Real time at step_hz 5: the episode runs for many seconds, long enough to kill it.
    let mut sim = std::process::Command::new(env!("CARGO_BIN_EXE_cape-sim"))
        .arg("run")
        .arg(shipped("parking_lot_3car.toml"))
        .arg("--realtime")
        .arg("--agent-bin")
        .arg(&agent)
        .arg("--out")
        .arg(&out)
        .env("RUST_LOG", "error")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("cape-sim starts");
    let started = std::time::Instant::now();
    let agents = loop {
        let c = children_of(sim.id());
        if c.len() == 3 {
            break c;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "three agents never started: {c:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    std::thread::sleep(Duration::from_millis(500));
    sim.kill().expect("SIGKILL"); // no handler can run: only the pipes tell the agents
    sim.wait().expect("reaped");
    let killed = std::time::Instant::now();
    while agents.iter().any(|p| alive(*p)) {
        assert!(
            killed.elapsed() < Duration::from_secs(20),
            "agents outlived the simulator: {:?}",
            agents.iter().filter(|p| alive(**p)).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}
