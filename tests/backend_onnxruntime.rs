//! The optional onnxruntime backend (`policy.backend = "onnxruntime"`) passes the tract
//! backend's checks: the shipped models match PyTorch's reference outputs (≤ 1e-4; both CNN-LSTM
//! head modes), and the runtime drives whole lockstep episodes against the simulator with it.
//! Needs onnxruntime's shared library (`pip install onnxruntime==1.32.0`, as CI does, or
//! `ORT_DYLIB_PATH`); without it these tests fail and say so.
#![cfg(feature = "onnxruntime")]

mod common;
use common::*;


use e2enav::core::policy::{HeadMode, Policy, StartupStrategy, FEATURES, SEQ_LEN};
use e2enav::ports::model::Backend;
use e2enav_msgs::wire::BEAMS;

const TOL: f32 = 1e-4;

fn ensure_onnxruntime() {
    assert!(e2enav::ports::ort_backend::find_onnxruntime().is_some(), "onnxruntime's shared library not found: `pip install onnxruntime==1.32.0` or set ORT_DYLIB_PATH");
}

fn goal(g: &[f32]) -> [f64; 3] {
    [g[0] as f64, g[1] as f64, g[2] as f64]
}

#[test]
fn onnxruntime_backend_matches_pytorch_on_both_models_and_both_heads() {
    ensure_onnxruntime();
    let fx = load_json("models/fixtures/cnn_reference.json");
    let mut cnn = e2enav::ports::model::load_cnn_with(&repo().join("models/cnn.json"), Backend::Onnxruntime).unwrap();
    let (raw, goals, want) = (rows(&fx["raw_lidar"]), rows(&fx["goal_robot"]), rows(&fx["cmd_norm"]));
    for i in 0..raw.len() {
        cnn.prepare(&raw[i].as_slice().try_into().unwrap(), goal(&goals[i]));
        let out = cnn.infer_normalized().unwrap();
        assert!(max_abs_diff(&out, &want[i]) <= TOL, "CNN frame {i}: onnxruntime {out:?} vs PyTorch {:?}", want[i]);
    }

    let fx = load_json("models/fixtures/cnn_lstm_reference.json");
    let (raw, goals, feats) = (rows(&fx["raw_lidar"]), rows(&fx["goal_robot"]), rows(&fx["features"]));
    let windows = fx["windows"].as_array().unwrap();
    for head in [HeadMode::Full, HeadMode::Split, HeadMode::SplitNative] {
        let mut p = e2enav::ports::model::load_cnn_lstm_with(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None, head, Backend::Onnxruntime).unwrap();
        for i in 0..raw.len() {
            let r: [f32; BEAMS] = raw[i].as_slice().try_into().unwrap();
            p.prepare(&r, goal(&goals[i]));
            let f = *p.encode_frame().unwrap();
            assert!(max_abs_diff(&f, &feats[i]) <= TOL, "{head:?}: features of frame {i}");
        }
        for (k, w) in windows.iter().enumerate() {
            let flat: Vec<f32> = rows(&w["features"]).concat();
            assert_eq!(flat.len(), SEQ_LEN * FEATURES);
            let mut out = [0f32; 2];
            match head {
                HeadMode::Full => p.run_head(&flat, &mut out).unwrap(),
                HeadMode::Split | HeadMode::SplitNative => p.run_split_head(&flat, &mut out).unwrap(),
            }
            let want = vec_f(&w["head_cmd_norm"]);
            assert!(max_abs_diff(&out, &want) <= TOL, "{head:?} window {k}: onnxruntime {out:?} vs PyTorch {want:?}");
        }
    }
}

#[test]
fn runtime_drives_closed_loop_episodes_on_onnxruntime_as_on_tract() {
    ensure_onnxruntime();
    let ort_ok = successes(&eval2_lockstep_episodes("ort_onnxruntime", &["--backend", "onnxruntime"]));
    let tract_ok = successes(&eval2_lockstep_episodes("ort_tract", &["--backend", "tract"]));
    assert!(tract_ok >= 2, "tract reaches the goals of these eval2 episodes: {tract_ok}/3");
    // The engines differ by float rounding only: the same episodes end the same way (one may flip).
    assert!(ort_ok + 1 >= tract_ok, "onnxruntime {ort_ok}/3 vs tract {tract_ok}/3");
}
