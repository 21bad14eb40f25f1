//! RRT benchmarks (filled by the planner work).
fn main() {}
