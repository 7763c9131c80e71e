#!/usr/bin/env bash
# Onboard replay figures (docs/BENCHMARKS.md, "Onboard replay, wire v2"): one recording
# replayed with one model through
#   1. the host-native board at 921,600 baud,
#   2. the same with 1 % flipped + 0.5 % dropped bytes both ways,
#   3. the Cortex-M4 firmware under QEMU with `-icount shift=0` (one instruction per
#      nanosecond of virtual time, so the firmware's busy clock counts instructions),
# and one table of bytes per frame, frames/s, plans and map digests, retransmissions and
# the firmware's instructions per streamed cell.
#
# usage: scripts/bench_coproc.sh REC MODEL [OUT_DIR]
#   REC must be annotated (`trackletmapper annotate REC`); OUT_DIR gets one JSON report
#   per run (`coproc --json`). Needs qemu-system-arm (scripts/setup.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
rec=$1
model=$2
out=${3:-$(mktemp -d)}
mkdir -p "$out"
: "${ORT_DYLIB_PATH:=$(ls "$PWD"/.ort/onnxruntime/capi/libonnxruntime.so.* | head -n1)}"
export ORT_DYLIB_PATH

cargo build --release --quiet -p trackletmapper -p trackletmapper-firmware \
    --bin trackletmapper --bin trackletmapper-board
(cd firmware_sim/cortex_m4 && cargo build --release --quiet)
elf=firmware_sim/cortex_m4/target/thumbv7em-none-eabihf/release/trackletmapper-fw
bin=target/release

pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap cleanup EXIT

free_port() {
    python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

declare -A ports
# board NAME [board flags…]: starts a host-native board on a free port.
board() {
    local name=$1
    shift
    ports[$name]=$(free_port)
    "$bin/trackletmapper-board" --port "${ports[$name]}" "$@" >"$out/$name.board.log" 2>&1 &
    pids+=($!)
}

replay() { # NAME PORT [coproc flags…]
    "$bin/trackletmapper" coproc --connect "127.0.0.1:$2" "${@:3}" "$rec" --model "$model" \
        --plan-every 25 --quiet --json "$out/$1.json" >"$out/$1.log" 2>&1 || {
        echo "$1 failed:"; tail -n 20 "$out/$1.log"; exit 1
    }
}

board clean
board faults --flip 0.01 --drop 0.005
replay clean "${ports[clean]}" --baud 921600
replay faults "${ports[faults]}" --baud 921600
qport=$(free_port)
qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic -monitor none -icount shift=0 \
    -serial "tcp:127.0.0.1:$qport,server=on,wait=on,nodelay=on" -kernel "$elf" \
    >"$out/qemu.board.log" 2>&1 &
pids+=($!)
replay qemu "$qport" --timeout-ms 250 --plan-timeout-ms 5000

python3 - "$out" <<'EOF'
import json, sys
out = sys.argv[1]
print("| run | bytes / frame | source ms | link ms | frames/s | retransmissions | plans equal | map digest | instructions / cell |")
print("|---|---:|---:|---:|---:|---:|---|---|---:|")
for name in ("clean", "faults", "qemu"):
    r = json.load(open(f"{out}/{name}.json"))
    t, l = r["latency"], r["link"]
    plans = sum(p["equal"] for p in r["plans"])
    digest = f'{r["digest_coproc"]:08x}' + (" = host" if r["map_equal"] else " ≠ host")
    busy = r.get("busy")
    ipc = f'{busy["ticks"] * 1e9 / busy["tick_hz"] / max(busy["cells"], 1):.0f}' if busy else "–"
    print(f'| {name} | {t["wire_bytes_mean"]:,.0f} | {t["source_ms_mean"]:.1f} | {t["link_ms_mean"]:.1f} '
          f'| {t["frames_per_second"]:.1f} | {l["retransmissions"]:,} | {plans} / {len(r["plans"])} '
          f'| {digest} | {ipc} |')
EOF
echo "reports in $out"
