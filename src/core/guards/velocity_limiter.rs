//! Stage `velocity_limiter` (always runs, also with the guards off): clamp v and ω to the
//! base's limits and limit the change from the previous command to the acceleration limits,
//! except when slowing down towards zero (braking is always allowed: a stop must be a stop).
//! Status `Limited` when clipping changed the command, only over `Policy` (another stage's
//! status is kept). State: the last command that went out.

use super::{GuardStage, Limits, Tick, EPS};
use e2enav_msgs::wire::CommandStatus;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Config {
    /// Velocity (m/s, rad/s) and acceleration (m/s², rad/s²) limits.
    pub limits: Limits,
    /// Control period (s): the acceleration limit allows `acc · dt` per command.
    pub dt: f64,
}

/// The status this stage sets when it acts (over `Policy` only).
pub const STATUS: CommandStatus = CommandStatus::Limited;

#[derive(Debug, Clone, Default)]
pub(crate) struct VelocityLimiter {
    /// The last command that went out (v, ω).
    pub prev: (f64, f64),
}

impl VelocityLimiter {
    pub(crate) fn apply(&self, cfg: &Config, t: &mut Tick) {
        let (v, w) = self.limited(cfg, cfg.limits.v_min, t.v, t.w);
        if (v - t.v).abs() > EPS || (w - t.w).abs() > EPS {
            let status = if t.status == CommandStatus::Policy { STATUS } else { t.status };
            t.set(GuardStage::VelocityLimiter, v, w, status);
        }
    }

    /// (v, ω) clamped to [v_min, v_max] and ±w_max, then limited in their change from the
    /// last command to the acceleration limits (braking exempt).
    pub(crate) fn limited(&self, cfg: &Config, v_min: f64, v: f64, w: f64) -> (f64, f64) {
        let l = &cfg.limits;
        let (pv, pw) = self.prev;
        (accel_limit(v.clamp(v_min, l.v_max), pv, l.acc_v * cfg.dt), accel_limit(w.clamp(-l.w_max, l.w_max), pw, l.acc_w * cfg.dt))
    }
}

/// Limit the change from `prev` to `step`, except when slowing down towards zero: a stop
/// (goal reached, collision) must be a stop, and braking is always safe.
pub(crate) fn accel_limit(target: f64, prev: f64, step: f64) -> f64 {
    if target * prev >= 0.0 && target.abs() <= prev.abs() {
        target
    } else {
        target.clamp(prev - step, prev + step)
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::super::{GuardPipeline, GuardsConfig};
    use super::*;

    fn cfg() -> Config {
        GuardsConfig::default().velocity_limiter
    }

    #[test]
    fn accel_limit_brakes_freely_but_limits_speeding_up_and_reversing() {
        assert_eq!(accel_limit(0.0, 0.22, 0.5), 0.0, "full stop in one tick");
        assert_eq!(accel_limit(0.1, 0.22, 0.05), 0.1, "slowing down: not limited");
        assert_eq!(accel_limit(-2.0, -2.8, 0.64), -2.0);
        assert!((accel_limit(0.22, 0.0, 0.05) - 0.05).abs() < 1e-12, "speeding up: limited");
        assert!((accel_limit(-1.0, 1.0, 0.64) - 0.36).abs() < 1e-12, "reversing the sign: limited");
    }

    #[test]
    fn limits_and_keeps_other_statuses() {
        let lim = VelocityLimiter { prev: (0.0, 0.0) };
        // Clamp to v_max, and ω to the acceleration step (3.2 rad/s² · 0.2 s).
        let mut t = Tick::new(0.5, 2.0);
        lim.apply(&cfg(), &mut t);
        assert_eq!((t.v, t.status, t.changed_by), (0.22, STATUS, GuardStage::VelocityLimiter.bit()));
        assert!((t.w - 0.64).abs() < 1e-12);
        // Inside the limits: untouched.
        let mut t = Tick::new(0.2, 0.3);
        lim.apply(&cfg(), &mut t);
        assert_eq!((t.v, t.w, t.status, t.changed_by), (0.2, 0.3, CommandStatus::Policy, 0));
        // Another stage's status stays (the goal checker's turn, limited).
        let mut t = Tick::new(0.0, 1.2);
        t.status = CommandStatus::AligningToGoal;
        lim.apply(&cfg(), &mut t);
        assert_eq!((t.status, t.changed_by), (CommandStatus::AligningToGoal, GuardStage::VelocityLimiter.bit()));
        assert!((t.w - 0.64).abs() < 1e-12);
        // No reverse with v_min = 0.
        let mut t = Tick::new(-0.1, 0.0);
        lim.apply(&cfg(), &mut t);
        assert_eq!((t.v, t.status), (0.0, STATUS));
        // A change under 1e-9 is no change.
        let lim = VelocityLimiter { prev: (0.22, 0.0) };
        let mut t = Tick::new(0.22 + 1e-10, 0.0);
        lim.apply(&cfg(), &mut t);
        assert_eq!((t.v, t.status, t.changed_by), (0.22 + 1e-10, CommandStatus::Policy, 0));
    }

    /// Ported from the single-function guards (through the whole pipeline).
    #[test]
    fn passes_a_normal_command_and_limits_acceleration() {
        let mut g = pipeline();
        let r = free();
        let out = g.apply(0.2, 0.3, &input([2.0, 0.0, 0.0], &r));
        assert_eq!(out.status, CommandStatus::Policy);
        assert_eq!((out.v, out.w), (0.2, 0.3));
        // ω from 0.3 to -2.84 in one 0.2 s tick exceeds 3.2 rad/s²: clipped to 0.3 - 0.64.
        let out = g.apply(0.2, -2.84, &input([2.0, 0.0, 0.0], &r));
        assert_eq!(out.status, CommandStatus::Limited);
        assert!((out.w - (0.3 - 0.64)).abs() < 1e-9);
        let out = g.apply(5.0, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert!(out.v <= 0.22 && out.status == CommandStatus::Limited);
        // Reverse is not allowed by the default limits (the lidar-only policy cannot see behind safely).
        let out = g.apply(-0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert!(out.v >= 0.0);
    }

    #[test]
    fn the_reference_is_the_command_that_went_out() {
        let mut g = pipeline();
        let r = free();
        // A stop that went out elsewhere (stale input): speeding up again starts from it.
        g.apply(0.22, 0.0, &input([2.0, 0.0, 0.0], &r));
        g.set_previous(0.0, 0.0);
        let out = g.apply(0.22, 2.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status), (0.22, CommandStatus::Limited));
        assert!((out.w - 0.64).abs() < 1e-12, "{out:?}");
        // And the guarded output is the next reference.
        let out = g.apply(0.22, 2.0, &input([2.0, 0.0, 0.0], &r));
        assert!((out.w - 1.28).abs() < 1e-12, "{out:?}");
        // Guards off: the limits still apply.
        let mut g = GuardPipeline::new(GuardsConfig { enabled: false, ..GuardsConfig::default() });
        let out = g.apply(0.3, -3.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status, out.changed_by), (0.22, CommandStatus::Limited, GuardStage::VelocityLimiter.bit()));
        assert!((out.w + 0.64).abs() < 1e-12);
    }

}
