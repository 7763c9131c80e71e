#!/usr/bin/env bash
# Memory of `trackletmapper annotate` against the run's length (docs/BENCHMARKS.md,
# "Memory against the run's length"): runs of 600 and 3,000 frames (1) of one block driven
# round and round (worlds/block.toml: the same area) and (2) of the default city (the
# 3,000-frame run sees about three times the 600-frame run's area), each annotated alone
# under /usr/bin/time; prints peak RSS, wall time and the ratio 3,000 / 600.
#
# usage: scripts/bench_annotate_memory.sh [OUT_DIR] [BIN]
#   BIN defaults to the release binary (built here); OUT_DIR keeps the recordings, so a
#   second call (another BIN, the same OUT_DIR) only annotates.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-$(mktemp -d)}
bin=${2:-}
if [ -z "$bin" ]; then
    cargo build --release --quiet -p trackletmapper
    bin=$PWD/target/release/trackletmapper
fi
mkdir -p "$out"
runs='
[[runs]]
name = "f600"
split = "train"
seed = 5
camera_frames = 600

[[runs]]
name = "f3000"
split = "train"
seed = 5
camera_frames = 3000
'
# The block world already has these runs; the default city gets them instead of its own.
awk '/^\[\[runs\]\]/{exit} {print}' worlds/default.toml > "$out/city.toml"
printf '%s' "$runs" >> "$out/city.toml"
for world in block city; do
    src=worlds/block.toml
    [ "$world" = city ] && src=$out/city.toml
    [ -f "$out/$world/f3000/camera/timestamps.txt" ] ||
        "$bin" synth --world "$src" --out "$out/$world" --quiet
done
printf '\n| world | frames | peak RSS (kB) | wall (s) | frames/s |\n|---|---:|---:|---:|---:|\n'
for world in block city; do
    declare -A rss=()
    for run in f600 f3000; do
        /usr/bin/time -o "$out/time.txt" -f '%M %e' \
            "$bin" annotate "$out/$world/$run" --dir-name ann-bench --quiet > /dev/null
        read -r kb wall < "$out/time.txt"
        rss[$run]=$kb
        frames=${run#f}
        printf '| %s | %s | %s | %s | %.1f |\n' "$world" "$frames" "$kb" "$wall" \
            "$(echo "$frames / $wall" | bc -l)"
    done
    printf '| %s | 5x | **%.2fx** | | |\n' "$world" "$(echo "${rss[f3000]} / ${rss[f600]}" | bc -l)"
done
