//! Negotiation parameters.

use serde::{Deserialize, Serialize};

/// Parameters of the negotiation state machine. Every agent of a fleet should use the same
/// values (they come from the fleet file's `[world]` table); the turn deadline actually used
/// by a session is the one its opener wrote into the `SessionOpen`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// A peer closer than this (map units, centre to centre) triggers a session (design
    /// §7.2; default 700).
    pub trigger_radius: f64,
    /// Deadline of each turn, milliseconds of the caller's clock (default 2000). A member
    /// silent that long is skipped.
    pub turn_deadline_ms: u64,
    /// Execution steps after a completed round during which two of its members do not open
    /// a new session with each other (default 3).
    pub cooldown_steps: u32,
    /// Consecutive held execution steps after which this agent re-opens negotiation with
    /// the priority rotated, once the cooldown is over (design §7.9; default 10). 0 turns
    /// the liveness rule off (for tests and ablations only).
    pub max_hold_steps: u32,
    /// How long a trigger must hold before the opener opens, ms (default 100): the poses
    /// of one step arrive one by one, and waiting this long lets the opener see the whole
    /// group rather than the first peer it heard from.
    pub settle_ms: u64,
    /// How much longer a triggered agent that is not the smaller id of any trigger pair
    /// waits for the expected opener before opening itself, ms (default 500). Covers views
    /// that disagree (a stale pose, an asymmetric cooldown).
    pub open_grace_ms: u64,
    /// Largest group that is opened; a larger connected group keeps this agent and its
    /// nearest peers (default and maximum: [`cape_protocol::MAX_MEMBERS`]).
    pub max_members: usize,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            trigger_radius: 700.0,
            turn_deadline_ms: 2000,
            cooldown_steps: 3,
            max_hold_steps: 10,
            settle_ms: 100,
            open_grace_ms: 500,
            max_members: cape_protocol::MAX_MEMBERS,
        }
    }
}

/// Why a [`Config`] is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// `trigger_radius` is not a finite, non-negative number.
    #[error("trigger_radius must be finite and >= 0, got {0}")]
    TriggerRadius(f64),
    /// `turn_deadline_ms` is outside what a `SessionOpen` may carry.
    #[error("turn_deadline_ms must be in 1..={max}, got {got}", max = cape_protocol::MAX_TURN_MS)]
    TurnDeadline {
        /// The value given.
        got: u64,
    },
    /// `max_members` is outside 2..=MAX_MEMBERS.
    #[error("max_members must be in 2..={max}, got {got}", max = cape_protocol::MAX_MEMBERS)]
    MaxMembers {
        /// The value given.
        got: usize,
    },
}

impl Config {
    /// Checks the values; [`Negotiator::new`](crate::Negotiator::new) calls it.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.trigger_radius.is_finite() && self.trigger_radius >= 0.0) {
            return Err(ConfigError::TriggerRadius(self.trigger_radius));
        }
        if !(1..=cape_protocol::MAX_TURN_MS).contains(&self.turn_deadline_ms) {
            return Err(ConfigError::TurnDeadline {
                got: self.turn_deadline_ms,
            });
        }
        if !(2..=cape_protocol::MAX_MEMBERS).contains(&self.max_members) {
            return Err(ConfigError::MaxMembers {
                got: self.max_members,
            });
        }
        Ok(())
    }
}
