"""Compiled reservoir loop (the engine="numba" path of esn.run_states): x(t) = tanh(drive[t]
+ W x(t-1)), all T steps in one call, with W in jagged-diagonal form.

Why this form: at N = 1000, density 0.05 a step is 50 000 multiply-adds read through an
index, and a row-by-row (CSR) loop waits on each row's chain of additions (about 45 us a
step here, scipy's product per step about 70 us with its call). Jagged diagonals hold the
j-th non-zero of every row side by side (rows sorted by length, longest first), so the loop
over rows for one j has no dependency between iterations; two diagonals per pass halve the
accumulator traffic (about 24 us a step). Each row's sum still runs left to right over its
columns, as scipy's CSR product does, so the sums are the same numbers bit for bit; gathers
(vgatherdpd) were slower than scalar loads on this machine, so the loop is left scalar.

tanh: sign(z) (1 - 2 / (exp(2|z|) + 1)) for |z| >= 0.625, Cephes' rational approximation
below, exp by Cephes' Pade form and a power of two; no library call, so the loop over the N
units vectorises (about 3 us per 1000 against 20 us for libm's tanh one by one). Within 2
ulp (relative) of np.tanh (tested); NaN stays NaN."""

import math

import numpy as np
from numba import carray, int64, njit, types, uintp
from numba.extending import intrinsic

_TANH_ONE = 20.0  # tanh(z) rounds to +-1.0 beyond this
_TANH_SMALL = 0.625  # Cephes' switch between the rational form and the exp form
# Cephes tanh.c: tanh(x) = x + x^3 P(x^2) / Q(x^2) for |x| < 0.625 (Q monic).
_TP = (-9.64399179425052238628e-1, -9.92877231001918586564e1, -1.61468768441708447952e3)
_TQ = (1.12811678491632931402e2, 2.23548839060100448583e3, 4.84406305325125486048e3)
# Cephes exp.c: exp(r) = 1 + 2 r P(r^2) / (Q(r^2) - r P(r^2)), |r| <= ln(2) / 2.
_EP = (1.26177193074810590878e-4, 3.02994407707441961300e-2, 9.99999999999999999910e-1)
_EQ = (3.00198505138664455042e-6, 2.52448340349684104192e-3, 2.27265548208155028766e-1, 2.00000000000000000009e0)
_LOG2E = 1.4426950408889634073599
_LN2_HI, _LN2_LO = 6.93145751953125e-1, 1.42860682030941723212e-6


@njit(cache=True, error_model="numpy", boundscheck=False, inline="always")
def _tanh(z):
    # Both forms are computed and one is selected (no branch), so that a loop over it vectorises.
    a = abs(z)
    s = a * a
    small = a + a * s * (((_TP[0] * s + _TP[1]) * s + _TP[2]) / (((s + _TQ[0]) * s + _TQ[1]) * s + _TQ[2]))
    x = 2.0 * min(a, _TANH_ONE)
    k = math.floor(x * _LOG2E + 0.5)  # exp(x) = 2^k exp(r), 2 <= k <= 58 here
    r = (x - k * _LN2_HI) - k * _LN2_LO
    rr = r * r
    px = r * ((_EP[0] * rr + _EP[1]) * rr + _EP[2])
    e = 1.0 + 2.0 * (px / ((((_EQ[0] * rr + _EQ[1]) * rr + _EQ[2]) * rr + _EQ[3]) - px))
    e *= float(int64(1) << int64(k))
    large = 1.0 - 2.0 / (e + 1.0)
    t = small if a < _TANH_SMALL else large
    t = math.copysign(t, z)
    return t if a == a else z


# Units up to which the accumulator lives on the stack (8 bytes each: 64 KiB, safe in any thread).
STACK_MAX = 8192


@intrinsic
def _stack_empty(typingctx, size):
    """A float64 buffer of `size` on the stack. Why: LLVM then knows that the stores into the
    accumulator cannot change the state read through the column indices (a heap array
    might be the same memory), so it vectorises the diagonal loops with gathers; about 25 %
    faster a step at N = 1000 here."""

    def codegen(context, builder, signature, args):
        return builder.alloca(context.get_value_type(types.float64), size=args[0])

    return types.CPointer(types.float64)(types.intp), codegen


@njit(cache=True, error_model="numpy", boundscheck=False, inline="always")
def _steps(order, off, cols, val, drive, prev, acc, X):
    T, n = drive.shape
    nj = len(off) - 1
    for t in range(T):
        acc[:] = 0.0
        j = 0
        while j + 1 < nj:  # diagonals j and j + 1: rows [0, m) have both
            a, b, c = off[j], off[j + 1], off[j + 2]
            m = c - b
            v1, k1, v2, k2 = val[a:b], cols[a:b], val[b:c], cols[b:c]
            for r in range(m):
                acc[r] = (acc[r] + v1[r] * prev[uintp(k1[r])]) + v2[r] * prev[uintp(k2[r])]
            for r in range(m, b - a):
                acc[r] += v1[r] * prev[uintp(k1[r])]
            j += 2
        if j < nj:
            a, b = off[j], off[j + 1]
            v1, k1 = val[a:b], cols[a:b]
            for r in range(b - a):
                acc[r] += v1[r] * prev[uintp(k1[r])]
        d = drive[t]
        for r in range(n):
            prev[r] = _tanh(acc[r] + d[r])
        for r in range(n):
            X[t, order[r]] = prev[r]


@njit(cache=True, error_model="numpy", boundscheck=False, nogil=True)
def run_jagged(order, off, cols, val, drive, x0, X, on_stack=True):
    """X[t, order[r]] = x_r(t) = tanh(drive[t, r] + sum_j val[off[j] + r] x_cols(t-1)) for
    t < T: drive (T, N) and x0 (N,) in the jagged order (unit order[r] at r), X (T, N) in
    the units' own order. The accumulator is on the stack when on_stack (the caller's
    choice: N <= STACK_MAX), else on the heap (the same numbers, not vectorised). Releases the
    interpreter lock (the fit's Gram runs meanwhile)."""
    n = len(x0)
    prev = x0.copy()
    if on_stack:
        _steps(order, off, cols, val, drive, prev, carray(_stack_empty(n), (n,)), X)
    else:
        _steps(order, off, cols, val, drive, prev, np.empty(n), X)


def jagged(w):
    """(order int64 (N,), off int64 (J + 1,), cols int32, val float64): W in jagged-diagonal
    form. order lists the rows longest first (ties in row order); diagonal j holds the j-th
    non-zero (columns left to right) of rows order[0], order[1], ... that have one, at
    off[j] + position; cols are positions in that order (the state is kept permuted)."""
    n = w.shape[0]
    rows, c = np.nonzero(w)  # row-major: columns ascending in each row
    lens = np.bincount(rows, minlength=n)
    order = np.argsort(-lens, kind="stable").astype(np.int64)
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    starts = np.concatenate([[0], np.cumsum(lens)])
    j = np.arange(len(rows)) - starts[rows]  # the non-zero's place in its row
    counts = np.bincount(j, minlength=int(lens.max(initial=0)))  # rows with a j-th non-zero
    off = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    at = off[j] + rank[rows]
    val = np.empty(len(rows))
    cols = np.empty(len(rows), dtype=np.int32)
    val[at] = w[rows, c]
    cols[at] = rank[c]
    return order, off, cols, val
