"""tolman-eval: the semantic evaluation of thesis §5.3.2 for one controller file.

    ros2 run khepera_experiments tolman-eval --controller best.npz --seeds 0:100
    ros2 run khepera_experiments tolman-eval --controller best.npz --seeds 0:1000 --comb gated
    ros2 run khepera_experiments tolman-eval --controller best.npz --mazes mazes/ other.yaml
    ros2 run khepera_experiments tolman-eval --controller out/ch5/table55/esn-fd/controllers/*.npz --seeds 1000:1100

Every maze is run once for T steps (default: the comb setting's, 200 for the thesis');
success = the robot gets within half a branch length of x* (the bottom of the third
branch), and under the `first_branch` rule branch 3 was the first it entered; steps to
target = the first step it is within (Table 5.6). --comb NAME|FILE.json picks the comb
setting (khepera_common.tolman.CombSetting: the geometry --seeds draws from, T, the contact
and success rules; default thesis). --seeds A:B draws maze i from seed i
(draw_combs(1, seed=i)); --mazes reads comb world files (khepera_common.tolman). Prints the
success count, the steps, and which branch the robot entered first in each maze (a wrong
count shows as branch 2 or 4); --out DIR also writes result.json (DIR is checked before the
evaluation runs: an existing folder is reused, a file or an unwritable place is refused, and
so is a result.json that is one of the inputs). A bad controller or maze file (binary, not
UTF-8, not a comb) -> one line naming it, exit 2.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from dataclasses import replace

import numpy as np

from khepera_learning.model_io import ModelFileError
from khepera_common.tolman import THESIS_COMB, CombSetting, draw_combs, load_comb_setting, read_combs
from khepera_common.world import WorldError
from .outputs import OutputError, check_not_inputs, check_out_folder
from .tolman_models import load_controller
from .tolman_task import FIRST_BRANCH_KEYS, OUT_THE_END, STEPS, TolmanTask, semantic


def seed_range(text: str) -> range:
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds wants A:B (integers, A < B), got {text!r}") from None
    if not 0 <= a < b:
        raise argparse.ArgumentTypeError(f"--seeds wants A:B with 0 <= A < B, got {text!r}")
    return range(a, b)


def mazes_from_seeds(seeds, geometry=None) -> list:
    kw = {} if geometry is None else {"geometry": geometry}
    return [draw_combs(1, seed=s, **kw)[0] for s in seeds]


def steps_summary(steps) -> dict:
    s = np.asarray(steps)
    s = s[s > 0]
    if not len(s):
        return {"best": None, "mean": None, "sd": None}
    return {"best": int(s.min()), "mean": float(s.mean()), "sd": float(s.std())}


def evaluate_file(
    controller_path,
    combs,
    steps=None,
    noise_seed=0,
    profile="khepera_ii",
    comb: CombSetting = THESIS_COMB,
    plot_path=None,
    plot_combs=0,
) -> dict:
    """The semantic test of one controller file on `combs` under a comb setting's T and
    rules (steps, if given, replaces its T); plot_path: the paths in the first plot_combs
    combs drawn there (plot_paths)."""
    ctrl = load_controller(controller_path)
    runner, family, genome = ctrl.runner()
    task = TolmanTask(out_scale=family.out_scale, profile=profile).with_comb(comb)
    if steps is not None:
        task = replace(task, steps=int(steps))
    r = semantic(family, genome, combs, noise_seed, task, runner=runner, keep_trajectories=plot_path is not None)
    if plot_path is not None:
        plot_paths(
            plot_path,
            combs[:plot_combs],
            r["trajectories"][0],
            r["first_branch"][0],
            r["success"][0],
            f"{pathlib.Path(controller_path).name} on `{comb.name}`",
        )
    return {
        "controller": str(controller_path),
        "kind": ctrl.kind,
        "comb": comb.name,
        "steps": task.steps,
        "contact": task.contact,
        "success_rule": task.success,
        "mazes": len(combs),
        "successes": int(r["successes"][0]),
        "steps_to_target": steps_summary(r["steps"][0]),
        "per_maze_steps": [int(v) for v in r["steps"][0]],
        "per_maze_success": [bool(v) for v in r["success"][0]],
        "per_maze_first_branch": [int(v) for v in r["first_branch"][0]],
        "first_branch": branch_counts(r["first_branch"][0]),
    }


def by_distance(res: dict, combs, bins: int) -> list:
    """Success and first branch in `bins` quantile bins of d (the distance to the first
    opening): where a controller turns in moves with d if it keeps time, not if it counts
    openings. Each bin: {"d_m": [lo, hi], "mazes", "successes", "first_branch"}."""
    d = np.array([c.d_m for c in combs])
    edges = np.quantile(d, np.linspace(0.0, 1.0, bins + 1))
    which = np.clip(np.searchsorted(edges, d, side="right") - 1, 0, bins - 1)  # each maze in one bin
    succ, first = np.asarray(res["per_maze_success"]), np.asarray(res["per_maze_first_branch"])
    return [
        {
            "d_m": [round(float(edges[i]), 3), round(float(edges[i + 1]), 3)],
            "mazes": int((which == i).sum()),
            "successes": int(succ[which == i].sum()),
            "first_branch": branch_counts(first[which == i]),
        }
        for i in range(bins)
    ]


def _by_distance_lines(rows: list) -> str:
    return "\n".join(
        f"  d in [{r['d_m'][0]:.2f}, {r['d_m'][1]:.2f}] m: {r['mazes']} mazes, success {r['successes']}; "
        + _branches_line(r["first_branch"])
        for r in rows
    )


PLOT_STRETCH, PLOT_DEPTH_M = 3.0, 0.2  # y drawn 3x x; the branches' first 0.2 m shown


def plot_paths(path, combs, traj, first, success, title: str):
    """One panel per comb: its walls and the robot's path in the corridor and the top of
    the branches, y stretched PLOT_STRETCH times so that a weave of a few cm shows; the
    title says the first branch entered; a triangle marks the target branch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    walls = [c.world().quads for c in combs]  # (boxes, 4, 2) per comb
    x0 = min(float(w[..., 0].min()) for w in walls)
    width = max(float(w[..., 0].max() - w[..., 0].min()) for w in walls)
    panel_h = (combs[0].geometry.corridor_width_m + 0.05 + PLOT_DEPTH_M) * PLOT_STRETCH / width * 11
    fig, axs = plt.subplots(len(combs), 1, figsize=(11, (panel_h + 0.45) * len(combs)), squeeze=False)
    for ax, comb, quads, tr, fb, ok in zip(axs[:, 0], combs, walls, traj, first, success):
        for q in quads:
            ax.fill(q[:, 0], q[:, 1], color="0.45", lw=0)
        ax.plot(tr[:, 0], tr[:, 1], color="tab:green" if ok else "tab:red", lw=1.0)
        ax.plot(comb.entry[0], -PLOT_DEPTH_M + 0.02, "kv", ms=6)  # above x*, at the panel's foot
        fb_txt = {0: "none", OUT_THE_END: "out the open end"}.get(int(fb), str(int(fb)))
        ax.set_title(
            f"d = {comb.d_m:.2f} m, d' = {comb.dprime_m:.2f} m: first branch {fb_txt}{' (success)' if ok else ''}",
            fontsize=8,
        )
        ax.set_ylim(-PLOT_DEPTH_M, comb.geometry.corridor_width_m + 0.05)
        ax.set_xlim(x0, x0 + width)  # one scale for every panel
        ax.set_aspect(PLOT_STRETCH)
        ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.3 / fig.get_figheight()))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def branch_counts(first) -> dict:
    """{"1".."4" (more if the comb has more), "none", "out_the_end": mazes} from
    first_branch codes."""
    names = {0: "none", OUT_THE_END: "out_the_end"}
    counts = dict.fromkeys(FIRST_BRANCH_KEYS, 0)
    for v in np.asarray(first).tolist():
        key = names.get(v, str(v))
        counts[key] = counts.get(key, 0) + 1
    return counts


def _report(res: dict) -> str:
    s = res["steps_to_target"]
    steps_txt = (
        "none reached the target"
        if s["best"] is None
        else f"steps to target: best {s['best']}, average {s['mean']:.1f} ± {s['sd']:.1f} (over the successes)"
    )
    return (
        f"{res['controller']} ({res['kind']}): success {res['successes']}/{res['mazes']}; {steps_txt}\n"
        + _branches_line(res["first_branch"])
    )


def _branches_line(b: dict) -> str:
    return (
        "first branch entered: "
        + ", ".join(f"{k} {b[k]}" for k in ("1", "2", "3", "4"))
        + f"; none {b['none']}; out the open end {b['out_the_end']}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tolman-eval", description=__doc__.split("\n")[0])
    ap.add_argument(
        "--controller",
        required=True,
        nargs="+",
        help="controller file(s) (.npz: esn, ffnn or neat); several: each, then the totals",
    )
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--seeds", type=seed_range, help="maze seeds A:B (maze i drawn from seed i)")
    src.add_argument("--mazes", nargs="+", help="comb world files or folders of them")
    ap.add_argument("--steps", type=int, default=None, help=f"T (default: the comb setting's, {STEPS} for thesis)")
    ap.add_argument(
        "--comb",
        default="thesis",
        metavar="NAME|FILE.json",
        help="comb setting (geometry of --seeds' mazes, T, contact and success rules): thesis = legacy, "
        "gated, gated2, or a JSON file (khepera_common README). Default thesis",
    )
    ap.add_argument(
        "--by-d",
        type=int,
        default=0,
        metavar="BINS",
        help="also success and first branch in BINS quantile bins of d, the distance to the first opening "
        "(a timer's choices move with d, a counter's do not)",
    )
    ap.add_argument("--noise-seed", type=int, default=0)
    ap.add_argument("--profile", default="khepera_ii")
    ap.add_argument("--out", help="folder for result.json")
    ap.add_argument(
        "--plot",
        type=int,
        default=0,
        metavar="N",
        help="with --out: paths.png (one controller: paths.png; several: paths_<i>.png), the paths in "
        "the first N mazes",
    )
    args = ap.parse_args(argv)
    if args.plot < 0 or (args.plot and args.out is None):
        ap.error("--plot wants N >= 0 and --out")
    if args.by_d < 0:
        ap.error(f"--by-d wants BINS >= 0, got {args.by_d}")
    if args.steps is not None and args.steps < 1:
        ap.error(f"--steps must be >= 1, got {args.steps}")
    try:
        comb = load_comb_setting(args.comb)
    except ValueError as exc:
        ap.error(str(exc))
    try:
        out = None if args.out is None else check_out_folder(args.out)
        if out is not None:
            check_not_inputs(out, ["result.json"], {"--controller": args.controller, "--mazes": args.mazes})
        combs = mazes_from_seeds(args.seeds, comb.geometry) if args.seeds is not None else read_combs(args.mazes)

        def plot_path(i):
            if not args.plot:
                return None
            return out / ("paths.png" if len(args.controller) == 1 else f"paths_{i}.png")

        if args.plot:
            out.mkdir(parents=True, exist_ok=True)
        results = [
            evaluate_file(c, combs, args.steps, args.noise_seed, args.profile, comb, plot_path(i), args.plot)
            for i, c in enumerate(args.controller)
        ]
    except (ModelFileError, WorldError, OutputError) as e:
        print(f"tolman-eval: {e}", file=sys.stderr)
        return 2
    for res in results:
        print(_report(res))
        if args.by_d:
            res["by_d"] = by_distance(res, combs, args.by_d)
            print(_by_distance_lines(res["by_d"]))
    doc = results[0]
    if len(results) > 1:
        total = {k: sum(r["first_branch"][k] for r in results) for k in results[0]["first_branch"]}
        succ = sorted((r["successes"] for r in results), reverse=True)
        print(
            f"{len(results)} controllers: successes {succ} (median {float(np.median(succ)):g}); all together "
            + _branches_line(total)
        )
        doc = {"controllers": results, "successes": succ, "first_branch_total": total}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "result.json").write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
