//! The simulation core: episodes (start, goal, outcome), the 200 ms step with command
//! timeout, and scan generation. Pure: no IPC and no clock; the server and the data
//! collector drive it. Same seed and same commands give identical results, bit for bit.
//!
//! Episodes: a world with `[[task]]`s runs task k mod N in episode k (unless
//! [`EpisodeConfig::use_tasks`] is off); otherwise a random collision-free start at rest and a
//! reachable goal at a distance in [`min_goal_distance`, `goal_radius`) are drawn. The draw is
//! bounded: a world where no such pair exists gives [`SimError::NoEpisode`] naming the world
//! and the distances, never an endless loop.
//!
//! [`min_goal_distance`]: EpisodeConfig::min_goal_distance

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::expert::{DwaParams, Expert};
use crate::geometry::{wrap_angle, Vec2};
use crate::grid::NavGrid;
use crate::lidar::LidarModel;
use crate::robot::{integrate, Limits, RobotState, BURGER_RADIUS};
use crate::world::{World, WorldSpec, SPAWN_CLEARANCE};
use e2enav_msgs::wire::{EpisodeState, BEAMS};

/// Why an episode could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("world {world}: no start/goal pair found in {tries} tries ({plans} of them passed the clearance checks and had no path): a start–goal distance in [{min_goal_distance}, {goal_radius}) m is asked for, starts and goals need {clearance:.3} m clearance, and the world is {width:.1} × {height:.1} m (diagonal {diagonal:.1} m); lower --min-goal-distance or --goal-radius, or use a larger world")]
    NoEpisode { world: String, min_goal_distance: f64, goal_radius: f64, clearance: f64, width: f64, height: f64, diagonal: f64, tries: u32, plans: u32 },
    #[error("world {world}: task[{task}]: the goal {goal:?} cannot be reached from the start {start:?} by the footprint (radius {radius} m + the expert's {margin} m margin)")]
    TaskUnreachable { world: String, task: usize, start: [f64; 3], goal: [f64; 3], radius: f64, margin: f64 },
}

/// Draws of a start/goal pair before a world is declared too small for the asked distances.
pub const MAX_EPISODE_TRIES: u32 = 200_000;
/// Of those, goals that pass the cheap checks and get planned (each an A* search).
pub const MAX_EPISODE_PLANS: u32 = 2_000;

/// Episode generation and outcome rules.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeConfig {
    /// Goals lie inside this circle around the start (thesis Fig 2.9: within lidar view).
    pub goal_radius: f64,
    pub min_goal_distance: f64,
    /// Success: within these tolerances and stopped (|v| < 0.02, |ω| < 0.1).
    pub xy_tolerance: f64,
    pub yaw_tolerance: f64,
    pub time_limit_s: f64,
    /// No progress: moved less than `progress_distance` in `progress_window_s` while outside
    /// the xy tolerance (nav2's progress checker). 0 = no such ending (BARN: time limit only).
    pub progress_window_s: f64,
    pub progress_distance: f64,
    /// Share of "hard" episodes: start close to an obstacle, facing it, goal behind.
    pub hard_share: f64,
    /// Clearance a start or goal keeps from obstacles (m).
    pub spawn_clearance: f64,
    /// Run a world's `[[task]]`s when it has any (off: random episodes everywhere).
    pub use_tasks: bool,
    /// Take the world's own `time_limit_s` when it sets one (off: `time_limit_s` always).
    pub world_time_limit: bool,
    /// Take the world's own `progress_window_s` when it sets one (off: `progress_window_s` always).
    pub world_progress_window: bool,
    /// Mix the world's name into its episode seeds (`--distinct-world-episodes`). Why: the
    /// stream otherwise depends on (seed, index) and `episode_salt` only, so generated worlds of
    /// one size (the BARN-like ones) all draw the same random starts and goals — 100 worlds × 3
    /// DAgger rollout episodes gave 5 distinct tasks. Off by default: every earlier run keeps its
    /// episodes.
    pub world_salted: bool,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            goal_radius: 3.0,
            min_goal_distance: 0.6,
            xy_tolerance: 0.25,
            yaw_tolerance: 0.25,
            time_limit_s: 60.0,
            progress_window_s: 10.0,
            progress_distance: 0.3,
            hard_share: 0.0,
            spawn_clearance: SPAWN_CLEARANCE,
            use_tasks: true,
            world_time_limit: true,
            world_progress_window: true,
            world_salted: false,
        }
    }
}

/// Simulator settings.
#[derive(Debug, Clone, Copy)]
pub struct SimConfig {
    /// Simulation step = scan period (s).
    pub step_dt: f64,
    pub substep: f64,
    /// No command for this long → the base stops (diff-drive cmd_vel_timeout).
    pub cmd_timeout: f64,
    pub limits: Limits,
    pub radius: f64,
    pub lidar: LidarModel,
    pub episode: EpisodeConfig,
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            step_dt: 0.2,
            substep: 0.02,
            cmd_timeout: 0.5,
            limits: Limits::BURGER,
            radius: BURGER_RADIUS,
            lidar: LidarModel::default(),
            episode: EpisodeConfig::default(),
            seed: 1,
        }
    }
}

/// One observation at the start of a step (what a robot's sensors publish).
#[derive(Debug, Clone, Copy)]
pub struct Observation {
    pub sim_time: f64,
    pub ranges: [f32; BEAMS],
    pub state: RobotState,
    pub goal: (f64, f64, f64),
}

pub use e2enav_msgs::files::EpisodeReport;

/// A running simulation of one world.
pub struct Sim {
    pub cfg: SimConfig,
    pub spec: WorldSpec,
    pub world: World,
    pub grid: NavGrid,
    static_grid: bool,
    pub state: RobotState,
    pub goal: (f64, f64, f64),
    pub episode: u64,
    pub hard: bool,
    pub step: u64,
    pub sim_time: f64,
    pub episode_state: EpisodeState,
    pub path_length: f64,
    /// Length of the any-angle shortest path from start to goal (m): SPL's reference.
    pub shortest_path: f64,
    /// Length of the 8-connected grid path (m), kept to show the bias of a grid reference.
    pub grid_path: f64,
    /// Simulated time at which the robot first moved (s): the BARN score's start of AT.
    pub first_motion: Option<f64>,
    pub start: RobotState,
    pub expert: Option<Expert>,
    rng: ChaCha8Rng,
    /// `cfg.seed`, or mixed with the world's `episode_salt`: what the episodes are drawn from.
    stream_seed: u64,
    last_cmd: (f64, f64),
    last_cmd_time: f64,
    progress_anchor: (f64, Vec2),
    entered_goal: bool,
    rotation_in_goal: f64,
    sum_abs_dw: f64,
    prev_w: f64,
    pub missed_commands: u32,
    /// Steps driven by a command that said its controller lacked an input (see the report's field).
    pub unready_commands: u32,
}

pub(crate) fn mix(a: u64, b: u64) -> u64 {
    // SplitMix64 finaliser over the pair: independent streams per (seed, episode).
    let mut z = a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_add(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `seed` mixed with a hash (FNV-1a) of `name`: a stream of its own per name, whatever the
/// names' lengths.
pub(crate) fn mix_name(seed: u64, name: &str) -> u64 {
    let h = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
    mix(seed, h)
}

impl Sim {
    pub fn new(spec: WorldSpec, mut cfg: SimConfig) -> Self {
        if cfg.episode.world_time_limit {
            if let Some(t) = spec.time_limit_s {
                cfg.episode.time_limit_s = t;
            }
        }
        if cfg.episode.world_progress_window {
            if let Some(t) = spec.progress_window_s {
                cfg.episode.progress_window_s = t;
            }
        }
        let stream_seed = match cfg.episode.world_salted {
            true => mix_name(spec.stream_seed(cfg.seed), &spec.name),
            false => spec.stream_seed(cfg.seed),
        };
        let world = spec.instantiate(mix(stream_seed, u64::MAX));
        let grid = NavGrid::build(&world, 0.05);
        let static_grid = spec.random.is_empty();
        Self {
            cfg,
            spec,
            world,
            grid,
            static_grid,
            state: RobotState::default(),
            goal: (0.0, 0.0, 0.0),
            episode: 0,
            hard: false,
            step: 0,
            sim_time: 0.0,
            episode_state: EpisodeState::Idle,
            path_length: 0.0,
            shortest_path: 0.0,
            grid_path: 0.0,
            first_motion: None,
            start: RobotState::default(),
            expert: None,
            rng: ChaCha8Rng::seed_from_u64(stream_seed),
            stream_seed,
            last_cmd: (0.0, 0.0),
            last_cmd_time: f64::NEG_INFINITY,
            progress_anchor: (0.0, Vec2::zeros()),
            entered_goal: false,
            rotation_in_goal: 0.0,
            sum_abs_dw: 0.0,
            prev_w: 0.0,
            missed_commands: 0,
            unready_commands: 0,
        }
    }

    /// Start episode `index`: a fresh obstacle layout (for worlds with random obstacles),
    /// then the world's task `index mod N`, or a collision-free start at rest and a reachable
    /// goal. Depends only on (seed, index) and the world's `episode_salt`. An error when the world
    /// has no such episode.
    pub fn reset(&mut self, index: u64) -> Result<(), SimError> {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(self.stream_seed, index));
        if !self.static_grid {
            self.world = self.spec.instantiate(rng.random());
            self.grid = NavGrid::build(&self.world, 0.05);
        }
        let ep = self.cfg.episode;
        self.hard = rng.random_bool(ep.hard_share.clamp(0.0, 1.0));
        let params = DwaParams::default();
        if ep.use_tasks && !self.spec.tasks.is_empty() {
            let k = (index % self.spec.tasks.len() as u64) as usize;
            let task = self.spec.tasks[k];
            let (p, g) = (Vec2::new(task.start[0], task.start[1]), Vec2::new(task.goal[0], task.goal[1]));
            let Some(expert) = Expert::plan(&self.grid, p, g, task.goal[2], params) else {
                return Err(SimError::TaskUnreachable { world: self.spec.name.clone(), task: k, start: task.start, goal: task.goal, radius: params.radius, margin: params.safety_margin });
            };
            self.hard = false;
            self.set_episode(p, task.start[2], g, task.goal[2], expert);
        } else {
            self.draw_episode(&mut rng, params)?;
        }
        self.start = self.state;
        self.episode = index;
        self.step = 0;
        self.sim_time = 0.0;
        self.episode_state = EpisodeState::Running;
        self.path_length = 0.0;
        self.first_motion = None;
        self.rng = ChaCha8Rng::seed_from_u64(mix(self.stream_seed ^ 0x5CA4, index));
        self.last_cmd = (0.0, 0.0);
        self.last_cmd_time = f64::NEG_INFINITY;
        self.progress_anchor = (0.0, self.state.pos());
        self.entered_goal = false;
        self.rotation_in_goal = 0.0;
        self.sum_abs_dw = 0.0;
        self.prev_w = 0.0;
        self.missed_commands = 0;
        self.unready_commands = 0;
        Ok(())
    }

    /// The episode's references and the robot at rest at the start.
    fn set_episode(&mut self, p: Vec2, theta: f64, g: Vec2, gt: f64, expert: Expert) {
        // SPL's and BARN's reference: the any-angle shortest path for the footprint. The
        // margin of one cell below the footprint radius covers the interpolation error of
        // the clearance grid, so no collision-free drive can be shorter (tested).
        let margin = self.cfg.radius - self.grid.resolution;
        self.grid_path = self.grid.astar(p, g, margin, 0.3, 0.0).map_or(expert.path.length, |q| q.length);
        self.shortest_path = self.grid.any_angle(p, g, margin).map_or(self.grid_path, |q| q.length);
        self.expert = Some(expert);
        self.state = RobotState::at(p.x, p.y, theta);
        self.goal = (g.x, g.y, gt);
    }

    /// A random start and goal (the draws are those of every earlier version, so seeded
    /// episodes are unchanged), bounded by [`MAX_EPISODE_TRIES`] and [`MAX_EPISODE_PLANS`].
    fn draw_episode(&mut self, rng: &mut ChaCha8Rng, params: DwaParams) -> Result<(), SimError> {
        let ep = self.cfg.episode;
        let (lo, hi) = self.world.bounds;
        let (w, h) = (hi.x - lo.x, hi.y - lo.y);
        let too_small = |tries, plans| SimError::NoEpisode {
            world: self.spec.name.clone(),
            min_goal_distance: ep.min_goal_distance,
            goal_radius: ep.goal_radius,
            clearance: self.cfg.radius + ep.spawn_clearance,
            width: w,
            height: h,
            diagonal: w.hypot(h),
            tries,
            plans,
        };
        if ep.min_goal_distance.is_nan() || ep.min_goal_distance >= ep.goal_radius || ep.min_goal_distance >= w.hypot(h) {
            return Err(too_small(0, 0));
        }
        let (mut attempt, mut plans) = (0u32, 0u32);
        loop {
            if attempt >= MAX_EPISODE_TRIES || plans >= MAX_EPISODE_PLANS {
                return Err(too_small(attempt, plans));
            }
            attempt += 1;
            let p = Vec2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y));
            let c = self.grid.clearance_at(p);
            let min_c = self.cfg.radius + ep.spawn_clearance.min(0.1);
            if c < min_c || self.world.clearance(p) < min_c {
                continue;
            }
            let theta = if self.hard && attempt < 400 {
                // Close to an obstacle (within 0.45 m of the footprint) and facing it.
                if c > self.cfg.radius + 0.45 {
                    continue;
                }
                let e = 0.05;
                let gx = self.grid.clearance_at(p + Vec2::new(e, 0.0)) - self.grid.clearance_at(p - Vec2::new(e, 0.0));
                let gy = self.grid.clearance_at(p + Vec2::new(0.0, e)) - self.grid.clearance_at(p - Vec2::new(0.0, e));
                if gx.abs() + gy.abs() < 1e-6 {
                    continue;
                }
                wrap_angle((-gy).atan2(-gx) + rng.random_range(-0.6..0.6))
            } else {
                if c < self.cfg.radius + ep.spawn_clearance {
                    continue;
                }
                rng.random_range(-std::f64::consts::PI..std::f64::consts::PI)
            };
            // Goal inside the circle; for hard episodes behind the robot (a sharp turn).
            let r = rng.random_range(ep.min_goal_distance..ep.goal_radius);
            let rel = if self.hard { rng.random_range(0.6..1.4) * std::f64::consts::PI } else { rng.random_range(-std::f64::consts::PI..std::f64::consts::PI) };
            let a = theta + rel;
            let g = p + Vec2::new(a.cos(), a.sin()) * r;
            if !self.world.in_bounds(g) || self.grid.clearance_at(g) < self.cfg.radius + ep.spawn_clearance || self.world.clearance(g) < self.cfg.radius + ep.spawn_clearance {
                continue;
            }
            let gt = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            plans += 1;
            let Some(expert) = Expert::plan(&self.grid, p, g, gt, params) else { continue };
            self.set_episode(p, theta, g, gt, expert);
            return Ok(());
        }
    }

    /// The sensors' view now: a noisy scan, odometry and the goal.
    pub fn observe(&mut self) -> Observation {
        let mut ranges = [0f32; BEAMS];
        self.cfg.lidar.scan(&self.world, &self.state, &mut self.rng, &mut ranges);
        Observation { sim_time: self.sim_time, ranges, state: self.state, goal: self.goal }
    }

    /// The expert's command for the current ground-truth state.
    pub fn expert_command(&mut self) -> (f64, f64) {
        match self.expert.as_mut() {
            Some(e) => e.command(&self.grid, &self.state),
            None => (0.0, 0.0),
        }
    }

    /// Advance one step. `cmd` is the command that arrived for this step, if any; without
    /// one the previous command holds until the command timeout, then the base stops.
    pub fn advance(&mut self, cmd: Option<(f64, f64)>) -> EpisodeState {
        if self.episode_state != EpisodeState::Running {
            return self.episode_state;
        }
        match cmd {
            Some(c) => {
                // A NaN command is refused by the base: treated as stop.
                self.last_cmd = if c.0.is_finite() && c.1.is_finite() { c } else { (0.0, 0.0) };
                self.last_cmd_time = self.sim_time;
            }
            None => self.missed_commands += 1,
        }
        let dt = self.cfg.step_dt;
        let mut collided = false;
        // Integrate in two parts so the command timeout can fall inside the step.
        let valid_for = (self.last_cmd_time + self.cfg.cmd_timeout - self.sim_time).clamp(0.0, dt);
        let theta0 = self.state.theta;
        for (span, c) in [(valid_for, self.last_cmd), (dt - valid_for, (0.0, 0.0))] {
            if span <= 1e-12 || collided {
                continue;
            }
            let r = integrate(&mut self.state, c.0, c.1, span, self.cfg.substep, &self.cfg.limits, &self.world, self.cfg.radius);
            self.path_length += r.distance;
            collided |= r.collided;
        }
        if self.first_motion.is_none() && (self.state.v.abs() > 1e-3 || self.state.w.abs() > 1e-3 || self.path_length > 0.0) {
            self.first_motion = Some(self.sim_time);
        }
        self.sim_time += dt;
        self.step += 1;
        self.sum_abs_dw += (self.state.w - self.prev_w).abs();
        self.prev_w = self.state.w;

        let ep = self.cfg.episode;
        let d = (Vec2::new(self.goal.0, self.goal.1) - self.state.pos()).norm();
        let yaw_err = wrap_angle(self.goal.2 - self.state.theta).abs();
        if d < ep.xy_tolerance {
            self.entered_goal = true;
            self.rotation_in_goal += wrap_angle(self.state.theta - theta0).abs();
        }
        self.episode_state = if collided {
            EpisodeState::Collision
        } else if d < ep.xy_tolerance && yaw_err < ep.yaw_tolerance && self.state.v.abs() < 0.02 && self.state.w.abs() < 0.1 {
            EpisodeState::Success
        } else if self.sim_time >= ep.time_limit_s - 1e-9 {
            EpisodeState::Timeout
        } else {
            if ep.progress_window_s > 0.0 && d >= ep.xy_tolerance && !self.entered_goal {
                if (self.state.pos() - self.progress_anchor.1).norm() >= ep.progress_distance {
                    self.progress_anchor = (self.sim_time, self.state.pos());
                } else if self.sim_time - self.progress_anchor.0 >= ep.progress_window_s {
                    return self.finish(EpisodeState::NoProgress);
                }
            }
            EpisodeState::Running
        };
        self.episode_state
    }

    fn finish(&mut self, s: EpisodeState) -> EpisodeState {
        self.episode_state = s;
        s
    }

    pub fn report(&self) -> EpisodeReport {
        EpisodeReport {
            world: self.spec.name.clone(),
            episode: self.episode,
            hard: self.hard,
            outcome: self.episode_state.name().to_string(),
            steps: self.step,
            sim_time_s: self.sim_time,
            path_length_m: self.path_length,
            shortest_path_m: self.shortest_path,
            grid_path_m: self.grid_path,
            first_motion_s: self.first_motion,
            start: [self.start.x, self.start.y, self.start.theta],
            goal: [self.goal.0, self.goal.1, self.goal.2],
            final_pose: [self.state.x, self.state.y, self.state.theta],
            spun_at_goal: self.entered_goal && (self.episode_state != EpisodeState::Success || self.rotation_in_goal > std::f64::consts::TAU),
            rotation_in_goal_rad: self.rotation_in_goal,
            sum_abs_dw: self.sum_abs_dw,
            missed_commands: self.missed_commands,
            unready_commands: self.unready_commands,
            startup_errors: 0,
            startup_w_error: 0.0,
        }
    }

    /// Minimum valid range of a scan (m), `INFINITY` if none.
    pub fn min_range(ranges: &[f32; BEAMS], lidar: &LidarModel) -> f64 {
        ranges
            .iter()
            .filter(|r| r.is_finite() && **r as f64 >= lidar.range_min && **r as f64 <= lidar.range_max)
            .fold(f64::INFINITY, |m, &r| m.min(r as f64))
    }
}

/// Run one episode with the expert in the loop (no IPC): the reference for the learned policies.
pub fn run_expert_episode(sim: &mut Sim, index: u64, mut on_frame: impl FnMut(&Observation, (f64, f64), &Sim)) -> Result<EpisodeReport, SimError> {
    sim.reset(index)?;
    while sim.episode_state == EpisodeState::Running {
        let obs = sim.observe();
        let cmd = sim.expert_command();
        on_frame(&obs, cmd, sim);
        sim.advance(Some(cmd));
    }
    Ok(sim.report())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// Episodes as the simulator drew them before tasks and bounded draws existed (commit
    /// 57ddef0's sim.rs): world, seed, episode, [start x, y, θ, goal x, y, θ], shortest path,
    /// hard (clutter_b with hard share 0.3).
    #[allow(clippy::type_complexity)]
    const PINNED: [(&str, u64, u64, [f64; 6], f64, bool); 12] = [
        ("eval2", 1, 0, [7.318855793827018, 6.941849774072493, -2.844071115258935, 9.452897862685774, 5.550015128884372, -2.0054016489754596], 2.5478106741288493, false),
        ("eval2", 1, 1, [3.4449041981122197, 0.5559997627218767, 2.7784429696912074, 4.385071236812934, 3.1470725244260778, 0.41096273615167833], 2.756369372399988, false),
        ("eval2", 1, 2, [4.359117170746682, 4.730122646790004, -0.005545499296261358, 2.4177421663613528, 6.515962294181923, -1.761752768537535], 2.762096888584243, false),
        ("eval2", 1, 3, [2.9623274023751134, 3.9430251558796616, 0.06995453061778356, 3.5919254698068777, 4.786770773653434, 0.5469244908443356], 1.0527584689881426, false),
        ("clutter_b", 7, 0, [0.28844229146676637, 4.8258642077577125, 2.7933908990183465, 1.7158332992747338, 2.4237491470827397, 2.2027811068737693], 2.819809513169096, true),
        ("clutter_b", 7, 1, [4.136789601156034, 3.1741529876127776, -2.095013728143292, 3.8022278204568623, 2.654583728348737, 2.2902552733517627], 0.6179674750962095, false),
        ("clutter_b", 7, 2, [4.159783333553426, 2.973552485982012, -0.44316998863389934, 3.2819901676159215, 4.24651814560038, 2.3806700530362184], 1.546273718568033, true),
        ("clutter_b", 7, 3, [2.4099628401284416, 3.3396545335060814, 1.4319389522679407, 0.7880591712807425, 0.8558149703953823, -2.0648676098645353], 2.9664845332978858, true),
        ("office", 3, 0, [6.440928200233049, 3.3467939253651533, 0.019560483990761046, 7.125988360794319, 0.6985556395769095, -2.6107694710530014], 2.735411018823842, false),
        ("office", 3, 1, [9.23703442906811, 5.672717723684965, -2.226823223936388, 9.538022323914593, 6.473871637757192, 2.6699902496763412], 0.8558278488559288, false),
        ("office", 3, 2, [6.503207257200434, 5.941236267726257, -0.9894898519225284, 7.119317740473238, 5.7652247440438895, -0.1903408371597286], 0.6407590686581319, false),
        ("office", 3, 3, [5.774038370197799, 2.4065489848959096, -2.1371848732093595, 5.455969049735551, 1.6143768478535723, 1.7802646117884438], 0.8536420721388676, false),
    ];

    fn spec() -> WorldSpec {
        WorldSpec::parse("name = \"t\"\nsize = [6, 6]\n[[random]]\nkind = \"chair\"\ncount = 4\n[[random]]\nkind = \"person\"\ncount = 2\n", Path::new("t.toml")).unwrap()
    }

    #[test]
    fn episode_salt_gives_another_stream_and_no_salt_keeps_the_old_one() {
        // A tune look-alike differs from its test world only in the fixed geometry; without
        // a salt the same seed would draw the same random obstacles, starts and goals.
        let text = "name = \"t\"\nsize = [6, 6]\n[[random]]\nkind = \"post\"\ncount = 12\n";
        let plain = WorldSpec::parse(text, Path::new("t.toml")).unwrap();
        let salted = WorldSpec::parse(&format!("episode_salt = 202\n{text}"), Path::new("t.toml")).unwrap();
        assert_eq!(salted.episode_salt, Some(202));
        let episode = |spec: &WorldSpec| {
            let mut sim = Sim::new(spec.clone(), SimConfig { seed: 1, ..Default::default() });
            sim.reset(0).unwrap();
            (sim.world.circles.clone(), sim.start.x, sim.start.y, sim.goal)
        };
        assert_eq!(episode(&plain), episode(&plain.clone()));
        let (a, b) = (episode(&plain), episode(&salted));
        assert_ne!(a.0, b.0, "the salted world drew the same posts");
        assert_ne!((a.1, a.2), (b.1, b.2), "the salted world drew the same start");
        assert_eq!(plain.stream_seed(1), 1, "no salt: the run seed itself, so existing worlds keep their episodes");
        assert_eq!(episode(&salted), episode(&salted.clone()), "a salted world is still seeded");
    }

    /// Two generated worlds of one size draw the same random tasks from one seed (the old
    /// stream, kept by default), and their own with `world_salted`, still seeded.
    #[test]
    fn world_salted_episodes_differ_between_worlds_of_one_size() {
        let text = |name: &str| format!("name = \"{name}\"\nsize = [8, 5]\n[[circle]]\ncenter = [4.0, 2.5]\nradius = 0.3\n");
        let (a, b) = (WorldSpec::parse(&text("gen_a"), Path::new("a.toml")).unwrap(), WorldSpec::parse(&text("gen_b"), Path::new("b.toml")).unwrap());
        let tasks = |spec: &WorldSpec, salted: bool| {
            let mut cfg = SimConfig { seed: 106, ..Default::default() };
            cfg.episode.world_salted = salted;
            let mut sim = Sim::new(spec.clone(), cfg);
            (0..6).map(|k| {
                sim.reset(k).unwrap();
                (sim.start.x, sim.start.y, sim.goal.0, sim.goal.1)
            }).collect::<Vec<_>>()
        };
        assert_eq!(tasks(&a, false), tasks(&b, false), "unsalted, the stream ignores the world");
        let (sa, sb) = (tasks(&a, true), tasks(&b, true));
        assert!(sa.iter().zip(&sb).all(|(x, y)| x != y), "salted worlds drew a common task: {sa:?} {sb:?}");
        assert_eq!(sa, tasks(&a, true), "a salted world is still seeded");
        assert_ne!(sa, tasks(&a, false));
    }

    #[test]
    fn lockstep_is_deterministic_bit_for_bit() {
        let run = || {
            let mut sim = Sim::new(spec(), SimConfig { seed: 42, ..Default::default() });
            let mut trace = Vec::new();
            for ep in 0..3 {
                let r = run_expert_episode(&mut sim, ep, |o, c, _| {
                    trace.extend(o.ranges.iter().map(|r| r.to_bits() as u64));
                    trace.push(c.0.to_bits());
                    trace.push(o.state.x.to_bits());
                }).unwrap();
                trace.push(r.steps);
            }
            trace
        };
        let (a, b) = (run(), run());
        assert!(a.len() > 1000);
        assert_eq!(a, b);
    }

    #[test]
    fn command_timeout_stops_the_base() {
        let mut sim = Sim::new(WorldSpec::parse("name = \"e\"\nsize = [10, 10]\n", Path::new("t.toml")).unwrap(), SimConfig::default());
        sim.reset(0).unwrap();
        sim.cfg.episode.time_limit_s = 1e9;
        sim.advance(Some((0.22, 0.0)));
        sim.advance(Some((0.22, 0.0)));
        assert!((sim.state.v - 0.22).abs() < 1e-9);
        // 0.4 s after the last command: still driving; past 0.5 s: stopped.
        sim.advance(None);
        assert!(sim.state.v > 0.2);
        sim.advance(None);
        assert_eq!(sim.state.v, 0.0);
        assert_eq!(sim.missed_commands, 2);
    }

    #[test]
    fn expert_reaches_goals_without_collisions() {
        let mut sim = Sim::new(spec(), SimConfig { seed: 7, ..Default::default() });
        let mut success = 0;
        for ep in 0..20 {
            let r = run_expert_episode(&mut sim, ep, |_, _, _| {}).unwrap();
            assert_ne!(r.outcome, "collision", "{r:?}");
            success += (r.outcome == "success") as u32;
        }
        assert!(success >= 19, "expert success {success}/20");
    }

    #[test]
    fn no_driven_path_is_shorter_than_its_any_angle_reference() {
        // The reference is a lower bound: a successful drive, closed by the straight line from
        // where it stopped to the goal, is never shorter. Worlds of several kinds, the expert
        // driving (it cuts corners as close as its inflation allows); the grid path is the
        // old, longer reference.
        let dir = crate::world::default_world_dir().unwrap();
        let (mut checked, mut grid_longer) = (0, 0);
        for w in ["rooms_a", "corridor_b", "clutter_b", "eval2"] {
            let spec = crate::world::load_world(w, &dir).unwrap();
            let mut sim = Sim::new(spec, SimConfig { seed: 3, ..Default::default() });
            for ep in 0..12 {
                let r = run_expert_episode(&mut sim, ep, |_, _, _| {}).unwrap();
                assert!(r.shortest_path_m > 0.0 && r.shortest_path_m <= r.grid_path_m + 1e-9, "{w} {ep}: any-angle {} vs grid {}", r.shortest_path_m, r.grid_path_m);
                grid_longer += (r.grid_path_m > r.shortest_path_m + 0.01) as u32;
                if r.outcome == "success" {
                    let gap = (r.final_pose[0] - r.goal[0]).hypot(r.final_pose[1] - r.goal[1]);
                    assert!(r.path_length_m + gap >= r.shortest_path_m - 0.01, "{w} {ep}: drove {} (+{gap:.3} to the goal) < reference {}", r.path_length_m, r.shortest_path_m);
                    checked += 1;
                }
            }
        }
        assert!(checked >= 40, "{checked} successful episodes checked");
        assert!(grid_longer >= 20, "the grid reference is longer in most episodes: {grid_longer}");
    }

    #[test]
    fn a_standing_robot_ends_by_no_progress_unless_the_world_keeps_only_the_time_limit() {
        let (top, task) = ("name = \"still\"\nsize = [6, 4]\ntime_limit_s = 30\n", "[[task]]\nstart = [1, 2, 0]\ngoal = [5, 2, 0]\n");
        let base = format!("{top}{task}");
        let run = |text: &str, cfg: SimConfig| {
            let mut sim = Sim::new(WorldSpec::parse(text, Path::new("t.toml")).unwrap(), cfg);
            sim.reset(0).unwrap();
            let mut state = EpisodeState::Running;
            while state == EpisodeState::Running {
                state = sim.advance(Some((0.0, 0.0)));
            }
            (state, sim.sim_time)
        };
        // The default: less than 0.3 m in 10 s ends the episode.
        let (state, t) = run(&base, SimConfig::default());
        assert_eq!(state, EpisodeState::NoProgress);
        assert!((t - 10.0).abs() < 0.3, "{t}");
        // `progress_window_s = 0` (BARN's protocol): only the time limit ends it.
        let barn = format!("{top}progress_window_s = 0.0\n{task}");
        let (state, t) = run(&barn, SimConfig::default());
        assert_eq!(state, EpisodeState::Timeout);
        assert!((t - 30.0).abs() < 0.3, "{t}");
        // An explicit window (the command line's) wins over the world's.
        let mut cfg = SimConfig::default();
        cfg.episode.progress_window_s = 5.0;
        cfg.episode.world_progress_window = false;
        let (state, t) = run(&barn, cfg);
        assert_eq!(state, EpisodeState::NoProgress);
        assert!((t - 5.0).abs() < 0.3, "{t}");
        // A window that is neither 0 nor a sensible time is refused by name.
        let err = WorldSpec::parse(&format!("{top}progress_window_s = 0.5\n{task}"), Path::new("t.toml")).unwrap_err().to_string();
        assert!(err.contains("progress_window_s") && err.contains("0.5"), "{err}");
    }

    #[test]
    fn episodes_run_the_worlds_tasks_in_turn() {
        let text = "name = \"tasks\"\nsize = [8, 5]\ntime_limit_s = 90\n[[random]]\nkind = \"chair\"\ncount = 3\n[[task]]\nstart = [1, 1, 0.5]\ngoal = [7, 4, 1.0]\n[[task]]\nstart = [6.5, 1.2, 3.0]\ngoal = [1.5, 3.5, -2.0]\n";
        let spec = WorldSpec::parse(text, Path::new("t.toml")).unwrap();
        let mut sim = Sim::new(spec.clone(), SimConfig { seed: 9, ..Default::default() });
        assert_eq!(sim.cfg.episode.time_limit_s, 90.0, "the world's time limit");
        for ep in 0..5u64 {
            sim.reset(ep).unwrap();
            let t = spec.tasks[(ep % 2) as usize];
            assert_eq!([sim.start.x, sim.start.y, sim.start.theta], t.start, "episode {ep}");
            assert_eq!([sim.goal.0, sim.goal.1, sim.goal.2], t.goal, "episode {ep}");
            assert_eq!((sim.state.v, sim.state.w), (0.0, 0.0), "at rest");
            assert!(!sim.hard && sim.world.clearance(sim.start.pos()) >= crate::world::TASK_CLEARANCE);
            assert!(sim.shortest_path >= (Vec2::new(t.goal[0], t.goal[1]) - Vec2::new(t.start[0], t.start[1])).norm() - 1e-9);
        }
        // The expert solves them.
        let r = run_expert_episode(&mut sim, 1, |_, _, _| {}).unwrap();
        assert_eq!(r.outcome, "success", "{r:?}");
        // Random episodes can still be forced, and an explicit time limit wins.
        let mut cfg = SimConfig { seed: 9, ..Default::default() };
        cfg.episode.use_tasks = false;
        cfg.episode.world_time_limit = false;
        let mut random = Sim::new(spec.clone(), cfg);
        assert_eq!(random.cfg.episode.time_limit_s, 60.0);
        random.reset(0).unwrap();
        assert!(spec.tasks.iter().all(|t| [random.start.x, random.start.y] != [t.start[0], t.start[1]]));
    }

    #[test]
    fn an_unreachable_task_is_an_error_naming_it() {
        // A wall across the room: the goal's side cannot be reached.
        let text = "name = \"cut\"\nsize = [6, 4]\n[[wall]]\nfrom = [3, 0]\nto = [3, 4]\n[[task]]\nstart = [1, 2, 0]\ngoal = [5, 2, 0]\n";
        let mut sim = Sim::new(WorldSpec::parse(text, Path::new("t.toml")).unwrap(), SimConfig::default());
        let e = sim.reset(0).unwrap_err().to_string();
        assert!(e.contains("world cut") && e.contains("task[0]") && e.contains("cannot be reached"), "{e}");
    }

    #[test]
    fn long_goals_on_the_office_are_far_reachable_and_start_at_rest() {
        let spec = crate::world::load_world("office", &crate::world::default_world_dir().unwrap()).unwrap();
        let mut cfg = SimConfig { seed: 1, ..Default::default() };
        cfg.episode.min_goal_distance = 5.0;
        cfg.episode.goal_radius = 20.0;
        let mut sim = Sim::new(spec, cfg);
        let mut far = Vec::new();
        for ep in 0..20 {
            sim.reset(ep).unwrap();
            let d = (Vec2::new(sim.goal.0, sim.goal.1) - sim.start.pos()).norm();
            assert!((5.0..=20.0).contains(&d), "episode {ep}: start–goal {d} m");
            assert!(sim.shortest_path.is_finite() && sim.shortest_path >= d - 1e-9, "episode {ep}: shortest path {}", sim.shortest_path);
            assert!(sim.expert.as_ref().is_some_and(|e| e.path.length.is_finite()));
            assert_eq!((sim.state.v, sim.state.w), (0.0, 0.0));
            assert!(sim.world.clearance(sim.start.pos()) >= sim.cfg.radius + sim.cfg.episode.spawn_clearance);
            far.push(d);
        }
        println!("office, goals in [5, 20] m: start–goal {:.2}–{:.2} m", far.iter().cloned().fold(f64::INFINITY, f64::min), far.iter().cloned().fold(0.0, f64::max));
        // The expert drives one of them.
        let r = run_expert_episode(&mut sim, 0, |_, _, _| {}).unwrap();
        assert_eq!(r.outcome, "success", "{r:?}");
    }

    #[test]
    fn a_world_too_small_for_the_goal_distance_is_an_error_not_a_hang() {
        let mut cfg = SimConfig::default();
        cfg.episode.min_goal_distance = 9.0;
        cfg.episode.goal_radius = 20.0;
        let mut sim = Sim::new(WorldSpec::parse("name = \"small\"\nsize = [5, 4]\n", Path::new("t.toml")).unwrap(), cfg);
        let e = sim.reset(0).unwrap_err().to_string();
        assert!(e.contains("world small") && e.contains("[9, 20)") && e.contains("5.0 × 4.0") && e.contains("diagonal 6.4"), "{e}");
        // Possible in principle (the diagonal is 8.5 m) but no free pair that far: bounded tries.
        cfg.episode.min_goal_distance = 8.2;
        let mut sim = Sim::new(WorldSpec::parse("name = \"narrow\"\nsize = [7, 5]\n", Path::new("t.toml")).unwrap(), cfg);
        let t0 = std::time::Instant::now();
        let e = sim.reset(0).unwrap_err().to_string();
        assert!(e.contains("world narrow") && e.contains("tries"), "{e}");
        assert!(t0.elapsed().as_secs() < 30, "{:?}", t0.elapsed());
    }

    #[test]
    fn seeded_random_episodes_are_unchanged_by_tasks_support() {
        let dir = crate::world::default_world_dir().unwrap();
        for (w, seed, ep, pose, shortest, hard) in PINNED {
            let mut cfg = SimConfig { seed, ..Default::default() };
            cfg.episode.hard_share = if w == "clutter_b" { 0.3 } else { 0.0 };
            let mut sim = Sim::new(crate::world::load_world(w, &dir).unwrap(), cfg);
            sim.reset(ep).unwrap();
            assert_eq!([sim.start.x, sim.start.y, sim.start.theta, sim.goal.0, sim.goal.1, sim.goal.2], pose, "{w} seed {seed} episode {ep}");
            assert_eq!((sim.shortest_path, sim.hard), (shortest, hard), "{w} seed {seed} episode {ep}");
        }
    }

    #[test]
    fn first_motion_is_recorded() {
        let mut sim = Sim::new(WorldSpec::parse("name = \"e\"\nsize = [10, 10]\n", Path::new("t.toml")).unwrap(), SimConfig::default());
        sim.reset(0).unwrap();
        sim.advance(Some((0.0, 0.0)));
        sim.advance(Some((0.0, 0.0)));
        assert_eq!(sim.first_motion, None);
        sim.advance(Some((0.1, 0.0)));
        assert!((sim.first_motion.unwrap() - 0.4).abs() < 1e-9, "{:?}", sim.first_motion);
        assert!((sim.report().first_motion_s.unwrap() - 0.4).abs() < 1e-9);
    }
}
