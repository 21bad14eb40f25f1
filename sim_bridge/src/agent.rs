//! The real agent (`cape_agent::run_agent`) as an in-process [`AgentRunner`]: each vehicle's
//! agent a tokio task on its own Zenoh session, with the simulator body.

use crate::launch::{AgentRunner, Shutdown};
use cape_agent::{run_agent, AgentOptions, BodyKind, Method};
use cape_planner::fleet::Fleet;
use cape_protocol::AgentId;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;

/// Runs `cape_agent::run_agent` with [`BodyKind::Sim`] and a method.
#[derive(Debug, Clone, Copy, Default)]
pub struct CapeAgentRunner {
    /// How the agents decide.
    pub method: Method,
}

impl AgentRunner for CapeAgentRunner {
    fn run(
        &self,
        fleet: Arc<Fleet>,
        id: AgentId,
        seed: u64,
        session: zenoh::Session,
        shutdown: Shutdown,
    ) -> Pin<Box<dyn Future<Output = Result<(), String>> + Send>> {
        let opts = AgentOptions {
            fleet,
            id,
            body: BodyKind::Sim,
            method: self.method,
            languages: None,
            seed,
            clock: None,
            robot_keys: None,
        };
        Box::pin(async move {
            run_agent(opts, session, shutdown.wait())
                .await
                .map(|report| {
                    tracing::debug!(id = %report.id, outcome = ?report.outcome, steps = report.steps, "agent done");
                })
                .map_err(|e| e.to_string())
        })
    }
}

/// The in-process runner of the real agent with `method` (`cape` when `None`); Err names
/// the accepted methods.
pub fn real_agent_runner(method: Option<&str>) -> Result<Arc<dyn AgentRunner>, String> {
    let method = match method {
        Some(m) => m.parse::<Method>()?,
        None => Method::default(),
    };
    Ok(Arc::new(CapeAgentRunner { method }))
}
