"""`ros2 run khepera_sim serial_emulator`: a virtual Khepera II behind a pseudo-terminal.

Any serial program (the khepera_driver node, minicom, a thesis-era Java client) opens the
device link it announces and talks the Khepera II protocol to a robot simulated by the
reference Simulator, stepped in real time. See doc/serial_emulator.md.

Announces its device link in the log, on `~/device` (std_msgs/String, transient local)
and, if `path_file` is set, in that file. Every exchange goes to `~/exchange`
(std_msgs/String, one JSON object) and, if `event_log` is set, to that file as JSON lines.
`~/set_connected` (std_srvs/SetBool) pulls the cable (false) and plugs it back (true).
Fault rates are parameters and can be changed while it runs.
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import SetBool

from khepera_protocol.protocol import BAUDS

from .emulator import EmulatedKhepera, FaultConfig, SerialEmulator
from khepera_common.model import DEFAULT_NOISE, NoiseModel
from khepera_common.node_main import run_node
from khepera_common.node_params import ParameterError, ParamSpec, declare_all, finite_range, int_range
from .simulator import Simulator
from khepera_common.world import load_world

LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
EVENT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def _pose(v):
    if len(v) not in (0, 3) or not all(math.isfinite(x) for x in v):
        return f"must be [] (the world's start) or [x_m, y_m, theta_rad], got {list(v)!r}"
    return None


def one_of(*options):
    def check(v):
        return None if v in options else f"must be one of {', '.join(repr(o) for o in options)}, got {v!r}"

    return check


def _any(v):
    return None


def _non_empty(v):
    return None if v else "must not be empty"


PTY_PREFIX = "/dev/pts/"  # what os.openpty()'s slave is called on Linux: the links this emulator makes


def link_path_problem(path: str) -> str | None:
    """Why `path` can't be the device link, or None. The emulator replaces the path with a
    symlink and removes it on exit, so anything there that is not one of its own old links
    (a symlink to a pty) would be destroyed: refuse it. A missing folder is created; one that
    can't be is refused."""
    path = os.path.abspath(path)
    folder = os.path.dirname(path)
    if not os.path.isdir(folder):
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as exc:
            return f"folder {folder} does not exist and can't be created ({exc.strerror or exc})"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"folder {folder} is not writable"
    if os.path.islink(path):
        target = os.readlink(path)
        if not target.startswith(PTY_PREFIX):
            return f"{path} exists and is a link to {target}, not an emulator device link: refusing to replace it"
        return None
    if os.path.lexists(path):
        kind = "a directory" if os.path.isdir(path) else "a file"
        return f"{path} exists and is {kind}, not an emulator device link: refusing to replace it"
    return None


RATE = finite_range(0.0, 1.0)
FAULT_PARAMS = ("drop_rate", "corrupt_rate", "garbage_rate", "wrong_echo_rate", "error_rate", "delay_rate", "delay_s")

PARAMS = ("drop_rate", "corrupt_rate", "garbage_rate", "wrong_echo_rate", "error_rate", "delay_rate", "delay_s")

PARAMS = [
    ParamSpec("world", "arena", "bundled world name or path to a world YAML", _non_empty, read_only=True),
    ParamSpec("seed", 0, "simulator seed (noise)", int_range(0, 2**31 - 1), read_only=True),
    ParamSpec(
        "start_pose",
        [],
        "[] for the world's start, or [x m, y m, theta rad]",
        _pose,
        read_only=True,
        empty_type=Parameter.Type.DOUBLE_ARRAY,
    ),
    ParamSpec("noise", True, "sensor and wheel noise of the simulator (false: exact, for tests)", read_only=True),
    ParamSpec("ir_floor", 100.0, "IR reading with nothing in range", finite_range(10.0, 200.0), read_only=True),
    ParamSpec(
        "control_period_s",
        0.1,
        "the robot's simulated time step, stepped in real time, s",
        finite_range(0.0, 10.0, lo_open=True),
        read_only=True,
    ),
    ParamSpec(
        "link_path", "", "device link to create ('' = <tmp>/khepera_emulator_<pid>/ttyKH0)", _any, read_only=True
    ),
    ParamSpec(
        "path_file", "", "file to write the device link path into once it exists ('' = none)", _any, read_only=True
    ),
    ParamSpec("event_log", "", "append every exchange and event here as JSON lines ('' = none)", _any, read_only=True),
    ParamSpec("baud", 9600, "the robot's baud rate (pacing and line-settings check)", one_of(*BAUDS), read_only=True),
    ParamSpec("data_bits", 8, "data bits", one_of(5, 6, 7, 8), read_only=True),
    ParamSpec("parity", "N", "parity N/E/O", one_of("N", "E", "O"), read_only=True),
    ParamSpec("stop_bits", 2, "stop bits", one_of(1, 2), read_only=True),
    ParamSpec("pace", True, "hold to the byte rate of `baud` (false: as fast as the pty goes)", read_only=True),
    ParamSpec(
        "check_line_settings",
        True,
        "answer garbage when the client's baud/bits/parity/stop bits differ",
        read_only=True,
    ),
    ParamSpec("reply_latency_s", 0.0, "robot processing time before each reply, s", finite_range(0.0, 1.0)),
    ParamSpec("bios_version", "5.02", "B reply, first field", _non_empty, read_only=True),
    ParamSpec("protocol_version", "5.01", "B reply, second field", _non_empty, read_only=True),
    ParamSpec("drop_rate", 0.0, "probability that a reply is not sent", RATE),
    ParamSpec("corrupt_rate", 0.0, "probability that a reply is replaced by random bytes", RATE),
    ParamSpec("garbage_rate", 0.0, "probability of a line of random bytes before a reply", RATE),
    ParamSpec("wrong_echo_rate", 0.0, "probability that a reply starts with the wrong letter", RATE),
    ParamSpec("error_rate", 0.0, "probability that an error line replaces a reply", RATE),
    ParamSpec("delay_rate", 0.0, "probability that a reply comes delay_s late", RATE),
    ParamSpec("delay_s", 0.5, "extra delay of a late reply, s", finite_range(0.0, 60.0)),
    ParamSpec("fault_seed", 0, "seed of the fault draws", int_range(0, 2**31 - 1), read_only=True),
    ParamSpec(
        "disconnect_every_s",
        0.0,
        "pull the cable every this many seconds (0 = never)",
        finite_range(0.0, 3600.0),
        read_only=True,
    ),
    ParamSpec(
        "disconnect_for_s",
        1.0,
        "how long the cable stays out, s",
        finite_range(0.0, 3600.0, lo_open=True),
        read_only=True,
    ),
]


class SerialEmulatorNode(Node):
    def __init__(self):
        super().__init__("serial_emulator")
        v = self.values = declare_all(self, PARAMS, self._apply)
        try:
            world = load_world(v["world"])
            noise = NoiseModel(
                DEFAULT_NOISE.ir_sd if v["noise"] else 0.0,
                DEFAULT_NOISE.wheel_sd_units if v["noise"] else 0.0,
                v["ir_floor"],
            )
            sim = Simulator(
                world,
                poses=[v["start_pose"]] if v["start_pose"] else None,
                seed=v["seed"],
                noise=noise,
                speed_limit_units=127,
                control_period_s=v["control_period_s"],
            )
            faults = FaultConfig(**{k: v[k] for k in FAULT_PARAMS})
        except ValueError as e:  # WorldError is a ValueError
            raise ParameterError(str(e)) from None
        if v["link_path"]:
            problem = link_path_problem(v["link_path"])
            if problem:
                raise ParameterError(f"parameter 'link_path': {problem}")
        link = v["link_path"] or os.path.join(tempfile.gettempdir(), f"khepera_emulator_{os.getpid()}", "ttyKH0")
        self.pub_device = self.create_publisher(String, "~/device", LATCHED_QOS)
        self.pub_exchange = self.create_publisher(String, "~/exchange", EVENT_QOS)
        robot = EmulatedKhepera(
            sim, seed=v["seed"], bios_version=v["bios_version"], protocol_version=v["protocol_version"]
        )
        self.emulator = SerialEmulator(
            robot,
            link,
            v["baud"],
            v["data_bits"],
            v["parity"],
            v["stop_bits"],
            pace=v["pace"],
            check_line_settings=v["check_line_settings"],
            faults=faults,
            fault_seed=v["fault_seed"],
            reply_latency_s=v["reply_latency_s"],
            event_log=v["event_log"] or None,
            on_exchange=self._on_exchange,
            on_event=self._on_event,
        )
        if v["disconnect_every_s"] > 0:
            self.emulator.schedule = (v["disconnect_every_s"], v["disconnect_for_s"])
        self.create_service(SetBool, "~/set_connected", self._on_set_connected)
        self.emulator.start()
        self._announce()

    def _announce(self):
        link, dev = self.emulator.link_path, self.emulator.device
        b, d, p, s = self.emulator.expected
        self.get_logger().info(
            f"virtual Khepera II on {link} (-> {dev}), {b} {d}{p}{s}"
            f"{'' if self.values['pace'] else ', unpaced'}; world '{self.values['world']}'"
        )
        self.pub_device.publish(String(data=link))
        if self.values["path_file"]:
            tmp = self.values["path_file"] + ".tmp"
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(link + "\n")
            os.replace(tmp, self.values["path_file"])

    def _apply(self, changes) -> str | None:
        """On-set callback after each value's own check; an error text refuses the change."""
        merged = dict(self.values, **changes)
        try:
            faults = FaultConfig(**{k: merged[k] for k in FAULT_PARAMS})
        except ValueError as e:
            return str(e)
        if not hasattr(self, "emulator"):
            return None
        self.values = merged
        self.emulator.set_faults(faults)
        self.emulator.reply_latency_s = merged["reply_latency_s"]
        if any(k in changes for k in FAULT_PARAMS):
            active = {k: merged[k] for k in FAULT_PARAMS if k != "delay_s" and merged[k] > 0}
            self.get_logger().info(f"faults now: {active or 'none'}")
        return None

    def _on_exchange(self, entry):
        if self.context.ok():
            self.pub_exchange.publish(String(data=json.dumps(entry)))

    def _on_event(self, entry):
        what = entry.get("event")
        if what == "line settings mismatch":
            self.get_logger().warning(
                f"client set the line to {entry['client']}, the robot speaks {entry['robot']}: "
                f"it will only hear garbage"
            )
        elif what == "disconnected":
            self.get_logger().warning(f"cable pulled: {entry['link']} removed")
        elif (
            what == "connected"
            and getattr(self, "emulator", None) is not None
            and self.emulator.counters["disconnects"]
        ):
            self.get_logger().info(f"cable plugged back: {entry['link']} -> {entry['device']}")

    def _on_set_connected(self, request, response):
        if request.data:
            response.message = f"connected: {self.emulator.link_path} -> {self.emulator.connect()}"
        else:
            self.emulator.disconnect()
            response.message = f"disconnected: {self.emulator.link_path} removed"
        response.success = True
        return response

    def close(self):
        self.emulator.stop()


def main(args=None):
    return run_node(SerialEmulatorNode, "[serial_emulator] error", args, on_exit=lambda node: node.close())


if __name__ == "__main__":
    sys.exit(main())
