//! The CaPE vehicle agent: the process every vehicle runs.
//!
//! This crate will own the vehicle's Zenoh session, pose announcement, the peer table, and
//! drive negotiation and CaPE through a `Body`. It is filled in by the agent work (see
//! ARCHITECTURE.md); today it only fixes its place in the layering.
