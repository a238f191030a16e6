"""The world (boxes, walls, landmarks, the ball's start) and the robots' bodies as
visualization_msgs/MarkerArray, for Foxglove's or RViz's 3D view. Published latched once:
the world is static and the bodies are frame-locked to <robot>/base_link, so they move
with /tf."""

from __future__ import annotations

import math

import numpy as np
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from khepera_common import ros_msgs as rm
from khepera_common.world import WALL_HEIGHT_M

WALL_RGBA = (0.35, 0.35, 0.4, 1.0)
ROBOT_RGBA = (0.16, 0.35, 0.8, 1.0)


def _colour(rgba):
    return ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def quad_box(quad) -> tuple[float, float, float, float, float]:
    """(cx, cy, length, width, yaw) of a rectangle given by its 4 corners in order."""
    q = np.asarray(quad, dtype=float)
    cx, cy = q.mean(axis=0)
    e1, e2 = q[1] - q[0], q[2] - q[1]
    return float(cx), float(cy), float(np.hypot(*e1)), float(np.hypot(*e2)), float(math.atan2(e1[1], e1[0]))


def world_markers(world, robots=(), model=None, time_s=0.0, frame_id="world") -> MarkerArray:
    out = MarkerArray()
    for i, quad in enumerate(world.quads):
        cx, cy, length, width, yaw = quad_box(quad)
        m = Marker(ns="walls", id=i, type=Marker.CUBE, action=Marker.ADD)
        m.header.stamp, m.header.frame_id = rm.stamp(time_s), frame_id
        m.pose.position.x, m.pose.position.y, m.pose.position.z = cx, cy, WALL_HEIGHT_M / 2
        m.pose.orientation = rm.yaw_quaternion(yaw)
        m.scale.x, m.scale.y, m.scale.z = max(length, 1e-4), max(width, 1e-4), WALL_HEIGHT_M
        m.color = _colour(WALL_RGBA)
        out.markers.append(m)
    for i, lm in enumerate(world.landmarks):
        m = Marker(ns="landmarks", id=i, type=Marker.CYLINDER, action=Marker.ADD)
        m.header.stamp, m.header.frame_id = rm.stamp(time_s), frame_id
        m.pose.position.x, m.pose.position.y, m.pose.position.z = float(lm.x), float(lm.y), float(lm.height) / 2
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = 2 * float(lm.radius)
        m.scale.z = float(lm.height)
        m.color = _colour([c / 255.0 for c in lm.color] + [1.0])
        out.markers.append(m)
    for i, name in enumerate(robots):
        _odom, body = rm.robot_frames(name)
        radius = model.body_radius_m if model is not None else 0.035
        height = model.height_m if model is not None else 0.03
        m = Marker(ns="robots", id=i, type=Marker.CYLINDER, action=Marker.ADD, frame_locked=True)
        m.header.stamp, m.header.frame_id = rm.stamp(time_s), body
        m.pose.position.z = height / 2
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = 2 * radius
        m.scale.z = height
        m.color = _colour(ROBOT_RGBA)
        out.markers.append(m)
        nose = Marker(ns="robot_heading", id=i, type=Marker.ARROW, action=Marker.ADD, frame_locked=True)
        nose.header = m.header
        nose.pose.position.z = height + 0.002
        nose.pose.orientation.w = 1.0
        nose.scale.x, nose.scale.y, nose.scale.z = radius, 0.006, 0.006
        nose.color = _colour((1.0, 1.0, 1.0, 1.0))
        out.markers.append(nose)
    return out
