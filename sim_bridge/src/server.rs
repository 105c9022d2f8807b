//! The bridge: runs a [`Sim`] as an iceoryx2 peer. Publishes scan, odometry, goal and the
//! status stream for a robot namespace and applies the velocity commands that come back.
//!
//! Two clocks:
//! - **Lockstep**: after publishing scan `k` the bridge waits for the command answering `k`
//!   (or `lockstep_timeout` of wall time), then advances exactly one 200 ms step. Runs are
//!   deterministic and as fast as the controller.
//! - **Real time**: scans go out every 200 ms of wall clock on absolute deadlines; the
//!   newest command received during the period drives the next step.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub use e2enav_msgs::files::LabelGoal;
use e2enav_msgs::wire::{self, CommandStatus, EpisodeState, Goal, LaserScan, Odometry, PolicyGoal, SimStatus, VelocityCommand, WireError};

use rand::{Rng, SeedableRng};

use crate::sim::{EpisodeReport, Observation, Sim};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[value(rename_all = "snake_case")]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    Lockstep,
    Realtime,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[value(rename_all = "snake_case")]
#[serde(rename_all = "snake_case")]
pub enum Controller {
    /// Commands come from a peer over `cmd_vel` (the e2enav runtime).
    External,
    /// The built-in DWA + A* expert drives; its commands are published on `cmd_vel` too.
    Expert,
}

#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub namespace: String,
    pub clock: ClockMode,
    pub controller: Controller,
    /// Episodes to run (`None`: until stopped).
    pub episodes: Option<u64>,
    pub first_episode: u64,
    /// Stop after this much wall time (soak runs).
    pub duration: Option<Duration>,
    /// Lockstep: wall time to wait for a command before stepping without one.
    pub lockstep_timeout: Duration,
    /// Lockstep: wall time to wait for the first command (the peer starting up).
    pub startup_timeout: Duration,
    /// JSON-lines file receiving one report per finished episode, written as each ends.
    pub report: Option<std::path::PathBuf>,
    /// JSON-lines file receiving one record per step: pose, the command applied and what the
    /// expert would command in the same state (for learned-vs-expert comparisons).
    pub trace: Option<std::path::PathBuf>,
    /// In the trace, the expert's command is computed on every step of the first this many
    /// episodes (`None`: all) …
    pub trace_expert_episodes: Option<u64>,
    /// … and on the first this many steps of every episode.
    pub trace_expert_steps: u64,
    /// DAgger rollouts: label every visited state with the expert's command and write the
    /// frames as a dataset split (`None`: off).
    pub dagger: Option<DaggerConfig>,
}

/// DAgger (Ross, Gordon & Bagnell 2011): the executed command is the expert's with
/// probability `beta`, else the peer's (the learned policy); every visited state is written
/// with the expert's command as its label, in the format `collect` writes.
#[derive(Debug, Clone)]
pub struct DaggerConfig {
    pub beta: f64,
    /// Seed of the mixing draws (one stream per episode, so shards equal a serial run).
    pub seed: u64,
    /// Dataset split directory to write (`lidar.npy`, …, `meta.json`).
    pub out: std::path::PathBuf,
    /// Value stored in `world.npy`.
    pub world_id: u8,
    /// Episode ids in `episode.npy` are `episode_base + episode index`.
    pub episode_base: i32,
    /// Which goal the expert's labels (and the recorded goal input) are toward.
    pub label_goal: LabelGoal,
}

/// What a DAgger rollout recorded.
#[derive(Debug, Default)]
struct DaggerRecording {
    frames: crate::dataset::Frames,
    expert_steps: u64,
    learner_steps: u64,
    /// `LabelGoal::Policy`: steps labelled toward the policy's goal, and steps that fell back
    /// to the real goal for want of a policy goal for that scan or of a path to it.
    policy_goal_labels: u64,
    fallback_no_policy_goal: u64,
    fallback_unreachable: u64,
}

pub use e2enav_msgs::files::TraceStep;

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Wire(#[from] WireError),
    #[error("cannot write episode report {path}: {source}")]
    Report { path: std::path::PathBuf, source: std::io::Error },
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    #[error("cannot write the DAgger dataset: {0}")]
    Dataset(#[from] crate::dataset::DatasetError),
    #[error("cannot write {path}: {message}")]
    Meta { path: std::path::PathBuf, message: String },
    #[error("no command arrived on {service} within {secs:.1} s of the first scan (is the runtime running on this namespace?)")]
    NoPeer { service: String, secs: f64 },
}

struct Ports {
    scan: iceoryx2::port::publisher::Publisher<wire::Ipc, LaserScan, ()>,
    odom: iceoryx2::port::publisher::Publisher<wire::Ipc, Odometry, ()>,
    goal: iceoryx2::port::publisher::Publisher<wire::Ipc, Goal, ()>,
    status: iceoryx2::port::publisher::Publisher<wire::Ipc, SimStatus, ()>,
    cmd_pub: iceoryx2::port::publisher::Publisher<wire::Ipc, VelocityCommand, ()>,
    cmd: iceoryx2::port::subscriber::Subscriber<wire::Ipc, VelocityCommand, ()>,
    policy_goal: iceoryx2::port::subscriber::Subscriber<wire::Ipc, PolicyGoal, ()>,
    scan_ready: iceoryx2::port::notifier::Notifier<wire::Ipc>,
    cmd_ready: iceoryx2::port::listener::Listener<wire::Ipc>,
}

/// Run the bridge until the episode count, the duration or `stop` ends it.
pub fn serve(sim: &mut Sim, cfg: &ServeConfig, stop: &AtomicBool) -> Result<Vec<EpisodeReport>, ServeError> {
    let node = wire::create_node(&format!("sim_bridge_{}", std::process::id()))?;
    let ns = cfg.namespace.as_str();
    let ports = Ports {
        scan: wire::publisher(&node, ns, wire::SCAN)?,
        odom: wire::publisher(&node, ns, wire::ODOM)?,
        goal: wire::publisher(&node, ns, wire::GOAL)?,
        status: wire::publisher(&node, ns, wire::SIM_STATUS)?,
        cmd_pub: wire::publisher(&node, ns, wire::CMD_VEL)?,
        cmd: wire::subscriber(&node, ns, wire::CMD_VEL)?,
        policy_goal: wire::subscriber(&node, ns, wire::POLICY_GOAL)?,
        scan_ready: wire::notifier(&node, ns, wire::SCAN_EVENT)?,
        cmd_ready: wire::listener(&node, ns, wire::CMD_EVENT)?,
    };
    let mut report_file = match &cfg.report {
        Some(p) => Some(std::fs::OpenOptions::new().create(true).append(true).open(p).map_err(|source| ServeError::Report { path: p.clone(), source })?),
        None => None,
    };
    let open_append = |p: &std::path::PathBuf| {
        std::fs::OpenOptions::new().create(true).append(true).open(p).map(std::io::BufWriter::new).map_err(|source| ServeError::Report { path: p.clone(), source })
    };
    let mut trace_file = cfg.trace.as_ref().map(open_append).transpose()?;
    let started = Instant::now();
    let period = Duration::from_secs_f64(sim.cfg.step_dt);
    let mut deadline = Instant::now();
    let mut total_steps: u64 = 0;
    let mut seq: u64 = 0;
    let mut reports = Vec::new();
    let mut peer_seen = cfg.controller == Controller::Expert;
    let mut peer_ready = peer_seen;
    let mut ep = cfg.first_episode;
    let mut dagger = cfg.dagger.as_ref().map(|_| DaggerRecording::default());
    let mut policy_goal_expert = crate::expert::MovingGoalExpert::default();
    'episodes: loop {
        if cfg.episodes.is_some_and(|n| ep >= cfg.first_episode + n) || stop.load(Ordering::Relaxed) || cfg.duration.is_some_and(|d| started.elapsed() >= d) {
            break;
        }
        sim.reset(ep)?;
        policy_goal_expert.reset();
        let mut mix_rng = cfg.dagger.as_ref().map(|d| rand_chacha::ChaCha8Rng::seed_from_u64(crate::sim::mix(d.seed ^ 0xDA66, ep)));
        let goal_id = ep + 1;
        let stamp = |steps: u64| match cfg.clock {
            ClockMode::Lockstep => steps * period.as_nanos() as u64,
            ClockMode::Realtime => wire::monotonic_ns(),
        };
        wire::send(&ports.goal, Goal { stamp_ns: stamp(total_steps), id: goal_id, x: sim.goal.0, y: sim.goal.1, theta: sim.goal.2 })?;
        while sim.episode_state == EpisodeState::Running {
            // A stop or the end of the soak duration ends the run mid-episode (that episode is
            // not reported: it has no outcome).
            if stop.load(Ordering::Relaxed) || cfg.duration.is_some_and(|d| started.elapsed() >= d) {
                break 'episodes;
            }
            if cfg.clock == ClockMode::Realtime {
                // Absolute deadlines: no drift. If a period was missed, skip to the next slot.
                let now = Instant::now();
                if deadline > now {
                    std::thread::sleep(deadline - now);
                } else if now - deadline > period {
                    deadline = now;
                }
                deadline += period;
            }
            let obs = sim.observe();
            seq += 1;
            let now_stamp = stamp(total_steps);
            // Re-send the goal with every scan: a controller that (re)starts mid-episode gets
            // it at once (iceoryx2 delivers history to late joiners only on the next send).
            wire::send(&ports.goal, Goal { stamp_ns: now_stamp, id: goal_id, x: sim.goal.0, y: sim.goal.1, theta: sim.goal.2 })?;
            publish_observation(&ports, &obs, seq, now_stamp)?;
            let traced_expert = trace_file.is_some() && (cfg.trace_expert_episodes.is_none_or(|k| ep < cfg.first_episode + k) || sim.step < cfg.trace_expert_steps);
            let expert_cmd = if cfg.controller == Controller::Expert || traced_expert || dagger.is_some() { Some(sim.expert_command()) } else { None };
            let mut cmd_status = None;
            let cmd = match cfg.controller {
                Controller::Expert => {
                    let c = expert_cmd.expect("computed for the expert");
                    wire::send(&ports.cmd_pub, VelocityCommand { stamp_ns: now_stamp, seq, scan_seq: seq, v: c.0, w: c.1, status: CommandStatus::Expert as u32, changed_by: 0 })?;
                    Some(c)
                }
                Controller::External => match cfg.clock {
                    ClockMode::Lockstep => {
                        let timeout = if peer_seen { cfg.lockstep_timeout } else { cfg.startup_timeout };
                        let mut c = wait_for_answer(&ports, seq, &obs, now_stamp, timeout, !peer_seen, stop)?;
                        // Start-up handshake: a controller that answers before it has all its
                        // inputs (the goal, or odometry: each subscription connects on this
                        // side's next send, so a scan can reach a controller whose odometry or
                        // goal subscription came a moment later) gets this step again, same
                        // state and stamp, so a run's first step is like any other and a
                        // sharded evaluation equals a serial one whatever the machine's load.
                        let mut repeats = 0;
                        while !peer_ready && repeats < 50 && c.is_some_and(|c| answered_without_inputs(c.2)) {
                            repeats += 1;
                            seq += 1;
                            wire::send(&ports.goal, Goal { stamp_ns: now_stamp, id: goal_id, x: sim.goal.0, y: sim.goal.1, theta: sim.goal.2 })?;
                            publish_observation(&ports, &obs, seq, now_stamp)?;
                            c = wait_for_answer(&ports, seq, &obs, now_stamp, timeout, false, stop)?;
                        }
                        let unready = c.is_some_and(|c| answered_without_inputs(c.2));
                        peer_ready |= c.is_some() && !unready;
                        sim.unready_commands += u32::from(unready);
                        cmd_status = c.map(|c| c.2);
                        let c = c.map(|c| (c.0, c.1));
                        if c.is_none() && !peer_seen {
                            return Err(ServeError::NoPeer { service: wire::service_name(ns, wire::CMD_VEL.suffix), secs: timeout.as_secs_f64() });
                        }
                        peer_seen |= c.is_some();
                        c
                    }
                    ClockMode::Realtime => {
                        // Take the newest command that arrives before the next deadline.
                        let mut latest = None;
                        loop {
                            let now = Instant::now();
                            if now >= deadline {
                                break;
                            }
                            wire::wait_event(&ports.cmd_ready, deadline - now)?;
                            if let Some(c) = wire::receive_latest(&ports.cmd)? {
                                if c.scan_seq == seq || latest.is_none() {
                                    latest = Some((c.v, c.w));
                                }
                            }
                        }
                        latest
                    }
                },
            };
            // DAgger: label the state with the expert's command; execute the expert's with
            // probability β (the learned one otherwise).
            let mut label = expert_cmd;
            let cmd = match (dagger.as_mut(), cfg.dagger.as_ref(), mix_rng.as_mut(), expert_cmd) {
                (Some(rec), Some(d), Some(rng), Some(e)) => {
                    let (e, goal_input) = match d.label_goal {
                        LabelGoal::Real => (e, None),
                        // A goal for another scan, or a non-finite one (a foreign publisher), is no goal.
                        LabelGoal::Policy => match wire::receive_latest(&ports.policy_goal)?.filter(|g| g.scan_seq == seq && [g.x, g.y, g.theta].iter().all(|v| v.is_finite())) {
                            None => {
                                rec.fallback_no_policy_goal += 1;
                                (e, None)
                            }
                            Some(g) => {
                                // The runtime's relative goal (robot frame at this step's pose) in the world frame.
                                let [x, y, theta] = e2enav_msgs::frames::goal_from_robot_frame((obs.state.x, obs.state.y, obs.state.theta), (g.x, g.y, g.theta));
                                match policy_goal_expert.command(&sim.grid, &sim.state, (x, y, theta), crate::expert::DwaParams::default()) {
                                    Some(c) => {
                                        rec.policy_goal_labels += 1;
                                        (c, Some([g.x as f32, g.y as f32, g.theta as f32]))
                                    }
                                    None => {
                                        rec.fallback_unreachable += 1;
                                        (e, None)
                                    }
                                }
                            }
                        },
                    };
                    label = Some(e);
                    crate::collect::record_frame(&mut rec.frames, &obs, goal_input, e, sim, d.episode_base.saturating_add(ep as i32), d.world_id);
                    if rng.random_bool(d.beta.clamp(0.0, 1.0)) {
                        rec.expert_steps += 1;
                        Some(e)
                    } else {
                        rec.learner_steps += 1;
                        cmd
                    }
                }
                _ => cmd,
            };
            if let Some(f) = trace_file.as_mut() {
                let t = TraceStep {
                    episode: sim.episode,
                    step: sim.step,
                    x: obs.state.x,
                    y: obs.state.y,
                    theta: obs.state.theta,
                    v: cmd.map(|c| c.0),
                    w: cmd.map(|c| c.1),
                    status: if cfg.controller == Controller::Expert { Some(CommandStatus::Expert as u32) } else { cmd_status },
                    v_expert: label.map(|e| e.0),
                    w_expert: label.map(|e| e.1),
                    min_range: Sim::min_range(&obs.ranges, &sim.cfg.lidar),
                };
                serde_json::to_writer(&mut *f, &t).map_err(|e| ServeError::Report { path: cfg.trace.clone().unwrap_or_default(), source: e.into() })?;
                f.write_all(b"\n").map_err(|source| ServeError::Report { path: cfg.trace.clone().unwrap_or_default(), source })?;
            }
            let state = sim.advance(cmd);
            total_steps += 1;
            publish_status(&ports, sim, state, stamp(total_steps))?;
        }
        let report = sim.report();
        if let (Some(f), Some(p)) = (report_file.as_mut(), cfg.report.as_ref()) {
            let line = serde_json::to_string(&report).expect("report serialises");
            writeln!(f, "{line}").and_then(|_| f.flush()).map_err(|source| ServeError::Report { path: p.clone(), source })?;
        }
        reports.push(report);
        if let Some(f) = trace_file.as_mut() {
            f.flush().map_err(|source| ServeError::Report { path: cfg.trace.clone().unwrap_or_default(), source })?;
        }
        ep += 1;
    }
    // Leave "no goal" behind so a runtime that keeps running holds still.
    wire::send(&ports.goal, Goal { stamp_ns: 0, id: 0, x: 0.0, y: 0.0, theta: 0.0 })?;
    if let (Some(rec), Some(d)) = (dagger, cfg.dagger.as_ref()) {
        write_dagger(&rec, d, sim, &reports)?;
    }
    Ok(reports)
}

/// Write a DAgger split: the frames (the `collect` format) and a `meta.json` saying how they
/// were made.
fn write_dagger(rec: &DaggerRecording, d: &DaggerConfig, sim: &Sim, reports: &[EpisodeReport]) -> Result<(), ServeError> {
    use crate::dataset::{FLAG_HARD_TURN, FLAG_NEAR_OBSTACLE, FLAG_STARTUP};
    rec.frames.write(&d.out, false)?;
    let lidar = &sim.cfg.lidar;
    let ok = reports.iter().filter(|r| r.outcome == "success").count();
    let meta = serde_json::json!({
        "worlds": [sim.spec.name.clone()],
        "frames": rec.frames.len(),
        "episodes": reports.len(),
        "seed": sim.cfg.seed,
        "dagger": {"beta": d.beta, "mix_seed": d.seed, "expert_steps": rec.expert_steps, "learner_steps": rec.learner_steps,
                   "episode_success": ok, "labels": "the expert's command in every visited state",
                   "label_goal": d.label_goal, "policy_goal_labels": rec.policy_goal_labels,
                   "fallback_no_policy_goal": rec.fallback_no_policy_goal, "fallback_unreachable": rec.fallback_unreachable},
        "lidar": {"beams": 360, "angle_min": lidar.angle_min, "angle_increment": lidar.angle_increment, "range_min": lidar.range_min, "range_max": lidar.range_max, "noise_std": lidar.noise_std},
        "shares": {"hard_turn": rec.frames.share(FLAG_HARD_TURN), "startup": rec.frames.share(FLAG_STARTUP), "near_obstacle": rec.frames.share(FLAG_NEAR_OBSTACLE)},
    });
    let path = d.out.join("meta.json");
    let text = serde_json::to_string_pretty(&meta).map_err(|e| ServeError::Meta { path: path.clone(), message: e.to_string() })?;
    std::fs::write(&path, text).map_err(|e| ServeError::Meta { path: path.clone(), message: e.to_string() })?;
    Ok(())
}

fn publish_observation(ports: &Ports, obs: &Observation, seq: u64, stamp_ns: u64) -> Result<(), WireError> {
    let s = obs.state;
    wire::send(&ports.odom, Odometry { stamp_ns, seq, x: s.x, y: s.y, theta: s.theta, v: s.v, w: s.w })?;
    let scan = LaserScan { stamp_ns, seq, ranges: obs.ranges, ..LaserScan::default() };
    wire::send(&ports.scan, scan)?;
    ports.scan_ready.notify().map_err(|e| WireError::Port { name: "scan_ready".into(), reason: format!("{e:?}") })?;
    Ok(())
}

fn publish_status(ports: &Ports, sim: &Sim, state: EpisodeState, stamp_ns: u64) -> Result<(), WireError> {
    wire::send(
        &ports.status,
        SimStatus {
            stamp_ns,
            episode: sim.episode,
            step: sim.step,
            state: state as u32,
            missed_commands: sim.missed_commands,
            x: sim.state.x,
            y: sim.state.y,
            theta: sim.state.theta,
            goal_x: sim.goal.0,
            goal_y: sim.goal.1,
            goal_theta: sim.goal.2,
            path_length: sim.path_length,
            shortest_path: sim.shortest_path,
            sim_time: sim.sim_time,
        },
    )
}

/// A command status that says its controller lacked an input (no goal yet, or no scan or
/// odometry): at start-up that is a subscription still connecting, not a decision.
fn answered_without_inputs(status: u32) -> bool {
    status == CommandStatus::NoGoal as u32 || status == CommandStatus::Stale as u32
}

/// Lockstep: wait for the command that answers scan `seq`. While waiting for the very first
/// command, re-publish the observation every 100 ms so a peer that starts late gets it.
fn wait_for_answer(ports: &Ports, seq: u64, obs: &Observation, stamp_ns: u64, timeout: Duration, republish: bool, stop: &AtomicBool) -> Result<Option<(f64, f64, u32)>, WireError> {
    let until = Instant::now() + timeout;
    let mut next_republish = Instant::now() + Duration::from_millis(100);
    loop {
        if let Some(c) = wire::receive_latest(&ports.cmd)? {
            if c.scan_seq == seq && c.status != CommandStatus::Expert as u32 {
                return Ok(Some((c.v, c.w, c.status)));
            }
        }
        let now = Instant::now();
        if now >= until || stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        let mut wait = until - now;
        if republish {
            if now >= next_republish {
                publish_observation(ports, obs, seq, stamp_ns)?;
                next_republish = now + Duration::from_millis(100);
            }
            wait = wait.min(Duration::from_millis(100));
        }
        wire::wait_event(&ports.cmd_ready, wait)?;
    }
}
