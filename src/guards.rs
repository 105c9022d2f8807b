//! Guards applied to the policy's command before it goes out, in this order:
//!
//! 1. **non-finite** output → zero (`NonFinite`);
//! 2. **goal-heading tolerance** (stateful, like nav2's goal checker): inside the xy tolerance
//!    stop translating and turn to the goal heading (`AligningToGoal`); inside the yaw tolerance
//!    too, stop and latch "goal reached" until the goal changes (`GoalReached`). Once the xy
//!    tolerance was reached it stays reached, so the robot never spins around the goal;
//! 3. **velocity and acceleration limits** of the base (`Limited` when clipping changed it);
//! 4. **collision stop**: a return inside the corridor the footprint sweeps in the direction of
//!    travel (up to the stop distance ahead, footprint radius + margin to each side), or touching
//!    the footprint's front half, → no translation towards it (`CollisionStop`); turning in place
//!    stays allowed (the footprint is round). Braking is always allowed, so this comes after 3.
//!    If the policy then barely turns, the guard turns in place towards the freer side
//!    (`Escape`, its own status so evaluations show how often the guard, not the policy, steered).
//!
//! Stale or invalid input is handled before the policy runs (see `control`). Pure: no clock.

use crate::preprocess::wrap_angle;
use crate::wire::{CommandStatus, BEAMS};

/// Robot velocity and acceleration limits.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Limits {
    pub v_max: f64,
    pub v_min: f64,
    pub w_max: f64,
    pub acc_v: f64,
    pub acc_w: f64,
}

impl Limits {
    pub const BURGER: Limits = Limits { v_max: 0.22, v_min: 0.0, w_max: 2.84, acc_v: 2.5, acc_w: 3.2 };
}

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GuardConfig {
    /// Master switch for the goal and collision guards (limits and non-finite always apply).
    pub enabled: bool,
    pub xy_goal_tolerance: f64,
    pub yaw_goal_tolerance: f64,
    /// Proportional gain and cap of the in-place turn to the goal heading.
    pub align_gain: f64,
    pub align_w_max: f64,
    /// A return this far ahead (m, from the robot centre) inside the footprint's corridor stops translation.
    pub stop_distance: f64,
    /// Footprint radius (m) and the extra width each side of the corridor that is checked.
    pub footprint_radius: f64,
    pub side_margin: f64,
    /// While translation is blocked and the policy barely turns (|ω| below half of this),
    /// turn in place at this rate towards the freer side so the robot cannot stall facing an
    /// obstacle (a nav2-style spin recovery). 0 disables.
    pub escape_w: f64,
    pub limits: Limits,
    /// Control period (s), for the acceleration limit.
    pub dt: f64,
}

impl Default for GuardConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            xy_goal_tolerance: 0.15,
            yaw_goal_tolerance: 0.15,
            align_gain: 1.5,
            align_w_max: 1.2,
            stop_distance: 0.25,
            footprint_radius: 0.105,
            side_margin: 0.04,
            escape_w: 0.6,
            limits: Limits::BURGER,
            dt: 0.2,
        }
    }
}

/// Per-goal guard state (the goal checker latches), plus the beam direction table.
#[derive(Debug, Clone)]
pub struct GuardState {
    xy_reached: bool,
    goal_reached: bool,
    prev: (f64, f64),
    /// (cos, sin) of each beam angle for `dirs_for` = (angle_min, angle_increment): the
    /// collision check then needs no trigonometry per tick.
    dirs: [(f64, f64); BEAMS],
    dirs_for: (f32, f32),
    /// Turn direction of the current escape (kept while blocked, so it does not dither).
    escape_sign: f64,
}

impl Default for GuardState {
    fn default() -> Self {
        Self { xy_reached: false, goal_reached: false, prev: (0.0, 0.0), dirs: [(1.0, 0.0); BEAMS], dirs_for: (f32::NAN, f32::NAN), escape_sign: 0.0 }
    }
}

/// What the guards see besides the command.
pub struct GuardInput<'a> {
    /// Goal in the robot frame (x, y, θ).
    pub goal_robot: [f64; 3],
    pub ranges: &'a [f32; BEAMS],
    pub angle_min: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Guarded {
    pub v: f64,
    pub w: f64,
    pub status: CommandStatus,
}

impl GuardState {
    /// Forget the latches (new goal).
    pub fn reset(&mut self) {
        self.xy_reached = false;
        self.goal_reached = false;
    }

    /// The last command that went out (for the acceleration limit).
    pub fn set_previous(&mut self, v: f64, w: f64) {
        self.prev = (v, w);
    }

    pub fn goal_reached(&self) -> bool {
        self.goal_reached
    }

    /// Apply the guards to the policy's (v, ω).
    pub fn apply(&mut self, cfg: &GuardConfig, v: f64, w: f64, input: &GuardInput) -> Guarded {
        let mut status = CommandStatus::Policy;
        let (mut v, mut w) = (v, w);
        // 1. Non-finite policy output.
        if !(v.is_finite() && w.is_finite()) {
            v = 0.0;
            w = 0.0;
            status = CommandStatus::NonFinite;
        }
        // 2. Goal-heading tolerance.
        if cfg.enabled && status != CommandStatus::NonFinite {
            let [gx, gy, gth] = input.goal_robot;
            let d = gx.hypot(gy);
            if d < cfg.xy_goal_tolerance {
                self.xy_reached = true;
            }
            if self.goal_reached || (self.xy_reached && gth.abs() < cfg.yaw_goal_tolerance) {
                self.goal_reached = true;
                v = 0.0;
                w = 0.0;
                status = CommandStatus::GoalReached;
            } else if self.xy_reached {
                v = 0.0;
                w = (cfg.align_gain * wrap_angle(gth)).clamp(-cfg.align_w_max, cfg.align_w_max);
                status = CommandStatus::AligningToGoal;
            }
        }
        // 3. Velocity and acceleration limits (speeding up only).
        let l = &cfg.limits;
        let (pv, pw) = self.prev;
        let lim_v = accel_limit(v.clamp(l.v_min, l.v_max), pv, l.acc_v * cfg.dt);
        let lim_w = accel_limit(w.clamp(-l.w_max, l.w_max), pw, l.acc_w * cfg.dt);
        if (lim_v - v).abs() > 1e-9 || (lim_w - w).abs() > 1e-9 {
            if status == CommandStatus::Policy {
                status = CommandStatus::Limited;
            }
            v = lim_v;
            w = lim_w;
        }
        // 4. Collision stop in the direction of travel (braking bypasses the acceleration limit).
        if cfg.enabled && v.abs() > 1e-6 && self.obstacle_ahead(cfg, input, v > 0.0) {
            v = 0.0;
            status = CommandStatus::CollisionStop;
            if w.abs() < cfg.escape_w / 2.0 && cfg.escape_w > 0.0 {
                if self.escape_sign == 0.0 {
                    self.escape_sign = self.freer_side(input);
                }
                w = self.escape_sign * cfg.escape_w.min(l.w_max);
                status = CommandStatus::Escape;
            }
        } else {
            self.escape_sign = 0.0;
        }
        // Final invariant: finite and inside the limits, whatever happened above.
        if !(v.is_finite() && w.is_finite()) {
            v = 0.0;
            w = 0.0;
            status = CommandStatus::NonFinite;
        }
        v = v.clamp(l.v_min.min(0.0), l.v_max);
        w = w.clamp(-l.w_max, l.w_max);
        self.prev = (v, w);
        Guarded { v, w, status }
    }
}

/// Limit the change from `prev` to `step`, except when slowing down towards zero: a stop
/// (goal reached, stale input) must be a stop, and braking is always safe.
fn accel_limit(target: f64, prev: f64, step: f64) -> f64 {
    if target * prev >= 0.0 && target.abs() <= prev.abs() {
        target
    } else {
        target.clamp(prev - step, prev + step)
    }
}

impl GuardState {
    /// +1 (turn left) when the left half of the scan is freer than the right, else −1.
    /// No-return beams count as `range_max`.
    fn freer_side(&self, input: &GuardInput) -> f64 {
        let (mut left, mut right, mut nl, mut nr) = (0.0, 0.0, 0u32, 0u32);
        for (&r, &(_, s)) in input.ranges.iter().zip(&self.dirs) {
            let r = if r.is_finite() && r >= input.range_min && r <= input.range_max { r as f64 } else { input.range_max as f64 };
            if s > 1e-9 {
                left += r;
                nl += 1;
            } else if s < -1e-9 {
                right += r;
                nr += 1;
            }
        }
        if left / nl.max(1) as f64 >= right / nr.max(1) as f64 {
            1.0
        } else {
            -1.0
        }
    }

    /// Any valid return in the swept corridor ahead (or behind, when reversing), or within
    /// the footprint plus margin on that side.
    fn obstacle_ahead(&mut self, cfg: &GuardConfig, input: &GuardInput, forward: bool) -> bool {
        if self.dirs_for != (input.angle_min, input.angle_increment) {
            for (i, d) in self.dirs.iter_mut().enumerate() {
                let a = input.angle_min as f64 + i as f64 * input.angle_increment as f64;
                *d = (a.cos(), a.sin());
            }
            self.dirs_for = (input.angle_min, input.angle_increment);
        }
        let half_width = cfg.footprint_radius + cfg.side_margin;
        input.ranges.iter().zip(&self.dirs).any(|(&r, &(c, s))| {
            if !(r.is_finite() && r >= input.range_min && r <= input.range_max) {
                return false;
            }
            let r = r as f64;
            let x = if forward { r * c } else { -r * c };
            x > 0.0 && ((x <= cfg.stop_distance && (r * s).abs() <= half_width) || r <= half_width)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(goal: [f64; 3], ranges: &[f32; BEAMS]) -> GuardInput<'_> {
        GuardInput { goal_robot: goal, ranges, angle_min: 0.0, angle_increment: std::f32::consts::TAU / 360.0, range_min: 0.12, range_max: 3.5 }
    }

    fn free() -> [f32; BEAMS] {
        [f32::INFINITY; BEAMS]
    }

    #[test]
    fn passes_a_normal_command_and_limits_acceleration() {
        let cfg = GuardConfig::default();
        let mut g = GuardState::default();
        let r = free();
        let out = g.apply(&cfg, 0.2, 0.3, &input([2.0, 0.0, 0.0], &r));
        assert_eq!(out.status, CommandStatus::Policy);
        assert_eq!((out.v, out.w), (0.2, 0.3));
        // ω from 0.3 to -2.84 in one 0.2 s tick exceeds 3.2 rad/s²: clipped to 0.3 - 0.64.
        let out = g.apply(&cfg, 0.2, -2.84, &input([2.0, 0.0, 0.0], &r));
        assert_eq!(out.status, CommandStatus::Limited);
        assert!((out.w - (0.3 - 0.64)).abs() < 1e-9);
        let out = g.apply(&cfg, 5.0, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert!(out.v <= 0.22 && out.status == CommandStatus::Limited);
        // Reverse is not allowed by the default limits (the lidar-only policy cannot see behind safely).
        let out = g.apply(&cfg, -0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert!(out.v >= 0.0);
    }

    #[test]
    fn non_finite_output_becomes_zero() {
        let cfg = GuardConfig::default();
        let mut g = GuardState::default();
        let r = free();
        for (v, w) in [(f64::NAN, 0.1), (0.1, f64::INFINITY), (f64::NEG_INFINITY, f64::NAN)] {
            let out = g.apply(&cfg, v, w, &input([2.0, 0.0, 0.0], &r));
            assert_eq!((out.v, out.w, out.status), (0.0, 0.0, CommandStatus::NonFinite));
        }
    }

    #[test]
    fn goal_checker_is_stateful_and_never_spins() {
        let cfg = GuardConfig::default();
        let mut g = GuardState::default();
        let r = free();
        // Inside xy tolerance, heading off by 1 rad: turn in place towards it, no translation.
        g.set_previous(0.0, 0.0);
        let out = g.apply(&cfg, 0.2, -2.0, &input([0.05, 0.0, 1.0], &r));
        assert_eq!(out.status, CommandStatus::AligningToGoal);
        assert_eq!(out.v, 0.0);
        assert!(out.w > 0.0, "turns towards the goal heading, not with the policy");
        // Drifting slightly out of the xy tolerance keeps aligning (latched).
        let out = g.apply(&cfg, 0.2, 0.0, &input([0.2, 0.0, 0.5], &r));
        assert_eq!(out.status, CommandStatus::AligningToGoal);
        // Within yaw tolerance: stop and stay stopped whatever the policy says.
        let out = g.apply(&cfg, 0.2, 2.0, &input([0.05, 0.0, 0.05], &r));
        assert_eq!((out.v, out.w, out.status), (0.0, 0.0, CommandStatus::GoalReached));
        let out = g.apply(&cfg, 0.2, 2.0, &input([0.05, 0.0, 0.6], &r));
        assert_eq!(out.status, CommandStatus::GoalReached);
        assert_eq!((out.v, out.w), (0.0, 0.0));
        // A new goal resets the latch.
        g.reset();
        let out = g.apply(&cfg, 0.1, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!(out.status, CommandStatus::Policy);
    }

    #[test]
    fn collision_stop_blocks_translation_towards_an_obstacle_only() {
        let cfg = GuardConfig::default();
        let mut g = GuardState::default();
        g.set_previous(0.2, 0.0);
        let mut r = free();
        r[10] = 0.15; // 10° left of forward: 0.148 m ahead, 0.026 m to the side, in the corridor
        let out = g.apply(&cfg, 0.2, 0.5, &input([2.0, 0.0, 0.0], &r));
        assert_eq!(out.status, CommandStatus::CollisionStop);
        assert_eq!(out.v, 0.0);
        assert_eq!(out.w, 0.5, "turning away stays allowed");
        // Blocked and the policy does not turn: spin towards the freer side (here the right:
        // returns on the left).
        let mut r = free();
        r[0] = 0.15;
        r[20..120].fill(0.5);
        let mut g2 = GuardState::default();
        let out = g2.apply(&cfg, 0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status), (0.0, CommandStatus::Escape));
        assert!(out.w < 0.0 && (out.w.abs() - cfg.escape_w).abs() < 1e-9, "{out:?}");
        // Same distance but at 90°: not in the direction of travel.
        let mut r = free();
        r[90] = 0.15;
        r[60] = 0.4; // 0.2 m ahead but 0.35 m to the side: outside the corridor
        let out = g.apply(&cfg, 0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert!(!matches!(out.status, CommandStatus::CollisionStop | CommandStatus::Escape), "{out:?}");
        // 50° to the side at 0.14 m touches the footprint when driving on.
        let mut r = free();
        r[50] = 0.14;
        let out = g.apply(&cfg, 0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status), (0.0, CommandStatus::Escape), "blocked, and the policy does not turn: escape");
        // Blocked while the policy turns: a plain collision stop, the policy's turn kept.
        let out = g.apply(&cfg, 0.2, -0.8, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status), (0.0, CommandStatus::CollisionStop));
        // Readings below range_min are not returns (the sensor's blind zone).
        let mut r = free();
        r[0] = 0.05;
        let out = g.apply(&cfg, 0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert!(!matches!(out.status, CommandStatus::CollisionStop | CommandStatus::Escape), "{out:?}");
        // Disabled guards: passes (limits still apply).
        let off = GuardConfig { enabled: false, ..cfg };
        let mut r = free();
        r[0] = 0.15;
        let out = GuardState::default().apply(&off, 0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!(out.v, 0.2);
    }
}
