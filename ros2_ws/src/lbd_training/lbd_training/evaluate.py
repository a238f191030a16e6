"""`ros2 run lbd_training evaluate`: a trained model offline on held-out bags (MSE) and in
closed loop in the simulator (the batch engine: many runs at once).

    ros2 run lbd_training evaluate --model esn.npz --bags demo4          # offline MSE
    ros2 run lbd_training evaluate --model esn.npz --closed-loop --runs 11 --steps 1000
    ros2 run lbd_training evaluate --model image_esn.npz --starts experiment1 --seed 0
    ros2 run lbd_training evaluate --model image_esn.npz --starts table45 --seed 0

Find the ball (task 2, §4.5.2; camera models, their inputs read from the file): --starts
experiment1 (--trials starts 15-20 cm from the ball with the ball about 90 degrees to the
left, default 11, 60 s each), table45 (--trials starts 20 cm from the ball per orientation
90 / 180 / 270 degrees, default 3, 120 s each) or a JSON file {"ball": [x, y], "starts":
[[x, y, heading_rad], ...]}; the starts are drawn from --seed exactly as ch4_table44 draws
them, so its experiment 1 and Table 4.5 rerun on any model file.

Closed loop (task 1, wandering, §4.4): the model drives the robot from the world's start
for `steps` control steps, `runs` times with different noise seeds (*thesis silent on the
number; 11 like its repetitions); reported per run: the collision-free time (s until the
first contact, the whole run when none) and the coverage (cells of the 20 x 20 grid over
the world visited, §3.3.4's grid); the same for an untrained controller of the same
architecture (*the same reservoir with a readout drawn U[-1, 1], or the net's initial
weights) as the baseline. Contacts do not end a run (*the robot slides along the wall, so
coverage after a contact still counts).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

from .ball_task import REACH_BEARING_RAD, REACH_GAP_M, reached  # noqa: F401 (the task's names, here too)
from .dataset import INPUT_KINDS, IR_SCALE, OUT_SCALE, DatasetError, load_demonstrations
from lbd_recorder.outputs import OutputError, check_output
from .model_fitting import mse_of

EXIT_BAD_INPUT = 2
# Closed-loop bounds, checked before anything runs: the batch engine pre-draws 112 bytes of
# noise per step for each of 8 robots stepped together (100 000 steps: 90 MB; 1e9 steps
# would be a MemoryError after the model was loaded), and runs x steps is the CPU time
# (100 000 steps x 11 runs: about a minute here).
MAX_STEPS = 100_000  # 10 000 s of simulated time per run
MAX_RUNS = 10_000


class EvaluationError(ValueError):
    pass


def load_predictor(path, inputs: str):
    """(kind, predict(X) -> Y, meta) of a model file; ModelFileError naming the file."""
    from khepera_learning.model_io import ModelFileError, load_ffnn, load_model

    n_in = INPUT_KINDS[inputs]
    kind, _, meta = load_model(path, expect_kind=("esn", "ffnn", "mpl"), expect_inputs=n_in)
    if kind == "esn":
        from khepera_learning.esn import WARMUP_STEPS, ESNModel

        # as the controller node loads it (anticipation.models): a file without warmup_steps starts warm too
        model, meta = ESNModel.load(path, expect_inputs=n_in, missing_warmup=WARMUP_STEPS)
        if model.n_outputs != 2:
            raise ModelFileError(f"{path}: wrong output count: {model.n_outputs}, expected 2 (left, right)")
        return kind, model.run, meta, model
    if kind == "ffnn":
        net, g, meta = load_ffnn(path, expect_inputs=n_in)
        if net.n_outputs != 2:
            raise ModelFileError(f"{path}: wrong output count: {net.n_outputs}, expected 2 (left, right)")
        return kind, (lambda X: net.forward(g, X)), meta, (net, g)
    from khepera_learning import mpl

    model = mpl.MPLModel.load(path)
    return kind, model.predict, meta, model


def offline(path, bags, inputs="ir", robot="khepera") -> dict:
    kind, predict, meta, _ = load_predictor(path, inputs)
    out = {}
    for d in load_demonstrations(bags, inputs, robot):
        Xs = [e.X for e in d.episodes]
        Ys = [e.Y for e in d.episodes]
        out[d.bag] = {"mse": mse_of(predict, Xs, Ys), "samples": d.n_samples}
    return {"model": str(path), "kind": kind, "bags": out}


def batch_controller(kind, model, meta, path):
    """The batch engine's controller family and genome (1, n) for a loaded IR model."""
    from khepera_batch import ESN, FFNN
    from khepera_batch import Reservoir as BatchReservoir

    if (
        not np.isclose(float(np.mean(meta.get("in_scale", IR_SCALE))), IR_SCALE)
        or float(meta.get("out_scale", OUT_SCALE)) != OUT_SCALE
    ):
        raise EvaluationError(f"{path}: closed loop needs in_scale 1/1023 and out_scale 20 (the batch engine's)")
    if kind == "esn":
        if model.out_activation != "tanh" or model.readout_inputs:
            raise EvaluationError(f"{path}: closed loop needs a tanh readout without input terms")
        fam = ESN(BatchReservoir(model.reservoir.w_in, model.reservoir.w))
        return fam, model.w_out.reshape(1, -1)
    if kind == "ffnn":
        net, g = model
        if len(net.hidden) > 1 or net.out_activation != "tanh":
            raise EvaluationError(f"{path}: closed loop needs 0 or 1 hidden layer and tanh outputs")
        return FFNN(hidden=net.hidden[0] if net.hidden else 0), np.asarray(g).reshape(1, -1)
    raise EvaluationError(f"{path}: closed loop runs esn and ffnn models, not {kind}")


def closed_loop(path, world="thesis_maze", runs=11, steps=1000, seed=0, baseline=True) -> dict:
    from khepera_batch import Coverage, run_episodes
    from khepera_common.world import load_world

    kind, _, meta, model = load_predictor(path, "ir")
    fam, genome = batch_controller(kind, model, meta, path)
    genomes = [genome]
    if baseline:
        rng = np.random.default_rng(seed)
        genomes.append(rng.uniform(-1.0, 1.0, genome.shape))
    w = load_world(world)
    res = run_episodes(
        w,
        fam,
        np.concatenate(genomes),
        epochs=runs,
        steps=steps,
        fitness=Coverage((20, 20)),
        seed=seed,
        terminate_on_contact=False,
    )
    st = res.stats
    dt = 0.1
    first = st.first_contact_step.reshape(len(genomes), runs)
    free = np.where(first >= 0, first - 1, steps) * dt
    cover = st.n_explored.reshape(len(genomes), runs)
    contacts = st.n_contacts.reshape(len(genomes), runs)
    out = {"model": str(path), "kind": kind, "world": world, "runs": runs, "steps": steps, "seed": seed}
    for name, i in (("trained", 0), ("untrained", 1))[: len(genomes)]:
        out[name] = {
            "collision_free_s": free[i].tolist(),
            "coverage_cells": cover[i].tolist(),
            "contact_steps": contacts[i].tolist(),
            "contact_steps_mean": float(contacts[i].mean()),
            "collision_free_s_mean": float(free[i].mean()),
            "coverage_cells_mean": float(cover[i].mean()),
        }
    return out


def parse(argv):
    ap = argparse.ArgumentParser(
        prog="evaluate",
        description="Evaluate a trained demonstration model.",
        epilog=__doc__.split("\n\n")[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--model", required=True, help="model file (.npz) written by train")
    ap.add_argument("--bags", nargs="*", default=[], help="held-out bags: offline MSE")
    ap.add_argument("--inputs", default="ir", choices=sorted(INPUT_KINDS))
    ap.add_argument("--robot", default="khepera")
    ap.add_argument("--closed-loop", action="store_true", help="run the model in the simulator (IR models)")
    ap.add_argument("--world", default="thesis_maze", help="bundled world name or world file")
    ap.add_argument("--runs", type=int, default=11, help=f"closed-loop runs (1 to {MAX_RUNS})")
    ap.add_argument("--steps", type=int, default=1000, help=f"control steps per run (0.1 s each; 1 to {MAX_STEPS})")
    ap.add_argument("--seed", type=int, default=0, help="noise seed of --closed-loop; the seed --starts draws from")
    ap.add_argument(
        "--starts",
        metavar="SET",
        help="find the ball from these starts (camera models): experiment1, table45 or a JSON file of starts",
    )
    ap.add_argument(
        "--trials",
        type=int,
        help="--starts experiment1/table45: starts (per orientation) "
        f"(default {START_SETS['experiment1'][0]} / {START_SETS['table45'][0]})",
    )
    limits = f"{START_SETS['experiment1'][1]:g} / {START_SETS['table45'][1]:g}"
    ap.add_argument(
        "--time-limit",
        type=float,
        help=f"--starts: s per start (default {limits}, {START_SETS['experiment1'][1]:g} for a file)",
    )
    ap.add_argument("--json", help="write the results here too")
    ap.add_argument("--overwrite", action="store_true", help="replace the --json file if it exists")
    args = ap.parse_args(argv)
    if not args.bags and not args.closed_loop and not args.starts:
        ap.error("give --bags (offline), --closed-loop and/or --starts")
    if args.trials is not None and not 1 <= args.trials <= MAX_RUNS:
        ap.error(f"--trials must be 1 to {MAX_RUNS}, got {args.trials}")
    if args.time_limit is not None and not (np.isfinite(args.time_limit) and 0 < args.time_limit <= MAX_STEPS / 10):
        ap.error(f"--time-limit must be in (0, {MAX_STEPS // 10}] s, got {args.time_limit}")
    if not 1 <= args.runs <= MAX_RUNS:
        ap.error(f"--runs must be 1 to {MAX_RUNS}, got {args.runs}")
    if not 1 <= args.steps <= MAX_STEPS:
        ap.error(f"--steps must be 1 to {MAX_STEPS} ({MAX_STEPS // 10} s of simulated time), got {args.steps}")
    return args


def check_before_running(args):
    """Every output and the world, before any work (EvaluationError / OutputError)."""
    if args.json:
        check_output(args.json, [args.model, *args.bags], args.overwrite, "--json")
    if args.starts:  # a bad set, file or model, before any work
        start_groups(args.starts, args.trials, args.seed)
        camera_inputs_of(args.model)
    if args.closed_loop:
        from khepera_common.world import WorldError, load_world

        try:
            load_world(args.world)
        except WorldError as exc:
            raise EvaluationError(str(exc)) from None


def evaluate(args) -> dict:
    result = {}
    if args.bags:
        result["offline"] = offline(args.model, args.bags, args.inputs, args.robot)
        for bag, r in result["offline"]["bags"].items():
            print(f"evaluate: {bag}: MSE {r['mse']:.3e} over {r['samples']} samples")
    if args.closed_loop:
        r = closed_loop(args.model, args.world, args.runs, args.steps, args.seed)
        result["closed_loop"] = r
        for name in ("trained", "untrained"):
            print(
                f"evaluate: {name}: collision-free {r[name]['collision_free_s_mean']:.1f} s, "
                f"coverage {r[name]['coverage_cells_mean']:.1f} cells of 400 "
                f"({args.runs} runs of {args.steps} steps in {args.world})"
            )
    if args.starts:
        r = find_ball(args.model, args.starts, args.trials, args.seed, args.time_limit)
        result["find_ball"] = r
        for label, trials in r["groups"].items():
            print(
                f"evaluate: {label}: {reach_summary(trials)} ({r['time_limit_s']:g} s limit, starts {args.starts}, "
                f"seed {args.seed})"
            )
    return result


def main(argv=None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    from khepera_learning.model_io import ModelFileError

    try:
        check_before_running(args)
        result = evaluate(args)
    except (ModelFileError, DatasetError, EvaluationError, OutputError) as exc:
        print(f"evaluate: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.json:
        path = pathlib.Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())


# --- Task 2 closed loop (§4.5.2): find and reach the red ball with the camera -------------
# Success ("reached"): ball_task.reached, the judgement the scripted teacher stops by.


def model_stepper(kind, model):
    """state-in/state-out step (state, u) -> (state', y) for a loaded model; an ESN's
    first step starts its reservoir warm on the first input, as the controller node does."""
    if kind == "esn":

        def esn_step(state, u):
            return model.step(model.start_state(u) if state is None else state, u)

        return None, esn_step
    if kind == "ffnn":
        net, g = model
        return None, (lambda s, u: (s, net.forward(g, np.asarray(u)[None])[0]))
    return None, (lambda s, u: (s, model.predict(np.asarray(u)[None])[0]))


def find_ball_trial(
    path,
    inputs: str,
    start,
    ball_xy,
    time_limit_s: float = 60.0,
    seed: int = 0,
    camera=(80, 60),
    world: str = "arena",
    trace: bool = False,
) -> dict:
    """One trial: the model drives from `start` with the ball at `ball_xy`; reached =
    ball_task.reached (gap and bearing) within the time limit. trace: also the poses
    (x, y, theta) and wheel commands of every step (for plots)."""
    import dataclasses

    from khepera_common.model import CameraModel
    from khepera_sim.camera import render_camera
    from khepera_sim.simulator import Simulator
    from khepera_common.world import load_world

    from khepera_common.camera_features import CameraPipeline

    kind, _, meta, model = load_predictor(path, inputs)
    w = load_world(world)
    w = dataclasses.replace(w, ball=dataclasses.replace(w.ball, x=float(ball_xy[0]), y=float(ball_xy[1])))
    sim = Simulator(w, poses=[start], seed=seed, speed_limit_units=20)
    cam = CameraModel(width=camera[0], height=camera[1])
    pipe = CameraPipeline()
    state, step = model_stepper(kind, model)
    steps = int(round(time_limit_s / sim.control_period_s))
    poses, cmds = [], []

    def result(ok, t):
        return {"reached": ok, "time_s": t} | ({"poses": poses, "commands": cmds} if trace else {})

    for k in range(steps):
        r = sim.robots[0]
        if trace:
            poses.append([float(v) for v in r.pose])
        if reached(r.pose, sim.ball_position, w.ball.radius, sim.model.body_radius_m):
            return result(True, k * sim.control_period_s)
        img = render_camera(r.pose, w.segments, sim.scene_circles(), cam, sim.model)
        f144, x = pipe(img)
        u = f144 if inputs == "image" else np.array([x])
        state, y = step(state, u)
        cmd = np.clip(np.rint(OUT_SCALE * np.asarray(y, dtype=float)), -20, 20)
        if trace:
            cmds.append([float(cmd[0]), float(cmd[1])])
        sim.set_command(0, float(cmd[0]), float(cmd[1]))
        sim.step()
    return result(False, None)


def ball_starts(ball_xy, n: int, seed: int, distance=(0.15, 0.20), bearing_deg: float = 90.0):
    """§4.5.2 experiment 1: starts 15-20 cm from the ball with the ball about `bearing_deg`
    to the robot's left (90: out of view); positions around the ball drawn at random."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        d = rng.uniform(*distance)
        a = rng.uniform(-np.pi, np.pi)
        x, y = ball_xy[0] + d * np.cos(a), ball_xy[1] + d * np.sin(a)
        to_ball = np.arctan2(ball_xy[1] - y, ball_xy[0] - x)
        heading = to_ball - np.deg2rad(bearing_deg) + rng.normal(0, np.deg2rad(5))
        out.append((x, y, heading))
    return out


# Start sets of §4.5.2, drawn as khepera_experiments' ch4_table44 draws them: the ball at
# BALL_XY in the arena; experiment 1 from ball_starts(BALL_XY, n, seed); Table 4.5 per
# orientation j from ball_starts(..., seed + 1000 + j) at T45_DISTANCE.
BALL_XY = (0.52, 0.52)  # m, the arena's centre
T45_BEARINGS = (90.0, 180.0, 270.0)  # the ball on the robot's left, rear, right
T45_DISTANCE = 0.20  # m, "about 20 cm"
T45_SEED_OFFSET = 1000
START_SETS = {"experiment1": (11, 60.0), "table45": (3, 120.0)}  # default starts (per orientation), s per start


def start_groups(name, n=None, seed=0):
    """(ball_xy, {label: [start (x, y, heading)]}, default time limit) of a start set or a
    JSON start file; EvaluationError naming a bad one."""
    if name == "experiment1":
        n = n or START_SETS[name][0]
        return BALL_XY, {"experiment 1": ball_starts(BALL_XY, n, seed)}, START_SETS[name][1]
    if name == "table45":
        n = n or START_SETS[name][0]
        return (
            BALL_XY,
            {
                f"ball {b:g} deg": ball_starts(
                    BALL_XY, n, seed + T45_SEED_OFFSET + j, distance=(T45_DISTANCE, T45_DISTANCE), bearing_deg=b
                )
                for j, b in enumerate(T45_BEARINGS)
            },
            START_SETS[name][1],
        )
    return read_start_file(name) + (START_SETS["experiment1"][1],)


def read_start_file(path):
    """(ball_xy, {"file": starts}) from {"ball": [x, y], "starts": [[x, y, heading_rad], ...]}."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise EvaluationError(f"--starts {path}: not experiment1, table45 or a start file (no such file)")
    try:
        doc = json.loads(p.read_text())
        ball = np.asarray(doc["ball"], dtype=float)
        starts = np.asarray(doc["starts"], dtype=float)
    except (OSError, UnicodeDecodeError, ValueError, TypeError, KeyError) as exc:
        raise EvaluationError(
            f'--starts {path}: not a start file ({{"ball": [x, y], "starts": [[x, y, '
            f"heading_rad], ...]}}): {type(exc).__name__} {exc}"
        ) from None
    if (
        ball.shape != (2,)
        or starts.ndim != 2
        or starts.shape[1:] != (3,)
        or not len(starts)
        or not (np.isfinite(ball).all() and np.isfinite(starts).all())
    ):
        raise EvaluationError(
            f'--starts {path}: needs "ball" [x, y] and at least one start [x, y, heading_rad] '
            f"of finite numbers; got ball {ball.shape}, starts {starts.shape}"
        )
    return tuple(ball.tolist()), {"file": [tuple(s) for s in starts.tolist()]}


def camera_inputs_of(path) -> str:
    """The model file's inputs (meta "inputs"), which must be the camera's."""
    from khepera_learning.model_io import load_model

    _, _, meta = load_model(path, expect_kind=("esn", "ffnn", "mpl"))
    inputs = meta.get("inputs", "ir")
    if inputs not in ("image", "ball_x"):
        raise EvaluationError(f"{path}: --starts runs camera models (inputs image or ball_x); this one has {inputs!r}")
    return inputs


def find_ball(path, starts: str, n=None, seed: int = 0, time_limit_s=None) -> dict:
    """find_ball_trial from every start of the set (the model's inputs from its file; trial
    k's simulator noise seed is k, as in ch4_table44)."""
    inputs = camera_inputs_of(path)
    ball, groups, default_limit = start_groups(starts, n, seed)
    limit = float(time_limit_s or default_limit)
    out = {}
    for label, group in groups.items():
        out[label] = [
            dict(find_ball_trial(path, inputs, s, ball, limit, seed=k), start=list(map(float, s)))
            for k, s in enumerate(group)
        ]
    return {
        "model": str(path),
        "inputs": inputs,
        "starts": starts,
        "seed": seed,
        "ball": list(ball),
        "time_limit_s": limit,
        "groups": out,
    }


def reach_summary(trials) -> str:
    t = [r["time_s"] for r in trials if r["reached"]]
    span = f", time to reach {min(t):.1f} s to {max(t):.1f} s" if t else ", never reached"
    return f"reached {len(t)}/{len(trials)} ({100 * len(t) / len(trials):.0f} %){span}"
