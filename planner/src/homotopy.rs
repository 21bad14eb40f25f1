//! Homotopy classes of paths between fixed endpoints.
//!
//! Two paths with the same start and goal are in the same homotopy class when one can be
//! deformed into the other without passing through an obstacle. The planner proposes its
//! candidates in distinct classes, so they are the qualitatively different routes (left or
//! right of an island, this aisle or that one).
//!
//! # The signature
//! A [`HomotopySpace`] is built from a [`World`] (the map's obstacles plus any other vehicles
//! added to it):
//!
//! 1. **Holes.** Obstacles closer to each other than `vehicle width + both gaps` (each
//!    obstacle's gap is the safety margin, or `separation` for a vehicle), where no vehicle
//!    fits between them, merge into one group. A group with a member that close to the map
//!    boundary is part of the outer boundary; every other group is a *hole*. Holes are
//!    numbered in the order of their first obstacle (`h0`, `h1`, ...).
//! 2. **Cuts.** Each hole gets one cut: a straight ray from a point inside one of its
//!    obstacles to the first thing it meets, which must be the map boundary, an obstacle of
//!    the outer boundary, a hole that already has its cut, or an earlier cut (never a hole
//!    without a cut). Of 16 directions from every obstacle of the hole, the shortest such ray
//!    is taken. The cuts then form a tree from every hole to the outer boundary, so the free
//!    space minus the cuts is simply connected.
//! 3. **Word.** Walking along a path's polyline, every crossing of a cut appends a letter:
//!    the hole's number, `+` when the path crosses it turning clockwise on screen around the
//!    hole (the sense of a positive θ), `-` the other way. Adjacent inverse letters cancel
//!    (`h0+ h0-` is nothing). The reduced word is the [`HomotopyClass`].
//!
//! For paths with the same endpoints, equal reduced words mean homotopic paths and vice
//! versa (the words are the elements of the free group on the holes, read in the basis dual
//! to the cuts). In a pathological layout where some hole cannot get a cut of this kind, the
//! hole falls back to the shortest ray it has and [`HomotopySpace::is_exact`] is false; the
//! word is then still an invariant but may tell apart two homotopic paths.
//!
//! Frame: the map frame (origin top-left, +x right, +y down), map units.

use crate::collision::{contains, polygon_distance, World};
use crate::geom::{Point, Pose};
use std::fmt;

/// One signed crossing of a hole's cut: a letter of a homotopy word.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Crossing {
    /// The hole whose cut was crossed (its number in the [`HomotopySpace`]).
    pub hole: u32,
    /// True when the path crossed turning clockwise on screen around the hole (`+`).
    pub clockwise: bool,
}

impl Crossing {
    /// The same hole crossed the other way.
    pub fn inverse(self) -> Crossing {
        Crossing {
            hole: self.hole,
            clockwise: !self.clockwise,
        }
    }
}

impl fmt::Display for Crossing {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "h{}{}",
            self.hole,
            if self.clockwise { '+' } else { '-' }
        )
    }
}

/// The homotopy class of a path between fixed endpoints: a reduced word of signed cut
/// crossings (see the module docs). Equal for two paths with the same endpoints exactly
/// when the planner considers them the same class.
///
/// Displays as `[h0+ h2-]` (the empty word, a path that crosses no cut net, is `[]`); two
/// classes display the same exactly when they are equal.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct HomotopyClass {
    word: Vec<Crossing>,
}

impl HomotopyClass {
    /// The empty word: the class of a path that crosses no cut (net).
    pub fn empty() -> HomotopyClass {
        HomotopyClass::default()
    }

    /// A class from a word of crossings in path order, reducing it.
    pub fn from_word(word: &[Crossing]) -> HomotopyClass {
        let mut c = HomotopyClass::empty();
        c.extend(word);
        c
    }

    /// The reduced word.
    pub fn word(&self) -> &[Crossing] {
        &self.word
    }

    /// True for the empty word.
    pub fn is_empty(&self) -> bool {
        self.word.is_empty()
    }

    /// Appends one crossing, cancelling it against the last letter when they are inverse.
    pub fn push(&mut self, c: Crossing) {
        if self.word.last() == Some(&c.inverse()) {
            self.word.pop();
        } else {
            self.word.push(c);
        }
    }

    /// Appends crossings in order, reducing as it goes.
    pub fn extend(&mut self, word: &[Crossing]) {
        for &c in word {
            self.push(c);
        }
    }

    /// This path followed by `other` (which must start where this one ends).
    pub fn then(&self, other: &HomotopyClass) -> HomotopyClass {
        let mut c = self.clone();
        c.extend(&other.word);
        c
    }

    /// The class of the same path walked backwards.
    pub fn inverse(&self) -> HomotopyClass {
        HomotopyClass {
            word: self.word.iter().rev().map(|c| c.inverse()).collect(),
        }
    }
}

impl fmt::Display for HomotopyClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("[")?;
        for (i, c) in self.word.iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{c}")?;
        }
        f.write_str("]")
    }
}

/// A hole: a group of obstacles no vehicle fits between, not attached to the outer boundary.
#[derive(Debug, Clone, PartialEq)]
pub struct Hole {
    /// The obstacles it is made of, as indices in [`World::obstacle_shapes`] order (the
    /// map's obstacles first, then other vehicles), ascending.
    pub members: Vec<usize>,
    /// Where its cut starts (inside one of its obstacles).
    pub cut_start: Point,
    /// Where its cut ends (on the outer boundary, another hole or another cut).
    pub cut_end: Point,
}

/// A cut: a segment with its bounding box, for quick rejection.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cut {
    a: Point,
    b: Point,
    min: Point,
    max: Point,
}

impl Cut {
    fn new(a: Point, b: Point) -> Cut {
        Cut {
            a,
            b,
            min: Point::new(a.x.min(b.x), a.y.min(b.y)),
            max: Point::new(a.x.max(b.x), a.y.max(b.y)),
        }
    }
}

/// The holes of a world and their cuts: what a path's [`HomotopyClass`] is measured
/// against. Build one per planning query (it depends on the other vehicles in the world).
#[derive(Debug, Clone, PartialEq)]
pub struct HomotopySpace {
    holes: Vec<Hole>,
    cuts: Vec<Cut>,
    exact: bool,
}

/// How many ray directions are tried from each obstacle of a hole.
const RAY_DIRECTIONS: usize = 16;

/// What a ray met first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hit {
    /// The map boundary or an outer obstacle.
    Outer,
    /// An obstacle of the hole with this index.
    Hole(usize),
    /// An earlier cut.
    Cut,
}

impl HomotopySpace {
    /// The holes and cuts of `world`: its map's obstacles and any other vehicles added with
    /// [`World::with_vehicles`], for its vehicle's width and safety margin.
    pub fn new(world: &World) -> HomotopySpace {
        let map = world.map();
        let vehicle = world.vehicle();
        let shapes: Vec<(&[Point], f64)> = world.obstacle_shapes().collect();
        HomotopySpace::from_shapes(
            map.width,
            map.height,
            &shapes,
            vehicle.footprint.width,
            vehicle.safety_margin,
        )
    }

    /// The holes and cuts of a `width` × `height` map with obstacles `shapes` (each a simple
    /// polygon and the gap a vehicle must keep from it) for a vehicle `vehicle_width` wide
    /// that keeps `boundary_gap` from the map boundary. Polygons with fewer than three
    /// vertices or non-finite coordinates are ignored (they are never holes).
    pub fn from_shapes(
        width: f64,
        height: f64,
        shapes: &[(&[Point], f64)],
        vehicle_width: f64,
        boundary_gap: f64,
    ) -> HomotopySpace {
        let n = shapes.len();
        let usable: Vec<bool> = shapes
            .iter()
            .map(|(p, g)| {
                p.len() >= 3
                    && g.is_finite()
                    && p.iter().all(|q| q.x.is_finite() && q.y.is_finite())
            })
            .collect();
        let vw = if vehicle_width.is_finite() {
            vehicle_width.max(0.0)
        } else {
            0.0
        };
        let bg = if boundary_gap.is_finite() {
            boundary_gap
        } else {
            0.0
        };
        let boxes: Vec<(Point, Point)> = shapes.iter().map(|(p, _)| bbox(p)).collect();
        let convex: Vec<bool> = shapes
            .iter()
            .map(|(p, _)| crate::collision::is_convex(p))
            .collect();

        // 1. Group obstacles no vehicle fits between.
        let mut uf = UnionFind::new(n);
        for i in 0..n {
            if !usable[i] {
                continue;
            }
            for j in (i + 1)..n {
                if !usable[j] {
                    continue;
                }
                let threshold = vw + shapes[i].1 + shapes[j].1;
                if box_gap(&boxes[i], &boxes[j]) >= threshold {
                    continue;
                }
                let both_convex = convex[i] && convex[j];
                let d = polygon_distance(shapes[i].0, shapes[j].0, both_convex);
                if d < threshold {
                    uf.union(i, j);
                }
            }
        }
        let mut outer_root = vec![false; n];
        for i in 0..n {
            if !usable[i] {
                continue;
            }
            let d = shapes[i]
                .0
                .iter()
                .map(|p| p.x.min(p.y).min(width - p.x).min(height - p.y))
                .fold(f64::INFINITY, f64::min);
            if d < vw + shapes[i].1 + bg {
                let r = uf.find(i);
                outer_root[r] = true;
            }
        }
        // Holes in the order of their first member.
        let mut hole_of = vec![usize::MAX; n];
        let mut members: Vec<Vec<usize>> = Vec::new();
        let mut root_hole: Vec<usize> = vec![usize::MAX; n];
        let mut is_outer = vec![false; n];
        for i in 0..n {
            if !usable[i] {
                continue;
            }
            let r = uf.find(i);
            if outer_root[r] {
                is_outer[i] = true;
                continue;
            }
            if root_hole[r] == usize::MAX {
                root_hole[r] = members.len();
                members.push(Vec::new());
            }
            hole_of[i] = root_hole[r];
            members[root_hole[r]].push(i);
        }

        // 2. Cuts.
        let origins: Vec<Option<Point>> = shapes
            .iter()
            .zip(&usable)
            .map(|((p, _), &u)| if u { interior_point(p) } else { None })
            .collect();
        let directions: Vec<(f64, f64)> = (0..RAY_DIRECTIONS)
            .map(|k| {
                // Start straight up (-y), then go round.
                let a = -std::f64::consts::FRAC_PI_2
                    + k as f64 * std::f64::consts::TAU / RAY_DIRECTIONS as f64;
                (a.cos(), a.sin())
            })
            .collect();
        let h = members.len();
        let mut cut_of: Vec<Option<(Point, Point)>> = vec![None; h];
        let mut cuts_so_far: Vec<Cut> = Vec::new();
        let mut exact = true;
        let ctx = RayContext {
            width,
            height,
            shapes,
            usable: &usable,
            boxes: &boxes,
            hole_of: &hole_of,
            is_outer: &is_outer,
        };
        // Passes: each assigns every hole that can reach the outer boundary or a rooted hole.
        loop {
            let mut progress = false;
            for hole in 0..h {
                if cut_of[hole].is_some() {
                    continue;
                }
                let best = ctx.best_ray(
                    hole,
                    &members[hole],
                    &origins,
                    &directions,
                    &cuts_so_far,
                    |hit| match hit {
                        Hit::Outer | Hit::Cut => true,
                        Hit::Hole(o) => cut_of[o].is_some(),
                    },
                );
                if let Some((a, b)) = best {
                    cut_of[hole] = Some((a, b));
                    cuts_so_far.push(Cut::new(a, b));
                    progress = true;
                }
            }
            if !progress {
                break;
            }
        }
        // Fallback for pathological layouts: any ray at all.
        for hole in 0..h {
            if cut_of[hole].is_some() {
                continue;
            }
            exact = false;
            let best = ctx.best_ray(
                hole,
                &members[hole],
                &origins,
                &directions,
                &cuts_so_far,
                |_| true,
            );
            let (a, b) = best.unwrap_or_else(|| {
                // No usable origin at all (cannot happen for a usable polygon): a point cut.
                let p = members[hole]
                    .first()
                    .and_then(|&m| shapes[m].0.first().copied())
                    .unwrap_or_else(Point::origin);
                (p, p)
            });
            cut_of[hole] = Some((a, b));
            cuts_so_far.push(Cut::new(a, b));
        }

        let mut holes = Vec::with_capacity(h);
        let mut cuts = Vec::with_capacity(h);
        for (hole, m) in members.into_iter().enumerate() {
            let (a, b) = cut_of[hole].unwrap_or((Point::origin(), Point::origin()));
            holes.push(Hole {
                members: m,
                cut_start: a,
                cut_end: b,
            });
            cuts.push(Cut::new(a, b));
        }
        HomotopySpace { holes, cuts, exact }
    }

    /// The holes, in number order.
    pub fn holes(&self) -> &[Hole] {
        &self.holes
    }

    /// How many holes there are.
    pub fn hole_count(&self) -> usize {
        self.holes.len()
    }

    /// False when some hole's cut had to fall back (see the module docs).
    pub fn is_exact(&self) -> bool {
        self.exact
    }

    /// Appends to `out`, in order along the segment from `a` to `b`, every cut it crosses
    /// (not reduced).
    pub fn segment_crossings(&self, a: &Point, b: &Point, out: &mut Vec<Crossing>) {
        let start = out.len();
        let mut ts: [f64; 8] = [0.0; 8];
        let (lo, hi) = (
            Point::new(a.x.min(b.x), a.y.min(b.y)),
            Point::new(a.x.max(b.x), a.y.max(b.y)),
        );
        let mut count = 0usize;
        let mut overflow: Vec<(f64, Crossing)> = Vec::new();
        for (i, cut) in self.cuts.iter().enumerate() {
            if cut.max.x < lo.x || cut.min.x > hi.x || cut.max.y < lo.y || cut.min.y > hi.y {
                continue;
            }
            let c = cut.b - cut.a;
            let side = |p: &Point| c.x * (p.y - cut.a.y) - c.y * (p.x - cut.a.x) >= 0.0;
            let (sa, sb) = (side(a), side(b));
            if sa == sb {
                continue;
            }
            let r = b - a;
            let denom = r.x * c.y - r.y * c.x;
            if denom == 0.0 {
                continue;
            }
            let q = cut.a - a;
            let t = (q.x * c.y - q.y * c.x) / denom;
            let u = (q.x * r.y - q.y * r.x) / denom;
            if !(0.0..=1.0).contains(&u) {
                continue;
            }
            let crossing = Crossing {
                hole: i as u32,
                clockwise: !sa,
            };
            if count < ts.len() {
                ts[count] = t;
                out.push(crossing);
                count += 1;
            } else {
                overflow.push((t, crossing));
            }
        }
        if count > 1 || !overflow.is_empty() {
            let mut all: Vec<(f64, Crossing)> = ts[..count]
                .iter()
                .copied()
                .zip(out[start..].iter().copied())
                .chain(overflow)
                .collect();
            all.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
            out.truncate(start);
            out.extend(all.into_iter().map(|(_, c)| c));
        }
    }

    /// The class of the polyline through `points`.
    pub fn class_of_points(&self, points: &[Point]) -> HomotopyClass {
        let mut class = HomotopyClass::empty();
        let mut buf = Vec::new();
        for w in points.windows(2) {
            buf.clear();
            self.segment_crossings(&w[0], &w[1], &mut buf);
            class.extend(&buf);
        }
        class
    }

    /// The class of a path (the polyline through its positions; headings do not matter).
    pub fn class_of(&self, path: &[Pose]) -> HomotopyClass {
        let points: Vec<Point> = path.iter().map(Pose::point).collect();
        self.class_of_points(&points)
    }

    /// The class of the single segment from `a` to `b`.
    pub fn segment_class(&self, a: &Point, b: &Point) -> HomotopyClass {
        let mut buf = Vec::new();
        self.segment_crossings(a, b, &mut buf);
        HomotopyClass::from_word(&buf)
    }
}

/// What casting a ray needs to know about the obstacles.
struct RayContext<'a> {
    width: f64,
    height: f64,
    shapes: &'a [(&'a [Point], f64)],
    usable: &'a [bool],
    boxes: &'a [(Point, Point)],
    hole_of: &'a [usize],
    is_outer: &'a [bool],
}

impl RayContext<'_> {
    /// The shortest ray from any obstacle of `hole` whose first hit `accept`s.
    fn best_ray(
        &self,
        hole: usize,
        members: &[usize],
        origins: &[Option<Point>],
        directions: &[(f64, f64)],
        cuts: &[Cut],
        accept: impl Fn(Hit) -> bool,
    ) -> Option<(Point, Point)> {
        let mut best: Option<(f64, Point, Point)> = None;
        for &m in members {
            let Some(o) = origins[m] else { continue };
            for &(dx, dy) in directions {
                let Some((t, hit)) = self.cast(hole, &o, dx, dy, cuts) else {
                    continue;
                };
                if !accept(hit) {
                    continue;
                }
                if best.is_none_or(|(bt, _, _)| t < bt) {
                    best = Some((t, o, Point::new(o.x + dx * t, o.y + dy * t)));
                }
            }
        }
        best.map(|(_, a, b)| (a, b))
    }

    /// The first thing a ray from `o` along `(dx, dy)` meets, ignoring `hole`'s own
    /// obstacles; `None` when the origin is outside the map.
    fn cast(&self, hole: usize, o: &Point, dx: f64, dy: f64, cuts: &[Cut]) -> Option<(f64, Hit)> {
        if !(o.x > 0.0 && o.y > 0.0 && o.x < self.width && o.y < self.height) {
            return None;
        }
        // The map boundary.
        let mut best_t = f64::INFINITY;
        if dx > 1e-12 {
            best_t = best_t.min((self.width - o.x) / dx);
        } else if dx < -1e-12 {
            best_t = best_t.min(-o.x / dx);
        }
        if dy > 1e-12 {
            best_t = best_t.min((self.height - o.y) / dy);
        } else if dy < -1e-12 {
            best_t = best_t.min(-o.y / dy);
        }
        let mut best_hit = Hit::Outer;
        for (i, (poly, _)) in self.shapes.iter().enumerate() {
            if !self.usable[i] || self.hole_of[i] == hole {
                continue;
            }
            if !ray_hits_box(o, dx, dy, best_t, &self.boxes[i]) {
                continue;
            }
            let n = poly.len();
            for e in 0..n {
                if let Some(t) = ray_segment(o, dx, dy, &poly[e], &poly[(e + 1) % n]) {
                    if t < best_t {
                        best_t = t;
                        best_hit = if self.is_outer[i] {
                            Hit::Outer
                        } else {
                            Hit::Hole(self.hole_of[i])
                        };
                    }
                }
            }
        }
        for c in cuts {
            if let Some(t) = ray_segment(o, dx, dy, &c.a, &c.b) {
                if t < best_t {
                    best_t = t;
                    best_hit = Hit::Cut;
                }
            }
        }
        if best_t.is_finite() {
            Some((best_t, best_hit))
        } else {
            None
        }
    }
}

/// The parameter `t > 0` where the ray `o + t (dx, dy)` meets the closed segment `p`–`q`.
fn ray_segment(o: &Point, dx: f64, dy: f64, p: &Point, q: &Point) -> Option<f64> {
    let (ex, ey) = (q.x - p.x, q.y - p.y);
    let denom = dx * ey - dy * ex;
    if denom.abs() < 1e-12 {
        return None;
    }
    let (wx, wy) = (p.x - o.x, p.y - o.y);
    let t = (wx * ey - wy * ex) / denom;
    let u = (wx * dy - wy * dx) / denom;
    if t > 1e-9 && (0.0..=1.0).contains(&u) {
        Some(t)
    } else {
        None
    }
}

/// True when the ray from `o` (up to `t_max`) may meet the box `[min, max]`.
fn ray_hits_box(o: &Point, dx: f64, dy: f64, t_max: f64, b: &(Point, Point)) -> bool {
    let (mut t0, mut t1) = (0.0f64, t_max);
    for (oc, d, lo, hi) in [(o.x, dx, b.0.x, b.1.x), (o.y, dy, b.0.y, b.1.y)] {
        if d.abs() < 1e-12 {
            if oc < lo || oc > hi {
                return false;
            }
        } else {
            let (mut a, mut c) = ((lo - oc) / d, (hi - oc) / d);
            if a > c {
                std::mem::swap(&mut a, &mut c);
            }
            t0 = t0.max(a);
            t1 = t1.min(c);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// A point strictly inside a simple polygon: the middle of the first inside stretch of a
/// horizontal line through it (a line that avoids the vertices).
fn interior_point(poly: &[Point]) -> Option<Point> {
    let (lo, hi) = bbox(poly);
    if !(hi.y > lo.y) {
        return None;
    }
    for frac in [0.5, 0.37, 0.63, 0.21, 0.79, 0.11, 0.89] {
        let mut y = lo.y + (hi.y - lo.y) * frac;
        if poly.iter().any(|p| p.y == y) {
            y += (hi.y - lo.y) * 1e-7;
        }
        let n = poly.len();
        let mut xs: Vec<f64> = (0..n)
            .filter_map(|i| {
                let (a, b) = (poly[i], poly[(i + 1) % n]);
                if (a.y > y) != (b.y > y) {
                    Some(a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y))
                } else {
                    None
                }
            })
            .collect();
        xs.sort_by(f64::total_cmp);
        for pair in xs.chunks(2) {
            if let [x0, x1] = pair {
                if x1 - x0 > 1e-9 {
                    let p = Point::new(0.5 * (x0 + x1), y);
                    if contains(poly, &p) {
                        return Some(p);
                    }
                }
            }
        }
    }
    None
}

fn bbox(poly: &[Point]) -> (Point, Point) {
    let mut lo = Point::new(f64::INFINITY, f64::INFINITY);
    let mut hi = Point::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in poly {
        lo.x = lo.x.min(p.x);
        lo.y = lo.y.min(p.y);
        hi.x = hi.x.max(p.x);
        hi.y = hi.y.max(p.y);
    }
    (lo, hi)
}

fn box_gap(a: &(Point, Point), b: &(Point, Point)) -> f64 {
    let dx = (b.0.x - a.1.x).max(a.0.x - b.1.x).max(0.0);
    let dy = (b.0.y - a.1.y).max(a.0.y - b.1.y).max(0.0);
    dx.hypot(dy)
}

/// Disjoint sets with path halving.
struct UnionFind {
    parent: Vec<usize>,
}

impl UnionFind {
    fn new(n: usize) -> UnionFind {
        UnionFind {
            parent: (0..n).collect(),
        }
    }

    fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] != i {
            self.parent[i] = self.parent[self.parent[i]];
            i = self.parent[i];
        }
        i
    }

    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            // The smaller index is the root, so groups are stable in index order.
            let (lo, hi) = (ra.min(rb), ra.max(rb));
            self.parent[hi] = lo;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::VehicleParams;
    use crate::map::{Map, Obstacle, ObstacleKind};

    fn rect(x: f64, y: f64, w: f64, h: f64) -> Vec<Point> {
        vec![
            Point::new(x, y),
            Point::new(x + w, y),
            Point::new(x + w, y + h),
            Point::new(x, y + h),
        ]
    }

    fn world(obstacles: Vec<Vec<Point>>) -> World {
        let map = Map {
            name: "test".into(),
            width: 3000.0,
            height: 2000.0,
            units_per_meter: 100.0,
            obstacles: obstacles
                .into_iter()
                .enumerate()
                .map(|(i, p)| Obstacle {
                    name: format!("o{i}"),
                    kind: ObstacleKind::Curb,
                    polygon: p,
                })
                .collect(),
            places: vec![],
        };
        World::new(&map, VehicleParams::default())
    }

    fn pts(v: &[(f64, f64)]) -> Vec<Point> {
        v.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    /// One island in the middle of the map.
    fn island() -> HomotopySpace {
        HomotopySpace::new(&world(vec![rect(1300.0, 800.0, 400.0, 400.0)]))
    }

    #[test]
    fn left_and_right_differ() {
        let s = island();
        assert_eq!(s.hole_count(), 1);
        assert!(s.is_exact());
        let above = s.class_of_points(&pts(&[(500.0, 1000.0), (1500.0, 400.0), (2500.0, 1000.0)]));
        let below = s.class_of_points(&pts(&[(500.0, 1000.0), (1500.0, 1600.0), (2500.0, 1000.0)]));
        assert_ne!(above, below);
        assert_ne!(above.to_string(), below.to_string());
        // Passing above going right is clockwise on screen.
        let up = s.holes()[0].cut_end.y < s.holes()[0].cut_start.y;
        if up {
            assert_eq!(above.to_string(), "[h0+]");
            assert_eq!(below.to_string(), "[]");
        }
    }

    #[test]
    fn wiggle_across_a_cut_and_back_is_the_straight_path() {
        let s = island();
        let start = (500.0, 400.0);
        let goal = (2500.0, 400.0);
        let straight = s.class_of_points(&pts(&[start, goal]));
        let cut = &s.holes()[0];
        // A wiggle that crosses the cut and comes back on the same side of the island.
        let mid = Point::new(
            0.5 * (cut.cut_start.x + cut.cut_end.x),
            0.5 * (cut.cut_start.y + cut.cut_end.y),
        );
        let (dx, dy) = (
            cut.cut_end.y - cut.cut_start.y,
            cut.cut_start.x - cut.cut_end.x,
        );
        let n = dx.hypot(dy);
        let (dx, dy) = (dx / n * 50.0, dy / n * 50.0);
        let wiggle = pts(&[
            start,
            (mid.x - dx, mid.y - dy),
            (mid.x + dx, mid.y + dy),
            (mid.x - dx, mid.y - dy - 1.0),
            goal,
        ]);
        let w = s.class_of_points(&wiggle);
        assert_eq!(w, straight);
        // And the raw crossings do include the cancelled pair.
        let mut raw = Vec::new();
        for seg in wiggle.windows(2) {
            s.segment_crossings(&seg[0], &seg[1], &mut raw);
        }
        assert!(raw.len() >= 2);
    }

    #[test]
    fn twice_around_differs_from_once() {
        let s = island();
        let start = (500.0, 1000.0);
        let goal = (2500.0, 1000.0);
        let ring = [
            (1000.0, 500.0),
            (2000.0, 500.0),
            (2000.0, 1500.0),
            (1000.0, 1500.0),
        ];
        let mut once = vec![start, (1000.0, 1000.0)];
        once.extend_from_slice(&ring);
        once.push((1000.0, 1000.0));
        once.push(goal);
        let mut twice = vec![start, (1000.0, 1000.0)];
        twice.extend_from_slice(&ring);
        twice.extend_from_slice(&ring);
        twice.push((1000.0, 1000.0));
        twice.push(goal);
        let direct = s.class_of_points(&pts(&[start, (1500.0, 400.0), goal]));
        let c1 = s.class_of_points(&pts(&once));
        let c2 = s.class_of_points(&pts(&twice));
        assert_ne!(c1, c2);
        assert_ne!(c1, direct);
        assert_ne!(c2, direct);
        assert_eq!(c2.word().len(), c1.word().len() + 1);
    }

    #[test]
    fn boundary_obstacles_are_not_holes_and_close_ones_merge() {
        // A fence touching the boundary, and two blocks 100 apart (< 200 + 2*30).
        let s = HomotopySpace::new(&world(vec![
            rect(0.0, 0.0, 3000.0, 40.0),
            rect(1000.0, 800.0, 300.0, 300.0),
            rect(1400.0, 800.0, 300.0, 300.0),
            // 300 apart: a vehicle fits, so it is its own hole.
            rect(2000.0, 800.0, 300.0, 300.0),
            // 150 from the bottom edge: no vehicle fits under it, part of the outer boundary.
            rect(1000.0, 1700.0, 300.0, 150.0),
        ]));
        assert_eq!(s.hole_count(), 2);
        assert_eq!(s.holes()[0].members, vec![1, 2]);
        assert_eq!(s.holes()[1].members, vec![3]);
        assert!(s.is_exact());
        // Between the merged blocks is not a route: passing above both or below both only.
        let a = s.class_of_points(&pts(&[(500.0, 950.0), (1350.0, 600.0), (1850.0, 950.0)]));
        let b = s.class_of_points(&pts(&[(500.0, 950.0), (1350.0, 1300.0), (1850.0, 950.0)]));
        assert_ne!(a, b);
    }

    #[test]
    fn cuts_avoid_other_holes() {
        // A column of islands: straight-up rays from the lower ones would pass through the
        // upper ones, so they must take another direction or stop at a hole with a cut.
        let s = HomotopySpace::new(&world(vec![
            rect(1400.0, 300.0, 200.0, 200.0),
            rect(1400.0, 800.0, 200.0, 200.0),
            rect(1400.0, 1300.0, 200.0, 200.0),
        ]));
        assert_eq!(s.hole_count(), 3);
        assert!(s.is_exact());
        // Weaving left of the middle island and right of the others differs from going
        // right of all three.
        let start = (1500.0, 100.0);
        let goal = (1500.0, 1900.0);
        let right = s.class_of_points(&pts(&[start, (1800.0, 400.0), (1800.0, 1600.0), goal]));
        let weave = s.class_of_points(&pts(&[
            start,
            (1800.0, 400.0),
            (1500.0, 650.0),
            (1200.0, 900.0),
            (1500.0, 1150.0),
            (1800.0, 1400.0),
            goal,
        ]));
        let left = s.class_of_points(&pts(&[start, (1200.0, 400.0), (1200.0, 1600.0), goal]));
        assert_ne!(right, weave);
        assert_ne!(left, weave);
        assert_ne!(left, right);
        // The same route drawn with different waypoints is the same class.
        let right2 = s.class_of_points(&pts(&[
            start,
            (2000.0, 300.0),
            (2200.0, 1000.0),
            (1900.0, 1700.0),
            goal,
        ]));
        assert_eq!(right, right2);
    }

    #[test]
    fn order_of_passing_matters() {
        // Around A then B, versus B then A, in a loop: a commutator is not trivial.
        let s = HomotopySpace::new(&world(vec![
            rect(800.0, 900.0, 200.0, 200.0),
            rect(2000.0, 900.0, 200.0, 200.0),
        ]));
        let a = s.class_of_points(&pts(&[
            (500.0, 1000.0),
            (900.0, 600.0),
            (1300.0, 1000.0),
            (900.0, 1400.0),
            (500.0, 1000.0),
        ]));
        let b = s.class_of_points(&pts(&[
            (500.0, 1000.0),
            (1500.0, 600.0),
            (2500.0, 1000.0),
            (1500.0, 1400.0),
            (500.0, 1000.0),
        ]));
        let ab = a.then(&b);
        let ba = b.then(&a);
        assert_ne!(ab, ba);
        assert_eq!(ab.then(&ab.inverse()), HomotopyClass::empty());
    }

    #[test]
    fn other_vehicles_are_holes() {
        let w = world(vec![]);
        let s0 = HomotopySpace::new(&w);
        assert_eq!(s0.hole_count(), 0);
        let wv = w.with_vehicles(&[Pose::new(1500.0, 1000.0, 0.0)]);
        let s = HomotopySpace::new(&wv);
        assert_eq!(s.hole_count(), 1);
        assert_eq!(s.holes()[0].members, vec![0]);
    }

    #[test]
    fn degenerate_input_does_not_panic() {
        let s = HomotopySpace::from_shapes(
            f64::NAN,
            100.0,
            &[
                (&[Point::new(1.0, 1.0)][..], 1.0),
                (&pts(&[(0.0, 0.0), (f64::NAN, 1.0), (2.0, 2.0)])[..], 1.0),
            ],
            f64::INFINITY,
            f64::NAN,
        );
        assert_eq!(s.hole_count(), 0);
        let c = s.class_of_points(&pts(&[(0.0, 0.0), (f64::NAN, 5.0)]));
        assert!(c.is_empty());
        assert_eq!(c.to_string(), "[]");
    }
}
