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
//!
//! # Fast accepts
//! [`World::step_is_safe`] and [`World::check_path`] first ask a coarse clearance grid (built
//! once per world, on first use, and shared by clones): a lower bound on the distance from
//! every cell to the nearest map obstacle or the boundary. When the footprint swept along the
//! step stays well inside cells that are far from everything, the exact hull test is
//! skipped. The answer is the same as the exact test's; only the time differs.
//!
//! # Other vehicles
//! [`World::with_vehicles`] adds vehicles standing still as obstacles that the footprint must
//! keep `separation` from (instead of the safety margin), for planners that treat peers as
//! obstacles.

use crate::geom::{Footprint, Point, Pose, VehicleParams};
use crate::map::Map;
use nalgebra::Vector2;
use std::sync::{Arc, OnceLock};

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
    /// The obstacle with this index in [`Map::obstacles`]; an index past the map's obstacles
    /// is the other vehicle with index `i - map.obstacles.len()` in the list given to
    /// [`World::with_vehicles`] (or the extra obstacle given to
    /// [`World::with_extra_obstacles`]).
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
    /// Subtracted from the measured gap: the gap this solid requires minus the safety
    /// margin (0 for map obstacles, `separation - safety_margin` for other vehicles), so one
    /// comparison against the margin checks both.
    offset: f64,
}

impl Solid {
    fn new(polygon: Vec<Point>, offset: f64) -> Solid {
        Solid {
            aabb: Aabb::of(&polygon),
            convex: is_convex(&polygon),
            polygon,
            offset,
        }
    }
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

    /// True when the gap between the boxes is at least `d` (so is the gap between anything
    /// inside them).
    fn gap_at_least(&self, other: &Aabb, d: f64) -> bool {
        let dx = (other.min.x - self.max.x)
            .max(self.min.x - other.max.x)
            .max(0.0);
        let dy = (other.min.y - self.max.y)
            .max(self.min.y - other.max.y)
            .max(0.0);
        d <= 0.0 || dx * dx + dy * dy >= d * d
    }
}

/// The static world one kind of vehicle moves in: a map's obstacles and boundary, prepared
/// for fast clearance queries. Build it once per map and vehicle type; it is immutable and
/// cheap to share.
#[derive(Debug, Clone)]
pub struct World {
    map: Map,
    vehicle: VehicleParams,
    /// The map's obstacles, in map order.
    solids: Vec<Solid>,
    /// Obstacles added after the map (other vehicles), after the map's in index order.
    extra: Vec<Solid>,
    /// The coarse clearance grid of the map's obstacles and boundary, built on first use
    /// and shared by every clone and every [`World::with_vehicles`] of this world.
    grid: Arc<OnceLock<Option<ClearanceGrid>>>,
}

impl World {
    /// Prepares `map` for a vehicle with `vehicle`'s footprint and safety margin.
    pub fn new(map: &Map, vehicle: VehicleParams) -> World {
        let solids = map
            .obstacles
            .iter()
            .map(|o| Solid::new(o.polygon.clone(), 0.0))
            .collect();
        World {
            map: map.clone(),
            vehicle,
            solids,
            extra: Vec::new(),
            grid: Arc::new(OnceLock::new()),
        }
    }

    /// This world plus other vehicles (this world's footprint) standing still at `poses`:
    /// every check then also keeps the footprint at least `separation` away from theirs, plus
    /// [`SEPARATION_TOLERANCE`], so that a path planned around them also passes the runtime
    /// guard, whose swept bound ([`step_separation`]) may read that much low: a path hugging
    /// exactly `separation` would be held there for good.
    /// In a [`Nearest::Obstacle`] the vehicle `j` of `poses` has index
    /// `map.obstacles.len() + j` (after any extra obstacles this world already had).
    /// Non-finite poses are skipped.
    pub fn with_vehicles(&self, poses: &[Pose]) -> World {
        let fp = self.vehicle.footprint;
        let polygons: Vec<Vec<Point>> = poses
            .iter()
            .filter(|p| p.is_finite())
            .map(|p| fp.corners(p).to_vec())
            .collect();
        self.with_extra_obstacles(&polygons, self.vehicle.separation + SEPARATION_TOLERANCE)
    }

    /// This world plus extra obstacles (simple polygons, map frame) that the footprint must
    /// keep at least `gap` map units from. The map's own obstacles keep the safety margin.
    /// Polygons with fewer than one vertex or non-finite coordinates are skipped.
    pub fn with_extra_obstacles(&self, polygons: &[Vec<Point>], gap: f64) -> World {
        let offset = if gap.is_finite() {
            gap - self.vehicle.safety_margin
        } else {
            0.0
        };
        let mut w = self.clone();
        w.extra.extend(
            polygons
                .iter()
                .filter(|p| !p.is_empty() && p.iter().all(|q| q.x.is_finite() && q.y.is_finite()))
                .map(|p| Solid::new(p.clone(), offset)),
        );
        w
    }

    /// Every obstacle this world checks, in [`Nearest::Obstacle`] index order: the map's
    /// obstacles, then the extra ones; each with the smallest gap the footprint must keep
    /// from it (the safety margin, or `separation` for other vehicles).
    pub fn obstacle_shapes(&self) -> impl Iterator<Item = (&[Point], f64)> + '_ {
        let margin = self.vehicle.safety_margin;
        self.solids
            .iter()
            .chain(self.extra.iter())
            .map(move |s| (s.polygon.as_slice(), margin + s.offset))
    }

    /// How many extra obstacles (other vehicles) were added to the map's.
    pub fn extra_obstacle_count(&self) -> usize {
        self.extra.len()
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
                None => match i.checked_sub(self.map.obstacles.len()) {
                    Some(j) if j < self.extra.len() => format!("other vehicle #{j}"),
                    _ => format!("obstacle #{i}"),
                },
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

    /// The swept clearance; with `stop_below`, returns as soon as a gap below it is found,
    /// and may report any value of at least `stop_below` when the gap is at least that.
    fn sweep(&self, a: &Pose, b: &Pose, stop_below: Option<f64>) -> Clearance {
        let stop = stop_below.filter(|s| s.is_finite());
        // Fast answers from the grid about the map's obstacles and boundary.
        let accel = match stop {
            Some(_) if a.is_finite() && b.is_finite() => self.grid(),
            _ => None,
        };
        let mut straight_ok = false;
        let mut by_pieces = accel.is_some();
        if let (Some(g), Some(s)) = (accel, stop) {
            let verdict = match self.straight_verdict(g, a, b, s) {
                Some(v) => {
                    by_pieces = false;
                    v
                }
                None => {
                    if self.grid_rejects(g, a, b, s) {
                        Verdict::Unsafe
                    } else {
                        Verdict::Unknown
                    }
                }
            };
            match verdict {
                // Proven unsafe; the caller only compares with `stop`.
                Verdict::Unsafe => {
                    return Clearance {
                        distance: 0.0,
                        nearest: Nearest::Nothing,
                    }
                }
                Verdict::Safe if self.extra.is_empty() => {
                    return Clearance {
                        distance: s,
                        nearest: Nearest::Nothing,
                    }
                }
                Verdict::Safe => straight_ok = true,
                Verdict::Unknown => {}
            }
        }
        let fp = &self.vehicle.footprint;
        let radius = fp.circumradius();
        let turn = crate::geom::angle_diff_deg(b.theta, a.theta).abs();
        let pieces = (turn / MAX_SUBSTEP_TURN_DEG).ceil().max(1.0) as usize;
        let growth = radius_growth(radius, turn / pieces as f64);
        let mut best = Clearance {
            distance: f64::INFINITY,
            nearest: Nearest::Nothing,
        };
        let mut prev_pose = *a;
        for i in 1..=pieces {
            let next_pose = if i == pieces {
                *b
            } else {
                a.lerp(b, i as f64 / pieces as f64)
            };
            let static_ok = straight_ok
                || match (accel, stop) {
                    (Some(g), Some(s)) if by_pieces => {
                        self.grid_accepts_piece(g, &prev_pose, &next_pose, s, growth)
                    }
                    _ => false,
                };
            if static_ok && self.extra.is_empty() {
                prev_pose = next_pose;
                continue;
            }
            let mut buf = [Point::origin(); 16];
            let hull = swept_hull(fp, &prev_pose, &next_pose, &mut buf);
            let c = if static_ok {
                let q = HullQuery::new(hull, growth, stop);
                let mut c =
                    self.solids_clearance(&q, best.distance, &self.extra, self.solids.len(), false);
                if c.distance > stop.unwrap_or(f64::INFINITY) {
                    // The static part is only known to be at least `stop`.
                    c.distance = stop.unwrap_or(f64::INFINITY);
                }
                c
            } else {
                self.hull_clearance(hull, growth, best.distance, stop)
            };
            if c.distance < best.distance {
                best = c;
                if stop.is_some_and(|s| best.distance < s) {
                    return best;
                }
            }
            prev_pose = next_pose;
        }
        if best.distance == f64::INFINITY {
            if let Some(s) = stop {
                best.distance = s;
            }
        }
        best
    }

    /// Clearance of a convex hull grown by `growth`; obstacles whose box is further than
    /// `best` are not measured. With `stop`, obstacles proven at least `stop` away are not
    /// measured either (the result is then only exact below `stop`).
    fn hull_clearance(
        &self,
        hull: &[Point],
        growth: f64,
        mut best: f64,
        stop: Option<f64>,
    ) -> Clearance {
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
        if stop.is_some_and(|s| best < s) {
            return Clearance {
                distance: best,
                nearest,
            };
        }
        let q = HullQuery::new(hull, growth, stop);
        let c = self.solids_clearance(&q, best, &self.solids, 0, true);
        if c.distance < best {
            best = c.distance;
            nearest = c.nearest;
        }
        if best > 0.0 && !self.extra.is_empty() && !stop.is_some_and(|s| best < s) {
            let c = self.solids_clearance(&q, best, &self.extra, self.solids.len(), false);
            if c.distance < best {
                best = c.distance;
                nearest = c.nearest;
            }
        }
        Clearance {
            distance: best,
            nearest,
        }
    }

    /// Clearance of a grown convex hull to `solids` (whose first has obstacle index `base`);
    /// solids whose box is further than `best` are not measured, nor (with a stop
    /// distance) convex solids a separating axis proves at least that far. `binned` says
    /// `solids` are the map's (so the grid's bins index them). Reports `best` and
    /// [`Nearest::Nothing`] when none is closer.
    fn solids_clearance(
        &self,
        q: &HullQuery<'_>,
        best: f64,
        solids: &[Solid],
        base: usize,
        binned: bool,
    ) -> Clearance {
        let mut acc = Clearance {
            distance: best,
            nearest: Nearest::Nothing,
        };
        // The map's obstacles near the hull, through the bins, when the question is local.
        if binned {
            if let (Some(st), Some(g)) = (q.stop, self.grid.get().and_then(|g| g.as_ref())) {
                let used = g.bins.for_each_near(&q.aabb, st + q.growth, |i| {
                    !one_solid(q, &solids[i], base + i, &mut acc)
                });
                if used.is_some() {
                    return acc;
                }
            }
        }
        for (i, s) in solids.iter().enumerate() {
            if one_solid(q, s, base + i, &mut acc) {
                break;
            }
        }
        acc
    }

    /// Builds the coarse clearance grid now rather than on the first check (about a
    /// millisecond for the parking lot, in release); every clone shares it. Optional: a process that
    /// wants its first plan to be as fast as the rest calls it at start.
    pub fn prepare(&self) {
        let _ = self.grid();
    }

    /// A cheap lower bound on the distance from the point `p` to the nearest map obstacle
    /// or the boundary (from the coarse grid; other vehicles are not counted). `None` when
    /// the grid has nothing to say (outside the map, or no grid).
    pub(crate) fn static_distance_hint(&self, p: &Point) -> Option<f64> {
        let g = self.grid()?;
        g.at(p).map(|d| d - g.half_diag)
    }

    /// The clearance grid of the map's obstacles, built on first use.
    fn grid(&self) -> Option<&ClearanceGrid> {
        self.grid
            .get_or_init(|| ClearanceGrid::build(&self.map, &self.vehicle, &self.solids))
            .as_ref()
    }

    /// What the grid proves about the footprint swept from `a` to `b` keeping at least
    /// `needed` from the map's obstacles and the boundary: `Some(true)` it does, `Some(false)`
    /// it does not (so the step is unsafe whatever else is in the world), `None` unknown.
    #[cfg(test)]
    fn grid_verdict(&self, a: &Pose, b: &Pose, needed: f64) -> Option<bool> {
        let g = self.grid()?;
        if self.grid_rejects(g, a, b, needed) {
            return Some(false);
        }
        let radius = self.vehicle.footprint.circumradius();
        let turn = crate::geom::angle_diff_deg(b.theta, a.theta).abs();
        let pieces = (turn / MAX_SUBSTEP_TURN_DEG).ceil().max(1.0) as usize;
        let growth = radius_growth(radius, turn / pieces as f64);
        let mut prev = *a;
        for i in 1..=pieces {
            let next = if i == pieces {
                *b
            } else {
                a.lerp(b, i as f64 / pieces as f64)
            };
            if !self.grid_accepts_piece(g, &prev, &next, needed, growth) {
                return None;
            }
            prev = next;
        }
        Some(true)
    }

    /// For a step that does not turn and moves along its heading (or not at all), the grid's
    /// verdict from one walk along the centre line (see `grid_rejects` and
    /// `grid_accepts_piece` for why each answer holds); `None` for any other step.
    fn straight_verdict(
        &self,
        grid: &ClearanceGrid,
        a: &Pose,
        b: &Pose,
        needed: f64,
    ) -> Option<Verdict> {
        if crate::geom::angle_diff_deg(b.theta, a.theta) != 0.0 {
            return None;
        }
        let fp = &self.vehicle.footprint;
        let (half_l, half_w) = (0.5 * fp.length, 0.5 * fp.width);
        let (s, c) = a.theta.to_radians().sin_cos();
        let u = Vector2::new(c, s);
        let motion = b.point() - a.point();
        let along = motion.dot(&u);
        let across = motion.x * u.y - motion.y * u.x;
        if across.abs() > 1e-9 * (1.0 + along.abs()) {
            return None;
        }
        // Walk from the back of the first footprint to the front of the last, along u
        // (or -u when driving backwards).
        let dir = if along < 0.0 { -u } else { u };
        let len = along.abs();
        let start = a.point() - dir * half_l;
        let total = len + 2.0 * half_l;
        let spine = (half_l - half_w).max(0.0);
        let (spine_lo, spine_hi) = (half_l - spine, half_l + len + spine);
        let reject = half_w + needed;
        let accept = half_w + needed + 1.0;
        Some(grid.walk(&start, &dir, total, (spine_lo, spine_hi), reject, accept))
    }

    /// True when the grid proves the step from `a` to `b` comes nearer than `needed` to a
    /// map obstacle or the boundary. The footprint always covers the disk of radius w/2
    /// around every point of its spine (the centre line, shortened by w/2 at each end), so a
    /// spine point nearer than w/2 + needed at either end, or a centre on the way that near,
    /// proves it.
    fn grid_rejects(&self, grid: &ClearanceGrid, a: &Pose, b: &Pose, needed: f64) -> bool {
        let fp = &self.vehicle.footprint;
        let (half_l, half_w) = (0.5 * fp.length, 0.5 * fp.width);
        let spine = (half_l - half_w).max(0.0);
        let reject = half_w + needed;
        let motion = b.point() - a.point();
        let len = motion.norm();
        let spine_below = |p: &Pose| {
            let (s, c) = p.theta.to_radians().sin_cos();
            let u = Vector2::new(c, s);
            grid.segment_below(&(p.point() - u * spine), &u, 2.0 * spine, reject)
        };
        spine_below(b)
            || (len > 1e-9 && grid.segment_below(&a.point(), &(motion / len), len, reject))
            || spine_below(a)
    }

    /// True when the grid proves one piece of a step (turning at most
    /// [`MAX_SUBSTEP_TURN_DEG`]) keeps at least `needed` (plus the exact test's `growth`
    /// and a hair) from the map's obstacles and the boundary. Over the piece the footprint
    /// stays within `w/2 + (l/2)|sin ψ| + l sin(δ/4)` of the piece's centre segment
    /// extended by `(l/2)|cos ψ|` (ψ the angle between the motion and the piece's middle
    /// heading, δ the piece's turn); see `ClearanceGrid`.
    fn grid_accepts_piece(
        &self,
        grid: &ClearanceGrid,
        p0: &Pose,
        p1: &Pose,
        needed: f64,
        growth: f64,
    ) -> bool {
        let fp = &self.vehicle.footprint;
        let (half_l, half_w) = (0.5 * fp.length, 0.5 * fp.width);
        let turn = crate::geom::angle_diff_deg(p1.theta, p0.theta);
        let wobble = fp.length * (0.25 * turn.abs().to_radians()).sin();
        let mid = (p0.theta + 0.5 * turn).to_radians();
        let u = Vector2::new(mid.cos(), mid.sin());
        let seg = p1.point() - p0.point();
        let seg_len = seg.norm();
        let (dir, radius, extend) = if seg_len <= 1e-9 {
            (u, half_w + wobble, half_l)
        } else {
            let m = seg / seg_len;
            let cos = m.dot(&u).abs().min(1.0);
            let sin = (m.x * u.y - m.y * u.x).abs().min(1.0);
            (m, half_w + half_l * sin + wobble, half_l * cos)
        };
        // A hair more than needed, so the grid never accepts what the exact (slightly
        // conservative) hull test would reject.
        let accept = needed + 1.0 + growth;
        let start = p0.point() - dir * extend;
        grid.segment_at_least(&start, &dir, seg_len + 2.0 * extend, radius + accept)
    }
}

/// What the grid proves about a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    /// Keeps the distance from the map's obstacles and the boundary.
    Safe,
    /// Comes nearer than the distance.
    Unsafe,
    /// Not proven either way.
    Unknown,
}

/// A swept hull being measured: the hull, its box, the growth the exact test subtracts,
/// and the distance below which the caller stops caring (when it does).
struct HullQuery<'a> {
    hull: &'a [Point],
    aabb: Aabb,
    growth: f64,
    stop: Option<f64>,
}

impl<'a> HullQuery<'a> {
    fn new(hull: &'a [Point], growth: f64, stop: Option<f64>) -> HullQuery<'a> {
        HullQuery {
            hull,
            aabb: Aabb::of(hull),
            growth,
            stop,
        }
    }
}

/// Measures one solid into `acc`; true when the search can stop (touching, or below the
/// stop distance).
fn one_solid(q: &HullQuery<'_>, s: &Solid, index: usize, acc: &mut Clearance) -> bool {
    let best = acc.distance;
    if q.aabb.gap_at_least(&s.aabb, best + q.growth + s.offset) {
        return false;
    }
    if let Some(st) = q.stop {
        let need = st.min(best) + q.growth + s.offset;
        if s.convex && need > 0.0 && separated_by_at_least(q.hull, &s.polygon, need) {
            return false;
        }
    }
    let d = (polygon_distance(q.hull, &s.polygon, s.convex) - q.growth - s.offset).max(0.0);
    if d < best {
        acc.distance = d;
        acc.nearest = Nearest::Obstacle(index);
        return d == 0.0 || q.stop.is_some_and(|st| d < st);
    }
    false
}

/// The convex hull of the footprints at `p0` and `p1`, written to `buf`. A step that does
/// not turn and moves along (or not at all) its heading gives the one long rectangle
/// directly; anything else goes through the general hull.
fn swept_hull<'b>(fp: &Footprint, p0: &Pose, p1: &Pose, buf: &'b mut [Point; 16]) -> &'b [Point] {
    let motion = p1.point() - p0.point();
    let len = motion.norm();
    if crate::geom::angle_diff_deg(p1.theta, p0.theta) == 0.0 {
        let (s, c) = p0.theta.to_radians().sin_cos();
        let u = Vector2::new(c, s);
        let across = (motion.x * u.y - motion.y * u.x).abs();
        if across <= 1e-9 * (1.0 + len) {
            let along = motion.dot(&u);
            let centre = p0.point() + motion * 0.5;
            let half = 0.5 * (fp.length + along.abs());
            let fwd = u * half;
            let side = Vector2::new(-s, c) * (0.5 * fp.width);
            buf[0] = centre + fwd - side;
            buf[1] = centre + fwd + side;
            buf[2] = centre - fwd + side;
            buf[3] = centre - fwd - side;
            return &buf[..4];
        }
    }
    let mut pts = [Point::origin(); 8];
    pts[..4].copy_from_slice(&fp.corners(p0));
    pts[4..].copy_from_slice(&fp.corners(p1));
    let n = convex_hull_into(&mut pts, buf);
    &buf[..n]
}

/// The growth the exact test subtracts for a sub-step turning `turn_deg` (see the module
/// docs).
fn radius_growth(radius: f64, turn_deg: f64) -> f64 {
    let h = turn_deg.to_radians() * 0.5;
    radius * (1.0 - h.cos()) + radius * h.powi(3) / 6.0
}

/// True when a separating axis (an edge normal of either convex polygon) shows the two at
/// least `gap` apart: a cheap proof, which may fail even when they are that far apart.
fn separated_by_at_least(a: &[Point], b: &[Point], gap: f64) -> bool {
    let gap2 = gap * gap;
    for poly in [a, b] {
        let n = poly.len();
        for i in 0..n {
            let e = poly[(i + 1) % n] - poly[i];
            let axis = Vector2::new(-e.y, e.x);
            let (amin, amax) = project(a, &axis);
            let (bmin, bmax) = project(b, &axis);
            let g = (bmin - amax).max(amin - bmax);
            if g > 0.0 && g * g >= gap2 * axis.norm_squared() {
                return true;
            }
        }
    }
    false
}

/// The map's obstacles in square tiles: each tile lists the obstacles whose box, grown by
/// `reach`, overlaps it. A query visits the tiles its box overlaps and measures each
/// obstacle once (in the first visited tile the obstacle is listed in).
#[derive(Clone, Default)]
struct Bins {
    tile: f64,
    nx: usize,
    ny: usize,
    reach: f64,
    cells: Vec<Vec<u32>>,
    /// Per obstacle: its first tile column and row.
    first: Vec<(usize, usize)>,
}

impl Bins {
    const TILE: f64 = 400.0;

    fn build(width: f64, height: f64, solids: &[Solid], reach: f64) -> Bins {
        let tile = Self::TILE.max((width * height / 1.0e5).sqrt());
        let nx = (width / tile).ceil().clamp(1.0, 1.0e5) as usize;
        let ny = (height / tile).ceil().clamp(1.0, 1.0e5) as usize;
        let mut cells = vec![Vec::new(); nx * ny];
        let mut first = Vec::with_capacity(solids.len());
        let clamp = |v: f64, n: usize| ((v / tile).floor().max(0.0) as usize).min(n - 1);
        for (k, s) in solids.iter().enumerate() {
            let (i0, i1) = (
                clamp(s.aabb.min.x - reach, nx),
                clamp(s.aabb.max.x + reach, nx),
            );
            let (j0, j1) = (
                clamp(s.aabb.min.y - reach, ny),
                clamp(s.aabb.max.y + reach, ny),
            );
            first.push((i0, j0));
            for j in j0..=j1 {
                for i in i0..=i1 {
                    cells[j * nx + i].push(k as u32);
                }
            }
        }
        Bins {
            tile,
            nx,
            ny,
            reach,
            cells,
            first,
        }
    }

    /// Calls `f` with every obstacle that may be within `within` of `aabb`, each once,
    /// until `f` returns false. `None` (and nothing called) when `within` is beyond what
    /// the bins were built for.
    fn for_each_near(
        &self,
        aabb: &Aabb,
        within: f64,
        mut f: impl FnMut(usize) -> bool,
    ) -> Option<()> {
        if within.is_nan()
            || within > self.reach
            || !aabb.min.x.is_finite()
            || !aabb.max.y.is_finite()
        {
            return None;
        }
        let clamp = |v: f64, n: usize| ((v / self.tile).floor().max(0.0) as usize).min(n - 1);
        let (qi0, qi1) = (clamp(aabb.min.x, self.nx), clamp(aabb.max.x, self.nx));
        let (qj0, qj1) = (clamp(aabb.min.y, self.ny), clamp(aabb.max.y, self.ny));
        for j in qj0..=qj1 {
            for i in qi0..=qi1 {
                for &k in &self.cells[j * self.nx + i] {
                    let (si, sj) = self.first[k as usize];
                    if i == si.max(qi0) && j == sj.max(qj0) && !f(k as usize) {
                        return Some(());
                    }
                }
            }
        }
        Some(())
    }
}

/// A coarse grid over the map holding the distance from each cell's centre to the nearest
/// map obstacle or the map boundary (capped: a value at the cap means "at least the cap"),
/// so any point of a cell is within half a cell diagonal of it either way.
///
/// A footprint translating without turning, heading `u`, centre moving along a segment with
/// direction `m`, stays within `w/2 + (l/2)|sin φ|` of the centre's segment extended by
/// `(l/2)|cos φ|` at both ends (φ the angle between `u` and `m`): write a footprint point as
/// `c + α (l/2) u + β (w/2) n` with `|α|, |β| ≤ 1` and split `u` along and across `m`. A
/// heading that varies by at most `δ/2` around `u` moves a point by at most `l sin(δ/4)`
/// more. So when every point of that extended segment is at least `radius + needed` from
/// the obstacles, so is the swept footprint.
#[derive(Clone)]
struct ClearanceGrid {
    cell: f64,
    inv_cell: f64,
    half_diag: f64,
    /// The map's obstacles binned by area, for local queries.
    bins: Bins,
    nx: usize,
    ny: usize,
    width: f64,
    height: f64,
    dist: Vec<f32>,
}

impl std::fmt::Debug for ClearanceGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClearanceGrid")
            .field("cell", &self.cell)
            .field("nx", &self.nx)
            .field("ny", &self.ny)
            .finish_non_exhaustive()
    }
}

impl ClearanceGrid {
    /// Most cells a grid may have; a larger map gets coarser cells.
    const MAX_CELLS: f64 = 2.0e6;

    fn build(map: &Map, vehicle: &VehicleParams, solids: &[Solid]) -> Option<ClearanceGrid> {
        let (w, h) = (map.width, map.height);
        if !(w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0) {
            return None;
        }
        let fp = &vehicle.footprint;
        let radius = fp.circumradius();
        if !(radius.is_finite() && vehicle.safety_margin.is_finite()) {
            return None;
        }
        let mut cell = (fp.width.min(fp.length) / 8.0).max(1.0);
        if !cell.is_finite() {
            return None;
        }
        cell = cell.max((w * h / Self::MAX_CELLS).sqrt());
        // Long thin maps: coarser still, until the cell count is bounded.
        let count = |c: f64| (w / c).ceil().max(1.0) * (h / c).ceil().max(1.0);
        while count(cell) > Self::MAX_CELLS {
            cell *= 2.0;
        }
        let nx = (w / cell).ceil().max(1.0) as usize;
        let ny = (h / cell).ceil().max(1.0) as usize;
        let half_diag = cell * std::f64::consts::FRAC_1_SQRT_2;
        // Nothing asks for more than the circumradius plus the margin plus sampling slack.
        let cap = radius + vehicle.safety_margin.max(0.0) + 4.0 * cell;
        let centre =
            |i: usize, j: usize| Point::new((i as f64 + 0.5) * cell, (j as f64 + 0.5) * cell);
        let mut dist = vec![0.0f32; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let c = centre(i, j);
                let d = c.x.min(c.y).min(w - c.x).min(h - c.y);
                dist[j * nx + i] = d.min(cap) as f32;
            }
        }
        for s in solids {
            let reach = cap + half_diag;
            let i0 = ((s.aabb.min.x - reach) / cell).floor().max(0.0) as usize;
            let j0 = ((s.aabb.min.y - reach) / cell).floor().max(0.0) as usize;
            let i1 = (((s.aabb.max.x + reach) / cell).ceil().max(0.0) as usize).min(nx);
            let j1 = (((s.aabb.max.y + reach) / cell).ceil().max(0.0) as usize).min(ny);
            for j in j0..j1 {
                for i in i0..i1 {
                    let k = j * nx + i;
                    let c = centre(i, j);
                    let d = if contains(&s.polygon, &c) {
                        0.0
                    } else {
                        let n = s.polygon.len();
                        (0..n)
                            .map(|e| {
                                point_segment_distance(&c, &s.polygon[e], &s.polygon[(e + 1) % n])
                            })
                            .fold(f64::INFINITY, f64::min)
                    };
                    if (d as f32) < dist[k] {
                        dist[k] = d as f32;
                    }
                }
            }
        }
        let bins = Bins::build(w, h, solids, vehicle.safety_margin.max(0.0) + 8.0);
        Some(ClearanceGrid {
            cell,
            inv_cell: 1.0 / cell,
            bins,
            // f32 rounding is covered by a little extra slack.
            half_diag: half_diag + 1e-3 + cap * 1e-6,
            nx,
            ny,
            width: w,
            height: h,
            dist,
        })
    }

    /// The stored distance of the cell holding `p`; `None` outside the map.
    fn at(&self, p: &Point) -> Option<f64> {
        self.cell_at(p.x, p.y)
    }

    /// The stored distance of the cell holding (x, y), `None` outside the map.
    #[inline]
    fn cell_at(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0 && x < self.width && y < self.height) {
            return None;
        }
        let i = ((x * self.inv_cell) as usize).min(self.nx - 1);
        let j = ((y * self.inv_cell) as usize).min(self.ny - 1);
        Some(f64::from(self.dist[j * self.nx + i]))
    }

    /// True when every point of the segment from `p0`, along unit `dir`, of length `len`,
    /// is provably at least `needed` from the obstacles and the boundary. Sphere tracing: a
    /// point with lower bound `d` proves every point within `d - needed` of it, so the walk
    /// jumps that far; where the spare distance is under half a cell it gives up (not
    /// proven).
    fn segment_at_least(&self, p0: &Point, dir: &Vector2<f64>, len: f64, needed: f64) -> bool {
        if !(len.is_finite() && needed.is_finite()) {
            return false;
        }
        let min_jump = 0.5 * self.cell;
        let mut t = 0.0;
        loop {
            let (x, y) = (p0.x + dir.x * t, p0.y + dir.y * t);
            let Some(d) = self.cell_at(x, y) else {
                return false;
            };
            let spare = d - self.half_diag - needed;
            if spare < min_jump {
                return false;
            }
            if t >= len {
                return true;
            }
            // Everything up to t + spare is proven; the next point to look at is there.
            t = (t + spare).min(len);
        }
    }

    /// One walk along a straight step's centre line from `p0` along unit `dir`, `len` long:
    /// `Unsafe` when a point at a parameter within `spine` is provably nearer than `reject`
    /// (the footprint covers the disk of radius w/2 round it), `Safe` when every point is
    /// provably at least `accept` away, else `Unknown`.
    fn walk(
        &self,
        p0: &Point,
        dir: &Vector2<f64>,
        len: f64,
        spine: (f64, f64),
        reject: f64,
        accept: f64,
    ) -> Verdict {
        if !(len.is_finite() && reject.is_finite() && accept.is_finite()) {
            return Verdict::Unknown;
        }
        let min_jump = 0.5 * self.cell;
        let mut proven = true;
        let mut t = 0.0;
        loop {
            let (x, y) = (p0.x + dir.x * t, p0.y + dir.y * t);
            let in_spine = t >= spine.0 && t <= spine.1;
            let d = match self.cell_at(x, y) {
                Some(d) => d,
                None if in_spine => return Verdict::Unsafe,
                None => {
                    proven = false;
                    -self.half_diag
                }
            };
            if in_spine && d + self.half_diag < reject {
                return Verdict::Unsafe;
            }
            let spare = d - self.half_diag - accept;
            if spare < min_jump {
                proven = false;
            }
            if t >= len {
                return if proven {
                    Verdict::Safe
                } else {
                    Verdict::Unknown
                };
            }
            let jump = if proven {
                spare
            } else {
                // Only looking for a proof of collision now: skip what cannot hold one.
                (d - self.half_diag - reject).max(self.cell)
            };
            t = (t + jump).min(len);
        }
    }

    /// True when some point of the segment is provably nearer than `limit` to an obstacle
    /// or the boundary (or outside the map). The walk samples at most a cell apart, and
    /// jumps over stretches a sample proves are at least `limit` away.
    fn segment_below(&self, p0: &Point, dir: &Vector2<f64>, len: f64, limit: f64) -> bool {
        if !(len.is_finite() && limit.is_finite()) {
            return false;
        }
        let mut t = 0.0;
        loop {
            let (x, y) = (p0.x + dir.x * t, p0.y + dir.y * t);
            let Some(d) = self.cell_at(x, y) else {
                return true;
            };
            if d + self.half_diag < limit {
                return true;
            }
            if t >= len {
                return false;
            }
            let spare = d - self.half_diag - limit;
            t = (t + spare.max(self.cell)).min(len);
        }
    }
}

/// How fast the gap between two stepping footprints can change, per unit of step fraction.
/// The gap does not change when both footprints move by the same vector, so only the
/// centres' relative motion counts (constant over a step: centres move linearly), plus each
/// footprint's turning, under which a point moves at most circumradius × turn (radians).
/// Two vehicles driving side by side at the same speed thus have a gap rate of zero. The
/// Lipschitz bound of [`step_separation`] and [`step_clear`].
fn gap_rate(fa: &Footprint, a0: &Pose, a1: &Pose, fb: &Footprint, b0: &Pose, b1: &Pose) -> f64 {
    let turn = |p: &Pose, q: &Pose| {
        crate::geom::angle_diff_deg(q.theta, p.theta)
            .abs()
            .to_radians()
    };
    let (rx, ry) = ((a1.x - a0.x) - (b1.x - b0.x), (a1.y - a0.y) - (b1.y - b0.y));
    rx.hypot(ry) + fa.circumradius() * turn(a0, a1) + fb.circumradius() * turn(b0, b1)
}

/// The gap between two footprints at fraction `t` of their step, each by the motion model.
fn gap_at_fraction(
    fa: &Footprint,
    a0: &Pose,
    a1: &Pose,
    fb: &Footprint,
    b0: &Pose,
    b1: &Pose,
    t: f64,
) -> f64 {
    let pa = fa.corners(&a0.lerp(a1, t));
    let pb = fb.corners(&b0.lerp(b1, t));
    polygon_distance(&pa, &pb, true)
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
    let centres = centre_min_distance(a0, a1, b0, b1);
    let lower = centres - ra - rb;
    if lower >= FAR_GAP {
        return lower;
    }
    let speed = gap_rate(fa, a0, a1, fb, b0, b1);
    let gap_at = |t: f64| gap_at_fraction(fa, a0, a1, fb, b0, b1, t);
    if speed < 1e-12 {
        return gap_at(0.0);
    }
    // Branch and bound on a Lipschitz function: on [t0, t1] with end values g0, g1 the
    // minimum is at least (g0 + g1 - speed (t1 - t0)) / 2.
    let (g0, g1) = (gap_at(0.0), gap_at(1.0));
    let mut best = g0.min(g1);
    let mut stack = vec![(0.0_f64, 1.0_f64, g0, g1)];
    let mut evaluations = 2usize;
    // The smallest bound of an interval left unexplored because it is far: the minimum may
    // hide there, so the report must not exceed it.
    let mut far_floor = f64::INFINITY;
    while let Some((t0, t1, g0, g1)) = stack.pop() {
        let bound = 0.5 * (g0 + g1 - speed * (t1 - t0));
        if bound >= best - SEPARATION_TOLERANCE {
            continue;
        }
        if bound >= FAR_GAP {
            far_floor = far_floor.min(bound);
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
    // Pruning left the true minimum anywhere in [best - tolerance, best], or in a far
    // interval, at least `far_floor`.
    (best - SEPARATION_TOLERANCE).min(far_floor).max(0.0)
}

/// Is the smallest gap between the two footprints over the step, both moving by the motion
/// model, at least `threshold`? The same Lipschitz bound as [`step_separation`] (the gap
/// changes per unit of step fraction by at most both centres' moves plus each circumradius
/// times its turn), but an interval is settled as soon as its bound reaches `threshold`
/// rather than refined to the exact minimum, and a pair whose centres stay far enough apart
/// is settled without looking at the footprints. Conservative: `false` whenever it cannot
/// prove the gap, so with `threshold = separation + SEPARATION_TOLERANCE` a `true` here
/// means `step_separation` would report at least `separation` too, only cheaper.
pub fn step_clear(
    fa: &Footprint,
    a0: &Pose,
    a1: &Pose,
    fb: &Footprint,
    b0: &Pose,
    b1: &Pose,
    threshold: f64,
) -> bool {
    if centre_min_distance(a0, a1, b0, b1) - fa.circumradius() - fb.circumradius() >= threshold {
        return true;
    }
    let speed = gap_rate(fa, a0, a1, fb, b0, b1);
    if !speed.is_finite() {
        return false;
    }
    let gap_at = |t: f64| gap_at_fraction(fa, a0, a1, fb, b0, b1, t);
    // False for NaN: a gap that cannot be measured is not proven clear.
    let at_least = |v: f64| v >= threshold;
    let (g0, g1) = (gap_at(0.0), gap_at(1.0));
    if !(at_least(g0) && at_least(g1)) {
        return false;
    }
    let mut stack = [(0.0_f64, 1.0_f64, g0, g1); 16];
    let mut len = 1usize;
    let mut evaluations = 2usize;
    while len > 0 {
        len -= 1;
        let (t0, t1, g0, g1) = stack[len];
        if 0.5 * (g0 + g1 - speed * (t1 - t0)) >= threshold {
            continue;
        }
        if evaluations >= 24 || len + 2 > stack.len() {
            return false;
        }
        let tm = 0.5 * (t0 + t1);
        let gm = gap_at(tm);
        evaluations += 1;
        if !at_least(gm) {
            return false;
        }
        stack[len] = (t0, tm, g0, gm);
        stack[len + 1] = (tm, t1, gm, g1);
        len += 2;
    }
    true
}

/// The gap between two footprints standing still, 0 when they touch or overlap.
pub fn footprint_gap(fa: &Footprint, a: &Pose, fb: &Footprint, b: &Pose) -> f64 {
    polygon_distance(&fa.corners(a), &fb.corners(b), true)
}

/// True when vehicles following the timelines `a` and `b` can never come within `threshold`
/// of each other, whatever the timing (holds anywhere along either, any step paired with
/// any): see [`TimelineBounds::apart`]. A cheap whole-timeline test (linear in the timelines,
/// no polygon) that settles pairs driving in different lanes before any of their steps is
/// measured. Conservative: `false` whenever it cannot prove the distance (empty or
/// non-finite timelines included).
pub fn timelines_apart(
    fa: &Footprint,
    a: &[Pose],
    fb: &Footprint,
    b: &[Pose],
    threshold: f64,
) -> bool {
    match (TimelineBounds::of(fa, a), TimelineBounds::of(fb, b)) {
        (Some(ba), Some(bb)) => ba.apart(&bb, threshold),
        _ => false,
    }
}

/// The axis-aligned box around a timeline's footprints at its waypoints, and the most any
/// point of the footprint strays outside it between two waypoints. It depends only on the
/// poses and the order they come in, not on how long the vehicle stands at any of them, so a
/// timeline with holds added has the bounds of the one without.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimelineBounds {
    lo: Point,
    hi: Point,
    bulge: f64,
}

impl TimelineBounds {
    /// The bounds of `path` for footprint `f`; `None` for an empty timeline. Between
    /// waypoints the centre moves linearly and the heading turns by Δ: a point
    /// `c(t) + R(θ₀ + tΔ)q` is within `2t(1-t)·|q|·|Δ| ≤ circumradius·|Δ|/2` of
    /// `(1-t)(c₀ + R₀q) + t(c₁ + R₁q)`, which is in the box (a convex combination of two
    /// footprint points at waypoints).
    pub fn of(f: &Footprint, path: &[Pose]) -> Option<Self> {
        let first = path.first()?;
        let mut lo = first.point();
        let mut hi = lo;
        for p in path {
            for c in f.corners(p) {
                lo = Point::new(lo.x.min(c.x), lo.y.min(c.y));
                hi = Point::new(hi.x.max(c.x), hi.y.max(c.y));
            }
        }
        let bulge = path
            .windows(2)
            .map(|w| {
                0.5 * f.circumradius()
                    * crate::geom::angle_diff_deg(w[1].theta, w[0].theta)
                        .abs()
                        .to_radians()
            })
            .fold(0.0, f64::max);
        Some(Self { lo, hi, bulge })
    }

    /// True when the two boxes are `threshold` apart, less how far each footprint can bulge
    /// out of its box: vehicles on the two timelines then never come within `threshold`,
    /// whatever the timing. `false` for NaN.
    pub fn apart(&self, other: &Self, threshold: f64) -> bool {
        let dx = (other.lo.x - self.hi.x)
            .max(self.lo.x - other.hi.x)
            .max(0.0);
        let dy = (other.lo.y - self.hi.y)
            .max(self.lo.y - other.hi.y)
            .max(0.0);
        dx.hypot(dy) - self.bulge - other.bulge >= threshold
    }
}

/// Smallest distance between two points (the vehicles' centres) moving linearly over the
/// same unit of time, from `a0` to `a1` and from `b0` to `b1`.
pub fn centre_min_distance(a0: &Pose, a1: &Pose, b0: &Pose, b1: &Pose) -> f64 {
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
    let mut out = vec![Point::origin(); 2 * pts.len() + 1];
    let n = convex_hull_into(&mut pts, &mut out);
    out.truncate(n);
    out
}

/// [`convex_hull`] without allocating: sorts `pts` in place and writes the hull to `out`
/// (which must hold at least `2 * pts.len()` points), returning its length.
fn convex_hull_into(pts: &mut [Point], out: &mut [Point]) -> usize {
    pts.sort_by(|p, q| p.x.total_cmp(&q.x).then(p.y.total_cmp(&q.y)));
    // Dedup in place.
    let mut m = 0;
    for i in 0..pts.len() {
        if m == 0 || pts[i] != pts[m - 1] {
            pts[m] = pts[i];
            m += 1;
        }
    }
    let pts = &pts[..m];
    if pts.len() < 3 {
        out[..pts.len()].copy_from_slice(pts);
        return pts.len();
    }
    let mut len = 0usize;
    for pass in 0..2 {
        let start = len;
        for k in 0..pts.len() {
            let p = if pass == 0 {
                pts[k]
            } else {
                pts[pts.len() - 1 - k]
            };
            while len >= start + 2 && cross(&out[len - 2], &out[len - 1], &p) <= 0.0 {
                len -= 1;
            }
            out[len] = p;
            len += 1;
        }
        len -= 1;
    }
    len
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
                .min(point_segment_distance2(&p0, &q0, &q1))
                .min(point_segment_distance2(&q0, &p0, &p1));
        }
    }
    best.sqrt()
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

/// Squared distance from `p` to the segment `a`–`b`.
fn point_segment_distance2(p: &Point, a: &Point, b: &Point) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 < 1e-18 {
        0.0
    } else {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    };
    (p - (a + ab * t)).norm_squared()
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
    fn other_vehicles_keep_separation() {
        let w = world(vec![]);
        let other = Pose::new(1000.0, 500.0, 0.0);
        let wv = w.with_vehicles(&[other]);
        assert_eq!(wv.extra_obstacle_count(), 1);
        // Side by side, 50 apart (< separation 60 but > margin 30).
        let me = Pose::new(1000.0, 750.0, 0.0);
        assert!(w.step_is_safe(&me, &me));
        assert!(!wv.step_is_safe(&me, &me));
        let c = wv.pose_clearance(&me);
        assert_eq!(c.nearest, Nearest::Obstacle(0));
        assert_eq!(wv.describe(c.nearest), "other vehicle #0");
        // 70 apart is fine.
        let me = Pose::new(1000.0, 770.0, 0.0);
        assert!(wv.step_is_safe(&me, &me));
        let shapes: Vec<_> = wv.obstacle_shapes().collect();
        assert_eq!(shapes.len(), 1);
        // Kept separation plus the guard's tolerance: 60.5 reads as at least 60 to it.
        assert!((shapes[0].1 - (60.0 + SEPARATION_TOLERANCE)).abs() < 1e-9);
    }

    #[test]
    fn fast_accept_in_open_space() {
        let w = world(vec![("block", rect(1500.0, 100.0, 100.0, 100.0))]);
        let a = Pose::new(500.0, 500.0, 0.0);
        let b = Pose::new(900.0, 500.0, 0.0);
        assert_eq!(w.grid_verdict(&a, &b, 30.0), Some(true));
        assert!(w.step_is_safe(&a, &b));
        // Next to the boundary the grid defers to the exact test.
        let c = Pose::new(500.0, 140.0, 0.0);
        assert_eq!(w.grid_verdict(&c, &c, 30.0), None);
        // Through the block, the grid rejects.
        let d = Pose::new(1550.0, 150.0, 0.0);
        assert_eq!(w.grid_verdict(&d, &d, 30.0), Some(false));
        assert!(!w.step_is_safe(&d, &d));
        assert!(w.step_is_safe(&c, &c));
    }

    #[test]
    fn degenerate_worlds_do_not_panic() {
        let a = Pose::new(100.0, 100.0, 0.0);
        let b = Pose::new(400.0, 100.0, 45.0);
        for (w, h) in [
            (1e300, 1e300),
            (f64::NAN, 100.0),
            (0.0, 0.0),
            (-5.0, 10.0),
            (f64::INFINITY, 1.0),
            (1.0, 1e12),
        ] {
            let map = Map {
                name: "odd".into(),
                width: w,
                height: h,
                units_per_meter: 1.0,
                obstacles: vec![Obstacle {
                    name: "o".into(),
                    kind: ObstacleKind::Pillar,
                    polygon: rect(200.0, 200.0, 50.0, 50.0),
                }],
                places: vec![],
            };
            let world = World::new(&map, VehicleParams::default());
            let _ = world.step_is_safe(&a, &b);
            let _ = world.check_path(&[a, b, a]);
            let _ = world.with_vehicles(&[b]).step_is_safe(&a, &a);
            let _ = world.static_distance_hint(&Point::new(10.0, 10.0));
        }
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

        /// Vehicles moving together (one shared step, a small difference each, a turn
        /// each): the gap rate counts their relative motion only, and both bounds stay
        /// conservative there too.
        #[test]
        fn convoys_are_measured_conservatively(a in pose_strategy(), b in pose_strategy(),
                                               shared in (-150.0..150.0f64, -150.0..150.0f64),
                                               da in (-10.0..10.0f64, -10.0..10.0f64, -20.0..20.0f64),
                                               db in (-10.0..10.0f64, -10.0..10.0f64, -20.0..20.0f64),
                                               threshold in 0.0..200.0f64) {
            let fp = VehicleParams::default().footprint;
            let a1 = Pose::new(a.x + shared.0 + da.0, a.y + shared.1 + da.1, a.theta + da.2);
            let b1 = Pose::new(b.x + shared.0 + db.0, b.y + shared.1 + db.1, b.theta + db.2);
            let mut sampled = f64::INFINITY;
            for i in 0..=200 {
                let t = i as f64 / 200.0;
                sampled = sampled.min(footprint_gap(&fp, &a.lerp(&a1, t), &fp, &b.lerp(&b1, t)));
            }
            let g = step_separation(&fp, &a, &a1, &fp, &b, &b1);
            prop_assert!(g <= sampled + 1e-6, "reported {} > sampled {}", g, sampled);
            if step_clear(&fp, &a, &a1, &fp, &b, &b1, threshold) {
                prop_assert!(sampled >= threshold - 1e-6, "clear at {} but sampled {}", threshold, sampled);
            }
        }

        /// Timelines found apart never come within the threshold at any pairing of their
        /// steps (the whole-timeline test is timing-free).
        #[test]
        fn apart_timelines_never_meet(a in pose_strategy(), b in pose_strategy(),
                                      da in proptest::collection::vec((-150.0..150.0f64, -150.0..150.0f64, -60.0..60.0f64), 1..5),
                                      db in proptest::collection::vec((-150.0..150.0f64, -150.0..150.0f64, -60.0..60.0f64), 1..5),
                                      threshold in 0.0..300.0f64) {
            let fp = VehicleParams::default().footprint;
            let walk = |start: Pose, steps: &[(f64, f64, f64)]| {
                let mut out = vec![start];
                for (dx, dy, dt) in steps {
                    let p = out[out.len() - 1];
                    out.push(Pose::new(p.x + dx, p.y + dy, p.theta + dt));
                }
                out
            };
            let (ta, tb) = (walk(a, &da), walk(b, &db));
            if timelines_apart(&fp, &ta, &fp, &tb, threshold) {
                for wa in ta.windows(2) {
                    for wb in tb.windows(2).chain(std::iter::once(&[tb[0], tb[0]][..])) {
                        for i in 0..=50 {
                            let t = i as f64 / 50.0;
                            let g = footprint_gap(&fp, &wa[0].lerp(&wa[1], t), &fp, &wb[0].lerp(&wb[1], t));
                            prop_assert!(g >= threshold - 1e-6, "apart at {} but {} at t = {}", threshold, g, t);
                        }
                    }
                }
            }
        }

        /// The fast accept never accepts a step the exact test rejects, and other vehicles
        /// are kept `separation` away.
        #[test]
        fn fast_accept_agrees_with_exact(a in pose_strategy(), dx in -300.0..300.0f64, dy in -300.0..300.0f64, dt in prop_oneof![Just(0.0), -120.0..120.0f64], parallel in any::<bool>()) {
            let w = world(vec![("block", rect(900.0, 300.0, 300.0, 200.0)), ("pole", rect(400.0, 700.0, 20.0, 20.0))]);
            let theta = if parallel && (dx != 0.0 || dy != 0.0) { dy.atan2(dx).to_degrees() } else { a.theta };
            let a = Pose::new(a.x, a.y, theta);
            let b = Pose::new(a.x + dx, a.y + dy, a.theta + dt);
            let exact = w.step_clearance(&a, &b).distance >= w.vehicle().safety_margin;
            prop_assert_eq!(w.step_is_safe(&a, &b), exact);
            let other = Pose::new(1500.0, 700.0, 30.0);
            let wv = w.with_vehicles(&[other]);
            let fp = w.vehicle().footprint;
            let sep = step_separation(&fp, &a, &b, &fp, &other, &other);
            if wv.step_is_safe(&a, &b) {
                prop_assert!(exact);
                prop_assert!(sep >= w.vehicle().separation - SEPARATION_TOLERANCE - 1.0, "sep {}", sep);
            } else if exact {
                prop_assert!(sep <= w.vehicle().separation + 1.0, "sep {}", sep);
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
