//! Verifier benchmarks: a 10-line program against 2 peers in the parking lot.
//!
//! The map is `fleet_configs/maps/parking_lot.toml`; if it cannot be loaded, an inline copy
//! of its geometry (the fences, corner islands, row-end curbs and the 13 parked cars) is
//! used instead. Target: median ≤ 100 µs for `verify/10_lines_2_peers`.

#![allow(missing_docs)] // criterion_group! generates an undocumented function.

use cape_planner::collision::World;
use cape_planner::dsl::{parse, Limits};
use cape_planner::geom::{Path, Point, Pose, VehicleParams};
use cape_planner::map::{Map, Obstacle, ObstacleKind};
use cape_planner::verify::{verify, PeerPath, VerifyOptions};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn rect(x: f64, y: f64, w: f64, h: f64) -> Vec<Point> {
    vec![
        Point::new(x, y),
        Point::new(x + w, y),
        Point::new(x + w, y + h),
        Point::new(x, y + h),
    ]
}

fn poly(pts: &[(f64, f64)]) -> Vec<Point> {
    pts.iter().map(|&(x, y)| Point::new(x, y)).collect()
}

/// The shipped parking lot, or the inline copy when it cannot be loaded.
fn parking_lot() -> Map {
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fleet_configs/maps/parking_lot.toml"
    );
    match Map::load(file) {
        Ok(map) => map,
        Err(e) => {
            eprintln!("{e}; using the inline parking lot");
            inline_parking_lot()
        }
    }
}

/// The parking lot, 4000 × 3000 cm, as `fleet_configs/maps/parking_lot.toml` describes it.
fn inline_parking_lot() -> Map {
    use ObstacleKind::*;
    let mut obstacles = vec![
        ("fence_north", Fence, rect(0.0, 0.0, 4000.0, 30.0)),
        ("fence_south", Fence, rect(0.0, 2970.0, 4000.0, 30.0)),
        ("fence_west", Fence, rect(0.0, 30.0, 30.0, 2940.0)),
        ("fence_east", Fence, rect(3970.0, 30.0, 30.0, 2310.0)),
        (
            "island_nw",
            Island,
            poly(&[
                (30.0, 30.0),
                (680.0, 30.0),
                (680.0, 590.0),
                (230.0, 590.0),
                (30.0, 390.0),
            ]),
        ),
        (
            "island_ne",
            Island,
            poly(&[
                (3320.0, 30.0),
                (3970.0, 30.0),
                (3970.0, 390.0),
                (3770.0, 590.0),
                (3320.0, 590.0),
            ]),
        ),
        ("curb_north_west", Curb, rect(680.0, 30.0, 40.0, 560.0)),
        ("curb_north_east", Curb, rect(3280.0, 30.0, 40.0, 560.0)),
        ("curb_middle_west", Curb, rect(680.0, 1220.0, 40.0, 1120.0)),
        ("curb_middle_east", Curb, rect(3280.0, 1220.0, 40.0, 1120.0)),
    ];
    let parked = [
        (1100.0, 85.0),
        (1740.0, 85.0),
        (2380.0, 85.0),
        (3020.0, 85.0),
        (780.0, 1275.0),
        (1420.0, 1275.0),
        (1740.0, 1275.0),
        (2060.0, 1275.0),
        (2700.0, 1275.0),
        (1100.0, 1835.0),
        (1740.0, 1835.0),
        (2380.0, 1835.0),
        (3020.0, 1835.0),
    ];
    let names: Vec<String> = (1..=parked.len())
        .map(|i| format!("parked_car_{i}"))
        .collect();
    for (name, &(x, y)) in names.iter().zip(&parked) {
        obstacles.push((name.as_str(), ParkedCar, rect(x, y, 200.0, 450.0)));
    }
    Map {
        name: "parking_lot".into(),
        width: 4000.0,
        height: 3000.0,
        units_per_meter: 100.0,
        obstacles: obstacles
            .into_iter()
            .map(|(name, kind, polygon)| Obstacle {
                name: name.to_string(),
                kind,
                polygon,
            })
            .collect(),
        places: vec![],
    }
}

/// Waypoints from `a` to `b` at most 150 apart, facing the direction of travel.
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

const PROGRAM: &str = r#"```python
select_path(0, "car_1")
wait(0, 4, "car_1")                         # let car_2 pull out first
modify_translation(3, 0, -40, "car_1")
modify_rotation(4, 5, "car_1")
insert_waypoint(6, 1880, 880, "car_1")
wait(8, 1, "car_1")
modify_translation(10, 20, 30, "car_1")
insert_waypoint(11, 2600, 930, 0, "car_1")
modify_translation(5, 0, -500, "car_1")     # into parked_car_2: rejected
wait(2, 500, "car_1")                       # beyond the cap: rejected by the parser
```"#;

fn bench(c: &mut Criterion) {
    let map = parking_lot();
    let world = World::new(&map, VehicleParams::default());
    let inline = World::new(&inline_parking_lot(), VehicleParams::default());
    // car_1 drives east along the north aisle (centre line y = 905).
    let candidates = vec![
        straight((900.0, 905.0), (3000.0, 905.0)),
        straight((900.0, 950.0), (3000.0, 950.0)),
    ];
    for c in &candidates {
        assert!(world.check_path(c).is_ok(), "bench candidate must be safe");
        assert!(inline.check_path(c).is_ok(), "bench candidate must be safe");
    }
    let fp = VehicleParams::default().footprint;
    // car_2 waits in spot 6, pulls out north into the aisle and turns east.
    let mut car_2 = vec![Pose::new(2480.0, 1500.0, -90.0); 6];
    car_2.extend(
        straight((2480.0, 1500.0), (2480.0, 1050.0))
            .into_iter()
            .skip(1),
    );
    car_2.extend(
        straight((2480.0, 1050.0), (3600.0, 905.0))
            .into_iter()
            .skip(1),
    );
    // car_3 drives west along the south aisle.
    let car_3 = straight((3500.0, 2655.0), (500.0, 2655.0));
    let peers = vec![
        PeerPath {
            id: "car_2".into(),
            footprint: fp,
            timeline: car_2,
        },
        PeerPath {
            id: "car_3".into(),
            footprint: fp,
            timeline: car_3,
        },
    ];
    let parsed = parse(PROGRAM, Limits::default());
    assert_eq!(
        parsed.program.lines.len() + parsed.rejections.len(),
        10,
        "ten program lines"
    );
    let report = verify(
        &world,
        &candidates,
        &parsed,
        "car_1",
        &peers,
        VerifyOptions::default(),
    );
    assert!(world.check_path(&report.timeline).is_ok());
    eprintln!("{report}");

    c.bench_function("verify/10_lines_2_peers", |b| {
        b.iter(|| {
            verify(
                black_box(&world),
                black_box(&candidates),
                black_box(&parsed),
                "car_1",
                black_box(&peers),
                VerifyOptions::default(),
            )
        })
    });
    c.bench_function("parse/10_lines", |b| {
        b.iter(|| parse(black_box(PROGRAM), Limits::default()))
    });
    c.bench_function("parse_and_verify/10_lines_2_peers", |b| {
        b.iter(|| {
            let p = parse(black_box(PROGRAM), Limits::default());
            verify(
                &world,
                &candidates,
                &p,
                "car_1",
                &peers,
                VerifyOptions::default(),
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
