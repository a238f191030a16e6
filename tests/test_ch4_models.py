"""Chapter 4's shipped controllers (lbd_training/models, written by `ch4_models`): each file
loads where it is meant to be used (the controller node's loader, `lbd_training evaluate`),
says what made it (command, seeds, commit), is installed with the package, and the image
ESN reaches the ball in closed loop from experiment-1 starts."""

import json
import subprocess
from pathlib import Path

import pytest

from anticipation.models import load_controller
from khepera_experiments.ch4_models import DEFAULT_TO, SHIPPED
from khepera_learning.model_io import load_model
from lbd_training.evaluate import load_predictor

MODELS = Path(__file__).resolve().parents[1] / "ros2_ws" / "src" / "lbd_training" / "models"
# The image ESN runs from the first 3 experiment-1 starts of --seed 0 (the same trials as in
# ch4_table44's experiment 1, noise seed = start index); it reached the ball from starts 0
# and 2 there (8 of its 11 starts; start 1 is one it misses).
E1_TRIALS = 3
REACHED = (0, 2)


SHIPPED_FILES = sorted(p.name for p in MODELS.glob("*.npz"))


def test_the_chapters_controllers_are_shipped_and_nothing_else():
    assert {"image_esn.npz", "image_resn.npz", "image_mpl.npz", "wander_esn.npz"} <= set(SHIPPED_FILES)
    assert set(SHIPPED_FILES) <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED_FILES)
def test_each_shipped_file_loads_and_says_what_made_it(name):
    path = MODELS / name
    experiment, inputs, kind = SHIPPED[name]
    _, _, meta = load_model(path)
    made = meta["made_by"]
    # the key-readout and s-chosen files: ch4_table44 --readout key / --mpl-s auto
    experiment = experiment.removesuffix("_key").removesuffix("_mplauto")
    assert made["experiment"] == experiment and made["command"].startswith(f"ros2 run khepera_experiments {experiment}")
    assert "/work" not in made["command"] and "/tmp" not in made["command"]  # a command anyone can rerun
    assert isinstance(made["command_seed"], int) and isinstance(made["train_seed"], int)
    assert len(made["commit"].split("+")[0]) == 40 and meta["inputs"] == inputs
    assert meta["trained_kind"] == kind
    loaded_kind, *_ = load_predictor(path, inputs)  # what evaluate and the trainer's tools load
    assert loaded_kind == {"esn": "esn", "resn": "esn", "nn": "ffnn", "mpl": "mpl"}[kind]
    if kind != "mpl":  # the controller node runs FFNN and ESN files
        ctl = load_controller(path)
        assert ctl.inputs == inputs


def test_the_files_are_the_ones_ch4_models_writes_by_default_and_are_installed():
    assert DEFAULT_TO == MODELS
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory("lbd_training")) / "models"
    for name in SHIPPED_FILES:
        assert (share / name).read_bytes() == (MODELS / name).read_bytes()


@pytest.mark.parametrize("name", ["image_esn.npz", "image_esn_key.npz"])
def test_the_image_esn_reaches_the_ball_from_experiment_1_starts(tmp_path, name):
    out = tmp_path / "e1.json"
    done = subprocess.run(
        [
            "ros2",
            "run",
            "lbd_training",
            "evaluate",
            "--model",
            str(MODELS / name),
            "--starts",
            "experiment1",
            "--seed",
            "0",
            "--trials",
            str(E1_TRIALS),
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    (trials,) = json.loads(out.read_text())["find_ball"]["groups"].values()
    reached = range(E1_TRIALS) if name == "image_esn_key.npz" else REACHED  # the key readout: every start
    assert len(trials) == E1_TRIALS and all(trials[k]["reached"] for k in reached), trials


def test_ch4_models_refuses_an_unknown_file_in_one_line():
    done = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch4_models", "--check", "nosuch.npz"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1 and "nosuch.npz" in done.stderr


def test_ch4_models_check_names_a_missing_file_and_skips_unshipped_ones_by_default(tmp_path):
    """--check refits what is shipped; a file that is not there is a line, not a traceback:
    skipped by default (exit 0: nothing shipped is different), a failure when named."""
    done = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch4_models", "--check", "--to", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("not shipped (skipped)") == len(SHIPPED) and "Traceback" not in done.stderr
    named = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch4_models", "--check", "--to", str(tmp_path), "image_nn.npz"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert named.returncode == 1 and "image_nn.npz: not shipped" in named.stdout and "Traceback" not in named.stderr
