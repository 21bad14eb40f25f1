//! CaPE fleet negotiation: the sans-IO session state machine (and, later, goal inference,
//! language backends and prompts).
//!
//! # Code map
//!
//! - [`Negotiator`] (in [`negotiator`]): one agent's state machine. Inputs: poses, peer
//!   loss, session messages, this agent's utterance, execution steps, the passing of time.
//!   Outputs: [`Action`]s.
//! - [`rules`]: the pure, deterministic rules: the group, the opener, precedence between
//!   overlapping sessions. The id and turn-order rules are wire rules and live in
//!   [`cape_protocol::session`].
//! - [`action`]: [`Action`] and what it carries ([`SpeakRequest`], [`RoundOutcome`]).
//! - [`config`]: [`Config`], with the design's defaults.
//! - [`time`]: [`Millis`], the clock reading every input carries.
//!
//! # How a caller drives it
//!
//! ```
//! use cape_negotiation::{Action, Config, Millis, Negotiator};
//! use cape_protocol::{AgentId, Pose};
//!
//! let car_1 = AgentId::new("car_1")?;
//! let car_2 = AgentId::new("car_2")?;
//! let mut n = Negotiator::new(car_1.clone(), Config::default())?;
//! n.on_own_pose(&Pose::new(car_1.clone(), 0, 0.0, 0.0, 0.0).at_step(5), Millis(0));
//! n.on_peer_pose(&Pose::new(car_2.clone(), 0, 500.0, 0.0, 180.0).at_step(5), Millis(0));
//! // 500 apart and car_1 < car_2: car_1 will open once the trigger has settled.
//! assert_eq!(n.next_wakeup(), Some(Millis(100)));
//! let actions = n.tick(Millis(100));
//! assert!(matches!(&actions[0], Action::Publish(_)));
//! assert!(matches!(&actions[1], Action::Hold { .. }));
//! assert!(n.is_negotiating());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! The caller (the agent crate) publishes every [`Action::Publish`] on
//! [`cape_protocol::keys::session`]`(fleet, msg.session())`, feeds every decoded message of
//! `cape/<fleet>/session/*` to [`Negotiator::on_session_message`], answers
//! [`Action::Speak`] with [`Negotiator::submit_utterance`], runs CaPE on
//! [`Action::RoundComplete`], reports each execution step with
//! [`Negotiator::on_execution_step`], and calls [`Negotiator::tick`] at
//! [`Negotiator::next_wakeup`].
//!
//! # The protocol (design §7), rule by rule
//!
//! 1. **Same code everywhere, no coordinator.** Every decision below is a deterministic
//!    function of what the agent itself sees: poses on the wire, its own cooldowns and hold
//!    count, and session messages on the wire. Nobody elects anybody; no third party is
//!    consulted. Ties are broken by id order (byte-wise), which every agent computes the same.
//! 2. **Trigger and group.** Agent `a` is triggered when some live peer `p`, not busy in a
//!    session of others, is within `trigger_radius` and has no cooldown with `a`. The group
//!    is the connected component of `a` in the within-radius graph of the poses `a` knows
//!    ([`rules::group`]). **Opener rule:** of each trigger pair the smaller id opens
//!    ([`rules::opens_now`]): both ends of a pair see the same distance and cooldown, so
//!    exactly one of them opens without any message. The opener waits `settle_ms` (100 ms)
//!    of continuous trigger first, so that the poses of the whole group for this step have
//!    arrived. A triggered agent that is the larger id of all its pairs waits
//!    `open_grace_ms` (500 ms) more and then opens itself, in case views differ.
//!    The opener writes the member list into the `SessionOpen`; the members take it from
//!    there, so they agree on it whatever their own views were. The session id
//!    ([`cape_protocol::session::derive_session_id`]) is a hash of round, trigger step and
//!    members, so two agents that open for the same group at the same step open *the same*
//!    session. The turn order is the sorted members rotated by a hash of the members plus
//!    the round ([`cape_protocol::session::turn_order`]); decoding rejects an open whose id
//!    or order breaks the rule.
//! 3. **Turns.** Members hold ([`Action::Hold`]) from joining until the round ends. Turn `k`
//!    belongs to `turn_order[k]`; it ends when that member's utterance arrives, when its
//!    deadline (`turn_ms` of the open, default 2000 ms) passes, or at once when the member's
//!    liveliness is lost or it aborted. The next turn starts then (at the deadline instant
//!    for a silent turn), so a session ends at most members × `turn_ms` after joining,
//!    however late the caller ticks. An utterance for a later turn moves the round on to
//!    the turn after it (the speaker had already skipped the turns between); a late
//!    utterance for a skipped turn is still recorded. Each member ends the round on its own
//!    turn accounting; the opener's `close` with reason `completed` is for observers only,
//!    so a close that overtakes the last utterance cannot cut a member's round short.
//! 4. **One session at a time; precedence.** An agent is in at most one session. An open
//!    that shares a member with the agent's session is resolved by
//!    [`rules::takes_precedence`]: the higher round wins, then the smaller session id. A
//!    member of the loser that is in the winner leaves the loser (publishing a `close` with
//!    reason `superseded`, which makes the loser's other members abandon it too) and joins
//!    the winner; one that is not goes idle and retries after it, since the winner's
//!    members are busy until it ends. Every agent ranks two opens the same way, so all end up
//!    in the same winner.
//! 5. **After the round** every member gets the same [`RoundOutcome`] (when it heard the
//!    same utterances): members, priority order, utterances in turn order, skipped members.
//!    Each pair of members then has `cooldown_steps` execution steps of cooldown.
//! 6. **Only language crosses the wire**: the negotiator sends opens, utterance texts and
//!    closes, nothing about goals or paths.
//! 7. **Logging**: every outcome, abandonment and ignored message is an [`Action`] the
//!    agent writes to its decision log.
//! 8. (Conditioning predictions on what was said is the planner's and the backend's job;
//!    the outcome gives them the utterances and the agreed priority order.)
//! 9. **Liveness.** The priority order is the turn order, identical on all members, so the
//!    instruction rule can never make two members both yield or both go. It is stable from
//!    one session of a group to the next (it depends on members and round only), so plans
//!    do not flip-flop. An agent that has held for `max_hold_steps` consecutive execution
//!    steps opens, once its cooldown is over, with the round raised by one: the order
//!    rotates by one place, and a raised round takes precedence over an ordinary open made
//!    at the same time. Rounds are remembered per peer, so the rotation persists.
//! 10. (The runtime guard is the agent's; its holds count towards `max_hold_steps` through
//!     [`Negotiator::on_execution_step`].)
//!
//! # Architecture invariants
//!
//! - **Sans-IO.** The state machine never sleeps, spawns, opens sockets or reads a clock;
//!   it takes events and a [`Millis`] reading and returns actions. A test scans its sources
//!   for `std::thread`, `std::net`, `std::time`, `sleep(`, `Instant::now`, `SystemTime`,
//!   `tokio`, `zenoh` and `HashMap`.
//! - **Deterministic.** Same inputs, same outputs: ordered maps only, no randomness, a
//!   specified hash. Tests run several negotiators on an in-memory bus under a fake clock
//!   and check that runs repeat exactly.
//! - **Bounded.** Memory of ended sessions is capped; a session ends within members ×
//!   turn deadline; observed sessions of others expire after (members + 1) × their turn
//!   deadline even if their close is lost.
//! - Depends on `cape-protocol` only (not on the planner, not on Zenoh).

pub mod action;
pub mod backend;
pub mod config;
pub mod negotiator;
pub mod offline;
pub mod openai;
pub mod rules;
pub mod time;

pub use action::{
    AbandonReason, Action, IgnoreReason, Refused, RoundOutcome, SpeakRequest, SubmitError,
};
pub use config::{Config, ConfigError};
pub use negotiator::Negotiator;
pub use time::Millis;
