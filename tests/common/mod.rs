//! Helpers shared by the integration tests: fixture decoding and peer-process handling.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn load_json(rel: &str) -> serde_json::Value {
    let p = repo().join(rel);
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

/// A fixture float: a JSON number, or "inf" / "-inf" / "nan".
pub fn f(v: &serde_json::Value) -> f32 {
    match v {
        serde_json::Value::Number(n) => n.as_f64().unwrap() as f32,
        serde_json::Value::String(s) => match s.as_str() {
            "inf" => f32::INFINITY,
            "-inf" => f32::NEG_INFINITY,
            "nan" => f32::NAN,
            other => panic!("bad fixture float {other:?}"),
        },
        other => panic!("bad fixture value {other:?}"),
    }
}

pub fn vec_f(v: &serde_json::Value) -> Vec<f32> {
    v.as_array().unwrap().iter().map(f).collect()
}

pub fn rows(v: &serde_json::Value) -> Vec<Vec<f32>> {
    v.as_array().unwrap().iter().map(vec_f).collect()
}

pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// A workspace binary built next to this test binary (target/<profile>/<name>); built on
/// demand when missing.
pub fn workspace_bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap().to_path_buf();
    let bin = dir.join(name);
    if !bin.exists() {
        let release = dir.ends_with("release");
        let mut c = Command::new(env!("CARGO"));
        c.args(["build", "-p", name, "--bin", name]).current_dir(repo());
        if release {
            c.arg("--release");
        }
        assert!(c.status().unwrap().success(), "building {name}");
    }
    bin
}

/// A unique robot namespace per test run, so tests and runs never share services.
pub fn unique_namespace(tag: &str) -> String {
    format!("t{}_{}_{}", std::process::id(), tag, Instant::now().elapsed().as_nanos() % 1000)
}

/// Child process that is killed and reaped when dropped (no zombies, no stale services).
pub struct Reaped(pub Option<Child>);

impl Reaped {
    pub fn child(&mut self) -> &mut Child {
        self.0.as_mut().unwrap()
    }
    /// Wait for exit up to `timeout`; returns the exit status.
    pub fn wait_for(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let until = Instant::now() + timeout;
        while Instant::now() < until {
            if let Some(s) = self.child().try_wait().unwrap() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
    pub fn signal(&mut self, sig: i32) {
        let pid = self.child().id() as i32;
        // SAFETY: sending a signal to our own child process by pid.
        unsafe {
            libc::kill(pid, sig);
        }
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("e2enav_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn read_lines(p: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(p).unwrap_or_default().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}
