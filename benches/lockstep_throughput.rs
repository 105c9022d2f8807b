//! Lockstep evaluation throughput per policy: simulated seconds per wall second through the real
//! processes (sim_bridge + e2enav over iceoryx2), with one sim/runtime pair and with one pair per
//! CPU (`e2enav eval --parallel`). Drives the release `e2enav` binary and reads its `--json`.
//! Prints a table. Run: `cargo bench --bench lockstep_throughput` (about a minute).

use std::path::Path;
use std::process::Command;

const EPISODES: &str = "50";

fn main() {
    let exe = env!("CARGO_BIN_EXE_e2enav");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut columns = vec![1usize];
    if cpus > 1 {
        columns.push(cpus);
    }
    // policy -> (sim seconds, [speedup per column])
    let mut table: Vec<(String, f64, Vec<f64>)> = Vec::new();
    for (k, &parallel) in columns.iter().enumerate() {
        let out = root.join(format!("target/bench-lockstep/p{parallel}"));
        let json = out.join("eval.json");
        let status = Command::new(exe)
            .current_dir(root)
            .args(["eval", "--policies", "expert,cnn,cnn_lstm", "--guards", "on", "--worlds", "eval2", "--episodes", EPISODES, "--seed", "7"])
            .arg("--parallel")
            .arg(parallel.to_string())
            .arg("--out")
            .arg(&out)
            .arg("--json")
            .arg(&json)
            .stdout(std::process::Stdio::null())
            .status()
            .unwrap_or_else(|e| panic!("starting {exe}: {e}"));
        assert!(status.success(), "e2enav eval --parallel {parallel} failed: {status}");
        let text = std::fs::read_to_string(&json).unwrap_or_else(|e| panic!("{}: {e}", json.display()));
        let cells: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", json.display()));
        for cell in cells.as_array().expect("eval.json is a list") {
            let policy = cell["policy"].as_str().unwrap_or("?").to_string();
            let speedup = cell["speedup"].as_f64().unwrap_or(f64::NAN);
            let sim_s = speedup * cell["wall_s"].as_f64().unwrap_or(f64::NAN);
            if k == 0 {
                table.push((policy, sim_s, vec![speedup]));
            } else if let Some(row) = table.iter_mut().find(|r| r.0 == policy) {
                row.2.push(speedup);
            }
        }
    }
    println!("\nlockstep evaluation throughput, eval2, {EPISODES} episodes per policy, guards on (× real time = simulated s / wall s)\n");
    let heads: Vec<String> = columns.iter().map(|p| format!("× real time, {p} pair{}", if *p == 1 { "" } else { "s" })).collect();
    println!("| policy | simulated s | {} |", heads.join(" | "));
    println!("|---|---|{}", "---|".repeat(columns.len()));
    for (policy, sim_s, speedups) in &table {
        let cols: Vec<String> = speedups.iter().map(|s| format!("{s:.0}")).collect();
        println!("| {policy} | {sim_s:.0} | {} |", cols.join(" | "));
    }
}
