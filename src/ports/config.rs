//! Runtime configuration: raw TOML (serde, unknown keys refused) → validated [`Config`] with
//! units and ranges checked. Relative paths are relative to the config file.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use e2enav_planning::map_server::{MapError, OccupancyGrid};
use serde::Deserialize;

use crate::core::guards::{GuardsConfig, Limits, RawGuards};
use crate::core::progress::ProgressConfig;
use crate::core::recovery::RecoveryConfig;
use crate::core::route::RouteConfig;
use crate::core::policy::{HeadMode, StartupStrategy};

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("config {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("config {path}: key `{key}` = {value}: expected {expected}")]
    Invalid { path: PathBuf, key: String, value: String, expected: String },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyKind {
    Cnn,
    CnnLstm,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockKind {
    /// Wall clock (`CLOCK_MONOTONIC`): real robots, soak and latency runs.
    Realtime,
    /// The simulator's lockstep time, carried in the scan stamps.
    Lockstep,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    /// Tick as soon as a new scan arrives; the period deadline is a watchdog.
    Scan,
    /// Tick on the fixed 5 Hz deadlines with the newest inputs.
    Deadline,
}

crate::core::named_enum!(PolicyKind { Cnn => "cnn", CnnLstm => "cnn_lstm" });
crate::core::named_enum!(ClockKind { Realtime => "realtime", Lockstep => "lockstep" });
crate::core::named_enum!(Trigger { Scan => "scan", Deadline => "deadline" });

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    namespace: String,
    rate_hz: f64,
    clock: ClockKind,
    trigger: Trigger,
    stale_timeout_s: f64,
    max_goal_distance_m: f64,
    policy: RawPolicy,
    guards: RawGuards,
    progress_checker: RawProgress,
    recovery: RawRecovery,
    rotation_shim: RawRotationShim,
    route: RawRoute,
    limits: RawLimits,
    telemetry: RawTelemetry,
    realtime: RawRealtime,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRealtime {
    /// CPU to pin the control thread to; -1 = no pinning.
    cpu: i64,
    /// SCHED_FIFO priority of the control thread, 1–99; 0 = the normal scheduler.
    fifo_priority: i64,
    lock_memory: bool,
    /// PM QoS wake-up latency bound in µs while the runtime runs (0 = CPUs poll when idle); -1 = off.
    cpu_dma_latency_us: i64,
    /// A warm-up run of the policy this long before the next scan is due; 0 = off.
    prewarm_lead_ms: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPolicy {
    kind: PolicyKind,
    cnn_model: String,
    cnn_lstm_model: String,
    startup: StartupStrategy,
    head: HeadMode,
    backend: crate::ports::model::Backend,
    precision: crate::ports::model::Precision,
    /// Absent in configs older than the key: 0 (the CNN-LSTM alone).
    #[serde(default)]
    cnn_blend: f64,
    /// The CNN-LSTM's start-up CNN; absent in configs older than the key, or "": `cnn_model`.
    #[serde(default)]
    startup_cnn_model: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProgress {
    enabled: bool,
    min_progress_m: f64,
    progress_window_s: f64,
    max_replans: i64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRecovery {
    backup_distance_m: f64,
    backup_speed: f64,
    /// Absent in configs older than the key: off.
    #[serde(default)]
    fallback_s: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRotationShim {
    enabled: bool,
    engage_rad: f64,
    release_rad: f64,
    w: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRoute {
    enabled: bool,
    resolution_m: f64,
    window_m: f64,
    min_clearance_m: f64,
    inflation_m: f64,
    penalty: f64,
    lookahead_m: f64,
    replan_period_s: f64,
    min_switch_saving: f64,
    stall_mark_radius_m: f64,
    keep_obstacles: bool,
    /// Prior map (map_server YAML, relative to this file); "" = none.
    map: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLimits {
    v_max: f64,
    v_min: f64,
    w_max: f64,
    acc_v: f64,
    acc_w: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTelemetry {
    /// JSON-lines file, one record per tick ("" = off).
    records: String,
    /// Summary JSON written at exit ("" = off).
    summary: String,
    /// MCAP recording of every tick's inputs and outputs ("" = off).
    recording: String,
    /// JSON-lines file of the route layer's plans ("" = off).
    plans: String,
    print_summary: bool,
}

/// Which model the runtime runs, chosen on the command line over the config's: one set of
/// flags for `run`, `check`, `eval` (passed to each runtime) and `soak` (passed to the runtime).
#[derive(clap::Args, Debug, Clone, Default, PartialEq)]
pub struct ModelChoice {
    /// ONNX engine: "tract" or "onnxruntime" (default: the config's policy.backend).
    #[arg(long)]
    pub backend: Option<crate::ports::model::Backend>,
    /// Weights: "f32", "f16" (tract: the large matrix-vector weights stored as f16) or "int8" (the
    /// model's int8 variant, onnxruntime; default: the config's policy.precision).
    #[arg(long)]
    pub precision: Option<crate::ports::model::Precision>,
    /// CNN-LSTM metadata file instead of the config's policy.cnn_lstm_model (e.g.
    /// models/cnn_lstm_dagger4.json, the model with an int8 variant).
    #[arg(long, value_name = "JSON")]
    pub cnn_lstm_model: Option<PathBuf>,
    /// The CNN-LSTM's start-up CNN instead of the config's policy.startup_cnn_model (e.g. a CNN
    /// exported with the velocity input; the config's, when unset, is policy.cnn_model).
    #[arg(long, value_name = "JSON")]
    pub startup_cnn_model: Option<PathBuf>,
}

impl ModelChoice {
    /// The config with these choices over its own.
    pub fn apply(&self, c: &mut Config) {
        if let Some(b) = self.backend {
            c.backend = b;
        }
        if let Some(p) = self.precision {
            c.precision = p;
        }
        if let Some(m) = &self.cnn_lstm_model {
            c.cnn_lstm_model = m.clone();
        }
        if let Some(m) = &self.startup_cnn_model {
            c.startup_cnn_model = Some(m.clone());
        }
    }

    /// The same choices as `e2enav run` arguments, for a runtime another process starts.
    pub fn runtime_args(&self) -> Vec<std::ffi::OsString> {
        let mut a: Vec<std::ffi::OsString> = Vec::new();
        if let Some(b) = self.backend {
            a.extend(["--backend".into(), b.name().into()]);
        }
        if let Some(p) = self.precision {
            a.extend(["--precision".into(), p.name().into()]);
        }
        if let Some(m) = &self.cnn_lstm_model {
            a.extend(["--cnn-lstm-model".into(), m.clone().into_os_string()]);
        }
        if let Some(m) = &self.startup_cnn_model {
            a.extend(["--startup-cnn-model".into(), m.clone().into_os_string()]);
        }
        a
    }
}

/// The route layer on or off, chosen on the command line over the config's `route.enabled`:
/// one pair of flags for `run`, `check`, `eval` (passed to each runtime) and `soak`.
#[derive(clap::Args, Debug, Clone, Copy, Default, PartialEq)]
pub struct RouteChoice {
    /// The route layer on (route.enabled): local subgoals along a planned path.
    #[arg(long)]
    pub route: bool,
    /// The route layer off (and no prior map): the policy gets the real goal, as it was
    /// trained and as in the thesis.
    #[arg(long, conflicts_with = "route")]
    pub no_route: bool,
}

impl RouteChoice {
    /// Whether the layer is on, given the config's `route.enabled`.
    pub fn enabled(&self, config_enabled: bool) -> bool {
        !self.no_route && (self.route || config_enabled)
    }

    /// The config with this choice over its own.
    pub fn apply(&self, c: &mut Config) {
        c.route.enabled = self.enabled(c.route.enabled);
        if self.no_route {
            c.route_map = None;
        }
    }

    /// The same choice as `e2enav run` arguments, for a runtime another process starts.
    pub fn runtime_args(&self) -> Vec<std::ffi::OsString> {
        match (self.route, self.no_route) {
            (true, _) => vec!["--route".into()],
            (_, true) => vec!["--no-route".into()],
            _ => Vec::new(),
        }
    }
}

/// Validated runtime configuration.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Config {
    pub namespace: String,
    pub period_ns: u64,
    pub clock: ClockKind,
    pub trigger: Trigger,
    pub stale_timeout_ns: u64,
    pub max_goal_distance_m: f64,
    pub policy: PolicyKind,
    pub cnn_model: PathBuf,
    pub cnn_lstm_model: PathBuf,
    /// The CNN that drives the CNN-LSTM's start-up (its first 7 ticks), hand-over and blend
    /// (`policy.startup_cnn_model`); `None`: `cnn_model`, whatever it is set to — use
    /// [`Config::startup_cnn`]. Its own key because the CNN that serves best there need not be
    /// the best CNN policy (the velocity-input CNN, README).
    pub startup_cnn_model: Option<PathBuf>,
    pub startup: StartupStrategy,
    /// How the CNN-LSTM runs its head (`policy.head`).
    pub head: HeadMode,
    /// The engine that runs the ONNX graphs (`policy.backend`).
    pub backend: crate::ports::model::Backend,
    /// The weights that run (`policy.precision`): f32, f16 weight storage (tract), or the models'
    /// int8 variant (onnxruntime).
    pub precision: crate::ports::model::Precision,
    /// The start-up CNN's weight in the CNN-LSTM's command once its window is full
    /// (`policy.cnn_blend`, [`crate::core::policy::CnnLstmPolicy::with_cnn_blend`]); 0 = off.
    pub cnn_blend: f64,
    pub guards: GuardsConfig,
    pub progress: ProgressConfig,
    pub recovery: RecoveryConfig,
    pub rotation_shim: crate::core::rotation_shim::RotationShimConfig,
    pub route: RouteConfig,
    /// The route layer's prior map (`route.map`, `--route-map`), loaded with the config.
    pub route_map: Option<RouteMap>,
    pub telemetry_records: Option<PathBuf>,
    pub telemetry_summary: Option<PathBuf>,
    pub telemetry_plans: Option<PathBuf>,
    pub recording: Option<PathBuf>,
    pub print_summary: bool,
    pub realtime: crate::ports::realtime::RealtimeSettings,
    /// Warm-up run of the policy this long before the next scan is due (real time, scan
    /// trigger; `realtime.prewarm_lead_ms`); 0 = off.
    pub prewarm_lead_ns: u64,
    /// Accept model metadata with `"trained": false` (random weights). Only from the command
    /// line (`--allow-untrained`), never from a config file, so a robot cannot drive on an
    /// untrained export by accident.
    pub allow_untrained: bool,
}

/// A prior map for the route layer: its file and its cells (shared, loaded once). Its frame
/// is taken as the odom frame.
#[derive(Debug, Clone)]
pub struct RouteMap {
    pub path: PathBuf,
    pub grid: Arc<OccupancyGrid>,
}

impl RouteMap {
    pub fn load(path: &Path) -> Result<Self, MapError> {
        Ok(Self { path: path.to_path_buf(), grid: Arc::new(OccupancyGrid::load(path)?) })
    }
}

impl serde::Serialize for RouteMap {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.path.serialize(s)
    }
}

/// `realtime.prewarm_lead_ms` in ns, checked: 0 (off) up to half of `period_ns`; else what was expected.
pub fn prewarm_lead_ns(ms: f64, period_ns: u64) -> Result<u64, String> {
    let half_ms = period_ns as f64 / 2e6;
    if ms.is_finite() && (0.0..=half_ms).contains(&ms) {
        Ok((ms * 1e6).round() as u64)
    } else {
        Err(format!("0 (off) up to half the period, {half_ms} ms"))
    }
}

/// The keys that drive the CNN-LSTM's start-up CNN besides its start-up — the hand-over
/// (`recovery.fallback_s`) and the blend (`policy.cnn_blend`) — need that CNN: `None` when
/// `kind` and `startup` provide it, else what a key set > 0 must be instead. One rule for the
/// config file, the command-line overrides and `e2enav eval`, so `--startup repeat_first`
/// cannot silently switch either off.
fn startup_cnn_missing(kind: PolicyKind, startup: StartupStrategy) -> Option<String> {
    (!(kind == PolicyKind::CnnLstm && startup == StartupStrategy::CnnFallback)).then(|| {
        format!("0 with policy.kind = \"{}\" and policy.startup = \"{}\" (it drives the CNN-LSTM's start-up CNN: it needs kind \"cnn_lstm\" with startup \"cnn_fallback\")", kind.name(), startup.name())
    })
}

impl Config {
    /// What the start-up CNN is needed for and `startup` would take away (a `--startup`
    /// override): the hand-over (`recovery.fallback_s`) and the blend (`policy.cnn_blend`).
    /// The CNN policy has neither, so only the CNN-LSTM is checked. `None` = consistent.
    pub fn startup_cnn_conflict(&self, startup: StartupStrategy) -> Option<String> {
        if self.policy != PolicyKind::CnnLstm {
            return None;
        }
        let key = [("recovery.fallback_s", self.recovery.fallback_ticks > 0), ("policy.cnn_blend", self.cnn_blend > 0.0)].into_iter().find(|k| k.1)?.0;
        startup_cnn_missing(self.policy, startup).map(|e| format!("{key} must be {e}"))
    }

    /// The engine the configured models run on (`policy.backend`, `policy.precision`).
    pub fn engine(&self) -> crate::ports::model::Engine {
        crate::ports::model::Engine { backend: self.backend, precision: self.precision }
    }

    /// The CNN-LSTM's start-up CNN: `policy.startup_cnn_model`, else `cnn_model`.
    pub fn startup_cnn(&self) -> &Path {
        self.startup_cnn_model.as_deref().unwrap_or(&self.cnn_model)
    }

    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    /// Parse then validate. `path` names the file in errors and anchors relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        Self::validate(RawConfig::parse(text, path)?, path)
    }

    /// Validate parsed tables: units and ranges checked, paths resolved against `path`'s folder.
    fn validate(mut raw: RawConfig, path: &Path) -> Result<Self, ConfigError> {
        for (key, v) in [("policy.cnn_model", &raw.policy.cnn_model), ("policy.cnn_lstm_model", &raw.policy.cnn_lstm_model)] {
            if v.is_empty() {
                return Err(ConfigError::Invalid { path: path.to_path_buf(), key: key.into(), value: "\"\"".into(), expected: "the path of a model's metadata JSON, relative to the config file".into() });
            }
        }
        raw.resolve_paths(path.parent().unwrap_or(Path::new(".")), path)?;
        let invalid = |key: &str, value: f64, expected: &str| ConfigError::Invalid { path: path.to_path_buf(), key: key.into(), value: value.to_string(), expected: expected.into() };
        let check = |key: &str, v: f64, lo: f64, hi: f64, unit: &str| -> Result<f64, ConfigError> {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(v)
            } else {
                Err(invalid(key, v, &format!("a value in [{lo}, {hi}] {unit}")))
            }
        };
        if raw.namespace.is_empty() || !raw.namespace.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/') || raw.namespace.len() > 64 {
            return Err(ConfigError::Invalid { path: path.to_path_buf(), key: "namespace".into(), value: format!("{:?}", raw.namespace), expected: "1–64 characters of [A-Za-z0-9_/]".into() });
        }
        let rate = check("rate_hz", raw.rate_hz, 0.5, 100.0, "Hz")?;
        let stale = check("stale_timeout_s", raw.stale_timeout_s, 0.05, 10.0, "s")?;
        let max_goal = check("max_goal_distance_m", raw.max_goal_distance_m, 0.5, 1000.0, "m")?;
        let l = &raw.limits;
        let limits = Limits {
            v_max: check("limits.v_max", l.v_max, 0.0, 0.22, "m/s (burger)")?,
            v_min: check("limits.v_min", l.v_min, -0.22, 0.0, "m/s")?,
            w_max: check("limits.w_max", l.w_max, 0.0, 2.84, "rad/s (burger)")?,
            acc_v: check("limits.acc_v", l.acc_v, 0.01, 2.5, "m/s²")?,
            acc_w: check("limits.acc_w", l.acc_w, 0.01, 3.2, "rad/s²")?,
        };
        let guards = raw.guards.validate(limits, 1.0 / rate).map_err(|e| ConfigError::Invalid { path: path.to_path_buf(), key: e.key, value: e.value, expected: e.expected })?;
        let pc = &raw.progress_checker;
        let progress = ProgressConfig {
            enabled: pc.enabled,
            min_progress_m: check("progress_checker.min_progress_m", pc.min_progress_m, 0.01, 2.0, "m")?,
            window_ns: (check("progress_checker.progress_window_s", pc.progress_window_s, 1.0, 300.0, "s")? * 1e9).round() as u64,
            max_replans: match pc.max_replans {
                n @ 0..=100 => n as u32,
                n => return Err(ConfigError::Invalid { path: path.to_path_buf(), key: "progress_checker.max_replans".into(), value: n.to_string(), expected: "a count in [0, 100]".into() }),
            },
        };
        let recovery = RecoveryConfig {
            backup_distance: check("recovery.backup_distance_m", raw.recovery.backup_distance_m, 0.0, 1.0, "m (0 = no back-up)")?,
            backup_speed: check("recovery.backup_speed", raw.recovery.backup_speed, 0.01, 0.22, "m/s (the burger reverses at most 0.22 m/s)")?,
            fallback_ticks: (check("recovery.fallback_s", raw.recovery.fallback_s, 0.0, 120.0, "s (0 = off)")? * rate).round() as u32,
        };
        let cnn_blend = check("policy.cnn_blend", raw.policy.cnn_blend, 0.0, 1.0, "(the CNN's weight; 0 = the CNN-LSTM alone)")?;
        for (key, on, value) in [("recovery.fallback_s", recovery.fallback_ticks > 0, raw.recovery.fallback_s), ("policy.cnn_blend", cnn_blend > 0.0, cnn_blend)] {
            if let Some(expected) = startup_cnn_missing(raw.policy.kind, raw.policy.startup).filter(|_| on) {
                return Err(ConfigError::Invalid { path: path.to_path_buf(), key: key.into(), value: value.to_string(), expected });
            }
        }
        let rs = &raw.rotation_shim;
        let rotation_shim = crate::core::rotation_shim::RotationShimConfig {
            enabled: rs.enabled,
            engage_rad: check("rotation_shim.engage_rad", rs.engage_rad, 0.1, std::f64::consts::PI, "rad")?,
            release_rad: check("rotation_shim.release_rad", rs.release_rad, 0.0, std::f64::consts::PI, "rad")?,
            w: check("rotation_shim.w", rs.w, 0.1, raw.limits.w_max, "rad/s (at most limits.w_max)")?,
        };
        if rotation_shim.release_rad >= rotation_shim.engage_rad {
            return Err(ConfigError::Invalid { path: path.to_path_buf(), key: "rotation_shim.release_rad".into(), value: rotation_shim.release_rad.to_string(), expected: format!("less than rotation_shim.engage_rad ({})", rotation_shim.engage_rad) });
        }
        let ro = &raw.route;
        let resolution_m = check("route.resolution_m", ro.resolution_m, 0.01, 0.5, "m")?;
        let route = RouteConfig {
            enabled: ro.enabled,
            resolution_m,
            window_m: check("route.window_m", ro.window_m, 20.0 * resolution_m, 4000.0 * resolution_m, "m (20–4000 cells)")?,
            min_clearance_m: check("route.min_clearance_m", ro.min_clearance_m, 0.0, 1.0, "m")?,
            inflation_m: check("route.inflation_m", ro.inflation_m, 0.01, 2.0, "m")?,
            penalty: check("route.penalty", ro.penalty, 0.0, 100.0, "")?,
            lookahead_m: check("route.lookahead_m", ro.lookahead_m, 0.3, 3.0, "m (inside the policies' training range, goals ≤ 3 m)")?,
            replan_period_ns: (check("route.replan_period_s", ro.replan_period_s, 0.1, 60.0, "s")? * 1e9).round() as u64,
            min_switch_saving: check("route.min_switch_saving", ro.min_switch_saving, 0.0, 0.9, "(a fraction of the current path's cost)")?,
            stall_mark_radius_m: check("route.stall_mark_radius_m", ro.stall_mark_radius_m, 0.0, 2.0, "m (0 = off)")?,
            keep_obstacles: ro.keep_obstacles,
        };
        let route_map = match ro.map.as_str() {
            "" => None,
            m => {
                let bad = |expected: String| ConfigError::Invalid { path: path.to_path_buf(), key: "route.map".into(), value: format!("{m:?}"), expected };
                let map = RouteMap::load(Path::new(m)).map_err(|e| bad(format!("a ROS map_server YAML with a readable image, relative to the config file ({e})")))?;
                let (lo, hi) = map.grid.bounds();
                let cells = ((hi.x - lo.x) / resolution_m).ceil() * ((hi.y - lo.y) / resolution_m).ceil();
                if cells > e2enav_planning::map_server::MAX_CELLS as f64 {
                    return Err(bad(format!("a map of at most {} cells at route.resolution_m = {resolution_m} m (this one has {cells})", e2enav_planning::map_server::MAX_CELLS)));
                }
                Some(map)
            }
        };
        let r = &raw.realtime;
        // The machine's CPUs, not this process's affinity mask: an `isolcpus=` CPU is valid.
        let online = crate::ports::realtime::present_cpus();
        let cpu = match r.cpu {
            -1 => None,
            c if c >= 0 && (c as usize) < online => Some(c as usize),
            c => return Err(ConfigError::Invalid { path: path.to_path_buf(), key: "realtime.cpu".into(), value: c.to_string(), expected: format!("-1 (no pinning) or a CPU index below {online} (this machine's CPU count)") }),
        };
        let fifo_priority = match r.fifo_priority {
            0 => None,
            p @ 1..=99 => Some(p as u8),
            p => return Err(ConfigError::Invalid { path: path.to_path_buf(), key: "realtime.fifo_priority".into(), value: p.to_string(), expected: "0 (normal scheduler) or a SCHED_FIFO priority in [1, 99]".into() }),
        };
        let cpu_dma_latency_us = match r.cpu_dma_latency_us {
            -1 => None,
            us @ 0..=1_000_000 => Some(us as u32),
            us => return Err(ConfigError::Invalid { path: path.to_path_buf(), key: "realtime.cpu_dma_latency_us".into(), value: us.to_string(), expected: "-1 (off) or a bound in [0, 1000000] µs".into() }),
        };
        let period_ns = (1e9 / rate).round() as u64;
        let prewarm_lead_ns = prewarm_lead_ns(r.prewarm_lead_ms, period_ns).map_err(|expected| ConfigError::Invalid { path: path.to_path_buf(), key: "realtime.prewarm_lead_ms".into(), value: r.prewarm_lead_ms.to_string(), expected })?;
        let opt_path = |s: &str| (!s.is_empty()).then(|| PathBuf::from(s));
        let startup_cnn_model = opt_path(&raw.policy.startup_cnn_model);
        Ok(Self {
            namespace: raw.namespace,
            period_ns,
            clock: raw.clock,
            trigger: raw.trigger,
            stale_timeout_ns: (stale * 1e9) as u64,
            max_goal_distance_m: max_goal,
            policy: raw.policy.kind,
            cnn_model: PathBuf::from(raw.policy.cnn_model),
            startup_cnn_model,
            cnn_lstm_model: PathBuf::from(raw.policy.cnn_lstm_model),
            startup: raw.policy.startup,
            head: raw.policy.head,
            backend: raw.policy.backend,
            precision: raw.policy.precision,
            cnn_blend,
            guards,
            progress,
            recovery,
            rotation_shim,
            route,
            route_map,
            telemetry_records: opt_path(&raw.telemetry.records),
            telemetry_summary: opt_path(&raw.telemetry.summary),
            telemetry_plans: opt_path(&raw.telemetry.plans),
            recording: opt_path(&raw.telemetry.recording),
            print_summary: raw.telemetry.print_summary,
            realtime: crate::ports::realtime::RealtimeSettings { cpu, fifo_priority, lock_memory: r.lock_memory, cpu_dma_latency_us },
            prewarm_lead_ns,
            allow_untrained: false,
        })
    }
}

impl RawConfig {
    /// Every key that holds a path, as (table, key, value): the one list `Config::parse` resolves
    /// against the config file's folder and `snapshot` makes absolute. A new path key goes here.
    fn paths_mut(&mut self) -> [(&'static str, &'static str, &mut String); 8] {
        let (p, t) = (&mut self.policy, &mut self.telemetry);
        [
            ("policy", "cnn_model", &mut p.cnn_model),
            ("policy", "cnn_lstm_model", &mut p.cnn_lstm_model),
            ("policy", "startup_cnn_model", &mut p.startup_cnn_model),
            ("route", "map", &mut self.route.map),
            ("telemetry", "records", &mut t.records),
            ("telemetry", "summary", &mut t.summary),
            ("telemetry", "recording", &mut t.recording),
            ("telemetry", "plans", &mut t.plans),
        ]
    }

    /// The TOML text into the raw tables (syntax, types, unknown keys).
    fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Parse { path: path.to_path_buf(), message: e.to_string().trim_end().replace('\n', " ") })
    }

    /// Resolve every non-empty path against `base` (a config's paths are relative to its file).
    /// The keys hold UTF-8 strings (TOML's), so a config in a folder whose name is not UTF-8 is
    /// refused, naming the key, rather than pointed at a mangled path.
    fn resolve_paths(&mut self, base: &Path, config: &Path) -> Result<(), ConfigError> {
        for (table, key, v) in self.paths_mut() {
            if !v.is_empty() {
                let joined = base.join(&*v);
                *v = joined.to_str().map(str::to_owned).ok_or_else(|| ConfigError::Invalid {
                    path: config.to_path_buf(),
                    key: format!("{table}.{key}"),
                    value: format!("{:?}", joined),
                    expected: "a path that is valid UTF-8 once joined to the config's folder (move the config to such a folder)".into(),
                })?;
            }
        }
        Ok(())
    }
}

/// The config at `path` as a self-contained copy: checked to load (parse, validate, the route
/// map read), then its values with every path made absolute, so the copy names the same files
/// from any folder. Why: an evaluation starts its runtimes one after another over many minutes,
/// and an edit to the original meanwhile reached the later ones (a stop's experiment was spoilt
/// that way); each runtime reads the copy taken once at the start instead. Returned with the
/// validated config it holds.
pub fn snapshot(path: &Path) -> Result<(String, Config), ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
    // The text is parsed twice: into the raw tables (validated) and into a plain table (written
    // back with the keys the file sets, only the paths replaced).
    let mut raw = RawConfig::parse(&text, path)?;
    let config = Config::validate(raw.clone(), path)?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| ConfigError::Parse { path: path.to_path_buf(), message: e.to_string() })?;
    let base = std::path::absolute(path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))).map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
    raw.resolve_paths(&base, path)?;
    for (t, k, v) in raw.paths_mut() {
        if let Some(slot) = table.get_mut(t).and_then(|t| t.as_table_mut()).and_then(|t| t.get_mut(k)) {
            *slot = toml::Value::String(std::mem::take(v));
        }
    }
    let body = toml::to_string(&table).map_err(|e| ConfigError::Parse { path: path.to_path_buf(), message: format!("cannot write the snapshot: {e}") })?;
    Ok((format!("# Snapshot of {} (paths made absolute), taken when the evaluation started.\n{body}", path.display()), config))
}

/// The bundled default config: `config/runtime.toml` beside the binary (see
/// `e2enav_msgs::worlds::bundled_config_dir`). `None` when the binary was moved away from its
/// config; then `--config` must name one.
pub fn default_config_path() -> Option<PathBuf> {
    e2enav_msgs::worlds::bundled_config_dir().map(|d| d.join("runtime.toml"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A config in a folder whose name is not UTF-8: refused, naming the first path key, not
    /// resolved to a mangled path (the keys are UTF-8 strings).
    #[test]
    fn a_config_in_a_non_utf8_folder_is_refused_naming_the_key() {
        use std::os::unix::ffi::OsStrExt;
        let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
        let dir = std::env::temp_dir().join(format!("e2enav_nonutf8_{}", std::process::id())).join(std::ffi::OsStr::from_bytes(b"cfg\xff"));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("runtime.toml");
        std::fs::copy(repo.join("config/runtime.toml"), &file).unwrap();
        let e = Config::load(&file).unwrap_err().to_string();
        assert!(e.contains("`policy.cnn_model`") && e.contains("UTF-8"), "{e}");
        let e = snapshot(&file).unwrap_err().to_string();
        assert!(e.contains("`policy.cnn_model`") && e.contains("UTF-8"), "{e}");
        std::fs::remove_dir_all(dir.parent().unwrap()).unwrap();
    }

    /// A snapshot loads from another folder to the same validated config (models and the
    /// route map found by their absolute paths), and a bad config is refused, naming it.
    #[test]
    fn a_config_snapshot_loads_the_same_files_from_anywhere() {
        let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
        let dir = std::env::temp_dir().join(format!("e2enav_snapshot_{}", std::process::id()));
        std::fs::create_dir_all(dir.join("orig/maps")).unwrap();
        std::fs::create_dir_all(dir.join("deep/er")).unwrap();
        for f in ["test_apartment.yaml", "test_apartment.pgm"] {
            std::fs::copy(repo.join("config/worlds/maps").join(f), dir.join("orig/maps").join(f)).unwrap();
        }
        // The shipped config with a route map and a telemetry path, all relative to it.
        let text = std::fs::read_to_string(repo.join("config/runtime.toml")).unwrap().replace("map = \"\"", "map = \"maps/test_apartment.yaml\"").replace("summary = \"\"", "summary = \"../runs/s.json\"");
        let original = dir.join("orig/runtime.toml");
        std::fs::write(&original, &text).unwrap();
        let (snap, parsed) = snapshot(&original).unwrap();
        let copy = dir.join("deep/er/runtime.toml");
        std::fs::write(&copy, &snap).unwrap();
        let (a, b) = (Config::load(&original).unwrap(), Config::load(&copy).unwrap());
        assert!(b.cnn_lstm_model.is_absolute() && b.route_map.is_some(), "{snap}");
        assert_eq!((b.cnn_model.clone(), b.cnn_lstm_model.clone()), (dir.join("orig/../models/cnn.json"), dir.join("orig/../models/cnn_lstm.json")));
        assert_eq!((a.cnn_model.clone(), a.cnn_lstm_model.clone()), (b.cnn_model.clone(), b.cnn_lstm_model.clone()));
        assert_eq!(b.telemetry_summary, Some(dir.join("orig/../runs/s.json")));
        let same = |c: &Config| serde_json::to_value((&c.guards, &c.route, &c.progress, c.period_ns, &c.telemetry_records)).unwrap();
        assert_eq!(same(&a), same(&b));
        assert_eq!(same(&a), same(&parsed));
        // Refused before any copy is written: the error names the file and the key.
        std::fs::write(dir.join("bad.toml"), text.replace("rate_hz = 5.0", "rate_hz = -5.0")).unwrap();
        let e = snapshot(&dir.join("bad.toml")).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("rate_hz"), "{e}");
        // An empty model path is refused by name, not resolved to the config's folder.
        let e = Config::parse(&text.replace("cnn_model = \"../models/cnn.json\"", "cnn_model = \"\""), &original).unwrap_err().to_string();
        assert!(e.contains("policy.cnn_model") && e.contains("metadata JSON"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The flags a runtime is started with parse back to the same choice, and applying it
    /// changes only what it names.
    #[test]
    fn a_model_choice_survives_the_trip_through_runtime_arguments() {
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            model: ModelChoice,
        }
        use clap::Parser;
        let choice = ModelChoice { backend: Some(crate::ports::model::Backend::Onnxruntime), precision: Some(crate::ports::model::Precision::Int8), cnn_lstm_model: Some(PathBuf::from("models/cnn_lstm_dagger4.json")), startup_cnn_model: Some(PathBuf::from("models/cnn.json")) };
        let args = std::iter::once(std::ffi::OsString::from("e2enav")).chain(choice.runtime_args());
        assert_eq!(Cli::try_parse_from(args).unwrap().model, choice);
        assert!(ModelChoice::default().runtime_args().is_empty());
        let mut c = Config::load(&shipped_path()).unwrap();
        let before = c.clone();
        ModelChoice::default().apply(&mut c);
        assert_eq!((c.backend, c.precision, &c.cnn_lstm_model), (before.backend, before.precision, &before.cnn_lstm_model));
        ModelChoice { cnn_lstm_model: Some(PathBuf::from("other.json")), ..ModelChoice::default() }.apply(&mut c);
        assert_eq!((c.backend, c.cnn_lstm_model.as_path()), (before.backend, Path::new("other.json")));
        ModelChoice { startup_cnn_model: Some(PathBuf::from("start.json")), ..ModelChoice::default() }.apply(&mut c);
        assert_eq!((c.startup_cnn(), &c.cnn_model), (Path::new("start.json"), &before.cnn_model), "the CNN policy's model stays");
    }

    /// `text` without its `policy.startup_cnn_model` line, and `line` put after `cnn_lstm_model`.
    fn with_startup_cnn_line(text: &str, line: &str) -> String {
        let mut out = String::new();
        for l in text.lines().filter(|l| !l.trim_start().starts_with("startup_cnn_model")) {
            out.push_str(l);
            out.push('\n');
            if l.trim_start().starts_with("cnn_lstm_model") && !line.is_empty() {
                out.push_str(line);
                out.push('\n');
            }
        }
        out
    }

    /// `policy.startup_cnn_model`: unset or "" is the CNN policy's model (configs older than the
    /// key load as before); set, it is resolved against the config's folder like every path, a
    /// snapshot carries it absolute, and the CNN policy's model stays what `cnn_model` says.
    #[test]
    fn the_start_up_cnn_defaults_to_the_cnn_policy_and_resolves_like_every_path() {
        let p = Path::new("/cfg/runtime.toml");
        for unset in ["", "startup_cnn_model = \"\""] {
            let mut c = Config::parse(&with_startup_cnn_line(&shipped(), unset), p).unwrap();
            assert_eq!((c.startup_cnn_model.as_deref(), c.startup_cnn()), (None, c.cnn_model.as_path()), "{unset:?}");
            c.cnn_model = PathBuf::from("changed.json");
            assert_eq!(c.startup_cnn(), Path::new("changed.json"), "unset follows cnn_model");
        }
        let mut c = Config::parse(&with_startup_cnn_line(&shipped(), "startup_cnn_model = \"../models/other_cnn.json\""), p).unwrap();
        assert_eq!(c.startup_cnn(), Path::new("/cfg/../models/other_cnn.json"));
        assert_eq!(c.cnn_model, Path::new("/cfg/../models/cnn.json"));
        c.cnn_model = PathBuf::from("changed.json");
        assert_eq!(c.startup_cnn(), Path::new("/cfg/../models/other_cnn.json"), "set, it stays");
        let dir = std::env::temp_dir().join(format!("e2enav_startup_cnn_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("runtime.toml");
        std::fs::write(&file, with_startup_cnn_line(&shipped(), "startup_cnn_model = \"m/s.json\"")).unwrap();
        let (snap, _) = snapshot(&file).unwrap();
        let want = toml::Value::String(dir.join("m/s.json").to_str().unwrap().to_owned());
        let table: toml::Table = toml::from_str(&snap).unwrap();
        assert_eq!(table["policy"]["startup_cnn_model"], want, "{snap}");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The route flags round-trip too, refuse each other, and `--no-route` drops a prior map.
    #[test]
    fn a_route_choice_survives_the_trip_through_runtime_arguments() {
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            route: RouteChoice,
        }
        use clap::Parser;
        for choice in [RouteChoice { route: true, no_route: false }, RouteChoice { route: false, no_route: true }, RouteChoice::default()] {
            let args = std::iter::once(std::ffi::OsString::from("e2enav")).chain(choice.runtime_args());
            assert_eq!(Cli::try_parse_from(args).unwrap().route, choice);
        }
        assert!(Cli::try_parse_from(["e2enav", "--route", "--no-route"]).is_err());
        let mut c = Config::load(&shipped_path()).unwrap();
        assert!(c.route.enabled);
        RouteChoice::default().apply(&mut c);
        assert!(c.route.enabled);
        c.route_map = Some(RouteMap::load(&shipped_path().parent().unwrap().join("worlds/maps/test_apartment.yaml")).unwrap());
        RouteChoice { route: false, no_route: true }.apply(&mut c);
        assert!(!c.route.enabled && c.route_map.is_none());
        RouteChoice { route: true, no_route: false }.apply(&mut c);
        assert!(c.route.enabled);
    }

    /// The checkout's config (tests know where the source is; the binary does not).
    fn shipped_path() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("config/runtime.toml")
    }

    fn shipped() -> String {
        std::fs::read_to_string(shipped_path()).unwrap()
    }

    #[test]
    fn shipped_config_is_valid() {
        let c = Config::load(&shipped_path()).unwrap();
        // Found from the test binary's place in target/, as the binary finds it.
        assert_eq!(default_config_path().map(|p| p.canonicalize().unwrap()), Some(shipped_path().canonicalize().unwrap()));
        assert_eq!(c.period_ns, 200_000_000);
        assert!(c.cnn_lstm_model.ends_with("models/cnn_lstm.json"));
        // `GuardsConfig::default()` (benches, unit tests) says it is the shipped guards: keep it so.
        assert_eq!(c.guards, GuardsConfig::default());
    }

    #[test]
    fn errors_name_key_value_and_expectation() {
        let p = Path::new("/etc/e2enav/runtime.toml");
        let e = Config::parse(&shipped().replace("rate_hz = 5.0", "rate_hz = 500.0"), p).unwrap_err().to_string();
        assert!(e.contains("runtime.toml") && e.contains("rate_hz") && e.contains("500") && e.contains("[0.5, 100]"), "{e}");
        let e = Config::parse(&shipped().replace("v_max = 0.22", "v_max = 1.0"), p).unwrap_err().to_string();
        assert!(e.contains("limits.v_max") && e.contains("burger"), "{e}");
        let e = Config::parse(&format!("{}\nbogus_key = 1\n", shipped()).replacen("namespace", "bogus_top = 2\nnamespace", 1), p).unwrap_err().to_string();
        assert!(e.contains("bogus_top"), "{e}");
        let e = Config::parse(&shipped().replace("rate_hz = 5.0", "rate_hz = \"fast\""), p).unwrap_err().to_string();
        assert!(e.contains("rate_hz") || e.contains("invalid type"), "{e}");
        let e = Config::parse(&shipped().replace("kind = \"cnn_lstm\"", "kind = \"transformer\""), p).unwrap_err().to_string();
        assert!(e.contains("transformer") && e.contains("cnn_lstm"), "{e}");
        let e = Config::parse(&shipped().replace("stale_timeout_s = 0.5", "stale_timeout_s = nan"), p).unwrap_err().to_string();
        assert!(e.contains("stale_timeout_s") && e.contains("NaN"), "{e}");
        let e = Config::parse(&shipped().replace("prewarm_lead_ms = 0.0", "prewarm_lead_ms = 150.0"), p).unwrap_err().to_string();
        assert!(e.contains("realtime.prewarm_lead_ms") && e.contains("150") && e.contains("100 ms"), "{e}");
        let e = Config::parse(&shipped().replace("precision = \"f32\"", "precision = \"int4\""), p).unwrap_err().to_string();
        assert!(e.contains("int4") && e.contains("int8"), "{e}");
        let e = Config::parse(&shipped().replace("fifo_priority = 0", "fifo_priority = 150"), p).unwrap_err().to_string();
        assert!(e.contains("realtime.fifo_priority") && e.contains("150") && e.contains("[1, 99]"), "{e}");
        let e = Config::parse(&shipped().replace("cpu = -1", "cpu = 4096"), p).unwrap_err().to_string();
        assert!(e.contains("realtime.cpu") && e.contains("4096"), "{e}");
        // The shipped hysteresis (0.2 since stop 41); the line must be there for the swaps to test anything.
        assert!(shipped().contains("min_switch_saving = 0.2"), "the shipped config's route.min_switch_saving line");
        let e = Config::parse(&shipped().replace("min_switch_saving = 0.2", "min_switch_saving = 1.5"), p).unwrap_err().to_string();
        assert!(e.contains("route.min_switch_saving") && e.contains("1.5") && e.contains("[0, 0.9]"), "{e}");
        let c = Config::parse(&shipped().replace("min_switch_saving = 0.2", "min_switch_saving = 0.0"), p).unwrap();
        assert_eq!(c.route.min_switch_saving, 0.0);
        assert_eq!(Config::parse(&shipped(), p).unwrap().route.min_switch_saving, 0.2);
        let e = Config::parse(&shipped().replace("stall_mark_radius_m = 0.0", "stall_mark_radius_m = -0.1"), p).unwrap_err().to_string();
        assert!(e.contains("route.stall_mark_radius_m") && e.contains("-0.1") && e.contains("[0, 2]"), "{e}");
        let e = Config::parse(&shipped().replace("backup_speed = 0.1", "backup_speed = 0.5"), p).unwrap_err().to_string();
        assert!(e.contains("recovery.backup_speed") && e.contains("0.5") && e.contains("[0.01, 0.22]"), "{e}");
        let e = Config::parse(&shipped().replace("backup_distance_m = 0.0", "backup_distance_m = -0.2"), p).unwrap_err().to_string();
        assert!(e.contains("recovery.backup_distance_m") && e.contains("-0.2"), "{e}");
        let c = Config::parse(&shipped().replace("backup_distance_m = 0.0", "backup_distance_m = 0.15"), p).unwrap();
        assert_eq!((c.recovery.backup_distance, c.recovery.backup_speed, c.recovery.backs_up()), (0.15, 0.1, true));
        // The hand-over: seconds at the loop's rate, and only with the start-up CNN to hand to.
        let c = Config::parse(&shipped().replace("fallback_s = 0.0", "fallback_s = 10.0"), p).unwrap();
        assert_eq!(c.recovery.fallback_ticks, 50);
        let e = Config::parse(&shipped().replace("fallback_s = 0.0", "fallback_s = -1.0"), p).unwrap_err().to_string();
        assert!(e.contains("recovery.fallback_s") && e.contains("-1"), "{e}");
        let e = Config::parse(&shipped().replace("fallback_s = 0.0", "fallback_s = 10.0").replace("startup = \"cnn_fallback\"", "startup = \"repeat_first\""), p).unwrap_err().to_string();
        assert!(e.contains("recovery.fallback_s") && e.contains("cnn_fallback"), "{e}");
        // … as against a --startup override (what RecoveryConfig::hand_over_conflict checked).
        let c10 = Config::parse(&shipped().replace("fallback_s = 0.0", "fallback_s = 10.0"), p).unwrap();
        assert_eq!(c10.startup_cnn_conflict(StartupStrategy::CnnFallback), None);
        let e = c10.startup_cnn_conflict(StartupStrategy::RepeatFirst).expect("repeat_first has no CNN to hand to");
        assert!(e.contains("recovery.fallback_s") && e.contains("repeat_first") && e.contains("cnn_fallback"), "{e}");
        assert_eq!(Config::parse(&shipped(), p).unwrap().startup_cnn_conflict(StartupStrategy::RepeatFirst), None, "no hand-over, nothing to contradict");
        let e = Config::parse(&shipped().replace("fallback_s = 0.0", "fallback_s = 10.0").replace("kind = \"cnn_lstm\"", "kind = \"cnn\""), p).unwrap_err().to_string();
        assert!(e.contains("recovery.fallback_s") && e.contains("kind \"cnn_lstm\""), "{e}");
        // A config written before the key: off.
        let c = Config::parse(&shipped().replace("fallback_s = 0.0", ""), p).unwrap();
        assert_eq!(c.recovery.fallback_ticks, 0);
        // The blend: a weight in [0, 1], only with the start-up CNN to blend with; absent = 0.
        let c = Config::parse(&shipped().replace("cnn_blend = 0.0", "cnn_blend = 0.5"), p).unwrap();
        assert_eq!((c.cnn_blend, c.startup_cnn_conflict(StartupStrategy::CnnFallback)), (0.5, None));
        let e = c.startup_cnn_conflict(StartupStrategy::RepeatFirst).expect("repeat_first has no CNN to blend with");
        assert!(e.contains("policy.cnn_blend") && e.contains("cnn_fallback"), "{e}");
        assert_eq!(Config { policy: PolicyKind::Cnn, ..c.clone() }.startup_cnn_conflict(StartupStrategy::RepeatFirst), None, "the CNN has no blend");
        for bad in ["1.5", "-0.1", "nan"] {
            let e = Config::parse(&shipped().replace("cnn_blend = 0.0", &format!("cnn_blend = {bad}")), p).unwrap_err().to_string();
            assert!(e.contains("policy.cnn_blend") && e.contains("[0, 1]"), "{bad}: {e}");
        }
        let e = Config::parse(&shipped().replace("cnn_blend = 0.0", "cnn_blend = 0.5").replace("kind = \"cnn_lstm\"", "kind = \"cnn\""), p).unwrap_err().to_string();
        assert!(e.contains("policy.cnn_blend") && e.contains("kind \"cnn_lstm\""), "{e}");
        let e = Config::parse(&shipped().replace("cnn_blend = 0.0", "cnn_blend = 0.5").replace("startup = \"cnn_fallback\"", "startup = \"repeat_first\""), p).unwrap_err().to_string();
        assert!(e.contains("policy.cnn_blend") && e.contains("repeat_first"), "{e}");
        assert_eq!(Config::parse(&shipped().replace("cnn_blend = 0.0", ""), p).unwrap().cnn_blend, 0.0);
        let e = Config::parse(&shipped().replace("release_rad = 0.35", "release_rad = 1.5"), p).unwrap_err().to_string();
        assert!(e.contains("rotation_shim.release_rad") && e.contains("1.5") && e.contains("less than rotation_shim.engage_rad (1.2)"), "{e}");
        let e = Config::parse(&shipped().replace("\nw = 1.2", "\nw = 3.5"), p).unwrap_err().to_string();
        assert!(e.contains("rotation_shim.w") && e.contains("3.5") && e.contains("limits.w_max"), "{e}");
        let c = Config::parse(&shipped().replacen("enabled = false               # off: on the BARN", "enabled = true # on: on the BARN", 1), p).unwrap();
        assert!(c.rotation_shim.enabled);
    }

    #[test]
    fn the_shipped_progress_and_recovery_settings_are_the_core_defaults() {
        let c = Config::load(&shipped_path()).unwrap();
        assert_eq!(c.progress, ProgressConfig::default());
        assert_eq!(c.recovery, RecoveryConfig::default());
        assert!(!c.recovery.backs_up(), "the back-up is shipped off (README: measured no gain)");
        assert_eq!(c.rotation_shim, crate::core::rotation_shim::RotationShimConfig::default());
        assert!(!c.rotation_shim.enabled, "the rotation shim is shipped off (README: it lost BARN-like tune worlds)");
    }

    #[test]
    fn the_route_map_is_loaded_relative_to_the_config_and_a_bad_one_is_refused() {
        let dir = std::env::temp_dir().join(format!("e2enav_config_map_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = dir.join("robot/runtime.toml");
        let map = OccupancyGrid { resolution: 0.1, origin: e2enav_planning::Vec2::new(-1.0, 2.0), width: 30, height: 20, occupied: (0..600).map(|i| i % 7 == 0).collect() };
        map.write(&dir.join("maps/floor.yaml")).unwrap();
        std::fs::create_dir_all(dir.join("robot")).unwrap();
        assert_eq!(Config::parse(&shipped(), &cfg).unwrap().route_map.map(|m| m.path), None, "the shipped config has none");
        let with = |m: &str| Config::parse(&shipped().replace("map = \"\"", &format!("map = {m:?}")), &cfg);
        let got = with("../maps/floor.yaml").unwrap().route_map.expect("a prior map");
        assert_eq!(got.path, dir.join("robot/../maps/floor.yaml"));
        assert_eq!(*got.grid, map);
        let e = with("../maps/none.yaml").unwrap_err().to_string();
        assert!(e.contains("runtime.toml") && e.contains("route.map") && e.contains("none.yaml") && e.contains("cannot read"), "{e}");
        std::fs::write(dir.join("maps/floor.yaml"), "image: floor.pgm\nresolution: -1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\n").unwrap();
        let e = with("../maps/floor.yaml").unwrap_err().to_string();
        assert!(e.contains("route.map") && e.contains("field `resolution`"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
