//! `cape-scripted-agent`: the simulator's scripted stand-in agent as a process, with the
//! `cape-agent run` command line (so `cape-sim run --scripted` can launch it), plus options
//! to misbehave. It drives a straight line to its goal and never negotiates: it exists to
//! test and benchmark the simulator, not to be an agent.

use anyhow::Context as _;
use cape_sim::scripted::{run_scripted, Script};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "cape-scripted-agent",
    about = "Scripted stand-in agent for cape-sim tests"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Drive one vehicle.
    Run(Args),
}

#[derive(clap::Args)]
struct Args {
    /// The fleet file.
    #[arg(long)]
    fleet: PathBuf,
    /// The agent's id.
    #[arg(long)]
    id: String,
    /// Accepted for `cape-agent` compatibility; only `sim` is supported.
    #[arg(long, default_value = "sim")]
    body: String,
    /// Zenoh JSON5 config.
    #[arg(long)]
    zenoh: Option<PathBuf>,
    /// Accepted for `cape-agent` compatibility; ignored.
    #[arg(long)]
    method: Option<String>,
    /// Accepted for `cape-agent` compatibility; ignored (scripted agents draw nothing).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Hold this many steps first.
    #[arg(long, default_value_t = 0)]
    wait: u64,
    /// Stop answering at this step (keep the liveliness token).
    #[arg(long)]
    stall_at: Option<u64>,
    /// Close the session at this step.
    #[arg(long)]
    vanish_at: Option<u64>,
    /// Answer each tick after this many ms.
    #[arg(long)]
    delay_ms: Option<u64>,
    /// Send garbage commands too.
    #[arg(long)]
    garbage: bool,
    /// Publish one decision at step 0.
    #[arg(long)]
    decision: bool,
    /// Stop when standard input closes (the launcher's pipe), as `cape-agent` does.
    #[arg(long)]
    stop_on_stdin_close: bool,
}

fn main() -> anyhow::Result<()> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    let Cmd::Run(a) = Cli::parse().command;
    anyhow::ensure!(a.body == "sim", "only --body sim is supported");
    let fleet = Arc::new(cape_planner::fleet::Fleet::load(&a.fleet)?);
    let id = cape_protocol::AgentId::new(a.id.as_str())?;
    let config = cape_agent::zenoh_config::load(a.zenoh.as_deref())?;
    let script = Script {
        wait_steps: a.wait,
        stall_at: a.stall_at,
        vanish_at: a.vanish_at,
        delay: a.delay_ms.map(Duration::from_millis),
        garbage: a.garbage,
        decision: a.decision,
        path: None,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("tokio runtime")?;
    rt.block_on(async move {
        let session = zenoh::open(config)
            .await
            .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
        let watch_stdin = a.stop_on_stdin_close;
        let report = run_scripted(fleet, id, session.clone(), script, async move {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                () = cape_agent::lifecycle::stdin_closed(), if watch_stdin => {}
            }
        })
        .await?;
        tracing::info!(answered = report.answered, "scripted agent done");
        let _ = session.close().await;
        Ok(())
    })
}
