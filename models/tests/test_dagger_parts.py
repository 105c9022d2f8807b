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


def test_freeze_extractor_trains_the_head_only_on_cached_features(tmp_path, synth_root, exported):
    base = ["--model", "cnn_lstm", "--data", str(synth_root), "--epochs", "1", "--batch", "16", "--no-progress",
            "--init-from", str(exported / "cnn_lstm.json"), "--loss-steps", "last", "--history-dropout", "0.5",
            "--freeze-extractor", "--out", str(tmp_path / "fz")]
    t = train.main(base)
    m0, _, _ = onnx_import.import_model(exported / "cnn_lstm.json")
    ex0, ex1 = m0.extractor.state_dict(), t.model.extractor.state_dict()
    assert all(torch.equal(ex0[k], ex1[k]) for k in ex0)  # the extractor is exactly the export's
    h0, h1 = m0.head.state_dict(), t.model.head.state_dict()
    assert any(not torch.equal(h0[k], h1[k]) for k in h0)  # the head moved
    # the cached features are the extractor's eval-mode outputs, and a second run reuses them
    f = np.load(tmp_path / "fz" / "features_train.npy")
    with torch.no_grad():
        ref = m0.extractor.eval()(torch.from_numpy(t.ptrain.lidar), torch.from_numpy(t.ptrain.goal)).numpy()
    assert np.abs(f - ref).max() < 1e-5
    s = json.loads((tmp_path / "fz" / "summary.json").read_text())
    assert s["freeze_extractor"] is True and s["epochs"] == 1
    # validation on cached features equals the full model's prediction
    from e2enav_train.predict import predict_torch
    pred, _ = t._validate_frozen()
    assert np.abs(pred - predict_torch(t.model, t.pval, 64, "cpu")).max() < 1e-5
    # only with an import to keep, and only for the CNN-LSTM
    with pytest.raises(SystemExit, match="needs --init-from"):
        train.main([x for x in base if x not in ("--init-from", str(exported / "cnn_lstm.json"))] + ["--out", str(tmp_path / "x")])


def test_features_from_reuses_a_prefix_and_refuses_other_frames(tmp_path, synth_root, exported):
    """A grown aggregate (frames appended at its end, as DAgger's) reuses the earlier run's cached
    features for its prefix and computes only the rest; a cache of other frames is refused."""
    base = ["--model", "cnn_lstm", "--data", str(synth_root), "--epochs", "1", "--batch", "16", "--no-progress",
            "--init-from", str(exported / "cnn_lstm.json"), "--loss-steps", "last", "--freeze-extractor"]
    small = train.main(base + ["--out", str(tmp_path / "a")])
    n0 = small.train.n
    grown = train.main(base + ["--extra-train", str(synth_root / "train"), "--features-from", str(tmp_path / "a"),
                               "--out", str(tmp_path / "b")])
    fa, fb = np.load(tmp_path / "a" / "features_train.npy"), np.load(tmp_path / "b" / "features_train.npy")
    assert fb.shape[0] == 2 * n0
    np.testing.assert_array_equal(fb[:n0], fa)  # the prefix is the earlier cache, bit for bit
    m0, _, _ = onnx_import.import_model(exported / "cnn_lstm.json")
    with torch.no_grad():
        ref = m0.extractor.eval()(torch.from_numpy(grown.ptrain.lidar), torch.from_numpy(grown.ptrain.goal)).numpy()
    assert np.abs(fb - ref).max() < 1e-5  # and the appended frames a fresh pass
    # the grown cache is not a prefix of the smaller set
    with pytest.raises(SystemExit, match="frames"):
        train.main(base + ["--features-from", str(tmp_path / "b"), "--out", str(tmp_path / "c")])
    # nor is a cache of frames that differ
    tag = json.loads((tmp_path / "a" / "features_train.json").read_text())
    (tmp_path / "d").mkdir()
    np.save(tmp_path / "d" / "features_train.npy", fa)
    (tmp_path / "d" / "features_train.json").write_text(json.dumps(dict(tag, lidar_sum=tag["lidar_sum"] + 1.0)))
    with pytest.raises(SystemExit, match="lidar_sum"):
        train.main(base + ["--features-from", str(tmp_path / "d"), "--out", str(tmp_path / "e")])


def test_rollout_runs_keep_fixed_tasks_whatever_random_episodes_says():
    from e2enav_train.dagger import rollout_runs
    assert rollout_runs(None, [], [], False) == [("train", "off", False, "rollout")]
    # fixed-task rollouts alone replace the default `train`
    assert rollout_runs(None, ["../runs/barn_like_train@1"], [], True) == [("../runs/barn_like_train@1", "off", False, "task")]
    # the same spec as a random and a fixed-task run: told apart by kind, not by name
    assert rollout_runs(["b@1"], ["b@1"], ["g@2"], True) == [
        ("b@1", "off", True, "rollout"), ("b@1", "off", False, "task"), ("g@2", "on", True, "guarded")]


def test_the_measured_velocity_loads_and_aggregates_only_where_every_part_has_it(tmp_path, synth_root):
    a = load_split(synth_root, "train")
    assert a.velocity is not None and a.velocity.shape == (a.n, 2)
    starts = a.episode_bounds()[:, 0]
    assert np.all(a.velocity[starts] == 0.0)  # every episode starts at rest
    np.testing.assert_array_equal(a.velocity[starts[0] + 1], a.cmd[starts[0]])  # then it drives the last command
    c = concat_splits([a, a])
    np.testing.assert_array_equal(c.velocity, np.concatenate([a.velocity, a.velocity]))
    # a split written before velocity.npy existed: none, and an aggregate with it has none
    import shutil
    old = tmp_path / "old" / "train"
    shutil.copytree(synth_root / "train", old)
    (old / "velocity.npy").unlink()
    b = load_split(tmp_path / "old", "train")
    assert b.velocity is None and concat_splits([a, b]).velocity is None


def test_the_eval_record_drops_only_the_family_rows_its_worlds_repeat(tmp_path):
    from e2enav_train.dagger import record_eval
    row = lambda w, i: {"world": w, "episode": i, "outcome": "success"}
    a = {"policy": "cnn", "guards": True, "world": "eval1", "worlds": ["eval1"], "success_rate": 1.0, "rows": [row("eval1", 0), row("eval1", 1)]}
    b = {"policy": "cnn", "guards": True, "world": "eval2", "worlds": ["eval2"], "success_rate": 0.5, "rows": [row("eval2", 0)]}
    fam = {"policy": "cnn", "guards": True, "world": "family(2)", "worlds": ["eval1", "eval2"], "success_rate": 0.8,
           "rows": a["rows"] + b["rows"]}
    # a family whose rows are not its worlds' (another guard setting's worlds missing): kept whole
    odd = dict(fam, guards=False)
    src = tmp_path / "eval.json"
    src.write_text(json.dumps([a, b, fam, odd], indent=2))
    n = record_eval(src, tmp_path / "rec.json")
    got = json.loads((tmp_path / "rec.json").read_text())
    assert n == len((tmp_path / "rec.json").read_text()) < len(src.read_text())
    assert got[0] == a and got[1] == b and got[3] == odd
    assert "rows" not in got[2] and got[2]["rows_from"] == "worlds"
    assert {k: v for k, v in got[2].items() if k != "rows_from"} == {k: v for k, v in fam.items() if k != "rows"}
    # the dropped rows are the concatenation of the worlds' rows, so nothing is lost
    assert [r for w in got[2]["worlds"] for r in next(c for c in got if c["world"] == w)["rows"]] == fam["rows"]


def test_the_rollout_config_takes_the_startup_strategy_and_keeps_the_rest(tmp_path):
    """`dagger.py --startup repeat_first`: the CNN-LSTM drives its own first 7 ticks in the
    rollouts; the config keeps every other line of config/runtime.toml (startup_cnn_model too)."""
    from e2enav_train.dagger import REPO, write_runtime_config
    model = tmp_path / "m" / "cnn_lstm.json"
    shipped = (REPO / "config" / "runtime.toml").read_text()
    write_runtime_config(tmp_path / "a.toml", "cnn_lstm", model)
    write_runtime_config(tmp_path / "b.toml", "cnn_lstm", model, "repeat_first")
    a, b = ((tmp_path / f).read_text().splitlines() for f in ("a.toml", "b.toml"))
    diff = [(x, y) for x, y in zip(a, b) if x != y]
    assert len(a) == len(b) == len(shipped.splitlines())
    assert len(diff) == 1 and diff[0][0].startswith('startup = "cnn_fallback"') and diff[0][1].startswith('startup = "repeat_first"'), diff
    assert f'cnn_lstm_model = "{model.resolve()}"' in a
    assert any(line.startswith("startup_cnn_model = ") for line in b)


def test_startup_is_refused_for_the_cnn(tmp_path, capsys):
    from e2enav_train import dagger
    with pytest.raises(SystemExit):
        dagger.main(["--model", "cnn", "--iteration", "1", "--startup", "repeat_first", "--work", str(tmp_path / "w")])
    assert "only the CNN-LSTM" in capsys.readouterr().err
    assert not (tmp_path / "w").exists()
