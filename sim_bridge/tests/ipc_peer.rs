//! Another process (this test) talks to the `sim_bridge` binary over iceoryx2: it receives
//! scans, odometry and goals, answers each scan with a command in lockstep, and sees the
//! robot move and the episode end on the status stream.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use e2enav_msgs::wire::{self, CommandStatus, EpisodeState, Goal, LaserScan, Odometry, SimStatus, VelocityCommand, BEAMS};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;

struct Reaped(std::process::Child);
impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `sim_bridge serve` for one lockstep episode of `time_limit_s` on eval1 (seed 3), writing the
/// files `files` names (e.g. `[("--report", path)]`).
fn serve_one_lockstep_episode(ns: &str, time_limit_s: &str, files: &[(&str, &Path)]) -> Reaped {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sim_bridge"));
    c.args(["serve", "--world", "eval1", "--clock", "lockstep", "--namespace", ns, "--episodes", "1", "--time-limit", time_limit_s, "--seed", "3"]);
    for (flag, path) in files {
        c.arg(flag).arg(path);
    }
    Reaped(c.stdout(Stdio::null()).spawn().unwrap())
}

/// Answer `scan` with (v, ω, status) and wake the simulator.
fn answer(cmd_pub: &Publisher<wire::Ipc, VelocityCommand, ()>, cmd_ready: &Notifier<wire::Ipc>, scan: &LaserScan, (v, w, status): (f64, f64, CommandStatus)) {
    wire::send(cmd_pub, VelocityCommand { stamp_ns: scan.stamp_ns, seq: scan.seq, scan_seq: scan.seq, v, w, status: status as u32, changed_by: 0 }).unwrap();
    cmd_ready.notify().unwrap();
}

/// Remove a file a test writes; one that is not there is fine, any other error is not.
fn remove_if_present(p: &Path) {
    match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => panic!("removing {}: {e}", p.display()),
        _ => {}
    }
}

#[test]
fn lockstep_peer_drives_the_simulated_robot() {
    let ns = format!("ipc{}", std::process::id());
    let report = std::env::temp_dir().join(format!("sim_ipc_{}.jsonl", std::process::id()));
    remove_if_present(&report);
    let node = wire::create_node("ipc_peer_test").unwrap();
    let scan_sub = wire::subscriber::<LaserScan>(&node, &ns, wire::SCAN).unwrap();
    let odom_sub = wire::subscriber::<Odometry>(&node, &ns, wire::ODOM).unwrap();
    let goal_sub = wire::subscriber::<Goal>(&node, &ns, wire::GOAL).unwrap();
    let status_sub = wire::subscriber::<SimStatus>(&node, &ns, wire::SIM_STATUS).unwrap();
    let cmd_pub = wire::publisher::<VelocityCommand>(&node, &ns, wire::CMD_VEL).unwrap();
    let scan_ready = wire::listener(&node, &ns, wire::SCAN_EVENT).unwrap();
    let cmd_ready = wire::notifier(&node, &ns, wire::CMD_EVENT).unwrap();

    let mut child = serve_one_lockstep_episode(&ns, "4", &[("--report", &report)]);
    let mut answered = 0u64;
    let mut first_odom: Option<Odometry> = None;
    let mut last_odom = None;
    let mut goal = None;
    let mut terminal = None;
    let until = Instant::now() + Duration::from_secs(60);
    while Instant::now() < until && terminal.is_none() {
        wire::wait_event(&scan_ready, Duration::from_millis(50)).unwrap();
        if let Some(g) = wire::receive_latest(&goal_sub).unwrap().filter(|g| g.id != 0) {
            goal = Some(g);
        }
        if let Some(s) = wire::receive_latest(&status_sub).unwrap() {
            if EpisodeState::from_code(s.state).unwrap().is_terminal() {
                terminal = Some(s);
            }
        }
        let Some(scan) = wire::receive_latest(&scan_sub).unwrap() else { continue };
        let odom = wire::receive_latest(&odom_sub).unwrap().expect("odometry published with every scan");
        assert_eq!(odom.seq, scan.seq);
        assert_eq!(scan.beam_count as usize, BEAMS);
        assert!((scan.angle_increment - std::f32::consts::TAU / 360.0).abs() < 1e-6);
        assert!(scan.ranges.iter().all(|r| r.is_infinite() || (*r >= scan.range_min && *r <= scan.range_max)));
        first_odom.get_or_insert(odom);
        last_odom = Some(odom);
        // Drive a gentle arc.
        answer(&cmd_pub, &cmd_ready, &scan, (0.1, 0.3, CommandStatus::Policy));
        answered += 1;
    }
    let st = child.0.wait().unwrap();
    assert!(st.success());
    let goal = goal.expect("goal published");
    assert_eq!(goal.id, 1);
    let (a, b) = (first_odom.unwrap(), last_odom.unwrap());
    assert!(((b.x - a.x).powi(2) + (b.y - a.y).powi(2)).sqrt() > 0.05, "the robot moved under our commands");
    assert!(answered >= 20, "4 s of lockstep = 20 steps, answered {answered}");
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&report).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 1);
    assert_eq!(lines[0]["missed_commands"], 0, "{}", lines[0]);
    remove_if_present(&report);
}

/// One lockstep episode driven by this test as the controller: a constant arc, except that
/// the answer number `stale_at` (0: the first) is `Stale`, what a runtime sends when a scan
/// reached it before its odometry subscription had connected. Returns the simulator's trace
/// (a line per executed step) and its episode report.
fn drive_one_episode(tag: &str, stale_at: Option<u64>) -> (Vec<serde_json::Value>, serde_json::Value) {
    let ns = format!("hs{tag}{}", std::process::id());
    let file = |what: &str| std::env::temp_dir().join(format!("sim_handshake_{tag}_{what}_{}.jsonl", std::process::id()));
    let (trace, report) = (file("trace"), file("report"));
    for p in [&trace, &report] {
        remove_if_present(p);
    }
    let node = wire::create_node("ipc_peer_handshake").unwrap();
    let scan_sub = wire::subscriber::<LaserScan>(&node, &ns, wire::SCAN).unwrap();
    let cmd_pub = wire::publisher::<VelocityCommand>(&node, &ns, wire::CMD_VEL).unwrap();
    let scan_ready = wire::listener(&node, &ns, wire::SCAN_EVENT).unwrap();
    let cmd_ready = wire::notifier(&node, &ns, wire::CMD_EVENT).unwrap();
    let mut child = serve_one_lockstep_episode(&ns, "2", &[("--trace", &trace), ("--report", &report)]);
    let mut answers = 0u64;
    let mut last_seq = 0;
    let until = Instant::now() + Duration::from_secs(60);
    while Instant::now() < until && child.0.try_wait().unwrap().is_none() {
        wire::wait_event(&scan_ready, Duration::from_millis(50)).unwrap();
        let Some(scan) = wire::receive_latest(&scan_sub).unwrap().filter(|s| s.seq != last_seq) else { continue };
        last_seq = scan.seq;
        let cmd = if stale_at == Some(answers) { (0.0, 0.0, CommandStatus::Stale) } else { (0.15, 0.2, CommandStatus::Policy) };
        answer(&cmd_pub, &cmd_ready, &scan, cmd);
        answers += 1;
    }
    assert!(child.0.wait().unwrap().success());
    let read = |p: &Path| -> Vec<serde_json::Value> { std::fs::read_to_string(p).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect() };
    let (steps, mut reports) = (read(&trace), read(&report));
    for p in [&trace, &report] {
        remove_if_present(p);
    }
    assert_eq!(reports.len(), 1);
    (steps, reports.remove(0))
}

/// The start-up handshake repeats the first step for an answer given without all inputs, not
/// only without the goal: the episode is then the one a controller that had everything at
/// once would drive (before, the robot stood still for its first step, and whether it did
/// depended on how the two processes were scheduled). Later in the run such an answer is
/// driven, and counted in the report (`e2enav eval` fails a job that has any).
#[test]
fn a_first_answer_without_odometry_gets_the_step_again() {
    let (plain, plain_report) = drive_one_episode("plain", None);
    let (stale_first, stale_first_report) = drive_one_episode("first", Some(0));
    assert!(plain.len() >= 9, "2 s of lockstep is 10 steps: {}", plain.len());
    assert_eq!(stale_first[0]["status"], CommandStatus::Policy as u32, "the stale answer was not executed: {}", stale_first[0]);
    assert_eq!(stale_first[0]["v"], 0.15, "{}", stale_first[0]);
    assert_eq!(plain, stale_first, "the episode after a stale first answer differs from a plain one");
    assert_eq!(plain_report["unready_commands"], 0, "{plain_report}");
    assert_eq!(stale_first_report["unready_commands"], 0, "{stale_first_report}");
    let (later, later_report) = drive_one_episode("later", Some(3));
    assert_eq!(later[3]["status"], CommandStatus::Stale as u32, "{}", later[3]);
    assert_eq!(later_report["unready_commands"], 1, "{later_report}");
}
