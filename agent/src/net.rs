//! The agent's Zenoh wiring: one session, its liveliness token, and the subscriptions that
//! turn fleet traffic into [`Inbound`] events.
//!
//! Everything that arrives is hostile until decoded: a message that is oversized, does not
//! decode, carries an unknown version, breaks a protocol rule, or whose sender id does not
//! match the key it came on is dropped, counted in [`DropCounters`] and logged. Nothing a
//! message contains can stop the agent: decoding happens in Zenoh's callback and only
//! well-formed values reach the agent's loop.

use crate::body::{RobotFix, SimInput};
use cape_protocol::{
    decode, encode, keys, parse_key, AgentId, ClockSync, Decision, DecodeError, FleetId,
    Instruction, Key, KeyKind, SessionId, SessionMsg, Tick, VehicleState,
};
use std::collections::{HashSet, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use tokio::sync::{mpsc, watch};
use zenoh::sample::SampleKind;

/// How many inbound events may wait for the agent's loop before new ones are dropped.
pub const INBOUND_CAPACITY: usize = 4096;

/// A well-formed event from the fleet.
#[derive(Debug, Clone)]
pub enum Inbound {
    /// A peer's pose.
    Pose(cape_protocol::Pose),
    /// A peer's liveliness token appeared.
    Alive(AgentId),
    /// A peer's liveliness token went away.
    Lost(AgentId),
    /// A negotiation session message.
    Session(SessionMsg),
    /// An instruction from a person or an operator to this agent.
    Say(Instruction),
    /// A peer's clock ping, or its answer to one of mine (answers to others are not
    /// delivered).
    Clock(ClockSync),
}

/// Counts of dropped inbound messages, by reason. Shared with the callbacks.
#[derive(Debug, Default)]
pub struct DropCounters {
    /// Bigger than the size limit.
    pub oversized: AtomicU64,
    /// Not valid JSON for the message type.
    pub malformed: AtomicU64,
    /// A protocol version this agent does not speak.
    pub unknown_version: AtomicU64,
    /// Sender id does not match the key's id.
    pub spoofed: AtomicU64,
    /// Well-formed JSON that breaks a protocol rule.
    pub invalid: AtomicU64,
    /// On a key of the fleet this agent does not expect.
    pub unexpected_key: AtomicU64,
    /// Dropped because the agent's loop was too far behind.
    pub overflow: AtomicU64,
}

/// A copy of [`DropCounters`] at one moment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DropCounts {
    /// Bigger than the size limit.
    pub oversized: u64,
    /// Not valid JSON for the message type.
    pub malformed: u64,
    /// A protocol version this agent does not speak.
    pub unknown_version: u64,
    /// Sender id does not match the key's id.
    pub spoofed: u64,
    /// Well-formed JSON that breaks a protocol rule.
    pub invalid: u64,
    /// On a key of the fleet this agent does not expect.
    pub unexpected_key: u64,
    /// Dropped because the agent's loop was too far behind.
    pub overflow: u64,
}

impl DropCounts {
    /// Every drop, whatever the reason.
    pub fn total(&self) -> u64 {
        self.oversized
            + self.malformed
            + self.unknown_version
            + self.spoofed
            + self.invalid
            + self.unexpected_key
            + self.overflow
    }
}

impl DropCounters {
    /// The counts now.
    pub fn snapshot(&self) -> DropCounts {
        let r = |c: &AtomicU64| c.load(Ordering::Relaxed);
        DropCounts {
            oversized: r(&self.oversized),
            malformed: r(&self.malformed),
            unknown_version: r(&self.unknown_version),
            spoofed: r(&self.spoofed),
            invalid: r(&self.invalid),
            unexpected_key: r(&self.unexpected_key),
            overflow: r(&self.overflow),
        }
    }

    fn count(&self, key: &str, err: &DecodeError) {
        let counter = match err {
            DecodeError::Oversized { .. } => &self.oversized,
            DecodeError::Malformed(_) => &self.malformed,
            DecodeError::UnknownVersion(_) => &self.unknown_version,
            DecodeError::SpoofedSender { .. } => &self.spoofed,
            _ => &self.invalid,
        };
        let n = counter.fetch_add(1, Ordering::Relaxed) + 1;
        // The first few of each kind are warnings; a flood goes to debug so it cannot drown
        // the log.
        if n <= 5 {
            tracing::warn!(%key, error = %err, "dropped a message");
        } else {
            tracing::debug!(%key, error = %err, "dropped a message");
        }
    }
}

/// Why the network side could not start.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// Zenoh refused to open a session or declare something; the message says what.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// What this agent puts under its own keys does not come back through the network: an
    /// access-control list denies it its own keys (or reading the fleet's).
    #[error(
        "access check: a put on {key} did not reach a second session of this agent within \
         {waited_ms} ms; the router's access control must let this robot put (and declare \
         liveliness) under cape/{fleet}/agent/{id}/** and cape/{fleet}/session/**, and \
         subscribe to cape/{fleet}/**"
    )]
    AccessDenied {
        /// The key probed.
        key: String,
        /// The fleet.
        fleet: String,
        /// This agent.
        id: String,
        /// How long it waited.
        waited_ms: u128,
    },
}

/// Checks, before an agent starts, that the network lets through what it must put: a
/// second session opened with the same `config` (so with the same credentials, and under the
/// same access-control subject) subscribes to this agent's probe key
/// ([`keys::probe`]), and `session` puts on it until the second session hears it or `within`
/// passes. Meant for client mode, where everything crosses a router that may enforce an
/// access-control list; the router drops denied messages silently, so without this a robot
/// with a wrong ACL would start, announce into the void, and never be seen.
pub async fn check_access(
    session: &zenoh::Session,
    config: zenoh::Config,
    fleet: &FleetId,
    me: &AgentId,
    within: std::time::Duration,
) -> Result<(), NetError> {
    let key = keys::probe(fleet, me);
    let listener = zenoh::open(config).await.map_err(zerr)?;
    let subscriber = listener.declare_subscriber(&key).await.map_err(zerr)?;
    let publisher = session.declare_publisher(key.clone()).await.map_err(zerr)?;
    let started = std::time::Instant::now();
    let mut heard = false;
    while !heard && started.elapsed() < within {
        publisher.put(b"probe".to_vec()).await.map_err(zerr)?;
        heard = matches!(
            tokio::time::timeout(
                std::time::Duration::from_millis(100),
                subscriber.recv_async()
            )
            .await,
            Ok(Ok(_))
        );
    }
    drop(publisher);
    drop(subscriber);
    if let Err(e) = listener.close().await {
        tracing::debug!(error = %e, "closing the access-check session");
    }
    if heard {
        tracing::debug!(ms = started.elapsed().as_millis(), "access check passed");
        Ok(())
    } else {
        Err(NetError::AccessDenied {
            key,
            fleet: fleet.to_string(),
            id: me.to_string(),
            waited_ms: started.elapsed().as_millis(),
        })
    }
}

fn zerr(e: impl std::fmt::Display) -> NetError {
    NetError::Zenoh(e.to_string())
}

/// The agent's Zenoh presence. Dropping it undeclares everything; [`Link::close`] also
/// closes the session.
pub struct Link {
    session: zenoh::Session,
    fleet: FleetId,
    me: AgentId,
    _token: Option<zenoh::liveliness::LivelinessToken>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    pose_pub: zenoh::pubsub::Publisher<'static>,
    log_pub: zenoh::pubsub::Publisher<'static>,
    clock_pub: zenoh::pubsub::Publisher<'static>,
    drops: Arc<DropCounters>,
    /// The session is a client: everything it sends and hears goes through its router.
    client: bool,
}

impl Link {
    /// Opens a session with `config`, declares this agent's liveliness token and subscribes
    /// to the fleet's poses, liveliness, sessions and this agent's `say` key. Events go to
    /// `tx`.
    pub async fn open(
        config: zenoh::Config,
        fleet: FleetId,
        me: AgentId,
        tx: mpsc::Sender<Inbound>,
    ) -> Result<Link, NetError> {
        let session = zenoh::open(config).await.map_err(zerr)?;
        let mut link = Link::with_session(session, fleet, me, tx).await?;
        link.declare_alive().await?;
        Ok(link)
    }

    /// As [`Link::open`], on a session the caller opened, without the liveliness token:
    /// the caller wires the rest (a [`crate::body::SimBody`]'s keys) and then calls
    /// [`declare_alive`](Self::declare_alive).
    pub async fn with_session(
        session: zenoh::Session,
        fleet: FleetId,
        me: AgentId,
        tx: mpsc::Sender<Inbound>,
    ) -> Result<Link, NetError> {
        let drops = Arc::new(DropCounters::default());
        let mut subscribers = Vec::new();
        let heard = HeardKeys::spawn(session.clone());

        // Peers' poses.
        let (f, m, t, d, h) = (
            fleet.clone(),
            me.clone(),
            tx.clone(),
            drops.clone(),
            heard.clone(),
        );
        subscribers.push(
            session
                .declare_subscriber(KeyKind::AgentPose.subscription(&fleet))
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let Some(Key::AgentPose(id)) = parse_key(&f, key) else {
                        d.unexpected_key.fetch_add(1, Ordering::Relaxed);
                        return;
                    };
                    if id == m {
                        return;
                    }
                    let bytes = sample.payload().to_bytes();
                    match decode::<cape_protocol::Pose>(&bytes, Some(id.as_str())) {
                        Ok(p) => {
                            h.peer(&id, key);
                            deliver(&t, &d, Inbound::Pose(p))
                        }
                        Err(e) => d.count(key, &e),
                    }
                })
                .await
                .map_err(zerr)?,
        );

        // Negotiation sessions.
        let (f, t, d, h) = (fleet.clone(), tx.clone(), drops.clone(), heard.clone());
        subscribers.push(
            session
                .declare_subscriber(KeyKind::Session.subscription(&fleet))
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let Some(Key::Session(sid)) = parse_key(&f, key) else {
                        d.unexpected_key.fetch_add(1, Ordering::Relaxed);
                        return;
                    };
                    let bytes = sample.payload().to_bytes();
                    match decode::<SessionMsg>(&bytes, Some(sid.as_str())) {
                        Ok(msg) => {
                            h.session(&sid, key);
                            deliver(&t, &d, Inbound::Session(msg))
                        }
                        Err(e) => d.count(key, &e),
                    }
                })
                .await
                .map_err(zerr)?,
        );

        // Instructions to me.
        let (t, d) = (tx.clone(), drops.clone());
        let say_key = keys::say(&fleet, &me);
        let me_str = me.to_string();
        subscribers.push(
            session
                .declare_subscriber(say_key)
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let bytes = sample.payload().to_bytes();
                    match decode::<Instruction>(&bytes, Some(&me_str)) {
                        Ok(i) => deliver(&t, &d, Inbound::Say(i)),
                        Err(e) => d.count(key, &e),
                    }
                })
                .await
                .map_err(zerr)?,
        );

        let pose_pub = session
            .declare_publisher(keys::pose(&fleet, &me))
            .await
            .map_err(zerr)?;
        let log_pub = session
            .declare_publisher(keys::log(&fleet, &me))
            .await
            .map_err(zerr)?;

        // Peers' clock exchanges: their pings, and their answers to mine.
        let (f, m, t, d) = (fleet.clone(), me.clone(), tx.clone(), drops.clone());
        subscribers.push(
            session
                .declare_subscriber(KeyKind::AgentClock.subscription(&fleet))
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let Some(Key::AgentClock(id)) = parse_key(&f, key) else {
                        d.unexpected_key.fetch_add(1, Ordering::Relaxed);
                        return;
                    };
                    if id == m {
                        return;
                    }
                    let bytes = sample.payload().to_bytes();
                    match decode::<ClockSync>(&bytes, Some(id.as_str())) {
                        Ok(c) if c.echo.as_ref().is_none_or(|e| e.to == m) => {
                            deliver(&t, &d, Inbound::Clock(c))
                        }
                        Ok(_) => {}
                        Err(e) => d.count(key, &e),
                    }
                })
                .await
                .map_err(zerr)?,
        );
        let clock_pub = session
            .declare_publisher(keys::clock(&fleet, &me))
            .await
            .map_err(zerr)?;

        // Others' liveliness (this agent's own token comes with `declare_alive`, once the
        // body is wired too). A peer's token comes before its first pose, so its pose key
        // is declared before the poses flow.
        let (f, m, t, d, h) = (fleet.clone(), me.clone(), tx.clone(), drops.clone(), heard);
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(KeyKind::AgentAlive.subscription(&fleet))
                .history(true)
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let Some(Key::AgentAlive(id)) = parse_key(&f, key) else {
                        d.unexpected_key.fetch_add(1, Ordering::Relaxed);
                        return;
                    };
                    if id == m {
                        return;
                    }
                    let ev = match sample.kind() {
                        SampleKind::Put => {
                            h.peer(&id, &keys::pose(&f, &id));
                            Inbound::Alive(id)
                        }
                        SampleKind::Delete => Inbound::Lost(id),
                    };
                    deliver(&t, &d, ev);
                })
                .await
                .map_err(zerr)?,
        );
        let client = crate::zenoh_config::session_mode(&session) == "client";
        Ok(Link {
            session,
            fleet,
            me,
            client,
            _token: None,
            _subscribers: subscribers,
            pose_pub,
            log_pub,
            clock_pub,
            drops,
        })
    }

    /// Is this client session connected to a router? `None` for a peer or router session,
    /// which cannot tell a cut link from peers that went away.
    pub async fn reaches_router(&self) -> Option<bool> {
        if !self.client {
            return None;
        }
        Some(self.session.info().routers_zid().await.next().is_some())
    }

    /// Declares this agent's liveliness token: the last step of wiring up, since others
    /// (the simulator starts its clock when every agent is alive) take the token to mean
    /// that everything this agent listens on is declared.
    pub async fn declare_alive(&mut self) -> Result<(), NetError> {
        if self._token.is_none() {
            let token = self
                .session
                .liveliness()
                .declare_token(keys::alive(&self.fleet, &self.me))
                .await
                .map_err(zerr)?;
            self._token = Some(token);
        }
        Ok(())
    }

    /// The Zenoh session (for bodies that need their own keys).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The fleet.
    pub fn fleet(&self) -> &FleetId {
        &self.fleet
    }

    /// The drop counters.
    pub fn drops(&self) -> &Arc<DropCounters> {
        &self.drops
    }

    /// Announces this agent's pose.
    pub async fn publish_pose(&self, pose: &cape_protocol::Pose) -> Result<(), NetError> {
        self.pose_pub.put(encode(pose)).await.map_err(zerr)
    }

    /// Publishes a clock ping or answer on this agent's clock key.
    pub async fn publish_clock(&self, msg: &ClockSync) -> Result<(), NetError> {
        self.clock_pub.put(encode(msg)).await.map_err(zerr)
    }

    /// Publishes a decision on this agent's log key.
    pub async fn publish_decision(&self, decision: &Decision) -> Result<(), NetError> {
        self.log_pub.put(encode(decision)).await.map_err(zerr)
    }

    /// Publishes a session message on its session's key.
    pub async fn publish_session(&self, msg: &SessionMsg) -> Result<(), NetError> {
        let key = keys::session(&self.fleet, msg.session());
        self.session.put(key, encode(msg)).await.map_err(zerr)
    }

    /// Subscribes to the simulator's clock and this vehicle's true state, and declares the
    /// command publisher: the wiring of a [`crate::body::SimBody`].
    pub async fn sim_wiring(
        &mut self,
    ) -> Result<(mpsc::Receiver<SimInput>, zenoh::pubsub::Publisher<'static>), NetError> {
        let (tx, rx) = mpsc::channel(INBOUND_CAPACITY);
        let d = self.drops.clone();
        let t = tx.clone();
        self._subscribers.push(
            self.session
                .declare_subscriber(keys::sim_clock(&self.fleet))
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let bytes = sample.payload().to_bytes();
                    match decode::<Tick>(&bytes, None) {
                        Ok(tick) => deliver(&t, &d, SimInput::Tick(tick)),
                        Err(e) => d.count(key, &e),
                    }
                })
                .await
                .map_err(zerr)?,
        );
        let d = self.drops.clone();
        let me = self.me.to_string();
        self._subscribers.push(
            self.session
                .declare_subscriber(keys::sim_state(&self.fleet, &self.me))
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let bytes = sample.payload().to_bytes();
                    match decode::<VehicleState>(&bytes, Some(&me)) {
                        Ok(s) => deliver(&tx, &d, SimInput::State(s)),
                        Err(e) => d.count(key, &e),
                    }
                })
                .await
                .map_err(zerr)?,
        );
        let cmd = self
            .session
            .declare_publisher(keys::sim_cmd(&self.fleet, &self.me))
            .await
            .map_err(zerr)?;
        Ok((rx, cmd))
    }

    /// Subscribes to a real robot's pose on `pose_key` and declares the publisher of its
    /// commands on `cmd_key`: the wiring of a [`crate::body::RobotBody`]. Only the latest
    /// pose matters, so it is kept in a watch channel (nothing queues behind a slow loop).
    pub async fn robot_wiring(
        &mut self,
        pose_key: &str,
        cmd_key: &str,
    ) -> Result<
        (
            watch::Receiver<Option<RobotFix>>,
            zenoh::pubsub::Publisher<'static>,
        ),
        NetError,
    > {
        let (tx, rx) = watch::channel(None);
        let d = self.drops.clone();
        self._subscribers.push(
            self.session
                .declare_subscriber(pose_key.to_string())
                .callback(move |sample| {
                    if sample.kind() != SampleKind::Put {
                        return;
                    }
                    let key = sample.key_expr().as_str();
                    let bytes = sample.payload().to_bytes();
                    match cape_protocol::decode_robot_pose(&bytes) {
                        Ok(pose) => {
                            tx.send_replace(Some(RobotFix {
                                pose,
                                received: std::time::Instant::now(),
                            }));
                        }
                        Err(e) => d.count(key, &e),
                    }
                })
                .await
                .map_err(zerr)?,
        );
        let cmd = self
            .session
            .declare_publisher(cmd_key.to_string())
            .await
            .map_err(zerr)?;
        Ok((rx, cmd))
    }

    /// Closes the session (undeclaring the liveliness token first, so peers see this agent
    /// go at once).
    pub async fn close(self) {
        let Link {
            session, _token, ..
        } = self;
        if let Some(token) = _token {
            if let Err(e) = token.undeclare().await {
                tracing::debug!(error = %e, "undeclaring the liveliness token");
            }
        }
        if let Err(e) = session.close().await {
            tracing::debug!(error = %e, "closing the Zenoh session");
        }
    }
}

/// How many peers' pose keys a session declares (a fleet beyond this still works: the rest
/// are routed without a cached route).
const MAX_DECLARED_PEER_KEYS: usize = 256;

/// How many of the latest negotiation sessions' keys stay declared.
const DECLARED_SESSION_KEYS: usize = 8;

/// Declares to Zenoh the keys this session keeps hearing on: peers' pose keys and the keys
/// of the latest negotiation sessions.
///
/// Why: a client's subscriptions are wildcards (`…/agent/*/pose`), and Zenoh caches a route
/// only for a key it has a resource for, so without this every sample that arrives is
/// matched against every subscription of the session, thousands of times a step in a large
/// fleet. A declared key expression is such a resource. Zenoh's callbacks cannot declare
/// (they run inside its routing), so they queue the key for a task that does. Both sides
/// are bounded; a key not declared is routed as before, only more slowly.
#[derive(Clone)]
struct HeardKeys {
    queue: mpsc::Sender<HeardKey>,
    peers: Arc<std::sync::Mutex<HashSet<AgentId>>>,
    sessions: Arc<std::sync::Mutex<VecDeque<SessionId>>>,
}

enum HeardKey {
    Peer(String),
    Session(String),
}

impl HeardKeys {
    fn spawn(session: zenoh::Session) -> HeardKeys {
        let (queue, mut rx) = mpsc::channel::<HeardKey>(64);
        tokio::spawn(async move {
            // Held until the task ends: dropping a declared key expression keeps it
            // declared, so evicted session keys are undeclared explicitly.
            let mut peers: Vec<zenoh::key_expr::KeyExpr<'static>> = vec![];
            let mut sessions: VecDeque<zenoh::key_expr::KeyExpr<'static>> = VecDeque::new();
            while let Some(key) = rx.recv().await {
                match key {
                    HeardKey::Peer(k) => match session.declare_keyexpr(k).await {
                        Ok(ke) => peers.push(ke),
                        Err(e) => tracing::debug!(error = %e, "declaring a peer's key"),
                    },
                    HeardKey::Session(k) => match session.declare_keyexpr(k).await {
                        Ok(ke) => {
                            sessions.push_back(ke);
                            if sessions.len() > DECLARED_SESSION_KEYS {
                                if let Some(old) = sessions.pop_front() {
                                    let _ = session.undeclare(old).await;
                                }
                            }
                        }
                        Err(e) => tracing::debug!(error = %e, "declaring a session's key"),
                    },
                }
            }
        });
        HeardKeys {
            queue,
            peers: Arc::default(),
            sessions: Arc::default(),
        }
    }

    /// A pose arrived from `id` on `key`: queued the first time.
    fn peer(&self, id: &AgentId, key: &str) {
        let mut peers = self.peers.lock().unwrap_or_else(|e| e.into_inner());
        if peers.len() < MAX_DECLARED_PEER_KEYS
            && !peers.contains(id)
            && self.queue.try_send(HeardKey::Peer(key.to_string())).is_ok()
        {
            peers.insert(id.clone());
        }
    }

    /// A session message arrived on `key`: queued the first time of a recent session.
    fn session(&self, sid: &SessionId, key: &str) {
        let mut sessions = self.sessions.lock().unwrap_or_else(|e| e.into_inner());
        if !sessions.contains(sid)
            && self
                .queue
                .try_send(HeardKey::Session(key.to_string()))
                .is_ok()
        {
            sessions.push_back(sid.clone());
            if sessions.len() > DECLARED_SESSION_KEYS {
                sessions.pop_front();
            }
        }
    }
}

/// Hands one message to the agent's loop. A full queue is an overflow (the loop is too far
/// behind and the message is lost); a closed one means the loop has ended and the agent is
/// shutting down, so nothing that could still be used is lost and nothing is counted.
fn deliver<T>(tx: &mpsc::Sender<T>, drops: &DropCounters, msg: T) {
    match tx.try_send(msg) {
        Ok(()) => {}
        Err(mpsc::error::TrySendError::Full(_)) => {
            drops.overflow.fetch_add(1, Ordering::Relaxed);
        }
        Err(mpsc::error::TrySendError::Closed(_)) => {
            tracing::trace!("a message arrived after the agent's loop ended");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_queue_counts_an_overflow_and_a_closed_one_does_not() {
        let drops = DropCounters::default();
        let (tx, rx) = mpsc::channel(1);
        deliver(&tx, &drops, 1_u8);
        deliver(&tx, &drops, 2_u8);
        assert_eq!(
            drops.snapshot().overflow,
            1,
            "the second message found the queue full"
        );
        drop(rx);
        deliver(&tx, &drops, 3_u8);
        assert_eq!(
            drops.snapshot().total(),
            1,
            "a message after the loop ended is not a drop"
        );
    }
}
