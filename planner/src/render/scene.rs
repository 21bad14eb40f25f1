//! What a picture shows: [`RenderScene`], plain data that serialises to JSON, and the
//! builders the simulator, the agent and the language backends use to fill it.
//!
//! Every coordinate is in the map frame (origin top-left, +x right, +y down), map units;
//! headings are degrees (0° faces +x, +90° faces +y). Nothing here is validated: the
//! renderer skips what it cannot draw (a non-finite pose, an empty path) and never panics.

use crate::geom::{Footprint, Path, Pose};
use crate::map::{Map, ObstacleKind, PlaceKind};
use crate::scene::{PeerIntent, Scene};
use serde::{Deserialize, Serialize};

/// Everything one top-down picture shows.
///
/// Build it with [`RenderScene::for_map`] and the `with_*` builders, or fill the fields
/// directly (they are all public and serialisable, so a scene can be stored as JSON next to
/// the PNG it made).
///
/// # Example
///
/// ```
/// use cape_planner::geom::{Footprint, Pose};
/// use cape_planner::map::Map;
/// use cape_planner::render::{render_png, RenderOptions, RenderScene};
///
/// let map = Map::from_toml_str(
///     "name = \"tiny\"\nwidth = 400\nheight = 300\nunits_per_meter = 10\n",
///     "tiny.toml",
/// )
/// .unwrap();
/// let car = Footprint { length: 45.0, width: 20.0 };
/// let scene = RenderScene::for_map(&map)
///     .with_title("tiny")
///     .with_vehicle("car_1", Pose::new(100.0, 50.0, 90.0), car)
///     .with_candidates(vec![vec![Pose::new(100.0, 50.0, 0.0), Pose::new(250.0, 50.0, 0.0)]])
///     .with_goal("car_1", Pose::new(250.0, 50.0, 0.0), "goal");
/// let png = render_png(&scene, &RenderOptions::default()).unwrap();
/// assert_eq!(&png[1..4], b"PNG");
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderScene {
    /// A line of text drawn at the top left, e.g. `car_1 at step 12: candidates`.
    #[serde(default)]
    pub title: Option<String>,
    /// The map: its size, obstacles and places.
    pub map: RenderMap,
    /// The size of the bay outline drawn around each parking or charging place: `length`
    /// along the place's heading, `width` across it, map units. Default 560 × 320, the
    /// parking lot's bays.
    #[serde(default = "default_bay")]
    pub bay: Footprint,
    /// The vehicles, drawn as oriented footprints with a heading mark and a label.
    #[serde(default)]
    pub vehicles: Vec<VehicleMark>,
    /// Candidate paths of the ego vehicle, in index order: drawn solid, one colour each,
    /// labelled `Path 0`, `Path 1`, … with waypoint indices.
    #[serde(default)]
    pub candidates: Vec<Path>,
    /// Predicted peer paths, drawn dashed in the peer's colour.
    #[serde(default)]
    pub predicted: Vec<PredictedPath>,
    /// Goal markers.
    #[serde(default)]
    pub goals: Vec<GoalMark>,
    /// The trajectory view for goal inference (start, past poses, current pose).
    #[serde(default)]
    pub trajectory: Option<TrajectoryView>,
    /// Executed trails, one per vehicle, for a whole-episode picture.
    #[serde(default)]
    pub trails: Vec<Trail>,
    /// Collisions, drawn as red crosses labelled with the step.
    #[serde(default)]
    pub collisions: Vec<CollisionMark>,
}

fn default_bay() -> Footprint {
    Footprint {
        length: 560.0,
        width: 320.0,
    }
}

/// The map as the renderer sees it: a serialisable copy of [`Map`]'s drawable parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderMap {
    /// The map's name.
    pub name: String,
    /// Extent along +x, map units.
    pub width: f64,
    /// Extent along +y, map units.
    pub height: f64,
    /// Map units per metre, for the scale bar.
    pub units_per_meter: f64,
    /// The obstacles, drawn filled by kind with their names.
    #[serde(default)]
    pub obstacles: Vec<RenderObstacle>,
    /// The named places, drawn as outlined bays with their names.
    #[serde(default)]
    pub places: Vec<RenderPlace>,
}

/// One obstacle: a named polygon of a kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderObstacle {
    /// The name prompts and programs use; drawn at the centroid when it fits.
    pub name: String,
    /// What it is; picks the fill colour.
    pub kind: ObstacleKind,
    /// Vertices `[x, y]` in order, map units.
    pub polygon: Vec<[f64; 2]>,
}

/// One named place.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderPlace {
    /// The name, e.g. `8`.
    pub name: String,
    /// What it is for; an exit is drawn as an arrow, a charger gets a bolt.
    pub kind: PlaceKind,
    /// The pose a vehicle parked there has.
    pub pose: Pose,
}

/// A vehicle at a pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleMark {
    /// The vehicle id; predicted paths, goals and trails find their colour through it.
    pub id: String,
    /// Where it is, map frame.
    pub pose: Pose,
    /// Its footprint `[length, width]`, map units.
    pub footprint: Footprint,
    /// Index into [`super::VEHICLE_PALETTE`] (taken modulo its length).
    pub colour: usize,
    /// The text drawn beside it (usually the id).
    pub label: String,
}

/// A predicted path of a peer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PredictedPath {
    /// The peer's id.
    pub id: String,
    /// The predicted waypoints (waypoint 0 is the peer's current pose).
    pub path: Path,
}

/// Where a vehicle is heading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalMark {
    /// The vehicle whose goal this is.
    pub id: String,
    /// The goal pose.
    pub pose: Pose,
    /// The text beside the flag, e.g. the place name.
    pub label: String,
}

/// The trajectory view for goal inference: where a vehicle started, the poses it has been
/// at since, and where it is now.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryView {
    /// The first observed pose.
    pub start: Pose,
    /// The observed poses in time order.
    pub trail: Path,
    /// The latest pose.
    pub current: Pose,
}

/// The poses a vehicle actually went through, in time order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trail {
    /// The vehicle.
    pub id: String,
    /// Its poses, one per step.
    pub poses: Path,
}

/// A collision at a step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollisionMark {
    /// The execution step at which it happened.
    pub step: u64,
    /// Where (usually the midpoint of the two vehicles, or the vehicle's pose).
    pub pose: Pose,
}

impl From<&Map> for RenderMap {
    fn from(map: &Map) -> Self {
        RenderMap {
            name: map.name.clone(),
            width: map.width,
            height: map.height,
            units_per_meter: map.units_per_meter,
            obstacles: map
                .obstacles
                .iter()
                .map(|o| RenderObstacle {
                    name: o.name.clone(),
                    kind: o.kind,
                    polygon: o.polygon.iter().map(|p| [p.x, p.y]).collect(),
                })
                .collect(),
            places: map
                .places
                .iter()
                .map(|p| RenderPlace {
                    name: p.name.clone(),
                    kind: p.kind,
                    pose: p.pose,
                })
                .collect(),
        }
    }
}

impl RenderScene {
    /// A scene that shows the map alone.
    pub fn for_map(map: &Map) -> Self {
        RenderScene {
            title: None,
            map: RenderMap::from(map),
            bay: default_bay(),
            vehicles: Vec::new(),
            candidates: Vec::new(),
            predicted: Vec::new(),
            goals: Vec::new(),
            trajectory: None,
            trails: Vec::new(),
            collisions: Vec::new(),
        }
    }

    /// The picture of a scene file: the agent and its peers at their poses, the agent's
    /// given candidates (if any), the given peer paths (as predicted paths) and every goal.
    /// The agent gets colour 0, peers 1, 2, … in file order. Planning is not run here.
    pub fn from_scene(scene: &Scene) -> Self {
        let fp = scene.params.vehicle.footprint;
        let agent = &scene.agent;
        let mut out = RenderScene::for_map(&scene.map)
            .with_title(format!("{}: {}", scene.map.name, agent.id))
            .with_vehicle(agent.id.clone(), agent.pose, fp)
            .with_goal(agent.id.clone(), agent.goal_pose, goal_label(&agent.goal));
        for peer in &scene.peers {
            out = out.with_vehicle(peer.id.clone(), peer.pose, fp);
            match &peer.intent {
                PeerIntent::Stay => {}
                PeerIntent::Goal { goal, pose } => {
                    out = out.with_goal(peer.id.clone(), *pose, goal_label(goal));
                }
                PeerIntent::Path(path) => {
                    out = out.with_predicted(peer.id.clone(), path.clone());
                }
            }
        }
        if let Some(c) = &agent.candidates {
            out = out.with_candidates(c.iter().cloned());
        }
        out
    }

    /// The trajectory view of peer `peer` of a scene file, for goal inference: every vehicle
    /// at its pose, and the peer's announced `history` (ending at its pose) from a start
    /// marker to a current marker. `None` when the scene has no such peer.
    pub fn trajectory_from_scene(scene: &Scene, peer: &str) -> Option<Self> {
        let p = scene.peers.iter().find(|p| p.id == peer)?;
        let fp = scene.params.vehicle.footprint;
        let mut out = RenderScene::for_map(&scene.map)
            .with_title(format!("{}: where {peer} has been", scene.map.name))
            .with_vehicle(scene.agent.id.clone(), scene.agent.pose, fp);
        for q in &scene.peers {
            out = out.with_vehicle(q.id.clone(), q.pose, fp);
        }
        let mut trail = p.history.clone();
        if trail.last() != Some(&p.pose) {
            trail.push(p.pose);
        }
        let start = trail.first().copied().unwrap_or(p.pose);
        Some(out.with_trajectory_view(start, trail, p.pose))
    }

    /// Sets the title line.
    pub fn with_title(mut self, title: impl Into<String>) -> Self {
        self.title = Some(title.into());
        self
    }

    /// Adds a vehicle labelled with its id, in the next colour of
    /// [`super::VEHICLE_PALETTE`] (the first vehicle gets colour 0).
    pub fn with_vehicle(self, id: impl Into<String>, pose: Pose, footprint: Footprint) -> Self {
        let id = id.into();
        let colour = self.vehicles.len();
        self.with_vehicle_mark(VehicleMark {
            label: id.clone(),
            id,
            pose,
            footprint,
            colour,
        })
    }

    /// Adds a vehicle with every field given.
    pub fn with_vehicle_mark(mut self, vehicle: VehicleMark) -> Self {
        self.vehicles.push(vehicle);
        self
    }

    /// Appends candidate paths of the ego vehicle; their index is their position in
    /// [`RenderScene::candidates`] (`Path 0` first).
    pub fn with_candidates(mut self, paths: impl IntoIterator<Item = Path>) -> Self {
        self.candidates.extend(paths);
        self
    }

    /// Adds the predicted path of peer `id` (dashed, in the peer's colour).
    pub fn with_predicted(mut self, id: impl Into<String>, path: Path) -> Self {
        self.predicted.push(PredictedPath {
            id: id.into(),
            path,
        });
        self
    }

    /// Adds the goal marker of vehicle `id`: a flag at `pose` with `label` (e.g. the place
    /// name).
    pub fn with_goal(
        mut self,
        id: impl Into<String>,
        pose: Pose,
        label: impl Into<String>,
    ) -> Self {
        self.goals.push(GoalMark {
            id: id.into(),
            pose,
            label: label.into(),
        });
        self
    }

    /// Adds the executed trail of vehicle `id`.
    pub fn with_trail(mut self, id: impl Into<String>, poses: Path) -> Self {
        self.trails.push(Trail {
            id: id.into(),
            poses,
        });
        self
    }

    /// Marks a collision at `step` at `pose`.
    pub fn with_collision(mut self, step: u64, pose: Pose) -> Self {
        self.collisions.push(CollisionMark { step, pose });
        self
    }

    /// Sets the trajectory view for goal inference.
    pub fn with_trajectory_view(mut self, start: Pose, trail: Path, current: Pose) -> Self {
        self.trajectory = Some(TrajectoryView {
            start,
            trail,
            current,
        });
        self
    }

    /// The palette index of vehicle `id`: its own colour when it is in the scene, otherwise
    /// a colour after those of the scene's vehicles, stable for the id.
    pub fn colour_of(&self, id: &str) -> usize {
        if let Some(v) = self.vehicles.iter().find(|v| v.id == id) {
            return v.colour;
        }
        // Not a vehicle of the scene: derive a stable index from the id (FNV-1a).
        let h = id.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        });
        self.vehicles.len() + (h % 7) as usize
    }
}

fn goal_label(goal: &crate::fleet::PlaceRef) -> String {
    match goal {
        crate::fleet::PlaceRef::Place(name) => name.clone(),
        crate::fleet::PlaceRef::Pose(p) => format!("[{:.0}, {:.0}]", p.x, p.y),
    }
}
