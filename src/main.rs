//! `e2enav`: deploy learned navigation policies (see `e2enav --help`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use e2enav::core::policy::{HeadMode, StartupStrategy};
use e2enav::ports::config::{ClockKind, Config, ModelChoice, PolicyKind, RouteChoice, Trigger};
#[cfg(feature = "tools")]
use e2enav::tools::eval::{EvalJob, EvalPolicy};
#[cfg(feature = "tools")]
use indicatif::{ProgressBar, ProgressStyle};

/// `--config`, else the bundled `config/runtime.toml` beside the binary.
fn config_path(given: &Option<PathBuf>) -> Result<PathBuf> {
    match given {
        Some(p) => Ok(p.clone()),
        None => e2enav::ports::config::default_config_path().context("no --config given, and no config/runtime.toml beside this binary (a checkout's target/<profile>/ or an install prefix): pass --config"),
    }
}

fn load_config(given: &Option<PathBuf>) -> Result<Config> {
    let path = config_path(given)?;
    Ok(Config::load(&path)?)
}

#[derive(Parser)]
#[command(name = "e2enav", version, about = "Real-time runtime for learned end-to-end lidar navigation policies (CNN, CNN-LSTM on tract) over iceoryx2")]
struct Cli {
    /// Without a subcommand: the main job, a short closed-loop evaluation of the shipped
    /// CNN-LSTM (and the expert) on eval2 through sim_bridge (see `eval --help`); sim_bridge
    /// must be built beside this binary (`cargo build --release --workspace`).
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

/// Overrides of the config file, for experiments.
#[derive(clap::Args, Clone, Default)]
struct Overrides {
    #[arg(long)]
    namespace: Option<String>,
    #[arg(long)]
    policy: Option<PolicyKind>,
    #[arg(long)]
    clock: Option<ClockKind>,
    #[arg(long)]
    trigger: Option<Trigger>,
    #[arg(long)]
    startup: Option<StartupStrategy>,
    /// CNN-LSTM head: "split" (each frame projected once) or "full" (default: the config's).
    #[arg(long)]
    head: Option<HeadMode>,
    #[command(flatten)]
    model: ModelChoice,
    /// The policy alone: switch the guard stages off (limits and NaN checks stay) and the
    /// progress checker with them.
    #[arg(long)]
    no_guards: bool,
    #[command(flatten)]
    route: RouteChoice,
    /// The route layer's prior map (route.map; a map_server YAML, its frame = the odom
    /// frame); turns the route layer on.
    #[arg(long, value_name = "YAML", conflicts_with = "no_route")]
    route_map: Option<PathBuf>,
    /// JSON-lines telemetry, one record per tick.
    #[arg(long)]
    telemetry: Option<PathBuf>,
    /// JSON lines, one per route plan delivered (telemetry.plans).
    #[arg(long)]
    plans: Option<PathBuf>,
    /// Summary JSON written at exit.
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Record every tick to this MCAP file (ROS 2 schemas).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Pin the control thread to this CPU (realtime.cpu).
    #[arg(long)]
    cpu: Option<usize>,
    /// SCHED_FIFO priority 1–99 for the control thread (realtime.fifo_priority).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=99))]
    fifo_priority: Option<u8>,
    /// mlockall the process (realtime.lock_memory).
    #[arg(long)]
    lock_memory: bool,
    /// Warm-up run of the policy this many ms before the next scan is due (realtime.prewarm_lead_ms).
    #[arg(long)]
    prewarm_lead_ms: Option<f64>,
    /// Accept models whose metadata says `"trained": false` (random weights; tests only).
    #[arg(long)]
    allow_untrained: bool,
}

impl Overrides {
    fn apply(&self, mut c: Config) -> Result<Config> {
        if let Some(n) = &self.namespace {
            c.namespace = n.clone();
        }
        if let Some(p) = self.policy {
            c.policy = p;
        }
        if let Some(k) = self.clock {
            c.clock = k;
        }
        if let Some(t) = self.trigger {
            c.trigger = t;
        }
        if let Some(s) = self.startup {
            c.startup = s;
        }
        if let Some(h) = self.head {
            c.head = h;
        }
        self.model.apply(&mut c);
        if self.no_guards {
            c.guards.enabled = false;
            c.progress.enabled = false;
        }
        self.route.apply(&mut c);
        if let Some(p) = &self.route_map {
            c.route_map = Some(e2enav::ports::config::RouteMap::load(p).context("--route-map")?);
            c.route.enabled = true;
        }
        if self.telemetry.is_some() {
            c.telemetry_records = self.telemetry.clone();
        }
        if self.plans.is_some() {
            c.telemetry_plans = self.plans.clone();
        }
        if self.summary.is_some() {
            c.telemetry_summary = self.summary.clone();
        }
        if self.record.is_some() {
            c.recording = self.record.clone();
        }
        if self.cpu.is_some() {
            c.realtime.cpu = self.cpu;
        }
        if self.fifo_priority.is_some() {
            c.realtime.fifo_priority = self.fifo_priority;
        }
        c.realtime.lock_memory |= self.lock_memory;
        if let Some(ms) = self.prewarm_lead_ms {
            c.prewarm_lead_ns = e2enav::ports::config::prewarm_lead_ns(ms, c.period_ns).map_err(|expected| anyhow::anyhow!("--prewarm-lead-ms {ms}: expected {expected}"))?;
        }
        c.allow_untrained |= self.allow_untrained;
        if let Some(e) = c.startup_cnn_conflict(c.startup) {
            anyhow::bail!("--startup {}: the config's {e}", c.startup.name());
        }
        Ok(c)
    }
}

#[cfg(feature = "tools")]
#[derive(clap::Args, Clone)]
struct EvalArgs {
    /// Runtime config (default: config/runtime.toml beside the binary).
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [EvalPolicy::Expert, EvalPolicy::CnnLstm])]
    policies: Vec<EvalPolicy>,
    /// Guard settings to run each learned policy with.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [GuardSetting::On])]
    guards: Vec<GuardSetting>,
    /// World names, world files (`some/dir/w.toml`) or roles (`tune`, `test`, `train`: every
    /// world of that role). With several worlds each cell also gets a merged `family(N)` row.
    #[arg(long, value_delimiter = ',', default_value = "eval2")]
    worlds: Vec<String>,
    /// Where world names are looked up (default: `$E2ENAV_WORLDS`, else the checkout's config/worlds).
    #[arg(long)]
    worlds_dir: Option<PathBuf>,
    #[arg(long, default_value_t = 10)]
    episodes: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// CNN-LSTM start-up strategy (default: the config's).
    #[arg(long)]
    startup: Option<StartupStrategy>,
    /// CNN-LSTM head mode, "split" or "full" (default: the config's).
    #[arg(long)]
    head: Option<HeadMode>,
    /// The learned policies' model (passed to each runtime).
    #[command(flatten)]
    model: ModelChoice,
    /// Per-episode reports, traces and runtime summaries go here.
    #[arg(long, default_value = "runs/eval")]
    out: PathBuf,
    /// Write all metrics (with one row per episode) as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Sim + runtime pairs at once: a job's episodes are split into up to this many shards,
    /// and jobs with fewer episodes run side by side (results are identical to a serial run;
    /// 0 = one per CPU).
    #[arg(long, default_value_t = 0)]
    parallel: u64,
    /// Learned policies drive with the route layer or without it (default: the config's
    /// route.enabled).
    #[command(flatten)]
    route: RouteChoice,
    /// … planning on a prior map too (implies --route): a map_server YAML, or `world` for
    /// each evaluated world's static geometry rasterised (`sim_bridge export-map`, written to
    /// `<out>/maps/`). The expert plans on ground truth either way.
    #[arg(long, value_name = "YAML|world", conflicts_with = "no_route")]
    route_map: Option<String>,
    /// Task options passed to the simulator: goals drawn within this radius (m, ≤ 20) …
    #[arg(long)]
    goal_radius: Option<f64>,
    /// … and at least this far (m) …
    #[arg(long)]
    min_goal_distance: Option<f64>,
    /// … and the episode time limit (s) …
    #[arg(long)]
    time_limit: Option<f64>,
    /// … and the simulator's no-progress ending (s; 0 = none, only the time limit, as in BARN).
    #[arg(long)]
    progress_window: Option<f64>,
    /// DAgger rollouts: the simulator executes the expert's command with probability β
    /// (else the policy's) and writes every visited state, labelled with the expert's
    /// command, as a dataset split per shard under `--dagger-out` (models/e2enav_train/dagger.py
    /// drives the iterations).
    #[arg(long, value_name = "BETA", requires = "dagger_out")]
    dagger_beta: Option<f64>,
    #[arg(long, value_name = "DIR", requires = "dagger_beta")]
    dagger_out: Option<PathBuf>,
    /// … labelled toward the episode's goal (`real`) or toward the goal the runtime fed its
    /// policy on each step (`policy`: the route layer's subgoal; also written as the goal input).
    /// [possible values: real, policy]
    #[arg(long, default_value_t = e2enav::tools::eval::LabelGoal::Real, requires = "dagger_beta")]
    dagger_label_goal: e2enav::tools::eval::LabelGoal,
    /// Random episodes (the task options' goal draws) even in worlds with fixed `[[task]]`s.
    #[arg(long)]
    random_episodes: bool,
    /// Each world draws its own episodes (its name mixed into the seeds). Without it generated
    /// worlds of one size (BARN-like) all get the same random starts and goals from one seed.
    #[arg(long)]
    distinct_world_episodes: bool,
}

#[cfg(feature = "tools")]
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum GuardSetting {
    On,
    Off,
}

#[cfg(feature = "tools")]
/// The soak's default limits, defined once (`soak::SoakLimits::DEFAULT`).
#[cfg(feature = "tools")]
const LIMITS: e2enav::tools::soak::SoakLimits = e2enav::tools::soak::SoakLimits::DEFAULT;

#[cfg(feature = "tools")]
#[derive(clap::Args, Clone)]
struct SoakArgs {
    /// Runtime config (default: config/runtime.toml beside the binary).
    #[arg(long)]
    config: Option<PathBuf>,
    /// How long to run, e.g. 2m, 1h.
    #[arg(long, default_value = "2m", value_parser = humantime::parse_duration)]
    duration: std::time::Duration,
    #[arg(long, default_value = "eval2")]
    world: String,
    #[arg(long, default_value = "cnn_lstm")]
    policy: PolicyKind,
    #[arg(long, default_value = "runs/soak")]
    out: PathBuf,
    /// Ticks whose compute took longer than the whole 200 ms period.
    #[arg(long, default_value_t = LIMITS.max_overruns)]
    max_overruns: u64,
    #[arg(long, default_value_t = LIMITS.max_scan_to_cmd_p99_us)]
    max_scan_to_cmd_p99_us: f64,
    #[arg(long, default_value_t = LIMITS.max_wake_lateness_p99_us)]
    max_wake_lateness_p99_us: f64,
    #[arg(long, default_value_t = LIMITS.max_compute_p99_us)]
    max_compute_p99_us: f64,
    #[arg(long, default_value_t = LIMITS.max_rss_growth_kib)]
    max_rss_growth_kib: u64,
    /// Collisions per episode allowed (0: any collision fails).
    #[arg(long, default_value_t = LIMITS.max_collision_rate)]
    max_collision_rate: f64,
    /// Success rate required over the soak's episodes.
    #[arg(long, default_value_t = LIMITS.min_success)]
    min_success: f64,
    /// A command later than this after its scan counts as a late command.
    #[arg(long, default_value_t = LIMITS.max_scan_to_cmd_ms)]
    max_scan_to_cmd_ms: f64,
    #[arg(long, default_value_t = LIMITS.max_late_commands)]
    max_late_commands: u64,
    /// Scans the runtime never saw (sequence gaps).
    #[arg(long, default_value_t = LIMITS.max_scans_skipped)]
    max_scans_skipped: u64,
    /// Simulator steps that ran without a command.
    #[arg(long, default_value_t = LIMITS.max_missed_commands)]
    max_missed_commands: u64,
    /// Runtime: pin the control thread to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Runtime: SCHED_FIFO priority 1–99 for the control thread.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=99))]
    fifo_priority: Option<u8>,
    /// Runtime: mlockall.
    #[arg(long)]
    lock_memory: bool,
    /// The runtime's model.
    #[command(flatten)]
    model: ModelChoice,
    /// Runtime: warm-up run of the policy this many ms before each scan is due (default: the config's).
    #[arg(long)]
    prewarm_lead_ms: Option<f64>,
    /// Runtime: the route layer on or off (default: the config's route.enabled).
    #[command(flatten)]
    route: RouteChoice,
    /// Pin sim_bridge to this CPU.
    #[arg(long)]
    sim_cpu: Option<usize>,
    /// Run a CPU- and memory-heavy load pinned to this CPU for the whole soak.
    #[arg(long)]
    stress_cpu: Option<usize>,
    /// Working set of the load, MiB.
    #[arg(long, default_value_t = 64)]
    stress_mib: usize,
}

#[derive(Subcommand)]
enum Cmd {
    /// Real-time soak against sim_bridge: latency, lateness, overruns, RSS; pass/fail verdict.
    #[cfg(feature = "tools")]
    Soak(SoakArgs),
    /// Validate a config and the models it loads (metadata, checksums, shapes, trained flag),
    /// build the plans, and print what would run. Exit 0 when all is well, 1 otherwise.
    Check {
        /// Runtime config (default: config/runtime.toml beside the binary).
        #[arg(long)]
        config: Option<PathBuf>,
        #[command(flatten)]
        overrides: Overrides,
    },
    /// Replay an MCAP recording through the runtime offline and compare the commands bit for bit.
    Replay {
        recording: PathBuf,
        /// Runtime config (default: config/runtime.toml beside the binary).
        #[arg(long)]
        config: Option<PathBuf>,
        #[command(flatten)]
        overrides: Overrides,
    },
    /// Closed-loop evaluation in lockstep through sim_bridge and e2enav processes.
    #[cfg(feature = "tools")]
    Eval(EvalArgs),
    /// Run the controller: subscribe to scan, odom and goal, publish cmd_vel.
    Run {
        /// Runtime config (default: config/runtime.toml beside the binary).
        #[arg(long)]
        config: Option<PathBuf>,
        #[command(flatten)]
        overrides: Overrides,
    },
}

#[cfg(feature = "tools")]
fn eval(a: EvalArgs) -> Result<()> {
    let sim_bin = e2enav::tools::eval::sim_bridge_binary()?;
    let parallel = if a.parallel == 0 { std::thread::available_parallelism().map_or(1, |n| n.get() as u64) } else { a.parallel };
    let worlds = e2enav_msgs::worlds::expand(&a.worlds);
    // Every runtime of this evaluation reads one copy of the config taken now (paths made
    // absolute), so an edit to the original while the evaluation runs reaches none of them.
    let given = config_path(&a.config)?;
    let (snapshot, snapshot_cfg) = e2enav::ports::config::snapshot(&given).with_context(|| format!("--config {}", given.display()))?;
    // Learned policies drive with the route layer as the config says, unless a flag decides.
    let route = a.route.enabled(snapshot_cfg.route.enabled);
    // Refused before any process starts (each runtime would refuse it too).
    if let (Some(s), true) = (a.startup, a.policies.contains(&EvalPolicy::CnnLstm)) {
        let as_cnn_lstm = Config { policy: PolicyKind::CnnLstm, ..snapshot_cfg.clone() };
        if let Some(e) = as_cnn_lstm.startup_cnn_conflict(s) {
            anyhow::bail!("--startup {} with --config {}: {e}", s.name(), given.display());
        }
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating --out {}", a.out.display()))?;
    let config = a.out.join("runtime.toml");
    std::fs::write(&config, snapshot).with_context(|| format!("writing the config snapshot {}", config.display()))?;
    let mut jobs = Vec::new();
    if let Some(m) = a.route_map.as_deref().filter(|m| *m != "world") {
        // Refused here, before any process starts, with the file and field named.
        e2enav::ports::config::RouteMap::load(std::path::Path::new(m)).context("--route-map")?;
    }
    for world in &worlds {
        let route_map = match a.route_map.as_deref() {
            None => None,
            Some("world") => Some(e2enav::tools::eval::export_world_map(&sim_bin, a.worlds_dir.as_deref(), world, &a.out)?),
            Some(m) => Some(PathBuf::from(m)),
        };
        for &p in &a.policies {
            let settings: Vec<bool> = if p == EvalPolicy::Expert { vec![true] } else { a.guards.iter().map(|g| *g == GuardSetting::On).collect() };
            for guards in settings {
                jobs.push(EvalJob { policy: p, guards, world: world.clone(), worlds_dir: a.worlds_dir.clone(), episodes: a.episodes, seed: a.seed, config: config.clone(), startup: a.startup, head: a.head, model: a.model.clone(), out_dir: a.out.clone(), parallel, route, route_map: route_map.clone(), task: e2enav::tools::eval::TaskOptions { goal_radius: a.goal_radius, min_goal_distance: a.min_goal_distance, time_limit: a.time_limit, progress_window: a.progress_window, random_episodes: a.random_episodes, distinct_world_episodes: a.distinct_world_episodes, dagger: a.dagger_beta.zip(a.dagger_out.clone()).map(|(beta, dir)| e2enav::tools::eval::DaggerOptions { beta, dir, label_goal: a.dagger_label_goal }) } });
            }
        }
    }
    let bar = ProgressBar::new(jobs.len() as u64 * a.episodes);
    bar.set_style(ProgressStyle::with_template("{msg:<24} [{bar:40}] {pos}/{len} episodes, eta {eta}").expect("valid template").progress_chars("=> "));
    let started = |job: &e2enav::tools::eval::EvalJob| bar.set_message(format!("{} {}", job.policy.name(), job.world));
    let mut all = e2enav::tools::eval::run_jobs(&jobs, &sim_bin, &started, &|n| bar.inc(n)).map_err(|(i, e)| match jobs.get(i) {
        Some(job) => anyhow::Error::from(e).context(format!("evaluating {} on {}", job.policy.name(), job.world)),
        None => anyhow::Error::from(e),
    })?;
    bar.finish_and_clear();
    let per_world = all.len();
    if worlds.len() > 1 {
        // One merged row per (policy, guards) over all worlds.
        let mut cells: Vec<(String, bool)> = Vec::new();
        for m in &all {
            if !cells.contains(&(m.policy.clone(), m.guards)) {
                cells.push((m.policy.clone(), m.guards));
            }
        }
        for (p, g) in cells {
            let mine: Vec<&e2enav::tools::eval::Metrics> = all[..per_world].iter().filter(|m| m.policy == p && m.guards == g).collect();
            all.extend(e2enav::tools::eval::merge(&mine));
        }
    }
    e2enav::tools::eval::pair_with_expert(&mut all);
    println!("{}", e2enav::tools::eval::table_header());
    for m in &all {
        println!("{}", e2enav::tools::eval::table_row(m));
    }
    println!("\nguards off and on (the policy alone, and with the guards):\n{}", e2enav::tools::eval::guards_table(&all));
    println!("share of commands by status (from the simulator's trace):\n{}", e2enav::tools::eval::status_table(&all));
    // BARN-like worlds: the same by difficulty quintile (eval_report says which difficulty).
    let difficulty = e2enav::tools::eval_report::difficulties(&worlds, a.worlds_dir.as_deref())?;
    if !difficulty.is_empty() {
        let cells: Vec<&e2enav::tools::eval::Metrics> = all[..per_world].iter().collect();
        let rows = e2enav::tools::eval_report::by_quintile(&cells, &difficulty);
        println!("by difficulty quintile ({} of the worlds from BARN-like sets; metrics.csv's combined difficulty, 1 = easiest fifth of the set):\n{}", difficulty.len(), e2enav::tools::eval_report::quintile_table(&rows));
        for m in all.iter_mut().filter(|m| worlds.len() == 1 || m.world.starts_with("family(")) {
            m.by_difficulty = rows.iter().filter(|r| r.policy == m.policy && r.guards == m.guards).cloned().collect();
        }
    }
    let below: usize = all[..per_world].iter().map(|m| m.paths_below_reference).sum();
    if below > 0 {
        eprintln!("warning: {below} successful episodes drove less than their reference path (the SPL reference is not a lower bound there)");
    }
    // Plots and the learned-vs-expert command tables, per world.
    for world_arg in &worlds {
        let world = &e2enav::tools::eval::world_name(world_arg)?;
        let mine: Vec<&e2enav::tools::eval::Metrics> = all[..per_world].iter().filter(|m| &m.world == world).collect();
        let eps: Vec<String> = (0..a.episodes.min(6)).map(|e| e.to_string()).collect();
        let png = a.out.join(format!("trajectories_{world}.png"));
        let mut cmd = std::process::Command::new(&sim_bin);
        if let Some(d) = &a.worlds_dir {
            cmd.arg("--worlds-dir").arg(d);
        }
        cmd.args(["plot", "--world", world_arg, "--seed", &a.seed.to_string(), "--episodes", &eps.join(","), "--out"]).arg(&png);
        let mut last_learned = None;
        for m in &mine {
            let tag = format!("{}_{}_{world}", m.policy, if m.guards { "guarded" } else { "raw" });
            let label = if m.policy == "expert" { "expert".to_string() } else { format!("{} (guards {})", m.policy, if m.guards { "on" } else { "off" }) };
            cmd.arg("--trace").arg(format!("{label}={}", a.out.join(format!("{tag}.trace.jsonl")).display()));
            if m.policy != "expert" {
                last_learned = Some(tag);
            }
        }
        if let Some(tag) = &last_learned {
            // The last learned trace goes last, so `--commands` plots it against the expert.
            cmd.arg("--commands").arg(a.out.join(format!("commands_{world}.png")));
            let trace: Vec<e2enav::tools::eval::TraceStep> = e2enav_msgs::files::read_json_lines(&a.out.join(format!("{tag}.trace.jsonl")))?;
            let table = e2enav::tools::eval::command_table(tag, &trace, 0, 25);
            std::fs::write(a.out.join(format!("commands_{tag}.md")), &table)?;
            if worlds.len() == 1 {
                println!("\n{table}");
            }
        }
        let out = cmd.stdout(std::process::Stdio::null()).status().context("running sim_bridge plot")?;
        if out.success() {
            println!("plots: {}", png.display());
        } else {
            eprintln!("warning: plotting failed ({out})");
        }
    }
    // The route layer at work: one picture per learned (policy, guards, world), first episode.
    for job in jobs.iter().filter(|j| j.policy != EvalPolicy::Expert && (j.route || j.route_map.is_some())) {
        match e2enav::tools::eval::plot_route(&sim_bin, job) {
            Ok(png) if worlds.len() <= 6 => println!("route picture: {}", png.display()),
            Ok(_) => {}
            Err(e) => eprintln!("warning: route picture: {e}"),
        }
    }
    let json = a.json.clone().unwrap_or_else(|| a.out.join("eval.json"));
    std::fs::write(&json, serde_json::to_string_pretty(&all)?).with_context(|| format!("writing {}", json.display()))?;
    println!("per-episode rows and traces: {} (metrics: {})", a.out.display(), json.display());
    Ok(())
}

#[cfg(feature = "tools")]
fn soak(a: SoakArgs) -> Result<()> {
    let sim_bin = e2enav::tools::eval::sim_bridge_binary()?;
    let limits = e2enav::tools::soak::SoakLimits {
        max_overruns: a.max_overruns,
        max_scan_to_cmd_p99_us: a.max_scan_to_cmd_p99_us,
        max_wake_lateness_p99_us: a.max_wake_lateness_p99_us,
        max_compute_p99_us: a.max_compute_p99_us,
        max_rss_growth_kib: a.max_rss_growth_kib,
        max_collision_rate: a.max_collision_rate,
        min_success: a.min_success,
        max_scan_to_cmd_ms: a.max_scan_to_cmd_ms,
        max_late_commands: a.max_late_commands,
        max_scans_skipped: a.max_scans_skipped,
        max_missed_commands: a.max_missed_commands,
    };
    let bar = ProgressBar::new(a.duration.as_secs());
    bar.set_style(ProgressStyle::with_template("soak [{bar:40}] {pos}/{len} s").expect("valid template").progress_chars("=> "));
    let policy = match a.policy {
        PolicyKind::Cnn => "cnn",
        PolicyKind::CnnLstm => "cnn_lstm",
    };
    let mut runtime_args = Vec::new();
    if let Some(c) = a.cpu {
        runtime_args.extend(["--cpu".to_string(), c.to_string()]);
    }
    if let Some(p) = a.fifo_priority {
        runtime_args.extend(["--fifo-priority".to_string(), p.to_string()]);
    }
    if a.lock_memory {
        runtime_args.push("--lock-memory".into());
    }
    runtime_args.extend(utf8_args(a.model.runtime_args())?);
    if let Some(ms) = a.prewarm_lead_ms {
        runtime_args.extend(["--prewarm-lead-ms".to_string(), ms.to_string()]);
    }
    runtime_args.extend(utf8_args(a.route.runtime_args())?);
    let layout = e2enav::tools::soak::SoakLayout { runtime_args, sim_cpu: a.sim_cpu, stress_cpu: a.stress_cpu, stress_mib: a.stress_mib };
    let r = e2enav::tools::soak::soak(&sim_bin, &config_path(&a.config)?, &a.world, a.duration, &a.out, policy, limits, layout, &|n| bar.inc(n))?;
    bar.finish_and_clear();
    println!("soak {:.0} s, policy {}, {} episodes {:?}", r.duration_s, r.policy, r.episodes, r.outcomes);
    println!("runtime: e2enav run {}", r.layout.runtime_args.join(" "));
    print!("{}", r.telemetry.table());
    let first = r.rss_kib.first().map_or(0, |x| x.1);
    let max = r.rss_kib.iter().map(|x| x.1).max().unwrap_or(0);
    if let Some(c) = r.layout.stress_cpu {
        println!("load: {} MiB streamed on CPU {c}, {} passes", r.layout.stress_mib, r.stress_passes);
    }
    println!("ticks {} ({} scan-triggered), period overruns {}, late commands (> {} ms after the scan) {}, scans skipped {}, missed commands {}", r.telemetry.ticks, r.telemetry.scan_ticks, r.telemetry.overruns, r.limits.max_scan_to_cmd_ms, r.late_commands, r.telemetry.scans_skipped, r.missed_commands);
    println!("runtime RSS: first {first} KiB, max {max} KiB, growth after warm-up {} KiB ({} samples)", r.rss_growth_kib, r.rss_kib.len());
    let path = a.out.join("soak.json");
    std::fs::write(&path, serde_json::to_string_pretty(&r)?).with_context(|| format!("writing {}", path.display()))?;
    if r.pass {
        println!("verdict: PASS ({})", path.display());
        Ok(())
    } else {
        println!("verdict: FAIL: {}", r.failures.join("; "));
        anyhow::bail!("soak failed: {}", r.failures.join("; "))
    }
}

/// The runtime's arguments as text: soak.json records them, so a path that is not UTF-8 is
/// refused by name rather than replaced by a lossy copy that would name another file.
fn utf8_args(args: Vec<std::ffi::OsString>) -> Result<Vec<String>> {
    args.into_iter().map(|x| x.into_string().map_err(|x| anyhow::anyhow!("soak: the runtime argument {x:?} is not UTF-8 (soak.json records the arguments as text); use a UTF-8 path"))).collect()
}

fn run(cli: Cli) -> Result<()> {
    let Some(cmd) = cli.cmd else {
        // The main job on the bundled defaults.
        #[cfg(feature = "tools")]
        {
            #[derive(Parser)]
            struct Defaults {
                #[command(flatten)]
                a: EvalArgs,
            }
            return eval(Defaults::parse_from(["e2enav"]).a);
        }
        #[cfg(not(feature = "tools"))]
        anyhow::bail!("this build has no tools (built without the `tools` feature): run `e2enav run`, `check` or `replay`");
    };
    match cmd {
        #[cfg(feature = "tools")]
        Cmd::Eval(a) => eval(a)?,
        #[cfg(feature = "tools")]
        Cmd::Soak(a) => return soak(a),
        Cmd::Replay { recording, config, overrides } => {
            let cfg = overrides.apply(load_config(&config)?)?;
            let samples = e2enav::ports::record::read(&recording)?;
            let (policy, geometry) = e2enav::runtime::load_policy(&cfg)?;
            // The route layer (if on) plans inline here, as in a lockstep run.
            let inline = Config { clock: ClockKind::Lockstep, ..cfg.clone() };
            let mut c = e2enav::runtime::controller(&inline, policy, geometry)?;
            let r = e2enav::ports::record::replay(&samples, &mut c);
            println!("replayed {} ticks from {}: {} commands differ", r.ticks, recording.display(), r.mismatches);
            if let Some((tick, got, want)) = r.first_mismatch {
                println!("first difference at tick {tick}: replay {got:?}, recorded {want:?}");
            }
            anyhow::ensure!(r.mismatches == 0, "replay differs from the recording");
        }
        Cmd::Check { config, overrides } => {
            let path = config_path(&config)?;
            let cfg = overrides.apply(Config::load(&path)?)?;
            let report = e2enav::tools::check::check(&cfg).with_context(|| format!("checking {}", path.display()))?;
            print!("config {}\n{report}", path.display());
            println!("ok");
        }
        Cmd::Run { config, overrides } => {
            let cfg = overrides.apply(load_config(&config)?)?;
            let stop = Arc::new(AtomicBool::new(false));
            let flag = stop.clone();
            ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)).context("installing the SIGINT/SIGTERM handler")?;
            let summary = e2enav::runtime::run(&cfg, &stop)?;
            if cfg.print_summary {
                eprint!("{}", summary.table());
            }
            if let Some(p) = &cfg.telemetry_summary {
                std::fs::write(p, serde_json::to_string_pretty(&summary)?).with_context(|| format!("writing {}", p.display()))?;
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("e2enav: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    /// A model path that is not UTF-8 is refused, named, rather than passed on mangled.
    #[test]
    fn a_non_utf8_runtime_argument_is_refused_by_name() {
        use std::os::unix::ffi::OsStringExt;
        let bad = std::ffi::OsString::from_vec(b"models/cnn\xff.json".to_vec());
        let e = super::utf8_args(vec!["--cnn-lstm-model".into(), bad]).unwrap_err().to_string();
        assert!(e.contains("not UTF-8") && e.to_lowercase().contains("models/cnn\\xff.json"), "{e}");
        assert_eq!(super::utf8_args(vec!["--route".into(), "m.json".into()]).unwrap(), ["--route", "m.json"]);
    }
}
