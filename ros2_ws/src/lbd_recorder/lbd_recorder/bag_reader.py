"""Reading the project's bags back (a second, independent reader: rosbags' AnyReader)."""

from __future__ import annotations

import pathlib

import numpy as np
from rosbags.highlevel import AnyReader

from .bag_writer import BagError, khepera_msg_dirs, project_typestore


def open_reader(path) -> AnyReader:
    path = pathlib.Path(path)
    if not path.exists():
        raise BagError(f"bag {path}: no such file or folder")
    try:
        reader = AnyReader([path], default_typestore=project_typestore(khepera_msg_dirs()))
        reader.open()
    except Exception as exc:  # rosbags raises several types for damaged bags
        raise BagError(f"bag {path} can't be read: {exc}") from None
    return reader


def read_topic(path, topic: str) -> list:
    """[(timestamp_ns, message)] of one topic, in bag order."""
    reader = open_reader(path)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            raise BagError(f"bag {path} has no topic {topic} (has {sorted({c.topic for c in reader.connections})})")
        return [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(connections=conns)]
    finally:
        reader.close()


def topic_counts(path) -> dict:
    reader = open_reader(path)
    try:
        return {c.topic: c.msgcount for c in reader.connections}
    finally:
        reader.close()


def poses_from_odometry(messages) -> np.ndarray:
    """(N, 4) rows of (t s from the message header, x m, y m, theta rad)."""
    rows = []
    for _, m in messages:
        q = m.pose.pose.orientation
        rows.append(
            (
                m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
                m.pose.pose.position.x,
                m.pose.pose.position.y,
                2.0 * np.arctan2(q.z, q.w),
            )
        )
    return np.array(rows).reshape(-1, 4)
