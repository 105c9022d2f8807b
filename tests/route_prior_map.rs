//! A long goal reached with a prior map, real processes (sim_bridge + e2enav over iceoryx2,
//! lockstep): `sim_bridge export-map` rasterises the world, the runtime's `[route] map` loads
//! it, and the route layer plans round a wall that the lidar cannot see from the start, to a
//! goal outside its rolling window.

mod common;
use common::*;

use std::process::{Command, Stdio};
use std::time::Duration;

use e2enav_msgs::files::{EpisodeReport, PlanLine, SubgoalLine, TraceStep};

/// A 16 × 6 m hall split by a wall at y = 3 from the left wall to x = 13: the goal lies on
/// the other side, 7.6 m away as the crow flies, about 20 m by the way round the wall's end.
const HALL: &str = r#"
name = "long_hall"
description = "a hall split by a long wall; the goal behind it"
size = [16.0, 6.0]
time_limit_s = 300.0
[[wall]]
from = [0.0, 3.0]
to = [13.0, 3.0]
[[task]]
start = [1.0, 1.5, 0.0]
goal = [8.0, 4.5, 3.14159]
"#;

#[test]
fn a_long_goal_behind_a_wall_is_reached_with_a_prior_map() {
    let dir = temp_dir("route_prior_map");
    let world = dir.join("long_hall.toml");
    std::fs::write(&world, HALL).unwrap();
    let map = dir.join("maps/long_hall.yaml");
    let out = Command::new(workspace_bin("sim_bridge")).args(["export-map", "--world"]).arg(&world).arg("--out").arg(&map).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(dir.join("maps/long_hall.pgm").is_file());
    // The map relative to the config file; an 8 m rolling window, so the wall's end (12 m
    // ahead) and the goal lie outside it: only the map can show the way.
    let cfg = std::fs::read_to_string(repo().join("config/runtime.toml")).unwrap().replace("../models/", &format!("{}/models/", repo().display())).replace("window_m = 24.0", "window_m = 8.0").replace("map = \"\"", "map = \"maps/long_hall.yaml\"");
    assert!(cfg.contains("window_m = 8.0") && cfg.contains("maps/long_hall.yaml"));
    let cfg_path = dir.join("runtime.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let (telemetry, plans) = (dir.join("telemetry.jsonl"), dir.join("plans.jsonl"));
    let ns = unique_namespace("prior_map");
    let mut rt = Command::new(workspace_bin("e2enav"));
    rt.args(["run", "--config"]).arg(&cfg_path).args(["--namespace", &ns, "--clock", "lockstep", "--policy", "cnn_lstm", "--route", "--telemetry"]).arg(&telemetry).arg("--plans").arg(&plans);
    rt.stdout(Stdio::null()).stderr(Stdio::null());
    let mut rt = Reaped::new(rt.spawn().unwrap());
    let mut sim = Command::new(workspace_bin("sim_bridge"));
    sim.args(["serve", "--world"]).arg(&world).args(["--clock", "lockstep", "--namespace", &ns, "--episodes", "1", "--controller", "external", "--report"]).arg(dir.join("episodes.jsonl")).arg("--trace").arg(dir.join("trace.jsonl"));
    sim.stdout(Stdio::null()).stderr(Stdio::piped());
    let mut sim = Reaped::new(sim.spawn().unwrap());
    let st = sim.wait_for(Duration::from_secs(300)).expect("the episode ends");
    assert!(st.success(), "sim_bridge failed");
    rt.interrupt();
    rt.wait_for(Duration::from_secs(10));
    let report: Vec<EpisodeReport> = e2enav_msgs::files::read_json_lines(&dir.join("episodes.jsonl")).unwrap();
    let trace: Vec<TraceStep> = e2enav_msgs::files::read_json_lines(&dir.join("trace.jsonl")).unwrap();
    println!("outcome {}, {:.1} s, driven {:.1} m (reference {:.1} m)", report[0].outcome, report[0].sim_time_s, report[0].path_length_m, report[0].shortest_path_m);
    assert_eq!(report[0].outcome, "success");
    assert!(report[0].path_length_m > 15.0, "the way round the wall: {}", report[0].path_length_m);
    assert!(trace.iter().any(|t| t.x > 12.8), "it drove round the wall's end");
    // The first plan already goes round the wall's end, from the start to the goal: the map,
    // not the lidar, showed it.
    let plans: Vec<PlanLine> = e2enav_msgs::files::read_json_lines(&plans).unwrap();
    let first = plans.first().expect("plans were logged");
    assert_eq!(first.goal_id, 1);
    assert!(first.points.iter().any(|p| p[0] > 13.0 && p[1] > 2.5 && p[1] < 3.5), "round the end at x 13: {:?}", first.points);
    let (a, b) = (first.points[0], *first.points.last().unwrap());
    assert!((a[0] - 1.0).hypot(a[1] - 1.5) < 0.1 && (b[0] - 8.0).hypot(b[1] - 4.5) < 1e-3, "{a:?} → {b:?}");
    // For the first 10 s the policy got subgoals on its own side of the wall, never the goal
    // behind it.
    let subgoals: Vec<SubgoalLine> = e2enav_msgs::files::read_json_lines(&telemetry).unwrap();
    let early: Vec<&SubgoalLine> = subgoals.iter().filter(|s| s.goal_id == 1 && s.tick < 50).collect();
    assert!(early.len() > 30 && early.iter().all(|s| s.policy_goal_odom[1] < 2.9), "{:?}", early.iter().map(|s| s.policy_goal_odom).collect::<Vec<_>>());
}
