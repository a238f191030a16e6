"""Our ESN (khepera_learning.esn, what the trainer fits) against ReservoirPy on the same
weights and data: the same reservoir states and the same readout, to 1e-8.

ReservoirPy is a test dependency only (requirements-test.txt). Its Reservoir with lr = 1,
tanh, no bias is x(t) = tanh(W_in u(t) + W x(t-1)), ours. Its Ridge with fit_bias fits on
centred data, so the bias is not penalised: ours with bias_penalty "free" (the default)
penalises the weights only, the same solution, held here at ridge 0 (the thesis' plain
regression, §2.2.2) and at ridge > 0; "penalised" (ridge on the bias too) is not
ReservoirPy's, and the test says so."""

import numpy as np
import pytest
from reservoirpy.nodes import Reservoir as RPyReservoir
from reservoirpy.nodes import Ridge

from khepera_learning.esn import ESNModel, Reservoir, fit_driven, fit_readout, run_states
from lbd_training.model_fitting import fit, seeds_from


def rpy_reservoir(res):
    return RPyReservoir(
        units=res.n, W=res.w, Win=res.w_in, bias=np.zeros(res.n), lr=1.0, activation="tanh", input_dim=res.n_inputs
    )


@pytest.mark.parametrize("n,density,radius,n_in", [(20, 0.1, 0.9, 8), (100, 0.05, 0.8, 144), (100, 0.0, 0.8, 8)])
def test_states_and_readout_match_reservoirpy(n, density, radius, n_in):
    rng = np.random.default_rng(n + n_in)
    res = Reservoir.random(n, density, radius, n_inputs=n_in, seed=7)
    U = rng.uniform(0.0, 1.0, (400, n_in))
    Y = np.clip(rng.normal(0.0, 0.4, (400, 2)), -0.95, 0.95)
    ours = run_states(res, U)
    theirs = rpy_reservoir(res).run(U)
    assert np.abs(ours - theirs).max() < 1e-8
    readout = Ridge(ridge=0.0, fit_bias=True)
    readout.fit(theirs, Y)
    w_out = fit_readout(ours, Y, ridge=0.0, targets="linear")
    assert np.abs(w_out[:, :-1] - readout.Wout.T).max() < 1e-8
    assert np.abs(w_out[:, -1] - np.ravel(readout.bias)).max() < 1e-8
    # the outputs of the whole model, too
    model = ESNModel(res, w_out, "linear")
    assert np.abs(model.run(U) - readout.run(theirs)).max() < 1e-8


def test_the_trainers_esn_is_reservoirpys_esn_on_atanh_targets():
    rng = np.random.default_rng(3)
    U = rng.uniform(0.0, 1.0, (300, 8))
    Y = np.clip(rng.normal(0.0, 0.4, (300, 2)), -0.95, 0.95)
    (seed,) = seeds_from(0, 1)
    f = fit("esn", [U], [Y], seed, dict(n=20, density=0.1, damping=0.9, washout=0, ridge=0.0, warmup=0))
    res = f.model.reservoir
    states = rpy_reservoir(res).run(U)
    readout = Ridge(ridge=0.0, fit_bias=True)
    readout.fit(states, np.arctanh(Y))
    assert np.abs(f.model.w_out[:, :-1] - readout.Wout.T).max() < 1e-8
    assert np.abs(f.predict(U) - np.tanh(readout.run(states))).max() < 1e-8


def rpy_readout(states, Y, ridge):
    readout = Ridge(ridge=ridge, fit_bias=True)
    readout.fit(states, Y)
    return np.concatenate([readout.Wout.T, np.ravel(readout.bias)[:, None]], axis=1), readout


# (from 1e-2 up: at 1e-4 on the 144-input reservoirs the centred system's condition number
# is 5e6, and the two summation orders, ours chunk by chunk and ReservoirPy's, differ by
# 2e-8 on the readout, each as far from an exact lstsq)
@pytest.mark.parametrize("ridge", [1e-2, 1e-1, 10.0])
@pytest.mark.parametrize("n,density,radius,n_in", [(20, 0.1, 0.9, 8), (100, 0.05, 0.8, 144), (100, 0.0, 0.8, 144)])
def test_the_readout_at_ridge_above_zero_is_reservoirpys(n, density, radius, n_in, ridge):
    rng = np.random.default_rng(n + n_in + 1)
    res = Reservoir.random(n, density, radius, n_inputs=n_in, seed=9)
    U = rng.uniform(0.0, 1.0, (300, n_in))
    Y = np.clip(rng.normal(0.0, 0.4, (300, 2)), -0.95, 0.95)
    theirs, readout = rpy_readout(rpy_reservoir(res).run(U), Y, ridge)
    states = run_states(res, U)
    for ours in (fit_readout(states, Y, ridge=ridge), fit_driven(res, U, Y, ridge=ridge, chunk=128)):
        assert np.abs(ours - theirs).max() < 1e-8
    assert np.abs(ESNModel(res, ours, "linear").run(U) - readout.run(states)).max() < 1e-8
    # ridge on the bias too is another fit: not ReservoirPy's
    assert np.abs(fit_readout(states, Y, ridge=ridge, bias_penalty="penalised") - theirs).max() > 1e-7


def test_the_trainers_esn_at_ridge_above_zero_is_reservoirpys_on_atanh_targets():
    rng = np.random.default_rng(4)
    U = rng.uniform(0.0, 1.0, (250, 144))
    Y = np.clip(rng.normal(0.0, 0.4, (250, 2)), -0.95, 0.95)
    (seed,) = seeds_from(1, 1)
    f = fit("esn", [U], [Y], seed, dict(n=100, density=0.05, damping=0.8, washout=0, ridge=0.3, warmup=0))
    states = rpy_reservoir(f.model.reservoir).run(U)
    theirs, readout = rpy_readout(states, np.arctanh(Y), 0.3)
    assert np.abs(f.model.w_out - theirs).max() < 1e-8
    assert np.abs(f.predict(U) - np.tanh(readout.run(states))).max() < 1e-8
