"""Ray execution backend for campaigns: the same `map_unordered` as the local backend, on a Ray
cluster (or on a Ray started on this machine for the run).

Ray is an optional dependency (`requirements-ray.txt`); nothing in khepera_learning imports it
until a RayBackend is started, so the main job and the local backend never load it.

Why the results are identical to the local backend's, bit for bit: every task is one call
`fn(*args)` of a module-level function whose randomness comes only from its arguments (the
campaign passes each run its own seed). A task computes the same numbers on any worker, and a
task re-run after its worker died starts again from its arguments, so it gives the same numbers
again. Results travel back pickled (numpy arrays byte for byte); the campaign orders them by run
index, so neither the number of workers nor the order in which tasks finish shows in the results.

Worker loss: tasks are submitted with `max_retries`; when a worker process or a whole node dies,
Ray re-submits the task elsewhere (and re-runs finished tasks whose results were lost with the
node). Exceptions raised by `fn` itself are not retried: the same arguments would raise again;
they reach the caller as they would locally.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
from typing import Any, Callable, Iterable, Iterator, Optional, Sequence, Tuple, cast

# How often Ray re-runs a task whose worker or node died before giving up (Ray's own default is 3;
# a long campaign on a cluster of pre-emptible machines meets more than three losses).
DEFAULT_MAX_RETRIES = 5
INSTALL_HINT = "install the optional extra with:  pip install -r requirements-ray.txt"
# How long the TCP probe of a head's HOST:PORT waits: a head answers in milliseconds, and an
# address whose packets are dropped (a firewall, a machine that is off) must not hang a command.
PROBE_TIMEOUT_S = 5.0


class RayBackendError(RuntimeError):
    """Ray missing, a cluster that cannot be reached, or a task that lost its worker too often."""


def _import_ray():
    try:
        import ray  # noqa: PLC0415 (optional dependency, imported only when used)
    except ImportError as exc:
        raise RayBackendError(f"the Ray backend needs Ray, which is not installed ({exc}); {INSTALL_HINT}") from exc
    return ray


def split_address(address: str) -> Tuple[str, int]:
    """'HOST:PORT' (also '[v6]:PORT', 'ray://HOST:PORT') -> (host, port); ValueError naming it."""
    text = str(address).strip()
    if text.startswith("ray://"):
        text = text[len("ray://") :]
    host, sep, port = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(
            f"cannot parse the Ray head address {address!r}: want HOST:PORT (the port of "
            f"`ray start --head --port`) or 'auto'"
        )
    return host, int(port)


def head_unreachable(address: str, timeout_s: float = PROBE_TIMEOUT_S) -> Optional[str]:
    """Why a plain TCP connect to the head's HOST:PORT fails (None: something answers): cannot
    parse the address, cannot resolve the host, connection refused (nothing listening), timed
    out, or the system's reason."""
    try:
        host, port = split_address(address)
    except ValueError as exc:
        return str(exc)
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        return f"cannot resolve host {host!r} ({exc.strerror})"
    try:
        with socket.create_connection(cast(Tuple[str, int], infos[0][4][:2]), timeout=timeout_s):
            return None
    except ConnectionRefusedError:
        return (
            f"connection refused: nothing listening on port {port} of {host} "
            f"(is `ray start --head --port {port}` running there?)"
        )
    except (socket.timeout, TimeoutError):
        return f"timed out after {timeout_s:g} s: no answer from {host} port {port} (a firewall, or the machine is off)"
    except OSError as exc:
        return f"cannot connect to {host} port {port} ({exc.strerror or exc})"


def probe_head(address: str, timeout_s: float = PROBE_TIMEOUT_S) -> None:
    """RayBackendError naming the address and head_unreachable's reason, so that an unreachable
    head is reported as such (Ray's own error for one talks of token authentication)."""
    reason = head_unreachable(address, timeout_s)
    if reason is not None:
        raise RayBackendError(f"Ray head {address}: {reason}")


def _call(fn: Callable, args: Sequence[Any]) -> Any:
    """The one task every RayBackend submits: one call of a module-level function."""
    return fn(*args)


def _call_chunk(fn: Callable, chunk, args: Sequence[Any]):
    """Task of map_chunks: evaluate one chunk of a population with the worker's cores."""
    return fn(chunk, *args)


class RayBackend:
    """Runs `fn(*args)` for each args of a list as Ray tasks and yields `(index, result)` as they
    finish (any order).

    address: None starts a Ray on this machine for the lifetime of this backend (`num_cpus`
    cores, default all); "auto" joins the cluster started on this machine with `ray start`;
    "HOST:PORT" joins the cluster whose head listens there (the GCS port of `ray start --head`).
    cpus_per_task: cores Ray reserves for each task (1: a run is single-threaded).
    max_retries: re-runs of a task whose worker/node died.
    spread: place tasks on as many nodes as possible (Ray's SPREAD strategy: whole runs are
    independent, so spreading balances the cluster; False: Ray's default, fill the local node).
    temp_dir: Ray's session folder for a Ray started here (default Ray's /tmp/ray).
    log: where the one-line "connected" message goes (None: silent).
    """

    def __init__(
        self,
        address: Optional[str] = None,
        num_cpus: Optional[int] = None,
        cpus_per_task: float = 1,
        max_retries: int = DEFAULT_MAX_RETRIES,
        spread: bool = True,
        temp_dir: Optional[str] = None,
        object_store_memory: Optional[int] = None,
        log=sys.stderr,
        init_kwargs: Optional[dict] = None,
    ):
        if address is not None and (not isinstance(address, str) or not address.strip()):
            raise ValueError(f"Ray address must be 'auto' or HOST:PORT, got {address!r}")
        if address is not None and num_cpus is not None:
            raise ValueError(
                "num_cpus applies to a Ray started here (address=None); a cluster's "
                "nodes set their cores with `ray start --num-cpus`"
            )
        if num_cpus is not None and int(num_cpus) < 1:
            raise ValueError(f"num_cpus must be >= 1, got {num_cpus!r}")
        if not cpus_per_task > 0:
            raise ValueError(f"cpus_per_task must be > 0, got {cpus_per_task!r}")
        if int(max_retries) < 0:
            raise ValueError(f"max_retries must be >= 0, got {max_retries!r}")
        self.address = address.strip() if address else None
        self.num_cpus = None if num_cpus is None else int(num_cpus)
        self.cpus_per_task = cpus_per_task
        self.max_retries = int(max_retries)
        self.spread = bool(spread)
        self.temp_dir = temp_dir
        self.object_store_memory = object_store_memory
        self.log = log
        self.init_kwargs = dict(init_kwargs or {})
        self._ray: Any = None  # the ray module once started
        self._owns_ray = False  # True when this backend called ray.init (so it shuts down)
        self._remote_call: Any = None

    # --- life cycle -------------------------------------------------------------------------
    def start(self):
        """Start or join Ray (done by the first map_unordered; call it to fail early)."""
        if self._ray is not None:
            return self
        ray = _import_ray()
        if ray.is_initialized():
            # Someone in this process already set Ray up (a notebook, a test): use it as it is.
            self._owns_ray = False
        else:
            if self.address not in (None, "auto"):
                probe_head(self.address)
            kwargs: dict[str, Any] = dict(
                include_dashboard=False, log_to_driver=True, configure_logging=True, logging_level=logging.WARNING
            )
            if self.address is None:
                kwargs["num_cpus"] = self.num_cpus
                if self.temp_dir:
                    kwargs["_temp_dir"] = str(self.temp_dir)
                if self.object_store_memory:
                    kwargs["object_store_memory"] = int(self.object_store_memory)
            else:
                kwargs.pop("include_dashboard")
            kwargs.update(self.init_kwargs)
            # A Ray started here runs its workers with this process' module path (the raylet
            # inherits the environment), so the workers import the run functions exactly as
            # this process does, sys.path edits included. Cluster nodes get theirs from the
            # environment `ray start` ran in (README).
            saved = os.environ.get("PYTHONPATH")
            if self.address is None:
                os.environ["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
            try:
                ray.init(address=self.address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = "a Ray on this machine" if self.address is None else f"the Ray cluster at {self.address!r}"
                raise RayBackendError(f"could not start or join {where}: {exc}") from exc
            finally:
                if saved is None:
                    os.environ.pop("PYTHONPATH", None)
                else:
                    os.environ["PYTHONPATH"] = saved
            self._owns_ray = True
        self._ray = ray
        # One remote function for every call: fn travels as an argument (by reference for a
        # module-level function, so the workers import its module as the driver does).
        self._remote_call = ray.remote(_call).options(**self._task_options(self.cpus_per_task))
        if self.log is not None:
            res = ray.cluster_resources()
            nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
            where = "Ray started here" if self.address is None else f"Ray cluster {self.address}"
            print(
                f"[ray] {where}: {nodes} node(s), {res.get('CPU', 0):g} CPU(s), "
                f"{self.cpus_per_task:g} per task, max {self.max_retries} retries",
                file=self.log,
                flush=True,
            )
        return self

    def _task_options(self, num_cpus: float) -> dict:
        opts: dict[str, Any] = dict(max_retries=self.max_retries, retry_exceptions=False, num_cpus=num_cpus)
        if self.spread:
            opts["scheduling_strategy"] = "SPREAD"
        return opts

    def close(self):
        """Shut down a Ray this backend started (a joined cluster keeps running)."""
        if self._ray is not None and self._owns_ray:
            self._ray.shutdown()
        self._ray = None
        self._owns_ray = False
        self._remote_call = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self):
        return f"RayBackend(address={self.address!r}, num_cpus={self.num_cpus!r})"

    # --- work ---------------------------------------------------------------------------------
    def map_unordered(self, fn: Callable, args_list: Iterable[Sequence[Any]]) -> Iterator[Tuple[int, Any]]:
        """Yield `(index, fn(*args_list[index]))` for every index, in the order tasks finish."""
        self.start()
        refs = {}
        for index, args in enumerate(args_list):
            refs[self._remote_call.remote(fn, tuple(args))] = index
        return self._collect(refs)

    def _collect(self, refs: dict) -> Iterator[Tuple[int, Any]]:
        ray = self._ray
        pending = dict(refs)
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=None)
                for ref in ready:
                    index = pending.pop(ref)
                    try:
                        result = ray.get(ref)
                    except (
                        ray.exceptions.WorkerCrashedError,
                        ray.exceptions.NodeDiedError,
                        ray.exceptions.ObjectLostError,
                    ) as exc:
                        raise RayBackendError(
                            f"task {index} lost its worker {self.max_retries + 1} times "
                            f"(max_retries={self.max_retries}): {exc}"
                        ) from exc
                    yield index, result
        finally:
            # An error or a caller that stopped iterating: don't leave work running.
            for ref in pending:
                try:
                    ray.cancel(ref)
                except Exception:  # noqa: BLE001 (best effort: the task may have just finished)
                    pass

    def map_chunks(
        self,
        fn: Callable,
        population,
        args: Sequence[Any] = (),
        n_chunks: Optional[int] = None,
        cpus_per_chunk: Optional[float] = None,
    ):
        """Evaluate a population split into chunks, one Ray task per chunk, and return the
        per-individual results concatenated in population order.

        fn(chunk (k, n) array, *args) -> array (k, ...): a module-level function evaluating every
        row of its chunk (e.g. on the batch engine with the worker's threads). Each row's result
        must depend only on that row and args (the batch engine's per-robot seeding makes it so),
        so the results do not depend on n_chunks.
        n_chunks: default one per CPU-group of the cluster (cluster CPUs / cpus_per_chunk).
        cpus_per_chunk: cores Ray reserves for a chunk (default cpus_per_task).
        """
        import numpy as np  # noqa: PLC0415

        self.start()
        ray = self._ray
        population = np.asarray(population)
        if population.ndim < 1 or len(population) == 0:
            raise ValueError("map_chunks needs a non-empty population (rows = individuals)")
        per = float(cpus_per_chunk or self.cpus_per_task)
        if n_chunks is None:
            n_chunks = max(1, int(ray.cluster_resources().get("CPU", 1) // per))
        n_chunks = max(1, min(int(n_chunks), len(population)))
        remote = ray.remote(_call_chunk).options(**self._task_options(per))
        bounds = np.linspace(0, len(population), n_chunks + 1).round().astype(int)
        args_ref = ray.put(tuple(args))  # shared, sent once to each node
        refs = {
            remote.remote(fn, population[a:b], args_ref): i for i, (a, b) in enumerate(zip(bounds[:-1], bounds[1:]))
        }
        parts: list[Any] = [None] * n_chunks
        for i, part in self._collect(refs):
            parts[i] = np.asarray(part)
        return np.concatenate(parts, axis=0)
