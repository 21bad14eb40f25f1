//! Decode rejects what it must, with the right typed error, and never panics.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use cape_protocol::{
    decode, decode_with_limit, encode, AgentId, Command, Decision, DecodeError, Instruction, Pose,
    SessionMsg, SessionOpen, Tick, VehicleState, MAX_DECISION_BYTES, MAX_MESSAGE_BYTES,
};
use proptest::prelude::*;

const POSE: &str = r#"{"v":1,"id":"car_1","seq":17,"step":42,"x":1250.0,"y":830.5,"theta":-90.0}"#;

fn id(s: &str) -> AgentId {
    AgentId::new(s).unwrap()
}

fn open_json(patch: impl FnOnce(&mut serde_json::Value)) -> (Vec<u8>, String) {
    let open = SessionOpen::new(id("car_1"), 3, 0, [id("car_2")], Some(42), None, 2000);
    let sid = open.session.to_string();
    let mut v = serde_json::to_value(SessionMsg::Open(open)).unwrap();
    patch(&mut v);
    (serde_json::to_vec(&v).unwrap(), sid)
}

#[test]
fn oversized() {
    let mut big = POSE.trim_end_matches('}').to_string();
    big.push_str(",\"pad\":\"");
    big.push_str(&"x".repeat(MAX_MESSAGE_BYTES));
    big.push_str("\"}");
    assert_eq!(
        decode::<Pose>(big.as_bytes(), Some("car_1")),
        Err(DecodeError::Oversized {
            len: big.len(),
            limit: MAX_MESSAGE_BYTES
        })
    );
    // The same bytes pass with a larger explicit limit (the padding field is ignored).
    assert!(decode_with_limit::<Pose>(big.as_bytes(), Some("car_1"), big.len()).is_ok());
    // A smaller limit applies too.
    assert!(matches!(
        decode_with_limit::<Pose>(POSE.as_bytes(), None, 10),
        Err(DecodeError::Oversized { limit: 10, .. })
    ));
    // Decisions carry whole reports and have a larger limit.
    assert!(matches!(
        decode::<Decision>(big.as_bytes(), None),
        Err(DecodeError::Malformed(_))
    ));
    let huge = vec![b' '; MAX_DECISION_BYTES + 1];
    assert!(matches!(
        decode::<Decision>(&huge, None),
        Err(DecodeError::Oversized { .. })
    ));
}

#[test]
fn malformed() {
    for (bytes, needle) in [
        (&b""[..], "EOF"),
        (b"not json", "expected"),
        (b"[1, \"car_1\", 17]", "expected a JSON object"),
        (b"\"v\"", "expected a JSON object"),
        (br#"{"id":"car_1"}"#, "missing field `v`"),
        // Only the object's own "v" is its version, not one inside a member.
        (br#"{"id":"car_1","extra":{"v":1}}"#, "missing field `v`"),
        (
            br#"{"v":1,"id":"car_1","seq":17,"x":1.0,"y":2.0,"theta":0.0"#,
            "EOF",
        ),
        (br#"{"v":"1","id":"car_1"}"#, "unsigned integer"),
        (br#"{"v":-1,"id":"car_1"}"#, "unsigned integer"),
        (br#"{"v":1.0,"id":"car_1"}"#, "unsigned integer"),
        (
            br#"{"v":1,"id":"car_1","seq":17,"x":1.0,"y":2.0}"#,
            "missing field `theta`",
        ),
        (
            br#"{"v":1,"id":"car_1","seq":17,"x":"1","y":2.0,"theta":0.0}"#,
            "invalid type",
        ),
        (
            br#"{"v":1,"id":"car_1","seq":-3,"x":1.0,"y":2.0,"theta":0.0}"#,
            "invalid value",
        ),
        (
            br#"{"v":1,"id":"car/1","seq":1,"x":1.0,"y":2.0,"theta":0.0}"#,
            "contains '/'",
        ),
        (
            br#"{"v":1,"id":"","seq":1,"x":1.0,"y":2.0,"theta":0.0}"#,
            "empty",
        ),
        (
            br#"{"v":1,"id":"car_1","seq":1,"x":null,"y":2.0,"theta":0.0}"#,
            "invalid type",
        ),
        (
            br#"{"v":1,"id":"car_1","seq":1,"x":1e999,"y":2.0,"theta":0.0}"#,
            "number out of range",
        ),
        (
            br#"{"v":1,"id":"car_1","seq":17,"x":1.0,"y":2.0,"theta":0.0} trailing"#,
            "trailing",
        ),
    ] {
        match decode::<Pose>(bytes, None) {
            Err(DecodeError::Malformed(m)) => {
                assert!(
                    m.contains(needle),
                    "{:?}: {m:?} lacks {needle:?}",
                    String::from_utf8_lossy(bytes)
                )
            }
            other => panic!("{:?}: {other:?}", String::from_utf8_lossy(bytes)),
        }
    }
    // A session message needs a known tag.
    let m = decode::<SessionMsg>(br#"{"type":"shout","v":1,"id":"car_1","seq":1}"#, None);
    assert!(matches!(m, Err(DecodeError::Malformed(e)) if e.contains("unknown variant `shout`")));
    let m = decode::<SessionMsg>(br#"{"v":1,"id":"car_1","seq":1}"#, None);
    assert!(matches!(m, Err(DecodeError::Malformed(e)) if e.contains("missing field `type`")));
}

#[test]
fn unknown_version_is_reported_before_the_schema() {
    assert_eq!(
        decode::<Pose>(br#"{"v":2,"whatever":true}"#, Some("car_1")),
        Err(DecodeError::UnknownVersion(2))
    );
    assert_eq!(
        decode::<Pose>(
            br#"{"v":0,"id":"car_1","seq":1,"x":1.0,"y":2.0,"theta":0.0}"#,
            None
        ),
        Err(DecodeError::UnknownVersion(0))
    );
}

#[test]
fn unknown_fields_are_ignored() {
    let p: Pose = decode(
        br#"{"v":1,"id":"car_1","seq":1,"x":1.0,"y":2.0,"theta":0.0,"speed":3.5}"#,
        Some("car_1"),
    )
    .unwrap();
    assert_eq!(p.x, 1.0);
    // Integers are accepted for float fields (Python clients write 1250, not 1250.0).
    let p: Pose = decode(
        br#"{"v":1,"id":"car_1","seq":1,"x":1250,"y":2,"theta":-90}"#,
        None,
    )
    .unwrap();
    assert_eq!((p.x, p.theta), (1250.0, -90.0));
}

#[test]
fn spoofed_sender() {
    assert_eq!(
        decode::<Pose>(POSE.as_bytes(), Some("car_2")),
        Err(DecodeError::SpoofedSender {
            key_id: "car_2".into(),
            msg_id: "car_1".into()
        })
    );
    // No key id: no check (reading a log file).
    assert!(decode::<Pose>(POSE.as_bytes(), None).is_ok());

    let (open, sid) = open_json(|_| {});
    assert!(decode::<SessionMsg>(&open, Some(&sid)).is_ok());
    assert!(matches!(
        decode::<SessionMsg>(&open, Some("s0-0000000000000000")),
        Err(DecodeError::SpoofedSender { .. })
    ));

    let instr = br#"{"v":1,"id":"operator","seq":0,"to":"car_1","text":"go"}"#;
    assert!(decode::<Instruction>(instr, Some("car_1")).is_ok());
    assert!(matches!(
        decode::<Instruction>(instr, Some("operator")),
        Err(DecodeError::SpoofedSender { .. })
    ));

    let state = br#"{"v":1,"id":"sim","seq":84,"vehicle":"car_1","step":42,"x":1.0,"y":2.0,"theta":0.0,"status":"arrived"}"#;
    assert!(decode::<VehicleState>(state, Some("car_1")).is_ok());
    assert!(matches!(
        decode::<VehicleState>(state, Some("sim")),
        Err(DecodeError::SpoofedSender { .. })
    ));

    let cmd = br#"{"v":1,"id":"car_1","seq":1,"step":1,"motion":{"type":"hold"}}"#;
    assert!(matches!(
        decode::<Command>(cmd, Some("car_2")),
        Err(DecodeError::SpoofedSender { .. })
    ));

    // The clock key has no id; any key id passed is not compared.
    let tick = br#"{"v":1,"id":"sim","seq":1,"step":1,"deadline_ms":100}"#;
    assert!(decode::<Tick>(tick, None).is_ok());
}

#[test]
fn invalid_session_opens() {
    type Patch = Box<dyn FnOnce(&mut serde_json::Value)>;
    let cases: Vec<(Patch, &str)> = vec![
        (
            Box::new(|v| v["members"] = serde_json::json!(["car_2", "car_1"])),
            "sorted",
        ),
        (
            Box::new(|v| v["members"] = serde_json::json!(["car_1", "car_1"])),
            "sorted",
        ),
        (
            Box::new(|v| v["members"] = serde_json::json!(["car_1"])),
            "2 to 32",
        ),
        (
            Box::new(|v| v["id"] = serde_json::json!("car_9")),
            "not in `members`",
        ),
        (
            Box::new(|v| v["session"] = serde_json::json!("s0-0000000000000000")),
            "does not follow the rule",
        ),
        (
            Box::new(|v| v["round"] = serde_json::json!(1)),
            "does not follow the rule",
        ),
        (
            Box::new(|v| v["step"] = serde_json::json!(43)),
            "does not follow the rule",
        ),
        (
            Box::new(|v| v["turn_order"] = serde_json::json!(["car_2", "car_1"])),
            "`turn_order`",
        ),
        (
            Box::new(|v| v["turn_ms"] = serde_json::json!(0)),
            "`turn_ms`",
        ),
        (
            Box::new(|v| v["turn_ms"] = serde_json::json!(60_001)),
            "`turn_ms`",
        ),
    ];
    for (patch, needle) in cases {
        let (bytes, _) = open_json(patch);
        match decode::<SessionMsg>(&bytes, None) {
            Err(DecodeError::Invalid(m)) => assert!(m.contains(needle), "{m:?} lacks {needle:?}"),
            other => panic!("{needle}: {other:?}"),
        }
    }
}

#[test]
fn invalid_texts() {
    let long = "x".repeat(cape_protocol::MAX_TEXT_BYTES + 1);
    let u = format!(
        r#"{{"type":"utterance","v":1,"id":"car_2","seq":8,"session":"s0-97dd1f264c8e79df","turn":1,"text":"{long}"}}"#
    );
    assert!(
        matches!(decode::<SessionMsg>(u.as_bytes(), None), Err(DecodeError::Invalid(m)) if m.contains("`text`"))
    );
    let u = r#"{"type":"utterance","v":1,"id":"car_2","seq":8,"session":"s0-97dd1f264c8e79df","turn":32,"text":"hi"}"#;
    assert!(
        matches!(decode::<SessionMsg>(u.as_bytes(), None), Err(DecodeError::Invalid(m)) if m.contains("`turn`"))
    );
    let i = format!(r#"{{"v":1,"id":"operator","seq":0,"to":"car_1","text":"{long}"}}"#);
    assert!(matches!(
        decode::<Instruction>(i.as_bytes(), None),
        Err(DecodeError::Invalid(_))
    ));
}

#[test]
fn a_pose_declares_at_most_max_yields_peers() {
    let ids = |n: usize| -> String {
        (0..n)
            .map(|i| format!("\"car_{i}\""))
            .collect::<Vec<_>>()
            .join(",")
    };
    let pose = |n: usize| {
        format!(
            r#"{{"v":1,"id":"car_1","seq":3,"step":2,"x":1.0,"y":2.0,"theta":0.0,"yields_to":[{}]}}"#,
            ids(n)
        )
    };
    let ok: Pose = decode(pose(cape_protocol::MAX_YIELDS).as_bytes(), Some("car_1")).unwrap();
    assert_eq!(ok.yields_to.len(), cape_protocol::MAX_YIELDS);
    assert_eq!(ok.yields_to[1], id("car_1"));
    let too_many = pose(cape_protocol::MAX_YIELDS + 1);
    assert!(
        matches!(decode::<Pose>(too_many.as_bytes(), Some("car_1")), Err(DecodeError::Invalid(m)) if m.contains("`yields_to`"))
    );
    let bad_id =
        r#"{"v":1,"id":"car_1","seq":3,"x":1.0,"y":2.0,"theta":0.0,"yields_to":["car/2"]}"#;
    assert!(decode::<Pose>(bad_id.as_bytes(), Some("car_1")).is_err());
    // Without the field a pose yields to no one, and says nothing of it on the wire.
    let plain = Pose::new(id("car_1"), 3, 1.0, 2.0, 0.0);
    assert!(!String::from_utf8(encode(&plain))
        .unwrap()
        .contains("yields_to"));
}

#[test]
fn errors_read_well() {
    assert_eq!(
        DecodeError::SpoofedSender {
            key_id: "car_2".into(),
            msg_id: "car_1".into()
        }
        .to_string(),
        "message claims id \"car_1\" but arrived on the key of \"car_2\""
    );
    assert_eq!(
        DecodeError::UnknownVersion(2).to_string(),
        "unknown protocol version 2 (this build speaks 1)"
    );
}

fn golden_samples() -> Vec<Vec<u8>> {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| std::fs::read(e.unwrap().path()).unwrap())
        .collect();
    v.sort();
    v
}

fn decode_all(bytes: &[u8]) {
    let _ = decode::<Pose>(bytes, Some("car_1"));
    let _ = decode::<SessionMsg>(bytes, Some("s0-97dd1f264c8e79df"));
    let _ = decode::<Decision>(bytes, None);
    let _ = decode::<Instruction>(bytes, Some("car_1"));
    let _ = decode::<Tick>(bytes, None);
    let _ = decode::<VehicleState>(bytes, Some("car_1"));
    let _ = decode::<Command>(bytes, Some("car_1"));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        decode_all(&bytes);
    }

    #[test]
    fn mutated_golden_never_panics(
        pick in any::<prop::sample::Index>(),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
    ) {
        let samples = golden_samples();
        let mut bytes = pick.get(&samples).clone();
        for (at, b) in edits {
            let i = at.index(bytes.len());
            bytes[i] = b;
        }
        let keep = cut.index(bytes.len() + 1);
        bytes.truncate(keep);
        decode_all(&bytes);
    }

    #[test]
    fn deep_nesting_never_panics(depth in 0usize..2000, open in prop::sample::select(vec!['[', '{'])) {
        let mut s = String::from(r#"{"v":1,"report":"#);
        for _ in 0..depth {
            s.push(open);
            if open == '{' { s.push_str("\"a\":"); }
        }
        decode_all(s.as_bytes());
    }

    #[test]
    fn pose_round_trips(
        seq in any::<u64>(),
        step in proptest::option::of(any::<u64>()),
        stamp in proptest::option::of(any::<u64>()),
        x in -1e9f64..1e9, y in -1e9f64..1e9, theta in -180f64..180.0,
        yields in proptest::collection::vec(0u8..100, 0..5),
    ) {
        let mut p = Pose::new(id("car_1"), seq, x, y, theta)
            .yielding_to(yields.iter().map(|n| id(&format!("car_{n}"))).collect());
        p.step = step;
        p.stamp_ms = stamp;
        let back: Pose = decode(&encode(&p), Some("car_1")).unwrap();
        prop_assert_eq!(back, p);
    }
}
