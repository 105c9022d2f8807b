//! Bad model files and metadata: each gets an error naming the file, the field and what was
//! expected; nothing panics. (Config and world files: unit tests beside their parsers.)

mod common;
use common::*;

use std::path::{Path, PathBuf};

use e2enav::core::policy::StartupStrategy;

/// The shipped CNN copied into a scratch dir, with `edit` applied to its metadata and, if given,
/// other bytes for its ONNX file.
fn scratch(tag: &str, edit: impl Fn(&mut serde_json::Value), onnx: Option<&[u8]>) -> PathBuf {
    let replace: Vec<(&str, &[u8])> = onnx.map(|b| ("cnn.onnx", b)).into_iter().collect();
    model_copy(&format!("badfiles_{tag}"), "cnn.json", "cnn.json", &["cnn.onnx"], edit, &replace)
}

fn sha(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

fn err(p: &Path) -> String {
    e2enav::ports::model::load_cnn(p).err().expect("must be refused").to_string()
}

#[test]
fn model_file_faults_are_named() {
    // Missing metadata.
    let e = err(Path::new("/nonexistent/cnn.json"));
    assert!(e.contains("/nonexistent/cnn.json"), "{e}");
    // Missing ONNX.
    let p = scratch("missing", |m| m["onnx"]["model"]["file"] = "gone.onnx".into(), None);
    let e = err(&p);
    assert!(e.contains("gone.onnx") && e.contains("cannot read"), "{e}");
    // Truncated ONNX: the checksum no longer matches the metadata.
    let full = std::fs::read(repo().join("models/cnn.onnx")).unwrap();
    let p = scratch("truncated", |_| {}, Some(&full[..full.len() / 3]));
    let e = err(&p);
    assert!(e.contains("sha256") && e.contains("cnn.onnx"), "{e}");
    // Truncated or garbage ONNX whose checksum was updated: tract refuses to parse it.
    for (tag, bytes) in [("trunc2", full[..full.len() / 3].to_vec()), ("garbage", b"this is not a protobuf at all".repeat(100))] {
        let h = sha(&bytes);
        let p = scratch(tag, |m| m["onnx"]["model"]["sha256"] = h.clone().into(), Some(&bytes));
        let e = err(&p);
        assert!(e.contains("cannot be loaded") && e.contains("cnn.onnx"), "{tag}: {e}");
    }
    // A graph that parses but is malformed: one byte of the CNN's header set to 3 corrupts an
    // Unsqueeze's axes, and tract 0.23 panics in shape inference (found by tests/fuzz_onnx.rs).
    // The loader turns the panic into a named error.
    let mut bad = full.clone();
    bad[96] = 3;
    let h = sha(&bad);
    let p = scratch("unsqueeze", |m| m["onnx"]["model"]["sha256"] = h.clone().into(), Some(&bad));
    let e = err(&p);
    assert!(e.contains("cnn.onnx") && e.contains("malformed graph"), "{e}");
    // A real ONNX with other input names and shapes (the CNN-LSTM head) under CNN metadata.
    let head = std::fs::read(repo().join("models/cnn_lstm_head.onnx")).unwrap();
    let h = sha(&head);
    let p = scratch("wrongnames", |m| m["onnx"]["model"]["sha256"] = h.clone().into(), Some(&head));
    let e = err(&p);
    assert!(e.contains("input names") && e.contains("lidar") && e.contains("features"), "{e}");
    // Metadata that disagrees with what the runtime feeds.
    let p = scratch("shape", |m| m["onnx"]["model"]["inputs"][0]["shape"] = serde_json::json!([1, 720]), None);
    let e = err(&p);
    assert!(e.contains("onnx.model.inputs") && e.contains("720"), "{e}");
    // Inconsistent metadata.
    let p = scratch("std", |m| m["normalization"]["lidar_std"] = 0.0.into(), None);
    assert!(err(&p).contains("normalization"));
    let p = scratch("beams", |m| m["lidar"]["beams"] = 720.into(), None);
    assert!(err(&p).contains("lidar.beams"));
    let p = scratch("format", |m| m["format"] = "other/9".into(), None);
    assert!(err(&p).contains("format"));
    let p = scratch("nofield", |m| m.as_object_mut().unwrap().remove("normalization").map(|_| ()).unwrap(), None);
    let e = err(&p);
    assert!(e.contains("normalization") && e.contains("cnn.json"), "{e}");
    let p = scratch("kind", |m| m["kind"] = "cnn_lstm".into(), None);
    assert!(err(&p).contains("kind") || err(&p).contains("onnx.extractor"));
}

#[test]
fn cnn_lstm_needs_its_cnn_for_fallback() {
    let e = e2enav::ports::model::load_cnn_lstm(&repo().join("models/cnn_lstm.json"), StartupStrategy::CnnFallback, None).err().unwrap().to_string();
    assert!(e.contains("cnn_fallback"), "{e}");
}

#[test]
fn an_untrained_export_is_refused_unless_allowed() {
    let p = scratch("untrained", |m| m["trained"] = false.into(), None);
    let mut cfg = e2enav::ports::config::Config::load(&repo().join("config/runtime.toml")).unwrap();
    cfg.policy = e2enav::ports::config::PolicyKind::Cnn;
    cfg.cnn_model = p.clone();
    let e = e2enav::runtime::load_policy(&cfg).err().expect("refused").to_string();
    assert!(e.contains("\"trained\": false") && e.contains(&p.display().to_string()) && e.contains("--allow-untrained"), "{e}");
    // The CNN-LSTM's start-up fallback is a model too.
    let mut lstm = cfg.clone();
    lstm.policy = e2enav::ports::config::PolicyKind::CnnLstm;
    let e = e2enav::runtime::load_policy(&lstm).err().expect("refused").to_string();
    assert!(e.contains(&p.display().to_string()), "{e}");
    cfg.allow_untrained = true;
    assert!(e2enav::runtime::load_policy(&cfg).is_ok());
    // And the binary says so and exits non-zero.
    let dir = p.parent().unwrap();
    let toml = std::fs::read_to_string(repo().join("config/runtime.toml")).unwrap().replace("kind = \"cnn_lstm\"", "kind = \"cnn\"").replace("\"../models/cnn.json\"", &format!("{:?}", p.display().to_string()));
    std::fs::write(dir.join("runtime.toml"), toml).unwrap();
    let out = std::process::Command::new(workspace_bin("e2enav")).args(["run", "--config"]).arg(dir.join("runtime.toml")).args(["--namespace", &unique_namespace("untrained")]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("refusing to drive"), "{err}");
}

#[test]
fn split_head_without_its_graphs_is_refused_by_name() {
    // A CNN-LSTM export from before the split head (no head_project / head_recurrent).
    let p = model_copy("badfiles_nosplit", "cnn_lstm.json", "cnn_lstm.json", &["cnn_lstm_extractor.onnx", "cnn_lstm_head.onnx"], |m| {
        let onnx = m["onnx"].as_object_mut().unwrap();
        assert!(onnx.remove("head_project").is_some() && onnx.remove("head_recurrent").is_some(), "the shipped export has the split head");
    }, &[]);
    let d = p.parent().unwrap().to_path_buf();
    let e = e2enav::ports::model::load_cnn_lstm_with(&p, StartupStrategy::RepeatFirst, None, e2enav::core::policy::HeadMode::Split, e2enav::ports::model::Backend::Tract).err().expect("refused").to_string();
    assert!(e.contains("onnx.head_project") && e.contains("--add-head-split") && e.contains("policy.head"), "{e}");
    // The Rust recurrence reads its weights from the same graph: refused the same way.
    let e = e2enav::ports::model::load_cnn_lstm_with(&p, StartupStrategy::RepeatFirst, None, e2enav::core::policy::HeadMode::SplitNative, e2enav::ports::model::Backend::Tract).err().expect("refused").to_string();
    assert!(e.contains("onnx.head_project") && e.contains("--add-head-split"), "{e}");
    // The one-graph head still loads from the same export.
    assert!(e2enav::ports::model::load_cnn_lstm(&p, StartupStrategy::RepeatFirst, None).is_ok());
    // A split graph with the wrong signature (the head file under the projection's name).
    std::fs::copy(repo().join("models/cnn_lstm_head.onnx"), d.join("cnn_lstm_head_project.onnx")).unwrap();
    let mut meta = load_json("models/cnn_lstm.json");
    meta["onnx"]["head_project"]["sha256"] = sha(&std::fs::read(repo().join("models/cnn_lstm_head.onnx")).unwrap()).into();
    std::fs::copy(repo().join("models/cnn_lstm_head_recurrent.onnx"), d.join("cnn_lstm_head_recurrent.onnx")).unwrap();
    std::fs::write(&p, serde_json::to_string(&meta).unwrap()).unwrap();
    let e = e2enav::ports::model::load_cnn_lstm_with(&p, StartupStrategy::RepeatFirst, None, e2enav::core::policy::HeadMode::Split, e2enav::ports::model::Backend::Tract).err().expect("refused").to_string();
    assert!(e.contains("cnn_lstm_head_project.onnx"), "{e}");
}

#[test]
fn int8_variant_refusals_name_the_file_and_what_to_do() {
    use e2enav::core::policy::HeadMode;
    use e2enav::ports::model::{Backend, Engine, Precision};
    let int8 = |backend| Engine { backend, precision: Precision::Int8 };
    // tract cannot run the int8 graphs (onnxruntime's DynamicQuantizeLSTM): refused before any graph is read.
    // (models/cnn_lstm_dagger4.json: the first CNN-LSTM with an int8 variant.)
    let with_int8 = repo().join("models/cnn_lstm_dagger4.json");
    let e = e2enav::ports::model::load_cnn_lstm_on(&with_int8, StartupStrategy::RepeatFirst, None, HeadMode::Full, int8(Backend::Tract)).err().expect("refused").to_string();
    assert!(e.contains("cnn_lstm_dagger4.json") && e.contains("int8 variant") && e.contains("tract") && e.contains("policy.backend = \"onnxruntime\""), "{e}");
    // The split head has no int8 graphs.
    let e = e2enav::ports::model::load_cnn_lstm_on(&with_int8, StartupStrategy::RepeatFirst, None, HeadMode::Split, int8(Backend::Onnxruntime)).err().expect("refused").to_string();
    // (Every file check comes before the CPU's: these refusals read the same on any CPU.)
    assert!(e.contains("policy.head") && e.contains("\"full\""), "{e}");
    // The shipped CNN-LSTM (DAgger iteration 2) has its variant too (stop 42): on tract, the same refusal.
    let e = e2enav::ports::model::load_cnn_lstm_on(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None, HeadMode::Full, int8(Backend::Tract)).err().expect("refused").to_string();
    assert!(e.contains("cnn_lstm.json") && e.contains("int8 variant") && e.contains("tract"), "{e}");
    // Metadata without the variant: says how to make it.
    let p = scratch("no_int8", |m| {
        m.as_object_mut().unwrap().remove("variants");
    }, None);
    let e = e2enav::ports::model::load_cnn_on(&p, int8(Backend::Onnxruntime)).err().expect("refused").to_string();
    assert!(e.contains(&p.display().to_string()) && e.contains("variants.int8") && e.contains("e2enav_train.quantize"), "{e}");
    // f32 from the same file still loads.
    assert!(e2enav::ports::model::load_cnn_on(&p, Engine::f32(Backend::Tract)).is_ok());
    // A variant whose file does not match its checksum: the int8 file is named.
    let p = scratch("int8_sha", |m| {
        m["variants"]["int8"]["onnx"]["model"]["sha256"] = "00".repeat(32).into();
    }, None);
    std::fs::copy(repo().join("models/cnn_int8.onnx"), p.parent().unwrap().join("cnn_int8.onnx")).unwrap();
    let e = e2enav::ports::model::load_cnn_on(&p, int8(Backend::Onnxruntime)).err().expect("refused").to_string();
    assert!(e.contains("cnn_int8.onnx") && e.contains("sha256"), "{e}");
    // A variant missing a graph of its model: named.
    let p = scratch("int8_role", |m| {
        m["variants"]["int8"]["onnx"].as_object_mut().unwrap().remove("model");
    }, None);
    let e = e2enav::ports::model::load_cnn_on(&p, int8(Backend::Onnxruntime)).err().expect("refused").to_string();
    assert!(e.contains("variants.int8.onnx.model"), "{e}");
}
