#!/usr/bin/env python3
"""Build small ROS 2 bags (rosbag2-style MCAP) from SAREx's own recorded sensor data.

The bags carry, under the usual ROS topic names and message types, exactly the sensor
frames of a SAREx recording (by default `recordings/default.mcap`), so that replaying a
bag gives the same episode as replaying the recording. The data comes from the SAREx CLI's
JSON-lines export (`sarex export FILE --jsonl --times`); the bags are written with the
ROS-free `mcap-ros2-support` writer (`ros2` profile, `ros2msg` schemas, `cdr` messages,
zstd chunks). Every time in a bag is a fixed function of the frame index, so two runs on
the same recording write byte-identical files.

Outputs (in --out-dir, default this script's folder):
  default-ros2.mcap   all frames of the recording
  faults-ros2.mcap    the first FAULT_FRAMES frames with injected faults
  faults-ros2.json    the faults: topic, frame, log time, what, and skip/accept
  labels.json         class id -> class name (65535, background, has no entry)

Usage:
  python3 recordings/ros2/make_bags.py                  # export with target/{release,debug}/sarex
  python3 recordings/ros2/make_bags.py --sarex /path/to/sarex
  python3 recordings/ros2/make_bags.py --jsonl /tmp/default.jsonl
See README.md beside this file for the conventions.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import struct
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional

from mcap.writer import CompressionType
from mcap_ros2.writer import Writer

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent

# ---------------------------------------------------------------------------------------
# Conventions
# ---------------------------------------------------------------------------------------

#: Header stamp of frame 0 (ns since the Unix epoch); frame k is at START_NS + k * PERIOD_NS.
START_NS = 1_700_000_000 * 1_000_000_000
#: A fixed 10 Hz.
PERIOD_NS = 100_000_000

MAP_FRAME = "map"
BASE_FRAME = "base_link"
CAMERA_FRAME = "camera_depth_optical_frame"

TOPIC_DEPTH = "/camera/depth/image_rect_raw"
TOPIC_CAMERA_INFO = "/camera/depth/camera_info"
TOPIC_CLASSES = "/segmentation/image"
TOPIC_CONFIDENCE = "/segmentation/confidence"
TOPIC_TF = "/tf"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_POSE = "/robot_pose"
TOPIC_MAP = "/map"

#: SAREx's background class id (`ipc_types::NO_CLASS = u16::MAX`), kept as is in the bag.
NO_CLASS = 0xFFFF

#: SAREx occupancy cells (`ipc_types::payloads::CELL_*`) -> ROS OccupancyGrid values.
CELL_TO_ROS = {0: 0, 1: 100, 255: -1}

#: SAREx's intrinsics put pixel u over [u, u + 1) (its rays go through u + 0.5 - cx, see
#: stages/sensor-bridge/src/sim.rs); ROS/OpenCV put pixel u's centre at u. The same camera
#: therefore has K's cx = SAREx cx - 0.5 (and cy likewise). A reader adds 0.5 back.
PIXEL_CENTRE_SHIFT = 0.5

#: Frames of the faults bag.
FAULT_FRAMES = 12

# ---------------------------------------------------------------------------------------
# Message definitions (ROS 2 Jazzy / Humble: the fields are the same in both)
# ---------------------------------------------------------------------------------------

#: The fields (and defaults) of each .msg file, in file order, comments left out. Field
#: order is the CDR layout. Checked against ros2/common_interfaces, ros2/geometry2 and
#: ros2/rcl_interfaces (branches humble and jazzy); check_bags.py --msg-dir re-checks them.
MSG_DEFINITIONS: Dict[str, str] = {
    "builtin_interfaces/Time": """\
int32 sec
uint32 nanosec
""",
    "std_msgs/Header": """\
builtin_interfaces/Time stamp
string frame_id
""",
    "sensor_msgs/Image": """\
std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
""",
    "sensor_msgs/RegionOfInterest": """\
uint32 x_offset
uint32 y_offset
uint32 height
uint32 width
bool do_rectify
""",
    "sensor_msgs/CameraInfo": """\
std_msgs/Header header
uint32 height
uint32 width
string distortion_model
float64[] d
float64[9] k
float64[9] r
float64[12] p
uint32 binning_x
uint32 binning_y
RegionOfInterest roi
""",
    "geometry_msgs/Point": """\
float64 x
float64 y
float64 z
""",
    "geometry_msgs/Quaternion": """\
float64 x 0
float64 y 0
float64 z 0
float64 w 1
""",
    "geometry_msgs/Pose": """\
Point position
Quaternion orientation
""",
    "geometry_msgs/PoseStamped": """\
std_msgs/Header header
Pose pose
""",
    "geometry_msgs/Vector3": """\
float64 x
float64 y
float64 z
""",
    "geometry_msgs/Transform": """\
Vector3 translation
Quaternion rotation
""",
    "geometry_msgs/TransformStamped": """\
std_msgs/Header header
string child_frame_id
Transform transform
""",
    "tf2_msgs/TFMessage": """\
geometry_msgs/TransformStamped[] transforms
""",
    "nav_msgs/MapMetaData": """\
builtin_interfaces/Time map_load_time
float32 resolution
uint32 width
uint32 height
geometry_msgs/Pose origin
""",
    "nav_msgs/OccupancyGrid": """\
std_msgs/Header header
MapMetaData info
int8[] data
""",
}

PRIMITIVE_TYPES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
}


def dependencies(short_name: str) -> List[str]:
    """The message types that `short_name`'s fields use, as `pkg/Type`, sorted.

    An unqualified field type (`Point` inside geometry_msgs) belongs to the same package.
    """
    package = short_name.split("/")[0]
    found = set()
    for line in MSG_DEFINITIONS[short_name].splitlines():
        if not line.strip():
            continue
        field_type = line.split()[0].split("[")[0]
        if field_type in PRIMITIVE_TYPES:
            continue
        found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(found)


def full_definition(schema_name: str) -> str:
    """The complete `ros2msg` definition of `schema_name` (e.g. `sensor_msgs/msg/Image`).

    As rosbag2 writes it: the type's own .msg text, then each type it depends on, depth
    first and once each, after a line of 80 `=` and a line `MSG: pkg/Type`.
    """
    package, _, name = schema_name.split("/")
    seen = set()

    def text_of(short_name: str) -> str:
        text = MSG_DEFINITIONS[short_name]
        for dep in dependencies(short_name):
            if dep not in seen:
                seen.add(dep)
                text += "\n" + "=" * 80 + "\n" + f"MSG: {dep}\n" + text_of(dep)
        return text

    return text_of(f"{package}/{name}")


# ---------------------------------------------------------------------------------------
# Reading the SAREx export
# ---------------------------------------------------------------------------------------


@dataclass
class Frame:
    """One SAREx frame: its depth, segmentation and pose payloads (as exported)."""

    index: int
    depth: Dict[str, Any]
    segmentation: Dict[str, Any]
    pose: Dict[str, Any]


@dataclass
class Recording:
    """The sensor data of one SAREx recording."""

    frames: List[Frame]
    occupancy: Dict[str, Any]
    truth: Optional[Dict[str, Any]]
    source_sha256: str


def find_sarex() -> Path:
    """The SAREx CLI of this checkout: target/release/sarex, else target/debug/sarex."""
    for build in ("release", "debug"):
        candidate = REPO / "target" / build / "sarex"
        if candidate.is_file():
            return candidate
    sys.exit("no target/release/sarex or target/debug/sarex: build it, or pass --sarex or --jsonl")


def export_jsonl(sarex: Path, recording: Path, out: Path) -> None:
    """Runs `sarex export RECORDING --jsonl --times -o OUT`."""
    cmd = [str(sarex), "export", str(recording), "--jsonl", "--times", "-o", str(out)]
    print("+", " ".join(cmd), file=sys.stderr)
    subprocess.run(cmd, check=True)


def load_recording(jsonl: Path) -> Recording:
    """Reads an export into frames (depth, segmentation and pose of one frame index each).

    Frames are the indices that have all three sensor payloads, in order; the map is the
    first `sensor.map` message (the recordings carry one).
    """
    raw = jsonl.read_bytes()
    by_topic: Dict[str, Dict[int, Dict[str, Any]]] = {}
    for line in raw.splitlines():
        if line.strip():
            row = json.loads(line)
            by_topic.setdefault(row["topic"], {}).setdefault(row["frame"], row["payload"])
    depth = by_topic.get("sensor.depth", {})
    seg = by_topic.get("sensor.segmentation", {})
    pose = by_topic.get("sensor.pose", {})
    indices = sorted(set(depth) & set(seg) & set(pose))
    if not indices:
        sys.exit(f"{jsonl}: no frame with sensor.depth, sensor.segmentation and sensor.pose")
    if indices != list(range(indices[0], indices[0] + len(indices))):
        sys.exit(f"{jsonl}: the sensor frames are not consecutive: {indices}")
    maps = by_topic.get("sensor.map", {})
    if not maps:
        sys.exit(f"{jsonl}: no sensor.map message")
    truths = by_topic.get("sensor.truth", {})
    return Recording(
        frames=[Frame(i, depth[i], seg[i], pose[i]) for i in indices],
        occupancy=maps[min(maps)],
        truth=truths[min(truths)] if truths else None,
        source_sha256=hashlib.sha256(raw).hexdigest(),
    )


# ---------------------------------------------------------------------------------------
# Building messages (plain dicts, field names as in the .msg files)
# ---------------------------------------------------------------------------------------


def stamp_of(index: int) -> int:
    """Header stamp (ns) of frame `index`: 10 Hz from START_NS."""
    return START_NS + index * PERIOD_NS


def time_msg(ns: int) -> Dict[str, int]:
    """A builtin_interfaces/Time."""
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def header(ns: int, frame_id: str) -> Dict[str, Any]:
    """A std_msgs/Header."""
    return {"stamp": time_msg(ns), "frame_id": frame_id}


def yaw_quaternion(yaw: float) -> Dict[str, float]:
    """The quaternion (x, y, z, w) of a rotation by `yaw` about +z."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)}


def pack_u16(values: List[int]) -> bytes:
    """Little-endian u16s."""
    return struct.pack(f"<{len(values)}H", *values)


def image(ns: int, width: int, height: int, encoding: str, bytes_per_pixel: int,
          data: bytes) -> Dict[str, Any]:
    """A little-endian sensor_msgs/Image in the camera's optical frame."""
    return {
        "header": header(ns, CAMERA_FRAME),
        "height": height,
        "width": width,
        "encoding": encoding,
        "is_bigendian": 0,
        "step": bytes_per_pixel * width,
        "data": data,
    }


def depth_image(ns: int, frame: Frame) -> Dict[str, Any]:
    """The depth image: `16UC1`, millimetres, 0 = no return (SAREx's `depth_mm` as is)."""
    k = frame.depth["intrinsics"]
    return image(ns, k["width"], k["height"], "16UC1", 2, pack_u16(frame.depth["depth_mm"]))


def depth_image_metres(ns: int, frame: Frame) -> Dict[str, Any]:
    """The same depth as `32FC1`: metres as float32, NaN for no return.

    float32(mm / 1000) turns back into the same mm with round(m * 1000).
    """
    k = frame.depth["intrinsics"]
    metres = [mm / 1000.0 if mm else math.nan for mm in frame.depth["depth_mm"]]
    return image(ns, k["width"], k["height"], "32FC1", 4,
                 struct.pack(f"<{len(metres)}f", *metres))


def camera_info(ns: int, frame: Frame) -> Dict[str, Any]:
    """The depth camera's sensor_msgs/CameraInfo: pinhole, no distortion, unrectified = rectified."""
    k = frame.depth["intrinsics"]
    fx, fy = float(k["fx"]), float(k["fy"])
    cx, cy = k["cx"] - PIXEL_CENTRE_SHIFT, k["cy"] - PIXEL_CENTRE_SHIFT
    return {
        "header": header(ns, CAMERA_FRAME),
        "height": k["height"],
        "width": k["width"],
        "distortion_model": "plumb_bob",
        "d": [],
        "k": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "p": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        "binning_x": 0,
        "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
    }


def class_image(ns: int, frame: Frame, encoding: str = "mono16") -> Dict[str, Any]:
    """The per-pixel class ids: `mono16`, SAREx's `class_id` as is (NO_CLASS = 65535)."""
    s = frame.segmentation
    return image(ns, s["width"], s["height"], encoding, 2, pack_u16(s["class_id"]))


def confidence_image(ns: int, frame: Frame) -> Dict[str, Any]:
    """The per-pixel confidence: `mono8`, 0-255 for 0-1 (SAREx's `confidence` as is)."""
    s = frame.segmentation
    return image(ns, s["width"], s["height"], "mono8", 1, bytes(s["confidence"]))


def robot_transform(ns: int, frame: Frame) -> Dict[str, Any]:
    """The tf2_msgs/TFMessage map -> base_link of the robot pose (z = 0, yaw about +z)."""
    p = frame.pose
    return {"transforms": [{
        "header": header(ns, MAP_FRAME),
        "child_frame_id": BASE_FRAME,
        "transform": {
            "translation": {"x": p["x_m"], "y": p["y_m"], "z": 0.0},
            "rotation": yaw_quaternion(p["yaw_rad"]),
        },
    }]}


def robot_pose(ns: int, frame: Frame) -> Dict[str, Any]:
    """The same robot pose as a geometry_msgs/PoseStamped in `map`."""
    p = frame.pose
    return {
        "header": header(ns, MAP_FRAME),
        "pose": {
            "position": {"x": p["x_m"], "y": p["y_m"], "z": 0.0},
            "orientation": yaw_quaternion(p["yaw_rad"]),
        },
    }


def camera_mount(ns: int, frame: Frame) -> Dict[str, Any]:
    """The static base_link -> camera_depth_optical_frame transform.

    The camera sits `camera_height_m` above the robot, looking along the robot's +x; the
    optical frame has x right, y down, z forward (REP 103), which is SAREx's camera frame.
    """
    return {"transforms": [{
        "header": header(ns, BASE_FRAME),
        "child_frame_id": CAMERA_FRAME,
        "transform": {
            "translation": {"x": 0.0, "y": 0.0, "z": frame.pose["camera_height_m"]},
            "rotation": {"x": -0.5, "y": 0.5, "z": -0.5, "w": 0.5},
        },
    }]}


def occupancy_grid(ns: int, occupancy: Dict[str, Any]) -> Dict[str, Any]:
    """The nav_msgs/OccupancyGrid of SAREx's map.

    Both are row-major with row 0 at the origin's y (SAREx: cell (col, row) spans
    x = origin + col * res, y = origin + row * res), so the cells keep their order;
    free -> 0, occupied -> 100, unknown -> -1. The origin is the grid's corner, unrotated.
    """
    try:
        data = [CELL_TO_ROS[c] for c in occupancy["cells"]]
    except KeyError as err:
        raise SystemExit(f"sensor.map has a cell value {err} that is not CELL_FREE/OCCUPIED/UNKNOWN")
    return {
        "header": header(ns, MAP_FRAME),
        "info": {
            "map_load_time": time_msg(ns),
            "resolution": occupancy["resolution_m"],
            "width": occupancy["width"],
            "height": occupancy["height"],
            "origin": {
                "position": {"x": float(occupancy["origin_x_m"]),
                             "y": float(occupancy["origin_y_m"]), "z": 0.0},
                "orientation": yaw_quaternion(0.0),
            },
        },
        "data": data,
    }


# ---------------------------------------------------------------------------------------
# Writing bags
# ---------------------------------------------------------------------------------------

SCHEMAS = {
    TOPIC_TF_STATIC: "tf2_msgs/msg/TFMessage",
    TOPIC_MAP: "nav_msgs/msg/OccupancyGrid",
    TOPIC_TF: "tf2_msgs/msg/TFMessage",
    TOPIC_POSE: "geometry_msgs/msg/PoseStamped",
    TOPIC_CAMERA_INFO: "sensor_msgs/msg/CameraInfo",
    TOPIC_DEPTH: "sensor_msgs/msg/Image",
    TOPIC_CLASSES: "sensor_msgs/msg/Image",
    TOPIC_CONFIDENCE: "sensor_msgs/msg/Image",
}


class Bag:
    """An MCAP ROS 2 bag being written: one schema per type, messages at given times."""

    def __init__(self, path: Path, source_sha256: str, frames: int):
        """Opens `path` (zstd chunks) and records where the data came from."""
        self._file = open(path, "wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._schemas = {}
        for schema_name in dict.fromkeys(SCHEMAS.values()):
            self._schemas[schema_name] = self._writer.register_msgdef(
                schema_name, full_definition(schema_name))
        self._writer.add_metadata("sarex", {
            "generator": "recordings/ros2/make_bags.py",
            "source_export_sha256": source_sha256,
            "frames": str(frames),
            "stamp_start_ns": str(START_NS),
            "period_ns": str(PERIOD_NS),
        })
        self.counts: Dict[str, int] = {}

    def write(self, topic: str, message: Dict[str, Any], log_time: int, sequence: int) -> None:
        """Writes one message, log time = publish time = `log_time`."""
        self._writer.write_message(topic, self._schemas[SCHEMAS[topic]], message,
                                   log_time=log_time, publish_time=log_time, sequence=sequence)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def close(self) -> None:
        """Writes the summary and closes the file."""
        self._writer.finish()
        self._file.close()


def write_frame(bag: Bag, frame: Frame, k: int, ns: int, recording: Recording) -> None:
    """Writes frame `k` of a bag as a robot would publish it, all at stamp `ns`."""
    if k == 0:
        bag.write(TOPIC_TF_STATIC, camera_mount(ns, frame), ns, 0)
        bag.write(TOPIC_MAP, occupancy_grid(ns, recording.occupancy), ns, 0)
    bag.write(TOPIC_TF, robot_transform(ns, frame), ns, k)
    bag.write(TOPIC_POSE, robot_pose(ns, frame), ns, k)
    bag.write(TOPIC_CAMERA_INFO, camera_info(ns, frame), ns, k)
    bag.write(TOPIC_DEPTH, depth_image(ns, frame), ns, k)
    bag.write(TOPIC_CLASSES, class_image(ns, frame), ns, k)
    bag.write(TOPIC_CONFIDENCE, confidence_image(ns, frame), ns, k)


def write_default_bag(recording: Recording, path: Path) -> Dict[str, int]:
    """Writes every frame of the recording, unchanged; returns the messages per topic."""
    bag = Bag(path, recording.source_sha256, len(recording.frames))
    for k, frame in enumerate(recording.frames):
        write_frame(bag, frame, k, stamp_of(k), recording)
    bag.close()
    return bag.counts


#: The faults of faults-ros2.mcap, by frame: (topic, kind, what, expect).
FAULTS = {
    0: (TOPIC_CAMERA_INFO, "camera_info_not_yet",
        "no CameraInfo yet: the first one arrives at frame 1", "skip"),
    2: (TOPIC_DEPTH, "data_size_mismatch",
        "16UC1 depth Image that declares 640x480 (step 1280) but carries 30 bytes of data",
        "skip"),
    4: (TOPIC_CLASSES, "unsupported_encoding",
        "segmentation Image with encoding bgr8 (not mono16)", "skip"),
    6: (TOPIC_CAMERA_INFO, "camera_info_missing",
        "this frame's CameraInfo is missing (frames 5 and 7 have theirs): the depth image "
        "has no CameraInfo with its stamp", "skip"),
    8: (TOPIC_DEPTH, "stamp_backwards",
        "depth Image whose header stamp is 50 ms before the previous depth image's "
        "(frame 7's stamp - 50 ms); log time stays frame 8's", "skip"),
    10: (TOPIC_DEPTH, "depth_32fc1",
         "depth Image in 32FC1: float32 metres, NaN = no return; round(m * 1000) gives "
         "SAREx's depth_mm exactly", "accept"),
}


def write_faults_bag(recording: Recording, path: Path, sidecar: Path) -> Dict[str, int]:
    """Writes the first FAULT_FRAMES frames with the FAULTS injected, and their sidecar."""
    frames = recording.frames[:FAULT_FRAMES]
    bag = Bag(path, recording.source_sha256, len(frames))
    listed = []
    for k, frame in enumerate(frames):
        ns = stamp_of(k)
        if k == 0:
            bag.write(TOPIC_TF_STATIC, camera_mount(ns, frame), ns, 0)
            bag.write(TOPIC_MAP, occupancy_grid(ns, recording.occupancy), ns, 0)
        bag.write(TOPIC_TF, robot_transform(ns, frame), ns, k)
        bag.write(TOPIC_POSE, robot_pose(ns, frame), ns, k)

        fault = FAULTS.get(k)
        kind = fault[1] if fault else None
        stamp = ns
        if kind not in ("camera_info_not_yet", "camera_info_missing"):
            bag.write(TOPIC_CAMERA_INFO, camera_info(ns, frame), ns, k)
        if kind == "data_size_mismatch":
            depth = depth_image(ns, frame)
            depth.update(width=640, height=480, step=2 * 640, data=depth["data"][:30])
        elif kind == "stamp_backwards":
            stamp = stamp_of(k - 1) - PERIOD_NS // 2
            depth = depth_image(stamp, frame)
        elif kind == "depth_32fc1":
            depth = depth_image_metres(ns, frame)
        else:
            depth = depth_image(ns, frame)
        bag.write(TOPIC_DEPTH, depth, ns, k)
        encoding = "bgr8" if kind == "unsupported_encoding" else "mono16"
        bag.write(TOPIC_CLASSES, class_image(ns, frame, encoding), ns, k)
        bag.write(TOPIC_CONFIDENCE, confidence_image(ns, frame), ns, k)

        if fault:
            topic, kind, what, expect = fault
            listed.append({
                "frame": k, "topic": topic, "log_time_ns": ns, "header_stamp_ns": stamp,
                "kind": kind, "what": what, "expect": expect,
            })
    bag.close()

    skipped = sorted({f["frame"] for f in listed if f["expect"] == "skip"})
    sidecar.write_text(json.dumps({
        "bag": path.name,
        "frames": len(frames),
        "stamp_start_ns": START_NS,
        "period_ns": PERIOD_NS,
        "faults": listed,
        "note": (
            "A frame is the depth image, segmentation, confidence and CameraInfo of one "
            "header stamp (exact-time match, as image_transport's camera subscriber does); "
            "a frame with a 'skip' fault is dropped whole, every other frame equals the "
            "SAREx frame of the same index."),
        "accepted_frames": [k for k in range(len(frames)) if k not in skipped],
    }, indent=2) + "\n")
    return bag.counts


def write_labels(recording: Recording, path: Path) -> None:
    """Writes class id -> name, from the recording's world truth (`sensor.truth`).

    The truth's `class_names` is the list that every `class_id` indexes (TruthObject,
    TruthFurniture, the segmentation); it must be as long as the labeller's `num_classes`.
    The file is a flat JSON object {"0": "table", ...}; NO_CLASS (65535, background) has no
    entry, so an id without one is background.
    """
    if recording.truth is None:
        sys.exit("the recording has no sensor.truth message: no class names")
    names = recording.truth["class_names"]
    num_classes = recording.frames[0].segmentation["num_classes"]
    if len(names) != num_classes:
        sys.exit(f"sensor.truth has {len(names)} class names, the segmentation {num_classes} classes")
    model = REPO / "pipelines" / "models" / "household.json"
    if model.is_file() and json.loads(model.read_text()).get("objects") != names:
        print(f"warning: {model} lists other class names than the recording", file=sys.stderr)
    # A flat object id -> name: NO_CLASS (background) is in no entry.
    path.write_text(json.dumps({str(i): name for i, name in enumerate(names)}, indent=2) + "\n")


def main() -> None:
    """Parses the arguments, gets the export, writes the bags and the side files."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--sarex", type=Path,
                        help="the SAREx CLI that exports the recording (default: "
                             "target/release/sarex, else target/debug/sarex)")
    source.add_argument("--jsonl", type=Path,
                        help="an existing `sarex export --jsonl --times` of the recording")
    parser.add_argument("--recording", type=Path, default=REPO / "recordings" / "default.mcap",
                        help="the SAREx recording (default: recordings/default.mcap)")
    parser.add_argument("--out-dir", type=Path, default=HERE,
                        help="where to write the bags (default: recordings/ros2)")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        jsonl = args.jsonl
        if jsonl is None:
            jsonl = Path(tmp) / "export.jsonl"
            export_jsonl(args.sarex or find_sarex(), args.recording, jsonl)
        recording = load_recording(jsonl)

    out = args.out_dir
    out.mkdir(parents=True, exist_ok=True)
    results = {
        "default-ros2.mcap": write_default_bag(recording, out / "default-ros2.mcap"),
        "faults-ros2.mcap": write_faults_bag(recording, out / "faults-ros2.mcap",
                                             out / "faults-ros2.json"),
    }
    write_labels(recording, out / "labels.json")
    for name, counts in results.items():
        size = os.path.getsize(out / name)
        print(f"{out / name}: {size} bytes ({size / 1e6:.2f} MB)")
        for topic, count in counts.items():
            print(f"  {topic:32} {count}")


if __name__ == "__main__":
    main()
