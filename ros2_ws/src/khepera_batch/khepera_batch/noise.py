"""Standard normal blocks for the kernels, drawn from the pymunk simulator's generators.

simulator.spawn_robot_rngs gives each robot (wheel, ir, kick) generators; per step the
simulator draws wheel.standard_normal(2) (if wheel noise is on), kick.standard_normal(3)
(if the robot has kicks) and ir.standard_normal(8) at each sensing (reset included, if IR
noise is on). A generator's standard_normal((n, k)) yields the same numbers as n calls of
standard_normal(k) (tests/test_batch_noise.py checks it), so drawing blocks gives the
simulator's numbers with one numpy call per robot and block instead of one per step
(the generators themselves are built by seeding.py, ~7x faster than spawn_robot_rngs).

Two sources:
  ExactNoise: those per-robot streams (from one seed for B robots, as Simulator(n_robots=B,
              seed), or one seed per robot, as B one-robot Simulators);
  FastNoise:  one generator for all robots and blocks: the same distribution and
              reproducible from its seed, not the simulator's numbers; it skips the
              per-robot generators and per-robot calls (doc/batch_engine.md).
A block of noise that is off is a 1-row dummy of zeros (the kernels read row 0 of it).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

from khepera_common.disturbances import KICK_DRAWS_PER_STEP
from .seeding import robot_rngs

WHEEL_DRAWS, IR_DRAWS = 2, 8
WIDTH = {"wheel": WHEEL_DRAWS, "ir": IR_DRAWS, "kick": KICK_DRAWS_PER_STEP}


def _used(wheel_on, ir_on, kick_on):
    """Which of the (wheel, ir, kick) generators are drawn from at all."""
    return bool(wheel_on), bool(ir_on), bool(np.any(kick_on))


def _groups(n: int, threads: int) -> list[tuple[int, int]]:
    """[lo, hi) bounds of at most `threads` contiguous groups of n robots (at least one);
    none smaller than _MIN_GROUP robots, which is not worth a thread."""
    k = max(1, min(int(threads), n // _MIN_GROUP))
    cuts = [n * i // k for i in range(k + 1)]
    return list(zip(cuts[:-1], cuts[1:]))


_MIN_GROUP = 16


def _dummy(n_robots, width):
    return np.zeros((n_robots, 1, width))


class ExactNoise:
    """Per-robot streams; `take_*` return (B, n, width) blocks and advance the streams."""

    def __init__(self, rngs, wheel_on: bool, ir_on: bool, kick_on, threads: int | None = None):
        self.rngs = list(rngs)
        self.threads = threads  # None: numba.get_num_threads() at each draw
        self.wheel_on, self.ir_on = bool(wheel_on), bool(ir_on)
        self.kick_on = np.asarray(kick_on, dtype=bool).reshape(-1)
        if len(self.kick_on) != len(self.rngs):
            raise ValueError(f"kick_on has {len(self.kick_on)} entries for {len(self.rngs)} robots")

    @property
    def n_robots(self) -> int:
        return len(self.rngs)

    def is_on(self, kind: str) -> bool:
        return {"wheel": self.wheel_on, "ir": self.ir_on, "kick": bool(self.kick_on.any())}[kind]

    @classmethod
    def from_seed(cls, seed: int, n_robots: int, **on):
        """Robot b gets spawn_robot_rngs(seed, n_robots)[b], as in Simulator(n_robots, seed)."""
        return cls(robot_rngs([int(seed)] * n_robots, range(n_robots), _used(**on)), **on)

    @classmethod
    def from_seeds(cls, seeds, **on):
        """Robot b gets spawn_robot_rngs(seeds[b], 1)[0], as in Simulator(seed=seeds[b])."""
        seeds = [int(s) for s in np.asarray(seeds).reshape(-1)]
        return cls(robot_rngs(seeds, [0] * len(seeds), _used(**on)), **on)

    def _take(self, which, width, n, on):
        """Robot b's next n rows from its own generator. The robots are split in contiguous
        groups filled by as many threads as numba's kernels use: numpy's fill releases the
        GIL, each robot's numbers come from its generator alone, so they are the same for
        any thread count (tests/test_batch_noise.py). Drawn on one thread, the simulator's
        noise was a sixth of a physics robot-step at two threads (doc/batch_engine.md)."""
        out = np.zeros((len(self.rngs), n, width))

        def fill(lo, hi):
            for b in range(lo, hi):
                if on[b]:
                    self.rngs[b][which].standard_normal(out=out[b])

        groups = _groups(len(self.rngs), self.threads or numba.get_num_threads())
        if len(groups) == 1:
            fill(*groups[0])
        else:
            with ThreadPoolExecutor(len(groups)) as pool:
                for done in [pool.submit(fill, lo, hi) for lo, hi in groups]:
                    done.result()
        return out

    def take_wheel(self, n: int) -> np.ndarray:
        if not self.wheel_on:
            return _dummy(len(self.rngs), WHEEL_DRAWS)
        return self._take(0, WHEEL_DRAWS, n, np.ones(len(self.rngs), dtype=bool))

    def take_ir(self, n: int) -> np.ndarray:
        if not self.ir_on:
            return _dummy(len(self.rngs), IR_DRAWS)
        return self._take(1, IR_DRAWS, n, np.ones(len(self.rngs), dtype=bool))

    def take_kick(self, n: int) -> np.ndarray:
        if not self.kick_on.any():
            return _dummy(len(self.rngs), KICK_DRAWS_PER_STEP)
        return self._take(2, KICK_DRAWS_PER_STEP, n, self.kick_on)


class FastNoise:
    """All robots' normals from one generator (seeded), in (B, n, width) blocks."""

    def __init__(self, seed: int, n_robots: int, wheel_on: bool, ir_on: bool, kick_on):
        self.rng = np.random.default_rng(seed)
        self.n_robots = int(n_robots)
        self.wheel_on, self.ir_on = bool(wheel_on), bool(ir_on)
        self.kick_on = bool(np.any(kick_on))

    def is_on(self, kind: str) -> bool:
        return {"wheel": self.wheel_on, "ir": self.ir_on, "kick": self.kick_on}[kind]

    def _take(self, on, width, n):
        if not on:
            return _dummy(self.n_robots, width)
        return self.rng.standard_normal((self.n_robots, n, width))

    def take_wheel(self, n: int) -> np.ndarray:
        return self._take(self.wheel_on, WHEEL_DRAWS, n)

    def take_ir(self, n: int) -> np.ndarray:
        return self._take(self.ir_on, IR_DRAWS, n)

    def take_kick(self, n: int) -> np.ndarray:
        return self._take(self.kick_on, KICK_DRAWS_PER_STEP, n)


class BufferedNoise:
    """Row-at-a-time access for BatchEngine.step(): refills `chunk` rows per robot at
    once, so the per-robot Python call happens once every `chunk` steps."""

    def __init__(self, source, chunk: int = 64):
        if chunk < 1:
            raise ValueError(f"chunk must be >= 1 row, got {chunk}")
        self.source, self.chunk = source, int(chunk)
        self._buf = {}

    def next(self, kind: str) -> np.ndarray:
        """(B, width) next row of stream kind ('wheel', 'ir', 'kick'); zeros if it is off."""
        return self.take(kind, 1)[:, 0]

    def take(self, kind: str, n: int) -> np.ndarray:
        """(B, n, width) next n rows of stream kind, continuing the buffered rows; a
        (B, 1, width) block of zeros if the stream is off."""
        if not self.source.is_on(kind):
            return np.zeros((self.source.n_robots, 1, WIDTH[kind]))
        buf, pos = self._buf.get(kind, (None, 0))
        parts, need = [], n
        while need > 0:
            if buf is None or pos >= buf.shape[1]:
                buf, pos = getattr(self.source, f"take_{kind}")(max(self.chunk, need)), 0
            k = min(need, buf.shape[1] - pos)
            parts.append(buf[:, pos : pos + k])
            pos, need = pos + k, need - k
        self._buf[kind] = (buf, pos)
        if not parts:
            return np.zeros((self.source.n_robots, 0, WIDTH[kind]))
        return np.ascontiguousarray(parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1))
