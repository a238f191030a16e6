"""Wheel odometry from Khepera II encoder counts (H command), pure.

State in, state out: `OdometryState` holds the last counts and the pose; `update()`
returns the new state. Between two readings the wheels are taken to turn at constant
speed, so the robot moves on the exact arc (khepera_sim.kinematics, the simulator's own
integrator): pose, then twist = displacement / elapsed time.

A jump no wheel can make (more than `max_pulses_per_s` times the elapsed time, e.g. the
robot was reset and its counters restarted from 0, or the counters wrapped) re-baselines
the counts without moving the pose; update() says so in `jumped`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from khepera_sim.kinematics import integrate_pose
from khepera_sim.model import DEFAULT_MODEL

# 127 units = 127 pulses / 10 ms = 12 700 pulses/s is the robot's top speed; allow 2x.
MAX_PULSES_PER_S = 2.0 * DEFAULT_MODEL.protocol_speed_limit / DEFAULT_MODEL.pulse_period_s
JUMP_MARGIN_PULSES = 200


@dataclass(frozen=True)
class OdometryState:
    counts: tuple | None = None           # last (left, right) pulses; None before the first reading
    time_s: float | None = None
    pose: tuple = (0.0, 0.0, 0.0)         # x m, y m, theta rad (unwrapped), frame odom
    twist: tuple = (0.0, 0.0)             # v m/s, omega rad/s, body frame


@dataclass(frozen=True)
class OdometryUpdate:
    state: OdometryState
    jumped: bool = False
    delta_pulses: tuple = (0, 0)


def update(state: OdometryState, counts, time_s: float, pulse_m: float = DEFAULT_MODEL.pulse_m,
           wheel_base_m: float = DEFAULT_MODEL.wheel_base_m,
           max_pulses_per_s: float = MAX_PULSES_PER_S) -> OdometryUpdate:
    """New state after reading encoder `counts` (left, right pulses) at time_s (s)."""
    counts = (int(counts[0]), int(counts[1]))
    if state.counts is None:
        return OdometryUpdate(OdometryState(counts, time_s, state.pose, (0.0, 0.0)))
    dl, dr = counts[0] - state.counts[0], counts[1] - state.counts[1]
    dt = time_s - state.time_s
    limit = max_pulses_per_s * max(dt, 0.0) + JUMP_MARGIN_PULSES
    if abs(dl) > limit or abs(dr) > limit:
        return OdometryUpdate(OdometryState(counts, time_s, state.pose, (0.0, 0.0)), jumped=True,
                              delta_pulses=(dl, dr))
    # integrate_pose takes speeds and a duration: wheel travel over a unit time is the same arc.
    pose = integrate_pose(np.asarray(state.pose), dl * pulse_m, dr * pulse_m, wheel_base_m, 1.0)
    if dt > 0:
        v = 0.5 * (dl + dr) * pulse_m / dt
        omega = (dr - dl) * pulse_m / wheel_base_m / dt
    else:
        v, omega = state.twist
    return OdometryUpdate(OdometryState(counts, time_s, tuple(float(p) for p in pose), (float(v), float(omega))),
                          delta_pulses=(dl, dr))


def rebaseline(state: OdometryState) -> OdometryState:
    """Forget the last counts (after a reconnect), keep the pose."""
    return OdometryState(None, None, state.pose, (0.0, 0.0))
