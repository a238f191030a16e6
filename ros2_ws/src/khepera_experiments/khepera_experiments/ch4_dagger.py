"""`ros2 run khepera_experiments ch4_dagger`: one round of interactive correction (the
thesis' chapter 6 perspective, DAgger-style: the learner drives, the teacher takes over),
in simulation, on both tasks of chapter 4.

Wandering: round 0 is an ESN (Table 4.1) fitted to --demos scripted wandering
demonstrations. Round 1: the learned controller drives (--runs runs of --steps from the
maze's start); the scripted teacher takes over while it would press another key near a
wall, and each override is recorded between episode marks
(lbd_training.scripted_teacher.correction_bag); the trainer then refits on everything
gathered (demonstrations + overrides). Both controllers are run in closed loop (batch
engine, --eval-runs runs of --steps): contact steps, collision-free time, coverage.

Find and reach (--ball-demos > 0): round 0 is the image ESN (Table 4.2) fitted to
--ball-demos find-and-reach demonstrations, each ended at the teacher's first stop
(ch4_table44's set 1 for the same --seed and --ball-demos: the same bags); round 1: each
of round 0's controllers drives from --ball-runs random scenes (ball_correction_bag) with
the find-and-reach teacher taking over whenever its key differs from the controller's
nearest key, the overrides recorded between episode marks; a corrected run ends, like a
demonstration, at the teacher's first stop (at the ball: what follows is not the task, and
before this rule those steps were most of the overrides); every controller is refitted on
demonstrations + its overrides. Both rounds' --ball-reps controllers (the same reservoirs)
run experiment 1 (--ball-trials starts, 60 s each): failures = starts not reached; the
teacher itself runs the same starts (its row in the report). --ball-labels all labels
every step of a corrected run with the teacher's key while the controller drives (DAgger's
labelling) instead of the gated overrides; --ball-starts experiment1 starts the corrected
runs in experiment 1's geometry (ball 90 degrees to the left, out of view) from seeds other
than the evaluated starts' (the states where round 0 fails), instead of random
demonstration scenes. --jobs spreads the corrected
runs and the trials over processes (each is seeded: same numbers for any --jobs).

Every choice is made on the demonstrations (the readout's ridge by blocked cross-validation,
model_fitting.fit_esn); the closed-loop numbers are only reported. Same --seed, same numbers.
Writes report.md / report.json to --out.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from .outputs import OutputError, check_out_folder

CORRECTION_LABELS = ("gated", "all")  # ball_correction_bag: a person's overrides, or DAgger's labels
CORRECTION_STARTS = ("scenes", "experiment1")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    t_start = time.perf_counter()
    command = ("ros2 run khepera_experiments ch4_dagger " + shlex.join(argv)).strip()
    ap = argparse.ArgumentParser(prog="ch4_dagger", description="Interactive correction, one round (wandering).")
    ap.add_argument("--out", default="ch4_dagger")
    ap.add_argument("--demos", type=int, default=3)
    ap.add_argument("--demo-steps", type=int, default=143)
    ap.add_argument("--runs", type=int, default=3, help="corrected runs in round 1")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--eval-runs", type=int, default=11)
    ap.add_argument("--repetitions", type=int, default=11)
    ap.add_argument(
        "--ball-demos",
        type=int,
        default=20,
        help="find-and-reach demonstrations of up to 400 steps, ended at the teacher's first stop "
        "(default %(default)s, as ch4_table44; 0: wandering only)",
    )
    ap.add_argument("--ball-reps", type=int, default=11, help="find-and-reach controllers per round")
    ap.add_argument("--ball-runs", type=int, default=3, help="corrected runs per controller in round 1")
    ap.add_argument("--ball-steps", type=int, default=400, help="steps per corrected run")
    ap.add_argument("--ball-trials", type=int, default=11, help="experiment-1 starts per controller")
    ap.add_argument(
        "--ball-labels",
        default="gated",
        choices=CORRECTION_LABELS,
        help="find-and-reach round 1: gated (default: the teacher takes over where its key differs "
        "from the controller's nearest key) or all (DAgger: the controller drives, the teacher's "
        "key labels every step)",
    )
    ap.add_argument(
        "--ball-starts",
        default="scenes",
        choices=CORRECTION_STARTS,
        help="where the corrected runs start: scenes (default: random demonstration scenes) or "
        "experiment1 (experiment 1's geometry, ball 90 degrees left, from seeds other than the "
        "evaluated starts')",
    )
    ap.add_argument("--jobs", type=int, default=1, help="processes for the find-and-reach runs and trials")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    for name in (
        "demos",
        "demo_steps",
        "runs",
        "steps",
        "eval_runs",
        "repetitions",
        "ball_reps",
        "ball_runs",
        "ball_steps",
        "ball_trials",
        "jobs",
    ):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if args.ball_demos < 0:
        ap.error(f"--ball-demos must be 0 or more, got {args.ball_demos}")
    from lbd_training.dataset import load_demonstrations, sequences
    from lbd_training.evaluate import closed_loop
    from lbd_training.scripted_teacher import correction_bag, demonstration_bag
    from lbd_training.model_fitting import DEFAULTS, repeat, seeds_from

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
    # the readout's ridge chosen per reservoir by blocked CV on the data it is fitted to
    settings = dict(DEFAULTS["ir"]["esn"], washout=0, ridge="auto")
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
            shutil.rmtree(b)
        _, n_over, contacts = correction_bag(m0, b, args.steps, seed=args.seed + 1000 + k)
        log.append({"bag": str(b), "overridden_steps": n_over, "contact_steps": contacts})
        if n_over:
            corrections.append(b)
    m1 = train(demos + corrections, "round1")
    ev = {
        name: closed_loop(m, runs=args.eval_runs, steps=args.steps, seed=args.seed, baseline=False)["trained"]
        for name, m in (("round 0", m0), ("round 1", m1))
    }
    lines = [
        f"# Interactive correction, wandering (one round): {args.demos} demonstrations, "
        f"{args.runs} corrected runs of {args.steps} steps",
        "",
        "| corrected run | overridden steps | contact steps while corrected |",
        "|---|---|---|",
    ]
    lines += [f"| {i + 1} | {c['overridden_steps']} | {c['contact_steps']} |" for i, c in enumerate(log)]
    lines += [
        "",
        f"Closed loop, {args.eval_runs} runs of {args.steps} steps (batch engine):",
        "",
        "| controller | contact steps | collision-free time (s) | coverage (cells of 400) |",
        "|---|---|---|---|",
    ]
    for name, r in ev.items():
        lines.append(
            f"| {name} | {np.mean(r['contact_steps']):.1f} ± {np.std(r['contact_steps']):.1f} | "
            f"{np.mean(r['collision_free_s']):.1f} ± {np.std(r['collision_free_s']):.1f} | "
            f"{np.mean(r['coverage_cells']):.1f} ± {np.std(r['coverage_cells']):.1f} |"
        )
    ball = ball_round(out, args) if args.ball_demos else None
    if ball:
        lines += ball_lines(ball, args)
    lines = [f"Command: `{command}` (wall time {(time.perf_counter() - t_start) / 60:.1f} min)", ""] + lines
    report = "\n".join(lines)
    (out / "report.md").write_text(report + "\n")
    (out / "report.json").write_text(
        json.dumps(
            {
                "command": command,
                "wall_s": time.perf_counter() - t_start,
                "corrections": log,
                "closed_loop": ev,
                "ball": ball,
            },
            indent=1,
        )
    )
    print(report)
    return 0


def ball_round(out, args) -> dict:
    """Find and reach: round 0 fitted to the demonstrations, round 1 refitted on them plus
    each controller's own corrected runs; both, and the teacher, on the same experiment-1
    starts."""
    from lbd_training.dataset import DatasetError, load_demonstrations, sequences
    from lbd_training.evaluate import BALL_XY, ball_starts
    from lbd_training.scripted_teacher import ball_demonstration_bag
    from lbd_training.model_fitting import DEFAULTS, fit, seeds_from

    from .ch4_table44 import pool_map, run_trials

    settings = dict(DEFAULTS["image"]["esn"], washout=0, ridge="auto")  # ch4_table44's ESN row
    demos = []
    for k in range(args.ball_demos):
        b = out / "bags" / f"ball_demo{k + 1}"  # ch4_table44's set1_demo{k + 1} for the same --seed
        if not b.exists():
            ball_demonstration_bag(b, 400, seed=args.seed + k, end_at_stop=True)
        demos.append(b)
    shown = sequences(load_demonstrations(demos, "image"))
    seeds = seeds_from(args.seed, args.ball_reps)
    p0 = [
        str(
            fit("esn", *shown, s, settings).save(
                out / f"ball_round0_{i}.npz", "image", {"train_bags": [str(b) for b in demos]}
            )
        )
        for i, s in enumerate(seeds)
    ]
    # experiment-1 geometry from seed + 2000 + controller: never the evaluated starts (seed's)
    where = (
        [ball_starts(BALL_XY, args.ball_runs, args.seed + 2000 + i) for i in range(len(seeds))]
        if args.ball_starts == "experiment1"
        else [[None] * args.ball_runs] * len(seeds)
    )
    runs = [
        (
            p0[i],
            str(out / "bags" / f"ball_correction{i + 1}_{k + 1}"),
            args.ball_steps,
            args.seed + 2000 + k,
            args.ball_labels,
            where[i][k],
        )
        for i in range(len(seeds))
        for k in range(args.ball_runs)
    ]
    overrides = pool_map(_correction, runs, args.jobs)
    log = [
        {"controller": n // args.ball_runs, "bag": r[1], "overridden_steps": over, "steps": ran, "ended_at_stop": stop}
        for n, (r, (over, ran, stop)) in enumerate(zip(runs, overrides))
    ]
    # the samples each bag gives the dataset: none for a gated run without overrides or whose
    # only override is the final stop (trailing zeros are dropped); with --ball-labels all,
    # every step, also where the teacher's key is the controller's nearest (a one-unit miss)
    kept = {}  # bag -> its episodes (Xs, Ys), each bag read once
    for c in log:
        try:
            kept[c["bag"]] = sequences(load_demonstrations([c["bag"]], "image"))
        except DatasetError:
            pass
        c["kept_samples"] = sum(len(x) for x in kept[c["bag"]][0]) if c["bag"] in kept else 0
    p1 = []
    for i, s in enumerate(seeds):
        fixes = [c["bag"] for c in log if c["controller"] == i and c["bag"] in kept]
        # the demonstrations' episodes, then each correction's: what loading them together gives
        Xs = shown[0] + [x for b in fixes for x in kept[b][0]]
        Ys = shown[1] + [y for b in fixes for y in kept[b][1]]
        bags = demos + [Path(b) for b in fixes]
        p1.append(
            str(
                fit("esn", Xs, Ys, s, settings).save(
                    out / f"ball_round1_{i}.npz", "image", {"train_bags": [str(b) for b in bags]}
                )
            )
        )
    print("ch4_dagger: find-and-reach controllers fitted and corrected", file=sys.stderr, flush=True)
    starts = ball_starts(BALL_XY, args.ball_trials, args.seed)
    jobs = [(p, "image", st, BALL_XY, 60.0, k) for p in p0 + p1 for k, st in enumerate(starts)]
    res = iter(run_trials(jobs, args.jobs))
    rounds = {name: [[next(res) for _ in starts] for _ in seeds] for name in ("round 0", "round 1")}
    teacher = pool_map(_teacher_trial, [(st, k) for k, st in enumerate(starts)], args.jobs)
    return {"corrections": log, "experiment1": rounds, "teacher": teacher}


def _correction(job) -> tuple:
    """One corrected run (a pool task): its bag written afresh; ball_correction_bag's
    (overridden steps, steps run, ended at the teacher's stop)."""
    model, bag, steps, seed, labels, start = job
    if os.path.exists(bag):
        shutil.rmtree(bag)
    return ball_correction_bag(model, bag, steps, seed=seed, labels=labels, start=start)


def _teacher_trial(job) -> dict:
    """The find-and-reach teacher alone on one experiment-1 start (a pool task)."""
    from khepera_common.world import load_world
    from lbd_training.evaluate import BALL_XY
    from lbd_training.scripted_teacher import place_ball, teacher_trial

    start, seed = job
    r = teacher_trial(place_ball(load_world("arena"), BALL_XY), start, 60.0, seed=seed)
    return {"reached": r["reached"], "time_s": r["time_s"]}


def ball_lines(ball, args) -> list:
    over = [c["overridden_steps"] for c in ball["corrections"]]
    how = (
        "the teacher takes over where its key differs from the controller's nearest key"
        if args.ball_labels == "gated"
        else "DAgger labels: the controller drives, the teacher's key labels every step"
    )
    lines = [
        "",
        f"Find and reach (one round): {args.ball_demos} demonstrations of up to 400 steps; round 1 adds "
        f"{args.ball_runs} corrected runs of up to {args.ball_steps} steps per controller from "
        + ("random demonstration scenes" if args.ball_starts == "scenes" else "experiment-1 starts of other seeds")
        + f" ({how}; {sum(over)} steps where the teacher's key "
        f"differed, {min(over)} to {max(over)} per run); demonstrations and corrected runs end "
        f"at the teacher's first stop ({sum(c.get('ended_at_stop', False) for c in ball['corrections'])} of "
        f"{len(over)} corrected runs did, at the ball; "
        f"{sum(c.get('kept_samples', 0) for c in ball['corrections'])} corrected samples kept, the final stop "
        f"dropped as a demonstration's is); experiment 1, {args.ball_reps} controllers x {args.ball_trials} starts, "
        "60 s each:",
        "",
        "| controller | failures (not reached) | reached per controller | mean time to reach (s) |",
        "|---|---|---|---|",
    ]
    rows = list(ball["experiment1"].items())
    if ball.get("teacher"):
        rows.append(("teacher (the same starts)", [ball["teacher"]]))
    for name, res in rows:
        flat = [r for c in res for r in c]
        ok = [r["time_s"] for r in flat if r["reached"]]
        lines.append(
            f"| {name} | {len(flat) - len(ok)}/{len(flat)} | "
            f"{' '.join(str(sum(r['reached'] for r in c)) for c in res)} | "
            f"{np.mean(ok) if ok else float('nan'):.1f} |"
        )
    return lines


def ball_correction_bag(
    model_path,
    path,
    steps: int,
    seed: int = 0,
    world: str = "arena",
    robot: str = "khepera",
    end_at_stop: bool = True,
    labels: str = "gated",
    start=None,
) -> int:
    """The image controller drives from random_ball_scene(seed), or from `start` with the
    ball at BALL_XY; labels "gated" (a person's correction): the find-and-reach teacher
    (ball_key, on the same camera pipeline) takes over while its key differs from the
    controller's nearest key; each override goes between episode marks, written as
    ball_demonstration_bag writes a demonstration. labels "all" (DAgger's labelling, Ross
    et al. 2011): the controller drives every step and the teacher's key at every step is
    recorded as its label, one episode (the count returned is then of the steps whose
    nearest key the teacher's differs from). end_at_stop: the run ends at the
    teacher's first stop key (recorded), as a demonstration does (ball_demonstration_bag);
    else all `steps` run, and a controller that does not stop at the ball gets the teacher's
    stop, search and approach keys around it for the rest of the run (before this rule,
    most of a run's overrides). Returns (overridden steps, steps run, whether it ended at
    the teacher's stop)."""
    from khepera_common import ros_msgs as rm
    from khepera_common.camera_features import CameraPipeline
    from khepera_common.model import CameraModel
    from khepera_sim.camera import render_camera
    from khepera_sim.simulator import Simulator
    from khepera_common.world import load_world
    from lbd_training.dataset import OUT_SCALE
    from lbd_training.evaluate import BALL_XY, load_predictor, model_stepper
    from lbd_training.scripted_teacher import TEACHER_SCALE_INDEX, ball_key, key_wheels, place_ball, random_ball_scene
    from lbd_training.sim_bag import Overrides, SimBag, step_ns

    if labels not in CORRECTION_LABELS:
        raise ValueError(f"labels must be one of {CORRECTION_LABELS}, got {labels!r}")
    kind, _, _, model = load_predictor(model_path, "image")
    state, step = model_stepper(kind, model)
    if start is None:
        w, start = random_ball_scene(np.random.default_rng(seed), load_world(world))
    else:
        w = place_ball(load_world(world), BALL_XY)
    sim = Simulator(w, poses=[start], seed=seed, speed_limit_units=20)
    cam, pipe = CameraModel(width=80, height=60), CameraPipeline()
    keys = {k: key_wheels(k, TEACHER_SCALE_INDEX) for k in ("up", "left", "right", "stop")}
    dt, n_over, stopped = sim.control_period_s, 0, False
    with SimBag(
        path,
        [
            (f"/{robot}/camera/image_raw", "sensor_msgs/msg/Image"),
            (f"/{robot}/proximity", "khepera_msgs/msg/Proximity"),
            (f"/{robot}/teacher_cmd", "khepera_msgs/msg/WheelSpeeds"),
        ],
        marks=True,
    ) as bag:
        episodes = Overrides(bag)
        for k in range(steps):
            t = k * dt
            ns = step_ns(t)
            r = sim.robots[0]
            img = render_camera(r.pose, w.segments, sim.scene_circles(), cam, sim.model)
            f144, bx = pipe(img)
            state, y = step(state, f144)
            mine = tuple(np.clip(np.rint(OUT_SCALE * np.asarray(y, dtype=float)), -20, 20))
            want = ball_key(bx, r.proximity)
            nearest = min(keys, key=lambda q: (keys[q][0] - mine[0]) ** 2 + (keys[q][1] - mine[1]) ** 2)
            differs = nearest != want
            press = differs if labels == "gated" else True  # "all": one episode, every step labelled
            episodes.step(press, ns)
            cmd = keys[want] if differs and labels == "gated" else mine  # "all": the controller always drives
            bag.write(f"/{robot}/camera/image_raw", ns, rm.image_msg(t, f"{robot}/camera", img))
            bag.write(
                f"/{robot}/proximity",
                ns + 1,
                rm.proximity_msg(t, f"{robot}/base_link", r.proximity, sim.proximity_range_m(0)),
            )
            if press:
                n_over += int(differs)
                bag.write(
                    f"/{robot}/teacher_cmd", ns + 2_000_000, rm.wheel_speeds_msg(t, f"{robot}/base_link", *keys[want])
                )
            if end_at_stop and want == "stop":
                stopped = True
                break
            sim.set_command(0, float(cmd[0]), float(cmd[1]))
            sim.step()
        episodes.finish(step_ns((k + 1) * dt))
    return n_over, k + 1, stopped


if __name__ == "__main__":
    sys.exit(main())
