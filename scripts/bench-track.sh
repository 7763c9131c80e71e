#!/usr/bin/env bash
# Tracker speed: our ByteTrack (release build of host/examples/track_mot.rs) against the
# Python reference (Roboflow `trackers` ByteTrackTracker) on the same det.txt.
# Both time the tracking only (no file I/O, no interpreter start-up), best of N runs.
#   scripts/bench-track.sh REC [OURS_REPEATS] [REF_REPEATS]
# REC: a recording with detections/det.txt, e.g. the default world's train run
# (`trackletmapper synth --world worlds/default-v1.toml --out D`, then D/train).
set -euo pipefail
cd "$(dirname "$0")/.."
REC=${1:?usage: scripts/bench-track.sh REC [OURS_REPEATS] [REF_REPEATS]}
NO=${2:-50}
NR=${3:-5}
bash scripts/setup.sh
PY=${PYTHON:-.venv/bin/python}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-target}
cargo build --quiet --release -p trackletmapper --example track_mot
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
ours=$("$CARGO_TARGET_DIR/release/examples/track_mot" "$REC" "$TMP/ours.txt" "$NO")
# The annotate stage's setting: camera preset with camera-motion compensation.
cam=$("$CARGO_TARGET_DIR/release/examples/track_mot" "$REC" "$TMP/cam.txt" "$NO" --preset camera --cmc)
ref=$("$PY" scripts/reference/bytetrack_reference.py "$REC" --out "$TMP/ref.txt" --repeats "$NR")
echo "$ours (published)"
echo "$cam (camera preset + CMC)"
echo "$ref"
fo=$(sed -E 's/.* ([0-9.]+) frames\/s/\1/' <<<"$ours")
fr=$(sed -E 's/.* ([0-9.]+) frames\/s/\1/' <<<"$ref")
fc=$(sed -E 's/.* ([0-9.]+) frames\/s/\1/' <<<"$cam")
awk -v a="$fo" -v c="$fc" -v b="$fr" 'BEGIN { printf "ratio ours/reference: published %.1fx, camera+CMC %.1fx\n", a / b, c / b }'
