//! CaPE planning core.
//!
//! Everything a vehicle needs to plan alone, with no network and no clock:
//!
//! - [`geom`]: poses, headings, the vehicle footprint and the one motion model (§3 of the
//!   design): during a step the position moves linearly and the heading turns linearly, the
//!   shorter way.
//! - [`map`]: maps loaded from TOML and validated.
//! - [`collision`]: the swept footprint against obstacles and the map boundary, and
//!   vehicle–vehicle separation per step.
//! - [`costmap`]: occupancy grid and grid cost-to-go towards the map's places.
//! - [`homotopy`]: homotopy class signatures of paths.
//! - [`rrt`]: the homotopy-aware RRT that proposes candidate paths.
//! - [`predict`]: peer path prediction.
//! - [`dsl`]: the CaPE path-editing DSL (parse, print, apply).
//! - [`verify`]: the verifier that drops unsafe program lines.
//! - [`scene`] and [`fleet`]: the scene and fleet files; [`suite`]: evaluation suites and
//!   their seeded episode generators.
//! - [`render`]: the one renderer: top-down PNGs of a map, paths and poses.
//!
//! Frame: the map frame is the image frame (origin top-left, +x right, +y down). Headings are
//! degrees, 0° facing +x, +90° facing +y, normalised to (-180, 180]. Lengths are map units.

pub mod collision;
pub mod costmap;
pub mod dsl;
pub mod fleet;
pub mod geom;
pub mod homotopy;
pub mod map;
pub mod predict;
pub mod render;
pub mod rng;
pub mod rrt;
pub mod scene;
pub mod suite;
pub mod verify;

pub use geom::{Footprint, Pose, VehicleParams};
pub use map::Map;
