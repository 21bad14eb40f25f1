//! The CaPE vehicle agent: the process every vehicle runs.
//!
//! It owns the vehicle's Zenoh session, announces its pose, keeps the peer table, drives the
//! negotiation state machine and the CaPE round, and executes through a [`body::Body`].

pub mod agent;
pub mod body;
pub mod cape;
pub mod guard;
pub mod lifecycle;
pub mod llm;
pub mod net;
pub mod peers;
pub mod zenoh_config;

pub use agent::{run_agent, AgentError, AgentOptions, AgentReport, BodyKind, Outcome, RobotKeys};
pub use cape::{Languages, Method};
