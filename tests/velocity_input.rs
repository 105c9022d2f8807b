//! A CNN exported with the measured-velocity input (`velocity` [1, 2], `train.py --velocity-input`)
//! is recognised from its metadata and fed lidar, goal and the normalised odometry twist in that
//! order, on tract and on onnxruntime. The network is a PyTorch-exported probe whose output says
//! what it was fed: cmd = velocity + 0.5·goal[:2] + 0.25·mean(lidar), all normalised
//! (`tests/fixtures/velocity_probe/make_velocity_probe.py`).

mod common;
use common::*;

use e2enav::core::policy::{CnnPolicy, Policy};
use e2enav::ports::model::Backend;
use e2enav_msgs::wire::BEAMS;

const PROBE: &str = "tests/fixtures/velocity_probe/cnn.json";

/// What the probe must answer, from the normalisation in its metadata.
fn expected(ranges: &[f32; BEAMS], goal: [f64; 3], v: f64, w: f64) -> [f32; 2] {
    let lidar_mean = ranges.iter().map(|r| (r - 1.0) / 2.0).sum::<f32>() / BEAMS as f32;
    let goal_n = [(goal[0] as f32 - 0.5) / 1.0, goal[1] as f32 / 2.0];
    let vel_n = [(v as f32 - 0.1) / 0.05, w as f32 / 2.0];
    [vel_n[0] + 0.5 * goal_n[0] + 0.25 * lidar_mean, vel_n[1] + 0.5 * goal_n[1] + 0.25 * lidar_mean]
}

fn check_probe(mut p: CnnPolicy, backend: &str) {
    assert!(p.uses_velocity(), "{backend}: the `velocity` input was not recognised");
    let mut ranges = [0f32; BEAMS];
    for (k, r) in ranges.iter_mut().enumerate() {
        *r = 0.5 + (k % 7) as f32 * 0.4;
    }
    for (goal, (v, w)) in [([1.0, 0.5, 0.2], (0.0, 0.0)), ([2.0, -1.0, -0.3], (0.22, -1.5)), ([0.3, 0.1, 3.0], (0.07, 2.5))] {
        p.set_velocity(v, w);
        p.prepare(&ranges, goal);
        let out = p.infer_normalized().unwrap();
        let want = expected(&ranges, goal, v, w);
        for k in 0..2 {
            assert!((out[k] - want[k]).abs() <= 1e-5, "{backend}: goal {goal:?} twist ({v}, {w}): output {out:?}, expected {want:?}");
        }
    }
}

#[test]
fn a_cnn_with_the_velocity_input_is_fed_the_normalised_twist_on_tract() {
    let p = e2enav::ports::model::load_cnn(&repo().join(PROBE)).unwrap();
    check_probe(p, "tract");
    // the shipped CNN has no such input
    let shipped = e2enav::ports::model::load_cnn(&repo().join("models/cnn.json")).unwrap();
    assert!(!shipped.uses_velocity());
}

#[cfg(feature = "onnxruntime")]
#[test]
fn a_cnn_with_the_velocity_input_is_fed_the_normalised_twist_on_onnxruntime() {
    assert!(e2enav::ports::ort_backend::find_onnxruntime().is_some(), "onnxruntime's shared library not found: `pip install onnxruntime==1.32.0` or set ORT_DYLIB_PATH");
    let p = e2enav::ports::model::load_cnn_with(&repo().join(PROBE), Backend::Onnxruntime).unwrap();
    check_probe(p, "onnxruntime");
}

/// Metadata that declares a third input other than `velocity` is refused against the graph.
#[test]
fn a_third_input_must_be_the_velocity() {
    let dir = std::env::temp_dir().join(format!("e2enav_velocity_probe_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(repo().join("tests/fixtures/velocity_probe/cnn.onnx"), dir.join("cnn.onnx")).unwrap();
    let text = std::fs::read_to_string(repo().join(PROBE)).unwrap().replace("\"velocity\"", "\"speed\"");
    std::fs::write(dir.join("cnn.json"), text).unwrap();
    let e = e2enav::ports::model::load_cnn(&dir.join("cnn.json")).err().expect("refused").to_string();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(e.contains("cnn.json") && e.contains("inputs"), "{e}");
}
