"""Chapter 3 experiment commands (console scripts of khepera_experiments), one per table
or figure group; defaults are the thesis' budgets, flags shrink them. Each writes a
results folder: table.md (ours beside the thesis'), results.json, raw .npz, PNG plots.

    ch3_table31      Table 3.1, Figs. 3.14-3.17 (controller evolution, CMA-ES)
    ch3_table32      Table 3.2 (best controller per topology, 1000 x 1000 steps)
    ch3_anticipation §3.5, Figs. 3.6-3.7 (anticipation module training)
    ch3_goforward    Figs. 3.8-3.10 (go-forward without / with correction)
    ch3_disturbed    Tables 3.3 and 3.4 (calibration and wear, without / with correction)
    ch3_models       copy the chosen controller and anticipation model into the repo
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from khepera_common.profiles import PROFILES, Profile, ProfileError, get_profile
from khepera_common.tables import md_table
from khepera_learning.backend_cli import add_backend_argument, check_backend_args
from khepera_learning.campaign import CampaignError
from khepera_learning.ray_backend import RayBackendError

from . import ch3_report as R
from .outputs import check_not_inputs, check_out_folder

DEFAULT_OUT = Path("out/ch3")
REPO_MODELS = Path(__file__).resolve().parents[2] / "anticipation" / "models"


class ExperimentError(RuntimeError):
    pass


# --- shared -----------------------------------------------------------------------
def _profile_arg(p: argparse.ArgumentParser, default="thesis"):
    p.add_argument("--profile", default=default, help=f"calibration profile ({', '.join(PROFILES)})")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="change one profile field for this run (calibration sweeps), e.g. control_period_s=0.2",
    )


def _profile(args) -> Profile:
    prof = get_profile(args.profile)
    changes = {}
    for kv in args.set:
        if "=" not in kv:
            raise ExperimentError(f"--set expects FIELD=VALUE, got {kv!r}")
        k, v = kv.split("=", 1)
        cur = getattr(prof, k, None)
        if cur is None or k in ("name", "description"):
            raise ExperimentError(f"--set: no profile field {k!r}")
        changes[k] = type(cur)(v) if not isinstance(cur, str) else v
    if changes:
        prof = prof.with_changes(name=prof.name + "+" + ",".join(f"{k}={v}" for k, v in changes.items()), **changes)
    return prof


def run_campaign(out, name, setting, n_runs, run_fn, seed, backend=None):
    """khepera_learning.campaign.Campaign: checkpoints under `out`, resume, a progress line;
    backend None = the campaign's default (every core of this machine)."""
    from khepera_learning.campaign import Campaign

    return Campaign(out, name, setting, n_runs, run_fn, seed, backend=backend).run()


def _load_results(folder: Path, what: str) -> dict:
    path = folder / "results.json"
    if not path.is_file():
        raise ExperimentError(f"{path}: no results of {what} here (run its command first)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ExperimentError(f"{path}: not valid JSON: {exc}") from None


def _best_controllers(folder: Path):
    res = _load_results(folder, "ch3_table31")
    path = folder / "best_genomes.npz"
    if not path.is_file():
        raise ExperimentError(f"{path}: missing (written by ch3_table31)")
    with np.load(path, allow_pickle=False) as z:
        genomes = {int(k[1:]): z[k] for k in z.files}
    return Profile(**res["profile"]), genomes, res


def _out_folder(path, names=(), inputs=None, flag="--out") -> Path:
    """The results folder, checked before anything is computed (khepera_experiments.outputs:
    a file, an unwritable place, or a folder where `names` would overwrite an input is
    refused), then created."""
    out = check_out_folder(path, flag)
    check_not_inputs(out, names, inputs or {}, flag)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _from_files(folder: Path) -> list:
    """What the commands taking --from read there (ch3_table31's results)."""
    return [folder / "results.json", folder / "best_genomes.npz"]


def _header(title, prof: Profile, argv) -> str:
    argv = [Path(argv[0]).name] + list(argv[1:])
    return (
        f"# {title}\n\nProfile `{prof.name}`: {json.dumps(prof.as_dict())}\n\n"
        f"Command: `ros2 run khepera_experiments {' '.join(argv)}`\n\n"
    )


# --- Table 3.1 --------------------------------------------------------------------
def table31(argv=None):
    from .ch3_evolution import HIDDEN_SIZES, SIGMA0, X0, evolution_setting, evolve_run

    p = argparse.ArgumentParser(
        prog="ch3_table31",
        description="Table 3.1 and Figs. 3.14-3.17: CMA-ES evolution "
        "of the wandering controller (thesis §3.3.3-3.4)",
    )
    _profile_arg(p)
    p.add_argument("--hidden", type=int, nargs="+", default=list(HIDDEN_SIZES))
    p.add_argument("--runs", type=int, default=11)
    p.add_argument("--evals", type=int, default=20_000)
    p.add_argument("--popsize", type=int, default=50)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--sigma0", type=float, default=SIGMA0)
    p.add_argument("--x0", type=float, default=X0)
    p.add_argument("--seed", type=int, default=31)
    add_backend_argument(p)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "table31")
    args = p.parse_args(argv)
    check_backend_args(p, args)
    prof = _profile(args)
    out = _out_folder(args.out)
    t0 = time.time()
    summary, best = {}, {}
    for h in args.hidden:
        setting = evolution_setting(h, prof, args.evals, args.popsize, args.steps, args.sigma0, args.x0)
        runs = run_campaign(out / f"h{h}", f"table31_h{h}", setting, args.runs, evolve_run, args.seed + h, args.backend)
        bests = np.array([r["best_fitness"] for r in runs])
        k = int(np.argmin(bests))
        best[f"h{h}"] = np.asarray(runs[k]["best_genome"], dtype=float)
        summary[h] = dict(
            best=float(bests.min()),
            mean=float(bests.mean()),
            sd=float(bests.std()),
            per_run=bests.tolist(),
            best_run=k,
            generations=[int(r["generations"]) for r in runs],
        )
        R.plot_evolution(
            out / f"fig3_{14 + HIDDEN_SIZES.index(h) if h in HIDDEN_SIZES else h}_h{h}.png",
            h,
            runs,
            R.THESIS_T31.get(h, (None,))[0],
        )
    np.savez(out / "best_genomes.npz", **best)
    rows = []
    for h, s in summary.items():
        th = R.THESIS_T31.get(h)
        rows.append(
            [
                h,
                best[f"h{h}"].size,
                f"{s['best']:.3f}",
                pm(s["mean"], s["sd"]),
                f"{th[0]:.2f}" if th else "-",
                pm(th[1], th[2]) if th else "-",
            ]
        )
    text = _header("Table 3.1: controller evolution", prof, sys.argv if argv is None else ["ch3_table31"] + argv)
    text += (
        f"{args.runs} runs per topology, {args.evals} evaluations, lambda {args.popsize}, {args.steps} steps, "
        f"x0 {args.x0}, sigma0 {args.sigma0}, no bounds, no restarts; {time.time() - t0:.0f} s.\n"
        "Best = the best run's best-ever fitness; average = mean ± sd over the runs of each run's best-ever "
        "fitness (the thesis does not say which it reports).\n\n"
    )
    text += md_table(["hidden", "weights", "best (ours)", "average (ours)", "best (thesis)", "average (thesis)"], rows)
    (out / "table.md").write_text(text)
    R.write_json(
        out / "results.json",
        dict(
            profile=prof.as_dict(),
            summary=summary,
            seconds=time.time() - t0,
            args={k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        ),
    )
    print(text)
    return 0


def pm(mean, sd):
    return R.pm(mean, sd)


# --- Table 3.2 --------------------------------------------------------------------
def table32(argv=None):
    from .ch3_validation import evaluate_controller, summarise

    p = argparse.ArgumentParser(
        prog="ch3_table32",
        description="Table 3.2: the best evolved controller per topology, re-evaluated (1000 runs x 1000 steps)",
    )
    p.add_argument("--from", dest="src", type=Path, default=DEFAULT_OUT / "table31")
    p.add_argument("--runs", type=int, default=1000)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--seed", type=int, default=32)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "table32")
    args = p.parse_args(argv)
    prof, genomes, _ = _best_controllers(args.src)
    out = _out_folder(args.out, ["table.md", "results.json"], {"--from": _from_files(args.src)})
    rows, res = [], {}
    for h in sorted(genomes):
        r = evaluate_controller(h, genomes[h], prof, args.runs, args.steps, args.seed + h)
        s = res[h] = summarise(r)
        np.savez(out / f"eval_h{h}.npz", fitness=r["fitness"], first_contact=r["first_contact"])
        th = R.THESIS_T32.get(h)
        rows.append(
            [
                h,
                R.pct(s["collisions"]),
                f"{s['best']:.3f}",
                pm(s["mean"], s["sd"]),
                R.pct(th[0]) if th else "-",
                f"{th[1]:.2f}" if th else "-",
                pm(th[2], th[3]) if th else "-",
            ]
        )
    text = _header(
        "Table 3.2: best controllers re-evaluated", prof, sys.argv if argv is None else ["ch3_table32"] + argv
    )
    text += f"Controllers from `{args.src}`; {args.runs} evaluations of {args.steps} steps each.\n\n"
    text += md_table(
        ["hidden", "collisions", "best", "average", "collisions (thesis)", "best (thesis)", "average (thesis)"], rows
    )
    (out / "table.md").write_text(text)
    R.write_json(out / "results.json", dict(profile=prof.as_dict(), summary=res, source=str(args.src)))
    print(text)
    return 0


# --- §3.5 anticipation ------------------------------------------------------------
def anticipation(argv=None):
    from .ch3_anticipation import OUT_SCALE_RAD, THESIS_AM_ERROR, am_setting, save_am, train_am

    p = argparse.ArgumentParser(
        prog="ch3_anticipation",
        description="§3.5, Figs. 3.6-3.7: training the anticipation module by back-propagation",
    )
    _profile_arg(p)
    p.add_argument("--hidden", type=int, nargs="+", default=[0, 2])
    p.add_argument("--reps", type=int, default=10)
    p.add_argument("--iterations", type=int, default=500)
    p.add_argument("--samples", type=int, default=3000)
    p.add_argument("--train", type=int, default=2400)
    p.add_argument("--seed", type=int, default=35)
    add_backend_argument(p)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "anticipation")
    args = p.parse_args(argv)
    check_backend_args(p, args)
    prof = _profile(args)
    out = _out_folder(args.out)
    rows, res, hist = [], {}, {}
    for h in args.hidden:
        setting = am_setting(h, prof, args.samples, args.train, args.iterations)
        runs = run_campaign(out / f"h{h}", f"am_h{h}", setting, args.reps, train_am, args.seed + h, args.backend)
        tr = np.array([r["train_mse"] for r in runs])
        te = np.array([r["test_mse"] for r in runs])
        k = int(np.argmin(te))
        save_am(out / f"anticipation_h{h}.npz", runs[k]["genome"], h, prof, test_mse=float(te[k]))
        hist[h] = [np.asarray(r["history"]) for r in runs]
        res[h] = dict(
            train_median=float(np.median(tr)),
            test_median=float(np.median(te)),
            train_best=float(tr.min()),
            test_best=float(te.min()),
            test_rad2_median=float(np.median([r["test_mse_rad2"] for r in runs])),
            chosen_run=k,
        )
        th = (THESIS_AM_ERROR["train"], THESIS_AM_ERROR["test"]) if h == 0 else (THESIS_AM_ERROR["hidden_train"], None)
        rows.append(
            [
                h,
                f"{np.median(tr):.2e}",
                f"{np.median(te):.2e}",
                f"{te.min():.2e}",
                f"{res[h]['test_rad2_median']:.2e}",
                f"{th[0]:.1e}",
                f"{th[1]:.1e}" if th[1] else "-",
            ]
        )
    if hist and all(len(v) and len(v[0]) for v in hist.values()):
        R.plot_training(out / "fig3_6_7_training.png", hist)
    text = _header("§3.5: anticipation module", prof, sys.argv if argv is None else ["ch3_anticipation"] + argv)
    text += (
        f"{args.reps} repetitions of {args.samples} samples ({args.train} train / {args.samples - args.train} "
        f"test), {args.iterations} iterations of online back-propagation. MSE on the normalised target "
        f"(heading change / {OUT_SCALE_RAD:g} rad), medians over the repetitions; rad² = the test MSE in rad² "
        "(the thesis does not give its normalisation, so its numbers compare in order only).\n\n"
    )
    text += md_table(
        ["hidden", "train MSE", "test MSE", "best test MSE", "test MSE rad²", "train (thesis)", "test (thesis)"], rows
    )
    (out / "table.md").write_text(text)
    R.write_json(out / "results.json", dict(profile=prof.as_dict(), summary=res))
    print(text)
    return 0


def _load_am(path: Path, prof: Profile):
    from anticipation.predictor import load_anticipation

    if not Path(path).is_file():
        raise ExperimentError(f"{path}: no anticipation model (run ch3_anticipation, or give --am)")
    return load_anticipation(path, control_period_s=prof.control_period_s)


# --- Figs. 3.8-3.10 ---------------------------------------------------------------
def goforward(argv=None):
    from khepera_common.world import load_world
    from .ch3_validation import EPSILON, calibration_disturbance, go_forward

    p = argparse.ArgumentParser(
        prog="ch3_goforward",
        description="Figs. 3.8-3.10: the go-forward controller without and with the disturbance and the correction",
    )
    _profile_arg(p)
    p.add_argument("--am", type=Path, default=DEFAULT_OUT / "anticipation" / "anticipation_h0.npz")
    p.add_argument("--runs", type=int, default=11)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--wheel", choices=["left", "right"], default="left")
    p.add_argument("--seed", type=int, default=38)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "goforward")
    args = p.parse_args(argv)
    prof = _profile(args)
    am = _load_am(args.am, prof)
    out = _out_folder(args.out, ["table.md", "results.json"], {"--am": args.am})
    dist = calibration_disturbance(args.wheel)
    cases = {
        "undisturbed": (None, None),
        "disturbed": (None, dist),
        "corrected a_s=0.2": (0.2, dist),
        "corrected a_s=1": (1.0, dist),
    }
    res, rows, traj = {}, [], {}
    ref = None
    for name, (a_s, d) in cases.items():
        g = go_forward(prof, am, args.runs, args.steps, args.seed, a_s, d)
        traj[name] = g["trajectory"]
        end = g["end_xy"]
        if ref is None:
            ref = np.median(end, axis=0)
        dev = np.hypot(*(end - ref).T)
        a_idx = 0 if args.wheel == "left" else 1
        res[name] = dict(
            end_deviation_median_m=float(np.median(dev)),
            end_deviation_max_m=float(dev.max()),
            alpha_final_median=float(np.median(g["alpha"][-1, :, a_idx])) if len(g["alpha"]) else 0.0,
            contact_step_median=float(np.median(g["first_contact"])),
        )
        np.savez(
            out / f"{name.replace(' ', '_').replace('=', '')}.npz",
            trajectory=g["trajectory"],
            error=g["error"],
            alpha=g["alpha"],
            first_contact=g["first_contact"],
        )
        if a_s == 0.2:
            R.plot_error_alpha(out / "fig3_10_error_alpha.png", g["error"], g["alpha"][:, :, a_idx], EPSILON)
        rows.append(
            [
                name,
                f"{res[name]['end_deviation_median_m'] * 100:.1f}",
                f"{res[name]['end_deviation_max_m'] * 100:.1f}",
                f"{res[name]['contact_step_median']:.0f}",
                f"{res[name]['alpha_final_median']:.2f}",
            ]
        )
    world = load_world("go_forward")
    R.plot_trajectories(out / "fig3_8_trajectories.png", world, {k: traj[k] for k in ("undisturbed", "disturbed")})
    R.plot_trajectories(
        out / "fig3_9_trajectories.png", world, {k: traj[k] for k in ("corrected a_s=0.2", "corrected a_s=1")}
    )
    text = _header(
        "Figs. 3.8-3.10: go-forward without and with correction",
        prof,
        sys.argv if argv is None else ["ch3_goforward"] + argv,
    )
    text += (
        f"-1 unit on the {args.wheel} wheel, {args.runs} runs of up to {args.steps} steps, model `{args.am}`. "
        "Deviation = distance of the final position (the first wall contact ends a run) from the undisturbed "
        "runs' median end; thesis: the disturbed robot hits the side wall, corrected it goes straight "
        "(a_s = 0.2 after a few steps, a_s = 1 at once); error under eps = 1e-4 within a few steps.\n\n"
    )
    text += md_table(
        [
            "case",
            "end deviation median (cm)",
            "max (cm)",
            "contact step (median)",
            f"alpha_{args.wheel} at the end (median)",
        ],
        rows,
    )
    (out / "table.md").write_text(text)
    R.write_json(out / "results.json", dict(profile=prof.as_dict(), summary=res, am=str(args.am)))
    print(text)
    return 0


# --- Tables 3.3 / 3.4 -------------------------------------------------------------
def disturbed(argv=None):
    from .ch3_validation import TABLE_A_S, calibration_disturbance, evaluate_controller, summarise, wear_disturbance

    p = argparse.ArgumentParser(
        prog="ch3_disturbed",
        description="Tables 3.3 and 3.4: the best controllers with "
        "a calibration disturbance and with wear, without and with correction",
    )
    p.add_argument("--from", dest="src", type=Path, default=DEFAULT_OUT / "table31")
    p.add_argument("--am", type=Path, default=DEFAULT_OUT / "anticipation" / "anticipation_h0.npz")
    p.add_argument("--runs", type=int, default=1000)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--a-s", type=float, default=TABLE_A_S)
    p.add_argument(
        "--correction",
        choices=["thesis", "robust"],
        default="thesis",
        help="thesis: Algorithm 3.1 as printed (the tables); robust: anticipation.robust_correction",
    )
    p.add_argument("--wheels", nargs="+", choices=["left", "right"], default=["left", "right"])
    p.add_argument("--seed", type=int, default=33)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT / "disturbed")
    args = p.parse_args(argv)
    prof, genomes, _ = _best_controllers(args.src)
    am = _load_am(args.am, prof)
    out = _out_folder(args.out, ["table.md", "results.json"], {"--from": _from_files(args.src), "--am": args.am})
    res = {}
    for h in sorted(genomes):
        cases = {"none": (None, None)}
        for w in args.wheels:
            cases[f"calib_{w}"] = (calibration_disturbance(w), None)
            cases[f"calib_{w}+corr"] = (calibration_disturbance(w), args.a_s)
            cases[f"wear_{w}"] = (wear_disturbance(prof, args.steps, w), None)
            cases[f"wear_{w}+corr"] = (wear_disturbance(prof, args.steps, w), args.a_s)
        cases["none+corr"] = (None, args.a_s)
        res[h] = {}
        for name, (d, a_s) in cases.items():
            # The same seed in every case: the same noise, so the cases differ by the disturbance only.
            r = evaluate_controller(
                h,
                genomes[h],
                prof,
                args.runs,
                args.steps,
                args.seed + h,
                d,
                am if a_s is not None else None,
                a_s,
                mode=args.correction,
            )
            res[h][name] = summarise(r) | dict(alpha_final_median=np.median(r["alpha_final"], axis=0).tolist())
    text = _header(
        "Tables 3.3 / 3.4: disturbances without and with correction",
        prof,
        sys.argv if argv is None else ["ch3_disturbed"] + argv,
    )
    text += (
        f"Controllers from `{args.src}`, anticipation model `{args.am}`, correction {args.correction}"
        f"{f' a_s = {args.a_s}' if args.correction == 'thesis' else ''}, "
        f"eps = 1e-4 rad; {args.runs} evaluations x {args.steps} steps per case, the same noise seeds in every "
        "case. Calibration: -1 unit on one wheel. Wear: -1 unit at the end of the evaluation, logarithmic, "
        "tau = T/10. Cells: collisions / best / average ± sd.\n\n"
    )
    for tname, prefix, thesis in (
        ("Table 3.3 (calibration disturbance)", "calib", R.THESIS_T33),
        ("Table 3.4 (continuous wear)", "wear", R.THESIS_T34),
    ):
        for w in args.wheels:
            rows = []
            for h in sorted(res):

                def cell(s):
                    return f"{R.pct(s['collisions'])} / {s['best']:.2f} / {s['mean']:.2f} ± {s['sd']:.2f}"

                def tcell(t):
                    return f"{R.pct(t[0])} / {t[1]:.2f} / {t[2]:.2f} ± {t[3]:.2f}" if t else "-"

                rows.append(
                    [
                        h,
                        cell(res[h]["none"]),
                        cell(res[h][f"{prefix}_{w}"]),
                        cell(res[h][f"{prefix}_{w}+corr"]),
                        tcell(R.THESIS_T32.get(h)),
                        tcell(thesis["disturbed"].get(h)),
                        tcell(thesis["corrected"].get(h)),
                    ]
                )
            text += (
                f"## {tname}, {w} wheel\n\n"
                + md_table(
                    [
                        "hidden",
                        "none (ours)",
                        "disturbed (ours)",
                        "disturbed + correction (ours)",
                        "none (thesis)",
                        "disturbed (thesis)",
                        "+ correction (thesis)",
                    ],
                    rows,
                )
                + "\n"
            )
    rows = [[h, R.pct(res[h]["none+corr"]["collisions"]), f"{res[h]['none+corr']['mean']:.2f}"] for h in sorted(res)]
    text += "## Correction on an undisturbed robot (a check)\n\n" + md_table(["hidden", "collisions", "average"], rows)
    (out / "table.md").write_text(text)
    R.write_json(
        out / "results.json",
        dict(profile=prof.as_dict(), summary=res, a_s=args.a_s, am=str(args.am), correction=args.correction),
    )
    print(text)
    return 0


# --- models shipped with the repo -------------------------------------------------
def models(argv=None):
    from . import ch3_models as M

    p = argparse.ArgumentParser(
        prog="ch3_models",
        description="Write every topology's evolved champion and the "
        "anticipation model the main job uses into the repository, with the campaign, run "
        "and commit that made each; --check reruns each shipped champion's run and compares",
    )
    p.add_argument("--from", dest="src", type=Path, default=DEFAULT_OUT / "table31")
    p.add_argument("--am", type=Path, default=DEFAULT_OUT / "anticipation" / "anticipation_h0.npz")
    p.add_argument(
        "--hidden",
        type=int,
        nargs="+",
        default=None,
        help="topologies (default: all of --from; with --check, every controller_h*.npz of --dest)",
    )
    p.add_argument("--dest", type=Path, default=REPO_MODELS)
    p.add_argument(
        "--check",
        action="store_true",
        help="rerun the recorded run of each shipped champion (its full "
        "budget) and compare genome and fitness bit for bit; exit 1 if one differs",
    )
    args = p.parse_args(argv)
    if args.check:
        return _check_models(args, M)
    prof, genomes, res = _best_controllers(args.src)
    hidden = sorted(genomes) if args.hidden is None else args.hidden
    missing = [h for h in hidden if h not in genomes]
    if missing:
        raise ExperimentError(f"{args.src}: no controller for --hidden {missing} (have {sorted(genomes)})")
    _load_am(args.am, prof)
    dest = _out_folder(
        args.dest,
        [M.controller_name(h) for h in hidden] + ["anticipation_h0.npz"],
        {"--from": _from_files(args.src), "--am": args.am},
        flag="--dest",
    )
    commit = M.git_commit(Path(__file__).resolve().parent)
    wrote = []
    for h in hidden:
        best = M.champion(args.src / f"h{h}")
        if best["genome"].tobytes() != np.asarray(genomes[h], dtype=float).tobytes():
            raise ExperimentError(f"{args.src}: best_genomes.npz's h{h} is not the best run's genome")
        wrote.append(M.save_champion(dest / M.controller_name(h), best, commit))
    am_best = M.champion(args.am.parent / "h0", key="test_mse", genome_key="genome")
    wrote.append(M.save_anticipation_record(args.am, dest / "anticipation_h0.npz", am_best, commit))
    print("wrote " + ", ".join(str(w) for w in wrote) + f" (commit {commit})")
    return 0


def _check_models(args, M):
    paths = (
        sorted(args.dest.glob("controller_h*.npz"))
        if args.hidden is None
        else [args.dest / M.controller_name(h) for h in args.hidden]
    )
    if not paths:
        raise ExperimentError(f"{args.dest}: no controller_h*.npz to check")
    results = []
    for path in paths:
        if not path.is_file():
            raise ExperimentError(f"{path}: no such champion file")
        same, text = M.check_champion(path)
        print(("same    " if same else "DIFFERS ") + text, flush=True)
        results.append(same)
    return 0 if all(results) else 1


def _main(fn):
    def run():
        try:
            return fn()
        except (ExperimentError, ProfileError, ValueError, CampaignError, RayBackendError) as exc:
            print(f"{fn.__name__}: {exc}", file=sys.stderr)
            return 2

    return run


main_table31 = _main(table31)
main_table32 = _main(table32)
main_anticipation = _main(anticipation)
main_goforward = _main(goforward)
main_disturbed = _main(disturbed)
main_models = _main(models)
