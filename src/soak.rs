//! Soak test: sim_bridge in real time, episodes back to back, against the runtime as a
//! separate process for a chosen duration. Samples the runtime's RSS every second, reads
//! its telemetry summary, and gives a pass/fail verdict against configurable limits.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::eval::{read_jsonl, EpisodeReport, EvalError};
use crate::telemetry::Summary;

#[derive(Debug, Clone, Serialize)]
pub struct SoakLimits {
    pub max_overruns: u64,
    pub max_scan_to_cmd_p99_us: f64,
    pub max_wake_lateness_p99_us: f64,
    pub max_compute_p99_us: f64,
    /// RSS growth allowed between the end of the first minute (or the first 25 %) and the end.
    pub max_rss_growth_kib: u64,
    pub max_collision_rate: f64,
}

/// Where the processes run, and the load beside them.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SoakLayout {
    /// Real-time flags passed to `e2enav run` (e.g. `--cpu 0 --fifo-priority 80`).
    pub runtime_args: Vec<String>,
    pub sim_cpu: Option<usize>,
    /// A CPU- and memory-heavy load (`e2enav stress`) pinned to this CPU for the whole run.
    pub stress_cpu: Option<usize>,
    /// Working set of the load, MiB (streams through it to evict shared caches).
    pub stress_mib: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    pub duration_s: f64,
    pub policy: String,
    pub episodes: usize,
    pub outcomes: Vec<(String, usize)>,
    pub telemetry: Summary,
    /// (seconds since start, RSS KiB) of the runtime process.
    pub rss_kib: Vec<(f64, u64)>,
    pub rss_growth_kib: i64,
    pub limits: SoakLimits,
    pub layout: SoakLayout,
    /// Passes the load made over its working set (0 without a load).
    pub stress_passes: u64,
    pub failures: Vec<String>,
    pub pass: bool,
}

fn rss_kib(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()
}

struct Reaped(std::process::Child);
impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Run the soak. `extra_runtime_args` are passed to `e2enav run` (e.g. `--policy cnn`).
#[allow(clippy::too_many_arguments)]
pub fn soak(sim_bin: &Path, config: &Path, world: &str, duration: Duration, out: &Path, policy: &str, limits: SoakLimits, layout: SoakLayout, on_second: &dyn Fn(u64)) -> Result<SoakReport, EvalError> {
    std::fs::create_dir_all(out).map_err(|e| EvalError::Read { path: out.to_path_buf(), message: e.to_string() })?;
    let ns = format!("soak{}", std::process::id());
    let report: PathBuf = out.join("soak.episodes.jsonl");
    let summary: PathBuf = out.join("soak.runtime.json");
    let telemetry: PathBuf = out.join("soak.telemetry.jsonl");
    for p in [&report, &summary, &telemetry] {
        let _ = std::fs::remove_file(p);
    }
    let exe = std::env::current_exe().map_err(|e| EvalError::Spawn { what: "e2enav".into(), source: e })?;
    let stress_log = out.join("soak.stress.txt");
    let mut stress = match layout.stress_cpu {
        Some(cpu) => {
            let log = std::fs::File::create(&stress_log).map_err(|e| EvalError::Read { path: stress_log.clone(), message: e.to_string() })?;
            let mut c = Command::new(&exe);
            c.args(["stress", "--cpu", &cpu.to_string(), "--mib", &layout.stress_mib.to_string()]).stdout(log).stderr(Stdio::null());
            Some(Reaped(c.spawn().map_err(|source| EvalError::Spawn { what: "e2enav stress".into(), source })?))
        }
        None => None,
    };
    let mut rt = Command::new(&exe);
    rt.args(["run", "--config"]).arg(config).args(["--namespace", &ns, "--clock", "realtime", "--trigger", "scan", "--policy", policy]);
    rt.args(&layout.runtime_args);
    rt.arg("--summary").arg(&summary).arg("--telemetry").arg(&telemetry).stdout(Stdio::null()).stderr(Stdio::piped());
    let mut rt = Reaped(rt.spawn().map_err(|source| EvalError::Spawn { what: "e2enav run".into(), source })?);
    // Let the runtime build its plans before the first scan.
    std::thread::sleep(Duration::from_millis(1500));
    let mut sim = Command::new(sim_bin);
    sim.args(["serve", "--world", world, "--clock", "realtime", "--namespace", &ns, "--seed", "11", "--duration-s", &duration.as_secs_f64().to_string()]);
    if let Some(cpu) = layout.sim_cpu {
        sim.args(["--cpu", &cpu.to_string()]);
    }
    sim.arg("--report").arg(&report).stdout(Stdio::null()).stderr(Stdio::piped());
    let mut sim = Reaped(sim.spawn().map_err(|source| EvalError::Spawn { what: "sim_bridge serve".into(), source })?);
    let t0 = Instant::now();
    let mut rss = Vec::new();
    let mut next = Instant::now();
    let status = loop {
        if let Some(st) = sim.0.try_wait().map_err(|e| EvalError::Failed { what: "sim_bridge".into(), detail: e.to_string() })? {
            break st;
        }
        if Instant::now() >= next {
            if let Some(k) = rss_kib(rt.0.id()) {
                rss.push((t0.elapsed().as_secs_f64(), k));
            }
            on_second(1);
            next += Duration::from_secs(1);
        }
        if let Some(st) = rt.0.try_wait().ok().flatten() {
            let mut err = String::new();
            if let Some(mut e) = rt.0.stderr.take() {
                let _ = std::io::Read::read_to_string(&mut e, &mut err);
            }
            return Err(EvalError::Failed { what: "e2enav run (soak)".into(), detail: format!("the runtime exited during the soak ({st}): {}", err.trim()) });
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    if !status.success() {
        return Err(EvalError::Failed { what: "sim_bridge (soak)".into(), detail: status.to_string() });
    }
    // SAFETY: signalling our own child by pid.
    unsafe { libc::kill(rt.0.id() as i32, libc::SIGINT) };
    let until = Instant::now() + Duration::from_secs(15);
    while Instant::now() < until && rt.0.try_wait().ok().flatten().is_none() {
        std::thread::sleep(Duration::from_millis(20));
    }
    // The load prints its pass count when stopped.
    let mut stress_passes = 0;
    if let Some(s) = stress.as_mut() {
        // SAFETY: signalling our own child by pid.
        unsafe { libc::kill(s.0.id() as i32, libc::SIGTERM) };
        let _ = s.0.wait();
        stress_passes = std::fs::read_to_string(&stress_log).ok().and_then(|t| t.split_whitespace().find_map(|w| w.strip_prefix("passes=").and_then(|n| n.parse().ok()))).unwrap_or(0);
    }
    drop(stress);
    let text = std::fs::read_to_string(&summary).map_err(|e| EvalError::Read { path: summary.clone(), message: e.to_string() })?;
    let telemetry: Summary = serde_json::from_str(&text).map_err(|e| EvalError::Read { path: summary.clone(), message: e.to_string() })?;
    let rows: Vec<EpisodeReport> = read_jsonl(&report).unwrap_or_default();
    let mut outcomes: Vec<(String, usize)> = Vec::new();
    for r in &rows {
        match outcomes.iter_mut().find(|(o, _)| *o == r.outcome) {
            Some((_, n)) => *n += 1,
            None => outcomes.push((r.outcome.clone(), 1)),
        }
    }
    // Memory: compare the end with the sample after warm-up (1 min, or 25 % of the run).
    let warm = (duration.as_secs_f64() * 0.25).min(60.0);
    let base = rss.iter().find(|(t, _)| *t >= warm).or(rss.first()).map_or(0, |x| x.1);
    let growth = rss.last().map_or(0, |x| x.1) as i64 - base as i64;
    let metric = |name: &str| telemetry.metrics.iter().find(|m| m.name == name).map_or(0.0, |m| m.p99_us);
    let mut failures = Vec::new();
    if telemetry.overruns > limits.max_overruns {
        failures.push(format!("overruns {} > {}", telemetry.overruns, limits.max_overruns));
    }
    for (name, lim) in [("scan_to_cmd", limits.max_scan_to_cmd_p99_us), ("wake_lateness", limits.max_wake_lateness_p99_us), ("compute", limits.max_compute_p99_us)] {
        let v = metric(name);
        if v > lim {
            failures.push(format!("{name} p99 {v:.1} µs > {lim:.1} µs"));
        }
    }
    if growth > limits.max_rss_growth_kib as i64 {
        failures.push(format!("RSS grew {growth} KiB > {} KiB", limits.max_rss_growth_kib));
    }
    let collisions = rows.iter().filter(|r| r.outcome == "collision").count() as f64 / rows.len().max(1) as f64;
    if collisions > limits.max_collision_rate {
        failures.push(format!("collision rate {collisions:.3} > {:.3}", limits.max_collision_rate));
    }
    if telemetry.ticks == 0 {
        failures.push("no ticks recorded".into());
    }
    Ok(SoakReport {
        duration_s: t0.elapsed().as_secs_f64(),
        policy: policy.into(),
        episodes: rows.len(),
        outcomes,
        pass: failures.is_empty(),
        telemetry,
        rss_kib: rss,
        rss_growth_kib: growth,
        limits,
        layout,
        stress_passes,
        failures,
    })
}

/// The stress load: stream over a `mib` MiB buffer (read, multiply-add, write) until SIGTERM,
/// pinned to `cpu`; prints `passes=N` at the end. CPU- and memory-heavy, so it also evicts
/// the caches the control thread shares with it.
pub fn stress(cpu: usize, mib: usize, stop: &std::sync::atomic::AtomicBool) -> Result<u64, crate::realtime::RealtimeError> {
    let _pinned = crate::realtime::apply(&crate::realtime::RealtimeSettings { cpu: Some(cpu), ..Default::default() })?;
    let mut buf = vec![1.0f64; (mib.max(1) << 20) / 8];
    let mut passes = 0u64;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        for x in buf.iter_mut() {
            *x = x.mul_add(1.000_000_1, 1e-9);
        }
        std::hint::black_box(&buf);
        passes += 1;
    }
    Ok(passes)
}
