//! What an episode leaves behind, as data: the trace (one [`TraceLine`] per step), the
//! decisions the agents published, per-vehicle answer timings, and the `metrics.json` object
//! ([`Metrics`], design §12) computed from them.

use crate::world::{Collision, EndReason, Outcome, SimWorld, VehicleStats};
use cape_protocol::{Decision, VehicleStatus};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

/// One line of `trace.jsonl`: every vehicle after `step` steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceLine {
    /// Steps executed.
    pub step: u64,
    /// Every vehicle, in fleet order.
    pub vehicles: Vec<TraceVehicle>,
    /// Contacts recorded at this step (the move from `step - 1` to `step`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub collisions: Vec<Collision>,
}

/// One vehicle in a [`TraceLine`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceVehicle {
    /// The vehicle.
    pub id: String,
    /// True x, map units.
    pub x: f64,
    /// True y, map units.
    pub y: f64,
    /// True heading, degrees.
    pub theta: f64,
    /// Its status as published.
    pub status: VehicleStatus,
    /// Set when the vehicle held in the step that led here: why (the agent's reason, or the
    /// simulator's: no command before the deadline, a rejected command, agent unresponsive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold: Option<String>,
    /// The pose its agent announced for this step (`[x, y, theta]`), for a vehicle whose agent
    /// answered this step's tick (agents announce before they command).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub announced: Option<[f64; 3]>,
}

/// Counters of messages the simulator dropped or refused, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MessageCounts {
    /// Bigger than the size limit.
    pub oversized: u64,
    /// Not valid JSON for the message type.
    pub malformed: u64,
    /// A protocol version the simulator does not speak.
    pub unknown_version: u64,
    /// Sender id does not match the key's id.
    pub spoofed: u64,
    /// Well-formed but breaking a protocol rule.
    pub invalid: u64,
    /// On a key of an agent that is not in the fleet.
    pub unknown_agent: u64,
    /// Dropped because the simulator's loop was too far behind.
    pub overflow: u64,
    /// Commands rejected by the world's validation (wrong step, not finite, too far).
    pub rejected_commands: u64,
    /// Commands for a step already executed (after the deadline).
    pub late_commands: u64,
    /// A second command for a step already answered.
    pub duplicate_commands: u64,
}

/// Timings of one vehicle's answers to ticks, from the tick to its command, ms.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AnswerTimes {
    /// Number of answers.
    pub count: u64,
    /// Sum, ms.
    pub total_ms: f64,
    /// Largest, ms.
    pub max_ms: f64,
}

impl AnswerTimes {
    /// Adds one answer.
    pub fn add(&mut self, ms: f64) {
        self.count += 1;
        self.total_ms += ms;
        self.max_ms = self.max_ms.max(ms);
    }

    /// Mean, ms (0 with no answers).
    pub fn mean_ms(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.total_ms / self.count as f64
        }
    }
}

/// Everything the bridge saw during an episode.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// One line per step, from step 0 to the last.
    pub trace: Vec<TraceLine>,
    /// Every decision received, in arrival order.
    pub decisions: Vec<Decision>,
    /// Answer timings per vehicle.
    pub answers: BTreeMap<String, AnswerTimes>,
    /// Dropped or refused messages.
    pub messages: MessageCounts,
    /// Wall-clock time of the episode (first tick to the end), ms.
    pub wall_ms: f64,
    /// Vehicles whose agents lost their liveliness at some point.
    pub lost: BTreeSet<String>,
}

/// The per-vehicle entry of `metrics.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleMetrics {
    /// The vehicle.
    pub id: String,
    /// How its episode ended.
    pub outcome: Outcome,
    /// Steps until it arrived, exited or collided; the episode's steps otherwise.
    pub steps: u64,
    /// Its steps when alone on the map (the planner's shortest candidate); `null` when the
    /// planner found no path.
    pub optimal_steps: Option<u64>,
    /// Collisions it was part of.
    pub collisions: u64,
    /// Negotiation sessions it decided in (distinct session ids of its decisions).
    pub negotiations: u64,
    /// Mean decision latency, ms: per decision the sum of its backend steps' latencies
    /// (0 when it made no decision or reported no latency).
    pub decision_ms_mean: f64,
    /// Decisions it published.
    pub decisions: u64,
    /// Tokens its decisions used.
    pub tokens: u64,
    /// Steps in which it moved.
    pub moves: u64,
    /// Steps in which it held while active.
    pub holds: u64,
    /// Distance driven, map units.
    pub distance: f64,
    /// Commands rejected.
    pub rejected: u64,
    /// Steps without a command before the deadline.
    pub missed: u64,
    /// Mean time from a tick to its command, ms.
    pub answer_ms_mean: f64,
    /// Longest time from a tick to its command, ms.
    pub answer_ms_max: f64,
}

/// `metrics.json` (design §12, with extra fields after the required ones).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Every vehicle arrived or exited, and nothing collided.
    pub success: bool,
    /// Steps executed.
    pub steps: u64,
    /// Tokens used by every decision of every agent.
    pub tokens: u64,
    /// Per vehicle, in fleet order.
    pub vehicles: Vec<VehicleMetrics>,
    /// Every contact, `b` being a vehicle, `obstacle:<name>` or `obstacle:boundary`.
    pub collisions: Vec<Collision>,
    /// The fleet's name.
    pub fleet: String,
    /// The seed the episode ran with.
    pub seed: u64,
    /// The agents' method, when one was given.
    pub method: Option<String>,
    /// `lockstep` or `realtime`.
    pub clock: String,
    /// Why the episode ended.
    pub end: EndReason,
    /// Distinct negotiation sessions over the whole fleet.
    pub negotiations: u64,
    /// Decisions received.
    pub decisions: u64,
    /// Wall-clock time of the episode, ms.
    pub wall_ms: f64,
    /// Steps per second of wall-clock time.
    pub steps_per_s: f64,
    /// Messages dropped or refused.
    pub messages: MessageCounts,
}

/// Per-agent figures from its decisions.
#[derive(Debug, Clone, Default)]
struct DecisionStats {
    sessions: BTreeSet<String>,
    count: u64,
    latency_total: f64,
    latency_count: u64,
    tokens: u64,
}

fn decision_stats(decisions: &[Decision]) -> BTreeMap<String, DecisionStats> {
    let mut by: BTreeMap<String, DecisionStats> = BTreeMap::new();
    for d in decisions {
        let s = by.entry(d.id.to_string()).or_default();
        s.count += 1;
        if let Some(sid) = &d.session {
            s.sessions.insert(sid.to_string());
        }
        let steps = [
            &d.backend.utterance,
            &d.backend.goal,
            &d.backend.instruction,
            &d.backend.program,
        ];
        let lat: Vec<u64> = steps
            .iter()
            .filter_map(|b| b.as_ref().and_then(|b| b.latency_ms))
            .collect();
        if !lat.is_empty() {
            s.latency_total += lat.iter().sum::<u64>() as f64;
            s.latency_count += 1;
        }
        s.tokens += steps
            .iter()
            .filter_map(|b| b.as_ref().and_then(|b| b.tokens))
            .sum::<u64>();
    }
    by
}

/// Distinct session ids over every decision.
pub fn negotiation_count(decisions: &[Decision]) -> u64 {
    decisions
        .iter()
        .filter_map(|d| d.session.as_ref().map(|s| s.as_str()))
        .collect::<BTreeSet<_>>()
        .len() as u64
}

/// Extra facts about the run that the world does not know.
#[derive(Debug, Clone, Default)]
pub struct RunFacts {
    /// The fleet's name.
    pub fleet: String,
    /// The seed.
    pub seed: u64,
    /// The agents' method.
    pub method: Option<String>,
    /// Real-time clock.
    pub realtime: bool,
    /// Each vehicle's optimal steps, by id.
    pub optimal_steps: BTreeMap<String, Option<u64>>,
}

/// Computes `metrics.json` from the world at the end of an episode and what was recorded.
pub fn metrics(world: &SimWorld, rec: &Recording, facts: &RunFacts) -> Metrics {
    let stats = decision_stats(&rec.decisions);
    let empty = DecisionStats::default();
    let vehicles: Vec<VehicleMetrics> = world
        .vehicles()
        .iter()
        .map(|v| {
            let id = v.id.to_string();
            let d = stats.get(&id).unwrap_or(&empty);
            let a = rec.answers.get(&id).cloned().unwrap_or_default();
            let VehicleStats {
                moves,
                holds,
                distance,
                rejected,
                missed,
                collisions,
            } = v.stats.clone();
            VehicleMetrics {
                outcome: v.outcome(),
                steps: world.vehicle_steps(v),
                optimal_steps: facts.optimal_steps.get(&id).copied().flatten(),
                collisions,
                negotiations: d.sessions.len() as u64,
                decision_ms_mean: if d.latency_count == 0 {
                    0.0
                } else {
                    d.latency_total / d.latency_count as f64
                },
                decisions: d.count,
                tokens: d.tokens,
                moves,
                holds,
                distance,
                rejected,
                missed,
                answer_ms_mean: a.mean_ms(),
                answer_ms_max: a.max_ms,
                id,
            }
        })
        .collect();
    let wall_s = rec.wall_ms / 1000.0;
    Metrics {
        success: world.success() && world.end() != Some(EndReason::Aborted),
        steps: world.step(),
        tokens: vehicles.iter().map(|v| v.tokens).sum(),
        vehicles,
        collisions: world.collisions().to_vec(),
        fleet: facts.fleet.clone(),
        seed: facts.seed,
        method: facts.method.clone(),
        clock: if facts.realtime {
            "realtime"
        } else {
            "lockstep"
        }
        .to_string(),
        end: world.end().unwrap_or(EndReason::Aborted),
        negotiations: negotiation_count(&rec.decisions),
        decisions: rec.decisions.len() as u64,
        wall_ms: rec.wall_ms,
        steps_per_s: if wall_s > 0.0 {
            world.step() as f64 / wall_s
        } else {
            0.0
        },
        messages: rec.messages,
    }
}
