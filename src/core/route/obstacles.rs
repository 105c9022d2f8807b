//! The rolling obstacle layer: an occupancy grid in the odom frame, a square window centred on
//! the robot that moves (by whole cells) when the robot nears its edge. Returns mark their
//! cell; each ray clears the cells it passed through (short of its return), so obstacles that
//! moved away fade. Unknown counts as free. Allocated once; no allocation per tick.

use e2enav_msgs::frames::wrap_angle;
use e2enav_msgs::wire::BEAMS;

use super::subgoal::ScanView;
use super::{PlanRequest, RouteConfig};

#[derive(Debug, Clone)]
pub struct ObstacleGrid {
    resolution: f64,
    /// `1 / resolution`, computed once: [`cell_coord`] multiplies by it on every lookup.
    inv_resolution: f64,
    cells: usize,
    /// Odom-frame corner of cell (0, 0).
    origin: [f64; 2],
    /// `origin` as built, before the first recentring ([`ObstacleGrid::clear`] returns to it).
    home: [f64; 2],
    occupied: Vec<bool>,
    scratch: Vec<bool>,
    centred: bool,
}

impl ObstacleGrid {
    pub fn cells_for(cfg: &RouteConfig) -> usize {
        ((cfg.window_m / cfg.resolution_m).round() as usize).max(8)
    }

    pub fn new(cfg: &RouteConfig) -> Self {
        let cells = Self::cells_for(cfg);
        let half = cells as f64 * cfg.resolution_m / 2.0;
        Self { resolution: cfg.resolution_m, inv_resolution: 1.0 / cfg.resolution_m, cells, origin: [-half, -half], home: [-half, -half], occupied: vec![false; cells * cells], scratch: vec![false; cells * cells], centred: false }
    }

    /// A window whose cell corners lie on the lattice through `anchor` (a prior map's
    /// corner), so the planner can lay the two grids over each other cell for cell.
    pub fn anchored(cfg: &RouteConfig, anchor: [f64; 2]) -> Self {
        let mut g = Self::new(cfg);
        let snap = |o: f64, a: f64| a + ((o - a) / cfg.resolution_m).round() * cfg.resolution_m;
        g.origin = [snap(g.origin[0], anchor[0]), snap(g.origin[1], anchor[1])];
        g.home = g.origin;
        g
    }

    /// Forget everything seen and put the window back where it was built, so the grid is as
    /// a fresh one (no allocation).
    pub fn clear(&mut self) {
        self.occupied.fill(false);
        self.origin = self.home;
        self.centred = false;
    }

    fn index(&self, x: f64, y: f64) -> Option<usize> {
        cell_index(x, y, self.origin, self.resolution, self.inv_resolution, self.cells)
    }

    pub fn is_occupied(&self, x: f64, y: f64) -> bool {
        self.index(x, y).is_some_and(|i| self.occupied[i])
    }

    /// Occupied cells (for plots and tests).
    pub fn count_occupied(&self) -> usize {
        self.occupied.iter().filter(|&&o| o).count()
    }

    /// Keep the robot away from the window's edge: when it is within a quarter of the window
    /// of an edge (or on the first call), move the window by whole cells so it is centred
    /// again; what falls outside is forgotten.
    pub fn recentre(&mut self, x: f64, y: f64) {
        let size = self.cells as f64 * self.resolution;
        let (lo, hi) = (size / 4.0, size * 3.0 / 4.0);
        let (rx, ry) = (x - self.origin[0], y - self.origin[1]);
        if self.centred && (lo..=hi).contains(&rx) && (lo..=hi).contains(&ry) {
            return;
        }
        let half = size / 2.0;
        let dc = ((rx - half) / self.resolution).round() as i64;
        let dr = ((ry - half) / self.resolution).round() as i64;
        if !self.centred {
            // Nothing seen yet: just put the window around the robot.
            self.origin = [self.origin[0] + dc as f64 * self.resolution, self.origin[1] + dr as f64 * self.resolution];
            self.centred = true;
            return;
        }
        let n = self.cells as i64;
        self.scratch.fill(false);
        for r in 0..n {
            let sr = r + dr;
            if !(0..n).contains(&sr) {
                continue;
            }
            for c in 0..n {
                let sc = c + dc;
                if (0..n).contains(&sc) {
                    self.scratch[(r * n + c) as usize] = self.occupied[(sr * n + sc) as usize];
                }
            }
        }
        std::mem::swap(&mut self.occupied, &mut self.scratch);
        self.origin = [self.origin[0] + dc as f64 * self.resolution, self.origin[1] + dr as f64 * self.resolution];
    }

    /// Clear along the rays of a scan taken at `pose`, then mark its returns (in that order, so
    /// a neighbouring ray never erases a return of the same scan). Every tick, ≈ 35,000 points:
    /// the cells by [`cell_index`].
    pub fn observe(&mut self, pose: (f64, f64, f64), scan: &ScanView) {
        let inv = self.inv_resolution;
        self.walk_rays(pose, scan, |x, y, origin, res, cells| cell_index(x, y, origin, res, inv, cells));
    }

    /// The same walk with the cells by `floor` ([`floor_index`]): the reference `observe` must
    /// equal cell for cell (the unit test checks it; `cargo bench --bench route` times both).
    pub fn observe_plain(&mut self, pose: (f64, f64, f64), scan: &ScanView) {
        self.walk_rays(pose, scan, floor_index);
    }

    /// The ray walk itself: a point every half cell up to each return (or the range limit),
    /// cleared, then the returns marked; `cell` maps an odom point to its cell (`None` outside).
    #[inline]
    fn walk_rays(&mut self, pose: (f64, f64, f64), scan: &ScanView, cell: impl Fn(f64, f64, [f64; 2], f64, usize) -> Option<usize>) {
        let (x, y, th) = pose;
        // The grid's geometry in locals, so the walk is arithmetic and stores only.
        let (origin, res, cells) = (self.origin, self.resolution, self.cells);
        let occupied = &mut self.occupied[..];
        let step = res * 0.5;
        // Each beam's direction, once (the marking pass below needs it again).
        let mut dirs = [(0.0, 0.0); BEAMS];
        for (i, &r) in scan.ranges.iter().enumerate() {
            let (s, c) = wrap_angle(th + scan.angle_min as f64 + i as f64 * scan.angle_increment as f64).sin_cos();
            dirs[i] = (s, c);
            let hit = scan.valid(r);
            let reach = if hit { r as f64 } else { scan.range_max as f64 };
            // Clear up to 1.5 cells short of the return, so a grazing ray does not erase a thin
            // obstacle that another beam marked.
            let clear_to = if hit { reach - 1.5 * res } else { reach };
            let mut d = step;
            while d < clear_to {
                if let Some(k) = cell(x + d * c, y + d * s, origin, res, cells) {
                    occupied[k] = false;
                }
                d += step;
            }
        }
        for (&r, &(s, c)) in scan.ranges.iter().zip(&dirs) {
            if scan.valid(r) {
                if let Some(k) = cell(x + r as f64 * c, y + r as f64 * s, origin, res, cells) {
                    occupied[k] = true;
                }
            }
        }
    }

    /// Whether the first 3 m of `path` ahead of the robot pass within `clearance` of a marked
    /// cell (the path was planned before the lidar saw that obstacle). Measured as the planner
    /// measures clearance ([`e2enav_planning::clearance_from_occupancy`]: from a cell's centre
    /// to the nearest marked cell, centre distance less half a cell), so a path the planner
    /// found with at least `clearance` is not blocked by the cells it was planned on.
    pub fn blocks(&self, path: &[[f64; 2]], pose: (f64, f64, f64), clearance: f64) -> bool {
        if path.is_empty() {
            return false;
        }
        let start = super::subgoal::nearest_index(path, pose);
        // Marked cells whose centre is nearer than `clearance` + half a cell, in cells.
        let reach = clearance / self.resolution + 0.5;
        let k = reach.ceil() as i64;
        let n = self.cells as i64;
        let mut along = 0.0;
        for w in path[start..].windows(2) {
            along += ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            if along > 3.0 {
                break;
            }
            let p = w[1];
            let c0 = cell_coord(p[0] - self.origin[0], self.resolution, self.inv_resolution).floor() as i64;
            let r0 = cell_coord(p[1] - self.origin[1], self.resolution, self.inv_resolution).floor() as i64;
            for dr in -k..=k {
                for dc in -k..=k {
                    let (r, c) = (r0 + dr, c0 + dc);
                    if (dr * dr + dc * dc) as f64 >= reach * reach || !(0..n).contains(&r) || !(0..n).contains(&c) {
                        continue;
                    }
                    if self.occupied[(r * n + c) as usize] {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// Copy the grid into a plan request (its buffer is the same size: no allocation).
    pub fn copy_into(&self, req: &mut PlanRequest) {
        if req.occupied.len() == self.occupied.len() {
            req.occupied.copy_from_slice(&self.occupied);
        } else {
            req.occupied.clone_from(&self.occupied);
        }
        req.cells = self.cells;
        req.resolution = self.resolution;
        req.origin = self.origin;
    }
}

/// The cell of odom point (x, y) in a `cells` × `cells` grid with corner `origin` and cell size
/// `res` (`inv` = 1 / `res`), row-major; `None` outside: the cell floor((x − origin) / res) per
/// axis, exactly as that expression gives it, but cheaper, since [`ObstacleGrid::observe`]
/// asks for about 50,000 points per scan. See [`cell_coord`] for the quotient; then, as
/// floor(v) ≥ 0 ⇔ v ≥ 0 and floor(v) < n ⇔ v < n for a whole n, the range checks go on v itself
/// and truncation is the floor (no call to libm's `floor`: x86-64's baseline has no `roundsd`).
#[inline]
fn cell_index(x: f64, y: f64, origin: [f64; 2], res: f64, inv: f64, cells: usize) -> Option<usize> {
    let c = cell_coord(x - origin[0], res, inv);
    let r = cell_coord(y - origin[1], res, inv);
    let n = cells as f64;
    // On [0, n) the signed cast truncates as the unsigned one does, in fewer instructions.
    (c >= 0.0 && r >= 0.0 && c < n && r < n).then(|| r as i64 as usize * cells + c as i64 as usize)
}

/// A stand-in for `a / res` with the same floor and the same order against every whole number:
/// `a · inv` (a multiply instead of a division), unless that lies within `NEAR` of a whole
/// number or is large, where the division itself is returned. Why that is exact: `a · inv`
/// differs from the true quotient by at most 2 ulps and the rounded `a / res` by 1 more, so
/// below |q| = 1e9 (3 ulps < 4e-7) the two can only sit on different sides of a whole number
/// when `a · inv` is within `NEAR` = 1e-6 of it.
#[inline]
fn cell_coord(a: f64, res: f64, inv: f64) -> f64 {
    const NEAR: f64 = 1e-6;
    let q = a * inv;
    // NaN and infinities fail the first test; below 1e9 the cast is exact truncation.
    if !(q.abs() < 1e9) {
        return a / res;
    }
    let f = (q - (q as i64) as f64).abs();
    if f < NEAR || f > 1.0 - NEAR {
        a / res
    } else {
        q
    }
}

/// The cell as `floor((x − origin) / res)` gives it: the reference [`cell_index`] stands in for.
fn floor_index(x: f64, y: f64, o: [f64; 2], res: f64, cells: usize) -> Option<usize> {
    let c = ((x - o[0]) / res).floor();
    let r = ((y - o[1]) / res).floor();
    let n = cells as f64;
    (c >= 0.0 && r >= 0.0 && c < n && r < n).then(|| r as usize * cells + c as usize)
}

#[cfg(test)]
mod tests {
    use super::*;
    use e2enav_msgs::wire::BEAMS;

    fn scan(ranges: &[f32; BEAMS]) -> ScanView<'_> {
        ScanView { ranges, angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32, range_min: 0.12, range_max: 3.5 }
    }

    #[test]
    fn marks_returns_clears_rays_and_keeps_them_when_the_window_rolls() {
        let cfg = RouteConfig { enabled: true, resolution_m: 0.05, window_m: 8.0, ..RouteConfig::default() };
        let mut g = ObstacleGrid::new(&cfg);
        let mut r = [f32::INFINITY; BEAMS];
        r[0] = 1.0; // straight ahead
        r[90] = 3.4; // left, out of reach of the later scans
        g.recentre(0.0, 0.0);
        g.observe((0.0, 0.0, 0.0), &scan(&r));
        assert!(g.is_occupied(1.0, 0.0) && g.is_occupied(0.0, 3.4));
        assert_eq!(g.count_occupied(), 2);
        // Seen from elsewhere the return ahead is gone (the beam reaches 3 m through it).
        let mut r2 = [f32::INFINITY; BEAMS];
        r2[90] = 1.0; // from (1, −1) looking +x, beam 90 points +y to (1, 0): still there
        g.observe((1.0, -1.0, 0.0), &scan(&r2));
        assert!(g.is_occupied(1.0, 0.0));
        let r3 = [f32::INFINITY; BEAMS];
        g.observe((1.0, -1.0, std::f64::consts::FRAC_PI_2), &scan(&r3));
        assert!(!g.is_occupied(1.0, 0.0), "cleared by a ray that passed through");
        assert!(g.is_occupied(0.0, 3.4), "4.5 m away: beyond the rays");
        // Driving 3 m to the right rolls the window; the remembered return moves with it.
        g.recentre(3.0, 0.0);
        assert!(g.is_occupied(0.0, 3.4), "still known after the roll");
        g.recentre(9.0, 0.0);
        assert!(!g.is_occupied(0.0, 3.4), "outside the window now: forgotten");
    }

    /// After `clear` the grid is a fresh one: it lays its window, marks and plans exactly as
    /// a newly built grid does, wherever the robot had driven it to.
    #[test]
    fn a_cleared_grid_is_a_fresh_one() {
        let cfg = RouteConfig { enabled: true, resolution_m: 0.05, window_m: 8.0, ..RouteConfig::default() };
        let mut r = [f32::INFINITY; BEAMS];
        r[0] = 1.0;
        r[45] = 2.0;
        let mut used = ObstacleGrid::anchored(&cfg, [0.013, -0.021]);
        used.recentre(0.0, 0.0);
        used.observe((0.0, 0.0, 0.0), &scan(&r));
        used.recentre(5.0, 2.0);
        used.recentre(11.0, -3.0);
        used.observe((11.0, -3.0, 0.4), &scan(&r));
        assert!(used.count_occupied() > 0);
        used.clear();
        assert_eq!(used.count_occupied(), 0);
        let mut fresh = ObstacleGrid::anchored(&cfg, [0.013, -0.021]);
        for g in [&mut used, &mut fresh] {
            g.recentre(7.3, 1.1);
            g.observe((7.3, 1.1, -0.2), &scan(&r));
        }
        assert_eq!((used.origin, used.centred), (fresh.origin, fresh.centred));
        assert!(used.occupied == fresh.occupied && used.count_occupied() == 2);
    }

    #[test]
    fn a_marked_cell_on_the_path_blocks_it() {
        let cfg = RouteConfig { enabled: true, window_m: 8.0, ..RouteConfig::default() };
        let mut g = ObstacleGrid::new(&cfg);
        g.recentre(0.0, 0.0);
        let path: Vec<[f64; 2]> = (0..=40).map(|k| [k as f64 * 0.1, 0.0]).collect();
        assert!(!g.blocks(&path, (0.0, 0.0, 0.0), 0.06));
        let mut r = [f32::INFINITY; BEAMS];
        r[0] = 2.0;
        g.observe((0.0, 0.0, 0.0), &scan(&r));
        assert!(g.blocks(&path, (0.0, 0.0, 0.0), 0.06));
        // Only the 3 m ahead count: a path that reaches the mark after 3.5 m is not blocked yet.
        let long: Vec<[f64; 2]> = (0..=60).map(|k| [-1.5 + k as f64 * 0.1, 0.0]).collect();
        assert!(!g.blocks(&long, (-1.5, 0.0, 0.0), 0.06));
        assert!(g.blocks(&long, (-0.5, 0.0, 0.0), 0.06));
    }

    /// The check measures clearance as the planner does: a cell two cells off diagonally
    /// (0.141 m between centres, 0.091 m of clearance) leaves a path at 0.06 m passable, one
    /// cell off diagonally (0.046 m) blocks it. (It used to search the whole ±2-cell square, so
    /// every plan the planner's half-clearance fallback found in a tight gap was "blocked" at
    /// once and replanned every tick.)
    #[test]
    fn blocking_is_the_planners_clearance() {
        let cfg = RouteConfig { enabled: true, resolution_m: 0.05, window_m: 8.0, ..RouteConfig::default() };
        let mut g = ObstacleGrid::new(&cfg);
        g.recentre(0.0, 0.0);
        // Path points on cell centres along y = 0.025.
        let path: Vec<[f64; 2]> = (0..=20).map(|k| [0.025 + k as f64 * 0.05, 0.025]).collect();
        let mark = |g: &mut ObstacleGrid, x: f64, y: f64| {
            let i = g.index(x, y).unwrap();
            g.occupied[i] = true;
        };
        mark(&mut g, 0.525 + 0.10, 0.025 + 0.10);
        assert!(!g.blocks(&path, (0.0, 0.0, 0.0), 0.06), "two cells off diagonally: 0.091 m clear");
        assert!(g.blocks(&path, (0.0, 0.0, 0.0), 0.10), "but within 0.10 m");
        mark(&mut g, 0.525 + 0.05, 0.025 - 0.05);
        assert!(g.blocks(&path, (0.0, 0.0, 0.0), 0.06), "one cell off diagonally: 0.046 m");
    }

    /// Whatever the marks, a path the planner finds at some clearance is not blocked at that
    /// clearance on the grid it was planned on (random clutter, the planner's own A*).
    #[test]
    fn a_fresh_plan_is_never_blocked_by_the_grid_it_was_planned_on() {
        use e2enav_planning::{clearance_from_occupancy, NavGrid, Vec2};
        let cfg = RouteConfig { enabled: true, resolution_m: 0.05, window_m: 6.0, ..RouteConfig::default() };
        let mut rnd = lcg(5);
        let mut planned = 0;
        for _ in 0..40 {
            let mut g = ObstacleGrid::new(&cfg);
            g.recentre(0.0, 0.0);
            for _ in 0..250 {
                let (x, y) = ((rnd() - 0.5) * 5.0, (rnd() - 0.5) * 5.0);
                if x.hypot(y) > 0.3 && (x - 2.0).hypot(y) > 0.3 {
                    let i = g.index(x, y).unwrap();
                    g.occupied[i] = true;
                }
            }
            let n = g.cells;
            let grid = NavGrid::from_clearance(Vec2::new(g.origin[0], g.origin[1]), g.resolution, n, n, clearance_from_occupancy(&g.occupied, n, n, g.resolution, NavGrid::CAP));
            for clearance in [0.06, 0.12] {
                if let Some(p) = grid.astar(Vec2::new(0.0, 0.0), Vec2::new(2.0, 0.0), clearance, 0.35, 3.0) {
                    let path: Vec<[f64; 2]> = p.points.iter().map(|q| [q.x, q.y]).collect();
                    assert!(!g.blocks(&path, (0.0, 0.0, 0.0), clearance), "a plan at {clearance} m blocked by its own grid");
                    planned += 1;
                }
            }
        }
        assert!(planned > 20, "the clutter left paths to check ({planned})");
    }

    fn lcg(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// `cell_index` gives the cell `floor` gives: on and a few ulps either side of every cell
    /// border tried, at the grid's edges, for −0.0, NaN, infinities and huge values, over
    /// random points, for several cell sizes and corners.
    #[test]
    fn cell_index_is_the_floor_of_the_cell_coordinate() {
        let mut rnd = lcg(3);
        for (o, res, cells) in [([-12.013, -11.987], 0.05, 480usize), ([0.0, 0.0], 0.05, 480), ([-3.1, 7.7], 0.0733, 100), ([1e4, -1e4], 0.025, 2000), ([-0.5, -0.5], 0.1, 10)] {
            let inv = 1.0 / res;
            let mut probes: Vec<f64> = vec![-0.0, 0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MIN_POSITIVE, -f64::MIN_POSITIVE, 1e300, -1e300, o[0] + 1e12];
            for k in (-3i64..=3).chain((cells as i64 - 3)..=(cells as i64 + 3)).chain((0..200).map(|_| (rnd() * cells as f64) as i64)) {
                let mut b = o[0] + k as f64 * res;
                probes.push(b);
                for _ in 0..4 {
                    probes.push(b.next_up());
                    b = b.next_up();
                }
                let mut b = o[0] + k as f64 * res;
                for _ in 0..4 {
                    b = b.next_down();
                    probes.push(b);
                }
                probes.extend([o[0] + k as f64 * res + 1e-12, o[0] + k as f64 * res - 1e-12, o[0] + (k as f64 + 0.5) * res]);
            }
            let span = cells as f64 * res;
            probes.extend((0..20_000).map(|_| o[0] - 0.1 * span + rnd() * 1.2 * span));
            for (j, &x) in probes.iter().enumerate() {
                let y = probes[(j * 7919) % probes.len()] + (o[1] - o[0]);
                assert_eq!(cell_index(x, y, o, res, inv, cells), floor_index(x, y, o, res, cells), "x {x}, y {y}, res {res}");
                let y = x + (o[1] - o[0]);
                assert_eq!(cell_index(x, y, o, res, inv, cells), floor_index(x, y, o, res, cells), "x {x}, y {y}, res {res}");
            }
        }
    }

    /// `observe` marks and clears exactly the cells of the plain ray walk it replaced (a
    /// point every half cell, `floor` of the cell coordinate), over random scans and poses.
    #[test]
    fn observe_leaves_the_grid_the_plain_ray_walk_leaves() {
        let mut rnd = lcg(11);
        for (res, window) in [(0.05, 24.0), (0.05, 8.0), (0.0733, 6.0)] {
            let cfg = RouteConfig { enabled: true, resolution_m: res, window_m: window, ..RouteConfig::default() };
            let (mut fast, mut slow) = (ObstacleGrid::anchored(&cfg, [0.013, -0.021]), ObstacleGrid::anchored(&cfg, [0.013, -0.021]));
            for k in 0..60 {
                // Poses inside and near the window's edge (rays leave it), on cell borders too.
                let pose = if k % 10 == 0 { (res * (k as f64), -res * 3.0, 0.0) } else { ((rnd() - 0.5) * window * 0.9, (rnd() - 0.5) * window * 0.9, (rnd() - 0.5) * 7.0) };
                let mut ranges = [0f32; BEAMS];
                for r in ranges.iter_mut() {
                    let u = rnd();
                    *r = if u < 0.1 { f32::INFINITY } else if u < 0.12 { f32::NAN } else if u < 0.14 { 0.05 } else { (0.12 + rnd() * 3.5) as f32 };
                }
                let view = scan(&ranges);
                if k == 0 {
                    fast.recentre(pose.0, pose.1);
                    slow.recentre(pose.0, pose.1);
                }
                fast.observe(pose, &view);
                slow.observe_plain(pose, &view);
                assert_eq!((fast.origin, fast.count_occupied()), (slow.origin, slow.count_occupied()), "scan {k}, res {res}");
                assert!(fast.occupied == slow.occupied, "scan {k}, res {res}: the grids differ");
            }
            assert!(fast.count_occupied() > 100, "the scans marked cells");
        }
    }
}
