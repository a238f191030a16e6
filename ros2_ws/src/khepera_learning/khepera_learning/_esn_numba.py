"""Compiled reservoir loop (the engine="numba" path of esn.run_states): x(t) = tanh(drive[t]
+ W x(t-1)) with W in CSR form, all T steps in one call. The same arithmetic as the numpy
path up to the summation order inside each row (numpy's np.add.reduceat also sums a row
left to right, so the two agree to rounding)."""
import math

from numba import njit


@njit(cache=True, error_model="numpy")
def run_csr(ptr, cols, val, drive, x0, X):
    T, n = drive.shape
    prev = x0
    for t in range(T):
        for i in range(n):
            acc = 0.0
            for k in range(ptr[i], ptr[i + 1]):
                acc += val[k] * prev[cols[k]]
            X[t, i] = math.tanh(drive[t, i] + acc)
        prev = X[t]
