//! The renderer's frame and output: the map frame is the image frame (origin top-left, +x
//! right, +y down, +90° facing down), the PNG decodes to the size the frame promises, the
//! canvas is clamped, and bad sizes or scales are errors, not panics.

use cape_planner::geom::{Footprint, Pose};
use cape_planner::map::{Map, ObstacleKind};
use cape_planner::render::{
    render_pixmap, render_png, ImageFrame, Pixmap, RenderError, RenderObstacle, RenderOptions,
    RenderScene, MAX_SIDE, VEHICLE_PALETTE,
};
use cape_planner::scene::Scene;
use std::path::PathBuf;

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn empty_map(width: f64, height: f64) -> Map {
    Map::from_toml_str(
        &format!("name = \"empty\"\nwidth = {width}\nheight = {height}\nunits_per_meter = 10\n"),
        "empty.toml",
    )
    .expect("map")
}

fn plain(scale: f64) -> RenderOptions {
    RenderOptions {
        scale,
        grid: false,
        footer: false,
        ..RenderOptions::default()
    }
}

/// RGB of a pixel (the canvas is opaque, so premultiplied = straight).
fn rgb(img: &Pixmap, x: f64, y: f64) -> [u8; 3] {
    let p = img.pixel(x as u32, y as u32).expect("pixel inside");
    [p.red(), p.green(), p.blue()]
}

fn close(a: [u8; 3], b: [u8; 3], tol: i32) -> bool {
    a.iter()
        .zip(b.iter())
        .all(|(x, y)| (i32::from(*x) - i32::from(*y)).abs() <= tol)
}

const CAR: Footprint = Footprint {
    length: 45.0,
    width: 20.0,
};

#[test]
fn a_vehicle_lands_where_the_frame_says() {
    let map = empty_map(400.0, 300.0);
    for scale in [1.0, 0.5, 2.0] {
        let scene =
            RenderScene::for_map(&map).with_vehicle("car_1", Pose::new(100.0, 50.0, 0.0), CAR);
        let img = render_pixmap(&scene, &plain(scale)).expect("render");
        assert_eq!(img.width(), (400.0 * scale) as u32);
        assert_eq!(img.height(), (300.0 * scale) as u32);
        // The body, behind the white arrowhead in its front half.
        let body = rgb(&img, (100.0 - 12.0) * scale, 50.0 * scale);
        assert!(
            close(body, VEHICLE_PALETTE[0], 12),
            "scale {scale}: {body:?}"
        );
        // Mirrored in y (a y-up frame) or in x there is nothing but ground.
        let ground = rgb(&img, 10.0 * scale, 10.0 * scale);
        assert!(!close(
            rgb(&img, 100.0 * scale, 250.0 * scale),
            VEHICLE_PALETTE[0],
            60
        ));
        assert!(!close(
            rgb(&img, 300.0 * scale, 50.0 * scale),
            VEHICLE_PALETTE[0],
            60
        ));
        assert_eq!(rgb(&img, 100.0 * scale, 250.0 * scale), ground);
    }
}

#[test]
fn the_pixel_under_the_pose_is_the_vehicle() {
    let map = empty_map(400.0, 300.0);
    // Heading 0 puts the arrowhead ahead of the centre; at 180 the centre is still body.
    let scene =
        RenderScene::for_map(&map).with_vehicle("car_1", Pose::new(100.0, 50.0, 180.0), CAR);
    let scale = 0.25 * 4.0;
    let img = render_pixmap(&scene, &plain(scale)).expect("render");
    let px = rgb(&img, 100.0 * scale + 0.5, 50.0 * scale + 0.5);
    assert!(
        close(px, VEHICLE_PALETTE[0], 12) || close(px, [255, 255, 255], 20),
        "{px:?}"
    );
    assert!(
        !close(px, rgb(&img, 5.0, 5.0), 3),
        "pixel under the pose is ground"
    );
}

#[test]
fn heading_90_faces_down_the_image() {
    let map = empty_map(400.0, 300.0);
    let scene =
        RenderScene::for_map(&map).with_vehicle("car_1", Pose::new(200.0, 150.0, 90.0), CAR);
    let img = render_pixmap(&scene, &plain(2.0)).expect("render");
    // The white arrowhead sits in the front half: below the centre (+y) at +90°.
    let front = rgb(&img, 200.0 * 2.0, (150.0 + 10.0) * 2.0);
    let rear = rgb(&img, 200.0 * 2.0, (150.0 - 15.0) * 2.0);
    assert!(close(front, [255, 255, 255], 25), "front {front:?}");
    assert!(close(rear, VEHICLE_PALETTE[0], 12), "rear {rear:?}");
    // And the footprint is long along y: 45 long, 20 wide.
    assert!(close(
        rgb(&img, 400.0, (150.0 - 20.0) * 2.0),
        VEHICLE_PALETTE[0],
        12
    ));
    assert!(!close(
        rgb(&img, (200.0 - 18.0) * 2.0, 300.0),
        VEHICLE_PALETTE[0],
        60
    ));
}

#[test]
fn obstacles_are_filled_where_their_polygon_is() {
    let map = empty_map(400.0, 300.0);
    let mut scene = RenderScene::for_map(&map);
    scene.map.obstacles.push(RenderObstacle {
        name: "no_go".into(),
        kind: ObstacleKind::Unreachable,
        polygon: vec![
            [300.0, 200.0],
            [380.0, 200.0],
            [380.0, 280.0],
            [300.0, 280.0],
        ],
    });
    let img = render_pixmap(&scene, &plain(1.0)).expect("render");
    let inside = rgb(&img, 310.0, 260.0);
    let outside = rgb(&img, 290.0, 260.0);
    assert!(
        close(inside, [190, 190, 190], 30),
        "unreachable is grey: {inside:?}"
    );
    assert_ne!(inside, outside);
}

#[test]
fn png_decodes_to_the_frame_size() {
    let map = Map::load(manifest().join("../fleet_configs/maps/parking_lot.toml")).expect("map");
    let scene = RenderScene::for_map(&map)
        .with_title("parking lot")
        .with_vehicle(
            "car_1",
            map.place("1").expect("1").pose,
            Footprint::from([450.0, 200.0]),
        )
        .with_goal("car_1", map.place("8").expect("8").pose, "8");
    let opts = RenderOptions::default();
    let frame = ImageFrame::of(&scene, &opts).expect("frame");
    assert_eq!((frame.width, frame.map_height), (1000, 750));
    assert!(
        frame.height > frame.map_height,
        "the footer is below the map"
    );
    let png = render_png(&scene, &opts).expect("png");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let img = Pixmap::decode_png(&png).expect("decodes");
    assert_eq!((img.width(), img.height()), (frame.width, frame.height));
    // No metadata chunks (tIME, tEXt, ...): only IHDR, IDAT and IEND.
    let mut at = 8;
    while at + 8 <= png.len() {
        let len = u32::from_be_bytes([png[at], png[at + 1], png[at + 2], png[at + 3]]) as usize;
        let kind = &png[at + 4..at + 8];
        assert!(
            kind == b"IHDR" || kind == b"IDAT" || kind == b"IEND",
            "unexpected chunk {:?}",
            String::from_utf8_lossy(kind)
        );
        at += 12 + len;
    }
    // Without the footer the canvas is the map exactly.
    let bare = render_pixmap(
        &scene,
        &RenderOptions {
            footer: false,
            ..opts
        },
    )
    .expect("bare");
    assert_eq!((bare.width(), bare.height()), (1000, 750));
}

#[test]
fn huge_maps_are_clamped() {
    let map = empty_map(1e8, 5e7);
    let scene = RenderScene::for_map(&map).with_vehicle("car_1", Pose::new(5e7, 2e7, 0.0), CAR);
    let opts = RenderOptions {
        scale: 1.0,
        ..RenderOptions::default()
    };
    let frame = ImageFrame::of(&scene, &opts).expect("frame");
    assert!(
        frame.width <= MAX_SIDE && frame.height <= MAX_SIDE,
        "{frame:?}"
    );
    assert_eq!(frame.width, MAX_SIDE);
    let img = render_pixmap(&scene, &opts).expect("render");
    assert_eq!((img.width(), img.height()), (frame.width, frame.height));
    let small = RenderOptions {
        max_side: 300,
        ..opts
    };
    let frame = ImageFrame::of(&scene, &small).expect("frame");
    assert!(frame.width <= 300 && frame.height <= 300, "{frame:?}");
}

#[test]
fn bad_sizes_and_scales_are_errors() {
    let map = empty_map(400.0, 300.0);
    let mut scene = RenderScene::for_map(&map);
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = render_png(&scene, &plain(bad)).expect_err("bad scale");
        assert!(matches!(e, RenderError::Scale(_)), "{e}");
    }
    for (w, h) in [
        (f64::NAN, 1.0),
        (0.0, 10.0),
        (10.0, -1.0),
        (f64::INFINITY, 1.0),
    ] {
        scene.map.width = w;
        scene.map.height = h;
        let e = render_png(&scene, &RenderOptions::default()).expect_err("bad size");
        assert!(matches!(e, RenderError::MapSize { .. }), "{e}");
        assert!(e.to_string().contains("empty"), "{e}");
    }
}

#[test]
fn scene_files_render() {
    for name in [
        "head_on_aisle.json",
        "back_out.json",
        "aisle_end_crossing.json",
    ] {
        let scene = Scene::load(manifest().join("../fleet_configs/scenes").join(name)).expect(name);
        let rs = RenderScene::from_scene(&scene);
        assert_eq!(rs.vehicles.len(), 1 + scene.peers.len(), "{name}");
        assert_eq!(rs.vehicles[0].id, scene.agent.id);
        assert!(!rs.goals.is_empty());
        let img = render_pixmap(&rs, &RenderOptions::default()).expect(name);
        assert_eq!(img.width(), 1000);
    }
}

#[test]
fn paths_and_markers_take_their_colours() {
    use cape_planner::render::CANDIDATE_PALETTE;
    let map = empty_map(400.0, 300.0);
    let peer = RenderScene::for_map(&map)
        .with_vehicle("car_1", Pose::new(50.0, 50.0, 0.0), CAR)
        .with_vehicle("car_2", Pose::new(350.0, 250.0, 180.0), CAR);
    assert_eq!(peer.vehicles[1].colour, 1);
    assert_eq!(peer.colour_of("car_2"), 1);
    // A predicted path alone: drawn on the waypoints themselves, in car_2's colour.
    let pred = peer.clone().with_predicted(
        "car_2",
        vec![
            Pose::new(300.0, 150.0, 180.0),
            Pose::new(250.0, 150.0, 180.0),
            Pose::new(200.0, 150.0, 180.0),
        ],
    );
    let img = render_pixmap(&pred, &plain(1.0)).expect("render");
    assert!(close(rgb(&img, 250.0, 150.0), VEHICLE_PALETTE[1], 10));
    // A candidate alone: Path 0's colour on its waypoints.
    let cand = peer.clone().with_candidates([vec![
        Pose::new(100.0, 150.0, 0.0),
        Pose::new(150.0, 150.0, 0.0),
        Pose::new(200.0, 150.0, 0.0),
    ]]);
    let img = render_pixmap(&cand, &plain(1.0)).expect("render");
    assert!(close(rgb(&img, 150.0, 150.0), CANDIDATE_PALETTE[0], 10));
    // A collision: a red cross centred on its pose.
    let hit = peer.with_collision(7, Pose::new(200.0, 100.0, 0.0));
    let img = render_pixmap(&hit, &plain(1.0)).expect("render");
    let px = rgb(&img, 200.0, 100.0);
    assert!(px[0] > 180 && px[1] < 80 && px[2] < 80, "{px:?}");
}
