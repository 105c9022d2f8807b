"""Dataset loading (the simulator's .npy format) and CNN-LSTM chunk/window construction."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .preprocess import RANGE_MAX, RANGE_MIN, compute_stats, lidar_substitute, normalize_cmd, preprocess_goal, preprocess_lidar

SPLITS = ("train", "eval1", "eval2")
FLAG_HARD_TURN = 1
FLAG_STARTUP = 2
FLAG_NEAR_OBSTACLE = 4


@dataclass
class Split:
    name: str
    meta: dict
    lidar_raw: np.ndarray  # [N,360] float32 (raw, may contain inf/nan)
    goal: np.ndarray  # [N,3]
    cmd: np.ndarray  # [N,2]
    episode: np.ndarray
    step: np.ndarray
    world: np.ndarray
    flags: np.ndarray
    sim_time: np.ndarray
    # [N,2] the robot's measured (v, ω) at the scan; None where the dataset predates velocity.npy
    velocity: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.cmd.shape[0])

    @property
    def range_min(self) -> float:
        return float(self.meta.get("lidar", {}).get("range_min", RANGE_MIN))

    @property
    def range_max(self) -> float:
        return float(self.meta.get("lidar", {}).get("range_max", RANGE_MAX))

    def episode_bounds(self) -> np.ndarray:
        """[E,2] (start, end) half-open frame ranges of contiguous episodes."""
        return episode_bounds(self.episode)


def episode_bounds(episode: np.ndarray) -> np.ndarray:
    n = len(episode)
    if n == 0:
        return np.zeros((0, 2), np.int64)
    cut = np.flatnonzero(np.diff(episode) != 0) + 1
    starts = np.concatenate([[0], cut])
    ends = np.concatenate([cut, [n]])
    return np.stack([starts, ends], 1).astype(np.int64)


def load_split(root, split: str, max_frames: int | None = None, mmap: bool = True) -> Split:
    d = Path(root) / split
    meta = json.loads((d / "meta.json").read_text()) if (d / "meta.json").exists() else {}

    def ld(name, default=None):
        p = d / f"{name}.npy"
        if not p.exists():
            if default is None:
                raise FileNotFoundError(p)
            return default
        return np.load(p, mmap_mode="r" if mmap else None)

    cmd = ld("cmd")
    n = cmd.shape[0]
    if max_frames is not None and max_frames < n:
        # cut at an episode boundary where possible so episodes stay whole
        ep = np.asarray(ld("episode")[: max_frames + 1])
        cut = max_frames
        b = np.flatnonzero(np.diff(ep) != 0) + 1
        b = b[b <= max_frames]
        if len(b):
            cut = int(b[-1])
        n = cut
    sl = slice(0, n)
    zeros_u8 = np.zeros(cmd.shape[0], np.uint8)
    return Split(
        name=split, meta=meta,
        lidar_raw=np.asarray(ld("lidar")[sl], dtype=np.float32),
        goal=np.asarray(ld("goal")[sl], dtype=np.float32),
        cmd=np.asarray(cmd[sl], dtype=np.float32),
        episode=np.asarray(ld("episode")[sl]).astype(np.int64),
        step=np.asarray(ld("step")[sl]).astype(np.int64),
        world=np.asarray(ld("world", zeros_u8)[sl]),
        flags=np.asarray(ld("flags", zeros_u8)[sl]),
        sim_time=np.asarray(ld("sim_time", np.zeros(cmd.shape[0], np.float32))[sl]),
        velocity=np.asarray(ld("velocity")[sl], dtype=np.float32) if (d / "velocity.npy").exists() else None,
    )


def load_split_dir(d) -> Split:
    """A split by its directory (e.g. one DAgger rollout shard)."""
    d = Path(d)
    return load_split(d.parent, d.name)


def concat_splits(parts: list[Split], name: str = "train") -> Split:
    """Aggregate splits (DAgger: the demonstrations plus every iteration's rollouts).

    Episode ids are made unique per part (part k's ids are renumbered from the end of part
    k-1's), so episode boundaries never merge across parts; world ids are remapped to the index of
    the world's name in the merged ``worlds`` list. Lidar metadata must agree (same range limits).
    """
    if not parts:
        raise ValueError("concat_splits: no splits given")
    lid0 = {k: parts[0].meta.get("lidar", {}).get(k) for k in ("range_min", "range_max", "beams")}
    worlds: list[str] = []
    eps, wids = [], []
    next_ep = 0
    for p in parts:
        lid = {k: p.meta.get("lidar", {}).get(k) for k in lid0}
        if lid != lid0:
            raise ValueError(f"concat_splits: lidar metadata {lid} of a part differs from the first part's {lid0}")
        names = p.meta.get("worlds", [])
        for w in names:
            if w not in worlds:
                worlds.append(w)
        remap = np.array([worlds.index(w) for w in names] or [0], np.int64)
        w = np.asarray(p.world, np.int64)
        wids.append(remap[np.clip(w, 0, len(remap) - 1)].astype(np.uint8))
        # renumber episodes 0.. in order of appearance within the part, then offset
        b = episode_bounds(p.episode)
        e = np.empty(p.n, np.int64)
        for j, (s0, s1) in enumerate(b):
            e[s0:s1] = next_ep + j
        next_ep += len(b)
        eps.append(e)
    meta = dict(parts[0].meta)
    meta["worlds"] = worlds
    meta["parts"] = [{"frames": p.n, "worlds": p.meta.get("worlds", []), **({"dagger": p.meta["dagger"]} if "dagger" in p.meta else {})}
                     for p in parts]
    cat = lambda f: np.concatenate([np.asarray(getattr(p, f)) for p in parts])
    return Split(name=name, meta=meta, lidar_raw=cat("lidar_raw"), goal=cat("goal"), cmd=cat("cmd"),
                 episode=np.concatenate(eps), step=cat("step"), world=np.concatenate(wids), flags=cat("flags"),
                 sim_time=cat("sim_time"),
                 # the measured velocity only where every part has it (an aggregate with older data has none)
                 velocity=cat("velocity") if all(p.velocity is not None for p in parts) else None)


def split_stats(s: Split) -> dict:
    return compute_stats(s.lidar_raw, s.goal, s.cmd, s.range_min, s.range_max)


def dataset_stats(root, max_frames=None) -> dict:
    return split_stats(load_split(root, "train", max_frames))


@dataclass
class Prepared:
    """Normalised float32 arrays ready for the networks."""
    split: Split
    lidar: np.ndarray  # [N,360]
    goal: np.ndarray  # [N,3]
    target: np.ndarray  # [N,2]
    # [N,2] the measured (v, ω), normalised with the command's statistics; None without velocity.npy
    velocity: np.ndarray | None = None


def prepare(s: Split, stats: dict) -> Prepared:
    return Prepared(
        split=s,
        lidar=preprocess_lidar(s.lidar_raw, stats["lidar_mean"], stats["lidar_std"], s.range_min, s.range_max),
        goal=preprocess_goal(s.goal, stats["goal_mean"], stats["goal_std"]),
        target=normalize_cmd(s.cmd, stats["cmd_mean"], stats["cmd_std"]),
        velocity=None if s.velocity is None else normalize_cmd(s.velocity, stats["cmd_mean"], stats["cmd_std"]),
    )


# ----------------------------------------------------------------------------- CNN-LSTM windows

def window_index(frame: int, ep_start: int, seq_len: int = 8) -> np.ndarray:
    """Frame indices of the window ending at `frame` (oldest first); before the episode's first
    frame, the first frame is repeated (thesis: start-up windows padded by repetition)."""
    return np.maximum(np.arange(frame - seq_len + 1, frame + 1), ep_start)


def all_windows(bounds: np.ndarray, seq_len: int = 8) -> np.ndarray:
    """[N,seq_len] the window (`window_index`) of every frame of the episodes in `bounds`."""
    if len(bounds) == 0:
        return np.zeros((0, seq_len), np.int64)
    return np.concatenate([np.maximum(np.arange(s, e)[:, None] + np.arange(-seq_len + 1, 1)[None, :], s)
                           for s, e in bounds])


def make_chunks(bounds: np.ndarray, chunk: int) -> np.ndarray:
    """Tile every episode into target chunks of up to `chunk` frames: [C,3] (target_start,
    target_end, ep_start). Every frame is a target in exactly one chunk."""
    out = []
    for s, e in bounds:
        for t in range(int(s), int(e), chunk):
            out.append((t, min(t + chunk, int(e)), int(s)))
    return np.asarray(out, dtype=np.int64).reshape(-1, 3)


def chunk_batch(chunks: np.ndarray, seq_len: int = 8):
    """For a list of chunks build:
      frames  [F]      unique dataset frames to run the extractor on (context + targets, per chunk)
      win     [T,8]    indices into `frames` (i.e. rows of the extractor output) per target window
      targets [T]      dataset frame index of each window's last frame
      win_frames [T,8] dataset frame index at each window position (for per-step targets)
    Context = the up to seq_len-1 frames before the chunk inside the episode; positions before the
    episode start repeat the first frame."""
    frames, win, targets, win_frames = [], [], [], []
    off = 0
    for t0, t1, es in chunks:
        c0 = max(int(es), int(t0) - seq_len + 1)
        fr = np.arange(c0, int(t1))
        frames.append(fr)
        tg = np.arange(int(t0), int(t1))
        wf = np.maximum(tg[:, None] + np.arange(-seq_len + 1, 1)[None, :], es)  # [T,8] dataset idx
        win.append(wf - c0 + off)
        win_frames.append(wf)
        targets.append(tg)
        off += len(fr)
    return (np.concatenate(frames), np.concatenate(win), np.concatenate(targets), np.concatenate(win_frames))


# ----------------------------------------------------------------------------- class balance

def mask_weights(w: np.ndarray, hit: np.ndarray, factor: float, option: str) -> np.ndarray:
    """Loss weights `w` with the frames where `hit` is true multiplied by `factor`, renormalised to
    mean 1; factor 1 returns `w` unchanged. `option` names the training flag in errors."""
    if not np.isfinite(factor) or factor <= 0:
        raise ValueError(f"{option}: expected a positive finite factor, got {factor}")
    if factor == 1.0:
        return w
    out = np.asarray(w, np.float64) * np.where(hit, factor, 1.0)
    return (out / out.mean()).astype(np.float32)


def flag_weights(w: np.ndarray, flags: np.ndarray, flag: int, factor: float, option: str) -> np.ndarray:
    """`mask_weights` on the frames carrying `flag` (dataset/src/lib.rs)."""
    return mask_weights(w, (np.asarray(flags) & flag) != 0, factor, option)


def near_obstacle_weights(w: np.ndarray, flags: np.ndarray, factor: float) -> np.ndarray:
    """`--near-weight`: the frames whose closest return is under 0.35 m (flag 4) × factor; the
    guards-off losses are collisions, and near-obstacle frames are a small share of the data."""
    return flag_weights(w, flags, FLAG_NEAR_OBSTACLE, factor, "--near-weight")


def startup_weights(w: np.ndarray, flags: np.ndarray, factor: float) -> np.ndarray:
    """`--startup-weight`: an episode's first 8 frames (flag 2) × factor; the robot starts at rest,
    where the expert turns in place before it drives and a one-frame policy cannot see its speed."""
    return flag_weights(w, flags, FLAG_STARTUP, factor, "--startup-weight")


def closest_return(lidar_raw: np.ndarray, range_min: float = RANGE_MIN, range_max: float = RANGE_MAX,
                   rows: int = 65536) -> np.ndarray:
    """[N] the closest valid return of each frame in metres (inf where no beam returned); the
    beams the network sees as -1 (non-finite, below range_min or beyond range_max) do not count."""
    raw = np.asarray(lidar_raw)
    out = np.empty(raw.shape[0], np.float32)
    for a in range(0, raw.shape[0], rows):  # row blocks: no [N,360] temporaries for a 400k-frame aggregate
        r = lidar_substitute(raw[a:a + rows], range_min, range_max)  # the network's rule: invalid -> -1
        out[a:a + rows] = np.where(r < 0, np.float32(np.inf), r).min(axis=1)
    return out


def close_weights(w: np.ndarray, closest: np.ndarray, factor: float, radius: float) -> np.ndarray:
    """`--close-weight`: the frames whose closest return is under `radius` metres × factor,
    renormalised to mean 1. Why: under 0.15 m the expert stops (v < 0.05 m/s) in 63 % of the
    states of the CNN-LSTM's guards-off BARN-like runs and the policy in none, but such frames are
    ~0.5 % of the aggregate; the flag-4 band of `--near-weight` (0.35 m) is mostly driving past a wall."""
    if not np.isfinite(radius) or radius <= 0:
        raise ValueError(f"--close-range: expected a positive distance in metres, got {radius}")
    return mask_weights(w, np.asarray(closest) < radius, factor, "--close-weight")


def omega_weights(cmd: np.ndarray, bin_width: float = 0.2, power: float = 0.5, w_max: float = 2.84,
                  cap: float = 10.0) -> np.ndarray:
    """Per-frame loss weights against the straight-driving imbalance: |omega| binned (bin_width
    rad/s), weight = (bin count)^-power, clipped to `cap` x the smallest, normalised to mean 1."""
    w = np.abs(np.asarray(cmd, np.float64)[:, 1])
    nb = int(np.ceil(w_max / bin_width)) + 1
    b = np.clip((w / bin_width).astype(np.int64), 0, nb - 1)
    counts = np.bincount(b, minlength=nb).astype(np.float64)
    wb = np.where(counts > 0, counts, 1.0) ** (-power)
    wb = np.minimum(wb, wb[counts > 0].min() * cap)
    out = wb[b]
    return (out / out.mean()).astype(np.float32)
