//! `cape-sim`: the simulated parking lot and its launcher (design §9, §11).
//!
//! ```text
//! cape-sim run <fleet.toml> [--out DIR] [--seed N] [--realtime] [--zenoh <cfg.json5>]
//!              [--in-process] [--method M] [--deadline-ms MS] [--start-timeout-s S]
//!              [--agent-bin PATH] [--no-spawn] [--scripted]
//! cape-sim bench <suite.toml> [--method M]... [--episodes N] [--json FILE] [--out DIR]
//!              [--seed N] [--jobs N] [--agent-bin PATH] [--deadline-ms MS]
//! cape-sim render <fleet.toml|scene.json> --png FILE
//! cape-sim check <fleet.toml>
//! ```
//!
//! Exit codes: 0 the episode ran (its success is in `metrics.json` and the summary), 1 a
//! runtime failure, 2 bad input (the message names the file, line and key), 130 interrupted.

use anyhow::Context as _;
use cape_sim::bridge::{ClockMode, ClockOptions};
use cape_sim::launch::{find_agent_binary, prepare_fleet, AgentLaunch, RunOptions};
use cape_sim::status::{summary_table, StatusLine};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// mimalloc rather than the system allocator (why: the workspace manifest).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "cape-sim",
    version,
    about = "CaPE fleet: the simulated parking lot, its Zenoh bridge and the agent launcher"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run one episode: start one agent per vehicle, play the world, write the run folder.
    Run(RunArgs),
    /// Run every episode of a suite under each method and print the results table.
    Bench(BenchArgs),
    /// Check a fleet file as `run` would, without starting anything.
    Check {
        /// The fleet file.
        fleet: PathBuf,
    },
    /// Draw a fleet (vehicles at their starts, with goals) or a scene file as a PNG.
    Render {
        /// A fleet file (`.toml`) or a scene file (`.json`).
        file: PathBuf,
        /// Where to write the PNG.
        #[arg(long)]
        png: PathBuf,
        /// `context` (the default: starts and goals, or a scene's candidates and peer
        /// paths) or `trajectory` (a scene peer's history, for goal inference; with --of).
        #[arg(long, default_value = "context", value_parser = ["context", "trajectory"])]
        view: String,
        /// The scene peer whose trajectory view to draw.
        #[arg(long, required_if_eq("view", "trajectory"))]
        of: Option<String>,
    },
}

#[derive(clap::Args)]
struct RunArgs {
    /// The fleet file (fleet_configs/*.toml).
    fleet: PathBuf,
    /// The run folder (default runs/<fleet>-seed<N> with --seed, else runs/<fleet>-<UTC time>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed of the episode: every agent mixes it with the fleet's world.seed (default 0).
    #[arg(long)]
    seed: Option<u64>,
    /// Tick at the fleet's step_hz regardless of agents instead of lockstep.
    #[arg(long)]
    realtime: bool,
    /// Zenoh JSON5 config for the simulator and every agent it starts.
    #[arg(long)]
    zenoh: Option<PathBuf>,
    /// Run the agents as tasks in this process (each with its own Zenoh session).
    #[arg(long)]
    in_process: bool,
    /// The agents' method: cape, planner-only, cape-single-path, cape-no-verify.
    #[arg(long)]
    method: Option<String>,
    /// Lockstep: longest wait for an agent's command, ms (then its vehicle holds).
    #[arg(long, default_value_t = 5000)]
    deadline_ms: u64,
    /// Lockstep: stop waiting for an agent after this many missed deadlines in a row.
    #[arg(long, default_value_t = 3)]
    silent_after: u32,
    /// How long to wait for every agent's liveliness token, seconds.
    #[arg(long, default_value_t = 30.0)]
    start_timeout_s: f64,
    /// The agent binary (default: cape-agent next to cape-sim).
    #[arg(long)]
    agent_bin: Option<PathBuf>,
    /// Start no agents: wait for the fleet's agents to join from elsewhere.
    #[arg(long, conflicts_with_all = ["in_process", "agent_bin", "scripted", "method"])]
    no_spawn: bool,
    /// Use scripted stand-in agents that drive straight to their goals and never negotiate
    /// (simulator tests and benchmarks; not CaPE).
    #[arg(long, conflicts_with = "method")]
    scripted: bool,
}

#[derive(clap::Args)]
struct BenchArgs {
    /// The suite file (fleet_configs/suites/*.toml).
    suite: PathBuf,
    /// A method: planner-only, cape, cape-single-path, cape-no-verify, cape-llm (repeat for
    /// several; default every offline method).
    #[arg(long = "method")]
    methods: Vec<String>,
    /// Run only the first N episodes of the suite.
    #[arg(long)]
    episodes: Option<usize>,
    /// Write the results as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Where the episode fleets and run folders go (default runs/bench-<suite>-<UTC time>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Draw the generated episodes from this seed instead of the suite's (fresh episodes).
    #[arg(long)]
    seed: Option<u64>,
    /// Episodes run at once (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Run each episode's agents as child processes of this binary (default: in-process
    /// tasks, each with its own Zenoh session).
    #[arg(long)]
    agent_bin: Option<PathBuf>,
    /// Lockstep: longest wait for an agent's command, ms.
    #[arg(long, default_value_t = 5000)]
    deadline_ms: u64,
}

fn main() {
    // Before any thread starts.
    cape_agent::zenoh_config::use_default_zenoh_runtime();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        // Zenoh's session logs an error for data that arrives on a key expression a closing
        // peer has just undeclared: at the end of every in-process episode, and harmless.
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,zenoh::api::session=off"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let code = match cli.command {
        Cmd::Check { fleet } => match prepare_fleet(&fleet) {
            Ok(p) => {
                for w in &p.warnings {
                    eprintln!("warning: {w}");
                }
                println!(
                    "{}: fleet {:?}, {} agents: ok",
                    fleet.display(),
                    p.fleet.name,
                    p.fleet.agents.len()
                );
                0
            }
            Err(e) => {
                eprintln!("error: {e}");
                e.exit_code()
            }
        },
        Cmd::Render {
            file,
            png,
            view,
            of,
        } => match cape_sim::render::render_file(
            &file,
            &match (view.as_str(), of) {
                ("trajectory", Some(peer)) => cape_sim::render::View::Trajectory { peer },
                _ => cape_sim::render::View::Context,
            },
        ) {
            Ok(bytes) => match std::fs::write(&png, bytes) {
                Ok(()) => {
                    println!("{}", png.display());
                    0
                }
                Err(e) => {
                    eprintln!("error: {}: {e}", png.display());
                    1
                }
            },
            Err(e) => {
                eprintln!("error: {e}");
                e.exit_code()
            }
        },
        Cmd::Bench(args) => match bench(args) {
            Ok(code) => code,
            Err(e) => {
                eprintln!("error: {e:#}");
                1
            }
        },
        Cmd::Run(args) => match run(args) {
            Ok(code) => code,
            Err(e) => {
                eprintln!("error: {e:#}");
                1
            }
        },
    };
    std::process::exit(code);
}

fn run(args: RunArgs) -> anyhow::Result<i32> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    rt.block_on(async move {
        // Bad input first: refuse the fleet before looking for agents or opening anything.
        let step_hz = match prepare_fleet(&args.fleet) {
            Ok(p) => p.fleet.world.step_hz,
            Err(e) => {
                eprintln!("error: {e}");
                return Ok(e.exit_code());
            }
        };
        // A method the agents would refuse is bad input too: say so before starting any.
        if let Some(m) = &args.method {
            if let Err(e) = m.parse::<cape_agent::Method>() {
                eprintln!("error: --method: {e}");
                return Ok(2);
            }
        }
        let agents = if args.no_spawn {
            AgentLaunch::External
        } else if args.in_process {
            if args.scripted {
                AgentLaunch::InProcess(Arc::new(cape_sim::scripted::ScriptedRunner::default()))
            } else {
                match cape_sim::agent::real_agent_runner(args.method.as_deref()) {
                    Ok(r) => AgentLaunch::InProcess(r),
                    Err(e) => {
                        eprintln!("error: {e}");
                        return Ok(2);
                    }
                }
            }
        } else {
            let name = if args.scripted { "cape-scripted-agent" } else { "cape-agent" };
            let program = match args.agent_bin.clone().or_else(|| find_agent_binary(name)) {
                Some(p) => p,
                None => {
                    eprintln!(
                        "error: cannot find {name} next to {}; build it (cargo build -p {}) or pass --agent-bin",
                        std::env::current_exe().map(|p| p.display().to_string()).unwrap_or_default(),
                        if args.scripted { "cape-sim" } else { "cape-agent" }
                    );
                    return Ok(1);
                }
            };
            AgentLaunch::Processes { program }
        };
        let mut opts = RunOptions::new(&args.fleet);
        opts.out = args.out.clone();
        opts.seed = args.seed;
        opts.zenoh = args.zenoh.clone();
        opts.method = args.method.clone();
        opts.agents = agents;
        opts.start_timeout = Duration::from_secs_f64(args.start_timeout_s.clamp(0.1, 3600.0));
        opts.clock = ClockOptions {
            deadline: Duration::from_millis(args.deadline_ms.clamp(1, 3_600_000)),
            silent_after: args.silent_after.max(1),
            ..ClockOptions::default()
        };
        if args.realtime {
            opts.clock.mode = ClockMode::Realtime { step_hz };
        }
        let mut status = StatusLine::for_stderr();
        let result = cape_sim::launch::run(&opts, |p| status.update(p), shutdown_signal()).await;
        status.clear();
        match result {
            Ok(out) => {
                for w in &out.warnings {
                    eprintln!("warning: {w}");
                }
                for (file, why) in &out.skipped {
                    eprintln!("note: {file} skipped: {why}");
                }
                print!("{}", summary_table(&out.metrics, &out.folder));
                Ok(if out.metrics.end == cape_sim::world::EndReason::Aborted { 130 } else { 0 })
            }
            Err(e) => {
                eprintln!("error: {e}");
                Ok(e.exit_code())
            }
        }
    })
}

fn bench(args: BenchArgs) -> anyhow::Result<i32> {
    use cape_sim::bench::{self, BenchMethod, BenchOptions, BenchReport};
    let mut methods = Vec::new();
    for m in &args.methods {
        match m.parse::<BenchMethod>() {
            Ok(m) if !methods.contains(&m) => methods.push(m),
            Ok(_) => {}
            Err(e) => {
                eprintln!("error: --method: {e}");
                return Ok(2);
            }
        }
    }
    if methods.is_empty() {
        methods = BenchMethod::defaults();
    }
    if args.episodes == Some(0) {
        eprintln!("error: --episodes: at least 1");
        return Ok(2);
    }
    let jobs = args.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    if jobs == 0 {
        eprintln!("error: --jobs: at least 1");
        return Ok(2);
    }
    let opts = BenchOptions {
        out: args
            .out
            .clone()
            .unwrap_or_else(|| bench::default_out(&args.suite)),
        suite: args.suite.clone(),
        methods,
        episodes: args.episodes,
        seed: args.seed,
        jobs,
        agent_bin: args.agent_bin.clone(),
        deadline: Duration::from_millis(args.deadline_ms.clamp(1, 3_600_000)),
    };
    // Bad input first: the suite, every episode and every method, before anything runs.
    let prepared = match bench::prepare(&opts) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return Ok(e.exit_code());
        }
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let results = rt.block_on(async {
        let (stop, stopped) = tokio::sync::watch::channel(false);
        tokio::spawn(async move {
            shutdown_signal().await;
            let _ = stop.send(true);
        });
        let mut bar = StatusLine::for_stderr();
        let mut progress = |done: usize, total: usize, r: &bench::EpisodeResult| {
            let last = format!("{} {} {:?}", r.method, r.episode, r.outcome);
            bar.draw(&cape_sim::status::progress_bar_text(done, total, &last));
        };
        let results = bench::run_bench(&opts, &prepared, &mut progress, stopped).await;
        bar.clear();
        results
    });
    let rows = bench::summarize(&opts.methods, &results);
    for r in results.iter().filter(|r| r.error.is_some()) {
        eprintln!(
            "note: {} {} could not run: {}",
            r.method,
            r.episode,
            r.error.as_deref().unwrap_or_default()
        );
    }
    print!(
        "{}",
        bench::results_table(&prepared.suite.name, prepared.episodes.len(), &rows)
    );
    println!("run folders: {}", opts.out.display());
    if let Some(path) = &args.json {
        let report = BenchReport {
            suite: prepared.suite.name.clone(),
            suite_file: prepared.suite.file.clone(),
            seed: opts.seed,
            methods: rows,
            episodes: results,
        };
        let text = serde_json::to_string_pretty(&report).context("encoding the results")?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(0)
}

/// Resolves on Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let term = signal(SignalKind::terminate());
        match term {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
