#!/usr/bin/env python3
"""A tiny KITTI raw drive in exactly KITTI's layout, for host/tests/import_kitti.rs:
host/tests/fixtures/kitti/2011_09_26/{calib_*.txt, 2011_09_26_drive_0001_sync/...} and a
tracking-benchmark root host/tests/fixtures/kitti/tracking/label_02/0000.txt.

Calibration values are KITTI's own 2011_09_26 files; 4 frames at 10 Hz of a car driving
north-east at ~5 m/s; image_02 1242×375 PNGs (banded, a few kB); velodyne scans of a flat
ground 1.73 m below the sensor plus a box-shaped obstacle, float32 x y z reflectance.
Run: .venv/bin/python scripts/reference/make_kitti_fixture.py
"""
import math
import pathlib

import cv2
import numpy as np

ROOT = pathlib.Path("host/tests/fixtures/kitti")
CAM_TO_CAM = """calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_00: 1.392000e+03 5.120000e+02
K_00: 9.842439e+02 0.000000e+00 6.900000e+02 0.000000e+00 9.808141e+02 2.331966e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_00: -3.728755e-01 2.037299e-01 2.219027e-03 1.383707e-03 -7.233722e-02
R_00: 1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00
T_00: 2.573699e-16 -1.059758e-16 1.614870e-16
S_rect_00: 1.242000e+03 3.750000e+02
R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_rect_02: 1.242000e+03 3.750000e+02
R_rect_02: 9.998817e-01 1.511453e-02 -2.841595e-03 -1.511724e-02 9.998853e-01 -9.338510e-04 2.827154e-03 9.766976e-04 9.999955e-01
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
"""
VELO_TO_CAM = """calib_time: 15-Mar-2012 11:37:16
R: 7.533745e-03 -9.999714e-01 -6.166020e-04 1.480249e-02 7.280733e-04 -9.998902e-01 9.998621e-01 7.523790e-03 1.480755e-02
T: -4.069766e-03 -7.631618e-02 -2.717806e-01
delta_f: 0.000000e+00 0.000000e+00
delta_c: 0.000000e+00 0.000000e+00
"""
IMU_TO_VELO = """calib_time: 25-May-2012 16:47:16
R: 9.999976e-01 7.553071e-04 -2.035826e-03 -7.854027e-04 9.998898e-01 -1.482298e-02 2.024406e-03 1.482454e-02 9.998881e-01
T: -8.086759e-01 3.195559e-01 -7.997231e-01
"""
FRAMES = 4


def main():
    date = ROOT / "2011_09_26"
    drive = date / "2011_09_26_drive_0001_sync"
    for d in ["oxts/data", "image_02/data", "velodyne_points/data"]:
        (drive / d).mkdir(parents=True, exist_ok=True)
    (date / "calib_cam_to_cam.txt").write_text(CAM_TO_CAM)
    (date / "calib_velo_to_cam.txt").write_text(VELO_TO_CAM)
    (date / "calib_imu_to_velo.txt").write_text(IMU_TO_VELO)
    rng = np.random.default_rng(3)
    yaw = math.radians(40.0)
    stamps = {"oxts": [], "image_02": [], "velodyne_points": []}
    for i in range(FRAMES):
        t = 0.1 * i
        north, east = 5.0 * t * math.sin(yaw), 5.0 * t * math.cos(yaw)
        lat = 49.011 + math.degrees(north / 6378137.0)
        lon = 8.42 + math.degrees(east / (6378137.0 * math.cos(math.radians(49.011))))
        fields = [lat, lon, 112.0 + 0.01 * i, 0.002 * i, -0.001 * i, yaw + 0.01 * i] + [0.0] * 19 + [4, 10, 4, 4, 4]
        (drive / f"oxts/data/{i:010d}.txt").write_text(" ".join(f"{v:.12g}" for v in fields) + "\n")
        for k, (name, offset) in enumerate([("oxts", 0.0), ("image_02", 0.0021), ("velodyne_points", -0.0013 if i == 0 else 0.0013)]):
            s = 25.964389445 + t + offset
            stamps[name].append(f"2011-09-26 13:02:{s:012.9f}")
        img = np.zeros((375, 1242, 3), np.uint8)
        img[:180] = (150, 190, 230)
        img[180:] = (90, 90, 95)
        cv2.rectangle(img, (500 + 10 * i, 150), (620 + 10 * i, 240), (30, 60, 150), -1)
        cv2.imwrite(str(drive / f"image_02/data/{i:010d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        xs, ys = np.meshgrid(np.arange(3.0, 30.0, 0.5), np.arange(-8.0, 8.0, 0.5))
        ground = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, -1.73) + rng.normal(0, 0.01, xs.size),
                           rng.uniform(0, 1, xs.size)], axis=1)
        bx, bz = np.meshgrid(np.arange(-1.0, 1.0, 0.2), np.arange(-1.7, 0.0, 0.2))
        obstacle = np.stack([np.full(bx.size, 12.0 - 0.5 * i), bx.ravel(), bz.ravel(), np.full(bx.size, 0.4)], axis=1)
        np.concatenate([ground, obstacle]).astype("<f4").tofile(drive / f"velodyne_points/data/{i:010d}.bin")
    for name, lines in stamps.items():
        (drive / f"{name}/timestamps.txt").write_text("\n".join(lines) + "\n")
    track = ROOT / "tracking/label_02"
    track.mkdir(parents=True, exist_ok=True)
    lines = []
    for i in range(FRAMES):
        lines.append(f"{i} 0 Car 0 0 -1.79 {500 + 10 * i}.0 150.0 {620 + 10 * i}.0 240.0 1.5 1.6 3.9 0.5 1.6 12.0 -1.57")
        lines.append(f"{i} 1 Pedestrian 0 0 -0.5 900.0 140.0 940.0 260.0 1.8 0.6 0.9 6.0 1.6 14.0 -0.4")
        lines.append(f"{i} -1 DontCare -1 -1 -10 100.0 150.0 140.0 190.0 -1000 -1000 -1000 -10 -1 -1 -10")
        lines.append(f"{i} 2 Tram 0 0 -0.5 10.0 140.0 80.0 200.0 3 2.5 15 -9 1.6 30 -0.4")
    (track / "0000.txt").write_text("\n".join(lines) + "\n")
    print("wrote", ROOT)


if __name__ == "__main__":
    main()
