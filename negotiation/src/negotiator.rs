//! The sans-IO negotiation state machine of one agent.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use cape_protocol::{
    AgentId, CloseReason, HeardUtterance, Pose, SeqCounter, SessionClose, SessionId, SessionMsg,
    SessionOpen, Utterance, MAX_TEXT_BYTES, PROTOCOL_VERSION,
};

use crate::action::{
    AbandonReason, Action, IgnoreReason, Refused, RoundOutcome, SpeakRequest, SubmitError,
};
use crate::config::{Config, ConfigError};
use crate::rules;
use crate::time::Millis;

/// How many ended session ids are remembered, to ignore their late traffic.
const ENDED_MEMORY: usize = 1024;

/// The negotiation state machine of one agent (design §7). See the [crate docs](crate) for
/// the rules and their invariants.
///
/// Every input takes the caller's clock reading `now` and returns the [`Action`]s to carry
/// out, in order. Nothing happens between inputs: call [`tick`](Self::tick) at
/// [`next_wakeup`](Self::next_wakeup) (or earlier) so deadlines fire.
#[derive(Debug, Clone)]
pub struct Negotiator {
    /// This agent.
    me: AgentId,
    /// Parameters.
    cfg: Config,
    /// `seq` of this agent's session messages.
    seq: SeqCounter,
    /// Latest clock reading seen; readings never go backwards.
    now: Millis,
    /// This agent's latest pose.
    own: Option<Pose>,
    /// Latest pose of each live peer.
    peers: BTreeMap<AgentId, Pose>,
    /// Peers whose liveliness was lost and that have not announced a pose since.
    lost: BTreeSet<AgentId>,
    /// What this agent remembers of each peer it negotiated with.
    pairs: BTreeMap<AgentId, Pair>,
    /// Consecutive execution steps this agent held (liveness, design §7.9).
    hold_streak: u32,
    /// The session this agent is in: at most one (design §7.4).
    session: Option<Session>,
    /// Since when this agent has been triggered (continuously, while idle).
    triggered_since: Option<Millis>,
    /// When this agent opens if it stays triggered (settle delay, plus the grace when it
    /// is not an expected opener).
    open_at: Option<Millis>,
    /// Sessions of others that are running: their members are busy.
    observed: BTreeMap<SessionId, Observed>,
    /// Sessions that ended (completed, superseded, closed): their traffic is ignored.
    ended: Ended,
}

/// What an agent remembers about one peer.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Pair {
    /// Execution steps left before the two may open a new session.
    cooldown: u32,
    /// Priority round of the last completed session shared with the peer.
    round: u32,
    /// Completed sessions shared with the peer.
    sessions: u32,
}

/// This agent's current session.
#[derive(Debug, Clone)]
struct Session {
    /// The open that fixed it.
    open: SessionOpen,
    /// Index of the turn now running; `turn_order.len()` when done.
    turn: usize,
    /// When the running turn started (its deadline is `turn_started + turn_ms`).
    turn_started: Millis,
    /// Utterances heard, by turn.
    heard: BTreeMap<u32, HeardUtterance>,
    /// Turns that passed in silence.
    skipped: BTreeSet<u32>,
    /// Members that vanished or left: their turns are skipped at once.
    gone: BTreeSet<AgentId>,
    /// Whether this agent was asked to speak already.
    asked: bool,
    /// This agent's priority round among the members before the session.
    base_round: u32,
}

/// A running session of others.
#[derive(Debug, Clone)]
struct Observed {
    open: SessionOpen,
    /// After this the session is over whatever was heard: (members + 1) × turn deadline.
    expires: Millis,
}

/// A bounded memory of ended session ids.
#[derive(Debug, Clone, Default)]
struct Ended {
    order: VecDeque<SessionId>,
    set: BTreeSet<SessionId>,
}

impl Ended {
    fn insert(&mut self, id: SessionId) {
        if self.set.insert(id.clone()) {
            self.order.push_back(id);
            if self.order.len() > ENDED_MEMORY {
                if let Some(old) = self.order.pop_front() {
                    self.set.remove(&old);
                }
            }
        }
    }

    fn contains(&self, id: &SessionId) -> bool {
        self.set.contains(id)
    }
}

impl Negotiator {
    /// A negotiator for agent `me`, idle, knowing no peer.
    pub fn new(me: AgentId, cfg: Config) -> Result<Self, ConfigError> {
        cfg.validate()?;
        Ok(Negotiator {
            me,
            cfg,
            seq: SeqCounter::default(),
            now: Millis::ZERO,
            own: None,
            peers: BTreeMap::new(),
            lost: BTreeSet::new(),
            pairs: BTreeMap::new(),
            hold_streak: 0,
            session: None,
            triggered_since: None,
            open_at: None,
            observed: BTreeMap::new(),
            ended: Ended::default(),
        })
    }

    /// Numbers this agent's session messages from `seq` on (e.g. to continue after a
    /// restart).
    pub fn with_seq_start(mut self, seq: u64) -> Self {
        self.seq = SeqCounter::starting_at(seq);
        self
    }

    // ----------------------------------------------------------------------------------
    // Queries

    /// This agent's id.
    pub fn id(&self) -> &AgentId {
        &self.me
    }

    /// The parameters.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The open of the session this agent is in, if any.
    pub fn session(&self) -> Option<&SessionOpen> {
        self.session.as_ref().map(|s| &s.open)
    }

    /// True while this agent is in a session (and so holds position).
    pub fn is_negotiating(&self) -> bool {
        self.session.is_some()
    }

    /// True while this agent is not in a session but is triggered: it will open one (or
    /// expects a peer's open) once the settle delay or the open grace passes. A vehicle
    /// holds meanwhile, so it does not move away from the negotiation it is about to join.
    pub fn awaiting_open(&self) -> bool {
        self.session.is_none() && self.open_at.is_some()
    }

    /// Execution steps left before this agent may open a session with `peer` (0 = none).
    pub fn cooldown_with(&self, peer: &AgentId) -> u32 {
        self.pairs.get(peer).map_or(0, |p| p.cooldown)
    }

    /// Priority round of the last completed session this agent shared with `peer`.
    pub fn round_with(&self, peer: &AgentId) -> u32 {
        self.pairs.get(peer).map_or(0, |p| p.round)
    }

    /// Completed sessions this agent shared with `peer`.
    pub fn sessions_with(&self, peer: &AgentId) -> u32 {
        self.pairs.get(peer).map_or(0, |p| p.sessions)
    }

    /// Consecutive execution steps this agent has held.
    pub fn hold_streak(&self) -> u32 {
        self.hold_streak
    }

    /// When the caller should call [`tick`](Self::tick) next: the running turn's deadline,
    /// the end of the open grace, or the expiry of a session of others. `None` when only a
    /// new input can change anything.
    pub fn next_wakeup(&self) -> Option<Millis> {
        let mut wake: Option<Millis> = None;
        let mut consider = |t: Millis| wake = Some(wake.map_or(t, |w| w.min(t)));
        if let Some(s) = &self.session {
            if s.turn < s.open.turn_order.len() {
                consider(s.turn_started + s.open.turn_ms);
            }
        } else if let Some(at) = self.open_at {
            consider(at);
        }
        for o in self.observed.values() {
            consider(o.expires);
        }
        wake
    }

    // ----------------------------------------------------------------------------------
    // Inputs

    /// This agent's own pose (every step, or at `pose_hz`).
    pub fn on_own_pose(&mut self, pose: &Pose, now: Millis) -> Vec<Action> {
        let now = self.clock(now);
        self.own = Some(pose.clone());
        self.poll(now)
    }

    /// A peer's pose, as decoded from `cape/<fleet>/agent/<id>/pose`. A pose of this agent
    /// itself is taken as [`on_own_pose`](Self::on_own_pose).
    pub fn on_peer_pose(&mut self, pose: &Pose, now: Millis) -> Vec<Action> {
        if pose.id == self.me {
            return self.on_own_pose(pose, now);
        }
        let now = self.clock(now);
        self.lost.remove(&pose.id);
        self.peers.insert(pose.id.clone(), pose.clone());
        self.poll(now)
    }

    /// A whole execution step at once (lockstep): this agent's own pose, its peers' poses,
    /// the peers whose liveliness went away since the last step, and whether this vehicle
    /// held in the step before (what [`on_execution_step`](Self::on_execution_step) is told
    /// otherwise; `None` when no step passed). The trigger is judged once, on all of them,
    /// so when a session opens and who is in it depends on the step and not on the order
    /// the messages arrived in, nor on when the previous step's command went out.
    pub fn on_step_poses<'a>(
        &mut self,
        own: &Pose,
        peers: impl IntoIterator<Item = &'a Pose>,
        gone: impl IntoIterator<Item = &'a AgentId>,
        last_step_held: Option<bool>,
        now: Millis,
    ) -> Vec<Action> {
        let now = self.clock(now);
        if let Some(held) = last_step_held {
            self.count_step(held);
        }
        self.own = Some(own.clone());
        for p in peers {
            if p.id != self.me {
                self.lost.remove(&p.id);
                self.peers.insert(p.id.clone(), p.clone());
            }
        }
        for peer in gone {
            self.forget(peer);
        }
        self.poll(now)
    }

    /// A peer's liveliness token went away: forget its pose and skip its turns.
    pub fn on_peer_lost(&mut self, peer: &AgentId, now: Millis) -> Vec<Action> {
        let now = self.clock(now);
        self.forget(peer);
        self.poll(now)
    }

    fn forget(&mut self, peer: &AgentId) {
        if *peer != self.me {
            self.peers.remove(peer);
            self.lost.insert(peer.clone());
            if let Some(s) = &mut self.session {
                if s.open.members.binary_search(peer).is_ok() {
                    s.gone.insert(peer.clone());
                }
            }
        }
    }

    /// A message decoded from `cape/<fleet>/session/*` (any session: the negotiator also
    /// watches sessions it is not in, to know who is busy). This agent's own messages, if
    /// the transport echoes them, are ignored.
    pub fn on_session_message(&mut self, msg: &SessionMsg, now: Millis) -> Vec<Action> {
        let now = self.clock(now);
        let mut actions = Vec::new();
        if *cape_protocol::Message::sender(msg) != self.me {
            match msg {
                SessionMsg::Open(o) => self.on_open(o, now, &mut actions),
                SessionMsg::Utterance(u) => self.on_utterance(u, now, &mut actions),
                SessionMsg::Close(c) => self.on_close(c, now, &mut actions),
                // A later minor revision's message kinds: nothing to do.
                _ => {}
            }
        }
        self.poll_into(now, &mut actions);
        actions
    }

    /// This agent's utterance for the turn it was asked to speak in: `session` and `turn`
    /// are those of the [`SpeakRequest`], so an answer that arrives after its session ended
    /// can never be sent into another one.
    ///
    /// Text longer than [`MAX_TEXT_BYTES`] is cut at a character boundary. Deadlines are
    /// processed first, so an utterance after this agent's deadline is refused with
    /// [`SubmitError::Late`] (or `NotInSession`, when the deadline ended the round) and
    /// nothing is sent; what processing the deadlines produced comes back in the
    /// [`Refused`], never lost.
    pub fn submit_utterance(
        &mut self,
        session: &SessionId,
        turn: u32,
        text: &str,
        now: Millis,
    ) -> Result<Vec<Action>, Refused> {
        let now = self.clock(now);
        let mut actions = self.poll(now);
        let me = self.me.clone();
        let judged = match self.session.as_mut().filter(|s| s.open.session == *session) {
            None => Err(SubmitError::NotInSession {
                session: session.clone(),
            }),
            Some(s) => match s.open.turn_of(&me) {
                None => Err(SubmitError::NotInSession {
                    session: session.clone(),
                }),
                Some(mine) => {
                    let current = u32::try_from(s.turn).unwrap_or(u32::MAX);
                    if turn != mine || current < mine {
                        Err(SubmitError::NotYourTurn { current, mine })
                    } else if current > mine || s.heard.contains_key(&mine) {
                        Err(SubmitError::Late { mine })
                    } else {
                        Ok((s, mine))
                    }
                }
            },
        };
        let (s, mine) = match judged {
            Ok(v) => v,
            Err(error) => return Err(Refused { error, actions }),
        };
        let mut text = text.to_owned();
        if text.len() > MAX_TEXT_BYTES {
            let mut cut = MAX_TEXT_BYTES;
            while !text.is_char_boundary(cut) {
                cut -= 1;
            }
            text.truncate(cut);
        }
        let u = Utterance {
            v: PROTOCOL_VERSION,
            id: me.clone(),
            seq: self.seq.next_seq(),
            session: s.open.session.clone(),
            turn: mine,
            text: text.clone(),
        };
        s.heard.insert(
            mine,
            HeardUtterance {
                turn: mine,
                speaker: me,
                text,
            },
        );
        s.turn += 1;
        s.turn_started = now;
        actions.push(Action::Publish(SessionMsg::Utterance(u)));
        self.poll_into(now, &mut actions);
        Ok(actions)
    }

    /// One execution step has passed; `held` is true when the vehicle did not advance
    /// along its path (it waited, negotiated or the runtime guard stopped it). Counts the
    /// cooldowns down and the hold streak up.
    pub fn on_execution_step(&mut self, held: bool, now: Millis) -> Vec<Action> {
        let now = self.clock(now);
        self.count_step(held);
        self.poll(now)
    }

    fn count_step(&mut self, held: bool) {
        for p in self.pairs.values_mut() {
            p.cooldown = p.cooldown.saturating_sub(1);
        }
        self.hold_streak = if held {
            self.hold_streak.saturating_add(1)
        } else {
            0
        };
    }

    /// Lets time pass: fires turn deadlines, the open grace and session expiries.
    pub fn tick(&mut self, now: Millis) -> Vec<Action> {
        let now = self.clock(now);
        self.poll(now)
    }

    /// Leaves the current session (shutdown, error): the others skip this agent's turns.
    pub fn abort(&mut self, now: Millis) -> Vec<Action> {
        let now = self.clock(now);
        let mut actions = Vec::new();
        if let Some(s) = self.session.take() {
            actions.push(Action::Publish(self.close(
                &s.open.session,
                CloseReason::Aborted,
                None,
            )));
            actions.push(Action::SessionAbandoned {
                session: s.open.session.clone(),
                reason: AbandonReason::Aborted,
            });
            // The others carry on: their members stay busy until the session's bound.
            let left = s.open.turn_order.len().saturating_sub(s.turn) as u64;
            let expires = now + s.open.turn_ms.saturating_mul(left + 1);
            self.observed.insert(
                s.open.session.clone(),
                Observed {
                    open: s.open,
                    expires,
                },
            );
        }
        actions
    }

    // ----------------------------------------------------------------------------------
    // Internals

    fn clock(&mut self, now: Millis) -> Millis {
        self.now = self.now.max(now);
        self.now
    }

    fn poll(&mut self, now: Millis) -> Vec<Action> {
        let mut actions = Vec::new();
        self.poll_into(now, &mut actions);
        actions
    }

    fn poll_into(&mut self, now: Millis, actions: &mut Vec<Action>) {
        let expired: Vec<SessionId> = self
            .observed
            .iter()
            .filter(|(_, o)| o.expires <= now)
            .map(|(id, _)| id.clone())
            .collect();
        for id in expired {
            self.observed.remove(&id);
            self.ended.insert(id);
        }
        if self.session.is_some() {
            self.advance(now, actions);
        }
        if self.session.is_none() {
            self.maybe_open(now, actions);
        }
    }

    /// The highest priority round this agent shared with any of `members`.
    fn base_round(&self, members: &[AgentId]) -> u32 {
        members
            .iter()
            .filter(|m| **m != self.me)
            .map(|m| self.round_with(m))
            .max()
            .unwrap_or(0)
    }

    fn is_busy_elsewhere(&self, id: &AgentId) -> bool {
        self.observed
            .values()
            .any(|o| o.open.members.binary_search(id).is_ok())
    }

    /// The trigger (design §7.2) and the opener rule ([`rules::opens_now`]).
    fn maybe_open(&mut self, now: Millis, actions: &mut Vec<Action>) {
        self.open_at = None;
        let Some(own) = &self.own else {
            self.triggered_since = None;
            return;
        };
        let r = self.cfg.trigger_radius;
        let mut positions: BTreeMap<AgentId, (f64, f64)> = BTreeMap::new();
        positions.insert(self.me.clone(), (own.x, own.y));
        let mut trigger: Vec<&AgentId> = Vec::new();
        for (id, p) in &self.peers {
            if self.lost.contains(id) || self.is_busy_elsewhere(id) {
                continue;
            }
            positions.insert(id.clone(), (p.x, p.y));
            if own.distance(p) <= r && self.cooldown_with(id) == 0 {
                trigger.push(id);
            }
        }
        if trigger.is_empty() {
            self.triggered_since = None;
            return;
        }
        let starving = self.cfg.max_hold_steps > 0 && self.hold_streak >= self.cfg.max_hold_steps;
        let since = *self.triggered_since.get_or_insert(now);
        let mut open_at = since + self.cfg.settle_ms;
        // A stepped peer whose pose is of an earlier step than mine is not stepping with me
        // (parked, and no longer ticked): it opens at no barrier of mine, so it is not waited
        // for as the opener. Every member sees the same steps, so all agree.
        let may_open = |id: &AgentId| match (own.step, self.peers.get(id).and_then(|p| p.step)) {
            (Some(mine), Some(theirs)) => theirs >= mine,
            _ => true,
        };
        let an_opener_may_come = trigger.iter().any(|id| may_open(id));
        if !starving && !rules::opens_now(&self.me, trigger.iter().copied()) && an_opener_may_come {
            open_at = open_at + self.cfg.open_grace_ms;
        }
        if now < open_at {
            self.open_at = Some(open_at);
            return;
        }
        let members = rules::group(&self.me, &positions, r, self.cfg.max_members);
        let base = self.base_round(&members);
        let round = if starving {
            base.saturating_add(1)
        } else {
            base
        };
        let step = own.step;
        // A session id must be unique over time: without a step, the trigger instant is
        // the pose's stamp, or this agent's clock.
        let stamp_ms = match (own.step, own.stamp_ms) {
            // A stepped pose names the instant: the id is then the same on every run.
            (Some(_), _) => None,
            (None, None) => Some(now.0),
            (None, stamp) => stamp,
        };
        let mut open = SessionOpen::new(
            self.me.clone(),
            self.seq.peek(),
            round,
            members,
            step,
            stamp_ms,
            self.cfg.turn_deadline_ms,
        );
        if self.ended.contains(&open.session) {
            // The same group at the same step and round just ended (superseded, or
            // completed with no cooldown): retry once the step or stamp moves on.
            return;
        }
        open.seq = self.seq.next_seq();
        actions.push(Action::Publish(SessionMsg::Open(open.clone())));
        self.join(open, base, now, actions);
    }

    fn join(&mut self, open: SessionOpen, base_round: u32, now: Millis, actions: &mut Vec<Action>) {
        self.observed.remove(&open.session);
        self.triggered_since = None;
        self.open_at = None;
        let gone = open
            .members
            .iter()
            .filter(|m| self.lost.contains(*m))
            .cloned()
            .collect();
        actions.push(Action::Hold {
            session: open.session.clone(),
        });
        self.session = Some(Session {
            open,
            turn: 0,
            turn_started: now,
            heard: BTreeMap::new(),
            skipped: BTreeSet::new(),
            gone,
            asked: false,
            base_round,
        });
        self.advance(now, actions);
    }

    /// Moves the running session's turns on: skips the vanished and the silent, asks this
    /// agent to speak, completes the round.
    fn advance(&mut self, now: Millis, actions: &mut Vec<Action>) {
        let Some(s) = &mut self.session else {
            return;
        };
        loop {
            let Some(speaker) = s.open.turn_order.get(s.turn) else {
                self.complete(actions);
                return;
            };
            let t = u32::try_from(s.turn).unwrap_or(u32::MAX);
            let deadline = s.turn_started + s.open.turn_ms;
            if s.heard.contains_key(&t) {
                s.turn += 1;
                s.turn_started = now;
            } else if s.gone.contains(speaker) {
                s.skipped.insert(t);
                s.turn += 1;
                s.turn_started = now;
            } else if now >= deadline {
                s.skipped.insert(t);
                s.turn += 1;
                // The next turn starts at the deadline, not at `now`, so the session ends
                // within members × turn deadline however late the caller ticks.
                s.turn_started = deadline;
            } else {
                if *speaker == self.me && !s.asked {
                    s.asked = true;
                    actions.push(Action::Speak(SpeakRequest {
                        session: s.open.session.clone(),
                        turn: t,
                        round: s.open.round,
                        members: s.open.members.clone(),
                        turn_order: s.open.turn_order.clone(),
                        heard: s.heard.values().cloned().collect(),
                        deadline,
                    }));
                }
                return;
            }
        }
    }

    fn complete(&mut self, actions: &mut Vec<Action>) {
        let Some(s) = self.session.take() else {
            return;
        };
        let open = s.open;
        let rotated = open.round > s.base_round;
        for m in open.members.iter().filter(|m| **m != self.me) {
            let p = self.pairs.entry(m.clone()).or_default();
            p.cooldown = self.cfg.cooldown_steps;
            p.round = open.round;
            p.sessions = p.sessions.saturating_add(1);
        }
        if rotated {
            self.hold_streak = 0;
        }
        self.ended.insert(open.session.clone());
        if open.id == self.me {
            // Informational, for agents watching: the members finish on their own turns.
            // (Two members that opened the same session at once both send one.)
            actions.push(Action::Publish(self.close(
                &open.session,
                CloseReason::Completed,
                None,
            )));
        }
        let skipped = s
            .skipped
            .iter()
            .filter(|t| !s.heard.contains_key(t))
            .filter_map(|&t| open.turn_order.get(t as usize).cloned())
            .collect();
        actions.push(Action::RoundComplete(RoundOutcome {
            session: open.session,
            round: open.round,
            step: open.step,
            members: open.members,
            priority: open.turn_order,
            utterances: s.heard.into_values().collect(),
            skipped,
            rotated,
        }));
    }

    fn close(
        &mut self,
        session: &SessionId,
        reason: CloseReason,
        detail: Option<String>,
    ) -> SessionMsg {
        SessionMsg::Close(SessionClose {
            v: PROTOCOL_VERSION,
            id: self.me.clone(),
            seq: self.seq.next_seq(),
            session: session.clone(),
            reason,
            detail,
        })
    }

    /// Leaves the current session because `winner` takes precedence over it.
    fn supersede_current(&mut self, winner: &SessionId, actions: &mut Vec<Action>) {
        if let Some(s) = self.session.take() {
            let detail = Some(format!("superseded by {winner}"));
            actions.push(Action::Publish(self.close(
                &s.open.session,
                CloseReason::Superseded,
                detail,
            )));
            self.ended.insert(s.open.session.clone());
            actions.push(Action::SessionAbandoned {
                session: s.open.session,
                reason: AbandonReason::Superseded { by: winner.clone() },
            });
        }
    }

    fn on_open(&mut self, o: &SessionOpen, now: Millis, actions: &mut Vec<Action>) {
        if o.validate().is_err() {
            actions.push(Action::Ignored {
                session: o.session.clone(),
                sender: o.id.clone(),
                reason: IgnoreReason::InvalidOpen,
            });
            return;
        }
        if self.ended.contains(&o.session) {
            return;
        }
        let current = self.session.as_ref().map(|s| s.open.clone());
        if o.members.binary_search(&self.me).is_ok() {
            match current {
                None => {
                    let base = self.base_round(&o.members);
                    self.join(o.clone(), base, now, actions);
                }
                // A second opener of the same group: the same session.
                Some(cur) if cur.session == o.session => {}
                Some(cur) if rules::takes_precedence(o, &cur) => {
                    self.supersede_current(&o.session, actions);
                    let base = self.base_round(&o.members);
                    self.join(o.clone(), base, now, actions);
                }
                Some(cur) => {
                    // The new open loses: as one of its members, close it so its other
                    // members stop waiting for this agent and retry after.
                    actions.push(Action::Ignored {
                        session: o.session.clone(),
                        sender: o.id.clone(),
                        reason: IgnoreReason::LosingOpen,
                    });
                    let detail = Some(format!("superseded by {}", cur.session));
                    actions.push(Action::Publish(self.close(
                        &o.session,
                        CloseReason::Superseded,
                        detail,
                    )));
                    self.ended.insert(o.session.clone());
                }
            }
        } else {
            let n = o.turn_order.len() as u64;
            self.observed.insert(
                o.session.clone(),
                Observed {
                    open: o.clone(),
                    expires: now + o.turn_ms.saturating_mul(n + 1),
                },
            );
            if let Some(cur) = current {
                let overlaps = cur
                    .members
                    .iter()
                    .any(|m| o.members.binary_search(m).is_ok());
                if overlaps && rules::takes_precedence(o, &cur) {
                    self.supersede_current(&o.session, actions);
                }
            }
        }
    }

    fn on_utterance(&mut self, u: &Utterance, now: Millis, actions: &mut Vec<Action>) {
        if let Some(s) = self
            .session
            .as_mut()
            .filter(|s| s.open.session == u.session)
        {
            if s.open.turn_order.get(u.turn as usize) != Some(&u.id) {
                let reason = if s.open.members.binary_search(&u.id).is_ok() {
                    IgnoreReason::WrongSpeaker
                } else {
                    IgnoreReason::NotAMember
                };
                actions.push(Action::Ignored {
                    session: u.session.clone(),
                    sender: u.id.clone(),
                    reason,
                });
                return;
            }
            if s.heard.contains_key(&u.turn) {
                return;
            }
            s.heard.insert(
                u.turn,
                HeardUtterance {
                    turn: u.turn,
                    speaker: u.id.clone(),
                    text: u.text.clone(),
                },
            );
            // A late utterance for a skipped turn is kept; one for the running turn or a
            // later one moves the round on to the turn after it (the speaker's view wins).
            let t = u.turn as usize;
            if t >= s.turn {
                for skipped in s.turn..t {
                    let skipped = u32::try_from(skipped).unwrap_or(u32::MAX);
                    if !s.heard.contains_key(&skipped) {
                        s.skipped.insert(skipped);
                    }
                }
                s.turn = t + 1;
                s.turn_started = now;
            }
        } else if let Some(o) = self.observed.get(&u.session) {
            if u.turn as usize + 1 >= o.open.turn_order.len() {
                self.observed.remove(&u.session);
                self.ended.insert(u.session.clone());
            }
        }
    }

    fn on_close(&mut self, c: &SessionClose, _now: Millis, actions: &mut Vec<Action>) {
        if let Some(s) = self
            .session
            .as_mut()
            .filter(|s| s.open.session == c.session)
        {
            if s.open.members.binary_search(&c.id).is_err() {
                actions.push(Action::Ignored {
                    session: c.session.clone(),
                    sender: c.id.clone(),
                    reason: IgnoreReason::NotAMember,
                });
                return;
            }
            match c.reason {
                // Informational: this agent finishes the round on its own turns, so a
                // close overtaking the last utterance cannot cut the round short.
                CloseReason::Completed => {}
                CloseReason::Aborted => {
                    s.gone.insert(c.id.clone());
                }
                _ => {
                    let session = c.session.clone();
                    self.session = None;
                    self.ended.insert(session.clone());
                    actions.push(Action::SessionAbandoned {
                        session,
                        reason: AbandonReason::Closed {
                            by: c.id.clone(),
                            reason: c.reason,
                        },
                    });
                }
            }
        } else if c.reason != CloseReason::Aborted {
            // Ends a session of others, or one whose open has not arrived yet.
            self.observed.remove(&c.session);
            self.ended.insert(c.session.clone());
        }
    }
}
