#!/usr/bin/env python3
"""Outside reader of `trackletmapper export mcap` files (host/tests/export_mcap.rs runs it).

Reads the MCAP with the `mcap` package (its own reader, CRCs checked) and decodes every
message with Foxglove's *published* protobuf definitions (`foxglove-schemas-protobuf`), not
with the schema the file carries:

* every schema is `protobuf` and named `foxglove.<Name>`; the FileDescriptorSet in the file
  must describe exactly the published message (every field's name, number, type, label and
  message / enum type, recursively, and every enum value): a schema the writer made up or
  changed fails here;
* every message parses with the published class and leaves no unknown fields; publish time
  = log time; every header timestamp in it (the message's, each transform's, entity's,
  deletion's) equals its log time;
* payloads are consistent: images decode (cv2) to their stated format, point clouds and
  grids have whole strides and the fields they declare.

Prints JSON: header, metadata, and per topic the schema, encodings, message count, first /
last / every log time (ns), frame ids, and per-type details (image sizes, points per cloud,
grid geometry and fields, entity ids). With --picture OUT.png it writes one decoded message
as a picture: a CompressedImage as it decodes, a Grid rendered north up from its
red/green/blue/alpha fields (else its first field in grey).

  .venv/bin/python scripts/reference/read_export_mcap.py FILE.mcap [--picture OUT.png]
      [--picture-topic /camera/labels] [--picture-index N]
"""
import argparse
import importlib
import json
import sys

import cv2
import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool
from google.protobuf.unknown_fields import UnknownFieldSet
from mcap.reader import make_reader

NUMERIC = {1: "u1", 2: "i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<f4", 8: "<f8"}


def published(name):
    """The published class of `foxglove.Name`."""
    short = name.split(".", 1)[1]
    module = importlib.import_module(f"foxglove_schemas_protobuf.{short}_pb2")
    return getattr(module, short)


def describe(desc, seen=None):
    """A comparable description of a message descriptor and everything it uses."""
    seen = {} if seen is None else seen
    if desc.full_name in seen:
        return seen
    fields = []
    seen[desc.full_name] = fields
    for f in sorted(desc.fields, key=lambda f: f.number):
        kind = f.type
        ref = ""
        if f.message_type is not None:
            ref = f.message_type.full_name
            describe(f.message_type, seen)
        elif f.enum_type is not None:
            ref = f.enum_type.full_name + str(sorted((v.name, v.number) for v in f.enum_type.values))
        fields.append((f.name, f.number, kind, f.is_repeated, ref))
    return seen


def embedded(schema):
    """The message descriptor the file's FileDescriptorSet gives for `schema.name`."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return pool.FindMessageTypeByName(schema.name)


def ns(ts):
    return ts.seconds * 1_000_000_000 + ts.nanos


def stamps(msg):
    """Every header timestamp in a decoded message (ns)."""
    out = []
    if "timestamp" in msg.DESCRIPTOR.fields_by_name and msg.HasField("timestamp"):
        out.append(ns(msg.timestamp))
    for name in ("transforms", "entities", "deletions"):
        if name in msg.DESCRIPTOR.fields_by_name:
            for sub in getattr(msg, name):
                out.extend(stamps(sub))
    return out


def frame_ids(msg):
    out = set()
    for name in ("frame_id", "parent_frame_id", "child_frame_id"):
        if name in msg.DESCRIPTOR.fields_by_name and getattr(msg, name):
            out.add(getattr(msg, name))
    for name in ("transforms", "entities"):
        if name in msg.DESCRIPTOR.fields_by_name:
            for sub in getattr(msg, name):
                out |= frame_ids(sub)
    return out


def grid_array(msg):
    rows = len(msg.data) // msg.row_stride
    raw = np.frombuffer(msg.data, np.uint8).reshape(rows, msg.row_stride)[:, : msg.column_count * msg.cell_stride]
    cells = raw.reshape(rows, msg.column_count, msg.cell_stride)
    out = {}
    for f in msg.fields:
        dt = np.dtype(NUMERIC[f.type])
        out[f.name] = cells[:, :, f.offset : f.offset + dt.itemsize].copy().view(dt)[:, :, 0]
    return out


def picture(schema_name, msg):
    if schema_name == "foxglove.CompressedImage":
        return cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
    if schema_name == "foxglove.Grid":
        f = grid_array(msg)
        if all(k in f for k in ("red", "green", "blue", "alpha")):
            img = np.dstack([f["blue"], f["green"], f["red"]]).astype(np.uint8)
            img[f["alpha"] == 0] = 0
        else:
            v = next(iter(f.values())).astype(np.float64)
            ok = np.isfinite(v)
            lo, hi = (v[ok].min(), v[ok].max()) if ok.any() else (0.0, 1.0)
            g = np.where(ok, 30 + 225 * (v - lo) / max(hi - lo, 1e-9), 0).astype(np.uint8)
            img = np.dstack([g, g, g])
        img = img[::-1]  # row 0 is the south edge: north up
        k = max(1, min(8, 800 // max(img.shape[:2])))
        return cv2.resize(img, (img.shape[1] * k, img.shape[0] * k), interpolation=cv2.INTER_NEAREST)
    raise SystemExit(f"no picture for a {schema_name} message")


def fail(text):
    print(f"read_export_mcap: {text}", file=sys.stderr)
    sys.exit(1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mcap")
    ap.add_argument("--picture")
    ap.add_argument("--picture-topic", default=None)
    ap.add_argument("--picture-index", type=int, default=0)
    args = ap.parse_args()

    channels = {}
    checked = {}
    shot = None
    with open(args.mcap, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        topics = {c.topic for c in summary.channels.values()}
        pic_topic = args.picture_topic or ("/camera/labels" if "/camera/labels" in topics else "/camera/image")
        seen_index = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if schema is None or schema.encoding != "protobuf" or not schema.name.startswith("foxglove."):
                fail(f"{channel.topic}: schema {schema and schema.name!r} is not a Foxglove protobuf schema")
            if channel.message_encoding != "protobuf":
                fail(f"{channel.topic}: message encoding {channel.message_encoding!r}, expected protobuf")
            cls = published(schema.name)
            if schema.id not in checked:
                mine, theirs = describe(embedded(schema)), describe(cls.DESCRIPTOR)
                if mine != theirs:
                    diff = {k: (mine.get(k), theirs.get(k)) for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k)}
                    fail(f"{schema.name}: the file's schema differs from the published one: {diff}")
                checked[schema.id] = schema.name
            msg = cls.FromString(message.data)
            if len(UnknownFieldSet(msg)) != 0:
                fail(f"{channel.topic}: message at {message.log_time} has fields the published {schema.name} lacks")
            if message.publish_time != message.log_time:
                fail(f"{channel.topic}: publish time {message.publish_time} != log time {message.log_time}")
            bad = [s for s in stamps(msg) if s != message.log_time]
            if bad:
                fail(f"{channel.topic}: header timestamps {bad[:3]} differ from the log time {message.log_time}")

            c = channels.setdefault(
                channel.topic,
                {
                    "schema": schema.name,
                    "schema_encoding": schema.encoding,
                    "message_encoding": channel.message_encoding,
                    "count": 0,
                    "log_times": [],
                    "frame_ids": set(),
                },
            )
            c["count"] += 1
            c["log_times"].append(message.log_time)
            c["frame_ids"] |= frame_ids(msg)
            if schema.name == "foxglove.CompressedImage":
                img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
                if msg.format != "png" or img is None or not bytes(msg.data).startswith(b"\x89PNG"):
                    fail(f"{channel.topic}: message at {message.log_time} is not a decodable PNG")
                c.setdefault("sizes", set()).add((img.shape[1], img.shape[0]))
            elif schema.name == "foxglove.PointCloud":
                if msg.point_stride == 0 or len(msg.data) % msg.point_stride:
                    fail(f"{channel.topic}: {len(msg.data)} bytes is not a whole number of {msg.point_stride}-byte points")
                c.setdefault("points", []).append(len(msg.data) // msg.point_stride)
                c["fields"] = [(f.name, f.offset, NUMERIC[f.type]) for f in msg.fields]
            elif schema.name == "foxglove.Grid":
                rows = len(msg.data) // max(msg.row_stride, 1)
                if msg.row_stride != msg.column_count * msg.cell_stride or rows * msg.row_stride != len(msg.data):
                    fail(f"{channel.topic}: grid strides do not fit its data")
                grid_array(msg)
                c["grid"] = {
                    "columns": msg.column_count,
                    "rows": rows,
                    "cell_size": [msg.cell_size.x, msg.cell_size.y],
                    "origin": [msg.pose.position.x, msg.pose.position.y],
                    "fields": [f.name for f in msg.fields],
                }
            elif schema.name == "foxglove.SceneUpdate":
                c.setdefault("entities", []).append(sorted(e.id for e in msg.entities))
            elif schema.name == "foxglove.FrameTransforms":
                c.setdefault("transforms", set()).update(
                    f"{t.parent_frame_id}->{t.child_frame_id}" for t in msg.transforms
                )
            elif schema.name == "foxglove.CameraCalibration":
                c["calibration"] = {"width": msg.width, "height": msg.height, "model": msg.distortion_model,
                                    "k": list(msg.K), "d": list(msg.D)}

            if args.picture and channel.topic == pic_topic:
                k = seen_index.get(channel.topic, 0)
                seen_index[channel.topic] = k + 1
                if k == args.picture_index:
                    shot = (schema.name, msg, message.log_time)

    for c in channels.values():
        c["first_log_time"] = c["log_times"][0]
        c["last_log_time"] = c["log_times"][-1]
        c["frame_ids"] = sorted(c["frame_ids"])
        for k in ("sizes", "transforms"):
            if k in c:
                c[k] = sorted(c[k])
    stats = summary.statistics
    if stats.message_count != sum(c["count"] for c in channels.values()):
        fail(f"statistics say {stats.message_count} messages, read {sum(c['count'] for c in channels.values())}")
    if args.picture:
        if shot is None:
            fail(f"no message {args.picture_index} on {pic_topic}")
        if not cv2.imwrite(args.picture, picture(shot[0], shot[1])):
            fail(f"cannot write {args.picture}")
    json.dump(
        {
            "library": header.library,
            "profile": header.profile,
            "metadata": metadata,
            "message_count": stats.message_count,
            "schemas_checked": sorted(set(checked.values())),
            "picture": None if shot is None else {"topic": pic_topic, "schema": shot[0], "log_time": shot[2]},
            "channels": channels,
        },
        sys.stdout,
        indent=1,
        sort_keys=True,
    )
    print()


if __name__ == "__main__":
    main()
