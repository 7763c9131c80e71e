#!/usr/bin/env python3
"""Random map_server maps with start/goal pairs and their optimal route costs (SciPy Dijkstra).

For host/tests/plan_reference.rs: each map is a PGM + YAML (modes trinary, scale, raw,
negate on and off, one TrackletMapper raw-cost export), read with the nav2 rules of
map_server_fixtures.py, unknown cells -> the unknown cost (200, the default), no
smoothing, then the core's integer cost model (core/src/plan.rs), built as a graph and
solved with ``scipy.sparse.csgraph.dijkstra``:

* a step from cell u into cell v costs L * (base + cost[v]), L = 1000 straight, 1414
  diagonal, base = 30;
* cells of cost >= 253 are impassable (no edge into or out of them);
* a diagonal step needs both orthogonal neighbours it passes passable (no corner cutting).

Run: ``/work/main/.venv/bin/python scripts/reference/plan_dijkstra_scipy.py``
(writes host/tests/fixtures/plan/dijkstra/).
"""

import json
import sys
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

sys.path.insert(0, str(Path(__file__).resolve().parent))
from map_server_fixtures import occupancy_of_image, static_layer_cost, write_pgm, write_yaml  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "host" / "tests" / "fixtures" / "plan" / "dijkstra"
BASE = 30
UNKNOWN_COST = 200
STRAIGHT, DIAGONAL = 1000, 1414


def planner_costs(costs):
    """nav2 costs (255 = no information) -> the planner's costs."""
    c = costs.copy()
    c[c == 255] = UNKNOWN_COST
    return c


def graph(c):
    """Sparse graph of the core's cost model over a (h, w) cost array (row 0 = bottom)."""
    h, w = c.shape
    passable = c < 253
    rows, cols, weights = [], [], []
    for y in range(h):
        for x in range(w):
            if not passable[y, x]:
                continue
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    if dx == 0 and dy == 0:
                        continue
                    nx, ny = x + dx, y + dy
                    if not (0 <= nx < w and 0 <= ny < h) or not passable[ny, nx]:
                        continue
                    diagonal = dx != 0 and dy != 0
                    if diagonal and not (passable[y, nx] and passable[ny, x]):
                        continue
                    length = DIAGONAL if diagonal else STRAIGHT
                    rows.append(y * w + x)
                    cols.append(ny * w + nx)
                    weights.append(float(length * (BASE + int(c[ny, nx]))))
    return coo_matrix((weights, (rows, cols)), shape=(h * w, h * w)).tocsr()


def random_image(rng, h, w, mode, negate):
    """Grey pixels for a map: free background, obstacle blocks, grey and unknown patches."""
    if mode == "raw":
        # Raw pixels are occupancy values: mostly 0..100, some unknown (> 100).
        img = rng.integers(0, 40, size=(h, w))
        for _ in range(rng.integers(3, 8)):
            y, x = rng.integers(0, h), rng.integers(0, w)
            img[y:y + rng.integers(1, 8), x:x + rng.integers(1, 8)] = rng.choice([100, 90, 160, 255])
        return img.astype(np.uint8)
    img = np.full((h, w), 254, dtype=np.int32)
    for _ in range(rng.integers(4, 10)):
        y, x = rng.integers(0, h), rng.integers(0, w)
        img[y:y + rng.integers(1, 9), x:x + rng.integers(1, 9)] = rng.choice([0, 205, rng.integers(60, 230)])
    noise = rng.random((h, w)) < 0.15
    img[noise] = rng.integers(0, 256, size=noise.sum())
    if negate:
        img = 255 - img
    return img.astype(np.uint8)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(2022)
    maps = []
    specs = [(m, n) for m in ("trinary", "scale", "raw") for n in (False, True)] * 2 + [("costs", False)] * 2
    for i, (mode, negate) in enumerate(specs):
        h, w = int(rng.integers(15, 45)), int(rng.integers(15, 55))
        name = f"map{i:02d}_{mode}{'_neg' if negate else ''}"
        resolution = float(rng.choice([0.05, 0.1, 0.2, 0.5]))
        origin = (round(float(rng.uniform(-30, 30)), 2), round(float(rng.uniform(-30, 30)), 2))
        occ_th, free_th = (0.65, 0.196) if i % 2 == 0 else (0.8, 0.3)
        if mode == "costs":
            # A TrackletMapper raw-cost export: pixel = nav2 cost.
            img = rng.choice([0, 5, 10, 150, 200, 252, 253, 254, 255], size=(h, w),
                             p=[0.2, 0.2, 0.1, 0.2, 0.1, 0.05, 0.05, 0.05, 0.05]).astype(np.uint8)
            write_pgm(OUT / f"{name}.pgm", img, comment="TrackletMapper costmap (nav2 costs, mode raw)")
            write_yaml(OUT / f"{name}.yaml", f"{name}.pgm", "raw", False, 0.65, 0.196, resolution, origin)
            costs = img[::-1].copy()
        else:
            img = random_image(rng, h, w, mode, negate)
            if i == 3:
                # A wall across the map: some goals are unreachable.
                img[:, w // 2] = 255 if negate else 0
            write_pgm(OUT / f"{name}.pgm", img)
            write_yaml(OUT / f"{name}.yaml", f"{name}.pgm", mode, negate, occ_th, free_th, resolution, origin)
            rgb = np.repeat(img[:, :, None], 3, axis=2)
            costs = static_layer_cost(occupancy_of_image(rgb, None, mode, negate, occ_th, free_th))
        c = planner_costs(costs)
        g = graph(c)
        free = np.argwhere(c < 253)
        routes = []
        for _ in range(8):
            (sy, sx), (gy, gx) = free[rng.integers(len(free))], free[rng.integers(len(free))]
            # A point inside each cell (not only its centre), in map metres.
            start = [origin[0] + (sx + rng.uniform(0.05, 0.95)) * resolution,
                     origin[1] + (sy + rng.uniform(0.05, 0.95)) * resolution]
            goal = [origin[0] + (gx + rng.uniform(0.05, 0.95)) * resolution,
                    origin[1] + (gy + rng.uniform(0.05, 0.95)) * resolution]
            dist = dijkstra(g, directed=True, indices=int(sy * w + sx))
            d = dist[gy * w + gx]
            routes.append({
                "start": start,
                "goal": goal,
                "start_cell": [int(sx), int(sy)],
                "goal_cell": [int(gx), int(gy)],
                "cost": None if np.isinf(d) else int(round(d)),
            })
        maps.append({
            "yaml": f"{name}.yaml",
            "width": w,
            "height": h,
            "costs": c.flatten().tolist(),
            "routes": routes,
        })
    (OUT / "cases.json").write_text(json.dumps({"base": BASE, "unknown_cost": UNKNOWN_COST, "maps": maps},
                                               separators=(",", ":")) + "\n")
    n = sum(len(m["routes"]) for m in maps)
    unreachable = sum(r["cost"] is None for m in maps for r in m["routes"])
    print(f"{len(maps)} maps, {n} routes ({unreachable} unreachable) -> {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
