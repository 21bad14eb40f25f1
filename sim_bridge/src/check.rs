//! The simulator's checks of a fleet, on top of what [`Fleet::load`] already refuses (unknown
//! keys, unknown places, a start or goal point inside an obstacle or outside the map):
//! footprint-level checks that need the collision geometry. Run before anything starts.
//!
//! Refused ([`FleetCheckError`], with the file, line, agent and key):
//! - a start whose footprint touches an obstacle or leaves the map (it would collide at
//!   step 0);
//! - a start whose footprint touches another vehicle's start footprint;
//! - a parking goal whose footprint touches another vehicle's start footprint;
//! - a goal whose footprint touches an obstacle or leaves the map (it can never be reached).
//!
//! Warned about ([`FleetWarning`]), since the planners need their margins but the world does
//! not: a start or goal closer than `safety_margin` to an obstacle, two starts closer than
//! `separation`, two vehicles parking at the same goal.

use cape_planner::collision::{footprint_gap, Nearest};
use cape_planner::fleet::Fleet;
use cape_planner::map::{Location, PlaceKind};
use serde::Deserialize;
use std::fmt;
use std::ops::Range;

/// A fleet the simulator refuses to run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{at}: {problem}")]
pub struct FleetCheckError {
    /// Where: the fleet file, the line of the agent's key, the agent and the key.
    pub at: Location,
    /// What is wrong.
    pub problem: String,
}

/// Something that will probably go wrong, but need not.
#[derive(Debug, Clone, PartialEq)]
pub struct FleetWarning {
    /// Where.
    pub at: Location,
    /// What.
    pub problem: String,
}

impl fmt::Display for FleetWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.at, self.problem)
    }
}

/// Checks `fleet` (loaded from the file `file` whose text is `text`, used to find lines) for
/// the simulator. Returns the warnings, or the first reason to refuse it.
pub fn check_fleet(
    fleet: &Fleet,
    file: &str,
    text: &str,
) -> Result<Vec<FleetWarning>, FleetCheckError> {
    let spans = AgentSpans::parse(text);
    let at = |index: usize, key: &str| -> Location {
        let id = fleet
            .agents
            .get(index)
            .map(|a| a.id.as_str())
            .unwrap_or("?");
        let line = spans.line_of(text, index, key);
        Location {
            file: file.into(),
            line,
            item: Some(format!("agent {id:?}").into_boxed_str()),
            key: Some(key.into()),
        }
    };
    let world = cape_planner::collision::World::new(&fleet.map, fleet.vehicle);
    let fp = fleet.vehicle.footprint;
    let margin = fleet.vehicle.safety_margin;
    let describe = |n: Nearest| match n {
        Nearest::Boundary => "the map boundary".to_string(),
        Nearest::Obstacle(i) => fleet
            .map
            .obstacles
            .get(i)
            .map(|o| format!("obstacle {:?}", o.name))
            .unwrap_or_else(|| format!("obstacle #{i}")),
        Nearest::Nothing => "nothing".to_string(),
    };
    let mut warnings = Vec::new();
    for (i, a) in fleet.agents.iter().enumerate() {
        for (key, pose) in [("start", a.start_pose), ("goal", a.goal_pose)] {
            let c = world.pose_clearance(&pose);
            if c.distance <= 0.0 {
                return Err(FleetCheckError {
                    at: at(i, key),
                    problem: format!(
                        "the vehicle's footprint at ({:.0}, {:.0}, {:.0}) touches {}",
                        pose.x,
                        pose.y,
                        pose.theta,
                        describe(c.nearest)
                    ),
                });
            }
            if c.distance < margin {
                warnings.push(FleetWarning {
                    at: at(i, key),
                    problem: format!(
                        "the footprint is {:.1} from {}, less than the safety margin {margin:.0}: \
                         the planner may refuse it",
                        c.distance,
                        describe(c.nearest)
                    ),
                });
            }
        }
        for b in fleet.agents.iter().filter(|b| b.id != a.id) {
            // A parking goal on another vehicle's start: that vehicle stands there when the
            // episode begins, so this one would drive into it or wait on it.
            let parks = a
                .goal_place(&fleet.map)
                .is_none_or(|p| p.kind != PlaceKind::Exit);
            if parks && footprint_gap(&fp, &a.goal_pose, &fp, &b.start_pose) <= 0.0 {
                return Err(FleetCheckError {
                    at: at(i, "goal"),
                    problem: format!(
                        "the vehicle's goal footprint touches agent {:?}'s start footprint",
                        b.id
                    ),
                });
            }
        }
        for b in &fleet.agents[..i] {
            let gap = footprint_gap(&fp, &a.start_pose, &fp, &b.start_pose);
            if gap <= 0.0 {
                return Err(FleetCheckError {
                    at: at(i, "start"),
                    problem: format!(
                        "the vehicle's start footprint touches agent {:?}'s start footprint",
                        b.id
                    ),
                });
            }
            if gap < fleet.vehicle.separation {
                warnings.push(FleetWarning {
                    at: at(i, "start"),
                    problem: format!(
                        "starts {gap:.1} from agent {:?}, less than the separation {:.0}",
                        b.id, fleet.vehicle.separation
                    ),
                });
            }
            let exits = |s: &cape_planner::fleet::AgentSpec| {
                s.goal_place(&fleet.map)
                    .is_some_and(|p| p.kind == PlaceKind::Exit)
            };
            if !exits(a) && !exits(b) && footprint_gap(&fp, &a.goal_pose, &fp, &b.goal_pose) <= 0.0
            {
                warnings.push(FleetWarning {
                    at: at(i, "goal"),
                    problem: format!(
                        "parks where agent {:?} parks: at most one of them can arrive",
                        b.id
                    ),
                });
            }
        }
    }
    Ok(warnings)
}

/// Byte spans of one `[[agent]]` table and of its `start` and `goal` values.
type Spans = (Range<usize>, Option<Range<usize>>, Option<Range<usize>>);

/// Byte spans of each `[[agent]]`'s keys in the fleet text, to name lines.
#[derive(Debug, Default)]
struct AgentSpans {
    agents: Vec<Spans>,
}

#[derive(Deserialize)]
struct SpanFleet {
    #[serde(default)]
    agent: Vec<toml::Spanned<SpanAgent>>,
}

#[derive(Deserialize)]
struct SpanAgent {
    #[serde(default)]
    start: Option<toml::Spanned<toml::Value>>,
    #[serde(default)]
    goal: Option<toml::Spanned<toml::Value>>,
}

impl AgentSpans {
    fn parse(text: &str) -> AgentSpans {
        match toml::from_str::<SpanFleet>(text) {
            Ok(f) => AgentSpans {
                agents: f
                    .agent
                    .iter()
                    .map(|a| {
                        let inner = a.get_ref();
                        (
                            a.span(),
                            inner.start.as_ref().map(|s| s.span()),
                            inner.goal.as_ref().map(|s| s.span()),
                        )
                    })
                    .collect(),
            },
            Err(_) => AgentSpans::default(),
        }
    }

    /// 1-based line of agent `index`'s `key` (or of the agent, or 1 when unknown).
    fn line_of(&self, text: &str, index: usize, key: &str) -> usize {
        let offset = self.agents.get(index).map(|(whole, start, goal)| {
            let k = if key == "start" { start } else { goal };
            k.as_ref().unwrap_or(whole).start
        });
        match offset {
            Some(o) => {
                1 + text.as_bytes()[..o.min(text.len())]
                    .iter()
                    .filter(|b| **b == b'\n')
                    .count()
            }
            None => 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    const MAP: &str = r#"
name = "t"
width = 4000
height = 3000
units_per_meter = 100
[[obstacle]]
name = "pillar"
kind = "pillar"
rect = [2000, 1400, 100, 100]
[[place]]
name = "p"
kind = "parking"
pose = [3000, 500, 0]
"#;

    fn fleet(agents: &str) -> (Fleet, String) {
        let dir = std::env::temp_dir().join(format!(
            "cape-sim-check-{}-{}",
            std::process::id(),
            agents.len()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("map.toml"), MAP).unwrap();
        let text = format!(
            "fleet = \"t\"\nmap = \"map.toml\"\n[world]\nmax_steps = 10\n[vehicle]\n\
             footprint = [450, 200]\nmax_step = 150\nsafety_margin = 30\nseparation = 60\n{agents}"
        );
        let f = Fleet::from_toml_str(&text, "fleet.toml", Path::new(&dir)).unwrap();
        (f, text)
    }

    #[test]
    fn a_good_fleet_passes() {
        let (f, t) = fleet(
            "[[agent]]\nid = \"a\"\nstart = [500, 500, 0]\ngoal = \"p\"\n\
             [[agent]]\nid = \"b\"\nstart = [500, 1500, 0]\ngoal = [3000, 1500, 0]\n",
        );
        assert_eq!(check_fleet(&f, "fleet.toml", &t), Ok(vec![]));
    }

    #[test]
    fn a_start_touching_an_obstacle_is_refused_with_its_line() {
        // The point is outside the pillar, the footprint is not.
        let (f, t) = fleet(
            "[[agent]]\nid = \"a\"\nstart = [500, 500, 0]\ngoal = \"p\"\n\
             [[agent]]\nid = \"b\"\nstart = [1800, 1450, 0]\ngoal = [3000, 1500, 0]\n",
        );
        let e = check_fleet(&f, "fleet.toml", &t).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with("fleet.toml:16: agent \"b\": key start: "),
            "{msg}"
        );
        assert!(msg.contains("obstacle \"pillar\""), "{msg}");
    }

    #[test]
    fn a_goal_on_another_vehicles_start_is_refused() {
        let (f, t) = fleet(
            "[[agent]]\nid = \"a\"\nstart = [500, 500, 0]\ngoal = [3000, 1500, 0]\n\
             [[agent]]\nid = \"b\"\nstart = [3000, 1550, 0]\ngoal = [500, 1500, 0]\n",
        );
        let msg = check_fleet(&f, "fleet.toml", &t).unwrap_err().to_string();
        assert!(msg.contains("agent \"a\": key goal: "), "{msg}");
        assert!(msg.contains("agent \"b\"'s start"), "{msg}");
    }

    #[test]
    fn overlapping_starts_are_refused() {
        let (f, t) = fleet(
            "[[agent]]\nid = \"a\"\nstart = [500, 500, 0]\ngoal = \"p\"\n\
             [[agent]]\nid = \"b\"\ngoal = [3000, 1500, 0]\nstart = [800, 550, 0]\n",
        );
        let msg = check_fleet(&f, "fleet.toml", &t).unwrap_err().to_string();
        assert!(
            msg.starts_with("fleet.toml:17: agent \"b\": key start: "),
            "{msg}"
        );
        assert!(msg.contains("agent \"a\"'s start"), "{msg}");
    }

    #[test]
    fn a_goal_at_the_boundary_is_refused_and_near_misses_warn() {
        let (f, t) = fleet("[[agent]]\nid = \"a\"\nstart = [500, 500, 0]\ngoal = [3900, 500, 0]\n");
        let msg = check_fleet(&f, "fleet.toml", &t).unwrap_err().to_string();
        assert!(msg.contains("key goal"), "{msg}");
        assert!(msg.contains("map boundary"), "{msg}");

        let (f, t) = fleet(
            "[[agent]]\nid = \"a\"\nstart = [500, 500, 0]\ngoal = \"p\"\n\
             [[agent]]\nid = \"b\"\nstart = [500, 720, 0]\ngoal = \"p\"\n",
        );
        let w = check_fleet(&f, "fleet.toml", &t).unwrap();
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].problem.contains("separation"));
        assert!(w[1].problem.contains("parks where"));
    }

    #[test]
    fn the_shipped_fleets_pass() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../fleet_configs");
        for name in [
            "parking_lot_2car.toml",
            "parking_lot_3car.toml",
            "parking_lot_6car.toml",
        ] {
            let path = Path::new(dir).join(name);
            let text = std::fs::read_to_string(&path).unwrap();
            let f = Fleet::load(&path).unwrap();
            let w = check_fleet(&f, name, &text).unwrap_or_else(|e| panic!("{e}"));
            assert!(w.is_empty(), "{name}: {w:?}");
        }
    }
}
