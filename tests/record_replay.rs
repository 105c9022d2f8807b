//! Record a closed-loop run to MCAP, replay it offline through the runtime and get the same
//! commands bit for bit; a runtime killed mid-run leaves a recording readable to its last tick.

mod common;
use common::*;

use std::process::{Command, Stdio};
use std::time::Duration;

use e2enav::ports::config::{ClockKind, Config};

fn run_pair(ns: &str, dir: &std::path::Path, episodes: u32) -> (Reaped, Reaped) {
    let mut rt = Command::new(workspace_bin("e2enav"));
    rt.args(["run", "--config"]).arg(repo().join("config/runtime.toml")).args(["--namespace", ns, "--clock", "lockstep", "--record"]).arg(dir.join("run.mcap"));
    let rt = Reaped::new(rt.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap());
    let mut sim = Command::new(workspace_bin("sim_bridge"));
    sim.args(["serve", "--world", "eval1", "--clock", "lockstep", "--namespace", ns, "--seed", "9", "--time-limit", "8", "--episodes", &episodes.to_string()]);
    let sim = Reaped::new(sim.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap());
    (rt, sim)
}

#[test]
fn replay_reproduces_recorded_commands_bit_for_bit() {
    let ns = unique_namespace("rec");
    let dir = temp_dir("record");
    let (mut rt, mut sim) = run_pair(&ns, &dir, 2);
    assert!(sim.wait_for(Duration::from_secs(120)).expect("sim finishes").success());
    rt.interrupt();
    assert!(rt.wait_for(Duration::from_secs(10)).expect("runtime exits").success());
    let samples = e2enav::ports::record::read(&dir.join("run.mcap")).unwrap();
    assert!(samples.len() >= 60, "2 episodes of 8 s = 80 ticks, got {}", samples.len());
    assert!(samples.iter().any(|s| s.inputs.scan.is_some_and(|sc| sc.ranges.iter().any(|r| r.is_infinite()))), "inf ranges survive the recording");
    // The shipped config as the recorded run had it: lockstep (the route layer plans inline).
    let mut cfg = Config::load(&repo().join("config/runtime.toml")).unwrap();
    cfg.clock = ClockKind::Lockstep;
    assert!(cfg.route.enabled, "the recorded run drove with the shipped route layer");
    let (policy, geometry) = e2enav::runtime::load_policy(&cfg).unwrap();
    let mut c = e2enav::runtime::controller(&cfg, policy, geometry).unwrap();
    let r = e2enav::ports::record::replay(&samples, &mut c);
    assert_eq!(r.mismatches, 0, "{r:?}");
    // The comparison can fail: another policy (the CNN instead of the CNN-LSTM) on the same
    // inputs does not reproduce the recorded commands, nor does the same policy without the
    // route layer.
    let mut other = cfg.clone();
    other.policy = e2enav::ports::config::PolicyKind::Cnn;
    let (policy, geometry) = e2enav::runtime::load_policy(&other).unwrap();
    let mut c = e2enav::runtime::controller(&other, policy, geometry).unwrap();
    let r = e2enav::ports::record::replay(&samples, &mut c);
    assert!(r.mismatches > samples.len() / 4, "a different policy must give other commands: {r:?}");
    let mut no_route = cfg.clone();
    no_route.route.enabled = false;
    let (policy, geometry) = e2enav::runtime::load_policy(&no_route).unwrap();
    let mut c = e2enav::runtime::controller(&no_route, policy, geometry).unwrap();
    let r = e2enav::ports::record::replay(&samples, &mut c);
    println!("without the route layer: {r:?}");
    assert!(r.mismatches > 0, "without the route layer the commands differ: {r:?}");
}

#[test]
fn killed_runtime_leaves_a_readable_recording() {
    let ns = unique_namespace("reckill");
    let dir = temp_dir("record_kill");
    let (mut rt, mut sim) = run_pair(&ns, &dir, 50);
    std::thread::sleep(Duration::from_secs(4));
    rt.child().kill().unwrap();
    rt.child().wait().unwrap();
    let _ = sim.wait_for(Duration::from_millis(100));
    let samples = e2enav::ports::record::read(&dir.join("run.mcap")).unwrap();
    assert!(samples.len() > 20, "ticks before the kill are readable: {}", samples.len());
    let ticks: Vec<u64> = samples.iter().map(|s| s.tick).collect();
    assert!(ticks.windows(2).all(|w| w[1] == w[0] + 1), "no tick lost in the middle");
}
