//! Helpers shared by the integration tests: fixture decoding and peer-process handling.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::Instant;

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

/// A workspace binary beside this test binary (target/<profile>/<name>), found by the same rule
/// the tools use; `cargo test --workspace` builds them all first.
pub fn workspace_bin(name: &str) -> PathBuf {
    e2enav::tools::process::sibling_binary(name).unwrap_or_else(|e| panic!("{e}"))
}

/// A unique robot namespace per test run, so tests and runs never share services.
pub fn unique_namespace(tag: &str) -> String {
    format!("t{}_{}_{}", std::process::id(), tag, Instant::now().elapsed().as_nanos() % 1000)
}

/// Child process that is killed and reaped when dropped (no zombies, no stale services).
#[allow(unused_imports)]
pub use e2enav::tools::process::Reaped;

pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("e2enav_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The records of a JSON-lines file; none if it does not exist (yet).
pub fn read_lines(p: &Path) -> Vec<serde_json::Value> {
    if !p.exists() {
        return Vec::new();
    }
    e2enav_msgs::files::read_json_lines(p).unwrap_or_else(|e| panic!("{e}"))
}

/// Three seeded lockstep episodes on eval2 (30 s limit each) with the runtime started as
/// `e2enav run --config config/runtime.toml --clock lockstep` plus `runtime_args`; both processes
/// must exit cleanly and every scan be answered. Returns the episode reports.
pub fn eval2_lockstep_episodes(tag: &str, runtime_args: &[&str]) -> Vec<serde_json::Value> {
    use std::process::{Command, Stdio};
    use std::time::Duration;
    let ns = unique_namespace(tag);
    let dir = temp_dir(&format!("episodes_{tag}"));
    let mut rt = Command::new(workspace_bin("e2enav"));
    rt.args(["run", "--config"]).arg(repo().join("config/runtime.toml")).args(["--namespace", &ns, "--clock", "lockstep"]).args(runtime_args);
    let mut rt = Reaped::new(rt.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap());
    let mut sim = Command::new(workspace_bin("sim_bridge"));
    sim.args(["serve", "--world", "eval2", "--clock", "lockstep", "--namespace", &ns, "--seed", "5", "--time-limit", "30", "--episodes", "3", "--report"]).arg(dir.join("episodes.jsonl"));
    let mut sim = Reaped::new(sim.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap());
    let ok = sim.wait_for(Duration::from_secs(240)).expect("sim_bridge finishes").success();
    rt.interrupt();
    let st = rt.wait_for(Duration::from_secs(10)).expect("runtime exits");
    assert!(ok && st.success(), "{runtime_args:?}: sim ok {ok}, runtime {st:?}");
    let eps = read_lines(&dir.join("episodes.jsonl"));
    assert_eq!(eps.len(), 3, "{runtime_args:?}: {eps:?}");
    for e in &eps {
        assert_eq!(e["missed_commands"], 0, "{runtime_args:?}: every scan answered in lockstep: {e}");
    }
    eps
}

/// Episodes among `eps` that ended in success.
pub fn successes(eps: &[serde_json::Value]) -> usize {
    eps.iter().filter(|e| e["outcome"] == "success").count()
}
