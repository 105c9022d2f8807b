//! `e2enav-ros2`: the ROS 2 bridge. `robot --config <toml>` runs robot mode, `sim` sim mode,
//! `record-demo` records demonstrations; `check` validates a config and prints what it would do.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use clap::{Parser, Subcommand};

use e2enav_ros2::config::{CmdVelKind, Config};

#[derive(Parser)]
#[command(name = "e2enav-ros2", version, about = "ROS 2 ⇄ e2enav runtime bridge over DDS (pure Rust, no ROS installation); ROS_DOMAIN_ID from the environment")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Robot mode: a ROS 2 robot (scan, odom, goal_pose, tf) ⇄ the runtime (iceoryx2).
    Robot {
        /// Bridge configuration (e.g. config/ros2_bridge.toml).
        #[arg(long)]
        config: PathBuf,
        /// Override the config's iceoryx2 namespace (the runtime's `--namespace`).
        #[arg(long)]
        namespace: Option<String>,
    },
    /// Sim mode: the simulator (`sim_bridge serve`, iceoryx2) ⇄ ROS 2: scan, odom, tf and the
    /// goal out, cmd_vel in (watch it in RViz, or run the loop over ROS 2 to a robot-mode bridge).
    Sim {
        /// Bridge configuration (the same file as robot mode's; each topic's direction reverses).
        #[arg(long)]
        config: PathBuf,
        /// Override the config's iceoryx2 namespace (the simulator's `--namespace`).
        #[arg(long)]
        namespace: Option<String>,
        /// The simulator's expert drives (`sim_bridge serve --controller expert`): its commands
        /// go out on cmd_vel instead of coming in (for `record-demo`, or to watch the expert).
        #[arg(long)]
        expert_drives: bool,
    },
    /// Record demonstrations from live ROS 2 streams (scan, odom, goal, tf, and the cmd_vel of
    /// whatever drives the robot) into the dataset format training reads: one frame per scan at
    /// 5 Hz, labelled with the command in force for it. Written at the end (SIGINT/SIGTERM,
    /// --duration-s or --idle-exit-s).
    RecordDemo {
        /// Bridge configuration: topic names, QoS, frames and the lidar mount come from it.
        #[arg(long)]
        config: PathBuf,
        /// The split directory to write (e.g. data/recorded/train).
        #[arg(long)]
        out: PathBuf,
        /// Leave out the thesis's CSV files (targets.csv, commands.csv, lidar.csv).
        #[arg(long)]
        no_csv: bool,
        /// Stop after this many seconds.
        #[arg(long)]
        duration_s: Option<f64>,
        /// Stop once no scan has come for this many seconds (after the first one).
        #[arg(long)]
        idle_exit_s: Option<f64>,
        /// Frame rate (Hz): the models' 5 Hz; a faster lidar is decimated to it.
        #[arg(long, default_value_t = 5.0)]
        frame_rate_hz: f64,
        /// A command older than this (s) at the middle of a scan's period does not label it.
        #[arg(long, default_value_t = 0.5)]
        max_command_age_s: f64,
        /// Odometry further than this (s) from a scan's stamp does not place it.
        #[arg(long, default_value_t = 0.1)]
        max_odom_skew_s: f64,
        /// The recording's world name in meta.json.
        #[arg(long, default_value = "recorded")]
        world_name: String,
        /// Value stored in world.npy.
        #[arg(long, default_value_t = 0)]
        world_id: u8,
        /// The first episode id in episode.npy.
        #[arg(long, default_value_t = 0)]
        episode_base: i32,
    },
    /// Validate a configuration and print the topics it would use.
    Check {
        #[arg(long)]
        config: PathBuf,
    },
}

fn load(path: &Path, namespace: Option<String>) -> anyhow::Result<Config> {
    let mut cfg = Config::load(path)?;
    if let Some(ns) = namespace {
        cfg.namespace = ns;
    }
    Ok(cfg)
}

/// Set on SIGINT / SIGTERM.
fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Relaxed)).context("cannot install the SIGINT/SIGTERM handler")?;
    Ok(stop)
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Cmd::Robot { config, namespace } => {
            let cfg = load(&config, namespace)?;
            let stop = stop_flag()?;
            e2enav_ros2::bridge::run(&cfg, &stop)?;
            Ok(())
        }
        Cmd::Sim { config, namespace, expert_drives } => {
            let cfg = load(&config, namespace)?;
            let stop = stop_flag()?;
            let flow = if expert_drives { e2enav_ros2::sim_mode::CommandFlow::Out } else { e2enav_ros2::sim_mode::CommandFlow::In };
            e2enav_ros2::sim_mode::run(&cfg, flow, &stop)?;
            Ok(())
        }
        Cmd::RecordDemo { config, out, no_csv, duration_s, idle_exit_s, frame_rate_hz, max_command_age_s, max_odom_skew_s, world_name, world_id, episode_base } => {
            let cfg = load(&config, None)?;
            let secs = |name: &str, v: f64| -> anyhow::Result<Duration> {
                anyhow::ensure!(v.is_finite() && v > 0.0, "--{name} {v}: expected a positive number of seconds");
                Ok(Duration::from_secs_f64(v))
            };
            anyhow::ensure!(frame_rate_hz.is_finite() && (0.5..=50.0).contains(&frame_rate_hz), "--frame-rate-hz {frame_rate_hz}: expected 0.5 to 50 Hz (the models run at 5)");
            let recorder = e2enav_ros2::record::RecorderConfig {
                period_ns: (1e9 / frame_rate_hz).round() as u64,
                max_command_age_ns: secs("max-command-age-s", max_command_age_s)?.as_nanos() as u64,
                max_odom_skew_ns: secs("max-odom-skew-s", max_odom_skew_s)?.as_nanos() as u64,
                world_id,
                episode_base,
                ..Default::default()
            };
            let opts = e2enav_ros2::record_mode::RecordOptions {
                out,
                csv: !no_csv,
                duration: duration_s.map(|v| secs("duration-s", v)).transpose()?,
                idle_exit: idle_exit_s.map(|v| secs("idle-exit-s", v)).transpose()?,
                world_name,
                recorder,
            };
            let stop = stop_flag()?;
            let stats = e2enav_ros2::record_mode::run(&cfg, &opts, &stop)?;
            println!("{}", serde_json::to_string(&stats).expect("stats serialise"));
            eprintln!("e2enav-ros2: wrote {} frames in {} episodes to {}", stats.frames, stats.episodes, opts.out.display());
            Ok(())
        }
        Cmd::Check { config } => {
            let cfg = load(&config, None)?;
            let domain = e2enav_ros2::bridge::domain_id_from_env()?;
            println!("{}: valid", config.display());
            println!("ROS domain {domain} (ROS_DOMAIN_ID), node {}/{}, runtime namespace {:?}", cfg.ros_namespace.trim_end_matches('/'), cfg.node_name, cfg.namespace);
            for (what, t) in [("in ", &cfg.scan), ("in ", &cfg.odom), ("in ", &cfg.goal), ("in ", &cfg.tf), ("in ", &cfg.tf_static), ("out", &cfg.cmd_vel), ("out", &cfg.diagnostics)] {
                println!("  {what} {:<14} {:<11} depth {}", t.name, t.reliability.name(), t.depth);
            }
            let kind = match cfg.cmd_vel_kind {
                CmdVelKind::Twist => "geometry_msgs/msg/Twist (Humble)",
                CmdVelKind::TwistStamped => "geometry_msgs/msg/TwistStamped (Jazzy and later)",
            };
            println!("cmd_vel as {kind}; goals in {:?} or {:?}; lidar mount yaw {} rad at ({}, {}) m", cfg.odom_frame, cfg.map_frame, cfg.mount.yaw, cfg.mount.x, cfg.mount.y);
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("e2enav-ros2: error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::FAILURE
        }
    }
}
