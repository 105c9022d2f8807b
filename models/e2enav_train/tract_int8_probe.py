"""int8 graphs of a CNN-LSTM extractor in the forms tract 0.23 can load, to time them on tract
(issue 15: can the default backend run reduced precision?).

The shipped int8 variant (quantize.py, static QDQ with per-channel weights) fails tract's
analysis. Two causes, both fixed here: onnxruntime's pre-processing leaves a symbolic batch
dimension in the graph's value_info (tract: "Impossible to unify Val(1) with Sym(batch)"), and
onnxruntime writes dense layers as com.microsoft QGemm (and concatenations as QLinearConcat), which
tract does not implement. So the Gemms become MatMul + Add before quantisation, only Conv and
MatMul are quantised, the batch is fixed to 1, and three forms are written:

  <out>/extractor_qdq_per_tensor.onnx       QuantizeLinear/DequantizeLinear pairs, per-tensor weights
  <out>/extractor_qop_per_channel.onnx      QLinearConv + QLinearMatMul, per-channel weights
  <out>/extractor_qop_per_tensor.onnx       QLinearConv + QLinearMatMul, per-tensor weights
  <out>/extractor_matmul_f32.onnx           the f32 graph with the same Gemm -> MatMul + Add rewrite

Then, from the repository root:
  cargo bench --bench tract_nodes -- models/cnn_lstm_extractor.onnx <out>/extractor_*.onnx

Run (in models/): python -m e2enav_train.tract_int8_probe ../models/cnn_lstm.json --data ../data/default --out ../runs/tract_int8
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from .data import load_split
from .quantize import _Frames, calibration_feeds

# Fewer than quantize.py's 1024: these graphs are timed, not shipped.
CALIBRATION_FRAMES = 256


def gemm_to_matmul(model):
    """Every Gemm (alpha = beta = 1, no transA) as MatMul with the weight pre-transposed + Add."""
    from onnx import helper, numpy_helper
    g = model.graph
    inits = {i.name: i for i in g.initializer}
    nodes = []
    for n in g.node:
        if n.op_type != "Gemm":
            nodes.append(n)
            continue
        at = {a.name: helper.get_attribute_value(a) for a in n.attribute}
        if at.get("alpha", 1.0) != 1.0 or at.get("beta", 1.0) != 1.0 or at.get("transA", 0):
            raise ValueError(f"Gemm {n.name}: only alpha = beta = 1 without transA is rewritten")
        w = numpy_helper.to_array(inits[n.input[1]])
        if at.get("transB", 0):
            w = w.T.copy()
        g.initializer.append(numpy_helper.from_array(w.astype(np.float32), n.input[1] + "_mm"))
        mid = n.output[0] + "_mm"
        nodes.append(helper.make_node("MatMul", [n.input[0], n.input[1] + "_mm"], [mid], name=n.name + "_MatMul"))
        nodes.append(helper.make_node("Add", [mid, n.input[2]], [n.output[0]], name=n.name + "_Add"))
    del g.node[:]
    g.node.extend(nodes)
    used = {i for n in g.node for i in n.input}
    keep = [i for i in g.initializer if i.name in used]
    del g.initializer[:]
    g.initializer.extend(keep)
    return model


def static_batch(model):
    """No value_info (tract would unify its symbolic batch with our 1), inputs/outputs of batch 1."""
    del model.graph.value_info[:]
    for v in list(model.graph.input) + list(model.graph.output):
        for d in v.type.tensor_type.shape.dim:
            if d.dim_param:
                d.dim_value = 1
    return model


def main(argv=None):
    import onnx
    from onnxruntime.quantization import CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("meta", help="a CNN-LSTM's metadata JSON (its onnx.extractor is quantised)")
    ap.add_argument("--data", required=True, help="demonstrations (train/): calibration frames")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    meta_path = Path(a.meta)
    meta = json.loads(meta_path.read_text())
    if meta.get("kind") != "cnn_lstm":
        raise SystemExit(f"{meta_path}: field `kind` = {meta.get('kind')!r}, expected \"cnn_lstm\"")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    train = load_split(Path(a.data), "train")
    feeds = calibration_feeds(train, meta["normalization"], a.seed, CALIBRATION_FRAMES)

    class Reader(_Frames, CalibrationDataReader):
        pass

    src = meta_path.parent / meta["onnx"]["extractor"]["file"]
    with tempfile.TemporaryDirectory() as tmp:
        mm = Path(tmp) / "mm.onnx"
        onnx.save(gemm_to_matmul(onnx.load(str(src))), str(mm))
        onnx.save(static_batch(onnx.load(str(mm))), str(out / "extractor_matmul_f32.onnx"))
        pre = Path(tmp) / "pre.onnx"
        # skip_optimization: onnxruntime's optimiser would fuse MatMul + Add back into Gemm
        quant_pre_process(str(mm), str(pre), skip_optimization=True)
        names = [n.name for n in onnx.load(str(pre)).graph.node]
        # as quantize.py: the 1-channel first convolution and the goal's layers stay f32; so does
        # the concatenation (QLinearConcat is not implemented in tract)
        exclude = [n for n in names if n.startswith(("/ex/trunk/net/net.0/", "/ex/goal", "/ex/Concat"))]
        for name, fmt, per_channel in [("qdq_per_tensor", QuantFormat.QDQ, False),
                                       ("qop_per_channel", QuantFormat.QOperator, True),
                                       ("qop_per_tensor", QuantFormat.QOperator, False)]:
            q = Path(tmp) / f"{name}.onnx"
            quantize_static(str(pre), str(q), Reader(list(feeds)), quant_format=fmt, per_channel=per_channel,
                            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, nodes_to_exclude=exclude,
                            calibrate_method=CalibrationMethod.MinMax, op_types_to_quantize=["Conv", "MatMul"])
            dst = out / f"extractor_{name}.onnx"
            onnx.save(static_batch(onnx.load(str(q))), str(dst))
            ops = sorted({n.op_type for n in onnx.load(str(dst)).graph.node})
            print(f"{dst}: {', '.join(ops)}", flush=True)


if __name__ == "__main__":
    main()
