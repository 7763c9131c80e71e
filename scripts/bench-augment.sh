#!/usr/bin/env bash
# The augmentation ablation of issue 17 (docs/BENCHMARKS.md, "Cross-city"). For each row,
# trains the surface model (oracle-d0 labels, seed 7, 1500 steps: 20 epochs of the default
# world's 600 training frames, or 12 epochs when the suburb's 400 join them) and evaluates it
# on the default world's eval run (in distribution) and on worlds/oldtown.toml's eval run
# (a city no model is trained on). A row whose model exists is not trained again.
#   scripts/bench-augment.sh OUT [ROW...]      rows: none old photometric camera all mild
#                                              old+suburb all+suburb (default: all eight),
#                                              all+suburb-long (20 epochs: 2500 steps),
#                                              cosine / exponential (all, that schedule),
#                                              unshaded (all without uneven light: the
#                                              default before session 10), lr2 (all with
#                                              Adam's learning rate doubled: --lr 2e-3);
#                                              ROW:SEED trains with another seed (e.g. all:8)
# Needs out/default, out/suburb and out/oldtown (`trackletmapper synth --world
# worlds/NAME.toml --out out/NAME`; out/default from worlds/default-v1.toml, the one-run world
# these rows were measured on) and a release binary built with --features train.
set -euo pipefail
out=${1:?usage: scripts/bench-augment.sh OUT [ROW...]}
shift
rows=("$@")
[ ${#rows[@]} -gt 0 ] || rows=(none old photometric camera all mild old+suburb all+suburb)
bin=${TM:-target/release/trackletmapper}
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$(ls .ort/onnxruntime/capi/libonnxruntime.so.* | head -n1)}"
old="--virtual-camera 0 --blur 0 --shading 0 --exposure 0 --white-balance 0 --noise 0"
mkdir -p "$out"
for spec in "${rows[@]}"; do
  row=${spec%%:*}
  seed=7
  [[ $spec == *:* ]] && seed=${spec#*:}
  case $row in
    none) flags="--no-augment" ;;
    old | old+suburb) flags=$old ;;
    photometric) flags="--virtual-camera 0" ;;
    camera) flags="--blur 0 --shading 0 --exposure 0 --white-balance 0 --noise 0" ;;
    all | all+suburb | all+suburb-long) flags="" ;;
    cosine) flags="--lr-schedule cosine" ;;
    exponential) flags="--lr-schedule exponential" ;;
    unshaded) flags="--shading 0" ;;
    lr2) flags="--lr 2e-3" ;;
    mild) flags="--blur 0.15 --noise 0.02 --exposure 0.25 --white-balance 0.1" ;;
    *) echo "unknown row $row" >&2; exit 2 ;;
  esac
  recs="out/default/train"
  epochs=20
  if [[ $row == *+suburb* ]]; then recs="out/default/train out/suburb/train"; epochs=12; fi
  [[ $row == *-long ]] && epochs=20
  name=$row
  [ "$seed" = 7 ] || name="$row.seed$seed"
  model="$out/$name.onnx"
  if [ ! -f "$model" ]; then
    /usr/bin/time -f "wall %e s, user %U s, sys %S s" "$bin" train $recs --val out/default/eval \
      --labels oracle-d0 --epochs $epochs --seed $seed $flags --out "$model" --quiet 2>&1 \
      | tee "$out/$name.train.log"
  fi
  for world in default oldtown; do
    "$bin" eval out/$world/eval --model "$model" --out "$out/$name.$world" --quiet > /dev/null
  done
done
names=()
for spec in "${rows[@]}"; do
  if [[ $spec == *:* && ${spec#*:} != 7 ]]; then names+=("${spec%%:*}.seed${spec#*:}"); else names+=("${spec%%:*}"); fi
done
python3 - "$out" "${names[@]}" <<'PY'
import json, sys
out, rows = sys.argv[1], sys.argv[2:]
def ious(row, world):
    d = json.load(open(f"{out}/{row}.{world}/eval.json"))["images"]
    m = next(iter(d.values()))["metrics"]
    return [100 * v for _, v in m["iou"]], 100 * m["miou"]
print("| augmentation | default: Obs / Road / Ped / Cross | mIoU | oldtown: Obs / Road / Ped / Cross | mIoU | gap |")
print("|---|---|---:|---|---:|---:|")
for row in rows:
    (a, am), (b, bm) = ious(row, "default"), ious(row, "oldtown")
    f = lambda v: " / ".join(f"{x:.1f}" for x in v)
    print(f"| {row} | {f(a)} | {am:.1f} | {f(b)} | {bm:.1f} | {am - bm:.1f} |")
PY
