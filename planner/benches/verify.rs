//! Verifier benchmarks (filled by the verifier work).
fn main() {}
