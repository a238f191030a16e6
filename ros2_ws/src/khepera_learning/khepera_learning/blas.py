"""How many BLAS threads the learning code runs on, and the context manager that holds them.

One thread for the readout fits, the reservoir runs and pycma's linear algebra:
- on a 2-core machine shared with other work, OpenBLAS's two threads made the fit's
  Z^T Z 12x slower at N = 100 and 1.6x at N = 1000 than one thread (their spin-waits
  compete with every other process), and campaign workers running fits in parallel would
  oversubscribe the cores anyway;
- OpenBLAS's result for the 90-weight nets of Table 3.1 changed with its thread count (a
  champion rerun in-process, two threads, parted from the same run in a one-thread campaign
  worker), so a run would depend on the backend that computes it.
"""

from __future__ import annotations

from contextlib import nullcontext

BLAS_THREADS: int | None = 1  # None leaves BLAS as it is

_controller = None


def blas_limit():
    """A context manager holding BLAS to BLAS_THREADS threads (a no-op without threadpoolctl).

    threadpoolctl's threadpool_limits() looks up the loaded libraries on every call (it reads
    /proc/self/maps), and a chapter-5 ESN run enters it twice a generation (pycma's ask and
    tell): ~1.5 % of the run's time. The controller holding what it found is built once,
    at the first call, when numpy (and its OpenBLAS) is loaded, as every caller here has
    imported numpy."""
    global _controller
    if BLAS_THREADS is None:
        return nullcontext()
    if _controller is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:
            return nullcontext()
        _controller = ThreadpoolController()
    return _controller.limit(limits=BLAS_THREADS, user_api="blas")
