//! The offline language backend: embedded, deterministic, the default (design §7).
//!
//! - [`utterance`]: the controlled English it speaks, and [`parse_utterance`], which reads
//!   cues (destination, direction, intent) out of anyone's text.
//! - [`goals`]: goal inference by inverse planning over the map's places on the grid
//!   cost-to-go of [`cape_planner::costmap`], combined with the cues.
//! - [`instruction`]: the rule that breaks symmetry identically on every member (the
//!   [`GlobalPlan`]), the instruction text, and [`parse_instruction`] for any backend's
//!   instruction.
//! - [`condition`]: peer predictions conditioned on what the peers said (§7.8).
//! - [`timeline`]: timelines and their step-by-step separation.
//! - [`synth`]: the DSL program synthesizer.
//!
//! # What every member computes the same way
//! The instruction rule must give every member the same plan, so the offline backend builds
//! it only from what all members share: the member list in turn order, the utterances, the
//! members' announced poses and pose histories, and the map. In particular it infers *every*
//! member's goal, its own included, from those (never from its private goal), routes each
//! member along the grid cost-to-go towards that goal for [`OfflineConfig::route_horizon`]
//! steps, and calls two members in each other's way when those coarse routes come within
//! `width + separation + 2 × safety_margin` of each other (a member that stays where it is
//! is in nobody's way: it never passes, so nobody waits for it). Between two members in each
//! other's way, the one standing in the other's route goes first to clear it; but two that
//! have both stood [`STALLED_STEPS`] go by the priority order, which the liveness rule
//! rotates at each re-open (design §7.9), since the geometry would give the way to the same
//! one, which has not taken it, at every re-open. The goal step's answers
//! ([`InstructionContext::inferred`], possibly from another backend) are for the planner's
//! predictions, not for this rule.
//!
//! # Invariants
//! Deterministic (same context, same output, on every machine), no I/O, no clock, no
//! randomness; total: hostile utterance text, empty member lists, non-finite poses or a map
//! without places give an answer or a [`BackendError`], never a panic. Cost maps are cached
//! per map and vehicle for the whole process (a cost map is a function of the two alone, and
//! 24 agents in one process would otherwise each build the same one); shared routes by
//! everything they are computed from, costs from a point by the point, cues by the
//! utterance's text (all behind mutexes, so it is `Send + Sync`): a remembered answer is the
//! answer the computation would give.

pub mod condition;
pub mod goals;
pub mod instruction;
pub mod synth;
pub mod timeline;
pub mod utterance;

pub use condition::{condition_prediction, condition_predictions};
pub use goals::{infer_goal, infer_goal_with, GoalEstimate, GoalParams};
pub use instruction::{
    derive_plan, instruction_text, parse_instruction, GlobalPlan, InstructionCues,
};
pub use synth::{synthesize, SynthParams, Synthesis};
pub use utterance::{parse_utterance, Intent, Side, UtteranceCues};

use crate::backend::{
    BackendError, Goal, GoalContext, InferredGoal, InstructionContext, LanguageBackend,
    ProgramContext, Situation, Step, UtteranceContext,
};
use cape_planner::collision::World;
use cape_planner::costmap::CostMap;
use cape_planner::geom::{Point, Pose, VehicleParams};
use cape_planner::map::{Map, Place};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex, OnceLock};
use utterance::{compose_utterance, offset_phrase_between, Proposal};

/// The offline backend's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OfflineConfig {
    /// Name the destination spot in utterances ("parking spot 3"); false says only its kind
    /// ("a parking spot"), as in the paper's setting.
    pub name_spots: bool,
    /// Goal inference weights.
    pub goals: GoalParams,
    /// Synthesizer knobs.
    pub synth: SynthParams,
    /// Steps of each member's coarse route used to decide who is in whose way.
    pub route_horizon: usize,
}

impl Default for OfflineConfig {
    fn default() -> Self {
        OfflineConfig {
            name_spots: true,
            goals: GoalParams::default(),
            synth: SynthParams::default(),
            route_horizon: 12,
        }
    }
}

/// The embedded deterministic backend. Cheap to create; its cost maps come from a cache the
/// whole process shares.
#[derive(Debug, Default)]
pub struct OfflineBackend {
    config: OfflineConfig,
    routes: Memo<SharedRoute, ROUTE_MEMO_SIZE>,
    costs: Memo<CostsFrom, COSTS_MEMO_SIZE>,
    cues: Memo<(String, UtteranceCues), CUES_MEMO_SIZE>,
}

/// A small memo of the last `N` entries, each holding an answer and what it was computed
/// from, the oldest forgotten first. Looked up by the caller's test of those inputs.
#[derive(Debug)]
struct Memo<E, const N: usize>(Mutex<VecDeque<E>>);

impl<E, const N: usize> Default for Memo<E, N> {
    fn default() -> Self {
        Memo(Mutex::new(VecDeque::new()))
    }
}

impl<E, const N: usize> Memo<E, N> {
    /// The answer of the first entry that `matches`.
    fn find<T>(&self, matches: impl Fn(&E) -> bool, answer: impl Fn(&E) -> T) -> Option<T> {
        let entries = self.0.lock().unwrap_or_else(|e| e.into_inner());
        entries.iter().find(|e| matches(e)).map(answer)
    }

    /// Keeps `entry`, forgetting the oldest beyond `N`.
    fn remember(&self, entry: E) {
        let mut entries = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if entries.len() >= N {
            entries.pop_front();
        }
        entries.push_back(entry);
    }
}

/// How many cost maps the process-wide cache keeps.
const CACHE_SIZE: usize = 4;

/// The process-wide cost maps, oldest first. An entry is made (under the lock) before its
/// map is built (outside it): backends asking for the same map at once wait for the one
/// build, and a build blocks no one asking for another map.
static COSTMAPS: Mutex<Vec<CostMapEntry>> = Mutex::new(Vec::new());

/// One map and vehicle's cost map, built once.
struct CostMapEntry {
    map: Map,
    vehicle: VehicleParams,
    built: Arc<OnceLock<Arc<CostMap>>>,
}

/// How many shared routes the memo keeps: a round of a large session asks for every
/// member's route several times over (each turn's utterance, the instruction, the program),
/// all from the same poses and, turn by turn, mostly the same utterances.
const ROUTE_MEMO_SIZE: usize = 96;

/// How many points' costs to every place the memo keeps: a round asks for the first and
/// the latest pose of every member's track, again in every turn and step of the round.
const COSTS_MEMO_SIZE: usize = 128;

/// How many utterances' cues the memo keeps (every step reads every member's latest).
const CUES_MEMO_SIZE: usize = 64;

/// The costs from one point to every place of a cost map.
#[derive(Debug)]
struct CostsFrom {
    costmap: Arc<CostMap>,
    x: u64,
    y: u64,
    costs: Arc<[Option<f64>]>,
}

/// One member's shared route and everything [`OfflineBackend::shared_route`] computed it
/// from. The cost map is held, not just pointed to, so its address cannot be reused by
/// another map while the entry lives.
#[derive(Debug)]
struct SharedRoute {
    costmap: Arc<CostMap>,
    id: String,
    track: Vec<Pose>,
    said: Option<String>,
    others: Vec<Pose>,
    route: Arc<Vec<Point>>,
}

impl OfflineBackend {
    /// A backend with the default settings.
    pub fn new() -> OfflineBackend {
        OfflineBackend::default()
    }

    /// A backend with these settings.
    pub fn with_config(config: OfflineConfig) -> OfflineBackend {
        OfflineBackend {
            config,
            routes: Memo::default(),
            costs: Memo::default(),
            cues: Memo::default(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &OfflineConfig {
        &self.config
    }

    /// The cost map of `world`'s map and vehicle: computed on first use in the process, then
    /// shared by every backend.
    pub fn costmap(&self, world: &World) -> Arc<CostMap> {
        let built = {
            let mut cache = COSTMAPS.lock().unwrap_or_else(|e| e.into_inner());
            match cache
                .iter()
                .find(|e| &e.map == world.map() && &e.vehicle == world.vehicle())
            {
                Some(e) => Arc::clone(&e.built),
                None => {
                    if cache.len() >= CACHE_SIZE {
                        cache.remove(0);
                    }
                    let built = Arc::new(OnceLock::new());
                    cache.push(CostMapEntry {
                        map: world.map().clone(),
                        vehicle: *world.vehicle(),
                        built: Arc::clone(&built),
                    });
                    built
                }
            }
        };
        Arc::clone(built.get_or_init(|| Arc::new(CostMap::new(world.map(), world.vehicle()))))
    }

    /// The cues of every member's latest utterance, in member order.
    fn member_cues(&self, situation: &Situation<'_>) -> Vec<(String, UtteranceCues)> {
        members(situation)
            .into_iter()
            .filter_map(|m| situation.last_said_by(&m).map(|t| (m, self.cues_of(t))))
            .collect()
    }

    /// [`parse_utterance`] of `text`, remembered.
    fn cues_of(&self, text: &str) -> UtteranceCues {
        if let Some(hit) = self.cues.find(|(t, _)| t == text, |(_, c)| c.clone()) {
            return hit;
        }
        let cues = parse_utterance(text);
        self.cues.remember((text.to_string(), cues.clone()));
        cues
    }

    /// [`CostMap::costs_to_places`] from `p` on `cm`, remembered.
    fn costs_from(&self, cm: &Arc<CostMap>, p: &Point) -> Arc<[Option<f64>]> {
        let (x, y) = (p.x.to_bits(), p.y.to_bits());
        if let Some(hit) = self.costs.find(
            |e| e.x == x && e.y == y && Arc::ptr_eq(&e.costmap, cm),
            |e| Arc::clone(&e.costs),
        ) {
            return hit;
        }
        let costs: Arc<[Option<f64>]> = cm.costs_to_places(p).into();
        self.costs.remember(CostsFrom {
            costmap: Arc::clone(cm),
            x,
            y,
            costs: Arc::clone(&costs),
        });
        costs
    }

    /// The poses of every member but `id` (for the occupied-place prior).
    fn other_member_poses(situation: &Situation<'_>, id: &str) -> Vec<Pose> {
        members(situation)
            .iter()
            .filter(|m| *m != id)
            .filter_map(|m| situation.pose_of(m))
            .collect()
    }

    /// The coarse route every member computes for member `id` from shared data (the
    /// instruction rule's input): towards the goal inferred from its track, its latest
    /// utterance and the other members' poses, along the cost map `cm` (this backend's
    /// [`Self::costmap`] of the world), one point per `max_step`, `route_horizon` steps.
    /// Empty for a vehicle the situation does not know. Memoised on exactly those inputs.
    pub fn shared_route(
        &self,
        situation: &Situation<'_>,
        cm: &Arc<CostMap>,
        id: &str,
    ) -> Arc<Vec<Point>> {
        let Some(track) = situation.track_of(id) else {
            return Arc::new(vec![]);
        };
        let said = situation.last_said_by(id);
        let others = Self::other_member_poses(situation, id);
        let same_inputs = |e: &SharedRoute| {
            e.id == id
                && Arc::ptr_eq(&e.costmap, cm)
                && e.said.as_deref() == said
                && e.track == track
                && e.others == others
        };
        if let Some(hit) = self.routes.find(same_inputs, |e| Arc::clone(&e.route)) {
            return hit;
        }
        let route = Arc::new(self.route_from(situation, cm, &track, said, &others));
        self.routes.remember(SharedRoute {
            costmap: Arc::clone(cm),
            id: id.to_string(),
            track,
            said: said.map(str::to_string),
            others,
            route: Arc::clone(&route),
        });
        route
    }

    /// The computation behind [`Self::shared_route`]: goal inference over the places, then
    /// the cost map's route to the likeliest one (none for a vehicle that said it stays).
    fn route_from(
        &self,
        situation: &Situation<'_>,
        cm: &Arc<CostMap>,
        track: &[Pose],
        said: Option<&str>,
        others: &[Pose],
    ) -> Vec<Point> {
        let Some(pose) = track.last().copied().filter(Pose::is_finite) else {
            return vec![];
        };
        let cues = said.map(|t| self.cues_of(t));
        let est = infer_goal_with(
            situation.map(),
            |p| self.costs_from(cm, p),
            track,
            cues.as_ref(),
            others,
            &self.config.goals,
        );
        let route = if est.staying {
            None
        } else if let Some(point) = est.point {
            cm.route_to_point(&pose.point(), point.point())
        } else {
            est.best()
                .and_then(|(i, _)| cm.route_to_place(i, &pose.point()))
        };
        let route = route.unwrap_or_else(|| vec![pose.point()]);
        resample_points(
            &route,
            situation.world.vehicle().max_step,
            self.config.route_horizon,
        )
    }

    /// The plan every member derives from the shared data of `situation` (see the module
    /// docs): the same on every member given the same member list, utterances and poses.
    pub fn plan(&self, situation: &Situation<'_>) -> GlobalPlan {
        let cm = self.costmap(situation.world);
        let members = members(situation);
        let cues = self.member_cues(situation);
        let routes: Vec<(String, Arc<Vec<Point>>)> = members
            .iter()
            .map(|m| (m.clone(), self.shared_route(situation, &cm, m)))
            .collect();
        let threshold = conflict_threshold(situation.world.vehicle());
        let route_of = |id: &str| {
            routes
                .iter()
                .find(|(m, _)| m == id)
                .map(|(_, r)| r.as_slice())
        };
        derive_plan(&members, &cues, |a, b| match (route_of(a), route_of(b)) {
            (Some(ra), Some(rb)) => {
                goes_somewhere(ra)
                    && goes_somewhere(rb)
                    && instruction::routes_conflict(ra, rb, threshold)
            }
            _ => false,
        })
    }

    /// The synthesis behind [`LanguageBackend::program`], with its conditioned predictions
    /// (give those to the verifier), timeline and notes.
    pub fn synthesize(&self, ctx: &ProgramContext<'_>) -> Synthesis {
        let s = &ctx.situation;
        let plan = self.plan(s);
        let names = members(s);
        let cues = parse_instruction(&ctx.instruction, &s.me, &names);
        synthesize(
            &s.me,
            &cues,
            Some(&plan),
            &ctx.candidates,
            &ctx.predicted,
            s.world,
            &self.config.synth,
        )
    }
}

/// The session's members in turn order, deduplicated, me included (appended when missing).
fn members(situation: &Situation<'_>) -> Vec<String> {
    let mut out: Vec<String> = vec![];
    for m in &situation.members {
        if !out.contains(m) {
            out.push(m.clone());
        }
    }
    if !out.contains(&situation.me) {
        out.push(situation.me.clone());
    }
    out
}

/// False for the route of a member that stays where it is (one that said so, or parked at
/// its goal): such a member is in nobody's way for the instruction rule, since waiting for it
/// to pass would be waiting for ever; the planner routes round it as an obstacle instead.
fn goes_somewhere(route: &[Point]) -> bool {
    route.len() > 1
}

/// Steps two members of a session must both have stood for before the priority order, not
/// who stands in whose way, decides between them: the negotiator's default `max_hold_steps`,
/// after which a held vehicle re-opens with the order rotated.
pub const STALLED_STEPS: usize = 10;

/// Has the vehicle whose track (oldest first) is `track` stood where it is, heading
/// included, for the last `steps` steps? A shorter track has not.
fn has_stood(track: &[Pose], steps: usize) -> bool {
    let Some(now) = track.last() else {
        return false;
    };
    track.len() > steps
        && track[track.len() - 1 - steps..]
            .iter()
            .all(|p| p.distance(now) <= 1e-6 && (p.theta - now.theta).abs() <= 1e-6)
}

/// Two coarse routes closer than this are in each other's way.
fn conflict_threshold(v: &VehicleParams) -> f64 {
    v.footprint.width + v.separation + 2.0 * v.safety_margin
}

/// Points along a polyline every `step` map units, at most `horizon` steps, starting at its
/// first point.
fn resample_points(points: &[Point], step: f64, horizon: usize) -> Vec<Point> {
    let Some(first) = points.first() else {
        return vec![];
    };
    let step = if step.is_finite() && step > 0.0 {
        step
    } else {
        150.0
    };
    let mut out = vec![*first];
    let mut need = step;
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let seg = (b - a).norm();
        if !seg.is_finite() {
            break;
        }
        let mut at = 0.0;
        while seg - at >= need {
            at += need;
            out.push(a + (b - a) * (at / seg));
            need = step;
            if out.len() > horizon {
                return out;
            }
        }
        need -= seg - at;
    }
    if let Some(last) = points.last() {
        if out.len() <= horizon && out.last() != Some(last) {
            out.push(*last);
        }
    }
    out
}

/// The place a goal refers to: by name, else a place within 50 map units of its pose.
fn goal_place<'m>(map: &'m Map, goal: &Goal) -> Option<&'m Place> {
    goal.place
        .as_deref()
        .and_then(|n| map.place(n))
        .or_else(|| {
            map.places
                .iter()
                .find(|p| p.pose.distance(&goal.pose) < 50.0)
        })
}

fn invalid(step: Step, reason: &str) -> BackendError {
    BackendError::InvalidContext {
        step,
        reason: reason.to_string(),
    }
}

impl LanguageBackend for OfflineBackend {
    fn name(&self) -> &str {
        "offline"
    }

    fn utterance(&self, ctx: &UtteranceContext<'_>) -> Result<String, BackendError> {
        let s = &ctx.situation;
        if !s.my_pose.is_finite() {
            return Err(invalid(Step::Utterance, "my_pose is not finite"));
        }
        let cm = self.costmap(s.world);
        let v = s.world.vehicle();
        let place = s.my_goal.as_ref().and_then(|g| goal_place(s.map(), g));
        // My own route: my plan if I have one, else the cost map towards my goal.
        let my_route: Vec<Point> = match (&ctx.my_path, &s.my_goal) {
            (Some(p), _) if !p.is_empty() => {
                let pts: Vec<Point> = p
                    .iter()
                    .filter(|q| q.is_finite())
                    .map(|q| q.point())
                    .collect();
                resample_points(&pts, v.max_step, self.config.route_horizon)
            }
            (_, Some(goal)) if goal.pose.is_finite() => {
                let field = match place.and_then(|pl| cm.place_index(&pl.name)) {
                    Some(i) => cm.route_to_place(i, &s.my_pose.point()),
                    None => cm.route_to_point(&s.my_pose.point(), goal.pose.point()),
                };
                let pts = field.unwrap_or_else(|| vec![s.my_pose.point()]);
                resample_points(&pts, v.max_step, self.config.route_horizon)
            }
            _ => vec![s.my_pose.point()],
        };
        // A plan that ends where I stand, short of my goal, is the planner saying there is
        // no way through yet: I cannot go first, so I must not claim to (the others would
        // wait for a vehicle that is not going anywhere): I wait for those in my way.
        let stuck = ctx.my_path.as_ref().is_some_and(|p| {
            p.len() <= 1
                && s.my_goal
                    .as_ref()
                    .is_some_and(|g| g.pose.distance(&s.my_pose) >= 1.0)
        });
        // Who has said what so far, and who is in my way.
        let members = members(s);
        let cues = self.member_cues(s);
        let order = instruction::go_order(&members, &cues);
        let threshold = conflict_threshold(v);
        let my_rank = order.iter().position(|m| *m == s.me).unwrap_or(order.len());
        let i_have_stood = has_stood(&s.track_of(&s.me).unwrap_or_default(), STALLED_STEPS);
        let mut in_way_before = vec![];
        let mut in_way = vec![];
        for (rank, m) in order.iter().enumerate() {
            if *m == s.me {
                continue;
            }
            let r = self.shared_route(s, &cm, m);
            if !goes_somewhere(&r) || !instruction::routes_conflict(&my_route, &r, threshold) {
                continue;
            }
            in_way.push(m.clone());
            // Waiting where I stand cannot let a peer by whose way I stand in (and whose
            // spot is not on my way): I go first, clearing it, whatever the order says; and
            // the other way round, I wait for a later peer that stands in my way (unless it
            // is staying there: waiting for it would be forever).
            let theirs_blocked = instruction::stands_in_the_way(&r, &s.my_pose.point(), threshold);
            let mine_blocked = s
                .pose_of(m)
                .is_some_and(|p| instruction::stands_in_the_way(&my_route, &p.point(), threshold));
            // The two of us standing for STALLED_STEPS: whichever the geometry let go first
            // has not gone (the other stands in the sweep of its turn, say, and cannot back
            // out of its reach), and the geometry would say the same at every re-open. The
            // priority order decides instead, which the liveness rule rotates at each re-open
            // (design §7.9), so that each of the pair in turn gets the way.
            let stalled =
                i_have_stood && has_stood(&s.track_of(m).unwrap_or_default(), STALLED_STEPS);
            let before = match (theirs_blocked, mine_blocked) {
                _ if stuck => true,
                _ if stalled => rank < my_rank,
                (true, false) => false,
                (false, true) => true,
                _ => rank < my_rank,
            };
            if before {
                in_way_before.push(m.clone());
            }
        }
        let proposal = if s.my_goal.is_none() {
            Proposal::Yield(vec![])
        } else if !in_way_before.is_empty() {
            Proposal::Yield(in_way_before)
        } else if !in_way.is_empty() {
            Proposal::GoFirst
        } else {
            Proposal::CarryOn
        };
        // Keep right when I go first past someone coming the other way.
        let lateral = match (&proposal, my_route.get(1)) {
            (Proposal::GoFirst, Some(next)) => {
                let mine = *next - s.my_pose.point();
                let head_on = in_way.iter().any(|m| {
                    let r = self.shared_route(s, &cm, m);
                    match (r.first(), r.get(1)) {
                        (Some(a), Some(b)) => {
                            let theirs = b - a;
                            let toward = a - s.my_pose.point();
                            mine.dot(&theirs) < -0.7 * mine.norm() * theirs.norm()
                                && mine.dot(&toward) > 0.0
                        }
                        _ => false,
                    }
                });
                head_on.then_some(Side::Right)
            }
            _ => None,
        };
        let text = match (place, &s.my_goal) {
            (None, Some(goal)) if goal.pose.is_finite() => {
                // A goal that is not a named place: how far it is, right or left and up or
                // down, so that the others can infer the point itself.
                let t = compose_utterance(None, &s.my_pose, &proposal, lateral, false);
                let whereabouts = offset_phrase_between(s.map(), &s.my_pose, &goal.pose)
                    .unwrap_or_else(|| "nearby".to_string());
                t.replacen(
                    "Staying where I am.",
                    &format!("Heading to a point {whereabouts}."),
                    1,
                )
            }
            _ => compose_utterance(
                place,
                &s.my_pose,
                &proposal,
                lateral,
                self.config.name_spots,
            ),
        };
        Ok(text)
    }

    fn infer_goals(&self, ctx: &GoalContext<'_>) -> Result<Vec<InferredGoal>, BackendError> {
        let s = &ctx.situation;
        let cm = self.costmap(s.world);
        let member_peers: Vec<&str> = s
            .peers
            .iter()
            .map(|p| p.id.as_str())
            .filter(|id| s.members.iter().any(|m| m == id))
            .collect();
        let targets: Vec<&str> = if member_peers.is_empty() {
            s.peers.iter().map(|p| p.id.as_str()).collect()
        } else {
            member_peers
        };
        let mut out = vec![];
        for id in targets {
            if id == s.me {
                continue;
            }
            let Some(track) = s.track_of(id) else {
                continue;
            };
            let cues = s.last_said_by(id).map(|t| self.cues_of(t));
            let mut others: Vec<Pose> = vec![s.my_pose];
            others.extend(s.peers.iter().filter(|p| p.id != id).map(|p| p.pose));
            let est = infer_goal_with(
                s.map(),
                |p| self.costs_from(&cm, p),
                &track,
                cues.as_ref(),
                &others,
                &self.config.goals,
            );
            let ranking: Vec<(String, f64)> = est
                .ranking
                .iter()
                .take(5)
                .filter_map(|(i, p)| s.map().places.get(*i).map(|pl| (pl.name.clone(), *p)))
                .collect();
            let goal = if est.staying {
                None
            } else if let Some(pose) = est.point {
                Some(Goal { pose, place: None })
            } else {
                est.best()
                    .and_then(|(i, _)| s.map().places.get(i))
                    .map(|pl| Goal {
                        pose: pl.pose,
                        place: Some(pl.name.clone()),
                    })
            };
            let confidence = if est.staying || est.point.is_some() {
                1.0
            } else {
                est.best().map(|b| b.1).unwrap_or(0.0)
            };
            out.push(InferredGoal {
                agent: id.to_string(),
                goal,
                confidence,
                ranking,
            });
        }
        Ok(out)
    }

    fn instruction(&self, ctx: &InstructionContext<'_>) -> Result<String, BackendError> {
        let plan = self.plan(&ctx.situation);
        Ok(instruction_text(&plan, &ctx.situation.me))
    }

    fn program(&self, ctx: &ProgramContext<'_>) -> Result<String, BackendError> {
        Ok(self.synthesize(ctx).text)
    }
}
