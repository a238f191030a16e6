"""`ros2 run khepera_experiments ch4_table44`: thesis §4.5 (task 2, find and reach the red
ball with the camera), in the simulator (the thesis ran it on the real robot).

Two demonstration sets (§4.5.2: "only two demonstration sets are created"), each of
--demos find-and-reach demonstrations (default DEMOS = 20, the thesis 3: chosen from the
validation error, below) by lbd_recorder's scripted teacher with the ball and the robot
placed at random, each ended at the teacher's first stop at the ball (camera 80 x 60, the
pipeline's 20 x 15 = 4 x 4 blocks of it).
Each set trains the models once per repetition and the other tests them (Table 4.4's
layout): NN and ESN on the ball's x; NN, MPL, ESN and rESN on the 8 x 6 x 3 = 144 image
inputs. Then experiment 1 (§4.5.2: "11 trials ... on 11 different controllers") for every
model of Table 4.4: each of the --repetitions controllers fitted to set 1 (--controllers of
them, default all) from --trials starts 15-20 cm from the ball with the ball about 90
degrees to the left (out of view), a --time-limit per trial; success = reached
(evaluate.py). Then Table 4.5 (experiment 2) for every model: its best controller (lowest
test error on set 2, the demonstrations only) from about 20 cm with the ball on its left,
rear and right (90, 180, 270 degrees), --t45-reps starts each (thesis 3), time to reach as
min to max. The hyper-parameters the thesis leaves open are chosen on the demonstrations
alone before any closed-loop trial: the ESN/rESN ridge and the MPL tolerance by blocked
cross-validation on the training set (model_fitting.fit_esn, select_mpl_tolerance), the best
controller by set-2 error. --models runs only the named rows (e.g. image/esn); --readout key
fits the ESN and rESN rows with the key readout (trainer: one output per teacher key,
argmax; *a variant, not the thesis' regression readout, which is the default); --mpl-s
auto fits the MPL row with s chosen with the tolerance by blocked cross-validation on
held-out key accuracy (*a variant, not the thesis' s = 4, the default). --jobs runs the closed-loop trials in that many processes (same
numbers for any value). Writes to --out: report.md (with the command and the wall time),
report.json, models/ (every controller, with the command, seed and commit in its meta),
trajectories.png (teacher vs the best image ESN from experiment-1 starts) and outputs.png
(teacher commands vs the best image ESN's outputs over a set-2 demonstration, and its
wheel commands over closed-loop trials).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

# the start sets: one definition, shared with `lbd_training evaluate --starts`
from lbd_training.evaluate import BALL_XY, T45_BEARINGS, T45_DISTANCE, T45_SEED_OFFSET

from khepera_common.tables import mean_var as fmt
from lbd_training.model_fitting import READOUTS

from .ch3_models import git_commit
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
# printed (doc/thesis.md, "Table 4.5": the column order likely is not the listed 90/180/270 order).
THESIS_TABLE_45 = {
    "mpl": ("57 s to 80 s", "9 s to 10 s", "never reach"),
    "esn": ("11 s to 32 s", "7 s to 8 s", "12 s to 19 s"),
    "resn": ("12 s to 36 s", "8 s to 10 s", "13 s to 23 s"),
}
ROWS = [("ball_x", "nn"), ("ball_x", "esn"), ("image", "nn"), ("image", "mpl"), ("image", "esn"), ("image", "resn")]


KINDS_T45 = list(ROWS)  # Table 4.5 for every model of Table 4.4
# The order the models are fitted and run in (the report keeps Table 4.4's): the chapter's
# result (the image ESN) first, the models whose failed trials run the whole time limit last.
RUN_ORDER = [
    ("image", "esn"),
    ("image", "resn"),
    ("image", "mpl"),
    ("ball_x", "esn"),
    ("ball_x", "nn"),
    ("image", "nn"),
]
# Demonstrations per set (*the thesis: 3). The held-out error of the image ESN (11
# reservoirs fitted to set-1 demonstrations 1..n, ridge by cross-validation, tested on 20
# set-2 demonstrations), at input scaling 0.3: 1.1e-2 for n = 3 and 6, 7.6e-3 for 10,
# 5.5e-3 for 20, then level: 5.3e-3 for 30, 5.4e-3 for 40 (at 1: 1.3e-2, 9.7e-3, 8.5e-3,
# 6.8e-3, 6.3e-3, 6.1e-3); doc/chapter4.md of khepera_experiments has the table.
DEMOS = 20
PLOT_STARTS = 3  # experiment-1 starts drawn in trajectories.png


def _trial(job):
    """find_ball_trial of one (path, inputs, start, ball, limit, seed[, trace]) (a pool task)."""
    from lbd_training.evaluate import find_ball_trial

    path, inputs, start, ball, limit, seed, *trace = job
    return find_ball_trial(path, inputs, start, ball, limit, seed=seed, trace=bool(trace and trace[0]))


def pool_map(fn, jobs, n_jobs: int) -> list:
    """fn (a module-level function) over the jobs, results in order; n_jobs > 1 spreads them
    over processes (each job is seeded, so the numbers do not depend on n_jobs)."""
    if n_jobs <= 1:
        return [fn(j) for j in jobs]
    from khepera_learning.backends import die_with_parent  # no orphans if this command is killed

    with ProcessPoolExecutor(n_jobs, initializer=die_with_parent, initargs=(os.getpid(),)) as pool:
        return list(pool.map(fn, jobs, chunksize=1))


def run_trials(jobs, n_jobs: int) -> list:
    """The trials (find_ball_trial jobs) in order, in n_jobs processes."""
    return pool_map(_trial, jobs, n_jobs)


def label(key) -> str:
    return f"{key[0]} {key[1].upper()}"


def span(trials) -> str:
    """'a s to b s' over the trials that reached, with how many did; 'never reach' if none."""
    t = [r["time_s"] for r in trials if r["reached"]]
    if not t:
        return "never reach"
    return f"{min(t):.0f} s to {max(t):.0f} s ({len(t)}/{len(trials)})"


def parse(argv):
    ap = argparse.ArgumentParser(prog="ch4_table44", description="Thesis Table 4.4 and §4.5.2 in simulation.")
    ap.add_argument("--out", default="ch4_table44")
    ap.add_argument(
        "--demos",
        type=int,
        default=DEMOS,
        help="demonstrations per set (default %(default)s: where the validation error levels off; "
        "the thesis used 3)",
    )
    ap.add_argument("--demo-steps", type=int, default=400, help="steps per demonstration (0.1 s each)")
    ap.add_argument("--repetitions", type=int, default=11)
    ap.add_argument("--iterations", type=int, default=200, help="NN back-propagation passes (thesis silent)")
    ap.add_argument("--trials", type=int, default=11, help="experiment-1 starts per controller")
    ap.add_argument(
        "--controllers",
        type=int,
        default=0,
        help="experiment-1 controllers per model (0, default: every repetition, thesis 11)",
    )
    ap.add_argument("--time-limit", type=float, default=60.0, help="s per trial")
    ap.add_argument("--t45-reps", type=int, default=3, help="Table 4.5: repetitions per orientation (thesis 3)")
    ap.add_argument(
        "--t45-time-limit",
        type=float,
        default=120.0,
        help="Table 4.5: s per start (the thesis' slowest success took 80 s)",
    )
    ap.add_argument("--jobs", type=int, default=1, help="processes for the closed-loop trials")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--models",
        default="all",
        help="comma-separated rows INPUTS/MODEL to run, e.g. image/esn (default all: "
        + ", ".join(f"{i}/{m}" for i, m in ROWS)
        + ")",
    )
    ap.add_argument(
        "--readout",
        default="regression",
        choices=READOUTS,
        help="ESN/rESN readout: regression (default, the thesis') or key (one output per teacher "
        "key, the largest one driven)",
    )
    ap.add_argument(
        "--mpl-s",
        default="4",
        choices=("4", "auto"),
        help="MPL pixels per rule: 4 (default, Table 4.2) or auto (chosen with the tolerance per rule "
        "set by blocked cross-validation on held-out key accuracy; not the thesis')",
    )
    args = ap.parse_args(argv)
    if args.models == "all":
        args.rows = list(ROWS)
    else:
        args.rows = [tuple(m.strip().split("/", 1)) for m in args.models.split(",") if m.strip()]
        bad = [m for m in args.rows if m not in ROWS]
        if bad or not args.rows:
            ap.error(
                f"--models: unknown row(s) {['/'.join(b) for b in bad] or args.models!r}; rows: "
                + ", ".join(f"{i}/{m}" for i, m in ROWS)
            )
    for name in ("demos", "demo_steps", "repetitions", "iterations", "trials", "t45_reps", "jobs"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if not 0 <= args.controllers <= args.repetitions:
        ap.error(f"--controllers must be 0 (all) to --repetitions ({args.repetitions}), got {args.controllers}")
    if not (args.time_limit > 0 and args.t45_time_limit > 0):
        ap.error("--time-limit and --t45-time-limit must be positive")
    return args


def demonstration(path, args, seed):
    """One find-and-reach demonstration of seed `seed` (ch4_models rebuilds them so too):
    the teacher's scene, ended at its first stop at the ball (end_at_stop)."""
    from lbd_training.scripted_teacher import ball_demonstration_bag

    return ball_demonstration_bag(path, args.demo_steps, seed=seed, end_at_stop=True)


def demonstration_sets(out, args) -> list:
    """The two demonstration sets' bags in OUT/demos (kept: a second call reuses them)."""
    (out / "demos").mkdir(parents=True, exist_ok=True)
    sets = []
    for s in range(2):
        bags = []
        for k in range(args.demos):
            b = out / "demos" / f"set{s + 1}_demo{k + 1}"
            if not b.exists():
                demonstration(b, args, args.seed + 100 * s + k)
            bags.append(b)
        sets.append(bags)
    return sets


def fit_model(out, sets, key, args, provenance, data) -> tuple:
    """One row of Table 4.4: (fits on set 1 tested on set 2, fits on set 2 tested on set 1)
    and the set-1 fits' model paths (repetition order). Every choice here is made on the
    demonstrations: ridge and tolerance by cross-validation inside the training set."""
    from lbd_training.dataset import load_demonstrations, sequences
    from lbd_training.model_fitting import DEFAULTS, key_accuracy, repeat, seeds_from

    inputs, kind = key
    if inputs not in data:
        data[inputs] = [sequences(load_demonstrations(b, inputs)) for b in sets]
    settings = dict(DEFAULTS[inputs][kind])
    if kind == "nn":
        settings["iterations"] = args.iterations
    if kind == "mpl" and args.mpl_s == "auto":  # the thesis' s = 4 rows' files stay as they were
        settings["s"] = "auto"
    if kind in ("esn", "resn"):
        # the readout's ridge chosen per reservoir on the training set alone (blocked
        # cross-validation, model_fitting.fit_esn), never on the closed-loop results
        settings.update(washout=0, ridge="auto")
        if args.readout != "regression":  # the regression rows' files stay as they were
            settings["readout"] = args.readout
    seeds = seeds_from(args.seed, args.repetitions)
    a = repeat(kind, data[inputs][0], data[inputs][1], seeds, settings)
    b = repeat(kind, data[inputs][1], data[inputs][0], seeds, settings)
    (out / "models").mkdir(exist_ok=True)
    paths = [
        str(
            r[0].save(
                out / "models" / f"{inputs}_{kind}_{i}.npz",
                inputs,
                dict(
                    provenance,
                    repetition=i,
                    train_bags=[str(q.relative_to(out)) for q in sets[0]],
                    test_bags=[str(q.relative_to(out)) for q in sets[1]],
                    train_mse=float(r[1]),
                    test_mse=float(r[2]),
                ),
            )
        )
        for i, r in enumerate(a)
    ]
    # the share of set-2 samples whose rounded command is the teacher's (set-1 fits)
    data.setdefault("key_accuracy", {})[key] = [key_accuracy(r[0].predict, *data[inputs][1]) for r in a]
    print(f"ch4_table44: {inputs} {kind} fitted", file=sys.stderr, flush=True)
    return (a, b), paths


def best_index(fits) -> int:
    """The repetition whose set-1 fit has the lowest set-2 error (the demonstrations'
    validation; no closed-loop result is used)."""
    return int(np.argmin([r[2] for r in fits[0]]))


def experiment1(key, paths, starts, args) -> list:
    """[controller][start] trials of one model's first --controllers controllers."""
    n = args.controllers or args.repetitions
    jobs = [(p, key[0], s, BALL_XY, args.time_limit, k) for p in paths[:n] for k, s in enumerate(starts)]
    res = iter(run_trials(jobs, args.jobs))
    return [[next(res) for _ in starts] for _ in paths[:n]]


def table45(key, path, args) -> list:
    """[orientation][start] trials of one model's best controller."""
    from lbd_training.evaluate import ball_starts

    jobs = []
    for j, bearing in enumerate(T45_BEARINGS):
        starts = ball_starts(
            BALL_XY,
            args.t45_reps,
            args.seed + T45_SEED_OFFSET + j,
            distance=(T45_DISTANCE, T45_DISTANCE),
            bearing_deg=bearing,
        )
        jobs += [(path, key[0], s, BALL_XY, args.t45_time_limit, i) for i, s in enumerate(starts)]
    res = iter(run_trials(jobs, args.jobs))
    return [[next(res) for _ in range(args.t45_reps)] for _ in T45_BEARINGS]


def report_lines(table, trials, t45, best, sets, args, command, wall_s, key_acc=None) -> list:
    from lbd_training.dataset import load_demonstrations, sequences

    n1 = sum(len(x) for x in sequences(load_demonstrations(sets[0], "image"))[0])
    n2 = sum(len(x) for x in sequences(load_demonstrations(sets[1], "image"))[0])
    n = args.controllers or args.repetitions
    pending = [label(k) for k in args.rows if k not in t45]
    lines = [
        f"Command: `{command}` (wall time {wall_s / 60:.1f} min"
        + (f"; not yet run: {', '.join(pending)})" if pending else ")"),
        "",
        f"# Thesis Table 4.4 in simulation: set 1 {n1} examples, set 2 {n2} examples "
        f"({args.demos} demonstrations each), {args.repetitions} repetitions, mean ± variance",
        "",
        "| input | model | demo 1 learn | demo 2 test | demo 2 learn | demo 1 test | thesis (same columns) |",
        "|---|---|---|---|---|---|---|",
    ]
    for key in ROWS:
        if key in table:
            a, b = table[key]
            lines.append(
                f"| {key[0]} | {key[1].upper()} | {fmt([r[1] for r in a])} | {fmt([r[2] for r in a])} | "
                f"{fmt([r[1] for r in b])} | {fmt([r[2] for r in b])} | {' / '.join(THESIS_TABLE_44[key])} |"
            )
    lines += [
        "",
        f"ESN/rESN readout: {args.readout}"
        + (
            " (the thesis')"
            if args.readout == "regression"
            else " (one output per teacher key, the largest driven; not the thesis')"
        )
        + "; MPL s: "
        + (
            "4 (the thesis')"
            if args.mpl_s == "4"
            else "chosen per rule set with the tolerance on held-out key accuracy (not the thesis')"
        )
        + ". Held-out key accuracy "
        "(share of set-2 samples whose rounded command of a set-1 fit is the teacher's), mean (min to max) "
        "over the repetitions:",
        "",
    ]
    for key in ROWS:
        if key_acc and key in key_acc:
            v = 100 * np.asarray(key_acc[key])
            lines.append(f"- {label(key)}: {v.mean():.1f} % ({v.min():.1f} to {v.max():.1f} %)")
    lines += [
        "",
        f"Experiment 1 (§4.5.2): {n} controllers (the set-1 fits) x {args.trials} starts 15-20 cm from "
        f"the ball, ball about 90° to the left, {args.time_limit:g} s limit:",
        "",
        "| model | success | per controller (reached of {0}) | mean time to reach (s) | best controller (set-2 "
        "error) | thesis success |".format(args.trials),
        "|---|---|---|---|---|---|",
    ]
    for key in ROWS:
        if key not in trials:
            continue
        res = [r for c in trials[key] for r in c]
        ok = [r for r in res if r["reached"]]
        per = " ".join(str(sum(r["reached"] for r in c)) for c in trials[key])
        t = f"{np.mean([r['time_s'] for r in ok]):.1f}" if ok else "–"
        b = sum(r["reached"] for r in trials[key][best[key]]) if best[key] < len(trials[key]) else "-"
        thesis = THESIS_SUCCESS[key[1]] if key[0] == "image" else "-"
        lines.append(
            f"| {label(key)} | {len(ok)}/{len(res)} ({100 * len(ok) / len(res):.0f} %) | {per} | {t} | "
            f"{b}/{args.trials} | {thesis} |"
        )
    lines += [
        "",
        f"Table 4.5 (§4.5.2 experiment 2): the best controller of each model (lowest set-2 error), "
        f"{args.t45_reps} start(s) {100 * T45_DISTANCE:.0f} cm from the ball per orientation, "
        f"{args.t45_time_limit:g} s limit; time to reach, min to max (reached of starts; 'never reach' "
        "when no start did):",
        "",
        "| model | ball 90° (left) | 180° (rear) | 270° (right) | thesis (orientation 1 / 2 / 3 as printed) |",
        "|---|---|---|---|---|",
    ]
    for key in KINDS_T45:
        if key not in t45:
            continue
        thesis = THESIS_TABLE_45.get(key[1], ("-",) * 3) if key[0] == "image" else ("-",) * 3
        lines.append(f"| {label(key)} | {' | '.join(span(c) for c in t45[key])} | {' / '.join(thesis)} |")
    return lines


def write_report(out, table, trials, t45, best, sets, args, provenance, t0, key_acc=None) -> str:
    """report.md / report.json of the rows done so far (rewritten after each model, so a
    long run's finished models are on disk before the rest)."""
    wall = time.perf_counter() - t0
    report = "\n".join(report_lines(table, trials, t45, best, sets, args, provenance["command"], wall, key_acc))
    (out / "report.md").write_text(report + "\n")
    (out / "report.json").write_text(
        json.dumps(
            {
                "command": provenance["command"],
                "wall_s": wall,
                "commit": provenance["commit"],
                "table44": {
                    f"{k[0]}/{k[1]}": {
                        "set1_learn": [r[1] for r in a],
                        "set2_test": [r[2] for r in a],
                        "set2_learn": [r[1] for r in b],
                        "set1_test": [r[2] for r in b],
                    }
                    for k, (a, b) in table.items()
                },
                "readout": args.readout,
                "mpl_s": args.mpl_s,
                "key_accuracy": {f"{k[0]}/{k[1]}": v for k, v in (key_acc or {}).items()},
                "best": {f"{k[0]}/{k[1]}": v for k, v in best.items()},
                "experiment1": {f"{k[0]}/{k[1]}": v for k, v in trials.items()},
                "table45": {f"{k[0]}/{k[1]}": dict(zip(map(str, T45_BEARINGS), cols)) for k, cols in t45.items()},
            },
            indent=1,
        )
    )
    return report


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse(argv)
    try:
        out = check_out_folder(args.out)
    except OutputError as exc:
        print(f"ch4_table44: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    command = ("ros2 run khepera_experiments ch4_table44 " + shlex.join(argv)).strip()
    provenance = dict(command=command, command_seed=args.seed, commit=git_commit(Path(__file__).parent))
    sets = demonstration_sets(out, args)
    from lbd_training.evaluate import ball_starts

    starts = ball_starts(BALL_XY, args.trials, args.seed)
    table, trials, t45, best, data = {}, {}, {}, {}, {}
    for key in [k for k in RUN_ORDER if k in args.rows]:
        table[key], paths = fit_model(out, sets, key, args, provenance, data)
        best[key] = best_index(table[key])
        trials[key] = experiment1(key, paths, starts, args)
        t45[key] = table45(key, paths[best[key]], args)
        if key == ("image", "esn"):
            plots(out, sets, paths[best[key]], table[key][0][best[key]][0], starts[:PLOT_STARTS], args)
        report = write_report(out, table, trials, t45, best, sets, args, provenance, t0, data.get("key_accuracy"))
        print(f"ch4_table44: {label(key)} done", file=sys.stderr, flush=True)
    print(report)
    return 0


def plots(out, sets, esn_path, esn_fit, starts, args):
    """trajectories.png: the teacher and the best image ESN from the same experiment-1
    starts; outputs.png: the teacher's commands and the ESN's outputs over the first set-2
    demonstration (offline), and the ESN's wheel commands over those closed-loop trials."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from khepera_common.world import load_world
    from lbd_training.dataset import load_demonstrations
    from lbd_training.scripted_teacher import ball_rollout, place_ball
    from lbd_training.ball_task import reached

    w = place_ball(load_world("arena"), BALL_XY)
    esn = [_trial((esn_path, "image", s, BALL_XY, args.time_limit, k, True)) for k, s in enumerate(starts)]
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.add_patch(plt.Circle(BALL_XY, w.ball.radius, color="red", alpha=0.6))
    for k, s in enumerate(starts):
        xy = []
        for st in ball_rollout(w, s, int(args.time_limit * 10), seed=k):
            pose = st.sim.robots[0].pose
            xy.append(pose[:2].copy())
            if reached(pose, st.sim.ball_position, w.ball.radius, st.sim.model.body_radius_m):
                break
        xy = np.array(xy)
        ax.plot(xy[:, 0], xy[:, 1], "k-", lw=2, alpha=0.5, label="teacher (demonstrated)" if k == 0 else None)
        p = np.array(esn[k]["poses"])
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:red", lw=1.2, label="ESN (reproduced)" if k == 0 else None)
        ax.plot(*s[:2], "o", color="tab:blue")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8)
    ax.set_title("Find and reach: teacher vs best image ESN, experiment-1 starts")
    fig.savefig(out / "trajectories.png", dpi=120, bbox_inches="tight")
    plt.close(fig)

    ep = load_demonstrations(sets[1][:1], "image")[0].episodes[0]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7))
    t = (ep.t_ns - ep.t_ns[0]) * 1e-9
    y = esn_fit.predict(ep.X)
    for j, side in enumerate(("left", "right")):
        axes[j].step(t, 20 * ep.Y[:, j], where="post", color="k", label="teacher")
        axes[j].plot(t, 20 * y[:, j], color="tab:red", label="ESN output")
        axes[j].set_ylabel(f"{side} (units)")
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("time (s), set-2 demonstration 1 (offline)")
    for k, r in enumerate(esn):
        c = np.array(r["commands"]).reshape(-1, 2)
        tt = 0.1 * np.arange(len(c))
        axes[2].step(tt, c[:, 0], where="post", color=f"C{k}", label=f"start {k + 1} left")
        axes[2].step(tt, c[:, 1], where="post", color=f"C{k}", ls="--", label=f"start {k + 1} right")
    axes[2].set_xlabel("time (s), closed loop from experiment-1 starts (ESN wheel commands)")
    axes[2].set_ylabel("command (units)")
    axes[2].legend(fontsize=6, ncol=3)
    fig.tight_layout()
    fig.savefig(out / "outputs.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
