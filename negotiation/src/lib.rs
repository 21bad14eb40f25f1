//! CaPE fleet negotiation.
pub mod backend;
pub mod offline;
