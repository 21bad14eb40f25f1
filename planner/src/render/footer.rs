//! The footer strip under the map: the title line, the scale bar and the legend. It sits
//! below the map area so it never hides any of the map; the map keeps pixel (0, 0) at its
//! origin.

use super::draw::Canvas;
use super::font;
use super::labels::Bx;
use super::scene::RenderScene;
use super::style::{self, rgb, rgba};
use super::RenderOptions;

/// Most legend entries; further ones are summarised as `... N more`.
const MAX_LEGEND: usize = 16;
/// Narrowest canvas that gets a footer, pixels.
const MIN_WIDTH: u32 = 80;

/// What a legend entry shows in front of its text.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Sample {
    /// A candidate: solid line.
    Solid([u8; 3]),
    /// A predicted path: dashed line.
    Dashed([u8; 3]),
    /// An executed trail: thin translucent line.
    Trail([u8; 3]),
    /// The trajectory view: dark dotted line.
    Trajectory,
    /// A goal flag.
    Flag,
    /// A collision cross.
    Collision,
    /// Nothing (a summary entry).
    None,
}

/// Where everything in the footer goes.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FooterLayout {
    /// Footer height in pixels (0: no footer).
    pub height: u32,
    /// Padding and row height, pixels.
    pad: f32,
    row_h: f32,
    /// The title text (already cut to fit).
    title: Option<String>,
    /// The scale bar: bar length in pixels and its text.
    scale_bar: Option<(f32, String)>,
    /// Legend entries: row, x, sample, text.
    items: Vec<(usize, f32, Sample, String)>,
}

/// The legend entries of a scene.
pub(crate) fn legend(scene: &RenderScene) -> Vec<(Sample, String)> {
    let mut rows: Vec<(Sample, String)> = Vec::new();
    for i in 0..scene.candidates.len() {
        rows.push((Sample::Solid(style::candidate(i)), format!("Path {i}")));
    }
    for pp in &scene.predicted {
        let col = style::vehicle(scene.colour_of(&pp.id));
        rows.push((Sample::Dashed(col), format!("{} predicted", pp.id)));
    }
    for t in &scene.trails {
        let col = style::vehicle(scene.colour_of(&t.id));
        rows.push((Sample::Trail(col), format!("{} trail", t.id)));
    }
    if scene.trajectory.is_some() {
        rows.push((Sample::Trajectory, "observed trail".to_string()));
    }
    if !scene.goals.is_empty() {
        rows.push((Sample::Flag, "goal".to_string()));
    }
    if !scene.collisions.is_empty() {
        rows.push((Sample::Collision, "collision".to_string()));
    }
    if rows.len() > MAX_LEGEND {
        let more = rows.len() - (MAX_LEGEND - 1);
        rows.truncate(MAX_LEGEND - 1);
        rows.push((Sample::None, format!("... {more} more")));
    }
    rows.into_iter()
        .map(|(s, t)| (s, font::sanitize(&t)))
        .collect()
}

/// A "nice" number (1, 2 or 5 times a power of ten) no smaller than `v`.
pub(crate) fn nice_at_least(v: f64) -> f64 {
    if !(v.is_finite() && v > 0.0) {
        return 1.0;
    }
    let e = 10f64.powf(v.log10().floor());
    for m in [1.0, 2.0, 5.0, 10.0] {
        if m * e >= v {
            return m * e;
        }
    }
    10.0 * e
}

/// A number as short text: no decimals when whole.
pub(crate) fn num(v: f64) -> String {
    if (v - v.round()).abs() < 1e-6 && v.abs() < 1e15 {
        format!("{}", v.round() as i64)
    } else {
        format!("{v:.2}")
    }
}

/// Lays the footer out for a canvas `width` pixels wide at `scale` pixels per map unit with
/// large text scale `big`.
pub(crate) fn layout(
    scene: &RenderScene,
    opts: &RenderOptions,
    big: u32,
    width: u32,
    scale: f64,
) -> FooterLayout {
    let big = big.max(1);
    let th = font::measure("X", big).1;
    let pad = 2.0 * big as f32;
    let mut out = FooterLayout {
        height: 0,
        pad,
        row_h: th + pad,
        title: None,
        scale_bar: None,
        items: Vec::new(),
    };
    if width < MIN_WIDTH {
        return out;
    }
    let w = width as f32;
    // The scale bar: about a tenth of the width, a nice number of metres.
    let upm = scene.map.units_per_meter;
    let mut bar_w = 0.0;
    if upm.is_finite() && upm > 0.0 {
        let px_per_m = upm * scale;
        let metres = nice_at_least(f64::from(w) * 0.1 / px_per_m);
        let len = (metres * px_per_m) as f32;
        if len.is_finite() && len >= 8.0 && len <= w * 0.4 {
            let text = format!("{} m", num(metres));
            bar_w = len + 2.0 * pad + font::measure(&text, big).0 + pad;
            out.scale_bar = Some((len, text));
        }
    }
    // Row 0: the title (cut to fit left of the scale bar).
    let room0 = w - 2.0 * pad - bar_w;
    if let Some(t) = &scene.title {
        let t = font::sanitize(t);
        let max_chars = ((room0 + big as f32) / (font::ADVANCE as f32 * big as f32)).floor();
        if max_chars >= 4.0 && !t.is_empty() {
            let n = max_chars as usize;
            out.title = Some(if t.len() > n {
                format!("{}~", &t[..n - 1])
            } else {
                t
            });
        }
    }
    let mut row = usize::from(out.title.is_some());
    let mut x = pad;
    let sample_w = 2.5 * th;
    if opts.legend {
        for (sample, text) in legend(scene) {
            let iw = sample_w + 2.0 * pad + font::measure(&text, big).0;
            let room = if row == 0 { room0 + pad } else { w - pad };
            if x > pad && x + iw > room {
                row += 1;
                x = pad;
            }
            if x + iw > w - pad {
                continue; // wider than the canvas: leave it out
            }
            out.items.push((row, x, sample, text));
            x += iw + 3.0 * pad;
        }
    }
    let rows = if out.items.is_empty() {
        usize::from(out.title.is_some() || out.scale_bar.is_some())
    } else {
        row + 1
    };
    if rows > 0 {
        out.height = (rows as f32 * out.row_h + pad).ceil() as u32;
    }
    out
}

impl Canvas {
    /// Draws the footer below the map area, rows that do not fit in `height` left out.
    pub(super) fn draw_footer(&mut self, lay: &FooterLayout, height: u32) {
        let top = self.h;
        let bottom = height as f32;
        self.fill_box(
            &Bx::new(0.0, top, self.w, bottom - top),
            rgb([255, 255, 255]),
        );
        self.fill_box(&Bx::new(0.0, top, self.w, 1.0), rgb(style::BAY));
        let big = self.big;
        let th = font::measure("X", big).1;
        let row_y = |r: usize| top + lay.pad + r as f32 * lay.row_h;
        let fits = |r: usize| row_y(r) + th <= bottom;
        if let Some(t) = &lay.title {
            if fits(0) {
                self.text(t, lay.pad, row_y(0), big, style::INK, false);
            }
        }
        if let Some((len, text)) = &lay.scale_bar {
            if fits(0) {
                let tw = font::measure(text, big).0;
                let x0 = self.w - lay.pad - tw - 2.0 * lay.pad - len;
                let y = row_y(0) + font::measure("0", big).1 * 0.4;
                let t = (big as f32 * 1.5).max(2.0);
                self.fill_box(&Bx::new(x0, y - t, len / 2.0, 2.0 * t), rgb(style::INK));
                self.fill_box(
                    &Bx::new(x0 + len / 2.0, y - t, len / 2.0, 2.0 * t),
                    rgb([255, 255, 255]),
                );
                self.stroke_polygon(
                    &[
                        (x0, y - t),
                        (x0 + len, y - t),
                        (x0 + len, y + t),
                        (x0, y + t),
                    ],
                    rgb(style::INK),
                    1.0,
                    None,
                );
                self.text(
                    text,
                    x0 + len + 2.0 * lay.pad,
                    row_y(0),
                    big,
                    style::INK,
                    false,
                );
            }
        }
        let sample_w = 2.5 * th;
        let lw = self.line_width();
        for (r, x, sample, text) in &lay.items {
            if !fits(*r) {
                continue;
            }
            let y0 = row_y(*r);
            let yc = y0 + th * 0.4;
            let (x0, x1) = (*x, *x + sample_w);
            let line = [Some((x0 + 1.0, yc)), Some((x1 - 1.0, yc))];
            match *sample {
                Sample::Solid(col) => self.stroke_polyline(&line, rgb(col), lw, None),
                Sample::Dashed(col) => {
                    self.stroke_polyline(&line, rgb(col), lw * 0.85, Some((lw * 2.4, lw * 1.7)))
                }
                Sample::Trail(col) => self.stroke_polyline(&line, rgba(col, 150), lw * 0.7, None),
                Sample::Trajectory => self.stroke_polyline(
                    &line,
                    rgba(style::TRAJECTORY, 200),
                    lw * 0.6,
                    Some((lw * 1.2, lw * 1.2)),
                ),
                Sample::Flag => {
                    let f = th * 0.8;
                    let base = ((x0 + x1) / 2.0 - f * 0.3, y0 + f);
                    self.stroke_polyline(
                        &[Some(base), Some((base.0, base.1 - f))],
                        rgb(style::INK),
                        1.5,
                        None,
                    );
                    let tri = [
                        (base.0, base.1 - f),
                        (base.0 + f * 0.75, base.1 - f * 0.78),
                        (base.0, base.1 - f * 0.55),
                    ];
                    self.fill_polygon(&tri, rgb(style::INK_SOFT));
                }
                Sample::Collision => {
                    self.cross(((x0 + x1) / 2.0, yc), th * 0.35, rgb(style::COLLISION), 2.5)
                }
                Sample::None => {}
            }
            self.text(text, x1 + 2.0 * lay.pad, y0, big, style::INK, false);
        }
    }
}
