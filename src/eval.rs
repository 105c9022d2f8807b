//! Closed-loop evaluation through the real processes: for each policy (the expert, the CNN,
//! the CNN-LSTM, with and without guards) start `sim_bridge serve --clock lockstep` and, for
//! learned policies, `e2enav run --clock lockstep` on a private namespace; read the per-episode
//! reports and per-step traces back and compute the field's metrics.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

pub use crate::reports::{EpisodeReport, TraceStep};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("cannot find or build the sim_bridge binary: {0}")]
    SimBinary(String),
    #[error("cannot start {what}: {source}")]
    Spawn { what: String, source: std::io::Error },
    #[error("{what} failed: {detail}")]
    Failed { what: String, detail: String },
    #[error("cannot read {path}: {message}")]
    Read { path: PathBuf, message: String },
}

/// A policy under evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[value(rename_all = "snake_case")]
#[serde(rename_all = "snake_case")]
pub enum EvalPolicy {
    Expert,
    Cnn,
    CnnLstm,
}

impl EvalPolicy {
    pub fn name(self) -> &'static str {
        match self {
            Self::Expert => "expert",
            Self::Cnn => "cnn",
            Self::CnnLstm => "cnn_lstm",
        }
    }
}

/// Metrics for one (policy, guards, world) cell.
#[derive(Debug, Clone, Serialize)]
pub struct Metrics {
    pub policy: String,
    pub guards: bool,
    pub world: String,
    pub episodes: usize,
    pub success_rate: f64,
    pub collision_rate: f64,
    pub timeout_rate: f64,
    pub no_progress_rate: f64,
    pub mean_time_to_goal_s: f64,
    pub mean_path_length_m: f64,
    pub spl: f64,
    pub barn_score: f64,
    /// Mean |Δω| per step (rad/s), lower is smoother.
    pub smoothness_mean_abs_dw: f64,
    pub spun_at_goal: usize,
    pub startup_errors: u64,
    pub startup_mean_w_error: f64,
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub speedup: f64,
    pub rows: Vec<EpisodeReport>,
}

/// Thresholds for a start-up error (one step in the first 8).
pub use crate::reports::STARTUP_STEPS;
pub const STARTUP_V_ERR: f64 = 0.1;
pub const STARTUP_W_ERR: f64 = 0.8;

/// Fill the start-up error fields of `rows` from a trace.
pub fn attach_startup_errors(rows: &mut [EpisodeReport], trace: &[TraceStep]) {
    for r in rows.iter_mut() {
        let first: Vec<&TraceStep> = trace.iter().filter(|t| t.episode == r.episode && t.step < STARTUP_STEPS).collect();
        let mut errs = 0;
        let mut sum = 0.0;
        for t in &first {
            let (v, w) = (t.v.unwrap_or(0.0), t.w.unwrap_or(0.0));
            let (Some(ve), Some(we)) = (t.v_expert, t.w_expert) else { continue };
            if (v - ve).abs() > STARTUP_V_ERR || (w - we).abs() > STARTUP_W_ERR {
                errs += 1;
            }
            sum += (w - we).abs();
        }
        r.startup_errors = errs;
        r.startup_w_error = if first.is_empty() { 0.0 } else { sum / first.len() as f64 };
    }
}

/// Metrics over episode rows (definitions in `../shared/REFERENCE.md`).
pub fn metrics(policy: &str, guards: bool, world: &str, rows: Vec<EpisodeReport>, wall_s: f64) -> Metrics {
    let s = crate::reports::summarize(&rows);
    let n = rows.len().max(1) as f64;
    // BARN: success × OT / clip(AT, 2·OT, 8·OT), OT = shortest path / 2 m/s.
    let barn = rows
        .iter()
        .filter(|r| r.outcome == "success")
        .map(|r| {
            let ot = r.shortest_path_m / 2.0;
            if ot <= 0.0 {
                0.0
            } else {
                ot / r.sim_time_s.clamp(2.0 * ot, 8.0 * ot)
            }
        })
        .sum::<f64>()
        / n;
    let steps: u64 = rows.iter().map(|r| r.steps).sum();
    let sim_s: f64 = rows.iter().map(|r| r.sim_time_s).sum();
    Metrics {
        policy: policy.into(),
        guards,
        world: world.into(),
        episodes: s.episodes,
        success_rate: s.success_rate,
        collision_rate: s.collision_rate,
        timeout_rate: s.timeout_rate,
        no_progress_rate: s.no_progress_rate,
        mean_time_to_goal_s: s.mean_time_to_goal_s,
        mean_path_length_m: s.mean_path_length_m,
        spl: s.spl,
        barn_score: barn,
        smoothness_mean_abs_dw: rows.iter().map(|r| r.sum_abs_dw).sum::<f64>() / steps.max(1) as f64,
        spun_at_goal: s.spun_at_goal,
        startup_errors: rows.iter().map(|r| r.startup_errors as u64).sum(),
        startup_mean_w_error: rows.iter().map(|r| r.startup_w_error).sum::<f64>() / n,
        wall_s,
        speedup: if wall_s > 0.0 { sim_s / wall_s } else { 0.0 },
        rows,
    }
}

/// Header and row of the printed table.
pub fn table_header() -> String {
    format!(
        "{:<9} {:<6} {:<7} {:>4} {:>7} {:>7} {:>7} {:>7} {:>7} {:>6} {:>6} {:>7} {:>5} {:>8} {:>7}",
        "policy", "guards", "world", "eps", "success", "collide", "timeout", "noprog", "t_goal", "spl", "barn", "|dw|", "spun", "start_er", "×rt"
    )
}

pub fn table_row(m: &Metrics) -> String {
    format!(
        "{:<9} {:<6} {:<7} {:>4} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.2} {:>6.3} {:>6.3} {:>7.3} {:>5} {:>8} {:>7.0}",
        m.policy,
        if m.guards { "on" } else { "off" },
        m.world,
        m.episodes,
        m.success_rate,
        m.collision_rate,
        m.timeout_rate,
        m.no_progress_rate,
        m.mean_time_to_goal_s,
        m.spl,
        m.barn_score,
        m.smoothness_mean_abs_dw,
        m.spun_at_goal,
        m.startup_errors,
        m.speedup
    )
}

/// The `sim_bridge` binary: next to this executable, else built with the cargo that runs us.
pub fn sim_bridge_binary() -> Result<PathBuf, EvalError> {
    if let Ok(p) = std::env::var("E2ENAV_SIM_BRIDGE") {
        return Ok(PathBuf::from(p));
    }
    let exe = std::env::current_exe().map_err(|e| EvalError::SimBinary(e.to_string()))?;
    let dir = exe.parent().ok_or_else(|| EvalError::SimBinary("executable has no directory".into()))?;
    let bin = dir.join("sim_bridge");
    if bin.is_file() {
        return Ok(bin);
    }
    let cargo = std::env::var("CARGO").map_err(|_| EvalError::SimBinary(format!("{} is missing; build it with `cargo build --release --workspace`", bin.display())))?;
    eprintln!("building sim_bridge (first run) …");
    let mut c = Command::new(cargo);
    c.args(["build", "-p", "sim_bridge", "--bin", "sim_bridge"]).current_dir(env!("CARGO_MANIFEST_DIR"));
    if dir.ends_with("release") {
        c.arg("--release");
    }
    let st = c.status().map_err(|e| EvalError::SimBinary(e.to_string()))?;
    if !st.success() || !bin.is_file() {
        return Err(EvalError::SimBinary(format!("cargo build -p sim_bridge failed ({st})")));
    }
    Ok(bin)
}

/// Kills and reaps the child when dropped, so no process or stale iceoryx2 node outlives us.
struct Reaped(Child);
impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct EvalJob {
    pub policy: EvalPolicy,
    pub guards: bool,
    pub world: String,
    pub episodes: u64,
    pub seed: u64,
    pub config: PathBuf,
    pub startup: Option<crate::policy::StartupStrategy>,
    pub out_dir: PathBuf,
    /// Sim + runtime pairs run side by side (episode shards).
    pub parallel: u64,
}

/// Run one job through the real processes; returns its metrics.
///
/// With `job.parallel` > 1 the episodes are split into that many contiguous shards, each run
/// by its own sim_bridge + e2enav pair on its own namespace. Episodes are deterministic per
/// (seed, index) and the runtime resets on each new goal, so the merged rows equal a serial
/// run's (`tests/closed_loop.rs` checks it); only the wall time changes.
pub fn run_job(job: &EvalJob, sim_bin: &Path, on_episode: &(dyn Fn(u64) + Sync)) -> Result<Metrics, EvalError> {
    let tag = format!("{}_{}_{}", job.policy.name(), if job.guards { "guarded" } else { "raw" }, job.world);
    std::fs::create_dir_all(&job.out_dir).map_err(|e| EvalError::Read { path: job.out_dir.clone(), message: e.to_string() })?;
    let report = job.out_dir.join(format!("{tag}.episodes.jsonl"));
    let trace = job.out_dir.join(format!("{tag}.trace.jsonl"));
    let shards = job.parallel.clamp(1, job.episodes.max(1));
    let t0 = Instant::now();
    let parts: Vec<Result<(PathBuf, PathBuf), EvalError>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..shards)
            .map(|k| {
                let (first, end) = (k * job.episodes / shards, (k + 1) * job.episodes / shards);
                let name = if shards == 1 { tag.clone() } else { format!("{tag}.shard{k}") };
                s.spawn(move || run_shard(job, sim_bin, &name, first, end - first, on_episode))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(EvalError::Failed { what: "evaluation shard".into(), detail: "its thread panicked".into() }))).collect()
    });
    let wall = t0.elapsed().as_secs_f64();
    let mut rows: Vec<EpisodeReport> = Vec::new();
    let mut steps: Vec<TraceStep> = Vec::new();
    for part in parts {
        let (r, t) = part?;
        rows.extend(read_jsonl::<EpisodeReport>(&r)?);
        steps.extend(read_jsonl::<TraceStep>(&t)?);
        if shards > 1 {
            let _ = std::fs::remove_file(&r);
            let _ = std::fs::remove_file(&t);
        }
    }
    rows.sort_by_key(|r| r.episode);
    if shards > 1 {
        write_jsonl(&report, &rows)?;
        write_jsonl(&trace, &steps)?;
    }
    attach_startup_errors(&mut rows, &steps);
    Ok(metrics(job.policy.name(), job.guards, &job.world, rows, wall))
}

fn write_jsonl<T: Serialize>(path: &Path, items: &[T]) -> Result<(), EvalError> {
    let err = |e: String| EvalError::Read { path: path.to_path_buf(), message: e };
    let mut w = std::io::BufWriter::new(std::fs::File::create(path).map_err(|e| err(e.to_string()))?);
    for it in items {
        serde_json::to_writer(&mut w, it).map_err(|e| err(e.to_string()))?;
        std::io::Write::write_all(&mut w, b"\n").map_err(|e| err(e.to_string()))?;
    }
    std::io::Write::flush(&mut w).map_err(|e| err(e.to_string()))
}

/// Episodes `first .. first + count` of `job` through one sim_bridge + e2enav pair; returns
/// the report and trace files it wrote.
fn run_shard(job: &EvalJob, sim_bin: &Path, name: &str, first: u64, count: u64, on_episode: &(dyn Fn(u64) + Sync)) -> Result<(PathBuf, PathBuf), EvalError> {
    let report = job.out_dir.join(format!("{name}.episodes.jsonl"));
    let trace = job.out_dir.join(format!("{name}.trace.jsonl"));
    for p in [&report, &trace] {
        let _ = std::fs::remove_file(p);
    }
    let ns = format!("eval{}_{}", std::process::id(), name.replace(['-', '.'], "_"));
    let runtime = match job.policy {
        EvalPolicy::Expert => None,
        p => {
            let exe = std::env::current_exe().map_err(|e| EvalError::Spawn { what: "e2enav".into(), source: e })?;
            let mut c = Command::new(exe);
            c.args(["run", "--config"]).arg(&job.config).args(["--namespace", &ns, "--clock", "lockstep", "--trigger", "scan", "--policy", p.name()]);
            if !job.guards {
                c.arg("--no-guards");
            }
            if let Some(s) = job.startup {
                c.args(["--startup", match s {
                    crate::policy::StartupStrategy::CnnFallback => "cnn_fallback",
                    crate::policy::StartupStrategy::RepeatFirst => "repeat_first",
                }]);
            }
            c.arg("--summary").arg(job.out_dir.join(format!("{name}.runtime.json")));
            c.stdout(Stdio::null()).stderr(Stdio::piped());
            Some(Reaped(c.spawn().map_err(|source| EvalError::Spawn { what: "e2enav run".into(), source })?))
        }
    };
    let mut sim = Command::new(sim_bin);
    sim.args(["serve", "--world", &job.world, "--clock", "lockstep", "--namespace", &ns, "--seed", &job.seed.to_string(), "--first-episode", &first.to_string(), "--episodes", &count.to_string()]);
    sim.args(["--controller", if job.policy == EvalPolicy::Expert { "expert" } else { "external" }]);
    sim.arg("--report").arg(&report).arg("--trace").arg(&trace);
    sim.args(["--trace-expert-episodes", &crate::reports::TRACE_EXPERT_EPISODES.to_string(), "--trace-expert-steps", &STARTUP_STEPS.to_string()]);
    sim.stdout(Stdio::null()).stderr(Stdio::piped());
    let mut sim = Reaped(sim.spawn().map_err(|source| EvalError::Spawn { what: "sim_bridge serve".into(), source })?);
    let mut seen = 0u64;
    let status = loop {
        if let Some(st) = sim.0.try_wait().map_err(|e| EvalError::Failed { what: "sim_bridge".into(), detail: e.to_string() })? {
            break st;
        }
        let n = std::fs::read_to_string(&report).map(|s| s.lines().count() as u64).unwrap_or(0);
        if n > seen {
            on_episode(n - seen);
            seen = n;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    if !status.success() {
        let mut err = String::new();
        if let Some(mut e) = sim.0.stderr.take() {
            use std::io::Read;
            let _ = e.read_to_string(&mut err);
        }
        return Err(EvalError::Failed { what: format!("sim_bridge for {name}"), detail: format!("{status}: {}", err.trim()) });
    }
    if let Some(mut rt) = runtime {
        // Ask for a clean stop (zero command, telemetry flushed), then reap.
        // SAFETY: signalling our own child by pid.
        unsafe { libc::kill(rt.0.id() as i32, libc::SIGINT) };
        let until = Instant::now() + Duration::from_secs(10);
        while Instant::now() < until && rt.0.try_wait().ok().flatten().is_none() {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = &mut rt;
    }
    let n = std::fs::read_to_string(&report).map(|s| s.lines().count() as u64).unwrap_or(0);
    on_episode(n.saturating_sub(seen));
    Ok((report, trace))
}

/// The learned policy's commands along an episode next to the expert's in the same states
/// (the analogue of the thesis's Tables 1 and 2), as markdown.
pub fn command_table(label: &str, trace: &[TraceStep], episode: u64, max_rows: usize) -> String {
    let mut s = format!("{label}, episode {episode}: learned command vs the expert's in the same state\n\n| step | x | y | θ | v | ω | v expert | ω expert | status |\n|---|---|---|---|---|---|---|---|---|\n");
    for t in trace.iter().filter(|t| t.episode == episode).take(max_rows) {
        let status = t.status.and_then(crate::wire::CommandStatus::from_code).map_or("-", |c| c.name());
        s += &format!(
            "| {} | {:.2} | {:.2} | {:.2} | {:.3} | {:.3} | {:.3} | {:.3} | {} |\n",
            t.step,
            t.x,
            t.y,
            t.theta,
            t.v.unwrap_or(f64::NAN),
            t.w.unwrap_or(f64::NAN),
            t.v_expert.unwrap_or(f64::NAN),
            t.w_expert.unwrap_or(f64::NAN),
            status
        );
    }
    s
}

pub fn read_jsonl<T: for<'de> Deserialize<'de>>(p: &Path) -> Result<Vec<T>, EvalError> {
    let text = std::fs::read_to_string(p).map_err(|e| EvalError::Read { path: p.to_path_buf(), message: e.to_string() })?;
    text.lines().enumerate().map(|(i, l)| serde_json::from_str(l).map_err(|e| EvalError::Read { path: p.to_path_buf(), message: format!("line {}: {e}", i + 1) })).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(outcome: &str, t: f64, p: f64, l: f64) -> EpisodeReport {
        EpisodeReport {
            world: "w".into(),
            episode: 0,
            hard: false,
            outcome: outcome.into(),
            steps: 10,
            sim_time_s: t,
            path_length_m: p,
            shortest_path_m: l,
            start: [0.0; 3],
            goal: [0.0; 3],
            final_pose: [0.0; 3],
            spun_at_goal: false,
            rotation_in_goal_rad: 0.0,
            sum_abs_dw: 1.0,
            missed_commands: 0,
            startup_errors: 0,
            startup_w_error: 0.0,
        }
    }

    #[test]
    fn metric_definitions() {
        let rows = vec![row("success", 20.0, 2.5, 2.0), row("collision", 5.0, 1.0, 2.0)];
        let m = metrics("cnn", true, "w", rows, 1.0);
        assert_eq!(m.success_rate, 0.5);
        assert_eq!(m.collision_rate, 0.5);
        // SPL = (1/N) Σ S·l/max(p, l) = 0.5 · 2/2.5.
        assert!((m.spl - 0.4).abs() < 1e-12);
        // BARN: OT = 1 s, AT = 20 s clipped to 8 s → 1/8, averaged over 2 → 1/16.
        assert!((m.barn_score - 0.0625).abs() < 1e-12);
        assert!((m.smoothness_mean_abs_dw - 0.1).abs() < 1e-12);
        assert!((m.mean_time_to_goal_s - 20.0).abs() < 1e-12);
    }

    #[test]
    fn startup_errors_compare_with_the_expert() {
        let mut rows = vec![row("success", 1.0, 1.0, 1.0)];
        let mk = |step, w, we| TraceStep { episode: 0, step, x: 0.0, y: 0.0, theta: 0.0, v: Some(0.1), w: Some(w), status: Some(0), v_expert: Some(0.1), w_expert: Some(we), min_range: 1.0 };
        let trace = vec![mk(0, 1.0, 0.0), mk(1, 0.1, 0.0), mk(9, 3.0, 0.0)];
        attach_startup_errors(&mut rows, &trace);
        assert_eq!(rows[0].startup_errors, 1);
        assert!((rows[0].startup_w_error - 0.55).abs() < 1e-12);
    }
}
