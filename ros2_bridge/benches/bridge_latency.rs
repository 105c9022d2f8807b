//! What the ROS 2 bridge adds: scan in → command out through `e2enav-ros2 robot` and DDS,
//! against the direct iceoryx2 path into the same runtime, measured in one run.
//!
//! Two runtimes (`e2enav run`, the shipped config: CNN-LSTM, guards on; the progress checker off
//! so a robot that never moves keeps running its policy) on two namespaces:
//! - **direct**: this process publishes scan + odometry + goal on iceoryx2 and times scan sent →
//!   the command answering it received (the simulator's view);
//! - **bridge**: this process is the ROS 2 robot: it publishes `scan` (`sensor_msgs/LaserScan`,
//!   best effort), `odom` and `goal_pose` over DDS to a robot-mode bridge, and times scan
//!   published → the `cmd_vel` Twist received.
//! Rounds alternate between the paths (one outstanding scan at a time, 10 Hz each), so both see
//! the same machine load; the difference is the bridge's share: two DDS hops (serialise, UDP on
//! loopback, deserialise), the scan adapter and one more iceoryx2 hop each way. The bench runs
//! itself inside a network namespace (`unshare -rn`, loopback only): no DDS traffic leaves it.
//!
//! Run: `cargo build --release --workspace && cargo bench -p e2enav_ros2 --bench bridge_latency`
//! (`E2ENAV_BENCH_ROUNDS`, default 3000 per path, about 11 minutes).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use e2enav_msgs::wire::{self, Goal, LaserScan, Odometry, VelocityCommand, BEAMS};
use e2enav_ros2::bridge::{name, qos};
use e2enav_ros2::config::Config;
use e2enav_ros2::msg::{self, RosType, Twist};
use hdrhistogram::Histogram;
use ros2_client::{Context, ContextOptions, NodeName, NodeOptions};
use rustdds::mio1::{Events, Interest, Poll, Token};

const WARMUP: u64 = 50;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// `e2enav` from the workspace's target directory (beside this bench's deps/ folder).
fn e2enav_bin() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.ancestors().skip(1).take(2).map(|d| d.join("e2enav")).find(|p| p.is_file()).unwrap_or_else(|| panic!("no e2enav binary near {} (run `cargo build --release --workspace` first)", exe.display()))
}

struct Reaped(Child);
impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn(cmd: &mut Command, log: &std::path::Path) -> Reaped {
    let f = std::fs::File::create(log).unwrap();
    Reaped(cmd.stdin(Stdio::null()).stdout(f.try_clone().unwrap()).stderr(f).spawn().unwrap_or_else(|e| panic!("{cmd:?}: {e}")))
}

/// A room 2 m away all round; the goal 2 m ahead: the policy runs on every scan.
fn ranges() -> [f32; BEAMS] {
    std::array::from_fn(|i| 2.0 + 0.3 * ((i as f32).to_radians() * 3.0).sin())
}

fn row(label: &str, h: &Histogram<u64>) -> String {
    let ms = |q: f64| h.value_at_quantile(q) as f64 / 1e6;
    format!("| {label} | {} | {:.3} | {:.3} | {:.3} | {:.3} |", h.len(), ms(0.5), ms(0.99), ms(0.999), h.max() as f64 / 1e6)
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        println!("bridge_latency: benchmark");
        return;
    }
    // Into a network namespace of our own first (loopback only), then run there.
    if std::env::var_os("E2ENAV_BENCH_IN_NETNS").is_none() {
        let exe = std::env::current_exe().unwrap();
        let status = Command::new("unshare")
            .args(["-rn", "--", "sh", "-c", "ip link set lo up && exec \"$0\""])
            .arg(&exe)
            .env("E2ENAV_BENCH_IN_NETNS", "1")
            .status()
            .expect("unshare (util-linux) is needed: the bench keeps its DDS traffic in a network namespace");
        std::process::exit(status.code().unwrap_or(1));
    }
    let rounds: u64 = std::env::var("E2ENAV_BENCH_ROUNDS").ok().and_then(|s| s.parse().ok()).unwrap_or(3000);
    let dir = std::env::temp_dir().join(format!("e2enav_bridge_bench_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (ns_direct, ns_bridge) = (format!("bb{}_direct", std::process::id()), format!("bb{}_bridge", std::process::id()));

    // The shipped runtime config, model paths made absolute, the progress checker off.
    let rt = std::fs::read_to_string(repo().join("config/runtime.toml")).unwrap().replace("../models/", &format!("{}/models/", repo().display()));
    let rt = rt.replacen("[progress_checker]            # no stuck robot turns or circles forever\nenabled = true", "[progress_checker]\nenabled = false", 1);
    assert!(rt.contains("[progress_checker]\nenabled = false"), "config/runtime.toml's [progress_checker] changed: update the bench");
    let rt_cfg = dir.join("runtime.toml");
    std::fs::write(&rt_cfg, rt).unwrap();
    let bridge_text = std::fs::read_to_string(repo().join("config/ros2_bridge.toml")).unwrap().replacen("namespace = \"robot0\"", &format!("namespace = \"{ns_bridge}\""), 1).replacen("x_m = -0.032", "x_m = 0.0", 1);
    let bridge_cfg_path = dir.join("bridge.toml");
    std::fs::write(&bridge_cfg_path, &bridge_text).unwrap();
    let cfg = Config::load(&bridge_cfg_path).unwrap();

    let e2enav = e2enav_bin();
    let _rt_direct = spawn(Command::new(&e2enav).args(["run", "--config"]).arg(&rt_cfg).args(["--namespace", &ns_direct]), &dir.join("runtime_direct.log"));
    let _rt_bridge = spawn(Command::new(&e2enav).args(["run", "--config"]).arg(&rt_cfg).args(["--namespace", &ns_bridge]), &dir.join("runtime_bridge.log"));
    let _bridge = spawn(Command::new(env!("CARGO_BIN_EXE_e2enav-ros2")).args(["robot", "--config"]).arg(&bridge_cfg_path), &dir.join("bridge.log"));

    // The direct path's ports (the simulator's side of the contract).
    let node = wire::create_node("bridge_bench").unwrap();
    let scan_pub = wire::publisher::<LaserScan>(&node, &ns_direct, wire::SCAN).unwrap();
    let odom_pub = wire::publisher::<Odometry>(&node, &ns_direct, wire::ODOM).unwrap();
    let goal_pub = wire::publisher::<Goal>(&node, &ns_direct, wire::GOAL).unwrap();
    let scan_ready = wire::notifier(&node, &ns_direct, wire::SCAN_EVENT).unwrap();
    let cmds = wire::subscriber::<VelocityCommand>(&node, &ns_direct, wire::CMD_VEL).unwrap();
    let cmd_ready = wire::listener(&node, &ns_direct, wire::CMD_EVENT).unwrap();

    // The bridge path's ROS 2 robot.
    let context = Context::with_options(ContextOptions::new().domain_id(0)).unwrap();
    let mut ros = context.new_node(NodeName::new("/", "bench_robot").unwrap(), NodeOptions::new().enable_rosout(false)).unwrap();
    let topic = |ros: &mut ros2_client::Node, t: &e2enav_ros2::config::TopicConfig, ty| ros.create_topic(&name(&cfg.ros_namespace, t).unwrap(), ty, &qos(t)).unwrap();
    let t_scan = topic(&mut ros, &cfg.scan, msg::LaserScan::type_name());
    let t_odom = topic(&mut ros, &cfg.odom, msg::Odometry::type_name());
    let t_goal = topic(&mut ros, &cfg.goal, msg::PoseStamped::type_name());
    let t_cmd = topic(&mut ros, &cfg.cmd_vel, Twist::type_name());
    let ros_scan = ros.create_publisher::<msg::LaserScan>(&t_scan, Some(qos(&cfg.scan))).unwrap();
    let ros_odom = ros.create_publisher::<msg::Odometry>(&t_odom, Some(qos(&cfg.odom))).unwrap();
    let ros_goal = ros.create_publisher::<msg::PoseStamped>(&t_goal, Some(qos(&cfg.goal))).unwrap();
    let mut ros_cmd = ros.create_subscription::<Twist>(&t_cmd, Some(qos(&cfg.cmd_vel))).unwrap();
    let mut poll = Poll::new().unwrap();
    poll.registry().register(&mut ros_cmd, Token(0), Interest::READABLE).unwrap();
    let mut events = Events::with_capacity(4);

    let r = ranges();
    let header = |stamp_ns: u64, frame: &str| msg::Header { stamp: msg::Time { sec: (stamp_ns / 1_000_000_000) as i32, nanosec: (stamp_ns % 1_000_000_000) as u32 }, frame_id: frame.into() };
    let goal_msg = msg::PoseStamped { header: header(1, "odom"), pose: msg::Pose { position: msg::Vector3 { x: 2.0, y: 0.0, z: 0.0 }, orientation: msg::Quaternion::from_yaw(0.0) } };

    // One round of each path: Some(latency ns) when the answer came within 1 s.
    // The direct path's command statuses (the policy must have run, not a stop or no-goal).
    let statuses = std::cell::RefCell::new(std::collections::BTreeMap::<u32, u64>::new());
    let direct_round = |seq: u64| -> Option<u64> {
        let t = wire::monotonic_ns();
        wire::send(&goal_pub, Goal { stamp_ns: t, id: 1, x: 2.0, y: 0.0, theta: 0.0 }).unwrap();
        wire::send(&odom_pub, Odometry { stamp_ns: t, seq, ..Odometry::default() }).unwrap();
        let t0 = wire::monotonic_ns();
        wire::send(&scan_pub, LaserScan { stamp_ns: t0, seq, ranges: r, ..LaserScan::default() }).unwrap();
        scan_ready.notify().unwrap();
        let end = Instant::now() + Duration::from_secs(1);
        while Instant::now() < end {
            wire::wait_event(&cmd_ready, Duration::from_millis(20)).unwrap();
            if let Some(c) = wire::receive_latest(&cmds).unwrap().filter(|c| c.scan_seq == seq) {
                let t1 = wire::monotonic_ns();
                *statuses.borrow_mut().entry(c.status).or_default() += 1;
                return Some(t1 - t0);
            }
        }
        None
    };
    let mut bridge_round = |seq: u64| -> Option<u64> {
        while let Ok(Some(_)) = ros_cmd.take() {}
        let t = wire::monotonic_ns();
        if seq % 10 == 1 {
            ros_goal.publish(goal_msg.clone()).unwrap();
        }
        let odom = msg::Odometry { header: header(t, "odom"), child_frame_id: "base_footprint".into(), ..Default::default() };
        ros_odom.publish(odom).unwrap();
        let scan = msg::LaserScan {
            header: header(t, "base_scan"),
            angle_min: 0.0,
            angle_max: 359f32.to_radians(),
            angle_increment: 1f32.to_radians(),
            time_increment: 0.0,
            scan_time: 0.2,
            range_min: 0.12,
            range_max: 3.5,
            ranges: r.to_vec(),
            intensities: Vec::new(),
        };
        let t0 = wire::monotonic_ns();
        ros_scan.publish(scan).unwrap();
        let end = Instant::now() + Duration::from_secs(1);
        while Instant::now() < end {
            let _ = poll.poll(&mut events, Some(Duration::from_millis(20)));
            if let Ok(Some(_)) = ros_cmd.take() {
                return Some(wire::monotonic_ns() - t0);
            }
        }
        None
    };

    // Start-up: both runtimes answering, DDS matched, the goal in.
    let start = Instant::now();
    let mut seq = 0;
    let (mut ok_d, mut ok_b) = (0, 0);
    while (ok_d < WARMUP || ok_b < WARMUP) && start.elapsed() < Duration::from_secs(60) {
        seq += 1;
        ok_d += direct_round(seq).is_some() as u64;
        ok_b += bridge_round(seq).is_some() as u64;
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(ok_d >= WARMUP && ok_b >= WARMUP, "start-up: {ok_d} direct and {ok_b} bridge answers in 60 s (logs in {})", dir.display());

    statuses.borrow_mut().clear();
    let mut h_direct = Histogram::<u64>::new_with_bounds(1_000, 10_000_000_000, 3).unwrap();
    let mut h_bridge = h_direct.clone();
    let (mut lost_d, mut lost_b) = (0, 0);
    let period = Duration::from_millis(50);
    let mut next = Instant::now();
    for _ in 0..rounds {
        for path in 0..2 {
            next += period;
            seq += 1;
            match path {
                0 => match direct_round(seq) {
                    Some(ns) => h_direct.record(ns).unwrap(),
                    None => lost_d += 1,
                },
                _ => match bridge_round(seq) {
                    Some(ns) => h_bridge.record(ns).unwrap(),
                    None => lost_b += 1,
                },
            }
            if let Some(d) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
    }
    println!("bridge_latency: scan in → command out, same runtime config (CNN-LSTM, guards on), rounds alternating, 10 Hz per path");
    println!("| path | answers | p50 ms | p99 ms | p99.9 ms | max ms |");
    println!("|---|---|---|---|---|---|");
    println!("{}", row("direct iceoryx2 (scan → runtime → command)", &h_direct));
    println!("{}", row("ROS 2 bridge (DDS scan → bridge → runtime → bridge → DDS cmd_vel)", &h_bridge));
    let q = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1e6;
    println!(
        "bridge adds: p50 {:+.3} ms, p99 {:+.3} ms, p99.9 {:+.3} ms (differences of the two columns' percentiles); unanswered within 1 s: direct {lost_d}, bridge {lost_b}",
        q(&h_bridge, 0.5) - q(&h_direct, 0.5),
        q(&h_bridge, 0.99) - q(&h_direct, 0.99),
        q(&h_bridge, 0.999) - q(&h_direct, 0.999)
    );
    let seen: Vec<String> = statuses.borrow().iter().map(|(s, n)| format!("{}: {n}", wire::CommandStatus::from_code(*s).map_or("unknown", |s| s.name()))).collect();
    println!("direct path's command statuses: {}", seen.join(", "));
    let _ = std::fs::remove_dir_all(&dir);
}
