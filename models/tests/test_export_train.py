import json

import numpy as np
import onnxruntime as ort
import pytest
import torch

from e2enav_train import export, train
from e2enav_train.common import sha256_file


def test_random_init_export_round_trip(tmp_path, synth_root):
    out = tmp_path / "m"
    rep = export.main(["--random-init", "--seed", "1", "--data", str(synth_root), "--out", str(out)])
    assert rep["head_split_err"] < 1e-5 and rep["cnn_ort_err"] < 1e-5 and rep["head_ort_err"] < 1e-5
    for kind, comps in (("cnn", ["model"]), ("cnn_lstm", ["extractor", "head", "head_project", "head_recurrent"])):
        meta = json.loads((out / f"{kind}.json").read_text())
        assert meta["format"] == "e2enav-model/1" and meta["kind"] == kind and meta["trained"] is False
        assert meta["training"] is None and meta["lidar"]["no_return_sentinel"] == -1.0
        assert sorted(meta["onnx"]) == sorted(comps)
        for c in comps:
            e = meta["onnx"][c]
            assert sha256_file(out / e["file"]) == e["sha256"]
            s = ort.InferenceSession(str(out / e["file"]), providers=["CPUExecutionProvider"])
            assert [i.name for i in s.get_inputs()] == [i["name"] for i in e["inputs"]]
            feeds = {i["name"]: np.zeros(i["shape"], np.float32) for i in e["inputs"]}
            assert list(s.run(None, feeds)[0].shape) == e["outputs"][0]["shape"]
    # fixtures: ORT reproduces the reference numbers
    j = json.loads((out / "fixtures" / "cnn_reference.json").read_text())
    s = ort.InferenceSession(str(out / "cnn.onnx"), providers=["CPUExecutionProvider"])
    y = s.run(None, {"lidar": np.array(j["lidar_norm"], np.float32), "goal": np.array(j["goal_norm"], np.float32)})[0]
    np.testing.assert_allclose(y, np.array(j["cmd_norm"]), atol=1e-5)
    j = json.loads((out / "fixtures" / "cnn_lstm_reference.json").read_text())
    assert len(j["features"]) >= 10 and len(j["windows"]) >= 3
    se = ort.InferenceSession(str(out / "cnn_lstm_extractor.onnx"), providers=["CPUExecutionProvider"])
    f = se.run(None, {"lidar": np.array(j["lidar_norm"], np.float32), "goal": np.array(j["goal_norm"], np.float32)})[0]
    np.testing.assert_allclose(f, np.array(j["features"]), atol=1e-5)
    sh = ort.InferenceSession(str(out / "cnn_lstm_head.onnx"), providers=["CPUExecutionProvider"])
    for w in j["windows"]:  # repeated head calls on one session
        y = sh.run(None, {"features": np.array(w["features"], np.float32)[None]})[0][0]
        np.testing.assert_allclose(y, w["head_cmd_norm"], atol=1e-5)
        np.testing.assert_allclose(np.array(w["features"]), f[w["frame_indices"]], atol=1e-5)
    # the long parity fixtures: 120 frames each; ORT reproduces PyTorch's commands on them
    from e2enav_train.preprocess import preprocess_goal, preprocess_lidar
    st = json.loads((out / "cnn.json").read_text())["normalization"]
    j = json.loads((out / "fixtures" / "cnn_parity.json").read_text())
    n_eval2 = len(np.load(synth_root / "eval2" / "cmd.npy"))  # the synthetic split is small
    assert j["frames"] == min(export.PARITY_FRAMES, n_eval2) == len(j["cmd"]) and export.PARITY_FRAMES >= 100
    raw = np.array([[float(v) for v in r] for r in j["raw_lidar"]], np.float32)
    ln = preprocess_lidar(raw, st["lidar_mean"], st["lidar_std"])
    gn = preprocess_goal(np.array(j["goal_robot"], np.float32), st["goal_mean"], st["goal_std"])
    y = ort.InferenceSession(str(out / "cnn.onnx"), providers=["CPUExecutionProvider"]).run(None, {"lidar": ln, "goal": gn})[0]
    np.testing.assert_allclose(y, np.array(j["cmd_norm"]), atol=1e-5)
    j = json.loads((out / "fixtures" / "cnn_lstm_parity.json").read_text())
    assert j["frames"] == min(export.PARITY_FRAMES, n_eval2) == len(j["head_cmd"]) == len(j["head_cmd_norm"])


def test_train_resume_is_exact(tmp_path, synth_root):
    base = ["--model", "cnn_lstm", "--data", str(synth_root), "--epochs", "2", "--batch", "16", "--chunk", "8",
            "--max-frames", "50", "--no-progress", "--balance", "omega"]
    train.main(base + ["--out", str(tmp_path / "a")])
    train.main(base + ["--out", str(tmp_path / "b"), "--stop-after-batches", "2"])
    train.main(base + ["--out", str(tmp_path / "b"), "--resume"])
    ha = json.loads((tmp_path / "a" / "log.json").read_text())
    hb = json.loads((tmp_path / "b" / "log.json").read_text())
    # identical up to float reduction-order noise of oneDNN kernels chosen in a fresh process
    for ra, rb in zip(ha, hb, strict=True):
        assert rb["train_loss"] == pytest.approx(ra["train_loss"], rel=1e-5)
        assert rb["val_loss"] == pytest.approx(ra["val_loss"], rel=1e-5)
    wa = torch.load(tmp_path / "a" / "last.pt", weights_only=False)["model"]
    wb = torch.load(tmp_path / "b" / "last.pt", weights_only=False)["model"]
    assert max((wa[k] - wb[k]).abs().max().item() for k in wa) < 1e-5
    ck = torch.load(tmp_path / "a" / "best.pt", weights_only=False)
    assert ck["summary"]["epochs"] == 2 and ck["summary"]["balance"].startswith("omega")


def test_train_close_weight_changes_the_loss_and_is_recorded(tmp_path, synth_root):
    from e2enav_train.data import closest_return, load_split
    tr = load_split(synth_root, "train", 50)
    closest = closest_return(tr.lidar_raw, tr.range_min, tr.range_max)
    radius = float(np.quantile(closest[np.isfinite(closest)], 0.3))  # about a third of the frames inside
    assert 0 < (closest < radius).sum() < tr.n
    base = ["--model", "cnn", "--data", str(synth_root), "--epochs", "1", "--batch", "16",
            "--max-frames", "50", "--no-progress"]
    train.main(base + ["--out", str(tmp_path / "a")])
    train.main(base + ["--out", str(tmp_path / "b"), "--close-weight", "4", "--close-range", str(radius)])
    la = json.loads((tmp_path / "a" / "log.json").read_text())[0]
    lb = json.loads((tmp_path / "b" / "log.json").read_text())[0]
    assert lb["train_loss"] != pytest.approx(la["train_loss"], rel=1e-6)
    s = torch.load(tmp_path / "b" / "best.pt", weights_only=False)["summary"]
    assert s["close_weight"] == 4.0 and s["close_range"] == pytest.approx(radius)
    with pytest.raises(SystemExit):
        train.parse_args(base + ["--out", str(tmp_path / "c"), "--close-weight", "0"])
