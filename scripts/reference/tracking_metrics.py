#!/usr/bin/env python3
"""Reference fixture for host/src/track/metrics: CLEAR MOT + IDF1 (py-motmetrics 1.4) and
HOTA (TrackEval 1.3) of tracker output against ground truth.

Cases (all files committed under host/tests/fixtures/tracking/):
  * real data: the MOT15 ground truth and tracker results that ship inside motmetrics
    (motmetrics/data/TUD-Campus, TUD-Stadtmitte), copied verbatim;
  * synthetic: `trackletmapper synth` ground-truth tracks (worlds/small.toml run `train`,
    and worlds/default.toml run `eval`, which has more objects) against a deterministic,
    seeded corruption of them written by this script (fragmented tracks with new ids,
    id swaps between neighbours, dropped boxes and dropped runs, box jitter, false
    positives near and far from objects, duplicate boxes that tie in the matching).

Loading, as the references do it: every file goes through `mm.io.loadtxt(fmt='mot15-2D')`,
which shifts X and Y by -1 (MATLAB convention; IoU is unchanged) and drops ground-truth rows
with confidence < 1 (`min_confidence=1`, as motmetrics' own tests and eval app load gt);
predictions keep every row (the loader's default `min_confidence=-1`). Columns 8+ (MOT15:
world x/y/z, here -1 or metres; ours: class, visibility) are not read: all rows are one
class. The Rust test applies the same two rules.

motmetrics: `compare_to_groundtruth(gt, dt, 'iou', distth=0.5)` and `metrics.create()
.compute(...)`, with the LAP solver pinned to 'scipy' (motmetrics takes the first of lapsolver,
lap, scipy, ... that imports; in the venv that is scipy, pinned so that installing `lap`
later cannot change how ties resolve).
TrackEval: `metrics.HOTA().eval_sequence(data)` on arrays built from the same DataFrames
(per frame, file order; ids relabelled 0..n as TrackEval's dataset classes do; similarity
from `_BaseDataset._calculate_box_ious(..., box_format='xywh')`); figures are the means
over the 19 alphas, as TrackEval's summary prints them.

Run: .venv/bin/python scripts/reference/tracking_metrics.py
     [--small out/small/train/gt/tracks.txt]
     [--default out/default/eval/gt/tracks.txt]
Writes host/tests/fixtures/tracking/{reference.json, synth_*/{gt,pred}.txt, TUD-*/}.
Deterministic (seed fixed); the synthetic gt files are copied in, so later runs can use
the committed copies (pass the committed gt path).
"""
import argparse
import json
import pathlib
import shutil

import motmetrics as mm
import numpy as np
import trackeval
from trackeval.datasets._base_dataset import _BaseDataset

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT = ROOT / "host/tests/fixtures/tracking"
MM_DATA = pathlib.Path(mm.__file__).parent / "data"
# motmetrics 1.4 calls np.asfarray, removed in NumPy 2 (the venv has 2.4): restore it with
# its old meaning (convert to float64) so that motmetrics runs unchanged.
if not hasattr(np, "asfarray"):
    np.asfarray = lambda a, dtype=np.float64: np.asarray(a, dtype=dtype)

SEED = 20221
IOU_THRESHOLD = 0.5

MM_METRICS = [
    "mota", "motp", "idf1", "idp", "idr", "recall", "precision",
    "num_switches", "num_fragmentations", "num_matches", "num_false_positives",
    "num_misses", "num_objects", "num_predictions", "num_unique_objects",
    "mostly_tracked", "partially_tracked", "mostly_lost", "num_frames",
    "idtp", "idfp", "idfn",
]


def load(path, gt):
    return mm.io.loadtxt(str(path), fmt="mot15-2D", min_confidence=1 if gt else -1)


def motmetrics_figures(gt, dt, solver):
    with mm.lap.set_default_solver(solver):
        acc = mm.utils.compare_to_groundtruth(gt, dt, "iou", distth=1.0 - IOU_THRESHOLD)
        mh = mm.metrics.create()
        s = mh.compute(acc, metrics=MM_METRICS, return_dataframe=False)
    return {k: float(v) for k, v in s.items()}


def per_frame(df):
    """Frame id -> (ids, xywh boxes) in DataFrame (file) order."""
    out = {}
    frames = df.index.get_level_values("FrameId").to_numpy()
    ids = df.index.get_level_values("Id").to_numpy()
    boxes = df[["X", "Y", "Width", "Height"]].to_numpy(dtype=float)
    for f in np.unique(frames):
        m = frames == f
        out[int(f)] = (ids[m], boxes[m])
    return out


def trackeval_hota(gt, dt):
    g, t = per_frame(gt), per_frame(dt)
    frames = sorted(set(g) | set(t))
    gt_uid = np.unique(gt.index.get_level_values("Id").to_numpy())
    dt_uid = np.unique(dt.index.get_level_values("Id").to_numpy())
    gmap = {v: i for i, v in enumerate(gt_uid)}
    tmap = {v: i for i, v in enumerate(dt_uid)}
    data = {"gt_ids": [], "tracker_ids": [], "similarity_scores": []}
    empty = (np.zeros(0), np.zeros((0, 4)))
    for f in frames:
        gi, gb = g.get(f, empty)
        ti, tb = t.get(f, empty)
        data["gt_ids"].append(np.array([gmap[v] for v in gi], dtype=int))
        data["tracker_ids"].append(np.array([tmap[v] for v in ti], dtype=int))
        data["similarity_scores"].append(
            _BaseDataset._calculate_box_ious(gb.copy(), tb.copy(), box_format="xywh"))
    data.update(num_timesteps=len(frames), num_gt_ids=len(gt_uid),
                num_tracker_ids=len(dt_uid), num_gt_dets=len(gt), num_tracker_dets=len(dt))
    res = trackeval.metrics.HOTA().eval_sequence(data)
    out = {k: float(np.mean(res[k])) for k in
           ["HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr"]}
    out["HOTA_per_alpha"] = [float(v) for v in res["HOTA"]]
    out["num_gt_ids"] = len(gt_uid)
    out["num_tracker_ids"] = len(dt_uid)
    out["num_gt_dets"] = int(len(gt))
    out["num_tracker_dets"] = int(len(dt))
    return out


def corrupt(gt_rows, rng):
    """A plausible bad tracker's output from ground-truth rows (frame, id, x, y, w, h, ...)."""
    rows = [list(r[:6]) for r in gt_rows]
    ids = sorted({int(r[1]) for r in rows})
    next_id = 1000
    new_id = {}
    # Fragmented tracks: from a random frame on, an object gets a fresh id (1-2 cuts).
    by_id = {i: sorted(int(r[0]) for r in rows if int(r[1]) == i) for i in ids}
    cuts = {}
    for i in ids:
        fr = by_id[i]
        if len(fr) >= 4 and rng.random() < 0.5:
            cuts[i] = sorted(rng.choice(fr[1:], size=min(2, len(fr) - 1), replace=False))
    for r in rows:
        i, f = int(r[1]), int(r[0])
        k = sum(1 for c in cuts.get(i, []) if f >= c)
        if (i, k) not in new_id:
            new_id[(i, k)] = i if k == 0 else (next_id := next_id + 1)
        r[1] = new_id[(i, k)]
    # Id swaps: two ids present in the same frame exchange ids from that frame on.
    frames = sorted({int(r[0]) for r in rows})
    for _ in range(max(1, len(ids) // 4)):
        f0 = int(rng.choice(frames))
        present = sorted({int(r[1]) for r in rows if int(r[0]) == f0})
        if len(present) < 2:
            continue
        a, b = rng.choice(present, size=2, replace=False)
        for r in rows:
            if int(r[0]) >= f0 and r[1] in (a, b):
                r[1] = b if r[1] == a else a
    # Dropped boxes: 10 % at random, plus a run of 3 frames in some tracks.
    keep = []
    run = {}
    for i in sorted({int(r[1]) for r in rows}):
        if rng.random() < 0.3:
            run[i] = int(rng.choice(frames))
    for r in rows:
        f, i = int(r[0]), int(r[1])
        if rng.random() < 0.10 or (i in run and run[i] <= f < run[i] + 3):
            continue
        keep.append(r)
    rows = keep
    # Jitter: position and size noise, 6 % of the box size (some fall below IoU 0.5).
    for r in rows:
        w, h = r[4], r[5]
        r[2] += rng.normal(0, 0.06 * w)
        r[3] += rng.normal(0, 0.06 * h)
        r[4] = max(1.0, w * (1 + rng.normal(0, 0.06)))
        r[5] = max(1.0, h * (1 + rng.normal(0, 0.06)))
    # False positives: shifted copies near objects (IoU ~0.2-0.6), random boxes, and a
    # persistent false track; plus exact duplicates of some boxes under another id (ties).
    n_fp = max(3, len(rows) // 12)
    fp = []
    for _ in range(n_fp):
        src = rows[int(rng.integers(len(rows)))]
        dx = rng.uniform(0.2, 0.6) * src[4] * rng.choice([-1, 1])
        fp.append([src[0], (next_id := next_id + 1), src[2] + dx, src[3], src[4], src[5]])
    for _ in range(n_fp // 2):
        f = int(rng.choice(frames))
        fp.append([f, (next_id := next_id + 1), rng.uniform(0, 600), rng.uniform(0, 300),
                   rng.uniform(10, 60), rng.uniform(20, 120)])
    ghost = (next_id := next_id + 1)
    f0 = int(rng.choice(frames))
    for f in frames:
        if f0 <= f < f0 + 6:
            fp.append([f, ghost, 50.0 + 3 * (f - f0), 60.0, 25.0, 50.0])
    for _ in range(max(1, n_fp // 4)):
        src = rows[int(rng.integers(len(rows)))]
        fp.append([src[0], (next_id := next_id + 1), src[2], src[3], src[4], src[5]])
    rows += fp
    rows.sort(key=lambda r: (int(r[0]), int(r[1])))
    conf = rng.uniform(0.3, 1.0, size=len(rows))
    return [r + [c] for r, c in zip(rows, conf)]


def write_mot(path, rows):
    with open(path, "w") as fh:
        for r in rows:
            fh.write(f"{int(r[0])},{int(r[1])},{r[2]:.2f},{r[3]:.2f},{r[4]:.2f},{r[5]:.2f},"
                     f"{r[6]:.4f},1,1.000\n")


def read_rows(path):
    rows = []
    for line in pathlib.Path(path).read_text().splitlines():
        if line.strip():
            rows.append([float(v) for v in line.split(",")])
    return rows


def case(name, gt_path, pred_path):
    gt, dt = load(gt_path, True), load(pred_path, False)
    return {
        "name": name,
        "gt": str(gt_path.relative_to(OUT)),
        "pred": str(pred_path.relative_to(OUT)),
        "motmetrics": motmetrics_figures(gt, dt, "scipy"),
        "trackeval": trackeval_hota(gt, dt),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--small", default="out/small/train/gt/tracks.txt")
    ap.add_argument("--default", default="out/default/eval/gt/tracks.txt")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    cases = []
    for seq in ["TUD-Campus", "TUD-Stadtmitte"]:
        d = OUT / seq
        d.mkdir(exist_ok=True)
        for f in ["gt.txt", "test.txt"]:
            shutil.copyfile(MM_DATA / seq / f, d / f)
        cases.append(case(seq, d / "gt.txt", d / "test.txt"))
    rng = np.random.default_rng(SEED)
    for name, src in [("synth_small_train", args.small), ("synth_default_eval", args.default)]:
        d = OUT / name
        d.mkdir(exist_ok=True)
        gt_text = pathlib.Path(src).read_text()
        if pathlib.Path(src).resolve() != (d / "gt.txt").resolve():
            (d / "gt.txt").write_text(gt_text)
        write_mot(d / "pred.txt", corrupt(read_rows(d / "gt.txt"), rng))
        cases.append(case(name, d / "gt.txt", d / "pred.txt"))
    meta = {
        "script": "scripts/reference/tracking_metrics.py",
        "motmetrics": mm.__version__,
        "trackeval": getattr(trackeval, "__version__", "1.3"),
        "iou_threshold": IOU_THRESHOLD,
        "seed": SEED,
    }
    (OUT / "reference.json").write_text(json.dumps({"meta": meta, "cases": cases}, indent=1))
    for c in cases:
        m, h = c["motmetrics"], c["trackeval"]
        print(f"{c['name']}: MOTA {m['mota']:.4f} MOTP {m['motp']:.4f} IDF1 {m['idf1']:.4f} "
              f"IDSW {m['num_switches']:.0f} FRAG {m['num_fragmentations']:.0f} "
              f"HOTA {h['HOTA']:.4f} DetA {h['DetA']:.4f} AssA {h['AssA']:.4f} "
              f"LocA {h['LocA']:.4f}  gt {m['num_objects']:.0f} pred {m['num_predictions']:.0f}")

if __name__ == "__main__":
    main()
