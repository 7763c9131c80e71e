#!/usr/bin/env bash
# CI's libFuzzer smoke: every target, coverage-guided, for SECONDS each (default 30),
# starting from its committed corpus, as many at a time as there are cores. Fails on any
# crash, timeout or out-of-memory, printing the input in hex (and keeping it under
# $SCRATCH/artifacts/) so it can be turned into a regression seed.
# Usage: fuzz/smoke.sh [SECONDS] [target...]   env: SCRATCH (a fresh temp directory)
#        fuzz/smoke.sh build                     (only build the targets)
#
# Built with stable cargo and the instrumentation flags `cargo fuzz build -O -s none` uses
# (cargo-fuzz 0.13's project.rs), so CI needs neither cargo-fuzz nor a nightly compiler.
# `--target` keeps the flags off build scripts and proc macros, as cargo-fuzz does. For a
# 30 s smoke, compile time matters more than speed: opt-level 1 and no debug info (the
# symbols stay, so a crash's stack still names its functions).
# Bounds per input are the campaign's (fuzz/campaign.sh): 10 s, 2 GiB resident, no single
# allocation over 600 MB.
set -euo pipefail
cd "$(dirname "$0")"
seconds=${1:-30}
shift || true
build_only=false
[ "$seconds" = build ] && build_only=true
triple="$(rustc -vV | sed -n 's/^host: //p')"
target_dir="$(realpath -m "${CARGO_TARGET_DIR:-../target}")/fuzz-smoke"
scratch=${SCRATCH:-$(mktemp -d)}
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    mapfile -t targets < <(sed -n 's/^name = "\(.*\)"$/\1/p' Cargo.toml | grep -vx trackletmapper-fuzz)
fi

RUSTFLAGS="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing \
-Cllvm-args=-simplifycfg-branch-fold-threshold=0 -Cllvm-args=-sanitizer-coverage-stack-depth" \
CARGO_PROFILE_RELEASE_DEBUG=false CARGO_PROFILE_RELEASE_OPT_LEVEL=1 \
    cargo build --quiet --release --bins --target "$triple" --target-dir "$target_dir"
bin="$target_dir/$triple/release"
if $build_only; then exit 0; fi

run_one() {
    local t=$1 corpus="$scratch/corpus/$1" log="$scratch/logs/$1.log"
    mkdir -p "$corpus" "$scratch/artifacts" "$scratch/logs"
    if "$bin/$t" "$corpus" "corpus/$t" -max_total_time="$seconds" -timeout=10 \
        -rss_limit_mb=2048 -malloc_limit_mb=600 -print_final_stats=1 \
        -artifact_prefix="$scratch/artifacts/$t-" >"$log" 2>&1; then
        printf '%-16s ok: %s executions, %s coverage edges\n' "$t" \
            "$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")" \
            "$(grep -o 'cov: [0-9]*' "$log" | tail -n1 | cut -d' ' -f2)"
    else
        printf '%-16s FAILED\n' "$t"
        tail -n 40 "$log"
        for a in "$scratch/artifacts/$t-"*; do
            [ -f "$a" ] && { echo "input $a:"; od -A d -t x1 "$a" | head -n 64; }
        done
        return 1
    fi
}
export -f run_one
export seconds scratch bin
printf '%s\n' "${targets[@]}" | xargs -P "$(nproc)" -I{} bash -c 'run_one {}'
