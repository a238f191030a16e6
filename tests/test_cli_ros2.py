"""The `ros2` verbs against a running sim, as a user types them: output in ros2cli's shape."""

import os
import re
import signal
import subprocess
import sys

import pytest
import yaml
from ros_harness import NodeProcess


# The verbs run with faulthandler on: one that hangs past its timeout gets SIGABRT, which
# prints where each of its threads is (a `ros2 param list` once hung 90 s in the full suite).
ENV = dict(os.environ, PYTHONFAULTHANDLER="1")


def _finish(cmd, p, timeout):
    """(stdout, stderr) of p; on a timeout, AssertionError with the stacks it was stuck in."""
    try:
        return p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGABRT)
        out, err = p.communicate(timeout=30)
        raise AssertionError(f"ros2 {' '.join(cmd)} still running after {timeout} s; its stacks:\n{err}") from None


def ros2(*args, timeout=60, check=True):
    p = subprocess.Popen(["ros2", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    out, err = _finish(args, p, timeout)
    r = subprocess.CompletedProcess(p.args, p.returncode, out, err)
    if check:
        assert r.returncode == 0, f"ros2 {' '.join(args)} -> {r.returncode}\n{r.stdout}\n{r.stderr}"
    return r


def ros2_many(*commands, timeout=90):
    """Several independent `ros2` commands at once (each spends most of its time discovering)."""
    procs = [
        subprocess.Popen(["ros2", *c], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
        for c in commands
    ]
    results = []
    for c, p in zip(commands, procs):
        out, err = _finish(c, p, timeout)
        assert p.returncode == 0, f"ros2 {' '.join(c)} -> {p.returncode}\n{out}\n{err}"
        results.append(out)
    return results


@pytest.fixture(scope="module")
def sim():
    with NodeProcess("khepera_sim", "sim", params={"camera_enabled": False, "world": "arena"}) as proc:
        proc.wait_for_log("simulating 1 robot")
        yield proc


def test_topic_echo_prints_yaml_documents(sim):
    r = ros2("topic", "echo", "/khepera/proximity", "--once")
    assert r.stdout.endswith("---\n")
    msg = yaml.safe_load(r.stdout.split("---\n")[0])
    assert list(msg) == ["header", "raw", "range_m"]
    assert msg["header"]["frame_id"] == "khepera/base_link" and set(msg["header"]["stamp"]) == {"sec", "nanosec"}
    assert len(msg["raw"]) == 8 and all(isinstance(v, int) for v in msg["raw"])
    assert len(msg["range_m"]) == 8  # .inf where nothing is in range, as ros2cli prints it
    field = ros2("topic", "echo", "/khepera/odom", "--once", "--field", "child_frame_id")
    assert field.stdout == "khepera/base_link\n---\n"


def test_topic_hz_reports_the_rate_like_ros2cli(sim):
    p = subprocess.Popen(
        ["ros2", "topic", "hz", "/khepera/odom"], stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    lines = []
    try:
        while sum(line.startswith("\tmin:") for line in lines) < 2:
            line = p.stdout.readline()
            assert line, f"ros2 topic hz ended early: {lines}"
            lines.append(line.rstrip("\n"))
    finally:
        os.killpg(p.pid, signal.SIGINT)
        rc = p.wait(10)
    assert rc == 0
    i = [k for k, line in enumerate(lines) if line.startswith("average rate:")][-1]
    rate = float(lines[i].split(":")[1])
    assert 2.0 < rate < 50.0  # the sim publishes at 10 Hz of sim time, real time x1
    assert re.fullmatch(r"\tmin: \d+\.\d{3}s max: \d+\.\d{3}s std dev: \d+\.\d{5}s window: \d+", lines[i + 1])


def test_param_set_get_list_dump(sim):
    assert ros2("param", "set", "/khepera_sim", "speed_limit", "10").stdout == "Set parameter successful\n"
    got, listed, dump = ros2_many(
        ("param", "get", "/khepera_sim", "speed_limit"),
        ("param", "list", "/khepera_sim"),
        ("param", "dump", "/khepera_sim"),
    )
    assert got == "Double value is: 10.0\n"
    listed = listed.splitlines()
    assert listed[0] == "/khepera_sim:" and "  speed_limit" in listed and "  seed" in listed
    params = yaml.safe_load(dump)["/khepera_sim"]["ros__parameters"]
    assert params["speed_limit"] == 10.0 and params["world"] == "arena" and params["camera_enabled"] is False
    bad = ros2("param", "set", "/khepera_sim", "speed_limit", "500", check=False)
    assert bad.returncode == 1 and bad.stderr.startswith("Set parameter failed: parameter 'speed_limit' must be in")


def test_node_topic_service_and_interface_verbs(sim):
    nodes, info, topics, tinfo, services, call, shown, pub = ros2_many(
        ("node", "list"),
        ("node", "info", "/khepera_sim"),
        ("topic", "list", "-t"),
        ("topic", "info", "/khepera/odom"),
        ("service", "list", "-t"),
        ("service", "call", "/sim/step", "std_srvs/srv/Trigger"),
        ("interface", "show", "khepera_msgs/msg/WheelSpeeds"),
        ("topic", "pub", "--once", "/khepera/wheel_cmd", "khepera_msgs/msg/WheelSpeeds", "{left: 3, right: 4}"),
    )
    assert "/khepera_sim" in nodes.splitlines()
    info = info.splitlines()
    assert info[0] == "/khepera_sim" and "  Subscribers:" in info and "  Publishers:" in info
    assert "    /khepera/odom: nav_msgs/msg/Odometry" in info and "    /cmd_vel: geometry_msgs/msg/Twist" in info
    assert "    /sim/step: std_srvs/srv/Trigger" in info
    assert "/khepera/proximity [khepera_msgs/msg/Proximity]" in topics.splitlines()
    t = tinfo.splitlines()
    assert t[0] == "Type: nav_msgs/msg/Odometry" and t[1] == "Publisher count: 1"
    assert re.fullmatch(r"Subscription count: \d+", t[2])
    services = services.splitlines()
    assert "/sim/pause [std_srvs/srv/SetBool]" in services and not any("/_" in s for s in services)
    assert "requester: making request: std_srvs.srv.Trigger_Request()" in call
    assert "response:\nstd_srvs.srv.Trigger_Response(success=False, message='single steps only while paused" in call
    shown = shown.splitlines()
    assert "std_msgs/Header header" in shown and "\tstring frame_id" in shown and "float64 left" in shown
    assert pub.startswith("publisher: beginning loop\npublishing #1: khepera_msgs.msg.WheelSpeeds(")
    assert "left=3.0, right=4.0" in pub


def test_bag_record_then_info(sim, tmp_path):
    bag = tmp_path / "bag"
    rec = subprocess.Popen(
        ["ros2", "bag", "record", "-o", str(bag), "/khepera/odom", "/clock"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        seen = []
        while not any("recording /khepera/odom" in line for line in seen):
            line = rec.stdout.readline()
            assert line, "".join(seen)
            seen.append(line)
        # let a few odometry messages in: wait for the sim to publish them (topic echo returns on one)
        ros2("topic", "echo", "/khepera/odom", "--once")
    finally:
        os.killpg(rec.pid, signal.SIGINT)
        assert rec.wait(20) == 0
    out = ros2("bag", "info", str(bag)).stdout.splitlines()
    assert out[0] == "" and out[1].startswith("Files:             ") and out[1].endswith(".mcap")
    assert out[3] == "Storage id:        mcap"
    assert re.fullmatch(r"Duration:          \d+\.\d{9}s", out[5])
    count = int(out[8].split()[-1])
    assert out[8].startswith("Messages:") and count > 0
    topic = [line for line in out if "Topic: /khepera/odom" in line][0]
    assert re.search(
        r"Topic: /khepera/odom \| Type: nav_msgs/msg/Odometry \| Count: [1-9]\d* \| Serialization Format: cdr",
        topic,
    )
    # bag play hands over to lbd_recorder replay (its own one-line error for a bag that isn't there)
    played = ros2("bag", "play", str(tmp_path / "nothing"), "-r", "10", check=False)
    assert played.returncode == 2 and f"replay: bag {tmp_path / 'nothing'}: no such file" in played.stderr, (
        played.stdout + played.stderr
    )
    missing = ros2("bag", "info", str(tmp_path / "nothing"), check=False)
    assert missing.returncode == 1 and "no such file or folder" in missing.stderr


# A ros2 verb whose DDS teardown stalls (its node's destroy_node blocks 60 s).
_STALLED_VERB = """
import time
from khepera_ros2cli.graph import CliNode
with CliNode("stall_test") as cli:
    print("listed", flush=True)
    cli.node.destroy_node = lambda: time.sleep(60)
"""


def test_a_verb_whose_teardown_stalls_ends_within_the_bound_with_its_output():
    """Fast DDS once spun a `ros2 param list` for 58 min in its participant's deletion; a
    verb now ends TEARDOWN_LIMIT_S after its teardown starts, output kept, stacks on stderr."""
    from khepera_common.node_main import EXIT_TEARDOWN_STALLED, TEARDOWN_LIMIT_S

    r = subprocess.run([sys.executable, "-c", _STALLED_VERB], capture_output=True, text=True, timeout=40)
    assert r.returncode == EXIT_TEARDOWN_STALLED, (r.stdout, r.stderr)
    assert r.stdout == "listed\n"
    assert f"Timeout (0:00:0{int(TEARDOWN_LIMIT_S)})!" in r.stderr and "in close" in r.stderr, r.stderr


_TURN_VERB = """
from khepera_ros2cli.graph import CliNode
with CliNode("turn_test") as cli:
    print("listed", flush=True)
    cli.node.destroy_node = lambda f=cli.node.destroy_node: (print("destroying", flush=True), f())
"""


def test_a_verb_takes_its_teardown_turn():
    """A verb's teardown waits while another process of this host and domain holds the turn
    (node_main.teardown_turn; why: its comment), and goes ahead once it is free."""
    from khepera_common.node_main import teardown_turn

    with teardown_turn() as had:
        assert had
        verb = subprocess.Popen([sys.executable, "-c", _TURN_VERB], stdout=subprocess.PIPE, text=True)
        assert verb.stdout.readline() == "listed\n"
        with pytest.raises(subprocess.TimeoutExpired):
            verb.wait(1.0)  # well inside TEARDOWN_TURN_WAIT_S; the verb goes ahead after it anyway
    out, _ = verb.communicate(timeout=30)
    assert verb.returncode == 0 and out == "destroying\n", out
