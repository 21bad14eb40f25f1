//! What an agent publishes for people and tools to read: its decision log.

use serde::{Deserialize, Serialize};

use crate::codec::{Message, MAX_DECISION_BYTES};
use crate::id::{AgentId, SessionId};

/// One decision, published on `cape/<fleet>/agent/<id>/log` and written as one line of the
/// run folder's `decisions.jsonl` (design §7.7, §12): everything a person needs to see why
/// the robot did what it did.
///
/// | field | type | meaning |
/// |---|---|---|
/// | `v`, `id`, `seq` | | version, the deciding agent, its sequence number |
/// | `step` | u64, optional | execution step of the decision (simulation) |
/// | `stamp_ms` | u64, optional | agent's clock, ms (live robots) |
/// | `session` | string or null | the negotiation session; null for a decision on a human instruction alone |
/// | `utterances` | array of [`HeardUtterance`] | what was said, in turn order |
/// | `inferred_goals` | array of [`InferredGoal`] | the agent's guesses of its peers' goals |
/// | `instruction` | string | the instruction the agent derived for itself |
/// | `program` | string | the DSL program as the synthesizer wrote it |
/// | `backend` | [`Backends`] | which backend wrote each step, and why any fell back |
/// | `report` | object | the verifier report (the `cape-plan edit --json` object) |
///
/// ```
/// use cape_protocol::{decode, Decision};
/// let json = r#"{"v":1,"id":"car_1","seq":4,"step":42,"session":"s0-97dd1f264c8e79df",
///   "utterances":[{"turn":1,"speaker":"car_2","text":"I will wait."}],
///   "inferred_goals":[{"peer":"car_2","goal":"3","confidence":0.8}],
///   "instruction":"Go first.","program":"select_path(0, \"car_1\")",
///   "backend":{"program":{"backend":"offline"}},
///   "report":{"lines":[],"selected":0}}"#;
/// let d: Decision = decode(json.as_bytes(), Some("car_1"))?;
/// assert_eq!(d.inferred_goals[0].goal.as_deref(), Some("3"));
/// assert_eq!(d.report["selected"], 0);
/// # Ok::<(), cape_protocol::DecodeError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// Protocol version.
    pub v: u32,
    /// The deciding agent.
    pub id: AgentId,
    /// Its sequence number on the log key.
    pub seq: u64,
    /// Execution step of the decision (simulation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<u64>,
    /// Agent's clock, ms (live robots).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stamp_ms: Option<u64>,
    /// The negotiation session, or `None` for a decision on a human instruction alone.
    pub session: Option<SessionId>,
    /// Every utterance of the round, in turn order (the agent's own included).
    pub utterances: Vec<HeardUtterance>,
    /// The inferred goals of the peers.
    pub inferred_goals: Vec<InferredGoal>,
    /// The instruction the agent derived for itself from the utterances.
    pub instruction: String,
    /// The DSL program text exactly as the synthesizer wrote it.
    pub program: String,
    /// Which backend wrote each step.
    pub backend: Backends,
    /// The verifier report, as the planner serialises it.
    pub report: serde_json::Value,
}

impl Message for Decision {
    const MAX_BYTES: usize = MAX_DECISION_BYTES;
    fn sender(&self) -> &AgentId {
        &self.id
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn version(&self) -> u32 {
        self.v
    }
    fn key_id(&self) -> Option<&str> {
        Some(self.id.as_str())
    }
}

/// One utterance as a member heard it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct HeardUtterance {
    /// Turn index in the session's turn order.
    pub turn: u32,
    /// Who spoke.
    pub speaker: AgentId,
    /// What they said.
    pub text: String,
}

/// An agent's guess of one peer's goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InferredGoal {
    /// The peer.
    pub peer: AgentId,
    /// The place name inferred as its goal; `None` when no goal could be inferred (the peer
    /// is then predicted to stay where it is).
    pub goal: Option<String>,
    /// Confidence in [0, 1], when the method gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
    /// For people: the evidence (motion, utterance cues).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// Which backend wrote each of the four language steps of a decision; a step that did not
/// run is absent.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Backends {
    /// The agent's own utterance.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub utterance: Option<StepBackend>,
    /// Goal inference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<StepBackend>,
    /// The instruction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction: Option<StepBackend>,
    /// The program synthesis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub program: Option<StepBackend>,
}

/// Who wrote one step.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepBackend {
    /// The backend that produced the result, e.g. `"offline"`, `"openai"`.
    pub backend: String,
    /// Set when the configured backend failed and this one stood in: why.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fallback: Option<String>,
    /// Model name, for model-backed steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// Wall-clock time the step took, ms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latency_ms: Option<u64>,
    /// Tokens used (prompt + completion), from the server's `usage`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tokens: Option<u64>,
}

impl StepBackend {
    /// A step written by `backend`, with nothing else recorded.
    pub fn new(backend: impl Into<String>) -> Self {
        StepBackend {
            backend: backend.into(),
            fallback: None,
            model: None,
            latency_ms: None,
            tokens: None,
        }
    }
}
