//! DAgger rollouts through the real processes (`e2enav eval --dagger-out`: the runtime and
//! `sim_bridge serve` over iceoryx2), with the labels toward the goal the runtime fed its policy
//! (`--dagger-label-goal policy`, the runtime's `<ns>/policy_goal`) and toward the episode's goal.

mod common;
use common::*;

use std::path::{Path, PathBuf};
use std::process::Command;

/// A 10 × 5 m hall with a wall the robot must go round: the goal is 4 m away, behind it, so
/// the route layer's subgoals (≤ 1 m ahead) differ from the goal for most of the drive.
const HALL: &str = "name = \"hall\"\nsize = [10.0, 5.0]\ntime_limit_s = 200.0\n[[wall]]\nfrom = [0.0, 2.5]\nto = [7.0, 2.5]\n[[task]]\nstart = [1.0, 1.2, 0.0]\ngoal = [3.0, 3.8, 3.14159]\n";

fn run_eval(world: &Path, label_goal: &str, out: &Path, rollouts: &Path) {
    let o = Command::new(workspace_bin("e2enav"))
        .args(["eval", "--config"])
        .arg(repo().join("config/runtime.toml"))
        .args(["--policies", "cnn_lstm", "--guards", "on", "--route", "--episodes", "1", "--parallel", "1", "--seed", "3"])
        .args(["--dagger-beta", "0", "--dagger-label-goal", label_goal, "--dagger-out"])
        .arg(rollouts)
        .arg("--worlds")
        .arg(world)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn npy_f32(p: &Path) -> Vec<f32> {
    let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    npyz::NpyFile::new(&bytes[..]).unwrap().into_vec().unwrap()
}

/// One rollout episode in the hall with these labels: the eval folder, the one shard written
/// and its meta.json.
fn rollout(tag: &str, label_goal: &str) -> (PathBuf, PathBuf, serde_json::Value) {
    let dir = temp_dir(tag);
    let world = dir.join("hall.toml");
    std::fs::write(&world, HALL).unwrap();
    let (out, rollouts) = (dir.join("eval"), dir.join("rollouts"));
    run_eval(&world, label_goal, &out, &rollouts);
    let dirs: Vec<_> = std::fs::read_dir(&rollouts).unwrap().map(|e| e.unwrap().path()).filter(|p| p.join("meta.json").is_file()).collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    let meta = serde_json::from_str(&std::fs::read_to_string(dirs[0].join("meta.json")).unwrap()).unwrap();
    (out, dirs[0].clone(), meta)
}

#[test]
fn policy_goal_labels_record_the_goal_the_policy_was_fed() {
    let (out, shard, meta) = rollout("dagger_rollout_policy", "policy");
    let d = &meta["dagger"];
    let frames = meta["frames"].as_u64().unwrap();
    assert_eq!(d["label_goal"], "policy", "{meta}");
    // Every step had the runtime's goal for its own scan, and a path to it at the expert's clearance.
    assert_eq!((d["fallback_no_policy_goal"].as_u64(), d["fallback_unreachable"].as_u64()), (Some(0), Some(0)), "{meta}");
    assert_eq!(d["policy_goal_labels"].as_u64(), Some(frames), "{meta}");
    assert!(frames > 40, "{frames} frames");

    // The goal input written is the one in the runtime's telemetry, tick by tick …
    let goal = npy_f32(&shard.join("goal.npy"));
    let stem = shard.file_name().unwrap().to_str().unwrap();
    let ticks: Vec<serde_json::Value> = read_lines(&out.join(format!("{stem}.telemetry.jsonl"))).into_iter().filter(|t| t["trigger"] == "scan" && t["goal_id"].as_u64() != Some(0) && t["status"] != "no_goal").collect();
    assert_eq!(ticks.len() as u64, frames);
    for (k, t) in ticks.iter().enumerate() {
        let want: Vec<f32> = t["policy_goal"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
        assert!(max_abs_diff(&goal[3 * k..3 * k + 3], &want) < 1e-5, "frame {k}: goal.npy {:?}, telemetry {want:?}", &goal[3 * k..3 * k + 3]);
    }
    // … a subgoal inside the shipped config's look-ahead, though the goal starts 3.3 m away
    // behind the wall.
    let lookahead = e2enav::ports::config::Config::load(&repo().join("config/runtime.toml")).unwrap().route.lookahead_m as f32;
    let far = (0..frames as usize).map(|k| goal[3 * k].hypot(goal[3 * k + 1])).fold(0.0f32, f32::max);
    assert!(far <= lookahead + 1e-3, "farthest goal input {far} m (look-ahead {lookahead} m)");

    // The labels are the commands the trace names as the expert's, and the policy's goal was
    // reached: the label stops the robot at the end.
    let cmd = npy_f32(&shard.join("cmd.npy"));
    let trace = read_lines(&out.join(format!("{stem}.trace.jsonl")));
    assert_eq!(trace.len() as u64, frames);
    for (k, t) in trace.iter().enumerate() {
        let want = [t["v_expert"].as_f64().unwrap() as f32, t["w_expert"].as_f64().unwrap() as f32];
        assert!(max_abs_diff(&cmd[2 * k..2 * k + 2], &want) < 1e-6, "frame {k}: cmd.npy {:?}, trace {want:?}", &cmd[2 * k..2 * k + 2]);
    }
    assert_eq!(meta["dagger"]["episode_success"].as_u64(), Some(1), "{meta}");

    // Beside each label, the robot's measured velocity at that scan: at rest at the start, then
    // the motion the executed commands gave it (within the burger's limits).
    let vel = npy_f32(&shard.join("velocity.npy"));
    assert_eq!(vel.len() as u64, 2 * frames);
    assert_eq!(&vel[..2], &[0.0, 0.0]);
    assert!(vel.chunks(2).all(|c| c.iter().all(|x| x.is_finite()) && (0.0..=0.22 + 1e-6).contains(&c[0]) && c[1].abs() <= 2.84 + 1e-6), "{vel:?}");
    assert!(vel.chunks(2).any(|c| c[0] > 0.1), "the robot drove: {vel:?}");
}

#[test]
fn real_goal_labels_record_the_episode_goal() {
    let (_, shard, meta) = rollout("dagger_rollout_real", "real");
    assert_eq!(meta["dagger"]["label_goal"], "real", "{meta}");
    assert_eq!(meta["dagger"]["policy_goal_labels"].as_u64(), Some(0), "{meta}");
    // The first frame's goal input: the task's goal from its start pose, (2, 2.6) m and π turned.
    let goal = npy_f32(&shard.join("goal.npy"));
    assert!(max_abs_diff(&goal[..3], &[2.0, 2.6, 3.14159]) < 1e-3, "{:?}", &goal[..3]);
}
