//! `e2enav`: deploy learned navigation policies (see `e2enav --help`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use e2enav::config::{ClockKind, Config, PolicyKind, Trigger};
use e2enav::policy::StartupStrategy;

#[derive(Parser)]
#[command(name = "e2enav", version, about = "Real-time runtime for learned end-to-end lidar navigation policies (CNN, CNN-LSTM on tract) over iceoryx2")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// Overrides of the config file, for experiments.
#[derive(clap::Args, Clone, Default)]
struct Overrides {
    #[arg(long)]
    namespace: Option<String>,
    #[arg(long, value_enum)]
    policy: Option<PolicyKind>,
    #[arg(long, value_enum)]
    clock: Option<ClockKind>,
    #[arg(long, value_enum)]
    trigger: Option<Trigger>,
    #[arg(long, value_enum)]
    startup: Option<StartupStrategy>,
    /// Switch the goal and collision guards off (limits and NaN checks stay).
    #[arg(long)]
    no_guards: bool,
    /// JSON-lines telemetry, one record per tick.
    #[arg(long)]
    telemetry: Option<PathBuf>,
    /// Summary JSON written at exit.
    #[arg(long)]
    summary: Option<PathBuf>,
}

impl Overrides {
    fn apply(&self, mut c: Config) -> Config {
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
        if self.no_guards {
            c.guards.enabled = false;
        }
        if self.telemetry.is_some() {
            c.telemetry_records = self.telemetry.clone();
        }
        if self.summary.is_some() {
            c.telemetry_summary = self.summary.clone();
        }
        c
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the controller: subscribe to scan, odom and goal, publish cmd_vel.
    Run {
        #[arg(long, default_value = "config/runtime.toml")]
        config: PathBuf,
        #[command(flatten)]
        overrides: Overrides,
    },
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Run { config, overrides } => {
            let cfg = overrides.apply(Config::load(&config)?);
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
