//! The rolling obstacle layer: an occupancy grid in the odom frame, a square window centred on
//! the robot that moves (by whole cells) when the robot nears its edge. Returns mark their
//! cell; each ray clears the cells it passed through (short of its return), so obstacles that
//! moved away fade. Unknown counts as free. Allocated once; no allocation per tick.

use e2enav_msgs::frames::wrap_angle;

use super::subgoal::ScanView;
use super::{PlanRequest, RouteConfig};

#[derive(Debug, Clone)]
pub struct ObstacleGrid {
    resolution: f64,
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
        Self { resolution: cfg.resolution_m, cells, origin: [-half, -half], home: [-half, -half], occupied: vec![false; cells * cells], scratch: vec![false; cells * cells], centred: false }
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
        let c = ((x - self.origin[0]) / self.resolution).floor();
        let r = ((y - self.origin[1]) / self.resolution).floor();
        let n = self.cells as f64;
        (c >= 0.0 && r >= 0.0 && c < n && r < n).then(|| r as usize * self.cells + c as usize)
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
    /// a neighbouring ray never erases a return of the same scan).
    pub fn observe(&mut self, pose: (f64, f64, f64), scan: &ScanView) {
        let (x, y, th) = pose;
        let step = self.resolution * 0.5;
        let dir = |i: usize| wrap_angle(th + scan.angle_min as f64 + i as f64 * scan.angle_increment as f64).sin_cos();
        for (i, &r) in scan.ranges.iter().enumerate() {
            let (s, c) = dir(i);
            let hit = scan.valid(r);
            let reach = if hit { r as f64 } else { scan.range_max as f64 };
            // Clear up to 1.5 cells short of the return, so a grazing ray does not erase a thin
            // obstacle that another beam marked.
            let clear_to = if hit { reach - 1.5 * self.resolution } else { reach };
            let mut d = step;
            while d < clear_to {
                if let Some(k) = self.index(x + d * c, y + d * s) {
                    self.occupied[k] = false;
                }
                d += step;
            }
        }
        for (i, &r) in scan.ranges.iter().enumerate() {
            if scan.valid(r) {
                let (s, c) = dir(i);
                if let Some(k) = self.index(x + r as f64 * c, y + r as f64 * s) {
                    self.occupied[k] = true;
                }
            }
        }
    }

    /// Whether the first 3 m of `path` ahead of the robot pass within `clearance` of a marked
    /// cell (the path was planned before the lidar saw that obstacle).
    pub fn blocks(&self, path: &[[f64; 2]], pose: (f64, f64, f64), clearance: f64) -> bool {
        if path.is_empty() {
            return false;
        }
        let start = super::subgoal::nearest_index(path, pose);
        let k = (clearance / self.resolution).ceil() as i64;
        let mut along = 0.0;
        for w in path[start..].windows(2) {
            along += ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            if along > 3.0 {
                break;
            }
            let p = w[1];
            for dr in -k..=k {
                for dc in -k..=k {
                    if self.is_occupied(p[0] + dc as f64 * self.resolution, p[1] + dr as f64 * self.resolution) {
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
}
