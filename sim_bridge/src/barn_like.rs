//! BARN-like worlds: the method of Perille, Truong, Xiao & Stone, *Benchmarking Metric Ground
//! Navigation* (SSRR 2020; the BARN dataset), rebuilt for the burger and written as our own
//! world files (`sim_bridge barn-like`). BARN's own 300 worlds are never used or shipped.
//!
//! **Method** (as the BARN generator `jackal-map-creation` does it):
//! 1. a cellular automaton over a 30 × 30 grid of cells (rows across the corridor, columns
//!    along it): random initial fill with probability `fill` (rows 0 and 29 are always
//!    occupied: the side walls), then `smoothing` iterations of the rule below;
//! 2. one cylinder per occupied cell (cells whose 8 neighbours are all occupied are left out,
//!    as BARN's writer does: nothing can see or touch them), so rows 0 and 29 become side walls
//!    of touching cylinders along both long sides of the field;
//! 3. a start area before the field enclosed by a back wall and side walls of touching
//!    cylinders (BARN's "containment"), and an open goal area after the field;
//! 4. the start at rest on the corridor's centre line, facing the field, and the goal 10 m
//!    straight ahead beyond the field, as one `[[task]]` (BARN: start (−2.25, 3), goal 10 m
//!    further along y), with BARN's 100 s time limit (`time_limit_s`) and, as in BARN's
//!    protocol, no no-progress ending (`progress_window_s = 0`): an episode ends by success,
//!    collision or the time limit, so a robot's own progress checker and recoveries get the
//!    whole 100 s (the simulator's default 10 s / 0.3 m rule would end it first);
//! 5. only worlds with a feasible path for the burger's footprint are kept: the expert's own
//!    planner (`Expert::plan`, A* on the 0.05 m clearance grid with the footprint 0.105 m +
//!    the expert's 0.045 m margin, via [`Sim::reset`]) and the any-angle planner
//!    ([`crate::grid::NavGrid::any_angle`]) with the same 0.15 m clearance must both find one.
//!    For gaps along the grid this is BARN's own rule: its C-space keeps the robot's centre
//!    cell 2 cells (a 5 × 5 kernel) from every occupied cell, i.e. a gap of 5 free cells,
//!    and 5 free cells are also the fewest a 0.30 m-wide disc passes (4 × 0.0733 m = 0.293 m).
//!    Rejected candidates are redrawn with the same fill and smoothing (BARN regenerated a
//!    parameter set until it had its 25 worlds) and counted.
//!
//! **Rule.** [`Rule::Barn`] (default) is BARN's: a cell becomes occupied with ≥ 5 of its 8
//! neighbours occupied, free with ≤ 1, and keeps its state otherwise; neighbours beyond the
//! side walls count as occupied, beyond the field's ends as free. We use it because it is the
//! rule that made BARN (its `_smooth`), and because with BARN's fills of 0.15–0.30 the
//! cave-generation "4-5 rule" ([`Rule::Cave`]: occupied with ≥ 5, free with ≤ 3) erases most
//! isolated obstacles: that rule is meant for ≈ 45 % fills and leaves near-empty fields here
//! (`the_cave_rule_clears_more_than_barns` measures it).
//!
//! **Scale.** BARN's cells are 0.15 m with cylinders of radius 0.075 m (touching neighbours)
//! for a 0.43 m-wide Jackal. Every length of the field and the start area is scaled by the
//! burger's footprint diameter over the Jackal's width, [`SCALE`] = 0.21 / 0.43 = 0.4884, so
//! passages are as tight relative to the robot: a cell is [`CELL`] = 0.0733 m, a cylinder's
//! radius 0.0366 m, the field 2.20 × 2.20 m, the corridor between the side walls' centres
//! 2.12 m (BARN 4.35 m). The start-to-goal distance stays BARN's 10 m (not scaled): the start
//! is 1.06 m (14.5 cells, as BARN) before the centre of the field's first column and the goal 6.8 m past
//! its last one, far outside the 3.5 m lidar's view at the start. The world's outer walls lie
//! 1 m outside the side walls and 1 m behind the goal.
//!
//! **Difficulty metrics** (BARN's `difficulty_quant.py`, per path point, averaged over the
//! path through the field, i.e. from where it enters the field's first column to where it
//! leaves the last). BARN evaluates them on its 30 × 30 C-space grid (the cells the robot's
//! centre may occupy) along its A* grid path, in cells. We evaluate the same definitions on
//! the continuous C-space of the planner (points closer than 0.145 m to an obstacle are
//! C-space obstacles: the 0.15 m of the feasibility check less 5 mm for the clearance grid's
//! interpolation) along the any-angle shortest path sampled every half cell, and report
//! lengths in cells of [`CELL`] so that the numbers compare with BARN's. So all five are
//! approximations of BARN's in the same way (continuous instead of cell-counted lengths,
//! arc-length sampling instead of one value per grid cell); beyond that:
//! - **distance to closest obstacle**: distance from the point to the nearest C-space obstacle
//!   (BARN: Euclidean distance from the path cell to the nearest occupied C-space cell, so
//!   about half a cell more than ours);
//! - **average visibility**: mean length of 8 rays (every 45°) to the first C-space obstacle;
//!   rays that leave the field without hitting one are not counted (as BARN);
//! - **dispersion**: 16 rays in BARN's directions (the 8 principal ones and the 8 of slope
//!   ±½, ±2) of BARN's lengths (radius 3: 3 cells along the axes, 3√2 diagonally, 2√5 for
//!   the slopes), each "wall" if it meets a C-space obstacle within that length (leaving the
//!   field is no wall); the number of wall/no-wall changes round the circle. We go round in
//!   angle order; BARN's list swaps two of the third quadrant's directions, which a faithful
//!   copy would inherit;
//! - **characteristic dimension**: along each of 4 axes (0°, 45°, 90°, 135°) the free length
//!   forwards plus backwards to a C-space obstacle or the field's edge; the smallest of the 4
//!   (BARN: the same on its grid, counting free cells);
//! - **tortuosity**: the path's length through the field over the straight line between its
//!   end points (BARN: the same of its grid path). BARN's A* also limits turns to 45° per cell
//!   and penalises cells near walls; ours is the any-angle shortest path.
//!
//! **Combined difficulty.** BARN fit a difficulty model to planners' results; we have none,
//! so `difficulty` is the mean of the five metrics' percentile ranks over the generated set,
//! each oriented so that larger is harder (less distance to obstacles, less visibility, more
//! dispersion, smaller characteristic dimension, more tortuosity), with its rank (1 = easiest)
//! and quintile (1 = easiest fifth). It is our choice, not BARN's.
//!
//! **Seeds.** A set's `--seed` gives every world its own random stream (seed, index), so the
//! same command writes byte-identical files and the first k worlds of a larger count are the
//! same worlds. Seeds 1000–1999 are for tuning ([`TUNE_SEEDS`]), 2000–2999 for testing
//! ([`TEST_SEEDS`]); never choose anything by looking at a test set.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use rand::distr::uniform::SampleUniform;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::expert::DwaParams;
use crate::geometry::Vec2;
use crate::robot::BURGER_RADIUS;
use crate::sim::{mix, Sim, SimConfig};
use crate::world::{World, WorldError, WorldSpec};

/// Width of BARN's robot, the Jackal (m).
pub const JACKAL_WIDTH: f64 = 0.43;
/// BARN's cell size (m); its cylinders have half this radius.
pub const BARN_CELL: f64 = 0.15;
/// The burger's footprint diameter over the Jackal's width: 0.21 / 0.43 = 0.4884.
pub const SCALE: f64 = 2.0 * BURGER_RADIUS / JACKAL_WIDTH;
/// Our cell size: BARN's scaled, 0.0733 m.
pub const CELL: f64 = BARN_CELL * SCALE;
/// Cells per side of the automaton's grid (BARN: 30 × 30).
pub const GRID: usize = 30;
/// Start to goal, straight ahead (m): BARN's, not scaled.
pub const START_TO_GOAL: f64 = 10.0;
/// Episode time limit written into every world (BARN: 100 s).
pub const TIME_LIMIT_S: f64 = 100.0;
/// Seed ranges of training, tuning and test sets, defined with the world roles.
pub use e2enav_msgs::worlds::{BARN_LIKE_TEST_SEEDS as TEST_SEEDS, BARN_LIKE_TRAIN_SEEDS as TRAIN_SEEDS, BARN_LIKE_TUNE_SEEDS as TUNE_SEEDS};

// BARN's layout along the corridor in cells, from its world writer: the back wall at 0.5,
// the containment's side walls at 1.5 … 33.5, field column j at 34.5 + j, the start at 20
// (BARN's y = 3 m).
const BACK_WALL: f64 = 0.5;
const CONTAINMENT: (f64, f64) = (1.5, 33.5);
const FIELD_COL0: f64 = 34.5;
const START_AT: f64 = 20.0;
/// Free space behind the back wall, beside the side walls and behind the goal (m).
const X0: f64 = 0.2;
const SIDE_MARGIN: f64 = 1.0;
const BEYOND_GOAL: f64 = 1.0;
/// Clearance of the feasibility check: footprint + the expert's margin (0.15 m).
fn planning_clearance() -> f64 {
    BURGER_RADIUS + DwaParams::default().safety_margin
}
/// The metrics' C-space: the planning clearance less 5 mm of grid interpolation.
const METRIC_TOLERANCE: f64 = 0.005;

/// The automaton's smoothing rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
#[value(rename_all = "snake_case")]
pub enum Rule {
    /// BARN's: occupied with ≥ 5 occupied neighbours, free with ≤ 1, else unchanged.
    Barn,
    /// The cave-generation 4-5 rule: occupied with ≥ 5, free with ≤ 3, else unchanged.
    Cave,
}

impl Rule {
    fn clear_max(self) -> u32 {
        match self {
            Rule::Barn => 1,
            Rule::Cave => 3,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Rule::Barn => "barn",
            Rule::Cave => "cave",
        }
    }
}

/// A parameter drawn per world: uniformly from `lo..=hi`, or from a list.
#[derive(Debug, Clone, PartialEq)]
pub enum Choice<T> {
    Range(T, T),
    List(Vec<T>),
}

impl<T: FromStr + Copy + PartialOrd + SampleUniform + std::fmt::Display> Choice<T> {
    /// `"0.15..0.30"` (inclusive range), `"0.15,0.2,0.25"` (list) or `"0.2"`.
    pub fn parse(s: &str) -> Result<Self, String> {
        let one = |x: &str| x.trim().parse::<T>().map_err(|_| format!("{x:?} is not a number"));
        if let Some((a, b)) = s.split_once("..") {
            let (a, b) = (one(a)?, one(b.trim_start_matches('='))?);
            if a > b {
                return Err(format!("range {s:?} must have low ≤ high"));
            }
            Ok(Choice::Range(a, b))
        } else {
            let v = s.split(',').map(one).collect::<Result<Vec<_>, _>>()?;
            Ok(Choice::List(v))
        }
    }

    fn check(&self, what: &str, ok: impl Fn(T) -> bool) -> Result<(), String> {
        let values: Vec<T> = match self {
            Choice::Range(a, b) => vec![*a, *b],
            Choice::List(v) => v.clone(),
        };
        match values.iter().find(|v| !ok(**v)) {
            Some(v) => Err(format!("{what} {v} is out of range")),
            None => Ok(()),
        }
    }

    fn draw(&self, rng: &mut impl Rng) -> T {
        match self {
            Choice::Range(a, b) if a == b => *a,
            Choice::Range(a, b) => rng.random_range(*a..=*b),
            Choice::List(v) => v[rng.random_range(0..v.len())],
        }
    }
}

impl<T: std::fmt::Display> std::fmt::Display for Choice<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Choice::Range(a, b) => write!(f, "{a}..{b}"),
            Choice::List(v) => write!(f, "{}", v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",")),
        }
    }
}

/// What to generate.
#[derive(Debug, Clone)]
pub struct Params {
    pub count: usize,
    pub seed: u64,
    pub fill: Choice<f64>,
    pub smoothing: Choice<u32>,
    pub rule: Rule,
    /// Candidates per world before giving up on its parameters.
    pub max_attempts: u32,
    pub threads: usize,
}

impl Params {
    pub fn new(count: usize, seed: u64) -> Self {
        Self { count, seed, fill: Choice::Range(0.15, 0.30), smoothing: Choice::Range(2, 4), rule: Rule::Barn, max_attempts: 20_000, threads: 1 }
    }

    pub fn validate(&self) -> Result<(), BarnLikeError> {
        let bad = |m: String| BarnLikeError::Params(m);
        self.fill.check("--fill", |f| (0.0..=0.9).contains(&f)).map_err(|m| bad(format!("{m}: expected fills in [0, 0.9]")))?;
        self.smoothing.check("--smooth-iterations", |k| k <= 20).map_err(|m| bad(format!("{m}: expected 0 to 20 iterations")))?;
        if self.count == 0 || self.count > 100_000 {
            return Err(bad(format!("--count must be in [1, 100000], got {}", self.count)));
        }
        if self.max_attempts == 0 {
            return Err(bad("--max-attempts must be at least 1".into()));
        }
        Ok(())
    }

    /// The command line that reproduces this set (with the output folder left open).
    pub fn command(&self) -> String {
        format!(
            "sim_bridge barn-like --count {} --seed {} --fill {} --smooth-iterations {} --rule {} --max-attempts {} --out DIR",
            self.count,
            self.seed,
            self.fill,
            self.smoothing,
            self.rule.name(),
            self.max_attempts
        )
    }
}

/// What a seed is for.
pub fn seed_role(seed: u64) -> &'static str {
    if TRAIN_SEEDS.contains(&seed) {
        "train"
    } else if TUNE_SEEDS.contains(&seed) {
        "tune"
    } else if TEST_SEEDS.contains(&seed) {
        "test"
    } else {
        "other (none of the train seeds 0-999, tune seeds 1000-1999, test seeds 2000-2999)"
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BarnLikeError {
    #[error("barn-like: {0}")]
    Params(String),
    #[error("barn-like: world {index} of seed {seed}: no candidate with a feasible path for the footprint in {attempts} attempts at fill {fill} and {smoothing} smoothing iterations ({rule} rule); lower --fill or raise --max-attempts")]
    NoFeasibleWorld { index: usize, seed: u64, attempts: u32, fill: f64, smoothing: u32, rule: &'static str },
    #[error("barn-like: a generated world does not load: {0}")]
    World(#[from] WorldError),
    #[error("barn-like: stopped after another world failed")]
    Cancelled,
    #[error("barn-like: writing {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

/// Occupancy of the automaton's grid: `cells[row][col]`, rows across the corridor (row 0 and
/// row 29 the side walls), columns along it (column 0 meets the start area).
pub type Cells = [[bool; GRID]; GRID];

fn neighbours(cells: &Cells, r: usize, c: usize) -> u32 {
    let mut n = 0;
    for i in r as i64 - 1..=r as i64 + 1 {
        for j in c as i64 - 1..=c as i64 + 1 {
            if (i, j) == (r as i64, c as i64) {
                continue;
            }
            if i < 0 || i >= GRID as i64 {
                // Beyond the side walls: occupied (BARN).
                n += 1;
            } else if j >= 0 && j < GRID as i64 {
                n += cells[i as usize][j as usize] as u32;
            }
        }
    }
    n
}

/// The cellular automaton: fill, then smooth. Draws one number per inner cell, row by row.
pub fn cellular_automaton(fill: f64, smoothing: u32, rule: Rule, rng: &mut impl Rng) -> Cells {
    let mut cells = [[false; GRID]; GRID];
    for (r, row) in cells.iter_mut().enumerate() {
        for cell in row.iter_mut() {
            *cell = r == 0 || r == GRID - 1 || rng.random::<f64>() < fill;
        }
    }
    for _ in 0..smoothing {
        let mut next = cells;
        for (r, row) in next.iter_mut().enumerate() {
            for (c, cell) in row.iter_mut().enumerate() {
                let n = neighbours(&cells, r, c);
                if n >= 5 {
                    *cell = true;
                } else if n <= rule.clear_max() {
                    *cell = false;
                }
            }
        }
        cells = next;
    }
    // The side walls stay (BARN's rule keeps them anyway: 5 neighbours beyond and beside).
    cells[0] = [true; GRID];
    cells[GRID - 1] = [true; GRID];
    cells
}

/// A necessary condition for a feasible world, on the cells alone (microseconds instead of
/// the planners' tens of milliseconds): an 8-connected chain of cells from the first column
/// to the last whose 3 × 3 blocks are all free. Sound because the expert's A* path, which a
/// kept world must have, runs through 0.05 m grid points with clearance > 0.15 m: each lies
/// within half a cell's diagonal (0.052 m) of its cell's centre, which so keeps 0.098 m from
/// every cylinder and can have none among its 8 neighbours (a diagonal neighbour's cylinder is
/// 1.414 × 0.0733 − 0.0366 = 0.067 m away); consecutive points are < 1 cell apart, so their
/// cells are 8-neighbours, and the path must cross the field between its side walls.
pub fn may_be_feasible(cells: &Cells) -> bool {
    let open = |r: usize, c: usize| (r - 1..=r + 1).all(|i| (c.saturating_sub(1)..=(c + 1).min(GRID - 1)).all(|j| !cells[i][j]));
    let mut seen = [[false; GRID]; GRID];
    let mut stack: Vec<(usize, usize)> = (1..GRID - 1).filter(|&r| open(r, 0)).map(|r| (r, 0)).collect();
    for &(r, c) in &stack {
        seen[r][c] = true;
    }
    while let Some((r, c)) = stack.pop() {
        if c == GRID - 1 {
            return true;
        }
        let (rows, cols) = ((r - 1).max(1)..=(r + 1).min(GRID - 2), c.saturating_sub(1)..=(c + 1).min(GRID - 1));
        for (i, seen_row) in seen.iter_mut().enumerate().take(*rows.end() + 1).skip(*rows.start()) {
            for (j, s) in seen_row.iter_mut().enumerate().take(*cols.end() + 1).skip(*cols.start()) {
                if !*s && open(i, j) {
                    *s = true;
                    stack.push((i, j));
                }
            }
        }
    }
    false
}

/// Share of occupied cells between the side walls.
pub fn inner_fill(cells: &Cells) -> f64 {
    cells[1..GRID - 1].iter().flatten().filter(|c| **c).count() as f64 / ((GRID - 2) * GRID) as f64
}

fn round5(x: f64) -> f64 {
    (x * 1e5).round() / 1e5
}

/// Where things are (m).
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    pub size: (f64, f64),
    pub start: Vec2,
    pub goal: Vec2,
    /// The field's rectangle: cell edges of columns 0 … 29 and rows 0 … 29.
    pub field: (Vec2, Vec2),
}

impl Layout {
    fn along(cells: f64) -> f64 {
        X0 + cells * CELL
    }
    fn across(row: f64) -> f64 {
        SIDE_MARGIN + (row + 0.5) * CELL
    }
    pub fn new() -> Self {
        let y = round5(Self::across((GRID as f64 - 1.0) / 2.0));
        let start = Vec2::new(round5(Self::along(START_AT)), y);
        let goal = Vec2::new(round5(start.x + START_TO_GOAL), y);
        let size = (((goal.x + BEYOND_GOAL) * 1e3).round() / 1e3, ((2.0 * SIDE_MARGIN + GRID as f64 * CELL) * 1e3).round() / 1e3);
        let field = (Vec2::new(Self::along(FIELD_COL0 - 0.5), SIDE_MARGIN), Vec2::new(Self::along(FIELD_COL0 + GRID as f64 - 0.5), SIDE_MARGIN + GRID as f64 * CELL));
        Self { size, start, goal, field }
    }
}

impl Default for Layout {
    fn default() -> Self {
        Self::new()
    }
}

/// Cylinder centres of a field and its start-area containment (m, rounded as written).
fn cylinders(cells: &Cells) -> Vec<Vec2> {
    let mut out = Vec::new();
    let p = |along: f64, row: f64| Vec2::new(round5(Layout::along(along)), round5(Layout::across(row)));
    // Back wall across the corridor, then the containment's side walls.
    for r in 0..GRID {
        out.push(p(BACK_WALL, r as f64));
    }
    let mut k = CONTAINMENT.0;
    while k <= CONTAINMENT.1 + 1e-9 {
        out.push(p(k, 0.0));
        out.push(p(k, (GRID - 1) as f64));
        k += 1.0;
    }
    for (r, row) in cells.iter().enumerate() {
        for (c, &occ) in row.iter().enumerate() {
            let enclosed = r > 0 && c > 0 && r < GRID - 1 && c < GRID - 1 && (r - 1..=r + 1).all(|i| (c - 1..=c + 1).all(|j| cells[i][j]));
            if occ && !enclosed {
                out.push(p(FIELD_COL0 + c as f64, r as f64));
            }
        }
    }
    out
}

/// The world file of one field.
pub fn world_toml(name: &str, cells: &Cells, fill: f64, smoothing: u32, rule: Rule, provenance: &str) -> String {
    let l = Layout::new();
    // Rounded up, so touching neighbours overlap by a few µm and no beam slips between them.
    let radius = (CELL / 2.0 * 1e5).ceil() / 1e5;
    let mut s = String::new();
    let _ = writeln!(s, "# Generated by `sim_bridge barn-like` ({provenance}); do not edit.");
    let _ = writeln!(s, "# BARN-like (Perille et al. 2020) scaled by {SCALE:.4} to the burger: {GRID} x {GRID} cells of {CELL:.4} m.");
    let _ = writeln!(s, "# The automaton's grid, travel left to right ('#' occupied, top line = row {}):", GRID - 1);
    for row in cells.iter().rev() {
        let line: String = row.iter().map(|&o| if o { '#' } else { '.' }).collect();
        let _ = writeln!(s, "#   {line}");
    }
    let _ = writeln!(s, "name = \"{name}\"");
    let _ = writeln!(
        s,
        "description = \"BARN-like cylinder field scaled to the burger: {GRID} x {GRID} cells of {CELL:.4} m, fill {fill}, {smoothing} smoothing iterations ({} rule); start at rest, goal {START_TO_GOAL} m straight ahead\"",
        rule.name()
    );
    let _ = writeln!(s, "size = [{:.3}, {:.3}]", l.size.0, l.size.1);
    let _ = writeln!(s, "time_limit_s = {TIME_LIMIT_S:.1}");
    let _ = writeln!(s, "progress_window_s = 0.0");
    let _ = writeln!(s, "[[task]]\nstart = [{:.5}, {:.5}, 0.0]\ngoal = [{:.5}, {:.5}, 0.0]", l.start.x, l.start.y, l.goal.x, l.goal.y);
    for c in cylinders(cells) {
        let _ = writeln!(s, "[[circle]]\ncenter = [{:.5}, {:.5}]\nradius = {radius:.5}", c.x, c.y);
    }
    s
}

/// BARN's five difficulty metrics of one world (lengths in cells of [`CELL`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Metrics {
    pub dist_closest_obstacle: f64,
    pub avg_visibility: f64,
    pub dispersion: f64,
    pub characteristic_dimension: f64,
    pub tortuosity: f64,
}

impl Metrics {
    pub fn all(&self) -> [f64; 5] {
        [self.dist_closest_obstacle, self.avg_visibility, self.dispersion, self.characteristic_dimension, self.tortuosity]
    }
    pub const NAMES: [&'static str; 5] = ["dist_closest_obstacle_cells", "avg_visibility_cells", "dispersion", "characteristic_dimension_cells", "tortuosity"];
    /// +1 where a larger value is harder, −1 where a smaller one is.
    pub const HARDER: [f64; 5] = [-1.0, -1.0, 1.0, -1.0, 1.0];
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Stop {
    Hit,
    /// Left the field.
    Exit,
    /// Reached the ray's length.
    Free,
}

/// March from `o` along unit `dir` until the C-space obstacle (clearance below `rho`), the
/// field's edge or `max_len`, by sphere tracing on the exact clearance.
fn trace(world: &World, o: Vec2, dir: Vec2, rho: f64, field: (Vec2, Vec2), max_len: f64) -> (f64, Stop) {
    let exit = |o: f64, d: f64, lo: f64, hi: f64| if d > 1e-12 { (hi - o) / d } else if d < -1e-12 { (lo - o) / d } else { f64::INFINITY };
    let t_exit = exit(o.x, dir.x, field.0.x, field.1.x).min(exit(o.y, dir.y, field.0.y, field.1.y)).max(0.0);
    let limit = t_exit.min(max_len);
    let mut t = 0.0;
    for _ in 0..2000 {
        let d = world.clearance(o + dir * t) - rho;
        if d <= 1e-4 {
            return (t, Stop::Hit);
        }
        t += d;
        if t >= limit {
            return (limit, if t_exit <= max_len { Stop::Exit } else { Stop::Free });
        }
    }
    (t, Stop::Hit)
}

/// The 16 dispersion directions (BARN's vectors, in angle order) and their lengths (cells).
fn dispersion_rays() -> Vec<(Vec2, f64)> {
    let mut v: Vec<(f64, f64)> = vec![(1.0, 0.0), (2.0, 1.0), (1.0, 1.0), (1.0, 2.0)];
    // Rotate the first quadrant's four by 90°, 180°, 270°.
    for q in 1..4 {
        for i in 0..4 {
            let (x, y): (f64, f64) = v[(q - 1) * 4 + i];
            v.push((-y, x));
        }
    }
    v.into_iter()
        .map(|(x, y)| {
            let norm = x.hypot(y);
            // BARN: radius 3 counted in steps, the slope-½ steps counting 2.
            let steps = if x.abs() == 2.0 || y.abs() == 2.0 { 2.0 } else { 3.0 };
            (Vec2::new(x, y) / norm, steps * norm)
        })
        .collect()
}

/// The metrics along `path` (way-points from start to goal) through `field`.
pub fn metrics(world: &World, path: &[Vec2], field: (Vec2, Vec2)) -> Option<Metrics> {
    let rho = planning_clearance() - METRIC_TOLERANCE;
    // Arc length where the path enters the field's first column and leaves its last.
    let (x0, x1) = (field.0.x, field.1.x);
    let mut s = 0.0;
    let (mut s_in, mut s_out) = (None, None);
    for w in path.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = (b - a).norm();
        if s_in.is_none() {
            if a.x >= x0 {
                s_in = Some(s);
            } else if b.x >= x0 {
                s_in = Some(s + (x0 - a.x) / (b.x - a.x) * len);
            }
        }
        if b.x <= x1 {
            s_out = Some(s + len);
        } else if a.x <= x1 {
            s_out = Some(s + (x1 - a.x) / (b.x - a.x) * len);
        }
        s += len;
    }
    let (s_in, s_out) = (s_in?, s_out?);
    if s_out <= s_in + 1e-9 {
        return None;
    }
    let at = |q: f64| {
        let mut acc = 0.0;
        for w in path.windows(2) {
            let len = (w[1] - w[0]).norm();
            if acc + len >= q {
                return w[0] + (w[1] - w[0]) * ((q - acc) / len.max(1e-12)).clamp(0.0, 1.0);
            }
            acc += len;
        }
        *path.last().expect("a path has points")
    };
    let chord = (at(s_out) - at(s_in)).norm();
    let tortuosity = (s_out - s_in) / chord.max(1e-9);
    let dirs8: Vec<Vec2> = (0..8).map(|k| Vec2::new((k as f64 * std::f64::consts::FRAC_PI_4).cos(), (k as f64 * std::f64::consts::FRAC_PI_4).sin())).collect();
    let disp = dispersion_rays();
    let n = ((s_out - s_in) / (CELL / 2.0)).ceil().max(1.0) as usize;
    let (mut dist, mut vis, mut vis_n, mut dispersion, mut cdim, mut count) = (0.0, 0.0, 0usize, 0.0, 0.0, 0usize);
    for k in 0..=n {
        let p = at(s_in + (s_out - s_in) * k as f64 / n as f64);
        if p.y < field.0.y || p.y > field.1.y {
            continue;
        }
        count += 1;
        dist += (world.clearance(p) - rho).max(0.0) / CELL;
        let (mut v_sum, mut v_n) = (0.0, 0);
        for d in &dirs8 {
            let (t, stop) = trace(world, p, *d, rho, field, f64::INFINITY);
            if stop == Stop::Hit {
                v_sum += t / CELL;
                v_n += 1;
            }
        }
        if v_n > 0 {
            vis += v_sum / v_n as f64;
            vis_n += 1;
        }
        let walls: Vec<bool> = disp.iter().map(|(d, len)| trace(world, p, *d, rho, field, len * CELL).1 == Stop::Hit).collect();
        dispersion += (0..walls.len()).filter(|&i| walls[i] != walls[(i + 1) % walls.len()]).count() as f64;
        let widest = dirs8[..4].iter().map(|d| trace(world, p, *d, rho, field, f64::INFINITY).0 + trace(world, p, -*d, rho, field, f64::INFINITY).0).fold(f64::INFINITY, f64::min);
        cdim += widest / CELL;
    }
    if count == 0 || vis_n == 0 {
        return None;
    }
    let m = Metrics {
        dist_closest_obstacle: dist / count as f64,
        avg_visibility: vis / vis_n as f64,
        dispersion: dispersion / count as f64,
        characteristic_dimension: cdim / count as f64,
        tortuosity,
    };
    m.all().iter().all(|x| x.is_finite()).then_some(m)
}

/// One kept world.
#[derive(Debug, Clone)]
pub struct Generated {
    pub index: usize,
    pub name: String,
    pub fill: f64,
    pub smoothing: u32,
    /// Candidates drawn, the kept one included.
    pub attempts: u32,
    /// Occupied share of the field between the side walls after smoothing.
    pub inner_fill: f64,
    /// The any-angle shortest path with the planner's clearance (m).
    pub path_length: f64,
    /// The simulator's SPL / BARN-score reference for this task (m; a lower bound).
    pub reference_path: f64,
    pub metrics: Metrics,
    pub text: String,
    pub spec: WorldSpec,
}

/// Why a candidate was dropped, if it was: `None` = kept.
fn evaluate(spec: &WorldSpec, layout: &Layout) -> Option<(f64, f64, Metrics)> {
    let mut sim = Sim::new(spec.clone(), SimConfig::default());
    sim.reset(0).ok()?;
    let path = sim.grid.any_angle(layout.start, layout.goal, planning_clearance())?;
    let m = metrics(&sim.world, &path.points, layout.field)?;
    Some((path.length, sim.shortest_path, m))
}

/// Rejected candidates of one world: all, and those the cell pre-check already ruled out.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Rejections {
    pub total: u32,
    pub by_precheck: u32,
}

/// The world at `index` of a set: draw its fill and smoothing, then candidates until one has
/// a feasible path. Returns it with its rejected candidates.
pub fn generate_one(p: &Params, index: usize) -> Result<(Generated, Rejections), BarnLikeError> {
    generate_until(p, index, &std::sync::atomic::AtomicBool::new(false))
}

fn generate_until(p: &Params, index: usize, stop: &std::sync::atomic::AtomicBool) -> Result<(Generated, Rejections), BarnLikeError> {
    let base = mix(p.seed, index as u64);
    let mut prng = ChaCha8Rng::seed_from_u64(mix(base, u64::MAX));
    let fill = match p.fill {
        Choice::Range(a, b) if a != b => (prng.random_range(a..=b) * 1e3).round() / 1e3,
        _ => p.fill.draw(&mut prng),
    };
    let smoothing = p.smoothing.draw(&mut prng);
    let layout = Layout::new();
    let name = format!("barn_like_{}_{}", p.seed, index);
    let mut rejected = Rejections::default();
    for attempt in 0..p.max_attempts {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(BarnLikeError::Cancelled);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(mix(base, attempt as u64));
        let cells = cellular_automaton(fill, smoothing, p.rule, &mut rng);
        if !may_be_feasible(&cells) {
            rejected.total += 1;
            rejected.by_precheck += 1;
            continue;
        }
        let provenance = format!("seed {}, world {index}, attempt {}", p.seed, attempt + 1);
        let text = world_toml(&name, &cells, fill, smoothing, p.rule, &provenance);
        let spec = WorldSpec::parse(&text, Path::new(&format!("{name}.toml")))?;
        if let Some((path_length, reference_path, metrics)) = evaluate(&spec, &layout) {
            let g = Generated { index, name: name.clone(), fill, smoothing, attempts: attempt + 1, inner_fill: inner_fill(&cells), path_length, reference_path, metrics, text, spec };
            return Ok((g, rejected));
        }
        rejected.total += 1;
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    Err(BarnLikeError::NoFeasibleWorld { index, seed: p.seed, attempts: p.max_attempts, fill, smoothing, rule: p.rule.name() })
}

/// A generated set, ranked by difficulty.
#[derive(Debug, Clone)]
pub struct Set {
    pub params: Params,
    pub worlds: Vec<Generated>,
    /// Combined difficulty in [0, 1], its rank (1 = easiest) and quintile (1 = easiest), per world.
    pub difficulty: Vec<(f64, usize, usize)>,
    pub rejected: Rejections,
}

/// Percentile ranks in [0, 1] (ties share their mean rank; one value: 0.5).
fn percentiles(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]).then(a.cmp(&b)));
    let mut out = vec![0.5; n];
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && x[idx[j + 1]] == x[idx[i]] {
            j += 1;
        }
        let mean_rank = (i + j) as f64 / 2.0;
        for &k in &idx[i..=j] {
            out[k] = if n > 1 { mean_rank / (n - 1) as f64 } else { 0.5 };
        }
        i = j + 1;
    }
    out
}

/// Generate a set (in parallel; the result does not depend on the thread count).
pub fn generate(p: &Params) -> Result<Set, BarnLikeError> {
    p.validate()?;
    let indices: Vec<usize> = (0..p.count).collect();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let results = crate::collect::par_map(&indices, p.threads, |_, &i| generate_until(p, i, &stop));
    // The first real failure, not the others' cancellations.
    if let Some(e) = results.iter().position(|r| matches!(r, Err(e) if !matches!(e, BarnLikeError::Cancelled))) {
        return Err(results.into_iter().nth(e).expect("present").expect_err("an error"));
    }
    let mut worlds = Vec::with_capacity(p.count);
    let mut rejected = Rejections::default();
    for r in results {
        let (g, rej) = r?;
        rejected.total += rej.total;
        rejected.by_precheck += rej.by_precheck;
        worlds.push(g);
    }
    let columns: Vec<Vec<f64>> = (0..5).map(|m| percentiles(&worlds.iter().map(|w| w.metrics.all()[m] * Metrics::HARDER[m]).collect::<Vec<_>>())).collect();
    let score: Vec<f64> = (0..worlds.len()).map(|i| columns.iter().map(|c| c[i]).sum::<f64>() / 5.0).collect();
    let mut order: Vec<usize> = (0..worlds.len()).collect();
    order.sort_by(|&a, &b| score[a].total_cmp(&score[b]).then(a.cmp(&b)));
    let mut difficulty = vec![(0.0, 0, 0); worlds.len()];
    for (rank, &i) in order.iter().enumerate() {
        difficulty[i] = (score[i], rank + 1, 1 + 5 * rank / worlds.len());
    }
    Ok(Set { params: p.clone(), worlds, difficulty, rejected })
}

/// min, mean, max of one column.
fn stats(x: impl Iterator<Item = f64> + Clone) -> (f64, f64, f64) {
    let n = x.clone().count().max(1) as f64;
    (x.clone().fold(f64::INFINITY, f64::min), x.clone().sum::<f64>() / n, x.fold(f64::NEG_INFINITY, f64::max))
}

impl Set {
    pub fn file_name(w: &Generated) -> String {
        format!("{}.toml", w.name)
    }

    /// `metrics.csv`: one row per world.
    pub fn csv(&self) -> String {
        let mut s = String::from("file,fill,smoothing_iterations,attempts,inner_fill,path_length_m,reference_path_m,");
        s.push_str(&Metrics::NAMES.join(","));
        s.push_str(",difficulty,difficulty_rank,difficulty_quintile\n");
        for (w, d) in self.worlds.iter().zip(&self.difficulty) {
            let m = w.metrics;
            let _ = writeln!(
                s,
                "{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{},{}",
                Self::file_name(w),
                w.fill,
                w.smoothing,
                w.attempts,
                w.inner_fill,
                w.path_length,
                w.reference_path,
                m.dist_closest_obstacle,
                m.avg_visibility,
                m.dispersion,
                m.characteristic_dimension,
                m.tortuosity,
                d.0,
                d.1,
                d.2
            );
        }
        s
    }

    /// Rows of (column, min, mean, max) for the summary.
    pub fn ranges(&self) -> Vec<(String, (f64, f64, f64))> {
        let w = &self.worlds;
        let mut rows = vec![
            ("fill".to_string(), stats(w.iter().map(|g| g.fill))),
            ("smoothing_iterations".into(), stats(w.iter().map(|g| g.smoothing as f64))),
            ("inner_fill".into(), stats(w.iter().map(|g| g.inner_fill))),
            ("path_length_m".into(), stats(w.iter().map(|g| g.path_length))),
            ("reference_path_m".into(), stats(w.iter().map(|g| g.reference_path))),
        ];
        for (m, name) in Metrics::NAMES.iter().enumerate() {
            rows.push((name.to_string(), stats(w.iter().map(|g| g.metrics.all()[m]))));
        }
        rows
    }

    pub fn summary(&self) -> String {
        let p = &self.params;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "seed {} ({} set): {} worlds kept, {} candidates rejected for no feasible path for the footprint ({} of them by the cell pre-check)",
            p.seed,
            seed_role(p.seed),
            self.worlds.len(),
            self.rejected.total,
            self.rejected.by_precheck
        );
        let _ = writeln!(s, "{:<32} {:>9} {:>9} {:>9}", "column", "min", "mean", "max");
        for (name, (lo, mean, hi)) in self.ranges() {
            let _ = writeln!(s, "{name:<32} {lo:>9.3} {mean:>9.3} {hi:>9.3}");
        }
        s
    }

    /// The folder's `README.md`.
    pub fn readme(&self) -> String {
        let p = &self.params;
        let l = Layout::new();
        let mut s = String::new();
        let _ = writeln!(s, "# BARN-like worlds, seed {} ({} set)\n", p.seed, seed_role(p.seed));
        let _ = writeln!(s, "Generated by sim_bridge {} with\n\n```sh\n{}\n```\n", env!("CARGO_PKG_VERSION"), p.command());
        let _ = writeln!(
            s,
            "The same command writes byte-identical files. Method: Perille et al. 2020, *Benchmarking Metric Ground Navigation* (BARN), \
             rebuilt for the TurtleBot3 burger; BARN's own 300 worlds are not used. A {GRID} x {GRID} cellular automaton ({} rule: \
             a cell becomes occupied with >= 5 of its 8 neighbours occupied, free with <= {}), fill drawn per world from `{}`, smoothing iterations from `{}`; \
             one cylinder per occupied cell; side walls of touching cylinders; an enclosed start area before the field and an open goal area after it.\n",
            p.rule.name(),
            p.rule.clear_max(),
            p.fill,
            p.smoothing
        );
        let _ = writeln!(
            s,
            "Scale: BARN's 0.15 m cells and 0.075 m cylinders (for a 0.43 m-wide Jackal) times 0.21 / 0.43 = {SCALE:.4}: cells of {CELL:.4} m, \
             cylinders of radius {:.4} m. Start ({:.3}, {:.3}) at rest facing +x, goal ({:.3}, {:.3}), {START_TO_GOAL} m straight ahead (BARN's distance), \
             time limit {TIME_LIMIT_S} s and no no-progress ending (BARN's protocol); one `[[task]]` per world. World {:.3} x {:.3} m.\n",
            CELL / 2.0,
            l.start.x,
            l.start.y,
            l.goal.x,
            l.goal.y,
            l.size.0,
            l.size.1
        );
        let _ = writeln!(
            s,
            "Kept: {} worlds, each with a path for the footprint (0.105 m + the expert's 0.045 m margin) by the expert's A* and by Theta*. \
             Rejected: {} candidates without one ({} of them ruled out by the cell pre-check, a necessary condition), each redrawn with the same fill and smoothing.\n",
            self.worlds.len(),
            self.rejected.total,
            self.rejected.by_precheck
        );
        let _ = writeln!(
            s,
            "`metrics.csv`: per world its fill, smoothing, attempts, occupied share after smoothing, the any-angle shortest path (m), the simulator's \
             SPL reference (m, a lower bound), BARN's five difficulty metrics along the shortest path through the field (lengths in cells of {CELL:.4} m), \
             and a combined difficulty (mean percentile rank of the five, oriented harder = larger; rank 1 and quintile 1 = easiest). \
             Definitions and approximations: `sim_bridge/src/barn_like.rs`.\n"
        );
        let _ = writeln!(s, "Seeds: 1000-1999 are tune sets, 2000-2999 test sets; choose nothing by looking at a test set.\n");
        let _ = writeln!(s, "| column | min | mean | max |\n|---|---|---|---|");
        for (name, (lo, mean, hi)) in self.ranges() {
            let _ = writeln!(s, "| {name} | {lo:.3} | {mean:.3} | {hi:.3} |");
        }
        s
    }

    /// Write the worlds, `metrics.csv` and `README.md` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), BarnLikeError> {
        let io = |path: PathBuf| move |source| BarnLikeError::Io { path: path.clone(), source };
        std::fs::create_dir_all(dir).map_err(io(dir.to_path_buf()))?;
        for w in &self.worlds {
            let path = dir.join(Self::file_name(w));
            std::fs::write(&path, &w.text).map_err(io(path.clone()))?;
        }
        let csv = dir.join("metrics.csv");
        std::fs::write(&csv, self.csv()).map_err(io(csv.clone()))?;
        let readme = dir.join("README.md");
        std::fs::write(&readme, self.readme()).map_err(io(readme.clone()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::run_expert_episode;
    use crate::world::load_world;

    fn small(count: usize, seed: u64) -> Params {
        Params { threads: 2, ..Params::new(count, seed) }
    }

    #[test]
    fn scale_and_layout_follow_barn() {
        assert!((SCALE - 0.21 / 0.43).abs() < 1e-12);
        assert!((CELL - 0.073256).abs() < 1e-6, "{CELL}");
        let l = Layout::new();
        assert!(((l.goal - l.start).norm() - START_TO_GOAL).abs() < 1e-9);
        // The start is 14.5 cells before the field's first column centre, as in BARN.
        assert!(((l.field.0.x + CELL / 2.0 - l.start.x) / CELL - 14.5).abs() < 1e-3);
        assert!(l.goal.x > l.field.1.x + 3.5, "the goal is beyond the lidar's view from the field");
    }

    #[test]
    fn choices_parse_ranges_and_lists() {
        assert_eq!(Choice::<f64>::parse("0.15..0.35").unwrap(), Choice::Range(0.15, 0.35));
        assert_eq!(Choice::<f64>::parse("0.15,0.2").unwrap(), Choice::List(vec![0.15, 0.2]));
        assert_eq!(Choice::<u32>::parse("2..=4").unwrap(), Choice::Range(2, 4));
        assert_eq!(Choice::<u32>::parse("3").unwrap(), Choice::List(vec![3]));
        assert!(Choice::<f64>::parse("0.3..0.1").is_err());
        assert!(Choice::<u32>::parse("two").is_err());
        let p = Params { fill: Choice::Range(0.1, 1.5), ..Params::new(3, 1) };
        assert!(p.validate().unwrap_err().to_string().contains("--fill"));
        assert_eq!(Choice::<f64>::Range(0.15, 0.3).to_string(), "0.15..0.3");
    }

    #[test]
    fn the_automaton_keeps_its_side_walls_and_the_rules_differ() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let c = cellular_automaton(0.25, 3, Rule::Barn, &mut rng);
        assert!(c[0].iter().all(|x| *x) && c[GRID - 1].iter().all(|x| *x));
        // BARN's rule clears a lone cell, fills a cell with 5 occupied neighbours.
        let mut cells = [[false; GRID]; GRID];
        cells[0] = [true; GRID];
        cells[GRID - 1] = [true; GRID];
        cells[10][10] = true;
        for (r, c) in [(20, 19), (20, 21), (21, 19), (21, 20), (21, 21)] {
            cells[r][c] = true;
        }
        assert_eq!(neighbours(&cells, 20, 20), 5);
        assert_eq!(neighbours(&cells, 1, 5), 3, "the side wall's three cells");
        assert_eq!(neighbours(&cells, 0, 0), 4, "3 beyond the wall, 1 beside it");
    }

    #[test]
    fn the_cave_rule_clears_more_than_barns() {
        let (mut barn, mut cave) = (0.0, 0.0);
        for seed in 0..20 {
            barn += inner_fill(&cellular_automaton(0.25, 3, Rule::Barn, &mut ChaCha8Rng::seed_from_u64(seed)));
            cave += inner_fill(&cellular_automaton(0.25, 3, Rule::Cave, &mut ChaCha8Rng::seed_from_u64(seed)));
        }
        println!("mean occupied share after 3 iterations from fill 0.25: barn rule {:.3}, cave rule {:.3}", barn / 20.0, cave / 20.0);
        assert!(cave < 0.5 * barn, "barn {barn} cave {cave}");
    }

    #[test]
    fn generated_worlds_load_are_feasible_and_measured() {
        let set = generate(&small(6, 1000)).unwrap();
        let dir = std::env::temp_dir().join(format!("barn_like_load_{}", std::process::id()));
        set.write(&dir).unwrap();
        let l = Layout::new();
        for w in &set.worlds {
            // The shipped loader reads the file; it has one 10 m task and BARN's time limit.
            let spec = load_world(dir.join(Set::file_name(w)).to_str().unwrap(), &dir).unwrap();
            assert_eq!(spec.name, w.name);
            assert_eq!(spec.tasks.len(), 1);
            let t = spec.tasks[0];
            let d = (t.goal[0] - t.start[0]).hypot(t.goal[1] - t.start[1]);
            assert!((d - 10.0).abs() <= 0.1, "{}: task {d} m", w.name);
            assert_eq!(spec.time_limit_s, Some(TIME_LIMIT_S));
            assert_eq!(spec.progress_window_s, Some(0.0), "BARN's protocol: the time limit only");
            // Feasible: the simulator sets up the task, and a path for the footprint exists.
            let mut sim = Sim::new(spec, SimConfig::default());
            sim.reset(0).unwrap();
            assert!(sim.shortest_path.is_finite() && sim.shortest_path >= 10.0 - 1e-6);
            assert!(sim.grid.any_angle(l.start, l.goal, planning_clearance()).is_some());
            assert!(w.path_length >= 10.0 - 1e-6 && w.path_length < 20.0, "{}", w.path_length);
            let m = w.metrics;
            assert!(m.all().iter().all(|x| x.is_finite()), "{m:?}");
            assert!(m.dist_closest_obstacle > 0.0 && m.dist_closest_obstacle < 15.0, "{m:?}");
            assert!(m.avg_visibility > 0.0 && m.avg_visibility < 45.0, "{m:?}");
            assert!((0.0..=16.0).contains(&m.dispersion), "{m:?}");
            assert!(m.characteristic_dimension > 0.0 && m.characteristic_dimension < 45.0, "{m:?}");
            assert!(m.tortuosity >= 1.0 && m.tortuosity < 3.0, "{m:?}");
        }
        let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
        assert_eq!(csv.lines().count(), 7);
        let ranks: std::collections::BTreeSet<usize> = set.difficulty.iter().map(|d| d.1).collect();
        assert_eq!(ranks, (1..=6).collect());
        println!("{}", set.summary());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_same_command_writes_byte_identical_files() {
        let dirs: Vec<PathBuf> = (0..2).map(|k| std::env::temp_dir().join(format!("barn_like_det_{}_{k}", std::process::id()))).collect();
        // One and two threads: the output does not depend on the thread count either.
        for (k, d) in dirs.iter().enumerate() {
            generate(&Params { threads: k + 1, ..small(4, 2000) }).unwrap().write(d).unwrap();
        }
        let mut names: Vec<_> = std::fs::read_dir(&dirs[0]).unwrap().map(|e| e.unwrap().file_name()).collect();
        names.sort();
        assert_eq!(names.len(), 4 + 2);
        for n in &names {
            assert_eq!(std::fs::read(dirs[0].join(n)).unwrap(), std::fs::read(dirs[1].join(n)).unwrap(), "{n:?}");
        }
        // Another seed, other worlds; the first worlds of a larger set are the same worlds.
        let other = generate(&small(1, 2001)).unwrap();
        let grid = |t: &str| t.lines().filter(|l| l.starts_with("#   ")).map(str::to_string).collect::<Vec<_>>();
        assert_ne!(grid(&other.worlds[0].text), grid(&std::fs::read_to_string(dirs[0].join("barn_like_2000_0.toml")).unwrap()));
        let first = generate_one(&small(4, 2000), 0).unwrap().0;
        assert_eq!(first.text, std::fs::read_to_string(dirs[0].join("barn_like_2000_0.toml")).unwrap());
        for d in dirs {
            let _ = std::fs::remove_dir_all(d);
        }
    }

    #[test]
    fn over_filled_settings_are_rejected_and_hopeless_ones_fail_with_a_named_error() {
        let dense = Params { fill: Choice::List(vec![0.3]), smoothing: Choice::List(vec![3]), ..small(3, 1001) };
        let set = generate(&dense).unwrap();
        println!("fill 0.3, 3 iterations: {:?} rejected for {} kept", set.rejected, set.worlds.len());
        assert!(set.rejected.total > 10 * set.worlds.len() as u32 && set.rejected.by_precheck <= set.rejected.total);
        assert_eq!(set.worlds.iter().map(|w| w.attempts - 1).sum::<u32>(), set.rejected.total);
        let hopeless = Params { fill: Choice::List(vec![0.6]), smoothing: Choice::List(vec![4]), max_attempts: 5, ..small(1, 1001) };
        let e = generate(&hopeless).unwrap_err().to_string();
        assert!(e.contains("world 0 of seed 1001") && e.contains("5 attempts") && e.contains("fill 0.6"), "{e}");
    }

    #[test]
    fn the_pre_check_never_rejects_a_feasible_world() {
        // Candidates at the feasibility edge: every one the planners accept passes the check.
        let (mut feasible, mut checked) = (0, 0);
        let layout = Layout::new();
        for seed in 0..150u64 {
            let cells = cellular_automaton(0.24, 2 + (seed % 3) as u32, Rule::Barn, &mut ChaCha8Rng::seed_from_u64(seed));
            let spec = WorldSpec::parse(&world_toml("c", &cells, 0.24, 2, Rule::Barn, "test"), Path::new("c.toml")).unwrap();
            if evaluate(&spec, &layout).is_some() {
                feasible += 1;
                assert!(may_be_feasible(&cells), "seed {seed}");
            } else {
                checked += may_be_feasible(&cells) as u32;
            }
        }
        println!("fill 0.24: {feasible} of 150 feasible; {checked} infeasible ones passed the pre-check");
        assert!((5..150).contains(&feasible));
    }

    #[test]
    fn metrics_of_an_empty_field_are_those_of_a_straight_corridor() {
        let cells = {
            let mut c = [[false; GRID]; GRID];
            c[0] = [true; GRID];
            c[GRID - 1] = [true; GRID];
            c
        };
        let text = world_toml("empty", &cells, 0.0, 0, Rule::Barn, "test");
        let spec = WorldSpec::parse(&text, Path::new("empty.toml")).unwrap();
        let (len, _, m) = evaluate(&spec, &Layout::new()).unwrap();
        assert!((len - 10.0).abs() < 1e-6, "{len}");
        assert!((m.tortuosity - 1.0).abs() < 1e-9, "{m:?}");
        // The corridor's centre line: 14.5 cells to each wall's centre, less the cylinder's
        // half cell and the C-space's 0.145 m.
        let expect = 14.0 - (planning_clearance() - METRIC_TOLERANCE) / CELL;
        assert!((m.dist_closest_obstacle - expect).abs() < 1e-2, "{m:?} vs {expect}");
        // Across the corridor 2 × that; near the field's ends a diagonal leaves the field
        // sooner (BARN counts to the map's edge too).
        assert!(m.characteristic_dimension > expect && m.characteristic_dimension <= 2.0 * expect + 1e-2, "{m:?}");
        // No obstacle within 3 cells anywhere: no wall along any dispersion ray.
        assert_eq!(m.dispersion, 0.0);
    }

    #[test]
    fn the_expert_solves_most_generated_worlds() {
        let set = generate(&small(6, 1002)).unwrap();
        let mut solved = 0;
        for w in &set.worlds {
            let mut sim = Sim::new(w.spec.clone(), SimConfig::default());
            assert_eq!((sim.cfg.episode.time_limit_s, sim.cfg.episode.progress_window_s), (TIME_LIMIT_S, 0.0));
            let r = run_expert_episode(&mut sim, 0, |_, _, _| {}).unwrap();
            println!("{}: {} in {:.1} s, drove {:.2} m (shortest {:.2} m)", w.name, r.outcome, r.sim_time_s, r.path_length_m, w.path_length);
            solved += (r.outcome == "success") as usize;
        }
        println!("expert: {solved}/{} BARN-like worlds solved", set.worlds.len());
        assert!(solved >= 4, "expert solved {solved}/6");
    }
}
