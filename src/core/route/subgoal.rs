//! The local subgoal the policy gets: on the path, at most `lookahead` from the robot and in
//! line of sight on the current scan, with the path's heading there; the real goal pose once
//! that is within reach and in sight. Without a path yet, a point towards the goal at the
//! look-ahead (so a goal far beyond the training range is never fed to the network).
//!
//! "In sight" adds a corridor to the ray when `half_width > 0`: no scan return within `half_width` of the
//! straight segment from the robot to the point. A ray alone lets the subgoal sit past a
//! cylinder's edge when the robot is off the path near a gap; the policy then drives at the
//! edge, collision_stop holds it and the escape turn and the policy take turns forever (the
//! BARN-like tune failures). With the corridor the subgoal is a point the footprint can reach
//! straight, so the robot first gets back onto the path.

use e2enav_msgs::frames::wrap_angle;
use e2enav_msgs::wire::BEAMS;

/// The scan as the subgoal check needs it.
#[derive(Debug, Clone, Copy)]
pub struct ScanView<'a> {
    pub ranges: &'a [f32; BEAMS],
    pub angle_min: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
}

impl ScanView<'_> {
    pub fn valid(&self, r: f32) -> bool {
        r.is_finite() && r >= self.range_min && r <= self.range_max
    }

    /// Nothing closer than `p` (odom frame) on the three beams around its bearing from `pose`.
    pub fn sees(&self, pose: (f64, f64, f64), p: (f64, f64)) -> bool {
        let (dx, dy) = (p.0 - pose.0, p.1 - pose.1);
        let d = dx.hypot(dy);
        if d < 1e-6 {
            return true;
        }
        let bearing = wrap_angle(dy.atan2(dx) - pose.2 - self.angle_min as f64);
        let inc = self.angle_increment as f64;
        let centre = (bearing.rem_euclid(std::f64::consts::TAU) / inc).round() as i64;
        (-1..=1).all(|k| {
            let r = self.ranges[(centre + k).rem_euclid(BEAMS as i64) as usize];
            !self.valid(r) || r as f64 >= d - 0.05
        })
    }
}

/// The scan's returns in the robot frame, for corridor checks (computed once per tick, on the
/// stack; invalid beams are `None`).
pub struct Returns([Option<(f64, f64)>; BEAMS]);

impl Returns {
    pub fn of(scan: &ScanView) -> Self {
        let mut pts = [None; BEAMS];
        for (i, (&r, p)) in scan.ranges.iter().zip(pts.iter_mut()).enumerate() {
            if scan.valid(r) {
                let a = (scan.angle_min + i as f32 * scan.angle_increment) as f64;
                *p = Some((r as f64 * a.cos(), r as f64 * a.sin()));
            }
        }
        Self(pts)
    }

    /// No return within `half_width` of the segment from `pose` to `p` (odom frame).
    pub fn corridor_clear(&self, pose: (f64, f64, f64), p: (f64, f64), half_width: f64) -> bool {
        let (dx, dy) = (p.0 - pose.0, p.1 - pose.1);
        // The segment in the robot frame: from the origin to (sx, sy).
        let (sn, cs) = pose.2.sin_cos();
        let (sx, sy) = (cs * dx + sn * dy, -sn * dx + cs * dy);
        let len2 = sx * sx + sy * sy;
        let hw2 = half_width * half_width;
        self.0.iter().flatten().all(|&(qx, qy)| {
            let t = if len2 > 0.0 { ((qx * sx + qy * sy) / len2).clamp(0.0, 1.0) } else { 0.0 };
            let (ex, ey) = (qx - t * sx, qy - t * sy);
            ex * ex + ey * ey >= hw2
        })
    }
}

/// Index of the path point nearest to the robot (0 for an empty path).
pub fn nearest_index(path: &[[f64; 2]], pose: (f64, f64, f64)) -> usize {
    let d2 = |p: &[f64; 2]| (p[0] - pose.0).powi(2) + (p[1] - pose.1).powi(2);
    (0..path.len()).min_by(|&a, &b| d2(&path[a]).total_cmp(&d2(&path[b]))).unwrap_or(0)
}

/// The goal to give the policy this tick (odom frame). `path` runs from near the robot to the
/// goal (empty when there is none). `half_width`: the corridor "in sight" asks for (0 = a ray);
/// where no path point within the look-ahead has a clear corridor, the ray decides as before.
pub fn choose(path: &[[f64; 2]], pose: (f64, f64, f64), goal: (f64, f64, f64), scan: &ScanView, lookahead: f64, half_width: f64) -> (f64, f64, f64) {
    let dist = |p: (f64, f64)| (p.0 - pose.0).hypot(p.1 - pose.1);
    let returns = (half_width > 0.0).then(|| Returns::of(scan));
    let clear = |p: (f64, f64)| returns.as_ref().is_none_or(|r| r.corridor_clear(pose, p, half_width));
    if dist((goal.0, goal.1)) <= lookahead && scan.sees(pose, (goal.0, goal.1)) && clear((goal.0, goal.1)) {
        return goal;
    }
    if path.len() >= 2 {
        let nearest = nearest_index(path, pose);
        let (mut by_ray, mut by_corridor) = (None, None);
        for (j, p) in path.iter().enumerate().skip(nearest) {
            if dist((p[0], p[1])) > lookahead {
                break;
            }
            if scan.sees(pose, (p[0], p[1])) {
                by_ray = Some(j);
                if returns.is_some() && clear((p[0], p[1])) {
                    by_corridor = Some(j);
                }
            }
        }
        let j = by_corridor.or(by_ray).unwrap_or((nearest + 1).min(path.len() - 1));
        let (a, b) = if j + 1 < path.len() { (path[j], path[j + 1]) } else { (path[j - 1], path[j]) };
        let heading = (b[1] - a[1]).atan2(b[0] - a[0]);
        if j == path.len() - 1 && dist((goal.0, goal.1)) <= lookahead {
            return goal;
        }
        return (path[j][0], path[j][1], heading);
    }
    let dir = (goal.1 - pose.1).atan2(goal.0 - pose.0);
    let d = dist((goal.0, goal.1)).min(lookahead);
    (pose.0 + d * dir.cos(), pose.1 + d * dir.sin(), dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(ranges: &[f32; BEAMS]) -> ScanView<'_> {
        ScanView { ranges, angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32, range_min: 0.12, range_max: 3.5 }
    }

    #[test]
    fn the_subgoal_stays_in_sight_and_within_the_lookahead() {
        // An L-shaped path: 3 m along +x, then 3 m along +y.
        let mut path: Vec<[f64; 2]> = (0..=30).map(|k| [k as f64 * 0.1, 0.0]).collect();
        path.extend((1..=30).map(|k| [3.0, k as f64 * 0.1]));
        let open = [f32::INFINITY; BEAMS];
        let g = choose(&path, (0.0, 0.0, 0.0), (3.0, 3.0, 1.0), &view(&open), 2.0, 0.0);
        assert!((g.0 - 2.0).abs() < 1e-9 && g.1 == 0.0 && g.2.abs() < 1e-9, "{g:?}");
        // Near the corner the subgoal is on the second leg, heading +y.
        let g = choose(&path, (2.5, 0.0, 0.0), (3.0, 3.0, 1.0), &view(&open), 2.0, 0.0);
        assert!(g.0 == 3.0 && g.1 > 1.0 && (g.2 - std::f64::consts::FRAC_PI_2).abs() < 1e-9, "{g:?}");
        // A wall 1 m ahead hides the path points beyond it: the subgoal is in front of it.
        let mut wall = [f32::INFINITY; BEAMS];
        for b in [358, 359, 0, 1, 2] {
            wall[b] = 1.0;
        }
        let g = choose(&path, (0.0, 0.0, 0.0), (3.0, 3.0, 1.0), &view(&wall), 2.0, 0.0);
        assert!(g.0 <= 1.05 && g.0 > 0.5, "{g:?}");
        // Close and in sight: the real goal pose.
        assert_eq!(choose(&path, (3.0, 1.5, 0.0), (3.0, 3.0, 1.0), &view(&open), 2.0, 0.0), (3.0, 3.0, 1.0));
        // No path: towards the goal at the look-ahead, never farther.
        let g = choose(&[], (0.0, 0.0, 0.0), (30.0, 40.0, 0.0), &view(&open), 2.0, 0.0);
        assert!((g.0.hypot(g.1) - 2.0).abs() < 1e-9 && (g.2 - (40f64).atan2(30.0)).abs() < 1e-9);
    }

    #[test]
    fn a_corridor_keeps_the_subgoal_off_a_cylinder_edge() {
        // Path along +x from the origin; the robot stands 0.15 m left of it, heading +x. A
        // return 0.30 m ahead and 0.06 m left of the robot: the ray to each path point passes
        // it, but the footprint (0.105 m) would not.
        let path: Vec<[f64; 2]> = (0..=20).map(|k| [k as f64 * 0.05, 0.0]).collect();
        let mut ranges = [f32::INFINITY; BEAMS];
        let (qx, qy) = (0.30f64, 0.03f64);
        let beam = (qy.atan2(qx) / (std::f64::consts::TAU / BEAMS as f64)).round() as usize;
        ranges[beam] = qx.hypot(qy) as f32;
        let pose = (0.0, 0.15, 0.0);
        let ray = choose(&path, pose, (5.0, 0.0, 0.0), &view(&ranges), 1.0, 0.0);
        let corridor = choose(&path, pose, (5.0, 0.0, 0.0), &view(&ranges), 1.0, 0.105);
        // The ray takes the farthest point (0.99 m along); the corridor one it can reach straight.
        assert!(ray.0 > 0.95, "{ray:?}");
        assert!(corridor.0 < ray.0 && corridor.0 >= 0.0, "{corridor:?}");
        let r = Returns::of(&view(&ranges));
        assert!(r.corridor_clear(pose, (corridor.0, corridor.1), 0.105));
        assert!(!r.corridor_clear(pose, (ray.0, ray.1), 0.105));
        // Nothing clear: the ray's choice stands (never a point behind the nearest).
        let mut wall = [f32::INFINITY; BEAMS];
        for b in (0..40).chain(320..360) {
            wall[b] = 0.13;
        }
        let g = choose(&path, (0.0, 0.0, 0.0), (5.0, 0.0, 0.0), &view(&wall), 1.0, 0.105);
        assert!(g.0 >= 0.0 && g.0 <= 0.2, "{g:?}");
    }
}
