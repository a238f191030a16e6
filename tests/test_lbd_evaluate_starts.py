"""`lbd_training evaluate --starts experiment1|table45|FILE --seed N`: the find-the-ball
closed loop of §4.5.2 from the command line, on the start sets ch4_table44 draws (the same
starts for the same seed), with bad start sets refused in one line before any work."""

import json
import subprocess

import numpy as np
import pytest

from khepera_learning.esn import ESNModel, Reservoir
from lbd_training.evaluate import BALL_XY, T45_BEARINGS, T45_DISTANCE, ball_starts, find_ball_trial


def run(*args):
    return subprocess.run(
        ["ros2", "run", "lbd_training", "evaluate", *map(str, args)], capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def image_model(tmp_path_factory):
    """A camera ESN whose readout turns left and drives forward (tanh outputs (0.1, 0.3))."""
    path = tmp_path_factory.mktemp("m") / "img_esn.npz"
    res = Reservoir.random(40, 0.05, 0.8, n_inputs=144, seed=3)
    w_out = np.zeros((2, 41))
    w_out[:, -1] = np.arctanh([0.1, 0.3])
    ESNModel(res, w_out, warmup=10).save(
        path, inputs="image", in_scale=1.0, in_offset=0.0, out_scale=20.0, integer_outputs=True
    )
    return path


def test_experiment1_starts_are_ch4s_and_the_trials_are_find_ball_trials(tmp_path, image_model):
    done = run(
        "--model",
        image_model,
        "--starts",
        "experiment1",
        "--seed",
        7,
        "--trials",
        2,
        "--time-limit",
        1.5,
        "--json",
        tmp_path / "e1.json",
    )
    assert done.returncode == 0, done.stderr
    r = json.loads((tmp_path / "e1.json").read_text())["find_ball"]
    (trials,) = r["groups"].values()
    want = ball_starts(BALL_XY, 2, 7)  # what ch4_table44 --seed 7 draws
    assert [t["start"] for t in trials] == [list(s) for s in want]
    for k, (t, s) in enumerate(zip(trials, want)):
        ref = find_ball_trial(image_model, "image", s, BALL_XY, 1.5, seed=k)
        assert {key: t[key] for key in ref} == ref
    assert "experiment 1: reached" in done.stdout
    # another seed, other starts
    other = run(
        "--model",
        image_model,
        "--starts",
        "experiment1",
        "--seed",
        8,
        "--trials",
        2,
        "--time-limit",
        0.2,
        "--json",
        tmp_path / "e2.json",
    )
    groups8 = json.loads((tmp_path / "e2.json").read_text())["find_ball"]["groups"]
    starts8 = [t["start"] for t in groups8["experiment 1"]]
    assert other.returncode == 0 and starts8 != [t["start"] for t in trials]


def test_table45_has_the_three_orientations_at_20_cm(tmp_path, image_model):
    done = run(
        "--model", image_model, "--starts", "table45", "--trials", 1, "--time-limit", 0.2, "--json", tmp_path / "t.json"
    )
    assert done.returncode == 0, done.stderr
    groups = json.loads((tmp_path / "t.json").read_text())["find_ball"]["groups"]
    assert list(groups) == [f"ball {b:g} deg" for b in T45_BEARINGS]
    for j, (b, trials) in enumerate(zip(T45_BEARINGS, groups.values())):
        (t,) = trials
        x, y, _ = t["start"]
        assert np.hypot(BALL_XY[0] - x, BALL_XY[1] - y) == pytest.approx(T45_DISTANCE)
        assert t["start"] == list(ball_starts(BALL_XY, 1, 1000 + j, distance=(T45_DISTANCE,) * 2, bearing_deg=b)[0])


def test_a_start_file_is_used_and_bad_ones_are_one_line(tmp_path, image_model):
    f = tmp_path / "starts.json"
    f.write_text(json.dumps({"ball": [0.5, 0.5], "starts": [[0.3, 0.5, 0.0], [0.7, 0.5, 3.1]]}))
    done = run("--model", image_model, "--starts", f, "--time-limit", 0.2, "--json", tmp_path / "f.json")
    assert done.returncode == 0, done.stderr
    r = json.loads((tmp_path / "f.json").read_text())["find_ball"]
    assert r["ball"] == [0.5, 0.5] and [t["start"] for t in r["groups"]["file"]] == [[0.3, 0.5, 0.0], [0.7, 0.5, 3.1]]
    bad = tmp_path / "bad.json"
    for text, words in (
        ('{"ball": [0.5], "starts": [[0, 0, 0]]}', 'needs "ball" [x, y]'),
        ("not json", "not a start file"),
        ('{"ball": [0.5, 0.5], "starts": [[0, 0, NaN]]}', "finite numbers"),
    ):
        bad.write_text(text)
        done = run("--model", image_model, "--starts", bad, "--json", tmp_path / "never.json")
        assert done.returncode == 2 and "Traceback" not in done.stderr
        line = done.stderr.strip().splitlines()[-1]
        assert line.startswith("evaluate: --starts") and words in line, line
        assert not (tmp_path / "never.json").exists()
    done = run("--model", image_model, "--starts", "experiment2")
    assert done.returncode == 2 and "not experiment1, table45 or a start file" in done.stderr
    # an IR model cannot look for the ball
    ir = tmp_path / "ir.npz"
    ESNModel(Reservoir.random(10, 0.1, 0.9, seed=1), np.zeros((2, 11))).save(ir)
    done = run("--model", ir, "--starts", "experiment1")
    assert done.returncode == 2 and "runs camera models" in done.stderr.splitlines()[-1]
