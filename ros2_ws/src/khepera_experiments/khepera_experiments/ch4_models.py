"""`ros2 run khepera_experiments ch4_models`: ship chapter 4's controllers as model files,
each saying what made it, and check that they regenerate bit for bit.

    ch4_models --from out/ch4/table44 --wander out/ch4/table43      # write the shipped files
    ch4_models --from-key out/ch4/table44_key image_esn_key.npz     # the key-readout image ESN
    ch4_models --from-mpl-auto out/ch4/table44_mpl_auto image_mpl_auto.npz   # the MPL with s chosen
    ch4_models --check                                              # refit each, compare

Shipped (into --to, default lbd_training's models/ folder of this checkout):
  image_esn.npz, image_resn.npz, image_mpl.npz, image_nn.npz   ch4_table44's controllers
      on the 144 camera inputs: of each model's --repetitions fits to demonstration set 1,
      the one with the lowest set-2 error (the demonstrations' validation; no closed-loop
      result chooses);
  image_esn_key.npz   the image ESN with the key readout (ch4_table44 --readout key: one
      output per teacher key, the largest drives; ours, not the thesis' regression readout),
      chosen the same way, from --from-key;
  image_mpl_auto.npz   the MPL with s chosen with the tolerance by cross-validation on key
      accuracy (ch4_table44 --mpl-s auto; ours, not the thesis' s = 4), chosen the same
      way, from --from-mpl-auto;
  wander_esn.npz   ch4_table43's ESN on the IR readings (the same choice, on its test
      demonstration).
Each file is the experiment's own file, with `made_by` added to its meta: the experiment's
command, its --seed (command_seed), the repetition and its train_seed, and the commit the
experiment ran at (the shipping commit is `shipped_at`). --check rebuilds the demonstrations
from those seeds, refits the model with the recorded settings and compares every array.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
from pathlib import Path


from khepera_learning.model_io import META_ARRAY

from .ch3_models import git_commit

EXIT_BAD_INPUT = 2
SHIPPED = {
    "image_esn.npz": ("ch4_table44", "image", "esn"),
    "image_resn.npz": ("ch4_table44", "image", "resn"),
    "image_esn_key.npz": ("ch4_table44_key", "image", "esn"),
    "image_mpl_auto.npz": ("ch4_table44_mplauto", "image", "mpl"),
    "image_mpl.npz": ("ch4_table44", "image", "mpl"),
    "image_nn.npz": ("ch4_table44", "image", "nn"),
    "wander_esn.npz": ("ch4_table43", "ir", "esn"),
}
DEFAULT_TO = Path(__file__).resolve().parents[2] / "lbd_training" / "models"


def _meta(path):
    from khepera_learning.model_io import load_model

    return load_model(path)[2]


def pick(source: Path, experiment: str, inputs: str, kind: str) -> Path:
    """The experiment's controller of `kind` with the lowest test-demonstration error."""
    if experiment == "ch4_table43":
        return source / "models" / f"{kind}.npz"
    experiment = "ch4_table44"
    files = sorted((source / "models").glob(f"{inputs}_{kind}_*.npz"))
    if not files:
        raise FileNotFoundError(f"{source / 'models'}: no {inputs}_{kind}_*.npz (not a ch4_table44 folder)")
    return min(files, key=lambda p: (_meta(p)["test_mse"], int(p.stem.rsplit("_", 1)[1])))


def experiment_args(experiment: str, command: str):
    """The experiment's parsed arguments from its recorded command line."""
    experiment = "ch4_table44" if experiment.startswith("ch4_table44") else experiment
    words = shlex.split(command)
    words = words[words.index(experiment) + 1 :]
    if experiment == "ch4_table44":
        from .ch4_table44 import parse

        return parse(words)
    import argparse as ap_

    ap = ap_.ArgumentParser()
    for name, default in (
        ("--out", "ch4_table43"),
        ("--repetitions", 11),
        ("--iterations", 10_000),
        ("--runs", 11),
        ("--steps", 1000),
        ("--seed", 0),
        ("--scale", 6),
    ):
        ap.add_argument(name, type=type(default), default=default)
    ap.add_argument("--bags", nargs="*")
    return ap.parse_args(words)


def ship(name: str, src: Path, to: Path, commit: str) -> Path:
    from khepera_learning.model_io import read_npz, save_model

    experiment, inputs, kind = SHIPPED[name]
    from khepera_learning.model_io import load_model

    model_kind, _, meta = load_model(src)
    args = experiment_args(experiment, meta["command"])
    arrays = {k: v for k, v in read_npz(src).items() if k != META_ARRAY}
    made_by = dict(
        experiment=experiment.removesuffix("_key").removesuffix("_mplauto"),
        command=meta["command"],
        command_seed=args.seed,
        repetition=meta.get("repetition"),
        train_seed=meta["train_seed"],
        commit=meta["commit"],
        chosen_by="lowest test-demonstration error of the repetitions",
    )
    return save_model(to / name, model_kind, arrays, dict(meta, made_by=made_by, shipped_at=commit))


def refit(name: str, meta: dict, work: Path):
    """The model refitted from what its meta says made it (a model_fitting.Fitted)."""
    from lbd_training.dataset import load_demonstrations, sequences
    from lbd_training.model_fitting import DEFAULTS, fit

    experiment, inputs, kind = SHIPPED[name]
    made = meta["made_by"]
    args = experiment_args(experiment, made["command"])
    settings = dict(DEFAULTS[inputs][kind])
    if experiment.startswith("ch4_table44"):
        from .ch4_table44 import demonstration

        bags = [demonstration(work / f"set1_demo{k + 1}", args, args.seed + k) for k in range(args.demos)]
        if kind == "nn":
            settings["iterations"] = args.iterations
        if getattr(args, "readout", "regression") != "regression" and kind in ("esn", "resn"):
            settings["readout"] = args.readout
        if getattr(args, "mpl_s", "4") == "auto" and kind == "mpl":
            settings["s"] = "auto"
    else:
        from lbd_training.scripted_teacher import demonstration_bag

        from .ch4_table43 import DEMO_STEPS

        bags = [
            demonstration_bag(work / f"demo{k + 1}", s, seed=args.seed + k, scale_index=args.scale - 1)
            for k, s in enumerate(DEMO_STEPS[:-1])
        ]
    if kind in ("esn", "resn"):
        settings.update(washout=0, ridge="auto")
    return fit(kind, *sequences(load_demonstrations(bags, inputs)), made["train_seed"], settings)


def check(path: Path) -> tuple:
    """(same, text): the file's arrays against a refit from its meta, bit for bit."""
    from khepera_learning.model_io import read_npz

    meta = _meta(path)
    if "made_by" not in meta:
        return False, f"{path}: no 'made_by' in its meta (not written by ch4_models): can't be regenerated"
    with tempfile.TemporaryDirectory() as tmp:
        f = refit(path.name, meta, Path(tmp))
        again = f.save(Path(tmp) / path.name, SHIPPED[path.name][1], {})
        a, b = read_npz(path), read_npz(again)
    keys = sorted(k for k in a if k != META_ARRAY)
    same = keys == sorted(k for k in b if k != META_ARRAY) and all(
        a[k].shape == b[k].shape and a[k].tobytes() == b[k].tobytes() for k in keys
    )
    return same, (
        f"{path.name}: `{meta['made_by']['command']}` repetition {meta['made_by']['repetition']} "
        f"(train_seed {meta['made_by']['train_seed']}) -> {'identical' if same else 'DIFFERENT'}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="ch4_models", description="Ship chapter 4's controllers; check them.")
    ap.add_argument("--from", dest="src", help="a ch4_table44 output folder")
    ap.add_argument("--wander", help="a ch4_table43 output folder")
    ap.add_argument("--from-key", dest="src_key", help="a ch4_table44 --readout key output folder")
    ap.add_argument("--from-mpl-auto", dest="src_mpl", help="a ch4_table44 --mpl-s auto output folder")
    ap.add_argument("--to", default=str(DEFAULT_TO), help="where the shipped files go (default: %(default)s)")
    ap.add_argument("--check", action="store_true", help="refit each shipped file and compare, bit for bit")
    ap.add_argument("names", nargs="*", help=f"files to write or check (default all: {', '.join(SHIPPED)})")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    to = Path(args.to)
    bad = [n for n in args.names if n not in SHIPPED]
    if bad:
        print(f"ch4_models: unknown shipped file(s) {', '.join(bad)}; known: {', '.join(SHIPPED)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.check:
        ok = True
        for name in args.names or list(SHIPPED):
            if not (to / name).is_file():
                # a named file must be there; by default the files not shipped (yet) are
                # named and skipped, not a traceback
                print(f"{to / name}: not shipped" + ("" if args.names else " (skipped)"))
                ok &= not args.names
                continue
            same, text = check(to / name)
            print(text)
            ok &= same
        return 0 if ok else 1
    if not (args.src or args.wander or args.src_key or args.src_mpl):
        print(
            "ch4_models: give --from (a ch4_table44 folder) and/or --wander (a ch4_table43 folder), or --check",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    commit = git_commit(Path(__file__).parent)
    try:
        for name in args.names or list(SHIPPED):
            experiment, inputs, kind = SHIPPED[name]
            source = {
                "ch4_table44": args.src,
                "ch4_table44_key": args.src_key,
                "ch4_table44_mplauto": args.src_mpl,
            }.get(experiment, args.wander)
            if source:
                src = pick(Path(source), experiment, inputs, kind)
                print(f"{ship(name, src, to, commit)} <- {src}")
    except (FileNotFoundError, KeyError, ValueError) as exc:
        print(f"ch4_models: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


if __name__ == "__main__":
    sys.exit(main())
