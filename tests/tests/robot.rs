//! The robot body (`cape-agent run --body robot`): a real robot attached through its pose
//! and command keys. A stand-in adapter on its own Zenoh session plays the robot stack: it
//! reports `{x, y, theta, stamp_ms}` on the pose key, on a clock an hour off the agent's, and
//! drives to each commanded waypoint.

#![allow(clippy::unwrap_used)] // test code

use cape_agent::{run_agent, AgentOptions, BodyKind, Method, RobotKeys};
use cape_planner::fleet::Fleet;
use cape_planner::geom::Pose;
use cape_protocol::{decode, Command, Motion, RobotPose};
use cape_tests::{fleet_configs, open_hub, open_peer, within};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The robot stand-in: where it is, and every command it got.
#[derive(Default)]
struct Robot {
    pose: Option<Pose>,
    commands: Vec<Command>,
    /// While false the adapter reports nothing (a stalled robot stack).
    reporting: bool,
}

fn one_car_fleet() -> Fleet {
    let path = fleet_configs().join("parking_lot_2car.toml");
    let mut text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("step_hz = 5 ", "step_hz = 20 ");
    let cut = text.find("[[agent]]").unwrap();
    text.truncate(cut);
    text.push_str("[[agent]]\nid = \"car_1\"\nstart = [1200, 905, 0]\ngoal = \"4\"\n");
    Fleet::from_toml_str(&text, "one car", &fleet_configs()).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_robot_is_driven_to_its_goal_through_its_keys_and_held_while_its_pose_is_stale() {
    cape_tests::init_logging();
    let fleet = Arc::new(one_car_fleet());
    let spec = fleet.agent("car_1").unwrap().clone();
    let (hub, endpoints) = open_hub().await;
    let keys = RobotKeys {
        pose: "site/robots/car_1/odom".to_string(),
        cmd: "site/robots/car_1/goto".to_string(),
    };

    // The adapter: commands in, poses out at 50 Hz, stamped on a clock an hour ahead.
    let adapter = open_peer(&endpoints).await;
    let robot = Arc::new(Mutex::new(Robot {
        pose: Some(spec.start_pose),
        commands: vec![],
        reporting: false,
    }));
    let r = robot.clone();
    let _commands = adapter
        .declare_subscriber(&keys.cmd)
        .callback(move |sample| {
            let cmd: Command = decode(&sample.payload().to_bytes(), None).unwrap();
            let mut r = r.lock().unwrap();
            if let Motion::Waypoint { x, y, theta } = cmd.motion {
                r.pose = Some(Pose::new(x, y, theta));
            }
            r.commands.push(cmd);
        })
        .await
        .unwrap();
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let reporter = {
        let (robot, adapter, key) = (robot.clone(), adapter.clone(), keys.pose.clone());
        let mut stop = stop_rx.clone();
        tokio::spawn(async move {
            let skew_ms = 3_600_000;
            loop {
                let report = {
                    let r = robot.lock().unwrap();
                    r.pose.filter(|_| r.reporting)
                };
                if let Some(p) = report {
                    let msg = RobotPose {
                        x: p.x,
                        y: p.y,
                        theta: p.theta,
                        stamp_ms: unix_ms() + skew_ms,
                    };
                    adapter
                        .put(&key, serde_json::to_vec(&msg).unwrap())
                        .await
                        .unwrap();
                    // Garbage on the same key now and then: dropped, never a move.
                    adapter
                        .put(&key, b"{\"x\": \"far away\"}".to_vec())
                        .await
                        .unwrap();
                }
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_millis(20)) => {}
                    _ = stop.changed() => return,
                }
            }
        })
    };

    let agent = {
        let session = open_peer(&endpoints).await;
        let opts = AgentOptions {
            fleet: fleet.clone(),
            id: cape_protocol::AgentId::new("car_1").unwrap(),
            body: BodyKind::Robot,
            method: Method::Cape,
            languages: None,
            seed: 0,
            clock: None,
            robot_keys: Some(keys.clone()),
        };
        let mut stop = stop_rx.clone();
        tokio::spawn(run_agent(opts, session, async move {
            let _ = stop.wait_for(|s| *s).await;
        }))
    };

    // No pose yet: the agent tells the robot to hold, and why.
    let held_for = |robot: &Mutex<Robot>, why: &str| {
        robot
            .lock()
            .unwrap()
            .commands
            .iter()
            .any(|c| matches!(&c.motion, Motion::Hold { reason: Some(r) } if r.contains(why)))
    };
    within("a hold before the first pose", async {
        while !held_for(&robot, "no robot pose yet") {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    assert!(
        !robot
            .lock()
            .unwrap()
            .commands
            .iter()
            .any(|c| matches!(c.motion, Motion::Waypoint { .. })),
        "the agent moved a robot whose pose it never had"
    );

    // The robot reports: it is driven, one verified waypoint per step.
    robot.lock().unwrap().reporting = true;
    within("the first moves", async {
        while robot
            .lock()
            .unwrap()
            .pose
            .unwrap()
            .distance(&spec.start_pose)
            < 300.0
        {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;

    // The stack stalls for 1.5 s (max_pose_age_ms is 1 s): the agent stops commanding moves.
    robot.lock().unwrap().reporting = false;
    let stalled_at = robot.lock().unwrap().commands.len();
    tokio::time::sleep(Duration::from_millis(1_500)).await;
    {
        let r = robot.lock().unwrap();
        let during: Vec<&Command> = r.commands[stalled_at..].iter().collect();
        // (A step that started on the last fresh pose may still command its move.)
        let moves_late = during
            .iter()
            .skip_while(|c| matches!(c.motion, Motion::Waypoint { .. }))
            .filter(|c| matches!(c.motion, Motion::Waypoint { .. }))
            .count();
        assert_eq!(
            moves_late, 0,
            "moves while the robot's pose was stale: {during:?}"
        );
    }
    assert!(
        held_for(&robot, "no robot pose for"),
        "no hold for a stale pose"
    );

    // It comes back: the agent goes on and parks the robot at its goal.
    robot.lock().unwrap().reporting = true;
    within("the robot parks", async {
        loop {
            let p = robot.lock().unwrap().pose.unwrap();
            // At the goal pose, and the agent knows it: it holds the robot there.
            if p.distance(&spec.goal_pose) < 1.0 && held_for(&robot, "at goal") {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    let _ = stop_tx.send(true);
    let report = within("agent stop", agent).await.unwrap().unwrap();
    within("reporter stop", reporter).await.unwrap();
    assert_eq!(report.outcome, cape_agent::Outcome::Arrived, "{report:?}");
    within("the stopping agent's last hold", async {
        while !held_for(&robot, "agent stopping") {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    assert!(
        report.drops.malformed >= 1,
        "garbage poses not counted: {:?}",
        report.drops
    );
    // Every commanded waypoint is one step long at most.
    let commands = robot.lock().unwrap().commands.clone();
    let mut at = spec.start_pose;
    for c in &commands {
        if let Motion::Waypoint { x, y, theta } = c.motion {
            let to = Pose::new(x, y, theta);
            assert!(
                at.distance(&to) <= fleet.vehicle.max_step + 1e-6,
                "a waypoint {:.0} away",
                at.distance(&to)
            );
            at = to;
        }
    }
    let _ = within("adapter close", adapter.close()).await;
    let _ = within("hub close", hub.close()).await;
}

fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_millis() as u64
}
