"""`ros2 run khepera_driver driver`: a Khepera II on a serial port, as a drop-in for the sim node.

Same topics, types, units and shared parameters as `khepera_sim sim` (see README):
publishes R/proximity, R/odom (from the encoders), R/wheel_speeds (what the robot
acknowledged) and /diagnostics; subscribes R/wheel_cmd and R/cmd_vel. The serial work
runs in one poll thread (DriverCore.cycle() each control period); ROS callbacks only
store the latest command. On shutdown (SIGINT, SIGTERM) the robot is told D,0,0.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist
from khepera_msgs.msg import HeadingChange, Proximity, WheelSpeeds
from nav_msgs.msg import Odometry
from rclpy.node import Node
from std_msgs.msg import UInt16MultiArray

from khepera_common import ros_msgs as rm
from khepera_common.ir_sensor import distance_from_reading
from khepera_common.kinematics import scale_to_limit
from khepera_common.model import DEFAULT_MODEL
from khepera_common.node_main import log_event, run_node
from khepera_common.node_params import ParameterError, ParamSpec, declare_all, finite_range, int_range

from .driver_core import DriverConfig, DriverCore, LinkState
from .transport import BAUDS, SerialTransport

DIAGNOSTICS_QOS = rm.STATE_QOS

CORE_PARAMS = {  # node parameter -> DriverConfig field
    "control_period_s": "control_period_s",
    "speed_limit": "speed_limit",
    "command_timeout_s": "command_timeout_s",
    "retries": "retries",
    "reply_timeout_s": "reply_timeout_s",
    "poll_encoders": "poll_encoders",
    "poll_ambient": "poll_ambient",
    "link_lost_after": "link_lost_after",
    "reconnect_backoff_min_s": "backoff_min_s",
    "reconnect_backoff_max_s": "backoff_max_s",
    "pulse_m": "pulse_m",
    "wheel_base_m": "wheel_base_m",
    "command_refresh_s": "command_refresh_s",
}


def one_of(*options):
    def check(v):
        return None if v in options else f"must be one of {', '.join(repr(o) for o in options)}, got {v!r}"

    return check


def _one_robot(v):
    if len(v) != 1:
        return f"must name exactly one robot (the driver serves one serial robot), e.g. ['khepera'], got {list(v)!r}"
    n = v[0]
    if not n or not n.replace("_", "").isalnum() or n[0].isdigit():
        return f"must be a name of letters, digits and _ (not starting with a digit), got {n!r}"
    return None


def _non_empty(v):
    return None if v else "must not be empty (e.g. /dev/ttyUSB0)"


PARAMS = [
    # shared with the sim node: same names, meanings, defaults, checks
    ParamSpec(
        "robot_names",
        ["khepera"],
        "robot name (topic prefix R/...); the driver serves exactly one",
        _one_robot,
        read_only=True,
    ),
    ParamSpec(
        "control_period_s",
        0.1,
        "poll period: one D (if changed), N, H (, O) round per period, s",
        finite_range(0.001, 1.0),
        read_only=True,
    ),
    ParamSpec(
        "speed_limit",
        20.0,
        "wheel commands are clamped to +-this, speed units (robot max 127)",
        finite_range(0.0, 127.0, lo_open=True),
    ),
    ParamSpec(
        "command_timeout_s",
        1.0,
        "watchdog: stop the motors when no command came for this long, s; 0 = never",
        finite_range(0.0, 3600.0),
    ),
    ParamSpec(
        "ir_floor", 100.0, "IR reading with no obstacle in range, for the calibrated range_m", finite_range(10.0, 200.0)
    ),
    ParamSpec("global_cmd_vel", True, "also take Twist commands on /cmd_vel (stock teleop)", read_only=True),
    ParamSpec("publish_tf", True, "publish /tf: R/odom -> R/base_link from the encoders", read_only=True),
    ParamSpec("publish_markers", True, "publish R/ir_markers (the IR readings as segments)", read_only=True),
    # serial line (fixed while running)
    ParamSpec("port", "/dev/ttyUSB0", "serial device of the robot", _non_empty, read_only=True),
    ParamSpec("baud", 9600, "baud rate: the robot's start mode (9600 ... 115200)", one_of(*BAUDS), read_only=True),
    ParamSpec("data_bits", 8, "data bits", one_of(5, 6, 7, 8), read_only=True),
    ParamSpec("parity", "N", "parity N/E/O/M/S", one_of("N", "E", "O", "M", "S"), read_only=True),
    ParamSpec("stop_bits", 2, "stop bits (K-Team: 2; many drivers use 1)", one_of(1, 2), read_only=True),
    # protocol robustness
    ParamSpec("reply_timeout_s", 0.2, "time to wait for each reply, s", finite_range(0.0, 10.0, lo_open=True)),
    ParamSpec("retries", 3, "resends of a command whose reply is missing or invalid", int_range(0, 20)),
    ParamSpec(
        "command_refresh_s",
        1.0,
        "resend unchanged speeds this often, s (a reset robot forgets them); 0 = only on change",
        finite_range(0.0, 3600.0),
    ),
    ParamSpec(
        "link_lost_after", 3, "failed poll cycles in a row before the port is closed and reopened", int_range(1, 1000)
    ),
    ParamSpec(
        "reconnect_backoff_min_s",
        0.2,
        "first reconnection delay, s (doubles per failed attempt)",
        finite_range(0.0, 60.0, lo_open=True),
    ),
    ParamSpec("reconnect_backoff_max_s", 5.0, "longest reconnection delay, s", finite_range(0.0, 600.0, lo_open=True)),
    # what to poll and publish
    ParamSpec("poll_encoders", True, "read the encoders (H) each period and publish R/odom"),
    ParamSpec("poll_ambient", False, "read ambient light (O) each period, published on R/ambient_light"),
    ParamSpec(
        "publish_heading_change",
        False,
        "publish R/heading_change from the encoders (blind to slip; the camera tracker is the thesis' sensor)",
    ),
    ParamSpec(
        "pulse_m",
        DEFAULT_MODEL.pulse_m,
        "encoder pulse, m (sources: 0.08-0.083 mm)",
        finite_range(0.0, 0.01, lo_open=True),
    ),
    ParamSpec(
        "wheel_base_m",
        DEFAULT_MODEL.wheel_base_m,
        "distance between the wheels, m (odometry, cmd_vel)",
        finite_range(0.0, 1.0, lo_open=True),
    ),
    ParamSpec(
        "diagnostics_period_s",
        1.0,
        "period of /diagnostics (also sent at once on a state change), s",
        finite_range(0.0, 60.0, lo_open=True),
    ),
]


class KheperaDriverNode(Node):
    def __init__(self):
        super().__init__("khepera_driver")
        self.values = v = declare_all(self, PARAMS, self._apply)
        self.robot = v["robot_names"][0]
        self.config = self._config_from(v)
        self.model = dataclasses.replace(DEFAULT_MODEL, wheel_base_m=v["wheel_base_m"], pulse_m=v["pulse_m"])
        transport = SerialTransport(v["port"], v["baud"], v["data_bits"], v["parity"], v["stop_bits"])
        self.core = DriverCore(self.config, transport)

        r = self.robot
        self.odom_frame, self.frame = rm.robot_frames(r)
        self.pub_tf = self.pub_ir_marker = None
        if v["publish_tf"]:
            from tf2_msgs.msg import TFMessage

            self.pub_tf = self.create_publisher(TFMessage, "/tf", rm.TF_QOS)
            self.tf = rm.TfChain([(self.odom_frame, self.frame)])
        if v["publish_markers"]:
            from visualization_msgs.msg import Marker

            self.pub_ir_marker = self.create_publisher(Marker, f"{r}/ir_markers", rm.STATE_QOS)
            self.ir_marker = rm.IrMarker(self.frame, self.model)
        self.pub_prox = self.create_publisher(Proximity, f"{r}/proximity", rm.SENSOR_QOS)
        self.pub_odom = self.create_publisher(Odometry, f"{r}/odom", rm.STATE_QOS)
        self.pub_speeds = self.create_publisher(WheelSpeeds, f"{r}/wheel_speeds", rm.STATE_QOS)
        self.pub_heading = (
            self.create_publisher(HeadingChange, f"{r}/heading_change", rm.STATE_QOS)
            if v["publish_heading_change"]
            else None
        )
        self.pub_ambient = self.create_publisher(UInt16MultiArray, f"{r}/ambient_light", rm.SENSOR_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self.create_subscription(WheelSpeeds, f"{r}/wheel_cmd", self._on_wheel_cmd, rm.COMMAND_QOS)
        self.create_subscription(Twist, f"{r}/cmd_vel", self._on_cmd_vel, rm.COMMAND_QOS)
        if v["global_cmd_vel"] and self.resolve_topic_name(f"{r}/cmd_vel") != "/cmd_vel":
            # stock teleop tools publish /cmd_vel; the one robot takes it without a remap
            self.create_subscription(Twist, "/cmd_vel", lambda m: self._on_cmd_vel(m, "/cmd_vel"), rm.COMMAND_QOS)
        self._diag_timer = self.create_timer(v["diagnostics_period_s"], self._publish_diagnostics)

        self._last_state = None
        self._last_yaw = None
        self._rejected_logged = {}
        self._stop = threading.Event()
        self._overruns = 0
        self._thread = threading.Thread(target=self._poll_loop, name="khepera-poll", daemon=True)
        self.get_logger().info(
            f"Khepera II driver for '{r}' on {transport.describe()}, polling every "
            f"{self.config.control_period_s:g} s, speed limit +-{self.config.speed_limit:g}, "
            f"watchdog {self.config.command_timeout_s:g} s"
        )
        self._thread.start()

    # --- parameters ---------------------------------------------------------------------
    @staticmethod
    def _config_from(values) -> DriverConfig:
        try:
            return DriverConfig(**{field: values[name] for name, field in CORE_PARAMS.items()})
        except ValueError as e:
            raise ParameterError(str(e)) from None

    def _apply(self, changes: dict) -> str | None:
        """On-set callback (after each value's own check): cross-checks, then apply. Error text refuses."""
        merged = dict(self.values, **changes)
        try:
            config = DriverConfig(**{field: merged[name] for name, field in CORE_PARAMS.items()})
        except ValueError as e:
            return str(e)
        self.values = merged
        self.config = config
        self.model = dataclasses.replace(DEFAULT_MODEL, wheel_base_m=merged["wheel_base_m"], pulse_m=merged["pulse_m"])
        self.core.set_config(config)
        if "diagnostics_period_s" in changes:
            self._diag_timer.cancel()
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(merged["diagnostics_period_s"], self._publish_diagnostics)
        return None

    # --- commands -----------------------------------------------------------------------
    def _command(self, left, right, source):
        try:
            self.core.set_command(left, right)
        except ValueError as e:
            now = time.monotonic()
            key = source.split(" ")[0]
            if now - self._rejected_logged.get(key, -math.inf) > 1.0:  # a line a second per topic
                self._rejected_logged[key] = now
                self.get_logger().warning(f"{source} ignored: {e} (the robot keeps its last valid command)")

    def _on_wheel_cmd(self, msg: WheelSpeeds):
        self._command(msg.left, msg.right, "wheel_cmd")

    def _on_cmd_vel(self, msg: Twist, source="cmd_vel"):
        v, w = msg.linear.x, msg.angular.z
        if not (math.isfinite(v) and math.isfinite(w)):
            self._command(math.nan, math.nan, f"{source} (linear.x={v}, angular.z={w})")
            return
        # Beyond the limit both wheels shrink by one factor, keeping the curvature (README).
        left, right, _ = scale_to_limit(*self.model.twist_to_units(v, w), self.config.speed_limit)
        self._command(left, right, source)

    # --- poll thread ----------------------------------------------------------------------
    def _poll_loop(self):
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                result = self.core.cycle()
            except Exception as e:  # noqa: BLE001  a bug must not leave the robot driving unwatched
                self.get_logger().error(f"poll cycle failed: {type(e).__name__}: {e}; stopping the motors")
                self.core.emergency_stop()
                result = None
            if result is not None:
                if not self.context.ok():
                    return  # shutting down: close() sends the stop
                try:
                    self._publish(result)
                except Exception as e:  # noqa: BLE001  the poll thread is the watchdog: it must live on
                    if not self.context.ok():
                        return
                    self.get_logger().error(f"publishing failed: {type(e).__name__}: {e}")
            period = self.config.control_period_s
            next_t += period
            now = time.monotonic()
            if next_t < now:
                self._overruns += 1
                next_t = now
            self._stop.wait(next_t - now)

    def _publish(self, result):
        for level, text in result.events:
            log_event(self, level, text)
        t = self.get_clock().now().nanoseconds * 1e-9
        if result.proximity is not None:
            ranges = distance_from_reading(result.proximity, self.values["ir_floor"], self.model)
            self.pub_prox.publish(rm.proximity_msg(t, self.frame, result.proximity, ranges))
            if self.pub_ir_marker is not None:
                self.pub_ir_marker.publish(self.ir_marker.update(t, ranges))
        if result.ambient is not None:
            self.pub_ambient.publish(UInt16MultiArray(data=[int(x) for x in result.ambient]))
        if result.odometry is not None and result.encoders is not None:
            odom = result.odometry
            self.pub_odom.publish(rm.odometry_msg(t, self.odom_frame, self.frame, odom.pose, *odom.twist))
            if self.pub_tf is not None:
                self.pub_tf.publish(self.tf.update(t, [odom.pose]))
            if self.pub_heading is not None:
                yaw = odom.pose[2]
                if self._last_yaw is not None:
                    self.pub_heading.publish(
                        rm.heading_change_msg(
                            t, self.frame, yaw - self._last_yaw[0], result.odometry_time_s - self._last_yaw[1]
                        )
                    )
                self._last_yaw = (yaw, result.odometry_time_s)
        if result.executed is not None and result.state is not LinkState.DISCONNECTED:
            self.pub_speeds.publish(rm.wheel_speeds_msg(t, self.frame, *result.executed))
        if result.state is LinkState.DISCONNECTED:
            self._last_yaw = None
        if result.state != self._last_state:
            self._last_state = result.state
            self._publish_diagnostics()

    def _publish_diagnostics(self):
        level, message, values = self.core.diagnostics()
        values["poll_overruns"] = self._overruns
        status = DiagnosticStatus(
            level=bytes([level]),
            name=f"khepera_driver: {self.robot}",
            message=message,
            hardware_id=self.values["port"],
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
        )
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    # --- shutdown ---------------------------------------------------------------------------
    def close(self) -> bool:
        """Stop polling, tell the robot D,0,0, close the port. True if the robot acknowledged."""
        self._stop.set()
        self._thread.join(5.0)
        return self.core.shutdown()


def _close(node: KheperaDriverNode):
    acknowledged = node.close()
    if node.core.counters["connects"] == 0:
        text = "the robot never answered, nothing to stop"
    else:
        text = f"D,0,0 {'acknowledged by the robot' if acknowledged else 'not acknowledged'}"
    print(f"[khepera_driver] shutdown: {text}", file=sys.stderr, flush=True)


TOPICS = [  # for --help; R = the name in robot_names
    "pub R/proximity       khepera_msgs/Proximity     N reply: raw 0..1023, calibrated range m",
    "pub R/odom            nav_msgs/Odometry          from the encoders, frame R/odom -> R/base_link",
    "pub R/wheel_speeds    khepera_msgs/WheelSpeeds   speeds the robot acknowledged, speed units",
    "pub R/heading_change  khepera_msgs/HeadingChange with publish_heading_change (encoders)",
    "pub R/ambient_light   std_msgs/UInt16MultiArray  with poll_ambient",
    "pub /tf               tf2_msgs/TFMessage         R/odom -> R/base_link (publish_tf)",
    "pub R/ir_markers      visualization_msgs/Marker  IR readings as segments in R/base_link (publish_markers)",
    "pub /diagnostics      diagnostic_msgs/DiagnosticArray  link state and counters",
    "sub R/wheel_cmd       khepera_msgs/WheelSpeeds   wheel command, speed units",
    "sub R/cmd_vel, /cmd_vel geometry_msgs/Twist      m/s, rad/s (/cmd_vel with global_cmd_vel)",
]


def main(args=None):
    return run_node(KheperaDriverNode, "[khepera_driver] error", args, on_exit=_close, topics=TOPICS)


if __name__ == "__main__":
    sys.exit(main())
