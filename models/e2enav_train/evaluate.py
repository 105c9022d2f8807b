"""Offline evaluation of the exported models (thesis Figs 2.13, 2.15/3.7, 2.16/3.8, loss curves).

    python -m e2enav_train.evaluate --data ../data/default --out eval_out [--runs runs]

Uses onnxruntime on the exported models in --models (default models/) with their metadata's
normalisation (``--backend torch --runs runs`` uses runs/<kind>/best.pt instead). Writes to --out:
  error_stats.png     box plots + histograms of |v err| and |omega err| per split and model
  eval2_trace_<m>.png predicted vs expert omega (top) and v (bottom) over 700 eval2 frames
  loss_curves.png     train / eval1 loss per epoch from runs/<kind>/log.json
  omega_hist_train.png histogram of the training split's expert omega
  metrics.json, metrics.md  normalised MSE per split vs the thesis (CNN 0.57, CNN-LSTM 0.37 on
                      validation = eval1), omega RMSE on hard-manoeuvre (|omega_expert| >= 0.8) and
                      start-up (step < 8) frames, v/omega RMSE and MAE in physical units.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .common import MODELS_DIR, set_threads
from .data import SPLITS, load_split, prepare
from .predict import predict_onnx, predict_torch
from .preprocess import denormalize_cmd

THESIS_VAL_MSE = {"cnn": 0.57, "cnn_lstm": 0.37}
NAMES = {"cnn": "CNN", "cnn_lstm": "CNN-LSTM"}
HARD_TURN = 0.8


def evaluate_split(pred, prep, split) -> dict:
    """pred: de-normalised [N,2]; prep.target normalised; split.cmd physical."""
    err = pred - split.cmd
    hard = np.abs(split.cmd[:, 1]) >= HARD_TURN
    start = split.step < 8

    def rmse(x):
        return float(np.sqrt(np.mean(x ** 2))) if len(x) else None

    return {"frames": split.n,
            "rmse_v": rmse(err[:, 0]), "rmse_omega": rmse(err[:, 1]),
            "mae_v": float(np.abs(err[:, 0]).mean()), "mae_omega": float(np.abs(err[:, 1]).mean()),
            "hard_frames": int(hard.sum()), "rmse_omega_hard": rmse(err[hard, 1]),
            "startup_frames": int(start.sum()), "rmse_omega_startup": rmse(err[start, 1]),
            "rmse_v_startup": rmse(err[start, 0])}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", default="eval_out")
    ap.add_argument("--models", default=str(MODELS_DIR))
    ap.add_argument("--runs", default="runs", help="dir with <kind>/log.json (and best.pt for --backend torch)")
    ap.add_argument("--backend", choices=["onnx", "torch"], default="onnx")
    ap.add_argument("--kinds", default="cnn,cnn_lstm")
    ap.add_argument("--max-frames", type=int, default=None, help="cap frames per split")
    ap.add_argument("--train-frames", type=int, default=25000, help="cap frames of the train split (0: all)")
    ap.add_argument("--trace-frames", type=int, default=700)
    a = ap.parse_args(argv)
    set_threads(2)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    md, runs = Path(a.models), Path(a.runs)
    splits = {}
    for s in SPLITS:
        try:
            cap = a.max_frames
            if s == "train" and a.train_frames:
                cap = min(cap or a.train_frames, a.train_frames)
            splits[s] = load_split(a.data, s, cap)
        except FileNotFoundError:
            print(f"no split {s} in {a.data}; skipped")
    kinds = [k for k in a.kinds.split(",") if (md / f"{k}.json").exists() or a.backend == "torch"]
    results, preds = {}, {}
    for k in kinds:
        if a.backend == "onnx":
            meta = json.loads((md / f"{k}.json").read_text())
            st = meta["normalization"]
            files = {c: md / e["file"] for c, e in meta["onnx"].items()}
            trained = meta.get("trained")
        else:
            import torch
            from .nets import build_model
            ck = torch.load(runs / k / "best.pt", map_location="cpu", weights_only=False)
            model = build_model(ck["config"])
            model.load_state_dict(ck["model"])
            st, trained = ck["stats"], True
        results[k] = {"trained": trained, "splits": {}}
        preds[k] = {}
        for s, sp in splits.items():
            prep = prepare(sp, st)
            pn = predict_onnx(k, files, prep) if a.backend == "onnx" else predict_torch(model, prep, 512)
            p = denormalize_cmd(pn, st["cmd_mean"], st["cmd_std"])
            se = (pn - prep.target) ** 2
            r = {"mse_norm": float(se.mean()), "mse_norm_v": float(se[:, 0].mean()),
                 "mse_norm_omega": float(se[:, 1].mean()), **evaluate_split(p, prep, sp)}
            results[k]["splits"][s] = r
            preds[k][s] = p
            print(f"{NAMES[k]:8s} {s:5s}: normalised MSE {r['mse_norm']:.4f} (v {r['mse_norm_v']:.4f}, "
                  f"omega {r['mse_norm_omega']:.4f}); omega RMSE hard {r['rmse_omega_hard']} start-up "
                  f"{r['rmse_omega_startup']}", flush=True)
        results[k]["thesis_val_mse"] = THESIS_VAL_MSE[k]

    # ---- error statistics (Figs 2.15 / 3.7)
    if preds:
        fig, ax = plt.subplots(2, 2 * len(preds), figsize=(6 * len(preds), 7), squeeze=False)
        for j, k in enumerate(preds):
            for c, (lab, unit) in enumerate((("v", "m/s"), ("omega", "rad/s"))):
                errs = [np.abs(preds[k][s][:, c] - splits[s].cmd[:, c]) for s in preds[k]]
                a0 = ax[0, 2 * j + c]
                a0.boxplot(errs, showfliers=True, flierprops={"markersize": 2})
                a0.set_xticks(range(1, len(errs) + 1), list(preds[k]))
                a0.set_title(f"{NAMES[k]}: |{lab} error| ({unit})")
                a1 = ax[1, 2 * j + c]
                for s, e in zip(preds[k], errs):
                    a1.hist(e, bins=50, histtype="step", density=True, label=s)
                a1.set_yscale("log")
                a1.set_xlabel(f"|{lab} error| ({unit})")
                a1.legend()
        fig.tight_layout()
        fig.savefig(out / "error_stats.png", dpi=110)
        plt.close(fig)

    # ---- eval2 traces (Figs 2.16 / 3.8)
    if "eval2" in splits:
        sp = splits["eval2"]
        n = min(a.trace_frames, sp.n)
        t = np.arange(n)
        for k in preds:
            fig, ax = plt.subplots(2, 1, figsize=(12, 6), sharex=True)
            for i, (lab, unit) in enumerate(((1, "omega (rad/s)"), (0, "v (m/s)"))):
                ax[i].plot(t, sp.cmd[:n, lab], label="expert", lw=1)
                ax[i].plot(t, preds[k]["eval2"][:n, lab], label=NAMES[k], lw=1)
                ax[i].set_ylabel(unit)
                ax[i].legend(loc="upper right")
            ax[1].set_xlabel("eval2 frame (5 Hz)")
            ax[0].set_title(f"{NAMES[k]}: predicted vs expert commands, {n} eval2 frames")
            fig.tight_layout()
            fig.savefig(out / f"eval2_trace_{k}.png", dpi=110)
            plt.close(fig)

    # ---- loss curves
    logs = {k: runs / k / "log.json" for k in ("cnn", "cnn_lstm") if (runs / k / "log.json").exists()}
    if logs:
        fig, ax = plt.subplots(1, len(logs), figsize=(6 * len(logs), 4), squeeze=False)
        for j, (k, p) in enumerate(logs.items()):
            h = json.loads(p.read_text())
            ep = [r["epoch"] for r in h]
            ax[0, j].plot(ep, [r["train_loss"] for r in h], label="train")
            ax[0, j].plot(ep, [r["val_loss"] for r in h], label="eval1 (validation)")
            if "val_loss_all_steps" in h[0]:
                ax[0, j].plot(ep, [r["val_loss_all_steps"] for r in h], "--", label="eval1, all 8 steps")
            ax[0, j].axhline(THESIS_VAL_MSE[k], color="gray", ls=":", label=f"thesis val {THESIS_VAL_MSE[k]}")
            ax[0, j].set_xlabel("epoch")
            ax[0, j].set_ylabel("normalised MSE")
            ax[0, j].set_title(NAMES[k])
            ax[0, j].legend()
        fig.tight_layout()
        fig.savefig(out / "loss_curves.png", dpi=110)
        plt.close(fig)

    # ---- omega histogram of the training data (Fig 2.13), whole split
    if "train" in splits:
        fig, ax = plt.subplots(figsize=(7, 4))
        w = np.asarray(np.load(Path(a.data) / "train" / "cmd.npy", mmap_mode="r")[:, 1])
        ax.hist(w, bins=np.linspace(-2.84, 2.84, 58))
        ax.set_yscale("log")
        ax.set_xlabel("expert omega (rad/s)")
        ax.set_ylabel("frames")
        frac = float(np.mean(np.abs(w) >= HARD_TURN))
        ax.set_title(f"training omega, {len(w)} frames; |omega| >= {HARD_TURN}: {100 * frac:.1f}%")
        fig.tight_layout()
        fig.savefig(out / "omega_hist_train.png", dpi=110)
        plt.close(fig)

    # ---- tables
    (out / "metrics.json").write_text(json.dumps(results, indent=1))
    lines = ["| model | trained | split | frames | normalised MSE | thesis (val) | MSE v | MSE omega | "
             "RMSE v (m/s) | RMSE omega (rad/s) | omega RMSE hard (n) | omega RMSE start-up (n) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def f(x):
        return "-" if x is None else f"{x:.4f}"

    for k, r in results.items():
        for s, m in r["splits"].items():
            th = f"{THESIS_VAL_MSE[k]:.2f}" if s == "eval1" else ""
            lines.append(f"| {NAMES[k]} | {r['trained']} | {s} | {m['frames']} | {f(m['mse_norm'])} | {th} | "
                         f"{f(m['mse_norm_v'])} | {f(m['mse_norm_omega'])} | {f(m['rmse_v'])} | {f(m['rmse_omega'])} | "
                         f"{f(m['rmse_omega_hard'])} ({m['hard_frames']}) | "
                         f"{f(m['rmse_omega_startup'])} ({m['startup_frames']}) |")
    lines.append("")
    lines.append("Normalised MSE = mean over (v, omega) of the squared error of the z-scored command, per frame "
                 "with deployment semantics (CNN-LSTM: last step of the 8-frame window). The thesis reports its "
                 "validation split (here eval1). Hard manoeuvre: |omega_expert| >= 0.8 rad/s; start-up: step < 8.")
    (out / "metrics.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out}/: " + ", ".join(sorted(p.name for p in out.iterdir())))
    return results


if __name__ == "__main__":
    main()
