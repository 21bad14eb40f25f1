//! The multimodal context: the pictures each step sends, drawn by the one renderer
//! ([`cape_planner::render`]) and sent as PNG data URLs. Each picture shows only what the
//! member knows (§7.6): its own plan and goal, the peers' poses and trails, and its own
//! predictions of the peers' paths.

use crate::backend::{
    GoalContext, InstructionContext, ProgramContext, Situation, UtteranceContext,
};
use base64::Engine as _;
use cape_planner::render::{render_png, RenderOptions, RenderScene, VehicleMark};

/// The longest side of a picture, pixels: large enough to read the labels, small enough to
/// keep a vision model's image tokens down.
pub const IMAGE_SIDE: f64 = 1280.0;

/// The most pictures one goal-inference request carries (one per peer).
pub const MAX_GOAL_IMAGES: usize = 4;

/// A PNG as a `data:` URL.
pub fn data_url(png: &[u8]) -> String {
    format!(
        "data:image/png;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(png)
    )
}

fn options(s: &Situation<'_>) -> RenderOptions {
    let map = s.map();
    let side = map.width.max(map.height);
    let scale = if side.is_finite() && side > 0.0 {
        (IMAGE_SIDE / side).min(RenderOptions::default().scale)
    } else {
        RenderOptions::default().scale
    };
    RenderOptions {
        scale,
        ..RenderOptions::default()
    }
}

/// Me (colour 0, labelled as me) and every peer I see, at their poses.
fn vehicles(s: &Situation<'_>, title: String) -> RenderScene {
    let fp = s.world.vehicle().footprint;
    let mut scene = RenderScene::for_map(s.map())
        .with_title(title)
        .with_vehicle_mark(VehicleMark {
            id: s.me.clone(),
            pose: s.my_pose,
            footprint: fp,
            colour: 0,
            label: format!("{} (me)", s.me),
        });
    for p in &s.peers {
        scene = scene.with_vehicle(p.id.clone(), p.pose, fp);
    }
    scene
}

fn with_my_goal(scene: RenderScene, s: &Situation<'_>) -> RenderScene {
    match &s.my_goal {
        Some(g) => scene.with_goal(s.me.clone(), g.pose, "My goal"),
        None => scene,
    }
}

fn png(scene: &RenderScene, s: &Situation<'_>) -> Option<Vec<u8>> {
    match render_png(scene, &options(s)) {
        Ok(bytes) => Some(bytes),
        Err(e) => {
            // A map the renderer cannot draw still gets a text-only request.
            tracing::warn!(error = %e, "the context picture could not be drawn");
            None
        }
    }
}

/// The utterance step's picture: me, my goal and my planned path (`Path 0`), the peers.
pub fn utterance(ctx: &UtteranceContext<'_>) -> Vec<Vec<u8>> {
    let s = &ctx.situation;
    let mut scene = with_my_goal(vehicles(s, format!("{}: my plan", s.me)), s);
    if let Some(p) = &ctx.my_path {
        scene = scene.with_candidates([p.clone()]);
    }
    png(&scene, s).into_iter().collect()
}

/// The goal step's pictures: one trajectory view per peer (start, trail, current pose), in
/// the order of `peers`, at most [`MAX_GOAL_IMAGES`].
pub fn goals(ctx: &GoalContext<'_>, peers: &[&str]) -> Vec<Vec<u8>> {
    let s = &ctx.situation;
    peers
        .iter()
        .take(MAX_GOAL_IMAGES)
        .filter_map(|id| {
            let track = s.track_of(id)?;
            let (start, current) = (*track.first()?, *track.last()?);
            let scene = vehicles(s, format!("{id}: where it has been"))
                .with_trajectory_view(start, track, current);
            png(&scene, s)
        })
        .collect()
}

/// The instruction step's picture: everyone, with my goal and the peers' inferred goals.
pub fn instruction(ctx: &InstructionContext<'_>) -> Vec<Vec<u8>> {
    let s = &ctx.situation;
    let mut scene = with_my_goal(vehicles(s, format!("{}: the negotiation", s.me)), s);
    for g in &ctx.inferred {
        if let Some(goal) = &g.goal {
            let label = goal
                .place
                .clone()
                .unwrap_or_else(|| format!("{} goal?", g.agent));
            scene = scene.with_goal(g.agent.clone(), goal.pose, label);
        }
    }
    png(&scene, s).into_iter().collect()
}

/// The program step's picture: my candidates (solid, `Path k`, waypoint numbers), the
/// predicted peer paths (dashed), everyone's pose, my goal.
pub fn program(ctx: &ProgramContext<'_>) -> Vec<Vec<u8>> {
    let s = &ctx.situation;
    let mut scene = with_my_goal(vehicles(s, format!("{}: candidate paths", s.me)), s)
        .with_candidates(ctx.candidates.iter().cloned());
    for (id, path) in &ctx.predicted {
        scene = scene.with_predicted(id.clone(), path.clone());
    }
    png(&scene, s).into_iter().collect()
}
