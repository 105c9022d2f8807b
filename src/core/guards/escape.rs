//! Stage `escape` (a nav2-style spin recovery): when an earlier stage (`collision_stop`,
//! `ttc`) blocked translation this tick and the policy barely turns (the ω it asked for, before
//! the acceleration limit, below half the escape rate), turn in place at the escape rate (capped
//! at the base's `w_max`), so the robot cannot stall facing an obstacle (`Escape`, its own
//! status so evaluations show how often the guard, not the policy, steered). Which way
//! (`side`): towards the freer side (shipped), or towards the goal the policy steers to (the
//! route layer's subgoal, else the goal; the freer side when that is nearly straight ahead) —
//! built because in a door the open room behind the robot is the freer side and the turn faced
//! it away from the door; on the tune sets it lost worlds (README), so it ships off. The side
//! is chosen once and kept while translation stays blocked, so the turn does not dither:
//! a policy turning the other way does not take the wheel back until translation is free (one
//! turning the escape's way at least half as fast does). The side is forgotten as soon as
//! translation is free again (and on a new goal). `w = 0` switches it off.
//!
//! Until stop 36 that hold came about by accident, through the acceleration limit: the stage
//! judged the limited ω, which an escape turn as the previous command holds near zero for any
//! turn the other way. It now judges the ω the policy asked for and holds the side on purpose
//! (measured: judging the asked ω without the hold solved 280 of the 300 BARN-like tune worlds
//! against 283; docs/experiments.md, the escape turn's hold).
//!
//! **Clear-out** (`contact_m > 0`): a turn in place does not help a robot pressed against an
//! obstacle (a return nearer than `contact_m` to its centre, a couple of centimetres from the
//! footprint): whichever way it faces the subgoal the obstacle is in the corridor ahead, the
//! policy turns back to it, and the robot turns on the spot until the progress checker gives
//! up (the BARN-like tune failures). Then, while translation is blocked, the stage turns the
//! nearest return round to the back (|bearing| ≥ [`BEHIND_RAD`]) and drives straight out at
//! `clear_v` until that return is [`RELEASE_MARGIN_M`] further off, the corridor ahead holds a
//! return, or [`MAX_CLEAR_TICKS`] ticks passed; then the policy has the robot again.

use super::{GuardStage, Scan, Tick};
use e2enav_msgs::wire::CommandStatus;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Config {
    /// Escape turn rate (rad/s); the policy's own turn counts as "barely" under half of it. 0 = off.
    pub w: f64,
    pub side: Side,
    /// Clear-out when translation is blocked and a return is nearer than this to the centre
    /// (m; 0 = off).
    pub contact_m: f64,
    /// Clear-out's straight drive (m/s).
    pub clear_v: f64,
}

/// Clear-out turns until the nearest return lies at least this far off the heading (rad) …
pub const BEHIND_RAD: f64 = 2.0 * std::f64::consts::FRAC_PI_3;
/// … and drives until it is this much further than `contact_m` (m) …
pub const RELEASE_MARGIN_M: f64 = 0.04;
/// … for at most this many ticks (3 s at 5 Hz) per clear-out.
pub const MAX_CLEAR_TICKS: u32 = 15;

/// Which way an escape turns (`guards.escape.side`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// Towards the larger mean range (left or right half of the scan).
    Freer,
    /// Towards the policy's goal, unless it lies within [`AHEAD_RAD`] of straight ahead (then
    /// as `Freer`: the goal is behind what blocks the robot, either way round may be shorter).
    TowardGoal,
}

crate::core::named_enum!(Side { Freer => "freer", TowardGoal => "toward_goal" });

/// A goal bearing within this of straight ahead (rad) says nothing about which way to turn.
pub const AHEAD_RAD: f64 = 0.15;

/// The status this stage sets when it acts.
pub const STATUS: CommandStatus = CommandStatus::Escape;

#[derive(Debug, Clone, Default)]
pub(crate) struct Escape {
    /// Turn direction of the current escape: +1 left, −1 right, 0 none chosen.
    side: f64,
    /// Ticks of the clear-out in progress (0: none).
    clearing: u32,
}

impl Escape {
    pub(crate) fn reset(&mut self) {
        self.side = 0.0;
        self.clearing = 0;
    }

    /// `w_max` is the base's turn rate limit (rad/s); `ahead` says whether collision_stop's
    /// corridor ahead holds a return (for clear-out's straight drive).
    pub(crate) fn apply(&mut self, cfg: &Config, w_max: f64, t: &mut Tick, scan: &Scan, ahead: &dyn Fn() -> bool) {
        if self.clear_out(cfg, w_max, t, scan, ahead) {
            return;
        }
        if !t.blocked {
            self.side = 0.0;
            return;
        }
        // The policy keeps the wheel while it turns at least half the escape rate (the ω it
        // asked for: the acceleration limit must not decide); once an escape turn has started,
        // only while it turns the escape's way, so the turn holds until translation is free.
        let policy_turns = if self.side == 0.0 { t.asked_w.abs() >= cfg.w / 2.0 } else { t.asked_w * self.side >= cfg.w / 2.0 };
        if !(cfg.w > 0.0) || policy_turns {
            return;
        }
        if self.side == 0.0 {
            self.side = match cfg.side {
                Side::TowardGoal => goal_side(scan.input.heading_goal).unwrap_or_else(|| freer_side(scan)),
                Side::Freer => freer_side(scan),
            };
        }
        t.set(GuardStage::Escape, t.v, self.side * cfg.w.min(w_max), STATUS);
    }

    /// Clear-out (module doc); true when it set the command this tick.
    fn clear_out(&mut self, cfg: &Config, w_max: f64, t: &mut Tick, scan: &Scan, ahead: &dyn Fn() -> bool) -> bool {
        // Off, or none in progress and nothing blocked: no need to look for the nearest return.
        if !(cfg.contact_m > 0.0 && cfg.w > 0.0) || (self.clearing == 0 && !t.blocked) {
            return false;
        }
        let Some((r, bearing)) = nearest(scan) else {
            self.clearing = 0;
            return false;
        };
        if self.clearing == 0 {
            if r >= cfg.contact_m {
                return false;
            }
        } else if r >= cfg.contact_m + RELEASE_MARGIN_M || self.clearing >= MAX_CLEAR_TICKS {
            self.clearing = 0;
            return false;
        }
        self.clearing += 1;
        if bearing.abs() >= BEHIND_RAD && !ahead() {
            t.set(GuardStage::Escape, cfg.clear_v, 0.0, STATUS);
        } else {
            // Turn the nearest return towards the back, the short way round.
            let away = if bearing >= 0.0 { -1.0 } else { 1.0 };
            t.set(GuardStage::Escape, 0.0, away * cfg.w.min(w_max), STATUS);
        }
        true
    }
}

/// The nearest return (scan and blind-zone memory): (range, bearing in the robot frame).
fn nearest(scan: &Scan) -> Option<(f64, f64)> {
    scan.returns().min_by(|a, b| a.0.total_cmp(&b.0)).map(|(r, c, s)| (r, s.atan2(c)))
}

/// +1 (turn left) when the goal (robot frame) lies to the left, −1 to the right; `None` within
/// [`AHEAD_RAD`] of straight ahead, or for a goal at the robot or not finite.
fn goal_side(goal: [f64; 3]) -> Option<f64> {
    let bearing = goal[1].atan2(goal[0]);
    (goal[0].hypot(goal[1]) > 1e-6 && bearing.is_finite() && bearing.abs() > AHEAD_RAD).then(|| bearing.signum())
}

/// +1 (turn left) when the left half of the scan is freer (larger mean range) than the right,
/// else −1. Beams without a valid return count as `range_max`; beams straight ahead or behind
/// belong to neither half.
fn freer_side(scan: &Scan) -> f64 {
    let input = scan.input;
    let (mut left, mut right, mut nl, mut nr) = (0.0, 0.0, 0u32, 0u32);
    for (&r, &(_, s)) in input.ranges.iter().zip(scan.dirs) {
        let r = if input.valid(r) { r as f64 } else { input.range_max as f64 };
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

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::super::{BeamDirs, GuardInput, GuardPipeline, GuardsConfig};
    use super::*;
    use e2enav_msgs::wire::BEAMS;

    /// Run the stage alone on a tick (blocked or not) with `ranges`.
    fn stage(e: &mut Escape, cfg: &Config, w_max: f64, blocked: bool, w: f64, ranges: &[f32; BEAMS]) -> Tick {
        stage_to(e, cfg, w_max, blocked, w, ranges, [2.0, 0.0, 0.0])
    }

    /// … with the policy steering to `heading_goal` (robot frame).
    fn stage_to(e: &mut Escape, cfg: &Config, w_max: f64, blocked: bool, w: f64, ranges: &[f32; BEAMS], heading_goal: [f64; 3]) -> Tick {
        let inp = GuardInput { heading_goal, ..input([2.0, 0.0, 0.0], ranges) };
        let mut d = BeamDirs::default();
        let scan = Scan { input: &inp, dirs: d.update(inp.angle_min, inp.angle_increment), extra: &[] };
        let mut t = Tick::new(0.0, w);
        t.blocked = blocked;
        e.apply(cfg, w_max, &mut t, &scan, &|| false);
        t
    }

    /// One return at `bearing_deg` (beam per degree, left positive) and `r` m.
    fn one_return(bearing_deg: i32, r: f32) -> [f32; BEAMS] {
        let mut ranges = free();
        ranges[bearing_deg.rem_euclid(BEAMS as i32) as usize] = r;
        ranges
    }

    /// Pressed against an obstacle ahead-left: clear-out turns it to the back the short way,
    /// drives straight out, and hands back once it is `RELEASE_MARGIN_M` further off; never
    /// longer than `MAX_CLEAR_TICKS`; off with `contact_m = 0`.
    #[test]
    fn clear_out_turns_a_pressed_obstacle_to_the_back_and_drives_away_from_it() {
        let mut cfg = GuardsConfig::default();
        cfg.escape.contact_m = 0.14;
        let mut p = GuardPipeline::new(cfg.clone());
        let goal = [2.0, 0.0, 0.0];
        // 0.125 m at 20° left: in the corridor ahead (collision stop), 2 cm off the footprint.
        // The policy turns left fast (a plain escape would not act): clear-out turns right.
        let out = p.apply(0.2, 1.0, &input(goal, &one_return(20, 0.125)));
        assert_eq!((out.v, out.w, out.status), (0.0, -0.6, STATUS), "{out:?}");
        // Turned: the return is behind-left now, translation free; the policy would turn back.
        let out = p.apply(0.2, 1.0, &input(goal, &one_return(130, 0.125)));
        assert_eq!((out.v, out.w, out.status), (0.05, 0.0, STATUS), "{out:?}");
        let out = p.apply(0.2, 1.0, &input(goal, &one_return(130, 0.17)));
        assert_eq!((out.v, out.w, out.status), (0.05, 0.0, STATUS), "{out:?}");
        // 0.19 m ≥ 0.14 + 0.04: the policy's command again.
        let out = p.apply(0.2, 1.0, &input(goal, &one_return(130, 0.19)));
        assert!(out.v == 0.2 && out.w > 0.5 && out.status != STATUS, "{out:?}");
        // Something in the corridor ahead while driving out: turn instead (never into it).
        let mut p = GuardPipeline::new(cfg.clone());
        p.apply(0.2, 1.0, &input(goal, &one_return(20, 0.125)));
        let mut both = one_return(-130, 0.125);
        both[0] = 0.15;
        let out = p.apply(0.2, 1.0, &input(goal, &both));
        let step = cfg.velocity_limiter.limits.acc_w * cfg.velocity_limiter.dt;
        assert!(out.v == 0.0 && (out.w - (-0.6 + step)).abs() < 1e-9 && out.status == STATUS, "left, from the right turn as fast as the acceleration limit allows: {out:?}");
        // Stuck where nothing releases it: at most MAX_CLEAR_TICKS ticks of clear-out.
        let mut p = GuardPipeline::new(cfg.clone());
        let ticks = (0..3 * MAX_CLEAR_TICKS).take_while(|_| p.apply(0.2, 1.0, &input(goal, &one_return(130, 0.125))).status == STATUS).count();
        assert_eq!(ticks, 0, "not blocked at the start: no clear-out");
        p.apply(0.2, 1.0, &input(goal, &one_return(20, 0.125)));
        let ticks = 1 + (0..3 * MAX_CLEAR_TICKS).take_while(|_| p.apply(0.2, 1.0, &input(goal, &one_return(130, 0.125))).status == STATUS).count();
        assert_eq!(ticks, MAX_CLEAR_TICKS as usize);
        // Off: the first tick is a plain collision stop (the policy turns fast enough).
        cfg.escape.contact_m = 0.0;
        let out = GuardPipeline::new(cfg).apply(0.2, 1.0, &input(goal, &one_return(20, 0.125)));
        assert!(out.v == 0.0 && out.w > 0.5 && out.status == super::super::collision_stop::STATUS, "{out:?}");
    }

    #[test]
    fn turns_to_the_freer_side_only_while_blocked_and_keeps_it() {
        let cfg = Config { w: 0.6, side: Side::Freer, contact_m: 0.0, clear_v: 0.05 };
        let mut e = Escape::default();
        let mut right_busy = free();
        right_busy[200..340].fill(0.4);
        let mut left_busy = free();
        left_busy[20..160].fill(0.4);
        // Not blocked: nothing.
        let t = stage(&mut e, &cfg, 2.84, false, 0.0, &right_busy);
        assert_eq!((t.w, t.status, t.changed_by), (0.0, CommandStatus::Policy, 0));
        // Blocked, not turning: left (the right is busy).
        let t = stage(&mut e, &cfg, 2.84, true, 0.1, &right_busy);
        assert_eq!((t.v, t.w, t.status, t.changed_by), (0.0, 0.6, STATUS, GuardStage::Escape.bit()));
        // Still blocked: the side is kept even though now the left is busier.
        let t = stage(&mut e, &cfg, 2.84, true, 0.0, &left_busy);
        assert_eq!(t.w, 0.6);
        // Blocked, the policy turns the escape's way (ω ≥ 0.3): its turn is kept, and so is the
        // side; turning the other way, however fast, it does not get the wheel back.
        let t = stage(&mut e, &cfg, 2.84, true, 0.3, &left_busy);
        assert_eq!((t.w, t.status), (0.3, CommandStatus::Policy));
        assert_eq!(stage(&mut e, &cfg, 2.84, true, 0.0, &left_busy).w, 0.6);
        let t = stage(&mut e, &cfg, 2.84, true, -1.5, &left_busy);
        assert_eq!((t.w, t.status), (0.6, STATUS));
        // Free again: the side is forgotten, the next escape chooses anew.
        stage(&mut e, &cfg, 2.84, false, 0.0, &left_busy);
        assert_eq!(stage(&mut e, &cfg, 2.84, true, 0.0, &left_busy).w, -0.6);
        // A new goal forgets it too.
        e.reset();
        assert_eq!(stage(&mut e, &cfg, 2.84, true, 0.0, &right_busy).w, 0.6);
        // Capped at w_max; w = 0 is off.
        let mut e = Escape::default();
        assert_eq!(stage(&mut e, &Config { w: 2.0, side: Side::Freer, contact_m: 0.0, clear_v: 0.05 }, 0.5, true, 0.0, &right_busy).w, 0.5);
        let t = stage(&mut Escape::default(), &Config { w: 0.0, side: Side::Freer, contact_m: 0.0, clear_v: 0.05 }, 2.84, true, 0.0, &right_busy);
        assert_eq!((t.w, t.status), (0.0, CommandStatus::Policy));
    }

    #[test]
    fn toward_goal_turns_to_the_goal_side_and_falls_back_to_the_freer_side_when_it_is_ahead() {
        let cfg = Config { w: 0.6, side: Side::TowardGoal, contact_m: 0.0, clear_v: 0.05 };
        // A door below-right, the open room on the left: freer is left, the goal is right.
        let mut right_busy = free();
        right_busy[200..340].fill(0.4);
        let t = stage_to(&mut Escape::default(), &cfg, 2.84, true, 0.0, &right_busy, [0.3, -1.0, -1.5]);
        assert_eq!((t.v, t.w, t.status), (0.0, -0.6, STATUS));
        assert_eq!(stage_to(&mut Escape::default(), &Config { side: Side::Freer, ..cfg }, 2.84, true, 0.0, &right_busy, [0.3, -1.0, -1.5]).w, 0.6);
        // Kept while blocked, even when the goal swings to the other side.
        let mut e = Escape::default();
        stage_to(&mut e, &cfg, 2.84, true, 0.0, &right_busy, [0.3, -1.0, 0.0]);
        assert_eq!(stage_to(&mut e, &cfg, 2.84, true, 0.0, &right_busy, [0.3, 1.0, 0.0]).w, -0.6);
        // Behind on the left: left (the shorter way round).
        assert_eq!(stage_to(&mut Escape::default(), &cfg, 2.84, true, 0.0, &free(), [-1.0, 0.2, 0.0]).w, 0.6);
        // Nearly straight ahead, at the robot, or not finite: the freer side (here left).
        for g in [[2.0, 0.2, 0.0], [2.0, -0.2, 0.0], [0.0, 0.0, 0.0], [f64::NAN, 1.0, 0.0]] {
            assert_eq!(stage_to(&mut Escape::default(), &cfg, 2.84, true, 0.0, &right_busy, g).w, 0.6, "{g:?}");
        }
        // Not blocked: nothing, whatever the goal.
        let t = stage_to(&mut Escape::default(), &cfg, 2.84, false, 0.0, &right_busy, [0.0, -1.0, 0.0]);
        assert_eq!((t.w, t.status), (0.0, CommandStatus::Policy));
    }

    #[test]
    fn freer_side_counts_missing_returns_as_range_max() {
        let inp_r = |r: &[f32; BEAMS]| {
            let inp = input([2.0, 0.0, 0.0], r);
            let mut d = BeamDirs::default();
            let dirs = *d.update(inp.angle_min, inp.angle_increment);
            let scan = Scan { input: &inp, dirs: &dirs, extra: &[] };
            freer_side(&scan)
        };
        // Symmetric: left wins the tie.
        assert_eq!(inp_r(&free()), 1.0);
        // Returns on the left at 3.4 m (short of range_max 3.5): the right is freer.
        let mut r = free();
        r[1..180].fill(3.4);
        assert_eq!(inp_r(&r), -1.0);
        // Straight ahead belongs to neither half.
        let mut r = free();
        r[0] = 0.2;
        assert_eq!(inp_r(&r), 1.0);
        // NaN and blind-zone readings on the left are free space: the left is freer than a
        // right side with returns at 3 m.
        let mut r = free();
        r[181..360].fill(3.0);
        r[1..90].fill(0.05);
        r[90..180].fill(f32::NAN);
        assert_eq!(inp_r(&r), 1.0);
    }

    #[test]
    fn a_ttc_stop_also_escapes() {
        // A return 0.3 m ahead: outside the collision corridor, within the TTC bound.
        let mut r = free();
        r[0] = 0.3;
        r[300..340].fill(0.5);
        let mut g = GuardPipeline::new(wide());
        g.set_previous(0.22, 0.0);
        let out = g.apply(0.22, 0.1, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.w, out.status), (0.0, 0.6, STATUS));
        assert_eq!(out.changed_by, GuardStage::Ttc.bit() | GuardStage::Escape.bit());
        // Turning fast enough: a plain TTC stop.
        let out = g.apply(0.22, 0.35, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.w, out.status), (0.0, 0.35, CommandStatus::TtcStop));
    }

    /// The test config, its ω step per tick (acc_w · dt), and a scan that blocks translation
    /// (a return 0.15 m ahead) with the right busier, so an escape turns left.
    fn blocked_left_freer() -> (GuardsConfig, f64, [f32; BEAMS]) {
        let cfg = wide();
        let step = cfg.velocity_limiter.limits.acc_w * cfg.velocity_limiter.dt;
        let mut r = free();
        r[0] = 0.15;
        r[300..340].fill(0.5);
        (cfg, step, r)
    }

    /// The stage judges the turn the policy asked for, not the acceleration-limited one: a
    /// policy turning hard one way, then the other, before any escape, keeps its turn (limited),
    /// where the limited ω alone (near zero) would have started an escape.
    #[test]
    fn a_policy_reversing_its_turn_is_judged_by_the_turn_it_asked_for() {
        let (cfg, step, r) = blocked_left_freer();
        let mut g = GuardPipeline::new(cfg.clone());
        g.set_previous(0.0, 0.6);
        let out = g.apply(0.2, -0.69, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status), (0.0, CommandStatus::CollisionStop), "{out:?}");
        assert!((out.w - (0.6 - step)).abs() < 1e-9, "the policy's turn, acceleration-limited: {out:?}");
        assert_eq!(out.changed_by & GuardStage::Escape.bit(), 0, "{out:?}");
        let out = g.apply(0.2, -0.69, &input([2.0, 0.0, 0.0], &r));
        assert!((out.w - (0.6 - 2.0 * step).max(-0.69)).abs() < 1e-9 && out.status == CommandStatus::CollisionStop, "{out:?}");
        // A policy that barely turns gets the escape turn, and then keeps it while blocked
        // even when it turns the other way.
        let out = g.apply(0.2, 0.1, &input([2.0, 0.0, 0.0], &r));
        assert_eq!(out.status, CommandStatus::Escape, "{out:?}");
        for _ in 0..4 {
            let out = g.apply(0.2, -1.0, &input([2.0, 0.0, 0.0], &r));
            assert!(out.status == CommandStatus::Escape && out.w > 0.0, "{out:?}");
        }
    }

    /// The escape turn runs after the velocity limiter, and still no faster a change from the
    /// last command than the acceleration limit allows: from a turn the other way it ramps.
    #[test]
    fn an_escape_turn_keeps_the_acceleration_limit() {
        let (cfg, step, r) = blocked_left_freer();
        let mut g = GuardPipeline::new(cfg.clone());
        g.set_previous(0.0, -0.5);
        let out = g.apply(0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status), (0.0, CommandStatus::Escape), "{out:?}");
        assert!((out.w - (-0.5 + step)).abs() < 1e-9, "limited from -0.5 towards +{}: {out:?}", cfg.escape.w);
        assert_ne!(out.changed_by & GuardStage::VelocityLimiter.bit(), 0, "{out:?}");
        let out = g.apply(0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.w, out.status), (cfg.escape.w, CommandStatus::Escape), "{out:?}");
    }

    /// Ported from the single-function guards (the escape part of the collision-stop test),
    /// through the whole pipeline.
    #[test]
    fn collision_stop_escapes_when_the_policy_does_not_turn() {
        let cfg = wide();
        let mut g = GuardPipeline::new(cfg.clone());
        // Blocked and the policy does not turn: spin towards the freer side (here the right:
        // returns on the left).
        let mut r = free();
        r[0] = 0.15;
        r[20..120].fill(0.5);
        let mut g2 = GuardPipeline::new(cfg.clone());
        let out = g2.apply(0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status), (0.0, CommandStatus::Escape));
        assert!(out.w < 0.0 && (out.w.abs() - cfg.escape.w).abs() < 1e-9, "{out:?}");
        // 50° to the side at 0.14 m touches the footprint when driving on.
        let mut r = free();
        r[50] = 0.14;
        g.set_previous(0.2, 0.0);
        let out = g.apply(0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status), (0.0, CommandStatus::Escape), "blocked, and the policy does not turn: escape");
        // Blocked while the policy turns: a plain collision stop, the policy's turn kept.
        let out = g.apply(0.2, -0.8, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status), (0.0, CommandStatus::CollisionStop));
        // Disabled guards: no escape either.
        let mut r = free();
        r[0] = 0.15;
        let out = GuardPipeline::new(GuardsConfig { enabled: false, ..cfg }).apply(0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.w, out.status), (0.2, 0.0, CommandStatus::Policy));
    }
}
