//! `record-demo`: demonstrations from live ROS 2 streams into the training format. The DDS
//! side only; how frames are cut is [`crate::record`]'s (pure) business.
//!
//! Subscribes the config's scan, odometry, goal, `/tf` + `/tf_static` (map-frame goals) and
//! `cmd_vel` topics (whatever drives the robot publishes there: a joystick teleop, another
//! planner, the simulator's expert through `e2enav-ros2 sim --expert-drives`). The scan goes
//! through the same adapter as robot mode's (any lidar layout, the configured mount), goals
//! through the same tracker. At the end (SIGINT / SIGTERM, `--duration-s`, or `--idle-exit-s`
//! after the streams stop) the frames are written as one dataset split: the NPY arrays,
//! optionally the thesis's three CSV files, and a `meta.json` saying how they were made.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use e2enav_dataset::{DatasetError, FLAG_HARD_TURN, FLAG_NEAR_OBSTACLE, FLAG_STARTUP};
use e2enav_msgs::wire::{self, BEAMS};
use ros2_client::{Context, ContextOptions, NodeName, NodeOptions, QosProfile};
use rustdds::mio1::{Events, Interest, Poll, Token};
use rustdds::StatusEvented;

use crate::bridge::{domain_id_from_env, endpoint, log_discovery, name, qos, resolve, BridgeError, Endpoints};
use crate::config::{CmdVelKind, Config, TopicConfig};
use crate::goal::{GoalTracker, Pose2};
use crate::msg::{self, RosType, Twist, TwistStamped};
use crate::record::{DemoRecorder, RecordStats, RecorderConfig};
use crate::scan::{adapt, SourceScan};
use crate::sim_mode::CmdSubscription;

#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The split directory to write (`lidar.npy`, …, `meta.json`).
    pub out: PathBuf,
    /// Also the thesis's CSV files (`targets.csv`, `commands.csv`, `lidar.csv`).
    pub csv: bool,
    /// Stop after this much wall time.
    pub duration: Option<Duration>,
    /// Stop when no scan has come for this long, once one has.
    pub idle_exit: Option<Duration>,
    /// The name `meta.json` gives the recording's world (`world.npy` indexes `worlds`).
    pub world_name: String,
    pub recorder: RecorderConfig,
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error(transparent)]
    Bridge(#[from] BridgeError),
    #[error("cannot write the recording: {0}")]
    Dataset(#[from] DatasetError),
    #[error("cannot write {path}: {message}")]
    Meta { path: PathBuf, message: String },
    #[error("nothing recorded into {out}: {stats:?} (is something publishing scans, odometry, a goal and commands on these topics, in this ROS_DOMAIN_ID?)")]
    NoFrames { out: PathBuf, stats: RecordStats },
}

fn stamp_ns(t: &msg::Time) -> u64 {
    (t.sec.max(0) as u64).saturating_mul(1_000_000_000).saturating_add(t.nanosec as u64)
}

/// Record until `stop` (or the options' limits); returns what was written.
pub fn run(cfg: &Config, opts: &RecordOptions, stop: &AtomicBool) -> Result<RecordStats, RecordError> {
    let domain = domain_id_from_env()?;
    let context = Context::with_options(ContextOptions::new().domain_id(domain)).map_err(|e| BridgeError::Context { domain, reason: e.to_string() })?;
    let node_name = NodeName::new(&cfg.ros_namespace, &cfg.node_name).map_err(|e| BridgeError::Node { name: cfg.node_name.clone(), reason: format!("{e:?}") })?;
    let mut node = context.new_node(node_name, NodeOptions::new().enable_rosout(false)).map_err(|e| BridgeError::Node { name: cfg.node_name.clone(), reason: format!("{e:?}") })?;
    let topic = |node: &mut ros2_client::Node, t: &TopicConfig, ty: ros2_client::MessageTypeName, q: &QosProfile| node.create_topic(&name(&cfg.ros_namespace, t)?, ty, q).map_err(endpoint("topic", t));

    let q_tf_static = qos(&cfg.tf_static).durability(ros2_client::qos::Durability::TransientLocal);
    let t_scan = topic(&mut node, &cfg.scan, msg::LaserScan::type_name(), &qos(&cfg.scan))?;
    let t_odom = topic(&mut node, &cfg.odom, msg::Odometry::type_name(), &qos(&cfg.odom))?;
    let t_goal = topic(&mut node, &cfg.goal, msg::PoseStamped::type_name(), &qos(&cfg.goal))?;
    let t_tf = topic(&mut node, &cfg.tf, msg::TfMessage::type_name(), &qos(&cfg.tf))?;
    let t_tf_static = topic(&mut node, &cfg.tf_static, msg::TfMessage::type_name(), &q_tf_static)?;
    let cmd_type = match cfg.cmd_vel_kind {
        CmdVelKind::Twist => Twist::type_name(),
        CmdVelKind::TwistStamped => TwistStamped::type_name(),
    };
    let t_cmd = topic(&mut node, &cfg.cmd_vel, cmd_type, &qos(&cfg.cmd_vel))?;
    let mut scan_sub = node.create_subscription::<msg::LaserScan>(&t_scan, Some(qos(&cfg.scan))).map_err(endpoint("subscription", &cfg.scan))?;
    let mut odom_sub = node.create_subscription::<msg::Odometry>(&t_odom, Some(qos(&cfg.odom))).map_err(endpoint("subscription", &cfg.odom))?;
    let mut goal_sub = node.create_subscription::<msg::PoseStamped>(&t_goal, Some(qos(&cfg.goal))).map_err(endpoint("subscription", &cfg.goal))?;
    let mut tf_sub = node.create_subscription::<msg::TfMessage>(&t_tf, Some(qos(&cfg.tf))).map_err(endpoint("subscription", &cfg.tf))?;
    let mut tf_static_sub = node.create_subscription::<msg::TfMessage>(&t_tf_static, Some(q_tf_static)).map_err(endpoint("subscription", &cfg.tf_static))?;
    let cmd_sub = CmdSubscription::create(&mut node, cfg, &t_cmd)?;
    let topic_name = |t: &TopicConfig| resolve(&cfg.ros_namespace, &t.name);
    let endpoints = Endpoints(vec![
        (scan_sub.guid(), "subscription", topic_name(&cfg.scan)),
        (odom_sub.guid(), "subscription", topic_name(&cfg.odom)),
        (goal_sub.guid(), "subscription", topic_name(&cfg.goal)),
        (tf_sub.guid(), "subscription", topic_name(&cfg.tf)),
        (tf_static_sub.guid(), "subscription", topic_name(&cfg.tf_static)),
        (cmd_sub.guid(), "subscription", topic_name(&cfg.cmd_vel)),
    ]);
    let status = context.domain_participant().status_listener();
    eprintln!(
        "e2enav-ros2: recording on ROS domain {domain}: {}, {}, {}, {} (+ {} / {}) into {}",
        cfg.scan.name,
        cfg.odom.name,
        cfg.goal.name,
        cfg.cmd_vel.name,
        cfg.tf.name,
        cfg.tf_static.name,
        opts.out.display()
    );

    let mut poll = Poll::new().map_err(BridgeError::Poll)?;
    for (i, source) in [&mut scan_sub as &mut dyn rustdds::mio1::event::Source, &mut odom_sub, &mut goal_sub, &mut tf_sub, &mut tf_static_sub].into_iter().enumerate() {
        poll.registry().register(source, Token(i), Interest::READABLE).map_err(BridgeError::Poll)?;
    }
    let mut events = Events::with_capacity(16);
    let mut rec = DemoRecorder::new(opts.recorder);
    let mut goals = GoalTracker::new(&cfg.odom_frame, &cfg.map_frame);
    let mut out = [0.0f32; BEAMS];
    let (mut refused_scans, mut refused_goals) = (0u64, 0u64);
    let started = Instant::now();
    let mut last_scan: Option<Instant> = None;
    let mut last_report = Instant::now();
    let mut episodes_reported = 0;
    while !stop.load(Ordering::Relaxed) {
        if opts.duration.is_some_and(|d| started.elapsed() >= d) || opts.idle_exit.zip(last_scan).is_some_and(|(d, t)| t.elapsed() >= d) {
            break;
        }
        // Wake for the pending scan's label time; the cmd subscription is polled (its type
        // varies), hence the 5 ms ceiling.
        let now = wire::monotonic_ns();
        let wait = rec.due_ns().map_or(5_000_000, |d| d.saturating_sub(now)).min(5_000_000);
        match poll.poll(&mut events, Some(Duration::from_nanos(wait))) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(BridgeError::Poll(e).into()),
        }
        let now = wire::monotonic_ns();
        // Commands first: one that arrived with this wake-up is in force before the scans'
        // label times that pass now.
        while let Some((v, w)) = cmd_sub.take() {
            let (v, w) = if v.is_finite() && w.is_finite() { (v, w) } else { (0.0, 0.0) };
            rec.on_command(v, w, now);
        }
        rec.poll(now);
        for tf in [&tf_static_sub, &tf_sub] {
            while let Ok(Some((m, _))) = tf.take() {
                goals.on_tf(&m);
            }
        }
        while let Ok(Some((m, _))) = goal_sub.take() {
            match goals.on_goal(&m) {
                Ok(_) => {}
                Err(e) => {
                    refused_goals += 1;
                    eprintln!("e2enav-ros2: {e}");
                }
            }
        }
        // A goal (new, moved by a new map → odom, or waiting for its transform) once it is in odom.
        if let Some((id, p)) = goals.goal_in_odom() {
            let stamp = goals.active().map_or(0, |g| stamp_ns(&msg::Time { sec: g.stamp.0, nanosec: g.stamp.1 }));
            rec.on_goal(id, p, stamp);
        }
        while let Ok(Some((m, _))) = odom_sub.take() {
            let (p, t) = (&m.pose.pose, &m.twist.twist);
            rec.on_odom(stamp_ns(&m.header.stamp), Pose2 { x: p.position.x, y: p.position.y, theta: p.orientation.yaw() }, t.linear.x, t.angular.z);
        }
        while let Ok(Some((m, _))) = scan_sub.take() {
            last_scan = Some(Instant::now());
            let src = SourceScan { angle_min: m.angle_min, angle_max: m.angle_max, angle_increment: m.angle_increment, range_min: m.range_min, range_max: m.range_max, ranges: &m.ranges };
            match adapt(&src, &cfg.mount, &mut out) {
                Ok(_) => rec.on_scan(&out, stamp_ns(&m.header.stamp), now),
                Err(e) => {
                    refused_scans += 1;
                    if refused_scans <= 3 {
                        eprintln!("e2enav-ros2: scan refused: {e}");
                    }
                }
            }
        }
        while let Some(ev) = status.try_recv_status() {
            log_discovery(ev, &endpoints);
        }
        let s = rec.stats();
        if s.episodes != episodes_reported || last_report.elapsed() >= Duration::from_secs(10) {
            episodes_reported = s.episodes;
            last_report = Instant::now();
            eprintln!("e2enav-ros2: recording: {} frames, {} episodes", s.frames, s.episodes);
        }
    }
    let (frames, stats) = rec.finish();
    if frames.is_empty() {
        return Err(RecordError::NoFrames { out: opts.out.clone(), stats });
    }
    frames.write(&opts.out, opts.csv)?;
    let rc = &opts.recorder;
    let meta = serde_json::json!({
        "worlds": [opts.world_name],
        "frames": frames.len(),
        "episodes": stats.episodes,
        "recorded_by": "e2enav-ros2 record-demo",
        "topics": {"scan": cfg.scan.name, "odom": cfg.odom.name, "goal": cfg.goal.name, "cmd_vel": cfg.cmd_vel.name, "ros_namespace": cfg.ros_namespace, "domain": domain},
        "labels": "the newest cmd_vel received by the middle of each scan's period",
        "frame_period_s": rc.period_ns as f64 * 1e-9,
        "max_command_age_s": rc.max_command_age_ns as f64 * 1e-9,
        "lidar": {"beams": BEAMS, "angle_min": 0.0, "angle_increment": std::f64::consts::TAU / BEAMS as f64, "range_min": rc.range_min, "range_max": rc.range_max,
                  "mount": {"yaw_rad": cfg.mount.yaw, "x_m": cfg.mount.x, "y_m": cfg.mount.y}},
        "stats": stats,
        "refused": {"scans": refused_scans, "goals": refused_goals},
        "shares": {"hard_turn": frames.share(FLAG_HARD_TURN), "startup": frames.share(FLAG_STARTUP), "near_obstacle": frames.share(FLAG_NEAR_OBSTACLE)},
    });
    let path = opts.out.join("meta.json");
    let text = serde_json::to_string_pretty(&meta).map_err(|e| RecordError::Meta { path: path.clone(), message: e.to_string() })?;
    std::fs::write(&path, text).map_err(|e| RecordError::Meta { path: path.clone(), message: e.to_string() })?;
    Ok(stats)
}
