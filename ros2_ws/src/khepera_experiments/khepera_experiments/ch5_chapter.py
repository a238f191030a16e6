"""The whole of chapter 5 from one command: Tables 5.5 and 5.6, the N study and the K study,
each with the feed-forward control, every run of every cell in one queue.

  ros2 run khepera_experiments ch5_chapter --out out/ch5/chapter --comb gated

The separate commands (ch5_table55, ch5_nstudy, ch5_kstudy) run their cells one after the
other, and compute the cell ESN-100 / F_d / K = 16 three times (it is Table 5.5's ESN row,
the N study's N = 100 and the K study's K = 16). Here each distinct cell is one campaign in
OUT/cells/<cell>/, computed once, and the missing runs of all of them go through one
backend queue, Table 5.5's cells first, in rounds (run i of every cell before run i + 1)
and costliest first within a round (khepera_learning.campaign.run_campaigns), so both
cores stay busy to the last runs. A cell's runs get the seeds the separate commands give
them (every cell from --seed), so its numbers are theirs, whatever the worker count.

Feed-forward control (ours; the thesis has none): the ESN's readout on [u, 1] alone (no
reservoir), evolved by the same sep-CMA-ES with the same budget, in F_d and F_i at K = 16;
its F_d row is the baseline of the N and K studies too (it has no N, and one K keeps the
chapter's cost down; say so in the tables).
Outputs: OUT/table55/table.md, OUT/nstudy/table.md, OUT/kstudy/table.md (with plots), and
OUT/schedule.json: each run's time and the workers' busy share over the invocation;
OUT/invocations.json: every invocation that ran the queue (the tables sum their wall times).
"""

from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import sys
import time

import numpy as np

from khepera_learning.campaign import Campaign
from .outputs import one_line_errors
from .tolman_task import FIRST_BRANCH_KEYS
from .ch5_cli import (
    THESIS_K,
    THESIS_N,
    _checked,
    _common,
    cell_setting,
    curves_png,
    first_branch_png,
    run_fn,
    save_champions,
    success_png,
    write_study,
    write_table55,
)

T55 = [("esn", "fd"), ("neat", "fd"), ("esn", "fi"), ("neat", "fi"), ("ff", "fd"), ("ff", "fi")]
N_VALUES, K_VALUES = (50, 100, 200), (2, 8, 16, 32)
BASE_N, BASE_K = 100, 16


def cell_name(method: str, fitness: str, n: int = BASE_N, k: int = BASE_K) -> str:
    """'esn-fd' for Table 5.5's cells; 'esn-fd-n50', 'esn-fd-k2' for the studies' others."""
    name = f"{method}-{fitness}"
    if method == "esn" and n != BASE_N:
        name += f"-n{n}"
    if k != BASE_K:
        name += f"-k{k}"
    return name


def table55_rows(args) -> list:
    """[(method label, fitness, cell name)] of Table 5.5's rows: the thesis' four, the
    feed-forward control's two, and with --leak A the leaky ESN (ours) on F_d."""
    rows = [(m, f, cell_name(m, f)) for m, f in T55]
    if getattr(args, "leak", 1.0) != 1.0:
        rows.append((f"esn-leak{args.leak:g}", "fd", f"esn-fd-leak{args.leak:g}"))
    return rows


def chapter_cells(args) -> dict:
    """{cell name: setting} of every distinct cell of the chapter."""

    def setting(method, fit, n=BASE_N, k=BASE_K, leak=1.0):
        return cell_setting(
            method,
            fit,
            k,
            n,
            args.budget,
            args.popsize,
            args.sigma0,
            args.neat_pop,
            args.in_scale,
            args.comb_setting,
            leak=leak,
        )

    cells = {cell_name(m, f): setting(m, f) for m, f in T55}
    if getattr(args, "leak", 1.0) != 1.0:
        cells[f"esn-fd-leak{args.leak:g}"] = setting("esn", "fd", leak=args.leak)
    cells.update({cell_name("esn", "fd", n=n): setting("esn", "fd", n=n) for n in N_VALUES})
    cells.update({cell_name("esn", "fd", k=k): setting("esn", "fd", k=k) for k in K_VALUES})
    return cells


def expected_cost(setting: dict) -> float:
    """A run's expected time relative to a memory-less controller's, for the queue's order
    only: the batch kernel's physics costs about as much as 1 000 multiply-adds per
    robot-step (doc/batch_engine.md), an ESN-N adds its N (8 + 0.1 N) reservoir terms and N
    tanh. A NEAT run took about half an ESN-100 run's time on the thesis comb
    (results/ch5/table55: 61-66 s against 83-124 s a run)."""
    if setting["method"] == "neat":
        return 2.0
    n = setting["esn"]["n"]
    return 1.0 if setting["esn"].get("feedforward") else 1.0 + n * (8 + 0.1 * n + 10) / 1000


def queue_part(name: str) -> int:
    """The queue's parts: Table 5.5's cells first (0: the chapter's main result, so that a
    chapter stopped part-way has it first), then the N study's other cells (1), then the K
    study's (2). Within a part the queue goes in rounds, run i of every cell before run
    i + 1, costliest first in a round (expected_cost; run_campaigns' part): a chapter
    stopped part-way has a few runs in every cell of its table, the feed-forward control
    included. Only the very end of the queue can leave a worker idle, so ordering by part
    costs at most one run's tail."""
    tail = name.split("-fd")[-1]
    return 1 if "-n" in tail else (2 if "-k" in tail else 0)


def parse(argv):
    ap = argparse.ArgumentParser(
        prog="ch5_chapter",
        description="Chapter 5 in one queue: Tables 5.5/5.6, the N and K studies, with the feed-forward control",
    )
    _common(ap)
    ap.add_argument("--neat-pop", type=int, default=500)
    ap.add_argument(
        "--leak",
        type=float,
        default=1.0,
        help="also a leaky-ESN cell (ESN-100, F_d, K = 16, x <- (1 - a) x + a tanh(...); ours, "
        "beside the thesis' ESN); 1 = none",
    )
    args = ap.parse_args(argv)
    if not 0 < args.leak <= 1:
        ap.error(f"--leak must be in (0, 1], got {args.leak}")
    args.prog, args.argv = "ch5_chapter", sys.argv[1:] if argv is None else list(argv)
    return ap, args, _checked(ap, args)


@one_line_errors("ch5_chapter")
def main(argv=None) -> int:
    ap, args, out = parse(argv)
    t0 = time.time()
    cells = chapter_cells(args)
    camps = {
        name: Campaign(out / "cells" / name, name, s, args.runs, run_fn, args.seed, backend=args.backend)
        for name, s in cells.items()
    }
    names = list(camps)
    if args.report_only:
        results = {name: camps[name].results() for name in names}
    else:
        from khepera_learning.campaign import run_campaigns

        def saved(c, i, result):  # each champion as soon as its run ends: a stopped queue keeps it
            only = [None] * len(camps[names[c]].seeds)
            only[i] = result
            save_champions(out / "cells" / names[c], cells[names[c]], only, args.seed)

        before = finished_runs(camps.values())
        started, completed = time.time(), False
        try:
            sched = run_campaigns(
                [camps[n] for n in names],
                backend=args.backend,
                cost=[expected_cost(cells[n]) for n in names],
                part=[queue_part(n) for n in names],
                on_run=saved,
            )
            completed = True
        finally:  # a stopped invocation's time counts too: the queue resumes in place
            record_invocation(out, started, time.time() - started, finished_runs(camps.values()) - before, completed)
        results = dict(zip(names, sched.results))
        out.mkdir(parents=True, exist_ok=True)
        (out / "schedule.json").write_text(json.dumps(dict(sched.to_dict(), command_wall_s=time.time() - t0), indent=1))
    for name in names:  # and any a stopped invocation left unsaved
        save_champions(out / "cells" / name, cells[name], results[name], args.seed)
    results = {name: [r for r in res if r is not None] for name, res in results.items()}
    write_tables(out, results, args, invocations(out))
    write_first_branch(out, results, args)
    print((out / "table55" / "table.md").read_text())
    print((out / "table55" / "first_branch.md").read_text())
    return 0


def finished_runs(camps) -> int:
    """Runs whose result file is written, over the campaigns."""
    return sum(c.run_paths(i)[0].exists() for c in camps for i in range(c.n_runs))


def invocations(out: pathlib.Path) -> list:
    """OUT/invocations.json: one entry per invocation that ran the queue (started UTC, wall
    seconds, runs it finished, whether it reached the end), so a chapter resumed over days
    reports its whole wall time."""
    path = out / "invocations.json"
    return json.loads(path.read_text()) if path.exists() else []


def record_invocation(out: pathlib.Path, started: float, wall_s: float, runs_done: int, completed: bool):
    stamp = datetime.datetime.fromtimestamp(started, datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S")
    entry = {"started_utc": stamp, "wall_s": round(wall_s, 1), "runs_done": runs_done, "completed": completed}
    out.mkdir(parents=True, exist_ok=True)
    (out / "invocations.json").write_text(json.dumps(invocations(out) + [entry], indent=1))


FRESH_SEEDS = range(1000, 1100)  # combs no run trained, validated or tested on
BEST_SEEDS = range(1000, 2000)


def write_first_branch(out: pathlib.Path, results: dict, args):
    """table55/first_branch.md (+ .json): each Table 5.5 cell's champions on the same 100
    fresh combs, with the branch each entered first, and the best champion of each method
    (most successes on those 100 over its cells: the thesis' ESN, NEAT, the feed-forward
    control, the leaky ESN apart) on 1000 fresh combs: the chapter's semantic test with its
    memory-less baseline beside it."""
    from .ch5_eval import evaluate_file, mazes_from_seeds

    comb = args.comb_setting
    fresh = mazes_from_seeds(FRESH_SEEDS, comb.geometry)
    rows, doc, best = [], {"comb": comb.name, "fresh_seeds": [FRESH_SEEDS.start, FRESH_SEEDS.stop]}, {}
    bars = {}  # first_branch.png: label -> (first-branch counts, successes, episodes)
    for m, f, name in table55_rows(args):
        files = sorted((out / "cells" / name / "controllers").glob("run_*.npz"))
        if not files:
            continue
        evals = [evaluate_file(p, fresh, comb=comb) for p in files]
        doc[name] = evals
        fb = {k: sum(e["first_branch"][k] for e in evals) for k in FIRST_BRANCH_KEYS}
        succ = sorted((e["successes"] for e in evals), reverse=True)
        bars[f"{name}: {len(evals)} champions"] = (fb, sum(succ), sum(e["mazes"] for e in evals))
        rows.append(
            f"| {m.upper()} / F_{f[1]} | {', '.join(map(str, succ))} | {float(np.median(succ)):g} | "
            + " | ".join(str(fb[k]) for k in FIRST_BRANCH_KEYS)
            + " |"
        )
        kind = m  # esn, neat, ff, and the leaky ESN (ours) apart
        top = max(evals, key=lambda e: e["successes"])
        if kind not in best or top["successes"] > best[kind]["successes"]:
            best[kind] = top
    lines = [
        "# Where the chapter's champions turned first (the semantic test's breakdown)",
        "",
        f"Each cell's champions on the same {len(FRESH_SEEDS)} fresh combs (seeds {FRESH_SEEDS.start}–"
        f"{FRESH_SEEDS.stop - 1} of comb setting `{comb.name}`, none a run's training, validation or test "
        "comb). First branch = the first the robot's centre got a body radius into; none = no branch within "
        "T; out the end = it left by the open end first. Success follows the setting's rule "
        f"(`{comb.success}`).",
        "",
        "| cell | successes of the champions (sorted) | median | first branch 1 | 2 | 3 | 4 | none | out the end |",
        "|---|---|---|---|---|---|---|---|---|",
    ] + rows
    for kind, top in best.items():
        wide = evaluate_file(top["controller"], mazes_from_seeds(BEST_SEEDS, comb.geometry), comb=comb)
        doc[f"best_{kind}_1000"] = wide
        rel = pathlib.Path(wide["controller"]).relative_to(out)
        bars[f"best {kind}: {rel.parts[1]} {rel.stem}"] = (wide["first_branch"], wide["successes"], wide["mazes"])
        what = {
            "esn": "The best ESN champion",
            "neat": "The best NEAT champion",
            "ff": "The best feed-forward champion (the memory-less control, ours)",
        }.get(kind, f"The best {kind.upper()} champion (ours)")
        lines += [
            "",
            f"{what} (`{rel}`, {top['successes']}/100 above) on {len(BEST_SEEDS)} fresh "
            f"combs (seeds {BEST_SEEDS.start}–{BEST_SEEDS.stop - 1}): **{wide['successes']}/"
            f"{len(BEST_SEEDS)}**; first branch "
            + ", ".join(f"{k} {wide['first_branch'][k]}" for k in FIRST_BRANCH_KEYS)
            + ".",
        ]
    (out / "table55" / "first_branch.md").write_text("\n".join(lines) + "\n")
    (out / "table55" / "first_branch.json").write_text(json.dumps(doc, indent=1, default=str))
    first_branch_png(
        out / "table55" / "first_branch.png",
        bars,
        f"comb {comb.name}: each cell's champions on the same {len(FRESH_SEEDS)} fresh combs,\n"
        f"the best champion of each method on {len(BEST_SEEDS)}",
    )


def write_tables(out: pathlib.Path, results: dict, args, elapsed: float):
    """The three tables from the cells' finished runs (a cell without any is left out)."""
    done = {k: v for k, v in results.items() if v}
    t55 = {(f, m): done[name] for m, f, name in table55_rows(args) if name in done}
    (out / "table55").mkdir(parents=True, exist_ok=True)
    write_table55(out / "table55", t55, args, elapsed)
    for fit in ("fd", "fi"):
        sub = {m.upper(): r for (f, m), r in t55.items() if f == fit}
        if sub:
            curves_png(out / "table55" / f"fitness_F{fit[1]}.png", sub, f"best fitness so far, F_{fit[1]}, K = 16")
            success_png(out / "table55" / f"success_F{fit[1]}.png", sub, f"semantic success, F_{fit[1]}, K = 16")
    ff = {"FF (no reservoir, K=16)": done["ff-fd"]} if "ff-fd" in done else {}
    for part, label, values, key, notes, title in (
        ("nstudy", "N", N_VALUES, "n", THESIS_N, "N study (K = 16, F_d) — Figs 5.10, 5.11, 5.14"),
        ("kstudy", "K", K_VALUES, "k", THESIS_K, "K study (ESN-100, F_d) — Figs 5.8, 5.9, 5.13"),
    ):
        cells = {
            f"{label}={v}": done[cell_name("esn", "fd", **{key: v})]
            for v in values
            if cell_name("esn", "fd", **{key: v}) in done
        }
        cells.update(ff)
        write_study(out / part, cells, title, lambda lab, notes=notes: _note(lab, notes), args, elapsed)


def _note(label: str, notes: dict) -> str:
    if "=" not in label or label.startswith("FF"):
        return "(ours: the memory-less control)"
    return notes.get(int(label.split("=")[1]), "")
