//! The run folder (design §9, §12): `metrics.json`, `trace.jsonl`, `decisions.jsonl`,
//! `replay.html` and `episode.png`, next to the `fleet.toml` the agents read and the agents'
//! logs that the launcher wrote there before the episode.

use crate::record::{Metrics, Recording};
use crate::world::SimWorld;
use cape_planner::fleet::Fleet;
use std::io::Write;
use std::path::Path;

/// A file that could not be written: its path and the error.
pub type WriteError = (String, std::io::Error);

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    std::fs::write(path, bytes).map_err(|e| (path.display().to_string(), e))
}

fn jsonl<T: serde::Serialize>(path: &Path, items: &[T]) -> Result<(), WriteError> {
    let err = |e: std::io::Error| (path.display().to_string(), e);
    let file = std::fs::File::create(path).map_err(err)?;
    let mut w = std::io::BufWriter::new(file);
    for item in items {
        let line = serde_json::to_string(item).map_err(|e| err(std::io::Error::other(e)))?;
        w.write_all(line.as_bytes()).map_err(err)?;
        w.write_all(b"\n").map_err(err)?;
    }
    w.flush().map_err(err)
}

/// Writes every file of the run folder `dir`. Returns the files skipped (with why), e.g.
/// `episode.png` when it cannot be drawn.
pub fn write(
    dir: &Path,
    fleet: &Fleet,
    world: &SimWorld,
    rec: &Recording,
    metrics: &Metrics,
) -> Result<Vec<(String, String)>, WriteError> {
    let mut skipped = Vec::new();
    let m = serde_json::to_vec_pretty(metrics)
        .map_err(|e| ("metrics.json".to_string(), std::io::Error::other(e)))?;
    write_file(&dir.join("metrics.json"), &m)?;
    jsonl(&dir.join("trace.jsonl"), &rec.trace)?;
    let mut decisions = rec.decisions.clone();
    // Arrival order differs between runs; step, agent and seq do not.
    decisions.sort_by(|a, b| (a.step, a.id.as_str(), a.seq).cmp(&(b.step, b.id.as_str(), b.seq)));
    jsonl(&dir.join("decisions.jsonl"), &decisions)?;
    let html = crate::replay::replay_html(fleet, world, rec, &decisions, metrics);
    write_file(&dir.join("replay.html"), html.as_bytes())?;
    match crate::render::episode_png(fleet, world, rec) {
        Ok(png) => write_file(&dir.join("episode.png"), &png)?,
        Err(why) => skipped.push(("episode.png".to_string(), why)),
    }
    Ok(skipped)
}
