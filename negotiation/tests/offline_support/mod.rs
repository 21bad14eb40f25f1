//! Shared fixtures of the offline backend's integration tests: a parking lot shaped like the
//! design's (spots `1`-`9` and `A`-`C`, spot `8` the exit), built in code so the tests do not
//! depend on the map loader.
#![allow(dead_code)]

use cape_planner::geom::{Point, Pose};
use cape_planner::map::{Map, Obstacle, ObstacleKind, Place, PlaceKind};

/// An axis-aligned rectangle `[x, y, w, h]` as a polygon.
pub fn rect(x: f64, y: f64, w: f64, h: f64) -> Vec<Point> {
    vec![
        Point::new(x, y),
        Point::new(x + w, y),
        Point::new(x + w, y + h),
        Point::new(x, y + h),
    ]
}

fn obstacle(name: &str, kind: ObstacleKind, polygon: Vec<Point>) -> Obstacle {
    Obstacle {
        name: name.to_string(),
        kind,
        polygon,
    }
}

fn place(name: &str, kind: PlaceKind, x: f64, y: f64, theta: f64) -> Place {
    Place {
        name: name.to_string(),
        kind,
        pose: Pose::new(x, y, theta),
    }
}

/// A 4000 × 3000 parking lot: six spots along the top (`1`-`6`, nose up), five along the
/// bottom (`7`, `9`, and the charging spots `A`-`C`, nose down), a central island, aisles
/// above and below it, and the exit `8` through a gap in the east fence.
pub fn parking_lot() -> Map {
    let mut obstacles = vec![
        obstacle(
            "fence_north",
            ObstacleKind::Fence,
            rect(0.0, 0.0, 4000.0, 40.0),
        ),
        obstacle(
            "fence_south",
            ObstacleKind::Fence,
            rect(0.0, 2960.0, 4000.0, 40.0),
        ),
        obstacle(
            "fence_west",
            ObstacleKind::Fence,
            rect(0.0, 40.0, 40.0, 2920.0),
        ),
        obstacle(
            "fence_east_1",
            ObstacleKind::Fence,
            rect(3960.0, 40.0, 40.0, 1260.0),
        ),
        obstacle(
            "fence_east_2",
            ObstacleKind::Fence,
            rect(3960.0, 1700.0, 40.0, 1260.0),
        ),
        obstacle(
            "island",
            ObstacleKind::Island,
            rect(800.0, 1250.0, 2400.0, 500.0),
        ),
    ];
    for k in 0..7 {
        let x = 250.0 + 500.0 * k as f64;
        obstacles.push(obstacle(
            &format!("curb_top_{k}"),
            ObstacleKind::Curb,
            rect(x - 10.0, 40.0, 20.0, 460.0),
        ));
    }
    for k in 0..6 {
        let x = 500.0 + 500.0 * k as f64;
        obstacles.push(obstacle(
            &format!("curb_bottom_{k}"),
            ObstacleKind::Curb,
            rect(x - 10.0, 2500.0, 20.0, 460.0),
        ));
    }
    let mut places = vec![];
    for (i, name) in ["1", "2", "3", "4", "5", "6"].iter().enumerate() {
        places.push(place(
            name,
            PlaceKind::Parking,
            500.0 + 500.0 * i as f64,
            330.0,
            -90.0,
        ));
    }
    for (i, (name, kind)) in [
        ("7", PlaceKind::Parking),
        ("9", PlaceKind::Parking),
        ("A", PlaceKind::Charging),
        ("B", PlaceKind::Charging),
        ("C", PlaceKind::Charging),
    ]
    .iter()
    .enumerate()
    {
        places.push(place(name, *kind, 750.0 + 500.0 * i as f64, 2670.0, 90.0));
    }
    places.push(place("8", PlaceKind::Exit, 3700.0, 1500.0, 0.0));
    Map {
        name: "parking_lot_fixture".to_string(),
        width: 4000.0,
        height: 3000.0,
        units_per_meter: 100.0,
        obstacles,
        places,
    }
}

/// Resamples a polyline into poses `step` apart (the last one at the end), each facing the
/// direction of travel, starting at `points[0]` facing `initial_theta`.
pub fn resample(points: &[Point], step: f64, initial_theta: f64) -> Vec<Pose> {
    let mut out = vec![];
    let Some(first) = points.first() else {
        return out;
    };
    out.push(Pose::new(first.x, first.y, initial_theta));
    let mut carry = 0.0;
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let seg = (b - a).norm();
        if seg < 1e-9 {
            continue;
        }
        let theta = (b.y - a.y).atan2(b.x - a.x).to_degrees();
        let mut s = step - carry;
        while s <= seg {
            let p = a + (b - a) * (s / seg);
            out.push(Pose::new(p.x, p.y, theta));
            s += step;
        }
        carry = seg - (s - step);
    }
    if let (Some(end), Some(prev)) = (points.last(), out.last()) {
        if (end - prev.point()).norm() > 1e-6 {
            let theta = (end.y - prev.y).atan2(end.x - prev.x).to_degrees();
            out.push(Pose::new(end.x, end.y, theta));
        }
    }
    out
}

/// A straight run of waypoints from `a` to `b`, `step` apart (the last one exactly at `b`),
/// each facing the direction of travel; joined runs make a polyline path.
pub fn polyline(points: &[(f64, f64)], step: f64) -> Vec<Pose> {
    let pts: Vec<Point> = points.iter().map(|(x, y)| Point::new(*x, *y)).collect();
    let theta = match (pts.first(), pts.get(1)) {
        (Some(a), Some(b)) => (b.y - a.y).atan2(b.x - a.x).to_degrees(),
        _ => 0.0,
    };
    let mut out = vec![];
    for (k, w) in pts.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let th = (b.y - a.y).atan2(b.x - a.x).to_degrees();
        let n = ((b - a).norm() / step).ceil().max(1.0) as usize;
        if k == 0 {
            out.push(Pose::new(a.x, a.y, theta));
        }
        for i in 1..=n {
            let p = a + (b - a) * (i as f64 / n as f64);
            out.push(Pose::new(p.x, p.y, th));
        }
    }
    out
}

/// A map `width` × `height` with the given rectangles as curbs and the given places.
pub fn open_map(
    width: f64,
    height: f64,
    rects: &[(&str, [f64; 4])],
    places: &[(&str, PlaceKind, [f64; 3])],
) -> Map {
    Map {
        name: "test".to_string(),
        width,
        height,
        units_per_meter: 100.0,
        obstacles: rects
            .iter()
            .map(|(n, [x, y, w, h])| obstacle(n, ObstacleKind::Curb, rect(*x, *y, *w, *h)))
            .collect(),
        places: places
            .iter()
            .map(|(n, k, [x, y, t])| place(n, *k, *x, *y, *t))
            .collect(),
    }
}

/// A DSL program read independently of the synthesizer: the selected index, the waits and
/// the translations. Only the canonical forms the offline synthesizer writes are accepted.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Program {
    pub selected: usize,
    pub waits: Vec<(usize, usize)>,
    pub moves: Vec<(usize, f64, f64)>,
}

pub fn read_program(text: &str, agent: &str) -> Program {
    let mut p = Program::default();
    let quoted = format!("\"{agent}\"");
    for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
        let open = line.find('(').expect("call");
        let name = &line[..open];
        let args: Vec<&str> = line[open + 1..line.len() - 1]
            .split(',')
            .map(str::trim)
            .collect();
        assert_eq!(*args.last().expect("agent"), quoted.as_str(), "{line}");
        match name {
            "select_path" => p.selected = args[0].parse().expect("index"),
            "wait" => p
                .waits
                .push((args[0].parse().expect("step"), args[1].parse().expect("t"))),
            "modify_translation" => p.moves.push((
                args[0].parse().expect("step"),
                args[1].parse().expect("dx"),
                args[2].parse().expect("dy"),
            )),
            other => panic!("unexpected operation {other} in {line}"),
        }
    }
    p
}

/// The timeline of a program on its candidates (DSL §5 semantics: original step indexing,
/// moved waypoints keep θ, over-long segments next to a moved waypoint split evenly).
pub fn execute(program: &Program, candidates: &[Vec<Pose>], max_step: f64) -> Vec<Pose> {
    let mut path = candidates[program.selected].clone();
    let moved: Vec<usize> = program.moves.iter().map(|m| m.0).collect();
    for (s, dx, dy) in &program.moves {
        path[*s].x += dx;
        path[*s].y += dy;
    }
    let mut out = vec![];
    for k in 0..path.len() {
        if k > 0 {
            let (a, b) = (path[k - 1], path[k]);
            let n = if moved.contains(&k) || moved.contains(&(k - 1)) {
                ((a.distance(&b) / max_step) - 1e-9).ceil().max(1.0) as usize
            } else {
                1
            };
            for i in 1..n {
                out.push(a.lerp(&b, i as f64 / n as f64));
            }
        }
        out.push(path[k]);
        for (s, t) in &program.waits {
            if *s == k {
                for _ in 0..*t {
                    out.push(path[k]);
                }
            }
        }
    }
    out
}

/// The smallest gap between two vehicles executing their timelines together (each staying
/// at its last pose once done).
pub fn joint_min_gap(a: &[Pose], b: &[Pose], fp: &cape_planner::geom::Footprint) -> f64 {
    joint_min_gap_leaving(a, false, b, false, fp)
}

/// As [`joint_min_gap`]; a vehicle marked as leaving is gone once its timeline ends (it
/// reached the exit).
pub fn joint_min_gap_leaving(
    a: &[Pose],
    a_leaves: bool,
    b: &[Pose],
    b_leaves: bool,
    fp: &cape_planner::geom::Footprint,
) -> f64 {
    let n = a.len().max(b.len());
    let at = |t: &[Pose], k: usize| t[k.min(t.len() - 1)];
    let mut best = f64::INFINITY;
    for k in 1..n {
        if (a_leaves && k >= a.len()) || (b_leaves && k >= b.len()) {
            continue;
        }
        let g = cape_planner::collision::step_separation(
            fp,
            &at(a, k - 1),
            &at(a, k),
            fp,
            &at(b, k - 1),
            &at(b, k),
        );
        best = best.min(g);
    }
    best
}
