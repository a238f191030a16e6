"""Module-level run functions for the Ray backend tests and a campaign driver to run in its own
process against a cluster (`python tests/ray_fns.py --address HOST:PORT --out DIR ...`).

toy_run is a small deterministic (1+1)-ES on a shifted sphere: its numbers depend only on
(setting, seed). On a test cluster (KH_RAY_TEST_DIR set in the nodes' environment) each run
leaves a marker `started/INDEX.NODE.PID` as it starts and obeys a `control` file (see
_mark_started), so that a test can make runs land on every node and kill a node while it is
certainly in the middle of a run; none of this changes a run's numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

import numpy as np

HOLD_MAX_S = 300.0


def _control(base: str) -> dict:
    try:
        return json.loads(pathlib.Path(base, "control").read_text())
    except (OSError, ValueError):
        return {}


def _started_nodes(base: str) -> set:
    return {p.name.split(".")[1] for p in pathlib.Path(base, "started").iterdir()}


def _mark_started(run_index: int) -> None:
    """Test hooks (nodes' environment only): leave a marker; with a `control` file, wait until
    runs have started on `gate_nodes` distinct nodes (so a busy node cannot take every run), and
    runs on node `hold` then wait until the file changes (or the node is killed)."""
    base = os.environ.get("KH_RAY_TEST_DIR")
    if not base:
        return
    tag = os.environ.get("KH_RAY_TEST_NODE") or "driver"
    pathlib.Path(base, "started", f"{run_index}.{tag}.{os.getpid()}").touch()
    deadline = time.monotonic() + HOLD_MAX_S
    while time.monotonic() < deadline:
        ctl = _control(base)
        gated = len(_started_nodes(base)) < int(ctl.get("gate_nodes", 0))
        if not gated and ctl.get("hold") != tag:
            return
        time.sleep(0.05)


def toy_run(setting: dict, run_index: int, seed: int) -> dict:
    _mark_started(run_index)
    rng = np.random.default_rng(seed)
    dim, iters = int(setting["dim"]), int(setting["iterations"])
    target = np.linspace(-1.0, 1.0, dim)
    x = rng.standard_normal(dim)
    fx = float(np.sum((x - target) ** 2))
    sigma = 0.5
    trace = np.empty(iters)
    for k in range(iters):
        y = x + sigma * rng.standard_normal(dim)
        fy = float(np.sum((y - target) ** 2))
        if fy <= fx:
            x, fx, sigma = y, fy, sigma * 1.5
        else:
            sigma *= 1.5**-0.25
        trace[k] = fx
    return {"best_fitness": fx, "best_x": x, "trace": trace, "run_index": run_index}


def square_rows(chunk, scale):
    """A population evaluation: one value per row, each depending only on that row."""
    chunk = np.asarray(chunk, dtype=float)
    return scale * np.sum(np.tanh(chunk) ** 2, axis=1)


def batch_fitness(rows, genomes, seeds, setting):
    """Coverage fitness of genomes[rows] on the batch engine (its threads: the worker's cores),
    each episode seeded by its own seeds[rows] row, so a row's fitness does not depend on the
    chunk it is evaluated in. rows: indices into genomes (map_chunks splits the indices; the
    genomes and seeds travel once, as args)."""
    from khepera_batch import FFNN, Coverage, run_episodes
    from khepera_common.world import load_world

    rows = np.asarray(rows, dtype=np.int64)
    return run_episodes(
        load_world(setting["world"]),
        FFNN(hidden=int(setting["hidden"])),
        genomes[rows],
        steps=int(setting["steps"]),
        fitness=Coverage((20, 20)),
        seeds=seeds[rows],
    ).fitness


def raise_on(setting: dict, run_index: int, seed: int) -> dict:
    if run_index == setting["bad"]:
        raise ValueError(f"run {run_index} refuses seed {seed}")
    return {"best_fitness": float(run_index)}


def wait_nodes(ray, n_nodes: int, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        alive = sum(1 for n in ray.nodes() if n.get("Alive"))
        if alive >= n_nodes:
            return
        if time.monotonic() > deadline:
            raise SystemExit(f"only {alive} of {n_nodes} Ray nodes alive after {timeout_s:.0f} s")
        time.sleep(0.1)


CAMPAIGN_NAME = "ray_toy"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="a toy_run campaign on a Ray cluster")
    ap.add_argument("--address", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--n-runs", type=int, default=6)
    ap.add_argument("--nodes", type=int, default=1, help="wait for this many alive nodes")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--dim", type=int, default=6)
    ap.add_argument("--iterations", type=int, default=3000)
    args = ap.parse_args(argv)
    from khepera_learning.campaign import Campaign
    from khepera_learning.ray_backend import RayBackend
    from ray_fns import toy_run  # by module name, not __main__: the workers import it

    backend = RayBackend(address=args.address).start()
    wait_nodes(backend._ray, args.nodes)
    setting = {"dim": args.dim, "iterations": args.iterations}
    Campaign(args.out, CAMPAIGN_NAME, setting, args.n_runs, toy_run, args.seed, backend=backend).run()
    backend.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
