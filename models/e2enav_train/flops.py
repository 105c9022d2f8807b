"""Count the floating-point work of the shipped ONNX graphs (1 FMA = 2 FLOP).

Counts Conv, Gemm, MatMul and LSTM from the graph with ONNX shape inference; element-wise
ops, pooling and activations are left out (they are < 1 % here). Writes models/flops.json,
which `cargo bench --bench vs_onnxruntime` reads to report GFLOP/s against the machine's peak.

    python -m e2enav_train.flops            # from models/
"""
import json
import math
import sys
from pathlib import Path

import onnx
from onnx import numpy_helper, shape_inference


def _shapes(model):
    for vi in list(model.graph.input):
        for d in vi.type.tensor_type.shape.dim:
            if not d.dim_value:
                d.dim_value = 1
    inferred = shape_inference.infer_shapes(model)
    g = inferred.graph
    shapes = {}
    for vi in list(g.value_info) + list(g.input) + list(g.output):
        # Symbolic dimensions (the batch) count as 1: the runtime runs batch 1.
        dims = [d.dim_value or 1 for d in vi.type.tensor_type.shape.dim]
        shapes[vi.name] = dims
    for init in g.initializer:
        shapes[init.name] = list(init.dims)
    return shapes


def count(path: Path) -> dict:
    model = onnx.load(str(path))
    shapes = _shapes(model)
    by_op = {}
    for n in model.graph.node:
        f = 0
        if n.op_type == "Conv":
            w = shapes[n.input[1]]  # [Cout, Cin/groups, k...]
            out = shapes[n.output[0]]
            f = 2 * math.prod(out) * math.prod(w[1:])
        elif n.op_type == "Gemm":
            a, b = shapes[n.input[0]], shapes[n.input[1]]
            trans_b = next((att.i for att in n.attribute if att.name == "transB"), 0)
            k = a[-1]
            nn = b[0] if trans_b else b[1]
            f = 2 * a[0] * k * nn
        elif n.op_type == "MatMul":
            a, b = shapes[n.input[0]], shapes[n.input[1]]
            f = 2 * math.prod(a) * b[-1]
        elif n.op_type == "LSTM":
            x = shapes[n.input[0]]  # [seq, batch, input]
            w = shapes[n.input[1]]  # [dirs, 4H, input]
            dirs, four_h, inp = w
            hidden = four_h // 4
            f = 2 * dirs * x[0] * x[1] * four_h * (inp + hidden)
        if f:
            by_op[n.op_type] = by_op.get(n.op_type, 0) + f
    params = sum(math.prod(i.dims) for i in model.graph.initializer)
    return {"flops": sum(by_op.values()), "by_op": by_op, "params": params, "weight_bytes": 4 * params}


def main() -> int:
    root = Path(__file__).resolve().parents[1]
    out = {}
    # The shipped pair and the CNN-LSTM shipped beside it (iteration 4: the model with an int8 variant,
    # which the bench's f32-vs-int8 table runs).
    for name in ["cnn.onnx", "cnn_lstm_extractor.onnx", "cnn_lstm_head.onnx", "cnn_lstm_head_project.onnx",
                 "cnn_lstm_head_recurrent.onnx", "cnn_lstm_dagger4_extractor.onnx", "cnn_lstm_dagger4_head.onnx"]:
        out[name] = count(root / name)
        print(f"{name}: {out[name]['flops'] / 1e6:.1f} MFLOP, {out[name]['params']:,} parameters ({out[name]['weight_bytes'] / 2**20:.1f} MiB)")
    (root / "flops.json").write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
