//! `cape-plan`: the planner and the verifier on a scene file, with no network.
//!
//! ```text
//! cape-plan plan <scene.json> [--k 3] [--seed N] [--json]
//! cape-plan edit <scene.json> <program.dsl|-> [--json]      # parse + verify
//! ```
//! Exit codes: 0 success, 1 runtime failure (no path), 2 bad input (the message names the
//! file, line and field).

use cape_planner::collision::World;
use cape_planner::dsl::{self, Limits};
use cape_planner::geom::{path_length, Path, Pose};
use cape_planner::homotopy::HomotopySpace;
use cape_planner::predict::{predict_peers, PeerInput, PredictedPath};
use cape_planner::rrt::{plan_candidates, PlanParams};
use cape_planner::scene::{PeerIntent, Scene};
use cape_planner::verify::{verify, PeerPath, VerifyOptions};
use clap::{Parser, Subcommand};
use serde::Serialize;
use std::io::Read;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "cape-plan",
    version,
    about = "CaPE planner and verifier on scene files"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Plan candidate paths in distinct homotopy classes and predict the peers' paths.
    Plan {
        /// The scene file.
        scene: PathBuf,
        /// How many candidates (overrides the scene's `params.k`).
        #[arg(long)]
        k: Option<usize>,
        /// Planner seed (overrides the scene's `params.seed`).
        #[arg(long)]
        seed: Option<u64>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Parse and verify a CaPE DSL program against the scene; print the report and the
    /// final path.
    Edit {
        /// The scene file.
        scene: PathBuf,
        /// The program file, or `-` for standard input.
        program: String,
        /// Print JSON instead of the readable report.
        #[arg(long)]
        json: bool,
    },
}

/// What went wrong, and so which exit code.
enum Failure {
    /// Bad input: exit 2.
    Input(String),
    /// A runtime failure: exit 1.
    Runtime(String),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Plan {
            scene,
            k,
            seed,
            json,
        } => plan(&scene, k, seed, json),
        Command::Edit {
            scene,
            program,
            json,
        } => edit(&scene, &program, json),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(m)) => {
            eprintln!("error: {m}");
            ExitCode::from(2)
        }
        Err(Failure::Runtime(m)) => {
            eprintln!("error: {m}");
            ExitCode::from(1)
        }
    }
}

/// The candidates and predictions of a scene.
struct Planned {
    world: World,
    candidates: Vec<Path>,
    classes: Vec<String>,
    predicted: Vec<PredictedPath>,
}

fn load(scene: &PathBuf) -> Result<Scene, Failure> {
    Scene::load(scene).map_err(|e| Failure::Input(e.to_string()))
}

fn plan_scene(scene: &Scene, k: usize, seed: u64) -> Result<Planned, Failure> {
    let world = World::new(&scene.map, scene.params.vehicle);
    // Peers that stay put are obstacles to plan around.
    let staying: Vec<Pose> = scene
        .peers
        .iter()
        .filter(|p| matches!(p.intent, PeerIntent::Stay))
        .map(|p| p.pose)
        .collect();
    let (candidates, classes) = match &scene.agent.candidates {
        Some(given) => {
            let space = HomotopySpace::new(&world);
            let classes = given
                .iter()
                .map(|p| space.class_of(p).to_string())
                .collect();
            (given.clone(), classes)
        }
        None => {
            let params = PlanParams {
                k,
                seed,
                single_path: scene.params.single_path,
                ..PlanParams::default()
            };
            let found = plan_candidates(
                &world,
                scene.agent.pose,
                scene.agent.goal_pose,
                &staying,
                &params,
            )
            .map_err(|e| Failure::Runtime(format!("agent {}: {e}", scene.agent.id)))?;
            let classes = found.iter().map(|c| c.class.to_string()).collect();
            (found.into_iter().map(|c| c.path).collect(), classes)
        }
    };
    let inputs: Vec<PeerInput> = scene
        .peers
        .iter()
        .map(|p| PeerInput {
            id: p.id.clone(),
            pose: p.pose,
            goal: match &p.intent {
                PeerIntent::Goal { pose, .. } => Some(*pose),
                _ => None,
            },
            path: match &p.intent {
                PeerIntent::Path(path) => Some(path.clone()),
                _ => None,
            },
        })
        .collect();
    let predicted = predict_peers(&world, &inputs, seed);
    Ok(Planned {
        world,
        candidates,
        classes,
        predicted,
    })
}

#[derive(Serialize)]
struct CandidateOut<'a> {
    index: usize,
    length: f64,
    class: &'a str,
    waypoints: &'a [Pose],
}

#[derive(Serialize)]
struct PredictedOut<'a> {
    id: &'a str,
    waypoints: &'a [Pose],
}

#[derive(Serialize)]
struct PlanOut<'a> {
    candidates: Vec<CandidateOut<'a>>,
    predicted: Vec<PredictedOut<'a>>,
}

fn plan(scene: &PathBuf, k: Option<usize>, seed: Option<u64>, json: bool) -> Result<(), Failure> {
    let s = load(scene)?;
    let k = k.unwrap_or(s.params.k);
    if k == 0 {
        return Err(Failure::Input("--k must be at least 1".to_string()));
    }
    let planned = plan_scene(&s, k, seed.unwrap_or(s.params.seed))?;
    let out = PlanOut {
        candidates: planned
            .candidates
            .iter()
            .zip(&planned.classes)
            .enumerate()
            .map(|(index, (p, class))| CandidateOut {
                index,
                length: round1(path_length(p)),
                class,
                waypoints: p,
            })
            .collect(),
        predicted: planned
            .predicted
            .iter()
            .map(|p| PredictedOut {
                id: &p.id,
                waypoints: &p.waypoints,
            })
            .collect(),
    };
    if json {
        println!("{}", to_json(&out)?);
        return Ok(());
    }
    println!(
        "scene {}: agent {} from ({:.0}, {:.0}, {:.0}°) to {} ({:.0}, {:.0}, {:.0}°)",
        scene.display(),
        s.agent.id,
        s.agent.pose.x,
        s.agent.pose.y,
        s.agent.pose.theta,
        s.agent.goal,
        s.agent.goal_pose.x,
        s.agent.goal_pose.y,
        s.agent.goal_pose.theta,
    );
    println!("{:>5} {:>9} {:>6}  class", "path", "length", "steps");
    for c in &out.candidates {
        println!(
            "{:>5} {:>9.1} {:>6}  {}",
            c.index,
            c.length,
            c.waypoints.len().saturating_sub(1),
            c.class
        );
    }
    for p in &out.predicted {
        let end = p.waypoints.last();
        match end {
            Some(e) if p.waypoints.len() > 1 => println!(
                "peer {}: predicted {} steps to ({:.0}, {:.0})",
                p.id,
                p.waypoints.len() - 1,
                e.x,
                e.y
            ),
            _ => println!("peer {}: predicted to stay where it is", p.id),
        }
    }
    Ok(())
}

fn edit(scene: &PathBuf, program: &str, json: bool) -> Result<(), Failure> {
    let s = load(scene)?;
    let text = if program == "-" {
        let mut t = String::new();
        std::io::stdin()
            .read_to_string(&mut t)
            .map_err(|e| Failure::Input(format!("standard input: {e}")))?;
        t
    } else {
        std::fs::read_to_string(program).map_err(|e| Failure::Input(format!("{program}: {e}")))?
    };
    let planned = plan_scene(&s, s.params.k, s.params.seed)?;
    let peers: Vec<PeerPath> = planned
        .predicted
        .iter()
        .map(|p| PeerPath {
            id: p.id.clone(),
            footprint: s.params.vehicle.footprint,
            timeline: p.waypoints.clone(),
        })
        .collect();
    let parsed = dsl::parse(&text, Limits::default());
    let verified = verify(
        &planned.world,
        &planned.candidates,
        &parsed,
        &s.agent.id,
        &peers,
        VerifyOptions {
            no_verify: s.params.no_verify,
        },
    );
    if json {
        println!("{}", to_json(&verified)?);
    } else {
        print!("{verified}");
    }
    Ok(())
}

fn to_json(v: &impl Serialize) -> Result<String, Failure> {
    serde_json::to_string_pretty(v).map_err(|e| Failure::Runtime(format!("encoding JSON: {e}")))
}

fn round1(x: f64) -> f64 {
    (x * 10.0).round() / 10.0
}
