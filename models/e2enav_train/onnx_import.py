"""Rebuild a PyTorch model from an exported ONNX model (+ its metadata JSON).

DAgger fine-tunes from the previous iteration's model. The exported ONNX files are what the
runtime deploys, what is committed and what survives a fresh machine (checkpoints under
``runs/`` do not), so they are the starting point: every weight the deployed policy uses is in
them. The import is checked against the ONNX files with onnxruntime (``check``).

CNN: initializer names are the state-dict names. CNN-LSTM extractor: ``ex.`` + the
``FeatureExtractor`` names. CNN-LSTM head (``DeployHead``): the forward LSTM is an ONNX LSTM
node (W, R, B with ONNX gate order i, o, f, c; PyTorch's is i, f, g, o), the backward direction
is only its input projection ``bw_cell`` (weight_ih_l0_reverse, bias_ih + bias_hh summed) —
the backward *recurrent* weights never reach the deployed output (at the last step the backward
LSTM has seen one frame from a zero state) and so are not in the export. They are set to zero
here: the last step's output is exact, the earlier steps' outputs are not the trained ones, so a
model imported this way is fine-tuned with the deployment loss (``train.py --loss-steps last``).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from .nets import build_model, default_config, random_cnn_inputs

# ONNX LSTM gate blocks (i, o, f, c) -> PyTorch order (i, f, g=c, o)
_ONNX_TO_TORCH_GATES = (0, 2, 3, 1)


def _initializers(path: Path) -> dict[str, np.ndarray]:
    m = onnx.load(str(path))
    return {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}


def _lstm_inputs(path: Path) -> tuple[str, str, str]:
    m = onnx.load(str(path))
    nodes = [n for n in m.graph.node if n.op_type == "LSTM"]
    if len(nodes) != 1:
        raise ValueError(f"{path}: expected one LSTM node, found {len(nodes)}")
    w, r, b = nodes[0].input[1:4]
    return w, r, b


def _regate(x: np.ndarray, h: int) -> np.ndarray:
    blocks = [x[k * h:(k + 1) * h] for k in range(4)]
    return np.concatenate([blocks[k] for k in _ONNX_TO_TORCH_GATES], axis=0)


def load_meta(json_path) -> dict:
    p = Path(json_path)
    meta = json.loads(p.read_text())
    if meta.get("format") != "e2enav-model/1":
        raise ValueError(f"{p}: field 'format' is {meta.get('format')!r}, expected 'e2enav-model/1'")
    return meta


def import_model(json_path) -> tuple[torch.nn.Module, dict, dict]:
    """(model in eval mode, normalisation stats, metadata) from ``cnn.json`` / ``cnn_lstm.json``."""
    jp = Path(json_path)
    meta = load_meta(jp)
    kind = meta["kind"]
    cfg = (meta.get("training") or {}).get("model_config") or default_config(kind)
    model = build_model(cfg)
    sd = model.state_dict()
    new = {}
    if kind == "cnn":
        init = _initializers(jp.parent / meta["onnx"]["model"]["file"])
        for k in sd:
            if k not in init:
                raise ValueError(f"{jp}: the ONNX model has no initializer {k!r}")
            new[k] = torch.from_numpy(init[k].copy())
    elif kind == "cnn_lstm":
        ex = _initializers(jp.parent / meta["onnx"]["extractor"]["file"])
        for k in sd:
            if k.startswith("extractor."):
                name = "ex." + k[len("extractor."):]
                if name not in ex:
                    raise ValueError(f"{jp}: the extractor has no initializer {name!r}")
                new[k] = torch.from_numpy(ex[name].copy())
        hp = jp.parent / meta["onnx"]["head"]["file"]
        hd = _initializers(hp)
        w, r, b = (hd[n] for n in _lstm_inputs(hp))
        h = model.head.hidden
        new["head.lstm.weight_ih_l0"] = torch.from_numpy(_regate(w[0], h))
        new["head.lstm.weight_hh_l0"] = torch.from_numpy(_regate(r[0], h))
        new["head.lstm.bias_ih_l0"] = torch.from_numpy(_regate(b[0, :4 * h], h))
        new["head.lstm.bias_hh_l0"] = torch.from_numpy(_regate(b[0, 4 * h:], h))
        new["head.lstm.weight_ih_l0_reverse"] = torch.from_numpy(hd["bw_cell.weight"].copy())
        new["head.lstm.bias_ih_l0_reverse"] = torch.from_numpy(hd["bw_cell.bias"].copy())
        new["head.lstm.bias_hh_l0_reverse"] = torch.zeros(4 * h)
        new["head.lstm.weight_hh_l0_reverse"] = torch.zeros(4 * h, h)  # not exported: see module doc
        # DeployHead.out drops the Dropout: out.0 / out.2 are head.out.1 / head.out.3; a mixture
        # output (nets.MixtureOut) is exported as it is: out.mlp.1 / out.mlp.3
        pairs = ((("out.mlp.1", "head.out.mlp.1"), ("out.mlp.3", "head.out.mlp.3")) if model.head.modes > 1
                 else (("out.0", "head.out.1"), ("out.2", "head.out.3")))
        for src, dst in pairs:
            for p in ("weight", "bias"):
                if f"{src}.{p}" not in hd:
                    raise ValueError(f"{hp}: no initializer {src}.{p!s} (a head of {model.head.modes} mode(s), "
                                     f"as {jp} says in training.model_config)")
                new[f"{dst}.{p}"] = torch.from_numpy(hd[f"{src}.{p}"].copy())
    else:
        raise ValueError(f"{jp}: field 'kind' is {kind!r}, expected 'cnn' or 'cnn_lstm'")
    missing = set(sd) - set(new)
    if missing:
        raise ValueError(f"{jp}: no weights for {sorted(missing)}")
    model.load_state_dict({k: v.to(sd[k].dtype) for k, v in new.items()})
    model.eval()
    return model, meta["normalization"], meta


def check(json_path, n: int = 16, seed: int = 0) -> float:
    """Max |PyTorch(imported) − onnxruntime(ONNX)| on random normalised inputs (deployment outputs)."""
    import onnxruntime as ort

    from .nets import DeployHead, SEQ_LEN

    jp = Path(json_path)
    model, _, meta = import_model(jp)
    g = torch.Generator().manual_seed(seed)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    if meta["kind"] == "cnn":
        s = ort.InferenceSession(str(jp.parent / meta["onnx"]["model"]["file"]), so, providers=["CPUExecutionProvider"])
        args, feed = random_cnn_inputs(model, n, g)
        ref = s.run(None, feed)[0]
        with torch.no_grad():
            out = model(*args).numpy()
        return float(np.abs(out - ref).max())
    lid, gl = torch.randn(n, 360, generator=g), torch.randn(n, 3, generator=g)
    se = ort.InferenceSession(str(jp.parent / meta["onnx"]["extractor"]["file"]), so, providers=["CPUExecutionProvider"])
    sh = ort.InferenceSession(str(jp.parent / meta["onnx"]["head"]["file"]), so, providers=["CPUExecutionProvider"])
    f_ref = se.run(None, {"lidar": lid.numpy(), "goal": gl.numpy()})[0]
    with torch.no_grad():
        f = model.extractor(lid, gl)
        win = f[: SEQ_LEN].unsqueeze(0)
        full = model.head(win)[:, -1].numpy()  # the bidirectional head's last step
        dep = DeployHead(model.head).eval()(win).numpy()
    c_ref = sh.run(None, {"features": win.numpy()})[0]
    return float(max(np.abs(f.numpy() - f_ref).max(), np.abs(full - c_ref).max(), np.abs(dep - c_ref).max()))


if __name__ == "__main__":
    import sys

    for p in sys.argv[1:] or ["cnn.json", "cnn_lstm.json"]:
        print(f"{p}: imported vs ONNX max abs err {check(p):.2e}")
