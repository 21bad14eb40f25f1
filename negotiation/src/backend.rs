//! The language backend: the four language steps of a negotiation (design §7), behind one
//! trait so that the embedded [`offline`](crate::offline) backend and an OpenAI-compatible
//! HTTP backend are interchangeable, per step.
//!
//! The steps, in the order a member runs them:
//! 1. [`LanguageBackend::utterance`]: what I say on my turn.
//! 2. [`LanguageBackend::infer_goals`]: after the round, where each peer is heading.
//! 3. [`LanguageBackend::instruction`]: what I should do, from everything that was said.
//! 4. [`LanguageBackend::program`]: the CaPE DSL program that edits my candidate paths.
//!
//! Contexts are plain data: owned values plus a borrowed [`World`] (the map and the vehicle
//! parameters), so they are cheap to build, easy to log, and an async or remote backend can
//! turn them into a request without touching agent state. What a context carries is only what
//! the member legitimately knows (§7.6): its own id, pose, goal and plan; its peers' poses and
//! pose histories as seen over Zenoh; and what was said. Peers' goals and paths never appear,
//! except as the member's own *predictions* in the program step.
//!
//! Frame and units everywhere: the map frame (origin top-left, +x right, +y down), map units,
//! headings in degrees.
//!
//! API boundary: this module defines no I/O. A backend that needs I/O does it inside its own
//! implementation and reports failures as [`BackendError`]; the caller then falls back to the
//! offline backend for that step (§7) and logs why.

use cape_planner::collision::World;
use cape_planner::geom::{Path, Pose};
use cape_planner::map::Map;
use serde::{Deserialize, Serialize};
use std::fmt;

/// One of the four language steps, for routing (each step may use its own backend) and for
/// the decision log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Step {
    /// Writing my utterance for my turn.
    Utterance,
    /// Inferring the peers' goals.
    Goal,
    /// Deriving my instruction.
    Instruction,
    /// Writing the DSL program.
    Program,
}

impl fmt::Display for Step {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Step::Utterance => "utterance",
            Step::Goal => "goal",
            Step::Instruction => "instruction",
            Step::Program => "program",
        })
    }
}

/// Why a backend could not do a step. The caller falls back to the offline backend for that
/// step and logs this.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BackendError {
    /// The context cannot be worked with (e.g. no members, a non-finite pose); names what.
    #[error("invalid context for the {step} step: {reason}")]
    InvalidContext {
        /// The step that was asked for.
        step: Step,
        /// What is wrong, naming the field or agent.
        reason: String,
    },
    /// The backend is not reachable or not configured (e.g. a missing API key variable).
    #[error("backend unavailable: {0}")]
    Unavailable(String),
    /// The backend did not answer in time.
    #[error("backend timed out after {seconds} s")]
    Timeout {
        /// The timeout that passed, seconds.
        seconds: f64,
    },
    /// The backend answered with something that cannot be used (empty, unparsable, refused).
    #[error("unusable answer for the {step} step: {reason}")]
    BadResponse {
        /// The step that was asked for.
        step: Step,
        /// What was wrong with the answer.
        reason: String,
    },
    /// The backend does not implement this step.
    #[error("the {0} step is not supported by this backend")]
    Unsupported(Step),
}

/// Tokens a backend has used, cumulative since it was created. The offline backend reports
/// zeros; an HTTP backend adds the `usage` of every response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TokenUsage {
    /// Prompt (input) tokens.
    pub prompt_tokens: u64,
    /// Completion (output) tokens.
    pub completion_tokens: u64,
    /// Requests made, successful or not.
    pub requests: u64,
}

impl TokenUsage {
    /// Prompt plus completion tokens.
    pub fn total(&self) -> u64 {
        self.prompt_tokens.saturating_add(self.completion_tokens)
    }

    /// The sum of two reports (e.g. over the backends of a mixed configuration).
    pub fn add(&self, other: &TokenUsage) -> TokenUsage {
        TokenUsage {
            prompt_tokens: self.prompt_tokens.saturating_add(other.prompt_tokens),
            completion_tokens: self
                .completion_tokens
                .saturating_add(other.completion_tokens),
            requests: self.requests.saturating_add(other.requests),
        }
    }
}

/// A goal: a pose, and the place's name when it is a named place.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Goal {
    /// The goal pose, map frame.
    pub pose: Pose,
    /// The place's name (`"8"`, `"A"`), if the goal is a named place.
    pub place: Option<String>,
}

/// What a member sees of one peer: its latest pose and the poses it has announced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeerTrack {
    /// The peer's id.
    pub id: String,
    /// Its latest known pose, map frame.
    pub pose: Pose,
    /// Earlier poses, oldest first, one per step as announced (the latest pose may or may
    /// not be repeated at the end). May be empty.
    pub history: Vec<Pose>,
}

/// One utterance of the session: who said it, in which round, and the text as received.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Spoken {
    /// The speaker's id.
    pub speaker: String,
    /// The round it was said in (0-based).
    pub round: u32,
    /// The text, verbatim. Hostile input: any length, any characters.
    pub text: String,
}

/// What every step knows: the member, its peers, the session so far and the static world.
#[derive(Debug, Clone)]
pub struct Situation<'a> {
    /// My id.
    pub me: String,
    /// My current pose, map frame.
    pub my_pose: Pose,
    /// My earlier poses, oldest first (as my peers saw them announced).
    pub my_history: Vec<Pose>,
    /// My goal, if I have one (a vehicle with none stays where it is).
    pub my_goal: Option<Goal>,
    /// The peers in the session (and any other vehicle I can see), as tracked over Zenoh.
    pub peers: Vec<PeerTrack>,
    /// The session's members, me included, in turn order; the order is also the priority
    /// order (index 0 first) that breaks symmetry.
    pub members: Vec<String>,
    /// The current round, 0-based.
    pub round: u32,
    /// Everything said in the session so far, in the order it was said.
    pub utterances: Vec<Spoken>,
    /// The static world: the map and my vehicle's parameters.
    pub world: &'a World,
}

impl Situation<'_> {
    /// The map.
    pub fn map(&self) -> &Map {
        self.world.map()
    }

    /// The latest pose of member or peer `id` (mine for my own id).
    pub fn pose_of(&self, id: &str) -> Option<Pose> {
        if id == self.me {
            Some(self.my_pose)
        } else {
            self.peers.iter().find(|p| p.id == id).map(|p| p.pose)
        }
    }

    /// The pose history of `id`, oldest first, ending with its latest pose (added when the
    /// history does not already end there).
    pub fn track_of(&self, id: &str) -> Option<Vec<Pose>> {
        let (pose, history) = if id == self.me {
            (self.my_pose, &self.my_history)
        } else {
            let p = self.peers.iter().find(|p| p.id == id)?;
            (p.pose, &p.history)
        };
        let mut t = history.clone();
        if t.last() != Some(&pose) {
            t.push(pose);
        }
        Some(t)
    }

    /// The latest utterance of `speaker` in the session, if any.
    pub fn last_said_by(&self, speaker: &str) -> Option<&str> {
        self.utterances
            .iter()
            .rev()
            .find(|u| u.speaker == speaker)
            .map(|u| u.text.as_str())
    }
}

/// Context of the utterance step: my turn to speak.
#[derive(Debug, Clone)]
pub struct UtteranceContext<'a> {
    /// What I know.
    pub situation: Situation<'a>,
    /// My own planned path, if I have one (e.g. candidate 0). It never crosses the wire: the
    /// utterance describes it in words only.
    pub my_path: Option<Path>,
}

/// Context of the goal inference step.
#[derive(Debug, Clone)]
pub struct GoalContext<'a> {
    /// What I know; goals are inferred for every peer in `situation.peers` that is a member
    /// of the session, or for every peer when `members` lists no peer.
    pub situation: Situation<'a>,
}

/// One peer's inferred goal, with how sure the backend is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InferredGoal {
    /// The peer.
    pub agent: String,
    /// The goal, or `None` when the peer is taken to stay where it is.
    pub goal: Option<Goal>,
    /// Probability of `goal`, in [0, 1].
    pub confidence: f64,
    /// The most likely places with their probabilities, best first (may be empty for a
    /// backend that gives a single answer).
    pub ranking: Vec<(String, f64)>,
}

/// Context of the instruction step.
#[derive(Debug, Clone)]
pub struct InstructionContext<'a> {
    /// What I know, all the utterances included.
    pub situation: Situation<'a>,
    /// The goals inferred for my peers in the goal step.
    pub inferred: Vec<InferredGoal>,
}

/// Context of the program synthesis step.
#[derive(Debug, Clone)]
pub struct ProgramContext<'a> {
    /// What I know.
    pub situation: Situation<'a>,
    /// My instruction, from the instruction step (any backend's text).
    pub instruction: String,
    /// My candidate paths from the planner, index 0 the shortest.
    pub candidates: Vec<Path>,
    /// The planner's predicted path for each peer, `(id, path)`, not yet conditioned on what
    /// the peers said (a backend may condition them, see
    /// [`offline::condition_predictions`](crate::offline::condition_predictions)). A peer
    /// stays at its last pose after its path ends.
    pub predicted: Vec<(String, Path)>,
}

/// A language backend: one method per step of a negotiation (§7).
///
/// Implementations must be total: any context, including hostile utterance text, gives an
/// answer or a [`BackendError`], never a panic. They take `&self` so that one backend can
/// serve several steps and threads; one that keeps state (a cache, token counts) uses
/// interior mutability.
pub trait LanguageBackend: Send + Sync {
    /// A short name for logs and the decision record, e.g. `offline` or `openai`.
    fn name(&self) -> &str;

    /// What I say on my turn: intent in relative directions, destination kind, and a
    /// coordination proposal.
    fn utterance(&self, ctx: &UtteranceContext<'_>) -> Result<String, BackendError>;

    /// Each peer's most likely goal, from its pose history and what it said.
    fn infer_goals(&self, ctx: &GoalContext<'_>) -> Result<Vec<InferredGoal>, BackendError>;

    /// My instruction: who goes, who waits for whom, and any lateral or backing move.
    fn instruction(&self, ctx: &InstructionContext<'_>) -> Result<String, BackendError>;

    /// The CaPE DSL program text for me (design §5); the verifier parses and checks it.
    fn program(&self, ctx: &ProgramContext<'_>) -> Result<String, BackendError>;

    /// The model behind the backend, for the decision log (`None` without a model).
    fn model(&self) -> Option<&str> {
        None
    }

    /// Tokens used so far, cumulative (zeros for a backend without a model).
    fn usage(&self) -> TokenUsage {
        TokenUsage::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn usage_adds_and_saturates() {
        let a = TokenUsage {
            prompt_tokens: u64::MAX,
            completion_tokens: 1,
            requests: 2,
        };
        assert_eq!(a.total(), u64::MAX);
        let b = a.add(&TokenUsage::default());
        assert_eq!(b, a);
    }

    #[test]
    fn errors_name_the_step() {
        let e = BackendError::BadResponse {
            step: Step::Program,
            reason: "empty".into(),
        };
        assert_eq!(e.to_string(), "unusable answer for the program step: empty");
    }
}
