//! Robot mode: a ROS 2 robot over DDS ⇄ the runtime over iceoryx2, translated at the edge.
//!
//! The runtime runs unchanged: the bridge provides exactly the services `sim_bridge` provides
//! (`e2enav_msgs::wire`): scan, odometry and goal on `<ns>/scan|odom|goal`, `scan_ready` after
//! each scan, and takes the commands from `<ns>/cmd_vel` on `cmd_ready`. Stamps are the
//! bridge's `CLOCK_MONOTONIC` at arrival (the runtime's real-time clock), so the runtime's
//! stale check measures how old the data is on this machine, whatever the robot's clock says.
//!
//! Two threads: the ROS side (a mio poll over the subscriptions) publishes into iceoryx2; the
//! command side waits on `cmd_ready` and publishes `/cmd_vel` and `/diagnostics`. They share
//! only atomic counters.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use e2enav_msgs::wire::{self, CommandStatus, Goal, LaserScan, Odometry, VelocityCommand, WireError, BEAMS};
use ros2_client::{Context, ContextOptions, Name, NodeName, NodeOptions, QosProfile};
use rustdds::mio1::{Events, Interest, Poll, Token};
use rustdds::StatusEvented;

use crate::config::{CmdVelKind, Config, Reliability, TopicConfig};
use crate::goal::GoalTracker;
use crate::msg::{self, DiagnosticArray, DiagnosticStatus, KeyValue, RosType, Twist, TwistStamped};
use crate::scan::{self, SourceScan};

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("ROS_DOMAIN_ID = {value:?}: expected a DDS domain id from 0 to 232")]
    DomainId { value: String },
    #[error("cannot create the DDS participant on domain {domain}: {reason}")]
    Context { domain: u16, reason: String },
    #[error("cannot create the ROS node {name:?}: {reason}")]
    Node { name: String, reason: String },
    #[error("cannot create the {what} for ROS topic {topic:?}: {reason}")]
    Endpoint { what: &'static str, topic: String, reason: String },
    #[error("ROS topic name {name:?}: {reason}")]
    Name { name: String, reason: String },
    #[error(transparent)]
    Wire(#[from] WireError),
    #[error("polling the DDS subscriptions failed")]
    Poll(#[source] std::io::Error),
    #[error("the command thread ended abnormally")]
    CommandThread,
    #[error("publishing on ROS topic {topic}: {reason}")]
    Publish { topic: &'static str, reason: String },
}

/// `ROS_DOMAIN_ID` from the environment (ros2-client does not read it): unset or empty = 0.
pub fn domain_id_from_env() -> Result<u16, BridgeError> {
    parse_domain_id(std::env::var("ROS_DOMAIN_ID").ok().as_deref())
}

fn parse_domain_id(v: Option<&str>) -> Result<u16, BridgeError> {
    match v.map(str::trim) {
        None | Some("") => Ok(0),
        Some(t) => t.parse::<u16>().ok().filter(|d| *d <= 232).ok_or(BridgeError::DomainId { value: v.unwrap_or_default().to_string() }),
    }
}

/// Scans remembered for the latency figure (scan arrival → command out).
const STAMP_RING: usize = 64;

/// What both threads count; read by the diagnostics.
#[derive(Debug, Default)]
pub struct Counters {
    pub scans_in: AtomicU64,
    pub scans_refused: AtomicU64,
    pub scan_invalid_values: AtomicU64,
    pub last_empty_sectors: AtomicU64,
    pub odom_in: AtomicU64,
    pub goals_in: AtomicU64,
    pub goals_refused: AtomicU64,
    pub goal_id: AtomicU64,
    pub tf_map_odom: AtomicU64,
    pub commands_out: AtomicU64,
    pub command_timeouts: AtomicU64,
    pub qos_mismatches: AtomicU64,
    pub latency_last_ns: AtomicU64,
    pub latency_max_ns: AtomicU64,
    ring: StampRing,
}

/// (seq, arrival stamp) of the last [`STAMP_RING`] scans.
#[derive(Debug)]
struct StampRing {
    seq: [AtomicU64; STAMP_RING],
    stamp: [AtomicU64; STAMP_RING],
}

impl Default for StampRing {
    fn default() -> Self {
        Self { seq: std::array::from_fn(|_| AtomicU64::new(0)), stamp: std::array::from_fn(|_| AtomicU64::new(0)) }
    }
}

impl Counters {
    fn remember_scan(&self, seq: u64, stamp_ns: u64) {
        let i = (seq % STAMP_RING as u64) as usize;
        self.ring.stamp[i].store(stamp_ns, Ordering::Relaxed);
        self.ring.seq[i].store(seq, Ordering::Release);
    }

    fn scan_stamp(&self, seq: u64) -> Option<u64> {
        let i = (seq % STAMP_RING as u64) as usize;
        (seq != 0 && self.ring.seq[i].load(Ordering::Acquire) == seq).then(|| self.ring.stamp[i].load(Ordering::Relaxed))
    }
}

/// The QoS a topic's config asks for (keep-last `depth`, its reliability).
pub fn qos(t: &TopicConfig) -> QosProfile {
    let q = QosProfile::subscription_default().history(ros2_client::qos::History::KeepLast { depth: t.depth });
    match t.reliability {
        Reliability::BestEffort => q.reliability_best_effort(),
        Reliability::Reliable => q.reliability_reliable(ros2_client::qos::WhenFull::DEFAULT),
    }
}

pub(crate) fn endpoint(what: &'static str, t: &TopicConfig) -> impl FnOnce(ros2_client::CreateError) -> BridgeError {
    let topic = t.name.clone();
    move |e| BridgeError::Endpoint { what, topic, reason: e.to_string() }
}

/// The absolute ROS name of a topic: a relative name resolves under `ros_namespace`.
/// (Resolved here: ros2-client 0.12 maps a relative name under the root namespace to
/// `rt//name`, which no ROS node would match.)
pub fn resolve(ros_namespace: &str, name: &str) -> String {
    if name.starts_with('/') {
        name.to_string()
    } else {
        format!("{}/{name}", ros_namespace.trim_end_matches('/'))
    }
}

pub fn name(ros_namespace: &str, t: &TopicConfig) -> Result<Name, BridgeError> {
    let full = resolve(ros_namespace, &t.name);
    Name::parse(&full).map_err(|e| BridgeError::Name { name: full.clone(), reason: format!("{e:?}") })
}

/// The DDS endpoints, by GUID, for naming a QoS mismatch or a match by its topic.
pub(crate) struct Endpoints(pub(crate) Vec<(rustdds::GUID, &'static str, String)>);

impl Endpoints {
    /// "publisher /cmd_vel" for one of ours, None for another (DDS's built-in discovery ones).
    fn ours(&self, guid: rustdds::GUID) -> Option<String> {
        self.0.iter().find(|e| e.0 == guid).map(|e| format!("{} {}", e.1, e.2))
    }

    fn describe(&self, guid: rustdds::GUID) -> String {
        self.ours(guid).unwrap_or_else(|| format!("{guid:?}"))
    }
}

fn reliability_word(q: &rustdds::QosPolicies) -> &'static str {
    if q.is_reliable() {
        "reliable"
    } else {
        "best effort"
    }
}

/// What DDS discovery did, one line per discovered participant and per matched endpoint (a
/// handful at start-up): when no data flows, these lines say which step is missing (no peer
/// discovered, a topic never matched, a QoS mismatch). Returns whether `ev` was a QoS mismatch.
pub(crate) fn log_discovery(ev: rustdds::DomainParticipantStatusEvent, endpoints: &Endpoints) -> bool {
    use rustdds::DomainParticipantStatusEvent as E;
    match ev {
        E::ParticipantDiscovered { dpd } => {
            eprintln!("e2enav-ros2: DDS participant discovered: {:?}{}", dpd.guid.prefix, dpd.entity_name.map(|n| format!(" ({n})")).unwrap_or_default());
        }
        E::ParticipantLost { id, reason } => eprintln!("e2enav-ros2: DDS participant lost: {id:?} ({reason:?})"),
        E::RemoteReaderMatched { local_writer, remote_reader } => {
            if let Some(ours) = endpoints.ours(local_writer) {
                eprintln!("e2enav-ros2: {ours}: matched a reader of participant {:?}", remote_reader.prefix);
            }
        }
        E::RemoteWriterMatched { local_reader, remote_writer } => {
            if let Some(ours) = endpoints.ours(local_reader) {
                eprintln!("e2enav-ros2: {ours}: matched a writer of participant {:?}", remote_writer.prefix);
            }
        }
        E::RemoteWriterQosIncompatible { local_reader, requested_qos, offered_qos, .. } => {
            eprintln!(
                "e2enav-ros2: QoS mismatch on {}: this reader asks for {}, a remote writer offers {}; they do not match and no data flows (set topics.*.reliability in the config to what the publisher offers)",
                endpoints.describe(local_reader),
                reliability_word(&requested_qos),
                reliability_word(&offered_qos),
            );
            return true;
        }
        E::RemoteReaderQosIncompatible { local_writer, requested_qos, offered_qos, .. } => {
            eprintln!(
                "e2enav-ros2: QoS mismatch on {}: a remote reader asks for {}, this writer offers {}; they do not match and no data flows",
                endpoints.describe(local_writer),
                reliability_word(&requested_qos),
                reliability_word(&offered_qos),
            );
            return true;
        }
        _ => {}
    }
    false
}

/// Run robot mode until `stop` is set.
pub fn run(cfg: &Config, stop: &AtomicBool) -> Result<(), BridgeError> {
    let domain = domain_id_from_env()?;
    let context = Context::with_options(ContextOptions::new().domain_id(domain)).map_err(|e| BridgeError::Context { domain, reason: e.to_string() })?;
    let node_name = NodeName::new(&cfg.ros_namespace, &cfg.node_name).map_err(|e| BridgeError::Node { name: cfg.node_name.clone(), reason: format!("{e:?}") })?;
    let mut node = context.new_node(node_name, NodeOptions::new().enable_rosout(false)).map_err(|e| BridgeError::Node { name: cfg.node_name.clone(), reason: format!("{e:?}") })?;

    let topic = |node: &mut ros2_client::Node, t: &TopicConfig, ty: ros2_client::MessageTypeName, q: &QosProfile| node.create_topic(&name(&cfg.ros_namespace, t)?, ty, q).map_err(endpoint("topic", t));

    let q_scan = qos(&cfg.scan);
    let q_odom = qos(&cfg.odom);
    let q_goal = qos(&cfg.goal);
    let q_tf = qos(&cfg.tf);
    // /tf_static is latched (transient local): ask for it, so transforms sent before the
    // bridge started still arrive.
    let q_tf_static = qos(&cfg.tf_static).durability(ros2_client::qos::Durability::TransientLocal);
    let q_cmd = qos(&cfg.cmd_vel);
    let q_diag = qos(&cfg.diagnostics);

    let t_scan = topic(&mut node, &cfg.scan, msg::LaserScan::type_name(), &q_scan)?;
    let t_odom = topic(&mut node, &cfg.odom, msg::Odometry::type_name(), &q_odom)?;
    let t_goal = topic(&mut node, &cfg.goal, msg::PoseStamped::type_name(), &q_goal)?;
    let t_tf = topic(&mut node, &cfg.tf, msg::TfMessage::type_name(), &q_tf)?;
    let t_tf_static = topic(&mut node, &cfg.tf_static, msg::TfMessage::type_name(), &q_tf_static)?;
    let cmd_type = match cfg.cmd_vel_kind {
        CmdVelKind::Twist => Twist::type_name(),
        CmdVelKind::TwistStamped => TwistStamped::type_name(),
    };
    let t_cmd = topic(&mut node, &cfg.cmd_vel, cmd_type, &q_cmd)?;
    let t_diag = topic(&mut node, &cfg.diagnostics, DiagnosticArray::type_name(), &q_diag)?;

    let mut scan_sub = node.create_subscription::<msg::LaserScan>(&t_scan, Some(q_scan)).map_err(endpoint("subscription", &cfg.scan))?;
    let mut odom_sub = node.create_subscription::<msg::Odometry>(&t_odom, Some(q_odom)).map_err(endpoint("subscription", &cfg.odom))?;
    let mut goal_sub = node.create_subscription::<msg::PoseStamped>(&t_goal, Some(q_goal)).map_err(endpoint("subscription", &cfg.goal))?;
    let mut tf_sub = node.create_subscription::<msg::TfMessage>(&t_tf, Some(q_tf)).map_err(endpoint("subscription", &cfg.tf))?;
    let mut tf_static_sub = node.create_subscription::<msg::TfMessage>(&t_tf_static, Some(q_tf_static)).map_err(endpoint("subscription", &cfg.tf_static))?;
    let cmd_pub = match cfg.cmd_vel_kind {
        CmdVelKind::Twist => CmdPublisher::Twist(node.create_publisher::<Twist>(&t_cmd, Some(q_cmd)).map_err(endpoint("publisher", &cfg.cmd_vel))?),
        CmdVelKind::TwistStamped => CmdPublisher::Stamped(node.create_publisher::<TwistStamped>(&t_cmd, Some(q_cmd)).map_err(endpoint("publisher", &cfg.cmd_vel))?, cfg.cmd_vel_frame.clone()),
    };
    let diag_pub = node.create_publisher::<DiagnosticArray>(&t_diag, Some(q_diag)).map_err(endpoint("publisher", &cfg.diagnostics))?;
    let endpoints = Endpoints(vec![
        (scan_sub.guid(), "subscription", resolve(&cfg.ros_namespace, &cfg.scan.name)),
        (odom_sub.guid(), "subscription", resolve(&cfg.ros_namespace, &cfg.odom.name)),
        (goal_sub.guid(), "subscription", resolve(&cfg.ros_namespace, &cfg.goal.name)),
        (tf_sub.guid(), "subscription", resolve(&cfg.ros_namespace, &cfg.tf.name)),
        (tf_static_sub.guid(), "subscription", resolve(&cfg.ros_namespace, &cfg.tf_static.name)),
        (cmd_pub.guid(), "publisher", resolve(&cfg.ros_namespace, &cfg.cmd_vel.name)),
        (diag_pub.guid(), "publisher", resolve(&cfg.ros_namespace, &cfg.diagnostics.name)),
    ]);
    let status = context.domain_participant().status_listener();

    let counters = Arc::new(Counters::default());
    let ns = cfg.namespace.clone();
    eprintln!(
        "e2enav-ros2: robot mode on ROS domain {domain}, node {}{}{}; runtime namespace {ns:?}; /cmd_vel as {}",
        cfg.ros_namespace,
        if cfg.ros_namespace.ends_with('/') { "" } else { "/" },
        cfg.node_name,
        match cfg.cmd_vel_kind {
            CmdVelKind::Twist => "geometry_msgs/msg/Twist",
            CmdVelKind::TwistStamped => "geometry_msgs/msg/TwistStamped",
        }
    );

    let stopping = Arc::new(AtomicBool::new(false));
    let cmd_thread = {
        let (counters, stopping, cfg) = (counters.clone(), stopping.clone(), cfg.clone());
        std::thread::Builder::new()
            .name("cmd_out".into())
            .spawn(move || command_loop(&cfg, cmd_pub, diag_pub, &counters, &stopping))
            .map_err(|_| BridgeError::CommandThread)?
    };

    let result = (|| -> Result<(), BridgeError> {
        let node = wire::create_node(&format!("e2enav_ros2_in_{}", std::process::id()))?;
        let scan_pub = wire::publisher::<LaserScan>(&node, &ns, wire::SCAN)?;
        let odom_pub = wire::publisher::<Odometry>(&node, &ns, wire::ODOM)?;
        let goal_pub = wire::publisher::<Goal>(&node, &ns, wire::GOAL)?;
        let scan_ready = wire::notifier(&node, &ns, wire::SCAN_EVENT)?;

        let mut poll = Poll::new().map_err(BridgeError::Poll)?;
        for (i, source) in [&mut scan_sub as &mut dyn rustdds::mio1::event::Source, &mut odom_sub, &mut goal_sub, &mut tf_sub, &mut tf_static_sub].into_iter().enumerate() {
            poll.registry().register(source, Token(i), Interest::READABLE).map_err(BridgeError::Poll)?;
        }
        let mut events = Events::with_capacity(16);
        let mut goals = GoalTracker::new(&cfg.odom_frame, &cfg.map_frame);
        let mut out = [0.0f32; BEAMS];
        let (mut scan_seq, mut odom_seq) = (0u64, 0u64);
        let mut refusals = RateLimit::default();
        let mut odom_frame_warned = false;
        let mut last_goal_refresh = Instant::now();
        let mut announced_goal = 0u64;
        let send_goal = |goals: &GoalTracker, stamp_ns: u64| -> Result<(), WireError> {
            match goals.goal_in_odom() {
                Some((id, p)) => wire::send(&goal_pub, Goal { stamp_ns, id, x: p.x, y: p.y, theta: p.theta }),
                None => Ok(()),
            }
        };
        while !stop.load(Ordering::Relaxed) {
            match poll.poll(&mut events, Some(Duration::from_millis(100))) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(BridgeError::Poll(e)),
            }
            // Every subscription is drained on every wake-up (edge-triggered sources).
            for tf in [&tf_static_sub, &tf_sub] {
                while let Ok(Some((m, _))) = tf.take() {
                    if goals.on_tf(&m) {
                        counters.tf_map_odom.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            while let Ok(Some((m, _))) = goal_sub.take() {
                counters.goals_in.fetch_add(1, Ordering::Relaxed);
                match goals.on_goal(&m) {
                    Ok(g) if g.id != counters.goal_id.swap(g.id, Ordering::Relaxed) => {
                        if goals.goal_in_odom().is_none() {
                            eprintln!("e2enav-ros2: goal {} in {:?} waits for the {} → {} transform on {} / {} (is localisation running?)", g.id, m.header.frame_id, cfg.map_frame, cfg.odom_frame, cfg.tf.name, cfg.tf_static.name);
                        }
                    }
                    Ok(_) => {}
                    Err(e) => {
                        counters.goals_refused.fetch_add(1, Ordering::Relaxed);
                        eprintln!("e2enav-ros2: {e}");
                    }
                }
            }
            // A goal (new, or waiting for its transform) goes to the runtime once it is in odom.
            if let Some((id, p)) = goals.goal_in_odom() {
                if id != announced_goal {
                    announced_goal = id;
                    eprintln!("e2enav-ros2: goal {id}: ({:.3}, {:.3}, yaw {:.3}) in {}", p.x, p.y, p.theta, cfg.odom_frame);
                    send_goal(&goals, wire::monotonic_ns())?;
                }
            }
            while let Ok(Some((m, _))) = odom_sub.take() {
                if !odom_frame_warned && m.header.frame_id.trim_start_matches('/') != cfg.odom_frame {
                    odom_frame_warned = true;
                    eprintln!("e2enav-ros2: warning: odometry comes in frame {:?}, the config's odom frame is {:?} (goals are expressed in the latter)", m.header.frame_id, cfg.odom_frame);
                }
                odom_seq += 1;
                counters.odom_in.fetch_add(1, Ordering::Relaxed);
                let p = &m.pose.pose;
                let t = &m.twist.twist;
                wire::send(&odom_pub, Odometry { stamp_ns: wire::monotonic_ns(), seq: odom_seq, x: p.position.x, y: p.position.y, theta: p.orientation.yaw(), v: t.linear.x, w: t.angular.z })?;
            }
            while let Ok(Some((m, _))) = scan_sub.take() {
                let stamp_ns = wire::monotonic_ns();
                counters.scans_in.fetch_add(1, Ordering::Relaxed);
                let src = SourceScan { angle_min: m.angle_min, angle_max: m.angle_max, angle_increment: m.angle_increment, range_min: m.range_min, range_max: m.range_max, ranges: &m.ranges };
                match scan::adapt(&src, &cfg.mount, &mut out) {
                    Ok(st) => {
                        counters.scan_invalid_values.fetch_add(st.invalid as u64, Ordering::Relaxed);
                        counters.last_empty_sectors.store(st.empty_sectors as u64, Ordering::Relaxed);
                        scan_seq += 1;
                        // The goal with every scan (a runtime that starts late gets it at once),
                        // then the scan, then the wake-up: the order sim_bridge keeps.
                        send_goal(&goals, stamp_ns)?;
                        wire::send(&scan_pub, LaserScan { stamp_ns, seq: scan_seq, ranges: out, ..LaserScan::default() })?;
                        counters.remember_scan(scan_seq, stamp_ns);
                        scan_ready.notify().map_err(|e| WireError::Port { name: wire::service_name(&ns, wire::SCAN_EVENT), reason: format!("{e:?}") })?;
                        if scan_seq == 1 {
                            eprintln!("e2enav-ros2: first scan from {} ({} beams) went to the runtime", resolve(&cfg.ros_namespace, &cfg.scan.name), m.ranges.len());
                        }
                    }
                    Err(e) => {
                        let n = counters.scans_refused.fetch_add(1, Ordering::Relaxed) + 1;
                        if refusals.should_log(e.kind()) {
                            eprintln!("e2enav-ros2: scan refused on {} ({n} refused so far): {e}", resolve(&cfg.ros_namespace, &cfg.scan.name));
                        }
                    }
                }
            }
            // History for a runtime that subscribes while no scans come.
            if last_goal_refresh.elapsed() >= Duration::from_millis(100) {
                last_goal_refresh = Instant::now();
                wire::update_connections(&goal_pub)?;
            }
            while let Some(ev) = status.try_recv_status() {
                if log_discovery(ev, &endpoints) {
                    counters.qos_mismatches.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        // Leave "no goal" behind so a runtime that keeps running holds still.
        wire::send(&goal_pub, Goal::default())?;
        Ok(())
    })();
    stopping.store(true, Ordering::Relaxed);
    let joined = cmd_thread.join();
    let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
    eprintln!(
        "e2enav-ros2: robot mode stopped: scans in {} (refused {}), odometry in {}, goals in {} (refused {}), commands out {} (zero commands on silence {}), QoS mismatches {}",
        get(&counters.scans_in),
        get(&counters.scans_refused),
        get(&counters.odom_in),
        get(&counters.goals_in),
        get(&counters.goals_refused),
        get(&counters.commands_out),
        get(&counters.command_timeouts),
        get(&counters.qos_mismatches)
    );
    result?;
    joined.map_err(|_| BridgeError::CommandThread)??;
    Ok(())
}

/// The last [`LatencyWindow::N`] scan → command latencies, for percentiles in the diagnostics
/// (fixed size: nothing allocated per command).
struct LatencyWindow {
    v: [u64; Self::N],
    n: usize,
}

impl LatencyWindow {
    const N: usize = 256;

    fn new() -> Self {
        Self { v: [0; Self::N], n: 0 }
    }

    fn push(&mut self, ns: u64) {
        self.v[self.n % Self::N] = ns;
        self.n += 1;
    }

    /// (p50, p99, samples) over the window, nanoseconds.
    fn percentiles(&self) -> Option<(u64, u64, usize)> {
        let len = self.n.min(Self::N);
        if len == 0 {
            return None;
        }
        let mut s = self.v;
        let s = &mut s[..len];
        s.sort_unstable();
        Some((s[len / 2], s[(len * 99 / 100).min(len - 1)], len))
    }
}

/// Logs the first refusal of each kind, then every 100th.
#[derive(Default)]
struct RateLimit {
    seen: Vec<(&'static str, u64)>,
}

impl RateLimit {
    fn should_log(&mut self, kind: &'static str) -> bool {
        match self.seen.iter_mut().find(|s| s.0 == kind) {
            Some(s) => {
                s.1 += 1;
                s.1.is_multiple_of(100)
            }
            None => {
                self.seen.push((kind, 0));
                true
            }
        }
    }
}

pub(crate) enum CmdPublisher {
    Twist(ros2_client::Publisher<Twist>),
    Stamped(ros2_client::Publisher<TwistStamped>, String),
}

impl CmdPublisher {
    pub(crate) fn guid(&self) -> rustdds::GUID {
        match self {
            Self::Twist(p) => p.guid(),
            Self::Stamped(p, _) => p.guid(),
        }
    }

    /// Publish (v, ω). A Twist is plain data; a TwistStamped clones its frame name (one small
    /// allocation), and the DDS writer serializes into its own buffer either way.
    pub(crate) fn publish(&self, v: f64, w: f64) -> Result<(), String> {
        let twist = Twist { linear: msg::Vector3 { x: v, y: 0.0, z: 0.0 }, angular: msg::Vector3 { x: 0.0, y: 0.0, z: w } };
        match self {
            Self::Twist(p) => p.publish(twist).map_err(|e| format!("{e:?}")),
            Self::Stamped(p, frame) => p.publish(TwistStamped { header: msg::Header { stamp: msg::Time::now(), frame_id: frame.clone() }, twist }).map_err(|e| format!("{e:?}")),
        }
    }
}

/// Diagnostic level of a command status: what an operator should look at.
fn level(status: Option<CommandStatus>) -> u8 {
    use CommandStatus as S;
    match status {
        None => DiagnosticStatus::STALE,
        Some(S::Policy | S::Limited | S::AligningToGoal | S::GoalReached | S::NoGoal | S::Shutdown | S::Expert | S::RotatingToPath) => DiagnosticStatus::OK,
        Some(S::Stale | S::CollisionStop | S::TtcStop | S::Escape | S::BackingUp | S::Failed) => DiagnosticStatus::WARN,
        Some(S::NonFinite | S::BadInput | S::Fault) => DiagnosticStatus::ERROR,
    }
}

/// The command side: runtime commands → `/cmd_vel`, and `/diagnostics`.
fn command_loop(cfg: &Config, cmd_pub: CmdPublisher, diag_pub: ros2_client::Publisher<DiagnosticArray>, counters: &Counters, stopping: &AtomicBool) -> Result<(), BridgeError> {
    let ns = cfg.namespace.as_str();
    let node = wire::create_node(&format!("e2enav_ros2_out_{}", std::process::id()))?;
    let cmd_sub = wire::subscriber::<VelocityCommand>(&node, ns, wire::CMD_VEL)?;
    let cmd_ready = wire::listener(&node, ns, wire::CMD_EVENT)?;
    let cmd_service = wire::service_name(ns, wire::CMD_VEL.suffix);
    let mut last_cmd: Option<(Instant, VelocityCommand)> = None;
    let mut zero_sent = false;
    let mut last_answered = 0u64;
    let mut next_diag = Instant::now() + cfg.diagnostics_period;
    let mut publish_errors = 0u64;
    let mut window = LatencyWindow::new();
    let mut publish = |v: f64, w: f64| {
        if let Err(e) = cmd_pub.publish(v, w) {
            publish_errors += 1;
            if publish_errors == 1 || publish_errors.is_multiple_of(100) {
                eprintln!("e2enav-ros2: publishing on {} failed ({publish_errors} times): {e}", cfg.cmd_vel.name);
            }
        } else {
            counters.commands_out.fetch_add(1, Ordering::Relaxed);
        }
    };
    while !stopping.load(Ordering::Relaxed) {
        wire::wait_event(&cmd_ready, Duration::from_millis(50))?;
        if let Some(c) = wire::receive_latest(&cmd_sub)? {
            if last_cmd.is_none() {
                eprintln!("e2enav-ros2: first command from the runtime ({}), out on {}", CommandStatus::from_code(c.status).map_or("unknown status", CommandStatus::name), resolve(&cfg.ros_namespace, &cfg.cmd_vel.name));
            }
            publish(c.v, c.w);
            if c.scan_seq != last_answered {
                if let Some(stamp) = counters.scan_stamp(c.scan_seq) {
                    let l = wire::monotonic_ns().saturating_sub(stamp);
                    counters.latency_last_ns.store(l, Ordering::Relaxed);
                    counters.latency_max_ns.fetch_max(l, Ordering::Relaxed);
                    window.push(l);
                }
                last_answered = c.scan_seq;
            }
            last_cmd = Some((Instant::now(), c));
            zero_sent = false;
        } else if let Some((t, _)) = last_cmd {
            // The runtime went quiet (stopped, crashed): one zero command, so the base stops
            // now rather than after its own timeout.
            if !zero_sent && t.elapsed() >= cfg.cmd_timeout {
                publish(0.0, 0.0);
                zero_sent = true;
                let n = counters.command_timeouts.fetch_add(1, Ordering::Relaxed) + 1;
                eprintln!("e2enav-ros2: no command on {cmd_service} for {:.2} s: sent a zero command ({n} times so far)", cfg.cmd_timeout.as_secs_f64());
            }
        }
        if Instant::now() >= next_diag {
            next_diag += cfg.diagnostics_period;
            let quiet = last_cmd.is_none_or(|(t, _)| t.elapsed() >= cfg.cmd_timeout);
            let status = if quiet { None } else { last_cmd.and_then(|(_, c)| CommandStatus::from_code(c.status)) };
            let array = diagnostics(cfg, counters, status, last_cmd.map(|(_, c)| c), &cmd_service, window.percentiles());
            if let Err(e) = diag_pub.publish(array) {
                eprintln!("e2enav-ros2: publishing on {} failed: {e:?}", cfg.diagnostics.name);
            }
        }
    }
    publish(0.0, 0.0);
    Ok(())
}

fn diagnostics(cfg: &Config, c: &Counters, status: Option<CommandStatus>, last: Option<VelocityCommand>, cmd_service: &str, latency: Option<(u64, u64, usize)>) -> DiagnosticArray {
    let get = |a: &AtomicU64| a.load(Ordering::Relaxed).to_string();
    let ms = |a: &AtomicU64| format!("{:.3}", a.load(Ordering::Relaxed) as f64 / 1e6);
    let kv = |k: &str, v: String| KeyValue { key: k.to_string(), value: v };
    let message = match status {
        Some(s) => format!("command {}", s.name()),
        None => format!("no command from the runtime on {cmd_service}"),
    };
    let (p50, p99, samples) = latency.unwrap_or_default();
    let values = vec![
        kv("command_status", status.map_or("none", CommandStatus::name).to_string()),
        kv("v", last.map_or(0.0, |c| c.v).to_string()),
        kv("w", last.map_or(0.0, |c| c.w).to_string()),
        kv("scans_in", get(&c.scans_in)),
        kv("scans_refused", get(&c.scans_refused)),
        kv("scan_invalid_values", get(&c.scan_invalid_values)),
        kv("scan_empty_sectors", get(&c.last_empty_sectors)),
        kv("odom_in", get(&c.odom_in)),
        kv("goals_in", get(&c.goals_in)),
        kv("goals_refused", get(&c.goals_refused)),
        kv("goal_id", get(&c.goal_id)),
        kv("map_to_odom_updates", get(&c.tf_map_odom)),
        kv("commands_out", get(&c.commands_out)),
        kv("command_timeouts", get(&c.command_timeouts)),
        kv("qos_mismatches", get(&c.qos_mismatches)),
        kv("scan_to_cmd_last_ms", ms(&c.latency_last_ns)),
        kv("scan_to_cmd_max_ms", ms(&c.latency_max_ns)),
        // Scan arrival at the bridge → its command out to DDS, over the last 256 scans.
        kv("scan_to_cmd_p50_ms", format!("{:.3}", p50 as f64 / 1e6)),
        kv("scan_to_cmd_p99_ms", format!("{:.3}", p99 as f64 / 1e6)),
        kv("scan_to_cmd_samples", samples.to_string()),
    ];
    DiagnosticArray {
        header: msg::Header { stamp: msg::Time::now(), frame_id: String::new() },
        status: vec![DiagnosticStatus { level: level(status), name: format!("e2enav_ros2: {}", cfg.node_name), message, hardware_id: cfg.namespace.clone(), values }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_latency_ring_forgets_overwritten_scans() {
        let c = Counters::default();
        c.remember_scan(5, 100);
        assert_eq!(c.scan_stamp(5), Some(100));
        assert_eq!(c.scan_stamp(0), None);
        c.remember_scan(5 + STAMP_RING as u64, 200);
        assert_eq!(c.scan_stamp(5), None);
    }

    #[test]
    fn relative_names_resolve_under_the_ros_namespace() {
        assert_eq!(resolve("/", "scan"), "/scan");
        assert_eq!(resolve("/tb3_0", "scan"), "/tb3_0/scan");
        assert_eq!(resolve("/tb3_0", "/tf"), "/tf");
        let n = Name::parse(&resolve("/", "scan")).unwrap();
        assert_eq!(n.to_dds_name("rt", &NodeName::new("/", "x").unwrap(), ""), "rt/scan");
    }

    #[test]
    fn domain_ids() {
        assert_eq!(parse_domain_id(None).unwrap(), 0);
        assert_eq!(parse_domain_id(Some("30")).unwrap(), 30);
        assert_eq!(parse_domain_id(Some(" 7 ")).unwrap(), 7);
        let e = parse_domain_id(Some("300")).unwrap_err().to_string();
        assert!(e.contains("ROS_DOMAIN_ID = \"300\"") && e.contains("0 to 232"), "{e}");
        assert!(parse_domain_id(Some("thirty")).is_err());
    }

    #[test]
    fn latency_percentiles_over_the_window() {
        let mut w = LatencyWindow::new();
        assert_eq!(w.percentiles(), None);
        for i in 1..=100 {
            w.push(i);
        }
        assert_eq!(w.percentiles(), Some((51, 100, 100)));
        for _ in 0..LatencyWindow::N {
            w.push(7);
        }
        assert_eq!(w.percentiles(), Some((7, 7, LatencyWindow::N)), "old samples fall out");
    }

    #[test]
    fn diagnostic_levels() {
        assert_eq!(level(Some(CommandStatus::Policy)), DiagnosticStatus::OK);
        assert_eq!(level(Some(CommandStatus::Stale)), DiagnosticStatus::WARN);
        assert_eq!(level(Some(CommandStatus::Fault)), DiagnosticStatus::ERROR);
        assert_eq!(level(None), DiagnosticStatus::STALE);
    }
}
