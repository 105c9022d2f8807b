//! `policy.cnn_blend` on the shipped models: the runtime's loaded policy commands
//! (1 − w)·CNN-LSTM + w·CNN once the window is full, the CNN alone before, each network the
//! same as when loaded alone; `e2enav check` says so.

mod common;
use common::*;

use e2enav::core::policy::{Policy, Source, StartupStrategy, SEQ_LEN};
use e2enav::ports::config::{default_config_path, Config};

#[test]
fn the_loaded_policy_blends_the_two_shipped_networks() {
    let shipped = Config::load(&default_config_path().unwrap()).unwrap();
    assert_eq!(shipped.cnn_blend, 0.0, "shipped off");
    let w = 0.3;
    let (mut blended, _) = e2enav::ports::model::load_policy(&Config { cnn_blend: w, ..shipped.clone() }).unwrap();
    let (mut alone, _) = e2enav::ports::model::load_policy(&shipped).unwrap();
    let mut cnn = e2enav::ports::model::load_cnn(&shipped.cnn_model).unwrap();
    let fx = load_json("models/fixtures/cnn_lstm_parity.json");
    let (raw, goals) = (rows(&fx["raw_lidar"]), rows(&fx["goal_robot"]));
    assert!(raw.len() >= 100);
    let mut moved = 0;
    for i in 0..raw.len() {
        let scan: [f32; e2enav_msgs::wire::BEAMS] = raw[i].as_slice().try_into().unwrap();
        let g = [goals[i][0] as f64, goals[i][1] as f64, goals[i][2] as f64];
        for p in [&mut blended as &mut Box<dyn Policy>, &mut alone] {
            p.prepare(&scan, g);
        }
        cnn.prepare(&scan, g);
        let (b, a, c) = (blended.infer().unwrap(), alone.infer().unwrap(), cnn.infer().unwrap());
        if i + 1 < SEQ_LEN {
            assert_eq!((b.source, b.v, b.w), (Source::StartupCnn, c.v, c.w), "frame {i}: start-up is the CNN alone");
            continue;
        }
        assert_eq!((a.source, b.source), (Source::CnnLstm, Source::Blend), "frame {i}");
        let (v, om) = ((1.0 - w) * a.v + w * c.v, (1.0 - w) * a.w + w * c.w);
        assert!((b.v - v).abs() < 1e-9 && (b.w - om).abs() < 1e-9, "frame {i}: {b:?} vs ({v}, {om})");
        moved += usize::from((b.w - a.w).abs() > 1e-3);
    }
    assert!(moved > raw.len() / 2, "the CNN moved the command in only {moved} of {} frames", raw.len());
}

#[test]
fn check_reports_the_blend_and_refuses_it_without_the_start_up_cnn() {
    let dir = temp_dir("cnn_blend_check");
    let models = repo().join("models");
    let text = std::fs::read_to_string(repo().join("config/runtime.toml")).unwrap().replace("\"../models/", &format!("\"{}/", models.display()));
    let cfg = dir.join("runtime.toml");
    std::fs::write(&cfg, text.replacen("cnn_blend = 0.0", "cnn_blend = 0.5", 1)).unwrap();
    let out = std::process::Command::new(workspace_bin("e2enav")).args(["check", "--config"]).arg(&cfg).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && stdout.contains("blended with the start-up CNN at weight 0.5"), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let out = std::process::Command::new(workspace_bin("e2enav")).args(["check", "--config"]).arg(&cfg).args(["--startup", StartupStrategy::RepeatFirst.name()]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("policy.cnn_blend") && err.contains("cnn_fallback"), "{err}");
}
