import json

import numpy as np

from e2enav_train import blend_offline, export
from e2enav_train.data import load_split_dir


def test_blend_table_ends_at_each_network_and_the_mean_can_err_less():
    closest = np.array([0.13, 0.13, 0.6, 0.6])
    expert = np.array([[0.1, 1.0], [0.1, -1.0], [0.2, 0.0], [0.2, 0.0]])
    cnn = np.array([[0.1, 1.5], [0.1, -0.5], [0.2, 0.2], [0.2, -0.2]])
    lstm = np.array([[0.1, 0.5], [0.1, -1.5], [0.2, -0.2], [0.2, 0.2]])
    rows = {tuple(r["closest_m"]): r for r in blend_offline.table(closest, expert, cnn, lstm)}
    near = rows[(0.12, 0.15)]
    assert near["frames"] == 2 and np.isclose(near["rmse_w"]["0.0"], 0.5) and np.isclose(near["rmse_w"]["1.0"], 0.5)
    assert np.isclose(near["rmse_w"]["0.5"], 0.0)  # errors of opposite sign cancel in the mean
    assert np.isclose(near["mean_abs_w_gap"], 1.0)
    assert (0.15, 0.2) not in rows


def test_commands_on_exported_models_leave_out_start_up_frames(tmp_path, synth_root):
    export.main(["--random-init", "--seed", "4", "--data", str(synth_root), "--out", str(tmp_path)])
    split = load_split_dir(synth_root / "eval1")
    c, l, startup = blend_offline.commands(tmp_path / "cnn.json", tmp_path / "cnn_lstm.json", split)
    assert c.shape == l.shape == (split.n, 2) and np.isfinite(c).all() and np.isfinite(l).all()
    for a, b in split.episode_bounds():
        assert startup[a:min(a + 7, b)].all() and not startup[a + 7:b].any()
    out = tmp_path / "t.json"
    blend_offline.main(["--cnn", str(tmp_path / "cnn.json"), "--cnn-lstm", str(tmp_path / "cnn_lstm.json"),
                        "--split-dirs", str(synth_root / "eval1"), "--json", str(out)])
    t = json.loads(out.read_text())
    assert t["frames"] == int((~startup).sum()) and t["bins"]
