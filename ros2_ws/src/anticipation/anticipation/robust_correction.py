"""A robust correction mode beside Algorithm 3.1 (correction.py, the `thesis` mode, kept as
printed): a pure state-in/state-out step for one robot and the same rule for B robots.

Algorithm 3.1 integrates the sign of the heading error into two alphas that only grow and
are clamped to [0, 1] speed unit. That undoes the one-unit loss it was written for, and
nothing more: a larger loss outruns the clamp, wear makes alpha over-shoot with no way
back, and a wheel already at the speed limit cannot be raised, so the error stays and
alpha runs to its clamp. This mode keeps the thesis' inputs (the heading change observed
over the last step, the anticipation module's prediction for the last DESIRED command)
and its output (desired command + per-wheel additions, alpha >= 0 on the slow wheel),
and changes four things (anticipation README, "The robust correction mode"):

1. A two-sided estimate of the wheel loss. With g the heading change per step of one
   speed unit of wheel difference, u = (observed - predicted) / g is how many units the
   executed wheel difference (right - left) exceeded the desired one. This module knows
   what it added itself last step (`shift`: corrected minus desired difference, alpha,
   heading term and saturation scaling together), so u - shift measures the disturbance
   d = (right offset - left offset) directly, whatever alpha is. The net correction
   n = alpha_right - alpha_left follows -d by n <- n - k (u - shift + n): it moves both
   ways, so an over-shoot is taken back and a healed wheel returns alpha to 0.
2. Wear tracking: k = max(1 / count, gain_min), count = the updates so far. The first
   update cancels the whole measured loss at once (k = 1); later ones average the
   measurement noise (the robot's rounding of fractional commands, +-0.5 unit per wheel)
   as a running mean would, but never below gain_min, the forgetting floor that lets n
   follow a loss that keeps growing (lag = growth per step / gain_min).
3. A range sized to the loss: |n| <= alpha_range speed units (default 10, half the speed
   range), not [0, 1]. n > 0 raises the right wheel by n, n < 0 the left one by -n.
4. Saturation-aware application and the heading lost meanwhile. The step that reveals a
   loss has already turned the robot; heading_dev integrates the heading the robot has
   drifted from the path the controller asked for, and a term rho = -heading_gain *
   heading_dev / g speed units (one wheel raised: +rho right to turn left, -rho left to
   turn right, |rho| <= alpha_range) steers it back. When a wheel of desired + rho + alpha
   would pass +-speed_limit, both wheels of desired + rho are scaled by the one factor
   c <= 1 that brings it to the limit: the commanded curvature (left : right) holds and
   only the speed drops. On a straight command this is exactly taking the difference
   from the other wheel. The heading the robot then should follow advances by c times
   the desired turn per step (the same path, slower), and heading_dev counts only the
   departure from that.
   speed_limit is the robot's, not the controller's: the controllers' outputs span +-20
   units (§3.3.4) and the Khepera II's motors take +-127, so by default a wheel may reach
   20 + alpha_range (ROBUST_SPEED_LIMIT_UNITS), and a wheel at 20 that lost up to
   alpha_range units runs at its commanded speed again. Held at +-20, every champion
   (one wheel at +-20 in 95-99 % of steps) would be slowed by the loss, and its collision
   rate would no longer be the undisturbed one (khepera_experiments' ch3_sweep).

No rounding here (as in correction.py): the robot rounds the float command it executes.
The eps threshold of the thesis stays: a residual |u - shift + n| * g at or below eps
leaves n unchanged, so an undisturbed robot keeps n = 0 and its commands unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .correction import EPSILON_RAD, SPEED_LIMIT_UNITS, unit_heading_rad

ALPHA_RANGE_UNITS = 10.0  # point 3: half the speed range
GAIN_MIN = 0.1  # point 2: forgetting floor of the loss estimate
HEADING_GAIN = 1.0  # point 4: fraction of the heading drift steered back per step
ROBUST_SPEED_LIMIT_UNITS = SPEED_LIMIT_UNITS + ALPHA_RANGE_UNITS  # point 4: the controllers' +-20 + alpha's range


@dataclass(frozen=True)
class RobustParams:
    """Settings of the robust mode. Units: epsilon and unit_heading rad per control step;
    alpha_range and speed_limit speed units; gain_min and heading_gain dimensionless."""

    epsilon: float = EPSILON_RAD
    unit_heading: float = unit_heading_rad()
    speed_limit: float = ROBUST_SPEED_LIMIT_UNITS
    alpha_range: float = ALPHA_RANGE_UNITS
    gain_min: float = GAIN_MIN
    heading_gain: float = HEADING_GAIN

    def __post_init__(self):
        for name in ("epsilon", "unit_heading", "speed_limit", "alpha_range", "gain_min", "heading_gain"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"robust correction {name} must be a finite number >= 0, got {v!r}")
        if self.unit_heading <= 0 or self.speed_limit <= 0:
            raise ValueError(
                f"robust correction unit_heading and speed_limit must be > 0, got "
                f"{self.unit_heading!r}, {self.speed_limit!r}"
            )
        if self.alpha_range > self.speed_limit:
            raise ValueError(
                f"robust correction alpha_range ({self.alpha_range!r}) must not exceed speed_limit "
                f"({self.speed_limit!r})"
            )
        if not 0 < self.gain_min <= 1 or self.heading_gain > 1:
            raise ValueError(
                f"robust correction gain_min must be in (0, 1] and heading_gain in [0, 1], got "
                f"{self.gain_min!r}, {self.heading_gain!r}"
            )


@dataclass(frozen=True)
class RobustState:
    """offset: n = alpha_right - alpha_left, speed units; heading_dev: the heading drifted
    from the commanded path, rad CCW; count: updates of n so far; shift, ref: what the last
    command added to the desired wheel difference (all of it; and the part meant to change
    the heading: the saturation slow-down), speed units, NaN before the first command;
    error: observed - predicted of the last step, rad (NaN: none); updated: n changed."""

    offset: float = 0.0
    heading_dev: float = 0.0
    count: int = 0
    shift: float = math.nan
    ref: float = math.nan
    error: float = math.nan
    updated: bool = False

    @property
    def alpha_left(self) -> float:
        return -self.offset if self.offset < 0 else 0.0

    @property
    def alpha_right(self) -> float:
        return self.offset if self.offset > 0 else 0.0


def from_alphas(alpha_left: float = 0.0, alpha_right: float = 0.0) -> RobustState:
    """The state that starts with these additions (node parameters alpha_left/right)."""
    return RobustState(offset=float(alpha_right) - float(alpha_left))


def _clamp(x, lo, hi):
    return lo if x < lo else hi if x > hi else x


def _scale_to_limit(t: float, a: float, lim: float) -> float:
    """Largest c <= 1 with |c t + a| <= lim, for alpha a in [0, lim]."""
    if t > 0:
        return (lim - a) / t
    if t < 0:
        return (lim + a) / -t
    return 1.0


def apply_correction(desired_lr, offset: float, rho: float, limit: float):
    """Point 4: desired (left, right) + heading term rho + per-wheel alpha from offset,
    scaled to the limit. Returns ((left, right), shift, ref) in speed units."""
    left, right = float(desired_lr[0]), float(desired_lr[1])
    a_l, a_r = (0.0, offset) if offset > 0 else (-offset, 0.0)
    t_l, t_r = (left, right + rho) if rho > 0 else (left - rho, right)
    c = max(0.0, min(1.0, _scale_to_limit(t_l, a_l, limit), _scale_to_limit(t_r, a_r, limit)))
    cl, cr = _clamp(c * t_l + a_l, -limit, limit), _clamp(c * t_r + a_r, -limit, limit)
    diff = right - left
    return (cl, cr), (cr - cl) - diff, (c - 1.0) * diff


def robust_step(state: RobustState, desired_lr, observed, predicted, params: RobustParams = RobustParams()):
    """One step of the robust mode for one robot; the signature of correction_step.

    desired_lr: the controller's (left, right) command, speed units; observed: heading
    change over the last step, rad CCW (None/NaN: none); predicted: the prediction for
    the last desired command, rad (None/NaN: none). Returns (state', (left, right)): the
    corrected command, floats within +-speed_limit.
    """
    left, right = float(desired_lr[0]), float(desired_lr[1])
    if not (math.isfinite(left) and math.isfinite(right)):
        raise ValueError(f"desired command must be finite, got ({left!r}, {right!r})")
    g, n, h, count = params.unit_heading, state.offset, state.heading_dev, state.count
    error, updated = math.nan, False
    if observed is not None and predicted is not None:
        error = float(observed) - float(predicted)
        if not math.isfinite(error):
            error = math.nan
    if error == error and state.shift == state.shift:  # both not NaN
        u = error / g
        residual = u - state.shift + n  # units of loss alpha has not cancelled
        if abs(residual) * g > params.epsilon:
            count += 1
            n = _clamp(n - max(1.0 / count, params.gain_min) * residual, -params.alpha_range, params.alpha_range)
            updated = True
        h += g * (u - state.ref)
    rho = _clamp(-params.heading_gain * h / g, -params.alpha_range, params.alpha_range)
    cmd, shift, ref = apply_correction((left, right), n, rho, params.speed_limit)
    return RobustState(offset=n, heading_dev=h, count=count, shift=shift, ref=ref, error=error, updated=updated), cmd


# --- B robots at once (the batch engine) -----------------------------------------------
@dataclass(frozen=True)
class RobustBatchState:
    """RobustState's fields for B robots, arrays (B,) (count int64)."""

    offset: np.ndarray
    heading_dev: np.ndarray
    count: np.ndarray
    shift: np.ndarray
    ref: np.ndarray

    @classmethod
    def zeros(cls, n_robots: int) -> "RobustBatchState":
        return cls(
            np.zeros(n_robots),
            np.zeros(n_robots),
            np.zeros(n_robots, dtype=np.int64),
            np.full(n_robots, np.nan),
            np.full(n_robots, np.nan),
        )

    @property
    def alpha(self) -> np.ndarray:
        """(B, 2) [alpha_left, alpha_right], speed units."""
        return np.stack([np.maximum(-self.offset, 0.0), np.maximum(self.offset, 0.0)], axis=1)

    def robot(self, b: int) -> RobustState:
        return RobustState(
            offset=float(self.offset[b]),
            heading_dev=float(self.heading_dev[b]),
            count=int(self.count[b]),
            shift=float(self.shift[b]),
            ref=float(self.ref[b]),
        )


def _scale_to_limit_batch(t, a, lim):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(t > 0, (lim - a) / t, np.where(t < 0, (lim + a) / -t, 1.0))


def robust_step_batch(state: RobustBatchState, desired, observed, predicted, params: RobustParams = RobustParams()):
    """robust_step for B robots: desired (B, 2), observed and predicted (B,) (NaN: none).
    Returns (state', corrected (B, 2), error (B,)); the inputs are not modified."""
    desired = np.asarray(desired, dtype=float)
    observed, predicted = np.asarray(observed, dtype=float), np.asarray(predicted, dtype=float)
    B = len(state.offset)
    if desired.shape != (B, 2) or observed.shape != (B,) or predicted.shape != (B,):
        raise ValueError(
            f"need desired (B, 2) and observed/predicted (B,) for B = {B}, got {desired.shape}, "
            f"{observed.shape}, {predicted.shape}"
        )
    if not np.isfinite(desired).all():
        raise ValueError("desired commands must be finite")
    g, lim, arange = params.unit_heading, params.speed_limit, params.alpha_range
    error = observed - predicted
    seen = np.isfinite(error) & ~np.isnan(state.shift)
    u = np.where(seen, error, 0.0) / g
    residual = np.where(seen, u - state.shift + state.offset, 0.0)
    fire = seen & (np.abs(residual) * g > params.epsilon)
    count = state.count + fire
    k = np.maximum(1.0 / np.maximum(count, 1), params.gain_min)
    n = np.where(fire, np.clip(state.offset - k * residual, -arange, arange), state.offset)
    h = np.where(seen, state.heading_dev + g * (u - np.where(seen, state.ref, 0.0)), state.heading_dev)
    rho = np.clip(-params.heading_gain * h / g, -arange, arange)
    left, right = desired[:, 0], desired[:, 1]
    a_l, a_r = np.maximum(-n, 0.0), np.maximum(n, 0.0)
    t_l, t_r = np.where(rho > 0, left, left - rho), np.where(rho > 0, right + rho, right)
    c = np.clip(np.minimum(_scale_to_limit_batch(t_l, a_l, lim), _scale_to_limit_batch(t_r, a_r, lim)), 0.0, 1.0)
    corrected = np.clip(np.stack([c * t_l + a_l, c * t_r + a_r], axis=1), -lim, lim)
    diff = right - left
    new = RobustBatchState(
        offset=n, heading_dev=h, count=count, shift=(corrected[:, 1] - corrected[:, 0]) - diff, ref=(c - 1.0) * diff
    )
    return new, corrected, np.where(np.isfinite(error), error, np.nan)
