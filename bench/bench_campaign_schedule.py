#!/usr/bin/env python3
"""Core use of a chapter-5 campaign: the cells one after the other (as ch5_table55,
ch5_nstudy and ch5_kstudy run them) against one queue, costliest cells first (ch5_chapter,
khepera_learning.campaign.run_campaigns), on the same worker pool.

Each variant computes the same runs from scratch (a short budget, so that the bench takes
minutes: the runs' lengths differ between cells as at the full budget, ESN-200 about four
times a feed-forward run); the bench prints, per variant, the wall time, the runs' own
time summed, and the workers' busy share (summed run time / (wall x workers)), then the
ratio of the wall times. The results of both are the same numbers (the tests hold a cell
to the separate command bit for bit); only the order differs. Asserts nothing.

    source activate.sh && python bench/bench_campaign_schedule.py [--budget 2000] [--runs 3] [--workers 2]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
for _pkg in ("khepera_sim", "khepera_batch", "khepera_experiments", "khepera_common", "khepera_learning"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / _pkg))

from khepera_learning.campaign import Campaign  # noqa: E402
from khepera_experiments.ch5_chapter import chapter_cells, expected_cost  # noqa: E402
from khepera_experiments.ch5_cli import run_fn  # noqa: E402
from khepera_learning.backends import LocalBackend  # noqa: E402
from khepera_learning.campaign import run_campaigns  # noqa: E402
from khepera_common.tolman import load_comb_setting  # noqa: E402


def campaigns(folder, cells, runs, seed):
    return {n: Campaign(folder / n, n, s, runs, run_fn, seed, progress=False) for n, s in cells.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--budget", type=int, default=2000, help="epochs per run")
    ap.add_argument("--runs", type=int, default=3, help="runs per cell")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--comb", default="gated")
    args = ap.parse_args()
    args.popsize, args.sigma0, args.neat_pop, args.in_scale, args.leak = 0, 0.5, 500, None, 1.0
    args.comb_setting = load_comb_setting(args.comb)
    cells = chapter_cells(args)
    print(
        f"{len(cells)} cells x {args.runs} runs, budget {args.budget} epochs, comb {args.comb}, "
        f"{args.workers} workers"
    )
    with LocalBackend(args.workers) as pool, tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        run_campaigns(
            list(campaigns(tmp / "warm", {"ff-fd": cells["ff-fd"]}, args.workers, 99).values()),
            backend=pool,
            progress=False,
        )  # start the workers, load numba's cache
        out = {}
        for variant in ("cell by cell", "one queue, costliest first"):
            folder = tmp / variant.split()[0]
            camps = campaigns(folder, cells, args.runs, 0)
            t0 = time.perf_counter()
            if variant == "cell by cell":
                scheds = [run_campaigns([c], backend=pool, progress=False) for c in camps.values()]
                busy = sum(r["elapsed_s"] for s in scheds for r in s.runs)
            else:
                s = run_campaigns(
                    list(camps.values()), backend=pool, progress=False, cost=[expected_cost(cells[n]) for n in camps]
                )
                busy = sum(r["elapsed_s"] for r in s.runs)
            wall = time.perf_counter() - t0
            out[variant] = wall
            print(
                f"{variant:28s} wall {wall:7.1f} s, runs' own time {busy:7.1f} s, "
                f"core use {busy / (wall * args.workers):5.1%}",
                flush=True,
            )
    a, b = out["cell by cell"], out["one queue, costliest first"]
    print(f"one queue / cell by cell wall time: {b / a:.2f} ({a - b:+.1f} s)")


if __name__ == "__main__":
    main()
