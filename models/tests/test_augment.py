import numpy as np
import pytest
import torch

from e2enav_train import train
from e2enav_train.augment import MIRROR_BEAMS, Mirror
from e2enav_train.preprocess import normalize_cmd, preprocess_goal, preprocess_lidar
from e2enav_train.synthetic import _raycast

STATS = {"lidar_mean": 1.7, "lidar_std": 1.1, "goal_mean": [1.2, 0.3, -0.2], "goal_std": [0.8, 0.9, 1.4],
         "cmd_mean": [0.12, 0.05], "cmd_std": [0.07, 0.6]}


class _NoNoise:
    """The ray-caster's rng without its noise and drop-outs, so two casts compare exactly."""

    def normal(self, _mean, _std, n):
        return np.zeros(n)

    def random(self, n):
        return np.ones(n)


def test_mirror_beams_keep_ahead_and_behind_and_swap_left_with_right():
    assert MIRROR_BEAMS[0] == 0 and MIRROR_BEAMS[180] == 180
    assert MIRROR_BEAMS[30] == 330 and MIRROR_BEAMS[330] == 30 and MIRROR_BEAMS[90] == 270
    np.testing.assert_array_equal(MIRROR_BEAMS[MIRROR_BEAMS], np.arange(360))


def test_mirrored_scan_is_the_scan_of_the_mirrored_world():
    # robot at (0.4, 0) heading +x in a square room symmetric about y = 0; the mirrored world
    # reflects the cylinders in the robot's x axis (y -> -y)
    circles = [(1.2, 0.5, 0.2), (0.9, -1.1, 0.3), (-0.8, 0.7, 0.25)]
    mirrored = [(cx, -cy, r) for cx, cy, r in circles]
    scan = _raycast(0.4, 0.0, 0.0, 2.5, circles, _NoNoise())
    scan_m = _raycast(0.4, 0.0, 0.0, 2.5, mirrored, _NoNoise())
    assert not np.allclose(scan, scan_m)  # the world is not symmetric itself
    m = Mirror(STATS)
    lid = torch.from_numpy(preprocess_lidar(scan[None], STATS["lidar_mean"], STATS["lidar_std"]))
    want = preprocess_lidar(scan_m[None], STATS["lidar_mean"], STATS["lidar_std"])
    np.testing.assert_allclose(m.lidar(lid).numpy(), want, atol=1e-5)


def test_mirror_in_normalised_units_equals_normalising_the_mirrored_raw_values():
    rng = np.random.default_rng(0)
    goal = rng.normal(size=(50, 3)).astype(np.float32)
    cmd = rng.normal(size=(50, 2)).astype(np.float32)
    m = Mirror(STATS)
    g_n = torch.from_numpy(preprocess_goal(goal, STATS["goal_mean"], STATS["goal_std"]))
    c_n = torch.from_numpy(normalize_cmd(cmd, STATS["cmd_mean"], STATS["cmd_std"]))
    flip_g = goal * np.array([1, -1, -1], np.float32)
    flip_c = cmd * np.array([1, -1], np.float32)
    np.testing.assert_allclose(m.goals(g_n).numpy(), preprocess_goal(flip_g, STATS["goal_mean"], STATS["goal_std"]),
                               atol=1e-5)
    np.testing.assert_allclose(m.cmds(c_n).numpy(), normalize_cmd(flip_c, STATS["cmd_mean"], STATS["cmd_std"]),
                               atol=1e-5)
    # twice is the identity
    np.testing.assert_allclose(m.goals(m.goals(g_n)).numpy(), g_n.numpy(), atol=1e-5)


def test_apply_mirrors_only_the_flagged_rows():
    rng = np.random.default_rng(1)
    lid = torch.from_numpy(rng.normal(size=(4, 360)).astype(np.float32))
    goal = torch.from_numpy(rng.normal(size=(4, 3)).astype(np.float32))
    cmd = torch.from_numpy(rng.normal(size=(4, 2)).astype(np.float32))
    m = Mirror(STATS)
    flip = torch.tensor([True, False, True, False])
    l2, g2, c2 = m.apply(flip, lid, goal, cmd)
    for i in (1, 3):
        assert torch.equal(l2[i], lid[i]) and torch.equal(g2[i], goal[i]) and torch.equal(c2[i], cmd[i])
    for i in (0, 2):
        assert torch.equal(l2[i], lid[i, MIRROR_BEAMS]) and torch.allclose(g2[i], m.goals(goal[i:i + 1])[0])
        assert torch.allclose(c2[i], m.cmds(cmd[i:i + 1])[0])


@pytest.mark.parametrize("bad", ["-0.1", "1.5", "nan"])
def test_mirror_probability_is_validated(bad, synth_root, tmp_path):
    with pytest.raises(SystemExit):
        train.parse_args(["--model", "cnn", "--data", str(synth_root), "--out", str(tmp_path), "--mirror", bad])


@pytest.mark.parametrize("model", ["cnn", "cnn_lstm"])
def test_training_with_mirror_runs_changes_the_steps_and_is_recorded(model, train_pair):
    plain, mir, summary = train_pair(model, ["--mirror", "1.0"])
    assert np.isfinite(mir[0]["train_loss"]) and mir[0]["train_loss"] != plain[0]["train_loss"]
    assert summary["mirror"] == 1.0
