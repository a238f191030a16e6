"""khepera_learning.ffnn: genome layout, forward, gradient, online back-propagation (§2.3.3)."""

import numpy as np
import pytest

from khepera_learning.ffnn import FFNN, mse, train_backprop


@pytest.mark.parametrize("hidden,n", [(0, 18), (2, 24), (4, 46), (8, 90)])
def test_thesis_nets_have_the_thesis_weight_counts(hidden, n):
    assert FFNN(8, hidden, 2).n_weights == n  # §3.3.3: 18, 24, 46, 90


@pytest.mark.parametrize("hidden", [0, 3, (4, 3), (2, 2, 2)])
def test_genome_weights_round_trip(hidden):
    net = FFNN(5, hidden, 3)
    g = np.random.default_rng(1).normal(size=net.n_weights)
    layers = net.unflatten(g)
    assert [W.shape for W, _ in layers] == net.layer_shapes
    np.testing.assert_array_equal(net.flatten(layers), g)


def test_layout_is_per_unit_inputs_then_bias():
    """The layout the batch kernel reads: per hidden unit its inputs then its bias, then per
    output its hidden inputs then its bias."""
    net = FFNN(2, 2, 1)
    g = np.arange(net.n_weights, dtype=float)
    (W1, b1), (W2, b2) = net.unflatten(g)
    np.testing.assert_array_equal(W1, [[0, 1], [3, 4]])
    np.testing.assert_array_equal(b1, [2, 5])
    np.testing.assert_array_equal(W2, [[6, 7]])
    np.testing.assert_array_equal(b2, [8])


def test_forward_against_a_direct_computation():
    net = FFNN(8, 4, 2)
    rng = np.random.default_rng(2)
    g, X = rng.normal(size=net.n_weights), rng.uniform(-1, 1, (7, 8))
    (W1, b1), (W2, b2) = net.unflatten(g)
    want = np.tanh(np.tanh(X @ W1.T + b1) @ W2.T + b2)
    np.testing.assert_allclose(net.forward(g, X), want, rtol=0, atol=1e-14)
    np.testing.assert_allclose(net.forward(g, X[3]), want[3], rtol=0, atol=1e-14)
    G = rng.normal(size=(7, net.n_weights))
    many = net.forward_many(G, X)
    for k in range(7):
        np.testing.assert_allclose(many[k], net.forward(G[k], X[k]), rtol=0, atol=1e-14)
    lin = FFNN(8, 0, 2, "linear")
    ((W, b),) = lin.unflatten(g[:18])
    np.testing.assert_allclose(lin.forward(g[:18], X), X @ W.T + b, atol=1e-14)


@pytest.mark.parametrize(
    "n_in,hidden,n_out,act",
    [(8, 0, 2, "tanh"), (8, 2, 2, "tanh"), (2, 0, 1, "linear"), (3, (4, 3), 2, "linear"), (5, 8, 1, "tanh")],
)
def test_gradient_matches_finite_differences(n_in, hidden, n_out, act):
    net = FFNN(n_in, hidden, n_out, act)
    rng = np.random.default_rng(3)
    g = rng.normal(scale=0.7, size=net.n_weights)
    X, Y = rng.uniform(-1, 1, (6, n_in)), rng.uniform(-1, 1, (6, n_out))
    for x, y in ((X, Y), (X[0], Y[0])):
        loss, dg = net.gradient(g, x, y)
        assert loss == pytest.approx(net.loss(g, np.atleast_2d(x), np.atleast_2d(y)), rel=1e-12)
        h = 1e-6
        num = np.array(
            [
                (
                    net.loss(g + h * e, np.atleast_2d(x), np.atleast_2d(y))
                    - net.loss(g - h * e, np.atleast_2d(x), np.atleast_2d(y))
                )
                / (2 * h)
                for e in np.eye(net.n_weights)
            ]
        )
        np.testing.assert_allclose(dg, num, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_backprop_learns_a_linear_map_and_same_seed_gives_same_numbers(engine):
    rng = np.random.default_rng(4)
    A = np.array([[0.5, -0.3], [0.2, 0.1], [-0.4, 0.6]])
    X = rng.uniform(-1, 1, (200, 3))
    Y = X @ A + [0.1, -0.2]
    net = FFNN(3, 0, 2, "linear")
    g0 = net.init_genome(5)
    g, hist = train_backprop(net, g0, X, Y, iterations=40, learning_rate=0.05, rng=6, engine=engine)
    assert hist.shape == (40,) and hist[-1] < 1e-10 < hist[0]
    assert mse(net, g, X, Y) == pytest.approx(hist[-1], rel=1e-9, abs=1e-20)
    ((W, b),) = net.unflatten(g)
    np.testing.assert_allclose(W, A.T, atol=1e-5)
    g2, hist2 = train_backprop(net, g0, X, Y, iterations=40, learning_rate=0.05, rng=6, engine=engine)
    np.testing.assert_array_equal(g, g2)
    np.testing.assert_array_equal(hist, hist2)
    g3, _ = train_backprop(net, g0, X, Y, iterations=40, learning_rate=0.05, rng=7, engine=engine)
    assert not np.array_equal(g, g3)
    np.testing.assert_array_equal(g0, net.init_genome(5))  # genome0 untouched


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_backprop_is_online_in_a_fresh_random_order(engine):
    """One iteration equals the per-sample updates done by hand in rng.permutation order."""
    net = FFNN(2, 2, 1)
    rng = np.random.default_rng(8)
    X, Y = rng.uniform(-1, 1, (5, 2)), rng.uniform(-0.5, 0.5, (5, 1))
    g0 = net.init_genome(9)
    got, _ = train_backprop(net, g0, X, Y, iterations=2, learning_rate=0.1, rng=10, engine=engine)
    g, order_rng = g0.copy(), np.random.default_rng(10)
    for _ in range(2):
        for n in order_rng.permutation(5):
            g = g - 0.1 * net.gradient(g, X[n], Y[n])[1]
    np.testing.assert_allclose(got, g, rtol=0, atol=1e-14)


@pytest.mark.parametrize("hidden,act", [(0, "tanh"), (3, "linear"), ((4, 3), "tanh")])
def test_numpy_and_numba_engines_agree(hidden, act):
    net = FFNN(5, hidden, 2, act)
    rng = np.random.default_rng(15)
    X, Y = rng.uniform(-1, 1, (150, 5)), rng.uniform(-0.8, 0.8, (150, 2))
    g0 = net.init_genome(16)
    a, ha = train_backprop(net, g0, X, Y, iterations=20, learning_rate=0.02, rng=17, engine="numpy")
    b, hb = train_backprop(net, g0, X, Y, iterations=20, learning_rate=0.02, rng=17, engine="numba")
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ha, hb, rtol=1e-10, atol=0)


def test_tanh_net_with_hidden_units_learns():
    rng = np.random.default_rng(11)
    X = rng.uniform(-1, 1, (300, 2))
    Y = np.tanh(np.sin(2 * X[:, :1]) * X[:, 1:])
    net = FFNN(2, 8, 1)
    g, hist = train_backprop(net, net.init_genome(12), X, Y, iterations=60, learning_rate=0.05, rng=13)
    assert hist[-1] < 0.2 * hist[0]


def test_bad_arguments_name_the_sizes():
    net = FFNN(8, 2, 2)
    with pytest.raises(ValueError, match=r"genome must have shape \(24,\)"):
        net.forward(np.zeros(18), np.zeros((1, 8)))
    with pytest.raises(ValueError, match=r"shape \(B, 8\)"):
        net.forward(np.zeros(24), np.zeros((3, 7)))
    with pytest.raises(ValueError, match="hidden"):
        FFNN(8, -1)
    with pytest.raises(ValueError, match="out_activation"):
        FFNN(8, 0, 2, "relu")
    with pytest.raises(ValueError, match="layer 0"):
        net.flatten([(np.zeros((2, 7)), np.zeros(2)), (np.zeros((2, 2)), np.zeros(2))])
