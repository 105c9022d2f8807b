"""The pieces DAgger fine-tuning rests on: ONNX -> PyTorch import, split aggregation, fine-tuning
from an export with the deployment loss and history dropout."""
import json

import numpy as np
import pytest
import torch

from e2enav_train import export, onnx_import, train
from e2enav_train.data import concat_splits, load_split


@pytest.fixture(scope="module")
def exported(tmp_path_factory, synth_root):
    out = tmp_path_factory.mktemp("exp")
    export.main(["--random-init", "--seed", "2", "--data", str(synth_root), "--out", str(out)])
    return out


def test_import_reproduces_the_onnx_outputs(exported):
    for kind in ("cnn", "cnn_lstm"):
        assert onnx_import.check(exported / f"{kind}.json") < 1e-5


def test_import_refuses_a_wrong_format(tmp_path, exported):
    meta = json.loads((exported / "cnn.json").read_text())
    meta["format"] = "other/9"
    (tmp_path / "cnn.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="format"):
        onnx_import.import_model(tmp_path / "cnn.json")


def test_concat_keeps_episodes_apart(synth_root):
    a = load_split(synth_root, "train")
    b = load_split(synth_root, "train")
    c = concat_splits([a, b])
    assert c.n == 2 * a.n
    assert len(c.episode_bounds()) == 2 * len(a.episode_bounds())
    np.testing.assert_array_equal(c.lidar_raw[a.n:], b.lidar_raw)


def test_fine_tune_from_an_export_starts_at_the_export(tmp_path, synth_root, exported):
    base = ["--model", "cnn_lstm", "--data", str(synth_root), "--epochs", "1", "--batch", "16", "--chunk", "8",
            "--no-progress", "--init-from", str(exported / "cnn_lstm.json"), "--loss-steps", "last",
            "--history-dropout", "0.5", "--extra-train", str(synth_root / "train")]
    t = train.main(base + ["--out", str(tmp_path / "ft")])
    s = json.loads((tmp_path / "ft" / "summary.json").read_text())
    assert s["train_frames"] == 2 * load_split(synth_root, "train").n
    assert s["init_val"]["val_loss"] > 0 and s["loss_steps"] == "last" and s["history_dropout"] == 0.5
    m0, stats0, _ = onnx_import.import_model(exported / "cnn_lstm.json")
    assert t.stats == stats0  # normalisation kept from the export
    # all-steps loss is refused after an import (the backward recurrent weights are not exported)
    with pytest.raises(SystemExit, match="loss-steps last"):
        train.main([x for x in base if x not in ("--loss-steps", "last")] + ["--out", str(tmp_path / "x")])
