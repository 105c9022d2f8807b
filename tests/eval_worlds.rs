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
