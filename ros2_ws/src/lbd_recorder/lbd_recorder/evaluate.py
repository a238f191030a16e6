"""`ros2 run lbd_recorder evaluate`: a trained model offline on held-out bags (MSE) and in
closed loop in the simulator (the batch engine: many runs at once).

    ros2 run lbd_recorder evaluate --model esn.npz --bags demo4          # offline MSE
    ros2 run lbd_recorder evaluate --model esn.npz --closed-loop --runs 11 --steps 1000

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
import sys

import numpy as np

from .dataset import INPUT_KINDS, IR_SCALE, OUT_SCALE, DatasetError, load_demonstrations
from .trainer import mse_of

EXIT_BAD_INPUT = 2


class EvaluationError(ValueError):
    pass


def load_predictor(path, inputs: str):
    """(kind, predict(X) -> Y, meta) of a model file; ModelFileError naming the file."""
    from khepera_learning.model_io import ModelFileError, load_ffnn, load_model
    n_in = INPUT_KINDS[inputs]
    kind, _, meta = load_model(path, expect_kind=("esn", "ffnn", "mpl"), expect_inputs=n_in)
    if kind == "esn":
        from khepera_learning.esn import ESNModel
        model, meta = ESNModel.load(path, expect_inputs=n_in)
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
    from khepera_sim.batch import ESN, FFNN
    from khepera_sim.batch import Reservoir as BatchReservoir
    if not np.isclose(float(np.mean(meta.get("in_scale", IR_SCALE))), IR_SCALE) \
            or float(meta.get("out_scale", OUT_SCALE)) != OUT_SCALE:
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
    from khepera_sim.batch import Coverage, run_episodes
    from khepera_sim.world import load_world
    kind, _, meta, model = load_predictor(path, "ir")
    fam, genome = batch_controller(kind, model, meta, path)
    genomes = [genome]
    if baseline:
        rng = np.random.default_rng(seed)
        genomes.append(rng.uniform(-1.0, 1.0, genome.shape))
    w = load_world(world)
    res = run_episodes(w, fam, np.concatenate(genomes), epochs=runs, steps=steps, fitness=Coverage((20, 20)),
                       seed=seed, terminate_on_contact=False)
    st = res.stats
    dt = 0.1
    first = st.first_contact_step.reshape(len(genomes), runs)
    free = np.where(first >= 0, first - 1, steps) * dt
    cover = st.n_explored.reshape(len(genomes), runs)
    out = {"model": str(path), "kind": kind, "world": world, "runs": runs, "steps": steps, "seed": seed}
    for name, i in (("trained", 0), ("untrained", 1))[:len(genomes)]:
        out[name] = {"collision_free_s": free[i].tolist(), "coverage_cells": cover[i].tolist(),
                     "collision_free_s_mean": float(free[i].mean()), "coverage_cells_mean": float(cover[i].mean())}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="evaluate", description="Evaluate a trained demonstration model.")
    ap.add_argument("--model", required=True, help="model file (.npz) written by train")
    ap.add_argument("--bags", nargs="*", default=[], help="held-out bags: offline MSE")
    ap.add_argument("--inputs", default="ir", choices=sorted(INPUT_KINDS))
    ap.add_argument("--robot", default="khepera")
    ap.add_argument("--closed-loop", action="store_true", help="run the model in the simulator (IR models)")
    ap.add_argument("--world", default="thesis_maze")
    ap.add_argument("--runs", type=int, default=11)
    ap.add_argument("--steps", type=int, default=1000, help="control steps per run (0.1 s each)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the results here too")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if not args.bags and not args.closed_loop:
        ap.error("give --bags (offline) and/or --closed-loop")
    if args.runs < 1 or args.steps < 1:
        ap.error("--runs and --steps must be >= 1")
    from khepera_learning.model_io import ModelFileError
    result = {}
    try:
        if args.bags:
            result["offline"] = offline(args.model, args.bags, args.inputs, args.robot)
            for bag, r in result["offline"]["bags"].items():
                print(f"evaluate: {bag}: MSE {r['mse']:.3e} over {r['samples']} samples")
        if args.closed_loop:
            r = closed_loop(args.model, args.world, args.runs, args.steps, args.seed)
            result["closed_loop"] = r
            for name in ("trained", "untrained"):
                print(f"evaluate: {name}: collision-free {r[name]['collision_free_s_mean']:.1f} s, "
                      f"coverage {r[name]['coverage_cells_mean']:.1f} cells of 400 "
                      f"({args.runs} runs of {args.steps} steps in {args.world})")
    except (ModelFileError, DatasetError, EvaluationError) as exc:
        print(f"evaluate: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
