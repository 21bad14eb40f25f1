//! What `cape-sim` shows on a terminal: a live one-line status on stderr (only when stderr is
//! a terminal) and the summary table at the end.

use crate::bridge::Progress;
use crate::record::Metrics;
use std::io::{IsTerminal, Write};
use std::path::Path;

/// The live status line: `step 42/400 · done 1/3 · negotiations 2`, redrawn in place.
#[derive(Debug)]
pub struct StatusLine {
    enabled: bool,
    drawn: bool,
}

impl StatusLine {
    /// A status line that draws only when stderr is a terminal.
    pub fn for_stderr() -> StatusLine {
        StatusLine {
            enabled: std::io::stderr().is_terminal(),
            drawn: false,
        }
    }

    /// A status line that never draws.
    pub fn off() -> StatusLine {
        StatusLine {
            enabled: false,
            drawn: false,
        }
    }

    /// The text of the line for `p`.
    pub fn text(p: &Progress) -> String {
        let mut s = format!(
            "step {}/{} · done {}/{} · negotiations {}",
            p.step, p.max_steps, p.done, p.vehicles, p.negotiations
        );
        if p.collisions > 0 {
            s.push_str(&format!(" · collisions {}", p.collisions));
        }
        s
    }

    /// Redraws the line.
    pub fn update(&mut self, p: &Progress) {
        self.draw(&StatusLine::text(p));
    }

    /// Redraws the line with any text (the bench's progress bar uses it too).
    pub fn draw(&mut self, text: &str) {
        if !self.enabled {
            return;
        }
        let mut err = std::io::stderr().lock();
        let _ = write!(err, "\r\x1b[2K{text}");
        let _ = err.flush();
        self.drawn = true;
    }

    /// Erases the line (before other output).
    pub fn clear(&mut self) {
        if self.enabled && self.drawn {
            let mut err = std::io::stderr().lock();
            let _ = write!(err, "\r\x1b[2K");
            let _ = err.flush();
            self.drawn = false;
        }
    }
}

/// The text of `cape-sim bench`'s progress bar, drawn with [`StatusLine::draw`]:
/// `[#######-------------]  12/60  cape gen-012 Success`.
pub fn progress_bar_text(done: usize, total: usize, last: &str) -> String {
    const WIDTH: usize = 24;
    let filled = (done * WIDTH)
        .checked_div(total)
        .unwrap_or(WIDTH)
        .min(WIDTH);
    format!(
        "[{}{}] {done:>4}/{total}  {last}",
        "#".repeat(filled),
        "-".repeat(WIDTH - filled)
    )
}

/// The summary table printed at the end of `cape-sim run`.
pub fn summary_table(m: &Metrics, folder: &Path) -> String {
    let mut out = String::new();
    let verdict = if m.success { "success" } else { "failure" };
    out.push_str(&format!(
        "{} · {} · {} steps · end: {:?} · {} negotiations · {} collisions · {:.2} s wall ({:.0} steps/s)\n",
        m.fleet,
        verdict,
        m.steps,
        m.end,
        m.negotiations,
        m.collisions.len(),
        m.wall_ms / 1000.0,
        m.steps_per_s
    ));
    let idw = m
        .vehicles
        .iter()
        .map(|v| v.id.len())
        .max()
        .unwrap_or(2)
        .max(7);
    out.push_str(&format!(
        "{:<idw$}  {:<9} {:>6} {:>8} {:>6} {:>12} {:>11} {:>10}\n",
        "vehicle",
        "outcome",
        "steps",
        "optimal",
        "holds",
        "negotiations",
        "decision_ms",
        "collisions"
    ));
    for v in &m.vehicles {
        let outcome = serde_json::to_value(v.outcome)
            .ok()
            .and_then(|x| x.as_str().map(str::to_string))
            .unwrap_or_default();
        out.push_str(&format!(
            "{:<idw$}  {:<9} {:>6} {:>8} {:>6} {:>12} {:>11.1} {:>10}\n",
            v.id,
            outcome,
            v.steps,
            v.optimal_steps
                .map(|s| s.to_string())
                .unwrap_or_else(|| "-".into()),
            v.holds,
            v.negotiations,
            v.decision_ms_mean,
            v.collisions
        ));
    }
    for c in &m.collisions {
        out.push_str(&format!(
            "collision at step {}: {} – {}\n",
            c.step, c.a, c.b
        ));
    }
    let dropped = m.messages.malformed
        + m.messages.oversized
        + m.messages.unknown_version
        + m.messages.spoofed
        + m.messages.invalid
        + m.messages.unknown_agent
        + m.messages.overflow;
    if dropped + m.messages.rejected_commands > 0 {
        out.push_str(&format!(
            "messages: {dropped} dropped, {} commands rejected, {} late\n",
            m.messages.rejected_commands, m.messages.late_commands
        ));
    }
    out.push_str(&format!("run folder: {}\n", folder.display()));
    out
}
