"""Rewrite a ROS1 bag message by message (for fault tests): a second writer, not synthetic_bag's."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer


def rewrite_bag(src: Path, dst: Path, edit: Callable[[str, object, int], tuple[object, int] | None]) -> Path:
    """Copy src (ROS1) to dst, each message through edit(topic, msg, log_ns) -> (msg, log_ns),
    or None to drop it. Messages stay in the order read (by log time)."""
    with AnyReader([src]) as reader, Writer(dst) as writer:
        ts = reader.typestore  # the bag's own message definitions
        conns = {}
        for c in reader.connections:
            conns[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=ts)
        for c, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, c.msgtype)
            out = edit(c.topic, msg, log_ns)
            if out is None:
                continue
            msg, log_ns = out
            writer.write(conns[c.id], log_ns, ts.serialize_ros1(msg, c.msgtype))
    return dst
