//! The launcher: `cape-sim run` as a library call. It validates the fleet, opens the
//! simulator's Zenoh session, starts one agent per vehicle (child processes, in-process
//! tasks, or none when they run elsewhere), waits for every agent's liveliness token, runs
//! the episode through the [`Bridge`], stops the agents, and writes the run folder.
//!
//! # Zenoh
//! Without a config file the simulator's session is a Zenoh *router* listening on
//! `tcp/127.0.0.1:<port chosen by the OS>` with multicast scouting off, so nothing leaves
//! loopback, and every agent is a Zenoh *client* of it (the config is written to the run
//! folder as `zenoh-agents.json5` for child processes): one TCP link per agent, and the
//! router batches what it forwards to each, where a mesh of peers would carry N² links of
//! one message at a time (24 in-process agents: 42 → 120–160 steps/s on a fleet that does
//! not negotiate).
//! With `--zenoh FILE` the simulator and every agent start from that file as given, so it
//! must let them meet (the shipped `laptop.json5` and `router-client.json5` do).
//!
//! # No orphans
//! Child processes are spawned with kill-on-drop and their handles live in [`Children`],
//! which kills and reaps every child when the episode ends, on any error (including a panic
//! unwinding through it), and after Ctrl-C (the binary passes a signal future as
//! `shutdown`). Each child's stdout and stderr go to `agents/<id>.log` in the run folder.

use crate::bridge::{Bridge, BridgeError, ClockOptions, Progress};
use crate::check::{check_fleet, FleetCheckError, FleetWarning};
use crate::record::{metrics, Metrics, RunFacts};
use crate::world::{SimWorld, WorldError};
use cape_planner::fleet::{Fleet, FleetError};
use cape_protocol::{AgentId, FleetId};
use std::future::Future;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;

/// A shutdown signal handed to in-process agents: [`Shutdown::wait`] resolves once the
/// launcher asks them to stop (or is gone).
#[derive(Debug, Clone)]
pub struct Shutdown(watch::Receiver<bool>);

impl Shutdown {
    /// A signal and the sender that triggers it.
    pub fn new() -> (watch::Sender<bool>, Shutdown) {
        let (tx, rx) = watch::channel(false);
        (tx, Shutdown(rx))
    }

    /// Resolves when the signal is triggered or its sender dropped.
    pub async fn wait(mut self) {
        while !*self.0.borrow_and_update() {
            if self.0.changed().await.is_err() {
                return;
            }
        }
    }
}

/// Runs one agent in this process, on a Zenoh session of its own, until `shutdown`.
/// Implemented by the real agent's adapter and by [`crate::scripted::ScriptedRunner`].
pub trait AgentRunner: Send + Sync + 'static {
    /// Runs agent `id` of `fleet` on `session`; `seed` is the episode's extra seed (the
    /// agent mixes it into its planner's).
    fn run(
        &self,
        fleet: Arc<Fleet>,
        id: AgentId,
        seed: u64,
        session: zenoh::Session,
        shutdown: Shutdown,
    ) -> Pin<Box<dyn Future<Output = Result<(), String>> + Send>>;
}

/// How the agents are started.
#[derive(Clone)]
pub enum AgentLaunch {
    /// One child process per vehicle: `<program> run --fleet <fleet.toml> --id <id> --body sim
    /// --zenoh <cfg> --seed <N> --stop-on-stdin-close [--method M]`, its stdin a pipe held
    /// by this process.
    Processes {
        /// The agent binary (`cape-agent`, found next to `cape-sim` by default).
        program: PathBuf,
    },
    /// One tokio task per vehicle, each with its own Zenoh session.
    InProcess(Arc<dyn AgentRunner>),
    /// Nothing is started: the agents run elsewhere and join through Zenoh.
    External,
}

impl std::fmt::Debug for AgentLaunch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AgentLaunch::Processes { program } => write!(f, "Processes({})", program.display()),
            AgentLaunch::InProcess(_) => write!(f, "InProcess"),
            AgentLaunch::External => write!(f, "External"),
        }
    }
}

/// Everything `cape-sim run` needs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The fleet file.
    pub fleet_file: PathBuf,
    /// The run folder; default `<runs_dir>/<fleet>-seed<N>` with `--seed`, else
    /// `<runs_dir>/<fleet>-<UTC time>`.
    pub out: Option<PathBuf>,
    /// Where default run folders go (default `runs`).
    pub runs_dir: PathBuf,
    /// The episode's seed: passed to every agent (`--seed`), which mixes it with the fleet's
    /// `world.seed`; default 0 (the fleet's seed alone).
    pub seed: Option<u64>,
    /// The clock.
    pub clock: ClockOptions,
    /// A Zenoh JSON5 config for the simulator and every agent.
    pub zenoh: Option<PathBuf>,
    /// How the agents start.
    pub agents: AgentLaunch,
    /// The agents' method (`cape`, `planner-only`, ...), passed on as `--method`.
    pub method: Option<String>,
    /// How long to wait for every agent's liveliness token.
    pub start_timeout: Duration,
}

impl RunOptions {
    /// Options for `fleet_file` with the defaults: lockstep, 5 s deadline, agents as child
    /// processes of `cape-agent` found next to this executable, 30 s start timeout.
    pub fn new(fleet_file: impl Into<PathBuf>) -> RunOptions {
        RunOptions {
            fleet_file: fleet_file.into(),
            out: None,
            runs_dir: PathBuf::from("runs"),
            seed: None,
            clock: ClockOptions::default(),
            zenoh: None,
            agents: AgentLaunch::Processes {
                program: PathBuf::from("cape-agent"),
            },
            method: None,
            start_timeout: Duration::from_secs(30),
        }
    }
}

/// What a finished run produced.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The run folder.
    pub folder: PathBuf,
    /// The metrics written to `metrics.json`.
    pub metrics: Metrics,
    /// Warnings about the fleet.
    pub warnings: Vec<FleetWarning>,
    /// Files that could not be produced (e.g. `episode.png` when it cannot be drawn), with
    /// why.
    pub skipped: Vec<(String, String)>,
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The fleet file is unreadable or invalid (names file, line and key).
    #[error("{0}")]
    Fleet(#[from] FleetError),
    /// The simulator refuses the fleet (names file, line, agent and key).
    #[error("{0}")]
    Check(#[from] FleetCheckError),
    /// The fleet's vehicles cannot make a world.
    #[error("{file}: {source}")]
    World {
        /// The fleet file.
        file: String,
        /// Why.
        source: WorldError,
    },
    /// The `--zenoh` file is unreadable or invalid.
    #[error("{0}")]
    ZenohConfig(String),
    /// Zenoh failed at run time.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// An agent process could not be started.
    #[error("cannot start agent {agent} with {program}: {source}")]
    Spawn {
        /// The agent.
        agent: String,
        /// The program.
        program: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// An agent process exited before its liveliness token appeared.
    #[error("agent {agent} exited ({status}) before it came alive; see {log}")]
    AgentExited {
        /// The agent.
        agent: String,
        /// Its exit status.
        status: String,
        /// Its log file.
        log: String,
    },
    /// The bridge failed (e.g. the agents never came alive).
    #[error("{0}")]
    Bridge(#[from] BridgeError),
    /// A file of the run folder could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Interrupted (Ctrl-C) before the episode started.
    #[error("interrupted")]
    Interrupted,
}

impl RunError {
    /// The exit code of `cape-sim` for this error: 2 for bad input (fleet, Zenoh config),
    /// 130 when interrupted, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            RunError::Fleet(_)
            | RunError::Check(_)
            | RunError::World { .. }
            | RunError::ZenohConfig(_) => 2,
            RunError::Interrupted | RunError::Bridge(BridgeError::Interrupted) => 130,
            _ => 1,
        }
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// A fleet file, read, loaded and checked for the simulator.
#[derive(Debug, Clone)]
pub struct PreparedFleet {
    /// The fleet.
    pub fleet: Fleet,
    /// The file's text.
    pub text: String,
    /// Warnings about it.
    pub warnings: Vec<FleetWarning>,
}

/// Reads, loads and checks a fleet file (everything `cape-sim run` refuses before it starts
/// anything).
pub fn prepare_fleet(path: &Path) -> Result<PreparedFleet, RunError> {
    let fleet = Fleet::load(path)?;
    let text = std::fs::read_to_string(path).map_err(|source| {
        RunError::Fleet(FleetError::Read {
            file: path.display().to_string(),
            source,
        })
    })?;
    let warnings = check_fleet(&fleet, &path.display().to_string(), &text)?;
    Ok(PreparedFleet {
        fleet,
        text,
        warnings,
    })
}

/// The fleet file as recorded in the run folder (`fleet.toml`): the original keys with `map`
/// made absolute, so it loads from there (comments are not kept).
pub fn recorded_fleet_toml(prepared: &PreparedFleet, original: &Path) -> String {
    let mut table: toml::Table = match toml::from_str(&prepared.text) {
        Ok(t) => t,
        Err(_) => return prepared.text.clone(),
    };
    let map = std::fs::canonicalize(&prepared.fleet.map_path)
        .unwrap_or_else(|_| prepared.fleet.map_path.clone());
    table.insert("map".into(), toml::Value::String(map.display().to_string()));
    format!(
        "# The fleet of this run, from {}.\n{}",
        original.display(),
        toml::to_string(&table).unwrap_or_else(|_| prepared.text.clone())
    )
}

/// A JSON5 Zenoh config for an agent on this machine: a client of the simulator's router at
/// `endpoints`, multicast off (see [`cape_agent::zenoh_config::loopback_client`]).
pub fn agent_zenoh_json5(endpoints: &[String]) -> String {
    format!(
        "// Written by cape-sim for the agents of one run: clients of the simulator's router on loopback.\n{}\n",
        cape_agent::zenoh_config::client_json5(endpoints)
    )
}

/// The simulator's own Zenoh config: from `file`, or a loopback router on an OS-chosen port
/// with multicast off.
pub fn sim_zenoh_config(file: Option<&Path>) -> Result<zenoh::Config, RunError> {
    match file {
        Some(p) => cape_agent::zenoh_config::load(Some(p))
            .map_err(|e| RunError::ZenohConfig(e.to_string())),
        None => {
            let mut c = cape_agent::zenoh_config::loopback_peer(&[])
                .map_err(|e| RunError::ZenohConfig(e.to_string()))?;
            c.insert_json5("mode", "\"router\"")
                .map_err(|e| RunError::ZenohConfig(e.to_string()))?;
            Ok(c)
        }
    }
}

/// The agent binary next to the running executable (or one folder up, for test binaries
/// in `target/*/deps`).
pub fn find_agent_binary(name: &str) -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let file = format!("{name}{}", std::env::consts::EXE_SUFFIX);
    let mut dir = exe.parent();
    for _ in 0..2 {
        let d = dir?;
        let candidate = d.join(&file);
        if candidate.is_file() {
            return Some(candidate);
        }
        dir = d.parent();
    }
    None
}

/// The default run folder: `<runs>/<fleet>-seed<N>` or `<runs>/<fleet>-<UTC time>`, with a
/// `-2`, `-3`... suffix when it exists.
pub fn default_run_folder(runs: &Path, fleet: &str, seed: Option<u64>) -> PathBuf {
    let base = match seed {
        Some(s) => format!("{fleet}-seed{s}"),
        None => format!("{fleet}-{}", utc_stamp()),
    };
    let mut p = runs.join(&base);
    let mut n = 2;
    while p.exists() {
        p = runs.join(format!("{base}-{n}"));
        n += 1;
    }
    p
}

/// `YYYYMMDD-HHMMSS` in UTC, from the system clock.
fn utc_stamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60
    )
}

/// The child processes of a run. Dropping it kills them all (kill-on-drop); [`Children::stop`]
/// kills and reaps them, waiting at most a moment for each.
#[derive(Debug, Default)]
pub struct Children {
    children: Vec<(String, PathBuf, tokio::process::Child)>,
}

impl Children {
    /// Spawns one agent process per id.
    pub fn spawn(
        program: &Path,
        ids: &[AgentId],
        fleet_file: &Path,
        zenoh_file: &Path,
        seed: u64,
        method: Option<&str>,
        logs: &Path,
    ) -> Result<Children, RunError> {
        std::fs::create_dir_all(logs).map_err(io_err(logs))?;
        let mut out = Children::default();
        for id in ids {
            let log = logs.join(format!("{id}.log"));
            let file = std::fs::File::create(&log).map_err(io_err(&log))?;
            let file2 = file.try_clone().map_err(io_err(&log))?;
            let mut cmd = tokio::process::Command::new(program);
            cmd.arg("run")
                .arg("--fleet")
                .arg(fleet_file)
                .arg("--id")
                .arg(id.as_str())
                .arg("--body")
                .arg("sim")
                .arg("--zenoh")
                .arg(zenoh_file)
                .arg("--seed")
                .arg(seed.to_string())
                .arg("--stop-on-stdin-close");
            if let Some(m) = method {
                cmd.arg("--method").arg(m);
            }
            // The child's stdin is a pipe this process holds open (in `Child`): when this
            // process ends, however it ends, the pipe closes and the agent stops.
            cmd.stdin(std::process::Stdio::piped())
                .stdout(file)
                .stderr(file2)
                .kill_on_drop(true);
            let child = cmd.spawn().map_err(|source| RunError::Spawn {
                agent: id.to_string(),
                program: program.display().to_string(),
                source,
            })?;
            tracing::info!(agent = %id, pid = child.id(), "agent process started");
            out.children.push((id.to_string(), log, child));
        }
        Ok(out)
    }

    /// The first child that has exited, with its status and log file.
    pub fn exited(&mut self) -> Option<(String, String, PathBuf)> {
        for (id, log, child) in &mut self.children {
            if let Ok(Some(status)) = child.try_wait() {
                return Some((id.clone(), status.to_string(), log.clone()));
            }
        }
        None
    }

    /// Process ids by agent (for tests and people).
    pub fn pids(&self) -> Vec<(String, Option<u32>)> {
        self.children
            .iter()
            .map(|(id, _, c)| (id.clone(), c.id()))
            .collect()
    }

    /// Kills every child still running and reaps it.
    pub async fn stop(&mut self) {
        for (id, _, child) in &mut self.children {
            if let Ok(None) = child.try_wait() {
                if let Err(e) = child.start_kill() {
                    tracing::debug!(agent = %id, error = %e, "kill");
                }
            }
        }
        for (id, _, child) in &mut self.children {
            match tokio::time::timeout(Duration::from_secs(5), child.wait()).await {
                Ok(Ok(status)) => tracing::debug!(agent = %id, %status, "agent process ended"),
                Ok(Err(e)) => tracing::warn!(agent = %id, error = %e, "waiting for an agent"),
                Err(_) => tracing::warn!(agent = %id, "agent process did not end after kill"),
            }
        }
        self.children.clear();
    }
}

/// In-process agent tasks and the signal that stops them.
struct Tasks {
    stop: watch::Sender<bool>,
    handles: Vec<(String, tokio::task::JoinHandle<Result<(), String>>)>,
}

impl Tasks {
    async fn stop(self) {
        let _ = self.stop.send(true);
        for (id, mut h) in self.handles {
            match tokio::time::timeout(Duration::from_secs(5), &mut h).await {
                Ok(Ok(Ok(()))) => {}
                Ok(Ok(Err(e))) => tracing::warn!(agent = %id, error = %e, "agent task failed"),
                Ok(Err(e)) => tracing::warn!(agent = %id, error = %e, "agent task panicked"),
                Err(_) => {
                    tracing::warn!(agent = %id, "agent task did not stop; aborting it");
                    h.abort();
                }
            }
        }
    }
}

/// Runs one episode as `cape-sim run` does; `progress` is called after every step and
/// `shutdown` (e.g. Ctrl-C) aborts the episode, still writing the run folder.
pub async fn run(
    opts: &RunOptions,
    mut progress: impl FnMut(&Progress),
    shutdown: impl Future<Output = ()>,
) -> Result<RunOutcome, RunError> {
    tokio::pin!(shutdown);
    let prepared = prepare_fleet(&opts.fleet_file)?;
    let fleet = Arc::new(prepared.fleet.clone());
    // (The warnings go back to the caller in the outcome; the CLI prints them once.)
    for w in &prepared.warnings {
        tracing::debug!("{w}");
    }
    let mut world = SimWorld::from_fleet(&fleet).map_err(|source| RunError::World {
        file: opts.fleet_file.display().to_string(),
        source,
    })?;
    let fid = FleetId::new(fleet.name.as_str()).map_err(|e| RunError::World {
        file: opts.fleet_file.display().to_string(),
        source: WorldError::DuplicateId(e.to_string()),
    })?;
    let ids: Vec<AgentId> = world.vehicles().iter().map(|v| v.id.clone()).collect();

    let folder = match &opts.out {
        Some(p) => p.clone(),
        None => default_run_folder(&opts.runs_dir, &fleet.name, opts.seed),
    };
    std::fs::create_dir_all(&folder).map_err(io_err(&folder))?;
    let fleet_copy = folder.join("fleet.toml");
    std::fs::write(
        &fleet_copy,
        recorded_fleet_toml(&prepared, &opts.fleet_file),
    )
    .map_err(io_err(&fleet_copy))?;

    let config = sim_zenoh_config(opts.zenoh.as_deref())?;
    let session = zenoh::open(config)
        .await
        .map_err(|e| RunError::Zenoh(e.to_string()))?;
    let result = run_on_session(
        opts,
        &fleet,
        &prepared,
        &fid,
        &ids,
        &mut world,
        &folder,
        &session,
        &mut progress,
        &mut shutdown,
    )
    .await;
    if let Err(e) = session.close().await {
        tracing::debug!(error = %e, "closing the simulator's session");
    }
    result
}

#[allow(clippy::too_many_arguments)]
async fn run_on_session(
    opts: &RunOptions,
    fleet: &Arc<Fleet>,
    prepared: &PreparedFleet,
    fid: &FleetId,
    ids: &[AgentId],
    world: &mut SimWorld,
    folder: &Path,
    session: &zenoh::Session,
    progress: &mut impl FnMut(&Progress),
    shutdown: &mut Pin<&mut impl Future<Output = ()>>,
) -> Result<RunOutcome, RunError> {
    let mut bridge = Bridge::open(session, fid.clone(), ids.iter().cloned()).await?;
    let endpoints = cape_agent::zenoh_config::listen_endpoints(session).await;
    tracing::info!(?endpoints, "simulator listening");

    // Each vehicle's steps alone, planned while the agents start.
    let f = fleet.clone();
    let agent_seed = opts.seed.unwrap_or(0);
    let seed = fleet.world.seed ^ agent_seed;
    let optimal =
        tokio::task::spawn_blocking(move || crate::optimal::optimal_steps_alone(&f, seed));

    let mut children = Children::default();
    let mut tasks: Option<Tasks> = None;
    // The agents' Zenoh config: the given file, or a loopback peer connecting here (also
    // written for agents started elsewhere: `--zenoh <run>/zenoh-agents.json5`).
    let zenoh_file = match &opts.zenoh {
        Some(p) => std::fs::canonicalize(p).unwrap_or_else(|_| p.clone()),
        None => {
            let p = folder.join("zenoh-agents.json5");
            std::fs::write(&p, agent_zenoh_json5(&endpoints)).map_err(io_err(&p))?;
            p
        }
    };
    match &opts.agents {
        AgentLaunch::Processes { program } => {
            let fleet_file =
                std::fs::canonicalize(&opts.fleet_file).unwrap_or_else(|_| opts.fleet_file.clone());
            children = Children::spawn(
                program,
                ids,
                &fleet_file,
                &zenoh_file,
                agent_seed,
                opts.method.as_deref(),
                &folder.join("agents"),
            )?;
        }
        AgentLaunch::InProcess(runner) => {
            let (stop, signal) = Shutdown::new();
            let mut handles = Vec::new();
            for id in ids {
                let config = match &opts.zenoh {
                    Some(p) => cape_agent::zenoh_config::load(Some(p)),
                    None => cape_agent::zenoh_config::loopback_client(&endpoints),
                }
                .map_err(|e| RunError::ZenohConfig(e.to_string()))?;
                let s = zenoh::open(config)
                    .await
                    .map_err(|e| RunError::Zenoh(e.to_string()))?;
                let fut = runner.run(
                    fleet.clone(),
                    id.clone(),
                    agent_seed,
                    s.clone(),
                    signal.clone(),
                );
                let h = tokio::spawn(async move {
                    let r = fut.await;
                    let _ = s.close().await;
                    r
                });
                handles.push((id.to_string(), h));
            }
            tasks = Some(Tasks { stop, handles });
        }
        AgentLaunch::External => {
            tracing::info!(config = %zenoh_file.display(), "waiting for agents started elsewhere");
        }
    }

    let outcome = async {
        // Wait for every agent's token, watching for children that die first.
        {
            let watch_children = async {
                loop {
                    if let Some(x) = children.exited() {
                        return x;
                    }
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            };
            tokio::select! {
                r = bridge.wait_for_agents(opts.start_timeout, &mut *shutdown) => r?,
                (agent, status, log) = watch_children => {
                    return Err(RunError::AgentExited {
                        agent,
                        status,
                        log: log.display().to_string(),
                    });
                }
            }
        }
        let rec = bridge
            .run(world, &opts.clock, &mut *progress, &mut *shutdown)
            .await;
        Ok(rec)
    }
    .await;

    // Stop the agents whatever happened.
    children.stop().await;
    if let Some(t) = tasks {
        t.stop().await;
    }
    let rec = outcome?;

    let optimal_steps = optimal.await.unwrap_or_default();
    let facts = RunFacts {
        fleet: fleet.name.clone(),
        seed: opts.seed.unwrap_or(fleet.world.seed),
        method: opts.method.clone(),
        realtime: matches!(opts.clock.mode, crate::bridge::ClockMode::Realtime { .. }),
        optimal_steps,
    };
    let m = metrics(world, &rec, &facts);
    let skipped = crate::runfolder::write(folder, fleet, world, &rec, &m)
        .map_err(|(path, source)| RunError::Io { path, source })?;
    Ok(RunOutcome {
        folder: folder.to_path_buf(),
        metrics: m,
        warnings: prepared.warnings.clone(),
        skipped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamp_has_the_shape() {
        let s = utc_stamp();
        assert_eq!(s.len(), 15, "{s}");
        assert_eq!(&s[8..9], "-");
        assert!(s.starts_with("20"), "{s}");
    }

    #[test]
    fn agent_config_parses_and_connects() {
        let text = agent_zenoh_json5(&["tcp/127.0.0.1:4242".to_string()]);
        let c = cape_agent::zenoh_config::parse(&text, "x").unwrap();
        assert!(c.get_json("mode").unwrap().contains("client"));
        let connect = c.get_json("connect/endpoints").unwrap();
        assert!(connect.contains("127.0.0.1:4242"), "{connect}");
        assert!(c
            .get_json("scouting/multicast/enabled")
            .unwrap()
            .contains("false"));
    }

    #[test]
    fn the_sim_config_is_a_loopback_router() {
        let c = sim_zenoh_config(None).unwrap();
        assert!(c.get_json("mode").unwrap().contains("router"));
        assert!(c
            .get_json("listen/endpoints")
            .unwrap()
            .contains("127.0.0.1:0"));
    }

    #[test]
    fn the_recorded_fleet_loads_from_anywhere() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../fleet_configs/parking_lot_3car.toml"
        );
        let p = prepare_fleet(Path::new(path)).unwrap();
        let text = recorded_fleet_toml(&p, Path::new(path));
        let dir = std::env::temp_dir().join(format!("cape-sim-eff-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("fleet.toml");
        std::fs::write(&f, text).unwrap();
        let again = Fleet::load(&f).unwrap();
        assert_eq!(again.world, p.fleet.world);
        assert_eq!(again.agents, p.fleet.agents);
        assert_eq!(again.map, p.fleet.map);
    }
}
