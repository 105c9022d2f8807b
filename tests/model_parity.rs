//! The shipped ONNX models run by tract match the reference outputs PyTorch saved at export
//! (≤ 1e-4), on single and repeated calls, and the runtime's preprocessing equals the
//! training code's on the same vectors.

mod common;
use common::*;

use e2enav::ports::config::default_config_path;
use e2enav::core::policy::{Policy, StartupStrategy, FEATURES, SEQ_LEN};
use e2enav_msgs::wire::BEAMS;

const TOL: f32 = 1e-4;

fn frame(raw: &[f32]) -> [f32; BEAMS] {
    raw.try_into().expect("360 ranges")
}

fn goal(g: &[f32]) -> [f64; 3] {
    [g[0] as f64, g[1] as f64, g[2] as f64]
}

#[test]
fn cnn_matches_pytorch_and_preprocessing_matches_training() {
    let fx = load_json("models/fixtures/cnn_reference.json");
    let mut p = e2enav::ports::model::load_cnn(&repo().join("models/cnn.json")).unwrap();
    let raw = rows(&fx["raw_lidar"]);
    let goals = rows(&fx["goal_robot"]);
    let want_l = rows(&fx["lidar_norm"]);
    let want_g = rows(&fx["goal_norm"]);
    let want = rows(&fx["cmd_norm"]);
    let want_cmd = rows(&fx["cmd"]);
    assert!(raw[0].iter().any(|r| r.is_nan()) && raw[0].iter().any(|r| r.is_infinite()), "fixture covers non-finite ranges");
    // Twice over: repeated calls must give the same outputs.
    for round in 0..2 {
        for i in 0..raw.len() {
            let mut l = [0f32; BEAMS];
            p.preprocessor().lidar(&frame(&raw[i]), &mut l);
            assert_eq!(max_abs_diff(&l, &want_l[i]), 0.0, "lidar preprocessing differs from training, frame {i}");
            let mut g = [0f32; 3];
            p.preprocessor().goal(goal(&goals[i]), &mut g);
            assert!(max_abs_diff(&g, &want_g[i]) <= 1e-6, "goal preprocessing frame {i}: {g:?} vs {:?}", want_g[i]);
            p.prepare(&frame(&raw[i]), goal(&goals[i]));
            let out = p.infer_normalized().unwrap();
            let err = max_abs_diff(&out, &want[i]);
            assert!(err <= TOL, "round {round} frame {i}: tract {out:?} vs PyTorch {:?} (err {err})", want[i]);
            let o = p.infer().unwrap();
            assert!(((o.v as f32) - want_cmd[i][0]).abs() <= TOL && ((o.w as f32) - want_cmd[i][1]).abs() <= 1e-3);
        }
    }
}

#[test]
fn cnn_lstm_extractor_head_and_ring_buffer_match_pytorch() {
    let fx = load_json("models/fixtures/cnn_lstm_reference.json");
    let mut p = e2enav::ports::model::load_cnn_lstm(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None).unwrap();
    let raw = rows(&fx["raw_lidar"]);
    let goals = rows(&fx["goal_robot"]);
    let feats = rows(&fx["features"]);
    let windows = fx["windows"].as_array().unwrap();
    // Extractor per frame.
    for i in 0..raw.len() {
        p.prepare(&frame(&raw[i]), goal(&goals[i]));
        let f = *p.encode_frame().unwrap();
        let err = max_abs_diff(&f, &feats[i]);
        assert!(err <= TOL, "features of frame {i}: err {err}");
    }
    // Head on each reference window, forwards then backwards: a head that kept LSTM state
    // between calls would fail the second pass.
    let order: Vec<usize> = (0..windows.len()).chain((0..windows.len()).rev()).collect();
    for &k in &order {
        let w = &windows[k];
        let flat: Vec<f32> = rows(&w["features"]).concat();
        assert_eq!(flat.len(), SEQ_LEN * FEATURES);
        let mut out = [0f32; 2];
        p.run_head(&flat, &mut out).unwrap();
        let want = vec_f(&w["head_cmd_norm"]);
        let err = max_abs_diff(&out, &want);
        assert!(err <= TOL, "window {k}: tract {out:?} vs PyTorch {want:?} (err {err})");
    }
    // The whole policy path (extractor → ring buffer → head), frame by frame from a reset,
    // reproduces the windows that end at each frame (thesis padding at start-up).
    p.reset();
    let pre = *p.preprocessor();
    let mut by_end = std::collections::HashMap::new();
    for w in windows {
        by_end.insert(w["end_frame"].as_u64().unwrap() as usize, vec_f(&w["head_cmd"]));
    }
    for i in 0..raw.len() {
        p.prepare(&frame(&raw[i]), goal(&goals[i]));
        let o = p.infer().unwrap();
        if let Some(want) = by_end.get(&i) {
            assert!(((o.v as f32) - want[0]).abs() <= TOL && ((o.w as f32) - want[1]).abs() <= 1e-3, "frame {i}: ({}, {}) vs {want:?}", o.v, o.w);
        }
    }
    let _ = pre;
}

/// Tolerance of the long parity runs, on the normalised outputs and on (v, ω) in robot units
/// alike (issue 13: ω included, not 1e-3).
const PARITY_TOL: f32 = 1e-4;

/// One frame's command against PyTorch's, v and ω in robot units within PARITY_TOL; the
/// largest errors so far in `worst`.
fn check_command(i: usize, o: &e2enav::core::policy::PolicyOutput, want: &[f32], worst: &mut (f32, f32)) {
    let (ev, ew) = (((o.v as f32) - want[0]).abs(), ((o.w as f32) - want[1]).abs());
    assert!(ev <= PARITY_TOL && ew <= PARITY_TOL, "frame {i}: tract (v {}, ω {}) vs PyTorch {want:?} (err {ev}, {ew})", o.v, o.w);
    *worst = (worst.0.max(ev), worst.1.max(ew));
}

#[test]
fn cnn_matches_pytorch_over_120_frames_v_and_omega_within_1e_4() {
    let fx = load_json("models/fixtures/cnn_parity.json");
    let mut p = e2enav::ports::model::load_cnn(&repo().join("models/cnn.json")).unwrap();
    let (raw, goals) = (rows(&fx["raw_lidar"]), rows(&fx["goal_robot"]));
    let (want_n, want) = (rows(&fx["cmd_norm"]), rows(&fx["cmd"]));
    assert!(raw.len() >= 100 && raw.len() == want.len(), "{} frames", raw.len());
    let mut worst = (0f32, 0f32);
    for i in 0..raw.len() {
        p.prepare(&frame(&raw[i]), goal(&goals[i]));
        let n = p.infer_normalized().unwrap();
        let e = max_abs_diff(&n, &want_n[i]);
        assert!(e <= PARITY_TOL, "frame {i}: normalised tract {n:?} vs PyTorch {:?} (err {e})", want_n[i]);
        let o = p.infer().unwrap();
        check_command(i, &o, &want[i], &mut worst);
    }
    eprintln!("cnn parity over {} frames: max |Δv| {:.2e} m/s, max |Δω| {:.2e} rad/s", raw.len(), worst.0, worst.1);
}

#[test]
fn cnn_lstm_matches_pytorch_over_120_frames_v_and_omega_within_1e_4() {
    // The whole deployed path from a reset, frame by frame: preprocessing → extractor → ring
    // buffer (start-up padded by repeating frame 0, as the fixture) → head, against the full
    // bidirectional PyTorch head on the window ending at each frame.
    let fx = load_json("models/fixtures/cnn_lstm_parity.json");
    let mut p = e2enav::ports::model::load_cnn_lstm(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None).unwrap();
    let (raw, goals) = (rows(&fx["raw_lidar"]), rows(&fx["goal_robot"]));
    let want = rows(&fx["head_cmd"]);
    assert!(raw.len() >= 100 && raw.len() == want.len(), "{} frames", raw.len());
    p.reset();
    let mut worst = (0f32, 0f32);
    for i in 0..raw.len() {
        p.prepare(&frame(&raw[i]), goal(&goals[i]));
        let o = p.infer().unwrap();
        check_command(i, &o, &want[i], &mut worst);
    }
    eprintln!("cnn_lstm parity over {} frames: max |Δv| {:.2e} m/s, max |Δω| {:.2e} rad/s", raw.len(), worst.0, worst.1);
}

#[test]
fn shipped_config_loads_both_policies() {
    let cfg = e2enav::ports::config::Config::load(&default_config_path().unwrap()).unwrap();
    let (p, g) = e2enav::runtime::load_policy(&cfg).unwrap();
    assert_eq!(p.name(), "cnn_lstm");
    assert!((g.angle_increment - std::f32::consts::TAU / 360.0).abs() < 1e-6);
}
