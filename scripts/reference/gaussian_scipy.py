#!/usr/bin/env python3
"""Reference for core::costmap smoothing: scipy.ndimage.gaussian_filter.

Writes core/tests/fixtures/gaussian_scipy.json: random u8 cost fields (class-like blobs,
lethal cells, noise) and scipy's float64 output of

    scipy.ndimage.gaussian_filter(field.astype(np.float64), sigma, mode="reflect", truncate=t)

The Rust test (core/tests/map_smoothing.rs) checks that the core's integer blur is within
1 cost unit of it on every cell, and that smoothing = blur, restore cells >= 253, clamp
the rest to <= 252.

Run: .venv/bin/python scripts/reference/gaussian_scipy.py
"""
import json
import pathlib

import numpy as np
import scipy
import scipy.ndimage as ndi

OUT = pathlib.Path(__file__).resolve().parents[2] / "core/tests/fixtures/gaussian_scipy.json"


def field(rng, h, w, kind):
    if kind == "noise":
        return rng.integers(0, 256, size=(h, w)).astype(np.uint8)
    # class-like blobs: nearest of a few random seeds, each with a class cost, + lethal specks
    costs = np.array([254, 150, 5, 10, 200], dtype=np.uint8)
    n = max(3, (h * w) // 150)
    sy, sx = rng.integers(0, h, n), rng.integers(0, w, n)
    cls = rng.integers(0, len(costs), n)
    yy, xx = np.mgrid[0:h, 0:w]
    d = (yy[..., None] - sy) ** 2 + (xx[..., None] - sx) ** 2
    f = costs[cls[np.argmin(d, axis=-1)]].copy()
    specks = rng.random((h, w)) < 0.02
    f[specks] = 254
    return f


def main():
    rng = np.random.default_rng(20221212)
    cases = []
    specs = [
        (30, 40, 2.0, 4.0, "blobs"),
        (57, 33, 1.0, 4.0, "blobs"),
        (64, 64, 1.5, 3.0, "noise"),
        (48, 50, 0.8, 4.0, "noise"),
        (20, 31, 1.9, 4.0, "blobs"),
        (3, 5, 2.0, 4.0, "noise"),  # kernel wider than the map: repeated reflection
        (20, 1, 0.7, 4.0, "noise"),
        (16, 16, 0.0, 4.0, "noise"),  # identity
    ]
    for h, w, sigma, truncate, kind in specs:
        f = field(rng, h, w, kind)
        out = ndi.gaussian_filter(f.astype(np.float64), sigma, mode="reflect", truncate=truncate)
        cases.append(
            {
                "width": w,
                "height": h,
                "sigma": sigma,
                "truncate": truncate,
                "mode": "reflect",
                "input": f.flatten().tolist(),
                "scipy": [round(float(v), 5) for v in out.flatten()],
            }
        )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    doc = {"generator": "scripts/reference/gaussian_scipy.py", "scipy": scipy.__version__, "cases": cases}
    OUT.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes, {len(cases)} cases)")


if __name__ == "__main__":
    main()
