#!/usr/bin/env python3
"""The outside reader for scripts/bench-import.sh: `rosbags` opens BAG (a ROS 1 .bag or a
rosbag2 directory), reads every message and deserialises it into Python objects (numpy
arrays for images and clouds). Prints the seconds that took, process start to end."""
import pathlib
import sys
import time

START = time.perf_counter()
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402


def main():
    path = pathlib.Path(sys.argv[1])
    store = get_typestore(Stores.ROS2_HUMBLE)
    n = 0
    with AnyReader([path], default_typestore=store) as reader:
        for connection, _t, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            n += 1
    assert n > 0, path
    print(f"{time.perf_counter() - START:.4f}")


if __name__ == "__main__":
    main()
