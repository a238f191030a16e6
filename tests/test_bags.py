"""Bag writing and reading: project types, round trip through two readers, damaged bags."""

import pytest
from rclpy.serialization import serialize_message

from khepera_msgs.msg import Proximity
from lbd_recorder.bag_reader import read_topic, topic_counts
from lbd_recorder.bag_writer import BagError, BagWriter, BagWriterOptions, khepera_msg_dirs
from ros_harness import NodeProcess


def write_bag(path, n=50):
    with BagWriter(BagWriterOptions(path, msg_dirs=tuple(khepera_msg_dirs()))) as bag:
        bag.add_topic("/khepera/proximity", "khepera_msgs/msg/Proximity")
        for i in range(n):
            msg = Proximity()
            msg.header.stamp.sec = i
            msg.raw = [i % 1024] * 8
            msg.range_m = [0.01 * i] * 8
            bag.write("/khepera/proximity", 1_000_000_000 * (i + 1), serialize_message(msg))
        bag.finish()  # twice is harmless (the context manager calls it again)
    return path


def test_round_trip_of_a_project_message(tmp_path):
    bag = write_bag(tmp_path / "b")
    assert topic_counts(bag) == {"/khepera/proximity": 50}
    msgs = read_topic(bag, "/khepera/proximity")
    assert [m.header.stamp.sec for _, m in msgs] == list(range(50))
    assert list(msgs[7][1].raw) == [7] * 8


def test_existing_bag_is_not_overwritten_unless_asked(tmp_path):
    bag = write_bag(tmp_path / "b")
    with pytest.raises(BagError, match="exists already"):
        BagWriter(BagWriterOptions(bag)).open()
    BagWriter(BagWriterOptions(bag, overwrite=True)).open().finish()


def test_unknown_type_and_topic_are_refused(tmp_path):
    with BagWriter(BagWriterOptions(tmp_path / "b")) as bag:
        with pytest.raises(BagError, match="unknown to the bag's type store"):
            bag.add_topic("/x", "nowhere_msgs/msg/Thing")
        with pytest.raises(BagError, match="never added"):
            bag.write("/y", 1, b"")


def test_truncated_bag_gives_a_clear_error(tmp_path):
    bag = write_bag(tmp_path / "b", n=2000)
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])  # as after a crash: no footer
    (bag / "metadata.yaml").unlink()
    with pytest.raises(BagError, match=str(bag)):
        read_topic(bag, "/khepera/proximity")
    with pytest.raises(BagError, match="no such file"):
        read_topic(tmp_path / "nothing", "/khepera/proximity")


def test_missing_topic_lists_the_bag_topics(tmp_path):
    bag = write_bag(tmp_path / "b", n=3)
    with pytest.raises(BagError, match=r"no topic /nope .*'/khepera/proximity'"):
        read_topic(bag, "/nope")


def test_recorder_refuses_an_existing_bag_at_start_up(tmp_path):
    bag = write_bag(tmp_path / "b", n=1)
    node = NodeProcess("lbd_recorder", "record", params={"output": str(bag)}).start()
    assert node.wait_exit() == 2
    assert "exists already" in node.log


def test_our_bags_and_recovered_bags_name_the_distro_they_were_recorded_under(tmp_path):
    """rosbags writes `ros_distro: rosbags`; rosbag2 writes the distro, and `ros2 bag info` prints it."""
    import shutil
    import subprocess
    import yaml

    bag = write_bag(tmp_path / "b")
    assert yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["ros_distro"] == "jazzy"
    crashed = tmp_path / "crashed.mcap"  # a bare storage file, as after a SIGKILL
    shutil.copy(next(bag.glob("*.mcap")), crashed)
    rec = subprocess.run(["lbd_recorder", "recover", str(crashed)], capture_output=True, text=True, timeout=120)
    assert rec.returncode == 0, rec.stdout + rec.stderr
    rebuilt = tmp_path / "crashed.recovered"
    info = subprocess.run(["ros2", "bag", "info", str(rebuilt)], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stderr
    assert [ln.split()[-1] for ln in info.stdout.splitlines() if ln.startswith("ROS Distro:")] == ["jazzy"]
