//! The simulated world: the true poses, the step kinematics, swept collisions, goal arrival
//! and the end conditions of an episode (design §3, §9). Sans-IO and deterministic: it takes
//! one [`Action`] per vehicle and step and returns what happened; it never sleeps, never
//! reads a clock and never opens a socket, so every rule here is unit-tested without Zenoh.
//!
//! # Frame, units, time
//! Map frame (origin top-left, +x right, +y down), map units, headings in degrees. The
//! world counts *steps executed*: after `k` steps every vehicle is at its pose `k` (the
//! trace's line `k`, the [`VehicleState`](cape_protocol::VehicleState) with `step: k`), and
//! the lockstep tick `k` asks for the motion from pose `k` to pose `k + 1`.
//!
//! # Physics
//! - A move goes in one step from the current pose to the commanded waypoint by the one
//!   motion model of [`Pose::lerp`]. It is valid when it is finite and at most
//!   `max_step × 1.001` long ([`MAX_STEP_SLACK`]); anything else is rejected and the vehicle
//!   holds.
//! - Contact is a collision: two vehicles whose footprints touch at any moment of the step
//!   ([`footprints_touch`], a contact search on the planner's `footprint_gap` along the
//!   motion model, exact to [`CONTACT_TOLERANCE`]), or a vehicle whose footprint swept along
//!   its step touches an obstacle or leaves the map ([`World::step_clearance`] is 0). The
//!   margins (`safety_margin`, `separation`) are the planners' business, not the world's.
//! - A vehicle within [`ARRIVAL_DISTANCE`] and [`ARRIVAL_HEADING_DEG`] of its goal after a
//!   step has arrived: at a parking goal it stays as an obstacle; at an exit it leaves the
//!   world (no more collision checks).
//! - A vehicle whose agent is unresponsive (its liveliness token went away, or it missed too
//!   many deadlines in a row) holds and is an obstacle; it counts as done for the end of the
//!   episode, with outcome `crashed` unless it answers again.
//!
//! # End of an episode
//! After a step, in this order: a collision ends it ([`EndReason::Collision`]); every vehicle
//! done (arrived, exited, collided or unresponsive) ends it ([`EndReason::AllDone`]);
//! `max_steps` steps executed end it ([`EndReason::MaxSteps`]).

use cape_planner::collision::{footprint_gap, Nearest, World};
use cape_planner::geom::{angle_diff_deg, Footprint, Pose, VehicleParams};
use cape_planner::map::{Map, PlaceKind};
use cape_protocol::{AgentId, Command, Motion, VehicleStatus};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A vehicle within this distance of its goal position (map units) may have arrived.
pub const ARRIVAL_DISTANCE: f64 = 1.0;

/// ... and within this many degrees of its goal heading.
pub const ARRIVAL_HEADING_DEG: f64 = 1.0;

/// A commanded move may be this factor longer than `max_step` (rounding in agents' paths).
pub const MAX_STEP_SLACK: f64 = 1.001;

/// Two footprints closer than this (map units) at some moment of a step may be reported as
/// touching, and overlapping ones are always reported: the contact search's resolution.
pub const CONTACT_TOLERANCE: f64 = 0.05;

/// What the other party of a collision with the static world is called in
/// `metrics.json`: `obstacle:<name>`, or this for the map boundary.
pub const BOUNDARY_NAME: &str = "obstacle:boundary";

/// What reaching the goal means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalKind {
    /// A parking (or charging) place, or a pose: the vehicle stays there as an obstacle.
    Park,
    /// The exit: the vehicle leaves the world.
    Exit,
}

/// One vehicle to put in the world.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSetup {
    /// The vehicle (and its agent's) id.
    pub id: AgentId,
    /// Where it starts.
    pub start: Pose,
    /// Where it is going.
    pub goal: Pose,
    /// What arriving there means.
    pub goal_kind: GoalKind,
}

/// How a vehicle's episode ended (the `outcome` of `metrics.json`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Reached its parking goal.
    Arrived,
    /// Reached the exit and left.
    Exited,
    /// Touched another vehicle or an obstacle.
    Collided,
    /// Still driving when the episode ended (`max_steps`, or another vehicle's collision).
    Timeout,
    /// Its agent went away (liveliness lost, or silent past the deadline) and never came
    /// back.
    Crashed,
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// Every vehicle is done: arrived, exited, or its agent is gone.
    AllDone,
    /// `max_steps` steps were executed.
    MaxSteps,
    /// A collision.
    Collision,
    /// Stopped from outside (Ctrl-C, a shutdown signal) before any of the above.
    Aborted,
}

/// Why a vehicle held during a step.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "cause", rename_all = "snake_case")]
pub enum Hold {
    /// Its agent commanded a hold, with the agent's reason.
    Commanded {
        /// The agent's reason (negotiating, waiting, runtime guard...).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        reason: Option<String>,
    },
    /// No command came before the deadline.
    Missed,
    /// The command was rejected (see [`Rejection`]).
    Rejected {
        /// Why.
        reason: String,
    },
    /// Its agent is unresponsive.
    Unresponsive,
}

impl Hold {
    /// A short text for people: the agent's reason, or what the simulator decided.
    pub fn describe(&self) -> String {
        match self {
            Hold::Commanded { reason: Some(r) } => r.clone(),
            Hold::Commanded { reason: None } => "hold".to_string(),
            Hold::Missed => "no command before the deadline".to_string(),
            Hold::Rejected { reason } => format!("command rejected: {reason}"),
            Hold::Unresponsive => "agent unresponsive".to_string(),
        }
    }
}

/// What a vehicle does during one step.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Drive to this pose (already validated by [`SimWorld::check_command`]).
    Move(Pose),
    /// Stay.
    Hold(Hold),
}

/// Why a command was not accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Rejection {
    /// The command is for another step.
    #[error("command for step {got} while step {expected} is executing")]
    WrongStep {
        /// The command's step.
        got: u64,
        /// The step executing.
        expected: u64,
    },
    /// A coordinate is NaN or infinite.
    #[error("waypoint is not finite")]
    NotFinite,
    /// The move is longer than `max_step` (with [`MAX_STEP_SLACK`]).
    #[error("move of {distance:.1} exceeds max_step {max_step:.1}")]
    TooFar {
        /// The move's length, map units.
        distance: f64,
        /// The vehicle's `max_step`.
        max_step: f64,
    },
    /// A motion this simulator does not know (a later protocol revision).
    #[error("unknown motion")]
    UnknownMotion,
    /// The vehicle is not driving any more (arrived, exited, collided) or is not in the world.
    #[error("vehicle {0} is not active")]
    NotActive(String),
}

/// Per-vehicle counters over an episode.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VehicleStats {
    /// Steps in which it moved.
    pub moves: u64,
    /// Steps in which it held while active (any cause).
    pub holds: u64,
    /// Distance driven, map units.
    pub distance: f64,
    /// Commands rejected.
    pub rejected: u64,
    /// Steps with no command before the deadline.
    pub missed: u64,
    /// Collisions it was part of.
    pub collisions: u64,
}

/// One vehicle in the world.
#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    /// Its id.
    pub id: AgentId,
    /// True pose now.
    pub pose: Pose,
    /// Where it started.
    pub start: Pose,
    /// Its goal.
    pub goal: Pose,
    /// What reaching the goal means.
    pub goal_kind: GoalKind,
    /// Active, arrived, exited or collided ([`VehicleStatus::Crashed`] is reported from
    /// `unresponsive`, see [`Vehicle::status`]).
    physical: VehicleStatus,
    /// Its agent is gone or silent: it holds and counts as done.
    pub unresponsive: bool,
    /// Steps executed when it arrived, exited or collided.
    pub done_step: Option<u64>,
    /// Its counters.
    pub stats: VehicleStats,
}

impl Vehicle {
    /// The status the simulator publishes: [`VehicleStatus::Crashed`] for an active vehicle
    /// whose agent is unresponsive, the physical status otherwise.
    pub fn status(&self) -> VehicleStatus {
        if self.physical == VehicleStatus::Active && self.unresponsive {
            VehicleStatus::Crashed
        } else {
            self.physical
        }
    }

    /// True while it drives (not arrived, exited or collided), responsive or not.
    pub fn is_active(&self) -> bool {
        self.physical == VehicleStatus::Active
    }

    /// True while it takes up space: everything but an exited vehicle.
    pub fn is_present(&self) -> bool {
        self.physical != VehicleStatus::Exited
    }

    /// True when it no longer keeps the episode going.
    pub fn is_done(&self) -> bool {
        !self.is_active() || self.unresponsive
    }

    /// Its outcome, were the episode to end now.
    pub fn outcome(&self) -> Outcome {
        match self.physical {
            VehicleStatus::Arrived => Outcome::Arrived,
            VehicleStatus::Exited => Outcome::Exited,
            VehicleStatus::Collided => Outcome::Collided,
            _ if self.unresponsive => Outcome::Crashed,
            _ => Outcome::Timeout,
        }
    }
}

/// A contact found in a step.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Collision {
    /// Steps executed when it was recorded: the contact happened while moving from pose
    /// `step - 1` to pose `step`.
    pub step: u64,
    /// A vehicle.
    pub a: String,
    /// The other vehicle, `obstacle:<name>`, or [`BOUNDARY_NAME`].
    pub b: String,
}

/// What one step did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepReport {
    /// Steps executed after this one.
    pub step: u64,
    /// Contacts found in the step.
    pub collisions: Vec<Collision>,
    /// Vehicles that arrived or exited in the step.
    pub finished: Vec<AgentId>,
    /// Why each active vehicle held, by id.
    pub holds: BTreeMap<AgentId, Hold>,
    /// Set when the episode is over after this step.
    pub end: Option<EndReason>,
}

/// Why a fleet cannot be turned into a world.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    /// Two vehicles have the same id.
    #[error("duplicate vehicle id {0}")]
    DuplicateId(String),
    /// A pose is NaN or infinite.
    #[error("vehicle {0}: pose is not finite")]
    NotFinite(String),
}

/// The simulated world of one episode.
#[derive(Debug, Clone)]
pub struct SimWorld {
    statics: World,
    footprint: Footprint,
    max_step: f64,
    max_steps: u64,
    vehicles: Vec<Vehicle>,
    step: u64,
    collisions: Vec<Collision>,
    end: Option<EndReason>,
}

impl SimWorld {
    /// A world on `map` with `vehicles` (in this order) of the fleet's one vehicle type,
    /// ending after `max_steps` steps. Poses are taken as given: check a fleet first with
    /// [`crate::check::check_fleet`].
    pub fn new(
        map: &Map,
        vehicle: VehicleParams,
        vehicles: Vec<VehicleSetup>,
        max_steps: u64,
    ) -> Result<SimWorld, WorldError> {
        let mut seen = std::collections::BTreeSet::new();
        for v in &vehicles {
            if !seen.insert(v.id.clone()) {
                return Err(WorldError::DuplicateId(v.id.to_string()));
            }
            if !v.start.is_finite() || !v.goal.is_finite() {
                return Err(WorldError::NotFinite(v.id.to_string()));
            }
        }
        let vehicles = vehicles
            .into_iter()
            .map(|s| Vehicle {
                id: s.id,
                pose: s.start,
                start: s.start,
                goal: s.goal,
                goal_kind: s.goal_kind,
                physical: VehicleStatus::Active,
                unresponsive: false,
                done_step: None,
                stats: VehicleStats::default(),
            })
            .collect();
        let mut world = SimWorld {
            statics: World::new(map, vehicle),
            footprint: vehicle.footprint,
            max_step: vehicle.max_step,
            max_steps,
            vehicles,
            step: 0,
            collisions: Vec::new(),
            end: None,
        };
        world.end = world.end_condition();
        Ok(world)
    }

    /// The vehicles of a fleet file, in file order: starts and goals resolved, an exit place
    /// as goal making [`GoalKind::Exit`].
    pub fn setups(fleet: &cape_planner::fleet::Fleet) -> Result<Vec<VehicleSetup>, WorldError> {
        fleet
            .agents
            .iter()
            .map(|a| {
                let id = AgentId::new(a.id.as_str())
                    .map_err(|_| WorldError::DuplicateId(a.id.clone()))?;
                let goal_kind = match a.goal_place(&fleet.map).map(|p| p.kind) {
                    Some(PlaceKind::Exit) => GoalKind::Exit,
                    _ => GoalKind::Park,
                };
                Ok(VehicleSetup {
                    id,
                    start: a.start_pose,
                    goal: a.goal_pose,
                    goal_kind,
                })
            })
            .collect()
    }

    /// The world of a fleet file (its map, vehicle type, agents and `max_steps`).
    pub fn from_fleet(fleet: &cape_planner::fleet::Fleet) -> Result<SimWorld, WorldError> {
        SimWorld::new(
            &fleet.map,
            fleet.vehicle,
            SimWorld::setups(fleet)?,
            u64::from(fleet.world.max_steps),
        )
    }

    /// Steps executed so far.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// The step limit.
    pub fn max_steps(&self) -> u64 {
        self.max_steps
    }

    /// The static world (map and vehicle type) used for obstacle checks.
    pub fn statics(&self) -> &World {
        &self.statics
    }

    /// Every vehicle, in setup order.
    pub fn vehicles(&self) -> &[Vehicle] {
        &self.vehicles
    }

    /// The vehicle with this id.
    pub fn vehicle(&self, id: &str) -> Option<&Vehicle> {
        self.vehicles.iter().find(|v| v.id.as_str() == id)
    }

    fn vehicle_mut(&mut self, id: &str) -> Option<&mut Vehicle> {
        self.vehicles.iter_mut().find(|v| v.id.as_str() == id)
    }

    /// Every collision so far.
    pub fn collisions(&self) -> &[Collision] {
        &self.collisions
    }

    /// Why the episode is over, once it is.
    pub fn end(&self) -> Option<EndReason> {
        self.end
    }

    /// Ends the episode from outside ([`EndReason::Aborted`]) unless it is already over.
    pub fn abort(&mut self) {
        if self.end.is_none() {
            self.end = Some(EndReason::Aborted);
        }
    }

    /// True for an active vehicle whose agent the simulator waits for.
    pub fn awaits(&self, id: &str) -> bool {
        self.vehicle(id)
            .is_some_and(|v| v.is_active() && !v.unresponsive)
    }

    /// Marks a vehicle's agent unresponsive (its liveliness went away, or it kept missing
    /// deadlines) or responsive again. Returns true when that changed anything.
    pub fn set_unresponsive(&mut self, id: &str, unresponsive: bool) -> bool {
        let Some(v) = self.vehicle_mut(id) else {
            return false;
        };
        if v.unresponsive == unresponsive {
            return false;
        }
        v.unresponsive = unresponsive;
        if self.end.is_none() || self.end == Some(EndReason::AllDone) {
            // A vehicle coming back before the next step reopens an episode whose only
            // reason to end was that everyone was gone.
            self.end = self.end_condition();
        }
        true
    }

    /// Validates a command for the step about to execute (`self.step()`): the right step, a
    /// finite waypoint, at most `max_step × 1.001` from the vehicle's pose, a vehicle still
    /// driving. Returns the action to take.
    pub fn check_command(&self, cmd: &Command) -> Result<Action, Rejection> {
        self.check_motion(cmd.id.as_str(), cmd.step, &cmd.motion, self.step)
    }

    /// As [`SimWorld::check_command`], with the step the command may be for given
    /// explicitly (real-time mode also takes a late command for the previous tick).
    pub fn check_motion(
        &self,
        id: &str,
        step: u64,
        motion: &Motion,
        expected: u64,
    ) -> Result<Action, Rejection> {
        let Some(v) = self.vehicle(id) else {
            return Err(Rejection::NotActive(id.to_string()));
        };
        if !v.is_active() {
            return Err(Rejection::NotActive(id.to_string()));
        }
        if step != expected {
            return Err(Rejection::WrongStep {
                got: step,
                expected,
            });
        }
        match motion {
            Motion::Waypoint { x, y, theta } => {
                let to = Pose::new(*x, *y, *theta);
                if !to.is_finite() {
                    return Err(Rejection::NotFinite);
                }
                let distance = v.pose.distance(&to);
                if distance > self.max_step * MAX_STEP_SLACK {
                    return Err(Rejection::TooFar {
                        distance,
                        max_step: self.max_step,
                    });
                }
                Ok(Action::Move(to))
            }
            Motion::Hold { reason } => Ok(Action::Hold(Hold::Commanded {
                reason: reason.clone(),
            })),
            // A motion of a later protocol revision this simulator does not know.
            _ => Err(Rejection::UnknownMotion),
        }
    }

    /// Counts a rejected command against its vehicle.
    pub fn count_rejected(&mut self, id: &str) {
        if let Some(v) = self.vehicle_mut(id) {
            v.stats.rejected += 1;
        }
    }

    /// Executes one step: every active vehicle does its action (an active vehicle with no
    /// entry in `actions` held for want of a command; an unresponsive one holds whatever
    /// `actions` says), then contacts, arrivals and the end conditions are checked.
    ///
    /// Does nothing once the episode is over (returns a report with `end` set).
    pub fn apply(&mut self, actions: &BTreeMap<AgentId, Action>) -> StepReport {
        if let Some(end) = self.end {
            return StepReport {
                step: self.step,
                end: Some(end),
                ..StepReport::default()
            };
        }
        let mut report = StepReport::default();
        // Where each present vehicle goes during the step.
        let mut moves: Vec<(Pose, Pose)> = Vec::with_capacity(self.vehicles.len());
        for v in &mut self.vehicles {
            let from = v.pose;
            let mut to = from;
            if v.is_active() {
                let action = if v.unresponsive {
                    Action::Hold(Hold::Unresponsive)
                } else {
                    actions
                        .get(&v.id)
                        .cloned()
                        .unwrap_or(Action::Hold(Hold::Missed))
                };
                match action {
                    Action::Move(p) if p.distance(&from) > 0.0 || p.theta != from.theta => {
                        to = p;
                        v.stats.moves += 1;
                        v.stats.distance += from.distance(&p);
                    }
                    Action::Move(_) => {
                        v.stats.holds += 1;
                        report
                            .holds
                            .insert(v.id.clone(), Hold::Commanded { reason: None });
                    }
                    Action::Hold(h) => {
                        v.stats.holds += 1;
                        if h == Hold::Missed {
                            v.stats.missed += 1;
                        }
                        report.holds.insert(v.id.clone(), h);
                    }
                }
            }
            moves.push((from, to));
        }
        self.step += 1;
        report.step = self.step;

        // Contacts: every pair of present vehicles, and every mover against the statics.
        let fp = self.footprint;
        let reach = 2.0 * fp.circumradius();
        let n = self.vehicles.len();
        let mut hit = vec![false; n];
        for i in 0..n {
            if !self.vehicles[i].is_present() {
                continue;
            }
            let (a0, a1) = moves[i];
            for j in (i + 1)..n {
                if !self.vehicles[j].is_present() {
                    continue;
                }
                let (b0, b1) = moves[j];
                // Broad phase: the centres' closest approach over the step, exact for two
                // linear motions, against two circumradii.
                if centre_min_distance(&a0, &a1, &b0, &b1) > reach {
                    continue;
                }
                if footprints_touch(&fp, &a0, &a1, &fp, &b0, &b1) {
                    hit[i] = true;
                    hit[j] = true;
                    report.collisions.push(Collision {
                        step: self.step,
                        a: self.vehicles[i].id.to_string(),
                        b: self.vehicles[j].id.to_string(),
                    });
                }
            }
            if a0 != a1 {
                let c = self.statics.step_clearance(&a0, &a1);
                if c.distance <= 0.0 {
                    hit[i] = true;
                    let b = match c.nearest {
                        Nearest::Obstacle(k) => self
                            .statics
                            .map()
                            .obstacles
                            .get(k)
                            .map(|o| format!("obstacle:{}", o.name))
                            .unwrap_or_else(|| format!("obstacle:#{k}")),
                        Nearest::Boundary | Nearest::Nothing => BOUNDARY_NAME.to_string(),
                    };
                    report.collisions.push(Collision {
                        step: self.step,
                        a: self.vehicles[i].id.to_string(),
                        b,
                    });
                }
            }
        }

        // New poses, collisions, arrivals.
        for (i, v) in self.vehicles.iter_mut().enumerate() {
            let (_, to) = moves[i];
            v.pose = to;
            if hit[i] {
                v.stats.collisions += 1;
                if v.is_active() {
                    v.physical = VehicleStatus::Collided;
                    v.done_step = Some(self.step);
                }
                continue;
            }
            if v.is_active() && !v.unresponsive && at_goal(&v.pose, &v.goal) {
                v.physical = match v.goal_kind {
                    GoalKind::Park => VehicleStatus::Arrived,
                    GoalKind::Exit => VehicleStatus::Exited,
                };
                v.done_step = Some(self.step);
                report.finished.push(v.id.clone());
            }
        }
        self.collisions.extend(report.collisions.iter().cloned());
        self.end = self.end_condition();
        report.end = self.end;
        report
    }

    fn end_condition(&self) -> Option<EndReason> {
        if !self.collisions.is_empty() {
            Some(EndReason::Collision)
        } else if self.vehicles.iter().all(Vehicle::is_done) {
            Some(EndReason::AllDone)
        } else if self.step >= self.max_steps {
            Some(EndReason::MaxSteps)
        } else {
            None
        }
    }

    /// True when the episode ended with every vehicle arrived or exited and no collision.
    pub fn success(&self) -> bool {
        self.collisions.is_empty()
            && self
                .vehicles
                .iter()
                .all(|v| matches!(v.outcome(), Outcome::Arrived | Outcome::Exited))
    }

    /// Steps a vehicle took: until it arrived, exited or collided, else the episode's steps.
    pub fn vehicle_steps(&self, v: &Vehicle) -> u64 {
        v.done_step.unwrap_or(self.step)
    }
}

/// True when `pose` is within [`ARRIVAL_DISTANCE`] and [`ARRIVAL_HEADING_DEG`] of `goal`.
pub fn at_goal(pose: &Pose, goal: &Pose) -> bool {
    pose.distance(goal) <= ARRIVAL_DISTANCE
        && angle_diff_deg(pose.theta, goal.theta).abs() <= ARRIVAL_HEADING_DEG
}

/// True when two footprints moving through the same step (`a0 → a1`, `b0 → b1`, each by the
/// motion model of [`Pose::lerp`]) touch or overlap at some moment of it. Overlap is always
/// found; a closest approach of less than [`CONTACT_TOLERANCE`] may count as touching.
///
/// Branch and bound on the gap `g(t)` (the planner's [`footprint_gap`] at time `t`), which
/// changes no faster than the footprints' *relative* speed: `|Δa − Δb|` of the centres plus
/// each circumradius times its turn (radians). On `[t0, t1]` the gap is at least
/// `(g0 + g1 − speed (t1 − t0)) / 2`, so an interval with a positive bound holds no contact.
/// Two vehicles driving side by side at the same speed have a constant gap: one evaluation
/// at each end decides.
pub fn footprints_touch(
    fa: &Footprint,
    a0: &Pose,
    a1: &Pose,
    fb: &Footprint,
    b0: &Pose,
    b1: &Pose,
) -> bool {
    let turn = |p: &Pose, q: &Pose| angle_diff_deg(q.theta, p.theta).abs().to_radians();
    let rel = ((a1.x - a0.x) - (b1.x - b0.x)).hypot((a1.y - a0.y) - (b1.y - b0.y));
    let speed = rel + fa.circumradius() * turn(a0, a1) + fb.circumradius() * turn(b0, b1);
    let gap = |t: f64| footprint_gap(fa, &a0.lerp(a1, t), fb, &b0.lerp(b1, t));
    let (g0, g1) = (gap(0.0), gap(1.0));
    if g0 <= 0.0 || g1 <= 0.0 {
        return true;
    }
    if !speed.is_finite() {
        return false;
    }
    let mut stack = vec![(0.0_f64, 1.0_f64, g0, g1)];
    let mut evaluations = 2usize;
    while let Some((t0, t1, g0, g1)) = stack.pop() {
        let slack = speed * (t1 - t0);
        if 0.5 * (g0 + g1 - slack) > 0.0 {
            continue;
        }
        // The interval's minimum is within slack / 2 of its smaller end: resolved.
        if 0.5 * slack < CONTACT_TOLERANCE {
            if g0.min(g1) < CONTACT_TOLERANCE {
                return true;
            }
            continue;
        }
        if evaluations >= 100_000 {
            // Unreachable for finite steps (the intervals halve); stay on the safe side.
            return true;
        }
        let tm = 0.5 * (t0 + t1);
        let gm = gap(tm);
        evaluations += 1;
        if gm <= 0.0 {
            return true;
        }
        stack.push((t0, tm, g0, gm));
        stack.push((tm, t1, gm, g1));
    }
    false
}

/// Smallest distance between two centres moving linearly through the same step.
fn centre_min_distance(a0: &Pose, a1: &Pose, b0: &Pose, b1: &Pose) -> f64 {
    let (px, py) = (b0.x - a0.x, b0.y - a0.y);
    let (vx, vy) = ((b1.x - b0.x) - (a1.x - a0.x), (b1.y - b0.y) - (a1.y - a0.y));
    let vv = vx * vx + vy * vy;
    let t = if vv < 1e-12 {
        0.0
    } else {
        (-(px * vx + py * vy) / vv).clamp(0.0, 1.0)
    };
    (px + vx * t).hypot(py + vy * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An empty 4000 × 3000 map with one pillar at (2000..2100, 1400..1500).
    fn map() -> Map {
        Map::from_toml_str(
            r#"
name = "test"
width = 4000
height = 3000
units_per_meter = 100
[[obstacle]]
name = "pillar"
kind = "pillar"
rect = [2000, 1400, 100, 100]
[[place]]
name = "out"
kind = "exit"
pose = [3600, 500, 0]
"#,
            "test.toml",
        )
        .unwrap()
    }

    fn id(s: &str) -> AgentId {
        AgentId::new(s).unwrap()
    }

    fn setup(name: &str, start: [f64; 3], goal: [f64; 3], kind: GoalKind) -> VehicleSetup {
        VehicleSetup {
            id: id(name),
            start: Pose::new(start[0], start[1], start[2]),
            goal: Pose::new(goal[0], goal[1], goal[2]),
            goal_kind: kind,
        }
    }

    fn world(vs: Vec<VehicleSetup>) -> SimWorld {
        SimWorld::new(&map(), VehicleParams::default(), vs, 100).unwrap()
    }

    fn mv(x: f64, y: f64, t: f64) -> Action {
        Action::Move(Pose::new(x, y, t))
    }

    fn cmd(name: &str, step: u64, motion: Motion) -> Command {
        Command {
            v: 1,
            id: id(name),
            seq: 0,
            step,
            motion,
        }
    }

    #[test]
    fn drives_and_arrives_at_a_parking_goal() {
        let mut w = world(vec![setup(
            "a",
            [500.0, 500.0, 0.0],
            [800.0, 500.0, 0.0],
            GoalKind::Park,
        )]);
        let r = w.apply(&BTreeMap::from([(id("a"), mv(650.0, 500.0, 0.0))]));
        assert_eq!(r.step, 1);
        assert!(r.end.is_none());
        let r = w.apply(&BTreeMap::from([(id("a"), mv(799.5, 500.0, 0.5))]));
        assert_eq!(r.finished, vec![id("a")]);
        assert_eq!(r.end, Some(EndReason::AllDone));
        let v = w.vehicle("a").unwrap();
        assert_eq!(v.status(), VehicleStatus::Arrived);
        assert_eq!(v.outcome(), Outcome::Arrived);
        assert_eq!(w.vehicle_steps(v), 2);
        assert!((v.stats.distance - 299.5).abs() < 1e-9);
        assert!(w.success());
    }

    #[test]
    fn arrival_needs_the_heading_too() {
        assert!(at_goal(
            &Pose::new(100.0, 100.0, 179.5),
            &Pose::new(100.5, 100.0, -179.8)
        ));
        assert!(!at_goal(
            &Pose::new(100.0, 100.0, 0.0),
            &Pose::new(100.0, 100.0, 2.0)
        ));
        assert!(!at_goal(
            &Pose::new(100.0, 101.5, 0.0),
            &Pose::new(100.0, 100.0, 0.0)
        ));
    }

    #[test]
    fn an_exited_vehicle_leaves_the_world() {
        let mut w = world(vec![
            setup(
                "a",
                [3500.0, 500.0, 0.0],
                [3600.0, 500.0, 0.0],
                GoalKind::Exit,
            ),
            setup(
                "b",
                [3600.0, 900.0, -90.0],
                [3600.0, 300.0, -90.0],
                GoalKind::Park,
            ),
        ]);
        let r = w.apply(&BTreeMap::from([
            (id("a"), mv(3600.0, 500.0, 0.0)),
            (id("b"), mv(3600.0, 900.0, -90.0)),
        ]));
        assert_eq!(w.vehicle("a").unwrap().status(), VehicleStatus::Exited);
        assert!(r.collisions.is_empty());
        // b now drives through where a stands: no contact, a is gone.
        for k in 0..4 {
            let y = 900.0 - 150.0 * f64::from(k + 1);
            let r = w.apply(&BTreeMap::from([(id("b"), mv(3600.0, y, -90.0))]));
            assert!(r.collisions.is_empty(), "{r:?}");
        }
        assert_eq!(w.vehicle("b").unwrap().status(), VehicleStatus::Arrived);
        assert_eq!(w.end(), Some(EndReason::AllDone));
        assert!(w.success());
    }

    #[test]
    fn a_parked_vehicle_stays_an_obstacle() {
        let mut w = world(vec![
            setup(
                "a",
                [1000.0, 500.0, 0.0],
                [1100.0, 500.0, 0.0],
                GoalKind::Park,
            ),
            setup(
                "b",
                [1600.0, 500.0, 180.0],
                [600.0, 500.0, 180.0],
                GoalKind::Park,
            ),
        ]);
        w.apply(&BTreeMap::from([
            (id("a"), mv(1100.0, 500.0, 0.0)),
            (id("b"), Action::Hold(Hold::Commanded { reason: None })),
        ]));
        assert_eq!(w.vehicle("a").unwrap().status(), VehicleStatus::Arrived);
        let mut ended = None;
        for k in 1..=4 {
            let x = 1600.0 - 150.0 * f64::from(k);
            let r = w.apply(&BTreeMap::from([(id("b"), mv(x, 500.0, 180.0))]));
            if !r.collisions.is_empty() {
                assert_eq!(
                    r.collisions[0],
                    Collision {
                        step: r.step,
                        a: "a".into(),
                        b: "b".into()
                    }
                );
                ended = r.end;
                break;
            }
        }
        assert_eq!(ended, Some(EndReason::Collision));
        assert_eq!(w.vehicle("b").unwrap().outcome(), Outcome::Collided);
        // a had arrived before: its outcome stays.
        assert_eq!(w.vehicle("a").unwrap().outcome(), Outcome::Arrived);
        assert!(!w.success());
    }

    #[test]
    fn head_on_contact_is_found() {
        // Fronts 10 apart; both close by 10 more: they overlap at the end of the step.
        let mut w = world(vec![
            setup(
                "a",
                [1000.0, 800.0, 0.0],
                [3000.0, 800.0, 0.0],
                GoalKind::Park,
            ),
            setup(
                "b",
                [1460.0, 800.0, 180.0],
                [500.0, 800.0, 180.0],
                GoalKind::Park,
            ),
        ]);
        let r = w.apply(&BTreeMap::from([
            (id("a"), mv(1010.0, 800.0, 0.0)),
            (id("b"), mv(1450.0, 800.0, 180.0)),
        ]));
        assert_eq!(r.collisions.len(), 1, "{r:?}");
        assert_eq!(r.end, Some(EndReason::Collision));
        assert_eq!(w.vehicle("a").unwrap().stats.collisions, 1);
        assert_eq!(w.vehicle("b").unwrap().outcome(), Outcome::Collided);
    }

    #[test]
    fn swept_contact_between_waypoints_is_found() {
        // a turns in place from 0° to 90°. b's corner sits 45° off a's heading, 70 clear of
        // a's footprint at both ends of the turn, but a's corner (radius 246) sweeps it.
        let turn = || {
            world(vec![
                setup(
                    "a",
                    [1000.0, 1000.0, 0.0],
                    [3000.0, 1000.0, 0.0],
                    GoalKind::Park,
                ),
                setup(
                    "b",
                    [1395.0, 1270.0, 0.0],
                    [3000.0, 2500.0, 0.0],
                    GoalKind::Park,
                ),
            ])
        };
        let mut w = turn();
        let fp = VehicleParams::default().footprint;
        let gap = |p: Pose| {
            cape_planner::collision::footprint_gap(&fp, &p, &fp, &Pose::new(1395.0, 1270.0, 0.0))
        };
        assert!(gap(Pose::new(1000.0, 1000.0, 0.0)) > 60.0);
        assert!(gap(Pose::new(1000.0, 1000.0, 90.0)) > 60.0);
        let r = w.apply(&BTreeMap::from([(id("a"), mv(1000.0, 1000.0, 90.0))]));
        assert_eq!(r.collisions.len(), 1, "{r:?}");
        // The same turn the other way (-90°) sweeps the other side: clear.
        let mut w = turn();
        let r = w.apply(&BTreeMap::from([(id("a"), mv(1000.0, 1000.0, -90.0))]));
        assert!(r.collisions.is_empty(), "{r:?}");

        // The same against the pillar (2000..2100, 1400..1500).
        let mut w = world(vec![setup(
            "a",
            [1833.0, 1233.0, 0.0],
            [3000.0, 1000.0, 0.0],
            GoalKind::Park,
        )]);
        assert!(
            w.statics()
                .pose_clearance(&Pose::new(1833.0, 1233.0, 90.0))
                .distance
                > 60.0
        );
        let r = w.apply(&BTreeMap::from([(id("a"), mv(1833.0, 1233.0, 90.0))]));
        assert_eq!(r.collisions.len(), 1, "{r:?}");
        assert_eq!(r.collisions[0].b, "obstacle:pillar");
    }

    #[test]
    fn obstacle_and_boundary_contacts_are_named() {
        let mut w = world(vec![setup(
            "a",
            [1700.0, 1450.0, 0.0],
            [1900.0, 1450.0, 0.0],
            GoalKind::Park,
        )]);
        // Front at 1700 + 225 = 1925 -> 2050 after the move: into the pillar.
        let r = w.apply(&BTreeMap::from([(id("a"), mv(1825.0, 1450.0, 0.0))]));
        assert_eq!(r.collisions[0].b, "obstacle:pillar");
        assert_eq!(w.vehicle("a").unwrap().outcome(), Outcome::Collided);

        let mut w = world(vec![setup(
            "a",
            [300.0, 300.0, 180.0],
            [1000.0, 300.0, 0.0],
            GoalKind::Park,
        )]);
        let r = w.apply(&BTreeMap::from([(id("a"), mv(200.0, 300.0, 180.0))]));
        assert_eq!(r.collisions[0].b, BOUNDARY_NAME);
    }

    #[test]
    fn near_misses_are_not_collisions() {
        // Side by side, 5 units apart, both driving east: never touching.
        let mut w = world(vec![
            setup(
                "a",
                [1000.0, 1000.0, 0.0],
                [3000.0, 1000.0, 0.0],
                GoalKind::Park,
            ),
            setup(
                "b",
                [1000.0, 1205.0, 0.0],
                [3000.0, 1205.0, 0.0],
                GoalKind::Park,
            ),
        ]);
        let r = w.apply(&BTreeMap::from([
            (id("a"), mv(1150.0, 1000.0, 0.0)),
            (id("b"), mv(1150.0, 1205.0, 0.0)),
        ]));
        assert!(r.collisions.is_empty(), "{r:?}");
    }

    #[test]
    fn commands_are_validated() {
        let w = world(vec![setup(
            "a",
            [500.0, 500.0, 0.0],
            [900.0, 500.0, 0.0],
            GoalKind::Park,
        )]);
        let wp = |x: f64| Motion::Waypoint {
            x,
            y: 500.0,
            theta: 0.0,
        };
        assert_eq!(
            w.check_command(&cmd("a", 0, wp(650.0))),
            Ok(mv(650.0, 500.0, 0.0))
        );
        // 150 × 1.001 = 150.15 is still fine; 150.2 is not.
        assert!(w.check_command(&cmd("a", 0, wp(650.1))).is_ok());
        assert!(matches!(
            w.check_command(&cmd("a", 0, wp(650.2))),
            Err(Rejection::TooFar { .. })
        ));
        assert!(matches!(
            w.check_command(&cmd("a", 0, wp(f64::NAN))),
            Err(Rejection::NotFinite)
        ));
        assert!(matches!(
            w.check_command(&cmd("a", 3, wp(600.0))),
            Err(Rejection::WrongStep {
                got: 3,
                expected: 0
            })
        ));
        assert!(matches!(
            w.check_command(&cmd("zz", 0, wp(600.0))),
            Err(Rejection::NotActive(_))
        ));
        let hold = w
            .check_command(&cmd(
                "a",
                0,
                Motion::Hold {
                    reason: Some("negotiating".into()),
                },
            ))
            .unwrap();
        assert_eq!(
            hold,
            Action::Hold(Hold::Commanded {
                reason: Some("negotiating".into())
            })
        );
    }

    #[test]
    fn missing_commands_hold_and_max_steps_ends() {
        let mut w = SimWorld::new(
            &map(),
            VehicleParams::default(),
            vec![setup(
                "a",
                [500.0, 500.0, 0.0],
                [900.0, 500.0, 0.0],
                GoalKind::Park,
            )],
            3,
        )
        .unwrap();
        for _ in 0..3 {
            let r = w.apply(&BTreeMap::new());
            assert_eq!(r.holds.get(&id("a")), Some(&Hold::Missed));
        }
        assert_eq!(w.end(), Some(EndReason::MaxSteps));
        let v = w.vehicle("a").unwrap();
        assert_eq!(v.outcome(), Outcome::Timeout);
        assert_eq!(v.stats.missed, 3);
        assert_eq!(v.pose, v.start);
        // Over: further steps do nothing.
        assert_eq!(w.apply(&BTreeMap::new()).step, 3);
    }

    #[test]
    fn unresponsive_vehicles_hold_and_end_as_crashed() {
        let mut w = world(vec![
            setup(
                "a",
                [500.0, 500.0, 0.0],
                [900.0, 500.0, 0.0],
                GoalKind::Park,
            ),
            setup(
                "b",
                [500.0, 1500.0, 0.0],
                [650.0, 1500.0, 0.0],
                GoalKind::Park,
            ),
        ]);
        assert!(w.set_unresponsive("a", true));
        assert!(!w.set_unresponsive("a", true));
        assert_eq!(w.vehicle("a").unwrap().status(), VehicleStatus::Crashed);
        assert!(!w.awaits("a"));
        let r = w.apply(&BTreeMap::from([
            (id("a"), mv(650.0, 500.0, 0.0)),
            (id("b"), mv(650.0, 1500.0, 0.0)),
        ]));
        assert_eq!(r.holds.get(&id("a")), Some(&Hold::Unresponsive));
        assert_eq!(w.vehicle("a").unwrap().pose.x, 500.0);
        assert_eq!(r.end, Some(EndReason::AllDone));
        assert_eq!(w.vehicle("a").unwrap().outcome(), Outcome::Crashed);
        assert!(!w.success());
    }

    #[test]
    fn everyone_gone_ends_at_once_and_a_return_reopens() {
        let mut w = world(vec![setup(
            "a",
            [500.0, 500.0, 0.0],
            [900.0, 500.0, 0.0],
            GoalKind::Park,
        )]);
        w.set_unresponsive("a", true);
        assert_eq!(w.end(), Some(EndReason::AllDone));
        w.set_unresponsive("a", false);
        assert_eq!(w.end(), None);
    }

    #[test]
    fn zero_length_moves_are_holds() {
        let mut w = world(vec![setup(
            "a",
            [500.0, 500.0, 0.0],
            [900.0, 500.0, 0.0],
            GoalKind::Park,
        )]);
        let r = w.apply(&BTreeMap::from([(id("a"), mv(500.0, 500.0, 0.0))]));
        assert!(r.holds.contains_key(&id("a")));
        // Turning in place is a move.
        let r = w.apply(&BTreeMap::from([(id("a"), mv(500.0, 500.0, 20.0))]));
        assert!(!r.holds.contains_key(&id("a")));
        assert_eq!(w.vehicle("a").unwrap().stats.moves, 1);
    }

    #[test]
    fn duplicate_ids_are_refused() {
        let e = SimWorld::new(
            &map(),
            VehicleParams::default(),
            vec![
                setup(
                    "a",
                    [500.0, 500.0, 0.0],
                    [900.0, 500.0, 0.0],
                    GoalKind::Park,
                ),
                setup(
                    "a",
                    [500.0, 1500.0, 0.0],
                    [900.0, 1500.0, 0.0],
                    GoalKind::Park,
                ),
            ],
            10,
        );
        assert!(matches!(e, Err(WorldError::DuplicateId(_))));
    }

    proptest::proptest! {
        /// The contact search agrees with the planner's `step_separation` (which never
        /// over-reports a gap and is at most 0.5 below it): contact means a reported gap of 0,
        /// and a reported gap above the tolerances means no contact.
        #[test]
        fn contact_agrees_with_step_separation(
            ax in 0.0f64..600.0, ay in -300.0f64..300.0, at in -180.0f64..180.0,
            dax in -150.0f64..150.0, day in -150.0f64..150.0, dat in -90.0f64..90.0,
            bt in -180.0f64..180.0,
            dbx in -150.0f64..150.0, dby in -150.0f64..150.0, dbt in -90.0f64..90.0,
        ) {
            let fp = VehicleParams::default().footprint;
            let a0 = Pose::new(ax, ay, at);
            let a1 = Pose::new(ax + dax, ay + day, at + dat);
            let b0 = Pose::new(0.0, 0.0, bt);
            let b1 = Pose::new(dbx, dby, bt + dbt);
            let touch = footprints_touch(&fp, &a0, &a1, &fp, &b0, &b1);
            let sep = cape_planner::collision::step_separation(&fp, &a0, &a1, &fp, &b0, &b1);
            if touch {
                proptest::prop_assert!(sep <= CONTACT_TOLERANCE, "touch but separation {sep}");
            }
            if sep > cape_planner::collision::SEPARATION_TOLERANCE + CONTACT_TOLERANCE {
                proptest::prop_assert!(!touch, "separation {sep} but touch");
            }
            // And against dense sampling: a sampled overlap is always found.
            let sampled = (0..=200).any(|k| {
                let t = f64::from(k) / 200.0;
                footprint_gap(&fp, &a0.lerp(&a1, t), &fp, &b0.lerp(&b1, t)) <= 0.0
            });
            if sampled {
                proptest::prop_assert!(touch);
            }
        }

        /// Whatever the commands, the world never panics, poses stay finite, and an accepted
        /// move is never longer than max_step × 1.001.
        #[test]
        fn arbitrary_commands_are_safe(
            cmds in proptest::collection::vec(
                (0usize..2, -400.0f64..400.0, -400.0f64..400.0, -720.0f64..720.0, proptest::bool::ANY),
                0..60,
            )
        ) {
            let mut w = world(vec![
                setup("a", [1000.0, 1000.0, 0.0], [3000.0, 1000.0, 0.0], GoalKind::Park),
                setup("b", [1000.0, 2000.0, 0.0], [3000.0, 2000.0, 0.0], GoalKind::Park),
            ]);
            for (who, dx, dy, th, nan) in cmds {
                if w.end().is_some() { break; }
                let name = if who == 0 { "a" } else { "b" };
                let p = w.vehicle(name).unwrap().pose;
                let x = if nan { f64::NAN } else { p.x + dx };
                let c = cmd(name, w.step(), Motion::Waypoint { x, y: p.y + dy, theta: th });
                let mut actions = BTreeMap::new();
                if let Ok(a) = w.check_command(&c) {
                    if let Action::Move(to) = &a {
                        proptest::prop_assert!(p.distance(to) <= 150.0 * MAX_STEP_SLACK);
                    }
                    actions.insert(id(name), a);
                }
                w.apply(&actions);
                for v in w.vehicles() {
                    proptest::prop_assert!(v.pose.is_finite());
                }
            }
        }
    }
}
