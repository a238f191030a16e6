"""`ros2 run lbd_recorder replay` through DDS: a bag's messages come back on their topics,
in order, byte for byte, with the rate factor, a start offset, a loop and /clock."""

import pytest
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from khepera_msgs.msg import Proximity, WheelSpeeds
from lbd_recorder.bag_writer import BagWriter, BagWriterOptions, khepera_msg_dirs
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ros_harness import NodeProcess, Probe

# reliable and deep: nothing the replay sends may be lost on the probe's side
ALL = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)

T0 = 1_700_000_000 * 10**9


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "demo"
    with BagWriter(BagWriterOptions(path, msg_dirs=tuple(khepera_msg_dirs()))) as w:
        w.add_topic("/khepera/proximity", "khepera_msgs/msg/Proximity")
        w.add_topic("/khepera/teacher_cmd", "khepera_msgs/msg/WheelSpeeds")
        for i in range(20):  # 2 s at 10 Hz
            m = Proximity()
            m.header.stamp.sec, m.raw = i, [i] * 8
            w.write("/khepera/proximity", T0 + i * 100_000_000, serialize_message(m))
            w.write(
                "/khepera/teacher_cmd",
                T0 + i * 100_000_000 + 1,
                serialize_message(WheelSpeeds(left=float(i), right=-float(i))),
            )
    return path


def play(bag, probe, subs, **params):
    node = NodeProcess("lbd_recorder", "replay", params={"bag": str(bag), "wait_for_subscribers": 1, **params})
    node.start()
    return node


def test_replay_in_order_with_rate_and_clock(bag):
    with Probe("replay_test") as probe:
        prox = probe.subscribe(Proximity, "/khepera/proximity", qos=ALL)
        cmd = probe.subscribe(WheelSpeeds, "/khepera/teacher_cmd", qos=ALL)
        clock = probe.subscribe(Clock, "/clock", qos=ALL)
        node = play(bag, probe, [prox, cmd], rate=4.0, clock=True)
        assert node.wait_exit(60) == 0, node.log
        assert [m.header.stamp.sec for m in probe.messages(prox)] == list(range(20))
        assert [m.left for m in probe.messages(cmd)] == [float(i) for i in range(20)]
        stamps = [c.clock.sec * 10**9 + c.clock.nanosec for c in probe.messages(clock)]
        assert stamps and stamps == sorted(stamps)
        assert T0 <= stamps[0] and stamps[-1] <= T0 + 2 * 10**9
        assert len(stamps) >= 5  # 0.5 s of playback at 40 Hz, at least a few
        assert "replayed 40 messages" in node.log


def test_start_offset_and_loop(bag):
    with Probe("replay_test2") as probe:
        prox = probe.subscribe(Proximity, "/khepera/proximity", qos=ALL)
        node = play(bag, probe, [prox], rate=10.0, start_offset_s=1.5, topics=["/khepera/proximity"])
        assert node.wait_exit(60) == 0, node.log
        assert [m.header.stamp.sec for m in probe.messages(prox)] == [15, 16, 17, 18, 19]
        probe.clear(prox)
        with NodeProcess(
            "lbd_recorder",
            "replay",
            params={
                "bag": str(bag),
                "rate": 20.0,
                "loop": True,
                "wait_for_subscribers": 1,
                "topics": ["/khepera/proximity"],
            },
        ):
            probe.wait_until(lambda: len(probe.messages(prox)) >= 45, what="a second pass of the loop")
        secs = [m.header.stamp.sec for m in probe.messages(prox)]
        assert secs[:20] == list(range(20)) and secs[20:40] == list(range(20))


def test_missing_bag_or_topic_is_one_line(tmp_path, bag):
    node = NodeProcess("lbd_recorder", "replay", params={"bag": str(tmp_path / "nope")}).start()
    assert node.wait_exit() == 2
    assert "no such file" in node.log and "Traceback" not in node.log
    node = NodeProcess("lbd_recorder", "replay", params={"bag": str(bag), "topics": ["/nope"]}).start()
    assert node.wait_exit() == 2
    assert "no topic(s) ['/nope']" in node.log


@pytest.fixture(scope="module")
def latched_bag(tmp_path_factory):
    """A bag whose metadata.yaml carries the publishers' QoS, as the recorder writes it:
    one transient-local (latched) topic and one volatile topic."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)

    def qos(durability):
        return Qos(
            QosHistory.KEEP_LAST,
            1,
            QosReliability.RELIABLE,
            durability,
            zero,
            zero,
            QosLiveliness.AUTOMATIC,
            zero,
            False,
        )

    path = tmp_path_factory.mktemp("replay_qos") / "latched"
    with BagWriter(BagWriterOptions(path, msg_dirs=tuple(khepera_msg_dirs()))) as w:
        w.add_topic("/khepera/latched_cmd", "khepera_msgs/msg/WheelSpeeds", [qos(QosDurability.TRANSIENT_LOCAL)])
        w.add_topic("/khepera/teacher_cmd", "khepera_msgs/msg/WheelSpeeds", [qos(QosDurability.VOLATILE)])
        w.write("/khepera/latched_cmd", T0, serialize_message(WheelSpeeds(left=7.0, right=7.0)))
        w.write("/khepera/teacher_cmd", T0 + 1, serialize_message(WheelSpeeds(left=1.0, right=2.0)))
    return path


def test_recorded_qos_is_read_back_and_latched_topics_stay_latched(latched_bag):
    """A recorder bag (QoS profiles in its metadata, read back by rosbags as its enums)
    replays, and a transient-local subscriber that joins after the node has started
    still gets the latched topic's message."""
    from rclpy.qos import DurabilityPolicy

    node = NodeProcess(
        "lbd_recorder",
        "replay",
        params={"bag": str(latched_bag), "wait_for_subscribers": 0, "rate": 10.0, "exit_when_done": False},
    )
    node.start()
    try:
        node.wait_for_log("replaying")
        late = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=10,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        with Probe("replay_latched") as probe:
            sub = probe.subscribe(WheelSpeeds, "/khepera/latched_cmd", qos=late)
            msg = probe.wait_for(sub)
            assert msg is not None and (msg.left, msg.right) == (7.0, 7.0)
    finally:
        node.stop()
