#!/usr/bin/env bash
# The test command of README.md: sets up what it needs (idempotently), then runs every
# check CI runs. Fails on the first failing step.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(ls "$PWD"/.ort/onnxruntime/capi/libonnxruntime.so.* | head -n1)}"
export TRACKLETMAPPER_PYTHON="$PWD/.venv/bin/python"

# A clean build gains nothing from incremental compilation, whose caches are about a
# third of the debug target directory; CI's disk is shared and has run out before.
if [[ "${CI:-}" == "true" ]]; then export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"; fi
free_kib="$(df -Pk . | awk 'NR == 2 { print $4 }')"
if (( free_kib < 8 * 1024 * 1024 )); then
  echo "[test] warning: $((free_kib / 1024)) MiB free here; the build and tests need about 7 GiB" >&2
fi

step() { printf '\n== [%4ds] %s\n' "$SECONDS" "$*"; }
# Training (burn) is behind the host's `train` feature; CI checks and tests it together
# with everything else, so the host is compiled once, not once per feature set.
FEATURES=(--features trackletmapper/train)

step "format"
cargo fmt --all --check
step "clippy"
cargo clippy --workspace --all-targets "${FEATURES[@]}" --quiet -- -D warnings
step "Cortex-M4 coprocessor firmware (own workspace: fmt, clippy, build; the e2e tests run it in QEMU)"
CM4_TARGET="$(realpath -m "${CARGO_TARGET_DIR:-target}")/cortex_m4"
(cd firmware_sim/cortex_m4 && cargo fmt --check && \
  cargo clippy --release --quiet --target-dir "$CM4_TARGET" -- -D warnings && \
  cargo build --release --quiet --target-dir "$CM4_TARGET")
step "scripts (bench_train.py)"
"$TRACKLETMAPPER_PYTHON" -m unittest scripts/test_bench_train.py
# The fuzz smoke's instrumented build is a compile of its own: it runs beside the tests,
# at the lowest priority, in the time their single-threaded parts leave a core idle.
smoke_build_log="$(mktemp)"
nice -n 19 bash fuzz/smoke.sh build > "$smoke_build_log" 2>&1 &
smoke_build=$!
trap 'pkill -P "$smoke_build" 2> /dev/null || true' EXIT
step "tests (workspace)"
cargo test --workspace "${FEATURES[@]}" --quiet --no-fail-fast
step "fleet driver on a local Ray cluster of 3 nodes on 127.0.0.1 (scripts/fleet; its own network namespace)"
TRACKLETMAPPER_BIN="$PWD/target/debug/trackletmapper" RAY_USAGE_STATS_ENABLED=0 \
  unshare -n sh -c 'ip link set lo up && exec "$0" -m unittest discover -s scripts/fleet/tests -t scripts/fleet' \
  "$TRACKLETMAPPER_PYTHON"
step "fuzz targets build and lint on stable (fuzz/ is its own workspace; smoke runs in tests/fuzz_smoke.rs)"
cargo clippy --manifest-path fuzz/Cargo.toml --workspace --all-targets --quiet -- -D warnings
step "fuzz smoke: every libFuzzer target for 30 s from its corpus (fuzz/smoke.sh)"
wait "$smoke_build" || { cat "$smoke_build_log"; echo "fuzz smoke build failed" >&2; exit 1; }
bash fuzz/smoke.sh 30
step "no_std / no-alloc proof"
bash scripts/check-nostd.sh
step "all checks passed"
