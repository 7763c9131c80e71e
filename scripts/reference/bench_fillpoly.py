#!/usr/bin/env python3
"""cv2.fillPoly reference timing for the core's annotation benchmark.

Reads the polygons that core/benches/annotate.rs exported (the projected, clipped
footprint quads of one 640 x 480 frame, with their source bits, and the 5 detection boxes)
and times OpenCV doing the same scan conversion into one u8 image:

* per_polygon: one cv2.fillPoly call per polygon (value = its source bit) and one
  filled cv2.rectangle per box, after zeroing the image: the same calls, in the same
  order, as the core's `annotate/raster_only`. (OpenCV sets the value where the core ORs
  bits; setting is no more work.)
* per_source: one cv2.fillPoly call per source with all of its polygons (fewer Python
  calls; OpenCV's multi-polygon fill is not a union where polygons overlap, so this is
  only a lower bound on the Python-call overhead, not a correct annotation).

Vertices are passed in fixed point (shift = 8 fractional bits), the nearest OpenCV gets
to the core's float vertices. Prints one JSON line with median ns per frame.

Usage: bench_fillpoly.py POLYGONS.json [--seconds S]
"""
import argparse
import json
import time

import cv2
import numpy as np

SHIFT = 8


def median_ns(fn, seconds):
    # Calibrate a batch size of ~20 ms, then take the median of batches.
    n = 1
    while True:
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        dt = time.perf_counter_ns() - t0
        if dt > 20e6:
            break
        n *= 2
    samples = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or len(samples) < 5:
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        samples.append((time.perf_counter_ns() - t0) / n)
    return float(np.median(samples)), len(samples) * n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("polygons")
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    data = json.load(open(args.polygons))
    w, h = data["width"], data["height"]
    polys = [(p["bits"], np.round(np.asarray(p["vertices"], np.float64) * (1 << SHIFT))
              .astype(np.int32).reshape(1, -1, 2)) for p in data["polygons"]]
    # Boxes: pixel centres x0 <= x < x1 -> inclusive integer corners for cv2.rectangle.
    boxes = [(int(np.ceil(b[0])), int(np.ceil(b[1])), int(np.ceil(b[2])) - 1, int(np.ceil(b[3])) - 1)
             for b in data["boxes"]]
    img = np.zeros((h, w), np.uint8)
    by_source = {}
    for bits, pts in polys:
        by_source.setdefault(bits, []).append(pts.reshape(-1, 2))

    def per_polygon():
        img.fill(0)
        for bits, pts in polys:
            cv2.fillPoly(img, pts, bits, lineType=cv2.LINE_8, shift=SHIFT)
        for x0, y0, x1, y1 in boxes:
            cv2.rectangle(img, (x0, y0), (x1, y1), 8, thickness=-1)

    def per_source():
        img.fill(0)
        for bits, plist in by_source.items():
            cv2.fillPoly(img, plist, bits, lineType=cv2.LINE_8, shift=SHIFT)
        for x0, y0, x1, y1 in boxes:
            cv2.rectangle(img, (x0, y0), (x1, y1), 8, thickness=-1)

    cv2.setNumThreads(1)
    per_polygon()
    covered = float((img != 0).mean())
    out = {"opencv": cv2.__version__, "polygons": len(polys), "boxes": len(boxes),
           "covered_fraction": round(covered, 4)}
    for name, fn in (("per_polygon", per_polygon), ("per_source", per_source)):
        ns, iters = median_ns(fn, args.seconds)
        out[f"{name}_ns"] = round(ns, 1)
        out[f"{name}_iters"] = iters
    print(json.dumps(out))


if __name__ == "__main__":
    main()
