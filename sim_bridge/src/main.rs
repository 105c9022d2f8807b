//! `sim_bridge`: headless TurtleBot3 simulator process (see `sim_bridge --help`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use sim_bridge::barn_like::{self, Choice, Rule};
use sim_bridge::collect::{collect, evaluate_expert, summarize};
use sim_bridge::dataset::{FLAG_HARD_EPISODE, FLAG_HARD_TURN, FLAG_NEAR_OBSTACLE, FLAG_STARTUP};
use sim_bridge::lidar::NoReturn;
use sim_bridge::server::{serve, ClockMode, Controller, ServeConfig};
use sim_bridge::sim::{Sim, SimConfig};
use sim_bridge::collect::split_seed;
use sim_bridge::world::{default_world_dir, load_world, TRAIN_WORLDS, TUNE_WORLDS};

#[derive(Parser)]
#[command(name = "sim_bridge", version, about = "Headless TurtleBot3-burger simulator, DWA + A* expert and data collector, over iceoryx2")]
struct Cli {
    /// Directory with the world files.
    #[arg(long, global = true)]
    worlds_dir: Option<PathBuf>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Args, Clone)]
struct SimArgs {
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Lidar range noise σ (m).
    #[arg(long, default_value_t = 0.01)]
    noise: f64,
    /// What a beam with no return reports.
    #[arg(long, value_enum, default_value_t = NoReturn::Inf)]
    no_return: NoReturn,
    /// Goals lie inside this circle around the start (m; up to 20).
    #[arg(long, default_value_t = 3.0)]
    goal_radius: f64,
    /// Goals lie at least this far from the start (m; below --goal-radius).
    #[arg(long, default_value_t = 0.6)]
    min_goal_distance: f64,
    /// Episode time limit (s of simulated time; default: the world's `time_limit_s`, else 60).
    #[arg(long)]
    time_limit: Option<f64>,
    /// No-progress ending: less than 0.3 m moved in this window (s) ends the episode; 0 = none,
    /// only success, collision or the time limit (BARN's protocol). Default: the world's
    /// `progress_window_s`, else 10.
    #[arg(long)]
    progress_window: Option<f64>,
    /// Random starts and goals even in worlds that list `[[task]]`s.
    #[arg(long)]
    random_episodes: bool,
    /// Mix each world's name into its episode seeds, so generated worlds of one size (BARN-like)
    /// draw their own random starts and goals instead of the same ones.
    #[arg(long)]
    distinct_world_episodes: bool,
    /// Share of hard episodes: start near an obstacle facing it, goal behind.
    #[arg(long, default_value_t = 0.0)]
    hard_share: f64,
}

impl SimArgs {
    fn config(&self) -> Result<SimConfig> {
        if !(self.noise >= 0.0 && self.noise < 0.5) {
            bail!("--noise must be in [0, 0.5) m, got {}", self.noise);
        }
        if !(self.goal_radius > 0.7 && self.goal_radius <= 20.0) {
            bail!("--goal-radius must be in (0.7, 20] m, got {}", self.goal_radius);
        }
        if !(0.0..=1.0).contains(&self.hard_share) {
            bail!("--hard-share must be in [0, 1], got {}", self.hard_share);
        }
        if !(self.min_goal_distance >= 0.0 && self.min_goal_distance < self.goal_radius) {
            bail!("--min-goal-distance must be in [0, --goal-radius) = [0, {}) m, got {}", self.goal_radius, self.min_goal_distance);
        }
        if let Some(t) = self.time_limit {
            if t.is_nan() || t <= 1.0 {
                bail!("--time-limit must be > 1 s, got {t}");
            }
        }
        if let Some(t) = self.progress_window {
            if !(t == 0.0 || (t.is_finite() && t > 1.0)) {
                bail!("--progress-window must be 0 (no no-progress ending) or > 1 s, got {t}");
            }
        }
        let mut c = SimConfig { seed: self.seed, ..Default::default() };
        c.lidar.noise_std = self.noise;
        c.lidar.no_return = self.no_return;
        c.episode.goal_radius = self.goal_radius;
        c.episode.min_goal_distance = self.min_goal_distance;
        if let Some(t) = self.time_limit {
            c.episode.time_limit_s = t;
            c.episode.world_time_limit = false;
        }
        if let Some(t) = self.progress_window {
            c.episode.progress_window_s = t;
            c.episode.world_progress_window = false;
        }
        c.episode.hard_share = self.hard_share;
        c.episode.use_tasks = !self.random_episodes;
        c.episode.world_salted = self.distinct_world_episodes;
        Ok(c)
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Run as the runtime's peer over iceoryx2 (scan, odom, goal out; cmd_vel in).
    Serve {
        #[arg(long, default_value = "eval2")]
        world: String,
        #[arg(long, default_value = e2enav_msgs::wire::DEFAULT_NAMESPACE)]
        namespace: String,
        #[arg(long, value_enum, default_value_t = ClockMode::Lockstep)]
        clock: ClockMode,
        #[arg(long, value_enum, default_value_t = Controller::External)]
        controller: Controller,
        /// Episodes to run (default: until stopped).
        #[arg(long)]
        episodes: Option<u64>,
        #[arg(long, default_value_t = 0)]
        first_episode: u64,
        /// Stop after this many seconds of wall time.
        #[arg(long)]
        duration_s: Option<f64>,
        /// Lockstep: seconds to wait for each command before stepping without it.
        #[arg(long, default_value_t = 2.0)]
        lockstep_timeout_s: f64,
        /// Lockstep: seconds to wait for the first command.
        #[arg(long, default_value_t = 60.0)]
        startup_timeout_s: f64,
        /// Append one JSON line per finished episode to this file.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Append one JSON line per step (pose, applied command, the expert's command there).
        #[arg(long)]
        trace: Option<PathBuf>,
        /// In the trace, compute the expert's command on every step of only the first K
        /// episodes (default: all; it costs most of the sim's time) …
        #[arg(long, value_name = "K")]
        trace_expert_episodes: Option<u64>,
        /// … and on the first S steps of every episode.
        #[arg(long, value_name = "S", default_value_t = 0)]
        trace_expert_steps: u64,
        /// DAgger rollout: write every visited state, labelled with the expert's command, as a
        /// dataset split into DIR (the `collect` format) …
        #[arg(long, value_name = "DIR")]
        dagger_out: Option<PathBuf>,
        /// … executing the expert's command with this probability β (else the peer's).
        #[arg(long, value_name = "BETA", default_value_t = 0.0, requires = "dagger_out")]
        dagger_beta: f64,
        /// … seed of the β draws (one stream per episode).
        #[arg(long, default_value_t = 0, requires = "dagger_out")]
        dagger_seed: u64,
        /// … value written to `world.npy`.
        #[arg(long, default_value_t = 0, requires = "dagger_out")]
        dagger_world_id: u8,
        /// … episode ids are this plus the episode index.
        #[arg(long, default_value_t = 0, requires = "dagger_out")]
        dagger_episode_base: i32,
        /// … labels toward this goal: `real`, the episode's; `policy`, the one the runtime fed its
        /// policy on that step (`<ns>/policy_goal`, the route layer's subgoal), also written as
        /// the frame's goal input. [possible values: real, policy]
        #[arg(long, default_value_t = sim_bridge::server::LabelGoal::Real, requires = "dagger_out")]
        dagger_label_goal: sim_bridge::server::LabelGoal,
        #[command(flatten)]
        sim: SimArgs,
    },
    /// Record expert demonstrations into NPY (+ the thesis's CSV layout).
    Collect {
        /// Output root; splits go to ROOT/train, ROOT/eval1, ROOT/eval2 (train and the two tune
        /// worlds; the test family `test_*` is never collected).
        #[arg(long, default_value = "data/default")]
        out: PathBuf,
        /// Worlds for the train split (names, world files, the roles `train` and `train_narrow`):
        /// default the train role's 8. A world whose role is tune or test is refused (a BARN-like
        /// world's role comes from its seed).
        #[arg(long, value_delimiter = ',')]
        worlds: Vec<String>,
        /// Training frames in total (split evenly over the 8 training worlds).
        #[arg(long, default_value_t = 250_000)]
        frames: usize,
        /// Frames for each of eval1 and eval2.
        #[arg(long, default_value_t = 25_000)]
        eval_frames: usize,
        /// Skip the CSV files.
        #[arg(long)]
        no_csv: bool,
        #[arg(long, default_value_t = 0)]
        threads: usize,
        #[command(flatten)]
        sim: SimArgs,
    },
    /// Evaluate the expert in closed loop (no IPC) on worlds (names, world files or roles).
    #[command(alias = "eval-expert")]
    ExpertEval {
        #[arg(long, value_delimiter = ',', default_value = "eval1,eval2")]
        worlds: Vec<String>,
        #[arg(long, default_value_t = 500)]
        episodes: u64,
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, default_value_t = 0)]
        threads: usize,
        #[command(flatten)]
        sim: SimArgs,
    },
    /// Plot evaluation traces: trajectories on the map, and commands vs the expert's.
    Plot {
        #[arg(long, default_value = "eval2")]
        world: String,
        /// Episodes to draw (one panel each).
        #[arg(long, value_delimiter = ',', default_value = "0,1,2,3,4,5")]
        episodes: Vec<u64>,
        /// LABEL=FILE trace (from `serve --trace`); repeat for several policies.
        #[arg(long = "trace")]
        traces: Vec<String>,
        #[arg(long, default_value = "trajectories.png")]
        out: PathBuf,
        /// Also plot the commands of the LAST trace against the expert's into this file.
        #[arg(long)]
        commands: Option<PathBuf>,
        #[command(flatten)]
        sim: SimArgs,
    },
    /// Picture the route layer on one episode: the world and the prior map, the plans, the
    /// subgoals fed to the policy and the driven path (from `e2enav run --telemetry --plans`
    /// and `serve --report --trace`).
    PlotRoute {
        #[arg(long)]
        world: String,
        #[arg(long, default_value_t = 0)]
        episode: u64,
        /// Episode reports (`serve --report`): the goal and the outcome.
        #[arg(long)]
        report: PathBuf,
        /// Trace (`serve --trace`): the driven path.
        #[arg(long)]
        trace: PathBuf,
        /// The runtime's telemetry (`run --telemetry`): the subgoals.
        #[arg(long)]
        telemetry: PathBuf,
        /// The runtime's plans (`run --plans`).
        #[arg(long)]
        plans: PathBuf,
        /// The prior map the route layer planned on, if any.
        #[arg(long)]
        map: Option<PathBuf>,
        #[arg(long, default_value = "policy")]
        label: String,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        sim: SimArgs,
    },
    /// List the worlds and their character.
    Worlds,
    /// Write a world's static geometry rasterised as a ROS map_server map (YAML + PGM): the
    /// route layer's prior map in simulation (`[route] map`, `e2enav eval --route-map`).
    ExportMap {
        #[arg(long)]
        world: String,
        /// The YAML to write; the PGM goes beside it with the same stem.
        #[arg(long)]
        out: PathBuf,
        /// Cell size (m).
        #[arg(long, default_value_t = 0.05)]
        resolution: f64,
    },
    /// Generate BARN-like worlds (Perille et al. 2020) scaled to the burger: world files with
    /// one 10 m task each, metrics.csv (BARN's difficulty metrics) and a README.md. Seeds
    /// 1000-1999 make tune sets, 2000-2999 test sets.
    BarnLike {
        #[arg(long, default_value_t = 300)]
        count: usize,
        #[arg(long)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
        /// Initial fill per world: a range `LO..HI` (uniform) or a list `A,B,C`.
        #[arg(long, default_value = "0.15..0.3")]
        fill: String,
        /// Smoothing iterations per world: a range `LO..HI` (inclusive) or a list.
        #[arg(long, default_value = "2..4")]
        smooth_iterations: String,
        /// The automaton's rule: `barn` (occupied with ≥ 5 of 8 neighbours, free with ≤ 1) or
        /// `cave` (the 4-5 rule: free with ≤ 3).
        #[arg(long, value_enum, default_value_t = Rule::Barn)]
        rule: Rule,
        /// Candidates per world before giving up on its fill and smoothing.
        #[arg(long, default_value_t = 20_000)]
        max_attempts: u32,
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
}

fn threads(n: usize) -> usize {
    if n > 0 {
        n
    } else {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    }
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let b = ProgressBar::new(len);
    b.set_style(ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} {per_sec} eta {eta}").expect("valid template").progress_chars("=> "));
    b.set_message(what.to_string());
    b
}

fn run(cli: Cli) -> Result<()> {
    let dir = match cli.worlds_dir {
        Some(d) => d,
        None => default_world_dir()?,
    };
    match cli.cmd {
        Cmd::BarnLike { count, seed, out, fill, smooth_iterations, rule, max_attempts, threads: t } => {
            let params = barn_like::Params {
                count,
                seed,
                fill: Choice::parse(&fill).map_err(|e| anyhow::anyhow!("--fill: {e}"))?,
                smoothing: Choice::parse(&smooth_iterations).map_err(|e| anyhow::anyhow!("--smooth-iterations: {e}"))?,
                rule,
                max_attempts,
                threads: threads(t),
            };
            if barn_like::seed_role(seed).starts_with("other") {
                eprintln!("sim_bridge: warning: seed {seed} is {}", barn_like::seed_role(seed));
            }
            let t0 = Instant::now();
            let set = barn_like::generate(&params)?;
            set.write(&out)?;
            print!("{}", set.summary());
            println!("wrote {} worlds, metrics.csv and README.md to {} in {:.1} s", set.worlds.len(), out.display(), t0.elapsed().as_secs_f64());
        }
        Cmd::ExportMap { world, out, resolution } => {
            if !(resolution.is_finite() && (0.005..=1.0).contains(&resolution)) {
                bail!("--resolution must be in [0.005, 1] m, got {resolution}");
            }
            let spec = load_world(&world, &dir)?;
            let map = spec.export_map(resolution);
            map.write(&out)?;
            println!("wrote {} ({} × {} cells of {resolution} m, {} occupied)", out.display(), map.width, map.height, map.occupied.iter().filter(|&&o| o).count());
        }
        Cmd::PlotRoute { world, episode, report, trace, telemetry, plans, map, label, out, sim } => {
            use e2enav_msgs::files::{read_json_lines, EpisodeReport, PlanLine, SubgoalLine};
            let spec = load_world(&world, &dir)?;
            let reports: Vec<EpisodeReport> = read_json_lines(&report)?;
            let row = reports.iter().find(|r| r.episode == episode).with_context(|| format!("{}: no report of episode {episode}", report.display()))?;
            let steps: Vec<sim_bridge::server::TraceStep> = read_json_lines(&trace)?;
            // `serve` gives episode k the goal id k + 1.
            let subgoals: Vec<SubgoalLine> = read_json_lines::<SubgoalLine>(&telemetry)?.into_iter().filter(|s| s.goal_id == episode + 1 && s.source != "none").collect();
            let plans: Vec<PlanLine> = read_json_lines::<PlanLine>(&plans)?.into_iter().filter(|p| p.goal_id == episode + 1).collect();
            let prior = map.as_deref().map(sim_bridge::world::OccupancyGrid::load).transpose()?;
            let ep = sim_bridge::plot::RouteEpisode { label: &label, episode, outcome: &row.outcome, goal: row.goal, trace: &steps, subgoals: &subgoals, plans: &plans, prior: prior.as_ref() };
            sim_bridge::plot::route(&spec, sim.config()?, &ep, &out)?;
            println!("wrote {} ({} plans, {} subgoal ticks)", out.display(), plans.len(), subgoals.len());
        }
        Cmd::Worlds => {
            for entry in std::fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))? {
                let p = entry?.path();
                if p.extension().is_some_and(|e| e == "toml") {
                    let w = sim_bridge::world::WorldSpec::load(&p)?;
                    println!("{:<14} {}", w.name, w.description);
                }
            }
        }
        Cmd::Plot { world, episodes, traces, out, commands, sim } => {
            let spec = load_world(&world, &dir)?;
            let mut loaded = Vec::new();
            for t in &traces {
                let (label, file) = t.split_once('=').with_context(|| format!("--trace expects LABEL=FILE, got {t:?}"))?;
                let steps: Vec<sim_bridge::server::TraceStep> = e2enav_msgs::files::read_json_lines(std::path::Path::new(file))?;
                loaded.push((label.to_string(), steps));
            }
            sim_bridge::plot::trajectories(&spec, sim.config()?, &episodes, &loaded, &out)?;
            println!("wrote {}", out.display());
            if let (Some(c), Some((label, steps))) = (commands, loaded.last()) {
                sim_bridge::plot::commands(label, steps, episodes.first().copied().unwrap_or(0), &c)?;
                println!("wrote {}", c.display());
            }
        }
        Cmd::Serve { world, namespace, clock, controller, episodes, first_episode, duration_s, lockstep_timeout_s, startup_timeout_s, report, trace, trace_expert_episodes, trace_expert_steps, dagger_out, dagger_beta, dagger_seed, dagger_world_id, dagger_episode_base, dagger_label_goal, sim } => {
            if !(0.0..=1.0).contains(&dagger_beta) {
                anyhow::bail!("--dagger-beta {dagger_beta}: expected a probability in [0, 1]");
            }
            let dagger = dagger_out.map(|out| sim_bridge::server::DaggerConfig { beta: dagger_beta, seed: dagger_seed, out, world_id: dagger_world_id, episode_base: dagger_episode_base, label_goal: dagger_label_goal });
            let spec = load_world(&world, &dir)?;
            let mut s = Sim::new(spec, sim.config()?);
            let stop = Arc::new(AtomicBool::new(false));
            let flag = stop.clone();
            ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)).context("installing the SIGINT/SIGTERM handler")?;
            let cfg = ServeConfig {
                namespace,
                clock,
                controller,
                episodes,
                first_episode,
                duration: duration_s.map(Duration::from_secs_f64),
                lockstep_timeout: Duration::from_secs_f64(lockstep_timeout_s),
                startup_timeout: Duration::from_secs_f64(startup_timeout_s),
                report,
                trace,
                trace_expert_episodes,
                trace_expert_steps,
                dagger,
            };
            let t0 = Instant::now();
            let reports = serve(&mut s, &cfg, &stop)?;
            let steps: u64 = reports.iter().map(|r| r.steps).sum();
            let sum = summarize(&reports);
            eprintln!(
                "sim_bridge: {} episodes, {} steps in {:.1} s wall ({:.0} steps/s, {:.0}× real time); success {:.3} collision {:.3} timeout {:.3}",
                reports.len(),
                steps,
                t0.elapsed().as_secs_f64(),
                steps as f64 / t0.elapsed().as_secs_f64(),
                steps as f64 * 0.2 / t0.elapsed().as_secs_f64(),
                sum.success_rate,
                sum.collision_rate,
                sum.timeout_rate
            );
        }
        Cmd::Collect { out, worlds, frames, eval_frames, no_csv, threads: t, sim } => {
            let cfg = sim.config()?;
            let t = threads(t);
            let names: Vec<String> = if worlds.is_empty() { TRAIN_WORLDS.iter().map(|w| w.to_string()).collect() } else { e2enav_msgs::worlds::expand(&worlds) };
            let train: Vec<_> = names.iter().map(|w| load_world(w, &dir)).collect::<Result<_, _>>()?;
            if let Some(w) = train.iter().find(|w| matches!(e2enav_msgs::worlds::role(&w.name), Some("tune" | "test"))) {
                anyhow::bail!("--worlds: {} is a {} world; demonstrations come from train worlds only", w.name, e2enav_msgs::worlds::role(&w.name).unwrap_or("?"));
            }
            if train.len() > 255 {
                anyhow::bail!("--worlds: {} worlds, at most 255 fit world.npy's u8 ids", train.len());
            }
            let per_train_world = frames.div_ceil(train.len());
            let mut splits: Vec<(&str, Vec<sim_bridge::world::WorldSpec>, usize)> = vec![("train", train, per_train_world)];
            if eval_frames > 0 {
                for w in TUNE_WORLDS {
                    splits.push((w, vec![load_world(w, &dir)?], eval_frames));
                }
            }
            let mut summary = serde_json::Map::new();
            for (split, worlds, per_world) in splits {
                if per_world == 0 {
                    continue;
                }
                let t0 = Instant::now();
                let b = bar((per_world * worlds.len()) as u64, split);
                let ids: Vec<u8> = (0..worlds.len() as u8).collect();
                // Each split its own random stream, so eval episodes are not train episodes replayed.
                let split_cfg = SimConfig { seed: split_seed(cfg.seed, split), ..cfg };
                let (f, reports) = collect(&worlds, &ids, per_world, split_cfg, t, &b)?;
                b.finish_and_clear();
                let collect_s = t0.elapsed().as_secs_f64();
                let d = out.join(split);
                f.write(&d, !no_csv)?;
                let s = summarize(&reports);
                let names: Vec<&str> = worlds.iter().map(|w| w.name.as_str()).collect();
                let meta = serde_json::json!({
                    "worlds": names,
                    "frames": f.len(),
                    "episodes": reports.len(),
                    "seed": split_cfg.seed,
                    "hard_share_setting": split_cfg.episode.hard_share,
                    "lidar": {"beams": 360, "angle_min": cfg.lidar.angle_min, "angle_increment": cfg.lidar.angle_increment, "range_min": cfg.lidar.range_min, "range_max": cfg.lidar.range_max, "noise_std": cfg.lidar.noise_std},
                    "shares": {"hard_turn": f.share(FLAG_HARD_TURN), "startup": f.share(FLAG_STARTUP), "near_obstacle": f.share(FLAG_NEAR_OBSTACLE), "hard_episode": f.share(FLAG_HARD_EPISODE),
                               "hard_turn_near_obstacle": f.flags.iter().filter(|x| **x & (FLAG_HARD_TURN | FLAG_NEAR_OBSTACLE) == (FLAG_HARD_TURN | FLAG_NEAR_OBSTACLE)).count() as f64 / f.len().max(1) as f64},
                    "expert": s,
                    "collect_seconds": collect_s,
                    "frames_per_second": f.len() as f64 / collect_s,
                });
                std::fs::write(d.join("meta.json"), serde_json::to_string_pretty(&meta)?).with_context(|| format!("writing {}", d.join("meta.json").display()))?;
                println!(
                    "{split:<6} {:>7} frames {:>5} episodes in {collect_s:.1} s ({:.0} frames/s); hard-turn {:.3} start-up {:.3} near-obstacle {:.3}; expert success {:.3} collision {:.3}",
                    f.len(),
                    reports.len(),
                    f.len() as f64 / collect_s,
                    f.share(FLAG_HARD_TURN),
                    f.share(FLAG_STARTUP),
                    f.share(FLAG_NEAR_OBSTACLE),
                    s.success_rate,
                    s.collision_rate
                );
                summary.insert(split.to_string(), meta);
            }
            std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
        }
        Cmd::ExpertEval { worlds, episodes, json, threads: t, sim } => {
            let cfg = sim.config()?;
            let mut all = serde_json::Map::new();
            let mut all_reports = Vec::new();
            let worlds = e2enav_msgs::worlds::expand(&worlds);
            println!("{:<14} {:>8} {:>8} {:>9} {:>8} {:>8} {:>9} {:>7} {:>8}", "world", "episodes", "success", "collision", "timeout", "no_prog", "time_s", "spl", "steps/s");
            for w in &worlds {
                let spec = load_world(w, &dir)?;
                let b = bar(episodes, w);
                let t0 = Instant::now();
                let reports = evaluate_expert(&spec, episodes, cfg, threads(t), &b)?;
                b.finish_and_clear();
                let secs = t0.elapsed().as_secs_f64();
                let steps: u64 = reports.iter().map(|r| r.steps).sum();
                let s = summarize(&reports);
                println!(
                    "{:<14} {:>8} {:>8.3} {:>9.3} {:>8.3} {:>8.3} {:>9.2} {:>7.3} {:>8.0}",
                    spec.name, s.episodes, s.success_rate, s.collision_rate, s.timeout_rate, s.no_progress_rate, s.mean_time_to_goal_s, s.spl, steps as f64 / secs
                );
                for r in reports.iter().filter(|r| r.outcome != "success").take(5) {
                    eprintln!("  {} episode {} ({}) hard={} start {:?} goal {:?} final {:?}", spec.name, r.episode, r.outcome, r.hard, r.start, r.goal, r.final_pose);
                }
                all_reports.extend(reports.iter().cloned());
                all.insert(w.clone(), serde_json::json!({"summary": s, "seed": cfg.seed, "wall_seconds": secs, "steps": steps, "episodes": reports}));
            }
            if worlds.len() > 1 {
                let s = summarize(&all_reports);
                println!(
                    "{:<14} {:>8} {:>8.3} {:>9.3} {:>8.3} {:>8.3} {:>9.2} {:>7.3}",
                    format!("all({})", worlds.len()), s.episodes, s.success_rate, s.collision_rate, s.timeout_rate, s.no_progress_rate, s.mean_time_to_goal_s, s.spl
                );
            }
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&all)?).with_context(|| format!("writing {}", p.display()))?;
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sim_bridge: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
