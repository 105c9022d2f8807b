"""How a blend of the CNN-LSTM and the CNN (`policy.cnn_blend`) errs against the expert's labels,
binned by the closest lidar return, for a range of CNN weights.

Why: two networks trained on the same labels err partly independently, so the mean of their
commands can err less than either. This measures it offline on frames the expert labelled —
best on DAgger rollouts of the deployed CNN-LSTM, which hold the states it drives itself into.
Deployment semantics: the CNN-LSTM's window is the last 8 frames of the episode (first frame
repeated before the start, `predict.predict_onnx`), and the first 7 frames of each episode are left out (the runtime's
start-up CNN drives them, blend or not). onnxruntime on the ONNX exports, one thread.
The closest return is `data.closest_return` (beams outside the lidar's range do not count).

    cd models
    python -m e2enav_train.blend_offline --cnn ../models/cnn.json --cnn-lstm ../models/cnn_lstm.json \\
        --split-dirs '../data/dagger_pg/cnn_lstm/iter_6/rollouts/*'
"""
from __future__ import annotations

import argparse
import glob
import json
from pathlib import Path

import numpy as np

from .data import closest_return, load_split_dir, prepare
from .nets import SEQ_LEN
from .predict import predict_onnx
from .preprocess import denormalize_cmd

BINS = [(0.12, 0.15), (0.15, 0.2), (0.2, 0.3), (0.3, 0.5), (0.5, np.inf)]
WEIGHTS = (0.0, 0.25, 0.5, 0.75, 1.0)


def commands(cnn_json: Path, lstm_json: Path, split) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(CNN commands, CNN-LSTM commands, start-up mask) in m/s and rad/s for one split, each model
    on its own normalisation (predict.predict_onnx: the deployment windows)."""
    out = []
    for p, kind, roles in ((cnn_json, "cnn", ("model",)), (lstm_json, "cnn_lstm", ("extractor", "head"))):
        meta = json.loads(Path(p).read_text())
        if meta.get("kind") != kind:
            raise SystemExit(f"{p}: kind {meta.get('kind')!r}, expected {kind!r}")
        n = meta["normalization"]
        files = {r: Path(p).parent / meta["onnx"][r]["file"] for r in roles}
        out.append(denormalize_cmd(predict_onnx(kind, files, prepare(split, n)), n["cmd_mean"], n["cmd_std"]))
    startup = np.zeros(split.n, bool)
    for a, b in split.episode_bounds():
        startup[a:min(a + SEQ_LEN - 1, b)] = True
    return out[0], out[1], startup


def table(closest: np.ndarray, expert: np.ndarray, cnn: np.ndarray, lstm: np.ndarray, weights=WEIGHTS) -> list[dict]:
    """Per closest-return bin: frames, RMSE of v and ω per CNN weight (0 = the CNN-LSTM alone,
    1 = the CNN alone), and how often the blend turns the expert's way."""
    rows = []
    for lo, hi in BINS:
        m = (closest >= lo) & (closest < hi)
        if not m.any():
            continue
        blend = {w: (1 - w) * lstm[m] + w * cnn[m] for w in weights}
        rows.append({"closest_m": [lo, hi], "frames": int(m.sum()),
                     "rmse_v": {str(w): float(np.sqrt(((b[:, 0] - expert[m, 0]) ** 2).mean())) for w, b in blend.items()},
                     "rmse_w": {str(w): float(np.sqrt(((b[:, 1] - expert[m, 1]) ** 2).mean())) for w, b in blend.items()},
                     "turn_agrees": {str(w): float((np.sign(b[:, 1]) == np.sign(expert[m, 1])).mean()) for w, b in blend.items()},
                     "mean_abs_w_gap": float(np.abs(cnn[m, 1] - lstm[m, 1]).mean())})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cnn", required=True, help="the CNN's model JSON (the start-up CNN)")
    ap.add_argument("--cnn-lstm", required=True, help="the CNN-LSTM's model JSON")
    ap.add_argument("--split-dirs", required=True, action="append", help="glob of split folders; repeatable")
    ap.add_argument("--json", default=None, help="also write the table here")
    a = ap.parse_args(argv)
    dirs = sorted(d for g in a.split_dirs for d in glob.glob(g))
    if not dirs:
        raise SystemExit(f"--split-dirs {a.split_dirs!r}: no folders match")
    parts = []
    for d in dirs:
        s = load_split_dir(d)
        c, l, st = commands(Path(a.cnn), Path(a.cnn_lstm), s)
        parts.append((closest_return(s.lidar_raw, s.range_min, s.range_max), s.cmd, c, l, st))
    closest, expert, cnn, lstm, startup = (np.concatenate(x) for x in zip(*parts))
    keep = ~startup
    rows = table(closest[keep], expert[keep], cnn[keep], lstm[keep])
    print(f"{len(expert)} frames ({int(keep.sum())} after each episode's first {SEQ_LEN - 1}) from {len(dirs)} folders")
    print("closest return   frames   ω RMSE by CNN weight " + " / ".join(str(w) for w in WEIGHTS)
          + "   v RMSE (same weights)   turns the expert's way   mean |ω_cnn − ω_lstm|")
    for r in rows:
        lo, hi = r["closest_m"]
        f = lambda d, p: " / ".join(f"{d[str(w)]:.{p}f}" for w in WEIGHTS)
        print(f"[{lo:.2f}, {hi:.2f}) m {r['frames']:7d}   {f(r['rmse_w'], 3)}   {f(r['rmse_v'], 3)}   {f(r['turn_agrees'], 2)}   {r['mean_abs_w_gap']:.3f}")
    if a.json:
        Path(a.json).write_text(json.dumps({"cnn": a.cnn, "cnn_lstm": a.cnn_lstm, "split_dirs": a.split_dirs, "folders": len(dirs),
                                            "frames": int(keep.sum()), "bins": rows}, indent=1))


if __name__ == "__main__":
    main()
