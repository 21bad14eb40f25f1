//! The deterministic rules that fix a session's id and turn order from its open message.
//!
//! They are part of the wire contract, not of one implementation: every participant
//! (this workspace, a Python client) computes them the same way, and
//! [`decode`](crate::decode) rejects a `SessionOpen` whose `session` or `turn_order` does
//! not follow them. That is what makes "all members agree on the member list and on the
//! turn order" (design §7.2) checkable rather than trusted.
//!
//! The hash is 64-bit FNV-1a: tiny, specified byte for byte, stable across platforms and
//! releases (unlike `std`'s `DefaultHasher`).
//!
//! - **Session id**: `s<round>-<h>` where `<h>` is 16 lowercase hex digits of FNV-1a over
//!   `"cape-session-v1"`, the round (u32 little-endian), the trigger `step` and
//!   `stamp_ms` (each one byte 0 when absent, or 1 followed by the u64 little-endian), then
//!   every member id in sorted order followed by a 0 byte. Two agents that open for the
//!   same group at the same step with the same round therefore produce the same id, and the
//!   two opens are the same session.
//! - **Turn order**: the sorted members rotated left by `(g + round) mod n`, where `g` is
//!   FNV-1a over `"cape-turns-v1"` and the sorted member ids (each followed by a 0 byte).
//!   The order depends only on who is in the group and on the round, so it is stable from
//!   one session of the same group to the next and moves by one place each time the round is
//!   raised (the liveness rule, design §7.9).

use crate::id::{AgentId, SessionId};

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// 64-bit FNV-1a over `bytes`, continuing from `state` (start with [`fnv1a64_start`]).
fn fnv1a64(mut state: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        state ^= u64::from(b);
        state = state.wrapping_mul(FNV_PRIME);
    }
    state
}

/// The FNV-1a offset basis.
fn fnv1a64_start() -> u64 {
    FNV_OFFSET
}

fn hash_members(mut h: u64, members: &[AgentId]) -> u64 {
    for m in members {
        h = fnv1a64(h, m.as_str().as_bytes());
        h = fnv1a64(h, &[0]);
    }
    h
}

fn hash_opt(h: u64, v: Option<u64>) -> u64 {
    match v {
        None => fnv1a64(h, &[0]),
        Some(v) => fnv1a64(fnv1a64(h, &[1]), &v.to_le_bytes()),
    }
}

/// `members` sorted by id with duplicates removed: the canonical member list.
pub fn canonical_members(members: impl IntoIterator<Item = AgentId>) -> Vec<AgentId> {
    let mut v: Vec<AgentId> = members.into_iter().collect();
    v.sort();
    v.dedup();
    v
}

/// The session id for an open with these fields (see the [module docs](self)).
///
/// `members` must be canonical (sorted, unique; see [`canonical_members`]).
///
/// ```
/// use cape_protocol::{session::derive_session_id, AgentId};
/// let members = [AgentId::new("car_1")?, AgentId::new("car_2")?];
/// let id = derive_session_id(0, Some(42), None, &members);
/// assert_eq!(id.as_str(), "s0-97dd1f264c8e79df");
/// // Same inputs, same id, on every agent.
/// assert_eq!(id, derive_session_id(0, Some(42), None, &members));
/// # Ok::<(), cape_protocol::IdError>(())
/// ```
pub fn derive_session_id(
    round: u32,
    step: Option<u64>,
    stamp_ms: Option<u64>,
    members: &[AgentId],
) -> SessionId {
    let mut h = fnv1a64(fnv1a64_start(), b"cape-session-v1");
    h = fnv1a64(h, &round.to_le_bytes());
    h = hash_opt(h, step);
    h = hash_opt(h, stamp_ms);
    h = hash_members(h, members);
    let text = format!("s{round}-{h:016x}");
    // "s", at most 10 digits, "-", 16 hex digits: always a valid segment.
    SessionId::new(text).expect("a derived session id is always a valid key segment")
}

/// The turn order of a session of `members` (canonical) in round `round` (see the
/// [module docs](self)). The first entry speaks first and has the highest priority.
///
/// ```
/// use cape_protocol::{session::turn_order, AgentId};
/// let members = [AgentId::new("car_1")?, AgentId::new("car_2")?];
/// let r0 = turn_order(&members, 0);
/// let r1 = turn_order(&members, 1);
/// assert_ne!(r0, r1); // raising the round rotates the priority
/// assert_eq!(turn_order(&members, 2), r0);
/// # Ok::<(), cape_protocol::IdError>(())
/// ```
pub fn turn_order(members: &[AgentId], round: u32) -> Vec<AgentId> {
    if members.is_empty() {
        return Vec::new();
    }
    let g = hash_members(fnv1a64(fnv1a64_start(), b"cape-turns-v1"), members);
    let n = members.len() as u64;
    let offset = (g % n + u64::from(round) % n) % n;
    let mut order = members.to_vec();
    // offset < n <= usize::MAX, so the cast is lossless.
    order.rotate_left(offset as usize);
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(v: &[&str]) -> Vec<AgentId> {
        v.iter().map(|s| AgentId::new(*s).unwrap()).collect()
    }

    #[test]
    fn fnv_reference_vectors() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(fnv1a64(fnv1a64_start(), b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(fnv1a64_start(), b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a64(fnv1a64_start(), b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn id_depends_on_every_input() {
        let m = ids(&["a", "b"]);
        let base = derive_session_id(0, Some(1), None, &m);
        assert_ne!(base, derive_session_id(1, Some(1), None, &m));
        assert_ne!(base, derive_session_id(0, Some(2), None, &m));
        assert_ne!(base, derive_session_id(0, None, Some(1), &m));
        assert_ne!(base, derive_session_id(0, Some(1), Some(1), &m));
        assert_ne!(base, derive_session_id(0, Some(1), None, &ids(&["a", "c"])));
        assert_ne!(
            base,
            derive_session_id(0, Some(1), None, &ids(&["a", "b", "c"]))
        );
        // Member boundaries matter: ["ab"] is not ["a", "b"].
        assert_ne!(base, derive_session_id(0, Some(1), None, &ids(&["ab"])));
    }

    #[test]
    fn longest_id_is_a_segment() {
        let id = derive_session_id(u32::MAX, Some(u64::MAX), Some(u64::MAX), &ids(&["a"]));
        assert!(id.as_str().len() <= crate::id::MAX_ID_LEN);
    }

    #[test]
    fn turn_order_is_a_rotation_and_cycles_with_round() {
        let m = ids(&["a", "b", "c"]);
        let mut firsts = Vec::new();
        for round in 0..3 {
            let order = turn_order(&m, round);
            let mut sorted = order.clone();
            sorted.sort();
            assert_eq!(sorted, m);
            // A rotation of the sorted list.
            let k = m.iter().position(|x| *x == order[0]).unwrap();
            let mut rot = m.clone();
            rot.rotate_left(k);
            assert_eq!(rot, order);
            firsts.push(order[0].clone());
        }
        firsts.sort();
        assert_eq!(firsts, m, "every member goes first once in n rounds");
        assert_eq!(turn_order(&m, 3), turn_order(&m, 0));
        assert!(turn_order(&[], 5).is_empty());
    }

    #[test]
    fn canonical_sorts_and_dedups() {
        assert_eq!(
            canonical_members(ids(&["c", "a", "c", "b"])),
            ids(&["a", "b", "c"])
        );
    }
}
