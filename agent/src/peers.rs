//! The peer table: what this agent knows of every other vehicle, from pose messages and
//! liveliness alone (§7.6: only poses and language cross the wire).

use cape_planner::geom::Pose;
use cape_protocol::AgentId;
use std::collections::{BTreeMap, VecDeque};

/// How many past poses are kept per peer (for goal inference).
pub const HISTORY_LEN: usize = 240;

/// The most peers whose clock exchanges are kept (a flood of invented ids cannot grow the
/// table without end).
pub const MAX_CLOCKS: usize = 1024;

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
    /// When its liveliness token went away (this agent's clock, ms, and its step then), if
    /// no pose has come since: its token may be back (a router can drop and restore one),
    /// but the poses sent meanwhile were lost with it, so its latest pose is not where it
    /// stood.
    pub lost_at: Option<(u64, u64)>,
    /// Its latest pose says it is parked at its goal for good
    /// ([`cape_protocol::Pose::parked`]).
    pub parked: bool,
    /// The peers its latest pose says it yields to ([`cape_protocol::Pose::yields_to`]).
    pub yields_to: Vec<AgentId>,
}

impl PeerState {
    /// Lost, or its token back with no pose since: its latest pose may not be where it is
    /// or stands.
    pub fn unseen(&self) -> bool {
        !self.alive || self.lost_at.is_some()
    }

    /// Since when (this agent's clock, ms, and step) this peer has not been seen, if it is
    /// [`unseen`](Self::unseen), or, in lockstep at step `my_step`, its latest pose is older
    /// than the last step: every vehicle is stepped together, so a pose that lags is one the
    /// network lost (or its agent is wedged), not a peer standing still.
    pub fn unseen_since(&self, lockstep: bool, my_step: u64) -> Option<(u64, u64)> {
        if let Some(at) = self.lost_at {
            return Some(at);
        }
        if !self.alive {
            return Some((self.received_ms, my_step));
        }
        match self.step {
            Some(ps) if lockstep && ps + 1 < my_step => Some((self.received_ms, ps + 1)),
            _ => None,
        }
    }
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
        let offset = signed_ms(arrival_ms) - signed_ms(stamp_ms);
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

/// How far ahead of this agent's clock a peer's pose clock can be, from clock exchanges
/// ([`ClockSync`](cape_protocol::ClockSync)): a ping sent at local time `t1` and answered
/// with the peer's pose clock reading `s`, heard back at `t2`, shows the peer's clock at most
/// `s − t1` ahead (it read `s` no earlier than `t1`). Every exchange gives such a bound, so
/// the smallest over the recent ones is kept (the exchange that came back quickest makes
/// the tightest). A pose stamped `σ` was then sent no earlier than local time `σ − ahead`:
/// its age is bounded from both clocks' readings, whatever the offset between them, with no
/// assumed latency. Exchanges older than [`ClockBound::WINDOW_MS`] are dropped (clocks
/// drift), and a pose the bound says was sent after it arrived shows the peer's clock
/// jumped forward: the bound is dropped until new exchanges come.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ClockBound {
    /// `(local time heard, ahead bound)` of recent exchanges, oldest first.
    exchanges: VecDeque<(u64, i64)>,
}

impl ClockBound {
    /// Exchanges are used this long, ms.
    pub const WINDOW_MS: u64 = 30_000;
    /// An answer later than this after its ping is not used (it bounds nothing useful).
    pub const MAX_ROUND_TRIP_MS: u64 = 10_000;
    /// At most this many exchanges are kept.
    const KEPT: usize = 64;

    /// Takes the answer to my ping of local time `ping_ms`, carrying the peer's pose clock
    /// reading `stamp_ms`, heard at local time `now_ms`. False (and nothing kept) for an
    /// answer to a ping from the future or too long ago.
    pub fn on_answer(&mut self, ping_ms: u64, stamp_ms: u64, now_ms: u64) -> bool {
        if ping_ms > now_ms || now_ms - ping_ms > Self::MAX_ROUND_TRIP_MS {
            return false;
        }
        let ahead = signed_ms(stamp_ms) - signed_ms(ping_ms);
        self.exchanges.push_back((now_ms, ahead));
        while self.exchanges.len() > Self::KEPT {
            self.exchanges.pop_front();
        }
        true
    }

    /// The tightest bound on how far ahead the peer's clock is, ms, over the exchanges of
    /// the last [`Self::WINDOW_MS`]; `None` without one.
    pub fn ahead_ms(&self, now_ms: u64) -> Option<i64> {
        self.exchanges
            .iter()
            .filter(|(at, _)| now_ms.saturating_sub(*at) <= Self::WINDOW_MS)
            .map(|(_, ahead)| *ahead)
            .min()
    }

    /// The most a pose stamped `stamp_ms`, which arrived at `received_ms`, can be aged at
    /// `now_ms` (never less than the time since it arrived); `None` without a bound.
    pub fn pose_age_ms(&self, stamp_ms: u64, received_ms: u64, now_ms: u64) -> Option<u64> {
        let age = signed_ms(now_ms).saturating_sub(self.sent_no_earlier(stamp_ms, now_ms)?);
        Some(
            age.max(signed_ms(now_ms.saturating_sub(received_ms)))
                .max(0) as u64,
        )
    }

    /// The earliest local time a pose stamped `stamp_ms` can have been sent, by the bound
    /// at `now_ms`.
    fn sent_no_earlier(&self, stamp_ms: u64, now_ms: u64) -> Option<i64> {
        Some(signed_ms(stamp_ms) - self.ahead_ms(now_ms)?)
    }

    /// Checks the bound against a pose stamped `stamp_ms` that arrived at `received_ms`:
    /// drops it if it says the pose was sent after it arrived.
    fn check(&mut self, stamp_ms: u64, received_ms: u64) {
        if self
            .sent_no_earlier(stamp_ms, received_ms)
            .is_some_and(|sent| sent > signed_ms(received_ms))
        {
            self.exchanges.clear();
        }
    }
}

/// A clock reading as a signed number, for differences between clocks (readings beyond
/// `i64::MAX` ms, 292 million years, are taken as that).
fn signed_ms(ms: u64) -> i64 {
    ms.min(i64::MAX as u64) as i64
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
    clocks: BTreeMap<AgentId, ClockBound>,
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
        if let (Some(stamp), Some(clock)) = (msg.stamp_ms, self.clocks.get_mut(&msg.id)) {
            clock.check(stamp, now_ms);
        }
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
                lost_at: None,
                parked: msg.parked,
                yields_to: msg.yields_to.clone(),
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
                // A pose does not bring back a lost peer (a late one can come after its
                // token went): its token does, and then a pose makes it seen again.
                if s.alive {
                    s.lost_at = None;
                }
                s.parked = msg.parked;
                s.yields_to.clone_from(&msg.yields_to);
                s
            }
        };
        Ok(state)
    }

    /// Takes a peer's answer to my clock ping of local time `ping_ms` (see [`ClockBound`]).
    /// False when the answer is not credible (a ping from the future, or too long ago).
    pub fn on_clock_answer(
        &mut self,
        id: &AgentId,
        ping_ms: u64,
        stamp_ms: u64,
        now_ms: u64,
    ) -> bool {
        if self.departed.contains(id) {
            return false;
        }
        if !self.clocks.contains_key(id) && self.clocks.len() >= MAX_CLOCKS {
            return false;
        }
        self.clocks
            .entry(id.clone())
            .or_default()
            .on_answer(ping_ms, stamp_ms, now_ms)
    }

    /// The most the peer's latest pose can be aged at `now_ms`, from its clock exchanges
    /// ([`ClockBound::pose_age_ms`]); `None` without a stamped pose or an exchange.
    pub fn pose_age_ms(&self, id: &str, now_ms: u64) -> Option<u64> {
        let (key, peer) = self.peers.iter().find(|(k, _)| k.as_str() == id)?;
        self.clocks
            .get(key)?
            .pose_age_ms(peer.stamp_ms?, peer.received_ms, now_ms)
    }

    /// Marks a peer alive (its liveliness token appeared).
    pub fn on_alive(&mut self, id: &AgentId) {
        self.departed.remove(id);
        if let Some(p) = self.peers.get_mut(id) {
            p.alive = true;
        }
    }

    /// Marks a peer lost at `now_ms`, in this agent's step `step` (its liveliness token went
    /// away). Its last pose stays known.
    pub fn on_lost(&mut self, id: &AgentId, now_ms: u64, step: u64) {
        if let Some(p) = self.peers.get_mut(id) {
            p.lost_at.get_or_insert((now_ms, step));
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
        self.clocks.remove(id);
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
    fn a_peer_yields_to_what_its_latest_pose_declares() {
        let mut t = PeerTable::new();
        let car_1 = AgentId::new("car_1").unwrap();
        t.on_pose(
            &msg("car_2", 1, 1, 0.0).yielding_to(vec![car_1.clone()]),
            10,
        )
        .unwrap();
        assert_eq!(t.get("car_2").unwrap().yields_to, vec![car_1]);
        // The next round let car_2 go first: its next pose no longer yields.
        t.on_pose(&msg("car_2", 2, 2, 0.0), 20).unwrap();
        assert!(t.get("car_2").unwrap().yields_to.is_empty());
    }

    #[test]
    fn clock_exchanges_bound_a_pose_age_whatever_the_offset() {
        // The peer's pose clock is 90 s ahead of mine; answers take 4 ms each way, one
        // exchange is slow (120 ms); poses take 300 ms in transit.
        let offset: u64 = 90_000;
        let mut c = ClockBound::default();
        assert_eq!(c.pose_age_ms(1_000 + offset, 1_300, 1_300), None);
        assert!(c.on_answer(1_000, 1_004 + offset, 1_008));
        assert!(c.on_answer(2_000, 2_060 + offset, 2_120));
        assert_eq!(c.ahead_ms(2_120), Some(offset as i64 + 4));
        // A pose sent at 3_000 (stamped 3_000 + offset) arrives at 3_300; at 3_350 it is
        // 350 ms old: the bound says at most 354 (the quick exchange's 4 ms of doubt).
        assert_eq!(c.pose_age_ms(3_000 + offset, 3_300, 3_350), Some(354));
        // Never below the time since it arrived.
        assert!(
            c.pose_age_ms(3_000 + offset - 10_000, 3_300, 3_350)
                .unwrap()
                >= 50
        );
        // Answers from the future or too late are not used.
        assert!(!c.on_answer(5_000, 0, 4_000));
        assert!(!c.on_answer(0, 0, ClockBound::MAX_ROUND_TRIP_MS + 1));
        // Old exchanges age out.
        assert_eq!(c.ahead_ms(2_120 + ClockBound::WINDOW_MS + 1), None);
    }

    #[test]
    fn a_peer_clock_that_jumps_forward_drops_its_bound() {
        let mut t = PeerTable::new();
        let id = AgentId::new("car_2").unwrap();
        assert!(t.on_clock_answer(&id, 1_000, 51_004, 1_008));
        let stamped = |seq: u64, stamp: u64| {
            cape_protocol::Pose::new(id.clone(), seq, 0.0, 0.0, 0.0).stamped(stamp)
        };
        t.on_pose(&stamped(1, 52_000), 2_005).unwrap();
        assert_eq!(t.pose_age_ms("car_2", 2_105), Some(109));
        // Its clock jumps 10 s forward: the bound would call the pose sent after it came.
        t.on_pose(&stamped(2, 62_200), 2_205).unwrap();
        assert_eq!(t.pose_age_ms("car_2", 2_305), None);
        // A departed peer's exchanges go with it.
        assert!(t.on_clock_answer(&id, 3_000, 53_004, 3_008));
        t.depart(&id);
        assert!(!t.on_clock_answer(&id, 4_000, 54_004, 4_008));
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
        let lost_ms = |t: &PeerTable| t.get("car_2").unwrap().lost_at.map(|(ms, _)| ms);
        let mut t = PeerTable::new();
        t.on_pose(&msg("car_2", 1, 1, 10.0), 0).unwrap();
        let id = AgentId::new("car_2").unwrap();
        t.on_lost(&id, 100, 1);
        assert!(!t.get("car_2").unwrap().alive);
        assert_eq!(t.get("car_2").unwrap().pose.x, 10.0);
        // Lost since the first loss: a repeated loss does not restart the count.
        t.on_lost(&id, 150, 2);
        assert_eq!(lost_ms(&t), Some(100));
        // A late pose, its token still gone: still lost, at the newer pose.
        t.on_pose(&msg("car_2", 2, 2, 11.0), 500).unwrap();
        assert_eq!(lost_ms(&t), Some(100));
        assert!(t.get("car_2").unwrap().unseen());
        assert_eq!(t.get("car_2").unwrap().pose.x, 11.0);
        // Its token back, but no pose since: the loss still counts.
        t.on_alive(&id);
        assert!(t.get("car_2").unwrap().alive);
        assert_eq!(lost_ms(&t), Some(100));
        // Then a pose: seen again.
        t.on_pose(&msg("car_2", 3, 3, 12.0), 900).unwrap();
        assert_eq!(lost_ms(&t), None);
        assert!(!t.get("car_2").unwrap().unseen());
        // In lockstep a pose that lags the clock is unseen since the step after it.
        assert_eq!(t.get("car_2").unwrap().unseen_since(true, 4), None);
        assert_eq!(
            t.get("car_2").unwrap().unseen_since(true, 5),
            Some((900, 4))
        );
        assert_eq!(t.get("car_2").unwrap().unseen_since(false, 5), None);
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
