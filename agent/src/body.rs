//! Bodies: how the agent moves (§8). The agent decides; the body says where the vehicle is at
//! each step and carries out the step's motion.
//!
//! - [`KinematicBody`]: the agent integrates its own motion at `step_hz` (demos and tests
//!   without a simulator), or on a [`StepClock`] shared by every body in the process, which
//!   steps them together (lockstep without a simulator: tests and in-process demos).
//! - [`SimBody`]: the simulator's `sim/<id>` keys (lockstep or real time, the simulator's
//!   clock).
//! - [`RobotBody`]: a real robot, through a small adapter on its stack: the pose comes in on
//!   one Zenoh key ([`cape_protocol::RobotPose`]), each step's verified waypoint goes out on
//!   another ([`cape_protocol::Command`]), at `step_hz`.

use cape_planner::geom::{Pose, VehicleParams};
use cape_protocol::Motion;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;
use tokio::sync::{mpsc, watch};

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

impl<B: Body> Body for &mut B {
    fn next_step(
        &mut self,
    ) -> impl std::future::Future<Output = Result<StepStart, BodyError>> + Send {
        (**self).next_step()
    }

    fn command(
        &mut self,
        step: u64,
        motion: &Motion,
    ) -> impl std::future::Future<Output = Result<(), BodyError>> + Send {
        (**self).command(step, motion)
    }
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
    ticks: Ticks,
}

/// What starts a kinematic body's steps.
#[derive(Debug)]
enum Ticks {
    /// Its own timer.
    Timer(tokio::time::Interval),
    /// A clock shared with other bodies.
    Shared(ClockSeat),
}

/// A step clock shared by kinematic bodies in one process: step k + 1 starts once every
/// body on the clock has been commanded for step k, or when `deadline` has passed since step
/// k started (so a wedged agent cannot stop the others). The vehicles step together, as in
/// the simulator's lockstep, and no outcome depends on how fast the machine is.
#[derive(Debug, Clone)]
pub struct StepClock {
    shared: Arc<ClockShared>,
}

#[derive(Debug)]
struct ClockShared {
    state: Mutex<ClockState>,
    step: watch::Sender<u64>,
}

#[derive(Debug, Default)]
struct ClockState {
    /// The current step.
    step: u64,
    /// Seats on the clock (one per body).
    seats: BTreeSet<u64>,
    /// Seats commanded for the current step.
    done: BTreeSet<u64>,
    next_seat: u64,
    /// While paused the clock stays at its step.
    paused: bool,
    /// Where each named body stood at the start of each step it was handed, by name: the
    /// ground truth a test measures the fleet's separation on (poses on the wire can be
    /// lost or late; this cannot).
    stood: BTreeMap<String, Vec<(u64, Pose)>>,
}

impl StepClock {
    /// A clock at step 1. Must be called within a Tokio runtime: a task advances the clock
    /// past a step whose bodies are not all commanded by `deadline`; it ends with the last
    /// handle to the clock.
    pub fn start(deadline: Duration) -> StepClock {
        Self::with_state(deadline, 1, false)
    }

    /// A clock before its first step: bodies may take their seats, and step 1 starts on
    /// [`resume`](Self::resume), so a fleet starts together and no vehicle's first pose
    /// goes out before every vehicle listens.
    pub fn paused(deadline: Duration) -> StepClock {
        Self::with_state(deadline, 0, true)
    }

    fn with_state(deadline: Duration, step: u64, paused: bool) -> StepClock {
        let (tx, _) = watch::channel(step);
        let shared = Arc::new(ClockShared {
            state: Mutex::new(ClockState {
                step,
                paused,
                ..ClockState::default()
            }),
            step: tx,
        });
        let weak = Arc::downgrade(&shared);
        let mut steps = shared.step.subscribe();
        tokio::spawn(async move {
            loop {
                let seen = *steps.borrow_and_update();
                match tokio::time::timeout(deadline, steps.changed()).await {
                    Ok(Ok(())) => continue,
                    Ok(Err(_)) => return,
                    Err(_) => {
                        let Some(shared) = weak.upgrade() else { return };
                        let mut st = shared.lock();
                        if st.step == seen && !st.paused {
                            tracing::warn!(
                                step = seen,
                                ?deadline,
                                "step clock: a body missed the deadline; stepping on"
                            );
                            shared.advance(&mut st);
                        }
                    }
                }
            }
        });
        StepClock { shared }
    }

    /// The current step.
    pub fn step(&self) -> u64 {
        self.shared.lock().step
    }

    /// How many bodies are on the clock.
    pub fn bodies(&self) -> usize {
        self.shared.lock().seats.len()
    }

    /// Where each body stood at the start of every step it was handed, by the name it
    /// joined with, in step order.
    pub fn stood(&self) -> BTreeMap<String, Vec<(u64, Pose)>> {
        self.shared.lock().stood.clone()
    }

    /// Keeps the clock at its step (bodies may join, and be commanded, but the next step
    /// does not start) until [`resume`](Self::resume).
    pub fn pause(&self) {
        self.shared.lock().paused = true;
    }

    /// Lets the clock go on (a clock created [`paused`](Self::paused) starts step 1).
    pub fn resume(&self) {
        let mut st = self.shared.lock();
        st.paused = false;
        if st.step == 0 {
            self.shared.advance(&mut st);
        } else {
            self.shared.advance_if_all_done(&mut st);
        }
    }

    fn seat(&self, name: &str) -> ClockSeat {
        let mut st = self.shared.lock();
        let id = st.next_seat;
        st.next_seat += 1;
        st.seats.insert(id);
        ClockSeat {
            id,
            name: name.to_string(),
            clock: self.clone(),
            steps: self.shared.step.subscribe(),
            last: 0,
        }
    }
}

impl ClockShared {
    fn lock(&self) -> std::sync::MutexGuard<'_, ClockState> {
        // The state is a few sets: a panic elsewhere cannot leave it half-updated.
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn advance(&self, st: &mut ClockState) {
        st.step += 1;
        st.done.clear();
        self.step.send_replace(st.step);
    }

    /// Advances if every seat has been commanded (and there is a seat at all).
    fn advance_if_all_done(&self, st: &mut ClockState) {
        if !st.paused && !st.seats.is_empty() && st.seats.is_subset(&st.done) {
            self.advance(st);
        }
    }
}

/// One body's place on a [`StepClock`]; leaving (drop) frees the others from waiting for it.
#[derive(Debug)]
struct ClockSeat {
    id: u64,
    /// The body's name in [`StepClock::stood`].
    name: String,
    clock: StepClock,
    steps: watch::Receiver<u64>,
    /// The last step handed to the body.
    last: u64,
}

impl ClockSeat {
    async fn next(&mut self) -> Result<u64, BodyError> {
        loop {
            let now = *self.steps.borrow_and_update();
            // (Step 0 is a paused clock's wait before the first step.)
            if now > self.last {
                self.last = now;
                return Ok(now);
            }
            if self.steps.changed().await.is_err() {
                return Err(BodyError::ClockStopped);
            }
        }
    }

    /// Records where the body stands at the start of `step`.
    fn stands(&self, step: u64, pose: Pose) {
        let mut st = self.clock.shared.lock();
        st.stood
            .entry(self.name.clone())
            .or_default()
            .push((step, pose));
    }

    /// Marks this seat commanded for `step`; false when the clock has already left that
    /// step (the command is too late to count).
    fn commanded(&self, step: u64) -> bool {
        let shared = &self.clock.shared;
        let mut st = shared.lock();
        if st.step != step {
            return false;
        }
        st.done.insert(self.id);
        shared.advance_if_all_done(&mut st);
        true
    }
}

impl Drop for ClockSeat {
    fn drop(&mut self) {
        let shared = &self.clock.shared;
        let mut st = shared.lock();
        st.seats.remove(&self.id);
        st.done.remove(&self.id);
        shared.advance_if_all_done(&mut st);
    }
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
            ticks: Ticks::Timer(interval),
        }
    }

    /// A body at `start` that steps on `clock`, with every other body on it; `name` is its
    /// name in [`StepClock::stood`].
    pub fn on_clock(start: Pose, vehicle: &VehicleParams, clock: &StepClock, name: &str) -> Self {
        KinematicBody {
            pose: start,
            target: None,
            step: 0,
            max_step: vehicle.max_step,
            ticks: Ticks::Shared(clock.seat(name)),
        }
    }

    /// The pose at the start of the current step.
    pub fn pose(&self) -> Pose {
        self.pose
    }
}

impl Body for KinematicBody {
    async fn next_step(&mut self) -> Result<StepStart, BodyError> {
        let step = match &mut self.ticks {
            Ticks::Timer(interval) => {
                interval.tick().await;
                self.step + 1
            }
            Ticks::Shared(seat) => seat.next().await?,
        };
        if let Some(t) = self.target.take() {
            self.pose = t;
        }
        if let Ticks::Shared(seat) = &self.ticks {
            seat.stands(step, self.pose);
        }
        self.step = step;
        Ok(StepStart {
            step: self.step,
            pose: self.pose,
            status: None,
        })
    }

    async fn command(&mut self, step: u64, motion: &Motion) -> Result<(), BodyError> {
        // On a shared clock, as in the simulator: a command for a step the clock has left
        // (it passed the step's deadline) is dropped and the vehicle holds. Its peers, seeing
        // its pose lag, take it as standing; a late move would make that wrong.
        if let Ticks::Shared(seat) = &self.ticks {
            if !seat.commanded(step) {
                tracing::debug!(step, "command for a step the clock has left: dropped");
                return Ok(());
            }
        }
        self.set_target(motion);
        Ok(())
    }
}

impl KinematicBody {
    fn set_target(&mut self, motion: &Motion) {
        if let Motion::Waypoint { x, y, theta } = motion {
            let target = Pose::new(*x, *y, *theta);
            if !target.is_finite() {
                return;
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
    }
}

/// Puts one vehicle's [`cape_protocol::Command`]s on its command key, numbered by its own
/// sequence counter: what the simulator body and the robot body share.
struct CommandSender {
    publisher: zenoh::pubsub::Publisher<'static>,
    id: cape_protocol::AgentId,
    seq: cape_protocol::SeqCounter,
}

impl CommandSender {
    fn new(id: cape_protocol::AgentId, publisher: zenoh::pubsub::Publisher<'static>) -> Self {
        CommandSender {
            publisher,
            id,
            seq: cape_protocol::SeqCounter::starting_at(0),
        }
    }

    async fn send(&mut self, step: u64, motion: &Motion) -> Result<(), BodyError> {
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

/// A robot's latest reported pose and when it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotFix {
    /// What the adapter reported.
    pub pose: cape_protocol::RobotPose,
    /// When it arrived, on this machine's clock.
    pub received: std::time::Instant,
}

/// A real robot: each step (at `step_hz`, on the agent's clock) starts from the latest pose
/// the robot's adapter reported, and the step's motion goes to the adapter as a
/// [`cape_protocol::Command`]: a waypoint at most `max_step` away, already verified and
/// checked by the runtime guard, or a hold.
///
/// The agent never plans from a pose it cannot trust: while the robot has reported nothing,
/// or nothing for longer than `max_pose_age`, no step starts, and the robot is told to hold
/// once per tick with the reason (a robot stack should also stop by itself when commands
/// stop coming).
pub struct RobotBody {
    fixes: watch::Receiver<Option<RobotFix>>,
    commands: CommandSender,
    interval: tokio::time::Interval,
    step: u64,
    max_pose_age: Duration,
    /// Whether the robot's pose was usable at the last tick (to log changes once).
    fresh: bool,
}

impl RobotBody {
    /// A body fed by `fixes`, commanding through `publisher`, stepping `step_hz` times a
    /// second, trusting a robot pose for `max_pose_age`.
    pub fn new(
        id: cape_protocol::AgentId,
        fixes: watch::Receiver<Option<RobotFix>>,
        publisher: zenoh::pubsub::Publisher<'static>,
        step_hz: f64,
        max_pose_age: Duration,
    ) -> Self {
        let period = Duration::from_secs_f64(1.0 / step_hz.clamp(0.1, 1000.0));
        let mut interval = tokio::time::interval(period);
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        RobotBody {
            fixes,
            commands: CommandSender::new(id, publisher),
            interval,
            step: 0,
            max_pose_age,
            fresh: true,
        }
    }

    /// Tells the robot to hold: the agent is stopping.
    pub async fn stop(&mut self, step: u64) {
        let hold = Motion::Hold {
            reason: Some("agent stopping".to_string()),
        };
        if let Err(e) = self.commands.send(step, &hold).await {
            tracing::warn!(id = %self.commands.id, error = %e, "could not tell the robot to hold");
        }
    }
}

impl Body for RobotBody {
    async fn next_step(&mut self) -> Result<StepStart, BodyError> {
        loop {
            self.interval.tick().await;
            let fix = *self.fixes.borrow();
            let why = match fix {
                Some(f) if f.received.elapsed() <= self.max_pose_age => {
                    if !self.fresh {
                        tracing::info!(id = %self.commands.id, "robot pose fresh again: stepping");
                    }
                    self.fresh = true;
                    self.step += 1;
                    let p = f.pose;
                    return Ok(StepStart {
                        step: self.step,
                        pose: Pose::new(p.x, p.y, p.theta),
                        status: None,
                    });
                }
                Some(f) => format!(
                    "no robot pose for {:.1} s (max age {:.1} s)",
                    f.received.elapsed().as_secs_f64(),
                    self.max_pose_age.as_secs_f64()
                ),
                None => "no robot pose yet".to_string(),
            };
            if self.fresh {
                tracing::warn!(id = %self.commands.id, reason = %why, "robot body: holding");
            }
            self.fresh = false;
            let hold = Motion::Hold { reason: Some(why) };
            self.commands.send(self.step, &hold).await?;
        }
    }

    async fn command(&mut self, step: u64, motion: &Motion) -> Result<(), BodyError> {
        self.commands.send(step, motion).await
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
    commands: CommandSender,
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
            commands: CommandSender::new(id, publisher),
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
        self.commands.send(step, motion).await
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

    #[tokio::test(start_paused = true)]
    async fn on_a_shared_clock_a_command_too_late_for_its_step_is_dropped() {
        let v = VehicleParams::default();
        let clock = StepClock::start(Duration::from_millis(100));
        let mut b = KinematicBody::on_clock(Pose::new(0.0, 0.0, 0.0), &v, &clock, "car_1");
        let to = |x: f64| Motion::Waypoint {
            x,
            y: 0.0,
            theta: 0.0,
        };
        assert_eq!(b.next_step().await.unwrap().step, 1);
        // The deadline passes: the clock moves on without this body's command.
        tokio::time::sleep(Duration::from_millis(250)).await;
        assert!(clock.step() > 1);
        b.command(1, &to(100.0)).await.unwrap();
        let s = b.next_step().await.unwrap();
        assert_eq!(s.pose.x, 0.0, "a late command moved the body: {s:?}");
        // A command in time moves it.
        b.command(s.step, &to(100.0)).await.unwrap();
        assert_eq!(b.next_step().await.unwrap().pose.x, 100.0);
    }
}
