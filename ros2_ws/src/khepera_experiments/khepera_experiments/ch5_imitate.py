"""ch5_imitate: can an ESN readout count on the comb at all? (beyond the thesis)

    ros2 run khepera_experiments ch5_imitate --out results/ch5/imitation_gated2 --comb gated2

Evolution searches the readout by its fitness alone. Whether a readout *exists* that turns
a reservoir's state into a counting controller is measured here without evolution: the
gates' counter (tolman_rules, Rule("count"): it follows the corridor, counts the openings
on its right and takes the third) drives the robot on training combs; its IR readings
drive a reservoir as the batch kernel updates it (x <- (1 - a) x + a tanh(W_in u + W x),
u = reading / 1023); a linear readout is fitted by ridge regression to the counter's
commands (targets atanh(command / out_scale), clipped, as the ESN's output is
out_scale tanh(W_out z)); then the fitted ESN drives the robot itself, in closed loop, on
fresh combs, scored by the setting's success rule (tolman_task.semantic).

Rows: the counter itself (the teacher), the feed-forward readout [u, 1] fitted the same
way (no memory: it must fail as the gates' feed-forward nets do), the thesis' reservoir
(N = 100, density 0.1, spectral radius 0.9, a = 1) and a leaky one (a = 0.1, chosen from
ch5_memory's table), each with the readout on [x, 1] (the thesis') and on [x, u, 1]
(ours). Each reservoir row over --reservoirs seeds (the first seed's first-branch
breakdown is printed). A row that reaches the counter's level says the representation
is there and evolution did not find it; one that does not says it is missing (or that
imitation's own compounding errors are too large: the teacher is only imitated on its
own paths).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass

import numpy as np

from khepera_common.model import CONTROL_PERIOD_S
from khepera_learning.esn import readout_features
from khepera_batch import ESN, FFNN, BatchEngine, Reservoir, WorldSet
from khepera_common.tolman import draw_combs
from .outputs import check_out_folder, one_line_errors
from .ch5_eval import branch_counts
from .ch5_cli import add_comb_argument, comb_arg, command_text
from .ch5_memory import ridge_fit, state_step
from .tolman_rules import Rule, RulePolicy
from .tolman_task import FIRST_BRANCH_KEYS, IN_SCALE, OUT_SCALE, TolmanTask, semantic

RIDGES = (1e-4, 1e-2, 1.0, 1e2)
TARGET_CLIP = 0.95  # |command| / out_scale fitted at most: atanh(1) is infinite


@dataclass(frozen=True)
class Row:
    label: str
    leak: float | None  # None: the feed-forward readout [u, 1]
    readout_inputs: bool = False


ROWS = (
    Row("feed-forward [u, 1]", None),
    Row("thesis reservoir, readout [x, 1]", 1.0),
    Row("thesis reservoir, readout [x, u, 1] (ours)", 1.0, True),
    Row("leak 0.1, readout [x, 1] (ours)", 0.1),
    Row("leak 0.1, readout [x, u, 1] (ours)", 0.1, True),
)


def counter_runs(combs, steps: int, seed: int, drive=None):
    """The counter on every comb under the setting's T (contacts end an epoch): the readings
    (M, T, 8) seen before each step, the counter's command at each step (M, T, 2), and alive
    (M, T): the step ran. drive(t, readings) -> commands (M, 2), if given, drives the robot
    instead, the counter shadowing it on the same readings (its own state machine, counting
    as it would): DAgger's labels. Without it the counter drives itself."""
    M = len(combs)
    eng = BatchEngine(
        WorldSet([c.world() for c in combs]), n_robots=M, world_index=np.arange(M), seed=seed, terminate_on_contact=True
    )
    counter = RulePolicy([Rule("count")] * M, dt_s=CONTROL_PERIOD_S)
    counter.reset()
    prox, lab, alive = np.zeros((M, steps, 8)), np.zeros((M, steps, 2)), np.zeros((M, steps), dtype=bool)
    for t in range(steps):
        prox[:, t], alive[:, t] = eng.proximity, eng.active
        lab[:, t] = counter.step(prox[:, t])
        eng.step(lab[:, t] if drive is None else drive(t, prox[:, t]))
    return prox, lab, alive


def readout_rows(x, u, readout_inputs: bool) -> np.ndarray:
    """The readout's input rows (M, F): [x, (u), 1], or [u, 1] without a reservoir (x None)."""
    return readout_features(u) if x is None else readout_features(x, u if readout_inputs else None)


def learner_runs(combs, steps: int, seed: int, res, leak: float, readout_inputs: bool, W):
    """DAgger's other half: the fitted readout W drives the robot (the ESN stepped here as
    the batch kernel steps it) and the counter shadows it: features (M, T, F), the
    counter's labels (M, T, 2), alive (M, T)."""
    M = len(combs)
    F = np.zeros((M, steps, W.shape[0]))
    x = None if res is None else np.zeros((M, res.n))

    def drive(t, p):
        nonlocal x
        u = p * IN_SCALE
        if res is not None:
            x = state_step(x, u, res, leak)
        F[:, t] = readout_rows(x, u, readout_inputs)
        return OUT_SCALE * np.tanh(F[:, t] @ W)

    _, lab, alive = counter_runs(combs, steps, seed, drive)
    return F, lab, alive


def features(prox, res: Reservoir | None, leak: float, readout_inputs: bool) -> np.ndarray:
    """(M, T, F): [x, (u), 1] with x after input u_t from x = 0 (the batch kernel's order),
    or [u, 1] without a reservoir: the rows learner_runs builds, for recorded readings."""
    M, T, _ = prox.shape
    u = prox * IN_SCALE
    x = None if res is None else np.zeros((M, res.n))
    out = []
    for t in range(T):
        if res is not None:
            x = state_step(x, u[:, t], res, leak)
        out.append(readout_rows(x, u[:, t], readout_inputs))
    return np.stack(out, axis=1)


def fit_readout(F, cmd, alive) -> tuple:
    """(W (F, 2), its ridge): ridge on the alive steps, the ridge picked by the held-out last
    fifth of the combs (mean squared error of the clipped atanh targets)."""
    Y = np.arctanh(np.clip(cmd / OUT_SCALE, -TARGET_CLIP, TARGET_CLIP))
    cut = max(1, len(F) * 4 // 5)
    a, v = (F[:cut][alive[:cut]], Y[:cut][alive[:cut]]), (F[cut:][alive[cut:]], Y[cut:][alive[cut:]])
    best = min(RIDGES, key=lambda lam: float(np.mean((v[0] @ ridge_fit(*a, lam) - v[1]) ** 2)))
    return ridge_fit(F[alive], Y[alive], best), best


def closed_loop(row: Row, res, W, combs, task, seed: int) -> dict:
    """The fitted controller on `combs` under the task's rules: successes and first branch."""
    if row.leak is None:
        family = FFNN(0, in_scale=IN_SCALE, out_scale=OUT_SCALE)
    else:
        family = ESN(res, in_scale=IN_SCALE, out_scale=OUT_SCALE, leak=row.leak, readout_inputs=row.readout_inputs)
    genome = np.ascontiguousarray(W.T).reshape(1, -1)  # per output: its features' weights, bias last
    assert genome.shape[1] == family.n_weights
    r = semantic(family, genome, combs, seed, task)
    return {"successes": int(r["successes"][0]), "first_branch": branch_counts(r["first_branch"][0])}


def dagger(row: Row, res, prox, cmd, alive, train, steps: int, rounds: int, seed: int):
    """The readout fitted on the counter's own paths, then `rounds` times: run it, label its
    states with the shadowing counter, refit on everything gathered (DAgger). Returns the
    last W, its ridge, and the training steps gathered."""
    leak = 1.0 if row.leak is None else row.leak
    Fs, Ys, As = [features(prox, res, leak, row.readout_inputs)], [cmd], [alive]
    W, lam = fit_readout(Fs[0], cmd, alive)
    for r in range(rounds):
        F, lab, al = learner_runs(train, steps, seed + 10 + r, res, leak, row.readout_inputs, W)
        Fs.append(F), Ys.append(lab), As.append(al)
        W, lam = fit_readout(np.concatenate(Fs), np.concatenate(Ys), np.concatenate(As))
    return W, lam, int(sum(a.sum() for a in As))


def measure(comb, n_train: int, n_test: int, seed: int, reservoirs: int, rounds: int = 0, log=print) -> dict:
    task = TolmanTask().with_comb(comb)
    train = draw_combs(n_train, seed=seed, geometry=comb.geometry)
    test = draw_combs(n_test, seed=seed + 1, geometry=comb.geometry)
    prox, cmd, alive = counter_runs(train, comb.steps, seed)
    from .ch5_gates import run_rules

    teacher = run_rules([Rule("count")], test, comb, seed + 3)
    out = {
        "teacher": {
            "successes": int(teacher["successes"][0]),
            "first_branch": branch_counts(teacher["first_branch"][0]),
        },
        "train_steps": int(alive.sum()),
        "rows": [],
    }
    log(f"ch5_imitate: the counter {out['teacher']['successes']}/{n_test}; {alive.sum()} training steps")
    for row in ROWS:
        seeds = [None] if row.leak is None else list(range(reservoirs))
        runs = []
        for s in seeds:
            res = None if s is None else Reservoir.random(100, density=0.1, spectral_radius=0.9, seed=seed + 100 + s)
            W, lam, gathered = dagger(row, res, prox, cmd, alive, train, comb.steps, rounds, seed)
            r = closed_loop(row, res, W, test, task, seed + 4)
            runs.append(
                dict(r, ridge=lam, reservoir_seed=None if s is None else seed + 100 + s, training_steps=gathered)
            )
            log(f"ch5_imitate: {row.label} (reservoir {s}): {r['successes']}/{n_test}")
        out["rows"].append({"label": row.label, "runs": runs, "successes": [r["successes"] for r in runs]})
    return out


def table(res: dict, comb, args, wall_s: float) -> str:
    g = comb.geometry
    fb = lambda b: ", ".join(str(b[k]) for k in FIRST_BRANCH_KEYS)  # noqa: E731
    lines = [
        "# Can an ESN readout count? The counter imitated, then run in closed loop",
        "",
        f"Comb setting `{comb.name}` (d ∈ U{list(g.d_range_m)} m, d′ ∈ U{list(g.dprime_range_m)} m, T = "
        f"{comb.steps}, contact `{comb.contact}`, success `{comb.success}`). The counter drove {args.train} "
        f"training combs ({res['train_steps']} steps); each readout was fitted by ridge to its commands, then "
        f"{args.rounds} DAgger rounds (the readout drives, the counter shadowing on the same readings labels "
        f"each step, refit on all), and then drove the robot on {args.test} fresh combs. Reservoir rows: "
        f"{args.reservoirs} reservoir seeds.",
        "",
        "| controller | successes (each reservoir) | first branch, first reservoir (1, 2, 3, 4, none, out) |",
        "|---|---|---|",
        f"| the counter (teacher) | {res['teacher']['successes']}/{args.test} | {fb(res['teacher']['first_branch'])} |",
    ]
    for row in res["rows"]:
        lines.append(
            f"| {row['label']} | {', '.join(str(s) for s in row['successes'])} of {args.test} | "
            f"{fb(row['runs'][0]['first_branch'])} |"
        )
    lines += ["", f"Wall time {wall_s:.0f} s. Command: `{command_text(args)}`", ""]
    return "\n".join(lines)


@one_line_errors("ch5_imitate")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="ch5_imitate", description="can an ESN readout count on the comb?")
    ap.add_argument("--out", required=True)
    ap.add_argument("--train", type=int, default=200, help="training combs (the counter's runs)")
    ap.add_argument("--test", type=int, default=200, help="fresh combs of the closed-loop test")
    ap.add_argument("--reservoirs", type=int, default=3, help="reservoir seeds per reservoir row")
    ap.add_argument(
        "--rounds",
        type=int,
        default=4,
        help="DAgger rounds after the fit on the counter's own paths (0: that fit only)",
    )
    ap.add_argument("--seed", type=int, default=0)
    add_comb_argument(ap)
    args = ap.parse_args(argv)
    comb = comb_arg(ap, args)
    if min(args.train, args.test, args.reservoirs) < 1 or min(args.seed, args.rounds) < 0:
        ap.error("--train, --test and --reservoirs must be >= 1 and --seed, --rounds >= 0")
    if args.train < 5:
        ap.error("--train must be >= 5 (a fifth of the combs picks the ridge)")
    out = check_out_folder(args.out, "--out")
    args.prog, args.argv = "ch5_imitate", sys.argv[1:] if argv is None else list(argv)
    t0 = time.perf_counter()
    res = measure(
        comb,
        args.train,
        args.test,
        args.seed,
        args.reservoirs,
        args.rounds,
        log=lambda m: print(m, file=sys.stderr, flush=True),
    )
    out.mkdir(parents=True, exist_ok=True)
    text = table(res, comb, args, time.perf_counter() - t0)
    (out / "table.md").write_text(text)
    (out / "result.json").write_text(json.dumps({"comb": comb.to_dict(), **res}, indent=1))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
