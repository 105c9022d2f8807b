//! The thesis's "expert operator": A* global path plus a Dynamic Window Approach local
//! planner with the burger's parameters, running on ground truth (the clearance grid).
//!
//! DWA samples (v, ω) inside the window reachable in one control period, rolls each pair
//! forward for `sim_time`, rejects rollouts that come closer than the footprint plus a
//! margin, and scores the rest by cost-to-goal (Dijkstra field), heading along the A* path,
//! obstacle proximity and speed. Inside the xy tolerance it turns in place to the goal yaw.

use crate::geometry::{wrap_angle, Vec2};
use crate::grid::{NavGrid, Path};
use crate::robot::{Limits, RobotState};

#[derive(Debug, Clone, Copy)]
pub struct DwaParams {
    pub limits: Limits,
    /// Max |ω| the planner samples (TurtleBot3 DWA: 2.75).
    pub max_vel_theta: f64,
    pub sim_time: f64,
    pub sim_dt: f64,
    pub vx_samples: usize,
    pub vth_samples: usize,
    /// Control period the dynamic window is computed for (s).
    pub control_dt: f64,
    pub radius: f64,
    /// Extra clearance a rollout must keep beyond the footprint (m): covers grid interpolation.
    pub safety_margin: f64,
    pub goal_bias: f64,
    pub heading_bias: f64,
    pub obstacle_bias: f64,
    pub speed_bias: f64,
    pub xy_goal_tolerance: f64,
    pub yaw_goal_tolerance: f64,
    /// Look-ahead along the A* path for the heading term (m).
    pub lookahead: f64,
}

impl Default for DwaParams {
    fn default() -> Self {
        Self {
            limits: Limits::BURGER,
            max_vel_theta: 2.75,
            sim_time: 1.5,
            sim_dt: 0.1,
            vx_samples: 20,
            vth_samples: 40,
            control_dt: 0.2,
            radius: crate::robot::BURGER_RADIUS,
            safety_margin: 0.045,
            goal_bias: 1.0,
            heading_bias: 0.12,
            obstacle_bias: 0.25,
            speed_bias: 0.4,
            xy_goal_tolerance: 0.08,
            yaw_goal_tolerance: 0.1,
            lookahead: 0.45,
        }
    }
}

/// Per-episode expert state: the global plan and the cost-to-goal field.
#[derive(Debug, Clone)]
pub struct Expert {
    pub params: DwaParams,
    pub path: Path,
    pub field: Vec<f32>,
    pub goal: Vec2,
    pub goal_theta: f64,
    /// Once inside the xy tolerance, stay in "align" mode (stateful like nav2's goal checker).
    aligning: bool,
}

impl Expert {
    /// Plan for a goal. `None` when the goal cannot be reached from `start`.
    pub fn plan(grid: &NavGrid, start: Vec2, goal: Vec2, goal_theta: f64, params: DwaParams) -> Option<Self> {
        let min_c = params.radius + params.safety_margin;
        let path = grid.astar(start, goal, min_c, 0.45, 2.0)?;
        let field = grid.cost_to_goal(goal, min_c, 0.45, 2.0);
        Some(Self { params, path, field, goal, goal_theta, aligning: false })
    }

    /// The expert's command for the current ground-truth state.
    pub fn command(&mut self, grid: &NavGrid, s: &RobotState) -> (f64, f64) {
        let p = &self.params;
        let to_goal = self.goal - s.pos();
        if to_goal.norm() < p.xy_goal_tolerance || (self.aligning && to_goal.norm() < p.xy_goal_tolerance * 3.0) {
            self.aligning = true;
            return self.align(s);
        }
        self.aligning = false;
        let dt = p.control_dt;
        let v_lo = (s.v - p.limits.acc_v * dt).max(0.0);
        let v_hi = (s.v + p.limits.acc_v * dt).min(p.limits.v_max);
        let w_lo = (s.w - p.limits.acc_w * dt).max(-p.max_vel_theta);
        let w_hi = (s.w + p.limits.acc_w * dt).min(p.max_vel_theta);
        let min_c = p.radius + p.safety_margin;
        let desired = self.desired_heading(s.pos());
        let here = grid.sample(&self.field, s.pos());
        let mut best: Option<(f64, f64, f64)> = None;
        let steps = (p.sim_time / p.sim_dt).round() as usize;
        for i in 0..p.vx_samples {
            let v = if p.vx_samples > 1 { v_lo + (v_hi - v_lo) * i as f64 / (p.vx_samples - 1) as f64 } else { v_hi };
            for j in 0..=p.vth_samples {
                let w = w_lo + (w_hi - w_lo) * j as f64 / p.vth_samples as f64;
                let mut r = RobotState { v, w, ..*s };
                let mut min_clear = f64::INFINITY;
                let mut ok = true;
                for _ in 0..steps {
                    crate::robot::arc_step(&mut r, p.sim_dt);
                    let c = grid.clearance_at(r.pos());
                    if c < min_c {
                        ok = false;
                        break;
                    }
                    min_clear = min_clear.min(c);
                }
                if !ok {
                    continue;
                }
                let end_cost = grid.sample(&self.field, r.pos());
                if !end_cost.is_finite() {
                    continue;
                }
                // Near the goal, aim the end point at the goal itself (no overshoot).
                let end_goal = (self.goal - r.pos()).norm();
                let goal_term = if here < 0.6 { end_goal } else { end_cost };
                let heading_err = wrap_angle(r.theta - self.desired_heading(r.pos())).abs();
                let heading_now = wrap_angle(s.theta + w * p.sim_time * 0.5 - desired).abs();
                let prox = ((0.35 - (min_clear - p.radius)).max(0.0)) / 0.35;
                let cost = p.goal_bias * goal_term + p.heading_bias * (heading_err + heading_now) + p.obstacle_bias * prox
                    - p.speed_bias * v * (heading_now.cos().max(0.0))
                    + 0.002 * w.abs();
                if best.is_none_or(|b| cost < b.0) {
                    best = Some((cost, v, w));
                }
            }
        }
        match best {
            Some((_, v, w)) => (v, w),
            // Nothing admissible: stop translating and turn towards the path (a circular
            // footprint can always turn in place).
            None => {
                let err = wrap_angle(desired - s.theta);
                (0.0, (2.0 * err).clamp(-1.5, 1.5))
            }
        }
    }

    fn align(&self, s: &RobotState) -> (f64, f64) {
        let err = wrap_angle(self.goal_theta - s.theta);
        if err.abs() < self.params.yaw_goal_tolerance {
            return (0.0, 0.0);
        }
        // P-control with a floor so it does not creep, bounded by what it can stop from.
        let stop_w = (2.0 * self.params.limits.acc_w * err.abs()).sqrt();
        let w = (1.8 * err.abs()).max(0.25).min(stop_w).min(1.8);
        (0.0, w * err.signum())
    }

    /// Heading towards the point `lookahead` metres further along the path from the path
    /// point nearest to `p`.
    fn desired_heading(&self, p: Vec2) -> f64 {
        let pts = &self.path.points;
        let mut nearest = 0;
        let mut best = f64::INFINITY;
        for (i, q) in pts.iter().enumerate() {
            let d = (q - p).norm_squared();
            if d < best {
                best = d;
                nearest = i;
            }
        }
        let mut acc = 0.0;
        let mut target = *pts.last().expect("path has points");
        for w in pts[nearest..].windows(2) {
            acc += (w[1] - w[0]).norm();
            if acc >= self.params.lookahead {
                target = w[1];
                break;
            }
        }
        let d = target - p;
        if d.norm() < 1e-6 {
            self.goal_theta
        } else {
            d.y.atan2(d.x)
        }
    }
}

/// The expert toward a goal that moves from step to step (the runtime's route subgoal, which
/// slides along its path as the robot drives): planned afresh when the goal moved more than
/// [`MovingGoalExpert::REPLAN_M`] or turned more than [`MovingGoalExpert::REPLAN_RAD`] since the
/// last plan, so the plan's state (the aligning latch at the goal) holds while the goal stays.
#[derive(Debug, Default)]
pub struct MovingGoalExpert {
    current: Option<Expert>,
    /// Plans made, failed ones included (a failed plan is tried again on the next step; the
    /// steps left without a command are counted where they are labelled: the server's
    /// `fallback_unreachable`).
    pub plans: u64,
}

impl MovingGoalExpert {
    /// A goal this much nearer or further (m) than the planned one is planned again.
    pub const REPLAN_M: f64 = 0.02;
    /// … or whose heading differs this much (rad).
    pub const REPLAN_RAD: f64 = 0.05;

    /// Forget the plan (a new episode).
    pub fn reset(&mut self) {
        self.current = None;
    }

    /// The expert's command in state `s` toward `goal` (world frame: x, y, heading); `None`
    /// when no path at the expert's clearance leads there from `s`.
    pub fn command(&mut self, grid: &NavGrid, s: &RobotState, goal: (f64, f64, f64), params: DwaParams) -> Option<(f64, f64)> {
        let g = Vec2::new(goal.0, goal.1);
        let stale = self.current.as_ref().is_none_or(|e| (e.goal - g).norm() > Self::REPLAN_M || wrap_angle(e.goal_theta - goal.2).abs() > Self::REPLAN_RAD);
        if stale {
            self.plans += 1;
            self.current = Expert::plan(grid, s.pos(), g, goal.2, params);
        }
        self.current.as_mut().map(|e| e.command(grid, s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Circle;
    use crate::world::World;

    /// A 6 × 4 m room with one post of radius 0.3 m at (3, 2).
    fn room() -> NavGrid {
        let mut w = World::from_parts("t".into(), (Vec2::new(0.0, 0.0), Vec2::new(6.0, 4.0)), Vec::new(), Vec::new(), None);
        w.add_circle(Circle { c: Vec2::new(3.0, 2.0), r: 0.3 });
        NavGrid::build(&w, 0.05)
    }

    #[test]
    fn a_moving_goal_expert_equals_a_fresh_plan_and_replans_only_when_the_goal_moves() {
        let grid = room();
        let s = RobotState { v: 0.1, w: 0.0, ..RobotState::at(1.0, 2.0, 0.0) };
        let params = DwaParams::default();
        let goal = (2.2, 2.6, 0.3);
        let mut moving = MovingGoalExpert::default();
        let fresh = Expert::plan(&grid, s.pos(), Vec2::new(goal.0, goal.1), goal.2, params).unwrap().command(&grid, &s);
        assert_eq!(moving.command(&grid, &s, goal, params), Some(fresh));
        // A goal 1 cm away and 0.01 rad turned keeps the plan …
        moving.command(&grid, &s, (goal.0 + 0.01, goal.1, goal.2 + 0.01), params).unwrap();
        assert_eq!(moving.plans, 1);
        // … one 5 cm away, or turned 0.2 rad, is planned again.
        moving.command(&grid, &s, (goal.0 + 0.05, goal.1, goal.2), params).unwrap();
        moving.command(&grid, &s, (goal.0 + 0.05, goal.1, goal.2 + 0.2), params).unwrap();
        assert_eq!(moving.plans, 3);
    }

    #[test]
    fn a_goal_inside_the_expert_clearance_has_no_command_and_is_planned_again() {
        let grid = room();
        let s = RobotState::at(1.0, 2.0, 0.0);
        let mut moving = MovingGoalExpert::default();
        // 0.35 m from the post's centre: 5 cm from its surface, inside the footprint plus margin.
        assert_eq!(moving.command(&grid, &s, (2.65, 2.0, 0.0), DwaParams::default()), None);
        assert_eq!(moving.plans, 1);
        // The next step plans again (nothing is kept from a failed plan).
        assert_eq!(moving.command(&grid, &s, (2.65, 2.0, 0.0), DwaParams::default()), None);
        assert_eq!(moving.plans, 2);
        moving.reset();
        assert!(moving.command(&grid, &s, (2.0, 1.0, 0.0), DwaParams::default()).is_some());
    }
}
