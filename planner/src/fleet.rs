//! Fleet files (design §12): which map, the world and vehicle parameters, the language
//! backends, and the agents with their starts and goals.
//!
//! ```toml
//! fleet = "demo"
//! map = "maps/parking_lot.toml"     # relative to this file
//! [world]
//! max_steps = 400
//! trigger_radius = 700              # default 700
//! cooldown_steps = 3                # default 3
//! step_hz = 5                       # default 5
//! max_hold_steps = 10               # default 10
//! max_pose_age_ms = 1000            # default 1000: an older peer pose is not trusted
//! max_latency_ms = 0                # default 0: assumed bound on a pose's time in transit
//! seed = 0                          # default 0
//! [vehicle]
//! footprint = [450, 200]
//! max_step = 150
//! safety_margin = 30
//! separation = 60
//! [language]
//! backend = "offline"               # offline | openai; default offline
//! # program = "openai"              # per-step overrides: utterance, goal, instruction, program
//! [[agent]]
//! id = "car_1"
//! start = "1"                       # a place name or [x, y, theta]
//! goal = "8"
//! ```
//!
//! Loading is read → parse (private raw structs keeping source spans) → validate. The map is
//! loaded too, and every agent's start and goal resolved to a [`Pose`]. Errors are
//! [`FleetError`]s whose messages name the file, the line, and the key or agent, e.g.
//! `fleet_configs/lot.toml:23: agent "car_2": key start: starts where agent "car_1" starts`.
//!
//! Footprint-level checks (two starts whose footprints overlap, a start too close to an
//! obstacle) belong to the collision module and are not done here.

use crate::geom::{Footprint, Pose, VehicleParams};
use crate::map::{item_label, ItemRule, Location, Map, MapError, Place, Source};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// A validated fleet file with its map loaded.
#[derive(Debug, Clone, PartialEq)]
pub struct Fleet {
    /// The fleet's name: the `<fleet>` of every Zenoh key `cape/<fleet>/...`.
    pub name: String,
    /// The map file, resolved against the fleet file's folder.
    pub map_path: PathBuf,
    /// The loaded map.
    pub map: Map,
    /// Episode and negotiation parameters.
    pub world: WorldParams,
    /// The vehicles' physical parameters (every vehicle of a fleet is the same).
    pub vehicle: VehicleParams,
    /// Which language backend each negotiation step uses.
    pub language: LanguageConfig,
    /// The agents, in file order. Ids are unique; no two share a start.
    pub agents: Vec<AgentSpec>,
}

/// The `[world]` table: episode length and negotiation timing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WorldParams {
    /// An episode ends after this many execution steps.
    pub max_steps: u32,
    /// A peer closer than this (map units) triggers a negotiation. Default 700.
    pub trigger_radius: f64,
    /// No new session among the same members for this many steps after one. Default 3.
    pub cooldown_steps: u32,
    /// Live execution steps per second (kinematic bodies, real-time mode). Default 5.
    pub step_hz: f64,
    /// A vehicle that has held this many steps re-opens negotiation. Default 10.
    pub max_hold_steps: u32,
    /// Live mode: a peer's pose older than this (ms, since it arrived, plus how late it
    /// came) is not trusted as where the peer is: the runtime guard keeps clear of every
    /// place the peer could have reached since. Default 1000.
    pub max_pose_age_ms: u64,
    /// Live mode: an assumed bound on how long a pose spends in transit, ms, added to the
    /// age of every peer pose. Stamps measure only how much later than the quickest a pose
    /// came (clocks may differ), not the delay all poses share; this is that delay's bound.
    /// A peer whose clock exchanges bound its poses' age tighter is taken at that bound
    /// instead, so one slow link's figure does not grow every peer. Default 0 (a LAN); set
    /// it for a link known to be slow.
    pub max_latency_ms: u64,
    /// Seed for everything random in an episode. Default 0.
    pub seed: u64,
}

impl Default for WorldParams {
    /// The §12 defaults, with `max_steps` 400.
    fn default() -> Self {
        WorldParams {
            max_steps: 400,
            trigger_radius: 700.0,
            cooldown_steps: 3,
            step_hz: 5.0,
            max_hold_steps: 10,
            max_pose_age_ms: 1000,
            max_latency_ms: 0,
            seed: 0,
        }
    }
}

/// A language backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The embedded, deterministic offline backend.
    Offline,
    /// An OpenAI-compatible `/v1/chat/completions` server.
    Openai,
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Backend::Offline => "offline",
            Backend::Openai => "openai",
        })
    }
}

/// One of the four language steps of a negotiation round, each with its own backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LanguageStep {
    /// Writing this agent's utterance.
    Utterance,
    /// Inferring the peers' goals.
    Goal,
    /// Deriving this agent's instruction from the utterances.
    Instruction,
    /// Synthesizing the DSL program.
    Program,
}

impl LanguageStep {
    /// All four steps, in the order a round runs them.
    pub const ALL: [LanguageStep; 4] = [
        LanguageStep::Utterance,
        LanguageStep::Goal,
        LanguageStep::Instruction,
        LanguageStep::Program,
    ];

    /// The step's key in the `[language]` table.
    pub fn key(self) -> &'static str {
        match self {
            LanguageStep::Utterance => "utterance",
            LanguageStep::Goal => "goal",
            LanguageStep::Instruction => "instruction",
            LanguageStep::Program => "program",
        }
    }
}

/// The `[language]` table, with the per-step overrides already applied.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LanguageConfig {
    /// The default backend (`backend = ...`, default offline).
    pub backend: Backend,
    /// Backend for the utterance step.
    pub utterance: Backend,
    /// Backend for goal inference.
    pub goal: Backend,
    /// Backend for the instruction step.
    pub instruction: Backend,
    /// Backend for program synthesis.
    pub program: Backend,
    /// The endpoint; present whenever some step uses [`Backend::Openai`] (it may also be
    /// present when none does, so a file can switch backends by one line).
    pub openai: Option<OpenAiConfig>,
}

impl Default for LanguageConfig {
    /// Every step offline.
    fn default() -> Self {
        LanguageConfig {
            backend: Backend::Offline,
            utterance: Backend::Offline,
            goal: Backend::Offline,
            instruction: Backend::Offline,
            program: Backend::Offline,
            openai: None,
        }
    }
}

impl LanguageConfig {
    /// The backend a step uses.
    pub fn backend_for(&self, step: LanguageStep) -> Backend {
        match step {
            LanguageStep::Utterance => self.utterance,
            LanguageStep::Goal => self.goal,
            LanguageStep::Instruction => self.instruction,
            LanguageStep::Program => self.program,
        }
    }

    /// True when some step uses the OpenAI-compatible backend.
    pub fn uses_openai(&self) -> bool {
        LanguageStep::ALL
            .iter()
            .any(|s| self.backend_for(*s) == Backend::Openai)
    }
}

/// The `[language.openai]` table: an OpenAI-compatible endpoint.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OpenAiConfig {
    /// Base URL up to and including `/v1`, e.g. `http://127.0.0.1:11434/v1`.
    pub base_url: String,
    /// Model name, e.g. `qwen2.5vl:7b`.
    pub model: String,
    /// Name of the environment variable holding the API key (never the key). Default
    /// `OPENAI_API_KEY`.
    pub api_key_env: String,
    /// Request timeout, seconds. Default 30.
    pub timeout_s: f64,
    /// Retries after a failed request. Default 2.
    pub max_retries: u32,
    /// Sampling temperature. Default 0.
    pub temperature: f64,
    /// Completion token limit. Default 512.
    pub max_tokens: u32,
    /// Send the rendered top-down image; false for text-only models. Default true.
    pub images: bool,
}

/// A start or goal as a file gives it: a place name, or a pose `[x, y, theta]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum PlaceRef {
    /// A place of the map, by name.
    Place(String),
    /// A pose in the map frame (theta normalised).
    Pose(Pose),
}

impl fmt::Display for PlaceRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlaceRef::Place(name) => write!(f, "place {name:?}"),
            PlaceRef::Pose(p) => write!(f, "[{}, {}, {}]", p.x, p.y, p.theta),
        }
    }
}

impl<'de> Deserialize<'de> for PlaceRef {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = PlaceRef;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a place name or a pose [x, y, theta]")
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<PlaceRef, E> {
                Ok(PlaceRef::Place(s.to_string()))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<PlaceRef, A::Error> {
                let mut v: Vec<f64> = Vec::with_capacity(3);
                while let Some(x) = seq.next_element::<f64>()? {
                    v.push(x);
                    if v.len() > 16 {
                        return Err(serde::de::Error::invalid_length(v.len(), &self));
                    }
                }
                match v.as_slice() {
                    [x, y, theta] => Ok(PlaceRef::Pose(Pose::new(*x, *y, *theta))),
                    _ => Err(serde::de::Error::invalid_length(v.len(), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

impl PlaceRef {
    /// The place this refers to, when it names one of the map's places.
    pub fn place<'m>(&self, map: &'m Map) -> Option<&'m Place> {
        match self {
            PlaceRef::Place(name) => map.place(name),
            PlaceRef::Pose(_) => None,
        }
    }

    /// The pose this refers to: a named place's pose, or the pose itself after checking it
    /// is finite, strictly inside the map and not inside an obstacle (a point test).
    pub fn resolve(&self, map: &Map) -> Result<Pose, AgentProblem> {
        match self {
            PlaceRef::Place(name) => {
                map.place(name)
                    .map(|p| p.pose)
                    .ok_or_else(|| AgentProblem::UnknownPlace {
                        name: name.clone(),
                        known: map
                            .places
                            .iter()
                            .map(|p| p.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", "),
                    })
            }
            PlaceRef::Pose(p) => check_pose(map, p),
        }
    }
}

/// Checks a pose given in a file: finite, strictly inside the map, not inside an obstacle.
/// Returns it with theta normalised.
pub fn check_pose(map: &Map, p: &Pose) -> Result<Pose, AgentProblem> {
    if !p.is_finite() {
        return Err(AgentProblem::NotFinite);
    }
    let pose = Pose::new(p.x, p.y, p.theta);
    if !map.contains_point(&pose.point()) {
        return Err(AgentProblem::OutsideMap {
            x: pose.x,
            y: pose.y,
            width: map.width,
            height: map.height,
        });
    }
    if let Some(o) = map.obstacle_at(&pose.point()) {
        return Err(AgentProblem::InsideObstacle {
            x: pose.x,
            y: pose.y,
            obstacle: o.name.clone(),
        });
    }
    Ok(pose)
}

/// One agent of the fleet, with its start and goal resolved against the map.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AgentSpec {
    /// The id, 1-32 characters of `[A-Za-z0-9_-]` (it becomes a Zenoh key segment).
    pub id: String,
    /// The start as written.
    pub start: PlaceRef,
    /// The goal as written.
    pub goal: PlaceRef,
    /// The start pose.
    pub start_pose: Pose,
    /// The goal pose.
    pub goal_pose: Pose,
}

impl AgentSpec {
    /// Checks one agent against the map: a valid id, a start and a goal that resolve, and a
    /// goal that is not the start. On error, says which key (`id`, `start` or `goal`).
    pub fn resolve(
        id: &str,
        start: PlaceRef,
        goal: PlaceRef,
        map: &Map,
    ) -> Result<AgentSpec, (&'static str, AgentProblem)> {
        if !is_valid_id(id) {
            return Err(("id", AgentProblem::BadId { id: id.to_string() }));
        }
        let start_pose = start.resolve(map).map_err(|e| ("start", e))?;
        let goal_pose = goal.resolve(map).map_err(|e| ("goal", e))?;
        if start_pose.distance(&goal_pose) < SAME_POSITION {
            return Err(("goal", AgentProblem::GoalIsStart));
        }
        Ok(AgentSpec {
            id: id.to_string(),
            start,
            goal,
            start_pose,
            goal_pose,
        })
    }

    /// The goal's place on the map, when the goal names one (e.g. to see if it is the exit).
    pub fn goal_place<'m>(&self, map: &'m Map) -> Option<&'m Place> {
        self.goal.place(map)
    }
}

/// Two positions closer than this (map units) are the same position.
pub const SAME_POSITION: f64 = 1e-6;

/// Longest agent (and fleet) id.
pub const MAX_ID_LEN: usize = 32;

/// True for 1-32 characters of `[A-Za-z0-9_-]`: what agent and fleet ids must be, since
/// they become Zenoh key segments.
pub fn is_valid_id(id: &str) -> bool {
    (1..=MAX_ID_LEN).contains(&id.len())
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

/// Checks a group of agents against each other: unique ids and no two with the same start.
/// On error, gives the index of the later agent of the pair and the key.
pub fn check_group(agents: &[AgentSpec]) -> Result<(), (usize, &'static str, AgentProblem)> {
    for (j, b) in agents.iter().enumerate() {
        for a in &agents[..j] {
            if a.id == b.id {
                return Err((j, "id", AgentProblem::DuplicateId { id: b.id.clone() }));
            }
            if a.start_pose.distance(&b.start_pose) < SAME_POSITION {
                return Err((
                    j,
                    "start",
                    AgentProblem::SharedStart {
                        other: a.id.clone(),
                    },
                ));
            }
        }
    }
    Ok(())
}

/// What is wrong with an agent's id, start or goal (no location: the caller adds it).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AgentProblem {
    /// The id is not 1-32 characters of `[A-Za-z0-9_-]`.
    #[error("bad id {id:?}: ids are 1-32 characters of A-Z a-z 0-9 _ - (they become Zenoh key segments)")]
    BadId {
        /// The id.
        id: String,
    },
    /// Another agent has the same id.
    #[error("duplicate id {id:?}")]
    DuplicateId {
        /// The id.
        id: String,
    },
    /// The name is not a place of the map.
    #[error("unknown place {name:?} (the map has {known})")]
    UnknownPlace {
        /// The name.
        name: String,
        /// The map's place names, comma-separated.
        known: String,
    },
    /// A pose with NaN or infinite values.
    #[error("pose is not finite")]
    NotFinite,
    /// A pose outside the map.
    #[error("({x}, {y}) is outside the map (0, {width}) x (0, {height})")]
    OutsideMap {
        /// The x.
        x: f64,
        /// The y.
        y: f64,
        /// The map width.
        width: f64,
        /// The map height.
        height: f64,
    },
    /// A pose inside an obstacle.
    #[error("({x}, {y}) is inside obstacle {obstacle:?}")]
    InsideObstacle {
        /// The x.
        x: f64,
        /// The y.
        y: f64,
        /// The obstacle.
        obstacle: String,
    },
    /// Two agents start at the same position.
    #[error("starts where agent {other:?} starts")]
    SharedStart {
        /// The agent that starts there first (in file order).
        other: String,
    },
    /// The goal is where the agent starts.
    #[error("the goal is the start position")]
    GoalIsStart,
}

/// Why a fleet file was rejected. Every variant but [`FleetError::Read`] carries a
/// [`Location`], and its message starts with it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FleetError {
    /// The file could not be read.
    #[error("{file}: cannot read fleet: {source}")]
    Read {
        /// The file.
        file: String,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// Not TOML, or not the fleet schema: a syntax error, an unknown or missing key, a value
    /// of the wrong type, an unknown backend.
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
        /// The `map` key.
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
    /// A list of numbers has the wrong length (a footprint is `[length, width]`).
    #[error("{at}: expected {expected}, got {got} numbers")]
    WrongLength {
        /// Where.
        at: Location,
        /// What was expected.
        expected: &'static str,
        /// How many numbers were given.
        got: usize,
    },
    /// A string value is not acceptable (the fleet name, the map path, an OpenAI setting).
    #[error("{at}: {reason}")]
    BadValue {
        /// Where.
        at: Location,
        /// Why.
        reason: String,
    },
    /// Some step uses `openai` but there is no `[language.openai]` table.
    #[error("{at}: [language.openai] is required: {steps} use the openai backend")]
    OpenAiMissing {
        /// The `[language]` table (or the top of the file).
        at: Location,
        /// The steps that use openai.
        steps: String,
    },
    /// An agent's id, start or goal is wrong.
    #[error("{at}: {problem}")]
    Agent {
        /// The agent and key.
        at: Location,
        /// What is wrong.
        problem: AgentProblem,
    },
}

impl FleetError {
    /// Where the error is, for every variant but [`FleetError::Read`].
    pub fn location(&self) -> Option<&Location> {
        match self {
            FleetError::Read { .. } => None,
            FleetError::Syntax { at, .. }
            | FleetError::Map { at, .. }
            | FleetError::BadNumber { at, .. }
            | FleetError::WrongLength { at, .. }
            | FleetError::BadValue { at, .. }
            | FleetError::OpenAiMissing { at, .. }
            | FleetError::Agent { at, .. } => Some(at),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Raw file structs
// ---------------------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFleet {
    fleet: Spanned<String>,
    map: Spanned<String>,
    world: Spanned<RawWorld>,
    vehicle: Spanned<RawVehicle>,
    #[serde(default)]
    language: Option<Spanned<RawLanguage>>,
    #[serde(default)]
    agent: Vec<Spanned<RawAgent>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWorld {
    max_steps: Spanned<u32>,
    #[serde(default)]
    trigger_radius: Option<Spanned<f64>>,
    #[serde(default)]
    cooldown_steps: Option<Spanned<u32>>,
    #[serde(default)]
    step_hz: Option<Spanned<f64>>,
    #[serde(default)]
    max_hold_steps: Option<Spanned<u32>>,
    #[serde(default)]
    max_pose_age_ms: Option<Spanned<u64>>,
    #[serde(default)]
    max_latency_ms: Option<Spanned<u64>>,
    #[serde(default)]
    seed: Option<Spanned<u64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVehicle {
    footprint: Spanned<Vec<f64>>,
    max_step: Spanned<f64>,
    safety_margin: Spanned<f64>,
    separation: Spanned<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLanguage {
    #[serde(default)]
    backend: Option<Backend>,
    #[serde(default)]
    utterance: Option<Backend>,
    #[serde(default)]
    goal: Option<Backend>,
    #[serde(default)]
    instruction: Option<Backend>,
    #[serde(default)]
    program: Option<Backend>,
    #[serde(default)]
    openai: Option<Spanned<RawOpenAi>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOpenAi {
    base_url: Spanned<String>,
    model: Spanned<String>,
    #[serde(default)]
    api_key_env: Option<Spanned<String>>,
    #[serde(default)]
    timeout_s: Option<Spanned<f64>>,
    #[serde(default)]
    max_retries: Option<Spanned<u32>>,
    #[serde(default)]
    temperature: Option<Spanned<f64>>,
    #[serde(default)]
    max_tokens: Option<Spanned<u32>>,
    #[serde(default)]
    images: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAgent {
    id: Spanned<String>,
    start: Spanned<PlaceRef>,
    goal: Spanned<PlaceRef>,
}

const FLEET_ITEMS: &[ItemRule] = &[ItemRule {
    list: "agent",
    label: "agent",
    name_key: "id",
    is_array: true,
}];

// ---------------------------------------------------------------------------------------
// Loading and validation
// ---------------------------------------------------------------------------------------

impl Fleet {
    /// Reads and validates the fleet file at `path` and the map it names (relative to the
    /// fleet file's folder).
    pub fn load(path: impl AsRef<Path>) -> Result<Fleet, FleetError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| FleetError::Read {
            file: file.clone(),
            source,
        })?;
        let base = path.parent().unwrap_or(Path::new(""));
        Fleet::from_toml_str(&text, &file, base)
    }

    /// Parses and validates a fleet from TOML text; `source_name` is what messages call the
    /// file, and the map path is resolved against `base_dir`.
    pub fn from_toml_str(
        text: &str,
        source_name: &str,
        base_dir: &Path,
    ) -> Result<Fleet, FleetError> {
        let src = Source::new(source_name, text);
        let raw: RawFleet = toml::from_str(text).map_err(|e| {
            let (at, message) = src.toml_error(&e, FLEET_ITEMS);
            FleetError::Syntax { at, message }
        })?;
        validate(&src, raw, base_dir)
    }

    /// The agent with this id.
    pub fn agent(&self, id: &str) -> Option<&AgentSpec> {
        self.agents.iter().find(|a| a.id == id)
    }
}

fn top(src: &Source<'_>, span: Range<usize>, key: &str) -> Location {
    src.at(span.start, None, Some(key))
}

fn bad_number(at: Location, expected: &'static str, value: impl fmt::Display) -> FleetError {
    FleetError::BadNumber {
        at,
        expected,
        value: value.to_string(),
    }
}

/// An optional count key with a default that must be at least 1.
fn at_least_one<T: Copy + PartialOrd + From<u8> + fmt::Display>(
    src: &Source<'_>,
    value: &Option<Spanned<T>>,
    key: &'static str,
    default: T,
    expected: &'static str,
) -> Result<T, FleetError> {
    match value {
        None => Ok(default),
        Some(s) if *s.get_ref() >= T::from(1) => Ok(*s.get_ref()),
        Some(s) => Err(bad_number(top(src, s.span(), key), expected, s.get_ref())),
    }
}

/// An optional float key with a default and a range check.
fn float_in(
    src: &Source<'_>,
    v: &Option<Spanned<f64>>,
    key: &str,
    default: f64,
    ok: impl Fn(f64) -> bool,
    expected: &'static str,
) -> Result<f64, FleetError> {
    match v {
        None => Ok(default),
        Some(s) if ok(*s.get_ref()) => Ok(*s.get_ref()),
        Some(s) => Err(bad_number(top(src, s.span(), key), expected, s.get_ref())),
    }
}

fn validate(src: &Source<'_>, raw: RawFleet, base_dir: &Path) -> Result<Fleet, FleetError> {
    let name = raw.fleet.get_ref().clone();
    if !is_valid_id(&name) {
        return Err(FleetError::BadValue {
            at: top(src, raw.fleet.span(), "fleet"),
            reason: format!(
                "bad fleet name {name:?}: 1-32 characters of A-Z a-z 0-9 _ - (it becomes the Zenoh key segment cape/<fleet>)"
            ),
        });
    }

    let world = validate_world(src, raw.world.get_ref())?;
    let vehicle = validate_vehicle(src, raw.vehicle.get_ref())?;
    let language = match &raw.language {
        None => LanguageConfig::default(),
        Some(l) => validate_language(src, l)?,
    };

    // The map, relative to the fleet file.
    let map_at = top(src, raw.map.span(), "map");
    if raw.map.get_ref().trim().is_empty() {
        return Err(FleetError::BadValue {
            at: map_at,
            reason: "empty map path".into(),
        });
    }
    let map_path = base_dir.join(raw.map.get_ref());
    let map = Map::load(&map_path).map_err(|source| FleetError::Map {
        at: map_at,
        source: Box::new(source),
    })?;

    // Agents, each on its own, then as a group.
    let mut agents = Vec::with_capacity(raw.agent.len());
    let mut lines = Vec::with_capacity(raw.agent.len());
    for a in &raw.agent {
        let a = a.get_ref();
        let id = a.id.get_ref();
        let label = item_label("agent", id);
        let spans = |key: &str| match key {
            "id" => a.id.span(),
            "start" => a.start.span(),
            _ => a.goal.span(),
        };
        let spec = AgentSpec::resolve(
            id,
            a.start.get_ref().clone(),
            a.goal.get_ref().clone(),
            &map,
        )
        .map_err(|(key, problem)| FleetError::Agent {
            at: src.at(spans(key).start, Some(label.clone()), Some(key)),
            problem,
        })?;
        lines.push((a.id.span(), a.start.span()));
        agents.push(spec);
    }
    check_group(&agents).map_err(|(j, key, problem)| {
        let (id_span, start_span) = lines[j].clone();
        let span = if key == "id" { id_span } else { start_span };
        FleetError::Agent {
            at: src.at(
                span.start,
                Some(item_label("agent", &agents[j].id)),
                Some(key),
            ),
            problem,
        }
    })?;

    Ok(Fleet {
        name,
        map_path,
        map,
        world,
        vehicle,
        language,
        agents,
    })
}

fn validate_world(src: &Source<'_>, w: &RawWorld) -> Result<WorldParams, FleetError> {
    let d = WorldParams::default();
    let max_steps = *w.max_steps.get_ref();
    if max_steps == 0 {
        return Err(bad_number(
            top(src, w.max_steps.span(), "world.max_steps"),
            "at least 1 step",
            max_steps,
        ));
    }
    let trigger_radius = float_in(
        src,
        &w.trigger_radius,
        "world.trigger_radius",
        d.trigger_radius,
        |v| v > 0.0 && v.is_finite(),
        "a positive finite radius",
    )?;
    let step_hz = float_in(
        src,
        &w.step_hz,
        "world.step_hz",
        d.step_hz,
        |v| v > 0.0 && v <= 1000.0,
        "a rate in (0, 1000] steps per second",
    )?;
    let max_hold_steps = at_least_one(
        src,
        &w.max_hold_steps,
        "world.max_hold_steps",
        d.max_hold_steps,
        "at least 1 step",
    )?;
    let max_pose_age_ms = at_least_one(
        src,
        &w.max_pose_age_ms,
        "world.max_pose_age_ms",
        d.max_pose_age_ms,
        "at least 1 ms",
    )?;
    Ok(WorldParams {
        max_steps,
        trigger_radius,
        cooldown_steps: w
            .cooldown_steps
            .as_ref()
            .map_or(d.cooldown_steps, |s| *s.get_ref()),
        step_hz,
        max_hold_steps,
        max_pose_age_ms,
        max_latency_ms: w
            .max_latency_ms
            .as_ref()
            .map_or(d.max_latency_ms, |s| *s.get_ref()),
        seed: w.seed.as_ref().map_or(d.seed, |s| *s.get_ref()),
    })
}

fn validate_vehicle(src: &Source<'_>, v: &RawVehicle) -> Result<VehicleParams, FleetError> {
    let fp = v.footprint.get_ref();
    let at = top(src, v.footprint.span(), "vehicle.footprint");
    if fp.len() != 2 {
        return Err(FleetError::WrongLength {
            at,
            expected: "[length, width]",
            got: fp.len(),
        });
    }
    for x in fp {
        if !(*x > 0.0 && x.is_finite()) {
            return Err(bad_number(at, "a positive finite length and width", x));
        }
    }
    let positive = |s: &Spanned<f64>, key: &str| -> Result<f64, FleetError> {
        let x = *s.get_ref();
        if x > 0.0 && x.is_finite() {
            Ok(x)
        } else {
            Err(bad_number(
                top(src, s.span(), key),
                "a positive finite distance",
                x,
            ))
        }
    };
    let non_negative = |s: &Spanned<f64>, key: &str| -> Result<f64, FleetError> {
        let x = *s.get_ref();
        if x >= 0.0 && x.is_finite() {
            Ok(x)
        } else {
            Err(bad_number(
                top(src, s.span(), key),
                "a non-negative finite distance",
                x,
            ))
        }
    };
    Ok(VehicleParams {
        footprint: Footprint {
            length: fp[0],
            width: fp[1],
        },
        max_step: positive(&v.max_step, "vehicle.max_step")?,
        safety_margin: non_negative(&v.safety_margin, "vehicle.safety_margin")?,
        separation: non_negative(&v.separation, "vehicle.separation")?,
    })
}

fn validate_language(
    src: &Source<'_>,
    l: &Spanned<RawLanguage>,
) -> Result<LanguageConfig, FleetError> {
    let raw = l.get_ref();
    let backend = raw.backend.unwrap_or(Backend::Offline);
    let mut cfg = LanguageConfig {
        backend,
        utterance: raw.utterance.unwrap_or(backend),
        goal: raw.goal.unwrap_or(backend),
        instruction: raw.instruction.unwrap_or(backend),
        program: raw.program.unwrap_or(backend),
        openai: None,
    };
    match &raw.openai {
        Some(o) => cfg.openai = Some(validate_openai(src, o.get_ref())?),
        None if cfg.uses_openai() => {
            let steps: Vec<&str> = LanguageStep::ALL
                .iter()
                .filter(|s| cfg.backend_for(**s) == Backend::Openai)
                .map(|s| s.key())
                .collect();
            return Err(FleetError::OpenAiMissing {
                at: top(src, l.span(), "language.openai"),
                steps: steps.join(", "),
            });
        }
        None => {}
    }
    Ok(cfg)
}

fn validate_openai(src: &Source<'_>, o: &RawOpenAi) -> Result<OpenAiConfig, FleetError> {
    let bad = |span: Range<usize>, key: &str, reason: String| FleetError::BadValue {
        at: top(src, span, key),
        reason,
    };
    let url = o.base_url.get_ref().trim();
    let scheme_ok = url.starts_with("http://") || url.starts_with("https://");
    if !scheme_ok || url.len() <= "https://".len() || url.chars().any(char::is_whitespace) {
        return Err(bad(
            o.base_url.span(),
            "language.openai.base_url",
            format!("expected an http:// or https:// URL such as http://127.0.0.1:11434/v1, got {url:?}"),
        ));
    }
    let model = o.model.get_ref().trim();
    if model.is_empty() || model.chars().any(char::is_control) {
        return Err(bad(
            o.model.span(),
            "language.openai.model",
            format!("expected a model name, got {model:?}"),
        ));
    }
    let api_key_env = match &o.api_key_env {
        None => "OPENAI_API_KEY".to_string(),
        Some(s) => {
            let v = s.get_ref();
            let valid = !v.is_empty()
                && v.len() <= 128
                && !v.as_bytes()[0].is_ascii_digit()
                && v.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_');
            if !valid {
                let hint = if v.starts_with("sk-") || v.len() > 40 {
                    " (it names the environment variable holding the key; never put the key itself in a file)"
                } else {
                    ""
                };
                // Never echo what may be a secret.
                return Err(bad(
                    s.span(),
                    "language.openai.api_key_env",
                    format!("expected an environment variable name such as OPENAI_API_KEY{hint}"),
                ));
            }
            v.clone()
        }
    };
    let timeout_s = float_in(
        src,
        &o.timeout_s,
        "language.openai.timeout_s",
        30.0,
        |v| v > 0.0 && v <= 3600.0,
        "a timeout in (0, 3600] seconds",
    )?;
    let temperature = float_in(
        src,
        &o.temperature,
        "language.openai.temperature",
        0.0,
        |v| (0.0..=2.0).contains(&v),
        "a temperature in [0, 2]",
    )?;
    let max_retries = match &o.max_retries {
        None => 2,
        Some(s) if *s.get_ref() <= 10 => *s.get_ref(),
        Some(s) => {
            return Err(bad_number(
                top(src, s.span(), "language.openai.max_retries"),
                "at most 10 retries",
                s.get_ref(),
            ))
        }
    };
    let max_tokens = match &o.max_tokens {
        None => 512,
        Some(s) if *s.get_ref() >= 1 => *s.get_ref(),
        Some(s) => {
            return Err(bad_number(
                top(src, s.span(), "language.openai.max_tokens"),
                "at least 1 token",
                s.get_ref(),
            ))
        }
    };
    Ok(OpenAiConfig {
        base_url: url.to_string(),
        model: model.to_string(),
        api_key_env,
        timeout_s,
        max_retries,
        temperature,
        max_tokens,
        images: o.images.unwrap_or(true),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn configs() -> PathBuf {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../fleet_configs"))
    }

    const HEAD: &str = "fleet = \"lot\"\nmap = \"maps/parking_lot.toml\"\n[world]\nmax_steps = 400\n\
                        [vehicle]\nfootprint = [450, 200]\nmax_step = 150\nsafety_margin = 30\nseparation = 60\n";

    fn load(text: &str) -> Result<Fleet, FleetError> {
        Fleet::from_toml_str(text, "f.toml", &configs())
    }

    fn err(text: &str) -> (FleetError, String) {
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

    fn agent(id: &str, start: &str, goal: &str) -> String {
        format!("[[agent]]\nid = \"{id}\"\nstart = {start}\ngoal = {goal}\n")
    }

    #[test]
    fn defaults_apply() {
        let f = load(&format!(
            "{HEAD}{}",
            agent("car_1", "\"1\"", "[2000, 905, 540]")
        ))
        .unwrap();
        assert_eq!(f.name, "lot");
        assert_eq!(f.world, WorldParams::default());
        assert_eq!(f.vehicle, VehicleParams::default());
        assert_eq!(f.language, LanguageConfig::default());
        assert!(!f.language.uses_openai());
        assert_eq!(f.map.name, "parking_lot");
        assert!(f.map_path.ends_with("maps/parking_lot.toml"));
        let a = f.agent("car_1").unwrap();
        assert_eq!(a.start, PlaceRef::Place("1".into()));
        assert_eq!(a.start_pose, Pose::new(880.0, 310.0, -90.0));
        assert_eq!(a.goal_pose, Pose::new(2000.0, 905.0, 180.0));
        assert!(a.goal_place(&f.map).is_none());
    }

    #[test]
    fn design_example_loads() {
        // The fleet of DESIGN.md §12, verbatim (its [language.openai] is present but unused).
        let f = Fleet::from_toml_str(
            r#"
fleet = "demo"
map = "maps/parking_lot.toml"
[world]
max_steps = 400
trigger_radius = 700
cooldown_steps = 3
step_hz = 5                  # live steps per second (kinematic bodies, real-time mode)
[vehicle]
footprint = [450, 200]       # length, width
max_step = 150               # longest move in one step
safety_margin = 30
separation = 60              # extra gap between footprints
[language]
backend = "offline"          # offline | openai: the default for every step
# program = "openai"         # per-step overrides: utterance, goal, instruction, program
[language.openai]            # needed when any step uses openai
base_url = "http://127.0.0.1:11434/v1"
model = "qwen2.5vl:7b"
api_key_env = "OPENAI_API_KEY"   # the variable's name, never the key
timeout_s = 30
max_retries = 2
temperature = 0.0
max_tokens = 512
images = true                # false for text-only models: paths go as text only
[[agent]]
id = "car_1"
start = "1"                  # a place name or [x, y, theta]
goal = "8"
"#,
            "demo.toml",
            &configs(),
        )
        .unwrap();
        assert_eq!(f.name, "demo");
        assert_eq!(
            f.agents[0].goal_place(&f.map).map(|p| p.kind),
            Some(crate::map::PlaceKind::Exit)
        );
        assert_eq!(
            f.language.openai.as_ref().map(|o| o.model.as_str()),
            Some("qwen2.5vl:7b")
        );
    }

    #[test]
    fn world_values_and_overrides() {
        let f = load(
            "fleet = \"x-1\"\nmap = \"maps/parking_lot.toml\"\n[world]\nmax_steps = 9\ntrigger_radius = 500.5\n\
             cooldown_steps = 0\nstep_hz = 10\nmax_hold_steps = 4\nmax_pose_age_ms = 400\nmax_latency_ms = 250\nseed = 77\n\
             [vehicle]\nfootprint = [400, 180]\nmax_step = 100\nsafety_margin = 0\nseparation = 10\n\
             [language]\nbackend = \"openai\"\ngoal = \"offline\"\n\
             [language.openai]\nbase_url = \"http://127.0.0.1:11434/v1\"\nmodel = \"qwen2.5vl:7b\"\nimages = false\n",
        )
        .unwrap();
        assert_eq!(
            f.world,
            WorldParams {
                max_steps: 9,
                trigger_radius: 500.5,
                cooldown_steps: 0,
                step_hz: 10.0,
                max_hold_steps: 4,
                max_pose_age_ms: 400,
                max_latency_ms: 250,
                seed: 77
            }
        );
        assert_eq!(
            f.vehicle.footprint,
            Footprint {
                length: 400.0,
                width: 180.0
            }
        );
        let l = &f.language;
        assert_eq!(l.backend_for(LanguageStep::Utterance), Backend::Openai);
        assert_eq!(l.backend_for(LanguageStep::Goal), Backend::Offline);
        assert_eq!(l.program, Backend::Openai);
        let o = l.openai.as_ref().unwrap();
        assert_eq!(o.api_key_env, "OPENAI_API_KEY");
        assert_eq!(
            (o.timeout_s, o.max_retries, o.temperature, o.max_tokens),
            (30.0, 2, 0.0, 512)
        );
        assert!(!o.images);
        assert!(f.agents.is_empty());
    }

    #[test]
    fn unknown_keys() {
        let (e, m) = err(&format!("{HEAD}colour = 1\n"));
        assert!(matches!(e, FleetError::Syntax { .. }));
        // `colour` after [vehicle] is a vehicle key.
        assert_msg(&m, "f.toml:10: key vehicle.colour: unknown field `colour`");
        let (_, m) = err(&format!("speed = 3\n{HEAD}"));
        assert_msg(&m, "f.toml:1: key speed: unknown field `speed`");
        let (_, m) = err(&format!(
            "{HEAD}[[agent]]\nid = \"car_1\"\nstart = \"1\"\ngoal = \"2\"\nspeed = 3\n"
        ));
        assert_msg(
            &m,
            "f.toml:14: agent \"car_1\": key speed: unknown field `speed`",
        );
        let (_, m) = err(&format!(
            "{HEAD}[language.openai]\nbase_url = \"http://x/v1\"\nmodel = \"m\"\nkey = \"k\"\n"
        ));
        assert_msg(
            &m,
            "f.toml:13: key language.openai.key: unknown field `key`",
        );
    }

    #[test]
    fn missing_keys() {
        let (_, m) = err(&HEAD.replace("max_steps = 400", "seed = 1"));
        assert_msg(
            &m,
            "f.toml:3: key world.max_steps: missing field `max_steps`",
        );
        let (_, m) = err(&format!("{HEAD}[[agent]]\nid = \"car_1\"\nstart = \"1\"\n"));
        assert_msg(
            &m,
            "f.toml:10: agent \"car_1\": key goal: missing field `goal`",
        );
    }

    #[test]
    fn bad_types() {
        let (_, m) = err(&HEAD.replace("max_steps = 400", "max_steps = -4"));
        assert_msg(
            &m,
            "f.toml:4: key world.max_steps: invalid value: integer `-4`",
        );
        let (_, m) = err(&format!("{HEAD}[language]\nbackend = \"gpt\"\n"));
        assert_msg(&m, "f.toml:11: key language.backend: unknown variant `gpt`");
        let (_, m) = err(&format!("{HEAD}{}", agent("car_1", "[1, 2]", "\"1\"")));
        assert_msg(&m, "f.toml:12: agent \"car_1\": key start: invalid length 2, expected a place name or a pose");
        let (_, m) = err(&format!("{HEAD}{}", agent("car_1", "3", "\"1\"")));
        assert_msg(
            &m,
            "f.toml:12: agent \"car_1\": key start: invalid type: integer `3`",
        );
    }

    #[test]
    fn bad_numbers() {
        let cases = [
            ("max_steps = 400", "max_steps = 0", "f.toml:4: key world.max_steps: expected at least 1 step, got 0"),
            ("max_steps = 400", "max_steps = 4\ntrigger_radius = -1", "f.toml:5: key world.trigger_radius: expected a positive finite radius, got -1"),
            ("max_steps = 400", "max_steps = 4\nstep_hz = 0", "f.toml:5: key world.step_hz: expected a rate"),
            ("max_steps = 400", "max_steps = 4\nmax_hold_steps = 0", "f.toml:5: key world.max_hold_steps: expected at least 1"),
            ("footprint = [450, 200]", "footprint = [450, 200, 3]", "f.toml:6: key vehicle.footprint: expected [length, width], got 3 numbers"),
            ("footprint = [450, 200]", "footprint = [450, -200]", "f.toml:6: key vehicle.footprint: expected a positive finite length and width, got -200"),
            ("max_step = 150", "max_step = 0", "f.toml:7: key vehicle.max_step: expected a positive finite distance, got 0"),
            ("safety_margin = 30", "safety_margin = -1", "f.toml:8: key vehicle.safety_margin: expected a non-negative"),
            ("separation = 60", "separation = nan", "f.toml:9: key vehicle.separation: expected a non-negative finite distance, got NaN"),
        ];
        for (from, to, want) in cases {
            let (e, m) = err(&HEAD.replace(from, to));
            assert!(
                matches!(
                    e,
                    FleetError::BadNumber { .. } | FleetError::WrongLength { .. }
                ),
                "{m}"
            );
            assert_msg(&m, want);
        }
    }

    #[test]
    fn openai_required_when_used() {
        let (e, m) = err(&format!(
            "{HEAD}[language]\nbackend = \"offline\"\nprogram = \"openai\"\ngoal = \"openai\"\n"
        ));
        assert!(matches!(e, FleetError::OpenAiMissing { .. }));
        assert_msg(&m, "f.toml:10: key language.openai: [language.openai] is required: goal, program use the openai backend");
        // Present while unused is fine.
        let f = load(&format!(
            "{HEAD}[language.openai]\nbase_url = \"https://api.example.com/v1\"\nmodel = \"m\"\n"
        ))
        .unwrap();
        assert!(!f.language.uses_openai());
        assert!(f.language.openai.is_some());
    }

    #[test]
    fn openai_values() {
        let base = format!("{HEAD}[language]\nbackend = \"openai\"\n[language.openai]\n");
        let cases = [
            ("base_url = \"127.0.0.1:11434\"\nmodel = \"m\"\n", "f.toml:13: key language.openai.base_url: expected an http:// or https:// URL"),
            ("base_url = \"http://h/v1\"\nmodel = \" \"\n", "f.toml:14: key language.openai.model: expected a model name"),
            ("base_url = \"http://h/v1\"\nmodel = \"m\"\napi_key_env = \"sk-abcdef\"\n", "f.toml:15: key language.openai.api_key_env: expected an environment variable name such as OPENAI_API_KEY (it names"),
            ("base_url = \"http://h/v1\"\nmodel = \"m\"\ntimeout_s = 0\n", "f.toml:15: key language.openai.timeout_s: expected a timeout"),
            ("base_url = \"http://h/v1\"\nmodel = \"m\"\ntemperature = 3\n", "f.toml:15: key language.openai.temperature: expected a temperature in [0, 2], got 3"),
            ("base_url = \"http://h/v1\"\nmodel = \"m\"\nmax_retries = 11\n", "f.toml:15: key language.openai.max_retries: expected at most 10"),
            ("base_url = \"http://h/v1\"\nmodel = \"m\"\nmax_tokens = 0\n", "f.toml:15: key language.openai.max_tokens: expected at least 1 token"),
        ];
        for (body, want) in cases {
            let (_, m) = err(&format!("{base}{body}"));
            assert_msg(&m, want);
            assert!(!m.contains("sk-abcdef"), "a secret was echoed: {m}");
        }
    }

    #[test]
    fn fleet_name_and_map_path() {
        let (e, m) = err(&HEAD.replace("fleet = \"lot\"", "fleet = \"my lot\""));
        assert!(matches!(e, FleetError::BadValue { .. }));
        assert_msg(&m, "f.toml:1: key fleet: bad fleet name \"my lot\"");
        let (e, m) = err(&HEAD.replace("maps/parking_lot.toml", "maps/none.toml"));
        assert!(
            matches!(&e, FleetError::Map { source, .. } if matches!(**source, MapError::Read { .. }))
        );
        assert_msg(&m, "f.toml:2: key map: cannot load the map: ");
        assert!(m.contains("maps/none.toml: cannot read map"), "{m}");
        let (_, m) = err(&HEAD.replace("maps/parking_lot.toml", ""));
        assert_msg(&m, "f.toml:2: key map: empty map path");
    }

    #[test]
    fn map_errors_are_nested() {
        let dir = std::env::temp_dir().join(format!("cape-fleet-test-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("maps")).unwrap();
        std::fs::write(
            dir.join("maps/bad.toml"),
            "name = \"b\"\nwidth = 100\nheight = 100\nunits_per_meter = 1\n[[obstacle]]\nname = \"island_2\"\nkind = \"island\"\npolygon = [[10, 10], [20, 20], [20, 10], [10, 20]]\n",
        )
        .unwrap();
        let e =
            Fleet::from_toml_str(&HEAD.replace("parking_lot", "bad"), "f.toml", &dir).unwrap_err();
        let m = e.to_string();
        assert_msg(&m, "f.toml:2: key map: cannot load the map: ");
        assert!(
            m.contains("maps/bad.toml:8: obstacle \"island_2\": key polygon: self-intersecting"),
            "{m}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn agent_ids() {
        for bad in [
            "",
            "car 1",
            "car/1",
            "a_very_long_identifier_of_33_chars",
            "café",
        ] {
            let (e, m) = err(&format!("{HEAD}{}", agent(bad, "\"1\"", "\"2\"")));
            assert!(
                matches!(
                    e,
                    FleetError::Agent {
                        problem: AgentProblem::BadId { .. },
                        ..
                    }
                ),
                "{m}"
            );
            assert_msg(&m, &format!("f.toml:11: agent {bad:?}: key id: bad id"));
        }
        assert!(is_valid_id("car_1") && is_valid_id("A-9") && is_valid_id(&"x".repeat(32)));
        let (e, m) = err(&format!(
            "{HEAD}{}{}",
            agent("car_1", "\"1\"", "\"2\""),
            agent("car_1", "\"3\"", "\"4\"")
        ));
        assert!(matches!(
            e,
            FleetError::Agent {
                problem: AgentProblem::DuplicateId { .. },
                ..
            }
        ));
        assert_msg(
            &m,
            "f.toml:15: agent \"car_1\": key id: duplicate id \"car_1\"",
        );
    }

    #[test]
    fn agent_places() {
        let (e, m) = err(&format!("{HEAD}{}", agent("car_1", "\"1\"", "\"Z\"")));
        assert!(matches!(
            e,
            FleetError::Agent {
                problem: AgentProblem::UnknownPlace { .. },
                ..
            }
        ));
        assert_msg(
            &m,
            "f.toml:13: agent \"car_1\": key goal: unknown place \"Z\" (the map has 1, 2, 3",
        );
        let (_, m) = err(&format!(
            "{HEAD}{}",
            agent("car_1", "[5000, 905, 0]", "\"1\"")
        ));
        assert_msg(
            &m,
            "f.toml:12: agent \"car_1\": key start: (5000, 905) is outside the map",
        );
        let (_, m) = err(&format!(
            "{HEAD}{}",
            agent("car_1", "\"1\"", "[1200, 310, 0]")
        ));
        assert_msg(
            &m,
            "f.toml:13: agent \"car_1\": key goal: (1200, 310) is inside obstacle \"parked_car_1\"",
        );
        let (_, m) = err(&format!(
            "{HEAD}{}",
            agent("car_1", "[1200, nan, 0]", "\"1\"")
        ));
        assert_msg(
            &m,
            "f.toml:12: agent \"car_1\": key start: pose is not finite",
        );
        let (_, m) = err(&format!(
            "{HEAD}{}",
            agent("car_1", "\"1\"", "[880, 310, 90]")
        ));
        assert_msg(
            &m,
            "f.toml:13: agent \"car_1\": key goal: the goal is the start position",
        );
    }

    #[test]
    fn shared_start() {
        let (e, m) = err(&format!(
            "{HEAD}{}{}",
            agent("car_1", "\"1\"", "\"2\""),
            agent("car_2", "[880, 310, 0]", "\"3\"")
        ));
        assert!(matches!(
            e,
            FleetError::Agent {
                problem: AgentProblem::SharedStart { .. },
                ..
            }
        ));
        assert_msg(
            &m,
            "f.toml:16: agent \"car_2\": key start: starts where agent \"car_1\" starts",
        );
    }

    #[test]
    fn read_error() {
        let e = Fleet::load("/nonexistent/fleet.toml").unwrap_err();
        assert!(e
            .to_string()
            .starts_with("/nonexistent/fleet.toml: cannot read fleet"));
        assert!(e.location().is_none());
    }

    #[test]
    fn place_ref_display_and_json() {
        let p: PlaceRef = serde_json::from_str("\"A\"").unwrap();
        assert_eq!(p.to_string(), "place \"A\"");
        let q: PlaceRef = serde_json::from_str("[1, 2, 270]").unwrap();
        assert_eq!(q, PlaceRef::Pose(Pose::new(1.0, 2.0, -90.0)));
        assert_eq!(serde_json::to_string(&q).unwrap(), "[1.0,2.0,-90.0]");
        assert!(serde_json::from_str::<PlaceRef>("[1, 2, 3, 4]").is_err());
        assert!(serde_json::from_str::<PlaceRef>("{}").is_err());
    }

    proptest! {
        #[test]
        fn garbage_never_panics(text in "\\PC{0,300}") {
            let _ = load(&text);
        }

        #[test]
        fn toml_like_garbage_never_panics(lines in proptest::collection::vec(prop_oneof![
            Just("fleet = \"lot\"".to_string()),
            Just("map = \"maps/parking_lot.toml\"".to_string()),
            Just("map = \"nope.toml\"".to_string()),
            Just("[world]".to_string()),
            Just("max_steps = 10".to_string()),
            Just("[vehicle]".to_string()),
            Just("footprint = [450, 200]".to_string()),
            Just("max_step = 150".to_string()),
            Just("safety_margin = 30".to_string()),
            Just("separation = 60".to_string()),
            Just("[language]".to_string()),
            Just("[language.openai]".to_string()),
            Just("backend = \"openai\"".to_string()),
            Just("[[agent]]".to_string()),
            "id = \"car_[0-9]\"",
            "(start|goal) = \"[0-9A-CZ]\"",
            "(start|goal) = \\[(-?[0-9]{1,4}, ){0,3}(nan)?\\]",
            "[a-z_]{1,10} = [0-9\"\\[\\]a-z.-]{0,10}",
        ], 0..30)) {
            let text = lines.join("\n");
            if let Err(e) = load(&text) {
                let m = e.to_string();
                prop_assert!(m.starts_with("f.toml:"), "{}", m);
            }
        }
    }
}
