//! Sim mode: `sim_bridge` over iceoryx2 ⇄ ROS 2 over DDS — the mirror of robot mode. The bridge
//! takes the controller's place on the simulator's namespace (it claims it, as a runtime does),
//! publishes every simulated scan, odometry, the `odom → base_footprint` transform and the
//! episode's goal on ROS 2, and carries `/cmd_vel` back as the command answering the newest
//! scan. A user can watch the simulator in RViz or Foxglove, drive it from any ROS 2 node, or
//! run the whole loop over ROS 2: sim_bridge → this bridge → DDS → `e2enav-ros2 robot` → the
//! runtime → and back (`tests/full_loop.rs`).
//!
//! The simulated lidar sits at the robot centre: a robot-mode bridge on the other side needs
//! `[lidar] x_m = 0`. Topic names, QoS, frames and the command type come from the same config as
//! robot mode's; the ROS direction of each topic is reversed. ROS stamps are the simulator's own
//! (lockstep: simulated time; real time: `CLOCK_MONOTONIC`). A goal keeps the stamp of its first
//! publication, so re-publishing it with every scan (for late subscribers) is the same goal to a
//! robot-mode bridge. A `/cmd_vel` has no status: it goes to the simulator as `policy`.
//!
//! With [`CommandFlow::Out`] the simulator's own expert drives (`sim_bridge serve --controller
//! expert`) and its commands go *out* on `/cmd_vel`: what a ROS 2 recorder (`record-demo`)
//! or a plotting tool sees of a demonstration.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use e2enav_msgs::wire::{self, CommandStatus, Goal, LaserScan, Odometry, VelocityCommand, WireError, BEAMS};
use ros2_client::{Context, ContextOptions, NodeName, NodeOptions};
use rustdds::StatusEvented;

use crate::bridge::{domain_id_from_env, endpoint, log_discovery, name, qos, resolve, BridgeError, CmdPublisher, Endpoints};
use crate::config::{CmdVelKind, Config, TopicConfig};
use crate::msg::{self, RosType, Twist, TwistStamped};

/// The robot's body frame (REP 105's `base_footprint`) and the simulated lidar's frame.
pub const BASE_FRAME: &str = "base_footprint";
pub const SCAN_FRAME: &str = "base_scan";

/// A nanosecond stamp as `builtin_interfaces/msg/Time`.
fn ros_time(stamp_ns: u64) -> msg::Time {
    msg::Time { sec: (stamp_ns / 1_000_000_000) as i32, nanosec: (stamp_ns % 1_000_000_000) as u32 }
}

/// The simulator's scan as a `sensor_msgs/msg/LaserScan` (360 beams, its own geometry; a
/// no-return beam stays `inf`, as the LDS drivers publish it).
pub fn ros_scan(s: &LaserScan) -> msg::LaserScan {
    let n = s.beam_count.min(BEAMS as u32) as usize;
    msg::LaserScan {
        header: msg::Header { stamp: ros_time(s.stamp_ns), frame_id: SCAN_FRAME.into() },
        angle_min: s.angle_min,
        angle_max: s.angle_min + s.angle_increment * (n.max(1) - 1) as f32,
        angle_increment: s.angle_increment,
        time_increment: 0.0,
        scan_time: s.scan_time,
        range_min: s.range_min,
        range_max: s.range_max,
        ranges: s.ranges[..n].to_vec(),
        intensities: Vec::new(),
    }
}

/// The simulator's odometry as `nav_msgs/msg/Odometry` (`odom_frame` → base_footprint).
pub fn ros_odom(o: &Odometry, odom_frame: &str) -> msg::Odometry {
    let mut m = msg::Odometry { header: msg::Header { stamp: ros_time(o.stamp_ns), frame_id: odom_frame.into() }, child_frame_id: BASE_FRAME.into(), ..Default::default() };
    m.pose.pose = msg::Pose { position: msg::Vector3 { x: o.x, y: o.y, z: 0.0 }, orientation: msg::Quaternion::from_yaw(o.theta) };
    m.twist.twist = Twist { linear: msg::Vector3 { x: o.v, y: 0.0, z: 0.0 }, angular: msg::Vector3 { x: 0.0, y: 0.0, z: o.w } };
    m
}

/// The episode's goal as the `geometry_msgs/msg/PoseStamped` RViz would send, in `odom_frame`.
pub fn ros_goal(g: &Goal, stamp_ns: u64, odom_frame: &str) -> msg::PoseStamped {
    msg::PoseStamped {
        header: msg::Header { stamp: ros_time(stamp_ns), frame_id: odom_frame.into() },
        pose: msg::Pose { position: msg::Vector3 { x: g.x, y: g.y, z: 0.0 }, orientation: msg::Quaternion::from_yaw(g.theta) },
    }
}

/// How often (simulated time) the current goal is sent again.
pub const GOAL_REPUBLISH_NS: u64 = 400_000_000;
/// How often (wall time) the current goal is sent again while the simulated clock stands
/// still: in lockstep, before the first command, the simulator re-sends the same scan (same
/// stamp) until a controller answers, and a goal lost to DDS discovery must come again.
pub const GOAL_REPUBLISH_WALL: Duration = Duration::from_millis(500);

/// Whether the goal goes out with a scan stamped `scan_ns`, given the scan stamp it last went
/// out with and the wall time since then: after GOAL_REPUBLISH_NS of simulated time (lockstep
/// runs many times faster than real time) or GOAL_REPUBLISH_WALL of wall time (a simulator
/// waiting for its first command re-sends one scan, and its clock does not move), whichever
/// comes first. A scan stamped earlier than the last send (a new episode restarts the clock)
/// sends it too.
pub fn goal_due(sent_at: Option<u64>, scan_ns: u64, wall_since_sent: Duration) -> bool {
    sent_at.is_none_or(|t| scan_ns < t || scan_ns - t >= GOAL_REPUBLISH_NS || wall_since_sent >= GOAL_REPUBLISH_WALL)
}

/// Which way `/cmd_vel` flows in sim mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandFlow {
    /// ROS 2 drives the simulator: `/cmd_vel` in, to the simulator.
    In,
    /// The simulator's expert drives: its commands out on `/cmd_vel`.
    Out,
}

pub(crate) enum CmdSubscription {
    Twist(ros2_client::Subscription<Twist>),
    Stamped(ros2_client::Subscription<TwistStamped>),
}

impl CmdSubscription {
    /// A subscription to `cfg.cmd_vel` of the configured type.
    pub(crate) fn create(node: &mut ros2_client::Node, cfg: &Config, topic: &rustdds::Topic) -> Result<Self, BridgeError> {
        Ok(match cfg.cmd_vel_kind {
            CmdVelKind::Twist => Self::Twist(node.create_subscription::<Twist>(topic, Some(qos(&cfg.cmd_vel))).map_err(endpoint("subscription", &cfg.cmd_vel))?),
            CmdVelKind::TwistStamped => Self::Stamped(node.create_subscription::<TwistStamped>(topic, Some(qos(&cfg.cmd_vel))).map_err(endpoint("subscription", &cfg.cmd_vel))?),
        })
    }

    pub(crate) fn guid(&self) -> rustdds::GUID {
        match self {
            Self::Twist(s) => s.guid(),
            Self::Stamped(s) => s.guid(),
        }
    }

    /// The next command waiting, if any, as (v, ω).
    pub(crate) fn take(&self) -> Option<(f64, f64)> {
        let t = match self {
            Self::Twist(s) => s.take().ok().flatten().map(|(m, _)| m),
            Self::Stamped(s) => s.take().ok().flatten().map(|(m, _)| m.twist),
        }?;
        Some((t.linear.x, t.angular.z))
    }
}

/// A DDS write's outcome, with the topic named in the error.
fn published<E: std::fmt::Debug>(topic: &'static str, r: Result<(), E>) -> Result<(), BridgeError> {
    r.map_err(|e| BridgeError::Publish { topic, reason: format!("{e:?}") })
}

/// Run sim mode until `stop` is set.
pub fn run(cfg: &Config, flow: CommandFlow, stop: &AtomicBool) -> Result<(), BridgeError> {
    let domain = domain_id_from_env()?;
    let context = Context::with_options(ContextOptions::new().domain_id(domain)).map_err(|e| BridgeError::Context { domain, reason: e.to_string() })?;
    let node_name = NodeName::new(&cfg.ros_namespace, &cfg.node_name).map_err(|e| BridgeError::Node { name: cfg.node_name.clone(), reason: format!("{e:?}") })?;
    let mut node = context.new_node(node_name, NodeOptions::new().enable_rosout(false)).map_err(|e| BridgeError::Node { name: cfg.node_name.clone(), reason: format!("{e:?}") })?;
    let topic = |node: &mut ros2_client::Node, t: &TopicConfig, ty: ros2_client::MessageTypeName| node.create_topic(&name(&cfg.ros_namespace, t)?, ty, &qos(t)).map_err(endpoint("topic", t));

    let t_scan = topic(&mut node, &cfg.scan, msg::LaserScan::type_name())?;
    let t_odom = topic(&mut node, &cfg.odom, msg::Odometry::type_name())?;
    let t_goal = topic(&mut node, &cfg.goal, msg::PoseStamped::type_name())?;
    let t_tf = topic(&mut node, &cfg.tf, msg::TfMessage::type_name())?;
    let scan_pub = node.create_publisher::<msg::LaserScan>(&t_scan, Some(qos(&cfg.scan))).map_err(endpoint("publisher", &cfg.scan))?;
    let odom_pub = node.create_publisher::<msg::Odometry>(&t_odom, Some(qos(&cfg.odom))).map_err(endpoint("publisher", &cfg.odom))?;
    let goal_pub = node.create_publisher::<msg::PoseStamped>(&t_goal, Some(qos(&cfg.goal))).map_err(endpoint("publisher", &cfg.goal))?;
    let tf_pub = node.create_publisher::<msg::TfMessage>(&t_tf, Some(qos(&cfg.tf))).map_err(endpoint("publisher", &cfg.tf))?;
    let cmd_type = match cfg.cmd_vel_kind {
        CmdVelKind::Twist => Twist::type_name(),
        CmdVelKind::TwistStamped => TwistStamped::type_name(),
    };
    let t_cmd = topic(&mut node, &cfg.cmd_vel, cmd_type)?;
    let (cmd_sub, ros_cmd_pub) = match flow {
        CommandFlow::In => (Some(CmdSubscription::create(&mut node, cfg, &t_cmd)?), None),
        CommandFlow::Out => {
            let p = match cfg.cmd_vel_kind {
                CmdVelKind::Twist => CmdPublisher::Twist(node.create_publisher::<Twist>(&t_cmd, Some(qos(&cfg.cmd_vel))).map_err(endpoint("publisher", &cfg.cmd_vel))?),
                CmdVelKind::TwistStamped => CmdPublisher::Stamped(node.create_publisher::<TwistStamped>(&t_cmd, Some(qos(&cfg.cmd_vel))).map_err(endpoint("publisher", &cfg.cmd_vel))?, cfg.cmd_vel_frame.clone()),
            };
            (None, Some(p))
        }
    };

    let topic_name = |t: &TopicConfig| resolve(&cfg.ros_namespace, &t.name);
    let mut endpoints = vec![
        (scan_pub.guid(), "publisher", topic_name(&cfg.scan)),
        (odom_pub.guid(), "publisher", topic_name(&cfg.odom)),
        (goal_pub.guid(), "publisher", topic_name(&cfg.goal)),
        (tf_pub.guid(), "publisher", topic_name(&cfg.tf)),
    ];
    endpoints.extend(cmd_sub.as_ref().map(|s| (s.guid(), "subscription", topic_name(&cfg.cmd_vel))));
    endpoints.extend(ros_cmd_pub.as_ref().map(|p| (p.guid(), "publisher", topic_name(&cfg.cmd_vel))));
    let endpoints = Endpoints(endpoints);
    let status = context.domain_participant().status_listener();

    let ns = cfg.namespace.as_str();
    let ipc = wire::create_node(&format!("e2enav_ros2_sim_{}", std::process::id()))?;
    // The controller's seat on the simulator's namespace: one controller at a time.
    let _seat = wire::claim_namespace(&ipc, ns)?;
    let scan_sub = wire::subscriber::<LaserScan>(&ipc, ns, wire::SCAN)?;
    let odom_sub = wire::subscriber::<Odometry>(&ipc, ns, wire::ODOM)?;
    let goal_sub = wire::subscriber::<Goal>(&ipc, ns, wire::GOAL)?;
    let scan_ready = wire::listener(&ipc, ns, wire::SCAN_EVENT)?;
    let cmd_pub = wire::publisher::<VelocityCommand>(&ipc, ns, wire::CMD_VEL)?;
    // The simulator's own commands (the expert's), for `CommandFlow::Out`.
    let sim_cmd_sub = match flow {
        CommandFlow::Out => Some(wire::subscriber::<VelocityCommand>(&ipc, ns, wire::CMD_VEL)?),
        CommandFlow::In => None,
    };
    let cmd_ready = wire::notifier(&ipc, ns, wire::CMD_EVENT)?;
    let notify = || cmd_ready.notify().map(|_| ()).map_err(|e| WireError::Port { name: wire::service_name(ns, wire::CMD_EVENT), reason: format!("{e:?}") });
    let flow_text = match flow {
        CommandFlow::In => "commands from",
        CommandFlow::Out => "the simulator's expert drives; its commands out on",
    };
    eprintln!("e2enav-ros2: sim mode on ROS domain {domain}; simulator namespace {ns:?}; publishing {}, {}, {}, {}; {flow_text} {}", cfg.scan.name, cfg.odom.name, cfg.tf.name, cfg.goal.name, cfg.cmd_vel.name);

    let (mut last_scan_seq, mut cmd_seq) = (0u64, 0u64);
    let (mut scans_out, mut goals_out, mut expert_cmds_out, mut qos_mismatches) = (0u64, 0u64, 0u64, 0u64);
    // (goal id, stamp of its first publication)
    let mut goal: Option<(Goal, u64)> = None;
    // Stamp (the simulator's clock) of the scan the goal last went out with, and when (wall
    // time). Simulated time first: in lockstep the simulator runs many times faster than real
    // time, and a goal whose first publication went out before DDS had matched the robot-mode
    // bridge must follow within a few steps, not after seconds of simulated standing still.
    let mut goal_sent_at: Option<u64> = None;
    let mut goal_sent_wall = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        wire::wait_event(&scan_ready, Duration::from_millis(2))?;
        if let Some(g) = wire::receive_latest(&goal_sub)? {
            if g.id != 0 && goal.is_none_or(|(cur, _)| cur.id != g.id) {
                goal = Some((g, g.stamp_ns));
                goal_sent_at = None;
            }
        }
        if let Some(o) = wire::receive_latest(&odom_sub)? {
            published("odom", odom_pub.publish(ros_odom(&o, &cfg.odom_frame)))?;
            let tf = msg::TransformStamped {
                header: msg::Header { stamp: ros_time(o.stamp_ns), frame_id: cfg.odom_frame.clone() },
                child_frame_id: BASE_FRAME.into(),
                transform: msg::Transform { translation: msg::Vector3 { x: o.x, y: o.y, z: 0.0 }, rotation: msg::Quaternion::from_yaw(o.theta) },
            };
            published("tf", tf_pub.publish(msg::TfMessage { transforms: vec![tf] }))?;
        }
        if let Some(s) = wire::receive_latest(&scan_sub)? {
            // The goal goes out with the first scan after it arrived, and again (`goal_due`)
            // every GOAL_REPUBLISH_NS of simulated or GOAL_REPUBLISH_WALL of wall time for a
            // peer that subscribed after it was first sent (same stamp: the same goal to a
            // robot-mode bridge).
            if let Some((g, stamp)) = goal.filter(|_| goal_due(goal_sent_at, s.stamp_ns, goal_sent_wall.elapsed())) {
                goal_sent_at = Some(s.stamp_ns);
                goal_sent_wall = Instant::now();
                published("goal", goal_pub.publish(ros_goal(&g, stamp, &cfg.odom_frame)))?;
                goals_out += 1;
            }
            last_scan_seq = s.seq;
            published("scan", scan_pub.publish(ros_scan(&s)))?;
            scans_out += 1;
            if scans_out == 1 {
                eprintln!("e2enav-ros2: first scan from the simulator, out on {}", topic_name(&cfg.scan));
            }
        }
        // The expert's commands out (this bridge's own sends are not the expert's).
        // (One command per 200 ms step; this loop wakes every ≤ 2 ms, so the newest is each one.)
        if let (Some(p), Some(sub)) = (&ros_cmd_pub, &sim_cmd_sub) {
            if let Some(c) = wire::receive_latest(sub)?.filter(|c| c.status == CommandStatus::Expert as u32) {
                p.publish(c.v, c.w).map_err(|reason| BridgeError::Publish { topic: "cmd_vel", reason })?;
                expert_cmds_out += 1;
            }
        }
        // Every command that came in answers the newest scan sent; the newest one counts.
        let mut newest = None;
        while let Some(c) = cmd_sub.as_ref().and_then(CmdSubscription::take) {
            newest = Some(c);
        }
        if let Some((v, w)) = newest {
            cmd_seq += 1;
            if cmd_seq == 1 {
                eprintln!("e2enav-ros2: first command from {}, to the simulator", topic_name(&cfg.cmd_vel));
            }
            let (v, w) = if v.is_finite() && w.is_finite() { (v, w) } else { (0.0, 0.0) };
            wire::send(&cmd_pub, VelocityCommand { stamp_ns: wire::monotonic_ns(), seq: cmd_seq, scan_seq: last_scan_seq, v, w, status: CommandStatus::Policy as u32, changed_by: 0 })?;
            notify()?;
        }
        while let Some(ev) = status.try_recv_status() {
            qos_mismatches += u64::from(log_discovery(ev, &endpoints));
        }
    }
    eprintln!("e2enav-ros2: sim mode stopped: scans out {scans_out}, goals out {goals_out}, commands in {cmd_seq}, expert commands out {expert_cmds_out}, QoS mismatches {qos_mismatches}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scan::{adapt, Mount, SourceScan};

    #[test]
    fn a_simulated_scan_survives_the_round_trip_through_robot_modes_adapter() {
        // The simulator's geometry: 360 beams from 0, 1° apart; one return, one no-return.
        let mut s = LaserScan { stamp_ns: 12_200_000_000, seq: 7, ..LaserScan::default() };
        s.ranges = [2.0; BEAMS];
        s.ranges[90] = 0.5;
        s.ranges[200] = f32::INFINITY;
        let m = ros_scan(&s);
        assert_eq!((m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id.as_str()), (12, 200_000_000, SCAN_FRAME));
        assert_eq!(m.ranges.len(), BEAMS);
        assert!((m.angle_max - 359f32.to_radians()).abs() < 1e-4);
        // Robot mode's adapter with the lidar at the centre gives the simulator's scan back.
        let src = SourceScan { angle_min: m.angle_min, angle_max: m.angle_max, angle_increment: m.angle_increment, range_min: m.range_min, range_max: m.range_max, ranges: &m.ranges };
        let mut out = [0.0f32; BEAMS];
        adapt(&src, &Mount { yaw: 0.0, x: 0.0, y: 0.0 }, &mut out).unwrap();
        for i in 0..BEAMS {
            if i == 200 {
                assert!(!out[i].is_finite() || out[i] > m.range_max, "beam {i}: {}", out[i]);
            } else {
                assert!((out[i] - s.ranges[i]).abs() < 1e-4, "beam {i}: {} vs {}", out[i], s.ranges[i]);
            }
        }
    }

    #[test]
    fn the_goal_is_resent_on_simulated_time_and_while_the_clock_stands_still() {
        // First scan after a goal: send. Then every 0.4 s of scan stamps (two 5 Hz scans),
        // however fast the wall clock runs; a clock that restarts sends at once.
        let soon = Duration::from_millis(10);
        assert!(goal_due(None, 0, soon));
        assert!(!goal_due(Some(1_000_000_000), 1_200_000_000, soon));
        assert!(goal_due(Some(1_000_000_000), 1_400_000_000, soon));
        assert!(goal_due(Some(9_000_000_000), 200_000_000, soon));
        // The simulator re-sending one scan while it waits for its first command: the same
        // stamp, so only wall time brings the goal again (the CI failure of stop 16).
        assert!(!goal_due(Some(1_000_000_000), 1_000_000_000, Duration::from_millis(400)));
        assert!(goal_due(Some(1_000_000_000), 1_000_000_000, Duration::from_millis(500)));
    }

    #[test]
    fn odometry_and_goal_keep_pose_and_heading() {
        let o = Odometry { stamp_ns: 1_500_000_000, seq: 3, x: 1.25, y: -0.5, theta: 2.0, v: 0.2, w: -0.3 };
        let m = ros_odom(&o, "odom");
        assert_eq!((m.header.frame_id.as_str(), m.child_frame_id.as_str()), ("odom", BASE_FRAME));
        assert_eq!((m.pose.pose.position.x, m.pose.pose.position.y, m.twist.twist.linear.x, m.twist.twist.angular.z), (1.25, -0.5, 0.2, -0.3));
        assert!((m.pose.pose.orientation.yaw() - 2.0).abs() < 1e-12);
        let g = ros_goal(&Goal { stamp_ns: 0, id: 4, x: 3.0, y: 1.0, theta: -1.0 }, 5, "odom");
        assert_eq!((g.header.frame_id.as_str(), g.header.stamp.nanosec, g.pose.position.x), ("odom", 5, 3.0));
        assert!((g.pose.orientation.yaw() + 1.0).abs() < 1e-12);
    }
}
