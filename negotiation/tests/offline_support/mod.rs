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
