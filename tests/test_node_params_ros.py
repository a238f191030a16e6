"""Parameters as a ROS user expects them, on the real sim through real DDS and the real
`ros2` command: what `ros2 param dump` wrote loads back, a shared `/**` file starts every
node, an integer is taken for a double, a set of an undeclared name says the name,
use_sim_time on the sim does not stop it, a top view path that can't be written is refused
(and never kills the sim), files that are not text name themselves."""

import subprocess

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger

from khepera_common.ros_msgs import CLOCK_QOS
from ros_harness import NodeProcess, Probe

NS = "/rt"  # the module's running sim; start-up tests use the root namespace
QUICK = {
    "world": "arena",
    "camera_enabled": False,
    "top_view_rate_hz": 0.0,
    "start_paused": True,
    "publish_markers": False,
    "publish_tf": False,
}


def ros2(*args, timeout=60):
    return subprocess.run(["ros2", *args], capture_output=True, text=True, timeout=timeout)


def one_line_exit_2(node: NodeProcess, words: str):
    try:
        code = node.wait_exit()
    finally:
        node.stop()  # a node that did not exit is not left running
    assert code == 2, node.log
    assert "Traceback" not in node.log, node.log
    assert any(words in line for line in node.output), node.log


def sim(params=None, ros_args=()):
    return NodeProcess("khepera_sim", "sim", params={**QUICK, **(params or {})}, ros_args=ros_args)


@pytest.fixture(scope="module")
def running():
    with sim(ros_args=["-r", f"__ns:={NS}"]) as node:
        node.wait_for_log("simulating 1 robot")
        probe = Probe("params_probe")
        try:
            yield node, probe
        finally:
            probe.close()


def set_raw(probe, name, value: ParameterValue):
    req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=value)])
    return probe.call(SetParameters, f"{NS}/khepera_sim/set_parameters", req).results[0]


# --- what ROS itself declares, and shared params files ------------------------------------------
def test_what_param_dump_wrote_loads_back_with_params_file(tmp_path):
    with sim({"speed_limit": 13.0}) as first:
        first.wait_for_log("simulating 1 robot")
        dump = ros2("param", "dump", "/khepera_sim")
    assert dump.returncode == 0, dump.stderr
    assert "start_type_description_service" in dump.stdout and "use_sim_time" in dump.stdout
    f = tmp_path / "dump.yaml"
    f.write_text(dump.stdout)
    with NodeProcess("khepera_sim", "sim", ros_args=["--params-file", str(f)]) as again:
        again.wait_for_log("simulating 1 robot")
        got = ros2("param", "get", "/khepera_sim", "speed_limit")
    assert got.stdout == "Double value is: 13.0\n", got.stdout + got.stderr


def test_a_shared_params_file_starts_a_node_that_lacks_some_of_its_parameters(tmp_path):
    f = tmp_path / "all.yaml"
    f.write_text(
        "/**:\n  ros__parameters:\n    speed_limit: 12.0\n    base_speed: 4.0\n    qos_overrides./clock.publisher.depth: 3\n"
    )
    with sim(ros_args=["--params-file", str(f)]) as node:
        node.wait_for_log("simulating 1 robot")
        warning = node.wait_for_log("ignoring parameter(s)")
        got = ros2("param", "get", "/khepera_sim", "speed_limit")
    assert "['base_speed']" in warning and "qos_overrides" not in warning
    assert got.stdout == "Double value is: 12.0\n", got.stdout + got.stderr


@pytest.mark.parametrize("how", ["own section", "-p"])
def test_an_unknown_parameter_given_to_the_node_by_name_is_still_an_error(tmp_path, how):
    f = tmp_path / "own.yaml"
    f.write_text(
        "/**:\n  ros__parameters:\n    base_speed: 4.0\nkhepera_sim:\n  ros__parameters:\n    speed_limt: 12.0\n"
    )
    ros_args = ["--params-file", str(f)] if how == "own section" else ["-p", "speed_limt:=12.0"]
    node = sim(ros_args=ros_args).start()
    one_line_exit_2(node, "unknown parameter(s) ['speed_limt'] for node 'khepera_sim'")
    assert "base_speed" not in node.log.split("known:")[0]


@pytest.mark.parametrize(
    "ros_args, named",
    [
        (["-p", "a:=1", "-p", "khepera_sim:b:=2", "-p", "*:c:=3"], {"a", "b"}),
        (["--params-file", "FILE"], {"own", "nested.deep", "ns_own"}),
    ],
)
def test_which_parameters_count_as_given_to_the_node_by_name(tmp_path, ros_args, named):
    from khepera_common.node_params import explicit_names

    f = tmp_path / "p.yaml"
    f.write_text(
        "/**:\n  ros__parameters: {shared: 1}\n/*/khepera_sim:\n  ros__parameters: {star: 1}\n"
        "/lab/khepera_sim:\n  ros__parameters: {own: 1, nested: {deep: 2}}\n"
        "lab:\n  khepera_sim:\n    ros__parameters: {ns_own: 1}\n"
        "khepera_sim:\n  ros__parameters: {root_node: 1}\n"
    )
    args = [str(f) if a == "FILE" else a for a in ros_args]
    fqn = "/khepera_sim" if ros_args[0] == "-p" else "/lab/khepera_sim"
    assert explicit_names(args, fqn) == named


# --- integers for doubles -------------------------------------------------------------------------
def test_an_integer_on_the_command_line_is_taken_for_a_double():
    with sim({"speed_limit": 10}) as node:
        node.wait_for_log("simulating 1 robot")
        got = ros2("param", "get", "/khepera_sim", "speed_limit")
    assert got.stdout == "Double value is: 10.0\n", got.stdout + got.stderr


def test_an_integer_set_on_a_double_parameter_is_taken_as_rclcpp_clients_send_it(running):
    node, probe = running
    result = set_raw(probe, "speed_limit", ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=11))
    assert result.successful, result.reason
    got = ros2("param", "get", f"{NS}/khepera_sim", "speed_limit")
    assert got.stdout == "Double value is: 11.0\n"
    # a double for an integer parameter stays refused, as ROS does
    refused = set_raw(probe, "seed", ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=3.0))
    assert not refused.successful


# --- naming the undeclared parameter ------------------------------------------------------------
def test_setting_an_undeclared_parameter_names_it(running):
    r = ros2("param", "set", f"{NS}/khepera_sim", "nosuch", "1")
    assert r.returncode != 0
    assert "parameter 'nosuch' is not declared by node '/rt/khepera_sim'" in r.stderr, r.stderr
    assert "[]" not in r.stderr


# --- the sim is the clock ---------------------------------------------------------------------------
def clock_reaches(probe, sub, t_s, timeout=60):
    return probe.wait_for(sub, lambda m: m.clock.sec + 1e-9 * m.clock.nanosec >= t_s, timeout=timeout)


def test_use_sim_time_on_the_sim_is_harmless_it_keeps_publishing_clock():
    # A shared `/**: {use_sim_time: true}` file gives it to the sim too: it must still run.
    with sim({"use_sim_time": True, "start_paused": False}) as node:
        node.wait_for_log("simulating 1 robot")
        probe = Probe("clock_probe")
        try:
            sub = probe.subscribe(Clock, "/clock", CLOCK_QOS)
            clock_reaches(probe, sub, 1.0)
        finally:
            probe.close()
        assert node.proc.poll() is None


def test_use_sim_time_set_on_the_running_sim_is_harmless_too(running):
    node, probe = running
    r = ros2("param", "set", f"{NS}/khepera_sim", "use_sim_time", "true")
    assert r.returncode == 0, r.stdout + r.stderr
    try:
        sub = probe.subscribe(Clock, "/clock", CLOCK_QOS)
        step = probe.call(Trigger, f"{NS}/sim/step")
        assert step.success, step.message
        t_now = float(step.message.split()[2])
        assert probe.call(SetBool, f"{NS}/sim/pause", SetBool.Request(data=False)).success
        clock_reaches(probe, sub, t_now + 1.0)
    finally:
        assert probe.call(SetBool, f"{NS}/sim/pause", SetBool.Request(data=True)).success
        assert ros2("param", "set", f"{NS}/khepera_sim", "use_sim_time", "false").returncode == 0


# --- the top view path ----------------------------------------------------------------------------
@pytest.mark.parametrize("path", ["myview", "FOLDER"])
def test_a_top_view_path_that_is_no_png_name_is_refused_at_start(tmp_path, path):
    path = str(tmp_path) if path == "FOLDER" else path
    node = sim({"top_view_path": path}).start()
    one_line_exit_2(node, "parameter 'top_view_path'")


def test_a_bad_top_view_path_set_while_running_is_refused_and_save_answers_errors(running, tmp_path):
    node, probe = running
    r = ros2("param", "set", f"{NS}/khepera_sim", "top_view_path", "myview")
    assert r.returncode != 0 and "must name a .png file" in r.stderr, r.stdout + r.stderr
    blocker = tmp_path / "a_file"
    blocker.write_text("mine")
    assert ros2("param", "set", f"{NS}/khepera_sim", "top_view_path", str(blocker / "v.png")).returncode == 0
    reply = probe.call(Trigger, f"{NS}/sim/save_top_view", timeout=20)
    assert not reply.success and reply.message, reply
    assert blocker.read_text() == "mine"
    assert probe.call(SetBool, f"{NS}/sim/pause", SetBool.Request(data=True)).success  # still alive
    assert node.proc.poll() is None


def test_saving_under_a_name_opencv_cannot_encode_is_an_oserror(tmp_path):
    from khepera_sim.render import TopView
    from khepera_common.world import load_world

    view = TopView(load_world("arena"))
    with pytest.raises(OSError, match="could not write PNG"):
        view.save_png(tmp_path / "myview", view.draw([(0.5, 0.5, 0.0)]))


# --- files that are not text ------------------------------------------------------------------------
def test_a_params_file_that_is_not_utf8_is_one_line_naming_it(tmp_path):
    f = tmp_path / "latin1.yaml"
    f.write_bytes('/**:\n  ros__parameters:\n    world: "caf\xe9"\n'.encode("latin-1"))
    node = NodeProcess("khepera_sim", "sim", ros_args=["--params-file", str(f)]).start()
    one_line_exit_2(node, f"params file {f}: not UTF-8 text")


def test_a_binary_world_file_is_one_line_naming_it(tmp_path):
    f = tmp_path / "world.yaml"
    f.write_bytes(bytes(range(256)) * 4)
    node = sim({"world": str(f)}).start()
    one_line_exit_2(node, f"world file {f}: not UTF-8 text")


def test_a_bringup_file_that_is_not_utf8_is_one_line_naming_it(tmp_path):
    f = tmp_path / "bringup.yaml"
    data = b'nodes:\n  sim:\n    parameters: {world: "\xff\xfe"}\n'
    f.write_bytes(data)
    offset = data.index(b"\xff")
    r = ros2("launch", str(f))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"bringup: bring-up file {f}: not UTF-8 text (byte 0xff at offset {offset})"
    ]
    assert "[bringup] started" not in r.stdout
