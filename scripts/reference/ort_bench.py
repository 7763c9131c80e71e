#!/usr/bin/env python3
"""Reference timing for host/benches/segment.rs: Python onnxruntime running the same ONNX
model on a batch of 8 random 3x240x320 inputs, default session options (all cores), the
same way criterion does (warm-up, then the mean of repeated runs).

Run after `cargo bench -p trackletmapper --features train --bench segment` wrote the model:
  .venv/bin/python scripts/reference/ort_bench.py target/segment-bench-320x240.onnx
"""
import sys
import time

import numpy as np
import onnxruntime as ort

path = sys.argv[1] if len(sys.argv) > 1 else "target/segment-bench-320x240.onnx"
sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
name = sess.get_inputs()[0].name
x = np.random.default_rng(2).uniform(-2, 2, (8, 3, 240, 320)).astype(np.float32)
for _ in range(3):
    sess.run(None, {name: x})
n = 20
t = time.perf_counter()
for _ in range(n):
    sess.run(None, {name: x})
dt = (time.perf_counter() - t) / n
print(f"python onnxruntime {ort.__version__}: {dt * 1e3:.1f} ms per batch of 8 = {8 / dt:.1f} frames/s")
