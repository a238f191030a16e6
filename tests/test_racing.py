"""Racing a generation's epochs (khepera_experiments.racing): the hopeless stop early, the
contenders run every epoch, the parents are those of a full evaluation, and an evolution
run with racing spends its budget in epochs and repeats with its seed."""

import numpy as np
import pytest

from khepera_experiments.racing import race_generation
from khepera_experiments.tolman_task import ESNSetting, TolmanTask, evolve_esn


def noisy_population(means, sd=0.05, epochs=16, seed=0):
    """Per-epoch fitness of candidates with the given true means, fixed per (candidate, epoch),
    and a log of which (candidate, epoch) pairs were asked for."""
    table = np.asarray(means)[:, None] + np.random.default_rng(seed).normal(0, sd, (len(means), epochs))
    asked = []

    def block(idx, epochs_):
        e = np.arange(epochs)[epochs_]
        asked.extend((int(i), int(k)) for i in idx for k in e)
        return table[np.ix_(idx, e)]

    return table, block, asked


def test_the_hopeless_stop_after_the_first_stage_and_the_contenders_run_every_epoch():
    means = [0.1, 0.12, 0.11, 0.13, 0.9, 0.95, 1.0, 0.92]  # four contenders, four hopeless
    table, block, asked = noisy_population(means)
    f, n = race_generation(block, len(means), 16, mu=4, first=4, block=4, z=2.0)
    assert list(n) == [16, 16, 16, 16, 4, 4, 4, 4]
    assert len(asked) == len(set(asked)) == n.sum()  # no epoch run twice
    np.testing.assert_allclose(f[:4], table[:4].mean(axis=1))
    np.testing.assert_allclose(f[4:], table[4:, :4].mean(axis=1))
    full = table.mean(axis=1)
    assert set(np.argsort(f)[:4]) == set(np.argsort(full)[:4])  # the same parents as a full evaluation


def test_equal_candidates_are_never_cut_and_z_0_cuts_on_means_alone():
    _, block, _ = noisy_population([0.5] * 6, sd=0.2)
    _, n = race_generation(block, 6, 12, mu=3)
    assert (n == 12).sum() >= 3  # at least mu contenders go the whole way
    _, block, _ = noisy_population([0.1, 0.2, 0.3, 0.4], sd=0.0)
    _, n = race_generation(block, 4, 12, mu=2, z=0.0)
    assert list(n) == [12, 12, 4, 4]


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(mu=0), "mu must be"),
        (dict(mu=9), "mu must be"),
        (dict(mu=2, first=1), "first >= 2"),
        (dict(mu=2, z=float("nan")), "z >= 0"),
    ],
)
def test_bad_racing_settings_are_refused(kw, match):
    _, block, _ = noisy_population([0.1] * 8)
    with pytest.raises(ValueError, match=match):
        race_generation(block, 8, 16, **kw)


def test_an_evolution_run_with_racing_spends_its_budget_and_repeats_with_its_seed():
    s = ESNSetting(n=20, popsize=8, budget_epochs=400, validation_mazes=4, racing=True)
    task = TolmanTask(epochs=8, steps=60)
    a, b = evolve_esn(s, task, 5), evolve_esn(s, task, 5)
    assert np.array_equal(a["history"], b["history"]) and a["test_successes"] == b["test_successes"]
    used = a["history"][:, 0]
    assert np.all(np.diff(used) >= 8 * 4) and np.all(np.diff(used) <= 8 * 8)  # first stage .. full
    assert 400 - 8 * 4 < used[-1] <= 400  # runs until no first stage fits in the budget
