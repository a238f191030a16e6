"""Wheel disturbances of chapter 3 (section 3.1.1): calibration, wear, isolated kicks.

The disturbance acts between the wheel and the floor (a wheel of another diameter, a
worn tyre, a slide), so the executed rim speed differs from the command while the
encoders still count the commanded rotation, as on the real robot (whose motor PID
tracks the encoder speed): wheel odometry can't see it, a compass or landmark can.

State in, state out: pure functions of (disturbance, time, draws).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from statistics import NormalDist

import numpy as np

KICK_DRAWS_PER_STEP = 3  # standard normals per robot per step: trigger, heading, slide


@dataclass(frozen=True)
class Disturbance:
    """Parameters (all default to no disturbance).

    offset_left_units, offset_right_units: constant speed offset added to each wheel's
        command, speed units (thesis Table 3.3: -1 on one wheel).
    wear_left_units, wear_right_units: offset each wheel's wear reaches at its threshold,
        speed units (negative: the wheel gets slower). Wear grows logarithmically,
        w(t) = W * min(1, ln(1 + t/tau) / ln(1 + T/tau)), reaching W at t = T exactly
        (thesis 3.6.2: "logarithmic ... to reach a threshold in a finite time").
    wear_tau_s: the log's time constant; wear_time_to_threshold_s: T.
    kick_rate_hz: mean rate of isolated kicks/slides (Poisson, from the seeded rng).
    kick_heading_sd_rad, kick_slide_sd_m: size of a kick: a heading jump and a sideways
        slide drawn from N(0, sd).
    """

    offset_left_units: float = 0.0
    offset_right_units: float = 0.0
    wear_left_units: float = 0.0
    wear_right_units: float = 0.0
    wear_tau_s: float = 10.0
    wear_time_to_threshold_s: float = 100.0
    kick_rate_hz: float = 0.0
    kick_heading_sd_rad: float = 0.2
    kick_slide_sd_m: float = 0.005

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"disturbance {name} must be a finite number, got {value!r}")
        for name in ("wear_tau_s", "wear_time_to_threshold_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"disturbance {name} must be > 0, got {getattr(self, name)!r}")
        for name in ("kick_rate_hz", "kick_heading_sd_rad", "kick_slide_sd_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"disturbance {name} must be >= 0, got {getattr(self, name)!r}")

    def with_changes(self, **changes) -> "Disturbance":
        return replace(self, **changes)

    @property
    def has_kicks(self) -> bool:
        return self.kick_rate_hz > 0


def wear_fraction(d: Disturbance, time_s):
    """Fraction (0..1) of the wear threshold reached at time_s (array)."""
    t = np.maximum(np.asarray(time_s, dtype=float), 0.0)
    return np.minimum(1.0, np.log1p(t / d.wear_tau_s) / math.log1p(d.wear_time_to_threshold_s / d.wear_tau_s))


def wheel_offsets_units(d: Disturbance, time_s):
    """(left, right) speed offsets at time_s, speed units: calibration plus wear."""
    f = wear_fraction(d, time_s)
    return d.offset_left_units + d.wear_left_units * f, d.offset_right_units + d.wear_right_units * f


def kick_threshold(d: Disturbance, dt_s: float) -> float:
    """|z| above which a standard normal triggers a kick: P(|z| > k) = rate * dt."""
    p = min(d.kick_rate_hz * dt_s, 1.0)
    if p <= 0:
        return math.inf
    if p >= 1:
        return 0.0
    return NormalDist().inv_cdf(1.0 - p / 2.0)


def kick_from_draws(d: Disturbance, dt_s: float, theta, draws):
    """(dx, dy, dtheta) of this step's kick from KICK_DRAWS_PER_STEP standard normals (..., 3).

    The slide is sideways to the heading theta; zero where no kick triggers."""
    draws = np.asarray(draws, dtype=float)
    fire = np.abs(draws[..., 0]) > kick_threshold(d, dt_s)
    dtheta = np.where(fire, d.kick_heading_sd_rad * draws[..., 1], 0.0)
    slide = np.where(fire, d.kick_slide_sd_m * draws[..., 2], 0.0)
    theta = np.asarray(theta, dtype=float)
    return -slide * np.sin(theta), slide * np.cos(theta), dtheta
