"""The back-propagation of the chapter-4 NN (khepera_learning.ffnn.train_backprop, numpy and
compiled paths) against a numerical gradient: one on-line step on one sample moves the
weights by exactly -learning_rate times the gradient of 0.5 ||f(x) - y||^2 (central
differences), so a wrong delta, sign or bias term shows at once."""

import numpy as np
import pytest

from khepera_learning.ffnn import FFNN, train_backprop


def numerical_gradient(net, g, x, y, h=1e-6):
    def loss(w):
        e = net.forward(w, x[None])[0] - y
        return 0.5 * float(e @ e)

    grad = np.empty_like(g)
    for i in range(len(g)):
        d = np.zeros_like(g)
        d[i] = h
        grad[i] = (loss(g + d) - loss(g - d)) / (2 * h)
    return grad


@pytest.mark.parametrize("engine", ["numpy", "numba"])
@pytest.mark.parametrize("n_in,hidden,out", [(8, 0, "tanh"), (12, 5, "tanh"), (6, (4, 3), "linear")])
def test_one_step_is_minus_the_learning_rate_times_the_gradient(engine, n_in, hidden, out):
    rng = np.random.default_rng(n_in)
    net = FFNN(n_in, hidden, 2, out)
    g0 = net.init_genome(rng, scale=0.5)
    x, y = rng.uniform(0, 1, n_in), rng.uniform(-0.5, 0.5, 2)
    lr = 1e-3
    g1, _ = train_backprop(net, g0, x[None], y[None], 1, lr, rng=0, engine=engine)
    np.testing.assert_allclose((g0 - g1) / lr, numerical_gradient(net, g0, x, y), rtol=1e-5, atol=1e-8)
