"""Algorithm 3.1 (thesis §3.2.2) as a pure function: each branch, eps, clamping, the sign
against our counter-clockwise heading change, the order within a step, and the batch form."""

import math

import numpy as np
import pytest

from anticipation.correction import (
    CorrectionParams,
    CorrectionState,
    correction_step,
    correction_step_batch,
    sigma,
    unit_heading_rad,
)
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
    s, cmd = correction_step(CorrectionState(), (10, 10), observed=G, predicted=0.0, params=CorrectionParams(a_s=0.2))
    assert s.alpha_left == pytest.approx(0.2) and s.alpha_right == 0.0 and s.updated
    assert s.error == pytest.approx(G)
    assert cmd == pytest.approx((10.2, 10.0))  # updated first, then applied (same step)


def test_slow_right_wheel_raises_alpha_right():
    s, cmd = correction_step(
        CorrectionState(), (5, -5), observed=-0.5 * G - 0.3, predicted=-0.3, params=CorrectionParams(a_s=1.0)
    )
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


@pytest.mark.parametrize(
    "kind,expected",
    [
        ("unit", lambda v: min(1.0, v / G)),
        ("identity", lambda v: v),
        ("tanh", lambda v: math.tanh(v / G)),
        ("logistic", lambda v: 1 / (1 + math.exp(-v))),
    ],
)
def test_sigma_variants(kind, expected):
    p = CorrectionParams(sigma=kind, a_s=0.5)
    for v in (2e-4, 0.3 * G, 3 * G):
        s, _ = correction_step(CorrectionState(), (0, 0), observed=-v, predicted=0.0, params=p)
        assert s.alpha_right == pytest.approx(min(1.0, 0.5 * expected(v)), rel=1e-12)
        assert sigma(v, p) == pytest.approx(expected(v), rel=1e-12)


def test_bad_params_are_refused():
    for kw in ({"a_s": -1}, {"epsilon": math.nan}, {"sigma": "sigmoid"}, {"unit_heading": 0.0}, {"speed_limit": 0}):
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
        assert np.array_equal(alpha, a_copy)  # inputs untouched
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


# --- the robust mode beside Algorithm 3.1 (anticipation.robust_correction) --------------
from anticipation.robust_correction import (  # noqa: E402
    RobustBatchState,
    RobustParams,
    RobustState,
    apply_correction,
    from_alphas,
    robust_step,
    robust_step_batch,
)


def drive(step, state, params, desired, loss_lr, steps, rint=True):
    """Close the loop on exact differential-drive kinematics: the robot executes the
    command (rounded half to even, as the khepera_ii and thesis profiles do) plus the
    wheel loss of that step, loss_lr(t) -> (left, right) units; the heading change of a
    step is g times the executed wheel difference, the prediction g times the desired
    one. Returns the last state, the heading drifted from the desired path (rad) and
    the executed commands (steps, 2)."""
    g = G
    observed = predicted = None
    heading, executed = 0.0, []
    for t in range(steps):
        state, cmd = step(state, desired, observed, predicted, params)
        run = (np.rint(cmd) if rint else np.asarray(cmd)) + np.asarray(loss_lr(t))
        executed.append(run)
        observed, predicted = g * (run[1] - run[0]), g * (desired[1] - desired[0])
        heading += observed - predicted
    return state, heading, np.array(executed)


def test_robust_alpha_comes_back_down_after_an_overshoot():
    # Started at alpha_left = 3 against a 1-unit loss of the left wheel: Algorithm 3.1
    # (no decrease branch) keeps it at its clamp; the robust mode takes it back to 1.
    p = RobustParams()
    s, _, run = drive(robust_step, from_alphas(alpha_left=3.0), p, (10.0, 10.0), lambda t: (-1.0, 0.0), 30)
    assert s.alpha_left == pytest.approx(1.0, abs=0.5) and s.alpha_right == 0.0
    assert np.array_equal(run[-10:], np.tile([10.0, 10.0], (10, 1)))  # straight again
    s_th, _, _ = drive(
        correction_step,
        CorrectionState(alpha_left=1.0),
        CorrectionParams(),
        (10.0, 10.0),
        lambda t: (-0.5, 0.0),
        30,
        rint=False,
    )
    assert s_th.alpha_left == 1.0  # thesis: stays


def test_robust_alpha_returns_to_zero_when_the_loss_heals():
    p = RobustParams()
    s, heading, run = drive(
        robust_step, RobustState(), p, (10.0, 10.0), lambda t: (-4.0, 0.0) if t < 20 else (0, 0), 60
    )
    assert s.alpha_left == pytest.approx(0.0, abs=0.5)
    assert np.array_equal(run[-10:], np.tile([10.0, 10.0], (10, 1)))
    assert abs(heading) <= 0.5 * G + 1e-12


@pytest.mark.parametrize("loss", [-1.0, -2.0, -5.0, -10.0])
@pytest.mark.parametrize("wheel", [0, 1])
def test_robust_undoes_a_loss_within_its_range_and_steers_back_the_lost_heading(loss, wheel):
    p = RobustParams()
    s, heading, run = drive(robust_step, RobustState(), p, (10.0, 10.0), lambda t: np.eye(2)[wheel] * loss, 40)
    alphas = (s.alpha_left, s.alpha_right)
    assert alphas[wheel] == pytest.approx(-loss, abs=0.5) and alphas[1 - wheel] == 0.0
    assert run[-1][0] == run[-1][1]  # straight again
    assert abs(heading) <= 0.5 * G + 1e-12  # the heading lost in the first step is back
    # Algorithm 3.1 as printed stops at 1 unit: a larger loss keeps turning the robot.
    s_th, heading_th, _ = drive(
        correction_step, CorrectionState(), CorrectionParams(), (10.0, 10.0), lambda t: np.eye(2)[wheel] * loss, 40
    )
    assert max(s_th.alpha_left, s_th.alpha_right) <= 1.0
    if loss < -1:
        assert abs(heading_th) > 30 * G


def test_robust_range_is_the_configured_one():
    p = RobustParams(alpha_range=6.0)
    s, _, _ = drive(robust_step, RobustState(), p, (5.0, 5.0), lambda t: (0.0, -9.0), 10)
    assert s.alpha_right == 6.0 and s.offset == 6.0
    s, _, _ = drive(robust_step, RobustState(), RobustParams(alpha_range=12.0), (5.0, 5.0), lambda t: (0.0, -9.0), 10)
    assert s.alpha_right == pytest.approx(9.0, abs=0.5)


def test_saturation_takes_the_excess_from_the_other_wheel_and_keeps_the_curvature():
    # Straight at full speed with alpha_right = 5: the right wheel can't reach 25, so the
    # left one gives the 5 units up (executed 15, 15 under the 5-unit loss: straight).
    cmd, shift, ref = apply_correction((20.0, 20.0), offset=5.0, rho=0.0, limit=20.0)
    assert cmd == pytest.approx((15.0, 20.0)) and shift == pytest.approx(5.0) and ref == pytest.approx(0.0)
    # A curve (10, 20): scaled by 0.75, executed (7.5, 15) under the loss: the same 1 : 2.
    cmd, _, ref = apply_correction((10.0, 20.0), offset=5.0, rho=0.0, limit=20.0)
    assert cmd == pytest.approx((7.5, 20.0)) and (cmd[1] - 5.0) / cmd[0] == pytest.approx(2.0)
    assert ref == pytest.approx(-2.5)
    # On the left wheel: (20, 10) with alpha_left 4 -> scaled by 0.8, executed (16, 8).
    cmd, _, _ = apply_correction((20.0, 10.0), offset=-4.0, rho=0.0, limit=20.0)
    assert cmd == pytest.approx((20.0, 8.0)) and (cmd[0] - 4.0) / cmd[1] == pytest.approx(2.0)
    # A wheel going backwards gains from alpha (-20 + 4): no scaling needed for a spin.
    cmd, _, _ = apply_correction((-20.0, 20.0), offset=-4.0, rho=0.0, limit=20.0)
    assert cmd == pytest.approx((-16.0, 20.0))
    # Nothing saturates: desired + alpha, unscaled (the thesis mode's application).
    cmd, _, _ = apply_correction((10.0, 12.0), offset=-3.0, rho=0.0, limit=20.0)
    assert cmd == pytest.approx((13.0, 12.0))


def test_saturated_wheel_is_corrected_in_closed_loop():
    # Full speed ahead with 5 units lost on the right wheel. Algorithm 3.1 adds alpha to a
    # wheel already at the controllers' 20 (clipped) and the robot keeps turning right.
    # The robust mode's default limit is the robot's headroom, 20 + alpha_range: the
    # weak wheel is commanded 25 and the robot goes straight at full speed. Held to +-20,
    # it goes straight, slower (the excess taken from the other wheel).
    assert RobustParams().speed_limit == 20.0 + RobustParams().alpha_range
    s, heading, run = drive(robust_step, RobustState(), RobustParams(), (20.0, 20.0), lambda t: (0.0, -5.0), 40)
    assert np.array_equal(run[-10:], np.tile([20.0, 20.0], (10, 1)))
    assert abs(heading) <= 0.5 * G + 1e-12
    s, heading, run = drive(
        robust_step, RobustState(), RobustParams(speed_limit=20.0), (20.0, 20.0), lambda t: (0.0, -5.0), 40
    )
    assert np.array_equal(run[-10:], np.tile([15.0, 15.0], (10, 1)))
    assert abs(heading) <= 0.5 * G + 1e-12
    # Past the headroom (a 12-unit loss, alpha_range 12, limit 30) the scaling takes over.
    s, heading, run = drive(
        robust_step, RobustState(), RobustParams(alpha_range=12.0), (20.0, 20.0), lambda t: (0.0, -12.0), 40
    )
    assert np.array_equal(run[-10:], np.tile([18.0, 18.0], (10, 1)))
    _, heading_th, run_th = drive(
        correction_step, CorrectionState(), CorrectionParams(), (20.0, 20.0), lambda t: (0.0, -5.0), 40
    )
    assert heading_th < -100 * G and np.all(run_th[-1] == [20.0, 15.0])


def test_robust_follows_wear_that_keeps_growing():
    # A loss growing from 0 to 6 units over 400 steps: the executed command stays straight
    # to within the robot's integer rounding, and the heading stays on the path;
    # Algorithm 3.1 stops at 1 unit and the robot turns away.
    p = RobustParams()
    wear = lambda t: (-6.0 * math.log1p(t / 40) / math.log1p(10), 0.0)  # noqa: E731 (Table 3.4's shape)
    s, heading, run = drive(robust_step, RobustState(), p, (10.0, 10.0), wear, 400)
    assert s.alpha_left == pytest.approx(6.0, abs=0.6)
    diff = np.abs(run[10:, 1] - run[10:, 0])  # the robot's rounding against a fractional loss
    assert diff.mean() < 0.5 and diff.max() < 2.0
    assert abs(heading) < 2 * G
    s_th, heading_th, _ = drive(correction_step, CorrectionState(), CorrectionParams(), (10.0, 10.0), wear, 400)
    assert heading_th > 100 * G


def test_robust_leaves_an_undisturbed_robot_alone():
    s, heading, run = drive(robust_step, RobustState(), RobustParams(), (7.0, 13.0), lambda t: (0.0, 0.0), 30)
    assert s.offset == 0.0 and s.count == 0 and heading == 0.0
    assert np.array_equal(run, np.tile([7.0, 13.0], (30, 1)))
    # A first step, or a lost message: the state stays, the command still goes out.
    s1, cmd = robust_step(from_alphas(alpha_right=2.0), (3.0, 4.0), None, 0.1)
    assert s1.offset == 2.0 and cmd == (3.0, 6.0) and not s1.updated and math.isnan(s1.error)


def test_robust_bad_params_and_commands_are_refused():
    for kw in (
        {"alpha_range": 31.0},
        {"alpha_range": 21.0, "speed_limit": 20.0},
        {"gain_min": 0.0},
        {"heading_gain": 1.5},
        {"epsilon": math.nan},
        {"unit_heading": 0.0},
    ):
        with pytest.raises(ValueError, match="robust correction"):
            RobustParams(**kw)
    with pytest.raises(ValueError, match="finite"):
        robust_step(RobustState(), (math.inf, 0.0), 0.0, 0.0)


def test_robust_batch_agrees_with_the_scalar_step():
    # Random commands, disturbances, noise and missing observations over 60 steps: the
    # batch form and the scalar one give the same commands and states, robot by robot.
    rng = np.random.default_rng(7)
    B, p = 200, RobustParams(gain_min=0.2, heading_gain=0.7, alpha_range=8.0)
    batch = RobustBatchState.zeros(B)
    scalar = [RobustState() for _ in range(B)]
    loss = rng.uniform(-12, 0, (B, 2)) * (rng.random((B, 2)) < 0.5)
    observed = predicted = np.full(B, np.nan)
    for _ in range(60):
        desired = rng.integers(-20, 21, (B, 2)).astype(float)
        before = (batch.offset.copy(), batch.shift.copy())
        batch, corrected, error = robust_step_batch(batch, desired, observed, predicted, p)
        assert not np.shares_memory(batch.offset, before[0])
        for b in range(B):
            scalar[b], cmd = robust_step(scalar[b], desired[b], observed[b], predicted[b], p)
            assert cmd == pytest.approx(tuple(corrected[b]), abs=1e-9)
            got = batch.robot(b)
            for name in ("offset", "heading_dev", "count", "shift", "ref"):
                assert getattr(got, name) == pytest.approx(getattr(scalar[b], name), abs=1e-9, nan_ok=True), name
        assert np.allclose(batch.alpha, [[s.alpha_left, s.alpha_right] for s in scalar], atol=1e-9)
        run = np.rint(corrected) + loss + rng.normal(0, 0.01, (B, 2))
        observed, predicted = G * (run[:, 1] - run[:, 0]), G * (desired[:, 1] - desired[:, 0])
        observed[rng.random(B) < 0.05] = np.nan
    assert (batch.count > 0).mean() > 0.4
