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
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Image

SENSOR_QOS = qos_profile_sensor_data  # proximity, camera: latest wins
STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)  # odometry, state
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)  # wheel_cmd, cmd_vel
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


# --- frames and views (tf, markers) ---------------------------------------------------------------
# tf2's own QoS: /tf reliable, depth 100; /tf_static and the world markers latched.
TF_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def robot_frames(robot: str) -> tuple[str, str]:
    """(odom frame, body frame) of a robot: per-robot names, so several robots share one tf tree."""
    return f"{robot}/odom", f"{robot}/base_link"


def transform_msg(time_s, parent: str, child: str, pose):
    """geometry_msgs/TransformStamped of a planar pose (x m, y m, theta rad) of child in parent."""
    from geometry_msgs.msg import TransformStamped

    msg = TransformStamped()
    msg.header.stamp, msg.header.frame_id = stamp(time_s), parent
    msg.child_frame_id = child
    msg.transform.translation.x, msg.transform.translation.y = float(pose[0]), float(pose[1])
    msg.transform.rotation = yaw_quaternion(float(pose[2]))
    return msg


def tf_message(transforms):
    """tf2_msgs/TFMessage (the workspace builds it from the upstream definition where no
    tf2_msgs is installed); imported here so that nodes without /tf never need it."""
    from tf2_msgs.msg import TFMessage

    return TFMessage(transforms=list(transforms))


def compose_inverse(a, b) -> tuple[float, float, float]:
    """Pose of b's parent frame in a's parent frame, for two poses of one body: a ∘ b⁻¹.
    (world -> odom from the body's true pose in world and its odometry pose in odom.)"""
    th = float(a[2]) - float(b[2])
    c, s = math.cos(th), math.sin(th)
    return (float(a[0]) - (c * float(b[0]) - s * float(b[1])), float(a[1]) - (s * float(b[0]) + c * float(b[1])), th)


class CdrTemplate:
    """A message serialised once, whose float64 fields and stamps are then patched in the bytes.

    Publishing a ROS message from Python converts every field (a 16-point Marker and a /tf
    message cost a sim step about a fifth of its time while someone listens); messages whose
    layout never changes (same array lengths, same strings) can be sent as these bytes
    instead (rclpy publishes bytes as they are). The slots are found by serialising the
    template with a distinct sentinel in each slot."""

    def __init__(self, msg, doubles, stamps=()):
        """doubles: [(sub-message, attribute)] of float64 fields; stamps: [builtin_interfaces/Time]."""
        import struct
        from rclpy.serialization import serialize_message

        self._pack = struct.pack_into
        for k, (obj, attr) in enumerate(doubles):
            setattr(obj, attr, 987654.0 + k / 64.0)
        for k, t in enumerate(stamps):
            t.sec, t.nanosec = 1_900_000_000 + k, 999_000_000 + k
        raw = serialize_message(msg)
        if raw[:2] != b"\x00\x01":
            raise ValueError("CdrTemplate: expected little-endian CDR")

        def offset(pattern, what):
            at = raw.find(pattern, 4)
            if at < 0 or raw.find(pattern, at + 1) >= 0:
                raise ValueError(f"CdrTemplate: slot {what} not found once in the serialised {type(msg).__name__}")
            return at

        self._double_at = [offset(struct.pack("<d", 987654.0 + k / 64.0), f"double {k}") for k in range(len(doubles))]
        self._stamp_at = [
            (
                offset(struct.pack("<i", 1_900_000_000 + k), f"sec {k}"),
                offset(struct.pack("<I", 999_000_000 + k), f"nanosec {k}"),
            )
            for k in range(len(stamps))
        ]
        self._buf = bytearray(raw)

    def bytes(self, values, time_s=None) -> bytes:
        buf, pack = self._buf, self._pack
        for at, v in zip(self._double_at, values):
            pack("<d", buf, at, v)
        if time_s is not None:
            ns = int(round(time_s * 1e9))
            sec, nanosec = ns // 1_000_000_000, ns % 1_000_000_000
            for at_s, at_n in self._stamp_at:
                pack("<i", buf, at_s, sec)
                pack("<I", buf, at_n, nanosec)
        return bytes(buf)


class IrMarker:
    """visualization_msgs/Marker (LINE_LIST) of the 8 IR readings in the robot's body frame:
    a red segment from each sensor along its axis to the obstacle; zero length where nothing
    is in range. Built once; update() returns the serialised message with the new stamp and
    segment ends (CdrTemplate), for Publisher.publish."""

    def __init__(self, frame_id: str, model, ns: str = "ir"):
        from geometry_msgs.msg import Point
        from visualization_msgs.msg import Marker

        self.msg = msg = Marker()
        msg.header.frame_id = frame_id
        msg.ns, msg.id, msg.type, msg.action = ns, 0, Marker.LINE_LIST, Marker.ADD
        msg.pose.orientation.w = 1.0
        msg.scale.x = 0.002
        msg.color.r, msg.color.a = 1.0, 1.0
        msg.frame_locked = True
        self.reach = float(model.ir_range_m)
        self._rays = []
        points = []
        for (px, py), angle in zip(model.ir_sensor_positions, model.ir_angles_rad):
            points += [Point(x=float(px), y=float(py), z=0.01), Point(x=float(px), y=float(py), z=0.01)]
            self._rays.append((float(px), float(py), math.cos(angle), math.sin(angle)))
        msg.points = points
        ends = msg.points[1::2]
        self._template = CdrTemplate(msg, [(e, a) for e in ends for a in ("x", "y")], [msg.header.stamp])

    def update(self, time_s, range_m) -> bytes:
        values: list[float] = []
        reach = self.reach
        if hasattr(range_m, "tolist"):
            range_m = range_m.tolist()  # Python floats: numpy scalars are slow one by one
        for (px, py, ca, sa), r in zip(self._rays, range_m):
            length = (r if r < reach else reach) if math.isfinite(r) else 0.0
            values += (px + length * ca, py + length * sa)
        return self._template.bytes(values, time_s)


def ir_marker(time_s, frame_id: str, model, range_m, ns: str = "ir"):
    """One IR Marker message (nodes keep an IrMarker and publish its bytes)."""
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import Marker

    return deserialize_message(IrMarker(frame_id, model, ns).update(time_s, range_m), Marker)


class TfChain:
    """/tf for the frames of some robots, one TFMessage: update() takes the planar poses
    (x m, y m, theta rad), one per (parent, child) pair, and returns the serialised message."""

    def __init__(self, pairs):
        self.pairs = list(pairs)
        msg = tf_message([transform_msg(0.0, parent, child, (0.0, 0.0, 0.0)) for parent, child in self.pairs])
        slots = []
        for t in msg.transforms:
            slots += [
                (t.transform.translation, "x"),
                (t.transform.translation, "y"),
                (t.transform.rotation, "z"),
                (t.transform.rotation, "w"),
            ]
        self._template = CdrTemplate(msg, slots, [t.header.stamp for t in msg.transforms])

    def update(self, time_s, poses) -> bytes:
        values: list[float] = []
        for x, y, th in poses:
            values += (float(x), float(y), math.sin(0.5 * float(th)), math.cos(0.5 * float(th)))
        return self._template.bytes(values, time_s)
