//! Golden wire vectors: `tests/golden/<name>.json` holds the exact bytes `encode` writes for
//! one example of each message (plus a trailing newline). Decoding the file gives the value
//! back. Run with `CAPE_BLESS=1` to rewrite the files after an intentional format change
//! (and say so in the changelog: it is a wire change).

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use std::path::PathBuf;

use cape_protocol::{
    decode, encode, AgentId, Backends, ClockSync, CloseReason, Command, Decision, HeardUtterance,
    InferredGoal, Instruction, Message, Motion, Pose, SessionClose, SessionId, SessionMsg,
    SessionOpen, StepBackend, Tick, Utterance, VehicleState, VehicleStatus, PROTOCOL_VERSION,
};
use serde_json::json;

fn id(s: &str) -> AgentId {
    AgentId::new(s).unwrap()
}

fn open() -> SessionOpen {
    SessionOpen::new(id("car_1"), 3, 0, [id("car_2")], Some(42), None, 2000)
}

fn sid() -> SessionId {
    open().session
}

fn check<M: Message + PartialEq + std::fmt::Debug>(name: &str, msg: &M, key_id: Option<&str>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(format!("{name}.json"));
    let mut encoded = encode(msg);
    if std::env::var_os("CAPE_BLESS").is_some() {
        let mut bytes = encoded.clone();
        bytes.push(b'\n');
        std::fs::write(&path, bytes).unwrap();
    }
    let golden = std::fs::read(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (run with CAPE_BLESS=1 to create)", path.display()));
    let golden = golden.strip_suffix(b"\n").unwrap_or(&golden).to_vec();
    assert_eq!(
        String::from_utf8(std::mem::take(&mut encoded)).unwrap(),
        String::from_utf8(golden.clone()).unwrap(),
        "{name}: encode differs from golden"
    );
    let decoded: M = decode(&golden, key_id).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(&decoded, msg, "{name}: decode differs from value");
}

#[test]
fn pose_sim() {
    let p = Pose::new(id("car_1"), 17, 1250.0, 830.5, -90.0).at_step(42);
    check("pose", &p, Some("car_1"));
}

#[test]
fn pose_live() {
    let p = Pose::new(id("robot_7"), 90210, 312.25, -4.0, 179.5).stamped(1_733_990_400_123);
    check("pose_live", &p, Some("robot_7"));
}

#[test]
fn pose_parked() {
    let p = Pose::new(id("robot_7"), 90211, 880.0, 310.0, -90.0)
        .stamped(1_733_990_400_323)
        .parked_for_good(true);
    check("pose_parked", &p, Some("robot_7"));
}

#[test]
fn pose_yielding() {
    let p = Pose::new(id("car_2"), 57, 2356.9, 890.3, -178.0)
        .at_step(57)
        .yielding_to(vec![id("car_1")]);
    check("pose_yielding", &p, Some("car_2"));
}

#[test]
fn clock_ping_and_answer() {
    let ping = ClockSync::ping(id("car_1"), 4, 5_120, 1_733_990_400_123);
    check("clock_ping", &ping, Some("car_1"));
    let answer =
        ClockSync::ping(id("car_2"), 9, 81_234, 1_733_990_400_131).answering(id("car_1"), 5_120);
    check("clock_answer", &answer, Some("car_2"));
}

#[test]
fn session_open() {
    check(
        "session_open",
        &SessionMsg::Open(open()),
        Some(sid().as_str()),
    );
}

#[test]
fn session_open_three_live() {
    let o = SessionOpen::new(
        id("car_3"),
        0,
        2,
        [id("car_1"), id("car_2")],
        None,
        Some(1_733_990_400_123),
        1500,
    );
    check(
        "session_open_live",
        &SessionMsg::Open(o.clone()),
        Some(o.session.as_str()),
    );
}

#[test]
fn utterance() {
    let u = SessionMsg::Utterance(Utterance {
        v: PROTOCOL_VERSION,
        id: id("car_2"),
        seq: 8,
        session: sid(),
        turn: 1,
        text: "Heading to the upper left; I will wait for you to pass.".into(),
    });
    check("utterance", &u, Some(sid().as_str()));
}

#[test]
fn session_close() {
    let c = SessionMsg::Close(SessionClose {
        v: PROTOCOL_VERSION,
        id: id("car_1"),
        seq: 9,
        session: sid(),
        reason: CloseReason::Completed,
        detail: None,
    });
    check("session_close", &c, Some(sid().as_str()));
    let c = SessionMsg::Close(SessionClose {
        v: PROTOCOL_VERSION,
        id: id("car_2"),
        seq: 10,
        session: sid(),
        reason: CloseReason::Superseded,
        detail: Some("superseded by s1-0011223344556677".into()),
    });
    check("session_close_superseded", &c, Some(sid().as_str()));
}

#[test]
fn decision() {
    let d = Decision {
        v: PROTOCOL_VERSION,
        id: id("car_1"),
        seq: 4,
        step: Some(42),
        stamp_ms: None,
        session: Some(sid()),
        utterances: vec![
            HeardUtterance {
                turn: 0,
                speaker: id("car_1"),
                text: "Heading to the exit on the right; I will go first.".into(),
            },
            HeardUtterance {
                turn: 1,
                speaker: id("car_2"),
                text: "Heading to the upper left; I will wait for you to pass.".into(),
            },
        ],
        inferred_goals: vec![InferredGoal {
            peer: id("car_2"),
            goal: Some("3".into()),
            confidence: Some(0.8),
            reason: Some("moving towards 3; said upper left".into()),
        }],
        instruction: "Go first along the lower route.".into(),
        program: "select_path(1, \"car_1\")\nwait(0, 1, \"car_1\")".into(),
        backend: Backends {
            utterance: Some(StepBackend::new("offline")),
            goal: Some(StepBackend::new("offline")),
            instruction: Some(StepBackend::new("offline")),
            program: Some(StepBackend {
                backend: "offline".into(),
                fallback: Some("openai: timeout after 30 s".into()),
                model: None,
                latency_ms: Some(3),
                tokens: None,
            }),
        },
        report: json!({
            "lines": [
                {"line": 1, "text": "select_path(1, \"car_1\")", "status": "accepted", "reason": null},
                {"line": 2, "text": "wait(0, 1, \"car_1\")", "status": "accepted", "reason": null}
            ],
            "selected": 1,
            "timeline": [[400.0, 300.0, 90.0], [400.0, 300.0, 90.0], [400.0, 450.0, 90.0]],
            "unresolved_conflicts": []
        }),
    };
    check("decision", &d, Some("car_1"));
}

#[test]
fn instruction() {
    let i = Instruction {
        v: PROTOCOL_VERSION,
        id: id("operator"),
        seq: 0,
        to: id("car_1"),
        text: "Keep to the right of island_1.".into(),
    };
    check("instruction", &i, Some("car_1"));
}

#[test]
fn tick() {
    let t = Tick {
        v: PROTOCOL_VERSION,
        id: id("sim"),
        seq: 42,
        step: 42,
        deadline_ms: 5000,
    };
    check("tick", &t, None);
}

#[test]
fn vehicle_state() {
    let s = VehicleState {
        v: PROTOCOL_VERSION,
        id: id("sim"),
        seq: 84,
        vehicle: id("car_1"),
        step: 42,
        x: 1250.0,
        y: 830.5,
        theta: -90.0,
        status: VehicleStatus::Active,
    };
    check("vehicle_state", &s, Some("car_1"));
}

#[test]
fn command() {
    let c = Command {
        v: PROTOCOL_VERSION,
        id: id("car_1"),
        seq: 42,
        step: 42,
        motion: Motion::Waypoint {
            x: 1250.0,
            y: 980.5,
            theta: 90.0,
        },
    };
    check("command_waypoint", &c, Some("car_1"));
    let c = Command {
        v: PROTOCOL_VERSION,
        id: id("car_1"),
        seq: 43,
        step: 43,
        motion: Motion::Hold {
            reason: Some("negotiating".into()),
        },
    };
    check("command_hold", &c, Some("car_1"));
}

#[test]
fn every_golden_file_is_checked() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "clock_answer.json",
            "clock_ping.json",
            "command_hold.json",
            "command_waypoint.json",
            "decision.json",
            "instruction.json",
            "pose.json",
            "pose_live.json",
            "pose_parked.json",
            "pose_yielding.json",
            "session_close.json",
            "session_close_superseded.json",
            "session_open.json",
            "session_open_live.json",
            "tick.json",
            "utterance.json",
            "vehicle_state.json",
        ]
    );
}
