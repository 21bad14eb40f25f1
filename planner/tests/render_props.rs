//! The renderer never panics: random scenes with non-finite, huge and degenerate values,
//! empty and one-point paths, odd labels. A valid map size always gives a picture; an
//! invalid one an error.

use cape_planner::geom::{Footprint, Pose};
use cape_planner::map::{ObstacleKind, PlaceKind};
use cape_planner::render::{
    render_pixmap, render_png, RenderMap, RenderObstacle, RenderOptions, RenderPlace, RenderScene,
    MAX_SIDE,
};
use proptest::prelude::*;

/// Any f64 a buggy caller might pass: ordinary values, edge values and non-finite ones.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -500.0..2500.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e300),
        1 => Just(-1e300),
        1 => Just(3e9),
        1 => Just(0.0),
        1 => Just(f64::MIN_POSITIVE),
    ]
}

fn pose() -> impl Strategy<Value = Pose> {
    (wild(), wild(), wild()).prop_map(|(x, y, theta)| Pose { x, y, theta })
}

fn path() -> impl Strategy<Value = Vec<Pose>> {
    prop::collection::vec(pose(), 0..12)
}

fn label() -> impl Strategy<Value = String> {
    prop_oneof![
        Just(String::new()),
        "[a-z_0-9]{1,12}",
        ".{0,20}",
        Just("x".repeat(500)),
    ]
}

fn kind() -> impl Strategy<Value = ObstacleKind> {
    prop_oneof![
        Just(ObstacleKind::Fence),
        Just(ObstacleKind::Curb),
        Just(ObstacleKind::ParkedCar),
        Just(ObstacleKind::Pillar),
        Just(ObstacleKind::Building),
        Just(ObstacleKind::Unreachable),
        Just(ObstacleKind::Island),
    ]
}

fn place_kind() -> impl Strategy<Value = PlaceKind> {
    prop_oneof![
        Just(PlaceKind::Parking),
        Just(PlaceKind::Charging),
        Just(PlaceKind::Exit)
    ]
}

fn scene() -> impl Strategy<Value = RenderScene> {
    let map = (
        prop_oneof![8 => 1.0..3000.0f64, 1 => wild()],
        prop_oneof![8 => 1.0..3000.0f64, 1 => wild()],
        wild(),
        prop::collection::vec(
            (
                label(),
                kind(),
                prop::collection::vec((wild(), wild()), 0..6),
            ),
            0..5,
        ),
        prop::collection::vec((label(), place_kind(), pose()), 0..4),
    )
        .prop_map(|(width, height, upm, obstacles, places)| RenderMap {
            name: "random".into(),
            width,
            height,
            units_per_meter: upm,
            obstacles: obstacles
                .into_iter()
                .map(|(name, kind, pts)| RenderObstacle {
                    name,
                    kind,
                    polygon: pts.into_iter().map(|(x, y)| [x, y]).collect(),
                })
                .collect(),
            places: places
                .into_iter()
                .map(|(name, kind, pose)| RenderPlace { name, kind, pose })
                .collect(),
        });
    (
        map,
        prop::option::of(label()),
        prop::collection::vec((label(), pose(), wild(), wild(), 0usize..40), 0..4),
        prop::collection::vec(path(), 0..4),
        prop::collection::vec((label(), path()), 0..3),
        prop::collection::vec((label(), pose(), label()), 0..3),
        prop::option::of((pose(), path(), pose())),
        prop::collection::vec((label(), path()), 0..2),
        prop::collection::vec((any::<u64>(), pose()), 0..3),
        (wild(), wild()),
    )
        .prop_map(
            |(map, title, vehicles, cands, preds, goals, traj, trails, colls, bay)| {
                let mut s = RenderScene {
                    title,
                    map,
                    bay: Footprint {
                        length: bay.0,
                        width: bay.1,
                    },
                    vehicles: Vec::new(),
                    candidates: cands,
                    predicted: Vec::new(),
                    goals: Vec::new(),
                    trajectory: None,
                    trails: Vec::new(),
                    collisions: Vec::new(),
                };
                for (id, pose, l, w, colour) in vehicles {
                    s = s.with_vehicle(
                        id.clone(),
                        pose,
                        Footprint {
                            length: l,
                            width: w,
                        },
                    );
                    if let Some(v) = s.vehicles.last_mut() {
                        v.colour = colour;
                    }
                }
                for (id, p) in preds {
                    s = s.with_predicted(id, p);
                }
                for (id, pose, l) in goals {
                    s = s.with_goal(id, pose, l);
                }
                if let Some((a, t, b)) = traj {
                    s = s.with_trajectory_view(a, t, b);
                }
                for (id, p) in trails {
                    s = s.with_trail(id, p);
                }
                for (step, pose) in colls {
                    s = s.with_collision(step, pose);
                }
                s
            },
        )
}

fn options() -> impl Strategy<Value = RenderOptions> {
    (
        prop_oneof![6 => 0.01..0.6f64, 1 => wild()],
        // Canvases stay small (debug builds draw slowly); the clamp at MAX_SIDE has its own test.
        prop_oneof![Just(640u32), 1u32..640],
        0u32..20,
        0usize..5,
        0usize..5,
        any::<(bool, bool, bool)>(),
    )
        .prop_map(
            |(
                scale,
                max_side,
                text_scale,
                waypoint_every,
                predicted_every,
                (grid, footer, legend),
            )| {
                RenderOptions {
                    scale,
                    max_side,
                    text_scale,
                    waypoint_every,
                    predicted_every,
                    grid,
                    footer,
                    legend,
                }
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    #[test]
    fn never_panics(scene in scene(), opts in options()) {
        let size_ok = scene.map.width.is_finite() && scene.map.height.is_finite()
            && scene.map.width > 0.0 && scene.map.height > 0.0;
        let scale_ok = opts.scale.is_finite() && opts.scale > 0.0;
        match render_pixmap(&scene, &opts) {
            Ok(img) => {
                prop_assert!(size_ok && scale_ok);
                let side = opts.max_side.clamp(1, MAX_SIDE);
                prop_assert!(img.width() <= side && img.height() <= side);
                prop_assert!(img.width() >= 1 && img.height() >= 1);
            }
            Err(_) => prop_assert!(!(size_ok && scale_ok)),
        }
    }

    #[test]
    fn deterministic(scene in scene(), opts in options()) {
        // Compare errors by message: a NaN inside an error is not equal to itself.
        let a = render_png(&scene, &opts).map_err(|e| e.to_string());
        let b = render_png(&scene, &opts).map_err(|e| e.to_string());
        prop_assert_eq!(a, b);
    }
}

#[test]
fn extreme_values_give_a_picture() {
    let map = RenderMap {
        name: "m".into(),
        width: 1000.0,
        height: 800.0,
        units_per_meter: 100.0,
        obstacles: vec![RenderObstacle {
            name: "far".into(),
            kind: ObstacleKind::Building,
            polygon: vec![
                [-1e300, -1e300],
                [1e300, -1e300],
                [1e300, 1e300],
                [5.0, 1e300],
            ],
        }],
        places: vec![],
    };
    let far = Pose::new(1221.59, 534.0, 0.0);
    let huge = Pose {
        x: 1224.71,
        y: -693_631_800.0,
        theta: 0.0,
    };
    let fp = Footprint::from([1e12, 1e12]);
    let scene = RenderScene {
        map,
        ..RenderScene::for_map(
            &cape_planner::map::Map::from_toml_str(
                "name = \"x\"\nwidth = 10\nheight = 10\nunits_per_meter = 1\n",
                "x.toml",
            )
            .expect("map"),
        )
    }
    .with_vehicle("big", far, fp)
    .with_vehicle(
        "nan",
        Pose {
            x: f64::NAN,
            y: 1.0,
            theta: 0.0,
        },
        fp,
    )
    .with_candidates([vec![far, huge], vec![], vec![far], vec![huge, huge]])
    .with_predicted(
        "p",
        vec![
            Pose {
                x: f64::INFINITY,
                y: 0.0,
                theta: 0.0,
            },
            far,
        ],
    )
    .with_trail(
        "big",
        (0..2000)
            .map(|i| Pose::new(f64::from(i), 400.0, 0.0))
            .collect(),
    )
    .with_collision(u64::MAX, huge)
    .with_trajectory_view(huge, vec![far, huge], far)
    .with_title("\u{1F697} unicode title \u{0}\u{7f}");
    let img = render_pixmap(&scene, &RenderOptions::default()).expect("a picture");
    assert_eq!(img.width(), 250);
    for every in [1, 2, 7] {
        let opts = RenderOptions {
            scale: 1.0,
            waypoint_every: every,
            predicted_every: every,
            ..RenderOptions::default()
        };
        render_png(&scene, &opts).expect("a picture");
    }
}
