//! The renderer: one top-down PNG of a map, paths and poses. It draws the VLM's image (the
//! candidates, the predicted peer paths, the trajectory view for goal inference) and the run
//! pictures (a whole episode's trails and collisions). Nothing else in the workspace draws.
//!
//! Frame: the map frame is the image frame. Map point (x, y) lands on pixel
//! (x · scale, y · scale): origin top-left, +x right, +y down, so a heading of +90° points
//! down the image. The map fills rows `0..map_height` of the canvas; a footer strip below it
//! carries the title, the scale bar (metres, from `units_per_meter`) and the legend, so no
//! overlay ever hides part of the map ([`ImageFrame`] gives both heights).
//!
//! What is drawn, bottom to top: the ground and a faint coordinate grid (numbered in map
//! units along the top and left edges); obstacles filled by kind (unreachable regions grey
//! and hatched) with their names where they fit; places as bay outlines open at the mouth,
//! with their names (an exit as an arrow, a charger with a bolt); executed trails; the
//! trajectory view; candidate paths (solid, one colour each from [`CANDIDATE_PALETTE`],
//! `Path 0` on top, a dot per waypoint); predicted peer paths (dashed, in the peer's colour);
//! goal flags (with the goal footprint dashed); vehicles (footprint at pose, a white
//! arrowhead at the front); collision crosses; then labels: vehicle ids, `Path k` with a
//! leader to the path's middle, goal labels, waypoint index numbers every few waypoints.
//! Labels are placed where they cover least (other labels, obstacle and place names, paths,
//! vehicles). Candidates and predicted paths are drawn a few pixels apart, side by side, where
//! they share a stretch of aisle, so none hides another.
//!
//! Text uses the renderer's own 5 × 7 bitmap font: no system fonts, so the bytes of a
//! picture depend only on the scene and the options. The PNG carries no timestamp or other
//! metadata.
//!
//! Inputs are not trusted: a non-finite pose or an empty path is skipped, coordinates far
//! off the canvas are clipped before they reach the rasteriser, the canvas is at most
//! [`MAX_SIDE`] pixels a side (a larger map is drawn at a smaller scale), and labels are
//! capped in number and length (printable ASCII; anything else prints as `?`). Only a map
//! without a finite positive size or an unusable scale is an error.
//!
//! # Example
//!
//! ```
//! use cape_planner::geom::{Footprint, Pose};
//! use cape_planner::map::Map;
//! use cape_planner::render::{render_pixmap, RenderOptions, RenderScene};
//!
//! let map = Map::from_toml_str(
//!     "name = \"tiny\"\nwidth = 400\nheight = 200\nunits_per_meter = 10\n",
//!     "tiny.toml",
//! )
//! .unwrap();
//! let fp = Footprint { length: 45.0, width: 20.0 };
//! let scene = RenderScene::for_map(&map).with_vehicle("car_1", Pose::new(100.0, 50.0, 90.0), fp);
//! // Without the footer (title, scale bar, legend) the canvas is exactly the map.
//! let opts = RenderOptions { scale: 1.0, footer: false, ..RenderOptions::default() };
//! let img = render_pixmap(&scene, &opts).unwrap();
//! assert_eq!((img.width(), img.height()), (400, 200));
//! ```

mod draw;
mod font;
mod footer;
mod labels;
mod scene;
mod style;

pub use scene::{
    CollisionMark, GoalMark, PredictedPath, RenderMap, RenderObstacle, RenderPlace, RenderScene,
    Trail, TrajectoryView, VehicleMark,
};
pub use style::{CANDIDATE_PALETTE, VEHICLE_PALETTE};
/// The image type [`render_pixmap`] returns (premultiplied RGBA, row-major).
pub use tiny_skia::Pixmap;

use serde::{Deserialize, Serialize};

/// The largest canvas side in pixels; a larger map is drawn at a smaller scale.
pub const MAX_SIDE: u32 = 4096;

/// How to draw a [`RenderScene`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderOptions {
    /// Pixels per map unit. Default 0.25: the 4000 × 3000 parking lot becomes 1000 × 750.
    /// Lowered when the canvas would exceed `max_side`.
    pub scale: f64,
    /// Largest canvas side in pixels, at most [`MAX_SIDE`]. Default [`MAX_SIDE`].
    pub max_side: u32,
    /// Integer size of the large text (vehicle, path and goal labels, the title); the small
    /// text (obstacle and waypoint numbers) is half of it, at least 1. 0 (the default)
    /// picks it from the scale: 2 at the default scale.
    pub text_scale: u32,
    /// Number every n-th waypoint of each candidate (waypoint 0 and the last are not
    /// numbered: the vehicle and the goal are there). 0 turns numbers off. Default 2.
    pub waypoint_every: usize,
    /// Number every n-th waypoint of each predicted peer path; 0 (the default) turns them off.
    pub predicted_every: usize,
    /// Draw the coordinate grid with its map-unit numbers. Default true.
    pub grid: bool,
    /// Draw the footer under the map: the title, the scale bar and (with `legend`) the
    /// legend. Default true. Without it the canvas is exactly the map.
    pub footer: bool,
    /// List the candidates, predicted paths and markers in the footer. Default true.
    pub legend: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            scale: 0.25,
            max_side: MAX_SIDE,
            text_scale: 0,
            waypoint_every: 2,
            predicted_every: 0,
            grid: true,
            footer: true,
            legend: true,
        }
    }
}

/// Why a scene could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// The map's width or height is not a finite positive number.
    #[error("map {name:?}: size {width} x {height} is not a finite positive size")]
    MapSize {
        /// The map's name.
        name: String,
        /// Its width as given.
        width: f64,
        /// Its height as given.
        height: f64,
    },
    /// The scale is not a finite positive number.
    #[error("scale {0} is not a finite positive number of pixels per map unit")]
    Scale(f64),
    /// The canvas could not be allocated.
    #[error("cannot allocate a {width} x {height} canvas")]
    Canvas {
        /// Canvas width, pixels.
        width: u32,
        /// Canvas height, pixels.
        height: u32,
    },
    /// PNG encoding failed.
    #[error("PNG encoding failed: {0}")]
    Encode(String),
}

/// Where the map lands in the picture: the canvas size, the map area and the scale used.
///
/// The map area is rows `0..map_height` of the canvas, map point (x, y) at pixel
/// (x · scale, y · scale); the footer (title, scale bar, legend) fills the rows below it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageFrame {
    /// Canvas width, pixels (the map's width × scale, rounded up).
    pub width: u32,
    /// Canvas height, pixels: the map area and the footer.
    pub height: u32,
    /// Height of the map area, pixels (the map's height × scale, rounded up).
    pub map_height: u32,
    /// Pixels per map unit (the requested scale, lowered to fit `max_side`).
    pub scale: f64,
    /// Integer size of the large text.
    pub text_scale: u32,
}

impl ImageFrame {
    /// The frame a scene is drawn in with these options.
    pub fn of(scene: &RenderScene, opts: &RenderOptions) -> Result<ImageFrame, RenderError> {
        let m = &scene.map;
        if !(m.width.is_finite() && m.height.is_finite() && m.width > 0.0 && m.height > 0.0) {
            return Err(RenderError::MapSize {
                name: m.name.clone(),
                width: m.width,
                height: m.height,
            });
        }
        if !(opts.scale.is_finite() && opts.scale > 0.0) {
            return Err(RenderError::Scale(opts.scale));
        }
        let side = opts.max_side.clamp(1, MAX_SIDE);
        let sidef = f64::from(side);
        let mut scale = opts.scale.min(sidef / m.width).min(sidef / m.height);
        let text_scale = draw::text_scale(opts, scale);
        // `as` saturates; the clamp keeps every side in 1..=side.
        let px = |v: f64, s: f64| (v * s).ceil().clamp(1.0, sidef) as u32;
        let footer_for = |width: u32, scale: f64| {
            if opts.footer {
                footer::layout(scene, opts, text_scale, width, scale).height
            } else {
                0
            }
        };
        let mut footer = footer_for(px(m.width, scale), scale);
        if footer > side / 2 {
            footer = 0;
        }
        // Leave room under the map for the footer.
        scale = scale.min(f64::from(side - footer) / m.height);
        let width = px(m.width, scale);
        let map_height = px(m.height, scale).min(side);
        if footer > 0 {
            footer = footer_for(width, scale).min(side - map_height);
        }
        Ok(ImageFrame {
            width,
            height: map_height + footer,
            map_height,
            scale,
            text_scale,
        })
    }

    /// The pixel position of map point (x, y) (not rounded; may be outside the canvas).
    pub fn to_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        (x * self.scale, y * self.scale)
    }
}

/// Draws the scene and returns the image.
///
/// Errors only when the map has no finite positive size, the scale is unusable, or the
/// canvas cannot be allocated; anything in the scene that cannot be drawn is skipped.
pub fn render_pixmap(scene: &RenderScene, opts: &RenderOptions) -> Result<Pixmap, RenderError> {
    let frame = ImageFrame::of(scene, opts)?;
    draw::draw(scene, opts, &frame)
}

/// Draws the scene and returns PNG bytes (8-bit RGBA, no metadata chunks): the same scene
/// and options always give the same bytes.
pub fn render_png(scene: &RenderScene, opts: &RenderOptions) -> Result<Vec<u8>, RenderError> {
    render_pixmap(scene, opts)?
        .encode_png()
        .map_err(|e| RenderError::Encode(e.to_string()))
}
