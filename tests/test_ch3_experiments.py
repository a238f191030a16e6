"""Chapter-3 experiments (khepera_experiments.ch3_*) on tiny budgets: the same seed gives
the same numbers, the anticipation module learns the heading change, and every
experiment command writes its results folder (table.md beside the thesis, raw data, PNGs)."""

import json
import subprocess

import numpy as np
import pytest

from anticipation.predictor import load_anticipation
from khepera_common.profiles import get_profile
from khepera_experiments import ch3_cli
from khepera_experiments.ch3_anticipation import am_setting, anticipation_model, sample_heading_changes, train_am
from khepera_experiments.ch3_evolution import evolution_setting, evolve_run
from khepera_experiments.ch3_validation import (
    calibration_disturbance,
    evaluate_controller,
    go_forward,
    wear_disturbance,
)
from khepera_learning.model_io import load_ffnn

THESIS = get_profile("thesis")


def test_an_evolution_run_repeats_bit_for_bit_from_its_seed():
    setting = evolution_setting(2, THESIS, evals=60, popsize=10, steps=40)
    a, b = evolve_run(setting, 0, 123), evolve_run(setting, 0, 123)
    assert a["generations"] == 6 and a["evals"] == 60
    np.testing.assert_array_equal(a["best_genome"], b["best_genome"])
    np.testing.assert_array_equal(a["gen_median"], b["gen_median"])
    assert a["best_fitness"] == b["best_fitness"] == a["gen_best_so_far"][-1]
    assert np.all(np.diff(a["gen_best_so_far"]) <= 0)
    c = evolve_run(setting, 0, 124)
    assert not np.array_equal(a["gen_median"], c["gen_median"])


def test_heading_change_samples_follow_the_kinematics():
    cmd, dth = sample_heading_changes(THESIS.with_changes(name="quiet", wheel_sd_units=0.0), 50, seed=4)
    m = THESIS.model()
    expected = (cmd[:, 1] - cmd[:, 0]) * m.speed_unit_m_s * THESIS.control_period_s / m.wheel_base_m
    np.testing.assert_allclose(dth, expected, rtol=0, atol=1e-12)


def test_the_anticipation_module_learns_the_heading_change():
    setting = am_setting(0, THESIS, samples=300, train=240, iterations=15)
    r = train_am(setting, 0, 9)
    assert r["history"][-1] < r["history"][0] and r["test_mse"] < 1e-5
    again = train_am(setting, 0, 9)
    np.testing.assert_array_equal(r["genome"], again["genome"])
    am = anticipation_model(r["genome"], 0, THESIS)
    g = 0.008 * THESIS.control_period_s / 0.053
    pred = am.predict_many(np.array([[10, 10], [0, 10], [10, 0]]))
    np.testing.assert_allclose(pred, [0, 10 * g, -10 * g], atol=0.02 * 10 * g)


def _quick_am(tmp_path):
    r = train_am(am_setting(0, THESIS, samples=300, train=240, iterations=15), 0, 9)
    from khepera_experiments.ch3_anticipation import save_am

    path = save_am(tmp_path / "am.npz", r["genome"], 0, THESIS)
    return load_anticipation(path, control_period_s=THESIS.control_period_s)


def test_correction_undoes_the_go_forward_disturbance(tmp_path):
    """Figs. 3.8/3.9 in the batch engine: -1 unit on the left wheel bends the path to the
    left wall; with the correction (a_s = 1) alpha_left rises to >= 0.5 and the robot ends
    far closer to where the undisturbed one does."""
    am = _quick_am(tmp_path)
    ref = go_forward(THESIS, am, n_runs=3, steps=150, seed=1)
    bent = go_forward(THESIS, am, n_runs=3, steps=150, seed=1, disturbance=calibration_disturbance("left"))
    fixed = go_forward(THESIS, am, n_runs=3, steps=150, seed=1, a_s=1.0, disturbance=calibration_disturbance("left"))
    end = np.median(ref["end_xy"], axis=0)
    d_bent = np.hypot(*(bent["end_xy"] - end).T)
    d_fixed = np.hypot(*(fixed["end_xy"] - end).T)
    assert d_bent.min() > 0.5 and d_fixed.max() < 0.25
    assert (fixed["alpha"][-1, :, 0] >= 0.5).all()


def test_evaluate_controller_same_noise_in_every_case():
    genome = np.zeros(18)
    genome[[8, 17]] = 0.5  # straight ahead, 9 units
    a = evaluate_controller(0, genome, THESIS, n_runs=6, steps=60, seed=3)
    b = evaluate_controller(0, genome, THESIS, n_runs=6, steps=60, seed=3)
    np.testing.assert_array_equal(a["fitness"], b["fitness"])
    w = evaluate_controller(0, genome, THESIS, n_runs=6, steps=60, seed=3, disturbance=wear_disturbance(THESIS, 60))
    assert not np.array_equal(a["fitness"], w["fitness"]) or not np.array_equal(a["first_contact"], w["first_contact"])
    with pytest.raises(ValueError, match="needs an anticipation model"):
        evaluate_controller(0, genome, THESIS, n_runs=2, steps=5, a_s=1.0)


def test_every_experiment_command_writes_its_results_folder(tmp_path):
    t31, t32, am, gf, dist, models = (tmp_path / n for n in ("t31", "t32", "am", "gf", "dist", "models"))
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
                "10",
                "--steps",
                "30",
                "--backend",
                "local:1",
                "--out",
                str(t31),
            ]
        )
        == 0
    )
    assert ch3_cli.table32(["--from", str(t31), "--runs", "8", "--steps", "30", "--out", str(t32)]) == 0
    assert (
        ch3_cli.anticipation(
            [
                "--hidden",
                "0",
                "--reps",
                "2",
                "--iterations",
                "2",
                "--samples",
                "100",
                "--train",
                "80",
                "--backend",
                "local:1",
                "--out",
                str(am),
            ]
        )
        == 0
    )
    amf = am / "anticipation_h0.npz"
    assert ch3_cli.goforward(["--am", str(amf), "--runs", "2", "--steps", "40", "--out", str(gf)]) == 0
    assert (
        ch3_cli.disturbed(
            [
                "--from",
                str(t31),
                "--am",
                str(amf),
                "--runs",
                "4",
                "--steps",
                "30",
                "--wheels",
                "left",
                "--out",
                str(dist),
            ]
        )
        == 0
    )
    assert ch3_cli.models(["--from", str(t31), "--am", str(amf), "--hidden", "2", "--dest", str(models)]) == 0
    for folder, pngs in ((t31, 2), (t32, 0), (am, 1), (gf, 3), (dist, 0)):
        text = (folder / "table.md").read_text()
        assert "thesis" in text and "Profile `thesis`" in text
        assert json.loads((folder / "results.json").read_text())["profile"]["name"] == "thesis"
        assert len(list(folder.glob("*.png"))) == pngs
    assert "0.39" in (t31 / "table.md").read_text() and "86.3 %" in (t32 / "table.md").read_text()
    assert "Table 3.4" in (dist / "table.md").read_text()
    net, genome, meta = load_ffnn(models / "controller_h2.npz", expect_inputs=8)
    assert net.n_weights == genome.size == 24 and meta["out_scale"] == 20.0 and meta["profile"] == "thesis"
    assert load_anticipation(models / "anticipation_h0.npz").out_scale > 0


def test_a_missing_source_folder_is_a_one_line_error(tmp_path):
    """The installed console script: exit 2 and one line naming the file."""
    proc = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch3_table32", "--from", str(tmp_path / "nowhere")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"table32: {tmp_path / 'nowhere' / 'results.json'}: no results of ch3_table31 here (run its command first)"
    ]
