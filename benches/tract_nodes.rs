//! Where tract's time goes, node by node, in the optimised plans the runtime runs (issue 15:
//! which ops to attack), and several plans of one signature timed interleaved, so that a graph
//! rewrite or a tract knob is compared side by side on this noisy machine.
//!
//! Run: `cargo bench --bench tract_nodes` (the shipped CNN, extractor and head), or name files;
//! plans are built with the runtime's knobs (`ports::model::build_plan`: lazy im2col from kernel
//! volume 3), and `FILE@KNOB=value,…` overrides them (e.g.
//! `models/cnn_lstm_extractor.onnx@TRACT_LAZY_IM2COL_MIN_KERNEL=6`, tract's default; knobs:
//! tract-data's `knobs`); `threads=N` runs the plan's matrix products on an N-thread pool,
//! `panels=P` and `macs=M` set tract's gates for threading a product (defaults 64 tiles, 2^21);
//! `f16=B` stores every matrix product's constant operand of at least B bytes as f16
//! (`ports::model::store_weights_f16`).
//! Files of one run must take the same inputs: the interleaved table compares them to the first.
use std::collections::BTreeMap;
use std::time::Instant;

use tract_onnx::prelude::*;
use tract_onnx::tract_core;
use tract_core::plan::SimpleState;
use tract_core::tract_data::knobs::KnobScope;
use tract_onnx::prelude::tract_linalg::multithread::{self, Executor};

type Plan = Arc<TypedRunnableModel>;

/// tract's matrix-product executor for the current thread while alive (`FILE@threads=N`: an
/// N-thread rayon pool; tract's own scope takes a closure, this keeps the loops flat).
struct ExecutorScope;

impl ExecutorScope {
    fn enter((executor, t): (Executor, Threading)) -> Self {
        multithread::set_default_executor(executor);
        multithread::set_threading_panel_threshold(t.panels);
        multithread::set_threading_mac_threshold(t.macs);
        Self
    }
}

impl Drop for ExecutorScope {
    fn drop(&mut self) {
        multithread::set_default_executor(Executor::SingleThread);
    }
}

const PROFILE_RUNS: usize = 500;
const ROUNDS: usize = 60;
const PER_ROUND: usize = 20;

/// The threading settings of one spec: pool size and tract's two gates (a product is threaded
/// if it has at least `panels` tiles or `macs` multiply-accumulates).
#[derive(Clone, Copy)]
struct Threading {
    threads: usize,
    panels: usize,
    macs: usize,
}

/// `spec` = `file` or `file@KNOB=value,KNOB=value`: the optimised plan (built inside the knob
/// scope) and deterministic inputs of the runtime's shapes.
fn load(spec: &str) -> TractResult<(Plan, TVec<TValue>, Threading)> {
    let (file, knobs) = spec.split_once('@').unwrap_or((spec, ""));
    let mut pairs: Vec<(&str, &str)> = e2enav::ports::model::PLAN_KNOBS.to_vec();
    let mut f16_min_bytes: Option<usize> = None;
    let mut threading = Threading { threads: 1, panels: multithread::current_threading_panel_threshold(), macs: multithread::current_threading_mac_threshold() };
    for kv in knobs.split(',').filter(|s| !s.is_empty()) {
        let (k, v) = kv.split_once('=').ok_or_else(|| anyhow::anyhow!("{spec}: knob {kv:?} is not KNOB=value"))?;
        let count = || v.parse::<usize>().map_err(|_| anyhow::anyhow!("{spec}: {k}={v:?} is not a count"));
        match k {
            "threads" => threading.threads = count()?,
            "panels" => threading.panels = count()?,
            "macs" => threading.macs = count()?,
            "f16" => f16_min_bytes = Some(count()?),
            _ => {}
        }
        if matches!(k, "threads" | "panels" | "macs" | "f16") {
            continue;
        }
        pairs.retain(|(name, _)| *name != k);
        pairs.push((k, v));
    }
    KnobScope::new(pairs)?.enter(|| {
        let mut model = tract_onnx::onnx().model_for_path(file)?;
        // Two inputs: (lidar, goal) of the CNN or the extractor; one: the head's feature window.
        let shapes: Vec<Vec<usize>> = if model.input_outlets()?.len() == 2 { vec![vec![1, 360], vec![1, 3]] } else { vec![vec![1, 8, 512]] };
        for (i, s) in shapes.iter().enumerate() {
            model = model.with_input_fact(i, f32::fact(s).into())?;
        }
        let mut typed = model.into_typed()?.into_decluttered()?;
        if let Some(min_bytes) = f16_min_bytes {
            let names = e2enav::ports::model::store_weights_f16(&mut typed, min_bytes)?;
            eprintln!("{spec}: weights stored as f16: {}", names.iter().map(|(n, b)| format!("{n} ({b} B)")).collect::<Vec<_>>().join(", "));
        }
        let plan = typed.into_optimized()?.into_runnable()?;
        let inputs = shapes.iter().map(|s| {
            let n: usize = s.iter().product();
            Ok(Tensor::from_shape(s, &(0..n).map(|i| ((i * 7919) % 13) as f32 / 6.0 - 1.0).collect::<Vec<f32>>())?.into_tvalue())
        }).collect::<TractResult<_>>()?;
        Ok((plan, inputs, threading))
    })
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { f64::NAN } else { v[v.len() / 2] }
}

fn main() -> TractResult<()> {
    let specs: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let (specs, interleave) = if specs.is_empty() {
        (["models/cnn.onnx", "models/cnn_lstm_extractor.onnx", "models/cnn_lstm_head.onnx"].map(String::from).to_vec(), false)
    } else {
        (specs, true)
    };
    let cases: Vec<(Plan, TVec<TValue>, (Executor, Threading))> = specs
        .iter()
        .map(|s| load(s).map(|(p, i, t)| (p, i, (if t.threads > 1 { Executor::multithread(t.threads) } else { Executor::SingleThread }, t))))
        .collect::<TractResult<_>>()?;
    for (spec, (plan, inputs, executor)) in specs.iter().zip(&cases) {
        let mut state = SimpleState::new(plan)?;
        let mut times: Vec<Vec<f64>> = vec![Vec::new(); plan.model().nodes().len()];
        let _scope = ExecutorScope::enter(executor.clone());
        for _ in 0..PROFILE_RUNS {
            state.run_plan_with_eval(inputs.clone(), |session, op_state, node, input| {
                let t = Instant::now();
                let r = tract_core::plan::eval(session, op_state, node, input);
                times[node.id].push(t.elapsed().as_secs_f64() * 1e6);
                r
            })?;
        }
        println!("\n{spec}: per node, median of {PROFILE_RUNS} runs (nodes ≥ 2 µs)\n| node | µs | op | name | output shape |\n|---|---|---|---|---|");
        let mut by_op: BTreeMap<String, f64> = BTreeMap::new();
        let mut total = 0.0;
        for (id, t) in times.iter_mut().enumerate() {
            let m = if t.is_empty() { 0.0 } else { median(t) }; // not evaluated per run (constants)
            let node = plan.model().node(id);
            *by_op.entry(node.op().name().to_string()).or_default() += m;
            total += m;
            if m >= 2.0 {
                let shape = plan.model().outlet_fact(OutletId::new(id, 0)).map(|f| format!("{:?}", f.shape)).unwrap_or_default();
                println!("| {id} | {m:.1} | {} | {} | {shape} |", node.op().name(), node.name);
            }
        }
        let mut ops: Vec<(String, f64)> = by_op.into_iter().filter(|(_, t)| *t >= 1.0).collect();
        ops.sort_by(|a, b| b.1.total_cmp(&a.1));
        println!("by op (sum of node medians {total:.0} µs): {}", ops.iter().map(|(k, t)| format!("{k} {t:.0} µs ({:.0} %)", 100.0 * t / total)).collect::<Vec<_>>().join(", "));
    }
    if !interleave {
        return Ok(());
    }
    // Whole runs, interleaved (rotating who goes first), against the first spec.
    let mut t: Vec<Vec<f64>> = vec![Vec::new(); cases.len()];
    let mut outs: Vec<Vec<f32>> = vec![Vec::new(); cases.len()];
    for round in 0..ROUNDS {
        for k in 0..cases.len() {
            let k = (k + round) % cases.len();
            let (plan, inputs, executor) = &cases[k];
            let _scope = ExecutorScope::enter(executor.clone());
            for _ in 0..PER_ROUND {
                let t0 = Instant::now();
                let o = plan.run(inputs.clone())?;
                t[k].push(t0.elapsed().as_secs_f64() * 1e6);
                outs[k] = o[0].try_as_plain_ram()?.as_slice::<f32>()?.to_vec();
            }
        }
    }
    println!("\ninterleaved, {} runs each\n| plan | median µs | ÷ first | max |Δ| output vs first |\n|---|---|---|---|", ROUNDS * PER_ROUND);
    let base = median(&mut t[0].clone());
    for (k, spec) in specs.iter().enumerate() {
        let d = outs[k].iter().zip(&outs[0]).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        let m = median(&mut t[k]);
        println!("| {spec} | {m:.1} | {:.3} | {d:.1e} |", m / base);
    }
    Ok(())
}
