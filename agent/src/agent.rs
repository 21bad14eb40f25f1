//! The agent's loop: one task per vehicle that ties the Zenoh link, the peer table, the
//! negotiation state machine, the CaPE round, the runtime guard and the body together.
//!
//! Each execution step: the body reports where the vehicle is; the agent announces that pose;
//! then it decides the step's motion. It holds while it is in (or about to open) a session or
//! while a CaPE round is being computed. In lockstep with the simulator ([`BodyKind::Sim`]) it
//! also waits, before deciding, until every live peer has announced its pose for the same
//! step, so that what it decides is a function of the step's state and not of message timing:
//! the same seed gives the same episode. A decided move goes through the runtime guard.
//!
//! Language steps and CaPE rounds run on blocking threads and come back as events, so the loop
//! keeps answering the network while a slow backend thinks.

use crate::body::{Body, BodyError, KinematicBody, RobotBody, SimBody, StepClock, StepStart};
use crate::cape::{self, Languages, Method, RoundPlan, RoundSettings, Snapshot};
use crate::guard::{self, Age};
use crate::net::{DropCounts, Inbound, Link, NetError, INBOUND_CAPACITY};
use crate::peers::PeerTable;
use cape_negotiation::backend::{Goal, PeerTrack, Spoken};
use cape_negotiation::offline;
use cape_negotiation::{Action, Millis, Negotiator, RoundOutcome, SpeakRequest};
use cape_planner::collision::World;
use cape_planner::fleet::Fleet;
use cape_planner::geom::Pose;
use cape_planner::map::PlaceKind;
use cape_protocol::{
    AgentId, Backends, ClockSync, Decision, FleetId, HeardUtterance, Motion, SeqCounter, SessionId,
    VehicleStatus, PROTOCOL_VERSION,
};
use std::collections::VecDeque;
use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// How the vehicle moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BodyKind {
    /// The simulator's `sim/<id>` keys, lockstep or real time.
    Sim,
    /// The agent integrates its own motion at `step_hz`.
    #[default]
    Kinematic,
    /// A real robot: pose in and waypoints out on Zenoh keys ([`RobotKeys`]).
    Robot,
}

/// Where a robot body's pose comes from and its commands go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotKeys {
    /// The key the robot's adapter puts its pose on ([`cape_protocol::RobotPose`]).
    pub pose: String,
    /// The key each step's [`cape_protocol::Command`] goes to.
    pub cmd: String,
}

impl RobotKeys {
    /// The defaults under the agent's own prefix: `cape/<fleet>/agent/<id>/robot/{pose,cmd}`.
    pub fn defaults(fleet: &FleetId, id: &AgentId) -> RobotKeys {
        RobotKeys {
            pose: cape_protocol::keys::robot_pose(fleet, id),
            cmd: cape_protocol::keys::robot_cmd(fleet, id),
        }
    }
}

impl std::str::FromStr for BodyKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "sim" => Ok(BodyKind::Sim),
            "kinematic" => Ok(BodyKind::Kinematic),
            "robot" => Ok(BodyKind::Robot),
            other => Err(format!(
                "unknown body {other:?}: expected sim, kinematic or robot"
            )),
        }
    }
}

/// What an agent is asked to be.
#[derive(Debug, Clone)]
pub struct AgentOptions {
    /// The fleet file, loaded and validated.
    pub fleet: Arc<Fleet>,
    /// This vehicle's id: one of the fleet's agents.
    pub id: AgentId,
    /// How it moves.
    pub body: BodyKind,
    /// How it decides.
    pub method: Method,
    /// The language backends; `None` for the fleet's `[language]` table.
    pub languages: Option<Languages>,
    /// Extra seed mixed into the planner's (the simulator passes the episode's).
    pub seed: u64,
    /// For a kinematic body: step on this clock, shared with the other vehicles in the
    /// process, instead of the body's own timer. The vehicles then decide in lockstep, as
    /// with the simulator.
    pub clock: Option<StepClock>,
    /// For a robot body: its keys; `None` for [`RobotKeys::defaults`].
    pub robot_keys: Option<RobotKeys>,
}

/// How an agent's run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Parked at its goal.
    Arrived,
    /// Left the world through the exit.
    Exited,
    /// Stopped from outside (shutdown, or the simulator's clock stopped) before its goal.
    Stopped,
    /// The simulator reported a collision.
    Collided,
}

/// What an agent did, for tests, benchmarks and the simulator's metrics.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AgentReport {
    /// The vehicle.
    pub id: String,
    /// How it ended.
    pub outcome: Outcome,
    /// Execution steps seen.
    pub steps: u64,
    /// Steps in which it moved.
    pub moved: u64,
    /// Steps the runtime guard held it.
    pub guard_holds: u64,
    /// Live, as a client: steps it held because its session had lost its router.
    pub cut_off_holds: u64,
    /// Negotiation rounds completed.
    pub negotiations: u32,
    /// Wall time of each CaPE round, milliseconds.
    pub decision_ms: Vec<f64>,
    /// Every decision it published, in order.
    pub decisions: Vec<Decision>,
    /// Inbound messages it dropped, by reason.
    pub drops: DropCounts,
    /// Tokens its language backends used.
    pub tokens: u64,
}

impl AgentReport {
    /// The mean decision latency, milliseconds (0 with no decision).
    pub fn decision_ms_mean(&self) -> f64 {
        if self.decision_ms.is_empty() {
            0.0
        } else {
            self.decision_ms.iter().sum::<f64>() / self.decision_ms.len() as f64
        }
    }
}

/// Why an agent could not run.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// The id is not one of the fleet's agents.
    #[error("agent {id:?} is not in fleet {fleet:?} (agents: {known})")]
    UnknownAgent {
        /// The id asked for.
        id: String,
        /// The fleet.
        fleet: String,
        /// The fleet's agent ids.
        known: String,
    },
    /// The fleet name is not a valid key segment.
    #[error("fleet name {0:?} cannot be used in Zenoh keys: {1}")]
    BadFleetName(String, cape_protocol::IdError),
    /// The language backends cannot be set up.
    #[error(transparent)]
    Language(#[from] cape::LanguageSetupError),
    /// The negotiation parameters are invalid.
    #[error("negotiation config: {0}")]
    Negotiation(#[from] cape_negotiation::ConfigError),
    /// The Zenoh side failed.
    #[error(transparent)]
    Net(#[from] NetError),
    /// The body failed.
    #[error(transparent)]
    Body(BodyError),
}

/// Steps a vehicle holds at start, so the peers' poses are in before it moves.
const DISCOVERY_STEPS: u64 = 2;

/// Steps a vehicle waits for the first pose of a peer whose liveliness token it has seen.
const UNPLACED_WAIT_STEPS: u64 = 10;

/// How often, in steps, a vehicle whose plan ended short of its goal plans again.
const REPLAN_STEPS: u64 = 5;

/// Guard holds in a row, for a peer standing in my way while I have the right of way,
/// after which I plan around it.
const BLOCKED_REPLAN_HOLDS: u32 = 3;

/// Guard holds for a lost peer after which (and every so many after) a vehicle plans around
/// its last pose.
const LOST_REPLAN_HOLDS: u32 = 3;

/// Lost this long (ms, and held `max_hold_steps` for lost peers), a peer that did not say it
/// parked is taken for stopped rather than cut off for a moment: a link that drops and comes
/// back does so within a second or so. Live, it is then taken to stand somewhere it could
/// have reached by this long after its token went ([`guard::Age::stopped_by`]): an agent that
/// crashes leaves its robot holding, and one cut off from its router holds once its session
/// sees the router go, which is when the router sees it go (the lease is the same both ways).
const LOST_TRUST_MS: u64 = 3_000;

/// How long, in lockstep, the agent waits for its live peers' poses of a step before it
/// decides without them.
const POSE_BARRIER: Duration = Duration::from_millis(10_000);

/// At most how many queued inbound messages the loop takes after the one it woke for,
/// before it acts on them.
const INBOUND_BURST: usize = 64;

/// How often, waiting at the pose barrier, a vehicle announces its pose again.
const REANNOUNCE: Duration = Duration::from_millis(50);

/// How often a vehicle announces its pose again once it has every peer's pose of the step
/// (it negotiates or plans): a peer then lacks its pose only if that one was lost, and the
/// whole fleet re-announcing every [`REANNOUNCE`] through a long negotiation would be
/// traffic on its critical path (24 cars: 576 deliveries each time).
const REANNOUNCE_PAST_BARRIER: Duration = Duration::from_millis(250);

/// Live: how often a vehicle pings its peers' clocks (each answers at once): the answers
/// bound how old each peer's poses are, link by link ([`crate::peers::ClockBound`]).
const CLOCK_PING: Duration = Duration::from_secs(1);

/// A negotiation turn's deadline in lockstep, ms (live mode: the negotiator's default).
const LOCKSTEP_TURN_MS: u64 = 5_000;

/// Runs one agent on `session` until it reaches its goal and is told to stop, leaves through
/// the exit, the simulator's clock stops, or `shutdown` completes.
pub async fn run_agent(
    opts: AgentOptions,
    session: zenoh::Session,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<AgentReport, AgentError> {
    let fleet = opts.fleet.clone();
    let Some(spec) = fleet.agent(opts.id.as_str()).cloned() else {
        return Err(AgentError::UnknownAgent {
            id: opts.id.to_string(),
            fleet: fleet.name.clone(),
            known: fleet
                .agents
                .iter()
                .map(|a| a.id.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        });
    };
    let fleet_id =
        FleetId::new(&fleet.name).map_err(|e| AgentError::BadFleetName(fleet.name.clone(), e))?;
    let languages = match opts.languages.clone() {
        Some(l) => l,
        None => Languages::from_config(&fleet.language)?,
    };
    let lockstep = opts.body == BodyKind::Sim || opts.clock.is_some();
    let negotiation = cape_negotiation::Config {
        trigger_radius: fleet.world.trigger_radius,
        cooldown_steps: fleet.world.cooldown_steps,
        max_hold_steps: fleet.world.max_hold_steps,
        // In lockstep the poses of a step are all in before the agent decides, so there
        // is nothing to settle.
        settle_ms: if lockstep {
            0
        } else {
            cape_negotiation::Config::default().settle_ms
        },
        // In lockstep every member judges the trigger on the same poses, so the expected
        // opener opens within moments of the step's barrier: wait for it rather than race
        // it, but not long, since it may not see the trigger at all (a cooldown that ends a
        // step later on its side, after a round that ended on either side of a barrier):
        // then the world waits this long for nothing (it was 10 s, and six-car runs stalled
        // on it until the simulator gave up on the waiting agents).
        open_grace_ms: if lockstep {
            2_000
        } else {
            cape_negotiation::Config::default().open_grace_ms
        },
        // A turn's deadline is for a member that went silent. In lockstep the world waits
        // for the round, so a slow (loaded) machine must not turn a slow member into a
        // skipped one: that would change the episode.
        turn_deadline_ms: if lockstep {
            // A model writing the utterance has its whole step budget before the turn is
            // given up on.
            match (&fleet.language.openai, fleet.language.utterance) {
                (Some(o), cape_planner::fleet::Backend::Openai) if o.timeout_s.is_finite() => {
                    LOCKSTEP_TURN_MS.max((o.timeout_s * 1000.0) as u64 + 1_000)
                }
                _ => LOCKSTEP_TURN_MS,
            }
        } else {
            cape_negotiation::Config::default().turn_deadline_ms
        },
        ..cape_negotiation::Config::default()
    };
    let negotiator = Negotiator::new(opts.id.clone(), negotiation)?;

    let world = Arc::new(World::new(&fleet.map, fleet.vehicle));
    let seed = fleet.world.seed ^ opts.seed ^ fnv(opts.id.as_str());
    let planned_ahead = {
        let (w, l) = (world.clone(), languages.clone());
        let (from, to) = (spec.start_pose, spec.goal_pose);
        let settings = round_settings(opts.method, seed, 0);
        // Per-map preparation off the async threads (the clearance grid, the cost-to-go
        // fields), so the first plan does not pay for it; and the first plan's candidates
        // from the fleet's start, which the first round takes if it starts there with no
        // one in its way (every vehicle plans at the first step at once). Before the link
        // declares this agent alive, so alive means ready (the simulator starts the clock
        // when every agent is alive).
        tokio::task::spawn_blocking(move || {
            w.prepare();
            l.prepare(&w);
            Arc::new(cape::PlannedAhead::plan(&w, from, to, vec![], &settings))
        })
        .await
        .ok()
    };
    let (tx, rx) = mpsc::channel(INBOUND_CAPACITY);
    let mut link = Link::with_session(session, fleet_id, opts.id.clone(), tx).await?;
    let goal_place = spec.goal_place(&fleet.map);
    let my_goal = Goal {
        pose: spec.goal_pose,
        place: goal_place.map(|p| p.name.clone()),
    };
    let exits = goal_place.is_some_and(|p| p.kind == PlaceKind::Exit);
    let (jobs_tx, jobs_rx) = mpsc::unbounded_channel();

    // Live, the fleet file's roster is who to wait for at the start: a peer on a slow link
    // may be heard from only after this vehicle would have set off (in lockstep the world
    // starts once every agent is alive). Bounded like any unplaced peer.
    let roster: std::collections::BTreeMap<AgentId, u64> = if lockstep {
        std::collections::BTreeMap::new()
    } else {
        fleet
            .agents
            .iter()
            .filter(|a| a.id != opts.id.as_str())
            .filter_map(|a| AgentId::new(&a.id).ok())
            .map(|id| (id, 0))
            .collect()
    };
    let mut agent = Vehicle {
        id: opts.id.clone(),
        fleet: fleet.clone(),
        world,
        languages,
        method: opts.method,
        lockstep,
        negotiator,
        peers: PeerTable::new(),
        pose: spec.start_pose,
        history: VecDeque::new(),
        goal: my_goal,
        exits,
        plan: None,
        expect: None,
        planning: false,
        spoken_with: None,
        queued_round: None,
        deferred_round: None,
        first_by_round: std::collections::HashMap::new(),
        lost_holds: 0,
        cut_off_since: None,
        blocked_by: None,
        unplaced: roster,
        pending: None,
        barrier_since: None,
        announced_at: None,
        announced: None,
        step_poses: std::collections::BTreeMap::new(),
        step_gone: vec![],
        last_step_held: None,
        deferred: vec![],
        heard_from_operator: vec![],
        jobs: jobs_tx,
        pose_seq: SeqCounter::starting_at(0),
        log_seq: SeqCounter::starting_at(0),
        clock_seq: SeqCounter::starting_at(0),
        pinged_at: None,
        started: Instant::now(),
        seed,
        planned_ahead,
        rounds: 0,
        report: AgentReport {
            id: opts.id.to_string(),
            outcome: Outcome::Stopped,
            steps: 0,
            moved: 0,
            guard_holds: 0,
            cut_off_holds: 0,
            negotiations: 0,
            decision_ms: vec![],
            decisions: vec![],
            drops: DropCounts::default(),
            tokens: 0,
        },
        done: false,
    };
    tracing::info!(id = %agent.id, start = ?spec.start_pose, goal = ?spec.goal_pose, method = %opts.method, "agent up");

    // The body's keys before the liveliness token: the simulator ticks once every agent
    // is alive, and a tick sent before this agent listens would wait out a re-announce.
    let sim_wiring = match opts.body {
        BodyKind::Sim => Some(link.sim_wiring().await),
        BodyKind::Kinematic | BodyKind::Robot => None,
    };
    let robot_wiring = match opts.body {
        BodyKind::Robot => {
            let keys = opts
                .robot_keys
                .clone()
                .unwrap_or_else(|| RobotKeys::defaults(link.fleet(), &opts.id));
            tracing::info!(id = %opts.id, pose = %keys.pose, cmd = %keys.cmd, "robot body");
            Some(link.robot_wiring(&keys.pose, &keys.cmd).await)
        }
        _ => None,
    };
    let result = match link.declare_alive().await {
        Err(e) => Err(AgentError::Net(e)),
        Ok(()) => match (sim_wiring, robot_wiring) {
            (Some(Err(e)), _) | (_, Some(Err(e))) => Err(AgentError::Net(e)),
            (Some(Ok((inputs, publisher))), _) => {
                let body = SimBody::new(opts.id.clone(), inputs, publisher);
                agent.drive(body, &link, rx, jobs_rx, shutdown).await
            }
            (None, Some(Ok((fixes, publisher)))) => {
                let mut body = RobotBody::new(
                    opts.id.clone(),
                    fixes,
                    publisher,
                    fleet.world.step_hz,
                    Duration::from_millis(fleet.world.max_pose_age_ms),
                );
                let driven = agent.drive(&mut body, &link, rx, jobs_rx, shutdown).await;
                // However the agent stops, a real robot is left holding, not on its last
                // waypoint command.
                body.stop(agent.report.steps).await;
                driven
            }
            (None, None) => {
                let body = match &opts.clock {
                    Some(clock) => {
                        KinematicBody::on_clock(spec.start_pose, &fleet.vehicle, clock, &spec.id)
                    }
                    None => {
                        KinematicBody::new(spec.start_pose, &fleet.vehicle, fleet.world.step_hz)
                    }
                };
                agent.drive(body, &link, rx, jobs_rx, shutdown).await
            }
        },
    };
    let actions = agent.negotiator.abort(agent.now());
    for a in actions {
        if let Action::Publish(msg) = a {
            if let Err(e) = link.publish_session(&msg).await {
                tracing::debug!(error = %e, "publishing the abort");
            }
        }
    }
    agent.report.drops = link.drops().snapshot();
    agent.report.tokens = agent.languages.tokens();
    link.close().await;
    result.map(|()| agent.report)
}

/// Work that finished on a blocking thread.
enum JobDone {
    Utterance {
        session: SessionId,
        turn: u32,
        text: String,
        backend: cape_protocol::StepBackend,
    },
    Round {
        plan: Box<RoundPlan>,
        session: Option<SessionId>,
        heard: Vec<HeardUtterance>,
        step: u64,
    },
}

/// A completed negotiation round waiting for the planner: session, what was heard, the
/// members in priority order, the round.
type QueuedRound = (Option<SessionId>, Vec<HeardUtterance>, Vec<String>, u32);

/// The agent's state.
struct Vehicle {
    id: AgentId,
    fleet: Arc<Fleet>,
    world: Arc<World>,
    languages: Languages,
    method: Method,
    lockstep: bool,
    negotiator: Negotiator,
    peers: PeerTable,
    pose: Pose,
    history: VecDeque<Pose>,
    goal: Goal,
    exits: bool,
    /// The verified timeline being executed, and the index of the current pose in it.
    plan: Option<(Vec<Pose>, usize)>,
    /// The timeline index the last commanded move goes to.
    expect: Option<usize>,
    /// A CaPE round is being computed.
    planning: bool,
    /// Who wrote my latest utterance, and in which session: it goes into that session's
    /// decision (tokens, fallback), since the round's own steps come later.
    spoken_with: Option<(SessionId, cape_protocol::StepBackend)>,
    /// A negotiation round that completed while another was planning: it runs next.
    queued_round: Option<QueuedRound>,
    /// Lockstep: a round asked for before the step's poses were all in; it starts at the
    /// pose barrier.
    deferred_round: Option<QueuedRound>,
    /// For each peer this vehicle negotiated with: does it go before that peer (the latest
    /// shared round's priority order)?
    first_by_round: std::collections::HashMap<String, bool>,
    /// Steps the guard held the vehicle for a lost peer's grown last pose (in all: a vehicle
    /// edging past a dead one is held, moves, and is held again).
    lost_holds: u32,
    /// Live, as a client: since when its session has had no router (it holds meanwhile).
    cut_off_since: Option<Instant>,
    /// The live peer the guard holds me for although I have the way (it stands in my
    /// path), and for how many steps in a row; reset when I move.
    blocked_by: Option<(String, u32)>,
    /// Peers whose liveliness token is known but whose pose is not, with the step their
    /// token appeared: a vehicle cannot keep clear of a peer it cannot place.
    unplaced: std::collections::BTreeMap<AgentId, u64>,
    /// The step waiting for its motion (lockstep defers it while busy).
    pending: Option<StepStart>,
    /// When the pending step started waiting for the peers' poses.
    barrier_since: Option<Instant>,
    /// When this vehicle last announced its pose, and the pose of the current step.
    announced_at: Option<Instant>,
    announced: Option<cape_protocol::Pose>,
    /// Lockstep: the poses of the step being decided that the negotiator has not seen yet,
    /// this vehicle's own included; they go to it together at the pose barrier.
    step_poses: std::collections::BTreeMap<AgentId, cape_protocol::Pose>,
    /// Lockstep: peers whose liveliness went away, for the negotiator at the barrier.
    step_gone: Vec<AgentId>,
    /// Lockstep: whether the vehicle held in the step just commanded, for the negotiator
    /// at the next barrier.
    last_step_held: Option<bool>,
    /// Lockstep: speech and planning held back until the step's poses are all in.
    deferred: Vec<Action>,
    /// Operator instructions not yet used by a round.
    heard_from_operator: Vec<Spoken>,
    jobs: mpsc::UnboundedSender<JobDone>,
    pose_seq: SeqCounter,
    log_seq: SeqCounter,
    clock_seq: SeqCounter,
    /// Live: when this vehicle last pinged its peers' clocks.
    pinged_at: Option<Instant>,
    started: Instant,
    seed: u64,
    /// The first round's candidates, planned at start (taken by the first round).
    planned_ahead: Option<Arc<cape::PlannedAhead>>,
    rounds: u32,
    report: AgentReport,
    done: bool,
}

impl Vehicle {
    fn now(&self) -> Millis {
        Millis(self.started.elapsed().as_millis() as u64)
    }

    async fn drive<B: Body>(
        &mut self,
        mut body: B,
        link: &Link,
        mut inbound: mpsc::Receiver<Inbound>,
        mut jobs: mpsc::UnboundedReceiver<JobDone>,
        shutdown: impl Future<Output = ()> + Send,
    ) -> Result<(), AgentError> {
        tokio::pin!(shutdown);
        // The first plan: candidate 0 of my own, before anyone is heard (planner-only's
        // one and only plan).
        let first = (None, vec![], vec![self.id.to_string()], 0);
        if self.lockstep {
            // At the first step's pose barrier, like every plan in lockstep.
            self.deferred_round = Some(first);
        } else {
            self.start_round(first.0, first.1, first.2, first.3);
        }
        while !self.done {
            let wake = self.wake_deadline();
            tokio::select! {
                biased;
                () = &mut shutdown => break,
                Some(ev) = inbound.recv() => {
                    self.take_inbound(ev, link).await;
                    // What came in a burst (a step's poses, one Zenoh batch) is taken whole
                    // before the loop re-arms its timers and tries to act: once per burst,
                    // not once per message (bounded, so shutdown stays prompt).
                    for _ in 0..INBOUND_BURST {
                        match inbound.try_recv() {
                            Ok(ev) => self.take_inbound(ev, link).await,
                            Err(_) => break,
                        }
                    }
                }
                Some(done) = jobs.recv() => {
                    let actions = self.on_job(done, link).await;
                    self.run_actions(actions, link).await;
                }
                step = body.next_step(), if self.pending.is_none() => {
                    match step {
                        Ok(s) => self.on_step_start(s, link).await,
                        Err(BodyError::ClockStopped) => break,
                        Err(e) => return Err(AgentError::Body(e)),
                    }
                }
                () = sleep_until(self.started, wake), if wake.is_some() => {
                    let actions = self.negotiator.tick(self.now());
                    self.run_actions(actions, link).await;
                    self.reannounce(link).await;
                    self.ping_clocks(link).await;
                }
            }
            self.try_act(&mut body, link).await?;
        }
        Ok(())
    }

    /// One inbound message: a clock exchange is answered at once, anything else goes
    /// through [`on_inbound`](Self::on_inbound) and its actions are carried out.
    async fn take_inbound(&mut self, ev: Inbound, link: &Link) {
        match ev {
            Inbound::Clock(c) => self.on_clock(c, link).await,
            ev => {
                let actions = self.on_inbound(ev);
                self.run_actions(actions, link).await;
            }
        }
    }

    /// The next time the loop must wake without input: the negotiator's timer, or the end
    /// of the pose barrier.
    fn wake_deadline(&self) -> Option<Millis> {
        let at = |t: Instant| Millis(t.duration_since(self.started).as_millis() as u64);
        // Once the barrier has run out it is no reason to wake: what the agent then waits
        // for (a round, a plan) comes as an event, and a deadline in the past would spin
        // the loop until it does.
        let barrier = self
            .barrier_since
            .map(|t| t + POSE_BARRIER)
            .filter(|end| *end > Instant::now())
            .map(at);
        let announce = match (self.lockstep, self.announced_at) {
            (true, Some(t)) => Some(at(t + self.reannounce_every())),
            _ => None,
        };
        let ping = match (self.lockstep, self.pinged_at) {
            (true, _) => None,
            (false, Some(t)) => Some(at(t + CLOCK_PING)),
            (false, None) => Some(Millis(0)),
        };
        [self.negotiator.next_wakeup(), barrier, announce, ping]
            .into_iter()
            .flatten()
            .min()
    }

    /// Lockstep, when a step lasts (a peer is still deciding, or waits at its pose
    /// barrier): announce this step's pose again, in case the first went out before a peer
    /// listened (one that started late, or whose Zenoh routes were not complete), so no
    /// vehicle waits out its barrier, and the world its deadline, for a pose that was lost.
    async fn reannounce(&mut self, link: &Link) {
        let every = self.reannounce_every();
        let due = self.announced_at.is_some_and(|t| t.elapsed() >= every);
        if !self.lockstep || !due {
            return;
        }
        let Some(last) = &self.announced else { return };
        let mut msg = last.clone();
        msg.seq = self.pose_seq.next_seq();
        if let Err(e) = link.publish_pose(&msg).await {
            tracing::warn!(error = %e, "publishing the pose");
        }
        self.announced_at = Some(Instant::now());
    }

    /// Lockstep: the interval of [`reannounce`](Self::reannounce): short while this vehicle
    /// still waits at its pose barrier, long once it has the step's poses.
    fn reannounce_every(&self) -> Duration {
        match self.pending {
            Some(s) if !self.poses_in(s.step) => REANNOUNCE,
            _ => REANNOUNCE_PAST_BARRIER,
        }
    }

    /// Live: pings every peer's clock, once every [`CLOCK_PING`].
    async fn ping_clocks(&mut self, link: &Link) {
        let due = self.pinged_at.is_none_or(|t| t.elapsed() >= CLOCK_PING);
        if self.lockstep || !due {
            return;
        }
        self.pinged_at = Some(Instant::now());
        let ping = ClockSync::ping(
            self.id.clone(),
            self.clock_seq.next_seq(),
            self.now().0,
            unix_ms(),
        );
        if let Err(e) = link.publish_clock(&ping).await {
            tracing::warn!(error = %e, "publishing a clock ping");
        }
    }

    /// Live: a peer's clock message. An answer to my ping bounds its poses' age; a ping is
    /// answered at once, with my pose clock's reading (a stepped vehicle's ages are in
    /// steps: it neither needs nor gives answers).
    async fn on_clock(&mut self, c: ClockSync, link: &Link) {
        if self.lockstep {
            return;
        }
        let now = self.now().0;
        match &c.echo {
            Some(echo) => {
                if !self
                    .peers
                    .on_clock_answer(&c.id, echo.ping_ms, c.stamp_ms, now)
                {
                    tracing::debug!(peer = %c.id, "clock answer not credible");
                }
            }
            None => {
                let answer =
                    ClockSync::ping(self.id.clone(), self.clock_seq.next_seq(), now, unix_ms())
                        .answering(c.id.clone(), c.ping_ms);
                if let Err(e) = link.publish_clock(&answer).await {
                    tracing::warn!(error = %e, "answering a clock ping");
                }
            }
        }
    }

    /// A peer taken for lost is heard from again (a pose, not only its token). The holds counted
    /// towards taking lost peers where they were last seen start again: that trust is for
    /// peers that stay gone, and a peer whose liveliness only flickered (a router can drop
    /// and restore a token) is moving, not where it was.
    fn peer_revived(&mut self, id: &AgentId) {
        if self.lost_holds > 0 {
            tracing::info!(peer = %id, holds = self.lost_holds, "lost peer back: its holds start again");
        }
        self.lost_holds = 0;
    }

    fn on_inbound(&mut self, ev: Inbound) -> Vec<Action> {
        let now = self.now();
        match ev {
            Inbound::Pose(p) => {
                // Revived: unseen before this pose, seen with it (a late pose of a peer whose
                // token is gone does not count).
                let (lockstep, step) = (self.lockstep, self.report.steps);
                let unseen = |t: &PeerTable| {
                    t.get(p.id.as_str())
                        .is_some_and(|s| s.unseen_since(lockstep, step).is_some())
                };
                let was_unseen = unseen(&self.peers);
                if let Err(why) = self.peers.on_pose(&p, now.0) {
                    tracing::debug!(peer = %p.id, ?why, "pose not taken");
                    return vec![];
                }
                if was_unseen && !unseen(&self.peers) {
                    self.peer_revived(&p.id);
                }
                self.unplaced.remove(&p.id);
                if !self.method.negotiates() {
                    return vec![];
                }
                if self.lockstep {
                    // Judged with the rest of the step's poses, at the barrier.
                    self.step_poses.insert(p.id.clone(), p);
                    return vec![];
                }
                self.negotiator.on_peer_pose(&p, now)
            }
            Inbound::Alive(id) => {
                // Not yet revived: that takes a pose (the ones sent while its token was
                // gone were lost with it).
                self.peers.on_alive(&id);
                if self.peers.get(id.as_str()).is_none() {
                    // Alive but not yet placed: wait for its first pose (bounded).
                    self.unplaced.insert(id, self.report.steps);
                }
                vec![]
            }
            Inbound::Lost(id) => {
                self.peers.on_lost(&id, now.0, self.report.steps);
                // At the exit it left the world; anywhere else (however near the exit: a router
                // can drop a live token for a moment) it is lost, and may still be moving.
                let left = self.at_exit(&id);
                tracing::info!(peer = %id, left, "peer lost");
                if left {
                    self.peers.depart(&id);
                }
                if self.lockstep {
                    // Told to the negotiator with the rest of the step, at the barrier.
                    self.step_gone.push(id);
                    return vec![];
                }
                self.negotiator.on_peer_lost(&id, now)
            }
            Inbound::Session(msg) if self.method.negotiates() => {
                self.negotiator.on_session_message(&msg, now)
            }
            Inbound::Session(_) => vec![],
            // Answered by the loop, which can publish (see `on_clock`).
            Inbound::Clock(_) => vec![],
            Inbound::Say(instr) => {
                tracing::info!(from = %instr.id, text = %instr.text, "instruction received");
                self.heard_from_operator.push(Spoken {
                    speaker: instr.id.to_string(),
                    round: self.rounds,
                    text: instr.text,
                });
                if !self.negotiator.is_negotiating() && !self.planning {
                    let members = vec![self.id.to_string()];
                    self.start_round(None, vec![], members, self.rounds);
                }
                vec![]
            }
        }
    }

    async fn on_job(&mut self, done: JobDone, link: &Link) -> Vec<Action> {
        match done {
            JobDone::Utterance {
                session,
                turn,
                text,
                backend,
            } => {
                self.spoken_with = Some((session.clone(), backend));
                match self
                    .negotiator
                    .submit_utterance(&session, turn, &text, self.now())
                {
                    Ok(actions) => actions,
                    Err(refused) => {
                        tracing::info!(%session, error = %refused.error, "utterance not sent");
                        // The deadline that made it late may have ended the round.
                        refused.actions
                    }
                }
            }
            JobDone::Round {
                plan,
                session,
                heard,
                step,
            } => {
                self.planning = false;
                let queued = self.queued_round.take();
                self.report.decision_ms.push(plan.latency_ms);
                let decision = self.decision(&plan, session, heard, step);
                tracing::info!(
                    id = %self.id,
                    step,
                    selected = plan.report.selected,
                    accepted = plan.report.accepted(),
                    lines = plan.report.lines.len(),
                    steps = plan.timeline.len().saturating_sub(1),
                    instruction = %plan.instruction,
                    "decision"
                );
                if let Err(e) = link.publish_decision(&decision).await {
                    tracing::warn!(error = %e, "publishing the decision");
                }
                self.report.decisions.push(decision);
                self.plan = Some((plan.timeline, 0));
                self.expect = None;
                if let Some((session, heard, members, round)) = queued {
                    self.start_round(session, heard, members, round);
                }
                vec![]
            }
        }
    }

    fn decision(
        &mut self,
        plan: &RoundPlan,
        session: Option<SessionId>,
        heard: Vec<HeardUtterance>,
        step: u64,
    ) -> Decision {
        let inferred = plan
            .inferred
            .iter()
            .filter_map(|g| {
                Some(cape_protocol::InferredGoal {
                    peer: AgentId::new(&g.agent).ok()?,
                    goal: g.goal.as_ref().map(|goal| {
                        goal.place
                            .clone()
                            .unwrap_or_else(|| format!("[{:.0}, {:.0}]", goal.pose.x, goal.pose.y))
                    }),
                    confidence: Some(g.confidence),
                    reason: None,
                })
            })
            .collect();
        Decision {
            v: PROTOCOL_VERSION,
            id: self.id.clone(),
            seq: self.log_seq.next_seq(),
            step: Some(step),
            stamp_ms: None,
            utterances: heard,
            inferred_goals: inferred,
            instruction: plan.instruction.clone(),
            program: plan.program.clone(),
            backend: Backends {
                utterance: self
                    .spoken_with
                    .take()
                    .filter(|(s, _)| Some(s) == session.as_ref())
                    .map(|(_, b)| b),
                ..plan.backends.clone()
            },
            session,
            report: plan.published_report(),
        }
    }

    async fn run_actions(&mut self, actions: Vec<Action>, link: &Link) {
        for action in actions {
            // In lockstep what a member says and plans must be a function of the step's
            // poses: wait for all of them before speaking or planning.
            if self.lockstep
                && matches!(action, Action::Speak(_) | Action::RoundComplete(_))
                && !self.may_speak_or_plan()
            {
                tracing::trace!(id = %self.id, ?action, "deferred to the step's barrier");
                self.deferred.push(action);
                continue;
            }
            match action {
                Action::Publish(msg) => {
                    if let Err(e) = link.publish_session(&msg).await {
                        tracing::warn!(error = %e, "publishing a session message");
                    }
                }
                Action::Speak(req) => self.speak(req),
                Action::RoundComplete(outcome) => self.on_round_complete(outcome),
                Action::SessionAbandoned { session, reason } => {
                    tracing::info!(%session, ?reason, "session abandoned");
                }
                Action::Hold { .. } => {}
                Action::Ignored {
                    session,
                    sender,
                    reason,
                } => tracing::debug!(%session, %sender, ?reason, "session message ignored"),
                other => tracing::debug!(?other, "unhandled negotiation action"),
            }
        }
    }

    fn snapshot(&self, members: Vec<String>, round: u32, utterances: Vec<Spoken>) -> Snapshot {
        Snapshot {
            me: self.id.to_string(),
            my_pose: self.pose,
            my_history: self.history.iter().copied().collect(),
            // Parked at its goal, a vehicle stays there for good (design §3): it heads
            // nowhere, and says so.
            my_goal: (!self.parked()).then(|| self.goal.clone()),
            peers: self
                .peers
                .iter()
                .map(|(id, p)| PeerTrack {
                    id: id.to_string(),
                    pose: p.pose,
                    history: p.history.iter().copied().collect(),
                })
                .collect(),
            members,
            round,
            utterances,
            obstacles: self
                .peers
                .iter()
                .filter(|(id, p)| {
                    let in_my_way = self.blocked_by.as_ref().is_some_and(|(peer, n)| {
                        peer.as_str() == id.as_str() && *n >= BLOCKED_REPLAN_HOLDS
                    });
                    p.unseen() || in_my_way
                })
                .map(|(_, p)| p.pose)
                .collect(),
        }
    }

    fn speak(&mut self, req: SpeakRequest) {
        let members = req.turn_order.iter().map(|m| m.to_string()).collect();
        let utterances = self.spoken(&req.heard, req.round);
        let snap = self.snapshot(members, req.round, utterances);
        let my_path = self
            .plan
            .as_ref()
            .map(|(t, i)| t[(*i).min(t.len() - 1)..].to_vec());
        let (world, langs, tx) = (
            self.world.clone(),
            self.languages.clone(),
            self.jobs.clone(),
        );
        let (session, turn) = (req.session, req.turn);
        let job = move || {
            let (text, backend) = cape::speak(&world, &snap, &langs, my_path);
            tracing::debug!(?backend, %text, "utterance");
            let _ = tx.send(JobDone::Utterance {
                session,
                turn,
                text,
                backend,
            });
        };
        // The turns of a session are a chain, each speaker waiting for the one before: the
        // offline utterance (well under a millisecond) is written here, saving the chain two
        // hand-offs between threads per turn; a model's goes to the blocking pool.
        if self.languages.speaks_offline() {
            job();
        } else {
            tokio::task::spawn_blocking(job);
        }
    }

    /// Utterances as the language steps see them, with any operator instructions first.
    fn spoken(&self, heard: &[HeardUtterance], round: u32) -> Vec<Spoken> {
        self.heard_from_operator
            .iter()
            .cloned()
            .chain(heard.iter().map(|h| Spoken {
                speaker: h.speaker.to_string(),
                round,
                text: h.text.clone(),
            }))
            .collect()
    }

    fn on_round_complete(&mut self, outcome: RoundOutcome) {
        self.report.negotiations += 1;
        self.rounds = outcome.round;
        // The round's go order is the right of way between its members (the guard): the
        // priority order as the members' proposals reordered it, derived from what was said
        // alike on every member, so the guard lets go first whoever the talk let go first.
        let priority: Vec<String> = outcome.priority.iter().map(|m| m.to_string()).collect();
        let cues: Vec<(String, _)> = outcome
            .utterances
            .iter()
            .map(|u| (u.speaker.to_string(), offline::parse_utterance(&u.text)))
            .collect();
        let order = offline::instruction::go_order(&priority, &cues);
        if let Some(my_rank) = order.iter().position(|m| *m == self.id.as_str()) {
            for (rank, m) in order.iter().enumerate() {
                if *m != self.id.as_str() {
                    self.first_by_round.insert(m.clone(), my_rank < rank);
                }
            }
        }
        tracing::info!(
            session = %outcome.session,
            members = ?outcome.priority.iter().map(|m| m.as_str()).collect::<Vec<_>>(),
            skipped = ?outcome.skipped.iter().map(|m| m.as_str()).collect::<Vec<_>>(),
            "round complete"
        );
        let members = outcome.priority.iter().map(|m| m.to_string()).collect();
        self.start_round(
            Some(outcome.session),
            outcome.utterances,
            members,
            outcome.round,
        );
    }

    /// The planner settings of the next round (its seed moves on with every negotiation).
    fn round_settings(&self) -> RoundSettings {
        round_settings(self.method, self.seed, self.report.negotiations)
    }

    /// Starts a CaPE round on a blocking thread.
    fn start_round(
        &mut self,
        session: Option<SessionId>,
        heard: Vec<HeardUtterance>,
        members: Vec<String>,
        round: u32,
    ) {
        if self.planning {
            // One round at a time: a round that completes while the previous one is still
            // planning runs next (the latest wins), so no completed round goes unplanned.
            if session.is_some() {
                self.queued_round = Some((session, heard, members, round));
            }
            return;
        }
        if self.lockstep && !self.may_speak_or_plan() {
            // In lockstep a plan must be a function of the step's poses: start it once they
            // are all in. A negotiated round is not displaced by a replan of my own.
            if session.is_some() || self.deferred_round.as_ref().is_none_or(|d| d.0.is_none()) {
                self.deferred_round = Some((session, heard, members, round));
            }
            return;
        }
        self.planning = true;
        let utterances = self.spoken(&heard, round);
        self.heard_from_operator.clear();
        let snap = self.snapshot(members, round, utterances);
        let settings = RoundSettings {
            ahead: self.planned_ahead.take(),
            ..self.round_settings()
        };
        let (world, langs, tx) = (
            self.world.clone(),
            self.languages.clone(),
            self.jobs.clone(),
        );
        let step = self.report.steps;
        tokio::task::spawn_blocking(move || {
            let plan = cape::plan_round(&world, &snap, &langs, settings);
            let _ = tx.send(JobDone::Round {
                plan: Box::new(plan),
                session,
                heard,
                step,
            });
        });
    }

    /// Is this peer's latest pose at an exit (as arrival is judged: within 1 and 1°)? A
    /// vehicle that leaves announces its pose there before its token goes; one that only
    /// drives past the exit is never exactly on its pose.
    fn at_exit(&self, id: &AgentId) -> bool {
        self.peers.get(id.as_str()).is_some_and(|p| {
            self.fleet.map.exits().any(|pl| {
                pl.pose.distance(&p.pose) < 1.0
                    && cape_planner::geom::angle_diff_deg(pl.pose.theta, p.pose.theta).abs() < 1.0
            })
        })
    }

    /// Forgets the lost peers whose latest pose is at an exit: they left the world. (Checked
    /// each step too: the token can overtake the final pose, which comes late.)
    fn depart_through_exit(&mut self) {
        let gone: Vec<AgentId> = self
            .peers
            .iter()
            .filter(|(_, p)| !p.alive)
            .map(|(id, _)| id.clone())
            .filter(|id| self.at_exit(id))
            .collect();
        for id in gone {
            tracing::info!(peer = %id, "peer left through the exit");
            self.peers.depart(&id);
        }
    }

    /// The known peers my latest rounds let go before me, in id order, as my poses declare
    /// them: the guard's negotiated right of way is what both poses of a pair declare.
    fn yields_to(&self) -> Vec<AgentId> {
        let mut ids: Vec<AgentId> = self
            .first_by_round
            .iter()
            .filter(|(id, me_first)| !**me_first && self.peers.get(id.as_str()).is_some())
            .filter_map(|(id, _)| AgentId::new(id.as_str()).ok())
            .collect();
        ids.sort();
        ids.truncate(cape_protocol::MAX_YIELDS);
        ids
    }

    /// Live, as a client: notes whether the session still has its router. Without it this
    /// vehicle hears no one and no one hears it: its peers soon take it for stopped where
    /// they last saw it (grown by how far it could have gone meanwhile), so it must be.
    async fn check_router(&mut self, link: &Link) {
        let cut_off = link.reaches_router().await == Some(false);
        match (cut_off, self.cut_off_since) {
            (true, None) => {
                tracing::warn!(id = %self.id, "cut off from the router: holding until it is back");
                self.cut_off_since = Some(Instant::now());
            }
            (false, Some(since)) => {
                tracing::info!(id = %self.id, after_ms = since.elapsed().as_millis() as u64, "the router is back");
                self.cut_off_since = None;
            }
            _ => {}
        }
    }

    /// Announces this step's pose.
    async fn announce(&mut self, s: &StepStart, link: &Link) -> cape_protocol::Pose {
        let msg = cape_protocol::Pose::new(
            self.id.clone(),
            self.pose_seq.next_seq(),
            s.pose.x,
            s.pose.y,
            s.pose.theta,
        )
        .at_step(s.step)
        .stamped(unix_ms())
        .parked_for_good(self.parked())
        .yielding_to(self.yields_to());
        if let Err(e) = link.publish_pose(&msg).await {
            tracing::warn!(error = %e, "publishing the pose");
        }
        self.announced_at = Some(Instant::now());
        self.announced = Some(msg.clone());
        msg
    }

    async fn on_step_start(&mut self, s: StepStart, link: &Link) {
        self.report.steps = s.step;
        self.depart_through_exit();
        if !self.lockstep {
            self.check_router(link).await;
        }
        self.pose = s.pose;
        self.history.push_back(s.pose);
        if self.history.len() > crate::peers::HISTORY_LEN {
            self.history.pop_front();
        }
        match s.status {
            Some(VehicleStatus::Exited) => {
                // Its last pose, at the exit, before its token goes: peers that lose it there
                // know it left the world (lost anywhere else, it may still be moving).
                self.announce(&s, link).await;
                self.report.outcome = Outcome::Exited;
                self.done = true;
                return;
            }
            Some(VehicleStatus::Collided) => {
                self.report.outcome = Outcome::Collided;
                self.done = true;
                return;
            }
            _ => {}
        }
        // Where am I on my plan? The body may not have carried out the last move (the
        // simulator held me, or a deadline passed).
        let mut off_plan = false;
        if let Some((timeline, idx)) = &mut self.plan {
            if let Some(e) = self.expect.take() {
                if timeline.get(e).is_some_and(|p| same_pose(p, &s.pose)) {
                    *idx = e;
                }
            }
            off_plan = timeline
                .get(*idx)
                .is_some_and(|h| h.distance(&s.pose) > 1.0);
        }
        if off_plan && !self.planning {
            tracing::info!(id = %self.id, "off the plan; planning again");
            self.plan = None;
            let members = vec![self.id.to_string()];
            self.start_round(None, vec![], members, self.rounds);
        }
        let msg = self.announce(&s, link).await;
        if self.method.negotiates() {
            if self.lockstep {
                self.step_poses.insert(self.id.clone(), msg);
            } else {
                let actions = self.negotiator.on_own_pose(&msg, self.now());
                self.run_actions(actions, link).await;
            }
        }
        self.check_arrival(&s);
        if self.done {
            return;
        }
        self.pending = Some(s);
        self.barrier_since = Some(Instant::now());
    }

    /// True while the agent must not decide its pending step yet.
    fn busy(&self) -> bool {
        let negotiating = self.method.negotiates()
            && (self.negotiator.is_negotiating() || self.negotiator.awaiting_open());
        negotiating || self.planning || self.deferred_round.is_some()
    }

    /// In lockstep: may the agent speak or plan now? Not while a step's poses are still
    /// coming in, so what it says and plans is a function of the step, not of when messages
    /// arrived. Between two steps it may: sessions open only at a barrier, and the opener
    /// holds its step until the round is done, so the next step cannot begin meanwhile and
    /// the agent's view is the last step's, whole.
    fn may_speak_or_plan(&self) -> bool {
        self.pending.is_none_or(|s| self.poses_in(s.step))
    }

    /// In lockstep: have all live peers announced this step's pose (or has the barrier
    /// timed out)?
    fn poses_in(&self, step: u64) -> bool {
        if self
            .barrier_since
            .is_some_and(|t| t.elapsed() >= POSE_BARRIER)
        {
            return true;
        }
        // A peer whose token is known but whose first pose is not: wait for it (a fleet
        // starting together first meets with every pose in).
        if !self.unplaced.is_empty() {
            return false;
        }
        // Peers that announced the step before are stepping with me: wait for them. One
        // that has not (parked and no longer ticked, or a live robot) is not waited for.
        self.peers
            .iter()
            .filter(|(_, p)| p.alive && p.step.is_some_and(|s| s + 1 >= step))
            .all(|(_, p)| p.step.is_some_and(|s| s >= step))
    }

    async fn try_act<B: Body>(&mut self, body: &mut B, link: &Link) -> Result<(), AgentError> {
        let Some(s) = self.pending else {
            return Ok(());
        };
        if self.lockstep && !self.poses_in(s.step) {
            return Ok(());
        }
        // Let the negotiator see the step's poses before deciding (it may open now).
        if self.method.negotiates() {
            let now = self.now();
            let mut actions = std::mem::take(&mut self.deferred);
            if self.lockstep {
                let mut poses = std::mem::take(&mut self.step_poses);
                let gone = std::mem::take(&mut self.step_gone);
                if let Some(own) = poses.remove(&self.id) {
                    let alive = poses
                        .values()
                        .filter(|p| self.peers.get(p.id.as_str()).is_some_and(|t| t.alive));
                    let held = self.last_step_held.take();
                    actions.extend(self.negotiator.on_step_poses(&own, alive, &gone, held, now));
                } else {
                    // Mid-step (a session in progress): the step's poses are already in.
                    for id in &gone {
                        actions.extend(self.negotiator.on_peer_lost(id, now));
                    }
                }
            }
            actions.extend(self.negotiator.tick(now));
            self.run_actions(actions, link).await;
        }
        if let Some((session, heard, members, round)) = self.deferred_round.take() {
            self.start_round(session, heard, members, round);
        }
        if self.busy() && self.lockstep {
            // Negotiation happens between ticks: answer once the round is done.
            tracing::trace!(
                id = %self.id,
                step = s.step,
                negotiating = self.negotiator.is_negotiating(),
                awaiting_open = self.negotiator.awaiting_open(),
                planning = self.planning,
                wake = ?self.negotiator.next_wakeup(),
                now = ?self.now(),
                "step held for the negotiation"
            );
            return Ok(());
        }
        let (motion, moved, guarded) = self.decide(&s);
        self.pending = None;
        self.barrier_since = None;
        body.command(s.step, &motion)
            .await
            .map_err(AgentError::Body)?;
        if moved {
            self.report.moved += 1;
        }
        if guarded {
            self.report.guard_holds += 1;
        }
        if self.lockstep {
            // Counted at the next step's barrier: a cooldown that ends here must not open a
            // session before the next step's poses are in (nor race the next tick).
            self.last_step_held = Some(guarded);
        } else if self.method.negotiates() {
            let actions = self.negotiator.on_execution_step(guarded, self.now());
            self.run_actions(actions, link).await;
        }
        Ok(())
    }

    /// The motion for a step, whether it moves, and whether the guard held it.
    fn decide(&mut self, s: &StepStart) -> (Motion, bool, bool) {
        let hold = |reason: &str| Motion::Hold {
            reason: Some(reason.to_string()),
        };
        if self.parked() {
            // The promise the poses make: a parked vehicle never moves again.
            return (hold("at goal"), false, false);
        }
        if self.cut_off_since.is_some() {
            // What its peers count on once they have lost it (LOST_TRUST_MS).
            self.report.cut_off_holds += 1;
            return (hold("cut off from the router"), false, true);
        }
        if self.busy() {
            return (hold("negotiating"), false, false);
        }
        let Some((timeline, idx)) = &self.plan else {
            return (hold("planning"), false, false);
        };
        let Some(next) = timeline.get(idx + 1).copied() else {
            let at_goal = s.pose.distance(&self.goal.pose) < 1.0;
            if at_goal {
                return (hold("at goal"), false, false);
            }
            // The plan ran out short of the goal (no path was found, or the plan stayed
            // put): look again now and then, as the others move.
            if s.step % REPLAN_STEPS == 0 {
                tracing::info!(id = %self.id, step = s.step, "short of the goal; planning again");
                let members = vec![self.id.to_string()];
                self.start_round(None, vec![], members, self.rounds);
            }
            return (hold("no way to the goal yet"), false, false);
        };
        // The first steps, and while an announced peer has no pose yet: discovery. Bounded,
        // so a token without poses (a foreign node) cannot stop the fleet.
        let step = s.step;
        self.unplaced
            .retain(|_, since| step.saturating_sub(*since) < UNPLACED_WAIT_STEPS);
        if step <= DISCOVERY_STEPS || !self.unplaced.is_empty() {
            return (hold("discovering peers"), false, false);
        }
        if same_pose(&next, &s.pose) {
            // A planned wait: stay, and advance along the timeline.
            if let Some((_, i)) = &mut self.plan {
                *i += 1;
            }
            return (hold("planned wait"), false, false);
        }
        let target = *idx + 1;
        let step_ms = (1000.0 / self.fleet.world.step_hz.max(0.1)) as u64;
        let now = self.now().0;
        let my_step = s.step;
        let lockstep = self.lockstep;
        // Held max_hold_steps for lost peers: one that said it parked is taken where it was
        // (it keeps that promise), and one gone LOST_TRUST_MS for crashed (below), so a
        // vehicle never waits forever for a peer that is gone (§7.9).
        let trust_lost = self.lost_holds >= self.fleet.world.max_hold_steps;
        let max_pose_age_ms = self.fleet.world.max_pose_age_ms;
        let max_latency_ms = self.fleet.world.max_latency_ms;
        let map = &self.fleet.map;
        let my_activity = guard::activity(self.history.iter(), map);
        let me = self.id.as_str();
        // What my pose of this step declared, as my peers read it (not the rounds since).
        let i_yield_to: &[AgentId] = self.announced.as_ref().map_or(&[], |a| &a.yields_to);
        let verdict =
            guard::check_step(&self.fleet.vehicle, &s.pose, &next, &self.peers, |id, p| {
                // How old its latest pose is.
                let seen_age = match (lockstep, p.step) {
                    (true, Some(ps)) => Age::Steps(my_step.saturating_sub(ps) + 1),
                    // Live: since it arrived, plus how late it came (its stamps against
                    // the quickest seen; the clocks' offset cancels), plus the transit delay
                    // every pose may share (`max_latency_ms`, the site's configured bound),
                    // or the bound its clock exchanges measure on its own link (how old the
                    // pose can be on both clocks' readings, whatever their offset),
                    // whichever is less: one slow link's latency bound is not every peer's.
                    // In lockstep a pose without a step (a foreign node's) counts from its
                    // arrival only: its stamps need not follow any clock.
                    _ => Age::live(
                        {
                            let assumed = now.saturating_sub(p.received_ms)
                                + if lockstep { 0 } else { p.lateness_ms }
                                + max_latency_ms;
                            match self.peers.pose_age_ms(id, now) {
                                Some(measured) if !lockstep => assumed.min(measured),
                                _ => assumed,
                            }
                        },
                        step_ms,
                        max_pose_age_ms,
                    ),
                };
                // Lost, or its token back with no pose since (the poses it sent meanwhile
                // were lost with the token), or in lockstep its pose lags the clock (the
                // network lost its poses, or its agent is wedged): unseen since then.
                let unseen = p.unseen_since(lockstep, my_step);
                let lost = unseen.is_some();
                // Live, a peer parked for good is where it said, however late that came.
                let parked = !lost && !lockstep && p.parked;
                // An unseen peer that said it parked keeps its promise: once it has held me
                // max_hold_steps (grown by its age until then), it is where it was.
                let parked_lost = lost && p.parked && trust_lost;
                // Any other unseen peer may still be moving, its link gone, not its wheels (a
                // router can drop live tokens and poses for a moment; measured, about 40 ms
                // in `tests/tests/security.rs`), and so may I, seen from it: each of us keeps
                // clear of everywhere the other could have gone since its last pose, uncapped,
                // until it is heard from. Neither can take the other as standing, for the
                // other may be standing only because my region held it. Unseen LOST_TRUST_MS
                // and held max_hold_steps, it is taken for stopped: an agent that stops leaves
                // its robot holding, and one cut off from its router holds (see
                // LOST_TRUST_MS). Since when it has been unseen, if so:
                let stopped_since = unseen.map(|(since_ms, _)| since_ms).filter(|&since_ms| {
                    !p.parked && trust_lost && now.saturating_sub(since_ms) >= LOST_TRUST_MS
                });
                let crashed = stopped_since.is_some();
                let age = if parked || parked_lost || (crashed && lockstep) {
                    // (In lockstep a vehicle whose agent is silent holds: the world
                    // steps it no further than its last answer.)
                    Age::Steps(1)
                } else if let Some(since_ms) = stopped_since {
                    Age::stopped_by(
                        p.received_ms.saturating_sub(p.lateness_ms + max_latency_ms),
                        since_ms + LOST_TRUST_MS,
                        step_ms,
                    )
                } else if lost && !p.parked {
                    seen_age.untrusted()
                } else {
                    seen_age
                };
                // Live, the two sides see each other's poses at different times (a late link,
                // or just the moment a car starts), so who is moving or standing is not known
                // alike: only the negotiated order and the ids are, and only they decide.
                let (mine_now, theirs_now) = if lockstep {
                    (my_activity, guard::activity(p.history.iter(), map))
                } else {
                    (guard::Activity::Moving, guard::Activity::Moving)
                };
                // The negotiated order is what both poses declare, not what I make of the
                // last round: a round whose end one of us missed gives each a different one.
                let by_round = guard::declared_order(
                    i_yield_to.iter().any(|y| y.as_str() == id),
                    p.yields_to.iter().any(|y| y.as_str() == me),
                );
                // In lockstep a stepped peer decides from its pose of this step, which I
                // must have too to decide alike: without it (it came late, or the network
                // lost it) I cannot tell what it will do, and keep clear of all it can do.
                // (A stepless pose is a foreign node's, which is on no step and runs no
                // guard: taken by its activity, as ever.)
                let decides_alike = !lockstep || p.step.is_none_or(|ps| ps == my_step);
                let mine = if !lost {
                    parked
                        || (decides_alike
                            && guard::right_of_way(mine_now, theirs_now, by_round, me, id))
                } else {
                    parked_lost || crashed
                };
                let rule = if mine {
                    guard::PeerRule::Stays
                } else {
                    guard::PeerRule::Roams
                };
                tracing::trace!(
                    peer = id,
                    ?age,
                    ?rule,
                    x = p.pose.x,
                    y = p.pose.y,
                    "guard rule"
                );
                (age, rule)
            });
        match verdict {
            Ok(()) => {
                self.expect = Some(target);
                self.blocked_by = None;
                (
                    Motion::Waypoint {
                        x: next.x,
                        y: next.y,
                        theta: next.theta,
                    },
                    true,
                    false,
                )
            }
            Err(b) => {
                tracing::info!(id = %self.id, step = s.step, %b, "holding");
                let for_lost = self
                    .peers
                    .get(&b.peer)
                    .is_some_and(|p| p.unseen_since(self.lockstep, s.step).is_some());
                let replans = self.method.replans_around_peers();
                if replans && !for_lost && b.rule == guard::PeerRule::Stays {
                    // I have the way, but the peer stands in it (it waits for me where it
                    // is, or cannot move): after a few steps, plan around it as an obstacle.
                    let holds = match self.blocked_by.take() {
                        Some((peer, n)) if peer == b.peer => n + 1,
                        _ => 1,
                    };
                    self.blocked_by = Some((b.peer.clone(), holds));
                    if holds == BLOCKED_REPLAN_HOLDS && !self.planning {
                        tracing::info!(id = %self.id, peer = %b.peer, "planning around a peer standing in my way");
                        let members = vec![self.id.to_string()];
                        self.start_round(None, vec![], members, self.rounds);
                    }
                }
                if for_lost {
                    self.lost_holds += 1;
                    if replans && self.lost_holds % LOST_REPLAN_HOLDS == 0 && !self.planning {
                        // Plan around the gone peer's last pose rather than wait on it; and
                        // again while still held (the first plan may have been made around
                        // where it was grown to, or the others have moved since).
                        tracing::info!(id = %self.id, peer = %b.peer, "planning around a lost peer");
                        let members = vec![self.id.to_string()];
                        self.start_round(None, vec![], members, self.rounds);
                    }
                }
                (hold(&b.to_string()), false, true)
            }
        }
    }

    /// At the start of a step: has the vehicle reached its goal? One at the exit leaves
    /// the world (the agent stops); a parked one keeps announcing its pose until stopped.
    /// Arrived at a goal that is not the exit: parked for good. From here the vehicle holds
    /// every step, and its poses say so (peers take it exactly where it is).
    fn parked(&self) -> bool {
        self.report.outcome == Outcome::Arrived && !self.exits
    }

    fn check_arrival(&mut self, s: &StepStart) {
        let reached = match s.status {
            Some(VehicleStatus::Arrived) => true,
            _ => {
                s.pose.distance(&self.goal.pose) < 1.0
                    && cape_planner::geom::angle_diff_deg(s.pose.theta, self.goal.pose.theta).abs()
                        < 1.0
            }
        };
        if reached && self.report.outcome == Outcome::Stopped {
            self.report.outcome = if self.exits {
                Outcome::Exited
            } else {
                Outcome::Arrived
            };
            tracing::info!(id = %self.id, step = s.step, outcome = ?self.report.outcome, "goal reached");
        }
        // (A simulated vehicle leaves when the simulator says it has: it reports Exited.)
        if reached && self.exits && s.status.is_none() {
            self.done = true;
        }
    }
}

/// The planner settings of a vehicle's round after `negotiations` negotiations.
fn round_settings(method: Method, seed: u64, negotiations: u32) -> RoundSettings {
    RoundSettings {
        method,
        k: 3,
        seed: seed ^ u64::from(negotiations).wrapping_mul(0x9E37_79B9),
        ahead: None,
    }
}

/// Two poses are the same to a micro-unit and a micro-degree.
fn same_pose(a: &Pose, b: &Pose) -> bool {
    a.distance(b) < 1e-6 && cape_planner::geom::angle_diff_deg(a.theta, b.theta).abs() < 1e-6
}

async fn sleep_until(start: Instant, at: Option<Millis>) {
    match at {
        Some(Millis(ms)) => {
            tokio::time::sleep_until((start + Duration::from_millis(ms)).into()).await
        }
        None => std::future::pending().await,
    }
}

/// This machine's wall clock, Unix milliseconds: the stamp of the poses it announces (a
/// receiver never compares it with its own clock, only with the sender's earlier stamps).
pub(crate) fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// FNV-1a of a string: a stable per-agent seed component.
fn fnv(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}
