//! `e2enav-ros2`: the ROS 2 bridge. `robot --config <toml>` runs robot mode, `sim` sim mode; `check` validates a
//! config and prints what it would do.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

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
        Cmd::Sim { config, namespace } => {
            let cfg = load(&config, namespace)?;
            let stop = stop_flag()?;
            e2enav_ros2::sim_mode::run(&cfg, &stop)?;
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
