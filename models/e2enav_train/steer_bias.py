"""Under-steering check on hard manoeuvres (|omega_expert| >= 0.8 rad/s), where the thesis's CNN
under-steered: the ratio of mean |omega| predicted to mean |omega| of the expert, and the mean
signed error in the expert's turning direction (negative = under-steering), per model and split.

    python -m e2enav_train.steer_bias --data ../data/default [--splits eval1,eval2]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .common import set_threads
from .data import load_split, prepare
from .predict import predict_onnx
from .preprocess import denormalize_cmd

MODELS = Path(__file__).resolve().parent.parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--splits", default="eval1,eval2")
    ap.add_argument("--out", default=None, help="JSON output")
    a = ap.parse_args()
    set_threads(2)
    rows = []
    for kind in ("cnn", "cnn_lstm"):
        meta = json.loads((MODELS / f"{kind}.json").read_text())
        files = {role: str(MODELS / spec["file"]) for role, spec in meta["onnx"].items()}
        n = meta["normalization"]
        for split in a.splits.split(","):
            s = load_split(a.data, split)
            prep = prepare(s, n)
            pred = denormalize_cmd(predict_onnx(kind, files, prep), n["cmd_mean"], n["cmd_std"])
            w_exp, w_pred = s.cmd[:, 1].astype(np.float64), pred[:, 1].astype(np.float64)
            hard = np.abs(w_exp) >= 0.8
            ratio = float(np.abs(w_pred[hard]).mean() / np.abs(w_exp[hard]).mean())
            signed = float((np.sign(w_exp[hard]) * (w_pred[hard] - w_exp[hard])).mean())
            wrong_dir = float((np.sign(w_pred[hard]) != np.sign(w_exp[hard])).mean())
            rows.append({"model": kind, "split": split, "hard_frames": int(hard.sum()), "abs_omega_ratio": ratio,
                         "mean_signed_error_rad_s": signed, "wrong_direction_share": wrong_dir})
            print(f"{kind:<9} {split:<6} hard frames {hard.sum():>5}: |ω| pred/expert {ratio:.3f}, "
                  f"signed error {signed:+.3f} rad/s, wrong direction {wrong_dir:.3%}")
    if a.out:
        Path(a.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
