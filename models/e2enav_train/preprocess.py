"""Preprocessing shared by training, export and (re-implemented exactly) the Rust runtime.

Everything here is float32 arithmetic on float32 inputs, with the statistics cast to float32 first:

    valid(r)   := isfinite(r) and range_min <= r <= range_max          (range_min=0.12, range_max=3.5)
    lidar'(r)  := r if valid(r) else -1.0                               (NO_RETURN_SENTINEL)
    lidar_n    := (lidar' - lidar_mean) / lidar_std                     (ONE scalar mean/std, all beams)
    goal_n[k]  := (goal[k] - goal_mean[k]) / goal_std[k]                (k = x, y, theta; robot frame)
    cmd_n[k]   := (cmd[k] - cmd_mean[k]) / cmd_std[k]                   (k = v, omega; network target)
    cmd[k]     := cmd_n[k] * cmd_std[k] + cmd_mean[k]                   (runtime de-normalisation)

Statistics are computed on the *training* split in float64 (lidar stats after the sentinel
substitution) and stored as plain floats in the model metadata JSON.
Note 0.0 (the real LDS-01 driver's "no return") is < range_min, so it becomes the sentinel too.
"""
from __future__ import annotations

import numpy as np

BEAMS = 360
ANGLE_MIN = 0.0
ANGLE_INCREMENT = 0.017453292  # 2*pi/360 as stored in meta.json
RANGE_MIN = 0.12
RANGE_MAX = 3.5
NO_RETURN_SENTINEL = -1.0
V_MAX = 0.22
W_MAX = 2.84


def lidar_substitute(raw: np.ndarray, range_min: float = RANGE_MIN, range_max: float = RANGE_MAX) -> np.ndarray:
    """Raw ranges (any shape, metres) -> float32 with invalid beams replaced by the sentinel -1.0."""
    r = np.asarray(raw, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r) & (r >= np.float32(range_min)) & (r <= np.float32(range_max))
    return np.where(valid, r, np.float32(NO_RETURN_SENTINEL)).astype(np.float32)


def preprocess_lidar(raw: np.ndarray, mean: float, std: float,
                     range_min: float = RANGE_MIN, range_max: float = RANGE_MAX) -> np.ndarray:
    """Raw ranges [..., 360] -> normalised network input (float32)."""
    x = lidar_substitute(raw, range_min, range_max)
    return ((x - np.float32(mean)) / np.float32(std)).astype(np.float32)


def preprocess_goal(goal: np.ndarray, mean, std) -> np.ndarray:
    g = np.asarray(goal, dtype=np.float32)
    return ((g - np.asarray(mean, np.float32)) / np.asarray(std, np.float32)).astype(np.float32)


def normalize_cmd(cmd: np.ndarray, mean, std) -> np.ndarray:
    c = np.asarray(cmd, dtype=np.float32)
    return ((c - np.asarray(mean, np.float32)) / np.asarray(std, np.float32)).astype(np.float32)


def denormalize_cmd(cmd_n: np.ndarray, mean, std) -> np.ndarray:
    c = np.asarray(cmd_n, dtype=np.float32)
    return (c * np.asarray(std, np.float32) + np.asarray(mean, np.float32)).astype(np.float32)


def _safe_std(s):
    s = np.asarray(s, dtype=np.float64)
    return np.where(s > 1e-12, s, 1.0)


def compute_stats(lidar_raw: np.ndarray, goal: np.ndarray, cmd: np.ndarray,
                  range_min: float = RANGE_MIN, range_max: float = RANGE_MAX,
                  chunk: int = 65536) -> dict:
    """Normalisation statistics (float64 accumulation) from a training split. Returns the
    metadata "normalization" dict with plain Python floats."""
    n = lidar_raw.shape[0]
    s1 = 0.0
    s2 = 0.0
    cnt = 0
    for i in range(0, n, chunk):
        x = lidar_substitute(lidar_raw[i:i + chunk], range_min, range_max).astype(np.float64)
        s1 += float(x.sum())
        cnt += x.size
    mean = s1 / max(cnt, 1)
    for i in range(0, n, chunk):
        x = lidar_substitute(lidar_raw[i:i + chunk], range_min, range_max).astype(np.float64)
        s2 += float(((x - mean) ** 2).sum())
    std = float(np.sqrt(s2 / max(cnt, 1)))
    g = np.asarray(goal, dtype=np.float64)
    c = np.asarray(cmd, dtype=np.float64)
    return {
        "lidar_mean": float(mean),
        "lidar_std": float(std if std > 1e-12 else 1.0),
        "goal_mean": [float(v) for v in g.mean(axis=0)],
        "goal_std": [float(v) for v in _safe_std(g.std(axis=0))],
        "cmd_mean": [float(v) for v in c.mean(axis=0)],
        "cmd_std": [float(v) for v in _safe_std(c.std(axis=0))],
    }


def identity_stats() -> dict:
    return {"lidar_mean": 0.0, "lidar_std": 1.0, "goal_mean": [0.0, 0.0, 0.0], "goal_std": [1.0, 1.0, 1.0],
            "cmd_mean": [0.0, 0.0], "cmd_std": [1.0, 1.0]}
