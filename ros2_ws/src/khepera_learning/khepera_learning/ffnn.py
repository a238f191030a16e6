"""Feed-forward neural nets (thesis §2.3.2, §2.3.3, §3.3.3, Tables 4.1-4.2).

Neurons compute y = f(sum_i w_i x_i + b) with the bias as a constant input 1 (§2.3.2);
linear inputs, tanh hidden units, tanh (or, for regression, linear) outputs; layers fully
connected layer to layer, no short-cuts. The thesis' chapter 3 nets (8 -> 0/2/4/8 -> 2)
have 18, 24, 46 and 90 weights.

One flat genome holds every weight. Layout, layer after layer (input side first), unit
after unit: that unit's input weights, then its bias. For one hidden layer this is: per
hidden unit its inputs then its bias, then per output its hidden inputs then its bias;
with no hidden layer, per output its inputs then its bias. The batch engine's kernel
reads exactly this layout (khepera_batch.controllers), so a genome evolved there and
a genome trained here are the same thing.

Back-propagation (§2.3.3): online, one sample at a time, the weights changed after each
sample by -learning_rate * d(0.5 ||f(x) - y||^2)/dw (the thesis' Delta w_ij = gamma
delta_j x_i); one iteration is one pass over all samples in a fresh random order ("drawn
randomly in each training step until all samples are selected once, and the process is
repeated").
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np

ACTIVATIONS = ("tanh", "linear")
# Table 4.1: "weights U[-1, 1]" and "learning rate 1e-2" for the back-propagated net; the
# same defaults are used wherever the thesis is silent (chapter 3's anticipation module).
INIT_SCALE = 1.0
LEARNING_RATE = 1e-2


def _hidden_tuple(hidden) -> tuple:
    if isinstance(hidden, (int, np.integer)) and not isinstance(hidden, bool):
        if hidden < 0:
            raise ValueError(f"hidden must be >= 0 units, got {hidden}")
        return () if hidden == 0 else (int(hidden),)
    try:
        sizes = tuple(hidden)
    except TypeError:
        raise ValueError(f"hidden must be an int or a sequence of ints, got {hidden!r}") from None
    for h in sizes:
        if not (isinstance(h, (int, np.integer)) and not isinstance(h, bool) and h >= 1):
            raise ValueError(f"hidden layer sizes must be integers >= 1, got {hidden!r}")
    return tuple(int(h) for h in sizes)


@dataclass(frozen=True)
class FFNN:
    """A feed-forward topology; the weights live in a separate flat genome (n_weights,).

    hidden: an int (0 = no hidden layer, h = one layer of h units) or a sequence of layer
    sizes. out_activation: "tanh" (the thesis' nets) or "linear"."""

    n_inputs: int = 8
    hidden: tuple = ()
    n_outputs: int = 2
    out_activation: str = "tanh"

    def __post_init__(self):
        object.__setattr__(self, "hidden", _hidden_tuple(self.hidden))
        for name in ("n_inputs", "n_outputs"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
            object.__setattr__(self, name, int(v))
        if self.out_activation not in ACTIVATIONS:
            raise ValueError(f"out_activation must be one of {ACTIVATIONS}, got {self.out_activation!r}")

    # ---- layout -------------------------------------------------------------------------
    @property
    def sizes(self) -> tuple:
        """Units per layer, inputs first: (n_inputs, *hidden, n_outputs)."""
        return (self.n_inputs, *self.hidden, self.n_outputs)

    @property
    def layer_shapes(self) -> list:
        """(out, in) of each layer's weight matrix (the bias not counted)."""
        s = self.sizes
        return [(s[i + 1], s[i]) for i in range(len(s) - 1)]

    @property
    def n_weights(self) -> int:
        return sum(o * (i + 1) for o, i in self.layer_shapes)

    def check_genome(self, genome) -> np.ndarray:
        g = np.asarray(genome, dtype=float)
        if g.shape != (self.n_weights,):
            raise ValueError(f"genome must have shape ({self.n_weights},) for {self.describe()}, got {g.shape}")
        return g

    def describe(self) -> str:
        return f"FFNN {'-'.join(map(str, self.sizes))} ({self.out_activation} outputs, {self.n_weights} weights)"

    def _augmented(self, genome) -> list:
        """Views (out, in + 1) into genome: each row a unit's input weights then its bias."""
        mats, start = [], 0
        for o, i in self.layer_shapes:
            mats.append(genome[start : start + o * (i + 1)].reshape(o, i + 1))
            start += o * (i + 1)
        return mats

    def unflatten(self, genome) -> list:
        """[(W (out, in), b (out,)), ...] layer by layer, input side first (copies)."""
        g = self.check_genome(genome)
        return [(m[:, :-1].copy(), m[:, -1].copy()) for m in self._augmented(g)]

    def flatten(self, layers) -> np.ndarray:
        """The genome (n_weights,) of [(W, b), ...]; inverse of unflatten."""
        layers = list(layers)
        if len(layers) != len(self.layer_shapes):
            raise ValueError(f"{self.describe()} has {len(self.layer_shapes)} layers, got {len(layers)}")
        parts = []
        for k, ((W, b), (o, i)) in enumerate(zip(layers, self.layer_shapes)):
            W, b = np.asarray(W, dtype=float), np.asarray(b, dtype=float)
            if W.shape != (o, i) or b.shape != (o,):
                raise ValueError(
                    f"layer {k} of {self.describe()} needs W {(o, i)} and b {(o,)}, got {W.shape} and {b.shape}"
                )
            parts.append(np.column_stack([W, b]).ravel())
        return np.concatenate(parts)

    def init_genome(self, rng, scale: float = INIT_SCALE) -> np.ndarray:
        """Weights and biases uniform in [-scale, scale] (Table 4.1: U[-1, 1])."""
        return np.random.default_rng(rng).uniform(-scale, scale, self.n_weights)

    # ---- evaluation ---------------------------------------------------------------------
    def _inputs(self, X, what="X"):
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        X2 = X[None, :] if single else X
        if X2.ndim != 2 or X2.shape[1] != self.n_inputs:
            raise ValueError(
                f"{what} must have shape (B, {self.n_inputs}) or ({self.n_inputs},) for "
                f"{self.describe()}, got {X.shape}"
            )
        return X2, single

    def _out(self, z):
        return np.tanh(z) if self.out_activation == "tanh" else z

    def activations(self, genome, X) -> list:
        """Every layer's outputs [X, h1, ..., y] for a batch X (B, n_inputs)."""
        g = self.check_genome(genome)
        X2, _ = self._inputs(X)
        mats = self._augmented(g)
        acts = [X2]
        for k, m in enumerate(mats):
            z = acts[-1] @ m[:, :-1].T + m[:, -1]
            acts.append(self._out(z) if k == len(mats) - 1 else np.tanh(z))
        return acts

    def forward(self, genome, X) -> np.ndarray:
        """Outputs (B, n_outputs) of one net on inputs X (B, n_inputs); a 1-D X gives (n_outputs,)."""
        _, single = self._inputs(X)
        y = self.activations(genome, X)[-1]
        return y[0] if single else y

    def forward_many(self, genomes, X) -> np.ndarray:
        """Net g on row g: genomes (G, n_weights), X (G, n_inputs) -> (G, n_outputs).
        What the batch engine's numpy reference steps (one net per robot)."""
        G = np.asarray(genomes, dtype=float)
        if G.ndim != 2 or G.shape[1] != self.n_weights:
            raise ValueError(f"genomes must have shape (G, {self.n_weights}) for {self.describe()}, got {G.shape}")
        X2, _ = self._inputs(X)
        if len(X2) != len(G):
            raise ValueError(
                f"inputs must have shape ({len(G)}, {self.n_inputs}) for {len(G)} genomes, got {np.shape(X)}"
            )
        a, start = X2, 0
        shapes = self.layer_shapes
        for k, (o, i) in enumerate(shapes):
            m = G[:, start : start + o * (i + 1)].reshape(len(G), o, i + 1)
            start += o * (i + 1)
            z = np.einsum("boi,bi->bo", m[:, :, :i], a) + m[:, :, i]
            a = self._out(z) if k == len(shapes) - 1 else np.tanh(z)
        return a

    def loss(self, genome, X, Y) -> float:
        """0.5 * mean over samples of ||f(x) - y||^2 (the quantity gradient() differentiates)."""
        X2, _ = self._inputs(X)
        e = self.forward(genome, X2) - self._targets(Y, len(X2))
        return 0.5 * float(np.mean(np.sum(e * e, axis=1)))

    def _targets(self, Y, n):
        Y = np.asarray(Y, dtype=float)
        Y2 = Y.reshape(1, -1) if Y.ndim == 1 and n == 1 else Y
        if Y2.shape != (n, self.n_outputs):
            raise ValueError(f"targets must have shape ({n}, {self.n_outputs}) for {self.describe()}, got {Y.shape}")
        return Y2

    def gradient(self, genome, x, y):
        """(loss, dloss/dgenome) with loss = 0.5 * mean over samples of ||f(x) - y||^2;
        x (n_inputs,) or (B, n_inputs), y (n_outputs,) or (B, n_outputs)."""
        g = self.check_genome(genome)
        X2, _ = self._inputs(x, "x")
        Y2 = self._targets(y, len(X2))
        mats = self._augmented(g)
        acts = self.activations(g, X2)
        e = acts[-1] - Y2
        loss = 0.5 * float(np.mean(np.sum(e * e, axis=1)))
        d = e / len(X2)
        if self.out_activation == "tanh":
            d = d * (1.0 - acts[-1] ** 2)
        grads = [None] * len(mats)
        for k in range(len(mats) - 1, -1, -1):
            a = acts[k]
            grads[k] = np.column_stack([d.T @ a, d.sum(axis=0)]).ravel()
            if k:
                d = (d @ mats[k][:, :-1]) * (1.0 - a * a)
        return loss, np.concatenate(grads)


def mse(net: FFNN, genome, X, Y) -> float:
    """Mean over samples and outputs of the squared error (the thesis' E(h), §4.2.3 and
    doc/thesis.md, is the sum: multiply by len(X) * n_outputs)."""
    X2, _ = net._inputs(X)
    e = net.forward(genome, X2) - net._targets(Y, len(X2))
    return float(np.mean(e * e))


def train_backprop(
    net: FFNN, genome0, X, Y, iterations: int, learning_rate: float = LEARNING_RATE, rng=None, engine: str = "auto"
):
    """Online back-propagation (§2.3.3): per iteration one pass over the samples in a fresh
    random order (rng.permutation), the weights changed after each sample by
    -learning_rate * gradient of 0.5 ||f(x) - y||^2 at that sample.

    rng: a numpy Generator or a seed. engine: "numpy", "numba" (a compiled pass, about two
    orders of magnitude faster on small nets; the same algorithm and sample order, equal to
    the numpy path to rounding) or "auto" (numba when it is installed). Returns (genome,
    history): the trained genome (a new array) and the training MSE (mean over samples and
    outputs) after each iteration, shape (iterations,)."""
    g = net.check_genome(genome0).copy()
    X2, _ = net._inputs(X)
    Y2 = net._targets(Y, len(X2))
    if len(X2) == 0:
        raise ValueError("train_backprop needs at least one sample")
    if not (isinstance(iterations, (int, np.integer)) and iterations >= 0):
        raise ValueError(f"iterations must be an integer >= 0, got {iterations!r}")
    if not (np.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"learning_rate must be > 0, got {learning_rate!r}")
    if engine not in ("auto", "numpy", "numba"):
        raise ValueError(f"engine must be 'auto', 'numpy' or 'numba', got {engine!r}")
    rng = np.random.default_rng(rng)
    if engine != "numpy":
        nb: ModuleType | None
        try:
            from . import _backprop_numba as nb
        except ImportError:
            if engine == "numba":
                raise
            nb = None
        if nb is not None:
            return _train_numba(nb, net, g, X2, Y2, int(iterations), float(learning_rate), rng)
    mats = net._augmented(g)  # views: updating them updates g
    L = len(mats)
    tanh_out = net.out_activation == "tanh"
    # a_aug[k]: layer k's input with a trailing 1 (the bias input), preallocated.
    a_aug = [np.ones(s + 1) for s in net.sizes[:-1]]
    Xc = np.ascontiguousarray(X2)
    history = np.empty(int(iterations))
    lr = float(learning_rate)
    for it in range(int(iterations)):
        for n in rng.permutation(len(Xc)):
            a_aug[0][:-1] = Xc[n]
            for k in range(L - 1):
                np.tanh(mats[k] @ a_aug[k], out=a_aug[k + 1][:-1])
            out = mats[-1] @ a_aug[-1]
            if tanh_out:
                np.tanh(out, out=out)
                d = (out - Y2[n]) * (1.0 - out * out)
            else:
                d = out - Y2[n]
            for k in range(L - 1, -1, -1):
                a = a_aug[k]
                if k:
                    h = a[:-1]
                    d_prev = (d @ mats[k][:, :-1]) * (1.0 - h * h)
                mats[k] -= lr * np.outer(d, a)
                if k:
                    d = d_prev
        history[it] = mse(net, g, Xc, Y2)
    return g, history


def _train_numba(nb, net, g, X, Y, iterations, lr, rng):
    sizes = np.array(net.sizes, dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum([o * (i + 1) for o, i in net.layer_shapes])])[:-1].astype(np.int64)
    acts, deltas = nb.buffers(net.sizes)
    X, Y = np.ascontiguousarray(X), np.ascontiguousarray(Y)
    tanh_out = net.out_activation == "tanh"
    history = np.empty(iterations)
    for it in range(iterations):
        nb.sgd_pass(g, offsets, sizes, tanh_out, X, Y, rng.permutation(len(X)), lr, acts, deltas)
        history[it] = nb.mse(g, offsets, sizes, tanh_out, X, Y, acts)
    return g, history
