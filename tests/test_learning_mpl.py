"""MPL (§2.2.4): one conjunctive rule of s random features per example; matching by bins; the vote."""

import numpy as np
import pytest

from khepera_learning.model_io import ModelFileError, load_model, save_model
from khepera_learning.mpl import MPLModel, fit_mpl


def test_one_rule_of_s_distinct_features_per_example():
    X = np.random.default_rng(0).uniform(0, 1, (50, 144))
    Y = np.random.default_rng(1).uniform(-1, 1, (50, 2))
    m = fit_mpl(X, Y, s=4, seed=2)
    assert m.features.shape == (50, 4) and m.n_rules == 50
    assert all(len(set(row)) == 4 for row in m.features)
    np.testing.assert_array_equal(m.values, np.floor(X[np.arange(50)[:, None], m.features] / 0.1))
    np.testing.assert_array_equal(fit_mpl(X, Y, s=4, seed=2).features, m.features)  # same seed
    np.testing.assert_allclose(m.predict(X), Y)  # every training example matches its own rule...


def test_vote_mean_is_the_mean_of_matching_rules_and_nearest_when_none_match():
    # two inputs; rules on feature 0 only (s = 1), bins of width 0.5
    m = MPLModel(
        features=[[0], [0], [0]],
        values=[[0], [0], [1]],
        outputs=[[1.0], [3.0], [10.0]],
        n_inputs=2,
        tolerance=0.5,
        vote="mean",
    )
    np.testing.assert_allclose(m.predict([[0.2, 9.0]]), [[2.0]])  # rules 0 and 1 match: mean
    np.testing.assert_allclose(m.predict([[0.7, 9.0]]), [[10.0]])  # rule 2 only
    two = MPLModel(
        features=[[0, 1], [0, 1]],
        values=[[0, 0], [1, 1]],
        outputs=[[1.0], [5.0]],
        n_inputs=2,
        tolerance=0.5,
        vote="mean",
    )
    np.testing.assert_allclose(two.predict([[0.1, 0.6]]), [[3.0]])  # no match: both at distance 1
    np.testing.assert_allclose(two.predict([[0.6, 2.0]]), [[5.0]])  # nearest: rule 1 (distance 1 vs 2)
    zero = MPLModel(two.features, two.values, two.outputs, 2, 0.5, no_match="zero", vote="mean")
    np.testing.assert_allclose(zero.predict([[0.1, 0.6], [0.7, 0.9]]), [[0.0], [5.0]])


def test_the_majority_vote_answers_with_a_command_the_teacher_gave():
    """The keyboard teacher gives a few distinct commands. Where the matching rules are
    split between two of them, the mean vote made a command the teacher never gave (a
    blend of "left" and "forward": the wide arc that never found the ball); the default
    vote answers with the command most matching rules give."""
    left, forward = np.array([4.0, 8.0]) / 20, np.array([12.0, 12.0]) / 20
    m = MPLModel(
        features=[[0], [0], [0], [1]],
        values=[[0], [0], [0], [0]],
        outputs=[left, left, forward, forward],
        n_inputs=2,
        tolerance=0.5,
    )
    assert m.vote == "majority"
    np.testing.assert_array_equal(m.predict([[0.1, 0.9]]), [left])  # 2 left votes, 1 forward
    np.testing.assert_array_equal(m.predict([[0.1, 0.1]]), [left])  # a 2-2 tie: the first in sorted order
    np.testing.assert_array_equal(m.predict([[0.9, 0.1]]), [forward])  # rule 3 alone
    # on data whose inputs do not tell the two commands apart, every answer is one of them
    rng = np.random.default_rng(7)
    X = np.concatenate([np.full((60, 6), 0.5), rng.uniform(0, 1, (60, 2))], axis=1)
    Y = np.where(rng.random(60)[:, None] < 0.6, left, forward)
    got = fit_mpl(X, Y, s=2, seed=8).predict(rng.uniform(0, 1, (200, 8)))
    assert all(np.array_equal(g, left) or np.array_equal(g, forward) for g in got)
    (blend,) = fit_mpl(X, Y, s=2, seed=8, vote="mean").predict(X[:1])  # the mean vote: neither
    assert not np.allclose(blend, left) and not np.allclose(blend, forward)


def test_a_file_without_a_vote_is_read_with_the_mean_it_was_written_with(tmp_path):
    X = np.random.default_rng(3).uniform(0, 1, (30, 10))
    m = fit_mpl(X, X[:, :2], s=3, seed=4, vote="mean")
    assert MPLModel.load(m.save(tmp_path / "a.npz")).vote == "mean"
    kind, arrays, meta = load_model(tmp_path / "a.npz")
    del meta["vote"]
    save_model(tmp_path / "old.npz", kind, arrays, meta)
    assert MPLModel.load(tmp_path / "old.npz").vote == "mean"
    assert MPLModel.load(fit_mpl(X, X[:, :2], s=3, seed=4).save(tmp_path / "b.npz")).vote == "majority"
    with pytest.raises(ValueError, match="vote must be one of"):
        fit_mpl(X, X[:, :2], vote="median")


def test_model_file_round_trip_and_errors(tmp_path):
    X = np.random.default_rng(3).uniform(0, 1, (30, 10))
    m = fit_mpl(X, X[:, :2], s=3, seed=4, tolerance=0.25)
    path = m.save(tmp_path / "mpl.npz", topics=["camera"])
    m2 = MPLModel.load(path, expect_inputs=10)
    np.testing.assert_array_equal(m2.features, m.features)
    assert m2.tolerance == 0.25 and m2.meta["topics"] == ["camera"]
    np.testing.assert_array_equal(m2.predict(X[:5] + 0.01), m.predict(X[:5] + 0.01))
    with pytest.raises(ModelFileError, match=r"mpl\.npz: wrong input count"):
        MPLModel.load(path, expect_inputs=144)
    bad = save_model(
        tmp_path / "bad.npz",
        "mpl",
        dict(features=m.features, values=m.values[:, :2], outputs=m.outputs),
        {"n_inputs": 10},
    )
    with pytest.raises(ModelFileError, match=r"bad\.npz: wrong shape of array 'values'"):
        MPLModel.load(bad)


def test_bad_arguments():
    with pytest.raises(ValueError, match=r"s must be an integer in \[1, 3\]"):
        fit_mpl(np.zeros((4, 3)), np.zeros((4, 2)), s=5)
    m = fit_mpl(np.zeros((4, 3)), np.zeros((4, 2)), s=2)
    with pytest.raises(ValueError, match=r"shape \(T, 3\)"):
        m.predict(np.zeros((2, 4)))


def test_the_voters_are_the_rules_nearest_the_input_and_the_vote_is_predicts():
    """vote_with_voters: the vote predict gives, the smallest rule distance, and how many
    rules are at it (computed in predict's chunks, never the whole (T, R, s) array)."""
    rng = np.random.default_rng(3)
    X = rng.uniform(0, 1, (60, 8))
    m = fit_mpl(X, (X[:, :2] > 0.5).astype(float), s=3, seed=1)
    Q = rng.uniform(0, 1, (25, 8))
    vote, dist, count = m.vote_with_voters(Q)
    d = m.distances(Q)
    np.testing.assert_array_equal(vote, m.predict(Q))
    np.testing.assert_array_equal(dist, d.min(axis=1))
    np.testing.assert_array_equal(count, (d == d.min(axis=1, keepdims=True)).sum(axis=1))
    v0, d0, c0 = m.vote_with_voters(X[:5])  # each training image matches its own rule
    assert (d0 == 0).all() and (c0 >= 1).all()
