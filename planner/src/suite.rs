//! Evaluation suites (design §10, §12): a fleet to take the map, world, vehicle and language
//! from, and the episodes to run on it, listed explicitly (`[[episode]]`) or drawn from a
//! seed by a named generator.
//!
//! ```toml
//! name = "two_car"
//! fleet = "../parking_lot_2car.toml"   # relative to the suite file
//! generator = "two_car_challenge"      # optional: a seeded generator ...
//! episodes = 30                        # ... how many it draws
//! seed = 1
//! vehicles = 2                         # per episode; a list cycles: [12, 24]
//! [[episode]]                          # ... and/or explicit episodes
//! name = "head_on"                     # optional
//! agents = [{id = "car_1", start = "1", goal = "C"}, {id = "car_2", start = "A", goal = "3"}]
//! ```
//!
//! Generators (deterministic for a seed, on any map with places):
//! - `two_car_challenge`: two vehicles that start close together on the open floor (an aisle,
//!   not a bay) and head for places, drawn until the two planner-only paths (each vehicle's
//!   shortest candidate, alone on the map, driven step for step at once) come within the
//!   separation of each other: every episode needs the vehicles to coordinate.
//! - `random`: `vehicles` vehicles with random distinct start places (or open-floor poses
//!   when the map has too few places) and random distinct goal places.
//!
//! Every drawn vehicle can reach its goal alone (the planner finds a path), so an episode
//! is never impossible by construction; explicit episodes are checked by the caller.

use crate::collision::{footprint_gap, step_clear, World};
use crate::fleet::{check_group, AgentSpec, Fleet, FleetError, PlaceRef};
use crate::geom::{Path as Waypoints, Pose};
use crate::map::{item_label, ItemRule, Location, Map, PlaceKind, Source};
use crate::rng::Rng;
use crate::rrt::{plan_candidates, PlanParams};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// A suite, loaded and expanded into its episodes.
#[derive(Debug, Clone)]
pub struct Suite {
    /// The suite's name.
    pub name: String,
    /// The suite file.
    pub file: PathBuf,
    /// The fleet file the episodes start from.
    pub fleet_file: PathBuf,
    /// That fleet (its agents are not used: each episode brings its own).
    pub fleet: Fleet,
    /// The episodes: explicit ones first, in file order, then the generated ones.
    pub episodes: Vec<Episode>,
    /// The fleet file's keys with `map` made absolute, the base of each episode's fleet.
    fleet_table: toml::Table,
}

/// One episode of a suite.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// A name unique in the suite (`head_on`, `gen-007`, …), also the run folder's name.
    pub name: String,
    /// The vehicles, resolved against the map.
    pub agents: Vec<AgentSpec>,
    /// Where it comes from in the suite file (its `[[episode]]`, or the `generator` key).
    pub at: Location,
}

/// The named generators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Generator {
    /// Two vehicles close together whose planner-only paths conflict.
    TwoCarChallenge,
    /// Random distinct starts and goals.
    Random,
}

impl Generator {
    /// Every generator.
    pub const ALL: [Generator; 2] = [Generator::TwoCarChallenge, Generator::Random];

    /// Its name in suite files.
    pub fn name(self) -> &'static str {
        match self {
            Generator::TwoCarChallenge => "two_car_challenge",
            Generator::Random => "random",
        }
    }

    fn parse(name: &str) -> Option<Generator> {
        Generator::ALL.into_iter().find(|g| g.name() == name)
    }
}

/// What the command line may change in a suite.
#[derive(Debug, Clone, Copy, Default)]
pub struct SuiteOptions {
    /// Draw the generated episodes from this seed instead of the suite's (fresh episodes
    /// that nobody tuned on).
    pub seed: Option<u64>,
}

/// Why a suite was refused. Every variant but [`SuiteError::Read`] names the suite file and
/// line.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SuiteError {
    /// The file could not be read.
    #[error("{file}: cannot read suite: {source}")]
    Read {
        /// The file.
        file: String,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// Not TOML, or not the suite schema (unknown or missing key, wrong type).
    #[error("{at}: {message}")]
    Syntax {
        /// Where.
        at: Location,
        /// What the parser said.
        message: String,
    },
    /// The fleet named by `fleet` failed to load (its own error names its file and line).
    #[error("{at}: cannot load the fleet: {source}")]
    Fleet {
        /// The `fleet` key.
        at: Location,
        /// Why.
        #[source]
        source: Box<FleetError>,
    },
    /// A value is not acceptable: an unknown generator, no episodes, a bad count.
    #[error("{at}: {reason}")]
    BadValue {
        /// Where.
        at: Location,
        /// Why.
        reason: String,
    },
    /// An explicit episode is impossible (an unknown place, a shared start, …).
    #[error("{at}: {reason}")]
    Episode {
        /// The episode (and agent, key).
        at: Location,
        /// Why.
        reason: String,
    },
    /// The generator could not draw an episode that meets its rules on this map.
    #[error("{at}: generator {generator}: {reason}")]
    Generator {
        /// The `generator` key.
        at: Location,
        /// The generator's name.
        generator: &'static str,
        /// Why.
        reason: String,
    },
}

impl SuiteError {
    /// Where the error is, for every variant but [`SuiteError::Read`].
    pub fn location(&self) -> Option<&Location> {
        match self {
            SuiteError::Read { .. } => None,
            SuiteError::Syntax { at, .. }
            | SuiteError::Fleet { at, .. }
            | SuiteError::BadValue { at, .. }
            | SuiteError::Episode { at, .. }
            | SuiteError::Generator { at, .. } => Some(at),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSuite {
    name: Spanned<String>,
    fleet: Spanned<String>,
    #[serde(default)]
    generator: Option<Spanned<String>>,
    #[serde(default)]
    episodes: Option<Spanned<u32>>,
    #[serde(default)]
    seed: Option<Spanned<u64>>,
    #[serde(default)]
    vehicles: Option<Spanned<Counts>>,
    #[serde(default)]
    episode: Vec<Spanned<RawEpisode>>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Counts {
    One(u32),
    Cycle(Vec<u32>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEpisode {
    #[serde(default)]
    name: Option<Spanned<String>>,
    agents: Vec<Spanned<RawAgent>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAgent {
    id: Spanned<String>,
    start: Spanned<PlaceRef>,
    goal: Spanned<PlaceRef>,
}

const SUITE_ITEMS: &[ItemRule] = &[ItemRule {
    list: "episode",
    label: "episode",
    name_key: "name",
    is_array: true,
}];

/// The most episodes a generator may be asked for, and vehicles per episode.
const MAX_EPISODES: u32 = 10_000;
const MAX_VEHICLES: u32 = 64;

impl Suite {
    /// Reads the suite file at `path`, loads its fleet and expands every episode. Nothing is
    /// run: a suite that loads has only possible episodes (as far as the map and the planner
    /// can tell; the simulator's footprint checks come on top).
    pub fn load(path: impl AsRef<Path>, opts: SuiteOptions) -> Result<Suite, SuiteError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SuiteError::Read {
            file: file.clone(),
            source,
        })?;
        let src = Source::new(&file, &text);
        let raw: RawSuite = toml::from_str(&text).map_err(|e| {
            let (at, message) = src.toml_error(&e, SUITE_ITEMS);
            SuiteError::Syntax { at, message }
        })?;
        let top = |span: std::ops::Range<usize>, key: &str| src.at(span.start, None, Some(key));

        let name = raw.name.get_ref().clone();
        if !crate::fleet::is_valid_id(&name) {
            return Err(SuiteError::BadValue {
                at: top(raw.name.span(), "name"),
                reason: format!(
                    "bad suite name {name:?}: 1-32 characters of A-Z a-z 0-9 _ - (it names folders)"
                ),
            });
        }
        let base = path.parent().unwrap_or(Path::new(""));
        let fleet_file = base.join(raw.fleet.get_ref());
        let fleet_at = top(raw.fleet.span(), "fleet");
        let fleet_err = |source: FleetError| SuiteError::Fleet {
            at: fleet_at.clone(),
            source: Box::new(source),
        };
        // Read once: loaded here, and the base of every episode's fleet file.
        let fleet_text = std::fs::read_to_string(&fleet_file).map_err(|source| {
            fleet_err(FleetError::Read {
                file: fleet_file.display().to_string(),
                source,
            })
        })?;
        let fleet = Fleet::from_toml_str(
            &fleet_text,
            &fleet_file.display().to_string(),
            fleet_file.parent().unwrap_or(Path::new("")),
        )
        .map_err(fleet_err)?;
        let fleet_table = episode_base_table(&fleet_text, &fleet);

        let mut episodes = Vec::new();
        for (n, e) in raw.episode.iter().enumerate() {
            episodes.push(explicit_episode(&src, &fleet.map, n, e)?);
        }

        match &raw.generator {
            None => {
                for (key, span) in [
                    ("episodes", raw.episodes.as_ref().map(|s| s.span())),
                    ("seed", raw.seed.as_ref().map(|s| s.span())),
                    ("vehicles", raw.vehicles.as_ref().map(|s| s.span())),
                ] {
                    if let Some(span) = span {
                        return Err(SuiteError::BadValue {
                            at: top(span, key),
                            reason: format!(
                                "`{key}` is a generator setting, and there is no `generator`"
                            ),
                        });
                    }
                }
            }
            Some(g) => {
                let at = top(g.span(), "generator");
                let generator =
                    Generator::parse(g.get_ref()).ok_or_else(|| SuiteError::BadValue {
                        at: at.clone(),
                        reason: format!(
                            "unknown generator {:?} (known: {})",
                            g.get_ref(),
                            Generator::ALL.map(Generator::name).join(", ")
                        ),
                    })?;
                let count = match &raw.episodes {
                    Some(c) if (1..=MAX_EPISODES).contains(c.get_ref()) => *c.get_ref(),
                    Some(c) => {
                        return Err(SuiteError::BadValue {
                            at: top(c.span(), "episodes"),
                            reason: format!(
                                "expected 1 to {MAX_EPISODES} episodes, got {}",
                                c.get_ref()
                            ),
                        })
                    }
                    None => {
                        return Err(SuiteError::BadValue {
                            at,
                            reason: "a generator needs `episodes`, how many to draw".into(),
                        })
                    }
                };
                let vehicles = vehicle_counts(&src, generator, raw.vehicles.as_ref())?;
                let seed = opts
                    .seed
                    .unwrap_or_else(|| raw.seed.as_ref().map_or(0, |s| *s.get_ref()));
                let draw = Draw::new(&fleet);
                for i in 0..count as usize {
                    let n = vehicles[i % vehicles.len()] as usize;
                    // Each episode from its own stream: episode i is the same whatever the
                    // count, so a shorter run is a prefix of a longer one.
                    let mut rng =
                        Rng::new(seed ^ (0x9E37_79B9_7F4A_7C15_u64.wrapping_mul(i as u64 + 1)));
                    let agents = draw.episode(generator, n, &mut rng).map_err(|reason| {
                        SuiteError::Generator {
                            at: at.clone(),
                            generator: generator.name(),
                            reason: format!("episode {}: {reason}", i + 1),
                        }
                    })?;
                    episodes.push(Episode {
                        name: format!("gen-{:03}", i + 1),
                        agents,
                        at: at.clone(),
                    });
                }
            }
        }
        if episodes.is_empty() {
            return Err(SuiteError::BadValue {
                at: src.at(0, None, None),
                reason: "the suite has no episodes: give `[[episode]]` tables or a `generator`"
                    .into(),
            });
        }
        Ok(Suite {
            name,
            file: path.to_path_buf(),
            fleet_file,
            fleet,
            episodes,
            fleet_table,
        })
    }

    /// The fleet file of one episode: the suite's fleet file with its agents replaced by the
    /// episode's and `map` made absolute, so it loads from anywhere.
    pub fn episode_fleet_toml(&self, episode: &Episode) -> Result<String, SuiteError> {
        let mut table = self.fleet_table.clone();
        let agents = episode
            .agents
            .iter()
            .map(|a| {
                let mut t = toml::Table::new();
                t.insert("id".into(), toml::Value::String(a.id.clone()));
                t.insert("start".into(), place_value(&a.start));
                t.insert("goal".into(), place_value(&a.goal));
                toml::Value::Table(t)
            })
            .collect();
        table.insert("agent".into(), toml::Value::Array(agents));
        let body = toml::to_string(&table).map_err(|e| SuiteError::BadValue {
            at: episode.at.clone(),
            reason: format!("cannot write the episode's fleet: {e}"),
        })?;
        Ok(format!(
            "# Episode {} of suite {} ({}), on the fleet {}.\n{body}",
            episode.name,
            self.name,
            self.file.display(),
            self.fleet_file.display()
        ))
    }
}

/// The fleet file's table with `map` made absolute, so an episode's fleet loads from
/// anywhere. (The text parsed as a fleet already, so it is TOML.)
fn episode_base_table(text: &str, fleet: &Fleet) -> toml::Table {
    let mut table: toml::Table = toml::from_str(text).unwrap_or_default();
    let map = std::fs::canonicalize(&fleet.map_path).unwrap_or_else(|_| fleet.map_path.clone());
    table.insert("map".into(), toml::Value::String(map.display().to_string()));
    table
}

fn place_value(p: &PlaceRef) -> toml::Value {
    match p {
        PlaceRef::Place(name) => toml::Value::String(name.clone()),
        PlaceRef::Pose(p) => toml::Value::Array(
            [p.x, p.y, p.theta]
                .into_iter()
                .map(toml::Value::Float)
                .collect(),
        ),
    }
}

fn explicit_episode(
    src: &Source<'_>,
    map: &Map,
    n: usize,
    e: &Spanned<RawEpisode>,
) -> Result<Episode, SuiteError> {
    let raw = e.get_ref();
    let name = match &raw.name {
        Some(s) => s.get_ref().clone(),
        None => format!("ep-{:03}", n + 1),
    };
    let label = item_label("episode", &name);
    if !crate::fleet::is_valid_id(&name) {
        return Err(SuiteError::BadValue {
            at: src.at(e.span().start, Some(label), Some("name")),
            reason: format!("bad episode name {name:?}: 1-32 characters of A-Z a-z 0-9 _ -"),
        });
    }
    let at = src.at(e.span().start, Some(label.clone()), None);
    if raw.agents.is_empty() {
        return Err(SuiteError::Episode {
            at,
            reason: "no agents".into(),
        });
    }
    let mut agents = Vec::with_capacity(raw.agents.len());
    for a in &raw.agents {
        let ar = a.get_ref();
        let span = |key: &str| match key {
            "id" => ar.id.span(),
            "start" => ar.start.span(),
            _ => ar.goal.span(),
        };
        let spec = AgentSpec::resolve(
            ar.id.get_ref(),
            ar.start.get_ref().clone(),
            ar.goal.get_ref().clone(),
            map,
        )
        .map_err(|(key, problem)| SuiteError::Episode {
            at: src.at(
                span(key).start,
                Some(format!("{label}, agent {:?}", ar.id.get_ref())),
                Some(key),
            ),
            reason: problem.to_string(),
        })?;
        agents.push(spec);
    }
    check_group(&agents).map_err(|(j, key, problem)| SuiteError::Episode {
        at: src.at(
            raw.agents[j].span().start,
            Some(format!("{label}, agent {:?}", agents[j].id)),
            Some(key),
        ),
        reason: problem.to_string(),
    })?;
    Ok(Episode { name, agents, at })
}

fn vehicle_counts(
    src: &Source<'_>,
    generator: Generator,
    raw: Option<&Spanned<Counts>>,
) -> Result<Vec<u32>, SuiteError> {
    let Some(raw) = raw else {
        return match generator {
            Generator::TwoCarChallenge => Ok(vec![2]),
            Generator::Random => Err(SuiteError::BadValue {
                at: src.at(0, None, Some("vehicles")),
                reason: "generator random needs `vehicles`, how many per episode".into(),
            }),
        };
    };
    let at = src.at(raw.span().start, None, Some("vehicles"));
    let counts = match raw.get_ref() {
        Counts::One(n) => vec![*n],
        Counts::Cycle(v) => v.clone(),
    };
    if counts.is_empty() || counts.iter().any(|n| !(1..=MAX_VEHICLES).contains(n)) {
        return Err(SuiteError::BadValue {
            at,
            reason: format!("expected 1 to {MAX_VEHICLES} vehicles per episode, got {counts:?}"),
        });
    }
    if generator == Generator::TwoCarChallenge && counts != [2] {
        return Err(SuiteError::BadValue {
            at,
            reason: "generator two_car_challenge draws exactly 2 vehicles".into(),
        });
    }
    Ok(counts)
}

/// How many draws a generator makes for one episode before it gives up on the map.
const MAX_DRAWS: usize = 400;

/// Two challenge starts are this far apart at most (centre to centre, map units), in
/// vehicle lengths.
const CLOSE_STARTS_LENGTHS: f64 = 3.0;

/// What the generators draw from: the map prepared for the fleet's vehicle.
struct Draw<'f> {
    fleet: &'f Fleet,
    world: World,
}

impl<'f> Draw<'f> {
    fn new(fleet: &'f Fleet) -> Draw<'f> {
        Draw {
            fleet,
            world: World::new(&fleet.map, fleet.vehicle),
        }
    }

    fn episode(&self, g: Generator, n: usize, rng: &mut Rng) -> Result<Vec<AgentSpec>, String> {
        match g {
            Generator::TwoCarChallenge => self.two_car_challenge(rng),
            Generator::Random => self.random(n, rng),
        }
    }

    /// A pose on the open floor: the footprint clear of everything by the safety margin
    /// facing both along and across (so the vehicle stands in an aisle, free to turn, not in
    /// a bay), heading along one of the map's axes.
    fn open_floor_pose(&self, rng: &mut Rng) -> Option<Pose> {
        let map = &self.fleet.map;
        let margin = self.fleet.vehicle.safety_margin;
        for _ in 0..MAX_DRAWS {
            let x = rng.range(0.0, map.width);
            let y = rng.range(0.0, map.height);
            let theta = [0.0, 90.0, 180.0, -90.0][rng.index(4)];
            let p = Pose::new(x, y, theta);
            let across = Pose::new(x, y, theta + 90.0);
            if self.world.pose_clearance(&p).distance >= margin
                && self.world.pose_clearance(&across).distance >= margin
            {
                return Some(p);
            }
        }
        None
    }

    /// The shortest candidate from `start` to `goal` alone on the map, planned as the
    /// simulator plans each vehicle's optimal steps (the default parameters, the fleet's
    /// seed), so a test can plan it again.
    fn alone(&self, start: Pose, goal: Pose) -> Option<Waypoints> {
        let params = PlanParams {
            seed: self.fleet.world.seed,
            ..PlanParams::default()
        };
        let c = plan_candidates(&self.world, start, goal, &[], &params).ok()?;
        c.into_iter()
            .min_by(|a, b| a.path.len().cmp(&b.path.len()))
            .map(|c| c.path)
    }

    fn exits(&self, goal: &PlaceRef) -> bool {
        goal.place(&self.fleet.map)
            .is_some_and(|p| p.kind == PlaceKind::Exit)
    }

    fn two_car_challenge(&self, rng: &mut Rng) -> Result<Vec<AgentSpec>, String> {
        let v = &self.fleet.vehicle;
        let fp = v.footprint;
        // Any place is a goal: parking, charging, or an exit (which both may take).
        let goals: Vec<_> = self.fleet.map.places.iter().collect();
        if goals.len() < 2 {
            return Err("the map needs at least two places".into());
        }
        let reach = CLOSE_STARTS_LENGTHS * fp.length;
        for _ in 0..MAX_DRAWS {
            let Some(a0) = self.open_floor_pose(rng) else {
                return Err("no open floor found for a start".into());
            };
            // The second start near the first, on open floor too.
            let b0 = {
                let angle = rng.range(0.0, std::f64::consts::TAU);
                let d = rng.range(0.5 * reach, reach);
                let theta = [0.0, 90.0, 180.0, -90.0][rng.index(4)];
                Pose::new(a0.x + d * angle.cos(), a0.y + d * angle.sin(), theta)
            };
            let across = Pose::new(b0.x, b0.y, b0.theta + 90.0);
            if !(self.world.pose_clearance(&b0).distance >= v.safety_margin
                && self.world.pose_clearance(&across).distance >= v.safety_margin
                && footprint_gap(&fp, &a0, &fp, &b0) >= v.separation + v.safety_margin)
            {
                continue;
            }
            let ga = goals[rng.index(goals.len())];
            let gb = goals[rng.index(goals.len())];
            if ga.name == gb.name && ga.kind != PlaceKind::Exit {
                continue;
            }
            let agents = match self.specs(&[(a0, &ga.name), (b0, &gb.name)]) {
                Some(a) => a,
                None => continue,
            };
            let (Some(pa), Some(pb)) = (self.alone(a0, ga.pose), self.alone(b0, gb.pose)) else {
                continue;
            };
            if self.conflict(
                &pa,
                self.exits(&agents[0].goal),
                &pb,
                self.exits(&agents[1].goal),
            ) {
                return Ok(agents);
            }
        }
        Err(format!(
            "no two close starts with conflicting paths in {MAX_DRAWS} draws"
        ))
    }

    fn random(&self, n: usize, rng: &mut Rng) -> Result<Vec<AgentSpec>, String> {
        let v = &self.fleet.vehicle;
        let fp = v.footprint;
        let places = &self.fleet.map.places;
        let parking: Vec<_> = places
            .iter()
            .filter(|p| p.kind != PlaceKind::Exit)
            .collect();
        let exits: Vec<_> = places
            .iter()
            .filter(|p| p.kind == PlaceKind::Exit)
            .collect();
        // Parked goals are distinct and no start may stand on one: with too few places the
        // starts come from the open floor.
        let from_places = parking.len() + exits.len().min(1) >= 2 * n;
        for _ in 0..MAX_DRAWS {
            let mut order: Vec<usize> = (0..parking.len()).collect();
            shuffle(&mut order, rng);
            let mut starts: Vec<Pose> = Vec::with_capacity(n);
            let mut goals: Vec<&str> = Vec::with_capacity(n);
            let mut next = order.into_iter();
            let mut ok = true;
            for _ in 0..n {
                let start = if from_places {
                    match next.next() {
                        Some(i) => parking[i].pose,
                        None => {
                            ok = false;
                            break;
                        }
                    }
                } else {
                    match self.open_floor_pose(rng) {
                        Some(p) => p,
                        None => return Err("no open floor found for a start".into()),
                    }
                };
                starts.push(start);
            }
            if !ok {
                continue;
            }
            for _ in 0..n {
                // An exit now and then (several vehicles may leave by one exit).
                let goal = if !exits.is_empty() && rng.index(4) == 0 {
                    Some(exits[rng.index(exits.len())])
                } else {
                    next.next().map(|i| parking[i])
                };
                match goal {
                    Some(g) => goals.push(&g.name),
                    None => {
                        ok = false;
                        break;
                    }
                }
            }
            if !ok {
                continue;
            }
            let clear = starts.iter().enumerate().all(|(i, a)| {
                starts[..i]
                    .iter()
                    .all(|b| footprint_gap(&fp, a, &fp, b) >= v.separation)
            });
            if !clear {
                continue;
            }
            let pairs: Vec<(Pose, &str)> = starts.into_iter().zip(goals).collect();
            let Some(agents) = self.specs(&pairs) else {
                continue;
            };
            if agents
                .iter()
                .all(|a| self.alone(a.start_pose, a.goal_pose).is_some())
            {
                return Ok(agents);
            }
        }
        Err(format!(
            "no {n} vehicles with distinct reachable goals in {MAX_DRAWS} draws"
        ))
    }

    /// Agents `car_1`, `car_2`, … from (start, goal place) pairs: `None` when one is
    /// impossible (a start that is a place is written as the place's name), or a parked goal
    /// would stand on another vehicle's start.
    fn specs(&self, pairs: &[(Pose, &str)]) -> Option<Vec<AgentSpec>> {
        let map = &self.fleet.map;
        let fp = self.fleet.vehicle.footprint;
        let sep = self.fleet.vehicle.separation;
        let mut out = Vec::with_capacity(pairs.len());
        for (i, (start, goal)) in pairs.iter().enumerate() {
            let start_ref = match map
                .places
                .iter()
                .find(|p| p.pose.distance(start) < crate::fleet::SAME_POSITION)
            {
                Some(p) => PlaceRef::Place(p.name.clone()),
                None => PlaceRef::Pose(Pose::new(start.x.round(), start.y.round(), start.theta)),
            };
            let spec = AgentSpec::resolve(
                &format!("car_{}", i + 1),
                start_ref,
                PlaceRef::Place((*goal).to_string()),
                map,
            )
            .ok()?;
            out.push(spec);
        }
        for a in &out {
            if self.exits(&a.goal) {
                continue;
            }
            for b in &out {
                if a.id != b.id && footprint_gap(&fp, &a.goal_pose, &fp, &b.start_pose) < sep {
                    return None;
                }
            }
        }
        check_group(&out).ok()?;
        Some(out)
    }

    /// Do the two vehicles, each driving its path one waypoint per step from step 0, come
    /// within the separation? A vehicle that parks stays at its goal; one that exits leaves.
    fn conflict(&self, a: &[Pose], a_exits: bool, b: &[Pose], b_exits: bool) -> bool {
        let v = &self.fleet.vehicle;
        let fp = v.footprint;
        let steps = a.len().max(b.len()).saturating_sub(1);
        let at = |p: &[Pose], k: usize| p.get(k.min(p.len().saturating_sub(1))).copied();
        for k in 0..steps {
            let gone = |p: &[Pose], exits: bool| exits && k + 1 >= p.len();
            if gone(a, a_exits) || gone(b, b_exits) {
                continue;
            }
            let (Some(a0), Some(a1), Some(b0), Some(b1)) =
                (at(a, k), at(a, k + 1), at(b, k), at(b, k + 1))
            else {
                return false;
            };
            if !step_clear(&fp, &a0, &a1, &fp, &b0, &b1, v.separation) {
                return true;
            }
        }
        false
    }
}

/// Fisher–Yates with the planner's generator.
fn shuffle<T>(v: &mut [T], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.index(i + 1);
        v.swap(i, j);
    }
}
