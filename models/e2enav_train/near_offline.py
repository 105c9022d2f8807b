"""The policy's command against the expert's label, binned by the closest lidar return.

Why: a guards-off collision is the last few frames of an episode, where the closest return
falls from ≈ 0.3 m to the footprint; this says whether the model has learned what the expert
does there (brake, turn harder) on frames the expert labelled (demonstrations or DAgger
rollouts, which hold the policy's own states).

    cd models
    python -m e2enav_train.near_offline --model ../models/cnn.json --split-dirs '../data/dagger/cnn/iter_5/rollouts/cnn_raw_train_dense*'

CNN only (one frame in, one command out); onnxruntime on the model's ONNX export.
"""

import argparse
import glob
import json
from pathlib import Path

import numpy as np

from .data import load_split_dir
from .preprocess import denormalize_cmd, preprocess_goal, preprocess_lidar

BINS = [(0.12, 0.2), (0.2, 0.25), (0.25, 0.3), (0.3, 0.35), (0.35, 0.5), (0.5, np.inf)]


def closest_return(lidar_raw: np.ndarray) -> np.ndarray:
    """Per frame, the smallest finite range (inf where a frame has none)."""
    return np.min(np.where(np.isfinite(lidar_raw), lidar_raw, np.inf), axis=1)


def binned(closest: np.ndarray, expert: np.ndarray, policy: np.ndarray, stop_v: float = 0.05) -> list[dict]:
    rows = []
    for lo, hi in BINS:
        m = (closest >= lo) & (closest < hi)
        if not m.any():
            continue
        e, p = expert[m], policy[m]
        rows.append({"closest_m": [lo, hi], "frames": int(m.sum()),
                     "v_expert": float(e[:, 0].mean()), "v_policy": float(p[:, 0].mean()),
                     "abs_w_expert": float(np.abs(e[:, 1]).mean()), "abs_w_policy": float(np.abs(p[:, 1]).mean()),
                     "stop_share_expert": float((e[:, 0] < stop_v).mean()), "stop_share_policy": float((p[:, 0] < stop_v).mean()),
                     "rmse_v": float(np.sqrt(((e[:, 0] - p[:, 0]) ** 2).mean())), "rmse_w": float(np.sqrt(((e[:, 1] - p[:, 1]) ** 2).mean()))})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="a CNN's model JSON (e2enav-model/1)")
    ap.add_argument("--split-dirs", required=True, help="glob of split folders (cmd.npy, lidar.npy, goal.npy …)")
    ap.add_argument("--json", default=None, help="also write the table here")
    a = ap.parse_args(argv)
    import onnxruntime as ort

    meta = json.loads(Path(a.model).read_text())
    if meta.get("kind") != "cnn":
        raise SystemExit(f"{a.model}: kind {meta.get('kind')!r}, expected 'cnn' (one frame in, one command out)")
    dirs = sorted(glob.glob(a.split_dirs))
    if not dirs:
        raise SystemExit(f"--split-dirs {a.split_dirs!r}: no folders match")
    splits = [load_split_dir(d) for d in dirs]
    lidar = np.concatenate([s.lidar_raw for s in splits])
    goal = np.concatenate([s.goal for s in splits])
    expert = np.concatenate([s.cmd for s in splits])
    n = meta["normalization"]
    sess = ort.InferenceSession(str(Path(a.model).parent / meta["onnx"]["model"]["file"]))
    names = [i.name for i in sess.get_inputs()]
    x = preprocess_lidar(lidar, n["lidar_mean"], n["lidar_std"])
    g = preprocess_goal(goal, n["goal_mean"], n["goal_std"])
    out = np.stack([sess.run(None, {names[0]: x[i:i + 1], names[1]: g[i:i + 1]})[0][0] for i in range(len(expert))])
    policy = denormalize_cmd(out, n["cmd_mean"], n["cmd_std"])
    rows = binned(closest_return(lidar), expert, policy)
    print(f"{len(expert)} frames from {len(dirs)} folders; model {a.model}")
    print("closest return   frames  v expert / policy   |w| expert / policy   stop share expert / policy   RMSE v / w")
    for r in rows:
        lo, hi = r["closest_m"]
        print(f"[{lo:.2f}, {hi:.2f}) m {r['frames']:8d}      {r['v_expert']:.3f} / {r['v_policy']:.3f}"
              f"         {r['abs_w_expert']:.2f} / {r['abs_w_policy']:.2f}"
              f"                  {r['stop_share_expert']:.2f} / {r['stop_share_policy']:.2f}      {r['rmse_v']:.3f} / {r['rmse_w']:.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps({"model": a.model, "split_dirs": a.split_dirs, "frames": len(expert), "bins": rows}, indent=1))


if __name__ == "__main__":
    main()
