#!/usr/bin/env python3
"""The whole Table 3.1 campaign (thesis §3.4): 4 topologies (0, 2, 4, 8 hidden) x 11 runs
x 20 000 evaluations x up to 1000 steps (an episode ends at its first collision), CMA-ES
lambda = 50, under a calibration profile (goal: <= 15 minutes on the 2-core machine).

Runs the experiment's own run function (khepera_experiments.ch3_evolution.evolve_run)
and prints, per run: wall time, robot-steps simulated (the sum of every episode's
steps), robot-steps/s; then per topology and overall: the median per-run time, the
campaign's measured (or, with fewer runs, extrapolated) total, and robot-steps/s. The
machine may be shared: the load average before and after is printed with the figures.
Asserts nothing.

    source activate.sh && python bench/bench_table31.py                   # the full campaign
    python bench/bench_table31.py --runs 2 --hidden 0 8                     # what fits; extrapolated
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from khepera_common.profiles import get_profile
from khepera_experiments import ch3_evolution as E
from khepera_batch import runner as batch_runner

STEPS = {"n": 0}


def _counting(run_episodes):
    def wrapped(*a, **kw):
        res = run_episodes(*a, **kw)
        STEPS["n"] += int(res.stats.steps_run.sum())
        return res

    return wrapped


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="thesis")
    ap.add_argument("--hidden", type=int, nargs="+", default=list(E.HIDDEN_SIZES))
    ap.add_argument("--runs", type=int, default=11)
    ap.add_argument("--evals", type=int, default=20_000)
    ap.add_argument("--seed", type=int, default=31)
    args = ap.parse_args()
    prof = get_profile(args.profile)
    E.run_episodes = _counting(batch_runner.run_episodes)  # count the robot-steps of every evaluation
    E.evolve_run(E.evolution_setting(0, prof, evals=100, steps=50), 0, 1)  # compile / load numba's cache
    load0 = os.getloadavg()
    print(
        f"profile {prof.name}, {args.runs} runs x {args.evals} evaluations per topology {args.hidden}; "
        f"load average before {load0[0]:.2f} on {os.cpu_count()} cores"
    )
    per_topo, total_t, total_steps = {}, 0.0, 0
    for h in args.hidden:
        times = []
        seeds = [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(args.seed + h).spawn(args.runs)]
        for i, s in enumerate(seeds):
            STEPS["n"] = 0
            t0 = time.perf_counter()
            r = E.evolve_run(E.evolution_setting(h, prof, evals=args.evals), i, s)
            dt = time.perf_counter() - t0
            times.append(dt)
            total_t += dt
            total_steps += STEPS["n"]
            print(
                f"  h{h} run {i}: {dt:6.1f} s, {STEPS['n'] / 1e6:6.2f} M robot-steps, "
                f"{STEPS['n'] / dt / 1e6:5.2f} M/s, best F {r['best_fitness']:.3f}",
                flush=True,
            )
        per_topo[h] = times
    load1 = os.getloadavg()
    full_runs = 11 * 4
    med = statistics.median(t for ts in per_topo.values() for t in ts)
    done = sum(len(ts) for ts in per_topo.values())
    # per topology: mean run time x 11 runs x (20 000 / evaluations run); topologies not run: their mean
    extrap = sum(statistics.mean(ts) * 11 for ts in per_topo.values()) * (4 / len(per_topo)) * (20_000 / args.evals)
    print(
        f"\nmeasured: {done} runs in {total_t:.0f} s, {total_steps / total_t / 1e6:.2f} M robot-steps/s, "
        f"median per run {med:.1f} s"
    )
    for h, ts in per_topo.items():
        print(f"  h{h}: median {statistics.median(ts):.1f} s per run")
    label = "measured" if done == full_runs and args.evals == 20_000 else "extrapolated from the runs above"
    print(f"whole Table 3.1 campaign (44 runs): {extrap / 60:.1f} min ({label}); goal <= 15 min")
    print(f"load average after {load1[0]:.2f} (shared machine: other work ran beside this)")


if __name__ == "__main__":
    main()
