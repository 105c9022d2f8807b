//! The back-up recovery (nav2's `BackUp` behaviour): when the progress checker reports a stall,
//! the robot first reverses straight back by `backup_distance_m` at `backup_speed`, then the
//! policy starts afresh. A robot wedged nose-first in a gap between obstacles, where every
//! forward command meets the collision stop and the escape turn finds no free heading, gets the
//! room to turn again. The policy itself never reverses (it was never shown a reverse command:
//! `limits.v_min = 0`); only this stage does, and only while the corridor behind the footprint
//! is clear (the guards' `reverse` check). The manoeuvre ends when the distance is covered, when
//! the corridor behind holds a return, or after twice the time it should take (a base that does
//! not move), whichever comes first. Pure: the caller passes the time and the pose.

use serde::Serialize;

/// Validated `[recovery]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RecoveryConfig {
    /// Reverse this far (m) on a stall; 0 = no recovery (the stall only restarts the policy).
    pub backup_distance: f64,
    /// … at this speed (m/s, positive; the command is −speed).
    pub backup_speed: f64,
    /// After a stall (and the back-up, if any) the policy's fallback drives this many ticks
    /// ([`crate::core::policy::Policy::hand_over`]: the CNN-LSTM's start-up CNN); 0 = off.
    pub fallback_ticks: u32,
}

impl Default for RecoveryConfig {
    fn default() -> Self {
        Self { backup_distance: 0.0, backup_speed: 0.1, fallback_ticks: 0 }
    }
}

impl RecoveryConfig {
    /// Whether a stall backs the robot out (the hand-over is [`Self::fallback_ticks`]).
    pub fn backs_up(&self) -> bool {
        self.backup_distance > 0.0 && self.backup_speed > 0.0
    }

    /// The time the manoeuvre may take before it counts as done (ns): twice its nominal time.
    fn time_budget_ns(&self) -> u64 {
        (2.0 * self.backup_distance / self.backup_speed * 1e9).round() as u64
    }
}

/// What the stage asks for this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RecoveryStep {
    /// No recovery running: the policy drives.
    Idle,
    /// Reverse at this velocity (m/s, negative), no turning.
    Reverse(f64),
}

/// Why the last back-up ended (telemetry and tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackUpEnd {
    /// The distance was covered.
    Done,
    /// The corridor behind held a return.
    Blocked,
    /// Twice the nominal time passed without covering the distance.
    TimedOut,
}

#[derive(Debug, Clone, Default)]
pub struct BackUp {
    /// Start pose (x, y) and time of the manoeuvre in progress.
    active: Option<((f64, f64), u64)>,
    /// Back-ups started, and how the last one ended.
    pub started: u64,
    pub last_end: Option<BackUpEnd>,
}

impl BackUp {
    /// A new goal: no recovery in progress.
    pub fn reset(&mut self) {
        self.active = None;
    }

    pub fn active(&self) -> bool {
        self.active.is_some()
    }

    /// A stall at `now_ns` with the robot at `pos`: start backing up (if configured).
    pub fn start(&mut self, cfg: &RecoveryConfig, now_ns: u64, pos: (f64, f64)) {
        if cfg.backs_up() {
            self.active = Some((pos, now_ns));
            self.started += 1;
        }
    }

    /// The guards found the corridor behind occupied: the manoeuvre ends here.
    pub fn blocked(&mut self) {
        if self.active.take().is_some() {
            self.last_end = Some(BackUpEnd::Blocked);
        }
    }

    /// One tick at `now_ns` with the robot at `pos`.
    pub fn step(&mut self, cfg: &RecoveryConfig, now_ns: u64, pos: (f64, f64)) -> RecoveryStep {
        let Some((start, t0)) = self.active else { return RecoveryStep::Idle };
        let moved = (pos.0 - start.0).hypot(pos.1 - start.1);
        let end = if moved >= cfg.backup_distance {
            Some(BackUpEnd::Done)
        } else if now_ns.saturating_sub(t0) >= cfg.time_budget_ns() {
            Some(BackUpEnd::TimedOut)
        } else {
            None
        };
        match end {
            Some(e) => {
                self.active = None;
                self.last_end = Some(e);
                RecoveryStep::Idle
            }
            None => RecoveryStep::Reverse(-cfg.backup_speed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn cfg() -> RecoveryConfig {
        RecoveryConfig { backup_distance: 0.15, backup_speed: 0.1, fallback_ticks: 0 }
    }

    #[test]
    fn reverses_until_the_distance_is_covered_then_hands_back() {
        let mut b = BackUp::default();
        assert_eq!(b.step(&cfg(), 0, (0.0, 0.0)), RecoveryStep::Idle, "nothing before a stall");
        b.start(&cfg(), 10 * S, (1.0, 2.0));
        assert!(b.active());
        // 0.1 m/s backwards along −x, 5 Hz: 0.02 m per tick.
        let mut ticks = 0;
        let mut x = 1.0;
        while let RecoveryStep::Reverse(v) = b.step(&cfg(), 10 * S + ticks * S / 5, (x, 2.0)) {
            assert_eq!(v, -0.1);
            x -= 0.02;
            ticks += 1;
            assert!(ticks < 20, "never ends");
        }
        // 0.15 m at 0.02 m per tick: the 8th tick sees 0.16 m covered.
        assert_eq!(ticks, 8);
        assert_eq!(b.last_end, Some(BackUpEnd::Done));
        assert!(!b.active());
        assert_eq!(b.started, 1);
    }

    #[test]
    fn a_base_that_does_not_move_times_out_and_a_blocked_rear_ends_it() {
        let mut b = BackUp::default();
        b.start(&cfg(), 0, (0.0, 0.0));
        // Nominal 1.5 s, budget 3 s.
        assert_eq!(b.step(&cfg(), 2 * S, (0.0, 0.0)), RecoveryStep::Reverse(-0.1));
        assert_eq!(b.step(&cfg(), 3 * S, (0.0, 0.0)), RecoveryStep::Idle);
        assert_eq!(b.last_end, Some(BackUpEnd::TimedOut));
        b.start(&cfg(), 5 * S, (0.0, 0.0));
        b.blocked();
        assert_eq!((b.active(), b.last_end), (false, Some(BackUpEnd::Blocked)));
        assert_eq!(b.step(&cfg(), 5 * S, (0.0, 0.0)), RecoveryStep::Idle);
    }

    #[test]
    fn switched_off_it_never_starts() {
        let mut b = BackUp::default();
        let off = RecoveryConfig { backup_distance: 0.0, ..cfg() };
        b.start(&off, 0, (0.0, 0.0));
        assert_eq!((b.active(), b.started, b.step(&off, 0, (0.0, 0.0))), (false, 0, RecoveryStep::Idle));
    }
}
