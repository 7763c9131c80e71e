#!/usr/bin/env python3
"""Times scipy.ndimage.gaussian_filter on a random W x H u8 costmap (mode "reflect").

Called by core/benches/map.rs (bench "smoothing"), which times the core the same way
(fastest and median of N calls on a fresh copy) and prints the ratio.
Usage: bench_gaussian_scipy.py W H SIGMA TRUNCATE RUNS
Prints: "scipy <dtype> min_s <seconds> median_s <seconds>" for uint8 (u8 in, u8 out, as a costmap) and
float64 (float in, float out).
"""
import sys
import time

import numpy as np
import scipy.ndimage as ndi


def main():
    w, h = int(sys.argv[1]), int(sys.argv[2])
    sigma, truncate, runs = float(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
    rng = np.random.default_rng(5)
    field = rng.integers(0, 256, size=(h, w)).astype(np.uint8)
    for name, arr in (("uint8", field), ("float64", field.astype(np.float64))):
        times = []
        for _ in range(runs):
            x = arr.copy()
            t0 = time.perf_counter()
            ndi.gaussian_filter(x, sigma, mode="reflect", truncate=truncate)
            times.append(time.perf_counter() - t0)
        times.sort()
        print(f"scipy {name} min_s {times[0]:.6e} median_s {times[len(times) // 2]:.6e}")


if __name__ == "__main__":
    main()
