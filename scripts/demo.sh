#!/usr/bin/env bash
# The main job of README.md: sets up what it needs (idempotently), builds the release
# binary and runs the demo on the built-in synthetic city.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(ls "$PWD"/.ort/onnxruntime/capi/libonnxruntime.so.* | head -n1)}"
cargo build --release --quiet -p trackletmapper
exec target/release/trackletmapper "${@:-demo}"
