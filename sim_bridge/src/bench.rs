//! `cape-sim bench` (design §10): every episode of a suite under every method, episodes in
//! parallel, each a whole `cape-sim run` with its run folder kept, then the results table.
//!
//! Nothing runs before everything is checked: the suite (its generator, its explicit
//! episodes), every episode's fleet as `cape-sim run` would check it, and the methods. An
//! episode that fails to run is reported as crashed and the others still run.

use crate::launch::{prepare_fleet, run, AgentLaunch, RunOptions};
use crate::record::Metrics;
use crate::world::Outcome;
use cape_agent::{Languages, Method};
use cape_planner::suite::{Suite, SuiteError, SuiteOptions};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A method of the evaluation: an agent method, or `cape-llm` (the full pipeline with the
/// fleet's configured OpenAI-compatible endpoint for every language step).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BenchMethod {
    /// One of the agent's methods (offline backend for `cape` and the ablations).
    Agent(Method),
    /// `cape` with every language step on the `openai` backend.
    CapeLlm,
}

impl BenchMethod {
    /// Its name in the table and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            BenchMethod::Agent(m) => m.name(),
            BenchMethod::CapeLlm => "cape-llm",
        }
    }

    /// The agent method the episode's agents run.
    fn agent_method(self) -> Method {
        match self {
            BenchMethod::Agent(m) => m,
            BenchMethod::CapeLlm => Method::Cape,
        }
    }

    /// The default methods of `cape-sim bench`: the offline ones.
    pub fn defaults() -> Vec<BenchMethod> {
        Method::ALL.into_iter().map(BenchMethod::Agent).collect()
    }
}

impl std::str::FromStr for BenchMethod {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "cape-llm" {
            return Ok(BenchMethod::CapeLlm);
        }
        s.parse::<Method>().map(BenchMethod::Agent).map_err(|_| {
            format!(
                "unknown method {s:?} (known: {}, cape-llm)",
                Method::ALL.map(Method::name).join(", ")
            )
        })
    }
}

/// Everything `cape-sim bench` needs.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// The suite file.
    pub suite: PathBuf,
    /// The methods, in table order.
    pub methods: Vec<BenchMethod>,
    /// Run only the first N episodes.
    pub episodes: Option<usize>,
    /// Draw generated episodes from this seed instead of the suite's.
    pub seed: Option<u64>,
    /// Where the episode fleets and run folders go.
    pub out: PathBuf,
    /// Episodes run at once.
    pub jobs: usize,
    /// How each episode's agents start: in-process tasks (the real agent) or child
    /// processes of this agent binary.
    pub agent_bin: Option<PathBuf>,
    /// Lockstep deadline per step.
    pub deadline: std::time::Duration,
}

/// Why a bench was refused before any episode ran.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BenchError {
    /// The suite file is wrong.
    #[error(transparent)]
    Suite(#[from] SuiteError),
    /// An episode is impossible (its fleet fails the simulator's checks).
    #[error("{suite}: episode {episode}: {reason}")]
    Episode {
        /// Where the episode comes from.
        suite: String,
        /// The episode.
        episode: String,
        /// Why.
        reason: String,
    },
    /// A method cannot run with this suite (cape-llm without a usable endpoint setting).
    #[error("method {method}: {reason}")]
    Method {
        /// The method.
        method: &'static str,
        /// Why.
        reason: String,
    },
    /// The output folder could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
}

impl BenchError {
    /// The process exit code: 2 for bad input, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            BenchError::Io { .. } => 1,
            _ => 2,
        }
    }
}

/// How one episode under one method ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeOutcome {
    /// Every vehicle arrived or exited, nothing collided.
    Success,
    /// Something collided.
    Collision,
    /// A vehicle was still on its way at `max_steps`.
    Timeout,
    /// An agent went away, or the episode could not run at all.
    Crashed,
}

/// One episode under one method.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeResult {
    /// The episode's name.
    pub episode: String,
    /// The method.
    pub method: &'static str,
    /// How it ended.
    pub outcome: EpisodeOutcome,
    /// The episode's SEL term: success × mean over vehicles of optimal / actual steps (%).
    pub sel: f64,
    /// Steps executed.
    pub steps: u64,
    /// Vehicle–vehicle contacts.
    pub collisions_vehicle: u64,
    /// Vehicle–obstacle contacts (the boundary included).
    pub collisions_obstacle: u64,
    /// Negotiation sessions.
    pub negotiations: u64,
    /// Mean decision latency over the vehicles that decided, ms.
    pub decision_ms_mean: f64,
    /// Tokens used.
    pub tokens: u64,
    /// Wall-clock time, ms.
    pub wall_ms: f64,
    /// The run folder.
    pub folder: PathBuf,
    /// Why it could not run, when it could not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl EpisodeResult {
    /// The result of an episode that ran.
    pub fn from_metrics(episode: &str, method: &'static str, m: &Metrics, folder: &Path) -> Self {
        let obstacle = |b: &str| b.starts_with("obstacle:");
        let collisions_obstacle = m.collisions.iter().filter(|c| obstacle(&c.b)).count() as u64;
        let collisions_vehicle = m.collisions.len() as u64 - collisions_obstacle;
        let crashed = m.vehicles.iter().any(|v| v.outcome == Outcome::Crashed);
        let outcome = if m.success {
            EpisodeOutcome::Success
        } else if !m.collisions.is_empty() {
            EpisodeOutcome::Collision
        } else if crashed {
            EpisodeOutcome::Crashed
        } else {
            EpisodeOutcome::Timeout
        };
        let sel = if m.success {
            100.0 * efficiency(m)
        } else {
            0.0
        };
        let deciding: Vec<f64> = m
            .vehicles
            .iter()
            .filter(|v| v.decisions > 0)
            .map(|v| v.decision_ms_mean)
            .collect();
        EpisodeResult {
            episode: episode.to_string(),
            method,
            outcome,
            sel,
            steps: m.steps,
            collisions_vehicle,
            collisions_obstacle,
            negotiations: m.negotiations,
            decision_ms_mean: mean(&deciding),
            tokens: m.tokens,
            wall_ms: m.wall_ms,
            folder: folder.to_path_buf(),
            error: None,
        }
    }

    /// The result of an episode that could not run.
    pub fn crashed(episode: &str, method: &'static str, folder: &Path, error: String) -> Self {
        EpisodeResult {
            episode: episode.to_string(),
            method,
            outcome: EpisodeOutcome::Crashed,
            sel: 0.0,
            steps: 0,
            collisions_vehicle: 0,
            collisions_obstacle: 0,
            negotiations: 0,
            decision_ms_mean: 0.0,
            tokens: 0,
            wall_ms: 0.0,
            folder: folder.to_path_buf(),
            error: Some(error),
        }
    }
}

/// Mean over vehicles of optimal / actual steps, each at most 1 (a vehicle that beat the
/// planner's shortest candidate alone counts as optimal); a vehicle with no optimal figure
/// counts as 1 (no path alone means the planner, not the method, was short).
fn efficiency(m: &Metrics) -> f64 {
    let ratios: Vec<f64> = m
        .vehicles
        .iter()
        .map(|v| match v.optimal_steps {
            Some(o) if v.steps > 0 => (o as f64 / v.steps as f64).min(1.0),
            _ => 1.0,
        })
        .collect();
    mean(&ratios)
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// One method's row of the table (design §12's `--json` method object).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodSummary {
    /// The method.
    pub method: &'static str,
    /// Episodes run.
    pub episodes: u64,
    /// Success rate, %.
    pub sr: f64,
    /// Success weighted by efficiency, %.
    pub sel: f64,
    /// Vehicle–vehicle contacts over all episodes.
    pub collisions_vehicle: u64,
    /// Vehicle–obstacle contacts over all episodes.
    pub collisions_obstacle: u64,
    /// Episodes that ended at `max_steps` with a vehicle on its way.
    pub timeouts: u64,
    /// Episodes with an agent gone, or that could not run.
    pub crashed: u64,
    /// Mean negotiation sessions per episode.
    pub negotiations_per_episode: f64,
    /// Mean decision latency over the episodes that decided, ms.
    pub decision_ms_mean: f64,
    /// Mean tokens per episode.
    pub tokens_per_episode: f64,
}

/// The rows of the table, one per method in `methods` order, from the episode results.
pub fn summarize(methods: &[BenchMethod], results: &[EpisodeResult]) -> Vec<MethodSummary> {
    methods
        .iter()
        .map(|m| {
            let rs: Vec<&EpisodeResult> = results.iter().filter(|r| r.method == m.name()).collect();
            let n = rs.len() as u64;
            let count = |o: EpisodeOutcome| rs.iter().filter(|r| r.outcome == o).count() as u64;
            let per_episode = |f: &dyn Fn(&EpisodeResult) -> f64| {
                mean(&rs.iter().map(|r| f(r)).collect::<Vec<_>>())
            };
            let deciding: Vec<f64> = rs
                .iter()
                .filter(|r| r.decision_ms_mean > 0.0)
                .map(|r| r.decision_ms_mean)
                .collect();
            MethodSummary {
                method: m.name(),
                episodes: n,
                sr: if n == 0 {
                    0.0
                } else {
                    100.0 * count(EpisodeOutcome::Success) as f64 / n as f64
                },
                sel: per_episode(&|r| r.sel),
                collisions_vehicle: rs.iter().map(|r| r.collisions_vehicle).sum(),
                collisions_obstacle: rs.iter().map(|r| r.collisions_obstacle).sum(),
                timeouts: count(EpisodeOutcome::Timeout),
                crashed: count(EpisodeOutcome::Crashed),
                negotiations_per_episode: per_episode(&|r| r.negotiations as f64),
                decision_ms_mean: mean(&deciding),
                tokens_per_episode: per_episode(&|r| r.tokens as f64),
            }
        })
        .collect()
}

/// The results table (design §10), as printed on stdout.
pub fn results_table(suite: &str, episodes: usize, rows: &[MethodSummary]) -> String {
    let mut out = format!("suite {suite}: {episodes} episodes per method\n");
    out.push_str(&format!(
        "{:<17} {:>8} {:>6} {:>6} {:>8} {:>8} {:>8} {:>7} {:>8} {:>11} {:>9}\n",
        "method",
        "episodes",
        "SR %",
        "SEL %",
        "coll v-v",
        "coll v-o",
        "timeouts",
        "crashed",
        "negot/ep",
        "decision ms",
        "tokens/ep"
    ));
    for r in rows {
        out.push_str(&format!(
            "{:<17} {:>8} {:>6.1} {:>6.1} {:>8} {:>8} {:>8} {:>7} {:>8.2} {:>11.1} {:>9.0}\n",
            r.method,
            r.episodes,
            r.sr,
            r.sel,
            r.collisions_vehicle,
            r.collisions_obstacle,
            r.timeouts,
            r.crashed,
            r.negotiations_per_episode,
            r.decision_ms_mean,
            r.tokens_per_episode
        ));
    }
    out
}

/// `--json FILE`: the suite, one object per method, one per episode and method.
#[derive(Debug, Serialize)]
pub struct BenchReport {
    /// The suite's name.
    pub suite: String,
    /// The suite file.
    pub suite_file: PathBuf,
    /// The seed generated episodes were drawn from, when overridden.
    pub seed: Option<u64>,
    /// The rows.
    pub methods: Vec<MethodSummary>,
    /// Every episode under every method.
    pub episodes: Vec<EpisodeResult>,
}

/// A suite checked and ready to run: each episode with its fleet file written under the
/// output folder.
#[derive(Debug)]
pub struct PreparedBench {
    /// The suite.
    pub suite: Suite,
    /// Per episode, in suite order, cut to `--episodes`.
    pub episodes: Vec<PreparedEpisode>,
}

/// One episode ready to run.
#[derive(Debug, Clone)]
pub struct PreparedEpisode {
    /// Its name.
    pub name: String,
    /// Its fleet file.
    pub fleet: PathBuf,
    /// The same with every language step on the `openai` backend, for `cape-llm`.
    pub llm_fleet: Option<PathBuf>,
}

/// Loads the suite, checks every episode and method, and writes each episode's fleet file
/// to `<out>/fleets/<episode>.toml`. Nothing has run when this returns an error.
pub fn prepare(opts: &BenchOptions) -> Result<PreparedBench, BenchError> {
    let suite = Suite::load(&opts.suite, SuiteOptions { seed: opts.seed })?;
    let llm = opts.methods.contains(&BenchMethod::CapeLlm);
    // Every episode shares the suite fleet's `[language]`: check cape-llm's needs once.
    if llm {
        check_llm(&suite)?;
    }
    let take = opts
        .episodes
        .unwrap_or(usize::MAX)
        .min(suite.episodes.len());
    let fleets = opts.out.join("fleets");
    std::fs::create_dir_all(&fleets).map_err(|source| BenchError::Io {
        path: fleets.display().to_string(),
        source,
    })?;
    let mut episodes = Vec::with_capacity(take);
    for ep in &suite.episodes[..take] {
        let refuse = |reason: String| BenchError::Episode {
            suite: ep.at.to_string(),
            episode: ep.name.clone(),
            reason,
        };
        let text = suite.episode_fleet_toml(ep)?;
        let fleet = write_file(fleets.join(format!("{}.toml", ep.name)), &text)?;
        // The checks `cape-sim run` makes, on the file the episode will run from.
        prepare_fleet(&fleet).map_err(|e| refuse(e.to_string()))?;
        let llm_fleet = if llm {
            let text = all_steps_openai(&text).map_err(|e| refuse(e.to_string()))?;
            Some(write_file(
                fleets.join(format!("{}-llm.toml", ep.name)),
                &text,
            )?)
        } else {
            None
        };
        episodes.push(PreparedEpisode {
            name: ep.name.clone(),
            fleet,
            llm_fleet,
        });
    }
    Ok(PreparedBench { suite, episodes })
}

fn write_file(path: PathBuf, text: &str) -> Result<PathBuf, BenchError> {
    match std::fs::write(&path, text) {
        Ok(()) => Ok(path),
        Err(source) => Err(BenchError::Io {
            path: path.display().to_string(),
            source,
        }),
    }
}

/// The fleet text with `[language]` sending every step to the `openai` backend (the
/// endpoint's `[language.openai]` table kept).
fn all_steps_openai(text: &str) -> Result<String, toml::ser::Error> {
    let mut table: toml::Table = toml::from_str(text).unwrap_or_default();
    let language = table
        .entry("language")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let Some(l) = language.as_table_mut() {
        for step in ["utterance", "goal", "instruction", "program"] {
            l.remove(step);
        }
        l.insert("backend".into(), toml::Value::String("openai".into()));
    }
    toml::to_string(&table)
}

/// `cape-llm` needs the suite's fleet to configure the endpoint (`[language.openai]`) and a
/// build of the agent that has the backend.
fn check_llm(suite: &Suite) -> Result<(), BenchError> {
    let fleet = &suite.fleet;
    let refuse = |reason: String| BenchError::Method {
        method: "cape-llm",
        reason,
    };
    if fleet.language.openai.is_none() {
        return Err(refuse(format!(
            "the suite's fleet {} has no [language.openai] table naming the endpoint",
            suite.fleet_file.display()
        )));
    }
    let mut cfg = fleet.language.clone();
    cfg.backend = cape_planner::fleet::Backend::Openai;
    cfg.utterance = cfg.backend;
    cfg.goal = cfg.backend;
    cfg.instruction = cfg.backend;
    cfg.program = cfg.backend;
    Languages::from_config(&cfg)
        .map(|_| ())
        .map_err(|e| refuse(e.to_string()))
}

/// Progress of a bench: called after each finished episode with (done, total, the result).
pub trait BenchProgress: Send {
    /// One more episode is done.
    fn episode_done(&mut self, done: usize, total: usize, result: &EpisodeResult);
}

impl<F: FnMut(usize, usize, &EpisodeResult) + Send> BenchProgress for F {
    fn episode_done(&mut self, done: usize, total: usize, result: &EpisodeResult) {
        self(done, total, result)
    }
}

/// Runs every prepared episode under every method, `opts.jobs` at a time, and returns the
/// results in (method, episode) order. `shutdown` stops it early: the episodes in flight
/// end as aborted, the rest do not start.
pub async fn run_bench(
    opts: &BenchOptions,
    prepared: &PreparedBench,
    progress: &mut dyn BenchProgress,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> Vec<EpisodeResult> {
    let mut jobs: Vec<(BenchMethod, String, PathBuf)> = Vec::new();
    for m in &opts.methods {
        for ep in &prepared.episodes {
            let fleet = match (m, &ep.llm_fleet) {
                (BenchMethod::CapeLlm, Some(llm)) => llm.clone(),
                _ => ep.fleet.clone(),
            };
            jobs.push((*m, ep.name.clone(), fleet));
        }
    }
    let total = jobs.len();
    let limit = Arc::new(tokio::sync::Semaphore::new(opts.jobs.max(1)));
    let mut set = tokio::task::JoinSet::new();
    for (index, (method, episode, fleet)) in jobs.into_iter().enumerate() {
        let folder = opts.out.join(method.name()).join(&episode);
        let run_opts = episode_run_options(opts, method, &fleet, &folder);
        let limit = limit.clone();
        let mut stop = shutdown.clone();
        set.spawn(async move {
            let result = match limit.acquire_owned().await {
                Err(_) => EpisodeResult::crashed(&episode, method.name(), &folder, "not started".into()),
                Ok(_permit) if *stop.borrow() => {
                    EpisodeResult::crashed(&episode, method.name(), &folder, "interrupted before it started".into())
                }
                Ok(_permit) => {
                    let stopped = async move {
                        let _ = stop.wait_for(|s| *s).await;
                    };
                    match run(&run_opts, |_| {}, stopped).await {
                        Ok(out) => EpisodeResult::from_metrics(&episode, method.name(), &out.metrics, &out.folder),
                        Err(e) => {
                            tracing::warn!(%episode, method = method.name(), error = %e, "episode failed to run");
                            EpisodeResult::crashed(&episode, method.name(), &folder, e.to_string())
                        }
                    }
                }
            };
            (index, result)
        });
    }
    let mut results: Vec<Option<EpisodeResult>> = vec![None; total];
    let mut done = 0;
    while let Some(joined) = set.join_next().await {
        match joined {
            Ok((index, result)) => {
                done += 1;
                progress.episode_done(done, total, &result);
                if let Some(slot) = results.get_mut(index) {
                    *slot = Some(result);
                }
            }
            Err(e) => tracing::error!(error = %e, "an episode's task failed"),
        }
    }
    // A task that panicked left its slot empty: report it as crashed rather than lose it.
    let mut out = Vec::with_capacity(total);
    let mut index = 0;
    for m in &opts.methods {
        for PreparedEpisode { name, .. } in &prepared.episodes {
            let r = results
                .get_mut(index)
                .and_then(Option::take)
                .unwrap_or_else(|| {
                    let folder = opts.out.join(m.name()).join(name);
                    EpisodeResult::crashed(
                        name,
                        m.name(),
                        &folder,
                        "the episode's task panicked".into(),
                    )
                });
            out.push(r);
            index += 1;
        }
    }
    out
}

fn episode_run_options(
    opts: &BenchOptions,
    method: BenchMethod,
    fleet: &Path,
    folder: &Path,
) -> RunOptions {
    let mut r = RunOptions::new(fleet);
    r.out = Some(folder.to_path_buf());
    r.seed = Some(0);
    r.method = Some(method.agent_method().name().to_string());
    r.clock.deadline = opts.deadline;
    r.agents = match &opts.agent_bin {
        Some(program) => AgentLaunch::Processes {
            program: program.clone(),
        },
        None => AgentLaunch::InProcess(Arc::new(crate::agent::CapeAgentRunner {
            method: method.agent_method(),
        })),
    };
    r
}

/// The default output folder: `runs/bench-<suite>-<UTC time>`.
pub fn default_out(suite_file: &Path) -> PathBuf {
    let stem = suite_file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "suite".into());
    crate::launch::default_run_folder(Path::new("runs"), &format!("bench-{stem}"), None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{MessageCounts, VehicleMetrics};
    use crate::world::{Collision, EndReason};

    fn vehicle(id: &str, outcome: Outcome, steps: u64, optimal: Option<u64>) -> VehicleMetrics {
        VehicleMetrics {
            id: id.into(),
            outcome,
            steps,
            optimal_steps: optimal,
            collisions: 0,
            negotiations: 1,
            decision_ms_mean: 2.0,
            decisions: 1,
            tokens: 0,
            moves: steps,
            holds: 0,
            distance: 0.0,
            rejected: 0,
            missed: 0,
            answer_ms_mean: 0.0,
            answer_ms_max: 0.0,
        }
    }

    fn metrics(vehicles: Vec<VehicleMetrics>, collisions: Vec<(&str, &str)>) -> Metrics {
        let success = collisions.is_empty()
            && vehicles
                .iter()
                .all(|v| matches!(v.outcome, Outcome::Arrived | Outcome::Exited));
        Metrics {
            success,
            steps: vehicles.iter().map(|v| v.steps).max().unwrap_or(0),
            tokens: 10,
            vehicles,
            collisions: collisions
                .into_iter()
                .map(|(a, b)| Collision {
                    step: 5,
                    a: a.into(),
                    b: b.into(),
                })
                .collect(),
            fleet: "t".into(),
            seed: 0,
            method: None,
            clock: "lockstep".into(),
            end: EndReason::AllDone,
            negotiations: 2,
            decisions: 2,
            wall_ms: 100.0,
            steps_per_s: 10.0,
            messages: MessageCounts::default(),
        }
    }

    #[test]
    fn sr_and_sel_follow_the_definitions() {
        let cape = BenchMethod::Agent(Method::Cape);
        let p = Path::new("f");
        let r = |name: &str, m: &Metrics| EpisodeResult::from_metrics(name, "cape", m, p);
        let results = vec![
            // Both optimal: SEL term 100.
            r(
                "a",
                &metrics(
                    vec![
                        vehicle("1", Outcome::Arrived, 10, Some(10)),
                        vehicle("2", Outcome::Exited, 20, Some(20)),
                    ],
                    vec![],
                ),
            ),
            // One at half speed: (1 + 0.5) / 2 = 75; a vehicle faster than the planner's
            // estimate counts as 1, not more.
            r(
                "b",
                &metrics(
                    vec![
                        vehicle("1", Outcome::Arrived, 20, Some(10)),
                        vehicle("2", Outcome::Arrived, 8, Some(10)),
                    ],
                    vec![],
                ),
            ),
            // A collision with an obstacle and one between vehicles: a failure, SEL 0.
            r(
                "c",
                &metrics(
                    vec![
                        vehicle("1", Outcome::Collided, 5, Some(10)),
                        vehicle("2", Outcome::Collided, 5, Some(10)),
                    ],
                    vec![("1", "2"), ("1", "obstacle:fence_north")],
                ),
            ),
            // Still driving at max_steps: a timeout.
            r(
                "d",
                &metrics(
                    vec![
                        vehicle("1", Outcome::Timeout, 400, Some(10)),
                        vehicle("2", Outcome::Arrived, 10, Some(10)),
                    ],
                    vec![],
                ),
            ),
            EpisodeResult::crashed("e", "cape", p, "boom".into()),
        ];
        assert_eq!(results[1].sel, 75.0);
        assert_eq!(results[2].outcome, EpisodeOutcome::Collision);
        assert_eq!(results[3].outcome, EpisodeOutcome::Timeout);
        let rows = summarize(&[cape, BenchMethod::Agent(Method::PlannerOnly)], &results);
        let c = &rows[0];
        assert_eq!(c.episodes, 5);
        assert_eq!(c.sr, 40.0);
        assert_eq!(c.sel, (100.0 + 75.0) / 5.0);
        assert_eq!((c.collisions_vehicle, c.collisions_obstacle), (1, 1));
        assert_eq!((c.timeouts, c.crashed), (1, 1));
        // Means per episode over the episodes that ran or not (a crashed one counts 0).
        assert_eq!(c.negotiations_per_episode, 8.0 / 5.0);
        assert_eq!(c.tokens_per_episode, 40.0 / 5.0);
        assert_eq!(c.decision_ms_mean, 2.0);
        // A method with no episodes is reported empty, not as NaN.
        assert_eq!(rows[1].episodes, 0);
        assert_eq!(rows[1].sr, 0.0);
        let table = results_table("t", 5, &rows);
        assert!(table.contains("cape"), "{table}");
        assert!(table.contains("40.0"), "{table}");
    }

    #[test]
    fn method_names_round_trip_and_unknown_ones_are_refused() {
        for m in BenchMethod::defaults()
            .into_iter()
            .chain([BenchMethod::CapeLlm])
        {
            assert_eq!(m.name().parse::<BenchMethod>(), Ok(m));
        }
        let e = "cape-gpt".parse::<BenchMethod>().unwrap_err();
        assert!(
            e.contains("unknown method \"cape-gpt\"") && e.contains("cape-llm"),
            "{e}"
        );
    }
}
