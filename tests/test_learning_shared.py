"""One definition of each model: the batch engine's FFNN and Reservoir are khepera_learning's."""

import numpy as np

import khepera_learning.esn as esn
from khepera_learning.ffnn import FFNN as Net
from khepera_batch import ESN, FFNN, Reservoir


def test_batch_ffnn_is_the_learning_net():
    rng = np.random.default_rng(0)
    for h in (0, 2, 4, 8):
        ctrl, net = FFNN(h), Net(8, h, 2)
        assert ctrl.n_weights == net.n_weights
        G, U = rng.normal(size=(5, net.n_weights)), rng.uniform(0, 1, (5, 8))
        got = ctrl.forward(G, U)
        for k in range(5):
            np.testing.assert_allclose(got[k], net.forward(G[k], U[k]), rtol=0, atol=1e-15)


def test_batch_reservoir_is_the_learning_reservoir():
    assert Reservoir is esn.Reservoir
    res = Reservoir.random(30, 0.1, 0.9, seed=1)
    assert ESN(res).n_weights == 62
    try:
        ESN(esn.Reservoir.random(10, 0.1, 0.9, n_inputs=3, seed=0))
    except ValueError as e:
        assert "8 inputs" in str(e)
    else:
        raise AssertionError("a 3-input reservoir was accepted by the batch ESN")
