"""tolman-eval: the semantic evaluation of thesis §5.3.2 for one controller file.

    ros2 run khepera_experiments tolman-eval --controller best.npz --seeds 0:100
    ros2 run khepera_experiments tolman-eval --controller best.npz --seeds 0:1000 --comb gated
    ros2 run khepera_experiments tolman-eval --controller best.npz --mazes mazes/ other.yaml
    ros2 run khepera_experiments tolman-eval --controller out/ch5/table55/esn-fd/controllers/*.npz --seeds 1000:1100

Every maze is run once for T steps (default: the comb setting's, 200 for the thesis');
success = the robot gets within half a branch length of x* (the bottom of the third
branch), and under the `first_branch` rule branch 3 was the first it entered; steps to
target = the first step it is within (Table 5.6). --comb NAME|FILE.json picks the comb
setting (khepera_sim.tolman.CombSetting: the geometry --seeds draws from, T, the contact
and success rules; default thesis). --seeds A:B draws maze i from seed i
(draw_combs(1, seed=i)); --mazes reads comb world files (khepera_sim.tolman). Prints the
success count, the steps, and which branch the robot entered first in each maze (a wrong
count shows as branch 2 or 4); --out DIR also writes result.json (DIR is checked before the
evaluation runs: an existing folder is reused, a file or an unwritable place is refused, and
so is a result.json that is one of the inputs). A bad controller or maze file (binary, not
UTF-8, not a comb) -> one line naming it, exit 2.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

import numpy as np

from khepera_learning.model_io import ModelFileError
from khepera_sim.tolman import THESIS_COMB, CombSetting, draw_combs, load_comb_setting, read_combs
from khepera_sim.world import WorldError
from .outputs import OutputError, check_not_inputs, check_out_folder
from .tolman_models import load_controller
from .tolman_task import OUT_THE_END, STEPS, TolmanTask, semantic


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


def evaluate_file(controller_path, combs, steps=None, noise_seed=0, profile="khepera_ii",
                  comb: CombSetting = THESIS_COMB) -> dict:
    """The semantic test of one controller file on `combs` under a comb setting's T and
    rules (steps, if given, replaces its T)."""
    ctrl = load_controller(controller_path)
    runner, family, genome = ctrl.runner()
    task = TolmanTask(out_scale=family.out_scale, profile=profile).with_comb(comb)
    if steps is not None:
        task = replace(task, steps=int(steps))
    r = semantic(family, genome, combs, noise_seed, task, runner=runner)
    return {"controller": str(controller_path), "kind": ctrl.kind, "comb": comb.name, "steps": task.steps,
            "contact": task.contact, "success_rule": task.success, "mazes": len(combs),
            "successes": int(r["successes"][0]), "steps_to_target": steps_summary(r["steps"][0]),
            "per_maze_steps": [int(v) for v in r["steps"][0]], "first_branch": branch_counts(r["first_branch"][0])}


def branch_counts(first) -> dict:
    """{"1".."4" (more if the comb has more), "none", "out_the_end": mazes} from
    first_branch codes."""
    names = {0: "none", OUT_THE_END: "out_the_end"}
    counts = dict.fromkeys(["1", "2", "3", "4", "none", "out_the_end"], 0)
    for v in np.asarray(first).tolist():
        key = names.get(v, str(v))
        counts[key] = counts.get(key, 0) + 1
    return counts


def _report(res: dict) -> str:
    s = res["steps_to_target"]
    steps_txt = "none reached the target" if s["best"] is None else \
        f"steps to target: best {s['best']}, average {s['mean']:.1f} ± {s['sd']:.1f} (over the successes)"
    return (f"{res['controller']} ({res['kind']}): success {res['successes']}/{res['mazes']}; {steps_txt}\n"
            + _branches_line(res["first_branch"]))


def _branches_line(b: dict) -> str:
    return ("first branch entered: " + ", ".join(f"{k} {b[k]}" for k in ("1", "2", "3", "4")) +
            f"; none {b['none']}; out the open end {b['out_the_end']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tolman-eval", description=__doc__.split("\n")[0])
    ap.add_argument("--controller", required=True, nargs="+",
                    help="controller file(s) (.npz: esn, ffnn or neat); several: each, then the totals")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--seeds", type=seed_range, help="maze seeds A:B (maze i drawn from seed i)")
    src.add_argument("--mazes", nargs="+", help="comb world files or folders of them")
    ap.add_argument("--steps", type=int, default=None, help=f"T (default: the comb setting's, {STEPS} for thesis)")
    ap.add_argument("--comb", default="thesis", metavar="NAME|FILE.json",
                    help="comb setting (geometry of --seeds' mazes, T, contact and success rules): thesis = legacy, "
                         "gated, or a JSON file (khepera_sim README). Default thesis")
    ap.add_argument("--noise-seed", type=int, default=0)
    ap.add_argument("--profile", default="khepera_ii")
    ap.add_argument("--out", help="folder for result.json")
    args = ap.parse_args(argv)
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
        results = [evaluate_file(c, combs, args.steps, args.noise_seed, args.profile, comb) for c in args.controller]
    except (ModelFileError, WorldError, OutputError) as e:
        print(f"tolman-eval: {e}", file=sys.stderr)
        return 2
    for res in results:
        print(_report(res))
    doc = results[0]
    if len(results) > 1:
        total = {k: sum(r["first_branch"][k] for r in results) for k in results[0]["first_branch"]}
        succ = sorted((r["successes"] for r in results), reverse=True)
        print(f"{len(results)} controllers: successes {succ} (median {float(np.median(succ)):g}); all together "
              + _branches_line(total))
        doc = {"controllers": results, "successes": succ, "first_branch_total": total}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "result.json").write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
