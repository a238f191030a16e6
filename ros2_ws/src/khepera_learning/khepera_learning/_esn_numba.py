"""Compiled reservoir loop (the engine="numba" path of esn.run_states): x(t) = tanh(drive[t]
+ W x(t-1)) with W in CSR form, all T steps in one call. Each row's sum runs left to right as
in the numpy and scipy paths, so the engines agree to rounding.

tanh is computed as sign(z) t / (t + 2), t = expm1(2|z|): libm's tanh cost 45-70 ns a call on
this machine, expm1 less; the result is within 2 ulp (relative) of np.tanh (tested)."""
import math

import numpy as np
from numba import njit, uintp


_TANH_ONE = 20.0            # tanh(z) rounds to +-1.0 beyond this


@njit(cache=True, error_model="numpy", boundscheck=False, inline="always")
def _tanh(z):
    a = abs(z)
    if not a <= _TANH_ONE:
        return math.copysign(1.0, z)
    t = math.expm1(2.0 * a)
    return math.copysign(t / (t + 2.0), z)


@njit(cache=True, error_model="numpy", boundscheck=False)
def run_csr(ptr, cols, val, drive, x0, X):
    T, n = drive.shape
    prev = x0.copy()
    for t in range(T):
        for i in range(n):
            acc = 0.0
            k, end = ptr[i], ptr[i + 1]
            while k < end:
                acc += val[k] * prev[uintp(cols[k])]
                k += 1
            X[t, i] = _tanh(drive[t, i] + acc)
        for i in range(n):
            prev[i] = X[t, i]


def csr(w):
    """(ptr int64 (N + 1,), cols int32, val float64) of a square matrix, rows left to right."""
    rows, cols = np.nonzero(w)
    ptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=w.shape[0]))]).astype(np.int64)
    return ptr, cols.astype(np.int32), np.ascontiguousarray(w[rows, cols])
