//! Planner benchmarks.
fn main() {}
