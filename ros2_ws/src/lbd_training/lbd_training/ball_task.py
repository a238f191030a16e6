"""What "reached the ball" means in task 2 (§4.5: find the red ball, reach it, "stop in
front of the target"), in one place: the closed-loop evaluation judges success by it and
the scripted teacher stops by it (pure numpy, no ROS).

*The thesis gives no tolerance. Reached = the robot's edge within REACH_GAP_M of the
ball's and the ball within REACH_BEARING_RAD of the heading ("in front").
"""

from __future__ import annotations

import numpy as np

from khepera_common.ir_sensor import reflected_value
from khepera_common.model import DEFAULT_MODEL, DEFAULT_NOISE

REACH_GAP_M = 0.015  # edge to edge, m
REACH_BEARING_RAD = 0.6  # 34 degrees either side of the heading


def gap_and_bearing(pose, ball_xy, ball_radius_m: float, body_radius_m: float = DEFAULT_MODEL.body_radius_m):
    """(edge-to-edge gap m, bearing of the ball from the heading rad in [-pi, pi))."""
    dx, dy = ball_xy[0] - pose[0], ball_xy[1] - pose[1]
    gap = float(np.hypot(dx, dy)) - body_radius_m - ball_radius_m
    bearing = (float(np.arctan2(dy, dx)) - pose[2] + np.pi) % (2 * np.pi) - np.pi
    return gap, bearing


def reached(pose, ball_xy, ball_radius_m: float, body_radius_m: float = DEFAULT_MODEL.body_radius_m) -> bool:
    gap, bearing = gap_and_bearing(pose, ball_xy, ball_radius_m, body_radius_m)
    return gap <= REACH_GAP_M and abs(bearing) <= REACH_BEARING_RAD


def stop_reading(gap_m: float = REACH_GAP_M, noise_sd: float = DEFAULT_NOISE.ir_sd) -> float:
    """The front IR reading at which the teacher stops: the noise-free reading of an
    obstacle gap_m from the sensor, plus 3 noise sd so that noise alone rarely stops it
    short. A front sensor sits on the body edge, so its distance to the ball is never less
    than the edge-to-edge gap: a reading this high means gap <= gap_m (the manual's
    curve falls with distance)."""
    return float(reflected_value(gap_m)) + 3.0 * noise_sd
