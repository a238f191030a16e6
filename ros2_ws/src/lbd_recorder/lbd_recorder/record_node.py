"""`ros2 run lbd_recorder record`: record a demonstration to a rosbag2 MCAP bag, losing nothing.

Subscribes raw (serialized) so messages go to the bag byte for byte, handed to a writer
thread (bag_thread.py: a Ctrl-C can't tear a record); types come from the
ROS graph, and a periodic graph scan picks up topics that appear later. Each subscription
takes the reliability and durability its publishers offer (as rosbag2 does), so reliable
topics are recorded reliably. Chunks are closed and fsync'ed every `chunk_period_s`
(bag_writer.py), so after a SIGKILL `recover` rebuilds all but the last chunk. Episode
marks (start, stop, discard) come from this node's services, which the teleop's keys
call; they go into the bag on /lbd/episode. On SIGINT or SIGTERM the bag is finished
(MCAP footer, metadata.yaml). A path that can't be written, or a disk that fills up, ends
the node with one line naming the bag and exit code 2. Messages lost while receiving
faster than writing (gaps in the publishers' sequence numbers, a full writer queue;
losses.py) are warned about while it happens, and counted in the closing line and in
metadata.yaml's custom_data.
"""

from __future__ import annotations

import importlib
import json
import sys

from khepera_common.node_main import run_node
from khepera_common.node_params import ParameterError, ParamSpec, declare_all, finite_range
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from std_srvs.srv import Trigger

from .bag_thread import ThreadedBagWriter
from .bag_writer import BagError, BagWriter, BagWriterOptions, khepera_msg_dirs
from .episodes import EPISODE_QOS_DEPTH, EPISODE_TOPIC, EpisodeBook
from .losses import SequenceGaps, loss_summary

DEMONSTRATION_TOPICS = [
    "/khepera/proximity",
    "/khepera/camera/image_raw",
    "/khepera/odom",
    "/khepera/teacher_cmd",
    "/khepera/wheel_cmd",
    "/khepera/wheel_speeds",
    "/khepera/heading_change",
    "/khepera/ground_truth",
    "/khepera/contact",
    "/clock",
]
RECORD_DEPTH = 1000  # queue per subscription: a camera burst must not overflow it
POLL_PERIOD_S = 0.05  # how often the chunk age is checked (adds to the chunk bound)
LOSS_REPORT_S = 2.0  # a loss warning at most this often, with what was lost since the last one
LOST_KEY = "lbd_recorder.lost_messages"  # metadata.yaml custom_data keys
LOST_DETAIL_KEY = "lbd_recorder.lost_messages_by_cause"

RECORD_PARAMS = [
    ParamSpec("output", "bag", "bag folder to create", lambda v: None if v else "must not be empty", read_only=True),
    ParamSpec(
        "topics",
        DEMONSTRATION_TOPICS,
        "topics to record (absolute names); /lbd/episode is always recorded",
        lambda v: None if v and all(t.startswith("/") for t in v) else f"must be absolute topic names, got {v!r}",
        read_only=True,
    ),
    ParamSpec("overwrite", False, "replace an existing bag (only a finished bag folder, nothing else)", read_only=True),
    ParamSpec(
        "chunk_period_s",
        0.5,
        "a chunk is written to disk at the latest this long after its first message, s",
        finite_range(0.01, 1.0),
        read_only=True,
    ),
    ParamSpec("fsync", True, "fsync each chunk (survives a power cut, not only a crash)", read_only=True),
    ParamSpec(
        "queue_limit_mb",
        256,
        "messages waiting for the disk, MiB; beyond it they are dropped and counted",
        lambda v: None if 1 <= v <= 65536 else f"must be 1 to 65536, got {v}",
        read_only=True,
    ),
]


def message_class(msgtype: str):
    """'pkg/msg/Name' -> the generated Python class (rosidl_runtime_py isn't on pip)."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def matching_qos(infos) -> QoSProfile:
    """Reliable only when every publisher is (a reliable reader can't match a best-effort
    writer); transient local only when every publisher is (latched topics)."""
    reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def offered_qos(infos) -> list:
    """The publishers' QoS profiles as rosbags writes them into metadata.yaml (rosbag2's
    offered_qos_profiles); rclpy's and rosbags' enums share their numbers."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def t(d):
        sec, nsec = divmod(int(d.nanoseconds), 1_000_000_000)
        return QosTime(sec, nsec)

    out = []
    for i in infos:
        q = i.qos_profile
        try:
            out.append(
                Qos(
                    QosHistory(int(q.history)),
                    int(q.depth),
                    QosReliability(int(q.reliability)),
                    QosDurability(int(q.durability)),
                    t(q.deadline),
                    t(q.lifespan),
                    QosLiveliness(int(q.liveliness)),
                    t(q.liveliness_lease_duration),
                    False,
                )
            )
        except (ValueError, TypeError):
            continue  # an enum value rosbags does not know: leave it out
    return out


class RecordNode(Node):
    def __init__(self):
        super().__init__("recorder")
        self.p = declare_all(self, RECORD_PARAMS)
        self.topics = [t for t in self.p["topics"] if t != EPISODE_TOPIC]
        try:
            self.bag = ThreadedBagWriter(
                BagWriter(
                    BagWriterOptions(
                        self.p["output"],
                        self.p["overwrite"],
                        tuple(khepera_msg_dirs()),
                        chunk_period_s=self.p["chunk_period_s"],
                        fsync=self.p["fsync"],
                    )
                ),
                max_queue_bytes=self.p["queue_limit_mb"] * 2**20,
            )
            self.bag.open()
            self.bag.add_topic(EPISODE_TOPIC, "std_msgs/msg/String")
        except BagError as exc:
            raise ParameterError(str(exc)) from None
        self.episodes = EpisodeBook()
        self.mark_pub = self.create_publisher(
            String, EPISODE_TOPIC, QoSProfile(depth=EPISODE_QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        )
        for event in ("start", "stop", "discard"):
            self.create_service(Trigger, f"~/{event}_episode", lambda req, res, e=event: self._mark(e, res))
        self._subs = {}
        self.gaps = SequenceGaps()
        self._reported = 0  # losses already warned about
        self._scan()
        self.create_timer(0.2, self._scan)
        self.create_timer(LOSS_REPORT_S, self._report_losses)
        self.create_timer(POLL_PERIOD_S, self.bag.poll)  # raises a writer-thread error (disk full) here
        self.get_logger().info(f"recording {self.topics} and {EPISODE_TOPIC} to {self.bag.path}")

    def _scan(self):
        types = dict(self.get_topic_names_and_types())
        for topic in self.topics:
            if topic in self._subs or topic not in types:
                continue
            msgtype = types[topic][0]
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # only a subscriber so far: wait for a publisher to learn its QoS
            try:
                cls = message_class(msgtype)
                self.bag.add_topic(topic, msgtype, offered_qos(infos))
            except (BagError, ImportError, AttributeError, ValueError) as exc:
                if isinstance(exc, BagError) and not self.bag.is_open:
                    raise
                self.get_logger().error(f"not recording {topic}: {exc}")
                self._subs[topic] = None
                continue
            qos = matching_qos(infos)
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, info, t=topic: self._write(t, data, info), qos, raw=True
            )
            self.get_logger().info(f"recording {topic} ({msgtype}, {qos.reliability.name.lower()})")

    def _write(self, topic, data: bytes, info=None):
        self.bag.write(topic, self.get_clock().now().nanoseconds, data)
        if info is not None:
            self.gaps.seen(
                topic, info.get("publication_sequence_number"), lambda: self._subs[topic].get_publisher_count()
            )

    def losses(self) -> tuple[dict, dict]:
        """(writer queue drops, sequence gaps), {topic: messages}."""
        return dict(self.bag.dropped), dict(self.gaps.missing)

    def _report_losses(self):
        dropped, gaps = self.losses()
        total = sum(dropped.values()) + sum(gaps.values())
        if total > self._reported:
            self.get_logger().warning(
                f"receiving faster than recording: {total - self._reported} messages lost "
                f"in the last {LOSS_REPORT_S:g} s; so far {loss_summary(dropped, gaps)}"
            )
            self._reported = total

    def _mark(self, event: str, response):
        now = self.get_clock().now().nanoseconds
        ok, text, mark = self.episodes.apply(event, now)
        response.success, response.message = ok, text
        if ok:
            msg = String(data=json.dumps(mark, sort_keys=True))
            self.bag.write(EPISODE_TOPIC, now, serialize_message(msg), always=True)
            self.bag.flush_chunk()  # a mark is on disk before the caller hears back
            self.mark_pub.publish(msg)
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)
        return response

    def _say(self, text: str):
        # After SIGINT/SIGTERM rclpy's context is already shut down: logging would try
        # /rosout and print an error, so the closing line goes straight to stderr.
        if self.context.ok():
            self.get_logger().info(text)
        else:
            print(f"[INFO] [{self.get_name()}]: {text}", file=sys.stderr, flush=True)

    def close(self):
        if not self.bag.is_open:  # a write error already ended it (and said so)
            self.bag.abort()
            return
        dropped, gaps = self.losses()
        self.bag.set_custom_data(LOST_KEY, str(sum(dropped.values()) + sum(gaps.values())))
        self.bag.set_custom_data(
            LOST_DETAIL_KEY, json.dumps({"writer_queue_full": dropped, "publisher_sequence_gaps": gaps}, sort_keys=True)
        )
        try:
            self.bag.finish()
        except BagError as exc:
            print(f"record: {exc}", file=sys.stderr, flush=True)
            return
        total = sum(self.bag.counts.values())
        self._say(f"closed {self.bag.path}: {total} messages {self.bag.counts}; {loss_summary(dropped, gaps)}")


def main(args=None):
    return run_node(RecordNode, "record", args, on_exit=RecordNode.close, config_errors=(ParameterError, BagError))


if __name__ == "__main__":
    sys.exit(main())
