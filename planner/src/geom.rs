//! Poses, headings, the vehicle footprint and the motion model.
//!
//! All coordinates are in the map frame (origin top-left, +x right, +y down) and map units.
//! Headings are degrees: 0° faces +x, +90° faces +y (down), so a positive turn is clockwise on
//! screen. Every heading this module returns is normalised to (-180, 180].

use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

/// A point in the map frame, map units.
pub type Point = Point2<f64>;

/// A vehicle pose in the map frame: position in map units, heading `theta` in degrees.
///
/// Serialises as `[x, y, theta]`, the form every file and JSON output uses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "[f64; 3]", into = "[f64; 3]")]
pub struct Pose {
    /// Position along +x (right), map units.
    pub x: f64,
    /// Position along +y (down), map units.
    pub y: f64,
    /// Heading in degrees, 0° = +x, +90° = +y.
    pub theta: f64,
}

impl From<[f64; 3]> for Pose {
    fn from([x, y, theta]: [f64; 3]) -> Self {
        Pose { x, y, theta }
    }
}

impl From<Pose> for [f64; 3] {
    fn from(p: Pose) -> Self {
        [p.x, p.y, p.theta]
    }
}

impl Pose {
    /// A pose; `theta` is normalised to (-180, 180].
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose {
            x,
            y,
            theta: normalize_deg(theta),
        }
    }

    /// The position as a point.
    pub fn point(&self) -> Point {
        Point::new(self.x, self.y)
    }

    /// Euclidean distance between the two positions, map units (headings ignored).
    pub fn distance(&self, other: &Pose) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }

    /// True when every field is finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }

    /// The pose a fraction `t` in [0, 1] of the way through one step from `self` to `to`:
    /// position linear, heading turning linearly the shorter way. This is the one motion
    /// model the simulator, the verifier and every collision check share.
    pub fn lerp(&self, to: &Pose, t: f64) -> Pose {
        let dtheta = angle_diff_deg(to.theta, self.theta);
        Pose::new(
            self.x + (to.x - self.x) * t,
            self.y + (to.y - self.y) * t,
            self.theta + dtheta * t,
        )
    }
}

/// Normalises an angle in degrees to (-180, 180]. Non-finite input is returned unchanged.
pub fn normalize_deg(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    let mut r = a % 360.0;
    if r <= -180.0 {
        r += 360.0;
    } else if r > 180.0 {
        r -= 360.0;
    }
    r
}

/// The signed shortest turn from `from` to `to`, degrees in (-180, 180].
pub fn angle_diff_deg(to: f64, from: f64) -> f64 {
    normalize_deg(to - from)
}

/// The heading of travel from `a` to `b`, degrees; `None` when the two points coincide.
pub fn heading_deg(a: &Point, b: &Point) -> Option<f64> {
    let d = b - a;
    if d.norm() < 1e-9 {
        None
    } else {
        Some(normalize_deg(d.y.atan2(d.x).to_degrees()))
    }
}

/// The vehicle footprint: an oriented rectangle centred on the pose, `length` along the
/// heading and `width` across it, map units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "[f64; 2]", into = "[f64; 2]")]
pub struct Footprint {
    /// Extent along the heading, map units.
    pub length: f64,
    /// Extent across the heading, map units.
    pub width: f64,
}

impl From<[f64; 2]> for Footprint {
    fn from([length, width]: [f64; 2]) -> Self {
        Footprint { length, width }
    }
}

impl From<Footprint> for [f64; 2] {
    fn from(f: Footprint) -> Self {
        [f.length, f.width]
    }
}

impl Footprint {
    /// Distance from the centre to a corner: the radius of the smallest circle around the
    /// pose that contains the footprint at any heading.
    pub fn circumradius(&self) -> f64 {
        0.5 * self.length.hypot(self.width)
    }

    /// The four corners at `pose`, in order around the rectangle (front-left, front-right,
    /// rear-right, rear-left as seen with +y down).
    pub fn corners(&self, pose: &Pose) -> [Point; 4] {
        let (s, c) = pose.theta.to_radians().sin_cos();
        let along = Vector2::new(c, s) * (0.5 * self.length);
        let across = Vector2::new(-s, c) * (0.5 * self.width);
        let p = pose.point();
        [
            p + along - across,
            p + along + across,
            p - along + across,
            p - along - across,
        ]
    }
}

/// The physical parameters of a vehicle, map units (the fleet file's `[vehicle]` table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Footprint `[length, width]`.
    pub footprint: Footprint,
    /// Longest move of the footprint's centre in one step.
    pub max_step: f64,
    /// Smallest allowed gap between the footprint and any obstacle or the map boundary.
    pub safety_margin: f64,
    /// Smallest allowed gap between two vehicles' footprints.
    pub separation: f64,
}

impl Default for VehicleParams {
    /// The parking lot's car: 450 × 200, 150 per step, 30 margin, 60 separation.
    fn default() -> Self {
        VehicleParams {
            footprint: Footprint {
                length: 450.0,
                width: 200.0,
            },
            max_step: 150.0,
            safety_margin: 30.0,
            separation: 60.0,
        }
    }
}

/// A path: waypoint 0 is the current pose, waypoint k the pose after k steps.
pub type Path = Vec<Pose>;

/// Total length of the polyline through the path's positions, map units.
pub fn path_length(path: &[Pose]) -> f64 {
    path.windows(2).map(|w| w[0].distance(&w[1])).sum()
}

/// Splits every segment longer than `max_step` into the fewest equal steps no longer than
/// `max_step`, using the motion model for the intermediate headings. Waypoints already
/// within `max_step` of each other are kept as they are.
pub fn subdivide(path: &[Pose], max_step: f64) -> Path {
    let mut out = Vec::with_capacity(path.len());
    if let Some(first) = path.first() {
        out.push(*first);
    }
    for w in path.windows(2) {
        let n = steps_needed(w[0].distance(&w[1]), max_step);
        for i in 1..=n {
            out.push(w[0].lerp(&w[1], i as f64 / n as f64));
        }
        // Keep the exact end pose (no accumulated rounding in theta).
        if let Some(last) = out.last_mut() {
            *last = w[1];
        }
    }
    out
}

/// The fewest equal steps, each no longer than `max_step`, that cover `length` (at least 1).
pub fn steps_needed(length: f64, max_step: f64) -> usize {
    if max_step.is_nan() || max_step <= 0.0 || !length.is_finite() {
        return 1;
    }
    // A hair of slack so a segment of exactly max_step (up to rounding) is one step.
    ((length / max_step) - 1e-9).ceil().max(1.0) as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn normalize_range() {
        assert_eq!(normalize_deg(180.0), 180.0);
        assert_eq!(normalize_deg(-180.0), 180.0);
        assert_eq!(normalize_deg(540.0), 180.0);
        assert_eq!(normalize_deg(-90.0), -90.0);
        assert_eq!(normalize_deg(270.0), -90.0);
    }

    #[test]
    fn lerp_turns_the_short_way() {
        let a = Pose::new(0.0, 0.0, 170.0);
        let b = Pose::new(10.0, 0.0, -170.0);
        let m = a.lerp(&b, 0.5);
        assert!((m.theta - 180.0).abs() < 1e-9, "{m:?}");
        assert!((m.x - 5.0).abs() < 1e-12);
    }

    #[test]
    fn corners_follow_image_frame() {
        // Facing +y (down): the front is further down the screen.
        let fp = Footprint {
            length: 4.0,
            width: 2.0,
        };
        let c = fp.corners(&Pose::new(0.0, 0.0, 90.0));
        assert!((c[0].y - 2.0).abs() < 1e-9 && (c[1].y - 2.0).abs() < 1e-9);
        assert!((c[2].y + 2.0).abs() < 1e-9);
    }

    #[test]
    fn subdivide_respects_max_step() {
        let p = vec![Pose::new(0.0, 0.0, 0.0), Pose::new(310.0, 0.0, 0.0)];
        let s = subdivide(&p, 150.0);
        assert_eq!(s.len(), 4);
        for w in s.windows(2) {
            assert!(w[0].distance(&w[1]) <= 150.0 + 1e-9);
        }
        assert_eq!(*s.last().unwrap_or(&p[0]), p[1]);
    }

    proptest! {
        #[test]
        fn normalize_is_in_range(a in -1e6f64..1e6) {
            let n = normalize_deg(a);
            prop_assert!(n > -180.0 && n <= 180.0);
            prop_assert!(((n - a) / 360.0 - ((n - a) / 360.0).round()).abs() < 1e-6);
        }
    }
}
