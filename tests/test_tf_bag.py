"""Frames and views in a bag recorded by the main job: /tf (world -> khepera/odom ->
khepera/base_link), the latched world markers and the IR markers, decoded by rosbags and by
mcap's own reader; the tf chain puts the robot at its ground-truth pose."""

import math
import pathlib
import subprocess
import sys

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from lbd_recorder.bag_reader import read_topic

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("tf_job") / "demo"
    r = subprocess.run(
        [sys.executable, "scripts/main_job.py", "--out", str(out), "--sim-seconds", "8", "--real-time-factor", "4"],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return out / "bag"


def stamp(h):
    return h.stamp.sec + 1e-9 * h.stamp.nanosec


def planar(t):
    q = t.rotation
    return t.translation.x, t.translation.y, 2 * math.atan2(q.z, q.w)


def compose(a, b):
    c, s = math.cos(a[2]), math.sin(a[2])
    return a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]


def test_rosbags_decodes_tf_and_markers_and_the_chain_is_the_true_pose(bag):
    tf = read_topic(bag, "/tf")
    assert len(tf) >= 30
    truth = {round(stamp(m.header), 6): m.pose.pose for _, m in read_topic(bag, "/khepera/ground_truth")}
    checked = 0
    for _, msg in tf:
        frames = {(t.header.frame_id, t.child_frame_id): t for t in msg.transforms}
        assert set(frames) == {("world", "khepera/odom"), ("khepera/odom", "khepera/base_link")}
        w_o, o_b = frames[("world", "khepera/odom")], frames[("khepera/odom", "khepera/base_link")]
        key = round(stamp(w_o.header), 6)
        if key in truth:
            x, y, th = compose(planar(w_o.transform), planar(o_b.transform))
            p = truth[key]
            assert abs(x - p.position.x) < 1e-9 and abs(y - p.position.y) < 1e-9
            assert abs(math.remainder(th - 2 * math.atan2(p.orientation.z, p.orientation.w), 2 * math.pi)) < 1e-9
            checked += 1
    assert checked >= 30
    world = read_topic(bag, "/sim/world_markers")
    assert len(world) == 1  # latched, published once
    markers = world[0][1].markers
    walls = [m for m in markers if m.ns == "walls"]
    robots = [m for m in markers if m.ns == "robots"]
    assert len(walls) >= 4 and all(m.header.frame_id == "world" for m in walls)
    assert [m.header.frame_id for m in robots] == ["khepera/base_link"] and robots[0].frame_locked
    ir = read_topic(bag, "/khepera/ir_markers")
    assert len(ir) >= 30 and len(ir[-1][1].points) == 16 and ir[-1][1].header.frame_id == "khepera/base_link"


def test_mcap_reader_decodes_the_same_topics(bag):
    mcap_file = next(bag.glob("*.mcap"))
    seen = {}
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        schemas = {
            c.topic: reader.get_summary().schemas[c.schema_id].name for c in reader.get_summary().channels.values()
        }
        for _schema, channel, _message, msg in reader.iter_decoded_messages(
            topics=["/tf", "/sim/world_markers", "/khepera/ir_markers"]
        ):
            seen.setdefault(channel.topic, []).append(msg)
    assert schemas["/tf"] == "tf2_msgs/msg/TFMessage"
    assert schemas["/sim/world_markers"] == "visualization_msgs/msg/MarkerArray"
    assert schemas["/khepera/ir_markers"] == "visualization_msgs/msg/Marker"
    assert len(seen["/tf"]) >= 30 and seen["/tf"][0].transforms[1].child_frame_id == "khepera/base_link"
    assert len(seen["/sim/world_markers"]) == 1 and len(seen["/sim/world_markers"][0].markers) >= 6
    assert len(seen["/khepera/ir_markers"]) >= 30
