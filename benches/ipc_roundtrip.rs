//! IPC publish → receive across two processes: this bench re-executes itself as an echo peer
//! that answers each scan with a command (the runtime's pattern: event wake-up, latest-only
//! topics), and measures the round trip with an HdrHistogram. Prints a table.
//! Every other round the peer first publishes a `PolicyGoal`, as the runtime does on each tick
//! its policy ran (`LoopPorts::publish`): the two rows, interleaved round by round in one run,
//! show what that extra send costs the command's latency.
//! Run: `cargo bench --bench ipc_roundtrip`.

use std::process::{Command, Stdio};
use std::time::Duration;

use e2enav_msgs::wire::{self, LaserScan, PolicyGoal, VelocityCommand};

const ROUNDS: u64 = 5_000;

fn echo(ns: &str) {
    let node = wire::create_node("ipc_bench_echo").unwrap();
    let scans = wire::subscriber::<LaserScan>(&node, ns, wire::SCAN).unwrap();
    let ready = wire::listener(&node, ns, wire::SCAN_EVENT).unwrap();
    let cmd = wire::publisher::<VelocityCommand>(&node, ns, wire::CMD_VEL).unwrap();
    let goal = wire::publisher::<PolicyGoal>(&node, ns, wire::POLICY_GOAL).unwrap();
    let done = wire::notifier(&node, ns, wire::CMD_EVENT).unwrap();
    loop {
        if !wire::wait_event(&ready, Duration::from_secs(5)).unwrap() {
            return;
        }
        if let Some(s) = wire::receive_latest(&scans).unwrap() {
            if s.seq == u64::MAX {
                return;
            }
            if with_policy_goal(s.seq) {
                wire::send(&goal, PolicyGoal { stamp_ns: s.stamp_ns, scan_seq: s.seq, x: 1.0, subgoal: 1, ..Default::default() }).unwrap();
            }
            wire::send(&cmd, VelocityCommand { scan_seq: s.seq, stamp_ns: s.stamp_ns, ..Default::default() }).unwrap();
            done.notify().unwrap();
        }
    }
}

/// Odd rounds: the peer publishes a policy goal before the command.
fn with_policy_goal(seq: u64) -> bool {
    seq % 2 == 1
}

fn print_row(label: &str, h: &hdrhistogram::Histogram<u64>) {
    let q = |x: f64| h.value_at_quantile(x) as f64 / 1e3;
    println!("{label:<34} {:>7} {:>8.1} {:>8.1} {:>8.1} {:>9.1} {:>8.1}", h.len(), q(0.5), q(0.9), q(0.99), q(0.999), h.max() as f64 / 1e3);
}

fn main() {
    if let Ok(ns) = std::env::var("E2ENAV_IPC_ECHO") {
        return echo(&ns);
    }
    if std::env::args().any(|a| a == "--list") {
        println!("ipc_roundtrip: benchmark");
        return;
    }
    let ns = format!("ipcbench{}", std::process::id());
    let node = wire::create_node("ipc_bench").unwrap();
    let scan_pub = wire::publisher::<LaserScan>(&node, &ns, wire::SCAN).unwrap();
    let ready = wire::notifier(&node, &ns, wire::SCAN_EVENT).unwrap();
    let cmds = wire::subscriber::<VelocityCommand>(&node, &ns, wire::CMD_VEL).unwrap();
    let done = wire::listener(&node, &ns, wire::CMD_EVENT).unwrap();
    let mut child = Command::new(std::env::current_exe().unwrap()).env("E2ENAV_IPC_ECHO", &ns).stdout(Stdio::null()).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut h = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).unwrap();
    let mut h_goal = h.clone();
    let mut lost = 0;
    for seq in 1..=ROUNDS + 200 {
        let t0 = wire::monotonic_ns();
        wire::send(&scan_pub, LaserScan { seq, stamp_ns: t0, ..LaserScan::default() }).unwrap();
        ready.notify().unwrap();
        let mut got = false;
        while wire::wait_event(&done, Duration::from_millis(500)).unwrap() || !got {
            if let Some(c) = wire::receive_latest(&cmds).unwrap() {
                if c.scan_seq == seq {
                    got = true;
                    break;
                }
            } else if wire::monotonic_ns() - t0 > 500_000_000 {
                break;
            }
        }
        if !got {
            lost += 1;
            continue;
        }
        if seq > 200 {
            let hist = if with_policy_goal(seq) { &mut h_goal } else { &mut h };
            hist.record(wire::monotonic_ns() - t0).unwrap();
        }
    }
    wire::send(&scan_pub, LaserScan { seq: u64::MAX, ..LaserScan::default() }).unwrap();
    ready.notify().unwrap();
    let _ = child.wait();
    println!(
        "IPC round trip scan ({} B) -> command ({} B) across two processes, {} rounds interleaved, lost {lost}",
        std::mem::size_of::<LaserScan>(),
        std::mem::size_of::<VelocityCommand>(),
        h.len() + h_goal.len()
    );
    println!("{:<34} {:>7} {:>8} {:>8} {:>8} {:>9} {:>8}", "peer sends", "rounds", "p50 µs", "p90 µs", "p99 µs", "p99.9 µs", "max µs");
    print_row("command", &h);
    print_row(&format!("policy goal ({} B), then command", std::mem::size_of::<PolicyGoal>()), &h_goal);
    let med = |h: &hdrhistogram::Histogram<u64>| h.value_at_quantile(0.5) as f64;
    println!("median ratio (policy goal + command) / command: {:.2}", med(&h_goal) / med(&h));
}
