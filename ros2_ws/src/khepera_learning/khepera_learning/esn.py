"""Echo State Networks (thesis §2.3.4, §4.3.2, Tables 4.1-4.2, §5.3.2).

Reservoir: N tanh units, inputs fully connected (W_in uniform in [-1, 1]), internal weights
zero with probability 1 - density, else uniform in [-0.5, 0.5], then rescaled so that the
largest eigenvalue modulus is the damping factor (spectral_radius). No leak, no reservoir
bias, no output feedback, no input -> output connection (§2.3.4, §4.5.2). The update is
synchronous (a matrix product; doc/thesis.md, ch. 2, notes the thesis' "asynchronous" remark
and its JAMA-based library): x(t) = tanh(W_in u(t) + W x(t-1)), x(-1) = 0 unless given.

Readout: y = g(W_out [x, 1]) (bias last), with g = tanh (the thesis' tanh outputs) or the
identity, fitted by linear regression after a washout (§2.2.2: beta = (Z^T Z)^-1 Z^T Y),
with an optional ridge term (on the weights only by default, as ReservoirPy's Ridge, or
on the bias too), which select_ridge chooses by blocked cross-validation on the training
data alone. The reactive ESN of Table 4.2 is density 0 (no recurrence).

Key readout (*not the thesis', whose §4.3-4.5 readouts regress the command): one linear
output per key (a command of a fixed table, e.g. the distinct commands a teleop teacher
gave), fitted to one-hot targets, and the model answers the key of the largest output
(argmax): it chooses one of the keys instead of averaging them. select_key_ridge chooses
its ridge by the same blocked cross-validation with held-out key accuracy as the criterion.

Start: x(-1) = 0, or, with `warmup` steps, the state reached by holding the first input
for that many steps from zero (warm_state): a controller then does not command from a
state it never saw in training (a zero state gave a one-step jolt such as (-16, -7)).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .blas import blas_limit

# atanh targets: |y| is clipped to this before atanh, so that targets of exactly +-1 (a
# saturated command) give a finite regression target (atanh(0.999) = 3.8). Thesis silent.
ATANH_CLIP = 0.999
# run_states steps W x as a sparse product when at most this share of W is non-zero.
SPARSE_FRACTION = 0.3
ENGINES = ("auto", "numpy", "numba", "scipy")
# Ridge penalties: "free" leaves the bias out of the penalty (ReservoirPy's Ridge, which
# centres the data; scikit-learn's Ridge too): shrinking the bias would pull every output
# toward 0 instead of toward its mean. "penalised" adds ridge * I to every coefficient.
# At ridge 0 (the thesis' plain regression) both are the same fit.
BIAS_PENALTIES = ("free", "penalised")
# select_ridge's default grid: 0 and the decades 1e-8 ... 1e2 (the states are in [-1, 1],
# so Z^T Z grows with the sample count: 1e2 on a few hundred samples is already strong).
RIDGE_GRID = (0.0,) + tuple(10.0**k for k in range(-8, 3))
CV_FOLDS = 5  # contiguous time blocks of select_ridge's cross-validation
# Steps a controller's reservoir holds its first input before the first command (0.8 ** 100
# = 2e-10: at the thesis' damping the zero start is forgotten to rounding).
WARMUP_STEPS = 100


@dataclass(frozen=True, eq=False)
class Reservoir:
    """A fixed reservoir: w_in (N, n_inputs), w (N, N). density, spectral_radius and seed
    record how random() drew it (None for a reservoir given as arrays)."""

    w_in: np.ndarray
    w: np.ndarray
    density: float | None = field(default=None, compare=False)
    spectral_radius: float | None = field(default=None, compare=False)
    seed: int | None = field(default=None, compare=False)

    @classmethod
    def random(
        cls, n: int = 100, density: float = 0.1, spectral_radius: float = 0.9, n_inputs: int = 8, seed: int = 0
    ) -> "Reservoir":
        """Thesis §2.3.4 / §4.3.2, all numbers from np.random.default_rng(seed): first W_in
        (N, n_inputs) U[-1, 1], then the (N, N) mask rng.random < density, then the (N, N)
        values U[-0.5, 0.5]; W = mask * values scaled to the spectral radius."""
        if not (isinstance(n, (int, np.integer)) and n >= 1) or not (0 <= density <= 1) or not (spectral_radius >= 0):
            raise ValueError(
                f"reservoir needs n >= 1, density in [0, 1], spectral_radius >= 0; "
                f"got {n}, {density}, {spectral_radius}"
            )
        if not (isinstance(n_inputs, (int, np.integer)) and n_inputs >= 1):
            raise ValueError(f"reservoir needs n_inputs >= 1, got {n_inputs!r}")
        rng = np.random.default_rng(seed)
        w_in = rng.uniform(-1.0, 1.0, (n, n_inputs))
        w = np.where(rng.random((n, n)) < density, rng.uniform(-0.5, 0.5, (n, n)), 0.0)
        radius = np.abs(np.linalg.eigvals(w)).max() if w.any() else 0.0
        if radius > 0:
            w = w * (spectral_radius / radius)
        return cls(w_in, w, float(density), float(spectral_radius), None if seed is None else int(seed))

    def __post_init__(self):
        w_in, w = np.asarray(self.w_in, dtype=float), np.asarray(self.w, dtype=float)
        if w.ndim != 2 or w.shape[0] != w.shape[1] or w_in.ndim != 2 or w_in.shape[0] != w.shape[0]:
            raise ValueError(f"reservoir needs w (N, N) and w_in (N, n_inputs); got {w.shape}, {w_in.shape}")
        object.__setattr__(self, "w_in", w_in)
        object.__setattr__(self, "w", w)

    @property
    def n(self) -> int:
        return self.w.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.w_in.shape[1]

    def radius(self) -> float:
        """The largest eigenvalue modulus of w (computed)."""
        return float(np.abs(np.linalg.eigvals(self.w)).max()) if self.w.any() else 0.0

    def meta(self) -> dict:
        return dict(
            n=self.n, n_inputs=self.n_inputs, density=self.density, spectral_radius=self.spectral_radius, seed=self.seed
        )


def esn_step(res: Reservoir, x, u) -> np.ndarray:
    """One synchronous update x' = tanh(W_in u + W x); x (N,) or (B, N), u (n_in,) or (B, n_in)."""
    return np.tanh(np.asarray(u, dtype=float) @ res.w_in.T + np.asarray(x, dtype=float) @ res.w.T)


def _inputs(res, U):
    U = np.asarray(U, dtype=float)
    if U.ndim != 2 or U.shape[1] != res.n_inputs:
        raise ValueError(f"inputs must have shape (T, {res.n_inputs}) for this reservoir, got {U.shape}")
    return U


def run_states(res: Reservoir, U, x0=None, engine: str = "auto") -> np.ndarray:
    """States X (T, N) driven by U (T, n_inputs) from x0 (default zeros): X[t] = x(t).

    engine: "numba" (a compiled loop over W in jagged-diagonal form, all steps in one call:
    _esn_numba), "scipy" (a scipy.sparse CSR product per step, ReservoirPy's own way),
    "numpy" (BLAS for a dense W, a gather and segment sum for a sparse one), or "auto": for
    a sparse W (<= SPARSE_FRACTION non-zero) numba when importable, else scipy when
    importable, else numpy; a dense W always uses numpy's BLAS. All engines agree to rounding
    (the numba and scipy sums are the same; their tanh differ by <= 2 ulp)."""
    U = _inputs(res, U)
    with blas_limit():
        return _stepper(res, engine)(U, x0)


def _stepper(res, engine):
    """run(U, x0=None, out=None) -> X for this reservoir on `engine` ("auto" resolved), its
    set-up (the sparse form of W) done once, so that fit_driven pays it once for all its
    chunks; X is out[:len(U)] when out (T_max, N) is given (fit_driven reuses two buffers:
    fresh pages cost a fault each, some 10 % of a step at N = 1000)."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    n = res.n

    def start(x0):
        return np.zeros(n) if x0 is None else np.array(x0, dtype=float).reshape(n)

    def states(U, out):
        return np.empty((len(U), n)) if out is None else out[: len(U)]

    def product_loop(w):
        """One step at a time, W x by w's own product (scipy's CSR or BLAS for a dense W)."""

        def run(U, x0=None, out=None):
            drive, x, X = U @ res.w_in.T, start(x0), states(U, out)
            for t in range(len(U)):
                z = w @ x
                z += drive[t]
                np.tanh(z, out=X[t])
                x = X[t]
            return X

        return run

    if not res.w.any():  # reactive ESN (density 0): no recurrence

        def run(U, x0=None, out=None):
            return np.tanh(U @ res.w_in.T, out=states(U, out))

        return run
    sparse = np.count_nonzero(res.w) <= SPARSE_FRACTION * n * n
    if engine == "auto":
        engine = "numpy"
        if sparse:
            engine = "numba" if _importable("numba") else "scipy" if _importable("scipy.sparse") else "numpy"
    if engine == "numba":
        from . import _esn_numba as nb

        order, off, cols, val = nb.jagged(res.w)
        w_in = np.ascontiguousarray(res.w_in[order])  # drive in the jagged order

        def run(U, x0=None, out=None):
            X = states(U, out)
            nb.run_jagged(order, off, cols, val, U @ w_in.T, start(x0)[order], X, n <= nb.STACK_MAX)
            return X

        return run
    if engine == "scipy":
        import scipy.sparse

        return product_loop(scipy.sparse.csr_array(res.w))
    if sparse:
        # A sparse W without numba or scipy: W x by a gather and a segment sum over the
        # non-empty rows (no BLAS call, whose threads only cost time on a product this small).
        rows, cols = np.nonzero(res.w)
        val = res.w[rows, cols]
        bounds = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
        starts = np.flatnonzero(np.diff(bounds))
        seg = bounds[starts]

        def run(U, x0=None, out=None):
            drive, x, X = U @ res.w_in.T, start(x0), states(U, out)
            prod = np.empty(len(val))
            for t in range(len(U)):
                np.multiply(x[cols], val, out=prod)
                z = drive[t].copy()
                z[starts] += np.add.reduceat(prod, seg)
                np.tanh(z, out=X[t])
                x = X[t]
            return X

        return run
    return product_loop(res.w)  # a dense W: numpy's BLAS


_IMPORTABLE: dict[str, bool] = {}


def _importable(name: str) -> bool:
    if name not in _IMPORTABLE:
        try:
            __import__(name)
            _IMPORTABLE[name] = True
        except ImportError:
            _IMPORTABLE[name] = False
    return _IMPORTABLE[name]


def _episodes(states, Y):
    if isinstance(states, np.ndarray) or (isinstance(states, Sequence) and len(states) and np.ndim(states[0]) == 1):
        return [np.asarray(states, dtype=float)], [np.asarray(Y, dtype=float)]
    S, Ys = [np.asarray(s, dtype=float) for s in states], [np.asarray(y, dtype=float) for y in Y]
    if len(S) != len(Ys):
        raise ValueError(f"{len(S)} state sequences but {len(Ys)} target sequences")
    return S, Ys


def normal_equations(states, Y, washout: int = 0, bias: bool = True, targets: str = "linear", chunk: int = 16384):
    """(A, B, count): A = Z^T Z, B = Z^T T accumulated in float64 over the episodes (after
    dropping `washout` rows of each), Z = [X, 1] (bias) or X, T = Y or atanh(Y)."""
    if targets not in ("linear", "atanh"):
        raise ValueError(f"targets must be 'linear' or 'atanh', got {targets!r}")
    if not (isinstance(washout, (int, np.integer)) and washout >= 0):
        raise ValueError(f"washout must be an integer >= 0, got {washout!r}")
    S, Ys = _episodes(states, Y)
    n = S[0].shape[1] if S[0].ndim == 2 else None
    n_out = None
    A = B = None
    count = 0
    for k, (X, Yk) in enumerate(zip(S, Ys)):
        if X.ndim != 2 or X.shape[1] != n:
            raise ValueError(f"states of episode {k} must have shape (T, {n}), got {X.shape}")
        if Yk.ndim == 1:
            Yk = Yk[:, None]
        if Yk.ndim != 2 or len(Yk) != len(X):
            raise ValueError(f"targets of episode {k} must have shape ({len(X)}, n_outputs), got {Yk.shape}")
        if n_out is None:
            n_out = Yk.shape[1]
            m = n + (1 if bias else 0)
            A, B = np.zeros((m, m)), np.zeros((m, n_out))
        elif Yk.shape[1] != n_out:
            raise ValueError(f"targets of episode {k} have {Yk.shape[1]} outputs, episode 0 has {n_out}")
        X, Yk = X[washout:], Yk[washout:]
        if targets == "atanh":
            Yk = np.arctanh(np.clip(Yk, -ATANH_CLIP, ATANH_CLIP))
        for s in range(0, len(X), chunk):
            _accumulate(A, B, X[s : s + chunk], Yk[s : s + chunk], bias)
        count += len(X)
    if count == 0:
        raise ValueError(f"no samples left after a washout of {washout} steps")
    return A, B, count


def _accumulate(A, B, Xc, Yc, bias):
    """A += Zc^T Zc, B += Zc^T Yc for Zc = [Xc, (1)] (the ones column from sums, not stored)."""
    n = Xc.shape[1]
    A[:n, :n] += Xc.T @ Xc
    B[:n] += Xc.T @ Yc
    if bias:
        sx = Xc.sum(axis=0)
        A[n, :n] += sx
        A[:n, n] += sx
        A[n, n] += len(Xc)
        B[n] += Yc.sum(axis=0)


def solve_readout(A, B, ridge: float = 0.0, free_last: bool = False) -> np.ndarray:
    """W_out (n_outputs, m) from the normal equations (A + ridge P) W^T = B, P = I, or I
    without its last diagonal entry when free_last (the bias, last, not penalised);
    np.linalg.solve, and the minimum-norm least-squares solution (lstsq) when the system is
    singular. free_last with ridge > 0 solves the same equations in centred form, as
    ReservoirPy's Ridge does (the bias = mean(y) - mean(x) W): saturated states make the
    uncentred system ill-conditioned (1e10 with 144 inputs), which cost 4e-8 on the bias."""
    if not (isinstance(ridge, (int, float, np.floating)) and np.isfinite(ridge) and ridge >= 0):
        raise ValueError(f"ridge must be a number >= 0, got {ridge!r}")
    if ridge and free_last:
        return _solve_centred(A, B, float(ridge))
    A = A + ridge * np.eye(len(A)) if ridge else A
    return _solve(A, B)


def _solve_centred(A, B, ridge):
    """A = [[X^T X, sx], [sx^T, n]], B = [[X^T Y], [sy]] (the bias row last): weights from
    the centred system (C + ridge I) W = D, then the unpenalised bias."""
    n = A[-1, -1]
    mx, my = A[-1, :-1] / n, B[-1] / n
    C = A[:-1, :-1] - n * np.outer(mx, mx)
    D = B[:-1] - n * np.outer(mx, my)
    W = _solve(C + ridge * np.eye(len(C)), D)  # (n_out, m - 1)
    return np.ascontiguousarray(np.concatenate([W, (my - W @ mx)[:, None]], axis=1))


def _solve(A, B):
    try:
        W = np.linalg.solve(A, B)
        if not np.isfinite(W).all():
            raise np.linalg.LinAlgError("non-finite solution")
        # A nearly singular system solves without an error but badly: check the residual.
        if np.linalg.norm(A @ W - B) > 1e-8 * max(1.0, np.linalg.norm(B)):
            raise np.linalg.LinAlgError("inaccurate solution")
    except np.linalg.LinAlgError:
        W = np.linalg.lstsq(A, B, rcond=None)[0]
    return np.ascontiguousarray(W.T)


def _free_bias(bias_penalty, bias):
    if bias_penalty not in BIAS_PENALTIES:
        raise ValueError(f"bias_penalty must be one of {BIAS_PENALTIES}, got {bias_penalty!r}")
    return bool(bias) and bias_penalty == "free"


def fit_readout(
    states,
    Y,
    washout: int = 0,
    ridge: float = 0.0,
    bias: bool = True,
    targets: str = "linear",
    bias_penalty: str = "free",
) -> np.ndarray:
    """Readout W_out (n_outputs, N + 1) (bias last; (n_outputs, N) with bias=False) by linear
    regression of Y (or atanh(Y), |Y| clipped to ATANH_CLIP) on the states after `washout`
    rows; ridge adds ridge to the diagonal of Z^T Z for every weight, and for the bias too
    when bias_penalty is "penalised" ("free", the default, is ReservoirPy's Ridge: the bias
    unpenalised). states/Y: arrays (T, N)/(T, n_out), or lists of them (one per episode,
    the washout dropped from each)."""
    free = _free_bias(bias_penalty, bias)
    with blas_limit():
        A, B, _ = normal_equations(states, Y, washout, bias, targets)
        return solve_readout(A, B, ridge, free)


def fit_driven(
    res: Reservoir,
    U,
    Y,
    washout: int = 0,
    ridge: float = 0.0,
    bias: bool = True,
    targets: str = "linear",
    readout_inputs: bool = False,
    chunk: int = 4096,
    bias_penalty: str = "free",
    warmup: int = 0,
) -> np.ndarray:
    """W_out fitted to the states of the reservoir driven by U (an array (T, n_inputs) or a
    list of episodes, each from a zero state), as fit_readout(run_states(...)) would, but
    without keeping the states: they are computed chunk by chunk, and each chunk's Z^T Z and
    Z^T Y are accumulated in a second thread while the reservoir runs the next chunk (BLAS
    releases the interpreter lock, and so does the compiled reservoir loop), so on two cores
    the fit costs little beyond the run. chunk: rows a chunk (4096: the last chunk's Gram,
    which nothing overlaps, stays short; 1000 units make it 33 MB). warmup: each episode
    starts from warm_state(res, its first input, warmup) instead of zero. Equal to
    fit_readout(run_states(...)) to rounding."""
    from concurrent.futures import ThreadPoolExecutor

    free = _free_bias(bias_penalty, bias)
    _check_warmup(warmup)
    if targets not in ("linear", "atanh"):
        raise ValueError(f"targets must be 'linear' or 'atanh', got {targets!r}")
    if not (isinstance(washout, (int, np.integer)) and washout >= 0):
        raise ValueError(f"washout must be an integer >= 0, got {washout!r}")
    Us = [U] if isinstance(U, np.ndarray) else list(U)
    Ys = [Y] if isinstance(Y, np.ndarray) else list(Y)
    if len(Us) != len(Ys):
        raise ValueError(f"{len(Us)} input sequences but {len(Ys)} target sequences")
    if not (isinstance(chunk, (int, np.integer)) and chunk >= 1):
        raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
    Us = [_inputs(res, u) for u in Us]
    n = res.n + (res.n_inputs if readout_inputs else 0)
    A = B = None
    count = 0
    run = _stepper(res, "auto")
    # Two state buffers, used in turn: the reservoir fills one while the other's Gram is
    # accumulated (waited for before that buffer is filled again).
    rows = min(chunk, max((len(u) for u in Us), default=0))
    bufs = [np.empty((rows, res.n)), np.empty((rows, res.n))]
    turn = 0
    with blas_limit(), ThreadPoolExecutor(max_workers=1) as pool:
        pending = None
        for k, (u, y) in enumerate(zip(Us, Ys)):
            y = np.asarray(y, dtype=float)
            y = y[:, None] if y.ndim == 1 else y
            if y.ndim != 2 or len(y) != len(u):
                raise ValueError(f"targets of episode {k} must have shape ({len(u)}, n_outputs), got {y.shape}")
            if A is None or B is None:  # set together, on the first episode
                m = n + (1 if bias else 0)
                A, B = np.zeros((m, m)), np.zeros((m, y.shape[1]))
            elif y.shape[1] != B.shape[1]:
                raise ValueError(f"targets of episode {k} have {y.shape[1]} outputs, episode 0 has {B.shape[1]}")
            if targets == "atanh":
                y = np.arctanh(np.clip(y, -ATANH_CLIP, ATANH_CLIP))
            x = warm_state(res, u[0], warmup) if warmup and len(u) else None
            for a in range(0, len(u), chunk):
                X = run(u[a : a + chunk], x, out=bufs[turn])
                x = X[-1].copy()
                lo = max(0, washout - a)  # rows of the washout in this chunk
                if lo >= len(X):
                    continue
                Z = np.concatenate([X[lo:], u[a + lo : a + chunk]], axis=1) if readout_inputs else X[lo:]
                if pending is not None:
                    pending.result()  # the other buffer is free again
                pending = pool.submit(_accumulate, A, B, Z, y[a + lo : a + chunk], bias)
                turn = 1 - turn
                count += len(Z)
        if pending is not None:
            pending.result()
        if count == 0:
            raise ValueError(f"no samples left after a washout of {washout} steps")
        # under the same one-thread limit: OpenBLAS's threads made this 101 x 101 solve
        # take 0.15 s on the shared machine, more than the whole fit at N = 100
        return solve_readout(A, B, ridge, free)


def _check_warmup(warmup):
    if not (isinstance(warmup, (int, np.integer)) and not isinstance(warmup, bool) and warmup >= 0):
        raise ValueError(f"warmup must be an integer >= 0 (steps), got {warmup!r}")


def warm_state(res: Reservoir, u0, steps: int = WARMUP_STEPS) -> np.ndarray:
    """The state (N,) after `steps` updates on the constant input u0 from zero: the state
    the reservoir settles to when it has seen u0 for a while (zeros for steps = 0)."""
    _check_warmup(steps)
    u0 = np.asarray(u0, dtype=float).reshape(1, -1)
    if not steps:
        return np.zeros(res.n)
    return run_states(res, np.repeat(_inputs(res, u0), steps, axis=0))[-1].copy()


@dataclass(frozen=True)
class RidgeSelection:
    """select_ridge's answer: the chosen ridge, the grid, and per grid value the validation
    MSE (pooled over the held-out blocks, in output space: g(readout) against Y)."""

    ridge: float
    grid: tuple
    val_mse: tuple
    folds: int

    def meta(self) -> dict:
        return dict(
            ridge=float(self.ridge),
            ridge_selection="blocked-cv",
            ridge_grid=[float(r) for r in self.grid],
            ridge_val_mse=[float(e) for e in self.val_mse],
            ridge_folds=int(self.folds),
        )


def blocked_folds(n: int, folds: int) -> list:
    """`folds` contiguous blocks (index arrays) covering 0..n-1 in order."""
    if not (isinstance(folds, (int, np.integer)) and 2 <= folds <= n):
        raise ValueError(f"cross-validation needs 2 <= folds <= samples ({n}), got {folds!r}")
    return np.array_split(np.arange(n), folds)


def select_ridge(
    res: Reservoir,
    U,
    Y,
    grid=RIDGE_GRID,
    folds: int = CV_FOLDS,
    washout: int = 0,
    targets: str = "atanh",
    readout_inputs: bool = False,
    bias_penalty: str = "free",
    warmup: int = 0,
) -> RidgeSelection:
    """The ridge of `grid` whose readout predicts held-out time blocks of the training data
    best: the states of every episode (from its start, as fit_driven runs them) are
    concatenated in time and cut into `folds` contiguous blocks; each block is predicted
    by the readout fitted on the others, and the grid value with the lowest pooled MSE of
    g(readout) against Y wins (the smallest such value on a tie). Nothing but U and Y is
    looked at: no closed-loop result chooses the ridge."""
    grid = tuple(float(r) for r in grid)
    if not grid or any(not (np.isfinite(r) and r >= 0) for r in grid):
        raise ValueError(f"the ridge grid needs values >= 0, got {grid!r}")
    if targets not in ("linear", "atanh"):
        raise ValueError(f"targets must be 'linear' or 'atanh', got {targets!r}")
    if not (isinstance(washout, (int, np.integer)) and washout >= 0):
        raise ValueError(f"washout must be an integer >= 0, got {washout!r}")
    free = _free_bias(bias_penalty, True)
    Z, Yo = _cv_rows(res, U, Y, washout, readout_inputs, warmup)
    T = np.arctanh(np.clip(Yo, -ATANH_CLIP, ATANH_CLIP)) if targets == "atanh" else Yo
    g = np.tanh if targets == "atanh" else (lambda z: z)
    blocks = blocked_folds(len(Z), folds)
    with blas_limit():
        parts = [(Z[b].T @ Z[b], Z[b].T @ T[b]) for b in blocks]
        A_all, B_all = sum(p[0] for p in parts), sum(p[1] for p in parts)
        sse = np.zeros(len(grid))
        for b, (A_k, B_k) in zip(blocks, parts):
            for i, r in enumerate(grid):
                W = solve_readout(A_all - A_k, B_all - B_k, r, free)
                e = g(Z[b] @ W.T) - Yo[b]
                sse[i] += float(np.sum(e * e))
    mse = sse / Yo.size
    best = int(np.argmin(mse))
    return RidgeSelection(grid[best], grid, tuple(mse.tolist()), int(folds))


def _cv_rows(res, U, Y, washout, readout_inputs, warmup):
    """(Z, Y): the readout rows of every episode (driven from its start state, the washout
    dropped from each) and their targets, concatenated in time (the cross-validations')."""
    _check_warmup(warmup)
    Us = [U] if isinstance(U, np.ndarray) else list(U)
    Ys = [Y] if isinstance(Y, np.ndarray) else list(Y)
    if len(Us) != len(Ys):
        raise ValueError(f"{len(Us)} input sequences but {len(Ys)} target sequences")
    Z, Yo = [], []
    for u, y in zip(Us, Ys):
        u = _inputs(res, u)
        y = np.asarray(y, dtype=float).reshape(len(u), -1)
        x0 = warm_state(res, u[0], warmup) if warmup and len(u) else None
        X = run_states(res, u, x0)
        Z.append(readout_features(X, u if readout_inputs else None)[washout:])
        Yo.append(y[washout:])
    return np.concatenate(Z), np.concatenate(Yo)


@dataclass(frozen=True)
class KeySelection:
    """select_key_ridge's answer: the chosen ridge, the grid, and per grid value the
    held-out key accuracy (share of held-out samples whose argmax key is the target's)."""

    ridge: float
    grid: tuple
    val_accuracy: tuple
    folds: int

    def meta(self) -> dict:
        return dict(
            ridge=float(self.ridge),
            ridge_selection="blocked-cv-key-accuracy",
            ridge_grid=[float(r) for r in self.grid],
            ridge_val_key_accuracy=[float(a) for a in self.val_accuracy],
            ridge_folds=int(self.folds),
        )


def one_hot(labels, n_keys: int) -> np.ndarray:
    """(T, n_keys) targets: 1 in column labels[t], 0 elsewhere."""
    labels = np.asarray(labels)
    if (
        labels.ndim != 1
        or labels.dtype.kind not in "iu"
        or (len(labels) and not (0 <= labels.min() and labels.max() < n_keys))
    ):
        raise ValueError(f"key labels must be integers in [0, {n_keys}), got {labels!r}")
    out = np.zeros((len(labels), n_keys))
    out[np.arange(len(labels)), labels] = 1.0
    return out


def select_key_ridge(
    res: Reservoir,
    U,
    labels,
    n_keys: int,
    grid=RIDGE_GRID,
    folds: int = CV_FOLDS,
    washout: int = 0,
    bias_penalty: str = "free",
    warmup: int = 0,
) -> KeySelection:
    """select_ridge for a key readout: labels (an integer array per episode, or one array)
    name each sample's key; the readout of one-hot targets is fitted on all blocks but one,
    and the grid value whose argmax names the held-out blocks' keys most often wins (the
    smallest such value on a tie, as select_ridge). Only U and the labels are looked at."""
    grid = tuple(float(r) for r in grid)
    if not grid or any(not (np.isfinite(r) and r >= 0) for r in grid):
        raise ValueError(f"the ridge grid needs values >= 0, got {grid!r}")
    free = _free_bias(bias_penalty, True)
    Ls = [labels] if isinstance(U, np.ndarray) else list(labels)
    Z, T = _cv_rows(res, U, [one_hot(lab, n_keys) for lab in Ls], washout, False, warmup)
    lab = np.argmax(T, axis=1)
    blocks = blocked_folds(len(Z), folds)
    with blas_limit():
        parts = [(Z[b].T @ Z[b], Z[b].T @ T[b]) for b in blocks]
        A_all, B_all = sum(p[0] for p in parts), sum(p[1] for p in parts)
        hits = np.zeros(len(grid))
        for b, (A_k, B_k) in zip(blocks, parts):
            for i, r in enumerate(grid):
                W = solve_readout(A_all - A_k, B_all - B_k, r, free)
                hits[i] += int(np.sum(np.argmax(Z[b] @ W.T, axis=1) == lab[b]))
    acc = hits / len(Z)
    best = int(np.argmax(acc))
    return KeySelection(grid[best], grid, tuple(acc.tolist()), int(folds))


def readout_features(X, U=None, bias: bool = True) -> np.ndarray:
    """The readout's input rows [x, (u), (1)] (T, m)."""
    parts = [np.asarray(X, dtype=float)]
    if U is not None:
        parts.append(np.asarray(U, dtype=float))
    if bias:
        parts.append(np.ones((len(parts[0]), 1)))
    return np.concatenate(parts, axis=1)


@dataclass(frozen=True, eq=False)
class ESNModel:
    """A reservoir and its readout. y(t) = g(W_out [x(t), (u(t)), 1]), g = tanh
    (out_activation "tanh") or the identity ("linear"). readout_inputs adds the inputs to
    the readout (the batch engine's option; the thesis' ESN has none). warmup: steps the
    reservoir holds its first input before the first output (run, start_state; 0: from a
    zero state). keys (K, n_outputs), a key readout (not the thesis'): w_out's K rows score
    the K keys and the output is keys[argmax(scores)] (scores: the raw outputs)."""

    reservoir: Reservoir
    w_out: np.ndarray
    out_activation: str = "tanh"
    readout_inputs: bool = False
    warmup: int = 0
    keys: np.ndarray | None = None

    def __post_init__(self):
        w_out = np.asarray(self.w_out, dtype=float)
        m = self.reservoir.n + (self.reservoir.n_inputs if self.readout_inputs else 0) + 1
        if w_out.ndim != 2 or w_out.shape[1] != m:
            raise ValueError(f"w_out must have shape (n_outputs, {m}) for this reservoir, got {w_out.shape}")
        if self.out_activation not in ("tanh", "linear"):
            raise ValueError(f"out_activation must be 'tanh' or 'linear', got {self.out_activation!r}")
        _check_warmup(self.warmup)
        object.__setattr__(self, "w_out", w_out)
        object.__setattr__(self, "warmup", int(self.warmup))
        if self.keys is not None:
            keys = np.asarray(self.keys, dtype=float)
            if keys.ndim != 2 or keys.shape[0] != w_out.shape[0] or not np.isfinite(keys).all():
                raise ValueError(
                    f"keys must be finite with shape ({w_out.shape[0]}, n_outputs), one per readout "
                    f"row, got {keys.shape}"
                )
            object.__setattr__(self, "keys", keys)

    @property
    def n(self) -> int:
        return self.reservoir.n

    @property
    def n_inputs(self) -> int:
        return self.reservoir.n_inputs

    @property
    def n_outputs(self) -> int:
        return self.w_out.shape[0] if self.keys is None else self.keys.shape[1]

    def _g(self, z):
        return np.tanh(z) if self.out_activation == "tanh" else z

    def scores(self, X, U=None) -> np.ndarray:
        """The readout's raw outputs (T, rows of w_out) of states X (a key readout's key scores)."""
        return self._g(readout_features(X, U if self.readout_inputs else None) @ self.w_out.T)

    def _choose(self, y):
        """The output of readout values y (..., rows): y itself, or a key readout's key of the
        largest score (the first on a tie)."""
        return y if self.keys is None else self.keys[np.argmax(y, axis=-1)]

    def readout(self, X, U=None) -> np.ndarray:
        """Outputs (T, n_outputs) of states X (T, N) (and inputs U when readout_inputs)."""
        return self._choose(self.scores(X, U))

    def run(self, U, x0=None) -> np.ndarray:
        """Outputs (T, n_outputs) for inputs U (T, n_inputs), state from x0 (default:
        start_state(U[0]), zeros without warm-up)."""
        U = _inputs(self.reservoir, U)
        if x0 is None and len(U):
            x0 = self.start_state(U[0])
        return self.readout(run_states(self.reservoir, U, x0), U)

    def step(self, x, u):
        """State in, state out: (x', y) for state x (N,) and input u (n_inputs,)."""
        u = np.asarray(u, dtype=float)
        x2 = esn_step(self.reservoir, x, u)
        z = np.concatenate([x2, u, [1.0]] if self.readout_inputs else [x2, [1.0]])
        return x2, self._choose(self._g(self.w_out @ z))

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.n)

    def start_state(self, u0) -> np.ndarray:
        """The state the first step starts from when the first input is u0: warm_state
        with this model's warm-up (zeros when warmup is 0)."""
        return warm_state(self.reservoir, u0, self.warmup)

    @classmethod
    def fit(
        cls,
        reservoir: Reservoir,
        U,
        Y,
        washout: int = 0,
        ridge: float = 0.0,
        targets: str = "atanh",
        readout_inputs: bool = False,
        bias_penalty: str = "free",
        warmup: int = 0,
    ) -> "ESNModel":
        """Drive the reservoir with U (or each episode of a list, each from its start state:
        zeros, or warm on its first input with warmup), fit the readout (atanh targets ->
        tanh outputs; linear targets -> linear outputs); fit_driven: the states are never
        all in memory, the fit overlaps the run."""
        w_out = fit_driven(
            reservoir,
            U,
            Y,
            washout=washout,
            ridge=ridge,
            bias=True,
            targets=targets,
            readout_inputs=readout_inputs,
            bias_penalty=bias_penalty,
            warmup=warmup,
        )
        return cls(reservoir, w_out, "tanh" if targets == "atanh" else "linear", readout_inputs, warmup)

    @classmethod
    def fit_keys(
        cls,
        reservoir: Reservoir,
        U,
        labels,
        keys,
        washout: int = 0,
        ridge: float = 0.0,
        bias_penalty: str = "free",
        warmup: int = 0,
    ) -> "ESNModel":
        """A key readout: one linear output per row of keys (K, n_outputs), fitted by ridge
        regression to one-hot targets of labels (an integer array per episode of U, the key
        index of each sample); the model outputs the key of the largest output."""
        keys = np.asarray(keys, dtype=float)
        Us = [U] if isinstance(U, np.ndarray) else list(U)
        Ls = [labels] if isinstance(U, np.ndarray) else list(labels)
        w_out = fit_driven(
            reservoir,
            Us,
            [one_hot(lab, len(keys)) for lab in Ls],
            washout=washout,
            ridge=ridge,
            bias=True,
            targets="linear",
            bias_penalty=bias_penalty,
            warmup=warmup,
        )
        return cls(reservoir, w_out, "linear", False, warmup, keys)

    def save(self, path, **meta):
        """An esn model file: w_in, w, w_out; meta n, n_inputs, n_outputs, density,
        spectral_radius, seed, out_activation, readout_inputs, warmup_steps, plus the
        caller's keys; a key readout adds the array keys and meta readout "key", n_keys
        (a file without them is a regression readout, as every earlier file)."""
        from .model_io import save_model

        base = dict(
            self.reservoir.meta(),
            n_outputs=self.n_outputs,
            out_activation=self.out_activation,
            readout_inputs=bool(self.readout_inputs),
            warmup_steps=self.warmup,
        )
        arrays = dict(w_in=self.reservoir.w_in, w=self.reservoir.w, w_out=self.w_out)
        if self.keys is not None:
            arrays["keys"] = self.keys
            base.update(readout="key", n_keys=int(len(self.keys)))
        return save_model(path, "esn", arrays, {**meta, **base})

    @classmethod
    def load(cls, path, expect_inputs=None, missing_warmup: int = 0):
        """(ESNModel, meta) from an esn model file; warmup from meta warmup_steps, or
        `missing_warmup` for a file without the key (one fitted from zero states: 0 runs it
        as it was fitted, a controller takes WARMUP_STEPS to start without a jolt)."""
        from .model_io import ModelFileError, load_model

        _check_warmup(missing_warmup)
        _, a, meta = load_model(path, expect_kind="esn", expect_inputs=expect_inputs)
        res = Reservoir(a["w_in"], a["w"], meta.get("density"), meta.get("spectral_radius"), meta.get("seed"))
        warmup = meta.get("warmup_steps", missing_warmup)
        if not (isinstance(warmup, int) and not isinstance(warmup, bool) and warmup >= 0):
            raise ModelFileError(f"{path}: meta key 'warmup_steps' must be an integer >= 0, got {warmup!r}")
        return cls(
            res,
            a["w_out"],
            meta.get("out_activation", "tanh"),
            bool(meta.get("readout_inputs", False)),
            warmup,
            a.get("keys"),
        ), meta
