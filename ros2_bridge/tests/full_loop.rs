//! The full loop over ROS 2, real processes: `sim_bridge serve` (lockstep) → `e2enav-ros2 sim`
//! → DDS → `e2enav-ros2 robot` → the runtime (`e2enav run`, the shipped CNN-LSTM) → and back,
//! until the simulator reports the episode. The two bridges run inside a network namespace the
//! test creates (only loopback up: DDS discovery never leaves the machine); iceoryx2 is shared
//! memory and crosses it. If no namespace can be created the test fails and says so.
//!
//! The binaries are found beside this test binary (`cargo test --release --workspace` builds
//! them), or from `$E2ENAV_E2ENAV` / `$E2ENAV_SIM_BRIDGE`.

use std::process::Command;
use std::time::Instant;

mod common;
use common::{netns_flags, repo, spawn, workspace_bin};

#[test]
fn the_simulator_and_the_runtime_close_the_loop_over_ros2() {
    let tag = format!("fl{}", std::process::id());
    let dir = std::env::temp_dir().join(format!("e2enav_full_loop_{tag}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (sim_ns, rt_ns) = (format!("{tag}_sim"), format!("{tag}_rt"));

    // A room with a crate beside the straight line; a 2.4 m task (inside the trained range).
    let world = dir.join("loop_room.toml");
    std::fs::write(&world, "name = \"loop_room\"\nsize = [5.0, 4.0]\ntime_limit_s = 60.0\n[[box]]\ncenter = [2.4, 2.6]\nsize = [0.4, 0.4]\n[[task]]\nstart = [1.0, 2.0, 0.0]\ngoal = [3.4, 2.0, 0.0]\n").unwrap();
    let bridge = std::fs::read_to_string(repo().join("config/ros2_bridge.toml")).unwrap();
    assert!(bridge.contains("namespace = \"robot0\"") && bridge.contains("x_m = -0.032"));
    let sim_cfg = dir.join("bridge_sim.toml");
    std::fs::write(&sim_cfg, bridge.replacen("namespace = \"robot0\"", &format!("namespace = \"{sim_ns}\""), 1).replacen("node_name = \"e2enav_bridge\"", "node_name = \"e2enav_sim_bridge\"", 1)).unwrap();
    // The simulated lidar sits at the robot centre.
    let robot_cfg = dir.join("bridge_robot.toml");
    std::fs::write(&robot_cfg, bridge.replacen("namespace = \"robot0\"", &format!("namespace = \"{rt_ns}\""), 1).replacen("x_m = -0.032", "x_m = 0.0", 1)).unwrap();
    let runtime_cfg = dir.join("runtime.toml");
    let rt = std::fs::read_to_string(repo().join("config/runtime.toml")).unwrap().replace("../models/", &format!("{}/models/", repo().display()));
    std::fs::write(&runtime_cfg, rt).unwrap();

    let ros2 = env!("CARGO_BIN_EXE_e2enav-ros2");
    let flags = netns_flags();
    // The robot-mode bridge starts 3 s after the sim-mode one, so the simulator's first scans
    // and goal go out before DDS has matched any reader: the loop must recover from that (the
    // simulator re-sends its first scan, the bridge its goal), not depend on fast discovery.
    let script = format!("ip link set lo up && {ros2} sim --config {} & (sleep 3; exec {ros2} robot --config {}) & wait", sim_cfg.display(), robot_cfg.display());
    let mut bridges = spawn(Command::new("unshare").args([flags, "--", "sh", "-c", &script]).env("ROS_DOMAIN_ID", "0"), &dir.join("bridges.log"));
    let mut runtime = spawn(Command::new(workspace_bin("e2enav", "E2ENAV_E2ENAV")).args(["run", "--config"]).arg(&runtime_cfg).args(["--namespace", &rt_ns]), &dir.join("runtime.log"));
    let report = dir.join("report.jsonl");
    let started = Instant::now();
    let sim = Command::new(workspace_bin("sim_bridge", "E2ENAV_SIM_BRIDGE"))
        .args(["serve", "--world"])
        .arg(&world)
        .args(["--namespace", &sim_ns, "--clock", "lockstep", "--episodes", "1", "--seed", "1", "--startup-timeout-s", "90", "--lockstep-timeout-s", "2", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    // Logs are read after the bridges and the runtime have stopped: each ends with its counters.
    let mut logs = || {
        bridges.stop();
        runtime.stop();
        let tail = |f: &str| {
            let t = std::fs::read_to_string(dir.join(f)).unwrap_or_default();
            t[t.len().saturating_sub(6000)..].to_string()
        };
        format!("bridges:\n{}\nruntime:\n{}\nsim_bridge:\n{}", tail("bridges.log"), tail("runtime.log"), String::from_utf8_lossy(&sim.stderr))
    };
    assert!(sim.status.success(), "sim_bridge failed\n{}", logs());
    let text = std::fs::read_to_string(&report).unwrap_or_else(|e| panic!("no report {}: {e}\n{}", report.display(), logs()));
    let ep: serde_json::Value = serde_json::from_str(text.lines().next().expect("one episode")).unwrap();
    eprintln!("full loop over ROS 2: {} in {:.1} s simulated (first motion at {:.1} s), {} steps, {:.1} s wall", ep["outcome"], ep["sim_time_s"], ep["first_motion_s"], ep["steps"], started.elapsed().as_secs_f64());
    assert_eq!(ep["outcome"], "success", "{ep}\n{}", logs());
    // Commands crossed: the simulator missed at most a few (lockstep waits for each).
    let missed = ep["missed_commands"].as_u64().unwrap_or(0);
    let steps = ep["steps"].as_u64().unwrap();
    assert!(missed * 10 <= steps, "{missed} of {steps} steps without a command\n{}", logs());
    // Both bridges ran (nothing else joins the two iceoryx2 namespaces).
    let bridges = std::fs::read_to_string(dir.join("bridges.log")).unwrap();
    assert!(bridges.contains("sim mode") && bridges.contains("robot mode"), "{bridges}");
    let _ = std::fs::remove_dir_all(&dir);
}
