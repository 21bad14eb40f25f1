//! CaPE fleet wire protocol: the messages agents, the simulator and operators exchange,
//! the key expressions they travel on, and the one encode/decode pair.
//!
//! # Code map
//!
//! Modules are named after the direction a message travels (as in dora-rs's message
//! crate):
//!
//! - [`agent_to_agent`]: [`Pose`], and the session traffic [`SessionMsg`] =
//!   [`SessionOpen`] | [`Utterance`] | [`SessionClose`].
//! - [`agent_to_observer`]: [`Decision`], the decision log (design §7.7, `decisions.jsonl`).
//! - [`operator_to_agent`]: [`Instruction`], a human's words to one agent.
//! - [`sim_to_agent`]: [`Tick`] (the lockstep clock) and [`VehicleState`] (the truth).
//! - [`robot`]: [`RobotPose`], what a real robot's adapter reports to its own agent (the
//!   agent answers with a [`Command`] per step on the robot command key).
//! - [`agent_to_sim`]: [`Command`] (a waypoint or a hold for one step).
//! - [`keys`]: every key expression, builders, subscriptions and [`parse_key`].
//! - [`id`]: [`FleetId`], [`AgentId`], [`SessionId`], each validated as one key segment.
//! - [`session`]: the deterministic rules that derive a session's id and turn order.
//! - [`codec`]: [`encode`], [`decode`], [`DecodeError`], the version and the size limits.
//!
//! # Wire format
//!
//! JSON objects, compact, fields in the order documented on each type. Every message
//! carries `"v": 1` ([`PROTOCOL_VERSION`]), the sender `"id"` and a `"seq"` that is
//! monotonic per sender and key. Optional fields are omitted when absent. One example of
//! each (the golden vectors in `protocol/tests/golden/` pin them byte for byte):
//!
//! ```text
//! cape/demo/agent/car_1/pose
//!   {"v":1,"id":"car_1","seq":17,"step":42,"x":1250.0,"y":830.5,"theta":-90.0}
//! cape/demo/session/s0-97dd1f264c8e79df
//!   {"type":"open","v":1,"id":"car_1","seq":3,"session":"s0-97dd1f264c8e79df","round":0,
//!    "members":["car_1","car_2"],"turn_order":["car_1","car_2"],"step":42,"turn_ms":2000}
//!   {"type":"utterance","v":1,"id":"car_2","seq":8,"session":"s0-97dd1f264c8e79df","turn":1,
//!    "text":"Heading to the upper left; I will wait for you to pass."}
//!   {"type":"close","v":1,"id":"car_1","seq":9,"session":"s0-97dd1f264c8e79df","reason":"completed"}
//! cape/demo/agent/car_1/say
//!   {"v":1,"id":"operator","seq":0,"to":"car_1","text":"Keep to the right of island_1."}
//! cape/demo/sim/clock
//!   {"v":1,"id":"sim","seq":42,"step":42,"deadline_ms":5000}
//! cape/demo/sim/car_1/state
//!   {"v":1,"id":"sim","seq":84,"vehicle":"car_1","step":42,"x":1250.0,"y":830.5,
//!    "theta":-90.0,"status":"active"}
//! cape/demo/sim/car_1/cmd
//!   {"v":1,"id":"car_1","seq":42,"step":42,"motion":{"type":"waypoint","x":1250.0,
//!    "y":980.5,"theta":90.0}}
//!   {"v":1,"id":"car_1","seq":43,"step":43,"motion":{"type":"hold","reason":"negotiating"}}
//! cape/demo/agent/car_1/log
//!   {"v":1,"id":"car_1","seq":4,"step":42,"session":"s0-…","utterances":[…],
//!    "inferred_goals":[…],"instruction":"…","program":"…","backend":{…},"report":{…}}
//! ```
//!
//! # Receiving
//!
//! ```
//! use cape_protocol::{decode, keys, FleetId, Key, Pose};
//! let fleet = FleetId::new("demo")?;
//! let (key, payload) = ("cape/demo/agent/car_1/pose",
//!     br#"{"v":1,"id":"car_1","seq":17,"step":42,"x":1250.0,"y":830.5,"theta":-90.0}"#);
//! match keys::parse_key(&fleet, key) {
//!     Some(k @ Key::AgentPose(_)) => {
//!         let pose: Pose = decode(payload, k.id())?;
//!         assert_eq!(pose.id.as_str(), "car_1");
//!     }
//!     _ => unreachable!(),
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Architecture invariants
//!
//! - This crate knows nothing of Zenoh, tokio or HTTP: it depends on serde, serde_json and
//!   thiserror only. Keys are plain strings; payloads are plain bytes.
//! - Key expressions are spelled only in [`keys`]. No other crate formats a key.
//! - Every id is a validated single key segment ([`id`]); a message that decodes carries
//!   only valid ids, so a key built from it has the intended shape.
//! - [`decode`] never panics, whatever the bytes (a property test feeds it arbitrary
//!   input), and rejects: oversized payloads, malformed JSON, unknown versions, broken
//!   invariants, and a message whose claimed id differs from its key's id.
//! - Only language crosses the wire during negotiation: [`Utterance`] has text and no
//!   structured intent, goal or path.
//! - Everything a session's members must agree on is derived from the [`SessionOpen`] by the
//!   rules in [`session`], and decoding enforces them.
//!
//! # API boundary
//!
//! The field names and the JSON shape are the contract with non-Rust clients (Python
//! `eclipse-zenoh`, zenoh-c, the REST plugin). Unknown fields are ignored on decode, so
//! adding an optional field is compatible; renaming or removing one bumps `"v"`.

pub mod agent_to_agent;
pub mod agent_to_observer;
pub mod agent_to_sim;
pub mod codec;
pub mod id;
pub mod keys;
pub mod operator_to_agent;
pub mod robot;
pub mod session;
pub mod sim_to_agent;

pub use agent_to_agent::{
    ClockEcho, ClockSync, CloseReason, Pose, SessionClose, SessionMsg, SessionOpen, Utterance,
    MAX_MEMBERS, MAX_TURN_MS, MAX_YIELDS,
};
pub use agent_to_observer::{Backends, Decision, HeardUtterance, InferredGoal, StepBackend};
pub use agent_to_sim::{Command, Motion};
pub use codec::{
    decode, decode_with_limit, encode, DecodeError, Message, SeqCounter, MAX_DECISION_BYTES,
    MAX_MESSAGE_BYTES, MAX_TEXT_BYTES, PROTOCOL_VERSION,
};
pub use id::{AgentId, FleetId, IdError, SessionId, MAX_ID_LEN};
pub use keys::{parse_key, Key, KeyKind};
pub use operator_to_agent::Instruction;
pub use robot::{decode_robot_pose, RobotPose};
pub use sim_to_agent::{Tick, VehicleState, VehicleStatus};
