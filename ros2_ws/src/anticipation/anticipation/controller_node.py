"""`ros2 run anticipation controller`: a reactive controller on the robot's topics.

Subscribes `<robot>/proximity`, publishes `<robot>/wheel_cmd` once per reading. The
controller family is a parameter (`kind`); this version has the Braitenberg avoider.
It never sees whether the robot is simulated or real.
"""
from __future__ import annotations

import sys

from khepera_msgs.msg import Proximity, WheelSpeeds
from khepera_common import ros_msgs as rm
from khepera_common.node_main import run_node
from khepera_common.node_params import ParamSpec, declare_all, finite_range
from rclpy.node import Node

from .braitenberg import BraitenbergParams, braitenberg_command

KINDS = ("braitenberg",)

CONTROLLER_PARAMS = [
    ParamSpec("robot_name", "khepera", "namespace of the robot's topics",
              lambda v: None if v and v.replace("_", "").isalnum() else f"must be a plain name, got {v!r}",
              read_only=True),
    ParamSpec("kind", "braitenberg", f"controller family: {', '.join(KINDS)}",
              lambda v: None if v in KINDS else f"must be one of {KINDS}, got {v!r}", read_only=True),
    ParamSpec("base_speed", 10.0, "forward speed with nothing in sight, speed units", finite_range(-20, 20)),
    ParamSpec("turn_gain", 12.0, "turn per unit of weighted proximity, speed units", finite_range(-100, 100)),
    ParamSpec("front_turn", 8.0, "extra turn when the front is blocked, speed units", finite_range(-40, 40)),
    ParamSpec("ir_floor", 100.0, "IR reading with nothing in range", finite_range(10, 200)),
    ParamSpec("speed_limit", 20.0, "command clamp, speed units", finite_range(0, 127, lo_open=True)),
]


class ControllerNode(Node):
    def __init__(self):
        super().__init__("controller")
        self.p = declare_all(self, CONTROLLER_PARAMS, self._on_params)
        self._params = self._braitenberg(self.p)
        name = self.p["robot_name"]
        self.pub = self.create_publisher(WheelSpeeds, f"{name}/wheel_cmd", rm.COMMAND_QOS)
        self.create_subscription(Proximity, f"{name}/proximity", self._on_proximity, rm.SENSOR_QOS)
        self.get_logger().info(f"{self.p['kind']} controller on {name}/proximity -> {name}/wheel_cmd")

    @staticmethod
    def _braitenberg(p):
        return BraitenbergParams(p["base_speed"], p["turn_gain"], p["front_turn"], p["ir_floor"], p["speed_limit"])

    def _on_params(self, changes):
        self.p = dict(self.p, **changes)
        self._params = self._braitenberg(self.p)
        return None

    def _on_proximity(self, msg: Proximity):
        left, right = braitenberg_command(msg.raw, self._params)
        out = WheelSpeeds(left=float(left), right=float(right))
        out.header = msg.header
        self.pub.publish(out)


def main(args=None):
    return run_node(ControllerNode, "controller", args)


if __name__ == "__main__":
    sys.exit(main())
