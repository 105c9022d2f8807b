//! The loop's iceoryx2 ports: latest-only subscribers for scan, odometry and goal, the
//! command publisher, and the scan/command events (services and settings from the contract,
//! `e2enav_msgs::wire`).

use std::time::Duration;

use e2enav_msgs::wire::{self, Goal, Ipc, LaserScan, Odometry, PolicyGoal, VelocityCommand, WireError};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;

use crate::core::control::Inputs;
use crate::runtime::{LoopPorts, RuntimeError};

/// The runtime's iceoryx2 ports on one namespace.
pub struct IpcPorts {
    ns: String,
    scan: Subscriber<Ipc, LaserScan, ()>,
    odom: Subscriber<Ipc, Odometry, ()>,
    goal: Subscriber<Ipc, Goal, ()>,
    cmd: Publisher<Ipc, VelocityCommand, ()>,
    policy_goal: Publisher<Ipc, PolicyGoal, ()>,
    scan_ready: Listener<Ipc>,
    cmd_ready: Notifier<Ipc>,
}

impl IpcPorts {
    pub fn open(node: &Node<Ipc>, ns: &str) -> Result<Self, WireError> {
        // The scan last, after the inputs a peer sends before each scan (goal, odometry): that
        // narrows, but cannot close, the moment in which a scan arrives without them (each
        // subscription connects on the peer's next send of its own service). The runtime then
        // answers NoGoal or Stale, and a lockstep simulator repeats its first step for that
        // answer (sim_bridge's start-up handshake).
        let goal = wire::subscriber(node, ns, wire::GOAL)?;
        let odom = wire::subscriber(node, ns, wire::ODOM)?;
        Ok(Self {
            ns: ns.to_string(),
            scan: wire::subscriber(node, ns, wire::SCAN)?,
            odom,
            goal,
            cmd: wire::publisher(node, ns, wire::CMD_VEL)?,
            policy_goal: wire::publisher(node, ns, wire::POLICY_GOAL)?,
            scan_ready: wire::listener(node, ns, wire::SCAN_EVENT)?,
            cmd_ready: wire::notifier(node, ns, wire::CMD_EVENT)?,
        })
    }

    /// Only on the error path: naming the service allocates.
    fn err(&self, suffix: &str, what: &'static str, source: WireError) -> RuntimeError {
        RuntimeError::Port { service: wire::service_name(&self.ns, suffix), what, source: Box::new(source) }
    }
}

impl LoopPorts for IpcPorts {
    // Errors are mapped in closures, so the service name is formatted only on the error path
    // (built eagerly it cost 10 allocations per tick: `tests/alloc_per_tick.rs`).
    fn wait_scan(&mut self, timeout: Duration) -> Result<bool, RuntimeError> {
        wire::wait_event(&self.scan_ready, timeout).map_err(|e| self.err(wire::SCAN_EVENT, "waiting", e))
    }

    fn receive(&mut self, inputs: &mut Inputs) -> Result<(), RuntimeError> {
        if let Some(s) = wire::receive_latest(&self.scan).map_err(|e| self.err(wire::SCAN.suffix, "receive", e))? {
            inputs.scan = Some(s);
        }
        if let Some(o) = wire::receive_latest(&self.odom).map_err(|e| self.err(wire::ODOM.suffix, "receive", e))? {
            inputs.odom = Some(o);
        }
        if let Some(g) = wire::receive_latest(&self.goal).map_err(|e| self.err(wire::GOAL.suffix, "receive", e))? {
            inputs.goal = Some(g);
        }
        Ok(())
    }

    fn publish(&mut self, cmd: VelocityCommand, policy_goal: Option<PolicyGoal>) -> Result<(), RuntimeError> {
        // iceoryx2 0.10's `loan_uninit` allocates one small cell per sample: counted as its own.
        let _ipc = crate::ports::alloc_probe::Section::enter(crate::ports::alloc_probe::Owner::Ipc);
        if let Some(g) = policy_goal {
            wire::send(&self.policy_goal, g).map_err(|e| self.err(wire::POLICY_GOAL.suffix, "send", e))?;
        }
        wire::send(&self.cmd, cmd).map_err(|e| self.err(wire::CMD_VEL.suffix, "send", e))?;
        // A lost wake-up only costs the peer its own poll interval; the command is out.
        let _ = self.cmd_ready.notify();
        Ok(())
    }
}

