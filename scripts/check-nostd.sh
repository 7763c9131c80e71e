#!/usr/bin/env bash
# Proves the core is no_std and allocation-free (see nostd_check/Cargo.toml).
set -euo pipefail
cd "$(dirname "$0")/.."
echo "[nostd] building trackletmapper-core for thumbv7em-none-eabihf"
cargo build --quiet -p trackletmapper-core --target thumbv7em-none-eabihf --release \
  --target-dir target/thumbv7em-core
echo "[nostd] the same with the test support (feature testkit: no_std, heap-free too)"
cargo build --quiet -p trackletmapper-core --features testkit --target thumbv7em-none-eabihf \
  --release --target-dir target/thumbv7em-core
echo "[nostd] linking the core into a no_std staticlib without a global allocator"
(cd nostd_check && cargo build --quiet --release --target thumbv7em-none-eabihf \
  --target-dir ../target/nostd-check)
echo "[nostd] ok: core is no_std and allocation-free"
