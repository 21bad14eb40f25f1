//! Grid cost-to-go: how far, driving around obstacles, every point of a map is from each
//! named place.
//!
//! The map is rasterised once into an [`OccupancyGrid`] of square cells. A cell whose centre
//! is closer than half the vehicle's width to an obstacle or the map boundary is *lethal*
//! (the vehicle's centre cannot be there); one closer than half the width plus the safety
//! margin is *inflated*: still passable, at [`INFLATED_COST_FACTOR`] times the cost, so that
//! routes keep away from walls where they can and a narrow aisle still stays connected.
//! [`CostToGo`] is a Dijkstra distance field over that grid, 16-connected (the eight
//! neighbours plus the eight knight moves, which keeps the grid metric within about 3 % of
//! the Euclidean one), from one goal point. [`CostMap`] holds one field per place of the map,
//! computed once and shared by every query: goal inference scores places with it, and
//! [`CostMap::route_to_place`] reads back a shortest grid route.
//!
//! Frame and units: the map frame (origin top-left, +x right, +y down), map units. Costs are
//! map units of driving (inflated cells count [`INFLATED_COST_FACTOR`] times).
//!
//! Invariants: deterministic (no randomness, no clocks, no I/O); every query is total: a
//! point outside the map, inside an obstacle or cut off from the goal gives `None`, never a
//! panic; grids are capped at [`MAX_CELLS`] cells whatever the map says.

use crate::collision::{contains, point_segment_distance};
use crate::geom::{Point, VehicleParams};
use crate::map::Map;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// How much more a step through an inflated cell costs than one through a free cell.
pub const INFLATED_COST_FACTOR: f64 = 3.0;

/// The most cells a grid may have; a larger map gets coarser cells.
pub const MAX_CELLS: usize = 250_000;

/// The 16 moves of the neighbourhood, as (dx, dy) in cells.
const MOVES: [(i64, i64); 16] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
    (2, 1),
    (2, -1),
    (-2, 1),
    (-2, -1),
    (1, 2),
    (1, -2),
    (-1, 2),
    (-1, -2),
];

/// What a grid cell is to the vehicle's centre.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    /// At least half the width plus the safety margin from everything.
    Free,
    /// Closer than half the width plus the margin to an obstacle or the boundary, but not
    /// closer than half the width: passable at a higher cost.
    Inflated,
    /// Inside an obstacle or closer than half the vehicle's width to one (or the boundary).
    Lethal,
}

/// A square-cell raster of a map, classified for one vehicle width and safety margin.
///
/// Cell `(i, j)` covers `[i·cell, (i+1)·cell) × [j·cell, (j+1)·cell)`; its centre is at
/// `((i + ½)·cell, (j + ½)·cell)`.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    cell: f64,
    cols: usize,
    rows: usize,
    cells: Vec<Cell>,
}

impl OccupancyGrid {
    /// Rasterises `map` with square cells of side `cell` (map units) for a vehicle of
    /// `half_width` with `margin`. A non-finite or non-positive `cell` falls back to 50; a
    /// map too large for [`MAX_CELLS`] gets coarser cells; a map with no finite positive
    /// extent gives an empty grid (every query then answers `None`).
    pub fn new(map: &Map, half_width: f64, margin: f64, cell: f64) -> OccupancyGrid {
        let (w, h) = (map.width, map.height);
        if !(w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0) {
            return OccupancyGrid {
                cell: 1.0,
                cols: 0,
                rows: 0,
                cells: vec![],
            };
        }
        let mut cell = if cell.is_finite() && cell > 0.0 {
            cell
        } else {
            50.0
        };
        let min_cell = (w * h / MAX_CELLS as f64).sqrt();
        if cell < min_cell {
            cell = min_cell * 1.000_001;
        }
        let cols = ((w / cell).ceil() as usize).clamp(1, MAX_CELLS);
        let rows = ((h / cell).ceil() as usize).clamp(1, MAX_CELLS / cols);
        let half_width = if half_width.is_finite() {
            half_width.max(0.0)
        } else {
            0.0
        };
        let margin = if margin.is_finite() {
            margin.max(0.0)
        } else {
            0.0
        };
        let reach = half_width + margin;
        // Per obstacle: polygon and bounding box, to skip far ones quickly.
        let solids: Vec<(&[Point], [f64; 4])> = map
            .obstacles
            .iter()
            .filter(|o| !o.polygon.is_empty())
            .map(|o| {
                let mut b = [
                    f64::INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY,
                ];
                for p in &o.polygon {
                    b[0] = b[0].min(p.x);
                    b[1] = b[1].min(p.y);
                    b[2] = b[2].max(p.x);
                    b[3] = b[3].max(p.y);
                }
                (o.polygon.as_slice(), b)
            })
            .collect();
        let mut cells = Vec::with_capacity(cols * rows);
        for j in 0..rows {
            for i in 0..cols {
                let p = Point::new((i as f64 + 0.5) * cell, (j as f64 + 0.5) * cell);
                let mut d = p.x.min(p.y).min(w - p.x).min(h - p.y);
                for (poly, b) in &solids {
                    let bx = (b[0] - p.x).max(p.x - b[2]).max(0.0);
                    let by = (b[1] - p.y).max(p.y - b[3]).max(0.0);
                    if bx.hypot(by) >= d.min(reach) {
                        continue;
                    }
                    if contains(poly, &p) {
                        d = 0.0;
                        break;
                    }
                    for k in 0..poly.len() {
                        let q = poly[(k + 1) % poly.len()];
                        d = d.min(point_segment_distance(&p, &poly[k], &q));
                    }
                }
                cells.push(if d < half_width || !d.is_finite() {
                    Cell::Lethal
                } else if d < reach {
                    Cell::Inflated
                } else {
                    Cell::Free
                });
            }
        }
        OccupancyGrid {
            cell,
            cols,
            rows,
            cells,
        }
    }

    /// Side of a cell, map units.
    pub fn cell_size(&self) -> f64 {
        self.cell
    }

    /// Number of columns (cells along +x).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Number of rows (cells along +y).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The cell at column `i`, row `j`; `None` outside the grid.
    pub fn get(&self, i: i64, j: i64) -> Option<Cell> {
        self.index(i, j).map(|k| self.cells[k])
    }

    /// The (column, row) of the cell containing `p`; `None` outside the grid or for a
    /// non-finite point.
    pub fn cell_of(&self, p: &Point) -> Option<(i64, i64)> {
        if !(p.x.is_finite() && p.y.is_finite()) || p.x < 0.0 || p.y < 0.0 {
            return None;
        }
        let (i, j) = ((p.x / self.cell) as i64, (p.y / self.cell) as i64);
        self.index(i, j).map(|_| (i, j))
    }

    /// The centre of cell `(i, j)`, map frame.
    pub fn centre(&self, i: i64, j: i64) -> Point {
        Point::new((i as f64 + 0.5) * self.cell, (j as f64 + 0.5) * self.cell)
    }

    /// True when every cell the segment `a`–`b` passes through is [`Cell::Free`], sampled
    /// every quarter cell (a coarse test, for routes, not for safety: a sliver of a cell
    /// between two samples may be missed).
    pub fn segment_is_free(&self, a: &Point, b: &Point) -> bool {
        let free = |p: &Point| {
            self.cell_of(p)
                .and_then(|(i, j)| self.get(i, j))
                .is_some_and(|c| c == Cell::Free)
        };
        if !(free(a) && free(b)) {
            return false;
        }
        // Both ends are in the grid, so the segment is no longer than its diagonal.
        let samples = ((*b - *a).norm() / (0.25 * self.cell)).ceil() as usize;
        (1..samples).all(|k| free(&(*a + (*b - *a) * (k as f64 / samples as f64))))
    }

    fn index(&self, i: i64, j: i64) -> Option<usize> {
        if i < 0 || j < 0 || i as usize >= self.cols || j as usize >= self.rows {
            None
        } else {
            Some(j as usize * self.cols + i as usize)
        }
    }

    /// Cost multiplier of entering a cell; `None` for a lethal one.
    fn factor(&self, k: usize) -> Option<f64> {
        match self.cells[k] {
            Cell::Free => Some(1.0),
            Cell::Inflated => Some(INFLATED_COST_FACTOR),
            Cell::Lethal => None,
        }
    }

    /// The cost of the move from `(i, j)` by `(dx, dy)`, `None` when it leaves the grid,
    /// enters a lethal cell or cuts a lethal corner.
    fn move_cost(&self, i: i64, j: i64, dx: i64, dy: i64) -> Option<(usize, f64)> {
        let from = self.index(i, j)?;
        let to = self.index(i + dx, j + dy)?;
        let fa = self.factor(from).unwrap_or(INFLATED_COST_FACTOR);
        let fb = self.factor(to)?;
        // Cells the straight move grazes must be passable too.
        let grazed: &[(i64, i64)] = match (dx.abs(), dy.abs()) {
            (1, 1) => &[(dx, 0), (0, dy)],
            (2, 1) => &[(dx.signum(), 0), (dx.signum(), dy)],
            (1, 2) => &[(0, dy.signum()), (dx, dy.signum())],
            _ => &[],
        };
        for (gx, gy) in grazed {
            let k = self.index(i + gx, j + gy)?;
            self.factor(k)?;
        }
        let len = ((dx * dx + dy * dy) as f64).sqrt() * self.cell;
        Some((to, len * 0.5 * (fa + fb)))
    }
}

/// A Dijkstra cost-to-go field over an [`OccupancyGrid`] towards one goal point.
#[derive(Debug, Clone, PartialEq)]
pub struct CostToGo {
    goal: Point,
    values: Vec<f64>,
}

/// A heap entry ordered by smallest cost first, ties by cell index (deterministic).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Entry {
    cost: f64,
    cell: usize,
}

impl Eq for Entry {}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .cost
            .total_cmp(&self.cost)
            .then_with(|| other.cell.cmp(&self.cell))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl CostToGo {
    /// The field towards `goal`: every non-lethal cell within a vehicle half-length
    /// (`seed_radius`, at least 1.5 cells) of the goal starts at its straight distance to
    /// the goal, and costs spread from there. A goal whose surroundings are all lethal (or
    /// outside the map) gives a field that is `None` everywhere.
    pub fn new(grid: &OccupancyGrid, goal: Point, seed_radius: f64) -> CostToGo {
        let mut values = vec![f64::INFINITY; grid.cells.len()];
        let mut heap = BinaryHeap::new();
        let r = if seed_radius.is_finite() {
            seed_radius.max(1.5 * grid.cell)
        } else {
            1.5 * grid.cell
        };
        if goal.x.is_finite() && goal.y.is_finite() && !grid.cells.is_empty() {
            let span = (r / grid.cell).ceil() as i64 + 1;
            let gi = (goal.x / grid.cell).floor() as i64;
            let gj = (goal.y / grid.cell).floor() as i64;
            for j in gj - span..=gj + span {
                for i in gi - span..=gi + span {
                    let Some(k) = grid.index(i, j) else { continue };
                    if grid.factor(k).is_none() {
                        continue;
                    }
                    let d = (grid.centre(i, j) - goal).norm();
                    if d <= r && d < values[k] {
                        values[k] = d;
                        heap.push(Entry { cost: d, cell: k });
                    }
                }
            }
        }
        while let Some(Entry { cost, cell }) = heap.pop() {
            if cost > values[cell] {
                continue;
            }
            let (i, j) = ((cell % grid.cols) as i64, (cell / grid.cols) as i64);
            for (dx, dy) in MOVES {
                if let Some((to, c)) = grid.move_cost(i, j, dx, dy) {
                    let next = cost + c;
                    if next < values[to] {
                        values[to] = next;
                        heap.push(Entry {
                            cost: next,
                            cell: to,
                        });
                    }
                }
            }
        }
        CostToGo { goal, values }
    }

    /// The goal point this field leads to.
    pub fn goal(&self) -> Point {
        self.goal
    }

    /// The cost to go from `p` (map frame): the smallest `field + straight distance` over
    /// the cells around `p` (within two cells, or further, up to `max(8 cells, 600)` map
    /// units, when `p` itself sits in a lethal cell, e.g. a vehicle parked tight against a
    /// curb). `None` outside the map or where the goal cannot be reached.
    pub fn at(&self, grid: &OccupancyGrid, p: &Point) -> Option<f64> {
        let (ci, cj) = grid.cell_of(p)?;
        let near = self.best_around(grid, p, ci, cj, NEAR_SPAN);
        if near.is_some() {
            return near.map(|(v, _)| v);
        }
        self.best_around(grid, p, ci, cj, far_span(grid))
            .map(|(v, _)| v)
    }

    fn best_around(
        &self,
        grid: &OccupancyGrid,
        p: &Point,
        ci: i64,
        cj: i64,
        span: i64,
    ) -> Option<(f64, usize)> {
        self.best_of(neighbourhood(grid, p, ci, cj, span))
    }

    /// The cell of `near` (cells with their distances) with the least value plus distance,
    /// and that sum; the first of equals, in `near`'s order.
    fn best_of(&self, near: impl IntoIterator<Item = (usize, f64)>) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for (k, distance) in near {
            let v = self.values[k];
            if !v.is_finite() {
                continue;
            }
            let total = v + distance;
            if best.is_none_or(|(b, _)| total < b) {
                best = Some((total, k));
            }
        }
        best
    }

    /// A shortest grid route from `from` to the goal: `from`, then cell centres following
    /// the field downhill, then the goal point. `None` where [`CostToGo::at`] is `None`.
    pub fn route(&self, grid: &OccupancyGrid, from: &Point) -> Option<Vec<Point>> {
        let (ci, cj) = grid.cell_of(from)?;
        let far = far_span(grid);
        let (_, mut k) = self
            .best_around(grid, from, ci, cj, 1)
            .or_else(|| self.best_around(grid, from, ci, cj, far))?;
        let mut out = vec![*from];
        for _ in 0..grid.cells.len() {
            let (i, j) = ((k % grid.cols) as i64, (k / grid.cols) as i64);
            out.push(grid.centre(i, j));
            let here = self.values[k];
            let mut next: Option<(f64, usize)> = None;
            for (dx, dy) in MOVES {
                if let Some((to, c)) = grid.move_cost(i, j, dx, dy) {
                    let v = self.values[to];
                    if v + c <= here + 1e-9 && v < here && next.is_none_or(|(b, _)| v + c < b) {
                        next = Some((v + c, to));
                    }
                }
            }
            match next {
                Some((_, to)) => k = to,
                None => break,
            }
        }
        out.push(self.goal);
        Some(out)
    }
}

/// How far (cells) [`CostToGo::at`] looks round a point first.
const NEAR_SPAN: i64 = 2;

/// How far (cells) [`CostToGo::at`] looks when nothing near is reachable: 600 map units,
/// at least 8 cells.
fn far_span(grid: &OccupancyGrid) -> i64 {
    ((600.0 / grid.cell).ceil() as i64).max(8)
}

/// The grid cells within `span` cells of a point's cell, row by row, each with its centre's
/// distance from the point: the same for every field on the grid, so a lookup into many
/// fields from one point can measure them once.
fn neighbourhood<'g>(
    grid: &'g OccupancyGrid,
    p: &'g Point,
    ci: i64,
    cj: i64,
    span: i64,
) -> impl Iterator<Item = (usize, f64)> + 'g {
    (cj - span..=cj + span).flat_map(move |j| {
        (ci - span..=ci + span).filter_map(move |i| {
            grid.index(i, j)
                .map(|k| (k, (grid.centre(i, j) - p).norm()))
        })
    })
}

/// The cost-to-go of a map towards every one of its places, for one vehicle type. Build it
/// once per map and vehicle (a few milliseconds for the parking lot) and share it.
#[derive(Debug, Clone, PartialEq)]
pub struct CostMap {
    grid: OccupancyGrid,
    /// One field per place, in [`Map::places`] order, with the place's name.
    fields: Vec<(String, CostToGo)>,
    /// How far round its goal every field is seeded: half the vehicle's length.
    seed_radius: f64,
}

impl CostMap {
    /// The grid and one field per place, with cells of a quarter of the vehicle's width
    /// (at least 10 map units; coarser for very large maps).
    pub fn new(map: &Map, vehicle: &VehicleParams) -> CostMap {
        let cell = (vehicle.footprint.width / 4.0).max(10.0);
        CostMap::with_cell(map, vehicle, cell)
    }

    /// As [`CostMap::new`] with an explicit cell size, map units.
    pub fn with_cell(map: &Map, vehicle: &VehicleParams, cell: f64) -> CostMap {
        let half_width = 0.5 * vehicle.footprint.width;
        let grid = OccupancyGrid::new(map, half_width, vehicle.safety_margin, cell);
        let seed_radius = 0.5 * vehicle.footprint.length;
        let fields = map
            .places
            .iter()
            .map(|p| {
                (
                    p.name.clone(),
                    CostToGo::new(&grid, p.pose.point(), seed_radius),
                )
            })
            .collect();
        CostMap {
            grid,
            fields,
            seed_radius,
        }
    }

    /// The occupancy grid the fields were computed on.
    pub fn grid(&self) -> &OccupancyGrid {
        &self.grid
    }

    /// Number of places (fields), in the map's place order.
    pub fn place_count(&self) -> usize {
        self.fields.len()
    }

    /// The name of place `index`.
    pub fn place_name(&self, index: usize) -> Option<&str> {
        self.fields.get(index).map(|(n, _)| n.as_str())
    }

    /// The index of the place called `name`.
    pub fn place_index(&self, name: &str) -> Option<usize> {
        self.fields.iter().position(|(n, _)| n == name)
    }

    /// The field towards place `index`.
    pub fn field(&self, index: usize) -> Option<&CostToGo> {
        self.fields.get(index).map(|(_, f)| f)
    }

    /// Cost to drive from `p` to place `index` (see [`CostToGo::at`]).
    pub fn cost_to_place(&self, index: usize, p: &Point) -> Option<f64> {
        self.field(index)?.at(&self.grid, p)
    }

    /// Cost to drive from `p` to every place, in place order: the same as
    /// [`CostMap::cost_to_place`] for each, for a fraction of the work (the cells round `p`
    /// are measured once for all the fields).
    pub fn costs_to_places(&self, p: &Point) -> Vec<Option<f64>> {
        let Some((ci, cj)) = self.grid.cell_of(p) else {
            return vec![None; self.fields.len()];
        };
        let near: Vec<(usize, f64)> = neighbourhood(&self.grid, p, ci, cj, NEAR_SPAN).collect();
        let mut far: Option<Vec<(usize, f64)>> = None;
        self.fields
            .iter()
            .map(|(_, field)| {
                field
                    .best_of(near.iter().copied())
                    .map(|(v, _)| v)
                    .or_else(|| {
                        let far = far.get_or_insert_with(|| {
                            neighbourhood(&self.grid, p, ci, cj, far_span(&self.grid)).collect()
                        });
                        field.best_of(far.iter().copied()).map(|(v, _)| v)
                    })
            })
            .collect()
    }

    /// A shortest grid route from `from` to place `index` (see [`CostToGo::route`]).
    pub fn route_to_place(&self, index: usize, from: &Point) -> Option<Vec<Point>> {
        self.field(index)?.route(&self.grid, from)
    }

    /// The field towards an arbitrary point (not cached: one Dijkstra over the grid).
    pub fn field_to(&self, goal: Point, seed_radius: f64) -> CostToGo {
        CostToGo::new(&self.grid, goal, seed_radius)
    }

    /// A route from `from` to an arbitrary point `goal`: the straight segment when every
    /// cell along it is free (no route is shorter, and no field need be built), else the
    /// route down a field to `goal` seeded as the places' fields are. `None` when `goal`
    /// cannot be reached from `from`.
    pub fn route_to_point(&self, from: &Point, goal: Point) -> Option<Vec<Point>> {
        if self.grid.segment_is_free(from, &goal) {
            return Some(vec![*from, goal]);
        }
        self.field_to(goal, self.seed_radius)
            .route(&self.grid, from)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::Pose;
    use crate::map::{Obstacle, ObstacleKind, Place, PlaceKind};

    fn rect(x: f64, y: f64, w: f64, h: f64) -> Vec<Point> {
        vec![
            Point::new(x, y),
            Point::new(x + w, y),
            Point::new(x + w, y + h),
            Point::new(x, y + h),
        ]
    }

    fn wall_map() -> Map {
        // A wall down the middle with a gap at the bottom.
        Map {
            name: "wall".into(),
            width: 2000.0,
            height: 1000.0,
            units_per_meter: 100.0,
            obstacles: vec![Obstacle {
                name: "wall".into(),
                kind: ObstacleKind::Fence,
                polygon: rect(950.0, 0.0, 100.0, 600.0),
            }],
            places: vec![
                Place {
                    name: "L".into(),
                    kind: PlaceKind::Parking,
                    pose: Pose::new(400.0, 300.0, 0.0),
                },
                Place {
                    name: "R".into(),
                    kind: PlaceKind::Exit,
                    pose: Pose::new(1600.0, 300.0, 0.0),
                },
            ],
        }
    }

    #[test]
    fn a_route_to_a_point_is_straight_only_where_the_way_is_free() {
        let m = wall_map();
        let cm = CostMap::new(&m, &VehicleParams::default());
        let (a, b) = (Point::new(300.0, 300.0), Point::new(700.0, 500.0));
        assert_eq!(cm.route_to_point(&a, b), Some(vec![a, b]));
        // Across the wall: the field's route, round the gap at the bottom.
        let c = Point::new(1700.0, 300.0);
        assert!(!cm.grid().segment_is_free(&a, &c));
        let r = cm.route_to_point(&a, c).expect("a route round the wall");
        let seed = 0.5 * VehicleParams::default().footprint.length;
        let field = cm.field_to(c, seed).route(cm.grid(), &a);
        assert_eq!(Some(r.clone()), field);
        assert!(r.len() > 2 && r.iter().any(|p| p.y > 700.0), "{r:?}");
        let nowhere = Point::new(f64::NAN, 0.0);
        assert!(!cm.grid().segment_is_free(&a, &nowhere));
    }

    #[test]
    fn costs_go_around_the_wall() {
        let map = wall_map();
        let cm = CostMap::new(&map, &VehicleParams::default());
        let r = cm.place_index("R").unwrap_or(9);
        let c = cm
            .cost_to_place(r, &Point::new(400.0, 300.0))
            .unwrap_or(f64::NAN);
        // Straight line is 1200; around the gap (bottom of wall at 600, +half width) it is
        // roughly 2 × hypot(600, 450) ≈ 1500.
        assert!(c > 1400.0 && c < 1700.0, "{c}");
        let near = cm
            .cost_to_place(r, &Point::new(1500.0, 300.0))
            .unwrap_or(f64::NAN);
        assert!(near < 150.0, "{near}");
    }

    #[test]
    fn route_descends_to_goal() {
        let map = wall_map();
        let cm = CostMap::new(&map, &VehicleParams::default());
        let route = cm
            .route_to_place(1, &Point::new(400.0, 300.0))
            .unwrap_or_default();
        assert!(route.len() > 10);
        let last = route[route.len() - 1];
        assert!((last - Point::new(1600.0, 300.0)).norm() < 1e-9);
        // The route passes below the wall.
        assert!(route
            .iter()
            .any(|p| p.y > 700.0 && (p.x - 1000.0).abs() < 100.0));
        // Costs decrease along the route.
        let f = cm.field(1).cloned();
        let f = f.unwrap_or_else(|| CostToGo::new(cm.grid(), Point::origin(), 0.0));
        let costs: Vec<f64> = route[1..route.len() - 1]
            .iter()
            .filter_map(|p| f.at(cm.grid(), p))
            .collect();
        for w in costs.windows(2) {
            assert!(w[1] <= w[0] + cm.grid().cell_size(), "{w:?}");
        }
    }

    #[test]
    fn hostile_inputs_give_none() {
        let map = wall_map();
        let cm = CostMap::new(&map, &VehicleParams::default());
        assert_eq!(cm.cost_to_place(0, &Point::new(f64::NAN, 3.0)), None);
        assert_eq!(cm.cost_to_place(0, &Point::new(-5.0, 3.0)), None);
        assert_eq!(cm.cost_to_place(0, &Point::new(1e300, 3.0)), None);
        assert_eq!(cm.cost_to_place(7, &Point::new(100.0, 100.0)), None);
        // Inside the wall: the nearest reachable cell answers.
        assert!(cm.cost_to_place(0, &Point::new(1000.0, 100.0)).is_some());
        let mut bad = map.clone();
        bad.width = f64::NAN;
        let cm = CostMap::new(&bad, &VehicleParams::default());
        assert_eq!(cm.cost_to_place(0, &Point::new(10.0, 10.0)), None);
        assert_eq!(cm.route_to_place(0, &Point::new(10.0, 10.0)), None);
        let mut huge = map;
        huge.width = 1e9;
        huge.height = 1e9;
        let cm = CostMap::new(&huge, &VehicleParams::default());
        assert!(cm.grid().cols() * cm.grid().rows() <= MAX_CELLS);
    }

    proptest::proptest! {
        /// The lookup into every field at once answers, place by place, what the lookup
        /// into one field answers: anywhere on the map, inside the wall (where the search
        /// goes wide), and off it.
        #[test]
        fn costs_to_every_place_are_the_costs_to_each(
            x in -200.0..2200.0f64,
            y in -200.0..1200.0f64,
        ) {
            use std::sync::OnceLock;
            static CM: OnceLock<CostMap> = OnceLock::new();
            let cm = CM.get_or_init(|| CostMap::new(&wall_map(), &VehicleParams::default()));
            let p = Point::new(x, y);
            let each: Vec<Option<f64>> =
                (0..cm.place_count()).map(|i| cm.cost_to_place(i, &p)).collect();
            proptest::prop_assert_eq!(cm.costs_to_places(&p), each);
        }
    }
}
