#!/usr/bin/env bash
# The main job of README.md: sets up what it needs (idempotently), builds the release
# binary with training (the `train` feature: burn) and runs the whole demo on the built-in
# synthetic city. The build time is measured here and shown in the report; the demo runs
# under `/usr/bin/time -v` where it exists (wall time and peak RSS at the end, on stderr).
#
#   bash scripts/demo.sh                 # full demo into out/demo (~25 min on 2 cores)
#   bash scripts/demo.sh --quick         # the CI configuration (~1 min)
#   bash scripts/demo.sh --out DIR ...   # any other `trackletmapper demo` option
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(ls "$PWD"/.ort/onnxruntime/capi/libonnxruntime.so.* | head -n1)}"
start=$(date +%s.%N)
cargo build --release --quiet -p trackletmapper --features train
build_seconds=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
echo "[demo] release build with training: ${build_seconds} s" >&2
bin="${CARGO_TARGET_DIR:-target}/release/trackletmapper"
timer=()
if [ -x /usr/bin/time ]; then timer=(/usr/bin/time -v); fi
exec "${timer[@]}" "$bin" demo --build-seconds "$build_seconds" "$@"
