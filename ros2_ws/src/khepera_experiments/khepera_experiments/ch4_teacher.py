"""`ros2 run khepera_experiments ch4_teacher`: how well the scripted find-and-reach teacher
(lbd_training.scripted_teacher.ball_key) does the task it demonstrates, alone in closed
loop in the simulator, judged as the learned controllers are (ball_task.reached).

Three start sets, each seeded:
- experiment 1 (§4.5.2): --starts starts 15-20 cm from the ball with the ball about 90
  degrees to the left, --time-limit s each;
- Table 4.5 (experiment 2): --t45-reps starts 20 cm from the ball per orientation (90, 180,
  270 degrees: left, rear, right), --t45-time-limit s each;
  both drawn by evaluate.start_groups, as ch4_table44 and `evaluate --starts` draw them
  (for the same --seed the first 11 / 3 are theirs);
- the demonstrations' own scenes (random_ball_scene: ball and robot anywhere in the arena,
  25 cm or more apart; ball_demonstration_bag's seeds --seed .. --seed + --scenes - 1).
Writes table.md (success rate, steps to reach: median and range, the command) and
table.json (every trial) to --out.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys

import numpy as np

from .outputs import OutputError, check_out_folder

TARGET = 0.99  # the teacher's success the demonstrations need


def parse(argv):
    ap = argparse.ArgumentParser(prog="ch4_teacher", description="The scripted find-and-reach teacher's own success.")
    ap.add_argument("--out", default="ch4_teacher", help="results folder (table.md, table.json)")
    ap.add_argument("--starts", type=int, default=100, help="experiment-1 starts")
    ap.add_argument("--time-limit", type=float, default=60.0, help="s per experiment-1 start and scene")
    ap.add_argument("--t45-reps", type=int, default=10, help="Table 4.5 starts per orientation")
    ap.add_argument("--t45-time-limit", type=float, default=120.0, help="s per Table 4.5 start")
    ap.add_argument("--scenes", type=int, default=100, help="random demonstration scenes")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    for name in ("starts", "t45_reps", "scenes"):
        if not 0 <= getattr(args, name) <= 100_000:
            ap.error(f"--{name.replace('_', '-')} must be 0 to 100000, got {getattr(args, name)}")
    for name in ("time_limit", "t45_time_limit"):
        if not 0 < getattr(args, name) <= 10_000:
            ap.error(f"--{name.replace('_', '-')} must be in (0, 10000] s, got {getattr(args, name)}")
    return args


def run_sets(args) -> dict:
    """{set name: [trial dict with its start]} for the three start sets."""
    from khepera_common.world import load_world
    from lbd_training.evaluate import start_groups
    from lbd_training.scripted_teacher import place_ball, random_ball_scene, teacher_trial

    arena = load_world("arena")
    sets = {}

    def run(name, world, start, limit, seed):
        r = teacher_trial(world, start, limit, seed=seed)
        sets.setdefault(name, []).append(
            {**r, "start": [float(v) for v in start], "ball": [world.ball.x, world.ball.y], "seed": seed}
        )

    for name, n, limit in (
        ("experiment1", args.starts, args.time_limit),
        ("table45", args.t45_reps, args.t45_time_limit),
    ):
        if not n:
            continue
        ball, groups, _ = start_groups(name, n, args.seed)
        world = place_ball(arena, ball)
        for label, starts in groups.items():
            for i, s in enumerate(starts):
                run(label if name == "experiment1" else f"Table 4.5, {label}", world, s, limit, i)
        print(f"ch4_teacher: {name} done", file=sys.stderr, flush=True)
    for k in range(args.scenes):
        seed = args.seed + k
        w, start = random_ball_scene(np.random.default_rng(seed), arena)
        run("demonstration scenes", w, start, args.time_limit, seed)
    print("ch4_teacher: scenes done", file=sys.stderr, flush=True)
    return sets


def row(name, trials) -> str:
    ok = [t["steps"] for t in trials if t["reached"]]
    n = len(trials)
    rate = f"{len(ok)}/{n} ({100 * len(ok) / n:.1f} %)" if n else "–"
    steps = f"{np.median(ok):.0f} ({min(ok)}–{max(ok)})" if ok else "–"
    return f"| {name} | {rate} | {steps} |"


def report(sets, args, command) -> str:
    from lbd_training.ball_task import REACH_BEARING_RAD, REACH_GAP_M
    from lbd_training.scripted_teacher import STOP_IR, TEACHER_SCALE_INDEX
    from lbd_recorder.teleop_core import SCALES

    lines = [
        f"Command: `{command}`",
        "",
        "# The scripted find-and-reach teacher alone in closed loop",
        "",
        f"`scripted_teacher.ball_key` at the teleop's x{SCALES[TEACHER_SCALE_INDEX]}, seeing through the "
        f"learner's camera pipeline (80 x 60 frames); reached = the evaluation's criterion (edge within "
        f"{1000 * REACH_GAP_M:g} mm of the ball's, ball within {REACH_BEARING_RAD:g} rad of the heading); "
        f"the teacher stops at a front IR reading of {STOP_IR:g}. Limits: experiment 1 and the demonstration "
        f"scenes {args.time_limit:g} s, Table 4.5 {args.t45_time_limit:g} s; seed {args.seed}. "
        f"Target: {100 * TARGET:g} % of experiment-1 starts and every Table 4.5 orientation.",
        "",
        "| start set | reached | steps to reach: median (min–max), 0.1 s each |",
        "|---|---|---|",
    ]
    lines += [row(name, trials) for name, trials in sets.items()]
    failed = [(name, t["seed"]) for name, trials in sets.items() for t in trials if not t["reached"]]
    lines += ["", "Failed starts (set, seed): " + (", ".join(f"{n} #{s}" for n, s in failed) if failed else "none")]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse(argv)
    try:
        out = check_out_folder(args.out)
    except OutputError as exc:
        print(f"ch4_teacher: {exc}", file=sys.stderr)
        return 2
    sets = run_sets(args)
    command = shlex.join(["ros2", "run", "khepera_experiments", "ch4_teacher", *argv])
    text = report(sets, args, command)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(text + "\n")
    (out / "table.json").write_text(json.dumps({"command": command, "target": TARGET, "sets": sets}, indent=1))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
