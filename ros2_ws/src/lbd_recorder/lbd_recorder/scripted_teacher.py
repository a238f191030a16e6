"""A scripted teacher for repeatable demonstrations (tests, experiments).

The teacher's policy is a pure function from the 8 IR readings to one of the teleop's
thesis keys (up / left / right / down, §4.3.1). `demonstration_bag` rolls it out in the
simulator core straight into a bag (fast, for unit tests and experiments), and
`PtyTeacher` presses the keys in a running `teleop_keyboard` through its pseudo-terminal,
so the demonstration goes through the teleop's own key handling, as a person's would.

Wandering (task 1, §4.4): go straight; turn away from the nearer side when a wall comes
within range; back off when the front is about to touch.
"""
from __future__ import annotations

import numpy as np

from .teleop_core import MOTION, SCALES, clamp

KEY_BYTES = {"up": b"\x1b[A", "down": b"\x1b[B", "right": b"\x1b[C", "left": b"\x1b[D"}
NEAR, VERY_NEAR = 300.0, 900.0      # raw IR levels (the floor is about 100, 1023 at 8 mm)


def wander_key(raw, floor: float = 100.0) -> str:
    raw = np.asarray(raw, dtype=float)
    front = max(raw[2], raw[3])
    left, right = max(raw[0], raw[1], raw[2]), max(raw[3], raw[4], raw[5])
    if front >= VERY_NEAR:
        return "down"
    if max(left, right) < NEAR:
        return "up"
    return "right" if left >= right else "left"


def key_command(key: str, scale_index: int) -> tuple[int, int]:
    left, right = MOTION[key]
    s = SCALES[scale_index]
    return clamp(left * s), clamp(right * s)


def demonstration_bag(path, steps: int, seed: int = 0, world: str = "thesis_maze", scale_index: int = 5,
                      start=None, robot: str = "khepera", marks=True):
    """Roll the wandering teacher out in the simulator core and write what the recorder
    would have: R/proximity, R/teacher_cmd, R/wheel_speeds, R/ground_truth, episode marks.
    Bag time = simulated time (0.1 s a step). Returns the path."""
    import json

    from khepera_common import ros_msgs as rm
    from khepera_sim.simulator import Simulator
    from khepera_sim.world import load_world
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from .bag_writer import BagWriter, BagWriterOptions, khepera_msg_dirs
    w = load_world(world)
    sim = Simulator(w, poses=None if start is None else [start], seed=seed, speed_limit_units=20)
    dt = sim.control_period_s
    t0 = 1_000_000_000
    with BagWriter(BagWriterOptions(path, msg_dirs=tuple(khepera_msg_dirs()))) as bag:
        for topic, typ in ((f"/{robot}/proximity", "khepera_msgs/msg/Proximity"),
                           (f"/{robot}/teacher_cmd", "khepera_msgs/msg/WheelSpeeds"),
                           (f"/{robot}/wheel_speeds", "khepera_msgs/msg/WheelSpeeds"),
                           (f"/{robot}/ground_truth", "nav_msgs/msg/Odometry"),
                           ("/lbd/episode", "std_msgs/msg/String")):
            bag.add_topic(topic, typ)
        if marks:
            bag.write("/lbd/episode", t0 - 1, serialize_message(String(data=json.dumps(
                {"event": "start", "episode": 1, "time_ns": t0 - 1}))))
        for k in range(steps):
            t = k * dt
            ns = t0 + int(round(t * 1e9))
            r = sim.robots[0]
            bag.write(f"/{robot}/proximity", ns, serialize_message(
                rm.proximity_msg(t, f"{robot}/base_link", r.proximity, sim.proximity_range_m(0))))
            bag.write(f"/{robot}/ground_truth", ns + 1, serialize_message(
                rm.odometry_msg(t, "world", f"{robot}/base_link", r.pose, 0.0, 0.0)))
            left, right = key_command(wander_key(r.proximity), scale_index)
            bag.write(f"/{robot}/teacher_cmd", ns + 2_000_000, serialize_message(
                rm.wheel_speeds_msg(t, f"{robot}/base_link", left, right)))
            sim.set_command(0, left, right)
            sim.step()
            bag.write(f"/{robot}/wheel_speeds", ns + 3_000_000, serialize_message(
                rm.wheel_speeds_msg(t, f"{robot}/base_link", *sim.robots[0].command_units)))
        if marks:
            end = t0 + int(round(steps * dt * 1e9))
            bag.write("/lbd/episode", end, serialize_message(String(data=json.dumps(
                {"event": "stop", "episode": 1, "time_ns": end}))))
    return path


class PtyTeacher:
    """Presses the wandering teacher's keys into a teleop running on the pty `fd`, from the
    robot's proximity readings: call `on_proximity(raw)` for each reading; it writes the
    key bytes (one press per reading: the auto-repeat of a held key)."""

    def __init__(self, fd: int, write=None):
        import os
        self.fd = fd
        self._write = write or (lambda data: os.write(fd, data))
        self.keys = []

    def press(self, data: bytes):
        self._write(data)

    def on_proximity(self, raw):
        key = wander_key(raw)
        self.keys.append(key)
        self._write(KEY_BYTES[key])
        return key
