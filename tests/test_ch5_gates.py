"""The validity gates (khepera_experiments.ch5_gates) on a few combs: on the chosen comb
setting the distance rule and the clock stay within the gate's bound and the counter
passes; on the thesis comb both rules get through (a comb setting that lets them through
fails here). The command writes its table, and refuses bad arguments in one line."""

import json

import pytest

from khepera_experiments import ch5_gates
from khepera_experiments.tolman_models import load_controller
from khepera_experiments.tolman_rules import Rule
from khepera_common.tolman import GATED2_COMB, GATED_COMB, THESIS_COMB, draw_combs

N_COMBS = 40


@pytest.fixture(autouse=True, scope="module")
def one_numba_thread():
    """The rules step the engine from Python, one short parallel step at a time: on a busy
    2-core machine waking a second thread costs more than the step (ch5_gates --threads)."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


BOUND = ch5_gates.BOUND_PERCENT / 100


def best_fraction(comb, kind, seed=11):
    """The best rule of a coarse sweep (the gate's own range) on N_COMBS combs."""
    rules = ch5_gates.sweeps(comb, 0.08, 8)[kind]
    combs = draw_combs(N_COMBS, seed=seed, geometry=comb.geometry)
    return ch5_gates.run_rules(rules, combs, comb, seed)["successes"].max() / N_COMBS


@pytest.mark.parametrize("kind", ["distance", "clock"])
def test_rules_without_a_count_fail_the_chosen_combs_and_solve_the_thesis_comb(kind):
    assert best_fraction(GATED_COMB, kind) <= BOUND
    assert best_fraction(GATED2_COMB, kind) <= BOUND
    assert best_fraction(THESIS_COMB, kind) >= 0.9


def test_the_counter_solves_every_preset():
    for comb in (GATED2_COMB, GATED_COMB, THESIS_COMB):
        combs = draw_combs(N_COMBS, seed=4, geometry=comb.geometry)
        r = ch5_gates.run_rules([Rule("count"), Rule("reactive")], combs, comb, 4)
        assert r["successes"][0] >= N_COMBS - 1
        assert r["successes"][1] == 0 and (r["first_branch"][1] == 1).mean() > 0.9  # the follower takes branch 1


def test_the_command_writes_its_table_and_refuses_bad_arguments(tmp_path, capsys):
    args = [
        "--comb",
        "thesis",
        "--out",
        str(tmp_path),
        "--test-combs",
        "6",
        "--fresh-combs",
        "8",
        "--distance-step",
        "0.4",
        "--clock-step",
        "50",
        "--ff-seeds",
        "none",
    ]
    assert ch5_gates.main(args) == 0
    doc = json.loads((tmp_path / "thesis" / "gates.json").read_text())
    assert doc["comb"]["name"] == "thesis" and set(doc["gates"]) == {"distance", "clock", "reactive", "count"}
    text = (tmp_path / "thesis" / "table.md").read_text()
    assert "    ros2 run khepera_experiments ch5_gates --comb thesis" in text and str(tmp_path) not in text
    assert doc["verdict"]["count"][2] is True
    assert "**The setting is not valid.**" in text  # the rules get through the thesis comb
    # a part run later adds its gates to the same table (here: the counter again, replaced)
    assert ch5_gates.main(args[:-2] + ["--gates", "count"]) == 0
    again = json.loads((tmp_path / "thesis" / "gates.json").read_text())
    assert set(again["gates"]) == set(doc["gates"]) and len(again["commands"]) == 2
    assert again["gates"]["distance"] == doc["gates"]["distance"]
    for bad in (
        ["--comb", "nosuch"],
        ["--ff-seeds", "a,b"],
        ["--ff-seeds", "3:1"],
        ["--test-combs", "0"],
        ["--gates", "walls"],
    ):
        with pytest.raises(SystemExit) as e:
            ch5_gates.main(bad + ["--out", str(tmp_path)])
        assert e.value.code == 2
        assert len(capsys.readouterr().err.strip().splitlines()[-1:]) == 1


def test_the_feed_forward_gates_run_both_fitnesses_and_parts_merge_by_seed(tmp_path):
    """Gate (4) for F_d and F_i: one champion file per seed, and a later part adds its
    seeds (a seed run again replaces its run). Default: a chapter cell's 16 seeds."""
    args = [
        "--comb",
        "gated2",
        "--out",
        str(tmp_path),
        "--test-combs",
        "3",
        "--fresh-combs",
        "3",
        "--ff-budget",
        "2",
        "--k",
        "1",
    ]
    assert ch5_gates.main(args + ["--gates", "ff,ff_fi", "--ff-seeds", "0:2"]) == 0
    doc = json.loads((tmp_path / "gated2" / "gates.json").read_text())
    assert [r["seed"] for r in doc["gates"]["ff_fi"]["runs"]] == [0, 1] and set(doc["gates"]) == {"ff", "ff_fi"}
    assert all((tmp_path / "gated2" / f).is_file() for f in ("ff_seed1.npz", "ff_fi_seed1.npz"))
    fi = load_controller(tmp_path / "gated2" / "ff_fi_seed0.npz").meta
    assert (fi["fitness"], fi["comb"], fi["run_seed"]) == ("fi", "gated2", 0)
    assert ch5_gates.main(args + ["--gates", "ff_fi", "--ff-seeds", "2,1"]) == 0
    again = json.loads((tmp_path / "gated2" / "gates.json").read_text())
    assert [r["seed"] for r in again["gates"]["ff_fi"]["runs"]] == [0, 1, 2]
    assert again["gates"]["ff"] == doc["gates"]["ff"]
    text = (tmp_path / "gated2" / "table.md").read_text()
    assert "feed-forward F_i runs, 3 seeds" in text and "(4) feed-forward net, F_d" in text
    assert ch5_gates._seeds(None, ch5_gates.FF_SEEDS) == list(range(16))
