"""`ros2 run khepera_experiments ch4_dagger`: interactive correction on the wandering task
(the thesis' chapter 6 perspective, DAgger-style), in simulation.

Round 0: an ESN (Table 4.1) fitted to --demos scripted wandering demonstrations. Round 1:
the learned controller drives (--runs runs of --steps from the maze's start); the scripted
teacher takes over while it would press another key near a wall, and each override is
recorded between episode marks (lbd_recorder.scripted_teacher.correction_bag); the trainer
then refits on everything gathered (demonstrations + overrides). Both controllers are run in
closed loop (batch engine, --eval-runs runs of --steps): contact steps, collision-free
time, coverage. Same --seed, same numbers. Writes report.md / report.json to --out.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .outputs import OutputError, check_out_folder


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="ch4_dagger", description="Interactive correction, one round (wandering).")
    ap.add_argument("--out", default="ch4_dagger")
    ap.add_argument("--demos", type=int, default=3)
    ap.add_argument("--demo-steps", type=int, default=143)
    ap.add_argument("--runs", type=int, default=3, help="corrected runs in round 1")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--eval-runs", type=int, default=11)
    ap.add_argument("--repetitions", type=int, default=11)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    from lbd_recorder.dataset import load_demonstrations, sequences
    from lbd_recorder.evaluate import closed_loop
    from lbd_recorder.scripted_teacher import correction_bag, demonstration_bag
    from lbd_recorder.trainer import DEFAULTS, repeat, seeds_from

    try:
        out = check_out_folder(args.out)
    except OutputError as exc:
        print(f"ch4_dagger: {exc}", file=sys.stderr)
        return 2
    (out / "bags").mkdir(parents=True, exist_ok=True)
    demos = []
    for k in range(args.demos):
        b = out / "bags" / f"demo{k + 1}"
        if not b.exists():
            demonstration_bag(b, args.demo_steps, seed=args.seed + k)
        demos.append(b)
    settings = dict(DEFAULTS["ir"]["esn"], washout=0, ridge=0.0)
    seeds = seeds_from(args.seed, args.repetitions)

    def train(bags, name):
        runs = repeat("esn", sequences(load_demonstrations(bags)), None, seeds, settings)
        best = min(runs, key=lambda r: r[1])
        return str(best[0].save(out / f"{name}.npz", "ir", {"train_bags": [str(b) for b in bags]}))

    m0 = train(demos, "round0")
    corrections, log = [], []
    for k in range(args.runs):
        b = out / "bags" / f"correction{k + 1}"
        if b.exists():
            import shutil
            shutil.rmtree(b)
        _, n_over, contacts = correction_bag(m0, b, args.steps, seed=args.seed + 1000 + k)
        log.append({"bag": str(b), "overridden_steps": n_over, "contact_steps": contacts})
        if n_over:
            corrections.append(b)
    m1 = train(demos + corrections, "round1")
    ev = {name: closed_loop(m, runs=args.eval_runs, steps=args.steps, seed=args.seed, baseline=False)["trained"]
          for name, m in (("round 0", m0), ("round 1", m1))}
    lines = [f"# Interactive correction, wandering (one round): {args.demos} demonstrations, "
             f"{args.runs} corrected runs of {args.steps} steps", "",
             "| corrected run | overridden steps | contact steps while corrected |", "|---|---|---|"]
    lines += [f"| {i + 1} | {c['overridden_steps']} | {c['contact_steps']} |" for i, c in enumerate(log)]
    lines += ["", f"Closed loop, {args.eval_runs} runs of {args.steps} steps (batch engine):", "",
              "| controller | contact steps | collision-free time (s) | coverage (cells of 400) |", "|---|---|---|---|"]
    for name, r in ev.items():
        lines.append(f"| {name} | {np.mean(r['contact_steps']):.1f} ± {np.std(r['contact_steps']):.1f} | "
                     f"{np.mean(r['collision_free_s']):.1f} ± {np.std(r['collision_free_s']):.1f} | "
                     f"{np.mean(r['coverage_cells']):.1f} ± {np.std(r['coverage_cells']):.1f} |")
    report = "\n".join(lines)
    (out / "report.md").write_text(report + "\n")
    (out / "report.json").write_text(json.dumps({"corrections": log, "closed_loop": ev}, indent=1))
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
