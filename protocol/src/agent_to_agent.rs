//! Messages agents send each other: pose announcements and negotiation session traffic.
//!
//! Only language crosses the wire during negotiation (design §7.6): an [`Utterance`] carries
//! text and nothing else, no goal, no path, no structured intent.

use serde::{Deserialize, Serialize};

use crate::codec::{Message, MAX_TEXT_BYTES, PROTOCOL_VERSION};
use crate::id::{AgentId, SessionId};
use crate::session::{canonical_members, derive_session_id, turn_order};

/// Largest number of members of one session.
pub const MAX_MEMBERS: usize = 32;

/// Longest turn deadline a session may set, milliseconds.
pub const MAX_TURN_MS: u64 = 60_000;

/// An agent's pose, published on `cape/<fleet>/agent/<id>/pose` every step (live robots:
/// at `pose_hz`).
///
/// | field | type | meaning |
/// |---|---|---|
/// | `v` | u32 | protocol version, 1 |
/// | `id` | string | the agent |
/// | `seq` | u64 | sender's sequence number |
/// | `step` | u64, optional | execution step (simulation); absent on live robots |
/// | `stamp_ms` | u64, optional | sender's clock, ms (live robots); absent in simulation |
/// | `x`, `y` | f64 | position, map frame (origin top-left, +y down), map units |
/// | `theta` | f64 | heading, degrees, 0° = +x, +90° = +y, in (-180, 180] |
/// | `parked` | bool, optional | `true`: parked at its goal, it will not move again (default `false`) |
/// | `yields_to` | array of ids, optional | the peers its latest negotiated rounds let go before it (default none; at most [`MAX_YIELDS`]) |
///
/// ```
/// use cape_protocol::{decode, encode, Pose};
/// let json = r#"{"v":1,"id":"car_1","seq":17,"step":42,"x":1250.0,"y":830.5,"theta":-90.0}"#;
/// let pose: Pose = decode(json.as_bytes(), Some("car_1"))?;
/// assert_eq!((pose.x, pose.y, pose.theta), (1250.0, 830.5, -90.0));
/// assert_eq!(pose.stamp_ms, None);
/// assert_eq!(encode(&pose), json.as_bytes());
/// # Ok::<(), cape_protocol::DecodeError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Protocol version, [`PROTOCOL_VERSION`].
    pub v: u32,
    /// The agent whose pose this is (the sender).
    pub id: AgentId,
    /// Sender's sequence number.
    pub seq: u64,
    /// Execution step in simulation; absent on live robots.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<u64>,
    /// Sender's clock in milliseconds (live robots); absent in simulation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stamp_ms: Option<u64>,
    /// Position along +x (right), map units.
    pub x: f64,
    /// Position along +y (down), map units.
    pub y: f64,
    /// Heading in degrees, 0° = +x, +90° = +y.
    pub theta: f64,
    /// The sender is parked at its goal and will not move again while it runs: a promise
    /// that lets a peer take it exactly where it is, however late its poses come.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub parked: bool,
    /// The peers the sender's latest negotiated rounds let go before it. A pair's right of
    /// way by negotiation is what both of its poses declare, so both sides read it alike
    /// even when one of them missed the end of a round.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub yields_to: Vec<AgentId>,
}

/// Most peers one pose may declare it yields to ([`Pose::yields_to`]).
pub const MAX_YIELDS: usize = 64;

impl Pose {
    /// A pose with neither `step` nor `stamp_ms`.
    pub fn new(id: AgentId, seq: u64, x: f64, y: f64, theta: f64) -> Self {
        Pose {
            v: PROTOCOL_VERSION,
            id,
            seq,
            step: None,
            stamp_ms: None,
            x,
            y,
            theta,
            parked: false,
            yields_to: Vec::new(),
        }
    }

    /// The same pose, declaring that the sender yields to `peers` (see [`Pose::yields_to`]).
    pub fn yielding_to(mut self, peers: Vec<AgentId>) -> Self {
        self.yields_to = peers;
        self
    }

    /// The same pose, marked parked for good when `parked` (see [`Pose::parked`]).
    pub fn parked_for_good(mut self, parked: bool) -> Self {
        self.parked = parked;
        self
    }

    /// The same pose, taken at execution step `step`.
    pub fn at_step(mut self, step: u64) -> Self {
        self.step = Some(step);
        self
    }

    /// The same pose, stamped `stamp_ms` on the sender's clock.
    pub fn stamped(mut self, stamp_ms: u64) -> Self {
        self.stamp_ms = Some(stamp_ms);
        self
    }

    /// Euclidean distance between the two positions, map units.
    pub fn distance(&self, other: &Pose) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }
}

impl Message for Pose {
    fn sender(&self) -> &AgentId {
        &self.id
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn version(&self) -> u32 {
        self.v
    }
    fn key_id(&self) -> Option<&str> {
        Some(self.id.as_str())
    }
    fn validate(&self) -> Result<(), String> {
        if self.yields_to.len() > MAX_YIELDS {
            return Err(format!(
                "`yields_to` has {} entries; at most {MAX_YIELDS} are allowed",
                self.yields_to.len()
            ));
        }
        Ok(())
    }
}

/// A clock exchange, on `cape/<fleet>/agent/<id>/clock` (live agents, about once a second).
///
/// Every message is a *ping*: `ping_ms` is a reading of the sender's own local clock, which
/// means nothing to anyone else and is only echoed back. A message with `echo` is also a
/// reply to the ping of agent `echo.to`, sent at once on receipt. From the reply, the agent
/// that pinged at its local time `t1 = echo.ping_ms` and hears the answer at `t2` knows that
/// the replier's pose clock read `stamp_ms` at some moment between the two; so for a pose
/// that peer stamps `σ` later, sent at local time `σ − θ` (θ the replier's clock minus the
/// local one, θ ≤ `stamp_ms − t1`), the pose's age at local time `now` is at most
/// `now − σ + stamp_ms − t1`: a bound on how old its poses are, whatever its clock says,
/// that no shared latency figure has to supply.
///
/// | field | type | meaning |
/// |---|---|---|
/// | `v` | u32 | protocol version, 1 |
/// | `id` | string | the sender |
/// | `seq` | u64 | sender's sequence number |
/// | `ping_ms` | u64 | sender's local clock, ms (opaque: echoed back) |
/// | `stamp_ms` | u64 | sender's pose clock (what its poses' `stamp_ms` read), ms |
/// | `echo` | object, optional | `{to, ping_ms}`: answers `to`'s ping of that `ping_ms` |
///
/// ```
/// use cape_protocol::{decode, ClockSync};
/// let json = r#"{"v":1,"id":"car_2","seq":4,"ping_ms":81234,"stamp_ms":1797498338560,"echo":{"to":"car_1","ping_ms":5120}}"#;
/// let m: ClockSync = decode(json.as_bytes(), Some("car_2"))?;
/// assert_eq!(m.echo.map(|e| (e.to.to_string(), e.ping_ms)), Some(("car_1".into(), 5120)));
/// # Ok::<(), cape_protocol::DecodeError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClockSync {
    /// Protocol version, [`PROTOCOL_VERSION`].
    pub v: u32,
    /// The sender.
    pub id: AgentId,
    /// Sender's sequence number.
    pub seq: u64,
    /// The sender's local clock, ms: echoed back by whoever answers.
    pub ping_ms: u64,
    /// The sender's pose clock, ms.
    pub stamp_ms: u64,
    /// The ping this message answers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub echo: Option<ClockEcho>,
}

/// The ping a [`ClockSync`] answers.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClockEcho {
    /// Whose ping.
    pub to: AgentId,
    /// Its `ping_ms`, as received.
    pub ping_ms: u64,
}

impl ClockSync {
    /// A ping from `id`.
    pub fn ping(id: AgentId, seq: u64, ping_ms: u64, stamp_ms: u64) -> Self {
        ClockSync {
            v: PROTOCOL_VERSION,
            id,
            seq,
            ping_ms,
            stamp_ms,
            echo: None,
        }
    }

    /// This ping answering `to`'s ping `their_ping_ms`.
    pub fn answering(mut self, to: AgentId, their_ping_ms: u64) -> Self {
        self.echo = Some(ClockEcho {
            to,
            ping_ms: their_ping_ms,
        });
        self
    }
}

impl Message for ClockSync {
    fn sender(&self) -> &AgentId {
        &self.id
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn version(&self) -> u32 {
        self.v
    }
    fn key_id(&self) -> Option<&str> {
        Some(self.id.as_str())
    }
}

/// Everything sent on a session key `cape/<fleet>/session/<session>`, tagged by `"type"`.
///
/// The tag comes first, then the fields of the variant:
/// `{"type":"open",...}`, `{"type":"utterance",...}`, `{"type":"close",...}`.
/// [`decode`](crate::decode) checks that the message's `session` equals the key's id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
#[non_exhaustive]
pub enum SessionMsg {
    /// Opens a session and fixes its members and turn order.
    Open(SessionOpen),
    /// One member's turn.
    Utterance(Utterance),
    /// Ends a session early or marks it completed.
    Close(SessionClose),
}

impl SessionMsg {
    /// The session the message belongs to.
    pub fn session(&self) -> &SessionId {
        match self {
            SessionMsg::Open(m) => &m.session,
            SessionMsg::Utterance(m) => &m.session,
            SessionMsg::Close(m) => &m.session,
        }
    }
}

impl Message for SessionMsg {
    fn sender(&self) -> &AgentId {
        match self {
            SessionMsg::Open(m) => &m.id,
            SessionMsg::Utterance(m) => &m.id,
            SessionMsg::Close(m) => &m.id,
        }
    }
    fn seq(&self) -> u64 {
        match self {
            SessionMsg::Open(m) => m.seq,
            SessionMsg::Utterance(m) => m.seq,
            SessionMsg::Close(m) => m.seq,
        }
    }
    fn version(&self) -> u32 {
        match self {
            SessionMsg::Open(m) => m.v,
            SessionMsg::Utterance(m) => m.v,
            SessionMsg::Close(m) => m.v,
        }
    }
    fn key_id(&self) -> Option<&str> {
        Some(self.session().as_str())
    }
    fn validate(&self) -> Result<(), String> {
        match self {
            SessionMsg::Open(m) => m.validate(),
            SessionMsg::Utterance(m) => {
                if m.text.len() > MAX_TEXT_BYTES {
                    return Err(format!(
                        "`text` is {} bytes; at most {MAX_TEXT_BYTES} are allowed",
                        m.text.len()
                    ));
                }
                if m.turn as usize >= MAX_MEMBERS {
                    return Err(format!("`turn` {} is not below {MAX_MEMBERS}", m.turn));
                }
                Ok(())
            }
            SessionMsg::Close(m) => match &m.detail {
                Some(d) if d.len() > MAX_TEXT_BYTES => Err(format!(
                    "`detail` is {} bytes; at most {MAX_TEXT_BYTES} are allowed",
                    d.len()
                )),
                _ => Ok(()),
            },
        }
    }
}

/// Opens a negotiation session (`"type": "open"`). Sent by the opener (`id`) on the new
/// session's key; it fixes who takes part and in which order they speak.
///
/// | field | type | meaning |
/// |---|---|---|
/// | `type` | `"open"` | tag |
/// | `v`, `id`, `seq` | | version, the opener, its sequence number |
/// | `session` | string | the session id, `derive_session_id(round, step, stamp_ms, members)` |
/// | `round` | u32 | priority round: raised by one to rotate the turn order (liveness) |
/// | `members` | array of strings | every member including the opener, sorted, unique, 2..=32 |
/// | `turn_order` | array of strings | `turn_order(members, round)`: who speaks when; first = highest priority |
/// | `step` | u64, optional | execution step at which the opener triggered (simulation) |
/// | `stamp_ms` | u64, optional | opener's clock when it triggered (live robots) |
/// | `turn_ms` | u64 | deadline of each turn, ms (1..=60000): a member silent that long is skipped |
///
/// Decoding rejects an open that breaks any of these rules, so every member that accepts
/// it derives the same members and order.
///
/// ```
/// use cape_protocol::{decode, AgentId, SessionMsg, SessionOpen};
/// let members = vec![AgentId::new("car_2")?, AgentId::new("car_1")?];
/// let open = SessionOpen::new(AgentId::new("car_1")?, 3, 0, members, Some(42), None, 2000);
/// assert_eq!(open.members, [AgentId::new("car_1")?, AgentId::new("car_2")?]);
/// let json = r#"{"type":"open","v":1,"id":"car_1","seq":3,"session":"s0-97dd1f264c8e79df","round":0,"members":["car_1","car_2"],"turn_order":["car_1","car_2"],"step":42,"turn_ms":2000}"#;
/// let msg: SessionMsg = decode(json.as_bytes(), Some("s0-97dd1f264c8e79df"))?;
/// assert_eq!(msg, SessionMsg::Open(open));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SessionOpen {
    /// Protocol version, [`PROTOCOL_VERSION`].
    pub v: u32,
    /// The opener.
    pub id: AgentId,
    /// Opener's sequence number.
    pub seq: u64,
    /// The session id (see [`derive_session_id`]).
    pub session: SessionId,
    /// Priority round; [`turn_order`] rotates by one place per round.
    pub round: u32,
    /// Every member, the opener included; sorted by id, unique.
    pub members: Vec<AgentId>,
    /// Who speaks in which turn: `turn_order[k]` speaks in turn `k`.
    pub turn_order: Vec<AgentId>,
    /// Execution step at which the opener triggered (simulation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<u64>,
    /// Opener's clock when it triggered, ms (live robots).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stamp_ms: Option<u64>,
    /// Deadline of each turn, milliseconds.
    pub turn_ms: u64,
}

impl SessionOpen {
    /// An open that follows the rules: `members` is made canonical (the opener added,
    /// sorted, duplicates removed), and `session` and `turn_order` are derived.
    pub fn new(
        opener: AgentId,
        seq: u64,
        round: u32,
        members: impl IntoIterator<Item = AgentId>,
        step: Option<u64>,
        stamp_ms: Option<u64>,
        turn_ms: u64,
    ) -> Self {
        let members = canonical_members(members.into_iter().chain([opener.clone()]));
        SessionOpen {
            v: PROTOCOL_VERSION,
            session: derive_session_id(round, step, stamp_ms, &members),
            turn_order: turn_order(&members, round),
            id: opener,
            seq,
            round,
            members,
            step,
            stamp_ms,
            turn_ms,
        }
    }

    /// The turn index of `member`, if it is one.
    pub fn turn_of(&self, member: &AgentId) -> Option<u32> {
        self.turn_order
            .iter()
            .position(|m| m == member)
            .and_then(|k| u32::try_from(k).ok())
    }

    /// Checks the open's rules (see the type docs); the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let n = self.members.len();
        if !(2..=MAX_MEMBERS).contains(&n) {
            return Err(format!(
                "`members` has {n} entries; a session has 2 to {MAX_MEMBERS}"
            ));
        }
        if self.members.windows(2).any(|w| w[0] >= w[1]) {
            return Err("`members` must be sorted by id and unique".into());
        }
        if self.members.binary_search(&self.id).is_err() {
            return Err(format!(
                "opener `id` {:?} is not in `members`",
                self.id.as_str()
            ));
        }
        let expected = derive_session_id(self.round, self.step, self.stamp_ms, &self.members);
        if self.session != expected {
            return Err(format!(
                "`session` {:?} does not follow the rule; expected {:?}",
                self.session.as_str(),
                expected.as_str()
            ));
        }
        if self.turn_order != turn_order(&self.members, self.round) {
            return Err("`turn_order` does not follow the rule for these members and round".into());
        }
        if !(1..=MAX_TURN_MS).contains(&self.turn_ms) {
            return Err(format!(
                "`turn_ms` {} is outside 1..={MAX_TURN_MS}",
                self.turn_ms
            ));
        }
        Ok(())
    }
}

/// One member's turn (`"type": "utterance"`): the speaker is the sender `id`.
///
/// | field | type | meaning |
/// |---|---|---|
/// | `type` | `"utterance"` | tag |
/// | `v`, `id`, `seq` | | version, the speaker, its sequence number |
/// | `session` | string | the session |
/// | `turn` | u32 | the turn index in the open's `turn_order` |
/// | `text` | string | what the speaker says, at most 4096 bytes; nothing else crosses the wire |
///
/// ```
/// use cape_protocol::{decode, SessionMsg};
/// let json = r#"{"type":"utterance","v":1,"id":"car_2","seq":8,"session":"s0-97dd1f264c8e79df","turn":1,"text":"Heading to the upper left; I will wait for you to pass."}"#;
/// let SessionMsg::Utterance(u) = decode(json.as_bytes(), Some("s0-97dd1f264c8e79df"))? else {
///     unreachable!()
/// };
/// assert_eq!((u.id.as_str(), u.turn), ("car_2", 1));
/// # Ok::<(), cape_protocol::DecodeError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Utterance {
    /// Protocol version, [`PROTOCOL_VERSION`].
    pub v: u32,
    /// The speaker.
    pub id: AgentId,
    /// Speaker's sequence number.
    pub seq: u64,
    /// The session.
    pub session: SessionId,
    /// Turn index in the open's `turn_order`.
    pub turn: u32,
    /// The words, and only the words.
    pub text: String,
}

/// Why a session was closed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum CloseReason {
    /// Every turn was spoken or skipped; informational, sent by the opener.
    Completed,
    /// A member left for a session that takes precedence; the others abandon this one.
    Superseded,
    /// A member gave up on the session (shutdown, error).
    Aborted,
}

/// Ends a session (`"type": "close"`), sent by a member (`id`).
///
/// | field | type | meaning |
/// |---|---|---|
/// | `type` | `"close"` | tag |
/// | `v`, `id`, `seq` | | version, the member closing, its sequence number |
/// | `session` | string | the session |
/// | `reason` | `"completed"` \| `"superseded"` \| `"aborted"` | why |
/// | `detail` | string, optional | for people: e.g. which session superseded this one |
///
/// ```
/// use cape_protocol::{decode, CloseReason, SessionMsg};
/// let json = r#"{"type":"close","v":1,"id":"car_1","seq":9,"session":"s0-97dd1f264c8e79df","reason":"completed"}"#;
/// let SessionMsg::Close(c) = decode(json.as_bytes(), Some("s0-97dd1f264c8e79df"))? else {
///     unreachable!()
/// };
/// assert_eq!(c.reason, CloseReason::Completed);
/// # Ok::<(), cape_protocol::DecodeError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SessionClose {
    /// Protocol version, [`PROTOCOL_VERSION`].
    pub v: u32,
    /// The member closing the session.
    pub id: AgentId,
    /// Its sequence number.
    pub seq: u64,
    /// The session.
    pub session: SessionId,
    /// Why.
    pub reason: CloseReason,
    /// For people reading the traffic.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}
