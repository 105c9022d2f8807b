//! Any lidar's scan → the model's scan: 360 beams, 1° apart, counter-clockwise from the
//! robot's +x, measured from the robot centre (the LDS-01 geometry every model was trained on,
//! `e2enav_msgs::wire::LaserScan::default()`). Pure: no IPC, no clock, no allocation.
//!
//! **The rule.** Each valid source return (finite, within the source's own
//! `[range_min, range_max]`, > 0) at angle `angle_min + i·angle_increment` is moved into the
//! robot frame with the configured mounting (yaw, x, y): `p = (x, y) + R(yaw)·r·(cos a, sin a)`.
//! Model beam `k` covers the 1° sector `[k° − 0.5°, k° + 0.5°)`; it gets the **minimum** range
//! `|p|` among the returns whose robot-frame angle falls in that sector (the nearest obstacle
//! wins: conservative for collision checks). A sector without a valid return is no-return
//! ([`NO_RETURN`], `inf`: the runtime turns it into the training sentinel −1, like every range
//! outside the model's limits). NaN, ±inf, 0.0 (the real LDS-01 driver's no-return) and
//! out-of-limit source values are invalid and counted. A source coarser than 1° leaves some
//! sectors empty ([`AdaptStats::empty_sectors`]).
//!
//! A layout that cannot be a scan (increment 0 or non-finite, non-finite angle or limits,
//! `ranges` not matching `angle_min..angle_max`) is refused with a [`LayoutError`].

use std::f64::consts::TAU;

use e2enav_msgs::wire::BEAMS;

/// What a sector without a valid return holds (the simulator's and Gazebo's convention; the
/// runtime's preprocessing maps it to the model's no-return sentinel).
pub const NO_RETURN: f32 = f32::INFINITY;

/// Most source beams accepted (a 0.05° scanner has 7200).
pub const MAX_SOURCE_BEAMS: usize = 16384;

/// Pose of the lidar frame in the robot frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Mount {
    /// Mounting yaw (rad): a beam at angle `a` in the lidar frame points at `a + yaw`.
    pub yaw: f64,
    pub x: f64,
    pub y: f64,
}

/// The geometry fields of a `sensor_msgs/LaserScan` and its ranges.
#[derive(Debug, Clone, Copy)]
pub struct SourceScan<'a> {
    pub angle_min: f32,
    pub angle_max: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: &'a [f32],
}

/// What one adaptation saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AdaptStats {
    /// Valid source returns used.
    pub valid: u32,
    /// Source values that were NaN, ±inf, ≤ 0 or outside the source's limits.
    pub invalid: u32,
    /// Model sectors that got no valid return.
    pub empty_sectors: u32,
}

/// Why a scan was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LayoutError {
    #[error("angle_increment is {0}: expected a finite, non-zero beam spacing")]
    Increment(f32),
    #[error("{field} is {value}: expected a finite angle")]
    Angle { field: &'static str, value: f32 },
    #[error("range limits [{min}, {max}]: expected finite limits with 0 ≤ range_min < range_max")]
    RangeLimits { min: f32, max: f32 },
    #[error("ranges has {got} values, but angle_min {angle_min} .. angle_max {angle_max} in steps of {increment} gives {expected}")]
    Length { got: usize, expected: usize, angle_min: f32, angle_max: f32, increment: f32 },
    #[error("ranges has {0} values: expected 1 to {MAX_SOURCE_BEAMS}")]
    Count(usize),
}

impl LayoutError {
    /// Short name for counters and diagnostics.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Increment(_) => "increment",
            Self::Angle { .. } => "angle",
            Self::RangeLimits { .. } => "range_limits",
            Self::Length { .. } => "length",
            Self::Count(_) => "count",
        }
    }
}

/// Check the layout: everything [`adapt`] needs to trust.
pub fn check_layout(s: &SourceScan) -> Result<(), LayoutError> {
    if !s.angle_increment.is_finite() || s.angle_increment == 0.0 {
        return Err(LayoutError::Increment(s.angle_increment));
    }
    for (field, value) in [("angle_min", s.angle_min), ("angle_max", s.angle_max)] {
        if !value.is_finite() {
            return Err(LayoutError::Angle { field, value });
        }
    }
    if !(s.range_min.is_finite() && s.range_max.is_finite() && s.range_min >= 0.0 && s.range_min < s.range_max) {
        return Err(LayoutError::RangeLimits { min: s.range_min, max: s.range_max });
    }
    let n = s.ranges.len();
    if n == 0 || n > MAX_SOURCE_BEAMS {
        return Err(LayoutError::Count(n));
    }
    // Drivers differ by one beam in how angle_max relates to the count (the last beam at
    // angle_max, or one increment short of it): accept both, refuse anything further off.
    let span = (s.angle_max as f64 - s.angle_min as f64) / s.angle_increment as f64;
    let expected = span.round() + 1.0;
    if !(expected >= 1.0 && (expected - n as f64).abs() <= 1.0 + 1e-6) {
        return Err(LayoutError::Length { got: n, expected: expected.max(0.0) as usize, angle_min: s.angle_min, angle_max: s.angle_max, increment: s.angle_increment });
    }
    Ok(())
}

/// Adapt `src` into `out` (model beams) by the rule in the module docs.
pub fn adapt(src: &SourceScan, mount: &Mount, out: &mut [f32; BEAMS]) -> Result<AdaptStats, LayoutError> {
    check_layout(src)?;
    out.fill(NO_RETURN);
    let mut stats = AdaptStats::default();
    let sector = TAU / BEAMS as f64;
    let offset = mount.x != 0.0 || mount.y != 0.0;
    let (a0, inc) = (src.angle_min as f64, src.angle_increment as f64);
    for (i, &r) in src.ranges.iter().enumerate() {
        if !(r.is_finite() && r > 0.0 && r >= src.range_min && r <= src.range_max) {
            stats.invalid += 1;
            continue;
        }
        stats.valid += 1;
        let a = a0 + i as f64 * inc + mount.yaw;
        // Without an offset the range is the source's own value, bit for bit.
        let (range, angle) = if offset {
            let (s, c) = a.sin_cos();
            let (px, py) = (mount.x + r as f64 * c, mount.y + r as f64 * s);
            ((px.hypot(py)) as f32, py.atan2(px))
        } else {
            (r, a)
        };
        let k = ((angle / sector + 0.5).floor() as i64).rem_euclid(BEAMS as i64) as usize;
        if range < out[k] {
            out[k] = range;
        }
    }
    stats.empty_sectors = out.iter().filter(|r| **r == NO_RETURN).count() as u32;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::PI;

    const DEG: f64 = std::f64::consts::PI / 180.0;

    /// A synthetic scan of a known scene: `range_at(angle in the lidar frame)` per beam.
    fn synth(n: usize, angle_min: f32, increment: f32, _range_max: f32, range_at: impl Fn(f64) -> f32) -> (Vec<f32>, f32) {
        let ranges = (0..n).map(|i| range_at(angle_min as f64 + i as f64 * increment as f64)).collect();
        (ranges, angle_min + (n - 1) as f32 * increment)
    }

    fn run(ranges: &[f32], angle_min: f32, angle_max: f32, increment: f32, range_max: f32, mount: Mount) -> ([f32; BEAMS], AdaptStats) {
        let mut out = [0.0; BEAMS];
        let s = SourceScan { angle_min, angle_max, angle_increment: increment, range_min: 0.12, range_max, ranges };
        let stats = adapt(&s, &mount, &mut out).unwrap();
        (out, stats)
    }

    /// Beam k's sector centre in degrees, as a signed angle.
    fn deg(k: usize) -> f64 {
        let d = k as f64;
        if d > 180.0 { d - 360.0 } else { d }
    }

    #[test]
    fn lds01_layout_passes_through_unchanged() {
        // 360 beams from 0, 1° apart: each source beam is its own sector, values bit for bit.
        let inc = (TAU / 360.0) as f32;
        let (ranges, max) = synth(360, 0.0, inc, 3.5, |a| 0.5 + (a / TAU) as f32);
        let (out, st) = run(&ranges, 0.0, max, inc, 3.5, Mount::default());
        assert_eq!(out.to_vec(), ranges);
        assert_eq!(st, AdaptStats { valid: 360, invalid: 0, empty_sectors: 0 });
    }

    #[test]
    fn rplidar_720_beams_from_minus_pi_take_the_sector_minimum() {
        // 0.5° spacing from −π (shifted 0.1° so no beam sits on a sector edge): sector d gets
        // the beams at d − 0.4° and d + 0.1°. Range = 1 + |angle in degrees| / 100.
        let inc = (TAU / 720.0) as f32;
        let amin = (-180.0 + 0.1) * DEG;
        let f = |a: f64| 1.0 + (a / DEG).abs() / 100.0;
        let (ranges, max) = synth(720, amin as f32, inc, 12.0, |a| f(a) as f32);
        let (out, st) = run(&ranges, amin as f32, max, inc, 12.0, Mount::default());
        assert_eq!((st.valid, st.invalid, st.empty_sectors), (720, 0, 0));
        for (k, got) in out.iter().enumerate() {
            let d = deg(k);
            let fd = |x: f64| 1.0 + x.abs() / 100.0;
            let want = fd(d - 0.4).min(fd(wrap_deg(d + 0.1))) as f32;
            assert!((got - want).abs() < 2e-5, "beam {k}: {got} vs {want}");
        }
        // Straight ahead is beam 0, behind is beam 180.
        assert!((out[0] - 1.001).abs() < 1e-5 && (out[180] - 2.796).abs() < 1e-5, "{} {}", out[0], out[180]);
    }

    fn wrap_deg(d: f64) -> f64 {
        if d > 180.0 { d - 360.0 } else { d }
    }

    #[test]
    fn hokuyo_1081_beams_over_270_degrees_leave_the_back_empty() {
        // UTM-30LX-like: 1081 beams, 0.25°, 270° (shifted 0.1° off the sector edges), up to
        // 30 m. Range = 3 + angle (rad): sector d gets beams at d − 0.4, d − 0.15, d + 0.1,
        // d + 0.35; the minimum is the one at d − 0.4.
        let inc = (0.25 * DEG) as f32;
        let amin = (-135.0 + 0.1) * DEG;
        let (ranges, max) = synth(1081, amin as f32, inc, 30.0, |a| (3.0 + a) as f32);
        let (out, st) = run(&ranges, amin as f32, max, inc, 30.0, Mount::default());
        // No source beam behind: sectors 136°..224° (−136°) are no-return.
        for (k, &got) in out.iter().enumerate() {
            let d = deg(k);
            if (136..=224).contains(&k) {
                assert_eq!(got, NO_RETURN, "beam {k}");
            } else {
                let lowest = (d - 0.4).max(-134.9);
                let want = (3.0 + lowest * DEG) as f32;
                assert!((got - want).abs() < 2e-5, "beam {k}: {got} vs {want}");
            }
        }
        assert_eq!((st.valid, st.invalid, st.empty_sectors), (1081, 0, 89));
    }

    #[test]
    fn a_yawed_mount_rotates_the_scan() {
        // Mounted turned by +90°: the lidar's own 0° beam points to the robot's left (beam 90).
        let inc = (TAU / 360.0) as f32;
        let (ranges, max) = synth(360, 0.0, inc, 3.5, |a| 0.5 + (a / TAU) as f32 * 2.0);
        let (out, _) = run(&ranges, 0.0, max, inc, 3.5, Mount { yaw: 90.0 * DEG, ..Mount::default() });
        for k in 0..BEAMS {
            assert_eq!(out[(k + 90) % BEAMS], ranges[k], "lidar beam {k}");
        }
        // Upside down is a yaw of 180° plus a mirror; a yaw of −90° is the other way round.
        let (out, _) = run(&ranges, 0.0, max, inc, 3.5, Mount { yaw: -90.0 * DEG, ..Mount::default() });
        assert_eq!(out[270], ranges[0]);
    }

    #[test]
    fn an_offset_mount_is_moved_to_the_robot_centre() {
        // Lidar 0.2 m behind the centre (a burger's is 0.032 m), a round room of radius 2 m
        // around the robot centre: every source range differs, every model range is 2 m.
        let (x, r_room) = (-0.2f64, 2.0f64);
        let range_in_lidar = |a: f64| {
            // Ray from (x, 0) along a to the circle |p| = r_room.
            let b = x * a.cos();
            (-b + (b * b - (x * x - r_room * r_room)).sqrt()) as f32
        };
        let inc = (TAU / 720.0) as f32;
        let (ranges, max) = synth(720, -PI, inc, 12.0, range_in_lidar);
        assert!((ranges[360] - 2.2).abs() < 1e-5 && (ranges[0] - 1.8).abs() < 1e-5, "ahead 2.2 m, behind 1.8 m from the lidar");
        let (out, st) = run(&ranges, -PI, max, inc, 12.0, Mount { x, ..Mount::default() });
        assert_eq!(st.empty_sectors, 0, "the shift moves beams between sectors, none stays empty at 0.5° spacing");
        for (k, r) in out.iter().enumerate() {
            assert!((r - 2.0).abs() < 1e-5, "beam {k}: {r}");
        }
        // A single obstacle point: 1 m straight to the lidar's left is at atan2(1, −0.2) from the centre.
        let mut one = vec![f32::INFINITY; 720];
        one[540] = 1.0; // −π + 540·0.5° = +90°
        let (out, st) = run(&one, -PI, max, inc, 12.0, Mount { x, ..Mount::default() });
        let k = ((1.0f64.atan2(x) / DEG).round()) as usize;
        assert_eq!(k, 101);
        assert!((out[k] - (1.0f64.hypot(x)) as f32).abs() < 1e-6, "{}", out[k]);
        assert_eq!((st.valid, st.invalid, st.empty_sectors), (1, 719, 359));
    }

    #[test]
    fn invalid_values_are_counted_and_never_chosen() {
        let inc = (TAU / 360.0) as f32;
        let mut ranges = vec![1.0f32; 360];
        ranges[0] = f32::NAN;
        ranges[1] = f32::INFINITY;
        ranges[2] = f32::NEG_INFINITY;
        ranges[3] = 0.0; // LDS-01 driver: no return
        ranges[4] = 0.05; // below range_min
        ranges[5] = 3.6; // beyond range_max
        ranges[6] = -1.0;
        let (out, st) = run(&ranges, 0.0, 359.0 * inc, inc, 3.5, Mount::default());
        assert_eq!((st.valid, st.invalid, st.empty_sectors), (353, 7, 7));
        assert!(out[..7].iter().all(|r| *r == NO_RETURN));
        assert!(out[7..].iter().all(|r| *r == 1.0));
    }

    #[test]
    fn a_clockwise_scan_is_handled_like_any_other() {
        // Negative increment (some drivers scan clockwise): beam i at −i°.
        let inc = -(TAU / 360.0) as f32;
        let ranges: Vec<f32> = (0..360).map(|i| 1.0 + i as f32 / 1000.0).collect();
        let (out, _) = run(&ranges, 0.0, 359.0 * inc, inc, 3.5, Mount::default());
        assert_eq!(out[0], ranges[0]);
        assert_eq!(out[359], ranges[1], "−1° is model beam 359");
        assert_eq!(out[1], ranges[359]);
    }

    #[test]
    fn bad_layouts_are_refused_with_what_was_wrong() {
        let ranges = vec![1.0f32; 360];
        let inc = (TAU / 360.0) as f32;
        let ok = SourceScan { angle_min: 0.0, angle_max: 359.0 * inc, angle_increment: inc, range_min: 0.12, range_max: 3.5, ranges: &ranges };
        assert!(check_layout(&ok).is_ok());
        // One beam short of angle_max (some drivers) is fine too.
        assert!(check_layout(&SourceScan { angle_max: 360.0 * inc, ..ok }).is_ok());
        let mut out = [0.0; BEAMS];
        let cases: [(SourceScan, &str, &str); 7] = [
            (SourceScan { angle_increment: 0.0, ..ok }, "increment", "angle_increment is 0"),
            (SourceScan { angle_increment: f32::NAN, ..ok }, "increment", "angle_increment is NaN"),
            (SourceScan { angle_min: f32::NAN, ..ok }, "angle", "angle_min is NaN"),
            (SourceScan { angle_max: f32::INFINITY, ..ok }, "angle", "angle_max is inf"),
            (SourceScan { ranges: &ranges[..300], ..ok }, "length", "ranges has 300 values"),
            (SourceScan { range_max: f32::NAN, ..ok }, "range_limits", "range limits"),
            (SourceScan { ranges: &[], ..ok }, "count", "ranges has 0 values"),
        ];
        for (s, kind, text) in cases {
            let e = adapt(&s, &Mount::default(), &mut out).unwrap_err();
            assert_eq!(e.kind(), kind, "{e}");
            assert!(e.to_string().contains(text), "{e}");
        }
    }
}
