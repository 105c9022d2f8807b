"""Does the CNN-LSTM lean on the history instead of the scan? (the "copycat" failure of
history-conditioned imitation: Wen et al., "Fighting Copycat Agents in Behavioral Cloning from
Observation Histories", NeurIPS 2020).

    cd models
    python -m e2enav_train.copycat --data ../data/default --split eval1 --json copycat.json

On an expert split (frames in time order, 5 Hz), per model, the ω RMSE (rad/s) on:

- all frames;
- **change frames**: the expert's ω changes by ≥ 0.5 rad/s from the previous frame (the moments a
  copycat gets wrong: the past says "keep going", the scan says "turn now");
- **steady frames**: the rest.

Rows: the CNN (no history), the CNN-LSTM with its real 8-frame history, the CNN-LSTM with the
history *frozen* (all 8 window slots = the current frame, i.e. the start-up padding: no motion
information), the CNN-LSTM with the history taken from the previous frame's window (a one-frame
stale present: the current frame replaced by the previous one — how much of the output the
current frame decides), and the copycat baseline "repeat the expert's previous ω".

Reading: a policy that copies the past is good on steady frames and bad on change frames; its
error rises little when the current frame is replaced by the previous one (it barely looks at the
present) and rises a lot when the history is frozen (it depends on the motion cue).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from .data import all_windows, load_split, prepare
from .nets import SEQ_LEN
from .onnx_import import import_model

CHANGE_W = 0.5  # rad/s between consecutive frames


@torch.no_grad()
def lstm_variants(model, prep, batch=512):
    """Denormalise later. Returns dict name -> normalised predictions [N,2]."""
    lid, goal = torch.from_numpy(prep.lidar), torch.from_numpy(prep.goal)
    feats = torch.cat([model.extractor(lid[i:i + batch], goal[i:i + batch]) for i in range(0, len(lid), batch)])
    bounds = prep.split.episode_bounds()
    win = all_windows(bounds, SEQ_LEN)
    first = np.concatenate([np.full(e - s, s) for s, e in bounds])
    n = len(win)
    frozen = np.repeat(np.arange(n)[:, None], SEQ_LEN, 1)
    stale = win.copy()
    stale[:, -1] = np.maximum(np.arange(n) - 1, first)  # present replaced by the previous frame
    out = {}
    for name, w in (("history", win), ("frozen_history", frozen), ("stale_present", stale)):
        w = torch.from_numpy(w)
        out[name] = torch.cat([model.head(feats[w[i:i + batch]])[:, -1] for i in range(0, n, batch)]).numpy()
    return out


def closed_loop(trace_path: Path) -> dict | None:
    """From an `e2enav eval` trace (policy driving, the expert's command computed in the same
    states on the traced episodes): ω RMSE against the expert, and **persistence** — on steps where
    the expert asks for a change (|ω_expert,t − ω_{t−1}| ≥ CHANGE_W, ω_{t−1} = the command the
    policy gave one step earlier), the share where the policy moved less than half the way."""
    steps = [json.loads(l) for l in trace_path.read_text().splitlines() if l.strip()]
    steps = [t for t in steps if t.get("w") is not None]
    prev = {}
    err, ask, kept = [], 0, 0
    for t in steps:
        key = t["episode"]
        wp = prev.get(key)
        prev[key] = t["w"]
        if t.get("w_expert") is None:
            continue
        err.append(t["w"] - t["w_expert"])
        if wp is not None and abs(t["w_expert"] - wp) >= CHANGE_W:
            ask += 1
            kept += abs(t["w"] - wp) < 0.5 * abs(t["w_expert"] - wp)
    if not err:
        return None
    return {"trace": str(trace_path), "labelled_steps": len(err), "w_rmse": float(np.sqrt(np.mean(np.square(err)))),
            "change_asked": ask, "persistence": kept / ask if ask else None}


def rmse(a, b, m):
    return float(np.sqrt(np.mean((a[m] - b[m]) ** 2))) if m.any() else None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="../data/default")
    ap.add_argument("--split", default="eval1")
    ap.add_argument("--cnn", default="cnn.json")
    ap.add_argument("--cnn-lstm", action="append", default=None, help="CNN-LSTM model JSON(s) (default cnn_lstm.json)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--traces", action="append", default=[], metavar="TRACE_JSONL",
                    help="closed-loop traces from `e2enav eval` (tune worlds!) for the persistence table")
    a = ap.parse_args(argv)
    torch.set_num_threads(2)
    s = load_split(a.data, a.split)
    bounds = s.episode_bounds()
    first = np.concatenate([np.full(e - b, b) for b, e in bounds])
    prev_idx = np.maximum(np.arange(s.n) - 1, first)
    w_true = s.cmd[:, 1].astype(np.float64)
    w_prev = w_true[prev_idx]
    has_prev = np.arange(s.n) != first
    change = has_prev & (np.abs(w_true - w_prev) >= CHANGE_W)
    steady = has_prev & ~change
    masks = {"all": has_prev, "change": change, "steady": steady}
    rows = []

    def add(name, w_pred):
        rows.append({"model": name, **{f"w_rmse_{k}": rmse(w_pred, w_true, m) for k, m in masks.items()}})

    add("copycat baseline (expert's previous ω)", w_prev)
    cnn, st, _ = import_model(a.cnn)
    p = prepare(s, st)
    with torch.no_grad():
        pred = torch.cat([cnn(torch.from_numpy(p.lidar[i:i + 1024]), torch.from_numpy(p.goal[i:i + 1024]))
                          for i in range(0, s.n, 1024)]).numpy()
    add(f"CNN ({a.cnn})", pred[:, 1] * st["cmd_std"][1] + st["cmd_mean"][1])
    for path in a.cnn_lstm or ["cnn_lstm.json"]:
        m, st, _ = import_model(path)
        p = prepare(s, st)
        for name, y in lstm_variants(m, p).items():
            add(f"CNN-LSTM {name} ({path})", y[:, 1] * st["cmd_std"][1] + st["cmd_mean"][1])
    counts = {k: int(m.sum()) for k, m in masks.items()}
    print(f"{a.data}/{a.split}: frames with a previous frame {counts['all']}, change frames (|Δω_expert| ≥ {CHANGE_W}) "
          f"{counts['change']}, steady {counts['steady']}\n")
    print(f"| {'model':<70} | ω RMSE all | change | steady |")
    print(f"|{'-' * 72}|-----------:|-------:|-------:|")
    for r in rows:
        print(f"| {r['model']:<70} | {r['w_rmse_all']:.3f} | {r['w_rmse_change']:.3f} | {r['w_rmse_steady']:.3f} |")
    loops = [r for r in (closed_loop(Path(t)) for t in a.traces) if r]
    if loops:
        print(f"\nclosed loop (policy driving; expert labels on the traced episodes): persistence = share of steps where "
              f"the expert asks for |Δω| ≥ {CHANGE_W} and the policy moves less than half the way\n")
        print(f"| {'trace':<60} | labelled steps | ω RMSE | change asked | persistence |")
        print(f"|{'-' * 62}|---:|---:|---:|---:|")
        for r in loops:
            pers = f"{r['persistence']:.3f}" if r["persistence"] is not None else "–"
            print(f"| {r['trace']:<60} | {r['labelled_steps']} | {r['w_rmse']:.3f} | {r['change_asked']} | {pers} |")
    if a.json:
        Path(a.json).write_text(json.dumps({"data": a.data, "split": a.split, "change_w": CHANGE_W, "counts": counts,
                                            "rows": rows, "closed_loop": loops}, indent=1))


if __name__ == "__main__":
    main()
