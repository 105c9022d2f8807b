//! tract (what the runtime ships) against onnxruntime on the same ONNX files, same inputs, same
//! machine, one thread each, measured interleaved so that machine noise hits both alike; plus the
//! models' FLOPs (`models/flops.json`, from `models/e2enav_train/flops.py`) against this core's
//! measured FP32 FMA peak. Prints a table of medians, p99s and ratios; then f32 against the int8
//! variants (`policy.precision = "int8"`) per graph and per CNN-LSTM tick, with the weight bytes
//! each run reads.
//!
//! onnxruntime runs through the runtime's own backend (`src/ports/ort_backend.rs`), loaded at run
//! time (ort's `load-dynamic`) from `ORT_DYLIB_PATH` or the pip wheel (`pip install onnxruntime==1.32.0`); without it the bench says so and does nothing.
//! Run: `cargo bench --bench vs_onnxruntime` (about a minute).

use std::path::Path;
use std::time::Instant;

use e2enav::ports::model::{initializer_bytes, load_network, Backend, Engine, ModelMeta, OnnxModel, Precision};
use e2enav::ports::ort_backend::find_onnxruntime;
use e2enav::core::policy::{Network, FEATURES, GATES, SEQ_LEN};
use e2enav_msgs::wire::BEAMS;

const ROUNDS: usize = 40;
const PER_ROUND: usize = 25;

/// One model under test: its tract plan, its onnxruntime session, inputs and shapes.
struct Case {
    name: &'static str,
    file: &'static str,
    tract: OnnxModel,
    ort: Box<dyn Network>,
    inputs: Vec<(&'static str, Vec<usize>, Vec<f32>)>,
    out_len: usize,
}

/// Deterministic inputs in the range the normalised features take (z-scores, −1 for no return).
fn pseudo(n: usize, seed: u32) -> Vec<f32> {
    let mut x = seed.wrapping_mul(2654435761) | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            (x as f32 / u32::MAX as f32) * 3.0 - 1.5
        })
        .collect()
}

impl Case {
    fn run_tract(&self, out: &mut [f32]) {
        let ins: Vec<&[f32]> = self.inputs.iter().map(|(_, _, d)| d.as_slice()).collect();
        self.tract.run(&ins, out).expect("tract run");
    }

    /// onnxruntime through the runtime's own backend (`policy.backend = "onnxruntime"`).
    fn run_ort(&mut self, out: &mut [f32]) {
        let ins: Vec<&[f32]> = self.inputs.iter().map(|(_, _, d)| d.as_slice()).collect();
        self.ort.run(&ins, out).expect("onnxruntime run");
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * q).round() as usize]
}

/// Single-core FP32 FMA peak in GFLOP/s: independent 512-bit (or 256-bit) FMA chains, enough of
/// them to hide the FMA latency on both ports.
fn measured_peak_gflops() -> (f64, &'static str) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        const ACC: usize = 16;
        const ITERS: usize = 20_000_000;
        #[target_feature(enable = "avx512f")]
        unsafe fn fma512() -> f32 {
            let mut acc = [_mm512_set1_ps(0.0); ACC];
            let a = _mm512_set1_ps(0.999_999);
            let b = _mm512_set1_ps(1e-7);
            for _ in 0..ITERS {
                for r in acc.iter_mut() {
                    *r = _mm512_fmadd_ps(*r, a, b);
                }
            }
            acc.iter().map(|r| _mm512_reduce_add_ps(*r)).sum()
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn fma256() -> f32 {
            let mut acc = [_mm256_set1_ps(0.0); ACC];
            let a = _mm256_set1_ps(0.999_999);
            let b = _mm256_set1_ps(1e-7);
            for _ in 0..ITERS {
                for r in acc.iter_mut() {
                    *r = _mm256_fmadd_ps(*r, a, b);
                }
            }
            let mut lanes = [0f32; 8];
            let sum = acc.iter().fold(_mm256_set1_ps(0.0), |s, r| _mm256_add_ps(s, *r));
            _mm256_storeu_ps(lanes.as_mut_ptr(), sum);
            lanes.iter().sum()
        }
        let (lanes, isa, f): (usize, &str, unsafe fn() -> f32) = if is_x86_feature_detected!("avx512f") {
            (16, "AVX-512 FMA", fma512)
        } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            (8, "AVX2 FMA", fma256)
        } else {
            return (f64::NAN, "no FMA");
        };
        let mut best = 0.0f64;
        for _ in 0..3 {
            let t = Instant::now();
            // SAFETY: the CPU feature the function is compiled for was detected just above.
            std::hint::black_box(unsafe { f() });
            let s = t.elapsed().as_secs_f64();
            best = best.max((ITERS * ACC * lanes * 2) as f64 / s / 1e9);
        }
        (best, isa)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        (f64::NAN, "not measured on this architecture")
    }
}

fn main() {
    let Some(lib) = find_onnxruntime() else {
        println!("vs_onnxruntime: onnxruntime not found (set ORT_DYLIB_PATH or `pip install onnxruntime==1.32.0`); nothing measured");
        return;
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let flops: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(root.join("models/flops.json")).expect("models/flops.json")).expect("flops.json");
    let cnn = ModelMeta::load(&root.join("models/cnn.json")).expect("models/cnn.json");
    let lstm = ModelMeta::load(&root.join("models/cnn_lstm.json")).expect("models/cnn_lstm.json");
    let frame = |seed| vec![("lidar", vec![1, BEAMS], pseudo(BEAMS, seed)), ("goal", vec![1, 3], pseudo(3, seed + 1))];
    let mut cases = [
        Case {
            name: "CNN",
            file: "cnn.onnx",
            tract: OnnxModel::load(&cnn, "model", &[("lidar", &[1, BEAMS]), ("goal", &[1, 3])], ("cmd", &[1, 2])).expect("cnn"),
            ort: load_network(&cnn, "model", &[("lidar", &[1, BEAMS]), ("goal", &[1, 3])], ("cmd", &[1, 2]), Backend::Onnxruntime).expect("cnn"),
            inputs: frame(1),
            out_len: 2,
        },
        Case {
            name: "CNN-LSTM extractor",
            file: "cnn_lstm_extractor.onnx",
            tract: OnnxModel::load(&lstm, "extractor", &[("lidar", &[1, BEAMS]), ("goal", &[1, 3])], ("features", &[1, FEATURES])).expect("extractor"),
            ort: load_network(&lstm, "extractor", &[("lidar", &[1, BEAMS]), ("goal", &[1, 3])], ("features", &[1, FEATURES]), Backend::Onnxruntime).expect("extractor"),
            inputs: frame(3),
            out_len: FEATURES,
        },
        Case {
            name: "CNN-LSTM head",
            file: "cnn_lstm_head.onnx",
            tract: OnnxModel::load(&lstm, "head", &[("features", &[1, SEQ_LEN, FEATURES])], ("cmd", &[1, 2])).expect("head"),
            ort: load_network(&lstm, "head", &[("features", &[1, SEQ_LEN, FEATURES])], ("cmd", &[1, 2]), Backend::Onnxruntime).expect("head"),
            inputs: vec![("features", vec![1, SEQ_LEN, FEATURES], pseudo(SEQ_LEN * FEATURES, 5))],
            out_len: 2,
        },
        // The split head (policy.head = "split"): per frame the projection, per tick the recurrence.
        Case {
            name: "CNN-LSTM head_project (per frame)",
            file: "cnn_lstm_head_project.onnx",
            tract: OnnxModel::load(&lstm, "head_project", &[("features", &[1, FEATURES])], ("gates", &[1, 2 * GATES])).expect("head_project"),
            ort: load_network(&lstm, "head_project", &[("features", &[1, FEATURES])], ("gates", &[1, 2 * GATES]), Backend::Onnxruntime).expect("head_project"),
            inputs: vec![("features", vec![1, FEATURES], pseudo(FEATURES, 7))],
            out_len: 2 * GATES,
        },
        Case {
            name: "CNN-LSTM head_recurrent (per tick)",
            file: "cnn_lstm_head_recurrent.onnx",
            tract: OnnxModel::load(&lstm, "head_recurrent", &[("fw_gates", &[1, SEQ_LEN, GATES]), ("bw_gates", &[1, GATES])], ("cmd", &[1, 2])).expect("head_recurrent"),
            ort: load_network(&lstm, "head_recurrent", &[("fw_gates", &[1, SEQ_LEN, GATES]), ("bw_gates", &[1, GATES])], ("cmd", &[1, 2]), Backend::Onnxruntime).expect("head_recurrent"),
            inputs: vec![("fw_gates", vec![1, SEQ_LEN, GATES], pseudo(SEQ_LEN * GATES, 9)), ("bw_gates", vec![1, GATES], pseudo(GATES, 11))],
            out_len: 2,
        },
    ];

    // The recurrent part in Rust (policy.head = "split_native"), timed interleaved with the rest;
    // its weights from the same head_recurrent file.
    let native = e2enav::core::lstm_head::RecurrentHead::new(e2enav::ports::model::load_recurrent_weights(&lstm).expect("head_recurrent weights")).expect("recurrent head");
    let recurrent_case = cases.iter().position(|c| c.file == "cnn_lstm_head_recurrent.onnx").expect("the head_recurrent case");
    let run_native = |c: &Case, out: &mut [f32]| native.run(&[&c.inputs[0].2, &c.inputs[1].2], out).expect("native recurrence");
    let native_agree = {
        let (mut a, mut b) = (vec![0f32; 2], vec![0f32; 2]);
        cases[recurrent_case].run_tract(&mut a);
        run_native(&cases[recurrent_case], &mut b);
        a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max)
    };
    let mut native_times = Vec::new();

    // Same answer first: both engines must agree before their speed means anything.
    let mut agree = Vec::new();
    for c in cases.iter_mut() {
        let (mut a, mut b) = (vec![0f32; c.out_len], vec![0f32; c.out_len]);
        c.run_tract(&mut a);
        c.run_ort(&mut b);
        agree.push(a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max));
    }

    let mut times: Vec<[Vec<f64>; 2]> = cases.iter().map(|_| [Vec::new(), Vec::new()]).collect();
    let mut out = vec![0f32; 2 * GATES];
    for _ in 0..PER_ROUND {
        for c in cases.iter_mut() {
            c.run_tract(&mut out[..c.out_len]);
            c.run_ort(&mut out[..c.out_len]);
        }
    }
    for round in 0..ROUNDS {
        for (c, t) in cases.iter_mut().zip(times.iter_mut()) {
            // Alternate which engine goes first so neither always inherits the other's cache.
            for engine in [round % 2, 1 - round % 2] {
                for _ in 0..PER_ROUND {
                    let s = Instant::now();
                    if engine == 0 {
                        c.run_tract(&mut out[..c.out_len]);
                    } else {
                        c.run_ort(&mut out[..c.out_len]);
                    }
                    t[engine].push(s.elapsed().as_secs_f64() * 1e3);
                }
            }
            if c.file == "cnn_lstm_head_recurrent.onnx" {
                for _ in 0..PER_ROUND {
                    let s = Instant::now();
                    run_native(c, &mut out[..2]);
                    native_times.push(s.elapsed().as_secs_f64() * 1e3);
                }
            }
        }
    }
    let (peak, isa) = measured_peak_gflops();

    println!("\ntract 0.23 vs onnxruntime ({}), one thread each, {} interleaved runs per engine and model", lib.display(), ROUNDS * PER_ROUND);
    println!("single-core FP32 peak, measured ({isa}): {peak:.1} GFLOP/s\n");
    println!("| model | MFLOP | weights read (MiB) | tract median / p99 (ms) | onnxruntime median / p99 (ms) | tract ÷ ort (median) | tract GFLOP/s (% peak) | ort GFLOP/s (% peak) | max |Δ| output |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut medians = Vec::new();
    for ((c, t), d) in cases.iter().zip(times.iter_mut()).zip(&agree) {
        let fl = flops[c.file]["flops"].as_f64().unwrap_or(f64::NAN);
        let wb = flops[c.file]["weight_bytes"].as_f64().unwrap_or(f64::NAN) / (1u64 << 20) as f64;
        let mut st = [(0.0, 0.0); 2];
        for (k, v) in t.iter_mut().enumerate() {
            v.sort_by(f64::total_cmp);
            st[k] = (percentile(v, 0.5), percentile(v, 0.99));
        }
        medians.push((st[0].0, st[1].0));
        let gf = |ms: f64| fl / (ms * 1e-3) / 1e9;
        println!(
            "| {} | {:.1} | {:.1} | {:.3} / {:.3} | {:.3} / {:.3} | {:.2} | {:.1} ({:.1} %) | {:.1} ({:.1} %) | {:.1e} |",
            c.name,
            fl / 1e6,
            wb,
            st[0].0,
            st[0].1,
            st[1].0,
            st[1].1,
            st[0].0 / st[1].0,
            gf(st[0].0),
            100.0 * gf(st[0].0) / peak,
            gf(st[1].0),
            100.0 * gf(st[1].0) / peak,
            d
        );
    }
    native_times.sort_by(f64::total_cmp);
    let (nm, np) = (percentile(&native_times, 0.5), percentile(&native_times, 0.99));
    let rfl = flops["cnn_lstm_head_recurrent.onnx"]["flops"].as_f64().unwrap_or(f64::NAN);
    let rgf = rfl / (nm * 1e-3) / 1e9;
    println!(
        "| CNN-LSTM head_recurrent in Rust (nalgebra; median / p99 in the tract column, ratio = Rust ÷ onnxruntime; Rust ÷ tract {:.2}) | {:.1} | | {nm:.3} / {np:.3} | {:.3} / {:.3} | {:.2} | {rgf:.1} ({:.1} %) | | {native_agree:.1e} vs tract |",
        nm / medians[recurrent_case].0,
        rfl / 1e6,
        medians[recurrent_case].1,
        medians[recurrent_case].1,
        nm / medians[recurrent_case].1,
        100.0 * rgf / peak
    );
    // The CNN-LSTM's per-tick model time: one extractor run plus the head, either one graph
    // (case 2) or split (cases 3 + 4: the newest frame's projection and the recurrence).
    for (label, parts) in [("extractor + head", &[1usize, 2][..]), ("extractor + head_project + head_recurrent", &[1, 3, 4][..])] {
        let (tt, to): (f64, f64) = parts.iter().fold((0.0, 0.0), |(a, b), &k| (a + medians[k].0, b + medians[k].1));
        let fl: f64 = parts.iter().filter_map(|&k| flops[cases[k].file]["flops"].as_f64()).sum();
        let wb: f64 = parts.iter().filter_map(|&k| flops[cases[k].file]["weight_bytes"].as_f64()).sum::<f64>() / (1u64 << 20) as f64;
        println!("| CNN-LSTM per tick ({label}) | {:.1} | {wb:.1} | {tt:.3} | {to:.3} | {:.2} | | | |", fl / 1e6, tt / to);
    }
    // split_native: the extractor and head_project on each engine, the recurrence in Rust.
    let (tt, to) = (medians[1].0 + medians[3].0 + nm, medians[1].1 + medians[3].1 + nm);
    println!("| CNN-LSTM per tick (extractor + head_project + Rust recurrence) | | | {tt:.3} | {to:.3} | {:.2} | | | |", tt / to);
    precision_table(root, &flops, peak, &frame);
}

/// One graph on one engine and precision, timed in [`precision_table`].
struct Variant {
    label: String,
    net: Box<dyn Network>,
    bytes: usize,
}

/// f32 against the int8 variants (`variants.int8`, `policy.precision = "int8"`): per graph,
/// tract f32, onnxruntime f32, onnxruntime int8, and tract on the int8 file where tract loads it
/// (the static-QDQ graphs; not the head's DynamicQuantizeLSTM), interleaved; then the CNN-LSTM
/// tick (extractor + head) per engine. MACs are the f32 graph's (quantisation keeps the work).
fn precision_table(root: &Path, flops: &serde_json::Value, peak: f64, frame: &dyn Fn(u32) -> Vec<(&'static str, Vec<usize>, Vec<f32>)>) {
    let int8 = Engine { backend: Backend::Onnxruntime, precision: Precision::Int8 };
    let graphs: [(&str, &str, &str, Vec<(&str, Vec<usize>, Vec<f32>)>, (&str, Vec<usize>)); 3] = [
        ("CNN", "cnn.json", "model", frame(1), ("cmd", vec![1, 2])),
        // The shipped CNN-LSTM (its int8 variant since stop 42; DAgger iteration 4's has the same graphs).
        ("CNN-LSTM extractor", "cnn_lstm.json", "extractor", frame(3), ("features", vec![1, FEATURES])),
        ("CNN-LSTM head", "cnn_lstm.json", "head", vec![("features", vec![1, SEQ_LEN, FEATURES], pseudo(SEQ_LEN * FEATURES, 5))], ("cmd", vec![1, 2])),
    ];
    println!("\nf32 vs int8 (models' `variants.int8`, policy.precision = \"int8\"; CNN-LSTM: models/cnn_lstm.json) and tract with f16 weights (policy.precision = \"f16\"), one thread, {} interleaved runs each", ROUNDS * PER_ROUND);
    if !e2enav::ports::model::cpu_has_int8_dot_product() {
        println!("(this CPU has no VNNI: the runtime refuses the int8 variants here, and the last column shows why — measured for speed only)");
    }
    println!("| graph | engine, precision | MMAC | weights read (MiB) | median / p99 (ms) | ÷ tract f32 | GMAC/s (% of FP32 FMA peak) | max |Δ| vs tract f32 |");
    println!("|---|---|---|---|---|---|---|---|");
    let mut tick = [0.0f64; 4];
    for (gi, (name, meta_file, role, inputs, (out_name, out_shape))) in graphs.iter().enumerate() {
        let f32_meta = ModelMeta::load(&root.join("models").join(meta_file)).expect("metadata");
        let q_meta = ModelMeta::load_as(&root.join("models").join(meta_file), int8).expect("int8 variant");
        let in_specs: Vec<(&str, &[usize])> = inputs.iter().map(|(n, s, _)| (*n, s.as_slice())).collect();
        let out_spec = (*out_name, out_shape.as_slice());
        let load = |m: &ModelMeta, b| load_network(m, role, &in_specs, out_spec, b);
        let mut vs = vec![
            Variant { label: "tract, f32".into(), net: load(&f32_meta, Backend::Tract).expect("tract f32"), bytes: initializer_bytes(&f32_meta.onnx_path(role)).unwrap() },
            Variant { label: "onnxruntime, f32".into(), net: load(&f32_meta, Backend::Onnxruntime).expect("ort f32"), bytes: initializer_bytes(&f32_meta.onnx_path(role)).unwrap() },
            Variant { label: "onnxruntime, int8".into(), net: load(&q_meta, Backend::Onnxruntime).expect("ort int8"), bytes: initializer_bytes(&q_meta.onnx_path(role)).unwrap() },
        ];
        // tract with the f32 file's matrix-vector weights stored as f16 (`policy.precision = "f16"`).
        let f16_meta = ModelMeta::load_as(&root.join("models").join(meta_file), Engine { backend: Backend::Tract, precision: Precision::F16 }).expect("f16");
        let saved = e2enav::ports::model::f16_stored_bytes(&f16_meta.onnx_path(role), &in_specs.iter().map(|(_, s)| *s).collect::<Vec<_>>()).expect("f16 bytes");
        vs.push(Variant { label: "tract, f16 weights".into(), net: load(&f16_meta, Backend::Tract).expect("tract f16"), bytes: initializer_bytes(&f16_meta.onnx_path(role)).unwrap() - saved / 2 });
        // tract on the int8 file (outside the variant's declared backends: measured, not shipped).
        match OnnxModel::load(&q_meta, role, &in_specs, out_spec) {
            Ok(m) => vs.push(Variant { label: "tract, int8 (not a shipped combination)".into(), net: Box::new(m), bytes: initializer_bytes(&q_meta.onnx_path(role)).unwrap() }),
            Err(e) => println!("| {name} | tract, int8: does not load ({}) | | | | | | |", e.to_string().chars().take(90).collect::<String>().replace('|', "/")),
        }
        let ins: Vec<&[f32]> = inputs.iter().map(|(_, _, d)| d.as_slice()).collect();
        let n_out: usize = out_shape.iter().product();
        let outs: Vec<Vec<f32>> = vs.iter().map(|v| {
            let mut o = vec![0f32; n_out];
            v.net.run(&ins, &mut o).expect("run");
            o
        }).collect();
        let mut times: Vec<Vec<f64>> = vs.iter().map(|_| Vec::new()).collect();
        let mut out = vec![0f32; n_out];
        for _ in 0..PER_ROUND {
            for v in &vs {
                v.net.run(&ins, &mut out).unwrap();
            }
        }
        for round in 0..ROUNDS {
            for k in 0..vs.len() {
                let k = (k + round) % vs.len(); // rotate who goes first
                for _ in 0..PER_ROUND {
                    let s = Instant::now();
                    vs[k].net.run(&ins, &mut out).unwrap();
                    times[k].push(s.elapsed().as_secs_f64() * 1e3);
                }
            }
        }
        let file = f32_meta.onnx[*role].file.as_str();
        let macs = flops[file]["flops"].as_f64().unwrap_or(f64::NAN) / 2.0;
        let mut base = f64::NAN;
        for (k, (v, t)) in vs.iter().zip(times.iter_mut()).enumerate() {
            t.sort_by(f64::total_cmp);
            let (med, p99) = (percentile(t, 0.5), percentile(t, 0.99));
            if k == 0 {
                base = med;
            }
            if gi > 0 && k < 4 {
                tick[k] += med;
            }
            let gmacs = macs / (med * 1e-3) / 1e9;
            let d = outs[k].iter().zip(&outs[0]).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
            println!("| {name} | {} | {:.1} | {:.2} | {med:.3} / {p99:.3} | {:.2} | {gmacs:.1} ({:.1} %) | {d:.1e} |", v.label, macs / 1e6, v.bytes as f64 / (1u64 << 20) as f64, med / base, 100.0 * 2.0 * gmacs / peak);
        }
    }
    println!("| CNN-LSTM per tick (extractor + head, medians) | tract f32 {:.3} · onnxruntime f32 {:.3} · onnxruntime int8 {:.3} · tract f16 weights {:.3} ms | | | | int8 ÷ tract f32 {:.2}, tract f16 ÷ f32 {:.2} | | |", tick[0], tick[1], tick[2], tick[3], tick[2] / tick[0], tick[3] / tick[0]);
}
