//! The fixed-rate loop: iceoryx2 ports in and out, the ticker, telemetry. The only part of
//! the runtime that touches IPC and the wall clock.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::clock::{Clock, MonotonicClock, Ticker};
use crate::config::{ClockKind, Config, PolicyKind, Trigger};
use crate::control::{Controller, Inputs, ScanGeometry};
use crate::model::ModelError;
use crate::policy::{CnnLstmPolicy, CnnPolicy, Policy};
use crate::telemetry::{Summary, TelemetrySink, TickRecord};
use crate::wire::{self, CommandStatus, Goal, LaserScan, Odometry, VelocityCommand, WireError};

#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error(transparent)]
    Wire(#[from] WireError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("telemetry: {0}")]
    Telemetry(#[from] std::io::Error),
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    #[error(transparent)]
    Realtime(#[from] crate::realtime::RealtimeError),
}

/// Load the configured policy (tract plans built here, once).
pub fn load_policy(cfg: &Config) -> Result<(Box<dyn Policy>, ScanGeometry), ModelError> {
    match cfg.policy {
        PolicyKind::Cnn => {
            let p = CnnPolicy::load(&cfg.cnn_model)?;
            let g = ScanGeometry { angle_min: p.meta.lidar.angle_min as f32, angle_increment: p.meta.lidar.angle_increment as f32 };
            Ok((Box::new(p), g))
        }
        PolicyKind::CnnLstm => {
            let p = CnnLstmPolicy::load(&cfg.cnn_lstm_model, cfg.startup, Some(&cfg.cnn_model))?;
            let g = ScanGeometry { angle_min: p.meta.lidar.angle_min as f32, angle_increment: p.meta.lidar.angle_increment as f32 };
            Ok((Box::new(p), g))
        }
    }
}

struct Ports {
    scan: iceoryx2::port::subscriber::Subscriber<wire::Ipc, LaserScan, ()>,
    odom: iceoryx2::port::subscriber::Subscriber<wire::Ipc, Odometry, ()>,
    goal: iceoryx2::port::subscriber::Subscriber<wire::Ipc, Goal, ()>,
    cmd: iceoryx2::port::publisher::Publisher<wire::Ipc, VelocityCommand, ()>,
    scan_ready: iceoryx2::port::listener::Listener<wire::Ipc>,
    cmd_ready: iceoryx2::port::notifier::Notifier<wire::Ipc>,
}

/// Run until `stop` is set. On exit a zero command (`Shutdown`) is published and telemetry
/// flushed.
pub fn run(cfg: &Config, stop: &AtomicBool) -> Result<Summary, RuntimeError> {
    let (policy, geometry) = load_policy(cfg)?;
    let mut controller = Controller::new(policy, cfg.guards, cfg.stale_timeout_ns, cfg.max_goal_distance_m, geometry);
    let node = wire::create_node(&format!("e2enav_{}", std::process::id()))?;
    let ns = cfg.namespace.as_str();
    let _owner = wire::claim_namespace(&node, ns)?;
    let ports = Ports {
        scan: wire::subscriber(&node, ns, wire::SCAN)?,
        odom: wire::subscriber(&node, ns, wire::ODOM)?,
        goal: wire::subscriber(&node, ns, wire::GOAL)?,
        cmd: wire::publisher(&node, ns, wire::CMD_VEL)?,
        scan_ready: wire::listener(&node, ns, wire::SCAN_EVENT)?,
        cmd_ready: wire::notifier(&node, ns, wire::CMD_EVENT)?,
    };
    let mut telemetry = TelemetrySink::start(cfg.telemetry_records.clone())?;
    let mut recorder = cfg.recording.as_ref().map(|p| crate::record::Recorder::start(p, ns)).transpose()?;
    // After the helper threads exist, so only this thread gets the real-time settings.
    let _realtime = crate::realtime::apply(&cfg.realtime)?;
    let wall = MonotonicClock;
    let mut ticker = Ticker::new(wall.now_ns(), cfg.period_ns);
    let mut inputs = Inputs::default();
    let mut last_scan_seq = 0u64;
    let mut last_scan_wall = 0u64;
    let mut cmd_seq = 0u64;
    let mut tick_no = 0u64;
    while !stop.load(Ordering::Relaxed) {
        // Wait for a scan or the deadline, whichever comes first.
        let deadline = ticker.next_deadline();
        let now = wall.now_ns();
        let scan_event = if deadline > now {
            match cfg.trigger {
                Trigger::Scan => wire::wait_event(&ports.scan_ready, Duration::from_nanos((deadline - now).min(50_000_000)))?,
                Trigger::Deadline => {
                    std::thread::sleep(Duration::from_nanos(deadline - now));
                    false
                }
            }
        } else {
            false
        };
        let wake = wall.now_ns();
        if let Some(s) = wire::receive_latest(&ports.scan)? {
            inputs.scan = Some(s);
        }
        if let Some(o) = wire::receive_latest(&ports.odom)? {
            inputs.odom = Some(o);
        }
        if let Some(g) = wire::receive_latest(&ports.goal)? {
            inputs.goal = Some(g);
        }
        let new_scan = inputs.scan.is_some_and(|s| s.seq != last_scan_seq);
        let due = wake >= ticker.next_deadline();
        let (trigger, deadline_ns, lateness) = match cfg.trigger {
            Trigger::Scan if new_scan => {
                let _ = scan_event;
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
        }
        // The control time base: wall clock, or the simulator's time in lockstep (the newest
        // scan's stamp, advanced by the wall time since it arrived so a dead sim goes stale).
        let now = match cfg.clock {
            ClockKind::Realtime => wake,
            ClockKind::Lockstep => inputs.scan.map_or(0, |s| s.stamp_ns) + wake.saturating_sub(last_scan_wall),
        };
        let r = controller.tick(now, &inputs, &wall);
        cmd_seq += 1;
        let answered = if r.status == CommandStatus::Stale { 0 } else { r.scan_seq };
        let cmd = VelocityCommand { stamp_ns: now, seq: cmd_seq, scan_seq: answered, v: r.v, w: r.w, status: r.status as u32, _reserved: 0 };
        wire::send(&ports.cmd, cmd)?;
        let _ = ports.cmd_ready.notify();
        let done = wall.now_ns();
        if new_scan && done > wake + cfg.period_ns {
            ticker.overruns += 1;
        }
        tick_no += 1;
        if let Some(rec) = recorder.as_mut() {
            rec.send(crate::record::TickSample { tick: tick_no, now_ns: now, inputs, cmd });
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
            policy_v: r.policy.map_or(0.0, |p| p.0),
            policy_w: r.policy.map_or(0.0, |p| p.1),
            v: r.v,
            w: r.w,
            status: r.status.name(),
            source: match r.source {
                Some(crate::policy::Source::Cnn) => "cnn",
                Some(crate::policy::Source::CnnLstm) => "cnn_lstm",
                Some(crate::policy::Source::StartupCnn) => "startup_cnn",
                None => "none",
            },
        });
    }
    // Shutdown: leave the robot stopped.
    cmd_seq += 1;
    let stamp = match cfg.clock {
        ClockKind::Realtime => wall.now_ns(),
        ClockKind::Lockstep => inputs.scan.map_or(0, |s| s.stamp_ns),
    };
    wire::send(&ports.cmd, VelocityCommand { stamp_ns: stamp, seq: cmd_seq, scan_seq: 0, v: 0.0, w: 0.0, status: CommandStatus::Shutdown as u32, _reserved: 0 })?;
    let _ = ports.cmd_ready.notify();
    let summary = telemetry.finish()?;
    if let Some(rec) = recorder {
        rec.finish()?;
    }
    Ok(summary)
}
