"""Train the CNN (thesis ch. 2) or the CNN-LSTM (ch. 3) on the simulator dataset.

    python -m e2enav_train.train --model cnn      --data ../data/default --out runs/cnn      --bf16
    python -m e2enav_train.train --model cnn_lstm --data ../data/default --out runs/cnn_lstm --bf16
    python -m e2enav_train.train ... --resume        # continue a stopped run from <out>/last.pt
    python -m e2enav_train.train --model cnn_lstm ... --init-from ../models/cnn_lstm.json --freeze-extractor
                                                     # train the head only, on features computed once

Writes to --out: last.pt (full state, every epoch and every --checkpoint-minutes), best.pt (best eval1
loss; what export.py reads), log.csv / log.json (per-epoch losses, lr, wall time), summary.json.
Loss: MSE on normalised (v, omega). CNN-LSTM: loss on every step of every 8-frame window; the
validation loss (early stopping, ReduceLROnPlateau) is the last step's MSE = deployment output.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from .common import git_revision, machine_description, pick_device, seed_all, set_threads
from . import expectile
from .augment import Mirror
from .data import all_windows, chunk_batch, close_weights, closest_return, concat_splits, load_split, load_split_dir, make_chunks, near_obstacle_weights, omega_weights, prepare, split_stats, startup_weights
from .onnx_import import import_model
from .common import repo_relative
from .nets import SEQ_LEN, build_model, default_config
from .predict import predict_torch

DEFAULT_LR = {"cnn": 1e-3, "cnn_lstm": 1e-4}  # thesis: 0.001 (CNN), 0.0001 (CNN-LSTM)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", choices=["cnn", "cnn_lstm"], required=True)
    ap.add_argument("--data", required=True, help="dataset root with train/ eval1/ (eval2/)")
    ap.add_argument("--out", required=True, help="run directory")
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--batch", type=int, default=128, help="frames (CNN) / target windows (CNN-LSTM) per step")
    ap.add_argument("--lr", type=float, default=None, help="default 1e-3 (cnn), 1e-4 (cnn_lstm)")
    ap.add_argument("--weight-decay", type=float, default=1e-5, help="Adam L2 penalty")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-frames", type=int, default=None, help="cap frames per split (smoke runs)")
    ap.add_argument("--max-batches", type=int, default=None, help="cap batches per epoch (smoke / timing)")
    ap.add_argument("--balance", choices=["none", "omega"], default="none",
                    help="omega: per-frame loss weights ~ (count of its |omega| bin)^-power, mean 1")
    ap.add_argument("--balance-power", type=float, default=0.5)
    ap.add_argument("--balance-bin", type=float, default=0.2, help="|omega| bin width, rad/s")
    ap.add_argument("--near-weight", type=float, default=1.0, metavar="K",
                    help="loss weight x K on frames flagged near an obstacle (closest return < 0.35 m, flag 4), "
                         "applied after --balance, weights renormalised to mean 1; 1 = off")
    ap.add_argument("--startup-weight", type=float, default=1.0, metavar="K",
                    help="loss weight x K on an episode's first 8 frames (flag 2: the robot starts at rest), "
                         "applied after --near-weight, renormalised to mean 1; 1 = off")
    ap.add_argument("--close-weight", type=float, default=1.0, metavar="K",
                    help="loss weight x K on frames whose closest valid return is under --close-range, applied "
                         "after --startup-weight, renormalised to mean 1; 1 = off")
    ap.add_argument("--close-range", type=float, default=0.2, metavar="M",
                    help="--close-weight's radius in metres (default 0.2)")
    ap.add_argument("--v-expectile", type=float, default=0.5, metavar="TAU",
                    help="v's squared error as an expectile loss at level TAU on the frames of --v-expectile-range: "
                         "a command faster than the label costs 2(1-TAU), a slower one 2TAU (expectile.py: where the "
                         "expert sometimes stops, the command leans slow); eval1's value of this objective then picks "
                         "the best epoch. 0.5 = squared error (off)")
    ap.add_argument("--v-expectile-range", type=float, default=math.inf, metavar="M",
                    help="--v-expectile's frames: closest valid return under M metres (default inf: every frame)")
    ap.add_argument("--mirror", type=float, default=0.0, metavar="P",
                    help="left-right mirror augmentation: each training frame (CNN) or batch of windows (CNN-LSTM) "
                         "is reflected in the robot's x axis with probability P (augment.py); 0 = off")
    ap.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    ap.add_argument("--bf16", action="store_true", help="autocast bfloat16 for the training forward pass")
    ap.add_argument("--patience", type=int, default=8, help="early stopping: epochs without eval1 improvement")
    ap.add_argument("--lr-patience", type=int, default=2,
                    help="ReduceLROnPlateau patience: the learning rate drops after lr-patience + 1 epochs without "
                         "eval1 improvement (so below --patience - 1, or the lower rate is never trained with)")
    ap.add_argument("--lr-factor", type=float, default=0.5)
    ap.add_argument("--chunk", type=int, default=64, help="CNN-LSTM: target frames per episode chunk")
    ap.add_argument("--hidden", type=int, default=256, help="CNN-LSTM: LSTM hidden size per direction")
    ap.add_argument("--checkpoint-minutes", type=float, default=10.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--init-from", default=None, metavar="MODEL_JSON",
                    help="start from an exported model (cnn.json / cnn_lstm.json): its weights AND its normalisation "
                         "(fine-tuning keeps the inputs the model was trained on)")
    ap.add_argument("--extra-train", action="append", default=[], metavar="SPLIT_DIR",
                    help="more training frames (a split directory, e.g. a DAgger rollout); repeatable")
    ap.add_argument("--history-dropout", type=float, default=0.0, metavar="P",
                    help="CNN-LSTM: with probability P a training window's history is frozen (all 8 slots = the "
                         "current frame, as at start-up), so the policy must act on the present scan (copycat.py)")
    ap.add_argument("--loss-steps", choices=["all", "last"], default="all",
                    help="CNN-LSTM: loss on every window step (thesis) or on the last step only (deployment; "
                         "required after --init-from, whose backward recurrent weights are not exported)")
    ap.add_argument("--freeze-extractor", action="store_true",
                    help="CNN-LSTM: keep the per-frame extractor as it is and train the head only, on every "
                         "frame's features computed once (eval mode) and cached in <out>/features_*.npy: a step "
                         "costs the head's work alone, so a CPU can train it to convergence")
    ap.add_argument("--features-from", default=None, metavar="DIR",
                    help="with --freeze-extractor: an earlier run's folder whose cached features are of the same "
                         "extractor and of a prefix of these frames (a DAgger aggregate grows at its end); that "
                         "prefix is reused (spot-checked against a fresh pass), the rest computed")
    ap.add_argument("--head-modes", type=int, default=1, metavar="K",
                    help="CNN-LSTM: K > 1 ends the head in a K-component Gaussian mixture over (v, omega) "
                         "(nets.MixtureOut), trained by negative log-likelihood, the command its most probable "
                         "component's mean; eval1's NLL picks the best epoch. From a plain --init-from model the "
                         "components start at its output (MixtureOut.init_from_plain). 1 = the thesis's output")
    ap.add_argument("--velocity-input", action="store_true",
                    help="CNN: the measured (v, ω) as a third input (nets.CNN velocity_input; every split needs "
                         "velocity.npy); with --init-from a CNN without it, its weights carry over and the velocity "
                         "columns start at zero, so training starts from that model's outputs")
    ap.add_argument("--no-progress", action="store_true", help="no tqdm bar (log files)")
    ap.add_argument("--stop-after-batches", type=int, default=None, help=argparse.SUPPRESS)  # tests: simulated kill
    a = ap.parse_args(argv)
    if not (math.isfinite(a.near_weight) and a.near_weight > 0):
        ap.error(f"--near-weight: expected a positive finite factor, got {a.near_weight}")
    if not (math.isfinite(a.startup_weight) and a.startup_weight > 0):
        ap.error(f"--startup-weight: expected a positive finite factor, got {a.startup_weight}")
    if not (math.isfinite(a.close_weight) and a.close_weight > 0):
        ap.error(f"--close-weight: expected a positive finite factor, got {a.close_weight}")
    if not (math.isfinite(a.close_range) and a.close_range > 0):
        ap.error(f"--close-range: expected a positive distance in metres, got {a.close_range}")
    try:
        expectile.check_tau(a.v_expectile)
        expectile.check_range(a.v_expectile_range)
    except ValueError as e:
        ap.error(str(e))
    if a.v_expectile != 0.5 and (a.freeze_extractor or a.head_modes > 1):
        ap.error("--v-expectile: with --freeze-extractor or --head-modes > 1 not implemented (the head's own loss)")
    if not (0.0 <= a.mirror <= 1.0):
        ap.error(f"--mirror: expected a probability in [0, 1], got {a.mirror}")
    if a.head_modes < 1 or (a.head_modes > 1 and a.model != "cnn_lstm"):
        ap.error(f"--head-modes: expected 1, or more for the CNN-LSTM only, got {a.head_modes} with --model {a.model}")
    if a.mirror > 0 and a.freeze_extractor:
        ap.error("--mirror with --freeze-extractor: the cached features are of the unmirrored scans")
    if a.patience < 1 or a.lr_patience < 0:
        ap.error(f"--patience {a.patience} / --lr-patience {a.lr_patience}: expected ≥ 1 / ≥ 0 epochs")
    if not lr_drop_trained(a.patience, a.lr_patience):
        print(f"train: warning: --lr-patience {a.lr_patience} with --patience {a.patience}: the learning rate would "
              f"drop after {a.lr_patience + 1} epochs without eval1 improvement, but early stopping ends the run "
              f"after {a.patience}, so the schedule never acts (pass --lr-patience ≤ {a.patience - 2})", flush=True)
    return a


def lr_drop_trained(patience: int, lr_patience: int) -> bool:
    """Whether a learning rate lowered on a plateau is ever trained with: ReduceLROnPlateau lowers it
    once `lr_patience + 1` epochs in a row have not improved, early stopping ends the run once
    `patience` have, and the drop is applied after that epoch's validation."""
    return lr_patience + 1 < patience


def _rng_state():
    s = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        s["cuda"] = torch.cuda.get_rng_state_all()
    return s


def _set_rng_state(s):
    torch.set_rng_state(s["torch"])
    if "cuda" in s and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(s["cuda"])


def _lidar_checksum(lidar: np.ndarray) -> float:
    """The frames' part of a feature cache's key: every 97th frame's normalised ranges summed (a
    cache of other frames, or frames in another order, sums differently)."""
    return float(np.asarray(lidar[::97], np.float64).sum())


def epoch_order(n: int, seed: int, epoch: int) -> np.ndarray:
    return np.random.default_rng([seed, epoch]).permutation(n)


def widen_goal_input(src: dict, dst: dict) -> dict:
    """A CNN's weights into a CNN with the velocity input: every tensor as it was, the first goal
    layer's weight widened by zero columns for (v, ω), so the new model's outputs equal the old
    one's whatever the velocity (checked in tests/test_velocity_input.py)."""
    out = {}
    for k, v in dst.items():
        if k not in src:
            raise SystemExit(f"--init-from: the model has no weight {k!r}")
        s = src[k]
        if k == "goal.0.weight" and s.shape != v.shape:
            w = torch.zeros_like(v)
            w[:, :s.shape[1]] = s
            s = w
        if s.shape != v.shape:
            raise SystemExit(f"--init-from: weight {k!r} is {tuple(s.shape)}, expected {tuple(v.shape)}")
        out[k] = s
    return out


class Trainer:
    def __init__(self, a):
        self.a = a
        self.out = Path(a.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.dev = pick_device(a.device)
        if self.dev.type == "cpu":
            set_threads(a.threads)
        seed_all(a.seed)
        t0 = time.time()
        self.train = load_split(a.data, "train", a.max_frames, mmap=True)
        if a.extra_train:
            self.train = concat_splits([self.train] + [load_split_dir(d) for d in a.extra_train])
        self.val = load_split(a.data, "eval1", a.max_frames, mmap=True)
        self.init_model = None
        self.drop_rng = np.random.default_rng(a.seed + 7)
        if a.init_from:
            self.init_model, self.stats, init_meta = import_model(a.init_from)
            if init_meta["kind"] != a.model:
                raise SystemExit(f"--init-from {a.init_from}: a {init_meta['kind']} model, but --model {a.model}")
            if a.model == "cnn_lstm" and a.loss_steps != "last":
                raise SystemExit("--init-from with the CNN-LSTM needs --loss-steps last (the export has no backward "
                                 "recurrent weights; see onnx_import.py)")
        else:
            self.stats = split_stats(self.train)
        self.ptrain, self.pval = prepare(self.train, self.stats), prepare(self.val, self.stats)
        print(f"data: train {self.train.n} frames, eval1 {self.val.n} frames ({time.time() - t0:.1f}s)", flush=True)
        self.lid = torch.from_numpy(self.ptrain.lidar).to(self.dev)
        self.goal = torch.from_numpy(self.ptrain.goal).to(self.dev)
        self.tgt = torch.from_numpy(self.ptrain.target).to(self.dev)
        w = (omega_weights(self.train.cmd, a.balance_bin, a.balance_power) if a.balance == "omega"
             else np.ones(self.train.n, np.float32))
        w = near_obstacle_weights(w, self.train.flags, a.near_weight)
        w = startup_weights(w, self.train.flags, a.startup_weight)
        # the closest valid return per training frame: computed once for the close weights and the expectile
        closest = (closest_return(self.train.lidar_raw, self.train.range_min, self.train.range_max)
                   if a.close_weight != 1.0 or self._expectile() else None)
        if a.close_weight != 1.0:
            w = close_weights(w, closest, a.close_weight, a.close_range)
            print(f"--close-weight {a.close_weight}: {int((closest < a.close_range).sum())} frames closer than "
                  f"{a.close_range} m", flush=True)
        self.w = torch.from_numpy(w).to(self.dev)
        self.vmask = self.val_vmask = None
        if self._expectile():
            r = a.v_expectile_range
            tm = expectile.in_range(closest, r)
            self.val_vmask = expectile.in_range(closest_return(self.val.lidar_raw, self.val.range_min, self.val.range_max), r)
            self.vmask = torch.from_numpy(tm).to(self.dev)
            print(f"--v-expectile {a.v_expectile}: {int(tm.sum())} of {tm.size} training frames, "
                  f"{int(self.val_vmask.sum())} of {self.val_vmask.size} eval1 frames within {r} m", flush=True)
        self.mirror = Mirror(self.stats, self.dev) if a.mirror > 0 else None
        self.config = default_config(a.model)
        self.vel = None
        if getattr(self.init_model, "velocity_input", False) and not a.velocity_input:
            raise SystemExit(f"--init-from {a.init_from}: the model takes the measured velocity; add --velocity-input")
        if a.velocity_input:
            if a.model != "cnn":
                raise SystemExit("--velocity-input: only the CNN takes the measured velocity")
            if self.train.velocity is None or self.val.velocity is None:
                missing = [str(Path(a.data) / "eval1")] if self.val.velocity is None else []
                for d in [Path(a.data) / "train", *map(Path, a.extra_train)]:
                    if not (d / "velocity.npy").exists():
                        missing.append(str(d))
                raise SystemExit(f"--velocity-input: no velocity.npy in {', '.join(missing)} (data written before "
                                 f"the simulator recorded it: collect again)")
            self.config["velocity_input"] = True
            self.vel = torch.from_numpy(self.ptrain.velocity).to(self.dev)
        if a.model == "cnn_lstm":
            self.config["hidden"] = a.hidden
            if a.head_modes > 1:
                self.config["head_modes"] = a.head_modes
            self.chunks = make_chunks(self.train.episode_bounds(), a.chunk)
        self.model = build_model(self.config).to(self.dev)
        if self.init_model is not None:
            self._load_init()
        if a.freeze_extractor and a.model != "cnn_lstm":
            raise SystemExit("--freeze-extractor: only the CNN-LSTM has a separate extractor")
        if a.head_modes > 1 and not a.freeze_extractor:
            raise SystemExit("--head-modes > 1 needs --freeze-extractor (the mixture head is trained alone, on cached features)")
        if a.freeze_extractor and self.init_model is None:
            raise SystemExit("--freeze-extractor needs --init-from (a trained extractor to keep)")
        self.feat = self.vfeat = None
        if a.freeze_extractor:
            self.win_all = all_windows(self.train.episode_bounds(), SEQ_LEN)
            self.vwin_all = all_windows(self.val.episode_bounds(), SEQ_LEN)
            self.feat = self._cached_features("train", self.ptrain)
            self.vfeat = self._cached_features("eval1", self.pval)
        self.lr = a.lr if a.lr is not None else DEFAULT_LR[a.model]
        self.opt = torch.optim.Adam(self._trainable(), lr=self.lr, weight_decay=a.weight_decay)
        self.sched = torch.optim.lr_scheduler.ReduceLROnPlateau(self.opt, mode="min", factor=a.lr_factor,
                                                                patience=a.lr_patience)
        self.state = {"epoch": 0, "batch": 0, "sum_loss": 0.0, "n_batches": 0, "best_val": math.inf,
                      "best_epoch": -1, "bad_epochs": 0, "history": [], "wall_time_s": 0.0,
                      "epoch_wall_s": 0.0, "done": False}

    def _load_init(self):
        """--init-from's weights; a plain model's output into a mixture head's components."""
        src, modes = self.init_model, self.a.head_modes
        if self.config.get("velocity_input") and not getattr(src, "velocity_input", False):
            self.model.load_state_dict(widen_goal_input(src.state_dict(), self.model.state_dict()))
            return
        src_modes = getattr(getattr(src, "head", None), "modes", 1)
        if src_modes == modes:
            self.model.load_state_dict(src.state_dict())
            return
        if src_modes != 1:
            raise SystemExit(f"--init-from {self.a.init_from}: a head of {src_modes} modes, but --head-modes {modes}")
        sd = {k: v for k, v in src.state_dict().items() if not k.startswith("head.out.")}
        missing, unexpected = self.model.load_state_dict(sd, strict=False)
        if unexpected or any(not k.startswith("head.out.") for k in missing):
            raise SystemExit(f"--init-from {self.a.init_from}: weights do not fit (missing {missing}, unexpected {unexpected})")
        self.model.head.out.init_from_plain(src.head.out, seed=self.a.seed)

    def _mixture(self) -> bool:
        return self.config.get("head_modes", 1) > 1

    def _expectile(self) -> bool:
        return self.a.v_expectile != 0.5

    def _select_key(self) -> str:
        """What picks the best epoch and drives the schedule: eval1's deployment MSE, or for a
        mixture head or an expectile loss its training objective (the NLL / the expectile
        objective; the MSE is reported beside)."""
        if self._mixture():
            return "val_nll"
        return "val_objective" if self._expectile() else "val_loss"

    # ------------------------------------------------------------------ frozen extractor
    def _trainable(self):
        return self.model.head.parameters() if self.a.freeze_extractor else self.model.parameters()

    def _extractor_digest(self) -> str:
        import hashlib
        h = hashlib.sha256()
        for k, v in sorted(self.model.extractor.state_dict().items()):
            h.update(k.encode())
            h.update(v.detach().cpu().float().numpy().tobytes())
        return h.hexdigest()

    def _cached_features(self, name: str, prep) -> torch.Tensor:
        """[N,512] extractor features of every frame (eval mode, fp32), from <out>/features_<name>.npy
        when it was written for this extractor and these frames, else computed and written."""
        path, tag = self.out / f"features_{name}.npy", self.out / f"features_{name}.json"
        key = {"extractor_sha256": self._extractor_digest(), "frames": int(prep.lidar.shape[0]),
               "lidar_sum": _lidar_checksum(prep.lidar)}
        if path.exists() and tag.exists() and json.loads(tag.read_text()) == key:
            f = np.load(path)
            print(f"features {name}: {f.shape[0]} frames from {path}", flush=True)
            return torch.from_numpy(f).to(self.dev)
        t0 = time.time()
        ex = self.model.extractor.eval()
        n = prep.lidar.shape[0]
        out = np.empty((n, 512), np.float32)

        def compute(a: int, b: int) -> np.ndarray:
            with torch.no_grad():
                return ex(torch.from_numpy(prep.lidar[a:b]).to(self.dev),
                          torch.from_numpy(prep.goal[a:b]).to(self.dev)).float().cpu().numpy()

        start = self._reuse_prefix(name, prep, key, out, compute) if self.a.features_from else 0
        for i in range(start, n, 2048):
            out[i:min(i + 2048, n)] = compute(i, min(i + 2048, n))
        np.save(self.out / f"features_{name}.tmp.npy", out)
        os.replace(self.out / f"features_{name}.tmp.npy", path)
        tag.write_text(json.dumps(key))
        print(f"features {name}: {n - start} frames computed in {time.time() - t0:.0f}s -> {path}", flush=True)
        return torch.from_numpy(out).to(self.dev)

    def _reuse_prefix(self, name: str, prep, key: dict, out: np.ndarray, compute) -> int:
        """Copy into ``out`` the features --features-from holds for a prefix of these frames; returns
        how many. Refused (SystemExit, naming the file and the field) unless the cache is of the same
        extractor, at most as many frames, the same lidar checksum over that prefix, and a fresh pass
        over its first and last 512 frames agrees within 1e-5."""
        src = Path(self.a.features_from)
        path, tag = src / f"features_{name}.npy", src / f"features_{name}.json"
        if not (path.exists() and tag.exists()):
            raise SystemExit(f"--features-from {src}: no features_{name}.npy/.json there")
        old = json.loads(tag.read_text())
        m = int(old.get("frames", -1))
        if old.get("extractor_sha256") != key["extractor_sha256"]:
            raise SystemExit(f"--features-from {tag}: field `extractor_sha256` is another extractor's "
                             f"({old.get('extractor_sha256')}), expected {key['extractor_sha256']}")
        if not 0 < m <= key["frames"]:
            raise SystemExit(f"--features-from {tag}: field `frames` = {m}, expected 1..{key['frames']} (a prefix of these frames)")
        prefix_sum = _lidar_checksum(prep.lidar[:m])
        if old.get("lidar_sum") != prefix_sum:
            raise SystemExit(f"--features-from {tag}: field `lidar_sum` = {old.get('lidar_sum')}, but the first {m} "
                             f"frames here sum to {prefix_sum}: not a prefix of these frames")
        f = np.load(path, mmap_mode="r")
        if f.shape != (m, 512):
            raise SystemExit(f"--features-from {path}: shape {f.shape}, expected ({m}, 512) as its .json says")
        out[:m] = f
        for a in sorted({0, max(0, m - 512)}):
            d = float(np.abs(compute(a, min(a + 512, m)) - out[a:min(a + 512, m)]).max())
            if d > 1e-5:
                raise SystemExit(f"--features-from {path}: frames {a}..{min(a + 512, m)} differ from a fresh pass by {d:.2e} (bound 1e-5)")
        print(f"features {name}: {m} of {key['frames']} frames reused from {path}", flush=True)
        return m

    def _step_frozen(self, order: np.ndarray, b: int):
        """One head-only step: random target frames (like the CNN's batches), each with its window."""
        tg = order[b * self.a.batch:(b + 1) * self.a.batch]
        wf = self.win_all[tg]
        if self.a.history_dropout > 0:
            drop = self.drop_rng.random(len(wf)) < self.a.history_dropout
            wf = wf.copy()
            wf[drop] = wf[drop, -1:]
        wf = torch.from_numpy(wf).to(self.dev)
        last = self.a.loss_steps == "last"  # the deployed output only: the head's cheaper last-step pass
        with self._autocast():
            el = self.model.head.loss_elements(self.feat[wf], self.tgt[wf[:, -1]] if last else self.tgt[wf], last)
        if last:
            return (el.float() * self.w[wf[:, -1], None]).mean()
        return (el.float() * self.w[wf][..., None]).mean()

    def _validate_frozen(self):
        self.model.eval()
        n = self.vfeat.shape[0]
        steps = np.empty((n, SEQ_LEN, 2), np.float32)
        with torch.no_grad():
            for i in range(0, n, 4096):
                w = torch.from_numpy(self.vwin_all[i:i + 4096]).to(self.dev)
                steps[i:i + 4096] = self.model.head(self.vfeat[w]).float().cpu().numpy()
        return steps[:, -1], steps

    def _val_nll(self) -> float:
        """Mixture head (always on cached features: ``__init__`` refuses it without
        --freeze-extractor): eval1's mean negative log-likelihood of the deployed (last) step."""
        self.model.eval()
        tgt = torch.from_numpy(self.pval.target).to(self.dev)
        total, n = 0.0, 0
        with torch.no_grad():
            for i in range(0, len(self.vwin_all), 4096):
                w = torch.from_numpy(self.vwin_all[i:i + 4096]).to(self.dev)
                el = self.model.head.loss_elements(self.vfeat[w], tgt[w[:, -1]], last=True)
                total += float(el.sum())
                n += el.shape[0]
        return total / max(n, 1)

    # ------------------------------------------------------------------ checkpoints
    def _ckpt(self, full: bool) -> dict:
        d = {"config": self.config, "model": self.model.state_dict(), "stats": self.stats,
             "data_root": str(Path(self.a.data).resolve()), "args": vars(self.a), "summary": self.summary()}
        if full:
            d.update(opt=self.opt.state_dict(), sched=self.sched.state_dict(), state=self.state, rng=_rng_state())
        return d

    def _save(self, name: str, full: bool):
        tmp = self.out / (name + ".tmp")
        torch.save(self._ckpt(full), tmp)
        os.replace(tmp, self.out / name)

    def resume(self):
        p = self.out / "last.pt"
        if not p.exists():
            print(f"--resume: no {p}, starting fresh", flush=True)
            return
        ck = torch.load(p, map_location="cpu", weights_only=False)
        old = ck.get("args", {})
        for k in ("model", "batch", "chunk", "seed", "max_frames", "balance", "near_weight", "startup_weight", "close_weight", "close_range", "v_expectile", "v_expectile_range", "mirror", "lr", "weight_decay", "hidden", "head_modes"):
            if k in old and old[k] != getattr(self.a, k):
                print(f"warning: --resume with {k}={getattr(self.a, k)!r}, the run used {old[k]!r}", flush=True)
        if bool(ck["config"].get("velocity_input")) != bool(self.a.velocity_input):
            raise SystemExit(f"--resume {p}: the run was {'with' if ck['config'].get('velocity_input') else 'without'} "
                             f"--velocity-input; resume it the same way")
        self.config = ck["config"]
        self.model = build_model(self.config).to(self.dev)
        self.model.load_state_dict(ck["model"])
        self.opt = torch.optim.Adam(self._trainable(), lr=self.lr, weight_decay=self.a.weight_decay)
        self.opt.load_state_dict(ck["opt"])
        self.sched.optimizer = self.opt
        self.sched.load_state_dict(ck["sched"])
        self.state = ck["state"]
        _set_rng_state(ck["rng"])
        print(f"resumed from {p}: epoch {self.state['epoch']} batch {self.state['batch']}", flush=True)

    def summary(self) -> dict:
        h = self.state["history"]
        return {"worlds": self.train.meta.get("worlds", []), "train_frames": self.train.n, "val_frames": self.val.n,
                "epochs": len(h), "final_train_loss": h[-1]["train_loss"] if h else None,
                "final_val_loss": h[-1]["val_loss"] if h else None,
                "best_val_loss": self.state["best_val"] if h else None, "best_epoch": self.state["best_epoch"],
                "wall_time_s": self.state["wall_time_s"], "machine": machine_description(),
                "near_weight": self.a.near_weight, "startup_weight": self.a.startup_weight,
                "close_weight": self.a.close_weight, "close_range": self.a.close_range,
                "v_expectile": self.a.v_expectile,
                "v_expectile_range": None if math.isinf(self.a.v_expectile_range) else self.a.v_expectile_range,  # None: every frame
                "mirror": self.a.mirror,
                "balance": self.a.balance if self.a.balance == "none" else
                f"omega(bin={self.a.balance_bin},power={self.a.balance_power})",
                "git_revision": git_revision(), "seed": self.a.seed, "batch": self.a.batch,
                "lr": self.lr, "weight_decay": self.a.weight_decay, "bf16": self.a.bf16,
                "device": str(self.dev), "model_config": self.config,
                "init_from": repo_relative(self.a.init_from) if self.a.init_from else None, "init_val": self.state.get("init_val"),
                "extra_train": [repo_relative(d) for d in self.a.extra_train], "loss_steps": self.a.loss_steps, "history_dropout": self.a.history_dropout,
                "freeze_extractor": self.a.freeze_extractor, "head_modes": self.a.head_modes,
                "best_on": self._select_key(),
                "train_parts": self.train.meta.get("parts")}

    # ------------------------------------------------------------------ steps
    def _autocast(self):
        return torch.autocast(self.dev.type, dtype=torch.bfloat16, enabled=self.a.bf16)

    def n_batches(self) -> int:
        if self.a.model == "cnn" or self.a.freeze_extractor:
            n = math.ceil(self.train.n / self.a.batch)
        else:
            n = math.ceil(len(self.chunks) / self.chunks_per_batch())
        return min(n, self.a.max_batches) if self.a.max_batches else n

    def chunks_per_batch(self) -> int:
        return max(1, round(self.a.batch / self.a.chunk))

    def _mirror_draw(self, b: int, n: int) -> np.ndarray:
        """Which of a batch's n rows to mirror: drawn from (seed, epoch, batch), so a resumed run
        mirrors the same frames as an uninterrupted one."""
        rng = np.random.default_rng([self.a.seed, 11, self.state["epoch"], b])
        return rng.random(n) < self.a.mirror

    def step(self, order: np.ndarray, b: int) -> float:
        self.model.train()
        if self.a.freeze_extractor:
            loss = self._step_frozen(order, b)
        elif self.a.model == "cnn":
            idx = torch.from_numpy(order[b * self.a.batch:(b + 1) * self.a.batch]).to(self.dev)
            lid, goal, tgt = self.lid[idx], self.goal[idx], self.tgt[idx]
            vel = None if self.vel is None else self.vel[idx]
            if self.mirror is not None:
                flip = torch.from_numpy(self._mirror_draw(b, len(idx))).to(self.dev)
                lid, goal, tgt = self.mirror.apply(flip, lid, goal, tgt)
                if vel is not None:  # the measured (v, ω) mirrors as a command does
                    vel = torch.where(flip[:, None], self.mirror.cmds(vel), vel)
            with self._autocast():
                pred = self.model(lid, goal, vel) if vel is not None else self.model(lid, goal)
            se = (pred.float() - tgt) ** 2
            if self.vmask is not None:
                se = expectile.apply(se, pred, tgt, self.a.v_expectile, self.vmask[idx])
            loss = (se * self.w[idx, None]).mean()
        else:
            k = self.chunks_per_batch()
            frames, win, _, win_frames = chunk_batch(self.chunks[order[b * k:(b + 1) * k]], SEQ_LEN)
            # pad to fixed shapes (k full chunks) so oneDNN/cuDNN reuse their kernels; padded windows
            # get zero weight, padded frames only feed padded windows
            nf, nt = k * (self.a.chunk + SEQ_LEN - 1), k * self.a.chunk
            mask = np.ones(nt, np.float32)
            if len(frames) < nf:
                frames = np.concatenate([frames, np.full(nf - len(frames), frames[-1])])
            if len(win) < nt:
                mask[len(win):] = 0.0
                win = np.concatenate([win, np.repeat(win[-1:], nt - len(win), 0)])
                win_frames = np.concatenate([win_frames, np.repeat(win_frames[-1:], nt - len(win_frames), 0)])
            if self.a.history_dropout > 0:
                # frozen history: every slot of the window = its last frame (positions in `frames`)
                drop = self.drop_rng.random(len(win)) < self.a.history_dropout
                win = win.copy()
                win[drop] = win[drop, -1:]
                win_frames = win_frames.copy()
                win_frames[drop] = win_frames[drop, -1:]
            fr = torch.from_numpy(frames).to(self.dev)
            wf = torch.from_numpy(win_frames).to(self.dev)
            m = torch.from_numpy(mask).to(self.dev)
            lid, goal, tgt = self.lid[fr], self.goal[fr], self.tgt[wf]
            if self.mirror is not None and self._mirror_draw(b, 1)[0]:
                # the whole batch: a window's frames must be mirrored together, and frames are shared
                # between the overlapping windows of a chunk
                lid, goal = self.mirror.lidar(lid), self.mirror.goals(goal)
                tgt = self.mirror.cmds(tgt)
            with self._autocast():
                f = self.model.extractor(lid, goal)
                pred = self.model.head(f[torch.from_numpy(win).to(self.dev)])  # [T,8,2]
            se = (pred.float() - tgt) ** 2
            if self.vmask is not None:
                se = expectile.apply(se, pred, tgt, self.a.v_expectile, self.vmask[wf])
            if self.a.loss_steps == "last":  # the deployed output only
                loss = (se[:, -1] * (self.w[wf[:, -1]] * m)[:, None]).sum() / (m.sum() * 2)
            else:
                loss = (se * (self.w[wf] * m[:, None])[..., None]).sum() / (m.sum() * SEQ_LEN * 2)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return float(loss.item())

    def validate(self) -> dict:
        if self.a.model == "cnn":
            pred = predict_torch(self.model, self.pval, 1024, self.dev)
            extra = {}
        else:
            if self.a.freeze_extractor:
                pred, steps = self._validate_frozen()
            else:
                pred, steps = predict_torch(self.model, self.pval, 1024, self.dev, all_steps=True)
            bounds = self.val.episode_bounds()
            wf = all_windows(bounds, SEQ_LEN)
            extra = {"val_loss_all_steps": float(((steps - self.pval.target[wf]) ** 2).mean())}
        se = (pred - self.pval.target) ** 2
        if self._mixture():
            extra["val_nll"] = self._val_nll()
        if self._expectile():
            extra["val_objective"] = expectile.objective(pred, self.pval.target, self.a.v_expectile, self.val_vmask)
        return {"val_loss": float(se.mean()), "val_mse_v": float(se[:, 0].mean()),
                "val_mse_w": float(se[:, 1].mean()), **extra}

    # ------------------------------------------------------------------ loop
    def run(self):
        a, st = self.a, self.state
        try:
            from tqdm import tqdm
        except ImportError:  # pragma: no cover
            tqdm = None
        if self.init_model is not None and not st["history"] and st["batch"] == 0 and "init_val" not in st:
            st["init_val"] = self.validate()
            print(f"--init-from {a.init_from}: eval1 val {st['init_val']['val_loss']:.4f} before fine-tuning", flush=True)
        last_ck = time.time()
        self._run_batches = 0
        n_items = self.train.n if a.model == "cnn" or a.freeze_extractor else len(self.chunks)
        while st["epoch"] < a.epochs and not st["done"]:
            ep = st["epoch"]
            order = epoch_order(n_items, a.seed, ep)
            nb = self.n_batches()
            bar = None
            if tqdm is not None and not a.no_progress:
                bar = tqdm(total=nb, initial=st["batch"], desc=f"epoch {ep + 1}/{a.epochs}", mininterval=2.0,
                           file=sys.stderr, dynamic_ncols=True)
            t_seg = time.time()
            while st["batch"] < nb:
                loss = self.step(order, st["batch"])
                self._run_batches += 1
                st["batch"] += 1
                st["sum_loss"] += loss
                st["n_batches"] += 1
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{st['sum_loss'] / st['n_batches']:.4f}", refresh=False)
                kill = a.stop_after_batches is not None and self._run_batches >= a.stop_after_batches
                if (time.time() - last_ck > a.checkpoint_minutes * 60 or kill) and st["batch"] < nb:
                    now = time.time()
                    st["epoch_wall_s"] += now - t_seg
                    st["wall_time_s"] += now - t_seg
                    t_seg = now
                    self._save("last.pt", True)
                    last_ck = time.time()
                    if kill:
                        print(f"stopping after {a.stop_after_batches} batches (simulated kill)", flush=True)
                        return
            if bar is not None:
                bar.close()
            t_val = time.time()
            val = self.validate()
            now = time.time()
            st["epoch_wall_s"] += now - t_seg
            st["wall_time_s"] += now - t_seg
            rec = {"epoch": ep + 1, "train_loss": st["sum_loss"] / max(st["n_batches"], 1), **val,
                   "lr": self.opt.param_groups[0]["lr"], "epoch_wall_s": st["epoch_wall_s"],
                   "val_wall_s": now - t_val, "s_per_batch": (st["epoch_wall_s"] - (now - t_val)) / max(nb, 1),
                   "wall_time_s": st["wall_time_s"]}
            st["history"].append(rec)
            key = self._select_key()
            self.sched.step(val[key])
            improved = val[key] < st["best_val"]
            if improved:
                st["best_val"], st["best_epoch"], st["bad_epochs"] = val[key], ep + 1, 0
            else:
                st["bad_epochs"] += 1
            st.update(epoch=ep + 1, batch=0, sum_loss=0.0, n_batches=0, epoch_wall_s=0.0)
            if st["bad_epochs"] >= a.patience:
                st["done"] = True
                print(f"early stopping: no eval1 improvement for {a.patience} epochs", flush=True)
            if improved:
                self._save("best.pt", False)
            self._save("last.pt", True)
            last_ck = time.time()
            self.write_logs()
            nll_txt = f"nll {val['val_nll']:.4f} " if "val_nll" in val else ""
            if "val_objective" in val:
                nll_txt += f"expectile objective {val['val_objective']:.4f} "
            print(f"epoch {ep + 1}: train {rec['train_loss']:.4f} val {val['val_loss']:.4f} "
                  f"(v {val['val_mse_v']:.4f}, w {val['val_mse_w']:.4f}) lr {rec['lr']:.2e} "
                  f"{nll_txt}{rec['epoch_wall_s']:.1f}s ({rec['s_per_batch']:.3f} s/batch){' *best*' if improved else ''}",
                  flush=True)
        self.finish()

    def write_logs(self):
        h = self.state["history"]
        (self.out / "log.json").write_text(json.dumps(h, indent=1))
        if h:
            keys = list(dict.fromkeys(k for r in h for k in r))
            with open(self.out / "log.csv", "w", newline="") as f:
                wr = csv.DictWriter(f, fieldnames=keys)
                wr.writeheader()
                wr.writerows(h)

    def finish(self):
        s = self.summary()
        (self.out / "summary.json").write_text(json.dumps(s, indent=1))
        bp = self.out / "best.pt"
        if bp.exists():  # refresh the final-run summary inside best.pt (weights unchanged)
            ck = torch.load(bp, map_location="cpu", weights_only=False)
            ck["summary"] = s
            torch.save(ck, self.out / "best.pt.tmp")
            os.replace(self.out / "best.pt.tmp", bp)
        print(f"done: {s['epochs']} epochs, best val {s['best_val_loss']} (epoch {s['best_epoch']}), "
              f"{s['wall_time_s']:.0f}s -> {self.out}", flush=True)


def main(argv=None):
    a = parse_args(argv)
    t = Trainer(a)
    if a.resume:
        t.resume()
    t.run()
    return t


if __name__ == "__main__":
    main()
