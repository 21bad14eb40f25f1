//! The painter: turns a [`RenderScene`] into pixels.
//!
//! Map points become pixels by multiplying with the frame's scale (the map frame is the image
//! frame). Every coordinate handed to tiny-skia is first clipped to the canvas plus a margin,
//! so no input, however far off or large, reaches the rasteriser out of range.

use super::font;
use super::footer::{self, nice_at_least, num};
use super::labels::{around, point_in_polygon, Bx, Placer, LABEL, NAME};
use super::scene::RenderScene;
use super::style::{self, darken, lighten, rgb, rgba};
use super::{ImageFrame, RenderError, RenderOptions};
use crate::geom::{Footprint, Pose};
use crate::map::{ObstacleKind, PlaceKind};
use tiny_skia::{
    Color, FillRule, LineCap, LineJoin, Paint, PathBuilder, Pixmap, Stroke, StrokeDash, Transform,
};

/// A point in pixels.
type P = (f32, f32);
/// A polyline in pixels; `None` marks a waypoint that could not be placed (not finite).
type Line = Vec<Option<P>>;

/// How far beyond the canvas geometry is kept before clipping, pixels.
const MARGIN: f64 = 64.0;
/// Pixel coordinates are clamped to this magnitude before anything else (far beyond any
/// canvas; keeps the f32 conversion finite).
const FAR: f64 = 1e7;
/// Most grid lines per axis.
const MAX_GRID_LINES: usize = 200;
/// Most hatch lines per obstacle.
const MAX_HATCH_LINES: usize = 2000;

pub(super) struct Canvas {
    pub(super) pm: Pixmap,
    scale: f64,
    /// Canvas width, pixels.
    pub(super) w: f32,
    /// Height of the map area (the footer is below it), pixels.
    pub(super) h: f32,
    /// Height of the whole canvas, footer included, pixels.
    full_h: f32,
    /// The clip rectangle: the canvas grown by [`MARGIN`].
    clip: (f64, f64, f64, f64),
    /// Large text scale.
    pub(super) big: u32,
    /// Small text scale.
    small: u32,
    placer: Placer,
    /// Exit labels, placed with the other labels once the paths are known.
    exit_labels: Vec<(Bx, String, [u8; 3])>,
}

/// The large text scale for a drawing scale.
pub(crate) fn text_scale(opts: &RenderOptions, scale: f64) -> u32 {
    if opts.text_scale > 0 {
        opts.text_scale.min(16)
    } else {
        (scale * 8.0).round().clamp(1.0, 8.0) as u32
    }
}

/// Draws `scene` into a new pixmap of `frame`'s size.
pub(crate) fn draw(
    scene: &RenderScene,
    opts: &RenderOptions,
    frame: &ImageFrame,
) -> Result<Pixmap, RenderError> {
    let pm = Pixmap::new(frame.width, frame.height).ok_or(RenderError::Canvas {
        width: frame.width,
        height: frame.height,
    })?;
    let big = frame.text_scale.max(1);
    let mut c = Canvas {
        pm,
        scale: frame.scale,
        w: frame.width as f32,
        h: frame.map_height as f32,
        full_h: frame.height as f32,
        clip: (
            -MARGIN,
            -MARGIN,
            f64::from(frame.width) + MARGIN,
            f64::from(frame.height) + MARGIN,
        ),
        big,
        small: (big / 2).max(1),
        placer: Placer::new(frame.width, frame.map_height),
        exit_labels: Vec::new(),
    };
    c.pm.fill(rgb(style::BACKGROUND));

    let grid = if opts.grid {
        c.grid_lines(scene)
    } else {
        Vec::new()
    };
    c.obstacles(scene);
    c.places(scene);
    c.grid_numbers(&grid);
    c.trails(scene);
    c.trajectory(scene);
    let (cands, preds) = c.bundle(scene);
    c.candidates(&cands);
    c.predicted(scene, &preds);
    c.goals(scene);
    c.vehicles(scene);
    c.collisions(scene);

    c.vehicle_labels(scene);
    c.exit_labels();
    c.path_labels(&cands);
    c.goal_labels(scene);
    c.trajectory_labels(scene);
    c.collision_labels(scene);
    c.waypoint_numbers(scene, opts, &cands, &preds);

    if frame.height > frame.map_height {
        let layout = footer::layout(scene, opts, big, frame.width, frame.scale);
        c.draw_footer(&layout, frame.height);
    }
    Ok(c.pm)
}

// ---------------------------------------------------------------------------------------
// Primitives
// ---------------------------------------------------------------------------------------

fn paint(colour: Color) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(colour);
    p.anti_alias = true;
    p
}

fn stroke(width: f32, dash: Option<(f32, f32)>) -> Stroke {
    Stroke {
        // Never a hairline (width 0): tiny-skia's hairline path is the fragile one.
        width: width.max(0.75),
        line_cap: LineCap::Round,
        line_join: LineJoin::Round,
        dash: dash.and_then(|(on, off)| StrokeDash::new(vec![on, off], 0.0)),
        ..Stroke::default()
    }
}

/// Liang–Barsky: the part of segment `a`–`b` inside `r` = (x0, y0, x1, y1).
fn clip_segment(a: P, b: P, r: (f64, f64, f64, f64)) -> Option<(P, P)> {
    let (ax, ay, bx, by) = (
        f64::from(a.0),
        f64::from(a.1),
        f64::from(b.0),
        f64::from(b.1),
    );
    let (dx, dy) = (bx - ax, by - ay);
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for (p, q) in [
        (-dx, ax - r.0),
        (dx, r.2 - ax),
        (-dy, ay - r.1),
        (dy, r.3 - ay),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    if t0 > t1 || !(t0.is_finite() && t1.is_finite()) {
        return None;
    }
    let at = |t: f64| ((ax + dx * t) as f32, (ay + dy * t) as f32);
    Some((at(t0), at(t1)))
}

/// Sutherland–Hodgman: the polygon clipped to the rectangle `r`.
fn clip_polygon(poly: &[P], r: (f64, f64, f64, f64)) -> Vec<P> {
    let mut out: Vec<(f64, f64)> = poly
        .iter()
        .map(|p| (f64::from(p.0), f64::from(p.1)))
        .collect();
    // Each edge: inside test and intersection, for x >= x0, x <= x1, y >= y0, y <= y1.
    for edge in 0..4 {
        if out.is_empty() {
            break;
        }
        let inside = |p: (f64, f64)| match edge {
            0 => p.0 >= r.0,
            1 => p.0 <= r.2,
            2 => p.1 >= r.1,
            _ => p.1 <= r.3,
        };
        let cross = |a: (f64, f64), b: (f64, f64)| {
            let t = match edge {
                0 => (r.0 - a.0) / (b.0 - a.0),
                1 => (r.2 - a.0) / (b.0 - a.0),
                2 => (r.1 - a.1) / (b.1 - a.1),
                _ => (r.3 - a.1) / (b.1 - a.1),
            };
            (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t)
        };
        let input = std::mem::take(&mut out);
        for i in 0..input.len() {
            let cur = input[i];
            let prev = input[(i + input.len() - 1) % input.len()];
            match (inside(prev), inside(cur)) {
                (true, true) => out.push(cur),
                (true, false) => out.push(cross(prev, cur)),
                (false, true) => {
                    out.push(cross(prev, cur));
                    out.push(cur);
                }
                (false, false) => {}
            }
        }
    }
    out.into_iter()
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .map(|p| (p.0 as f32, p.1 as f32))
        .collect()
}

impl Canvas {
    /// The pixel of map point (x, y); `None` when not finite.
    fn px(&self, x: f64, y: f64) -> Option<P> {
        let (px, py) = (x * self.scale, y * self.scale);
        if !(px.is_finite() && py.is_finite()) {
            return None;
        }
        Some((px.clamp(-FAR, FAR) as f32, py.clamp(-FAR, FAR) as f32))
    }

    fn pose_px(&self, p: &Pose) -> Option<P> {
        self.px(p.x, p.y)
    }

    /// Padding inside label boxes, pixels.
    fn pad(&self) -> f32 {
        (self.big as f32).max(2.0)
    }

    fn on_canvas(&self, p: P, r: f32) -> bool {
        p.0 >= -r && p.1 >= -r && p.0 <= self.w + r && p.1 <= self.full_h + r
    }

    /// True when `p` is inside the map area (where labels go).
    fn in_map(&self, p: P) -> bool {
        p.0 >= 0.0 && p.1 >= 0.0 && p.0 <= self.w && p.1 <= self.h
    }

    /// The footprint's corners in pixels; `None` when any is not finite.
    fn footprint_px(&self, fp: &Footprint, pose: &Pose) -> Option<Vec<P>> {
        if !(pose.is_finite() && fp.length.is_finite() && fp.width.is_finite()) {
            return None;
        }
        if fp.length <= 0.0 || fp.width <= 0.0 {
            return None;
        }
        fp.corners(pose)
            .iter()
            .map(|c| self.px(c.x, c.y))
            .collect::<Option<Vec<P>>>()
    }

    fn polyline(&self, pts: &[Option<P>]) -> Option<tiny_skia::Path> {
        let mut pb = PathBuilder::new();
        let mut pen: Option<P> = None;
        for w in pts.windows(2) {
            let (Some(a), Some(b)) = (w[0], w[1]) else {
                pen = None;
                continue;
            };
            let Some((ca, cb)) = clip_segment(a, b, self.clip) else {
                pen = None;
                continue;
            };
            if pen != Some(ca) {
                pb.move_to(ca.0, ca.1);
            }
            pb.line_to(cb.0, cb.1);
            pen = Some(cb);
        }
        pb.finish()
    }

    pub(super) fn stroke_polyline(
        &mut self,
        pts: &[Option<P>],
        colour: Color,
        width: f32,
        dash: Option<(f32, f32)>,
    ) {
        if let Some(path) = self.polyline(pts) {
            self.pm.stroke_path(
                &path,
                &paint(colour),
                &stroke(width, dash),
                Transform::identity(),
                None,
            );
        }
    }

    fn polygon_path(&self, poly: &[P]) -> Option<tiny_skia::Path> {
        let clipped = clip_polygon(poly, self.clip);
        if clipped.len() < 3 {
            return None;
        }
        let mut pb = PathBuilder::new();
        pb.move_to(clipped[0].0, clipped[0].1);
        for p in &clipped[1..] {
            pb.line_to(p.0, p.1);
        }
        pb.close();
        pb.finish()
    }

    pub(super) fn fill_polygon(&mut self, poly: &[P], colour: Color) {
        if let Some(path) = self.polygon_path(poly) {
            self.pm.fill_path(
                &path,
                &paint(colour),
                FillRule::EvenOdd,
                Transform::identity(),
                None,
            );
        }
    }

    pub(super) fn stroke_polygon(
        &mut self,
        poly: &[P],
        colour: Color,
        width: f32,
        dash: Option<(f32, f32)>,
    ) {
        if let Some(path) = self.polygon_path(poly) {
            self.pm.stroke_path(
                &path,
                &paint(colour),
                &stroke(width, dash),
                Transform::identity(),
                None,
            );
        }
    }

    fn circle(&mut self, c: P, r: f32, fill: Option<Color>, outline: Option<(Color, f32)>) {
        if !(r.is_finite() && r > 0.0 && self.on_canvas(c, r + 4.0)) {
            return;
        }
        let Some(path) = PathBuilder::from_circle(c.0, c.1, r) else {
            return;
        };
        if let Some(f) = fill {
            self.pm.fill_path(
                &path,
                &paint(f),
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
        if let Some((col, w)) = outline {
            self.pm.stroke_path(
                &path,
                &paint(col),
                &stroke(w, None),
                Transform::identity(),
                None,
            );
        }
    }

    pub(super) fn fill_box(&mut self, b: &Bx, colour: Color) {
        let r = clip_polygon(
            &[
                (b.x, b.y),
                (b.right(), b.y),
                (b.right(), b.bottom()),
                (b.x, b.bottom()),
            ],
            self.clip,
        );
        self.fill_polygon(&r, colour);
    }

    /// Draws sanitised `text` with its top-left corner at (x, y).
    pub(super) fn text(
        &mut self,
        text: &str,
        x: f32,
        y: f32,
        s: u32,
        colour: [u8; 3],
        vertical: bool,
    ) {
        if !self.on_canvas((x, y), 10_000.0) {
            return;
        }
        let mut pb = PathBuilder::new();
        font::push_text(&mut pb, text, x.round(), y.round(), s, vertical);
        if let Some(path) = pb.finish() {
            let mut p = paint(rgb(colour));
            p.anti_alias = false;
            self.pm
                .fill_path(&path, &p, FillRule::Winding, Transform::identity(), None);
        }
    }

    /// A label's background: light fill, optional coloured border.
    fn label_box(&mut self, b: &Bx, border: Option<([u8; 3], f32)>) {
        self.fill_box(b, Color::from_rgba8(255, 255, 255, 235));
        if let Some((col, w)) = border {
            let inset = w / 2.0;
            let poly = [
                (b.x + inset, b.y + inset),
                (b.right() - inset, b.y + inset),
                (b.right() - inset, b.bottom() - inset),
                (b.x + inset, b.bottom() - inset),
            ];
            self.stroke_polygon(&poly, rgb(col), w, None);
        }
    }

    /// The box a big label with `text` needs (with padding), at the origin.
    fn big_label_size(&self, text: &str) -> (f32, f32) {
        let (w, h) = font::measure(text, self.big);
        let p = self.pad();
        (w + 2.0 * p, h + 2.0 * p)
    }

    fn draw_big_label(&mut self, b: &Bx, text: &str, ink: [u8; 3], border: [u8; 3]) {
        let bw = (self.big as f32).clamp(1.0, 3.0);
        self.label_box(b, Some((border, bw)));
        let p = self.pad();
        self.text(text, b.x + p, b.y + p, self.big, ink, false);
    }

    /// A filled triangle arrowhead with its tip at `tip`, pointing along `dir` (unit).
    fn arrowhead(&mut self, tip: P, dir: P, size: f32, colour: Color) {
        if !self.on_canvas(tip, size * 2.0) {
            return;
        }
        let (nx, ny) = (-dir.1, dir.0);
        let back = (tip.0 - dir.0 * size, tip.1 - dir.1 * size);
        let poly = [
            tip,
            (back.0 + nx * size * 0.55, back.1 + ny * size * 0.55),
            (back.0 - nx * size * 0.55, back.1 - ny * size * 0.55),
        ];
        self.fill_polygon(&poly, colour);
    }

    /// A cross of half-size `r` at `c`.
    pub(super) fn cross(&mut self, c: P, r: f32, colour: Color, width: f32) {
        if !self.on_canvas(c, r + width) {
            return;
        }
        self.stroke_polyline(
            &[Some((c.0 - r, c.1 - r)), Some((c.0 + r, c.1 + r))],
            colour,
            width,
            None,
        );
        self.stroke_polyline(
            &[Some((c.0 - r, c.1 + r)), Some((c.0 + r, c.1 - r))],
            colour,
            width,
            None,
        );
    }

    /// The path's waypoints in pixels (`None` for a non-finite one).
    fn path_px(&self, path: &[Pose]) -> Vec<Option<P>> {
        path.iter().map(|p| self.pose_px(p)).collect()
    }

    fn mark_polyline(&mut self, pts: &[Option<P>], half: f32) {
        for w in pts.windows(2) {
            if let (Some(a), Some(b)) = (w[0], w[1]) {
                if let Some((ca, cb)) = clip_segment(a, b, self.clip) {
                    self.placer.mark_segment(ca, cb, half);
                }
            }
        }
        if let [Some(p)] = pts {
            self.placer.mark_segment(*p, *p, half);
        }
    }

    /// The path's stroke width in pixels: about a quarter of a metre, 2-6 px.
    pub(super) fn line_width(&self) -> f32 {
        (self.big as f32 * 1.5).clamp(2.0, 6.0)
    }
}

/// Direction of the last non-degenerate segment ending at the last finite point.
fn end_direction(pts: &[Option<P>]) -> Option<(P, P)> {
    let finite: Vec<P> = pts.iter().flatten().copied().collect();
    let tip = *finite.last()?;
    for p in finite.iter().rev().skip(1) {
        let (dx, dy) = (tip.0 - p.0, tip.1 - p.1);
        let l = dx.hypot(dy);
        if l > 1e-3 && l.is_finite() {
            return Some((tip, (dx / l, dy / l)));
        }
    }
    None
}

/// The unit normal of segment `a`–`b`, flipped to a fixed half-plane so two paths running
/// the same stretch in opposite directions get the same normal; `None` when degenerate.
fn canonical_normal(a: P, b: P) -> Option<P> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let l = dx.hypot(dy);
    if !(l > 0.5 && l.is_finite()) {
        return None;
    }
    let n = (-dy / l, dx / l);
    Some(if n.1 < -1e-6 || (n.1.abs() <= 1e-6 && n.0 < 0.0) {
        (-n.0, -n.1)
    } else {
        n
    })
}

/// The polyline shifted `off` pixels along the canonical normal (mitred at corners).
fn offset_polyline(pts: &[Option<P>], off: f32) -> Vec<Option<P>> {
    if off == 0.0 || !off.is_finite() {
        return pts.to_vec();
    }
    const LOOK: usize = 8;
    let distinct = |p: P, q: &P| (q.0 - p.0).hypot(q.1 - p.1) > 0.5;
    (0..pts.len())
        .map(|k| {
            let p = pts[k]?;
            let before = pts[k.saturating_sub(LOOK)..k]
                .iter()
                .rev()
                .flatten()
                .find(|q| distinct(p, q))
                .and_then(|q| canonical_normal(*q, p));
            let after = pts[(k + 1).min(pts.len())..(k + 1 + LOOK).min(pts.len())]
                .iter()
                .flatten()
                .find(|q| distinct(p, q))
                .and_then(|q| canonical_normal(p, *q));
            let n = match (before, after) {
                (Some(a), Some(b)) if a.0 * b.0 + a.1 * b.1 > 0.2 => {
                    let (sx, sy) = (a.0 + b.0, a.1 + b.1);
                    let l = sx.hypot(sy);
                    let u = (sx / l, sy / l);
                    let c = (u.0 * a.0 + u.1 * a.1).max(0.5);
                    (u.0 / c, u.1 / c)
                }
                (Some(a), _) | (None, Some(a)) => a,
                (None, None) => (0.0, 0.0),
            };
            Some((p.0 + n.0 * off, p.1 + n.1 * off))
        })
        .collect()
}

/// The point at fraction `f` of the polyline's length and the unit tangent there.
fn along(pts: &[Option<P>], f: f32) -> Option<(P, P)> {
    let finite: Vec<P> = pts.iter().flatten().copied().collect();
    let segs: Vec<(P, P, f32)> = finite
        .windows(2)
        .map(|w| (w[0], w[1], (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1)))
        .filter(|s| s.2 > 1e-3 && s.2.is_finite())
        .collect();
    let total: f32 = segs.iter().map(|s| s.2).sum();
    if !(total.is_finite() && total > 0.0) {
        return finite.first().map(|p| (*p, (1.0, 0.0)));
    }
    let mut left = total * f.clamp(0.0, 1.0);
    for (a, b, l) in &segs {
        if left <= *l {
            let t = left / l;
            let tan = ((b.0 - a.0) / l, (b.1 - a.1) / l);
            return Some(((a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t), tan));
        }
        left -= l;
    }
    segs.last()
        .map(|(a, b, l)| (*b, ((b.0 - a.0) / l, (b.1 - a.1) / l)))
}

fn bbox_of(pts: &[P]) -> Option<Bx> {
    let first = pts.first()?;
    let (mut x0, mut y0, mut x1, mut y1) = (first.0, first.1, first.0, first.1);
    for p in pts {
        x0 = x0.min(p.0);
        y0 = y0.min(p.1);
        x1 = x1.max(p.0);
        y1 = y1.max(p.1);
    }
    Some(Bx::new(x0, y0, x1 - x0, y1 - y0))
}

/// Area centroid of a simple polygon; the vertex mean when the area vanishes.
fn centroid(poly: &[P]) -> Option<P> {
    if poly.is_empty() {
        return None;
    }
    let (mut a, mut cx, mut cy) = (0.0_f64, 0.0_f64, 0.0_f64);
    for i in 0..poly.len() {
        let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
        let (px, py, qx, qy) = (
            f64::from(p.0),
            f64::from(p.1),
            f64::from(q.0),
            f64::from(q.1),
        );
        let cr = px * qy - qx * py;
        a += cr;
        cx += (px + qx) * cr;
        cy += (py + qy) * cr;
    }
    if a.abs() > 1e-9 {
        return Some(((cx / (3.0 * a)) as f32, (cy / (3.0 * a)) as f32));
    }
    let n = poly.len() as f32;
    Some((
        poly.iter().map(|p| p.0).sum::<f32>() / n,
        poly.iter().map(|p| p.1).sum::<f32>() / n,
    ))
}

/// Segments of the "/" hatch lines (x + y = c) inside the polygon, `spacing` apart.
fn hatch(poly: &[P], spacing: f32) -> Vec<(P, P)> {
    let mut out = Vec::new();
    let Some(bb) = bbox_of(poly) else {
        return out;
    };
    let (c0, c1) = (bb.x + bb.y, bb.right() + bb.bottom());
    let n = ((c1 - c0) / spacing).ceil();
    if !(n.is_finite() && n >= 1.0) {
        return out;
    }
    let n = (n as usize).min(MAX_HATCH_LINES);
    for k in 1..n {
        let c = (c0 / spacing).floor() * spacing + k as f32 * spacing;
        let mut xs: Vec<P> = Vec::new();
        for i in 0..poly.len() {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            let (fa, fb) = (a.0 + a.1 - c, b.0 + b.1 - c);
            if (fa < 0.0) != (fb < 0.0) {
                let t = fa / (fa - fb);
                xs.push((a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t));
            }
        }
        xs.sort_by(|p, q| p.0.total_cmp(&q.0));
        for pair in xs.chunks_exact(2) {
            out.push((pair[0], pair[1]));
        }
    }
    out
}

// ---------------------------------------------------------------------------------------
// The map
// ---------------------------------------------------------------------------------------

impl Canvas {
    /// Draws the grid lines and returns where their numbers go: (axis, value, pixel).
    fn grid_lines(&mut self, scene: &RenderScene) -> Vec<(usize, f64, P)> {
        let m = &scene.map;
        // About 100 px between lines, in whole metres when the map has them.
        let upm = if m.units_per_meter.is_finite() && m.units_per_meter > 0.0 {
            m.units_per_meter
        } else {
            1.0
        };
        let step_units = nice_at_least(100.0 / self.scale / upm) * upm;
        let mut labels = Vec::new();
        if !(step_units.is_finite() && step_units > 0.0) {
            return labels;
        }
        let colour = rgb(style::GRID);
        for axis in 0..2 {
            let extent = if axis == 0 { m.width } else { m.height };
            for k in 1..MAX_GRID_LINES {
                let v = step_units * k as f64;
                if v >= extent {
                    break;
                }
                let (a, b) = if axis == 0 {
                    (self.px(v, 0.0), self.px(v, m.height))
                } else {
                    (self.px(0.0, v), self.px(m.width, v))
                };
                self.stroke_polyline(&[a, b], colour, 1.0, None);
                if let Some(a) = a {
                    labels.push((axis, v, a));
                }
            }
        }
        labels
    }

    /// The grid's numbers (map units) along the top and left edges, over the obstacles.
    fn grid_numbers(&mut self, labels: &[(usize, f64, P)]) {
        for (axis, v, p) in labels {
            let text = num(*v);
            let (tw, th) = font::measure(&text, self.small);
            let b = if *axis == 0 {
                Bx::new((p.0 + 2.0).round(), 1.0, tw + 2.0, th)
            } else {
                Bx::new(1.0, (p.1 + 2.0).round(), tw + 2.0, th)
            };
            self.fill_box(&b, Color::from_rgba8(255, 255, 255, 200));
            self.text(
                &text,
                b.x + 1.0,
                b.y + 1.0,
                self.small,
                style::INK_SOFT,
                false,
            );
            self.placer.reserve(b, NAME);
        }
    }

    fn obstacles(&mut self, scene: &RenderScene) {
        for o in &scene.map.obstacles {
            let Some(poly) = o
                .polygon
                .iter()
                .map(|p| self.px(p[0], p[1]))
                .collect::<Option<Vec<P>>>()
            else {
                continue;
            };
            if poly.len() < 3 {
                continue;
            }
            let (fill, _) = style::obstacle(o.kind);
            self.fill_polygon(&poly, rgb(fill));
            if o.kind == ObstacleKind::Unreachable {
                let spacing = (self.big as f32 * 4.0).max(6.0);
                for (a, b) in hatch(&poly, spacing) {
                    self.stroke_polyline(&[Some(a), Some(b)], rgb(darken(fill, 0.18)), 1.0, None);
                }
            }
            self.stroke_polygon(&poly, rgb(darken(fill, 0.25)), 1.0, None);
        }
        // Names after every fill so no neighbour paints over one.
        for o in &scene.map.obstacles {
            let Some(poly) = o
                .polygon
                .iter()
                .map(|p| self.px(p[0], p[1]))
                .collect::<Option<Vec<P>>>()
            else {
                continue;
            };
            let (_, ink) = style::obstacle(o.kind);
            let name = font::sanitize(&o.name);
            self.name_inside(&poly, &name, ink);
        }
    }

    /// Draws `name` at the polygon's centroid, horizontally or reading upwards, when it fits
    /// inside; otherwise not at all.
    fn name_inside(&mut self, poly: &[P], name: &str, ink: [u8; 3]) {
        let Some(c) = centroid(poly) else {
            return;
        };
        if name.is_empty() || poly.len() < 3 || !self.on_canvas(c, 0.0) {
            return;
        }
        let (tw, th) = font::measure(name, self.small);
        for vertical in [false, true] {
            let (w, h) = if vertical { (th, tw) } else { (tw, th) };
            let b = Bx::centred(c.0, c.1, w, h);
            let grow = 1.0;
            let corners = [
                (b.x - grow, b.y - grow),
                (b.right() + grow, b.y - grow),
                (b.right() + grow, b.bottom() + grow),
                (b.x - grow, b.bottom() + grow),
            ];
            let fits = corners.iter().all(|p| point_in_polygon(*p, poly))
                && b.x >= 0.0
                && b.y >= 0.0
                && b.right() <= self.w
                && b.bottom() <= self.h;
            if fits {
                self.text(name, b.x, b.y, self.small, ink, vertical);
                self.placer.reserve(b, NAME);
                return;
            }
        }
    }

    fn places(&mut self, scene: &RenderScene) {
        let bay = scene.bay;
        for pl in &scene.map.places {
            let colour = style::place(pl.kind);
            let name = font::sanitize(&pl.name);
            let Some(centre) = self.pose_px(&pl.pose) else {
                continue;
            };
            let (s, c) = pl.pose.theta.to_radians().sin_cos();
            let dir = (c as f32, s as f32);
            if !(dir.0.is_finite() && dir.1.is_finite()) {
                continue;
            }
            match pl.kind {
                PlaceKind::Exit => {
                    // An arrow along the heading, as long as a bay is deep.
                    let len = (bay.length * self.scale) as f32;
                    let wid = (bay.width * self.scale) as f32 * 0.45;
                    if !(len.is_finite() && wid.is_finite() && len > 0.0 && wid > 0.0) {
                        continue;
                    }
                    let n = (-dir.1, dir.0);
                    let at = |f: f32, g: f32| {
                        (
                            centre.0 + dir.0 * len * f + n.0 * wid * g,
                            centre.1 + dir.1 * len * f + n.1 * wid * g,
                        )
                    };
                    let arrow = [
                        at(-0.5, -0.28),
                        at(0.1, -0.28),
                        at(0.1, -0.6),
                        at(0.5, 0.0),
                        at(0.1, 0.6),
                        at(0.1, 0.28),
                        at(-0.5, 0.28),
                    ];
                    self.fill_polygon(&arrow, rgba(lighten(colour, 0.55), 200));
                    self.stroke_polygon(&arrow, rgb(colour), 1.5, None);
                    if let Some(bb) = bbox_of(&arrow) {
                        self.placer.mark_box(&bb);
                        self.exit_labels.push((bb, format!("{name} exit"), colour));
                    }
                }
                PlaceKind::Parking | PlaceKind::Charging => {
                    let Some(q) = self.footprint_px(&bay, &pl.pose) else {
                        continue;
                    };
                    // Open at the entrance (the rear as the car drives in): fl, fr on the
                    // far end; rr, rl at the mouth.
                    let u = [Some(q[3]), Some(q[0]), Some(q[1]), Some(q[2])];
                    let wpx = (self.big as f32 * 0.75).clamp(1.0, 3.0);
                    self.stroke_polyline(&u, rgb(colour), wpx, None);
                    // The name at the far end, inside the bay.
                    let (tw, th) = font::measure(&name, self.big);
                    let depth = (bay.length * self.scale) as f32;
                    let inset = (th.max(tw) / 2.0 + 2.0).min(depth / 2.0);
                    let tc = (
                        centre.0 + dir.0 * (depth / 2.0 - inset),
                        centre.1 + dir.1 * (depth / 2.0 - inset),
                    );
                    let b = Bx::centred(tc.0, tc.1, tw, th);
                    self.text(&name, b.x, b.y, self.big, darken(colour, 0.45), false);
                    self.placer.reserve(b, NAME);
                    if pl.kind == PlaceKind::Charging {
                        let bc = (b.right() + 3.0 + self.big as f32 * 2.0, b.y + th / 2.0);
                        self.bolt(bc, th * 0.6);
                    }
                }
            }
        }
    }

    /// A charger's lightning bolt centred on `c`, `r` pixels from centre to tip.
    fn bolt(&mut self, c: P, r: f32) {
        let pts = [
            (0.25, -1.0),
            (-0.45, 0.1),
            (-0.02, 0.1),
            (-0.25, 1.0),
            (0.45, -0.15),
            (0.03, -0.15),
        ]
        .map(|(x, y): (f32, f32)| (c.0 + x * r, c.1 + y * r));
        self.fill_polygon(&pts, rgb(style::CHARGER));
        self.stroke_polygon(&pts, rgb(darken(style::CHARGER, 0.4)), 0.8, None);
    }
}

// ---------------------------------------------------------------------------------------
// Paths, vehicles, markers
// ---------------------------------------------------------------------------------------

impl Canvas {
    fn trails(&mut self, scene: &RenderScene) {
        for t in &scene.trails {
            let col = style::vehicle(scene.colour_of(&t.id));
            let pts = self.path_px(&t.poses);
            let w = self.line_width() * 0.7;
            self.stroke_polyline(&pts, rgba(col, 150), w, None);
            for p in pts.iter().flatten() {
                self.circle(*p, w * 0.7, Some(rgba(col, 170)), None);
            }
            self.mark_polyline(&pts, 2.0);
        }
    }

    fn trajectory(&mut self, scene: &RenderScene) {
        let Some(tv) = &scene.trajectory else {
            return;
        };
        let col = style::TRAJECTORY;
        let mut pts = vec![self.pose_px(&tv.start)];
        pts.extend(self.path_px(&tv.trail));
        pts.push(self.pose_px(&tv.current));
        let w = self.line_width() * 0.6;
        self.stroke_polyline(&pts, rgba(col, 200), w, Some((w * 2.0, w * 2.0)));
        for p in self.path_px(&tv.trail).iter().flatten() {
            self.circle(*p, w * 1.1, Some(rgba(col, 220)), None);
        }
        self.mark_polyline(&pts, 2.0);
        let r = (self.big as f32 * 3.5).max(5.0);
        if let Some(s) = self.pose_px(&tv.start) {
            self.circle(
                s,
                r,
                Some(Color::from_rgba8(255, 255, 255, 230)),
                Some((rgb(col), 2.0)),
            );
            self.placer
                .mark_box(&Bx::centred(s.0, s.1, 2.0 * r, 2.0 * r));
        }
        if let Some(c) = self.pose_px(&tv.current) {
            self.circle(c, r, Some(rgb(col)), Some((rgb([255, 255, 255]), 1.5)));
            let (s, co) = tv.current.theta.to_radians().sin_cos();
            let dir = (co as f32, s as f32);
            if dir.0.is_finite() && dir.1.is_finite() {
                let tip = (c.0 + dir.0 * r * 2.6, c.1 + dir.1 * r * 2.6);
                self.stroke_polyline(&[Some(c), Some(tip)], rgb(col), 2.0, None);
                self.arrowhead(tip, dir, r * 1.1, rgb(col));
                self.placer.mark_segment(c, tip, 3.0);
            }
            self.placer
                .mark_box(&Bx::centred(c.0, c.1, 2.0 * r, 2.0 * r));
        }
    }

    /// The candidates' and predicted paths' pixels, each line shifted sideways into its own
    /// lane (a few pixels) so lines that share a stretch of aisle stay visible side by side.
    /// Occupancy is marked along the shifted lines.
    fn bundle(&mut self, scene: &RenderScene) -> (Vec<Line>, Vec<Line>) {
        let total = scene.candidates.len() + scene.predicted.len();
        let spacing = if total > 1 {
            (self.line_width() + 1.5).min(18.0 / (total - 1) as f32)
        } else {
            0.0
        };
        let lane = |slot: usize| (slot as f32 - (total as f32 - 1.0) / 2.0) * spacing;
        let cands: Vec<Vec<Option<P>>> = scene
            .candidates
            .iter()
            .enumerate()
            .map(|(i, c)| offset_polyline(&self.path_px(c), lane(i)))
            .collect();
        let preds: Vec<Vec<Option<P>>> = scene
            .predicted
            .iter()
            .enumerate()
            .map(|(j, p)| offset_polyline(&self.path_px(&p.path), lane(scene.candidates.len() + j)))
            .collect();
        let w = self.line_width();
        for pts in cands.iter().chain(preds.iter()) {
            self.mark_polyline(pts, w);
        }
        (cands, preds)
    }

    fn candidates(&mut self, cands: &[Vec<Option<P>>]) {
        let w = self.line_width();
        // Highest index first, so Path 0 (the shortest) is on top.
        for (i, pts) in cands.iter().enumerate().rev() {
            let col = style::candidate(i);
            self.stroke_polyline(pts, rgba([255, 255, 255], 210), w + 2.5, None);
            self.stroke_polyline(pts, rgb(col), w, None);
            for p in pts.iter().flatten() {
                self.circle(
                    *p,
                    w * 0.8,
                    Some(rgb(col)),
                    Some((rgb([255, 255, 255]), 1.0)),
                );
            }
            if let Some((tip, dir)) = end_direction(pts) {
                self.arrowhead(tip, dir, w * 3.5, rgb(col));
            }
        }
    }

    /// Predicted peer paths, dashed over the candidates (the gaps let a candidate beneath
    /// show through).
    fn predicted(&mut self, scene: &RenderScene, preds: &[Vec<Option<P>>]) {
        let w = self.line_width() * 0.85;
        for (pp, pts) in scene.predicted.iter().zip(preds) {
            let col = style::vehicle(scene.colour_of(&pp.id));
            self.stroke_polyline(
                pts,
                rgba([255, 255, 255], 200),
                w + 2.0,
                Some((w * 3.2, w * 2.2)),
            );
            self.stroke_polyline(pts, rgb(col), w, Some((w * 3.2, w * 2.2)));
            for p in pts.iter().flatten() {
                self.circle(
                    *p,
                    w * 0.75,
                    Some(rgb(col)),
                    Some((rgb([255, 255, 255]), 0.8)),
                );
            }
            if let Some((tip, dir)) = end_direction(pts) {
                self.arrowhead(tip, dir, w * 4.0, rgb(col));
            }
        }
    }

    fn goals(&mut self, scene: &RenderScene) {
        for g in &scene.goals {
            let col = style::vehicle(scene.colour_of(&g.id));
            if let Some(v) = scene.vehicles.iter().find(|v| v.id == g.id) {
                if let Some(q) = self.footprint_px(&v.footprint, &g.pose) {
                    self.stroke_polygon(&q, rgba(col, 200), 1.5, Some((5.0, 4.0)));
                }
            }
            let Some(p) = self.pose_px(&g.pose) else {
                continue;
            };
            let (b, flag) = self.flag_geometry(p);
            self.cross(p, flag * 0.3, rgb(col), 2.0);
            self.stroke_polyline(
                &[Some(p), Some((p.0, p.1 - flag))],
                rgb(style::INK),
                1.5,
                None,
            );
            let tri = [
                (p.0, p.1 - flag),
                (p.0 + flag * 0.75, p.1 - flag * 0.78),
                (p.0, p.1 - flag * 0.55),
            ];
            self.fill_polygon(&tri, rgb(col));
            self.stroke_polygon(&tri, rgb(darken(col, 0.3)), 1.0, None);
            self.placer.mark_box(&b);
        }
    }

    /// The flag's size in pixels and its bounding box when its pole stands on `p`.
    fn flag_geometry(&self, p: P) -> (Bx, f32) {
        let flag = (self.big as f32 * 8.0).max(10.0);
        (
            Bx::new(p.0 - flag * 0.3, p.1 - flag, flag * 1.05, flag * 1.3),
            flag,
        )
    }

    fn vehicles(&mut self, scene: &RenderScene) {
        for v in &scene.vehicles {
            let col = style::vehicle(v.colour);
            let Some(p) = self.pose_px(&v.pose) else {
                continue;
            };
            let (s, c) = v.pose.theta.to_radians().sin_cos();
            let dir = (c as f32, s as f32);
            let q = self.footprint_px(&v.footprint, &v.pose);
            let small = q
                .as_ref()
                .and_then(|q| bbox_of(q))
                .is_none_or(|b| b.w.max(b.h) < 8.0);
            if small {
                // Too small to see as a rectangle: a disc with a heading tick.
                let r = 5.0;
                self.circle(p, r, Some(rgb(col)), Some((rgb(darken(col, 0.35)), 1.5)));
                if dir.0.is_finite() {
                    let tip = (p.0 + dir.0 * r * 2.2, p.1 + dir.1 * r * 2.2);
                    self.arrowhead(tip, dir, r, rgb(darken(col, 0.35)));
                }
                self.placer
                    .mark_box(&Bx::centred(p.0, p.1, 2.0 * r, 2.0 * r));
                continue;
            }
            let Some(q) = q else {
                continue;
            };
            self.fill_polygon(&q, rgb(col));
            self.stroke_polygon(&q, rgb(darken(col, 0.4)), 1.5, None);
            // A white arrowhead in the front half, tip near the front edge.
            let half_l = (v.footprint.length * self.scale) as f32 / 2.0;
            let half_w = (v.footprint.width * self.scale) as f32 / 2.0;
            let n = (-dir.1, dir.0);
            let at = |f: f32, g: f32| {
                (
                    p.0 + dir.0 * half_l * f + n.0 * half_w * g,
                    p.1 + dir.1 * half_l * f + n.1 * half_w * g,
                )
            };
            let head = [
                at(0.85, 0.0),
                at(0.15, -0.62),
                at(0.32, 0.0),
                at(0.15, 0.62),
            ];
            self.fill_polygon(&head, Color::from_rgba8(255, 255, 255, 240));
            self.placer.mark_polygon(&q);
        }
    }

    fn collisions(&mut self, scene: &RenderScene) {
        let r = (self.big as f32 * 4.0).max(6.0);
        for cm in &scene.collisions {
            let Some(p) = self.pose_px(&cm.pose) else {
                continue;
            };
            self.cross(p, r, rgb([255, 255, 255]), 7.0);
            self.cross(p, r, rgb(style::COLLISION), 3.5);
            self.placer
                .mark_box(&Bx::centred(p.0, p.1, 2.0 * r + 4.0, 2.0 * r + 4.0));
        }
    }
}

// ---------------------------------------------------------------------------------------
// Labels
// ---------------------------------------------------------------------------------------

impl Canvas {
    /// Places a big label around `anchor` and draws it; returns its box. Positions right
    /// next to the anchor come first; when those cover something, positions further out
    /// are tried and joined to the anchor by a thin leader in `border`'s colour.
    fn place_big_label(
        &mut self,
        anchor: &Bx,
        text: &str,
        ink: [u8; 3],
        border: [u8; 3],
        gap: f32,
    ) -> Option<Bx> {
        let (w, h) = self.big_label_size(text);
        let far = gap + h * 1.6;
        let mut options: Vec<(Bx, f32)> = Vec::new();
        for (ring, (g, cost)) in [(gap, 0.0), (far, 60.0)].into_iter().enumerate() {
            for (i, (b, _)) in around(anchor, w, h, g).into_iter().enumerate() {
                options.push((b, cost + i as f32 * 0.5 + ring as f32));
            }
        }
        let b = self.placer.place(&options, f32::INFINITY)?;
        let centre = (anchor.x + anchor.w / 2.0, anchor.y + anchor.h / 2.0);
        let near_box = b.nearest(centre.0, centre.1);
        let near_anchor = anchor.nearest(near_box.0, near_box.1);
        if (near_box.0 - near_anchor.0).hypot(near_box.1 - near_anchor.1) > gap + 2.0 {
            self.stroke_polyline(&[Some(near_anchor), Some(near_box)], rgb(border), 1.5, None);
        }
        self.draw_big_label(&b, text, ink, border);
        Some(b)
    }

    fn vehicle_labels(&mut self, scene: &RenderScene) {
        for v in &scene.vehicles {
            let Some(p) = self.pose_px(&v.pose) else {
                continue;
            };
            if !self.in_map(p) {
                continue;
            }
            let anchor = self
                .footprint_px(&v.footprint, &v.pose)
                .and_then(|q| bbox_of(&q))
                .unwrap_or(Bx::centred(p.0, p.1, 10.0, 10.0));
            let col = style::vehicle(v.colour);
            let text = font::sanitize(&v.label);
            if text.is_empty() {
                continue;
            }
            self.place_big_label(&anchor, &text, darken(col, 0.35), col, 3.0);
        }
    }

    fn exit_labels(&mut self) {
        for (anchor, text, colour) in std::mem::take(&mut self.exit_labels) {
            let text = font::sanitize(&text);
            self.place_big_label(&anchor, &text, darken(colour, 0.3), colour, 3.0);
        }
    }

    fn path_labels(&mut self, cands: &[Vec<Option<P>>]) {
        const FRACTIONS: [f32; 9] = [0.5, 0.42, 0.58, 0.34, 0.66, 0.26, 0.74, 0.18, 0.82];
        for (i, pts) in cands.iter().enumerate() {
            let pts = pts.as_slice();
            let col = style::candidate(i);
            let text = format!("Path {i}");
            let (w, h) = self.big_label_size(&text);
            let gap = self.line_width() + 3.0;
            let mut options = Vec::new();
            for f in FRACTIONS {
                let Some((a, tan)) = along(pts, f) else {
                    continue;
                };
                for (b, unit) in around(&Bx::new(a.0, a.1, 0.0, 0.0), w, h, gap) {
                    // Prefer beside the path (across its tangent) and near its middle.
                    let dot = (unit.0 * tan.0 + unit.1 * tan.1).abs();
                    options.push(((b, a), (f - 0.5).abs() * 30.0 + dot * 12.0));
                }
            }
            let plain: Vec<(Bx, f32)> = options.iter().map(|((b, _), s)| (*b, *s)).collect();
            let Some(b) = self.placer.place(&plain, f32::INFINITY) else {
                continue;
            };
            let Some(((_, a), _)) = options.iter().find(|((ob, _), _)| *ob == b) else {
                continue;
            };
            let a = *a;
            // A leader from the label to its point on the path.
            let near = b.nearest(a.0, a.1);
            self.stroke_polyline(&[Some(a), Some(near)], rgb(col), 1.5, None);
            self.circle(a, 3.0, Some(rgb([255, 255, 255])), Some((rgb(col), 2.0)));
            self.draw_big_label(&b, &text, darken(col, 0.25), col);
        }
    }

    fn goal_labels(&mut self, scene: &RenderScene) {
        for g in &scene.goals {
            let Some(p) = self.pose_px(&g.pose) else {
                continue;
            };
            if !self.in_map(p) {
                continue;
            }
            let col = style::vehicle(scene.colour_of(&g.id));
            let text = font::sanitize(&g.label);
            if text.is_empty() {
                continue;
            }
            let (anchor, _) = self.flag_geometry(p);
            self.place_big_label(&anchor, &text, darken(col, 0.35), col, 2.0);
        }
    }

    fn trajectory_labels(&mut self, scene: &RenderScene) {
        let Some(tv) = &scene.trajectory else {
            return;
        };
        let r = (self.big as f32 * 3.5).max(5.0);
        for (pose, text) in [(&tv.start, "start"), (&tv.current, "now")] {
            let Some(p) = self.pose_px(pose) else {
                continue;
            };
            if !self.in_map(p) {
                continue;
            }
            let anchor = Bx::centred(p.0, p.1, 2.0 * r, 2.0 * r);
            self.place_big_label(&anchor, text, style::TRAJECTORY, style::TRAJECTORY, 2.0);
        }
    }

    fn collision_labels(&mut self, scene: &RenderScene) {
        let r = (self.big as f32 * 4.0).max(6.0);
        for cm in &scene.collisions {
            let Some(p) = self.pose_px(&cm.pose) else {
                continue;
            };
            if !self.in_map(p) {
                continue;
            }
            let anchor = Bx::centred(p.0, p.1, 2.0 * r, 2.0 * r);
            let text = format!("collision, step {}", cm.step);
            self.place_big_label(&anchor, &text, style::COLLISION, style::COLLISION, 2.0);
        }
    }

    fn waypoint_numbers(
        &mut self,
        scene: &RenderScene,
        opts: &RenderOptions,
        cands: &[Vec<Option<P>>],
        preds: &[Vec<Option<P>>],
    ) {
        // Numbers go preferably on the outer side of each line's lane in the bundle.
        let total = cands.len() + preds.len();
        let side = |slot: usize| (slot as f32 - (total as f32 - 1.0) / 2.0).signum();
        // (line, every, ink, preferred side)
        let mut jobs: Vec<(&Line, usize, [u8; 3], f32)> = Vec::new();
        if opts.waypoint_every > 0 {
            for (i, pts) in cands.iter().enumerate() {
                let ink = darken(style::candidate(i), 0.3);
                jobs.push((pts, opts.waypoint_every, ink, side(i)));
            }
        }
        if opts.predicted_every > 0 {
            for (j, (pp, pts)) in scene.predicted.iter().zip(preds).enumerate() {
                let ink = darken(style::vehicle(scene.colour_of(&pp.id)), 0.3);
                jobs.push((pts, opts.predicted_every, ink, side(cands.len() + j)));
            }
        }
        let gap = self.line_width() * 0.9 + 1.0;
        for (pts, every, ink, side) in jobs {
            let last = pts.len().saturating_sub(1);
            for k in (every..last).step_by(every) {
                if self.placer.is_full() {
                    return;
                }
                let Some(p) = pts[k] else {
                    continue;
                };
                if !self.in_map(p) {
                    continue;
                }
                // The path's direction here, for a position across it.
                let prev = pts[k - 1].unwrap_or(p);
                let next = pts.get(k + 1).copied().flatten().unwrap_or(p);
                let (tx, ty) = (next.0 - prev.0, next.1 - prev.1);
                let tl = tx.hypot(ty);
                let tan = if tl > 1e-3 && tl.is_finite() {
                    (tx / tl, ty / tl)
                } else {
                    (1.0, 0.0)
                };
                let text = k.to_string();
                let (tw, th) = font::measure(&text, self.small);
                let (w, h) = (tw + 2.0, th + 2.0);
                let normal = canonical_normal(prev, next).unwrap_or((0.0, 0.0));
                let options: Vec<(Bx, f32)> = around(&Bx::new(p.0, p.1, 0.0, 0.0), w, h, gap)
                    .into_iter()
                    .map(|(b, u)| {
                        let across = (u.0 * tan.0 + u.1 * tan.1).abs() * 20.0;
                        let inner = (u.0 * normal.0 + u.1 * normal.1) * side < -0.1;
                        (b, across + if inner { 8.0 } else { 0.0 })
                    })
                    .collect();
                let Some(b) = self.placer.place(&options, LABEL) else {
                    continue;
                };
                self.fill_box(&b, Color::from_rgba8(255, 255, 255, 215));
                self.text(&text, b.x + 1.0, b.y + 1.0, self.small, ink, false);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_keeps_inside_and_cuts_far_points() {
        let r = (0.0, 0.0, 100.0, 100.0);
        assert_eq!(
            clip_segment((10.0, 10.0), (20.0, 20.0), r),
            Some(((10.0, 10.0), (20.0, 20.0)))
        );
        let (a, b) = clip_segment((50.0, 50.0), (50.0, -1e9), r).unwrap();
        assert_eq!(a, (50.0, 50.0));
        assert!((b.1 - 0.0).abs() < 1e-3);
        assert_eq!(clip_segment((200.0, 0.0), (300.0, 0.0), r), None);
        let poly = clip_polygon(&[(-1e8, -1e8), (1e8, -1e8), (1e8, 1e8), (-1e8, 1e8)], r);
        assert!(poly.iter().all(|p| p.0 >= -1e-3 && p.0 <= 100.001));
    }

    #[test]
    fn hatch_stays_inside() {
        let sq = [(0.0, 0.0), (40.0, 0.0), (40.0, 40.0), (0.0, 40.0)];
        let h = hatch(&sq, 8.0);
        assert!(!h.is_empty());
        for (a, b) in h {
            for p in [a, b] {
                assert!(p.0 >= -1e-3 && p.0 <= 40.001 && p.1 >= -1e-3 && p.1 <= 40.001);
            }
        }
    }

    #[test]
    fn nice_numbers() {
        assert_eq!(nice_at_least(3.0), 5.0);
        assert_eq!(nice_at_least(0.3), 0.5);
        assert_eq!(nice_at_least(7.0), 10.0);
        assert_eq!(nice_at_least(f64::NAN), 1.0);
    }
}
