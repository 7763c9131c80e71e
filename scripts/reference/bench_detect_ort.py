#!/usr/bin/env python3
"""Reference timing for host/benches/detect.rs: Python onnxruntime + the NumPy reference
post-processing on the test detector (host/tests/fixtures/detect/yolo_test.onnx), 640×640
RGB8 frames, batches of 8, default session options (all cores): letterbox (identity at
640×640, then /255 and NCHW), session.run, decode + NMS per frame. Prints frames/s for the
full frame path and for session.run alone. The bench runs this itself at its end; by hand:
  .venv/bin/python scripts/reference/bench_detect_ort.py
"""
import pathlib
import sys
import time

import numpy as np
import onnxruntime as ort

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from yolo_postprocess_numpy import COCO_TO_MOT, letterbox, postprocess  # noqa: E402

model = sys.argv[1] if len(sys.argv) > 1 else "host/tests/fixtures/detect/yolo_test.onnx"
sess = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
frames = [np.random.default_rng(i).integers(0, 256, (640, 640, 3), dtype=np.uint8) for i in range(8)]


def full():
    boxes = [letterbox(f) for f in frames]
    x = np.concatenate([(b[0].astype(np.float32) / 255.0).transpose(2, 0, 1)[None] for b in boxes])
    out = sess.run(None, {"images": x})[0]
    return [postprocess(out[k], 0.25, 0.45, COCO_TO_MOT, 300, b[1], b[2], b[3], 640, 640) for k, b in enumerate(boxes)]


x = np.concatenate([(f.astype(np.float32) / 255.0).transpose(2, 0, 1)[None] for f in frames])
for name, fn in [("letterbox+run+nms", full), ("run", lambda: sess.run(None, {"images": x}))]:
    for _ in range(3):
        fn()
    n = 20
    t = time.perf_counter()
    for _ in range(n):
        fn()
    dt = (time.perf_counter() - t) / n
    print(f"python onnxruntime {ort.__version__} {name}: {dt * 1e3:.2f} ms per batch of 8 = {8 / dt:.1f} frames/s")
