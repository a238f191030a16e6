"""The ESN readout's ridge chosen by blocked cross-validation on the demonstrations alone
(khepera_learning.esn.select_ridge): the trainer uses the chosen value and writes it, with
its validation curve, into the model file and the report; and the selection picks a ridge
above 0 where ridge 0 overfits."""

import json
import subprocess

import numpy as np
import pytest

from khepera_learning.esn import RIDGE_GRID, ESNModel, Reservoir, select_ridge
from khepera_learning.model_io import load_model
from lbd_training.dataset import load_demonstrations, sequences
from lbd_training.scripted_teacher import demonstration_bag


def run(cmd, *args):
    return subprocess.run(
        ["ros2", "run", "lbd_training", cmd, *map(str, args)], capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos")
    return [demonstration_bag(root / f"demo{k}", 120, seed=10 + k) for k in range(3)]


def test_the_ridge_chosen_by_validation_is_the_one_the_trainer_uses(tmp_path, demos):
    out = tmp_path / "m"
    done = run(
        "train",
        "--train",
        demos[0],
        demos[1],
        "--test",
        demos[2],
        "--model",
        "esn",
        "--n",
        60,
        "--repetitions",
        2,
        "--out-dir",
        out,
    )
    assert done.returncode == 0, done.stderr
    _, arrays, meta = load_model(out / "esn.npz")
    model, _ = ESNModel.load(out / "esn.npz")
    # the selection run here on the same training data and the file's own reservoir
    Xs, Ys = sequences(load_demonstrations([demos[0], demos[1]], "ir"))
    sel = select_ridge(model.reservoir, Xs, Ys, warmup=meta["warmup_steps"])
    assert meta["ridge_selection"] == "blocked-cv" and meta["ridge_grid"] == list(RIDGE_GRID)
    assert meta["ridge"] == sel.ridge
    np.testing.assert_allclose(meta["ridge_val_mse"], sel.val_mse, rtol=1e-9)
    # and the file's readout is the fit at that ridge (not at 0, nor at another grid value)
    want = ESNModel.fit(model.reservoir, Xs, Ys, ridge=sel.ridge, warmup=meta["warmup_steps"]).w_out
    np.testing.assert_allclose(arrays["w_out"], want, rtol=0, atol=1e-10)
    others = [r for r in RIDGE_GRID if r != sel.ridge]
    for r in (others[0], others[-1]):
        other = ESNModel.fit(model.reservoir, Xs, Ys, ridge=r, warmup=meta["warmup_steps"]).w_out
        assert np.abs(arrays["w_out"] - other).max() > 1e-6
    # the report names each repetition's ridge, the JSON keeps every curve
    assert "ESN (train) ridge, chosen per repetition by 5-fold blocked cross-validation" in done.stdout
    report = json.loads((out / "report.json").read_text())
    runs = report["esn/train"]
    assert len(runs) == 2 and all(len(r["ridge_val_mse"]) == len(RIDGE_GRID) for r in runs)
    assert meta["ridge"] in [r["ridge"] for r in runs]


def test_an_explicit_ridge_is_used_as_given_and_a_bad_one_is_one_line(tmp_path, demos):
    done = run(
        "train",
        "--train",
        demos[0],
        "--model",
        "esn",
        "--ridge",
        "0.25",
        "--repetitions",
        1,
        "--out",
        tmp_path / "e.npz",
    )
    assert done.returncode == 0, done.stderr
    meta = load_model(tmp_path / "e.npz")[2]
    assert meta["ridge"] == 0.25 and "ridge_grid" not in meta
    bad = run("train", "--train", demos[0], "--model", "esn", "--ridge", "-1", "--out", tmp_path / "f.npz")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "--ridge: must be auto or a number >= 0, got '-1'" in bad.stderr.splitlines()[-1]
    assert not (tmp_path / "f.npz").exists()


def test_the_selection_picks_a_ridge_above_zero_where_ridge_zero_overfits():
    """100 reservoir units (101 weights) on 150 noisy samples: ridge 0 interpolates the
    training folds and predicts the held-out block badly; a selection that scored the
    training rows instead would pick 0."""
    rng = np.random.default_rng(5)
    res = Reservoir.random(100, 0.05, 0.8, n_inputs=8, seed=6)

    def data(n):
        U = rng.uniform(0.0, 1.0, (n, 8))
        Y = np.clip(0.4 * np.tanh(2 * (U[:, :2] - U[:, 2:4])) + rng.normal(0, 0.15, (n, 2)), -0.95, 0.95)
        return U, Y

    U, Y = data(150)
    sel = select_ridge(res, U, Y)
    assert sel.ridge > 0
    assert sel.val_mse[0] > 2 * min(sel.val_mse)  # ridge 0 is far off the best
    # the choice generalises: fresh data from the same process is predicted better
    Ut, Yt = data(2000)
    mse = {r: float(np.mean((ESNModel.fit(res, U, Y, ridge=r).run(Ut) - Yt) ** 2)) for r in (0.0, sel.ridge)}
    assert mse[sel.ridge] < 0.5 * mse[0.0]


def test_the_folds_are_contiguous_time_blocks():
    from khepera_learning.esn import blocked_folds

    blocks = blocked_folds(23, 5)
    assert np.array_equal(np.concatenate(blocks), np.arange(23))
    assert all(np.all(np.diff(b) == 1) for b in blocks) and [len(b) for b in blocks] == [5, 5, 5, 4, 4]
    with pytest.raises(ValueError, match="folds"):
        blocked_folds(3, 5)


def test_the_mpl_tolerance_chosen_by_validation_is_the_one_the_trainer_uses(tmp_path, demos):
    from khepera_learning.mpl import MPLModel
    from lbd_training.model_fitting import MPL_TOLERANCE_GRID, select_mpl_tolerance

    done = run("train", "--train", demos[0], demos[1], "--model", "mpl", "--repetitions", 2, "--out-dir", tmp_path)
    assert done.returncode == 0, done.stderr
    m = MPLModel.load(tmp_path / "mpl.npz")
    X, Y = (np.concatenate(a) for a in sequences(load_demonstrations([demos[0], demos[1]], "ir")))
    tol, curve = select_mpl_tolerance(X, Y, 4, m.meta["train_seed"])
    assert m.tolerance == tol == m.meta["tolerance"] and m.meta["tolerance_grid"] == list(MPL_TOLERANCE_GRID)
    np.testing.assert_allclose(m.meta["tolerance_val_mse"], curve, rtol=1e-12)
    assert "MPL (train) tolerance, chosen per repetition" in done.stdout


def test_the_tolerance_selection_finds_the_bin_width_that_tells_the_commands_apart():
    """Two commands whose inputs differ by 0.03 everywhere: bins of 0.05 or more put both in
    one bin (every rule matches every input), only 0.02 separates them."""
    from lbd_training.model_fitting import select_mpl_tolerance

    rng = np.random.default_rng(2)
    which = rng.random(200) < 0.5
    X = np.where(which[:, None], 0.41, 0.44) + np.zeros((200, 12))
    Y = np.where(which[:, None], [0.2, 0.4], [0.6, 0.6])
    tol, curve = select_mpl_tolerance(X, Y, 4, seed=3)
    assert tol == 0.02 and curve[0] < 1e-12 < min(curve[1:])


def test_mpl_s_auto_is_chosen_with_the_tolerance_on_key_accuracy_and_used_by_the_trainer(tmp_path, demos):
    from khepera_learning.mpl import MPLModel
    from lbd_training.model_fitting import MPL_S_GRID, MPL_TOLERANCE_GRID, select_mpl_s

    done = run(
        "train",
        "--train",
        demos[0],
        demos[1],
        "--model",
        "mpl",
        "--s",
        "auto",
        "--repetitions",
        2,
        "--out-dir",
        tmp_path,
    )
    assert done.returncode == 0, done.stderr
    m = MPLModel.load(tmp_path / "mpl.npz")
    X, Y = (np.concatenate(a) for a in sequences(load_demonstrations([demos[0], demos[1]], "ir")))
    s, tol, curve = select_mpl_s(X, Y, m.meta["train_seed"])
    assert (m.s, m.tolerance) == (s, tol) == (m.meta["s"], m.meta["tolerance"])
    assert m.meta["s_grid"] == [g for g in MPL_S_GRID if g <= 8] and m.meta["s_tolerance_grid"] == list(
        MPL_TOLERANCE_GRID
    )
    np.testing.assert_allclose(m.meta["s_val_key_accuracy"], curve, rtol=1e-12)
    assert np.max(curve) == curve[m.meta["s_grid"].index(s)][list(MPL_TOLERANCE_GRID).index(tol)]
    assert "MPL (train) s and tolerance, chosen together per repetition" in done.stdout
    bad = run("train", "--train", demos[0], "--model", "mpl", "--s", "0", "--out-dir", tmp_path / "b")
    assert bad.returncode == 2 and "--s: must be auto or an integer >= 1, got '0'" in bad.stderr


def test_the_s_selection_finds_rules_long_enough_to_see_past_a_constant_background():
    """24 inputs, 20 of them a background that never changes (as the simulator's walls) and
    4 that tell the commands apart: a rule of 1 input is mostly background, matches every
    image and votes the commoner command (70 %); rules of 16 inputs nearly all include a
    telling one."""
    from lbd_training.model_fitting import select_mpl_s

    rng = np.random.default_rng(5)
    which = rng.random(300) < 0.3
    X = np.hstack([np.full((300, 20), 0.55), np.where(which[:, None], 0.8, 0.2) + np.zeros((300, 4))])
    Y = np.where(which[:, None], [0.4, 0.2], [0.2, 0.4])
    s, tol, curve = select_mpl_s(X, Y, seed=1, tol_grid=(0.1,))
    assert s >= 8 and curve[-1][0] > 0.95 and curve[0][0] < 0.8
