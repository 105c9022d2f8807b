//! `e2enav eval` takes worlds from anywhere: a world file by path (its `name` names the
//! outputs), a `--worlds-dir`, and refuses an unknown world without listing folders; its
//! runtimes read a snapshot of the config taken at the start.

mod common;
use common::*;

use std::process::Command;

#[test]
fn a_world_file_by_path_and_a_worlds_dir() {
    let dir = temp_dir("eval_worlds");
    let sub = dir.join("some/dir");
    std::fs::create_dir_all(&sub).unwrap();
    let text = std::fs::read_to_string(repo().join("config/worlds/eval1.toml")).unwrap().replacen("name = \"eval1\"", "name = \"my_lobby\"", 1);
    std::fs::write(sub.join("w.toml"), &text).unwrap();
    let out_dir = dir.join("out");
    let run = |worlds: &str, extra: &[&str]| {
        Command::new(workspace_bin("e2enav"))
            .args(["eval", "--config"])
            .arg(repo().join("config/runtime.toml"))
            .args(["--policies", "expert", "--episodes", "2", "--parallel", "1", "--worlds", worlds])
            .args(extra)
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap()
    };
    let path = sub.join("w.toml");
    let out = run(path.to_str().unwrap(), &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(out_dir.join("expert_guarded_my_lobby.episodes.jsonl").is_file());
    assert_eq!(read_lines(&out_dir.join("expert_guarded_my_lobby.episodes.jsonl")).len(), 2);
    // The runtimes read one snapshot of the config taken at the start, its paths absolute.
    let snap = std::fs::read_to_string(out_dir.join("runtime.toml")).unwrap();
    let models = repo().join("config/../models/cnn_lstm.json");
    assert!(snap.contains(&format!("cnn_lstm_model = \"{}\"", models.display())), "{snap}");
    // By name from another folder.
    let out = run("w", &["--worlds-dir", sub.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Unknown: the error lists world files only (not maps/, not the README).
    let out = run("no_such_world", &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no_such_world") && err.contains("eval1"), "{err}");
    assert!(!err.contains("maps") && !err.contains("README") && !err.contains("make_test_worlds"), "{err}");
}

/// A config with a hand-over (`[recovery] fallback_s`) and `--startup repeat_first` contradict
/// each other (the hand-over drives the start-up CNN): `eval` refuses before any process starts,
/// and a runtime given the same pair refuses too, both naming the key and the flag.
#[test]
fn startup_override_that_would_switch_off_the_hand_over_is_refused() {
    let dir = temp_dir("eval_handover");
    let models = repo().join("models");
    let text = std::fs::read_to_string(repo().join("config/runtime.toml"))
        .unwrap()
        .replace("\"../models/", &format!("\"{}/", models.display()))
        .replacen("fallback_s = 0.0", "fallback_s = 10.0", 1);
    assert!(text.contains("fallback_s = 10.0"), "the shipped config's fallback_s line moved");
    let cfg = dir.join("runtime.toml");
    std::fs::write(&cfg, &text).unwrap();
    let out_dir = dir.join("out");
    let out = Command::new(workspace_bin("e2enav"))
        .args(["eval", "--config"])
        .arg(&cfg)
        .args(["--policies", "cnn_lstm", "--startup", "repeat_first", "--episodes", "1", "--worlds", "eval2", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("--startup repeat_first") && err.contains("recovery.fallback_s") && err.contains("cnn_fallback"), "{err}");
    assert!(!out_dir.join("cnn_lstm_guarded_eval2.episodes.jsonl").exists(), "no episode may have run");
    // The runtime itself: `check` applies the same overrides as `run`.
    let out = Command::new(workspace_bin("e2enav")).args(["check", "--config"]).arg(&cfg).args(["--startup", "repeat_first"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("recovery.fallback_s") && err.contains("repeat_first"), "{err}");
    // Without the override the same config is accepted (the hand-over is valid there).
    let out = Command::new(workspace_bin("e2enav")).args(["check", "--config"]).arg(&cfg).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// Random episodes on generated worlds of one size: one seed gives every world the same starts
/// and goals (the default, so earlier runs keep their episodes), and `--distinct-world-episodes`
/// gives each world its own, still seeded. Real processes: `sim_bridge barn-like` writes the
/// worlds, `e2enav eval` runs the expert on them.
#[test]
fn distinct_world_episodes_give_generated_worlds_their_own_starts_and_goals() {
    let dir = temp_dir("eval_distinct_world_episodes");
    let worlds = dir.join("worlds");
    let gen = Command::new(workspace_bin("sim_bridge")).args(["barn-like", "--count", "2", "--seed", "0", "--out"]).arg(&worlds).output().unwrap();
    assert!(gen.status.success(), "{}", String::from_utf8_lossy(&gen.stderr));
    let starts = |tag: &str, extra: &[&str]| {
        let out_dir = dir.join(tag);
        let out = Command::new(workspace_bin("e2enav"))
            .args(["eval", "--config"])
            .arg(repo().join("config/runtime.toml"))
            .args(["--policies", "expert", "--episodes", "3", "--parallel", "1", "--seed", "106", "--time-limit", "5", "--random-episodes", "--worlds", "barn_like_0_0,barn_like_0_1", "--worlds-dir"])
            .arg(&worlds)
            .args(extra)
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        ["barn_like_0_0", "barn_like_0_1"].map(|w| {
            read_lines(&out_dir.join(format!("expert_guarded_{w}.episodes.jsonl"))).iter().map(|r| (r["start"].to_string(), r["goal"].to_string())).collect::<Vec<_>>()
        })
    };
    let [a, b] = starts("plain", &[]);
    assert_eq!((a.len(), b.len()), (3, 3));
    assert_eq!(a, b, "without the flag both worlds draw the same tasks from one seed");
    let [sa, sb] = starts("distinct", &["--distinct-world-episodes"]);
    assert!(sa.iter().zip(&sb).all(|(x, y)| x != y), "with the flag a task repeats across worlds: {sa:?} vs {sb:?}");
    assert_eq!(starts("distinct_again", &["--distinct-world-episodes"]), [sa, sb], "still seeded");
    std::fs::remove_dir_all(&dir).ok();
}
