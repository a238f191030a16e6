"""`lbd_recorder recover` touches only the bag it is given: a bare .mcap file beside the
user's files, a bag folder, a bag being recorded (refused while its recorder lives, rebuilt
after a SIGKILL) and a finished bag cut inside its summary section. Real bags (the
project's writer, the recorder process), real `lbd_recorder` subprocesses."""

import os
import pathlib
import signal
import struct
import subprocess
import time

import pytest
from rclpy.serialization import serialize_message

from khepera_msgs.msg import Proximity
from lbd_recorder.bag_reader import read_topic, topic_counts
from lbd_recorder.bag_writer import BagWriter, BagWriterOptions, khepera_msg_dirs
from ros_harness import COMMAND_QOS, NodeProcess, Probe


def recover_cli(*args, cwd=None):
    return subprocess.run(
        ["lbd_recorder", "recover", *map(str, args)], capture_output=True, text=True, timeout=120, cwd=cwd
    )


def proximity(i):
    msg = Proximity()
    msg.header.stamp.sec = i
    msg.raw = [i % 1024] * 8
    return msg


def write_bag(path, n=300):
    with BagWriter(BagWriterOptions(path, msg_dirs=tuple(khepera_msg_dirs()), chunk_period_s=0.01)) as bag:
        bag.add_topic("/khepera/proximity", "khepera_msgs/msg/Proximity")
        for i in range(n):
            bag.write("/khepera/proximity", 1_000_000 * (i + 1), serialize_message(proximity(i)))
            if i % 50 == 49:
                bag.flush_chunk()  # several chunks, as the recorder writes them
    return path


def snapshot(root: pathlib.Path) -> dict:
    """Every file and folder under root: relative path -> bytes (None for a folder)."""
    return {str(p.relative_to(root)): (None if p.is_dir() else p.read_bytes()) for p in sorted(root.rglob("*"))}


def crashed_copy(bag: pathlib.Path, dest: pathlib.Path) -> pathlib.Path:
    """The bag's .mcap cut before its footer, as a SIGKILL leaves it."""
    data = next(bag.glob("*.mcap")).read_bytes()
    dest.write_bytes(data[: len(data) - 2000])
    return dest


def test_a_bare_mcap_file_is_rebuilt_beside_it_and_nothing_else_moves(tmp_path):
    bag = write_bag(tmp_path / "source")
    user = tmp_path / "home_like"
    user.mkdir()
    crashed_copy(bag, user / "crash.mcap")
    (user / "notes.txt").write_text("mine")
    (user / "photos").mkdir()
    (user / "photos" / "a.jpg").write_bytes(b"\xff\xd8jpeg")
    before = snapshot(user)
    done = recover_cli(user / "crash.mcap")
    assert done.returncode == 0, done.stderr
    after = snapshot(user)
    assert {k: v for k, v in after.items() if not k.startswith("crash.recovered")} == before
    assert not (tmp_path / "home_like.damaged").exists()
    assert topic_counts(user / "crash.recovered")["/khepera/proximity"] > 0
    assert "left as it is" in done.stdout


def test_a_bare_mcap_file_in_the_current_folder(tmp_path):
    bag = write_bag(tmp_path / "source")
    work = tmp_path / "work"
    work.mkdir()
    crashed_copy(bag, work / "crash.mcap")
    (work / "keep.txt").write_text("x")
    done = recover_cli("crash.mcap", cwd=work)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in work.iterdir()) == ["crash.mcap", "crash.recovered", "keep.txt"]
    assert not any(p.name.startswith(".") for p in tmp_path.rglob("*")), "a temporary folder was left behind"
    got = [m.header.stamp.sec for _, m in read_topic(work / "crash.recovered", "/khepera/proximity")]
    assert got == list(range(len(got))) and len(got) >= 250


def test_a_bag_folder_with_other_files_stays_where_it_is(tmp_path):
    bag = write_bag(tmp_path / "demo")
    mcap = next(bag.glob("*.mcap"))
    crashed_copy(bag, mcap)
    (bag / "metadata.yaml").unlink()
    (bag / "README.txt").write_text("what this demonstration is")
    before = snapshot(bag)
    done = recover_cli(bag)
    assert done.returncode == 0, done.stderr
    assert snapshot(bag) == before
    assert not (tmp_path / "demo.damaged").exists()
    assert topic_counts(tmp_path / "demo.recovered")["/khepera/proximity"] > 0
    # a pure bag folder (only its .mcap) is rebuilt in place, the damaged folder kept beside it
    pure = write_bag(tmp_path / "pure")
    crashed_copy(pure, next(pure.glob("*.mcap")))
    (pure / "metadata.yaml").unlink()
    damaged = snapshot(pure)
    done = recover_cli(pure / "pure.mcap")  # its .mcap, in the recorder's layout, is the bag
    assert done.returncode == 0, done.stderr
    assert snapshot(tmp_path / "pure.damaged") == damaged
    assert topic_counts(pure)["/khepera/proximity"] > 0
    # a link to a bag folder: neither the link nor its target moves; the result is beside the link
    (tmp_path / "links").mkdir()
    link = tmp_path / "links" / "to_damaged"
    link.symlink_to(tmp_path / "pure.damaged")
    done = recover_cli(link)
    assert done.returncode == 0, done.stderr
    assert link.is_symlink() and snapshot(tmp_path / "pure.damaged") == damaged
    assert topic_counts(tmp_path / "links" / "to_damaged.recovered")["/khepera/proximity"] > 0


@pytest.mark.parametrize("where", ["start", "middle", "before_footer"])
def test_a_bag_cut_inside_its_summary_keeps_every_message(tmp_path, where):
    bag = write_bag(tmp_path / "cut", n=300)
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    # footer: opcode 0x02, length, summary_start, summary_offset_start, crc; then the magic
    summary_start = struct.unpack("<Q", data[-8 - 20 : -8 - 12])[0]
    footer_at = len(data) - 8 - 29
    cut = {"start": summary_start + 3, "middle": (summary_start + footer_at) // 2, "before_footer": footer_at}[where]
    assert summary_start < cut <= footer_at
    mcap.write_bytes(data[:cut])
    done = recover_cli(bag)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    got = [m.header.stamp.sec for _, m in read_topic(bag, "/khepera/proximity")]
    assert got == list(range(300))  # the chunks before the summary are all there


def test_a_bag_being_recorded_is_refused_and_recovered_after_a_sigkill(tmp_path):
    bag = tmp_path / "live"
    node = NodeProcess(
        "lbd_recorder", "record", params={"output": str(bag), "topics": ["/khepera/proximity"], "chunk_period_s": 0.05}
    ).start()
    probe = Probe("recover_live")
    try:
        pub = probe.publisher(Proximity, "/khepera/proximity", qos=COMMAND_QOS)
        node.wait_for_log("recording /khepera/proximity")
        probe.wait_for_subscribers(pub)
        for i in range(100):
            pub.publish(proximity(i))
            time.sleep(0.005)
        probe.wait_until(lambda: next(bag.glob("*.mcap")).stat().st_size > 5000, what="chunks on disk")
        for arg in (bag, next(bag.glob("*.mcap"))):
            done = recover_cli(arg)
            assert done.returncode == 2, (done.stdout, done.stderr)
            assert "being recorded" in done.stderr and "Traceback" not in done.stderr
        assert sorted(p.name for p in tmp_path.iterdir()) == ["live"]
        assert sorted(p.name for p in bag.iterdir()) == ["live.mcap"]
        assert node.proc.poll() is None  # the recording goes on
        os.killpg(node.proc.pid, signal.SIGKILL)
        node.wait_exit()
        done = recover_cli(bag)  # the kernel dropped the lock with the process
        assert done.returncode == 0, done.stderr
        assert topic_counts(bag)["/khepera/proximity"] > 0
    finally:
        node.stop(signal.SIGKILL)
        probe.close()
