//! The runtime guard (§7.10): under every program, the agent never executes a step whose
//! swept footprint comes within `separation` of a peer, whatever the plan said.
//!
//! A peer is where it was last seen, moving on as it last moved (one step of constant-velocity
//! extrapolation, so two vehicles driving at each other both see the closing speed), and
//! grown by how far it could have gone unseen since that pose was taken (nothing in lockstep
//! with fresh poses). A step is blocked when it ends closer than `separation` to a peer and
//! closer than the vehicle already is: moving away from a peer is always allowed, so the
//! guard can never freeze a vehicle that is already too close.

use crate::peers::{PeerState, PeerTable};
use cape_planner::collision::{footprint_gap, step_separation, SEPARATION_TOLERANCE};
use cape_planner::geom::{Pose, VehicleParams};

/// At most this many steps' worth of unseen motion grow a stale peer, so a peer that went
/// silent long ago does not swell to fill the map (its neighbours still keep clear of it).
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
}

impl std::fmt::Display for Blocked {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "runtime guard: the step would leave {:.0} to {} (separation {:.0})",
            self.gap, self.peer, self.separation
        )
    }
}

/// Checks my step `from → to` against every known peer. `age_of` says how old each peer's
/// pose is.
///
/// `lookahead` is how many steps of the peer's last velocity its footprint is swept over:
/// 1 in lockstep (every vehicle moves through the same step), 2 when vehicles step on their
/// own clocks, since a peer may be anywhere in its current step as well as the next.
pub fn check_step(
    vehicle: &VehicleParams,
    from: &Pose,
    to: &Pose,
    peers: &PeerTable,
    lookahead: u32,
    age_of: impl Fn(&PeerState) -> Age,
) -> Result<(), Blocked> {
    let fp = &vehicle.footprint;
    let mut worst: Option<Blocked> = None;
    for (id, peer) in peers.iter() {
        let grow = stale_growth(vehicle, age_of(peer));
        let ahead = extrapolate(vehicle, peer, f64::from(lookahead.max(1)));
        // The peer may keep going or stop: the step must be safe against both.
        let gap = step_separation(fp, from, to, fp, &peer.pose, &ahead)
            .min(step_separation(fp, from, to, fp, &peer.pose, &peer.pose))
            - grow;
        if gap >= vehicle.separation {
            continue;
        }
        let now_gap = footprint_gap(fp, from, fp, &peer.pose) - grow;
        let end_gap = footprint_gap(fp, to, fp, &peer.pose) - grow;
        // (step_separation may read up to its tolerance low; do not call that closer.) In
        // contact already, only a step that ends further apart is a way out, never one
        // that drives on through the peer.
        // Judged on the exact end gap, so the swept bound's tolerance cannot let a vehicle
        // creep closer half a unit at a time.
        let not_closer =
            end_gap >= now_gap - 1e-9 && gap >= now_gap.min(end_gap) - SEPARATION_TOLERANCE - 1e-6;
        let way_out = if now_gap > 0.0 {
            not_closer
        } else {
            end_gap > now_gap + 1e-6
        };
        if way_out {
            continue;
        }
        if worst.as_ref().is_none_or(|w| gap < w.gap) {
            worst = Some(Blocked {
                peer: id.to_string(),
                gap,
                separation: vehicle.separation,
            });
        }
    }
    match worst {
        Some(b) => Err(b),
        None => Ok(()),
    }
}

/// Where the peer is after `steps` more steps at its last observed velocity (a jump longer
/// than `max_step` is not believed and the peer is taken to stay).
fn extrapolate(vehicle: &VehicleParams, peer: &PeerState, steps: f64) -> Pose {
    match peer.previous {
        Some(prev) if prev.distance(&peer.pose) <= vehicle.max_step * 1.05 => Pose::new(
            peer.pose.x + (peer.pose.x - prev.x) * steps,
            peer.pose.y + (peer.pose.y - prev.y) * steps,
            peer.pose.theta,
        ),
        _ => peer.pose,
    }
}

/// How far a peer could have moved unseen, map units.
fn stale_growth(vehicle: &VehicleParams, age: Age) -> f64 {
    let steps = match age {
        // A pose from the step before mine is fresh: it is the latest there can be.
        Age::Steps(n) => n.saturating_sub(1) as f64,
        Age::Millis { elapsed, step_ms } => {
            let step_ms = step_ms.max(1);
            (elapsed.saturating_sub(step_ms)) as f64 / step_ms as f64
        }
    };
    steps.min(MAX_STALE_STEPS) * vehicle.max_step
}

#[cfg(test)]
mod tests {
    use super::*;
    use cape_protocol::AgentId;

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

    #[test]
    fn blocks_a_step_into_a_peer() {
        let v = VehicleParams::default();
        // Peer 500 ahead (gap 50 already < 60 after moving).
        let peers = table(&[("car_2", [1000.0, 500.0, 0.0])]);
        let from = Pose::new(400.0, 500.0, 0.0);
        let to = Pose::new(500.0, 500.0, 0.0);
        let b = check_step(&v, &from, &to, &peers, 1, |_| Age::Steps(1)).unwrap_err();
        assert_eq!(b.peer, "car_2");
        assert!(b.gap < 60.0);
        // Backing away is allowed even though it is still close.
        let back = Pose::new(350.0, 500.0, 0.0);
        assert!(check_step(&v, &to, &back, &peers, 1, |_| Age::Steps(1)).is_ok());
    }

    #[test]
    fn sees_a_peer_coming_head_on() {
        let v = VehicleParams::default();
        // Gap now 210; both move 150 towards each other: the static check alone would pass.
        let mut peers = PeerTable::new();
        let id = AgentId::new("car_2").unwrap();
        peers
            .on_pose(
                &cape_protocol::Pose::new(id.clone(), 1, 810.0, 500.0, 180.0).at_step(1),
                0,
            )
            .unwrap();
        peers
            .on_pose(
                &cape_protocol::Pose::new(id, 2, 660.0, 500.0, 180.0).at_step(2),
                0,
            )
            .unwrap();
        let from = Pose::new(0.0, 500.0, 0.0);
        let to = Pose::new(150.0, 500.0, 0.0);
        assert!(check_step(&v, &from, &to, &peers, 1, |_| Age::Steps(1)).is_err());
    }

    #[test]
    fn passing_side_by_side_is_allowed() {
        let v = VehicleParams::default();
        // Lateral gap 170 between footprints, moving in parallel.
        let peers = table(&[("car_2", [600.0, 870.0, 180.0])]);
        let from = Pose::new(0.0, 500.0, 0.0);
        let to = Pose::new(150.0, 500.0, 0.0);
        assert!(check_step(&v, &from, &to, &peers, 1, |_| Age::Steps(1)).is_ok());
    }

    #[test]
    fn stale_peers_grow() {
        let v = VehicleParams::default();
        let peers = table(&[("car_2", [900.0, 500.0, 0.0])]);
        let from = Pose::new(100.0, 500.0, 0.0);
        let to = Pose::new(200.0, 500.0, 0.0);
        // Fresh: gap 250 after the step, fine. Three steps old: grown by 300, blocked.
        assert!(check_step(&v, &from, &to, &peers, 1, |_| Age::Steps(1)).is_ok());
        assert!(check_step(&v, &from, &to, &peers, 1, |_| Age::Steps(4)).is_err());
    }
}
