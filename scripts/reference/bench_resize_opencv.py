#!/usr/bin/env python3
"""Times the segmentation input path in OpenCV + NumPy, the way host/benches/resize.rs times ours.

Per case: `cv2.resize(..., INTER_LINEAR)` of an RGB8 frame to the model input, then
normalisation to CHW float32 (`(rgb / 255 - mean) / std`, ImageNet statistics, as
`Normalisation::to_chw`), and `cv2.resize(..., INTER_NEAREST)` of a label image. OpenCV
runs on one thread (`cv2.setNumThreads(1)`), as our resize does, so the ratio compares
code, not core counts.

Usage: bench_resize_opencv.py RUNS SW SH DW DH [SW SH DW DH ...]
Prints per case: "opencv rgb_to_chw SWxSH DWxDH min_s T median_s T" and
"opencv labels SWxSH DWxDH min_s T median_s T".
"""
import sys
import time

import cv2
import numpy as np

MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


def timed(fn, runs):
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return times[0], times[len(times) // 2]


def main():
    cv2.setNumThreads(1)
    runs = int(sys.argv[1])
    args = [int(a) for a in sys.argv[2:]]
    rng = np.random.default_rng(1)
    for k in range(0, len(args), 4):
        sw, sh, dw, dh = args[k : k + 4]
        rgb = rng.integers(0, 256, size=(sh, sw, 3)).astype(np.uint8)
        labels = (rng.integers(0, 256, size=(sh, sw)) % 4).astype(np.uint8)

        def rgb_to_chw():
            small = cv2.resize(rgb, (dw, dh), interpolation=cv2.INTER_LINEAR)
            chw = ((small.astype(np.float32) * (1.0 / 255.0) - MEAN) / STD).transpose(2, 0, 1)
            return np.ascontiguousarray(chw)

        def labels_nearest():
            return cv2.resize(labels, (dw, dh), interpolation=cv2.INTER_NEAREST)

        for name, fn in (("rgb_to_chw", rgb_to_chw), ("labels", labels_nearest)):
            tmin, tmed = timed(fn, runs)
            print(f"opencv {name} {sw}x{sh} {dw}x{dh} min_s {tmin:.6e} median_s {tmed:.6e}")


if __name__ == "__main__":
    main()
