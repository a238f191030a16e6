"""Driver node and serial emulator node as separate processes, over a real pty and real DDS.

The emulator logs every exchange (JSON lines, written before the reply leaves), so the
test compares what the driver published with what the robot really answered.
Also the home of the helpers the other driver test files import.
"""

from __future__ import annotations

import json
import math
import signal
import time

import pytest

from ros_harness import COMMAND_QOS, SENSOR_QOS, NodeProcess, Probe

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
from khepera_msgs.msg import Proximity, WheelSpeeds  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402

from khepera_common.model import DEFAULT_MODEL  # noqa: E402
from khepera_common.odometry import OdometryState, odometry_step  # noqa: E402
from khepera_common.ros_msgs import STATE_QOS, quaternion_yaw  # noqa: E402

# Facing the +x wall of the arena from 17 cm, clear of the ball: driving forward brings
# the front sensors from the floor value up the curve.
START_POSE = [0.85, 0.30, 0.0]


# --- helpers (imported by test_driver_faults and test_driver_swap) ---------------------------
class EventLog:
    """The emulator's JSON-lines log, read as it grows."""

    def __init__(self, path):
        self.path = path

    def entries(self):
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return []
        out = []
        for line in text.splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # a line being written
                pass
        return out

    def exchanges(self):
        return [e for e in self.entries() if "rx" in e]

    def received(self):
        return [e["rx"] for e in self.exchanges()]

    def wait_for(self, predicate, timeout=30.0, what="an exchange"):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            entries = self.exchanges()
            for i, e in enumerate(entries):
                if predicate(e, i, entries):
                    return i, entries
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {what}; last exchanges: {self.received()[-15:]}")

    def wait_rx(self, rx, after=0, timeout=30.0):
        return self.wait_for(lambda e, i, _: i >= after and e["rx"] == rx, timeout, f"'{rx}' after #{after}")[0]


class Commander:
    """Publishes a wheel command at 10 Hz from the probe (None: stop publishing)."""

    def __init__(self, probe, topic="/khepera/wheel_cmd"):
        self.pub = probe.publisher(WheelSpeeds, topic, COMMAND_QOS)
        self.command = None
        self.timer = probe.create_timer(0.1, self._tick)
        self.probe = probe

    def _tick(self):
        if self.command is not None:
            self.pub.publish(WheelSpeeds(left=float(self.command[0]), right=float(self.command[1])))

    def set(self, command):
        self.command = command

    def close(self):
        self.probe.destroy_timer(self.timer)


def set_remote_params(probe, node_name, **values):
    """Set parameters of another node through its service; returns the SetParametersResult list."""
    params = []
    for name, value in values.items():
        pv = ParameterValue()
        if isinstance(value, bool):
            pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, value
        elif isinstance(value, int):
            pv.type, pv.integer_value = ParameterType.PARAMETER_INTEGER, value
        elif isinstance(value, float):
            pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, value
        else:
            pv.type, pv.string_value = ParameterType.PARAMETER_STRING, str(value)
        params.append(Parameter(name=name, value=pv))
    return probe.call(SetParameters, f"/{node_name}/set_parameters", SetParameters.Request(parameters=params)).results


def diag_values(msg):
    s = msg.status[0]
    return dict(
        level=s.level[0] if isinstance(s.level, bytes) else s.level,
        message=s.message,
        **{kv.key: kv.value for kv in s.values},
    )


def emulator_process(tmp_path, name="emu", **params):
    link = tmp_path / name / "ttyKH0"
    log = tmp_path / f"{name}.jsonl"
    p = dict(
        link_path=str(link),
        event_log=str(log),
        noise=False,
        start_pose=START_POSE,
        baud=115200,
        path_file=str(tmp_path / f"{name}.path"),
    )
    p.update(params)
    return NodeProcess("khepera_sim", "serial_emulator", params=p), link, EventLog(log)


def driver_process(link, **params):
    p = dict(port=str(link), baud=115200)
    p.update(params)
    return NodeProcess("khepera_driver", "driver", params=p)


# --- one emulator + driver pair for this module --------------------------------------------------
@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("driver_ros")
    emu, link, log = emulator_process(tmp)
    emu.start()
    emu.wait_for_log("virtual Khepera II on")
    drv = driver_process(link)
    drv.start()
    probe = Probe("driver_ros")
    subs = dict(
        prox=probe.subscribe(Proximity, "/khepera/proximity", SENSOR_QOS),
        odom=probe.subscribe(Odometry, "/khepera/odom", STATE_QOS),
        speeds=probe.subscribe(WheelSpeeds, "/khepera/wheel_speeds", STATE_QOS),
        diag=probe.subscribe(DiagnosticArray, "/diagnostics", STATE_QOS),
    )
    cmd = Commander(probe)
    for sub in subs.values():
        probe.wait_for_publishers(sub)
    probe.wait_for_subscribers(cmd.pub)
    drv.wait_for_log("connected to")
    yield dict(emu=emu, drv=drv, log=log, probe=probe, cmd=cmd, tmp=tmp, link=link, **subs)
    cmd.close()
    probe.close()
    drv.stop()
    emu.stop()


def test_commanded_speeds_reach_the_robot_and_its_encoders_advance_by_the_expected_pulses(rig):
    log, cmd = rig["log"], rig["cmd"]
    cmd.set((5, 5))
    i_d = log.wait_rx("D,5,5")
    step_d = log.exchanges()[i_d]["step"]

    def h_replies(entries):
        return [e for e in entries[i_d:] if e["rx"] == "H" and e["step"] > step_d]

    _, entries = log.wait_for(lambda e, i, ent: len(h_replies(ent)) >= 6, what="six encoder reads while driving")
    hs = h_replies(entries)
    for a, b in zip(hs, hs[1:]):
        la, ra = map(int, a["tx"].split(",")[1:])
        lb, rb = map(int, b["tx"].split(",")[1:])
        # 5 units = 5 pulses / 10 ms = 50 pulses per 0.1 s step, exactly (noise off)
        assert (lb - la, rb - ra) == (50 * (b["step"] - a["step"]),) * 2, (a, b)
    assert hs[-1]["step"] > hs[0]["step"]
    rig["probe"].wait_for(rig["speeds"], lambda m: (m.left, m.right) == (5.0, 5.0))


def test_proximity_on_the_topic_equals_the_emulators_readings(rig):
    log, probe = rig["log"], rig["probe"]
    rig["cmd"].set((5, 5))
    probe.clear(rig["prox"])
    # Wait until the robot, closing in on the wall, reads something above the floor.
    probe.wait_for(rig["prox"], lambda m: max(m.raw) > 150, timeout=30)
    rig["cmd"].set((0, 0))
    replies = {tuple(map(int, e["tx"].split(",")[1:])) for e in log.exchanges() if e["rx"] == "N" and e["tx"]}
    msgs = probe.messages(rig["prox"])
    assert msgs and all(tuple(m.raw) in replies for m in msgs)
    assert len({tuple(m.raw) for m in msgs}) >= 3  # the values changed while it drove
    near = max(msgs, key=lambda m: max(m.raw))
    k = max(range(8), key=lambda j: near.raw[j])
    assert math.isfinite(near.range_m[k]) and 0.008 <= near.range_m[k] <= 0.1
    assert all(math.isinf(r) for raw, r in zip(near.raw, near.range_m) if raw <= 100)


def test_odometry_integrates_the_encoder_counts(rig):
    log, probe, cmd = rig["log"], rig["probe"], rig["cmd"]
    cmd.set((-5, 5))  # turn on the spot
    probe.clear(rig["odom"])
    probe.wait_for(rig["odom"], lambda m: quaternion_yaw(m.pose.pose.orientation) > 0.3, timeout=30)
    cmd.set((0, 0))
    # Replay the driver's integration from the emulator's H replies since the connection.
    exchanges = log.exchanges()
    start = max(i for i, e in enumerate(exchanges) if e["rx"] == "B")
    state, poses = OdometryState(), []
    for e in exchanges[start:]:
        if e["rx"] == "H" and e["tx"]:
            counts = tuple(map(int, e["tx"].split(",")[1:]))
            state = odometry_step(state, counts, 0.1 if state.encoders else 1.0, DEFAULT_MODEL)
            poses.append((state.pose, counts))
    base = poses[0][1]
    for m in probe.messages(rig["odom"]):
        x, y, yaw = m.pose.pose.position.x, m.pose.pose.position.y, quaternion_yaw(m.pose.pose.orientation)
        match = [
            c
            for p, c in poses
            if abs(p[0] - x) < 1e-9 and abs(p[1] - y) < 1e-9 and abs(math.remainder(p[2] - yaw, 2 * math.pi)) < 1e-9
        ]
        assert match, f"odom pose {(x, y, yaw)} is no integration of the robot's counts"
        assert m.header.frame_id == "khepera/odom" and m.child_frame_id == "khepera/base_link"
    last = probe.messages(rig["odom"])[-1]
    yaw = quaternion_yaw(last.pose.pose.orientation)
    counts = next(c for p, c in poses if abs(math.remainder(p[2] - yaw, 2 * math.pi)) < 1e-9)
    # Independent of the integrator: the heading is the wheel travel difference over the base.
    expected_yaw = ((counts[1] - base[1]) - (counts[0] - base[0])) * DEFAULT_MODEL.pulse_m / DEFAULT_MODEL.wheel_base_m
    assert math.remainder(yaw - expected_yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_cmd_vel_drives_the_wheels(rig):
    log = rig["log"]
    n = len(log.exchanges())
    rig["cmd"].set(None)
    pub = rig["probe"].publisher(Twist, "/khepera/cmd_vel", COMMAND_QOS)
    rig["probe"].wait_for_subscribers(pub)
    t = Twist()
    t.linear.x = 0.04  # 0.04 m/s = 5 units on both wheels
    pub.publish(t)
    log.wait_rx("D,5,5", after=n)
    t.linear.x, t.angular.z = 0.0, 2 * 0.008 * 3 / DEFAULT_MODEL.wheel_base_m  # +-3 units
    pub.publish(t)
    log.wait_rx("D,-3,3", after=n)


def test_nan_commands_are_refused_and_the_node_keeps_running(rig):
    drv, log, probe = rig["drv"], rig["log"], rig["probe"]
    rig["cmd"].set(None)
    pub = probe.publisher(WheelSpeeds, "/khepera/wheel_cmd", COMMAND_QOS)
    probe.wait_for_subscribers(pub)
    pub.publish(WheelSpeeds(left=2.0, right=2.0))
    n = log.wait_rx("D,2,2")
    pub.publish(WheelSpeeds(left=math.nan, right=1.0))
    drv.wait_for_log("wheel_cmd ignored: wheel command left must be a finite number")
    twist = probe.publisher(Twist, "/khepera/cmd_vel", COMMAND_QOS)
    probe.wait_for_subscribers(twist)
    bad = Twist()
    bad.angular.z = math.inf
    twist.publish(bad)
    drv.wait_for_log("cmd_vel (linear.x=0.0, angular.z=inf) ignored")
    pub.publish(WheelSpeeds(left=-2.0, right=-2.0))
    log.wait_rx("D,-2,-2", after=n)
    assert drv.proc.poll() is None
    assert not any(e["rx"].startswith("D,") and "nan" in e["rx"].lower() for e in log.exchanges())


def test_watchdog_stops_the_motors_when_commands_stop(rig):
    log, probe, cmd = rig["log"], rig["probe"], rig["cmd"]
    cmd.set((4, 4))
    n = log.wait_rx("D,4,4")
    probe.clear(rig["diag"])
    cmd.set(None)  # the controller went quiet
    log.wait_rx("D,0,0", after=n, timeout=10)
    probe.wait_for(rig["speeds"], lambda m: (m.left, m.right) == (0.0, 0.0))
    probe.wait_for(rig["diag"], lambda m: "watchdog" in diag_values(m)["message"])
    rig["drv"].wait_for_log("watchdog: no command for 1 s")


def test_invalid_runtime_parameters_are_refused_with_a_reason(rig):
    probe, log = rig["probe"], rig["log"]
    bad = set_remote_params(probe, "khepera_driver", speed_limit=-3.0)
    assert not bad[0].successful and "speed_limit" in bad[0].reason and "-3.0" in bad[0].reason
    ro = set_remote_params(probe, "khepera_driver", port="/dev/null")
    assert not ro[0].successful
    mixed = set_remote_params(probe, "khepera_driver", reconnect_backoff_min_s=10.0)
    assert not mixed[0].successful and "backoff_max_s" in mixed[0].reason
    ok = set_remote_params(probe, "khepera_driver", speed_limit=3.0)
    assert ok[0].successful
    n = len(log.exchanges())
    rig["cmd"].set((9, 9))
    log.wait_rx("D,3,3", after=n)  # clamped to the new limit
    rig["cmd"].set(None)
    assert set_remote_params(probe, "khepera_driver", speed_limit=20.0)[0].successful
    assert rig["drv"].proc.poll() is None


def test_emulator_announces_its_device_on_a_topic_and_in_a_file(rig):
    from std_msgs.msg import String
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = rig["probe"].subscribe(String, "/serial_emulator/device", latched)
    assert rig["probe"].wait_for(sub).data == str(rig["link"])  # late joiner still gets it
    assert (rig["tmp"] / "emu.path").read_text().strip() == str(rig["link"])


def test_diagnostics_report_the_link(rig):
    msg = rig["probe"].wait_for(rig["diag"], lambda m: m.status and m.status[0].name == "khepera_driver: khepera")
    v = diag_values(msg)
    assert v["level"] == 0 and v["state"] == "ok" and v["bios_version"] == "5.02"
    assert int(v["replies"]) > 0 and msg.status[0].hardware_id == str(rig["link"])


def test_sigint_sends_stop_and_exits_cleanly(rig):
    log, cmd = rig["log"], rig["cmd"]
    cmd.set((6, 6))
    n = log.wait_rx("D,6,6")
    assert rig["drv"].stop(signal.SIGINT) == 0
    assert log.received()[-1] == "D,0,0" and log.received().index("D,0,0", n) > n
    assert "D,0,0 acknowledged by the robot" in rig["drv"].log


def test_sigterm_sends_stop_too(rig):
    log = rig["log"]
    rig["drv"].stop()  # one client per port (exclusive lock)
    drv = driver_process(rig["link"])
    with drv:
        drv.wait_for_log("connected to")
        rig["cmd"].set((7, 7))
        n = log.wait_rx("D,7,7")
        assert drv.stop(signal.SIGTERM) == 0
    rig["cmd"].set(None)
    assert log.received()[-1] == "D,0,0" and len(log.received()) > n


@pytest.mark.parametrize(
    "params,words",
    [
        ({"foo": 1}, "unknown parameter(s) ['foo']"),
        ({"speed_limit": 200.0}, "'speed_limit' must be in"),
        ({"robot_names": ["a", "b"]}, "exactly one robot"),
        ({"baud": 1234}, "'baud' must be one of"),
        ({"stop_bits": 3}, "'stop_bits' must be one of"),
        ({"command_timeout_s": -1.0}, "'command_timeout_s' must be in"),
        ({"speed_limit": "fast"}, "'speed_limit'"),
    ],
)
def test_bad_start_up_parameters_exit_with_code_2_and_say_why(tmp_path, params, words):
    p = NodeProcess("khepera_driver", "driver", params=dict(port=str(tmp_path / "none"), **params)).start()
    assert p.wait_exit(30) == 2
    assert words in p.log


def test_emulator_bad_parameters_exit_with_code_2(tmp_path):
    p = NodeProcess("khepera_sim", "serial_emulator", params=dict(drop_rate=1.5, link_path=str(tmp_path / "t"))).start()
    assert p.wait_exit(30) == 2 and "'drop_rate' must be in" in p.log
    p = NodeProcess("khepera_sim", "serial_emulator", params=dict(bogus=True, link_path=str(tmp_path / "t"))).start()
    assert p.wait_exit(30) == 2 and "unknown parameter(s) ['bogus']" in p.log


def test_a_missing_port_is_reported_and_retried_not_fatal(tmp_path):
    p = NodeProcess(
        "khepera_driver", "driver", params=dict(port=str(tmp_path / "nothing"), reconnect_backoff_max_s=0.5)
    ).start()
    try:
        p.wait_for_log("connect attempt 1 failed: cannot open")
        p.wait_for_log("connect attempt 2 failed")
        assert p.proc.poll() is None
    finally:
        assert p.stop() == 0
