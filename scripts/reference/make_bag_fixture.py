#!/usr/bin/env python3
"""A small ROS 2 bag (rosbag2, MCAP storage) written by an outside writer (`rosbags`), for
host/tests/import_bag.rs (issue 15): host/tests/fixtures/bag/city/{metadata.yaml,city.mcap}.

Topics (ROS 2 Humble types), stamps from t0 = 1700000000.0:
  /camera/image_raw      sensor_msgs/Image, 16×12, frames in rgb8, bgr8, mono8, rgb8 (one
                         big-endian CDR message, one with row padding: step > width·3), 5 Hz
  /camera/compressed     sensor_msgs/CompressedImage, PNG, 2 frames
  /camera/camera_info    sensor_msgs/CameraInfo, plumb_bob
  /points                sensor_msgs/PointCloud2, fields in the order intensity, z, pad, x, y
                         (point_step 20, offsets not in x-y-z order), 3 scans at 10 Hz, one
                         big-endian; one point is NaN (dropped on import)
  /points_noxyz          sensor_msgs/PointCloud2 without a z field (an error case)
  /camera/yuv            sensor_msgs/Image in yuv422 (an error case)
  /tf_static             base_link → lidar_link; base_link → camera_link → camera_optical
  /tf                    odom → base_link (the robot's motion; not an extrinsic)
  /odom                  nav_msgs/Odometry odom → base_link at 10 Hz
  /pose                  geometry_msgs/PoseStamped (the same motion, 2 Hz)
Then scripts/reference/read_bag_rosbags.py reads it back into expected.json.
Run: .venv/bin/python scripts/reference/make_bag_fixture.py
"""
import math
import pathlib
import shutil

import cv2
import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

OUT = pathlib.Path("host/tests/fixtures/bag/city")
T0 = 1_700_000_000.0
W, H = 16, 12
ts = get_typestore(Stores.ROS2_HUMBLE)
M = ts.types
Header = M["std_msgs/msg/Header"]
Time = M["builtin_interfaces/msg/Time"]


def stamp(t):
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=int(round((t - sec) * 1e9)))


def header(t, frame):
    return Header(stamp=stamp(t), frame_id=frame)


def quat_yaw(yaw):
    return M["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def tf(t, parent, child, xyz, q):
    return M["geometry_msgs/msg/TransformStamped"](
        header=header(t, parent), child_frame_id=child,
        transform=M["geometry_msgs/msg/Transform"](translation=M["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]), rotation=q))


def robot(t):
    """odom_from_base: 1 m/s forward while turning at 0.2 rad/s."""
    yaw = 0.2 * t
    return (math.sin(yaw) / 0.2, (1 - math.cos(yaw)) / 0.2, 0.0), yaw


def image_msg(t, i, rng, encoding, pad=0):
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    if encoding == "mono8":
        px = rng.integers(0, 256, (H, W), dtype=np.uint8)
        rows, ch = px, 1
    elif encoding == "bgr8":
        rows, ch = rgb[:, :, ::-1], 3
    else:
        rows, ch = rgb, 3
    step = W * ch + pad
    data = np.zeros((H, step), np.uint8)
    data[:, : W * ch] = rows.reshape(H, W * ch)
    return M["sensor_msgs/msg/Image"](header=header(t, "camera_optical"), height=H, width=W, encoding=encoding,
                                      is_bigendian=0, step=step, data=data.flatten())


def cloud_msg(t, rng, n, fields, big_endian, nan_at=None):
    pf = M["sensor_msgs/msg/PointField"]
    layout = {"intensity": 0, "z": 4, "x": 12, "y": 16}  # 8..12 is padding
    point_step = 20
    xyz = rng.uniform(-10, 10, (n, 3)).astype(np.float32)
    xyz[:, :2] = rng.uniform(-6, 6, (n, 2))
    xyz[:, 2] = -1.2 + rng.uniform(-0.03, 0.03, n)  # flat ground: the LiDAR is 1.2 m up
    inten = rng.uniform(0, 1, n).astype(np.float32)
    if nan_at is not None:
        xyz[nan_at] = np.nan
    buf = np.zeros((n, point_step), np.uint8)
    dt = ">f4" if big_endian else "<f4"
    cols = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "intensity": inten}
    for name in fields:
        off = layout[name]
        buf[:, off:off + 4] = cols[name].astype(dt).view(np.uint8).reshape(n, 4)
    return M["sensor_msgs/msg/PointCloud2"](
        header=header(t, "lidar_link"), height=1, width=n,
        fields=[pf(name=name, offset=layout[name], datatype=7, count=1) for name in fields],
        is_bigendian=big_endian, point_step=point_step, row_step=point_step * n, data=buf.flatten(), is_dense=False)


def main():
    if OUT.exists():
        shutil.rmtree(OUT)
    rng = np.random.default_rng(5)
    msgs = []  # (topic, type, t, msg, little_endian)
    for i in range(4):
        t = T0 + 0.05 + 0.2 * i
        enc = ["rgb8", "bgr8", "mono8", "rgb8"][i]
        msgs.append(("/camera/image_raw", "sensor_msgs/msg/Image", t, image_msg(t, i, rng, enc, pad=4 if i == 3 else 0), i != 1))
    for i in range(2):
        t = T0 + 0.07 + 0.2 * i
        rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        msgs.append(("/camera/compressed", "sensor_msgs/msg/CompressedImage", t,
                     M["sensor_msgs/msg/CompressedImage"](header=header(t, "camera_optical"), format="rgb8; png compressed bgr8",
                                                          data=np.frombuffer(png.tobytes(), np.uint8)), True))
    roi = M["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    info = M["sensor_msgs/msg/CameraInfo"](
        header=header(T0 + 0.05, "camera_optical"), height=H, width=W, distortion_model="plumb_bob",
        d=np.array([-0.1, 0.02, 0.001, -0.002, 0.0]), k=np.array([20.0, 0, 7.5, 0, 21.0, 5.5, 0, 0, 1]),
        r=np.eye(3).flatten(), p=np.array([20.0, 0, 7.5, 0, 0, 21.0, 5.5, 0, 0, 0, 1, 0]), binning_x=0, binning_y=0, roi=roi)
    msgs.append(("/camera/camera_info", "sensor_msgs/msg/CameraInfo", T0 + 0.05, info, True))
    for i in range(3):
        t = T0 + 0.02 + 0.1 * i
        msgs.append(("/points", "sensor_msgs/msg/PointCloud2", t,
                     cloud_msg(t, rng, 300, ["intensity", "z", "x", "y"], i == 2, nan_at=7 if i == 0 else None), i != 2))
    msgs.append(("/points_noxyz", "sensor_msgs/msg/PointCloud2", T0 + 0.1, cloud_msg(T0 + 0.1, rng, 5, ["intensity", "x", "y"], False), True))
    msgs.append(("/camera/yuv", "sensor_msgs/msg/Image", T0 + 0.1,
                 M["sensor_msgs/msg/Image"](header=header(T0 + 0.1, "camera_optical"), height=H, width=W, encoding="yuv422",
                                            is_bigendian=0, step=W * 2, data=np.zeros(W * H * 2, np.uint8)), True))
    TF = M["tf2_msgs/msg/TFMessage"]
    c = math.sqrt(0.5)
    # camera_link (x forward) → optical (x right, y down, z forward): q = (-0.5, 0.5, -0.5, 0.5)
    optical = M["geometry_msgs/msg/Quaternion"](x=-0.5, y=0.5, z=-0.5, w=0.5)
    msgs.append(("/tf_static", "tf2_msgs/msg/TFMessage", T0, TF(transforms=[
        tf(T0, "base_link", "lidar_link", (0.1, 0.0, 1.2), quat_yaw(0.05)),
        tf(T0, "base_link", "camera_link", (0.3, 0.02, 1.0), M["geometry_msgs/msg/Quaternion"](x=0.0, y=math.sin(0.1), z=0.0, w=math.cos(0.1))),
    ]), True))
    msgs.append(("/tf_static", "tf2_msgs/msg/TFMessage", T0, TF(transforms=[tf(T0, "camera_link", "camera_optical", (0.0, 0.0, 0.0), optical)]), False))
    for i in range(12):
        t = T0 + 0.1 * i
        (x, y, z), yaw = robot(t - T0)
        pose = M["geometry_msgs/msg/Pose"](position=M["geometry_msgs/msg/Point"](x=x, y=y, z=z), orientation=quat_yaw(yaw))
        odo = M["nav_msgs/msg/Odometry"](
            header=header(t, "odom"), child_frame_id="base_link",
            pose=M["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=M["geometry_msgs/msg/TwistWithCovariance"](twist=M["geometry_msgs/msg/Twist"](
                linear=M["geometry_msgs/msg/Vector3"](x=1.0, y=0.0, z=0.0), angular=M["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.2)),
                covariance=np.zeros(36)))
        msgs.append(("/odom", "nav_msgs/msg/Odometry", t, odo, i % 3 != 1))
        msgs.append(("/tf", "tf2_msgs/msg/TFMessage", t, TF(transforms=[tf(t, "odom", "base_link", (x, y, z), quat_yaw(yaw))]), True))
        if i % 5 == 0:
            msgs.append(("/pose", "geometry_msgs/msg/PoseStamped", t, M["geometry_msgs/msg/PoseStamped"](header=header(t, "odom"), pose=pose), True))
    msgs.sort(key=lambda m: m[2])
    with Writer(OUT, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for topic, typ, t, msg, le in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=ts)
            writer.write(conns[topic], int(round(t * 1e9)), bytes(ts.serialize_cdr(msg, typ, little_endian=le)))
    print("wrote", OUT, sorted(p.name for p in OUT.iterdir()))


if __name__ == "__main__":
    main()
