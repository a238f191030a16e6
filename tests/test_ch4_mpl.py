"""ch4_mpl: the thesis' MPL read on the find-and-reach demonstrations, and the s the
demonstrations choose. A tiny run's report holds what the same functions give on its bags:
a reader recomputes the thesis rule set's key accuracy and the selection, and a broken
split by ball visibility or a selection on the wrong set is caught."""

import json
import subprocess

import numpy as np

from khepera_experiments.ch4_mpl import read_rule_set
from khepera_learning import mpl
from lbd_training.dataset import load_demonstrations, sequences
from lbd_training.model_fitting import commands_of, seeds_from, select_mpl_s


def test_a_tiny_run_reports_what_its_bags_give(tmp_path):
    out = tmp_path / "mpl"
    r = subprocess.run(
        [
            "ros2",
            "run",
            "khepera_experiments",
            "ch4_mpl",
            "--out",
            str(out),
            "--demos",
            "2",
            "--demo-steps",
            "60",
            "--repetitions",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads((out / "report.json").read_text())
    report = (out / "report.md").read_text()
    assert report.startswith("Command: `ros2 run khepera_experiments ch4_mpl --out") and (out / "grid.png").exists()

    sets = []
    for s in (1, 2):
        bags = [out / "demos" / f"set{s}_demo{k}" for k in (1, 2)]
        Xs, Ys = sequences(load_demonstrations(bags, "image"))
        bx, _ = sequences(load_demonstrations(bags, "ball_x"))
        sets.append((np.concatenate(Xs), np.concatenate(Ys), np.concatenate(bx)[:, 0] != -1.0))
    (X1, Y1, _), (X2, Y2, seen2) = sets
    seeds = seeds_from(0, 2)
    for row, seed in zip(doc["thesis_mpl"], seeds):
        m = mpl.fit_mpl(X1, Y1, s=4, seed=seed, tolerance=row["tolerance"])
        hit = np.all(commands_of(m.predict(X2)) == commands_of(Y2), axis=1)
        assert row["accuracy"] == hit.mean() and row["rules"] == len(X1)
        if seen2.any() and (~seen2).any():
            assert row["accuracy_seen"] == hit[seen2].mean() and row["accuracy_unseen"] == hit[~seen2].mean()
        assert sum(row["confusion"].values()) == len(X2)
    for p, seed in zip(doc["grid"]["per_seed"], seeds):
        s, tol, cv = select_mpl_s(X1, Y1, seed)  # on set 1 only
        assert (p["s"], p["tolerance"]) == (s, tol) and np.allclose(p["cv_key_accuracy"], cv)


def test_reading_a_rule_set_splits_by_whether_the_ball_is_in_view():
    """Two commands told apart by the last input; the ball 'in view' on the second half."""
    X = np.vstack([np.full((10, 6), 0.2), np.full((10, 6), 0.2)])
    X[10:, 5] = 0.9
    Y = np.vstack([np.tile([4, 8], (10, 1)), np.tile([12, 12], (10, 1))]) / 20
    seen = np.r_[np.zeros(10, bool), np.ones(10, bool)]
    m = mpl.fit_mpl(X, Y, s=6, seed=0, tolerance=0.1)  # every rule holds the telling input
    r = read_rule_set(m, X, Y, seen)
    assert r["accuracy"] == r["accuracy_unseen"] == r["accuracy_seen"] == 1.0 and r["left_unseen"] == 1.0
    assert r["median_voters"] == 10 and r["confusion"] == {"4,8 -> 4,8": 10, "12,12 -> 12,12": 10}
    m1 = mpl.fit_mpl(X, Y, s=1, seed=0, tolerance=0.1)  # mostly background rules: all match
    r1 = read_rule_set(m1, X, Y, seen)
    assert r1["median_voters"] > 10


def test_a_bad_count_is_one_line_before_any_demonstration(tmp_path):
    r = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch4_mpl", "--out", str(tmp_path / "m"), "--repetitions", "0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and "--repetitions must be at least 1, got 0" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "m").exists()
