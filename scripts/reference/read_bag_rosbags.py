#!/usr/bin/env python3
"""Reads host/tests/fixtures/bag/city back with `rosbags` (its own CDR deserializer) and
writes what the importer must produce into host/tests/fixtures/bag/expected.json:
header stamps, images as 8-bit RGB (bgr8 swapped, mono8 replicated, row padding dropped;
PNG decoded with cv2), the CameraInfo intrinsics, point clouds as finite (x, y, z,
intensity) float32 in field order-independent form, every /tf_static transform, and the
/odom and /pose poses. Run after make_bag_fixture.py:
  .venv/bin/python scripts/reference/read_bag_rosbags.py
"""
import json
import pathlib

import cv2
import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

BAG = pathlib.Path("host/tests/fixtures/bag/city")
ts = get_typestore(Stores.ROS2_HUMBLE)


def t(h):
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def rgb_of(msg):
    ch = {"rgb8": 3, "bgr8": 3, "mono8": 1}[msg.encoding]
    rows = np.asarray(msg.data, np.uint8).reshape(msg.height, msg.step)[:, : msg.width * ch]
    px = rows.reshape(msg.height, msg.width, ch)
    if msg.encoding == "bgr8":
        px = px[:, :, ::-1]
    if msg.encoding == "mono8":
        px = np.repeat(px, 3, axis=2)
    return px


def cloud_of(msg):
    fields = {f.name: f.offset for f in msg.fields}
    dt = ">f4" if msg.is_bigendian else "<f4"
    raw = np.asarray(msg.data, np.uint8).reshape(-1, msg.point_step)
    col = lambda name: raw[:, fields[name]:fields[name] + 4].copy().view(dt).astype(np.float32).ravel()
    pts = np.stack([col("x"), col("y"), col("z"), col("intensity")], axis=1)
    return pts[np.isfinite(pts).all(axis=1)]


def main():
    out = {"images": [], "compressed": [], "clouds": [], "tf_static": [], "odom": [], "pose": []}
    with Reader(BAG) as reader:
        out["topics"] = {c.topic: c.msgtype for c in reader.connections}
        for conn, _, raw in reader.messages():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == "/camera/image_raw":
                out["images"].append({"t": t(msg.header), "encoding": msg.encoding, "rgb": rgb_of(msg).flatten().tolist()})
            elif conn.topic == "/camera/compressed":
                bgr = cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_COLOR)
                out["compressed"].append({"t": t(msg.header), "rgb": bgr[:, :, ::-1].flatten().tolist()})
            elif conn.topic == "/camera/camera_info":
                out["camera_info"] = {"width": msg.width, "height": msg.height, "model": msg.distortion_model,
                                      "k": list(msg.k), "d": list(msg.d), "frame": msg.header.frame_id}
            elif conn.topic == "/points":
                out["clouds"].append({"t": t(msg.header), "frame": msg.header.frame_id,
                                      "points": [[float(v) for v in p] for p in cloud_of(msg)]})
            elif conn.topic == "/tf_static":
                for tr in msg.transforms:
                    q, v = tr.transform.rotation, tr.transform.translation
                    out["tf_static"].append({"parent": tr.header.frame_id, "child": tr.child_frame_id,
                                             "translation": [v.x, v.y, v.z], "rotation_xyzw": [q.x, q.y, q.z, q.w]})
            elif conn.topic in ("/odom", "/pose"):
                p = msg.pose.pose if conn.topic == "/odom" else msg.pose
                out[conn.topic[1:]].append({"t": t(msg.header), "translation": [p.position.x, p.position.y, p.position.z],
                                            "rotation_xyzw": [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]})
    (BAG.parent / "expected.json").write_text(json.dumps(out))
    print({k: len(v) if isinstance(v, list) else v for k, v in out.items() if k != "camera_info"})


if __name__ == "__main__":
    main()
