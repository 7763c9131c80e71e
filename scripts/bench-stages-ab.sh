#!/usr/bin/env bash
# Interleaved A/B of the writing stages' wall time for two (or more) trackletmapper
# binaries on the same inputs: the small world with FRAMES camera frames in its training
# run (default 150), annotated and mapped once beforehand. Per stage and binary it prints
# the median of ROUNDS runs (default 5) and the ratio to the first binary — the check that
# a change kept the stages' throughput (issue 31: within 5 %). METRIC=cpu times user +
# system CPU seconds instead of wall seconds: steadier on a small shared machine, where
# sub-second wall times move by ±15 % from run to run.
#   ROUNDS=5 FRAMES=150 METRIC=wall|cpu scripts/bench-stages-ab.sh OLD_BIN NEW_BIN
set -euo pipefail
cd "$(dirname "$0")/.."
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(ls "$PWD"/.ort/onnxruntime/capi/libonnxruntime.so.* | head -n1)}"
ROUNDS=${ROUNDS:-5}
FRAMES=${FRAMES:-150}
METRIC=${METRIC:-wall}
WORK=${WORK:-$(mktemp -d)}
bins=("$@")
first=${bins[0]}
sed -e "s/camera_frames = 24/camera_frames = $FRAMES/" worlds/small.toml > "$WORK/world.toml"
"$first" synth --quiet --world "$WORK/world.toml" --out "$WORK/rec" > /dev/null
"$first" annotate --quiet "$WORK/rec/train" "$WORK/rec/eval" > /dev/null
"$first" map --quiet "$WORK/rec/train" "$WORK/rec/eval" --labels annotation/d0 --out "$WORK/map" > /dev/null
route=$(awk '/^origin:/ { gsub(/[\[\],]/, " "); x = $2 + 4; y = $3 + 4; print x "," y ":" x + 8 "," y + 8 }' "$WORK/map/costmap.yaml")
model=host/tests/fixtures/segment/model.onnx
detector=host/tests/fixtures/detect/yolo_test.onnx

# stage name, then its arguments; OUT stands for a fresh output directory.
stages=(
  "annotate|annotate --variant d0,ego --out OUT $WORK/rec/train"
  "map|map $WORK/rec/train $WORK/rec/eval --labels annotation/d0 --out OUT"
  "reproject|reproject $WORK/rec/train --map $WORK/map --out OUT"
  "segment|segment $WORK/rec/train --model $model --class-map 0,1,2,3,255 --out OUT"
  "detect|detect $WORK/rec/train --model $detector --out OUT/det.txt"
  "eval|eval $WORK/rec/eval --labels annotation/d0 --map $WORK/map --out OUT"
  "plan|plan --map $WORK/map --route $route --out OUT"
  "merge-maps|merge-maps $WORK/map $WORK/map --out OUT"
)
declare -A times
for r in $(seq "$ROUNDS"); do
  for s in "${stages[@]}"; do
    name=${s%%|*}
    for b in "${!bins[@]}"; do
      out="$WORK/out"; rm -rf "$out"
      args=${s#*|}; args=${args//OUT/$out}
      # shellcheck disable=SC2086
      /usr/bin/time -f '%e %U %S' -o "$WORK/time" "${bins[$b]}" $args --quiet > /dev/null 2>&1 ||
        { echo "$name failed with ${bins[$b]}" >&2; exit 1; }
      if [ "$METRIC" = cpu ]; then
        times[$name,$b]+="$(awk '{ print $2 + $3 }' "$WORK/time") "
      else
        times[$name,$b]+="$(awk '{ print $1 }' "$WORK/time") "
      fi
    done
  done
done
median() { tr ' ' '\n' | grep . | sort -g | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }
printf '%-11s' stage; for b in "${!bins[@]}"; do printf ' %14s' "$(basename "${bins[$b]}")"; done; printf '   ratio (to the first)\n'
for s in "${stages[@]}"; do
  name=${s%%|*}
  printf '%-11s' "$name"
  base=$(echo "${times[$name,0]}" | median)
  for b in "${!bins[@]}"; do printf ' %12.3f s' "$(echo "${times[$name,$b]}" | median)"; done
  for b in "${!bins[@]}"; do [ "$b" = 0 ] || printf '   %.3f' "$(echo "$(echo "${times[$name,$b]}" | median) / $base" | bc -l)"; done
  printf '\n'
done
echo "(median of $ROUNDS interleaved runs, $METRIC seconds, $FRAMES training frames; inputs in $WORK)"
