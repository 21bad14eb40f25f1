//! The wire decoder's invariants (target `wire_decode`; mirrored by
//! `protocol/tests/fuzz_mirror.rs`).
//!
//! An input is a payload, optionally followed by a NUL byte and the id segment of the key
//! it "arrived on" (no JSON text contains a raw NUL, so the split is unambiguous). The
//! payload goes through [`decode`] as every message type the protocol crate has, and for
//! each:
//!
//! - decoding never panics;
//! - with a key id, the result is the key-less result, except that a message whose
//!   [`Message::key_id`] differs from the key's is [`DecodeError::SpoofedSender`] naming both
//!   (the sender check comes last, so every other error is the same);
//! - a decoded message is valid ([`Message::validate`]) and carries valid ids;
//! - it re-encodes with [`encode`], and those bytes decode, on the message's own key id, to
//!   an equal message that encodes to the same bytes; on any other key id they are
//!   [`DecodeError::SpoofedSender`].
//!
//! The payload also goes through [`decode_robot_pose`] (the robot adapter's pose, which is
//! not a fleet [`Message`]: no version, id or key): a decoded pose is finite, and its JSON
//! (serde_json, as the adapter's reference writes it) decodes to an equal pose.

use std::fmt::Debug;

use cape_protocol::{
    decode, decode_robot_pose, encode, AgentId, ClockSync, Command, Decision, DecodeError,
    Instruction, Message, Pose, SessionMsg, Tick, VehicleState,
};

/// Splits an input into the payload and the key id after its last NUL, if any (taken as
/// UTF-8, invalid sequences replaced).
pub fn split(data: &[u8]) -> (&[u8], Option<String>) {
    match data.iter().rposition(|&b| b == 0) {
        Some(i) => (
            &data[..i],
            Some(String::from_utf8_lossy(&data[i + 1..]).into_owned()),
        ),
        None => (data, None),
    }
}

/// Checks every invariant of the module docs on one input, for every message type; panics
/// on the first that breaks. Returns how many types decoded the payload.
pub fn check(data: &[u8]) -> usize {
    let (payload, key) = split(data);
    let key = key.as_deref();
    [
        check_as::<Pose>(payload, key),
        check_as::<Command>(payload, key),
        check_as::<Tick>(payload, key),
        check_as::<VehicleState>(payload, key),
        check_as::<Decision>(payload, key),
        check_as::<Instruction>(payload, key),
        check_as::<SessionMsg>(payload, key),
        check_as::<ClockSync>(payload, key),
        check_robot_pose(payload),
    ]
    .into_iter()
    .filter(|&ok| ok)
    .count()
}

/// The invariants for message type `M`; true when the payload decoded as one.
fn check_as<M: Message + PartialEq + Debug>(payload: &[u8], key: Option<&str>) -> bool {
    let name = std::any::type_name::<M>();
    let free = decode::<M>(payload, None);
    if let Some(key) = key {
        let keyed = decode::<M>(payload, Some(key));
        match (&free, msg_key(&free)) {
            (Ok(_), Some(own)) if own != key => assert_eq!(
                keyed,
                Err(DecodeError::SpoofedSender {
                    key_id: key.to_owned(),
                    msg_id: own,
                }),
                "{name}: decoded on key id {key:?}"
            ),
            _ => assert_eq!(keyed, free, "{name}: decoded on key id {key:?}"),
        }
    }
    let Ok(msg) = free else {
        return false;
    };
    if let Err(e) = msg.validate() {
        panic!("{name}: decode accepted an invalid message ({e}): {msg:?}");
    }
    assert!(
        AgentId::new(msg.sender().as_str()).is_ok(),
        "{name}: invalid sender {:?}",
        msg.sender()
    );
    let _ = msg.seq();

    let bytes = encode(&msg);
    let own = msg.key_id().map(str::to_owned);
    match decode::<M>(&bytes, own.as_deref()) {
        Ok(back) => {
            assert_eq!(
                back, msg,
                "{name}: re-encoded message decodes to another value"
            );
            assert_eq!(
                encode(&back),
                bytes,
                "{name}: encoding is not stable over a round trip"
            );
        }
        Err(e) => panic!(
            "{name}: re-encoded message does not decode ({e}): {}",
            String::from_utf8_lossy(&bytes)
        ),
    }
    if let Some(own) = own {
        let other = format!("{own}_");
        assert_eq!(
            decode::<M>(&bytes, Some(&other)),
            Err(DecodeError::SpoofedSender {
                key_id: other.clone(),
                msg_id: own,
            }),
            "{name}: re-encoded message accepted on another key id"
        );
    }
    true
}

/// The robot pose's invariants; true when the payload decoded as one.
fn check_robot_pose(payload: &[u8]) -> bool {
    let Ok(pose) = decode_robot_pose(payload) else {
        return false;
    };
    assert!(
        pose.x.is_finite() && pose.y.is_finite() && pose.theta.is_finite(),
        "robot pose: decode accepted a non-finite pose {pose:?}"
    );
    let bytes = match serde_json::to_vec(&pose) {
        Ok(b) => b,
        Err(e) => panic!("robot pose: {pose:?} does not encode: {e}"),
    };
    assert_eq!(
        decode_robot_pose(&bytes),
        Ok(pose),
        "robot pose: re-encoded pose decodes otherwise: {}",
        String::from_utf8_lossy(&bytes)
    );
    true
}

/// The key id a decoded message must arrive on.
fn msg_key<M: Message>(r: &Result<M, DecodeError>) -> Option<String> {
    r.as_ref().ok().and_then(|m| m.key_id().map(str::to_owned))
}
