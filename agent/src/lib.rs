//! The CaPE vehicle agent: the process every vehicle runs.
//!
//! It owns the vehicle's Zenoh session, announces its pose, keeps the peer table, drives the
//! negotiation state machine and the CaPE round, and executes through a [`body::Body`].

pub mod body;
pub mod guard;
pub mod net;
pub mod peers;
pub mod zenoh_config;
