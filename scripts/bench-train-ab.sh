#!/usr/bin/env bash
# Interleaved A/B of two (or more) trackletmapper binaries on short training runs of the
# default world (oracle-d0 labels): prints training seconds, wall, user, sys, mIoU and load.
#   STEPS=150 ROUNDS=2 scripts/bench-train-ab.sh OLD_BIN NEW_BIN ["NEW_BIN:--no-pool --no-overlap"]
# Needs out/default (trackletmapper synth --out out/default).
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(ls .ort/onnxruntime/capi/libonnxruntime.so.* | head -n1)}"
STEPS=${STEPS:-75}
ROUNDS=${ROUNDS:-2}
for r in $(seq $ROUNDS); do
 for v in "$@"; do
  bin=${v%%:*}; flags=${v#*:}; [ "$flags" = "$v" ] && flags=""
  out=$(/usr/bin/time -f "TIME %e %U %S" $bin train ${DATA:-out/default}/train --val ${DATA:-out/default}/eval --labels oracle-d0 --out /tmp/ab_$$.onnx --max-steps $STEPS $flags 2>&1)
  tr=$(echo "$out" | grep -a "^trained" | sed 's/.* in \([0-9.]*\) s.*/\1/')
  t=$(echo "$out" | grep -a "^TIME")
  miou=$(echo "$out" | grep -a "^held-out" | awk '{print $3}')
  echo "round $r $(basename $bin) [$flags] train_s=$tr $t miou=$miou load=$(cut -d' ' -f1 /proc/loadavg)"
 done
done
rm -f /tmp/ab_$$.onnx /tmp/ab_$$.json; rm -rf /tmp/ab_$$.ckpt
