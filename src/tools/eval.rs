//! Closed-loop evaluation through the real processes: for each policy (the expert, the CNN,
//! the CNN-LSTM, with and without guards) start `sim_bridge serve --clock lockstep` and, for
//! learned policies, `e2enav run --clock lockstep` on a private namespace; read the per-episode
//! reports and per-step traces back and compute the field's metrics.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

pub use e2enav_msgs::files::{EpisodeReport, LabelGoal, TraceStep};
use e2enav_msgs::files::read_json_lines;

use crate::tools::process::{sibling_binary, ProcessError, Reaped, StderrTail};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Process(#[from] ProcessError),
    #[error("{what} failed: {detail}")]
    Failed { what: String, detail: String },
    #[error("cannot read {path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error(transparent)]
    Lines(#[from] e2enav_msgs::files::ReadError),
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

/// Metrics for one (policy, guards, world) cell, or for a family of worlds merged.
#[derive(Debug, Clone, Serialize)]
pub struct Metrics {
    pub policy: String,
    pub guards: bool,
    /// A world's name, or `family(N)` for N worlds merged (see `worlds`).
    pub world: String,
    /// The worlds in this cell.
    pub worlds: Vec<String>,
    /// The worlds' role (train, tune, test) where all share one; `None` otherwise.
    pub role: Option<String>,
    pub episodes: usize,
    pub success_rate: f64,
    pub collision_rate: f64,
    pub timeout_rate: f64,
    pub no_progress_rate: f64,
    pub mean_time_to_goal_s: f64,
    pub mean_path_length_m: f64,
    /// SPL against the any-angle shortest path (see `EpisodeReport::shortest_path_m`).
    pub spl: f64,
    /// Mean BARN challenge score per episode (see [`barn_score`]).
    pub barn_score: f64,
    /// Successful episodes whose driven path plus the final distance to the goal is shorter
    /// than the reference path (must be 0: the reference is a lower bound).
    pub paths_below_reference: usize,
    /// Mean ratio of the 8-connected grid path to the any-angle reference (the old SPL bias).
    pub grid_over_reference: f64,
    /// Time to goal relative to the expert, on episodes both solved (paired by world and
    /// episode index); filled when the expert ran on the same episodes.
    pub time_vs_expert: Option<PairedRatio>,
    /// Commands the robot received, by status (from the simulator's trace; `none` = no
    /// command arrived for the step), and their shares.
    pub status_counts: BTreeMap<String, u64>,
    pub status_share: BTreeMap<String, f64>,
    /// Mean |Δω| per step (rad/s), lower is smoother.
    pub smoothness_mean_abs_dw: f64,
    pub spun_at_goal: usize,
    pub startup_errors: u64,
    pub startup_mean_w_error: f64,
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub speedup: f64,
    /// Success, collision and BARN score per difficulty quintile of BARN-like worlds
    /// (`eval_report`): on the merged row of a (policy, guards) cell, or on its one world's.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub by_difficulty: Vec<crate::tools::eval_report::QuintileRow>,
    pub rows: Vec<EpisodeReport>,
}

/// Thresholds for a start-up error (one step in the first 8).
pub use e2enav_msgs::files::STARTUP_STEPS;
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

/// Top speed of the burger (m/s): the BARN score's OT uses the robot's own top speed.
pub const V_MAX: f64 = crate::core::guards::Limits::BURGER.v_max;

/// BARN challenge score of one run (Perille et al. 2020, "Benchmarking Metric Ground
/// Navigation"; the BARN challenge's definition since Feb 2024, `../shared/REFERENCE.md`):
/// `success · OT / clip(AT, 2·OT, 8·OT)`, with OT = the reference path length / the robot's top
/// speed and AT the time from the robot's first motion to the end. A success scores between
/// 1/8 and 1/2.
pub fn barn_score(r: &EpisodeReport, v_max: f64) -> f64 {
    if r.outcome != "success" {
        return 0.0;
    }
    let ot = r.shortest_path_m / v_max;
    if ot.is_nan() || ot <= 0.0 {
        return 0.0;
    }
    let at = r.sim_time_s - r.first_motion_s.unwrap_or(0.0);
    ot / at.clamp(2.0 * ot, 8.0 * ot)
}

/// A successful episode whose driven path, closed by the straight line from its end pose to
/// the goal, is shorter than the reference path (1 cm slack): a reference that is not a
/// lower bound.
pub fn below_reference(r: &EpisodeReport) -> bool {
    let gap = (r.final_pose[0] - r.goal[0]).hypot(r.final_pose[1] - r.goal[1]);
    r.outcome == "success" && r.path_length_m + gap < r.shortest_path_m - 0.01
}

/// Median of paired ratios with a distribution-free 95 % interval (order statistics of the
/// binomial(n, ½) sign test, normal approximation).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PairedRatio {
    pub pairs: usize,
    pub median: f64,
    pub ci95: [f64; 2],
}

impl PairedRatio {
    pub fn from_ratios(mut x: Vec<f64>) -> Option<Self> {
        x.retain(|v| v.is_finite());
        if x.is_empty() {
            return None;
        }
        x.sort_by(f64::total_cmp);
        let n = x.len();
        let median = if n % 2 == 1 { x[n / 2] } else { 0.5 * (x[n / 2 - 1] + x[n / 2]) };
        // Ranks (1-based) j = ⌊(n − 1.96√n)/2⌋ and k = ⌈1 + (n + 1.96√n)/2⌉, clamped.
        let h = 1.96 * (n as f64).sqrt();
        let j = (((n as f64 - h) / 2.0).floor() as i64).clamp(1, n as i64) as usize;
        let k = ((1.0 + (n as f64 + h) / 2.0).ceil() as i64).clamp(1, n as i64) as usize;
        Some(Self { pairs: n, median, ci95: [x[j - 1], x[k - 1]] })
    }
}

/// Time to goal of `rows` over the expert's (`expert`), on the (world, episode) pairs both
/// solved.
pub fn paired_time_ratio(rows: &[EpisodeReport], expert: &[EpisodeReport]) -> Option<PairedRatio> {
    let solved: BTreeMap<(&str, u64), f64> = expert.iter().filter(|r| r.outcome == "success").map(|r| ((r.world.as_str(), r.episode), r.sim_time_s)).collect();
    let ratios = rows.iter().filter(|r| r.outcome == "success").filter_map(|r| solved.get(&(r.world.as_str(), r.episode)).map(|t| r.sim_time_s / t)).collect();
    PairedRatio::from_ratios(ratios)
}

/// Commands by status over trace steps (`none`: no command arrived for that step).
pub fn status_counts(trace: &[TraceStep]) -> BTreeMap<String, u64> {
    let mut m = BTreeMap::new();
    for t in trace {
        let name = match t.status {
            None => "none".to_string(),
            Some(c) => e2enav_msgs::wire::CommandStatus::from_code(c).map_or_else(|| format!("code_{c}"), |s| s.name().to_string()),
        };
        *m.entry(name).or_insert(0) += 1;
    }
    m
}

fn shares(counts: &BTreeMap<String, u64>) -> BTreeMap<String, f64> {
    let n = counts.values().sum::<u64>().max(1) as f64;
    counts.iter().map(|(k, v)| (k.clone(), *v as f64 / n)).collect()
}

/// Metrics over episode rows (definitions in `../shared/REFERENCE.md`).
pub fn metrics(policy: &str, guards: bool, world: &str, rows: Vec<EpisodeReport>, status_counts: BTreeMap<String, u64>, wall_s: f64) -> Metrics {
    let s = e2enav_msgs::files::summarize(&rows);
    let n = rows.len().max(1) as f64;
    let barn = rows.iter().map(|r| barn_score(r, V_MAX)).sum::<f64>() / n;
    let steps: u64 = rows.iter().map(|r| r.steps).sum();
    let sim_s: f64 = rows.iter().map(|r| r.sim_time_s).sum();
    let mut worlds: Vec<String> = rows.iter().map(|r| r.world.clone()).collect();
    worlds.sort();
    worlds.dedup();
    if worlds.is_empty() {
        worlds.push(world.to_string());
    }
    let roles: Vec<Option<&str>> = worlds.iter().map(|w| e2enav_msgs::worlds::role(w)).collect();
    let role = roles.first().copied().flatten().filter(|r| roles.iter().all(|x| *x == Some(*r))).map(str::to_string);
    let with_grid: Vec<&EpisodeReport> = rows.iter().filter(|r| r.grid_path_m > 0.0 && r.shortest_path_m > 0.0).collect();
    Metrics {
        policy: policy.into(),
        guards,
        world: world.into(),
        worlds,
        role,
        episodes: s.episodes,
        success_rate: s.success_rate,
        collision_rate: s.collision_rate,
        timeout_rate: s.timeout_rate,
        no_progress_rate: s.no_progress_rate,
        mean_time_to_goal_s: s.mean_time_to_goal_s,
        mean_path_length_m: s.mean_path_length_m,
        spl: s.spl,
        barn_score: barn,
        paths_below_reference: rows.iter().filter(|r| below_reference(r)).count(),
        grid_over_reference: with_grid.iter().map(|r| r.grid_path_m / r.shortest_path_m).sum::<f64>() / with_grid.len().max(1) as f64,
        time_vs_expert: None,
        status_share: shares(&status_counts),
        status_counts,
        smoothness_mean_abs_dw: rows.iter().map(|r| r.sum_abs_dw).sum::<f64>() / steps.max(1) as f64,
        spun_at_goal: s.spun_at_goal,
        startup_errors: rows.iter().map(|r| r.startup_errors as u64).sum(),
        startup_mean_w_error: rows.iter().map(|r| r.startup_w_error).sum::<f64>() / n,
        wall_s,
        speedup: if wall_s > 0.0 { sim_s / wall_s } else { 0.0 },
        by_difficulty: Vec::new(),
        rows,
    }
}

/// One cell over several worlds: the rows and command counts of `cells` merged.
pub fn merge(cells: &[&Metrics]) -> Option<Metrics> {
    let first = cells.first()?;
    let rows: Vec<EpisodeReport> = cells.iter().flat_map(|m| m.rows.iter().cloned()).collect();
    let mut counts = BTreeMap::new();
    for m in cells {
        for (k, v) in &m.status_counts {
            *counts.entry(k.clone()).or_insert(0) += v;
        }
    }
    let wall = cells.iter().map(|m| m.wall_s).sum();
    Some(metrics(&first.policy, first.guards, &format!("family({})", cells.len()), rows, counts, wall))
}

/// Fill `time_vs_expert` of every learned cell from the expert cell over the same worlds.
pub fn pair_with_expert(cells: &mut [Metrics]) {
    let experts: Vec<(Vec<String>, Vec<EpisodeReport>)> = cells.iter().filter(|m| m.policy == "expert").map(|m| (m.worlds.clone(), m.rows.clone())).collect();
    for m in cells.iter_mut().filter(|m| m.policy != "expert") {
        if let Some((_, rows)) = experts.iter().find(|(w, _)| *w == m.worlds) {
            m.time_vs_expert = paired_time_ratio(&m.rows, rows);
        }
    }
}

/// "on" / "off" for a learned policy's guards, "-" for the expert (it has none).
fn guards_label(m: &Metrics) -> &'static str {
    if m.policy == "expert" {
        "-"
    } else if m.guards {
        "on"
    } else {
        "off"
    }
}

/// Header and row of the printed table.
pub fn table_header() -> String {
    format!(
        "{:<9} {:<6} {:<14} {:>4} {:>7} {:>7} {:>7} {:>7} {:>7} {:>20} {:>6} {:>6} {:>7} {:>5} {:>8} {:>8} {:>6}",
        "policy", "guards", "world", "eps", "success", "collide", "timeout", "noprog", "t_goal", "t/t_expert [95% CI]", "spl", "barn", "|dw|", "spun", "start_er", "start_dw", "×rt"
    )
}

pub fn table_row(m: &Metrics) -> String {
    let ratio = m.time_vs_expert.as_ref().map_or("-".to_string(), |r| format!("{:.3} [{:.3}, {:.3}]", r.median, r.ci95[0], r.ci95[1]));
    format!(
        "{:<9} {:<6} {:<14} {:>4} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.2} {:>20} {:>6.3} {:>6.3} {:>7.3} {:>5} {:>8} {:>8.3} {:>6.0}",
        m.policy,
        guards_label(m),
        m.world,
        m.episodes,
        m.success_rate,
        m.collision_rate,
        m.timeout_rate,
        m.no_progress_rate,
        m.mean_time_to_goal_s,
        ratio,
        m.spl,
        m.barn_score,
        m.smoothness_mean_abs_dw,
        m.spun_at_goal,
        m.startup_errors,
        m.startup_mean_w_error,
        m.speedup
    )
}

/// Guards off and on side by side per policy and world: what the policy does on its own, and
/// what the guards add.
pub fn guards_table(cells: &[Metrics]) -> String {
    let mut s = format!("{:<9} {:<14} {:>13} {:>13} {:>15} {:>15} {:>13} {:>13}\n", "policy", "world", "success off", "success on", "collision off", "collision on", "spun off", "spun on");
    let mut seen = Vec::new();
    for m in cells.iter().filter(|m| m.policy != "expert") {
        if seen.contains(&(&m.policy, &m.world)) {
            continue;
        }
        seen.push((&m.policy, &m.world));
        let find = |g: bool| cells.iter().find(|c| c.policy == m.policy && c.world == m.world && c.guards == g);
        let f = |g: bool, k: fn(&Metrics) -> String| find(g).map_or("-".to_string(), k);
        s += &format!(
            "{:<9} {:<14} {:>13} {:>13} {:>15} {:>15} {:>13} {:>13}\n",
            m.policy,
            m.world,
            f(false, |c| format!("{:.3}", c.success_rate)),
            f(true, |c| format!("{:.3}", c.success_rate)),
            f(false, |c| format!("{:.3}", c.collision_rate)),
            f(true, |c| format!("{:.3}", c.collision_rate)),
            f(false, |c| c.spun_at_goal.to_string()),
            f(true, |c| c.spun_at_goal.to_string()),
        );
    }
    s
}

/// Share of commands by status, one row per cell.
pub fn status_table(cells: &[Metrics]) -> String {
    let names: Vec<&str> = e2enav_msgs::wire::CommandStatus::ALL.iter().map(|c| c.name()).chain(["none"]).collect();
    let used: Vec<&str> = names.into_iter().filter(|n| cells.iter().any(|m| m.status_counts.get(*n).is_some_and(|v| *v > 0))).collect();
    let mut s = format!("{:<9} {:<6} {:<14}", "policy", "guards", "world");
    for n in &used {
        s += &format!(" {n:>14}");
    }
    s += "\n";
    for m in cells {
        s += &format!("{:<9} {:<6} {:<14}", m.policy, guards_label(m), m.world);
        for n in &used {
            s += &format!(" {:>14.4}", m.status_share.get(*n).copied().unwrap_or(0.0));
        }
        s += "\n";
    }
    s
}

/// The `sim_bridge` binary beside this one (see [`sibling_binary`]).
pub fn sim_bridge_binary() -> Result<PathBuf, EvalError> {
    Ok(sibling_binary("sim_bridge")?)
}

/// The name a world goes by in file names, namespaces and tables: the `name` field of a
/// world file given by path (`some/dir/w.toml`), else the name itself.
pub fn world_name(world: &str) -> Result<String, EvalError> {
    let p = Path::new(world);
    if !(p.extension().is_some_and(|e| e == "toml") || p.is_file()) {
        return Ok(world.to_string());
    }
    #[derive(Deserialize)]
    struct Named {
        name: String,
    }
    let text = std::fs::read_to_string(p).map_err(|e| EvalError::Read { path: p.to_path_buf(), message: e.to_string() })?;
    let named: Named = toml::from_str(&text).map_err(|e| EvalError::Read { path: p.to_path_buf(), message: format!("expected a world file with a `name`: {e}") })?;
    if named.name.is_empty() || !named.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
        return Err(EvalError::Read { path: p.to_path_buf(), message: format!("world name {:?} must be non-empty ASCII letters, digits, '_' or '-' (it names output files)", named.name) });
    }
    Ok(named.name)
}

/// Episode options passed through to `sim_bridge serve` (its defaults where `None`).
#[derive(Debug, Clone, Default)]
pub struct TaskOptions {
    pub goal_radius: Option<f64>,
    pub min_goal_distance: Option<f64>,
    pub time_limit: Option<f64>,
    /// The simulator's no-progress window (s; 0 = no such ending).
    pub progress_window: Option<f64>,
    /// Random episodes even in worlds with fixed tasks (`sim_bridge --random-episodes`).
    pub random_episodes: bool,
    /// Each world's name mixed into its episode seeds (`sim_bridge --distinct-world-episodes`).
    pub distinct_world_episodes: bool,
    /// DAgger rollouts: the simulator labels every visited state with the expert's command.
    pub dagger: Option<DaggerOptions>,
}

/// `sim_bridge serve --dagger-*`: execute the expert's command with probability `beta`, and
/// write the labelled frames of each shard to `dir/<shard name>/`.
#[derive(Debug, Clone)]
pub struct DaggerOptions {
    pub beta: f64,
    pub dir: PathBuf,
    pub label_goal: LabelGoal,
}

impl TaskOptions {
    fn args(&self, shard: &str, seed: u64) -> Vec<String> {
        let mut a = Vec::new();
        for (flag, v) in [("--goal-radius", self.goal_radius), ("--min-goal-distance", self.min_goal_distance), ("--time-limit", self.time_limit), ("--progress-window", self.progress_window)] {
            if let Some(v) = v {
                a.extend([flag.to_string(), v.to_string()]);
            }
        }
        if self.random_episodes {
            a.push("--random-episodes".to_string());
        }
        if self.distinct_world_episodes {
            a.push("--distinct-world-episodes".to_string());
        }
        if let Some(d) = &self.dagger {
            a.extend(["--dagger-beta".to_string(), d.beta.to_string(), "--dagger-seed".to_string(), seed.to_string(), "--dagger-out".to_string()]);
            a.push(d.dir.join(shard).to_string_lossy().into_owned());
            a.extend(["--dagger-label-goal".to_string(), d.label_goal.as_str().to_string()]);
        }
        a
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct EvalJob {
    pub policy: EvalPolicy,
    pub guards: bool,
    /// A world's name (looked up in `worlds_dir`) or the path of a world file.
    pub world: String,
    /// Where sim_bridge looks up world names (`--worlds-dir`; default: its own, or `$E2ENAV_WORLDS`).
    pub worlds_dir: Option<PathBuf>,
    pub episodes: u64,
    pub seed: u64,
    pub config: PathBuf,
    pub startup: Option<crate::core::policy::StartupStrategy>,
    pub head: Option<crate::core::policy::HeadMode>,
    /// Engine, weights and CNN-LSTM file over the config's (passed to each runtime).
    pub model: crate::ports::config::ModelChoice,
    pub out_dir: PathBuf,
    /// Sim + runtime pairs run side by side (episode shards).
    pub parallel: u64,
    /// Learned policies drive with the route layer on (else off, whatever the config says).
    pub route: bool,
    /// … planning on this prior map too (`--route-map`; implies `route`).
    pub route_map: Option<PathBuf>,
    pub task: TaskOptions,
}

/// The route layer's files of a job's first shard (it holds episode 0, the one the route
/// picture shows): the runtime's per-tick telemetry and its plans.
pub fn route_files(out_dir: &Path, tag: &str) -> (PathBuf, PathBuf) {
    (out_dir.join(format!("{tag}.telemetry.jsonl")), out_dir.join(format!("{tag}.plans.jsonl")))
}

/// `sim_bridge export-map`: the world's static geometry as a map_server map at
/// `<out_dir>/maps/<world>.yaml` (the route layer's prior map for `--route-map world`).
pub fn export_world_map(sim_bin: &Path, worlds_dir: Option<&Path>, world: &str, out_dir: &Path) -> Result<PathBuf, EvalError> {
    let yaml = out_dir.join("maps").join(format!("{}.yaml", world_name(world)?));
    let mut c = Command::new(sim_bin);
    if let Some(d) = worlds_dir {
        c.arg("--worlds-dir").arg(d);
    }
    let out = c.args(["export-map", "--world", world, "--out"]).arg(&yaml).stdout(Stdio::null()).stderr(Stdio::piped()).output().map_err(|e| EvalError::Failed { what: "sim_bridge export-map".into(), detail: e.to_string() })?;
    if !out.status.success() {
        return Err(EvalError::Failed { what: format!("sim_bridge export-map --world {world}"), detail: String::from_utf8_lossy(&out.stderr).trim().to_string() });
    }
    Ok(yaml)
}

/// The route picture of a learned job with the route layer on (`sim_bridge plot-route`):
/// `<out_dir>/route_<tag>.png` for its first episode, from the files the job wrote (the
/// simulator's report and trace, the runtime's telemetry and plans) and its prior map.
pub fn plot_route(sim_bin: &Path, job: &EvalJob) -> Result<PathBuf, EvalError> {
    let tag = tag_of(job)?;
    let (telemetry, plans) = route_files(&job.out_dir, &tag);
    let png = job.out_dir.join(format!("route_{tag}.png"));
    let mut c = Command::new(sim_bin);
    if let Some(d) = &job.worlds_dir {
        c.arg("--worlds-dir").arg(d);
    }
    c.args(["plot-route", "--world", &job.world, "--seed", &job.seed.to_string(), "--episode", "0", "--report"]).arg(job.out_dir.join(format!("{tag}.episodes.jsonl")));
    c.arg("--trace").arg(job.out_dir.join(format!("{tag}.trace.jsonl"))).arg("--telemetry").arg(telemetry).arg("--plans").arg(plans);
    if let Some(m) = &job.route_map {
        c.arg("--map").arg(m);
    }
    c.args(["--label", &format!("{} (guards {})", job.policy.name(), if job.guards { "on" } else { "off" })]).arg("--out").arg(&png);
    let out = c.stdout(Stdio::null()).stderr(Stdio::piped()).output().map_err(|e| EvalError::Failed { what: "sim_bridge plot-route".into(), detail: e.to_string() })?;
    if !out.status.success() {
        return Err(EvalError::Failed { what: format!("sim_bridge plot-route for {tag}"), detail: String::from_utf8_lossy(&out.stderr).trim().to_string() });
    }
    Ok(png)
}

/// The name of a job's output files: `<policy>_<guarded|raw>_<world>`.
pub fn tag_of(job: &EvalJob) -> Result<String, EvalError> {
    Ok(format!("{}_{}_{}", job.policy.name(), if job.guards { "guarded" } else { "raw" }, world_name(&job.world)?))
}

/// Run one job through the real processes; returns its metrics.
///
/// With `job.parallel` > 1 the episodes are split into that many contiguous shards, each run
/// by its own sim_bridge + e2enav pair on its own namespace. Episodes are deterministic per
/// (seed, index) and the runtime resets on each new goal, so the merged rows equal a serial
/// run's (`tests/closed_loop.rs` checks it); only the wall time changes.
pub fn run_job(job: &EvalJob, sim_bin: &Path, on_episode: &(dyn Fn(u64) + Sync)) -> Result<Metrics, EvalError> {
    let world = world_name(&job.world)?;
    let tag = tag_of(job)?;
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
        rows.extend(read_json_lines::<EpisodeReport>(&r)?);
        steps.extend(read_json_lines::<TraceStep>(&t)?);
        if shards > 1 {
            let _ = std::fs::remove_file(&r);
            let _ = std::fs::remove_file(&t);
        }
    }
    rows.sort_by_key(|r| r.episode);
    every_step_commanded(&tag, &rows)?;
    if shards > 1 {
        write_jsonl(&report, &rows)?;
        write_jsonl(&trace, &steps)?;
    }
    attach_startup_errors(&mut rows, &steps);
    Ok(metrics(job.policy.name(), job.guards, &world, rows, status_counts(&steps), wall))
}

/// Lockstep waits for every command. A step without one (the runtime answered none within the
/// lockstep timeout) is not what the policy would have done, nor is a step driven by a command
/// that says the runtime lacked an input (in lockstep every scan comes with its odometry and
/// goal, so that is a subscription not yet connected); either would make the figures depend on
/// the machine's load: an error rather than a figure.
fn every_step_commanded(tag: &str, rows: &[EpisodeReport]) -> Result<(), EvalError> {
    let what = |r: &EpisodeReport| format!("{tag} episode {}", r.episode);
    if let Some(r) = rows.iter().find(|r| r.missed_commands > 0) {
        let detail = format!("{} simulator steps went without the runtime's command (none came within the lockstep timeout, {LOCKSTEP_TIMEOUT_S} s); the machine was too loaded for a faithful lockstep run", r.missed_commands);
        return Err(EvalError::Failed { what: what(r), detail });
    }
    if let Some(r) = rows.iter().find(|r| r.unready_commands > 0) {
        let detail = format!("{} simulator steps were driven by a command sent without all inputs (status no_goal or stale: the runtime's subscriptions were not all connected)", r.unready_commands);
        return Err(EvalError::Failed { what: what(r), detail });
    }
    Ok(())
}

/// How many jobs run at once: a job uses `min(parallel, episodes)` sim + runtime pairs, and
/// the rest of the `parallel` budget goes to further jobs (a BARN-like set is 300 jobs of one
/// episode each, which one at a time would leave all but one core idle).
pub fn concurrent_jobs(parallel: u64, episodes: u64) -> usize {
    let per_job = parallel.clamp(1, episodes.max(1));
    (parallel.max(1) / per_job).max(1) as usize
}

/// Run `jobs` through [`run_job`], [`concurrent_jobs`] at a time; the metrics come back in
/// job order (each job is deterministic on its own, so the order of completion changes
/// nothing but the wall time). After a failure no further job starts; the first failure in
/// job order is returned.
pub fn run_jobs(jobs: &[EvalJob], sim_bin: &Path, on_start: &(dyn Fn(&EvalJob) + Sync), on_episode: &(dyn Fn(u64) + Sync)) -> Result<Vec<Metrics>, (usize, EvalError)> {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let workers = jobs.first().map_or(1, |j| concurrent_jobs(j.parallel, j.episodes)).min(jobs.len().max(1));
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let results: Vec<std::sync::Mutex<Option<Result<Metrics, EvalError>>>> = jobs.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| loop {
                if failed.load(Ordering::Relaxed) {
                    break;
                }
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(job) = jobs.get(i) else { break };
                on_start(job);
                let r = run_job(job, sim_bin, on_episode);
                if r.is_err() {
                    failed.store(true, Ordering::Relaxed);
                }
                *results[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(r);
            });
        }
    });
    let mut out = Vec::with_capacity(jobs.len());
    for (i, r) in results.into_iter().enumerate() {
        match r.into_inner().unwrap_or_else(|e| e.into_inner()) {
            Some(Ok(m)) => out.push(m),
            Some(Err(e)) => return Err((i, e)),
            // Not started: another job failed, and its error is returned from its own entry.
            None => {}
        }
    }
    Ok(out)
}

/// How much of a child's stderr a failed job reports (its end: where the error is).
const STDERR_KEEP: usize = 16 * 1024;

fn write_jsonl<T: Serialize>(path: &Path, items: &[T]) -> Result<(), EvalError> {
    let err = |e: String| EvalError::Read { path: path.to_path_buf(), message: e };
    let mut w = std::io::BufWriter::new(std::fs::File::create(path).map_err(|e| err(e.to_string()))?);
    for it in items {
        serde_json::to_writer(&mut w, it).map_err(|e| err(e.to_string()))?;
        std::io::Write::write_all(&mut w, b"\n").map_err(|e| err(e.to_string()))?;
    }
    std::io::Write::flush(&mut w).map_err(|e| err(e.to_string()))
}

/// How long the simulator waits for each command before it steps without one. Long: the job
/// watches the runtime process (one that exits fails the job at once), so this only bounds a
/// stall, and a stall fails the job (see [`run_job`]).
pub const LOCKSTEP_TIMEOUT_S: f64 = 30.0;

/// Episodes `first .. first + count` of `job` through one sim_bridge + e2enav pair; returns
/// the report and trace files it wrote.
fn run_shard(job: &EvalJob, sim_bin: &Path, name: &str, first: u64, count: u64, on_episode: &(dyn Fn(u64) + Sync)) -> Result<(PathBuf, PathBuf), EvalError> {
    let report = job.out_dir.join(format!("{name}.episodes.jsonl"));
    let trace = job.out_dir.join(format!("{name}.trace.jsonl"));
    for p in [&report, &trace] {
        let _ = std::fs::remove_file(p);
    }
    let ns = format!("eval{}_{}", std::process::id(), name.replace(|c: char| !c.is_ascii_alphanumeric(), "_"));
    let mut runtime = match job.policy {
        EvalPolicy::Expert => None,
        p => {
            let mut c = Command::new(sibling_binary("e2enav")?);
            c.args(["run", "--config"]).arg(&job.config).args(["--namespace", &ns, "--clock", "lockstep", "--trigger", "scan", "--policy", p.name()]);
            if !job.guards {
                c.arg("--no-guards");
            }
            if job.route || job.route_map.is_some() {
                c.arg("--route");
                if let Some(m) = &job.route_map {
                    c.arg("--route-map").arg(m);
                }
                if first == 0 {
                    let (telemetry, plans) = route_files(&job.out_dir, &tag_of(job)?);
                    c.arg("--telemetry").arg(telemetry).arg("--plans").arg(plans);
                }
            } else {
                // Whatever the config's route.enabled: the job decided (see `EvalJob::route`).
                c.arg("--no-route");
            }
            if let Some(s) = job.startup {
                c.args(["--startup", s.name()]);
            }
            if let Some(h) = job.head {
                c.args(["--head", h.name()]);
            }
            c.args(job.model.runtime_args());
            c.arg("--summary").arg(job.out_dir.join(format!("{name}.runtime.json")));
            c.stdout(Stdio::null()).stderr(Stdio::piped());
            let mut rt = Reaped::spawn(&mut c, "e2enav run")?;
            let tail = StderrTail::capture(rt.child(), STDERR_KEEP);
            Some((rt, tail))
        }
    };
    let mut sim = Command::new(sim_bin);
    if let Some(d) = &job.worlds_dir {
        sim.arg("--worlds-dir").arg(d);
    }
    sim.args(["serve", "--world", &job.world, "--clock", "lockstep", "--namespace", &ns, "--seed", &job.seed.to_string(), "--first-episode", &first.to_string(), "--episodes", &count.to_string()]);
    sim.args(["--controller", if job.policy == EvalPolicy::Expert { "expert" } else { "external" }]);
    sim.args(["--lockstep-timeout-s", &LOCKSTEP_TIMEOUT_S.to_string()]);
    sim.args(job.task.args(name, job.seed));
    sim.arg("--report").arg(&report).arg("--trace").arg(&trace);
    sim.args(["--trace-expert-episodes", &e2enav_msgs::files::TRACE_EXPERT_EPISODES.to_string(), "--trace-expert-steps", &STARTUP_STEPS.to_string()]);
    sim.stdout(Stdio::null()).stderr(Stdio::piped());
    let mut sim = Reaped::spawn(&mut sim, "sim_bridge serve")?;
    let sim_stderr = StderrTail::capture(sim.child(), STDERR_KEEP);
    let mut seen = 0u64;
    let status = loop {
        if let Some(st) = sim.child().try_wait().map_err(|e| EvalError::Failed { what: "sim_bridge".into(), detail: e.to_string() })? {
            break st;
        }
        // A runtime that exits before the simulator is done (a bad config, a model that will
        // not load) would leave the simulator waiting for commands forever: fail the job with
        // what the runtime said.
        if let Some((rt, _)) = runtime.as_mut() {
            if let Some(st) = rt.child().try_wait().map_err(|e| EvalError::Failed { what: "e2enav run".into(), detail: e.to_string() })? {
                let said = runtime.take().map(|(_, tail)| tail.text()).unwrap_or_default();
                return Err(EvalError::Failed { what: format!("e2enav run for {name}"), detail: format!("exited ({st}) before the simulator finished: {said}") });
            }
        }
        let n = std::fs::read_to_string(&report).map(|s| s.lines().count() as u64).unwrap_or(0);
        if n > seen {
            on_episode(n - seen);
            seen = n;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    if !status.success() {
        return Err(EvalError::Failed { what: format!("sim_bridge for {name}"), detail: format!("{status}: {}", sim_stderr.text()) });
    }
    if let Some((mut rt, _)) = runtime {
        // Ask for a clean stop (zero command, telemetry flushed); dropping reaps it.
        rt.interrupt();
        rt.wait_for(Duration::from_secs(10));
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
        let status = t.status.and_then(e2enav_msgs::wire::CommandStatus::from_code).map_or("-", |c| c.name());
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


#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn the_parallel_budget_goes_to_shards_first_then_to_jobs() {
        // 250 episodes per job: both pairs on one job's shards, one job at a time.
        assert_eq!(concurrent_jobs(2, 250), 1);
        // One episode per job (BARN-like sets): one pair per job, two jobs at once.
        assert_eq!(concurrent_jobs(2, 1), 2);
        assert_eq!(concurrent_jobs(4, 2), 2);
        assert_eq!(concurrent_jobs(5, 2), 2);
        assert_eq!(concurrent_jobs(1, 1), 1);
        assert_eq!(concurrent_jobs(0, 0), 1);
    }

    /// An episode report for tests (also `eval_report`'s): outcome, time, path and reference length.
    pub(crate) fn row(outcome: &str, t: f64, p: f64, l: f64) -> EpisodeReport {
        EpisodeReport {
            world: "w".into(),
            episode: 0,
            hard: false,
            outcome: outcome.into(),
            steps: 10,
            sim_time_s: t,
            path_length_m: p,
            shortest_path_m: l,
            grid_path_m: l * 1.05,
            first_motion_s: Some(0.0),
            start: [0.0; 3],
            goal: [0.0; 3],
            final_pose: [0.0; 3],
            spun_at_goal: false,
            rotation_in_goal_rad: 0.0,
            sum_abs_dw: 1.0,
            missed_commands: 0,
            unready_commands: 0,
            startup_errors: 0,
            startup_w_error: 0.0,
        }
    }

    #[test]
    fn an_episode_stepped_without_a_command_fails_the_job() {
        let mut rows = vec![row("success", 10.0, 5.0, 5.0), row("success", 12.0, 5.0, 5.0)];
        assert!(every_step_commanded("cnn_guarded_eval1", &rows).is_ok());
        rows[1].episode = 7;
        rows[1].missed_commands = 3;
        let e = every_step_commanded("cnn_guarded_eval1", &rows).unwrap_err().to_string();
        assert!(e.contains("cnn_guarded_eval1 episode 7") && e.contains("3 simulator steps"), "{e}");
    }

    #[test]
    fn an_episode_driven_by_an_unready_command_fails_the_job() {
        let mut rows = vec![row("success", 10.0, 5.0, 5.0), row("success", 12.0, 5.0, 5.0)];
        rows[0].episode = 4;
        rows[0].unready_commands = 1;
        let e = every_step_commanded("cnn_lstm_guarded_barn_like_2000_108", &rows).unwrap_err().to_string();
        assert!(e.contains("cnn_lstm_guarded_barn_like_2000_108 episode 4") && e.contains("1 simulator steps were driven by a command sent without all inputs"), "{e}");
    }

    #[test]
    fn metric_definitions() {
        let rows = vec![row("success", 20.0, 2.5, 2.0), row("collision", 5.0, 1.0, 2.0)];
        let m = metrics("cnn", true, "w", rows, BTreeMap::new(), 1.0);
        assert_eq!(m.success_rate, 0.5);
        assert_eq!(m.collision_rate, 0.5);
        // SPL = (1/N) Σ S·l/max(p, l) = 0.5 · 2/2.5.
        assert!((m.spl - 0.4).abs() < 1e-12);
        // BARN: OT = 2 m / 0.22 m/s = 9.09 s; AT = 20 s lies between 2·OT and 8·OT, so the
        // success scores OT/AT = 0.4545, averaged over 2 → 0.2273.
        let ot = 2.0 / 0.22;
        assert!((m.barn_score - 0.5 * ot / 20.0).abs() < 1e-12, "{}", m.barn_score);
        assert!((m.smoothness_mean_abs_dw - 0.1).abs() < 1e-12);
        assert!((m.mean_time_to_goal_s - 20.0).abs() < 1e-12);
    }

    #[test]
    fn barn_score_follows_the_challenge_definition() {
        // OT = 1.1 m / 0.22 m/s = 5 s. AT counts from the first motion.
        let mut r = row("success", 16.0, 1.2, 1.1);
        r.first_motion_s = Some(1.0);
        assert!((barn_score(&r, 0.22) - 5.0 / 15.0).abs() < 1e-12, "between the clips: OT/AT");
        r.sim_time_s = 6.0; // AT = 5 s < 2·OT: clipped to 10 s
        assert!((barn_score(&r, 0.22) - 0.5).abs() < 1e-12);
        r.sim_time_s = 100.0; // AT > 8·OT: clipped to 40 s
        assert!((barn_score(&r, 0.22) - 0.125).abs() < 1e-12);
        assert_eq!(barn_score(&row("collision", 16.0, 1.2, 1.1), 0.22), 0.0);
    }

    #[test]
    fn paired_ratio_uses_episodes_both_solved() {
        let mk = |ep: u64, outcome: &str, t: f64| EpisodeReport { episode: ep, ..row(outcome, t, 1.0, 1.0) };
        let expert: Vec<EpisodeReport> = (0..5).map(|e| mk(e, if e == 4 { "timeout" } else { "success" }, 10.0)).collect();
        let learned = vec![mk(0, "success", 9.0), mk(1, "success", 11.0), mk(2, "collision", 3.0), mk(3, "success", 12.0), mk(4, "success", 5.0)];
        let r = paired_time_ratio(&learned, &expert).unwrap();
        assert_eq!(r.pairs, 3, "episode 2 failed for the policy, 4 for the expert");
        assert!((r.median - 1.1).abs() < 1e-12);
        assert!(r.ci95[0] <= r.median && r.median <= r.ci95[1]);
        // A larger sample: the interval narrows around the median and holds it.
        let many = PairedRatio::from_ratios((0..401).map(|i| 0.8 + 0.001 * i as f64).collect()).unwrap();
        assert!((many.median - 1.0).abs() < 1e-9);
        assert!(many.ci95[0] > 0.95 && many.ci95[1] < 1.05 && many.ci95[0] < 1.0 && many.ci95[1] > 1.0, "{many:?}");
        assert!(PairedRatio::from_ratios(vec![]).is_none());
    }

    #[test]
    fn status_shares_count_every_step() {
        let mk = |s: Option<u32>| TraceStep { episode: 0, step: 0, x: 0.0, y: 0.0, theta: 0.0, v: None, w: None, status: s, v_expert: None, w_expert: None, min_range: 1.0 };
        let c = status_counts(&[mk(Some(0)), mk(Some(0)), mk(Some(11)), mk(None)]);
        assert_eq!(c.get("policy"), Some(&2));
        assert_eq!(c.get("escape"), Some(&1));
        assert_eq!(c.get("none"), Some(&1));
        assert!((shares(&c)["policy"] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_world_file_goes_by_its_name() {
        let d = std::env::temp_dir().join(format!("e2enav_world_name_{}", std::process::id()));
        std::fs::create_dir_all(d.join("some/dir")).unwrap();
        let f = d.join("some/dir/w.toml");
        std::fs::write(&f, "name = \"my_world\"\nsize = [4, 4]\n").unwrap();
        assert_eq!(world_name(f.to_str().unwrap()).unwrap(), "my_world");
        assert_eq!(world_name("eval2").unwrap(), "eval2");
        std::fs::write(&f, "name = \"a/b\"\n").unwrap();
        assert!(world_name(f.to_str().unwrap()).unwrap_err().to_string().contains("must be non-empty"));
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
