#!/usr/bin/env python3
"""Loads a mesh.ply with trimesh (as a user would) and prints what it found as JSON.

Used by host/tests/mesh_reference.rs to check that our PLY is readable by the Python mesh
ecosystem: counts, the per-vertex `class` histogram and the colours trimesh reports, the
probability columns, and sums of positions and face indices.

Usage: python scripts/reference/ply_check_trimesh.py MESH.ply
"""
import json
import sys

import numpy as np
import trimesh


def main():
    mesh = trimesh.load(sys.argv[1], process=False)
    raw = mesh.metadata["_ply_raw"]["vertex"]["data"]
    classes = np.asarray(raw["class"]).astype(int)
    colours = np.asarray(mesh.visual.vertex_colors)[:, :3].astype(int)
    colour_of_class = {}
    for k, rgb in zip(classes.tolist(), colours.tolist()):
        colour_of_class.setdefault(str(k), set()).add(tuple(rgb))
    probs = np.stack(
        [np.asarray(raw[name], dtype=np.float64) for name in ("p_obstacle", "p_road", "p_pedestrian", "p_crossing")],
        axis=1,
    ) if len(classes) else np.zeros((0, 4))
    out = {
        "type": type(mesh).__name__,
        "vertices": int(len(mesh.vertices)),
        "faces": int(len(mesh.faces)),
        "vertex_dtype": str(np.asarray(mesh.vertices).dtype),
        "class_histogram": {str(k): int((classes == k).sum()) for k in range(4)},
        "colours": {k: sorted(v) for k, v in colour_of_class.items()},
        "argmax_matches_class": bool((probs.argmax(axis=1) == classes).all()),
        "probability_sums": probs.sum(axis=0).tolist(),
        "position_sum": np.asarray(mesh.vertices, dtype=np.float64).sum(axis=0).tolist(),
        "face_index_sum": int(np.asarray(mesh.faces, dtype=np.int64).sum()),
        "first_face": np.asarray(mesh.faces[0]).tolist() if len(mesh.faces) else [],
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
