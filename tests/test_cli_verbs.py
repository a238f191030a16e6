"""The `ros2` command on bad input and the verbs a ROS user types on day one, as a user types
them: the real command in subprocesses, against a real sim over DDS."""

import os
import signal
import subprocess

import pytest
import yaml
from ros_harness import NodeProcess


def ros2(*args, timeout=60):
    return subprocess.run(["ros2", *args], capture_output=True, text=True, timeout=timeout)


def ros2_many(*commands, timeout=90):
    """Several independent `ros2` commands at once (each spends most of its time discovering)."""
    procs = [
        subprocess.Popen(["ros2", *c], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c in commands
    ]
    return [(p.communicate(timeout=timeout), p.returncode) for p in procs]


def ok(result, command=""):
    (out, err), rc = result
    assert rc == 0, f"ros2 {command} -> {rc}\n{out}\n{err}"
    return out


def one_line_error(r, words, code=2):
    """The exit code, no traceback, the words on one line of stderr."""
    text = r.stdout + r.stderr
    assert r.returncode == code, text
    assert "Traceback" not in text, text
    assert any(words in line for line in r.stderr.splitlines()), text


@pytest.fixture(scope="module")
def sim():
    with NodeProcess("khepera_sim", "sim", params={"camera_enabled": False, "world": "arena"}) as proc:
        proc.wait_for_log("simulating 1 robot")
        yield proc


def test_pub_and_call_check_every_field_before_sending(sim):
    cases = [
        (
            ["topic", "pub", "-1", "/khepera/wheel_cmd", "khepera_msgs/msg/WheelSpeeds", "{left: abc}"],
            "Failed to populate field 'left' (double): can't take 'abc'",
        ),  # was a C abort, exit 134
        (
            ["topic", "pub", "-1", "/khepera/wheel_cmd", "khepera_msgs/msg/WheelSpeeds", "{header: {frame_id: 5}}"],
            "Failed to populate field 'header.frame_id' (string): can't take 5",
        ),  # was a TypeError
        (
            [
                "topic",
                "pub",
                "-1",
                "/khepera/wheel_cmd",
                "khepera_msgs/msg/WheelSpeeds",
                "{header: {stamp: {sec: 99999999999}}}",
            ],
            "'header.stamp.sec' (int32)",
        ),
        (
            ["topic", "pub", "-1", "/khepera/wheel_cmd", "khepera_msgs/msg/WheelSpeeds", "{right: true}"],
            "'right' (double): got True, a boolean",
        ),
        (
            [
                "topic",
                "pub",
                "-1",
                "/sim/world_markers",
                "visualization_msgs/msg/MarkerArray",
                "{markers: [{id: 1}, {id: x}]}",
            ],
            "'markers[1].id' (int32)",
        ),
        (["service", "call", "/sim/pause", "std_srvs/srv/SetBool", "{data: 3}"], "'data' (boolean)"),
    ]
    procs = [
        subprocess.Popen(["ros2", *c], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c, _ in cases
    ]
    for (_cmd, words), p in zip(cases, procs):
        out, err = p.communicate(timeout=60)
        one_line_error(subprocess.CompletedProcess(p.args, p.returncode, out, err), words)
        assert "publisher: beginning loop" not in out and "requester" not in out  # nothing was sent


def test_param_set_beyond_int64_is_one_line_and_changes_nothing(sim):
    before = ros2("param", "get", "/khepera_sim", "seed")
    r = ros2("param", "set", "/khepera_sim", "seed", "99999999999999999999")
    one_line_error(r, "parameter 'seed': 99999999999999999999 is out of range for an integer parameter (int64")
    assert ros2("param", "get", "/khepera_sim", "seed").stdout == before.stdout


def _start_until(args, marker):
    """A `ros2` command started, once `marker` has appeared in its output (it is then spinning)."""
    p = subprocess.Popen(
        ["ros2", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    seen = []
    while not any(marker in line for line in seen):
        line = p.stdout.readline()
        assert line, f"ros2 {' '.join(args)} ended before '{marker}': {''.join(seen)}{p.stderr.read()}"
        seen.append(line)
    return p


def test_sigterm_ends_echo_hz_and_call_quietly_with_ros2clis_code(sim):
    procs = [
        _start_until(["topic", "echo", "/khepera/odom"], "---"),
        _start_until(["topic", "hz", "/khepera/odom"], "average rate:"),
        _start_until(
            ["service", "call", "/no/such/service", "std_srvs/srv/Trigger"], "waiting for service to become available"
        ),
    ]
    for p in procs:
        os.kill(p.pid, signal.SIGTERM)  # what `timeout` sends
    for p in procs:
        _out, err = p.communicate(timeout=20)
        assert p.returncode == signal.SIGTERM, err  # 15, as ros2cli returns it
        assert "Traceback" not in err and "Exception" not in err, err


def test_topic_type_find_bw_and_qos_options(sim):
    typed, found, unknown, echoed = ros2_many(
        ("topic", "type", "/khepera/odom"),
        ("topic", "find", "nav_msgs/msg/Odometry"),
        ("topic", "type", "/no/such"),
        (
            "topic",
            "echo",
            "--once",
            "--qos-profile",
            "sensor_data",
            "--qos-depth",
            "5",
            "/khepera/odom",
            "--field",
            "child_frame_id",
        ),
    )
    # --spin-time is a fixed discovery window (ros2cli's meaning): on a loaded 2-core CI machine,
    # 2 s beside four other starting processes once found nothing, so 8 s beside two.
    # Without --once, only --timeout ends an echo (else ros2_many's own time-out would raise).
    counted, timed, no_time = ros2_many(
        ("topic", "find", "-c", "nav_msgs/msg/Odometry", "--spin-time", "8"),
        ("topic", "echo", "--timeout", "2", "/khepera/odom", "--field", "child_frame_id"),
        ("topic", "echo", "--timeout", "0", "/khepera/odom"),
    )
    assert ok(echoed) == "khepera/base_link\n---\n"
    frames = ok(timed).split("---\n")
    assert len(frames) > 2 and set(frames[:-1]) == {"khepera/base_link\n"} and frames[-1] == ""
    assert no_time[1] == 2 and "positive number of seconds" in no_time[0][1]
    assert ok(typed) == "nav_msgs/msg/Odometry\n"
    assert set(ok(found).split()) == {"/khepera/odom", "/khepera/ground_truth"}
    assert ok(counted) == "2\n"
    assert unknown[1] == 1 and "Unknown topic '/no/such'" in unknown[0][1]
    bw = _start_until(["topic", "bw", "/khepera/odom"], "Message size mean:")
    os.killpg(bw.pid, signal.SIGINT)
    out, _err = bw.communicate(timeout=20)
    assert bw.returncode == 0


def test_bw_reports_like_ros2cli():
    from khepera_ros2cli.cli import bandwidth_text

    samples = [(0.0, 740), (0.5, 740), (1.0, 760)]
    assert bandwidth_text(samples, 2.0) == (
        "1.12 KB/s from 3 messages\n\tMessage size mean: 0.75 KB min: 0.74 KB max: 0.76 KB"
    )
    assert bandwidth_text(samples[:1], 2.0) is None


def test_param_describe_and_load(sim, tmp_path):
    params = tmp_path / "p.yaml"
    # integers for double parameters, as a hand-written file has them; a read-only one is refused
    params.write_text("/khepera_sim:\n  ros__parameters:\n    speed_limit: 12\n    ir_noise_sd: 0\n    world: maze\n")
    described, missing = ros2_many(
        ("param", "describe", "/khepera_sim", "speed_limit", "world"), ("param", "describe", "/khepera_sim", "nosuch")
    )
    lines = ok(described).splitlines()
    assert lines[:2] == ["Parameter name: speed_limit", "  Type: double"]
    assert lines[2].startswith("  Description: wheel commands are clamped") and lines[3] == "  Constraints:"
    world = lines.index("Parameter name: world")
    assert lines[world + 1] == "  Type: string" and "    Read only: true" in lines[world:]
    assert missing[1] == 1 and "has no parameter(s) 'nosuch'" in missing[0][1]
    r = ros2("param", "load", "/khepera_sim", str(params))
    assert r.returncode == 1, r.stdout + r.stderr  # one parameter was refused
    assert r.stdout.splitlines() == ["Set parameter speed_limit successful", "Set parameter ir_noise_sd successful"]
    assert r.stderr.startswith("Set parameter world failed: ")
    dumped = yaml.safe_load(ros2("param", "dump", "/khepera_sim").stdout)["/khepera_sim"]["ros__parameters"]
    assert dumped["speed_limit"] == 12.0 and dumped["ir_noise_sd"] == 0.0 and dumped["world"] == "arena"
    one_line_error(
        ros2("param", "load", "/khepera_sim", str(tmp_path / "none.yaml")),
        f"params file {tmp_path / 'none.yaml'}: no such file",
    )


def test_interface_pkg_and_daemon_verbs_and_discovery_options():
    (listed, listed_rc), (pkgs, pkgs_rc), *daemon, (nodes, nodes_rc), (got, got_rc) = ros2_many(
        ("interface", "list"),
        ("pkg", "list"),
        ("daemon", "status"),
        ("daemon", "stop"),
        ("daemon", "start"),
        ("node", "list", "--spin-time", "0.5"),
        ("param", "get", "/no_such_node", "x", "--timeout", "1"),
    )
    lines = listed[0].splitlines()
    assert listed_rc == 0 and lines[0] == "Messages:" and "    khepera_msgs/msg/WheelSpeeds" in lines
    assert lines.index("Services:") < lines.index("    std_srvs/srv/Trigger")
    assert pkgs_rc == 0 and {"khepera_sim", "khepera_msgs", "rclpy"} <= set(pkgs[0].split())
    assert [rc for _, rc in daemon] == [0, 0, 0] and daemon[0][0][0] == "The daemon is not running\n"
    assert nodes_rc == 0
    assert got_rc == 1 and got[1].strip() == "Node not found"
    bad = ros2("topic", "list", "--spin-time", "-1")
    assert bad.returncode == 2 and "--spin-time: must be a positive number of seconds" in bad.stderr


def test_bag_info_names_the_distro_from_metadata(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    Time = store.types["builtin_interfaces/msg/Time"]
    bags = {}
    for name in ("by_rosbags", "by_rosbag2"):
        bags[name] = tmp_path / name
        with Writer(bags[name], version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conn = writer.add_connection("/t", "builtin_interfaces/msg/Time", typestore=store)
            writer.write(conn, 1_000, store.serialize_cdr(Time(sec=1, nanosec=0), "builtin_interfaces/msg/Time"))
    meta = bags["by_rosbag2"] / "metadata.yaml"  # as rosbag2 on Jazzy writes it
    meta.write_text(meta.read_text().replace("ros_distro: rosbags", "ros_distro: jazzy"))
    distro = {
        name: [ln for ln in ros2("bag", "info", str(path)).stdout.splitlines() if ln.startswith("ROS Distro:")]
        for name, path in bags.items()
    }
    assert distro == {
        "by_rosbags": ["ROS Distro:        unknown (written by rosbags)"],
        "by_rosbag2": ["ROS Distro:        jazzy"],
    }


def test_field_checks_reach_nested_arrays_and_octets():
    from khepera_ros2cli.messages import InterfaceError, message_from_yaml
    from rcl_interfaces.msg import ParameterValue
    from std_msgs.msg import UInt8MultiArray

    assert list(message_from_yaml(ParameterValue, "{byte_array_value: [1, 255]}").byte_array_value) == [
        b"\x01",
        b"\xff",
    ]
    for cls, text, words in [
        (ParameterValue, "{byte_array_value: [256]}", "'byte_array_value' (sequence<octet>)"),
        (UInt8MultiArray, "{layout: {dim: [{size: 3}, {size: -1}]}}", "'layout.dim[1].size' (uint32)"),
        (UInt8MultiArray, "{data: [1, 300]}", "'data' (sequence<uint8>)"),
        (
            UInt8MultiArray,
            "{layout: {dim: {size: 3}}}",
            "'layout.dim' (sequence<std_msgs/MultiArrayDimension>): expected a list",
        ),
    ]:
        with pytest.raises(InterfaceError) as err:
            message_from_yaml(cls, text)
        assert words in str(err.value), str(err.value)
