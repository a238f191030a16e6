"""Evolution on the Tolman comb: same seed -> same run (sep-CMA-ES on ESN readouts, NEAT),
the memory-less control fails on the open randomised comb, K = 2 over-fits where K = 16
does not, campaigns resume and refuse a
folder of another setting, and the semantic evaluation command on controller files
(bad controller / maze files -> one line naming the file, exit 2)."""

import json
import subprocess

import numpy as np
import pytest

from khepera_learning.campaign import CampaignError
from khepera_experiments.ch5_eval import main as eval_main
from khepera_experiments.ch5_cli import cell_setting, run_cell, save_champion
from khepera_experiments.tolman_task import ESNSetting, NEATSetting, TolmanTask, evolve_esn, evolve_neat
from khepera_learning.model_io import save_model
from khepera_common.tolman import Comb, write_comb, write_combs, draw_combs

TINY_TASK = TolmanTask(epochs=2, steps=60)
TINY_ESN = ESNSetting(n=20, popsize=6, budget_epochs=24, validation_mazes=4)


def same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a if k != "wall_s")


def test_same_seed_same_esn_run():
    a, b, c = (evolve_esn(TINY_ESN, TINY_TASK, s) for s in (7, 7, 8))
    assert same(a, b) and not same(a, c)
    assert a["generations"] == 2 and a["popsize"] == 6


def test_same_seed_same_neat_run():
    s = NEATSetting(pop_size=12, budget_epochs=48, validation_mazes=4)
    a, b, c = (evolve_neat(s, TINY_TASK, seed) for seed in (3, 3, 4))
    assert same(a, b) and not same(a, c)
    assert a["generations"] == 2


def test_a_run_counts_the_robot_steps_it_simulates():
    """TINY_TASK holds the robot at a contact (the thesis' comb), so every episode runs all
    T steps: training (generations x lambda x K), each best-so-far test on the validation
    mazes and the champion's test on 100 mazes, T steps each, for ESN and NEAT alike."""
    T = TINY_TASK.steps
    r = evolve_esn(TINY_ESN, TINY_TASK, 7)
    trained = r["generations"] * r["popsize"] * TINY_TASK.epochs
    assert r["robot_steps"] == T * (trained + len(r["tested"]) * TINY_ESN.validation_mazes + 100)
    s = NEATSetting(pop_size=12, budget_epochs=48, validation_mazes=4)
    n = evolve_neat(s, TINY_TASK, 3)
    trained = n["generations"] * s.pop_size * TINY_TASK.epochs
    assert n["robot_steps"] == T * (trained + len(n["tested"]) * s.validation_mazes + 100)


def test_a_feed_forward_controller_evolved_the_same_way_fails_on_the_open_comb():
    """The thesis' opportunism point: with no memory the controller can't tell the third
    branch from the others (d, d' drawn per epoch, the comb open at its end, and T too short
    to visit every branch), so its champion fails on fresh mazes."""
    r = evolve_esn(ESNSetting(feedforward=True, budget_epochs=3000, validation_mazes=30), TolmanTask(epochs=8), 2)
    assert r["n_weights"] == 18
    assert r["test_successes"] <= 35  # of 100 fresh mazes


def test_an_esn_evolved_on_k_2_mazes_over_fits_them_where_k_16_does_not():
    """§5.4.1's K study: with K = 2 epochs per evaluation, evolution fits the two combs of a
    generation (its champion nearly reaches x* on them) but not fresh ones; with K = 16 the
    fitness on its own mazes is what it gets on 100 fresh ones. Same budget in epochs."""
    gap = {}
    for k in (2, 16):
        r = evolve_esn(ESNSetting(n=20, budget_epochs=12_000, validation_mazes=30), TolmanTask(epochs=k), 1)
        gap[k] = (r["champion_fitness"], r["test_fitness"])
    (train2, fresh2), (train16, fresh16) = gap[2], gap[16]
    assert fresh2 > 5 * train2, gap  # over-fitted: measured 0.006 -> 0.33
    assert fresh16 < 1.5 * train16, gap  # generalises: measured 0.28 -> 0.33


@pytest.fixture(scope="module")
def tiny_campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("camp")
    setting = cell_setting("esn", "fd", 2, 20, 24, popsize=6)
    setting["task"]["steps"] = 60
    setting["esn"]["validation_mazes"] = 4
    first = run_cell(out, "esn-fd", setting, 2, seed=5)
    return out, setting, first


def test_a_campaign_resumes_from_its_finished_runs(tiny_campaign):
    out, setting, first = tiny_campaign
    again = run_cell(out, "esn-fd", setting, 2, seed=5)  # loads, runs nothing
    assert [r["best_fitness"] for r in again] == [r["best_fitness"] for r in first]
    assert sorted(p.name for p in (out / "esn-fd" / "controllers").iterdir()) == ["run_000.npz", "run_001.npz"]
    other = dict(setting, task=dict(setting["task"], epochs=4))
    with pytest.raises(CampaignError, match="esn-fd"):
        run_cell(out, "esn-fd", other, 2, seed=5)


def test_eval_command_on_controller_files_and_maze_sets(tiny_campaign, tmp_path, capsys):
    out, _, first = tiny_campaign
    ctrl = out / "esn-fd" / "controllers" / "run_000.npz"
    assert eval_main(["--controller", str(ctrl), "--seeds", "0:6", "--out", str(tmp_path / "r")]) == 0
    line = capsys.readouterr().out
    assert "success" in line and "/6" in line
    write_combs(tmp_path / "mazes", draw_combs(3, seed=1))
    assert eval_main(["--controller", str(ctrl), "--mazes", str(tmp_path / "mazes")]) == 0
    assert "/3" in capsys.readouterr().out
    # several files: each, then the totals of the first-branch breakdown (each line's counts sum to the mazes)
    both = [str(ctrl), str(out / "esn-fd" / "controllers" / "run_001.npz")]
    assert eval_main(["--controller", *both, "--seeds", "0:4", "--out", str(tmp_path / "two")]) == 0
    text = capsys.readouterr().out
    assert text.count("first branch entered") == 3 and "2 controllers: successes" in text
    doc = json.loads((tmp_path / "two" / "result.json").read_text())
    assert sum(doc["first_branch_total"].values()) == 8
    assert [sum(r["first_branch"].values()) for r in doc["controllers"]] == [4, 4]
    # same command through ros2 run, as a user runs it
    p = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch5_eval", "--controller", str(ctrl), "--seeds", "0:2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0 and "/2" in p.stdout, p.stderr


def test_neat_and_feed_forward_controller_files_evaluate(tmp_path, capsys):
    task = TolmanTask(epochs=2, steps=40)
    r = evolve_neat(NEATSetting(pop_size=10, budget_epochs=20, validation_mazes=3), task, 1)
    setting = {"method": "neat", "task": {"epochs": 2, "fitness": "fd"}, "neat": {}}
    save_champion(tmp_path / "neat.npz", setting, r, 1)
    assert eval_main(["--controller", str(tmp_path / "neat.npz"), "--seeds", "0:3"]) == 0
    assert "(neat)" in capsys.readouterr().out
    r = evolve_esn(ESNSetting(feedforward=True, popsize=4, budget_epochs=8, validation_mazes=3), task, 1)
    save_champion(tmp_path / "ff.npz", cell_setting("ff", "fd", 2, 0, 8), r, 1)
    assert eval_main(["--controller", str(tmp_path / "ff.npz"), "--seeds", "0:3"]) == 0
    assert "(ffnn)" in capsys.readouterr().out


def test_an_esn_with_the_readings_in_its_readout_round_trips(tmp_path):
    """--readout-inputs (ours): the readout on [x, u, 1] has 2 (N + 8 + 1) weights, its file
    says so and reloads to the same scores as the run's own test; the thesis' settings
    do not carry the key (their campaign folders are unchanged)."""
    from khepera_experiments.tolman_models import load_controller
    from khepera_common.tolman import draw_combs
    from khepera_experiments.tolman_task import semantic

    task = TolmanTask(epochs=2, steps=40)
    setting = cell_setting("esn", "fd", 2, 20, 8, popsize=4, leak=0.1, readout_inputs=True)
    assert (
        setting["esn"]["readout_inputs"] is True and "readout_inputs" not in cell_setting("esn", "fd", 2, 20, 8)["esn"]
    )
    es = ESNSetting(**dict(setting["esn"], validation_mazes=3))
    r = evolve_esn(es, task, 3)
    assert np.asarray(r["champion_x"]).shape == (2 * (20 + 8 + 1),)
    save_champion(tmp_path / "esn_u.npz", setting, r, 3)
    ctrl = load_controller(tmp_path / "esn_u.npz")
    assert ctrl.meta["readout_inputs"] is True and ctrl.family.readout_inputs and ctrl.family.leak == 0.1
    combs = draw_combs(4, seed=8)
    a = semantic(ctrl.family, ctrl.genome, combs, 2, task)
    from khepera_experiments.tolman_task import esn_controller, run_seeds

    b = semantic(esn_controller(es, run_seeds(3)["reservoir"], task), np.asarray(r["champion_x"])[None], combs, 2, task)
    assert np.array_equal(a["steps"], b["steps"]) and np.array_equal(a["first_branch"], b["first_branch"])
    # a file whose readout does not match its meta is refused, naming the shape
    from khepera_learning.model_io import ModelFileError, load_model

    kind, arrays, meta = load_model(tmp_path / "esn_u.npz")
    save_model(tmp_path / "lie.npz", "esn", arrays, {k: v for k, v in meta.items() if k != "readout_inputs"})
    with pytest.raises(ModelFileError, match=r"'w_out': \(2, 29\), expected \(n_outputs, 21\)"):
        load_controller(tmp_path / "lie.npz")


@pytest.mark.parametrize(
    "bad, words",
    [
        (["--method", "ff", "--readout-inputs"], "--readout-inputs is for --method esn"),
        (["--method", "neat", "--leak", "0.5"], "--leak must be in (0, 1]"),
    ],
)
def test_evolve_refuses_esn_options_on_other_methods(tmp_path, capsys, bad, words):
    from khepera_experiments.ch5_cli import main_evolve

    with pytest.raises(SystemExit) as e:
        main_evolve(["--out", str(tmp_path / "c.npz"), *bad])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and words in err[-1] and not (tmp_path / "c.npz").exists()


def _bad_files(tmp_path, good):
    from khepera_learning.model_io import load_model

    kind, arrays, meta = load_model(good)
    files = {}
    files["missing"] = (tmp_path / "nope.npz", "no such")
    (tmp_path / "text.npz").write_text("hello")
    files["not_npz"] = (tmp_path / "text.npz", "not an npz")
    raw = good.read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    files["truncated"] = (tmp_path / "cut.npz", "truncated or corrupt")
    save_model(
        tmp_path / "mpl.npz",
        "mpl",
        {"features": np.zeros((1, 1), dtype=int), "values": np.zeros((1, 1)), "outputs": np.zeros((1, 2))},
        {"n_inputs": 8, "s": 1},
    )
    files["wrong_kind"] = (tmp_path / "mpl.npz", "expected")
    save_model(tmp_path / "shape.npz", "esn", dict(arrays, w_out=np.zeros((2, 5))), meta)
    files["wrong_shape"] = (tmp_path / "shape.npz", "w_out")
    save_model(tmp_path / "scale.npz", "esn", arrays, dict(meta, out_scale="big"))
    files["bad_meta"] = (tmp_path / "scale.npz", "out_scale")
    save_model(
        tmp_path / "neat.npz",
        "neat",
        {
            "slot_ptr": np.array([0, 12]),
            "in_slot": np.arange(8)[None],
            "out_slot": np.array([[8, 40]]),
            "eval_ptr": np.array([0, 0]),
            "eval_slot": np.zeros(0, int),
            "eval_bias": np.zeros(0),
            "eval_resp": np.zeros(0),
            "link_ptr": np.array([0]),
            "link_src": np.zeros(0, int),
            "link_w": np.zeros(0),
        },
        {"n_inputs": 8, "in_scale": 1 / 1023, "out_scale": 20},
    )
    files["neat_slots"] = (tmp_path / "neat.npz", "out_slot indexes slots")
    return files


def test_bad_controller_files_give_one_line_naming_the_file(tiny_campaign, tmp_path, capsys):
    out, _, _ = tiny_campaign
    good = out / "esn-fd" / "controllers" / "run_000.npz"
    for name, (path, words) in _bad_files(tmp_path, good).items():
        assert eval_main(["--controller", str(path), "--seeds", "0:2"]) == 2, name
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and str(path) in err and words in err, (name, err)


def test_bad_maze_files_give_one_line_naming_the_file(tiny_campaign, tmp_path, capsys):
    out, _, _ = tiny_campaign
    good = out / "esn-fd" / "controllers" / "run_000.npz"
    maze = write_comb(tmp_path / "m.yaml", Comb(0.2, 0.3))
    maze.write_text(maze.read_text().replace("tolman_comb", "something_else"))
    assert eval_main(["--controller", str(good), "--mazes", str(maze)]) == 2
    err = capsys.readouterr().err.strip()
    assert str(maze) in err and "not a Tolman comb" in err
    assert eval_main(["--controller", str(good), "--mazes", str(tmp_path / "none.yaml")]) == 2
    assert "no such file" in capsys.readouterr().err
