"""The ESN key readout (trainer readout "key", a variant beside the thesis' regression
readout): one output per teacher key, the largest driven; its ridge chosen by held-out key
accuracy; its model file read by the controller and the evaluator as it was fitted, and the
regression files unchanged."""

from pathlib import Path

import numpy as np
import pytest

from anticipation.models import load_controller
from khepera_learning.esn import ESNModel, Reservoir, select_key_ridge
from khepera_learning.model_io import ModelFileError, read_npz, save_model
from lbd_training.evaluate import model_stepper
from lbd_training.model_fitting import commands_of, fit, key_accuracy, teacher_keys

KEYS = np.array([[4, 8], [12, 12], [8, 4]])  # left, forward, right, as the ch4 teacher's
REPO = Path(__file__).resolve().parents[1]
SETTINGS = dict(n=20, density=0.1, damping=0.9, ridge="auto", input_scaling=1.0, washout=0, warmup=10)


def episodes(seed, n=6, T=80):
    """A bearing b = sin(random walk) and the key of its third: left below -1/3, forward
    between, right above. The left wheel's command (4, 12, 8) is not monotonic in b."""
    rng = np.random.default_rng(seed)
    Xs, Ys = [], []
    for _ in range(n):
        b = np.sin(np.cumsum(rng.normal(0, 0.15, T)) + rng.uniform(-np.pi, np.pi))
        k = np.digitize(b, [-1 / 3, 1 / 3])
        # 8 inputs, as an IR controller's: the bearing, its square and 6 of small noise
        Xs.append(np.concatenate([np.stack([b, b**2], axis=1), 0.05 * rng.uniform(0, 1, (T, 6))], axis=1))
        Ys.append(KEYS[k] / 20.0)
    return Xs, Ys


def stacked(f, Xs):
    return np.concatenate([commands_of(f.predict(x)) for x in Xs])


def is_a_key(C):
    return np.any(np.all(C[:, None] == KEYS[None], axis=2), axis=1)


def test_teacher_keys_are_the_distinct_commands_most_frequent_first():
    Ys = [np.array([[4, 8], [12, 12], [4, 8]]) / 20, np.array([[8, 4], [4, 8]]) / 20]
    keys, labels = teacher_keys(Ys)
    np.testing.assert_array_equal(commands_of(keys), [[4, 8], [8, 4], [12, 12]])  # 3, then the 1-1 tie by value
    np.testing.assert_array_equal(labels[0], [0, 2, 0])
    np.testing.assert_array_equal(labels[1], [1, 0])


def test_key_readout_chooses_a_key_where_the_rounded_regression_gives_a_command_no_key_has():
    train, test = episodes(1), episodes(2)
    reg = fit("esn", *train, seed=3, settings=dict(SETTINGS, readout="regression"))
    key = fit("esn", *train, seed=3, settings=dict(SETTINGS, readout="key"))
    T, R, K = (np.concatenate([commands_of(y) for y in test[1]]), stacked(reg, test[0]), stacked(key, test[0]))
    between = ~is_a_key(R)  # the regression's blends, e.g. (5, 8)
    assert between.mean() > 0.3
    assert is_a_key(K).all()  # the key readout only ever answers a key
    assert np.all(K[between] == T[between], axis=1).mean() > 0.9
    assert key_accuracy(key.predict, *test) > 0.95 > 0.6 > key_accuracy(reg.predict, *test)
    assert key.settings["readout"] == "key" and sorted(key.settings["key_commands"]) == sorted(KEYS.tolist())


def test_the_ridge_is_the_one_held_out_key_accuracy_chose():
    train = episodes(1)
    f = fit("esn", *train, seed=3, settings=dict(SETTINGS, readout="key"))
    acc = f.settings["ridge_val_key_accuracy"]
    assert f.settings["ridge_selection"] == "blocked-cv-key-accuracy"
    assert f.settings["ridge"] == f.settings["ridge_grid"][int(np.argmax(acc))]
    # the same selection, run by hand on the same reservoir and labels
    res = Reservoir.random(20, 0.1, 0.9, n_inputs=8, seed=3)
    keys, labels = teacher_keys(train[1])
    sel = select_key_ridge(res, train[0], labels, len(keys), warmup=10)
    assert sel.ridge == f.settings["ridge"] and list(sel.val_accuracy) == acc
    # and the fitted readout is that ridge's: refitting with it gives the same weights
    again = ESNModel.fit_keys(res, train[0], labels, keys, ridge=sel.ridge, warmup=10)
    np.testing.assert_allclose(again.w_out, f.model.w_out, atol=1e-10)


def test_input_scaling_auto_is_chosen_on_key_accuracy():
    f = fit("esn", *episodes(1), seed=3, settings=dict(SETTINGS, readout="key", input_scaling="auto"))
    curve = f.settings["input_scaling_val_key_accuracy"]
    assert f.settings["input_scaling_selection"] == "blocked-cv-key-accuracy"
    assert f.settings["input_scaling"] == f.settings["input_scaling_grid"][int(np.argmax(curve))]
    assert max(f.settings["ridge_val_key_accuracy"]) == max(curve)


def test_key_model_file_round_trips_to_the_controller_and_the_evaluator(tmp_path):
    train, test = episodes(1), episodes(2)
    f = fit("esn", *train, seed=3, settings=dict(SETTINGS, readout="key"))
    path = f.save(tmp_path / "key.npz", "ir", {})
    arrays = read_npz(path)
    assert arrays["keys"].shape == (3, 2)
    model, meta = ESNModel.load(path)
    assert meta["readout"] == "key" and meta["n_keys"] == 3 and model.n_outputs == 2
    X = test[0][0]
    np.testing.assert_array_equal(model.run(X), f.predict(X))
    # the evaluator's stepper (lbd_training evaluate) and the controller node's controller
    _, step = model_stepper("esn", model)
    state, ys = None, []
    for u in X:
        state, y = step(state, u)
        ys.append(y)
    np.testing.assert_allclose(np.array(ys), f.predict(X), atol=0)
    ctl = load_controller(path)
    state, cmds = ctl.initial_state(), []
    for u in X:
        # an IR controller scales raw readings by in_scale: give it raw = u / in_scale
        state, c = ctl.step(state, u / ctl.in_scale)
        cmds.append(c)
    np.testing.assert_array_equal(np.array(cmds), commands_of(f.predict(X)))
    assert is_a_key(np.array(cmds, dtype=int)).all()


def test_a_key_file_without_its_key_table_or_a_bad_one_is_refused(tmp_path):
    f = fit("esn", *episodes(1), seed=3, settings=dict(SETTINGS, readout="key"))
    a = {k: v for k, v in read_npz(f.save(tmp_path / "ok.npz", "ir", {})).items() if k != "meta_json"}
    meta = dict(readout="key", n_inputs=8)
    save_model(tmp_path / "nokeys.npz", "esn", {k: v for k, v in a.items() if k != "keys"}, meta)
    with pytest.raises(ModelFileError, match="keys"):
        ESNModel.load(tmp_path / "nokeys.npz")
    save_model(tmp_path / "short.npz", "esn", dict(a, keys=a["keys"][:2]), meta)
    with pytest.raises(ModelFileError, match="keys"):
        ESNModel.load(tmp_path / "short.npz")
    save_model(tmp_path / "stray.npz", "esn", a, dict(n_inputs=8))
    with pytest.raises(ModelFileError, match="keys"):
        ESNModel.load(tmp_path / "stray.npz")


def test_regression_files_load_unchanged(tmp_path):
    # a regression fit writes no key table and is read as a regression readout
    f = fit("esn", *episodes(1), seed=3, settings=dict(SETTINGS, readout="regression"))
    path = f.save(tmp_path / "reg.npz", "ir", {})
    assert "keys" not in read_npz(path)
    model, meta = ESNModel.load(path)
    assert model.keys is None and meta.get("readout", "regression") == "regression"
    np.testing.assert_array_equal(model.run(episodes(2)[0][0]), f.predict(episodes(2)[0][0]))
    # the shipped chapter-4 image ESN (written before the key readout) drives as before
    shipped = REPO / "ros2_ws/src/lbd_training/models/image_esn.npz"
    model, meta = ESNModel.load(shipped)
    assert model.keys is None and model.n_outputs == 2 == model.w_out.shape[0]
    assert load_controller(shipped).out.integer


def test_unknown_readout_is_refused():
    with pytest.raises(ValueError, match="readout"):
        fit("esn", *episodes(1), seed=3, settings=dict(SETTINGS, readout="vote"))


def test_lbd_recorder_train_writes_a_key_model_from_teacher_bags(tmp_path):
    from lbd_training.scripted_teacher import ball_demonstration_bag
    from lbd_training.train import main as train_main

    bags = [str(ball_demonstration_bag(tmp_path / f"d{k}", 150, seed=k, end_at_stop=True)) for k in range(2)]
    out = tmp_path / "key.npz"
    assert (
        train_main(
            [
                "--train",
                bags[0],
                "--test",
                bags[1],
                "--inputs",
                "image",
                "--model",
                "esn",
                "--readout",
                "key",
                "--repetitions",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    model, meta = ESNModel.load(out, expect_inputs=144)
    from lbd_training.dataset import load_demonstrations, sequences

    Xs, Ys = sequences(load_demonstrations([bags[0]], "image"))
    taught = {tuple(c) for y in Ys for c in commands_of(y)}
    assert meta["readout"] == "key" and {tuple(k) for k in meta["key_commands"]} == taught
    assert {tuple(c) for c in commands_of(model.keys)} == taught
    assert meta["ridge_selection"] == "blocked-cv-key-accuracy"


def test_ch4_table44_runs_named_rows_with_the_chosen_readout():
    from khepera_experiments.ch4_table44 import ROWS, parse

    args = parse(["--models", "image/esn", "--readout", "key"])
    assert args.rows == [("image", "esn")] and args.readout == "key"
    default = parse([])
    assert default.rows == list(ROWS) and default.readout == "regression"
    with pytest.raises(SystemExit):
        parse(["--models", "image/esx"])
