//! `e2enav soak` cannot pass vacuously: without a simulator (a peer that exits at once) no
//! scan arrives and no episode is reported, and the verdict is FAIL with those reasons named.

mod common;
use common::*;

use std::process::Command;

#[test]
fn a_soak_without_a_simulator_fails_with_named_reasons() {
    let dir = temp_dir("soak_nosim");
    let out = Command::new(workspace_bin("e2enav"))
        .env("E2ENAV_SIM_BRIDGE", "/bin/true")
        .args(["soak", "--duration", "3s", "--config"])
        .arg(repo().join("config/runtime.toml"))
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a soak with no simulator must fail\n{stdout}\n{stderr}");
    assert!(stdout.contains("verdict: FAIL"), "{stdout}\n{stderr}");
    for reason in ["no episode report", "no scan-triggered ticks", "metric scan_to_cmd missing"] {
        assert!(stdout.contains(reason), "reason {reason:?} missing:\n{stdout}");
    }
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("soak.json")).unwrap()).unwrap();
    assert_eq!(report["pass"], false);
    assert_eq!(report["episodes"], 0);
}
