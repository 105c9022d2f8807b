"""What a CNN-LSTM head commands on the frames closest to an obstacle, and whether its inputs could
tell it to stop there.

    python -m e2enav_train.close_probe --model ../models/cnn_lstm.json --model ../runs/mdn3/best.pt \
        --data ../data/default --extra-train SPLIT_DIR ... --features ../runs/mdn_feat --range 0.15

For the training frames whose closest valid return is under --range metres (the raw scans, the −1
beams not counted): the expert's mean v and share of stops (v < 0.05 m/s) against each model's
deployed command (a mixture head: also each component's mean weight, σ of v and mean v); then a
linear probe (logistic regression, L2, class-balanced accuracy on a quarter of the episodes held
out) of "the expert stops" from the extractor's features of the last frame, the head's hidden
state over the 8-frame window, and the normalised scan + goal (last frame, and all 8). The
features come from a ``train.py --freeze-extractor`` run's cache (``features_train.npy``), so
they are the extractor's eval-mode outputs for exactly these frames in this order.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from .data import all_windows, closest_return, concat_splits, load_split, load_split_dir, prepare
from .export import load_checkpoint
from .nets import SEQ_LEN, MixtureOut, build_model
from .onnx_import import import_model

STOP_V = 0.05  # m/s: slower than this counts as a stop


def load_any(path: str):
    """(model, stats) from an export's JSON or a train.py checkpoint (.pt, or a run folder's best.pt)."""
    if path.endswith(".json"):
        m, stats, _ = import_model(path)
    else:
        ck = load_checkpoint(path)
        m = build_model(ck["config"])
        m.load_state_dict(ck["model"])
        stats = ck["stats"]
    return m.eval(), stats


def linear_probe(x: np.ndarray, y: np.ndarray, groups: np.ndarray, seed: int = 0, steps: int = 500,
                 l2: float = 1e-3) -> dict:
    """Logistic regression of y (0/1) on x, trained on 3/4 of the groups (episodes), scored on the
    rest: accuracy, balanced accuracy (mean of the two classes' recalls) and the positives recalled."""
    rng = np.random.default_rng(seed)
    ug = np.unique(groups)
    held = set(rng.choice(ug, max(1, len(ug) // 4), replace=False).tolist())
    te = np.array([g in held for g in groups])
    tr = ~te
    mu, sd = x[tr].mean(0), x[tr].std(0) + 1e-6
    xt = torch.from_numpy(((x[tr] - mu) / sd).astype(np.float32))
    yt = torch.from_numpy(y[tr].astype(np.float32))
    w = torch.zeros(x.shape[1], requires_grad=True)
    b = torch.zeros(1, requires_grad=True)
    opt = torch.optim.Adam([w, b], 1e-2)
    for _ in range(steps):
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(xt @ w + b, yt) + l2 * (w ** 2).sum()
        loss.backward()
        opt.step()
    with torch.no_grad():
        p = (torch.from_numpy(((x[te] - mu) / sd).astype(np.float32)) @ w + b).numpy() > 0
    yte = y[te] > 0.5
    rec_pos = float((p & yte).sum() / max(yte.sum(), 1))
    rec_neg = float((~p & ~yte).sum() / max((~yte).sum(), 1))
    return {"held_out_frames": int(te.sum()), "accuracy": float((p == yte).mean()),
            "balanced_accuracy": 0.5 * (rec_pos + rec_neg), "positives_recalled": int((p & yte).sum()),
            "positives": int(yte.sum())}


def command_summary(model, stats, feats: torch.Tensor) -> dict:
    """The deployed command's mean v and stop share on these windows; a mixture's components."""
    vm, vs = stats["cmd_mean"][0], stats["cmd_std"][0]
    with torch.no_grad():
        z = model.head.hidden_last(feats)
        v = model.head.out(z)[:, 0].numpy() * vs + vm
        out = {"mean_v": float(v.mean()), "stops": float((v < STOP_V).mean())}
        if isinstance(model.head.out, MixtureOut):
            logits, mv, _, lsv, _ = model.head.out.params(z)
            out["components"] = [{"mean_weight": float(wk), "mean_sigma_v": float(sk) * vs, "mean_v": float(mk) * vs + vm}
                                 for wk, sk, mk in zip(torch.softmax(logits, -1).mean(0), lsv.exp().mean(0), mv.mean(0))]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", action="append", required=True, help="export JSON or checkpoint .pt; repeatable")
    ap.add_argument("--data", required=True, help="dataset root (its train/ split first, as train.py)")
    ap.add_argument("--extra-train", action="append", default=[], metavar="SPLIT_DIR")
    ap.add_argument("--features", required=True, metavar="RUN_DIR", help="a --freeze-extractor run with these frames' features")
    ap.add_argument("--range", type=float, default=0.15, help="closest return under this (m)")
    ap.add_argument("--json", default=None, help="also write the results here")
    a = ap.parse_args(argv)
    torch.set_num_threads(2)
    tr = concat_splits([load_split(a.data, "train", None, mmap=True)] + [load_split_dir(d) for d in a.extra_train])
    feat = np.load(Path(a.features) / "features_train.npy", mmap_mode="r")
    if feat.shape[0] != tr.n:
        raise SystemExit(f"--features {a.features}: features_train.npy holds {feat.shape[0]} frames, these splits {tr.n}")
    close = closest_return(tr.lidar_raw, tr.range_min, tr.range_max)
    idx = np.nonzero(close < a.range)[0]
    if len(idx) == 0:
        raise SystemExit(f"no frame has a return closer than {a.range} m")
    win = all_windows(tr.episode_bounds(), SEQ_LEN)[idx]
    f8 = torch.from_numpy(np.asarray(feat[win.reshape(-1)]).reshape(len(idx), SEQ_LEN, -1))
    stop = (tr.cmd[idx, 0] < STOP_V).astype(np.float32)
    bounds = tr.episode_bounds()  # contiguous episodes: ids may repeat across concatenated parts
    episode_of = np.repeat(np.arange(len(bounds)), bounds[:, 1] - bounds[:, 0])
    res = {"range_m": a.range, "frames": int(len(idx)), "expert_mean_v": float(tr.cmd[idx, 0].mean()),
           "expert_stops": float(stop.mean()), "models": {}, "probes": {}}
    print(f"{len(idx)} training frames with a return under {a.range} m: the expert's mean v {res['expert_mean_v']:.3f} m/s, "
          f"stops {res['expert_stops']:.3f}")
    models = []
    for p in a.model:
        m, stats = load_any(p)
        models.append((p, m, stats))
        s = command_summary(m, stats, f8)
        res["models"][p] = s
        print(f"  {p}: mean v {s['mean_v']:.3f} m/s, stops {s['stops']:.3f}")
        for k, c in enumerate(s.get("components", [])):
            print(f"    component {k}: mean weight {c['mean_weight']:.3f}, σ_v {c['mean_sigma_v']:.3f} m/s, mean v {c['mean_v']:.3f} m/s")
    _, m0, stats0 = models[0]
    pt = prepare(tr, stats0)
    with torch.no_grad():
        z = m0.head.hidden_last(f8).numpy()
    inputs = {"extractor features, last frame": f8[:, -1].numpy(),
              f"head hidden state over 8 frames ({a.model[0]})": z,
              "normalised scan + goal, last frame": np.concatenate([pt.lidar[idx], pt.goal[idx]], 1),
              "normalised scans + goals, 8 frames": np.concatenate([pt.lidar[win].reshape(len(idx), -1),
                                                                   pt.goal[win].reshape(len(idx), -1)], 1)}
    print("linear probe of 'the expert stops', a quarter of the episodes held out:")
    for name, x in inputs.items():
        r = linear_probe(x, stop, episode_of[idx])
        res["probes"][name] = r
        print(f"  {name:<64} balanced accuracy {r['balanced_accuracy']:.3f}, accuracy {r['accuracy']:.3f}, "
              f"stops recalled {r['positives_recalled']}/{r['positives']}")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return res


if __name__ == "__main__":
    main()
