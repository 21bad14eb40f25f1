//! `replay.html`: one self-contained file that replays an episode in a browser, offline (no
//! external URL of any kind: the data, the script and the style are inline, the picture is
//! inline SVG drawn by the script).
//!
//! It shows the map (obstacles, places), every vehicle's footprint at the chosen step with its
//! path so far and its whole path faintly, goals and collisions; a step slider with
//! play/pause (keys: space, ←, →); and the decisions: for the selected one (by default the
//! latest at or before the step) its candidates, the selected path (the verifier's
//! `timeline`), the predicted peer paths, the utterances, the inferred goals, the
//! instruction, the DSL program and the verifier report (read from the decision's `report`,
//! the `cape-plan edit --json` object; `candidates` and `predicted` are drawn when the
//! report carries them).
//!
//! `replay.html#step=40` opens at step 40 (default: the last step). The page sets
//! `data-ready="1"` on `<body>` once drawn and `data-errors` to the number of
//! script errors it caught (shown in a red box), so a headless browser can check it
//! (`sim_bridge/tests/check_replay.sh`).

use crate::record::{Metrics, Recording};
use crate::world::SimWorld;
use cape_planner::fleet::Fleet;
use cape_protocol::Decision;
use serde_json::{json, Value};

const TEMPLATE: &str = include_str!("replay.html");

/// The replay page of an episode.
pub fn replay_html(
    fleet: &Fleet,
    world: &SimWorld,
    rec: &Recording,
    decisions: &[Decision],
    metrics: &Metrics,
) -> String {
    let data = replay_data(fleet, world, rec, decisions, metrics);
    let text = serde_json::to_string(&data).unwrap_or_else(|_| "{}".to_string());
    // Inside <script>, "</script>" or "<!--" in a string would end or confuse the element:
    // escape every '<' (and '>', '&' for good measure) as a JSON unicode escape.
    let safe = text
        .replace('<', "\\u003c")
        .replace('>', "\\u003e")
        .replace('&', "\\u0026");
    let title = html_escape(&format!("CaPE replay: {}", fleet.name));
    TEMPLATE
        .replacen("__TITLE__", &title, 1)
        .replacen("__DATA__", &safe, 1)
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn r1(x: f64) -> Value {
    if x.is_finite() {
        json!((x * 10.0).round() / 10.0)
    } else {
        Value::Null
    }
}

/// The data the page draws, as one JSON object.
pub fn replay_data(
    fleet: &Fleet,
    world: &SimWorld,
    rec: &Recording,
    decisions: &[Decision],
    metrics: &Metrics,
) -> Value {
    let map = &fleet.map;
    let obstacles: Vec<Value> = map
        .obstacles
        .iter()
        .map(|o| {
            json!({
                "name": o.name,
                "kind": format!("{:?}", o.kind).to_lowercase(),
                "polygon": o.polygon.iter().map(|p| json!([r1(p.x), r1(p.y)])).collect::<Vec<_>>(),
            })
        })
        .collect();
    let places: Vec<Value> = map
        .places
        .iter()
        .map(|p| {
            json!({
                "name": p.name,
                "kind": format!("{:?}", p.kind).to_lowercase(),
                "pose": [r1(p.pose.x), r1(p.pose.y), r1(p.pose.theta)],
            })
        })
        .collect();
    let vehicles: Vec<Value> = world
        .vehicles()
        .iter()
        .map(|v| {
            let spec = fleet.agent(v.id.as_str());
            json!({
                "id": v.id.as_str(),
                "start": [r1(v.start.x), r1(v.start.y), r1(v.start.theta)],
                "goal": [r1(v.goal.x), r1(v.goal.y), r1(v.goal.theta)],
                "goal_name": spec.map(|s| s.goal.to_string()),
                "goal_kind": v.goal_kind,
            })
        })
        .collect();
    // Compact trace: per step, per vehicle [x, y, theta, status, hold].
    let trace: Vec<Value> = rec
        .trace
        .iter()
        .map(|line| {
            json!({
                "step": line.step,
                "v": line.vehicles.iter().map(|v| json!([
                    r1(v.x), r1(v.y), r1(v.theta),
                    serde_json::to_value(v.status).unwrap_or(Value::Null),
                    v.hold,
                ])).collect::<Vec<_>>(),
            })
        })
        .collect();
    json!({
        "fleet": fleet.name,
        "map": {"name": map.name, "width": map.width, "height": map.height,
                "obstacles": obstacles, "places": places},
        "footprint": [fleet.vehicle.footprint.length, fleet.vehicle.footprint.width],
        "vehicles": vehicles,
        "trace": trace,
        "collisions": world.collisions(),
        "decisions": decisions,
        "metrics": metrics,
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_template_has_its_placeholders_and_no_urls() {
        let t = super::TEMPLATE;
        assert_eq!(t.matches("__DATA__").count(), 1);
        assert_eq!(t.matches("__TITLE__").count(), 1);
        for bad in ["http://", "https://", "//cdn", "src=\"http", "@import"] {
            // The SVG namespace is an identifier, not a fetch.
            let hits = t.matches(bad).count()
                - t.matches("http://www.w3.org/2000/svg").count() * usize::from(bad == "http://");
            assert_eq!(hits, 0, "{bad}");
        }
    }
}
