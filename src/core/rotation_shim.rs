//! The rotation shim (nav2's `RotationShimController`): with the route layer on, a subgoal
//! far off the robot's heading is first turned to in place, and the policy drives again once
//! it lies ahead. Why: the policies were trained on goals the expert mostly faced; given a
//! subgoal behind it (a replan that reverses the route, a pocket the lidar has just seen
//! closed), the learned policy turns *while driving*, and in a BARN-like pocket that arc is a
//! loop round the pocket, again and again (README, "the rotation shim"). A burger's footprint
//! is a circle, so turning in place sweeps nothing new. Hysteresis: the shim engages when the
//! subgoal's bearing exceeds `engage_rad` and lets go when it falls below `release_rad`.
//! Pure: the caller passes the policy's goal in the robot frame.

use serde::Serialize;

/// Validated `[rotation_shim]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RotationShimConfig {
    /// Off: the policy's command goes to the guards as it is.
    pub enabled: bool,
    /// Engage when the subgoal's bearing (rad, robot frame) exceeds this …
    pub engage_rad: f64,
    /// … and let go when it falls below this (< `engage_rad`).
    pub release_rad: f64,
    /// Turn rate in place (rad/s; the velocity limiter still applies).
    pub w: f64,
}

impl Default for RotationShimConfig {
    fn default() -> Self {
        Self { enabled: false, engage_rad: 1.2, release_rad: 0.35, w: 1.2 }
    }
}

#[derive(Debug, Clone, Default)]
pub struct RotationShim {
    active: bool,
    /// Times the shim engaged (telemetry, tests).
    pub engaged: u64,
}

impl RotationShim {
    /// A new goal or a restarted policy: not turning.
    pub fn reset(&mut self) {
        self.active = false;
    }

    pub fn active(&self) -> bool {
        self.active
    }

    /// One tick with the policy's goal `goal_robot` = (x, y, θ) in the robot frame: the turn
    /// rate to command in place, or `None` when the policy drives. A goal nearer than
    /// `min_distance` (m) never engages the shim (the goal checker owns the last centimetres).
    pub fn step(&mut self, cfg: &RotationShimConfig, goal_robot: [f64; 3], min_distance: f64) -> Option<f64> {
        let [x, y, _] = goal_robot;
        if !cfg.enabled || !(x.is_finite() && y.is_finite()) || x.hypot(y) < min_distance {
            self.active = false;
            return None;
        }
        let bearing = y.atan2(x);
        if self.active && bearing.abs() < cfg.release_rad {
            self.active = false;
        } else if !self.active && bearing.abs() > cfg.engage_rad {
            self.active = true;
            self.engaged += 1;
        }
        self.active.then(|| cfg.w.copysign(bearing))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on() -> RotationShimConfig {
        RotationShimConfig { enabled: true, ..RotationShimConfig::default() }
    }

    fn at(bearing: f64) -> [f64; 3] {
        [bearing.cos(), bearing.sin(), 0.0]
    }

    #[test]
    fn a_subgoal_behind_is_turned_to_in_place_with_hysteresis() {
        let cfg = on();
        let mut s = RotationShim::default();
        assert_eq!(s.step(&cfg, at(0.5), 0.2), None, "ahead enough: the policy drives");
        // Behind and to the left: turn left at the configured rate.
        assert_eq!(s.step(&cfg, at(2.5), 0.2), Some(1.2));
        // Still beyond the release angle: keep turning (though below the engage angle).
        assert_eq!(s.step(&cfg, at(0.8), 0.2), Some(1.2));
        // Below the release angle: hand back to the policy …
        assert_eq!(s.step(&cfg, at(0.3), 0.2), None);
        // … which keeps it until the bearing exceeds the engage angle again.
        assert_eq!(s.step(&cfg, at(1.0), 0.2), None);
        // To the right: turn right.
        assert_eq!(s.step(&cfg, at(-1.5), 0.2), Some(-1.2));
        assert_eq!(s.engaged, 2);
    }

    #[test]
    fn off_near_or_non_finite_goals_leave_the_policy_alone() {
        let mut s = RotationShim::default();
        assert_eq!(s.step(&RotationShimConfig::default(), at(3.0), 0.2), None, "shipped default: off");
        let cfg = on();
        assert_eq!(s.step(&cfg, [-0.1, 0.0, 0.0], 0.2), None, "within min_distance: the goal checker's");
        assert_eq!(s.step(&cfg, [f64::NAN, 1.0, 0.0], 0.2), None);
        assert_eq!(s.step(&cfg, at(3.0), 0.2), Some(1.2));
        s.reset();
        assert!(!s.active());
        assert_eq!(s.engaged, 1);
    }
}
