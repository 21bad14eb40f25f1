//! Maps: the static world a fleet shares, loaded from TOML (design §12) and validated.
//!
//! Coordinates are in the map frame (origin top-left, +x right, +y down), map units.

use crate::geom::{Point, Pose};
use serde::{Deserialize, Serialize};

/// A validated map. Every obstacle lies inside the map, no two obstacles overlap, and every
/// place is inside the map and outside every obstacle.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    /// The map's name, e.g. `parking_lot`.
    pub name: String,
    /// Extent along +x, map units.
    pub width: f64,
    /// Extent along +y, map units.
    pub height: f64,
    /// How many map units make one metre (the parking lot uses 100: centimetres).
    pub units_per_meter: f64,
    /// The obstacles, in file order. Names are unique.
    pub obstacles: Vec<Obstacle>,
    /// The named places, in file order. Names are unique.
    pub places: Vec<Place>,
}

/// A named obstacle: a simple polygon in the map frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    /// The name prompts and programs refer to, e.g. `fence_north`.
    pub name: String,
    /// What it is.
    pub kind: ObstacleKind,
    /// Vertices in order (either winding); a `rect` is stored as its four corners.
    pub polygon: Vec<Point>,
}

/// What an obstacle is; it changes how it is drawn and described, never how it collides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleKind {
    /// A fence or wall.
    Fence,
    /// A raised curb.
    Curb,
    /// A car that is parked and stays.
    ParkedCar,
    /// A pillar.
    Pillar,
    /// A building.
    Building,
    /// An area no vehicle may enter (drawn grey).
    Unreachable,
    /// A planted island.
    Island,
}

/// A named pose vehicles start from or head to.
#[derive(Debug, Clone, PartialEq)]
pub struct Place {
    /// The name, e.g. `1` or `A`.
    pub name: String,
    /// What it is for.
    pub kind: PlaceKind,
    /// The pose a vehicle has when it is parked there.
    pub pose: Pose,
}

/// What a place is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlaceKind {
    /// A parking spot: a vehicle that arrives stays as an obstacle.
    Parking,
    /// A charging spot: like parking, with a charger.
    Charging,
    /// The exit: a vehicle that arrives leaves the world.
    Exit,
}

impl Map {
    /// The place with this name.
    pub fn place(&self, name: &str) -> Option<&Place> {
        self.places.iter().find(|p| p.name == name)
    }

    /// The obstacle with this name.
    pub fn obstacle(&self, name: &str) -> Option<&Obstacle> {
        self.obstacles.iter().find(|o| o.name == name)
    }
}
