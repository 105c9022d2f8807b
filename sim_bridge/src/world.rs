//! Worlds: static geometry (walls, boxes, circles, polygons), seeded random obstacles and
//! ROS map_server occupancy maps, loaded from TOML files under `config/worlds/`.
//!
//! File format (all lengths in metres, angles in radians, see `config/worlds/README.md`):
//! ```toml
//! name = "rooms_a"
//! size = [8.0, 6.0]            # outer walls around [0, w] x [0, h] (omit with a map)
//! wall_thickness = 0.1         # optional, default 0.1
//! [[wall]]    from = [4.0, 0.0], to = [4.0, 2.5], thickness = 0.1   # thickness optional
//! [[box]]     center = [2.0, 2.0], size = [0.5, 0.8], yaw = 0.3      # yaw optional
//! [[circle]]  center = [5.0, 1.0], radius = 0.2
//! [[polygon]] points = [[1, 1], [2, 1], [1.5, 2]]
//! [[random]]  kind = "chair", count = 6, region = [[0.5, 0.5], [7.5, 5.5]]  # region optional
//! time_limit_s = 100.0         # optional (top level): this world's episode time limit
//! progress_window_s = 0.0      # optional (top level): no-progress ending window; 0 = none (BARN: time limit only)
//! episode_salt = 202           # optional (top level): mixed into the episode seeds (see below)
//! [map]       yaml = "maps/office.yaml"   # relative to the world file
//! [[task]]    start = [0.5, 1.0, 0.0], goal = [7.5, 1.0, 0.0]   # optional fixed episodes
//! ```
//! Random obstacles are re-drawn for every layout seed ([`WorldSpec::instantiate`]), so a
//! seed fixes the layout bit for bit. The episode stream depends on (seed, index) only, not on
//! the world, so two worlds whose random obstacles cover the same region draw the same
//! obstacles for the same seed; a tune look-alike of a test world sets `episode_salt` so that
//! no seed gives it the test world's layouts, starts or goals. Generated worlds of one size
//! (BARN-like) likewise draw the same random starts and goals; `--distinct-world-episodes`
//! (`EpisodeConfig::world_salted`) mixes each world's name in.
//!
//! **Tasks.** A world may list fixed `[[task]]`s, each a start and a goal pose `[x, y, θ]`.
//! Both are validated when the file is read: finite, inside the bounds and collision-free for
//! the burger with the spawn clearance ([`TASK_CLEARANCE`] = footprint 0.105 m + 0.25 m) against
//! the static geometry; random obstacles are then never placed within that clearance of a
//! task's start or goal. Episode k of such a world runs task k mod N (see `Sim::reset`).

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use crate::geometry::{Circle, Polygon, Segment, Vec2};
use crate::robot::BURGER_RADIUS;

/// Clearance a random start or goal keeps from obstacles beyond the footprint (m).
pub const SPAWN_CLEARANCE: f64 = 0.25;

/// Clearance a task's start and goal need from every obstacle: the burger's footprint plus
/// the spawn clearance random episodes keep (m).
pub const TASK_CLEARANCE: f64 = BURGER_RADIUS + SPAWN_CLEARANCE;

/// Errors from loading a world file or a map.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("cannot read world file {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("world file {path} is not valid: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("world file {path}: field `{field}` is invalid: {message}")]
    Invalid { path: PathBuf, field: String, message: String },
    #[error(transparent)]
    Map(#[from] MapError),
    #[error("world {name:?} not found in {dir} (known: {known})")]
    NotFound { name: String, dir: PathBuf, known: String },
    #[error("no worlds folder: none beside the binary (config/worlds of a checkout or install) and E2ENAV_WORLDS is not set; pass --worlds-dir")]
    NoWorldsDir,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWorld {
    name: String,
    #[serde(default)]
    description: String,
    size: Option<[f64; 2]>,
    wall_thickness: Option<f64>,
    #[serde(default)]
    wall: Vec<RawWall>,
    #[serde(default, rename = "box")]
    boxes: Vec<RawBox>,
    #[serde(default)]
    circle: Vec<RawCircle>,
    #[serde(default)]
    polygon: Vec<RawPolygon>,
    #[serde(default)]
    random: Vec<RawRandom>,
    map: Option<RawMap>,
    #[serde(default)]
    task: Vec<RawTask>,
    time_limit_s: Option<f64>,
    progress_window_s: Option<f64>,
    episode_salt: Option<u64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTask {
    start: [f64; 3],
    goal: [f64; 3],
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWall {
    from: [f64; 2],
    to: [f64; 2],
    thickness: Option<f64>,
}
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    center: [f64; 2],
    size: [f64; 2],
    #[serde(default)]
    yaw: f64,
}
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCircle {
    center: [f64; 2],
    radius: f64,
}
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPolygon {
    points: Vec<[f64; 2]>,
}
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRandom {
    kind: String,
    count: usize,
    region: Option<[[f64; 2]; 2]>,
}
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMap {
    yaml: PathBuf,
}

/// Kinds of randomly placed obstacles, sized like the furniture the thesis's worlds had.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RandomKind {
    /// 0.45 × 0.45 m box.
    Chair,
    /// 0.8 × 1.2 m box.
    Table,
    /// Circle of radius 0.2 m.
    Person,
    /// Box with sides 0.2–0.6 m.
    Crate,
    /// Circle of radius 0.05–0.15 m (posts, bins).
    Post,
}

impl RandomKind {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "chair" => Self::Chair,
            "table" => Self::Table,
            "person" => Self::Person,
            "crate" | "box" => Self::Crate,
            "post" | "circle" => Self::Post,
            _ => return None,
        })
    }
}

/// A fixed episode: start (at rest) and goal poses `[x, y, θ]` in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Task {
    pub start: [f64; 3],
    pub goal: [f64; 3],
}

#[derive(Debug, Clone)]
pub struct RandomSpec {
    pub kind: RandomKind,
    pub count: usize,
    pub region: (Vec2, Vec2),
}

/// A validated world description; [`WorldSpec::instantiate`] turns it into a [`World`].
#[derive(Debug, Clone)]
pub struct WorldSpec {
    pub name: String,
    pub description: String,
    pub bounds: (Vec2, Vec2),
    pub polygons: Vec<Polygon>,
    pub circles: Vec<Circle>,
    pub random: Vec<RandomSpec>,
    pub map: Option<OccupancyGrid>,
    /// Fixed episodes (`[[task]]`); empty: random starts and goals.
    pub tasks: Vec<Task>,
    /// This world's episode time limit (s), if it sets one.
    pub time_limit_s: Option<f64>,
    /// This world's no-progress window (s), if it sets one; 0 = episodes end only by success,
    /// collision or the time limit (BARN's protocol).
    pub progress_window_s: Option<f64>,
    /// Mixed into every episode seed when set (`episode_salt`), so this world's episodes differ
    /// from those of a world with the same random-obstacle region under the same seed.
    pub episode_salt: Option<u64>,
}

/// A ROS map_server occupancy grid (the one loader and writer, in the planning crate).
pub use e2enav_planning::map_server::{MapError, OccupancyGrid};

impl WorldSpec {
    /// Load and validate a world file.
    pub fn load(path: &Path) -> Result<Self, WorldError> {
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Read { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    /// Parse world TOML; `path` names the file in errors and anchors relative map paths.
    pub fn parse(text: &str, path: &Path) -> Result<Self, WorldError> {
        let raw: RawWorld = toml::from_str(text).map_err(|e| WorldError::Parse { path: path.to_path_buf(), message: e.to_string() })?;
        let invalid = |field: &str, message: String| WorldError::Invalid { path: path.to_path_buf(), field: field.to_string(), message };
        let finite2 = |v: [f64; 2]| v.iter().all(|x| x.is_finite());
        let v2 = |v: [f64; 2]| Vec2::new(v[0], v[1]);

        let map = match &raw.map {
            Some(m) => Some(OccupancyGrid::load(&path.parent().unwrap_or(Path::new(".")).join(&m.yaml))?),
            None => None,
        };
        let thickness = raw.wall_thickness.unwrap_or(0.1);
        if !(thickness.is_finite() && thickness > 0.0 && thickness < 2.0) {
            return Err(invalid("wall_thickness", format!("expected a thickness in (0, 2) m, got {thickness}")));
        }
        let mut polygons = Vec::new();
        let bounds = match (raw.size, &map) {
            (Some(s), _) => {
                if !(finite2(s) && s[0] >= 1.0 && s[1] >= 1.0 && s[0] <= 200.0 && s[1] <= 200.0) {
                    return Err(invalid("size", format!("expected [width, height] in [1, 200] m, got {s:?}")));
                }
                let (w, h) = (s[0], s[1]);
                let c = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)];
                for i in 0..4 {
                    let (a, b) = (c[i], c[(i + 1) % 4]);
                    polygons.push(Polygon::thick_segment(Vec2::new(a.0, a.1), Vec2::new(b.0, b.1), thickness));
                }
                (Vec2::zeros(), Vec2::new(w, h))
            }
            (None, Some(m)) => m.bounds(),
            (None, None) => return Err(invalid("size", "a world needs `size` or a `[map]`".into())),
        };
        for (i, w) in raw.wall.iter().enumerate() {
            let t = w.thickness.unwrap_or(thickness);
            if !(finite2(w.from) && finite2(w.to)) || (v2(w.from) - v2(w.to)).norm() < 1e-6 || !(t > 0.0 && t.is_finite()) {
                return Err(invalid(&format!("wall[{i}]"), format!("expected distinct finite end points and thickness > 0, got from {:?} to {:?} thickness {t}", w.from, w.to)));
            }
            polygons.push(Polygon::thick_segment(v2(w.from), v2(w.to), t));
        }
        for (i, b) in raw.boxes.iter().enumerate() {
            if !(finite2(b.center) && finite2(b.size) && b.size[0] > 0.0 && b.size[1] > 0.0 && b.yaw.is_finite()) {
                return Err(invalid(&format!("box[{i}]"), format!("expected finite center, size > 0 and yaw, got center {:?} size {:?} yaw {}", b.center, b.size, b.yaw)));
            }
            polygons.push(Polygon::rectangle(v2(b.center), v2(b.size), b.yaw));
        }
        let mut circles = Vec::new();
        for (i, c) in raw.circle.iter().enumerate() {
            if !(finite2(c.center) && c.radius.is_finite() && c.radius > 0.0) {
                return Err(invalid(&format!("circle[{i}]"), format!("expected finite center and radius > 0, got center {:?} radius {}", c.center, c.radius)));
            }
            circles.push(Circle { c: v2(c.center), r: c.radius });
        }
        for (i, p) in raw.polygon.iter().enumerate() {
            let poly = Polygon { points: p.points.iter().map(|&q| v2(q)).collect() };
            if p.points.len() < 3 || !p.points.iter().all(|&q| finite2(q)) || poly.signed_area2().abs() < 1e-9 {
                return Err(invalid(&format!("polygon[{i}]"), format!("expected ≥ 3 finite points enclosing a non-zero area, got {:?}", p.points)));
            }
            polygons.push(poly);
        }
        let mut random = Vec::new();
        for (i, r) in raw.random.iter().enumerate() {
            let kind = RandomKind::parse(&r.kind).ok_or_else(|| invalid(&format!("random[{i}].kind"), format!("expected one of chair, table, person, crate, post; got {:?}", r.kind)))?;
            if r.count > 200 {
                return Err(invalid(&format!("random[{i}].count"), format!("expected at most 200, got {}", r.count)));
            }
            let region = match r.region {
                Some([a, b]) => {
                    if !(finite2(a) && finite2(b) && b[0] > a[0] && b[1] > a[1]) {
                        return Err(invalid(&format!("random[{i}].region"), format!("expected [[xmin, ymin], [xmax, ymax]] with max > min, got {:?}", [a, b])));
                    }
                    (v2(a), v2(b))
                }
                None => bounds,
            };
            random.push(RandomSpec { kind, count: r.count, region });
        }
        if let Some(t) = raw.time_limit_s {
            if !(t.is_finite() && t > 1.0 && t <= 3600.0) {
                return Err(invalid("time_limit_s", format!("expected a time limit in (1, 3600] s, got {t}")));
            }
        }
        if let Some(t) = raw.progress_window_s {
            if !(t == 0.0 || (t.is_finite() && t > 1.0 && t <= 3600.0)) {
                return Err(invalid("progress_window_s", format!("expected 0 (no no-progress ending) or a window in (1, 3600] s, got {t}")));
            }
        }
        let mut tasks = Vec::with_capacity(raw.task.len());
        if !raw.task.is_empty() {
            // Checked against the static geometry; random obstacles keep clear of tasks.
            let world = World::from_parts(raw.name.clone(), bounds, polygons.clone(), circles.clone(), map.clone());
            for (i, t) in raw.task.iter().enumerate() {
                for (what, pose) in [("start", t.start), ("goal", t.goal)] {
                    let field = format!("task[{i}].{what}");
                    if !pose.iter().all(|v| v.is_finite()) {
                        return Err(invalid(&field, format!("expected a finite pose [x, y, theta], got {pose:?}")));
                    }
                    let p = Vec2::new(pose[0], pose[1]);
                    if !world.in_bounds(p) {
                        return Err(invalid(&field, format!("expected a point inside the world bounds [{}, {}] × [{}, {}], got {pose:?}", bounds.0.x, bounds.1.x, bounds.0.y, bounds.1.y)));
                    }
                    let c = world.clearance(p);
                    if c < TASK_CLEARANCE {
                        return Err(invalid(&field, format!("expected a collision-free pose at least {TASK_CLEARANCE:.3} m from every obstacle (footprint {BURGER_RADIUS} m + spawn clearance {SPAWN_CLEARANCE} m), got {pose:?} at {c:.3} m")));
                    }
                }
                tasks.push(Task { start: t.start, goal: t.goal });
            }
        }
        Ok(Self { name: raw.name, description: raw.description, bounds, polygons, circles, random, map, tasks, time_limit_s: raw.time_limit_s, progress_window_s: raw.progress_window_s, episode_salt: raw.episode_salt })
    }

    /// The world rasterised as a map_server map (the simulation's stand-in for a building's
    /// map): its static geometry only, since random obstacles are re-drawn per episode and a
    /// map does not know them. A cell is occupied where an obstacle comes within half a cell
    /// of its centre, so every obstacle at least one cell wide keeps a cell.
    pub fn export_map(&self, resolution: f64) -> OccupancyGrid {
        let world = World::from_parts(self.name.clone(), self.bounds, self.polygons.clone(), self.circles.clone(), self.map.clone());
        let reach = 0.5 * resolution - 1e-9;
        OccupancyGrid::rasterise(self.bounds.0, self.bounds.1, resolution, |p| world.clearance_capped(p, resolution) < reach)
    }

    /// The seed of this world's episode stream for a run seed: the seed itself, or mixed with
    /// the world's `episode_salt`.
    pub fn stream_seed(&self, seed: u64) -> u64 {
        match self.episode_salt {
            Some(salt) => crate::sim::mix(seed ^ 0x5A17, salt),
            None => seed,
        }
    }

    /// Build the concrete world for a layout seed: static geometry plus freshly drawn
    /// random obstacles (placed so they do not overlap each other).
    pub fn instantiate(&self, layout_seed: u64) -> World {
        let mut rng = ChaCha8Rng::seed_from_u64(layout_seed);
        let mut world = World::from_parts(self.name.clone(), self.bounds, self.polygons.clone(), self.circles.clone(), self.map.clone());
        for spec in &self.random {
            for _ in 0..spec.count {
                for _attempt in 0..50 {
                    let p = Vec2::new(rng.random_range(spec.region.0.x..spec.region.1.x), rng.random_range(spec.region.0.y..spec.region.1.y));
                    let yaw = rng.random_range(0.0..std::f64::consts::PI);
                    let (poly, circle, extent) = match spec.kind {
                        RandomKind::Chair => (Some(Polygon::rectangle(p, Vec2::new(0.45, 0.45), yaw)), None, 0.32),
                        RandomKind::Table => (Some(Polygon::rectangle(p, Vec2::new(0.8, 1.2), yaw)), None, 0.73),
                        RandomKind::Crate => {
                            let s = Vec2::new(rng.random_range(0.2..0.6), rng.random_range(0.2..0.6));
                            (Some(Polygon::rectangle(p, s, yaw)), None, s.norm() / 2.0)
                        }
                        RandomKind::Person => (None, Some(Circle { c: p, r: 0.2 }), 0.2),
                        RandomKind::Post => {
                            let r = rng.random_range(0.05..0.15);
                            (None, Some(Circle { c: p, r }), r)
                        }
                    };
                    // Keep a robot-sized gap to everything already there, so clutter stays passable.
                    if world.clearance(p) < extent + 0.35 {
                        continue;
                    }
                    // Never on a task's start or goal (no draws: worlds without tasks are unchanged).
                    if self.tasks.iter().any(|t| [t.start, t.goal].iter().any(|q| (Vec2::new(q[0], q[1]) - p).norm() < extent + TASK_CLEARANCE)) {
                        continue;
                    }
                    if let Some(poly) = poly {
                        world.add_polygon(poly);
                    }
                    if let Some(c) = circle {
                        world.add_circle(c);
                    }
                    break;
                }
            }
        }
        world
    }
}

/// A concrete world: everything the lidar can see and the robot can hit.
#[derive(Debug, Clone)]
pub struct World {
    pub name: String,
    pub bounds: (Vec2, Vec2),
    pub polygons: Vec<Polygon>,
    pub circles: Vec<Circle>,
    segments: Vec<Segment>,
    pub map: Option<OccupancyGrid>,
}

impl World {
    pub fn from_parts(name: String, bounds: (Vec2, Vec2), polygons: Vec<Polygon>, circles: Vec<Circle>, map: Option<OccupancyGrid>) -> Self {
        let segments = polygons.iter().flat_map(|p| p.edges().collect::<Vec<_>>()).collect();
        Self { name, bounds, polygons, circles, segments, map }
    }

    pub fn add_polygon(&mut self, p: Polygon) {
        self.segments.extend(p.edges());
        self.polygons.push(p);
    }

    pub fn add_circle(&mut self, c: Circle) {
        self.circles.push(c);
    }

    /// Distance along a unit ray to the first surface, if within `max`.
    pub fn ray_cast(&self, origin: Vec2, dir: Vec2, max: f64) -> Option<f64> {
        let mut best = f64::INFINITY;
        for s in &self.segments {
            if let Some(t) = s.ray_hit(origin, dir) {
                best = best.min(t);
            }
        }
        for c in &self.circles {
            if let Some(t) = c.ray_hit(origin, dir) {
                best = best.min(t);
            }
        }
        if let Some(m) = &self.map {
            if let Some(t) = m.ray_hit(origin, dir, max.min(best)) {
                best = best.min(t);
            }
        }
        (best <= max).then_some(best)
    }

    /// Distance from `p` to the nearest obstacle surface; 0 when `p` is inside an obstacle.
    /// Map cells further than 2 m are not searched (clearance is capped at 2 m for maps).
    pub fn clearance(&self, p: Vec2) -> f64 {
        self.clearance_capped(p, 2.0)
    }

    /// [`World::clearance`], but map cells further than `cap` are not searched (fast collision
    /// checks: a result ≥ `cap` only means "at least `cap`" for map worlds).
    pub fn clearance_capped(&self, p: Vec2, cap: f64) -> f64 {
        let mut best = f64::INFINITY;
        for poly in &self.polygons {
            if poly.contains(p) {
                return 0.0;
            }
        }
        for s in &self.segments {
            best = best.min(s.distance(p));
        }
        for c in &self.circles {
            best = best.min(c.distance(p).max(0.0));
        }
        if let Some(m) = &self.map {
            best = best.min(m.distance(p, cap));
        }
        best
    }

    pub fn in_bounds(&self, p: Vec2) -> bool {
        p.x >= self.bounds.0.x && p.y >= self.bounds.0.y && p.x <= self.bounds.1.x && p.y <= self.bounds.1.y
    }
}

/// Directory holding the world files: `$E2ENAV_WORLDS`, else `config/worlds` beside the
/// binary (see [`e2enav_msgs::worlds::bundled_config_dir`]); an error says how to give it.
pub fn default_world_dir() -> Result<PathBuf, WorldError> {
    e2enav_msgs::worlds::default_worlds_dir().ok_or(WorldError::NoWorldsDir)
}

/// Resolve a world by name (`eval1`) or by path (`my/world.toml`).
pub fn load_world(name_or_path: &str, dir: &Path) -> Result<WorldSpec, WorldError> {
    let p = Path::new(name_or_path);
    if p.extension().is_some_and(|e| e == "toml") || p.is_file() {
        return WorldSpec::load(p);
    }
    let file = dir.join(format!("{name_or_path}.toml"));
    if file.is_file() {
        return WorldSpec::load(&file);
    }
    // Only world files count as worlds (not `maps/` or this folder's README).
    let mut known: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "toml")).filter_map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned())).collect())
        .unwrap_or_default();
    known.sort();
    Err(WorldError::NotFound { name: name_or_path.to_string(), dir: dir.to_path_buf(), known: known.join(", ") })
}

/// The worlds the project ships, by role (defined once, in the runtime crate).
pub use e2enav_msgs::worlds::{TEST_WORLDS, TRAIN_WORLDS, TUNE_WORLDS, VALIDATION_WORLD};

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<WorldSpec, WorldError> {
        WorldSpec::parse(s, Path::new("test.toml"))
    }

    #[test]
    fn bad_world_files_name_the_field() {
        let e = parse("name = \"x\"\nsize = [0.5, 4]\n").unwrap_err().to_string();
        assert!(e.contains("test.toml") && e.contains("size"), "{e}");
        let e = parse("name = \"x\"\nsize = [4, 4]\n[[circle]]\ncenter = [1, 1]\nradius = -1\n").unwrap_err().to_string();
        assert!(e.contains("circle[0]") && e.contains("radius"), "{e}");
        let e = parse("name = \"x\"\nsize = [4, 4]\n[[polygon]]\npoints = [[0,0],[1,1],[2,2]]\n").unwrap_err().to_string();
        assert!(e.contains("polygon[0]") && e.contains("area"), "{e}");
        let e = parse("name = \"x\"\nsize = [4, 4]\nbogus = 1\n").unwrap_err().to_string();
        assert!(e.contains("bogus"), "{e}");
        let e = parse("name = \"x\"\nsize = [4, 4]\n[[random]]\nkind = \"sofa\"\ncount = 2\n").unwrap_err().to_string();
        assert!(e.contains("random[0].kind") && e.contains("sofa"), "{e}");
        let e = parse("name = \"x\"\n[map]\nyaml = \"nope.yaml\"\n").unwrap_err().to_string();
        assert!(e.contains("nope.yaml"), "{e}");
    }

    #[test]
    fn tasks_are_parsed_in_order() {
        let spec = parse("name = \"t\"\nsize = [8, 4]\ntime_limit_s = 100\n[[task]]\nstart = [1, 2, 0]\ngoal = [7, 2, 0.5]\n[[task]]\nstart = [6.5, 1, 3.0]\ngoal = [1, 3, -1]\n").unwrap();
        assert_eq!(spec.tasks, vec![Task { start: [1.0, 2.0, 0.0], goal: [7.0, 2.0, 0.5] }, Task { start: [6.5, 1.0, 3.0], goal: [1.0, 3.0, -1.0] }]);
        assert_eq!(spec.time_limit_s, Some(100.0));
        let plain = parse("name = \"p\"\nsize = [8, 4]\n").unwrap();
        assert!(plain.tasks.is_empty() && plain.time_limit_s.is_none());
    }

    #[test]
    fn bad_tasks_name_the_task_and_what_was_expected() {
        let world = |task: &str| parse(&format!("name = \"t\"\nsize = [8, 4]\n[[circle]]\ncenter = [4, 2]\nradius = 0.3\n[[task]]\nstart = [1, 2, 0]\ngoal = [7, 2, 0]\n[[task]]\n{task}\n"));
        let cases = [
            ("start = [1, 2, nan]\ngoal = [7, 2, 0]", "task[1].start", "finite pose"),
            ("start = [1, 2, 0]\ngoal = [9, 2, 0]", "task[1].goal", "inside the world bounds"),
            ("start = [4.5, 2, 0]\ngoal = [7, 2, 0]", "task[1].start", "collision-free"),
            ("start = [1, 2, 0]\ngoal = [7, 3.8, 0]", "task[1].goal", "collision-free"),
            ("start = [1, 2, 0]\ngoal = [7, 2]", "line 11", "expected an array of length 3"),
            ("start = [1, 2, 0]", "task", "missing field `goal`"),
        ];
        for (task, field, what) in cases {
            let e = world(task).unwrap_err().to_string();
            assert!(e.contains("test.toml") && e.contains(field) && e.contains(what), "{task:?}: {e}");
        }
        // The collision message names the clearance it needs: footprint + spawn clearance.
        let e = world("start = [4.5, 2, 0]\ngoal = [7, 2, 0]").unwrap_err().to_string();
        assert!(e.contains("0.355 m") && e.contains("0.105") && e.contains("0.25"), "{e}");
        let e = parse("name = \"t\"\nsize = [8, 4]\ntime_limit_s = -3\n").unwrap_err().to_string();
        assert!(e.contains("time_limit_s"), "{e}");
    }

    #[test]
    fn random_obstacles_keep_clear_of_tasks() {
        let text = "name = \"c\"\nsize = [5, 5]\n[[random]]\nkind = \"chair\"\ncount = 12\n[[task]]\nstart = [1, 1, 0]\ngoal = [4, 4, 0]\n";
        let spec = parse(text).unwrap();
        for seed in 0..20 {
            let w = spec.instantiate(seed);
            for q in [Vec2::new(1.0, 1.0), Vec2::new(4.0, 4.0)] {
                assert!(w.clearance(q) >= TASK_CLEARANCE, "seed {seed}: {}", w.clearance(q));
            }
        }
    }

    #[test]
    fn broken_map_files_name_the_file_and_field() {
        let dir = std::env::temp_dir().join(format!("sim_bridge_badmap_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let world = dir.join("w.toml");
        std::fs::write(&world, "name = \"w\"\n[map]\nyaml = \"m.yaml\"\n").unwrap();
        let yaml = |body: &str| std::fs::write(dir.join("m.yaml"), body).unwrap();
        let load = || WorldSpec::load(&world).unwrap_err().to_string();
        // A PGM with a valid header but cut-off pixel data, and plain garbage.
        std::fs::write(dir.join("cut.pgm"), b"P5\n40 40\n255\n\x00\x00\x00").unwrap();
        std::fs::write(dir.join("junk.pgm"), b"this is not an image").unwrap();
        for img in ["cut.pgm", "junk.pgm", "missing.pgm"] {
            yaml(&format!("image: {img}\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\n"));
            let e = load();
            assert!(e.contains("m.yaml") && e.contains("field `image`") && e.contains(img), "{e}");
        }
        yaml("image: cut.pgm\nresolution: -0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\n");
        assert!(load().contains("field `resolution`"), "{}", load());
        yaml("image: cut.pgm\nresolution: 0.05\norigin: [0, .nan, 0]\noccupied_thresh: 0.65\n");
        assert!(load().contains("field `origin`"), "{}", load());
        yaml("image: cut.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 7\n");
        assert!(load().contains("field `occupied_thresh`"), "{}", load());
        yaml("image: [unclosed\n");
        assert!(load().contains("bad YAML"), "{}", load());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn ray_cast_in_a_square_room_matches_hand_computed_ranges() {
        // 4 × 4 room, 0.1 m walls centred on the boundary: inner faces at 0.05 and 3.95.
        let spec = parse("name = \"room\"\nsize = [4, 4]\n[[circle]]\ncenter = [3, 2]\nradius = 0.25\n").unwrap();
        let w = spec.instantiate(0);
        let o = Vec2::new(1.0, 2.0);
        let east = w.ray_cast(o, Vec2::new(1.0, 0.0), 10.0).unwrap();
        assert!((east - 1.75).abs() < 1e-9, "{east}");
        let west = w.ray_cast(o, Vec2::new(-1.0, 0.0), 10.0).unwrap();
        assert!((west - 0.95).abs() < 1e-9, "{west}");
        let north = w.ray_cast(o, Vec2::new(0.0, 1.0), 10.0).unwrap();
        assert!((north - 1.95).abs() < 1e-9, "{north}");
        // 45° towards the north-east corner region: hits y = 3.95 at x = 2.95 → 1.95·√2.
        let ne = w.ray_cast(o, Vec2::new(1.0, 1.0).normalize(), 10.0).unwrap();
        assert!((ne - 1.95 * 2f64.sqrt()).abs() < 1e-9, "{ne}");
        assert!(w.ray_cast(o, Vec2::new(-1.0, 0.0), 0.5).is_none());
        assert!((w.clearance(o) - 0.95).abs() < 1e-9);
        assert!((w.clearance(Vec2::new(3.0, 2.6)) - 0.35).abs() < 1e-9);
        assert_eq!(w.clearance(Vec2::new(0.0, 2.0)), 0.0);
    }

    #[test]
    fn grid_ray_cast_is_exact_on_cell_faces() {
        // 10 × 10 cells of 0.1 m, column 7 occupied.
        let mut occ = vec![false; 100];
        for row in 0..10 {
            occ[row * 10 + 7] = true;
        }
        let g = OccupancyGrid { resolution: 0.1, origin: Vec2::zeros(), width: 10, height: 10, occupied: occ };
        let t = g.ray_hit(Vec2::new(0.25, 0.55), Vec2::new(1.0, 0.0), 5.0).unwrap();
        assert!((t - 0.45).abs() < 1e-9, "{t}");
        let d = Vec2::new(1.0, 0.5).normalize();
        let t = g.ray_hit(Vec2::new(0.25, 0.25), d, 5.0).unwrap();
        assert!((t - 0.45 / d.x).abs() < 1e-9, "{t}");
        assert!(g.ray_hit(Vec2::new(0.25, 0.25), Vec2::new(-1.0, 0.0), 5.0).is_none());
        assert!((g.distance(Vec2::new(0.5, 0.5), 2.0) - 0.2).abs() < 1e-9);
    }

    #[test]
    fn an_exported_map_holds_the_static_geometry_and_loads_back() {
        let spec = parse("name = \"m\"\nsize = [4, 3]\n[[circle]]\ncenter = [1.0, 1.5]\nradius = 0.2\n[[wall]]\nfrom = [3.0, 0.0]\nto = [3.0, 2.0]\n[[random]]\nkind = \"person\"\ncount = 3\n").unwrap();
        let map = spec.export_map(0.05);
        assert_eq!((map.width, map.height), (80, 60));
        let occ = |x: f64, y: f64| {
            let (c, r) = map.cell_of(Vec2::new(x, y));
            map.is_occupied_cell(c, r)
        };
        assert!(occ(1.0, 1.5) && occ(1.15, 1.5) && !occ(1.3, 1.5), "the circle, not beyond it");
        assert!(occ(3.0, 1.0) && !occ(3.0, 2.3) && !occ(3.15, 1.0), "the wall (0.1 m thick) and its open end");
        assert!(occ(0.01, 1.5) && occ(2.0, 2.99) && !occ(2.0, 1.0), "outer walls, open floor");
        // Random obstacles are no part of a map: only the static cells.
        let statics = map.occupied.iter().filter(|&&o| o).count();
        assert_eq!(spec.export_map(0.05).occupied.iter().filter(|&&o| o).count(), statics);
        // A map world exports its own cells at its resolution, cell for cell.
        let dir = std::env::temp_dir().join(format!("sim_bridge_export_{}", std::process::id()));
        map.write(&dir.join("m.yaml")).unwrap();
        std::fs::write(dir.join("w.toml"), "name = \"w\"\n[map]\nyaml = \"m.yaml\"\n").unwrap();
        let again = WorldSpec::load(&dir.join("w.toml")).unwrap().export_map(0.05);
        assert_eq!(again.occupied, map.occupied);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn random_layout_is_seeded() {
        let spec = parse("name = \"c\"\nsize = [6, 6]\n[[random]]\nkind = \"chair\"\ncount = 5\n[[random]]\nkind = \"person\"\ncount = 3\n").unwrap();
        let a = spec.instantiate(7);
        let b = spec.instantiate(7);
        let c = spec.instantiate(8);
        assert_eq!(a.polygons, b.polygons);
        assert_eq!(a.circles, b.circles);
        assert_ne!(a.polygons, c.polygons);
        assert_eq!(a.polygons.len(), 4 + 5);
        assert_eq!(a.circles.len(), 3);
    }
}
