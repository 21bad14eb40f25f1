//! The one in-process Zenoh harness every network test uses (after zenoh's own
//! `TestSessions`): sessions on 127.0.0.1 with OS-chosen ports and multicast off, a hub that
//! the others connect to, timeouts on every await, and an observer that records what the
//! fleet publishes so tests can assert on it.

use cape_agent::body::StepClock;
use cape_agent::{run_agent, AgentOptions, AgentReport, BodyKind, Method};
use cape_planner::collision::{footprint_gap, step_separation};
use cape_planner::fleet::Fleet;
use cape_planner::geom::{Footprint, Pose};
use cape_protocol::{decode, keys, AgentId, FleetId, Key, KeyKind, SessionMsg};
use std::collections::BTreeMap;
use std::future::IntoFuture;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Session;

/// The bound on any single await in a test.
pub const TIMEOUT: Duration = Duration::from_secs(60);

/// Awaits `f` within [`TIMEOUT`], panicking with `what` if it takes longer.
pub async fn within<T>(what: &str, f: impl IntoFuture<Output = T>) -> T {
    match tokio::time::timeout(TIMEOUT, f.into_future()).await {
        Ok(v) => v,
        Err(_) => panic!("timed out after {TIMEOUT:?}: {what}"),
    }
}

/// Logs to the test's output, filtered by `RUST_LOG` (nothing when unset). Safe to call
/// from every test.
pub fn init_logging() {
    if let Ok(filter) = tracing_subscriber::EnvFilter::try_from_default_env() {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_test_writer()
            .try_init();
    }
}

/// The repository's `fleet_configs/` folder.
pub fn fleet_configs() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../fleet_configs"))
}

/// A hub session (listening on an OS-chosen loopback port) and the endpoints to reach it.
pub async fn open_hub() -> (Session, Vec<String>) {
    let config = cape_agent::zenoh_config::loopback_peer(&[]).expect("loopback config");
    let hub = within("open hub", zenoh::open(config))
        .await
        .expect("open hub");
    let endpoints = cape_agent::zenoh_config::listen_endpoints(&hub).await;
    assert!(!endpoints.is_empty(), "hub has no TCP endpoint");
    (hub, endpoints)
}

/// A peer session connected to `endpoints`, itself listening on an OS-chosen port.
pub async fn open_peer(endpoints: &[String]) -> Session {
    let config = cape_agent::zenoh_config::loopback_peer(endpoints).expect("loopback config");
    within("open peer", zenoh::open(config))
        .await
        .expect("open peer")
}

/// What an observer saw.
#[derive(Debug, Default)]
pub struct Seen {
    /// Every pose, in arrival order.
    pub poses: Vec<cape_protocol::Pose>,
    /// When each pose arrived.
    pub pose_times: Vec<Instant>,
    /// The latest pose of each vehicle in the world.
    pub latest: BTreeMap<String, Pose>,
    /// Vehicles that left through the exit.
    pub exited: Vec<String>,
    /// Smallest footprint gap between any two vehicles' latest poses, and who. Each pose is
    /// paired with the others' latest as it arrives, so a pose delivered late meets a
    /// neighbour's from a later step: a gap that never was. For vehicles on a test clock,
    /// [`InProcessFleet::closest_approach`] is the truth.
    pub min_gap: Option<(f64, String, String)>,
    /// Every session message, in arrival order.
    pub sessions: Vec<SessionMsg>,
    /// When each session message arrived.
    pub session_times: Vec<Instant>,
    /// Every decision, in arrival order.
    pub decisions: Vec<cape_protocol::Decision>,
    /// When each decision arrived.
    pub decision_times: Vec<Instant>,
}

impl Seen {
    /// When the first session message matching `pred` arrived.
    pub fn received_at(&self, pred: impl Fn(&SessionMsg) -> bool) -> Option<Instant> {
        self.sessions
            .iter()
            .zip(&self.session_times)
            .find(|(m, _)| pred(m))
            .map(|(_, t)| *t)
    }
}

/// Records a fleet's poses, session traffic and decisions.
pub struct Observer {
    seen: Arc<Mutex<Seen>>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
    _liveliness: zenoh::pubsub::Subscriber<()>,
}

impl Observer {
    /// Subscribes on `session` to `fleet`'s traffic; gaps are measured with `footprint`. A
    /// vehicle whose liveliness goes away within a step of one of `exits` has left the world
    /// and is no longer measured against.
    pub async fn new(
        session: &Session,
        fleet: &str,
        footprint: Footprint,
        exits: Vec<Pose>,
        max_step: f64,
    ) -> Observer {
        let fleet = FleetId::new(fleet).expect("fleet id");
        let fleet_id = fleet.clone();
        let seen = Arc::new(Mutex::new(Seen::default()));
        let mut subs = vec![];
        let (s, f) = (seen.clone(), fleet.clone());
        subs.push(
            within(
                "subscribe poses",
                session
                    .declare_subscriber(KeyKind::AgentPose.subscription(&fleet))
                    .callback(move |sample| {
                        let Some(Key::AgentPose(id)) =
                            cape_protocol::parse_key(&f, sample.key_expr().as_str())
                        else {
                            return;
                        };
                        let Ok(p) = decode::<cape_protocol::Pose>(
                            &sample.payload().to_bytes(),
                            Some(id.as_str()),
                        ) else {
                            return;
                        };
                        let pose = Pose::new(p.x, p.y, p.theta);
                        let mut seen = s.lock().expect("observer lock");
                        if seen.exited.iter().any(|e| e == id.as_str()) {
                            // A late pose of a vehicle that has left the world.
                            return;
                        }
                        for (other, op) in &seen.latest.clone() {
                            if other == id.as_str() {
                                continue;
                            }
                            let gap = footprint_gap(&footprint, &pose, &footprint, op);
                            if gap <= 0.0 {
                                let other_step = seen
                                    .poses
                                    .iter()
                                    .rev()
                                    .find(|q| q.id.as_str() == other.as_str())
                                    .map(|q| (q.step, q.seq));
                                eprintln!(
                                    "contact: {id} at {pose:?} (step {:?} seq {}) and {other} at {op:?} (step, seq {other_step:?})",
                                    p.step, p.seq
                                );
                            }
                            if seen.min_gap.as_ref().is_none_or(|(g, _, _)| gap < *g) {
                                seen.min_gap = Some((gap, id.to_string(), other.clone()));
                            }
                        }
                        seen.latest.insert(id.to_string(), pose);
                        seen.poses.push(p);
                        seen.pose_times.push(Instant::now());
                    }),
            )
            .await
            .expect("subscribe poses"),
        );
        let (s, f) = (seen.clone(), fleet.clone());
        subs.push(
            within(
                "subscribe sessions",
                session
                    .declare_subscriber(KeyKind::Session.subscription(&fleet))
                    .callback(move |sample| {
                        let Some(Key::Session(sid)) =
                            cape_protocol::parse_key(&f, sample.key_expr().as_str())
                        else {
                            return;
                        };
                        if let Ok(m) =
                            decode::<SessionMsg>(&sample.payload().to_bytes(), Some(sid.as_str()))
                        {
                            let mut seen = s.lock().expect("observer lock");
                            seen.sessions.push(m);
                            seen.session_times.push(Instant::now());
                        }
                    }),
            )
            .await
            .expect("subscribe sessions"),
        );
        let (s, f) = (seen.clone(), fleet);
        subs.push(
            within(
                "subscribe decisions",
                session
                    .declare_subscriber(KeyKind::AgentLog.subscription(&f))
                    .callback(move |sample| {
                        let Some(Key::AgentLog(id)) =
                            cape_protocol::parse_key(&f, sample.key_expr().as_str())
                        else {
                            return;
                        };
                        if let Ok(d) = decode::<cape_protocol::Decision>(
                            &sample.payload().to_bytes(),
                            Some(id.as_str()),
                        ) {
                            let mut seen = s.lock().expect("observer lock");
                            seen.decisions.push(d);
                            seen.decision_times.push(Instant::now());
                        }
                    }),
            )
            .await
            .expect("subscribe decisions"),
        );
        let s = seen.clone();
        let liveliness = within(
            "subscribe liveliness",
            session
                .liveliness()
                .declare_subscriber(KeyKind::AgentAlive.subscription(&fleet_id))
                .callback(move |sample| {
                    if sample.kind() != zenoh::sample::SampleKind::Delete {
                        return;
                    }
                    let Some(Key::AgentAlive(id)) =
                        cape_protocol::parse_key(&fleet_id, sample.key_expr().as_str())
                    else {
                        return;
                    };
                    let mut seen = s.lock().expect("observer lock");
                    let gone = seen
                        .latest
                        .get(id.as_str())
                        .is_some_and(|p| exits.iter().any(|e| e.distance(p) <= 2.0 * max_step));
                    if gone {
                        seen.latest.remove(id.as_str());
                        seen.exited.push(id.to_string());
                    }
                }),
        )
        .await
        .expect("subscribe liveliness");
        Observer {
            seen,
            _subs: subs,
            _liveliness: liveliness,
        }
    }

    /// Runs `f` on what was seen so far.
    pub fn with<T>(&self, f: impl FnOnce(&Seen) -> T) -> T {
        f(&self.seen.lock().expect("observer lock"))
    }
}

/// Fleets run one at a time: their bodies step on the wall clock, and two fleets sharing a
/// 2-core machine would slow each other into timeouts.
static ONE_FLEET_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// How long a fleet may live before the test is taken as hung. Every await in a test is
/// bounded by [`TIMEOUT`], but a timeout needs the runtime's timer, and a thread stuck in a
/// synchronous call (a Zenoh close that never returns, a deadlock) can stop that too: the
/// watchdog is a plain thread, so it fires whatever the runtime is doing, says which test
/// and what the fleet had done, and aborts the test binary rather than let CI wait out
/// its own limit.
pub const FLEET_WATCHDOG: Duration = Duration::from_secs(600);

/// The watchdog of one fleet: disarmed when dropped (the fleet stopped, or the test
/// failed and unwound).
struct Watchdog {
    disarmed: Arc<(Mutex<bool>, std::sync::Condvar)>,
}

impl Watchdog {
    fn arm(test: String, seen: Arc<Mutex<Seen>>, clock: StepClock) -> Watchdog {
        let disarmed = Arc::new((Mutex::new(false), std::sync::Condvar::new()));
        let d = disarmed.clone();
        let started = Instant::now();
        std::thread::spawn(move || {
            let (flag, cv) = &*d;
            let mut off = flag
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            while !*off {
                let left = FLEET_WATCHDOG.saturating_sub(started.elapsed());
                if left.is_zero() {
                    break;
                }
                off = cv
                    .wait_timeout(off, left)
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .0;
            }
            if *off {
                return;
            }
            // Straight to the file descriptor: the test harness captures `eprintln!`, and
            // its capture is lost when the process aborts.
            use std::io::Write;
            let what = match seen.try_lock() {
                Ok(s) => format!(
                    "{} poses, {} session messages, {} decisions; last poses {:?}",
                    s.poses.len(),
                    s.sessions.len(),
                    s.decisions.len(),
                    s.latest
                ),
                Err(_) => "the observer's lock is held".to_string(),
            };
            let _ = writeln!(
                std::io::stderr(),
                "watchdog: test {test} still running after {FLEET_WATCHDOG:?}; {what}"
            );
            // (The clock's lock last: if that is what is stuck, the line above is out.)
            let _ = writeln!(
                std::io::stderr(),
                "watchdog: clock at step {} with {} bodies; aborting",
                clock.step(),
                clock.bodies()
            );
            std::process::abort();
        });
        Watchdog { disarmed }
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        let (flag, cv) = &*self.disarmed;
        *flag
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = true;
        cv.notify_all();
    }
}

/// A fleet of in-process agents with kinematic bodies, each on its own Zenoh session, all
/// connected to one hub, plus an observer on the hub. The bodies step on one test clock
/// ([`StepClock`]): a step ends when every vehicle has been commanded, so what the vehicles
/// do does not depend on how fast or loaded the machine is.
pub struct InProcessFleet {
    _watchdog: Watchdog,
    _turn: tokio::sync::MutexGuard<'static, ()>,
    /// The fleet.
    pub fleet: Arc<Fleet>,
    /// What the hub saw.
    pub observer: Observer,
    /// The hub session (tests may publish on it, as a foreign node would).
    pub hub: Session,
    /// The hub's endpoints.
    pub endpoints: Vec<String>,
    stop: tokio::sync::watch::Sender<bool>,
    clock: StepClock,
    session_for: SessionFor,
    agents: Vec<(
        String,
        tokio::task::JoinHandle<Result<AgentReport, cape_agent::AgentError>>,
    )>,
}

/// The Zenoh config of each agent's session, by agent id.
pub type SessionFor = Arc<dyn Fn(&str) -> zenoh::Config + Send + Sync>;

/// The network an [`InProcessFleet`] runs on: the hub the observer listens on, and how each
/// agent's session is configured.
pub struct Network {
    /// The hub session: a loopback peer, or a router (the secure site's).
    pub hub: Session,
    /// The hub's endpoints.
    pub endpoints: Vec<String>,
    /// Each agent's session config.
    pub session_for: SessionFor,
}

impl Network {
    /// A loopback peer hub, with every agent a loopback peer connected to it.
    pub async fn loopback() -> Network {
        let (hub, endpoints) = open_hub().await;
        let connect = endpoints.clone();
        Network {
            hub,
            endpoints,
            session_for: Arc::new(move |_| {
                cape_agent::zenoh_config::loopback_peer(&connect).expect("loopback config")
            }),
        }
    }
}

/// How long the test clock waits for a vehicle's command before stepping on without it:
/// far longer than any step takes, even on a loaded machine (a negotiation round happens
/// within one step).
pub const TEST_STEP_DEADLINE: Duration = Duration::from_secs(30);

/// The poses of the fleet map's exits.
fn exit_poses(fleet: &Fleet) -> Vec<Pose> {
    fleet.map.exits().map(|p| p.pose).collect()
}

/// Two vehicles' closest approach over a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Approach {
    /// The smallest gap between their footprints (0: they touched).
    pub gap: f64,
    /// The two vehicles.
    pub between: (String, String),
    /// The step it happened in.
    pub step: u64,
    /// Where the two stood at the start of that step.
    pub at: (Pose, Pose),
    /// Where they stood at its end (none for the last step recorded).
    pub to: Option<(Pose, Pose)>,
}

/// The closest approach of any two vehicles, from where each truly stood at the start of
/// every step (`stood`, by vehicle: a test clock's [`StepClock::stood`]), swept through each
/// step the two shared. A vehicle whose record ends stands where it was from then on (its
/// agent was killed), unless it ended within two steps of one of `exits` (it left).
pub fn closest_approach(
    stood: &BTreeMap<String, Vec<(u64, Pose)>>,
    footprint: &Footprint,
    exits: &[Pose],
    max_step: f64,
) -> Option<Approach> {
    let last = stood
        .values()
        .filter_map(|t| t.last())
        .map(|(k, _)| *k)
        .max()?;
    // Each vehicle's pose at every step from its first to the end (None once it left).
    let tracks: Vec<(&String, u64, Vec<Option<Pose>>)> = stood
        .iter()
        .filter_map(|(id, t)| {
            let (first, _) = *t.first()?;
            let (end, at_end) = *t.last()?;
            let left = exits.iter().any(|e| e.distance(&at_end) <= 2.0 * max_step);
            let mut poses = Vec::new();
            let mut recorded = t.iter().peekable();
            let mut current = None;
            for k in first..=last {
                while let Some((_, p)) = recorded.next_if(|(s, _)| *s <= k) {
                    current = Some(*p);
                }
                poses.push(if left && k > end { None } else { current });
            }
            Some((id, first, poses))
        })
        .collect();
    let at = |track: &(&String, u64, Vec<Option<Pose>>), k: u64| -> Option<Pose> {
        let (_, first, poses) = track;
        let i = usize::try_from(k.checked_sub(*first)?).ok()?;
        poses.get(i).copied().flatten()
    };
    let mut closest: Option<Approach> = None;
    for (i, a) in tracks.iter().enumerate() {
        for b in &tracks[i + 1..] {
            for k in a.1.max(b.1)..=last {
                let (Some(a0), Some(b0)) = (at(a, k), at(b, k)) else {
                    continue;
                };
                let to = at(a, k + 1).zip(at(b, k + 1));
                let gap = match to {
                    Some((a1, b1)) => step_separation(footprint, &a0, &a1, footprint, &b0, &b1),
                    None => footprint_gap(footprint, &a0, footprint, &b0),
                };
                if closest.as_ref().is_none_or(|c| gap < c.gap) {
                    closest = Some(Approach {
                        gap,
                        between: (a.0.clone(), b.0.clone()),
                        step: k,
                        at: (a0, b0),
                        to,
                    });
                }
            }
        }
    }
    closest
}

impl InProcessFleet {
    /// The closest approach of any two vehicles so far, from where the test clock's bodies
    /// truly stood and moved (see [`closest_approach`]); the observer's
    /// [`Seen::min_gap`] is from poses on the wire, which a network can lose or delay.
    pub fn closest_approach(&self) -> Option<Approach> {
        closest_approach(
            &self.clock.stood(),
            &self.fleet.vehicle.footprint,
            &exit_poses(&self.fleet),
            self.fleet.vehicle.max_step,
        )
    }

    /// The test clock's current step.
    pub fn step(&self) -> u64 {
        self.clock.step()
    }

    /// Starts every agent of `fleet` listed in `ids` (all when empty).
    pub async fn start(fleet: Fleet, ids: &[&str], method: Method) -> InProcessFleet {
        let run = Self::start_paused(fleet, ids, method).await;
        run.go().await;
        run
    }

    /// Starts the test clock's step 1, a moment after the last Zenoh declarations.
    pub async fn go(&self) {
        tokio::time::sleep(Duration::from_millis(500)).await;
        self.clock.resume();
    }

    /// Like [`start`](Self::start), but the clock waits before step 1 until [`go`](Self::go):
    /// for tests that set up other publishers first.
    pub async fn start_paused(fleet: Fleet, ids: &[&str], method: Method) -> InProcessFleet {
        init_logging();
        let turn = ONE_FLEET_AT_A_TIME.lock().await;
        Self::start_paused_on(Network::loopback().await, turn, fleet, ids, method).await
    }

    /// Like [`start`](Self::start), on `network` (e.g. clients of a secure router).
    pub async fn start_on(
        network: Network,
        fleet: Fleet,
        ids: &[&str],
        method: Method,
    ) -> InProcessFleet {
        init_logging();
        let turn = ONE_FLEET_AT_A_TIME.lock().await;
        let run = Self::start_paused_on(network, turn, fleet, ids, method).await;
        run.go().await;
        run
    }

    async fn start_paused_on(
        network: Network,
        turn: tokio::sync::MutexGuard<'static, ()>,
        fleet: Fleet,
        ids: &[&str],
        method: Method,
    ) -> InProcessFleet {
        let fleet = Arc::new(fleet);
        let Network {
            hub,
            endpoints,
            session_for,
        } = network;
        let exits = exit_poses(&fleet);
        let observer = Observer::new(
            &hub,
            &fleet.name,
            fleet.vehicle.footprint,
            exits,
            fleet.vehicle.max_step,
        )
        .await;
        let (stop, _) = tokio::sync::watch::channel(false);
        let clock = StepClock::paused(TEST_STEP_DEADLINE);
        let test = std::thread::current()
            .name()
            .unwrap_or("(unnamed)")
            .to_string();
        let mut this = InProcessFleet {
            _watchdog: Watchdog::arm(test, observer.seen.clone(), clock.clone()),
            _turn: turn,
            fleet: fleet.clone(),
            observer,
            hub,
            endpoints,
            stop,
            clock,
            session_for,
            agents: vec![],
        };
        let all: Vec<String> = fleet.agents.iter().map(|a| a.id.clone()).collect();
        let chosen: Vec<String> = if ids.is_empty() {
            all
        } else {
            ids.iter().map(|s| s.to_string()).collect()
        };
        // The fleet starts together: the clock waits before step 1 until every vehicle is
        // on it (and a moment more, in go, for the Zenoh declarations to meet).
        for id in &chosen {
            this.spawn(id, method).await;
        }
        within("every vehicle on the test clock", async {
            while this.clock.bodies() < chosen.len() {
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        })
        .await;
        this
    }

    /// Starts one more agent.
    pub async fn spawn(&mut self, id: &str, method: Method) {
        let config = (self.session_for)(id);
        let session = within("open an agent's session", zenoh::open(config))
            .await
            .expect("open an agent's session");
        let opts = AgentOptions {
            fleet: self.fleet.clone(),
            id: AgentId::new(id).expect("agent id"),
            body: BodyKind::Kinematic,
            method,
            languages: None,
            seed: 0,
            clock: Some(self.clock.clone()),
            robot_keys: None,
        };
        let mut stop = self.stop.subscribe();
        let handle = tokio::spawn(run_agent(opts, session, async move {
            let _ = stop.wait_for(|s| *s).await;
        }));
        self.agents.push((id.to_string(), handle));
    }

    /// Kills one agent's task outright (its session drops with it, as if the process died).
    pub fn kill(&mut self, id: &str) {
        if let Some(i) = self.agents.iter().position(|(a, _)| a == id) {
            let (_, h) = self.agents.remove(i);
            h.abort();
        }
    }

    /// Waits until every vehicle in `ids` is at its goal pose (as announced), or panics
    /// after `limit`. An exit goal counts once its last pose was there.
    pub async fn wait_for_goals(&self, ids: &[&str], limit: Duration) {
        let goals: Vec<(String, Pose)> = ids
            .iter()
            .map(|id| {
                let a = self.fleet.agent(id).expect("agent in fleet");
                (id.to_string(), a.goal_pose)
            })
            .collect();
        let deadline = tokio::time::Instant::now() + limit;
        loop {
            let done = self.observer.with(|s| {
                goals.iter().all(|(id, g)| {
                    s.exited.contains(id) || s.latest.get(id).is_some_and(|p| p.distance(g) < 1.0)
                })
            });
            if done {
                return;
            }
            if tokio::time::Instant::now() > deadline {
                let latest = self.observer.with(|s| format!("{:?}", s.latest));
                panic!(
                    "vehicles {ids:?} did not all reach their goals within {limit:?} (waited {:?}); last poses {latest}",
                    limit + (tokio::time::Instant::now() - deadline)
                );
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Stops every agent and returns their reports (a killed agent has none).
    pub async fn stop(self) -> BTreeMap<String, AgentReport> {
        let _ = self.stop.send(true);
        let mut out = BTreeMap::new();
        for (id, h) in self.agents {
            match within("agent stop", h).await {
                Ok(Ok(r)) => {
                    out.insert(id, r);
                }
                Ok(Err(e)) => panic!("agent {id} failed: {e}"),
                Err(e) if e.is_cancelled() => {}
                Err(e) => panic!("agent {id} panicked: {e}"),
            }
        }
        let _ = within("hub close", self.hub.close()).await;
        out
    }
}

/// The key a foreign publisher would use to impersonate `id`'s pose.
pub fn pose_key(fleet: &str, id: &str) -> String {
    keys::pose(
        &FleetId::new(fleet).expect("fleet"),
        &AgentId::new(id).expect("id"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAR: Footprint = Footprint {
        length: 450.0,
        width: 200.0,
    };

    fn track(poses: &[(u64, f64, f64)]) -> Vec<(u64, Pose)> {
        poses
            .iter()
            .map(|&(k, x, y)| (k, Pose::new(x, y, 0.0)))
            .collect()
    }

    #[test]
    fn two_cars_that_pass_through_each_other_within_a_step_touched() {
        // Apart at both ends of step 2 (500 between centres, then 500 the other way), but
        // they swap places through it.
        let stood = BTreeMap::from([
            (
                "a".to_string(),
                track(&[(1, 0.0, 0.0), (2, 0.0, 0.0), (3, 1000.0, 0.0)]),
            ),
            (
                "b".to_string(),
                track(&[(1, 1000.0, 0.0), (2, 1000.0, 0.0), (3, 0.0, 0.0)]),
            ),
        ]);
        let a = closest_approach(&stood, &CAR, &[], 1000.0).expect("two tracks");
        assert_eq!(a.gap, 0.0, "{a:?}");
        assert_eq!(a.step, 2);
        assert_eq!(a.between, ("a".to_string(), "b".to_string()));
    }

    #[test]
    fn a_vehicle_whose_record_ends_stands_there_unless_it_left_by_the_exit() {
        // b's record ends at step 2 at x = 1000; a drives through where it stood.
        let a = track(&[
            (1, 0.0, 0.0),
            (2, 0.0, 0.0),
            (3, 300.0, 0.0),
            (4, 600.0, 0.0),
            (5, 900.0, 0.0),
        ]);
        let b = track(&[(1, 1000.0, 0.0), (2, 1000.0, 0.0)]);
        let stood = BTreeMap::from([("a".to_string(), a), ("b".to_string(), b)]);
        let killed = closest_approach(&stood, &CAR, &[], 300.0).expect("two tracks");
        assert_eq!(killed.gap, 0.0, "{killed:?}");
        assert!(killed.step >= 3, "{killed:?}");
        // With the exit where b ended, b left the world: a only came within 550 of it.
        let exit = Pose::new(1000.0, 0.0, 0.0);
        let left = closest_approach(&stood, &CAR, &[exit], 300.0).expect("two tracks");
        assert!((left.gap - 550.0).abs() < 1.0, "{left:?}");
        assert_eq!(left.step, 1);
    }
}
