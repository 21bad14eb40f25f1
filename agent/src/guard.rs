//! The runtime guard (§7.10): under every program, the agent never executes a step whose
//! swept footprint comes within `separation` of a peer, whatever the plan said.
//!
//! Every vehicle decides its step at the same time as its peers, from the same poses, so a
//! check against where a peer *is* cannot be enough: two vehicles that each keep clear of
//! the other's pose can still meet in the middle. The guard therefore gives every pair a
//! right of way that both sides derive alike ([`PeerRule`]):
//!
//! - a peer with the right of way over me is taken as able to go anywhere it can reach this
//!   step (any heading, up to `max_step` away): my step must keep `separation` from all of
//!   that, or I hold;
//! - a peer I have the right of way over is taken where it is: it keeps clear of me, or
//!   stays.
//!
//! Whatever the pair does, then, it keeps apart: the one without the right of way either
//! stays (and the other checked against exactly that pose) or moved clear of every place the
//! other could be. Both grow by how far the peer could have gone unseen since its pose was
//! taken (nothing in lockstep with fresh poses). A step that does not bring the vehicle
//! closer to a peer it has the right of way over is always allowed, so the guard can never
//! freeze the pair's leader when it is already too close; the other holds until the leader
//! has moved off (it may not even back away: the leader counted on it standing).

use crate::peers::{PeerState, PeerTable};
use cape_planner::collision::{
    centre_min_distance, footprint_gap, step_separation, SEPARATION_TOLERANCE,
};
use cape_planner::geom::{Footprint, Pose, VehicleParams};
use cape_planner::map::{Map, PlaceKind};

/// At most this many steps' worth of unseen motion grow a peer in lockstep ([`Age::Steps`]:
/// one the simulator no longer steps stays where it was). Live ages grow by all of it
/// ([`Age::Millis`] is at most `max_pose_age_ms` old; an [`Age::Untrusted`] one is older).
pub const MAX_STALE_STEPS: f64 = 3.0;

/// How old a peer's pose is, in steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Age {
    /// Lockstep: my step minus the step of the peer's pose.
    Steps(u64),
    /// Live: milliseconds since the pose arrived, and the length of one step.
    Millis {
        /// Milliseconds since the pose arrived.
        elapsed: u64,
        /// Milliseconds per step.
        step_ms: u64,
    },
    /// Lockstep: my step minus the step of the peer's pose, for a pose not trusted as where
    /// the peer is (a lost peer that may still be on the clock: its link went, not its
    /// wheels): grown by every step it could have made since, without the cap of
    /// [`MAX_STALE_STEPS`].
    UntrustedSteps(u64),
    /// Live: the pose is older than the fleet's `max_pose_age_ms`, so it is not trusted as
    /// where the peer is: the peer is grown by every step it could have made since and by
    /// the one it may be making now, without the cap of [`MAX_STALE_STEPS`].
    Untrusted {
        /// Milliseconds since the pose was taken (arrival, plus how late it came).
        elapsed: u64,
        /// Milliseconds per step.
        step_ms: u64,
    },
}

impl Age {
    /// The age of a live pose `elapsed` ms old: [`Age::Untrusted`] beyond `max_age_ms`.
    pub fn live(elapsed: u64, step_ms: u64, max_age_ms: u64) -> Age {
        if elapsed > max_age_ms {
            Age::Untrusted { elapsed, step_ms }
        } else {
            Age::Millis { elapsed, step_ms }
        }
    }

    /// This age, not trusted as where the peer is, whatever it is: grown by every step the
    /// peer could have made since, uncapped.
    pub fn untrusted(self) -> Age {
        match self {
            Age::Steps(n) | Age::UntrustedSteps(n) => Age::UntrustedSteps(n),
            Age::Millis { elapsed, step_ms } | Age::Untrusted { elapsed, step_ms } => {
                Age::Untrusted { elapsed, step_ms }
            }
        }
    }

    /// Live: a peer whose latest pose was taken at `taken_ms` (this agent's clock) and that
    /// holds from `stopped_ms` at the latest: it may be anywhere it could have driven in
    /// between, and no further, however long ago that was ([`Age::Untrusted`], which no
    /// longer grows with time).
    pub fn stopped_by(taken_ms: u64, stopped_ms: u64, step_ms: u64) -> Age {
        Age::Untrusted {
            elapsed: stopped_ms.saturating_sub(taken_ms),
            step_ms,
        }
    }

    /// True for [`Age::Untrusted`] and [`Age::UntrustedSteps`].
    pub fn is_untrusted(&self) -> bool {
        matches!(self, Age::Untrusted { .. } | Age::UntrustedSteps(_))
    }
}

/// How the guard takes one peer this step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerRule {
    /// I have the right of way: the peer is where it is.
    Stays,
    /// The peer has the right of way: it may be anywhere it can reach in one step.
    Roams,
}

/// Why the guard holds the vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Blocked {
    /// The peer the step would come too close to.
    pub peer: String,
    /// The smallest gap the step would leave, map units (after growing the peer).
    pub gap: f64,
    /// The gap required.
    pub separation: f64,
    /// How the peer was taken.
    pub rule: PeerRule,
    /// How old its pose was.
    pub age: Age,
}

impl std::fmt::Display for Blocked {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let how = match self.rule {
            PeerRule::Stays => "",
            PeerRule::Roams => ", which has the right of way",
        };
        write!(
            f,
            "runtime guard: the step would leave {:.0} to {}{how} (separation {:.0})",
            self.gap, self.peer, self.separation
        )?;
        match self.age {
            Age::Untrusted { elapsed, .. } => write!(
                f,
                "; its pose is {:.1} s old, not trusted as where it is",
                elapsed as f64 / 1000.0
            )?,
            Age::UntrustedSteps(n) => write!(
                f,
                "; its pose is {} steps old, not trusted as where it is",
                n.saturating_sub(1)
            )?,
            Age::Steps(_) | Age::Millis { .. } => {}
        }
        Ok(())
    }
}

/// A footprint small enough to stand for a point (the centre of a roaming peer).
const POINT: Footprint = Footprint {
    length: 1e-6,
    width: 1e-6,
};

/// Checks my step `from → to` against every known peer. `rule_of` says how old each
/// peer's pose is and how to take it.
pub fn check_step(
    vehicle: &VehicleParams,
    from: &Pose,
    to: &Pose,
    peers: &PeerTable,
    rule_of: impl Fn(&str, &PeerState) -> (Age, PeerRule),
) -> Result<(), Blocked> {
    let fp = &vehicle.footprint;
    // A roaming peer's footprint lies, at every moment of the step, within this distance
    // of its centre at the start of the step: any heading, up to max_step away.
    let reach = 0.5 * fp.length.hypot(fp.width) + vehicle.max_step;
    let my_radius = fp.circumradius();
    let mut worst: Option<Blocked> = None;
    for (id, peer) in peers.iter() {
        let (age, rule) = rule_of(id.as_str(), peer);
        let grow = stale_growth(vehicle, age)
            + match rule {
                PeerRule::Stays => 0.0,
                PeerRule::Roams => reach,
            };
        let (shape, at) = match rule {
            PeerRule::Stays => (fp, &peer.pose),
            PeerRule::Roams => (&POINT, &peer.pose),
        };
        // The centres' closest approach less both circumradii bounds the gap from below:
        // a peer clear by that much needs no exact sweep (most of a crowd).
        let lower = centre_min_distance(from, to, at, at) - my_radius - shape.circumradius();
        if lower - grow >= vehicle.separation {
            continue;
        }
        let gap = step_separation(fp, from, to, shape, at, at) - grow;
        if gap >= vehicle.separation {
            continue;
        }
        let now_gap = footprint_gap(fp, from, shape, at) - grow;
        let end_gap = footprint_gap(fp, to, shape, at) - grow;
        // (step_separation may read up to its tolerance low; do not call that closer.) In
        // contact already, only a step that ends further apart is a way out, never one
        // that drives on through the peer. Judged on the exact end gap, so the swept
        // bound's tolerance cannot let a vehicle creep closer half a unit at a time.
        let not_closer =
            end_gap >= now_gap - 1e-9 && gap >= now_gap.min(end_gap) - SEPARATION_TOLERANCE - 1e-6;
        // Only from a peer that stays: one with the right of way checked its own step
        // against my pose, so moving at all (even away from its centre) could meet its
        // step; I hold until I am clear of everywhere it can reach.
        let way_out = match rule {
            PeerRule::Roams => false,
            PeerRule::Stays if now_gap > 0.0 => not_closer,
            PeerRule::Stays => end_gap > now_gap + 1e-6,
        };
        if way_out {
            continue;
        }
        if worst.as_ref().is_none_or(|w| gap < w.gap) {
            worst = Some(Blocked {
                peer: id.to_string(),
                gap,
                separation: vehicle.separation,
                rule,
                age,
            });
        }
    }
    match worst {
        Some(b) => Err(b),
        None => Ok(()),
    }
}

/// Steps without a move after which a vehicle counts as standing (see [`right_of_way`]).
pub const STANDING_STEPS: usize = 3;

/// Has the vehicle whose recent poses are `history` (oldest first, the latest last) moved
/// within the last [`STANDING_STEPS`] steps?
pub fn in_motion<'a>(history: impl DoubleEndedIterator<Item = &'a Pose>) -> bool {
    let recent: Vec<&Pose> = history.rev().take(STANDING_STEPS + 1).collect();
    recent
        .windows(2)
        .any(|w| w[0].distance(w[1]) > 1e-6 || (w[0].theta - w[1].theta).abs() > 1e-6)
}

/// Where a vehicle stands in traffic, for the right of way: later variants go first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Activity {
    /// Standing in a parking or charging bay: parked, or waiting to pull out.
    Parked,
    /// Standing anywhere else (held, waiting its turn).
    Standing,
    /// Moved within the last [`STANDING_STEPS`] steps.
    Moving,
}

/// How close to a bay's pose counts as standing in it, map units.
pub const IN_BAY_TOLERANCE: f64 = 1.0;

/// The [`Activity`] of the vehicle whose recent poses are `history` (oldest first), on
/// `map`. Both sides of a pair compute it alike from the announced poses and the shared map.
pub fn activity<'a>(history: impl DoubleEndedIterator<Item = &'a Pose>, map: &Map) -> Activity {
    let recent: Vec<&Pose> = history.rev().take(STANDING_STEPS + 1).collect();
    if in_motion(recent.iter().rev().copied()) {
        return Activity::Moving;
    }
    let in_bay = recent.first().is_some_and(|now| {
        map.places
            .iter()
            .any(|p| p.kind != PlaceKind::Exit && p.pose.distance(now) <= IN_BAY_TOLERANCE)
    });
    if in_bay {
        Activity::Parked
    } else {
        Activity::Standing
    }
}

/// Does `a` have the right of way over `b`? Identical on both sides, as long as they see the
/// same poses: a vehicle in motion goes before one standing, and one standing in the aisle
/// before one standing in a bay (a parked car never blocks traffic, and one pulling out waits
/// for a gap; a car held beside a parked one may pass it); otherwise the one their
/// negotiation let go first (`a_first_by_round`, from [`declared_order`]), or, if their poses
/// declare no order, the smaller id.
pub fn right_of_way(
    a_activity: Activity,
    b_activity: Activity,
    a_first_by_round: Option<bool>,
    a: &str,
    b: &str,
) -> bool {
    if a_activity != b_activity {
        return a_activity > b_activity;
    }
    a_first_by_round.unwrap_or(a < b)
}

/// The order the pair's poses declare ([`cape_protocol::Pose::yields_to`]): `Some(true)` when
/// `b` yields to `a` and `a` not to `b`, `Some(false)` the other way round, `None` when both
/// or neither yield.
///
/// Both sides read it from the same two poses, so they agree even when one of them missed
/// the end of a round (a link that dropped its last utterance leaves each side with a
/// different go order; each may then believe it goes first). A pair whose declarations
/// conflict falls back to the ids, which both sides know alike.
pub fn declared_order(a_yields_to_b: bool, b_yields_to_a: bool) -> Option<bool> {
    match (a_yields_to_b, b_yields_to_a) {
        (false, true) => Some(true),
        (true, false) => Some(false),
        _ => None,
    }
}

/// How far a peer could have moved unseen, map units.
fn stale_growth(vehicle: &VehicleParams, age: Age) -> f64 {
    let steps = match age {
        // A pose from the step before mine is fresh: it is the latest there can be.
        Age::Steps(n) => (n.saturating_sub(1) as f64).min(MAX_STALE_STEPS),
        Age::UntrustedSteps(n) => n.saturating_sub(1) as f64,
        // On its own clock a peer may be anywhere in its current step as well.
        Age::Millis { elapsed, step_ms } => elapsed as f64 / step_ms.max(1) as f64,
        Age::Untrusted { elapsed, step_ms } => elapsed as f64 / step_ms.max(1) as f64 + 1.0,
    };
    steps * vehicle.max_step
}

#[cfg(test)]
mod tests {
    use super::*;
    use cape_protocol::AgentId;
    use proptest::prelude::*;

    fn table(poses: &[(&str, [f64; 3])]) -> PeerTable {
        let mut t = PeerTable::new();
        for (i, (id, p)) in poses.iter().enumerate() {
            let m = cape_protocol::Pose::new(
                AgentId::new(*id).unwrap(),
                i as u64 + 1,
                p[0],
                p[1],
                p[2],
            )
            .at_step(i as u64);
            t.on_pose(&m, 0).unwrap();
        }
        t
    }

    fn fresh(rule: PeerRule) -> impl Fn(&str, &PeerState) -> (Age, PeerRule) {
        move |_, _| (Age::Steps(1), rule)
    }

    #[test]
    fn blocks_a_step_into_a_peer() {
        let v = VehicleParams::default();
        // Peer 500 ahead (gap 50 already < 60 after moving).
        let peers = table(&[("car_2", [1000.0, 500.0, 0.0])]);
        let from = Pose::new(400.0, 500.0, 0.0);
        let to = Pose::new(500.0, 500.0, 0.0);
        let b = check_step(&v, &from, &to, &peers, fresh(PeerRule::Stays)).unwrap_err();
        assert_eq!(b.peer, "car_2");
        assert!(b.gap < 60.0);
        // Backing away is allowed even though it is still close.
        let back = Pose::new(350.0, 500.0, 0.0);
        assert!(check_step(&v, &to, &back, &peers, fresh(PeerRule::Stays)).is_ok());
    }

    #[test]
    fn keeps_clear_of_where_a_peer_with_the_right_of_way_can_go() {
        let v = VehicleParams::default();
        // Gap 310 between the footprints, head-on: the step leaves 160 to the peer where it
        // is, but the peer may come 150 closer and turn.
        let peers = table(&[("car_2", [760.0, 500.0, 180.0])]);
        let from = Pose::new(0.0, 500.0, 0.0);
        let to = Pose::new(150.0, 500.0, 0.0);
        assert!(check_step(&v, &from, &to, &peers, fresh(PeerRule::Stays)).is_ok());
        let b = check_step(&v, &from, &to, &peers, fresh(PeerRule::Roams)).unwrap_err();
        assert_eq!(b.rule, PeerRule::Roams);
        assert!(b.to_string().contains("right of way"), "{b}");
        // Backing off is always allowed.
        let back = Pose::new(-150.0, 500.0, 0.0);
        assert!(check_step(&v, &from, &back, &peers, fresh(PeerRule::Roams)).is_ok());
    }

    #[test]
    fn passing_side_by_side_is_allowed_for_the_one_with_the_right_of_way() {
        let v = VehicleParams::default();
        // Lateral gap 170 between footprints, moving in parallel.
        let peers = table(&[("car_2", [600.0, 870.0, 180.0])]);
        let from = Pose::new(0.0, 500.0, 0.0);
        let to = Pose::new(150.0, 500.0, 0.0);
        assert!(check_step(&v, &from, &to, &peers, fresh(PeerRule::Stays)).is_ok());
    }

    #[test]
    fn stale_peers_grow() {
        let v = VehicleParams::default();
        let peers = table(&[("car_2", [900.0, 500.0, 0.0])]);
        let from = Pose::new(100.0, 500.0, 0.0);
        let to = Pose::new(200.0, 500.0, 0.0);
        // Fresh: gap 250 after the step, fine. Three steps old: grown by 300, blocked.
        assert!(check_step(&v, &from, &to, &peers, fresh(PeerRule::Stays)).is_ok());
        assert!(check_step(&v, &from, &to, &peers, |_, _| (
            Age::Steps(4),
            PeerRule::Stays
        ))
        .is_err());
    }

    #[test]
    fn a_peer_taken_for_stopped_grows_by_what_it_could_drive_until_then_and_no_more() {
        let v = VehicleParams::default();
        // Its last pose at t = 10 s, its token gone at 10.5 s, holding by 13.5 s at the
        // latest; one step a second: 3.5 steps and the one it may be making, 4.5 steps.
        let age = Age::stopped_by(10_000, 13_500, 1_000);
        assert!(age.is_untrusted());
        assert!((stale_growth(&v, age) - 4.5 * v.max_step).abs() < 1e-9);
        // Already stopped when its last pose was taken: one step of doubt only.
        let still = Age::stopped_by(20_000, 20_000, 1_000);
        assert!((stale_growth(&v, still) - v.max_step).abs() < 1e-9);
        // A clock that went back gives no negative age.
        assert_eq!(
            stale_growth(&v, Age::stopped_by(5_000, 1_000, 1_000)),
            v.max_step
        );
        // 300 between the footprints after my step: a peer that stopped half a step after
        // its pose (225 of growth) leaves the separation; one that drove two more (450)
        // does not.
        let peers = table(&[("car_2", [950.0, 500.0, 0.0])]);
        let (from, to) = (Pose::new(100.0, 500.0, 0.0), Pose::new(200.0, 500.0, 0.0));
        let near = Age::stopped_by(30_000, 30_500, 1_000);
        assert!(check_step(&v, &from, &to, &peers, |_, _| (near, PeerRule::Stays)).is_ok());
        let far = Age::stopped_by(30_000, 32_000, 1_000);
        assert!(check_step(&v, &from, &to, &peers, |_, _| (far, PeerRule::Stays)).is_err());
    }

    #[test]
    fn an_untrusted_pose_grows_by_all_it_could_have_moved() {
        let v = VehicleParams::default();
        // 300 between the footprints after my step; one step a second.
        let peers = table(&[("car_2", [950.0, 500.0, 0.0])]);
        let from = Pose::new(100.0, 500.0, 0.0);
        let to = Pose::new(200.0, 500.0, 0.0);
        let step_ms = 1_000;
        let age = |elapsed| Age::live(elapsed, step_ms, 1_000);
        // 0.9 s old, within a max age of 1 s: trusted, grown by the 0.9 steps it could have
        // made (135): the step passes.
        assert_eq!(
            age(900),
            Age::Millis {
                elapsed: 900,
                step_ms
            }
        );
        assert!(check_step(&v, &from, &to, &peers, |_, _| (age(900), PeerRule::Stays)).is_ok());
        // 1.3 s old, beyond it: the 1.3 steps since and the one it may be making now (345):
        // refused, where the same age still trusted (195) would pass.
        assert!(age(1_300).is_untrusted());
        let trusted = Age::Millis {
            elapsed: 1_300,
            step_ms,
        };
        assert!(check_step(&v, &from, &to, &peers, |_, _| (trusted, PeerRule::Stays)).is_ok());
        let b =
            check_step(&v, &from, &to, &peers, |_, _| (age(1_300), PeerRule::Stays)).unwrap_err();
        assert_eq!(b.peer, "car_2");
        assert!(b.to_string().contains("1.3 s old, not trusted"), "{b}");
        // Backing away from it is still allowed (never frozen by a silent peer).
        let back = Pose::new(0.0, 500.0, 0.0);
        assert!(check_step(&v, &from, &back, &peers, |_, _| (
            age(1_300),
            PeerRule::Stays
        ))
        .is_ok());
    }

    #[test]
    fn standing_and_moving() {
        let p = |x: f64| Pose::new(x, 0.0, 0.0);
        assert!(in_motion([p(0.0), p(0.0), p(10.0)].iter()));
        assert!(in_motion([p(10.0), p(0.0), p(0.0), p(0.0)].iter()));
        assert!(!in_motion([p(10.0), p(0.0), p(0.0), p(0.0), p(0.0)].iter()));
        assert!(!in_motion([p(0.0)].iter()));
        // A turn in place is motion.
        assert!(in_motion([p(0.0), Pose::new(0.0, 0.0, 90.0)].iter()));
        // Standing in a bay is parked; standing elsewhere, or moving into the bay, is not.
        let map = Map::from_toml_str(
            "name = \"m\"\nwidth = 1000\nheight = 500\nunits_per_meter = 100\n\
             [[place]]\nname = \"1\"\nkind = \"parking\"\npose = [500, 100, -90]\n\
             [[place]]\nname = \"X\"\nkind = \"exit\"\npose = [900, 400, 0]\n",
            "m.toml",
        )
        .expect("map");
        let bay = Pose::new(500.0, 100.0, -90.0);
        assert_eq!(
            activity([bay, bay, bay, bay].iter(), &map),
            Activity::Parked
        );
        assert_eq!(
            activity([p(10.0), p(10.0), p(10.0), p(10.0)].iter(), &map),
            Activity::Standing
        );
        assert_eq!(activity([p(10.0), bay].iter(), &map), Activity::Moving);
        let exit = Pose::new(900.0, 400.0, 0.0);
        assert_eq!(
            activity([exit, exit, exit, exit].iter(), &map),
            Activity::Standing
        );
        // Movers go first, then those standing in the aisle, then the parked; then the
        // round's order; then the smaller id.
        use Activity::*;
        assert!(right_of_way(
            Moving,
            Standing,
            Some(false),
            "car_2",
            "car_1"
        ));
        assert!(!right_of_way(
            Standing,
            Moving,
            Some(true),
            "car_1",
            "car_2"
        ));
        assert!(right_of_way(Moving, Moving, Some(true), "car_2", "car_1"));
        assert!(right_of_way(Standing, Standing, None, "car_1", "car_2"));
        assert!(!right_of_way(Standing, Standing, None, "car_2", "car_1"));
        assert!(right_of_way(
            Standing,
            Parked,
            Some(false),
            "car_2",
            "car_1"
        ));
        assert!(!right_of_way(
            Parked,
            Standing,
            Some(true),
            "car_1",
            "car_2"
        ));
        assert!(right_of_way(Moving, Parked, None, "car_2", "car_1"));
    }

    #[test]
    fn the_declared_order_is_the_one_both_poses_agree_on() {
        assert_eq!(declared_order(false, true), Some(true));
        assert_eq!(declared_order(true, false), Some(false));
        // A round only one side completed: each believes it goes first, or each that the
        // other does. Neither order is shared, so the ids decide.
        assert_eq!(declared_order(false, false), None);
        assert_eq!(declared_order(true, true), None);
        assert!(right_of_way(
            Activity::Moving,
            Activity::Moving,
            declared_order(false, false),
            "car_1",
            "car_2"
        ));
    }

    /// A step from `p` of up to `max_step`, with any turn.
    fn step_from(p: Pose, (dx, dy, dtheta): (f64, f64, f64), max_step: f64) -> Pose {
        let d = dx.hypot(dy);
        let f = if d > max_step { max_step / d } else { 1.0 };
        Pose::new(p.x + dx * f, p.y + dy * f, p.theta + dtheta)
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            max_global_rejects: 1_000_000,
            ..ProptestConfig::default()
        })]

        /// Two vehicles that read the same two poses (their activities, and what each
        /// declares it yields to) give the way to exactly one of them, whatever each
        /// privately believes the last round said.
        #[test]
        fn exactly_one_of_a_pair_has_the_right_of_way(
            a_act in 0..3u8,
            b_act in 0..3u8,
            a_yields in any::<bool>(),
            b_yields in any::<bool>(),
            a_first_id in any::<bool>(),
        ) {
            let act = |n: u8| [Activity::Parked, Activity::Standing, Activity::Moving][n as usize];
            let (a, b) = if a_first_id { ("car_1", "car_2") } else { ("car_2", "car_1") };
            let a_has = right_of_way(act(a_act), act(b_act), declared_order(a_yields, b_yields), a, b);
            let b_has = right_of_way(act(b_act), act(a_act), declared_order(b_yields, a_yields), b, a);
            prop_assert!(a_has != b_has);
        }

        /// Whatever the two do, a pair whose steps both pass the guard (the one with the
        /// right of way taking the other where it is, the other keeping clear of everywhere
        /// it can go) keeps its separation through the step, from a start that the guard
        /// already called clear.
        #[test]
        fn a_pair_that_both_pass_keeps_apart(
            a in (0.0..1000.0f64, 0.0..1000.0f64, -179.0..180.0f64),
            b in (0.0..1000.0f64, 0.0..1000.0f64, -179.0..180.0f64),
            da in (-200.0..200.0f64, -200.0..200.0f64, -120.0..120.0f64),
            db in (-200.0..200.0f64, -200.0..200.0f64, -120.0..120.0f64),
            b_holds in any::<bool>(),
        ) {
            let v = VehicleParams::default();
            let (a0, b0) = (Pose::new(a.0, a.1, a.2), Pose::new(b.0, b.1, b.2));
            let a1 = step_from(a0, da, v.max_step);
            let b1 = if b_holds { b0 } else { step_from(b0, db, v.max_step) };
            let seen_by_a = table(&[("b", [b0.x, b0.y, b0.theta])]);
            let seen_by_b = table(&[("a", [a0.x, a0.y, a0.theta])]);
            // A has the right of way.
            let fp = &v.footprint;
            // (B may start anywhere, even within A's reach: then it must hold.)
            prop_assume!(footprint_gap(fp, &a0, fp, &b0) >= v.separation);
            let a_ok = check_step(&v, &a0, &a1, &seen_by_a, fresh(PeerRule::Stays)).is_ok();
            let b_ok = b_holds
                || check_step(&v, &b0, &b1, &seen_by_b, fresh(PeerRule::Roams)).is_ok();
            prop_assume!(a_ok && b_ok);
            let gap = step_separation(fp, &a0, &a1, fp, &b0, &b1);
            prop_assert!(
                gap >= v.separation - 2.0 * SEPARATION_TOLERANCE - 1e-6,
                "gap {gap} between {a0:?}→{a1:?} and {b0:?}→{b1:?}"
            );
        }
    }
}
