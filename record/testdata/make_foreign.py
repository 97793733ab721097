#!/usr/bin/env python3
"""Writes the foreign MCAP files that sarex-record's tests read.

"Foreign" means written by another library (the PyPI `mcap` package, not the Rust crate
sarex uses), with encodings sarex does and does not decode. Every payload is a known
function of its index, so the tests can check content, not only counts:

  unchunked.mcap     no chunks; /chatter json + jsonschema (10 messages, 10 Hz),
                     /raw schemaless json (5 messages, 5 Hz); 2 attachments, 2 metadata records
  lz4.mcap           lz4 chunks (small chunk size); /pose json (30, 20 Hz) and
                     /camera protobuf with a fake schema (20, 10 Hz)
  zstd-nosummary.mcap  zstd chunks and NO summary section (footer summary_start = 0);
                     /scan cdr with a ros2msg schema (12, 4 Hz) and /status json (6, 2 Hz)
  brotli.mcap        three chunks of 10 /count json messages (10 Hz); the second chunk is labelled
                     `brotli` (a compression sarex cannot decompress), so only 20 are readable,
                     while the summary's statistics count all 30

Regenerate (needs Python 3 and `pip install mcap==1.6.0 lz4 zstandard`):

    python3 record/testdata/make_foreign.py record/testdata
"""

import json
import sys
from pathlib import Path

import mcap.writer
from mcap.writer import CompressionType, IndexType, Writer

SECOND = 1_000_000_000
T0 = 1_700_000_000 * SECOND  # 2023-11-14 22:13:20 UTC


def chatter(i):
    return json.dumps({"seq": i, "text": f"hello {i}"}, separators=(",", ":")).encode()


def raw(i):
    return json.dumps({"raw": i}, separators=(",", ":")).encode()


def pose(i):
    return json.dumps({"x": i * 0.5, "y": -i, "frame": "map"}, separators=(",", ":")).encode()


def camera(i):
    # Not real protobuf: sarex must never try to decode it.
    return bytes([0x0A, 0x04]) + i.to_bytes(4, "little") + b"\x12\x03jpg"


def scan(i):
    # A CDR-looking payload: encapsulation header then little-endian floats.
    return b"\x00\x01\x00\x00" + bytes([i]) * 16


def status(i):
    return json.dumps({"ok": i % 2 == 0, "step": i}, separators=(",", ":")).encode()


def count(i):
    return json.dumps({"n": i}, separators=(",", ":")).encode()


CHATTER_SCHEMA = json.dumps(
    {"type": "object", "properties": {"seq": {"type": "integer"}, "text": {"type": "string"}}}
).encode()


def write_unchunked(path):
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start(profile="", library="make_foreign.py (python mcap)")
        chat_schema = w.register_schema("Chatter", "jsonschema", CHATTER_SCHEMA)
        chat = w.register_channel("/chatter", "json", chat_schema, {"origin": "python"})
        raw_ch = w.register_channel("/raw", "json", 0)
        for i in range(10):
            t = T0 + i * SECOND // 10
            w.add_message(chat, log_time=t, publish_time=t, data=chatter(i), sequence=i)
            if i % 2 == 0:
                w.add_message(raw_ch, log_time=t + 1, publish_time=t, data=raw(i // 2), sequence=i // 2)
        w.add_attachment(T0, T0 + SECOND // 2, "pipeline.toml", "application/toml", b"[stages]\n" * 10)
        w.add_attachment(0, T0, "notes.txt", "text/plain", b"foreign file")
        w.add_metadata("run", {"seed": "7", "robot": "sim"})
        w.add_metadata("empty", {})
        w.finish()


def write_lz4(path):
    """lz4.mcap: /pose at 20 Hz and /camera at 10 Hz, in time order."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.LZ4, chunk_size=512)
        w.start(profile="ros2", library="make_foreign.py (python mcap)")
        pose_schema = w.register_schema("Pose", "jsonschema", b'{"type":"object"}')
        pose_ch = w.register_channel("/pose", "json", pose_schema)
        cam_schema = w.register_schema(
            "foxglove.CompressedImage", "protobuf", b"\x0a\x0bnot a real FileDescriptorSet"
        )
        cam_ch = w.register_channel("/camera", "protobuf", cam_schema)
        cam_i = 0
        for i in range(30):
            t = T0 + i * SECOND // 20
            w.add_message(pose_ch, log_time=t, publish_time=t, data=pose(i), sequence=i)
            if i % 2 == 1 and cam_i < 20:
                w.add_message(cam_ch, log_time=t, publish_time=t, data=camera(cam_i), sequence=cam_i)
                cam_i += 1
        # 15 camera frames so far (odd i); five more after the poses, still at 10 Hz.
        while cam_i < 20:
            t = T0 + (2 * cam_i + 1) * SECOND // 20
            w.add_message(cam_ch, log_time=t, publish_time=t, data=camera(cam_i), sequence=cam_i)
            cam_i += 1
        w.finish()


def write_zstd_nosummary(path):
    with open(path, "wb") as f:
        w = Writer(
            f,
            compression=CompressionType.ZSTD,
            chunk_size=256,
            index_types=IndexType.NONE,
            repeat_channels=False,
            repeat_schemas=False,
            use_statistics=False,
            use_summary_offsets=False,
        )
        w.start(profile="ros2", library="make_foreign.py (python mcap)")
        scan_schema = w.register_schema("sensor_msgs/msg/LaserScan", "ros2msg", b"float32[] ranges\n")
        scan_ch = w.register_channel("/scan", "cdr", scan_schema)
        status_ch = w.register_channel("/status", "json", 0)
        for i in range(12):
            t = T0 + i * SECOND // 4
            w.add_message(scan_ch, log_time=t, publish_time=t, data=scan(i), sequence=i)
            if i % 2 == 0:
                w.add_message(status_ch, log_time=t, publish_time=t, data=status(i // 2), sequence=i // 2)
        w.finish()


def write_brotli(path):
    real_chunk = mcap.writer.Chunk
    made = []

    def relabelled_chunk(**fields):
        made.append(fields["compression"])
        if len(made) == 2:
            fields["compression"] = "brotli"
        return real_chunk(**fields)

    mcap.writer.Chunk = relabelled_chunk
    try:
        with open(path, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="", library="make_foreign.py (python mcap)")
            ch = w.register_channel("/count", "json", 0)
            for i in range(30):
                t = T0 + i * SECOND // 10
                w.add_message(ch, log_time=t, publish_time=t, data=count(i), sequence=i)
                if i % 10 == 9:
                    w.flush()
            w.finish()
    finally:
        mcap.writer.Chunk = real_chunk
    assert len(made) == 3, made


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent)
    write_unchunked(out / "unchunked.mcap")
    write_lz4(out / "lz4.mcap")
    write_zstd_nosummary(out / "zstd-nosummary.mcap")
    write_brotli(out / "brotli.mcap")


if __name__ == "__main__":
    main()
