"""khepera_learning.esn: reservoir generation, states, readout fit (linear regression, ridge)."""

import numpy as np
import pytest

from khepera_learning.esn import ATANH_CLIP, ESNModel, Reservoir, esn_step, fit_readout, readout_features, run_states


def direct_states(res, U, x0=None):
    x = np.zeros(res.n) if x0 is None else x0
    out = []
    for u in U:
        x = np.tanh(res.w_in @ u + res.w @ x)
        out.append(x)
    return np.array(out)


def test_reservoir_follows_the_thesis_draw():
    res = Reservoir.random(120, 0.1, 0.9, seed=4)
    assert res.w_in.shape == (120, 8) and res.w.shape == (120, 120)
    assert abs(res.radius() - 0.9) < 1e-9 and res.w_in.min() >= -1 and res.w_in.max() <= 1
    assert 0.08 < np.count_nonzero(res.w) / 120**2 < 0.12
    rng = np.random.default_rng(4)  # the same numbers by hand
    w_in = rng.uniform(-1, 1, (120, 8))
    raw = np.where(rng.random((120, 120)) < 0.1, rng.uniform(-0.5, 0.5, (120, 120)), 0.0)
    np.testing.assert_array_equal(res.w_in, w_in)
    np.testing.assert_allclose(res.w, raw * 0.9 / np.abs(np.linalg.eigvals(raw)).max(), rtol=1e-12)
    assert Reservoir.random(5, 0.0, 0.9, n_inputs=3, seed=1).radius() == 0.0
    np.testing.assert_array_equal(Reservoir.random(30, seed=2).w, Reservoir.random(30, seed=2).w)
    with pytest.raises(ValueError, match="density"):
        Reservoir.random(10, 1.5)


@pytest.mark.parametrize("engine", ["numpy", "numba", "scipy", "auto"])
@pytest.mark.parametrize("density", [0.1, 0.5, 0.0])  # sparse path, dense path, reactive ESN
def test_states_against_a_direct_computation(density, engine):
    res = Reservoir.random(40, density, 0.9, n_inputs=3, seed=5)
    U = np.random.default_rng(6).uniform(-1, 1, (120, 3))
    np.testing.assert_allclose(run_states(res, U, engine=engine), direct_states(res, U), rtol=0, atol=1e-13)
    x0 = np.random.default_rng(7).uniform(-1, 1, 40)
    if density:
        np.testing.assert_allclose(run_states(res, U, x0, engine=engine), direct_states(res, U, x0), rtol=0, atol=1e-13)
    np.testing.assert_allclose(esn_step(res, x0, U[0]), np.tanh(res.w_in @ U[0] + res.w @ x0), atol=1e-15)
    B = np.stack([x0, -x0])
    np.testing.assert_allclose(esn_step(res, B, U[:2]), [esn_step(res, B[i], U[i]) for i in range(2)], atol=1e-15)


def design(res, U, Y, washout):
    X = run_states(res, U)
    return readout_features(X)[washout:], Y[washout:], X


def test_fit_readout_equals_lstsq_on_the_design_matrix():
    res = Reservoir.random(50, 0.1, 0.9, seed=8)
    rng = np.random.default_rng(9)
    U = rng.uniform(-1, 1, (3000, 8))
    Y = np.stack([np.sin(np.cumsum(U[:, 0]) * 0.1), U[:, 1] * U[:, 2]], axis=1)
    Z, Yw, X = design(res, U, Y, 100)
    want = np.linalg.lstsq(Z, Yw, rcond=None)[0].T
    got = fit_readout(X, Y, washout=100)
    assert got.shape == (2, 51)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10)
    # no bias column
    np.testing.assert_allclose(
        fit_readout(X, Y, washout=100, bias=False), np.linalg.lstsq(X[100:], Yw, rcond=None)[0].T, rtol=0, atol=1e-10
    )
    # episodes: the washout is dropped from each
    got2 = fit_readout([X[:1500], X[1500:]], [Y[:1500], Y[1500:]], washout=100)
    Z2 = np.concatenate([readout_features(X[100:1500]), readout_features(X[1600:])])
    Y2 = np.concatenate([Y[100:1500], Y[1600:]])
    np.testing.assert_allclose(got2, np.linalg.lstsq(Z2, Y2, rcond=None)[0].T, rtol=0, atol=1e-10)


def test_ridge_and_atanh_targets():
    res = Reservoir.random(30, 0.2, 0.8, seed=10)
    rng = np.random.default_rng(11)
    U = rng.uniform(-1, 1, (800, 8))
    Y = np.clip(np.stack([U[:, 0], -U[:, 3]], axis=1), -1, 1)
    Z, Yw, X = design(res, U, Y, 20)
    lam = 0.5
    want = np.linalg.solve(Z.T @ Z + lam * np.eye(31), Z.T @ Yw).T  # ridge on every coefficient
    np.testing.assert_allclose(
        fit_readout(X, Y, washout=20, ridge=lam, bias_penalty="penalised"), want, rtol=0, atol=1e-10
    )
    free = np.linalg.solve(Z.T @ Z + lam * np.diag([1.0] * 30 + [0.0]), Z.T @ Yw).T  # the bias unpenalised
    np.testing.assert_allclose(fit_readout(X, Y, washout=20, ridge=lam), free, rtol=0, atol=1e-10)
    assert np.abs(free - want).max() > 1e-6  # the two penalties differ
    with pytest.raises(ValueError, match="bias_penalty"):
        fit_readout(X, Y, ridge=lam, bias_penalty="centred")
    T = np.arctanh(np.clip(Yw, -ATANH_CLIP, ATANH_CLIP))
    want = np.linalg.lstsq(Z, T, rcond=None)[0].T
    np.testing.assert_allclose(fit_readout(X, Y, washout=20, targets="atanh"), want, rtol=0, atol=1e-9)


def test_singular_design_falls_back_to_least_squares():
    X = np.random.default_rng(12).normal(size=(100, 4))
    X = np.concatenate([X, X[:, :1]], axis=1)  # a repeated column: Z^T Z singular
    Y = X[:, :2] @ [[1.0, 0.0], [0.5, 2.0]]
    W = fit_readout(X, Y)
    np.testing.assert_allclose(readout_features(X) @ W.T, Y, atol=1e-8)
    np.testing.assert_allclose(W, np.linalg.lstsq(readout_features(X), Y, rcond=None)[0].T, atol=1e-8)


def test_esn_model_fit_run_and_step():
    res = Reservoir.random(60, 0.1, 0.9, n_inputs=2, seed=13)
    rng = np.random.default_rng(14)
    U = rng.uniform(-1, 1, (1000, 2))
    Y = 0.8 * np.tanh(np.stack([U[:, 0] + U[:, 1], U[:, 0] - U[:, 1]], axis=1))
    model = ESNModel.fit(res, U, Y, washout=50, targets="atanh")
    assert model.out_activation == "tanh" and model.w_out.shape == (2, 61)
    Yh = model.run(U)
    assert np.mean((Yh[50:] - Y[50:]) ** 2) < 1e-3
    x = model.initial_state()
    for t in range(5):
        x, y = model.step(x, U[t])
        np.testing.assert_allclose(y, Yh[t], atol=1e-12)
    lin = ESNModel.fit(res, [U[:500], U[500:]], [Y[:500], Y[500:]], washout=50, targets="linear", readout_inputs=True)
    assert lin.out_activation == "linear" and lin.w_out.shape == (2, 63)


def test_bad_shapes_are_named():
    res = Reservoir.random(10, 0.2, 0.9, seed=0)
    with pytest.raises(ValueError, match=r"shape \(T, 8\)"):
        run_states(res, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="washout"):
        fit_readout(np.zeros((5, 10)), np.zeros((5, 2)), washout=5)
    with pytest.raises(ValueError, match=r"w_out must have shape \(n_outputs, 11\)"):
        ESNModel(res, np.zeros((2, 10)))


def test_compiled_tanh_is_within_two_ulp_of_numpy():
    from numba import njit

    from khepera_learning._esn_numba import _tanh

    @njit
    def many(z):
        out = np.empty_like(z)
        for i in range(len(z)):
            out[i] = _tanh(z[i])
        return out

    z = np.concatenate(
        [
            np.linspace(-30, 30, 200001),
            np.logspace(-300, 1.5, 2000),
            -np.logspace(-300, 1.5, 2000),
            [0.0, 19.99, 20.01, np.inf, -np.inf],
        ]
    )
    want = np.tanh(z)
    got = many(z)
    assert np.all(np.abs(got - want) <= 2 * np.spacing(np.abs(want)))
    assert np.array_equal(np.signbit(got), np.signbit(want))


@pytest.mark.parametrize("readout_inputs", [False, True])
def test_fit_driven_equals_fit_readout_on_run_states(readout_inputs):
    from khepera_learning.esn import fit_driven

    res = Reservoir.random(40, 0.1, 0.9, n_inputs=3, seed=20)
    rng = np.random.default_rng(21)
    Us = [rng.uniform(-1, 1, (700, 3)), rng.uniform(-1, 1, (450, 3))]
    Ys = [np.tanh(u[:, :2] * 0.9) for u in Us]
    states = [np.concatenate([run_states(res, u), u], axis=1) if readout_inputs else run_states(res, u) for u in Us]
    for washout, targets, ridge in ((0, "linear", 0.0), (130, "atanh", 0.1)):
        want = fit_readout(states, Ys, washout=washout, ridge=ridge, targets=targets)
        got = fit_driven(
            res, Us, Ys, washout=washout, ridge=ridge, targets=targets, readout_inputs=readout_inputs, chunk=100
        )  # many chunks, the washout across chunk edges
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-10)
    model = ESNModel.fit(res, Us, Ys, washout=50, readout_inputs=readout_inputs)
    np.testing.assert_allclose(model.w_out, fit_readout(states, Ys, washout=50, targets="atanh"), rtol=0, atol=1e-10)
