//! The local subgoal the policy gets: on the path, at most `lookahead` from the robot and in
//! line of sight on the current scan, with the path's heading there; the real goal pose once
//! that is within reach and in sight. Without a path yet, a point towards the goal at the
//! look-ahead (so a goal far beyond the training range is never fed to the network).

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

/// Index of the path point nearest to the robot (0 for an empty path).
pub fn nearest_index(path: &[[f64; 2]], pose: (f64, f64, f64)) -> usize {
    let d2 = |p: &[f64; 2]| (p[0] - pose.0).powi(2) + (p[1] - pose.1).powi(2);
    (0..path.len()).min_by(|&a, &b| d2(&path[a]).total_cmp(&d2(&path[b]))).unwrap_or(0)
}

/// The goal to give the policy this tick (odom frame). `path` runs from near the robot to the
/// goal (empty when there is none).
pub fn choose(path: &[[f64; 2]], pose: (f64, f64, f64), goal: (f64, f64, f64), scan: &ScanView, lookahead: f64) -> (f64, f64, f64) {
    let dist = |p: (f64, f64)| (p.0 - pose.0).hypot(p.1 - pose.1);
    if dist((goal.0, goal.1)) <= lookahead && scan.sees(pose, (goal.0, goal.1)) {
        return goal;
    }
    if path.len() >= 2 {
        let nearest = nearest_index(path, pose);
        let mut chosen = None;
        for (j, p) in path.iter().enumerate().skip(nearest) {
            if dist((p[0], p[1])) > lookahead {
                break;
            }
            if scan.sees(pose, (p[0], p[1])) {
                chosen = Some(j);
            }
        }
        let j = chosen.unwrap_or((nearest + 1).min(path.len() - 1));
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
        let g = choose(&path, (0.0, 0.0, 0.0), (3.0, 3.0, 1.0), &view(&open), 2.0);
        assert!((g.0 - 2.0).abs() < 1e-9 && g.1 == 0.0 && g.2.abs() < 1e-9, "{g:?}");
        // Near the corner the subgoal is on the second leg, heading +y.
        let g = choose(&path, (2.5, 0.0, 0.0), (3.0, 3.0, 1.0), &view(&open), 2.0);
        assert!(g.0 == 3.0 && g.1 > 1.0 && (g.2 - std::f64::consts::FRAC_PI_2).abs() < 1e-9, "{g:?}");
        // A wall 1 m ahead hides the path points beyond it: the subgoal is in front of it.
        let mut wall = [f32::INFINITY; BEAMS];
        for b in [358, 359, 0, 1, 2] {
            wall[b] = 1.0;
        }
        let g = choose(&path, (0.0, 0.0, 0.0), (3.0, 3.0, 1.0), &view(&wall), 2.0);
        assert!(g.0 <= 1.05 && g.0 > 0.5, "{g:?}");
        // Close and in sight: the real goal pose.
        assert_eq!(choose(&path, (3.0, 1.5, 0.0), (3.0, 3.0, 1.0), &view(&open), 2.0), (3.0, 3.0, 1.0));
        // No path: towards the goal at the look-ahead, never farther.
        let g = choose(&[], (0.0, 0.0, 0.0), (30.0, 40.0, 0.0), &view(&open), 2.0);
        assert!((g.0.hypot(g.1) - 2.0).abs() < 1e-9 && (g.2 - (40f64).atan2(30.0)).abs() < 1e-9);
    }
}
