"""int8 variants of shipped exports, for onnxruntime (issue 15, "fewer weight bytes").

    python -m e2enav_train.quantize cnn_lstm.json cnn.json --data ../data/default

For each model metadata file given, writes ``<stem>_int8*.onnx`` beside it and adds
``variants.int8`` to the metadata: the int8 graphs (file, sha256, same signature as f32), the
backends that run them, how they were made, and their measured distance from f32 on validation
frames. The runtime runs them with ``policy.precision = "int8"`` (and ``backend = "onnxruntime"``).

What is quantised, and why (each choice measured against f32 on eval1 frames, the commands'
normalised outputs; see models/README.md "int8 variants"):

* Convolutions 2–9 and the big dense layers: static int8 (QDQ), weights per output channel,
  activations uint8, scales calibrated on frames drawn from the *train* split: min–max for the
  CNN-LSTM's extractor (tanh: bounded), the 0.001–99.999 percentiles for the CNN (LeakyReLU:
  unbounded; a third less error in ω than min–max).
* Not quantised: the first convolution (one input channel: no faster in int8), the goal's dense
  layers (the goal's (x, y, θ) quantised to 8 bits moved ω by 0.37 normalised at worst), and in
  the CNN everything after the flatten but the 6144→512 layer (its concatenated input shares one
  scale; the goal half's range crushed the scan half).
* CNN-LSTM head: dynamic int8 (weights int8 per tensor, activations quantised per run): the LSTM
  becomes onnxruntime's ``DynamicQuantizeLSTM`` (com.microsoft), which tract cannot run. The split
  head's graphs are not quantised (``head = "full"`` only).
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import sha256_file
from .data import load_split
from .preprocess import preprocess_goal, preprocess_lidar

CALIBRATION_FRAMES = 1024
CHECK_FRAMES = 600
SEQ_LEN = 8


def _ort():
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    return lambda p: ort.InferenceSession(str(p), so, providers=["CPUExecutionProvider"])


def frames(split, ix, norm):
    lid = preprocess_lidar(np.asarray(split.lidar_raw[ix]), norm["lidar_mean"], norm["lidar_std"])
    goal = preprocess_goal(np.asarray(split.goal[ix]), norm["goal_mean"], norm["goal_std"])
    return lid, goal


def calibration_feeds(train, norm, seed: int, n: int = CALIBRATION_FRAMES) -> list:
    """``n`` frames drawn without replacement from the *train* split (seeded, in file order),
    as single-frame onnxruntime feeds (batch 1, as the runtime feeds them)."""
    ix = np.sort(np.random.default_rng(seed).choice(train.n, n, replace=False))
    cl, cg = frames(train, ix, norm)
    return [{"lidar": cl[i:i + 1], "goal": cg[i:i + 1]} for i in range(len(cl))]


class _Frames:
    """onnxruntime's calibration reader over (lidar, goal) frames, one at a time (batch 1, as
    the runtime feeds them)."""

    def __init__(self, feeds):
        self.feeds = feeds
        self.i = 0

    def get_next(self):
        if self.i >= len(self.feeds):
            return None
        self.i += 1
        return self.feeds[self.i - 1]


def _static(src: Path, dst: Path, feeds, exclude_prefixes=(), keep=(), percentile=False):
    """Static QDQ int8 of ``src`` into ``dst``: nodes whose name starts with one of
    ``exclude_prefixes`` (unless in ``keep``) stay f32. Activation ranges from min-max over the
    calibration frames, or with ``percentile`` from their 0.001–99.999 percentiles."""
    import onnx
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                          quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(_Frames, CalibrationDataReader):
        pass

    with tempfile.TemporaryDirectory() as tmp:
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(src), str(pre))
        names = [n.name for n in onnx.load(str(pre)).graph.node]
        exclude = [n for n in names if n.startswith(tuple(exclude_prefixes)) and n not in keep]
        method = CalibrationMethod.Percentile if percentile else CalibrationMethod.MinMax
        quantize_static(str(pre), str(dst), Reader(feeds), quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, nodes_to_exclude=exclude,
                        calibrate_method=method)
    return exclude


def _dynamic(src: Path, dst: Path):
    from onnxruntime.quantization import QuantType, quantize_dynamic
    from onnxruntime.quantization.shape_inference import quant_pre_process
    with tempfile.TemporaryDirectory() as tmp:
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(src), str(pre))
        quantize_dynamic(str(pre), str(dst), weight_type=QuantType.QInt8, per_channel=False)


def _median_ms(sess, feed, n=300):
    for _ in range(30):
        sess.run(None, feed)
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        sess.run(None, feed)
        ts.append(time.perf_counter() - t)
    return float(np.median(ts) * 1e3)


def _bound(ref, out, cmd_std):
    """Distance of int8 from f32 commands, in robot units (m/s, rad/s)."""
    d = np.abs(ref - out) * np.asarray(cmd_std, np.float32)
    return {"frames": int(len(d)),
            "v_max": float(d[:, 0].max()), "v_p99": float(np.percentile(d[:, 0], 99)), "v_mean": float(d[:, 0].mean()),
            "w_max": float(d[:, 1].max()), "w_p99": float(np.percentile(d[:, 1], 99)), "w_mean": float(d[:, 1].mean())}


def _entry(meta_entry: dict, path: Path) -> dict:
    e = dict(meta_entry)
    e["file"] = path.name
    e["sha256"] = sha256_file(path)
    return e


def quantize_model(meta_path: Path, data_root: Path, seed: int = 0) -> dict:
    meta_path = Path(meta_path)
    meta = json.loads(meta_path.read_text())
    norm = meta["normalization"]
    here = meta_path.parent
    stem = meta_path.stem
    session = _ort()
    train = load_split(data_root, "train")
    feeds = calibration_feeds(train, norm, seed)
    val = load_split(data_root, "eval1")
    a = min(2000, max(0, val.n - CHECK_FRAMES))
    vl, vg = frames(val, np.arange(a, a + min(CHECK_FRAMES, val.n)), norm)

    def run_frames(sess):
        return np.concatenate([sess.run(None, {"lidar": vl[i:i + 1], "goal": vg[i:i + 1]})[0] for i in range(len(vl))])

    made = {}
    timing = {}
    if meta["kind"] == "cnn":
        src = here / meta["onnx"]["model"]["file"]
        dst = here / f"{stem}_int8.onnx"
        excluded = _static(src, dst, feeds, exclude_prefixes=("/trunk/net/net.0/", "/goal", "/head", "/Concat", "/trunk/Flatten"),
                           keep=("/head/head.1/Gemm",), percentile=True)
        ref, out = run_frames(session(src)), run_frames(session(dst))
        made["model"] = _entry(meta["onnx"]["model"], dst)
        timing["model"] = {"f32_ms": _median_ms(session(src), feeds[0]), "int8_ms": _median_ms(session(dst), feeds[0])}
        how = {"model": {"method": "static QDQ int8, per-channel weights, uint8 activations, percentile calibration "
                                   "(0.001-99.999; min-max moved omega by 0.26 normalised at worst, this 0.21)",
                         "f32_nodes": excluded}}
    else:
        ex_src = here / meta["onnx"]["extractor"]["file"]
        ex_dst = here / f"{stem}_extractor_int8.onnx"
        excluded = _static(ex_src, ex_dst, feeds, exclude_prefixes=("/ex/trunk/net/net.0/", "/ex/goal"))
        hd_src = here / meta["onnx"]["head"]["file"]
        hd_dst = here / f"{stem}_head_int8.onnx"
        _dynamic(hd_src, hd_dst)
        f32_feats, int8_feats = run_frames(session(ex_src)), run_frames(session(ex_dst))
        # Windows as the runtime's ring holds them: the last 8 frames, frame 0 repeated before the start.
        ix = np.maximum(np.arange(len(vl))[:, None] + np.arange(-SEQ_LEN + 1, 1)[None, :], 0)
        h32, h8 = session(hd_src), session(hd_dst)
        ref = np.concatenate([h32.run(None, {"features": f32_feats[w][None]})[0] for w in ix])
        out = np.concatenate([h8.run(None, {"features": int8_feats[w][None]})[0] for w in ix])
        made["extractor"] = _entry(meta["onnx"]["extractor"], ex_dst)
        made["head"] = _entry(meta["onnx"]["head"], hd_dst)
        window = {"features": f32_feats[ix[-1]][None]}
        timing["extractor"] = {"f32_ms": _median_ms(session(ex_src), feeds[0]), "int8_ms": _median_ms(session(ex_dst), feeds[0])}
        timing["head"] = {"f32_ms": _median_ms(h32, window), "int8_ms": _median_ms(h8, window)}
        how = {"extractor": {"method": "static QDQ int8, per-channel weights, uint8 activations, min-max calibration",
                             "f32_nodes": excluded},
               "head": {"method": "dynamic int8 (onnxruntime quantize_dynamic): weights int8 per tensor, activations "
                                  "quantised per run; the LSTM becomes com.microsoft DynamicQuantizeLSTM"}}
    bound = _bound(ref, out, norm["cmd_std"])
    meta.setdefault("variants", {})["int8"] = {
        "onnx": made,
        "backends": ["onnxruntime"],
        "made_by": "python -m e2enav_train.quantize (onnxruntime " + __import__("onnxruntime").__version__ + ")",
        "calibration": {"split": "train", "frames": CALIBRATION_FRAMES, "seed": seed},
        "graphs": how,
        "vs_f32": dict(bound, split="eval1", note="|command int8 − command f32| on consecutive eval1 frames, m/s and rad/s"
                                               + ("; whole path: extractor → window of 8 → head" if meta["kind"] != "cnn" else "")),
        "ort_ms_1thread": timing,
    }
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    return {"model": str(meta_path), "vs_f32": bound, "ort_ms_1thread": timing}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="+", help="model metadata JSON files (their variants.int8 is written)")
    ap.add_argument("--data", required=True, help="dataset root: calibration frames from train, the check on eval1")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    for m in a.models:
        print(json.dumps(quantize_model(Path(m), Path(a.data), a.seed), indent=1))


if __name__ == "__main__":
    main()
