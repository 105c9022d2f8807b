//! Stage `collision_stop`: a valid return inside the corridor the footprint sweeps in the
//! direction of travel (up to the stop distance ahead of the robot centre, footprint radius +
//! side margin to each side), or touching the footprint plus margin on that side, → no
//! translation (`CollisionStop`), and translation counts as blocked for `escape`. Turning in
//! place stays allowed (the footprint is round). Braking is always allowed, so it runs after
//! the velocity limiter. No state.
//!
//! The corridor is straight ahead (`Corridor::Straight`, whatever the turn rate: the cached beam
//! table, no trigonometry per tick) or bent along the commanded arc (v, ω) (`Corridor::Arc`:
//! the same width and length measured along the arc, one `atan2` per return near it). A robot
//! that stands beside a cylinder and curves away from it is held by the straight corridor (the
//! cylinder is ahead) but not by the arc one, which still stops any arc that would graze it.

use super::{GuardStage, Scan, Tick};
use e2enav_msgs::wire::CommandStatus;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Config {
    /// A return this far ahead (m, from the robot centre) inside the corridor stops translation.
    pub stop_distance: f64,
    /// Extra width (m) each side of the footprint that the corridor covers.
    pub side_margin: f64,
    /// The corridor's shape.
    pub corridor: Corridor,
}

/// The corridor's shape (`guards.collision_stop.corridor`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Corridor {
    /// Straight ahead in the direction of travel, whatever the commanded turn rate.
    Straight,
    /// Along the commanded arc (v, ω): the same half-width and length, measured along the arc.
    Arc,
}

crate::core::named_enum!(Corridor { Straight => "straight", Arc => "arc" });

/// The status this stage sets when it acts.
pub const STATUS: CommandStatus = CommandStatus::CollisionStop;

/// `footprint_radius` in m (shared with `ttc`).
pub(crate) fn apply(cfg: &Config, footprint_radius: f64, t: &mut Tick, scan: &Scan) {
    if t.v.abs() <= 1e-6 {
        return; // standing still: nothing to stop, no scan to search
    }
    let blocked = match cfg.corridor {
        Corridor::Straight => obstacle_ahead(cfg, footprint_radius, scan, t.v > 0.0),
        Corridor::Arc => obstacle_on_arc(cfg, footprint_radius, scan, t.v, t.w),
    };
    if blocked {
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

/// Any valid return in the corridor swept along the arc (v, ω) (behind the robot when v < 0):
/// within the half-width of the arc and at most the stop distance along it, or within the
/// footprint plus margin. For ω = 0 this is exactly [`obstacle_ahead`]'s corridor. A corridor
/// longer than the arc's whole circle covers the circle (the robot nearly turns in place).
pub(crate) fn obstacle_on_arc(cfg: &Config, footprint_radius: f64, scan: &Scan, v: f64, w: f64) -> bool {
    if v == 0.0 || !v.is_finite() || !w.is_finite() {
        return obstacle_ahead(cfg, footprint_radius, scan, v > 0.0);
    }
    let half_width = footprint_radius + cfg.side_margin;
    // Reversing along (v, ω) is driving forward along the same curvature ω / v in the frame
    // mirrored front to back. Mirrored again left to right so that the arc curves left: its
    // circle has centre (0, 1/k), radius 1/k.
    let kappa = w / v;
    let (k, flip) = if kappa < 0.0 { (-kappa, -1.0) } else { (kappa, 1.0) };
    let x_sign = if v > 0.0 { 1.0 } else { -1.0 };
    let reach = k * cfg.stop_distance; // the corridor's length as an angle round the centre
    scan.returns().any(|(r, c, s)| {
        if r <= half_width {
            return true;
        }
        let (x, y) = (x_sign * r * c, flip * r * s);
        // Signed distance from the arc's circle (exact as k → 0, where it becomes −y).
        let dev = (k * r * r - 2.0 * y) / ((k * x).hypot(k * y - 1.0) + 1.0);
        if dev.abs() > half_width {
            return false;
        }
        if reach < 1e-9 {
            return x > 0.0 && x <= cfg.stop_distance;
        }
        // The angle round the centre from the robot to the point's foot on the circle, in
        // (0, 2π]; the arc length to it is that over k.
        let mut phi = (k * x).atan2(1.0 - k * y);
        if phi <= 0.0 {
            phi += std::f64::consts::TAU;
        }
        phi <= reach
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

    fn arc(cfg: &Config, v: f64, w: f64, ranges: &[f32; BEAMS]) -> bool {
        let inp = input([2.0, 0.0, 0.0], ranges);
        let mut d = dirs(&inp);
        let scan = Scan { input: &inp, dirs: d.update(inp.angle_min, inp.angle_increment), extra: &[] };
        let mut t = Tick::new(v, w);
        apply(cfg, 0.105, &mut t, &scan);
        t.blocked
    }

    fn arc_cfg() -> Config {
        Config { stop_distance: 0.20, side_margin: 0.0, corridor: Corridor::Arc }
    }

    /// Driving straight, the arc corridor is the straight one, return for return.
    #[test]
    fn the_arc_corridor_without_a_turn_is_the_straight_one() {
        let straight = Config { corridor: Corridor::Straight, ..arc_cfg() };
        for beam in 0..BEAMS {
            for range in [0.11f32, 0.13, 0.15, 0.18, 0.2, 0.21, 0.23, 0.25, 0.3, 0.5] {
                let mut r = free();
                r[beam] = range;
                for v in [0.2, -0.1] {
                    assert_eq!(arc(&arc_cfg(), v, 0.0, &r), arc(&straight, v, 0.0, &r), "beam {beam}, range {range}, v {v}");
                }
            }
        }
    }

    /// A cylinder ahead and to the left: the straight corridor holds a robot that curves right,
    /// away from it; the arc corridor lets it go, and still stops the arc that curves into it.
    #[test]
    fn the_arc_corridor_follows_the_turn() {
        let mut r = free();
        r[20] = 0.2; // 0.188 ahead, 0.068 left: in the straight corridor
        let straight = Config { corridor: Corridor::Straight, ..arc_cfg() };
        assert!(arc(&straight, 0.1, -1.0, &r));
        assert!(!arc(&arc_cfg(), 0.1, -1.0, &r), "curving right, away from it");
        assert!(arc(&arc_cfg(), 0.1, 1.0, &r), "curving left, into it");
        assert!(arc(&arc_cfg(), 0.1, 0.0, &r), "straight on");
        // A return that only the bent corridor covers: 60° left at 0.2 m (0.1 ahead, 0.173 left)
        // is outside the straight corridor, but on a sharp left arc.
        let mut r = free();
        r[60] = 0.2;
        assert!(!arc(&straight, 0.1, 1.5, &r));
        assert!(arc(&arc_cfg(), 0.1, 1.5, &r));
        // Reversing and turning: the mirror image behind the robot.
        let mut r = free();
        r[200] = 0.2; // behind and to the right
        assert!(arc(&arc_cfg(), -0.1, 0.0, &r));
        assert!(arc(&arc_cfg(), -0.1, 1.0, &r), "backing up with ω > 0 swings the robot back and to the right");
        assert!(!arc(&arc_cfg(), -0.1, -1.0, &r));
        // A nearly-in-place turn: the tiny circle is covered whole, and what is farther than the
        // footprint plus that circle is not in it.
        let mut r = free();
        r[90] = 0.12;
        assert!(arc(&arc_cfg(), 0.01, 1.0, &r));
        r[90] = 0.14;
        assert!(!arc(&arc_cfg(), 0.01, 1.0, &r));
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
