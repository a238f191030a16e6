"""ch5_gates: validity gates of a Tolman comb setting, run before any controller is
evolved on it. The comb is meant to need a memory of the branches passed; these
controllers have none, or only a memory that is not a count, and must fail it:

  (1) distance  "take the first opening after D m" (dead-reckoned), over a sweep of D
  (2) clock     "turn into the first opening after step N", over a sweep of N
  (3) reactive  a right-wall follower (khepera_experiments.tolman_rules)
  (4) ff        the feed-forward net (8 -> 2, no hidden layer) evolved by sep-CMA-ES with
                the full budget on the setting (ch5_evolve --method ff --fitness fd), one
                run per seed: as many seeds as a chapter cell has runs (16), since one
                lucky run in sixteen is what a cell's best reports
      ff_fi     the same with F_i (--fitness fi): the chapter has both
and one that counts must pass it:
  (5) count     counts the openings on its right and takes the third

each on --test-combs (100) and --fresh-combs (1000) combs drawn from the setting. For a
sweep the figure is the best value of the sweep on each set (the most a rule of that kind
can get, picked with hindsight). The setting is valid when (1)-(4) stay <= --bound (40 %:
a controller that guesses one of the last three branches gets 33 %, and 40 is that plus
1.5 binomial sd on 100 combs) and (5) reaches --count-bound (99 %).

    ros2 run khepera_experiments ch5_gates --comb gated2
    ros2 run khepera_experiments ch5_gates --comb thesis --ff-seeds 0,1
    ros2 run khepera_experiments ch5_gates --comb gated2 --gates ff --ff-seeds 0:8    # a part

Writes OUT/<setting name>/table.md and gates.json (default OUT results/ch5/gates), and
the feed-forward champions as controller files (ff_seed<S>.npz for F_d, ff_fi_seed<S>.npz
for F_i, for ch5_eval). Exit 0
whether or not the setting passes (the table says); a bad argument: one line, exit 2.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

import numpy as np

from khepera_batch import BatchEngine, WorldSet
from khepera_batch.runner import rollout
from khepera_common.tolman import CombSetting, draw_combs, load_comb_setting
from .outputs import check_out_folder, one_line_errors
from .tolman_rules import Rule, RulePolicy
from .tolman_task import (
    BUDGET_EPOCHS,
    FIRST_BRANCH_KEYS,
    ESNSetting,
    TolmanTask,
    evolve_esn,
    held_after_end,
    outcomes,
)

BOUND_PERCENT = 40.0
RULE_GATES = ("distance", "clock", "reactive", "count")
FF_GATES = {"ff": "fd", "ff_fi": "fi"}  # gate -> the fitness its runs are evolved on
GATES = RULE_GATES + tuple(FF_GATES)
FF_SEEDS = "0:16"  # a chapter cell's 16 runs
COUNT_BOUND_PERCENT = 99.0
ROBOTS_PER_ROLLOUT = 20_000  # trajectories of one rollout kept in memory (~150 MB at T = 320)
CONTROL_PERIOD_S = 0.1


class _Trajectories:
    """A fitness that only asks the loop to keep every pose."""

    record_trajectory = True

    def __call__(self, stats):
        return np.zeros(len(stats.steps_run))


def run_rules(rules, combs, comb: CombSetting, seed: int, noise_source: str = "fast") -> dict:
    """Every rule on every comb once under the setting's T and rules: outcomes() of
    tolman_task with G = len(rules) (successes (R,), success (R, M), first_branch ...)."""
    M = len(combs)
    ws = WorldSet([c.world() for c in combs])
    per = max(1, ROBOTS_PER_ROLLOUT // M)
    parts = []
    for c, lo in enumerate(range(0, len(rules), per)):
        chunk = rules[lo : lo + per]
        eng = BatchEngine(
            ws,
            n_robots=len(chunk) * M,
            world_index=np.tile(np.arange(M), len(chunk)),
            seed=int(np.random.SeedSequence([seed, c]).generate_state(1)[0]),
            noise_source=noise_source,
            terminate_on_contact=comb.contact == "end",
        )
        policy = RulePolicy([r for r in chunk for _ in range(M)], dt_s=CONTROL_PERIOD_S)
        _, st = rollout(eng, policy, comb.steps, _Trajectories())
        traj = held_after_end(st.trajectory, st.steps_run).reshape(len(chunk), M, -1, 3)
        parts.append(outcomes(traj, combs, comb.success))
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def sweeps(comb: CombSetting, distance_step_m: float, clock_step: int) -> dict:
    """The rules of each gate: D from 0 past the last opening's far edge, N over 0..T."""
    g = comb.geometry
    far = g.d_range_m[1] + g.n_branches * (g.branch_width_m + g.dprime_range_m[1])
    return {
        "distance": [Rule("distance", float(d)) for d in np.arange(0.0, far + 1e-9, distance_step_m)],
        "clock": [Rule("clock", float(n)) for n in range(0, comb.steps, clock_step)],
        "reactive": [Rule("reactive")],
        "count": [Rule("count")],
    }


def rule_gates(comb, test, fresh, seed, distance_step_m, clock_step, only=RULE_GATES) -> dict:
    """{gate: {rules, test (R,), fresh (R,), first_branch_fresh (counts of the best rule), wall_s}}."""
    out = {}
    for gate, rules in sweeps(comb, distance_step_m, clock_step).items():
        if gate not in only:
            continue
        t0 = time.perf_counter()
        a = run_rules(rules, test, comb, seed)
        b = run_rules(rules, fresh, comb, seed + 1)
        best = int(np.argmax(b["successes"]))
        steps = b["steps"][best][b["steps"][best] > 0]
        print(
            f"ch5_gates: {gate}: best {a['successes'].max()}/{len(test)} test, {b['successes'].max()}/"
            f"{len(fresh)} fresh; {time.perf_counter() - t0:.0f} s",
            file=sys.stderr,
            flush=True,
        )
        out[gate] = {
            "rules": [r.label() for r in rules],
            "test": a["successes"].tolist(),
            "fresh": b["successes"].tolist(),
            "first_branch_fresh": _branches(b["first_branch"][best]),
            "steps_fresh": [int(steps.min()), float(steps.mean()), int(steps.max())] if len(steps) else None,
            "wall_s": time.perf_counter() - t0,
        }
    return out


def _branches(first) -> dict:
    from .ch5_eval import branch_counts

    return branch_counts(first)


def ff_gate(comb, test, fresh, seeds, budget, k, out_dir, gate="ff") -> dict:
    """The feed-forward baseline of `gate` (FF_GATES: its fitness): one ch5_evolve --method ff
    run per seed on the setting, its champion on the gate's test and fresh combs; champions
    saved as <gate>_seed<S>.npz for ch5_eval."""
    fitness = FF_GATES[gate]
    from .ch5_cli import cell_setting, save_champion
    from .tolman_task import esn_controller, semantic

    runs = []
    for s in seeds:
        t0 = time.perf_counter()
        setting = cell_setting("ff", fitness, k, 100, budget, comb=comb)
        task = TolmanTask(epochs=k, fitness=fitness).with_comb(comb)
        es = ESNSetting(**setting["esn"])
        r = evolve_esn(es, task, s)
        ctrl = esn_controller(es, 0, task)
        on = {
            name: semantic(ctrl, r["champion_x"], combs, s + 7, task)
            for name, combs in (("test", test), ("fresh", fresh))
        }
        save_champion(out_dir / f"{gate}_seed{s}.npz", setting, r, s)
        print(
            f"ch5_gates: ff {fitness} seed {s}: {int(on['test']['successes'][0])}/{len(test)} test, "
            f"{int(on['fresh']['successes'][0])}/{len(fresh)} fresh; {time.perf_counter() - t0:.0f} s",
            file=sys.stderr,
            flush=True,
        )
        runs.append(
            {
                "seed": s,
                "test": int(on["test"]["successes"][0]),
                "fresh": int(on["fresh"]["successes"][0]),
                "first_branch_fresh": _branches(on["fresh"]["first_branch"][0]),
                "own_test_successes": r["test_successes"],
                "wall_s": time.perf_counter() - t0,
            }
        )
    return {
        "runs": runs,
        "test": [r["test"] for r in runs],
        "fresh": [r["fresh"] for r in runs],
        "wall_s": sum(r["wall_s"] for r in runs),
    }


def verdict(gates: dict, n_test: int, n_fresh: int, bound: float, count_bound: float) -> dict:
    """{gate: (best % on test, best % on fresh, passes)} and the setting's validity."""
    rows = {}
    for gate, g in gates.items():
        pt, pf = 100.0 * max(g["test"]) / n_test, 100.0 * max(g["fresh"]) / n_fresh
        ok = min(pt, pf) >= count_bound if gate == "count" else max(pt, pf) <= bound
        rows[gate] = (pt, pf, bool(ok))
    return {"rows": rows, "valid": all(ok for _, _, ok in rows.values()) and set(GATES) <= set(gates)}


GATE_TITLES = {
    "distance": "(1) distance rule, best D of the sweep",
    "clock": "(2) clock, best N of the sweep",
    "reactive": "(3) right-wall follower (reactive)",
    "ff": "(4) feed-forward net, F_d, full budget, best seed",
    "ff_fi": "(4) feed-forward net, F_i, full budget, best seed",
    "count": "(5) counting rule",
}


def table(comb, gates, v, args, command: list, wall_s: list) -> str:
    g = comb.geometry
    lines = [
        f"# Validity gates of the comb setting `{comb.name}`",
        "",
        f"Setting: d ∈ U{list(g.d_range_m)} m, d′ ∈ U{list(g.dprime_range_m)} m, branch width "
        f"{g.branch_width_m} m, branch length {g.branch_length_m} m, T = {comb.steps}, contact rule "
        f"`{comb.contact}`, success rule `{comb.success}`.",
        "",
        f"Each controller on {args.test_combs} test combs and {args.fresh_combs} fresh combs drawn from the "
        f"setting (seeds {args.seed} and {args.seed + 1}). Valid: (1)-(4) ≤ {args.bound:g} %, (5) ≥ "
        f"{args.count_bound:g} %.",
        "",
        f"| gate | best on {args.test_combs} test combs | best on {args.fresh_combs} fresh | rule / seed of the "
        f"best on fresh | first branch on fresh (1, 2, 3, 4, none, out) | passes | wall s |",
        "|---|---|---|---|---|---|---|",
    ]
    for gate in ("distance", "clock", "reactive", "ff", "ff_fi", "count"):
        if gate not in gates:
            continue
        d = gates[gate]
        pt, pf, ok = v["rows"][gate]
        if gate in FF_GATES:
            best = int(np.argmax(d["fresh"]))
            who, fb = f"seed {d['runs'][best]['seed']}", d["runs"][best]["first_branch_fresh"]
        else:
            best = int(np.argmax(d["fresh"]))
            who, fb = d["rules"][best], d["first_branch_fresh"]
        fbt = ", ".join(str(fb[k]) for k in FIRST_BRANCH_KEYS)
        lines.append(
            f"| {GATE_TITLES[gate]} | {max(d['test'])}/{args.test_combs} | {max(d['fresh'])}/"
            f"{args.fresh_combs} | {who} | {fbt} | {'yes' if ok else '**no**'} | {d['wall_s']:.0f} |"
        )
    missing = [g for g in GATES if g not in gates]
    failed = [g for g, (_, _, ok) in v["rows"].items() if not ok]
    verdict_line = (
        f"**No verdict yet**: gates {', '.join(missing)} not run."
        if missing and not failed
        else f"**The setting is {'valid' if v['valid'] else 'not valid'}.**"
    )
    lines += ["", verdict_line, ""]
    for gate in ("distance", "clock"):
        if gate in gates:
            d = gates[gate]
            lines.append(
                f"{gate} sweep, successes on the fresh combs: "
                + ", ".join(f"{r}: {s}" for r, s in zip(d["rules"], d["fresh"]) if s)
                + "."
            )
            lines.append("")
    if "count" in gates and gates["count"]["steps_fresh"]:
        lo, mean, hi = gates["count"]["steps_fresh"]
        lines += [
            f"Counter's steps to x* on the fresh combs (its successes): fastest {lo}, mean {mean:.1f}, slowest "
            f"{hi} of T = {comb.steps}.",
            "",
        ]
    for gate, fitness in FF_GATES.items():
        if gate in gates:
            runs = gates[gate]["runs"]
            lines.append(
                f"feed-forward F_{fitness[1]} runs, {len(runs)} seeds (seed: test, fresh, its own 100 test "
                "mazes): "
                + "; ".join(f"{r['seed']}: {r['test']}, {r['fresh']}, {r['own_test_successes']}" for r in runs)
                + "."
            )
            lines.append("")
    lines += [
        (
            f"Wall time {wall_s[0]:.0f} s"
            if len(wall_s) == 1
            else f"Wall times of the {len(wall_s)} parts (each its own process, run side by side, so the longest is "
            f"the elapsed time): " + ", ".join(f"{w:.0f} s" for w in wall_s)
        )
        + f" on this machine ({os.cpu_count()} cores).",
        "",
        "Command" + ("s" if len(command) > 1 else "") + ":",
        "",
    ]
    lines += [f"    {c}" for c in command] + [""]
    return "\n".join(lines)


def command_line(argv) -> str:
    """The invocation as a ros2 run line, paths under the working folder made relative."""
    cwd = pathlib.Path.cwd()
    words = []
    for a in argv:
        p = pathlib.Path(a)
        if p.is_absolute():
            try:
                a = str(p.relative_to(cwd))
            except ValueError:
                a = p.name
        words.append(a)
    return " ".join(["ros2 run khepera_experiments ch5_gates", *words])


def _seeds(ap, text) -> list:
    """--ff-seeds: none, A:B (seeds A..B-1) or seeds separated by commas."""
    if text.strip().lower() == "none":
        return []
    try:
        if ":" in text:
            a, b = (int(v) for v in text.split(":"))
            values = list(range(a, b)) or [-1]
        else:
            values = [int(v) for v in text.split(",")]
    except ValueError:
        values = [-1]
    if not values or min(values) < 0:
        ap.error(f"--ff-seeds wants seeds >= 0: A:B or separated by commas (or none), got {text!r}")
    return values


@one_line_errors("ch5_gates")
def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(prog="ch5_gates", description=__doc__.split("\n")[0])
    ap.add_argument(
        "--comb",
        default="gated2",
        metavar="NAME|FILE.json",
        help="comb setting (presets thesis = legacy, gated, gated2; or a JSON file). Default gated2",
    )
    ap.add_argument("--out", default="results/ch5/gates", help="folder; the table goes to OUT/<setting name>/")
    ap.add_argument("--seed", type=int, default=0, help="test combs from SEED, fresh combs from SEED + 1")
    ap.add_argument("--test-combs", type=int, default=100)
    ap.add_argument("--fresh-combs", type=int, default=1000)
    ap.add_argument("--distance-step", type=float, default=0.04, help="D sweep step, m")
    ap.add_argument("--clock-step", type=int, default=4, help="N sweep step, control steps")
    ap.add_argument(
        "--ff-seeds",
        default=FF_SEEDS,
        help=f"feed-forward runs' seeds, A:B or commas (none: skip gate 4). Default {FF_SEEDS}",
    )
    ap.add_argument("--ff-budget", type=int, default=BUDGET_EPOCHS, help="epochs per feed-forward run")
    ap.add_argument("--k", type=int, default=16, help="epochs per evaluation of the feed-forward runs")
    ap.add_argument("--bound", type=float, default=BOUND_PERCENT, help="gates 1-4 pass at or below (%%)")
    ap.add_argument("--count-bound", type=float, default=COUNT_BOUND_PERCENT, help="gate 5 passes at or above (%%)")
    ap.add_argument(
        "--gates",
        default=",".join(GATES),
        help="gates to run (default all); run in parts, each part adds its gates to OUT/<setting>/gates.json "
        "when that file holds the same setting, combs and bounds",
    )
    ap.add_argument(
        "--threads",
        type=int,
        default=0,
        help="numba threads (0: numba's default). The rules step the engine from Python, one short "
        "parallel step at a time: on a loaded machine 1 thread is the faster",
    )
    args = ap.parse_args(argv)
    try:
        comb = load_comb_setting(args.comb)
    except ValueError as exc:
        ap.error(str(exc))
    seeds = _seeds(ap, args.ff_seeds)
    only = [g for g in args.gates.split(",") if g]
    if not only or set(only) - set(GATES):
        ap.error(f"--gates wants names from {', '.join(GATES)} separated by commas, got {args.gates!r}")
    if (
        min(args.test_combs, args.fresh_combs, args.clock_step, args.ff_budget, args.k) < 1
        or not (args.distance_step > 0)
        or min(args.seed, args.threads) < 0
    ):
        ap.error(
            "--test-combs, --fresh-combs, --clock-step, --ff-budget, --k must be >= 1, --distance-step > 0 "
            "and --seed, --threads >= 0"
        )
    out = check_out_folder(pathlib.Path(args.out) / comb.name, "--out")
    if args.threads:
        import numba

        numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    t0 = time.perf_counter()
    test = draw_combs(args.test_combs, seed=args.seed, geometry=comb.geometry)
    fresh = draw_combs(args.fresh_combs, seed=args.seed + 1, geometry=comb.geometry)
    gates = rule_gates(comb, test, fresh, args.seed, args.distance_step, args.clock_step, only)
    out.mkdir(parents=True, exist_ok=True)
    for gate in FF_GATES:
        if seeds and gate in only:
            gates[gate] = ff_gate(comb, test, fresh, seeds, args.ff_budget, args.k, out, gate)
    key = {
        "comb": comb.to_dict(),
        "test_combs": args.test_combs,
        "fresh_combs": args.fresh_combs,
        "seed": args.seed,
        "bound": args.bound,
        "count_bound": args.count_bound,
    }
    text = write_results(out, key, gates, command_line(argv), time.perf_counter() - t0, args)
    print(text)
    return 0


def write_results(out: pathlib.Path, key: dict, gates: dict, command: str, wall_s: float, args) -> str:
    """gates.json and table.md; gates already in an existing gates.json of the same setting,
    combs and bounds are kept (a gate run again replaces its entry). Locked: parts of one
    setting may finish together."""
    import fcntl

    fd = os.open(out, os.O_RDONLY)  # the folder itself is the lock: no lock file left behind
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        path, commands, walls = out / "gates.json", [command], [wall_s]
        if path.exists():
            old = json.loads(path.read_text())
            if {k: old.get(k) for k in key} == json.loads(json.dumps(key)):
                gates = {
                    **old["gates"],
                    **gates,
                    **{g: m for g in FF_GATES if (m := _merged_ff(old["gates"].get(g), gates.get(g)))},
                }
                commands = old.get("commands", []) + commands
                walls = old.get("walls_s", []) + walls
        v = verdict(gates, key["test_combs"], key["fresh_combs"], key["bound"], key["count_bound"])
        comb = load_comb_setting_dict(key["comb"])
        text = table(comb, gates, v, args, commands, walls)
        doc = {
            **key,
            "commands": commands,
            "walls_s": walls,
            "valid": v["valid"],
            "verdict": v["rows"],
            "gates": gates,
            "wall_s": sum(walls),
        }
        path.write_text(json.dumps(doc, indent=1, default=float))
        (out / "table.md").write_text(text)
    finally:
        os.close(fd)
    return text


def _merged_ff(old, new):
    """The feed-forward runs of both parts, by seed (a seed run again replaces its run);
    None when one part has none."""
    if old is None or new is None:
        return None
    runs = {r["seed"]: r for r in old["runs"]}
    runs.update({r["seed"]: r for r in new["runs"]})
    runs = [runs[k] for k in sorted(runs)]
    return {
        "runs": runs,
        "test": [r["test"] for r in runs],
        "fresh": [r["fresh"] for r in runs],
        "wall_s": sum(r["wall_s"] for r in runs),
    }


def load_comb_setting_dict(d: dict) -> CombSetting:
    from khepera_common.tolman import comb_setting_from_dict

    return comb_setting_from_dict(d)


if __name__ == "__main__":
    sys.exit(main())
