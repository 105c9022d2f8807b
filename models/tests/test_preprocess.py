import json
from pathlib import Path

import numpy as np

from e2enav_train.preprocess import (compute_stats, denormalize_cmd, lidar_substitute, normalize_cmd,
                                     preprocess_lidar)

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"


def test_invalid_ranges_become_sentinel():
    raw = np.array([np.inf, -np.inf, np.nan, 0.0, 0.05, 0.1199, 0.12, 1.0, 3.5, 3.5001, 3.6, -0.5, 100.0],
                   dtype=np.float32)
    out = lidar_substitute(raw)
    exp = np.array([-1, -1, -1, -1, -1, -1, np.float32(0.12), 1.0, 3.5, -1, -1, -1, -1], dtype=np.float32)
    np.testing.assert_array_equal(out, exp)


def test_boundaries_compared_in_float32():
    # float32(0.12) < 0.12 in float64: the comparison must be done in float32 to keep it valid
    r = np.float32(0.12)
    assert float(r) < 0.12
    assert lidar_substitute(np.array([r]))[0] == r


def test_normalisation_scalar_and_roundtrip():
    raw = np.array([[1.0, np.inf, 2.0]], np.float32)
    x = preprocess_lidar(raw, 0.5, 2.0)
    np.testing.assert_allclose(x, [[0.25, -0.75, 0.75]])
    cmd = np.array([[0.1, -1.0], [0.2, 2.0]], np.float32)
    m, s = [0.1, 0.05], [0.05, 1.2]
    np.testing.assert_allclose(denormalize_cmd(normalize_cmd(cmd, m, s), m, s), cmd, atol=1e-6)


def test_stats_after_sentinel():
    raw = np.array([[1.0, np.inf], [3.0, 0.0]], np.float32)
    st = compute_stats(raw, np.zeros((2, 3), np.float32), np.zeros((2, 2), np.float32))
    vals = np.array([1.0, -1.0, 3.0, -1.0])
    assert abs(st["lidar_mean"] - vals.mean()) < 1e-12
    assert abs(st["lidar_std"] - vals.std()) < 1e-12
    assert st["goal_std"] == [1.0, 1.0, 1.0]  # zero std guarded


def _decode(raw):
    return np.array([[float(v) for v in row] for row in raw], np.float32)  # float("inf"/"nan") works


def test_fixture_preprocessing_consistent():
    for name in ("cnn_reference.json", "cnn_lstm_reference.json"):
        j = json.loads((FIXTURES / name).read_text())
        raw = _decode(j["raw_lidar"])
        assert np.isinf(raw).any() and np.isnan(raw).any() and (raw == 0).any()
        st = j["normalization"]
        np.testing.assert_array_equal(preprocess_lidar(raw, st["lidar_mean"], st["lidar_std"]),
                                      np.array(j["lidar_norm"], np.float32))
