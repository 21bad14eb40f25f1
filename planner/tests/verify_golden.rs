//! Golden test: the `cape-plan edit --json` object (design §12) for a fixed scene and program.
//!
//! The program touches every kind of outcome: fences, prose and comments, the selection, each
//! operation accepted, and rejections by the parser, the editor, an obstacle and a peer.
//! Regenerate the expected file with `UPDATE_GOLDEN=1 cargo test -p cape-planner --test
//! verify_golden` and review the diff.

use cape_planner::collision::World;
use cape_planner::dsl::{parse, Limits};
use cape_planner::geom::{Path, Point, Pose, VehicleParams};
use cape_planner::map::{Map, Obstacle, ObstacleKind};
use cape_planner::verify::{verify, PeerPath, Verified, VerifyOptions};

fn rect(x: f64, y: f64, w: f64, h: f64) -> Vec<Point> {
    vec![
        Point::new(x, y),
        Point::new(x + w, y),
        Point::new(x + w, y + h),
        Point::new(x, y + h),
    ]
}

fn world() -> World {
    let map = Map {
        name: "golden".into(),
        width: 3000.0,
        height: 1300.0,
        units_per_meter: 100.0,
        obstacles: vec![
            Obstacle {
                name: "fence_north".into(),
                kind: ObstacleKind::Fence,
                polygon: rect(0.0, 0.0, 3000.0, 30.0),
            },
            Obstacle {
                name: "parked_car_1".into(),
                kind: ObstacleKind::ParkedCar,
                polygon: rect(1400.0, 100.0, 200.0, 450.0),
            },
        ],
        places: vec![],
    };
    World::new(&map, VehicleParams::default())
}

fn straight(a: (f64, f64), b: (f64, f64)) -> Path {
    let d = (b.0 - a.0).hypot(b.1 - a.1);
    let n = (d / 150.0).ceil().max(1.0) as usize;
    let theta = (b.1 - a.1).atan2(b.0 - a.0).to_degrees();
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            Pose::new(a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t, theta)
        })
        .collect()
}

const PROGRAM: &str = r#"Here is my plan: yield to car_2, then pass the parked car.
```python
select_path(1, "car_1")
wait(0, 2, "car_1")                 # let car_2 clear the lane
modify_translation(3, 0, 40, agent='car_1');
modify_rotation(step=4, dtheta=-10, agent=car_1)
insert_waypoint(5, 1120, 900, "car_1")
insert_waypoint(5, 1200, 880, 0, "car_1")
select_path(0, "car_1")
wait(1, 1, "car_2")
modify_translation(10, 0, 0, "car_1")
insert_waypoint(10, 2300, 850, "car_1")
modify_translation(7, 0, -380, "car_1")
modify_translation(9, 0, 200, "car_1")
insert_waypoint(9, 2100, 850, "car_1")  # nose into car_3
wait(2, 2.5, "car_1")
teleport(3, "car_1")
```"#;

fn run() -> Verified {
    let w = world();
    let candidates = vec![
        straight((300.0, 700.0), (2700.0, 700.0)),
        straight((300.0, 850.0), (1800.0, 850.0)),
    ];
    for c in &candidates {
        assert!(w.check_path(c).is_ok());
    }
    let fp = VehicleParams::default().footprint;
    let peers = vec![
        // Drives east on the lane below, two steps ahead.
        PeerPath {
            id: "car_2".into(),
            footprint: fp,
            timeline: straight((600.0, 1120.0), (2400.0, 1120.0)),
        },
        // Parked across the far end of candidate 1's lane.
        PeerPath {
            id: "car_3".into(),
            footprint: fp,
            timeline: vec![Pose::new(2400.0, 850.0, 90.0)],
        },
        // Parked just below candidate 1's goal: a conflict no line can resolve.
        PeerPath {
            id: "car_4".into(),
            footprint: fp,
            timeline: vec![Pose::new(1900.0, 1100.0, 0.0)],
        },
    ];
    let parsed = parse(PROGRAM, Limits::default());
    verify(
        &w,
        &candidates,
        &parsed,
        "car_1",
        &peers,
        VerifyOptions::default(),
    )
}

#[test]
fn edit_report_json_matches_golden() {
    let v = run();
    let json = serde_json::to_string_pretty(&v).expect("serialise") + "\n";
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/edit_report.json");
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::create_dir_all(path.parent().expect("golden dir")).expect("mkdir");
        std::fs::write(&path, &json).expect("write golden");
    }
    let expected = std::fs::read_to_string(&path).expect("golden file (run with UPDATE_GOLDEN=1)");
    assert_eq!(json, expected, "report:\n{v}");
    // The design's field names, and a round trip.
    let value: serde_json::Value = serde_json::from_str(&json).expect("json");
    for key in ["lines", "selected", "timeline", "unresolved_conflicts"] {
        assert!(value.get(key).is_some(), "missing {key}");
    }
    let back: Verified = serde_json::from_str(&json).expect("deserialise");
    assert_eq!(back.lines, v.lines);
}
