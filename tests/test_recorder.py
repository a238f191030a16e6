"""The recorder as a user runs it (`ros2 run lbd_recorder record`, real DDS, real files):
SIGKILL at random moments then `recover`, clean stops on SIGINT/SIGTERM, episode marks by
service, and every bad output path (overwrite of a non-bag, `.`, a non-directory parent,
an unwritable place, a full disk) refused with one line and exit code 2."""

import json
import os
import pathlib
import signal
import subprocess
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from std_srvs.srv import Trigger

from khepera_msgs.msg import Proximity
from sensor_msgs.msg import Image
from lbd_recorder.bag_reader import read_topic, topic_counts
from lbd_recorder.bag_writer import BagError, BagWriter, BagWriterOptions, khepera_msg_dirs, remove_bag
from lbd_recorder.episodes import EpisodeBook, episodes_from_marks
from ros_harness import COMMAND_QOS, NodeProcess, Probe

CHUNK_S = 0.2
# Loss bound after SIGKILL: the last chunk (CHUNK_S), the poll period (0.05 s) and
# delivery/scheduling lag on a loaded 2-core machine (1 s).
LOSS_WINDOW_S = CHUNK_S + 0.05 + 1.0


@pytest.fixture(scope="module")
def probe():
    p = Probe("recorder_test")
    yield p
    p.close()


def recorder(output, **params):
    return NodeProcess("lbd_recorder", "record", params={"output": str(output), **params})


def recover_cli(*args):
    return subprocess.run(["lbd_recorder", "recover", *map(str, args)], capture_output=True, text=True, timeout=60)


def wait_recording(node, pub, probe, topic):
    node.wait_for_log(f"recording {topic}")
    probe.wait_for_subscribers(pub)


def proximity(i):
    msg = Proximity()
    msg.header.stamp.sec, msg.header.stamp.nanosec = i // 1000, (i % 1000) * 1000
    msg.raw = [i % 1024] * 8
    return msg


def seq_of(m):
    return m.header.stamp.sec * 1000 + m.header.stamp.nanosec // 1000


def test_sigkill_at_random_moments_loses_at_most_the_last_chunk(tmp_path, probe):
    rng = np.random.default_rng(20261214)
    pub = probe.publisher(Proximity, "/khepera/proximity", qos=COMMAND_QOS)
    for k, duration in enumerate(rng.uniform(0.6, 2.5, size=3)):
        bag = tmp_path / f"killed{k}"
        node = recorder(bag, topics=["/khepera/proximity"], chunk_period_s=CHUNK_S).start()
        wait_recording(node, pub, probe, "/khepera/proximity")
        assert probe.call(Trigger, "/recorder/start_episode").success
        sent, i, t_end = [], 0, time.monotonic() + duration
        while time.monotonic() < t_end:  # ~100 Hz with its send times
            pub.publish(proximity(i))
            sent.append(time.monotonic())
            i += 1
            time.sleep(0.01)
        t_kill = time.monotonic()
        os.killpg(node.proc.pid, signal.SIGKILL)
        node.wait_exit()
        assert not (bag / "metadata.yaml").exists()
        with pytest.raises(BagError):
            read_topic(bag, "/khepera/proximity")  # unreadable until recovered

        done = recover_cli(bag)
        assert done.returncode == 0, done.stderr
        assert "rebuilt" in done.stdout
        got = [seq_of(m) for _, m in read_topic(bag, "/khepera/proximity")]
        assert got == list(range(len(got))), "recovered messages must be a prefix without gaps"
        must_have = sum(1 for s in sent if s < t_kill - LOSS_WINDOW_S)
        assert len(got) >= must_have, (k, duration, len(got), must_have, len(sent))
        marks = [m.data for _, m in read_topic(bag, "/lbd/episode")]
        assert json.loads(marks[0])["event"] == "start"
        assert (tmp_path / f"killed{k}.damaged").is_dir()  # nothing deleted
        # other tools open the rebuilt bag, with the definitions embedded
        with open(next(bag.glob("*.mcap")), "rb") as fh:
            summary = make_reader(fh).get_summary()
            schemas = {s.name: s.data for s in summary.schemas.values()}
            assert b"range_m" in schemas["khepera_msgs/msg/Proximity"]
        again = recover_cli(bag)
        assert again.returncode == 0 and "nothing to recover" in again.stdout


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_finishes_the_bag_that_other_tools_read(tmp_path, probe, sig):
    bag = tmp_path / "clean"
    pub = probe.publisher(Proximity, "/khepera/proximity", qos=COMMAND_QOS)
    node = recorder(bag, topics=["/khepera/proximity"]).start()
    wait_recording(node, pub, probe, "/khepera/proximity")
    replies = [probe.call(Trigger, f"/recorder/{e}_episode") for e in ("start", "stop", "stop", "discard", "start")]
    assert [r.success for r in replies] == [True, True, False, True, True]
    for i in range(30):
        pub.publish(proximity(i))
        time.sleep(0.005)
    probe.wait_until(lambda: "recording" in node.log, what="recording")
    time.sleep(0.3)  # let the last messages arrive before stopping (delivery, not timing)
    assert node.stop(sig) == 0
    assert (bag / "metadata.yaml").is_file()
    assert "Failed to publish log message to rosout" not in node.log
    assert "closed" in node.log
    with AnyReader([bag]) as reader:
        assert {c.topic for c in reader.connections} == {"/khepera/proximity", "/lbd/episode"}
        n = sum(1 for _ in reader.messages())
    assert n >= 30 + 4
    with open(next(bag.glob("*.mcap")), "rb") as fh:
        reader = make_reader(fh)
        schemas = {s.name: s for s in reader.get_summary().schemas.values()}
        assert b"range_m" in schemas["khepera_msgs/msg/Proximity"].data  # definition embedded
        assert sum(1 for _ in reader.iter_messages()) == n
    marks = [(t, m.data) for t, m in read_topic(bag, "/lbd/episode")]
    kept = episodes_from_marks(marks)
    assert [e[0] for e in kept] == [2]  # episode 1 discarded, episode 2 open to the end
    assert topic_counts(bag)["/khepera/proximity"] == 30


def run_record(output, *extra, cwd=None, shell_prefix=None, timeout=30):
    cmd = ["ros2", "run", "lbd_recorder", "record", "--ros-args", "-p", f"output:={output}", *extra]
    if shell_prefix:
        cmd = ["bash", "-c", shell_prefix + ' exec "$@"', "record", *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd)


def one_line_error(done, *words):
    assert done.returncode == 2, (done.returncode, done.stdout, done.stderr)
    assert "Traceback" not in done.stderr + done.stdout
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith("record:")]
    assert len(lines) == 1, done.stderr
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def write_bag(path, n=5):
    with BagWriter(BagWriterOptions(path, msg_dirs=tuple(khepera_msg_dirs()))) as bag:
        bag.add_topic("/p", "khepera_msgs/msg/Proximity")
        from rclpy.serialization import serialize_message

        for i in range(n):
            bag.write("/p", i + 1, serialize_message(proximity(i)))
    return path


def test_overwrite_of_dot_or_of_a_folder_of_other_files_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("keep me")
    one_line_error(run_record(".", "-p", "overwrite:=true", cwd=tmp_path), "refusing")
    assert (tmp_path / "notes.txt").read_text() == "keep me"
    other = tmp_path / "photos"
    other.mkdir()
    (other / "a.jpg").write_bytes(b"x")
    one_line_error(run_record(other, "-p", "overwrite:=true"), str(other), "not a rosbag2 bag")
    assert (other / "a.jpg").read_bytes() == b"x"
    bag = write_bag(tmp_path / "bag_plus")
    (bag / "README").write_text("mine")
    one_line_error(run_record(bag, "-p", "overwrite:=true"), "README", "refusing")
    assert (bag / "README").exists() and (bag / "metadata.yaml").exists()


def test_overwrite_replaces_a_finished_bag_only(tmp_path):
    bag = write_bag(tmp_path / "old", n=7)
    node = NodeProcess("lbd_recorder", "record", params={"output": str(bag), "overwrite": True}).start()
    node.wait_for_log("recording")
    assert node.stop() == 0
    assert topic_counts(bag).get("/p") is None  # the old bag's topic is gone, a new bag is there


def test_non_directory_parent_and_unwritable_place_give_one_line(tmp_path):
    f = tmp_path / "plain_file"
    f.write_text("x")
    one_line_error(run_record(f / "bag"), "not a folder")
    assert f.read_text() == "x"
    # sysfs refuses to create folders, even for root (a chmod'ed folder would not stop root)
    one_line_error(run_record("/sys/kernel/lbd_recorder_test_bag"), "can't create")


def test_a_full_disk_ends_with_one_line_and_earlier_bags_stay_intact(tmp_path, probe):
    earlier = write_bag(tmp_path / "earlier", n=20)
    before = {p.name: p.read_bytes() for p in earlier.iterdir()}
    bag = tmp_path / "full"
    # RLIMIT_FSIZE: writes past 300 KiB fail (EFBIG), as on a full disk (ENOSPC); Python ignores SIGXFSZ.
    cmd = [
        "bash",
        "-c",
        'ulimit -f 300; exec "$@"',
        "record",
        "ros2",
        "run",
        "lbd_recorder",
        "record",
        "--ros-args",
        "-p",
        f"output:={bag}",
        "-p",
        "topics:=['/khepera/camera/image_raw']",
        "-p",
        "chunk_period_s:=0.1",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    pub = probe.publisher(Image, "/khepera/camera/image_raw", qos=COMMAND_QOS)
    try:
        probe.wait_for_subscribers(pub)
        img = Image(height=240, width=320, encoding="rgb8", step=960, data=bytes(240 * 960))
        deadline = time.monotonic() + 30
        while proc.poll() is None and time.monotonic() < deadline:
            pub.publish(img)
            time.sleep(0.03)
        out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    done = subprocess.CompletedProcess(cmd, proc.returncode, out, err)
    line = one_line_error(done, str(bag), "recover")
    assert "File too large" in line or "No space left" in line
    assert {p.name: p.read_bytes() for p in earlier.iterdir()} == before
    assert topic_counts(earlier) == {"/p": 20}


def test_episode_book_and_bag_removal_rules(tmp_path):
    book = EpisodeBook()
    assert book.apply("stop", 0)[0] is False
    assert book.apply("start", 1)[2] == {"event": "start", "episode": 1, "time_ns": 1}
    assert book.apply("start", 2)[0] is False
    assert book.apply("discard", 3)[1] == "episode 1 discarded"
    assert book.apply("discard", 4)[0] is False
    assert book.apply("start", 5)[1] == "episode 2 started"
    with pytest.raises(BagError, match="no metadata.yaml"):
        remove_bag(tmp_path)
    with pytest.raises(BagError, match="current folder"):
        old = os.getcwd()
        os.chdir(tmp_path)
        try:
            remove_bag(pathlib.Path("."))
        finally:
            os.chdir(old)
    bag = write_bag(tmp_path / "b")
    remove_bag(bag)
    assert not bag.exists()
