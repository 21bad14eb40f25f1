//! Test fixture shared by the `rrt_*` tests and the RRT bench (included with `#[path]`): an
//! inline parking lot like the shipped one, built as a [`Map`] directly.
//!
//! 4000 × 3000 (centimetres), fenced; a row of spots along the north fence; two blocks in the
//! middle (a curb island with a row of spots on each side); aisles 650 wide between and
//! around everything. Parked cars fill some spots; the free ones are the places.
#![allow(dead_code)]

use cape_planner::geom::{Point, Pose};
use cape_planner::map::{Map, Obstacle, ObstacleKind, Place, PlaceKind};

/// The corners of an axis-aligned rectangle (x, y top-left, w, h).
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
        name: name.into(),
        kind,
        polygon,
    }
}

/// A parked car (450 × 200) standing along y at (x, y).
fn parked(name: &str, x: f64, y: f64) -> Obstacle {
    obstacle(
        name,
        ObstacleKind::ParkedCar,
        rect(x - 100.0, y - 225.0, 200.0, 450.0),
    )
}

fn place(name: &str, kind: PlaceKind, x: f64, y: f64, theta: f64) -> Place {
    Place {
        name: name.into(),
        kind,
        pose: Pose::new(x, y, theta),
    }
}

/// The inline parking lot.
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
            "fence_east",
            ObstacleKind::Fence,
            rect(3960.0, 40.0, 40.0, 1100.0),
        ),
        obstacle(
            "fence_east_2",
            ObstacleKind::Fence,
            rect(3960.0, 1900.0, 40.0, 1060.0),
        ),
        obstacle(
            "island_1",
            ObstacleKind::Curb,
            rect(690.0, 1700.0, 985.0, 80.0),
        ),
        obstacle(
            "island_2",
            ObstacleKind::Curb,
            rect(2325.0, 1700.0, 985.0, 80.0),
        ),
    ];
    // North row: spots every 300 from x = 400, centre y = 300.
    let north_taken = [1, 2, 4, 5, 7, 8, 10];
    for (n, i) in north_taken.iter().enumerate() {
        obstacles.push(parked(
            &format!("car_n{}", n + 1),
            400.0 + 300.0 * *i as f64,
            300.0,
        ));
    }
    // Block spots: x centres per block, y 1440 above the island and 2040 below.
    let block_x = [[854.0, 1182.0, 1511.0], [2489.0, 2818.0, 3146.0]];
    // (block, column, upper row?) taken.
    let taken = [
        (0, 0, true),
        (0, 2, true),
        (0, 0, false),
        (0, 2, false),
        (1, 0, true),
        (1, 2, true),
        (1, 1, false),
    ];
    for (n, (b, c, up)) in taken.iter().enumerate() {
        let y = if *up { 1440.0 } else { 2040.0 };
        obstacles.push(parked(&format!("car_b{}", n + 1), block_x[*b][*c], y));
    }
    let places = vec![
        place("1", PlaceKind::Parking, 400.0, 300.0, 90.0),
        place("2", PlaceKind::Parking, 1300.0, 300.0, 90.0),
        place("3", PlaceKind::Parking, 2200.0, 300.0, -90.0),
        place("4", PlaceKind::Parking, 3100.0, 300.0, 90.0),
        place("5", PlaceKind::Parking, 3700.0, 300.0, 90.0),
        place("6", PlaceKind::Parking, 1182.0, 1440.0, -90.0),
        place("7", PlaceKind::Parking, 2818.0, 1440.0, 90.0),
        place("8", PlaceKind::Exit, 3700.0, 1520.0, 0.0),
        place("9", PlaceKind::Parking, 1182.0, 2040.0, 90.0),
        place("A", PlaceKind::Charging, 2489.0, 2040.0, -90.0),
        place("B", PlaceKind::Charging, 3146.0, 2040.0, 90.0),
        place("C", PlaceKind::Charging, 300.0, 2600.0, 0.0),
    ];
    Map {
        name: "parking_lot".into(),
        width: 4000.0,
        height: 3000.0,
        units_per_meter: 100.0,
        obstacles,
        places,
    }
}

/// The pose of a place of the fixture (panics on a typo, in tests only).
pub fn spot(map: &Map, name: &str) -> Pose {
    map.place(name)
        .map(|p| p.pose)
        .unwrap_or_else(|| panic!("no place {name}"))
}
