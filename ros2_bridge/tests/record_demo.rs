//! Demonstrations recorded from live ROS 2 streams equal the simulator's own: `sim_bridge
//! serve --controller expert` (real time, 5 Hz) → `e2enav-ros2 sim --expert-drives` → DDS →
//! `e2enav-ros2 record-demo`, compared frame by frame with `sim_bridge collect` on the same
//! world and tasks (lidar noise off in both, so the scans are the same rays). Both bridges run
//! in a network namespace the test creates (DDS stays on its loopback).
//!
//! The simulator runs one warm-up episode first (DDS discovery may still be under way during
//! it); the episodes after it must come through whole.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{netns_flags, repo, spawn, workspace_bin};

fn npy<T: npyz::Deserialize>(dir: &Path, name: &str) -> Vec<T> {
    let p = dir.join(format!("{name}.npy"));
    let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    npyz::NpyFile::new(&bytes[..]).unwrap().into_vec().unwrap()
}

/// One split's frames, by episode (in order): (lidar, goal, cmd, step, sim_time, flags, measured velocity) per frame.
type Frame = (Vec<f32>, [f32; 3], [f32; 2], i32, f32, u8, [f32; 2]);

fn episodes(dir: &Path) -> Vec<Vec<Frame>> {
    let (lidar, goal, cmd) = (npy::<f32>(dir, "lidar"), npy::<f32>(dir, "goal"), npy::<f32>(dir, "cmd"));
    let (ep, step, t, flags) = (npy::<i32>(dir, "episode"), npy::<i32>(dir, "step"), npy::<f32>(dir, "sim_time"), npy::<u8>(dir, "flags"));
    let vel = npy::<f32>(dir, "velocity");
    let mut out: Vec<Vec<Frame>> = Vec::new();
    for i in 0..ep.len() {
        if i == 0 || ep[i] != ep[i - 1] {
            out.push(Vec::new());
        }
        let f = (lidar[i * 360..(i + 1) * 360].to_vec(), [goal[3 * i], goal[3 * i + 1], goal[3 * i + 2]], [cmd[2 * i], cmd[2 * i + 1]], step[i], t[i], flags[i], [vel[2 * i], vel[2 * i + 1]]);
        out.last_mut().unwrap().push(f);
    }
    out
}

fn valid(r: f32) -> bool {
    r.is_finite() && r >= 0.12 && r <= 3.5
}

#[test]
fn recording_the_simulators_expert_over_ros2_gives_collects_frames() {
    let tag = format!("rd{}", std::process::id());
    let dir = std::env::temp_dir().join(format!("e2enav_record_demo_{tag}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let sim_ns = format!("{tag}_sim");

    // Two short tasks around a crate (task k mod 2 in episode k): a turn on the spot, a
    // curve, goal headings to align to.
    let world = dir.join("demo_room.toml");
    std::fs::write(&world, "name = \"demo_room\"\nsize = [5.0, 4.0]\ntime_limit_s = 60.0\n[[box]]\ncenter = [2.4, 2.6]\nsize = [0.4, 0.4]\n[[task]]\nstart = [1.0, 2.0, 0.0]\ngoal = [2.6, 1.4, 0.0]\n[[task]]\nstart = [3.8, 1.2, 3.14]\ngoal = [2.2, 2.0, 1.57]\n").unwrap();
    let bridge = std::fs::read_to_string(repo().join("config/ros2_bridge.toml")).unwrap();
    assert!(bridge.contains("namespace = \"robot0\"") && bridge.contains("x_m = -0.032"));
    let sim_cfg = dir.join("bridge_sim.toml");
    std::fs::write(&sim_cfg, bridge.replacen("namespace = \"robot0\"", &format!("namespace = \"{sim_ns}\""), 1).replacen("node_name = \"e2enav_bridge\"", "node_name = \"e2enav_sim_bridge\"", 1)).unwrap();
    // The simulated lidar sits at the robot centre.
    let rec_cfg = dir.join("bridge_record.toml");
    std::fs::write(&rec_cfg, bridge.replacen("node_name = \"e2enav_bridge\"", "node_name = \"e2enav_recorder\"", 1).replacen("x_m = -0.032", "x_m = 0.0", 1)).unwrap();
    let recorded = dir.join("recorded");

    // The reference: the collector's frames for the same tasks, no lidar noise.
    let sim_bridge = workspace_bin("sim_bridge", "E2ENAV_SIM_BRIDGE");
    let collected = dir.join("collected");
    let out = Command::new(&sim_bridge).args(["collect", "--worlds"]).arg(&world).args(["--frames", "300", "--eval-frames", "0", "--no-csv", "--seed", "1", "--noise", "0", "--out"]).arg(&collected).output().unwrap();
    assert!(out.status.success(), "collect: {}", String::from_utf8_lossy(&out.stderr));

    let ros2 = env!("CARGO_BIN_EXE_e2enav-ros2");
    let script = format!(
        "ip link set lo up && {ros2} sim --expert-drives --config {} & {ros2} record-demo --config {} --out {} --idle-exit-s 3 & wait",
        sim_cfg.display(),
        rec_cfg.display(),
        recorded.display()
    );
    let log = dir.join("bridges.log");
    let bridges = spawn(Command::new("unshare").args([netns_flags(), "--", "sh", "-c", &script]).env("ROS_DOMAIN_ID", "0"), &log);
    // DDS discovery between the two bridges (the warm-up episode covers a slow one).
    std::thread::sleep(Duration::from_secs(2));
    let started = Instant::now();
    let sim = Command::new(&sim_bridge)
        .args(["serve", "--world"])
        .arg(&world)
        .args(["--namespace", &sim_ns, "--controller", "expert", "--clock", "realtime", "--episodes", "3", "--seed", "1", "--noise", "0"])
        .output()
        .unwrap();
    let logs = || format!("bridges:\n{}\nsim_bridge:\n{}", std::fs::read_to_string(&log).unwrap_or_default(), String::from_utf8_lossy(&sim.stderr));
    assert!(sim.status.success(), "sim_bridge failed\n{}", logs());
    // The recorder stops 3 s after the last scan and writes its split.
    let deadline = Instant::now() + Duration::from_secs(30);
    while !recorded.join("meta.json").is_file() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_millis(300));
    drop(bridges);
    assert!(recorded.join("meta.json").is_file(), "no recording in {}\n{}", recorded.display(), logs());
    eprintln!("recorded 3 episodes in {:.1} s wall", started.elapsed().as_secs_f64());

    let reference = episodes(&collected.join("train"));
    let got = episodes(&recorded);
    assert!(got.len() >= 2 && reference.len() >= 3, "{} episodes recorded, {} collected\n{}", got.len(), reference.len(), logs());
    eprintln!("recorded episodes (frames): {:?}; collected: {:?}", got.iter().map(Vec::len).collect::<Vec<_>>(), reference.iter().take(3).map(Vec::len).collect::<Vec<_>>());
    // The last two recorded episodes are the simulator's episodes 1 and 2.
    for (k, (g, r)) in got[got.len() - 2..].iter().zip(&reference[1..3]).enumerate() {
        assert_eq!(g.len(), r.len(), "episode {}: {} frames recorded, {} collected\n{}", k + 1, g.len(), r.len(), logs());
        for (i, (a, b)) in g.iter().zip(r).enumerate() {
            let at = format!("episode {} frame {i}", k + 1);
            assert_eq!(a.3, b.3, "{at}: step");
            assert_eq!(a.5 & 7, b.5 & 7, "{at}: flags");
            assert_eq!(a.2, b.2, "{at}: command (the expert's, f64 → f32 on both paths)");
            // The odometry's twist over DDS against the simulator's state.
            assert!((a.6[0] - b.6[0]).abs() <= 1e-5 && (a.6[1] - b.6[1]).abs() <= 1e-5, "{at}: velocity {:?} vs {:?}", a.6, b.6);
            for j in 0..3 {
                assert!((a.1[j] - b.1[j]).abs() <= 1e-5, "{at}: goal {:?} vs {:?}", a.1, b.1);
            }
            assert!((a.4 - b.4).abs() <= 0.05, "{at}: sim_time {} vs {}", a.4, b.4);
            for j in 0..360 {
                assert_eq!(valid(a.0[j]), valid(b.0[j]), "{at}: beam {j}: {} vs {}", a.0[j], b.0[j]);
                assert!(!valid(a.0[j]) || (a.0[j] - b.0[j]).abs() <= 1e-6, "{at}: beam {j}: {} vs {}", a.0[j], b.0[j]);
            }
        }
    }
    // Start-up frames are flagged, and the thesis's CSV files are there, one row per frame.
    let n: usize = got.iter().map(Vec::len).sum();
    assert!(got.iter().all(|e| e[0].5 & 2 != 0));
    let rows = std::fs::read_to_string(recorded.join("commands.csv")).unwrap().lines().count();
    assert_eq!(rows, n + 1);
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(recorded.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["frames"].as_u64(), Some(n as u64), "{meta}");
    let _ = std::fs::remove_dir_all(&dir);
}
