//! Stage `collision_stop`: a valid return inside the corridor the footprint sweeps in the
//! direction of travel (up to the stop distance ahead of the robot centre, footprint radius +
//! side margin to each side), or touching the footprint plus margin on that side, → no
//! translation (`CollisionStop`), and translation counts as blocked for `escape`. Turning in
//! place stays allowed (the footprint is round). Braking is always allowed, so it runs after
//! the velocity limiter. Uses the cached beam table: no trigonometry per tick. No state.

use super::{GuardStage, Scan, Tick};
use e2enav_msgs::wire::CommandStatus;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Config {
    /// A return this far ahead (m, from the robot centre) inside the corridor stops translation.
    pub stop_distance: f64,
    /// Extra width (m) each side of the footprint that the corridor covers.
    pub side_margin: f64,
}

/// The status this stage sets when it acts.
pub const STATUS: CommandStatus = CommandStatus::CollisionStop;

/// `footprint_radius` in m (shared with `ttc`).
pub(crate) fn apply(cfg: &Config, footprint_radius: f64, t: &mut Tick, scan: &Scan) {
    if t.v.abs() > 1e-6 && obstacle_ahead(cfg, footprint_radius, scan, t.v > 0.0) {
        t.set(GuardStage::CollisionStop, 0.0, t.w, STATUS);
        t.blocked = true;
    }
}

/// Any valid return in the swept corridor ahead (or behind, when reversing), or within the
/// footprint plus margin on that side.
pub(crate) fn obstacle_ahead(cfg: &Config, footprint_radius: f64, scan: &Scan, forward: bool) -> bool {
    let half_width = footprint_radius + cfg.side_margin;
    scan.returns().any(|(r, c, s)| {
        let x = if forward { r * c } else { -r * c };
        x > 0.0 && ((x <= cfg.stop_distance && (r * s).abs() <= half_width) || r <= half_width)
    })
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::super::{GuardPipeline, GuardsConfig, Limits};
    use super::*;
    use e2enav_msgs::wire::BEAMS;

    fn stage(v: f64, w: f64, ranges: &[f32; BEAMS]) -> Tick {
        stage_with(&wide(), v, w, ranges)
    }

    fn stage_with(cfg: &GuardsConfig, v: f64, w: f64, ranges: &[f32; BEAMS]) -> Tick {
        let inp = input([2.0, 0.0, 0.0], ranges);
        let mut d = dirs(&inp);
        let scan = Scan { input: &inp, dirs: d.update(inp.angle_min, inp.angle_increment), extra: &[] };
        let mut t = Tick::new(v, w);
        apply(&cfg.collision_stop, cfg.footprint_radius, &mut t, &scan);
        t
    }

    #[test]
    fn stops_for_the_corridor_and_the_footprint_only() {
        let mut r = free();
        r[10] = 0.15; // 0.148 m ahead, 0.026 m to the side: in the corridor
        let t = stage(0.2, 0.5, &r);
        assert_eq!((t.v, t.w, t.status, t.changed_by, t.blocked), (0.0, 0.5, STATUS, GuardStage::CollisionStop.bit(), true));
        // The corridor's ends: 0.25 m ahead, 0.145 m to the side.
        let mut r = free();
        r[0] = 0.25;
        assert!(stage(0.2, 0.0, &r).blocked);
        r[0] = 0.26;
        assert!(!stage(0.2, 0.0, &r).blocked);
        let mut r = free();
        r[30] = 0.28; // 0.242 ahead, 0.140 to the side
        assert!(stage(0.2, 0.0, &r).blocked);
        r[30] = 0.3; // 0.260 ahead
        assert!(!stage(0.2, 0.0, &r).blocked);
        // Standing still (or creeping under 1e-6 m/s): nothing to stop.
        let mut r = free();
        r[0] = 0.15;
        let t = stage(0.0, 0.3, &r);
        assert_eq!((t.status, t.blocked), (CommandStatus::Policy, false));
        assert!(!stage(1e-7, 0.0, &r).blocked);
        // Behind the robot: not in the direction of travel.
        let mut r = free();
        r[180] = 0.13;
        assert!(!stage(0.2, 0.0, &r).blocked);
        // Reversing: the corridor is behind.
        assert!(stage(-0.1, 0.0, &r).blocked);
        let mut r = free();
        r[0] = 0.15;
        assert!(!stage(-0.1, 0.0, &r).blocked);
        // Invalid returns are not obstacles.
        let mut r = free();
        r[0] = f32::NAN;
        r[1] = 0.05; // under range_min
        r[2] = -0.2;
        assert!(!stage(0.2, 0.0, &r).blocked);
    }

    /// The shipped corridor: 0.20 m ahead, as wide as the footprint (0.105 m to each side).
    #[test]
    fn the_shipped_corridor_is_the_footprint_swept_0_2_m_ahead() {
        let cfg = GuardsConfig::default();
        let run = |r: &[f32; BEAMS]| stage_with(&cfg, 0.2, 0.0, r).blocked;
        let mut r = free();
        r[0] = 0.199;
        assert!(run(&r));
        r[0] = 0.205;
        assert!(!run(&r));
        let mut r = free();
        r[30] = 0.2; // 0.173 ahead, 0.100 to the side: inside the footprint's sweep
        assert!(run(&r));
        r[30] = 0.22; // 0.190 ahead, 0.110 to the side: passes beside it
        assert!(!run(&r));
    }

    #[test]
    fn the_beam_table_follows_the_scan_geometry() {
        // Scan starting at −π: beam 180 is straight ahead.
        let mut r = free();
        r[180] = 0.2;
        let mut g = GuardPipeline::new(wide());
        let mut inp = input([2.0, 0.0, 0.0], &r);
        inp.angle_min = -std::f32::consts::PI;
        assert_eq!(g.apply(0.2, 0.5, &inp).status, STATUS);
        // The same pipeline, back to the 0-based geometry: beam 180 is behind.
        g.set_previous(0.2, 0.5);
        assert_eq!(g.apply(0.2, 0.5, &input([2.0, 0.0, 0.0], &r)).status, CommandStatus::Policy);
    }

    #[test]
    fn reversing_limits_check_behind() {
        let cfg = GuardsConfig { velocity_limiter: super::super::velocity_limiter::Config { limits: Limits { v_min: -0.2, ..Limits::BURGER_FORWARD }, dt: 0.2 }, ..wide() };
        let mut g = GuardPipeline::new(cfg);
        g.set_previous(-0.15, 0.8);
        let mut r = free();
        r[175] = 0.2;
        let out = g.apply(-0.15, 0.8, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.w, out.status), (0.0, 0.8, STATUS));
    }

    /// Ported from the single-function guards (the collision-stop part; the escape turns are
    /// in `escape`), through the whole pipeline.
    #[test]
    fn collision_stop_blocks_translation_towards_an_obstacle_only() {
        let cfg = wide();
        let mut g = GuardPipeline::new(cfg.clone());
        g.set_previous(0.2, 0.0);
        let mut r = free();
        r[10] = 0.15; // 10° left of forward: 0.148 m ahead, 0.026 m to the side, in the corridor
        let out = g.apply(0.2, 0.5, &input([2.0, 0.0, 0.0], &r));
        assert_eq!(out.status, CommandStatus::CollisionStop);
        assert_eq!(out.v, 0.0);
        assert_eq!(out.w, 0.5, "turning away stays allowed");
        // Same distance but at 90°: not in the direction of travel.
        let mut r = free();
        r[90] = 0.15;
        r[60] = 0.4; // 0.2 m ahead but 0.35 m to the side: outside the corridor
        let out = g.apply(0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert!(!matches!(out.status, CommandStatus::CollisionStop | CommandStatus::Escape | CommandStatus::TtcStop), "{out:?}");
        // 50° to the side at 0.14 m touches the footprint when driving on.
        let mut r = free();
        r[50] = 0.14;
        let out = g.apply(0.2, -0.8, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status), (0.0, CommandStatus::CollisionStop));
        // Readings below range_min are not returns (the sensor's blind zone).
        let mut r = free();
        r[0] = 0.05;
        let out = g.apply(0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert!(!matches!(out.status, CommandStatus::CollisionStop | CommandStatus::Escape | CommandStatus::TtcStop), "{out:?}");
        // Disabled guards: passes (limits still apply).
        let off = GuardsConfig { enabled: false, ..cfg };
        let mut r = free();
        r[0] = 0.15;
        let out = GuardPipeline::new(off).apply(0.2, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!(out.v, 0.2);
    }
}
