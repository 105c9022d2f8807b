//! `e2enav check`: validate a config and every model it would load (metadata, checksums,
//! graph signatures, the trained flag), build the plans, and say what would run. Nothing is
//! opened on the wire and no thread gets real-time settings.

use std::fmt::Write;

use e2enav_msgs::wire::GuardStage;

use crate::ports::config::{Config, PolicyKind};
use crate::ports::model::{configured_models, load_policy, ModelError, ModelMeta};

#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// Everything the config would run, checked; the report is human-readable.
pub fn check(cfg: &Config) -> Result<String, CheckError> {
    let mut r = String::new();
    let _ = writeln!(r, "namespace {:?}, {} Hz ({} clock, {} trigger), stale after {} ms, goals up to {} m", cfg.namespace, 1e9 / cfg.period_ns as f64, cfg.clock.name(), cfg.trigger.name(), cfg.stale_timeout_ns / 1_000_000, cfg.max_goal_distance_m);
    let policy = match cfg.policy {
        PolicyKind::Cnn => format!("cnn (backend: {}, precision: {})", cfg.backend.name(), cfg.precision.name()),
        PolicyKind::CnnLstm => format!(
            "cnn_lstm (start-up: {}, head: {}, backend: {}, precision: {}{})",
            cfg.startup.name(),
            cfg.head.name(),
            cfg.backend.name(),
            cfg.precision.name(),
            if cfg.cnn_blend > 0.0 { format!(", blended with the start-up CNN at weight {} once the window is full", cfg.cnn_blend) } else { String::new() }
        ),
    };
    let _ = writeln!(r, "policy {policy}");
    for path in configured_models(cfg) {
        let meta = ModelMeta::load_as(path, cfg.engine())?;
        let _ = writeln!(r, "  {} ({:?}, {}):", path.display(), meta.kind, if meta.trained { "trained" } else { "UNTRAINED" });
        for (role, spec) in &meta.onnx {
            let inputs: Vec<String> = spec.inputs.iter().map(|t| format!("{} {:?}", t.name, t.shape)).collect();
            let outputs: Vec<String> = spec.outputs.iter().map(|t| format!("{} {:?}", t.name, t.shape)).collect();
            let _ = writeln!(r, "    {role}: {} sha256 {}…, {} → {}", meta.onnx_path(role).display(), &spec.sha256[..spec.sha256.len().min(12)], inputs.join(", "), outputs.join(", "));
        }
    }
    // Builds every plan: checksums, graph names and shapes, the trained flag.
    let (_, geometry) = load_policy(cfg)?;
    let _ = writeln!(r, "  models load: checksums, signatures and plans ok; scan geometry angle_min {} rad, increment {} rad", geometry.angle_min, geometry.angle_increment);
    let g = &cfg.guards;
    let order: Vec<&str> = g.order.iter().map(|s| s.name()).collect();
    if g.enabled {
        let _ = writeln!(r, "guards on: {}", order.join(" → "));
    } else {
        let always: Vec<&str> = g.order.iter().filter(|s| matches!(s, GuardStage::NonFinite | GuardStage::VelocityLimiter)).map(|s| s.name()).collect();
        let _ = writeln!(r, "guards off: only {}", always.join(" → "));
    }
    if g.enabled && g.runs(GuardStage::Escape) {
        let e = &g.escape;
        let clear = if e.contact_m > 0.0 { format!("clear-out when a return is nearer than {} m (out at {} m/s)", e.contact_m, e.clear_v) } else { "clear-out off".into() };
        let _ = writeln!(r, "escape: turn at {} rad/s to the {} side, {clear}", e.w, e.side.name());
    }
    let p = &cfg.progress;
    if p.enabled {
        let _ = writeln!(r, "progress checker: ≥ {} m per {} s, {} stalls allowed per goal, then `failed`", p.min_progress_m, p.window_ns as f64 / 1e9, p.max_replans);
    } else {
        let _ = writeln!(r, "progress checker off");
    }
    let ro = &cfg.route;
    if ro.enabled {
        let map = match &cfg.route_map {
            Some(m) => format!("prior map {} ({} × {} cells of {} m, its frame = the odom frame)", m.path.display(), m.grid.width, m.grid.height, m.grid.resolution),
            None => "no prior map (unknown space is free)".into(),
        };
        let marks = if ro.stall_mark_radius_m > 0.0 { format!("stall marks {} m", ro.stall_mark_radius_m) } else { "stall marks off".into() };
        let memory = if ro.keep_obstacles { "obstacles kept across goals" } else { "each goal starts with an empty grid" };
        let _ = writeln!(r, "route layer: {} m rolling window at {} m, subgoals {} m ahead, {marks}, {memory}, {map}", ro.window_m, ro.resolution_m, ro.lookahead_m);
        let shim = &cfg.rotation_shim;
        let _ = writeln!(r, "rotation shim: {}", if shim.enabled { format!("turn in place at {} rad/s to a subgoal more than {} rad off the heading", shim.w, shim.engage_rad) } else { "off".into() });
    } else {
        let _ = writeln!(r, "route layer off");
    }
    let rc = &cfg.recovery;
    let backup = match rc.backup_distance > 0.0 {
        true => format!("back up {} m at {} m/s, then the policy restarts", rc.backup_distance, rc.backup_speed),
        false => "none (the policy restarts)".into(),
    };
    let handover = match rc.fallback_ticks {
        0 => String::new(),
        n => format!("; its start-up CNN drives the first {n} ticks"),
    };
    let _ = writeln!(r, "recovery on a stall: {backup}{handover}");
    let l = &g.velocity_limiter.limits;
    let _ = writeln!(r, "limits v [{}, {}] m/s, |ω| ≤ {} rad/s, acc {} m/s², {} rad/s²", l.v_min, l.v_max, l.w_max, l.acc_v, l.acc_w);
    let rt = &cfg.realtime;
    let _ = writeln!(r, "realtime: cpu {:?}, SCHED_FIFO {:?}, lock memory {}, PM QoS {:?} µs", rt.cpu, rt.fifo_priority, rt.lock_memory, rt.cpu_dma_latency_us);
    Ok(r)
}
