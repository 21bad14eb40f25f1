//! Label placement: a coarse occupancy grid of what labels should not cover (paths,
//! vehicles, markers) and the rectangles of the labels already placed. Each label tries a
//! few positions and takes the one that covers least.
//!
//! All coordinates here are pixels.

/// A rectangle in pixels: left, top, width, height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Bx {
    pub x: f32,
    pub y: f32,
    pub w: f32,
    pub h: f32,
}

impl Bx {
    pub fn new(x: f32, y: f32, w: f32, h: f32) -> Bx {
        Bx { x, y, w, h }
    }

    /// The box of size `w` × `h` centred on (`cx`, `cy`), snapped to whole pixels.
    pub fn centred(cx: f32, cy: f32, w: f32, h: f32) -> Bx {
        Bx::new((cx - w / 2.0).round(), (cy - h / 2.0).round(), w, h)
    }

    pub fn right(&self) -> f32 {
        self.x + self.w
    }

    pub fn bottom(&self) -> f32 {
        self.y + self.h
    }

    pub fn intersects(&self, o: &Bx) -> bool {
        self.x < o.right() && o.x < self.right() && self.y < o.bottom() && o.y < self.bottom()
    }

    /// The point of the box nearest to (`px`, `py`).
    pub fn nearest(&self, px: f32, py: f32) -> (f32, f32) {
        (
            px.clamp(self.x, self.right()),
            py.clamp(self.y, self.bottom()),
        )
    }

    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.w.is_finite() && self.h.is_finite()
    }
}

/// Weight of covering another label.
pub(crate) const LABEL: f32 = 1000.0;
/// Weight of covering a map name (obstacle or place).
pub(crate) const NAME: f32 = 300.0;
/// Weight per occupied grid cell covered.
const CELL: f32 = 6.0;
/// Weight of leaving the canvas.
const OFF_CANVAS: f32 = 100_000.0;
/// Grid cell size, pixels.
const CELL_PX: f32 = 4.0;
/// Most labels placed in one picture; later ones are dropped.
pub(crate) const MAX_LABELS: usize = 3000;

/// Occupied cells and placed labels.
pub(crate) struct Placer {
    w: f32,
    h: f32,
    cols: usize,
    rows: usize,
    cells: Vec<u8>,
    placed: Vec<(Bx, f32)>,
}

impl Placer {
    pub fn new(w: u32, h: u32) -> Placer {
        let cols = (w as f32 / CELL_PX).ceil().max(1.0) as usize;
        let rows = (h as f32 / CELL_PX).ceil().max(1.0) as usize;
        Placer {
            w: w as f32,
            h: h as f32,
            cols,
            rows,
            cells: vec![0; cols * rows],
            placed: Vec::new(),
        }
    }

    pub fn is_full(&self) -> bool {
        self.placed.len() >= MAX_LABELS
    }

    fn mark_cell(&mut self, x: f32, y: f32) {
        if !(x >= 0.0 && y >= 0.0 && x < self.w && y < self.h) {
            return;
        }
        let (c, r) = ((x / CELL_PX) as usize, (y / CELL_PX) as usize);
        if c < self.cols && r < self.rows {
            let v = &mut self.cells[r * self.cols + c];
            *v = v.saturating_add(1);
        }
    }

    /// Marks the cells along a segment (already clipped near the canvas), `half` pixels to
    /// each side.
    pub fn mark_segment(&mut self, a: (f32, f32), b: (f32, f32), half: f32) {
        let len = (b.0 - a.0).hypot(b.1 - a.1);
        if !len.is_finite() {
            return;
        }
        let n = (len / (CELL_PX * 0.5)).ceil().clamp(1.0, 20_000.0) as usize;
        let (nx, ny) = if len > 0.0 {
            (-(b.1 - a.1) / len, (b.0 - a.0) / len)
        } else {
            (0.0, 0.0)
        };
        for i in 0..=n {
            let t = i as f32 / n as f32;
            let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
            self.mark_cell(x, y);
            if half > CELL_PX * 0.5 {
                self.mark_cell(x + nx * half, y + ny * half);
                self.mark_cell(x - nx * half, y - ny * half);
            }
        }
    }

    /// Marks every cell whose centre is inside the polygon (pixel coordinates).
    pub fn mark_polygon(&mut self, poly: &[(f32, f32)]) {
        if poly.len() < 3 || poly.iter().any(|p| !(p.0.is_finite() && p.1.is_finite())) {
            return;
        }
        let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for p in poly {
            x0 = x0.min(p.0);
            y0 = y0.min(p.1);
            x1 = x1.max(p.0);
            y1 = y1.max(p.1);
        }
        let c0 = (x0 / CELL_PX).floor().clamp(0.0, self.cols as f32) as usize;
        let c1 = (x1 / CELL_PX).ceil().clamp(0.0, self.cols as f32) as usize;
        let r0 = (y0 / CELL_PX).floor().clamp(0.0, self.rows as f32) as usize;
        let r1 = (y1 / CELL_PX).ceil().clamp(0.0, self.rows as f32) as usize;
        for r in r0..r1 {
            for c in c0..c1 {
                let p = ((c as f32 + 0.5) * CELL_PX, (r as f32 + 0.5) * CELL_PX);
                if point_in_polygon(p, poly) {
                    let v = &mut self.cells[r * self.cols + c];
                    *v = v.saturating_add(1);
                }
            }
        }
    }

    /// Marks a box as occupied (without making it a label).
    pub fn mark_box(&mut self, b: &Bx) {
        let poly = [
            (b.x, b.y),
            (b.right(), b.y),
            (b.right(), b.bottom()),
            (b.x, b.bottom()),
        ];
        self.mark_polygon(&poly);
    }

    /// How much a label at `b` would cover.
    pub fn score(&self, b: &Bx) -> f32 {
        if !b.is_finite() {
            return f32::INFINITY;
        }
        let mut s = 0.0;
        if b.x < 0.0 || b.y < 0.0 || b.right() > self.w || b.bottom() > self.h {
            s += OFF_CANVAS;
        }
        for (p, w) in &self.placed {
            if p.intersects(b) {
                s += w;
            }
        }
        let c0 = (b.x / CELL_PX).floor().clamp(0.0, self.cols as f32) as usize;
        let c1 = (b.right() / CELL_PX).ceil().clamp(0.0, self.cols as f32) as usize;
        let r0 = (b.y / CELL_PX).floor().clamp(0.0, self.rows as f32) as usize;
        let r1 = (b.bottom() / CELL_PX).ceil().clamp(0.0, self.rows as f32) as usize;
        let mut n = 0u32;
        for r in r0..r1 {
            for c in c0..c1 {
                n += u32::from(self.cells[r * self.cols + c].min(4));
            }
        }
        s + n as f32 * CELL
    }

    /// Registers a label box with the weight others pay for covering it.
    pub fn reserve(&mut self, b: Bx, weight: f32) {
        if b.is_finite() {
            self.placed.push((b, weight));
        }
    }

    /// Picks the cheapest of `options` (each with an extra penalty), registers it as a label
    /// and returns it; `None` when every option costs `limit` or more, or there is no room
    /// for more labels.
    pub fn place(&mut self, options: &[(Bx, f32)], limit: f32) -> Option<Bx> {
        if self.is_full() {
            return None;
        }
        let mut best: Option<(Bx, f32)> = None;
        for (b, penalty) in options {
            let s = self.score(b) + penalty;
            if s < limit && best.is_none_or(|(_, bs)| s < bs) {
                best = Some((*b, s));
            }
        }
        let (b, _) = best?;
        self.reserve(b, LABEL);
        Some(b)
    }
}

/// Boxes of size `w` × `h` around the box `around`, `gap` pixels away, in the eight compass
/// directions (east first, then clockwise on screen), each with its unit direction.
pub(crate) fn around(around: &Bx, w: f32, h: f32, gap: f32) -> Vec<(Bx, (f32, f32))> {
    let cx = around.x + around.w / 2.0;
    let cy = around.y + around.h / 2.0;
    let hx = around.w / 2.0 + gap + w / 2.0;
    let hy = around.h / 2.0 + gap + h / 2.0;
    const D: f32 = std::f32::consts::FRAC_1_SQRT_2;
    [
        (1.0, 0.0),
        (1.0, 1.0),
        (0.0, 1.0),
        (-1.0, 1.0),
        (-1.0, 0.0),
        (-1.0, -1.0),
        (0.0, -1.0),
        (1.0, -1.0),
    ]
    .into_iter()
    .map(|(dx, dy): (f32, f32)| {
        let unit = if dx != 0.0 && dy != 0.0 {
            (dx * D, dy * D)
        } else {
            (dx, dy)
        };
        (Bx::centred(cx + dx * hx, cy + dy * hy, w, h), unit)
    })
    .collect()
}

/// True when `p` is inside the polygon (even-odd rule).
pub(crate) fn point_in_polygon(p: (f32, f32), poly: &[(f32, f32)]) -> bool {
    let mut inside = false;
    let mut j = poly.len().wrapping_sub(1);
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j % poly.len()]);
        if (a.1 > p.1) != (b.1 > p.1) {
            let x = a.0 + (p.1 - a.1) / (b.1 - a.1) * (b.0 - a.0);
            if p.0 < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placer_avoids_labels_and_paths() {
        let mut p = Placer::new(100, 100);
        p.mark_segment((0.0, 50.0), (100.0, 50.0), 2.0);
        let a = Bx::new(10.0, 10.0, 20.0, 10.0);
        p.reserve(a, LABEL);
        let options = [
            (Bx::new(12.0, 12.0, 20.0, 10.0), 0.0), // on the label
            (Bx::new(40.0, 45.0, 20.0, 10.0), 0.0), // on the path
            (Bx::new(40.0, 70.0, 20.0, 10.0), 5.0), // free, small penalty
        ];
        assert_eq!(p.place(&options, LABEL), Some(options[2].0));
    }

    #[test]
    fn polygon_test() {
        let sq = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)];
        assert!(point_in_polygon((5.0, 5.0), &sq));
        assert!(!point_in_polygon((15.0, 5.0), &sq));
        assert!(!point_in_polygon((5.0, 5.0), &[]));
    }
}
