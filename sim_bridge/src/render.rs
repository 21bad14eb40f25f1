//! Pictures of a fleet, a scene or an episode. Drawing lives in one place, the planner's
//! renderer ([`cape_planner::render`]); this module only says what to draw.

use crate::record::Recording;
use crate::world::SimWorld;
use cape_planner::fleet::Fleet;
use cape_planner::geom::Pose;
use cape_planner::render::{render_png, RenderOptions, RenderScene, VehicleMark};
use cape_planner::scene::Scene;
use cape_protocol::VehicleStatus;
use std::path::Path;

/// The whole episode as one picture: every vehicle's executed trail, its final pose (an
/// exited vehicle is not drawn: it left), its goal, and the collisions marked with their step.
pub fn episode_scene(fleet: &Fleet, world: &SimWorld, rec: &Recording) -> RenderScene {
    let verdict = if world.success() {
        "success"
    } else {
        "no success"
    };
    let mut scene = RenderScene::for_map(&fleet.map).with_title(format!(
        "{}: {verdict}, {} steps, {} collisions",
        fleet.name,
        world.step(),
        world.collisions().len()
    ));
    let fp = fleet.vehicle.footprint;
    for (i, v) in world.vehicles().iter().enumerate() {
        let status = v.status();
        if status != VehicleStatus::Exited {
            let label = match status {
                VehicleStatus::Active => v.id.to_string(),
                s => format!(
                    "{} {}",
                    v.id,
                    serde_json::to_value(s)
                        .ok()
                        .and_then(|x| x.as_str().map(str::to_string))
                        .unwrap_or_default()
                ),
            };
            scene = scene.with_vehicle_mark(VehicleMark {
                id: v.id.to_string(),
                pose: v.pose,
                footprint: fp,
                colour: i,
                label,
            });
        }
        let trail: Vec<Pose> = rec
            .trace
            .iter()
            .filter_map(|line| line.vehicles.get(i))
            .map(|t| Pose::new(t.x, t.y, t.theta))
            .collect();
        let goal = fleet
            .agent(v.id.as_str())
            .map(|a| goal_label(&a.goal))
            .unwrap_or_default();
        scene = scene
            .with_trail(v.id.to_string(), trail)
            .with_goal(v.id.to_string(), v.goal, goal);
    }
    for c in world.collisions() {
        let at = |id: &str| -> Option<Pose> {
            let i = world.vehicles().iter().position(|v| v.id.as_str() == id)?;
            let line = rec.trace.iter().find(|l| l.step == c.step)?;
            line.vehicles.get(i).map(|t| Pose::new(t.x, t.y, t.theta))
        };
        let pose = match (at(&c.a), at(&c.b)) {
            (Some(a), Some(b)) => Pose::new(0.5 * (a.x + b.x), 0.5 * (a.y + b.y), 0.0),
            (Some(a), None) => a,
            _ => continue,
        };
        scene = scene.with_collision(c.step, pose);
    }
    scene
}

fn goal_label(goal: &cape_planner::fleet::PlaceRef) -> String {
    match goal {
        cape_planner::fleet::PlaceRef::Place(name) => name.clone(),
        cape_planner::fleet::PlaceRef::Pose(p) => format!("[{:.0}, {:.0}]", p.x, p.y),
    }
}

/// The top-down PNG of the whole episode ([`episode_scene`]). Err with a reason when it
/// cannot be drawn.
pub fn episode_png(fleet: &Fleet, world: &SimWorld, rec: &Recording) -> Result<Vec<u8>, String> {
    render_png(&episode_scene(fleet, world, rec), &RenderOptions::default())
        .map_err(|e| e.to_string())
}

/// A fleet before it starts: every vehicle at its start with its goal.
pub fn fleet_scene(fleet: &Fleet) -> RenderScene {
    let mut scene = RenderScene::for_map(&fleet.map).with_title(format!(
        "{}: {} vehicles",
        fleet.name,
        fleet.agents.len()
    ));
    for a in &fleet.agents {
        scene = scene
            .with_vehicle(a.id.clone(), a.start_pose, fleet.vehicle.footprint)
            .with_goal(a.id.clone(), a.goal_pose, goal_label(&a.goal));
    }
    scene
}

/// Why `cape-sim render` could not draw a file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderFileError {
    /// The fleet file is invalid (names file, line and key).
    #[error("{0}")]
    Fleet(#[from] cape_planner::fleet::FleetError),
    /// The scene file is invalid (names file, line and field).
    #[error("{0}")]
    Scene(#[from] cape_planner::scene::SceneError),
    /// The view cannot be drawn from this file (says why).
    #[error("{0}")]
    View(String),
    /// The renderer failed.
    #[error("{0}")]
    Render(#[from] cape_planner::render::RenderError),
}

impl RenderFileError {
    /// 2 for bad input, 1 when drawing failed.
    pub fn exit_code(&self) -> i32 {
        match self {
            RenderFileError::Render(_) => 1,
            _ => 2,
        }
    }
}

/// Which picture `cape-sim render` draws.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum View {
    /// A fleet's vehicles at their starts with their goals, or a scene's agent with its
    /// candidates and the peers' paths: the program step's picture.
    #[default]
    Context,
    /// A scene peer's trajectory view (its `history`): the goal-inference picture.
    Trajectory {
        /// The peer.
        peer: String,
    },
}

/// Draws a fleet file (`*.toml`: vehicles at their starts, with goals) or a scene file
/// (`*.json`: as `cape-plan` sees it) as a PNG; the trajectory view needs a scene file.
pub fn render_file(path: &Path, view: &View) -> Result<Vec<u8>, RenderFileError> {
    let is_scene = path.extension().is_some_and(|e| e == "json");
    let scene = match view {
        View::Context if is_scene => RenderScene::from_scene(&Scene::load(path)?),
        View::Context => fleet_scene(&Fleet::load(path)?),
        View::Trajectory { .. } if !is_scene => {
            return Err(RenderFileError::View(format!(
                "{}: the trajectory view needs a scene file (.json) with the peer's history",
                path.display()
            )))
        }
        View::Trajectory { peer } => {
            let scene = Scene::load(path)?;
            RenderScene::trajectory_from_scene(&scene, peer).ok_or_else(|| {
                let known: Vec<&str> = scene.peers.iter().map(|p| p.id.as_str()).collect();
                RenderFileError::View(format!(
                    "{}: no peer {peer:?} (peers: {})",
                    path.display(),
                    known.join(", ")
                ))
            })?
        }
    };
    Ok(render_png(&scene, &RenderOptions::default())?)
}
