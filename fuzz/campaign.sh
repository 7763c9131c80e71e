#!/usr/bin/env bash
# Offline fuzz campaign: runs every target (or those named) for RUNS executions, one after
# another, growing a scratch corpus per target (the committed seeds in corpus/ are read-only).
# Usage: fuzz/campaign.sh [target...]   env: RUNS (10000000), SCRATCH (/tmp/fuzzcorpus), LOGS
# Each target's libFuzzer log (with -print_final_stats=1) goes to $LOGS/<target>.log.
# Bounds per input: 10 s (-timeout), 2 GiB resident (-rss_limit_mb) and no single
# allocation over 600 MB (-malloc_limit_mb): the host's readers cap a decoded image at
# 512 MiB and size everything else by the input's bytes, so a larger allocation is a bug.
set -euo pipefail
cd "$(dirname "$0")"
runs=${RUNS:-10000000}
scratch=${SCRATCH:-/tmp/fuzzcorpus}
logs=${LOGS:-$scratch/logs}
mkdir -p "$logs"
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    mapfile -t targets < <(RUSTC_BOOTSTRAP=1 cargo fuzz list)
fi
RUSTC_BOOTSTRAP=1 cargo fuzz build -O -s none
failed=0
for t in "${targets[@]}"; do
    mkdir -p "$scratch/$t"
    echo "== $t: $runs executions (log: $logs/$t.log)"
    start=$(date +%s)
    if ! RUSTC_BOOTSTRAP=1 cargo fuzz run -O -s none "$t" "$scratch/$t" "corpus/$t" -- \
        -runs="$runs" -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=600 \
        -print_final_stats=1 >"$logs/$t.log" 2>&1; then
        echo "   FAILED: see $logs/$t.log (the input is under artifacts/$t/)"
        failed=1
    fi
    grep -E 'DONE|^stat::(number_of_executed_units|average_exec_per_sec|peak_rss_mb)' "$logs/$t.log" || true
    echo "   $(( $(date +%s) - start )) s"
done
exit "$failed"
