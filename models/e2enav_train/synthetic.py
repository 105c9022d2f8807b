"""Tiny synthetic dataset in the simulator's on-disk format (for tests and smoke runs only).

    python -m e2enav_train.synthetic --out ../data/synthetic --frames 400 --seed 0

A square room with random circular obstacles, an analytic ray-caster (inf beyond range_max, a few
random drop-outs), a crude goal-seeking/obstacle-avoiding expert, 5 Hz frames.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from .preprocess import ANGLE_INCREMENT, BEAMS, RANGE_MAX, RANGE_MIN, V_MAX, W_MAX

DT = 0.2
ANGLES = (np.arange(BEAMS) * ANGLE_INCREMENT).astype(np.float64)


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _raycast(px, py, yaw, half, circles, rng):
    ang = yaw + ANGLES
    dx, dy = np.cos(ang), np.sin(ang)
    t = np.full(BEAMS, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for wall, d, p in ((half, dx, px), (-half, dx, px), (half, dy, py), (-half, dy, py)):
            tw = (wall - p) / d
            t = np.where((tw > 0) & np.isfinite(tw), np.minimum(t, tw), t)
    for cx, cy, r in circles:
        ox, oy = px - cx, py - cy
        b = ox * dx + oy * dy
        c = ox * ox + oy * oy - r * r
        disc = b * b - c
        with np.errstate(invalid="ignore"):
            tc = -b - np.sqrt(disc)
        ok = (disc >= 0) & (tc > 0)
        t = np.where(ok, np.minimum(t, tc), t)
    t = t + rng.normal(0, 0.01, BEAMS)
    t = np.where(t > RANGE_MAX, np.inf, t)
    drop = rng.random(BEAMS) < 0.01
    t = np.where(drop, np.inf, t)
    return t.astype(np.float32)


def _expert(scan, gx, gy):
    a = math.atan2(gy, gx)
    dist = math.hypot(gx, gy)
    valid = np.isfinite(scan) & (scan >= RANGE_MIN)
    r = np.where(valid, scan, RANGE_MAX)
    # repulsion from close obstacles in the front half
    front = np.concatenate([np.arange(0, 60), np.arange(300, 360)])
    rf = r[front]
    ang = ANGLES[front]
    ang = np.where(ang > math.pi, ang - 2 * math.pi, ang)
    push = np.sum(np.where(rf < 0.6, -np.sign(ang) * (0.6 - rf), 0.0))
    w = float(np.clip(1.5 * a + 2.0 * push, -W_MAX, W_MAX))
    v = V_MAX * max(0.0, math.cos(a)) * min(1.0, dist / 0.5) * min(1.0, max(0.0, (rf.min() - 0.15) / 0.4))
    return float(np.clip(v, -V_MAX, V_MAX)), w


def generate_split(n_frames, worlds, rng, ep_offset=0):
    cols = {k: [] for k in ("lidar", "goal", "cmd", "velocity", "episode", "step", "sim_time", "world", "flags")}
    ep = ep_offset
    total = 0
    while total < n_frames:
        wi = int(rng.integers(len(worlds)))
        half = 1.6 + 0.3 * wi
        circles = [(rng.uniform(-half + 0.4, half - 0.4), rng.uniform(-half + 0.4, half - 0.4),
                    rng.uniform(0.1, 0.3)) for _ in range(3 + wi)]

        def free(x, y):
            return all(math.hypot(x - cx, y - cy) > r + 0.25 for cx, cy, r in circles)

        while True:
            px, py = rng.uniform(-half + 0.3, half - 0.3, 2)
            gxw, gyw = rng.uniform(-half + 0.3, half - 0.3, 2)
            if free(px, py) and free(gxw, gyw) and math.hypot(px - gxw, py - gyw) > 1.0:
                break
        yaw = rng.uniform(-math.pi, math.pi)
        gyaw = rng.uniform(-math.pi, math.pi)
        steps = int(rng.integers(20, 80))
        vel = (0.0, 0.0)  # every episode starts at rest; then the last command executed
        for s in range(min(steps, n_frames - total)):
            scan = _raycast(px, py, yaw, half, circles, rng)
            if s == 3:
                scan[int(rng.integers(BEAMS))] = 0.0  # real-driver style no return
            dxw, dyw = gxw - px, gyw - py
            gx = math.cos(yaw) * dxw + math.sin(yaw) * dyw
            gy = -math.sin(yaw) * dxw + math.cos(yaw) * dyw
            gth = _wrap(gyaw - yaw)
            v, w = _expert(scan, gx, gy)
            valid = np.isfinite(scan) & (scan >= RANGE_MIN) & (scan <= RANGE_MAX)
            mn = float(scan[valid].min()) if valid.any() else np.inf
            flags = (1 if abs(w) >= 0.8 else 0) | (2 if s < 8 else 0) | (4 if mn < 0.35 else 0)
            cols["lidar"].append(scan)
            cols["goal"].append([gx, gy, gth])
            cols["cmd"].append([v, w])
            cols["velocity"].append(list(vel))
            vel = (v, w)
            cols["episode"].append(ep)
            cols["step"].append(s)
            cols["sim_time"].append(s * DT)
            cols["world"].append(wi)
            cols["flags"].append(flags)
            yaw = _wrap(yaw + w * DT)
            px += v * math.cos(yaw) * DT
            py += v * math.sin(yaw) * DT
            total += 1
            if math.hypot(gx, gy) < 0.1:
                break
        ep += 1
    return cols, ep - ep_offset


def write_split(path: Path, cols, worlds, episodes, seed):
    path.mkdir(parents=True, exist_ok=True)
    dtypes = {"lidar": np.float32, "goal": np.float32, "cmd": np.float32, "velocity": np.float32, "episode": np.int32, "step": np.int32,
              "sim_time": np.float32, "world": np.uint8, "flags": np.uint8}
    for k, dt in dtypes.items():
        np.save(path / f"{k}.npy", np.asarray(cols[k], dtype=dt))
    meta = {"worlds": worlds, "frames": len(cols["step"]), "episodes": episodes, "seed": seed,
            "lidar": {"beams": BEAMS, "angle_min": 0.0, "angle_increment": ANGLE_INCREMENT,
                      "range_min": RANGE_MIN, "range_max": RANGE_MAX}}
    (path / "meta.json").write_text(json.dumps(meta, indent=1))


def generate(out: Path, frames: int = 400, seed: int = 0, eval_frames: int | None = None):
    rng = np.random.default_rng(seed)
    eval_frames = eval_frames or max(frames // 4, 60)
    for split, n, worlds in (("train", frames, ["synth_room_a", "synth_room_b"]),
                             ("eval1", eval_frames, ["synth_room_c"]),
                             ("eval2", eval_frames, ["synth_room_d"])):
        cols, eps = generate_split(n, worlds, rng)
        write_split(out / split, cols, worlds, eps, seed)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="../data/synthetic")
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--eval-frames", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    generate(Path(a.out), a.frames, a.seed, a.eval_frames)
    print(f"wrote synthetic dataset to {a.out}")


if __name__ == "__main__":
    main()
