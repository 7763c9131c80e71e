#!/usr/bin/env python3
"""One synthetic recording written by an outside writer (`rosbags`) in every bag format
`trackletmapper import bag` reads, for host/tests/import_bag_formats.rs (issue 35).

The source is host/tests/fixtures/bag/formats/source/, a run of the tiny world beside it
(`trackletmapper synth --world host/tests/fixtures/bag/formats/world.toml --out DIR`,
then DIR/source without gt/ and pictures/). Each bag carries it as a robot would:

  /camera/image_raw    sensor_msgs/Image rgb8 (the frames, bit-exact), frame camera_optical
  /camera/compressed   sensor_msgs/CompressedImage: the recording's PNG files as they are
  /camera/camera_info  sensor_msgs/CameraInfo, plumb_bob with the recording's distortion
  /velodyne_points     sensor_msgs/PointCloud2, float32 x y z intensity (the scans, exact)
  /odom                nav_msgs/Odometry odom -> base_link at the pose times
  /pose                geometry_msgs/PoseStamped: the same poses
  /tf_static           base_link -> camera_optical and base_link -> velodyne

stamped from T0 = 1700000000.0 s plus the recording's times, rounded to whole nanoseconds.
Written to host/tests/fixtures/bag/formats/:

  ros1-plain.bag, ros1-bz2.bag, ros1-lz4.bag   ROS 1 bag format 2.0 (small chunks, so each
                                               bag has several), Noetic types
  sqlite3/, sqlite3-zstd-file/,                rosbag2 SQLite storage: plain, the .db3 file
  sqlite3-zstd-message/                        zstd-compressed, each message zstd-compressed
  mcap-zstd-chunks/, mcap-zstd-message/        rosbag2 MCAP storage: zstd chunks (rosbags'
                                               "storage" mode), each message compressed
  mcap-lz4-chunks.mcap                         one MCAP file with lz4 chunks, written by the
                                               `mcap` package (schemas: rosbags' msgdefs)

Run: .venv/bin/python scripts/reference/make_bag_formats_fixture.py
(`--source REC --out DIR` writes the same eight bags of any recording: scripts/bench-import.sh)
"""
import argparse
import pathlib
import shutil
import tomllib

import cv2
import numpy as np
from mcap.writer import CompressionType, Writer as McapWriter
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

ROOT = pathlib.Path("host/tests/fixtures/bag/formats")
T0_NS = 1_700_000_000 * 10**9


def read_times(path):
    return [float(line) for line in path.read_text().split() if line.strip()]


def read_recording(source):
    calib = tomllib.loads((source / "calibration.toml").read_text())
    poses = []
    for line in (source / "poses.txt").read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        t, x, y, z, qx, qy, qz, qw = map(float, line.split())
        poses.append((t, (x, y, z), (qx, qy, qz, qw)))
    cam_t = read_times(source / "camera/timestamps.txt")
    lidar_t = read_times(source / "lidar/timestamps.txt")
    images = [cv2.cvtColor(cv2.imread(str(source / f"camera/images/{i:06}.png")), cv2.COLOR_BGR2RGB) for i in range(len(cam_t))]
    pngs = [(source / f"camera/images/{i:06}.png").read_bytes() for i in range(len(cam_t))]
    scans = [np.fromfile(source / f"lidar/scans/{i:06}.bin", dtype="<f4").reshape(-1, 4) for i in range(len(lidar_t))]
    return calib, poses, cam_t, images, pngs, lidar_t, scans


def stamp_ns(t):
    return T0_NS + int(round(t * 1e9))


class Messages:
    """Builds the messages in one typestore (ROS 2 Humble or ROS 1 Noetic)."""

    def __init__(self, store):
        self.ts = get_typestore(store)
        self.ros1 = store == Stores.ROS1_NOETIC
        if self.ros1:
            # rosbags' Noetic store lacks tf2_msgs; its definition, as in ros/geometry2.
            self.ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
        self.m = self.ts.types

    def header(self, ns, frame):
        h = dict(stamp=self.m["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)
        if self.ros1:
            h["seq"] = 0
        return self.m["std_msgs/msg/Header"](**h)

    def quat(self, q):
        return self.m["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])

    def vec(self, v, kind="Vector3"):
        return self.m[f"geometry_msgs/msg/{kind}"](x=v[0], y=v[1], z=v[2])

    def image(self, ns, rgb):
        h, w, _ = rgb.shape
        return self.m["sensor_msgs/msg/Image"](header=self.header(ns, "camera_optical"), height=h, width=w, encoding="rgb8",
                                               is_bigendian=0, step=w * 3, data=rgb.reshape(-1).copy())

    def camera_info(self, ns, cam):
        roi = self.m["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        k = np.array([cam["fx"], 0, cam["cx"], 0, cam["fy"], cam["cy"], 0, 0, 1], float)
        p = np.array([cam["fx"], 0, cam["cx"], 0, 0, cam["fy"], cam["cy"], 0, 0, 0, 1, 0], float)
        fields = dict(header=self.header(ns, "camera_optical"), height=cam["height"], width=cam["width"],
                      distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi)
        # ROS 1 names the matrices D, K, R, P; ROS 2 d, k, r, p.
        names = ["D", "K", "R", "P"] if self.ros1 else ["d", "k", "r", "p"]
        values = [np.array(cam["distortion"], float), k, np.eye(3).reshape(-1), p]
        fields.update(dict(zip(names, values)))
        return self.m["sensor_msgs/msg/CameraInfo"](**fields)

    def compressed(self, ns, png):
        return self.m["sensor_msgs/msg/CompressedImage"](header=self.header(ns, "camera_optical"), format="png",
                                                         data=np.frombuffer(png, np.uint8))

    def pose_stamped(self, ns, xyz, q):
        pose = self.m["geometry_msgs/msg/Pose"](position=self.vec(xyz, "Point"), orientation=self.quat(q))
        return self.m["geometry_msgs/msg/PoseStamped"](header=self.header(ns, "odom"), pose=pose)

    def cloud(self, ns, pts):
        pf = self.m["sensor_msgs/msg/PointField"]
        n = len(pts)
        return self.m["sensor_msgs/msg/PointCloud2"](
            header=self.header(ns, "velodyne"), height=1, width=n,
            fields=[pf(name=name, offset=4 * i, datatype=7, count=1) for i, name in enumerate(["x", "y", "z", "intensity"])],
            is_bigendian=False, point_step=16, row_step=16 * n, data=pts.astype("<f4").view(np.uint8).reshape(-1).copy(),
            is_dense=True)

    def odometry(self, ns, xyz, q):
        pose = self.m["geometry_msgs/msg/Pose"](position=self.vec(xyz, "Point"), orientation=self.quat(q))
        zero = self.vec((0.0, 0.0, 0.0))
        return self.m["nav_msgs/msg/Odometry"](
            header=self.header(ns, "odom"), child_frame_id="base_link",
            pose=self.m["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=self.m["geometry_msgs/msg/TwistWithCovariance"](
                twist=self.m["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36)))

    def tf_static(self, ns, calib):
        def edge(child, e):
            return self.m["geometry_msgs/msg/TransformStamped"](
                header=self.header(ns, "base_link"), child_frame_id=child,
                transform=self.m["geometry_msgs/msg/Transform"](translation=self.vec(e["translation"]),
                                                                rotation=self.quat(e["rotation_xyzw"])))
        return self.m["tf2_msgs/msg/TFMessage"](transforms=[edge("camera_optical", calib["base_from_camera"]),
                                                            edge("velodyne", calib["base_from_lidar"])])

    def all(self, recording):
        """(topic, type, stamp_ns, message), in stamp order."""
        calib, poses, cam_t, images, pngs, lidar_t, scans = recording
        t0 = stamp_ns(poses[0][0])
        out = [("/tf_static", "tf2_msgs/msg/TFMessage", t0, self.tf_static(t0, calib)),
               ("/camera/camera_info", "sensor_msgs/msg/CameraInfo", stamp_ns(cam_t[0]), self.camera_info(stamp_ns(cam_t[0]), calib["camera"]))]
        out += [("/camera/image_raw", "sensor_msgs/msg/Image", stamp_ns(t), self.image(stamp_ns(t), img)) for t, img in zip(cam_t, images)]
        out += [("/velodyne_points", "sensor_msgs/msg/PointCloud2", stamp_ns(t), self.cloud(stamp_ns(t), pts)) for t, pts in zip(lidar_t, scans)]
        out += [("/camera/compressed", "sensor_msgs/msg/CompressedImage", stamp_ns(t), self.compressed(stamp_ns(t), png)) for t, png in zip(cam_t, pngs)]
        out += [("/odom", "nav_msgs/msg/Odometry", stamp_ns(t), self.odometry(stamp_ns(t), xyz, q)) for t, xyz, q in poses]
        out += [("/pose", "geometry_msgs/msg/PoseStamped", stamp_ns(t), self.pose_stamped(stamp_ns(t), xyz, q)) for t, xyz, q in poses]
        return sorted(out, key=lambda m: m[2])


def write_ros1(path, recording, compression):
    msgs = Messages(Stores.ROS1_NOETIC)
    path.unlink(missing_ok=True)
    writer = Ros1Writer(path)
    if compression is not None:
        writer.set_compression(compression)
    writer.chunk_threshold = 16 * 1024  # several chunks even in the small fixture
    with writer:
        conns = {}
        for topic, typ, ns, msg in msgs.all(recording):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=msgs.ts, latching=int(topic == "/tf_static"))
            writer.write(conns[topic], ns, bytes(msgs.ts.serialize_ros1(msg, typ)))


def write_ros2(path, recording, storage, mode):
    msgs = Messages(Stores.ROS2_HUMBLE)
    if path.exists():
        shutil.rmtree(path)
    writer = Writer(path, version=8, storage_plugin=storage)
    if mode is not None:
        writer.set_compression(mode, CompressionFormat.ZSTD)
    with writer:
        conns = {}
        for topic, typ, ns, msg in msgs.all(recording):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=msgs.ts)
            writer.write(conns[topic], ns, bytes(msgs.ts.serialize_cdr(msg, typ)))


def write_mcap_lz4(path, recording):
    """A plain MCAP file (no rosbag2 directory) with lz4-compressed chunks."""
    msgs = Messages(Stores.ROS2_HUMBLE)
    with open(path, "wb") as f:
        writer = McapWriter(f, chunk_size=16 * 1024, compression=CompressionType.LZ4)
        writer.start(profile="ros2", library="make_bag_formats_fixture.py")
        channels = {}
        for topic, typ, ns, msg in msgs.all(recording):
            if topic not in channels:
                msgdef, _ = msgs.ts.generate_msgdef(typ, ros_version=2)
                schema = writer.register_schema(typ, "ros2msg", msgdef.encode())
                channels[topic] = writer.register_channel(topic, "cdr", schema)
            writer.add_message(channels[topic], log_time=ns, data=bytes(msgs.ts.serialize_cdr(msg, typ)), publish_time=ns)
        writer.finish()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--source", type=pathlib.Path, default=ROOT / "source", help="recording directory")
    ap.add_argument("--out", type=pathlib.Path, default=ROOT, help="where the bags go")
    args = ap.parse_args()
    recording = read_recording(args.source)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    C1 = Ros1Writer.CompressionFormat
    write_ros1(out / "ros1-plain.bag", recording, None)
    write_ros1(out / "ros1-bz2.bag", recording, C1.BZ2)
    write_ros1(out / "ros1-lz4.bag", recording, C1.LZ4)
    write_ros2(out / "sqlite3", recording, StoragePlugin.SQLITE3, None)
    write_ros2(out / "sqlite3-zstd-file", recording, StoragePlugin.SQLITE3, CompressionMode.FILE)
    write_ros2(out / "sqlite3-zstd-message", recording, StoragePlugin.SQLITE3, CompressionMode.MESSAGE)
    write_ros2(out / "mcap-zstd-chunks", recording, StoragePlugin.MCAP, CompressionMode.STORAGE)
    write_ros2(out / "mcap-zstd-message", recording, StoragePlugin.MCAP, CompressionMode.MESSAGE)
    write_mcap_lz4(out / "mcap-lz4-chunks.mcap", recording)
    for p in sorted(out.iterdir()):
        size = sum(f.stat().st_size for f in p.rglob("*")) if p.is_dir() else p.stat().st_size
        print(f"{p}: {size} bytes")


if __name__ == "__main__":
    main()
