//! The real agent (`cape_agent`) as an in-process [`AgentRunner`].
//!
//! `cape_agent::run_agent` is being written on `main`; until it lands,
//! [`real_agent_runner`] says so and `cape-sim run --in-process` refuses to start (use
//! `--scripted` for the simulator's stand-in agents).

use crate::launch::AgentRunner;
use std::sync::Arc;

/// Why there is no in-process real agent yet.
pub const RUN_AGENT_PENDING: &str =
    "cape_agent::run_agent is not on main yet: --in-process needs it (use --scripted for stand-in agents)";

/// The in-process runner of the real agent with `method` (`cape` by default).
pub fn real_agent_runner(method: Option<&str>) -> Result<Arc<dyn AgentRunner>, String> {
    let _ = method;
    Err(RUN_AGENT_PENDING.to_string())
}
