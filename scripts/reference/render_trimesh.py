#!/usr/bin/env python3
"""Reference for host/src/reproject/render.rs: exact per-pixel ray casting of a semantic mesh.

For every pixel centre (u, v) (integer coordinates, OpenCV convention) the undistorted ray
is found with cv2.undistortPoints with an iteration criterion (OpenCV k1 k2 p1 p2 k3), started at the near plane
(optical z = near, which is exactly what near-plane clipping renders) and cast into the mesh
with trimesh's ray caster (Embree through `embreex` when installed: both triangle
orientations are hit, like the renderer). The first hit gives the pixel's optical depth and,
from the barycentric coordinates of the hit *in 3-D*, the argmax of the interpolated vertex
class probabilities. No hit: label 255, depth +inf.

    render_trimesh.py fixture OUT_DIR     # writes the committed fixture (host/tests/fixtures/render)

Fixture: scene.json (mesh in world coordinates ~1 km from the origin, camera, poses) and per
pose `pose<i>_labels.u8` (uint8) and `pose<i>_depth.f32` (little-endian float32), row-major
width x height.

Requirements: numpy, opencv-python, trimesh 5.2.5, embreex 4.4.0.post1 (pip install
embreex==4.4.0.post1). Without embreex trimesh falls back to its pure-python intersector,
which needs `rtree` and is far slower.
"""

import json
import os
import sys

import cv2
import numpy as np
import trimesh

NEAR_M = 0.1


def quat_xyzw_to_matrix(q):
    x, y, z, w = q
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat_xyzw(r):
    # Shepperd's method (r is a proper rotation).
    t = np.trace(r)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        w = 0.25 * s
        x = (r[2, 1] - r[1, 2]) / s
        y = (r[0, 2] - r[2, 0]) / s
        z = (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        w = (r[2, 1] - r[1, 2]) / s
        x = 0.25 * s
        y = (r[0, 1] + r[1, 0]) / s
        z = (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        w = (r[0, 2] - r[2, 0]) / s
        x = (r[0, 1] + r[1, 0]) / s
        y = 0.25 * s
        z = (r[1, 2] + r[2, 1]) / s
    else:
        s = np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        w = (r[1, 0] - r[0, 1]) / s
        x = (r[0, 2] + r[2, 0]) / s
        y = (r[1, 2] + r[2, 1]) / s
        z = 0.25 * s
    return [float(x), float(y), float(z), float(w)]


def look_at(position, target):
    """camera_from_world (quaternion xyzw, translation) of a camera at `position` looking at
    `target`, optical frame x right, y down, z forward, world z up."""
    c = np.asarray(position, float)
    f = np.asarray(target, float) - c
    f /= np.linalg.norm(f)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(f, right)
    world_from_camera = np.stack([right, down, f], axis=1)
    camera_from_world = world_from_camera.T
    q = matrix_to_quat_xyzw(camera_from_world)
    # Translation from the stored quaternion's own matrix, so both sides agree exactly.
    r = quat_xyzw_to_matrix(q)
    t = -r @ c
    return {"rotation_xyzw": q, "translation": [float(v) for v in t]}


def pixel_rays(camera, width, height):
    """Undistorted normalised coordinates (x/z, y/z) of every pixel centre, row-major."""
    k = np.array([[camera["fx"], 0, camera["cx"]], [0, camera["fy"], camera["cy"]], [0, 0, 1]])
    d = np.array(camera["distortion"], float)
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    und = cv2.undistortPoints(pts, k, d, R=None, P=None, criteria=crit).reshape(-1, 2)
    return und


def make_intersector(vertices, faces):
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    return mesh, mesh.ray  # embree when embreex is importable


def cast(mesh, intersector, probabilities, rays_xy, pose, near, width, height, centre):
    """Labels (uint8) and optical depth (float32) images. `mesh` vertices are relative to
    `centre` (world); the pose is camera_from_world."""
    r = quat_xyzw_to_matrix(pose["rotation_xyzw"])
    t = np.asarray(pose["translation"], float)
    world_from_camera = r.T
    cam_centre = -r.T @ t - centre
    n = rays_xy.shape[0]
    dirs_cam = np.concatenate([rays_xy, np.ones((n, 1))], axis=1)
    dirs = dirs_cam @ world_from_camera.T
    origins = cam_centre[None, :] + near * dirs
    locations, index_ray, index_tri = intersector.intersects_location(
        origins, dirs, multiple_hits=False
    )
    labels = np.full(n, 255, np.uint8)
    depth = np.full(n, np.inf, np.float32)
    if len(index_ray):
        forward = world_from_camera[:, 2]
        z = (locations - cam_centre[None, :]) @ forward
        tris = mesh.triangles[index_tri]
        bary = trimesh.triangles.points_to_barycentric(tris, locations)
        p = probabilities[mesh.faces[index_tri]]  # (m, 3, K)
        mix = np.einsum("mi,mik->mk", bary, p)
        labels[index_ray] = np.argmax(mix, axis=1).astype(np.uint8)
        depth[index_ray] = z.astype(np.float32)
    return labels.reshape(height, width), depth.reshape(height, width)


def fixture_scene():
    """Hilly ground with four class regions and three gaps, ~1 km from the world origin."""
    rng = np.random.default_rng(12)
    cell, nx, ny = 0.4, 50, 40
    origin = np.array([1234.0, -567.0, 40.0])
    gx, gy = np.meshgrid(np.arange(nx + 1) * cell, np.arange(ny + 1) * cell)
    gx = gx + rng.uniform(-0.06, 0.06, gx.shape)
    gy = gy + rng.uniform(-0.06, 0.06, gy.shape)

    def height(x, y):
        hill = 2.2 * np.exp(-((x - 12.0) ** 2 + (y - 8.0) ** 2) / 6.0)
        waves = 0.35 * np.sin(x / 2.3) * np.cos(y / 3.1)
        curb = 0.15 / (1.0 + np.exp(-(y - 11.0) / 0.08))  # a 15 cm step
        return hill + waves + curb

    gz = height(gx, gy)
    positions = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    # Classes: soft Voronoi regions of seed points, each seed one class.
    seeds = np.array(
        [[2, 3, 0], [9, 2, 1], [16, 4, 2], [4, 12, 3], [11, 13, 0], [18, 10, 1], [7, 7, 2], [14, 8, 3]],
        float,
    )
    d2 = ((positions[:, None, :2] - seeds[None, :, :2]) ** 2).sum(axis=2)
    logits = np.full((len(positions), 4), -1e9)
    for k in range(4):
        logits[:, k] = -d2[:, seeds[:, 2] == k].min(axis=1) / 1.5
    logits -= logits.max(axis=1, keepdims=True)
    prob = np.exp(logits)
    prob /= prob.sum(axis=1, keepdims=True)
    prob = np.round(prob, 6)
    faces = []
    gaps = [(5.0, 4.0, 1.2), (15.5, 12.5, 1.6), (10.0, 15.0, 0.9)]
    for j in range(ny):
        for i in range(nx):
            cx, cy = (i + 0.5) * cell, (j + 0.5) * cell
            if any((cx - a) ** 2 + (cy - b) ** 2 < r * r for a, b, r in gaps):
                continue
            v00 = j * (nx + 1) + i
            v10, v01, v11 = v00 + 1, v00 + nx + 1, v00 + nx + 2
            if (i + j) % 2 == 0:
                faces += [[v00, v10, v11], [v00, v11, v01]]
            else:
                faces += [[v00, v10, v01], [v10, v11, v01]]
    positions = np.round(positions + origin, 6)
    faces = np.array(faces, np.int64)

    camera = {
        "width": 160,
        "height": 120,
        "fx": 110.0,
        "fy": 110.0,
        "cx": 79.5,
        "cy": 59.5,
        "distortion": [-0.1, 0.02, 0.001, -0.0005, 0.0],
        "rate_hz": 5.0,
    }

    def ground(x, y):
        return float(height(x, y) + origin[2])

    o = origin
    poses = [
        # Robot-like: 1.45 m above the ground looking along +x, slightly down; the hill
        # occludes, the mesh ends before the horizon.
        look_at([o[0] + 1.0, o[1] + 8.5, ground(1.0, 8.5) + 1.45], [o[0] + 12.0, o[1] + 7.0, ground(1.0, 8.5) + 0.6]),
        # High oblique overview: every region, gaps, the curb.
        look_at([o[0] - 3.0, o[1] - 3.0, o[2] + 6.0], [o[0] + 10.0, o[1] + 9.0, o[2]]),
        # Low: 8 cm above the ground looking 20 degrees down across several regions; the
        # ground in the bottom rows is nearer than the near plane (clipped, no label).
        look_at([o[0] + 3.0, o[1] + 6.5, ground(3.0, 6.5) + 0.08], [o[0] + 8.0, o[1] + 14.0, ground(3.0, 6.5) + 0.08 - 3.3]),
        # From below: inside the middle gap, under the surface, looking up the slope, so
        # the mesh is seen from its underside.
        look_at([o[0] + 15.5, o[1] + 12.5, ground(15.5, 12.5) - 0.3], [o[0] + 10.0, o[1] + 9.0, ground(15.5, 12.5) + 0.4]),
    ]
    return positions, prob, faces, camera, poses


def write_fixture(out_dir):
    os.makedirs(out_dir, exist_ok=True)
    positions, prob, faces, camera, poses = fixture_scene()
    centre = positions.mean(axis=0)
    mesh, intersector = make_intersector(positions - centre, faces)
    rays = pixel_rays(camera, camera["width"], camera["height"])
    scene = {
        "note": "written by scripts/reference/render_trimesh.py fixture; do not edit",
        "near_m": NEAR_M,
        "camera": camera,
        "poses": poses,
        "positions": positions.tolist(),
        "probabilities": prob.tolist(),
        "faces": faces.tolist(),
    }
    with open(os.path.join(out_dir, "scene.json"), "w") as f:
        json.dump(scene, f, separators=(",", ":"))
    for i, pose in enumerate(poses):
        labels, depth = cast(
            mesh, intersector, prob, rays, pose, NEAR_M, camera["width"], camera["height"], centre
        )
        labels.tofile(os.path.join(out_dir, f"pose{i}_labels.u8"))
        depth.astype("<f4").tofile(os.path.join(out_dir, f"pose{i}_depth.f32"))
        covered = labels != 255
        print(
            f"pose {i}: covered {covered.mean() * 100:.1f} %, classes "
            f"{np.bincount(labels[covered], minlength=4).tolist()}, depth "
            f"{np.nanmin(np.where(covered, depth, np.nan)):.3f}..{np.nanmax(np.where(covered, depth, np.nan)):.3f} m"
        )
    print(f"{len(positions)} vertices, {len(faces)} faces, embree: {trimesh.ray.has_embree}")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "fixture":
        write_fixture(sys.argv[2])
    else:
        print(__doc__)
        sys.exit(2)
