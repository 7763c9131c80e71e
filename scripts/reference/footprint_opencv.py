#!/usr/bin/env python3
"""End-to-end reference for trackletmapper-core's footprint annotation, the paper's way.

Random ground quads between adjacent poses (supplement B: corners = position +/- half_width
* left), from ego / pedestrian / vehicle tracks, projected with cv2.projectPoints (Eq. 1,
with distortion) and filled with cv2.fillPoly; per-source bits are OR-ed and resolved to
train ids with the priority obstacle > crossing (pedestrian or ego, and vehicle) > road >
pedestrian > unknown, implemented here independently in numpy. Only quads whose four
corners project inside the image are kept (the core's frustum clipping is tested
elsewhere), so both sides rasterize the same four-vertex polygons.

Writes core/tests/fixtures/footprint_opencv.json: camera, camera_from_world (float32
quaternion [w, x, y, z] + translation), the quads (two poses, half-width, bits), the
projected polygons (for the edge-distance mask) and the label image (hex bytes).
Run: .venv/bin/python scripts/reference/footprint_opencv.py (deterministic).
"""
import json
import pathlib

import cv2
import numpy as np

OUT = pathlib.Path(__file__).resolve().parents[2] / "core/tests/fixtures/footprint_opencv.json"
W, H = 160, 120
FX, FY, CX, CY = 120.0, 118.0, 79.5, 59.5
DIST = [-0.1, 0.02, 1e-3, -1e-3, 0.0]
EGO, PED, VEH = 1, 2, 4
SHIFT = 8
N_QUADS = 120


def f32(a):
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def rot_from_quat(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def quat_from_rot(r):
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return np.array([w, x, y, z])


def resolve(flags):
    walk = (flags & (EGO | PED)) != 0
    drive = (flags & VEH) != 0
    out = np.full(flags.shape, 255, np.uint8)
    out[walk] = 2
    out[drive] = 1
    out[walk & drive] = 3
    out[(flags & 8) != 0] = 0
    return out


def main():
    rng = np.random.default_rng(42)
    k = f32([[FX, 0, CX], [0, FY, CY], [0, 0, 1]])
    d = f32(DIST)
    # world_from_camera: 1.3 m up, optical axes (x right, y down, z fwd), pitched 10 deg down.
    r_opt = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], np.float64)
    p = np.radians(10.0)
    r_pitch = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    r_wc = r_pitch @ r_opt
    t_wc = np.array([0.0, 0.0, 1.3])
    q_cw = f32(quat_from_rot(r_wc.T))
    r_cw = rot_from_quat(q_cw)
    t_cw = f32(-r_wc.T @ t_wc)
    rvec, _ = cv2.Rodrigues(r_cw)
    flags = np.zeros((H, W), np.uint8)
    quads, polys = [], []
    while len(quads) < N_QUADS:
        bits = int(rng.choice([EGO, PED, VEH]))
        hw = {EGO: 0.35, PED: 0.25, VEH: 1.0}[bits]
        a = f32([rng.uniform(3, 14), rng.uniform(-4, 4), rng.uniform(-0.05, 0.05), rng.uniform(-np.pi, np.pi)])
        step = rng.uniform(0.3, 2.5)
        b = f32([a[0] + step * np.cos(a[3]), a[1] + step * np.sin(a[3]), a[2] + rng.uniform(-0.05, 0.05),
                 a[3] + rng.uniform(-0.4, 0.4)])
        la = np.array([-np.sin(a[3]), np.cos(a[3]), 0]) * hw
        lb = np.array([-np.sin(b[3]), np.cos(b[3]), 0]) * hw
        corners = np.array([a[:3] - la, b[:3] - lb, b[:3] + lb, a[:3] + la])
        cam = corners @ r_cw.T + t_cw
        if (cam[:, 2] < 1.0).any():
            continue
        uv, _ = cv2.projectPoints(corners.reshape(-1, 1, 3), rvec, t_cw, k, d)
        uv = uv.reshape(-1, 2)
        if (uv < 0).any() or (uv[:, 0] > W - 1).any() or (uv[:, 1] > H - 1).any():
            continue
        mask = np.zeros((H, W), np.uint8)
        cv2.fillPoly(mask, np.round(uv * (1 << SHIFT)).astype(np.int32).reshape(1, -1, 2), 1,
                     lineType=cv2.LINE_8, shift=SHIFT)
        flags[mask != 0] |= bits
        quads.append({"a": a.tolist(), "b": b.tolist(), "half_width": hw, "bits": bits})
        polys.append([round(float(v), 4) for v in uv.ravel()])
    labels = resolve(flags)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({
        "generator": "scripts/reference/footprint_opencv.py", "opencv": cv2.__version__,
        "camera": {"fx": FX, "fy": FY, "cx": CX, "cy": CY, "width": W, "height": H,
                   "distortion": [float(c) for c in d]},
        "camera_from_world": {"quaternion": q_cw.tolist(), "translation": t_cw.tolist()},
        "quads": quads, "projected": polys, "labels": labels.tobytes().hex(),
    }, separators=(",", ":")))
    counts = {int(v): int((labels == v).sum()) for v in np.unique(labels)}
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes, {len(quads)} quads, label counts {counts})")


if __name__ == "__main__":
    main()
