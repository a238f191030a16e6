"""khepera_learning.cmaes: pycma ask/tell wrapper, CMA-ES and sep-CMA-ES, seeds, budget, statistics."""

import numpy as np
import pytest

from khepera_learning.cmaes import STAT_KEYS, make_es, minimise

ROT = np.linalg.qr(np.random.default_rng(0).normal(size=(6, 6)))[0]


def ellipsoid(X):
    """A rotated ill-conditioned quadratic: its optimum at 0.3 in every coordinate."""
    Z = (np.atleast_2d(X) - 0.3) @ ROT.T
    return np.sum(Z**2 * np.logspace(0, 3, 6), axis=1)


def run(seed, diagonal=False, **kw):
    es = make_es(np.zeros(6), 0.5, popsize=12, seed=seed, diagonal=diagonal, max_evals=1200, **kw)
    return minimise(ellipsoid, es)


@pytest.mark.parametrize("diagonal", [False, True])
def test_same_seed_same_trajectory_whatever_else_draws_numbers(diagonal):
    a = run(3, diagonal)
    np.random.seed(1)
    np.random.rand(50)  # global numpy state must not matter
    b = run(3, diagonal)
    for k in STAT_KEYS:
        np.testing.assert_array_equal(a.stats()[k], b.stats()[k])
    np.testing.assert_array_equal(a.best_x, b.best_x)
    c = run(4, diagonal)
    assert not np.array_equal(a.stats()["best"], c.stats()["best"])


def test_budget_population_and_statistics():
    es = run(5)
    st = es.stats()
    assert es.stop() and es.evaluations == 1200 and es.generation == 100 and es.popsize == 12
    assert list(st["evaluations"][:3]) == [12, 24, 36] and len(st["best"]) == 100
    assert np.all(st["best"] <= st["q1"]) and np.all(st["q1"] <= st["median"]) and np.all(st["median"] <= st["q3"])
    assert np.all(np.diff(st["best_so_far"]) <= 0) and st["best_so_far"][-1] == es.best_f
    assert es.best_f == pytest.approx(ellipsoid(es.best_x)[0])
    assert es.best_f < 1e-3  # it optimises


def test_sep_mode_keeps_a_diagonal_covariance():
    full, sep = run(6), run(6, diagonal=True)
    off = ~np.eye(6, dtype=bool)
    assert np.all(sep.covariance()[off] == 0)
    assert np.abs(full.covariance()[off]).max() > 1e-3 * np.abs(np.diag(full.covariance())).max()
    assert sep.best_f < ellipsoid(np.zeros(6))[0]


def test_bounds_hold_and_no_early_stop():
    es = make_es(np.zeros(3), 2.0, popsize=8, seed=7, bounds=(-0.5, 0.5), max_evals=400)

    def flat(X):  # pycma would stop on flat fitness
        return np.ones(len(X))

    while not es.stop():
        X = es.ask()
        assert X.min() >= -0.5 and X.max() <= 0.5
        es.tell(X, flat(X))
    assert es.evaluations == 400


def test_bad_arguments():
    with pytest.raises(ValueError, match="sigma0"):
        make_es(np.zeros(3), 0)
    es = make_es(np.zeros(3), 1.0, popsize=4, seed=0)
    with pytest.raises(RuntimeError, match="ask"):
        es.tell(np.zeros((4, 3)), np.zeros(4))
    X = es.ask()
    with pytest.raises(ValueError, match=r"tell needs X \(4, 3\)"):
        es.tell(X[:3], np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        es.tell(X, [0, 1, np.nan, 2])


def test_stable_ties_rank_equal_values_in_the_order_asked():
    from khepera_learning.cmaes import stable_ranks

    np.testing.assert_array_equal(stable_ranks(np.array([0.5, 0.25, 0.5, 0.25, 0.75])), [2, 0, 3, 1, 4])

    def counted(X):  # many equal values, as a count
        return np.round(ellipsoid(X), 0)

    es = minimise(counted, make_es(np.zeros(6), 0.5, popsize=12, seed=8, max_evals=600, ties="stable"))
    st = es.stats()
    assert es.best_f == st["best"].min() == st["best_so_far"][-1] < counted(np.zeros((1, 6)))[0]
    assert counted(es.best_x[None])[0] == es.best_f
    again = minimise(counted, make_es(np.zeros(6), 0.5, popsize=12, seed=8, max_evals=600, ties="stable"))
    np.testing.assert_array_equal(es.mean, again.mean)
    with pytest.raises(ValueError, match="ties"):
        make_es(np.zeros(3), 1.0, ties="random")
    with pytest.raises(ValueError, match="early_stop"):
        make_es(np.zeros(3), 1.0, ties="stable", early_stop=True)
