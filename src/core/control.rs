//! One control tick without IPC: validate inputs, run the policy, apply the guards.
//! The loop (`runtime`) feeds it the newest samples; tests feed it directly.

use crate::core::clock::Clock;
use crate::core::guards::{GuardInput, GuardPipeline, GuardsConfig};
use crate::core::policy::{Policy, Source};
use crate::core::progress::{Progress, ProgressChecker, ProgressConfig};
use crate::core::recovery::{BackUp, RecoveryConfig, RecoveryStep};
use crate::core::rotation_shim::{RotationShim, RotationShimConfig};
use crate::core::route::subgoal::ScanView;
use crate::core::route::{PlannerPort, RouteLayer};
use e2enav_msgs::frames::goal_in_robot_frame;
use e2enav_msgs::wire::{CommandStatus, Goal, LaserScan, Odometry, BEAMS};

/// The newest sample of each input (copies: the loop keeps them in fixed storage).
#[derive(Debug, Clone, Copy, Default)]
pub struct Inputs {
    pub scan: Option<LaserScan>,
    pub odom: Option<Odometry>,
    pub goal: Option<Goal>,
}

/// Expected scan geometry (from the model metadata).
#[derive(Debug, Clone, Copy)]
pub struct ScanGeometry {
    pub angle_min: f32,
    pub angle_increment: f32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickResult {
    pub v: f64,
    pub w: f64,
    pub status: CommandStatus,
    /// The guard stages that changed the policy's command (`GuardStage` bits).
    pub changed_by: u32,
    pub policy: Option<(f64, f64)>,
    pub source: Option<Source>,
    pub scan_seq: u64,
    pub goal_id: u64,
    pub scan_age_ns: u64,
    pub odom_age_ns: u64,
    pub invalid_beams: u32,
    pub preprocess_ns: u64,
    pub inference_ns: u64,
    pub guard_ns: u64,
    /// Planning time of a plan that arrived this tick (0: none arrived, or no route layer).
    pub plan_ns: u64,
    /// The goal the policy was given, in the robot frame: the route layer's subgoal, or the
    /// real goal without one.
    pub policy_goal: [f64; 3],
    /// The same in the odom frame.
    pub policy_goal_odom: [f64; 3],
    /// The route layer chose `policy_goal` (on the last stretch it is the real goal).
    pub subgoal: bool,
}

pub struct Controller {
    pub policy: Box<dyn Policy>,
    guards: GuardPipeline,
    progress_cfg: ProgressConfig,
    progress: ProgressChecker,
    stale_ns: u64,
    max_goal_distance: f64,
    geometry: ScanGeometry,
    goal_id: u64,
    /// Counters of rejected inputs, by kind (reported in telemetry).
    pub bad_scans: u64,
    pub bad_goals: u64,
    pub policy_errors: u64,
    /// Windows without progress (each restarts the policy), and goals given up on.
    pub stalls: u64,
    pub failed_goals: u64,
    route: Option<(RouteLayer, Box<dyn PlannerPort>)>,
    recovery_cfg: RecoveryConfig,
    backup: BackUp,
    shim_cfg: RotationShimConfig,
    shim: RotationShim,
}

impl Controller {
    pub fn new(policy: Box<dyn Policy>, guards: GuardsConfig, stale_ns: u64, max_goal_distance: f64, geometry: ScanGeometry) -> Self {
        Self { policy, guards: GuardPipeline::new(guards), progress_cfg: ProgressConfig::default(), progress: ProgressChecker::default(), stalls: 0, failed_goals: 0, route: None, recovery_cfg: RecoveryConfig::default(), backup: BackUp::default(), shim_cfg: RotationShimConfig::default(), shim: RotationShim::default(), stale_ns, max_goal_distance, geometry, goal_id: 0, bad_scans: 0, bad_goals: 0, policy_errors: 0 }
    }

    fn stop(&mut self, status: CommandStatus, base: TickResult) -> TickResult {
        self.guards.set_previous(0.0, 0.0);
        TickResult { v: 0.0, w: 0.0, status, ..base }
    }

    /// One tick at time `now_ns` (same time base as the stamps). `clock` only times the phases.
    pub fn tick(&mut self, now_ns: u64, inputs: &Inputs, clock: &dyn Clock) -> TickResult {
        let age = |stamp: u64| now_ns.saturating_sub(stamp);
        let mut r = TickResult {
            v: 0.0,
            w: 0.0,
            status: CommandStatus::NoGoal,
            changed_by: 0,
            policy: None,
            source: None,
            scan_seq: inputs.scan.map_or(0, |s| s.seq),
            goal_id: inputs.goal.map_or(0, |g| g.id),
            scan_age_ns: inputs.scan.map_or(u64::MAX, |s| age(s.stamp_ns)),
            odom_age_ns: inputs.odom.map_or(u64::MAX, |o| age(o.stamp_ns)),
            invalid_beams: 0,
            preprocess_ns: 0,
            inference_ns: 0,
            guard_ns: 0,
            plan_ns: 0,
            policy_goal: [0.0; 3],
            policy_goal_odom: [0.0; 3],
            subgoal: false,
        };
        // A new goal (or none) resets the sequence and the goal checker.
        let new_goal = r.goal_id != self.goal_id;
        if new_goal {
            self.goal_id = r.goal_id;
            self.policy.reset();
            self.guards.reset();
            self.progress.reset();
            self.backup.reset();
            self.shim.reset();
            if let Some((route, _)) = self.route.as_mut() {
                route.reset();
            }
        }
        let Some(goal) = inputs.goal.filter(|g| g.id != 0) else { return self.stop(CommandStatus::NoGoal, r) };
        let (Some(scan), Some(odom)) = (inputs.scan, inputs.odom) else { return self.stop(CommandStatus::Stale, r) };
        if r.scan_age_ns > self.stale_ns || r.odom_age_ns > self.stale_ns {
            return self.stop(CommandStatus::Stale, r);
        }
        // Input validation.
        if scan.beam_count as usize != BEAMS || (scan.angle_increment - self.geometry.angle_increment).abs() > 1e-4 || (scan.angle_min - self.geometry.angle_min).abs() > 1e-4 {
            self.bad_scans += 1;
            return self.stop(CommandStatus::BadInput, r);
        }
        let valid = |x: f32| x.is_finite() && x >= scan.range_min && x <= scan.range_max;
        r.invalid_beams = scan.ranges.iter().filter(|x| !valid(**x)).count() as u32;
        if r.invalid_beams as usize == BEAMS || !(scan.range_min.is_finite() && scan.range_max.is_finite() && scan.range_min < scan.range_max) {
            // Nothing the sensor reports can be trusted (all zeros, all NaN): do not drive blind.
            self.bad_scans += 1;
            return self.stop(CommandStatus::BadInput, r);
        }
        let pose_ok = [odom.x, odom.y, odom.theta].iter().all(|v| v.is_finite());
        let goal_ok = [goal.x, goal.y, goal.theta].iter().all(|v| v.is_finite());
        let goal_robot = goal_in_robot_frame((odom.x, odom.y, odom.theta), (goal.x, goal.y, goal.theta));
        if !pose_ok || !goal_ok || goal_robot[0].hypot(goal_robot[1]) > self.max_goal_distance {
            self.bad_goals += 1;
            return self.stop(CommandStatus::BadInput, r);
        }
        // A new goal starts from the robot's measured motion, not from the last command of
        // the previous one (the acceleration limit's reference).
        if new_goal && odom.v.is_finite() && odom.w.is_finite() {
            self.guards.set_previous(odom.v, odom.w);
        }
        // No stuck robot turns forever: a window without progress restarts the policy (its
        // history cleared), too many of them fail the goal. Not checked while the robot turns
        // to the goal heading at the goal.
        if self.guards.xy_reached() {
            self.progress.pause();
        } else {
            let already_failed = self.progress.failed();
            // With the route layer: what is left of the route (a detour away from the goal is
            // progress along it); without: the straight line.
            let distance = match self.route.as_ref() {
                Some((route, _)) => route.distance_to_go((odom.x, odom.y), (goal.x, goal.y), goal.id),
                None => goal_robot[0].hypot(goal_robot[1]),
            };
            match self.progress.update(&self.progress_cfg, now_ns, distance) {
                Progress::Ok => {}
                Progress::Stalled { .. } => {
                    self.stalls += 1;
                    self.policy.reset();
                    self.policy.hand_over(self.recovery_cfg.fallback_ticks);
                    self.shim.reset();
                    self.backup.start(&self.recovery_cfg, now_ns, (odom.x, odom.y));
                    if let Some((route, _)) = self.route.as_mut() {
                        route.stalled_at((odom.x, odom.y));
                    }
                }
                Progress::Failed => {
                    if !already_failed {
                        self.failed_goals += 1;
                    }
                    return self.stop(CommandStatus::Failed, r);
                }
            }
        }
        // The policy's goal: a subgoal along the route when the layer is on (the guards keep
        // the real goal: the goal checker judges arrival there).
        let sub = match self.route.as_mut() {
            Some((route, planner)) => {
                let view = ScanView { ranges: &scan.ranges, angle_min: scan.angle_min, angle_increment: scan.angle_increment, range_min: scan.range_min, range_max: scan.range_max };
                let before = route.plans;
                let sub = route.update(now_ns, (odom.x, odom.y, odom.theta), (goal.x, goal.y, goal.theta), goal.id, &view, planner.as_mut());
                if route.plans > before {
                    r.plan_ns = route.last_plan_ns.max(1);
                }
                sub
            }
            None => (goal.x, goal.y, goal.theta),
        };
        let policy_goal = if self.route.is_some() { goal_in_robot_frame((odom.x, odom.y, odom.theta), sub) } else { goal_robot };
        r.policy_goal = policy_goal;
        r.policy_goal_odom = [sub.0, sub.1, sub.2];
        r.subgoal = self.route.is_some();
        let guard_input = GuardInput {
            goal_robot,
            heading_goal: policy_goal,
            ranges: &scan.ranges,
            angle_min: scan.angle_min,
            angle_increment: scan.angle_increment,
            range_min: scan.range_min,
            range_max: scan.range_max,
            odom_pose: Some([odom.x, odom.y, odom.theta]),
        };
        // After a stall, back out first (the policy, reset by the stall, starts afresh after).
        if let RecoveryStep::Reverse(v) = self.backup.step(&self.recovery_cfg, now_ns, (odom.x, odom.y)) {
            match self.guards.reverse(v, &guard_input) {
                Some(g) => {
                    (r.v, r.w, r.status) = (g.v, g.w, g.status);
                    return r;
                }
                None => self.backup.blocked(),
            }
        }
        if self.policy.uses_velocity() {
            // A network fed the measured velocity never gets a non-finite one (it would answer NaN).
            if !(odom.v.is_finite() && odom.w.is_finite()) {
                self.bad_goals += 1;
                return self.stop(CommandStatus::BadInput, r);
            }
            self.policy.set_velocity(odom.v, odom.w);
        }
        let t0 = clock.now_ns();
        self.policy.prepare(&scan.ranges, policy_goal);
        let t1 = clock.now_ns();
        let out = self.policy.infer();
        let t2 = clock.now_ns();
        r.preprocess_ns = t1 - t0;
        r.inference_ns = t2 - t1;
        let (pv, pw) = match out {
            Ok(o) => {
                r.source = Some(o.source);
                (o.v, o.w)
            }
            Err(_) => {
                // The model failed this tick (a tract error, a caught panic): stop, say so,
                // and try again on the next frame.
                self.policy_errors += 1;
                return self.stop(CommandStatus::Fault, r);
            }
        };
        r.policy = Some((pv, pw));
        // With the route layer, a subgoal far off the heading is turned to in place first (the
        // policy still saw this frame, so its window of past frames stays whole).
        let shim_w = if self.route.is_some() { self.shim.step(&self.shim_cfg, policy_goal, self.guards.config().goal_checker.xy_tolerance) } else { None };
        let (cv, cw) = shim_w.map_or((pv, pw), |w| (0.0, w));
        let g = self.guards.apply(cv, cw, &guard_input);
        r.guard_ns = clock.now_ns() - t2;
        r.v = g.v;
        r.w = g.w;
        r.status = match g.status {
            // The guards passed (or only limited) the shim's turn: say who turned.
            CommandStatus::Policy | CommandStatus::Limited if shim_w.is_some() => CommandStatus::RotatingToPath,
            s => s,
        };
        r.changed_by = g.changed_by;
        r
    }
}

impl Controller {
    /// The guard pipeline's configuration (what `check` prints, what tests inspect).
    pub fn guards(&self) -> &GuardsConfig {
        self.guards.config()
    }

    /// Use these progress-checker settings (the default is [`ProgressConfig::default`]).
    pub fn with_progress(mut self, cfg: ProgressConfig) -> Self {
        self.progress_cfg = cfg;
        self
    }

    pub fn progress(&self) -> &ProgressConfig {
        &self.progress_cfg
    }

    /// Use these rotation-shim settings (the default: off; it acts only with the route layer).
    pub fn with_rotation_shim(mut self, cfg: RotationShimConfig) -> Self {
        self.shim_cfg = cfg;
        self
    }

    /// Times the rotation shim engaged.
    pub fn shim_engagements(&self) -> u64 {
        self.shim.engaged
    }

    /// Use these recovery settings (the default: no back-up).
    pub fn with_recovery(mut self, cfg: RecoveryConfig) -> Self {
        self.recovery_cfg = cfg;
        self
    }

    /// Back-ups started so far (each after a stall).
    pub fn backups(&self) -> u64 {
        self.backup.started
    }

    /// Feed the policy local subgoals from a route layer planning on `planner`.
    pub fn with_route(mut self, route: RouteLayer, planner: Box<dyn PlannerPort>) -> Self {
        self.route = Some((route, planner));
        self
    }

    pub fn route(&self) -> Option<&RouteLayer> {
        self.route.as_ref().map(|(r, _)| r)
    }

    /// The path the route layer adopted since the last call, in the planner's buffer (see
    /// [`RouteLayer::take_new_path`]).
    pub fn take_new_path(&mut self) -> Option<Vec<[f64; 2]>> {
        self.route.as_mut().and_then(|(r, _)| r.take_new_path())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::clock::ManualClock;
    use crate::core::policy::{InferenceError, PolicyOutput};
    use std::cell::Cell;
    use std::rc::Rc;

    /// Drives forward and counts its resets (and the ticks handed over to a fallback): the
    /// tick's sequencing, not a model, is under test.
    struct Forward(Rc<Cell<u32>>, Rc<Cell<u32>>);
    impl Policy for Forward {
        fn name(&self) -> &'static str {
            "forward"
        }
        fn reset(&mut self) {
            self.0.set(self.0.get() + 1);
        }
        fn hand_over(&mut self, ticks: u32) {
            self.1.set(self.1.get() + ticks);
        }
        fn prepare(&mut self, _: &[f32; BEAMS], _: [f64; 3]) {}
        fn infer(&mut self) -> Result<PolicyOutput, InferenceError> {
            Ok(PolicyOutput { v: 0.2, w: 0.0, source: Source::Cnn })
        }
    }

    const S: u64 = 1_000_000_000;

    /// Takes the measured velocity and commands it back (so the test sees what it was fed).
    struct EchoVelocity(Rc<Cell<(f64, f64)>>);
    impl Policy for EchoVelocity {
        fn name(&self) -> &'static str {
            "echo_velocity"
        }
        fn reset(&mut self) {}
        fn uses_velocity(&self) -> bool {
            true
        }
        fn set_velocity(&mut self, v: f64, w: f64) {
            self.0.set((v, w));
        }
        fn prepare(&mut self, _: &[f32; BEAMS], _: [f64; 3]) {}
        fn infer(&mut self) -> Result<PolicyOutput, InferenceError> {
            let (v, w) = self.0.get();
            Ok(PolicyOutput { v: v + 0.01, w, source: Source::Cnn })
        }
    }

    #[test]
    fn a_policy_that_uses_velocity_gets_the_odometry_twist_and_a_non_finite_one_is_bad_input() {
        let fed = Rc::new(Cell::new((f64::NAN, f64::NAN)));
        let geometry = ScanGeometry { angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32 };
        let mut c = Controller::new(Box::new(EchoVelocity(fed.clone())), GuardsConfig::default(), S, 50.0, geometry);
        let clock = ManualClock::new(0);
        let mut i = inputs(0, 0.0);
        i.odom.as_mut().unwrap().v = 0.05;
        i.odom.as_mut().unwrap().w = -0.3;
        let r = c.tick(0, &i, &clock);
        assert_eq!(fed.get(), (0.05, -0.3));
        assert!(r.v.is_finite() && r.w.is_finite() && r.status != CommandStatus::BadInput, "{r:?}");
        for bad in [f64::NAN, f64::INFINITY] {
            let mut j = inputs(S / 5, 0.01);
            j.odom.as_mut().unwrap().w = bad;
            let r = c.tick(S / 5, &j, &clock);
            assert_eq!((r.status, r.v, r.w), (CommandStatus::BadInput, 0.0, 0.0), "twist ω = {bad}");
            assert_eq!(fed.get(), (0.05, -0.3), "a non-finite twist never reaches the policy");
        }
        assert_eq!(c.bad_goals, 2);
    }

    /// A controller on [`Forward`] (counting into `resets`), the default guards, 1 s stale bound.
    fn forward_controller(resets: &Rc<Cell<u32>>, progress: ProgressConfig) -> Controller {
        let geometry = ScanGeometry { angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32 };
        Controller::new(Box::new(Forward(resets.clone(), Rc::new(Cell::new(0)))), GuardsConfig::default(), S, 50.0, geometry).with_progress(progress)
    }

    fn inputs(t: u64, x: f64) -> Inputs {
        let mut scan = LaserScan { seq: t, stamp_ns: t, ..LaserScan::default() };
        scan.ranges = [2.0; BEAMS];
        Inputs { scan: Some(scan), odom: Some(Odometry { stamp_ns: t, seq: t, x, ..Odometry::default() }), goal: Some(Goal { stamp_ns: 0, id: 1, x: 5.0, y: 0.0, theta: 0.0 }) }
    }

    #[test]
    fn a_robot_that_stops_moving_restarts_the_policy_then_fails_the_goal() {
        let resets = Rc::new(Cell::new(0));
        let cfg = ProgressConfig { enabled: true, min_progress_m: 0.1, window_ns: 5 * S, max_replans: 2 };
        let mut c = forward_controller(&resets, cfg);
        let clock = ManualClock::new(0);
        // Moving 0.04 m per 0.2 s tick: progress.
        let mut t = 0;
        for k in 0..50 {
            t = k * S / 5;
            let r = c.tick(t, &inputs(t, 0.04 * k as f64), &clock);
            assert_ne!(r.status, CommandStatus::Failed);
        }
        let new_goal_resets = resets.get();
        // Stuck at x = 3 (something the scan does not show holds the robot): the policy keeps
        // commanding 0.2 m/s, the robot does not move.
        let mut failed_at = None;
        for k in 1..=200u64 {
            let now = t + k * S / 5;
            let r = c.tick(now, &inputs(now, 3.0), &clock);
            if r.status == CommandStatus::Failed {
                assert_eq!((r.v, r.w), (0.0, 0.0));
                failed_at.get_or_insert(k);
            } else {
                assert!(failed_at.is_none(), "failed is latched, got {:?} at tick {k}", r.status);
            }
        }
        // Three windows of 5 s (two stalls allowed, the third fails): 15 s = 75 ticks after
        // the robot stopped (the first stuck tick was still progress: 3.0 vs 1.96).
        assert_eq!(failed_at, Some(76));
        assert_eq!(resets.get() - new_goal_resets, 2, "each stall restarts the policy");
        assert_eq!((c.stalls, c.failed_goals), (2, 1));
        // A new goal starts over.
        let mut i = inputs(t + 300 * S, 3.0);
        i.goal = Some(Goal { stamp_ns: 0, id: 2, x: 5.0, y: 0.0, theta: 0.0 });
        assert_ne!(c.tick(t + 300 * S, &i, &clock).status, CommandStatus::Failed);
    }

    #[test]
    fn each_stall_hands_the_configured_ticks_to_the_fallback_after_the_reset() {
        let (resets, handed) = (Rc::new(Cell::new(0)), Rc::new(Cell::new(0)));
        let geometry = ScanGeometry { angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32 };
        let progress = ProgressConfig { enabled: true, min_progress_m: 0.1, window_ns: 5 * S, max_replans: 2 };
        let recovery = RecoveryConfig { fallback_ticks: 25, ..RecoveryConfig::default() };
        let mut c = Controller::new(Box::new(Forward(resets.clone(), handed.clone())), GuardsConfig::default(), S, 50.0, geometry)
            .with_progress(progress)
            .with_recovery(recovery);
        let clock = ManualClock::new(0);
        for k in 0..200u64 {
            let now = k * S / 5;
            c.tick(now, &inputs(now, 1.0), &clock);
        }
        // Held at x = 1: two stalls, then the goal fails; each stall handed over 25 ticks.
        assert_eq!((c.stalls, c.failed_goals), (2, 1));
        assert_eq!(handed.get(), 50);
    }

    #[test]
    fn a_stall_backs_the_robot_out_before_the_policy_drives_again() {
        let resets = Rc::new(Cell::new(0));
        let progress = ProgressConfig { enabled: true, min_progress_m: 0.1, window_ns: 5 * S, max_replans: 3 };
        let recovery = RecoveryConfig { backup_distance: 0.15, backup_speed: 0.1, fallback_ticks: 0 };
        let mut c = forward_controller(&resets, progress).with_recovery(recovery);
        let clock = ManualClock::new(0);
        // Held at x = 1 (the scan shows nothing in the way): a stall after 5 s.
        let mut x = 1.0;
        let mut statuses = Vec::new();
        for k in 0..40u64 {
            let now = k * S / 5;
            let r = c.tick(now, &inputs(now, x), &clock);
            if r.status == CommandStatus::BackingUp {
                assert!(r.v < 0.0 && r.w == 0.0, "straight back, got ({}, {})", r.v, r.w);
                // The base does what it is told: 5 Hz ticks.
                x += r.v * 0.2;
            }
            statuses.push(r.status);
        }
        let first = statuses.iter().position(|s| *s == CommandStatus::BackingUp).expect("a back-up after the stall");
        assert_eq!(first, 25, "the stall at 5 s starts it");
        let n = statuses.iter().filter(|s| **s == CommandStatus::BackingUp).count();
        // 0.15 m at 0.1 m/s · 0.2 s per tick: 8 ticks back (0.16 m), the 9th hands back.
        assert_eq!(n, 8, "{statuses:?}");
        assert!(statuses[first..first + n].iter().all(|s| *s == CommandStatus::BackingUp));
        assert_ne!(statuses[first + n], CommandStatus::BackingUp, "the policy drives again");
        assert!((x - 0.84).abs() < 1e-9, "backed 0.16 m, got to {x}");
        assert_eq!(c.backups(), 1);
        // With a return right behind, the back-up ends at once and the policy drives.
        let mut c = forward_controller(&resets, progress).with_recovery(recovery);
        let mut seen = Vec::new();
        for k in 0..30u64 {
            let now = k * S / 5;
            let mut i = inputs(now, 1.0);
            i.scan.as_mut().unwrap().ranges[BEAMS / 2] = 0.15;
            seen.push(c.tick(now, &i, &clock).status);
        }
        assert_eq!(c.backups(), 1);
        assert!(!seen.contains(&CommandStatus::BackingUp), "{seen:?}");
    }

    /// With the route layer and the shim on, a goal behind the robot is first turned to in
    /// place (v = 0, turning towards it, status `rotating_to_path`); with the shim off the
    /// policy's command goes out. Without the route layer the shim never acts.
    #[test]
    fn the_rotation_shim_turns_to_a_subgoal_behind_the_robot_first() {
        let geometry = ScanGeometry { angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32 };
        let route_cfg = crate::core::route::RouteConfig { enabled: true, ..crate::core::route::RouteConfig::default() };
        let controller = |shim: bool, route: bool| {
            let resets = Rc::new(Cell::new(0));
            let c = Controller::new(Box::new(Forward(resets, Rc::new(Cell::new(0)))), GuardsConfig::default(), S, 50.0, geometry)
                .with_rotation_shim(RotationShimConfig { enabled: shim, ..RotationShimConfig::default() });
            if route {
                c.with_route(RouteLayer::new(route_cfg, None), Box::new(crate::core::route::InlinePlanner::new(route_cfg, None)))
            } else {
                c
            }
        };
        let clock = ManualClock::new(0);
        let behind = |t: u64| {
            let mut i = inputs(t, 0.0);
            i.goal = Some(Goal { stamp_ns: 0, id: 1, x: -3.0, y: 0.4, theta: 0.0 });
            i
        };
        let mut on = controller(true, true);
        let r = on.tick(S / 5, &behind(S / 5), &clock);
        assert_eq!(r.status, CommandStatus::RotatingToPath, "{r:?}");
        assert_eq!(r.v, 0.0);
        assert!(r.w > 0.0, "turns left, towards the goal behind-left: {r:?}");
        assert_eq!(on.shim_engagements(), 1);
        for (shim, route) in [(false, true), (true, false)] {
            let mut c = controller(shim, route);
            let r = c.tick(S / 5, &behind(S / 5), &clock);
            assert_ne!(r.status, CommandStatus::RotatingToPath, "shim {shim}, route {route}: {r:?}");
            assert!(r.v > 0.0, "the policy's forward command goes out: {r:?}");
            assert_eq!(c.shim_engagements(), 0);
        }
    }
}
