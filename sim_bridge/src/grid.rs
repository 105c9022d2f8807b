//! The expert's view of a world: a 0.05 m clearance grid (exact distance to the nearest
//! obstacle at each cell centre), A* on the inflated grid, and a Dijkstra cost-to-goal field
//! that the DWA scores its trajectories against.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::geometry::Vec2;
use crate::world::World;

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

    /// Rasterise the world's clearance at `resolution` over its bounds.
    pub fn build(world: &World, resolution: f64) -> Self {
        let (lo, hi) = world.bounds;
        let width = ((hi.x - lo.x) / resolution).ceil() as usize;
        let height = ((hi.y - lo.y) / resolution).ceil() as usize;
        let mut clearance = vec![0f32; width * height];
        for row in 0..height {
            for col in 0..width {
                let p = lo + Vec2::new((col as f64 + 0.5) * resolution, (row as f64 + 0.5) * resolution);
                clearance[row * width + col] = world.clearance_capped(p, Self::CAP).min(Self::CAP) as f32;
            }
        }
        Self { resolution, origin: lo, width, height, clearance }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::WorldSpec;
    use std::path::Path as FsPath;

    #[test]
    fn astar_goes_around_a_wall_and_field_agrees() {
        // 6 × 4 room with a wall from (3, 0) to (3, 3): the way round is over the top.
        let spec = WorldSpec::parse("name = \"w\"\nsize = [6, 4]\n[[wall]]\nfrom = [3, 0]\nto = [3, 3]\n", FsPath::new("t.toml")).unwrap();
        let world = spec.instantiate(0);
        let g = NavGrid::build(&world, 0.05);
        let (s, goal) = (Vec2::new(1.5, 1.0), Vec2::new(4.5, 1.0));
        let p = g.astar(s, goal, 0.15, 0.3, 0.0).unwrap();
        assert!(p.points.iter().any(|q| q.y > 3.0), "the path must pass above the wall end");
        // Lower bound: straight lines via the wall tip region (3, 3.05 + 0.15).
        let tip = Vec2::new(3.0, 3.2);
        let lb = (tip - s).norm() + (goal - tip).norm();
        assert!(p.length >= lb - 0.1 && p.length < lb * 1.1, "{} vs {lb}", p.length);
        for q in &p.points {
            assert!(world.clearance(*q) > 0.14);
        }
        let field = g.cost_to_goal(goal, 0.15, 0.3, 0.0);
        let at_start = g.sample(&field, s);
        assert!((at_start - p.length).abs() < 0.15, "{at_start} vs {}", p.length);
        // Blocked goal (inside the wall) is unreachable.
        assert!(g.astar(s, Vec2::new(3.0, 1.0), 0.15, 0.3, 0.0).is_none());
    }

    #[test]
    fn any_angle_is_straight_in_the_open_and_shorter_than_the_grid_path() {
        let spec = WorldSpec::parse("name = \"w\"\nsize = [6, 4]\n[[wall]]\nfrom = [3, 0]\nto = [3, 3]\n", FsPath::new("t.toml")).unwrap();
        let world = spec.instantiate(0);
        let g = NavGrid::build(&world, 0.05);
        // In the open, at an angle an 8-connected path cannot follow: the straight line.
        let (a, b) = (Vec2::new(0.7, 0.6), Vec2::new(2.3, 1.4));
        let p = g.any_angle(a, b, 0.1).unwrap();
        assert!((p.length - (b - a).norm()).abs() < 1e-9, "{} vs {}", p.length, (b - a).norm());
        assert!(g.astar(a, b, 0.1, 0.3, 0.0).unwrap().length > p.length + 0.05);
        // Round the wall tip: between the lower bound through the tip and the grid path.
        let (s, goal) = (Vec2::new(1.5, 1.0), Vec2::new(4.5, 1.0));
        let p = g.any_angle(s, goal, 0.15).unwrap();
        let tip = Vec2::new(3.0, 3.0 + 0.05 + 0.15);
        let lb = (tip - s).norm() + (goal - tip).norm();
        assert!(p.length >= lb - 0.08 && p.length <= g.astar(s, goal, 0.15, 0.3, 0.0).unwrap().length, "{} vs {lb}", p.length);
        for w in p.points.windows(2) {
            assert!(g.line_of_sight(w[0], w[1], 0.15));
        }
        assert!(g.any_angle(s, Vec2::new(3.0, 1.0), 0.15).is_none());
    }
}
