#!/usr/bin/env python3
"""Times the ray-casting reference of the reprojection renderer (host/benches/reproject.rs).

    bench_render_trimesh.py DIR REPEATS

DIR holds what the bench wrote: mesh_positions.f64 (n x 3), mesh_probabilities.f32 (n x 4),
mesh_faces.u32 (m x 3), all little-endian, and scene.json {"near_m", "cameras": [intrinsics],
"poses": [camera_from_world {rotation_xyzw, translation}]}. For every camera and pose it
casts one ray per pixel (render_trimesh.cast: trimesh + Embree when `embreex` is installed,
first hit, barycentric class) REPEATS times and prints per camera

    reference WxH embree <bool> frames <n> mean_fastest_s <t> median_s <t>

(the per-frame time: mean over poses of the fastest repeat, and the median of all runs).
Ray directions are computed once per camera (like the renderer's cached guard); the
timed part is casting, depth and class. It also writes the labels it found for camera 0 as
DIR/ref_<pose>.u8 so the bench can compare them with the renderer.
"""

import json
import os
import sys
import time

import numpy as np
import trimesh

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from render_trimesh import cast, make_intersector, pixel_rays  # noqa: E402


def main():
    d, repeats = sys.argv[1], int(sys.argv[2])
    with open(os.path.join(d, "scene.json")) as f:
        scene = json.load(f)
    positions = np.fromfile(os.path.join(d, "mesh_positions.f64"), "<f8").reshape(-1, 3)
    prob = np.fromfile(os.path.join(d, "mesh_probabilities.f32"), "<f4").reshape(-1, 4)
    faces = np.fromfile(os.path.join(d, "mesh_faces.u32"), "<u4").reshape(-1, 3).astype(np.int64)
    centre = positions.mean(axis=0)
    mesh, intersector = make_intersector(positions - centre, faces)
    prob = prob.astype(np.float64)
    for ci, cam in enumerate(scene["cameras"]):
        w, h = cam["width"], cam["height"]
        rays = pixel_rays(cam, w, h)
        # Warm-up (Embree builds its BVH on the first query).
        cast(mesh, intersector, prob, rays[:16], scene["poses"][0], scene["near_m"], 16, 1, centre)
        fastest, runs = [], []
        for pi, pose in enumerate(scene["poses"]):
            best = float("inf")
            for _ in range(repeats):
                t0 = time.perf_counter()
                labels, _ = cast(mesh, intersector, prob, rays, pose, scene["near_m"], w, h, centre)
                dt = time.perf_counter() - t0
                best = min(best, dt)
                runs.append(dt)
            fastest.append(best)
            if ci == 0:
                labels.tofile(os.path.join(d, f"ref_{pi}.u8"))
        print(
            f"reference {w}x{h} embree {trimesh.ray.has_embree} frames {len(fastest)} "
            f"mean_fastest_s {np.mean(fastest):.6f} median_s {np.median(runs):.6f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
