"""The robust correction mode in the batch engine (khepera_experiments.ch3_validation)
held against the pure core (anticipation.robust_correction.robust_step), and the
disturbance sweep command (ch3_sweep) run as a user runs it."""

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from anticipation.predictor import load_anticipation
from anticipation.robust_correction import RobustState, robust_step
from khepera_common.profiles import get_profile
from khepera_experiments.ch3_sweep import case_list, turning_radius_m, wheel_speeds
from khepera_experiments.ch3_validation import (
    ConstantPolicy,
    CorrectedPolicy,
    calibration_disturbance,
    correction_params,
)
from khepera_batch import BatchEngine
from khepera_batch.runner import rollout
from khepera_common.world import load_world

MODELS = Path(__file__).resolve().parents[1] / "ros2_ws" / "src" / "anticipation" / "models"
PROFILE = get_profile("thesis")


class _Keep:
    record_trajectory = False

    def __call__(self, stats):
        return np.zeros(len(stats.steps_run))


@pytest.mark.parametrize(
    "command,loss,wheel", [((10.0, 10.0), -5.0, "right"), ((20.0, 16.0), -8.0, "left"), ((20.0, 20.0), -3.0, "right")]
)
def test_batch_robust_mode_equals_the_pure_core(command, loss, wheel):
    # The batch engine's loop (CorrectedPolicy, robust mode) against robust_step replayed
    # robot by robot on the same inputs: the error the loop saw each step (observed -
    # predicted, the only input besides the desired command). Saturated commands
    # included ((20, 16) with 8 units lost on the left wheel, (20, 20)).
    n = 4
    am = load_anticipation(MODELS / "anticipation_h0.npz", control_period_s=PROFILE.control_period_s)
    seeds = np.random.default_rng(5).integers(0, 2**63 - 1, n)
    eng = BatchEngine(
        load_world("go_forward"),
        seeds=seeds,
        profile=PROFILE,
        disturbance=calibration_disturbance(wheel, loss),
        terminate_on_contact=True,
    )
    params = correction_params(PROFILE, 1.0, "robust")
    pol = CorrectedPolicy(ConstantPolicy(n, *command), eng, am, params, record=True)
    rollout(eng, pol, 60, _Keep(), profile=PROFILE)
    errors, commands, alphas = np.array(pol.errors), np.array(pol.commands), np.array(pol.alphas)
    assert np.isfinite(errors[1:]).all() and np.abs(alphas[-1]).max() > abs(loss) - 0.6  # it did correct
    for b in range(n):
        state = RobustState()
        for t in range(len(errors)):
            e = errors[t, b]
            state, cmd = robust_step(state, command, None if math.isnan(e) else e, 0.0, params)
            assert cmd == pytest.approx(tuple(commands[t, b]), abs=1e-9), (b, t)
            assert (state.alpha_left, state.alpha_right) == pytest.approx(tuple(alphas[t, b]), abs=1e-9)


def test_turning_radius_of_a_loss_and_the_wheel_speed_measure():
    # Wheels at 20 and 19 units, L = 53 mm: R = 0.053 * 39 / 2; the same ratio at any scale.
    assert turning_radius_m(20, 1, 0.053) == pytest.approx(1.0335)
    assert turning_radius_m(2.5, 1, 0.053) == pytest.approx(turning_radius_m(20, 8, 0.053))
    cmd = np.zeros((4, 3, 2))
    cmd[:, 0] = [20, 5]  # robot 0: right wheel never at the limit
    cmd[:, 1] = [-20, 20]  # robot 1: both at the limit, but it collides at step 2
    cmd[:, 2] = [3, 20]
    s = wheel_speeds(cmd, first_contact=np.array([0, 2, 0]))
    assert s["steps"] == 4 + 2 + 4
    assert s["left_at_limit"] == pytest.approx(6 / 10) and s["right_at_limit"] == pytest.approx(6 / 10)
    assert s["either_at_limit"] == 1.0


def test_the_sweep_has_every_case_once():
    cases = case_list([-1, -5], [-2], ["left", "right"], ["none", "thesis", "robust"])
    names = [c[0] for c in cases]
    assert len(names) == len(set(names)) == 3 + 2 * 2 * 3 + 1 * 2 * 3
    assert ("calib-5_right_robust", "calib", "right", -5.0, "robust") in cases
    assert ("wear-2_left_none", "wear", "left", -2.0, "none") in cases


def _sweep(out, *extra):
    return subprocess.run(
        [
            "ros2",
            "run",
            "khepera_experiments",
            "ch3_sweep",
            "--controllers",
            str(MODELS / "controller_h8.npz"),
            "--runs",
            "6",
            "--steps",
            "40",
            "--losses",
            "-8",
            "--wear",
            "-5",
            "--wheels",
            "right",
            "--out",
            str(out),
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )


def test_the_sweep_command_writes_its_folder_and_resumes(tmp_path):
    out = tmp_path / "sweep"
    r = _sweep(out)
    assert r.returncode == 0, r.stderr
    assert "9 cases to run" in r.stdout
    res = json.loads((out / "results.json").read_text())["summary"]["8"]
    assert set(res) == {
        "none_none",
        "none_thesis",
        "none_robust",
        "calib-8_right_none",
        "calib-8_right_thesis",
        "calib-8_right_robust",
        "wear-5_right_none",
        "wear-5_right_thesis",
        "wear-5_right_robust",
    }
    assert all(s["n"] == 6 for s in res.values())
    # The shipped champion drives a wheel at +-20 nearly all the time (what makes Algorithm
    # 3.1's alpha useless against a loss on that wheel).
    assert res["none_none"]["speeds"]["either_at_limit"] > 0.8
    # alpha: the thesis mode stops at 1 unit, the robust one reaches the loss.
    assert max(res["calib-8_right_thesis"]["alpha_final_median"]) <= 1.0
    assert res["calib-8_right_robust"]["alpha_final_median"][1] > 6.0
    table = (out / "table.md").read_text()
    assert "| loss -8 | right |" in table and "| wear to -5 | right |" in table and "v = 20" in table
    assert (out / "sweep.png").stat().st_size > 10_000
    again = _sweep(out)
    assert again.returncode == 0 and "0 cases to run, 9 from" in again.stdout, again.stdout[-500:]
    # The same champion from a ch3_table31-shaped folder: recognised by its weights.
    from khepera_learning.model_io import load_ffnn

    src = tmp_path / "t31"
    src.mkdir()
    _, genome, _ = load_ffnn(MODELS / "controller_h8.npz")
    np.savez(src / "best_genomes.npz", h8=genome)
    (src / "results.json").write_text(json.dumps(dict(profile=PROFILE.as_dict(), summary={})))
    args = ["--runs", "6", "--steps", "40", "--losses", "-8", "--wear", "-5", "--wheels", "right", "--out", str(out)]
    folder = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch3_sweep", "--from", str(src), *args],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert folder.returncode == 0 and "0 cases to run, 9 from" in folder.stdout, folder.stdout[-500:]


def test_the_shipped_champions_of_every_topology_load():
    # Model files with no hidden layer (h0) and with one (h2-h8), as ch3_models writes them.
    from khepera_experiments.ch3_sweep import load_champions

    files = sorted(MODELS.glob("controller_h*.npz"))
    prof, genomes, sources = load_champions([], files)
    assert prof.name == "thesis" and set(genomes) == {int(f.stem[len("controller_h") :]) for f in files}
    assert 0 in genomes and genomes[0].size == 18  # 8 inputs + bias -> 2 outputs


@pytest.mark.parametrize(
    "args,match",
    [(["--losses", "2"], "negative"), (["--modes", "thesis"], "none"), (["--hidden", "4"], "no controller with")],
)
def test_bad_sweep_input_is_one_line_and_exit_2(tmp_path, args, match):
    r = _sweep(tmp_path / "bad", *args)
    assert r.returncode == 2 and match in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "bad" / "results.json").exists()


def test_ch3_disturbed_runs_the_robust_mode_when_asked(tmp_path):
    # Tables 3.3/3.4's own command with --correction robust, on the shipped champion in a
    # ch3_table31-shaped folder: the mode is recorded and used (the corrected rows' alphas
    # differ from Algorithm 3.1's), the uncorrected rows stay the same.
    from khepera_learning.model_io import load_ffnn

    src = tmp_path / "t31"
    src.mkdir()
    _, genome, _ = load_ffnn(MODELS / "controller_h8.npz")
    np.savez(src / "best_genomes.npz", h8=genome)
    (src / "results.json").write_text(json.dumps(dict(profile=PROFILE.as_dict(), summary={})))
    outs = {}
    for mode in ("thesis", "robust"):
        out = tmp_path / mode
        r = subprocess.run(
            [
                "ros2",
                "run",
                "khepera_experiments",
                "ch3_disturbed",
                "--from",
                str(src),
                "--am",
                str(MODELS / "anticipation_h0.npz"),
                "--runs",
                "5",
                "--steps",
                "40",
                "--wheels",
                "left",
                "--correction",
                mode,
                "--out",
                str(out),
            ],
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert r.returncode == 0, r.stderr
        outs[mode] = json.loads((out / "results.json").read_text())
        assert outs[mode]["correction"] == mode and f"correction {mode}" in (out / "table.md").read_text()
    th, rb = outs["thesis"]["summary"]["8"], outs["robust"]["summary"]["8"]
    assert th["none"] == rb["none"]  # the uncorrected rows do not depend on it
    assert th["calib_left+corr"]["alpha_final_median"] != rb["calib_left+corr"]["alpha_final_median"]
