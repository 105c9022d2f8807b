"""onnxruntime vs PyTorch parity on held-out frames (eval2 by default; synthetic if no data).

    python -m e2enav_train.parity --ckpt runs/cnn --ckpt runs/cnn_lstm --data ../data/default
    python -m e2enav_train.parity --random-init --seed 0            # the random-init export

Reads the exported ONNX files + metadata from --models (default models/), checks the sha256 in the
metadata, preprocesses frames with the metadata's normalisation, compares per component, prints a
table and writes JSON (--json, default <models>/parity.json).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from .common import MODELS_DIR, seed_all, set_threads, sha256_file
from .data import Prepared, Split, load_split, prepare
from .export import load_checkpoint, ort_session
from .nets import DeployHead, SEQ_LEN, build_model, default_config
from .predict import predict_onnx, predict_torch
from .preprocess import denormalize_cmd


def _frames(data, split, max_frames, seed) -> Split:
    if data:
        try:
            return load_split(data, split, max_frames)
        except FileNotFoundError:
            pass
    from .synthetic import generate_split
    cols, _ = generate_split(max_frames or 500, ["synth"], np.random.default_rng(seed + 99))
    n = len(cols["step"])
    return Split("synthetic", {}, np.asarray(cols["lidar"], np.float32), np.asarray(cols["goal"], np.float32),
                 np.asarray(cols["cmd"], np.float32), np.asarray(cols["episode"]), np.asarray(cols["step"]),
                 np.zeros(n, np.uint8), np.zeros(n, np.uint8), np.zeros(n, np.float32))


def _model_for(kind, ckpts, random_init, seed):
    if random_init:
        seed_all(seed)
        return build_model(default_config(kind))
    for c in ckpts:
        ck = load_checkpoint(c)
        if ck["config"]["kind"] == kind:
            m = build_model(ck["config"])
            m.load_state_dict(ck["model"])
            return m
    return None


def check(kind: str, meta: dict, models_dir: Path, model, split: Split) -> list:
    rows = []
    for comp, e in meta["onnx"].items():
        ok = sha256_file(models_dir / e["file"]) == e["sha256"]
        rows.append({"model": kind, "check": f"sha256 {e['file']}", "frames": 0, "max_abs_err": 0.0 if ok else None,
                     "ok": ok})
    st = meta["normalization"]
    prep: Prepared = prepare(split, st)
    model.eval()
    files = {k: models_dir / v["file"] for k, v in meta["onnx"].items()}
    n = split.n
    if kind == "cnn_lstm":
        with torch.no_grad():
            f_t = model.extractor(torch.from_numpy(prep.lidar), torch.from_numpy(prep.goal)).numpy()
        se = ort_session(files["extractor"])
        f_o = np.concatenate([se.run(None, {"lidar": prep.lidar[i:i + 256], "goal": prep.goal[i:i + 256]})[0]
                              for i in range(0, n, 256)])
        rows.append({"model": kind, "check": "extractor features (ort vs torch)", "frames": n,
                     "max_abs_err": float(np.abs(f_o - f_t).max())})
        # head on identical (torch) features: ORT deployment head vs the full bidirectional torch head
        sh = ort_session(files["head"])
        errs, errs_split = [], []
        deploy = DeployHead(model.head).eval()
        for s0, e0 in split.episode_bounds():
            idx = np.stack([np.maximum(np.arange(t - SEQ_LEN + 1, t + 1), s0) for t in range(s0, e0)])
            w = torch.from_numpy(f_t[idx])
            with torch.no_grad():
                full = model.head(w)[:, -1].numpy()
                dep = deploy(w).numpy()
            o = np.concatenate([sh.run(None, {"features": f_t[i][None]})[0] for i in idx])
            errs.append(np.abs(o - full).max())
            errs_split.append(np.abs(dep - full).max())
        rows.append({"model": kind, "check": "head (ort deploy head vs torch BiLSTM)", "frames": n,
                     "max_abs_err": float(max(errs))})
        rows.append({"model": kind, "check": "head split (torch deploy vs BiLSTM)", "frames": n,
                     "max_abs_err": float(max(errs_split))})
    t = predict_torch(model, prep, 512)
    o = predict_onnx(kind, files, prep)
    rows.append({"model": kind, "check": "end-to-end cmd_norm", "frames": n, "max_abs_err": float(np.abs(o - t).max())})
    d = np.abs(denormalize_cmd(o, st["cmd_mean"], st["cmd_std"]) - denormalize_cmd(t, st["cmd_mean"], st["cmd_std"]))
    rows.append({"model": kind, "check": "end-to-end v (m/s)", "frames": n, "max_abs_err": float(d[:, 0].max())})
    rows.append({"model": kind, "check": "end-to-end omega (rad/s)", "frames": n, "max_abs_err": float(d[:, 1].max())})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", default=str(MODELS_DIR), help="dir with the exported *.onnx and *.json")
    ap.add_argument("--ckpt", action="append", default=[], help="run dir / .pt (PyTorch reference); repeatable")
    ap.add_argument("--random-init", action="store_true", help="reference = random init with --seed")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", default=None)
    ap.add_argument("--split", default="eval2")
    ap.add_argument("--max-frames", type=int, default=2000)
    ap.add_argument("--tol", type=float, default=1e-4, help="fail (exit 1) above this max abs error")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    set_threads(2)
    md = Path(a.models)
    split = _frames(a.data, a.split, a.max_frames, a.seed)
    rows = []
    for kind in ("cnn", "cnn_lstm"):
        mp = md / f"{kind}.json"
        if not mp.exists():
            continue
        meta = json.loads(mp.read_text())
        model = _model_for(kind, a.ckpt, a.random_init, a.seed)
        if model is None:
            print(f"{kind}: no PyTorch reference (give --ckpt or --random-init); skipped")
            continue
        rows += check(kind, meta, md, model, split)
    for r in rows:
        if "ok" not in r:
            r["ok"] = r["max_abs_err"] is not None and r["max_abs_err"] <= a.tol
    print(f"{'model':9s} {'check':42s} {'frames':>7s} {'max abs err':>12s}  ok   (frames: {split.name})")
    for r in rows:
        e = "-" if r["max_abs_err"] is None else f"{r['max_abs_err']:.3e}"
        print(f"{r['model']:9s} {r['check']:42s} {r['frames']:7d} {e:>12s}  {'yes' if r['ok'] else 'NO'}")
    out = Path(a.json) if a.json else md / "parity.json"
    out.write_text(json.dumps({"split": split.name, "tol": a.tol, "rows": rows}, indent=1))
    print(f"wrote {out}")
    if not all(r["ok"] for r in rows):
        raise SystemExit(1)
    return rows


if __name__ == "__main__":
    main()
