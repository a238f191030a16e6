"""`ros2 run anticipation predictor`: the anticipation module (thesis §3.2.1, Fig. 3.2).

For every wheel command it hears it publishes the heading change that command should
cause over one control step, on <robot>/heading_change_predicted (khepera_msgs/
HeadingChange: rad per step, counter-clockwise positive), stamped with the step whose
observed heading change (<robot>/heading_change) it is to be compared with.

`input` picks the command (anticipation/predictor.py says why desired is the default):
  desired   <robot>/wheel_cmd_desired, the controller's command; it runs during the next
            step, so the prediction is stamped one control period later
  executed  <robot>/wheel_speeds, what the robot reports executing; same stamp
The model is an ffnn file with 2 inputs and 1 output (`model_path`, required); a missing
or bad file stops the node with one line naming the file, exit code 2.

Example:
  ros2 run anticipation predictor --ros-args -p model_path:=anticipation.npz
"""

from __future__ import annotations

import sys

from khepera_common import ros_msgs as rm
from khepera_common.node_main import run_node
from khepera_common.node_params import ParameterError, ParamSpec, declare_all, finite_range
from khepera_learning.model_io import ModelFileError
from khepera_msgs.msg import HeadingChange, WheelSpeeds
from rclpy.node import Node

from .node_common import control_period, name_check, ns_stamp, profile_check, stamp_ns
from .predictor import PREDICTION_INPUTS, load_anticipation, prediction_stamp

INPUT_TOPICS = {"desired": "wheel_cmd_desired", "executed": "wheel_speeds"}

PREDICTOR_PARAMS = [
    ParamSpec("robot_name", "khepera", "namespace of the robot's topics", name_check, read_only=True),
    ParamSpec(
        "model_path",
        "",
        "anticipation model file (.npz, ffnn 2 -> 1; required)",
        lambda v: None if v else "must name the anticipation model file",
        read_only=True,
    ),
    ParamSpec(
        "input",
        "desired",
        f"command the prediction is for: {', '.join(PREDICTION_INPUTS)}",
        lambda v: None if v in PREDICTION_INPUTS else f"must be one of {PREDICTION_INPUTS}, got {v!r}",
        read_only=True,
    ),
    ParamSpec(
        "profile",
        "khepera_ii",
        "calibration profile (khepera_common.profiles): gives the control period",
        profile_check,
        read_only=True,
    ),
    ParamSpec("control_period_s", 0.0, "control period, s; 0 = the profile's", finite_range(0, 1), read_only=True),
]


class PredictorNode(Node):
    def __init__(self):
        super().__init__("predictor")
        self.p = declare_all(self, PREDICTOR_PARAMS)
        self.period_s = control_period(self.p)
        self.period_ns = int(round(self.period_s * 1e9))
        self.model = load_anticipation(self.p["model_path"], self.period_s)
        name, source = self.p["robot_name"], INPUT_TOPICS[self.p["input"]]
        self.pub = self.create_publisher(HeadingChange, f"{name}/heading_change_predicted", rm.STATE_QOS)
        self.create_subscription(WheelSpeeds, f"{name}/{source}", self._on_command, rm.STATE_QOS)
        self.get_logger().info(
            f"anticipation module {self.model.describe()} from {self.p['model_path']}: "
            f"{name}/{source} -> {name}/heading_change_predicted (step {self.period_s:g} s)"
        )

    def _on_command(self, msg: WheelSpeeds):
        out = HeadingChange()
        out.header.frame_id = msg.header.frame_id
        out.header.stamp = ns_stamp(prediction_stamp(stamp_ns(msg.header), self.p["input"], self.period_ns))
        out.delta_rad = self.model.predict(msg.left, msg.right)
        out.period_s = self.period_s
        self.pub.publish(out)


TOPICS = [  # for --help; R = robot_name
    "sub R/wheel_cmd_desired         khepera_msgs/WheelSpeeds    input desired (speed units)",
    "sub R/wheel_speeds              khepera_msgs/WheelSpeeds    input executed (speed units)",
    "pub R/heading_change_predicted  khepera_msgs/HeadingChange  predicted heading change, rad/step CCW",
]


def main(args=None):
    return run_node(
        PredictorNode,
        "predictor",
        args,
        config_errors=(ParameterError, ModelFileError),
        topics=TOPICS,
        executor="control",
    )


if __name__ == "__main__":
    sys.exit(main())
