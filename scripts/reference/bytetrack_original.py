#!/usr/bin/env python3
"""The ORIGINAL ByteTrack code (ifzhang/ByteTrack, yolox/tracker/*.py, unmodified) run on
a MOT det.txt, per class, writing MOT track rows — the exact-logic reference for our
`track::bytetrack` (fixture `host/tests/fixtures/bytetrack/`).

    git -C BYTETRACK_REPO archive HEAD yolox/tracker | tar -x -C SRC
    python bytetrack_original.py --src SRC --frame-rate 5 det.txt out.txt [--plus-one]

The four files are imported as they are; only their third-party imports are stubbed,
because none of them is installed here (and torch is not needed):
  * `torch`, `torch.nn.functional`: empty modules (used only for a `.cpu()` on 6-column
    YOLOX output; we pass 5 columns `x1, y1, x2, y2, score`).
  * `lap.lapjv(cost, extend_cost=True, cost_limit=L)`: the same extended problem lap solves
    (a pair costs its entry, an unmatched row or column L/2), solved exactly with
    `scipy.optimize.linear_sum_assignment`. Optimal matchings agree with lap's; on exact
    ties the choice may differ (real-valued IoU costs make ties practically absent).
  * `cython_bbox.bbox_overlaps`: continuous IoU, as ours; `--plus-one` gives cython_bbox's
    own `(x2 - x1 + 1)` pixel convention instead, to measure what that legacy changes.
  * `np.float` (removed in NumPy 1.24) is set to `float`.
Per class a fresh `BYTETracker(args, frame_rate)` gets every frame 1..last (empty frames
included) with `img_info = img_size = (1, 1)` (no rescale). Output: `online_targets` with
`tlwh[2] * tlwh[3] > min_box_area` (ByteTrack's demo filter, without its pedestrian-only
`w / h > 1.6` rule), ids renumbered 1, 2, ... in order of first output (frame, class, raw
id) and unique across classes — the same convention as ours. Scores exactly equal to
`track_thresh` are dropped by the original (neither high nor low) and kept as low by ours:
the script warns if the input has any.
"""
import argparse
import sys
import time
import types
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

PLUS_ONE = False


def _lapjv(cost, extend_cost=True, cost_limit=np.inf):
    n, m = cost.shape
    big = np.full((n + m, n + m), 0.0)
    big[:n, :m] = np.where(np.isfinite(cost), cost, cost_limit + 1.0)
    big[:n, m:] = cost_limit / 2.0
    big[n:, :m] = cost_limit / 2.0
    rows, cols = linear_sum_assignment(big)
    x = np.full(n, -1, dtype=int)
    y = np.full(m, -1, dtype=int)
    for r, c in zip(rows, cols):
        if r < n and c < m and cost[r, c] < cost_limit:
            x[r], y[c] = c, r
    return 0.0, x, y


def _bbox_overlaps(a, b):
    e = 1.0 if PLUS_ONE else 0.0
    a = np.asarray(a, dtype=float).reshape(-1, 4)
    b = np.asarray(b, dtype=float).reshape(-1, 4)
    iw = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]) + e
    ih = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]) + e
    inter = np.clip(iw, 0, None) * np.clip(ih, 0, None)
    area_a = np.clip(a[:, 2] - a[:, 0] + e, 0, None) * np.clip(a[:, 3] - a[:, 1] + e, 0, None)
    area_b = np.clip(b[:, 2] - b[:, 0] + e, 0, None) * np.clip(b[:, 3] - b[:, 1] + e, 0, None)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def load_original(src):
    np.float = float
    torch = types.ModuleType("torch")
    torch.nn = types.ModuleType("torch.nn")
    torch.nn.functional = types.ModuleType("torch.nn.functional")
    sys.modules.update({"torch": torch, "torch.nn": torch.nn, "torch.nn.functional": torch.nn.functional})
    lap = types.ModuleType("lap")
    lap.lapjv = _lapjv
    sys.modules["lap"] = lap
    cb = types.ModuleType("cython_bbox")
    cb.bbox_overlaps = _bbox_overlaps
    sys.modules["cython_bbox"] = cb
    # `yolox.tracker` as a bare package around the four files (skips yolox/__init__).
    yolox = types.ModuleType("yolox")
    yolox.__path__ = [str(Path(src) / "yolox")]
    tracker = types.ModuleType("yolox.tracker")
    tracker.__path__ = [str(Path(src) / "yolox" / "tracker")]
    yolox.tracker = tracker
    sys.modules.update({"yolox": yolox, "yolox.tracker": tracker})
    import importlib

    return importlib.import_module("yolox.tracker.byte_tracker")


def main():
    global PLUS_ONE
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", required=True, help="directory holding yolox/tracker/ from ByteTrack")
    ap.add_argument("--frame-rate", type=float, required=True)
    ap.add_argument("--track-thresh", type=float, default=0.5)
    ap.add_argument("--match-thresh", type=float, default=0.8)
    ap.add_argument("--track-buffer", type=int, default=30)
    ap.add_argument("--min-box-area", type=float, default=10.0)
    ap.add_argument("--plus-one", action="store_true")
    ap.add_argument("det")
    ap.add_argument("out")
    a = ap.parse_args()
    PLUS_ONE = a.plus_one
    bt = load_original(a.src)

    dets = np.loadtxt(a.det, delimiter=",", ndmin=2)
    if np.any(dets[:, 6] == a.track_thresh):
        print(f"warning: scores equal to track_thresh {a.track_thresh}: original and ours differ", file=sys.stderr)
    args = types.SimpleNamespace(
        track_thresh=a.track_thresh, match_thresh=a.match_thresh, track_buffer=a.track_buffer, mot20=False
    )
    last = int(dets[:, 0].max())
    rows = []
    t0 = time.perf_counter()
    for cls in sorted(set(dets[:, 7].astype(int))):
        tracker = bt.BYTETracker(args, frame_rate=a.frame_rate)
        mine = dets[dets[:, 7].astype(int) == cls]
        for frame in range(1, last + 1):
            d = mine[mine[:, 0] == frame]
            res = np.c_[d[:, 2], d[:, 3], d[:, 2] + d[:, 4], d[:, 3] + d[:, 5], d[:, 6]].reshape(-1, 5)
            for t in tracker.update(res, (1, 1), (1, 1)):
                tlwh = t.tlwh
                if tlwh[2] * tlwh[3] > a.min_box_area:
                    rows.append((frame, cls, t.track_id, *tlwh, t.score))
    seconds = time.perf_counter() - t0
    rows.sort(key=lambda r: (r[0], r[1], r[2]))
    ids = {}
    out = []
    for frame, cls, raw, l, t, w, h, s in rows:
        i = ids.setdefault((cls, raw), len(ids) + 1)
        out.append((frame, i, l, t, w, h, s, cls))
    out.sort(key=lambda r: (r[0], r[1]))
    Path(a.out).write_text(
        "".join(f"{r[0]},{r[1]},{r[2]:.6f},{r[3]:.6f},{r[4]:.6f},{r[5]:.6f},{r[6]:.4f},{r[7]},-1\n" for r in out)
    )
    print(f"original: {len(dets)} detections, {last} frames, {len(out)} rows, {len(ids)} ids, {seconds * 1e3:.1f} ms")


if __name__ == "__main__":
    sys.exit(main())
