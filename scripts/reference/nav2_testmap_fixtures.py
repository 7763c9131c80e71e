#!/usr/bin/env python3
"""nav2's own map_server test map in every image format nav2 reads, for
host/tests/plan_reference.rs `nav2_testmap_loads_in_every_image_format` (issue 35).

host/tests/fixtures/plan/map_server/nav2/ holds nav2's `nav2_map_server/test/`
testmap.{png,bmp,pgm,yaml} as they are in ros-navigation/navigation2 (commit
a3a97043ee93d92fe8d70ec56d183933169beb1c; BSD/Apache-2.0, Willow Garage / nav2 authors).
This script adds what nav2 does not ship:

* testmap.jpg — testmap.png written as a grey JPEG (quality 95) by OpenCV, checked here
  to decode (OpenCV's libjpeg) to the same trinary cells as the PNG;
* testmap_{png,bmp,pgm,jpg}.yaml — testmap.yaml with each image and yaw 0 (testmap.yaml
  itself has yaw 1.0, which we refuse: the planner needs an axis-aligned grid);
* expected.json — nav2's expected OccupancyGrid, `g_valid_image_content` of
  nav2_map_server/test/test_constants.cpp (row 0 = bottom), transcribed.

Run: .venv/bin/python scripts/reference/nav2_testmap_fixtures.py
"""
import json
import pathlib

import cv2
import numpy as np

DIR = pathlib.Path("host/tests/fixtures/plan/map_server/nav2")

# test_constants.cpp, g_valid_image_content (row-major, lower-left pixel first).
NAV2_CELLS = [
    0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
    100, 100, 100, 100, 0, 0, 100, 100, 100, 0,
    100, 100, 100, 100, 0, 0, 100, 100, 100, 0,
    100, 0, 0, 0, 0, 0, 0, 0, 0, 0,
    100, 0, 0, 0, 0, 0, 0, 0, 0, 0,
    100, 0, 0, 0, 0, 0, 100, 100, 0, 0,
    100, 0, 0, 0, 0, 0, 100, 100, 0, 0,
    100, 0, 0, 0, 0, 0, 100, 100, 0, 0,
    100, 0, 0, 0, 0, 0, 100, 100, 0, 0,
    100, 0, 0, 0, 0, 0, 0, 0, 0, 0,
]


def trinary(grey, occupied=0.65, free=0.196):
    """nav2 loadMapFromFile, trinary mode, negate 0; row 0 of the result = bottom."""
    occ = 1.0 - grey.astype(float) / 255.0
    cells = np.where(occ > occupied, 100, np.where(occ < free, 0, -1))
    return cells[::-1].reshape(-1).tolist()


def main():
    grey = cv2.imread(str(DIR / "testmap.png"), cv2.IMREAD_GRAYSCALE)
    assert trinary(grey) == NAV2_CELLS, "testmap.png is nav2's map"
    cv2.imwrite(str(DIR / "testmap.jpg"), grey, [cv2.IMWRITE_JPEG_QUALITY, 95])
    back = cv2.imread(str(DIR / "testmap.jpg"), cv2.IMREAD_GRAYSCALE)
    assert trinary(back) == NAV2_CELLS, "the JPEG decodes to nav2's cells"
    yaml = (DIR / "testmap.yaml").read_text()
    assert "origin: [2.0, 3.0, 1.0]" in yaml
    for ext in ["png", "bmp", "pgm", "jpg"]:
        text = yaml.replace('"testmap.png"', f'"testmap.{ext}"').replace("[2.0, 3.0, 1.0]", "[2.0, 3.0, 0.0]")
        (DIR / f"testmap_{ext}.yaml").write_text(text)
    expected = {"source": "nav2_map_server/test/test_constants.cpp g_valid_image_content",
                "width": 10, "height": 10, "resolution": 0.1, "origin": [2.0, 3.0], "occupancy": NAV2_CELLS,
                "jpeg_max_abs_error": int(np.abs(back.astype(int) - grey.astype(int)).max())}
    (DIR / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")
    print("wrote", sorted(p.name for p in DIR.iterdir()))


if __name__ == "__main__":
    main()
