//! Collision geometry: the vehicle footprint swept along a step against obstacles and the map
//! boundary, and the gap between two vehicles moving through the same step.
//!
//! All of it follows the one motion model of [`Pose::lerp`]: during a step the centre moves
//! linearly and the heading turns linearly, the shorter way. Distances are map units, in the
//! map frame.
//!
//! # How a swept step is bounded
//! A step is cut into sub-steps that turn by at most [`MAX_SUBSTEP_TURN_DEG`]. Over one
//! sub-step every point of the footprint stays inside the convex hull of the footprints at its
//! two ends, grown by `R (1 - cos h) + R h³ / 6` where `R` is the footprint's circumradius and
//! `h` half the turn in radians (the gap between an arc and its chord, plus the lag of a point
//! moving at constant angular speed behind one moving along the chord). The clearance
//! reported is the hull's distance minus that growth: never more than the true clearance, and
//! less by at most a few hundredths of a unit at the default sub-step turn. For a step that
//! does not turn the hull is exact.

use crate::geom::{Footprint, Point, Pose, VehicleParams};
use crate::map::Map;
use nalgebra::Vector2;

/// The largest turn, degrees, of one sub-step when bounding a swept footprint.
pub const MAX_SUBSTEP_TURN_DEG: f64 = 10.0;

/// [`step_separation`] is exact (to [`SEPARATION_TOLERANCE`]) for gaps below this; a larger
/// gap may be reported as any value at least this large, less [`SEPARATION_TOLERANCE`].
pub const FAR_GAP: f64 = 1000.0;

/// How far below the true smallest gap [`step_separation`] may report, map units.
pub const SEPARATION_TOLERANCE: f64 = 0.5;

/// What a clearance was measured to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Nearest {
    /// Nothing within range (a map with no obstacles, far from the boundary).
    Nothing,
    /// The map boundary.
    Boundary,
    /// The obstacle with this index in [`Map::obstacles`].
    Obstacle(usize),
}

/// The smallest gap between a (swept) footprint and the static world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    /// The gap, map units; 0 when the footprint touches, overlaps or leaves the map.
    pub distance: f64,
    /// What the gap was measured to.
    pub nearest: Nearest,
}

/// The first unsafe step of a path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepViolation {
    /// The step's end waypoint index: step `k` moves from waypoint `k - 1` to waypoint `k`.
    /// A path whose waypoint 0 alone is unsafe reports step 0.
    pub step: usize,
    /// The clearance that broke the safety margin.
    pub clearance: Clearance,
}

/// An obstacle prepared for queries: its polygon and its bounding box.
#[derive(Debug, Clone)]
struct Solid {
    polygon: Vec<Point>,
    aabb: Aabb,
    convex: bool,
}

/// An axis-aligned box `[min, max]` in the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Aabb {
    min: Point,
    max: Point,
}

impl Aabb {
    fn of(points: &[Point]) -> Aabb {
        let mut min = Point::new(f64::INFINITY, f64::INFINITY);
        let mut max = Point::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in points {
            min.x = min.x.min(p.x);
            min.y = min.y.min(p.y);
            max.x = max.x.max(p.x);
            max.y = max.y.max(p.y);
        }
        Aabb { min, max }
    }

    /// The gap between two boxes (0 when they overlap), a lower bound on the gap between
    /// anything inside them.
    fn gap(&self, other: &Aabb) -> f64 {
        let dx = (other.min.x - self.max.x)
            .max(self.min.x - other.max.x)
            .max(0.0);
        let dy = (other.min.y - self.max.y)
            .max(self.min.y - other.max.y)
            .max(0.0);
        dx.hypot(dy)
    }
}

/// The static world one kind of vehicle moves in: a map's obstacles and boundary, prepared
/// for fast clearance queries. Build it once per map and vehicle type; it is immutable and
/// cheap to share.
#[derive(Debug, Clone)]
pub struct World {
    map: Map,
    vehicle: VehicleParams,
    solids: Vec<Solid>,
}

impl World {
    /// Prepares `map` for a vehicle with `vehicle`'s footprint and safety margin.
    pub fn new(map: &Map, vehicle: VehicleParams) -> World {
        let solids = map
            .obstacles
            .iter()
            .map(|o| Solid {
                aabb: Aabb::of(&o.polygon),
                convex: is_convex(&o.polygon),
                polygon: o.polygon.clone(),
            })
            .collect();
        World {
            map: map.clone(),
            vehicle,
            solids,
        }
    }

    /// The map this world was built from.
    pub fn map(&self) -> &Map {
        &self.map
    }

    /// The vehicle this world checks.
    pub fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    /// A readable name for what a clearance was measured to: `obstacle fence_north`,
    /// `map boundary` or `nothing`.
    pub fn describe(&self, nearest: Nearest) -> String {
        match nearest {
            Nearest::Nothing => "nothing".to_string(),
            Nearest::Boundary => "map boundary".to_string(),
            Nearest::Obstacle(i) => match self.map.obstacles.get(i) {
                Some(o) => format!("obstacle {}", o.name),
                None => format!("obstacle #{i}"),
            },
        }
    }

    /// The clearance of the footprint standing still at `pose`.
    pub fn pose_clearance(&self, pose: &Pose) -> Clearance {
        self.step_clearance(pose, pose)
    }

    /// The clearance of the footprint swept along one step from `a` to `b` (the motion
    /// model of [`Pose::lerp`]) to every obstacle and the map boundary. Never more than the
    /// true clearance (see the module docs for by how much less).
    pub fn step_clearance(&self, a: &Pose, b: &Pose) -> Clearance {
        self.sweep(a, b, None)
    }

    /// True when the swept step keeps at least the safety margin from every obstacle and the
    /// boundary. Stops at the first violation, so it is the cheap form for planners.
    pub fn step_is_safe(&self, a: &Pose, b: &Pose) -> bool {
        self.sweep(a, b, Some(self.vehicle.safety_margin)).distance >= self.vehicle.safety_margin
    }

    /// The first step of `path` that comes closer than the safety margin to an obstacle or
    /// the boundary. A path of one waypoint is checked standing still.
    pub fn check_path(&self, path: &[Pose]) -> Result<(), StepViolation> {
        let margin = self.vehicle.safety_margin;
        if let [only] = path {
            let c = self.pose_clearance(only);
            if c.distance < margin {
                return Err(StepViolation {
                    step: 0,
                    clearance: c,
                });
            }
        }
        for (k, w) in path.windows(2).enumerate() {
            let c = self.sweep(&w[0], &w[1], Some(margin));
            if c.distance < margin {
                return Err(StepViolation {
                    step: k + 1,
                    clearance: self.step_clearance(&w[0], &w[1]),
                });
            }
        }
        Ok(())
    }

    /// The smallest clearance over every step of `path` (standing still for one waypoint).
    pub fn path_clearance(&self, path: &[Pose]) -> Clearance {
        if let [only] = path {
            return self.pose_clearance(only);
        }
        path.windows(2)
            .map(|w| self.step_clearance(&w[0], &w[1]))
            .fold(
                Clearance {
                    distance: f64::INFINITY,
                    nearest: Nearest::Nothing,
                },
                |acc, c| if c.distance < acc.distance { c } else { acc },
            )
    }

    /// The swept clearance; with `stop_below`, returns as soon as a gap below it is found.
    fn sweep(&self, a: &Pose, b: &Pose, stop_below: Option<f64>) -> Clearance {
        let fp = &self.vehicle.footprint;
        let radius = fp.circumradius();
        let turn = crate::geom::angle_diff_deg(b.theta, a.theta).abs();
        let pieces = (turn / MAX_SUBSTEP_TURN_DEG).ceil().max(1.0) as usize;
        let half_turn = (turn / pieces as f64).to_radians() * 0.5;
        let growth = radius * (1.0 - half_turn.cos()) + radius * half_turn.powi(3) / 6.0;
        let mut best = Clearance {
            distance: f64::INFINITY,
            nearest: Nearest::Nothing,
        };
        let mut prev = fp.corners(a);
        for i in 1..=pieces {
            let next_pose = if i == pieces {
                *b
            } else {
                a.lerp(b, i as f64 / pieces as f64)
            };
            let next = fp.corners(&next_pose);
            let mut pts = [Point::origin(); 8];
            pts[..4].copy_from_slice(&prev);
            pts[4..].copy_from_slice(&next);
            let hull = convex_hull(&pts);
            let c = self.hull_clearance(&hull, growth, best.distance);
            if c.distance < best.distance {
                best = c;
                if stop_below.is_some_and(|s| best.distance < s) {
                    return best;
                }
            }
            prev = next;
        }
        best
    }

    /// Clearance of a convex hull grown by `growth`; obstacles whose box is further than
    /// `best` are not measured.
    fn hull_clearance(&self, hull: &[Point], growth: f64, mut best: f64) -> Clearance {
        let mut nearest = Nearest::Nothing;
        let (w, h) = (self.map.width, self.map.height);
        let boundary = hull
            .iter()
            .map(|p| p.x.min(p.y).min(w - p.x).min(h - p.y))
            .fold(f64::INFINITY, f64::min);
        let boundary = (boundary - growth).max(0.0);
        if boundary < best {
            best = boundary;
            nearest = Nearest::Boundary;
        }
        let aabb = Aabb::of(hull);
        for (i, s) in self.solids.iter().enumerate() {
            if aabb.gap(&s.aabb) - growth >= best {
                continue;
            }
            let d = (polygon_distance(hull, &s.polygon, s.convex) - growth).max(0.0);
            if d < best {
                best = d;
                nearest = Nearest::Obstacle(i);
                if best == 0.0 {
                    break;
                }
            }
        }
        Clearance {
            distance: best,
            nearest,
        }
    }
}

/// The smallest gap between two vehicles' footprints while both move through one step at
/// the same time, `a0 → a1` and `b0 → b1`, each by the motion model. 0 when they touch or
/// overlap at any moment of the step.
///
/// At most [`SEPARATION_TOLERANCE`] below the true value for gaps under [`FAR_GAP`]; a larger gap may come back as any value of at least `FAR_GAP - SEPARATION_TOLERANCE`. It never
/// reports more than the true gap, so a check against it is safe.
pub fn step_separation(
    fa: &Footprint,
    a0: &Pose,
    a1: &Pose,
    fb: &Footprint,
    b0: &Pose,
    b1: &Pose,
) -> f64 {
    let (ra, rb) = (fa.circumradius(), fb.circumradius());
    // Centres move linearly: their smallest distance over the step is a closed form, and
    // the footprints' gap is at least that minus both circumradii.
    let centres = segment_pair_min_distance(a0, a1, b0, b1);
    let lower = centres - ra - rb;
    if lower >= FAR_GAP {
        return lower;
    }
    // How fast the gap can change, per unit of step fraction: each footprint point moves at
    // most its centre's speed plus radius × turn rate.
    let speed = a0.distance(a1)
        + ra * crate::geom::angle_diff_deg(a1.theta, a0.theta)
            .abs()
            .to_radians()
        + b0.distance(b1)
        + rb * crate::geom::angle_diff_deg(b1.theta, b0.theta)
            .abs()
            .to_radians();
    let gap_at = |t: f64| {
        let pa = fa.corners(&a0.lerp(a1, t));
        let pb = fb.corners(&b0.lerp(b1, t));
        polygon_distance(&pa, &pb, true)
    };
    if speed < 1e-12 {
        return gap_at(0.0);
    }
    // Branch and bound on a Lipschitz function: on [t0, t1] with end values g0, g1 the
    // minimum is at least (g0 + g1 - speed (t1 - t0)) / 2.
    let (g0, g1) = (gap_at(0.0), gap_at(1.0));
    let mut best = g0.min(g1);
    let mut stack = vec![(0.0_f64, 1.0_f64, g0, g1)];
    let mut evaluations = 2usize;
    while let Some((t0, t1, g0, g1)) = stack.pop() {
        let bound = 0.5 * (g0 + g1 - speed * (t1 - t0));
        if bound >= best - SEPARATION_TOLERANCE {
            continue;
        }
        if bound >= FAR_GAP {
            // Far enough not to matter: report the bound, which the true gap is above.
            best = best.min(bound);
            continue;
        }
        if evaluations >= 512 {
            // Unreachable in practice; keep the guarantee of never over-reporting.
            best = best.min(bound.max(0.0));
            continue;
        }
        let tm = 0.5 * (t0 + t1);
        let gm = gap_at(tm);
        evaluations += 1;
        best = best.min(gm);
        if best == 0.0 {
            return 0.0;
        }
        stack.push((t0, tm, g0, gm));
        stack.push((tm, t1, gm, g1));
    }
    // Pruning left the true minimum anywhere in [best - tolerance, best].
    (best - SEPARATION_TOLERANCE).max(0.0)
}

/// The gap between two footprints standing still, 0 when they touch or overlap.
pub fn footprint_gap(fa: &Footprint, a: &Pose, fb: &Footprint, b: &Pose) -> f64 {
    polygon_distance(&fa.corners(a), &fb.corners(b), true)
}

/// Smallest distance between two points moving linearly over the same unit of time, from
/// `a0` to `a1` and from `b0` to `b1`.
fn segment_pair_min_distance(a0: &Pose, a1: &Pose, b0: &Pose, b1: &Pose) -> f64 {
    let p = b0.point() - a0.point();
    let v = (b1.point() - b0.point()) - (a1.point() - a0.point());
    let vv = v.norm_squared();
    let t = if vv < 1e-12 {
        0.0
    } else {
        (-p.dot(&v) / vv).clamp(0.0, 1.0)
    };
    (p + v * t).norm()
}

/// The convex hull of `points`, counter-clockwise in the usual maths sense (Andrew's
/// monotone chain). Collinear points are dropped.
pub fn convex_hull(points: &[Point]) -> Vec<Point> {
    let mut pts: Vec<Point> = points.to_vec();
    pts.sort_by(|p, q| p.x.total_cmp(&q.x).then(p.y.total_cmp(&q.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut hull: Vec<Point> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Point>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for p in iter {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop();
    }
    hull
}

/// `(b - a) × (c - a)`: positive when `a, b, c` turn counter-clockwise in maths axes.
fn cross(a: &Point, b: &Point, c: &Point) -> f64 {
    (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
}

/// True when the polygon is convex (either winding).
pub fn is_convex(poly: &[Point]) -> bool {
    let n = poly.len();
    if n < 4 {
        return true;
    }
    let mut sign = 0.0_f64;
    for i in 0..n {
        let c = cross(&poly[i], &poly[(i + 1) % n], &poly[(i + 2) % n]);
        if c.abs() < 1e-12 {
            continue;
        }
        if sign == 0.0 {
            sign = c.signum();
        } else if c.signum() != sign {
            return false;
        }
    }
    true
}

/// The gap between a convex polygon `a` and a simple polygon `b` (convex or not, as
/// `b_convex` says), 0 when they touch or overlap.
pub fn polygon_distance(a: &[Point], b: &[Point], b_convex: bool) -> f64 {
    if a.is_empty() || b.is_empty() {
        return f64::INFINITY;
    }
    if b_convex && a.len() >= 3 && b.len() >= 3 && separating_axis(a, b).is_none() {
        return 0.0;
    }
    if !b_convex || a.len() < 3 || b.len() < 3 {
        // Overlap without a crossing edge means one contains the other.
        if contains(b, &a[0]) || contains(a, &b[0]) {
            return 0.0;
        }
    }
    let mut best = f64::INFINITY;
    for i in 0..a.len() {
        let (p0, p1) = (a[i], a[(i + 1) % a.len()]);
        for j in 0..b.len() {
            let (q0, q1) = (b[j], b[(j + 1) % b.len()]);
            if !b_convex && segments_intersect(&p0, &p1, &q0, &q1) {
                return 0.0;
            }
            best = best
                .min(point_segment_distance(&p0, &q0, &q1))
                .min(point_segment_distance(&q0, &p0, &p1));
        }
    }
    best
}

/// An axis on which two convex polygons' projections do not overlap, if there is one.
fn separating_axis(a: &[Point], b: &[Point]) -> Option<Vector2<f64>> {
    for poly in [a, b] {
        for i in 0..poly.len() {
            let e = poly[(i + 1) % poly.len()] - poly[i];
            let axis = Vector2::new(-e.y, e.x);
            let (amin, amax) = project(a, &axis);
            let (bmin, bmax) = project(b, &axis);
            if amax < bmin || bmax < amin {
                return Some(axis);
            }
        }
    }
    None
}

fn project(poly: &[Point], axis: &Vector2<f64>) -> (f64, f64) {
    poly.iter()
        .map(|p| p.coords.dot(axis))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
}

/// Distance from `p` to the segment `a`–`b`.
pub fn point_segment_distance(p: &Point, a: &Point, b: &Point) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 < 1e-18 {
        0.0
    } else {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    };
    (p - (a + ab * t)).norm()
}

/// True when the closed segments `p0`–`p1` and `q0`–`q1` share a point.
pub fn segments_intersect(p0: &Point, p1: &Point, q0: &Point, q1: &Point) -> bool {
    let d1 = cross(q0, q1, p0);
    let d2 = cross(q0, q1, p1);
    let d3 = cross(p0, p1, q0);
    let d4 = cross(p0, p1, q1);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |a: &Point, b: &Point, p: &Point, d: f64| {
        d == 0.0
            && p.x >= a.x.min(b.x)
            && p.x <= a.x.max(b.x)
            && p.y >= a.y.min(b.y)
            && p.y <= a.y.max(b.y)
    };
    on(q0, q1, p0, d1) || on(q0, q1, p1, d2) || on(p0, p1, q0, d3) || on(p0, p1, q1, d4)
}

/// True when `p` is inside the simple polygon `poly` (even-odd rule; boundary counts as
/// inside up to rounding).
pub fn contains(poly: &[Point], p: &Point) -> bool {
    let mut inside = false;
    let n = poly.len();
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
            if p.x < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::{Obstacle, ObstacleKind};
    use proptest::prelude::*;

    fn rect(x: f64, y: f64, w: f64, h: f64) -> Vec<Point> {
        vec![
            Point::new(x, y),
            Point::new(x + w, y),
            Point::new(x + w, y + h),
            Point::new(x, y + h),
        ]
    }

    fn world(obstacles: Vec<(&str, Vec<Point>)>) -> World {
        let map = Map {
            name: "test".into(),
            width: 2000.0,
            height: 1000.0,
            units_per_meter: 100.0,
            obstacles: obstacles
                .into_iter()
                .map(|(n, p)| Obstacle {
                    name: n.into(),
                    kind: ObstacleKind::Curb,
                    polygon: p,
                })
                .collect(),
            places: vec![],
        };
        World::new(&map, VehicleParams::default())
    }

    #[test]
    fn clearance_to_a_box_ahead() {
        let w = world(vec![("block", rect(1000.0, 400.0, 100.0, 200.0))]);
        // Car facing +x, centre at 600: its front is at 825, 175 from the block.
        let c = w.pose_clearance(&Pose::new(600.0, 500.0, 0.0));
        assert!((c.distance - 175.0).abs() < 1e-9, "{c:?}");
        assert_eq!(c.nearest, Nearest::Obstacle(0));
        assert_eq!(w.describe(c.nearest), "obstacle block");
        // Driving 100 towards it leaves 75.
        let c = w.step_clearance(&Pose::new(600.0, 500.0, 0.0), &Pose::new(700.0, 500.0, 0.0));
        assert!((c.distance - 75.0).abs() < 1e-9, "{c:?}");
    }

    #[test]
    fn sweep_catches_what_waypoints_miss() {
        // A thin pole between two waypoints: both ends are clear, the step is not.
        let w = world(vec![("pole", rect(995.0, 495.0, 10.0, 10.0))]);
        let a = Pose::new(600.0, 500.0, 0.0);
        let b = Pose::new(1400.0, 500.0, 0.0);
        assert!(w.pose_clearance(&a).distance > 100.0);
        assert!(w.pose_clearance(&b).distance > 100.0);
        assert_eq!(w.step_clearance(&a, &b).distance, 0.0);
        assert!(!w.step_is_safe(&a, &b));
        assert_eq!(w.check_path(&[a, b]).unwrap_err().step, 1);
    }

    #[test]
    fn turning_in_place_sweeps_the_corners() {
        // A pole that a car facing +x clears but a car turning through 45° hits.
        let w = world(vec![("pole", rect(650.0, 640.0, 10.0, 10.0))]);
        let a = Pose::new(500.0, 500.0, 0.0);
        let b = Pose::new(500.0, 500.0, 90.0);
        assert!(w.pose_clearance(&a).distance > 30.0);
        assert!(w.pose_clearance(&b).distance > 30.0);
        assert_eq!(w.step_clearance(&a, &b).distance, 0.0);
    }

    #[test]
    fn boundary_counts() {
        let w = world(vec![]);
        let c = w.pose_clearance(&Pose::new(250.0, 500.0, 0.0));
        assert!((c.distance - 25.0).abs() < 1e-9);
        assert_eq!(c.nearest, Nearest::Boundary);
        assert!(!w.step_is_safe(&Pose::new(250.0, 500.0, 0.0), &Pose::new(250.0, 500.0, 0.0)));
        assert_eq!(
            w.pose_clearance(&Pose::new(-10.0, 500.0, 0.0)).distance,
            0.0
        );
    }

    #[test]
    fn non_convex_obstacle() {
        // A U shape opening upwards; a car parked inside the U does not touch it.
        let u = vec![
            Point::new(800.0, 300.0),
            Point::new(850.0, 300.0),
            Point::new(850.0, 650.0),
            Point::new(1150.0, 650.0),
            Point::new(1150.0, 300.0),
            Point::new(1200.0, 300.0),
            Point::new(1200.0, 700.0),
            Point::new(800.0, 700.0),
        ];
        assert!(!is_convex(&u));
        let w = world(vec![("u", u)]);
        let inside = Pose::new(1000.0, 400.0, 90.0);
        let c = w.pose_clearance(&inside);
        assert!((c.distance - 25.0).abs() < 1e-9, "{c:?}");
        // Its bounding box would say 0: the concave check must not.
        assert!(c.distance > 0.0);
    }

    #[test]
    fn separation_head_on() {
        let fp = VehicleParams::default().footprint;
        // Two cars driving at each other along x, fronts 400 apart, 150 each: gap 100.
        let a0 = Pose::new(0.0, 0.0, 0.0);
        let a1 = Pose::new(150.0, 0.0, 0.0);
        let b0 = Pose::new(850.0, 0.0, 180.0);
        let b1 = Pose::new(700.0, 0.0, 180.0);
        let g = step_separation(&fp, &a0, &a1, &fp, &b0, &b1);
        assert!((g - 100.0).abs() <= SEPARATION_TOLERANCE, "{g}");
        // Crossing paths that meet mid-step: 0 even though both ends are apart.
        let c0 = Pose::new(75.0, -400.0, 90.0);
        let c1 = Pose::new(75.0, 400.0, 90.0);
        let d0 = Pose::new(-400.0, 0.0, 0.0);
        let d1 = Pose::new(550.0, 0.0, 0.0);
        assert!(footprint_gap(&fp, &c0, &fp, &d0) > 0.0);
        assert!(footprint_gap(&fp, &c1, &fp, &d1) > 0.0);
        assert_eq!(step_separation(&fp, &c0, &c1, &fp, &d0, &d1), 0.0);
    }

    #[test]
    fn hull_is_ccw_and_minimal() {
        let pts = [
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(1.0, 1.0),
            Point::new(0.0, 1.0),
            Point::new(0.5, 0.5),
        ];
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4);
        assert!(is_convex(&h));
    }

    fn pose_strategy() -> impl Strategy<Value = Pose> {
        (0.0..2000.0f64, 0.0..1000.0f64, -180.0..180.0f64).prop_map(|(x, y, t)| Pose::new(x, y, t))
    }

    proptest! {
        /// The swept clearance never exceeds the clearance at any sampled moment of the step.
        #[test]
        fn sweep_is_conservative(a in pose_strategy(), dx in -150.0..150.0f64, dy in -150.0..150.0f64, dt in -180.0..180.0f64) {
            let w = world(vec![("block", rect(900.0, 300.0, 300.0, 200.0)), ("pole", rect(400.0, 700.0, 20.0, 20.0))]);
            let b = Pose::new(a.x + dx, a.y + dy, a.theta + dt);
            let swept = w.step_clearance(&a, &b).distance;
            for i in 0..=40 {
                let p = a.lerp(&b, i as f64 / 40.0);
                let c = w.pose_clearance(&p).distance;
                prop_assert!(swept <= c + 1e-6, "swept {} > sampled {} at {}", swept, c, i);
            }
        }

        /// step_separation never reports more than the gap at any sampled moment.
        #[test]
        fn separation_is_conservative(a in pose_strategy(), b in pose_strategy(),
                                      d in (-150.0..150.0f64, -150.0..150.0f64, -90.0..90.0f64),
                                      e in (-150.0..150.0f64, -150.0..150.0f64, -90.0..90.0f64)) {
            let fp = VehicleParams::default().footprint;
            let a1 = Pose::new(a.x + d.0, a.y + d.1, a.theta + d.2);
            let b1 = Pose::new(b.x + e.0, b.y + e.1, b.theta + e.2);
            let g = step_separation(&fp, &a, &a1, &fp, &b, &b1);
            let mut sampled = f64::INFINITY;
            for i in 0..=100 {
                let t = i as f64 / 100.0;
                sampled = sampled.min(footprint_gap(&fp, &a.lerp(&a1, t), &fp, &b.lerp(&b1, t)));
            }
            prop_assert!(g <= sampled + 1e-6, "reported {} > sampled {}", g, sampled);
            if sampled < FAR_GAP {
                prop_assert!(g >= sampled - SEPARATION_TOLERANCE - 8.0, "reported {} far below {}", g, sampled);
            }
        }

        /// Distance between convex polygons agrees whether or not the convex shortcut is used.
        #[test]
        fn convex_and_general_paths_agree(a in pose_strategy(), b in pose_strategy()) {
            let fp = VehicleParams::default().footprint;
            let pa = fp.corners(&a);
            let pb = fp.corners(&b);
            let d1 = polygon_distance(&pa, &pb, true);
            let d2 = polygon_distance(&pa, &pb, false);
            prop_assert!((d1 - d2).abs() < 1e-6, "{} vs {}", d1, d2);
        }
    }
}
