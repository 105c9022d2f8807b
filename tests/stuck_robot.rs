//! A dead end the runtime has no map of, with real processes (sim_bridge + e2enav over
//! iceoryx2, lockstep): the robot either finds its way (success) or the progress checker
//! stops it with status `failed` within its bounds — never endless turning until the time
//! limit. Run with and without the route layer.

mod common;
use common::*;

use std::process::{Command, Stdio};
use std::time::Duration;

use e2enav_msgs::wire::CommandStatus;

/// A 1 m wide pocket, closed at its end; the goal lies 1.5 m behind that end wall. The robot
/// starts in the pocket facing the wall.
const DEAD_END: &str = r#"
name = "dead_end"
description = "a pocket closed at its end, the goal behind it"
size = [8.0, 6.0]
time_limit_s = 90.0
[[wall]]
from = [2.0, 2.5]
to = [5.0, 2.5]
[[wall]]
from = [2.0, 3.5]
to = [5.0, 3.5]
[[wall]]
from = [5.0, 2.45]
to = [5.0, 3.55]
[[task]]
start = [3.6, 3.0, 0.0]
goal = [6.5, 3.0, 0.0]
"#;

fn run_episode(tag: &str, route: bool) -> (String, Vec<serde_json::Value>) {
    let dir = temp_dir(tag);
    let world = dir.join("dead_end.toml");
    std::fs::write(&world, DEAD_END).unwrap();
    // Tight progress bounds so the runtime's checker acts before the simulator's own
    // no-progress rule (0.3 m in 10 s) ends the episode: 0.1 m per 2 s, one stall allowed.
    let cfg = std::fs::read_to_string(repo().join("config/runtime.toml")).unwrap().replace("progress_window_s = 10.0", "progress_window_s = 2.0").replace("max_replans = 6", "max_replans = 1").replace("../models/", &format!("{}/models/", repo().display()));
    assert!(cfg.contains("progress_window_s = 2.0") && cfg.contains("max_replans = 1"));
    let cfg_path = dir.join("runtime.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let ns = unique_namespace(tag);
    let mut rt = Command::new(workspace_bin("e2enav"));
    rt.args(["run", "--config"]).arg(&cfg_path).args(["--namespace", &ns, "--clock", "lockstep", "--policy", "cnn"]);
    rt.arg(if route { "--route" } else { "--no-route" });
    rt.stdout(Stdio::null()).stderr(Stdio::null());
    let mut rt = Reaped::new(rt.spawn().unwrap());
    let mut sim = Command::new(workspace_bin("sim_bridge"));
    sim.args(["serve", "--world"]).arg(&world).args(["--clock", "lockstep", "--namespace", &ns, "--episodes", "1", "--controller", "external", "--report"]).arg(dir.join("episodes.jsonl")).arg("--trace").arg(dir.join("trace.jsonl"));
    sim.stdout(Stdio::null()).stderr(Stdio::piped());
    let mut sim = Reaped::new(sim.spawn().unwrap());
    let st = sim.wait_for(Duration::from_secs(240)).expect("the episode ends");
    assert!(st.success(), "sim_bridge failed");
    rt.interrupt();
    let episodes = read_lines(&dir.join("episodes.jsonl"));
    assert_eq!(episodes.len(), 1);
    (episodes[0]["outcome"].as_str().unwrap().to_string(), read_lines(&dir.join("trace.jsonl")))
}

fn check(tag: &str, route: bool) {
    let (outcome, trace) = run_episode(tag, route);
    let failed = CommandStatus::Failed as u64;
    let first_failed = trace.iter().position(|s| s["status"].as_u64() == Some(failed));
    println!("{tag}: outcome {outcome}, {} steps, first `failed` command at step {first_failed:?}", trace.len());
    match outcome.as_str() {
        "success" => assert!(first_failed.is_none(), "a goal the robot reached was not failed"),
        _ => {
            assert_ne!(outcome, "collision");
            let k = first_failed.unwrap_or_else(|| panic!("{tag}: {outcome} without the runtime giving up: the robot kept going"));
            // Within the bounds: two 2 s windows without progress, after the robot got stuck;
            // the whole episode is far shorter than its 90 s limit.
            assert!(trace[k]["step"].as_u64().unwrap() < 300, "failed only at step {}", trace[k]["step"]);
            // Latched: every later command is a zero `failed`.
            for s in &trace[k..] {
                if s["status"].is_null() {
                    continue;
                }
                assert_eq!(s["status"].as_u64(), Some(failed), "{s}");
                assert_eq!((s["v"].as_f64(), s["w"].as_f64()), (Some(0.0), Some(0.0)), "{s}");
            }
            assert_ne!(outcome, "timeout", "stopped, so the simulator's no-progress rule ends it");
        }
    }
}

#[test]
fn a_dead_end_ends_in_success_or_a_failed_stop_never_endless_turning() {
    check("stuck_plain", false);
    check("stuck_route", true);
}
