"""The pymunk simulator's per-robot generators (simulator.spawn_robot_rngs), built ~7x
faster for thousands of robots.

spawn_robot_rngs(seed, n) gives robot i the generators default_rng(SeedSequence(seed,
spawn_key=(i, k))) for k = 0, 1, 2 (wheel, ir, kick). Building one SeedSequence and PCG64
in Python costs ~13 us, ~40 us per robot, as much as the robot's whole 200-step episode
in the fused loop. Here numpy's SeedSequence hash (numpy/random/bit_generator.pyx:
hashmix, mix, mix_entropy, generate_state) runs vectorised over all robots, and each PCG64
is seeded from its precomputed state words. The result is checked against numpy's own
SeedSequence once per process; if numpy ever changes it, the slow path is used.
"""

from __future__ import annotations

import numpy as np
from numpy.random import PCG64, Generator, SeedSequence
from numpy.random.bit_generator import ISeedSequence

INIT_A, MULT_A, INIT_B, MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
MIX_MULT_L, MIX_MULT_R, XSHIFT = 0xCA01F9DD, 0x4973F715, 16
POOL_SIZE = 4
STREAMS = 3  # wheel, ir, kick
_MASK = 0xFFFFFFFF


class _Fixed(ISeedSequence):
    """A seed sequence that hands PCG64 state words computed beforehand."""

    def __init__(self, words):
        self.words = words

    def generate_state(self, n_words, dtype=np.uint32):
        if n_words != 4 or np.dtype(dtype) != np.uint64:
            raise ValueError("only PCG64's 4 uint64 words are precomputed")
        return self.words


def _hashmix(value, hc):
    """(hashed uint32 array, next hash constant)."""
    value = value ^ np.uint32(hc)
    hc = (hc * MULT_A) & _MASK
    value = value * np.uint32(hc)
    return value ^ (value >> np.uint32(XSHIFT)), hc


def _mix(x, y):
    r = np.uint32(MIX_MULT_L) * x - np.uint32(MIX_MULT_R) * y
    return r ^ (r >> np.uint32(XSHIFT))


def pcg64_states(entropy: np.ndarray) -> np.ndarray:
    """(E, 4) uint64 PCG64 seed words of SeedSequence(entropy words) for (E, L) uint32
    entropy arrays (run entropy padded to the pool size, then the spawn key)."""
    entropy = entropy.astype(np.uint32)
    n_words = entropy.shape[1]
    pool, hc = [], INIT_A
    for i in range(POOL_SIZE):
        src = entropy[:, i] if i < n_words else np.zeros(len(entropy), dtype=np.uint32)
        v, hc = _hashmix(src, hc)
        pool.append(v)
    for i_src in range(POOL_SIZE):
        for i_dst in range(POOL_SIZE):
            if i_src != i_dst:
                v, hc = _hashmix(pool[i_src], hc)
                pool[i_dst] = _mix(pool[i_dst], v)
    for i_src in range(POOL_SIZE, n_words):
        for i_dst in range(POOL_SIZE):
            v, hc = _hashmix(entropy[:, i_src], hc)
            pool[i_dst] = _mix(pool[i_dst], v)
    out, hc = np.zeros((len(entropy), 8), dtype=np.uint32), INIT_B
    for i in range(8):
        v = pool[i % POOL_SIZE] ^ np.uint32(hc)
        hc = (hc * MULT_B) & _MASK
        v = v * np.uint32(hc)
        out[:, i] = v ^ (v >> np.uint32(XSHIFT))
    return np.ascontiguousarray(out.astype("<u4").view("<u8").astype(np.uint64))


def _entropy(seeds, key0):
    """(E * 3, 6) words of SeedSequence(seed, spawn_key=(key0, k)), k = 0..2: the seed as
    four little-endian 32-bit words (numpy pads small entropy to the pool size when there
    is a spawn key), then the two key words."""
    seeds, key0 = [int(s) for s in seeds], [int(i) for i in key0]
    if min(seeds + key0, default=0) < 0 or max(key0, default=0) >= 1 << 32:
        raise OverflowError("seed or key outside the fast path")
    n = len(seeds)
    words = np.zeros((n, STREAMS, POOL_SIZE + 2), dtype=np.uint32)
    if max(seeds, default=0) < 1 << 64:
        s64 = np.array(seeds, dtype=np.uint64)
        words[:, :, 0] = (s64 & np.uint64(_MASK)).astype(np.uint32)[:, None]
        words[:, :, 1] = (s64 >> np.uint64(32)).astype(np.uint32)[:, None]
    else:
        if max(seeds) >= 1 << 128:
            raise OverflowError("seed outside the fast path")
        for j in range(POOL_SIZE):
            words[:, :, j] = np.array([(s >> (32 * j)) & _MASK for s in seeds], dtype=np.uint32)[:, None]
    words[:, :, POOL_SIZE] = np.array(key0, dtype=np.uint32)[:, None]
    words[:, :, POOL_SIZE + 1] = np.arange(STREAMS, dtype=np.uint32)[None, :]
    return words.reshape(-1, POOL_SIZE + 2)


def _reference(seed, key0):
    return [SeedSequence(seed, spawn_key=(key0, k)).generate_state(4, np.uint64) for k in range(STREAMS)]


def _fast_path_works() -> bool:
    probe = [(0, 0), (12345, 7), ((1 << 63) - 25, 3), ((1 << 90) + 5, 1)]
    states = pcg64_states(_entropy([s for s, _ in probe], [i for _, i in probe]))
    want = np.concatenate([_reference(s, i) for s, i in probe])
    return np.array_equal(states, want.reshape(states.shape))


_FAST = None


def robot_rngs(seeds, key0, used=(True, True, True)) -> list:
    """Per robot (wheel, ir, kick) generators of SeedSequence(seeds[b], spawn_key=(key0[b], k)):
    spawn_robot_rngs(s, n)[i] is robot_rngs([s] * n, range(n))[i]. A stream that is not
    `used` is None (its generator isn't built)."""
    global _FAST
    if _FAST is None:
        _FAST = _fast_path_works()
    seeds, key0 = list(seeds), list(key0)
    if len(seeds) != len(key0):
        raise ValueError(f"{len(seeds)} seeds for {len(key0)} spawn keys")
    try:
        if not _FAST:
            raise OverflowError
        states = pcg64_states(_entropy(seeds, key0)).reshape(len(seeds), STREAMS, 4)
    except OverflowError:
        return [
            tuple(
                np.random.default_rng(c) if u else None
                for c, u in zip(SeedSequence(int(s), spawn_key=(int(i),)).spawn(STREAMS), used)
            )
            for s, i in zip(seeds, key0)
        ]
    return [tuple(Generator(PCG64(_Fixed(st[k]))) if used[k] else None for k in range(STREAMS)) for st in states]
