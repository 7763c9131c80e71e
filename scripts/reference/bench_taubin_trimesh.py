#!/usr/bin/env python3
"""Times trimesh.smoothing.filter_taubin on the mesh host/benches/mesh.rs built.

Reads DIR/vertices.f64 (n x 3 float64), DIR/faces.u32 (m x 3 uint32) and DIR/ours.f64
(our smoothed vertices) as raw little-endian arrays. Each run builds a fresh
trimesh.Trimesh(process=False) outside the timer, then times only
filter_taubin(mesh, lamb=0.5, nu=0.53, iterations=ITER), which includes building
trimesh's Laplacian (as our `taubin` includes building its CSR). Prints
  trimesh filter_taubin min_s T median_s T maxdiff D
where maxdiff is max |trimesh - ours| over vertices that are in a face (trimesh pulls
faceless vertices to the origin; ours keep them, see host/src/mesh/smooth.rs).

Usage: python scripts/reference/bench_taubin_trimesh.py DIR RUNS ITER
"""
import sys
import time

import numpy as np
import trimesh
from trimesh.smoothing import filter_taubin


def main():
    d, runs, iterations = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    vertices = np.fromfile(f"{d}/vertices.f64", dtype="<f8").reshape(-1, 3)
    faces = np.fromfile(f"{d}/faces.u32", dtype="<u4").reshape(-1, 3).astype(np.int64)
    ours = np.fromfile(f"{d}/ours.f64", dtype="<f8").reshape(-1, 3)
    used = np.zeros(len(vertices), bool)
    used[faces.ravel()] = True
    times = []
    result = None
    for _ in range(runs):
        mesh = trimesh.Trimesh(vertices.copy(), faces, process=False)
        t0 = time.perf_counter()
        filter_taubin(mesh, lamb=0.5, nu=0.53, iterations=iterations)
        times.append(time.perf_counter() - t0)
        result = mesh.vertices
    times.sort()
    maxdiff = float(np.abs(np.asarray(result) - ours)[used].max())
    print(
        f"trimesh filter_taubin min_s {times[0]:.6e} median_s {times[len(times) // 2]:.6e} "
        f"maxdiff {maxdiff:.3e}"
    )


if __name__ == "__main__":
    import warnings

    warnings.filterwarnings("ignore")  # trimesh's 0/0 for faceless vertices
    main()
