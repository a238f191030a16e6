"""The compiled jagged-diagonal reservoir loop (khepera_learning._esn_numba, run_states'
"numba" engine and so the trainer's fit_driven) against the scipy CSR product per step and
the numpy engines: the same form of W, the same states and readouts to rounding."""

import numpy as np
import pytest

from khepera_learning import _esn_numba as nb
from khepera_learning.esn import SPARSE_FRACTION, Reservoir, fit_driven, fit_readout, run_states


def test_the_jagged_form_holds_w_exactly():
    # Empty rows, rows of one entry, ties in length: every entry back in place, the rows
    # longest first, each row's entries in column order along the diagonals.
    rng = np.random.default_rng(1)
    w = np.where(rng.random((37, 37)) < 0.08, rng.uniform(-0.5, 0.5, (37, 37)), 0.0)
    w[3] = 0.0
    w[5] = 0.0
    w[5, 36] = 0.25
    order, off, cols, val = nb.jagged(w)
    lens = np.count_nonzero(w, axis=1)
    assert sorted(order) == list(range(37)) and np.all(np.diff(lens[order]) <= 0)
    back = np.zeros_like(w)
    for j in range(len(off) - 1):
        for r in range(off[j + 1] - off[j]):
            back[order[r], order[cols[off[j] + r]]] = val[off[j] + r]
    np.testing.assert_array_equal(back, w)
    for r in range(37):  # columns left to right within each row
        c = [order[cols[off[j] + r]] for j in range(len(off) - 1) if off[j] + r < off[j + 1]]
        assert c == sorted(c) and len(c) == lens[order[r]]
    order, off, cols, val = nb.jagged(np.zeros((4, 4)))
    assert list(off) == [0] and len(cols) == 0 and sorted(order) == [0, 1, 2, 3]


@pytest.mark.parametrize("n,density", [(1, 1.0), (45, 0.02), (300, 0.05), (257, 0.3)])
def test_compiled_states_agree_with_the_scipy_and_numpy_engines(n, density):
    res = Reservoir.random(n, density, 0.95, n_inputs=5, seed=n)
    rng = np.random.default_rng(n + 1)
    U = rng.uniform(-1, 1, (1500, 5))
    x0 = rng.uniform(-1, 1, n)
    for start in (None, x0):
        want = run_states(res, U, start, engine="scipy")
        np.testing.assert_allclose(run_states(res, U, start, engine="numba"), want, rtol=0, atol=1e-13)
        np.testing.assert_allclose(run_states(res, U, start, engine="numpy"), want, rtol=0, atol=1e-13)
    if np.count_nonzero(res.w) <= SPARSE_FRACTION * n * n:  # auto picks the compiled loop
        assert np.array_equal(run_states(res, U, engine="auto"), run_states(res, U, engine="numba"))


def test_the_heap_accumulator_gives_the_stack_ones_numbers():
    # Reservoirs above STACK_MAX units use the heap accumulator: the same loop, the same sums.
    res = Reservoir.random(200, 0.05, 0.9, n_inputs=3, seed=2)
    U = np.random.default_rng(3).uniform(-1, 1, (400, 3))
    order, off, cols, val = nb.jagged(res.w)
    drive = U @ res.w_in[order].T
    X = {}
    for on_stack in (True, False):
        X[on_stack] = np.empty((400, 200))
        nb.run_jagged(order, off, cols, val, drive, np.zeros(200), X[on_stack], on_stack)
    np.testing.assert_array_equal(X[True], X[False])
    np.testing.assert_allclose(X[True], run_states(res, U, engine="scipy"), rtol=0, atol=1e-13)


def test_fit_driven_on_the_compiled_loop_equals_the_scipy_states_fit():
    # Episodes shorter and longer than a chunk, a washout spanning chunks: the two state
    # buffers are reused across chunks and episodes without mixing them up.
    res = Reservoir.random(120, 0.05, 0.8, n_inputs=4, seed=9)
    rng = np.random.default_rng(10)
    Us = [rng.uniform(0, 1, (t, 4)) for t in (900, 130, 2500, 70)]
    Ys = [np.tanh(u[:, :2] - 0.5) for u in Us]
    states = [run_states(res, u, engine="scipy") for u in Us]
    for chunk in (64, 500, 4096):
        for washout, targets in ((0, "linear"), (150, "atanh")):
            want = fit_readout(states, Ys, washout=washout, targets=targets)
            got = fit_driven(res, Us, Ys, washout=washout, targets=targets, chunk=chunk)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="chunk must be an integer >= 1"):
        fit_driven(res, Us, Ys, chunk=0)
