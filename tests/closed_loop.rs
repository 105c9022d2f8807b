//! sim_bridge (lockstep) and e2enav run as separate processes over iceoryx2 for whole
//! episodes; SIGINT/SIGTERM leave a zero command and flushed telemetry, exit 0.

mod common;
use common::*;

use std::process::{Command, Stdio};
use std::time::Duration;

use e2enav_msgs::wire::{self, CommandStatus, VelocityCommand};

fn runtime(ns: &str, dir: &std::path::Path, extra: &[&str]) -> Reaped {
    let mut c = Command::new(workspace_bin("e2enav"));
    c.args(["run", "--config"]).arg(repo().join("config/runtime.toml"));
    c.args(["--namespace", ns, "--clock", "lockstep", "--telemetry"]).arg(dir.join("telemetry.jsonl"));
    c.arg("--summary").arg(dir.join("summary.json"));
    c.args(extra).stdout(Stdio::null()).stderr(Stdio::piped());
    Reaped::new(c.spawn().unwrap())
}

fn bridge(ns: &str, dir: &std::path::Path, episodes: u32) -> Reaped {
    let mut c = Command::new(workspace_bin("sim_bridge"));
    c.args(["serve", "--world", "eval2", "--clock", "lockstep", "--namespace", ns, "--seed", "5", "--time-limit", "12"]);
    c.args(["--episodes", &episodes.to_string(), "--report"]).arg(dir.join("episodes.jsonl"));
    c.stdout(Stdio::null()).stderr(Stdio::piped());
    Reaped::new(c.spawn().unwrap())
}

#[test]
fn whole_episodes_between_real_processes_then_clean_shutdown() {
    let ns = unique_namespace("loop");
    let dir = temp_dir("closed_loop");
    // An observer on cmd_vel, to see the shutdown command.
    let node = wire::create_node("closed_loop_test").unwrap();
    let cmds = wire::subscriber::<VelocityCommand>(&node, &ns, wire::CMD_VEL).unwrap();

    let mut rt = runtime(&ns, &dir, &[]);
    let mut sim = bridge(&ns, &dir, 2);
    let status = sim.wait_for(Duration::from_secs(240)).expect("sim_bridge finishes its episodes");
    assert!(status.success(), "sim_bridge failed");
    let episodes = read_lines(&dir.join("episodes.jsonl"));
    assert_eq!(episodes.len(), 2);
    for e in &episodes {
        assert_eq!(e["missed_commands"], 0, "every scan was answered in lockstep: {e}");
        assert!(e["steps"].as_u64().unwrap() > 0);
        assert!(["success", "collision", "timeout", "no_progress"].contains(&e["outcome"].as_str().unwrap()));
    }

    // SIGINT: zero command with reason "shutdown", telemetry flushed, exit 0.
    while wire::receive_latest(&cmds).unwrap().is_some() {}
    rt.interrupt();
    // Watch cmd_vel until the runtime has exited.
    let mut last = None;
    let until = std::time::Instant::now() + Duration::from_secs(10);
    let st = loop {
        if let Some(c) = wire::receive_latest(&cmds).unwrap() {
            last = Some(c);
        }
        if let Some(st) = rt.child().try_wait().unwrap() {
            break st;
        }
        assert!(std::time::Instant::now() < until, "runtime exits on SIGINT");
        std::thread::sleep(Duration::from_micros(200));
    };
    if let Some(c) = wire::receive_latest(&cmds).unwrap() {
        last = Some(c);
    }
    assert!(st.success(), "exit status {st:?}");
    let last = last.expect("commands seen");
    assert_eq!((last.v, last.w, last.status), (0.0, 0.0, CommandStatus::Shutdown as u32));
    let records = read_lines(&dir.join("telemetry.jsonl"));
    let steps: u64 = episodes.iter().map(|e| e["steps"].as_u64().unwrap()).sum();
    let scan_ticks = records.iter().filter(|r| r["trigger"] == "scan").count() as u64;
    assert!(scan_ticks >= steps, "one telemetry record per answered scan ({scan_ticks} < {steps})");
    for r in &records {
        assert!(r["v"].as_f64().unwrap().is_finite() && r["v"].as_f64().unwrap() <= 0.22 && r["w"].as_f64().unwrap().abs() <= 2.84);
    }
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["ticks"].as_u64().unwrap(), records.len() as u64);
}

/// A lockstep simulator that stalls (here: frozen with SIGSTOP for 700 ms, past the runtime's
/// watchdog 300 ms after a scan and the 0.5 s stale timeout, again and again mid-run) must not change the run: the
/// simulator's time stood still, so the runtime ticks and commands once per scan and the
/// episodes equal an unstalled run's. (Before, each stall gave the policy the same frame again;
/// the runs then differed, and a side-by-side evaluation on a loaded machine differed from a
/// serial one. A stale command sent during a stall could also displace the answer on the
/// latest-only cmd_vel, so the simulator stepped without it.)
#[test]
fn a_stalled_lockstep_simulator_does_not_change_the_episodes() {
    let mut runs = Vec::new();
    for stall in [false, true] {
        let ns = unique_namespace(if stall { "stalled" } else { "unstalled" });
        let dir = temp_dir(if stall { "stalled" } else { "unstalled" });
        let mut rt = runtime(&ns, &dir, &[]);
        let mut sim = bridge(&ns, &dir, 4);
        let report = dir.join("episodes.jsonl");
        let mut stalls = 0;
        let until = std::time::Instant::now() + Duration::from_secs(240);
        let status = loop {
            if let Some(st) = sim.child().try_wait().unwrap() {
                break st;
            }
            assert!(std::time::Instant::now() < until, "sim_bridge finishes its episodes");
            std::thread::sleep(Duration::from_millis(150));
            // From the end of the first episode on: the runtime is up and the episodes run.
            let started = std::fs::read_to_string(&report).is_ok_and(|s| s.lines().count() >= 1);
            if stall && started {
                sim.pause();
                std::thread::sleep(Duration::from_millis(700));
                sim.resume();
                stalls += 1;
            }
        };
        assert!(status.success(), "sim_bridge failed");
        rt.interrupt();
        assert!(rt.wait_for(Duration::from_secs(10)).is_some_and(|st| st.success()), "runtime exits cleanly");
        if stall {
            assert!(stalls >= 2, "the simulator was stalled mid-run only {stalls} times");
        }
        let episodes = read_lines(&report);
        assert_eq!(episodes.len(), 4);
        // Every tick was a scan's (no watchdog re-ran the policy or sent a command of its own).
        let records = read_lines(&dir.join("telemetry.jsonl"));
        let others: Vec<_> = records.iter().filter(|r| r["trigger"] != "scan").collect();
        assert!(others.is_empty(), "ticks without a new scan: {others:?}");
        assert!(episodes.iter().all(|e| e["missed_commands"] == 0), "a step went without its command: {episodes:?}");
        runs.push(episodes);
    }
    let changed: Vec<String> = runs[0].iter().zip(&runs[1]).filter(|(a, b)| a != b).map(|(a, b)| format!("episode {}: unstalled {a}\nstalled {b}", a["episode"])).collect();
    assert!(changed.is_empty(), "a stalled simulator changed the episodes:\n{}", changed.join("\n"));
}

#[test]
fn sigterm_also_stops_cleanly() {
    let ns = unique_namespace("term");
    let dir = temp_dir("sigterm");
    let mut rt = runtime(&ns, &dir, &["--policy", "cnn"]);
    std::thread::sleep(Duration::from_millis(1500));
    rt.terminate();
    let st = rt.wait_for(Duration::from_secs(10)).expect("runtime exits on SIGTERM");
    assert!(st.success(), "{st:?}");
    assert!(dir.join("summary.json").exists());
}

/// `e2enav eval <args> --parallel <parallel> --out <out>` from the repository root; its
/// `eval.json` (one object per cell).
fn eval_json(args: &[&str], parallel: &str, out: &std::path::Path) -> serde_json::Value {
    let st = Command::new(workspace_bin("e2enav"))
        .arg("eval")
        .args(args)
        .args(["--parallel", parallel, "--out"])
        .arg(out)
        .current_dir(repo())
        .env("E2ENAV_SIM_BRIDGE", workspace_bin("sim_bridge"))
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "eval {args:?} --parallel {parallel} failed: {st}");
    serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap()
}

/// `e2enav eval --parallel 3` splits the episodes over three sim + runtime pairs; the rows
/// must equal a serial run's exactly (episodes are deterministic per index, the runtime resets
/// per goal and the sim's start-up handshake makes a fresh runtime's first step like any other).
#[test]
fn sharded_evaluation_equals_serial() {
    let dir = temp_dir("shards");
    let mut rows = Vec::new();
    for parallel in ["1", "3"] {
        let m = eval_json(&["--policies", "cnn_lstm", "--worlds", "eval2", "--episodes", "6", "--seed", "3"], parallel, &dir.join(format!("p{parallel}")));
        let r = m[0]["rows"].clone();
        assert_eq!(r.as_array().unwrap().len(), 6);
        rows.push(r);
    }
    assert_eq!(rows[0], rows[1], "sharded rows differ from the serial run");
}

/// Jobs with fewer episodes than `--parallel` run side by side (a BARN-like set is hundreds of
/// one-episode jobs); every cell's rows, and their order, must equal a serial run's.
#[test]
fn side_by_side_jobs_equal_serial() {
    let dir = temp_dir("side_by_side");
    let mut cells = Vec::new();
    for parallel in ["1", "4"] {
        let m = eval_json(&["--policies", "cnn,cnn_lstm", "--worlds", "eval1,eval2", "--episodes", "2", "--seed", "5"], parallel, &dir.join(format!("p{parallel}")));
        let per_cell: Vec<(String, String, serde_json::Value)> = m.as_array().unwrap().iter().map(|c| (c["policy"].to_string(), c["world"].to_string(), c["rows"].clone())).collect();
        // 2 policies × 2 worlds, then one merged row per policy.
        assert_eq!(per_cell.len(), 6, "{per_cell:?}");
        assert!(per_cell[..4].iter().all(|(_, _, r)| r.as_array().unwrap().len() == 2));
        cells.push(per_cell);
    }
    assert_eq!(cells[0], cells[1], "rows of jobs run side by side differ from the serial run");
}

/// A runtime that cannot start (here: its config names model files that do not exist) fails
/// the evaluation with the runtime's own error; before, the simulator waited for its commands
/// forever.
#[test]
fn eval_fails_when_the_runtime_exits_early() {
    let dir = temp_dir("runtime_exits");
    let text = std::fs::read_to_string(repo().join("config/runtime.toml")).unwrap().replace("\"../models/", "\"no_such_dir/");
    let cfg = dir.join("broken.toml");
    std::fs::write(&cfg, text).unwrap();
    let mut eval = Command::new(workspace_bin("e2enav"));
    eval.args(["eval", "--config"])
        .arg(&cfg)
        .args(["--policies", "cnn_lstm", "--worlds", "eval2", "--episodes", "1", "--seed", "1", "--parallel", "1", "--out"])
        .arg(dir.join("out"))
        .current_dir(repo())
        .env("E2ENAV_SIM_BRIDGE", workspace_bin("sim_bridge"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    // Killed and reaped on drop, also when the wait below panics.
    let mut child = Reaped::spawn(&mut eval, "e2enav eval").unwrap();
    let status = child.wait_for(Duration::from_secs(120)).expect("eval ends within 120 s of its runtime failing to start");
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.child().stderr.take().unwrap(), &mut err).unwrap();
    assert!(!status.success(), "{err}");
    assert!(err.contains("e2enav run") && err.contains("no_such_dir"), "the runtime's error is passed on: {err}");
}
