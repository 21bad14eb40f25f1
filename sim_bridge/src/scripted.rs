//! A scripted stand-in agent for tests and benchmarks of the simulator: it speaks the agent
//! side of the lockstep contract exactly (liveliness token, pose announcements, one
//! [`Command`] per tick) but plans nothing: it drives a straight line from its start to its
//! goal in `max_step` segments (the motion model turns the heading linearly along it), and
//! can be told to misbehave (fall silent, vanish, send garbage) so the simulator's defences
//! can be tested. It is *not* the CaPE agent: it never negotiates and never avoids anyone.
//!
//! The same code runs in-process ([`ScriptedRunner`], an [`AgentRunner`]) and as the
//! `cape-scripted-agent` binary, which takes the `cape-agent run` command line.

use crate::launch::{AgentRunner, Shutdown};
use cape_planner::fleet::Fleet;
use cape_planner::geom::{subdivide, Pose};
use cape_protocol::{
    decode, encode, keys, AgentId, Backends, Command, Decision, FleetId, HeardUtterance,
    InferredGoal, Motion, SeqCounter, SessionId, StepBackend, Tick, VehicleState, VehicleStatus,
    PROTOCOL_VERSION,
};
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;

/// How a scripted agent behaves.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Script {
    /// Hold this many steps before driving (to order vehicles in tests).
    pub wait_steps: u64,
    /// Drive this path instead of the straight line (waypoint 0 must be the start).
    pub path: Option<Vec<Pose>>,
    /// At this step, stop answering but keep the liveliness token (a hung agent).
    pub stall_at: Option<u64>,
    /// At this step, close the session without a word (a crashed agent).
    pub vanish_at: Option<u64>,
    /// Answer every tick after this delay.
    pub delay: Option<Duration>,
    /// Before each real command, send garbage on the command key: malformed JSON, a command
    /// for another step, a NaN waypoint, a spoofed sender, a too-long move (each rejected).
    pub garbage: bool,
    /// Publish one decision (with a fake session, candidates and a verifier report) at
    /// step 0.
    pub decision: bool,
}

/// What a scripted agent did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ScriptReport {
    /// Ticks answered.
    pub answered: u64,
    /// The last step it saw.
    pub last_step: Option<u64>,
}

/// Why a scripted agent stopped early.
#[derive(Debug, thiserror::Error)]
pub enum ScriptError {
    /// The agent is not in the fleet.
    #[error("agent {0} is not in the fleet")]
    UnknownAgent(String),
    /// Zenoh refused something.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn zerr(e: impl std::fmt::Display) -> ScriptError {
    ScriptError::Zenoh(e.to_string())
}

/// The straight path of `max_step` segments from `start` to `goal`.
pub fn straight_path(start: Pose, goal: Pose, max_step: f64) -> Vec<Pose> {
    subdivide(&[start, goal], max_step)
}

enum Input {
    Tick(Tick),
    State(VehicleState),
}

/// Runs one scripted agent on `session` until `shutdown`, the end of its vehicle, or its
/// script says to vanish.
pub async fn run_scripted(
    fleet: Arc<Fleet>,
    id: AgentId,
    session: zenoh::Session,
    script: Script,
    shutdown: impl Future<Output = ()>,
) -> Result<ScriptReport, ScriptError> {
    let spec = fleet
        .agent(id.as_str())
        .ok_or_else(|| ScriptError::UnknownAgent(id.to_string()))?;
    let fid = FleetId::new(fleet.name.as_str()).map_err(zerr)?;
    let path = script
        .path
        .clone()
        .unwrap_or_else(|| straight_path(spec.start_pose, spec.goal_pose, fleet.vehicle.max_step));
    let (tx, mut rx) = mpsc::channel::<Input>(1024);
    let t = tx.clone();
    let _clock = session
        .declare_subscriber(keys::sim_clock(&fid))
        .callback(move |s| {
            if let Ok(tick) = decode::<Tick>(&s.payload().to_bytes(), None) {
                let _ = t.try_send(Input::Tick(tick));
            }
        })
        .await
        .map_err(zerr)?;
    let me = id.to_string();
    let _state = session
        .declare_subscriber(keys::sim_state(&fid, &id))
        .callback(move |s| {
            if let Ok(st) = decode::<VehicleState>(&s.payload().to_bytes(), Some(&me)) {
                let _ = tx.try_send(Input::State(st));
            }
        })
        .await
        .map_err(zerr)?;
    let cmd_pub = session
        .declare_publisher(keys::sim_cmd(&fid, &id))
        .await
        .map_err(zerr)?;
    let pose_pub = session
        .declare_publisher(keys::pose(&fid, &id))
        .await
        .map_err(zerr)?;
    let log_pub = session
        .declare_publisher(keys::log(&fid, &id))
        .await
        .map_err(zerr)?;
    // Token last: once the simulator sees it, this agent listens.
    let token = session
        .liveliness()
        .declare_token(keys::alive(&fid, &id))
        .await
        .map_err(zerr)?;

    let mut report = ScriptReport::default();
    let mut state: Option<VehicleState> = None;
    let mut last_tick: Option<u64> = None;
    let mut cmd_seq = SeqCounter::default();
    let mut pose_seq = SeqCounter::default();
    let mut cur = 0usize;
    tokio::pin!(shutdown);
    loop {
        let input = tokio::select! {
            biased;
            _ = &mut shutdown => break,
            i = rx.recv() => match i { Some(i) => i, None => break },
        };
        let tick = match input {
            Input::State(s) => {
                state = Some(s);
                continue;
            }
            Input::Tick(t) => t,
        };
        if last_tick.is_some_and(|l| tick.step <= l) {
            continue;
        }
        let Some(st) = state.clone() else { continue };
        last_tick = Some(tick.step);
        report.last_step = Some(tick.step);
        let k = tick.step;
        if script.vanish_at.is_some_and(|s| k >= s) {
            // No goodbye: drop everything as a crash would (the token goes with the session).
            drop(token);
            let _ = session.close().await;
            return Ok(report);
        }
        if script.stall_at.is_some_and(|s| k >= s) {
            continue;
        }
        if st.status != VehicleStatus::Active {
            continue;
        }
        let here = Pose::new(st.x, st.y, st.theta);
        let pose =
            cape_protocol::Pose::new(id.clone(), pose_seq.next_seq(), here.x, here.y, here.theta)
                .at_step(k);
        let _ = pose_pub.put(encode(&pose)).await;
        if script.decision && k == 0 {
            let d = fake_decision(&id, &path, &fleet);
            let _ = log_pub.put(encode(&d)).await;
        }
        if let Some(d) = script.delay {
            tokio::select! {
                _ = &mut shutdown => break,
                _ = tokio::time::sleep(d) => {}
            }
        }
        // The waypoint the vehicle stands on: the first from the last one on that matches
        // its pose. A held or rejected step leaves it where it was, so the same next
        // waypoint is commanded again.
        if let Some(i) = (cur..path.len()).find(|&i| {
            path[i].distance(&here) <= 1.0
                && cape_planner::geom::angle_diff_deg(path[i].theta, here.theta).abs() <= 1.0
        }) {
            cur = i;
        }
        let next = cur + 1;
        let motion = if k < script.wait_steps || next >= path.len() {
            Motion::Hold {
                reason: Some("scripted wait".into()),
            }
        } else {
            let w = path[next];
            Motion::Waypoint {
                x: w.x,
                y: w.y,
                theta: w.theta,
            }
        };
        if script.garbage {
            send_garbage(&session, &fid, &id, &cmd_pub, k, &here, &mut cmd_seq).await;
        }
        // Garbage on odd steps: one answer that the world must reject (too long), so the
        // vehicle holds that step.
        let motion = if script.garbage && k % 2 == 1 {
            Motion::Waypoint {
                x: here.x + 3.0 * fleet.vehicle.max_step,
                y: here.y,
                theta: here.theta,
            }
        } else {
            motion
        };
        let cmd = Command {
            v: PROTOCOL_VERSION,
            id: id.clone(),
            seq: cmd_seq.next_seq(),
            step: k,
            motion,
        };
        if cmd_pub.put(encode(&cmd)).await.is_ok() {
            report.answered += 1;
        }
    }
    let _ = token.undeclare().await;
    Ok(report)
}

async fn send_garbage(
    session: &zenoh::Session,
    fid: &FleetId,
    id: &AgentId,
    cmd_pub: &zenoh::pubsub::Publisher<'static>,
    k: u64,
    here: &Pose,
    seq: &mut SeqCounter,
) {
    let _ = cmd_pub.put(b"{not json".to_vec()).await;
    let _ = cmd_pub
        .put(vec![b' '; cape_protocol::MAX_MESSAGE_BYTES + 1])
        .await;
    let _ = cmd_pub
        .put(br#"{"v":99,"id":"x","seq":0,"step":0,"motion":{"type":"hold"}}"#.to_vec())
        .await;
    // Spoofed: another vehicle's id on my key.
    let spoof = Command {
        v: PROTOCOL_VERSION,
        id: AgentId::new("someone_else").unwrap_or_else(|_| id.clone()),
        seq: seq.next_seq(),
        step: k,
        motion: Motion::Hold { reason: None },
    };
    let _ = cmd_pub.put(encode(&spoof)).await;
    // A command on the key of a vehicle that is not in the fleet.
    if let Ok(ghost) = AgentId::new("ghost_vehicle") {
        let _ = session
            .put(keys::sim_cmd(fid, &ghost), encode(&spoof))
            .await;
    }
    // Late: for a past step (dropped, not rejected).
    if k > 0 {
        let late = Command {
            v: PROTOCOL_VERSION,
            id: id.clone(),
            seq: seq.next_seq(),
            step: k - 1,
            motion: Motion::Hold { reason: None },
        };
        let _ = cmd_pub.put(encode(&late)).await;
    }
    // NaN serialises as null: malformed.
    let nan = Command {
        v: PROTOCOL_VERSION,
        id: id.clone(),
        seq: seq.next_seq(),
        step: k,
        motion: Motion::Waypoint {
            x: f64::NAN,
            y: here.y,
            theta: here.theta,
        },
    };
    let _ = cmd_pub.put(encode(&nan)).await;
}

fn fake_decision(id: &AgentId, path: &[Pose], fleet: &Fleet) -> Decision {
    let wp = |p: &Pose| serde_json::json!([p.x, p.y, p.theta]);
    let timeline: Vec<serde_json::Value> = path.iter().map(wp).collect();
    let peers: Vec<&str> = fleet
        .agents
        .iter()
        .map(|a| a.id.as_str())
        .filter(|a| *a != id.as_str())
        .collect();
    let predicted: Vec<serde_json::Value> = fleet
        .agents
        .iter()
        .filter(|a| a.id != id.as_str())
        .map(|a| {
            let p = straight_path(a.start_pose, a.goal_pose, fleet.vehicle.max_step);
            serde_json::json!({"id": a.id, "waypoints": p.iter().map(wp).collect::<Vec<_>>()})
        })
        .collect();
    let program = format!("select_path(0, \"{id}\")\nwait(0, 1, \"{id}\")");
    Decision {
        v: PROTOCOL_VERSION,
        id: id.clone(),
        seq: 0,
        step: Some(0),
        stamp_ms: None,
        session: SessionId::new("s0-5c41p7ed00000000").ok(),
        utterances: vec![HeardUtterance {
            turn: 0,
            speaker: id.clone(),
            text: format!("{id}: scripted, driving straight; <b>not</b> negotiating."),
        }],
        inferred_goals: peers
            .iter()
            .filter_map(|p| AgentId::new(*p).ok())
            .map(|peer| InferredGoal {
                peer,
                goal: None,
                confidence: None,
                reason: Some("scripted agents infer nothing".into()),
            })
            .collect(),
        instruction: "Drive straight to the goal.".into(),
        program: program.clone(),
        backend: Backends {
            program: Some(StepBackend {
                latency_ms: Some(2),
                tokens: Some(0),
                ..StepBackend::new("scripted")
            }),
            ..Backends::default()
        },
        report: serde_json::json!({
            "lines": [
                {"line": 1, "text": format!("select_path(0, \"{id}\")"), "status": "accepted", "reason": null},
                {"line": 2, "text": format!("wait(0, 1, \"{id}\")"), "status": "rejected", "reason": "scripted: </script> never executed"}
            ],
            "selected": 0,
            "timeline": timeline,
            "unresolved_conflicts": [],
            "candidates": [{"index": 0, "waypoints": timeline}],
            "predicted": predicted,
        }),
    }
}

/// Runs [`run_scripted`] agents in-process, every one with the same script (or per-agent
/// scripts by id).
#[derive(Debug, Clone, Default)]
pub struct ScriptedRunner {
    /// The script of every agent without its own.
    pub default: Script,
    /// Per-agent scripts.
    pub by_id: std::collections::BTreeMap<String, Script>,
}

impl AgentRunner for ScriptedRunner {
    fn run(
        &self,
        fleet: Arc<Fleet>,
        id: AgentId,
        _seed: u64,
        session: zenoh::Session,
        shutdown: Shutdown,
    ) -> Pin<Box<dyn Future<Output = Result<(), String>> + Send>> {
        let script = self
            .by_id
            .get(id.as_str())
            .cloned()
            .unwrap_or_else(|| self.default.clone());
        Box::pin(async move {
            run_scripted(fleet, id, session, script, shutdown.wait())
                .await
                .map(|_| ())
                .map_err(|e| e.to_string())
        })
    }
}
