"""The keyboard teleop: its pure key core, then `ros2 run lbd_recorder teleop_keyboard` in a
real pseudo-terminal driving `ros2 run khepera_sim sim` (keys -> the simulated robot moves),
with a joystick, the release timeout, the terminal restored and zero sent on q and SIGTERM."""

import math
import os
import pty
import signal
import termios
import threading
import time

import pytest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Joy

from khepera_msgs.msg import WheelSpeeds
from lbd_recorder import teleop_core as core
from ros_harness import COMMAND_QOS, SENSOR_QOS, NodeProcess, Probe, _param_args
from khepera_common.ros_msgs import STATE_QOS

UP, LEFT = b"\x1b[A", b"\x1b[D"


def test_key_decoder_splits_escape_sequences_across_reads():
    d = core.KeyDecoder()
    assert d.feed(b"\x1b[A\x1b[Dq\x03") == ["up", "left", "q", "ctrl-c"]
    assert d.feed(b"\x1b[", final=False) == []
    assert d.feed(b"C") == ["right"]
    assert d.feed(b"\x1b") == ["esc"]
    assert d.feed(b"\x1b[15~i") == ["i"]  # an F-key is skipped whole


def test_thesis_bindings_scale_and_release_timeout():
    s, tm = core.TeleopState(), core.TeleopTiming(initial_timeout_s=0.5)
    for key, want in (("up", (3, 3)), ("left", (1, 2)), ("right", (2, 1)), ("down", (-1, -1))):
        core.press(s, key, 0.0)
        assert core.command(s, 0.0, tm) == want
    core.press(s, "+", 0.0)
    core.press(s, "i", 0.0)
    assert core.command(s, 0.0, tm) == (6, 6)
    for _ in range(10):
        core.press(s, "+", 0.0)
    core.press(s, "up", 0.0)
    assert core.command(s, 0.0, tm) == (18, 18)  # scale 6 at most, within +-20
    # held key: press, auto-repeat delay, then repeats every 33 ms
    s = core.TeleopState()
    times = [0.0] + [0.5 + 0.033 * k for k in range(10)]
    for t in times:
        core.press(s, "up", t)
        assert core.command(s, t, tm) == (3, 3)
    assert core.command(s, 0.4, tm) == (3, 3)  # before repeats were known: the long timeout holds
    last = times[-1]
    assert core.command(s, last + 0.14, tm) == (3, 3)
    assert core.command(s, last + 0.16, tm) == (0, 0)  # 3 x 33 ms < 0.15 s floor: released
    core.press(s, "up", 10.0)
    core.press(s, " ", 10.01)
    assert core.command(s, 10.01, tm) == (0, 0)
    core.press(s, "s", 11.0)
    core.press(s, "h", 11.0)
    assert s.events == ["episode_start", "help"]


def test_joystick_formula():
    assert core.joystick_command([0.0, 1.0]) == (8, 8)  # stick forward: straight at a = 8
    assert core.joystick_command([0.0, 0.0]) == (0, 0)
    assert core.joystick_command([1.0, 0.0]) == (0, 16)  # stick left: spins left
    left, right = core.joystick_command([1.0, 1.0])
    assert (left, right) == (round(8 * (math.sqrt(2) - 1)), 19)  # max 8(1 + sqrt 2) = 19.3
    with pytest.raises(ValueError, match="2 axes"):
        core.joystick_command([0.5])
    with pytest.raises(ValueError, match="finite"):
        core.joystick_command([float("nan"), 0.0])


class PtyTeleop:
    """`ros2 run lbd_recorder teleop_keyboard` with its stdin/stdout on a pseudo-terminal."""

    def __init__(self, params, cmd=None):
        self.cmd = cmd or ["ros2", "run", "lbd_recorder", "teleop_keyboard", "--ros-args", *_param_args(params)]
        self.pid, self.fd = pty.fork()
        if self.pid == 0:
            os.execvp(self.cmd[0], self.cmd)
        self.out = bytearray()
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        while True:
            try:
                data = os.read(self.fd, 4096)
            except OSError:
                return
            if not data:
                return
            self.out += data

    def text(self):
        return self.out.decode(errors="replace")

    def send(self, data: bytes):
        os.write(self.fd, data)

    def hold(self, key: bytes, seconds: float, interval=0.033):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.send(key)
            time.sleep(interval)  # a terminal's auto-repeat rate

    def lflag(self):
        return termios.tcgetattr(self.fd)[3]

    def wait(self, timeout=20):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                return os.waitstatus_to_exitcode(status)
            time.sleep(0.05)
        os.kill(self.pid, signal.SIGKILL)
        raise AssertionError(f"teleop did not exit:\n{self.text()}")


def last_is_zero(probe, sub):
    """The last command heard is zero (acknowledged by DDS before the teleop exited; the
    probe's executor may still be handing it over)."""
    probe.wait_until(
        lambda: probe.messages(sub) and (probe.messages(sub)[-1].left, probe.messages(sub)[-1].right) == (0.0, 0.0),
        timeout=10,
        what="a final zero command",
    )


def yaw(m):
    q = m.pose.pose.orientation
    return 2.0 * math.atan2(q.z, q.w)


@pytest.fixture(scope="module")
def sim():
    with NodeProcess("khepera_sim", "sim", params={"world": "arena", "camera_enabled": False}) as node:
        yield node


def test_keys_in_a_terminal_drive_the_simulated_robot(sim):
    with Probe("teleop_test") as probe:
        truth = probe.subscribe(Odometry, "/khepera/ground_truth", qos=STATE_QOS)
        teacher = probe.subscribe(WheelSpeeds, "/khepera/teacher_cmd", qos=COMMAND_QOS)
        joy = probe.publisher(Joy, "/joy", qos=SENSOR_QOS)
        probe.wait_for_publishers(truth)
        tele = PtyTeleop({"initial_release_s": 0.6})
        try:
            probe.wait_for_publishers(teacher)
            probe.wait_until(lambda: "Khepera teleop" in tele.text(), what="the help text")
            probe.wait_until(lambda: not tele.lflag() & termios.ICANON, what="raw mode")
            probe.clear(truth)
            start = probe.wait_for(truth)

            def hold_until(key, done, limit=30.0):
                """Hold a key (auto-repeat) until the robot has done something: the sim
                matches the teleop's publisher after a discovery delay on a loaded machine."""
                end = time.monotonic() + limit
                while time.monotonic() < end:
                    tele.hold(key, 0.5)
                    got = probe.messages(truth)
                    if got and done(got[-1]):
                        return got[-1]
                raise AssertionError(f"the robot did not respond to {key!r}:\n{tele.text()}")

            tele.send(b"+++++")  # scale 6: (18, 18)
            moved = hold_until(UP, lambda m: m.pose.pose.position.x - start.pose.pose.position.x > 0.08)
            assert abs(yaw(moved) - yaw(start)) < 0.2  # straight on
            probe.wait_for(teacher, lambda m: (m.left, m.right) == (18.0, 18.0))
            probe.clear(teacher)
            probe.wait_for(teacher, lambda m: (m.left, m.right) == (0.0, 0.0))  # released
            hold_until(LEFT, lambda m: yaw(m) - yaw(moved) > 0.3)  # CCW: left
            probe.clear(teacher)
            probe.wait_for(teacher, lambda m: (m.left, m.right) == (0.0, 0.0))
            joy.publish(Joy(axes=[0.0, 1.0]))
            probe.wait_for(teacher, lambda m: (m.left, m.right) == (8.0, 8.0))
            tele.hold(UP, 0.5)
            tele.send(b"q")
            assert tele.wait() == 0
            last_is_zero(probe, teacher)
            assert tele.lflag() & termios.ICANON and tele.lflag() & termios.ECHO  # terminal restored
        finally:
            if tele.pid:
                try:
                    os.kill(tele.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass


def test_sigterm_while_driving_sends_zero_and_restores_the_terminal(sim):
    with Probe("teleop_test2") as probe:
        teacher = probe.subscribe(WheelSpeeds, "/khepera/teacher_cmd", qos=COMMAND_QOS)
        twist = probe.subscribe(Twist, "/khepera/cmd_vel", qos=COMMAND_QOS)
        tele = PtyTeleop({"output": "both"})  # wheel_cmd and a stock cmd_vel Twist
        try:
            probe.wait_for_publishers(teacher)
            probe.wait_for_publishers(twist)
            probe.wait_until(lambda: not tele.lflag() & termios.ICANON, what="raw mode")
            tele.send(b"s")  # no recorder running: said so, no crash
            probe.wait_until(lambda: "no recorder" in tele.text(), what="the no-recorder line")
            hold_until_sent(probe, tele, UP, teacher, lambda m: (m.left, m.right) == (3.0, 3.0))
            probe.wait_for(twist, lambda m: abs(m.linear.x - 3 * 0.008) < 1e-9 and m.angular.z == 0.0)
            os.kill(tele.pid, signal.SIGTERM)
            assert tele.wait() == 0
            last_is_zero(probe, teacher)
            assert tele.lflag() & termios.ICANON and tele.lflag() & termios.ECHO
        finally:
            try:
                os.kill(tele.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


CRASHING_TELEOP = """
import sys
import lbd_recorder.teleop_node as t
feed = t.TeleopNode.feed_keys
def feed_then_fail(self, data, final=True):      # a fault injected from outside the node
    feed(self, data, final)
    if b"!" in data:
        raise RuntimeError("injected fault")
t.TeleopNode.feed_keys = feed_then_fail
sys.exit(t.main())
"""


def hold_until_sent(probe, tele, key, sub, done, limit=30.0):
    """Hold a key in short bursts until a matching command has arrived: the teleop's
    writer may match the probe's reader a moment after the probe has seen the writer, and
    a command sent before that is not delivered (volatile), as a person would press again."""
    end = time.monotonic() + limit
    while time.monotonic() < end:
        tele.hold(key, 0.3)
        if any(done(m) for m in probe.messages(sub)):
            return
    raise AssertionError(f"no matching command on {sub.topic_name} while holding {key!r}:\n{tele.text()}")


def test_a_crash_while_driving_sends_zero_and_restores_the_terminal(sim):
    import sys

    with Probe("teleop_test3") as probe:
        teacher = probe.subscribe(WheelSpeeds, "/khepera/teacher_cmd", qos=COMMAND_QOS)
        tele = PtyTeleop({}, cmd=[sys.executable, "-c", CRASHING_TELEOP])
        try:
            probe.wait_for_publishers(teacher)
            probe.wait_until(lambda: not tele.lflag() & termios.ICANON, what="raw mode")
            hold_until_sent(probe, tele, UP, teacher, lambda m: (m.left, m.right) == (3.0, 3.0))
            tele.send(UP + b"!")
            assert tele.wait() == 1
            assert "injected fault" in tele.text()
            last_is_zero(probe, teacher)
            assert tele.lflag() & termios.ICANON and tele.lflag() & termios.ECHO
        finally:
            try:
                os.kill(tele.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
