//! Robot → agent: the pose a real robot's stack reports, for the agent's robot body.
//!
//! A robot stack (ROS 2 through `zenoh-bridge-ros2dds` or rmw_zenoh, or a vendor SDK) is
//! attached by a small adapter that puts the robot's pose, in the map frame, on the robot
//! pose key ([`keys::robot_pose`](crate::keys::robot_pose) by default) and drives the robot
//! to the waypoint of each [`Command`](crate::Command) the agent puts on the robot command
//! key. The pose is deliberately the smallest thing an adapter can write:
//!
//! ```json
//! {"x": 1250.0, "y": 830.5, "theta": -90.0, "stamp_ms": 1765963200123}
//! ```
//!
//! `x`, `y` in map units, `theta` in degrees (the map frame of the fleet file), `stamp_ms`
//! the robot's clock when the pose was measured (Unix milliseconds). Unknown fields are
//! ignored, as in every message. It carries no version, id or sequence number: it does not
//! cross the fleet, only the link between one robot and its own agent.

use crate::codec::{DecodeError, MAX_MESSAGE_BYTES};
use serde::{Deserialize, Serialize};

/// A robot's pose in the map frame, as its adapter reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotPose {
    /// Map units.
    pub x: f64,
    /// Map units.
    pub y: f64,
    /// Heading, degrees.
    pub theta: f64,
    /// When the pose was measured, on the robot's clock (Unix ms).
    pub stamp_ms: u64,
}

/// The largest robot pose accepted, bytes (the same limit as any message).
pub const MAX_ROBOT_POSE_BYTES: usize = MAX_MESSAGE_BYTES;

/// Decodes a robot pose: at most [`MAX_ROBOT_POSE_BYTES`], a JSON object with the four
/// fields, every coordinate finite.
///
/// ```
/// use cape_protocol::robot::decode_robot_pose;
/// let p = decode_robot_pose(br#"{"x":1.5,"y":2,"theta":90,"stamp_ms":7}"#)?;
/// assert_eq!((p.x, p.y, p.theta, p.stamp_ms), (1.5, 2.0, 90.0, 7));
/// assert!(decode_robot_pose(br#"{"x":1,"y":2,"theta":90}"#).is_err());
/// # Ok::<(), cape_protocol::DecodeError>(())
/// ```
pub fn decode_robot_pose(bytes: &[u8]) -> Result<RobotPose, DecodeError> {
    if bytes.len() > MAX_ROBOT_POSE_BYTES {
        return Err(DecodeError::Oversized {
            len: bytes.len(),
            limit: MAX_ROBOT_POSE_BYTES,
        });
    }
    let pose: RobotPose =
        serde_json::from_slice(bytes).map_err(|e| DecodeError::Malformed(e.to_string()))?;
    for (field, v) in [("x", pose.x), ("y", pose.y), ("theta", pose.theta)] {
        if !v.is_finite() {
            return Err(DecodeError::Invalid(format!("{field} is not finite")));
        }
    }
    Ok(pose)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_what_it_must() {
        assert!(matches!(
            decode_robot_pose(b"[1,2,3]"),
            Err(DecodeError::Malformed(_))
        ));
        assert!(matches!(
            decode_robot_pose(br#"{"x":"1","y":2,"theta":0,"stamp_ms":1}"#),
            Err(DecodeError::Malformed(_))
        ));
        assert!(matches!(
            decode_robot_pose(br#"{"x":1,"y":2,"theta":0,"stamp_ms":-1}"#),
            Err(DecodeError::Malformed(_))
        ));
        // JSON has no NaN, but 1e999 parses to infinity.
        assert!(matches!(
            decode_robot_pose(br#"{"x":1e999,"y":2,"theta":0,"stamp_ms":1}"#),
            Err(DecodeError::Invalid(_)) | Err(DecodeError::Malformed(_))
        ));
        let big = vec![b' '; MAX_ROBOT_POSE_BYTES + 1];
        assert!(matches!(
            decode_robot_pose(&big),
            Err(DecodeError::Oversized { .. })
        ));
        let ok = decode_robot_pose(br#"{"x":1,"y":2,"theta":3,"stamp_ms":4,"frame":"map"}"#);
        assert_eq!(
            ok,
            Ok(RobotPose {
                x: 1.0,
                y: 2.0,
                theta: 3.0,
                stamp_ms: 4
            })
        );
    }
}
