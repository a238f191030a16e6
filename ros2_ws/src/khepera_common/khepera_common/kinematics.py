"""Differential-drive kinematics, integrated exactly over a step (constant wheel speeds).

State in, state out: pose arrays of any leading shape (one robot or a batch).
With v = (vl + vr) / 2 and omega = (vr - vl) / L the robot moves on a circular arc; the
chord of that arc has length v dt sin(h) / h with h = omega dt / 2 and points along the
mean heading theta + h. This form has no singularity at omega = 0 (straight line).
"""

from __future__ import annotations

import numpy as np


def arc_factor(half_angle):
    """sin(h) / h, equal to 1 at h = 0 (series below 1e-6 rad, exact to double precision)."""
    h = np.asarray(half_angle, dtype=float)
    small = np.abs(h) < 1e-6
    safe = np.where(small, 1.0, h)
    return np.where(small, 1.0 - h * h / 6.0, np.sin(safe) / safe)


def arc_displacement(theta, v_m_s, omega_rad_s, dt_s):
    """(dx, dy, dtheta) of the exact arc from heading theta over dt_s."""
    dtheta = np.asarray(omega_rad_s, dtype=float) * dt_s
    half = 0.5 * dtheta
    chord = np.asarray(v_m_s, dtype=float) * dt_s * arc_factor(half)
    mean_heading = np.asarray(theta, dtype=float) + half
    return chord * np.cos(mean_heading), chord * np.sin(mean_heading), dtheta


def wheel_twist(left_m_s, right_m_s, wheel_base_m):
    """Wheel rim speeds (m/s) -> (v m/s, omega rad/s)."""
    left = np.asarray(left_m_s, dtype=float)
    right = np.asarray(right_m_s, dtype=float)
    return 0.5 * (left + right), (right - left) / wheel_base_m


def integrate_pose(pose, left_m_s, right_m_s, wheel_base_m, dt_s):
    """pose (..., 3) = (x m, y m, theta rad) -> new pose after dt_s on the exact arc.

    The heading is not wrapped, so that it stays continuous; wrap_angle() it for display.
    """
    pose = np.asarray(pose, dtype=float)
    v, omega = wheel_twist(left_m_s, right_m_s, wheel_base_m)
    dx, dy, dth = arc_displacement(pose[..., 2], v, omega, dt_s)
    return np.stack([pose[..., 0] + dx, pose[..., 1] + dy, pose[..., 2] + dth], axis=-1)


def wrap_angle(theta):
    """Angle(s) into [-pi, pi)."""
    return (np.asarray(theta, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def scale_to_limit(left, right, limit):
    """Scale both wheel speeds by one factor so that neither exceeds +-limit.

    Used for cmd_vel: clipping each wheel on its own would turn (0.5 m/s, 1 rad/s) into
    (20, 20), straight ahead. One common factor keeps the ratio of the wheels, so the
    curvature omega / v (the path's shape) is kept; v and omega both shrink by the factor.
    Returns (left, right, factor) with factor in (0, 1]."""
    biggest = max(abs(float(left)), abs(float(right)))
    if biggest <= limit or biggest == 0.0:
        return float(left), float(right), 1.0
    factor = float(limit) / biggest
    clip = lambda x: min(max(x * factor, -float(limit)), float(limit))  # noqa: E731  (no ulp over)
    return clip(float(left)), clip(float(right)), factor
