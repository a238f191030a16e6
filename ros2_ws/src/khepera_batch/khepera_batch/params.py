"""Model, noise, IR geometry and disturbances as the flat arrays the kernels take."""

from __future__ import annotations

import math
import numpy as np

from khepera_common.disturbances import Disturbance, kick_threshold
from khepera_common.model import KheperaModel, NoiseModel
from khepera_common.profiles import COMMAND_MODE_CODE, ProfileError
from khepera_common.model import CONTACT_TOLERANCE_M
from . import kernels as K


def model_constants(
    model: KheperaModel,
    noise: NoiseModel,
    speed_limit_units: float,
    control_period_s: float,
    substeps: int,
    command_mode: str = "rint",
    coverage_radius_m: float = 0.0,
) -> np.ndarray:
    """mc (MC_SIZE,) float64, indices kernels.MC_*. command_mode: profiles.COMMAND_MODES;
    coverage_radius_m: 0 counts the cell of the robot centre, > 0 every cell the disc of
    that radius overlaps."""
    if command_mode not in COMMAND_MODE_CODE:
        raise ProfileError(f"command_mode must be one of {tuple(COMMAND_MODE_CODE)}, got {command_mode!r}")
    if not (coverage_radius_m >= 0 and math.isfinite(coverage_radius_m)):
        raise ValueError(f"coverage_radius_m must be a finite number >= 0, got {coverage_radius_m!r}")
    if not (isinstance(speed_limit_units, (int, float)) and 0 < speed_limit_units <= model.protocol_speed_limit):
        raise ValueError(f"speed limit must be in (0, {model.protocol_speed_limit}] units, got {speed_limit_units!r}")
    if not (control_period_s > 0 and math.isfinite(control_period_s)) or int(substeps) < 1:
        raise ValueError(f"control_period_s must be > 0 and substeps >= 1, got {control_period_s}, {substeps}")
    mc = np.zeros(K.MC_SIZE)
    mc[K.MC_RADIUS] = model.body_radius_m
    mc[K.MC_WHEEL_BASE] = model.wheel_base_m
    mc[K.MC_SPEED_UNIT] = model.speed_unit_m_s
    mc[K.MC_DT] = control_period_s
    mc[K.MC_SUBSTEPS] = int(substeps)
    mc[K.MC_PULSE_FACTOR] = control_period_s / model.pulse_period_s  # model.pulses_per_step
    mc[K.MC_IR_RANGE] = model.ir_range_m
    mc[K.MC_IR_FLOOR] = noise.ir_floor
    mc[K.MC_IR_SD] = noise.ir_sd
    mc[K.MC_WHEEL_SD] = noise.wheel_sd_units
    mc[K.MC_SPEED_LIMIT] = float(speed_limit_units)
    mc[K.MC_IR_MAX] = model.ir_max_value
    mc[K.MC_TOL] = CONTACT_TOLERANCE_M
    mc[K.MC_COMMAND_MODE] = COMMAND_MODE_CODE[command_mode]
    mc[K.MC_COVER_R] = float(coverage_radius_m)
    return mc


def ir_geometry(model: KheperaModel) -> tuple:
    """irg: cos/sin of sensor angles (8, 2) and of angle + ray offset (8, n_rays, 2), and
    the IR curve (distances m, values) as arrays."""
    a = np.asarray(model.ir_angles_rad, dtype=float)
    rays = a[:, None] + np.asarray(model.ir_ray_offsets_rad, dtype=float)[None, :]
    sensor_cs = np.ascontiguousarray(np.stack([np.cos(a), np.sin(a)], axis=-1))
    ray_cs = np.ascontiguousarray(np.stack([np.cos(rays), np.sin(rays)], axis=-1))
    curve_x = np.asarray(model.ir_curve_distance_m, dtype=float)
    curve_y = np.asarray(model.ir_curve_value, dtype=float)
    if np.any(np.diff(curve_x) <= 0):
        raise ValueError("the IR curve's distances must increase")
    return sensor_cs, ray_cs, curve_x, curve_y


def disturbance_params(disturbance, n_robots: int, control_period_s: float) -> np.ndarray:
    """dp (B, DP_SIZE) from None, one Disturbance for all, or a sequence of B."""
    if disturbance is None or isinstance(disturbance, Disturbance):
        ds = [disturbance or Disturbance()] * n_robots
    else:
        ds = list(disturbance)
        if len(ds) != n_robots:
            raise ValueError(f"{len(ds)} disturbances given for {n_robots} robots")
    dp = np.zeros((n_robots, K.DP_SIZE))
    rows = {}  # robots usually share a few Disturbance objects
    for b, d in enumerate(ds):
        if not isinstance(d, Disturbance):
            raise ValueError(f"disturbance of robot {b} must be a Disturbance, got {type(d).__name__}")
        if id(d) not in rows:
            rows[id(d)] = _disturbance_row(d, control_period_s)
        dp[b] = rows[id(d)]
    return dp


def _disturbance_row(d: Disturbance, control_period_s: float) -> np.ndarray:
    row = np.zeros(K.DP_SIZE)
    row[K.DP_OFF_L], row[K.DP_OFF_R] = d.offset_left_units, d.offset_right_units
    row[K.DP_WEAR_L], row[K.DP_WEAR_R] = d.wear_left_units, d.wear_right_units
    row[K.DP_TAU], row[K.DP_T_THR] = d.wear_tau_s, d.wear_time_to_threshold_s
    row[K.DP_KICK_THR] = kick_threshold(d, control_period_s)
    row[K.DP_KICK_HEADING_SD], row[K.DP_KICK_SLIDE_SD] = d.kick_heading_sd_rad, d.kick_slide_sd_m
    row[K.DP_HAS_KICKS] = 1.0 if d.has_kicks else 0.0
    return row
