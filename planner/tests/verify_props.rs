//! Property tests of the verifier: whatever the program says, the verified timeline of a safe
//! candidate is collision-free with obstacles and the boundary, physically timed, anchored at
//! the start and the goal, and never adds a peer conflict; and nothing panics.

use cape_planner::collision::World;
use cape_planner::dsl::{parse, Limits, LineStatus};
use cape_planner::geom::{Path, Point, Pose, VehicleParams};
use cape_planner::map::{Map, Obstacle, ObstacleKind};
use cape_planner::verify::{verify, PeerPath, VerifyOptions};
use proptest::prelude::*;

fn rect(x: f64, y: f64, w: f64, h: f64) -> Vec<Point> {
    vec![
        Point::new(x, y),
        Point::new(x + w, y),
        Point::new(x + w, y + h),
        Point::new(x, y + h),
    ]
}

/// 3000 × 1200: a building top middle, a pillar bottom middle, an L-shaped curb on the right.
fn world() -> World {
    let obstacle = |name: &str, kind, polygon| Obstacle {
        name: name.into(),
        kind,
        polygon,
    };
    let map = Map {
        name: "props".into(),
        width: 3000.0,
        height: 1200.0,
        units_per_meter: 100.0,
        obstacles: vec![
            obstacle(
                "building",
                ObstacleKind::Building,
                rect(1300.0, 0.0, 400.0, 300.0),
            ),
            obstacle(
                "pillar",
                ObstacleKind::Pillar,
                rect(1450.0, 1000.0, 100.0, 100.0),
            ),
            obstacle(
                "curb_l",
                ObstacleKind::Curb,
                vec![
                    Point::new(2300.0, 150.0),
                    Point::new(2400.0, 150.0),
                    Point::new(2400.0, 350.0),
                    Point::new(2600.0, 350.0),
                    Point::new(2600.0, 450.0),
                    Point::new(2300.0, 450.0),
                ],
            ),
        ],
        places: vec![],
    };
    World::new(&map, VehicleParams::default())
}

/// Straight line from a to b in steps of at most 150, facing the direction of travel.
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

fn candidates() -> Vec<Path> {
    let mut bend = straight((300.0, 650.0), (1900.0, 650.0));
    // Then down-right, turning on the way.
    bend.extend(
        straight((1900.0, 650.0), (2600.0, 850.0))
            .into_iter()
            .skip(1),
    );
    vec![
        straight((300.0, 600.0), (2700.0, 600.0)),
        straight((300.0, 800.0), (2700.0, 800.0)),
        bend,
        vec![Pose::new(700.0, 600.0, 90.0)],
    ]
}

fn peers(shift: i64, park: (f64, f64)) -> Vec<PeerPath> {
    let fp = VehicleParams::default().footprint;
    let crossing: Vec<Pose> = (0..=14)
        .map(|i| Pose::new(1000.0, -200.0 + 120.0 * (i + shift) as f64, 90.0))
        .collect();
    vec![
        PeerPath {
            id: "car_2".into(),
            footprint: fp,
            timeline: crossing,
        },
        PeerPath {
            id: "car_3".into(),
            footprint: fp,
            timeline: vec![Pose::new(park.0, park.1, 0.0)],
        },
    ]
}

/// A number as a model might write it, or something worse.
fn num() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => (-400i64..=400).prop_map(|v| v.to_string()),
        3 => (-3000.0f64..3000.0).prop_map(|v| format!("{v:.1}")),
        1 => proptest::num::f64::ANY.prop_map(|v| format!("{v:e}")),
        1 => proptest::num::f64::ANY.prop_map(|v| format!("{v}")),
        1 => prop_oneof![
            Just("nan".to_string()),
            Just("-inf".to_string()),
            Just("1e308".to_string()),
            Just("1e999".to_string()),
            Just("-0".to_string()),
            Just("99999999999999999999".to_string()),
            Just("0.5".to_string()),
        ],
    ]
}

fn step() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => (0usize..=20).prop_map(|v| v.to_string()),
        1 => num(),
    ]
}

fn agent() -> impl Strategy<Value = String> {
    prop_oneof![
        8 => Just("\"car_1\"".to_string()),
        1 => Just("'car_1'".to_string()),
        1 => Just("car_1".to_string()),
        1 => Just("\"car_2\"".to_string()),
        1 => "\"[a-z_0-9 #()]{0,12}\"",
    ]
}

/// The edits a reasonable model writes: small moves near the lanes, short waits.
fn plausible() -> impl Strategy<Value = String> {
    let a = "\"car_1\"";
    prop_oneof![
        ((1usize..16), -80i64..=80, -80i64..=80)
            .prop_map(move |(s, x, y)| format!("modify_translation({s}, {x}, {y}, {a})")),
        ((1usize..16), -30i64..=30)
            .prop_map(move |(s, t)| format!("modify_rotation({s}, {t}, {a})")),
        ((0usize..16), 0usize..6).prop_map(move |(s, t)| format!("wait({s}, {t}, {a})")),
        ((0usize..15), 300i64..2700, 550i64..900)
            .prop_map(move |(s, x, y)| format!("insert_waypoint({s}, {x}, {y}, {a})")),
    ]
}

fn line() -> impl Strategy<Value = String> {
    prop_oneof![
        12 => plausible(),
        2 => ((0usize..6), agent()).prop_map(|(i, a)| format!("select_path({i}, {a})")),
        4 => (step(), num(), num(), agent())
            .prop_map(|(s, x, y, a)| format!("modify_translation({s}, {x}, {y}, {a})")),
        2 => (step(), num(), agent())
            .prop_map(|(s, t, a)| format!("modify_rotation({s}, {t}, {a})")),
        3 => (step(), (0usize..15).prop_map(|t| t.to_string()).boxed(), agent())
            .prop_map(|(s, t, a)| format!("wait({s}, {t}, {a})")),
        1 => (step(), num(), agent()).prop_map(|(s, t, a)| format!("wait({s}, {t}, {a})")),
        3 => (step(), (0.0f64..3000.0), (0.0f64..1200.0), agent())
            .prop_map(|(s, x, y, a)| format!("insert_waypoint({s}, {x:.0}, {y:.0}, {a})")),
        2 => (step(), num(), num(), num(), agent())
            .prop_map(|(s, x, y, t, a)| format!("insert_waypoint(step={s}, x={x}, y={y}, theta={t}, agent={a})")),
        1 => ".{0,60}",
        1 => "[a-z_]{1,20}\\([0-9, .\"a-z_=-]{0,40}\\)[; #a-z]{0,5}",
        1 => prop_oneof![
            Just("```python".to_string()),
            Just("```".to_string()),
            Just("# yield to car_2".to_string()),
            Just(String::new()),
            Just(format!("wait(1, 1, \"car_1\"){}", "x".repeat(300))),
            Just("wait(1, (2), \"car_1\")".to_string()),
            Just("wait(1, 2, \"car_1\"); select_path(2, \"car_1\")".to_string()),
            Just("insert_waypoint(3, 1500, 150, \"car_1\")".to_string()),
            Just("modify_translation(4, 0, -5000, \"car_1\")".to_string()),
            Just("wait(0, 100, \"car_1\")".to_string()),
            Just("ｗａｉｔ(1, 2, \"car_1\") ünïcödé".to_string()),
        ],
    ]
}

fn program_text() -> impl Strategy<Value = String> {
    proptest::collection::vec(line(), 0..24).prop_map(|l| l.join("\n"))
}

/// 128 cases unless `PROPTEST_CASES` asks for more (the geometry is slow in debug builds).
fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(128)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases()))]

    #[test]
    fn verified_timeline_is_safe(
        text in program_text(),
        shift in -6i64..6,
        park in (300.0f64..2700.0, 250.0f64..1000.0),
    ) {
        let w = world();
        let cands = candidates();
        for c in &cands {
            prop_assert!(w.check_path(c).is_ok(), "candidate not safe: {:?}", w.check_path(c));
        }
        let peers = peers(shift, park);
        let p = parse(&text, Limits::default());
        let v = verify(&w, &cands, &p, "car_1", &peers, VerifyOptions::default());
        let base = verify(&w, &cands, &parse(&format!("select_path({}, \"car_1\")", v.selected), Limits::default()), "car_1", &peers, VerifyOptions::default());

        // Hard constraints hold on every step.
        prop_assert!(w.check_path(&v.timeline).is_ok(), "{:?}\n{}\n{}", w.check_path(&v.timeline), text, v);
        prop_assert!(v.obstacle_violations.is_empty());
        // Physical timing and anchoring.
        let sel = &cands[v.selected];
        prop_assert_eq!(v.timeline.first(), sel.first());
        prop_assert_eq!(v.timeline.last(), sel.last());
        for s in v.timeline.windows(2) {
            prop_assert!(s[0].distance(&s[1]) <= 150.0 + 1e-6);
        }
        // No conflict with a peer the selected candidate did not already conflict with, and
        // none closer than the candidate's.
        for c in &v.unresolved_conflicts {
            let before = base.unresolved_conflicts.iter().filter(|b| b.peer == c.peer).map(|b| b.distance).fold(f64::INFINITY, f64::min);
            prop_assert!(before.is_finite(), "new conflict {:?}\n{}\n{}", c, text, v);
            prop_assert!(c.distance >= before - 1e-9, "{:?} closer than {}", c, before);
        }
        // Every non-blank line is reported, in order.
        let reported: Vec<usize> = v.lines.iter().map(|l| l.line).collect();
        let mut sorted = reported.clone();
        sorted.sort_unstable();
        prop_assert_eq!(&reported, &sorted);
        prop_assert!(v.lines.iter().all(|l| (l.status == LineStatus::Rejected) == l.reason.is_some()));
        // The report serialises and prints.
        prop_assert!(serde_json::to_string(&v).is_ok());
        prop_assert!(!v.to_string().is_empty());
    }

    /// `no_verify` never panics either, and still reports what it broke.
    #[test]
    fn no_verify_never_panics(text in program_text()) {
        let w = world();
        let p = parse(&text, Limits::default());
        let v = verify(&w, &candidates(), &p, "car_1", &peers(0, (500.0, 1000.0)), VerifyOptions { no_verify: true });
        prop_assert_eq!(w.check_path(&v.timeline).is_ok(), v.obstacle_violations.is_empty());
    }
}
