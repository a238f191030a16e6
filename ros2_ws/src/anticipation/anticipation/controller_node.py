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
               2 outputs; 8 IR inputs, or, for a model trained on the camera (lbd_recorder
               train --inputs image / ball_x), the camera's features: the node then also
               subscribes <robot>/camera/image_raw and runs the trainer's camera
               pre-processing (anticipation/camera_inputs.py); scaling from the file
               (anticipation/models.py)
  auto         model when model_path is set, else braitenberg
An ESN model's reservoir holds the first input for `warmup_steps` before the first command
(anticipation/models.py): no start jolt from a zero state.
A missing or bad model file stops the node with one line naming the file, exit code 2.

Example:
  ros2 run anticipation controller --ros-args -p model_path:=ctl.npz -p output:=wheel_cmd_desired
"""

from __future__ import annotations

import sys

from khepera_common import ros_msgs as rm
from khepera_common.node_main import run_node
from khepera_common.node_params import ParameterError, ParamSpec, declare_all, finite_range, int_range
from khepera_learning.esn import WARMUP_STEPS
from khepera_learning.model_io import ModelFileError
from khepera_msgs.msg import Proximity, WheelSpeeds
from rclpy.node import Node
from sensor_msgs.msg import Image

from .braitenberg import BraitenbergParams
from .camera_inputs import CameraInputs
from .models import BraitenbergController, GoForwardController, load_controller
from .node_common import name_check, stamp_ns

KINDS = ("auto", "braitenberg", "go_forward", "model")
OUTPUTS = ("wheel_cmd", "wheel_cmd_desired")


CONTROLLER_PARAMS = [
    ParamSpec("robot_name", "khepera", "namespace of the robot's topics", name_check, read_only=True),
    ParamSpec(
        "kind",
        "auto",
        f"controller: {', '.join(KINDS)} (auto: model if model_path is set, else braitenberg)",
        lambda v: None if v in KINDS else f"must be one of {KINDS}, got {v!r}",
        read_only=True,
    ),
    ParamSpec(
        "model_path", "", "FFNN or ESN model file (.npz, khepera_learning.model_io) for kind model", read_only=True
    ),
    ParamSpec(
        "output",
        "wheel_cmd",
        "topic the command goes to under the robot: wheel_cmd (drive the robot) or "
        "wheel_cmd_desired (the desired command, for the correction node)",
        lambda v: None if v in OUTPUTS else f"must be one of {OUTPUTS}, got {v!r}",
        read_only=True,
    ),
    ParamSpec("forward_left", 10.0, "go_forward: left wheel command, speed units", finite_range(-20, 20)),
    ParamSpec("forward_right", 10.0, "go_forward: right wheel command, speed units", finite_range(-20, 20)),
    ParamSpec(
        "base_speed", 10.0, "braitenberg: forward speed with nothing in sight, speed units", finite_range(-20, 20)
    ),
    ParamSpec(
        "turn_gain", 12.0, "braitenberg: turn per unit of weighted proximity, speed units", finite_range(-100, 100)
    ),
    ParamSpec(
        "front_turn", 8.0, "braitenberg: extra turn when the front is blocked, speed units", finite_range(-40, 40)
    ),
    ParamSpec("ir_floor", 100.0, "braitenberg: IR reading with nothing in range", finite_range(10, 200)),
    ParamSpec(
        "camera_wait_s",
        0.05,
        "camera models: wall time a proximity reading waits for the camera frame of its "
        "own step before the newest earlier frame is used, s",
        finite_range(0.001, 10),
        read_only=True,
    ),
    ParamSpec(
        "warmup_steps",
        -1,
        "ESN models: steps the reservoir holds its first input before the first command "
        f"(-1: the model file's warmup_steps, {WARMUP_STEPS} for a file without it; 0: start from a zero state)",
        int_range(-1, 100_000),
        read_only=True,
    ),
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
        self.model = (
            load_controller(self.p["model_path"], self.p["speed_limit"], self.p["warmup_steps"])
            if kind == "model"
            else None
        )
        self._configure(self.p)
        self.state = self.controller.initial_state()
        name = self.p["robot_name"]
        topic = f"{name}/{self.p['output']}"
        qos = rm.COMMAND_QOS if self.p["output"] == "wheel_cmd" else rm.STATE_QOS
        self.pub = self.create_publisher(WheelSpeeds, topic, qos)
        self.create_subscription(Proximity, f"{name}/proximity", self._on_proximity, rm.SENSOR_QOS)
        inputs = getattr(self.controller, "inputs", "ir")
        self.camera = None
        if inputs != "ir":
            self.camera = CameraInputs(inputs)
            self.create_subscription(Image, f"{name}/camera/image_raw", self._on_image, rm.SENSOR_QOS)
            # A one-shot wake-up for a reading still waiting for its frame (as the correction node's).
            self._timer = self.create_timer(self.p["camera_wait_s"], self._on_timer)
            self._timer.cancel()
        what = self.controller.describe() if hasattr(self.controller, "describe") else kind
        source = f" from {self.p['model_path']}" if self.model is not None else ""
        seen = f"{name}/proximity" + (f" + {name}/camera/image_raw ({inputs})" if self.camera else "")
        self.get_logger().info(f"{kind} controller ({what}){source}: {seen} -> {topic}")

    def _configure(self, p):
        if self.kind == "model":
            self.controller = self.model
        elif self.kind == "go_forward":
            self.controller = GoForwardController(p["forward_left"], p["forward_right"])
        else:
            self.controller = BraitenbergController(
                BraitenbergParams(p["base_speed"], p["turn_gain"], p["front_turn"], p["ir_floor"], p["speed_limit"])
            )

    def _on_params(self, changes):
        self.p = dict(self.p, **changes)
        if hasattr(self, "kind"):
            self._configure(self.p)
        return None

    def _on_proximity(self, msg: Proximity):
        if self.camera is None:
            self._command(msg.header, msg.raw)
            return
        self._answer(self.camera.reading(stamp_ns(msg.header), msg.header))
        if self.camera.waiting:
            self._timer.reset()

    def _on_image(self, msg: Image):
        try:
            rgb = rm.image_to_array(msg)
        except ValueError as exc:
            self.get_logger().warning(f"camera frame ignored: {exc}", throttle_duration_sec=5.0)
            return
        self._answer(self.camera.frame(stamp_ns(msg.header), rgb))

    def _on_timer(self):
        self._timer.cancel()
        self._answer(self.camera.release())

    def _answer(self, steps):
        for header, features in steps:
            if features is None:  # no frame yet: the camera model has nothing to see
                self.get_logger().warning("no camera frame yet: commanding a stop", throttle_duration_sec=5.0)
                self._publish(header, 0.0, 0.0)
            else:
                self._command(header, features)

    def _command(self, header, inputs):
        self.state, (left, right) = self.controller.step(self.state, inputs)
        self._publish(header, left, right)

    def _publish(self, header, left, right):
        out = WheelSpeeds(left=float(left), right=float(right))
        out.header = header
        self.pub.publish(out)


TOPICS = [  # for --help; R = robot_name
    "sub R/proximity          khepera_msgs/Proximity    8 raw IR readings 0..1023 (one command per reading)",
    "sub R/camera/image_raw   sensor_msgs/Image         rgb8/bgr8, only for a model trained on the camera",
    "pub R/wheel_cmd          khepera_msgs/WheelSpeeds  the command, speed units (output wheel_cmd)",
    "pub R/wheel_cmd_desired  khepera_msgs/WheelSpeeds  the desired command (output wheel_cmd_desired)",
]


def main(args=None):
    return run_node(
        ControllerNode,
        "controller",
        args,
        config_errors=(ParameterError, ModelFileError),
        topics=TOPICS,
        executor="control",
    )


if __name__ == "__main__":
    sys.exit(main())
