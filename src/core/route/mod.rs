//! The route layer: goals beyond the lidar's view. The learned policy stays the controller
//! (nav2 keeps planner and controller apart the same way); this layer gives it a **local
//! subgoal** inside its training range instead of the real goal:
//!
//! - [`obstacles`]: a rolling occupancy grid in the odom frame, recentred on the robot, that
//!   marks what the lidar has seen (returns) and clears what it has seen through (the rays).
//!   Unknown space counts as free: the layer works without a prior map (the BARN setting).
//! - [`prior`]: an optional prior map (`[route] map`, a map_server map; its frame is taken as
//!   the odom frame) under the rolling layer: plans cover the map's extent ∪ the window, and
//!   keep clear of both the map's obstacles and what the lidar has seen.
//! - [`plan`]: A* on that grid, inflated by the footprint with a cost that grows near
//!   obstacles (`e2enav_planning`, the planner the simulator's expert uses). It runs on a
//!   planner thread ([`PlannerPort`], implemented in `ports::planner`): the tick hands it a
//!   copy of the grid and takes the newest path when one is ready, never waiting. Where the
//!   robot stalled on the goal can be priced as well (`stall_mark_radius_m`, off by default).
//! - [`subgoal`]: the point on the path at the look-ahead (≤ `lookahead_m`, in line of sight on
//!   the current scan) with its heading along the path; the real goal pose for the last segment.
//!
//! Pure: the caller passes time, pose and scan; the thread lives in the ports.

pub mod obstacles;
pub mod prior;
pub mod subgoal;

use std::sync::Arc;

use e2enav_planning::{clearance_from_occupancy, NavGrid, Vec2};
use serde::Serialize;

use obstacles::ObstacleGrid;
pub use prior::PriorMap;

/// Validated `[route]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RouteConfig {
    pub enabled: bool,
    /// Cell size of the rolling grid (m).
    pub resolution_m: f64,
    /// Side of the rolling square window around the robot (m).
    pub window_m: f64,
    /// The planner keeps the footprint centre at least this far from seen obstacles (m) …
    pub min_clearance_m: f64,
    /// … and pays extra for passing closer than this (m), up to `1 + penalty` per metre.
    pub inflation_m: f64,
    pub penalty: f64,
    /// Subgoal distance along the path (m): inside the policies' training range (goals ≤ 3 m).
    pub lookahead_m: f64,
    /// Replan at least this often (ns), and whenever the path is blocked or a stall was seen.
    pub replan_period_ns: u64,
    /// Hysteresis: a periodic plan replaces the current path, while that is still passable
    /// and ends at the same goal, only if it costs at least this fraction less (0 = always
    /// take the newest plan). Without it two near-equal routes round a cluster flip at each
    /// replan as the lidar fills the grid, and the subgoal jumps between them.
    pub min_switch_saving: f64,
    /// Where the robot stalled on this goal the planner prices as if it passed an obstacle
    /// as close as it may (the full `penalty`), within this radius (m; 0 = off): the next
    /// plans prefer another passage over the one the policy could not get through, and still
    /// take it where there is no other.
    pub stall_mark_radius_m: f64,
    /// Keep the rolling grid's obstacles when a new goal arrives (a robot on a mission of
    /// goals, on odometry that stays continuous). Off: each goal starts with an empty grid, so
    /// a goal's run does not depend on what earlier goals saw — an evaluation's episodes (the
    /// simulator teleports the robot between them) give the same result in any shard, and an
    /// odometry reset between goals leaves no stale obstacles.
    pub keep_obstacles: bool,
}

/// Stall marks kept per goal (the oldest is dropped beyond this).
pub const STALL_MARKS: usize = 8;

impl Default for RouteConfig {
    fn default() -> Self {
        Self { enabled: false, resolution_m: 0.05, window_m: 24.0, min_clearance_m: 0.12, inflation_m: 0.35, penalty: 3.0, lookahead_m: 1.0, replan_period_ns: 1_000_000_000, min_switch_saving: 0.0, stall_mark_radius_m: 0.0, keep_obstacles: false }
    }
}

/// What the planner thread gets: a copy of the grid, the start and the goal (odom frame).
#[derive(Debug, Clone)]
pub struct PlanRequest {
    pub occupied: Vec<bool>,
    pub cells: usize,
    pub resolution: f64,
    /// Odom-frame position of cell (0, 0)'s corner.
    pub origin: [f64; 2],
    pub start: [f64; 2],
    pub goal: [f64; 2],
    /// The goal this request is for (a path for an older goal is dropped).
    pub goal_id: u64,
    /// The path the robot follows now, from its point nearest to the robot on (empty: none,
    /// or take the new plan regardless, as after a stall): kept unless the new plan is
    /// cheaper by `min_switch_saving`.
    pub current: Vec<[f64; 2]>,
    /// Where the robot stalled on this goal (odom frame): see `stall_mark_radius_m`.
    pub stall_marks: heapless::Vec<[f64; 2], STALL_MARKS>,
}

impl PlanRequest {
    /// A request buffer sized for `cfg` (allocated once, then reused; `current` grows at
    /// most to the longest path once per buffer).
    pub fn for_config(cfg: &RouteConfig) -> Self {
        let cells = ObstacleGrid::cells_for(cfg);
        Self { occupied: vec![false; cells * cells], cells, resolution: cfg.resolution_m, origin: [0.0; 2], start: [0.0; 2], goal: [0.0; 2], goal_id: 0, current: Vec::with_capacity(4096), stall_marks: heapless::Vec::new() }
    }
}

/// What a plan came to.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanOutcome {
    /// A new path (odom frame, start to goal).
    Path(Vec<[f64; 2]>),
    /// The request's current path is still passable and no new one saves enough: keep it.
    Kept,
    /// No path to the goal.
    NoPath,
}

/// What comes back: the outcome, for which goal, and how long planning took.
#[derive(Debug, Clone)]
pub struct PlanResult {
    pub outcome: PlanOutcome,
    pub goal_id: u64,
    pub plan_ns: u64,
}

/// Plan on a request (runs on the planner thread; allocates there, never on the tick).
/// The grid is the rolling window, or with a prior map the window ∪ the map's extent, the
/// clearance there the smaller of the two layers'. A goal outside that grid is replaced by
/// the nearest point inside it (unknown space is free, so the path heads that way and is
/// extended as the window rolls). With a current path in the request, that path is kept
/// while it is passable on this grid, ends at the same goal and the new plan does not cost
/// `min_switch_saving` less (both priced alike: [`NavGrid::path_cost`] from the start).
pub fn plan(req: &PlanRequest, cfg: &RouteConfig, prior: Option<&PriorMap>) -> PlanOutcome {
    let n = req.cells;
    let window = clearance_from_occupancy(&req.occupied, n, n, req.resolution, NavGrid::CAP);
    let (origin, w, h, mut clearance) = match prior {
        None => (Vec2::new(req.origin[0], req.origin[1]), n, n, window),
        Some(m) => {
            // Both layers lie on one lattice (the window is anchored at the map's corner):
            // the window's offset from the map in whole cells.
            let off = |o: f64, mo: f64| ((o - mo) / req.resolution).round() as i64;
            let (ox, oy) = (off(req.origin[0], m.origin[0]), off(req.origin[1], m.origin[1]));
            let (lx, ly) = (ox.min(0), oy.min(0));
            let (hx, hy) = ((ox + n as i64).max(m.width as i64), (oy + n as i64).max(m.height as i64));
            let (w, h) = ((hx - lx) as usize, (hy - ly) as usize);
            let mut clearance = vec![NavGrid::CAP as f32; w * h];
            for r in 0..m.height {
                let row = (r as i64 - ly) as usize * w + (-lx) as usize;
                clearance[row..row + m.width].copy_from_slice(&m.clearance[r * m.width..(r + 1) * m.width]);
            }
            for r in 0..n {
                let row = (oy - ly + r as i64) as usize * w + (ox - lx) as usize;
                for (c, v) in clearance[row..row + n].iter_mut().zip(&window[r * n..(r + 1) * n]) {
                    *c = c.min(*v);
                }
            }
            let origin = Vec2::new(m.origin[0] + lx as f64 * req.resolution, m.origin[1] + ly as f64 * req.resolution);
            (origin, w, h, clearance)
        }
    };
    mark_stalls(&mut clearance, origin, w, h, req, cfg);
    let grid = NavGrid::from_clearance(origin, req.resolution, w, h, clearance);
    let margin = 2.0 * req.resolution;
    let clamp = |v: f64, o: f64, cells: usize| v.clamp(o + margin, o + cells as f64 * req.resolution - margin);
    let goal = Vec2::new(clamp(req.goal[0], grid.origin.x, grid.width), clamp(req.goal[1], grid.origin.y, grid.height));
    let start = Vec2::new(req.start[0], req.start[1]);
    // A start already inside the clearance (pressed against an obstacle) may still leave.
    let new = grid.astar(start, goal, cfg.min_clearance_m, cfg.inflation_m, cfg.penalty).or_else(|| grid.astar(start, goal, cfg.min_clearance_m * 0.5, cfg.inflation_m, cfg.penalty));
    let new: Option<Vec<[f64; 2]>> = new.map(|p| p.points.iter().map(|q| [q.x, q.y]).collect());
    if let Some(keep_cost) = current_cost(req, &grid, goal, cfg) {
        let saves = |p: &[[f64; 2]]| grid.path_cost(p, 0.0, cfg.inflation_m, cfg.penalty).is_some_and(|c| c < (1.0 - cfg.min_switch_saving) * keep_cost);
        if !new.as_deref().is_some_and(saves) {
            return PlanOutcome::Kept;
        }
    }
    new.map_or(PlanOutcome::NoPath, PlanOutcome::Path)
}

/// Lower the clearance within `stall_mark_radius_m` of each stall mark to just above
/// `min_clearance_m`: passable, at the highest price per metre the planner knows.
fn mark_stalls(clearance: &mut [f32], origin: Vec2, w: usize, h: usize, req: &PlanRequest, cfg: &RouteConfig) {
    let r = cfg.stall_mark_radius_m;
    if r <= 0.0 {
        return;
    }
    let floor = (cfg.min_clearance_m + 0.5 * req.resolution) as f32;
    let res = req.resolution;
    for m in &req.stall_marks {
        let cell = |v: f64, o: f64, cells: usize| (((v - o) / res).floor() as i64).clamp(0, cells as i64 - 1) as usize;
        let (c0, c1) = (cell(m[0] - r, origin.x, w), cell(m[0] + r, origin.x, w));
        let (r0, r1) = (cell(m[1] - r, origin.y, h), cell(m[1] + r, origin.y, h));
        for row in r0..=r1 {
            for col in c0..=c1 {
                let (x, y) = (origin.x + (col as f64 + 0.5) * res, origin.y + (row as f64 + 0.5) * res);
                if (x - m[0]).hypot(y - m[1]) <= r {
                    let c = &mut clearance[row * w + col];
                    *c = c.min(floor);
                }
            }
        }
    }
}

/// The cost of driving on along the request's current path from the start, or `None` when
/// there is none to keep: hysteresis off, no current path, one that ends elsewhere (a far
/// goal's clamped end moves as the window rolls) or one no longer passable.
fn current_cost(req: &PlanRequest, grid: &NavGrid, goal: Vec2, cfg: &RouteConfig) -> Option<f64> {
    let (first, last) = (req.current.first()?, req.current.last()?);
    if cfg.min_switch_saving <= 0.0 || (last[0] - goal.x).hypot(last[1] - goal.y) > req.resolution {
        return None;
    }
    let join = grid.path_cost(&[req.start, *first], cfg.min_clearance_m, cfg.inflation_m, cfg.penalty)?;
    Some(join + grid.path_cost(&req.current, cfg.min_clearance_m, cfg.inflation_m, cfg.penalty)?)
}

/// Length of `path` from its point nearest to `pos` to its end, plus the step to that point.
fn remaining(path: &[[f64; 2]], pos: (f64, f64)) -> f64 {
    let j = subgoal::nearest_index(path, (pos.0, pos.1, 0.0));
    let along: f64 = path[j..].windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
    along + (path[j][0] - pos.0).hypot(path[j][1] - pos.1)
}

/// The planner as the core sees it. `ports::planner::ThreadPlanner` runs [`plan`] on a thread
/// of its own; [`InlinePlanner`] runs it at once (tests, offline replay).
pub trait PlannerPort {
    /// Hand a request over if the planner is idle: `fill` writes it into a reused buffer.
    /// Returns false (and does not call `fill`) while a plan is in progress.
    fn request(&mut self, fill: &mut dyn FnMut(&mut PlanRequest)) -> bool;
    /// The newest finished plan, if one arrived since the last call.
    fn poll(&mut self) -> Option<PlanResult>;
}

/// Plans synchronously inside `request` (deterministic: for tests and replays).
pub struct InlinePlanner {
    cfg: RouteConfig,
    prior: Option<Arc<PriorMap>>,
    buf: PlanRequest,
    done: Option<PlanResult>,
}

impl InlinePlanner {
    pub fn new(cfg: RouteConfig, prior: Option<Arc<PriorMap>>) -> Self {
        Self { cfg, prior, buf: PlanRequest::for_config(&cfg), done: None }
    }
}

impl PlannerPort for InlinePlanner {
    fn request(&mut self, fill: &mut dyn FnMut(&mut PlanRequest)) -> bool {
        fill(&mut self.buf);
        self.done = Some(PlanResult { outcome: plan(&self.buf, &self.cfg, self.prior.as_deref()), goal_id: self.buf.goal_id, plan_ns: 0 });
        true
    }
    fn poll(&mut self) -> Option<PlanResult> {
        self.done.take()
    }
}

/// Route state for the current goal.
pub struct RouteLayer {
    cfg: RouteConfig,
    grid: ObstacleGrid,
    /// The newest path for the current goal (odom frame).
    path: Vec<[f64; 2]>,
    path_goal_id: u64,
    last_request_ns: Option<u64>,
    replan_now: bool,
    /// The next request takes the new plan whatever it costs (after a stall).
    fresh_plan: bool,
    /// Where the robot stalled on this goal (newest last).
    stall_marks: heapless::HistoryBuf<[f64; 2], STALL_MARKS>,
    /// The planner's buffer of the newest path, kept for [`RouteLayer::take_new_path`].
    new_path: Option<Vec<[f64; 2]>>,
    /// Added to the path's remaining length so that [`RouteLayer::distance_to_go`] does not
    /// jump when a new path replaces the old one (m).
    to_go_offset: f64,
    /// Plans received, of those without a path, and of those that kept the current path.
    pub plans: u64,
    pub plans_failed: u64,
    pub plans_kept: u64,
    /// Planning time of the newest plan (ns).
    pub last_plan_ns: u64,
}

impl RouteLayer {
    /// `prior`: the map the planner plans on as well (the rolling grid then shares its cell
    /// lattice, and the path buffer is sized for paths across it).
    pub fn new(cfg: RouteConfig, prior: Option<&PriorMap>) -> Self {
        let window = ObstacleGrid::cells_for(&cfg);
        let (grid, capacity) = match prior {
            None => (ObstacleGrid::new(&cfg), 4096),
            // A grid path has at most a point per cell it crosses; 4 × (w + h) covers detours.
            Some(m) => (ObstacleGrid::anchored(&cfg, m.origin), (4 * (m.width + m.height + 2 * window)).max(4096)),
        };
        Self { cfg, grid, path: Vec::with_capacity(capacity), path_goal_id: 0, last_request_ns: None, replan_now: true, fresh_plan: false, stall_marks: heapless::HistoryBuf::new(), new_path: None, to_go_offset: 0.0, plans: 0, plans_failed: 0, plans_kept: 0, last_plan_ns: 0 }
    }

    /// How far the robot still has to go, for the progress checker: the length of the path
    /// from its point nearest to the robot on (plus the step to it), or the straight line
    /// while there is no path for `goal_id`. Continuous across replans (each new path is
    /// offset to the old one's value at the pose it arrived at), so a detour the map or the
    /// lidar forces is progress as long as the robot moves along it, and a robot that circles
    /// or stands still gains nothing from new plans.
    pub fn distance_to_go(&self, pos: (f64, f64), goal: (f64, f64), goal_id: u64) -> f64 {
        if self.path_goal_id != goal_id || self.path.is_empty() {
            return (goal.0 - pos.0).hypot(goal.1 - pos.1);
        }
        remaining(&self.path, pos) + self.to_go_offset
    }

    /// The newest path as the planner handed it over, once (for telemetry: moving it on
    /// costs no allocation on the tick). `None` when no new path arrived since the last call.
    pub fn take_new_path(&mut self) -> Option<Vec<[f64; 2]>> {
        self.new_path.take()
    }

    pub fn config(&self) -> &RouteConfig {
        &self.cfg
    }

    /// A new goal: forget the path and this goal's stall marks, and (unless `keep_obstacles`)
    /// the obstacles seen, so the goal starts as in a fresh runtime.
    pub fn reset(&mut self) {
        self.path.clear();
        self.path_goal_id = 0;
        self.to_go_offset = 0.0;
        self.replan_now = true;
        self.fresh_plan = false;
        self.last_request_ns = None;
        self.stall_marks.clear();
        if !self.cfg.keep_obstacles {
            self.grid.clear();
        }
    }

    /// Ask for a plan on the next tick, and take it even if the current path is still
    /// passable (a stall: the current path is not working).
    pub fn replan_soon(&mut self) {
        self.replan_now = true;
        self.fresh_plan = true;
    }

    /// A stall at `pos` (odom frame): replan as [`RouteLayer::replan_soon`], and price the
    /// place on this goal's next plans (`stall_mark_radius_m`).
    pub fn stalled_at(&mut self, pos: (f64, f64)) {
        self.replan_soon();
        self.stall_marks.write([pos.0, pos.1]);
    }

    /// Where the robot stalled on this goal (oldest first).
    pub fn stall_marks(&self) -> impl Iterator<Item = &[f64; 2]> {
        self.stall_marks.oldest_ordered()
    }

    pub fn path(&self) -> &[[f64; 2]] {
        &self.path
    }

    pub fn obstacles(&self) -> &ObstacleGrid {
        &self.grid
    }

    /// One tick: take in the scan, collect a finished plan, request a new one when due, and
    /// return the goal to give the policy (odom frame).
    #[allow(clippy::too_many_arguments)]
    pub fn update(&mut self, now_ns: u64, pose: (f64, f64, f64), goal: (f64, f64, f64), goal_id: u64, scan: &subgoal::ScanView, planner: &mut dyn PlannerPort) -> (f64, f64, f64) {
        self.grid.recentre(pose.0, pose.1);
        self.grid.observe(pose, scan);
        if let Some(r) = planner.poll() {
            if r.goal_id == goal_id {
                self.plans += 1;
                self.last_plan_ns = r.plan_ns;
                match r.outcome {
                    PlanOutcome::Path(p) => {
                        let before = self.distance_to_go((pose.0, pose.1), (goal.0, goal.1), goal_id);
                        self.path.clear();
                        self.path.extend_from_slice(&p);
                        self.path_goal_id = goal_id;
                        self.to_go_offset = before - remaining(&self.path, (pose.0, pose.1));
                        self.new_path = Some(p);
                    }
                    PlanOutcome::Kept => self.plans_kept += 1,
                    PlanOutcome::NoPath => self.plans_failed += 1,
                }
            }
        }
        let have_path = self.path_goal_id == goal_id && !self.path.is_empty();
        if have_path && self.grid.blocks(&self.path, pose, self.cfg.min_clearance_m * 0.5) {
            self.replan_now = true;
            self.fresh_plan = true;
        }
        let due = self.last_request_ns.is_none_or(|t| now_ns.saturating_sub(t) >= self.cfg.replan_period_ns);
        if due || self.replan_now || !have_path {
            let (grid, path, marks) = (&self.grid, &self.path, &self.stall_marks);
            // The current path travels with the request only where hysteresis can keep it.
            let keepable = have_path && !self.fresh_plan && self.cfg.min_switch_saving > 0.0;
            let current = if keepable { &path[subgoal::nearest_index(path, pose)..] } else { &[] };
            let sent = planner.request(&mut |req| {
                grid.copy_into(req);
                req.start = [pose.0, pose.1];
                req.goal = [goal.0, goal.1];
                req.goal_id = goal_id;
                req.current.clear();
                req.current.extend_from_slice(current);
                req.stall_marks.clear();
                req.stall_marks.extend(marks.oldest_ordered().copied());
            });
            if sent {
                self.last_request_ns = Some(now_ns);
                self.replan_now = false;
                self.fresh_plan = false;
            }
        }
        let path = if self.path_goal_id == goal_id { &self.path[..] } else { &[] };
        subgoal::choose(path, pose, goal, scan, self.cfg.lookahead_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use e2enav_msgs::wire::BEAMS;

    fn open_scan() -> ([f32; BEAMS], subgoal::ScanView<'static>) {
        let ranges = Box::leak(Box::new([f32::INFINITY; BEAMS]));
        (*ranges, subgoal::ScanView { ranges, angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32, range_min: 0.12, range_max: 3.5 })
    }

    #[test]
    fn a_far_goal_becomes_a_subgoal_inside_the_lookahead_along_the_plan() {
        let cfg = RouteConfig { enabled: true, lookahead_m: 2.0, ..RouteConfig::default() };
        let mut route = RouteLayer::new(cfg, None);
        let mut planner = InlinePlanner::new(cfg, None);
        let (_, scan) = open_scan();
        // Open space, goal 10 m ahead: the first tick has no path yet (straight-line fallback),
        // the second follows the plan; both 2 m ahead, heading along the way.
        for tick in 0..2 {
            let g = route.update(tick * 200_000_000, (0.0, 0.0, 0.0), (10.0, 0.0, 0.5), 1, &scan, &mut planner);
            assert!((g.0 - 2.0).abs() < 0.06 && g.1.abs() < 0.06 && g.2.abs() < 0.05, "tick {tick}: {g:?}");
        }
        assert_eq!((route.plans, route.plans_failed), (1, 0));
        // Within the look-ahead: the real goal pose.
        let g = route.update(400_000_000, (8.5, 0.0, 0.0), (10.0, 0.0, 0.5), 1, &scan, &mut planner);
        assert_eq!(g, (10.0, 0.0, 0.5));
    }

    /// A new goal forgets the obstacles seen for the last one (`keep_obstacles = false`, the
    /// shipped setting) or keeps them.
    #[test]
    fn a_new_goal_starts_with_an_empty_grid_unless_obstacles_are_kept() {
        let mut ranges = [f32::INFINITY; BEAMS];
        ranges[0] = 1.5;
        ranges[10] = 2.0;
        let scan = subgoal::ScanView { ranges: &ranges, angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32, range_min: 0.12, range_max: 3.5 };
        for keep in [false, true] {
            let cfg = RouteConfig { enabled: true, keep_obstacles: keep, ..RouteConfig::default() };
            let mut route = RouteLayer::new(cfg, None);
            let mut planner = InlinePlanner::new(cfg, None);
            route.update(0, (0.0, 0.0, 0.0), (5.0, 1.0, 0.0), 1, &scan, &mut planner);
            assert_eq!(route.obstacles().count_occupied(), 2);
            route.reset();
            assert_eq!(route.obstacles().count_occupied(), if keep { 2 } else { 0 }, "keep_obstacles = {keep}");
            assert!(route.path().is_empty());
        }
    }

    #[test]
    fn plans_go_around_what_the_lidar_has_seen() {
        let cfg = RouteConfig { enabled: true, ..RouteConfig::default() };
        let mut route = RouteLayer::new(cfg, None);
        let mut planner = InlinePlanner::new(cfg, None);
        // A wall 1.5 m ahead, from y = −3 to +0.5: returns on the beams that hit it.
        let mut ranges = [f32::INFINITY; BEAMS];
        for (i, r) in ranges.iter_mut().enumerate() {
            let a = (i as f64).to_radians();
            let (c, s) = (a.cos(), a.sin());
            if c > 0.1 {
                let d = 1.5 / c;
                let y = d * s;
                if (-3.0..=0.5).contains(&y) && d <= 3.5 {
                    *r = d as f32;
                }
            }
        }
        let scan = subgoal::ScanView { ranges: &ranges, angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32, range_min: 0.12, range_max: 3.5 };
        route.update(0, (0.0, 0.0, 0.0), (4.0, 0.0, 0.0), 7, &scan, &mut planner);
        route.update(1_000_000_000, (0.0, 0.0, 0.0), (4.0, 0.0, 0.0), 7, &scan, &mut planner);
        let path = route.path();
        assert!(!path.is_empty());
        // It passes the wall's open end (y > 0.5 + clearance) where it crosses x = 1.5.
        let crossing = path.windows(2).find(|w| w[0][0] <= 1.5 && w[1][0] >= 1.5).expect("crosses x = 1.5");
        assert!(crossing[0][1] > 0.6, "{crossing:?}");
        // A plan for another goal is dropped.
        let mut other = InlinePlanner::new(cfg, None);
        other.request(&mut |req| {
            route.obstacles().copy_into(req);
            req.start = [0.0, 0.0];
            req.goal = [-3.0, 0.0];
            req.goal_id = 99;
        });
        let before = route.path().to_vec();
        route.update(1_100_000_000, (0.0, 0.0, 0.0), (4.0, 0.0, 0.0), 7, &scan, &mut other);
        assert_eq!(route.path(), &before[..]);
    }

    #[test]
    fn distance_to_go_follows_the_route_and_does_not_jump_when_a_detour_is_planned() {
        let cfg = RouteConfig { enabled: true, ..RouteConfig::default() };
        let (mut route, mut planner) = (RouteLayer::new(cfg, None), InlinePlanner::new(cfg, None));
        let (_, open) = open_scan();
        let goal = (4.0, 0.0, 0.0);
        assert_eq!(route.distance_to_go((0.0, 0.0), (4.0, 0.0), 1), 4.0, "no path yet: the straight line");
        for t in [0, 1] {
            route.update(t, (0.0, 0.0, 0.0), goal, 1, &open, &mut planner);
        }
        let straight = route.distance_to_go((0.0, 0.0), (4.0, 0.0), 1);
        assert!((straight - 4.0).abs() < 1e-9, "{straight}");
        // The lidar sees a wall across the way: the new path is a detour, 1.5 m longer or so;
        // standing still, the robot is as far from done as before.
        let seen = wall_ranges(1.5, -2.0, 1.0);
        let scan = subgoal::ScanView { ranges: &seen, ..open };
        for t in [1_000_000_000, 1_000_000_001] {
            route.update(t, (0.0, 0.0, 0.0), goal, 1, &scan, &mut planner);
        }
        assert_eq!(route.plans, 2);
        let length: f64 = route.path().windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
        assert!(length > 5.0, "a detour: {length}");
        assert!((route.distance_to_go((0.0, 0.0), (4.0, 0.0), 1) - 4.0).abs() < 1e-9, "continuous across the replan");
        // A metre along the detour is a metre of progress, though it leads away from the goal.
        let p = route.path()[20];
        let along: f64 = route.path()[..=20].windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
        let d = route.distance_to_go((p[0], p[1]), (4.0, 0.0), 1);
        assert!((4.0 - d - along).abs() < 1e-9, "{d} after {along} m");
        // Another goal's distance is the straight line.
        assert_eq!(route.distance_to_go((0.0, 0.0), (3.0, 4.0), 2), 5.0);
    }

    /// A request on an 8 m window from (−4, −4) with the cells whose centre `occupied` says
    /// marked; start (0, 0), goal (4, 0).
    fn block_request(cfg: &RouteConfig, occupied: impl Fn(f64, f64) -> bool) -> PlanRequest {
        let mut req = PlanRequest::for_config(cfg);
        req.origin = [-4.0, -4.0];
        for r in 0..req.cells {
            for c in 0..req.cells {
                let (x, y) = (-4.0 + (c as f64 + 0.5) * 0.05, -4.0 + (r as f64 + 0.5) * 0.05);
                req.occupied[r * req.cells + c] = occupied(x, y);
            }
        }
        (req.start, req.goal) = ([0.0, 0.0], [4.0, 0.0]);
        req
    }

    /// The path's largest sideways excursion (signed y): which side of the block it takes.
    fn side(path: &[[f64; 2]]) -> f64 {
        path.iter().map(|q| q[1]).fold(0.0, |a: f64, y| if y.abs() > a.abs() { y } else { a })
    }

    /// A stall mark on the side of a block the plan took sends the next plan round the other
    /// side; with marks on both sides (nothing else to try) the goal still gets a path.
    #[test]
    fn a_stall_mark_sends_the_next_plan_round_the_other_side() {
        let cfg = RouteConfig { enabled: true, window_m: 8.0, stall_mark_radius_m: 0.5, ..RouteConfig::default() };
        // A 0.3 × 0.6 m block centred on (2, 0) between the start (0, 0) and the goal (4, 0),
        // a wall along y = ±1 so that each side is one passage.
        let mut req = block_request(&cfg, |x, y| ((x - 2.0).abs() < 0.15 && y.abs() < 0.3) || ((y.abs() - 1.0).abs() < 0.05 && (x - 2.0).abs() < 1.5));
        let PlanOutcome::Path(first) = plan(&req, &cfg, None) else { panic!("no path") };
        let s1 = side(&first);
        assert!(s1.abs() > 0.35, "round the block: {s1}");
        // Stalled in the passage it took: the other one now.
        req.stall_marks.push([2.0, 0.6 * s1.signum()]).unwrap();
        let PlanOutcome::Path(second) = plan(&req, &cfg, None) else { panic!("no path") };
        let s2 = side(&second);
        assert!(s2.signum() != s1.signum() && s2.abs() > 0.35, "the other side: {s1} then {s2}");
        // Off (radius 0): the marks change nothing.
        let off = RouteConfig { stall_mark_radius_m: 0.0, ..cfg };
        assert_eq!(plan(&req, &off, None), PlanOutcome::Path(first.clone()));
        // Both passages marked: still a path (a mark prices a place, it never closes it).
        req.stall_marks.push([2.0, -0.6 * s1.signum()]).unwrap();
        assert!(matches!(plan(&req, &cfg, None), PlanOutcome::Path(_)));
    }

    /// Hysteresis: of two routes round a block, the one being driven is kept; a much shorter
    /// one, a blocked current one, one for another end, or hysteresis off takes the new plan.
    #[test]
    fn a_passable_current_path_is_kept_unless_the_new_plan_saves_enough() {
        let cfg = RouteConfig { enabled: true, window_m: 8.0, min_switch_saving: 0.2, ..RouteConfig::default() };
        // A 0.3 × 0.6 m block centred on (2, 0), between the start (0, 0) and the goal (4, 0).
        let mut req = block_request(&cfg, |x, y| (x - 2.0).abs() < 0.15 && y.abs() < 0.3);
        let PlanOutcome::Path(first) = plan(&req, &cfg, None) else { panic!("no path") };
        let side = side(&first);
        assert!(side.abs() > 0.4, "round the block: {side}");
        // The same route mirrored onto the other side costs the same: kept.
        let mirrored: Vec<[f64; 2]> = first.iter().map(|p| [p[0], -p[1]]).collect();
        req.current = mirrored.clone();
        assert_eq!(plan(&req, &cfg, None), PlanOutcome::Kept);
        // A detour via y = 2.5 on that side: the new plan saves far more than 20 %.
        let sign = -side.signum();
        req.current = vec![[0.0, 0.0], [0.0, 2.5 * sign], [4.0, 2.5 * sign], [4.0, 0.0]];
        assert!(matches!(plan(&req, &cfg, None), PlanOutcome::Path(_)));
        // Through the block: not passable.
        req.current = vec![[0.0, 0.0], [4.0, 0.0]];
        assert!(matches!(plan(&req, &cfg, None), PlanOutcome::Path(_)));
        // Ending elsewhere (an older goal's clamped end).
        req.current = mirrored.iter().map(|p| [p[0] * 0.9, p[1]]).collect();
        assert!(matches!(plan(&req, &cfg, None), PlanOutcome::Path(_)));
        // Hysteresis off: always the newest plan.
        req.current = mirrored;
        assert!(matches!(plan(&req, &RouteConfig { min_switch_saving: 0.0, ..cfg }, None), PlanOutcome::Path(_)));
    }

    /// Through the layer: with hysteresis on, a periodic replan on the same grid keeps the
    /// path (the request carries it); a stall asks for a fresh plan, which is adopted.
    #[test]
    fn the_layer_sends_its_path_and_a_stall_takes_the_fresh_plan() {
        let cfg = RouteConfig { enabled: true, window_m: 8.0, min_switch_saving: 0.2, ..RouteConfig::default() };
        let (mut route, mut planner) = (RouteLayer::new(cfg, None), InlinePlanner::new(cfg, None));
        let (_, open) = open_scan();
        let goal = (3.0, 0.0, 0.0);
        for t in [0, 1] {
            route.update(t, (0.0, 0.0, 0.0), goal, 1, &open, &mut planner);
        }
        assert_eq!((route.plans, route.plans_kept), (1, 0));
        assert!(route.take_new_path().is_some());
        // One replan period later, same place, same (empty) grid: kept, no new path handed on.
        for t in [1_000_000_001, 1_000_000_002] {
            route.update(t, (0.0, 0.0, 0.0), goal, 1, &open, &mut planner);
        }
        assert_eq!((route.plans, route.plans_kept), (2, 1));
        assert!(route.take_new_path().is_none());
        // A stall: the next plan is taken whatever it costs, and the place is remembered.
        route.stalled_at((0.5, 0.0));
        for t in [1_000_000_003, 1_000_000_004] {
            route.update(t, (0.0, 0.0, 0.0), goal, 1, &open, &mut planner);
        }
        assert_eq!((route.plans, route.plans_kept), (3, 1));
        assert!(route.take_new_path().is_some());
        assert_eq!(planner.buf.stall_marks.as_slice(), &[[0.5, 0.0]]);
        // The newest STALL_MARKS are kept; a new goal forgets them.
        for k in 0..STALL_MARKS + 2 {
            route.stalled_at((k as f64, 0.0));
        }
        let kept: Vec<[f64; 2]> = route.stall_marks().copied().collect();
        assert_eq!(kept.len(), STALL_MARKS);
        assert_eq!((kept[0], kept[STALL_MARKS - 1]), ([2.0, 0.0], [(STALL_MARKS + 1) as f64, 0.0]));
        route.reset();
        assert_eq!(route.stall_marks().count(), 0);
    }

    /// Returns of a wall at x = `x` between `y0` and `y1`, seen from the origin facing +x.
    fn wall_ranges(x: f64, y0: f64, y1: f64) -> [f32; BEAMS] {
        let mut ranges = [f32::INFINITY; BEAMS];
        for (i, r) in ranges.iter_mut().enumerate() {
            let (s, c) = (i as f64).to_radians().sin_cos();
            if c > 0.1 && (y0..=y1).contains(&(x / c * s)) && x / c <= 3.5 {
                *r = (x / c) as f32;
            }
        }
        ranges
    }

    /// Where `path` first crosses the line x = `x` (its y there).
    fn crossing(path: &[[f64; 2]], x: f64) -> Option<f64> {
        path.windows(2).find(|w| w[0][0] <= x && w[1][0] >= x).map(|w| w[0][1])
    }

    #[test]
    fn a_prior_map_routes_around_a_wall_the_lidar_cannot_see_and_the_lidar_adds_what_the_map_lacks() {
        use e2enav_planning::map_server::OccupancyGrid;
        // A 16 × 8 m map from (−2, −4): a wall 0.2 m thick at x = 6 from y = −4 to 1, 6 m
        // ahead of the robot (beyond the 3.5 m lidar). The goal at x = 12 lies outside the
        // 8 m rolling window.
        let (w, h, res) = (320, 160, 0.05);
        let occupied = (0..w * h).map(|i| ((-2.0 + ((i % w) as f64 + 0.5) * res) - 6.0f64).abs() < 0.1 && -4.0 + ((i / w) as f64 + 0.5) * res < 1.0).collect();
        let map = OccupancyGrid { resolution: res, origin: Vec2::new(-2.0, -4.0), width: w, height: h, occupied };
        let cfg = RouteConfig { enabled: true, window_m: 8.0, ..RouteConfig::default() };
        let prior = Arc::new(PriorMap::new(&map, &cfg));
        let (_, open) = open_scan();
        let goal = (12.0, 0.0, 0.0);
        // Without the map: the lidar sees nothing, the plan ends at the window's edge.
        // Inline plans arrive on the tick after their request: each step is two ticks.
        let step = |route: &mut RouteLayer, planner: &mut InlinePlanner, t: u64, pose: (f64, f64, f64), scan: &subgoal::ScanView| {
            for dt in [0, 1_000_000] {
                route.update(t + dt, pose, goal, 1, scan, planner);
            }
        };
        let (mut plain, mut pp) = (RouteLayer::new(cfg, None), InlinePlanner::new(cfg, None));
        step(&mut plain, &mut pp, 0, (0.0, 0.0, 0.0), &open);
        assert!(plain.path().last().unwrap()[0] < 4.0, "{:?}", plain.path().last());
        // With it: to the real goal, round the wall's open end (y > 1 + the 0.12 m clearance).
        let (mut route, mut planner) = (RouteLayer::new(cfg, Some(&prior)), InlinePlanner::new(cfg, Some(prior.clone())));
        step(&mut route, &mut planner, 0, (0.0, 0.0, 0.0), &open);
        assert_eq!(route.path().last(), Some(&[12.0, 0.0]));
        let y = crossing(route.path(), 6.0).expect("crosses x = 6");
        assert!(y > 1.1, "through the wall the lidar cannot see: y {y}");
        // The lidar sees a wall the map lacks (x = 2, y from −1 to 2): the replan avoids it too.
        let seen = wall_ranges(2.0, -1.0, 2.0);
        let scan = subgoal::ScanView { ranges: &seen, ..open };
        step(&mut route, &mut planner, 1_000_000_000, (0.0, 0.0, 0.0), &scan);
        assert_eq!(route.plans, 2);
        let y2 = crossing(route.path(), 2.0).expect("crosses x = 2");
        assert!(!(-1.1..=2.1).contains(&y2), "through the wall the lidar saw: y {y2}");
        assert!(crossing(route.path(), 6.0).unwrap() > 1.1);
        // Lidar rays through the map's wall (an open scan from 1.5 m before it) clear nothing
        // of the map: the plan still goes round.
        step(&mut route, &mut planner, 2_000_000_000, (4.5, 0.0, 0.0), &open);
        assert_eq!(route.plans, 3);
        assert!(crossing(route.path(), 6.0).unwrap() > 1.1, "{:?}", crossing(route.path(), 6.0));
    }
}
