//! The hot path allocates nothing per tick outside tract's own run: a counting global
//! allocator over many ticks of the full tick (IPC receive, preprocessing, feature window,
//! policy, guards, command publish, telemetry hand-off).

mod common;
use common::*;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use e2enav::alloc_probe::Owner;
use e2enav::clock::MonotonicClock;
use e2enav::control::{Controller, Inputs, ScanGeometry};
use e2enav::guards::GuardConfig;
use e2enav::policy::{CnnLstmPolicy, CnnPolicy, Policy, StartupStrategy};
use e2enav::telemetry::TelemetrySink;
use e2enav::wire::{self, Goal, LaserScan, Odometry, VelocityCommand, BEAMS};

struct Counting;
static OUTSIDE: AtomicU64 = AtomicU64::new(0);
static INSIDE_TRACT: AtomicU64 = AtomicU64::new(0);
static INSIDE_IPC: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        match e2enav::alloc_probe::current() {
            Some(Owner::Tract) => INSIDE_TRACT.fetch_add(1, Ordering::Relaxed),
            Some(Owner::Ipc) => INSIDE_IPC.fetch_add(1, Ordering::Relaxed),
            None => OUTSIDE.fetch_add(1, Ordering::Relaxed),
        };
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

/// Allocations over `ticks` ticks: (runtime's own, tract's, iceoryx2's).
fn measure(policy: Box<dyn Policy>, ticks: u64) -> (u64, u64, u64) {
    let ns = unique_namespace("alloc");
    let node = wire::create_node("alloc_test").unwrap();
    let scan_pub = wire::publisher::<LaserScan>(&node, &ns, wire::SCAN).unwrap();
    let scan_sub = wire::subscriber::<LaserScan>(&node, &ns, wire::SCAN).unwrap();
    let cmd_pub = wire::publisher::<VelocityCommand>(&node, &ns, wire::CMD_VEL).unwrap();
    let mut telemetry = TelemetrySink::start(None).unwrap();
    let geometry = ScanGeometry { angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32 };
    let mut c = Controller::new(policy, GuardConfig::default(), 500_000_000, 50.0, geometry);
    let clock = MonotonicClock;
    let mut inputs = Inputs { goal: Some(Goal { stamp_ns: 0, id: 1, x: 2.0, y: 1.0, theta: 0.5 }), ..Inputs::default() };
    let mut run = |k: u64, inputs: &mut Inputs, telemetry: &mut TelemetrySink| {
        let t = 1_000_000_000 + k * 200_000_000;
        wire::send(&scan_pub, scan_at(k + 1, t)).unwrap();
        inputs.scan = wire::receive_latest(&scan_sub).unwrap();
        inputs.odom = Some(Odometry { stamp_ns: t, seq: k + 1, x: 0.01 * k as f64, y: 0.0, theta: 0.0, v: 0.1, w: 0.0 });
        let r = c.tick(t, inputs, &clock);
        assert!(r.v.is_finite() && r.w.is_finite());
        wire::send(&cmd_pub, VelocityCommand { stamp_ns: t, seq: k, scan_seq: r.scan_seq, v: r.v, w: r.w, status: r.status as u32, _reserved: 0 }).unwrap();
        let mut rec: e2enav::telemetry::TickRecord = unsafe_zeroed_record();
        rec.tick = k;
        telemetry.send(rec);
    };
    // Warm-up: fill the window, first-use lazy statics, iceoryx2 connections.
    for k in 0..20 {
        run(k, &mut inputs, &mut telemetry);
    }
    let (o0, t0, i0) = (OUTSIDE.load(Ordering::Relaxed), INSIDE_TRACT.load(Ordering::Relaxed), INSIDE_IPC.load(Ordering::Relaxed));
    for k in 20..20 + ticks {
        run(k, &mut inputs, &mut telemetry);
    }
    let (o1, t1, i1) = (OUTSIDE.load(Ordering::Relaxed), INSIDE_TRACT.load(Ordering::Relaxed), INSIDE_IPC.load(Ordering::Relaxed));
    telemetry.finish().unwrap();
    (o1 - o0, t1 - t0, i1 - i0)
}

fn unsafe_zeroed_record() -> e2enav::telemetry::TickRecord {
    e2enav::telemetry::TickRecord {
        tick: 0,
        trigger: "scan",
        deadline_ns: 0,
        wake_ns: 0,
        wake_lateness_ns: 0,
        scan_seq: 0,
        scans_skipped: 0,
        overruns: 0,
        scan_age_ns: 0,
        odom_age_ns: 0,
        goal_id: 0,
        invalid_beams: 0,
        preprocess_ns: 0,
        inference_ns: 0,
        guard_ns: 0,
        compute_ns: 0,
        scan_to_cmd_ns: 0,
        policy_v: 0.0,
        policy_w: 0.0,
        v: 0.0,
        w: 0.0,
        status: "policy",
        source: "cnn",
    }
}

#[test]
fn no_allocation_per_tick_outside_tract() {
    const TICKS: u64 = 300;
    let lstm = CnnLstmPolicy::load(&repo().join("models/cnn_lstm.json"), StartupStrategy::CnnFallback, Some(&repo().join("models/cnn.json"))).unwrap();
    let (outside, tract, ipc) = measure(Box::new(lstm), TICKS);
    println!("cnn_lstm: {TICKS} ticks: runtime {outside}, tract {tract} ({:.1}/tick), iceoryx2 {ipc} ({:.1}/tick, 2 publishes per tick)", tract as f64 / TICKS as f64, ipc as f64 / TICKS as f64);
    assert_eq!(outside, 0, "the runtime allocated {outside} times in {TICKS} ticks outside tract and iceoryx2");
    assert!(tract > 0, "the probe sees tract's allocations (sanity check of the counter)");
    // iceoryx2 0.10's loan_uninit allocates one shared-state cell per sample; nothing more.
    assert!(ipc <= 2 * TICKS, "iceoryx2 allocated {ipc} times for {} publishes", 2 * TICKS);
    let cnn = CnnPolicy::load(&repo().join("models/cnn.json")).unwrap();
    let (outside, tract, ipc) = measure(Box::new(cnn), TICKS);
    println!("cnn: {TICKS} ticks: runtime {outside}, tract {tract} ({:.1}/tick), iceoryx2 {ipc}", tract as f64 / TICKS as f64);
    assert_eq!(outside, 0);
}
