#!/usr/bin/env python3
"""Reference fixture for host/tests/mesh_reference.rs: triangulation + Taubin smoothing.

Builds a small map (a grid of cells with holes, a gap, isolated cells and a diagonal curb
with noisy heights), triangulates it with the regular-grid rule of host/src/mesh/
triangulate.rs (independently re-implemented here by scanning every 2x2 block of the
bounding box), then smooths it with trimesh.smoothing.filter_taubin (trimesh 5.2.5,
lamb=0.5, nu=0.53) and writes the cells (shuffled: the Rust side must sort), the expected
vertices and faces, and the smoothed vertices for 10 and 3 iterations as JSON.

Usage: python scripts/reference/taubin_trimesh.py host/tests/fixtures/mesh/taubin_trimesh.json
"""
import json
import sys

import numpy as np
import trimesh
from trimesh.smoothing import filter_taubin

WIDTH, HEIGHT = 24, 18
X0, Y0 = -9, 3  # global cell coordinates of the lower-left cell
FRAME = {"origin_x": 123.4, "origin_y": -56.7, "cell_size": 0.2}
LAMB, NU = 0.5, 0.53


def make_cells(rng):
    observed = rng.random((HEIGHT, WIDTH)) > 0.1  # random holes
    observed[6:9, 10:14] = False  # an unobserved gap
    # Two isolated cells: observed, but every 2x2 block around them has < 3 cells.
    for (r, c) in [(2, 3), (14, 19)]:
        observed[r - 1 : r + 2, c - 1 : c + 2] = False
        observed[r, c] = True
    cells = []
    for r in range(HEIGHT):
        for c in range(WIDTH):
            if not observed[r, c]:
                continue
            x, y = X0 + c, Y0 + r
            # A diagonal curb: sidewalk 0.15 m above the road where c + r > 22.
            h = (0.15 if c + r > 22 else 0.0) + 0.01 * rng.standard_normal()
            p = rng.dirichlet([1.0, 2.0, 1.5, 0.5]).astype(np.float32)
            cells.append((x, y, float(h), [float(v) for v in p]))
    order = rng.permutation(len(cells))
    return [cells[i] for i in order]


def triangulate(cells):
    cells_sorted = sorted(cells, key=lambda c: (c[1], c[0]))
    index = {(c[0], c[1]): (i, c[2]) for i, c in enumerate(cells_sorted)}
    s = FRAME["cell_size"]
    vertices = [
        [FRAME["origin_x"] + (x + 0.5) * s, FRAME["origin_y"] + (y + 0.5) * s, h]
        for (x, y, h, _) in cells_sorted
    ]
    xs = [c[0] for c in cells]
    ys = [c[1] for c in cells]
    faces = []
    for y in range(min(ys) - 1, max(ys) + 1):
        for x in range(min(xs) - 1, max(xs) + 1):
            a, b = index.get((x, y)), index.get((x + 1, y))
            c, d = index.get((x + 1, y + 1)), index.get((x, y + 1))
            present = [v is not None for v in (a, b, c, d)]
            if all(present):
                if abs(a[1] - c[1]) <= abs(b[1] - d[1]):
                    faces += [[a[0], b[0], c[0]], [a[0], c[0], d[0]]]
                else:
                    faces += [[a[0], b[0], d[0]], [b[0], c[0], d[0]]]
            elif sum(present) == 3:
                faces.append([v[0] for v in (a, b, c, d) if v is not None])
    return np.array(vertices, dtype=np.float64), np.array(faces, dtype=np.int64)


def main():
    out = sys.argv[1]
    rng = np.random.default_rng(12)
    cells = make_cells(rng)
    vertices, faces = triangulate(cells)
    used = np.zeros(len(vertices), bool)
    used[faces.ravel()] = True
    isolated = np.flatnonzero(~used)
    # trimesh sizes its Laplacian by the largest face index: the last vertex must be in a face.
    assert used[-1], "last vertex is isolated; trimesh could not smooth this mesh"
    # Counter-clockwise seen from +z.
    p = vertices[faces]
    area = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (
        p[:, 1, 1] - p[:, 0, 1]
    ) * (p[:, 2, 0] - p[:, 0, 0])
    assert (area > 0).all()
    runs = []
    for iterations in (10, 3):
        mesh = trimesh.Trimesh(vertices.copy(), faces.copy(), process=False)
        filter_taubin(mesh, lamb=LAMB, nu=NU, iterations=iterations)
        runs.append({"iterations": iterations, "vertices": mesh.vertices.tolist()})
    doc = {
        "generator": f"scripts/reference/taubin_trimesh.py (trimesh {trimesh.__version__})",
        "frame": FRAME,
        "cells": [[x, y, h, p] for (x, y, h, p) in cells],
        "vertices": vertices.tolist(),
        "faces": faces.tolist(),
        "isolated": isolated.tolist(),
        "lamb": LAMB,
        "nu": NU,
        "taubin": runs,
    }
    with open(out, "w") as f:
        json.dump(doc, f, separators=(",", ":"))
    print(f"{out}: {len(cells)} cells, {len(faces)} faces, {len(isolated)} isolated")


if __name__ == "__main__":
    main()
