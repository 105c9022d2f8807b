//! The fixed-rate loop: iceoryx2 ports in and out, the ticker, telemetry. The only part of
//! the runtime that touches IPC and the wall clock.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::core::clock::{Clock, Ticker};
use crate::ports::ipc::IpcPorts;
use crate::ports::realtime::MonotonicClock;
use crate::ports::config::{ClockKind, Config, Trigger};
use crate::core::control::{Controller, Inputs};
use crate::ports::model::ModelError;
use crate::ports::telemetry::{Summary, TelemetrySink, TickRecord};
use e2enav_msgs::wire::{self, CommandStatus, PolicyGoal, VelocityCommand, WireError};

#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error(transparent)]
    Wire(Box<WireError>),
    /// A port failed while the loop ran: names the service; the zero `fault` command went out.
    #[error("service {service}: {what} failed")]
    Port {
        service: String,
        what: &'static str,
        #[source]
        source: Box<WireError>,
    },
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("telemetry: {0}")]
    Telemetry(#[from] std::io::Error),
    #[error(transparent)]
    Record(#[from] crate::ports::record::RecordError),
    #[error(transparent)]
    Realtime(#[from] crate::ports::realtime::RealtimeError),
}

// iceoryx2's errors are large; boxed, a `Result` of the loop stays small.
impl From<WireError> for RuntimeError {
    fn from(e: WireError) -> Self {
        Self::Wire(Box::new(e))
    }
}

pub use crate::ports::model::load_policy;

/// What the loop needs from the outside world: the iceoryx2 ports in production
/// ([`IpcPorts`]), a scripted fake in the loop's unit tests.
pub trait LoopPorts {
    /// Block until a scan is announced or `timeout` passes; true when one was announced.
    fn wait_scan(&mut self, timeout: Duration) -> Result<bool, RuntimeError>;
    /// Take the newest samples into `inputs` (older ones stay where nothing new arrived).
    fn receive(&mut self, inputs: &mut Inputs) -> Result<(), RuntimeError>;
    /// Publish the goal the policy was fed this tick (when it ran), then the command, and wake
    /// the peer: a peer woken by the command finds the goal of the same tick already there.
    fn publish(&mut self, cmd: VelocityCommand, policy_goal: Option<PolicyGoal>) -> Result<(), RuntimeError>;
}

/// Add the route layer when the config asks for it. In real time it plans on its own thread
/// (a tick never waits for a plan); in lockstep inline, so evaluations stay deterministic (the
/// simulator waits for the command anyway). A prior map (`route.map`) is resampled to the
/// route grid here, once, and shared with the planner.
pub fn with_route(controller: Controller, cfg: &Config) -> std::io::Result<Controller> {
    if !cfg.route.enabled {
        return Ok(controller);
    }
    let prior = cfg.route_map.as_ref().map(|m| std::sync::Arc::new(crate::core::route::PriorMap::new(&m.grid, &cfg.route)));
    let planner: Box<dyn crate::core::route::PlannerPort> = match cfg.clock {
        ClockKind::Realtime => Box::new(crate::ports::planner::ThreadPlanner::start(cfg.route, prior.clone())?),
        ClockKind::Lockstep => Box::new(crate::ports::planner::LockstepPlanner::new(cfg.route, prior.clone())),
    };
    Ok(controller.with_route(crate::core::route::RouteLayer::new(cfg.route, prior.as_deref()), planner))
}

/// The controller `cfg` describes, its stages wired in the runtime's order (guards, progress
/// checker, recovery, rotation shim, and the route layer when on), around `policy`. One place,
/// so `run`, `replay` and the tests drive the same stages.
pub fn controller(cfg: &Config, policy: Box<dyn crate::core::policy::Policy>, geometry: crate::core::control::ScanGeometry) -> std::io::Result<Controller> {
    with_route(Controller::new(policy, cfg.guards.clone(), cfg.stale_timeout_ns, cfg.max_goal_distance_m, geometry).with_progress(cfg.progress).with_recovery(cfg.recovery).with_rotation_shim(cfg.rotation_shim), cfg)
}

/// Run until `stop` is set. On exit a zero command is published (`Shutdown`, or `Fault`
/// when an error ended the loop) and telemetry flushed.
pub fn run(cfg: &Config, stop: &AtomicBool) -> Result<Summary, RuntimeError> {
    let (policy, geometry) = load_policy(cfg)?;
    let mut controller = controller(cfg, policy, geometry)?;
    let node = wire::create_node(&format!("e2enav_{}", std::process::id()))?;
    let ns = cfg.namespace.as_str();
    let _owner = wire::claim_namespace(&node, ns)?;
    let mut ports = IpcPorts::open(&node, ns)?;
    let telemetry = TelemetrySink::start(cfg.telemetry_records.clone(), cfg.telemetry_plans.clone())?;
    let recorder = cfg.recording.as_ref().map(|p| crate::ports::record::Recorder::start(p, ns)).transpose()?;
    // After the helper threads exist, so only this thread gets the real-time settings.
    let _realtime = crate::ports::realtime::apply(&cfg.realtime)?;
    run_with_ports(cfg, &mut controller, &mut ports, &MonotonicClock, stop, telemetry, recorder)
}

/// The loop over any [`LoopPorts`], then the last command: zero with `Shutdown` after a
/// stop, zero with `Fault` when an error ended the loop (the error is returned, its source
/// chain kept).
pub fn run_with_ports(cfg: &Config, controller: &mut Controller, ports: &mut dyn LoopPorts, wall: &dyn Clock, stop: &AtomicBool, mut telemetry: TelemetrySink, mut recorder: Option<crate::ports::record::Recorder>) -> Result<Summary, RuntimeError> {
    let mut state = LoopState::default();
    let result = control_loop(cfg, controller, ports, wall, stop, &mut telemetry, recorder.as_mut(), &mut state);
    state.cmd_seq += 1;
    let stamp = match cfg.clock {
        ClockKind::Realtime => wall.now_ns(),
        ClockKind::Lockstep => state.inputs.scan.map_or(0, |s| s.stamp_ns),
    };
    let status = if result.is_ok() { CommandStatus::Shutdown } else { CommandStatus::Fault };
    let last = ports.publish(VelocityCommand { stamp_ns: stamp, seq: state.cmd_seq, scan_seq: 0, v: 0.0, w: 0.0, status: status as u32, changed_by: 0 }, None);
    let summary = telemetry.finish();
    let recorded = recorder.map(|r| r.finish()).transpose();
    // The loop's own error first: it is why the robot stopped.
    result?;
    last?;
    recorded?;
    Ok(summary?)
}

/// What the loop carries from tick to tick (kept outside it, so the last command after an
/// error still has the newest stamp and sequence number).
#[derive(Debug, Default)]
struct LoopState {
    inputs: Inputs,
    cmd_seq: u64,
}

#[allow(clippy::too_many_arguments)]
fn control_loop(cfg: &Config, controller: &mut Controller, ports: &mut dyn LoopPorts, wall: &dyn Clock, stop: &AtomicBool, telemetry: &mut TelemetrySink, mut recorder: Option<&mut crate::ports::record::Recorder>, state: &mut LoopState) -> Result<(), RuntimeError> {
    let mut ticker = Ticker::new(wall.now_ns(), cfg.period_ns);
    let mut last_scan_seq = 0u64;
    let mut last_scan_wall = 0u64;
    let mut tick_no = 0u64;
    // Warm-up run `prewarm_lead_ns` before the next scan is due (one period after the last one):
    // real time and scan-triggered only; none before the first scan.
    let prewarm_ns = match (cfg.trigger, cfg.clock) {
        (Trigger::Scan, ClockKind::Realtime) => cfg.prewarm_lead_ns,
        _ => 0,
    };
    let mut warmed = true;
    let mut prewarmed_tick = false;
    while !stop.load(Ordering::Relaxed) {
        // Wait for a scan or the deadline, whichever comes first (and wake for the warm-up run).
        let deadline = ticker.next_deadline();
        let now = wall.now_ns();
        let warm_at = (prewarm_ns > 0 && !warmed).then(|| (last_scan_wall + cfg.period_ns).saturating_sub(prewarm_ns));
        let until = warm_at.filter(|at| *at > now).map_or(deadline, |at| at.min(deadline));
        if until > now {
            match cfg.trigger {
                Trigger::Scan => {
                    ports.wait_scan(Duration::from_nanos((until - now).min(50_000_000)))?;
                }
                Trigger::Deadline => std::thread::sleep(Duration::from_nanos(until - now)),
            }
        }
        let wake = wall.now_ns();
        ports.receive(&mut state.inputs)?;
        let inputs = state.inputs;
        let new_scan = inputs.scan.is_some_and(|s| s.seq != last_scan_seq);
        // The warm-up run, when its time came and no new scan is waiting (one that comes during
        // it waits at most the run).
        if let Some(at) = warm_at {
            if !new_scan && wake >= at && wake < deadline {
                warmed = true;
                // A failed warm-up only costs its time: the real run reports its own error.
                prewarmed_tick = controller.policy.warm().is_ok();
                continue;
            }
        }
        let due = wake >= ticker.next_deadline();
        let (trigger, deadline_ns, lateness) = match cfg.trigger {
            Trigger::Scan if new_scan => {
                // Watchdog one and a half periods after this scan: tolerates scan jitter.
                ticker.realign(wake + cfg.period_ns / 2);
                let lateness = match cfg.clock {
                    ClockKind::Realtime => wake.saturating_sub(inputs.scan.map_or(wake, |s| s.stamp_ns)),
                    ClockKind::Lockstep => 0,
                };
                ("scan", wake, lateness)
            }
            Trigger::Scan if due => {
                let t = ticker.fire(wake);
                ("watchdog", t.deadline_ns, wake.saturating_sub(t.deadline_ns))
            }
            Trigger::Deadline if due => {
                let t = ticker.fire(wake);
                ("deadline", t.deadline_ns, wake.saturating_sub(t.deadline_ns))
            }
            _ => continue,
        };
        let skipped = match inputs.scan {
            Some(s) if new_scan && last_scan_seq != 0 => s.seq.saturating_sub(last_scan_seq + 1),
            _ => 0,
        };
        if new_scan {
            last_scan_seq = inputs.scan.map_or(0, |s| s.seq);
            last_scan_wall = wake;
            warmed = false;
        }
        if cfg.clock == ClockKind::Lockstep && !new_scan {
            // The simulator's time stands still between its scans: a tick without a new one
            // would feed the policy the same frame twice (its window, the limiter's reference and
            // the progress checker would move on), and any extra command could displace the
            // answer to the last scan on the latest-only cmd_vel before the simulator reads it.
            // Either would make a run depend on the machine's load. So nothing: one command per
            // scan, answering it.
            continue;
        }
        let prewarmed = std::mem::take(&mut prewarmed_tick);
        // The control time base: wall clock, or the simulator's time in lockstep (the stamp of
        // the scan this tick answers).
        let now = match cfg.clock {
            ClockKind::Realtime => wake,
            ClockKind::Lockstep => inputs.scan.map_or(0, |s| s.stamp_ns),
        };
        let r = controller.tick(now, &inputs, wall);
        state.cmd_seq += 1;
        // A command answers the scan that triggered its tick, whatever its status (a client
        // waiting for that seq gets its answer); a watchdog's stale command answers none.
        let answered = if new_scan || r.status != CommandStatus::Stale { r.scan_seq } else { 0 };
        let cmd = VelocityCommand { stamp_ns: now, seq: state.cmd_seq, scan_seq: answered, v: r.v, w: r.w, status: r.status as u32, changed_by: r.changed_by };
        let [gx, gy, gt] = r.policy_goal;
        let policy_goal = r.policy.map(|_| PolicyGoal { stamp_ns: now, scan_seq: r.scan_seq, goal_id: r.goal_id, x: gx, y: gy, theta: gt, subgoal: u32::from(r.subgoal), reserved: 0 });
        ports.publish(cmd, policy_goal)?;
        let done = wall.now_ns();
        if new_scan && done > wake + cfg.period_ns {
            ticker.overruns += 1;
        }
        tick_no += 1;
        if let Some(rec) = recorder.as_deref_mut() {
            rec.send(crate::ports::record::TickSample { tick: tick_no, now_ns: now, inputs, cmd });
        }
        telemetry.send(TickRecord {
            tick: tick_no,
            trigger,
            deadline_ns,
            wake_ns: wake,
            wake_lateness_ns: lateness,
            scan_seq: r.scan_seq,
            scans_skipped: skipped,
            overruns: ticker.overruns,
            scan_age_ns: r.scan_age_ns.min(u64::MAX / 2),
            odom_age_ns: r.odom_age_ns.min(u64::MAX / 2),
            goal_id: r.goal_id,
            invalid_beams: r.invalid_beams,
            preprocess_ns: r.preprocess_ns,
            inference_ns: r.inference_ns,
            guard_ns: r.guard_ns,
            compute_ns: done - wake,
            scan_to_cmd_ns: match cfg.clock {
                ClockKind::Realtime if trigger == "scan" => done.saturating_sub(inputs.scan.map_or(done, |s| s.stamp_ns)),
                _ => 0,
            },
            plan_ns: r.plan_ns,
            prewarmed,
            policy_goal: r.policy_goal,
            policy_goal_odom: r.policy_goal_odom,
            policy_v: r.policy.map_or(0.0, |p| p.0),
            policy_w: r.policy.map_or(0.0, |p| p.1),
            v: r.v,
            w: r.w,
            status: r.status.name(),
            changed_by: r.changed_by,
            source: match r.source {
                Some(crate::core::policy::Source::Cnn) => "cnn",
                Some(crate::core::policy::Source::CnnLstm) => "cnn_lstm",
                Some(crate::core::policy::Source::StartupCnn) => "startup_cnn",
                Some(crate::core::policy::Source::RecoveryCnn) => "recovery_cnn",
                Some(crate::core::policy::Source::Blend) => "blend",
                None => "none",
            },
        });
        // A path the route layer adopted this tick: its buffer moves on to the plans file.
        if let Some(points) = controller.take_new_path() {
            telemetry.send_plan(tick_no, r.goal_id, points);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::control::ScanGeometry;
    use crate::core::policy::{InferenceError, Policy, PolicyOutput, Source};
    use crate::ports::realtime::MonotonicClock;
    use e2enav_msgs::wire::{Goal, LaserScan, Odometry, BEAMS};

    /// A constant policy: the loop's logic, not a model, is under test here.
    struct Constant;
    impl Policy for Constant {
        fn name(&self) -> &'static str {
            "constant"
        }
        fn reset(&mut self) {}
        fn prepare(&mut self, _: &[f32; BEAMS], _: [f64; 3]) {}
        fn infer(&mut self) -> Result<PolicyOutput, InferenceError> {
            Ok(PolicyOutput { v: 0.1, w: 0.0, source: Source::Cnn })
        }
    }

    /// Scripted ports: a fresh scan on every receive until `fail_at`, where receiving fails.
    struct Scripted {
        receives: u64,
        fail_at: u64,
        published: Vec<VelocityCommand>,
    }
    impl LoopPorts for Scripted {
        fn wait_scan(&mut self, _: Duration) -> Result<bool, RuntimeError> {
            Ok(true)
        }
        fn receive(&mut self, inputs: &mut Inputs) -> Result<(), RuntimeError> {
            self.receives += 1;
            if self.receives == self.fail_at {
                let source = WireError::Contended { name: "robot0/scan".into(), attempts: 99 };
                return Err(RuntimeError::Port { service: "robot0/scan".into(), what: "receive", source: Box::new(source) });
            }
            let t = self.receives * 200_000_000;
            let mut scan = LaserScan { seq: self.receives, stamp_ns: t, ..LaserScan::default() };
            scan.ranges = [2.0; BEAMS];
            inputs.scan = Some(scan);
            inputs.odom = Some(Odometry { stamp_ns: t, seq: self.receives, ..Odometry::default() });
            inputs.goal = Some(Goal { stamp_ns: 0, id: 1, x: 2.0, y: 0.0, theta: 0.0 });
            Ok(())
        }
        fn publish(&mut self, cmd: VelocityCommand, _: Option<PolicyGoal>) -> Result<(), RuntimeError> {
            self.published.push(cmd);
            Ok(())
        }
    }

    #[test]
    fn an_error_that_ends_the_loop_leaves_a_zero_fault_command() {
        let mut cfg = Config::load(&crate::ports::config::default_config_path().unwrap()).unwrap();
        cfg.clock = ClockKind::Lockstep;
        cfg.trigger = Trigger::Scan;
        let geometry = ScanGeometry { angle_min: 0.0, angle_increment: core::f32::consts::TAU / BEAMS as f32 };
        let mut controller = Controller::new(Box::new(Constant), cfg.guards.clone(), cfg.stale_timeout_ns, cfg.max_goal_distance_m, geometry);
        let mut ports = Scripted { receives: 0, fail_at: 5, published: Vec::new() };
        let stop = AtomicBool::new(false);
        let telemetry = TelemetrySink::start(None, None).unwrap();
        let err = run_with_ports(&cfg, &mut controller, &mut ports, &MonotonicClock, &stop, telemetry, None).unwrap_err();
        // The error names the service and keeps its source.
        assert!(err.to_string().contains("robot0/scan") && err.to_string().contains("receive"), "{err}");
        let source = std::error::Error::source(&err).expect("the wire error is kept as the source");
        assert!(source.to_string().contains("99 attempts"), "{source}");
        // Four ticks drove, then the last command: zero, status fault, with the next sequence number.
        assert_eq!(ports.published.len(), 5, "{:?}", ports.published);
        assert!(ports.published[..4].iter().all(|c| c.v > 0.0 && c.status != CommandStatus::Fault as u32));
        let last = ports.published[4];
        assert_eq!((last.v, last.w, last.status, last.seq), (0.0, 0.0, CommandStatus::Fault as u32, 5));
    }

    #[test]
    fn a_stop_leaves_a_zero_shutdown_command() {
        let cfg = Config::load(&crate::ports::config::default_config_path().unwrap()).unwrap();
        let geometry = ScanGeometry { angle_min: 0.0, angle_increment: core::f32::consts::TAU / BEAMS as f32 };
        let mut controller = Controller::new(Box::new(Constant), cfg.guards.clone(), cfg.stale_timeout_ns, cfg.max_goal_distance_m, geometry);
        let mut ports = Scripted { receives: 0, fail_at: u64::MAX, published: Vec::new() };
        let stop = AtomicBool::new(true);
        run_with_ports(&cfg, &mut controller, &mut ports, &MonotonicClock, &stop, TelemetrySink::start(None, None).unwrap(), None).unwrap();
        assert_eq!(ports.published.len(), 1);
        assert_eq!(ports.published[0].status, CommandStatus::Shutdown as u32);
    }

    #[test]
    fn a_stale_command_answering_a_scan_keeps_its_seq() {
        // Lockstep: the scan's stamp is the time base, so make odometry old instead.
        struct OldOdom(u64, Vec<VelocityCommand>);
        impl LoopPorts for OldOdom {
            fn wait_scan(&mut self, _: Duration) -> Result<bool, RuntimeError> {
                Ok(true)
            }
            fn receive(&mut self, inputs: &mut Inputs) -> Result<(), RuntimeError> {
                self.0 += 1;
                let t = 10_000_000_000 + self.0 * 200_000_000;
                inputs.scan = Some(LaserScan { seq: 40 + self.0, stamp_ns: t, ranges: [2.0; BEAMS], ..LaserScan::default() });
                inputs.odom = Some(Odometry { stamp_ns: 1, ..Odometry::default() });
                inputs.goal = Some(Goal { stamp_ns: 0, id: 1, x: 2.0, y: 0.0, theta: 0.0 });
                Ok(())
            }
            fn publish(&mut self, cmd: VelocityCommand, _: Option<PolicyGoal>) -> Result<(), RuntimeError> {
                self.1.push(cmd);
                if self.1.len() >= 3 {
                    return Err(RuntimeError::Port { service: "test".into(), what: "send", source: Box::new(WireError::Contended { name: "test".into(), attempts: 1 }) });
                }
                Ok(())
            }
        }
        let mut cfg = Config::load(&crate::ports::config::default_config_path().unwrap()).unwrap();
        cfg.clock = ClockKind::Lockstep;
        let geometry = ScanGeometry { angle_min: 0.0, angle_increment: core::f32::consts::TAU / BEAMS as f32 };
        let mut controller = Controller::new(Box::new(Constant), cfg.guards.clone(), cfg.stale_timeout_ns, cfg.max_goal_distance_m, geometry);
        let mut ports = OldOdom(0, Vec::new());
        let stop = AtomicBool::new(false);
        assert!(run_with_ports(&cfg, &mut controller, &mut ports, &MonotonicClock, &stop, TelemetrySink::start(None, None).unwrap(), None).is_err());
        let first = ports.1[0];
        assert_eq!(first.status, CommandStatus::Stale as u32);
        assert_eq!(first.scan_seq, 41, "the stale command answers the scan that triggered it");
    }

    use crate::core::clock::ManualClock;
    use std::cell::RefCell;
    use std::rc::Rc;

    /// Ports on a manual clock: a scan every `gap_ns` (the first at `gap_ns`); waiting moves
    /// the clock to the next scan or to the timeout, whichever comes first. Stops after `scans`;
    /// keeps what was published.
    struct Timed {
        clock: Rc<ManualClock>,
        gap_ns: u64,
        next_scan: u64,
        seq: u64,
        scans: u64,
        stop: Rc<AtomicBool>,
        published: Vec<VelocityCommand>,
    }
    impl Timed {
        fn new(clock: Rc<ManualClock>, gap_ns: u64, scans: u64, stop: Rc<AtomicBool>) -> Self {
            Self { clock, gap_ns, next_scan: gap_ns, seq: 0, scans, stop, published: Vec::new() }
        }
    }
    impl LoopPorts for Timed {
        fn wait_scan(&mut self, timeout: Duration) -> Result<bool, RuntimeError> {
            let now = self.clock.now_ns();
            let until = now + timeout.as_nanos() as u64;
            self.clock.set(until.min(self.next_scan).max(now));
            Ok(self.next_scan <= until)
        }
        fn receive(&mut self, inputs: &mut Inputs) -> Result<(), RuntimeError> {
            if self.clock.now_ns() >= self.next_scan {
                self.seq += 1;
                inputs.scan = Some(LaserScan { seq: self.seq, stamp_ns: self.next_scan, ranges: [2.0; BEAMS], ..LaserScan::default() });
                inputs.odom = Some(Odometry { stamp_ns: self.next_scan, seq: self.seq, ..Odometry::default() });
                inputs.goal = Some(Goal { stamp_ns: 0, id: 1, x: 2.0, y: 0.0, theta: 0.0 });
                self.next_scan += self.gap_ns;
                if self.seq >= self.scans {
                    self.stop.store(true, Ordering::Relaxed);
                }
            }
            Ok(())
        }
        fn publish(&mut self, cmd: VelocityCommand, _: Option<PolicyGoal>) -> Result<(), RuntimeError> {
            self.published.push(cmd);
            Ok(())
        }
    }

    /// A constant policy that notes the clock at each warm-up run.
    struct Warmed(Rc<ManualClock>, Rc<RefCell<Vec<u64>>>);
    impl Policy for Warmed {
        fn name(&self) -> &'static str {
            "warmed"
        }
        fn reset(&mut self) {}
        fn prepare(&mut self, _: &[f32; BEAMS], _: [f64; 3]) {}
        fn infer(&mut self) -> Result<PolicyOutput, InferenceError> {
            Ok(PolicyOutput { v: 0.1, w: 0.0, source: Source::Cnn })
        }
        fn warm(&mut self) -> Result<(), InferenceError> {
            self.1.borrow_mut().push(self.0.now_ns());
            Ok(())
        }
    }

    /// The clock at each warm-up run of a loop over 6 scans (200 ms apart) with `lead_ms`.
    fn warm_times(clock_kind: ClockKind, lead_ms: u64) -> Vec<u64> {
        let mut cfg = Config::load(&crate::ports::config::default_config_path().unwrap()).unwrap();
        cfg.clock = clock_kind;
        cfg.trigger = Trigger::Scan;
        cfg.prewarm_lead_ns = lead_ms * 1_000_000;
        let clock = Rc::new(ManualClock::new(1));
        let seen = Rc::new(RefCell::new(Vec::new()));
        let geometry = ScanGeometry { angle_min: 0.0, angle_increment: core::f32::consts::TAU / BEAMS as f32 };
        let mut controller = Controller::new(Box::new(Warmed(clock.clone(), seen.clone())), cfg.guards.clone(), cfg.stale_timeout_ns, cfg.max_goal_distance_m, geometry);
        let stop = Rc::new(AtomicBool::new(false));
        let mut ports = Timed::new(clock.clone(), 200_000_000, 6, stop.clone());
        run_with_ports(&cfg, &mut controller, &mut ports, &*clock, &stop, TelemetrySink::start(None, None).unwrap(), None).unwrap();
        let v = seen.borrow().clone();
        v
    }

    #[test]
    fn the_warm_up_run_comes_its_lead_before_each_due_scan_and_only_in_real_time() {
        // After each of the first 5 scans (200, 400, … ms), one warm-up run 10 ms before the next.
        let t = warm_times(ClockKind::Realtime, 10);
        assert_eq!(t, (1..=5u64).map(|k| k * 200_000_000 + 190_000_000).collect::<Vec<_>>());
        // Off, and never in lockstep (the simulator waits for the command anyway).
        assert!(warm_times(ClockKind::Realtime, 0).is_empty());
        assert!(warm_times(ClockKind::Lockstep, 10).is_empty());
    }

    /// A constant policy that counts the frames it was given.
    struct Counting(Rc<RefCell<u64>>);
    impl Policy for Counting {
        fn name(&self) -> &'static str {
            "counting"
        }
        fn reset(&mut self) {}
        fn prepare(&mut self, _: &[f32; BEAMS], _: [f64; 3]) {
            *self.0.borrow_mut() += 1;
        }
        fn infer(&mut self) -> Result<PolicyOutput, InferenceError> {
            Ok(PolicyOutput { v: 0.1, w: 0.0, source: Source::Cnn })
        }
    }

    /// Frames the policy was given and the commands published over 6 scans `gap_ms` apart.
    fn frames_and_commands(clock_kind: ClockKind, gap_ms: u64) -> (u64, Vec<VelocityCommand>) {
        let mut cfg = Config::load(&crate::ports::config::default_config_path().unwrap()).unwrap();
        cfg.clock = clock_kind;
        cfg.trigger = Trigger::Scan;
        cfg.prewarm_lead_ns = 0;
        let clock = Rc::new(ManualClock::new(1));
        let frames = Rc::new(RefCell::new(0));
        let geometry = ScanGeometry { angle_min: 0.0, angle_increment: core::f32::consts::TAU / BEAMS as f32 };
        let mut controller = Controller::new(Box::new(Counting(frames.clone())), cfg.guards.clone(), cfg.stale_timeout_ns, cfg.max_goal_distance_m, geometry);
        let stop = Rc::new(AtomicBool::new(false));
        let mut ports = Timed::new(clock.clone(), gap_ms * 1_000_000, 6, stop.clone());
        run_with_ports(&cfg, &mut controller, &mut ports, &*clock, &stop, TelemetrySink::start(None, None).unwrap(), None).unwrap();
        let n = *frames.borrow();
        (n, ports.published)
    }

    #[test]
    fn a_slow_lockstep_simulator_gets_one_tick_and_one_command_per_scan() {
        let answers = |cmds: &[VelocityCommand]| cmds.iter().filter(|c| c.scan_seq != 0).map(|c| c.scan_seq).collect::<Vec<_>>();
        // Real time, scans 450 ms apart: the watchdog (1.5 periods after a scan) ticks again
        // with the newest inputs, so the policy gets some frames twice.
        let (frames, _) = frames_and_commands(ClockKind::Realtime, 450);
        assert!(frames > 6, "{frames}");
        // Lockstep, gaps under and over the 0.5 s stale timeout: one frame and one command per
        // scan, each answering its scan with the policy's command, then the shutdown command.
        for gap_ms in [450, 900] {
            let (frames, cmds) = frames_and_commands(ClockKind::Lockstep, gap_ms);
            assert_eq!(frames, 6, "gap {gap_ms} ms");
            assert_eq!(answers(&cmds), (1..=6).collect::<Vec<u64>>(), "gap {gap_ms} ms");
            assert_eq!(cmds.len(), 7, "gap {gap_ms} ms: {cmds:?}");
            assert!(cmds[..6].iter().all(|c| c.status == CommandStatus::Policy as u32), "gap {gap_ms} ms: {cmds:?}");
            assert_eq!(cmds[6].status, CommandStatus::Shutdown as u32);
        }
    }
}
