"""`ros2 run lbd_recorder replay`: publish a bag on its own topics with its original timing.

Messages go out byte for byte (the bag's CDR, raw publishers) at bag time / `rate`, from
`start_offset_s` into the bag, once or in a loop; with `clock` the node publishes the bag
time on /clock (the bag's own /clock messages are then not replayed), so nodes started
with use_sim_time follow the demonstration's time line. The player runs in its own thread
(a sleep until each message's due time), the node's executor serves parameters and /clock.
"""

from __future__ import annotations

import sys
import threading
import time

from khepera_common.node_main import run_node
from khepera_common.node_params import ParameterError, ParamSpec, declare_all, finite_range, int_range
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from .bag_reader import open_reader
from .bag_writer import BagError
from .record_node import message_class

# Reliable publishers reach reliable and best-effort subscribers alike.
REPLAY_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _durability(qos) -> int:
    """A recorded profile's durability as a number: rosbags reads it back as its
    QosDurability enum (a plain Enum, not an int); rclpy's policy numbers are the same."""
    d = getattr(qos, "durability", 0)
    return int(getattr(d, "value", d))


def replay_qos(conn) -> QoSProfile:
    """Reliable (reaches every subscriber); transient local when every recorded publisher
    of the topic was (latched topics such as a map stay latched)."""
    profiles = getattr(conn.ext, "offered_qos_profiles", None) or []
    latched = bool(profiles) and all(_durability(q) == int(DurabilityPolicy.TRANSIENT_LOCAL) for q in profiles)
    if not latched:
        return REPLAY_QOS
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


REPLAY_PARAMS = [
    ParamSpec("bag", "", "bag folder to play", lambda v: None if v else "must name a bag folder", read_only=True),
    ParamSpec("rate", 1.0, "playback speed factor (2 = twice as fast)", finite_range(0.01, 100.0), read_only=True),
    ParamSpec("loop", False, "start again at the end", read_only=True),
    ParamSpec("start_offset_s", 0.0, "skip this much of the bag's beginning, s", finite_range(0.0), read_only=True),
    ParamSpec(
        "topics", [], "topics to play (absolute names); []: all", read_only=True, empty_type=Parameter.Type.STRING_ARRAY
    ),
    ParamSpec("clock", False, "publish the bag time on /clock", read_only=True),
    ParamSpec(
        "clock_rate_hz",
        40.0,
        "/clock publishing rate, Hz (rosbag2's default)",
        finite_range(1.0, 1000.0),
        read_only=True,
    ),
    ParamSpec(
        "wait_for_subscribers",
        0,
        "before playing, wait until every played topic has this many subscribers",
        int_range(0, 100),
        read_only=True,
    ),
    ParamSpec("exit_when_done", True, "leave once the bag has been played (without loop)", read_only=True),
]


class ReplayNode(Node):
    def __init__(self):
        super().__init__("replay")
        self.p = declare_all(self, REPLAY_PARAMS)
        wanted = {t for t in self.p["topics"] if t}
        try:
            reader = open_reader(self.p["bag"])
        except BagError as exc:
            raise ParameterError(str(exc)) from None
        try:
            conns = list(reader.connections)
            self.start_ns, self.end_ns = reader.start_time, reader.end_time
        finally:
            reader.close()
        missing = wanted - {c.topic for c in conns}
        if missing:
            raise ParameterError(
                f"bag {self.p['bag']} has no topic(s) {sorted(missing)} (has {sorted({c.topic for c in conns})})"
            )
        self.pubs = {}
        for c in conns:
            if (wanted and c.topic not in wanted) or (self.p["clock"] and c.topic == "/clock") or c.topic in self.pubs:
                continue
            try:
                cls = message_class(c.msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warning(f"not replaying {c.topic}: type {c.msgtype} is not installed")
                continue
            self.pubs[c.topic] = self.create_publisher(cls, c.topic, replay_qos(c))
        self.topics = sorted(self.pubs)
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS) if self.p["clock"] else None
        self.bag_now_ns = None
        if self.clock_pub is not None:
            self.create_timer(1.0 / self.p["clock_rate_hz"], self._publish_clock)
        self._stop = threading.Event()
        self.finished = threading.Event()
        self.played = 0
        self._thread = threading.Thread(target=self._play, daemon=True)
        self._thread.start()
        self.get_logger().info(f"replaying {self.topics} from {self.p['bag']} at rate {self.p['rate']}")

    def _publish_clock(self):
        if self.bag_now_ns is not None:
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(int(self.bag_now_ns), 1_000_000_000)
            self.clock_pub.publish(msg)

    def _wait_subscribers(self):
        need = self.p["wait_for_subscribers"]
        while need and not self._stop.is_set():
            if all(self.pubs[t].get_subscription_count() >= need for t in self.topics):
                return
            time.sleep(0.02)

    def _play(self):
        try:
            self._wait_subscribers()
            rate, first = self.p["rate"], self.start_ns + int(self.p["start_offset_s"] * 1e9)
            while not self._stop.is_set():
                self._play_once(first, rate)
                if not self.p["loop"]:
                    break
        except BagError as exc:
            self.get_logger().error(str(exc))
        finally:
            self.finished.set()
            if self.p["exit_when_done"] and not self._stop.is_set():
                time.sleep(0.2)  # reliable deliveries finish before the node goes
                self.context.try_shutdown()

    def _play_once(self, first_ns: int, rate: float):
        reader = open_reader(self.p["bag"])
        try:
            conns = [c for c in reader.connections if c.topic in self.pubs]
            if not conns:  # (an empty list would mean "all" to AnyReader)
                return
            wall0 = time.monotonic()
            self.bag_now_ns = first_ns
            for conn, t, raw in reader.messages(connections=conns, start=first_ns):
                due = wall0 + (t - first_ns) * 1e-9 / rate
                while not self._stop.is_set():
                    left = due - time.monotonic()
                    if left <= 0:
                        break
                    self.bag_now_ns = first_ns + int((time.monotonic() - wall0) * rate * 1e9)
                    time.sleep(min(left, 0.01))
                if self._stop.is_set():
                    return
                self.bag_now_ns = t
                self.pubs[conn.topic].publish(bytes(raw))
                self.played += 1
        finally:
            reader.close()

    def close(self):
        self._stop.set()
        self._thread.join(2)
        text = f"replayed {self.played} messages"
        if self.context.ok():
            self.get_logger().info(text)
        else:
            print(f"[INFO] [{self.get_name()}]: {text}", file=sys.stderr, flush=True)


def main(args=None):
    return run_node(ReplayNode, "replay", args, on_exit=ReplayNode.close)


if __name__ == "__main__":
    sys.exit(main())
