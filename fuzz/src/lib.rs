//! The invariants the fuzz targets check, one module per target. Each module is also
//! compiled into a property test of the normal test suite (`#[path]` includes:
//! `protocol/tests/fuzz_mirror.rs`, `planner/tests/dsl_fuzz_mirror.rs`), so `cargo test`
//! checks exactly what the fuzzer checks, on the committed corpus and on generated inputs.
//!
//! A check panics (with the input's story) when an invariant breaks; libFuzzer reports the
//! panic as a crash and saves the input.

#![forbid(unsafe_code)]

pub mod dsl;
pub mod wire;
