//! Interop with an independent DDS implementation: a Python Cyclone DDS peer (PyPI
//! `cyclonedds==11.0.1`, `tests/python/robot_peer.py`) plays a ROS 2 robot; the runtime
//! (`e2enav run`, unchanged) drives it through the bridge (`e2enav-ros2 robot`). Plus the faults:
//! the ROS side goes silent, bad scans, a QoS mismatch.
//!
//! Nothing leaves the machine: every DDS peer runs inside a network namespace the test creates
//! (`unshare -n` as root, else `unshare -rn`), with only loopback up. If no namespace can be
//! created the test fails and says so; it never skips.
//!
//! The runtime binary is found like the workspace's own tests find it: `$E2ENAV_E2ENAV`, else
//! `e2enav` beside this test binary (`cargo test --release --workspace` builds it).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;

/// One scenario at a time: each runs three real-time processes on a 2-core CI machine.
static SERIAL: Mutex<()> = Mutex::new(());

mod common;
use common::repo;

fn runtime_bin() -> PathBuf {
    common::workspace_bin("e2enav", "E2ENAV_E2ENAV")
}

/// The command prefix that puts a child into a fresh network namespace with loopback up.
fn netns_prefix() -> Vec<&'static str> {
    vec!["unshare", common::netns_flags(), "--", "sh", "-c", "ip link set lo up && exec \"$0\" \"$@\""]
}

fn bridge_config(dir: &Path, namespace: &str, cmd_vel: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("config/ros2_bridge.toml")).unwrap();
    let text = text.replacen("namespace = \"robot0\"", &format!("namespace = \"{namespace}\""), 1);
    let text = text.replacen("kind = \"twist\"", &format!("kind = \"{cmd_vel}\""), 1);
    let p = dir.join("ros2_bridge.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn scenario(name: &str) -> serde_json::Value {
    scenario_with(name, "twist")
}

/// Run one peer scenario; `cmd_vel` is the base's command type ("twist" or "twist_stamped").
fn scenario_with(name: &str, cmd_vel: &str) -> serde_json::Value {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let namespace = format!("ros2t{}_{name}_{cmd_vel}", std::process::id());
    let dir = std::env::temp_dir().join(format!("e2enav_ros2_{namespace}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let runtime_config = std::env::var_os("E2ENAV_RUNTIME_CONFIG").map(PathBuf::from).unwrap_or_else(|| repo().join("config/runtime.toml"));
    let prefix = netns_prefix();
    let out = Command::new(prefix[0])
        .args(&prefix[1..])
        .arg("python3")
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/robot_peer.py"))
        .args(["--scenario", name, "--namespace", &namespace, "--cmd-vel", cmd_vel])
        .arg("--bridge")
        .arg(env!("CARGO_BIN_EXE_e2enav-ros2"))
        .arg("--bridge-config")
        .arg(bridge_config(&dir, &namespace, cmd_vel))
        .arg("--runtime")
        .arg(runtime_bin())
        .arg("--runtime-config")
        .arg(runtime_config)
        .arg("--out")
        .arg(&dir)
        .stdin(Stdio::null())
        .output()
        .expect("the peer starts");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let runtime_log = std::fs::read_to_string(dir.join("runtime.log")).unwrap_or_default();
    let result: serde_json::Value = stdout.lines().rev().find_map(|l| serde_json::from_str(l).ok()).unwrap_or_else(|| {
        panic!("{name}: the peer printed no result (exit {:?})\nstdout:\n{stdout}\nstderr:\n{stderr}\nruntime log:\n{runtime_log}", out.status)
    });
    assert!(
        out.status.success() && result["ok"] == true,
        "{name} failed: {}\nstderr:\n{stderr}\nbridge log:\n{}\nruntime log (tail):\n{}",
        serde_json::to_string_pretty(&result).unwrap(),
        result["bridge_log_tail"].as_str().unwrap_or(""),
        &runtime_log[runtime_log.len().saturating_sub(3000)..]
    );
    eprintln!("{name}: {}", serde_json::to_string(&result).unwrap());
    let _ = std::fs::remove_dir_all(&dir);
    result
}

#[test]
fn the_runtime_drives_a_cyclone_dds_robot_to_a_map_frame_goal() {
    let r = scenario("reach_goal");
    let d = &r["diagnostics"];
    assert!(d["scans_in"].as_str().unwrap().parse::<u64>().unwrap() > 10, "{d}");
    assert_eq!(d["scans_refused"], "0", "{d}");
    assert_eq!(d["goals_refused"], "0", "the map goal waits for nothing: /tf came first or the goal repeats");
    assert_eq!(d["qos_mismatches"], "0");
    let bridge_log = r["bridge_log_tail"].as_str().unwrap();
    assert!(bridge_log.contains("robot mode on ROS domain 30"), "ROS_DOMAIN_ID is read from the environment: {bridge_log}");
}

#[test]
fn jazzy_twist_stamped_commands_reach_the_goal_too() {
    let r = scenario_with("reach_goal", "twist_stamped");
    assert_eq!(r["cmd_frame"], "base_link", "header.frame_id from [cmd_vel] frame_id: {r}");
    assert!(r["bridge_log_tail"].as_str().unwrap().contains("/cmd_vel as geometry_msgs/msg/TwistStamped"), "{r}");
}

#[test]
fn a_silent_ros_side_gives_stale_zero_commands() {
    let r = scenario("silent");
    assert!(r["first_zero_after_s"].as_f64().unwrap() < 1.5, "{r}");
}

#[test]
fn nan_and_wrong_layout_scans_are_adapted_or_refused_and_counted() {
    let r = scenario("bad_scan");
    let log = r["bridge_log_tail"].as_str().unwrap();
    assert!(log.contains("scan refused on /scan") && log.contains("ranges has 700 values"), "the refusal names the topic and the reason: {log}");
}

#[test]
fn a_qos_mismatch_is_logged_with_the_topic_name() {
    let r = scenario("qos_mismatch");
    let log = r["bridge_log_tail"].as_str().unwrap();
    assert!(log.contains("QoS mismatch on subscription /odom") && log.contains("asks for reliable") && log.contains("offers best effort"), "{log}");
    assert_eq!(r["status"], "stale", "scans and the goal arrive, odometry cannot: the runtime holds still ({r})");
    assert_eq!(r["moved"], 0.0, "{r}");
}

#[test]
fn a_killed_bridge_stops_the_robot_and_a_restarted_one_resumes() {
    let r = scenario("bridge_restart");
    // The base's 0.5 s command timeout stopped it; the runtime went stale meanwhile; the new
    // bridge's services were opened by the running runtime (dead-node cleanup) and it resumed.
    assert_eq!(r["cmds_while_dead"], 0, "{r}");
    assert!(r["moved_while_dead"].as_f64().unwrap() < 0.12, "{r}");
}
