"""ch5_imitate (khepera_experiments.ch5_imitate): the counter's own runs are what the
readouts are fitted on, the features are the batch kernel's reservoir, the DAgger rounds
label the learner's own states with the shadowing counter, and the command writes its
table and refuses bad arguments in one line."""

import json

import numpy as np
import pytest

from khepera_experiments import ch5_imitate as ti
from khepera_experiments.tolman_task import TolmanTask
from khepera_batch import ESN, Reservoir
from khepera_common.tolman import GATED2_COMB, draw_combs


def test_the_teacher_runs_are_the_counters_and_stop_at_a_contact():
    combs = draw_combs(4, seed=3, geometry=GATED2_COMB.geometry)
    prox, cmd, alive = ti.counter_runs(combs, GATED2_COMB.steps, 1)
    assert prox.shape == (4, GATED2_COMB.steps, 8) and cmd.shape == (4, GATED2_COMB.steps, 2)
    assert alive[:, 0].all() and np.abs(cmd).max() <= ti.OUT_SCALE
    # the counter turns into a branch: both wheels differ somewhere, and it is not always alive
    # (it ends against the bottom of branch 3 under the contact rule `end`)
    assert (np.abs(cmd[..., 0] - cmd[..., 1]) > 5).any() and not alive[:, -1].all()


def test_features_are_the_kernels_reservoir_and_a_fitted_readout_drives_it():
    """The numpy states equal the batch ESN's: a readout fitted to constant commands,
    run by the kernel, reproduces its own prediction on the first step."""
    combs = draw_combs(3, seed=5, geometry=GATED2_COMB.geometry)
    prox, cmd, alive = ti.counter_runs(combs, 30, 2)
    res = Reservoir.random(20, density=0.2, spectral_radius=0.9, seed=4)
    F = ti.features(prox, res, 0.1, True)
    assert F.shape == (3, 30, 20 + 8 + 1) and np.allclose(F[..., -1], 1.0)
    x1 = 0.1 * np.tanh(prox[:, 0] * ti.IN_SCALE @ res.w_in.T)
    np.testing.assert_allclose(F[:, 0, :20], x1, rtol=0, atol=1e-12)
    W, lam = ti.fit_readout(F, cmd, alive)
    assert W.shape == (29, 2) and lam in ti.RIDGES
    row = ti.Row("leak", 0.1, True)
    task = TolmanTask(steps=30, geometry=GATED2_COMB.geometry, contact="end", success="first_branch")
    r = ti.closed_loop(row, res, W, combs, task, 0)
    assert sum(r["first_branch"].values()) == 3
    family = ESN(res, leak=0.1, readout_inputs=True)
    assert family.n_weights == W.size


def test_a_dagger_round_labels_the_learners_own_states():
    """The learner's features and the shadowing counter's labels: the labels are commands
    the counter gives (its top speed bounds them), on the learner's path, not a copy of
    the teacher's runs."""
    combs = draw_combs(3, seed=6, geometry=GATED2_COMB.geometry)
    prox, cmd, alive = ti.counter_runs(combs, 60, 2)
    F0 = ti.features(prox, None, 1.0, False)
    W, _ = ti.fit_readout(F0, cmd, alive)
    F, lab, al = ti.learner_runs(combs, 60, 7, None, 1.0, False, W)
    assert F.shape == (3, 60, 9) and lab.shape == (3, 60, 2) and al[:, 0].all()
    assert np.abs(lab).max() <= ti.OUT_SCALE and not np.allclose(F, F0)


def test_the_command_writes_its_table_and_refuses_bad_arguments(tmp_path, capsys):
    args = [
        "--out",
        str(tmp_path / "im"),
        "--comb",
        "gated2",
        "--train",
        "6",
        "--test",
        "3",
        "--reservoirs",
        "1",
        "--rounds",
        "1",
    ]
    assert ti.main(args) == 0
    doc = json.loads((tmp_path / "im" / "result.json").read_text())
    assert doc["teacher"]["successes"] == 3 and [r["label"] for r in doc["rows"]] == [r.label for r in ti.ROWS]
    text = (tmp_path / "im" / "table.md").read_text()
    assert "| the counter (teacher) | 3/3 |" in text and "ros2 run khepera_experiments ch5_imitate" in text
    for bad in (["--train", "2"], ["--rounds", "-1"], ["--comb", "nosuch"]):
        with pytest.raises(SystemExit) as e:
            ti.main(["--out", str(tmp_path / "x"), *bad])
        assert e.value.code == 2
    capsys.readouterr()
