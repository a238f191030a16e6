"""Controller families stepped with the robots: feed-forward nets (thesis §3.3.3) and
Echo State Networks (§2.3.4, ch. 5), a population of weight sets at once.

Each family gives
  - n_weights: the genome length;
  - kernel_args(genomes, res_of): arrays for episodes.run_episodes (the fused loop);
  - policy(genomes, gen_of): a numpy reference that steps B robots from Python
    (reset(), step(proximity) -> commands); the tests hold the kernel against it.
Inputs are the raw IR readings times in_scale (1/1023: values in [0, 1], §3.3.4
"normalised ... in [-1, 1]"); outputs y in [-1, 1] become integer wheel commands
rint(out_scale * y), out_scale = 20 (§3.3.4: integer commands in [-20, 20]); the
profile's command_mode (khepera_common.profiles) may round by truncation instead or keep
the floats (§3.3.4's floating-point runs): the kernel reads it from the model constants,
the numpy policies take it as `command_mode`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from khepera_common.profiles import quantise
from khepera_learning.esn import Reservoir  # noqa: F401 (the one reservoir definition, re-exported)
from khepera_learning.ffnn import FFNN as Net

from .episodes import FAM_ESN, FAM_FFNN

N_INPUTS = 8  # the eight IR sensors
IN_SCALE = 1.0 / 1023.0
OUT_SCALE = 20.0


def check_genomes(genomes, n_weights: int) -> np.ndarray:
    """(G, n_weights) float64 C-contiguous, finite; ValueError naming both sizes."""
    g = np.asarray(genomes, dtype=float)
    if g.ndim == 1:
        g = g[None, :]
    if g.ndim != 2 or g.shape[1] != n_weights:
        raise ValueError(f"genomes must have shape (G, {n_weights}) for this controller, got {np.shape(genomes)}")
    if not np.isfinite(g).all():
        raise ValueError("genomes must be finite")
    return np.ascontiguousarray(g)


def _commands(y, out_scale, command_mode="rint"):
    return quantise(out_scale * y, command_mode)


def _no_esn(n_genomes):
    """Dummy ESN arrays for a family without a reservoir (the kernel never reads them)."""
    return dict(
        res_of=np.zeros(n_genomes, dtype=np.int64),
        ptr=np.zeros((1, 1), dtype=np.int64),
        idx=np.zeros(0, dtype=np.int64),
        val=np.zeros(0),
        ro=np.zeros((1, 2, 1)),
        readout_inputs=False,
        n_res=0,
        leak=1.0,
    )


@dataclass(frozen=True)
class FFNN:
    """Thesis §3.3.3: 8 linear inputs and a bias -> `hidden` tanh units -> 2 tanh outputs,
    fully connected layer to layer (18, 24, 46, 90 weights for 0, 2, 4, 8 hidden).

    Genome layout: for each hidden unit its 8 input weights then its bias; then for each
    output its `hidden` weights then its bias (with no hidden layer: for each output its
    8 input weights then its bias)."""

    hidden: int = 0
    in_scale: float = IN_SCALE
    out_scale: float = OUT_SCALE

    def __post_init__(self):
        if not (isinstance(self.hidden, (int, np.integer)) and self.hidden >= 0):
            raise ValueError(f"hidden must be an integer >= 0, got {self.hidden!r}")

    @property
    def net(self) -> Net:
        """The topology in khepera_learning (one definition of the layout and the forward pass)."""
        return Net(N_INPUTS, self.hidden, 2)

    @property
    def n_weights(self) -> int:
        return self.net.n_weights

    def forward(self, genomes, inputs) -> np.ndarray:
        """(B, 2) outputs in [-1, 1] of nets genomes (B, n_weights) on inputs (B, 8)."""
        g = check_genomes(genomes, self.n_weights)
        u = np.asarray(inputs, dtype=float)
        if u.shape != (len(g), N_INPUTS):
            raise ValueError(f"inputs must have shape ({len(g)}, {N_INPUTS}) for {len(g)} genomes, got {u.shape}")
        return self.net.forward_many(g, u)

    def policy(self, genomes, gen_of=None, command_mode: str = "rint") -> "FFNNPolicy":
        g = check_genomes(genomes, self.n_weights)
        return FFNNPolicy(self, g, _gen_of(gen_of, len(g)), command_mode)

    def kernel_args(self, genomes, res_of=None) -> dict:
        g = check_genomes(genomes, self.n_weights)
        return dict(
            fam=FAM_FFNN,
            ffw=g,
            hidden=int(self.hidden),
            in_scale=float(self.in_scale),
            out_scale=float(self.out_scale),
            **_no_esn(len(g)),
        )


def _gen_of(gen_of, n_genomes):
    if gen_of is None:
        return np.arange(n_genomes)
    gen_of = np.asarray(gen_of, dtype=np.int64).reshape(-1)
    if len(gen_of) and (gen_of.min() < 0 or gen_of.max() >= n_genomes):
        raise ValueError(f"gen_of must index {n_genomes} genomes, got range [{gen_of.min()}, {gen_of.max()}]")
    return gen_of


@dataclass
class FFNNPolicy:
    """Numpy reference: robot b runs net gen_of[b]."""

    family: FFNN
    genomes: np.ndarray
    gen_of: np.ndarray
    command_mode: str = "rint"

    def reset(self):
        pass

    def step(self, proximity) -> np.ndarray:
        u = np.asarray(proximity, dtype=float) * self.family.in_scale
        return _commands(self.family.forward(self.genomes[self.gen_of], u), self.family.out_scale, self.command_mode)


# Reservoir: khepera_learning.esn.Reservoir (thesis §2.3.4, Table 4.1), imported above; the
# batch engine's ESN needs reservoirs with N_INPUTS inputs.


@dataclass(frozen=True)
class ESN:
    """Echo State Networks with evolved readouts (thesis ch. 5): x <- tanh(W_in u + W x),
    y = tanh(W_out [x, (u), 1]). Several reservoirs of the same size may be given; genome
    g uses reservoir res_of[g] (default 0: one reservoir per run, as in §5.3.2).
    leak < 1: the leaky-integrator update x <- (1 - leak) x + leak tanh(W_in u + W x), not
    the thesis' (ours: its reservoir does not hold the comb's count, results/ch5/memory).

    Genome layout: for each of the 2 outputs, N reservoir weights, then (readout_inputs)
    8 input weights, then the bias."""

    reservoirs: Sequence[Reservoir] | Reservoir
    readout_inputs: bool = False
    in_scale: float = IN_SCALE
    out_scale: float = OUT_SCALE
    leak: float = 1.0
    _csr: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not (isinstance(self.leak, (int, float)) and 0.0 < self.leak <= 1.0):
            raise ValueError(f"leak must be a number in (0, 1], got {self.leak!r}")
        res = [self.reservoirs] if isinstance(self.reservoirs, Reservoir) else list(self.reservoirs)
        if not res or any(r.n != res[0].n for r in res):
            raise ValueError(f"ESN needs 1 or more reservoirs of one size, got sizes {[r.n for r in res]}")
        if any(r.n_inputs != N_INPUTS for r in res):
            raise ValueError(
                f"the batch engine's ESN needs reservoirs with {N_INPUTS} inputs, got {[r.n_inputs for r in res]}"
            )
        object.__setattr__(self, "reservoirs", tuple(res))
        object.__setattr__(self, "_csr", esn_csr(res))

    @property
    def n(self) -> int:
        return self.reservoirs[0].n

    @property
    def n_weights(self) -> int:
        return 2 * (self.n + (N_INPUTS if self.readout_inputs else 0) + 1)

    def _res_of(self, res_of, n_genomes):
        if res_of is None:
            return np.zeros(n_genomes, dtype=np.int64)
        res_of = np.asarray(res_of, dtype=np.int64).reshape(-1)
        if len(res_of) != n_genomes:
            raise ValueError(f"res_of has {len(res_of)} entries for {n_genomes} genomes")
        if len(res_of) and (res_of.min() < 0 or res_of.max() >= len(self.reservoirs)):
            raise ValueError(f"res_of must index {len(self.reservoirs)} reservoirs")
        return res_of

    def kernel_args(self, genomes, res_of=None) -> dict:
        g = check_genomes(genomes, self.n_weights)
        ptr, idx, val = self._csr
        return dict(
            fam=FAM_ESN,
            ffw=np.zeros((1, 1)),
            hidden=0,
            res_of=self._res_of(res_of, len(g)),
            ptr=ptr,
            idx=idx,
            val=val,
            ro=np.ascontiguousarray(g.reshape(len(g), 2, -1)),
            readout_inputs=bool(self.readout_inputs),
            n_res=self.n,
            leak=float(self.leak),
            in_scale=float(self.in_scale),
            out_scale=float(self.out_scale),
        )

    def policy(self, genomes, gen_of=None, res_of=None, command_mode: str = "rint") -> "ESNPolicy":
        g = check_genomes(genomes, self.n_weights)
        return ESNPolicy(
            self,
            g.reshape(len(g), 2, -1),
            _gen_of(gen_of, len(g)),
            self._res_of(res_of, len(g)),
            command_mode=command_mode,
        )


def esn_csr(reservoirs):
    """[W_in | W] of every reservoir as one CSR matrix with absolute offsets: ptr (R, N + 1),
    idx, val. Row i holds all K = 8 input weights W_in[i, k] (zeros too) as columns 0..K-1,
    then W's nonzeros of row i as columns K + j, j increasing: the kernel's sum order
    (episodes.esn_lanes), x_i = tanh(sum_k W_in[i, k] u_k + sum_j W[i, j] x_j)."""
    n, n_in = reservoirs[0].n, N_INPUTS
    ptr = np.zeros((len(reservoirs), n + 1), dtype=np.int64)
    idx, val, base = [], [], 0
    for i, r in enumerate(reservoirs):
        rows, cols = np.nonzero(r.w)  # row-major: columns increasing in a row
        rows = np.concatenate([np.repeat(np.arange(n), n_in), rows])
        cols = np.concatenate([np.tile(np.arange(n_in), n), n_in + cols])
        vals = np.concatenate([r.w_in.reshape(-1), r.w[rows[n * n_in :], cols[n * n_in :] - n_in]])
        order = np.argsort(rows, kind="stable")  # inputs first within a row, then W
        ptr[i] = base + np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
        idx.append(cols[order])
        val.append(vals[order])
        base += len(cols)
    return ptr, np.concatenate(idx).astype(np.int64), np.concatenate(val).astype(float)


@dataclass
class ESNPolicy:
    """Numpy reference: robot b runs readout gen_of[b] on reservoir res_of[gen_of[b]]."""

    family: ESN
    readouts: np.ndarray  # (G, 2, m)
    gen_of: np.ndarray
    res_of: np.ndarray
    x: np.ndarray = None
    command_mode: str = "rint"

    def reset(self):
        self.x = np.zeros((len(self.gen_of), self.family.n))

    def step(self, proximity) -> np.ndarray:
        if self.x is None:
            self.reset()
        u = np.asarray(proximity, dtype=float) * self.family.in_scale
        res = [self.family.reservoirs[i] for i in self.res_of[self.gen_of]]
        w_in = np.stack([r.w_in for r in res])
        w = np.stack([r.w for r in res])
        new = np.tanh(np.einsum("bik,bk->bi", w_in, u) + np.einsum("bij,bj->bi", w, self.x))
        a = self.family.leak
        self.x = new if a == 1.0 else (1.0 - a) * self.x + a * new
        feats = [self.x, u] if self.family.readout_inputs else [self.x]
        z = np.concatenate(feats + [np.ones((len(u), 1))], axis=1)
        y = np.tanh(np.einsum("bom,bm->bo", self.readouts[self.gen_of], z))
        return _commands(y, self.family.out_scale, self.command_mode)
