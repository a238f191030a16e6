"""Execution backends: where a campaign's runs (or a population's chunks) are computed.

A backend has
  map_unordered(fn, args_list) -> iterator of (index, fn(*args_list[index])), in any order;
  map_chunks(fn, population, args=(), n_chunks=None) -> fn(chunk, *args) per chunk of rows,
      concatenated in population order;
  close() (and use as a context manager).
fn must be a module-level function (the workers import it by name); its arguments and
results travel between processes by pickling, which is transport only: nothing a backend
moves is ever written to or read from a file.

get_backend(spec): "local" (every core), "local:N" (N worker processes; 1 = in this
process), "ray" (a Ray started on this machine for the run), "ray:ADDRESS" (an existing Ray
cluster: "auto" or HOST:PORT). The Ray backend lives in khepera_learning.ray_backend and is
imported only when asked for, so Ray stays optional.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Callable, Iterable, Iterator, Sequence, Tuple

import numpy as np

# Worker processes are started with "spawn": a fresh interpreter, so a parent holding threads
# (numba's pool, BLAS, rclpy) cannot leave a forked child with a lock held by a thread that
# does not exist there.
START_METHOD = "spawn"


# Thread pools a worker's libraries start (numba's parallel loops, BLAS): each would take every
# core, so W workers on C cores would run W x C threads. Numba's pool in particular spins
# while it waits: oversubscribed, a 1000-robot evaluation ran 6x slower (khepera_experiments
# README, "Speed"). Each worker gets C // W threads instead, unless the user set them.
THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def worker_threads(workers: int, cores: int | None = None) -> int:
    """Threads per worker process when `workers` share `cores` (default: this machine's)."""
    return max(1, (cores or os.cpu_count() or 1) // max(1, workers))


def die_with_parent(parent_pid: int):
    """Linux: have the kernel SIGKILL this process when its parent dies. A campaign command
    killed outright (SIGKILL, an out-of-memory kill, a closed terminal's process group left
    behind) cannot shut its pool down, and its workers would compute their runs to the end
    for nobody: the parent writes every run file, so a worker has nothing to save. SIGKILL,
    not the nodes' SIGTERM (khepera_common.parent_death, whose prctl call this uses): a
    worker has nothing to close. Elsewhere, nothing."""
    import signal
    from khepera_common.parent_death import arm

    if not arm(signal.SIGKILL):
        return
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)


def _init_worker(threads: int, parent_pid: int | None = None):
    """Runs first in each spawned worker. A spawned worker has already imported the parent's
    main module, which may have loaded numba or BLAS: those are limited where they stand."""
    import sys

    if parent_pid is not None:
        die_with_parent(parent_pid)
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, str(threads))
    threads = int(os.environ["NUMBA_NUM_THREADS"])
    if "numba" in sys.modules:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    if "numpy" in sys.modules:
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:
            return
        threadpool_limits(int(os.environ["OPENBLAS_NUM_THREADS"]))


def _chunk_bounds(n_rows: int, n_chunks: int) -> np.ndarray:
    return np.linspace(0, n_rows, n_chunks + 1).round().astype(int)


def _call_chunk(fn, chunk, args):
    return fn(chunk, *args)


class LocalBackend:
    """Worker processes on this machine. workers: None = os.cpu_count(); 1 = run every task
    in this process, one after the other (no pickling at all)."""

    def __init__(self, workers: int | None = None, start_method: str = START_METHOD):
        if workers is not None and not (isinstance(workers, (int, np.integer)) and workers >= 1):
            raise ValueError(f"workers must be an integer >= 1 (or None for every core), got {workers!r}")
        self.workers = int(workers) if workers is not None else (os.cpu_count() or 1)
        self.start_method = start_method
        self._pool = None

    def __repr__(self):
        return f"LocalBackend(workers={self.workers})"

    def _get_pool(self):
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context(self.start_method),
                initializer=_init_worker,
                initargs=(worker_threads(self.workers), os.getpid()),
            )
        return self._pool

    def map_unordered(self, fn: Callable, args_list: Iterable[Sequence[Any]]) -> Iterator[Tuple[int, Any]]:
        args_list = [tuple(a) for a in args_list]
        if self.workers == 1 or len(args_list) <= 1:
            return ((i, fn(*a)) for i, a in enumerate(args_list))
        return self._pooled(fn, args_list)

    def _pooled(self, fn, args_list):
        pool = self._get_pool()
        pending = {pool.submit(fn, *a): i for i, a in enumerate(args_list)}
        try:
            while pending:
                done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    yield i, fut.result()
        finally:
            for fut in pending:  # an error, or a caller that stopped iterating
                fut.cancel()

    def map_chunks(self, fn: Callable, population, args: Sequence[Any] = (), n_chunks: int | None = None):
        """fn(chunk (k, ...), *args) -> (k, ...) for row chunks of population, results
        concatenated in population order (each row's result must depend on that row and
        args only, so the chunking does not show)."""
        population = np.asarray(population)
        if population.ndim < 1 or len(population) == 0:
            raise ValueError("map_chunks needs a non-empty population (rows = individuals)")
        n_chunks = max(1, min(int(n_chunks or self.workers), len(population)))
        b = _chunk_bounds(len(population), n_chunks)
        parts: list[Any] = [None] * n_chunks
        for i, part in self.map_unordered(
            _call_chunk, [(fn, population[lo:hi], tuple(args)) for lo, hi in zip(b[:-1], b[1:])]
        ):
            parts[i] = np.asarray(part)
        return np.concatenate(parts, axis=0)

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def get_backend(spec=None):
    """A backend from a spec string (module docstring), or a backend object as it is."""
    if spec is None:
        return LocalBackend()
    if hasattr(spec, "map_unordered"):
        return spec
    if not isinstance(spec, str):
        raise ValueError(f"backend must be 'local', 'local:N', 'ray' or 'ray:ADDRESS', got {spec!r}")
    kind, _, arg = spec.strip().partition(":")
    if kind == "local":
        if not arg:
            return LocalBackend()
        try:
            n = int(arg)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"backend {spec!r}: 'local:N' needs a worker count N >= 1")
        return LocalBackend(n)
    if kind == "ray":
        from . import ray_backend  # optional dependency: imported only when asked for

        return ray_backend.RayBackend(address=arg or None)
    raise ValueError(f"unknown backend {spec!r}: use 'local', 'local:N', 'ray' or 'ray:ADDRESS'")
