"""Conversions between the core's numpy values and ROS messages, and the named QoS
profiles; shared by the simulator and driver nodes so both publish the same thing."""
from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion
from khepera_msgs.msg import HeadingChange, Proximity, WheelSpeeds
from nav_msgs.msg import Odometry
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from sensor_msgs.msg import Image

SENSOR_QOS = qos_profile_sensor_data                      # proximity, camera: latest wins
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)          # odometry, state
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)        # wheel_cmd, cmd_vel
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


def stamp(time_s: float) -> Time:
    ns = int(round(time_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def yaw_quaternion(theta: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * theta), w=math.cos(0.5 * theta))


def quaternion_yaw(q) -> float:
    return 2.0 * math.atan2(q.z, q.w)


def proximity_msg(time_s, frame_id, raw, range_m) -> Proximity:
    msg = Proximity()
    msg.header.stamp, msg.header.frame_id = stamp(time_s), frame_id
    msg.raw = [int(v) for v in raw]
    msg.range_m = [float(v) for v in range_m]
    return msg


def wheel_speeds_msg(time_s, frame_id, left, right) -> WheelSpeeds:
    msg = WheelSpeeds()
    msg.header.stamp, msg.header.frame_id = stamp(time_s), frame_id
    msg.left, msg.right = float(left), float(right)
    return msg


def heading_change_msg(time_s, frame_id, delta_rad, period_s) -> HeadingChange:
    msg = HeadingChange()
    msg.header.stamp, msg.header.frame_id = stamp(time_s), frame_id
    msg.delta_rad, msg.period_s = float(delta_rad), float(period_s)
    return msg


def odometry_msg(time_s, frame_id, child_frame_id, pose, v, omega) -> Odometry:
    msg = Odometry()
    msg.header.stamp, msg.header.frame_id = stamp(time_s), frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(pose[0]), float(pose[1])
    msg.pose.pose.orientation = yaw_quaternion(float(pose[2]))
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = float(v), float(omega)
    return msg


def image_msg(time_s, frame_id, rgb: np.ndarray) -> Image:
    msg = Image()
    msg.header.stamp, msg.header.frame_id = stamp(time_s), frame_id
    msg.height, msg.width = int(rgb.shape[0]), int(rgb.shape[1])
    msg.encoding, msg.is_bigendian, msg.step = "rgb8", 0, int(rgb.shape[1] * 3)
    msg.data = array.array("B", np.ascontiguousarray(rgb, dtype=np.uint8).tobytes())
    return msg


def image_to_array(msg: Image) -> np.ndarray:
    """rgb8/bgr8 Image -> (H, W, 3) uint8 RGB array."""
    if msg.encoding not in ("rgb8", "bgr8"):
        raise ValueError(f"image encoding {msg.encoding!r} not supported (rgb8, bgr8)")
    img = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.step)[:, : msg.width * 3]
    img = img.reshape(msg.height, msg.width, 3)
    return img[..., ::-1].copy() if msg.encoding == "bgr8" else img.copy()
