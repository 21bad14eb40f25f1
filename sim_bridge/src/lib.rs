//! The simulated parking lot, its Zenoh bridge to agents, the launcher and the evaluation
//! harness (`cape-sim`). Filled in by the simulator work (see ARCHITECTURE.md); today it only
//! fixes its place in the layering.
