#!/usr/bin/env python3
"""One shipped chapter-5 run again: its cell's setting and the seed its run file records,
through ch5_cli.run_fn (what the campaign worker runs); prints wall and CPU time, the
robot-steps simulated, CPU ns a robot-step, and whether the results equal the shipped ones
(they must, unless --budget or --noise change the run). One thread unless NUMBA_NUM_THREADS
says otherwise, as a campaign worker; run two at once to measure them side by side.

    source activate.sh && python bench/bench_chapter_run.py esn-fd 0
    python bench/bench_chapter_run.py esn-fd 3 --budget 60000 --noise parallel   # a shortened, re-noised run

--budget (epochs) shortens the run; --noise picks the simulator's noise source (a new
stream: other numbers). Asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = pathlib.Path(__file__).resolve().parents[1]
for _pkg in ("khepera_sim", "khepera_batch", "khepera_common", "khepera_learning", "khepera_experiments"):
    if str(ROOT / "ros2_ws" / "src" / _pkg) not in sys.path:
        sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / _pkg))

from khepera_experiments import ch5_cli  # noqa: E402

CELLS = ROOT / "results" / "ch5" / "chapter_gated2" / "cells"
COMPARED = ("best_fitness", "champion_fitness", "champion_generation", "test_successes", "test_fitness")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("cell", help=f"a folder of {CELLS.relative_to(ROOT)}, e.g. esn-fd, ff-fd, neat-fd")
    ap.add_argument("run", type=int, help="run index (its run file gives the seed)")
    ap.add_argument("--budget", type=int, default=None, help="epochs (default: the cell's)")
    ap.add_argument("--noise", choices=("fast", "exact", "parallel"), default=None, help="noise source")
    args = ap.parse_args()
    cell = CELLS / args.cell
    if not (cell / "campaign.json").exists():
        sys.exit(f"no chapter cell {args.cell!r}: cells are {', '.join(sorted(p.name for p in CELLS.iterdir()))}")
    run_file = cell / "runs" / f"run_{args.run:03d}.json"
    if not run_file.exists():
        sys.exit(f"cell {args.cell!r} has no run {args.run} ({run_file.relative_to(ROOT)})")
    setting = json.loads((cell / "campaign.json").read_text())["setting"]
    shipped = json.loads(run_file.read_text())
    if args.budget is not None:  # the ESN and feed-forward cells' optimiser setting is "esn"
        setting["neat" if setting["method"] == "neat" else "esn"]["budget_epochs"] = args.budget
    if args.noise is not None:
        setting["task"]["noise_source"] = args.noise  # a TolmanTask field (ch5_cli.task_from)
    t0, c0 = time.perf_counter(), time.process_time()
    r = ch5_cli.run_fn(setting, args.run, shipped["seed"])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    same = all(r[k] == shipped["result"][k] for k in COMPARED)
    print(
        f"{args.cell} run {args.run} (seed {shipped['seed']}, {os.environ['NUMBA_NUM_THREADS']} thread(s)"
        f"{', budget ' + str(args.budget) if args.budget else ''}{', noise ' + args.noise if args.noise else ''}): "
        f"wall {wall:.1f} s, CPU {cpu:.1f} s, {r['robot_steps'] / 1e6:.1f} M robot-steps, "
        f"{1e9 * cpu / r['robot_steps']:.0f} CPU ns a robot-step; results equal to the shipped run: {same}"
    )


if __name__ == "__main__":
    main()
