#!/usr/bin/env bash
# Idempotent set-up shared by the two README commands: everything a fresh machine
# needs to build, run and test TrackletMapper. Safe to run again; each step checks first.
set -euo pipefail
cd "$(dirname "$0")/.."

log() { printf '[setup] %s\n' "$*" >&2; }

# 1. Rust targets and components.
if ! rustup target list --installed | grep -qx thumbv7em-none-eabihf; then
  log "adding Rust target thumbv7em-none-eabihf"
  rustup target add thumbv7em-none-eabihf
fi
if ! rustup component list --installed | grep -q '^llvm-tools'; then
  log "adding llvm-tools (stack sizes, size -A)"
  rustup component add llvm-tools-preview || log "llvm-tools unavailable (only needed for stack reports)"
fi

# 2. QEMU for the Cortex-M4 firmware.
if ! command -v qemu-system-arm >/dev/null 2>&1; then
  log "installing qemu-system-arm"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends qemu-system-arm >/dev/null
fi

# 3. ONNX Runtime shared library (loaded by `ort` with load-dynamic).
ORT_DIR=.ort
if ! ls "$ORT_DIR"/onnxruntime/capi/libonnxruntime.so.* >/dev/null 2>&1; then
  log "installing onnxruntime 1.32.0 into $ORT_DIR"
  python3 -m pip install -q --no-deps --target "$ORT_DIR" onnxruntime==1.32.0
fi

# 4. Python outside references (OpenCV, SciPy, ...) in a venv, for fixtures and benchmarks.
VENV=.venv
if [ ! -x "$VENV/bin/python" ]; then
  log "creating $VENV"
  python3 -m venv "$VENV"
fi
if ! "$VENV/bin/python" -c 'import cv2, scipy, numpy, trimesh, embreex, onnxruntime, onnx, motmetrics, trackeval, trackers, mcap, foxglove_schemas_protobuf, ray' >/dev/null 2>&1; then
  log "installing Python references into $VENV"
  "$VENV/bin/python" -m pip install -q -r scripts/requirements-ref.txt
fi
# 5. The fleet driver (scripts/fleet, a Python package on Ray), editable: `trackletmapper-fleet`.
if ! "$VENV/bin/python" -c 'import trackletmapper_fleet' >/dev/null 2>&1; then
  log "installing the fleet driver (scripts/fleet) into $VENV"
  "$VENV/bin/python" -m pip install -q --no-deps -e scripts/fleet
fi
log "done"
