#!/usr/bin/env python3
"""Time of one evolution run on the Tolman comb with the thesis' budget (§5.3.2: 200 000
epochs x 200 steps = 40 M robot-steps per run; the thesis: 24-48 h on a 1.8 GHz Opteron),
for the ESN (N = 100, sep-CMA-ES, lambda 19, K = 16: 657 generations) and for NEAT
(population 500, K = 16: 25 generations) on the same budget, and the Table 5.5 campaign
(16 runs x {ESN, NEAT} x {F_d, F_i}) extrapolated from the per-run times.

Each run is what ch5_table55 runs: fresh combs every generation, the batch kernel, the
optimiser, and the semantic test of every new best-so-far individual on 100 mazes. Targets:
ESN run <= 20 s; NEAT <= the ESN's. Prints medians of --repeats runs (numba's cache is
loaded before the timings) and the robot-steps each run simulated (fewer than budget x T
on a comb whose epochs end at the first contact, --comb gated2); asserts nothing.

    source activate.sh && python bench/bench_tolman.py [--fraction 0.1] [--repeats 3] [--only esn|neat] [--comb gated2]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
for pkg in ("khepera_sim", "khepera_batch", "khepera_common", "khepera_learning", "khepera_experiments"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / pkg))

from khepera_common.tolman import COMB_PRESETS, THESIS_COMB  # noqa: E402
from khepera_experiments.tolman_task import (  # noqa: E402
    BUDGET_EPOCHS,
    ESNSetting,
    NEATSetting,
    TolmanTask,
    evolve_esn,
    evolve_neat,
)


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fraction", type=float, default=1.0, help="of the 200 000-epoch budget (times are scaled up)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--only", choices=("esn", "neat"))
    ap.add_argument("--noise", choices=("fast", "exact"), default="fast")
    ap.add_argument(
        "--comb", choices=sorted(COMB_PRESETS), default=THESIS_COMB.name,
        help="comb setting (khepera_common.tolman; gated2: the chapter's, T = 380, ending at the first contact)",
    )  # fmt: skip
    args = ap.parse_args()
    comb = COMB_PRESETS[args.comb]
    budget = int(BUDGET_EPOCHS * args.fraction)
    scale = BUDGET_EPOCHS / budget
    print(
        f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start; "
        f"comb {comb.name}: budget {budget} epochs x at most {comb.steps} steps "
        f"({budget * comb.steps / 1e6:.1f} M robot-steps at most), times x{scale:.2f} for the full budget"
    )
    task = TolmanTask(epochs=16, noise_source=args.noise).with_comb(comb)
    # compile / load the numba caches outside the timings
    evolve_esn(ESNSetting(n=100, budget_epochs=16 * 19, validation_mazes=5), TolmanTask(epochs=16, steps=5), 0)
    evolve_neat(NEATSetting(pop_size=20, budget_epochs=32, validation_mazes=5), TolmanTask(epochs=1, steps=5), 0)
    per_run = {}

    def work(r, med):
        steps = r["robot_steps"]
        return f"{steps / 1e6:.1f} M robot-steps simulated ({1e9 * med / steps:.0f} ns wall a robot-step)"

    if args.only in (None, "esn"):
        med, times, r = timed(lambda: evolve_esn(ESNSetting(n=100, budget_epochs=budget), task, 1), args.repeats)
        per_run["esn"] = med * scale
        print(
            f"ESN-100  {r['generations']} generations x {r['popsize']} x K=16: median {med:.1f} s "
            f"(runs {', '.join(f'{t:.1f}' for t in times)}) -> full budget {med * scale:.1f} s; goal <= 20 s; "
            f"{len(r['tested'])} best-so-far tests; {work(r, med)}"
        )
    if args.only in (None, "neat"):
        med, times, r = timed(lambda: evolve_neat(NEATSetting(budget_epochs=budget), task, 1), args.repeats)
        per_run["neat"] = med * scale
        ratio = f"; {per_run['neat'] / per_run['esn']:.2f}x the ESN's (goal <= 1x)" if "esn" in per_run else ""
        print(
            f"NEAT-500 {r['generations']} generations x 500 x K=16: median {med:.1f} s "
            f"(runs {', '.join(f'{t:.1f}' for t in times)}) -> full budget {med * scale:.1f} s{ratio}; {work(r, med)}"
        )
    if len(per_run) == 2:
        total = 32 * per_run["esn"] + 32 * per_run["neat"]
        print(
            f"Table 5.5 (64 runs: 16 x ESN and NEAT x F_d and F_i, F_i costs as F_d): "
            f"{total / 3600:.2f} h at these rates, one run at a time; ESN part {32 * per_run['esn'] / 60:.0f} min, "
            f"NEAT part {32 * per_run['neat'] / 60:.0f} min"
        )
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
