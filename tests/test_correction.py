"""Algorithm 3.1 (thesis §3.2.2) as a pure function: each branch, eps, clamping, the sign
against our counter-clockwise heading change, the order within a step, and the batch form."""
import math

import numpy as np
import pytest

from anticipation.correction import (CorrectionParams, CorrectionState, correction_step, correction_step_batch,
                                     sigma, unit_heading_rad)
from khepera_common.kinematics import integrate_pose
from khepera_common.model import DEFAULT_MODEL

G = unit_heading_rad()


def test_unit_heading_is_one_speed_unit_of_wheel_difference_over_a_step():
    # Exact kinematics: right wheel one unit faster than the left for 0.1 s.
    m = DEFAULT_MODEL
    pose = integrate_pose(np.zeros(3), 10 * m.speed_unit_m_s, 11 * m.speed_unit_m_s, m.wheel_base_m, 0.1)
    assert pose[2] == pytest.approx(G, rel=1e-12)
    assert G == pytest.approx(0.0150943, rel=1e-5)


def test_below_eps_nothing_changes_and_the_command_gets_alpha():
    s0 = CorrectionState(alpha_left=0.3, alpha_right=0.1)
    p = CorrectionParams(epsilon=1e-4)
    for err in (0.0, 1e-4, -1e-4, 0.99e-4):
        s1, cmd = correction_step(s0, (10, 10), observed=0.2 + err, predicted=0.2, params=p)
        assert (s1.alpha_left, s1.alpha_right) == (0.3, 0.1) and not s1.updated
        assert cmd == pytest.approx((10.3, 10.1))
        assert s1.error == pytest.approx(err, abs=1e-15)


def test_slow_left_wheel_raises_alpha_left():
    # A slower left wheel turns the robot left: observed CCW change above the prediction.
    s, cmd = correction_step(CorrectionState(), (10, 10), observed=G, predicted=0.0,
                             params=CorrectionParams(a_s=0.2))
    assert s.alpha_left == pytest.approx(0.2) and s.alpha_right == 0.0 and s.updated
    assert s.error == pytest.approx(G)
    assert cmd == pytest.approx((10.2, 10.0))     # updated first, then applied (same step)


def test_slow_right_wheel_raises_alpha_right():
    s, cmd = correction_step(CorrectionState(), (5, -5), observed=-0.5 * G - 0.3, predicted=-0.3,
                             params=CorrectionParams(a_s=1.0))
    assert s.alpha_right == pytest.approx(0.5) and s.alpha_left == 0.0
    assert cmd == pytest.approx((5.0, -4.5))


def test_the_corrected_wheel_is_the_one_that_undoes_the_disturbance():
    # Close the loop on exact kinematics: -1 unit on one wheel, desired (10, 10),
    # prediction of the desired command = 0 (straight). After correction the robot
    # goes straight again and the error falls below eps (Fig. 3.10).
    m = DEFAULT_MODEL
    for wheel in (0, 1):
        s, cmd = CorrectionState(), (10.0, 10.0)
        for _ in range(3):
            executed = np.array(cmd) - np.eye(2)[wheel]
            dtheta = integrate_pose(np.zeros(3), *(executed * m.speed_unit_m_s), m.wheel_base_m, 0.1)[2]
            s, cmd = correction_step(s, (10.0, 10.0), observed=dtheta, predicted=0.0)
        alphas = (s.alpha_left, s.alpha_right)
        assert alphas[wheel] == pytest.approx(1.0) and alphas[1 - wheel] == 0.0
        assert abs(s.error) < 1e-4 and not s.updated


def test_alpha_is_clamped_to_one():
    s = CorrectionState(alpha_left=0.9)
    s, cmd = correction_step(s, (0, 0), observed=10 * G, predicted=0.0, params=CorrectionParams(a_s=1.0))
    assert s.alpha_left == 1.0 and cmd == (1.0, 0.0)
    for _ in range(5):
        s, cmd = correction_step(s, (0, 0), observed=-10 * G, predicted=0.0)
    assert s.alpha_right == 1.0 and s.alpha_left == 1.0


def test_the_command_is_clamped_to_the_speed_limit_and_not_rounded():
    s = CorrectionState(alpha_left=1.0, alpha_right=0.25)
    _, cmd = correction_step(s, (19.5, -20), observed=None, predicted=None)
    assert cmd == (20.0, -19.75)
    _, cmd = correction_step(s, (3, 4), observed=None, predicted=None, params=CorrectionParams(speed_limit=3.5))
    assert cmd == (3.5, 3.5)


def test_missing_or_non_finite_inputs_leave_alpha():
    s0 = CorrectionState(alpha_left=0.5)
    for obs, pred in ((None, 0.1), (0.1, None), (math.nan, 0.0), (0.0, math.inf)):
        s1, cmd = correction_step(s0, (1, 2), observed=obs, predicted=pred)
        assert s1.alpha_left == 0.5 and s1.alpha_right == 0 and not s1.updated and math.isnan(s1.error)
        assert cmd == (1.5, 2.0)
    with pytest.raises(ValueError, match="finite"):
        correction_step(s0, (math.nan, 0), 0.0, 0.0)


@pytest.mark.parametrize("kind,expected", [
    ("unit", lambda v: min(1.0, v / G)), ("identity", lambda v: v),
    ("tanh", lambda v: math.tanh(v / G)), ("logistic", lambda v: 1 / (1 + math.exp(-v)))])
def test_sigma_variants(kind, expected):
    p = CorrectionParams(sigma=kind, a_s=0.5)
    for v in (2e-4, 0.3 * G, 3 * G):
        s, _ = correction_step(CorrectionState(), (0, 0), observed=-v, predicted=0.0, params=p)
        assert s.alpha_right == pytest.approx(min(1.0, 0.5 * expected(v)), rel=1e-12)
        assert sigma(v, p) == pytest.approx(expected(v), rel=1e-12)


def test_bad_params_are_refused():
    for kw in ({"a_s": -1}, {"epsilon": math.nan}, {"sigma": "sigmoid"}, {"unit_heading": 0.0},
               {"speed_limit": 0}):
        with pytest.raises(ValueError, match="correction"):
            CorrectionParams(**kw)


def test_batch_agrees_with_the_scalar_step():
    rng = np.random.default_rng(3)
    B = 400
    for kind in ("unit", "logistic"):
        p = CorrectionParams(a_s=0.7, sigma=kind)
        alpha = rng.uniform(0, 1, (B, 2))
        desired = rng.integers(-20, 21, (B, 2)).astype(float)
        predicted = rng.normal(0, G, B)
        observed = predicted + rng.choice([-1, 1], B) * rng.choice([0.0, 5e-5, 1e-4, 2e-4, G, 3 * G], B)
        observed[::37] = np.nan
        a_copy = alpha.copy()
        new_alpha, corrected, error = correction_step_batch(alpha, desired, observed, predicted, p)
        assert np.array_equal(alpha, a_copy)              # inputs untouched
        for b in range(B):
            s, cmd = correction_step(CorrectionState(*alpha[b]), desired[b], observed[b], predicted[b], p)
            assert (s.alpha_left, s.alpha_right) == pytest.approx(tuple(new_alpha[b]), abs=1e-15)
            assert cmd == pytest.approx(tuple(corrected[b]), abs=1e-12)
            assert (math.isnan(s.error) and math.isnan(error[b])) or s.error == pytest.approx(error[b])


def test_batch_shape_errors():
    with pytest.raises(ValueError, match="B, 2"):
        correction_step_batch(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        correction_step_batch(np.zeros((1, 2)), np.full((1, 2), np.inf), np.zeros(1), np.zeros(1))
