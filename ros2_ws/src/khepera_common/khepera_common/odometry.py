"""Wheel odometry from encoder counts (the robot's H command), state in, state out.

Between two readings each wheel rolled pulses * pulse_m; with constant speeds over the
interval the pose moves on the exact arc (kinematics.integrate_pose). Counts are 32-bit
on the robot: deltas are unwrapped modulo 2**32 so a wrap-around is not a jump.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinematics import integrate_pose
from .model import DEFAULT_MODEL, KheperaModel

COUNTER_MODULUS = 2**32


@dataclass(frozen=True)
class OdometryState:
    pose: tuple = (0.0, 0.0, 0.0)  # x m, y m, theta rad in the odom frame
    encoders: tuple | None = None  # last counts (left, right), None before the first
    twist: tuple = (0.0, 0.0)  # v m/s, omega rad/s over the last interval


def counter_delta(new: int, old: int) -> int:
    """Signed difference of two 32-bit counter readings."""
    d = (int(new) - int(old)) % COUNTER_MODULUS
    return d - COUNTER_MODULUS if d >= COUNTER_MODULUS // 2 else d


def odometry_step(state: OdometryState, encoders, dt_s: float, model: KheperaModel = DEFAULT_MODEL) -> OdometryState:
    """New state after a reading `encoders` (left, right pulses) taken dt_s after the last."""
    encoders = (int(encoders[0]), int(encoders[1]))
    if state.encoders is None:
        return OdometryState(state.pose, encoders, (0.0, 0.0))
    if dt_s <= 0:
        raise ValueError(f"odometry interval must be > 0 s, got {dt_s!r}")
    dl = counter_delta(encoders[0], state.encoders[0]) * model.pulse_m
    dr = counter_delta(encoders[1], state.encoders[1]) * model.pulse_m
    pose = integrate_pose(np.array(state.pose), dl / dt_s, dr / dt_s, model.wheel_base_m, dt_s)
    v, omega = 0.5 * (dl + dr) / dt_s, (dr - dl) / (model.wheel_base_m * dt_s)
    return OdometryState(tuple(float(p) for p in pose), encoders, (v, omega))
