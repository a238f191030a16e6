"""`ros2 run khepera_experiments ch4_mpl`: why the thesis' MPL (Table 4.2: s = 4 pixels per
rule, majority vote) fails the find-and-reach task here, measured on the demonstrations
alone (no closed loop), and what s the demonstrations themselves choose.

On ch4_table44's two demonstration sets (the same bags for the same --seed and --demos),
the --repetitions rule sets of run seeds seeds_from(--seed, n) fitted to set 1 are read on
set 2's samples:
1. the thesis' MPL (s = 4, the tolerance chosen as the trainer chooses it): per rule set,
   the share of samples whose voted command is the teacher's, split by whether the ball is
   in view (the pipeline's ball_x; out of view the teacher always turns left), the share of
   "left" votes where the ball is out of view, how many rules match an image, and the
   pooled confusion (teacher key -> MPL key);
2. s and the tolerance over MPL_S_GRID x MPL_TOLERANCE_GRID: the blocked cross-validation
   key accuracy on set 1 (model_fitting.select_mpl_s, the criterion of `train --s auto`, and the
   pair it picks per rule set) beside the set-2 key accuracy and "left" share, reported only.
Closed loop for the chosen s: `ch4_table44 --models image/mpl --mpl-s auto`.
Writes report.md (with the command and wall time), report.json and grid.png to --out.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from .outputs import OutputError, check_out_folder

LEFT = (4, 8)  # the teacher's search key (scripted_teacher.key_wheels("left", ...)), units


def parse(argv):
    from .ch4_table44 import DEMOS

    ap = argparse.ArgumentParser(prog="ch4_mpl", description="The thesis' MPL on the find-and-reach demonstrations.")
    ap.add_argument("--out", default="ch4_mpl")
    ap.add_argument("--demos", type=int, default=DEMOS, help="demonstrations per set (ch4_table44's default)")
    ap.add_argument("--demo-steps", type=int, default=400, help="steps per demonstration (0.1 s each)")
    ap.add_argument("--repetitions", type=int, default=11, help="rule sets (run seeds)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    for name in ("demos", "demo_steps", "repetitions"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    return args


def load_sets(out, args):
    """[(X image, Y, ball in view)] for set 1 and set 2, the samples of every episode."""
    from khepera_common.camera_features import UNSEEN_X
    from lbd_training.dataset import load_demonstrations, sequences

    from .ch4_table44 import demonstration_sets

    sets = []
    for bags in demonstration_sets(out, args):
        Xs, Ys = sequences(load_demonstrations(bags, "image"))
        bx, _ = sequences(load_demonstrations(bags, "ball_x"))
        sets.append((np.concatenate(Xs), np.concatenate(Ys), np.concatenate(bx)[:, 0] != UNSEEN_X))
    return sets


def read_rule_set(model, X, Y, seen) -> dict:
    """What one rule set votes on the samples (X, Y): key accuracy overall, out of view and
    in view, the left share out of view, the matching rules per image."""
    from lbd_training.model_fitting import commands_of

    vote, dist, voters = model.vote_with_voters(X)
    got, want = commands_of(vote), commands_of(Y)
    hit = np.all(got == want, axis=1)
    left = np.all(got == LEFT, axis=1)
    return {
        "accuracy": float(hit.mean()),
        "accuracy_unseen": float(hit[~seen].mean()),
        "accuracy_seen": float(hit[seen].mean()),
        "left_unseen": float(left[~seen].mean()),
        "exact_match_share": float(np.mean(dist == 0)),
        "median_voters": float(np.median(voters)),
        "rules": int(model.n_rules),
        "confusion": confusion(want, got),
    }


def confusion(want, got) -> dict:
    """{"teacher -> mpl": count} over the samples (commands as 'l,r')."""
    out = {}
    for a, b in zip(map(tuple, want), map(tuple, got)):
        k = f"{a[0]},{a[1]} -> {b[0]},{b[1]}"
        out[k] = out.get(k, 0) + 1
    return dict(sorted(out.items()))


def thesis_rows(sets, seeds):
    """Part 1: the thesis' MPL (s = 4, the trainer's tolerance) of each run seed."""
    from lbd_training.model_fitting import DEFAULTS, fit

    (X1, Y1, _), (X2, Y2, seen2) = sets
    rows = []
    for s in seeds:
        f = fit("mpl", [X1], [Y1], s, dict(DEFAULTS["image"]["mpl"]))
        rows.append({"seed": s, "tolerance": f.settings["tolerance"], **read_rule_set(f.model, X2, Y2, seen2)})
    return rows


def grid(sets, seeds):
    """Part 2: per run seed, select_mpl_s's cross-validation curve and choice on set 1, and
    the set-2 key accuracy and left share out of view of every (s, tolerance)."""
    from khepera_learning import mpl
    from lbd_training.model_fitting import MPL_S_GRID, MPL_TOLERANCE_GRID, mpl_s_grid, select_mpl_s

    (X1, Y1, _), (X2, Y2, seen2) = sets
    s_grid = mpl_s_grid(X1.shape[1], MPL_S_GRID)
    per_seed = []
    for sd in seeds:
        s_best, tol_best, cv = select_mpl_s(X1, Y1, sd)
        test = [
            [read_rule_set(mpl.fit_mpl(X1, Y1, s=s, seed=sd, tolerance=t), X2, Y2, seen2) for t in MPL_TOLERANCE_GRID]
            for s in s_grid
        ]
        per_seed.append(
            {
                "seed": sd,
                "s": s_best,
                "tolerance": tol_best,
                "cv_key_accuracy": cv,
                "set2_key_accuracy": [[c["accuracy"] for c in row] for row in test],
                "set2_left_unseen": [[c["left_unseen"] for c in row] for row in test],
            }
        )
        print(f"ch4_mpl: grid of seed {sd} done (s {s_best}, tolerance {tol_best:g})", file=sys.stderr, flush=True)
    return {"s_grid": s_grid, "tolerance_grid": list(MPL_TOLERANCE_GRID), "per_seed": per_seed}


def pct(v) -> str:
    v = 100 * np.asarray(v, dtype=float)
    return f"{v.mean():.1f} % ({v.min():.1f}-{v.max():.1f})"


def report_lines(sets, rows, g, command, wall_s) -> list:
    (X1, Y1, seen1), (X2, Y2, seen2) = sets
    from lbd_training.model_fitting import commands_of

    def keys(Y):
        u, c = np.unique(commands_of(Y), axis=0, return_counts=True)
        return ", ".join(f"({a}, {b}) {n}" for (a, b), n in zip(u, c))

    lines = [
        f"Command: `{command}` (wall time {wall_s / 60:.1f} min)",
        "",
        "# The thesis' MPL on the find-and-reach demonstrations (offline)",
        "",
        f"Set 1: {len(X1)} samples, teacher commands {keys(Y1)}; ball out of view in {100 * np.mean(~seen1):.0f} %"
        f" (there the teacher always turns left, {LEFT}). Set 2: {len(X2)} samples, {keys(Y2)}; ball out of "
        f"view in {100 * np.mean(~seen2):.0f} %.",
        "",
        f"## 1. Table 4.2's MPL (s = 4, majority vote), {len(rows)} rule sets fitted to set 1, read on set 2",
        "",
        "| rule set | tolerance | key accuracy | ball out of view | ball in view | 'left' where out of view "
        "| rules matching an image (median, of all) |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(rows):
        lines.append(
            f"| {i} | {r['tolerance']:g} | {100 * r['accuracy']:.1f} % | {100 * r['accuracy_unseen']:.1f} % | "
            f"{100 * r['accuracy_seen']:.1f} % | {100 * r['left_unseen']:.1f} % | "
            f"{r['median_voters']:.0f} of {r['rules']} |"
        )
    pooled = {}
    for r in rows:
        for k, n in r["confusion"].items():
            pooled[k] = pooled.get(k, 0) + n
    lines += [
        "",
        "Pooled over the rule sets, teacher command -> MPL command (samples): "
        + "; ".join(f"{k} {n}" for k, n in pooled.items()),
        "",
        f"## 2. s and tolerance (mean over the {len(g['per_seed'])} rule sets)",
        "",
        "Set-1 blocked cross-validation key accuracy (the selection criterion of `train --s auto`) / set-2 key "
        "accuracy / set-2 'left' where the ball is out of view:",
        "",
        "| s | " + " | ".join(f"tolerance {t:g}" for t in g["tolerance_grid"]) + " |",
        "|---|" + "---|" * len(g["tolerance_grid"]),
    ]
    cv = np.mean([p["cv_key_accuracy"] for p in g["per_seed"]], axis=0)
    te = np.mean([p["set2_key_accuracy"] for p in g["per_seed"]], axis=0)
    lu = np.mean([p["set2_left_unseen"] for p in g["per_seed"]], axis=0)
    for i, s in enumerate(g["s_grid"]):
        lines.append(
            f"| {s} | "
            + " | ".join(
                f"{100 * cv[i, j]:.0f} / {100 * te[i, j]:.0f} / {100 * lu[i, j]:.0f} %"
                for j in range(len(g["tolerance_grid"]))
            )
            + " |"
        )
    lines += [
        "",
        "Chosen per rule set by the cross-validation (s, tolerance): "
        + ", ".join(f"({p['s']}, {p['tolerance']:g})" for p in g["per_seed"]),
        "",
    ]
    return lines


def plot(out, g):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, key, title in (
        (axes[0], "cv_key_accuracy", "set-1 cross-validation (selection)"),
        (axes[1], "set2_key_accuracy", "set 2 (reported only)"),
    ):
        v = 100 * np.mean([p[key] for p in g["per_seed"]], axis=0)
        im = ax.imshow(v, cmap="viridis", vmin=50, vmax=100, aspect="auto")
        for (i, j), x in np.ndenumerate(v):
            ax.text(j, i, f"{x:.0f}", ha="center", va="center", color="w", fontsize=8)
        ax.set_xticks(range(len(g["tolerance_grid"])), [f"{t:g}" for t in g["tolerance_grid"]])
        ax.set_yticks(range(len(g["s_grid"])), [str(s) for s in g["s_grid"]])
        ax.set_xlabel("tolerance (bin width)")
        ax.set_ylabel("s (pixels per rule)")
        ax.set_title(f"MPL key accuracy (%), {title}", fontsize=9)
    fig.colorbar(im, ax=axes, shrink=0.8)
    fig.savefig(out / "grid.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse(argv)
    try:
        out = check_out_folder(args.out)
    except OutputError as exc:
        print(f"ch4_mpl: {exc}", file=sys.stderr)
        return 2
    from lbd_training.model_fitting import seeds_from

    t0 = time.perf_counter()
    command = ("ros2 run khepera_experiments ch4_mpl " + shlex.join(argv)).strip()
    sets = load_sets(Path(out), args)
    seeds = seeds_from(args.seed, args.repetitions)
    rows = thesis_rows(sets, seeds)
    g = grid(sets, seeds)
    wall = time.perf_counter() - t0
    report = "\n".join(report_lines(sets, rows, g, command, wall))
    (out / "report.md").write_text(report + "\n")
    (out / "report.json").write_text(
        json.dumps({"command": command, "wall_s": wall, "thesis_mpl": rows, "grid": g}, indent=1)
    )
    plot(out, g)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
