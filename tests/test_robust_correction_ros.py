"""The robust correction mode (anticipation.robust_correction) through the nodes, between
separate processes over DDS: the go-forward robot of Figs. 3.8-3.9 with a loss Algorithm
3.1 as printed cannot undo (-5 speed units on the right wheel; wear on the left wheel
growing to -5 units) ends within one body diameter of the straight path's end when the
correction node runs with mode:=robust. The set-up, the stepping and the warm-up are
tests/test_correction_ros.py's (the sim stepped one control step at a time, so the
outcome never depends on the machine's load); the disturbance is switched on once every
link carries data."""

import subprocess

import numpy as np
import pytest

from test_correction_ros import BODY, model_path, run_go_forward, straight_path_end  # noqa: F401 (fixture)

ROBUST = {"mode": "robust"}
# Wear on the left wheel reaching -5 units 30 s after the sim started (tau 3 s): about
# -1 unit when it is switched on after the warm-up, -3.7 by the far corner.
WEAR_LEFT = {"wear_left": -5.0, "wear_tau_s": 3.0, "wear_time_to_threshold_s": 30.0}


def test_robust_mode_undoes_five_units_lost_on_the_right_wheel(model_path):  # noqa: F811
    poses, states, lagged = run_go_forward(model_path, offset_right=-5.0, corrected=True, correction=ROBUST)
    miss = np.linalg.norm(poses[-1] - straight_path_end())
    assert lagged <= 5, lagged
    assert miss < BODY, (miss, poses[-1])
    a_right = np.array([s.alpha_right for s in states])
    assert abs(a_right[-1] - 5.0) < 0.5 and max(s.alpha_left for s in states) == 0.0, a_right[:10]
    print(f"-5 right: miss {miss * 1000:.1f} mm, alpha_right {a_right[-1]:.2f}, {len(states)} steps")


def test_robust_mode_follows_wear_on_the_left_wheel(model_path):  # noqa: F811
    poses, states, lagged = run_go_forward(model_path, corrected=True, correction=ROBUST, disturbance=WEAR_LEFT)
    miss = np.linalg.norm(poses[-1] - straight_path_end())
    assert lagged <= 5, lagged
    assert miss < BODY, (miss, poses[-1])
    a_left = np.array([s.alpha_left for s in states])
    # It grows with the wear (the thesis mode stops at 1 unit).
    assert a_left[-1] > 3.0 and a_left[-1] > a_left[20] + 1.0, (a_left[20], a_left[-1])
    print(
        f"wear left: miss {miss * 1000:.1f} mm, alpha_left {a_left[20]:.2f} -> {a_left[-1]:.2f}, "
        f"{len(states)} steps"
    )


@pytest.mark.parametrize(
    "params,match",
    [
        ({"mode": "fast"}, "mode"),
        ({"mode": "robust", "alpha_range": 30.0, "speed_limit": 20.0}, "alpha_range"),
        ({"mode": "robust", "heading_gain": 2.0}, "heading_gain"),
    ],
)
def test_a_bad_correction_mode_setting_is_one_line_and_exit_2(params, match):
    args = ["ros2", "run", "anticipation", "correction", "--ros-args"]
    args += sum((["-p", f"{k}:={v}"] for k, v in params.items()), [])
    r = subprocess.run(args, capture_output=True, text=True, timeout=60)
    lines = [ln for ln in (r.stdout + r.stderr).splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and match in lines[0], lines
