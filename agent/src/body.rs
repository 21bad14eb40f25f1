//! Bodies: how the agent moves (§8). The agent decides; the body says where the vehicle is at
//! each step and carries out the step's motion.
//!
//! - [`KinematicBody`]: the agent integrates its own motion at `step_hz` (demos and tests
//!   without a simulator).
//! - [`SimBody`]: the simulator's `sim/<id>` keys (lockstep or real time, the simulator's
//!   clock).

use cape_planner::geom::{Pose, VehicleParams};
use cape_protocol::Motion;
use std::time::Duration;
use tokio::sync::mpsc;

/// The start of one execution step, as the body reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepStart {
    /// The step number.
    pub step: u64,
    /// Where the vehicle is at the start of the step.
    pub pose: Pose,
    /// The simulator's word on the vehicle, for a simulated body.
    pub status: Option<cape_protocol::VehicleStatus>,
}

/// Why a body cannot go on.
#[derive(Debug, thiserror::Error)]
pub enum BodyError {
    /// The simulator's clock stopped (its session closed, or the episode ended).
    #[error("the simulator clock stopped")]
    ClockStopped,
    /// A command could not be sent.
    #[error("cannot send the command: {0}")]
    Send(String),
}

/// A vehicle body. `next_step` must be cancel-safe: the agent awaits it in a `select!`.
pub trait Body: Send {
    /// Waits for the next execution step.
    fn next_step(
        &mut self,
    ) -> impl std::future::Future<Output = Result<StepStart, BodyError>> + Send;

    /// Carries out the motion for `step` (the one `next_step` returned).
    fn command(
        &mut self,
        step: u64,
        motion: &Motion,
    ) -> impl std::future::Future<Output = Result<(), BodyError>> + Send;
}

/// A body that integrates its own motion at a fixed rate: each step it moves to the
/// commanded waypoint (never further than `max_step`) or holds. The move takes the whole
/// step: the pose reported at the start of the next step is where the command led.
#[derive(Debug)]
pub struct KinematicBody {
    pose: Pose,
    /// Where the current step's command leads.
    target: Option<Pose>,
    step: u64,
    max_step: f64,
    interval: tokio::time::Interval,
}

impl KinematicBody {
    /// A body at `start`, stepping `step_hz` times a second.
    pub fn new(start: Pose, vehicle: &VehicleParams, step_hz: f64) -> Self {
        let period = Duration::from_secs_f64(1.0 / step_hz.clamp(0.1, 1000.0));
        let mut interval = tokio::time::interval(period);
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        KinematicBody {
            pose: start,
            target: None,
            step: 0,
            max_step: vehicle.max_step,
            interval,
        }
    }

    /// The pose at the start of the current step.
    pub fn pose(&self) -> Pose {
        self.pose
    }
}

impl Body for KinematicBody {
    async fn next_step(&mut self) -> Result<StepStart, BodyError> {
        self.interval.tick().await;
        if let Some(t) = self.target.take() {
            self.pose = t;
        }
        self.step += 1;
        Ok(StepStart {
            step: self.step,
            pose: self.pose,
            status: None,
        })
    }

    async fn command(&mut self, _step: u64, motion: &Motion) -> Result<(), BodyError> {
        if let Motion::Waypoint { x, y, theta } = motion {
            let target = Pose::new(*x, *y, *theta);
            if !target.is_finite() {
                return Ok(());
            }
            let d = self.pose.distance(&target);
            // A body cannot jump: a longer command moves max_step towards the target.
            self.target = Some(if d <= self.max_step * (1.0 + 1e-9) {
                target
            } else {
                let f = self.max_step / d;
                Pose::new(
                    self.pose.x + (target.x - self.pose.x) * f,
                    self.pose.y + (target.y - self.pose.y) * f,
                    target.theta,
                )
            });
        }
        Ok(())
    }
}

/// What the simulator bridge feeds a [`SimBody`]: its clock and this vehicle's true state.
#[derive(Debug, Clone)]
pub enum SimInput {
    /// Tick `step`: the simulator waits for this step's command.
    Tick(cape_protocol::Tick),
    /// The true state of this vehicle.
    State(cape_protocol::VehicleState),
}

/// A body in the simulator: the pose is the simulator's, and each step's motion is a
/// [`cape_protocol::Command`] on `sim/<id>/cmd`.
pub struct SimBody {
    inputs: mpsc::Receiver<SimInput>,
    publisher: zenoh::pubsub::Publisher<'static>,
    id: cape_protocol::AgentId,
    seq: cape_protocol::SeqCounter,
    state: Option<cape_protocol::VehicleState>,
    last_tick: Option<u64>,
}

impl SimBody {
    /// A body fed by `inputs` that publishes commands with `publisher` (declared on this
    /// vehicle's `sim/<id>/cmd` key).
    pub fn new(
        id: cape_protocol::AgentId,
        inputs: mpsc::Receiver<SimInput>,
        publisher: zenoh::pubsub::Publisher<'static>,
    ) -> Self {
        SimBody {
            inputs,
            publisher,
            id,
            seq: cape_protocol::SeqCounter::starting_at(0),
            state: None,
            last_tick: None,
        }
    }
}

impl Body for SimBody {
    async fn next_step(&mut self) -> Result<StepStart, BodyError> {
        loop {
            match self.inputs.recv().await {
                None => return Err(BodyError::ClockStopped),
                Some(SimInput::State(s)) => self.state = Some(s),
                Some(SimInput::Tick(t)) => {
                    if self.last_tick.is_some_and(|l| t.step <= l) {
                        continue;
                    }
                    let Some(state) = &self.state else {
                        // No state yet: this vehicle is not in the world at this tick.
                        continue;
                    };
                    self.last_tick = Some(t.step);
                    return Ok(StepStart {
                        step: t.step,
                        pose: Pose::new(state.x, state.y, state.theta),
                        status: Some(state.status),
                    });
                }
            }
        }
    }

    async fn command(&mut self, step: u64, motion: &Motion) -> Result<(), BodyError> {
        let cmd = cape_protocol::Command {
            v: cape_protocol::PROTOCOL_VERSION,
            id: self.id.clone(),
            seq: self.seq.next_seq(),
            step,
            motion: motion.clone(),
        };
        self.publisher
            .put(cape_protocol::encode(&cmd))
            .await
            .map_err(|e| BodyError::Send(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(start_paused = true)]
    async fn kinematic_moves_at_most_max_step() {
        let v = VehicleParams::default();
        let mut b = KinematicBody::new(Pose::new(0.0, 0.0, 0.0), &v, 5.0);
        let to = |x: f64| Motion::Waypoint {
            x,
            y: 0.0,
            theta: 0.0,
        };
        assert_eq!(b.next_step().await.unwrap().step, 1);
        b.command(1, &to(100.0)).await.unwrap();
        // The move takes the whole step: it shows at the next step's start.
        assert_eq!(b.pose().x, 0.0);
        assert_eq!(b.next_step().await.unwrap().pose.x, 100.0);
        b.command(2, &to(1100.0)).await.unwrap();
        let s = b.next_step().await.unwrap();
        assert!(
            (s.pose.x - 250.0).abs() < 1e-9,
            "clamped to max_step: {s:?}"
        );
        b.command(3, &Motion::Hold { reason: None }).await.unwrap();
        let s = b.next_step().await.unwrap();
        assert!((s.pose.x - 250.0).abs() < 1e-9);
        assert_eq!(s.step, 4);
    }
}
