#!/usr/bin/env python3
"""Reference fixture for trackletmapper-core's camera: cv2.projectPoints on random points.

For several intrinsics sets, each with and without OpenCV radial-tangential distortion
(k1 k2 p1 p2 k3), draws 1,000 random points in front of the camera whose projections fall
on (or just beyond) the image, expresses them in a world frame through two random
transforms (camera_from_base, base_from_world: the paper's Eq. 1 chain, as float32
quaternions + translations) and records what cv2.projectPoints returns for the composed
transform (composed in float64). Every input is rounded to float32 first, so the Rust side
(f32 inputs; rigid transforms applied in f64, the camera model in f32) sees exactly the
values OpenCV saw.

Run: .venv/bin/python scripts/reference/camera_opencv.py  (writes
core/tests/fixtures/camera_opencv.json; deterministic, seed fixed).
"""
import json
import pathlib

import cv2
import numpy as np

OUT = pathlib.Path(__file__).resolve().parents[2] / "core/tests/fixtures/camera_opencv.json"
N_POINTS = 1000

INTRINSICS = [
    # name, fx, fy, cx, cy, width, height, distortion [k1 k2 p1 p2 k3]
    ("kitti_like", 721.5377, 721.5377, 609.5593, 172.854, 1242, 375,
     [-0.3691481, 0.1968681, 1.353473e-3, 5.677587e-4, -6.770705e-2]),
    ("vga", 525.0, 523.5, 319.5, 239.5, 640, 480, [0.12, -0.25, 1.2e-3, -8e-4, 0.09]),
    ("bumblebee_like", 812.3, 809.8, 517.2, 381.9, 1024, 768, [-0.33, 0.13, -7e-4, 4e-4, -0.025]),
    ("wide", 280.0, 280.0, 330.0, 250.0, 640, 480, [-0.28, 0.07, 2e-4, 1e-4, -0.008]),
]


def f32(a):
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def random_quaternion(rng):
    """A random unit quaternion [w, x, y, z], rounded to float32."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return f32(q)


def rotation_from_quaternion(q):
    # Normalised in f64, as the Rust side does before rotating (see camera::transform_point).
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def main():
    rng = np.random.default_rng(20261212)
    sets = []
    for name, fx, fy, cx, cy, w, h, dist in INTRINSICS:
        k = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
        k = f32(k)
        q_cb = random_quaternion(rng)
        t_cb = f32(rng.uniform(-1, 1, 3))
        q_bw = random_quaternion(rng)
        t_bw = f32(rng.uniform(-20, 20, 3))
        r_cb = rotation_from_quaternion(q_cb)
        r_bw = rotation_from_quaternion(q_bw)
        r_cw = r_cb @ r_bw
        t_cw = r_cb @ t_bw + t_cb
        rvec, _ = cv2.Rodrigues(r_cw)
        for distorted in (False, True):
            d = f32(dist) if distorted else np.zeros(5)
            # Normalised bounds the image sees (undistorted), plus 5 % margin.
            border = np.array([[u, v] for u in np.linspace(-0.5, w - 0.5, 17)
                               for v in (-0.5, h - 0.5)] +
                              [[u, v] for v in np.linspace(-0.5, h - 0.5, 17)
                               for u in (-0.5, w - 0.5)], dtype=np.float64)
            und = cv2.undistortPoints(border.reshape(-1, 1, 2), k, d,
                                      criteria=(cv2.TERM_CRITERIA_COUNT, 100, 0)).reshape(-1, 2)
            lo, hi = und.min(0), und.max(0)
            span = hi - lo
            xn = rng.uniform(lo[0] - 0.05 * span[0], hi[0] + 0.05 * span[0], N_POINTS)
            yn = rng.uniform(lo[1] - 0.05 * span[1], hi[1] + 0.05 * span[1], N_POINTS)
            z = rng.uniform(0.3, 60.0, N_POINTS)
            p_cam = np.stack([xn * z, yn * z, z], 1)
            p_world = f32((p_cam - t_cw) @ r_cw)  # r_cw^T (p - t)
            uv, _ = cv2.projectPoints(p_world.reshape(-1, 1, 3), rvec, t_cw, k, d)
            uv = uv.reshape(-1, 2)
            sets.append({
                "name": f"{name}_{'dist' if distorted else 'nodist'}",
                "fx": fx, "fy": fy, "cx": cx, "cy": cy, "width": w, "height": h,
                "distortion": [float(c) for c in d],
                # quaternion [w, x, y, z] and translation, float32 values
                "camera_from_base": {"quaternion": q_cb.tolist(), "translation": t_cb.tolist()},
                "base_from_world": {"quaternion": q_bw.tolist(), "translation": t_bw.tolist()},
                # flat [x, y, z, ...] (float32 values) and [u, v, ...]
                "points_in_world": [float(f"{c:.9g}") for c in p_world.ravel()],
                "pixels": [round(float(c), 6) for c in uv.ravel()],
            })
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"generator": "scripts/reference/camera_opencv.py",
                               "opencv": cv2.__version__, "sets": sets}, separators=(",", ":")))
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes, {len(sets)} sets x {N_POINTS} points)")


if __name__ == "__main__":
    main()
