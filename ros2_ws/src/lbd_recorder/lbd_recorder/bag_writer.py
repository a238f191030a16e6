"""Writing rosbag2 bags with MCAP storage from serialized (CDR) messages.

Shaped like mcap_ros2's writer: an options object, open/write/close, a context manager,
a finish() that is safe to call twice, nanosecond timestamps. The heavy lifting (MCAP
framing, metadata.yaml, type hashes) is rosbags'; this module adds the project's
message definitions to its type store and checks what callers hand it.
"""
from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore


class BagError(RuntimeError):
    pass


def project_typestore(msg_dirs=()):
    """The Jazzy type store plus every .msg under msg_dirs (e.g. share/khepera_msgs/msg)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for d in msg_dirs:
        d = pathlib.Path(d)
        pkg = d.parent.name
        for f in sorted(d.glob("*.msg")):
            types.update(get_types_from_msg(f.read_text(), f"{pkg}/msg/{f.stem}"))
    if types:
        store.register(types)
    return store


def khepera_msg_dirs():
    """share/<pkg>/msg folders of the project's interface packages, via the ament index."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    dirs = []
    for pkg in ("khepera_msgs",):
        try:
            dirs.append(pathlib.Path(get_package_share_directory(pkg)) / "msg")
        except PackageNotFoundError:
            pass
    return dirs


@dataclass
class BagWriterOptions:
    path: pathlib.Path
    overwrite: bool = False
    msg_dirs: tuple = field(default_factory=tuple)


class BagWriter:
    def __init__(self, options: BagWriterOptions):
        self.options = options
        self.path = pathlib.Path(options.path)
        self._writer = None
        self._connections = {}
        self.counts = {}
        self._store = project_typestore(options.msg_dirs)

    def open(self) -> "BagWriter":
        if self.path.exists():
            if not self.options.overwrite:
                raise BagError(f"bag {self.path} exists already (set overwrite to replace it)")
            import shutil
            shutil.rmtree(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        return self

    def add_topic(self, topic: str, msgtype: str):
        """msgtype like 'khepera_msgs/msg/Proximity'."""
        if self._writer is None:
            raise BagError("bag writer is not open")
        if topic in self._connections:
            return
        if msgtype not in self._store.fielddefs:
            raise BagError(f"topic {topic}: type {msgtype} is unknown to the bag's type store")
        self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self._store)
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, cdr: bytes):
        if topic not in self._connections:
            raise BagError(f"topic {topic} was never added")
        self._writer.write(self._connections[topic], int(timestamp_ns), cdr)
        self.counts[topic] += 1

    def finish(self):
        """Close the bag (writes the MCAP footer and metadata.yaml); safe to call twice."""
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()

    close = finish

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.finish()
