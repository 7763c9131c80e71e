#!/usr/bin/env python3
"""Reference for reading ROS map_server maps, and the fixtures of host/tests/plan_reference.rs.

Implements, independently of the Rust code, the two nav2 steps the planner relies on:

* ``nav2_map_server/src/map_io.cpp`` ``loadMapFromFile``: pixel -> OccupancyGrid value
  (trinary / scale / raw, negate, occupied/free thresholds, the alpha rules), image row 0
  = top, grid row 0 = bottom;
* ``nav2_costmap_2d/plugins/static_layer.cpp`` ``StaticLayer::interpretValue`` with
  ``trinary_costmap: false``, ``track_unknown_space: true``, ``lethal_cost_threshold: 100``:
  OccupancyGrid value -> nav2 cost.

Run (writes host/tests/fixtures/plan/map_server/):

    /work/main/.venv/bin/python scripts/reference/map_server_fixtures.py

The images are written by this script (PGM by hand, PNG with a minimal zlib encoder), so
the fixtures depend on nothing but numpy.
"""

import json
import struct
import sys
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "host" / "tests" / "fixtures" / "plan" / "map_server"


# --- nav2 rules -------------------------------------------------------------------------

def occupancy_of_image(rgb, alpha, mode, negate, occ_th, free_th):
    """OccupancyGrid data (row 0 = bottom) of an image.

    rgb: (h, w, 3) uint8 colour channels (a grey image has r = g = b, as ImageMagick
    reports it); alpha: (h, w) uint8 with 255 = opaque, or None without an alpha channel.
    Follows loadMapFromFile line by line (shade = mean of the channels / max).
    """
    h, w, _ = rgb.shape
    data = np.zeros((h, w), dtype=np.int8)
    for y in range(h):
        for x in range(w):
            channels = [int(c) for c in rgb[y, x]]
            if mode == "trinary" and alpha is not None:
                # nav2 pushes MaxRGB - alphaQuantum (ImageMagick 6 opacity) = the alpha.
                channels.append(int(alpha[y, x]))
            s = float(sum(channels))
            shade = (s / len(channels)) / 255.0
            occ = shade if negate else 1.0 - shade
            if mode == "trinary":
                if occ_th < occ:
                    v = 100
                elif occ < free_th:
                    v = 0
                else:
                    v = -1
            elif mode == "scale":
                if alpha is not None and alpha[y, x] != 255:
                    v = -1
                elif occ_th < occ:
                    v = 100
                elif occ < free_th:
                    v = 0
                else:
                    v = int(np.rint((occ - free_th) / (occ_th - free_th) * 100.0))
            elif mode == "raw":
                p = np.floor(shade * 255 + 0.5)  # std::round: half away from zero (>= 0 here)
                v = int(p) if 0 <= p <= 100 else -1
            else:
                raise ValueError(mode)
            data[h - y - 1, x] = v
    return data


def static_layer_cost(occ):
    """nav2 StaticLayer::interpretValue (trinary_costmap false, track_unknown_space true)."""
    out = np.zeros(occ.shape, dtype=np.uint8)
    for idx, v in np.ndenumerate(occ):
        value = int(v) & 0xFF  # the int8 read as unsigned char
        if value == 255:
            out[idx] = 255  # NO_INFORMATION
        elif value >= 100:
            out[idx] = 254  # LETHAL_OBSTACLE
        else:
            out[idx] = int(value / 100.0 * 254)  # double -> unsigned char truncates
    return out


# --- writers ----------------------------------------------------------------------------

def write_pgm(path, grey, ascii_=False, comment=None, maxval=255):
    h, w = grey.shape
    head = ("P2" if ascii_ else "P5") + "\n"
    if comment:
        head += f"# {comment}\n"
    head += f"{w} {h}\n{maxval}\n"
    if ascii_:
        rows = [" ".join(str(int(v)) for v in row) for row in grey]
        path.write_bytes((head + "\n".join(rows) + "\n").encode())
    elif maxval > 255:
        path.write_bytes(head.encode() + grey.astype(">u2").tobytes())
    else:
        path.write_bytes(head.encode() + grey.astype(np.uint8).tobytes())


def write_png(path, pixels, colour_type):
    """Minimal PNG writer: 8-bit, colour type 0 (L), 2 (RGB), 4 (LA), 6 (RGBA)."""
    h, w = pixels.shape[:2]
    raw = b"".join(b"\x00" + pixels[y].astype(np.uint8).tobytes() for y in range(h))

    def chunk(tag, data):
        c = struct.pack(">I", len(data)) + tag + data
        return c + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, colour_type, 0, 0, 0)
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
    path.write_bytes(png)


def write_yaml(path, image, mode, negate, occ_th, free_th, resolution, origin, mode_line=True):
    lines = [
        f"image: {image}",
        f"resolution: {resolution!r}",
        f"origin: [{origin[0]!r}, {origin[1]!r}, 0.0]",
        f"negate: {1 if negate else 0}",
        f"occupied_thresh: {occ_th!r}",
        f"free_thresh: {free_th!r}",
    ]
    if mode_line:
        lines.append(f"mode: {mode}")
    path.write_text("# map_server map written by scripts/reference/map_server_fixtures.py\n" + "\n".join(lines) + "\n")


# --- fixtures ---------------------------------------------------------------------------

def main():
    OUT.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(13)
    cases = []
    # Every grey value once (16 x 16), plus a ramp that is not square, in several formats.
    all_values = np.arange(256, dtype=np.uint8).reshape(16, 16)
    formats = ["pgm", "pgm_ascii", "png_l", "png_la", "png_rgb", "png_rgba"]
    thresholds = [(0.65, 0.196), (0.9, 0.1), (0.5, 0.25)]
    n = 0
    for fmt in formats:
        for mode in ["trinary", "scale", "raw"]:
            for negate in [False, True]:
                occ_th, free_th = thresholds[n % len(thresholds)]
                n += 1
                name = f"{fmt}_{mode}_{'neg' if negate else 'pos'}"
                if fmt.startswith("pgm"):
                    grey = all_values if n % 2 else rng.integers(0, 256, size=(7, 11), dtype=np.uint8)
                    rgb = np.repeat(grey[:, :, None], 3, axis=2)
                    alpha = None
                    image = f"{name}.pgm"
                    write_pgm(OUT / image, grey, ascii_=(fmt == "pgm_ascii"))
                else:
                    h, w = (9, 13)
                    if fmt in ("png_l", "png_la"):
                        grey = rng.integers(0, 256, size=(h, w), dtype=np.uint8)
                        rgb = np.repeat(grey[:, :, None], 3, axis=2)
                    else:
                        rgb = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
                    alpha = None
                    if fmt in ("png_la", "png_rgba"):
                        alpha = np.where(rng.random((h, w)) < 0.7, 255, rng.integers(0, 256, size=(h, w))).astype(np.uint8)
                    image = f"{name}.png"
                    if fmt == "png_l":
                        write_png(OUT / image, rgb[:, :, 0], 0)
                    elif fmt == "png_la":
                        write_png(OUT / image, np.stack([rgb[:, :, 0], alpha], axis=2), 4)
                    elif fmt == "png_rgb":
                        write_png(OUT / image, rgb, 2)
                    else:
                        write_png(OUT / image, np.concatenate([rgb, alpha[:, :, None]], axis=2), 6)
                resolution = [0.05, 0.1, 0.2, 0.25][n % 4]
                origin = (round(float(rng.uniform(-20, 20)), 3), round(float(rng.uniform(-20, 20)), 3))
                # Leave `mode` out of a few trinary YAMLs: nav2's default.
                write_yaml(OUT / f"{name}.yaml", image, mode, negate, occ_th, free_th, resolution, origin,
                           mode_line=not (mode == "trinary" and n % 3 == 0))
                occ = occupancy_of_image(rgb, alpha, mode, negate, occ_th, free_th)
                cost = static_layer_cost(occ)
                cases.append({
                    "yaml": f"{name}.yaml",
                    "width": int(occ.shape[1]),
                    "height": int(occ.shape[0]),
                    "resolution": resolution,
                    "origin": list(origin),
                    "occupancy": occ.flatten().tolist(),
                    "costs": cost.flatten().tolist(),
                })
    # A TrackletMapper costmap export (raw, pixel = nav2 cost): read as costs in auto mode.
    costs = rng.integers(0, 256, size=(6, 10), dtype=np.uint8)
    write_pgm(OUT / "ours_costs.pgm", costs, comment="TrackletMapper costmap (nav2 costs, mode raw)")
    write_yaml(OUT / "ours_costs.yaml", "ours_costs.pgm", "raw", False, 0.65, 0.196, 0.2, (1.0, 2.0))
    cases.append({
        "yaml": "ours_costs.yaml", "width": 10, "height": 6, "resolution": 0.2, "origin": [1.0, 2.0],
        "occupancy": None, "costs": costs[::-1].flatten().tolist(),
    })

    # Bad inputs for the error tests.
    bad = OUT / "bad"
    bad.mkdir(exist_ok=True)
    ok_grey = np.full((4, 5), 254, dtype=np.uint8)
    write_pgm(bad / "ok.pgm", ok_grey)
    write_pgm(bad / "deep.pgm", ok_grey.astype(np.uint16) * 257, maxval=65535)
    base = "resolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    (bad / "yaw.yaml").write_text("image: ok.pgm\n" + base.replace("[0.0, 0.0, 0.0]", "[0.0, 0.0, 0.5]"))
    (bad / "nan_origin.yaml").write_text("image: ok.pgm\n" + base.replace("[0.0, 0.0, 0.0]", "[.nan, 0.0, 0.0]"))
    (bad / "no_resolution.yaml").write_text("image: ok.pgm\n" + base.replace("resolution: 0.1\n", ""))
    (bad / "deep.yaml").write_text("image: deep.pgm\n" + base)
    (bad / "two_origin.yaml").write_text("image: ok.pgm\n" + base.replace("[0.0, 0.0, 0.0]", "[0.0, 0.0]"))

    (OUT / "expected.json").write_text(json.dumps({"cases": cases}, separators=(",", ":")) + "\n")
    print(f"{len(cases)} map_server fixtures -> {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
