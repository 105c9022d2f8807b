//! The lidar's blind zone, remembered. A LDS-01 reports no return for anything nearer than its
//! `range_min` (0.12 m), and the burger's footprint radius is 0.105 m: an obstacle 0–1.5 cm
//! from the footprint is invisible, to `collision_stop` and `ttc` alike — and that is where a
//! hard manoeuvre near an obstacle ends (the CNN's two collisions on the BARN-like tune worlds
//! both came after an escape turn 1–1.5 cm from a cylinder: the policy drove on into what the
//! scan no longer showed).
//!
//! The memory keeps the returns it saw within `radius` of the robot, in the odom frame, and hands
//! back as extra returns those that are now inside the blind zone (nearer than `range_min` in
//! the robot frame). A stored point the scan could see now (at `range_min` or farther) is
//! dropped: there the current scan is the authority, so an obstacle that moved away is not
//! kept. Without a pose (odometry not given) nothing is remembered. Fixed capacity
//! ([`CAPACITY`] points); no allocation per tick.

use super::GuardInput;

/// Points kept at most: two full scans' worth.
pub const CAPACITY: usize = 720;

#[derive(Debug, Clone, Default)]
pub(crate) struct BlindZoneMemory {
    /// Odom-frame points: returns seen within `radius`, and older ones now in the blind zone.
    points: heapless::Vec<[f64; 2], CAPACITY>,
    /// This tick's extra returns, robot frame: (r, cos, sin) as [`super::Scan::returns`] gives.
    extra: heapless::Vec<(f64, f64, f64), CAPACITY>,
}

impl BlindZoneMemory {
    /// The extra returns of the last [`update`](Self::update).
    pub(crate) fn extra(&self) -> &[(f64, f64, f64)] {
        &self.extra
    }

    /// One scan at `input.odom_pose`: first the remembered points now in the blind zone become
    /// this tick's extra returns (the rest are dropped), then the scan's valid returns within
    /// `radius` (m; 0 = off) are remembered. `returns` are the scan's valid returns (r, cos, sin).
    pub(crate) fn update(&mut self, radius: f64, input: &GuardInput, returns: impl Iterator<Item = (f64, f64, f64)>) {
        self.extra.clear();
        let Some([px, py, th]) = input.odom_pose.filter(|p| radius > 0.0 && p.iter().all(|v| v.is_finite())) else {
            self.points.clear();
            return;
        };
        let (c, s) = (th.cos(), th.sin());
        let blind = input.range_min as f64;
        let extra = &mut self.extra;
        self.points.retain(|&[x, y]| {
            // Into the robot frame: Rᵀ (p − pose).
            let (dx, dy) = (x - px, y - py);
            let (rx, ry) = (c * dx + s * dy, -s * dx + c * dy);
            let r = rx.hypot(ry);
            if r < blind && r > 1e-9 {
                let pushed = extra.push((r, rx / r, ry / r));
                debug_assert!(pushed.is_ok(), "extra has the points' own capacity");
                true
            } else {
                false
            }
        });
        for (r, bc, bs) in returns {
            if r <= radius {
                let (rx, ry) = (r * bc, r * bs);
                if self.points.push([px + c * rx - s * ry, py + s * rx + c * ry]).is_err() {
                    break; // full: the blind-zone points come first, the rest the scan still sees
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::super::{GuardPipeline, GuardsConfig};
    use super::*;
    use e2enav_msgs::wire::CommandStatus;

    /// Valid returns of `ranges` in the test geometry (beam 0 ahead, 1° per beam, left positive).
    fn returns(ranges: &[f32; 360]) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        ranges.iter().enumerate().filter(|(_, r)| r.is_finite() && **r >= 0.12 && **r <= 3.5).map(|(i, &r)| {
            let a = (i as f64).to_radians();
            (r as f64, a.cos(), a.sin())
        })
    }

    #[test]
    fn a_return_that_slips_into_the_blind_zone_is_remembered_and_one_the_scan_sees_is_not() {
        let mut m = BlindZoneMemory::default();
        // An obstacle 0.20 m ahead of a robot at the origin facing +x.
        let mut seen = free();
        seen[0] = 0.20;
        let mut inp = input([2.0, 0.0, 0.0], &seen);
        inp.odom_pose = Some([0.0, 0.0, 0.0]);
        m.update(0.3, &inp, returns(&seen));
        assert!(m.extra().is_empty(), "nothing in the blind zone yet");
        // The robot moves 0.09 m forward and turns 90° left: the obstacle is 0.11 m to its right,
        // nearer than range_min, and the scan shows nothing.
        let blank = free();
        let mut inp = input([2.0, 0.0, 0.0], &blank);
        inp.odom_pose = Some([0.09, 0.0, std::f64::consts::FRAC_PI_2]);
        m.update(0.3, &inp, returns(&blank));
        let &[(r, c, s)] = m.extra() else { panic!("one extra return, got {:?}", m.extra()) };
        assert!((r - 0.11).abs() < 1e-6 && c.abs() < 1e-6 && (s + 1.0).abs() < 1e-6, "({r}, {c}, {s})");
        // Still there a tick later (the robot has not moved).
        m.update(0.3, &inp, returns(&blank));
        assert_eq!(m.extra().len(), 1);
        // Backed off to 0.15 m: the scan could see it now and does not: forgotten.
        let mut inp = input([2.0, 0.0, 0.0], &blank);
        inp.odom_pose = Some([0.05, 0.0, std::f64::consts::FRAC_PI_2]);
        m.update(0.3, &inp, returns(&blank));
        assert!(m.extra().is_empty());
        let mut inp = input([2.0, 0.0, 0.0], &blank);
        inp.odom_pose = Some([0.09, 0.0, std::f64::consts::FRAC_PI_2]);
        m.update(0.3, &inp, returns(&blank));
        assert!(m.extra().is_empty(), "gone for good");
        // Off (radius 0) or without a pose: nothing is kept.
        let mut inp = input([2.0, 0.0, 0.0], &seen);
        inp.odom_pose = Some([0.0, 0.0, 0.0]);
        m.update(0.0, &inp, returns(&seen));
        inp.odom_pose = Some([0.09, 0.0, 0.0]);
        m.update(0.0, &inp, returns(&blank));
        assert!(m.extra().is_empty());
    }

    #[test]
    fn the_pipeline_stops_for_an_obstacle_only_the_memory_still_sees() {
        // 0.22 m ahead: beyond the shipped corridor's 0.20 m.
        let mut seen = free();
        seen[0] = 0.22;
        let blank = free();
        let run = |radius: f64| {
            // Without `escape`, so the collision stop's status is the last word.
            let mut cfg = GuardsConfig { blind_zone_memory: radius, ..GuardsConfig::default() };
            cfg.order.retain(|&s| s != super::super::GuardStage::Escape);
            let mut g = GuardPipeline::new(cfg);
            let mut inp = input([2.0, 0.0, 0.0], &seen);
            inp.odom_pose = Some([0.0, 0.0, 0.0]);
            assert_eq!(g.apply(0.0, 0.0, &inp).status, CommandStatus::Policy);
            // 0.11 m further on, the obstacle is 0.11 m ahead: in the blind zone, the scan blank.
            let mut inp = input([2.0, 0.0, 0.0], &blank);
            inp.odom_pose = Some([0.11, 0.0, 0.0]);
            g.apply(0.1, 0.0, &inp)
        };
        let with = run(0.3);
        assert_eq!((with.v, with.status), (0.0, CommandStatus::CollisionStop), "{with:?}");
        let without = run(0.0);
        assert_eq!((without.v, without.status), (0.1, CommandStatus::Policy), "blind: {without:?}");
    }
}
