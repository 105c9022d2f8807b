//! `e2enav check`, how the binary finds its config and its sibling binaries, and the layout's
//! dependency promise (the contract crate stays light).

mod common;
use common::*;

use std::process::Command;

fn run(bin: &std::path::Path, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(bin).args(args).env_remove("E2ENAV_SIM_BRIDGE").env_remove("E2ENAV_WORLDS").output().expect("runs");
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn check_accepts_the_shipped_config_and_says_what_would_run() {
    // No --config: the binary finds config/runtime.toml from its own place in target/.
    let (ok, stdout, stderr) = run(&workspace_bin("e2enav"), &["check"]);
    assert!(ok, "{stdout}\n{stderr}");
    for want in ["config/runtime.toml", "policy cnn_lstm (start-up: cnn_fallback, head: full, backend: tract, precision: f32)", "models/cnn_lstm.json", "models/cnn.json", "extractor:", "head:", "checksums, signatures and plans ok", "guards on: non_finite → goal_checker → velocity_limiter → collision_stop → ttc → escape", "escape: turn at 0.6 rad/s to the freer side, clear-out off", "recovery on a stall: none", "\nok\n"] {
        assert!(stdout.contains(want), "missing {want:?} in:\n{stdout}");
    }
    let (ok, stdout, _) = run(&workspace_bin("e2enav"), &["check", "--policy", "cnn", "--no-guards"]);
    assert!(ok && stdout.contains("policy cnn (backend: tract, precision: f32)\n") && stdout.contains("guards off: only non_finite → velocity_limiter"), "{stdout}");
    // The route layer ships on; `--no-route` turns it off, and asking for both is refused by name.
    assert!(stdout.contains("route layer: 24 m rolling window"), "{stdout}");
    let (ok, stdout, _) = run(&workspace_bin("e2enav"), &["check", "--no-route"]);
    assert!(ok && stdout.contains("route layer off") && !stdout.contains("route layer:"), "{stdout}");
    let (ok, _, stderr) = run(&workspace_bin("e2enav"), &["check", "--route", "--no-route"]);
    assert!(!ok && stderr.contains("--no-route") && stderr.contains("--route"), "{stderr}");
}

/// `--cnn-lstm-model` swaps the CNN-LSTM file, and `precision = "int8"` with a file that has no
/// int8 variant (here the shipped CNN-LSTM's metadata with its `variants` removed, beside copies
/// of its f32 graphs) is refused naming the file and the missing field.
#[test]
fn check_takes_another_cnn_lstm_file_and_refuses_int8_where_the_file_has_none() {
    let dagger4 = repo().join("models/cnn_lstm_dagger4.json").display().to_string();
    let (ok, stdout, stderr) = run(&workspace_bin("e2enav"), &["check", "--cnn-lstm-model", &dagger4]);
    assert!(ok && stdout.contains("models/cnn_lstm_dagger4.json") && !stdout.contains("models/cnn_lstm.json"), "{stdout}\n{stderr}");
    let graphs = ["cnn_lstm_extractor.onnx", "cnn_lstm_head.onnx", "cnn_lstm_head_project.onnx", "cnn_lstm_head_recurrent.onnx"];
    let no_int8 = model_copy("check_no_int8", "cnn_lstm.json", "cnn_lstm_f32_only.json", &graphs, |m| {
        assert!(m.as_object_mut().unwrap().remove("variants").is_some(), "the shipped CNN-LSTM has an int8 variant");
    }, &[]);
    let no_int8 = no_int8.display().to_string();
    let (ok, stdout, stderr) = run(&workspace_bin("e2enav"), &["check", "--cnn-lstm-model", &no_int8]);
    assert!(ok, "the f32 copy loads: {stdout}\n{stderr}");
    let (ok, stdout, stderr) = run(&workspace_bin("e2enav"), &["check", "--backend", "onnxruntime", "--precision", "int8", "--cnn-lstm-model", &no_int8]);
    assert!(!ok && stderr.contains("cnn_lstm_f32_only.json") && stderr.contains("variants.int8"), "{stdout}\n{stderr}");
}

#[test]
fn check_fails_on_a_model_that_does_not_match_its_metadata() {
    let dir = temp_dir("check_bad_model");
    for f in ["cnn.json", "cnn.onnx", "cnn_lstm.json", "cnn_lstm_extractor.onnx", "cnn_lstm_head.onnx"] {
        std::fs::copy(repo().join("models").join(f), dir.join(f)).unwrap();
    }
    // One byte of the head changed: the checksum in the metadata no longer matches.
    let head = dir.join("cnn_lstm_head.onnx");
    let mut bytes = std::fs::read(&head).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0x55;
    std::fs::write(&head, bytes).unwrap();
    let cfg = std::fs::read_to_string(repo().join("config/runtime.toml")).unwrap().replace("../models/", &format!("{}/", dir.display()));
    let cfg_path = dir.join("runtime.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let (ok, stdout, stderr) = run(&workspace_bin("e2enav"), &["check", "--config", cfg_path.to_str().unwrap()]);
    assert!(!ok, "{stdout}");
    assert!(stderr.contains("cnn_lstm_head.onnx") && stderr.contains("sha256"), "{stderr}");
    // A config error names the key.
    std::fs::write(&cfg_path, std::fs::read_to_string(repo().join("config/runtime.toml")).unwrap().replace("ttc_s = 1.0", "ttc_s = -1.0")).unwrap();
    let (ok, _, stderr) = run(&workspace_bin("e2enav"), &["check", "--config", cfg_path.to_str().unwrap()]);
    assert!(!ok && stderr.contains("guards.ttc.ttc_s") && stderr.contains("-1"), "{stderr}");
}

#[test]
fn a_binary_away_from_its_checkout_asks_for_what_it_cannot_find_and_never_builds() {
    let dir = temp_dir("lonely_binary");
    let lonely = dir.join("e2enav");
    std::fs::copy(workspace_bin("e2enav"), &lonely).unwrap();
    // No config beside it: it says so instead of using a path from the build machine.
    let (ok, _, stderr) = run(&lonely, &["check"]);
    assert!(!ok && stderr.contains("--config"), "{stderr}");
    // No sim_bridge beside it: the evaluation stops at once and says how to build it.
    let t0 = std::time::Instant::now();
    let (ok, _, stderr) = run(&lonely, &["eval", "--config", repo().join("config/runtime.toml").to_str().unwrap(), "--episodes", "1", "--out", dir.join("out").to_str().unwrap()]);
    assert!(!ok && stderr.contains("sim_bridge not found") && stderr.contains("cargo build --release --workspace"), "{stderr}");
    assert!(t0.elapsed() < std::time::Duration::from_secs(20), "it must not build anything: {:?}", t0.elapsed());
}

/// `cargo tree` of one package, normal dependencies only, one crate name per line.
fn dependency_names(package: &str) -> Vec<String> {
    let out = Command::new(env!("CARGO")).args(["tree", "--locked", "-p", package, "-e", "normal", "--prefix", "none", "--format", "{p}"]).current_dir(repo()).output().expect("cargo tree runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).lines().filter_map(|l| l.split_whitespace().next()).map(str::to_string).collect()
}

#[test]
fn the_contract_crate_and_the_simulator_stay_free_of_the_runtime_s_heavy_parts() {
    let msgs = dependency_names("e2enav_msgs");
    for heavy in ["tract-onnx", "tract-core", "mcap", "cdr", "indicatif", "clap", "e2enav"] {
        assert!(!msgs.iter().any(|d| d == heavy), "e2enav_msgs depends on {heavy}: {msgs:?}");
    }
    assert!(msgs.iter().any(|d| d == "iceoryx2"));
    let sim = dependency_names("sim_bridge");
    for heavy in ["tract-onnx", "tract-core", "mcap", "cdr", "e2enav"] {
        assert!(!sim.iter().any(|d| d == heavy), "sim_bridge depends on {heavy}");
    }
    assert!(sim.iter().any(|d| d == "e2enav_msgs"));
}
