#!/usr/bin/env python3
"""Reference ByteTrack from PyPI (Roboflow `trackers` 2.6, `ByteTrackTracker`) on a
recording's `detections/det.txt`, and MOTA / IDF1 (py-motmetrics 1.4) of any MOT track
files against the recording's `gt/tracks.txt`.

    python bytetrack_reference.py REC --out ref_tracks.txt [--repeats 5]
    python bytetrack_reference.py REC --eval ours=ours.txt ref=ref_tracks.txt

Parameters mapped from ByteTrack's MOT17 defaults (what our `ByteTrackConfig::default()`
holds) onto `ByteTrackTracker`'s:
  track_thresh 0.5            -> high_conf_det_threshold 0.5 (trackers: score >= 0.5 is high)
  low_thresh 0.1              -> detections with score <= 0.1 are not fed at all
  new_track_thresh 0.6        -> track_activation_threshold 0.6
  match_thresh 0.8 (cost)     -> minimum_iou_threshold 0.2 (= 1 - 0.8; trackers does not fuse
                                 IoU with the score, and uses one threshold for both stages)
  track_buffer 30 @ frame_rate-> lost_track_buffer 30, frame_rate = camera rate_hz
  unconfirmed -> activated    -> minimum_consecutive_frames 2 (ByteTrack confirms a birth on
                                 its second matched frame)
The `trackers` tracker is not a line-by-line port of the original: its Kalman filter is
on (x1, y1, x2, y2) with SORT's noise scaled, it reports the *detection* box (not the
filtered one), and it has no separate unconfirmed-track stage. Output rows are those with
tracker_id != -1; ids are renumbered 1, 2, ... in order of first output, unique across
classes.

Evaluation: per class (1 pedestrian, 3 car) with `mm.utils.compare_to_groundtruth(gt, ts,
'iou', distth=0.5)`, and overall with the same IoU distance but cross-class pairs
forbidden (NaN), accumulated over all frames.
"""
import argparse
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

if not hasattr(np, "asfarray"):
    # py-motmetrics 1.4 calls np.asfarray, which NumPy 2 removed.
    np.asfarray = lambda a, dtype=float: np.asarray(a, dtype=dtype)

TRACK_THRESH = 0.5
LOW_THRESH = 0.1
NEW_TRACK_THRESH = 0.6
MATCH_THRESH = 0.8
TRACK_BUFFER = 30
MIN_BOX_AREA = 10.0


def read_mot(path):
    rows = np.loadtxt(path, delimiter=",", ndmin=2)
    return rows[:, :9] if rows.size else np.zeros((0, 9))


def camera_rate(rec):
    with open(Path(rec) / "calibration.toml", "rb") as f:
        return float(tomllib.load(f)["camera"]["rate_hz"])


# `ByteTrackTracker` keyword arguments (besides frame_rate): "mapped" = our published
# ByteTrack defaults mapped as in the module docstring (what --out uses unless --settings),
# "own defaults" = the tracker's own constructor defaults (activation 0.7, IoU 0.1, high
# 0.6, buffer 30, 2 consecutive frames), "as ours (camera)" = the thresholds of
# `ByteTrackConfig::for_camera` mapped the same way.
REFERENCE_SETTINGS = {
    "mapped": dict(
        lost_track_buffer=TRACK_BUFFER,
        track_activation_threshold=NEW_TRACK_THRESH,
        minimum_consecutive_frames=2,
        minimum_iou_threshold=1.0 - MATCH_THRESH,
        high_conf_det_threshold=TRACK_THRESH,
    ),
    "own defaults": dict(),
    "as ours (camera)": dict(
        lost_track_buffer=TRACK_BUFFER,
        track_activation_threshold=NEW_TRACK_THRESH,
        minimum_consecutive_frames=2,
        minimum_iou_threshold=0.1,  # for_camera: match_thresh 0.9, no score fusion
        high_conf_det_threshold=TRACK_THRESH,
    ),
}


def run_reference(dets, frame_rate, settings=None, birth_frame=False):
    """Returns (MOT rows, seconds spent inside the trackers' update calls).

    `birth_frame`: also output each confirmed track's spawning detection in its birth
    frame (the tracker returns it with tracker_id -1), as our `output_birth_frame`; the
    tracklets are found after each update (outside the timed call)."""
    import supervision as sv
    from trackers import ByteTrackTracker

    if settings is None:
        settings = REFERENCE_SETTINGS["mapped"]

    last_frame = int(dets[:, 0].max()) if len(dets) else 0
    rows = []  # (frame, class, raw id, l, t, w, h, score)
    seconds = 0.0
    for cls in sorted(set(dets[:, 7].astype(int))):
        tracker = ByteTrackTracker(frame_rate=frame_rate, **settings)
        mine = dets[(dets[:, 7].astype(int) == cls) & (dets[:, 6] > LOW_THRESH)]
        by_frame = {f: mine[mine[:, 0] == f] for f in np.unique(mine[:, 0]).astype(int)}
        for frame in range(1, last_frame + 1):
            d = by_frame.get(frame, np.zeros((0, 9)))
            xyxy = np.c_[d[:, 2], d[:, 3], d[:, 2] + d[:, 4], d[:, 3] + d[:, 5]]
            t0 = time.perf_counter()
            out = tracker.update(sv.Detections(xyxy=xyxy.reshape(-1, 4), confidence=d[:, 6]))
            seconds += time.perf_counter() - t0
            if birth_frame:
                for t in tracker.tracks:
                    if not hasattr(t, "_birth"):
                        # Spawned this frame from one of this frame's detections.
                        box = t.get_state_bbox()
                        k = int(np.argmin(np.abs(xyxy - box).sum(axis=1)))
                        t._birth = (frame, xyxy[k], float(d[k, 6]), False)
                    b_frame, b_box, b_conf, done = t._birth
                    if t.tracker_id >= 0 and not done and b_frame < frame:
                        w, h = b_box[2] - b_box[0], b_box[3] - b_box[1]
                        if w * h > MIN_BOX_AREA:
                            rows.append((b_frame, cls, int(t.tracker_id), b_box[0], b_box[1], w, h, b_conf))
                        t._birth = (b_frame, b_box, b_conf, True)
            for box, conf, tid in zip(out.xyxy, out.confidence, out.tracker_id):
                if tid < 0:
                    continue
                w, h = box[2] - box[0], box[3] - box[1]
                if w * h > MIN_BOX_AREA:
                    rows.append((frame, cls, int(tid), box[0], box[1], w, h, float(conf)))
    rows.sort(key=lambda r: (r[0], r[1], r[2]))
    new_id = {}
    mot = []
    for frame, cls, tid, l, t, w, h, conf in rows:
        i = new_id.setdefault((cls, tid), len(new_id) + 1)
        mot.append((frame, i, l, t, w, h, conf, cls, -1))
    mot.sort(key=lambda r: (r[0], r[1]))
    return mot, seconds, last_frame


def interpolate(mot, max_gap):
    """ByteTrack's `tools/interpolation.py` post-process on MOT rows: per id, gaps of at
    most `max_gap` frames filled linearly in pixels (score 0). Lets the reference be
    compared with our offline `interpolate_gaps` on equal terms."""
    rows = np.asarray(mot, dtype=float).reshape(-1, 9)
    out = [rows]
    for tid in np.unique(rows[:, 1]):
        t = rows[rows[:, 1] == tid]
        t = t[np.argsort(t[:, 0])]
        for a, b in zip(t[:-1], t[1:]):
            gap = int(b[0] - a[0]) - 1
            if 0 < gap <= max_gap:
                for k in range(1, gap + 1):
                    tau = k / (gap + 1)
                    r = a.copy()
                    r[0] = a[0] + k
                    r[2:6] = (1 - tau) * a[2:6] + tau * b[2:6]
                    r[6] = 0.0
                    out.append(r[None, :])
    rows = np.concatenate(out)
    return rows[np.lexsort((rows[:, 1], rows[:, 0]))]


def mot_frame(rows):
    import pandas as pd

    df = pd.DataFrame(
        rows[:, :9],
        columns=["FrameId", "Id", "X", "Y", "Width", "Height", "Confidence", "ClassId", "Visibility"],
    )
    df["FrameId"] = df["FrameId"].astype(int)
    df["Id"] = df["Id"].astype(int)
    return df.set_index(["FrameId", "Id"])


def evaluate(gt_rows, ts_rows):
    """{'1': (mota, idf1), '3': ..., 'all': ...} with motmetrics."""
    import motmetrics as mm

    res = {}
    mh = mm.metrics.create()
    for cls in (1, 3):
        g = gt_rows[gt_rows[:, 7].astype(int) == cls]
        t = ts_rows[ts_rows[:, 7].astype(int) == cls]
        acc = mm.utils.compare_to_groundtruth(mot_frame(g), mot_frame(t), "iou", distth=0.5)
        s = mh.compute(acc, metrics=["mota", "idf1"], name="x")
        res[str(cls)] = (float(s["mota"].iloc[0]), float(s["idf1"].iloc[0]))
    # Overall: one accumulator, IoU distance, cross-class pairs forbidden.
    acc = mm.MOTAccumulator(auto_id=False)
    frames = sorted(set(gt_rows[:, 0].astype(int)) | set(ts_rows[:, 0].astype(int)))
    for f in frames:
        g = gt_rows[gt_rows[:, 0] == f]
        t = ts_rows[ts_rows[:, 0] == f]
        dist = mm.distances.iou_matrix(g[:, 2:6], t[:, 2:6], max_iou=0.5)
        if dist.size:
            cross = g[:, 7][:, None].astype(int) != t[:, 7][None, :].astype(int)
            dist = np.where(cross, np.nan, dist)
        acc.update(g[:, 1].astype(int), t[:, 1].astype(int), dist, frameid=f)
    s = mh.compute(acc, metrics=["mota", "idf1"], name="x")
    res["all"] = (float(s["mota"].iloc[0]), float(s["idf1"].iloc[0]))
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rec", help="recording directory")
    ap.add_argument("--det", help="detections file (default REC/detections/det.txt)")
    ap.add_argument("--out", help="write the reference's MOT tracks here")
    ap.add_argument("--repeats", type=int, default=1, help="run the tracker N times, report the best")
    ap.add_argument("--eval", nargs="*", default=[], metavar="NAME=FILE", help="MOTA/IDF1 of track files vs gt")
    a = ap.parse_args()

    if a.out:
        dets = read_mot(a.det or Path(a.rec) / "detections" / "det.txt")
        rate = camera_rate(a.rec)
        best = float("inf")
        for _ in range(max(1, a.repeats)):
            mot, seconds, frames = run_reference(dets, rate)
            best = min(best, seconds)
        text = "".join(
            f"{r[0]},{r[1]},{r[2]:.4f},{r[3]:.4f},{r[4]:.4f},{r[5]:.4f},{r[6]:.4f},{r[7]},-1\n" for r in mot
        )
        Path(a.out).write_text(text)
        ids = len({r[1] for r in mot})
        print(
            f"reference: {len(dets)} detections, {frames} frames, {len(mot)} rows, {ids} ids, "
            f"{best * 1e3:.3f} ms, {frames / best:.0f} frames/s"
        )
    if a.eval:
        gt = read_mot(Path(a.rec) / "gt" / "tracks.txt")
        print(f"{'tracker':<10} {'class':<6} {'MOTA':>8} {'IDF1':>8}")
        for spec in a.eval:
            name, _, path = spec.partition("=")
            for cls, (mota, idf1) in evaluate(gt, read_mot(path)).items():
                print(f"{name:<10} {cls:<6} {mota * 100:8.2f} {idf1 * 100:8.2f}")
    if not a.out and not a.eval:
        ap.error("nothing to do: give --out and/or --eval")


if __name__ == "__main__":
    sys.exit(main())
