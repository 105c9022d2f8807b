//! The split CNN-LSTM head (issue 15: each frame's input projections computed once, per tick
//! only the recurrent part) gives the one-graph head's outputs: on PyTorch's reference windows
//! (≤ 1e-5 against PyTorch and against the full ONNX head) and, through the whole policy (ring
//! of projections, start-up padding, resets on a new goal), on ≥ 1000 windows of scans recorded
//! from a closed-loop run against the simulator. Both ways of running the recurrent part: the
//! `head_recurrent` ONNX graph (`split`) and the Rust recurrence (`split_native`).

mod common;
use common::*;

use std::process::{Command, Stdio};
use std::time::Duration;

use e2enav::core::policy::{CnnLstmPolicy, HeadMode, Policy, StartupStrategy, FEATURES, SEQ_LEN};
use e2enav_msgs::frames::goal_in_robot_frame;

const TOL: f32 = 1e-5;

fn load(head: HeadMode) -> CnnLstmPolicy {
    e2enav::ports::model::load_cnn_lstm_with(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None, head, e2enav::ports::model::Backend::Tract).expect("models/cnn_lstm.json")
}

#[test]
fn split_head_matches_pytorch_and_the_full_head_on_reference_windows() {
    for mode in [HeadMode::Split, HeadMode::SplitNative] {
        split_head_on_reference_windows(mode);
    }
}

fn split_head_on_reference_windows(mode: HeadMode) {
    let fx = load_json("models/fixtures/cnn_lstm_reference.json");
    let split = load(mode);
    assert_eq!(split.head_mode(), mode);
    let windows = fx["windows"].as_array().unwrap();
    assert!(windows.len() >= 4, "fixture has {} windows", windows.len());
    for (k, w) in windows.iter().enumerate() {
        let flat: Vec<f32> = rows(&w["features"]).concat();
        assert_eq!(flat.len(), SEQ_LEN * FEATURES);
        let (mut got, mut full) = ([0f32; 2], [0f32; 2]);
        split.run_split_head(&flat, &mut got).unwrap();
        split.run_head(&flat, &mut full).unwrap();
        let want = vec_f(&w["head_cmd_norm"]);
        assert!(max_abs_diff(&got, &want) <= TOL, "{mode:?} window {k}: split {got:?} vs PyTorch {want:?}");
        assert!(max_abs_diff(&got, &full) <= TOL, "{mode:?} window {k}: split {got:?} vs full ONNX head {full:?}");
    }
    // The comparison can fail: a window in the wrong order gives another command (the last
    // window: eight distinct frames, not the start-up padding of the first ones).
    let last = &windows[windows.len() - 1]["features"];
    let (mut a, mut b) = ([0f32; 2], [0f32; 2]);
    split.run_split_head(&rows(last).into_iter().rev().flatten().collect::<Vec<f32>>(), &mut a).unwrap();
    split.run_split_head(&rows(last).concat(), &mut b).unwrap();
    assert!(max_abs_diff(&a, &b) > 1e-4, "order must matter: {a:?} vs {b:?}");
}

#[test]
fn split_head_policy_matches_the_full_head_on_1000_recorded_windows() {
    // Record a closed-loop lockstep run: real simulator scans, odometry and goals. 20 episodes
    // of at most 30 s: well over 1000 windows whichever shipped model drives (a better model
    // ends its episodes sooner; 14 episodes sufficed for one CNN-LSTM, not for the other).
    let ns = unique_namespace("split");
    let dir = temp_dir("head_split");
    let mut rt = Command::new(workspace_bin("e2enav"));
    rt.args(["run", "--config"]).arg(repo().join("config/runtime.toml")).args(["--namespace", &ns, "--clock", "lockstep", "--record"]).arg(dir.join("run.mcap"));
    let mut rt = Reaped::new(rt.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap());
    let mut sim = Command::new(workspace_bin("sim_bridge"));
    sim.args(["serve", "--world", "eval1", "--clock", "lockstep", "--namespace", &ns, "--seed", "21", "--time-limit", "30", "--episodes", "20"]);
    let mut sim = Reaped::new(sim.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap());
    assert!(sim.wait_for(Duration::from_secs(300)).expect("sim finishes").success());
    rt.interrupt();
    assert!(rt.wait_for(Duration::from_secs(10)).expect("runtime exits").success());
    let samples = e2enav::ports::record::read(&dir.join("run.mcap")).unwrap();

    // Both heads through the whole policy on the same frames, reset on each new goal.
    let (mut full, mut split, mut native) = (load(HeadMode::Full), load(HeadMode::Split), load(HeadMode::SplitNative));
    let (mut compared, mut goals, mut worst, mut worst_native) = (0usize, 0usize, [0f64; 2], [0f64; 2]);
    let mut goal_id = None;
    for s in &samples {
        let (Some(scan), Some(odom), Some(goal)) = (s.inputs.scan, s.inputs.odom, s.inputs.goal) else { continue };
        if goal_id != Some(goal.id) {
            goal_id = Some(goal.id);
            goals += 1;
            full.reset();
            split.reset();
            native.reset();
        }
        let g = goal_in_robot_frame((odom.x, odom.y, odom.theta), (goal.x, goal.y, goal.theta));
        full.prepare(&scan.ranges, g);
        split.prepare(&scan.ranges, g);
        native.prepare(&scan.ranges, g);
        let (a, b, n) = (full.infer().unwrap(), split.infer().unwrap(), native.infer().unwrap());
        assert_eq!(a.source, b.source);
        assert_eq!(a.source, n.source);
        assert!(b.v.is_finite() && b.w.is_finite() && n.v.is_finite() && n.w.is_finite());
        worst[0] = worst[0].max((a.v - b.v).abs());
        worst[1] = worst[1].max((a.w - b.w).abs());
        worst_native[0] = worst_native[0].max((a.v - n.v).abs());
        worst_native[1] = worst_native[1].max((a.w - n.w).abs());
        compared += 1;
    }
    assert!(compared >= 1000, "need ≥ 1000 recorded windows, got {compared} ({} samples)", samples.len());
    assert!(goals >= 5, "the recording spans several goals (start-up windows included): {goals}");
    // The heads agree to float rounding (1e-5 in normalised units; v and ω stds are < 1).
    assert!(worst[0] <= TOL as f64 && worst[1] <= TOL as f64, "max |full − split| over {compared} windows: v {:.2e}, ω {:.2e}", worst[0], worst[1]);
    assert!(worst_native[0] <= TOL as f64 && worst_native[1] <= TOL as f64, "max |full − split_native| over {compared} windows: v {:.2e}, ω {:.2e}", worst_native[0], worst_native[1]);
    eprintln!(
        "{compared} recorded windows over {goals} goals: max |full − split| v {:.2e} m/s, ω {:.2e} rad/s; max |full − split_native| v {:.2e} m/s, ω {:.2e} rad/s",
        worst[0], worst[1], worst_native[0], worst_native[1]
    );
}
