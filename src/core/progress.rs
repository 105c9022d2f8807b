//! The progress checker: while a goal is active and its position not yet reached, the robot
//! must get at least `min_progress_m` closer to the goal than it has ever been within every
//! `progress_window_s`. (nav2's `SimpleProgressChecker` asks only for that much displacement; a
//! robot circling in a dead end passes such a check forever — `tests/stuck_robot.rs` saw it — so
//! ours measures approach.) A window without progress is a stall: the route layer replans and
//! the policy starts afresh (its window of past frames cleared, the start-up path again). After
//! `max_replans` stalls on one goal the checker latches `failed` and the robot stops until a new
//! goal arrives — a stuck robot never turns or circles forever. Pure: the caller passes the
//! time and the distance to the goal.

use serde::Serialize;

/// Validated `[progress_checker]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProgressConfig {
    pub enabled: bool,
    /// Required approach (m) beyond the closest the robot has been to the goal …
    pub min_progress_m: f64,
    /// … within this time (ns, on the loop's clock).
    pub window_ns: u64,
    /// Stalls allowed per goal before the goal counts as failed.
    pub max_replans: u32,
}

impl Default for ProgressConfig {
    fn default() -> Self {
        Self { enabled: true, min_progress_m: 0.1, window_ns: 10_000_000_000, max_replans: 6 }
    }
}

/// What one update says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// Moving, or within the window.
    Ok,
    /// A window passed without progress: replan (or restart the policy). The count so far.
    Stalled { stalls: u32 },
    /// More stalls than allowed on this goal: stop (latched until the goal changes).
    Failed,
}

/// Why the checker failed a goal, for the operator and the telemetry.
pub const FAILED_REASON: &str = "no progress: moved less than min_progress_m within progress_window_s more than max_replans times";

#[derive(Debug, Clone, Default)]
pub struct ProgressChecker {
    /// (time, distance to the goal) of the last progress; `None` until the first update.
    anchor: Option<(u64, f64)>,
    stalls: u32,
    failed: bool,
}

impl ProgressChecker {
    /// A new goal: start over.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Stalls on the current goal.
    pub fn stalls(&self) -> u32 {
        self.stalls
    }

    pub fn failed(&self) -> bool {
        self.failed
    }

    /// Not checking (the goal's position is reached and the robot turns to its heading, or the
    /// goal is reached): the window restarts when checking resumes.
    pub fn pause(&mut self) {
        self.anchor = None;
    }

    /// One tick at `now_ns` with the robot `distance` (m) from the goal.
    pub fn update(&mut self, cfg: &ProgressConfig, now_ns: u64, distance: f64) -> Progress {
        if !cfg.enabled {
            return Progress::Ok;
        }
        if self.failed {
            return Progress::Failed;
        }
        let Some((t0, best)) = self.anchor else {
            self.anchor = Some((now_ns, distance));
            return Progress::Ok;
        };
        if distance <= best - cfg.min_progress_m {
            self.anchor = Some((now_ns, distance));
            return Progress::Ok;
        }
        if now_ns.saturating_sub(t0) < cfg.window_ns {
            return Progress::Ok;
        }
        self.stalls += 1;
        // A new window; the robot still has to beat its best distance.
        self.anchor = Some((now_ns, best));
        if self.stalls > cfg.max_replans {
            self.failed = true;
            Progress::Failed
        } else {
            Progress::Stalled { stalls: self.stalls }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn approaching_robots_pass_stuck_ones_stall_then_fail_and_stay_failed() {
        let cfg = ProgressConfig { enabled: true, min_progress_m: 0.1, window_ns: 10 * S, max_replans: 2 };
        let mut p = ProgressChecker::default();
        // Approaching at 0.05 m/s: 0.1 m closer every 2 s, never a stall.
        for k in 0..100u64 {
            assert_eq!(p.update(&cfg, k * S, 20.0 - 0.05 * k as f64), Progress::Ok, "t = {k} s");
        }
        // Then stuck (turning in place, or circling: the distance to the goal does not shrink);
        // getting to 10 m was progress, so the first window starts at t0.
        let t0 = 100 * S;
        let mut seen = Vec::new();
        for k in 0..=40u64 {
            let circling = 10.0 + 0.3 * (k as f64).sin().abs();
            let r = p.update(&cfg, t0 + k * S, circling);
            if r != Progress::Ok {
                seen.push((k, r));
            }
        }
        assert_eq!(&seen[..3], &[(10, Progress::Stalled { stalls: 1 }), (20, Progress::Stalled { stalls: 2 }), (30, Progress::Failed)], "{seen:?}");
        assert!(seen[3..].iter().all(|(_, r)| *r == Progress::Failed));
        assert!(p.failed());
        // Moving again does not undo a failure; a new goal does.
        assert_eq!(p.update(&cfg, t0 + 41 * S, 5.0), Progress::Failed);
        p.reset();
        assert_eq!(p.update(&cfg, t0 + 42 * S, 5.0), Progress::Ok);
        assert_eq!(p.stalls(), 0);
    }

    #[test]
    fn jitter_below_the_threshold_is_no_progress_and_a_pause_restarts_the_window() {
        let cfg = ProgressConfig { enabled: true, min_progress_m: 0.1, window_ns: 10 * S, max_replans: 0 };
        let mut p = ProgressChecker::default();
        for k in 0..10u64 {
            let wiggle = if k % 2 == 0 { 3.04 } else { 2.96 };
            assert_eq!(p.update(&cfg, k * S, wiggle), Progress::Ok);
            if k == 5 {
                // Aligning at the goal: not checked.
                p.pause();
            }
        }
        // The window restarted at 6 s.
        assert_eq!(p.update(&cfg, 15 * S, 3.0), Progress::Ok);
        assert_eq!(p.update(&cfg, 16 * S, 3.0), Progress::Failed);
        let off = ProgressConfig { enabled: false, ..cfg };
        let mut q = ProgressChecker::default();
        assert!((0..100u64).all(|k| q.update(&off, k * S, 3.0) == Progress::Ok));
    }
}
