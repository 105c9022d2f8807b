"""The CNN's measured-velocity input (nets.CNN velocity_input): a plain CNN's weights carry over
with the velocity ignored, the velocity reaches the output, the export declares and runs the
third input, and training refuses data without velocity.npy."""
import json
import shutil

import numpy as np
import pytest
import torch

from e2enav_train import export, onnx_import, train
from e2enav_train.nets import CNN
from e2enav_train.train import widen_goal_input


def test_widened_weights_give_the_plain_output_whatever_the_velocity():
    torch.manual_seed(0)
    plain, vel = CNN().eval(), CNN(velocity_input=True).eval()
    vel.load_state_dict(widen_goal_input(plain.state_dict(), vel.state_dict()))
    lid, goal = torch.randn(6, 360), torch.randn(6, 3)
    with torch.no_grad():
        ref = plain(lid, goal)
        for v in (torch.zeros(6, 2), torch.randn(6, 2) * 3):
            torch.testing.assert_close(vel(lid, goal, v), ref, atol=1e-6, rtol=0)  # other matmul shapes round apart
        # once the velocity columns are non-zero the velocity changes the command
        vel.goal[0].weight[:, 3:] = torch.randn(64, 2)
        assert (vel(lid, goal, torch.ones(6, 2)) - vel(lid, goal, -torch.ones(6, 2))).abs().max() > 1e-3
    with pytest.raises(ValueError, match="velocity"):
        vel(lid, goal)


def test_train_export_import_with_the_velocity_input(tmp_path, synth_root):
    plain = tmp_path / "plain"
    export.main(["--random-init", "--seed", "4", "--model", "cnn", "--data", str(synth_root), "--out", str(plain)])
    run = tmp_path / "run"
    base = ["--model", "cnn", "--data", str(synth_root), "--batch", "16", "--no-progress",
            "--init-from", str(plain / "cnn.json")]
    train.main(base + ["--velocity-input", "--epochs", "1", "--mirror", "0.5", "--out", str(run)])
    s = json.loads((run / "summary.json").read_text())
    assert s["model_config"]["velocity_input"] is True
    # it starts at the plain model's eval1 loss (velocity columns zero)
    ref = train.main(base + ["--epochs", "0", "--out", str(tmp_path / "ref")])
    assert s["init_val"]["val_loss"] == pytest.approx(
        json.loads((tmp_path / "ref" / "summary.json").read_text())["init_val"]["val_loss"], rel=1e-5)
    del ref
    exp = tmp_path / "exp"
    rep = export.main(["--ckpt", str(run), "--out", str(exp)])
    assert rep["cnn_ort_err"] < 1e-5
    meta = json.loads((exp / "cnn.json").read_text())
    assert [i["name"] for i in meta["onnx"]["model"]["inputs"]] == ["lidar", "goal", "velocity"]
    assert meta["onnx"]["model"]["inputs"][2]["shape"] == [1, 2]
    assert onnx_import.check(exp / "cnn.json") < 1e-5
    m, _, _ = onnx_import.import_model(exp / "cnn.json")
    assert m.velocity_input
    fx = json.loads((exp / "fixtures" / "cnn_parity.json").read_text())
    v = np.array(fx["velocity"], np.float32)
    assert v.shape == (fx["frames"], 2) and np.abs(v).max() > 0
    # a run resumed without the flag it was started with is refused, not silently rebuilt
    with pytest.raises(SystemExit, match="--velocity-input"):
        train.main(base + ["--epochs", "2", "--resume", "--out", str(run)])
    # a velocity model fine-tunes again from its own export (no widening)
    train.main(["--model", "cnn", "--data", str(synth_root), "--batch", "16", "--no-progress", "--epochs", "0",
                "--init-from", str(exp / "cnn.json"), "--velocity-input", "--out", str(tmp_path / "again")])


def test_velocity_input_refusals(tmp_path, synth_root):
    old = tmp_path / "old"
    shutil.copytree(synth_root, old)
    (old / "eval1" / "velocity.npy").unlink()
    with pytest.raises(SystemExit, match=r"no velocity\.npy in .*eval1"):
        train.main(["--model", "cnn", "--data", str(old), "--velocity-input", "--epochs", "1", "--out", str(tmp_path / "a")])
    with pytest.raises(SystemExit, match="only the CNN"):
        train.main(["--model", "cnn_lstm", "--data", str(synth_root), "--velocity-input", "--epochs", "1",
                    "--out", str(tmp_path / "b")])
