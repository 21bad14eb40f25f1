//! The offline synthesizer on two-car scenes, checked by executing the programs it writes
//! (with an applier independent of the synthesizer) side by side.

mod offline_support;

use cape_negotiation::offline::instruction::{derive_plan, instruction_text, parse_instruction};
use cape_negotiation::offline::synth::{synthesize, SynthParams};
use cape_negotiation::offline::utterance::parse_utterance;
use cape_planner::collision::World;
use cape_planner::geom::{Pose, VehicleParams};
use offline_support::{execute, joint_min_gap, open_map, polyline, read_program};

fn names() -> Vec<String> {
    vec!["car_1".to_string(), "car_2".to_string()]
}

/// car_1 said it goes first, car_2 that it waits: the plan every member derives.
fn plan_car_1_first() -> cape_negotiation::offline::GlobalPlan {
    let cues = vec![
        (
            "car_1".to_string(),
            parse_utterance("Heading to the exit on the right. I will go first, please wait."),
        ),
        (
            "car_2".to_string(),
            parse_utterance("Heading to parking spot S below. I will wait for car_1 to pass."),
        ),
    ];
    derive_plan(&names(), &cues, |_, _| true)
}

#[test]
fn crossing_lower_priority_waits_just_long_enough() {
    let v = VehicleParams::default();
    let map = open_map(4000.0, 3000.0, &[], &[]);
    let world = World::new(&map, v);
    let c1 = vec![polyline(&[(600.0, 1500.0), (3400.0, 1500.0)], v.max_step)];
    let c2 = vec![polyline(&[(2000.0, 300.0), (2000.0, 2700.0)], v.max_step)];
    let plan = plan_car_1_first();
    let i1 = instruction_text(&plan, "car_1");
    let i2 = instruction_text(&plan, "car_2");
    assert_eq!(i1, "Go first; car_2 waits for you.");
    assert_eq!(i2, "Wait for car_1 to pass, then go.");

    let s2 = synthesize(
        "car_2",
        &parse_instruction(&i2, "car_2", &names()),
        Some(&plan),
        &c2,
        &[("car_1".to_string(), c1[0].clone())],
        &world,
        &SynthParams::default(),
    );
    let s1 = synthesize(
        "car_1",
        &parse_instruction(&i1, "car_1", &names()),
        Some(&plan),
        &c1,
        &[("car_2".to_string(), c2[0].clone())],
        &world,
        &SynthParams::default(),
    );
    println!("car_1:\n{}car_2:\n{}", s1.text, s2.text);
    assert_eq!(s1.text, "select_path(0, \"car_1\")\n");
    let p2 = read_program(&s2.text, "car_2");
    assert_eq!(p2.selected, 0);
    assert_eq!(p2.waits.len(), 1, "{}", s2.text);
    let (step, t) = p2.waits[0];
    // Executed together, the two keep the separation.
    let t1 = execute(&read_program(&s1.text, "car_1"), &c1, v.max_step);
    let t2 = execute(&p2, &c2, v.max_step);
    let gap = joint_min_gap(&t1, &t2, &v.footprint);
    assert!(gap >= v.separation, "gap {gap}");
    // Just long enough: one step less at the same waypoint does not clear it.
    let mut shorter = p2.clone();
    shorter.waits[0].1 = t - 1;
    let gap = joint_min_gap(&t1, &execute(&shorter, &c2, v.max_step), &v.footprint);
    assert!(gap < v.separation, "t - 1 = {} also clears ({gap})", t - 1);
    // Before entering the conflict zone: without the wait, the first conflict comes after
    // the waypoint waited at.
    let plain = execute(&cape_planner_program(0), &c2, v.max_step);
    let first_conflict = (1..plain.len().max(t1.len()))
        .find(|&k| {
            let at = |tl: &[Pose], k: usize| tl[k.min(tl.len() - 1)];
            cape_planner::collision::step_separation(
                &v.footprint,
                &at(&t1, k - 1),
                &at(&t1, k),
                &v.footprint,
                &at(&plain, k - 1),
                &at(&plain, k),
            ) < v.separation
        })
        .unwrap_or(0);
    assert!(
        step < first_conflict,
        "wait at {step}, conflict at step {first_conflict}"
    );
    // And car_1's view of car_2 (conditioned: it holds) agrees with car_2's real timeline.
    let predicted_2 = &s1.predictions[0].1;
    let gap = joint_min_gap(&t1, predicted_2, &v.footprint);
    assert!(
        gap >= v.separation,
        "car_1's prediction of car_2 conflicts: {gap}"
    );
}

fn cape_planner_program(selected: usize) -> offline_support::Program {
    offline_support::Program {
        selected,
        ..Default::default()
    }
}

/// Two aisles, each one car wide, separated by an island; car_1 drives east through the upper
/// aisle while car_2 waits at its east end to drive west.
fn aisles() -> (World, Vec<Pose>, Vec<Vec<Pose>>) {
    let v = VehicleParams::default();
    let map = open_map(
        6000.0,
        2000.0,
        &[
            ("wall_top", [1000.0, 0.0, 3000.0, 300.0]),
            ("island", [1000.0, 700.0, 3000.0, 600.0]),
            ("wall_bottom", [1000.0, 1700.0, 3000.0, 300.0]),
        ],
        &[],
    );
    let world = World::new(&map, v);
    let car_1 = polyline(&[(500.0, 500.0), (5600.0, 500.0)], v.max_step);
    let upper = polyline(
        &[
            (4600.0, 1000.0),
            (4450.0, 500.0),
            (700.0, 500.0),
            (500.0, 1000.0),
        ],
        v.max_step,
    );
    let lower = polyline(
        &[
            (4600.0, 1000.0),
            (4450.0, 1500.0),
            (700.0, 1500.0),
            (500.0, 1000.0),
        ],
        v.max_step,
    );
    for p in [&car_1, &upper, &lower] {
        assert!(
            world.check_path(p).is_ok(),
            "fixture path hits an obstacle: {:?}",
            world.check_path(p)
        );
    }
    (world, car_1, vec![upper, lower])
}

#[test]
fn head_on_in_an_aisle_the_yielder_takes_the_other_aisle() {
    let (world, car_1, c2) = aisles();
    let v = *world.vehicle();
    let plan = plan_car_1_first();
    let instr = parse_instruction(&instruction_text(&plan, "car_2"), "car_2", &names());
    let s2 = synthesize(
        "car_2",
        &instr,
        Some(&plan),
        &c2,
        &[("car_1".to_string(), car_1.clone())],
        &world,
        &SynthParams::default(),
    );
    println!("car_2:\n{}{:?}", s2.text, s2.notes);
    let p2 = read_program(&s2.text, "car_2");
    // Waiting for car_1 to cross the whole aisle costs more than the other aisle.
    assert_eq!(p2.selected, 1, "{}", s2.text);
    assert!(p2.waits.is_empty());
    let gap = joint_min_gap(&car_1, &execute(&p2, &c2, v.max_step), &v.footprint);
    assert!(gap >= v.separation, "{gap}");
    assert!(s2.unresolved.is_empty(), "{:?}", s2.unresolved);
}

#[test]
fn head_on_in_an_aisle_with_one_class_the_yielder_waits() {
    let (world, car_1, c2) = aisles();
    let v = *world.vehicle();
    let plan = plan_car_1_first();
    let instr = parse_instruction(&instruction_text(&plan, "car_2"), "car_2", &names());
    let only = vec![c2[0].clone()];
    let s2 = synthesize(
        "car_2",
        &instr,
        Some(&plan),
        &only,
        &[("car_1".to_string(), car_1.clone())],
        &world,
        &SynthParams::default(),
    );
    println!("car_2:\n{}", s2.text);
    let p2 = read_program(&s2.text, "car_2");
    assert_eq!(p2.selected, 0);
    assert!(!p2.waits.is_empty(), "{}", s2.text);
    let t2 = execute(&p2, &only, v.max_step);
    let gap = joint_min_gap(&car_1, &t2, &v.footprint);
    assert!(gap >= v.separation, "{gap}");
    // car_1, going first, writes no waits and predicts car_2 holding.
    let i1 = parse_instruction(&instruction_text(&plan, "car_1"), "car_1", &names());
    let s1 = synthesize(
        "car_1",
        &i1,
        Some(&plan),
        std::slice::from_ref(&car_1),
        &[("car_2".to_string(), only[0].clone())],
        &world,
        &SynthParams::default(),
    );
    assert_eq!(s1.text, "select_path(0, \"car_1\")\n");
    assert!(s1.unresolved.is_empty(), "{:?}", s1.unresolved);
}

#[test]
fn keep_right_moves_waypoints_sideways_when_safe() {
    // Two cars passing head-on in a wide open area, slightly offset: car_1 told to keep
    // right moves its waypoints near car_2 to its right (+y when facing +x) and gains room.
    let v = VehicleParams::default();
    let map = open_map(5000.0, 3000.0, &[], &[]);
    let world = World::new(&map, v);
    let c1 = vec![polyline(&[(500.0, 1500.0), (4500.0, 1500.0)], v.max_step)];
    let car_2 = polyline(&[(4500.0, 1250.0), (500.0, 1250.0)], v.max_step);
    let cues = vec![(
        "car_1".to_string(),
        parse_utterance("I will go first, please wait. I will keep to my right."),
    )];
    let plan = derive_plan(&names(), &cues, |_, _| false);
    let text = instruction_text(&plan, "car_1");
    assert_eq!(text, "Go ahead; nobody is in your way. Keep to your right.");
    let instr = parse_instruction(&text, "car_1", &names());
    let s1 = synthesize(
        "car_1",
        &instr,
        None,
        &c1,
        &[("car_2".to_string(), car_2.clone())],
        &world,
        &SynthParams::default(),
    );
    println!("car_1:\n{}", s1.text);
    let p1 = read_program(&s1.text, "car_1");
    assert!(!p1.moves.is_empty(), "{}", s1.text);
    assert!(p1.moves.iter().all(|(_, dx, dy)| *dx == 0.0 && *dy > 0.0));
    let before = joint_min_gap(&c1[0], &car_2, &v.footprint);
    let after = joint_min_gap(&execute(&p1, &c1, v.max_step), &car_2, &v.footprint);
    assert!(after > before, "{before} -> {after}");
    assert!(world.check_path(&execute(&p1, &c1, v.max_step)).is_ok());
}

#[test]
fn degenerate_inputs_still_give_a_program() {
    let v = VehicleParams::default();
    let map = open_map(4000.0, 3000.0, &[], &[]);
    let world = World::new(&map, v);
    let instr = parse_instruction("wait", "car_1", &names());
    let s = synthesize(
        "car_1",
        &instr,
        None,
        &[],
        &[],
        &world,
        &SynthParams::default(),
    );
    assert_eq!(s.text, "select_path(0, \"car_1\")\n");
    let bad = vec![vec![Pose::new(f64::NAN, 0.0, 0.0)], vec![]];
    let s = synthesize(
        "car_1",
        &instr,
        None,
        &bad,
        &[("x".into(), vec![])],
        &world,
        &SynthParams::default(),
    );
    assert_eq!(s.text, "select_path(0, \"car_1\")\n");
    let one = vec![vec![Pose::new(1000.0, 1000.0, 0.0)]];
    let peer = vec![("car_2".to_string(), vec![Pose::new(1100.0, 1000.0, 0.0)])];
    let s = synthesize(
        "car_1",
        &instr,
        None,
        &one,
        &peer,
        &world,
        &SynthParams::default(),
    );
    assert_eq!(s.selected, 0);
}
