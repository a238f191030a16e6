"""Chapter 5 experiments, one command each, on the campaign runner (progress, per-run
checkpoints, resume, one seed): every cell is a campaign of independent runs in
OUT/<cell>/, each run's champion saved as a controller file (tolman_models), and a
results folder with table.md (ours beside the thesis') and PNG plots.

  tolman-evolve   one run (ESN, NEAT or the feed-forward control) -> controller file
  tolman-table55  Table 5.5 and 5.6: ESN and NEAT, F_d and F_i, K = 16, 16 runs each
  tolman-kstudy   K in {2, 8, 16, 32} (ESN-100, F_d; Figs 5.8, 5.9, 5.13)
  tolman-nstudy   N in {50, 100, 200} (K = 16, F_d; Figs 5.10, 5.11, 5.14)

--runs, --budget (epochs per run) and --cells make partial campaigns; a partial table
says so. Run again with the same arguments to resume. --comb NAME|FILE.json picks the comb
setting (khepera_common.tolman.CombSetting; default thesis); it is written into the run files
(not for the thesis comb, so that older folders resume) and a folder made on another comb
refuses to resume.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from dataclasses import asdict

import numpy as np

from khepera_learning.backend_cli import add_backend_argument, check_backend_args
from khepera_common.tolman import THESIS_COMB, CombSetting, comb_setting_from_dict, load_comb_setting
from khepera_learning.campaign import Campaign
from .outputs import check_out_file, check_out_folder, one_line_errors
from .tolman_task import (
    BUDGET_EPOCHS,
    FIRST_BRANCH_KEYS,
    ESNSetting,
    NEATSetting,
    TolmanTask,
    esn_controller,
    evolve_esn,
    evolve_neat,
    run_seeds,
)

# Tables 5.5 / 5.6 with their rows re-attached from §5.3.3's text (doc/chapter5.md, "The thesis'
# Tables 5.5 and 5.6"; rows: fitness, method).
THESIS_T55 = {
    ("fd", "neat"): (4.6e-2, 0.97, 98, 78, "57.4 ± 37.2"),
    ("fd", "esn"): (4.5e-2, 0.18, 99, 70, "59.06 ± 31.52"),
    ("fi", "neat"): (1e-2, 0.94, 95, 76, "72.87 ± 14.8"),
    ("fi", "esn"): (9.33e-4, 0.84, 98, 24, "43.75 ± 32.0"),
}
THESIS_T56 = {
    ("fd", "neat"): (44, "59.6 ± 21.26"),
    ("fd", "esn"): (40, "47.7 ± 5.43"),
    ("fi", "neat"): (45, "58.6 ± 14.89"),
    ("fi", "esn"): (40, "46.45 ± 4.86"),
}
THESIS_T55_CELLS = [(m, f) for (f, m) in THESIS_T55]  # --cells names: (method, fitness)
THESIS_K = {
    2: "median success 0, best ~26",
    8: "valid best individuals",
    16: "best median fitness and success",
    32: "worse than 16",
}
THESIS_N = {50: "slower on average; best success equal to 100's", 100: "better fitness", 200: "(not reported)"}


def task_from(d: dict) -> TolmanTask:
    """The task of a run file's setting: its comb setting under "comb" (none: the thesis
    comb, as every run file written before comb settings existed)."""
    rest = {k: v for k, v in d.items() if k not in ("geometry", "comb")}
    task = TolmanTask(**rest)
    return task.with_comb(comb_setting_from_dict(d["comb"], "the run's comb setting")) if "comb" in d else task


def comb_entry(comb: CombSetting) -> dict:
    """The setting's "comb" entry: none for the thesis comb (so that campaign folders made
    before comb settings existed resume and report as they are), else the whole setting."""
    return {} if comb == THESIS_COMB else {"comb": comb.to_dict()}


def run_fn(setting: dict, run_index: int, seed: int) -> dict:
    """One run of a cell (module level, for the campaign runner's processes)."""
    task = task_from(setting["task"])
    if setting["method"] == "neat":
        return evolve_neat(NEATSetting(**setting["neat"]), task, seed)
    return evolve_esn(ESNSetting(**setting["esn"]), task, seed)


def cell_setting(
    method: str,
    fitness: str,
    k: int,
    n: int,
    budget: int,
    popsize: int = 0,
    sigma0: float = 0.5,
    neat_pop: int = 500,
    in_scale: float | None = None,
    comb: CombSetting = THESIS_COMB,
    leak: float = 1.0,
    readout_inputs: bool = False,
) -> dict:
    task = {"epochs": k, "fitness": fitness, **comb_entry(comb)}
    if in_scale is not None:
        task["in_scale"] = float(in_scale)
    if method == "neat":
        return {"method": "neat", "task": task, "neat": asdict(NEATSetting(pop_size=neat_pop, budget_epochs=budget))}
    es = asdict(
        ESNSetting(
            n=n,
            popsize=popsize,
            sigma0=sigma0,
            budget_epochs=budget,
            feedforward=(method == "ff"),
            leak=leak,
            readout_inputs=bool(readout_inputs),
        )
    )
    if es["leak"] == 1.0:
        del es["leak"]  # the thesis' update: settings (and campaign folders) as before leaks existed
    if not es["readout_inputs"]:
        del es["readout_inputs"]  # the thesis' readout on [x, 1]: settings as before the option existed
    return {"method": method, "task": task, "esn": es}


def save_champion(path, setting: dict, result: dict, seed: int):
    """The run's champion as a controller file."""
    from khepera_batch.neat_net import NeatNets
    from .tolman_models import save_esn, save_ffnn0, save_neat

    task = task_from(setting["task"])
    meta = {
        "fitness": setting["task"]["fitness"],
        "epochs_k": setting["task"]["epochs"],
        "run_seed": int(seed),
        "test_successes": int(result["test_successes"]),
        "comb": task.comb.name,
    }
    if setting["method"] == "neat":
        names = (
            "slot_ptr",
            "in_slot",
            "out_slot",
            "eval_ptr",
            "eval_slot",
            "eval_bias",
            "eval_resp",
            "link_ptr",
            "link_src",
            "link_w",
        )
        arrs = [np.asarray(result["champion_neat_" + n]) for n in names]
        arrs = [a.astype(np.int64) if a.dtype.kind in "iu" else a.astype(float) for a in arrs]
        return save_neat(path, NeatNets(*arrs, in_scale=task.in_scale, out_scale=task.out_scale), **meta)
    es = ESNSetting(**setting["esn"])
    ctrl = esn_controller(es, run_seeds(seed)["reservoir"], task)
    if es.feedforward:
        return save_ffnn0(path, ctrl, result["champion_x"], **meta)
    return save_esn(
        path,
        ctrl,
        result["champion_x"],
        run_seeds(seed)["reservoir"],
        density=es.density,
        spectral_radius=es.spectral_radius,
        **meta,
    )


def run_cell(
    out: pathlib.Path, name: str, setting: dict, runs: int, seed: int, backend=None, report_only: bool = False
) -> list:
    """The cell's runs (running the missing ones; with report_only, only the finished ones)."""
    camp = Campaign(out / name, name, setting, runs, run_fn, seed, backend=backend)
    results = [r for r in camp.results() if r is not None] if report_only else camp.run()
    if not report_only:
        save_champions(out / name, setting, results, seed)
    return results


def save_champions(folder: pathlib.Path, setting: dict, results: list, seed: int):
    """Each finished run's champion as folder/controllers/run_XXX.npz (kept if there)."""
    seeds = [int(s.generate_state(1, dtype=np.uint32)[0]) for s in np.random.SeedSequence(seed).spawn(len(results))]
    for i, r in enumerate(results):
        p = folder / "controllers" / f"run_{i:03d}.npz"
        if r is not None and not p.exists():
            save_champion(p, setting, r, seeds[i])


# --- summaries, tables and plots ----------------------------------------------------------
def summarise(results: list) -> dict:
    f = np.array([r["best_fitness"] for r in results], dtype=float)
    s = np.array([r["test_successes"] for r in results], dtype=float)
    steps = np.concatenate([np.asarray(r["test_steps"]).reshape(-1) for r in results])
    best_run = int(np.argmax(s))
    bsteps = np.asarray(results[best_run]["test_steps"]).reshape(-1)
    bsteps = bsteps[bsteps > 0]
    steps = steps[steps > 0]
    return {
        "runs": len(results),
        "best_fitness": float(f.min()),
        "median_fitness": float(np.median(f)),
        "best_success": int(s.max()),
        "median_success": float(np.median(s)),
        "mean_success": float(s.mean()),
        "sd_success": float(s.std()),
        "best_run": best_run,
        "steps_best": int(bsteps.min()) if len(bsteps) else None,
        "steps_mean": float(bsteps.mean()) if len(bsteps) else None,
        "steps_sd": float(bsteps.std()) if len(bsteps) else None,
        "steps_all_mean": float(steps.mean()) if len(steps) else None,
        "wall_s_per_run": float(np.mean([r["wall_s"] for r in results])),
        # over-fitting: the champion's fitness on the K mazes it was picked on vs on 100 fresh ones
        "median_champion_fitness": float(np.median([r["champion_fitness"] for r in results])),
        "median_fresh_fitness": float(np.median([r.get("test_fitness", np.nan) for r in results])),
        "median_validation_success": float(np.median([r["champion_validation_successes"] for r in results])),
    }


def comb_line(comb: CombSetting) -> str:
    g = comb.geometry
    return (
        f"Comb setting `{comb.name}`: d ∈ U{list(g.d_range_m)} m, d′ ∈ U{list(g.dprime_range_m)} m, branch "
        f"width {g.branch_width_m} m, T = {comb.steps}, contact rule `{comb.contact}`, success rule "
        f'`{comb.success}` (khepera_common README, "Comb settings").'
    )


def _label(k):
    return f"{k[1].upper()}/F_{k[0][1]}" if isinstance(k, tuple) else str(k)


def _fmt(v, spec=".3g"):
    return "–" if v is None else format(v, spec)


def curves_png(path, cells: dict, title: str):
    """Best-so-far fitness against epochs: median over runs and the quartiles (Figs 5.8-5.12)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for label, results in cells.items():
        H = [np.asarray(r["history"]) for r in results]
        grid = np.linspace(max(h[0, 0] for h in H), min(h[-1, 0] for h in H), 200)
        Y = np.array([np.interp(grid, h[:, 0], h[:, 1]) for h in H])
        q1, med, q3 = np.percentile(Y, [25, 50, 75], axis=0)
        (line,) = ax.plot(grid, med, label=f"{label} (median of {len(H)})")
        ax.fill_between(grid, q1, q3, color=line.get_color(), alpha=0.2)
    ax.set_yscale("log")
    ax.set_xlabel("epochs")
    ax.set_ylabel("best fitness so far (m, minimised)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def success_png(path, cells: dict, title: str):
    """Semantic success (out of 100 fresh mazes) of each run's champion (Figs 5.13-5.18)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    labels = list(cells)
    data = [[r["test_successes"] for r in cells[k]] for k in labels]
    ax.boxplot(data)
    ax.set_xticks(range(1, len(labels) + 1), labels)
    for i, d in enumerate(data):
        ax.plot(np.full(len(d), i + 1) + np.random.default_rng(i).uniform(-0.08, 0.08, len(d)), d, "k.", alpha=0.6)
    ax.set_ylabel("successes / 100 fresh mazes")
    ax.set_ylim(-3, 103)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def first_branch_png(path, bars: dict, title: str):
    """Where controllers turned first: one stacked bar per label, the share of episodes whose
    first branch was 1, 2, 3 (the target), 4, none within T, or out the open end, with the
    successes written beside it. bars: label -> (first_branch counts by FIRST_BRANCH_KEYS,
    successes, episodes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = ("#a6cee3", "#fdbf6f", "#d62728", "#b2df8a", "#bdbdbd", "#636363")
    names = ("branch 1", "branch 2", "branch 3 (target)", "branch 4", "none", "out the end")
    labels = list(bars)[::-1]  # first label on top
    fig, ax = plt.subplots(figsize=(9.0, 0.45 * len(labels) + 1.9))
    left = np.zeros(len(labels))
    for key, colour, name in zip(FIRST_BRANCH_KEYS, colours, names):
        share = np.array([bars[lab][0][key] / bars[lab][2] for lab in labels])
        ax.barh(labels, share, left=left, color=colour, label=name)
        left += share
    for i, lab in enumerate(labels):
        _, succ, n = bars[lab]
        ax.text(1.01, i, f"{succ}/{n}", va="center", fontsize=8)
    ax.set_xlim(0, 1.12)
    ax.set_xlabel("share of episodes by the first branch entered; successes at the right")
    ax.set_title(title, fontsize=9, pad=26)
    ax.legend(fontsize=7, ncol=6, loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def partial_note(runs, budget, full_runs=16, cells=None):
    notes = []
    if cells:
        got = {k: len(v) for k, v in cells.items()}
        if min(got.values()) < full_runs:
            notes.append(
                "runs per cell " + ", ".join(f"{_label(k)}: {n}" for k, n in got.items()) + f" instead of {full_runs}"
            )
    elif runs < full_runs:
        notes.append(f"{runs} runs per cell instead of {full_runs}")
    if budget < BUDGET_EPOCHS:
        notes.append(f"{budget} epochs per run instead of {BUDGET_EPOCHS}")
    return ("**Partial:** " + "; ".join(notes) + ".\n\n") if notes else ""


def wall_text(elapsed) -> str:
    """The wall time a table reports: a float is this invocation's seconds (a command that
    ran from scratch in one go); a list is the invocations that ran a resumed queue
    (ch5_chapter's invocations.json), summed and counted."""
    if isinstance(elapsed, (int, float)):
        return f"this invocation's wall time {elapsed:.0f} s (the campaign's only when it ran from scratch in one go)"
    if not elapsed:
        return "wall time not recorded"
    total = sum(i["wall_s"] for i in elapsed)
    runs = sum(i["runs_done"] for i in elapsed)
    return (
        f"wall time {total / 3600:.2f} h over the {len(elapsed)} invocation(s) that ran the queue "
        f"({runs} runs; invocations.json)"
    )


def write_table55(out: pathlib.Path, cells: dict, args, elapsed):
    lines = [
        "# Tables 5.5 and 5.6 — ESN (N = 100) vs NEAT on the open Tolman comb, K = 16",
        "",
        partial_note(args.runs, args.budget, cells=cells),
        "Fitness in metres (minimised; NEAT evolved C − F, reported as F). Success: the run's champion "
        "(the best-so-far individual with the most successes on 100 validation mazes) on 100 further fresh "
        "mazes; success = getting within half a branch length of x*. Thesis rows: §5.3.3, re-attached from "
        'its text (doc/chapter5.md of khepera_experiments, "The thesis\' Tables 5.5 and 5.6").',
        "",
        comb_line(getattr(args, "comb_setting", THESIS_COMB)),
        "",
        "| fitness | method | runs | best fitness | median fitness | best success | median success | "
        "average success | thesis: best f | median f | best s | median s | average s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (fit, method), res in cells.items():
        s = summarise(res)
        t = THESIS_T55.get((fit, method), ("–",) * 5)  # the feed-forward control: not in the thesis
        lines.append(
            f"| F_{fit[1]} | {method.upper()} | {s['runs']} | {_fmt(s['best_fitness'])} | "
            f"{_fmt(s['median_fitness'])} | {s['best_success']} | {s['median_success']:.1f} | "
            f"{s['mean_success']:.1f} ± {s['sd_success']:.1f} | {t[0]} | {t[1]} | {t[2]} | {t[3]} | {t[4]} |"
        )
    lines += [
        "",
        "Table 5.6 — steps to reach the target (the best run's champion on its 100 test mazes; "
        "our robot does 1.6 cm a step at the ±20 commands, see the khepera_sim README):",
        "",
        "| fitness | method | best | average | thesis best | thesis average |",
        "|---|---|---|---|---|---|",
    ]
    for (fit, method), res in cells.items():
        s = summarise(res)
        t = THESIS_T56.get((fit, method), ("–", "–"))
        avg = "–" if s["steps_mean"] is None else f"{s['steps_mean']:.1f} ± {s['steps_sd']:.1f}"
        lines.append(f"| F_{fit[1]} | {method.upper()} | {_fmt(s['steps_best'], 'd')} | {avg} | {t[0]} | {t[1]} |")
    total = sum(r["wall_s"] for rs in cells.values() for r in rs)
    lines += [
        "",
        "Time per run (s, mean over the cell's runs, each run on its own worker): "
        + ", ".join(f"{m.upper()}/F_{f[1]} {summarise(r)['wall_s_per_run']:.0f}" for (f, m), r in cells.items())
        + f"; all runs together {total / 60:.1f} worker-minutes; {wall_text(elapsed)}.",
        "",
        "Command: `" + command_text(args) + "`",
        "",
    ]
    (out / "table.md").write_text("\n".join(lines))


def command_text(args) -> str:
    """The invocation as a `ros2 run` line (args.prog: the entry point's name), not the
    machine's install path of the script; without --report-only, which rewrites the tables
    but made none of their runs: the line is the one that computes (or resumes) them."""
    import shlex

    prog = getattr(args, "prog", None)
    if not prog:
        return " ".join(sys.argv)
    argv = [a for a in getattr(args, "argv", sys.argv[1:]) if a != "--report-only"]
    return f"ros2 run khepera_experiments {prog} " + shlex.join(argv)


def _common(ap):
    ap.add_argument("--out", required=True, help="results folder (reused to resume)")
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--budget", type=int, default=BUDGET_EPOCHS, help="epochs per run (thesis 200 000)")
    ap.add_argument("--seed", type=int, default=0)
    add_backend_argument(ap)
    ap.add_argument("--popsize", type=int, default=0, help="sep-CMA-ES lambda (0: 4 + 3 ln n)")
    ap.add_argument("--sigma0", type=float, default=0.5)
    ap.add_argument("--in-scale", type=float, default=None, help="network input per IR unit (default 1/1023)")
    ap.add_argument("--report-only", action="store_true", help="write the tables from the finished runs only")
    add_comb_argument(ap)


def add_comb_argument(ap):
    ap.add_argument(
        "--comb",
        default="thesis",
        metavar="NAME|FILE.json",
        help="comb setting: geometry, T, contact and success rules (presets thesis = legacy, gated, gated2; "
        "or a JSON file, khepera_common README). Default thesis",
    )


def comb_arg(ap, args) -> CombSetting:
    """--comb's setting; a bad one is a usage error naming it."""
    try:
        return load_comb_setting(args.comb)
    except ValueError as exc:
        ap.error(str(exc))


def _checked(ap, args) -> pathlib.Path:
    """The checks every campaign command makes before it computes anything: budgets, the
    backend (a Ray head that does not answer) and the results folder (--report-only: it must
    hold the runs already). Returns the folder, not created yet."""
    if args.runs < 1 or args.budget < 1:
        ap.error(f"--runs and --budget must be >= 1, got {args.runs} and {args.budget}")
    args.comb_setting = comb_arg(ap, args)
    check_backend_args(ap, args)
    return check_out_folder(args.out, must_exist=args.report_only)


def _int_list(ap, flag, text) -> list:
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        values = []
    if not values or min(values) < 1:
        ap.error(f"{flag} wants positive integers separated by commas, got {text!r}")
    return values


def parse_cells(ap, text) -> list:
    """--cells 'esn-fd,neat-fi' -> [("esn", "fd"), ("neat", "fi")]; a bad name is a usage error."""
    cells = [tuple(c.split("-")) for c in text.split(",")]
    bad = [text.split(",")[i] for i, c in enumerate(cells) if c not in THESIS_T55_CELLS]
    if bad:
        ap.error(
            f"--cells: unknown cell(s) {', '.join(map(repr, bad))}; choose from "
            + ", ".join(f"{m}-{f}" for m, f in THESIS_T55_CELLS)
        )
    return cells


@one_line_errors("ch5_table55")
def main_table55(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tolman-table55", description="Tables 5.5 and 5.6")
    _common(ap)
    ap.add_argument("--cells", default="esn-fd,neat-fd,esn-fi,neat-fi")
    ap.add_argument("--k", type=int, default=16)
    ap.add_argument("--neat-pop", type=int, default=500)
    ap.add_argument(
        "--racing",
        action="store_true",
        help="ESN cells: race each generation's K epochs (racing.py; beyond the thesis). The runs get "
        "the same seeds as without it, so a folder of raced cells pairs run by run with the plain one",
    )
    args = ap.parse_args(argv)
    args.prog, args.argv = "ch5_table55", sys.argv[1:] if argv is None else list(argv)
    out = _checked(ap, args)
    t0 = time.time()
    cells = {}
    for method, fit in parse_cells(ap, args.cells):
        cell = f"{method}-{fit}"
        setting = cell_setting(
            method,
            fit,
            args.k,
            100,
            args.budget,
            args.popsize,
            args.sigma0,
            args.neat_pop,
            args.in_scale,
            args.comb_setting,
        )
        if args.racing and method == "esn":
            setting["esn"]["racing"] = True
        res = run_cell(out, cell, setting, args.runs, args.seed, args.backend, args.report_only)
        if res:
            cells[(fit, method)] = res
    out.mkdir(parents=True, exist_ok=True)
    write_table55(out, cells, args, time.time() - t0)
    for fit in ("fd", "fi"):
        sub = {m.upper(): r for (f, m), r in cells.items() if f == fit}
        if sub:
            curves_png(out / f"fitness_F{fit[1]}.png", sub, f"best fitness so far, F_{fit[1]}, K = {args.k}")
            success_png(out / f"success_F{fit[1]}.png", sub, f"semantic success, F_{fit[1]}, K = {args.k}")
    print((out / "table.md").read_text())
    return 0


def _study(argv, prog, values_name, values_default, make, title, thesis_note):
    ap = argparse.ArgumentParser(prog=prog)
    _common(ap)
    ap.add_argument(f"--{values_name}", default=values_default)
    args = ap.parse_args(argv)
    args.prog = {"tolman-kstudy": "ch5_kstudy", "tolman-nstudy": "ch5_nstudy"}.get(prog, prog)
    args.argv = sys.argv[1:] if argv is None else list(argv)
    values = _int_list(ap, f"--{values_name}", getattr(args, values_name))
    out = _checked(ap, args)
    t0 = time.time()
    cells = {}
    for v in values:
        res = run_cell(
            out, f"{values_name[:-1]}{v}", make(v, args), args.runs, args.seed, args.backend, args.report_only
        )
        if res:
            cells[f"{values_name[:-1].upper()}={v}"] = res
    write_study(out, cells, title, thesis_note, args, time.time() - t0)
    print((out / "table.md").read_text())
    return 0


def write_study(out: pathlib.Path, cells: dict, title: str, thesis_note, args, elapsed):
    """table.md (and the plots) of a study: cells {label: results}; thesis_note(label) -> str."""
    lines = [
        f"# {title}",
        "",
        partial_note(args.runs, args.budget, cells=cells),
        "ESN readouts by sep-CMA-ES on F_d; success of each run's champion on 100 fresh test mazes.",
        "",
        comb_line(getattr(args, "comb_setting", THESIS_COMB)),
        "",
        "| setting | runs | best fitness | median fitness | best success | median success | average success | "
        "champion F on its K mazes → on 100 fresh (medians) | s per run | thesis |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, res in cells.items():
        s = summarise(res)
        lines.append(
            f"| {label} | {s['runs']} | {_fmt(s['best_fitness'])} | {_fmt(s['median_fitness'])} | "
            f"{s['best_success']} | {s['median_success']:.1f} | {s['mean_success']:.1f} ± {s['sd_success']:.1f} "
            f"| {s['median_champion_fitness']:.3g} → {s['median_fresh_fitness']:.3g} "
            f"| {s['wall_s_per_run']:.0f} | {thesis_note(label)} |"
        )
    lines += ["", f"{wall_text(elapsed).capitalize()}. Command: `" + command_text(args) + "`", ""]
    out.mkdir(parents=True, exist_ok=True)  # the campaigns made it, unless no run was asked for
    (out / "table.md").write_text("\n".join(lines))
    if cells:
        curves_png(out / "fitness.png", cells, title)
        success_png(out / "success.png", cells, title)


@one_line_errors("ch5_kstudy")
def main_kstudy(argv=None) -> int:
    return _study(
        argv,
        "tolman-kstudy",
        "ks",
        "2,8,16,32",
        lambda k, a: cell_setting(
            "esn", "fd", k, 100, a.budget, a.popsize, a.sigma0, in_scale=a.in_scale, comb=a.comb_setting
        ),
        "K study (ESN-100, F_d) — Figs 5.8, 5.9, 5.13",
        lambda label: THESIS_K.get(int(label.split("=")[1]), ""),
    )


@one_line_errors("ch5_nstudy")
def main_nstudy(argv=None) -> int:
    notes = THESIS_N
    return _study(
        argv,
        "tolman-nstudy",
        "ns",
        "50,100,200",
        lambda n, a: cell_setting(
            "esn", "fd", 16, n, a.budget, a.popsize, a.sigma0, in_scale=a.in_scale, comb=a.comb_setting
        ),
        "N study (K = 16, F_d) — Figs 5.10, 5.11, 5.14",
        lambda label: notes.get(int(label.split("=")[1]), ""),
    )


@one_line_errors("ch5_evolve")
def main_evolve(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tolman-evolve", description="one evolution run -> controller file")
    ap.add_argument(
        "--out",
        required=True,
        help="controller file to write (.npz); its summary goes beside it (the same name ending in .json)",
    )
    ap.add_argument("--force", action="store_true", help="replace --out (and its .json) if they exist")
    ap.add_argument("--method", choices=("esn", "neat", "ff"), default="esn")
    ap.add_argument("--fitness", choices=("fd", "fi"), default="fd")
    ap.add_argument("--k", type=int, default=16)
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--budget", type=int, default=BUDGET_EPOCHS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--popsize", type=int, default=0)
    ap.add_argument("--sigma0", type=float, default=0.5)
    ap.add_argument("--neat-pop", type=int, default=500)
    ap.add_argument("--in-scale", type=float, default=None)
    ap.add_argument(
        "--racing",
        action="store_true",
        help="ESN: race each generation's K epochs (khepera_experiments.racing; beyond the thesis)",
    )
    ap.add_argument(
        "--leak",
        type=float,
        default=1.0,
        help="ESN: leaky-integrator reservoir, x <- (1 - a) x + a tanh(...) (ours; 1 = the thesis')",
    )
    ap.add_argument(
        "--readout-inputs",
        action="store_true",
        help="ESN: readout on [x, u, 1], the IR readings beside the state (ours; the thesis' is [x, 1])",
    )
    add_comb_argument(ap)
    args = ap.parse_args(argv)
    comb = comb_arg(ap, args)
    if not 0 < args.leak <= 1 or (args.leak != 1 and args.method != "esn"):
        ap.error(f"--leak must be in (0, 1] and is for --method esn only, got {args.leak} with {args.method}")
    if args.readout_inputs and args.method != "esn":
        ap.error(f"--readout-inputs is for --method esn only, got {args.method}")
    out = check_out_file(args.out, "--out", overwrite=args.force)
    summary_path = out.with_suffix(".json")
    if summary_path == out:
        ap.error(
            f"--out {out}: the summary is written to NAME.json beside the controller; name the controller "
            "otherwise (e.g. .npz)"
        )
    check_out_file(summary_path, "--out's summary", overwrite=args.force)
    setting = cell_setting(
        args.method,
        args.fitness,
        args.k,
        args.n,
        args.budget,
        args.popsize,
        args.sigma0,
        args.neat_pop,
        args.in_scale,
        comb,
        leak=args.leak,
        readout_inputs=args.readout_inputs,
    )
    if args.racing:
        if args.method == "neat":
            ap.error("--racing applies to the ESN (sep-CMA-ES) runs only")
        setting["esn"]["racing"] = True

    def progress(g, G, f, el):
        if g == G or g % max(1, G // 20) == 0:
            print(f"generation {g}/{G}: best fitness {f:.4g}; {el:.0f} s", file=sys.stderr, flush=True)

    task = task_from(setting["task"])
    if args.method == "neat":
        r = evolve_neat(NEATSetting(**setting["neat"]), task, args.seed, progress)
    else:
        r = evolve_esn(ESNSetting(**setting["esn"]), task, args.seed, progress)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_champion(out, setting, r, args.seed)
    summary = {k: v for k, v in r.items() if not isinstance(v, np.ndarray)}
    summary_path.write_text(json.dumps({"setting": setting, **summary}, indent=1, default=float))
    print(
        f"{args.out}: best fitness {r['best_fitness']:.4g}; champion success {r['test_successes']}/100 on fresh "
        f"mazes; {r['wall_s']:.0f} s"
    )
    return 0
