"""Per-frame predictions with deployment semantics (PyTorch or onnxruntime).

CNN: one frame -> cmd. CNN-LSTM: features of every frame, then for frame t the window t-7..t of its
episode (first frame repeated before the episode start) -> last step of the head."""
from __future__ import annotations

import numpy as np
import torch

from .data import Prepared, all_windows, chunk_batch, make_chunks
from .nets import SEQ_LEN


def velocity_tensor(model, prep: Prepared):
    """The normalised measured velocity for a CNN that takes it (None for one that does not)."""
    if not getattr(model, "velocity_input", False):
        return None
    if prep.velocity is None:
        raise ValueError(f"the model takes the measured velocity, but split {prep.split.name!r} has no velocity.npy")
    return torch.from_numpy(prep.velocity)


@torch.no_grad()
def predict_torch(model, prep: Prepared, batch: int = 1024, device="cpu", all_steps: bool = False,
                  chunk: int = 256):
    """Normalised predictions [N,2] (and, for cnn_lstm with all_steps, the per-step outputs [N,8,2] of
    each frame's window)."""
    model.eval()
    dev = torch.device(device)
    lid = torch.from_numpy(prep.lidar)
    goal = torch.from_numpy(prep.goal)
    n = lid.shape[0]
    if model.kind == "cnn":
        vel = velocity_tensor(model, prep)
        out = torch.empty(n, 2)
        for i in range(0, n, batch):
            extra = () if vel is None else (vel[i:i + batch].to(dev),)
            out[i:i + batch] = model(lid[i:i + batch].to(dev), goal[i:i + batch].to(dev), *extra).float().cpu()
        return out.numpy()
    chunks = make_chunks(prep.split.episode_bounds(), chunk)
    out = np.empty((n, 2), np.float32)
    steps = np.empty((n, SEQ_LEN, 2), np.float32) if all_steps else None
    per = max(1, batch // chunk)
    for i in range(0, len(chunks), per):
        frames, win, targets, _ = chunk_batch(chunks[i:i + per], SEQ_LEN)
        fr = torch.from_numpy(frames)
        f = model.extractor(lid[fr].to(dev), goal[fr].to(dev))
        y = model.head(f[torch.from_numpy(win).to(dev)]).float().cpu().numpy()
        out[targets] = y[:, -1]
        if all_steps:
            steps[targets] = y
    return (out, steps) if all_steps else out


def predict_onnx(kind: str, files: dict, prep: Prepared, batch: int = 256):
    """files: {"model": path} for cnn or {"extractor": path, "head": path} for cnn_lstm."""
    from .export import ort_session
    n = prep.lidar.shape[0]
    if kind == "cnn":
        s = ort_session(files["model"])
        takes_velocity = any(i.name == "velocity" for i in s.get_inputs())
        if takes_velocity and prep.velocity is None:
            raise ValueError(f"{files['model']} takes the measured velocity, but split {prep.split.name!r} has no velocity.npy")
        feed = lambda i: ({"velocity": prep.velocity[i:i + batch]} if takes_velocity else {})
        outs = [s.run(None, {"lidar": prep.lidar[i:i + batch], "goal": prep.goal[i:i + batch], **feed(i)})[0]
                for i in range(0, n, batch)]
        return np.concatenate(outs).astype(np.float32)
    se, sh = ort_session(files["extractor"]), ort_session(files["head"])
    feats = np.concatenate([se.run(None, {"lidar": prep.lidar[i:i + batch], "goal": prep.goal[i:i + batch]})[0]
                            for i in range(0, n, batch)])
    # window index of every frame (first frame of its episode repeated before the start)
    win = all_windows(prep.split.episode_bounds(), SEQ_LEN)
    return np.concatenate([sh.run(None, {"features": feats[win[i:i + batch]]})[0]
                           for i in range(0, n, batch)]).astype(np.float32)
