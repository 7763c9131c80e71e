#!/usr/bin/env python3
"""Fixture for the Rust-vs-Python ONNX Runtime test (host/tests/segment_ort.rs).

Builds a small segmentation-shaped ONNX model with the onnx helper API (dilated Conv,
BatchNormalization, Relu, GlobalAveragePool + broadcast Add, Concat, bilinear Resize; a
dynamic batch axis, 5 output channels so the test also exercises a class map), runs it with
the Python onnxruntime on a seeded random input, and writes:

  model.onnx   the model
  input.bin    float32 little-endian, shape 2x3x12x16 (NCHW)
  output.bin   float32 little-endian, onnxruntime's output, shape 2x5x12x16
  meta.json    shapes, onnxruntime version
  bad_channels.onnx  a 1-channel-input model the loader must reject with a clear error

Run: .venv/bin/python scripts/reference/ort_segment_fixture.py host/tests/fixtures/segment
"""
import json
import os
import sys

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper


def build(rng):
    def init(name, arr):
        return numpy_helper.from_array(arr.astype(np.float32), name)

    c1, c2, k = 6, 6, 5
    inits = [
        init("w1", rng.normal(0, 0.4, (c1, 3, 3, 3))),
        init("b1", rng.normal(0, 0.1, (c1,))),
        init("g1", rng.uniform(0.5, 1.5, (c1,))),
        init("be1", rng.normal(0, 0.1, (c1,))),
        init("m1", rng.normal(0, 0.1, (c1,))),
        init("v1", rng.uniform(0.5, 1.5, (c1,))),
        init("w2", rng.normal(0, 0.3, (c2, c1, 3, 3))),
        init("wp", rng.normal(0, 0.3, (c2, c1, 1, 1))),
        init("w3", rng.normal(0, 0.3, (k, c1 + c2, 1, 1))),
        init("b3", rng.normal(0, 0.1, (k,))),
    ]
    nodes = [
        helper.make_node("Conv", ["x", "w1", "b1"], ["c1"], strides=[2, 2], pads=[1, 1, 1, 1]),
        helper.make_node("BatchNormalization", ["c1", "g1", "be1", "m1", "v1"], ["n1"], epsilon=1e-5),
        helper.make_node("Relu", ["n1"], ["r1"]),
        helper.make_node("Conv", ["r1", "w2"], ["c2"], dilations=[2, 2], pads=[2, 2, 2, 2]),
        helper.make_node("GlobalAveragePool", ["r1"], ["gp"]),
        helper.make_node("Conv", ["gp", "wp"], ["gpc"]),
        helper.make_node("Add", ["c2", "gpc"], ["a2"]),
        helper.make_node("Relu", ["a2"], ["r2"]),
        helper.make_node("Concat", ["r1", "r2"], ["cat"], axis=1),
        helper.make_node("Conv", ["cat", "w3", "b3"], ["logits_small"]),
        # sizes = [N, K, 12, 16] from the input's batch (dynamic batch).
        helper.make_node("Shape", ["x"], ["xshape"]),
        helper.make_node("Slice", ["xshape", "s0", "s1"], ["nshape"]),
        helper.make_node("Concat", ["nshape", "ktail"], ["sizes"], axis=0),
        helper.make_node("Resize", ["logits_small", "", "", "sizes"], ["logits"],
                         mode="linear", coordinate_transformation_mode="half_pixel"),
    ]
    inits += [
        numpy_helper.from_array(np.array([0], dtype=np.int64), "s0"),
        numpy_helper.from_array(np.array([1], dtype=np.int64), "s1"),
        numpy_helper.from_array(np.array([k, 12, 16], dtype=np.int64), "ktail"),
    ]
    graph = helper.make_graph(
        nodes,
        "tm_fixture",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["batch", 3, 12, 16])],
        [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["batch", k, 12, 16])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "host/tests/fixtures/segment"
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(20221212)
    model = build(rng)
    onnx.save(model, os.path.join(out, "model.onnx"))
    bad = helper.make_model(helper.make_graph(
        [helper.make_node("Relu", ["x"], ["y"])], "bad",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 1, 4, 4])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 1, 4, 4])]),
        opset_imports=[helper.make_opsetid("", 18)])
    bad.ir_version = 8
    onnx.save(bad, os.path.join(out, "bad_channels.onnx"))
    x = rng.normal(0, 1, (2, 3, 12, 16)).astype(np.float32)
    sess = ort.InferenceSession(os.path.join(out, "model.onnx"), providers=["CPUExecutionProvider"])
    (y,) = sess.run(None, {"x": x})
    x.astype("<f4").tofile(os.path.join(out, "input.bin"))
    y.astype("<f4").tofile(os.path.join(out, "output.bin"))
    with open(os.path.join(out, "meta.json"), "w") as f:
        json.dump({"input_shape": list(x.shape), "output_shape": list(y.shape),
                   "onnxruntime": ort.__version__, "onnx": onnx.__version__}, f, indent=2)
    print("wrote", out, "output", y.shape, "onnxruntime", ort.__version__)


if __name__ == "__main__":
    main()
