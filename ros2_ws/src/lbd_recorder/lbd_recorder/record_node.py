"""`ros2 run lbd_recorder record`: record topics to a rosbag2 MCAP bag.

Subscribes raw (serialized) so messages go to the bag byte for byte; types come from the
ROS graph. Topics that appear later are picked up by a periodic graph scan. On SIGINT or
SIGTERM the bag is closed properly (MCAP footer, metadata.yaml).
"""
from __future__ import annotations

import importlib
import sys

from khepera_common.node_main import run_node
from khepera_common.node_params import ParameterError, ParamSpec, declare_all
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .bag_writer import BagError, BagWriter, BagWriterOptions, khepera_msg_dirs

# Best effort subscriptions match both reliable and best-effort publishers.
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)

RECORD_PARAMS = [
    ParamSpec("output", "bag", "bag folder to create", lambda v: None if v else "must not be empty", read_only=True),
    ParamSpec("topics", ["/khepera/proximity", "/khepera/wheel_cmd", "/khepera/wheel_speeds", "/khepera/odom",
                         "/khepera/ground_truth", "/khepera/contact", "/clock"],
              "topics to record (absolute names)",
              lambda v: None if v and all(t.startswith("/") for t in v) else f"must be absolute topic names, got {v!r}",
              read_only=True),
    ParamSpec("overwrite", False, "replace an existing bag folder", read_only=True),
]


def message_class(msgtype: str):
    """'pkg/msg/Name' -> the generated Python class (rosidl_runtime_py isn't on pip)."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class RecordNode(Node):
    def __init__(self):
        super().__init__("recorder")
        self.p = declare_all(self, RECORD_PARAMS)
        try:
            self.bag = BagWriter(BagWriterOptions(self.p["output"], self.p["overwrite"], tuple(khepera_msg_dirs())))
            self.bag.open()
        except BagError as exc:
            raise ParameterError(str(exc)) from None
        self._subs = {}
        self._scan()
        self.create_timer(0.2, self._scan)
        self.get_logger().info(f"recording {list(self.p['topics'])} to {self.bag.path}")

    def _scan(self):
        types = dict(self.get_topic_names_and_types())
        for topic in self.p["topics"]:
            if topic in self._subs or topic not in types:
                continue
            msgtype = types[topic][0]
            try:
                self.bag.add_topic(topic, msgtype)
            except BagError as exc:
                self.get_logger().error(str(exc))
                self._subs[topic] = None
                continue
            self._subs[topic] = self.create_subscription(
                message_class(msgtype), topic, lambda data, t=topic: self._write(t, data), RECORD_QOS, raw=True)
            self.get_logger().info(f"recording {topic} ({msgtype})")

    def _write(self, topic, data: bytes):
        self.bag.write(topic, self.get_clock().now().nanoseconds, data)

    def close(self):
        self.bag.finish()
        total = sum(self.bag.counts.values())
        self.get_logger().info(f"closed {self.bag.path}: {total} messages {self.bag.counts}")


def main(args=None):
    return run_node(RecordNode, "record", args, on_exit=RecordNode.close)


if __name__ == "__main__":
    sys.exit(main())
