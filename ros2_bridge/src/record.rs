//! `record-demo`'s core: the thesis's data synchroniser (Fig. 4.1) for live ROS 2 streams.
//! Pure: no DDS, no clock; the caller hands in every message with its arrival time.
//!
//! One frame per scan (decimated to the models' 5 Hz when the lidar is faster), with
//! - the scan as the model sees it (already adapted to 360 × 1° by [`crate::scan::adapt`]);
//! - the goal relative to the robot, from the odometry nearest in stamp to the scan (at most
//!   [`RecorderConfig::max_odom_skew_ns`] apart) and the goal in force at the scan's stamp;
//! - as its label, **the command in force for the scan**: the newest command received by the
//!   middle of the scan's period (arrival + period / 2). A planner that answers each scan within
//!   half a period is labelled with its answer; a joystick streaming at any rate with what it
//!   commanded while the scan was current. A command older than `max_command_age_ns` there is
//!   no command (nothing is driving): the frame is dropped and counted.
//!
//! A new goal starts a new episode (its first frame is step 0: start-up frames are flagged
//! as `collect` flags them). A scan missing from the 5 Hz sequence (best-effort delivery)
//! advances the step count by the gap and is counted; nothing is made up for it.

use std::collections::VecDeque;

use e2enav_dataset::{frame_flags, min_valid_range, Frames};
use e2enav_msgs::frames::goal_in_robot_frame;
use e2enav_msgs::wire::BEAMS;

use crate::goal::Pose2;

/// How frames are cut from the streams.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecorderConfig {
    /// The frame period (the models' 5 Hz: 200 ms).
    pub period_ns: u64,
    /// A command older than this at the middle of a scan's period does not label it.
    pub max_command_age_ns: u64,
    /// Odometry further than this from the scan's stamp does not place it.
    pub max_odom_skew_ns: u64,
    /// The model's valid range interval (the near-obstacle flag counts returns inside it).
    pub range_min: f64,
    pub range_max: f64,
    /// Stored in `world.npy`.
    pub world_id: u8,
    /// The first episode's id in `episode.npy`.
    pub episode_base: i32,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self { period_ns: 200_000_000, max_command_age_ns: 500_000_000, max_odom_skew_ns: 100_000_000, range_min: 0.12, range_max: 3.5, world_id: 0, episode_base: 0 }
    }
}

/// What the recorder did with what came in.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecordStats {
    pub scans_in: u64,
    pub frames: u64,
    pub episodes: u64,
    /// Scans skipped to keep the 5 Hz frame rate (a faster lidar).
    pub decimated: u64,
    pub dropped_no_goal: u64,
    pub dropped_no_command: u64,
    pub dropped_no_odom: u64,
    /// Frames missing from the 5 Hz sequence inside an episode (scans lost on the way).
    pub missing_frames: u64,
    /// Scans whose stamp went backwards (a restarted clock): they start a new episode.
    pub clock_restarts: u64,
}

#[derive(Debug, Clone)]
struct PendingScan {
    ranges: [f32; BEAMS],
    stamp_ns: u64,
    /// Arrival + period / 2: the command in force then labels it.
    due_ns: u64,
}

#[derive(Debug, Clone, Copy)]
struct Episode {
    id: i32,
    goal_id: u64,
    first_stamp_ns: u64,
    last_stamp_ns: u64,
    step: u64,
}

/// Goals, odometry and commands kept for matching (bounded: older entries fall out).
const GOALS_KEPT: usize = 4;
const ODOM_KEPT: usize = 64;
const COMMANDS_KEPT: usize = 64;

#[derive(Debug)]
pub struct DemoRecorder {
    cfg: RecorderConfig,
    frames: Frames,
    stats: RecordStats,
    pending: Option<PendingScan>,
    /// (goal id, pose in odom, valid from this stamp on)
    goals: VecDeque<(u64, Pose2, u64)>,
    /// (stamp, pose, measured (v, ω): the odometry's twist)
    odom: VecDeque<(u64, Pose2, [f32; 2])>,
    /// (arrival, v, ω)
    commands: VecDeque<(u64, f64, f64)>,
    episode: Option<Episode>,
    last_accepted_stamp: Option<u64>,
    newest_scan_stamp: u64,
}

impl DemoRecorder {
    pub fn new(cfg: RecorderConfig) -> Self {
        Self {
            cfg,
            frames: Frames::default(),
            stats: RecordStats::default(),
            pending: None,
            goals: VecDeque::with_capacity(GOALS_KEPT),
            odom: VecDeque::with_capacity(ODOM_KEPT),
            commands: VecDeque::with_capacity(COMMANDS_KEPT),
            episode: None,
            last_accepted_stamp: None,
            newest_scan_stamp: 0,
        }
    }

    pub fn stats(&self) -> RecordStats {
        self.stats
    }

    pub fn frames(&self) -> &Frames {
        &self.frames
    }

    /// The goal (in odom) `id` from the stamp `stamp_ns` on. The same id again updates its
    /// pose (a map-frame goal moved by a new map → odom). A zero stamp (`ros2 topic pub`
    /// leaves it so) counts from the newest scan seen.
    pub fn on_goal(&mut self, id: u64, pose: Pose2, stamp_ns: u64) {
        if let Some(g) = self.goals.iter_mut().find(|g| g.0 == id) {
            g.1 = pose;
            return;
        }
        let from = if stamp_ns == 0 { self.newest_scan_stamp } else { stamp_ns };
        if self.goals.len() == GOALS_KEPT {
            self.goals.pop_front();
        }
        self.goals.push_back((id, pose, from));
    }

    /// Odometry: the pose and the measured velocity (twist: linear x, angular z), which each
    /// frame records beside its label (`velocity.npy`).
    pub fn on_odom(&mut self, stamp_ns: u64, pose: Pose2, v: f64, w: f64) {
        if self.odom.len() == ODOM_KEPT {
            self.odom.pop_front();
        }
        self.odom.push_back((stamp_ns, pose, [v as f32, w as f32]));
    }

    pub fn on_command(&mut self, v: f64, w: f64, arrival_ns: u64) {
        if self.commands.len() == COMMANDS_KEPT {
            self.commands.pop_front();
        }
        self.commands.push_back((arrival_ns, v, w));
    }

    /// A scan (adapted to the model's beams), stamped by its source, arriving at `arrival_ns`.
    pub fn on_scan(&mut self, ranges: &[f32; BEAMS], stamp_ns: u64, arrival_ns: u64) {
        self.stats.scans_in += 1;
        // A scan that comes before the previous one's command time: settle that one first.
        if let Some(p) = self.pending.take() {
            self.finalize(p);
        }
        self.newest_scan_stamp = self.newest_scan_stamp.max(stamp_ns);
        if let Some(last) = self.last_accepted_stamp {
            if stamp_ns >= last && stamp_ns - last < self.cfg.period_ns * 3 / 4 {
                self.stats.decimated += 1;
                return;
            }
        }
        self.last_accepted_stamp = Some(stamp_ns);
        self.pending = Some(PendingScan { ranges: *ranges, stamp_ns, due_ns: arrival_ns.saturating_add(self.cfg.period_ns / 2) });
    }

    /// When the pending scan's label is due (the caller's next wake-up), if one waits.
    pub fn due_ns(&self) -> Option<u64> {
        self.pending.as_ref().map(|p| p.due_ns)
    }

    /// Settle the pending scan once its command time has passed.
    pub fn poll(&mut self, now_ns: u64) {
        if self.pending.as_ref().is_some_and(|p| now_ns >= p.due_ns) {
            let p = self.pending.take().expect("checked");
            self.finalize(p);
        }
    }

    /// Settle what is pending (the streams ended) and hand the frames over.
    pub fn finish(mut self) -> (Frames, RecordStats) {
        if let Some(p) = self.pending.take() {
            self.finalize(p);
        }
        (self.frames, self.stats)
    }

    fn finalize(&mut self, p: PendingScan) {
        let Some(&(goal_id, goal, _)) = self.goals.iter().rev().find(|g| g.2 <= p.stamp_ns) else {
            self.stats.dropped_no_goal += 1;
            return;
        };
        let Some(&(_, pose, velocity)) = self.odom.iter().filter(|o| o.0.abs_diff(p.stamp_ns) <= self.cfg.max_odom_skew_ns).min_by_key(|o| o.0.abs_diff(p.stamp_ns)) else {
            self.stats.dropped_no_odom += 1;
            return;
        };
        let Some(&(_, v, w)) = self.commands.iter().rev().find(|c| c.0 <= p.due_ns).filter(|c| p.due_ns - c.0 <= self.cfg.max_command_age_ns) else {
            self.stats.dropped_no_command += 1;
            return;
        };
        let period = self.cfg.period_ns as f64;
        let episode = match self.episode {
            Some(mut e) if e.goal_id == goal_id && p.stamp_ns > e.last_stamp_ns => {
                let steps = (((p.stamp_ns - e.last_stamp_ns) as f64 / period).round() as u64).max(1);
                self.stats.missing_frames += steps - 1;
                e.step += steps;
                e.last_stamp_ns = p.stamp_ns;
                e
            }
            prev => {
                if prev.is_some_and(|e| e.goal_id == goal_id) {
                    self.stats.clock_restarts += 1;
                }
                let id = self.cfg.episode_base.saturating_add(self.stats.episodes as i32);
                self.stats.episodes += 1;
                Episode { id, goal_id, first_stamp_ns: p.stamp_ns, last_stamp_ns: p.stamp_ns, step: 0 }
            }
        };
        self.episode = Some(episode);
        let g = goal_in_robot_frame((pose.x, pose.y, pose.theta), (goal.x, goal.y, goal.theta)).map(|x| x as f32);
        let flags = frame_flags(w, episode.step, min_valid_range(&p.ranges, self.cfg.range_min, self.cfg.range_max), false);
        let t = (p.stamp_ns - episode.first_stamp_ns) as f64 * 1e-9;
        self.frames.push(&p.ranges, g, [v as f32, w as f32], velocity, episode.id, episode.step as i32, t as f32, self.cfg.world_id, flags);
        self.stats.frames += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use e2enav_dataset::{FLAG_HARD_TURN, FLAG_STARTUP};

    const MS: u64 = 1_000_000;

    fn scan(r: f32) -> [f32; BEAMS] {
        [r; BEAMS]
    }

    /// A recorder with a goal 2 m ahead from t = 0 and odometry at the origin every 50 ms
    /// for 3 s (no more than it keeps).
    fn rec() -> DemoRecorder {
        let mut r = DemoRecorder::new(RecorderConfig::default());
        r.on_goal(1, Pose2 { x: 2.0, y: 0.0, theta: 0.0 }, 0);
        for k in 0..ODOM_KEPT as u64 {
            r.on_odom(k * 50 * MS, Pose2::default(), 0.1, -0.2);
        }
        r
    }

    #[test]
    fn each_scan_is_labelled_with_the_command_in_force_at_the_middle_of_its_period() {
        let mut r = rec();
        // A planner answering each scan 20 ms after it; the next answer comes 200 ms later.
        for k in 0..3u64 {
            let t = k * 200 * MS;
            r.on_scan(&scan(1.0), t, t + MS);
            r.on_command(0.1 * (k + 1) as f64, 0.0, t + 20 * MS);
            r.poll(t + 150 * MS);
        }
        let (f, s) = r.finish();
        assert_eq!(s.frames, 3);
        assert_eq!(f.cmd, vec![0.1, 0.0, 0.2, 0.0, 0.3f32, 0.0]);
        // The odometry's twist nearest each scan, beside the label.
        assert_eq!(f.velocity, [0.1f32, -0.2].repeat(3));
        assert_eq!(f.step, vec![0, 1, 2]);
        assert_eq!(f.goal[..3], [2.0, 0.0, 0.0]);
        assert!(f.flags.iter().all(|&x| x & FLAG_STARTUP != 0));
        assert!((f.sim_time[2] - 0.4).abs() < 1e-6);
    }

    #[test]
    fn a_command_arriving_after_the_scans_mid_period_labels_the_next_scan_not_this_one() {
        let mut r = rec();
        r.on_command(0.05, 0.9, 0);
        r.on_scan(&scan(1.0), 200 * MS, 200 * MS);
        r.on_command(0.2, 0.0, 320 * MS); // after 200 + 100 ms
        r.poll(330 * MS);
        r.on_scan(&scan(1.0), 400 * MS, 400 * MS);
        let (f, _) = r.finish();
        assert_eq!(f.cmd, vec![0.05, 0.9, 0.2, 0.0]);
        assert_eq!(f.flags[0] & FLAG_HARD_TURN, FLAG_HARD_TURN);
    }

    #[test]
    fn nothing_driving_no_goal_or_no_odometry_drops_the_frame_and_counts_it() {
        let mut r = DemoRecorder::new(RecorderConfig::default());
        r.on_command(0.1, 0.0, 0);
        r.on_scan(&scan(1.0), 0, 0); // no goal yet
        r.on_goal(1, Pose2 { x: 1.0, ..Pose2::default() }, 100 * MS);
        r.on_scan(&scan(1.0), 200 * MS, 200 * MS); // no odometry near 200 ms
        r.on_odom(400 * MS, Pose2::default(), 0.0, 0.0);
        r.on_scan(&scan(1.0), 400 * MS, 400 * MS); // the last command is 0.5 s old at 500 ms: still in force
        r.on_odom(600 * MS, Pose2::default(), 0.0, 0.0);
        r.on_scan(&scan(1.0), 600 * MS, 600 * MS); // 0.7 s old at 700 ms: nothing drives
        let (f, s) = r.finish();
        assert_eq!((s.dropped_no_goal, s.dropped_no_odom, s.dropped_no_command, s.frames), (1, 1, 1, 1));
        assert_eq!(f.len(), 1);
    }

    #[test]
    fn a_new_goal_starts_a_new_episode_even_when_it_arrives_after_the_episodes_first_scan() {
        let mut r = rec();
        for k in 0..4u64 {
            let t = k * 200 * MS;
            if k == 2 {
                // The simulator stamps episode 2's goal with its first scan's time; over DDS
                // the goal comes in just after that scan.
                r.on_scan(&scan(1.0), t, t);
                r.on_goal(2, Pose2 { x: 0.0, y: 1.0, theta: 0.0 }, t);
            } else {
                r.on_scan(&scan(1.0), t, t);
            }
            r.on_command(0.1, 0.0, t + MS);
            r.poll(t + 100 * MS);
        }
        let (f, s) = r.finish();
        assert_eq!(s.episodes, 2);
        assert_eq!(f.episode, vec![0, 0, 1, 1]);
        assert_eq!(f.step, vec![0, 1, 0, 1]);
        assert_eq!(&f.goal[6..9], &[0.0, 1.0, 0.0]);
    }

    #[test]
    fn a_faster_lidar_is_decimated_to_5_hz_and_a_lost_scan_is_a_counted_gap() {
        let mut r = rec();
        for k in 0..10u64 {
            let t = k * 100 * MS; // 10 Hz
            if k == 4 {
                continue; // lost on the way (the 5 Hz frame at 400 ms)
            }
            r.on_command(0.1, 0.0, t);
            r.on_scan(&scan(1.0), t, t);
            r.poll(t + 100 * MS);
        }
        let (f, s) = r.finish();
        // Taken: 0, 200, 500 (the first ≥ 150 ms after 200), 700, 900.
        assert_eq!(f.step, vec![0, 1, 3, 4, 5]);
        assert_eq!((s.decimated, s.missing_frames), (4, 1));
    }
}
