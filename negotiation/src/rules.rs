//! The deterministic rules every agent applies identically: who is in a group, who opens,
//! and which of two overlapping sessions wins.
//!
//! They are pure functions of what an agent sees (poses, its own cooldowns, the session
//! opens on the wire), with no randomness, no clock and no iteration over hash maps. The id
//! and turn-order rules that fix a session's content are wire rules and live in
//! [`cape_protocol::session`].

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use cape_protocol::{AgentId, SessionOpen};

/// The group an agent negotiates with: the connected component containing `me` of the graph
/// whose nodes are `positions` (map units) and whose edges join two agents at most
/// `radius` apart (design §7.2).
///
/// Returned sorted. When the component has more than `max_members` agents, the first
/// `max_members` reached by a breadth-first search from `me` (neighbours visited in id
/// order) are kept, so the group stays connected and the choice is deterministic.
/// `me` is always included, even when absent from `positions`.
pub fn group(
    me: &AgentId,
    positions: &BTreeMap<AgentId, (f64, f64)>,
    radius: f64,
    max_members: usize,
) -> Vec<AgentId> {
    let mut seen: BTreeSet<AgentId> = BTreeSet::new();
    let mut queue = VecDeque::new();
    seen.insert(me.clone());
    queue.push_back(me.clone());
    while let Some(a) = queue.pop_front() {
        let Some(&(ax, ay)) = positions.get(&a) else {
            continue;
        };
        for (b, &(bx, by)) in positions {
            if seen.len() >= max_members {
                break;
            }
            if !seen.contains(b) && (ax - bx).hypot(ay - by) <= radius {
                seen.insert(b.clone());
                queue.push_back(b.clone());
            }
        }
    }
    seen.into_iter().collect()
}

/// Whether `me`, triggered by the peers in `trigger_peers`, opens the session now.
///
/// **Opener rule:** of each trigger pair, the agent with the smaller id opens. A trigger
/// pair is two agents within `trigger_radius` with no cooldown between them; both see the
/// same distance and the same cooldown (they completed the same rounds and count the same
/// execution steps), so both reach the same conclusion without talking. An agent that is
/// the larger id of every one of its trigger pairs waits `open_grace_ms` for the open and
/// then opens itself; the liveness rule also opens regardless of ids. Extra opens are
/// harmless: equal views give equal session ids (the same session), and different ones are
/// resolved by [`takes_precedence`].
pub fn opens_now<'a>(me: &AgentId, trigger_peers: impl IntoIterator<Item = &'a AgentId>) -> bool {
    trigger_peers.into_iter().any(|p| me < p)
}

/// Whether session `a` takes precedence over session `b` when they share a member.
///
/// **Tie-break rule:** the higher `round` wins (a liveness re-open, which rotates the
/// priority, is never undone by an ordinary open); between equal rounds the smaller
/// session id wins. Session ids are derived from the open's content, so every agent that
/// sees both opens ranks them the same way. A member of the loser leaves it for the winner
/// if it is a member of the winner, or goes idle and retries after it.
pub fn takes_precedence(a: &SessionOpen, b: &SessionOpen) -> bool {
    (a.round, std::cmp::Reverse(&a.session)) > (b.round, std::cmp::Reverse(&b.session))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(s: &str) -> AgentId {
        AgentId::new(s).unwrap()
    }

    fn pos(v: &[(&str, f64, f64)]) -> BTreeMap<AgentId, (f64, f64)> {
        v.iter().map(|(n, x, y)| (id(n), (*x, *y))).collect()
    }

    #[test]
    fn group_is_the_connected_component() {
        // a - b - c chain (a and c too far apart), d alone.
        let p = pos(&[
            ("a", 0.0, 0.0),
            ("b", 600.0, 0.0),
            ("c", 1200.0, 0.0),
            ("d", 5000.0, 0.0),
        ]);
        let abc = vec![id("a"), id("b"), id("c")];
        assert_eq!(group(&id("a"), &p, 700.0, 32), abc);
        assert_eq!(group(&id("c"), &p, 700.0, 32), abc);
        assert_eq!(group(&id("d"), &p, 700.0, 32), vec![id("d")]);
        // Exactly at the radius counts.
        assert_eq!(group(&id("a"), &p, 600.0, 32), abc);
        assert_eq!(group(&id("a"), &p, 599.9, 32), vec![id("a")]);
    }

    #[test]
    fn group_cap_keeps_it_connected() {
        let p = pos(&[
            ("a", 0.0, 0.0),
            ("b", 600.0, 0.0),
            ("c", 1200.0, 0.0),
            ("z", 0.0, 600.0),
        ]);
        // From a: b and z are neighbours (id order), c only through b.
        assert_eq!(
            group(&id("a"), &p, 700.0, 3),
            vec![id("a"), id("b"), id("z")]
        );
        assert_eq!(group(&id("a"), &p, 700.0, 2), vec![id("a"), id("b")]);
    }

    #[test]
    fn smaller_id_of_a_pair_opens() {
        assert!(opens_now(&id("car_1"), &[id("car_2")]));
        assert!(!opens_now(&id("car_2"), &[id("car_1")]));
        assert!(opens_now(&id("car_2"), &[id("car_1"), id("car_3")]));
        assert!(!opens_now(&id("car_1"), &[]));
    }

    #[test]
    fn precedence_is_a_strict_order() {
        let m = [id("a"), id("b")];
        let open =
            |round, step| SessionOpen::new(id("a"), 0, round, m.clone(), Some(step), None, 2000);
        let r0a = open(0, 1);
        let r0b = open(0, 2);
        let r1 = open(1, 1);
        assert!(takes_precedence(&r1, &r0a) && takes_precedence(&r1, &r0b));
        assert!(!takes_precedence(&r0a, &r1));
        let (small, big) = if r0a.session < r0b.session {
            (&r0a, &r0b)
        } else {
            (&r0b, &r0a)
        };
        assert!(takes_precedence(small, big));
        assert!(!takes_precedence(big, small));
        assert!(!takes_precedence(&r0a, &r0a));
    }
}
