//! Grid planning shared by the simulator's expert and the runtime's route layer: a clearance
//! grid (distance to the nearest obstacle at each cell centre, capped), A* on it with a cost
//! that grows near obstacles, Theta* (any-angle shortest paths), line of sight, and a
//! Dijkstra cost-to-goal field. The simulator fills the grid from its exact geometry; the
//! runtime from an occupancy grid through [`clearance_from_occupancy`] (an exact Euclidean
//! distance transform). Pure: no IPC, no clock, no threads; only [`map_server`] reads and
//! writes files (ROS map_server maps, the one loader of the simulator and the route layer).

pub mod map_server;

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use nalgebra::Vector2;

/// A point in the plane (m).
pub type Vec2 = Vector2<f64>;

/// Clearance (m) at cell centres; values are capped at [`NavGrid::CAP`].
#[derive(Debug, Clone)]
pub struct NavGrid {
    pub resolution: f64,
    pub origin: Vec2,
    pub width: usize,
    pub height: usize,
    pub clearance: Vec<f32>,
}

const NEIGHBOURS: [(i64, i64, f64); 8] = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, std::f64::consts::SQRT_2),
    (1, -1, std::f64::consts::SQRT_2),
    (-1, 1, std::f64::consts::SQRT_2),
    (-1, -1, std::f64::consts::SQRT_2),
];

#[derive(Copy, Clone, PartialEq)]
struct Node {
    f: f64,
    idx: usize,
}
impl Eq for Node {}
impl Ord for Node {
    fn cmp(&self, o: &Self) -> Ordering {
        o.f.partial_cmp(&self.f).unwrap_or(Ordering::Equal).then(o.idx.cmp(&self.idx))
    }
}
impl PartialOrd for Node {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// A planned path: cell-centre way-points from start to goal and its geometric length.
#[derive(Debug, Clone, Default)]
pub struct Path {
    pub points: Vec<Vec2>,
    pub length: f64,
}

impl Path {
    /// The polyline through `points` and its length.
    fn through(points: Vec<Vec2>) -> Self {
        let length = points.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        Self { points, length }
    }
}

/// Cells from `s` to `g` along the parent links of a search that reached `g`.
fn trace_back(parent: &[usize], s: usize, g: usize) -> Vec<usize> {
    let mut cells = vec![g];
    while let Some(&last) = cells.last() {
        if last == s {
            break;
        }
        cells.push(parent[last]);
    }
    cells.reverse();
    cells
}

impl NavGrid {
    pub const CAP: f64 = 1.0;

    /// A grid over [lo, hi] at `resolution` whose clearance at each cell centre is
    /// `clearance(p)` (capped at [`NavGrid::CAP`]).
    pub fn from_fn(lo: Vec2, hi: Vec2, resolution: f64, clearance: impl Fn(Vec2) -> f64) -> Self {
        let width = ((hi.x - lo.x) / resolution).ceil() as usize;
        let height = ((hi.y - lo.y) / resolution).ceil() as usize;
        let mut field = vec![0f32; width * height];
        for row in 0..height {
            for col in 0..width {
                let p = lo + Vec2::new((col as f64 + 0.5) * resolution, (row as f64 + 0.5) * resolution);
                field[row * width + col] = clearance(p).min(Self::CAP) as f32;
            }
        }
        Self { resolution, origin: lo, width, height, clearance: field }
    }

    /// A grid of `width` × `height` cells from its clearance field (row-major, row 0 at
    /// `origin.y`); values above [`NavGrid::CAP`] are capped.
    pub fn from_clearance(origin: Vec2, resolution: f64, width: usize, height: usize, mut clearance: Vec<f32>) -> Self {
        assert_eq!(clearance.len(), width * height, "clearance field size");
        for c in &mut clearance {
            *c = c.min(Self::CAP as f32);
        }
        Self { resolution, origin, width, height, clearance }
    }

    pub fn cell(&self, p: Vec2) -> Option<(usize, usize)> {
        let c = ((p.x - self.origin.x) / self.resolution).floor();
        let r = ((p.y - self.origin.y) / self.resolution).floor();
        (c >= 0.0 && r >= 0.0 && (c as usize) < self.width && (r as usize) < self.height).then_some((c as usize, r as usize))
    }

    pub fn centre(&self, idx: usize) -> Vec2 {
        let (c, r) = (idx % self.width, idx / self.width);
        self.origin + Vec2::new((c as f64 + 0.5) * self.resolution, (r as f64 + 0.5) * self.resolution)
    }

    /// Bilinear interpolation of a per-cell field at `p` (cell centres are the samples).
    pub fn sample(&self, field: &[f32], p: Vec2) -> f64 {
        let fx = (p.x - self.origin.x) / self.resolution - 0.5;
        let fy = (p.y - self.origin.y) / self.resolution - 0.5;
        let x0 = fx.floor().clamp(0.0, (self.width - 1) as f64) as usize;
        let y0 = fy.floor().clamp(0.0, (self.height - 1) as f64) as usize;
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let tx = (fx - x0 as f64).clamp(0.0, 1.0);
        let ty = (fy - y0 as f64).clamp(0.0, 1.0);
        let g = |x: usize, y: usize| field[y * self.width + x] as f64;
        let a = g(x0, y0) * (1.0 - tx) + g(x1, y0) * tx;
        let b = g(x0, y1) * (1.0 - tx) + g(x1, y1) * tx;
        a * (1.0 - ty) + b * ty
    }

    /// Clearance at `p`, interpolated; 0 outside the grid.
    pub fn clearance_at(&self, p: Vec2) -> f64 {
        if self.cell(p).is_none() {
            return 0.0;
        }
        self.sample(&self.clearance, p)
    }

    fn passable(&self, idx: usize, min_clearance: f64) -> bool {
        self.clearance[idx] as f64 > min_clearance
    }

    fn step_cost(&self, idx: usize, base: f64, inflation: f64, penalty: f64) -> f64 {
        let c = self.clearance[idx] as f64;
        base * self.resolution * (1.0 + penalty * ((inflation - c).max(0.0) / inflation))
    }

    /// Dijkstra from `goal` over cells with clearance above `min_clearance`: cost to reach the
    /// goal from every cell (m, with a penalty for passing closer than `inflation`). `INFINITY`
    /// where the goal is unreachable.
    pub fn cost_to_goal(&self, goal: Vec2, min_clearance: f64, inflation: f64, penalty: f64) -> Vec<f32> {
        let mut cost = vec![f64::INFINITY; self.width * self.height];
        let mut heap = BinaryHeap::new();
        if let Some((c, r)) = self.cell(goal) {
            let g = r * self.width + c;
            cost[g] = (self.centre(g) - goal).norm();
            heap.push(Node { f: cost[g], idx: g });
        }
        while let Some(Node { f, idx }) = heap.pop() {
            if f > cost[idx] {
                continue;
            }
            let (c, r) = ((idx % self.width) as i64, (idx / self.width) as i64);
            for (dc, dr, base) in NEIGHBOURS {
                let (nc, nr) = (c + dc, r + dr);
                if nc < 0 || nr < 0 || nc >= self.width as i64 || nr >= self.height as i64 {
                    continue;
                }
                let n = nr as usize * self.width + nc as usize;
                if !self.passable(n, min_clearance) {
                    continue;
                }
                let nf = f + self.step_cost(n, base, inflation, penalty);
                if nf < cost[n] {
                    cost[n] = nf;
                    heap.push(Node { f: nf, idx: n });
                }
            }
        }
        cost.into_iter().map(|c| c as f32).collect()
    }

    /// A* from `start` to `goal` over cells with clearance above `min_clearance`, penalising
    /// cells closer than `inflation` (penalty 0 gives the geometric shortest grid path).
    pub fn astar(&self, start: Vec2, goal: Vec2, min_clearance: f64, inflation: f64, penalty: f64) -> Option<Path> {
        let (sc, sr) = self.cell(start)?;
        let (gc, gr) = self.cell(goal)?;
        let (s, g) = (sr * self.width + sc, gr * self.width + gc);
        let n = self.width * self.height;
        let mut cost = vec![f64::INFINITY; n];
        let mut parent = vec![usize::MAX; n];
        let mut heap = BinaryHeap::new();
        let h = |i: usize| (self.centre(i) - self.centre(g)).norm();
        cost[s] = 0.0;
        heap.push(Node { f: h(s), idx: s });
        while let Some(Node { f, idx }) = heap.pop() {
            if idx == g {
                break;
            }
            if f - h(idx) > cost[idx] + 1e-9 {
                continue;
            }
            let (c, r) = ((idx % self.width) as i64, (idx / self.width) as i64);
            for (dc, dr, base) in NEIGHBOURS {
                let (nc, nr) = (c + dc, r + dr);
                if nc < 0 || nr < 0 || nc >= self.width as i64 || nr >= self.height as i64 {
                    continue;
                }
                let m = nr as usize * self.width + nc as usize;
                if !self.passable(m, min_clearance) {
                    continue;
                }
                let nc_ = cost[idx] + self.step_cost(m, base, inflation, penalty);
                if nc_ < cost[m] {
                    cost[m] = nc_;
                    parent[m] = idx;
                    heap.push(Node { f: nc_ + h(m), idx: m });
                }
            }
        }
        if !cost[g].is_finite() {
            return None;
        }
        let mut points: Vec<Vec2> = trace_back(&parent, s, g).iter().map(|&i| self.centre(i)).collect();
        points[0] = start;
        *points.last_mut().expect("non-empty") = goal;
        Some(Path::through(points))
    }
}

impl NavGrid {
    /// True when the straight segment `a → b` keeps an interpolated clearance of at least
    /// `min_clearance` everywhere (sampled every quarter cell).
    pub fn line_of_sight(&self, a: Vec2, b: Vec2, min_clearance: f64) -> bool {
        let len = (b - a).norm();
        let n = (len / (self.resolution * 0.25)).ceil().max(1.0) as usize;
        (0..=n).all(|k| self.clearance_at(a + (b - a) * (k as f64 / n as f64)) >= min_clearance)
    }

    /// What A* would pay for driving along `points` (m, with the same near-obstacle penalty
    /// as [`NavGrid::astar`], taken at each segment's end), or `None` when any part of it
    /// comes closer than `min_clearance` to an obstacle. Compares a path planned earlier with a
    /// new plan on today's grid (the route layer keeps its path unless the new one is cheaper).
    pub fn path_cost(&self, points: &[[f64; 2]], min_clearance: f64, inflation: f64, penalty: f64) -> Option<f64> {
        let mut cost = 0.0;
        for w in points.windows(2) {
            let (a, b) = (Vec2::new(w[0][0], w[0][1]), Vec2::new(w[1][0], w[1][1]));
            if !self.line_of_sight(a, b, min_clearance) {
                return None;
            }
            let c = self.clearance_at(b);
            cost += (b - a).norm() * (1.0 + penalty * ((inflation - c).max(0.0) / inflation));
        }
        Some(cost)
    }

    /// The any-angle shortest path (Theta*, Nash et al. 2007) from `start` to `goal` for a
    /// disc that needs `min_clearance` from every obstacle: way-points are free cell centres,
    /// a node's parent may be any ancestor in line of sight. Its length is the reference
    /// "shortest path" of SPL and of the BARN score; unlike an 8-connected grid path (up to
    /// 8 % longer than the straight line) it is not longer than what a robot can drive.
    pub fn any_angle(&self, start: Vec2, goal: Vec2, min_clearance: f64) -> Option<Path> {
        let (sc, sr) = self.cell(start)?;
        let (gc, gr) = self.cell(goal)?;
        let (s, g) = (sr * self.width + sc, gr * self.width + gc);
        let n = self.width * self.height;
        // Way-points: the exact start and goal for their own cells, cell centres elsewhere.
        let point = |i: usize| if i == s { start } else if i == g { goal } else { self.centre(i) };
        let mut cost = vec![f64::INFINITY; n];
        let mut parent = vec![usize::MAX; n];
        let mut closed = vec![false; n];
        let mut heap = BinaryHeap::new();
        cost[s] = 0.0;
        parent[s] = s;
        heap.push(Node { f: (goal - start).norm(), idx: s });
        while let Some(Node { idx, .. }) = heap.pop() {
            if closed[idx] {
                continue;
            }
            closed[idx] = true;
            if idx == g {
                break;
            }
            let (c, r) = ((idx % self.width) as i64, (idx / self.width) as i64);
            for (dc, dr, _) in NEIGHBOURS {
                let (nc, nr) = (c + dc, r + dr);
                if nc < 0 || nr < 0 || nc >= self.width as i64 || nr >= self.height as i64 {
                    continue;
                }
                let m = nr as usize * self.width + nc as usize;
                if closed[m] || (m != g && !self.passable(m, min_clearance)) {
                    continue;
                }
                // Path 2 of Theta*: straight from the grandparent when it sees the neighbour.
                // Path 1 otherwise: from this node, if it sees the neighbour.
                let pp = parent[idx];
                let (from, via) = if pp != idx && self.line_of_sight(point(pp), point(m), min_clearance) {
                    (pp, cost[pp])
                } else if self.line_of_sight(point(idx), point(m), min_clearance) {
                    (idx, cost[idx])
                } else {
                    continue;
                };
                let nc_ = via + (point(m) - point(from)).norm();
                if nc_ < cost[m] - 1e-12 {
                    cost[m] = nc_;
                    parent[m] = from;
                    heap.push(Node { f: nc_ + (goal - point(m)).norm(), idx: m });
                }
            }
        }
        if !cost[g].is_finite() {
            return None;
        }
        Some(Path::through(trace_back(&parent, s, g).iter().map(|&i| point(i)).collect()))
    }
}


/// Exact Euclidean distance (m) from each cell centre to the nearest occupied cell centre,
/// minus half a cell (the obstacle's own extent), capped at `cap`; cells with no occupied
/// cell at all get `cap`. Felzenszwalb & Huttenlocher's two-pass lower envelope, O(cells).
/// `occupied` is row-major, `width` × `height`.
pub fn clearance_from_occupancy(occupied: &[bool], width: usize, height: usize, resolution: f64, cap: f64) -> Vec<f32> {
    assert_eq!(occupied.len(), width * height, "occupancy size");
    const INF: f64 = 1e20;
    let mut f = vec![0f64; width * height];
    for (d, &o) in f.iter_mut().zip(occupied) {
        *d = if o { 0.0 } else { INF };
    }
    let n = width.max(height);
    let (mut v, mut z, mut line, mut out) = (vec![0usize; n], vec![0f64; n + 1], vec![0f64; n], vec![0f64; n]);
    // Columns, then rows: squared distances in cells.
    for col in 0..width {
        for row in 0..height {
            line[row] = f[row * width + col];
        }
        edt_1d(&line[..height], &mut out[..height], &mut v, &mut z);
        for row in 0..height {
            f[row * width + col] = out[row];
        }
    }
    for row in 0..height {
        line[..width].copy_from_slice(&f[row * width..(row + 1) * width]);
        edt_1d(&line[..width], &mut out[..width], &mut v, &mut z);
        f[row * width..(row + 1) * width].copy_from_slice(&out[..width]);
    }
    f.iter().map(|&d2| if d2 >= INF / 2.0 { cap as f32 } else { ((d2.sqrt() - 0.5).max(0.0) * resolution).min(cap) as f32 }).collect()
}

/// One dimension of the squared distance transform (lower envelope of parabolas).
fn edt_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        let mut s;
        loop {
            let p = v[k];
            s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * q as f64 - 2.0 * p as f64);
            if s <= z[k] && k > 0 {
                k -= 1;
            } else {
                break;
            }
        }
        if s <= z[k] {
            // k == 0 and the new parabola dominates everywhere: replace it.
            v[0] = q;
            z[0] = f64::NEG_INFINITY;
            z[1] = f64::INFINITY;
            continue;
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    k = 0;
    for q in 0..n {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        d[q] = (q as f64 - p as f64).powi(2) + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The distance transform equals brute force on random occupancy.
    #[test]
    fn distance_transform_matches_brute_force() {
        let (w, h) = (23, 17);
        let mut seed = 12345u64;
        let mut occ = vec![false; w * h];
        for o in occ.iter_mut() {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            *o = (seed >> 33) % 11 == 0;
        }
        let got = clearance_from_occupancy(&occ, w, h, 0.05, 10.0);
        for r in 0..h {
            for c in 0..w {
                let best = (0..w * h).filter(|&i| occ[i]).map(|i| (((i % w) as f64 - c as f64).powi(2) + ((i / w) as f64 - r as f64).powi(2)).sqrt()).fold(f64::INFINITY, f64::min);
                let want = if best.is_finite() { ((best - 0.5).max(0.0) * 0.05).min(10.0) } else { 10.0 };
                assert!((got[r * w + c] as f64 - want).abs() < 1e-5, "cell ({c}, {r}): {} vs {want}", got[r * w + c]);
            }
        }
        assert!(clearance_from_occupancy(&[false; 6], 3, 2, 0.1, 1.0).iter().all(|&c| c == 1.0));
    }

    /// An 80 × 60 grid at 0.05 m (4 × 3 m) with a wall at x = 2.0 m open between y = 2.0 and
    /// 2.4 m: (width, height, resolution, grid).
    fn wall_with_gap() -> (usize, usize, f64, NavGrid) {
        let (w, h, res) = (80, 60, 0.05);
        let mut occ = vec![false; w * h];
        for r in 0..h {
            if !(40..48).contains(&r) {
                occ[r * w + 40] = true;
            }
        }
        (w, h, res, NavGrid::from_clearance(Vec2::zeros(), res, w, h, clearance_from_occupancy(&occ, w, h, res, NavGrid::CAP)))
    }

    /// A wall with a gap: A* and Theta* go through the gap, not through the wall.
    #[test]
    fn planners_find_the_gap_in_a_wall() {
        let (w, h, res, grid) = wall_with_gap();
        let (a, b) = (Vec2::new(0.5, 0.5), Vec2::new(3.5, 0.5));
        for path in [grid.astar(a, b, 0.1, 0.3, 2.0).unwrap(), grid.any_angle(a, b, 0.1).unwrap()] {
            assert!(path.points.iter().any(|p| p.y > 2.0 && p.y < 2.4 && (p.x - 2.0).abs() < 0.3), "through the gap at y 2.0–2.4");
            assert!(path.length > 4.0 && path.length < 6.0, "{}", path.length);
            for s in path.points.windows(2) {
                assert!(grid.line_of_sight(s[0], s[1], 0.09), "segment {s:?} clips the wall");
            }
        }
        // No gap, no path.
        let closed: Vec<bool> = (0..w * h).map(|i| i % w == 40).collect();
        let grid = NavGrid::from_clearance(Vec2::zeros(), res, w, h, clearance_from_occupancy(&closed, w, h, res, NavGrid::CAP));
        assert!(grid.astar(a, b, 0.1, 0.3, 2.0).is_none());
    }

    /// A path's cost: its length in the open, more near obstacles, none through them.
    #[test]
    fn path_cost_prices_the_clearance_and_refuses_a_path_through_a_wall() {
        let (_, _, _, grid) = wall_with_gap();
        let open = [[0.5, 2.8], [1.0, 2.8], [1.5, 2.8]];
        assert!((grid.path_cost(&open, 0.1, 0.3, 2.0).unwrap() - 1.0).abs() < 1e-9, "1 m in the open costs 1 m");
        // Along the wall at 0.2 m: inside the inflation, so dearer than its length.
        let near = [[1.825, 0.5], [1.825, 1.0], [1.825, 1.5]];
        let c = grid.path_cost(&near, 0.1, 0.3, 2.0).unwrap();
        assert!(c > 1.5 && c < 2.0, "{c}");
        assert!(grid.path_cost(&[[0.5, 0.5], [3.5, 0.5]], 0.1, 0.3, 2.0).is_none(), "through the wall");
        let through_gap = grid.astar(Vec2::new(0.5, 0.5), Vec2::new(3.5, 0.5), 0.1, 0.3, 2.0).unwrap();
        let pts: Vec<[f64; 2]> = through_gap.points.iter().map(|p| [p.x, p.y]).collect();
        assert!(grid.path_cost(&pts, 0.1, 0.3, 2.0).unwrap() >= through_gap.length);
    }
}
