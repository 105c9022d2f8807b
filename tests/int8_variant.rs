//! The int8 variants (`policy.precision = "int8"`, made by `python -m e2enav_train.quantize`)
//! run on onnxruntime and stay within their stated bound of the f32 models, frame by frame over
//! the 120 parity frames, through the whole deployed path; and the runtime drives closed-loop
//! episodes with them. Needs onnxruntime's shared library, as `backend_onnxruntime.rs`.
#![cfg(feature = "onnxruntime")]

mod common;
use common::*;

use e2enav::core::policy::{Policy, StartupStrategy, HeadMode};
use e2enav::ports::model::{Backend, Engine, Precision};

/// The bounds this variant is shipped with (README "int8 variants"), in robot units: the CNN-LSTM
/// int8 path moved v by at most 0.0015 m/s and ω by 0.026 rad/s on 600 eval1 frames (the CNN: 0.008
/// and 0.17); the bounds leave room for other frames.
const LSTM_BOUND: (f32, f32) = (0.01, 0.06);
const CNN_BOUND: (f32, f32) = (0.03, 0.30);

/// The CNN-LSTMs with int8 variants: the shipped one (DAgger iteration 2, its variant made and
/// accepted at stop 42) and iteration 4's (the first validated; README "int8 variants").
const INT8_CNN_LSTMS: [&str; 2] = ["models/cnn_lstm.json", "models/cnn_lstm_dagger4.json"];

const INT8: Engine = Engine { backend: Backend::Onnxruntime, precision: Precision::Int8 };
const F32: Engine = Engine { backend: Backend::Onnxruntime, precision: Precision::F32 };

/// On a CPU without VNNI the int8 variants are refused, naming the file, the missing
/// instructions and what to set (their outputs there were measured outside the bound).
#[test]
fn int8_variants_are_refused_on_cpus_they_were_not_validated_on() {
    let e = e2enav::ports::model::load_cnn_on(&repo().join("models/cnn.json"), INT8).err();
    match e2enav::ports::model::cpu_has_int8_dot_product() {
        true => assert!(e.is_none(), "refused on a VNNI CPU: {e:?}"),
        false => {
            let e = e.expect("refused without VNNI").to_string();
            assert!(e.contains("cnn.json") && e.contains("VNNI") && e.contains("policy.precision = \"f32\""), "{e}");
        }
    }
}

#[test]
fn int8_variants_stay_within_their_bound_of_f32_over_120_frames() {
    assert!(e2enav::ports::ort_backend::find_onnxruntime().is_some(), "onnxruntime's shared library not found: `pip install onnxruntime==1.32.0` or set ORT_DYLIB_PATH");
    if !e2enav::ports::model::cpu_has_int8_dot_product() {
        // Refused here (the test above); the bound holds where the variants load.
        return;
    }
    for model in INT8_CNN_LSTMS {
        let lstm = |e| -> Box<dyn Policy> { Box::new(e2enav::ports::model::load_cnn_lstm_on(&repo().join(model), StartupStrategy::RepeatFirst, None, HeadMode::Full, e).unwrap()) };
        let CommandDistance { max_v: dv, max_w: dw, mean_w, .. } = command_distance(lstm(F32), lstm(INT8), "models/fixtures/cnn_lstm_parity.json");
        eprintln!("{model} int8 vs f32 over 120 frames: max |Δv| {dv:.2e} m/s, max |Δω| {dw:.2e} rad/s, mean |Δω| {mean_w:.2e}");
        assert!(dv <= LSTM_BOUND.0 && dw <= LSTM_BOUND.1, "{model} int8: |Δv| {dv}, |Δω| {dw} beyond {LSTM_BOUND:?}");
        // Not equal to f32 either: the int8 graphs really ran.
        assert!(mean_w > 1e-5, "{model} int8 commands equal f32's (mean |Δω| {mean_w}): was the variant loaded?");
    }

    let cnn = |e| -> Box<dyn Policy> { Box::new(e2enav::ports::model::load_cnn_on(&repo().join("models/cnn.json"), e).unwrap()) };
    let CommandDistance { max_v: dv, max_w: dw, mean_w, .. } = command_distance(cnn(F32), cnn(INT8), "models/fixtures/cnn_parity.json");
    eprintln!("cnn int8 vs f32 over 120 frames: max |Δv| {dv:.2e} m/s, max |Δω| {dw:.2e} rad/s, mean |Δω| {mean_w:.2e}");
    assert!(dv <= CNN_BOUND.0 && dw <= CNN_BOUND.1, "cnn int8: |Δv| {dv}, |Δω| {dw} beyond {CNN_BOUND:?}");
    assert!(mean_w > 1e-5, "int8 commands equal f32's (mean |Δω| {mean_w})");
}

#[test]
fn runtime_drives_closed_loop_episodes_with_the_int8_variant() {
    if !e2enav::ports::model::cpu_has_int8_dot_product() {
        return; // refused on this CPU: int8_variants_are_refused_on_cpus_they_were_not_validated_on
    }
    // The shipped config's CNN-LSTM (iteration 2) and its start-up CNN, both on their int8 variants.
    let eps = eval2_lockstep_episodes("int8", &["--backend", "onnxruntime", "--precision", "int8"]);
    let ok = successes(&eps);
    assert!(ok >= 2, "the int8 CNN-LSTM reaches the goals of these eval2 episodes (tract f32 does): {ok}/3");
}
