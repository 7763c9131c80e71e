#!/usr/bin/env python3
"""Builds a small ONNX model with the YOLOv8 / YOLO11 detection I/O signature, for the
detector tests of host/src/detect (issue 15).

Input  `images`  N×3×640×640 float32 (RGB in [0, 1], letterboxed), N dynamic.
Output `output0` N×84×100 float32: per anchor cx, cy, w, h (pixels of the 640×640 input)
and 80 class scores in (0, 1) — the layout of an Ultralytics export (4 + 80 COCO classes).

The network is fixed, not trained: 64×64 average pooling (10×10 anchors), (x − 0.45)·8, a seeded 1×1
convolution to 84 channels, a sigmoid, then per-channel scale + per-anchor offset so that
box centres sit near their anchor cell (± 32 px) and sizes are 20–220 px. Every output
depends on the input pixels, so feeding a wrong letterbox changes the detections. The
file is ~35 kB. Run:
  .venv/bin/python scripts/reference/make_yolo_test_model.py [OUT.onnx]
(default host/tests/fixtures/detect/yolo_test.onnx), and beside it two models of the
wrong layout that the detector must refuse (yolo_bad_transposed.onnx, yolo_bad_rank4.onnx).
"""
import pathlib
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

SIZE = 640
STRIDE = 64
CLASSES = 80
GRID = SIZE // STRIDE
ANCHORS = GRID * GRID


def build() -> onnx.ModelProto:
    rng = np.random.default_rng(15)
    channels = 4 + CLASSES
    weight = rng.normal(0.0, 1.0, (channels, 3, 1, 1)).astype(np.float32)
    bias = rng.normal(-2.0, 0.5, (channels,)).astype(np.float32)
    # Favour the COCO classes the pipeline maps (person, car, motorcycle, bus, truck), so the
    # default class map keeps boxes of both of our classes and NMS has overlaps to resolve.
    bias[4 + np.array([0, 2, 3, 5, 7])] += 1.5
    scale = np.ones((1, channels, 1), np.float32)
    scale[0, 0:2, 0] = 64.0  # centre: anchor centre ± 32 px
    scale[0, 2:4, 0] = 200.0  # size: 20 .. 220 px
    offset = np.zeros((1, channels, ANCHORS), np.float32)
    gy, gx = np.mgrid[0:GRID, 0:GRID]
    offset[0, 0, :] = (gx.flatten() + 0.5) * STRIDE - 32.0
    offset[0, 1, :] = (gy.flatten() + 0.5) * STRIDE - 32.0
    offset[0, 2:4, :] = 20.0
    nodes = [
        helper.make_node("AveragePool", ["images"], ["pooled"], kernel_shape=[STRIDE, STRIDE], strides=[STRIDE, STRIDE]),
        # Stretch the pooled means (≈ 0.2 … 0.7) so that anchors differ clearly.
        helper.make_node("Sub", ["pooled", "centre"], ["centred"]),
        helper.make_node("Mul", ["centred", "gain"], ["stretched"]),
        helper.make_node("Conv", ["stretched", "weight", "bias"], ["mixed"]),
        helper.make_node("Reshape", ["mixed", "shape"], ["flat"]),
        helper.make_node("Sigmoid", ["flat"], ["squashed"]),
        helper.make_node("Mul", ["squashed", "scale"], ["scaled"]),
        helper.make_node("Add", ["scaled", "offset"], ["output0"]),
    ]
    inits = [
        numpy_helper.from_array(np.array(0.45, np.float32), "centre"),
        numpy_helper.from_array(np.array(8.0, np.float32), "gain"),
        numpy_helper.from_array(weight, "weight"),
        numpy_helper.from_array(bias, "bias"),
        numpy_helper.from_array(np.array([0, channels, -1], np.int64), "shape"),
        numpy_helper.from_array(scale, "scale"),
        numpy_helper.from_array(offset, "offset"),
    ]
    graph = helper.make_graph(
        nodes,
        "yolo_io_test",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, ["batch", 3, SIZE, SIZE])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, ["batch", channels, ANCHORS])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="trackletmapper-test")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def build_bad(kind: str) -> onnx.ModelProto:
    """Models the detector must refuse: `transposed` (N×A×(4+C)) and `rank4` (N×84×10×10)."""
    rng = np.random.default_rng(16)
    channels = 4 + CLASSES
    nodes = [
        helper.make_node("AveragePool", ["images"], ["pooled"], kernel_shape=[STRIDE, STRIDE], strides=[STRIDE, STRIDE]),
        helper.make_node("Conv", ["pooled", "weight"], ["mixed" if kind == "transposed" else "output0"]),
    ]
    inits = [numpy_helper.from_array(rng.normal(0, 1, (channels, 3, 1, 1)).astype(np.float32), "weight")]
    out_shape = ["batch", channels, GRID, GRID]
    if kind == "transposed":
        nodes += [helper.make_node("Reshape", ["mixed", "shape"], ["flat"]),
                  helper.make_node("Transpose", ["flat"], ["output0"], perm=[0, 2, 1])]
        inits.append(numpy_helper.from_array(np.array([0, channels, -1], np.int64), "shape"))
        out_shape = ["batch", ANCHORS, channels]
    graph = helper.make_graph(
        nodes, f"yolo_bad_{kind}",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, ["batch", 3, SIZE, SIZE])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, out_shape)], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="trackletmapper-test")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


if __name__ == "__main__":
    out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "host/tests/fixtures/detect/yolo_test.onnx")
    out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(build(), out)
    print(f"wrote {out} ({out.stat().st_size} bytes)")
    for kind in ["transposed", "rank4"]:
        bad = out.with_name(f"yolo_bad_{kind}.onnx")
        onnx.save(build_bad(kind), bad)
        print(f"wrote {bad} ({bad.stat().st_size} bytes)")
