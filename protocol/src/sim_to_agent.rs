//! What the simulator publishes: the step clock and the true state of each vehicle.

use serde::{Deserialize, Serialize};

use crate::codec::Message;
use crate::id::AgentId;

/// The lockstep clock, published on `cape/<fleet>/sim/clock`: step `step` begins, and the
/// simulator waits at most `deadline_ms` for every live agent's [`Command`](crate::Command)
/// for it (a vehicle without one holds).
///
/// | field | type | meaning |
/// |---|---|---|
/// | `v`, `id`, `seq` | | version, the simulator's id, its sequence number |
/// | `step` | u64 | the step about to be executed |
/// | `deadline_ms` | u64 | how long the simulator waits for commands, ms from the tick |
///
/// ```
/// use cape_protocol::{decode, Tick};
/// let t: Tick = decode(br#"{"v":1,"id":"sim","seq":42,"step":42,"deadline_ms":5000}"#, None)?;
/// assert_eq!(t.step, 42);
/// # Ok::<(), cape_protocol::DecodeError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Tick {
    /// Protocol version.
    pub v: u32,
    /// The simulator.
    pub id: AgentId,
    /// Its sequence number.
    pub seq: u64,
    /// The step about to be executed.
    pub step: u64,
    /// How long the simulator waits for commands, ms from the tick.
    pub deadline_ms: u64,
}

impl Message for Tick {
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
        None
    }
}

/// What became of a vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum VehicleStatus {
    /// Driving (or holding) in the world.
    Active,
    /// Reached a parking goal; stays there as an obstacle.
    Arrived,
    /// Reached the exit and left the world.
    Exited,
    /// Collided with a vehicle or an obstacle.
    Collided,
    /// Its agent died (no liveliness, no commands).
    Crashed,
}

/// The true state of one vehicle after a step, published by the simulator on
/// `cape/<fleet>/sim/<vehicle>/state`.
///
/// | field | type | meaning |
/// |---|---|---|
/// | `v`, `id`, `seq` | | version, the simulator's id, its sequence number |
/// | `vehicle` | string | the vehicle; must equal the `<id>` of the key |
/// | `step` | u64 | the step just executed |
/// | `x`, `y`, `theta` | f64 | true pose, map frame, map units, degrees |
/// | `status` | `"active"` \| `"arrived"` \| `"exited"` \| `"collided"` \| `"crashed"` | |
///
/// ```
/// use cape_protocol::{decode, VehicleState, VehicleStatus};
/// let json = r#"{"v":1,"id":"sim","seq":84,"vehicle":"car_1","step":42,"x":1250.0,"y":830.5,"theta":-90.0,"status":"active"}"#;
/// let s: VehicleState = decode(json.as_bytes(), Some("car_1"))?;
/// assert_eq!(s.status, VehicleStatus::Active);
/// # Ok::<(), cape_protocol::DecodeError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    /// Protocol version.
    pub v: u32,
    /// The simulator.
    pub id: AgentId,
    /// Its sequence number.
    pub seq: u64,
    /// The vehicle this state is of.
    pub vehicle: AgentId,
    /// The step just executed.
    pub step: u64,
    /// True position along +x, map units.
    pub x: f64,
    /// True position along +y (down), map units.
    pub y: f64,
    /// True heading, degrees.
    pub theta: f64,
    /// What became of the vehicle.
    pub status: VehicleStatus,
}

impl Message for VehicleState {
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
        Some(self.vehicle.as_str())
    }
}
