"""Noise drawn in parallel numba loops: one small generator per robot and stream.

The 'exact' and 'fast' sources (noise.py) draw with numpy, one call per robot or per
block, on one core: ~300 ns per robot-step for the 10 normals a noisy step needs (2
wheel, 8 IR), a serial part that bounds the two-thread speed-up of the fused loop
(bench/bench_floor.py). Here every robot has its own generator state for each of the
(wheel, ir, kick) streams, and a prange loop over robots fills the blocks, so the draws
run on every core and a robot's numbers depend only on its own seed: not on the batch
it is in, the chunking, the order of robots or the number of threads.

Generator: SFC64 (C. Doty-Humphrey's Small Fast Chaotic generator, 256-bit state), the
algorithm numpy ships as numpy.random.SFC64; tests/test_batch_parallel_noise.py holds
this loop's raw output to numpy's from the same state. It is written here because numpy's
generators can't be stepped per robot inside a numba prange loop. Seeding (ours, the
thesis has no word on it): the three state words from splitmix64 of (seed, stream), the
counter at 1, then 12 discarded outputs, as SFC64's own seeding discards 12.

Normals: the ziggurat of Marsaglia & Tsang (J. Stat. Softw. 5(8), 2000) with 256 layers
(r = 3.6541528853610088, v = 4.92867323399e-3, their 256-layer constants), the layer
from the low 8 bits of a 64-bit draw and the signed magnitude from its top 53 bits,
so the two never share bits (Doornik 2005's remark on the original); tables built here
from those two constants. A draw takes one 64-bit output 99 % of the time.

This is a new noise stream: its numbers are neither the pymunk simulator's ('exact')
nor FastNoise's. Results made with 'exact' or 'fast' are unchanged; a run says which
source it used (noise_source).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange, uint64

from khepera_common.disturbances import KICK_DRAWS_PER_STEP
from .kernels import HOT
from .noise import IR_DRAWS, WHEEL_DRAWS, WIDTH, _dummy

STREAMS = ("wheel", "ir", "kick")
SFC_DISCARD = 12  # outputs dropped after seeding (SFC64's own warm-up)
ZIG_LAYERS = 256
ZIG_R = 3.6541528853610088  # x of the base strip's right edge (Marsaglia & Tsang, 256 layers)
ZIG_V = 4.92867323399e-3  # area of each layer
_MAG_BITS = 53  # |hz| < 2^53: the top 53 bits after the index and sign bits


def ziggurat_tables():
    """(k (256,) uint64 acceptance bounds, w (256,) magnitude scales, f (256,) densities)
    of the 256-layer ziggurat (Marsaglia & Tsang's construction, in float64)."""
    n, m = ZIG_LAYERS, float(2**_MAG_BITS)
    k, w, f = np.zeros(n), np.zeros(n), np.zeros(n)
    dn = tn = ZIG_R
    q = ZIG_V / math.exp(-0.5 * dn * dn)
    k[0], k[1] = (dn / q) * m, 0.0
    w[0], w[n - 1] = q / m, dn / m
    f[0], f[n - 1] = 1.0, math.exp(-0.5 * dn * dn)
    for i in range(n - 2, 0, -1):
        dn = math.sqrt(-2.0 * math.log(ZIG_V / dn + math.exp(-0.5 * dn * dn)))
        k[i + 1] = (dn / tn) * m
        tn = dn
        f[i] = math.exp(-0.5 * dn * dn)
        w[i] = dn / m
    return k.astype(np.uint64), w, f


ZIG_K, ZIG_W, ZIG_F = ziggurat_tables()

_M64 = 0xFFFFFFFFFFFFFFFF
_GOLDEN = 0x9E3779B97F4A7C15


def splitmix64(x: int) -> tuple[int, int]:
    """(next state, output) of Vigna's splitmix64 on a Python int (exact 64-bit arithmetic)."""
    x = (x + _GOLDEN) & _M64
    z = x
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return x, z ^ (z >> 31)


@njit(**HOT)
def _rotl(x, k):
    return (x << uint64(k)) | (x >> uint64(64 - k))


# The helpers take the (B, 4) state array and a row, not a row view, and are compiled
# without reference counting (kernels.HOT): an array argument's incref/decref pair per call
# cost more than the draw itself (~100 ns a normal with it, measured).
@njit(**HOT)
def sfc_next(s, b):
    """Next 64-bit output of SFC64 state s[b] = (a, b, c, counter), advanced in place."""
    a, b_, c, w = s[b, 0], s[b, 1], s[b, 2], s[b, 3]
    tmp = a + b_ + w
    s[b, 3] = w + uint64(1)
    s[b, 0] = b_ ^ (b_ >> uint64(11))
    s[b, 1] = c + (c << uint64(3))
    s[b, 2] = _rotl(c, 24) + tmp
    return tmp


@njit(**HOT)
def _uniform(s, b):
    """(0, 1], 53 bits: never 0, so its log is finite."""
    return ((sfc_next(s, b) >> uint64(11)) + uint64(1)) * (1.0 / 9007199254740992.0)


@njit(**HOT)
def _tail(s, b, negative):
    """A draw beyond ZIG_R (Marsaglia's tail method)."""
    while True:
        x = -math.log(_uniform(s, b)) / ZIG_R
        y = -math.log(_uniform(s, b))
        if y + y >= x * x:
            return -(ZIG_R + x) if negative else ZIG_R + x


@njit(**HOT)
def normal(s, b, zk, zw, zf):
    """One standard normal from SFC64 state s[b] (ziggurat, 256 layers). The fast path
    (99 % of draws) is kept apart from the loop of the rare ones: with them in one loop the
    draw cost 27 ns instead of 3 (measured)."""
    u = sfc_next(s, b)
    i = int(u & uint64(0xFF))
    j = u >> uint64(64 - _MAG_BITS)  # magnitude: bits 11..63, disjoint from i and the sign
    if j < zk[i]:
        # +-x by a multiply, exact: as a branch on the sign bit (random) it mispredicted
        # half the time; fill_normals 7.4 -> 4.2 ns a draw (doc/batch_engine.md)
        return j * zw[i] * (1.0 - 2.0 * float((u >> uint64(8)) & uint64(1)))
    return _normal_slow(s, b, u, zk, zw, zf)


@njit(**HOT)
def _normal_slow(s, b, u, zk, zw, zf):
    """The wedge and tail cases of normal(), from the draw u that fell outside the fast path."""
    while True:
        i = int(u & uint64(0xFF))
        negative = (u >> uint64(8)) & uint64(1)
        j = u >> uint64(64 - _MAG_BITS)
        x = j * zw[i]
        if j < zk[i]:
            return -x if negative else x
        if i == 0:
            return _tail(s, b, negative)
        if zf[i] + _uniform(s, b) * (zf[i - 1] - zf[i]) < math.exp(-0.5 * x * x):
            return -x if negative else x
        u = sfc_next(s, b)


@njit(cache=True, parallel=True)
def fill_normals(state, on, out, zk, zw, zf):
    """out[b] (n, width) = the next n * width normals of state[b] (4,) for robots with on[b];
    zeros (and no draws) for the others. One robot's draws are in row order, so filling
    n rows at once or in pieces gives the same numbers."""
    for b in prange(out.shape[0]):
        if not on[b]:
            out[b, :, :] = 0.0
            continue
        for t in range(out.shape[1]):
            for k in range(out.shape[2]):
                out[b, t, k] = normal(state, b, zk, zw, zf)


@njit(cache=True)
def sfc_raw(state, n):
    """n raw 64-bit outputs of the SFC64 states (B, 4): (B, n), advanced in place (for the tests)."""
    out = np.zeros((state.shape[0], n), dtype=np.uint64)
    for b in range(state.shape[0]):
        for i in range(n):
            out[b, i] = sfc_next(state, b)
    return out


def sfc_states(seeds, stream: int) -> np.ndarray:
    """(B, 4) uint64 SFC64 states of robots with seeds (B,) for stream 0, 1, 2 (wheel, ir,
    kick): a, b, c from splitmix64 of the seed mixed with the stream, counter 1, then
    SFC_DISCARD outputs dropped."""
    seeds = [int(s) for s in np.asarray(seeds).reshape(-1)]
    if seeds and (min(seeds) < 0 or max(seeds) >= 1 << 64):
        raise ValueError("noise seeds must be integers in [0, 2**64)")
    st = np.zeros((len(seeds), 4), dtype=np.uint64)
    for b, seed in enumerate(seeds):
        x = seed ^ ((stream + 1) * _GOLDEN & _M64)
        words = []
        for _ in range(3):
            x, z = splitmix64(x)
            words.append(z)
        st[b] = words + [1]
    _discard(st, SFC_DISCARD)
    return st


@njit(cache=True)
def _discard(states, n):
    for b in range(states.shape[0]):
        for _ in range(n):
            sfc_next(states, b)


class ParallelNoise:
    """Per-robot SFC64 streams; `take_*` return (B, n, width) blocks and advance them.

    The same interface as noise.ExactNoise (engine.make_noise builds one for
    noise_source='parallel'). Robot b's numbers depend on seeds[b] alone."""

    def __init__(self, seeds, wheel_on: bool, ir_on: bool, kick_on):
        seeds = np.asarray(seeds).reshape(-1)
        self.wheel_on, self.ir_on = bool(wheel_on), bool(ir_on)
        self.kick_on = np.asarray(kick_on, dtype=bool).reshape(-1)
        if len(self.kick_on) != len(seeds):
            raise ValueError(f"kick_on has {len(self.kick_on)} entries for {len(seeds)} robots")
        self.states = [sfc_states(seeds, k) for k in range(len(STREAMS))]

    @property
    def n_robots(self) -> int:
        return len(self.kick_on)

    @classmethod
    def from_seed(cls, seed: int, n_robots: int, **on):
        """Robot b's seed is word b of SeedSequence(seed).generate_state(n_robots, uint64)."""
        seeds = np.random.SeedSequence(int(seed)).generate_state(max(n_robots, 1), np.uint64)[:n_robots]
        return cls(seeds, **on)

    def is_on(self, kind: str) -> bool:
        return {"wheel": self.wheel_on, "ir": self.ir_on, "kick": bool(self.kick_on.any())}[kind]

    def _take(self, kind, n, on):
        out = np.empty((self.n_robots, n, WIDTH[kind]))
        fill_normals(self.states[STREAMS.index(kind)], on, out, ZIG_K, ZIG_W, ZIG_F)
        return out

    def take_wheel(self, n: int) -> np.ndarray:
        if not self.wheel_on:
            return _dummy(self.n_robots, WHEEL_DRAWS)
        return self._take("wheel", n, np.ones(self.n_robots, dtype=bool))

    def take_ir(self, n: int) -> np.ndarray:
        if not self.ir_on:
            return _dummy(self.n_robots, IR_DRAWS)
        return self._take("ir", n, np.ones(self.n_robots, dtype=bool))

    def take_kick(self, n: int) -> np.ndarray:
        if not self.kick_on.any():
            return _dummy(self.n_robots, KICK_DRAWS_PER_STEP)
        return self._take("kick", n, self.kick_on)
