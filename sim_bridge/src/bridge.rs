//! The simulator's Zenoh bridge: the step clock, the true states, the agents' commands, and
//! what the simulator records (poses, decisions, liveliness). The world's rules are in
//! [`crate::world`]; this module only moves messages and keeps time.
//!
//! # Lockstep (the default)
//! For step `k` (steps executed so far):
//! 1. publish every vehicle's [`VehicleState`] with `step: k`, then [`Tick`] `{step: k,
//!    deadline_ms}`;
//! 2. wait until every *awaited* vehicle (active, agent responsive) has sent a valid
//!    [`Command`] for step `k`, or the deadline passes (the vehicle holds, a *miss*), or its
//!    liveliness token goes away (it holds from then on and is no longer awaited). While
//!    waiting, the states and the tick are re-published every [`ClockOptions::reannounce`],
//!    so an agent that subscribed late (or lost a message) still gets them; agents ignore a
//!    tick they have already seen;
//! 3. apply every action with the world (motion model, swept contacts, arrival), record the
//!    trace line, and go on with `k + 1` until the episode ends.
//!
//! An agent that misses [`ClockOptions::silent_after`] deadlines in a row is *silent*: it is
//! no longer waited for (its vehicle holds, outcome `crashed`) until it sends a command again.
//! So neither a crashed nor a silent agent can hang the simulator: every wait is bounded by
//! the deadline, and an episode by `max_steps` deadlines at worst.
//!
//! # Real time
//! Ticks go out every `1 / step_hz` seconds whatever the agents do. A vehicle moves with the
//! newest valid command for the current step; a command for the previous step that arrived
//! after that tick's window (late) applies to this tick instead. Same physics.
//!
//! # Commands
//! A command for the current step is validated by [`SimWorld::check_motion`]: not finite, or
//! longer than `max_step × 1.001`, and the vehicle holds for that step (counted as
//! rejected). One for an earlier step is late and dropped (counted); one for a later step is
//! rejected. A second command for a step already answered is dropped (counted). Every
//! message is decoded with [`cape_protocol::decode`]: oversized, malformed, other-version,
//! invalid or spoofed ones are dropped and counted by reason, as are messages from agents
//! not in the fleet.

use crate::record::{MessageCounts, Recording, TraceLine, TraceVehicle};
use crate::world::{Action, Hold, Rejection, SimWorld};
use cape_planner::geom::Pose as GeomPose;
use cape_protocol::{
    decode, encode, keys, parse_key, AgentId, Command, Decision, DecodeError, FleetId, Key,
    KeyKind, Message, Pose, SeqCounter, Tick, VehicleState, PROTOCOL_VERSION,
};
use std::collections::{BTreeMap, BTreeSet};
use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot};
use zenoh::sample::SampleKind;

/// The simulator's sender id on every message it publishes.
pub const SIM_ID: &str = "sim";

/// How many inbound events may queue before new ones are dropped (counted as overflow).
pub const EVENT_CAPACITY: usize = 1 << 16;

/// How the clock runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClockMode {
    /// Wait for every awaited agent's command (or the deadline) before each step.
    Lockstep,
    /// Tick at this many steps per second regardless of agents.
    Realtime {
        /// Steps per second.
        step_hz: f64,
    },
}

/// Clock parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockOptions {
    /// Lockstep or real time.
    pub mode: ClockMode,
    /// Lockstep: the longest wait for a command, from the tick (the `deadline_ms` of every
    /// tick). Default 5 s.
    pub deadline: Duration,
    /// Lockstep: an agent that misses this many deadlines in a row is no longer waited for
    /// until it answers again. Default 3.
    pub silent_after: u32,
    /// Lockstep: while waiting, states and the tick are re-published this often.
    pub reannounce: Duration,
}

impl Default for ClockOptions {
    fn default() -> Self {
        ClockOptions {
            mode: ClockMode::Lockstep,
            deadline: Duration::from_millis(5000),
            silent_after: 3,
            reannounce: Duration::from_millis(250),
        }
    }
}

impl ClockOptions {
    fn tick_period(&self) -> Duration {
        match self.mode {
            ClockMode::Lockstep => self.deadline,
            ClockMode::Realtime { step_hz } => {
                Duration::from_secs_f64(1.0 / step_hz.clamp(0.01, 1000.0))
            }
        }
    }
}

/// What the bridge tells its caller after each step (for the terminal's status line).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Steps executed.
    pub step: u64,
    /// The step limit.
    pub max_steps: u64,
    /// Vehicles done (arrived, exited, collided, or agent gone).
    pub done: usize,
    /// Vehicles in all.
    pub vehicles: usize,
    /// Distinct negotiation sessions so far.
    pub negotiations: u64,
    /// Collisions so far.
    pub collisions: usize,
}

/// Why the bridge failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BridgeError {
    /// Zenoh refused to declare something; the message says what.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// Not every agent's liveliness token appeared in time.
    #[error("waited {waited_s:.1} s for the agents; never saw {}: is `cape-agent` running and connected?", missing.join(", "))]
    AgentsMissing {
        /// The agents not seen.
        missing: Vec<String>,
        /// How long the bridge waited, seconds.
        waited_s: f64,
    },
    /// Stopped from outside before the episode started.
    #[error("interrupted")]
    Interrupted,
}

fn zerr(e: impl std::fmt::Display) -> BridgeError {
    BridgeError::Zenoh(e.to_string())
}

/// An inbound event, decoded.
#[derive(Debug)]
enum Event {
    Command(Command, Instant),
    Pose(Pose),
    Decision(Box<Decision>),
    Alive(AgentId),
    Lost(AgentId),
}

#[derive(Debug, Default)]
struct Drops {
    oversized: AtomicU64,
    malformed: AtomicU64,
    unknown_version: AtomicU64,
    spoofed: AtomicU64,
    invalid: AtomicU64,
    unknown_agent: AtomicU64,
    overflow: AtomicU64,
}

impl Drops {
    fn count(&self, key: &str, err: &DecodeError) {
        let c = match err {
            DecodeError::Oversized { .. } => &self.oversized,
            DecodeError::Malformed(_) => &self.malformed,
            DecodeError::UnknownVersion(_) => &self.unknown_version,
            DecodeError::SpoofedSender { .. } => &self.spoofed,
            _ => &self.invalid,
        };
        let n = c.fetch_add(1, Ordering::Relaxed) + 1;
        if n <= 5 {
            tracing::warn!(%key, error = %err, "dropped a message");
        } else {
            tracing::debug!(%key, error = %err, "dropped a message");
        }
    }

    fn write_counts(&self, into: &mut MessageCounts) {
        let r = |c: &AtomicU64| c.load(Ordering::Relaxed);
        into.oversized = r(&self.oversized);
        into.malformed = r(&self.malformed);
        into.unknown_version = r(&self.unknown_version);
        into.spoofed = r(&self.spoofed);
        into.invalid = r(&self.invalid);
        into.unknown_agent = r(&self.unknown_agent);
        into.overflow = r(&self.overflow);
    }
}

/// The simulator's presence on Zenoh for one episode: subscriptions to commands, poses,
/// decisions and liveliness, and publishers for the clock and every vehicle's state.
/// Declare it before the agents start, so nothing they say is missed.
pub struct Bridge {
    fleet: FleetId,
    me: AgentId,
    vehicles: BTreeSet<AgentId>,
    events: mpsc::Receiver<Event>,
    decoder: DecisionDecoder,
    drops: Arc<Drops>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// Declared key expressions of the keys it hears on (see [`Bridge::open`]).
    _heard_keys: Vec<zenoh::key_expr::KeyExpr<'static>>,
    clock: zenoh::pubsub::Publisher<'static>,
    states: BTreeMap<AgentId, zenoh::pubsub::Publisher<'static>>,
    clock_seq: SeqCounter,
    state_seq: BTreeMap<AgentId, SeqCounter>,
    alive: BTreeSet<AgentId>,
    ever_lost: BTreeSet<AgentId>,
    decisions: Vec<Decision>,
    announced: BTreeMap<AgentId, Pose>,
    negotiations: BTreeSet<String>,
}

impl Bridge {
    /// Declares the bridge on `session` for `vehicles` of `fleet`.
    pub async fn open(
        session: &zenoh::Session,
        fleet: FleetId,
        vehicles: impl IntoIterator<Item = AgentId>,
    ) -> Result<Bridge, BridgeError> {
        let vehicles: BTreeSet<AgentId> = vehicles.into_iter().collect();
        let me = AgentId::new(SIM_ID).map_err(zerr)?;
        let (tx, rx) = mpsc::channel(EVENT_CAPACITY);
        let drops = Arc::new(Drops::default());
        let mut subscribers = Vec::new();

        // Commands.
        let (f, t, d, vs) = (fleet.clone(), tx.clone(), drops.clone(), vehicles.clone());
        subscribers.push(
            session
                .declare_subscriber(KeyKind::SimCmd.subscription(&fleet))
                .callback(move |sample| {
                    let at = Instant::now();
                    let key = sample.key_expr().as_str();
                    let Some(Key::SimCmd(id)) = parse_key(&f, key) else {
                        d.invalid.fetch_add(1, Ordering::Relaxed);
                        return;
                    };
                    if !vs.contains(&id) {
                        d.unknown_agent.fetch_add(1, Ordering::Relaxed);
                        return;
                    }
                    match decode::<Command>(&sample.payload().to_bytes(), Some(id.as_str())) {
                        Ok(c) => send(&t, &d, Event::Command(c, at)),
                        Err(e) => d.count(key, &e),
                    }
                })
                .await
                .map_err(zerr)?,
        );

        // Poses, for the trace.
        let (f, t, d, vs) = (fleet.clone(), tx.clone(), drops.clone(), vehicles.clone());
        subscribers.push(
            session
                .declare_subscriber(KeyKind::AgentPose.subscription(&fleet))
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let Some(Key::AgentPose(id)) = parse_key(&f, key) else {
                        d.invalid.fetch_add(1, Ordering::Relaxed);
                        return;
                    };
                    if !vs.contains(&id) {
                        d.unknown_agent.fetch_add(1, Ordering::Relaxed);
                        return;
                    }
                    match decode::<Pose>(&sample.payload().to_bytes(), Some(id.as_str())) {
                        Ok(p) => send(&t, &d, Event::Pose(p)),
                        Err(e) => d.count(key, &e),
                    }
                })
                .await
                .map_err(zerr)?,
        );

        // Decisions, for decisions.jsonl and the metrics: decoded by their own task (see
        // `DecisionDecoder`), not on Zenoh's receive thread.
        let decoder = DecisionDecoder::spawn(fleet.clone(), tx.clone(), drops.clone());
        let (f, raw, d, vs) = (
            fleet.clone(),
            decoder.raw.clone(),
            drops.clone(),
            vehicles.clone(),
        );
        subscribers.push(
            session
                .declare_subscriber(KeyKind::AgentLog.subscription(&fleet))
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let Some(Key::AgentLog(id)) = parse_key(&f, key) else {
                        d.invalid.fetch_add(1, Ordering::Relaxed);
                        return;
                    };
                    if !vs.contains(&id) {
                        d.unknown_agent.fetch_add(1, Ordering::Relaxed);
                        return;
                    }
                    // Oversized ones are not copied (the queue holds at most its limit each).
                    let (len, limit) = (sample.payload().len(), <Decision as Message>::MAX_BYTES);
                    if len > limit {
                        d.count(key, &DecodeError::Oversized { len, limit });
                        return;
                    }
                    let bytes = sample.payload().to_bytes().into_owned();
                    if raw.try_send(LogBytes::Decision(id, bytes)).is_err() {
                        d.overflow.fetch_add(1, Ordering::Relaxed);
                    }
                })
                .await
                .map_err(zerr)?,
        );

        // Liveliness, with history: tokens declared before this subscriber count too.
        let (f, t, d, vs) = (fleet.clone(), tx.clone(), drops.clone(), vehicles.clone());
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(KeyKind::AgentAlive.subscription(&fleet))
                .history(true)
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let Some(Key::AgentAlive(id)) = parse_key(&f, key) else {
                        d.invalid.fetch_add(1, Ordering::Relaxed);
                        return;
                    };
                    if !vs.contains(&id) {
                        d.unknown_agent.fetch_add(1, Ordering::Relaxed);
                        return;
                    }
                    let ev = match sample.kind() {
                        SampleKind::Put => Event::Alive(id),
                        SampleKind::Delete => Event::Lost(id),
                    };
                    send(&t, &d, ev);
                })
                .await
                .map_err(zerr)?,
        );

        let clock = session
            .declare_publisher(keys::sim_clock(&fleet))
            .await
            .map_err(zerr)?;
        // Every vehicle's keys the simulator hears on, declared: Zenoh caches a route only
        // for a key it has a resource for (the subscriptions are wildcards), so without
        // these each command, pose and decision would be matched against every
        // subscription as it arrives.
        let mut heard_keys = Vec::new();
        for v in &vehicles {
            for key in [
                keys::sim_cmd(&fleet, v),
                keys::pose(&fleet, v),
                keys::log(&fleet, v),
            ] {
                heard_keys.push(session.declare_keyexpr(key).await.map_err(zerr)?);
            }
        }
        let mut states = BTreeMap::new();
        for v in &vehicles {
            states.insert(
                v.clone(),
                session
                    .declare_publisher(keys::sim_state(&fleet, v))
                    .await
                    .map_err(zerr)?,
            );
        }
        Ok(Bridge {
            fleet,
            me,
            state_seq: vehicles
                .iter()
                .map(|v| (v.clone(), SeqCounter::default()))
                .collect(),
            vehicles,
            events: rx,
            decoder,
            drops,
            _subscribers: subscribers,
            _heard_keys: heard_keys,
            clock,
            states,
            clock_seq: SeqCounter::default(),
            alive: BTreeSet::new(),
            ever_lost: BTreeSet::new(),
            decisions: Vec::new(),
            announced: BTreeMap::new(),
            negotiations: BTreeSet::new(),
        })
    }

    /// The fleet this bridge serves.
    pub fn fleet(&self) -> &FleetId {
        &self.fleet
    }

    /// The agents whose liveliness tokens are present now.
    pub fn alive(&self) -> &BTreeSet<AgentId> {
        &self.alive
    }

    /// Waits until every vehicle's agent has declared its liveliness token, at most
    /// `timeout`; `shutdown` interrupts.
    pub async fn wait_for_agents(
        &mut self,
        timeout: Duration,
        shutdown: impl Future<Output = ()>,
    ) -> Result<(), BridgeError> {
        let start = Instant::now();
        let until = tokio::time::Instant::now() + timeout;
        tokio::pin!(shutdown);
        while self.alive.len() < self.vehicles.len() {
            tokio::select! {
                biased;
                _ = &mut shutdown => return Err(BridgeError::Interrupted),
                ev = self.events.recv() => match ev {
                    Some(ev) => self.note(ev),
                    None => break,
                },
                _ = tokio::time::sleep_until(until) => break,
            }
        }
        if self.alive.len() < self.vehicles.len() {
            return Err(BridgeError::AgentsMissing {
                missing: self
                    .vehicles
                    .difference(&self.alive)
                    .map(|a| a.to_string())
                    .collect(),
                waited_s: start.elapsed().as_secs_f64(),
            });
        }
        tracing::info!(
            agents = self.alive.len(),
            ms = start.elapsed().as_millis() as u64,
            "every agent is alive"
        );
        Ok(())
    }

    /// Takes in an event that is not a command.
    fn note(&mut self, ev: Event) {
        match ev {
            Event::Alive(id) => {
                tracing::debug!(agent = %id, "alive");
                self.alive.insert(id);
            }
            Event::Lost(id) => {
                // (Expected when a vehicle has left through the exit: its agent ends.)
                tracing::info!(agent = %id, "liveliness lost");
                self.alive.remove(&id);
                self.ever_lost.insert(id);
            }
            Event::Pose(p) => {
                let newer = self.announced.get(&p.id).is_none_or(|old| p.seq > old.seq);
                if newer {
                    self.announced.insert(p.id.clone(), p);
                }
            }
            Event::Decision(d) => {
                if let Some(s) = &d.session {
                    self.negotiations.insert(s.to_string());
                }
                self.decisions.push(*d);
            }
            Event::Command(..) => {}
        }
    }

    async fn publish_states(&mut self, world: &SimWorld) {
        for v in world.vehicles() {
            let (Some(publisher), Some(seq)) =
                (self.states.get(&v.id), self.state_seq.get_mut(&v.id))
            else {
                continue;
            };
            let msg = VehicleState {
                v: PROTOCOL_VERSION,
                id: self.me.clone(),
                seq: seq.next_seq(),
                vehicle: v.id.clone(),
                step: world.step(),
                x: v.pose.x,
                y: v.pose.y,
                theta: v.pose.theta,
                status: v.status(),
            };
            if let Err(e) = publisher.put(encode(&msg)).await {
                tracing::warn!(vehicle = %v.id, error = %e, "cannot publish a state");
            }
        }
    }

    async fn publish_tick(&mut self, step: u64, deadline: Duration) {
        let tick = Tick {
            v: PROTOCOL_VERSION,
            id: self.me.clone(),
            seq: self.clock_seq.next_seq(),
            step,
            deadline_ms: deadline.as_millis() as u64,
        };
        if let Err(e) = self.clock.put(encode(&tick)).await {
            tracing::warn!(error = %e, "cannot publish the tick");
        }
    }

    /// Runs the episode on `world` to its end (or until `shutdown`, which aborts it), calling
    /// `progress` after every step. Returns what was recorded; the world holds the outcome.
    pub async fn run(
        &mut self,
        world: &mut SimWorld,
        clock: &ClockOptions,
        mut progress: impl FnMut(&Progress),
        shutdown: impl Future<Output = ()>,
    ) -> Recording {
        tokio::pin!(shutdown);
        let mut rec = Recording::default();
        let started = Instant::now();
        // Agents that went away before the first tick hold from the start.
        for v in self.vehicles.clone() {
            if !self.alive.contains(&v) {
                world.set_unresponsive(v.as_str(), true);
            }
        }
        let period = clock.tick_period();
        let realtime = matches!(clock.mode, ClockMode::Realtime { .. });
        let mut misses: BTreeMap<AgentId, u32> = BTreeMap::new();
        let mut silent: BTreeSet<AgentId> = BTreeSet::new();
        let mut last_holds: BTreeMap<AgentId, Hold> = BTreeMap::new();
        let mut last_collisions = Vec::new();
        // Real time: vehicles with no command applied at the previous tick.
        let mut missed_prev: BTreeSet<AgentId> = BTreeSet::new();
        let mut next_tick = tokio::time::Instant::now();
        let mut aborted = false;

        while world.end().is_none() {
            let k = world.step();
            if realtime {
                tokio::select! {
                    biased;
                    _ = &mut shutdown => { aborted = true; break; }
                    _ = tokio::time::sleep_until(next_tick) => {}
                }
            }
            let publish_at = Instant::now();
            self.publish_states(world).await;
            self.publish_tick(k, period).await;
            let tick_at = Instant::now();
            tracing::trace!(
                step = k,
                publish_ms = (tick_at - publish_at).as_secs_f64() * 1000.0,
                "tick out"
            );
            let window_end = tokio::time::Instant::now() + period;
            next_tick = window_end;
            let mut reannounce_at = tokio::time::Instant::now() + clock.reannounce;
            // The action of each vehicle that answered, with the step it answered for.
            let mut actions: BTreeMap<AgentId, (u64, Action)> = BTreeMap::new();
            loop {
                if !realtime
                    && world
                        .vehicles()
                        .iter()
                        .all(|v| !world.awaits(v.id.as_str()) || actions.contains_key(&v.id))
                {
                    break;
                }
                tokio::select! {
                    biased;
                    _ = &mut shutdown => { aborted = true; break; }
                    ev = self.events.recv() => {
                        let Some(ev) = ev else { break };
                        match ev {
                            Event::Command(cmd, at) => {
                                self.on_command(
                                    world, &mut rec, &mut actions, &mut silent, &missed_prev,
                                    realtime, cmd, at, tick_at,
                                );
                            }
                            Event::Lost(id) => {
                                self.note(Event::Lost(id.clone()));
                                world.set_unresponsive(id.as_str(), true);
                            }
                            Event::Alive(id) => {
                                self.note(Event::Alive(id.clone()));
                                world.set_unresponsive(id.as_str(), silent.contains(&id));
                            }
                            other => self.note(other),
                        }
                    }
                    _ = tokio::time::sleep_until(window_end) => break,
                    _ = tokio::time::sleep_until(reannounce_at), if !realtime => {
                        self.publish_states(world).await;
                        self.publish_tick(k, period).await;
                        reannounce_at += clock.reannounce;
                    }
                }
            }
            if aborted {
                break;
            }
            tracing::trace!(
                step = k,
                wait_ms = tick_at.elapsed().as_secs_f64() * 1000.0,
                "commands in"
            );
            // Silence: deadlines missed in a row (lockstep only: in real time nobody is
            // waited for).
            missed_prev.clear();
            for v in world.vehicles() {
                if !v.is_active() {
                    continue;
                }
                if actions.contains_key(&v.id) {
                    misses.remove(&v.id);
                } else {
                    missed_prev.insert(v.id.clone());
                    if !realtime && !v.unresponsive {
                        let n = misses.entry(v.id.clone()).or_insert(0);
                        *n += 1;
                        tracing::debug!(vehicle = %v.id, step = k, misses = *n, "no command before the deadline");
                        if *n >= clock.silent_after {
                            silent.insert(v.id.clone());
                        }
                    }
                }
            }
            let answered: BTreeSet<AgentId> = actions.keys().cloned().collect();
            rec.trace.push(self.trace_line(
                world,
                &last_holds,
                std::mem::take(&mut last_collisions),
                &answered,
            ));
            let actions: BTreeMap<AgentId, Action> =
                actions.into_iter().map(|(id, (_, a))| (id, a)).collect();
            let report = world.apply(&actions);
            // A vehicle that just missed its last allowed deadline held for that (a miss);
            // from the next step on it is unresponsive.
            for id in &silent {
                if world.set_unresponsive(id.as_str(), true) {
                    tracing::warn!(vehicle = %id, "agent silent: no longer waited for");
                }
            }
            last_holds = report.holds;
            last_collisions = report.collisions;
            for c in &last_collisions {
                tracing::warn!(step = c.step, a = %c.a, b = %c.b, "collision");
            }
            progress(&Progress {
                step: world.step(),
                max_steps: world.max_steps(),
                done: world.vehicles().iter().filter(|v| v.is_done()).count(),
                vehicles: world.vehicles().len(),
                negotiations: self.negotiations.len() as u64,
                collisions: world.collisions().len(),
            });
        }
        if aborted {
            world.abort();
        }
        // The final states, so agents see their vehicle's end, and the last trace line.
        self.publish_states(world).await;
        rec.trace
            .push(self.trace_line(world, &last_holds, last_collisions, &BTreeSet::new()));
        // Decisions that are already on their way.
        self.decoder.flush().await;
        while let Ok(ev) = self.events.try_recv() {
            if !matches!(ev, Event::Command(..)) {
                self.note(ev);
            }
        }
        rec.wall_ms = started.elapsed().as_secs_f64() * 1000.0;
        rec.decisions = std::mem::take(&mut self.decisions);
        rec.lost = self.ever_lost.iter().map(|a| a.to_string()).collect();
        self.drops.write_counts(&mut rec.messages);
        rec
    }

    #[allow(clippy::too_many_arguments)]
    fn on_command(
        &mut self,
        world: &mut SimWorld,
        rec: &mut Recording,
        actions: &mut BTreeMap<AgentId, (u64, Action)>,
        silent: &mut BTreeSet<AgentId>,
        missed_prev: &BTreeSet<AgentId>,
        realtime: bool,
        cmd: Command,
        at: Instant,
        tick_at: Instant,
    ) {
        let k = world.step();
        let id = cmd.id.clone();
        // Any command is a sign of life: a silent agent is waited for again.
        if silent.remove(&id) && self.alive.contains(&id) {
            tracing::info!(vehicle = %id, "agent answering again");
            world.set_unresponsive(id.as_str(), false);
        }
        let late_ok = realtime && cmd.step + 1 == k && missed_prev.contains(&id);
        if cmd.step < k && !late_ok {
            rec.messages.late_commands += 1;
            return;
        }
        if let Some((answered_for, _)) = actions.get(&id) {
            // Real time: a command for this step replaces a late one for the previous step.
            if !(realtime && *answered_for < cmd.step) {
                rec.messages.duplicate_commands += 1;
                return;
            }
        }
        if !world.vehicle(id.as_str()).is_some_and(|v| v.is_active()) {
            return;
        }
        let expected = if late_ok { cmd.step } else { k };
        let action = match world.check_motion(id.as_str(), cmd.step, &cmd.motion, expected) {
            Ok(a) => a,
            Err(Rejection::NotActive(_)) => return,
            Err(e) => {
                tracing::warn!(vehicle = %id, step = k, reason = %e, "command rejected");
                rec.messages.rejected_commands += 1;
                world.count_rejected(id.as_str());
                Action::Hold(Hold::Rejected {
                    reason: e.to_string(),
                })
            }
        };
        if cmd.step == k {
            let ms = at.saturating_duration_since(tick_at).as_secs_f64() * 1000.0;
            rec.answers.entry(id.to_string()).or_default().add(ms);
        }
        actions.insert(id, (cmd.step, action));
    }

    fn trace_line(
        &self,
        world: &SimWorld,
        holds: &BTreeMap<AgentId, Hold>,
        collisions: Vec<crate::world::Collision>,
        answered: &BTreeSet<AgentId>,
    ) -> TraceLine {
        let k = world.step();
        TraceLine {
            step: k,
            vehicles: world
                .vehicles()
                .iter()
                .map(|v| TraceVehicle {
                    id: v.id.to_string(),
                    x: v.pose.x,
                    y: v.pose.y,
                    theta: v.pose.theta,
                    status: v.status(),
                    hold: holds.get(&v.id).map(Hold::describe),
                    // Only for vehicles that answered this step: their agents announce
                    // before they command, so this does not depend on timing.
                    announced: if answered.contains(&v.id) {
                        self.announced
                            .get(&v.id)
                            .filter(|p| p.step == Some(k))
                            .map(|p| {
                                let g = GeomPose::new(p.x, p.y, p.theta);
                                [g.x, g.y, g.theta]
                            })
                    } else {
                        None
                    },
                })
                .collect(),
            collisions,
        }
    }
}

/// How many decision logs may wait for their decoder before new ones are dropped (counted
/// as overflow): a fleet publishes one a round per vehicle, so this is many steps' worth,
/// and it bounds what a flood of large payloads can hold.
const DECISION_QUEUE: usize = 1024;

/// What the decision subscriber hands its decoder.
enum LogBytes {
    /// A decision log's payload, from the key of this vehicle.
    Decision(AgentId, Vec<u8>),
    /// Answer once everything sent before has been decoded.
    Flush(oneshot::Sender<()>),
}

/// Decodes the agents' decision logs on a task of its own.
///
/// A decision is by far the largest message (kilobytes of waypoints, 6 KB on average in a
/// 24-car run). Decoded in the subscriber's callback, it held up Zenoh's receive thread:
/// the command its agent sent right after it, and every other link that thread serves (in
/// one process, the receive threads are shared by every session). Decoded here, it costs
/// the same, off that path. Order is kept: decisions reach the events in the order they
/// arrived.
struct DecisionDecoder {
    raw: mpsc::Sender<LogBytes>,
}

impl DecisionDecoder {
    fn spawn(fleet: FleetId, events: mpsc::Sender<Event>, drops: Arc<Drops>) -> DecisionDecoder {
        let (raw, mut rx) = mpsc::channel::<LogBytes>(DECISION_QUEUE);
        tokio::spawn(async move {
            while let Some(item) = rx.recv().await {
                match item {
                    LogBytes::Decision(id, bytes) => {
                        match decode::<Decision>(&bytes, Some(id.as_str())) {
                            Ok(x) => send(&events, &drops, Event::Decision(Box::new(x))),
                            Err(e) => drops.count(&keys::log(&fleet, &id), &e),
                        }
                    }
                    LogBytes::Flush(done) => {
                        let _ = done.send(());
                    }
                }
            }
        });
        DecisionDecoder { raw }
    }

    /// Waits until every decision received so far is among the events (bounded: a decoder
    /// that is gone or stuck is not waited for).
    async fn flush(&self) {
        let (done, wait) = oneshot::channel();
        if self.raw.send(LogBytes::Flush(done)).await.is_ok() {
            let _ = tokio::time::timeout(Duration::from_secs(5), wait).await;
        }
    }
}

fn send(tx: &mpsc::Sender<Event>, drops: &Drops, ev: Event) {
    if tx.try_send(ev).is_err() {
        drops.overflow.fetch_add(1, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decision_bytes(id: &str, seq: u64) -> Vec<u8> {
        format!(
            r#"{{"v":1,"id":"{id}","seq":{seq},"step":{seq},"session":null,"utterances":[],"inferred_goals":[],"instruction":"","program":"select_path(0, \"{id}\")","backend":{{}},"report":{{"candidates":[]}}}}"#
        )
        .into_bytes()
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn decisions_come_decoded_in_order_and_a_flush_waits_for_them_all() {
        let fleet = FleetId::new("test").expect("fleet id");
        let (tx, mut events) = mpsc::channel(EVENT_CAPACITY);
        let drops = Arc::new(Drops::default());
        let decoder = DecisionDecoder::spawn(fleet, tx, drops.clone());
        let car = AgentId::new("car_1").expect("id");
        for seq in 0..300 {
            let raw = match seq % 100 {
                // Hostile ones among them: not JSON, and a decision claiming another sender.
                7 => b"{not json".to_vec(),
                8 => decision_bytes("car_2", seq),
                _ => decision_bytes("car_1", seq),
            };
            // All on car_1's key.
            decoder
                .raw
                .send(LogBytes::Decision(car.clone(), raw))
                .await
                .expect("decoder running");
        }
        decoder.flush().await;
        // Everything sent before the flush is among the events already: nothing in flight.
        let mut seqs = vec![];
        while let Ok(ev) = events.try_recv() {
            match ev {
                Event::Decision(d) => {
                    assert_eq!(d.id, car);
                    seqs.push(d.seq);
                }
                _ => panic!("only decisions were sent"),
            }
        }
        let expected: Vec<u64> = (0..300).filter(|s| s % 100 != 7 && s % 100 != 8).collect();
        assert_eq!(seqs, expected, "every good decision, in the order it came");
        assert_eq!(drops.malformed.load(Ordering::Relaxed), 3);
        assert_eq!(drops.spoofed.load(Ordering::Relaxed), 3);
    }
}
