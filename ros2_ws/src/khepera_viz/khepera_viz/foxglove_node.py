"""`ros2 run khepera_viz foxglove`: chosen ROS 2 topics served over the Foxglove WebSocket
protocol (foxglove-sdk), so the Foxglove app connects to the live sim or robot
(Open connection -> Foxglove WebSocket -> ws://HOST:PORT).

Each topic is subscribed raw (the CDR bytes as published) and forwarded unchanged on a
channel with message encoding `cdr` and its ROS 2 schema (`ros2msg`: the definition with
its dependencies, as in an MCAP file), so Foxglove decodes it as it decodes a bag. Topics
that appear later are picked up by a graph scan; latched topics (the world markers) are
sent again to each client that subscribes.

Clients connect to a front (ws_relay) that accepts both names of the protocol,
`foxglove.sdk.v1` and `foxglove.websocket.v1` (Lichtblick, older Foxglove), and relays to
the SDK's server, which listens on a loopback port of its own.
"""

from __future__ import annotations

import importlib
import pathlib
import sys
import threading

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from khepera_common.node_main import run_node
from khepera_common.node_params import ParameterError, ParamSpec, declare_all, finite_range, int_range

DEFAULT_TOPICS = [
    "/tf",
    "/sim/world_markers",
    "/khepera/ir_markers",
    "/khepera/odom",
    "/khepera/ground_truth",
    "/khepera/proximity",
    "/khepera/wheel_speeds",
    "/khepera/wheel_cmd",
    "/khepera/contact",
    "/khepera/heading_change",
    "/sim/top_view",
    "/clock",
]


def _topics_check(v):
    if not all(isinstance(t, str) and t.startswith("/") for t in v):
        return f"must be absolute topic names ([] = every topic), got {list(v)!r}"
    return None


PARAMS = [
    ParamSpec(
        "host",
        "127.0.0.1",
        "address to listen on (0.0.0.0: every interface)",
        lambda v: None if v else "must not be empty",
        read_only=True,
    ),
    ParamSpec(
        "port",
        8765,
        "WebSocket port (Foxglove's default 8765; 0 = any free port, printed at start)",
        int_range(0, 65535),
        read_only=True,
    ),
    ParamSpec(
        "topics", DEFAULT_TOPICS, "topics to serve (absolute names); [] = every topic", _topics_check, read_only=True
    ),
    ParamSpec(
        "scan_period_s",
        0.5,
        "how often the ROS graph is scanned for the topics, s",
        finite_range(0.05, 60.0),
        read_only=True,
    ),
]


def message_class(msgtype: str):
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def schema_store():
    """rosbags' Jazzy type store plus the workspace's own interfaces (khepera_msgs)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for pkg in ("khepera_msgs",):
        try:
            share = pathlib.Path(get_package_share_directory(pkg)) / "msg"
        except PackageNotFoundError:
            continue
        for f in sorted(share.glob("*.msg")):
            types.update(get_types_from_msg(f.read_text(), f"{pkg}/msg/{f.stem}"))
    store.register(types)
    return store


def ros2msg_schema(store, msgtype: str) -> bytes:
    """The `ros2msg` schema text of a type: its definition, then each dependency after a
    line of '=' and 'MSG: pkg/Name' (the MCAP ros2msg profile, which Foxglove reads)."""
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    return text.encode()


class FoxgloveBridgeNode(Node):
    def __init__(self):
        super().__init__("foxglove_bridge")
        self.p = declare_all(self, PARAMS)
        import foxglove

        self._fox = foxglove
        self._store = schema_store()
        self._channels = {}  # topic -> foxglove.Channel (or None: type unknown)
        self._latched = {}  # topic -> last message bytes, for clients that subscribe later
        self._resend = set()
        self._lock = threading.Lock()
        bridge = self

        class Listener(foxglove.ServerListener):
            def on_subscribe(self, client, channel):
                with bridge._lock:
                    bridge._resend.add(channel.topic)

        from .ws_relay import FoxgloveFront

        self.server = foxglove.start_server(name="khepera", host="127.0.0.1", port=0, server_listener=Listener())
        try:
            self.front = FoxgloveFront(self.p["host"], self.p["port"], self.server.port)
        except OSError as exc:  # a port in use, an address that is not this machine's
            self.server.stop()
            raise ParameterError(f"can't serve on {self.p['host']}:{self.p['port']}: {exc.strerror or exc}") from None
        self._scan()
        self.create_timer(self.p["scan_period_s"], self._scan)
        self.create_timer(0.1, self._resend_latched)
        self.get_logger().info(
            f"Foxglove WebSocket server on ws://{self.p['host']}:{self.front.port} "
            f"serving {list(self.p['topics']) or 'every topic'}"
        )

    def _qos(self, topic):
        infos = self.get_publishers_info_by_topic(topic)
        reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        return latched, QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=10 if not latched else 1,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )

    def _scan(self):
        wanted = set(self.p["topics"])
        for topic, types in self.get_topic_names_and_types():
            if topic in self._channels or (wanted and topic not in wanted) or not types:
                continue
            if not self.get_publishers_info_by_topic(topic):
                continue  # only subscribers so far: no QoS to match yet
            msgtype = types[0]
            try:
                schema = ros2msg_schema(self._store, msgtype)
                cls = message_class(msgtype)
            except Exception as exc:  # a type neither rosbags nor the workspace knows
                self.get_logger().warning(f"not serving {topic}: type {msgtype} unknown ({exc})")
                self._channels[topic] = None
                continue
            channel = self._fox.Channel(
                topic, message_encoding="cdr", schema=self._fox.Schema(name=msgtype, encoding="ros2msg", data=schema)
            )
            latched, qos = self._qos(topic)
            self._channels[topic] = channel
            self.create_subscription(
                cls, topic, lambda data, t=topic, c=channel, k=latched: self._forward(t, c, k, data), qos, raw=True
            )
            self.get_logger().info(f"serving {topic} ({msgtype}{', latched' if latched else ''})")

    def _forward(self, topic, channel, latched, data: bytes):
        if latched:
            self._latched[topic] = data
        channel.log(data, log_time=self.get_clock().now().nanoseconds)

    def _resend_latched(self):
        with self._lock:
            pending, self._resend = self._resend, set()
        for topic in pending:
            if topic in self._latched and self._channels.get(topic) is not None:
                self._channels[topic].log(self._latched[topic], log_time=self.get_clock().now().nanoseconds)

    def close(self):
        self.front.stop()
        self.server.stop()


TOPICS = ["serves each chosen topic as a Foxglove channel (cdr, ros2msg schema); subscribes them raw"]


def main(args=None):
    return run_node(FoxgloveBridgeNode, "[foxglove] error", args, on_exit=lambda n: n.close(), topics=TOPICS)


if __name__ == "__main__":
    sys.exit(main())
