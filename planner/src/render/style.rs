//! Colours. Everything the renderer paints takes its colour from here, so the replay page
//! and other pictures can match it (the palettes are public).

use crate::map::{ObstacleKind, PlaceKind};
use tiny_skia::Color;

/// Vehicle colours as RGB, indexed by [`super::VehicleMark::colour`] modulo the length.
/// Predicted paths, goals and trails of a vehicle use its colour.
pub const VEHICLE_PALETTE: [[u8; 3]; 8] = [
    [31, 102, 196], // blue
    [236, 112, 20], // orange
    [0, 150, 150],  // teal
    [196, 62, 150], // pink
    [120, 84, 178], // violet
    [150, 130, 20], // olive
    [139, 87, 42],  // brown
    [90, 100, 115], // slate
];

/// Candidate path colours as RGB, indexed by candidate index modulo the length; chosen to
/// stand apart from the first vehicle colours and from one another.
pub const CANDIDATE_PALETTE: [[u8; 3]; 6] = [
    [22, 150, 60],  // green
    [214, 39, 40],  // red
    [148, 40, 200], // purple
    [200, 150, 0],  // amber
    [0, 120, 215],  // azure
    [230, 80, 160], // magenta
];

pub(crate) fn rgb(c: [u8; 3]) -> Color {
    Color::from_rgba8(c[0], c[1], c[2], 255)
}

pub(crate) fn rgba(c: [u8; 3], a: u8) -> Color {
    Color::from_rgba8(c[0], c[1], c[2], a)
}

/// The colour of vehicle palette entry `i` (any index).
pub(crate) fn vehicle(i: usize) -> [u8; 3] {
    VEHICLE_PALETTE[i % VEHICLE_PALETTE.len()]
}

/// The colour of candidate `i` (any index).
pub(crate) fn candidate(i: usize) -> [u8; 3] {
    CANDIDATE_PALETTE[i % CANDIDATE_PALETTE.len()]
}

/// A colour mixed towards white by `t` in [0, 1].
pub(crate) fn lighten(c: [u8; 3], t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    c.map(|v| (f32::from(v) + (255.0 - f32::from(v)) * t).round() as u8)
}

/// A colour mixed towards black by `t` in [0, 1].
pub(crate) fn darken(c: [u8; 3], t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    c.map(|v| (f32::from(v) * (1.0 - t)).round() as u8)
}

/// The canvas outside the map and the drivable surface.
pub(crate) const BACKGROUND: [u8; 3] = [250, 250, 247];
/// Grid lines.
pub(crate) const GRID: [u8; 3] = [226, 228, 232];
/// Text on light ground.
pub(crate) const INK: [u8; 3] = [30, 33, 38];
/// Secondary text (grid numbers, waypoint numbers).
pub(crate) const INK_SOFT: [u8; 3] = [95, 100, 110];
/// Collision crosses.
pub(crate) const COLLISION: [u8; 3] = [220, 20, 30];
/// Bay outlines.
pub(crate) const BAY: [u8; 3] = [170, 174, 182];
/// Exit arrows.
pub(crate) const EXIT: [u8; 3] = [22, 140, 70];
/// Charger bolts.
pub(crate) const CHARGER: [u8; 3] = [240, 180, 0];
/// The trajectory view.
pub(crate) const TRAJECTORY: [u8; 3] = [40, 44, 52];

/// Fill and name colour of an obstacle kind.
pub(crate) fn obstacle(kind: ObstacleKind) -> ([u8; 3], [u8; 3]) {
    const LIGHT_TEXT: [u8; 3] = [245, 245, 245];
    match kind {
        ObstacleKind::Fence => ([70, 72, 78], LIGHT_TEXT),
        ObstacleKind::Curb => ([160, 162, 166], INK),
        ObstacleKind::ParkedCar => ([120, 138, 160], LIGHT_TEXT),
        ObstacleKind::Island => ([150, 196, 128], [30, 70, 25]),
        ObstacleKind::Building => ([150, 105, 75], LIGHT_TEXT),
        ObstacleKind::Pillar => ([50, 50, 56], LIGHT_TEXT),
        ObstacleKind::Unreachable => ([190, 190, 190], [70, 70, 70]),
    }
}

/// Outline colour of a place's bay.
pub(crate) fn place(kind: PlaceKind) -> [u8; 3] {
    match kind {
        PlaceKind::Parking => BAY,
        PlaceKind::Charging => [200, 160, 40],
        PlaceKind::Exit => EXIT,
    }
}
