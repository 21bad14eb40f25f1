//! The simulated parking lot, its Zenoh bridge to agents, the launcher and the run folder
//! (`cape-sim`, design §9, §11, §12).
//!
//! # Code map
//! - [`world`]: the physical world, sans-IO and deterministic: true poses, the motion model,
//!   swept collisions, goal arrival, end conditions, per-vehicle counters.
//! - [`check`]: the simulator's footprint-level checks of a fleet file, run before anything
//!   starts.
//! - [`bridge`]: the lockstep (and real-time) clock over Zenoh: ticks, true states,
//!   commands, liveliness, poses and decisions.
//! - [`launch`]: `cape-sim run` as a library call: Zenoh session, agents as child
//!   processes or in-process tasks, waiting for them, cleaning them up, the run folder.
//! - [`record`]: the trace, the decisions and `metrics.json`.
//! - [`runfolder`], [`replay`], [`render`]: the files of a run folder.
//! - [`optimal`]: each vehicle's steps when alone on the map.
//! - [`bench`]: `cape-sim bench`: a suite's episodes under each method, in parallel, and the
//!   results table.
//! - [`scripted`]: a scripted stand-in agent for tests and benchmarks.
//! - [`status`]: the terminal's status line and summary table.
//!
//! # Architecture invariants
//! - The simulator plays physics only: it never tells an agent what to do, and it meets the
//!   agents only through `cape-protocol` messages on the keys of `cape_protocol::keys`.
//! - [`world`] does no I/O and reads no clock: the same actions give the same trace.
//! - No input an agent sends can make the simulator panic or wait forever: every message is
//!   decoded and checked, every wait is bounded.
//! - Geometry comes from `cape_planner` (the one motion model, the collision checks); this
//!   crate measures nothing itself.

pub mod agent;
pub mod bench;
pub mod bridge;
pub mod check;
pub mod launch;
pub mod optimal;
pub mod record;
pub mod render;
pub mod replay;
pub mod runfolder;
pub mod scripted;
pub mod status;
pub mod world;

pub use bridge::{Bridge, BridgeError, ClockMode, ClockOptions, Progress};
pub use launch::{run, AgentLaunch, AgentRunner, RunError, RunOptions, RunOutcome, Shutdown};
pub use record::{Metrics, Recording, TraceLine};
pub use world::{Outcome, SimWorld};
