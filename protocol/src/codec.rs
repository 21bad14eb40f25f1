//! The one encode/decode pair, the version, the size limits and the decode errors.
//!
//! Encoding is JSON (serde_json, compact, fields in declaration order), so any Zenoh client
//! can read and write the traffic. [`decode`] checks, in this order:
//!
//! 1. size: at most [`Message::MAX_BYTES`] bytes ([`DecodeError::Oversized`]);
//! 2. syntax: a JSON object ([`DecodeError::Malformed`]);
//! 3. version: `"v"` equals [`PROTOCOL_VERSION`] ([`DecodeError::UnknownVersion`]), judged
//!    before the fields so that a future version with other fields is reported as such
//!    (the bytes are read once when they are a valid message, twice when they are not);
//! 4. fields: the message's schema ([`DecodeError::Malformed`], with serde's text);
//! 5. invariants: e.g. a session open's members sorted and its id derived by the rule
//!    ([`DecodeError::Invalid`]);
//! 6. sender: the id the message claims equals the id in the key it arrived on
//!    ([`DecodeError::SpoofedSender`]).
//!
//! Unknown fields are ignored, so a later minor revision may add optional fields without a
//! version bump; renaming, removing or changing the meaning of a field bumps `"v"`.

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::id::AgentId;

/// The protocol version every message carries as `"v"`.
pub const PROTOCOL_VERSION: u32 = 1;

/// Size limit for a message, in bytes of its JSON encoding (64 KiB).
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024;

/// Size limit for a [`Decision`](crate::Decision), which embeds a whole verifier report
/// (1 MiB).
pub const MAX_DECISION_BYTES: usize = 1024 * 1024;

/// Longest utterance or instruction text, in bytes of UTF-8.
pub const MAX_TEXT_BYTES: usize = 4096;

/// Why bytes were not accepted as a message. Receivers drop such messages, count and log
/// them (design §8).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The payload is larger than the message type's limit.
    #[error("message of {len} bytes exceeds the {limit}-byte limit")]
    Oversized {
        /// Payload length in bytes.
        len: usize,
        /// The limit that applied.
        limit: usize,
    },
    /// The payload is not JSON, not an object, or does not match the message's schema.
    /// The text is serde's, naming the field when there is one.
    #[error("malformed message: {0}")]
    Malformed(String),
    /// The payload carries a protocol version this build does not speak.
    #[error("unknown protocol version {0} (this build speaks {PROTOCOL_VERSION})")]
    UnknownVersion(u64),
    /// The payload parses but breaks one of the message's invariants.
    #[error("invalid message: {0}")]
    Invalid(String),
    /// The id the message claims (its sender, or the vehicle or session it is about) is not
    /// the id in the key it arrived on.
    #[error("message claims id {msg_id:?} but arrived on the key of {key_id:?}")]
    SpoofedSender {
        /// The id segment of the key.
        key_id: String,
        /// The id the message claims.
        msg_id: String,
    },
}

/// A wire message: what [`encode`] writes and [`decode`] reads.
pub trait Message: Serialize + DeserializeOwned {
    /// Size limit for this message type, bytes.
    const MAX_BYTES: usize = MAX_MESSAGE_BYTES;

    /// The sender (`"id"`).
    fn sender(&self) -> &AgentId;

    /// The sender's sequence number (`"seq"`).
    fn seq(&self) -> u64;

    /// The protocol version the message carries (`"v"`).
    fn version(&self) -> u32;

    /// The id that must equal the id segment of the key the message travels on: the sender
    /// for most messages, the vehicle for a `VehicleState`, the addressee for an
    /// `Instruction`, the session for session traffic; `None` when the key has no id.
    fn key_id(&self) -> Option<&str>;

    /// Checks invariants beyond the schema; the error text names the field.
    fn validate(&self) -> Result<(), String> {
        Ok(())
    }
}

/// Encodes `msg` as compact JSON: the bytes to put on the wire.
///
/// Non-finite floats are not representable in JSON; serde_json writes them as `null`, which
/// the receiver rejects as malformed. Keep poses finite.
///
/// ```
/// use cape_protocol::{encode, AgentId, Pose};
/// let pose = Pose::new(AgentId::new("car_1")?, 17, 1250.0, 830.5, -90.0).at_step(42);
/// assert_eq!(
///     String::from_utf8(encode(&pose)).unwrap(),
///     r#"{"v":1,"id":"car_1","seq":17,"step":42,"x":1250.0,"y":830.5,"theta":-90.0}"#
/// );
/// # Ok::<(), cape_protocol::IdError>(())
/// ```
pub fn encode<M: Message>(msg: &M) -> Vec<u8> {
    // Our messages hold only strings, numbers, sequences and string-keyed maps, for which
    // serde_json serialisation cannot fail.
    serde_json::to_vec(msg).expect("protocol messages always serialise to JSON")
}

/// Decodes a message of type `M` that arrived on a key carrying `key_id` (from
/// [`Key::id`](crate::Key::id)); `None` skips the sender check (e.g. reading a log file).
///
/// See the [module docs](self) for the checks and their order.
///
/// ```
/// use cape_protocol::{decode, DecodeError, Pose};
/// let bytes = br#"{"v":1,"id":"car_1","seq":17,"step":42,"x":1250.0,"y":830.5,"theta":-90.0}"#;
/// let pose: Pose = decode(bytes, Some("car_1"))?;
/// assert_eq!(pose.step, Some(42));
/// assert!(matches!(
///     decode::<Pose>(bytes, Some("car_2")),
///     Err(DecodeError::SpoofedSender { .. })
/// ));
/// # Ok::<(), DecodeError>(())
/// ```
pub fn decode<M: Message>(bytes: &[u8], key_id: Option<&str>) -> Result<M, DecodeError> {
    decode_with_limit(bytes, key_id, M::MAX_BYTES)
}

/// [`decode`] with an explicit size limit in bytes instead of [`Message::MAX_BYTES`].
pub fn decode_with_limit<M: Message>(
    bytes: &[u8],
    key_id: Option<&str>,
    limit: usize,
) -> Result<M, DecodeError> {
    if bytes.len() > limit {
        return Err(DecodeError::Oversized {
            len: bytes.len(),
            limit,
        });
    }
    // One pass in the common case: the fields straight into the message, its `"v"` checked
    // after. Only bytes that do not parse as the message take a second pass, which checks
    // the syntax and reads `"v"` alone (building no JSON tree), so that a message of
    // another version is reported as such, not by the fields it lacks: the errors are those
    // of checking the version first.
    let msg: M = match serde_json::from_slice::<M>(bytes) {
        Ok(msg) => msg,
        Err(fields) => {
            check_version(bytes)?;
            return Err(DecodeError::Malformed(fields.to_string()));
        }
    };
    if msg.version() != PROTOCOL_VERSION {
        return Err(DecodeError::UnknownVersion(u64::from(msg.version())));
    }
    msg.validate().map_err(DecodeError::Invalid)?;
    if let (Some(key_id), Some(msg_id)) = (key_id, msg.key_id()) {
        if key_id != msg_id {
            return Err(DecodeError::SpoofedSender {
                key_id: key_id.to_owned(),
                msg_id: msg_id.to_owned(),
            });
        }
    }
    Ok(msg)
}

/// Checks that `bytes` are a JSON object whose `"v"` is [`PROTOCOL_VERSION`].
fn check_version(bytes: &[u8]) -> Result<(), DecodeError> {
    let version = serde_json::from_slice::<VersionField>(bytes).map_err(|e| {
        DecodeError::Malformed(if e.is_data() {
            "expected a JSON object".to_string()
        } else {
            e.to_string()
        })
    })?;
    match version.0 {
        None => Err(DecodeError::Malformed("missing field `v`".into())),
        Some(v) => match v.as_u64() {
            Some(v) if v == u64::from(PROTOCOL_VERSION) => Ok(()),
            Some(v) => Err(DecodeError::UnknownVersion(v)),
            None => Err(DecodeError::Malformed(format!(
                "field `v` must be an unsigned integer, got {v}"
            ))),
        },
    }
}

/// The `"v"` of a JSON object (the last one, if it is there more than once), every other
/// member skipped unread. Anything but an object is a data error.
struct VersionField(Option<serde_json::Value>);

impl<'de> serde::Deserialize<'de> for VersionField {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Object;
        impl<'de> serde::de::Visitor<'de> for Object {
            type Value = VersionField;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<VersionField, A::Error> {
                let mut v = None;
                while let Some(key) = map.next_key::<MemberName>()? {
                    if key.0 {
                        v = Some(map.next_value::<serde_json::Value>()?);
                    } else {
                        map.next_value::<serde::de::IgnoredAny>()?;
                    }
                }
                Ok(VersionField(v))
            }
        }
        d.deserialize_map(Object)
    }
}

/// A member's name, read only as far as whether it is `"v"` (no allocation).
struct MemberName(bool);

impl<'de> serde::Deserialize<'de> for MemberName {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Name;
        impl serde::de::Visitor<'_> for Name {
            type Value = MemberName;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a member name")
            }
            fn visit_str<E: serde::de::Error>(self, name: &str) -> Result<MemberName, E> {
                Ok(MemberName(name == "v"))
            }
        }
        d.deserialize_identifier(Name)
    }
}

/// A per-sender sequence counter: the `seq` of the next message.
///
/// `seq` is monotonic per sender and key: each publisher (pose, session traffic, log...)
/// numbers its own messages from where its counter starts. Receivers may use it to count
/// loss and drop reordered duplicates; it carries no other meaning.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SeqCounter {
    next: u64,
}

impl SeqCounter {
    /// A counter whose first value is `start`.
    pub fn starting_at(start: u64) -> Self {
        SeqCounter { next: start }
    }

    /// The next sequence number, one more than the last (saturating at `u64::MAX`, which
    /// one message per microsecond would take half a million years to reach).
    pub fn next_seq(&mut self) -> u64 {
        let s = self.next;
        self.next = self.next.saturating_add(1);
        s
    }

    /// The value the next call to [`next_seq`](Self::next_seq) returns.
    pub fn peek(&self) -> u64 {
        self.next
    }
}
