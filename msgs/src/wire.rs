//! The wire contract between every e2enav process: message layouts, their pinned
//! iceoryx2 type names, service names and service settings.
//!
//! Defined once here and used by the runtime, the simulator bridge and the tests, so
//! both ends of a service always agree. Processes may start in any order: whoever comes
//! first creates a service with the contract's settings, everyone after opens it as it is
//! (see [`open_topic`]), so a foreign client that created the services with other settings
//! still works unless a setting cannot (named in the error). Nothing in this module depends
//! on the simulator or on tract. All payloads are `#[repr(C)]`, plain old data, no heap, so
//! a Python `ctypes.Structure` can mirror them (see `tests/python/publish_scan.py`).

use core::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::{Listener, ListenerCreateError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
use iceoryx2::service::builder::publish_subscribe::{PublishSubscribeCreateError, PublishSubscribeOpenError};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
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
    /// Translation blocked and the policy barely turning: the guard turns in place towards
    /// the freer side (a recovery spin), so the robot cannot stall facing an obstacle.
    Escape = 11,
    /// The control loop hit an error it cannot continue from (IPC, model): zero velocity,
    /// the last command before the runtime exits with that error.
    Fault = 12,
    /// The commanded arc reaches an obstacle sooner than the time-to-collision bound: no
    /// translation (turning in place stays allowed).
    TtcStop = 13,
    /// The progress checker gave up on this goal (no progress through `max_replans` stalls):
    /// zero velocity until a new goal arrives.
    Failed = 14,
    /// The back-up recovery after a stall: reversing straight back, the corridor behind clear.
    BackingUp = 15,
    /// With the route layer: the subgoal lies far off the heading, so the robot turns to it in
    /// place before the policy drives again (the rotation shim).
    RotatingToPath = 16,
}

impl CommandStatus {
    /// All statuses, in code order (for tables and telemetry).
    pub const ALL: [CommandStatus; 17] = [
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
        Self::Escape,
        Self::Fault,
        Self::TtcStop,
        Self::Failed,
        Self::BackingUp,
        Self::RotatingToPath,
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
            Self::Escape => "escape",
            Self::Fault => "fault",
            Self::TtcStop => "ttc_stop",
            Self::Failed => "failed",
            Self::BackingUp => "backing_up",
            Self::RotatingToPath => "rotating_to_path",
        }
    }
}

/// A velocity command for the base (like `geometry_msgs/Twist`, planar), with its provenance.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("e2enav::VelocityCommand/v2")]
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
    /// Which guard stages changed the policy's command: bit [`GuardStage`] `as u32` set for
    /// each (0 = the policy's own command, or a command the guards never saw).
    pub changed_by: u32,
}

/// The goal the runtime gave its policy on one tick, in the robot frame at that tick: the route
/// layer's subgoal, or the real goal without a route layer. The runtime publishes it just
/// before the command answering the same scan, on every tick the policy ran, so a peer can see
/// what the network was asked to do (a simulator labels the state with its expert's command
/// toward this goal: `sim_bridge serve --dagger-label-goal policy`; a viewer draws it).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("e2enav::PolicyGoal/v1")]
pub struct PolicyGoal {
    pub stamp_ns: u64,
    /// `seq` of the scan whose tick fed this goal to the policy.
    pub scan_seq: u64,
    /// The [`Goal`] `id` it serves.
    pub goal_id: u64,
    /// Relative goal as fed to the network (before normalisation): metres ahead, metres to the
    /// left, heading (rad) relative to the robot's.
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// 1: a route-layer subgoal; 0: the real goal.
    pub subgoal: u32,
    /// Always 0.
    pub reserved: u32,
}

/// The guard stages a command passes, in the default order. A command's `changed_by` has one
/// bit per stage that changed it; the status names the last one.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GuardStage {
    NonFinite = 0,
    GoalChecker = 1,
    VelocityLimiter = 2,
    CollisionStop = 3,
    Ttc = 4,
    Escape = 5,
}

impl GuardStage {
    pub const ALL: [GuardStage; 6] = [Self::NonFinite, Self::GoalChecker, Self::VelocityLimiter, Self::CollisionStop, Self::Ttc, Self::Escape];

    /// The stage's name in config files (`[guards.<name>]`, `guards.order`) and tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::NonFinite => "non_finite",
            Self::GoalChecker => "goal_checker",
            Self::VelocityLimiter => "velocity_limiter",
            Self::CollisionStop => "collision_stop",
            Self::Ttc => "ttc",
            Self::Escape => "escape",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// This stage's bit in [`VelocityCommand::changed_by`].
    pub const fn bit(self) -> u32 {
        1 << self as u32
    }

    /// The stages whose bits are set in `mask`, in code order.
    pub fn in_mask(mask: u32) -> impl Iterator<Item = GuardStage> {
        Self::ALL.into_iter().filter(move |s| mask & s.bit() != 0)
    }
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
    /// after the goal was sent still gets it). iceoryx2 hands the history to a new subscriber
    /// only when the *publisher* next sends or calls `update_connections()` (see
    /// [`update_connections`]). An existing service must offer at least this much history.
    pub history: usize,
}

impl Topic {
    /// Subscriber buffer a process creates the service with: the newest sample only, or the
    /// whole history where that is longer.
    pub const fn subscriber_buffer(self) -> usize {
        if self.history > 1 {
            self.history
        } else {
            1
        }
    }
}

pub const SCAN: Topic = Topic { suffix: "scan", history: 0 };
pub const ODOM: Topic = Topic { suffix: "odom", history: 0 };
pub const GOAL: Topic = Topic { suffix: "goal", history: 1 };
pub const CMD_VEL: Topic = Topic { suffix: "cmd_vel", history: 0 };
pub const SIM_STATUS: Topic = Topic { suffix: "sim_status", history: 1 };
pub const POLICY_GOAL: Topic = Topic { suffix: "policy_goal", history: 0 };

/// All topics of the contract (tables, tests).
pub const TOPICS: [Topic; 6] = [SCAN, ODOM, GOAL, CMD_VEL, SIM_STATUS, POLICY_GOAL];

/// Publisher slots a process creates a topic with when it is the first to open it. A process
/// that finds the topic already there takes it as it is and only needs one free slot.
pub const TOPIC_MAX_PUBLISHERS: usize = 4;
/// Subscriber slots a process creates a topic with (see [`TOPIC_MAX_PUBLISHERS`]).
pub const TOPIC_MAX_SUBSCRIBERS: usize = 8;
/// Notifier slots a process creates an event service with.
pub const EVENT_MAX_NOTIFIERS: usize = 4;
/// Listener slots a process creates an event service with.
pub const EVENT_MAX_LISTENERS: usize = 4;

/// How often `open → create` is tried while another process creates or removes the same
/// service at the same moment (each lost race: a 20 ms pause, then open again).
pub const OPEN_ATTEMPTS: u32 = 50;
const RETRY_PAUSE: Duration = Duration::from_millis(20);

/// Service whose single publisher slot marks "a controller owns this namespace".
pub const CONTROLLER_LOCK: &str = "controller_lock";

/// Claim the namespace for one controller: a service with exactly one publisher slot. A
/// second runtime on the same namespace fails here; a dead owner's slot is reclaimed by
/// iceoryx2's dead-node cleanup when the next node is created.
pub fn claim_namespace(node: &Node<Ipc>, namespace: &str) -> Result<Publisher<Ipc, u64, ()>, WireError> {
    let name = service_name(namespace, CONTROLLER_LOCK);
    let service_name = parse_name(&name)?;
    let builder = || node.service_builder(&service_name).publish_subscribe::<u64>();
    let service = open_or_create_topic(
        &name,
        || builder().open(),
        || builder().max_publishers(1).max_subscribers(1).history_size(0).subscriber_max_buffer_size(1).create(),
    )?;
    let slots = service.static_config().max_publishers();
    if slots != 1 {
        // With more than one slot the lock would let a second controller in.
        return Err(WireError::Incompatible { name, setting: "max_publishers", existing: slots.to_string(), needed: "exactly 1 (one slot = one controller)".into() });
    }
    service.publisher_builder().create().map_err(|source| match source {
        PublisherCreateError::ExceedsMaxSupportedPublishers => WireError::NamespaceTaken { namespace: namespace.to_string(), source },
        source => WireError::Publisher { name, source },
    })
}

/// Event services used to wake the peer without polling: the simulator (or any scan source)
/// notifies [`SCAN_EVENT`] after it has published a scan (and its odometry and goal); the
/// runtime notifies [`CMD_EVENT`] after it has published the command answering it.
pub const SCAN_EVENT: &str = "scan_ready";
pub const CMD_EVENT: &str = "cmd_ready";

/// Default robot namespace.
pub const DEFAULT_NAMESPACE: &str = "robot0";

/// Errors from opening the contract's services and using their ports. iceoryx2's own error
/// is kept as the `source` wherever there is one.
#[derive(Debug, thiserror::Error)]
pub enum WireError {
    #[error("invalid service name {name:?}")]
    ServiceName {
        name: String,
        #[source]
        source: iceoryx2::service::service_name::ServiceNameError,
    },
    #[error("cannot open service {name:?}")]
    OpenTopic {
        name: String,
        #[source]
        source: PublishSubscribeOpenError,
    },
    #[error("cannot create service {name:?}")]
    CreateTopic {
        name: String,
        #[source]
        source: PublishSubscribeCreateError,
    },
    #[error("cannot open service {name:?}")]
    OpenEvent {
        name: String,
        #[source]
        source: EventOpenError,
    },
    #[error("cannot create service {name:?}")]
    CreateEvent {
        name: String,
        #[source]
        source: EventCreateError,
    },
    /// The service exists (created by another process first) with a setting e2enav cannot
    /// work with.
    #[error("service {name:?} exists with `{setting}` = {existing}, but e2enav needs {needed} (it was created first by another process with other settings: stop that process or create the service with the settings of the wire contract)")]
    Incompatible { name: String, setting: &'static str, existing: String, needed: String },
    /// The service exists, but every slot of one kind of port is taken.
    #[error("service {name:?} has no room for one more {port}: `{setting}` = {existing} on the existing service, e2enav needs {needed}")]
    NoRoom {
        name: String,
        port: &'static str,
        setting: &'static str,
        existing: String,
        needed: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// Another process kept creating and removing the service while this one tried to open it.
    #[error("cannot open or create service {name:?}: it was created or removed by another process during each of {attempts} attempts")]
    Contended { name: String, attempts: u32 },
    #[error("cannot create a publisher on service {name:?}")]
    Publisher {
        name: String,
        #[source]
        source: PublisherCreateError,
    },
    #[error("cannot create a subscriber on service {name:?}")]
    Subscriber {
        name: String,
        #[source]
        source: SubscriberCreateError,
    },
    #[error("cannot create a notifier on service {name:?}")]
    Notifier {
        name: String,
        #[source]
        source: NotifierCreateError,
    },
    #[error("cannot create a listener on service {name:?}")]
    Listener {
        name: String,
        #[source]
        source: ListenerCreateError,
    },
    #[error("cannot loan a `{payload}` sample")]
    Loan {
        payload: &'static str,
        #[source]
        source: iceoryx2::port::LoanError,
    },
    #[error("cannot send a `{payload}` sample")]
    Send {
        payload: &'static str,
        #[source]
        source: iceoryx2::port::SendError,
    },
    #[error("cannot receive a `{payload}` sample")]
    Receive {
        payload: &'static str,
        #[source]
        source: iceoryx2::port::ReceiveError,
    },
    #[error("cannot update the connections of a `{payload}` publisher")]
    UpdateConnections {
        payload: &'static str,
        #[source]
        source: iceoryx2::port::update_connections::ConnectionFailure,
    },
    #[error("waiting on an event listener failed")]
    Wait(#[source] iceoryx2::port::listener::ListenerWaitError),
    /// A port failure described in words (for callers outside this module).
    #[error("port on service {name:?}: {reason}")]
    Port { name: String, reason: String },
    #[error("invalid iceoryx2 node name {name:?}")]
    NodeName {
        name: String,
        #[source]
        source: SemanticStringError,
    },
    #[error("cannot create iceoryx2 node")]
    Node(#[source] iceoryx2::node::NodeCreationFailure),
    #[error("another controller already runs on namespace {namespace:?}; stop it or choose another --namespace")]
    NamespaceTaken {
        namespace: String,
        #[source]
        source: PublisherCreateError,
    },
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
    let node_name = NodeName::new(name).map_err(|source| WireError::NodeName { name: name.to_string(), source })?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(WireError::Node)
}

fn parse_name(name: &str) -> Result<ServiceName, WireError> {
    ServiceName::new(name).map_err(|source| WireError::ServiceName { name: name.to_string(), source })
}

/// "Whoever comes first creates it": open the existing service without demanding any
/// settings (iceoryx2's `open` checks only what the builder was given: the payload type
/// always, settings only where set), and create it with the contract's settings only when it
/// does not exist. Racing creators: `AlreadyExists` / `IsBeingCreatedByAnotherInstance` →
/// open again, at most [`OPEN_ATTEMPTS`] times.
fn open_or_create_topic<T>(
    name: &str,
    open: impl Fn() -> Result<PubSubFactory<Ipc, T, ()>, PublishSubscribeOpenError>,
    create: impl Fn() -> Result<PubSubFactory<Ipc, T, ()>, PublishSubscribeCreateError>,
) -> Result<PubSubFactory<Ipc, T, ()>, WireError>
where
    T: core::fmt::Debug + ZeroCopySend + 'static,
{
    use PublishSubscribeCreateError as C;
    use PublishSubscribeOpenError as O;
    for _ in 0..OPEN_ATTEMPTS {
        match open() {
            Ok(service) => return Ok(service),
            Err(O::DoesNotExist) => {}
            // Being created (open already waited iceoryx2's creation timeout) or being removed
            // right now by another process: look again.
            Err(O::HangsInCreation | O::IsMarkedForDestruction) => {
                std::thread::sleep(RETRY_PAUSE);
                continue;
            }
            Err(O::IncompatibleTypes) => {
                return Err(WireError::Incompatible {
                    name: name.to_string(),
                    setting: "payload type",
                    existing: "another type (type name, size or alignment differ)".into(),
                    needed: format!("{:?} ({} B, alignment {})", payload_type_name::<T>(), core::mem::size_of::<T>(), core::mem::align_of::<T>()),
                })
            }
            Err(source @ O::ExceedsMaxNumberOfNodes) => {
                return Err(WireError::NoRoom { name: name.to_string(), port: "node", setting: "max_nodes", existing: "all taken".into(), needed: "one more node".into(), source: Box::new(source) })
            }
            Err(source) => return Err(WireError::OpenTopic { name: name.to_string(), source }),
        }
        match create() {
            Ok(service) => return Ok(service),
            // Another process created it in between: open that one.
            Err(C::AlreadyExists | C::IsBeingCreatedByAnotherInstance | C::HangsInCreation) => std::thread::sleep(RETRY_PAUSE),
            Err(source) => return Err(WireError::CreateTopic { name: name.to_string(), source }),
        }
    }
    Err(WireError::Contended { name: name.to_string(), attempts: OPEN_ATTEMPTS })
}

/// The same for event services.
fn open_or_create_event(
    name: &str,
    open: impl Fn() -> Result<EventFactory<Ipc>, EventOpenError>,
    create: impl Fn() -> Result<EventFactory<Ipc>, EventCreateError>,
) -> Result<EventFactory<Ipc>, WireError> {
    use EventCreateError as C;
    use EventOpenError as O;
    for _ in 0..OPEN_ATTEMPTS {
        match open() {
            Ok(service) => return Ok(service),
            Err(O::DoesNotExist) => {}
            Err(O::HangsInCreation | O::IsMarkedForDestruction) => {
                std::thread::sleep(RETRY_PAUSE);
                continue;
            }
            Err(source @ O::ExceedsMaxNumberOfNodes) => {
                return Err(WireError::NoRoom { name: name.to_string(), port: "node", setting: "max_nodes", existing: "all taken".into(), needed: "one more node".into(), source: Box::new(source) })
            }
            Err(source) => return Err(WireError::OpenEvent { name: name.to_string(), source }),
        }
        match create() {
            Ok(service) => return Ok(service),
            Err(C::AlreadyExists | C::IsBeingCreatedByAnotherInstance) => std::thread::sleep(RETRY_PAUSE),
            Err(source) => return Err(WireError::CreateEvent { name: name.to_string(), source }),
        }
    }
    Err(WireError::Contended { name: name.to_string(), attempts: OPEN_ATTEMPTS })
}

fn payload_type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: only reads the name the type pins for iceoryx2 (`#[type_name]`); the unsafety
    // of `type_name` concerns implementing it, not calling it.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// Open (or create) a "latest sample only" publish–subscribe service. Every process opens
/// every topic through this one function. The first process creates the service with the
/// contract's settings (history `topic.history`, subscriber buffer
/// [`Topic::subscriber_buffer`], safe overflow, [`TOPIC_MAX_PUBLISHERS`] publishers,
/// [`TOPIC_MAX_SUBSCRIBERS`] subscribers); a later one takes the existing service as it is
/// and refuses it only where it cannot work: less history than `topic.history` (a late
/// subscriber would never get the goal) or no safe overflow (a full subscriber buffer would
/// keep the oldest sample, and iceoryx2's default backpressure would block the publisher).
pub fn open_topic<T>(node: &Node<Ipc>, namespace: &str, topic: Topic) -> Result<PubSubFactory<Ipc, T, ()>, WireError>
where
    T: core::fmt::Debug + ZeroCopySend + 'static,
{
    let name = service_name(namespace, topic.suffix);
    let service_name = parse_name(&name)?;
    let builder = || node.service_builder(&service_name).publish_subscribe::<T>();
    let service = open_or_create_topic(
        &name,
        || builder().open(),
        || {
            builder()
                .history_size(topic.history)
                .subscriber_max_buffer_size(topic.subscriber_buffer())
                .enable_safe_overflow(true)
                .max_publishers(TOPIC_MAX_PUBLISHERS)
                .max_subscribers(TOPIC_MAX_SUBSCRIBERS)
                .create()
        },
    )?;
    let existing = service.static_config();
    if existing.history_size() < topic.history {
        return Err(WireError::Incompatible {
            name,
            setting: "history_size",
            existing: existing.history_size().to_string(),
            needed: format!("at least {} (a subscriber that starts after the last sample must still get it)", topic.history),
        });
    }
    if !existing.has_safe_overflow() {
        return Err(WireError::Incompatible {
            name,
            setting: "enable_safe_overflow",
            existing: "false".into(),
            needed: "true (latest sample only: a full subscriber buffer must drop its oldest sample)".into(),
        });
    }
    Ok(service)
}

fn no_room(name: String, port: &'static str, setting: &'static str, max: usize, in_use: usize, ours: usize, source: impl std::error::Error + Send + Sync + 'static) -> WireError {
    WireError::NoRoom {
        name,
        port,
        setting,
        existing: format!("{max} ({in_use} in use, including ports of processes that died and are not cleaned up yet)"),
        needed: format!("a free slot (services e2enav creates have {setting} = {ours})"),
        source: Box::new(source),
    }
}

/// Publisher on a topic.
pub fn publisher<T>(node: &Node<Ipc>, namespace: &str, topic: Topic) -> Result<Publisher<Ipc, T, ()>, WireError>
where
    T: core::fmt::Debug + ZeroCopySend + 'static,
{
    let name = service_name(namespace, topic.suffix);
    let service = open_topic::<T>(node, namespace, topic)?;
    service.publisher_builder().create().map_err(|source| match source {
        PublisherCreateError::ExceedsMaxSupportedPublishers => {
            no_room(name, "publisher", "max_publishers", service.static_config().max_publishers(), service.dynamic_config().number_of_publishers(), TOPIC_MAX_PUBLISHERS, source)
        }
        source => WireError::Publisher { name, source },
    })
}

/// Subscriber on a topic.
pub fn subscriber<T>(node: &Node<Ipc>, namespace: &str, topic: Topic) -> Result<Subscriber<Ipc, T, ()>, WireError>
where
    T: core::fmt::Debug + ZeroCopySend + 'static,
{
    let name = service_name(namespace, topic.suffix);
    let service = open_topic::<T>(node, namespace, topic)?;
    service.subscriber_builder().create().map_err(|source| match source {
        SubscriberCreateError::ExceedsMaxSupportedSubscribers => {
            no_room(name, "subscriber", "max_subscribers", service.static_config().max_subscribers(), service.dynamic_config().number_of_subscribers(), TOPIC_MAX_SUBSCRIBERS, source)
        }
        source => WireError::Subscriber { name, source },
    })
}

/// Open (or create) an event service: created with [`EVENT_MAX_NOTIFIERS`] notifiers and
/// [`EVENT_MAX_LISTENERS`] listeners by whoever comes first; an existing one is taken as it
/// is unless it has a deadline (a notifier would then fail its `notify` whenever the peer
/// pauses longer than that).
fn open_event(node: &Node<Ipc>, namespace: &str, suffix: &str) -> Result<EventFactory<Ipc>, WireError> {
    let name = service_name(namespace, suffix);
    let service_name = parse_name(&name)?;
    let builder = || node.service_builder(&service_name).event();
    let service = open_or_create_event(&name, || builder().open(), || builder().max_notifiers(EVENT_MAX_NOTIFIERS).max_listeners(EVENT_MAX_LISTENERS).create())?;
    if let Some(deadline) = service.static_config().deadline() {
        return Err(WireError::Incompatible { name, setting: "deadline", existing: format!("{deadline:?}"), needed: "no deadline (a scan source may pause, e.g. between episodes)".into() });
    }
    Ok(service)
}

/// Notifier that wakes the peer waiting on an event service.
pub fn notifier(node: &Node<Ipc>, namespace: &str, suffix: &str) -> Result<Notifier<Ipc>, WireError> {
    let name = service_name(namespace, suffix);
    let service = open_event(node, namespace, suffix)?;
    service.notifier_builder().create().map_err(|source| match source {
        NotifierCreateError::ExceedsMaxSupportedNotifiers => {
            no_room(name, "notifier", "max_notifiers", service.static_config().max_notifiers(), service.dynamic_config().number_of_notifiers(), EVENT_MAX_NOTIFIERS, source)
        }
        source => WireError::Notifier { name, source },
    })
}

/// Listener that blocks until the peer notifies (or a timeout passes).
pub fn listener(node: &Node<Ipc>, namespace: &str, suffix: &str) -> Result<Listener<Ipc>, WireError> {
    let name = service_name(namespace, suffix);
    let service = open_event(node, namespace, suffix)?;
    service.listener_builder().create().map_err(|source| match source {
        ListenerCreateError::ExceedsMaxSupportedListeners => {
            no_room(name, "listener", "max_listeners", service.static_config().max_listeners(), service.dynamic_config().number_of_listeners(), EVENT_MAX_LISTENERS, source)
        }
        source => WireError::Listener { name, source },
    })
}

/// Block until `listener` fires or `timeout` passes; drains all pending notifications.
/// Returns true when at least one notification arrived.
pub fn wait_event(listener: &Listener<Ipc>, timeout: Duration) -> Result<bool, WireError> {
    let mut fired = false;
    match listener.timed_wait(|_| fired = true, timeout) {
        Ok(_) => {}
        // A signal (Ctrl-C, SIGTERM) interrupted the wait: the caller checks its stop flag.
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => return Ok(false),
        Err(e) => return Err(WireError::Wait(e)),
    }
    // Drain anything else already queued, so one wake-up answers one burst.
    let _ = listener.try_wait(|_| fired = true);
    Ok(fired)
}

/// Publish one sample by copy. Latest-only services never block the sender. Sending also
/// delivers the publisher's history to subscribers that connected since its last send.
pub fn send<T>(publisher: &Publisher<Ipc, T, ()>, value: T) -> Result<(), WireError>
where
    T: core::fmt::Debug + ZeroCopySend + Copy + 'static,
{
    let sample = publisher.loan_uninit().map_err(|source| WireError::Loan { payload: payload_type_name::<T>(), source })?;
    let sample = sample.write_payload(value);
    sample.send().map_err(|source| WireError::Send { payload: payload_type_name::<T>(), source })?;
    Ok(())
}

/// Hand the publisher's history (the latest goal) to subscribers that connected since its
/// last send, without sending anything new.
///
/// iceoryx2 0.10 delivers history only from the publisher's side (`Publisher::send` and
/// `update_connections`); a subscriber cannot fetch it. A publisher that sends a goal once and
/// then idles must therefore call this regularly (every ≤ 100 ms is plenty at 5 Hz), or
/// re-send the goal with every scan as `sim_bridge` does, or a runtime started after the
/// goal never sees it.
pub fn update_connections<T>(publisher: &Publisher<Ipc, T, ()>) -> Result<(), WireError>
where
    T: core::fmt::Debug + ZeroCopySend + 'static,
{
    use iceoryx2::port::update_connections::UpdateConnections;
    publisher.update_connections().map_err(|source| WireError::UpdateConnections { payload: payload_type_name::<T>(), source })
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
            Err(source) => return Err(WireError::Receive { payload: payload_type_name::<T>(), source }),
        }
    }
}

/// Monotonic clock reading in nanoseconds (`CLOCK_MONOTONIC`), comparable across processes
/// on one host (unlike `std::time::Instant`, whose raw value is opaque).
pub fn monotonic_ns() -> u64 {
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{offset_of, size_of};

    /// (type name, size, [(offset, type, field)]) of one message, from the code.
    type Layout = (&'static str, usize, Vec<(usize, &'static str, &'static str)>);

    /// The layouts of every message.
    fn layouts() -> Vec<Layout> {
        vec![
            (
                "e2enav::LaserScan/v1",
                size_of::<LaserScan>(),
                vec![
                    (offset_of!(LaserScan, stamp_ns), "u64", "stamp_ns"),
                    (offset_of!(LaserScan, seq), "u64", "seq"),
                    (offset_of!(LaserScan, angle_min), "f32", "angle_min"),
                    (offset_of!(LaserScan, angle_increment), "f32", "angle_increment"),
                    (offset_of!(LaserScan, range_min), "f32", "range_min"),
                    (offset_of!(LaserScan, range_max), "f32", "range_max"),
                    (offset_of!(LaserScan, scan_time), "f32", "scan_time"),
                    (offset_of!(LaserScan, beam_count), "u32", "beam_count"),
                    (offset_of!(LaserScan, ranges), "f32", "ranges[360]"),
                ],
            ),
            (
                "e2enav::Odometry/v1",
                size_of::<Odometry>(),
                vec![
                    (offset_of!(Odometry, stamp_ns), "u64", "stamp_ns"),
                    (offset_of!(Odometry, seq), "u64", "seq"),
                    (offset_of!(Odometry, x), "f64", "x"),
                    (offset_of!(Odometry, y), "f64", "y"),
                    (offset_of!(Odometry, theta), "f64", "theta"),
                    (offset_of!(Odometry, v), "f64", "v"),
                    (offset_of!(Odometry, w), "f64", "w"),
                ],
            ),
            (
                "e2enav::Goal/v1",
                size_of::<Goal>(),
                vec![
                    (offset_of!(Goal, stamp_ns), "u64", "stamp_ns"),
                    (offset_of!(Goal, id), "u64", "id"),
                    (offset_of!(Goal, x), "f64", "x"),
                    (offset_of!(Goal, y), "f64", "y"),
                    (offset_of!(Goal, theta), "f64", "theta"),
                ],
            ),
            (
                "e2enav::VelocityCommand/v2",
                size_of::<VelocityCommand>(),
                vec![
                    (offset_of!(VelocityCommand, stamp_ns), "u64", "stamp_ns"),
                    (offset_of!(VelocityCommand, seq), "u64", "seq"),
                    (offset_of!(VelocityCommand, scan_seq), "u64", "scan_seq"),
                    (offset_of!(VelocityCommand, v), "f64", "v"),
                    (offset_of!(VelocityCommand, w), "f64", "w"),
                    (offset_of!(VelocityCommand, status), "u32", "status"),
                    (offset_of!(VelocityCommand, changed_by), "u32", "changed_by"),
                ],
            ),
            (
                "e2enav::SimStatus/v1",
                size_of::<SimStatus>(),
                vec![
                    (offset_of!(SimStatus, stamp_ns), "u64", "stamp_ns"),
                    (offset_of!(SimStatus, episode), "u64", "episode"),
                    (offset_of!(SimStatus, step), "u64", "step"),
                    (offset_of!(SimStatus, state), "u32", "state"),
                    (offset_of!(SimStatus, missed_commands), "u32", "missed_commands"),
                    (offset_of!(SimStatus, x), "f64", "x"),
                    (offset_of!(SimStatus, y), "f64", "y"),
                    (offset_of!(SimStatus, theta), "f64", "theta"),
                    (offset_of!(SimStatus, goal_x), "f64", "goal_x"),
                    (offset_of!(SimStatus, goal_y), "f64", "goal_y"),
                    (offset_of!(SimStatus, goal_theta), "f64", "goal_theta"),
                    (offset_of!(SimStatus, path_length), "f64", "path_length"),
                    (offset_of!(SimStatus, shortest_path), "f64", "shortest_path"),
                    (offset_of!(SimStatus, sim_time), "f64", "sim_time"),
                ],
            ),
            (
                "e2enav::PolicyGoal/v1",
                size_of::<PolicyGoal>(),
                vec![
                    (offset_of!(PolicyGoal, stamp_ns), "u64", "stamp_ns"),
                    (offset_of!(PolicyGoal, scan_seq), "u64", "scan_seq"),
                    (offset_of!(PolicyGoal, goal_id), "u64", "goal_id"),
                    (offset_of!(PolicyGoal, x), "f64", "x"),
                    (offset_of!(PolicyGoal, y), "f64", "y"),
                    (offset_of!(PolicyGoal, theta), "f64", "theta"),
                    (offset_of!(PolicyGoal, subgoal), "u32", "subgoal"),
                    (offset_of!(PolicyGoal, reserved), "u32", "reserved"),
                ],
            ),
        ]
    }

    #[test]
    fn layouts_are_pinned() {
        // The README's table, Python's ctypes mirror (tests/python) and every outside client
        // depend on these sizes and offsets: changing one is a new `/vN` type name.
        assert_eq!(size_of::<LaserScan>(), 8 + 8 + 6 * 4 + 360 * 4);
        assert_eq!(size_of::<LaserScan>(), 1480);
        assert_eq!(size_of::<Odometry>(), 56);
        assert_eq!(size_of::<Goal>(), 40);
        assert_eq!(size_of::<VelocityCommand>(), 48);
        assert_eq!(size_of::<SimStatus>(), 104);
        assert_eq!(size_of::<PolicyGoal>(), 56);
        let pinned: [(&str, &[usize]); 6] = [
            ("e2enav::LaserScan/v1", &[0, 8, 16, 20, 24, 28, 32, 36, 40]),
            ("e2enav::Odometry/v1", &[0, 8, 16, 24, 32, 40, 48]),
            ("e2enav::Goal/v1", &[0, 8, 16, 24, 32]),
            ("e2enav::VelocityCommand/v2", &[0, 8, 16, 24, 32, 40, 44]),
            ("e2enav::SimStatus/v1", &[0, 8, 16, 24, 28, 32, 40, 48, 56, 64, 72, 80, 88, 96]),
            ("e2enav::PolicyGoal/v1", &[0, 8, 16, 24, 32, 40, 48, 52]),
        ];
        for ((type_name, _, fields), (pinned_name, offsets)) in layouts().iter().zip(pinned) {
            assert_eq!(*type_name, pinned_name);
            assert_eq!(fields.iter().map(|f| f.0).collect::<Vec<_>>(), offsets, "{type_name}");
        }
        // The pinned iceoryx2 type names are the ones the types carry.
        assert_eq!(payload_type_name::<LaserScan>(), "e2enav::LaserScan/v1");
        assert_eq!(payload_type_name::<Odometry>(), "e2enav::Odometry/v1");
        assert_eq!(payload_type_name::<Goal>(), "e2enav::Goal/v1");
        assert_eq!(payload_type_name::<VelocityCommand>(), "e2enav::VelocityCommand/v2");
        assert_eq!(payload_type_name::<SimStatus>(), "e2enav::SimStatus/v1");
        assert_eq!(payload_type_name::<PolicyGoal>(), "e2enav::PolicyGoal/v1");
        assert_eq!(payload_type_name::<u64>(), "u64", "controller_lock's payload type name");
    }

    /// The README's wire-contract table states exactly the sizes and offsets of the code.
    #[test]
    fn readme_table_matches_the_layouts() {
        let readme = include_str!("../../README.md");
        let section = readme.split("## Wire contract").nth(1).expect("README has a wire contract section");
        let section = section.split("\n## ").next().unwrap();
        for (type_name, size, fields) in layouts() {
            let row = section.lines().find(|l| l.starts_with('|') && l.contains(&format!("`{type_name}`"))).unwrap_or_else(|| panic!("README has no row for {type_name}"));
            assert!(row.contains(&format!("`{type_name}` ({size} B)")), "README row for {type_name} must give {size} B: {row}");
            let layout = row.trim_end_matches('|').rsplit('|').next().unwrap();
            let entries: Vec<&str> = layout.split(", ").map(str::trim).collect();
            assert_eq!(entries.len(), fields.len(), "README row for {type_name} lists {} fields, the type has {}: {row}", entries.len(), fields.len());
            for (entry, (offset, ty, field)) in entries.iter().zip(&fields) {
                let want = format!("{offset} {ty} {field}");
                assert!(entry == &want || entry.starts_with(&format!("{want} ")), "README row for {type_name}: expected `{want}`, found `{entry}`");
            }
        }
        // The service-settings table states the settings of the code.
        for t in TOPICS {
            let row = section
                .lines()
                .find(|l| l.starts_with(&format!("| `<ns>/{}` | publish–subscribe", t.suffix)))
                .unwrap_or_else(|| panic!("README has no settings row for {}", t.suffix));
            let cells: Vec<&str> = row.split('|').map(str::trim).collect();
            let want = [t.history.to_string(), t.subscriber_buffer().to_string(), "on".into(), TOPIC_MAX_PUBLISHERS.to_string(), TOPIC_MAX_SUBSCRIBERS.to_string()];
            assert_eq!(&cells[3..8], &want.each_ref().map(String::as_str), "settings row for {}: {row}", t.suffix);
        }
        for e in [SCAN_EVENT, CMD_EVENT] {
            let row = section.lines().find(|l| l.starts_with(&format!("| `<ns>/{e}` | event"))).unwrap_or_else(|| panic!("README has no settings row for {e}"));
            let cells: Vec<&str> = row.split('|').map(str::trim).collect();
            assert_eq!(&cells[6..8], &[EVENT_MAX_NOTIFIERS.to_string().as_str(), EVENT_MAX_LISTENERS.to_string().as_str()], "settings row for {e}: {row}");
        }
        assert!(section.contains(&format!("| `<ns>/{CONTROLLER_LOCK}` | publish–subscribe (`u64`) | 0 | 1 | on | 1 | 1 |")), "settings row for {CONTROLLER_LOCK}");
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

    fn test_node(tag: &str) -> (Node<Ipc>, String) {
        let ns = format!("wire_unit_{}_{tag}", std::process::id());
        (create_node(&format!("wire_unit_{tag}")).unwrap(), ns)
    }

    #[test]
    fn a_topic_created_first_with_other_settings_is_opened_as_it_is() {
        let (node, ns) = test_node("foreign");
        let name = parse_name(&service_name(&ns, CMD_VEL.suffix)).unwrap();
        // A foreign client comes first: 2 publishers, 2 subscribers, a bigger buffer.
        let foreign = node.service_builder(&name).publish_subscribe::<VelocityCommand>().max_publishers(2).max_subscribers(2).subscriber_max_buffer_size(3).create().unwrap();
        let p1 = publisher::<VelocityCommand>(&node, &ns, CMD_VEL).expect("opens without demanding 4 publishers");
        let s1 = subscriber::<VelocityCommand>(&node, &ns, CMD_VEL).expect("opens without demanding 8 subscribers");
        send(&p1, VelocityCommand { seq: 1, ..Default::default() }).unwrap();
        send(&p1, VelocityCommand { seq: 2, ..Default::default() }).unwrap();
        assert_eq!(receive_latest(&s1).unwrap().map(|c| c.seq), Some(2));
        let _p2 = publisher::<VelocityCommand>(&node, &ns, CMD_VEL).unwrap();
        let _s2 = subscriber::<VelocityCommand>(&node, &ns, CMD_VEL).unwrap();
        // Full: the error names the service, the setting, what exists and what is needed.
        let e = publisher::<VelocityCommand>(&node, &ns, CMD_VEL).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, WireError::NoRoom { setting: "max_publishers", .. }), "{msg}");
        assert!(msg.contains(&format!("{ns}/cmd_vel")) && msg.contains("`max_publishers` = 2 (2 in use") && msg.contains("a free slot"), "{msg}");
        let e = subscriber::<VelocityCommand>(&node, &ns, CMD_VEL).unwrap_err();
        assert!(matches!(e, WireError::NoRoom { setting: "max_subscribers", .. }), "{e}");
        assert!(std::error::Error::source(&e).is_some(), "iceoryx2's error is kept as the source");
        drop(foreign);
    }

    #[test]
    fn settings_that_cannot_work_are_refused_with_the_setting_named() {
        let (node, ns) = test_node("refuse");
        let goal = parse_name(&service_name(&ns, GOAL.suffix)).unwrap();
        let _g = node.service_builder(&goal).publish_subscribe::<Goal>().history_size(0).create().unwrap();
        let e = subscriber::<Goal>(&node, &ns, GOAL).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, WireError::Incompatible { setting: "history_size", .. }), "{msg}");
        assert!(msg.contains(&format!("{ns}/goal")) && msg.contains("`history_size` = 0") && msg.contains("at least 1"), "{msg}");

        let scan = parse_name(&service_name(&ns, SCAN.suffix)).unwrap();
        let _s = node.service_builder(&scan).publish_subscribe::<LaserScan>().enable_safe_overflow(false).create().unwrap();
        let e = publisher::<LaserScan>(&node, &ns, SCAN).unwrap_err();
        assert!(matches!(e, WireError::Incompatible { setting: "enable_safe_overflow", .. }), "{e}");

        let odom = parse_name(&service_name(&ns, ODOM.suffix)).unwrap();
        let _o = node.service_builder(&odom).publish_subscribe::<Goal>().create().unwrap();
        let e = subscriber::<Odometry>(&node, &ns, ODOM).unwrap_err();
        assert!(matches!(e, WireError::Incompatible { setting: "payload type", .. }) && e.to_string().contains("e2enav::Odometry/v1"), "{e}");

        let lock = parse_name(&service_name(&ns, CONTROLLER_LOCK)).unwrap();
        let _l = node.service_builder(&lock).publish_subscribe::<u64>().max_publishers(2).create().unwrap();
        let e = claim_namespace(&node, &ns).unwrap_err();
        assert!(matches!(e, WireError::Incompatible { setting: "max_publishers", .. }), "{e}");

        let ev = parse_name(&service_name(&ns, SCAN_EVENT)).unwrap();
        let _e = node.service_builder(&ev).event().deadline(Duration::from_millis(100)).create().unwrap();
        let e = notifier(&node, &ns, SCAN_EVENT).unwrap_err();
        assert!(matches!(e, WireError::Incompatible { setting: "deadline", .. }), "{e}");
    }

    #[test]
    fn event_services_created_first_with_two_slots_are_opened() {
        let (node, ns) = test_node("events");
        let name = parse_name(&service_name(&ns, SCAN_EVENT)).unwrap();
        let _foreign = node.service_builder(&name).event().max_notifiers(2).max_listeners(2).create().unwrap();
        let n = notifier(&node, &ns, SCAN_EVENT).unwrap();
        let l = listener(&node, &ns, SCAN_EVENT).unwrap();
        n.notify().unwrap();
        assert!(wait_event(&l, Duration::from_secs(1)).unwrap());
        let _l2 = listener(&node, &ns, SCAN_EVENT).unwrap();
        let e = listener(&node, &ns, SCAN_EVENT).unwrap_err();
        assert!(e.to_string().contains("`max_listeners` = 2"), "{e}");
    }

    #[test]
    fn a_second_controller_is_refused() {
        let (node, ns) = test_node("lock");
        let _owner = claim_namespace(&node, &ns).unwrap();
        let e = claim_namespace(&node, &ns).unwrap_err();
        assert!(matches!(e, WireError::NamespaceTaken { .. }) && e.to_string().contains("another controller already runs on namespace"), "{e}");
    }

    #[test]
    fn racing_creators_all_open_the_same_service() {
        let ns = format!("wire_unit_{}_race", std::process::id());
        let threads: Vec<_> = (0..4)
            .map(|i| {
                let ns = ns.clone();
                std::thread::spawn(move || {
                    let node = create_node(&format!("wire_unit_race{i}")).unwrap();
                    let s = subscriber::<Goal>(&node, &ns, GOAL).map(|_| ());
                    let e = listener(&node, &ns, CMD_EVENT).map(|_| ());
                    (s, e)
                })
            })
            .collect();
        for t in threads {
            let (s, e) = t.join().unwrap();
            assert!(s.is_ok() && e.is_ok(), "{s:?} {e:?}");
        }
    }

    #[test]
    fn history_reaches_a_late_subscriber_only_after_the_publisher_updates_its_connections() {
        let (node, ns) = test_node("history");
        let p = publisher::<Goal>(&node, &ns, GOAL).unwrap();
        send(&p, Goal { id: 7, ..Default::default() }).unwrap();
        let late = subscriber::<Goal>(&node, &ns, GOAL).unwrap();
        // iceoryx2 0.10: the subscriber alone cannot fetch the history …
        assert_eq!(receive_latest(&late).unwrap(), None);
        // … the publisher hands it over on its next send or update_connections.
        update_connections(&p).unwrap();
        assert_eq!(receive_latest(&late).unwrap().map(|g| g.id), Some(7));
    }
}
