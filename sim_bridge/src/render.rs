//! Pictures of an episode. Drawing lives in one place, the planner's renderer
//! (`cape_planner::render`); this module only turns an episode into what it draws.
//!
//! The renderer is not on `main` yet: [`episode_png`] reports that, and the run folder lists
//! `episode.png` as skipped, until it is wired in here.

use crate::record::Recording;
use crate::world::SimWorld;
use cape_planner::fleet::Fleet;

/// Why there is no PNG yet.
pub const RENDERER_PENDING: &str =
    "the renderer (cape_planner::render) is not on main yet; episode.png is not drawn";

/// The top-down PNG of the whole episode: the map, every vehicle's path, its final pose,
/// its goal, and the collisions marked. Err with a reason when it cannot be drawn.
pub fn episode_png(fleet: &Fleet, world: &SimWorld, rec: &Recording) -> Result<Vec<u8>, String> {
    let _ = (fleet, world, rec);
    Err(RENDERER_PENDING.to_string())
}
