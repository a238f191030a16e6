"""A recorder that receives faster than it writes says so: gaps in the publishers' sequence
numbers and a full writer queue are counted, warned about while it happens, and written in
the closing line and in metadata.yaml's custom_data. The recorder process over real DDS,
the real writer thread over a real bag."""

import json
import threading
import time

import yaml
from rclpy.serialization import serialize_message

from khepera_msgs.msg import Proximity
from std_msgs.msg import String
from lbd_recorder.bag_reader import topic_counts
from lbd_recorder.bag_thread import ThreadedBagWriter
from lbd_recorder.bag_writer import BagWriter, BagWriterOptions, khepera_msg_dirs
from lbd_recorder.losses import SequenceGaps, loss_summary
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import NodeProcess, Probe


def custom_data(bag):
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return info.get("custom_data") or {}


def test_sequence_gaps_one_publisher_and_several():
    g = SequenceGaps()
    one = lambda: 1  # noqa: E731
    assert [g.seen("/a", s, one) for s in (7, 8, 9, 12, 13, 20)] == [0, 0, 0, 2, 0, 6]  # joined at 7: no gap
    assert g.missing == {"/a": 8}
    assert g.seen("/a", 1, one) == 0 and g.seen("/a", 2, one) == 0  # a restarted publisher
    assert g.seen("/a", None, one) == 0  # middleware without numbers
    two = lambda: 2  # noqa: E731
    h = SequenceGaps()
    # two publishers interleaved, the second joining at 500; 3 and 502, 503 never arrive
    seqs = [1, 2, 500, 4, 501, 5, 504, 6]
    assert sum(h.seen("/b", s, two) for s in seqs) == 3
    assert h.missing == {"/b": 3}
    assert loss_summary({}, {}) == "nothing lost"
    assert loss_summary({"/c": 2}, {"/b": 3}).startswith("lost 5 messages")


def test_a_full_writer_queue_drops_and_counts_instead_of_growing(tmp_path):
    bag = tmp_path / "q"
    w = ThreadedBagWriter(
        BagWriter(BagWriterOptions(bag, msg_dirs=tuple(khepera_msg_dirs()))), max_queue_bytes=10_000
    ).open()
    w.add_topic("/p", "khepera_msgs/msg/Proximity")
    w.add_topic("/lbd/episode", "std_msgs/msg/String")
    cdr = serialize_message(Proximity())
    release, busy = threading.Event(), threading.Event()

    def hold():  # the writer thread stuck on a slow disk
        busy.set()
        release.wait(30)

    t = threading.Thread(target=w._call, args=(hold,))
    t.start()
    busy.wait(10)
    fits = 10_000 // len(cdr)
    taken = [w.write("/p", i + 1, cdr) for i in range(fits + 25)]
    assert taken.count(True) == fits and w.dropped == {"/p": 25}
    assert w.write("/lbd/episode", 10**9, serialize_message(String(data="{}")), always=True)  # a mark
    release.set()
    t.join(10)
    w.set_custom_data("lbd_recorder.lost_messages", "25")
    w.finish()
    assert topic_counts(bag) == {"/p": fits, "/lbd/episode": 1}
    assert custom_data(bag) == {"lbd_recorder.lost_messages": "25"}


def test_a_flood_is_counted_warned_and_written_in_the_bag(tmp_path):
    bag = tmp_path / "flood"
    node = NodeProcess("lbd_recorder", "record", params={"output": str(bag), "topics": ["/khepera/proximity"]})
    node.start()
    probe = Probe("flood")
    try:
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
        pub = probe.publisher(Proximity, "/khepera/proximity", qos=qos)
        node.wait_for_log("recording /khepera/proximity")
        probe.wait_for_subscribers(pub)
        sent = 0
        msg = Proximity()
        for _ in range(4):  # bursts far faster than a Python executor takes them
            for _ in range(15_000):
                pub.publish(msg)
                sent += 1
            time.sleep(0.5)
        warning = node.wait_for_log("receiving faster than recording", timeout=30)
        assert "messages lost" in warning
        time.sleep(1.0)  # the last messages in flight (delivery, not timing)
        assert node.stop() == 0
    finally:
        node.stop()
        probe.close()
    closing = node.wait_for_log("closed")
    recorded = topic_counts(bag)["/khepera/proximity"]
    meta = custom_data(bag)
    lost = int(meta["lbd_recorder.lost_messages"])
    detail = json.loads(meta["lbd_recorder.lost_messages_by_cause"])
    assert recorded < sent and lost > 0, (recorded, lost, sent)
    assert recorded + lost <= sent  # a lost message is never one recorded
    assert lost == sum(detail["publisher_sequence_gaps"].values()) + sum(detail["writer_queue_full"].values())
    assert f"lost {lost} messages" in closing
