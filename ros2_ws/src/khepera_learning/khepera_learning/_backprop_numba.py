"""Compiled online back-propagation pass (the engine="numba" path of ffnn.train_backprop).

The same algorithm, the same sample order and the same update order as the numpy path
(every layer's delta computed with the weights before that sample's update); only the
floating-point summation order differs (numpy's matrix-vector products go through BLAS),
so the two paths agree to rounding, not bit for bit. numba is the batch engine's
dependency already; without it train_backprop falls back to numpy.
"""

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def sgd_pass(g, offsets, sizes, tanh_out, X, Y, order, lr, acts, deltas):
    """One pass over the samples in `order`, updating the flat genome g in place."""
    L = len(sizes) - 1
    for s in range(len(order)):
        n = order[s]
        for i in range(sizes[0]):
            acts[0, i] = X[n, i]
        for k in range(L):
            n_in, n_out, o = sizes[k], sizes[k + 1], offsets[k]
            last = k == L - 1
            for j in range(n_out):
                base = o + j * (n_in + 1)
                z = g[base + n_in]
                for i in range(n_in):
                    z += g[base + i] * acts[k, i]
                acts[k + 1, j] = math.tanh(z) if (not last or tanh_out) else z
        for j in range(sizes[L]):
            y = acts[L, j]
            e = y - Y[n, j]
            deltas[L, j] = e * (1.0 - y * y) if tanh_out else e
        for k in range(L - 1, -1, -1):
            n_in, n_out, o = sizes[k], sizes[k + 1], offsets[k]
            if k > 0:
                for i in range(n_in):
                    acc = 0.0
                    for j in range(n_out):
                        acc += g[o + j * (n_in + 1) + i] * deltas[k + 1, j]
                    h = acts[k, i]
                    deltas[k, i] = acc * (1.0 - h * h)
            for j in range(n_out):
                base = o + j * (n_in + 1)
                d = lr * deltas[k + 1, j]
                for i in range(n_in):
                    g[base + i] -= d * acts[k, i]
                g[base + n_in] -= d


@njit(cache=True, error_model="numpy")
def mse(g, offsets, sizes, tanh_out, X, Y, acts):
    """Mean over samples and outputs of the squared error."""
    L = len(sizes) - 1
    tot = 0.0
    for n in range(len(X)):
        for i in range(sizes[0]):
            acts[0, i] = X[n, i]
        for k in range(L):
            n_in, n_out, o = sizes[k], sizes[k + 1], offsets[k]
            last = k == L - 1
            for j in range(n_out):
                base = o + j * (n_in + 1)
                z = g[base + n_in]
                for i in range(n_in):
                    z += g[base + i] * acts[k, i]
                acts[k + 1, j] = math.tanh(z) if (not last or tanh_out) else z
        for j in range(sizes[L]):
            e = acts[L, j] - Y[n, j]
            tot += e * e
    return tot / (len(X) * sizes[L])


def buffers(sizes):
    m = int(max(sizes))
    return np.zeros((len(sizes), m)), np.zeros((len(sizes), m))
