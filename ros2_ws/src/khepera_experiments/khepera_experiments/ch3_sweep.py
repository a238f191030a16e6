"""`ros2 run khepera_experiments ch3_sweep`: Tables 3.3 and 3.4's protocol swept over the
size of the wheel loss, without correction, with Algorithm 3.1 as printed (`thesis`) and
with the robust mode beside it (`robust`, anticipation.robust_correction).

For every controller of --from (the Table 3.1 champions, h0-h8) and every case: a
calibration loss of k units (§3.6.1's "-1", here k in --losses) or wear growing to k units
at the end of the evaluation (§3.6.2, Table 3.4's shape: ch3_validation.wear_disturbance),
on the left and on the right wheel; 1000 evaluations x 1000 steps (ch3_validation.
evaluate_controller, the same noise seeds in every case, ending at the first collision).
The undisturbed runs also measure the champions' wheel speeds (how often a wheel is at
+-20), which decide how tight the curve of a k-unit loss is:
R = L (2v - k) / (2k) for wheels at v and v - k, the same whatever a unit is in m/s.

Each case is written to FOLDER/cases/ as it finishes, so a second run with the same
settings only computes what is missing (and another --hidden adds topologies).
Writes table.md, results.json and sweep.png (collisions vs loss).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from khepera_common.profiles import Profile
from khepera_common.tables import md_table

from . import ch3_report as R

LOSSES = (-1.0, -2.0, -3.0, -5.0, -8.0, -10.0)
WEAR = (-1.0, -5.0, -10.0)
MODES = ("none", "thesis", "robust")
WHEELS = ("left", "right")
SPEED_LIMIT = 20.0
CLOSE_POINTS = 3.0  # the robust mode's goal: within this many points of the undisturbed rate


def case_list(losses, wear, wheels, modes):
    """(name, kind, wheel, units, mode) of every case; kind 'none' is the undisturbed robot."""
    out = [(f"none_{m}", "none", "", 0.0, m) for m in modes]
    for kind, sizes in (("calib", losses), ("wear", wear)):
        for k in sizes:
            for w in wheels:
                out += [(f"{kind}{k:g}_{w}_{m}", kind, w, float(k), m) for m in modes]
    return out


def turning_radius_m(v_units, k_units, wheel_base_m):
    """Radius of the arc of wheels at v and v - k speed units: L (2v - k) / (2k), m."""
    return wheel_base_m * (2.0 * v_units - k_units) / (2.0 * k_units)


def wheel_speeds(commands, first_contact, limit=SPEED_LIMIT) -> dict:
    """The commands (T, B, 2) of the steps each run was still going (before its first
    contact): how often each wheel is at +-limit, and the median |speed| per wheel."""
    T = commands.shape[0]
    fc = np.asarray(first_contact)
    ends = np.where(fc > 0, np.minimum(fc, T), T)
    live = np.arange(T)[:, None] < ends[None, :]
    c = commands[live]  # (steps, 2)
    at = np.abs(c) >= limit - 1e-9
    return dict(
        steps=int(len(c)),
        left_at_limit=float(at[:, 0].mean()),
        right_at_limit=float(at[:, 1].mean()),
        either_at_limit=float(at.any(axis=1).mean()),
        median_abs_left=float(np.median(np.abs(c[:, 0]))),
        median_abs_right=float(np.median(np.abs(c[:, 1]))),
        median_fastest=float(np.median(np.abs(c).max(axis=1))),
    )


def run_case(job):
    """One case (a process-pool task): returns (h, name, summary)."""
    from anticipation.predictor import load_anticipation
    from .ch3_validation import calibration_disturbance, evaluate_controller, summarise, wear_disturbance

    h, genome, prof_dict, am_path, (name, kind, wheel, units, mode), runs, steps, seed = job
    prof = Profile(**prof_dict)
    dist = (
        None
        if kind == "none"
        else calibration_disturbance(wheel, units)
        if kind == "calib"
        else wear_disturbance(prof, steps, wheel, units)
    )
    am = load_anticipation(am_path, control_period_s=prof.control_period_s) if mode != "none" else None
    record = name == "none_none"
    r = evaluate_controller(
        h,
        genome,
        prof,
        runs,
        steps,
        seed,
        dist,
        am,
        None if mode == "none" else 1.0,
        record=record,
        mode="thesis" if mode == "none" else mode,
    )
    out = summarise(r) | dict(alpha_final_median=np.median(r["alpha_final"], axis=0).tolist())
    if record:
        out["speeds"] = wheel_speeds(r["command"], r["first_contact"])
    return h, name, out


def _model_file(path: Path):
    """(profile, hidden, genome) of a shipped controller file (ch3_models' format)."""
    from khepera_common.profiles import get_profile
    from khepera_learning.model_io import ModelFileError, load_ffnn
    from .ch3_cli import ExperimentError

    try:
        _, genome, meta = load_ffnn(path, expect_inputs=8)
    except (ModelFileError, OSError) as exc:
        raise ExperimentError(f"{path}: {exc}") from None
    hidden = meta["hidden"]
    if len(hidden) > 1 or "profile" not in meta:
        raise ExperimentError(f"{path}: not a ch3 controller (at most one hidden layer and a profile in its meta)")
    return get_profile(meta["profile"]), int(hidden[0]) if hidden else 0, genome


def load_champions(folders, files=()):
    """Profile and {hidden: genome} of the best_genomes.npz in each folder (ch3_table31)
    and of each controller file (ch3_models); a later source's topology wins."""
    from .ch3_cli import ExperimentError, _best_controllers

    prof, genomes, sources = None, {}, {}
    found = [(f, *_best_controllers(Path(f))[:2]) for f in folders]
    for f in files:
        p, h, genome = _model_file(Path(f))
        found.append((f, p, {h: genome}))
    for f, p, g in found:
        if prof is not None and p != prof:
            raise ExperimentError(f"{f}: evolved under profile {p.name}, the others under {prof.name}")
        prof = p
        for h, genome in g.items():
            genomes[h], sources[h] = genome, str(f)
    if prof is None:
        raise ExperimentError("no controllers: give --from and/or --controllers")
    return prof, genomes, sources


def _shown(path) -> str:
    """A path as the reader's tree names it: relative to the working folder when inside it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _settings(args, prof, genome):
    """What a cached case must share to be reused: the protocol and the controller itself
    (its weights' hash, so the same champion from another folder or file is recognised),
    and the correction rules' settings (a changed default is a new case)."""
    from dataclasses import asdict
    from .ch3_validation import correction_params

    digest = hashlib.sha256(np.ascontiguousarray(genome, dtype=float).tobytes()).hexdigest()
    rules = {m: asdict(correction_params(prof, 1.0, m)) for m in ("thesis", "robust")}
    return dict(
        runs=args.runs,
        steps=args.steps,
        seed=args.seed,
        am=str(args.am),
        profile=prof.as_dict(),
        genome_sha256=digest,
        rules=rules,
    )


def compute(args, prof, genomes, sources, out: Path) -> dict:
    """Every missing case, cached per case under out/cases; returns {h: {name: summary}}."""
    cache = R.out_dir(out / "cases")
    cases = case_list(args.losses, args.wear, args.wheels, args.modes)
    res, jobs = {}, []
    for h in args.hidden:
        res[h] = {}
        settings = _settings(args, prof, genomes[h])
        for c in cases:
            f = cache / f"h{h}_{c[0]}.json"
            if f.is_file():
                saved = json.loads(f.read_text())
                if saved.get("settings") == settings:
                    res[h][c[0]] = saved["summary"]
                    continue
            jobs.append((h, genomes[h], prof.as_dict(), str(args.am), c, args.runs, args.steps, args.seed + h))
    print(f"ch3_sweep: {len(jobs)} cases to run, {sum(map(len, res.values()))} from {cache}", flush=True)
    t0, done = time.time(), [0]

    def keep(h, name, summary):
        res[h][name] = summary
        R.write_json(cache / f"h{h}_{name}.json", dict(settings=_settings(args, prof, genomes[h]), summary=summary))
        done[0] += 1
        print(
            f"[{done[0]}/{len(jobs)}] h{h} {name}: collisions {R.pct(summary['collisions'])} "
            f"({time.time() - t0:.0f} s)",
            flush=True,
        )

    if args.jobs > 1 and jobs:
        from khepera_learning.backends import die_with_parent  # no orphans if this command is killed

        with ProcessPoolExecutor(
            args.jobs, mp_context=get_context("spawn"), initializer=die_with_parent, initargs=(os.getpid(),)
        ) as pool:
            for h, name, summary in pool.map(run_case, jobs):
                keep(h, name, summary)
    else:
        for job in jobs:
            keep(*run_case(job))
    return res


def _cell(res_h, name):
    s = res_h.get(name)
    return f"{R.pct(s['collisions'])} / {s['mean']:.2f}" if s else "-"


def tables(args, res, prof) -> str:
    text = ""
    for h in args.hidden:
        r = res[h]
        base = r["none_none"]["collisions"]
        rows = [["none", "", *(_cell(r, f"none_{m}") for m in args.modes), ""]]
        for kind, sizes, label in (("calib", args.losses, "loss"), ("wear", args.wear, "wear to")):
            for k in sizes:
                for w in args.wheels:
                    names = [f"{kind}{k:g}_{w}_{m}" for m in args.modes]
                    rob = r.get(f"{kind}{k:g}_{w}_robust")
                    gap = f"{100 * (rob['collisions'] - base):+.1f}" if rob else "-"
                    rows.append([f"{label} {k:g}", w, *(_cell(r, n) for n in names), gap])
        text += (
            f"## h{h}: collisions / mean fitness, undisturbed {R.pct(base)}\n\n"
            + md_table(["disturbance", "wheel", *args.modes, "robust - undisturbed (points)"], rows)
            + "\n"
        )
    return text


def speed_text(args, res, prof) -> str:
    L = prof.model().wheel_base_m
    rows = []
    for h in args.hidden:
        s = res[h]["none_none"].get("speeds")
        if s:
            rows.append(
                [
                    f"h{h}",
                    R.pct(s["left_at_limit"]),
                    R.pct(s["right_at_limit"]),
                    R.pct(s["either_at_limit"]),
                    f"{s['median_abs_left']:.0f} / {s['median_abs_right']:.0f}",
                    f"{s['median_fastest']:.0f}",
                ]
            )
    radius = [
        [f"{k:g}", *(f"{100 * abs(turning_radius_m(v, -k, L)):.0f}" for v in (20, 10, 5, 2.5))] for k in args.losses
    ]
    return (
        "## The champions' wheel speeds (undisturbed runs, steps before the first contact)\n\n"
        + md_table(
            [
                "controller",
                "left at ±20",
                "right at ±20",
                "either at ±20",
                "median |left| / |right|",
                "median fastest wheel",
            ],
            rows,
        )
        + f"\nTurning radius of a k-unit loss, R = L (2v - k) / (2k) cm (L = {1000 * L:.0f} mm), for a robot "
        "whose faster wheel runs at v units:\n\n"
        + md_table(["loss k", "v = 20", "v = 10", "v = 5", "v = 2.5"], radius)
        + "\n"
    )


def plot(path, args, res):
    plt = R._plt()
    kinds = [(k, s) for k, s in (("calib", args.losses), ("wear", args.wear)) if s]
    fig, axes = plt.subplots(
        len(args.hidden), len(kinds), figsize=(5.5 * len(kinds), 3.2 * len(args.hidden)), squeeze=False, sharey=True
    )
    style = {"none": ("tab:gray", "--"), "thesis": ("tab:red", "-"), "robust": ("tab:blue", "-")}
    for i, h in enumerate(args.hidden):
        for j, (kind, sizes) in enumerate(kinds):
            ax = axes[i, j]
            x = np.abs(np.asarray(sizes, dtype=float))
            ax.axhline(100 * res[h]["none_none"]["collisions"], color="k", lw=0.8, label="undisturbed")
            for m in args.modes:
                for w, marker in zip(args.wheels, ("o", "x")):
                    y = [100 * res[h].get(f"{kind}{k:g}_{w}_{m}", {}).get("collisions", np.nan) for k in sizes]
                    ax.plot(x, y, marker=marker, color=style[m][0], ls=style[m][1], label=f"{m}, {w}")
            ax.set_title(f"h{h}, {'calibration loss' if kind == 'calib' else 'wear to'} (units)")
            ax.set_xlabel("loss, speed units")
            ax.set_ylabel("collisions, %")
            ax.set_ylim(0, 100)
    axes[0, -1].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def summary_text(args, res) -> str:
    lines = []
    for h in args.hidden:
        base = res[h]["none_none"]["collisions"]
        gaps = {
            n: 100 * (s["collisions"] - base)
            for n, s in res[h].items()
            if n.endswith("_robust") and not n.startswith("none")
        }
        if gaps:
            worst = max(gaps, key=lambda n: abs(gaps[n]))
            up = max(gaps, key=lambda n: gaps[n])
            ok = all(abs(g) <= CLOSE_POINTS for g in gaps.values())
            lines.append(
                f"- h{h}: robust mode within {CLOSE_POINTS:g} points of the undisturbed rate in every case: "
                f"{'yes' if ok else 'no'}; largest gap {gaps[worst]:+.1f} points ({worst}), largest "
                f"increase {gaps[up]:+.1f} ({up}); more collisions than undisturbed + {CLOSE_POINTS:g} in "
                f"{sum(g > CLOSE_POINTS for g in gaps.values())} of {len(gaps)} cases."
            )
    return "\n".join(lines) + "\n"


def sweep(argv=None):
    from .ch3_cli import DEFAULT_OUT, REPO_MODELS, ExperimentError, _from_files, _header
    from .outputs import check_not_inputs

    p = argparse.ArgumentParser(
        prog="ch3_sweep",
        description="Tables 3.3/3.4's protocol over the size of the "
        "wheel loss and of wear: no correction, Algorithm 3.1 (thesis), the robust mode",
    )
    p.add_argument(
        "--from",
        dest="src",
        type=Path,
        nargs="*",
        default=None,
        help="ch3_table31 folder(s) with best_genomes.npz (default out/ch3/table31 unless --controllers)",
    )
    p.add_argument(
        "--controllers",
        type=Path,
        nargs="+",
        default=[],
        help="controller model files (ch3_models' format, e.g. the shipped controller_h8.npz); they win "
        "over --from for their topology",
    )
    p.add_argument("--am", type=Path, default=REPO_MODELS / "anticipation_h0.npz", help="anticipation model")
    p.add_argument("--hidden", type=int, nargs="+", default=None, help="topologies (default: all in --from)")
    p.add_argument("--losses", type=float, nargs="+", default=list(LOSSES), help="calibration losses, units (< 0)")
    p.add_argument("--wear", type=float, nargs="*", default=list(WEAR), help="wear thresholds, units (< 0)")
    p.add_argument("--wheels", nargs="+", choices=WHEELS, default=list(WHEELS))
    p.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    p.add_argument("--runs", type=int, default=1000)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--seed", type=int, default=33, help="as ch3_disturbed: the same noise as Tables 3.3/3.4")
    p.add_argument("--jobs", type=int, default=1, help="cases computed at once (processes)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "sweep")
    args = p.parse_args(argv)
    if any(k >= 0 or not np.isfinite(k) for k in [*args.losses, *args.wear]):
        raise ExperimentError("--losses and --wear must be negative numbers of speed units (a loss)")
    if "none" not in args.modes:
        raise ExperimentError("--modes must include none (the uncorrected robot every row is compared with)")
    if args.runs < 1 or args.steps < 1 or args.jobs < 1:
        raise ExperimentError("--runs, --steps and --jobs must be >= 1")
    if not args.am.is_file():
        raise ExperimentError(f"{args.am}: no anticipation model (run ch3_anticipation, or give --am)")
    if args.src is None:
        args.src = [] if args.controllers else [DEFAULT_OUT / "table31"]
    prof, genomes, sources = load_champions(args.src, args.controllers)
    args.hidden = sorted(genomes) if args.hidden is None else args.hidden
    missing = [h for h in args.hidden if h not in genomes]
    if missing:
        raise ExperimentError(
            f"no controller with {missing} hidden units in {[str(s) for s in [*args.src, *args.controllers]]}"
        )
    check_not_inputs(
        args.out,
        ["table.md", "results.json", "sweep.png"],
        {
            "--from": [f for d in args.src for f in _from_files(Path(d))],
            "--controllers": args.controllers,
            "--am": args.am,
        },
    )
    out = R.out_dir(args.out)
    t0 = time.time()
    res = compute(args, prof, genomes, sources, out)
    text = _header(
        "Tables 3.3 / 3.4 swept over the size of the loss",
        prof,
        sys.argv if argv is None else ["ch3_sweep"] + list(argv),
    )
    text += (
        f"Controllers: {', '.join(f'h{h} `{_shown(sources[h])}`' for h in args.hidden)}; anticipation model "
        f"`{_shown(args.am)}`; "
        f"{args.runs} evaluations x {args.steps} steps per case, the same noise seeds in every case. "
        "Modes: none (no correction), thesis (Algorithm 3.1 as printed, a_s = 1, alpha in [0, 1]), robust "
        "(anticipation.robust_correction, its defaults). Calibration: a constant loss of k units on one wheel. "
        "Wear: logarithmic, reaching k units at the end of the evaluation (tau = T/10). "
        f"{time.time() - t0:.0f} s this run.\n\n"
    )
    text += summary_text(args, res) + "\n" + tables(args, res, prof) + speed_text(args, res, prof)
    plot(out / "sweep.png", args, res)
    (out / "table.md").write_text(text)
    R.write_json(
        out / "results.json",
        dict(
            profile=prof.as_dict(),
            summary=res,
            losses=args.losses,
            wear=args.wear,
            am=_shown(args.am),
            sources={h: _shown(v) for h, v in sources.items()},
        ),
    )
    print(text)
    return 0


def main():
    from khepera_common.profiles import ProfileError
    from .ch3_cli import ExperimentError

    try:
        return sweep()
    except (ExperimentError, ProfileError, ValueError) as exc:
        print(f"ch3_sweep: {exc}", file=sys.stderr)
        return 2
