//! The CaPE round a member runs alone after a negotiation round (§1, §7.5): infer the peers'
//! goals, derive an instruction, plan candidates in distinct homotopy classes, predict the
//! peers' paths (conditioned on what they said), synthesize a DSL program, verify it, and
//! hand back the verified timeline with everything the decision log needs.
//!
//! Plain computation: no I/O, no clock except the latency it measures. The agent runs it on
//! a blocking thread so its loop keeps answering the network.

use crate::llm::{HttpChat, LlmSetupError};
use cape_negotiation::backend::{
    BackendError, Goal, GoalContext, InferredGoal, InstructionContext, LanguageBackend, PeerTrack,
    ProgramContext, Situation, Spoken, Step, UtteranceContext,
};
use cape_negotiation::offline::OfflineBackend;
use cape_negotiation::openai::OpenAiBackend;
use cape_planner::collision::World;
use cape_planner::dsl::{self, Limits};
use cape_planner::fleet::{Backend, LanguageConfig, LanguageStep};
use cape_planner::geom::{Path, Pose};
use cape_planner::predict::{predict_peers, PeerInput};
use cape_planner::rrt::{plan_candidates, PlanError, PlanParams};
use cape_planner::verify::{verify, PeerPath, Verified, VerifyOptions};
use cape_protocol::{Backends, StepBackend};
use std::sync::Arc;
use std::time::Instant;

/// How the agent decides: the full pipeline or one of the evaluation's baselines and
/// ablations (§10).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// The full pipeline: negotiate, infer, synthesize, verify.
    #[default]
    Cape,
    /// CaPE with a single candidate path (the planner's `single_path` ablation).
    CapeSinglePath,
    /// CaPE applying every parsable program line unchecked (the `no_verify` ablation).
    CapeNoVerify,
    /// Plan once with the RRT planner, never negotiate, never edit.
    PlannerOnly,
}

impl Method {
    /// The method's name on the command line and in results.
    pub fn name(self) -> &'static str {
        match self {
            Method::Cape => "cape",
            Method::CapeSinglePath => "cape-single-path",
            Method::CapeNoVerify => "cape-no-verify",
            Method::PlannerOnly => "planner-only",
        }
    }

    /// Every method, in the order results list them.
    pub const ALL: [Method; 4] = [
        Method::PlannerOnly,
        Method::Cape,
        Method::CapeSinglePath,
        Method::CapeNoVerify,
    ];

    /// True when the agent negotiates at all.
    pub fn negotiates(self) -> bool {
        self != Method::PlannerOnly
    }

    /// True when the agent edits its plan from what it sees of its peers: plans around one
    /// that stands in its way, or around a lost one's last pose. `planner-only` plans once
    /// (design §10) and only its runtime guard reacts to peers.
    pub fn replans_around_peers(self) -> bool {
        self != Method::PlannerOnly
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                let names: Vec<_> = Method::ALL.iter().map(|m| m.name()).collect();
                format!("unknown method {s:?}: expected one of {}", names.join(", "))
            })
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why the language set cannot be built from a fleet's `[language]` table.
#[derive(Debug, thiserror::Error)]
pub enum LanguageSetupError {
    /// A step asks for the OpenAI-compatible backend but no endpoint is configured.
    #[error("the {step} step asks for backend \"openai\" but there is no [language.openai] table")]
    NoEndpoint {
        /// The step's key in the fleet file.
        step: &'static str,
    },
    /// The endpoint's settings cannot be used.
    #[error(transparent)]
    Endpoint(#[from] LlmSetupError),
}

/// The backend of each language step, with the offline backend to fall back on (§7: on any
/// failure a step falls back to offline, and the decision log says why).
#[derive(Clone)]
pub struct Languages {
    offline: Arc<OfflineBackend>,
    utterance: Arc<dyn LanguageBackend>,
    goal: Arc<dyn LanguageBackend>,
    instruction: Arc<dyn LanguageBackend>,
    program: Arc<dyn LanguageBackend>,
}

impl std::fmt::Debug for Languages {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Languages")
            .field("utterance", &self.utterance.name())
            .field("goal", &self.goal.name())
            .field("instruction", &self.instruction.name())
            .field("program", &self.program.name())
            .finish()
    }
}

impl Languages {
    /// Every step offline.
    pub fn offline() -> Languages {
        let offline = Arc::new(OfflineBackend::new());
        let dynamic: Arc<dyn LanguageBackend> = offline.clone();
        Languages {
            offline,
            utterance: dynamic.clone(),
            goal: dynamic.clone(),
            instruction: dynamic.clone(),
            program: dynamic,
        }
    }

    /// The backends a fleet's `[language]` table asks for: one `openai` backend (one HTTP
    /// client, one token count) shared by every step that names it, offline for the rest.
    pub fn from_config(cfg: &LanguageConfig) -> Result<Languages, LanguageSetupError> {
        let mut langs = Languages::offline();
        let Some(first) = LanguageStep::ALL
            .into_iter()
            .find(|s| cfg.backend_for(*s) == Backend::Openai)
        else {
            return Ok(langs);
        };
        let endpoint = cfg
            .openai
            .as_ref()
            .ok_or(LanguageSetupError::NoEndpoint { step: first.key() })?;
        let chat = Arc::new(HttpChat::from_config(endpoint)?);
        let openai: Arc<dyn LanguageBackend> = Arc::new(OpenAiBackend::new(chat, endpoint.images));
        for step in LanguageStep::ALL {
            if cfg.backend_for(step) == Backend::Openai {
                langs = langs.with_backend(step_of(step), openai.clone());
            }
        }
        Ok(langs)
    }

    /// Does the per-map work up front (the offline backend's cost-to-go fields), so the
    /// first negotiation round does not pay for it.
    pub fn prepare(&self, world: &World) {
        let _ = self.offline.costmap(world);
    }

    /// Uses `step`'s backend with a custom one (tests and mixed set-ups).
    pub fn with_backend(mut self, step: Step, backend: Arc<dyn LanguageBackend>) -> Languages {
        match step {
            Step::Utterance => self.utterance = backend,
            Step::Goal => self.goal = backend,
            Step::Instruction => self.instruction = backend,
            Step::Program => self.program = backend,
        }
        self
    }

    /// True when `backend` is the offline backend itself.
    fn is_offline(&self, backend: &dyn LanguageBackend) -> bool {
        std::ptr::addr_eq(backend, Arc::as_ptr(&self.offline))
    }

    fn backend(&self, step: Step) -> &Arc<dyn LanguageBackend> {
        match step {
            Step::Utterance => &self.utterance,
            Step::Goal => &self.goal,
            Step::Instruction => &self.instruction,
            Step::Program => &self.program,
        }
    }

    /// Is the utterance step served by the embedded offline backend (no model, no network:
    /// it answers in well under a millisecond)?
    pub fn speaks_offline(&self) -> bool {
        self.is_offline(self.utterance.as_ref())
    }

    /// Tokens used by all the step backends together.
    pub fn tokens(&self) -> u64 {
        let mut seen: Vec<*const ()> = vec![];
        let mut total = 0;
        for step in [
            Step::Utterance,
            Step::Goal,
            Step::Instruction,
            Step::Program,
        ] {
            let b = self.backend(step);
            let ptr = Arc::as_ptr(b) as *const ();
            if !seen.contains(&ptr) {
                seen.push(ptr);
                total += b.usage().total();
            }
        }
        total
    }

    /// Runs `step` on its backend, falling back to offline on failure. Returns the answer
    /// and what to log about who wrote it.
    fn call<T>(
        &self,
        step: Step,
        run: impl Fn(&dyn LanguageBackend) -> Result<T, BackendError>,
    ) -> Result<(T, StepBackend), BackendError> {
        let started = Instant::now();
        let chosen = self.backend(step);
        // The step's tokens: the backend's count before and after (an agent runs one
        // language step at a time per backend, so the difference is this step's).
        let tokens_before = chosen.usage().total();
        let outcome = run(chosen.as_ref());
        let tokens = chosen.usage().total().saturating_sub(tokens_before);
        let mut record = StepBackend::new(chosen.name());
        record.model = chosen.model().map(str::to_string);
        record.tokens = (tokens > 0).then_some(tokens);
        match outcome {
            Ok(v) => {
                record.latency_ms = Some(started.elapsed().as_millis() as u64);
                Ok((v, record))
            }
            Err(e) if chosen.name() != self.offline.name() => {
                tracing::warn!(%step, backend = chosen.name(), error = %e, "falling back to offline");
                let v = run(self.offline.as_ref())?;
                let failed = record;
                record = StepBackend::new(self.offline.name());
                record.fallback = Some(format!("{}: {e}", failed.backend));
                record.model = failed.model;
                record.tokens = failed.tokens;
                record.latency_ms = Some(started.elapsed().as_millis() as u64);
                Ok((v, record))
            }
            Err(e) => Err(e),
        }
    }
}

/// The backend trait's name for a fleet file's language step.
fn step_of(step: LanguageStep) -> Step {
    match step {
        LanguageStep::Utterance => Step::Utterance,
        LanguageStep::Goal => Step::Goal,
        LanguageStep::Instruction => Step::Instruction,
        LanguageStep::Program => Step::Program,
    }
}

/// Everything the agent knows at one moment, owned, so a round can run on another thread.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// My id.
    pub me: String,
    /// My pose, map frame.
    pub my_pose: Pose,
    /// My earlier poses, oldest first.
    pub my_history: Vec<Pose>,
    /// My goal.
    pub my_goal: Option<Goal>,
    /// Every peer I know of.
    pub peers: Vec<PeerTrack>,
    /// The session's members in turn (priority) order, me included; just me for a round
    /// with nobody else (the start, or an operator's instruction).
    pub members: Vec<String>,
    /// The negotiation round.
    pub round: u32,
    /// What was said, in order.
    pub utterances: Vec<Spoken>,
    /// Peers to plan around as obstacles: the last poses of those whose liveliness was
    /// lost, and the poses of those standing in my way that the runtime guard held me for.
    pub obstacles: Vec<Pose>,
}

impl Snapshot {
    fn situation<'a>(&self, world: &'a World) -> Situation<'a> {
        Situation {
            me: self.me.clone(),
            my_pose: self.my_pose,
            my_history: self.my_history.clone(),
            my_goal: self.my_goal.clone(),
            peers: self.peers.clone(),
            members: self.members.clone(),
            round: self.round,
            utterances: self.utterances.clone(),
            world,
        }
    }
}

/// What a round produced.
#[derive(Debug, Clone)]
pub struct RoundPlan {
    /// The verified timeline: entry k is my pose after k steps; entry 0 is where I am.
    pub timeline: Vec<Pose>,
    /// The goals inferred for my peers.
    pub inferred: Vec<InferredGoal>,
    /// My instruction.
    pub instruction: String,
    /// The program as the synthesizer wrote it.
    pub program: String,
    /// Who wrote each step, and any fallback.
    pub backends: Backends,
    /// The verifier's report.
    pub report: Verified,
    /// The candidates the program chose from (index = position).
    pub candidates: Vec<Path>,
    /// The peer paths the program was verified against (conditioned on what they said).
    pub predicted: Vec<PeerPath>,
    /// Wall time of the whole round, milliseconds.
    pub latency_ms: f64,
}

impl RoundPlan {
    /// The report as published on the decision log: the verifier's report plus the
    /// candidates (`[{index, waypoints}]`) and the predicted peer paths (`[{id, waypoints}]`)
    /// it was judged on, so a person (or the replay) can see what the program chose from.
    pub fn published_report(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(&self.report).unwrap_or(serde_json::Value::Null);
        if let Some(obj) = v.as_object_mut() {
            obj.insert(
                "candidates".into(),
                self.candidates
                    .iter()
                    .enumerate()
                    .map(|(index, path)| serde_json::json!({"index": index, "waypoints": path}))
                    .collect(),
            );
            obj.insert(
                "predicted".into(),
                self.predicted
                    .iter()
                    .map(|p| serde_json::json!({"id": p.id, "waypoints": p.timeline}))
                    .collect(),
            );
        }
        v
    }
}

/// Planner settings a round uses.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundSettings {
    /// The method.
    pub method: Method,
    /// Candidates to look for.
    pub k: usize,
    /// Planner seed (the agent mixes in its id and the round so vehicles differ).
    pub seed: u64,
    /// Candidates planned before the round, taken if its planner inputs are theirs.
    pub ahead: Option<Arc<PlannedAhead>>,
}

impl RoundSettings {
    /// The planner's parameters for these settings.
    fn plan_params(&self) -> PlanParams {
        PlanParams {
            k: self.k.max(1),
            seed: self.seed,
            single_path: self.method == Method::CapeSinglePath,
            ..PlanParams::default()
        }
    }
}

/// A round's candidates planned before the round: an agent plans its first route while the
/// fleet starts, so that the first step (every vehicle planning at once) does not wait for
/// it. The planner is a function of its inputs alone (its sampler is seeded), so a round
/// whose inputs are exactly these gets what it would have planned itself, and any other
/// round plans as usual.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedAhead {
    from: Pose,
    to: Pose,
    blockers: Vec<Pose>,
    params: PlanParams,
    planned: Result<Vec<Path>, PlanError>,
}

impl PlannedAhead {
    /// Plans the candidates from `from` to `to` around `blockers` with `settings`.
    pub fn plan(
        world: &World,
        from: Pose,
        to: Pose,
        blockers: Vec<Pose>,
        settings: &RoundSettings,
    ) -> PlannedAhead {
        let params = settings.plan_params();
        let planned = candidate_paths(world, from, to, &blockers, &params);
        PlannedAhead {
            from,
            to,
            blockers,
            params,
            planned,
        }
    }

    /// The candidates, if they were planned for exactly these inputs.
    fn for_inputs(
        &self,
        from: Pose,
        to: Pose,
        blockers: &[Pose],
        params: &PlanParams,
    ) -> Option<Result<Vec<Path>, PlanError>> {
        (self.from == from && self.to == to && self.blockers == blockers && self.params == *params)
            .then(|| self.planned.clone())
    }
}

/// The paths of the planner's candidates.
fn candidate_paths(
    world: &World,
    from: Pose,
    to: Pose,
    blockers: &[Pose],
    params: &PlanParams,
) -> Result<Vec<Path>, PlanError> {
    plan_candidates(world, from, to, blockers, params)
        .map(|c| c.into_iter().map(|c| c.path).collect())
}

/// Runs one CaPE round (see the module docs). Never fails: whatever goes wrong ends in a
/// verified timeline (at worst, staying where I am) and a report that says why.
pub fn plan_round(
    world: &World,
    snap: &Snapshot,
    langs: &Languages,
    settings: RoundSettings,
) -> RoundPlan {
    let started = Instant::now();
    let situation = snap.situation(world);
    let mut backends = Backends::default();
    let mut notes: Vec<String> = vec![];
    let solo = snap.members.iter().all(|m| m == &snap.me);
    let communicate = settings.method.negotiates() && !solo;

    // 1. Goals of the members (only language and poses went over the wire).
    let inferred: Vec<InferredGoal> = if communicate {
        match langs.call(Step::Goal, |b| {
            b.infer_goals(&GoalContext {
                situation: situation.clone(),
            })
        }) {
            Ok((g, rec)) => {
                backends.goal = Some(rec);
                g
            }
            Err(e) => {
                notes.push(format!("goal inference failed: {e}"));
                vec![]
            }
        }
    } else {
        vec![]
    };

    // 2. My instruction.
    let instruction = if communicate || !snap.utterances.is_empty() {
        match langs.call(Step::Instruction, |b| {
            b.instruction(&InstructionContext {
                situation: situation.clone(),
                inferred: inferred.clone(),
            })
        }) {
            Ok((t, rec)) => {
                backends.instruction = Some(rec);
                t
            }
            Err(e) => {
                notes.push(format!("instruction failed: {e}"));
                String::new()
            }
        }
    } else {
        String::new()
    };

    // 3. Candidates. Members taken to stay where they are block paths like obstacles.
    let mut staying: Vec<Pose> = inferred
        .iter()
        .filter(|g| g.goal.is_none())
        .filter_map(|g| situation.pose_of(&g.agent))
        .collect();
    staying.extend(snap.obstacles.iter().copied());
    let candidates: Vec<Path> = match &snap.my_goal {
        None => vec![vec![snap.my_pose]],
        Some(goal) => {
            let params = settings.plan_params();
            let ahead = settings
                .ahead
                .as_ref()
                .and_then(|a| a.for_inputs(snap.my_pose, goal.pose, &staying, &params));
            if ahead.is_some() {
                tracing::debug!(me = %snap.me, "candidates planned ahead");
            }
            let planned = ahead.unwrap_or_else(|| {
                candidate_paths(world, snap.my_pose, goal.pose, &staying, &params)
            });
            match planned {
                Ok(c) => c,
                Err(e) => {
                    notes.push(format!("planner: {e}; staying put"));
                    vec![vec![snap.my_pose]]
                }
            }
        }
    };

    // 4. Peer predictions (unconditioned): members with an inferred goal follow the
    //    planner's shortest path there; everyone else stays where they are.
    let inputs: Vec<PeerInput> = snap
        .peers
        .iter()
        .map(|p| PeerInput {
            id: p.id.clone(),
            pose: p.pose,
            goal: inferred
                .iter()
                .find(|g| g.agent == p.id)
                .and_then(|g| g.goal.as_ref())
                .map(|g| g.pose),
            path: None,
        })
        .collect();
    let predicted: Vec<(String, Path)> = if communicate {
        predict_peers(world, &inputs, settings.seed)
            .into_iter()
            .map(|p| (p.id, p.waypoints))
            .collect()
    } else {
        snap.peers
            .iter()
            .map(|p| (p.id.clone(), vec![p.pose]))
            .collect()
    };

    // 5. The program. The offline synthesis also conditions the predictions on what was
    //    said (§7.8); the verifier checks against those, whoever wrote the program.
    let ctx = ProgramContext {
        situation: situation.clone(),
        instruction: instruction.clone(),
        candidates: candidates.clone(),
        predicted: predicted.clone(),
    };
    let (program, conditioned) = if communicate || !snap.utterances.is_empty() {
        let synthesis = langs.offline.synthesize(&ctx);
        // The offline backend's program is this synthesis's text (it is deterministic):
        // written once, not again for the step.
        let text = match langs.call(Step::Program, |b| {
            if langs.is_offline(b) {
                Ok(synthesis.text.clone())
            } else {
                b.program(&ctx)
            }
        }) {
            Ok((t, rec)) => {
                backends.program = Some(rec);
                t
            }
            Err(e) => {
                notes.push(format!("program synthesis failed: {e}"));
                synthesis.text.clone()
            }
        };
        (text, synthesis.predictions)
    } else {
        (format!("select_path(0, \"{}\")", snap.me), predicted)
    };

    // 6. Verify against the conditioned predictions.
    let peers: Vec<PeerPath> = conditioned
        .into_iter()
        .map(|(id, timeline)| PeerPath {
            id,
            footprint: world.vehicle().footprint,
            timeline,
        })
        .collect();
    let parsed = dsl::parse(&program, Limits::default());
    let mut report = verify(
        world,
        &candidates,
        &parsed,
        &snap.me,
        &peers,
        VerifyOptions {
            no_verify: settings.method == Method::CapeNoVerify,
        },
    );
    report.notes.extend(notes);
    let mut timeline = report.timeline.clone();
    if timeline.is_empty() {
        timeline.push(snap.my_pose);
    }
    RoundPlan {
        timeline,
        inferred,
        instruction,
        program,
        backends,
        report,
        candidates,
        predicted: peers,
        latency_ms: started.elapsed().as_secs_f64() * 1000.0,
    }
}

/// My utterance for my turn, from my backend (falling back to offline), and who wrote it.
/// A step that fails everywhere says plainly that this member has nothing to add.
pub fn speak(
    world: &World,
    snap: &Snapshot,
    langs: &Languages,
    my_path: Option<Path>,
) -> (String, StepBackend) {
    let ctx = UtteranceContext {
        situation: snap.situation(world),
        my_path,
    };
    match langs.call(Step::Utterance, |b| b.utterance(&ctx)) {
        Ok(r) => r,
        Err(e) => {
            let mut rec = StepBackend::new("none");
            rec.fallback = Some(e.to_string());
            ("I have nothing to add.".to_string(), rec)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cape_negotiation::backend::Goal;
    use cape_planner::fleet::Fleet;

    /// car_1 of the shipped two-car fleet alone at its start, as at the first step.
    fn first_step() -> (World, Snapshot) {
        let dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../fleet_configs"));
        let fleet = Fleet::load(dir.join("parking_lot_2car.toml")).expect("fleet");
        let me = fleet.agent("car_1").expect("car_1");
        let snap = Snapshot {
            me: "car_1".into(),
            my_pose: me.start_pose,
            my_history: vec![me.start_pose],
            my_goal: Some(Goal {
                pose: me.goal_pose,
                place: None,
            }),
            peers: vec![],
            members: vec!["car_1".into()],
            round: 0,
            utterances: vec![],
            obstacles: vec![],
        };
        (World::new(&fleet.map, fleet.vehicle), snap)
    }

    fn settings(ahead: Option<PlannedAhead>) -> RoundSettings {
        RoundSettings {
            method: Method::Cape,
            k: 3,
            seed: 11,
            ahead: ahead.map(Arc::new),
        }
    }

    #[test]
    fn a_round_takes_candidates_planned_ahead_for_its_inputs_only() {
        let (world, snap) = first_step();
        let goal = snap.my_goal.as_ref().expect("goal").pose;
        let langs = Languages::offline();
        let alone = plan_round(&world, &snap, &langs, settings(None));
        assert!(!alone.candidates.is_empty());

        // Planned ahead for exactly the round's inputs: the same round.
        let ahead = PlannedAhead::plan(&world, snap.my_pose, goal, vec![], &settings(None));
        let taken = plan_round(&world, &snap, &langs, settings(Some(ahead.clone())));
        assert_eq!(taken.candidates, alone.candidates);
        assert_eq!(taken.timeline, alone.timeline);

        // Taken, not planned again: candidates swapped in behind the same inputs are what the
        // round works with.
        let stay = vec![vec![snap.my_pose]];
        assert_ne!(alone.candidates, stay);
        let mut swapped = ahead.clone();
        swapped.planned = Ok(stay.clone());
        let used = plan_round(&world, &snap, &langs, settings(Some(swapped)));
        assert_eq!(used.candidates, stay);

        // For other inputs (a blocker, another seed, another start), ignored.
        let mut blocker = snap.my_pose;
        blocker.x += 5000.0;
        for other in [
            PlannedAhead::plan(&world, snap.my_pose, goal, vec![blocker], &settings(None)),
            PlannedAhead::plan(
                &world,
                snap.my_pose,
                goal,
                vec![],
                &RoundSettings {
                    seed: 12,
                    ..settings(None)
                },
            ),
        ] {
            let mut other = other;
            other.planned = Ok(stay.clone());
            let ignored = plan_round(&world, &snap, &langs, settings(Some(other)));
            assert_eq!(ignored.candidates, alone.candidates);
        }
    }
}
