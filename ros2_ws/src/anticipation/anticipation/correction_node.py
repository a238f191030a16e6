"""`ros2 run anticipation correction`: the correction module (thesis §3.2.2, Algorithm 3.1).

Per control step it joins the controller's desired command (<robot>/wheel_cmd_desired),
the observed heading change (<robot>/heading_change: the sim's compass or the camera
tracker) and the anticipation module's prediction (<robot>/heading_change_predicted),
updates alpha_left / alpha_right (speed units) and sends the corrected command desired +
alpha to the robot on <robot>/wheel_cmd; it publishes one khepera_msgs/
AnticipationState per step on <robot>/anticipation_state.

mode: thesis (default) is Algorithm 3.1 as printed, alpha in [0, 1] that only grows
(anticipation/correction.py: the rule, its sign convention and every choice where the
thesis is silent); robust is the mode beside it (anticipation/robust_correction.py):
a two-sided loss estimate within +-alpha_range units that follows wear (gain_min), the
heading lost meanwhile steered back (heading_gain), and commands scaled to the speed
limit so that their curvature holds (by default 20 + alpha_range: a wheel at the
controllers' +-20 can still be raised by the loss it suffers). a_s and sigma are Algorithm 3.1's only.

`sync` joins the inputs of a step: stamp (the sim: equal stamps; a step missing an input
after sync_timeout_s, or when the next command comes, goes out with alpha unchanged) or
latest (the real robot: the newest observation and prediction).

Examples (a_s = 0.2, Fig. 3.10; the robust mode):
  ros2 run anticipation correction --ros-args -p a_s:=0.2
  ros2 run anticipation correction --ros-args -p mode:=robust
"""

from __future__ import annotations

import math
import sys
import time

from khepera_common import ros_msgs as rm
from khepera_common.model import DEFAULT_MODEL
from khepera_common.node_main import run_node
from khepera_common.node_params import ParameterError, ParamSpec, declare_all, finite_range
from khepera_msgs.msg import AnticipationState, HeadingChange, WheelSpeeds
from rclpy.node import Node

from .correction import (
    ALPHA_MAX,
    ALPHA_MIN,
    EPSILON_RAD,
    SIGMAS,
    SPEED_LIMIT_UNITS,
    CorrectionParams,
    CorrectionState,
    correction_step,
    unit_heading_rad,
)
from .robust_correction import ALPHA_RANGE_UNITS, GAIN_MIN, HEADING_GAIN, RobustParams, from_alphas, robust_step
from .node_common import control_period, name_check, ns_stamp, profile_check, stamp_ns
from .sync import SYNC_MODES, StepJoiner

MODES = ("thesis", "robust")

CORRECTION_PARAMS = [
    ParamSpec("robot_name", "khepera", "namespace of the robot's topics", name_check, read_only=True),
    ParamSpec(
        "mode",
        "thesis",
        f"correction rule: {', '.join(MODES)} (thesis: Algorithm 3.1 as printed; robust: "
        "two-sided, ranged, wear-following, saturation-aware)",
        lambda v: None if v in MODES else f"must be one of {MODES}, got {v!r}",
        read_only=True,
    ),
    ParamSpec("a_s", 1.0, "adaptation step size a_s (thesis: 0.2 slow, 1 fast)", finite_range(0, 10)),
    ParamSpec("epsilon", EPSILON_RAD, "error threshold eps, rad per step (thesis 1e-4)", finite_range(0, 1)),
    ParamSpec(
        "sigma",
        "unit",
        f"sigma of Algorithm 3.1: {', '.join(SIGMAS)} (unit: error in speed units, capped at 1)",
        lambda v: None if v in SIGMAS else f"must be one of {SIGMAS}, got {v!r}",
    ),
    ParamSpec(
        "unit_heading_rad",
        0.0,
        "heading change per step of one speed unit of wheel difference, rad; "
        "0 = from the robot model and the control period",
        finite_range(0, 1),
    ),
    ParamSpec(
        "profile",
        "khepera_ii",
        "calibration profile (khepera_common.profiles): gives the control period",
        profile_check,
        read_only=True,
    ),
    ParamSpec("control_period_s", 0.0, "control period, s; 0 = the profile's", finite_range(0, 1), read_only=True),
    ParamSpec(
        "speed_limit",
        0.0,
        "corrected commands stay within +-this, speed units; 0 = the mode's: thesis "
        "20 (the controllers' range, §3.3.4), robust 20 + alpha_range (the robot's motors take +-127; the "
        "sim's speed_limit must allow it)",
        finite_range(0, 127),
    ),
    ParamSpec(
        "alpha_range",
        ALPHA_RANGE_UNITS,
        "robust mode: alpha_left, alpha_right in [0, this], speed units (at most speed_limit)",
        finite_range(0, 127),
    ),
    ParamSpec(
        "gain_min",
        GAIN_MIN,
        "robust mode: smallest gain of the loss estimate (forgetting floor: how fast it follows wear)",
        finite_range(0, 1, lo_open=True),
    ),
    ParamSpec(
        "heading_gain",
        HEADING_GAIN,
        "robust mode: fraction of the heading drifted from the commanded path steered back per step",
        finite_range(0, 1),
    ),
    ParamSpec(
        "alpha_left",
        0.0,
        "initial alpha_left, speed units (thesis: 0)",
        finite_range(ALPHA_MIN, ALPHA_MAX),
        read_only=True,
    ),
    ParamSpec(
        "alpha_right",
        0.0,
        "initial alpha_right, speed units (thesis: 0)",
        finite_range(ALPHA_MIN, ALPHA_MAX),
        read_only=True,
    ),
    ParamSpec(
        "sync",
        "stamp",
        f"how a step's inputs are joined: {', '.join(SYNC_MODES)}",
        lambda v: None if v in SYNC_MODES else f"must be one of {SYNC_MODES}, got {v!r}",
        read_only=True,
    ),
    ParamSpec(
        "sync_timeout_s",
        0.05,
        "stamp sync: wall time a desired command waits for its observation and prediction, s",
        finite_range(0.001, 10),
        read_only=True,
    ),
]


class CorrectionNode(Node):
    def __init__(self):
        super().__init__("correction")
        self.p = declare_all(self, CORRECTION_PARAMS, self._on_params)
        self.period_s = control_period(self.p)
        self.params = self._params(self.p)
        robust = self.p["mode"] == "robust"
        self._step = robust_step if robust else correction_step
        self.state = (from_alphas if robust else CorrectionState)(self.p["alpha_left"], self.p["alpha_right"])
        self.joiner = StepJoiner(self.p["sync"], tolerance_ns=int(0.25 * self.period_s * 1e9))
        name = self.p["robot_name"]
        self.pub_cmd = self.create_publisher(WheelSpeeds, f"{name}/wheel_cmd", rm.COMMAND_QOS)
        self.pub_state = self.create_publisher(AnticipationState, f"{name}/anticipation_state", rm.STATE_QOS)
        self.create_subscription(WheelSpeeds, f"{name}/wheel_cmd_desired", self._on_desired, rm.STATE_QOS)
        self.create_subscription(HeadingChange, f"{name}/heading_change", self._on_observed, rm.STATE_QOS)
        self.create_subscription(HeadingChange, f"{name}/heading_change_predicted", self._on_predicted, rm.STATE_QOS)
        self._frame = f"{name}/base_link"
        # A one-shot wake-up for a step still waiting for an input (not a polling timer:
        # every timer tick would cost the executor a wake-up on the control path).
        self._timer = self.create_timer(self.p["sync_timeout_s"], self._on_timer)
        self._timer.cancel()
        q = self.params
        rule = (
            f"robust alpha_range={q.alpha_range:g} gain_min={q.gain_min:g} heading_gain={q.heading_gain:g}"
            if robust
            else f"a_s={q.a_s:g} sigma={q.sigma}"
        )
        self.get_logger().info(
            f"correction {rule} eps={q.epsilon:g} limit=+-{q.speed_limit:g} "
            f"(1 unit = {q.unit_heading:.4g} rad/step): "
            f"{name}/wheel_cmd_desired -> {name}/wheel_cmd"
        )

    def _params(self, p):
        g = p["unit_heading_rad"] or unit_heading_rad(DEFAULT_MODEL, self.period_s)
        if p["mode"] == "robust":
            limit = p["speed_limit"] or SPEED_LIMIT_UNITS + p["alpha_range"]
            return RobustParams(
                epsilon=float(p["epsilon"]),
                unit_heading=float(g),
                speed_limit=float(limit),
                alpha_range=float(p["alpha_range"]),
                gain_min=float(p["gain_min"]),
                heading_gain=float(p["heading_gain"]),
            )
        return CorrectionParams(
            a_s=float(p["a_s"]),
            epsilon=float(p["epsilon"]),
            sigma=p["sigma"],
            unit_heading=float(g),
            speed_limit=float(p["speed_limit"] or SPEED_LIMIT_UNITS),
        )

    def _on_params(self, changes):
        merged = dict(self.p, **changes)
        if hasattr(self, "period_s"):
            try:
                self.params = self._params(merged)
            except ValueError as exc:
                return str(exc)
        self.p = merged
        return None

    # --- inputs -----------------------------------------------------------------
    def _on_desired(self, msg: WheelSpeeds):
        self._run(self.joiner.add("desired", stamp_ns(msg.header), (msg.left, msg.right), time.monotonic()))
        if self.joiner.waiting and self._timer.is_canceled():
            self._timer.reset()

    def _on_observed(self, msg: HeadingChange):
        self._run(self.joiner.add("observed", stamp_ns(msg.header), msg.delta_rad, time.monotonic()))

    def _on_predicted(self, msg: HeadingChange):
        self._run(self.joiner.add("predicted", stamp_ns(msg.header), msg.delta_rad, time.monotonic()))

    def _on_timer(self):
        self._run(self.joiner.due(time.monotonic(), self.p["sync_timeout_s"]))
        if not self.joiner.waiting:
            self._timer.cancel()

    # --- one step ---------------------------------------------------------------
    def _run(self, steps):
        for step in steps:
            self.state, (left, right) = self._step(self.state, step.desired, step.observed, step.predicted, self.params)
            stamp = ns_stamp(step.stamp_ns)
            cmd = WheelSpeeds(left=float(left), right=float(right))
            cmd.header.stamp, cmd.header.frame_id = stamp, self._frame
            self.pub_cmd.publish(cmd)
            s = AnticipationState()
            s.header.stamp, s.header.frame_id = stamp, self._frame
            nan = math.nan
            s.observed_heading_change = float(step.observed) if step.observed is not None else nan
            s.predicted_heading_change = float(step.predicted) if step.predicted is not None else nan
            s.error, s.updated = float(self.state.error), bool(self.state.updated)
            s.alpha_left, s.alpha_right = float(self.state.alpha_left), float(self.state.alpha_right)
            s.desired_left, s.desired_right = float(step.desired[0]), float(step.desired[1])
            s.corrected_left, s.corrected_right = float(left), float(right)
            self.pub_state.publish(s)


TOPICS = [  # for --help; R = robot_name
    "sub R/wheel_cmd_desired         khepera_msgs/WheelSpeeds        the controller's command, speed units",
    "sub R/heading_change            khepera_msgs/HeadingChange      observed heading change, rad/step CCW",
    "sub R/heading_change_predicted  khepera_msgs/HeadingChange      predicted heading change, rad/step CCW",
    "pub R/wheel_cmd                 khepera_msgs/WheelSpeeds        desired + alpha, speed units",
    "pub R/anticipation_state        khepera_msgs/AnticipationState  one per step (alpha, error, commands)",
]


def main(args=None):
    return run_node(
        CorrectionNode,
        "correction",
        args,
        config_errors=(ParameterError, ValueError),
        topics=TOPICS,
        executor="control",
    )


if __name__ == "__main__":
    sys.exit(main())
