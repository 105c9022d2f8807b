//! The wire contract is usable outside Rust: the Python example (PyPI `iceoryx2`, installed by
//! `.ci/run`) publishes scans and a goal to a real runtime process and gets commands back.

mod common;
use common::*;

use std::process::{Command, Stdio};
use std::time::Duration;

#[test]
fn python_peer_gets_commands_from_the_runtime() {
    let ns = unique_namespace("py");
    let mut rt = Command::new(workspace_bin("e2enav"));
    rt.args(["run", "--config"]).arg(repo().join("config/runtime.toml")).args(["--namespace", &ns, "--clock", "lockstep"]);
    let mut rt = Reaped(Some(rt.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap()));
    std::thread::sleep(Duration::from_millis(1500));
    let out = Command::new("python3").arg(repo().join("tests/python/publish_scan.py")).args(["--namespace", &ns]).output().expect("python3 runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "python example failed: {}\n{}", stdout, String::from_utf8_lossy(&out.stderr));
    let lines: Vec<&str> = stdout.lines().filter(|l| l.starts_with("scan ")).collect();
    assert_eq!(lines.len(), 3, "{stdout}");
    assert!(lines.iter().all(|l| l.contains("status policy") || l.contains("status limited")), "{stdout}");
    rt.signal(libc::SIGINT);
    assert!(rt.wait_for(Duration::from_secs(10)).unwrap().success());
}
