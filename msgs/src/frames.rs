//! Frames shared by training data and serving: the one goal transform both use, so the policy
//! sees at run time exactly the relative goal it was trained on.

use std::f64::consts::{PI, TAU};

/// Wrap an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let x = (a + PI).rem_euclid(TAU) - PI;
    if x <= -PI {
        x + TAU
    } else {
        x
    }
}

/// The goal pose (odom frame) seen from the robot pose (odom frame), both as (x, y, θ):
/// (x forward, y left, θ = goal yaw − robot yaw wrapped to (−π, π]).
pub fn goal_in_robot_frame(robot: (f64, f64, f64), goal: (f64, f64, f64)) -> [f64; 3] {
    let (dx, dy) = (goal.0 - robot.0, goal.1 - robot.1);
    let (s, c) = robot.2.sin_cos();
    [c * dx + s * dy, -s * dx + c * dy, wrap_angle(goal.2 - robot.2)]
}

/// The inverse: a pose given relative to the robot (x forward, y left, θ relative yaw) in the
/// frame the robot pose is in, θ wrapped to (−π, π]. Composing poses is this too.
pub fn goal_from_robot_frame(robot: (f64, f64, f64), rel: (f64, f64, f64)) -> [f64; 3] {
    let (s, c) = robot.2.sin_cos();
    [robot.0 + c * rel.0 - s * rel.1, robot.1 + s * rel.0 + c * rel.1, wrap_angle(robot.2 + rel.2)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry2, Point2, Vector2};
    use proptest::prelude::*;

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-0.5 - TAU) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn goal_transform_matches_hand_computation() {
        // Robot at (1, 1) facing +y; goal at (1, 3) facing −x: 2 m ahead, turn +90°.
        let g = goal_in_robot_frame((1.0, 1.0, PI / 2.0), (1.0, 3.0, PI));
        assert!((g[0] - 2.0).abs() < 1e-12 && g[1].abs() < 1e-12 && (g[2] - PI / 2.0).abs() < 1e-12);
        let g = goal_in_robot_frame((0.0, 0.0, 0.0), (0.0, -1.0, -3.0));
        assert!(g[0].abs() < 1e-12 && (g[1] + 1.0).abs() < 1e-12 && (g[2] + 3.0).abs() < 1e-12);
        // Across the ±π seam: 3 → −3 is a +0.28 rad turn, not −6.
        let g = goal_in_robot_frame((0.0, 0.0, 3.0), (0.0, 0.0, -3.0));
        assert!((g[2] - (-6.0 + TAU)).abs() < 1e-12);
    }

    proptest! {
        /// Against an independent formulation (nalgebra's rigid-body inverse), over random
        /// poses including yaws far outside (−π, π].
        #[test]
        fn goal_transform_equals_the_inverse_isometry(
            rx in -50.0f64..50.0, ry in -50.0f64..50.0, rt in -20.0f64..20.0,
            gx in -50.0f64..50.0, gy in -50.0f64..50.0, gt in -20.0f64..20.0,
        ) {
            let g = goal_in_robot_frame((rx, ry, rt), (gx, gy, gt));
            let p = Isometry2::new(Vector2::new(rx, ry), rt).inverse_transform_point(&Point2::new(gx, gy));
            prop_assert!((g[0] - p.x).abs() < 1e-9 && (g[1] - p.y).abs() < 1e-9, "{g:?} vs {p:?}");
            prop_assert!(g[2] > -PI && g[2] <= PI);
            // Same angle modulo 2π.
            let d = (g[2] - (gt - rt)).rem_euclid(TAU);
            prop_assert!(d < 1e-9 || (TAU - d) < 1e-9, "θ {} vs {}", g[2], gt - rt);
            // Distance is preserved.
            prop_assert!((g[0].hypot(g[1]) - (gx - rx).hypot(gy - ry)).abs() < 1e-9);
            // And back: the inverse gives the goal again (yaw modulo 2π).
            let b = goal_from_robot_frame((rx, ry, rt), (g[0], g[1], g[2]));
            prop_assert!((b[0] - gx).abs() < 1e-9 && (b[1] - gy).abs() < 1e-9, "{b:?}");
            prop_assert!(wrap_angle(b[2] - gt).abs() < 1e-9 && b[2] > -PI && b[2] <= PI);
        }
    }
}
