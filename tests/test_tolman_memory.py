"""ch5_memory (ch5_memory.py): the labels are where the openings are, the decoder
finds a count that is in its features and not one that is absent."""

import json
import subprocess

import numpy as np
import pytest

from khepera_experiments.ch5_memory import Variant, corridor_runs, decode, main, opening_labels, reservoir_states
from khepera_common.tolman import GATED_COMB, draw_combs


@pytest.fixture(scope="module")
def runs():
    combs = draw_combs(24, seed=3, geometry=GATED_COMB.geometry)
    prox, pose, count = corridor_runs(combs, GATED_COMB.steps, seed=4)
    return combs, prox, pose, count, opening_labels(combs, pose)


def test_the_follower_passes_every_opening_and_the_labels_agree_with_its_counter(runs):
    combs, prox, pose, count, lab = runs
    for m in range(len(combs)):
        assert set(np.unique(lab[m])) == {0, 1, 2, 3, 4}, m  # every opening, in the corridor
        assert (pose[m, :, 1] > -0.01).all()  # it entered no branch
    beside = lab > 0
    assert np.array_equal(count[beside], lab[beside])


def test_the_decoder_reads_a_count_it_is_given_and_not_one_it_is_not(runs):
    combs, prox, pose, count, lab = runs
    tr, te = slice(0, 16), slice(16, None)
    told = np.eye(count.max() + 1)[count]  # the counter itself as features
    assert decode(told[tr], lab[tr], told[te], lab[te], 4)["accuracy"] == 1.0
    noise = np.random.default_rng(0).normal(size=prox.shape)  # nothing about the openings
    assert decode(noise[tr], lab[tr], noise[te], lab[te], 4)["accuracy"] < 0.4


def test_reservoir_states_follow_the_kernels_update(runs):
    _, prox, _, _, _ = runs
    v = Variant("x", n=20)
    x = reservoir_states(prox[:2, :5], v, seed=7)
    from khepera_learning.esn import Reservoir

    res = Reservoir.random(20, density=0.1, spectral_radius=0.9, seed=7)
    s = np.zeros(20)
    for t in range(5):
        s = np.tanh(res.w_in @ (prox[1, t] / 1023) + res.w @ s)
    np.testing.assert_allclose(x[1, 4], s, rtol=0, atol=1e-12)


def test_the_command_writes_its_table(tmp_path):
    out = tmp_path / "mem"
    assert main(["--out", str(out), "--comb", "gated", "--train", "12", "--test", "8", "--reservoirs", "1"]) == 0
    doc = json.loads((out / "memory.json").read_text())
    assert doc["label_check"] == 1.0
    text = (out / "table.md").read_text()
    assert "| thesis: N = 100, ρ 0.9, u/1023 |" in text and "ros2 run khepera_experiments ch5_memory" in text


def test_bad_arguments_are_one_line(tmp_path):
    p = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch5_memory", "--out", str(tmp_path / "m"), "--train", "2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 2 and "--train must be >= 5" in p.stderr and not (tmp_path / "m").exists()
