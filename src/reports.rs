//! File formats shared by sim_bridge (writer) and the evaluation (reader): per-episode
//! reports and per-step traces, as JSON lines. Defined once, like the wire contract.

use serde::{Deserialize, Serialize};

/// One episode as `sim_bridge` reports it (a line of `serve --report`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeReport {
    pub world: String,
    pub episode: u64,
    pub hard: bool,
    pub outcome: String,
    pub steps: u64,
    pub sim_time_s: f64,
    pub path_length_m: f64,
    pub shortest_path_m: f64,
    pub start: [f64; 3],
    pub goal: [f64; 3],
    pub final_pose: [f64; 3],
    pub spun_at_goal: bool,
    pub rotation_in_goal_rad: f64,
    pub sum_abs_dw: f64,
    pub missed_commands: u32,
    /// Start-up steps (first 8) whose command differs from the expert's in the same state by
    /// more than 0.1 m/s or 0.8 rad/s (filled from the trace).
    #[serde(default)]
    pub startup_errors: u32,
    /// Mean |ω − ω_expert| over the first 8 steps (rad/s).
    #[serde(default)]
    pub startup_w_error: f64,
}

/// One step of a `sim_bridge` trace (a line of `serve --trace`): pose, the command applied
/// (`None` when none arrived) and what the expert would command in the same state.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TraceStep {
    pub episode: u64,
    pub step: u64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: Option<f64>,
    pub w: Option<f64>,
    pub status: Option<u32>,
    pub v_expert: f64,
    pub w_expert: f64,
    pub min_range: f64,
}
