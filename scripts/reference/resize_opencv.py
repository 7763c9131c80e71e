#!/usr/bin/env python3
"""Fixture for host/src/segment/mod.rs `resize_bilinear`: cv2.resize(INTER_LINEAR) of a
seeded random RGB8 image and of a float32 4-channel "probability" image, down and up.
Writes host/tests/fixtures/segment/resize_opencv.json. Run:
  .venv/bin/python scripts/reference/resize_opencv.py
"""
import json
import pathlib

import cv2
import numpy as np

rng = np.random.default_rng(42)
src = rng.integers(0, 256, (23, 37, 3), dtype=np.uint8)
probs = rng.random((9, 13, 4), dtype=np.float32)
cases = []
for dw, dh in [(16, 12), (64, 48), (37, 23)]:
    cases.append(
        {
            "size": [dw, dh],
            "rgb": cv2.resize(src, (dw, dh), interpolation=cv2.INTER_LINEAR).flatten().tolist(),
        }
    )
prob_cases = []
for dw, dh in [(40, 30), (5, 4)]:
    out = cv2.resize(probs, (dw, dh), interpolation=cv2.INTER_LINEAR)
    prob_cases.append({"size": [dw, dh], "probs": [round(float(v), 7) for v in out.flatten()]})
fixture = {
    "opencv": cv2.__version__,
    "rgb_size": [37, 23],
    "rgb": src.flatten().tolist(),
    "probs_size": [13, 9],
    "probs": [round(float(v), 7) for v in probs.flatten()],
    "rgb_cases": cases,
    "probs_cases": prob_cases,
}
out = pathlib.Path(__file__).resolve().parents[2] / "host/tests/fixtures/segment/resize_opencv.json"
out.write_text(json.dumps(fixture))
print(f"wrote {out} ({out.stat().st_size} bytes)")
