#!/usr/bin/env python3
"""Check the ROS 2 bags of this folder against the SAREx recording they were made from.

Reads default-ros2.mcap and faults-ros2.mcap with the `mcap` reader and
`mcap_ros2.decoder.DecoderFactory`, decodes every message, and compares the values with
the SAREx export (depth, class ids, confidence, pose, map, intrinsics), independently of
make_bags.py's conversions (it only shares its export loader and the stamp constants). It
also checks the faults sidecar, labels.json, and, with --msg-dir, the embedded message
definitions against a ROS 2 share tree (`<dir>/<pkg>/msg/<Type>.msg`, e.g. /opt/ros/jazzy/share).

Usage:
  python3 recordings/ros2/check_bags.py [--sarex PATH | --jsonl FILE] [--msg-dir DIR]
Ends with a line `N passed, N failed`; exits 1 if any check failed.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import struct
import sys
import tempfile
from collections import Counter
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Tuple

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

import make_bags
from make_bags import PERIOD_NS, START_NS, Recording

HERE = Path(__file__).resolve().parent

EXPECTED_TYPES = {
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/robot_pose": "geometry_msgs/msg/PoseStamped",
    "/camera/depth/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/depth/image_rect_raw": "sensor_msgs/msg/Image",
    "/segmentation/image": "sensor_msgs/msg/Image",
    "/segmentation/confidence": "sensor_msgs/msg/Image",
}


class Checks:
    """Counts and prints the outcome of each named check."""

    def __init__(self) -> None:
        self.passed = 0
        self.failed = 0

    def check(self, name: str, ok: bool, detail: str = "") -> bool:
        """Records one check; prints it, with `detail` when given."""
        if ok:
            self.passed += 1
        else:
            self.failed += 1
        print(f"  [{'ok' if ok else 'FAIL'}] {name}{': ' + detail if detail else ''}")
        return ok


# ---------------------------------------------------------------------------------------
# Reading a bag
# ---------------------------------------------------------------------------------------


class Message:
    """One decoded bag message and its record fields."""

    def __init__(self, topic: str, schema: str, schema_encoding: str, encoding: str,
                 log_time: int, publish_time: int, sequence: int, ros: Any):
        self.topic, self.schema, self.schema_encoding = topic, schema, schema_encoding
        self.encoding, self.log_time, self.publish_time = encoding, log_time, publish_time
        self.sequence, self.ros = sequence, ros


def read_bag(path: Path) -> Tuple[Any, List[Message], Optional[str]]:
    """The header and every decoded message of `path`, or the first decoding error."""
    messages: List[Message] = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        try:
            for schema, channel, record, ros in reader.iter_decoded_messages(log_time_order=False):
                messages.append(Message(channel.topic, schema.name, schema.encoding,
                                        channel.message_encoding, record.log_time,
                                        record.publish_time, record.sequence, ros))
        except Exception as err:  # noqa: BLE001 -- reported as a failed check
            return header, messages, f"{type(err).__name__}: {err}"
    return header, messages, None


def stamp_ns(ros_header: Any) -> int:
    """A std_msgs/Header's stamp in ns."""
    return ros_header.stamp.sec * 1_000_000_000 + ros_header.stamp.nanosec


def u16s(data: bytes) -> List[int]:
    """Little-endian u16s."""
    return list(struct.unpack(f"<{len(data) // 2}H", data))


def yaw_of(q: Any) -> float:
    """The yaw of a quaternion that turns about +z only."""
    return 2.0 * math.atan2(q.z, q.w)


# ---------------------------------------------------------------------------------------
# Per-message comparisons (each returns a list of mismatches)
# ---------------------------------------------------------------------------------------


def image_fields(img: Any, width: int, height: int, encoding: str, bpp: int) -> List[str]:
    """Mismatches of an Image's geometry fields and frame."""
    bad = []
    for name, want in (("width", width), ("height", height), ("encoding", encoding),
                       ("is_bigendian", 0), ("step", bpp * width),
                       ("header.frame_id", "camera_depth_optical_frame")):
        got = img.header.frame_id if name == "header.frame_id" else getattr(img, name)
        if got != want:
            bad.append(f"{name}={got!r}, want {want!r}")
    if len(img.data) != bpp * width * height:
        bad.append(f"len(data)={len(img.data)}, want {bpp * width * height}")
    return bad


def compare_depth(img: Any, frame: make_bags.Frame) -> List[str]:
    """A 16UC1 (mm) or 32FC1 (m, NaN) depth image against SAREx's depth_mm."""
    k = frame.depth["intrinsics"]
    want = frame.depth["depth_mm"]
    if img.encoding == "32FC1":
        bad = image_fields(img, k["width"], k["height"], "32FC1", 4)
        if bad:
            return bad
        metres = struct.unpack(f"<{len(img.data) // 4}f", img.data)
        got = [0 if math.isnan(m) else round(m * 1000.0) for m in metres]
        nan_where_zero = all(math.isnan(m) == (mm == 0) for m, mm in zip(metres, want))
        if not nan_where_zero:
            bad.append("NaN pixels are not exactly the 0 mm pixels")
    else:
        bad = image_fields(img, k["width"], k["height"], "16UC1", 2)
        if bad:
            return bad
        got = u16s(img.data)
    if got != want:
        diff = sum(a != b for a, b in zip(got, want))
        bad.append(f"{diff} depth pixels differ")
    return bad


def compare_camera_info(info: Any, frame: make_bags.Frame) -> List[str]:
    """A CameraInfo against SAREx's intrinsics (ROS cx = SAREx cx - 0.5, cy likewise)."""
    k = frame.depth["intrinsics"]
    bad = []
    if (info.width, info.height) != (k["width"], k["height"]):
        bad.append(f"size {info.width}x{info.height}")
    if info.header.frame_id != "camera_depth_optical_frame":
        bad.append(f"frame_id {info.header.frame_id!r}")
    if info.distortion_model != "plumb_bob" or list(info.d):
        bad.append(f"distortion {info.distortion_model!r} {list(info.d)}")
    K, P, R = list(info.k), list(info.p), list(info.r)
    # What a reader recovers: SAREx's f32 intrinsics, exactly.
    recovered = {"fx": K[0], "fy": K[4], "cx": K[2] + 0.5, "cy": K[5] + 0.5}
    for name, value in recovered.items():
        if value != k[name]:
            bad.append(f"{name} recovered {value!r}, want {k[name]!r}")
    if [K[1], K[3], K[6], K[7], K[8]] != [0, 0, 0, 0, 1]:
        bad.append(f"K {K}")
    if P != [K[0], 0, K[2], 0, 0, K[4], K[5], 0, 0, 0, 1, 0]:
        bad.append(f"P {P}")
    if R != [1, 0, 0, 0, 1, 0, 0, 0, 1]:
        bad.append(f"R {R}")
    return bad


def compare_pose(position: Any, rotation: Any, frame: make_bags.Frame) -> List[str]:
    """A planar pose (position + yaw quaternion) against SAREx's robot pose, exactly."""
    p = frame.pose
    bad = []
    if (position.x, position.y, position.z) != (p["x_m"], p["y_m"], 0.0):
        bad.append(f"position {(position.x, position.y, position.z)}")
    if (rotation.x, rotation.y) != (0.0, 0.0):
        bad.append("rotation not about z")
    if yaw_of(rotation) != p["yaw_rad"]:
        bad.append(f"yaw {yaw_of(rotation)!r}, want {p['yaw_rad']!r}")
    return bad


def compare_classes(img: Any, frame: make_bags.Frame) -> List[str]:
    """A mono16 class-id image against SAREx's class_id."""
    s = frame.segmentation
    bad = image_fields(img, s["width"], s["height"], "mono16", 2)
    return bad or ([] if u16s(img.data) == s["class_id"] else ["class ids differ"])


def compare_confidence(img: Any, frame: make_bags.Frame) -> List[str]:
    """A mono8 confidence image against SAREx's confidence."""
    s = frame.segmentation
    bad = image_fields(img, s["width"], s["height"], "mono8", 1)
    return bad or ([] if list(img.data) == s["confidence"] else ["confidence differs"])


def compare_tf(tf: Any, frame: make_bags.Frame) -> List[str]:
    """A /tf message: exactly one map -> base_link at the frame's stamp, the robot pose."""
    if len(tf.transforms) != 1:
        return [f"{len(tf.transforms)} transforms"]
    t = tf.transforms[0]
    bad = []
    if (t.header.frame_id, t.child_frame_id) != ("map", "base_link"):
        bad.append(f"frames {t.header.frame_id} -> {t.child_frame_id}")
    if stamp_ns(t.header) != START_NS + frame.index * PERIOD_NS:
        bad.append(f"stamp {stamp_ns(t.header)}")
    return bad + compare_pose(t.transform.translation, t.transform.rotation, frame)


def compare_robot_pose(ps: Any, frame: make_bags.Frame) -> List[str]:
    """A /robot_pose message: the robot pose in map."""
    bad = [] if ps.header.frame_id == "map" else [f"frame_id {ps.header.frame_id!r}"]
    return bad + compare_pose(ps.pose.position, ps.pose.orientation, frame)


def compare_map(grid: Any, recording: Recording) -> List[str]:
    """An OccupancyGrid against SAREx's map, and the row-order convention.

    The row check: each recorded robot pose's `cell` (SAREx's row * width + col) must be
    the ROS cell of its (x, y), i.e. row = floor((y - origin.y) / resolution), which is
    ROS's row 0 at the origin's y. It must be free in the grid, too.
    """
    m = recording.occupancy
    info = grid.info
    bad = []
    for name, got, want in (("width", info.width, m["width"]), ("height", info.height, m["height"]),
                            ("resolution", info.resolution, m["resolution_m"]),
                            ("origin.x", info.origin.position.x, m["origin_x_m"]),
                            ("origin.y", info.origin.position.y, m["origin_y_m"]),
                            ("origin yaw", yaw_of(info.origin.orientation), 0.0),
                            ("frame_id", grid.header.frame_id, "map")):
        if got != want:
            bad.append(f"{name}={got!r}, want {want!r}")
    back = {0: 0, 100: 1, -1: 255}
    cells = [back.get(v, None) for v in grid.data]
    if cells != m["cells"]:
        bad.append(f"{sum(a != b for a, b in zip(cells, m['cells']))} cells differ")
    for frame in recording.frames:
        x, y = frame.pose["x_m"], frame.pose["y_m"]
        col = math.floor((x - info.origin.position.x) / info.resolution)
        row = math.floor((y - info.origin.position.y) / info.resolution)
        ros_cell = row * info.width + col
        if ros_cell != frame.pose["cell"]:
            bad.append(f"frame {frame.index}: pose cell {frame.pose['cell']} != ROS cell {ros_cell}")
        elif grid.data[ros_cell] != 0:
            bad.append(f"frame {frame.index}: the robot stands on a non-free cell")
    return bad


def compare_mount(tf: Any, frame: make_bags.Frame) -> List[str]:
    """The static camera mount against SAREx's camera height and optical axes."""
    t = tf.transforms[0]
    tr, q = t.transform.translation, t.transform.rotation
    bad = []
    if (t.header.frame_id, t.child_frame_id) != ("base_link", "camera_depth_optical_frame"):
        bad.append(f"frames {t.header.frame_id} -> {t.child_frame_id}")
    if (tr.x, tr.y, tr.z) != (0.0, 0.0, frame.pose["camera_height_m"]):
        bad.append(f"translation {(tr.x, tr.y, tr.z)}")
    # The optical z axis (forward) must be base +x, optical x (right) base -y, y (down) -z.
    def cross(a, b):
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    def rotate(v):
        """v turned by q: v + 2 w (u x v) + 2 u x (u x v)."""
        u = (q.x, q.y, q.z)
        c1 = cross(u, v)
        c2 = cross(u, c1)
        return tuple(v[i] + 2 * (q.w * c1[i] + c2[i]) for i in range(3))
    if rotate((0, 0, 1)) != (1, 0, 0) or rotate((1, 0, 0)) != (0, -1, 0) or rotate((0, 1, 0)) != (0, 0, -1):
        bad.append(f"optical axes {rotate((1, 0, 0))} {rotate((0, 1, 0))} {rotate((0, 0, 1))}")
    return bad


# ---------------------------------------------------------------------------------------
# Whole-bag checks
# ---------------------------------------------------------------------------------------


def check_container(c: Checks, header: Any, messages: List[Message], error: Optional[str]) -> None:
    """Profile, encodings, schema names, decoding, and log = publish time."""
    c.check("profile is ros2", header.profile == "ros2", repr(header.profile))
    c.check("every message decodes", error is None, error or f"{len(messages)} messages")
    c.check("every channel is cdr with a ros2msg schema",
            all(m.encoding == "cdr" and m.schema_encoding == "ros2msg" for m in messages))
    wrong = {m.topic: m.schema for m in messages if EXPECTED_TYPES.get(m.topic) != m.schema}
    c.check("topic types", not wrong, str(wrong) if wrong else "")
    c.check("log_time == publish_time", all(m.log_time == m.publish_time for m in messages))


def by_stamp_frame(messages: List[Message], topic: str) -> Dict[int, Message]:
    """A topic's messages by frame index of their log time."""
    return {(m.log_time - START_NS) // PERIOD_NS: m for m in messages if m.topic == topic}


def check_frames(c: Checks, messages: List[Message], recording: Recording, frames: int,
                 skip: Dict[Tuple[str, int], str]) -> None:
    """Every per-frame message equals the source frame; `skip` lists the faulty ones."""
    src = recording.frames
    compare: Dict[str, Callable[[Any, make_bags.Frame], List[str]]] = {
        "/camera/depth/image_rect_raw": compare_depth,
        "/camera/depth/camera_info": compare_camera_info,
        "/segmentation/image": compare_classes,
        "/segmentation/confidence": compare_confidence,
        "/tf": compare_tf,
        "/robot_pose": compare_robot_pose,
    }
    for topic, fn in compare.items():
        msgs = by_stamp_frame(messages, topic)
        bad = []
        missing = [k for k in range(frames) if k not in msgs and (topic, k) not in skip]
        if missing:
            bad.append(f"missing at frames {missing}")
        for k, m in sorted(msgs.items()):
            if (topic, k) in skip:
                continue
            problems = fn(m.ros, src[k])
            header = getattr(m.ros, "header", None)
            if header is not None and stamp_ns(header) != m.log_time:
                problems.append(f"header stamp {stamp_ns(header)} != log time {m.log_time}")
            if m.log_time != START_NS + k * PERIOD_NS:
                problems.append("log time off the 10 Hz grid")
            bad += [f"frame {k}: {p}" for p in problems]
        ok_frames = len([k for k in msgs if (topic, k) not in skip])
        c.check(f"{topic} equals the source", not bad,
                "; ".join(bad[:5]) if bad else f"{ok_frames} frames")


def check_once(c: Checks, messages: List[Message], recording: Recording) -> None:
    """The map and the camera mount: once each, at frame 0's stamp."""
    for topic, fn in (("/map", lambda m: compare_map(m, recording)),
                      ("/tf_static", lambda m: compare_mount(m, recording.frames[0]))):
        msgs = [m for m in messages if m.topic == topic]
        bad = [] if len(msgs) == 1 else [f"{len(msgs)} messages"]
        if msgs:
            bad += fn(msgs[0].ros)
            if msgs[0].log_time != START_NS:
                bad.append("not at frame 0's stamp")
        c.check(f"{topic} equals the source", not bad, "; ".join(bad[:5]))


def check_default(c: Checks, path: Path, recording: Recording) -> Counter:
    """All checks of default-ros2.mcap; returns its messages per topic."""
    print(f"{path.name}:")
    header, messages, error = read_bag(path)
    check_container(c, header, messages, error)
    n = len(recording.frames)
    counts = Counter(m.topic for m in messages)
    want = {t: (1 if t in ("/map", "/tf_static") else n) for t in EXPECTED_TYPES}
    c.check("messages per topic", dict(counts) == want, str(dict(counts)))
    check_frames(c, messages, recording, n, skip={})
    check_once(c, messages, recording)
    check_labels_evidence(c, messages, recording)
    return counts


def check_faults(c: Checks, path: Path, sidecar: Path, recording: Recording) -> Counter:
    """All checks of faults-ros2.mcap and faults-ros2.json; returns messages per topic."""
    print(f"{path.name}:")
    header, messages, error = read_bag(path)
    check_container(c, header, messages, error)
    side = json.loads(sidecar.read_text())
    n = side["frames"]
    faults = {(f["topic"], f["frame"]): f for f in side["faults"]}
    skip = {key: f["kind"] for key, f in faults.items() if f["expect"] == "skip"}
    check_frames(c, messages, recording, n, skip)
    check_once(c, messages, recording)

    depth = by_stamp_frame(messages, "/camera/depth/image_rect_raw")
    infos = by_stamp_frame(messages, "/camera/depth/camera_info")
    seg = by_stamp_frame(messages, "/segmentation/image")
    for (topic, k), f in sorted(faults.items(), key=lambda kv: kv[0][1]):
        kind = f["kind"]
        here = {"/camera/depth/image_rect_raw": depth, "/camera/depth/camera_info": infos,
                "/segmentation/image": seg}[topic]
        m = here.get(k)
        if m is not None and m.log_time != f["log_time_ns"]:
            ok, detail = False, "log time differs from the sidecar"
        elif kind == "camera_info_not_yet":
            first = min(infos) if infos else None
            ok, detail = first == k + 1 and k == 0, f"first CameraInfo at frame {first}"
        elif kind == "camera_info_missing":
            ok = m is None and (k - 1) in infos and (k + 1) in infos
            detail = "absent, its neighbours present" if ok else "present or neighbours missing"
        elif kind == "data_size_mismatch":
            r = m.ros
            ok = (r.width, r.height, r.step, len(r.data)) == (640, 480, 1280, 30)
            detail = f"{r.width}x{r.height} step {r.step}, {len(r.data)} bytes"
        elif kind == "unsupported_encoding":
            ok, detail = m.ros.encoding == "bgr8", m.ros.encoding
        elif kind == "stamp_backwards":
            s, prev = stamp_ns(m.ros.header), stamp_ns(depth[k - 1].ros.header)
            ok = s < prev and s == f["header_stamp_ns"]
            detail = f"stamp {s} < previous depth's {prev}"
        elif kind == "depth_32fc1":
            bad = compare_depth(m.ros, recording.frames[k])
            ok = m.ros.encoding == "32FC1" and not bad and stamp_ns(m.ros.header) == m.log_time
            detail = "; ".join(bad) or "32FC1, round(m * 1000) == depth_mm, NaN == 0 mm"
        else:
            ok, detail = False, f"unknown fault kind {kind}"
        c.check(f"fault frame {k} {kind} ({f['expect']})", ok, detail)
    skipped = {k for (_, k) in skip}
    c.check("accepted_frames = frames without a skip fault",
            side["accepted_frames"] == [k for k in range(n) if k not in skipped],
            str(side["accepted_frames"]))
    return Counter(m.topic for m in messages)


# ---------------------------------------------------------------------------------------
# Labels
# ---------------------------------------------------------------------------------------


def check_labels_file(c: Checks, labels: Path, recording: Recording) -> None:
    """labels.json: the recording's class names by id, none for NO_CLASS."""
    print(f"{labels.name}:")
    data = json.loads(labels.read_text())
    names = recording.truth["class_names"] if recording.truth else None
    c.check("labels == sensor.truth class_names, by id",
            names is not None and data == {str(i): n for i, n in enumerate(names)})
    c.check("one label per class of the segmentation (num_classes)",
            len(data) == recording.frames[0].segmentation["num_classes"])
    c.check("no label for NO_CLASS (65535)", str(make_bags.NO_CLASS) not in data)
    model = make_bags.REPO / "pipelines" / "models" / "household.json"
    if model.is_file():
        c.check("pipelines/models/household.json objects == labels",
                json.loads(model.read_text())["objects"] == names)


def check_labels_evidence(c: Checks, messages: List[Message], recording: Recording) -> None:
    """Pixels of class id c land on a world-truth object or furniture of class c.

    Each labelled pixel with a depth is put in the map frame from the bag's own depth,
    CameraInfo, /tf and camera mount; correctly labelled pixels (confidence >= 160, the
    confused ones have half the confidence) must be, for >= 95 % of them, within 0.3 m of
    an object of their class or on a piece of furniture of their class.
    """
    truth = recording.truth
    if truth is None:
        c.check("class ids index the truth's class names", False, "no sensor.truth")
        return
    depth = by_stamp_frame(messages, "/camera/depth/image_rect_raw")
    seg = by_stamp_frame(messages, "/segmentation/image")
    conf = by_stamp_frame(messages, "/segmentation/confidence")
    info = by_stamp_frame(messages, "/camera/depth/camera_info")
    tf = by_stamp_frame(messages, "/tf")

    def on_class(cls: int, x: float, y: float) -> bool:
        for o in truth["objects"]:
            if o["class_id"] == cls and math.hypot(o["position_m"][0] - x, o["position_m"][1] - y) < 0.3:
                return True
        for f in truth["furniture"]:
            if (f["class_id"] == cls and f["min_m"][0] - 0.05 <= x <= f["max_m"][0] + 0.05
                    and f["min_m"][1] - 0.05 <= y <= f["max_m"][1] + 0.05):
                return True
        return False

    hits = total = 0
    for k in sorted(depth)[::3]:
        K = info[k].ros.k
        t = tf[k].ros.transforms[0].transform
        px, py, yaw = t.translation.x, t.translation.y, yaw_of(t.rotation)
        w = depth[k].ros.width
        mm, ids, cf = u16s(depth[k].ros.data), u16s(seg[k].ros.data), conf[k].ros.data
        for i, cls in enumerate(ids):
            if cls == 0xFFFF or cf[i] < 160 or mm[i] == 0:
                continue
            d = mm[i] / 1000.0
            right = (i % w - K[2]) / K[0] * d
            x = px + d * math.cos(yaw) + right * math.sin(yaw)
            y = py + d * math.sin(yaw) - right * math.cos(yaw)
            total += 1
            hits += on_class(cls, x, y)
    share = hits / total if total else 0.0
    c.check("class ids index the truth's class names (pixels land on their class)",
            share >= 0.95, f"{hits}/{total} = {share:.1%} of confident labelled pixels")


# ---------------------------------------------------------------------------------------
# Message definitions
# ---------------------------------------------------------------------------------------


def normalise_msg(text: str) -> List[str]:
    """A .msg text's field lines: comments, blank lines and extra spaces removed."""
    lines = []
    for line in text.splitlines():
        line = re.sub(r"#.*", "", line).strip()
        if line:
            lines.append(" ".join(line.split()))
    return lines


def check_definitions(c: Checks, msg_dir: Path) -> None:
    """Each embedded definition against `<msg_dir>/<pkg>/msg/<Type>.msg`."""
    print(f"message definitions vs {msg_dir}:")
    for short_name, text in make_bags.MSG_DEFINITIONS.items():
        pkg, name = short_name.split("/")
        path = msg_dir / pkg / "msg" / f"{name}.msg"
        if not path.is_file():
            c.check(short_name, False, f"no {path}")
            continue
        ours, theirs = normalise_msg(text), normalise_msg(path.read_text())
        c.check(short_name, ours == theirs, "" if ours == theirs else f"{ours} vs {theirs}")


def main() -> None:
    """Parses the arguments, loads the source, runs every check, prints the totals."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--sarex", type=Path, help="the SAREx CLI to export the recording with")
    source.add_argument("--jsonl", type=Path, help="an existing `sarex export --jsonl --times`")
    parser.add_argument("--recording", type=Path,
                        default=make_bags.REPO / "recordings" / "default.mcap")
    parser.add_argument("--dir", type=Path, default=HERE, help="where the bags are")
    parser.add_argument("--msg-dir", type=Path,
                        help="a ROS 2 share tree to check the definitions against")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        jsonl = args.jsonl
        if jsonl is None:
            jsonl = Path(tmp) / "export.jsonl"
            make_bags.export_jsonl(args.sarex or make_bags.find_sarex(), args.recording, jsonl)
        recording = make_bags.load_recording(jsonl)

    c = Checks()
    counts = {
        "default-ros2.mcap": check_default(c, args.dir / "default-ros2.mcap", recording),
        "faults-ros2.mcap": check_faults(c, args.dir / "faults-ros2.mcap",
                                         args.dir / "faults-ros2.json", recording),
    }
    check_labels_file(c, args.dir / "labels.json", recording)
    if args.msg_dir:
        check_definitions(c, args.msg_dir)

    print("summary:")
    for name, per_topic in counts.items():
        size = (args.dir / name).stat().st_size
        print(f"  {name}: {size} bytes, {sum(per_topic.values())} messages")
        for topic, n in per_topic.items():
            print(f"    {topic:32} {n}")
    print("  versions: " + ", ".join(f"{p} {metadata.version(p)}"
                                     for p in ("mcap", "mcap-ros2-support", "zstandard")))
    print(f"{c.passed} passed, {c.failed} failed")
    sys.exit(1 if c.failed else 0)


if __name__ == "__main__":
    main()
