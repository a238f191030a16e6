"""`ros2 run lbd_training train`: demonstration bags in -> model file(s) + an MSE report.

    ros2 run lbd_training train --train d1 d2 d3 --test d4 --model esn,nn --out-dir models/
    ros2 run lbd_training train --train d1 --test d2 --cross --inputs image --model esn,resn,nn

Each model is fitted 11 times (§4.2.3: "Training and test are performed 11 times on a
controller randomly initialised each time"); the report gives mean ± variance of the train
and test errors in the layout of Table 4.3 (one train/test split) or Table 4.4 (--cross:
each set trains once and tests the other). The saved model of each kind is the repetition
with the lowest test error (the lowest train error without a test set): the thesis'
"best controller" of §4.5.2. Model files: khepera_learning.model_io (.npz, no pickle),
loadable by `ros2 run anticipation controller -p model_path:=...` (ESN and NN; IR or camera inputs).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

from .dataset import INPUT_KINDS, DatasetError, load_demonstrations, sequences
from lbd_recorder.outputs import OutputError, check_outputs
from khepera_common.tables import mean_var as fmt
from khepera_learning.esn import WARMUP_STEPS

from .model_fitting import DEFAULTS, MODELS, READOUTS, repeat, seeds_from

EXIT_BAD_INPUT = 2


def parse(argv):
    ap = argparse.ArgumentParser(prog="train", description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", nargs="+", required=True, metavar="BAG", help="training bags")
    ap.add_argument("--test", nargs="*", default=[], metavar="BAG", help="test bags (held out)")
    ap.add_argument(
        "--cross",
        action="store_true",
        help="also train on the test bags and test on the training bags (Table 4.4's layout)",
    )
    ap.add_argument("--model", default="esn", help=f"comma-separated list of {', '.join(MODELS)} (default esn)")
    ap.add_argument(
        "--inputs",
        default="ir",
        choices=sorted(INPUT_KINDS),
        help="ir (task 1), image (144 HSB inputs) or ball_x (task 2)",
    )
    ap.add_argument("--robot", default="khepera", help="robot namespace in the bags (default khepera)")
    ap.add_argument("--out", help="model file (one model kind only)")
    ap.add_argument("--out-dir", help="folder for MODEL.npz, report.md and report.json")
    ap.add_argument(
        "--report", help="report file (markdown, and its .json beside it); default: printed, and OUT_DIR/report.md"
    )
    ap.add_argument(
        "--overwrite", action="store_true", help="replace output files that exist already (never an input bag)"
    )
    ap.add_argument("--repetitions", type=int, default=11, help="runs per model (thesis: 11)")
    ap.add_argument("--seed", type=int, default=0, help="master seed of the repetitions")
    ap.add_argument("--n", type=int, help="ESN reservoir size (Table 4.1: 20, Table 4.2: 100)")
    ap.add_argument("--density", type=float, help="ESN density (0.1 / 0.05)")
    ap.add_argument("--damping", type=float, help="ESN spectral radius (0.9 / 0.8)")
    ap.add_argument("--washout", type=int, default=0, help="ESN steps dropped per episode before the fit")
    ap.add_argument(
        "--ridge",
        type=ridge_arg,
        default="auto",
        help="ESN ridge term: auto (default: chosen per reservoir by blocked cross-validation on the "
        "training bags) or a number >= 0 (0: plain regression)",
    )
    ap.add_argument(
        "--warmup",
        type=int,
        default=WARMUP_STEPS,
        help=f"ESN steps each episode's reservoir holds its first input before the fit "
        f"(default {WARMUP_STEPS}, the controller's start; 0: from a zero state)",
    )
    ap.add_argument(
        "--readout",
        default="regression",
        choices=READOUTS,
        help="ESN readout: regression (default, the thesis' §4.3-4.5) or key (one output per distinct "
        "teacher command of the training bags, the largest one driven; ridge and input scaling "
        "chosen by held-out key accuracy)",
    )
    ap.add_argument("--hidden", type=int, help="NN hidden units (0 / 100)")
    ap.add_argument("--iterations", type=int, help="NN back-propagation passes (Table 4.1: 10 000)")
    ap.add_argument("--learning-rate", type=float, help="NN learning rate (1e-2)")
    ap.add_argument(
        "--s",
        type=s_arg,
        help="MPL pixels per rule: a number >= 1 (default 4, the thesis') or auto "
        "(chosen with the tolerance by blocked cross-validation on held-out key "
        "accuracy)",
    )
    ap.add_argument(
        "--tolerance",
        type=tolerance_arg,
        help="MPL quantisation bin width: auto (default: chosen by "
        "blocked cross-validation on the training bags) or a "
        "number > 0",
    )
    args = ap.parse_args(argv)
    kinds = [k.strip() for k in args.model.split(",") if k.strip()]
    bad = [k for k in kinds if k not in MODELS]
    if bad or not kinds:
        ap.error(f"--model: unknown {bad or args.model!r}; models: {', '.join(MODELS)}")
    if args.out and len(kinds) != 1:
        ap.error("--out takes one model kind; use --out-dir for several")
    if args.repetitions < 1:
        ap.error("--repetitions must be >= 1")
    if args.cross and not args.test:
        ap.error("--cross needs --test bags")
    if args.warmup < 0:
        ap.error("--warmup must be >= 0")
    return args, kinds


def _auto_or_number(text, positive: bool):
    """ "auto", or a finite number > 0 (positive) or >= 0: --tolerance and --ridge."""
    if text == "auto":
        return text
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise argparse.ArgumentTypeError(f"must be auto or a number {'>' if positive else '>='} 0, got {text!r}")
    return value


def tolerance_arg(text):
    """--tolerance: "auto" or a finite number > 0."""
    return _auto_or_number(text, positive=True)


def s_arg(text):
    """--s: "auto" or an integer >= 1."""
    if text == "auto":
        return text
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be auto or an integer >= 1, got {text!r}")
    return value


def ridge_arg(text):
    """--ridge: "auto" or a finite number >= 0."""
    return _auto_or_number(text, positive=False)


def settings_for(kind, args):
    s = dict(DEFAULTS[args.inputs][kind])
    for key, attr in (
        ("n", "n"),
        ("density", "density"),
        ("damping", "damping"),
        ("hidden", "hidden"),
        ("iterations", "iterations"),
        ("learning_rate", "learning_rate"),
        ("s", "s"),
        ("tolerance", "tolerance"),
    ):
        v = getattr(args, attr)
        if v is not None and key in s:
            s[key] = v
    if kind in ("esn", "resn"):
        s.update(washout=args.washout, ridge=args.ridge, warmup=args.warmup)
        if args.readout != "regression":  # a regression file's meta stays as it was
            s["readout"] = args.readout
    return s


def output_paths(args, kinds) -> dict:
    """{label: path} of every file this run will write."""
    out_dir = pathlib.Path(args.out_dir) if args.out_dir else None
    paths = {
        f"{k} model": pathlib.Path(args.out) if args.out else (out_dir or pathlib.Path(".")) / f"{k}.npz" for k in kinds
    }
    if out_dir or args.report:
        rp = pathlib.Path(args.report) if args.report else out_dir / "report.md"
        paths["report"], paths["report data"] = rp, rp.with_suffix(".json")
    return paths


def load_all(args):
    """(training demonstrations, test demonstrations); DatasetError naming a bad bag."""
    train_demos = load_demonstrations(args.train, args.inputs, args.robot)
    test_demos = load_demonstrations(args.test, args.inputs, args.robot) if args.test else []
    return train_demos, test_demos


def fit_all(args, kinds, splits, outputs, train_demos):
    """Fit every model kind on every split, save the best of each: (results, saved)."""
    seeds = seeds_from(args.seed, args.repetitions)
    results, saved = {}, {}
    for kind in kinds:
        settings = settings_for(kind, args)
        for name, tr, te in splits:
            train_seq, test_seq = sequences(tr), sequences(te) if te else None
            print(
                f"train: {kind} on {sum(len(x) for x in train_seq[0])} samples "
                f"({len(train_seq[0])} episodes), {len(seeds)} repetitions",
                file=sys.stderr,
            )
            try:
                runs = repeat(kind, train_seq, test_seq, seeds, settings)
            except ValueError as exc:  # settings the model refuses
                raise ValueError(f"{kind}: {exc}") from None
            results[(kind, name)] = runs
            if name == "train":
                k = int(np.nanargmin([r[2] if test_seq else r[1] for r in runs]))
                meta = dict(
                    train_bags=[str(b) for b in args.train],
                    test_bags=[str(b) for b in args.test],
                    robot=args.robot,
                    topics=[f"/{args.robot}/proximity", train_demos[0].command_topic],
                    train_mse=float(runs[k][1]),
                    test_mse=float(runs[k][2]),
                )
                saved[kind] = str(runs[k][0].save(outputs[f"{kind} model"], args.inputs, meta))
    return results, saved


def write_report(outputs, report, results, saved):
    rp, js = outputs["report"], outputs["report data"]
    rp.parent.mkdir(parents=True, exist_ok=True)
    rp.write_text(report + "\n")
    js.write_text(
        json.dumps(
            {
                f"{k}/{n}": [
                    dict({"seed": r[0].seed, "train_mse": r[1], "test_mse": r[2]}, **ridge_record(r[0])) for r in runs
                ]
                for (k, n), runs in results.items()
            }
            | {"models": saved},
            indent=1,
            allow_nan=True,
        )
    )


SELECTED = {"esn": "ridge", "resn": "ridge", "mpl": "tolerance"}  # the hyper-parameter chosen by validation


def ridge_record(fitted) -> dict:
    """The ESN readout's ridge or the MPL's tolerance and, when it was chosen, how ({} for
    the NN)."""
    name = SELECTED.get(fitted.kind)
    if name is None:
        return {}
    keys = (name, f"{name}_selection", f"{name}_grid", f"{name}_val_mse", f"{name}_val_key_accuracy", f"{name}_folds")
    if "s_selection" in fitted.settings:  # MPL s "auto": s and the tolerance chosen together
        keys += ("s", "s_selection", "s_grid", "s_tolerance_grid", "s_val_key_accuracy", "s_folds")
    return {k: fitted.settings[k] for k in keys if k in fitted.settings}


def ridge_lines(results, kinds) -> list:
    """One line per ESN / MPL kind and split: each repetition's ridge (tolerance), and how
    it was chosen."""
    lines = []
    for (k, name), runs in results.items():
        p = SELECTED.get(k)
        if p is None:
            continue
        st = runs[0][0].settings
        if "s_selection" in st:
            lines.append(
                f"{k.upper()} ({name}) s and tolerance, chosen together per repetition by {st['s_folds']}-fold "
                f"blocked cross-validation on the training set (held-out key accuracy) from s "
                f"{', '.join(str(g) for g in st['s_grid'])} x tolerance "
                f"{', '.join(f'{g:g}' for g in st['s_tolerance_grid'])}: "
                + ", ".join(f"s {r[0].settings['s']} tolerance {r[0].settings['tolerance']:g}" for r in runs)
            )
            continue
        how = (
            f"chosen per repetition by {st[p + '_folds']}-fold blocked cross-validation on the training set "
            + ("(held-out key accuracy) " if st.get("readout") == "key" else "")
            + f"from {', '.join(f'{g:g}' for g in st[p + '_grid'])}"
            if p + "_grid" in st
            else "given"
        )
        lines.append(f"{k.upper()} ({name}) {p}, {how}: {', '.join(f'{r[0].settings[p]:g}' for r in runs)}")
    return lines


def main(argv=None) -> int:
    args, kinds = parse(sys.argv[1:] if argv is None else argv)
    try:  # outputs first: a bad one must cost nothing, and never replace an input
        outputs = output_paths(args, kinds)
        check_outputs(outputs, [*args.train, *args.test], args.overwrite)
        train_demos, test_demos = load_all(args)
    except (OutputError, DatasetError) as exc:
        print(f"train: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    splits = [("train", train_demos, test_demos)]
    if args.cross:
        splits.append(("cross", test_demos, train_demos))
    try:
        results, saved = fit_all(args, kinds, splits, outputs, train_demos)
    except ValueError as exc:
        print(f"train: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    report = render(results, kinds, args, splits, train_demos, test_demos)
    print(report)
    if "report" in outputs:
        write_report(outputs, report, results, saved)
    for kind, p in saved.items():
        print(f"train: saved {kind} model to {p}", file=sys.stderr)
    return 0


def render(results, kinds, args, splits, train_demos, test_demos) -> str:
    n_tr = sum(d.n_samples for d in train_demos)
    n_te = sum(d.n_samples for d in test_demos)
    lines = [
        f"Demonstrations: training {', '.join(args.train)} ({n_tr} examples)"
        + (f"; test {', '.join(args.test)} ({n_te} examples)" if test_demos else ""),
        f"Inputs: {args.inputs}; {args.repetitions} repetitions per model (seed {args.seed}); "
        "error = mean squared error of the /20-scaled commands, mean ± variance over repetitions",
        "",
    ]
    if len(splits) == 1:
        lines += ["| controller | training average error | test average error |", "|---|---|---|"]
        for k in kinds:
            runs = results[(k, "train")]
            lines.append(f"| {k.upper()} | {fmt([r[1] for r in runs])} | {fmt([r[2] for r in runs])} |")
    else:
        lines += [
            "| input | model | set 1 learn | set 2 test | set 2 learn | set 1 test |",
            "|---|---|---|---|---|---|",
        ]
        for k in kinds:
            a, b = results[(k, "train")], results[(k, "cross")]
            lines.append(
                f"| {args.inputs} | {k.upper()} | {fmt([r[1] for r in a])} | {fmt([r[2] for r in a])} | "
                f"{fmt([r[1] for r in b])} | {fmt([r[2] for r in b])} |"
            )
    extra = ridge_lines(results, kinds)
    return "\n".join(lines + ([""] + extra if extra else []))


if __name__ == "__main__":
    sys.exit(main())
