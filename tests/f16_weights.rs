//! `policy.precision = "f16"`: tract plans with the f32 files' large matrix-vector weights
//! stored as f16 (`ports::model::store_weights_f16`). Frame by frame over the 120 parity frames,
//! through the whole deployed path, the commands stay within the stated bound of f32 (README,
//! "f16 weights"); the backend that cannot make them refuses, naming the file and what to set.

mod common;
use common::*;

use e2enav::core::policy::{HeadMode, Policy, StartupStrategy};
use e2enav::ports::model::{Backend, Engine, Precision};
use e2enav_msgs::wire::BEAMS;

/// The bound f16 weights are shipped with, in robot units (|Δv| m/s, |Δω| rad/s). Measured on
/// these frames: at most 6.3e-6 m/s and 4.9e-5 rad/s (README "f16 weights"); f16 keeps 11
/// significant bits of each weight.
const BOUND: (f32, f32) = (1e-4, 1e-3);

const F16: Engine = Engine { backend: Backend::Tract, precision: Precision::F16 };
const F32: Engine = Engine { backend: Backend::Tract, precision: Precision::F32 };

#[test]
fn f16_weights_stay_within_their_bound_of_f32_over_120_frames() {
    let cnn = |e| -> Box<dyn Policy> { Box::new(e2enav::ports::model::load_cnn_on(&repo().join("models/cnn.json"), e).unwrap()) };
    let CommandDistance { max_v: dv, max_w: dw, differs, .. } = command_distance(cnn(F32), cnn(F16), "models/fixtures/cnn_parity.json");
    eprintln!("cnn f16 vs f32 over the parity frames: max |Δv| {dv:.2e} m/s, max |Δω| {dw:.2e} rad/s");
    assert!(differs, "cnn: f16 weights changed no command (were any weights stored as f16?)");
    assert!(dv <= BOUND.0 && dw <= BOUND.1, "cnn f16: |Δv| {dv}, |Δω| {dw} beyond {BOUND:?}");
    for head in [HeadMode::Full, HeadMode::SplitNative] {
        let lstm = |e| -> Box<dyn Policy> {
            Box::new(e2enav::ports::model::load_cnn_lstm_on(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None, head, e).unwrap())
        };
        let CommandDistance { max_v: dv, max_w: dw, differs, .. } = command_distance(lstm(F32), lstm(F16), "models/fixtures/cnn_lstm_parity.json");
        eprintln!("cnn_lstm ({head:?} head) f16 vs f32 over the parity frames: max |Δv| {dv:.2e} m/s, max |Δω| {dw:.2e} rad/s");
        assert!(differs, "cnn_lstm {head:?}: f16 weights changed no command");
        assert!(dv <= BOUND.0 && dw <= BOUND.1, "cnn_lstm {head:?} f16: |Δv| {dv}, |Δω| {dw} beyond {BOUND:?}");
    }
}

/// f16 weights are tract's: onnxruntime refuses them, naming the metadata file and what to set.
#[test]
fn f16_weights_on_onnxruntime_are_refused_naming_the_file() {
    let e = e2enav::ports::model::load_cnn_on(&repo().join("models/cnn.json"), Engine { backend: Backend::Onnxruntime, precision: Precision::F16 }).err().expect("refused").to_string();
    assert!(e.contains("cnn.json") && e.contains("f16") && e.contains("policy.backend = \"tract\""), "{e}");
}

/// The f16 plan stores only the large matrix-vector weights: the CNN's 5632→512 and 6144-wide
/// layers, the extractor's 5632→256, the split head's per-frame projection.
#[test]
fn f16_weights_are_the_large_matrix_vector_ones() {
    let stored = |file: &str, inputs: &[&[usize]]| e2enav::ports::model::f16_stored_bytes(&repo().join(file), inputs).unwrap();
    let cnn = stored("models/cnn.onnx", &[&[1, BEAMS], &[1, 3]]);
    let extractor = stored("models/cnn_lstm_extractor.onnx", &[&[1, BEAMS], &[1, 3]]);
    // The dense layer after the convolutions: 5632 inputs (22 × 256) times 512 (CNN) or 256 outputs.
    assert!(cnn >= 5632 * 512 * 4 && cnn < 4 * 3_775_554, "cnn: {cnn} bytes stored as f16");
    assert!(extractor >= 5632 * 256 * 4 && extractor < 4 * 1_873_856, "extractor: {extractor} bytes stored as f16");
    let project = stored("models/cnn_lstm_head_project.onnx", &[&[1, 512]]);
    assert_eq!(project, 512 * 2048 * 4, "head_project: the 512 → 2 × 1024 gate projection");
}

/// The runtime and the simulator, real processes over iceoryx2 in lockstep, with f16 weights.
#[test]
fn runtime_drives_closed_loop_episodes_with_f16_weights() {
    let eps = eval2_lockstep_episodes("f16", &["--precision", "f16"]);
    let ok = successes(&eps);
    assert!(ok >= 2, "the f16 CNN-LSTM reaches the goals of these eval2 episodes (f32 does): {ok}/3");
}
