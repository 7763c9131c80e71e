#!/usr/bin/env python3
"""Reference fixture for trackletmapper-core's raster: cv2.fillPoly on random quads.

Random convex, concave and self-intersecting quads, partly outside a 48 x 40 image, twice:
with integer vertices (`shift=0`, how fillPoly is usually called) and with fractional
vertices quantised to 1/16 px (`shift=4`, represented exactly). For each, the mask cv2.fillPoly paints (value 1, LINE_8) is stored
bit-packed (np.packbits, row-major) as hex.

The Rust test (core/tests/fillpoly_opencv.rs) compares every pixel whose centre is at least
1 px from every polygon edge. cv2.fillPoly also paints all pixels touched by the outline,
so boundary pixels differ by convention (the core: pixel centre inside, top-left rule).
With `shift > 0` OpenCV draws that outline between endpoints rounded to whole pixels, so
its painted boundary reaches up to ~1.2 px outside the true edge; those cases are compared
at >= 1.5 px.

Run: .venv/bin/python scripts/reference/fillpoly_opencv.py (writes
core/tests/fixtures/fillpoly_opencv.json; deterministic, seed fixed).
"""
import json
import pathlib

import cv2
import numpy as np

OUT = pathlib.Path(__file__).resolve().parents[2] / "core/tests/fixtures/fillpoly_opencv.json"
W, H = 48, 40
SHIFT = 4
N_PER_KIND = 100
PAD = 48  # > the farthest a vertex can lie outside the image


def cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def segments_intersect(p1, p2, p3, p4):
    d1, d2 = cross(p3, p4, p1), cross(p3, p4, p2)
    d3, d4 = cross(p1, p2, p3), cross(p1, p2, p4)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def classify(q):
    """'convex', 'concave' (simple, one reflex vertex) or 'selfint'."""
    if segments_intersect(q[0], q[1], q[2], q[3]) or segments_intersect(q[1], q[2], q[3], q[0]):
        return "selfint"
    signs = [np.sign(cross(q[i], q[(i + 1) % 4], q[(i + 2) % 4])) for i in range(4)]
    if 0 in signs:
        return "degenerate"
    return "convex" if len(set(signs)) == 1 else "concave"


def quantise(q, shift):
    return np.round(np.asarray(q) * (1 << shift)) / (1 << shift)


def random_quad(rng, kind, shift):
    while True:
        c = rng.uniform([-4, -4], [W + 4, H + 4])
        r = rng.uniform(3, 30)
        if kind == "convex":
            ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
            rad = r * rng.uniform(0.5, 1.0, 4)
        elif kind == "concave":
            ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
            rad = r * rng.uniform(0.7, 1.0, 4)
            rad[rng.integers(4)] *= rng.uniform(0.05, 0.4)  # pull one vertex inwards
        else:
            ang = rng.uniform(0, 2 * np.pi, 4)
            rad = r * rng.uniform(0.4, 1.0, 4)
        q = quantise(np.stack([c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang)], 1), shift)
        if classify(q) == kind:
            return q


def main():
    rng = np.random.default_rng(7)
    cases = []
    for shift in (0, SHIFT):
      for kind in ("convex", "concave", "selfint"):
        for _ in range(N_PER_KIND):
            q = random_quad(rng, kind, shift)
            # Drawn on a canvas padded by PAD on every side, then cropped: cv2.fillPoly
            # clamps scanline spans that lie left of the image to column 0 (it paints
            # x = 0 for rows where the polygon is entirely at x < 0), an artefact of its
            # border handling that is not the polygon.
            big = np.zeros((H + 2 * PAD, W + 2 * PAD), np.uint8)
            pts = np.round((q + PAD) * (1 << shift)).astype(np.int32).reshape(1, -1, 2)
            cv2.fillPoly(big, pts, 1, lineType=cv2.LINE_8, shift=shift)
            mask = big[PAD:PAD + H, PAD:PAD + W]
            cases.append({
                "kind": kind,
                "shift": shift,
                "quad": [float(v) for v in q.ravel()],
                "mask": np.packbits(mask.ravel()).tobytes().hex(),
            })
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"generator": "scripts/reference/fillpoly_opencv.py",
                               "opencv": cv2.__version__, "width": W, "height": H,
                               "cases": cases}, separators=(",", ":")))
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes, {len(cases)} quads)")


if __name__ == "__main__":
    main()
