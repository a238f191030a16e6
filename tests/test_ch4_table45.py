"""Table 4.5 (§4.5.2 experiment 2) in ch4_table44: starts about 20 cm from the ball with the
ball on the robot's left, rear and right; the time-to-reach cells; and a tiny whole run."""
import json
import subprocess

import numpy as np
import pytest

from khepera_experiments.ch4_target import T45_BEARINGS, T45_DISTANCE, span
from lbd_recorder.evaluate import ball_starts


@pytest.mark.parametrize("bearing", T45_BEARINGS)
def test_starts_put_the_ball_at_the_asked_bearing_and_distance(bearing):
    ball = (0.52, 0.52)
    for x, y, th in ball_starts(ball, 5, seed=3, distance=(T45_DISTANCE, T45_DISTANCE), bearing_deg=bearing):
        assert np.hypot(ball[0] - x, ball[1] - y) == pytest.approx(T45_DISTANCE)
        rel = np.degrees(np.arctan2(ball[1] - y, ball[0] - x) - th) % 360     # CCW from the heading
        assert abs((rel - bearing + 180) % 360 - 180) < 20                       # ~5 degrees sd of noise


def test_a_cell_is_min_to_max_of_the_reaching_trials():
    assert span([{"reached": False, "time_s": None}] * 3) == "never reach"
    trials = [{"reached": True, "time_s": 12.3}, {"reached": False, "time_s": None}, {"reached": True, "time_s": 7.6}]
    assert span(trials) == "8 s to 12 s (2/3)"


def test_a_tiny_run_writes_table_45_beside_the_thesis(tmp_path):
    out = tmp_path / "t44"
    r = subprocess.run(["ros2", "run", "khepera_experiments", "ch4_table44", "--out", str(out), "--demos", "1",
                        "--demo-steps", "100", "--repetitions", "1", "--trials", "1", "--time-limit", "2",
                        "--t45-reps", "2", "--t45-time-limit", "2"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    report = (out / "report.md").read_text()
    assert "Table 4.5" in report and "| ESN |" in report.split("Table 4.5")[1]
    assert "11 s to 32 s / 7 s to 8 s / 12 s to 19 s" in report
    t45 = json.loads((out / "report.json").read_text())["table45"]
    assert set(t45) == {"mpl", "esn", "resn", "nn"}
    for cols in t45.values():
        assert list(cols) == [str(b) for b in T45_BEARINGS] and all(len(c) == 2 for c in cols.values())
