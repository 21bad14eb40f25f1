//! What the negotiator asks its caller to do.

use cape_protocol::{AgentId, CloseReason, HeardUtterance, SessionId, SessionMsg};

use crate::time::Millis;

/// One thing the caller must do, returned by every input of the
/// [`Negotiator`](crate::Negotiator), in the order given.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Action {
    /// Publish this message on `cape/<fleet>/session/<msg.session()>`
    /// ([`cape_protocol::keys::session`]).
    Publish(SessionMsg),
    /// Stop and hold position: this agent has joined `session`. The hold lasts until the
    /// [`RoundComplete`](Action::RoundComplete) or
    /// [`SessionAbandoned`](Action::SessionAbandoned) of that session.
    Hold {
        /// The session being negotiated.
        session: SessionId,
    },
    /// It is this agent's turn: ask the language backend for an utterance and pass it to
    /// [`submit_utterance`](crate::Negotiator::submit_utterance) before the deadline.
    Speak(SpeakRequest),
    /// The round is over: infer the peers' goals, derive the instruction, run CaPE and
    /// execute (design §7.5). The hold ends.
    RoundComplete(RoundOutcome),
    /// The session ended without a round (superseded by a session that takes precedence,
    /// or closed by a member). The hold ends; the previous plan may resume.
    SessionAbandoned {
        /// The session.
        session: SessionId,
        /// Why.
        reason: AbandonReason,
    },
    /// A session message was dropped as anomalous; log it.
    Ignored {
        /// The session it was about.
        session: SessionId,
        /// Who sent it.
        sender: AgentId,
        /// Why it was dropped.
        reason: IgnoreReason,
    },
}

/// The context the language backend needs for this agent's utterance.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpeakRequest {
    /// The session.
    pub session: SessionId,
    /// This agent's turn index.
    pub turn: u32,
    /// Priority round of the session.
    pub round: u32,
    /// Every member, sorted.
    pub members: Vec<AgentId>,
    /// The turn order; first = highest priority.
    pub turn_order: Vec<AgentId>,
    /// What was said so far this round, in turn order.
    pub heard: Vec<HeardUtterance>,
    /// The utterance must be submitted before this clock reading, or the turn is skipped.
    pub deadline: Millis,
}

/// The result of a completed round, identical on every member that heard the same
/// utterances.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RoundOutcome {
    /// The session.
    pub session: SessionId,
    /// Priority round.
    pub round: u32,
    /// Execution step at which it was triggered (simulation).
    pub step: Option<u64>,
    /// Every member, sorted.
    pub members: Vec<AgentId>,
    /// The turn order, which is also the priority order the instruction rule uses to break
    /// symmetry (first = goes first): identical on every member, so no two members both
    /// yield or both go (design §7.9).
    pub priority: Vec<AgentId>,
    /// Every utterance heard, in turn order (this agent's own included).
    pub utterances: Vec<HeardUtterance>,
    /// Members whose turn passed in silence (deadline, vanished, left), in turn order.
    pub skipped: Vec<AgentId>,
    /// True when this round raised the priority round over the previous one among these
    /// members, i.e. the priority order was rotated by the liveness rule.
    pub rotated: bool,
}

impl RoundOutcome {
    /// Rank of `id` in the priority order (0 = first), if it is a member.
    pub fn rank_of(&self, id: &AgentId) -> Option<usize> {
        self.priority.iter().position(|m| m == id)
    }
}

/// Why a session was abandoned.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum AbandonReason {
    /// A session that takes precedence shares members with it; this agent joined that one
    /// (if it is a member) or retries after it.
    Superseded {
        /// The session that won.
        by: SessionId,
    },
    /// A member closed it.
    Closed {
        /// Who closed it.
        by: AgentId,
        /// The reason it gave.
        reason: CloseReason,
    },
    /// This agent left it ([`abort`](crate::Negotiator::abort)).
    Aborted,
}

/// Why a session message was ignored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum IgnoreReason {
    /// An open that breaks the protocol's rules (members, id, turn order, deadline).
    InvalidOpen,
    /// An open that loses to this agent's current session (see
    /// [`rules::takes_precedence`](crate::rules::takes_precedence)).
    LosingOpen,
    /// An utterance whose sender is not the speaker of its turn.
    WrongSpeaker,
    /// A close or utterance from an agent that is not a member.
    NotAMember,
}

/// Why [`submit_utterance`](crate::Negotiator::submit_utterance) was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SubmitError {
    /// The session is not, or no longer, this agent's current session (it ended or was
    /// superseded while the backend was thinking); nothing was sent.
    #[error("session {session} is not this agent's current session")]
    NotInSession {
        /// The session the utterance was for.
        session: SessionId,
    },
    /// It is not this agent's turn yet, or `turn` is not this agent's turn.
    #[error("it is turn {current}, not this agent's turn {mine}")]
    NotYourTurn {
        /// The turn now running.
        current: u32,
        /// This agent's turn.
        mine: u32,
    },
    /// This agent's turn is over (deadline passed, or it already spoke); nothing was sent.
    #[error("this agent's turn {mine} is over")]
    Late {
        /// This agent's turn.
        mine: u32,
    },
}

/// A refused [`submit_utterance`](crate::Negotiator::submit_utterance): why, and the actions
/// the call produced anyway. Deadlines are processed before the utterance is judged, so a
/// late utterance can be the call that ends the round: its [`Action::RoundComplete`] is in
/// `actions` and must be carried out like any other.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{error}")]
pub struct Refused {
    /// Why nothing was sent.
    pub error: SubmitError,
    /// What the deadlines processed on the way produced.
    pub actions: Vec<Action>,
}
