"""`ros2 run anticipation controller`: the control module, on the robot's topics.

Subscribes <robot>/proximity and answers every reading with one wheel command (speed
units, stamped like the reading). By default the command goes to <robot>/wheel_cmd, so
the controller drives the robot alone; with `-p output:=wheel_cmd_desired` it is the
DESIRED command of the anticipation pipeline (thesis Fig. 3.2) and the correction node
sends the executed one. It never knows whether the robot is simulated or real.

Controllers (`kind`):
  braitenberg  a hand-made obstacle avoider (the default when no model file is given)
  go_forward   thesis §3.6.1, Fig. 3.8: a constant command (forward_left, forward_right)
  model        a saved FFNN or ESN model file (khepera_learning.model_io, `model_path`):
               8 IR inputs, 2 outputs; scaling from the file (anticipation/models.py)
  auto         model when model_path is set, else braitenberg
A missing or bad model file stops the node with one line naming the file, exit code 2.

Example:
  ros2 run anticipation controller --ros-args -p model_path:=ctl.npz -p output:=wheel_cmd_desired
"""
from __future__ import annotations

import sys

from khepera_common import ros_msgs as rm
from khepera_common.node_main import run_node
from khepera_common.node_params import ParameterError, ParamSpec, declare_all, finite_range
from khepera_learning.model_io import ModelFileError
from khepera_msgs.msg import Proximity, WheelSpeeds
from rclpy.node import Node

from .braitenberg import BraitenbergParams
from .models import BraitenbergController, GoForwardController, load_controller
from .node_common import name_check

KINDS = ("auto", "braitenberg", "go_forward", "model")
OUTPUTS = ("wheel_cmd", "wheel_cmd_desired")


CONTROLLER_PARAMS = [
    ParamSpec("robot_name", "khepera", "namespace of the robot's topics", name_check, read_only=True),
    ParamSpec("kind", "auto", f"controller: {', '.join(KINDS)} (auto: model if model_path is set, else braitenberg)",
              lambda v: None if v in KINDS else f"must be one of {KINDS}, got {v!r}", read_only=True),
    ParamSpec("model_path", "", "FFNN or ESN model file (.npz, khepera_learning.model_io) for kind model",
              read_only=True),
    ParamSpec("output", "wheel_cmd", "topic the command goes to under the robot: wheel_cmd (drive the robot) or "
              "wheel_cmd_desired (the desired command, for the correction node)",
              lambda v: None if v in OUTPUTS else f"must be one of {OUTPUTS}, got {v!r}", read_only=True),
    ParamSpec("forward_left", 10.0, "go_forward: left wheel command, speed units", finite_range(-20, 20)),
    ParamSpec("forward_right", 10.0, "go_forward: right wheel command, speed units", finite_range(-20, 20)),
    ParamSpec("base_speed", 10.0, "braitenberg: forward speed with nothing in sight, speed units", finite_range(-20, 20)),
    ParamSpec("turn_gain", 12.0, "braitenberg: turn per unit of weighted proximity, speed units",
              finite_range(-100, 100)),
    ParamSpec("front_turn", 8.0, "braitenberg: extra turn when the front is blocked, speed units",
              finite_range(-40, 40)),
    ParamSpec("ir_floor", 100.0, "braitenberg: IR reading with nothing in range", finite_range(10, 200)),
    ParamSpec("speed_limit", 20.0, "command clamp, speed units (the thesis' +-20)", finite_range(0, 127, lo_open=True)),
]


class ControllerNode(Node):
    def __init__(self):
        super().__init__("controller")
        self.p = declare_all(self, CONTROLLER_PARAMS, self._on_params)
        kind = self.p["kind"]
        if kind == "auto":
            kind = "model" if self.p["model_path"] else "braitenberg"
        if kind == "model" and not self.p["model_path"]:
            raise ParameterError("parameter 'model_path' must name a model file for kind 'model'")
        if kind != "model" and self.p["model_path"]:
            raise ParameterError(f"parameter 'model_path' is set but kind is '{kind}' (use kind model or auto)")
        self.kind = kind
        self.model = load_controller(self.p["model_path"], self.p["speed_limit"]) if kind == "model" else None
        self._configure(self.p)
        self.state = self.controller.initial_state()
        name = self.p["robot_name"]
        topic = f"{name}/{self.p['output']}"
        qos = rm.COMMAND_QOS if self.p["output"] == "wheel_cmd" else rm.STATE_QOS
        self.pub = self.create_publisher(WheelSpeeds, topic, qos)
        self.create_subscription(Proximity, f"{name}/proximity", self._on_proximity, rm.SENSOR_QOS)
        what = self.controller.describe() if hasattr(self.controller, "describe") else kind
        source = f" from {self.p['model_path']}" if self.model is not None else ""
        self.get_logger().info(f"{kind} controller ({what}){source}: {name}/proximity -> {topic}")

    def _configure(self, p):
        if self.kind == "model":
            self.controller = self.model
        elif self.kind == "go_forward":
            self.controller = GoForwardController(p["forward_left"], p["forward_right"])
        else:
            self.controller = BraitenbergController(BraitenbergParams(p["base_speed"], p["turn_gain"], p["front_turn"],
                                                             p["ir_floor"], p["speed_limit"]))

    def _on_params(self, changes):
        self.p = dict(self.p, **changes)
        if hasattr(self, "kind"):
            self._configure(self.p)
        return None

    def _on_proximity(self, msg: Proximity):
        self.state, (left, right) = self.controller.step(self.state, msg.raw)
        out = WheelSpeeds(left=float(left), right=float(right))
        out.header = msg.header
        self.pub.publish(out)


TOPICS = [   # for --help; R = robot_name
    "sub R/proximity          khepera_msgs/Proximity    8 raw IR readings 0..1023",
    "pub R/wheel_cmd          khepera_msgs/WheelSpeeds  the command, speed units (output wheel_cmd)",
    "pub R/wheel_cmd_desired  khepera_msgs/WheelSpeeds  the desired command (output wheel_cmd_desired)",
]


def main(args=None):
    return run_node(ControllerNode, "controller", args, config_errors=(ParameterError, ModelFileError),
                    topics=TOPICS)


if __name__ == "__main__":
    sys.exit(main())
