#!/usr/bin/env bash
# Import speed on every bag storage (issue 35): one synthetic run (default camera 320×240,
# 32-beam LiDAR) written by `rosbags` in the eight storages of the import fixtures
# (scripts/reference/make_bag_formats_fixture.py), then `trackletmapper import bag` on each,
# beside the outside reader — rosbags reading and deserialising the same bag in Python
# (scripts/reference/bench_bag_rosbags.py). Prints camera frames/s for our read alone, our
# whole import and rosbags' read, and the ratio.
# Usage: scripts/bench-import.sh [FRAMES]   (default 150 camera frames, 300 LiDAR scans)
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${TRACKLETMAPPER_PYTHON:-$PWD/.venv/bin/python}"
TARGET="${CARGO_TARGET_DIR:-$PWD/target}"
FRAMES="${1:-150}"
WORK="$TARGET/bench-import"
rm -rf "$WORK" && mkdir -p "$WORK"
cargo build --release -q -p trackletmapper
BIN="$TARGET/release/trackletmapper"
cat > "$WORK/world.toml" <<TOML
name = "bench-import"
seed = 5
[city]
blocks_x = 2
blocks_y = 2
[[runs]]
name = "run"
seed = 1
camera_frames = $FRAMES
TOML
"$BIN" synth --world "$WORK/world.toml" --out "$WORK/synth" --quiet
"$PY" scripts/reference/make_bag_formats_fixture.py --source "$WORK/synth/run" --out "$WORK/bags" > /dev/null
printf '\n== import bag, %s camera frames (320x240 rgb8) + LiDAR scans, one process per bag\n' "$FRAMES"
printf '%-22s %7s %14s %12s %14s %8s\n' storage "bag MB" "ours read fr/s" "ours fr/s" "rosbags fr/s" ratio
for bag in ros1-plain.bag ros1-bz2.bag ros1-lz4.bag sqlite3 sqlite3-zstd-file sqlite3-zstd-message mcap-zstd-chunks mcap-zstd-message; do
  path="$WORK/bags/$bag"
  mb=$(du -sm --apparent-size "$path" | cut -f1)
  t0=$EPOCHREALTIME
  "$BIN" import bag "$path" --list > /dev/null
  t1=$EPOCHREALTIME
  "$BIN" import bag "$path" --out "$WORK/imported/$bag" --quiet > /dev/null
  t2=$EPOCHREALTIME
  ref=$("$PY" scripts/reference/bench_bag_rosbags.py "$path")
  echo "$bag $mb $t0 $t1 $t2 $ref $FRAMES" | awk '{ read = $4 - $3; ours = $5 - $4; printf "%-22s %7d %14.1f %12.1f %14.1f %8.2f\n", $1, $2, $7 / read, $7 / ours, $7 / $6, $6 / ours }'
done
echo "(ours read = \`import bag --list\`: the whole bag read, topics counted, odometry decoded; ours = the import:"
echo " every message decoded, PNG images and scans written; rosbags = read + deserialise, nothing written;"
echo " ratio = rosbags / ours import time, > 1: ours is faster)"
