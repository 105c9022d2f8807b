//! The wire contract between every e2enav process: message layouts, their pinned
//! iceoryx2 type names, service names and service settings.
//!
//! Defined once here and used by the runtime, the simulator bridge and the tests, so
//! both ends of a service always agree (iceoryx2 refuses to open a service whose
//! payload type name, size or settings differ). Nothing in this module depends on the
//! simulator or on tract. All payloads are `#[repr(C)]`, plain old data, no heap, so a
//! Python `ctypes.Structure` can mirror them (see `examples/python/`).

use core::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

/// Number of beams in a scan (LDS-01: one per degree).
pub const BEAMS: usize = 360;

/// Which iceoryx2 service flavour every e2enav process uses (inter-process, shared memory).
pub type Ipc = ipc::Service;

/// A 2-D lidar scan, shaped like ROS `sensor_msgs/LaserScan`.
///
/// Beam `i` points at `angle_min + i * angle_increment`, counter-clockwise from the robot's
/// +x axis. A beam with no return holds `f32::INFINITY` (Gazebo convention) or `0.0`
/// (the real LDS-01 driver), depending on the publisher.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("e2enav::LaserScan/v1")]
pub struct LaserScan {
    /// Time the scan was taken, nanoseconds on the publisher's clock (see [`Stamp`]).
    pub stamp_ns: u64,
    /// Monotonic sequence number, starting at 1.
    pub seq: u64,
    pub angle_min: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
    /// Time for one full revolution (s): 0.2 at 5 Hz.
    pub scan_time: f32,
    /// Number of valid entries in `ranges` (always [`BEAMS`] for the LDS-01).
    pub beam_count: u32,
    pub ranges: [f32; BEAMS],
}

impl Default for LaserScan {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            angle_min: 0.0,
            angle_increment: core::f32::consts::TAU / BEAMS as f32,
            range_min: 0.12,
            range_max: 3.5,
            scan_time: 0.2,
            beam_count: BEAMS as u32,
            ranges: [f32::INFINITY; BEAMS],
        }
    }
}

/// Odometry: pose in the odom frame and body velocities (like `nav_msgs/Odometry`, planar).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("e2enav::Odometry/v1")]
pub struct Odometry {
    pub stamp_ns: u64,
    pub seq: u64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Forward velocity (m/s).
    pub v: f64,
    /// Yaw rate (rad/s), counter-clockwise positive.
    pub w: f64,
}

/// A navigation goal: pose in the odom frame. A new `id` starts a new goal.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("e2enav::Goal/v1")]
pub struct Goal {
    pub stamp_ns: u64,
    /// Goal identity; 0 means "no goal" (hold still).
    pub id: u64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// Why a velocity command has the value it has. Carried on every command.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CommandStatus {
    /// The policy's command, passed through all guards unchanged.
    Policy = 0,
    /// The policy's command, clipped by the velocity/acceleration limits.
    Limited = 1,
    /// Inside the xy goal tolerance: translation stopped, turning to the goal heading.
    AligningToGoal = 2,
    /// Goal reached (xy and yaw within tolerance): zero velocity.
    GoalReached = 3,
    /// A return in the direction of travel is closer than the stop distance.
    CollisionStop = 4,
    /// Scan or odometry older than the stale-input timeout: zero velocity.
    Stale = 5,
    /// The policy produced a non-finite value: zero velocity.
    NonFinite = 6,
    /// No goal is active: zero velocity.
    NoGoal = 7,
    /// The input failed validation (bad scan geometry, bad goal): zero velocity.
    BadInput = 8,
    /// The runtime is shutting down: zero velocity.
    Shutdown = 9,
    /// Command produced by the simulator's built-in expert (DWA + A*).
    Expert = 10,
}

impl CommandStatus {
    /// All statuses, in code order (for tables and telemetry).
    pub const ALL: [CommandStatus; 11] = [
        Self::Policy,
        Self::Limited,
        Self::AligningToGoal,
        Self::GoalReached,
        Self::CollisionStop,
        Self::Stale,
        Self::NonFinite,
        Self::NoGoal,
        Self::BadInput,
        Self::Shutdown,
        Self::Expert,
    ];

    /// Decode a wire code; `None` for a code this build does not know.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.get(code as usize).copied()
    }

    /// Short lower-case name used in tables and telemetry.
    pub fn name(self) -> &'static str {
        match self {
            Self::Policy => "policy",
            Self::Limited => "limited",
            Self::AligningToGoal => "aligning",
            Self::GoalReached => "goal_reached",
            Self::CollisionStop => "collision_stop",
            Self::Stale => "stale",
            Self::NonFinite => "non_finite",
            Self::NoGoal => "no_goal",
            Self::BadInput => "bad_input",
            Self::Shutdown => "shutdown",
            Self::Expert => "expert",
        }
    }
}

/// A velocity command for the base (like `geometry_msgs/Twist`, planar), with its provenance.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("e2enav::VelocityCommand/v1")]
pub struct VelocityCommand {
    pub stamp_ns: u64,
    pub seq: u64,
    /// `seq` of the scan this command answers (0 if none: stale or shutdown commands).
    pub scan_seq: u64,
    /// Forward velocity (m/s).
    pub v: f64,
    /// Yaw rate (rad/s).
    pub w: f64,
    /// A [`CommandStatus`] code.
    pub status: u32,
    pub _reserved: u32,
}

/// State of the simulator's current episode.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EpisodeState {
    Idle = 0,
    Running = 1,
    Success = 2,
    Collision = 3,
    Timeout = 4,
    NoProgress = 5,
}

impl EpisodeState {
    pub const ALL: [EpisodeState; 6] = [
        Self::Idle,
        Self::Running,
        Self::Success,
        Self::Collision,
        Self::Timeout,
        Self::NoProgress,
    ];

    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.get(code as usize).copied()
    }

    /// True once the episode has ended, whatever the outcome.
    pub fn is_terminal(self) -> bool {
        !matches!(self, Self::Idle | Self::Running)
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Running => "running",
            Self::Success => "success",
            Self::Collision => "collision",
            Self::Timeout => "timeout",
            Self::NoProgress => "no_progress",
        }
    }
}

/// The simulator's status stream: one sample per simulation step and one at each episode end.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("e2enav::SimStatus/v1")]
pub struct SimStatus {
    pub stamp_ns: u64,
    pub episode: u64,
    pub step: u64,
    /// An [`EpisodeState`] code.
    pub state: u32,
    /// Commands that arrived late (lockstep timeout) or not at all in this episode.
    pub missed_commands: u32,
    /// Ground-truth pose (world frame = odom frame in the simulator).
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub goal_x: f64,
    pub goal_y: f64,
    pub goal_theta: f64,
    /// Distance driven in this episode (m).
    pub path_length: f64,
    /// Length of the shortest (A*) path from start to goal (m).
    pub shortest_path: f64,
    /// Simulated time since the episode started (s).
    pub sim_time: f64,
}

/// Clock domain of `stamp_ns`: in real-time mode it is `CLOCK_MONOTONIC` (shared by all
/// processes on one host), in lockstep mode it is simulated time since the bridge started.
pub type Stamp = u64;

/// One publish–subscribe topic: its name under the robot namespace and its settings.
#[derive(Debug, Clone, Copy)]
pub struct Topic {
    pub suffix: &'static str,
    /// Samples a late-joining subscriber receives (1 for goals, so a runtime that starts
    /// after the goal was sent still gets it).
    pub history: usize,
}

pub const SCAN: Topic = Topic { suffix: "scan", history: 0 };
pub const ODOM: Topic = Topic { suffix: "odom", history: 0 };
pub const GOAL: Topic = Topic { suffix: "goal", history: 1 };
pub const CMD_VEL: Topic = Topic { suffix: "cmd_vel", history: 0 };
pub const SIM_STATUS: Topic = Topic { suffix: "sim_status", history: 1 };

/// Service whose single publisher slot marks "a controller owns this namespace".
pub const CONTROLLER_LOCK: &str = "controller_lock";

/// Claim the namespace for one controller: a service with exactly one publisher slot. A
/// second runtime on the same namespace fails here; a dead owner's slot is reclaimed by
/// iceoryx2's dead-node cleanup when the next node is created.
pub fn claim_namespace(node: &Node<Ipc>, namespace: &str) -> Result<Publisher<Ipc, u64, ()>, WireError> {
    let name = service_name(namespace, CONTROLLER_LOCK);
    let service = node
        .service_builder(&parse_name(&name)?)
        .publish_subscribe::<u64>()
        .max_publishers(1)
        .max_subscribers(1)
        .history_size(0)
        .subscriber_max_buffer_size(1)
        .open_or_create()
        .map_err(|e| WireError::Open { name: name.clone(), reason: format!("{e:?}") })?;
    service.publisher_builder().create().map_err(|e| WireError::NamespaceTaken { namespace: namespace.to_string(), reason: format!("{e:?}") })
}

/// Event services used to wake the peer without polling.
pub const SCAN_EVENT: &str = "scan_ready";
pub const CMD_EVENT: &str = "cmd_ready";

/// Default robot namespace.
pub const DEFAULT_NAMESPACE: &str = "robot0";

/// Errors from opening the contract's services.
#[derive(Debug, thiserror::Error)]
pub enum WireError {
    #[error("invalid service name {name:?}: {reason}")]
    ServiceName { name: String, reason: String },
    #[error("cannot open service {name:?}: {reason}")]
    Open { name: String, reason: String },
    #[error("cannot create port on service {name:?}: {reason}")]
    Port { name: String, reason: String },
    #[error("cannot create iceoryx2 node: {0}")]
    Node(String),
    #[error("another controller already runs on namespace {namespace:?} ({reason}); stop it or choose another --namespace")]
    NamespaceTaken { namespace: String, reason: String },
}

/// Full service name for a topic under a namespace, e.g. `robot0/scan`.
pub fn service_name(namespace: &str, suffix: &str) -> String {
    format!("{namespace}/{suffix}")
}

/// Create a node with iceoryx2's own signal handling switched off (the processes install
/// their own with `ctrlc`). Creating a node also cleans up resources of dead nodes.
pub fn create_node(name: &str) -> Result<Node<Ipc>, WireError> {
    // iceoryx2 warns on every start that no config file exists; its defaults are what we use.
    if std::env::var_os("IOX2_LOG_LEVEL").is_none() {
        set_log_level(LogLevel::Error);
    }
    let node_name = NodeName::new(name).map_err(|e| WireError::Node(format!("{name:?}: {e:?}")))?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| WireError::Node(format!("{e:?}")))
}

fn parse_name(name: &str) -> Result<ServiceName, WireError> {
    ServiceName::new(name).map_err(|e| WireError::ServiceName {
        name: name.to_string(),
        reason: format!("{e:?}"),
    })
}

/// Open (or create) a "latest sample only" publish–subscribe service. Every process opens
/// every topic through this one function, so both sides always pass identical settings.
pub fn open_topic<T>(node: &Node<Ipc>, namespace: &str, topic: Topic) -> Result<PubSubFactory<Ipc, T, ()>, WireError>
where
    T: core::fmt::Debug + ZeroCopySend + 'static,
{
    let name = service_name(namespace, topic.suffix);
    node.service_builder(&parse_name(&name)?)
        .publish_subscribe::<T>()
        .history_size(topic.history)
        .subscriber_max_buffer_size(1.max(topic.history))
        .enable_safe_overflow(true)
        .max_publishers(4)
        .max_subscribers(8)
        .open_or_create()
        .map_err(|e| WireError::Open { name, reason: format!("{e:?}") })
}

/// Publisher on a topic.
pub fn publisher<T>(node: &Node<Ipc>, namespace: &str, topic: Topic) -> Result<Publisher<Ipc, T, ()>, WireError>
where
    T: core::fmt::Debug + ZeroCopySend + 'static,
{
    let name = service_name(namespace, topic.suffix);
    open_topic::<T>(node, namespace, topic)?
        .publisher_builder()
        .create()
        .map_err(|e| WireError::Port { name, reason: format!("{e:?}") })
}

/// Subscriber on a topic.
pub fn subscriber<T>(node: &Node<Ipc>, namespace: &str, topic: Topic) -> Result<Subscriber<Ipc, T, ()>, WireError>
where
    T: core::fmt::Debug + ZeroCopySend + 'static,
{
    let name = service_name(namespace, topic.suffix);
    open_topic::<T>(node, namespace, topic)?
        .subscriber_builder()
        .create()
        .map_err(|e| WireError::Port { name, reason: format!("{e:?}") })
}

fn open_event(node: &Node<Ipc>, namespace: &str, suffix: &str) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, WireError> {
    let name = service_name(namespace, suffix);
    node.service_builder(&parse_name(&name)?)
        .event()
        .max_notifiers(4)
        .max_listeners(4)
        .open_or_create()
        .map_err(|e| WireError::Open { name, reason: format!("{e:?}") })
}

/// Notifier that wakes the peer waiting on an event service.
pub fn notifier(node: &Node<Ipc>, namespace: &str, suffix: &str) -> Result<Notifier<Ipc>, WireError> {
    let name = service_name(namespace, suffix);
    open_event(node, namespace, suffix)?
        .notifier_builder()
        .create()
        .map_err(|e| WireError::Port { name, reason: format!("{e:?}") })
}

/// Listener that blocks until the peer notifies (or a timeout passes).
pub fn listener(node: &Node<Ipc>, namespace: &str, suffix: &str) -> Result<Listener<Ipc>, WireError> {
    let name = service_name(namespace, suffix);
    open_event(node, namespace, suffix)?
        .listener_builder()
        .create()
        .map_err(|e| WireError::Port { name, reason: format!("{e:?}") })
}

/// Block until `listener` fires or `timeout` passes; drains all pending notifications.
/// Returns true when at least one notification arrived.
pub fn wait_event(listener: &Listener<Ipc>, timeout: Duration) -> Result<bool, WireError> {
    let mut fired = false;
    match listener.timed_wait(|_| fired = true, timeout) {
        Ok(_) => {}
        // A signal (Ctrl-C, SIGTERM) interrupted the wait: the caller checks its stop flag.
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => return Ok(false),
        Err(e) => return Err(WireError::Port { name: "listener".into(), reason: format!("{e:?}") }),
    }
    // Drain anything else already queued, so one wake-up answers one burst.
    let _ = listener.try_wait(|_| fired = true);
    Ok(fired)
}

/// Publish one sample by copy. Latest-only services never block the sender.
pub fn send<T>(publisher: &Publisher<Ipc, T, ()>, value: T) -> Result<(), WireError>
where
    T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
{
    let _ipc = crate::alloc_probe::Section::enter(crate::alloc_probe::Owner::Ipc);
    let sample = publisher
        .loan_uninit()
        .map_err(|e| WireError::Port { name: "publisher".into(), reason: format!("loan: {e:?}") })?;
    let sample = sample.write_payload(value);
    sample
        .send()
        .map_err(|e| WireError::Port { name: "publisher".into(), reason: format!("send: {e:?}") })?;
    Ok(())
}

/// Receive the newest sample on a latest-only subscriber, if any arrived since the last call.
pub fn receive_latest<T>(subscriber: &Subscriber<Ipc, T, ()>) -> Result<Option<T>, WireError>
where
    T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
{
    let mut latest = None;
    loop {
        match subscriber.receive() {
            Ok(Some(sample)) => latest = Some(*sample.payload()),
            Ok(None) => return Ok(latest),
            Err(e) => return Err(WireError::Port { name: "subscriber".into(), reason: format!("receive: {e:?}") }),
        }
    }
}

/// Monotonic clock reading in nanoseconds (`CLOCK_MONOTONIC`), comparable across processes
/// on one host (unlike `std::time::Instant`, whose raw value is opaque).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `clock_gettime` only writes into the valid, properly aligned timespec we pass.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_are_pinned() {
        // Python's ctypes mirror (examples/python) depends on these sizes.
        assert_eq!(core::mem::size_of::<LaserScan>(), 8 + 8 + 4 * 6 + 4 * BEAMS);
        assert_eq!(core::mem::size_of::<Odometry>(), 56);
        assert_eq!(core::mem::size_of::<Goal>(), 40);
        assert_eq!(core::mem::size_of::<VelocityCommand>(), 48);
        assert_eq!(core::mem::size_of::<SimStatus>(), 8 * 3 + 8 + 8 * 9);
    }

    #[test]
    fn status_codes_round_trip() {
        for s in CommandStatus::ALL {
            assert_eq!(CommandStatus::from_code(s as u32), Some(s));
        }
        for s in EpisodeState::ALL {
            assert_eq!(EpisodeState::from_code(s as u32), Some(s));
        }
        assert_eq!(CommandStatus::from_code(99), None);
    }
}
