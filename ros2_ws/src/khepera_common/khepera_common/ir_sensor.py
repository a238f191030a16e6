"""The Khepera II infra-red proximity sensor: value-distance curve, noise, inverse curve.

Reading model (choices documented in the README):
  reflected(d) = piecewise-linear interpolation of the manual's curve (section 3.1.8),
                 1023 closer than 8 mm, 0 beyond its last point (100 mm);
  value        = clip(round(max(reflected(d) * reflectivity, floor) + N(0, sd)), 0, 1023).
The floor is the reading with nothing in range (manual: about 100).
Each sensor samples its ~30 degree aperture with three rays and keeps the strongest.
"""

from __future__ import annotations

import numpy as np

from .model import DEFAULT_MODEL, KheperaModel


def reflected_value(distance_m, model: KheperaModel = DEFAULT_MODEL):
    """Noise-free reflected value for an obstacle at distance_m (array), before the floor."""
    d = np.asarray(distance_m, dtype=float)
    return np.interp(d, model.ir_curve_distance_m, model.ir_curve_value, left=float(model.ir_max_value), right=0.0)


def reading_from_distance(
    distance_m, floor, noise_sd, normal_draws=None, model: KheperaModel = DEFAULT_MODEL, reflectivity=1.0
):
    """Integer readings (uint16) for distances (..., 8); normal_draws: standard normals, same shape."""
    value = np.maximum(reflected_value(distance_m, model) * reflectivity, floor)
    if normal_draws is not None and noise_sd > 0:
        value = value + noise_sd * np.asarray(normal_draws, dtype=float)
    return np.clip(np.rint(value), 0, model.ir_max_value).astype(np.uint16)


def distance_from_reading(raw, floor, model: KheperaModel = DEFAULT_MODEL):
    """Calibrated range in metres for raw readings: the curve inverted; inf at or below the floor."""
    raw = np.asarray(raw, dtype=float)
    values = np.asarray(model.ir_curve_value)[::-1]  # increasing, for np.interp
    distances = np.asarray(model.ir_curve_distance_m)[::-1]
    d = np.interp(raw, values, distances)
    return np.where(raw <= floor, np.inf, d)
