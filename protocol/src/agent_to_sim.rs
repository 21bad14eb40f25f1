//! What an agent sends the simulator (or any `Body`): the motion command for a step.

use serde::{Deserialize, Serialize};

use crate::codec::Message;
use crate::id::AgentId;

/// The motion of one step, tagged by `"type"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
#[non_exhaustive]
pub enum Motion {
    /// Move in a straight line to this pose during the step (position linear, heading
    /// turning the shorter way).
    Waypoint {
        /// Target x, map units.
        x: f64,
        /// Target y, map units.
        y: f64,
        /// Target heading, degrees.
        theta: f64,
    },
    /// Stay where you are for the step.
    Hold {
        /// For people: why (negotiating, waiting, runtime guard...).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        reason: Option<String>,
    },
}

/// The motion command of agent `id` for step `step`, on `cape/<fleet>/sim/<id>/cmd`.
///
/// | field | type | meaning |
/// |---|---|---|
/// | `v`, `id`, `seq` | | version, the agent, its sequence number |
/// | `step` | u64 | the step this command is for (the `Tick`'s) |
/// | `motion` | `{"type":"waypoint","x","y","theta"}` \| `{"type":"hold","reason"?}` | |
///
/// ```
/// use cape_protocol::{decode, Command, Motion};
/// let json = r#"{"v":1,"id":"car_1","seq":42,"step":42,"motion":{"type":"waypoint","x":1250.0,"y":980.5,"theta":90.0}}"#;
/// let c: Command = decode(json.as_bytes(), Some("car_1"))?;
/// assert!(matches!(c.motion, Motion::Waypoint { .. }));
/// let hold = r#"{"v":1,"id":"car_1","seq":43,"step":43,"motion":{"type":"hold"}}"#;
/// let c: Command = decode(hold.as_bytes(), Some("car_1"))?;
/// assert_eq!(c.motion, Motion::Hold { reason: None });
/// # Ok::<(), cape_protocol::DecodeError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Protocol version.
    pub v: u32,
    /// The agent commanding its vehicle.
    pub id: AgentId,
    /// Its sequence number.
    pub seq: u64,
    /// The step this command is for.
    pub step: u64,
    /// What to do during the step.
    pub motion: Motion,
}

impl Message for Command {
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
