//! The offline language backend (WIP).
pub mod goals;
pub mod utterance;
