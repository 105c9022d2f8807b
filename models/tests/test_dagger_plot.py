"""dagger_plot's choice of iteration directories: a named variant stands in for its iteration."""
import json

import pytest

from e2enav_train.dagger_plot import load_iterations


def _iteration(root, name, val):
    d = root / "cnn" / name
    d.mkdir(parents=True)
    (d / "log.json").write_text(json.dumps([{"epoch": 1, "train_loss": val, "val_loss": val}]))
    (d / "metrics.json").write_text(json.dumps({"iteration": int(name.split("_")[1]), "closed_loop_tune": []}))


def test_variants_are_left_out_unless_used(tmp_path):
    for name, val in (("iter_1", 0.3), ("iter_2", 0.2), ("iter_2_mirror", 0.1)):
        _iteration(tmp_path, name, val)
    plain = load_iterations("cnn", tmp_path)
    assert [(it["k"], it["tag"], it["log"][0]["val_loss"]) for it in plain] == [(1, "", 0.3), (2, "", 0.2)]
    used = load_iterations("cnn", tmp_path, ("iter_2_mirror",))
    assert [(it["k"], it["tag"], it["log"][0]["val_loss"]) for it in used] == [(1, "", 0.3), (2, "mirror", 0.1)]


def test_use_refuses_a_bad_or_missing_name(tmp_path):
    _iteration(tmp_path, "iter_1", 0.3)
    with pytest.raises(SystemExit, match="expected a variant directory name"):
        load_iterations("cnn", tmp_path, ("iter_x",))
    with pytest.raises(SystemExit, match="no directory"):
        load_iterations("cnn", tmp_path, ("iter_1_mirror",))
    (tmp_path / "cnn" / "iter_1_empty").mkdir()
    with pytest.raises(SystemExit, match="lacks log.json or metrics.json"):
        load_iterations("cnn", tmp_path, ("iter_1_empty",))
