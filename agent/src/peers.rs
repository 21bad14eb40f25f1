//! The peer table: what this agent knows of every other vehicle, from pose messages and
//! liveliness alone (§7.6: only poses and language cross the wire).

use cape_planner::geom::Pose;
use cape_protocol::AgentId;
use std::collections::{BTreeMap, VecDeque};

/// How many past poses are kept per peer (for goal inference).
pub const HISTORY_LEN: usize = 240;

/// What is known of one peer.
#[derive(Debug, Clone)]
pub struct PeerState {
    /// Its latest pose, map frame.
    pub pose: Pose,
    /// The pose before the latest one that differs in time (for a velocity estimate).
    pub previous: Option<Pose>,
    /// The execution step of the latest pose, when it came from a stepped body.
    pub step: Option<u64>,
    /// The sender's stamp of the latest pose, milliseconds, when it sent one.
    pub stamp_ms: Option<u64>,
    /// When the latest pose arrived, on this agent's clock (ms).
    pub received_ms: u64,
    /// How much later than the quickest pose of this peer the latest one arrived, ms: its
    /// time in transit beyond the fastest seen (0 for a peer that sends no stamps). See
    /// [`Transit`].
    pub lateness_ms: u64,
    /// The sender's stamps against this agent's clock.
    pub transit: Transit,
    /// The highest `seq` accepted from it.
    pub seq: u64,
    /// Past poses, oldest first, ending with the latest.
    pub history: VecDeque<Pose>,
    /// False once its liveliness token is gone. A lost peer's last pose is kept: it is an
    /// obstacle until it is heard from again.
    pub alive: bool,
}

/// How late a peer's poses arrive, from its stamps, whatever its clock says.
///
/// A stamp cannot be compared with this agent's clock directly: the two clocks differ by an
/// unknown offset (a skewed robot clock, or one counting from its own start). The difference
/// `arrival - stamp` is that offset plus the pose's time in transit, so its smallest value
/// seen is the offset plus the quickest transit, and any pose's excess over that smallest
/// value is how much later than the quickest it came: the offset cancels (the minimum filter
/// clock-synchronisation protocols use). An excess beyond [`Transit::MAX_CREDIBLE_MS`] is a
/// clock that jumped back, not a pose that long in transit: the baseline starts again.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Transit {
    /// The smallest `arrival - stamp` seen, ms.
    min_offset_ms: Option<i64>,
}

impl Transit {
    /// A pose later than this beyond the quickest is taken as a clock jump.
    pub const MAX_CREDIBLE_MS: u64 = 60_000;

    /// Takes a pose stamped `stamp_ms` (sender's clock) that arrived at `arrival_ms` (this
    /// agent's clock); returns how much later than the quickest pose it came, ms.
    pub fn lateness(&mut self, stamp_ms: u64, arrival_ms: u64) -> u64 {
        let offset = arrival_ms as i64 - stamp_ms.min(i64::MAX as u64) as i64;
        let min = match self.min_offset_ms {
            Some(m) if m <= offset => m,
            _ => offset,
        };
        let late = offset.saturating_sub(min).unsigned_abs();
        if late > Self::MAX_CREDIBLE_MS {
            self.min_offset_ms = Some(offset);
            return 0;
        }
        self.min_offset_ms = Some(min);
        late
    }
}

/// Why a pose was not taken into the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseRejection {
    /// Its `seq` is not above the last one accepted from that sender (a replay or reorder).
    Stale,
    /// A coordinate is not finite.
    NotFinite,
    /// The sender left the world (through the exit) and has not come back alive; a late
    /// pose of it must not bring back a ghost.
    Departed,
}

/// Every peer this agent has heard of, by id.
#[derive(Debug, Clone, Default)]
pub struct PeerTable {
    peers: BTreeMap<AgentId, PeerState>,
    departed: std::collections::BTreeSet<AgentId>,
}

impl PeerTable {
    /// An empty table.
    pub fn new() -> Self {
        PeerTable::default()
    }

    /// Takes a decoded pose message received at `now_ms`.
    pub fn on_pose(
        &mut self,
        msg: &cape_protocol::Pose,
        now_ms: u64,
    ) -> Result<&PeerState, PoseRejection> {
        let pose = Pose::new(msg.x, msg.y, msg.theta);
        if !pose.is_finite() {
            return Err(PoseRejection::NotFinite);
        }
        if self.departed.contains(&msg.id) {
            return Err(PoseRejection::Departed);
        }
        let mut transit = self
            .peers
            .get(&msg.id)
            .map(|p| p.transit)
            .unwrap_or_default();
        let lateness_ms = msg
            .stamp_ms
            .map_or(0, |stamp| transit.lateness(stamp, now_ms));
        let entry = self.peers.entry(msg.id.clone());
        let state = match entry {
            std::collections::btree_map::Entry::Vacant(v) => v.insert(PeerState {
                pose,
                previous: None,
                step: msg.step,
                stamp_ms: msg.stamp_ms,
                received_ms: now_ms,
                lateness_ms,
                transit,
                seq: msg.seq,
                history: VecDeque::from([pose]),
                alive: true,
            }),
            std::collections::btree_map::Entry::Occupied(o) => {
                let s = o.into_mut();
                if msg.seq <= s.seq {
                    return Err(PoseRejection::Stale);
                }
                let same_step = msg.step.is_some() && msg.step == s.step;
                if !same_step {
                    s.previous = Some(s.pose);
                    s.history.push_back(pose);
                    if s.history.len() > HISTORY_LEN {
                        s.history.pop_front();
                    }
                } else if let Some(last) = s.history.back_mut() {
                    *last = pose;
                }
                s.pose = pose;
                s.step = msg.step;
                s.stamp_ms = msg.stamp_ms;
                s.received_ms = now_ms;
                s.lateness_ms = lateness_ms;
                s.transit = transit;
                s.seq = msg.seq;
                s.alive = true;
                s
            }
        };
        Ok(state)
    }

    /// Marks a peer alive (its liveliness token appeared).
    pub fn on_alive(&mut self, id: &AgentId) {
        self.departed.remove(id);
        if let Some(p) = self.peers.get_mut(id) {
            p.alive = true;
        }
    }

    /// Marks a peer lost (its liveliness token went away). Its last pose stays known.
    pub fn on_lost(&mut self, id: &AgentId) {
        if let Some(p) = self.peers.get_mut(id) {
            p.alive = false;
        }
    }

    /// The peer with this id.
    pub fn get(&self, id: &str) -> Option<&PeerState> {
        self.peers
            .iter()
            .find(|(k, _)| k.as_str() == id)
            .map(|(_, v)| v)
    }

    /// Every peer, by id.
    pub fn iter(&self) -> impl Iterator<Item = (&AgentId, &PeerState)> {
        self.peers.iter()
    }

    /// How many peers are known.
    pub fn len(&self) -> usize {
        self.peers.len()
    }

    /// True when no peer is known.
    pub fn is_empty(&self) -> bool {
        self.peers.is_empty()
    }

    /// Forgets a peer that left the world (through the exit): its late poses are ignored
    /// until its liveliness token appears again.
    pub fn depart(&mut self, id: &AgentId) {
        self.peers.remove(id);
        self.departed.insert(id.clone());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(id: &str, seq: u64, step: u64, x: f64) -> cape_protocol::Pose {
        cape_protocol::Pose::new(AgentId::new(id).unwrap(), seq, x, 100.0, 0.0).at_step(step)
    }

    #[test]
    fn keeps_history_and_rejects_replays() {
        let mut t = PeerTable::new();
        t.on_pose(&msg("car_2", 1, 1, 10.0), 0).unwrap();
        t.on_pose(&msg("car_2", 2, 2, 20.0), 10).unwrap();
        assert_eq!(
            t.on_pose(&msg("car_2", 2, 3, 30.0), 20).unwrap_err(),
            PoseRejection::Stale
        );
        let p = t.get("car_2").unwrap();
        assert_eq!(p.history.len(), 2);
        assert_eq!(p.pose.x, 20.0);
        assert_eq!(p.previous.unwrap().x, 10.0);
    }

    #[test]
    fn same_step_replaces_instead_of_growing() {
        let mut t = PeerTable::new();
        t.on_pose(&msg("car_2", 1, 5, 10.0), 0).unwrap();
        t.on_pose(&msg("car_2", 2, 5, 11.0), 1).unwrap();
        assert_eq!(t.get("car_2").unwrap().history.len(), 1);
    }

    #[test]
    fn lost_peer_keeps_its_pose() {
        let mut t = PeerTable::new();
        t.on_pose(&msg("car_2", 1, 1, 10.0), 0).unwrap();
        let id = AgentId::new("car_2").unwrap();
        t.on_lost(&id);
        assert!(!t.get("car_2").unwrap().alive);
        assert_eq!(t.get("car_2").unwrap().pose.x, 10.0);
    }

    #[test]
    fn a_departed_peer_stays_gone_until_alive_again() {
        let mut t = PeerTable::new();
        t.on_pose(&msg("car_3", 1, 1, 10.0), 0).unwrap();
        let id = AgentId::new("car_3").unwrap();
        t.depart(&id);
        assert_eq!(
            t.on_pose(&msg("car_3", 2, 2, 11.0), 1).unwrap_err(),
            PoseRejection::Departed
        );
        assert!(t.get("car_3").is_none());
        t.on_alive(&id);
        assert!(t.on_pose(&msg("car_3", 3, 3, 12.0), 2).is_ok());
    }

    #[test]
    fn lateness_ignores_the_clock_offset() {
        // The sender's clock is 90 s ahead of mine; transit is 5 ms, then one pose 300 ms late.
        let skew = 90_000;
        let mut t = PeerTable::new();
        let stamped = |seq: u64, at: u64| {
            cape_protocol::Pose::new(AgentId::new("car_2").unwrap(), seq, 0.0, 0.0, 0.0)
                .stamped(at + skew)
        };
        assert_eq!(t.on_pose(&stamped(1, 1_000), 1_005).unwrap().lateness_ms, 0);
        assert_eq!(t.on_pose(&stamped(2, 1_200), 1_205).unwrap().lateness_ms, 0);
        assert_eq!(
            t.on_pose(&stamped(3, 1_400), 1_705).unwrap().lateness_ms,
            300
        );
        // A quicker pose lowers the baseline.
        assert_eq!(t.on_pose(&stamped(4, 1_800), 1_802).unwrap().lateness_ms, 0);
        assert_eq!(
            t.on_pose(&stamped(5, 2_000), 2_012).unwrap().lateness_ms,
            10
        );
        // The sender's clock jumps back a minute and a half: a new baseline, not a pose that
        // long in transit.
        let back = cape_protocol::Pose::new(AgentId::new("car_2").unwrap(), 6, 0.0, 0.0, 0.0)
            .stamped(2_200 + skew - 90_000);
        assert_eq!(t.on_pose(&back, 2_205).unwrap().lateness_ms, 0);
        // Without stamps nothing can be said: 0.
        let plain = cape_protocol::Pose::new(AgentId::new("car_3").unwrap(), 1, 0.0, 0.0, 0.0);
        assert_eq!(t.on_pose(&plain, 5).unwrap().lateness_ms, 0);
    }

    #[test]
    fn non_finite_is_rejected() {
        let mut t = PeerTable::new();
        let m = cape_protocol::Pose::new(AgentId::new("x").unwrap(), 1, f64::NAN, 0.0, 0.0);
        assert_eq!(t.on_pose(&m, 0).unwrap_err(), PoseRejection::NotFinite);
        assert!(t.is_empty());
    }
}
