"""ch5_memory: does the reservoir hold the count the Tolman comb needs? (thesis ch. 5)

    ros2 run khepera_experiments ch5_memory --out out/ch5/memory --comb gated

Chapter 5's claim is that an ESN's reservoir remembers how many openings the robot has
passed. Whether a reservoir can, whatever evolution makes of its readout, is measured here
without evolution: a robot follows the corridor's left wall past every opening (the gates'
corridor follower, never armed: it enters no branch), its IR readings drive a reservoir
as the batch kernel updates it, x <- tanh(W_in u + W x) (u = reading / 1023), and a
linear readout of [x, 1], fitted by ridge regression on training combs, must tell at every
step beside an opening which opening it is (1..4). Accuracy is measured on other combs.
Chance is 25 %; a readout of [u, 1] alone (the feed-forward control) sees four alike
openings; [u, t, 1] adds the step count (a clock); the corridor follower's own edge
counter checks the labels (it should be right nearly always).

Variants beside the thesis' reservoir (N = 100, density 0.1, spectral radius 0.9, inputs
/1023): N, the spectral radius, the input scaling, and a leaky-integrator reservoir
(x <- (1 - a) x + a tanh(...), not in the batch kernel: ours, to show what memory a
slower reservoir has). Each over --reservoirs seeds; ridge chosen on a held-out part of the
training combs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np

from khepera_common.model import CONTROL_PERIOD_S
from khepera_learning.esn import Reservoir
from khepera_batch import BatchEngine, WorldSet
from khepera_common.tolman import draw_combs
from .outputs import check_out_folder, one_line_errors
from .ch5_cli import add_comb_argument, comb_arg, command_text
from .tolman_rules import RulePolicy, Rule

IN_SCALE = 1.0 / 1023.0
RIDGES = (1e-6, 1e-4, 1e-2, 1.0, 1e2)


@dataclass(frozen=True)
class Variant:
    label: str
    n: int = 100
    spectral_radius: float = 0.9
    in_scale: float = IN_SCALE
    leak: float = 1.0  # 1: the kernel's update; < 1: leaky integrator (ours)
    density: float = 0.1


VARIANTS = (
    Variant("thesis: N = 100, ρ 0.9, u/1023"),
    Variant("N = 50", n=50),
    Variant("N = 200", n=200),
    Variant("ρ 0.99", spectral_radius=0.99),
    Variant("inputs ×4", in_scale=4 * IN_SCALE),
    Variant("inputs ×16", in_scale=16 * IN_SCALE),
    Variant("leak 0.5 (ours)", leak=0.5),
    Variant("leak 0.2 (ours)", leak=0.2),
    Variant("leak 0.1 (ours)", leak=0.1),
    Variant("leak 0.05 (ours)", leak=0.05),
    Variant("leak 0.2, ρ 0.99, inputs ×4 (ours)", leak=0.2, spectral_radius=0.99, in_scale=4 * IN_SCALE),
)


def corridor_runs(combs, steps: int, seed: int):
    """The never-armed corridor follower on every comb: proximity (M, T, 8) seen before each
    step, poses (M, T, 3) where it was read, the follower's edge count (M, T)."""
    M = len(combs)
    eng = BatchEngine(
        WorldSet([c.world() for c in combs]), n_robots=M, world_index=np.arange(M), seed=seed, noise_source="exact"
    )
    policy = RulePolicy([Rule("distance", 1e9)] * M, dt_s=CONTROL_PERIOD_S)
    prox, pose, count = np.zeros((M, steps, 8)), np.zeros((M, steps, 3)), np.zeros((M, steps), dtype=int)
    for t in range(steps):
        prox[:, t], pose[:, t] = eng.proximity, eng.pose
        cmd = policy.step(eng.proximity)
        count[:, t] = policy.openings
        eng.step(cmd)
    return prox, pose, count


def opening_labels(combs, pose) -> np.ndarray:
    """(M, T): k (1..n) while the robot's centre is beside the far half of opening k in the
    corridor (where a counting robot turns in: its right sensor has seen the opening's near
    edge by then), else 0."""
    lab = np.zeros(pose.shape[:2], dtype=int)
    for m, c in enumerate(combs):
        x, y = pose[m, :, 0], pose[m, :, 1]
        bw, xs = c.geometry.branch_width_m, c.branch_x()
        # in the corridor, on the first way through (past the last opening the follower leaves
        # by the open end and may circle back outside the comb)
        past = np.flatnonzero(x > xs[-1] + bw)
        first_way = np.arange(len(x)) < (past[0] if len(past) else len(x))
        inside = (y > 0) & (y < c.geometry.corridor_width_m) & first_way
        for k, x0 in enumerate(xs, start=1):
            lab[m, (x >= x0 + 0.5 * bw) & (x <= x0 + bw) & inside] = k
    return lab


def state_step(x, u, res, leak: float = 1.0):
    """One step of the batch kernel's reservoir update for rows of robots:
    x <- (1 - leak) x + leak tanh(W_in u + W x), u the scaled readings (M, 8)."""
    return (1 - leak) * x + leak * np.tanh(u @ res.w_in.T + x @ res.w.T)


def reservoir_states(prox, v: Variant, seed: int) -> np.ndarray:
    """(M, T, N) states x_t after input u_t, from x = 0 (the batch kernel's order)."""
    res = Reservoir.random(v.n, density=v.density, spectral_radius=v.spectral_radius, seed=seed)
    M, T, _ = prox.shape
    x, out = np.zeros((M, v.n)), np.zeros((M, T, v.n))
    for t in range(T):
        x = state_step(x, prox[:, t] * v.in_scale, res, v.leak)
        out[:, t] = x
    return out


def ridge_fit(X, Y, lam):
    """W minimising |X W - Y|^2 + lam |W|^2 (the last column of X, the bias, unpenalised)."""
    reg = lam * np.eye(X.shape[1])
    reg[-1, -1] = 0.0
    return np.linalg.solve(X.T @ X + reg, X.T @ Y)


def decode(feat_train, lab_train, feat_test, lab_test, n_classes: int) -> dict:
    """Ridge readout of one-hot opening labels from features at the labelled steps, ridge
    picked on the last fifth of the training combs; balanced accuracy on the test combs (the
    mean over openings of the share of its steps called right: chance is 1 / n_classes
    whatever the openings' step counts), and the share of steps beside opening 3 called 3
    and of the other openings' steps called 3."""

    def rows(F, L):
        keep = L > 0
        X = np.concatenate([F[keep], np.ones((keep.sum(), 1))], axis=1)
        return X, L[keep]

    M = feat_train.shape[0]
    cut = max(1, M * 4 // 5)
    Xa, la = rows(feat_train[:cut], lab_train[:cut])
    Xv, lv = rows(feat_train[cut:], lab_train[cut:])
    onehot = lambda lab: np.eye(n_classes)[lab - 1]  # noqa: E731
    best = max(RIDGES, key=lambda lam: balanced((Xv @ ridge_fit(Xa, onehot(la), lam)).argmax(1) + 1, lv))
    X, lab = rows(feat_train, lab_train)
    W = ridge_fit(X, onehot(lab), best)
    Xt, lt = rows(feat_test, lab_test)
    pred = (Xt @ W).argmax(1) + 1
    return {
        "accuracy": balanced(pred, lt),
        "third_called_third": float(np.mean(pred[lt == 3] == 3)),
        "other_called_third": float(np.mean(pred[lt != 3] == 3)),
        "ridge": best,
        "test_steps": int(len(lt)),
    }


def balanced(pred, lab) -> float:
    """Mean over the classes present of the share of their rows predicted right."""
    return float(np.mean([np.mean(pred[lab == k] == k) for k in np.unique(lab)]))


def measure(comb, n_train: int, n_test: int, seed: int, reservoirs: int, variants=VARIANTS, log=print) -> dict:
    g = comb.geometry
    combs = draw_combs(n_train + n_test, seed=seed, geometry=g)
    prox, pose, count = corridor_runs(combs, comb.steps, seed + 1)
    lab = opening_labels(combs, pose)
    tr, te = slice(0, n_train), slice(n_train, None)
    beside = lab > 0
    out = {
        "label_check": float(np.mean(count[beside] == lab[beside])),
        "beside_share": float(beside.mean()),
        "per_opening_steps": [int((lab == k).sum()) for k in range(1, 5)],
    }
    t = np.broadcast_to(np.arange(comb.steps, dtype=float)[None, :, None], (len(combs), comb.steps, 1))
    u = prox * IN_SCALE
    out["feed-forward [u]"] = decode(u[tr], lab[tr], u[te], lab[te], g.n_branches)
    ut = np.concatenate([u, t / comb.steps], axis=2)
    out["clock [u, t]"] = decode(ut[tr], lab[tr], ut[te], lab[te], g.n_branches)
    for v in variants:
        runs = []
        for r in range(reservoirs):
            x = reservoir_states(prox, v, seed=1000 + r)
            runs.append(decode(x[tr], lab[tr], x[te], lab[te], g.n_branches))
        out[v.label] = {
            "variant": asdict(v),
            "runs": runs,
            **{
                k: float(np.mean([r[k] for r in runs]))
                for k in ("accuracy", "third_called_third", "other_called_third")
            },
            "accuracy_sd": float(np.std([r["accuracy"] for r in runs])),
        }
        log(f"ch5_memory: {v.label}: accuracy {out[v.label]['accuracy']:.1%}")
    return out


def table(res: dict, comb, args, wall_s: float) -> str:
    g = comb.geometry
    lines = [
        "# Can a reservoir tell the openings apart? (linear readout of the state, no evolution)",
        "",
        f"Comb setting `{comb.name}` (d ∈ U{list(g.d_range_m)} m, d′ ∈ U{list(g.dprime_range_m)} m, T = "
        f"{comb.steps}); {args.train} training and {args.test} test combs; the corridor follower passes every "
        "opening. At each step beside the far half of an opening (where a counter turns in) a ridge readout "
        "must say which opening it is (1–4); balanced accuracy (mean over the openings), chance 25 %. "
        f"Reservoir rows: mean over {args.reservoirs} reservoir seeds.",
        "",
        f"Label check (the follower's own edge counter agrees with the geometry): {res['label_check']:.1%} of "
        f"the {sum(res['per_opening_steps'])} steps beside an opening (per opening "
        f"{', '.join(map(str, res['per_opening_steps']))}).",
        "",
        "| readout of | accuracy (4 openings) | opening 3 called 3 | others called 3 |",
        "|---|---|---|---|",
    ]
    for key, r in res.items():
        if isinstance(r, dict) and "accuracy" in r:
            sd = f" ± {r['accuracy_sd']:.1%}" if "accuracy_sd" in r else ""
            lines.append(
                f"| {key} | {r['accuracy']:.1%}{sd} | {r['third_called_third']:.1%} | "
                f"{r['other_called_third']:.1%} |"
            )
    lines += ["", f"Wall time {wall_s:.0f} s. Command: `{command_text(args)}`", ""]
    return "\n".join(lines)


@one_line_errors("ch5_memory")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="ch5_memory", description="does the reservoir hold the comb's count?")
    ap.add_argument("--out", required=True)
    ap.add_argument("--train", type=int, default=300, help="training combs")
    ap.add_argument("--test", type=int, default=200, help="test combs")
    ap.add_argument("--reservoirs", type=int, default=5, help="reservoir seeds per variant")
    ap.add_argument("--seed", type=int, default=0)
    add_comb_argument(ap)
    args = ap.parse_args(argv)
    args.prog, args.argv = "ch5_memory", sys.argv[1:] if argv is None else list(argv)
    if min(args.train, args.test, args.reservoirs) < 1 or args.train < 5:
        ap.error("--train must be >= 5, --test and --reservoirs >= 1")
    comb = comb_arg(ap, args)
    out = check_out_folder(args.out)
    t0 = time.time()
    res = measure(
        comb, args.train, args.test, args.seed, args.reservoirs, log=lambda s: print(s, file=sys.stderr, flush=True)
    )
    out.mkdir(parents=True, exist_ok=True)
    text = table(res, comb, args, time.time() - t0)
    (out / "table.md").write_text(text)
    (out / "memory.json").write_text(json.dumps(res, indent=1))
    print(text)
    return 0
