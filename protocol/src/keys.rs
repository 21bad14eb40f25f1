//! Key expressions: the only place in the workspace where keys are spelled.
//!
//! | key | [`Key`] | publisher | payload |
//! |---|---|---|---|
//! | `cape/<fleet>/agent/<id>/alive` | [`Key::AgentAlive`] | liveliness token of agent `<id>` | none |
//! | `cape/<fleet>/agent/<id>/pose` | [`Key::AgentPose`] | agent `<id>` | [`Pose`](crate::Pose) |
//! | `cape/<fleet>/agent/<id>/log` | [`Key::AgentLog`] | agent `<id>` | [`Decision`](crate::Decision) |
//! | `cape/<fleet>/agent/<id>/say` | [`Key::AgentSay`] | a human or operator | [`Instruction`](crate::Instruction) to `<id>` |
//! | `cape/<fleet>/session/<session>` | [`Key::Session`] | session members | [`SessionMsg`](crate::SessionMsg) |
//! | `cape/<fleet>/sim/clock` | [`Key::SimClock`] | simulator | [`Tick`](crate::Tick) |
//! | `cape/<fleet>/sim/<id>/state` | [`Key::SimState`] | simulator | [`VehicleState`](crate::VehicleState) of `<id>` |
//! | `cape/<fleet>/sim/<id>/cmd` | [`Key::SimCmd`] | agent `<id>` | [`Command`](crate::Command) |
//! | `cape/<fleet>/agent/<id>/probe` | [`Key::AgentProbe`] | agent `<id>`, at start (client mode) | anything: checks the network delivers what the agent puts |
//! | `cape/<fleet>/agent/<id>/robot/pose` | [`Key::RobotPose`] | robot `<id>`'s adapter | [`RobotPose`](crate::RobotPose) |
//! | `cape/<fleet>/agent/<id>/robot/cmd` | [`Key::RobotCmd`] | agent `<id>` | [`Command`](crate::Command) for the robot |
//! | `cape/<fleet>/agent/<id>/clock` | [`Key::AgentClock`] | agent `<id>` (live) | [`ClockSync`](crate::ClockSync) |
//!
//! The robot keys are defaults: `cape-agent run --body robot` takes others on its command
//! line. They sit under the agent's own prefix, so a site ACL that lets each robot write only
//! under `cape/<fleet>/agent/<its id>/**` covers them.
//!
//! Build a concrete key with [`Key::to_key_expr`] (or the shorthands such as [`pose`]),
//! a subscription with [`KeyKind::subscription`], and read back which key a sample came on
//! with [`parse_key`]. The id a key carries ([`Key::id`]) is what
//! [`decode`](crate::decode) checks the message against.
//!
//! ```
//! use cape_protocol::{keys, AgentId, FleetId, Key, KeyKind};
//! let fleet = FleetId::new("demo")?;
//! let car = AgentId::new("car_1")?;
//! assert_eq!(keys::pose(&fleet, &car), "cape/demo/agent/car_1/pose");
//! assert_eq!(KeyKind::AgentPose.subscription(&fleet), "cape/demo/agent/*/pose");
//! assert_eq!(
//!     keys::parse_key(&fleet, "cape/demo/agent/car_1/pose"),
//!     Some(Key::AgentPose(car.clone()))
//! );
//! assert_eq!(keys::parse_key(&fleet, "cape/other/agent/car_1/pose"), None);
//! # Ok::<(), cape_protocol::IdError>(())
//! ```

use crate::id::{AgentId, FleetId, SessionId};

/// First segment of every key.
pub const ROOT: &str = "cape";

/// One concrete key of a fleet, with the id it carries.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[non_exhaustive]
pub enum Key {
    /// `cape/<fleet>/agent/<id>/alive`: liveliness token of an agent.
    AgentAlive(AgentId),
    /// `cape/<fleet>/agent/<id>/pose`: the agent's pose announcements.
    AgentPose(AgentId),
    /// `cape/<fleet>/agent/<id>/log`: the agent's decision log.
    AgentLog(AgentId),
    /// `cape/<fleet>/agent/<id>/say`: instructions addressed to the agent.
    AgentSay(AgentId),
    /// `cape/<fleet>/session/<session>`: all traffic of one negotiation session.
    Session(SessionId),
    /// `cape/<fleet>/sim/clock`: the simulator's step clock.
    SimClock,
    /// `cape/<fleet>/sim/<id>/state`: the true state of vehicle `<id>`.
    SimState(AgentId),
    /// `cape/<fleet>/sim/<id>/cmd`: motion commands of vehicle `<id>`.
    SimCmd(AgentId),
    /// `cape/<fleet>/agent/<id>/probe`: the agent's start-up check that the network (a
    /// router's access control) lets its own puts through.
    AgentProbe(AgentId),
    /// `cape/<fleet>/agent/<id>/robot/pose`: a real robot's pose, from its stack's adapter.
    RobotPose(AgentId),
    /// `cape/<fleet>/agent/<id>/robot/cmd`: the verified waypoint of each step, for the
    /// robot's stack.
    RobotCmd(AgentId),
    /// `cape/<fleet>/agent/<id>/clock`: the agent's clock exchanges with its peers (live).
    AgentClock(AgentId),
}

/// The kind of a [`Key`], without its id: what a subscription selects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[non_exhaustive]
pub enum KeyKind {
    /// See [`Key::AgentAlive`].
    AgentAlive,
    /// See [`Key::AgentPose`].
    AgentPose,
    /// See [`Key::AgentLog`].
    AgentLog,
    /// See [`Key::AgentSay`].
    AgentSay,
    /// See [`Key::Session`].
    Session,
    /// See [`Key::SimClock`].
    SimClock,
    /// See [`Key::SimState`].
    SimState,
    /// See [`Key::SimCmd`].
    SimCmd,
    /// See [`Key::AgentProbe`].
    AgentProbe,
    /// See [`Key::RobotPose`].
    RobotPose,
    /// See [`Key::RobotCmd`].
    RobotCmd,
    /// See [`Key::AgentClock`].
    AgentClock,
}

impl KeyKind {
    /// Every kind, in table order.
    pub const ALL: [KeyKind; 12] = [
        KeyKind::AgentAlive,
        KeyKind::AgentPose,
        KeyKind::AgentLog,
        KeyKind::AgentSay,
        KeyKind::Session,
        KeyKind::SimClock,
        KeyKind::SimState,
        KeyKind::SimCmd,
        KeyKind::AgentProbe,
        KeyKind::RobotPose,
        KeyKind::RobotCmd,
        KeyKind::AgentClock,
    ];

    /// The key expression that subscribes to every key of this kind in `fleet`, with `*` in
    /// place of the id: e.g. `cape/<fleet>/agent/*/pose`, `cape/<fleet>/session/*`.
    /// [`KeyKind::SimClock`] has no id, so its subscription is the key itself.
    pub fn subscription(self, fleet: &FleetId) -> String {
        self.spell(fleet, "*")
    }

    fn spell(self, fleet: &FleetId, id: &str) -> String {
        match self {
            KeyKind::AgentAlive => format!("{ROOT}/{fleet}/agent/{id}/alive"),
            KeyKind::AgentPose => format!("{ROOT}/{fleet}/agent/{id}/pose"),
            KeyKind::AgentLog => format!("{ROOT}/{fleet}/agent/{id}/log"),
            KeyKind::AgentSay => format!("{ROOT}/{fleet}/agent/{id}/say"),
            KeyKind::Session => format!("{ROOT}/{fleet}/session/{id}"),
            KeyKind::SimClock => format!("{ROOT}/{fleet}/sim/clock"),
            KeyKind::SimState => format!("{ROOT}/{fleet}/sim/{id}/state"),
            KeyKind::SimCmd => format!("{ROOT}/{fleet}/sim/{id}/cmd"),
            KeyKind::AgentProbe => format!("{ROOT}/{fleet}/agent/{id}/probe"),
            KeyKind::RobotPose => format!("{ROOT}/{fleet}/agent/{id}/robot/pose"),
            KeyKind::RobotCmd => format!("{ROOT}/{fleet}/agent/{id}/robot/cmd"),
            KeyKind::AgentClock => format!("{ROOT}/{fleet}/agent/{id}/clock"),
        }
    }
}

impl Key {
    /// The key's kind.
    pub fn kind(&self) -> KeyKind {
        match self {
            Key::AgentAlive(_) => KeyKind::AgentAlive,
            Key::AgentPose(_) => KeyKind::AgentPose,
            Key::AgentLog(_) => KeyKind::AgentLog,
            Key::AgentSay(_) => KeyKind::AgentSay,
            Key::Session(_) => KeyKind::Session,
            Key::SimClock => KeyKind::SimClock,
            Key::SimState(_) => KeyKind::SimState,
            Key::SimCmd(_) => KeyKind::SimCmd,
            Key::AgentProbe(_) => KeyKind::AgentProbe,
            Key::RobotPose(_) => KeyKind::RobotPose,
            Key::RobotCmd(_) => KeyKind::RobotCmd,
            Key::AgentClock(_) => KeyKind::AgentClock,
        }
    }

    /// The id segment the key carries (agent id or session id); `None` for `sim/clock`.
    ///
    /// Pass it to [`decode`](crate::decode) so a message that claims another id is
    /// rejected as spoofed.
    pub fn id(&self) -> Option<&str> {
        match self {
            Key::AgentAlive(id)
            | Key::AgentPose(id)
            | Key::AgentLog(id)
            | Key::AgentSay(id)
            | Key::SimState(id)
            | Key::SimCmd(id)
            | Key::AgentProbe(id)
            | Key::RobotPose(id)
            | Key::RobotCmd(id)
            | Key::AgentClock(id) => Some(id.as_str()),
            Key::Session(s) => Some(s.as_str()),
            Key::SimClock => None,
        }
    }

    /// The key expression of this key in `fleet`.
    pub fn to_key_expr(&self, fleet: &FleetId) -> String {
        self.kind().spell(fleet, self.id().unwrap_or(""))
    }
}

/// Every key of `fleet`: `cape/<fleet>/**` (for recorders and bridges).
pub fn fleet_subscription(fleet: &FleetId) -> String {
    format!("{ROOT}/{fleet}/**")
}

/// `cape/<fleet>/agent/<id>/alive`.
pub fn alive(fleet: &FleetId, id: &AgentId) -> String {
    Key::AgentAlive(id.clone()).to_key_expr(fleet)
}

/// `cape/<fleet>/agent/<id>/pose`.
pub fn pose(fleet: &FleetId, id: &AgentId) -> String {
    Key::AgentPose(id.clone()).to_key_expr(fleet)
}

/// `cape/<fleet>/agent/<id>/log`.
pub fn log(fleet: &FleetId, id: &AgentId) -> String {
    Key::AgentLog(id.clone()).to_key_expr(fleet)
}

/// `cape/<fleet>/agent/<id>/say`.
pub fn say(fleet: &FleetId, id: &AgentId) -> String {
    Key::AgentSay(id.clone()).to_key_expr(fleet)
}

/// `cape/<fleet>/session/<session>`.
pub fn session(fleet: &FleetId, session: &SessionId) -> String {
    Key::Session(session.clone()).to_key_expr(fleet)
}

/// `cape/<fleet>/sim/clock`.
pub fn sim_clock(fleet: &FleetId) -> String {
    Key::SimClock.to_key_expr(fleet)
}

/// `cape/<fleet>/sim/<id>/state`.
pub fn sim_state(fleet: &FleetId, id: &AgentId) -> String {
    Key::SimState(id.clone()).to_key_expr(fleet)
}

/// `cape/<fleet>/sim/<id>/cmd`.
pub fn sim_cmd(fleet: &FleetId, id: &AgentId) -> String {
    Key::SimCmd(id.clone()).to_key_expr(fleet)
}

/// `cape/<fleet>/agent/<id>/probe`.
pub fn probe(fleet: &FleetId, id: &AgentId) -> String {
    Key::AgentProbe(id.clone()).to_key_expr(fleet)
}

/// `cape/<fleet>/agent/<id>/robot/pose`: the default key a robot's pose comes on.
pub fn robot_pose(fleet: &FleetId, id: &AgentId) -> String {
    Key::RobotPose(id.clone()).to_key_expr(fleet)
}

/// `cape/<fleet>/agent/<id>/robot/cmd`: the default key the robot's waypoints go on.
pub fn robot_cmd(fleet: &FleetId, id: &AgentId) -> String {
    Key::RobotCmd(id.clone()).to_key_expr(fleet)
}

/// `cape/<fleet>/agent/<id>/clock`.
pub fn clock(fleet: &FleetId, id: &AgentId) -> String {
    Key::AgentClock(id.clone()).to_key_expr(fleet)
}

/// Which key of `fleet` the concrete key expression `key` is, with its id.
///
/// Returns `None` for a key of another fleet, a key of unknown shape, a key with a
/// wildcard, or a key whose id segment is not a valid id. A trailing `/` or an empty
/// segment makes the key unknown.
pub fn parse_key(fleet: &FleetId, key: &str) -> Option<Key> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let rest = rest.strip_prefix(fleet.as_str())?.strip_prefix('/')?;
    let parts: Vec<&str> = rest.split('/').collect();
    match parts.as_slice() {
        ["agent", id, topic] => {
            let id = AgentId::new(*id).ok()?;
            match *topic {
                "alive" => Some(Key::AgentAlive(id)),
                "pose" => Some(Key::AgentPose(id)),
                "log" => Some(Key::AgentLog(id)),
                "say" => Some(Key::AgentSay(id)),
                "probe" => Some(Key::AgentProbe(id)),
                "clock" => Some(Key::AgentClock(id)),
                _ => None,
            }
        }
        ["agent", id, "robot", topic] => {
            let id = AgentId::new(*id).ok()?;
            match *topic {
                "pose" => Some(Key::RobotPose(id)),
                "cmd" => Some(Key::RobotCmd(id)),
                _ => None,
            }
        }
        ["session", id] => SessionId::new(*id).ok().map(Key::Session),
        ["sim", "clock"] => Some(Key::SimClock),
        ["sim", id, topic] => {
            let id = AgentId::new(*id).ok()?;
            match *topic {
                "state" => Some(Key::SimState(id)),
                "cmd" => Some(Key::SimCmd(id)),
                _ => None,
            }
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fleet() -> FleetId {
        FleetId::new("demo").unwrap()
    }

    fn all_keys() -> Vec<Key> {
        let a = AgentId::new("car_1").unwrap();
        vec![
            Key::AgentAlive(a.clone()),
            Key::AgentPose(a.clone()),
            Key::AgentLog(a.clone()),
            Key::AgentSay(a.clone()),
            Key::Session(SessionId::new("s0-0123456789abcdef").unwrap()),
            Key::SimClock,
            Key::SimState(a.clone()),
            Key::SimCmd(a.clone()),
            Key::AgentProbe(a.clone()),
            Key::RobotPose(a.clone()),
            Key::RobotCmd(a.clone()),
            Key::AgentClock(a),
        ]
    }

    #[test]
    fn spelled_as_in_the_design() {
        let f = fleet();
        let spelled: Vec<String> = all_keys().iter().map(|k| k.to_key_expr(&f)).collect();
        assert_eq!(
            spelled,
            [
                "cape/demo/agent/car_1/alive",
                "cape/demo/agent/car_1/pose",
                "cape/demo/agent/car_1/log",
                "cape/demo/agent/car_1/say",
                "cape/demo/session/s0-0123456789abcdef",
                "cape/demo/sim/clock",
                "cape/demo/sim/car_1/state",
                "cape/demo/sim/car_1/cmd",
                "cape/demo/agent/car_1/probe",
                "cape/demo/agent/car_1/robot/pose",
                "cape/demo/agent/car_1/robot/cmd",
                "cape/demo/agent/car_1/clock",
            ]
        );
    }

    #[test]
    fn round_trip_every_key() {
        let f = fleet();
        for k in all_keys() {
            assert_eq!(parse_key(&f, &k.to_key_expr(&f)), Some(k.clone()), "{k:?}");
        }
    }

    #[test]
    fn subscriptions() {
        let f = fleet();
        let subs: Vec<String> = KeyKind::ALL.iter().map(|k| k.subscription(&f)).collect();
        assert_eq!(
            subs,
            [
                "cape/demo/agent/*/alive",
                "cape/demo/agent/*/pose",
                "cape/demo/agent/*/log",
                "cape/demo/agent/*/say",
                "cape/demo/session/*",
                "cape/demo/sim/clock",
                "cape/demo/sim/*/state",
                "cape/demo/sim/*/cmd",
                "cape/demo/agent/*/probe",
                "cape/demo/agent/*/robot/pose",
                "cape/demo/agent/*/robot/cmd",
                "cape/demo/agent/*/clock",
            ]
        );
        assert_eq!(fleet_subscription(&f), "cape/demo/**");
    }

    #[test]
    fn rejects_foreign_and_malformed_keys() {
        let f = fleet();
        for k in [
            "",
            "cape",
            "cape/demo",
            "cape/demo/",
            "cape/demox/agent/car_1/pose",
            "cape/dem/agent/car_1/pose",
            "capex/demo/agent/car_1/pose",
            "cape/other/agent/car_1/pose",
            "cape/demo/agent/*/pose",
            "cape/demo/agent/car_1/pose/",
            "cape/demo/agent//pose",
            "cape/demo/agent/car_1/speed",
            "cape/demo/agent/car_1",
            "cape/demo/session/*",
            "cape/demo/session/a/b",
            "cape/demo/sim/clock/x",
            "cape/demo/sim/car_1/teleport",
            "cape/demo/sim/@x/state",
            "cape/demo/agent/car_1/robot/teleport",
            "cape/demo/agent/car_1/robot",
            "/cape/demo/sim/clock",
        ] {
            assert_eq!(parse_key(&f, k), None, "{k:?}");
        }
    }

    #[test]
    fn id_of_key() {
        let f = fleet();
        let k = parse_key(&f, "cape/demo/sim/car_9/cmd").unwrap();
        assert_eq!(k.id(), Some("car_9"));
        assert_eq!(k.kind(), KeyKind::SimCmd);
        assert_eq!(Key::SimClock.id(), None);
    }
}
