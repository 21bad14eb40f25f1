//! The offline backend end to end through the `LanguageBackend` trait, on the parking lot
//! fixture: two members take turns speaking, infer each other's goals, derive their
//! instructions and write programs, each from its own view only; executed together, the
//! programs keep the separation.

mod offline_support;

use cape_negotiation::backend::{
    Goal, GoalContext, InstructionContext, LanguageBackend, PeerTrack, ProgramContext, Situation,
    Spoken, UtteranceContext,
};
use cape_negotiation::offline::{parse_instruction, OfflineBackend, STALLED_STEPS};
use cape_planner::collision::World;
use cape_planner::costmap::CostMap;
use cape_planner::geom::{Pose, VehicleParams};
use offline_support::{
    execute, joint_min_gap_leaving, parking_lot, polyline, read_program, resample,
};

struct Car {
    id: &'static str,
    goal: &'static str,
    history: Vec<Pose>,
}

/// The parking lot fixture, the default vehicle, and their world.
fn lot() -> (cape_planner::map::Map, VehicleParams, World) {
    let map = parking_lot();
    let v = VehicleParams::default();
    let world = World::new(&map, v);
    (map, v, world)
}

fn situation<'a>(world: &'a World, cars: &[Car], me: usize, said: &[Spoken]) -> Situation<'a> {
    let map = world.map();
    let mine = &cars[me];
    let place = map.place(mine.goal).expect("goal place");
    Situation {
        me: mine.id.to_string(),
        my_pose: *mine.history.last().expect("pose"),
        my_history: mine.history.clone(),
        my_goal: Some(Goal {
            pose: place.pose,
            place: Some(place.name.clone()),
        }),
        peers: cars
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != me)
            .map(|(_, c)| PeerTrack {
                id: c.id.to_string(),
                pose: *c.history.last().expect("pose"),
                history: c.history.clone(),
            })
            .collect(),
        members: cars.iter().map(|c| c.id.to_string()).collect(),
        round: 0,
        utterances: said.to_vec(),
        world,
    }
}

/// `text`, said by `speaker` in round 0.
fn spoken(speaker: &str, text: &str) -> Spoken {
    Spoken {
        speaker: speaker.to_string(),
        round: 0,
        text: text.to_string(),
    }
}

/// A car's route to its goal from its current pose along the cost map, one waypoint per
/// `max_step` (the test's stand-in for the planner's candidate 0 and its prediction).
fn route(cm: &CostMap, world: &World, car: &Car) -> Vec<Pose> {
    let now = *car.history.last().expect("pose");
    let i = cm.place_index(car.goal).expect("place");
    let pts = cm.route_to_place(i, &now.point()).expect("route");
    let mut path = resample(&pts, world.vehicle().max_step, now.theta);
    path[0] = now;
    path
}

/// car_1 drives east along the top aisle towards the exit; car_2 comes up the east passage
/// towards spot 5, crossing car_1's way out.
fn crossing(v: &VehicleParams) -> [Car; 2] {
    [
        Car {
            id: "car_1",
            goal: "8",
            history: polyline(&[(700.0, 950.0), (2300.0, 950.0)], v.max_step),
        },
        Car {
            id: "car_2",
            goal: "5",
            history: polyline(&[(3550.0, 2750.0), (3550.0, 2150.0)], v.max_step),
        },
    ]
}

#[test]
fn two_cars_negotiate_a_crossing_and_agree() {
    let (map, v, world) = lot();
    let cm = CostMap::new(&map, &v);
    let cars = crossing(&v);
    let backend = OfflineBackend::new();
    assert_eq!(backend.name(), "offline");
    // Turns: car_1 then car_2, each seeing what was said before.
    let mut said: Vec<Spoken> = vec![];
    for me in 0..cars.len() {
        let ctx = UtteranceContext {
            situation: situation(&world, &cars, me, &said),
            my_path: Some(route(&cm, &world, &cars[me])),
        };
        let text = backend.utterance(&ctx).expect("utterance");
        println!("{}: {text}", cars[me].id);
        said.push(Spoken {
            speaker: cars[me].id.to_string(),
            round: 0,
            text,
        });
    }
    assert!(
        said[0].text.starts_with("Heading to the exit"),
        "{}",
        said[0].text
    );
    assert!(
        said[1].text.starts_with("Heading to parking spot 5"),
        "{}",
        said[1].text
    );

    let mut programs = vec![];
    let mut plans = vec![];
    let mut instructions = vec![];
    for me in 0..cars.len() {
        let s = situation(&world, &cars, me, &said);
        let goals = backend
            .infer_goals(&GoalContext {
                situation: s.clone(),
            })
            .expect("goals");
        assert_eq!(goals.len(), 1);
        let other = &cars[1 - me];
        assert_eq!(goals[0].agent, other.id);
        assert_eq!(
            goals[0]
                .goal
                .as_ref()
                .and_then(|g| g.place.clone())
                .as_deref(),
            Some(other.goal),
            "{goals:?}"
        );
        plans.push(backend.plan(&s));
        let instruction = backend
            .instruction(&InstructionContext {
                situation: s.clone(),
                inferred: goals,
            })
            .expect("instruction");
        println!("{} instruction: {instruction}", cars[me].id);
        instructions.push(instruction.clone());
        let candidates = vec![route(&cm, &world, &cars[me])];
        let predicted = vec![(other.id.to_string(), route(&cm, &world, other))];
        let text = backend
            .program(&ProgramContext {
                situation: s,
                instruction,
                candidates: candidates.clone(),
                predicted,
            })
            .expect("program");
        println!("{} program:\n{text}", cars[me].id);
        programs.push(execute(
            &read_program(&text, cars[me].id),
            &candidates,
            v.max_step,
        ));
    }
    // Same plan on both sides; complementary instructions.
    assert_eq!(plans[0], plans[1]);
    let names: Vec<String> = cars.iter().map(|c| c.id.to_string()).collect();
    let i0 = parse_instruction(&instructions[0], "car_1", &names);
    let i1 = parse_instruction(&instructions[1], "car_2", &names);
    assert!(!(i0.waits() && i1.waits()), "{instructions:?}");
    // Executed together, the two programs keep the separation (car_1 leaves at the exit).
    let gap = joint_min_gap_leaving(&programs[0], true, &programs[1], false, &v.footprint);
    assert!(gap >= v.separation, "gap {gap}");
    // Without any edits they would not have.
    let raw = joint_min_gap_leaving(
        &route(&cm, &world, &cars[0]),
        true,
        &route(&cm, &world, &cars[1]),
        false,
        &v.footprint,
    );
    println!("gap unedited {raw:.0}, with programs {gap:.0}");
    assert!(
        raw < v.separation,
        "the scene should need negotiating ({raw})"
    );
}

#[test]
fn token_usage_is_zero_and_hostile_text_is_survived() {
    let (_, _, world) = lot();
    let cars = [
        Car {
            id: "car_1",
            goal: "8",
            history: vec![Pose::new(700.0, 950.0, 0.0)],
        },
        Car {
            id: "car_2",
            goal: "5",
            history: vec![Pose::new(f64::NAN, 1900.0, 0.0)],
        },
    ];
    let backend = OfflineBackend::new();
    let junk = Spoken {
        speaker: "car_2".into(),
        round: 0,
        text: "\u{0}\u{202e}🚗 WAIT!!! spot spot spot 99999 left right ".repeat(500),
    };
    let s = situation(&world, &cars, 0, &[junk]);
    let _ = backend
        .utterance(&UtteranceContext {
            situation: s.clone(),
            my_path: None,
        })
        .expect("utterance");
    let _ = backend
        .infer_goals(&GoalContext {
            situation: s.clone(),
        })
        .expect("goals");
    let _ = backend
        .instruction(&InstructionContext {
            situation: s.clone(),
            inferred: vec![],
        })
        .expect("instruction");
    let p = backend
        .program(&ProgramContext {
            situation: s,
            instruction: "???".into(),
            candidates: vec![],
            predicted: vec![],
        })
        .expect("program");
    assert_eq!(p, "select_path(0, \"car_1\")\n");
    assert_eq!(backend.usage().total(), 0);
}

/// A car whose plan ends where it stands, short of its goal (the planner found no way
/// through yet), does not claim to go first: it waits for those in its way, so the right of
/// way goes to one that can use it.
#[test]
fn a_car_with_no_way_through_waits_instead_of_going_first() {
    let (map, v, world) = lot();
    let cm = CostMap::new(&map, &v);
    // Head-on in the north aisle: car_1 eastbound to spot 4, car_2 westbound to spot 1.
    let cars = [
        Car {
            id: "car_1",
            goal: "4",
            history: polyline(&[(900.0, 905.0), (1500.0, 905.0)], v.max_step),
        },
        Car {
            id: "car_2",
            goal: "1",
            history: polyline(&[(3100.0, 905.0), (2500.0, 905.0)], v.max_step),
        },
    ];
    let backend = OfflineBackend::new();
    let say = |my_path: Vec<Pose>| {
        let ctx = UtteranceContext {
            situation: situation(&world, &cars, 0, &[]),
            my_path: Some(my_path),
        };
        backend.utterance(&ctx).expect("utterance")
    };
    let going = say(route(&cm, &world, &cars[0]));
    assert!(going.contains("I will go first"), "{going}");
    let here = *cars[0].history.last().expect("pose");
    let stuck = say(vec![here]);
    assert!(stuck.contains("I will wait for car_2 to pass"), "{stuck}");
}

/// A goal that is no place of the map is said as a point in metres from the speaker, and
/// the listener infers that point, to the tenth of a metre the speaker rounds to: not the
/// place nearest the direction (here the exit, straight ahead of car_1 too).
#[test]
fn a_goal_that_is_no_place_is_said_and_inferred_as_a_point() {
    let (_, v, world) = lot();
    let cars = crossing(&v);
    let here = *cars[0].history.last().expect("pose");
    let goal = Pose::new(here.x + 987.0, here.y + 33.0, 0.0);
    let backend = OfflineBackend::new();
    let mut speaking = situation(&world, &cars, 0, &[]);
    speaking.my_goal = Some(Goal {
        pose: goal,
        place: None,
    });
    let text = backend
        .utterance(&UtteranceContext {
            situation: speaking,
            my_path: None,
        })
        .expect("utterance");
    assert!(
        text.starts_with("Heading to a point 9.9 m to the right and 0.3 m down."),
        "{text}"
    );
    let said = [Spoken {
        speaker: "car_1".into(),
        round: 0,
        text,
    }];
    let goals = backend
        .infer_goals(&GoalContext {
            situation: situation(&world, &cars, 1, &said),
        })
        .expect("goals");
    let inferred = goals
        .iter()
        .find(|g| g.agent == "car_1")
        .and_then(|g| g.goal.clone())
        .expect("car_1's goal");
    assert_eq!(inferred.place, None, "{goals:?}");
    // 9.9 m and 0.3 m at 100 units a metre: 3 and 3 units off.
    assert!(
        (inferred.pose.x - (here.x + 990.0)).abs() < 1e-6
            && (inferred.pose.y - (here.y + 30.0)).abs() < 1e-6,
        "{inferred:?}"
    );
    assert!(inferred.pose.distance(&goal) < 5.0, "{inferred:?}");
}

/// A member that stays where it is never passes, so nobody is told to wait for it, even
/// when it stands on another's way (the planner routes round it instead); a member that
/// moves through the same spot is waited for.
#[test]
fn nobody_waits_for_a_member_that_stays() {
    let (_, v, world) = lot();
    let [car_1, mut car_2] = crossing(&v);
    // car_2 stands on car_1's aisle, ahead of it, and is first in turn order.
    car_2.history = vec![Pose::new(2900.0, 950.0, 90.0)];
    let cars = [car_2, car_1];
    let backend = OfflineBackend::new();
    let plan_with = |car_2_says: &str| {
        let said = [
            spoken("car_2", car_2_says),
            spoken("car_1", "Heading to the exit. I will wait for you to pass."),
        ];
        let plan = backend.plan(&situation(&world, &cars, 1, &said));
        (plan.waits_for("car_1").to_vec(), plan)
    };
    let (waits, plan) = plan_with("Staying where I am. I will wait for you to pass.");
    assert!(waits.is_empty(), "{plan:?}");
    let (waits, plan) = plan_with("Heading to parking spot 5. I will wait for you to pass.");
    assert_eq!(waits, vec!["car_2".to_string()], "{plan:?}");
}

/// A pair that has stood for `STALLED_STEPS` is decided by the priority order, which the
/// liveness rule rotates at each re-open, not by who stands in whose way: the one the
/// geometry lets go first may be unable to go (in the six-car suite's `gen-013`, a car at
/// the exit's mouth that cannot turn into it without sweeping the nose of the car that waits
/// for it), and the geometry says the same at every re-open.
#[test]
fn a_pair_that_has_stood_long_goes_by_the_rotated_order() {
    let (map, v, world) = lot();
    let cm = CostMap::new(&map, &v);
    // car_1 came east along the top aisle for the exit; car_2 stands on that aisle ahead of
    // it, for spot 4 just north of it: car_2 is in car_1's way, car_1 not in car_2's.
    let car_1_track = polyline(&[(700.0, 950.0), (2300.0, 950.0)], v.max_step);
    let car_2_track = vec![Pose::new(2900.0, 950.0, 90.0)];
    let stood = |track: &[Pose], steps: usize| {
        let mut t = track.to_vec();
        t.extend(std::iter::repeat_n(*track.last().expect("pose"), steps));
        t
    };
    let cars_standing = |steps: usize| {
        [
            Car {
                id: "car_1",
                goal: "8",
                history: stood(&car_1_track, steps),
            },
            Car {
                id: "car_2",
                goal: "4",
                history: stood(&car_2_track, steps),
            },
        ]
    };
    let backend = OfflineBackend::new();
    // Turns in the cars' order (the priority order), each seeing what was said before it.
    let talk = |cars: &[Car; 2]| -> Vec<String> {
        let mut said: Vec<Spoken> = vec![];
        for me in 0..cars.len() {
            let ctx = UtteranceContext {
                situation: situation(&world, cars, me, &said),
                my_path: Some(route(&cm, &world, &cars[me])),
            };
            let text = backend.utterance(&ctx).expect("utterance");
            said.push(spoken(cars[me].id, &text));
        }
        said.into_iter().map(|s| s.text).collect()
    };
    // Standing one step short of it: car_2 goes first to clear car_1's way, though car_1
    // is first in the order.
    let said = talk(&cars_standing(STALLED_STEPS - 1));
    assert!(
        said[0].contains("I will wait for car_2 to pass"),
        "{said:?}"
    );
    assert!(said[1].contains("I will go first"), "{said:?}");
    // Stood for STALLED_STEPS: car_1, first in this round's order, goes first.
    let stalled = cars_standing(STALLED_STEPS);
    let said = talk(&stalled);
    assert!(said[0].contains("I will go first"), "{said:?}");
    assert!(
        said[1].contains("I will wait for car_1 to pass"),
        "{said:?}"
    );
    // The order rotated at the next re-open: car_2 first, and it goes first.
    let [first, second] = stalled;
    let said = talk(&[second, first]);
    assert!(said[0].contains("I will go first"), "{said:?}");
    assert!(
        said[1].contains("I will wait for car_2 to pass"),
        "{said:?}"
    );
}

/// The backend remembers shared routes, costs from points and utterances' cues; what it
/// remembers must never stand in for an answer whose inputs changed. One backend taken
/// through a run of situations (utterances added, one changed to "staying", a car seen
/// elsewhere) gives, from every member's view, the routes, goals, plan and utterance a
/// fresh backend gives.
#[test]
fn a_remembered_route_answers_as_a_fresh_backend_would() {
    let (map, v, world) = lot();
    let cm = CostMap::new(&map, &v);
    let mut cars: Vec<Car> = crossing(&v).into();
    cars.push(Car {
        id: "car_3",
        goal: "2",
        history: polyline(&[(3300.0, 950.0), (2900.0, 950.0)], v.max_step),
    });
    let remembering = OfflineBackend::new();
    let mut said: Vec<Spoken> = vec![];
    let mut checked = 0;
    for stage in 0..4 {
        match stage {
            1 => said.push(spoken(
                "car_1",
                "Heading to the exit. I will go first, please wait.",
            )),
            2 => said.push(spoken("car_2", "Staying where I am.")),
            3 => {
                // car_3 is seen elsewhere, driving west along the south aisle: its track,
                // and so its route, changes, and it is no longer in car_1's way.
                cars[2].history = polyline(&[(1500.0, 2250.0), (700.0, 2250.0)], v.max_step);
            }
            _ => {}
        }
        for me in 0..cars.len() {
            let s = situation(&world, &cars, me, &said);
            let fresh = OfflineBackend::new();
            let (mine, theirs) = (remembering.costmap(&world), fresh.costmap(&world));
            for c in &cars {
                assert_eq!(
                    remembering.shared_route(&s, &mine, c.id),
                    fresh.shared_route(&s, &theirs, c.id),
                    "stage {stage}, {}'s view of {}",
                    cars[me].id,
                    c.id
                );
            }
            let goals = |b: &OfflineBackend| {
                b.infer_goals(&GoalContext {
                    situation: s.clone(),
                })
                .expect("goals")
            };
            assert_eq!(
                goals(&remembering),
                goals(&fresh),
                "stage {stage}, {}",
                cars[me].id
            );
            assert_eq!(
                remembering.plan(&s),
                fresh.plan(&s),
                "stage {stage}, {}",
                cars[me].id
            );
            let ctx = UtteranceContext {
                situation: s,
                my_path: Some(route(&cm, &world, &cars[me])),
            };
            assert_eq!(
                remembering.utterance(&ctx).expect("utterance"),
                fresh.utterance(&ctx).expect("utterance"),
                "stage {stage}, {}",
                cars[me].id
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 12);
}

#[test]
fn every_backend_in_the_process_shares_one_cost_map() {
    // Agents in one process (the simulator's `--in-process` fleet) each have a backend; the
    // cost map of one map and vehicle is built once for all of them, even when they all
    // ask at once, and it is the cost map a fresh build gives.
    let (map, v, world) = lot();
    let maps: Vec<_> = std::thread::scope(|scope| {
        let asks: Vec<_> = (0..6)
            .map(|_| scope.spawn(|| OfflineBackend::new().costmap(&world)))
            .collect();
        asks.into_iter()
            .map(|a| a.join().expect("a backend"))
            .collect()
    });
    for m in &maps[1..] {
        assert!(std::sync::Arc::ptr_eq(&maps[0], m), "one cost map");
    }
    assert_eq!(*maps[0], CostMap::new(&map, &v));
    // Another vehicle (a wider margin round it) is another cost map.
    let wide = VehicleParams {
        safety_margin: v.safety_margin + 20.0,
        ..v
    };
    let other = OfflineBackend::new().costmap(&World::new(&map, wide));
    assert!(!std::sync::Arc::ptr_eq(&maps[0], &other));
    assert_eq!(*other, CostMap::new(&map, &wide));
}
