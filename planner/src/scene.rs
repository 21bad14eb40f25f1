//! Scene files (design §12): one planning problem for `cape-plan`, the renderer and golden
//! tests. A scene names the map, the agent (id, pose, goal, optionally its candidate paths),
//! its peers (id, pose, and a goal or a path or neither) and parameters.
//!
//! ```json
//! {
//!   "map": "../maps/parking_lot.toml",
//!   "agent": {"id": "car_1", "pose": [1200, 905, 0], "goal": "4",
//!             "candidates": [[[1200, 905, 0], [1350, 905, 0]]]},
//!   "peers": [{"id": "car_2", "pose": [2800, 905, 180], "goal": "1"},
//!             {"id": "car_3", "pose": [355, 1900, -90], "path": [[355, 1900, -90], [355, 1750, -90]]}],
//!   "params": {"k": 3, "seed": 7}
//! }
//! ```
//!
//! `params` may override any `[vehicle]` value (`footprint`, `max_step`, `safety_margin`,
//! `separation`; defaults [`VehicleParams::default`]) and sets `k` (default 3), `seed`
//! (default 0), `single_path` and `no_verify` (default false). Unknown fields are errors.
//!
//! Loading is read → parse → validate. Errors are [`SceneError`]s whose messages name the
//! file, the line and the field, e.g.
//! `scenes/x.json:7: peer "car_2": key goal: unknown place "Z" (the map has ...)`.

use crate::fleet::{check_pose, is_valid_id, AgentProblem, PlaceRef, SAME_POSITION};
use crate::geom::{angle_diff_deg, Footprint, Path as PosePath, Pose, VehicleParams};
use crate::map::{describe, ItemRule, Location, Map, MapError, Seg};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A validated scene with its map loaded and every goal resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The map file, resolved against the scene file's folder.
    pub map_path: PathBuf,
    /// The loaded map.
    pub map: Map,
    /// The agent that plans.
    pub agent: SceneAgent,
    /// The other vehicles, in file order.
    pub peers: Vec<ScenePeer>,
    /// Vehicle and planner parameters.
    pub params: SceneParams,
}

/// The planning agent of a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneAgent {
    /// The id (1-32 of `[A-Za-z0-9_-]`).
    pub id: String,
    /// Its current pose (waypoint 0 of every path), theta normalised.
    pub pose: Pose,
    /// The goal as written.
    pub goal: PlaceRef,
    /// The goal pose.
    pub goal_pose: Pose,
    /// Given candidates: when present, planning is skipped and these are the candidates.
    /// Each starts at `pose` and no step is longer than `max_step`.
    pub candidates: Option<Vec<PosePath>>,
}

/// Another vehicle in the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenePeer {
    /// The id; unique in the scene, and not the agent's.
    pub id: String,
    /// Its current pose, theta normalised.
    pub pose: Pose,
    /// What it is going to do.
    pub intent: PeerIntent,
    /// The poses it has announced, oldest first (the scene's optional `history`): what a
    /// member sees for goal inference, drawn by the trajectory view. May be empty.
    pub history: PosePath,
}

/// What a scene says about a peer's future.
#[derive(Debug, Clone, PartialEq)]
pub enum PeerIntent {
    /// Neither goal nor path: it stays where it is.
    Stay,
    /// A goal: its path is predicted.
    Goal {
        /// The goal as written.
        goal: PlaceRef,
        /// The goal pose.
        pose: Pose,
    },
    /// A path, used as given (starts at the peer's pose, steps no longer than `max_step`).
    Path(PosePath),
}

/// The scene's `params`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneParams {
    /// The vehicle, with any overrides applied.
    pub vehicle: VehicleParams,
    /// How many candidates to plan (1..=32). Default 3.
    pub k: usize,
    /// Planner seed. Default 0.
    pub seed: u64,
    /// Ablation: plan one candidate only. Default false.
    pub single_path: bool,
    /// Ablation: apply every parsable line unchecked. Default false.
    pub no_verify: bool,
}

impl Default for SceneParams {
    fn default() -> Self {
        SceneParams {
            vehicle: VehicleParams::default(),
            k: 3,
            seed: 0,
            single_path: false,
            no_verify: false,
        }
    }
}

/// Most candidates (and the largest `k`) a scene may give.
pub const MAX_CANDIDATES: usize = 32;
/// Most waypoints in one path of a scene.
pub const MAX_WAYPOINTS: usize = 10_000;
/// Most peers in a scene.
pub const MAX_PEERS: usize = 256;

/// Why a scene file was rejected. Every variant but [`SceneError::Read`] carries a
/// [`Location`], and its message starts with it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// The file could not be read.
    #[error("{file}: cannot read scene: {source}")]
    Read {
        /// The file.
        file: String,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// Not JSON, or not the scene schema: a syntax error, an unknown or missing field, a
    /// value of the wrong type.
    #[error("{at}: {message}")]
    Syntax {
        /// Where.
        at: Location,
        /// What the parser said.
        message: String,
    },
    /// The map file named by `map` failed to load (its own error names its file and line).
    #[error("{at}: cannot load the map: {source}")]
    Map {
        /// The `map` field.
        at: Location,
        /// Why the map failed.
        #[source]
        source: Box<MapError>,
    },
    /// A number is out of its range.
    #[error("{at}: expected {expected}, got {value}")]
    BadNumber {
        /// Where.
        at: Location,
        /// What was expected.
        expected: &'static str,
        /// The value given.
        value: String,
    },
    /// A list of numbers has the wrong length (a pose is `[x, y, theta]`).
    #[error("{at}: expected {expected}, got {got} numbers")]
    WrongLength {
        /// Where.
        at: Location,
        /// What was expected.
        expected: &'static str,
        /// How many numbers were given.
        got: usize,
    },
    /// A value that is not acceptable (an empty map path, a peer with both goal and path,
    /// too many peers).
    #[error("{at}: {reason}")]
    BadValue {
        /// Where.
        at: Location,
        /// Why.
        reason: String,
    },
    /// A candidate or peer path is malformed: empty, not starting at the pose, a step longer
    /// than `max_step`, non-finite.
    #[error("{at}: {reason}")]
    BadPath {
        /// Where (the waypoint's line).
        at: Location,
        /// Why.
        reason: String,
    },
    /// An id, pose or goal of the agent or a peer is wrong.
    #[error("{at}: {problem}")]
    Agent {
        /// The vehicle and field.
        at: Location,
        /// What is wrong.
        problem: AgentProblem,
    },
}

impl SceneError {
    /// Where the error is, for every variant but [`SceneError::Read`].
    pub fn location(&self) -> Option<&Location> {
        match self {
            SceneError::Read { .. } => None,
            SceneError::Syntax { at, .. }
            | SceneError::Map { at, .. }
            | SceneError::BadNumber { at, .. }
            | SceneError::WrongLength { at, .. }
            | SceneError::BadValue { at, .. }
            | SceneError::BadPath { at, .. }
            | SceneError::Agent { at, .. } => Some(at),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Raw file structs
// ---------------------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    map: String,
    agent: RawAgent,
    #[serde(default)]
    peers: Vec<RawPeer>,
    #[serde(default)]
    params: RawParams,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAgent {
    id: String,
    pose: Vec<f64>,
    goal: PlaceRef,
    #[serde(default)]
    candidates: Option<Vec<Vec<Vec<f64>>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPeer {
    id: String,
    pose: Vec<f64>,
    #[serde(default)]
    goal: Option<PlaceRef>,
    #[serde(default)]
    path: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    history: Option<Vec<Vec<f64>>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawParams {
    #[serde(default)]
    footprint: Option<Vec<f64>>,
    #[serde(default)]
    max_step: Option<f64>,
    #[serde(default)]
    safety_margin: Option<f64>,
    #[serde(default)]
    separation: Option<f64>,
    #[serde(default)]
    k: Option<u64>,
    #[serde(default)]
    seed: Option<u64>,
    #[serde(default)]
    single_path: Option<bool>,
    #[serde(default)]
    no_verify: Option<bool>,
}

const SCENE_ITEMS: &[ItemRule] = &[
    ItemRule {
        list: "agent",
        label: "agent",
        name_key: "id",
        is_array: false,
    },
    ItemRule {
        list: "peers",
        label: "peer",
        name_key: "id",
        is_array: true,
    },
];

// ---------------------------------------------------------------------------------------
// Loading
// ---------------------------------------------------------------------------------------

impl Scene {
    /// Reads and validates the scene file at `path` and the map it names (relative to the
    /// scene file's folder).
    pub fn load(path: impl AsRef<Path>) -> Result<Scene, SceneError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Read {
            file: file.clone(),
            source,
        })?;
        let base = path.parent().unwrap_or(Path::new(""));
        Scene::from_json_str(&text, &file, base)
    }

    /// Parses and validates a scene from JSON text, resolving the map against `base_dir`;
    /// messages call the file `<scene>`.
    pub fn from_str(text: &str, base_dir: &Path) -> Result<Scene, SceneError> {
        Scene::from_json_str(text, "<scene>", base_dir)
    }

    /// Parses and validates a scene from JSON text; `source_name` is what messages call the
    /// file, and the map path is resolved against `base_dir`.
    pub fn from_json_str(
        text: &str,
        source_name: &str,
        base_dir: &Path,
    ) -> Result<Scene, SceneError> {
        let src = JsonSource {
            file: source_name,
            text,
            index: JsonIndex::build(text),
        };
        let raw: RawScene = serde_json::from_str(text).map_err(|e| src.serde_error(&e))?;
        validate(&src, raw, base_dir)
    }

    /// The peer with this id.
    pub fn peer(&self, id: &str) -> Option<&ScenePeer> {
        self.peers.iter().find(|p| p.id == id)
    }
}

// ---------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------

fn key(k: &str) -> Seg {
    Seg::Key(k.to_string())
}

fn validate(src: &JsonSource<'_>, raw: RawScene, base_dir: &Path) -> Result<Scene, SceneError> {
    let params = validate_params(src, &raw.params)?;

    // The map, relative to the scene.
    let map_at = src.at(&[key("map")]);
    if raw.map.trim().is_empty() {
        return Err(SceneError::BadValue {
            at: map_at,
            reason: "empty map path".into(),
        });
    }
    let map_path = base_dir.join(&raw.map);
    let map = Map::load(&map_path).map_err(|source| SceneError::Map {
        at: map_at,
        source: Box::new(source),
    })?;

    // The agent.
    let a = &raw.agent;
    let root = [key("agent")];
    let agent_id = check_id(src, &root, &a.id)?;
    let pose = check_vehicle_pose(src, &root, &a.pose, &map)?;
    let goal_pose = a.goal.resolve(&map).map_err(|problem| SceneError::Agent {
        at: src.at(&[key("agent"), key("goal")]),
        problem,
    })?;
    let candidates = match &a.candidates {
        None => None,
        Some(list) => {
            let at = src.at(&[key("agent"), key("candidates")]);
            if list.is_empty() || list.len() > MAX_CANDIDATES {
                return Err(SceneError::BadValue {
                    at,
                    reason: format!(
                        "expected 1 to {MAX_CANDIDATES} candidate paths, got {}",
                        list.len()
                    ),
                });
            }
            let mut paths = Vec::with_capacity(list.len());
            for (i, c) in list.iter().enumerate() {
                let base = [key("agent"), key("candidates"), Seg::Index(i)];
                let what = format!("candidate {i}");
                paths.push(check_path(src, &base, &what, c, &pose, &params.vehicle)?);
            }
            Some(paths)
        }
    };
    let agent = SceneAgent {
        id: agent_id,
        pose,
        goal: a.goal.clone(),
        goal_pose,
        candidates,
    };

    // The peers.
    if raw.peers.len() > MAX_PEERS {
        return Err(SceneError::BadValue {
            at: src.at(&[key("peers"), Seg::Index(MAX_PEERS)]),
            reason: format!("at most {MAX_PEERS} peers, got {}", raw.peers.len()),
        });
    }
    let mut peers: Vec<ScenePeer> = Vec::with_capacity(raw.peers.len());
    for (i, p) in raw.peers.iter().enumerate() {
        let root = [key("peers"), Seg::Index(i)];
        let field = |f: &str| [key("peers"), Seg::Index(i), key(f)];
        let id = check_id(src, &root, &p.id)?;
        if id == agent.id || peers.iter().any(|q| q.id == id) {
            return Err(SceneError::Agent {
                at: src.at(&field("id")),
                problem: AgentProblem::DuplicateId { id },
            });
        }
        let pose = check_vehicle_pose(src, &root, &p.pose, &map)?;
        let others =
            std::iter::once((&agent.id, &agent.pose)).chain(peers.iter().map(|q| (&q.id, &q.pose)));
        for (other, at) in others {
            if at.distance(&pose) < SAME_POSITION {
                return Err(SceneError::Agent {
                    at: src.at(&field("pose")),
                    problem: AgentProblem::SharedStart {
                        other: other.clone(),
                    },
                });
            }
        }
        let intent = match (&p.goal, &p.path) {
            (Some(_), Some(_)) => {
                return Err(SceneError::BadValue {
                    at: src.at(&field("path")),
                    reason: "give at most one of goal or path".into(),
                })
            }
            (None, None) => PeerIntent::Stay,
            (Some(goal), None) => {
                let gp = goal.resolve(&map).map_err(|problem| SceneError::Agent {
                    at: src.at(&field("goal")),
                    problem,
                })?;
                PeerIntent::Goal {
                    goal: goal.clone(),
                    pose: gp,
                }
            }
            (None, Some(path)) => PeerIntent::Path(check_path(
                src,
                &field("path"),
                "path",
                path,
                &pose,
                &params.vehicle,
            )?),
        };
        let history = match &p.history {
            None => vec![],
            Some(raw) => check_history(src, &field("history"), raw)?,
        };
        peers.push(ScenePeer {
            id,
            pose,
            intent,
            history,
        });
    }

    Ok(Scene {
        map_path,
        map,
        agent,
        peers,
        params,
    })
}

fn check_id(src: &JsonSource<'_>, root: &[Seg], id: &str) -> Result<String, SceneError> {
    if is_valid_id(id) {
        Ok(id.to_string())
    } else {
        let mut p = root.to_vec();
        p.push(key("id"));
        Err(SceneError::Agent {
            at: src.at(&p),
            problem: AgentProblem::BadId { id: id.to_string() },
        })
    }
}

/// A vehicle's `pose`: three finite numbers, inside the map, not inside an obstacle.
fn check_vehicle_pose(
    src: &JsonSource<'_>,
    root: &[Seg],
    v: &[f64],
    map: &Map,
) -> Result<Pose, SceneError> {
    let mut p = root.to_vec();
    p.push(key("pose"));
    let at = src.at(&p);
    let [x, y, theta] = v else {
        return Err(SceneError::WrongLength {
            at,
            expected: "[x, y, theta]",
            got: v.len(),
        });
    };
    check_pose(
        map,
        &Pose {
            x: *x,
            y: *y,
            theta: *theta,
        },
    )
    .map_err(|problem| SceneError::Agent { at, problem })
}

/// A peer's announced poses: at most MAX_WAYPOINTS poses of three finite numbers (steps
/// may be of any length: poses are announced at the peer's rate, not the planner's).
fn check_history(
    src: &JsonSource<'_>,
    base: &[Seg],
    raw: &[Vec<f64>],
) -> Result<PosePath, SceneError> {
    if raw.len() > MAX_WAYPOINTS {
        return Err(SceneError::BadPath {
            at: src.at(base),
            reason: format!("history: at most {MAX_WAYPOINTS} poses, got {}", raw.len()),
        });
    }
    let mut out = Vec::with_capacity(raw.len());
    for (j, w) in raw.iter().enumerate() {
        let mut at = base.to_vec();
        at.push(Seg::Index(j));
        let [x, y, theta] = w.as_slice() else {
            return Err(SceneError::WrongLength {
                at: src.at(&at),
                expected: "a pose [x, y, theta]",
                got: w.len(),
            });
        };
        let pose = Pose::new(*x, *y, *theta);
        if !pose.is_finite() {
            return Err(SceneError::BadPath {
                at: src.at(&at),
                reason: format!("history: pose {j} is not finite"),
            });
        }
        out.push(pose);
    }
    Ok(out)
}

/// A path given in the scene: 1..=MAX_WAYPOINTS waypoints of three finite numbers, starting
/// at `start`, no step longer than `max_step`.
fn check_path(
    src: &JsonSource<'_>,
    base: &[Seg],
    what: &str,
    raw: &[Vec<f64>],
    start: &Pose,
    vehicle: &VehicleParams,
) -> Result<PosePath, SceneError> {
    let at_wp = |j: usize| {
        let mut p = base.to_vec();
        p.push(Seg::Index(j));
        src.at(&p)
    };
    if raw.is_empty() || raw.len() > MAX_WAYPOINTS {
        return Err(SceneError::BadPath {
            at: src.at(base),
            reason: format!(
                "{what}: expected 1 to {MAX_WAYPOINTS} waypoints, got {}",
                raw.len()
            ),
        });
    }
    let mut path = Vec::with_capacity(raw.len());
    for (j, w) in raw.iter().enumerate() {
        let [x, y, theta] = w.as_slice() else {
            return Err(SceneError::WrongLength {
                at: at_wp(j),
                expected: "a waypoint [x, y, theta]",
                got: w.len(),
            });
        };
        let pose = Pose::new(*x, *y, *theta);
        if !pose.is_finite() {
            return Err(SceneError::BadPath {
                at: at_wp(j),
                reason: format!("{what}: waypoint {j} is not finite"),
            });
        }
        if let Some(prev) = path.last() {
            let d = pose.distance(prev);
            if d > vehicle.max_step + 1e-6 {
                return Err(SceneError::BadPath {
                    at: at_wp(j),
                    reason: format!(
                        "{what}: step {} to {j} is {d:.1} long, more than max_step {}",
                        j - 1,
                        vehicle.max_step
                    ),
                });
            }
        }
        path.push(pose);
    }
    let first = path[0];
    if first.distance(start) > 1e-3 || angle_diff_deg(first.theta, start.theta).abs() > 1e-3 {
        return Err(SceneError::BadPath {
            at: at_wp(0),
            reason: format!(
                "{what}: waypoint 0 [{}, {}, {}] is not the vehicle's pose [{}, {}, {}]",
                first.x, first.y, first.theta, start.x, start.y, start.theta
            ),
        });
    }
    Ok(path)
}

fn validate_params(src: &JsonSource<'_>, p: &RawParams) -> Result<SceneParams, SceneError> {
    let d = SceneParams::default();
    let mut v = d.vehicle;
    let at = |k: &str| src.at(&[key("params"), key(k)]);
    let bad = |k: &str, expected: &'static str, value: String| SceneError::BadNumber {
        at: at(k),
        expected,
        value,
    };
    if let Some(fp) = &p.footprint {
        let [length, width] = fp.as_slice() else {
            return Err(SceneError::WrongLength {
                at: at("footprint"),
                expected: "[length, width]",
                got: fp.len(),
            });
        };
        for x in [length, width] {
            if !(*x > 0.0 && x.is_finite()) {
                return Err(bad(
                    "footprint",
                    "a positive finite length and width",
                    x.to_string(),
                ));
            }
        }
        v.footprint = Footprint {
            length: *length,
            width: *width,
        };
    }
    if let Some(x) = p.max_step {
        if !(x > 0.0 && x.is_finite()) {
            return Err(bad("max_step", "a positive finite distance", x.to_string()));
        }
        v.max_step = x;
    }
    for (k, val, slot) in [
        ("safety_margin", p.safety_margin, &mut v.safety_margin),
        ("separation", p.separation, &mut v.separation),
    ] {
        if let Some(x) = val {
            if !(x >= 0.0 && x.is_finite()) {
                return Err(bad(k, "a non-negative finite distance", x.to_string()));
            }
            *slot = x;
        }
    }
    let k = match p.k {
        None => d.k,
        Some(k) if (1..=MAX_CANDIDATES as u64).contains(&k) => k as usize,
        Some(k) => return Err(bad("k", "1 to 32 candidates", k.to_string())),
    };
    Ok(SceneParams {
        vehicle: v,
        k,
        seed: p.seed.unwrap_or(d.seed),
        single_path: p.single_path.unwrap_or(d.single_path),
        no_verify: p.no_verify.unwrap_or(d.no_verify),
    })
}

// ---------------------------------------------------------------------------------------
// JSON positions
// ---------------------------------------------------------------------------------------

/// The scene text, its name and an index of where each value is.
struct JsonSource<'a> {
    file: &'a str,
    text: &'a str,
    index: JsonIndex,
}

impl JsonSource<'_> {
    fn line_of(&self, offset: usize) -> usize {
        let bytes = self.text.as_bytes();
        let end = offset.min(bytes.len());
        1 + bytes[..end].iter().filter(|b| **b == b'\n').count()
    }

    /// The location of the value at `path` (or of the nearest enclosing value that exists).
    fn at(&self, path: &[Seg]) -> Location {
        let offset = (0..=path.len())
            .rev()
            .find_map(|n| self.index.find(&path[..n]))
            .map_or(0, |node| node.start);
        let (item, key) = describe(path, SCENE_ITEMS, &|prefix, name_key| {
            self.name_of(prefix, name_key)
        });
        Location {
            file: self.file.into(),
            line: self.line_of(offset),
            item: item.map(String::into_boxed_str),
            key: key.map(String::into_boxed_str),
        }
    }

    /// The string at `prefix` + `name_key`, if there is one.
    fn name_of(&self, prefix: &[Seg], name_key: &str) -> Option<String> {
        let mut p = prefix.to_vec();
        p.push(key(name_key));
        let node = self.index.find(&p)?;
        let raw = self.text.get(node.start..node.end)?;
        serde_json::from_str::<String>(raw).ok()
    }

    /// A serde_json error as a located [`SceneError::Syntax`].
    fn serde_error(&self, e: &serde_json::Error) -> SceneError {
        let full = e.to_string();
        let suffix = format!(" at line {} column {}", e.line(), e.column());
        let message = full.strip_suffix(&suffix).unwrap_or(&full).to_string();
        let line = e.line().max(1);
        // serde_json counts columns in bytes from 1; the byte it names is the last it read.
        let line_start = if line == 1 {
            0
        } else {
            self.text
                .bytes()
                .enumerate()
                .filter(|(_, b)| *b == b'\n')
                .nth(line - 2)
                .map_or(self.text.len(), |(i, _)| i + 1)
        };
        let offset = line_start + e.column().max(1) - 1;
        let field = crate::map::backticked(&message);
        let missing = message.starts_with("missing field");
        let unknown = message.starts_with("unknown field");
        let node = if e.is_data() {
            self.index.deepest_at(offset, missing || unknown)
        } else {
            None
        };
        let (item, mut key) = match node {
            Some(n) => describe(&n.path, SCENE_ITEMS, &|prefix, name_key| {
                self.name_of(prefix, name_key)
            }),
            None => (None, None),
        };
        if let Some(f) = field {
            key = Some(match key {
                Some(k) => format!("{k}.{f}"),
                None => f,
            });
        }
        SceneError::Syntax {
            at: Location {
                file: self.file.into(),
                line,
                item: item.map(String::into_boxed_str),
                key: key.map(String::into_boxed_str),
            },
            message,
        }
    }
}

/// One JSON value: its path from the root and its byte range (to the end of the text when
/// the value is unfinished).
#[derive(Debug)]
struct JsonNode {
    path: Vec<Seg>,
    start: usize,
    end: usize,
    object: bool,
}

/// Where every value of a JSON text is. Built by a tolerant scanner that stops at the first
/// syntax error (serde_json reports those itself); it never panics and never recurses
/// deeper than serde_json does.
#[derive(Debug, Default)]
struct JsonIndex {
    nodes: Vec<JsonNode>,
}

impl JsonIndex {
    fn build(text: &str) -> JsonIndex {
        let mut w = Scanner {
            text,
            b: text.as_bytes(),
            i: 0,
            nodes: Vec::new(),
        };
        let mut path = Vec::new();
        w.value(&mut path, 0);
        JsonIndex { nodes: w.nodes }
    }

    fn find(&self, path: &[Seg]) -> Option<&JsonNode> {
        self.nodes.iter().find(|n| n.path == path)
    }

    /// The deepest value holding byte `offset` (only objects when `objects_only`).
    fn deepest_at(&self, offset: usize, objects_only: bool) -> Option<&JsonNode> {
        self.nodes
            .iter()
            .filter(|n| n.start <= offset && offset < n.end && (n.object || !objects_only))
            .max_by_key(|n| (n.path.len(), n.start))
    }
}

struct Scanner<'a> {
    text: &'a str,
    b: &'a [u8],
    i: usize,
    nodes: Vec<JsonNode>,
}

/// serde_json's own recursion limit.
const MAX_DEPTH: usize = 128;

impl Scanner<'_> {
    fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    fn ws(&mut self) {
        while matches!(self.peek(), Some(b' ' | b'\t' | b'\r' | b'\n')) {
            self.i += 1;
        }
    }

    fn value(&mut self, path: &mut Vec<Seg>, depth: usize) -> bool {
        self.ws();
        let Some(c) = self.peek() else { return false };
        if depth > MAX_DEPTH {
            return false;
        }
        let idx = self.nodes.len();
        self.nodes.push(JsonNode {
            path: path.clone(),
            start: self.i,
            end: self.b.len(),
            object: c == b'{',
        });
        let ok = match c {
            b'{' => self.object(path, depth),
            b'[' => self.array(path, depth),
            b'"' => self.string().is_some(),
            _ => self.scalar(),
        };
        if ok {
            self.nodes[idx].end = self.i;
        }
        ok
    }

    fn object(&mut self, path: &mut Vec<Seg>, depth: usize) -> bool {
        self.i += 1;
        self.ws();
        if self.peek() == Some(b'}') {
            self.i += 1;
            return true;
        }
        loop {
            self.ws();
            let Some(k) = self.string() else { return false };
            self.ws();
            if self.peek() != Some(b':') {
                return false;
            }
            self.i += 1;
            path.push(Seg::Key(k));
            let ok = self.value(path, depth + 1);
            path.pop();
            if !ok {
                return false;
            }
            self.ws();
            match self.peek() {
                Some(b',') => self.i += 1,
                Some(b'}') => {
                    self.i += 1;
                    return true;
                }
                _ => return false,
            }
        }
    }

    fn array(&mut self, path: &mut Vec<Seg>, depth: usize) -> bool {
        self.i += 1;
        self.ws();
        if self.peek() == Some(b']') {
            self.i += 1;
            return true;
        }
        let mut n = 0;
        loop {
            path.push(Seg::Index(n));
            let ok = self.value(path, depth + 1);
            path.pop();
            if !ok {
                return false;
            }
            n += 1;
            self.ws();
            match self.peek() {
                Some(b',') => self.i += 1,
                Some(b']') => {
                    self.i += 1;
                    return true;
                }
                _ => return false,
            }
        }
    }

    /// A string starting at the cursor, decoded; `None` when it is not one.
    fn string(&mut self) -> Option<String> {
        if self.peek() != Some(b'"') {
            return None;
        }
        let start = self.i;
        self.i += 1;
        while let Some(c) = self.peek() {
            match c {
                b'\\' => self.i += 2,
                b'"' => {
                    self.i += 1;
                    let raw = self.text.get(start..self.i)?;
                    return Some(
                        serde_json::from_str::<String>(raw)
                            .unwrap_or_else(|_| raw.trim_matches('"').to_string()),
                    );
                }
                _ => self.i += 1,
            }
        }
        None
    }

    fn scalar(&mut self) -> bool {
        let start = self.i;
        while let Some(c) = self.peek() {
            if matches!(c, b',' | b']' | b'}' | b' ' | b'\t' | b'\r' | b'\n') {
                break;
            }
            self.i += 1;
        }
        self.i > start
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn scenes_dir() -> PathBuf {
        PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../fleet_configs/scenes"
        ))
    }

    fn load(text: &str) -> Result<Scene, SceneError> {
        Scene::from_json_str(text, "s.json", &scenes_dir())
    }

    fn err(text: &str) -> (SceneError, String) {
        match load(text) {
            Ok(_) => panic!("loaded:\n{text}"),
            Err(e) => {
                let m = e.to_string();
                (e, m)
            }
        }
    }

    fn assert_msg(m: &str, prefix: &str) {
        assert!(
            m.starts_with(prefix),
            "message\n  {m}\ndoes not start with\n  {prefix}"
        );
    }

    /// A scene with the agent on line 3 and the peers from line 4, one per line.
    fn scene(agent: &str, peers: &[&str], params: &str) -> String {
        format!(
            "{{\n  \"map\": \"../maps/parking_lot.toml\",\n  \"agent\": {agent},\n  \"peers\": [\n{}\n  ],\n  \"params\": {params}\n}}\n",
            peers
                .iter()
                .map(|p| format!("    {p}"))
                .collect::<Vec<_>>()
                .join(",\n")
        )
    }

    const AGENT: &str = r#"{"id": "car_1", "pose": [1200, 905, 0], "goal": "4"}"#;

    #[test]
    fn minimal_scene_and_defaults() {
        let s = Scene::from_str(
            r#"{"map": "../maps/parking_lot.toml", "agent": {"id": "a", "pose": [1200, 905, 360], "goal": [2000, 905, 0]}}"#,
            &scenes_dir(),
        )
        .unwrap();
        assert_eq!(s.agent.pose, Pose::new(1200.0, 905.0, 0.0));
        assert_eq!(s.agent.goal_pose, Pose::new(2000.0, 905.0, 0.0));
        assert!(s.agent.candidates.is_none());
        assert!(s.peers.is_empty());
        assert_eq!(s.params, SceneParams::default());
        assert!(s.map_path.ends_with("scenes/../maps/parking_lot.toml"));
    }

    #[test]
    fn full_scene() {
        let s = load(&scene(
            r#"{"id": "car_1", "pose": [1200, 905, 0], "goal": "4", "candidates": [[[1200, 905, 0], [1300, 905, 0]], [[1200, 905, 0]]]}"#,
            &[
                r#"{"id": "car_2", "pose": [2800, 905, 180], "goal": "1"}"#,
                r#"{"id": "car_3", "pose": [2000, 905, 0], "path": [[2000, 905, 0], [2150, 905, 0]]}"#,
                r#"{"id": "car_4", "pose": [355, 1700, -90], "goal": null}"#,
            ],
            r#"{"footprint": [400, 180], "max_step": 160, "safety_margin": 20, "separation": 50, "k": 5, "seed": 9, "single_path": true, "no_verify": true}"#,
        ))
        .unwrap();
        assert_eq!(s.agent.candidates.as_ref().unwrap().len(), 2);
        assert_eq!(
            s.peer("car_2").unwrap().intent,
            PeerIntent::Goal {
                goal: PlaceRef::Place("1".into()),
                pose: Pose::new(880.0, 310.0, -90.0)
            }
        );
        assert!(matches!(&s.peer("car_3").unwrap().intent, PeerIntent::Path(p) if p.len() == 2));
        assert_eq!(s.peer("car_4").unwrap().intent, PeerIntent::Stay);
        let p = s.params;
        assert_eq!(
            p.vehicle.footprint,
            Footprint {
                length: 400.0,
                width: 180.0
            }
        );
        assert_eq!(
            (
                p.vehicle.max_step,
                p.vehicle.safety_margin,
                p.vehicle.separation
            ),
            (160.0, 20.0, 50.0)
        );
        assert_eq!(
            (p.k, p.seed, p.single_path, p.no_verify),
            (5, 9, true, true)
        );
    }

    #[test]
    fn unknown_fields() {
        let (e, m) = err(&scene(
            AGENT,
            &[r#"{"id": "car_2", "pose": [2800, 905, 180], "speed": 3}"#],
            "{}",
        ));
        assert!(matches!(e, SceneError::Syntax { .. }));
        assert_msg(
            &m,
            "s.json:5: peer \"car_2\": key speed: unknown field `speed`",
        );
        let (_, m) = err(&scene(
            r#"{"id": "car_1", "pose": [1200, 905, 0], "goal": "4", "colour": 1}"#,
            &[],
            "{}",
        ));
        assert_msg(
            &m,
            "s.json:3: agent \"car_1\": key colour: unknown field `colour`",
        );
        let (_, m) = err(&scene(AGENT, &[], r#"{"kk": 3}"#));
        assert_msg(&m, "s.json:7: key params.kk: unknown field `kk`");
        let (_, m) = err("{\"map\": \"x\",\n \"extra\": 1}");
        assert_msg(&m, "s.json:2: key extra: unknown field `extra`");
    }

    #[test]
    fn a_peer_history_is_read_and_checked() {
        let peer = |history: &str| {
            format!(
                r#"{{"id": "car_2", "pose": [2800, 905, 180], "goal": "1", "history": {history}}}"#
            )
        };
        let agent = r#"{"id": "car_1", "pose": [1200, 905, 0], "goal": "4"}"#;
        let ok = load(&scene(
            agent,
            &[&peer("[[3000, 905, 180], [2900, 905, 180]]")],
            "{}",
        ))
        .expect("loads");
        assert_eq!(ok.peers[0].history.len(), 2);
        assert_eq!(ok.peers[0].history[1].x, 2900.0);
        let (_, m) = err(&scene(agent, &[&peer("[[3000, 905]]")], "{}"));
        assert_msg(
            &m,
            "s.json:5: peer \"car_2\": key history: expected a pose [x, y, theta], got 2 numbers",
        );
        let (_, m) = err(&scene(agent, &[&peer("[[1e400, 905, 0]]")], "{}"));
        assert!(
            m.starts_with("s.json:"),
            "a number out of range names the place: {m}"
        );
    }

    #[test]
    fn missing_fields() {
        let (_, m) = err(&scene(
            r#"{"id": "car_1", "pose": [1200, 905, 0]}"#,
            &[],
            "{}",
        ));
        assert_msg(
            &m,
            "s.json:3: agent \"car_1\": key goal: missing field `goal`",
        );
        let (_, m) = err(&scene(AGENT, &[r#"{"id": "car_2"}"#], "{}"));
        assert_msg(
            &m,
            "s.json:5: peer \"car_2\": key pose: missing field `pose`",
        );
        let (_, m) = err("{\"map\": \"../maps/parking_lot.toml\"}");
        assert_msg(&m, "s.json:1: key agent: missing field `agent`");
    }

    #[test]
    fn wrong_types_and_syntax() {
        let (_, m) = err(&scene(
            AGENT,
            &[r#"{"id": "car_2", "pose": [2800, "x", 180]}"#],
            "{}",
        ));
        assert_msg(
            &m,
            "s.json:5: peer \"car_2\": key pose: invalid type: string \"x\", expected f64",
        );
        let (_, m) = err(&scene(AGENT, &[], r#"{"k": -1}"#));
        assert_msg(&m, "s.json:7: key params.k: invalid value: integer `-1`");
        let (_, m) = err(&scene(
            r#"{"id": "car_1", "pose": [1200, 905, 0], "goal": {"x": 1}}"#,
            &[],
            "{}",
        ));
        assert_msg(&m, "s.json:3: agent \"car_1\": key goal: invalid type: map, expected a place name or a pose");
        let (e, m) = err("{\n  \"map\": \"x\",\n  \"agent\": {\n");
        assert!(matches!(e, SceneError::Syntax { .. }));
        assert_msg(&m, "s.json:4: EOF while parsing");
        let (_, m) = err("{\n  \"map\": \"x\" \"agent\"\n}");
        assert_msg(&m, "s.json:2: expected `,` or `}`");
    }

    #[test]
    fn map_errors() {
        let (e, m) =
            err(&scene(AGENT, &[], "{}").replace("../maps/parking_lot.toml", "../maps/none.toml"));
        assert!(matches!(e, SceneError::Map { .. }));
        assert_msg(&m, "s.json:2: key map: cannot load the map: ");
        assert!(m.contains("maps/none.toml: cannot read map"), "{m}");
        let (_, m) = err(&scene(AGENT, &[], "{}").replace("../maps/parking_lot.toml", " "));
        assert_msg(&m, "s.json:2: key map: empty map path");
    }

    #[test]
    fn ids() {
        let (e, m) = err(&scene(
            r#"{"id": "car 1", "pose": [1200, 905, 0], "goal": "4"}"#,
            &[],
            "{}",
        ));
        assert!(matches!(
            e,
            SceneError::Agent {
                problem: AgentProblem::BadId { .. },
                ..
            }
        ));
        assert_msg(&m, "s.json:3: agent \"car 1\": key id: bad id \"car 1\"");
        let (_, m) = err(&scene(
            AGENT,
            &[r#"{"id": "car_1", "pose": [2800, 905, 180]}"#],
            "{}",
        ));
        assert_msg(
            &m,
            "s.json:5: peer \"car_1\": key id: duplicate id \"car_1\"",
        );
        let (_, m) = err(&scene(
            AGENT,
            &[
                r#"{"id": "car_2", "pose": [2800, 905, 180]}"#,
                r#"{"id": "car_2", "pose": [2000, 905, 180]}"#,
            ],
            "{}",
        ));
        assert_msg(
            &m,
            "s.json:6: peer \"car_2\": key id: duplicate id \"car_2\"",
        );
    }

    #[test]
    fn poses_and_goals() {
        let (e, m) = err(&scene(
            r#"{"id": "car_1", "pose": [1200, 905], "goal": "4"}"#,
            &[],
            "{}",
        ));
        assert!(matches!(e, SceneError::WrongLength { got: 2, .. }));
        assert_msg(
            &m,
            "s.json:3: agent \"car_1\": key pose: expected [x, y, theta], got 2 numbers",
        );
        let (_, m) = err(&scene(
            r#"{"id": "car_1", "pose": [-5, 905, 0], "goal": "4"}"#,
            &[],
            "{}",
        ));
        assert_msg(
            &m,
            "s.json:3: agent \"car_1\": key pose: (-5, 905) is outside the map",
        );
        let (_, m) = err(&scene(
            AGENT,
            &[r#"{"id": "car_2", "pose": [1200, 310, 0]}"#],
            "{}",
        ));
        assert_msg(
            &m,
            "s.json:5: peer \"car_2\": key pose: (1200, 310) is inside obstacle \"parked_car_1\"",
        );
        let (_, m) = err(&scene(
            AGENT,
            &[r#"{"id": "car_2", "pose": [2800, 905, 180], "goal": "Z"}"#],
            "{}",
        ));
        assert_msg(
            &m,
            "s.json:5: peer \"car_2\": key goal: unknown place \"Z\"",
        );
        let (_, m) = err(&scene(
            r#"{"id": "car_1", "pose": [1200, 905, 0], "goal": [1, 1, 0]}"#,
            &[],
            "{}",
        ));
        assert_msg(
            &m,
            "s.json:3: agent \"car_1\": key goal: (1, 1) is inside obstacle \"fence_north\"",
        );
        let (_, m) = err(&scene(
            AGENT,
            &[r#"{"id": "car_2", "pose": [1200, 905, 180]}"#],
            "{}",
        ));
        assert_msg(
            &m,
            "s.json:5: peer \"car_2\": key pose: starts where agent \"car_1\" starts",
        );
    }

    #[test]
    fn peer_goal_and_path() {
        let (e, m) = err(&scene(
            AGENT,
            &[r#"{"id": "car_2", "pose": [2000, 905, 0], "goal": "1", "path": [[2000, 905, 0]]}"#],
            "{}",
        ));
        assert!(matches!(e, SceneError::BadValue { .. }));
        assert_msg(
            &m,
            "s.json:5: peer \"car_2\": key path: give at most one of goal or path",
        );
    }

    #[test]
    fn paths() {
        let peer =
            |path: &str| format!(r#"{{"id": "car_2", "pose": [2000, 905, 0], "path": {path}}}"#);
        let cases = [
            ("[]", "s.json:5: peer \"car_2\": key path: path: expected 1 to 10000 waypoints, got 0"),
            ("[[2000, 905, 0], [2100, 905]]", "s.json:5: peer \"car_2\": key path: expected a waypoint [x, y, theta], got 2 numbers"),
            ("[[2000, 905, 0], [2151, 905, 0]]", "s.json:5: peer \"car_2\": key path: path: step 0 to 1 is 151.0 long, more than max_step 150"),
            ("[[2000, 905, 90]]", "s.json:5: peer \"car_2\": key path: path: waypoint 0 [2000, 905, 90] is not the vehicle's pose [2000, 905, 0]"),
        ];
        for (path, want) in cases {
            let (_, m) = err(&scene(AGENT, &[&peer(path)], "{}"));
            assert_msg(&m, want);
        }
        // A waypoint on its own line is named by that line.
        let (e, m) = err(&scene(
            r#"{"id": "car_1", "pose": [1200, 905, 0], "goal": "4", "candidates": [
      [[1200, 905, 0],
       [1350, 905, 0],
       [1600, 905, 0]]]}"#,
            &[],
            "{}",
        ));
        assert!(matches!(e, SceneError::BadPath { .. }));
        assert_msg(
            &m,
            "s.json:6: agent \"car_1\": key candidates: candidate 0: step 1 to 2 is 250.0 long",
        );
        let (_, m) = err(&scene(
            r#"{"id": "car_1", "pose": [1200, 905, 0], "goal": "4", "candidates": []}"#,
            &[],
            "{}",
        ));
        assert_msg(
            &m,
            "s.json:3: agent \"car_1\": key candidates: expected 1 to 32 candidate paths, got 0",
        );
        // The step limit follows a max_step override.
        load(&scene(
            AGENT,
            &[&peer("[[2000, 905, 0], [2151, 905, 0]]")],
            r#"{"max_step": 200}"#,
        ))
        .unwrap();
    }

    #[test]
    fn params() {
        let cases = [
            (r#"{"footprint": [450]}"#, "s.json:7: key params.footprint: expected [length, width], got 1 numbers"),
            (r#"{"footprint": [450, 0]}"#, "s.json:7: key params.footprint: expected a positive finite length and width, got 0"),
            (r#"{"max_step": 0}"#, "s.json:7: key params.max_step: expected a positive finite distance, got 0"),
            (r#"{"safety_margin": -1}"#, "s.json:7: key params.safety_margin: expected a non-negative finite distance, got -1"),
            (r#"{"separation": -0.5}"#, "s.json:7: key params.separation: expected a non-negative"),
            (r#"{"k": 0}"#, "s.json:7: key params.k: expected 1 to 32 candidates, got 0"),
            (r#"{"k": 33}"#, "s.json:7: key params.k: expected 1 to 32 candidates, got 33"),
        ];
        for (params, want) in cases {
            let (e, m) = err(&scene(AGENT, &[], params));
            assert!(
                matches!(
                    e,
                    SceneError::BadNumber { .. } | SceneError::WrongLength { .. }
                ),
                "{m}"
            );
            assert_msg(&m, want);
        }
    }

    #[test]
    fn read_error() {
        let e = Scene::load("/nonexistent/s.json").unwrap_err();
        assert!(e
            .to_string()
            .starts_with("/nonexistent/s.json: cannot read scene"));
        assert!(e.location().is_none());
    }

    #[test]
    fn index_tolerates_garbage() {
        for text in [
            "",
            "{",
            "[[[[",
            "{\"a\":",
            "\"\\",
            "{\"a\" 1}",
            "[1,,]",
            "é{\"x\":[é]}",
        ] {
            let _ = JsonIndex::build(text);
        }
        let deep = "[".repeat(10_000);
        assert!(JsonIndex::build(&deep).nodes.len() <= MAX_DEPTH + 2);
        let i = JsonIndex::build(r#"{"a": [1, {"b": "x\"y"}], "c": 2}"#);
        let b = i.find(&[key("a"), Seg::Index(1), key("b")]).unwrap();
        assert_eq!((b.start, b.end), (16, 22));
    }

    proptest! {
        #[test]
        fn garbage_never_panics(text in "\\PC{0,300}") {
            let _ = load(&text);
        }

        #[test]
        fn json_like_garbage_never_panics(parts in proptest::collection::vec(prop_oneof![
            Just("{".to_string()), Just("}".to_string()), Just("[".to_string()), Just("]".to_string()),
            Just(",".to_string()), Just(":".to_string()),
            Just("\"map\":\"../maps/parking_lot.toml\"".to_string()),
            Just("\"agent\":".to_string()), Just("\"peers\":".to_string()), Just("\"params\":".to_string()),
            Just("\"id\":\"car_1\"".to_string()), Just("\"id\":\"car_2\"".to_string()),
            Just("\"pose\":[1200,905,0]".to_string()), Just("\"goal\":\"4\"".to_string()),
            Just("\"path\":[[1200,905,0],[1300,905,0]]".to_string()),
            Just("\"candidates\":[[[1200,905,0]]]".to_string()),
            "\"[a-z_]{1,8}\":-?[0-9]{1,5}",
            "\\[(-?[0-9]{1,4},){0,3}-?[0-9]{1,4}\\]",
        ], 0..40)) {
            let text = parts.concat();
            if let Err(e) = load(&text) {
                let m = e.to_string();
                prop_assert!(m.starts_with("s.json:"), "{}", m);
            }
        }
    }
}
