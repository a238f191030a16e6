"""The shipped chapter-3 models (ros2_ws/src/anticipation/models/) and `ch3_models`:
every topology's champion and the anticipation model carry the campaign, run and commit
that made them; `ch3_models --check` reruns a champion's run and compares it bit for bit
(on a tiny campaign here; on the shipped 11-run champions it is an experiment command,
its output in the models README)."""

import json
import subprocess
from pathlib import Path

import numpy as np

from anticipation.models import load_controller
from anticipation.predictor import load_anticipation
from khepera_common.profiles import get_profile
from khepera_experiments import ch3_cli
from khepera_learning.campaign import run_seeds
from khepera_learning.model_io import load_ffnn, load_model, save_ffnn

MODELS = Path(__file__).resolve().parents[1] / "ros2_ws" / "src" / "anticipation" / "models"
THESIS = get_profile("thesis")


def campaign(tmp_path):
    """A tiny ch3_table31 and ch3_anticipation, as the full ones are laid out."""
    assert (
        ch3_cli.table31(
            [
                "--hidden",
                "0",
                "2",
                "--runs",
                "2",
                "--evals",
                "40",
                "--popsize",
                "8",
                "--steps",
                "40",
                "--out",
                str(tmp_path / "t31"),
                "--backend",
                "local:1",
            ]
        )
        == 0
    )
    assert (
        ch3_cli.anticipation(
            [
                "--hidden",
                "0",
                "--reps",
                "2",
                "--iterations",
                "3",
                "--samples",
                "200",
                "--train",
                "150",
                "--out",
                str(tmp_path / "am"),
                "--backend",
                "local:1",
            ]
        )
        == 0
    )
    return tmp_path / "t31", tmp_path / "am" / "anticipation_h0.npz"


def check(dest, *more):
    return subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch3_models", "--check", "--dest", str(dest), *more],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_champions_carry_what_made_them_and_regenerate_bit_for_bit(tmp_path):
    t31, am = campaign(tmp_path)
    dest = tmp_path / "models"
    assert ch3_cli.models(["--from", str(t31), "--am", str(am), "--dest", str(dest)]) == 0
    results = json.loads((t31 / "results.json").read_text())
    for h in (0, 2):
        _net, genome, meta = load_ffnn(dest / f"controller_h{h}.npz")
        k = results["summary"][str(h)]["best_run"]
        assert meta["run"]["index"] == k and meta["best_fitness"] == results["summary"][str(h)]["best"]
        assert meta["run"]["seed"] == run_seeds(31 + h, 2)[k] and meta["campaign"]["seed"] == 31 + h
        assert meta["campaign"]["command"].startswith("ros2 run khepera_experiments ch3_table31 --profile thesis")
        assert meta["commit"] != "unknown" and meta["campaign"]["setting"]["hidden"] == h
    _kind, _arrays, am_meta = load_model(dest / "anticipation_h0.npz")
    assert (
        am_meta["campaign"]["name"] == "am_h0" and am_meta["run"]["seed"] == run_seeds(35, 2)[am_meta["run"]["index"]]
    )
    r = check(dest)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count("same    ") == 2 and "genome identical" in r.stdout
    # One weight changed in the last bit: the check sees it.
    net, genome, meta = load_ffnn(dest / "controller_h2.npz")
    genome[3] = np.nextafter(genome[3], np.inf)
    save_ffnn(
        dest / "controller_h2.npz",
        net,
        genome,
        **{k: v for k, v in meta.items() if k not in ("n_inputs", "hidden", "n_outputs", "out_activation")},
    )
    r = check(dest, "--hidden", "2")
    assert r.returncode == 1 and "DIFFERS controller_h2.npz" in r.stdout and "genome DIFFERENT" in r.stdout


def test_a_file_that_does_not_say_what_made_it_is_one_clear_line(tmp_path):
    net, genome, meta = load_ffnn(MODELS / "controller_h8.npz")
    save_ffnn(tmp_path / "controller_h8.npz", net, genome, in_scale=meta["in_scale"], out_scale=meta["out_scale"])
    r = check(tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "controller_h8.npz: no 'campaign' in its meta" in r.stderr
    r = check(tmp_path / "nothing_here")
    assert r.returncode == 2 and "no controller_h*.npz to check" in r.stderr


def test_the_shipped_models_are_the_11_run_champions():
    for h in (0, 2, 4, 8):
        _net, genome, meta = load_ffnn(MODELS / f"controller_h{h}.npz")
        camp, run = meta["campaign"], meta["run"]
        assert camp["n_runs"] == 11 and camp["seed"] == 31 + h and camp["setting"]["hidden"] == h
        assert camp["setting"]["evals"] == 20_000 and camp["setting"]["ties"] == "stable"
        assert run["seed"] == run_seeds(camp["seed"], 11)[run["index"]]
        assert "--runs 11" in camp["command"] and meta["commit"] != "unknown"
        controller = load_controller(MODELS / f"controller_h{h}.npz")  # what the controller node loads
        assert controller is not None
    _kind, _arrays, am_meta = load_model(MODELS / "anticipation_h0.npz")
    assert am_meta["campaign"]["n_runs"] == 10 and "ch3_anticipation" in am_meta["campaign"]["command"]
    load_anticipation(MODELS / "anticipation_h0.npz", control_period_s=THESIS.control_period_s)
