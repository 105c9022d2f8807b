//! Why a tick is slower in the real loop than in the back-to-back bench: the CNN-LSTM step
//! measured after 200 ms of idle (the 5 Hz gap) with and without the remedies the runtime
//! offers (prewarm run, CPU pinning + SCHED_FIFO), and per engine and precision (tract f32 and f16
//! weights, onnxruntime f32 and int8: does the penalty follow the work or the weight bytes?). Prints
//! tables of medians and tails.
//! Run: `cargo bench --bench idle_gap` (about 90 s; FIFO rows need root or CAP_SYS_NICE).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use e2enav::core::policy::{CnnLstmPolicy, HeadMode, Policy, StartupStrategy, FEATURES, SEQ_LEN};
use e2enav::ports::realtime::{self, RealtimeSettings};
use e2enav_msgs::wire::BEAMS;

const PERIOD: Duration = Duration::from_millis(200);

fn scan() -> [f32; BEAMS] {
    std::array::from_fn(|i| if i % 9 == 0 { f32::INFINITY } else { 0.4 + ((i as f32) * 0.05).sin().abs() * 3.0 })
}

#[derive(Clone, Copy)]
enum Gap {
    None,
    Sleep,
    /// Sleep this long instead of the full period (how fast does the penalty appear?).
    Short(Duration),
    /// Sleep, then a state-free warm run this long before the real step.
    Prewarm(Duration),
    /// Sleep, then busy-wait this long before the real step.
    Spin(Duration),
    /// Sleep, then one real step that is not timed, then the timed one.
    Second,
}

fn run(p: &mut CnnLstmPolicy, gap: Gap, n: usize) -> Vec<f64> {
    let s = scan();
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let goal = [1.5, -0.5 + 0.001 * k as f64, 0.7];
        match gap {
            Gap::None => {}
            Gap::Sleep => std::thread::sleep(PERIOD),
            Gap::Short(d) => std::thread::sleep(d),
            Gap::Prewarm(lead) => {
                // As the runtime does it: the warm run starts `lead` before the frame is due.
                let due = Instant::now() + PERIOD;
                std::thread::sleep(PERIOD - lead);
                p.warm().unwrap();
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
            }
            Gap::Second => {
                std::thread::sleep(PERIOD);
                p.prepare(&s, goal);
                std::hint::black_box(p.infer().unwrap());
            }
            Gap::Spin(lead) => {
                std::thread::sleep(PERIOD - lead);
                let t = Instant::now();
                while t.elapsed() < lead {
                    std::hint::spin_loop();
                }
            }
        }
        let t = Instant::now();
        p.prepare(&s, goal);
        std::hint::black_box(p.infer().unwrap());
        out.push(t.elapsed().as_secs_f64() * 1e6);
    }
    out.sort_by(f64::total_cmp);
    out
}

/// `run` on each policy in turn, one sample at a time, so machine noise hits them alike.
fn interleaved(ps: &mut [&mut CnnLstmPolicy], gap: Gap, n: usize) -> Vec<Vec<f64>> {
    let mut out = vec![Vec::with_capacity(n); ps.len()];
    for _ in 0..n {
        for (p, o) in ps.iter_mut().zip(out.iter_mut()) {
            o.extend(run(p, gap, 1));
        }
    }
    for o in out.iter_mut() {
        o.sort_by(f64::total_cmp);
    }
    out
}

fn q(v: &[f64], p: f64) -> f64 {
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut p = e2enav::ports::model::load_cnn_lstm(&repo.join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None).unwrap();
    let n: usize = std::env::var("IDLE_GAP_SAMPLES").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
    for _ in 0..20 {
        run(&mut p, Gap::None, 1);
    }
    let mut rows: Vec<(String, Vec<f64>)> = Vec::new();
    // The head as one graph against the split head (each frame projected once), interleaved.
    let mut split = e2enav::ports::model::load_cnn_lstm_with(&repo.join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None, HeadMode::Split, e2enav::ports::model::Backend::Tract).unwrap();
    for _ in 0..20 {
        run(&mut split, Gap::None, 1);
    }
    let mut head_rows = Vec::new();
    for (name, gap, samples) in [("back to back", Gap::None, 500), ("after 200 ms sleep", Gap::Sleep, n)] {
        let v = interleaved(&mut [&mut p, &mut split], gap, samples);
        head_rows.push((format!("{name}, full head"), v[0].clone()));
        head_rows.push((format!("{name}, split head"), v[1].clone()));
    }
    let engine_rows = engines(&repo, n);
    let cases = [
        ("back to back", Gap::None),
        ("after 0.1 ms sleep", Gap::Short(Duration::from_micros(100))),
        ("after 1 ms sleep", Gap::Short(Duration::from_millis(1))),
        ("after 10 ms sleep", Gap::Short(Duration::from_millis(10))),
        ("after 50 ms sleep", Gap::Short(Duration::from_millis(50))),
        ("after 200 ms sleep", Gap::Sleep),
        ("sleep + spin last 5 ms", Gap::Spin(Duration::from_millis(5))),
        ("sleep + spin last 30 ms", Gap::Spin(Duration::from_millis(30))),
        ("sleep + prewarm 10 ms before", Gap::Prewarm(Duration::from_millis(10))),
        ("sleep + prewarm 4 ms before", Gap::Prewarm(Duration::from_millis(4))),
        ("second step after a 200 ms sleep", Gap::Second),
    ];
    for (name, gap) in cases {
        rows.push((format!("{name}, default sched"), run(&mut p, gap, if matches!(gap, Gap::None) { 500 } else { n })));
    }
    let layouts = [
        ("cpu 0 + FIFO 50 + mlockall", RealtimeSettings { cpu: Some(0), fifo_priority: Some(50), lock_memory: true, cpu_dma_latency_us: None }),
        ("+ cpu_dma_latency 0", RealtimeSettings { cpu: Some(0), fifo_priority: Some(50), lock_memory: true, cpu_dma_latency_us: Some(0) }),
    ];
    for (label, rt) in layouts {
        match realtime::apply(&rt) {
            Ok(_guard) => {
                for (name, gap) in cases {
                    rows.push((format!("{name}, {label}"), run(&mut p, gap, if matches!(gap, Gap::None) { 500 } else { n })));
                }
            }
            Err(e) => eprintln!("rows for {label} skipped: {e}"),
        }
    }
    println!("\nCNN-LSTM ring step by head mode (interleaved), µs, default sched");
    println!("| condition | median | p90 | p99 | max | median / full head back-to-back |");
    println!("|---|---|---|---|---|---|");
    let head_base = q(&head_rows[0].1, 0.5);
    for (name, v) in &head_rows {
        println!("| {name} | {:.0} | {:.0} | {:.0} | {:.0} | {:.2} |", q(v, 0.5), q(v, 0.9), q(v, 0.99), v[v.len() - 1], q(v, 0.5) / head_base);
    }
    if !engine_rows.is_empty() {
        // Does the after-idle penalty follow the work or the bytes? tract f32 and onnxruntime f32
        // read the same weight bytes and differ in work time; int8 reads 3.6× fewer bytes.
        println!("\nCNN-LSTM ring step by engine and precision (models/cnn_lstm.json, full head, interleaved), µs, default sched");
        println!("| engine, precision | weights read per tick (MiB) | back to back median | after 200 ms median | p99 | after ÷ back to back | after − back to back |");
        println!("|---|---|---|---|---|---|---|");
        for (name, mib, warm, idle) in &engine_rows {
            let (w, i) = (q(warm, 0.5), q(idle, 0.5));
            println!("| {name} | {mib:.1} | {w:.0} | {i:.0} | {:.0} | {:.2} | {:.0} |", q(idle, 0.99), i / w, i - w);
        }
    }
    let base = q(&rows[0].1, 0.5);
    println!("\nCNN-LSTM ring step (extractor + head), µs, {n} samples per idle row");
    println!("| condition | median | p90 | p99 | max | median / back-to-back |");
    println!("|---|---|---|---|---|---|");
    for (name, v) in &rows {
        println!("| {name} | {:.0} | {:.0} | {:.0} | {:.0} | {:.2} |", q(v, 0.5), q(v, 0.9), q(v, 0.99), v[v.len() - 1], q(v, 0.5) / base);
    }
}

/// tract f32, onnxruntime f32 and onnxruntime int8 (the models' `variants.int8`), each back to
/// back and after 200 ms idle, interleaved: (label, MiB of weights per tick, warm, after idle).
#[cfg(feature = "onnxruntime")]
fn engines(repo: &std::path::Path, n: usize) -> Vec<(String, f64, Vec<f64>, Vec<f64>)> {
    use e2enav::ports::model::{Backend, Engine, Precision};
    if e2enav::ports::ort_backend::find_onnxruntime().is_none() {
        eprintln!("engine rows skipped: onnxruntime not found (ORT_DYLIB_PATH or `pip install onnxruntime==1.32.0`)");
        return Vec::new();
    }
    // The shipped CNN-LSTM (DAgger iteration 2; its int8 variant since stop 42).
    let meta = repo.join("models/cnn_lstm.json");
    let engines = [
        ("tract, f32", Engine::f32(Backend::Tract)),
        ("onnxruntime, f32", Engine::f32(Backend::Onnxruntime)),
        ("onnxruntime, int8", Engine { backend: Backend::Onnxruntime, precision: Precision::Int8 }),
        ("tract, f16 weights", Engine { backend: Backend::Tract, precision: Precision::F16 }),
    ];
    // The int8 variants are refused on a CPU without VNNI (their outputs there are outside the bound).
    let vnni = e2enav::ports::model::cpu_has_int8_dot_product();
    if !vnni {
        println!("(this CPU has no VNNI: the int8 variant is refused, so its row is left out)");
    }
    let engines: Vec<_> = engines.into_iter().filter(|(_, e)| vnni || e.precision != Precision::Int8).collect();
    let mut ps: Vec<CnnLstmPolicy> = engines.iter().map(|(_, e)| e2enav::ports::model::load_cnn_lstm_on(&meta, StartupStrategy::RepeatFirst, None, HeadMode::Full, *e).unwrap()).collect();
    let bytes: Vec<f64> = engines.iter().map(|(_, e)| {
        let m = e2enav::ports::model::ModelMeta::load_as(&meta, *e).unwrap();
        // f16 weights: the f32 file's bytes less half of what the f16 plan stores as f16.
        let f16_inputs = |r: &str| -> Vec<&[usize]> { if r == "extractor" { vec![&[1, BEAMS], &[1, 3]] } else { vec![&[1, SEQ_LEN, FEATURES]] } };
        ["extractor", "head"].iter().map(|r| {
            let file = m.onnx_path(r);
            let saved = if e.precision == Precision::F16 { e2enav::ports::model::f16_stored_bytes(&file, &f16_inputs(r)).unwrap() / 2 } else { 0 };
            (e2enav::ports::model::initializer_bytes(&file).unwrap() - saved) as f64
        }).sum::<f64>() / (1u64 << 20) as f64
    }).collect();
    for p in ps.iter_mut() {
        for _ in 0..20 {
            run(p, Gap::None, 1);
        }
    }
    let mut refs: Vec<&mut CnnLstmPolicy> = ps.iter_mut().collect();
    let warm = interleaved(&mut refs, Gap::None, 500);
    let idle = interleaved(&mut refs, Gap::Sleep, n);
    let pre = interleaved(&mut refs, Gap::Prewarm(Duration::from_millis(4)), n);
    let mut rows: Vec<(String, f64, Vec<f64>, Vec<f64>)> = engines.iter().zip(bytes.iter()).zip(warm.iter().zip(idle)).map(|(((name, _), b), (w, i))| (name.to_string(), *b, w.clone(), i)).collect();
    rows.extend(engines.iter().zip(bytes).zip(warm.into_iter().zip(pre)).map(|(((name, _), b), (w, i))| (format!("{name}, warm-up run 4 ms before"), b, w, i)));
    rows
}

#[cfg(not(feature = "onnxruntime"))]
fn engines(_: &std::path::Path, _: usize) -> Vec<(String, f64, Vec<f64>, Vec<f64>)> {
    eprintln!("engine rows skipped: built without the onnxruntime feature");
    Vec::new()
}
