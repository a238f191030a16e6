"""`ros2 run khepera_experiments ch4_table44`: thesis §4.5 (task 2, find and reach the red
ball with the camera), in the simulator (the thesis ran it on the real robot).

Two demonstration sets (§4.5.2: "only two demonstration sets are created"), each of
--demos find-and-reach demonstrations by lbd_recorder's scripted teacher with the ball and
the robot placed at random (camera 80 x 60, the pipeline's 20 x 15 = 4 x 4 blocks of it).
Each set trains the models once per repetition and the other tests them (Table 4.4's
layout): NN and ESN on the ball's x; NN, MPL, ESN and rESN on the 8 x 6 x 3 = 144 image
inputs. Then experiment 1 (§4.5.2) for the best image controller of each kind (lowest test
error on set 2): --trials starts 15-20 cm from the ball with the ball about 90 degrees to
the left (out of view), a --time-limit per trial; success = reached (evaluate.py). The
thesis runs 11 trials on each of 11 controllers; --controllers takes more than the best one.
Then Table 4.5 (experiment 2): the best image controller of each kind from about 20 cm with
the ball on its left, rear and right (90, 180, 270 degrees), --t45-reps starts each (thesis
3), time to reach as min to max. Writes report.md / report.json to --out.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
# the start sets: one definition, shared with `lbd_recorder evaluate --starts`
from lbd_recorder.evaluate import BALL_XY, T45_BEARINGS, T45_DISTANCE, T45_SEED_OFFSET

from .outputs import OutputError, check_out_folder

THESIS_TABLE_44 = {
    ("ball_x", "nn"): ("1.9e-2 ± 4.0e-4", "1.8e-2 ± 9.0e-4", "1.9e-2 ± 8.7e-4", "1.6e-2 ± 4.8e-4"),
    ("ball_x", "esn"): ("0.9e-2 ± 9.7e-4", "1.1e-2 ± 6.2e-4", "0.7e-2 ± 4.2e-4", "2.1e-2 ± 3.5e-3"),
    ("image", "nn"): ("2.0e-2 ± 1.6e-3", "2.2e-2 ± 2.4e-3", "2.2e-2 ± 2.6e-3", "1.8e-2 ± 1.6e-3"),
    ("image", "mpl"): ("4.0e-3 ± 4.2e-5", "0.9e-2 ± 9.5e-5", "6.0e-3 ± 3.7e-5", "0.6e-2 ± 9.7e-5"),
    ("image", "esn"): ("4.0e-4 ± 3.5e-5", "0.6e-2 ± 1.7e-3", "6.1e-4 ± 4.7e-5", "0.4e-2 ± 1.2e-3"),
    ("image", "resn"): ("3.9e-4 ± 1.6e-5", "0.5e-2 ± 1.5e-3", "5.2e-4 ± 3.0e-5", "0.4e-2 ± 1.3e-3"),
}
THESIS_SUCCESS = {"esn": "73 %", "resn": "70 %", "mpl": "67 %", "nn": "0 %"}
# Table 4.5 (§4.5.2 experiment 2): time to reach from about 20 cm, per orientation column as
# printed (PROTOCOLS.md §2.6: the column order likely is not the listed 90/180/270 order).
THESIS_TABLE_45 = {"mpl": ("57 s to 80 s", "9 s to 10 s", "never reach"),
                   "esn": ("11 s to 32 s", "7 s to 8 s", "12 s to 19 s"),
                   "resn": ("12 s to 36 s", "8 s to 10 s", "13 s to 23 s")}
ROWS = [("ball_x", "nn"), ("ball_x", "esn"), ("image", "nn"), ("image", "mpl"), ("image", "esn"), ("image", "resn")]


def fmt(v):
    v = np.asarray(v, dtype=float)
    return f"{v.mean():.2e} ± {v.var():.1e}"


def table45(best, ball, args) -> dict:
    """Per kind, per orientation: the trials of the best image controller (find_ball_trial)."""
    from lbd_recorder.evaluate import ball_starts, find_ball_trial
    out = {}
    for kind in ("mpl", "esn", "resn", "nn"):
        path = best[("image", kind)][0]
        cols = []
        for j, bearing in enumerate(T45_BEARINGS):
            starts = ball_starts(ball, args.t45_reps, args.seed + T45_SEED_OFFSET + j,
                                 distance=(T45_DISTANCE, T45_DISTANCE),
                                 bearing_deg=bearing)
            cols.append([find_ball_trial(path, "image", s, ball, args.t45_time_limit, seed=i)
                         for i, s in enumerate(starts)])
        out[kind] = cols
        print(f"ch4_table44: Table 4.5 {kind} done", file=sys.stderr, flush=True)
    return out


def span(trials) -> str:
    """'a s to b s' over the trials that reached, with how many did; 'never reach' if none."""
    t = [r["time_s"] for r in trials if r["reached"]]
    if not t:
        return "never reach"
    return f"{min(t):.0f} s to {max(t):.0f} s ({len(t)}/{len(trials)})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="ch4_table44", description="Thesis Table 4.4 and §4.5.2 in simulation.")
    ap.add_argument("--out", default="ch4_table44")
    ap.add_argument("--demos", type=int, default=3, help="demonstrations per set")
    ap.add_argument("--demo-steps", type=int, default=400, help="steps per demonstration (0.1 s each)")
    ap.add_argument("--repetitions", type=int, default=11)
    ap.add_argument("--iterations", type=int, default=200, help="NN back-propagation passes (thesis silent)")
    ap.add_argument("--trials", type=int, default=11)
    ap.add_argument("--controllers", type=int, default=1, help="best controllers of each kind evaluated")
    ap.add_argument("--time-limit", type=float, default=60.0, help="s per trial")
    ap.add_argument("--t45-reps", type=int, default=3, help="Table 4.5: repetitions per orientation (thesis 3)")
    ap.add_argument("--t45-time-limit", type=float, default=120.0,
                    help="Table 4.5: s per start (the thesis' slowest success took 80 s)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    from lbd_recorder.dataset import load_demonstrations, sequences
    from lbd_recorder.evaluate import ball_starts, find_ball_trial
    from lbd_recorder.scripted_teacher import ball_demonstration_bag
    from lbd_recorder.trainer import DEFAULTS, repeat, seeds_from

    try:
        out = check_out_folder(args.out)
    except OutputError as exc:
        print(f"ch4_table44: {exc}", file=sys.stderr)
        return 2
    (out / "demos").mkdir(parents=True, exist_ok=True)
    sets = []
    for s in range(2):
        bags = []
        for k in range(args.demos):
            b = out / "demos" / f"set{s + 1}_demo{k + 1}"
            if not b.exists():
                ball_demonstration_bag(b, args.demo_steps, seed=args.seed + 100 * s + k)
            bags.append(b)
        sets.append(bags)
    seeds = seeds_from(args.seed, args.repetitions)
    table, best = {}, {}
    (out / "models").mkdir(exist_ok=True)
    for inputs in ("ball_x", "image"):
        data = [sequences(load_demonstrations(b, inputs)) for b in sets]
        for inp, kind in ROWS:
            if inp != inputs:
                continue
            settings = dict(DEFAULTS[inputs][kind])
            if kind == "nn":
                settings["iterations"] = args.iterations
            if kind in ("esn", "resn"):
                # the readout's ridge chosen per reservoir on the training set alone (blocked
                # cross-validation, trainer.fit_esn), never on the closed-loop results below
                settings.update(washout=0, ridge="auto")
            a = repeat(kind, data[0], data[1], seeds, settings)
            b = repeat(kind, data[1], data[0], seeds, settings)
            table[(inputs, kind)] = (a, b)
            ranked = sorted(a, key=lambda r: r[2])[:args.controllers]
            best[(inputs, kind)] = [r[0].save(out / "models" / f"{inputs}_{kind}_{i}.npz", inputs, {})
                                    for i, r in enumerate(ranked)]
            print(f"ch4_table44: {inputs} {kind} done", file=sys.stderr, flush=True)
    n1 = sum(len(x) for x in sequences(load_demonstrations(sets[0], "image"))[0])
    n2 = sum(len(x) for x in sequences(load_demonstrations(sets[1], "image"))[0])
    lines = [f"# Thesis Table 4.4 in simulation: set 1 {n1} examples, set 2 {n2} examples "
             f"({args.demos} demonstrations each), {args.repetitions} repetitions, mean ± variance", "",
             "| input | model | demo 1 learn | demo 2 test | demo 2 learn | demo 1 test | thesis (same columns) |",
             "|---|---|---|---|---|---|---|"]
    for key in ROWS:
        a, b = table[key]
        lines.append(f"| {key[0]} | {key[1].upper()} | {fmt([r[1] for r in a])} | {fmt([r[2] for r in a])} | "
                     f"{fmt([r[1] for r in b])} | {fmt([r[2] for r in b])} | {' / '.join(THESIS_TABLE_44[key])} |")
    ball = BALL_XY
    starts = ball_starts(ball, args.trials, args.seed)
    trials = {}
    for kind in ("esn", "resn", "mpl", "nn"):
        res = [find_ball_trial(p, "image", s, ball, args.time_limit, seed=i)
               for p in best[("image", kind)] for i, s in enumerate(starts)]
        trials[kind] = res
        print(f"ch4_table44: trials {kind} done", file=sys.stderr, flush=True)
    lines += ["", f"Experiment 1 (§4.5.2): {args.trials} starts 15-20 cm from the ball, ball about 90° to the "
              f"left, {args.time_limit:g} s limit, best {args.controllers} image controller(s) of each kind:", "",
              "| model | success | mean time to reach (s) | thesis success |", "|---|---|---|---|"]
    for kind, res in trials.items():
        ok = [r for r in res if r["reached"]]
        t = f"{np.mean([r['time_s'] for r in ok]):.1f}" if ok else "–"
        lines.append(f"| {kind.upper()} | {len(ok)}/{len(res)} ({100 * len(ok) / len(res):.0f} %) | {t} | "
                     f"{THESIS_SUCCESS[kind]} |")
    t45 = table45(best, ball, args)
    lines += ["", f"Table 4.5 (§4.5.2 experiment 2): best image controller of each kind, {args.t45_reps} "
              f"start(s) {100 * T45_DISTANCE:.0f} cm from the ball per orientation, {args.t45_time_limit:g} s limit; "
              "time to reach, min to max ('never reach' when no start did):", "",
              "| model | ball 90° (left) | 180° (rear) | 270° (right) | thesis (orientation 1 / 2 / 3 as printed) |",
              "|---|---|---|---|---|"]
    for kind, cols in t45.items():
        lines.append(f"| {kind.upper()} | {' | '.join(span(c) for c in cols)} | "
                     f"{' / '.join(THESIS_TABLE_45.get(kind, ('-',) * 3))} |")
    report = "\n".join(lines)
    (out / "report.md").write_text(report + "\n")
    (out / "report.json").write_text(json.dumps({
        "table44": {f"{k[0]}/{k[1]}": {"set1_learn": [r[1] for r in a], "set2_test": [r[2] for r in a],
                                      "set2_learn": [r[1] for r in b], "set1_test": [r[2] for r in b]}
                    for k, (a, b) in table.items()},
        "trials": trials, "table45": {k: dict(zip(map(str, T45_BEARINGS), cols)) for k, cols in t45.items()}},
        indent=1))
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
