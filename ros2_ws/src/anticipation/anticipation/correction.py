"""The correction module of thesis §3.2.2, Algorithm 3.1, as a pure state-in/state-out step.

Algorithm 3.1 as printed (the Require line lists desiredMotor_right twice):

    vA = abs(diff(vs, va));  vD = sign(diff(vs, va))
    if vA > eps:
        if vD < 0: alpha_left  += a_s * sigma(vA)
        else:      alpha_right += a_s * sigma(vA)
    correctedMotor_right = desiredMotor_right + alpha_right
    correctedMotor_left  = desiredMotor_left  + alpha_left

with vs the heading change observed over the last step, va the one the anticipation
module predicted, alpha_left and alpha_right constrained to [0, 1] and initialised at 0
(§3.3.4), eps = 1e-4 (§3.6.1) and a_s = 0.2 or 1 (Figs. 3.9, 3.10). The thesis leaves
five things open (doc/thesis.md, "Algorithm 3.1"); this module settles them as follows.

1. Sign, against our counter-clockwise-positive heading change (REP-103, the
   `R/heading_change` topic). A slower left wheel turns the robot LEFT, i.e. the observed
   change is larger (more counter-clockwise) than the predicted one. The printed rule
   raises alpha_left when vD < 0, so diff(vs, va) must be negative in that case: the
   thesis' angles are clockwise-positive (a compass bearing, the Java screen frame of
   its simulator). In our frame that is diff = va - vs = predicted - observed. We keep
   `error = observed - predicted` (what AnticipationState publishes) and raise
   alpha_left when error > eps, alpha_right when error < -eps. Used as printed with
   diff = vs - va on CCW angles the rule would speed up the wheel that is already fast.

2. alpha's unit: speed units (1 unit = 8 mm/s, the thesis' integer motor values in
   [-20, 20]), clamped to [0, 1]. One unit is exactly the size of the §3.6.1 calibration
   disturbance ("a motor control value in [-20:20] to which is substracted 1"), so the
   clamp is just enough to undo it; the other reading (normalised outputs, 1 = 20 units)
   would allow a correction of 20 units, a full-speed turn, from one noisy step.

3. sigma: not defined in the thesis. Default "unit": sigma(vA) = min(1, vA / g), with g
   the heading change per step caused by ONE speed unit of wheel-speed difference
   (g = speed_unit_m_s * control_period_s / wheel_base_m = 0.0151 rad at 8 mm/s, 0.1 s,
   53 mm). This is the "normalisation" §3.2.2 asks for ("All presented parameters are
   normalised"): it turns the heading error (rad/step) into the speed units alpha lives
   in, so a_s = 1 cancels a one-unit wheel loss in one step ("quick adaptation", Fig. 3.9
   right) and a_s = 0.2 in a few (Fig. 3.9 left, Fig. 3.10), and the error then falls
   below eps and stays there (Fig. 3.10) instead of alpha jumping by >= a_s / 2 at every
   noisy step as a logistic sigmoid would. The min(1, .) caps one step at a_s, as a
   squashing function would. The alternatives are selectable for experiments:
   "identity" (vA in rad), "tanh" (tanh(vA / g)), "logistic" (1 / (1 + exp(-vA))).

4. Order within a step t: the observed change vs_t (over the step that executed the
   previous command) and the prediction va_t for that step update alpha FIRST; the
   controller's desired command A_t for the current sensors is then corrected with the
   updated alpha: A*_t = A_t + alpha_t. The algorithm is printed in this order, and it
   lets the newest error act on the very next command. A step with no observation or no
   prediction (the first step, a lost message: pass None or NaN) leaves alpha as it is
   and still corrects the command with it.

5. Rounding: none here. The corrected command is a float (WheelSpeeds is float64 for
   this reason), clamped to +-speed_limit; the robot, simulated or real, rounds it as it
   executes it, exactly as it would round an uncorrected command. With alpha in speed
   units the correction of a one-unit loss reaches >= 0.5 and survives that rounding;
   a profile that executes floating-point commands (§3.3.4) sees the fractional alpha.

Monotone alpha (ambiguity 6): as printed there is no decrease branch; alpha only grows
and the [0, 1] clamp bounds it. Noise above eps therefore pushes both alphas up over
time; keep the heading noise below eps (or raise eps) for long runs.

What va predicts is the caller's choice (see predictor.py): the heading change of the
DESIRED command (the pipeline's default) makes this an integral controller whose error
goes to zero once alpha cancels the disturbance (Fig. 3.10); the prediction for the
EXECUTED command stays off by the disturbance itself, so alpha then runs to its clamp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from khepera_common.model import CONTROL_PERIOD_S, DEFAULT_MODEL, KheperaModel

EPSILON_RAD = 1e-4  # §3.6.1 p.61: the threshold eps
ALPHA_MIN, ALPHA_MAX = 0.0, 1.0  # §3.2.2: alpha constrained within [0, 1] (speed units, see 2.)
SPEED_LIMIT_UNITS = 20.0  # §3.3.4: motor values in [-20, 20]
SIGMAS = ("unit", "identity", "tanh", "logistic")


def unit_heading_rad(model: KheperaModel = DEFAULT_MODEL, control_period_s: float = CONTROL_PERIOD_S) -> float:
    """Heading change over one control step of a one-speed-unit wheel-speed difference, rad."""
    return model.speed_unit_m_s * control_period_s / model.wheel_base_m


@dataclass(frozen=True)
class CorrectionParams:
    """Settings of Algorithm 3.1. Units: eps and unit_heading in rad per control step,
    a_s dimensionless, alpha and speed_limit in speed units."""

    a_s: float = 1.0
    epsilon: float = EPSILON_RAD
    sigma: str = "unit"
    unit_heading: float = unit_heading_rad()
    speed_limit: float = SPEED_LIMIT_UNITS

    def __post_init__(self):
        for name in ("a_s", "epsilon", "unit_heading", "speed_limit"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"correction {name} must be a finite number >= 0, got {v!r}")
        if self.unit_heading <= 0 or self.speed_limit <= 0:
            raise ValueError(
                f"correction unit_heading and speed_limit must be > 0, got "
                f"{self.unit_heading!r}, {self.speed_limit!r}"
            )
        if self.sigma not in SIGMAS:
            raise ValueError(f"correction sigma must be one of {SIGMAS}, got {self.sigma!r}")


@dataclass(frozen=True)
class CorrectionState:
    """alpha_left, alpha_right: the additive calibrations, speed units in [0, 1].
    error: observed - predicted heading change of the last step, rad (NaN: none seen);
    updated: whether the last step changed an alpha (its |error| exceeded eps)."""

    alpha_left: float = 0.0
    alpha_right: float = 0.0
    error: float = math.nan
    updated: bool = False


def sigma(v, params: CorrectionParams):
    """sigma(vA) for vA >= 0 (scalar or array), dimensionless step size before a_s."""
    v = np.asarray(v, dtype=float)
    if params.sigma == "unit":
        out = np.minimum(v / params.unit_heading, 1.0)
    elif params.sigma == "identity":
        out = v
    elif params.sigma == "tanh":
        out = np.tanh(v / params.unit_heading)
    else:
        out = 1.0 / (1.0 + np.exp(-v))
    return out if out.ndim else float(out)


def _sigma_scalar(v: float, params: CorrectionParams) -> float:
    if params.sigma == "unit":
        return min(v / params.unit_heading, 1.0)
    if params.sigma == "identity":
        return v
    if params.sigma == "tanh":
        return math.tanh(v / params.unit_heading)
    return 1.0 / (1.0 + math.exp(-v))


def _clamp(x, lo, hi):
    return lo if x < lo else hi if x > hi else x


def correction_step(
    state: CorrectionState, desired_lr, observed, predicted, params: CorrectionParams = CorrectionParams()
):
    """One step of Algorithm 3.1 for one robot.

    desired_lr: the controller's (left, right) command for the current sensors, speed units.
    observed: heading change over the last step, rad, counter-clockwise positive (None/NaN: none).
    predicted: the anticipation module's heading change for that step, same unit (None/NaN: none).
    Returns (new_state, (left, right)): the corrected command, floats clamped to +-speed_limit.
    """
    left, right = float(desired_lr[0]), float(desired_lr[1])
    if not (math.isfinite(left) and math.isfinite(right)):
        raise ValueError(f"desired command must be finite, got ({left!r}, {right!r})")
    a_l, a_r = state.alpha_left, state.alpha_right
    error, updated = math.nan, False
    if observed is not None and predicted is not None:
        error = float(observed) - float(predicted)  # CCW frame: error = -diff(vs, va) (see 1.)
        if not math.isfinite(error):
            error = math.nan
    if error == error:  # not NaN
        v_a = abs(error)
        if v_a > params.epsilon:
            step = params.a_s * _sigma_scalar(v_a, params)
            if error > 0:  # turned more to the left than predicted: vD < 0, left wheel slow
                a_l = _clamp(a_l + step, ALPHA_MIN, ALPHA_MAX)
            else:  # turned more to the right: vD > 0, right wheel slow
                a_r = _clamp(a_r + step, ALPHA_MIN, ALPHA_MAX)
            updated = True
    lim = params.speed_limit
    corrected = (_clamp(left + a_l, -lim, lim), _clamp(right + a_r, -lim, lim))
    return replace(state, alpha_left=a_l, alpha_right=a_r, error=error, updated=updated), corrected


def correction_step_batch(alpha, desired, observed, predicted, params: CorrectionParams = CorrectionParams()):
    """Algorithm 3.1 for B robots at once, the same rule as correction_step.

    alpha: (B, 2) [alpha_left, alpha_right], speed units; desired: (B, 2) commands;
    observed, predicted: (B,) heading changes, rad CCW; NaN where a robot has none this
    step (its alpha stays). Returns (alpha' (B, 2), corrected (B, 2), error (B,)); the
    inputs are not modified.
    """
    alpha = np.asarray(alpha, dtype=float)
    desired = np.asarray(desired, dtype=float)
    observed, predicted = np.asarray(observed, dtype=float), np.asarray(predicted, dtype=float)
    if (
        alpha.ndim != 2
        or alpha.shape[1] != 2
        or desired.shape != alpha.shape
        or observed.shape != (len(alpha),)
        or predicted.shape != observed.shape
    ):
        raise ValueError(
            f"need alpha and desired (B, 2) and observed/predicted (B,), got {alpha.shape}, "
            f"{desired.shape}, {np.shape(observed)}, {np.shape(predicted)}"
        )
    if not np.isfinite(desired).all():
        raise ValueError("desired commands must be finite")
    error = observed - predicted
    v_a = np.abs(error)
    fire = v_a > params.epsilon  # NaN compares False: no update
    step = np.where(fire, params.a_s * sigma(np.where(fire, v_a, 0.0), params), 0.0)
    left = fire & (error > 0)
    new_alpha = alpha.copy()
    new_alpha[:, 0] += np.where(left, step, 0.0)
    new_alpha[:, 1] += np.where(fire & ~left, step, 0.0)
    np.clip(new_alpha, ALPHA_MIN, ALPHA_MAX, out=new_alpha)
    corrected = np.clip(desired + new_alpha, -params.speed_limit, params.speed_limit)
    return new_alpha, corrected, error
