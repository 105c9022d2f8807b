//! The real control loop allocates nothing per tick outside tract's own run and iceoryx2's
//! sample loan: `runtime::run` with its real iceoryx2 ports (scan, odom, goal in; cmd_vel out;
//! the scan_ready / cmd_ready events) runs on a thread of this process, this test is its
//! lockstep peer, and a counting global allocator counts the control thread's allocations
//! over 150 ticks after a 30-tick warm-up. With the route layer on (the shipped config), the
//! plans themselves run on the control thread in lockstep and are counted apart: in real time
//! they run on the planner thread; everything else the route layer does per tick (marking the
//! rolling grid, taking a new path, choosing the subgoal) must allocate nothing.

mod common;
use common::*;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use e2enav::ports::alloc_probe::Owner;
use e2enav::core::policy::HeadMode;
use e2enav::ports::config::{ClockKind, Config, PolicyKind, Trigger};
use e2enav_msgs::wire::{self, Goal, LaserScan, Odometry, VelocityCommand};

struct Counting;
static OUTSIDE: AtomicU64 = AtomicU64::new(0);
static INSIDE_TRACT: AtomicU64 = AtomicU64::new(0);
static INSIDE_IPC: AtomicU64 = AtomicU64::new(0);
static INSIDE_PLANNER: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// Set on the control thread only: the telemetry writer and this test's own peer code
    /// run on other threads and are not the hot path.
    static CONTROL_THREAD: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if CONTROL_THREAD.try_with(|c| c.get()).unwrap_or(false) {
            match e2enav::ports::alloc_probe::current() {
                Some(Owner::Tract) => INSIDE_TRACT.fetch_add(1, Ordering::Relaxed),
                Some(Owner::Ipc) => INSIDE_IPC.fetch_add(1, Ordering::Relaxed),
                Some(Owner::Planner) => INSIDE_PLANNER.fetch_add(1, Ordering::Relaxed),
                None => OUTSIDE.fetch_add(1, Ordering::Relaxed),
            };
        }
        // SAFETY: forwarding the caller's layout to the system allocator.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: `p` came from `System.alloc` with this layout.
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn scan_at(seq: u64, t: u64) -> LaserScan {
    let mut s = LaserScan { seq, stamp_ns: t, ..LaserScan::default() };
    for (i, r) in s.ranges.iter_mut().enumerate() {
        *r = if i % 7 == 0 { f32::INFINITY } else { 0.5 + (i as f32 * 0.01 + seq as f32 * 0.03).sin().abs() * 2.5 };
    }
    s
}

/// Allocations on the control thread: the runtime's own, tract's, iceoryx2's, the inline planner's.
#[derive(Debug, Clone, Copy)]
struct Counts {
    outside: u64,
    tract: u64,
    ipc: u64,
    planner: u64,
}

fn counters() -> Counts {
    Counts { outside: OUTSIDE.load(Ordering::SeqCst), tract: INSIDE_TRACT.load(Ordering::SeqCst), ipc: INSIDE_IPC.load(Ordering::SeqCst), planner: INSIDE_PLANNER.load(Ordering::SeqCst) }
}

/// Allocations on the control thread over `ticks` ticks after `warmup`, with the shipped
/// config's route layer on or off.
fn measure(policy: PolicyKind, head: HeadMode, route: bool, warmup: u64, ticks: u64) -> Counts {
    let ns = unique_namespace("alloc");
    let mut cfg = Config::load(&repo().join("config/runtime.toml")).unwrap();
    cfg.namespace = ns.clone();
    cfg.policy = policy;
    cfg.head = head;
    cfg.clock = ClockKind::Lockstep;
    cfg.trigger = Trigger::Scan;
    cfg.print_summary = false;
    cfg.route.enabled = route;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let control = std::thread::Builder::new()
        .name("control".into())
        .spawn(move || {
            CONTROL_THREAD.with(|c| c.set(true));
            // Boxed: the runtime's error is large.
            e2enav::runtime::run(&cfg, &flag).map_err(Box::new)
        })
        .unwrap();

    // The peer: one scan (+ odometry, goal) per step, wait for the command answering it.
    let node = wire::create_node("alloc_peer").unwrap();
    let scan_pub = wire::publisher::<LaserScan>(&node, &ns, wire::SCAN).unwrap();
    let odom_pub = wire::publisher::<Odometry>(&node, &ns, wire::ODOM).unwrap();
    let goal_pub = wire::publisher::<Goal>(&node, &ns, wire::GOAL).unwrap();
    let cmd_sub = wire::subscriber::<VelocityCommand>(&node, &ns, wire::CMD_VEL).unwrap();
    let scan_ready = wire::notifier(&node, &ns, wire::SCAN_EVENT).unwrap();
    let cmd_ready = wire::listener(&node, &ns, wire::CMD_EVENT).unwrap();
    let goal = Goal { stamp_ns: 0, id: 1, x: 2.0, y: 1.0, theta: 0.5 };
    let step = |k: u64| {
        let t = 1_000_000_000 + k * 200_000_000;
        let publish = || {
            wire::send(&goal_pub, goal).unwrap();
            wire::send(&odom_pub, Odometry { stamp_ns: t, seq: k, x: 0.01 * k as f64, y: 0.0, theta: 0.0, v: 0.1, w: 0.0 }).unwrap();
            wire::send(&scan_pub, scan_at(k, t)).unwrap();
            scan_ready.notify().unwrap();
        };
        publish();
        let until = Instant::now() + Duration::from_secs(30);
        let mut again = Instant::now() + Duration::from_millis(500);
        loop {
            assert!(Instant::now() < until, "no command answered scan {k} (did the runtime start?)");
            // Until the runtime has loaded its models and subscribed, a sample finds no
            // subscriber (latest-only, no history): publish the same scan again.
            if Instant::now() > again {
                publish();
                again = Instant::now() + Duration::from_millis(500);
            }
            wire::wait_event(&cmd_ready, Duration::from_millis(50)).unwrap();
            if let Some(c) = wire::receive_latest(&cmd_sub).unwrap() {
                if c.scan_seq == k {
                    assert!(c.v.is_finite() && c.w.is_finite());
                    return c;
                }
            }
        }
    };
    // Warm-up: the window fills, lazy statics and iceoryx2 connections are made.
    for k in 1..=warmup {
        step(k);
    }
    let before = counters();
    for k in warmup + 1..=warmup + ticks {
        step(k);
    }
    let after = counters();
    stop.store(true, Ordering::SeqCst);
    scan_ready.notify().unwrap();
    let summary = control.join().expect("control thread").expect("runtime ran");
    assert!(summary.scan_ticks >= warmup + ticks, "{} scan ticks", summary.scan_ticks);
    Counts { outside: after.outside - before.outside, tract: after.tract - before.tract, ipc: after.ipc - before.ipc, planner: after.planner - before.planner }
}

#[test]
fn the_real_loop_allocates_nothing_per_tick_outside_tract_and_iceoryx2() {
    const TICKS: u64 = 150;
    // The CNN-LSTM's head as shipped, and with the recurrence in Rust (outside tract: it
    // must allocate nothing itself); the shipped config (route layer on) and without it.
    for (policy, head, route) in [(PolicyKind::CnnLstm, HeadMode::Full, true), (PolicyKind::CnnLstm, HeadMode::SplitNative, true), (PolicyKind::Cnn, HeadMode::Full, true), (PolicyKind::CnnLstm, HeadMode::Full, false)] {
        let n = measure(policy, head, route, 30, TICKS);
        let policy = format!("{policy:?}, head {}, route {}", head.name(), if route { "on" } else { "off" });
        println!(
            "{policy}: {TICKS} ticks of runtime::run: runtime {}, tract {} ({:.1}/tick), iceoryx2 {} ({:.1}/tick), inline planner {}",
            n.outside,
            n.tract,
            n.tract as f64 / TICKS as f64,
            n.ipc,
            n.ipc as f64 / TICKS as f64,
            n.planner
        );
        assert_eq!(n.outside, 0, "{policy}: the loop allocated {} times in {TICKS} ticks outside tract, iceoryx2 and the planner", n.outside);
        assert!(n.tract >= TICKS, "{policy}: the probe sees tract's allocations (sanity check of the counter): {}", n.tract);
        // iceoryx2 0.10's loan_uninit allocates one shared-state cell per sample: two samples per
        // tick (the policy's goal, then the command), bounded with the same 2× slack as before.
        assert!(n.ipc <= 4 * TICKS, "{policy}: iceoryx2 allocated {} times for {TICKS} ticks (2 publishes each)", n.ipc);
        // The plans ran (a replan every second) and the probe saw them, or none ran.
        assert_eq!(n.planner > 0, route, "{policy}: inline planner allocations {}", n.planner);
    }
}
