//! Golden image: a fixed scene on the parking lot drawn by the renderer, compared
//! byte-for-byte with `tests/golden/render_scene.png`.
//!
//! The scene is the VLM's view at a head-on meeting: car_1 in the north aisle heading for
//! bay C with two candidates (east and west round the middle rows), car_2 coming the other
//! way to bay 5 with its predicted path, and both goals.
//!
//! Regenerate with `UPDATE_GOLDEN=1 cargo test -p cape-planner --test render_golden` and look
//! at the picture before committing it. On a mismatch the actual image is written to
//! `target/render_golden/render_scene.actual.png` and the test fails naming that path.

use cape_planner::geom::{subdivide, Footprint, Path, Pose};
use cape_planner::map::{Map, ObstacleKind};
use cape_planner::render::{render_png, RenderObstacle, RenderOptions, RenderScene};
use std::path::PathBuf;

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn parking_lot() -> Map {
    Map::load(manifest().join("../fleet_configs/maps/parking_lot.toml")).expect("parking lot")
}

/// A path through `corners`, resampled to steps of at most 150 units, each waypoint facing
/// its direction of travel (waypoint 0 faces the first segment), the last one turned to
/// `final_theta`. Coordinates are rounded to 0.1 so the scene round-trips through JSON.
fn route(corners: &[(f64, f64)], final_theta: f64) -> Path {
    let coarse: Path = corners.iter().map(|c| Pose::new(c.0, c.1, 0.0)).collect();
    let fine = subdivide(&coarse, 150.0);
    let round = |v: f64| (v * 10.0).round() / 10.0;
    let mut path: Path = Vec::with_capacity(fine.len());
    for (i, p) in fine.iter().enumerate() {
        let (a, b) = if i == 0 {
            (fine[0], fine[1])
        } else {
            (fine[i - 1], *p)
        };
        let theta = round((b.y - a.y).atan2(b.x - a.x).to_degrees());
        path.push(Pose::new(round(p.x), round(p.y), theta));
    }
    if let Some(last) = path.last_mut() {
        *last = Pose::new(last.x, last.y, final_theta);
    }
    path
}

fn scene() -> RenderScene {
    let map = parking_lot();
    let car = Footprint {
        length: 450.0,
        width: 200.0,
    };
    let start_1 = Pose::new(1520.0, 905.0, 0.0);
    let start_2 = Pose::new(2800.0, 905.0, 180.0);
    // Path 0: east along the north aisle, down the east cross aisle, west along the south
    // aisle, into bay C. Path 1: west round the middle rows the other way.
    let east = route(
        &[
            (1520.0, 905.0),
            (3480.0, 905.0),
            (3640.0, 1065.0),
            (3640.0, 2495.0),
            (3480.0, 2655.0),
            (2800.0, 2655.0),
            (2800.0, 2060.0),
        ],
        -90.0,
    );
    let west = route(
        &[
            (1520.0, 905.0),
            (520.0, 905.0),
            (360.0, 1065.0),
            (360.0, 2495.0),
            (520.0, 2655.0),
            (2800.0, 2655.0),
            (2800.0, 2060.0),
        ],
        -90.0,
    );
    let predicted = route(&[(2800.0, 905.0), (1200.0, 905.0), (1200.0, 1500.0)], 90.0);
    let c = map.place("C").expect("C").pose;
    let five = map.place("5").expect("5").pose;
    RenderScene::for_map(&map)
        .with_title("car_1, step 12: candidates and predicted peer paths")
        .with_vehicle("car_1", start_1, car)
        .with_vehicle("car_2", start_2, car)
        .with_candidates([east, west])
        .with_predicted("car_2", predicted)
        .with_goal("car_1", c, "car_1 goal: C")
        .with_goal("car_2", five, "car_2 goal: 5")
}

/// Compares `png` with `tests/golden/<name>.png` (or writes it with `UPDATE_GOLDEN=1`).
fn check_golden(name: &str, png: &[u8]) {
    let golden = manifest().join("tests/golden").join(format!("{name}.png"));
    if std::env::var_os("UPDATE_GOLDEN").is_some_and(|v| v == "1") {
        std::fs::write(&golden, png).expect("write golden");
        return;
    }
    let expected = std::fs::read(&golden).unwrap_or_default();
    if expected != png {
        let dir = std::env::var_os("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| manifest().join("../target"))
            .join("render_golden");
        std::fs::create_dir_all(&dir).expect("create target dir");
        let actual = dir.join(format!("{name}.actual.png"));
        std::fs::write(&actual, png).expect("write actual");
        panic!(
            "rendered image differs from {} ({} vs {} bytes); actual image written to {}; \
             if the change is intended, rerun with UPDATE_GOLDEN=1 and review the picture",
            golden.display(),
            png.len(),
            expected.len(),
            actual.display()
        );
    }
}

#[test]
fn golden_scene_matches() {
    let png = render_png(&scene(), &RenderOptions::default()).expect("render");
    check_golden("render_scene", &png);
}

/// A whole episode: three cars' executed trails, where they ended, one collision, and an
/// unreachable region (grey, hatched) added to the lot.
fn episode() -> RenderScene {
    let map = parking_lot();
    let car = Footprint {
        length: 450.0,
        width: 200.0,
    };
    let trail_1 = route(
        &[
            (880.0, 310.0),
            (880.0, 905.0),
            (3480.0, 905.0),
            (3640.0, 1065.0),
            (3640.0, 2495.0),
            (3800.0, 2655.0),
        ],
        0.0,
    );
    let trail_2 = route(&[(2800.0, 905.0), (1520.0, 905.0), (1520.0, 310.0)], -90.0);
    let trail_3 = route(
        &[
            (360.0, 2400.0),
            (360.0, 2655.0),
            (2160.0, 2655.0),
            (2160.0, 2200.0),
        ],
        -90.0,
    );
    let last = |p: &Path| *p.last().expect("non-empty");
    let mut s = RenderScene::for_map(&map)
        .with_title("episode 3 (seed 7): 3 vehicles, 1 collision at step 41")
        .with_vehicle("car_1", last(&trail_1), car)
        .with_vehicle("car_2", last(&trail_2), car)
        .with_vehicle("car_3", last(&trail_3), car)
        .with_trail("car_1", trail_1)
        .with_trail("car_2", trail_2)
        .with_trail("car_3", trail_3)
        .with_goal("car_1", map.place("8").expect("8").pose, "8")
        .with_goal("car_2", map.place("2").expect("2").pose, "2")
        .with_goal("car_3", map.place("B").expect("B").pose, "B")
        .with_collision(41, Pose::new(2160.0, 2480.0, 0.0));
    s.map.obstacles.push(RenderObstacle {
        name: "works_area".into(),
        kind: ObstacleKind::Unreachable,
        polygon: vec![
            [40.0, 1300.0],
            [300.0, 1300.0],
            [300.0, 2000.0],
            [40.0, 2000.0],
        ],
    });
    s
}

#[test]
fn golden_episode_matches() {
    let png = render_png(&episode(), &RenderOptions::default()).expect("render");
    check_golden("render_episode", &png);
}

/// The trajectory view for goal inference: where car_2 started, the poses it went through,
/// where it is now; the candidates' goals are the places.
fn trajectory() -> RenderScene {
    let map = parking_lot();
    let car = Footprint {
        length: 450.0,
        width: 200.0,
    };
    let seen = route(&[(3120.0, 1500.0), (3120.0, 905.0), (2400.0, 905.0)], 180.0);
    let start = seen[0];
    let now = *seen.last().expect("non-empty");
    RenderScene::for_map(&map)
        .with_title("car_2 as seen by car_1: where is it going?")
        .with_vehicle("car_1", Pose::new(880.0, 905.0, 0.0), car)
        .with_vehicle("car_2", now, car)
        .with_trajectory_view(start, seen[1..seen.len() - 1].to_vec(), now)
}

#[test]
fn golden_trajectory_matches() {
    let png = render_png(&trajectory(), &RenderOptions::default()).expect("render");
    check_golden("render_trajectory", &png);
}

#[test]
fn same_scene_same_bytes() {
    let a = render_png(&scene(), &RenderOptions::default()).expect("render");
    let b = render_png(&scene(), &RenderOptions::default()).expect("render");
    assert_eq!(a, b);
}

#[test]
fn scene_round_trips_through_json() {
    let s = scene();
    let json = serde_json::to_string(&s).expect("serialise");
    let back: RenderScene = serde_json::from_str(&json).expect("deserialise");
    assert_eq!(back, s);
    assert_eq!(
        render_png(&back, &RenderOptions::default()).expect("render"),
        render_png(&s, &RenderOptions::default()).expect("render")
    );
}
