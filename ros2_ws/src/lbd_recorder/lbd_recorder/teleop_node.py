"""`ros2 run lbd_recorder teleop_keyboard`: the teacher drives the robot from a terminal
(and/or a sensor_msgs/Joy joystick), thesis §4.2.1/§4.3.1; key handling in teleop_core.py.

Publishes `R/teacher_cmd` (what the teacher asked, for the recorder) and the robot's
command (`R/wheel_cmd`, or a Twist on `R/cmd_vel`, or both) at `rate_hz`; episode keys
call the recorder's start/stop/discard services.

It starts like the other nodes but does not use run_node's spin: rclpy's own SIGINT and
SIGTERM handlers shut the context down before the node could publish the final zero, so
this node installs its own handlers, and on every way out (q, Ctrl-C, SIGINT, SIGTERM,
SIGHUP, an exception) it first publishes zero, then restores the terminal, then shuts down.
"""

from __future__ import annotations

import os
import select
import signal
import sys
import termios
import time
import tty

import rclpy
from geometry_msgs.msg import Twist
from khepera_common import ros_msgs as rm
from khepera_common.model import DEFAULT_MODEL
from khepera_common.node_main import shutdown_in_turn, wait_acked
from khepera_common.node_params import EXIT_BAD_PARAMETER, ParameterError, ParamSpec, declare_all, finite_range
from khepera_msgs.msg import WheelSpeeds
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Joy
from std_srvs.srv import Trigger

from . import teleop_core as core

OUTPUTS = ("wheel_cmd", "cmd_vel", "both")
STOP_ACK_TIMEOUT_S = 1.0  # how long the final zero may wait for its acknowledgements
STOP_REPEATS = 3  # the final zero is sent this many times (a lost one must not leave it driving)
MARK_WAIT_S = 10.0  # an episode key waits this long for the recorder's service (discovery)


def _name(v):
    return None if v and v.replace("_", "").replace("/", "").isalnum() else f"must be a plain name, got {v!r}"


TELEOP_PARAMS = [
    ParamSpec("robot_name", "khepera", "namespace of the robot's topics", _name, read_only=True),
    ParamSpec(
        "output",
        "wheel_cmd",
        f"what drives the robot: {', '.join(OUTPUTS)}",
        lambda v: None if v in OUTPUTS else f"must be one of {OUTPUTS}, got {v!r}",
        read_only=True,
    ),
    ParamSpec("rate_hz", 10.0, "publishing rate while driving (the control rate), Hz", finite_range(1.0, 100.0)),
    ParamSpec(
        "initial_release_s",
        0.7,
        "a key counts as released after this long without a press, before its auto-repeat has been seen, s",
        finite_range(0.05, 5.0),
    ),
    ParamSpec(
        "scale",
        1,
        "initial speed multiplier (1..6)",
        lambda v: None if v in core.SCALES else f"must be one of {core.SCALES}, got {v!r}",
    ),
    ParamSpec(
        "publish_idle",
        True,
        "keep publishing zero at rate_hz while no key is held (false: publish only "
        "while driving, then zero once on release; lets another controller drive meanwhile)",
    ),
    ParamSpec("keyboard", True, "read keys from the terminal on stdin", read_only=True),
    ParamSpec(
        "joy_topic",
        "joy",
        "sensor_msgs/Joy input (relative to the node's namespace); empty: none",
        lambda v: None,
        read_only=True,
    ),
    ParamSpec("joy_gain", core.JOY_GAIN, "joystick gain a (thesis: 8), speed units", finite_range(0.0, 20.0)),
    ParamSpec(
        "joy_timeout_s",
        0.5,
        "joystick command falls back to zero when no Joy message came for this long, s",
        finite_range(0.05, 10.0),
    ),
    ParamSpec(
        "recorder",
        "recorder",
        "node name of the recorder whose episode services the s/e/d keys call",
        _name,
        read_only=True,
    ),
]


class TeleopNode(Node):
    def __init__(self, out=None):
        super().__init__("teleop_keyboard")
        self.p = declare_all(self, TELEOP_PARAMS, self._on_params)
        self.out = out or sys.stdout
        name = self.p["robot_name"]
        self.state = core.TeleopState(scale_index=core.SCALES.index(self.p["scale"]))
        self.timing = core.TeleopTiming(initial_timeout_s=self.p["initial_release_s"])
        self.pub_teacher = self.create_publisher(WheelSpeeds, f"{name}/teacher_cmd", rm.COMMAND_QOS)
        self.pub_wheels = self.pub_twist = None
        if self.p["output"] in ("wheel_cmd", "both"):
            self.pub_wheels = self.create_publisher(WheelSpeeds, f"{name}/wheel_cmd", rm.COMMAND_QOS)
        if self.p["output"] in ("cmd_vel", "both"):
            self.pub_twist = self.create_publisher(Twist, f"{name}/cmd_vel", rm.COMMAND_QOS)
        self.joy_cmd, self.joy_time = None, None
        if self.p["joy_topic"]:
            self.create_subscription(Joy, self.p["joy_topic"], self._on_joy, rm.SENSOR_QOS)
        self.episode_clients = {
            e: self.create_client(Trigger, f"/{self.p['recorder']}/{e}_episode") for e in ("start", "stop", "discard")
        }
        self.pending_marks = []  # (kind, deadline): marks waiting for the recorder
        self.decoder = core.KeyDecoder()
        self.last_cmd = None
        self.quit = False
        self.timer = self.create_timer(1.0 / self.p["rate_hz"], self.tick)

    def _on_params(self, changes):
        self.p = dict(self.p, **changes)
        if "initial_release_s" in changes:
            self.timing = core.TeleopTiming(initial_timeout_s=self.p["initial_release_s"])
        if "rate_hz" in changes:
            self.timer.timer_period_ns = int(1e9 / self.p["rate_hz"])
        return None

    # ---- output
    def say(self, text: str):
        self.out.write(text.replace("\n", "\r\n") + "\r\n")  # raw mode: no output processing
        self.out.flush()

    def publish(self, left: int, right: int):
        now = self.get_clock().now().nanoseconds * 1e-9
        msg = rm.wheel_speeds_msg(now, f"{self.p['robot_name']}/base_link", left, right)
        self.pub_teacher.publish(msg)
        if self.pub_wheels is not None:
            self.pub_wheels.publish(msg)
        if self.pub_twist is not None:
            v, w = DEFAULT_MODEL.units_to_twist(left, right)
            tw = Twist()
            tw.linear.x, tw.angular.z = float(v), float(w)
            self.pub_twist.publish(tw)

    def current_command(self, t: float):
        cmd = core.command(self.state, t, self.timing)
        if cmd == (0, 0) and self.joy_cmd is not None:
            if t - self.joy_time <= self.p["joy_timeout_s"]:
                return self.joy_cmd
            self.joy_cmd = None
        return cmd

    def tick(self):
        t = time.monotonic()
        if self.pending_marks:
            self._send_marks()
        cmd = self.current_command(t)
        moving = cmd != (0, 0)
        if moving or self.p["publish_idle"] or self.last_cmd not in (None, (0, 0)):
            self.publish(*cmd)
        if cmd != self.last_cmd:
            self.say(core.status_line(self.state, cmd))
        self.last_cmd = cmd

    # ---- input
    def feed_keys(self, data: bytes, final: bool = True):
        t = time.monotonic()
        for key in self.decoder.feed(data, final):
            before = core.command(self.state, t, self.timing)
            core.press(self.state, key, t)
            for ev in self.state.events:
                self._event(ev)
            self.state.events.clear()
            if core.command(self.state, t, self.timing) != before:
                self.tick()  # react at once, not at the next timer tick

    def _on_joy(self, msg: Joy):
        try:
            self.joy_cmd = core.joystick_command(msg.axes, self.p["joy_gain"])
            self.joy_time = time.monotonic()
        except ValueError as exc:
            self.get_logger().warning(f"joystick message ignored: {exc}", throttle_duration_sec=1.0)

    def _event(self, ev: str):
        if ev == "help":
            self.say(core.HELP)
        elif ev == "quit":
            self.quit = True
        elif ev.startswith("episode_"):
            self.pending_marks.append((ev.split("_", 1)[1], time.monotonic() + MARK_WAIT_S))
            self._send_marks()

    def _send_marks(self):
        """Send the episode marks whose recorder service is there. A mark pressed before
        discovery has found the recorder (a few seconds after start on a busy machine)
        waits for it up to MARK_WAIT_S, in key order, instead of being lost; after that
        the teleop says there is no recorder."""
        now = time.monotonic()
        while self.pending_marks:
            kind, deadline = self.pending_marks[0]
            client = self.episode_clients[kind]
            if not client.service_is_ready():
                if now < deadline:
                    return  # tick() tries again
                self.say(f"episode {kind}: no recorder ({client.srv_name} is not available)")
            else:
                client.call_async(Trigger.Request()).add_done_callback(
                    lambda f, k=kind: self.say(
                        f"episode {k}: {f.result().message}" if f.result() else f"episode {k}: no reply"
                    )
                )
            self.pending_marks.pop(0)

    def stop_robot(self):
        for _ in range(STOP_REPEATS):
            self.publish(0, 0)
        self.last_cmd = (0, 0)
        # reliable publishers: wait (briefly) until every matched subscriber has the zero
        pubs = [p for p in (self.pub_teacher, self.pub_wheels, self.pub_twist) if p is not None]
        wait_acked(pubs, STOP_ACK_TIMEOUT_S)


class Terminal:
    """Raw mode on a tty for the lifetime of the `with` block; always restored."""

    def __init__(self, fd: int):
        self.fd = fd
        self.saved = None

    def __enter__(self):
        self.saved = termios.tcgetattr(self.fd)
        tty.setraw(self.fd, termios.TCSANOW)
        return self

    def restore(self):
        if self.saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self.saved)

    def __exit__(self, *exc):
        self.restore()


def _loop(node: TeleopNode, executor, fd):
    while not node.quit and rclpy.ok(context=node.context):
        executor.spin_once(timeout_sec=0.005)
        if fd is not None:
            ready, _, _ = select.select([fd], [], [], 0.005)
            if ready:
                data = os.read(fd, 1024)
                if not data:  # the terminal went away
                    node.quit = True
                    break
                more, _, _ = select.select([fd], [], [], 0)
                node.feed_keys(data, final=not more)


def main(args=None) -> int:
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum
        if node is not None:
            node.quit = True

    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, on_signal)
    term = None
    try:
        try:
            node = TeleopNode()
        except ParameterError as exc:
            print(f"teleop_keyboard: {exc}", file=sys.stderr)
            return EXIT_BAD_PARAMETER
        fd = None
        if node.p["keyboard"]:
            fd = sys.stdin.fileno()
            if not os.isatty(fd):
                print(
                    "teleop_keyboard: stdin is not a terminal (run it in a terminal, or set "
                    "-p keyboard:=false for joystick only)",
                    file=sys.stderr,
                )
                return EXIT_BAD_PARAMETER
            term = Terminal(fd).__enter__()
        node.say(core.HELP)
        executor = rclpy.executors.SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        try:
            _loop(node, executor, fd)
        finally:
            node.timer.cancel()  # no tick may send a held key's command after the zero
            node.stop_robot()  # zero first, on every way out (acknowledged)
        return 0
    finally:
        if term is not None:
            term.restore()
        shutdown_in_turn(node, bounded=False)


if __name__ == "__main__":
    sys.exit(main())
