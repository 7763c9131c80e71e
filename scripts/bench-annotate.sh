#!/usr/bin/env bash
# Annotation benchmark: the core (criterion, core/benches/annotate.rs) against
# cv2.fillPoly on the same polygons (scripts/reference/bench_fillpoly.py), in one command.
# Prints both medians and the ratio OpenCV / core (> 1: the core is faster).
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${TRACKLETMAPPER_PYTHON:-$PWD/.venv/bin/python}"
TARGET="${CARGO_TARGET_DIR:-$PWD/target}"
export TRACKLETMAPPER_BENCH_POLYGONS="$TARGET/bench-annotate/polygons.json"
mkdir -p "$(dirname "$TRACKLETMAPPER_BENCH_POLYGONS")"
cargo bench -p trackletmapper-core --bench annotate -- --noplot "$@"
"$PY" scripts/reference/bench_fillpoly.py "$TRACKLETMAPPER_BENCH_POLYGONS" > "$TARGET/bench-annotate/opencv.json"
"$PY" - "$TARGET" <<'PYEOF'
import json, sys, pathlib
t = pathlib.Path(sys.argv[1])
cv = json.loads((t / "bench-annotate/opencv.json").read_text())
def core(name):
    e = json.loads((t / f"criterion/annotate/{name}/new/estimates.json").read_text())
    return e["median"]["point_estimate"]
raster, full, occl = core("raster_only"), core("full"), core("full_occlusion")
best_cv = min(cv["per_polygon_ns"], cv["per_source_ns"])
print(f"\n== annotation, 640x480, {cv['polygons']} visible footprint polygons (of 50 segments) + {cv['boxes']} boxes, "
      f"{100 * cv['covered_fraction']:.1f} % of the frame covered")
print(f"core raster_only          {raster / 1e3:9.1f} us")
print(f"core full (poses->labels) {full / 1e3:9.1f} us")
print(f"core full + occlusion     {occl / 1e3:9.1f} us")
print(f"OpenCV {cv['opencv']} fillPoly per polygon {cv['per_polygon_ns'] / 1e3:9.1f} us")
print(f"OpenCV {cv['opencv']} fillPoly per source  {cv['per_source_ns'] / 1e3:9.1f} us")
print(f"ratio OpenCV(per polygon) / core raster_only = {cv['per_polygon_ns'] / raster:.2f}")
print(f"ratio OpenCV(best) / core raster_only        = {best_cv / raster:.2f}")
print(f"ratio OpenCV(best) / core full               = {best_cv / full:.2f}")
PYEOF
