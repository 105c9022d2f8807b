"""Export trained (or random-init) models to ONNX + metadata JSON + Rust reference fixtures.

    python -m e2enav_train.export --ckpt runs/cnn            # best.pt of a run -> models/cnn.{onnx,json}
    python -m e2enav_train.export --ckpt runs/cnn_lstm       # -> cnn_lstm_{extractor,head}.onnx, cnn_lstm.json
    python -m e2enav_train.export --random-init --seed 0 [--data ../data/synthetic]   # both, random weights
    python -m e2enav_train.export --add-head-split ../models/cnn_lstm.json   # split head for an existing export

Outputs (to --out, default models/): cnn.onnx, cnn.json, cnn_lstm_extractor.onnx, cnn_lstm_head.onnx,
cnn_lstm_head_project.onnx + cnn_lstm_head_recurrent.onnx (the head split so each frame's input
projections are computed once), cnn_lstm.json, and fixtures/cnn_reference.json, fixtures/cnn_lstm_reference.json.
"""
from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from . import FORMAT
from .common import MODELS_DIR, f32list, set_threads, sha256_file, seed_all
from .data import load_split, split_stats
from .nets import FEATURE_SIZE, SEQ_LEN, DeployHead, HeadProjection, HeadRecurrence, VELOCITY_SIZE, build_model, default_config, random_cnn_inputs
from .preprocess import (ANGLE_INCREMENT, ANGLE_MIN, BEAMS, NO_RETURN_SENTINEL, RANGE_MAX, RANGE_MIN, V_MAX, W_MAX,
                         denormalize_cmd, identity_stats, normalize_cmd, preprocess_goal, preprocess_lidar)

OPSET = 17
HEAD_SPLIT_TOL = 1e-5


# ----------------------------------------------------------------------------- ONNX

def onnx_export(module: nn.Module, args: tuple, path: Path, input_names, output_names, dynamic_batch=True):
    module.eval()
    dyn = {n: {0: "batch"} for n in list(input_names) + list(output_names)} if dynamic_batch else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, args, str(path), input_names=list(input_names), output_names=list(output_names),
                          dynamic_axes=dyn, opset_version=OPSET, do_constant_folding=True, dynamo=False)
    import onnx
    onnx.checker.check_model(onnx.load(str(path)))


def ort_session(path):
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def io_entry(path: Path, inputs, outputs) -> dict:
    return {"file": path.name, "sha256": sha256_file(path),
            "inputs": [{"name": n, "shape": s} for n, s in inputs],
            "outputs": [{"name": n, "shape": s} for n, s in outputs]}


class _ExtractorWrap(nn.Module):
    def __init__(self, ex):
        super().__init__()
        self.ex = ex

    def forward(self, lidar, goal):
        return self.ex(lidar, goal)


def check_head_split(head, deploy, n=16, seed=123) -> float:
    """max |DeployHead(x) - SteeringHead(x)[:, -1]| on random feature sequences (eval mode)."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, SEQ_LEN, FEATURE_SIZE, generator=g) * 2 - 1
    head.eval()
    deploy.eval()
    with torch.no_grad():
        err = (deploy(x) - head(x)[:, -1]).abs().max().item()
    return float(err)


# ----------------------------------------------------------------------------- metadata

def lidar_meta() -> dict:
    return {"beams": BEAMS, "angle_min": ANGLE_MIN, "angle_increment": ANGLE_INCREMENT, "range_min": RANGE_MIN,
            "range_max": RANGE_MAX, "no_return_sentinel": NO_RETURN_SENTINEL}


def write_json(path: Path, obj):
    path.write_text(json.dumps(obj, indent=2) + "\n")


# ----------------------------------------------------------------------------- fixture frames

def _special_values(lidar: np.ndarray) -> np.ndarray:
    """Inject every edge case the runtime's preprocessing must handle into a [F,360] raw block."""
    x = lidar.copy()
    f = x.shape[0]
    cases = [(0, 0, np.inf), (0, 1, np.nan), (0, 2, -np.inf), (0, 3, 0.0),
             (1 % f, 5, 0.05), (1 % f, 6, 0.0), (1 % f, 7, 3.6), (1 % f, 8, 100.0),
             (2 % f, 10, np.float32(0.12)), (2 % f, 11, np.float32(3.5)), (2 % f, 12, np.float32(0.1199)),
             (2 % f, 13, np.float32(3.5001)), (2 % f, 14, -0.5), (3 % f, 20, np.nan), (3 % f, 21, np.inf)]
    for fr, b, v in cases:
        x[fr, b] = v
    if f >= 6:
        x[4, 100:140] = np.inf
    return x


def _encode_raw(lidar: np.ndarray) -> list:
    out = []
    for row in np.asarray(lidar, np.float32):
        r = []
        for v in row:
            if np.isnan(v):
                r.append("nan")
            elif np.isposinf(v):
                r.append("inf")
            elif np.isneginf(v):
                r.append("-inf")
            else:
                r.append(float(v))
        out.append(r)
    return out


def fixture_source(data_root, n_frames: int, seed: int):
    """(raw lidar [F,360], goal [F,3], step [F]) from one episode of eval2 (or train / synthetic)."""
    s = None
    if data_root is not None:
        for split in ("eval2", "eval1", "train"):
            try:
                s = load_split(data_root, split)
                break
            except FileNotFoundError:
                continue
    if s is None:
        from .synthetic import generate_split
        cols, _ = generate_split(400, ["synth"], np.random.default_rng(seed))
        lid, goal, step, ep = (np.asarray(cols[k]) for k in ("lidar", "goal", "step", "episode"))
    else:
        lid, goal, step, ep = s.lidar_raw, s.goal, s.step, s.episode
    from .data import episode_bounds
    b = episode_bounds(ep)
    long = [(a, e) for a, e in b if e - a >= n_frames]
    if not long:  # fall back: any consecutive frames
        a = 0
    else:
        a = int(long[0][0])
    a = max(0, min(a, len(lid) - n_frames))  # n_frames whole, where the split has them
    sl = slice(a, a + n_frames)
    return np.asarray(lid[sl], np.float32), np.asarray(goal[sl], np.float32), np.asarray(step[sl])


def frames_block(raw, goal, stats):
    lidar_n = preprocess_lidar(raw, stats["lidar_mean"], stats["lidar_std"])
    goal_n = preprocess_goal(goal, stats["goal_mean"], stats["goal_std"])
    return lidar_n, goal_n


FIXTURE_NOTE = ("raw_lidar: finite ranges are JSON numbers, non-finite ones the strings \"inf\", \"-inf\", \"nan\". "
                "All numbers are exact float32 values. lidar_norm/goal_norm = preprocess (float32 arithmetic, "
                "range limits compared as float32); outputs from PyTorch eval mode, float32.")


# Measured (v, ω) for the fixture frames of a CNN with the velocity input: a fixed cycle from rest
# through cruising and hard turns of both signs (any valid values check the arithmetic).
FIXTURE_VELOCITIES = np.array([[0.0, 0.0], [0.07, 0.64], [0.22, 1.92], [0.15, -1.1], [0.22, 0.0], [0.0, -2.5]],
                              np.float32)


def fixture_velocity(model, n: int) -> np.ndarray | None:
    """The raw velocity fed with n fixture frames (None for a model without the input)."""
    if not getattr(model, "velocity_input", False):
        return None
    return FIXTURE_VELOCITIES[np.arange(n) % len(FIXTURE_VELOCITIES)]


def velocity_fields(velocity, stats) -> dict:
    """The fixture's velocity fields: raw, and normalised as the runtime does (command statistics)."""
    if velocity is None:
        return {}
    return {"velocity": f32list(velocity), "velocity_norm": f32list(normalize_cmd(velocity, stats["cmd_mean"], stats["cmd_std"]))}


def cnn_outputs(model, raw, goal, stats, velocity=None):
    """(lidar_norm, goal_norm, cmd_norm, cmd) of the CNN on raw frames, PyTorch eval mode, float32;
    `velocity` [F,2] raw (m/s, rad/s) for a model with the velocity input."""
    lidar_n, goal_n = frames_block(raw, goal, stats)
    model.eval()
    extra = ()
    if getattr(model, "velocity_input", False):
        if velocity is None:
            raise ValueError("cnn_outputs: the model takes the measured velocity, none given")
        extra = (torch.from_numpy(normalize_cmd(velocity, stats["cmd_mean"], stats["cmd_std"])),)
    with torch.no_grad():
        out = model(torch.from_numpy(lidar_n), torch.from_numpy(goal_n), *extra).numpy().astype(np.float32)
    return lidar_n, goal_n, out, denormalize_cmd(out, stats["cmd_mean"], stats["cmd_std"])


def write_cnn_fixture(model, stats, path: Path, data_root, seed):
    raw, goal, _ = fixture_source(data_root, 6, seed)
    raw = _special_values(raw)
    goal = goal.copy()
    goal[-1] = [0.0, 0.0, 0.0]
    vel = fixture_velocity(model, len(raw))
    lidar_n, goal_n, out, cmd = cnn_outputs(model, raw, goal, stats, vel)
    write_json(path, {"note": FIXTURE_NOTE, "raw_lidar_encoding": "inline-strings", "normalization": stats,
                      "raw_lidar": _encode_raw(raw), "goal_robot": f32list(goal), "lidar_norm": f32list(lidar_n),
                      "goal_norm": f32list(goal_n), **velocity_fields(vel, stats), "cmd_norm": f32list(out),
                      "cmd": f32list(cmd)})


def write_cnn_lstm_fixture(model, deploy, stats, path: Path, data_root, seed, n_frames=12):
    raw, goal, step = fixture_source(data_root, n_frames, seed)
    raw = _special_values(raw)
    lidar_n, goal_n = frames_block(raw, goal, stats)
    model.eval()
    with torch.no_grad():
        feats = model.extractor(torch.from_numpy(lidar_n), torch.from_numpy(goal_n))
    f = feats.shape[0]
    ends = sorted(set([0, 3, SEQ_LEN - 1, min(SEQ_LEN + 1, f - 1), f - 1]))
    windows = []
    for e in ends:
        idx = np.maximum(np.arange(e - SEQ_LEN + 1, e + 1), 0)  # first frame repeated before the start
        w = feats[torch.from_numpy(idx)].unsqueeze(0)
        with torch.no_grad():
            full = model.head(w)[:, -1]
            dep = deploy(w)
        assert (full - dep).abs().max().item() <= HEAD_SPLIT_TOL
        cn = full.numpy().astype(np.float32)
        windows.append({"end_frame": int(e), "frame_indices": idx.tolist(), "features": f32list(w[0].numpy()),
                        "head_cmd_norm": f32list(cn[0]),
                        "head_cmd": f32list(denormalize_cmd(cn, stats["cmd_mean"], stats["cmd_std"])[0])})
    write_json(path, {"note": FIXTURE_NOTE + " windows: features of frame_indices (oldest first; indices <0 "
                                             "clamp to frame 0 = start-up padding by repetition); head_cmd_norm = "
                                             "last step of the bidirectional head.",
                      "raw_lidar_encoding": "inline-strings", "normalization": stats, "sequence_length": SEQ_LEN,
                      "step": [int(v) for v in step], "raw_lidar": _encode_raw(raw), "goal_robot": f32list(goal),
                      "lidar_norm": f32list(lidar_n), "goal_norm": f32list(goal_n),
                      "features": f32list(feats.numpy()), "windows": windows})


PARITY_FRAMES = 120


def parity_source(data_root, n_frames: int, seed: int):
    """n_frames consecutive frames from the start of an eval2 episode at least that long (else
    from the start of the longest one, running on into the next: the arithmetic is what is
    checked), with the edge-case ranges of the small fixtures injected into the first frames."""
    raw, goal, step = fixture_source(data_root, n_frames, seed)
    return _special_values(raw), goal.copy(), step


def write_cnn_parity(model, stats, path: Path, data_root, seed, n_frames=PARITY_FRAMES):
    """``cnn_parity.json``: n_frames frames with PyTorch's outputs (normalised and in robot units),
    for the runtime's tract-vs-PyTorch parity test over at least 100 frames (issue 13)."""
    raw, goal, step = parity_source(data_root, n_frames, seed)
    vel = fixture_velocity(model, len(raw))
    _, _, out, cmd = cnn_outputs(model, raw, goal, stats, vel)
    write_json(path, {"note": FIXTURE_NOTE, "raw_lidar_encoding": "inline-strings", "normalization": stats,
                      "frames": int(len(raw)), "step": [int(v) for v in step], "raw_lidar": _encode_raw(raw),
                      "goal_robot": f32list(goal), **velocity_fields(vel, stats), "cmd_norm": f32list(out),
                      "cmd": f32list(cmd)})


def write_cnn_lstm_parity(model, stats, path: Path, data_root, seed, n_frames=PARITY_FRAMES):
    """``cnn_lstm_parity.json``: n_frames frames and the full bidirectional PyTorch head's output
    for the window of extractor features ending at each frame (start-up padding by repetition of
    frame 0, as the runtime's ``repeat_first``): the whole path, extractor → ring → head. The
    features themselves are checked on the 12 frames of ``cnn_lstm_reference.json``."""
    raw, goal, step = parity_source(data_root, n_frames, seed)
    lidar_n, goal_n = frames_block(raw, goal, stats)
    model.eval()
    with torch.no_grad():
        feats = model.extractor(torch.from_numpy(lidar_n), torch.from_numpy(goal_n))
        idx = np.maximum(np.arange(len(raw))[:, None] + np.arange(-SEQ_LEN + 1, 1)[None, :], 0)
        heads = model.head(feats[torch.from_numpy(idx)])[:, -1].numpy().astype(np.float32)
    cmd = denormalize_cmd(heads, stats["cmd_mean"], stats["cmd_std"])
    write_json(path, {"note": FIXTURE_NOTE + " head_cmd_norm[i]: the full bidirectional head's last step on the "
                                             "window of features ending at frame i (frames < 0 = frame 0).",
                      "raw_lidar_encoding": "inline-strings", "normalization": stats, "sequence_length": SEQ_LEN,
                      "frames": int(len(raw)), "step": [int(v) for v in step], "raw_lidar": _encode_raw(raw),
                      "goal_robot": f32list(goal), "head_cmd_norm": f32list(heads), "head_cmd": f32list(cmd)})


def write_parity_for_export(json_path, data_root, fixtures: Path, seed: int = 0) -> Path:
    """The parity fixture of an existing export, PyTorch rebuilt from its ONNX weights
    (``onnx_import``, checked there against onnxruntime)."""
    from .onnx_import import import_model
    model, stats, meta = import_model(json_path)
    fixtures.mkdir(parents=True, exist_ok=True)
    path = fixtures / f"{meta['kind']}_parity.json"
    (write_cnn_parity if meta["kind"] == "cnn" else write_cnn_lstm_parity)(model, stats, path, data_root, seed)
    print(f"{path}: {PARITY_FRAMES} frames")
    return path


# ----------------------------------------------------------------------------- main export

def ort_vs_torch_cnn(path, model, n=8, seed=0):
    args, feed = random_cnn_inputs(model, n, torch.Generator().manual_seed(seed))
    with torch.no_grad():
        ref = model(*args).numpy()
    out = ort_session(path).run(None, feed)[0]
    return float(np.abs(out - ref).max())


def cnn_inputs(model) -> list:
    """The CNN's ONNX inputs, in order: lidar, goal, and the measured velocity for a model that takes it."""
    ins = [("lidar", [1, BEAMS]), ("goal", [1, 3])]
    return ins + [("velocity", [1, VELOCITY_SIZE])] if getattr(model, "velocity_input", False) else ins


def export_cnn(model, stats, out: Path, fixtures: Path, training, data_root, seed):
    model.eval()
    p = out / "cnn.onnx"
    ins = cnn_inputs(model)
    onnx_export(model, tuple(torch.zeros(*s) for _, s in ins), p, [n for n, _ in ins], ["cmd"])
    err = ort_vs_torch_cnn(p, model)
    meta = {"format": FORMAT, "kind": "cnn", "trained": training is not None,
            "onnx": {"model": io_entry(p, ins, [("cmd", [1, 2])])},
            "lidar": lidar_meta(), "normalization": stats, "robot_limits": {"v_max": V_MAX, "w_max": W_MAX},
            "training": training}
    write_json(out / "cnn.json", meta)
    write_cnn_fixture(model, stats, fixtures / "cnn_reference.json", data_root, seed)
    write_cnn_parity(model, stats, fixtures / "cnn_parity.json", data_root, seed)
    print(f"cnn: {p} (ort vs torch max abs err {err:.2e})")
    return {"cnn_ort_err": err}


def export_head_split(deploy: DeployHead, out: Path, seed: int = 0, n: int = 16) -> tuple[dict, float]:
    """The deployment head in two graphs (issue 15): ``cnn_lstm_head_project.onnx`` (per frame,
    once: both directions' input projections) and ``cnn_lstm_head_recurrent.onnx`` (per tick: the
    recurrent part over the window of projections). Returns their metadata entries and the max
    |onnxruntime(split) − DeployHead| on random windows; refuses a split that differs by > 1e-5."""
    h = deploy.hidden
    proj, rec = HeadProjection(deploy).eval(), HeadRecurrence(deploy).eval()
    pp, pr = out / "cnn_lstm_head_project.onnx", out / "cnn_lstm_head_recurrent.onnx"
    onnx_export(proj, (torch.zeros(1, FEATURE_SIZE),), pp, ["features"], ["gates"])
    onnx_export(rec, (torch.zeros(1, SEQ_LEN, 4 * h), torch.zeros(1, 4 * h)), pr, ["fw_gates", "bw_gates"], ["cmd"])
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, SEQ_LEN, FEATURE_SIZE, generator=g) * 2 - 1
    with torch.no_grad():
        ref = deploy(x).numpy()
    sp, sr = ort_session(pp), ort_session(pr)
    gates = sp.run(None, {"features": x.reshape(n * SEQ_LEN, FEATURE_SIZE).numpy()})[0].reshape(n, SEQ_LEN, 8 * h)
    got = sr.run(None, {"fw_gates": np.ascontiguousarray(gates[:, :, :4 * h]),
                        "bw_gates": np.ascontiguousarray(gates[:, -1, 4 * h:])})[0]
    err = float(np.abs(got - ref).max())
    if err > HEAD_SPLIT_TOL:
        raise SystemExit(f"split head (project + recurrent) differs from the deployment head: {err:.3e} > {HEAD_SPLIT_TOL}")
    entries = {"head_project": io_entry(pp, [("features", [1, FEATURE_SIZE])], [("gates", [1, 8 * h])]),
               "head_recurrent": io_entry(pr, [("fw_gates", [1, SEQ_LEN, 4 * h]), ("bw_gates", [1, 4 * h])],
                                          [("cmd", [1, 2])])}
    return entries, err


def add_head_split(json_path) -> float:
    """Add the split head to an existing CNN-LSTM export (weights read back from its ONNX files,
    ``onnx_import``): writes the two graphs beside it and their entries into its metadata."""
    from .onnx_import import import_model
    jp = Path(json_path)
    model, _, meta = import_model(jp)
    if meta["kind"] != "cnn_lstm":
        raise SystemExit(f"{jp}: field 'kind' is {meta['kind']!r}, expected 'cnn_lstm'")
    entries, err = export_head_split(DeployHead(model.head).eval(), jp.parent)
    meta["onnx"].update(entries)
    write_json(jp, meta)
    print(f"{jp}: split head added (max |split − deployment head| {err:.2e})")
    return err


def export_cnn_lstm(model, stats, out: Path, fixtures: Path, training, data_root, seed):
    model.eval()
    deploy = DeployHead(model.head).eval()
    split_err = check_head_split(model.head, deploy)
    if split_err > HEAD_SPLIT_TOL:
        raise SystemExit(f"deployment head differs from the bidirectional head: {split_err:.3e} > {HEAD_SPLIT_TOL}")
    pe, ph = out / "cnn_lstm_extractor.onnx", out / "cnn_lstm_head.onnx"
    onnx_export(_ExtractorWrap(model.extractor), (torch.zeros(1, BEAMS), torch.zeros(1, 3)), pe, ["lidar", "goal"],
                ["features"])
    onnx_export(deploy, (torch.zeros(1, SEQ_LEN, FEATURE_SIZE),), ph, ["features"], ["cmd"])
    # onnxruntime checks: extractor, and head vs the FULL bidirectional PyTorch head
    g = torch.Generator().manual_seed(seed)
    lid, gl = torch.randn(SEQ_LEN, BEAMS, generator=g), torch.randn(SEQ_LEN, 3, generator=g)
    with torch.no_grad():
        f_ref = model.extractor(lid, gl)
        c_ref = model.head(f_ref.unsqueeze(0))[:, -1].numpy()
    f_ort = ort_session(pe).run(None, {"lidar": lid.numpy(), "goal": gl.numpy()})[0]
    c_ort = ort_session(ph).run(None, {"features": f_ref.unsqueeze(0).numpy()})[0]
    e_err, h_err = float(np.abs(f_ort - f_ref.numpy()).max()), float(np.abs(c_ort - c_ref).max())
    split_entries, s_err = export_head_split(deploy, out, seed)
    meta = {"format": FORMAT, "kind": "cnn_lstm", "trained": training is not None,
            "onnx": {"extractor": io_entry(pe, [("lidar", [1, BEAMS]), ("goal", [1, 3])],
                                           [("features", [1, FEATURE_SIZE])]),
                     "head": io_entry(ph, [("features", [1, SEQ_LEN, FEATURE_SIZE])], [("cmd", [1, 2])]),
                     **split_entries},
            "lidar": lidar_meta(), "normalization": stats, "sequence_length": SEQ_LEN, "feature_size": FEATURE_SIZE,
            "robot_limits": {"v_max": V_MAX, "w_max": W_MAX}, "training": training}
    write_json(out / "cnn_lstm.json", meta)
    write_cnn_lstm_fixture(model, deploy, stats, fixtures / "cnn_lstm_reference.json", data_root, seed)
    write_cnn_lstm_parity(model, stats, fixtures / "cnn_lstm_parity.json", data_root, seed)
    print(f"cnn_lstm: {pe}, {ph} (head split err {split_err:.2e}; ort vs torch: extractor {e_err:.2e}, "
          f"head {h_err:.2e})")
    return {"head_split_err": split_err, "extractor_ort_err": e_err, "head_ort_err": h_err, "head_project_recurrent_err": s_err}


def load_checkpoint(path) -> dict:
    p = Path(path)
    if p.is_dir():
        p = p / "best.pt"
    return torch.load(p, map_location="cpu", weights_only=False)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", action="append", default=[], help="run dir (uses best.pt) or .pt file; repeatable")
    ap.add_argument("--random-init", action="store_true", help="export random weights (runtime tests)")
    ap.add_argument("--add-head-split", metavar="CNN_LSTM_JSON", default=None,
                    help="only add the split head (project + recurrent graphs) to an existing CNN-LSTM export")
    ap.add_argument("--parity-fixtures", metavar="MODEL_JSON", action="append", default=[],
                    help="write <kind>_parity.json for an existing export (weights from its ONNX) into --fixtures; repeatable")
    ap.add_argument("--model", choices=["cnn", "cnn_lstm", "all"], default="all", help="with --random-init")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", default=None, help="dataset root: normalisation for --random-init, fixture frames")
    ap.add_argument("--out", default=str(MODELS_DIR))
    ap.add_argument("--fixtures", default=None, help="fixture dir (default <out>/fixtures)")
    a = ap.parse_args(argv)
    set_threads(2)
    if a.add_head_split:
        return {"head_project_recurrent_err": add_head_split(a.add_head_split)}
    if a.parity_fixtures:
        if not a.data:
            ap.error("--parity-fixtures needs --data (the dataset root its frames come from)")
        fx = Path(a.fixtures) if a.fixtures else Path(a.out) / "fixtures"
        return {str(j): str(write_parity_for_export(j, a.data, fx, a.seed)) for j in a.parity_fixtures}
    out = Path(a.out)
    fixtures = Path(a.fixtures) if a.fixtures else out / "fixtures"
    out.mkdir(parents=True, exist_ok=True)
    fixtures.mkdir(parents=True, exist_ok=True)
    jobs = []  # (model, stats, training, data_root)
    if a.random_init:
        stats = split_stats(load_split(a.data, "train")) if a.data else identity_stats()
        kinds = ["cnn", "cnn_lstm"] if a.model == "all" else [a.model]
        for k in kinds:
            seed_all(a.seed)
            jobs.append((build_model(default_config(k)), stats, None, a.data))
    else:
        if not a.ckpt:
            ap.error("give --ckpt RUN_DIR (or --random-init)")
        for c in a.ckpt:
            ck = load_checkpoint(c)
            m = build_model(ck["config"])
            m.load_state_dict(ck["model"])
            jobs.append((m, ck["stats"], ck.get("summary"), a.data or ck.get("data_root")))
    report = {}
    for m, stats, training, data_root in jobs:
        fn = export_cnn if m.kind == "cnn" else export_cnn_lstm
        report.update(fn(m, stats, out, fixtures, training, data_root, a.seed))
    return report


if __name__ == "__main__":
    main()
