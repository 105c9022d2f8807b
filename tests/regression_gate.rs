//! CI gate against regressions of the learned policies: a fixed, seeded, deterministic
//! closed-loop run through the real processes (`e2enav eval`: sim_bridge + e2enav over
//! iceoryx2, lockstep) on the tune worlds, 10 episodes per world (20 per policy), guards on.
//! Each shipped policy must succeed in ≥ 90 % of them without a single collision.

mod common;
use common::*;

use std::process::Command;

#[test]
fn shipped_policies_pass_the_tune_world_gate() {
    let dir = temp_dir("regression_gate");
    let json = dir.join("eval.json");
    let out = Command::new(workspace_bin("e2enav"))
        .args(["eval", "--config"])
        .arg(repo().join("config/runtime.toml"))
        .args(["--policies", "cnn,cnn_lstm", "--guards", "on", "--worlds", "tune", "--episodes", "10", "--seed", "1", "--parallel", "2", "--out"])
        .arg(&dir)
        .arg("--json")
        .arg(&json)
        .output()
        .expect("e2enav eval runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(out.status.success(), "eval failed: {}", String::from_utf8_lossy(&out.stderr));
    let cells: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for policy in ["cnn", "cnn_lstm"] {
        let family = cells.iter().find(|c| c["policy"] == policy && c["world"] == "family(2)").unwrap_or_else(|| panic!("no merged row for {policy}"));
        let (eps, success, collision) = (family["episodes"].as_u64().unwrap(), family["success_rate"].as_f64().unwrap(), family["collision_rate"].as_f64().unwrap());
        println!("gate {policy}: {eps} episodes on eval1+eval2, success {success:.3}, collision {collision:.3}");
        assert_eq!(eps, 20);
        assert!(success >= 0.9, "{policy}: success {success} < 0.9 on the tune worlds");
        assert_eq!(collision, 0.0, "{policy}: collisions on the tune worlds");
        assert_eq!(family["paths_below_reference"], 0, "{policy}: a driven path shorter than its any-angle reference");
        // Deterministic: every cell names its worlds and the status shares add up to 1.
        let shares: f64 = family["status_share"].as_object().unwrap().values().map(|v| v.as_f64().unwrap()).sum();
        assert!((shares - 1.0).abs() < 1e-9, "{shares}");
    }
}
