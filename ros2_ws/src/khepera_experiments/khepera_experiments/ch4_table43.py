"""`ros2 run khepera_experiments ch4_table43`: thesis §4.4 (task 1, wandering, in-silico).

Four demonstrations of about the same length from the maze's start: the first three are
the training set, the fourth the test set (the thesis: 429 and 137 examples); NN (Table 4.1:
0 hidden, 10 000 back-propagation iterations, rate 1e-2) and ESN (N = 20, density 0.1,
damping 0.9, linear regression) fitted 11 times each. Writes to --out:
  report.md     the command and wall time; Table 4.3 with the thesis' numbers beside
                ours; the closed-loop wandering of the best of each (collision-free time,
                coverage) beside an untrained controller (batch engine); and whether they
                wander without collisions, beside the teacher: contact steps per minute,
                collision-free time and distance driven of the teacher, NN and ESN from
                the same starts and noise seeds (the simulator core, one loop for all three);
  report.json   every number;
  demos/        the demonstration bags (rosbag2 MCAP);
  models/       esn.npz, nn.npz (loadable by `ros2 run anticipation controller`; the
                command, seed and commit that made each in its meta);
  trajectories.png  demonstrated vs reproduced trajectories;
  outputs.png   the teacher's commands and the models' outputs over the test demonstration.
The demonstrations come from lbd_recorder's scripted teacher (`--bags` takes bags a person
recorded instead: the first ones train, the last one tests). The teacher presses the
thesis' keys at --scale 6 by default ((18, 18) forward): the thesis' time step is unknown,
and at ours (0.1 s) its key speeds ((3, 3) = 2.4 cm/s) cover 34 cm in a 143-step
demonstration, too little to leave the start pocket (every demonstration is then "forward"
only and both models fit it exactly). The errors scale with the square of the commands (36x
at scale 6). Each demonstration starts at the world's start with its own noise seed.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shlex
import sys
import time

import numpy as np

from .ch3_models import git_commit
from .outputs import OutputError, check_not_inputs, check_out_folder

THESIS_TABLE_43 = {"NN": ("0.2e-2 ± 1.5e-6", "0.28e-2 ± 5.9e-7"), "ESN": ("0.8e-5 ± 2.8e-8", "1.0e-3 ± 4.4e-8")}
DEMO_STEPS = (143, 143, 143, 137)  # 429 training and 137 test examples, as in §4.4
# What the command writes into --out (besides demos/ when it makes its own demonstrations).
OUTPUT_NAMES = ("report.md", "report.json", "models", "trajectories.png", "outputs.png")
MINUTE_STEPS = 600  # control steps (0.1 s) in a minute


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    t_start = time.perf_counter()
    command = ("ros2 run khepera_experiments ch4_table43 " + shlex.join(argv)).strip()
    ap = argparse.ArgumentParser(prog="ch4_table43", description="Thesis Table 4.3 and the wandering task (§4.4).")
    ap.add_argument("--out", default="ch4_table43", help="output folder")
    ap.add_argument("--bags", nargs="*", help="demonstration bags (the last one is the test set)")
    ap.add_argument("--repetitions", type=int, default=11)
    ap.add_argument("--iterations", type=int, default=10_000, help="NN back-propagation passes (Table 4.1)")
    ap.add_argument("--runs", type=int, default=11, help="closed-loop runs per controller")
    ap.add_argument("--steps", type=int, default=1000, help="closed-loop steps per run (0.1 s each)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--scale",
        type=int,
        default=6,
        choices=range(1, 7),
        help="the teacher's speed scale: 1 = the thesis' keys as given, (3, 3) forward; 6 (default) "
        "= the teleop's top speed, (18, 18)",
    )
    args = ap.parse_args(argv)
    from lbd_training.dataset import DatasetError, load_demonstrations, sequences
    from lbd_training.evaluate import closed_loop
    from lbd_training.scripted_teacher import demonstration_bag
    from lbd_training.model_fitting import DEFAULTS, repeat, seeds_from

    if args.bags and len(args.bags) < 2:
        ap.error("--bags needs at least 2 bags (training ones, then the test one)")
    try:
        # Where the results go is checked before anything is made or computed; the given
        # bags are read before the folder is created (a bad bag leaves nothing behind).
        out = check_out_folder(args.out)
        check_not_inputs(out, OUTPUT_NAMES, {"--bags": args.bags})
        if args.bags:
            bags = [pathlib.Path(b) for b in args.bags]
            train, test = load_demonstrations(bags[:-1]), load_demonstrations(bags[-1:])
            out.mkdir(parents=True, exist_ok=True)
        else:
            bags = scripted_demos(out, args.scale, args.seed, demonstration_bag)
            train, test = load_demonstrations(bags[:-1]), load_demonstrations(bags[-1:])
    except (DatasetError, OutputError) as exc:
        print(f"ch4_table43: {exc}", file=sys.stderr)
        return 2
    tr, te = sequences(train), sequences(test)
    seeds = seeds_from(args.seed, args.repetitions)
    results, timing = {}, {}
    (out / "models").mkdir(exist_ok=True)
    for kind in ("nn", "esn"):
        settings = dict(DEFAULTS["ir"][kind])
        if kind == "nn":
            settings["iterations"] = args.iterations
        else:
            # the ridge chosen per reservoir on the training demonstrations (blocked CV)
            settings.update(washout=0, ridge="auto")
        t0 = time.perf_counter()
        runs = repeat(kind, tr, te, seeds, settings)
        timing[kind] = (time.perf_counter() - t0) / len(runs)
        best = min(runs, key=lambda r: r[2])
        path = best[0].save(
            out / "models" / f"{kind}.npz",
            "ir",
            dict(
                command=command,
                command_seed=args.seed,
                commit=git_commit(pathlib.Path(__file__).parent),
                train_bags=[str(b) for b in bags[:-1]],
                test_bags=[str(bags[-1])],
                topics=["/khepera/proximity", train[0].command_topic],
                train_mse=float(best[1]),
                test_mse=float(best[2]),
            ),
        )
        results[kind] = {
            "runs": [{"seed": r[0].seed, "train_mse": r[1], "test_mse": r[2]} for r in runs],
            "model": str(path),
            "best": best[0],
        }
    loops = {
        k: closed_loop(results[k]["model"], runs=args.runs, steps=args.steps, seed=args.seed) for k in ("nn", "esn")
    }
    wander = {"teacher": wander_runs(None, args.runs, args.steps, args.seed, args.scale - 1)}
    wander |= {k: wander_runs(results[k]["model"], args.runs, args.steps, args.seed) for k in ("nn", "esn")}
    n_tr = sum(len(x) for x in tr[0])
    n_te = sum(len(x) for x in te[0])
    lines = [
        f"Command: `{command}` (wall time {(time.perf_counter() - t_start) / 60:.1f} min)",
        "",
        f"# Thesis Table 4.3 (wandering, §4.4): {n_tr} training and {n_te} test examples",
        "",
        f"Demonstrations: {', '.join(str(b) for b in bags)}; {args.repetitions} repetitions; error = "
        "mean squared error of the /20-scaled commands; mean ± variance over repetitions.",
        "",
        "| controller | training average error | test average error | thesis training | thesis test | "
        "fit time per run |",
        "|---|---|---|---|---|---|",
    ]
    for kind, name in (("nn", "NN"), ("esn", "ESN")):
        r = results[kind]["runs"]
        tr_v = np.array([x["train_mse"] for x in r])
        te_v = np.array([x["test_mse"] for x in r])
        lines.append(
            f"| {name} | {tr_v.mean():.2e} ± {tr_v.var():.1e} | {te_v.mean():.2e} ± {te_v.var():.1e} | "
            f"{THESIS_TABLE_43[name][0]} | {THESIS_TABLE_43[name][1]} | {timing[kind]:.2f} s |"
        )
    lines += [
        "",
        f"Closed loop, best controller of each type (lowest test error), {args.runs} runs of "
        f"{args.steps} steps from the maze's start (batch engine):",
        "",
        "| controller | collision-free time (s) | coverage (cells of 400) |",
        "|---|---|---|",
    ]
    for kind, name in (("nn", "NN"), ("esn", "ESN")):
        for who in ("trained", "untrained"):
            c = loops[kind][who]
            lines.append(
                f"| {name} {who} | {np.mean(c['collision_free_s']):.1f} ± {np.std(c['collision_free_s']):.1f} "
                f"| {np.mean(c['coverage_cells']):.1f} ± {np.std(c['coverage_cells']):.1f} |"
            )
    lines += [
        "",
        f"Wandering without collisions? The teacher and the best controllers, {args.runs} runs of "
        f"{args.steps} steps from the maze's start, the same noise seeds (simulator core); a contact step is "
        "one whose commanded move would go into a wall:",
        "",
        "| who | contact steps per minute | runs without contact | collision-free time (s) | distance driven (m) |",
        "|---|---|---|---|---|",
    ]
    for who in ("teacher", "nn", "esn"):
        w = wander[who]
        c = np.array(w["contact_steps"])
        lines.append(
            f"| {who if who == 'teacher' else who.upper()} | "
            f"{MINUTE_STEPS * c.sum() / (args.runs * args.steps):.2f} | {int(np.sum(c == 0))}/{args.runs} | "
            f"{np.mean(w['collision_free_s']):.1f} ± {np.std(w['collision_free_s']):.1f} | "
            f"{np.mean(w['distance_m']):.2f} ± {np.std(w['distance_m']):.2f} |"
        )
    report = "\n".join(lines)
    (out / "report.md").write_text(report + "\n")
    (out / "report.json").write_text(
        json.dumps(
            {k: {"runs": v["runs"], "model": v["model"], "fit_time_s": timing[k]} for k, v in results.items()}
            | {"closed_loop": loops, "wander": wander, "command": command, "wall_s": time.perf_counter() - t_start},
            indent=1,
        )
    )
    plots(out, bags, test, results)
    print(report)
    return 0


def wander_runs(model_path, runs: int, steps: int, seed: int, scale_index: int = 5, world: str = "thesis_maze") -> dict:
    """`runs` runs of `steps` from the world's start (noise seed seed + run) driven by the
    wandering teacher (model_path None: its key at scale_index, the demonstrations') or by a model
    file: contact steps, collision-free time (s until the first contact) and distance."""
    from khepera_sim.simulator import Simulator
    from khepera_common.world import load_world
    from lbd_training.dataset import IR_SCALE, OUT_SCALE
    from lbd_training.evaluate import load_predictor, model_stepper
    from lbd_training.scripted_teacher import key_command, wander_key

    w = load_world(world)
    if model_path is not None:
        kind, _, meta, model = load_predictor(model_path, "ir")
    out = {"contact_steps": [], "collision_free_s": [], "distance_m": []}
    for r in range(runs):
        sim = Simulator(w, seed=seed + r, speed_limit_units=20)
        state, step = model_stepper(kind, model) if model_path is not None else (None, None)
        contacts, first, dist = 0, None, 0.0
        for k in range(steps):
            robot = sim.robots[0]
            raw = np.asarray(robot.proximity, dtype=float)
            if step is None:
                cmd = key_command(wander_key(raw), scale_index)
            else:
                state, y = step(state, raw * IR_SCALE)
                cmd = np.clip(np.rint(OUT_SCALE * np.asarray(y, dtype=float)), -20, 20)
            xy = np.array(robot.pose[:2], dtype=float)
            sim.set_command(0, float(cmd[0]), float(cmd[1]))
            sim.step()
            dist += float(np.hypot(*(np.array(sim.robots[0].pose[:2]) - xy)))
            if sim.robots[0].contact:
                contacts += 1
                first = k if first is None else first
        out["contact_steps"].append(contacts)
        out["collision_free_s"].append((steps if first is None else first) * sim.control_period_s)
        out["distance_m"].append(dist)
    return out


def scripted_demos(out, scale, seed, demonstration_bag) -> list:
    """The scripted teacher's demonstrations in OUT/demos (kept: a second call reuses them)."""
    (out / "demos").mkdir(parents=True, exist_ok=True)
    bags = []
    for k, steps in enumerate(DEMO_STEPS):
        b = out / "demos" / f"demo{k + 1}_scale{scale}"
        if not b.exists():
            demonstration_bag(b, steps, seed=seed + k, scale_index=scale - 1)
        bags.append(b)
    return bags


def plots(out, bags, test, results):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from khepera_common.world import load_world
    from lbd_recorder.bag_reader import poses_from_odometry, read_topic
    from lbd_training.evaluate import batch_controller, load_predictor

    w = load_world("thesis_maze")
    fig, ax = plt.subplots(figsize=(6, 6))
    for q in w.quads:
        ax.fill(q[:, 0], q[:, 1], color="0.6")
    for k, bag in enumerate(bags):
        P = poses_from_odometry(read_topic(bag, "/khepera/ground_truth"))
        ax.plot(
            P[:, 1], P[:, 2], "-", lw=1.5, color="k", alpha=0.35 + 0.15 * k, label="demonstrations" if k == 0 else None
        )
    colours = {"nn": "tab:blue", "esn": "tab:red"}
    for kind in ("nn", "esn"):
        kk, _, meta, model = load_predictor(results[kind]["model"], "ir")
        fam, genome = batch_controller(kk, model, meta, results[kind]["model"])
        traj = _trajectory(w, fam, genome, 600)
        ax.plot(traj[:, 0], traj[:, 1], "-", lw=1.2, color=colours[kind], label=f"{kind.upper()} (60 s)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Demonstrated vs reproduced trajectories (thesis maze)")
    fig.savefig(out / "trajectories.png", dpi=120, bbox_inches="tight")
    plt.close(fig)

    ep = test[0].episodes[0]
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    t = (ep.t_ns - ep.t_ns[0]) * 1e-9
    for j, side in enumerate(("left", "right")):
        axes[j].step(t, 20 * ep.Y[:, j], where="post", color="k", label="teacher")
        for kind in ("nn", "esn"):
            y = results[kind]["best"].predict(ep.X)
            axes[j].plot(t, 20 * y[:, j], color=colours[kind], label=kind.upper())
        axes[j].set_ylabel(f"{side} (units)")
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("time (s), test demonstration")
    fig.savefig(out / "outputs.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


def _trajectory(world, fam, genome, steps):
    """(steps + 1, 2) x, y of one closed-loop run from the world's start (the batch engine's numpy policy)."""
    from khepera_batch import BatchEngine

    eng = BatchEngine(world, n_robots=1, seed=0)
    pol = fam.policy(genome)
    xy = [eng.pose[0, :2].copy()]
    for _ in range(steps):
        eng.step(pol.step(eng.proximity))
        xy.append(eng.pose[0, :2].copy())
    return np.array(xy)


if __name__ == "__main__":
    sys.exit(main())
