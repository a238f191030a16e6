"""The live view: a WebSocket client speaking the Foxglove WebSocket protocol
connects to `ros2 run khepera_viz foxglove` beside a running sim, reads the advertised
channels, subscribes, and decodes the binary messages with the advertised ROS 2 schemas,
under either name of the protocol."""

import json
import re
import struct
import time

import pytest
from mcap_ros2._dynamic import generate_dynamic
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from ros_harness import NodeProcess

SDK = "foxglove.sdk.v1"  # what foxglove-sdk 0.30 speaks
LEGACY = "foxglove.websocket.v1"  # the same protocol's former name: Lichtblick, older Foxglove
MESSAGE_DATA = 0x01


@pytest.fixture(scope="module")
def bridge():
    sim = NodeProcess("khepera_sim", "sim", params={"camera_enabled": False, "world": "arena"}).start()
    fox = NodeProcess("khepera_viz", "foxglove", params={"port": 0}).start()
    try:
        sim.wait_for_log("simulating 1 robot")
        line = fox.wait_for_log("Foxglove WebSocket server on ws://")
        url = re.search(r"ws://[\d.]+:\d+", line).group(0)
        for topic in ("/tf", "/sim/world_markers", "/khepera/odom"):
            fox.wait_for_log(f"serving {topic} (")
        yield url, fox
    finally:
        fox.stop()
        sim.stop()


def receive_json(ws, op, timeout=20):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        raw = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
        if isinstance(raw, str):
            msg = json.loads(raw)
            if msg.get("op") == op:
                return msg
    raise AssertionError(f"no {op} message")


@pytest.mark.parametrize("subprotocol", [SDK, LEGACY])
def test_a_foxglove_client_subscribes_and_decodes_tf_markers_and_odometry(bridge, subprotocol):
    url, _fox = bridge
    with connect(url, subprotocols=[subprotocol], open_timeout=20) as ws:
        assert ws.subprotocol == subprotocol
        info = receive_json(ws, "serverInfo")
        assert "name" in info
        channels = {}
        deadline = time.monotonic() + 20
        while not {"/tf", "/sim/world_markers", "/khepera/odom"} <= set(channels):
            assert time.monotonic() < deadline, channels.keys()
            for ch in receive_json(ws, "advertise")["channels"]:
                channels[ch["topic"]] = ch
        for topic, msgtype in (
            ("/tf", "tf2_msgs/msg/TFMessage"),
            ("/sim/world_markers", "visualization_msgs/msg/MarkerArray"),
            ("/khepera/odom", "nav_msgs/msg/Odometry"),
        ):
            ch = channels[topic]
            assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg" and ch["schemaName"] == msgtype
        wanted = {1: "/tf", 2: "/sim/world_markers", 3: "/khepera/odom"}
        ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [{"id": sid, "channelId": channels[t]["id"]} for sid, t in wanted.items()],
                }
            )
        )
        decoders = {
            sid: generate_dynamic(channels[t]["schemaName"], channels[t]["schema"])[channels[t]["schemaName"]]
            for sid, t in wanted.items()
        }
        got = {}
        deadline = time.monotonic() + 30
        while set(got) != set(wanted):
            assert time.monotonic() < deadline, f"got only {[wanted[s] for s in got]}"
            raw = ws.recv(timeout=30)
            if isinstance(raw, str):
                continue
            assert raw[0] == MESSAGE_DATA
            sid, log_time = struct.unpack_from("<IQ", raw, 1)
            assert log_time > 0
            got.setdefault(sid, decoders[sid](raw[13:]))
    tf, markers, odom = got[1], got[2], got[3]
    assert [(t.header.frame_id, t.child_frame_id) for t in tf.transforms] == [
        ("world", "khepera/odom"),
        ("khepera/odom", "khepera/base_link"),
    ]
    assert any(m.ns == "walls" for m in markers.markers)  # latched: sent to a late subscriber
    assert odom.header.frame_id == "khepera/odom" and odom.child_frame_id == "khepera/base_link"


def test_the_first_offered_name_we_speak_is_chosen_and_others_are_refused(bridge):
    url, _fox = bridge
    for offered, chosen in (([LEGACY, SDK], LEGACY), ([SDK, LEGACY], SDK), (["x.other.v1", LEGACY], LEGACY)):
        with connect(url, subprotocols=offered, open_timeout=20) as ws:
            assert ws.subprotocol == chosen
            assert receive_json(ws, "serverInfo")["name"] == "khepera"
    for offered in (["x.other.v1"], None):
        with pytest.raises(InvalidStatus) as refused:
            connect(url, subprotocols=offered, open_timeout=20)
        assert refused.value.response.status_code == 400


def test_the_port_in_use_is_a_one_line_error(bridge):
    url, _fox = bridge
    port = url.rsplit(":", 1)[1]
    p = NodeProcess("khepera_viz", "foxglove", params={"port": int(port)}).start()
    assert p.wait_exit(60) == 2
    assert f"can't serve on 127.0.0.1:{port}" in p.log and "Traceback" not in p.log
