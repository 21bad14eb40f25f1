//! Maps: the static world a fleet shares, loaded from TOML (design §12) and validated.
//!
//! Coordinates are in the map frame (origin top-left, +x right, +y down), map units.
//!
//! # File format
//!
//! ```toml
//! name = "parking_lot"
//! width = 4000                 # map units
//! height = 3000
//! units_per_meter = 100
//! [[obstacle]]
//! name = "fence_north"
//! kind = "fence"
//! rect = [0, 0, 4000, 40]      # x, y (top-left corner), w, h
//! [[obstacle]]
//! name = "island_1"
//! kind = "curb"
//! polygon = [[900, 1200], [1500, 1200], [1500, 1300], [900, 1300]]
//! [[place]]
//! name = "1"
//! kind = "parking"             # parking | charging | exit
//! pose = [400, 300, 90]        # x, y, theta (degrees)
//! ```
//!
//! Loading is read → parse (into private raw structs that keep the source spans) → validate
//! (into the public [`Map`]). Every error is a [`MapError`] whose message names the file, the
//! 1-based line and the key, e.g.
//! `fleet_configs/maps/x.toml:14: obstacle "island_2": key polygon: self-intersecting: ...`.
//!
//! # Example
//!
//! ```
//! use cape_planner::map::Map;
//!
//! let map = Map::from_toml_str(
//!     r#"
//! name = "tiny"
//! width = 100
//! height = 50
//! units_per_meter = 10
//! [[obstacle]]
//! name = "box"
//! kind = "pillar"
//! rect = [40, 10, 20, 20]
//! [[place]]
//! name = "home"
//! kind = "parking"
//! pose = [10, 25, 270]
//! "#,
//!     "tiny.toml",
//! )
//! .unwrap();
//! assert_eq!(map.place("home").unwrap().pose.theta, -90.0);
//! assert!(map.obstacle_at(&cape_planner::geom::Point::new(50.0, 20.0)).is_some());
//! ```

use crate::geom::{normalize_deg, Point, Pose};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::Range;
use std::path::Path;
use toml::Spanned;

/// A validated map. Every obstacle lies inside the map, no two obstacles overlap, and every
/// place is inside the map and outside every obstacle.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    /// The map's name, e.g. `parking_lot`.
    pub name: String,
    /// Extent along +x, map units.
    pub width: f64,
    /// Extent along +y, map units.
    pub height: f64,
    /// How many map units make one metre (the parking lot uses 100: centimetres).
    pub units_per_meter: f64,
    /// The obstacles, in file order. Names are unique.
    pub obstacles: Vec<Obstacle>,
    /// The named places, in file order. Names are unique.
    pub places: Vec<Place>,
}

/// A named obstacle: a simple polygon in the map frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    /// The name prompts and programs refer to, e.g. `fence_north`.
    pub name: String,
    /// What it is.
    pub kind: ObstacleKind,
    /// Vertices in order (either winding); a `rect` is stored as its four corners.
    pub polygon: Vec<Point>,
}

/// What an obstacle is; it changes how it is drawn and described, never how it collides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleKind {
    /// A fence or wall.
    Fence,
    /// A raised curb.
    Curb,
    /// A car that is parked and stays.
    ParkedCar,
    /// A pillar.
    Pillar,
    /// A building.
    Building,
    /// An area no vehicle may enter (drawn grey).
    Unreachable,
    /// A planted island.
    Island,
}

/// A named pose vehicles start from or head to.
#[derive(Debug, Clone, PartialEq)]
pub struct Place {
    /// The name, e.g. `1` or `A`.
    pub name: String,
    /// What it is for.
    pub kind: PlaceKind,
    /// The pose a vehicle has when it is parked there.
    pub pose: Pose,
}

/// What a place is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlaceKind {
    /// A parking spot: a vehicle that arrives stays as an obstacle.
    Parking,
    /// A charging spot: like parking, with a charger.
    Charging,
    /// The exit: a vehicle that arrives leaves the world.
    Exit,
}

impl Map {
    /// The exits: a vehicle that arrives at one leaves the world.
    pub fn exits(&self) -> impl Iterator<Item = &Place> {
        self.places.iter().filter(|p| p.kind == PlaceKind::Exit)
    }

    /// How many map units make a metre: [`Map::units_per_meter`], or 1 when that is not a
    /// positive number (a map built in code), so that metres can always be told.
    pub fn metre(&self) -> f64 {
        let upm = self.units_per_meter;
        if upm.is_finite() && upm > 0.0 {
            upm
        } else {
            1.0
        }
    }

    /// The place with this name.
    pub fn place(&self, name: &str) -> Option<&Place> {
        self.places.iter().find(|p| p.name == name)
    }

    /// The obstacle with this name.
    pub fn obstacle(&self, name: &str) -> Option<&Obstacle> {
        self.obstacles.iter().find(|o| o.name == name)
    }

    /// Reads and validates the map file at `path`. Error messages name the file as given.
    pub fn load(path: impl AsRef<Path>) -> Result<Map, MapError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| MapError::Read {
            file: file.clone(),
            source,
        })?;
        Map::from_toml_str(&text, &file)
    }

    /// Parses and validates a map from TOML text; `source_name` (a path or a label such as
    /// `<test>`) is what error messages call the file.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Map, MapError> {
        let src = Source::new(source_name, text);
        let raw: RawMap = toml::from_str(text).map_err(|e| {
            let (at, message) = src.toml_error(&e, MAP_ITEMS);
            MapError::Syntax { at, message }
        })?;
        validate(&src, raw)
    }

    /// True when `p` lies strictly inside the map rectangle `(0, width) × (0, height)`.
    pub fn contains_point(&self, p: &Point) -> bool {
        p.x > 0.0 && p.x < self.width && p.y > 0.0 && p.y < self.height
    }

    /// The first obstacle that contains `p` (its boundary counts as inside), if any.
    pub fn obstacle_at(&self, p: &Point) -> Option<&Obstacle> {
        self.obstacles.iter().find(|o| o.contains_point(p))
    }

    /// The place kind of the place with this name.
    pub fn place_kind(&self, name: &str) -> Option<PlaceKind> {
        self.place(name).map(|p| p.kind)
    }
}

impl Obstacle {
    /// True when `p` is inside the polygon or on its boundary.
    pub fn contains_point(&self, p: &Point) -> bool {
        poly::contains_point(&self.polygon, p)
    }

    /// The polygon's area, map units².
    pub fn area(&self) -> f64 {
        poly::signed_area(&self.polygon).abs()
    }

    /// The axis-aligned bounding box as (min corner, max corner).
    pub fn aabb(&self) -> (Point, Point) {
        poly::aabb(&self.polygon)
    }
}

// ---------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------

/// Where in a source file something is: the file, the 1-based line, the list item the key
/// belongs to and the key. Shared by the map, fleet and scene loaders.
///
/// Displays as `file:line: item: key k`, e.g.
/// `fleet_configs/maps/x.toml:14: obstacle "island_2": key polygon`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// The file as the user named it, or a label such as `<string>`.
    pub file: Box<str>,
    /// 1-based line.
    pub line: usize,
    /// The list item, e.g. `obstacle "island_2"`, `agent "car_1"` or `peer #2`.
    pub item: Option<Box<str>>,
    /// The key (a dotted path outside list items, e.g. `world.max_steps`).
    pub key: Option<Box<str>>,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.file, self.line)?;
        if let Some(item) = &self.item {
            write!(f, ": {item}")?;
        }
        if let Some(key) = &self.key {
            write!(f, ": key {key}")?;
        }
        Ok(())
    }
}

/// Why a map file was rejected. Every variant but [`MapError::Read`] carries a
/// [`Location`], and its message starts with it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MapError {
    /// The file could not be read.
    #[error("{file}: cannot read map: {source}")]
    Read {
        /// The file.
        file: String,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// Not TOML, or not the map schema: a syntax error, an unknown or missing key, a value of
    /// the wrong type, an unknown kind.
    #[error("{at}: {message}")]
    Syntax {
        /// Where.
        at: Location,
        /// What the parser said.
        message: String,
    },
    /// A number is out of its range (sizes must be positive and finite).
    #[error("{at}: expected {expected}, got {value}")]
    BadNumber {
        /// Where.
        at: Location,
        /// What was expected, e.g. `a positive finite size`.
        expected: &'static str,
        /// The value given.
        value: f64,
    },
    /// A list of numbers has the wrong length (a rect is 4 numbers, a pose 3, a vertex 2).
    #[error("{at}: expected {expected}, got {got} numbers")]
    WrongLength {
        /// Where.
        at: Location,
        /// What was expected, e.g. `[x, y, theta]`.
        expected: &'static str,
        /// How many numbers were given.
        got: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{at}: {what} is not finite")]
    NotFinite {
        /// Where.
        at: Location,
        /// Which value, e.g. `vertex 3`.
        what: String,
    },
    /// A name is empty, too long, or has control characters.
    #[error("{at}: bad name {name:?}: {reason}")]
    BadName {
        /// Where.
        at: Location,
        /// The name.
        name: String,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// Two obstacles or places (they share one namespace) have the same name.
    #[error("{at}: duplicate name {name:?} (first used at line {first_line})")]
    DuplicateName {
        /// Where the second use is.
        at: Location,
        /// The name.
        name: String,
        /// Line of the first use.
        first_line: usize,
    },
    /// An obstacle has both `rect` and `polygon`, or neither.
    #[error("{at}: give exactly one of rect or polygon ({got})")]
    ShapeChoice {
        /// Where.
        at: Location,
        /// What was given: `both` or `neither`.
        got: &'static str,
    },
    /// A polygon has fewer than 3 vertices.
    #[error("{at}: a polygon needs at least 3 vertices, got {count}")]
    TooFewVertices {
        /// Where.
        at: Location,
        /// How many were given.
        count: usize,
    },
    /// The file has more obstacles, places or vertices than the loader accepts.
    #[error("{at}: too many {what}: {count} (at most {max})")]
    TooMany {
        /// Where.
        at: Location,
        /// What, e.g. `vertices`.
        what: &'static str,
        /// How many were given.
        count: usize,
        /// The limit.
        max: usize,
    },
    /// A polygon has (numerically) zero area.
    #[error("{at}: zero area")]
    ZeroArea {
        /// Where.
        at: Location,
    },
    /// A polygon's boundary crosses or touches itself.
    #[error("{at}: self-intersecting: {detail}")]
    SelfIntersecting {
        /// Where.
        at: Location,
        /// Which edges or vertices.
        detail: String,
    },
    /// An obstacle vertex lies outside the map rectangle.
    #[error("{at}: vertex {vertex} ({x}, {y}) is outside the map [0, {width}] x [0, {height}]")]
    ObstacleOutsideMap {
        /// Where.
        at: Location,
        /// 1-based vertex number (a rect's corners are 1..4 from the top-left, clockwise).
        vertex: usize,
        /// The vertex x.
        x: f64,
        /// The vertex y.
        y: f64,
        /// The map width.
        width: f64,
        /// The map height.
        height: f64,
    },
    /// Two obstacles' interiors intersect (touching edges is allowed).
    #[error("{at}: overlaps obstacle {other:?} (line {other_line}) by {area:.1} units²")]
    Overlap {
        /// Where the later obstacle is.
        at: Location,
        /// The earlier obstacle.
        other: String,
        /// Line of the earlier obstacle.
        other_line: usize,
        /// Area of the intersection, map units².
        area: f64,
    },
    /// A place is not strictly inside the map rectangle.
    #[error("{at}: ({x}, {y}) is outside the map (0, {width}) x (0, {height})")]
    PlaceOutsideMap {
        /// Where.
        at: Location,
        /// The place x.
        x: f64,
        /// The place y.
        y: f64,
        /// The map width.
        width: f64,
        /// The map height.
        height: f64,
    },
    /// A place's position is inside (or on the boundary of) an obstacle.
    #[error("{at}: ({x}, {y}) is inside obstacle {obstacle:?}")]
    PlaceInObstacle {
        /// Where.
        at: Location,
        /// The place x.
        x: f64,
        /// The place y.
        y: f64,
        /// The obstacle.
        obstacle: String,
    },
}

impl MapError {
    /// Where the error is, for every variant but [`MapError::Read`].
    pub fn location(&self) -> Option<&Location> {
        match self {
            MapError::Read { .. } => None,
            MapError::Syntax { at, .. }
            | MapError::BadNumber { at, .. }
            | MapError::WrongLength { at, .. }
            | MapError::NotFinite { at, .. }
            | MapError::BadName { at, .. }
            | MapError::DuplicateName { at, .. }
            | MapError::ShapeChoice { at, .. }
            | MapError::TooFewVertices { at, .. }
            | MapError::TooMany { at, .. }
            | MapError::ZeroArea { at }
            | MapError::SelfIntersecting { at, .. }
            | MapError::ObstacleOutsideMap { at, .. }
            | MapError::Overlap { at, .. }
            | MapError::PlaceOutsideMap { at, .. }
            | MapError::PlaceInObstacle { at, .. } => Some(at),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Limits
// ---------------------------------------------------------------------------------------

/// Largest map extent accepted, map units (keeps every product of coordinates far from
/// overflow).
pub const MAX_EXTENT: f64 = 1e9;
/// Most obstacles a map may have.
pub const MAX_OBSTACLES: usize = 4096;
/// Most places a map may have.
pub const MAX_PLACES: usize = 4096;
/// Most vertices one polygon may have (validation is cubic in it at worst).
pub const MAX_VERTICES: usize = 256;
/// Longest name accepted for an obstacle or place.
pub const MAX_NAME_LEN: usize = 64;

// ---------------------------------------------------------------------------------------
// Raw file structs
// ---------------------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMap {
    name: Spanned<String>,
    width: Spanned<f64>,
    height: Spanned<f64>,
    units_per_meter: Spanned<f64>,
    #[serde(default)]
    obstacle: Vec<Spanned<RawObstacle>>,
    #[serde(default)]
    place: Vec<Spanned<RawPlace>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObstacle {
    name: Spanned<String>,
    kind: Spanned<ObstacleKind>,
    #[serde(default)]
    rect: Option<Spanned<Vec<f64>>>,
    #[serde(default)]
    polygon: Option<Spanned<Vec<Spanned<Vec<f64>>>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlace {
    name: Spanned<String>,
    kind: Spanned<PlaceKind>,
    pose: Spanned<Vec<f64>>,
}

/// The lists of a map file and how their items are named in messages.
const MAP_ITEMS: &[ItemRule] = &[
    ItemRule {
        list: "obstacle",
        label: "obstacle",
        name_key: "name",
        is_array: true,
    },
    ItemRule {
        list: "place",
        label: "place",
        name_key: "name",
        is_array: true,
    },
];

// ---------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------

fn validate(src: &Source<'_>, raw: RawMap) -> Result<Map, MapError> {
    let top = |span: Range<usize>, key: &str| src.at(span.start, None, Some(key));
    let name = raw.name.get_ref().clone();
    check_name(&name).map_err(|reason| MapError::BadName {
        at: top(raw.name.span(), "name"),
        name: name.clone(),
        reason,
    })?;
    let mut sizes = [0.0; 3];
    for (slot, (value, key)) in sizes.iter_mut().zip([
        (&raw.width, "width"),
        (&raw.height, "height"),
        (&raw.units_per_meter, "units_per_meter"),
    ]) {
        let v = *value.get_ref();
        if !(v > 0.0 && v <= MAX_EXTENT) {
            return Err(MapError::BadNumber {
                at: top(value.span(), key),
                expected: "a positive finite number (at most 1e9)",
                value: v,
            });
        }
        *slot = v;
    }
    let [width, height, units_per_meter] = sizes;
    if raw.obstacle.len() > MAX_OBSTACLES {
        let span = raw.obstacle[MAX_OBSTACLES].span();
        return Err(MapError::TooMany {
            at: src.at(span.start, None, Some("obstacle")),
            what: "obstacles",
            count: raw.obstacle.len(),
            max: MAX_OBSTACLES,
        });
    }
    if raw.place.len() > MAX_PLACES {
        let span = raw.place[MAX_PLACES].span();
        return Err(MapError::TooMany {
            at: src.at(span.start, None, Some("place")),
            what: "places",
            count: raw.place.len(),
            max: MAX_PLACES,
        });
    }

    // Names: obstacles and places share one namespace, since prompts and programs refer to
    // both by name.
    let mut seen: Vec<(String, usize)> = Vec::new();
    let mut claim = |label: &str, n: &Spanned<String>| -> Result<(), MapError> {
        let name = n.get_ref();
        let at = src.at(n.span().start, Some(item_label(label, name)), Some("name"));
        check_name(name).map_err(|reason| MapError::BadName {
            at: at.clone(),
            name: name.clone(),
            reason,
        })?;
        if let Some((_, first_line)) = seen.iter().find(|(s, _)| s == name) {
            return Err(MapError::DuplicateName {
                at,
                name: name.clone(),
                first_line: *first_line,
            });
        }
        seen.push((name.clone(), at.line));
        Ok(())
    };
    for o in &raw.obstacle {
        claim("obstacle", &o.get_ref().name)?;
    }
    for p in &raw.place {
        claim("place", &p.get_ref().name)?;
    }

    // Obstacles, each on its own.
    struct Checked {
        obstacle: Obstacle,
        at: Location,
        tris: Vec<[Point; 3]>,
        aabb: (Point, Point),
        area: f64,
    }
    let mut checked: Vec<Checked> = Vec::with_capacity(raw.obstacle.len());
    for o in &raw.obstacle {
        let o = o.get_ref();
        let label = item_label("obstacle", o.name.get_ref());
        let (polygon, at) = obstacle_polygon(src, o, &label, width, height)?;
        let area = poly::signed_area(&polygon).abs();
        let tris = poly::triangulate(&polygon);
        let aabb = poly::aabb(&polygon);
        checked.push(Checked {
            obstacle: Obstacle {
                name: o.name.get_ref().clone(),
                kind: *o.kind.get_ref(),
                polygon,
            },
            at,
            tris,
            aabb,
            area,
        });
    }

    // Obstacles against each other: interiors may not intersect.
    for j in 0..checked.len() {
        for i in 0..j {
            let (a, b) = (&checked[i], &checked[j]);
            if !poly::aabb_overlap(&a.aabb, &b.aabb) {
                continue;
            }
            let area = poly::overlap_area(&a.tris, &b.tris);
            let tol = 1e-6 * a.area.min(b.area).max(1e-6);
            if area > tol {
                return Err(MapError::Overlap {
                    at: b.at.clone(),
                    other: a.obstacle.name.clone(),
                    other_line: a.at.line,
                    area,
                });
            }
        }
    }
    let obstacles: Vec<Obstacle> = checked.into_iter().map(|c| c.obstacle).collect();

    // Places.
    let mut places = Vec::with_capacity(raw.place.len());
    for p in &raw.place {
        let p = p.get_ref();
        let label = item_label("place", p.name.get_ref());
        let at = src.at(p.pose.span().start, Some(label), Some("pose"));
        let v = p.pose.get_ref();
        if v.len() != 3 {
            return Err(MapError::WrongLength {
                at,
                expected: "[x, y, theta]",
                got: v.len(),
            });
        }
        if v.iter().any(|c| !c.is_finite()) {
            return Err(MapError::NotFinite {
                at,
                what: "pose".into(),
            });
        }
        let pose = Pose::new(v[0], v[1], normalize_deg(v[2]));
        let pt = pose.point();
        if !(pt.x > 0.0 && pt.x < width && pt.y > 0.0 && pt.y < height) {
            return Err(MapError::PlaceOutsideMap {
                at,
                x: pt.x,
                y: pt.y,
                width,
                height,
            });
        }
        if let Some(o) = obstacles.iter().find(|o| o.contains_point(&pt)) {
            return Err(MapError::PlaceInObstacle {
                at,
                x: pt.x,
                y: pt.y,
                obstacle: o.name.clone(),
            });
        }
        places.push(Place {
            name: p.name.get_ref().clone(),
            kind: *p.kind.get_ref(),
            pose,
        });
    }

    Ok(Map {
        name,
        width,
        height,
        units_per_meter,
        obstacles,
        places,
    })
}

/// The obstacle's polygon, checked on its own (shape given once, vertex count, finite,
/// inside the map, non-zero area, simple), and the location of its shape key.
fn obstacle_polygon(
    src: &Source<'_>,
    o: &RawObstacle,
    label: &str,
    width: f64,
    height: f64,
) -> Result<(Vec<Point>, Location), MapError> {
    let at_span =
        |span: Range<usize>, key: &str| src.at(span.start, Some(label.to_string()), Some(key));
    let (polygon, key, at) = match (&o.rect, &o.polygon) {
        (Some(_), Some(p)) => {
            return Err(MapError::ShapeChoice {
                at: at_span(p.span(), "polygon"),
                got: "both",
            })
        }
        (None, None) => {
            return Err(MapError::ShapeChoice {
                at: at_span(o.name.span(), "rect"),
                got: "neither",
            })
        }
        (Some(r), None) => {
            let at = at_span(r.span(), "rect");
            let v = r.get_ref();
            if v.len() != 4 {
                return Err(MapError::WrongLength {
                    at,
                    expected: "[x, y, w, h]",
                    got: v.len(),
                });
            }
            if let Some(i) = v.iter().position(|c| !c.is_finite()) {
                return Err(MapError::NotFinite {
                    at,
                    what: ["x", "y", "w", "h"][i].into(),
                });
            }
            let (x, y, w, h) = (v[0], v[1], v[2], v[3]);
            for value in [w, h] {
                if value.is_nan() || value <= 0.0 {
                    return Err(MapError::BadNumber {
                        at,
                        expected: "a positive rect size w and h",
                        value,
                    });
                }
            }
            let polygon = vec![
                Point::new(x, y),
                Point::new(x + w, y),
                Point::new(x + w, y + h),
                Point::new(x, y + h),
            ];
            (polygon, "rect", at)
        }
        (None, Some(p)) => {
            let at = at_span(p.span(), "polygon");
            let verts = p.get_ref();
            if verts.len() > MAX_VERTICES {
                return Err(MapError::TooMany {
                    at,
                    what: "vertices",
                    count: verts.len(),
                    max: MAX_VERTICES,
                });
            }
            if verts.len() < 3 {
                return Err(MapError::TooFewVertices {
                    at,
                    count: verts.len(),
                });
            }
            let mut polygon = Vec::with_capacity(verts.len());
            for (i, v) in verts.iter().enumerate() {
                let vat = at_span(v.span(), "polygon");
                let c = v.get_ref();
                if c.len() != 2 {
                    return Err(MapError::WrongLength {
                        at: vat,
                        expected: "a vertex [x, y]",
                        got: c.len(),
                    });
                }
                if c.iter().any(|c| !c.is_finite()) {
                    return Err(MapError::NotFinite {
                        at: vat,
                        what: format!("vertex {}", i + 1),
                    });
                }
                polygon.push(Point::new(c[0], c[1]));
            }
            (polygon, "polygon", at)
        }
    };
    // Inside the map first: it bounds every coordinate, so the area and crossing tests
    // below cannot overflow.
    for (i, v) in polygon.iter().enumerate() {
        if !(v.x >= 0.0 && v.x <= width && v.y >= 0.0 && v.y <= height) {
            let at = match (&o.polygon, key) {
                (Some(p), "polygon") => p
                    .get_ref()
                    .get(i)
                    .map(|s| at_span(s.span(), key))
                    .unwrap_or_else(|| at.clone()),
                _ => at.clone(),
            };
            return Err(MapError::ObstacleOutsideMap {
                at,
                vertex: i + 1,
                x: v.x,
                y: v.y,
                width,
                height,
            });
        }
    }
    // All vertices on one line: zero area (checked before simplicity, which would call the
    // same shape a fold-back).
    let (lo, hi) = poly::aabb(&polygon);
    let scale = (hi - lo).norm_squared();
    if poly::all_collinear(&polygon, 1e-12 * scale) {
        return Err(MapError::ZeroArea { at });
    }
    if let Some(detail) = poly::self_intersection(&polygon) {
        return Err(MapError::SelfIntersecting { at, detail });
    }
    // A simple polygon that is only a sliver.
    let area = poly::signed_area(&polygon).abs();
    if area.is_nan() || area <= 1e-12 * scale {
        return Err(MapError::ZeroArea { at });
    }
    Ok((polygon, at))
}

/// `Ok` when the name is acceptable, else why not.
fn check_name(name: &str) -> Result<(), &'static str> {
    if name.trim().is_empty() {
        Err("empty")
    } else if name.chars().count() > MAX_NAME_LEN {
        Err("longer than 64 characters")
    } else if name.chars().any(char::is_control) {
        Err("control characters")
    } else if name != name.trim() {
        Err("leading or trailing whitespace")
    } else {
        Ok(())
    }
}

/// `obstacle "island_2"`: how a list item is named in messages.
pub(crate) fn item_label(label: &str, name: &str) -> String {
    format!("{label} {name:?}")
}

// ---------------------------------------------------------------------------------------
// Source positions, shared with the fleet and scene loaders
// ---------------------------------------------------------------------------------------

/// One step of a path into a document: a key of a table/object or an index into a list.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Seg {
    /// A key.
    Key(String),
    /// A 0-based list index.
    Index(usize),
}

/// How a file's lists (or single objects) name their items in messages.
pub(crate) struct ItemRule {
    /// The top-level key holding the item(s).
    pub list: &'static str,
    /// What messages call one item, e.g. `peer`.
    pub label: &'static str,
    /// The key inside an item holding its name, e.g. `id`.
    pub name_key: &'static str,
    /// A list of items (else a single object).
    pub is_array: bool,
}

/// Turns a document path into the (item, key) pair of a [`Location`]. `name_of` looks up the
/// name of the item at a path prefix.
pub(crate) fn describe(
    path: &[Seg],
    rules: &[ItemRule],
    name_of: &dyn Fn(&[Seg], &str) -> Option<String>,
) -> (Option<String>, Option<String>) {
    let first_key = |rest: &[Seg]| {
        rest.iter().find_map(|s| match s {
            Seg::Key(k) => Some(k.clone()),
            Seg::Index(_) => None,
        })
    };
    if let Some(Seg::Key(k)) = path.first() {
        if let Some(rule) = rules.iter().find(|r| r.list == k) {
            if rule.is_array {
                if let Some(Seg::Index(i)) = path.get(1) {
                    let item = match name_of(&path[..2], rule.name_key) {
                        Some(n) => item_label(rule.label, &n),
                        None => format!("{} #{}", rule.label, i + 1),
                    };
                    return (Some(item), first_key(&path[2..]));
                }
                return (None, Some(k.clone()));
            }
            let item = match name_of(&path[..1], rule.name_key) {
                Some(n) => item_label(rule.label, &n),
                None => rule.label.to_string(),
            };
            return (Some(item), first_key(&path[1..]));
        }
    }
    let keys: Vec<&str> = path
        .iter()
        .map_while(|s| match s {
            Seg::Key(k) => Some(k.as_str()),
            Seg::Index(_) => None,
        })
        .collect();
    if keys.is_empty() {
        (None, None)
    } else {
        (None, Some(keys.join(".")))
    }
}

/// A source text and the name error messages give it.
pub(crate) struct Source<'a> {
    /// The file name (or label).
    pub file: &'a str,
    /// The whole text.
    pub text: &'a str,
}

impl<'a> Source<'a> {
    /// A source.
    pub fn new(file: &'a str, text: &'a str) -> Self {
        Source { file, text }
    }

    /// 1-based line of a byte offset (clamped to the text).
    pub fn line_of(&self, offset: usize) -> usize {
        let bytes = self.text.as_bytes();
        let end = offset.min(bytes.len());
        1 + bytes[..end].iter().filter(|b| **b == b'\n').count()
    }

    /// A location at a byte offset.
    pub fn at(&self, offset: usize, item: Option<String>, key: Option<&str>) -> Location {
        Location {
            file: self.file.into(),
            line: self.line_of(offset),
            item: item.map(String::into_boxed_str),
            key: key.map(Box::from),
        }
    }

    /// The location and message of a TOML parse or schema error.
    pub fn toml_error(&self, e: &toml::de::Error, rules: &[ItemRule]) -> (Location, String) {
        let message = e.message().trim().replace('\n', " ");
        let span = e.span().unwrap_or(0..0);
        let ticked = backticked(&message);
        let missing = message.starts_with("missing field");
        let mut item = None;
        let mut key = None;
        let mut found = false;
        if !span.is_empty() {
            if let Ok(root) = toml::de::DeTable::parse(self.text) {
                let root = root.get_ref();
                let mut path = Vec::new();
                if toml_search_table(root, span.start, &mut path) {
                    found = true;
                    let name_of = |prefix: &[Seg], name_key: &str| {
                        toml_lookup(root, prefix).and_then(|v| match v {
                            toml::de::DeValue::Table(t) => t
                                .iter()
                                .find(|(k, _)| k.get_ref() == name_key)
                                .and_then(|(_, v)| match v.get_ref() {
                                    toml::de::DeValue::String(s) => Some(s.to_string()),
                                    _ => None,
                                }),
                            _ => None,
                        })
                    };
                    (item, key) = describe(&path, rules, &name_of);
                }
            }
        }
        if missing {
            if let Some(field) = ticked.clone() {
                key = Some(match key {
                    Some(k) => format!("{k}.{field}"),
                    None => field,
                });
            }
        } else if !found {
            key = ticked.or_else(|| {
                let s = self.text.get(span.clone())?;
                let bare = !s.is_empty()
                    && s.chars()
                        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
                bare.then(|| s.to_string())
            });
        }
        let at = Location {
            file: self.file.into(),
            line: self.line_of(span.start),
            item: item.map(String::into_boxed_str),
            key: key.map(String::into_boxed_str),
        };
        (at, message)
    }
}

/// The field named in a serde message such as ``unknown field `foo`, expected ...`` or
/// ``missing field `foo` ``.
pub(crate) fn backticked(message: &str) -> Option<String> {
    let known = ["unknown field", "missing field", "duplicate field"];
    if !known.iter().any(|k| message.starts_with(k)) {
        return None;
    }
    let (_, rest) = message.split_once('`')?;
    let (name, _) = rest.split_once('`')?;
    Some(name.to_string())
}

fn span_has(span: Range<usize>, off: usize) -> bool {
    span.start <= off && off < span.end
}

/// Depth-first search for the deepest key or value whose span holds `off`. Children are
/// searched whatever their parent's span says, since a `[table]` or `[[array]]` value's span
/// is only its header.
fn toml_search_table(t: &toml::de::DeTable<'_>, off: usize, path: &mut Vec<Seg>) -> bool {
    for (k, v) in t.iter() {
        path.push(Seg::Key(k.get_ref().to_string()));
        if toml_search_value(v.get_ref(), off, path) {
            return true;
        }
        if span_has(k.span(), off) || span_has(v.span(), off) {
            return true;
        }
        path.pop();
    }
    false
}

fn toml_search_value(v: &toml::de::DeValue<'_>, off: usize, path: &mut Vec<Seg>) -> bool {
    match v {
        toml::de::DeValue::Table(t) => toml_search_table(t, off, path),
        toml::de::DeValue::Array(a) => {
            for (i, item) in a.iter().enumerate() {
                path.push(Seg::Index(i));
                if toml_search_value(item.get_ref(), off, path) || span_has(item.span(), off) {
                    return true;
                }
                path.pop();
            }
            false
        }
        _ => false,
    }
}

fn toml_lookup<'t, 'i>(
    root: &'t toml::de::DeTable<'i>,
    path: &[Seg],
) -> Option<&'t toml::de::DeValue<'i>> {
    let (first, rest) = path.split_first()?;
    let Seg::Key(k) = first else { return None };
    let mut cur = root
        .iter()
        .find(|(key, _)| key.get_ref() == k)
        .map(|(_, v)| v.get_ref())?;
    for seg in rest {
        cur = match (seg, cur) {
            (Seg::Key(k), toml::de::DeValue::Table(t)) => t
                .iter()
                .find(|(key, _)| key.get_ref() == k)
                .map(|(_, v)| v.get_ref())?,
            (Seg::Index(i), toml::de::DeValue::Array(a)) => a.get(*i).map(|v| v.get_ref())?,
            _ => return None,
        };
    }
    Some(cur)
}

// ---------------------------------------------------------------------------------------
// Polygon geometry used by validation (map frame, map units)
// ---------------------------------------------------------------------------------------

/// Plain polygon geometry for validating maps. Polygons are vertex lists in either winding;
/// all tests are closed (touching counts) unless said otherwise.
pub(crate) mod poly {
    use crate::geom::Point;

    /// Twice the signed area of triangle `o a b` (cross product of `a - o` and `b - o`).
    pub fn cross(o: &Point, a: &Point, b: &Point) -> f64 {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    }

    /// Shoelace signed area.
    pub fn signed_area(p: &[Point]) -> f64 {
        let n = p.len();
        let mut s = 0.0;
        for i in 0..n {
            let (a, b) = (p[i], p[(i + 1) % n]);
            s += a.x * b.y - b.x * a.y;
        }
        0.5 * s
    }

    /// True when every vertex lies on the line through the first vertex and the one
    /// farthest from it (within `tol` of twice the triangle area).
    pub fn all_collinear(p: &[Point], tol: f64) -> bool {
        let Some(a) = p.first() else { return true };
        let far = p
            .iter()
            .max_by(|u, v| (*u - a).norm_squared().total_cmp(&(*v - a).norm_squared()));
        let Some(b) = far else { return true };
        p.iter().all(|q| cross(a, b, q).abs() <= tol)
    }

    /// Bounding box (min, max).
    pub fn aabb(p: &[Point]) -> (Point, Point) {
        let mut lo = Point::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Point::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for v in p {
            lo.x = lo.x.min(v.x);
            lo.y = lo.y.min(v.y);
            hi.x = hi.x.max(v.x);
            hi.y = hi.y.max(v.y);
        }
        (lo, hi)
    }

    /// True when two boxes share interior area.
    pub fn aabb_overlap(a: &(Point, Point), b: &(Point, Point)) -> bool {
        a.0.x < b.1.x && b.0.x < a.1.x && a.0.y < b.1.y && b.0.y < a.1.y
    }

    fn sign(v: f64) -> i8 {
        if v > 0.0 {
            1
        } else if v < 0.0 {
            -1
        } else {
            0
        }
    }

    /// `p` lies on segment `a b`, given the three are collinear.
    fn within(a: &Point, b: &Point, p: &Point) -> bool {
        p.x >= a.x.min(b.x) && p.x <= a.x.max(b.x) && p.y >= a.y.min(b.y) && p.y <= a.y.max(b.y)
    }

    /// Closed segments `a b` and `c d` share at least one point.
    pub fn segments_intersect(a: &Point, b: &Point, c: &Point, d: &Point) -> bool {
        let d1 = sign(cross(a, b, c));
        let d2 = sign(cross(a, b, d));
        let d3 = sign(cross(c, d, a));
        let d4 = sign(cross(c, d, b));
        if d1 * d2 < 0 && d3 * d4 < 0 {
            return true;
        }
        (d1 == 0 && within(a, b, c))
            || (d2 == 0 && within(a, b, d))
            || (d3 == 0 && within(c, d, a))
            || (d4 == 0 && within(c, d, b))
    }

    /// Why the polygon is not simple (1-based vertex numbers), or `None` when it is.
    pub fn self_intersection(p: &[Point]) -> Option<String> {
        let n = p.len();
        for i in 0..n {
            if p[i] == p[(i + 1) % n] {
                return Some(format!(
                    "vertices {} and {} coincide",
                    i + 1,
                    (i + 1) % n + 1
                ));
            }
        }
        for i in 0..n {
            for j in (i + 1)..n {
                let (a, b) = (p[i], p[(i + 1) % n]);
                let (c, d) = (p[j], p[(j + 1) % n]);
                let adjacent = j == i + 1 || (i == 0 && j == n - 1);
                if adjacent {
                    // Shared vertex s, other ends u and w: a fold-back spike when collinear
                    // and pointing the same way from s.
                    let (s, u, w) = if j == i + 1 { (b, a, d) } else { (a, b, c) };
                    if cross(&s, &u, &w) == 0.0 && (u - s).dot(&(w - s)) > 0.0 {
                        return Some(format!(
                            "edges from vertex {} and from vertex {} fold back onto each other",
                            i + 1,
                            j + 1
                        ));
                    }
                } else if segments_intersect(&a, &b, &c, &d) {
                    return Some(format!(
                        "edge from vertex {} to {} crosses edge from vertex {} to {}",
                        i + 1,
                        (i + 1) % n + 1,
                        j + 1,
                        (j + 1) % n + 1
                    ));
                }
            }
        }
        None
    }

    /// Distance from `p` to segment `a b`.
    #[cfg(test)]
    pub fn point_segment_distance(p: &Point, a: &Point, b: &Point) -> f64 {
        let ab = b - a;
        let len2 = ab.norm_squared();
        let t = if len2 > 0.0 {
            ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p - (a + ab * t)).norm()
    }

    /// True when `p` is inside the polygon or on its boundary.
    pub fn contains_point(poly: &[Point], p: &Point) -> bool {
        let n = poly.len();
        if n == 0 {
            return false;
        }
        let mut inside = false;
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            if cross(&a, &b, p) == 0.0 && within(&a, &b, p) {
                return true;
            }
            if (a.y > p.y) != (b.y > p.y) {
                let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
                if p.x < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Ear-clipping triangulation of a simple polygon; every triangle has positive
    /// orientation. Always terminates; a degenerate input gives fewer triangles.
    pub fn triangulate(poly: &[Point]) -> Vec<[Point; 3]> {
        let mut idx: Vec<usize> = (0..poly.len()).collect();
        if signed_area(poly) < 0.0 {
            idx.reverse();
        }
        let mut tris = Vec::with_capacity(poly.len().saturating_sub(2));
        let mut guard = poly.len() * poly.len() + 8;
        while idx.len() > 3 && guard > 0 {
            guard -= 1;
            let m = idx.len();
            let corner = |k: usize| (idx[(k + m - 1) % m], idx[k], idx[(k + 1) % m]);
            let ear = (0..m).find(|&k| {
                let (ia, ib, ic) = corner(k);
                let (a, b, c) = (poly[ia], poly[ib], poly[ic]);
                cross(&a, &b, &c) > 0.0
                    && !idx.iter().any(|&q| {
                        q != ia && q != ib && q != ic && in_triangle(&poly[q], &a, &b, &c)
                    })
            });
            match ear {
                Some(k) => {
                    let (ia, ib, ic) = corner(k);
                    tris.push([poly[ia], poly[ib], poly[ic]]);
                    idx.remove(k);
                }
                None => {
                    // Only collinear corners left to cut: they carry no area.
                    let flat = (0..m).find(|&k| {
                        let (ia, ib, ic) = corner(k);
                        cross(&poly[ia], &poly[ib], &poly[ic]) == 0.0
                    });
                    match flat {
                        Some(k) => {
                            idx.remove(k);
                        }
                        None => break,
                    }
                }
            }
        }
        if idx.len() == 3 {
            let (a, b, c) = (poly[idx[0]], poly[idx[1]], poly[idx[2]]);
            if cross(&a, &b, &c) > 0.0 {
                tris.push([a, b, c]);
            }
        }
        tris
    }

    /// `p` inside or on the positively oriented triangle `a b c`.
    fn in_triangle(p: &Point, a: &Point, b: &Point, c: &Point) -> bool {
        cross(a, b, p) >= 0.0 && cross(b, c, p) >= 0.0 && cross(c, a, p) >= 0.0
    }

    /// Sutherland–Hodgman: the part of convex `subject` inside convex, positively oriented
    /// `clip`.
    pub fn clip_convex(subject: &[Point], clip: &[Point]) -> Vec<Point> {
        let mut out: Vec<Point> = subject.to_vec();
        let m = clip.len();
        for i in 0..m {
            if out.is_empty() {
                break;
            }
            let (a, b) = (clip[i], clip[(i + 1) % m]);
            let input = std::mem::take(&mut out);
            let k = input.len();
            for j in 0..k {
                let (p, q) = (input[j], input[(j + 1) % k]);
                let (sp, sq) = (cross(&a, &b, &p), cross(&a, &b, &q));
                if sp >= 0.0 {
                    out.push(p);
                }
                if (sp >= 0.0) != (sq >= 0.0) {
                    let t = sp / (sp - sq);
                    out.push(p + (q - p) * t);
                }
            }
        }
        out
    }

    /// Area shared by two triangulated polygons (each a set of interior-disjoint triangles).
    pub fn overlap_area(a: &[[Point; 3]], b: &[[Point; 3]]) -> f64 {
        let mut total = 0.0;
        for ta in a {
            let ba = aabb(ta);
            for tb in b {
                if !aabb_overlap(&ba, &aabb(tb)) {
                    continue;
                }
                let piece = clip_convex(ta, tb);
                if piece.len() >= 3 {
                    total += signed_area(&piece).abs();
                }
            }
        }
        total
    }

    /// Distance between two polygons' boundaries, or 0 when they intersect or one contains
    /// the other.
    #[cfg(test)]
    pub fn polygon_distance(a: &[Point], b: &[Point]) -> f64 {
        if a.iter().any(|p| contains_point(b, p)) || b.iter().any(|p| contains_point(a, p)) {
            return 0.0;
        }
        let mut best = f64::INFINITY;
        for i in 0..a.len() {
            let (p, q) = (a[i], a[(i + 1) % a.len()]);
            for j in 0..b.len() {
                let (r, s) = (b[j], b[(j + 1) % b.len()]);
                if segments_intersect(&p, &q, &r, &s) {
                    return 0.0;
                }
                best = best
                    .min(point_segment_distance(&p, &r, &s))
                    .min(point_segment_distance(&q, &r, &s))
                    .min(point_segment_distance(&r, &p, &q))
                    .min(point_segment_distance(&s, &p, &q));
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const HEAD: &str = "name = \"t\"\nwidth = 1000\nheight = 500\nunits_per_meter = 100\n";

    /// Loads `text` as file `m.toml` and returns the error and its message; panics if it
    /// loads.
    fn err_text(text: &str) -> (MapError, String) {
        match Map::from_toml_str(text, "m.toml") {
            Ok(_) => panic!("loaded:\n{text}"),
            Err(e) => {
                let m = e.to_string();
                (e, m)
            }
        }
    }

    /// Loads `HEAD` + `body` as file `maps/t.toml` and returns the error and its message.
    fn err(body: &str) -> (MapError, String) {
        let text = format!("{HEAD}{body}");
        match Map::from_toml_str(&text, "maps/t.toml") {
            Ok(_) => panic!("loaded:\n{text}"),
            Err(e) => {
                let m = e.to_string();
                (e, m)
            }
        }
    }

    fn assert_msg(m: &str, prefix: &str) {
        assert!(
            m.starts_with(prefix),
            "message\n  {m}\ndoes not start with\n  {prefix}"
        );
    }

    #[test]
    fn loads_and_normalises() {
        let map = Map::from_toml_str(
            &format!(
                "{HEAD}[[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [0, 0, 1000, 20]\n\
                 [[obstacle]]\nname = \"b\"\nkind = \"island\"\npolygon = [[100, 100], [200, 100], [150, 200]]\n\
                 [[place]]\nname = \"1\"\nkind = \"exit\"\npose = [500, 300, 270]\n"
            ),
            "x",
        )
        .unwrap();
        assert_eq!(map.obstacles.len(), 2);
        assert_eq!(map.obstacles[0].polygon.len(), 4);
        assert_eq!(map.obstacles[0].polygon[2], Point::new(1000.0, 20.0));
        assert_eq!(map.place("1").unwrap().pose, Pose::new(500.0, 300.0, -90.0));
        assert_eq!(map.place_kind("1"), Some(PlaceKind::Exit));
        assert!(map.obstacle_at(&Point::new(150.0, 150.0)).is_some());
        assert!(map.obstacle_at(&Point::new(150.0, 250.0)).is_none());
        assert!(map.contains_point(&Point::new(1.0, 1.0)));
        assert!(!map.contains_point(&Point::new(0.0, 1.0)));
        assert_eq!(map.obstacle("b").unwrap().area(), 5000.0);
    }

    #[test]
    fn design_example_loads() {
        // The map of DESIGN.md §12, verbatim.
        let map = Map::from_toml_str(
            r#"
name = "parking_lot"
width = 4000                 # map units
height = 3000
units_per_meter = 100
[[obstacle]]
name = "fence_north"
kind = "fence"
rect = [0, 0, 4000, 40]      # x, y (top-left corner), w, h
[[obstacle]]
name = "island_1"
kind = "curb"
polygon = [[900, 1200], [1500, 1200], [1500, 1300], [900, 1300]]
[[place]]
name = "1"
kind = "parking"             # parking | charging | exit
pose = [400, 300, 90]        # x, y, theta (degrees)
"#,
            "design.toml",
        )
        .unwrap();
        assert_eq!(map.obstacles.len(), 2);
        assert_eq!(map.places[0].pose, Pose::new(400.0, 300.0, 90.0));
    }

    #[test]
    fn too_many_vertices() {
        let verts: Vec<String> = (0..=MAX_VERTICES)
            .map(|i| {
                let a = i as f64 / (MAX_VERTICES + 1) as f64 * std::f64::consts::TAU;
                format!(
                    "[{:.3}, {:.3}]",
                    250.0 + 200.0 * a.cos(),
                    250.0 + 200.0 * a.sin()
                )
            })
            .collect();
        let (e, m) = err(&format!(
            "[[obstacle]]\nname = \"round\"\nkind = \"pillar\"\npolygon = [{}]\n",
            verts.join(", ")
        ));
        assert!(matches!(e, MapError::TooMany { .. }));
        assert_msg(
            &m,
            "maps/t.toml:8: obstacle \"round\": key polygon: too many vertices: 257 (at most 256)",
        );
    }

    #[test]
    fn touching_obstacles_are_allowed() {
        Map::from_toml_str(
            &format!(
                "{HEAD}[[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [0, 0, 100, 100]\n\
                 [[obstacle]]\nname = \"b\"\nkind = \"fence\"\nrect = [100, 0, 100, 100]\n\
                 [[obstacle]]\nname = \"c\"\nkind = \"fence\"\npolygon = [[0, 100], [200, 100], [100, 200]]\n\
                 [[obstacle]]\nname = \"d\"\nkind = \"fence\"\nrect = [200, 100, 50, 50]\n"
            ),
            "x",
        )
        .unwrap();
    }

    #[test]
    fn unknown_top_key() {
        let (e, m) = err("colour = 3\n");
        assert!(matches!(e, MapError::Syntax { .. }));
        assert_msg(&m, "maps/t.toml:5: key colour: unknown field `colour`");
    }

    #[test]
    fn unknown_obstacle_key() {
        let (_, m) =
            err("[[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [0, 0, 1, 1]\nheight = 3\n");
        assert_msg(
            &m,
            "maps/t.toml:9: obstacle \"a\": key height: unknown field `height`",
        );
    }

    #[test]
    fn missing_keys() {
        let (_, m) = err_text("name = \"t\"\nwidth = 3\n");
        assert_msg(&m, "m.toml:1: key height: missing field `height`");
        let (_, m) = err("[[place]]\nname = \"p\"\npose = [1, 1, 0]\n");
        assert_msg(
            &m,
            "maps/t.toml:5: place \"p\": key kind: missing field `kind`",
        );
    }

    #[test]
    fn bad_kind_and_type() {
        let (_, m) = err("[[obstacle]]\nname = \"a\"\nkind = \"tree\"\nrect = [0, 0, 1, 1]\n");
        assert_msg(
            &m,
            "maps/t.toml:7: obstacle \"a\": key kind: unknown variant `tree`",
        );
        let (_, m) = err_text("name = \"t\"\nwidth = \"wide\"\n");
        assert_msg(&m, "m.toml:2: key width: invalid type: string");
    }

    #[test]
    fn syntax_error_has_line() {
        let (_, m) = err("[[obstacle]\nname = \"a\"\n");
        assert_msg(&m, "maps/t.toml:5:");
        let (_, m) = err("width = 4\n");
        assert_msg(&m, "maps/t.toml:5: key width: duplicate key");
    }

    #[test]
    fn non_positive_sizes() {
        let (e, m) = err_text("name = \"t\"\nwidth = 10\nheight = -5\nunits_per_meter = 1\n");
        assert!(matches!(e, MapError::BadNumber { .. }));
        assert_msg(
            &m,
            "m.toml:3: key height: expected a positive finite number",
        );
        let (_, m) = err_text("name = \"t\"\nwidth = 10\nheight = 5\nunits_per_meter = nan\n");
        assert_msg(&m, "m.toml:4: key units_per_meter: expected a positive");
        let (_, m) = err("[[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [0, 0, 0, 1]\n");
        assert_msg(
            &m,
            "maps/t.toml:8: obstacle \"a\": key rect: expected a positive rect size",
        );
    }

    #[test]
    fn rect_shape_errors() {
        let (e, m) = err("[[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [0, 0, 1]\n");
        assert!(matches!(e, MapError::WrongLength { got: 3, .. }));
        assert_msg(
            &m,
            "maps/t.toml:8: obstacle \"a\": key rect: expected [x, y, w, h], got 3",
        );
        let (e, m) = err("[[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [0, inf, 1, 1]\n");
        assert!(matches!(e, MapError::NotFinite { .. }));
        assert_msg(
            &m,
            "maps/t.toml:8: obstacle \"a\": key rect: y is not finite",
        );
    }

    #[test]
    fn shape_choice() {
        let (e, m) = err(
            "[[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [0, 0, 1, 1]\npolygon = [[0, 0], [1, 0], [1, 1]]\n",
        );
        assert!(matches!(e, MapError::ShapeChoice { got: "both", .. }));
        assert_msg(&m, "maps/t.toml:9: obstacle \"a\": key polygon: give exactly one of rect or polygon (both)");
        let (_, m) = err("[[obstacle]]\nname = \"a\"\nkind = \"fence\"\n");
        assert_msg(&m, "maps/t.toml:6: obstacle \"a\": key rect: give exactly one of rect or polygon (neither)");
    }

    #[test]
    fn duplicate_names() {
        let (e, m) = err(
            "[[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [0, 0, 1, 1]\n\
             [[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [5, 5, 1, 1]\n",
        );
        assert!(matches!(e, MapError::DuplicateName { first_line: 6, .. }));
        assert_msg(
            &m,
            "maps/t.toml:10: obstacle \"a\": key name: duplicate name \"a\" (first used at line 6)",
        );
        // Places and obstacles share the namespace.
        let (_, m) = err(
            "[[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [0, 0, 1, 1]\n\
             [[place]]\nname = \"a\"\nkind = \"parking\"\npose = [50, 50, 0]\n",
        );
        assert_msg(&m, "maps/t.toml:10: place \"a\": key name: duplicate name");
        let (_, m) = err("[[place]]\nname = \"p\"\nkind = \"parking\"\npose = [50, 50, 0]\n[[place]]\nname = \"p\"\nkind = \"exit\"\npose = [60, 50, 0]\n");
        assert_msg(
            &m,
            "maps/t.toml:10: place \"p\": key name: duplicate name \"p\" (first used at line 6)",
        );
    }

    #[test]
    fn bad_names() {
        let (e, m) = err("[[place]]\nname = \" \"\nkind = \"parking\"\npose = [50, 50, 0]\n");
        assert!(matches!(
            e,
            MapError::BadName {
                reason: "empty",
                ..
            }
        ));
        assert_msg(
            &m,
            "maps/t.toml:6: place \" \": key name: bad name \" \": empty",
        );
        let (_, m) = err_text("name = \"\"\nwidth = 1\nheight = 1\nunits_per_meter = 1\n");
        assert_msg(&m, "m.toml:1: key name: bad name");
    }

    #[test]
    fn too_few_vertices() {
        let (e, m) =
            err("[[obstacle]]\nname = \"tri\"\nkind = \"curb\"\npolygon = [[0, 0], [1, 1]]\n");
        assert!(matches!(e, MapError::TooFewVertices { count: 2, .. }));
        assert_msg(&m, "maps/t.toml:8: obstacle \"tri\": key polygon: a polygon needs at least 3 vertices, got 2");
    }

    #[test]
    fn vertex_errors() {
        let (e, m) = err("[[obstacle]]\nname = \"v\"\nkind = \"curb\"\npolygon = [\n  [0, 0],\n  [10, 0, 3],\n  [5, 5],\n]\n");
        assert!(matches!(e, MapError::WrongLength { got: 3, .. }));
        assert_msg(
            &m,
            "maps/t.toml:10: obstacle \"v\": key polygon: expected a vertex [x, y], got 3",
        );
        let (e, m) = err("[[obstacle]]\nname = \"v\"\nkind = \"curb\"\npolygon = [\n  [0, 0],\n  [10, 0],\n  [5, nan],\n]\n");
        assert!(matches!(e, MapError::NotFinite { .. }));
        assert_msg(
            &m,
            "maps/t.toml:11: obstacle \"v\": key polygon: vertex 3 is not finite",
        );
    }

    #[test]
    fn zero_area() {
        let (e, m) = err("[[obstacle]]\nname = \"flat\"\nkind = \"curb\"\npolygon = [[0, 0], [10, 10], [20, 20]]\n");
        assert!(matches!(e, MapError::ZeroArea { .. }));
        assert_msg(
            &m,
            "maps/t.toml:8: obstacle \"flat\": key polygon: zero area",
        );
    }

    #[test]
    fn self_intersecting() {
        // A bow tie.
        let (e, m) = err(
            "[[obstacle]]\nname = \"island_2\"\nkind = \"island\"\npolygon = [[100, 100], [200, 200], [200, 100], [100, 200]]\n",
        );
        assert!(matches!(e, MapError::SelfIntersecting { .. }));
        assert_msg(
            &m,
            "maps/t.toml:8: obstacle \"island_2\": key polygon: self-intersecting",
        );
        // A spike folding back along itself.
        let (_, m) = err(
            "[[obstacle]]\nname = \"s\"\nkind = \"island\"\npolygon = [[100, 100], [200, 100], [200, 200], [200, 150]]\n",
        );
        assert_msg(
            &m,
            "maps/t.toml:8: obstacle \"s\": key polygon: self-intersecting",
        );
        // A repeated vertex.
        let (_, m) = err(
            "[[obstacle]]\nname = \"r\"\nkind = \"island\"\npolygon = [[100, 100], [200, 100], [200, 100], [150, 200]]\n",
        );
        assert_msg(&m, "maps/t.toml:8: obstacle \"r\": key polygon: self-intersecting: vertices 2 and 3 coincide");
        // A figure touching itself at a vertex.
        let (_, m) = err(
            "[[obstacle]]\nname = \"t\"\nkind = \"island\"\npolygon = [[0, 0], [100, 0], [50, 50], [100, 100], [0, 100], [50, 50]]\n",
        );
        assert_msg(
            &m,
            "maps/t.toml:8: obstacle \"t\": key polygon: self-intersecting",
        );
    }

    #[test]
    fn obstacle_outside_map() {
        let (e, m) = err("[[obstacle]]\nname = \"f\"\nkind = \"fence\"\nrect = [990, 0, 20, 10]\n");
        assert!(matches!(e, MapError::ObstacleOutsideMap { vertex: 2, .. }));
        assert_msg(
            &m,
            "maps/t.toml:8: obstacle \"f\": key rect: vertex 2 (1010, 0) is outside the map",
        );
        let (_, m) = err("[[obstacle]]\nname = \"p\"\nkind = \"fence\"\npolygon = [\n [0, 0],\n [10, 0],\n [10, -1e300],\n]\n");
        assert_msg(
            &m,
            "maps/t.toml:11: obstacle \"p\": key polygon: vertex 3 (10, -1",
        );
    }

    #[test]
    fn overlapping_obstacles() {
        let (e, m) = err(
            "[[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [0, 0, 100, 100]\n\
             [[obstacle]]\nname = \"car\"\nkind = \"parked_car\"\nrect = [90, 90, 100, 100]\n",
        );
        assert!(matches!(e, MapError::Overlap { .. }));
        assert_msg(
            &m,
            "maps/t.toml:12: obstacle \"car\": key rect: overlaps obstacle \"a\" (line 8) by 100.0",
        );
        // Containment is overlap too, and non-convex shapes are handled exactly.
        let (_, m) = err(
            "[[obstacle]]\nname = \"u\"\nkind = \"curb\"\npolygon = [[0, 0], [300, 0], [300, 300], [200, 300], [200, 100], [100, 100], [100, 300], [0, 300]]\n\
             [[obstacle]]\nname = \"in_notch\"\nkind = \"pillar\"\nrect = [100, 100, 100, 200]\n\
             [[obstacle]]\nname = \"inside\"\nkind = \"pillar\"\nrect = [10, 10, 20, 20]\n",
        );
        assert_msg(
            &m,
            "maps/t.toml:16: obstacle \"inside\": key rect: overlaps obstacle \"u\"",
        );
        // Identical shapes.
        let (_, m) = err(
            "[[obstacle]]\nname = \"a\"\nkind = \"fence\"\nrect = [0, 0, 100, 100]\n\
             [[obstacle]]\nname = \"b\"\nkind = \"fence\"\npolygon = [[100, 100], [0, 100], [0, 0], [100, 0]]\n",
        );
        assert_msg(&m, "maps/t.toml:12: obstacle \"b\": key polygon: overlaps obstacle \"a\" (line 8) by 10000.0");
    }

    #[test]
    fn place_errors() {
        let (e, m) = err("[[place]]\nname = \"p\"\nkind = \"parking\"\npose = [50, 50]\n");
        assert!(matches!(e, MapError::WrongLength { got: 2, .. }));
        assert_msg(
            &m,
            "maps/t.toml:8: place \"p\": key pose: expected [x, y, theta], got 2",
        );
        let (e, _) = err("[[place]]\nname = \"p\"\nkind = \"parking\"\npose = [50, 50, nan]\n");
        assert!(matches!(e, MapError::NotFinite { .. }));
        let (e, m) = err("[[place]]\nname = \"p\"\nkind = \"parking\"\npose = [1000, 50, 0]\n");
        assert!(matches!(e, MapError::PlaceOutsideMap { .. }));
        assert_msg(
            &m,
            "maps/t.toml:8: place \"p\": key pose: (1000, 50) is outside the map",
        );
        let (e, m) = err(
            "[[obstacle]]\nname = \"car_3\"\nkind = \"parked_car\"\nrect = [0, 0, 100, 100]\n\
             [[place]]\nname = \"p\"\nkind = \"parking\"\npose = [100, 50, 0]\n",
        );
        assert!(matches!(e, MapError::PlaceInObstacle { .. }));
        assert_msg(
            &m,
            "maps/t.toml:12: place \"p\": key pose: (100, 50) is inside obstacle \"car_3\"",
        );
    }

    #[test]
    fn read_error_names_file() {
        let e = Map::load("/nonexistent/dir/x.toml").unwrap_err();
        assert!(matches!(e, MapError::Read { .. }));
        assert!(e
            .to_string()
            .starts_with("/nonexistent/dir/x.toml: cannot read map"));
        assert!(e.location().is_none());
    }

    #[test]
    fn triangulation_covers_area() {
        let u: Vec<Point> = [
            [0., 0.],
            [300., 0.],
            [300., 300.],
            [200., 300.],
            [200., 100.],
            [100., 100.],
            [100., 300.],
            [0., 300.],
        ]
        .iter()
        .map(|[x, y]| Point::new(*x, *y))
        .collect();
        for poly in [u.clone(), u.iter().rev().copied().collect()] {
            let tris = poly::triangulate(&poly);
            let sum: f64 = tris.iter().map(|t| poly::signed_area(t)).sum();
            assert!((sum - 70000.0).abs() < 1e-6, "{sum}");
            assert!((poly::overlap_area(&tris, &tris) - 70000.0).abs() < 1e-6);
        }
    }

    // ---- The shipped parking lot (fleet_configs/maps/parking_lot.toml) -----------------

    use crate::geom::{Footprint, VehicleParams};

    fn lot() -> Map {
        Map::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../fleet_configs/maps/parking_lot.toml"
        ))
        .unwrap()
    }

    /// Smallest gap between the footprint at `pose` and any obstacle, and the name of it.
    fn obstacle_clearance(map: &Map, fp: &Footprint, pose: &Pose) -> (f64, String) {
        let corners = fp.corners(pose);
        map.obstacles
            .iter()
            .map(|o| (poly::polygon_distance(&corners, &o.polygon), o.name.clone()))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap()
    }

    /// Smallest gap between the footprint at `pose` and the map boundary (negative outside).
    fn boundary_clearance(map: &Map, fp: &Footprint, pose: &Pose) -> f64 {
        fp.corners(pose)
            .iter()
            .map(|c| c.x.min(map.width - c.x).min(c.y).min(map.height - c.y))
            .fold(f64::INFINITY, f64::min)
    }

    fn near(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-6
    }

    #[test]
    fn parking_lot_inventory() {
        let map = lot();
        assert_eq!(
            (map.width, map.height, map.units_per_meter),
            (4000.0, 3000.0, 100.0)
        );
        let names: Vec<&str> = map.places.iter().map(|p| p.name.as_str()).collect();
        let mut sorted = names.clone();
        sorted.sort();
        assert_eq!(
            sorted,
            ["1", "2", "3", "4", "5", "6", "7", "8", "9", "A", "B", "C"]
        );
        assert_eq!(map.place_kind("8"), Some(PlaceKind::Exit));
        let charging: Vec<&str> = map
            .places
            .iter()
            .filter(|p| p.kind == PlaceKind::Charging)
            .map(|p| p.name.as_str())
            .collect();
        assert_eq!(charging, ["B", "C"]);
        let count = |k: ObstacleKind| map.obstacles.iter().filter(|o| o.kind == k).count();
        assert_eq!(count(ObstacleKind::ParkedCar), 13);
        assert_eq!(count(ObstacleKind::Fence), 4);
        assert_eq!(count(ObstacleKind::Curb), 4);
        assert_eq!(count(ObstacleKind::Island), 2);
        for f in [
            "fence_north",
            "fence_south",
            "fence_west",
            "fence_east",
            "parked_car_3",
        ] {
            assert!(map.obstacle(f).is_some(), "{f}");
        }
        // 8 bays per row, 3 rows: 11 free parking/charging bays + 13 parked cars.
        assert_eq!(map.places.len() - 1 + count(ObstacleKind::ParkedCar), 24);
        // The exit gap: nothing on the east edge between y 2340 and 2970.
        for y in (2345..2970).step_by(5) {
            assert!(
                map.obstacle_at(&Point::new(3999.0, y as f64)).is_none(),
                "{y}"
            );
        }
        let exit = map.place("8").unwrap().pose;
        assert_eq!(exit, Pose::new(3700.0, 2655.0, 0.0));
    }

    #[test]
    fn parking_lot_places_are_clear() {
        let map = lot();
        let v = VehicleParams::default();
        assert_eq!((v.footprint.length, v.footprint.width), (450.0, 200.0));
        for p in &map.places {
            let (gap, what) = obstacle_clearance(&map, &v.footprint, &p.pose);
            assert!(
                gap >= v.safety_margin,
                "place {}: {gap} from {what}",
                p.name
            );
            let b = boundary_clearance(&map, &v.footprint, &p.pose);
            assert!(
                b >= v.safety_margin,
                "place {}: {b} from the boundary",
                p.name
            );
        }
        // Hand-computed: spot 1 (880, 310, -90) spans x 780..980, y 85..535. The north fence
        // ends at y 30 (gap 55), curb_north_west at x 720 (gap 60), parked_car_1 starts at
        // x 1100 (gap 120).
        let one = map.place("1").unwrap().pose;
        assert_eq!(one, Pose::new(880.0, 310.0, -90.0));
        let corners = v.footprint.corners(&one);
        let gap =
            |name: &str| poly::polygon_distance(&corners, &map.obstacle(name).unwrap().polygon);
        assert!(near(gap("fence_north"), 55.0));
        assert!(near(gap("curb_north_west"), 60.0));
        assert!(near(gap("parked_car_1"), 120.0));
        assert!(near(obstacle_clearance(&map, &v.footprint, &one).0, 55.0));
        // Spot 5 (1200, 1500, 90), y 1275..1725: parked_car_10 behind it across the
        // back-to-back rows starts at y 1835 (gap 110); neighbours at 120.
        let five = map.place("5").unwrap().pose;
        let corners = v.footprint.corners(&five);
        let gap =
            |name: &str| poly::polygon_distance(&corners, &map.obstacle(name).unwrap().polygon);
        assert!(near(gap("parked_car_10"), 110.0));
        assert!(near(gap("parked_car_5"), 120.0));
        assert!(near(gap("parked_car_6"), 120.0));
        // Spot 7 (3120, 1500, 90), x 3020..3220: curb_middle_east at 3280 (gap 60).
        let seven = map.place("7").unwrap().pose;
        let corners = v.footprint.corners(&seven);
        assert!(near(
            poly::polygon_distance(&corners, &map.obstacle("curb_middle_east").unwrap().polygon),
            60.0
        ));
        // The exit (3700, 2655, 0) spans x 3475..3925: 75 from the east edge of the map,
        // y 2555..2755: 215 from fence_east (ends at 2340) and from fence_south (2970).
        assert!(near(
            boundary_clearance(&map, &v.footprint, &map.place("8").unwrap().pose),
            75.0
        ));
        assert!(near(
            obstacle_clearance(&map, &v.footprint, &map.place("8").unwrap().pose).0,
            215.0
        ));
    }

    /// The aisle-mouth pose of a bay: on the aisle's centre line in line with the bay, i.e.
    /// half a bay depth (280) plus half an aisle (315) behind the place's pose.
    fn mouth(p: &Place) -> Pose {
        let (s, c) = p.pose.theta.to_radians().sin_cos();
        Pose::new(p.pose.x - 595.0 * c, p.pose.y - 595.0 * s, p.pose.theta)
    }

    #[test]
    fn parking_lot_spin_at_every_mouth() {
        let map = lot();
        let v = VehicleParams::default();
        let r = v.footprint.circumradius();
        assert!((r - 246.22).abs() < 0.01, "{r}");
        for p in &map.places {
            let m = if p.kind == PlaceKind::Exit {
                p.pose
            } else {
                mouth(p)
            };
            // Mouths are on the aisle centre lines y = 905 (north aisle) and y = 2655 (south).
            if p.kind != PlaceKind::Exit {
                assert!(near(m.y, 905.0) || near(m.y, 2655.0), "{}: {m:?}", p.name);
                assert!(near(m.x, p.pose.x));
            }
            // The spin circle plus the margin is clear of everything ...
            for o in &map.obstacles {
                let d = o
                    .polygon
                    .iter()
                    .zip(o.polygon.iter().cycle().skip(1))
                    .map(|(a, b)| poly::point_segment_distance(&m.point(), a, b))
                    .fold(f64::INFINITY, f64::min);
                assert!(!o.contains_point(&m.point()));
                assert!(
                    d >= r + v.safety_margin,
                    "{}: mouth {d} from {}",
                    p.name,
                    o.name
                );
            }
            // ... and so is the footprint at every heading (5 degree steps).
            for k in 0..72 {
                let pose = Pose::new(m.x, m.y, k as f64 * 5.0);
                let (gap, what) = obstacle_clearance(&map, &v.footprint, &pose);
                assert!(
                    gap >= v.safety_margin,
                    "{} at {pose:?}: {gap} from {what}",
                    p.name
                );
                assert!(boundary_clearance(&map, &v.footprint, &pose) >= v.safety_margin);
            }
        }
        // Hand-computed: the mouth of spot 1 is (880, 905); the nearest obstacle corner is
        // curb_north_west's (720, 590), sqrt(160^2 + 315^2) = 353.3 away, > 246.2 + 30.
        let one = mouth(map.place("1").unwrap());
        assert_eq!((one.x, one.y), (880.0, 905.0));
    }

    #[test]
    fn parking_lot_aisles_let_two_cars_pass() {
        let map = lot();
        let v = VehicleParams::default();
        // Side by side, 130 either side of the centre line: footprints 60 apart (separation).
        let half = (v.footprint.width + v.separation) / 2.0;
        let check = |a: Pose, b: Pose| {
            for pose in [a, b] {
                let (gap, what) = obstacle_clearance(&map, &v.footprint, &pose);
                assert!(gap >= v.safety_margin, "{pose:?}: {gap} from {what}");
                assert!(boundary_clearance(&map, &v.footprint, &pose) >= v.safety_margin);
            }
            let gap = poly::polygon_distance(&v.footprint.corners(&a), &v.footprint.corners(&b));
            assert!(gap >= v.separation - 1e-9);
        };
        for x in (400..=3600).step_by(50) {
            let x = x as f64;
            // North aisle (y 590..1220) and south aisle (y 2340..2970), head-on.
            check(
                Pose::new(x, 905.0 - half, 0.0),
                Pose::new(x, 905.0 + half, 180.0),
            );
            check(
                Pose::new(x, 2655.0 - half, 0.0),
                Pose::new(x, 2655.0 + half, 180.0),
            );
        }
        for y in (1220..=2340).step_by(50) {
            let y = y as f64;
            // West (x 30..680) and east (x 3320..3970) cross aisles.
            check(
                Pose::new(355.0 - half, y, 90.0),
                Pose::new(355.0 + half, y, -90.0),
            );
            check(
                Pose::new(3645.0 - half, y, 90.0),
                Pose::new(3645.0 + half, y, -90.0),
            );
        }
    }

    proptest! {
        #[test]
        fn garbage_never_panics(text in "\\PC{0,400}") {
            let _ = Map::from_toml_str(&text, "g.toml");
        }

        #[test]
        fn toml_like_garbage_never_panics(lines in proptest::collection::vec(prop_oneof![
            Just("name = \"t\"".to_string()),
            Just("width = 1000".to_string()),
            Just("height = 500".to_string()),
            Just("units_per_meter = 100".to_string()),
            Just("[[obstacle]]".to_string()),
            Just("[[place]]".to_string()),
            Just("kind = \"fence\"".to_string()),
            Just("kind = \"parking\"".to_string()),
            "name = \"[a-c]\"",
            "rect = \\[(-?[0-9]{1,4}, ){0,4}(nan|inf|[0-9]{1,4})?\\]",
            "polygon = \\[(\\[-?[0-9]{1,4}, -?[0-9]{1,4}\\], ){0,6}\\]",
            "pose = \\[(-?[0-9]{1,4}(\\.[0-9])?, ){0,3}\\]",
            "[a-z_]{1,8} = [0-9\"\\[\\]{}a-z]{0,8}",
        ], 0..24)) {
            let text = lines.join("\n");
            if let Err(e) = Map::from_toml_str(&text, "g.toml") {
                let m = e.to_string();
                prop_assert!(m.starts_with("g.toml:"), "{}", m);
            }
        }
    }
}
