//! The simulator's test harness: fixtures, run folders in a temp dir, and in-process runs
//! with real Zenoh sessions on loopback (OS-chosen ports, multicast off: the launcher's
//! defaults), every await under a timeout.
#![allow(dead_code)]

use cape_sim::launch::{AgentLaunch, RunOptions, RunOutcome};
use cape_sim::scripted::{Script, ScriptedRunner};
use cape_sim::{ClockOptions, RunError};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Generous limit for one episode: they take a second or two; a loaded CI box may take more.
pub const EPISODE: Duration = Duration::from_secs(120);

/// `sim_bridge/tests/fixtures/<name>`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// `fleet_configs/<name>`.
pub fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fleet_configs")
        .join(name)
}

/// A fresh, empty folder under the system temp dir.
pub fn temp_dir(label: &str) -> PathBuf {
    static N: AtomicU32 = AtomicU32::new(0);
    let d = std::env::temp_dir().join(format!(
        "cape-sim-test-{}-{label}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Options for an in-process run of `fleet` with scripted agents.
pub fn scripted_opts(fleet: &Path, runner: ScriptedRunner, out: &Path) -> RunOptions {
    let mut o = RunOptions::new(fleet);
    o.out = Some(out.to_path_buf());
    o.agents = AgentLaunch::InProcess(Arc::new(runner));
    o.start_timeout = Duration::from_secs(20);
    o.clock = ClockOptions {
        deadline: Duration::from_millis(5000),
        ..ClockOptions::default()
    };
    o
}

/// Every agent with the same script.
pub fn all(script: Script) -> ScriptedRunner {
    ScriptedRunner {
        default: script,
        by_id: Default::default(),
    }
}

/// Runs an episode under [`EPISODE`].
pub async fn run(opts: &RunOptions) -> Result<RunOutcome, RunError> {
    tokio::time::timeout(EPISODE, cape_sim::run(opts, |_| {}, std::future::pending()))
        .await
        .expect("the episode finished in time")
}

/// The lines of a JSON-lines file.
pub fn jsonl(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

/// `metrics.json` of a run folder.
pub fn metrics(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("metrics.json")).expect("metrics.json");
    serde_json::from_str(&text).expect("metrics.json is JSON")
}

/// The outcome of vehicle `id` in `metrics.json`.
pub fn outcome(m: &serde_json::Value, id: &str) -> String {
    m["vehicles"]
        .as_array()
        .and_then(|v| v.iter().find(|x| x["id"] == id))
        .and_then(|x| x["outcome"].as_str())
        .unwrap_or("?")
        .to_string()
}
