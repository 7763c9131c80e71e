#!/usr/bin/env python3
"""Ablation of our ByteTrack's options against the reference (Roboflow `trackers`), MOTA /
IDF1 with py-motmetrics (`bytetrack_reference.evaluate`: IoU 0.5, per class and overall).

    python bytetrack_ablation.py REC [--bin target/release/examples/track_mot] [--only NAME ...]

Each variant runs `track_mot REC OUT --preset P [--config JSON] [--cmc]`; the reference
runs at its own `ByteTrackTracker` defaults and with thresholds mapped from ours. Tune on
the train run only; the eval run is reported once with the chosen variant.
"""
import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bytetrack_reference as ref  # noqa: E402

# name -> (preset, config overrides, cmc)
VARIANTS = {
    "published": ("published", {}, False),
    "+detection box": ("published", {"box_output": "detection"}, False),
    "+no fuse": ("published", {"box_output": "detection", "fuse_score": False}, False),
    "+time-aware KF": ("published", {"box_output": "detection", "time_aware_kalman": True}, False),
    "+CMC": ("published", {"box_output": "detection"}, True),
    "+CMC +time-aware KF": ("published", {"box_output": "detection", "time_aware_kalman": True}, True),
    "+CMC +time-aware KF, no fuse, match 0.9": ("published", {
        "box_output": "detection", "time_aware_kalman": True, "fuse_score": False, "match_thresh": 0.9}, True),
    "camera preset (= above + birth frame + gaps ≤ 5 interpolated)": ("camera", {}, True),
    "camera preset, no CMC": ("camera", {}, False),
    "camera preset, no time-aware KF": ("camera", {"time_aware_kalman": False}, True),
    "camera preset, no interpolation": ("camera", {"interpolate_gaps": 0}, True),
    "camera preset, no birth frame": ("camera", {"output_birth_frame": False}, True),
    "camera preset, filtered box": ("camera", {"box_output": "filtered"}, True),
}


def run_ours(binary, rec, out, preset, cfg, cmc):
    cmd = [binary, rec, out, "--preset", preset]
    if cfg:
        cmd += ["--config", json.dumps(cfg)]
    if cmc:
        cmd.append("--cmc")
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rec")
    ap.add_argument("--bin", default="target/release/examples/track_mot")
    ap.add_argument("--only", nargs="*", help="variant names to run (default all)")
    ap.add_argument("--extra", nargs="*", default=[], metavar="NAME=PRESET:JSON[:cmc]",
                    help="additional variants, e.g. 'x=camera:{\"match_thresh\":0.9}:cmc'")
    ap.add_argument("--no-reference", action="store_true")
    a = ap.parse_args()
    variants = {k: v for k, v in VARIANTS.items() if not a.only or k in a.only}
    for spec in a.extra:
        name, _, rest = spec.partition("=")
        preset, _, rest = rest.partition(":")
        js, _, cmc = rest.rpartition(":") if rest.endswith(":cmc") else (rest, "", "")
        variants[name] = (preset, json.loads(js) if js else {}, cmc == "cmc")
    gt = ref.read_mot(Path(a.rec) / "gt" / "tracks.txt")
    dets = ref.read_mot(Path(a.rec) / "detections" / "det.txt")
    rate = ref.camera_rate(a.rec)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, (preset, cfg, cmc)) in enumerate(variants.items()):
            out = f"{tmp}/v{i}.txt"
            run_ours(a.bin, a.rec, out, preset, cfg, cmc)
            results[name] = ref.evaluate(gt, ref.read_mot(out))
        if not a.no_reference:
            for name, kw in ref.REFERENCE_SETTINGS.items():
                mot, _, _ = ref.run_reference(dets, rate, kw)
                rows = ref.np.array(mot, dtype=float).reshape(-1, 9)
                results[f"reference, {name}"] = ref.evaluate(gt, rows)
            # The reference with the same offline additions as our camera preset (birth
            # frame, ByteTrack's interpolation of gaps <= 5 frames, plain linear in pixels):
            # a like-for-like offline comparison.
            for name in ("mapped", "own defaults", "as ours (camera)"):
                mot, _, _ = ref.run_reference(dets, rate, ref.REFERENCE_SETTINGS[name], birth_frame=True)
                rows = ref.interpolate(mot, 5)
                results[f"reference, {name}, + birth frame + interpolation ≤ 5"] = ref.evaluate(gt, rows)
    print(f"| variant ({Path(a.rec).name}) | ped MOTA / IDF1 | car MOTA / IDF1 | all MOTA / IDF1 |")
    print("|---|---|---|---|")
    for name, r in results.items():
        cells = " | ".join(f"{r[c][0] * 100:.2f} / {r[c][1] * 100:.2f}" for c in ("1", "3", "all"))
        print(f"| {name} | {cells} |")


if __name__ == "__main__":
    sys.exit(main())
