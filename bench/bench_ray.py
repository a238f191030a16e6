#!/usr/bin/env python3
"""The Ray backend against the local backend on this machine.

  campaign  one campaign of --runs short runs (a CPU-bound (1+1)-ES of about --run-seconds
            each), through khepera_learning's Campaign on LocalBackend(workers=W) and on a
            RayBackend started here with W CPUs: wall times and the ratio Ray / local (the
            same runs: the results are checked equal); Ray's start-up is timed apart;
  overhead  Ray's cost per task: the round trip of a no-op task submitted alone (latency) and
            the time per no-op task when --noop tasks are in flight at once (throughput), and
            what the campaign adds per run over the local backend; each as a share of a
            10 s run (goal: <= 5 %).
Prints medians of --repeats; asserts nothing. Ray must be installed (requirements-ray.txt).

    source activate.sh && python bench/bench_ray.py [--runs 16] [--run-seconds 1] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import secrets
import shutil
import statistics
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / "khepera_learning"))
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

LONG_RUN_S = 10.0  # the yardstick: Ray's overhead <= 5 % of a run of >= 10 s


def bench_run(setting: dict, run_index: int, seed: int) -> dict:
    """A short CPU-bound run: (1+1)-ES with the 1/5th rule on a shifted sphere."""
    rng = np.random.default_rng(seed)
    dim, iters = int(setting["dim"]), int(setting["iterations"])
    target = np.linspace(-1.0, 1.0, dim)
    x = rng.standard_normal(dim)
    fx, sigma = float(np.sum((x - target) ** 2)), 0.5
    for _ in range(iters):
        y = x + sigma * rng.standard_normal(dim)
        fy = float(np.sum((y - target) ** 2))
        if fy <= fx:
            x, fx, sigma = y, fy, sigma * 1.5
        else:
            sigma *= 1.5**-0.25
    return {"best_fitness": fx, "best_x": x}


def noop(i: int) -> int:
    return i


def calibrate(run_seconds: float, dim: int) -> int:
    probe = 20_000
    t0 = time.perf_counter()
    bench_run({"dim": dim, "iterations": probe}, 0, 1)
    return max(1000, int(probe * run_seconds / (time.perf_counter() - t0)))


def timed_campaign(out, setting, n_runs, backend):
    from khepera_learning.campaign import Campaign

    shutil.rmtree(out, ignore_errors=True)
    import bench_ray  # by module name (not __main__): the workers import it

    t0 = time.perf_counter()
    runs = Campaign(out, "bench_ray", setting, n_runs, bench_ray.bench_run, 1, backend=backend, progress=False).run()
    return time.perf_counter() - t0, runs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--run-seconds", type=float, default=1.0, help="approximate length of a run")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--noop", type=int, default=400, help="no-op tasks for the throughput")
    args = ap.parse_args(argv)

    from khepera_learning.backends import LocalBackend
    from khepera_learning.ray_backend import RayBackend
    import bench_ray

    base = tempfile.mkdtemp(prefix="kray")
    token = os.path.join(base, "token")
    pathlib.Path(token).write_text(secrets.token_hex(32))
    os.environ.setdefault("RAY_AUTH_TOKEN_PATH", token)  # a Ray of its own: never ~/.ray
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    dim = 8
    iters = calibrate(args.run_seconds, dim)
    setting = {"dim": dim, "iterations": iters}
    print(
        f"# {args.runs} runs of ~{args.run_seconds:g} s ({iters} iterations), {args.workers} "
        f"workers, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start"
    )

    t0 = time.perf_counter()
    ray_be = RayBackend(
        num_cpus=args.workers, temp_dir=os.path.join(base, "ray"), object_store_memory=100_000_000, log=None
    ).start()
    ray_start = time.perf_counter() - t0
    ray = ray_be._ray
    # Warm the workers (their Python start-up is paid once per worker, not per task).
    list(ray_be.map_unordered(noop, [(i,) for i in range(4 * args.workers)]))

    local_walls, ray_walls, run_s = [], [], []
    try:
        with LocalBackend(workers=args.workers) as local_be:
            list(local_be.map_unordered(noop, [(i,) for i in range(2 * args.workers)]))  # warm
            for _ in range(args.repeats):
                wl, rl = timed_campaign(pathlib.Path(base, "local"), setting, args.runs, local_be)
                wr, rr = timed_campaign(pathlib.Path(base, "ray_c"), setting, args.runs, ray_be)
                same = all(
                    a["best_fitness"] == b["best_fitness"] and np.array_equal(a["best_x"], b["best_x"])
                    for a, b in zip(rl, rr)
                )
                if not same:
                    raise SystemExit("Ray and local campaigns gave different results")
                local_walls.append(wl)
                ray_walls.append(wr)
                run_s.append(
                    statistics.median(
                        __import__("json").loads(p.read_text())["elapsed_s"]
                        for p in pathlib.Path(base, "ray_c", "runs").glob("run_*.json")
                    )
                )

        # Latency: one no-op task at a time, submitted and fetched.
        lat = []
        for i in range(50):
            t = time.perf_counter()
            ray.get(ray_be._remote_call.remote(bench_ray.noop, (i,)))
            lat.append(time.perf_counter() - t)
        # Throughput: many no-op tasks in flight, through map_unordered as a campaign uses it.
        thr = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            n = sum(1 for _ in ray_be.map_unordered(bench_ray.noop, [(i,) for i in range(args.noop)]))
            thr.append((time.perf_counter() - t) / n)
    finally:
        ray_be.close()
        shutil.rmtree(base, ignore_errors=True)

    ml, mr = statistics.median(local_walls), statistics.median(ray_walls)
    per_run_extra = (mr - ml) * args.workers / args.runs  # CPU-seconds Ray adds per run
    lat_m, thr_m = statistics.median(lat), statistics.median(thr)
    print(f"ray start (ray.init, {args.workers} CPUs): {ray_start:.2f} s (once per campaign command)")
    print(
        f"campaign wall, median of {args.repeats}: local {ml:.2f} s, ray {mr:.2f} s, "
        f"ratio ray/local {mr / ml:.3f} (median run {statistics.median(run_s):.2f} s; "
        f"results identical)"
    )
    print(
        "  ratio per repeat: "
        + ", ".join(f"{r / lo:.3f}" for lo, r in zip(local_walls, ray_walls))
        + f"; load average {os.getloadavg()[0]:.1f} at the end (other work shares the cores)"
    )
    print(
        f"ray adds per run over local: {per_run_extra * 1e3:+.1f} ms "
        f"= {100 * per_run_extra / LONG_RUN_S:+.3f} % of a {LONG_RUN_S:g} s run"
    )
    print(
        f"no-op task latency (alone): median {lat_m * 1e3:.2f} ms "
        f"= {100 * lat_m / LONG_RUN_S:.4f} % of a {LONG_RUN_S:g} s run"
    )
    print(
        f"no-op task, {args.noop} in flight: {thr_m * 1e3:.2f} ms per task "
        f"= {100 * thr_m / LONG_RUN_S:.4f} % of a {LONG_RUN_S:g} s run"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
