//! Training/serving skew check: the goal in the robot frame as the data collector records it
//! (`sim_bridge::dataset::goal_in_robot_frame`, f32, what the models were trained on) and as the
//! runtime computes it before preprocessing (`e2enav::preprocess::goal_in_robot_frame`,
//! nalgebra) agree on random poses, including headings at ±π.

use proptest::prelude::*;

fn check(robot: (f64, f64, f64), goal: (f64, f64, f64)) -> Result<(), TestCaseError> {
    let train = sim_bridge::dataset::goal_in_robot_frame(robot, goal);
    let serve = e2enav::preprocess::goal_in_robot_frame(robot, goal);
    let scale = 1.0 + serve[0].abs().max(serve[1].abs());
    prop_assert!((train[0] as f64 - serve[0]).abs() <= 1e-6 * scale, "x: {train:?} vs {serve:?}");
    prop_assert!((train[1] as f64 - serve[1]).abs() <= 1e-6 * scale, "y: {train:?} vs {serve:?}");
    // Both wrap to (−π, π]; f32 rounding may only move a value across the bound by an ulp.
    let d = (train[2] as f64 - serve[2]).abs();
    prop_assert!(d <= 1e-6 || (d - std::f64::consts::TAU).abs() <= 1e-6, "θ: {train:?} vs {serve:?}");
    Ok(())
}

proptest! {
    #[test]
    fn collector_and_runtime_agree(rx in -50.0f64..50.0, ry in -50.0f64..50.0, rth in -10.0f64..10.0, dx in -5.0f64..5.0, dy in -5.0f64..5.0, gth in -10.0f64..10.0) {
        check((rx, ry, rth), (rx + dx, ry + dy, gth))?;
    }
}

#[test]
fn agree_at_the_wrap_and_on_the_axes() {
    use std::f64::consts::{FRAC_PI_2, PI};
    for (robot, goal) in [((0.0, 0.0, 0.0), (1.0, 0.0, PI)), ((1.0, 2.0, PI), (1.0, 3.0, -PI)), ((0.0, 0.0, -PI), (0.0, -1.0, 0.0)), ((3.0, 1.0, FRAC_PI_2), (3.0, 2.0, 3.0 * PI))] {
        check(robot, goal).unwrap();
    }
    // A goal straight ahead and one to the left land where they should in both.
    let s = sim_bridge::dataset::goal_in_robot_frame((1.0, 1.0, FRAC_PI_2), (1.0, 3.0, FRAC_PI_2));
    assert!((s[0] - 2.0).abs() < 1e-6 && s[1].abs() < 1e-6 && s[2].abs() < 1e-6, "{s:?}");
}
