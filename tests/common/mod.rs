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

/// A shipped model copied into its own temp folder (`tag`): its metadata `models/<meta>` with
/// `edit` applied, written as `name`, beside copies of the graphs `files` (names under models/),
/// any of them replaced by the bytes in `replace`. The path of the written metadata. Tests that
/// need a model file changed in one place start from this, so the copy always matches the
/// shipped layout.
pub fn model_copy(tag: &str, meta: &str, name: &str, files: &[&str], edit: impl FnOnce(&mut serde_json::Value), replace: &[(&str, &[u8])]) -> PathBuf {
    let d = temp_dir(tag);
    for f in files {
        let bytes = match replace.iter().find(|(r, _)| r == f) {
            Some((_, b)) => b.to_vec(),
            None => std::fs::read(repo().join("models").join(f)).unwrap_or_else(|e| panic!("models/{f}: {e}")),
        };
        std::fs::write(d.join(f), bytes).unwrap();
    }
    let mut m = load_json(&format!("models/{meta}"));
    edit(&mut m);
    std::fs::write(d.join(name), serde_json::to_string_pretty(&m).unwrap()).unwrap();
    d.join(name)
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

/// How far two policies' commands lie apart over a parity fixture's frames, both from a reset.
pub struct CommandDistance {
    /// Largest |Δv| (m/s) and |Δω| (rad/s).
    pub max_v: f32,
    pub max_w: f32,
    /// Mean |Δω| (rad/s).
    pub mean_w: f32,
    /// Whether any command differed at all.
    pub differs: bool,
}

/// Run `a` and `b` over the frames of `fixture` (raw lidar and robot-frame goals, ≥ 100 frames)
/// and compare their commands; every command of `b` must be finite.
pub fn command_distance(mut a: Box<dyn e2enav::core::policy::Policy>, mut b: Box<dyn e2enav::core::policy::Policy>, fixture: &str) -> CommandDistance {
    let fx = load_json(fixture);
    let (raw, goals) = (rows(&fx["raw_lidar"]), rows(&fx["goal_robot"]));
    assert!(raw.len() >= 100, "{fixture}: {} frames", raw.len());
    a.reset();
    b.reset();
    let mut d = CommandDistance { max_v: 0.0, max_w: 0.0, mean_w: 0.0, differs: false };
    for i in 0..raw.len() {
        let scan: [f32; e2enav_msgs::wire::BEAMS] = raw[i].as_slice().try_into().expect("360 ranges");
        let g = [goals[i][0] as f64, goals[i][1] as f64, goals[i][2] as f64];
        a.prepare(&scan, g);
        b.prepare(&scan, g);
        let (x, y) = (a.infer().unwrap(), b.infer().unwrap());
        assert!(y.v.is_finite() && y.w.is_finite(), "{fixture} frame {i}: command ({}, {})", y.v, y.w);
        let (ev, ew) = ((x.v - y.v).abs() as f32, (x.w - y.w).abs() as f32);
        d.max_v = d.max_v.max(ev);
        d.max_w = d.max_w.max(ew);
        d.mean_w += ew / raw.len() as f32;
        d.differs |= x.v != y.v || x.w != y.w;
    }
    d
}
