//! `cape-agent`: the process every vehicle runs, and `say`, the human–robot channel.
//!
//! ```text
//! cape-agent run --fleet <fleet.toml> --id <id> [--body sim|kinematic|robot] [--zenoh <cfg.json5>]
//!                [--robot-pose-key KEY] [--robot-cmd-key KEY]
//! cape-agent say --fleet <name> --to <id> "<instruction>" [--zenoh <cfg.json5>]
//! ```
//! Exit codes: 0 success, 1 runtime failure, 2 bad input (the message names the file, line
//! and key, or the flag).

use cape_agent::{run_agent, AgentOptions, BodyKind, Method, RobotKeys};
use cape_planner::fleet::Fleet;
use cape_protocol::{encode, keys, AgentId, FleetId, Instruction, PROTOCOL_VERSION};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

#[derive(Parser)]
#[command(name = "cape-agent", version, about = "The CaPE fleet vehicle agent")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one vehicle's agent until it is stopped (Ctrl-C) or leaves through the exit.
    Run {
        /// The fleet file (map, world, vehicle, language, agents).
        #[arg(long)]
        fleet: PathBuf,
        /// This vehicle's id, one of the fleet's agents.
        #[arg(long)]
        id: String,
        /// How the vehicle moves: `kinematic` (integrates its own motion at step_hz), `sim`
        /// (the simulator's keys) or `robot` (a real robot: pose in, waypoints out, on the
        /// robot keys).
        #[arg(long, default_value = "kinematic")]
        body: BodyKind,
        /// With `--body robot`: the key the robot's adapter puts its pose on, JSON
        /// `{x, y, theta, stamp_ms}` in the map frame [default: cape/<fleet>/agent/<id>/robot/pose].
        #[arg(long, value_name = "KEY")]
        robot_pose_key: Option<String>,
        /// With `--body robot`: the key each step's command goes to
        /// [default: cape/<fleet>/agent/<id>/robot/cmd].
        #[arg(long, value_name = "KEY")]
        robot_cmd_key: Option<String>,
        /// A Zenoh JSON5 config (default: the built-in laptop config, loopback only).
        #[arg(long)]
        zenoh: Option<PathBuf>,
        /// How it decides: cape, cape-single-path, cape-no-verify or planner-only.
        #[arg(long, default_value = "cape")]
        method: Method,
        /// Extra planner seed (the simulator passes the episode's).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Stop when standard input closes. The launcher gives each agent a pipe it holds
        /// open, so an agent never outlives a simulator that was killed (even by SIGKILL).
        #[arg(long)]
        stop_on_stdin_close: bool,
    },
    /// Send an instruction to an agent; it treats it as communication in its next CaPE round.
    Say {
        /// The fleet's name (the `fleet` key of its fleet file).
        #[arg(long)]
        fleet: String,
        /// The agent to instruct.
        #[arg(long)]
        to: String,
        /// The instruction, in plain language.
        instruction: String,
        /// Who is speaking (sent as the sender id).
        #[arg(long, default_value = "operator")]
        from: String,
        /// A Zenoh JSON5 config (default: the built-in laptop config).
        #[arg(long)]
        zenoh: Option<PathBuf>,
        /// How long to look for the agent before giving up, seconds.
        #[arg(long, default_value_t = 5.0)]
        timeout: f64,
    },
}

/// A failure that is the user's input, not the program: exit 2.
#[derive(Debug)]
struct BadInput(String);

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

fn bad(msg: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.to_string()))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<BadInput>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}

/// The log filter when `RUST_LOG` is unset. The laptop config's first agent finds itself at
/// the rendezvous port, which Zenoh reports as a failed connection: expected, so muted.
const DEFAULT_LOG: &str = "warn,cape_agent=info,zenoh_transport::unicast::establishment=off,\
                           zenoh::net::runtime::orchestrator=error";

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run {
            fleet,
            id,
            body,
            zenoh,
            method,
            seed,
            stop_on_stdin_close,
            robot_pose_key,
            robot_cmd_key,
        } => {
            let fleet = Fleet::load(&fleet).map_err(bad)?;
            let id = AgentId::new(&id).map_err(|e| bad(format!("--id {id:?}: {e}")))?;
            if fleet.agent(id.as_str()).is_none() {
                let known: Vec<_> = fleet.agents.iter().map(|a| a.id.as_str()).collect();
                return Err(bad(format!(
                    "--id {id}: no such agent in fleet {:?} (agents: {})",
                    fleet.name,
                    known.join(", ")
                )));
            }
            let robot_keys = robot_keys(body, &fleet.name, &id, robot_pose_key, robot_cmd_key)?;
            let config = cape_agent::zenoh_config::load(zenoh.as_deref()).map_err(bad)?;
            let client = cape_agent::zenoh_config::mode(&config) == "client";
            let session = zenoh::open(config.clone()).await.map_err(|e| {
                anyhow::anyhow!(
                    "cannot open the Zenoh session: {e}{}",
                    if client {
                        " (a client needs its router: check the address, and with TLS and \
                         user/password the CA, this robot's certificate and its credentials)"
                    } else {
                        ""
                    }
                )
            })?;
            if client {
                // Everything crosses the router: make sure its access control lets this
                // agent's own traffic through before the robot moves.
                let fleet_id = FleetId::new(&fleet.name).map_err(bad)?;
                cape_agent::net::check_access(
                    &session,
                    config,
                    &fleet_id,
                    &id,
                    Duration::from_secs(5),
                )
                .await?;
            }
            let opts = AgentOptions {
                fleet: Arc::new(fleet),
                id,
                body,
                method,
                languages: None,
                seed,
                clock: None,
                robot_keys,
            };
            let shutdown = async move {
                if stop_on_stdin_close {
                    tokio::select! {
                        () = shutdown_signal() => {}
                        () = cape_agent::lifecycle::stdin_closed() => tracing::info!("standard input closed: stopping"),
                    }
                } else {
                    shutdown_signal().await;
                }
            };
            let report = run_agent(opts, session, shutdown)
                .await
                .map_err(|e| match e {
                    cape_agent::AgentError::UnknownAgent { .. }
                    | cape_agent::AgentError::BadFleetName(..)
                    | cape_agent::AgentError::Language(_)
                    | cape_agent::AgentError::Negotiation(_) => bad(e),
                    other => anyhow::Error::new(other),
                })?;
            tracing::info!(
                id = %report.id,
                outcome = ?report.outcome,
                steps = report.steps,
                negotiations = report.negotiations,
                dropped = report.drops.total(),
                "agent stopped"
            );
            Ok(())
        }
        Command::Say {
            fleet,
            to,
            instruction,
            from,
            zenoh,
            timeout,
        } => say(&fleet, &to, &instruction, &from, zenoh, timeout).await,
    }
}

/// The robot body's keys from the command line: only with `--body robot`, each a concrete
/// Zenoh key (no wildcards).
fn robot_keys(
    body: BodyKind,
    fleet: &str,
    id: &AgentId,
    pose: Option<String>,
    cmd: Option<String>,
) -> anyhow::Result<Option<RobotKeys>> {
    if body != BodyKind::Robot {
        if pose.is_some() || cmd.is_some() {
            return Err(bad(
                "--robot-pose-key and --robot-cmd-key go with --body robot only",
            ));
        }
        return Ok(None);
    }
    let fleet = FleetId::new(fleet).map_err(|e| bad(format!("fleet {fleet:?}: {e}")))?;
    let defaults = RobotKeys::defaults(&fleet, id);
    let check = |flag: &str, key: Option<String>, default: String| match key {
        None => Ok(default),
        Some(k) => match zenoh::key_expr::KeyExpr::try_from(k.clone()) {
            Ok(_) if !k.contains('*') && !k.contains('$') => Ok(k),
            Ok(_) => Err(bad(format!(
                "{flag} {k:?}: a concrete key, without wildcards"
            ))),
            Err(e) => Err(bad(format!("{flag} {k:?}: not a Zenoh key: {e}"))),
        },
    };
    Ok(Some(RobotKeys {
        pose: check("--robot-pose-key", pose, defaults.pose)?,
        cmd: check("--robot-cmd-key", cmd, defaults.cmd)?,
    }))
}

async fn say(
    fleet: &str,
    to: &str,
    text: &str,
    from: &str,
    zenoh: Option<PathBuf>,
    timeout: f64,
) -> anyhow::Result<()> {
    let fleet = FleetId::new(fleet).map_err(|e| bad(format!("--fleet {fleet:?}: {e}")))?;
    let to = AgentId::new(to).map_err(|e| bad(format!("--to {to:?}: {e}")))?;
    let from = AgentId::new(from).map_err(|e| bad(format!("--from {from:?}: {e}")))?;
    if text.trim().is_empty() {
        return Err(bad("the instruction is empty"));
    }
    if text.len() > cape_protocol::MAX_TEXT_BYTES {
        return Err(bad(format!(
            "the instruction is {} bytes; the limit is {}",
            text.len(),
            cape_protocol::MAX_TEXT_BYTES
        )));
    }
    let config = cape_agent::zenoh_config::load(zenoh.as_deref()).map_err(bad)?;
    let session = zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))?;
    // Look for the agent's liveliness token, so an instruction is never sent into the void.
    let alive = keys::alive(&fleet, &to);
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(timeout.clamp(0.1, 600.0));
    let mut found = false;
    while tokio::time::Instant::now() < deadline && !found {
        let replies = session
            .liveliness()
            .get(&alive)
            .timeout(Duration::from_millis(500))
            .await
            .map_err(|e| anyhow::anyhow!("liveliness query: {e}"))?;
        while let Ok(reply) = replies.recv_async().await {
            if reply.result().is_ok() {
                found = true;
            }
        }
        if !found {
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }
    if !found {
        let _ = session.close().await;
        anyhow::bail!("agent {to} of fleet {fleet} was not found within {timeout} s");
    }
    let msg = Instruction {
        v: PROTOCOL_VERSION,
        id: from,
        seq: 0,
        to: to.clone(),
        text: text.to_string(),
    };
    session
        .put(keys::say(&fleet, &to), encode(&msg))
        .await
        .map_err(|e| anyhow::anyhow!("sending: {e}"))?;
    // Give the message time to leave before the session closes.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let _ = session.close().await;
    println!("sent to {to}: {text}");
    Ok(())
}

/// Completes on Ctrl-C or SIGTERM (the launcher's and systemd's stop signal).
async fn shutdown_signal() {
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(t) => t,
                Err(_) => {
                    let _ = tokio::signal::ctrl_c().await;
                    return;
                }
            };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_is_consistent() {
        Cli::command().debug_assert();
    }
}
