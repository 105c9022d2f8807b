//! File formats shared by sim_bridge (writer) and the evaluation (reader): per-episode
//! reports and per-step traces, as JSON lines. Defined once, like the wire contract.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path} line {line}: {source}")]
    Line { path: PathBuf, line: usize, source: serde_json::Error },
}

/// Read a JSON-lines file (one record per line; blank lines skipped). An error names the
/// file and the line.
pub fn read_json_lines<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<Vec<T>, ReadError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReadError::Io { path: path.to_path_buf(), source })?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| serde_json::from_str(l).map_err(|source| ReadError::Line { path: path.to_path_buf(), line: i + 1, source }))
        .collect()
}

/// The goal a DAgger label steers to: `sim_bridge serve --dagger-label-goal` (which `e2enav
/// eval --dagger-label-goal` passes through) and `label_goal` in a rollout's `meta.json`. One
/// definition, as the command line between the two processes is part of their contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelGoal {
    /// The episode's goal, as the simulator gave it.
    #[default]
    Real,
    /// The goal the runtime fed its policy on that step (`<ns>/policy_goal`: the route layer's
    /// subgoal), so the label and the recorded goal input agree with what the network saw.
    /// Where that step has no (finite) policy goal, or no path at the expert's clearance leads to it,
    /// the step is labelled toward the real goal (both counted in `meta.json`).
    Policy,
}

impl LabelGoal {
    pub const ALL: [LabelGoal; 2] = [LabelGoal::Real, LabelGoal::Policy];

    /// The command-line (and `meta.json`) spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            LabelGoal::Real => "real",
            LabelGoal::Policy => "policy",
        }
    }
}

impl std::fmt::Display for LabelGoal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for LabelGoal {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|g| g.as_str() == s).ok_or_else(|| format!("label goal {s:?}: expected `real` or `policy`"))
    }
}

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
    /// Any-angle (Theta*) shortest path from start to goal for the footprint (m): the
    /// reference of SPL and of the BARN score.
    pub shortest_path_m: f64,
    /// 8-connected grid (A*) path length (m), for comparison: up to 8 % longer.
    #[serde(default)]
    pub grid_path_m: f64,
    /// Simulated time of the robot's first motion (s); `None` if it never moved.
    #[serde(default)]
    pub first_motion_s: Option<f64>,
    pub start: [f64; 3],
    pub goal: [f64; 3],
    pub final_pose: [f64; 3],
    pub spun_at_goal: bool,
    pub rotation_in_goal_rad: f64,
    pub sum_abs_dw: f64,
    pub missed_commands: u32,
    /// Steps driven by a command whose controller said it lacked an input (`NoGoal`, `Stale`):
    /// in lockstep that is plumbing (a subscription not connected), not a decision.
    #[serde(default)]
    pub unready_commands: u32,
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
/// Steps at the start of each episode that count as start-up (the CNN-LSTM window fills).
pub const STARTUP_STEPS: u64 = 8;
/// Episodes (from the first) for which an evaluation trace carries the expert's command on
/// every step, for the learned-vs-expert plots and tables; later episodes carry it for the
/// first [`STARTUP_STEPS`] only. The DWA expert per step would otherwise cost most of the
/// sim's time in lockstep.
pub const TRACE_EXPERT_EPISODES: u64 = 6;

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
    /// What the expert would command in this state; absent where the sim did not compute it
    /// (see [`TRACE_EXPERT_EPISODES`]).
    #[serde(default)]
    pub v_expert: Option<f64>,
    #[serde(default)]
    pub w_expert: Option<f64>,
    pub min_range: f64,
}

/// The route layer's files, written by `e2enav run` (`--telemetry`, `--plans`) and read by
/// the plots: which subgoal the policy got on each tick, and each path the planner delivered.
/// Goal ids: `sim_bridge serve` gives episode k the goal id k + 1.
///
/// The part of a telemetry line (one per tick) that the route plot reads.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SubgoalLine {
    pub tick: u64,
    pub goal_id: u64,
    /// The goal the policy got, odom frame: the route layer's subgoal, or the goal itself.
    pub policy_goal_odom: [f64; 3],
    /// What produced the command; `none`: the policy did not run (no goal, stale or bad
    /// input, a failed goal), and `policy_goal_odom` means nothing.
    pub source: String,
}

/// One delivered plan (a line of `--plans`): odom-frame points from the robot to the goal,
/// thinned to about [`PLAN_POINT_SPACING_M`] apart (both ends kept).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PlanLine {
    /// The tick it arrived on (as in the telemetry lines).
    pub tick: u64,
    pub goal_id: u64,
    pub points: Vec<[f64; 2]>,
}

/// Spacing of the points a plan line keeps (m): a 10 m path takes 50 points, not a point
/// per 5 cm cell, and a polyline through them strays less than 2 cm from the path round a
/// 0.3 m bend.
pub const PLAN_POINT_SPACING_M: f64 = 0.2;

/// Outcome counts and path metrics over a set of episode reports (definitions in
/// `../shared/REFERENCE.md`; SPL = (1/N) Σ Sᵢ · lᵢ / max(pᵢ, lᵢ)).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Summary {
    pub episodes: usize,
    pub success_rate: f64,
    pub collision_rate: f64,
    pub timeout_rate: f64,
    pub no_progress_rate: f64,
    pub mean_time_to_goal_s: f64,
    pub mean_path_length_m: f64,
    pub spl: f64,
    pub spun_at_goal: usize,
}

pub fn summarize(reports: &[EpisodeReport]) -> Summary {
    let n = reports.len().max(1) as f64;
    let rate = |o: &str| reports.iter().filter(|r| r.outcome == o).count() as f64 / n;
    let ok: Vec<&EpisodeReport> = reports.iter().filter(|r| r.outcome == "success").collect();
    let m = ok.len().max(1) as f64;
    Summary {
        episodes: reports.len(),
        success_rate: rate("success"),
        collision_rate: rate("collision"),
        timeout_rate: rate("timeout"),
        no_progress_rate: rate("no_progress"),
        mean_time_to_goal_s: ok.iter().map(|r| r.sim_time_s).sum::<f64>() / m,
        mean_path_length_m: ok.iter().map(|r| r.path_length_m).sum::<f64>() / m,
        spl: ok.iter().map(|r| r.shortest_path_m / r.path_length_m.max(r.shortest_path_m).max(1e-9)).sum::<f64>() / n,
        spun_at_goal: reports.iter().filter(|r| r.spun_at_goal).count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_goal_spellings_round_trip_on_the_command_line_and_in_json() {
        for g in LabelGoal::ALL {
            assert_eq!(g.as_str().parse::<LabelGoal>(), Ok(g));
            assert_eq!(serde_json::to_string(&g).unwrap(), format!("\"{}\"", g.as_str()));
        }
        let e = "Policy".parse::<LabelGoal>().unwrap_err();
        assert!(e.contains("\"Policy\"") && e.contains("`real` or `policy`"), "{e}");
    }

    #[test]
    fn json_lines_errors_name_file_and_line() {
        let dir = std::env::temp_dir().join(format!("e2enav_msgs_jsonl_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.jsonl");
        std::fs::write(&p, "[1,2]\n\n[3]\nnot json\n").unwrap();
        let e = read_json_lines::<Vec<u32>>(&p).unwrap_err().to_string();
        assert!(e.contains("t.jsonl") && e.contains("line 4"), "{e}");
        std::fs::write(&p, "[1,2]\n\n[3]\n").unwrap();
        assert_eq!(read_json_lines::<Vec<u32>>(&p).unwrap(), vec![vec![1, 2], vec![3]]);
        let e = read_json_lines::<Vec<u32>>(&dir.join("absent.jsonl")).unwrap_err().to_string();
        assert!(e.contains("absent.jsonl"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
