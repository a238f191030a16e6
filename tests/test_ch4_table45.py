"""Table 4.5 (§4.5.2 experiment 2) in ch4_table44: starts about 20 cm from the ball with the
ball on the robot's left, rear and right; the time-to-reach cells; and a tiny whole run,
whose experiment 1 takes every repetition's controller of every model (§4.5.2: 11 trials on
11 controllers) and whose Table 4.5 covers every model."""

import json
import subprocess

import numpy as np
import pytest

from khepera_experiments.ch4_table44 import ROWS, T45_BEARINGS, T45_DISTANCE, span
from khepera_learning.model_io import load_model
from lbd_training.evaluate import ball_starts


@pytest.mark.parametrize("bearing", T45_BEARINGS)
def test_starts_put_the_ball_at_the_asked_bearing_and_distance(bearing):
    ball = (0.52, 0.52)
    for x, y, th in ball_starts(ball, 5, seed=3, distance=(T45_DISTANCE, T45_DISTANCE), bearing_deg=bearing):
        assert np.hypot(ball[0] - x, ball[1] - y) == pytest.approx(T45_DISTANCE)
        rel = np.degrees(np.arctan2(ball[1] - y, ball[0] - x) - th) % 360  # CCW from the heading
        assert abs((rel - bearing + 180) % 360 - 180) < 20  # ~5 degrees sd of noise


def test_a_cell_is_min_to_max_of_the_reaching_trials():
    assert span([{"reached": False, "time_s": None}] * 3) == "never reach"
    trials = [{"reached": True, "time_s": 12.3}, {"reached": False, "time_s": None}, {"reached": True, "time_s": 7.6}]
    assert span(trials) == "8 s to 12 s (2/3)"


def test_a_tiny_run_writes_experiment_1_and_table_45_for_every_model(tmp_path):
    out = tmp_path / "t44"
    args = [
        "--out",
        str(out),
        "--demos",
        "1",
        "--demo-steps",
        "100",
        "--repetitions",
        "2",
        "--iterations",
        "5",
        "--trials",
        "2",
        "--time-limit",
        "1",
        "--t45-reps",
        "2",
        "--t45-time-limit",
        "1",
        "--jobs",
        "2",
    ]
    r = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch4_table44", *args], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stderr[-2000:]
    report = (out / "report.md").read_text()
    assert "Table 4.5" in report and "| image ESN |" in report.split("Table 4.5")[1]
    assert "11 s to 32 s / 7 s to 8 s / 12 s to 19 s" in report
    assert "ch4_table44 --out" in report.splitlines()[0] and "wall time" in report.splitlines()[0]
    doc = json.loads((out / "report.json").read_text())
    names = {f"{i}/{k}" for i, k in ROWS}
    # experiment 1: both repetitions' controllers of every model, each from both starts
    assert set(doc["experiment1"]) == names
    assert all(len(c) == 2 and all(len(t) == 2 for t in c) for c in doc["experiment1"].values())
    assert set(doc["table45"]) == names
    for cols in doc["table45"].values():
        assert list(cols) == [str(b) for b in T45_BEARINGS] and all(len(c) == 2 for c in cols.values())
    # each controller file says what made it
    _, _, meta = load_model(out / "models" / "image_esn_1.npz")
    assert meta["command"].startswith("ros2 run khepera_experiments ch4_table44 --out") and meta["repetition"] == 1
    assert meta["command_seed"] == 0 and meta["commit"] and meta["ridge_selection"]
    assert (out / "trajectories.png").stat().st_size > 0 and (out / "outputs.png").stat().st_size > 0
