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

/// `policy.startup_cnn_model` names the CNN-LSTM's start-up CNN apart from the CNN policy's
/// model: with the probe there, the CNN-LSTM takes the twist (its start-up CNN does) while the
/// CNN policy of the same config does not, and `e2enav check` lists the probe's file with its
/// `velocity` input; `--startup-cnn-model` makes the same choice from the command line.
#[test]
fn the_start_up_cnn_has_its_own_key_and_flag() {
    let dir = temp_dir("startup_cnn_key");
    let probe = repo().join(PROBE);
    let shipped = std::fs::read_to_string(repo().join("config/runtime.toml")).unwrap().replace("\"../models/", &format!("\"{}/", repo().join("models").display()));
    let unset = "startup_cnn_model = \"\"";
    assert!(shipped.contains(unset), "the shipped config lists the key, unset");
    let text = shipped.replacen(unset, &format!("startup_cnn_model = {:?}", probe.display().to_string()), 1);
    let cfg_path = dir.join("runtime.toml");
    std::fs::write(&cfg_path, &text).unwrap();
    let mut cfg = e2enav::ports::config::Config::load(&cfg_path).unwrap();
    assert_eq!(cfg.startup_cnn(), probe);
    cfg.allow_untrained = true; // the probe is marked untrained: it is not a policy
    let (lstm, _) = e2enav::runtime::load_policy(&cfg).unwrap();
    assert!(lstm.name() == "cnn_lstm" && lstm.uses_velocity(), "the CNN-LSTM's start-up CNN is the probe");
    cfg.policy = e2enav::ports::config::PolicyKind::Cnn;
    let (cnn, _) = e2enav::runtime::load_policy(&cfg).unwrap();
    assert!(cnn.name() == "cnn" && !cnn.uses_velocity(), "the CNN policy stays policy.cnn_model");
    let check = |args: &[&str]| {
        let out = std::process::Command::new(workspace_bin("e2enav")).arg("check").args(args).arg("--allow-untrained").env_remove("E2ENAV_SIM_BRIDGE").env_remove("E2ENAV_WORLDS").output().unwrap();
        (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr))
    };
    let (ok, out) = check(&["--config", cfg_path.to_str().unwrap()]);
    assert!(ok && out.contains("velocity_probe/cnn.json") && out.contains("velocity [1, 2]"), "{out}");
    let (ok, out) = check(&["--startup-cnn-model", probe.to_str().unwrap()]);
    assert!(ok && out.contains("velocity_probe/cnn.json") && out.contains("velocity [1, 2]"), "{out}");
    std::fs::remove_dir_all(&dir).ok();
}
