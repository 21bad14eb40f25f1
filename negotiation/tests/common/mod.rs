//! An in-memory bus that runs several negotiators together under a fake clock.
//!
//! Every session message an agent publishes is encoded, queued, and delivered (decoded, as
//! from `cape/<fleet>/session/<id>`) to every other agent that has not vanished, in the
//! order published. Poses of one step are all announced at the same instant. Utterances
//! are submitted after a per-agent reply delay (`None`: the agent never speaks). Time only
//! moves when the bus advances it to the next wake-up any agent asked for, so runs are
//! exactly repeatable.

#![allow(dead_code, clippy::unwrap_used)] // shared by several test files

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use cape_negotiation::{Action, Config, Millis, Negotiator, RoundOutcome};
use cape_protocol::{decode, encode, AgentId, Pose, SessionId, SessionMsg};

pub fn id(s: &str) -> AgentId {
    AgentId::new(s).unwrap()
}

/// One simulated vehicle.
pub struct Agent {
    pub neg: Negotiator,
    pub x: f64,
    pub y: f64,
    /// Milliseconds it takes to answer a Speak; `None` never answers.
    pub reply_ms: Option<u64>,
    pub vanished: bool,
    pub outcomes: Vec<(Millis, RoundOutcome)>,
    pub abandoned: Vec<SessionId>,
    /// Session currently held for, and since when (from the Hold action).
    pub holding: Option<(SessionId, Millis)>,
    pub late_submits: usize,
}

pub struct Bus {
    pub now: Millis,
    pub step: u64,
    pub agents: BTreeMap<AgentId, Agent>,
    queue: VecDeque<(AgentId, Vec<u8>, SessionId)>,
    /// (when, who, session, turn) of pending utterance submissions.
    scheduled: Vec<(Millis, AgentId, SessionId, u32)>,
    /// (from, to): poses of `from` are not delivered to `to`.
    pub blocked: BTreeSet<(AgentId, AgentId)>,
    /// Everything that happened, one line each, for determinism checks and debugging.
    pub trace: Vec<String>,
    /// Every open published: (time, opener, session).
    pub opens: Vec<(Millis, AgentId, SessionId)>,
    pub pose_seq: u64,
}

impl Bus {
    pub fn new(cfg: &Config, agents: &[(&str, f64, f64)]) -> Bus {
        let agents = agents
            .iter()
            .map(|&(name, x, y)| {
                (
                    id(name),
                    Agent {
                        neg: Negotiator::new(id(name), cfg.clone()).unwrap(),
                        x,
                        y,
                        reply_ms: Some(10),
                        vanished: false,
                        outcomes: Vec::new(),
                        abandoned: Vec::new(),
                        holding: None,
                        late_submits: 0,
                    },
                )
            })
            .collect();
        Bus {
            now: Millis(0),
            step: 0,
            agents,
            queue: VecDeque::new(),
            scheduled: Vec::new(),
            blocked: BTreeSet::new(),
            trace: Vec::new(),
            opens: Vec::new(),
            pose_seq: 0,
        }
    }

    pub fn agent(&self, name: &str) -> &Agent {
        &self.agents[&id(name)]
    }

    pub fn agent_mut(&mut self, name: &str) -> &mut Agent {
        self.agents.get_mut(&id(name)).unwrap()
    }

    fn live(&self) -> Vec<AgentId> {
        self.agents
            .iter()
            .filter(|(_, a)| !a.vanished)
            .map(|(k, _)| k.clone())
            .collect()
    }

    /// Every live agent announces its pose for the current step: first each learns its own,
    /// then every pose goes to every other live agent (unless blocked).
    pub fn announce_poses(&mut self) {
        let live = self.live();
        let mut poses = Vec::new();
        for a in &live {
            let ag = &self.agents[a];
            self.pose_seq += 1;
            poses.push(Pose::new(a.clone(), self.pose_seq, ag.x, ag.y, 0.0).at_step(self.step));
        }
        for p in &poses {
            let acts = self
                .agents
                .get_mut(&p.id)
                .unwrap()
                .neg
                .on_own_pose(p, self.now);
            self.handle(&p.id.clone(), acts);
        }
        for p in &poses {
            for to in &live {
                if *to == p.id || self.blocked.contains(&(p.id.clone(), to.clone())) {
                    continue;
                }
                let acts = self
                    .agents
                    .get_mut(to)
                    .unwrap()
                    .neg
                    .on_peer_pose(p, self.now);
                self.handle(to, acts);
            }
        }
        self.deliver();
    }

    /// One execution step for everybody: `held(agent)` says whether it held; then poses.
    pub fn execution_step(&mut self, held: impl Fn(&AgentId) -> bool) {
        self.step += 1;
        for a in self.live() {
            let h = held(&a);
            let acts = self
                .agents
                .get_mut(&a)
                .unwrap()
                .neg
                .on_execution_step(h, self.now);
            self.handle(&a, acts);
        }
        self.announce_poses();
    }

    /// Agent `name` disappears: its liveliness token is lost on every other agent.
    pub fn vanish(&mut self, name: &str) {
        let gone = id(name);
        self.agents.get_mut(&gone).unwrap().vanished = true;
        self.trace.push(format!("{} {gone} vanishes", self.now.0));
        for a in self.live() {
            let acts = self
                .agents
                .get_mut(&a)
                .unwrap()
                .neg
                .on_peer_lost(&gone, self.now);
            self.handle(&a, acts);
        }
        self.deliver();
    }

    /// Injects a message as if `from` had published it.
    pub fn inject(&mut self, from: &str, msg: SessionMsg) {
        let session = msg.session().clone();
        self.queue.push_back((id(from), encode(&msg), session));
        self.deliver();
    }

    pub fn handle(&mut self, who: &AgentId, actions: Vec<Action>) {
        for a in actions {
            self.trace.push(format!("{} {who} {a:?}", self.now.0));
            match a {
                Action::Publish(msg) => {
                    if let SessionMsg::Open(o) = &msg {
                        self.opens.push((self.now, who.clone(), o.session.clone()));
                    }
                    let session = msg.session().clone();
                    self.queue.push_back((who.clone(), encode(&msg), session));
                }
                Action::Hold { session } => {
                    let ag = self.agents.get_mut(who).unwrap();
                    assert!(
                        ag.holding.is_none(),
                        "{who} joined {session} while still in {:?}",
                        ag.holding
                    );
                    ag.holding = Some((session, self.now));
                }
                Action::Speak(req) => {
                    if let Some(ms) = self.agents[who].reply_ms {
                        self.scheduled
                            .push((self.now + ms, who.clone(), req.session, req.turn));
                    }
                }
                Action::RoundComplete(out) => {
                    let ag = self.agents.get_mut(who).unwrap();
                    let (held_for, since) = ag.holding.take().expect("round without hold");
                    assert_eq!(held_for, out.session);
                    let n = out.members.len() as u64;
                    let bound = self.agents[who].neg.config().turn_deadline_ms * n;
                    assert!(
                        self.now.since(since) <= bound,
                        "{who}: session {} took {} ms > {bound}",
                        out.session,
                        self.now.since(since)
                    );
                    self.agents
                        .get_mut(who)
                        .unwrap()
                        .outcomes
                        .push((self.now, out));
                }
                Action::SessionAbandoned { session, .. } => {
                    let ag = self.agents.get_mut(who).unwrap();
                    let (held_for, _) = ag.holding.take().expect("abandon without hold");
                    assert_eq!(held_for, session);
                    ag.abandoned.push(session);
                }
                Action::Ignored { .. } => {}
                other => panic!("unexpected action {other:?}"),
            }
        }
    }

    /// Delivers every queued message (and what it causes) in order.
    pub fn deliver(&mut self) {
        while let Some((from, bytes, session)) = self.queue.pop_front() {
            let msg: SessionMsg = decode(&bytes, Some(session.as_str())).unwrap();
            for to in self.live() {
                if to == from {
                    continue;
                }
                let acts = self
                    .agents
                    .get_mut(&to)
                    .unwrap()
                    .neg
                    .on_session_message(&msg, self.now);
                self.handle(&to, acts);
            }
        }
    }

    fn next_event(&self) -> Option<Millis> {
        let wake = self
            .agents
            .values()
            .filter(|a| !a.vanished)
            .filter_map(|a| a.neg.next_wakeup());
        let sched = self.scheduled.iter().map(|s| s.0);
        wake.chain(sched).min()
    }

    /// Runs events until `ms` of fake time have passed.
    pub fn run_for(&mut self, ms: u64) {
        let end = self.now + ms;
        loop {
            self.deliver();
            let Some(t) = self.next_event().filter(|&t| t <= end) else {
                self.now = end;
                self.tick_all();
                return;
            };
            assert!(t >= self.now, "wake-up {t} in the past (now {})", self.now);
            self.now = t;
            // Submissions due now, in scheduling order.
            let (due, later): (Vec<_>, Vec<_>) =
                self.scheduled.drain(..).partition(|s| s.0 <= self.now);
            self.scheduled = later;
            for (_, who, session, turn) in due {
                if self.agents[&who].vanished {
                    continue;
                }
                let text = format!("{who} speaking in turn {turn} of {session}");
                match self
                    .agents
                    .get_mut(&who)
                    .unwrap()
                    .neg
                    .submit_utterance(&session, turn, &text, self.now)
                {
                    Ok(acts) => self.handle(&who, acts),
                    Err(refused) => {
                        self.trace
                            .push(format!("{} {who} submit refused: {refused}", self.now.0));
                        self.agents.get_mut(&who).unwrap().late_submits += 1;
                        self.handle(&who, refused.actions);
                    }
                }
                self.deliver();
            }
            self.tick_all();
        }
    }

    fn tick_all(&mut self) {
        for a in self.live() {
            let acts = self.agents.get_mut(&a).unwrap().neg.tick(self.now);
            self.handle(&a, acts);
        }
        self.deliver();
    }

    /// Distinct sessions completed by anybody.
    pub fn completed_sessions(&self) -> BTreeSet<SessionId> {
        self.agents
            .values()
            .flat_map(|a| a.outcomes.iter().map(|(_, o)| o.session.clone()))
            .collect()
    }

    /// Checks that every member that completed a session got the same outcome.
    pub fn assert_outcomes_agree(&self) {
        let mut by_session: BTreeMap<SessionId, (AgentId, RoundOutcome)> = BTreeMap::new();
        for (who, a) in &self.agents {
            for (_, o) in &a.outcomes {
                assert!(
                    o.members.contains(who),
                    "{who} completed {} as a non-member",
                    o.session
                );
                match by_session.get(&o.session) {
                    None => {
                        by_session.insert(o.session.clone(), (who.clone(), o.clone()));
                    }
                    Some((first, seen)) => {
                        assert_eq!(seen, o, "{first} and {who} disagree on {}", o.session)
                    }
                }
            }
        }
    }
}
