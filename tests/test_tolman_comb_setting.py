"""Comb settings (khepera_common.tolman.CombSetting): a setting's geometry, T, contact and
success rules reach the episodes, run files carry them, a campaign folder refuses another
comb, ch5_eval takes one, and a bad one is one line and exit 2."""

import json

import numpy as np
import pytest

from khepera_experiments import ch5_eval, ch5_cli as tx
from khepera_experiments.tolman_task import TolmanTask, evaluate, outcomes, semantic
from khepera_batch import FFNN
from khepera_common.tolman import (
    GATED2_COMB,
    GATED_COMB,
    THESIS_COMB,
    Comb,
    CombSetting,
    comb_setting_from_dict,
    draw_combs,
    load_comb_setting,
)

SHORT = CombSetting(name="short", steps=37, contact="end", success="first_branch")


def curving_right():
    """An 8 -> 2 net that ignores its sensors and arcs right: into the branch-side walls."""
    ffnn = FFNN(0)
    g = np.zeros(ffnn.n_weights)
    g[8], g[17] = 1.0, 0.3  # biases: left wheel faster
    return ffnn, g[None]


def test_presets_files_and_round_trip(tmp_path):
    assert load_comb_setting("legacy") is load_comb_setting("thesis") is THESIS_COMB
    assert THESIS_COMB.steps == 200 and THESIS_COMB.contact == "hold" and THESIS_COMB.success == "reach"
    assert comb_setting_from_dict(GATED_COMB.to_dict()) == GATED_COMB
    assert load_comb_setting("gated2") is GATED2_COMB and comb_setting_from_dict(GATED2_COMB.to_dict()) == GATED2_COMB
    # gated2 is gated with d and d' spread wider: the constraints still hold, the draws span them
    g2 = GATED2_COMB.geometry
    assert (g2.d_range_m, g2.dprime_range_m, GATED2_COMB.steps) == ((0.15, 2.25), (0.27, 0.47), 380)
    dp = np.array([c.dprime_m for c in draw_combs(400, seed=2, geometry=g2)])
    assert dp.min() < 0.29 and dp.max() > 0.45
    f = tmp_path / "wide.json"
    f.write_text(json.dumps({"name": "wide", "geometry": {"d_range_m": [0.2, 1.0]}, "steps": 300}))
    s = load_comb_setting(str(f))
    assert s.geometry.d_range_m == (0.2, 1.0) and s.steps == 300 and s.geometry.branch_width_m == 0.14
    assert all(0.2 <= c.d_m <= 1.0 for c in draw_combs(50, seed=1, geometry=s.geometry))


@pytest.mark.parametrize(
    "data, words",
    [
        ({"contact": "bounce"}, "contact must be one of"),
        ({"success": "near"}, "success must be one of"),
        ({"steps": 0}, "steps must be"),
        ({"geometry": {"d_range_m": [0.5, 0.2]}}, "d_range_m"),
        ({"geometry": {"widht": 1}}, "unknown geometry key"),
        ({"T": 3}, "unknown key"),
    ],
)
def test_bad_settings_name_what_is_wrong(tmp_path, data, words):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=words):
        load_comb_setting(str(f))


def test_run_files_carry_the_setting_and_task_from_keeps_it():
    old = {"epochs": 16, "fitness": "fd"}  # a run file from before comb settings
    assert tx.task_from(old).comb == THESIS_COMB
    setting = tx.cell_setting("esn", "fd", 4, 20, 100, comb=GATED_COMB)
    assert setting["task"]["comb"] == GATED_COMB.to_dict()
    task = tx.task_from(json.loads(json.dumps(setting["task"])))
    assert task.comb == GATED_COMB and task.steps == GATED_COMB.steps and task.contact == "end"
    assert "comb" not in tx.cell_setting("esn", "fd", 4, 20, 100)["task"]  # thesis: written as before


def test_the_setting_reaches_the_episodes():
    combs = draw_combs(4, seed=3)
    ffnn, g = curving_right()
    held = evaluate(ffnn, g, combs, 0, TolmanTask(epochs=4).with_comb(CombSetting(steps=37)))
    ended = evaluate(ffnn, g, combs, 0, TolmanTask(epochs=4).with_comb(SHORT))
    assert (held.stats.steps_run == 37).all()
    assert (held.stats.first_contact_step > 0).all() and (held.stats.n_contacts > 1).any()
    # contact 'end': each epoch stops at its first contact
    assert (ended.stats.steps_run == ended.stats.first_contact_step).all() and (ended.stats.steps_run < 37).all()
    assert (ended.stats.n_contacts == 1).all()
    # and the geometry: combs drawn for the task's setting have its d range
    wide = CombSetting(name="w", geometry=GATED_COMB.geometry)
    assert max(c.d_m for c in draw_combs(40, seed=0, geometry=TolmanTask().with_comb(wide).geometry)) > 0.5


def test_first_branch_rule_refuses_a_robot_that_tried_branch_two_first():
    comb = Comb(0.2, 0.3)
    s2, s3 = comb.branch_x()[1] + 0.07, comb.branch_x()[2] + 0.07
    y0, x = comb.start[1], comb.target
    direct = [(0, y0), (s3, y0), (s3, -0.3), tuple(x)]
    via_two = [(0, y0), (s2, y0), (s2, -0.3), (s2, y0), (s3, y0), (s3, -0.3), tuple(x)]
    traj = np.zeros((2, 1, len(via_two), 3))
    traj[0, 0, :, :2] = direct + [tuple(x)] * (len(via_two) - len(direct))
    traj[1, 0, :, :2] = via_two
    reach = outcomes(traj, [comb], "reach")
    first = outcomes(traj, [comb], "first_branch")
    assert reach["success"][:, 0].tolist() == [True, True]
    assert first["success"][:, 0].tolist() == [True, False]
    assert first["first_branch"][:, 0].tolist() == [3, 2]


def test_semantic_under_contact_end_counts_only_what_came_before_the_contact():
    """A robot that crashes stays where it crashed: nothing after counts."""
    combs = draw_combs(6, seed=5)
    ffnn, g = curving_right()
    r = semantic(ffnn, g, combs, 0, TolmanTask().with_comb(SHORT))
    assert r["successes"].tolist() == [0] and (r["first_branch"] >= 0).all()


def _evolve(tmp_path, *extra):
    out = tmp_path / "ff.npz"
    rc = tx.main_evolve(["--out", str(out), "--method", "ff", "--budget", "1", "--k", "2", *extra])
    return rc, out


def test_resume_with_another_comb_is_refused(tmp_path, capsys):
    args = ["--out", str(tmp_path / "t55"), "--cells", "esn-fd", "--runs", "1", "--budget", "1", "--k", "1"]
    assert tx.main_table55(args) == 0
    capsys.readouterr()
    assert tx.main_table55(args + ["--comb", "gated"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "comb" in err[0] and err[0].startswith("ch5_table55:")
    assert tx.main_table55(args + ["--report-only"]) == 0  # its own comb still reports


def test_ch5_eval_and_ch5_evolve_take_a_setting(tmp_path, capsys):
    rc, ctrl = _evolve(tmp_path, "--comb", "gated")
    assert rc == 0
    summary = json.loads(ctrl.with_suffix(".json").read_text())
    assert summary["setting"]["task"]["comb"]["name"] == "gated"
    assert (
        ch5_eval.main(["--controller", str(ctrl), "--seeds", "0:5", "--comb", "gated", "--out", str(tmp_path / "ev")])
        == 0
    )
    res = json.loads((tmp_path / "ev" / "result.json").read_text())
    assert (res["comb"], res["steps"], res["contact"], res["success_rule"]) == (
        "gated",
        GATED_COMB.steps,
        "end",
        "first_branch",
    )
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        ch5_eval.main(["--controller", str(ctrl), "--seeds", "0:5", "--comb", "nosuch"])
    assert e.value.code == 2 and "nosuch" in capsys.readouterr().err


def test_ch5_eval_plots_the_paths_it_scored(tmp_path, capsys):
    """--plot N draws the first N mazes' paths; the trajectories semantic keeps for it are
    the ones it scored (the same outcomes again) and start at the comb's start."""
    ffnn, g = curving_right()
    combs = draw_combs(3, seed=5, geometry=GATED2_COMB.geometry)
    task = TolmanTask().with_comb(GATED2_COMB)
    r = semantic(ffnn, g, combs, 0, task, keep_trajectories=True)
    traj = r.pop("trajectories")
    assert traj.shape == (1, 3, GATED2_COMB.steps + 1, 3)
    np.testing.assert_allclose(traj[0, :, 0], [c.start for c in combs])
    again = outcomes(traj, combs, task.success)
    assert all(np.array_equal(again[k], r[k]) for k in r)
    assert "trajectories" not in semantic(ffnn, g, combs, 0, task)
    rc, made = _evolve(tmp_path, "--comb", "gated2")
    assert rc == 0
    sizes = []
    for n in (1, 3):
        out = tmp_path / f"ev{n}"
        assert (
            ch5_eval.main(
                ["--controller", str(made), "--seeds", "0:4", "--comb", "gated2", "--out", str(out), "--plot", str(n)]
            )
            == 0
        )
        import matplotlib.image

        sizes.append(matplotlib.image.imread(out / "paths.png").shape[0])
    assert sizes[1] > 2 * sizes[0]  # one panel per maze
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        ch5_eval.main(["--controller", str(made), "--seeds", "0:4", "--plot", "2"])
    assert e.value.code == 2 and "--out" in capsys.readouterr().err


def test_a_task_that_left_its_preset_is_no_longer_named_after_it():
    from dataclasses import replace
    from khepera_experiments.tolman_task import TolmanTask
    from khepera_common.tolman import GATED_COMB

    assert TolmanTask().comb.name == "thesis"
    assert TolmanTask().with_comb(GATED_COMB).comb == GATED_COMB
    assert TolmanTask(steps=300).comb.name == "custom"
    assert replace(TolmanTask().with_comb(GATED_COMB), contact="hold").comb.name == "custom"


def test_ch5_eval_breaks_success_and_first_branch_down_by_d(capsys):
    """--by-d BINS: the mazes in quantile bins of d, each maze in exactly one bin, with the
    successes and first branches of its own mazes."""
    combs = draw_combs(9, seed=3, geometry=GATED2_COMB.geometry)
    order = np.argsort([c.d_m for c in combs])
    first = np.zeros(9, dtype=int)
    first[order[:3]], first[order[3:6]], first[order[6:]] = 3, 2, 1  # short d: branch 3; long d: branch 1
    res = {"per_maze_success": list(first == 3), "per_maze_first_branch": list(first)}
    rows = ch5_eval.by_distance(res, combs, 3)
    assert [r["mazes"] for r in rows] == [3, 3, 3]
    assert [r["successes"] for r in rows] == [3, 0, 0]
    assert [(r["first_branch"]["1"], r["first_branch"]["2"], r["first_branch"]["3"]) for r in rows] == [
        (0, 0, 3),
        (0, 3, 0),
        (3, 0, 0),
    ]
    assert rows[0]["d_m"][0] == pytest.approx(min(c.d_m for c in combs), abs=1e-3)
    assert sum(r["mazes"] for r in ch5_eval.by_distance(res, combs, 4)) == 9
    with pytest.raises(SystemExit) as e:
        ch5_eval.main(["--controller", "x.npz", "--seeds", "0:3", "--by-d", "-1"])
    assert e.value.code == 2 and "--by-d" in capsys.readouterr().err
