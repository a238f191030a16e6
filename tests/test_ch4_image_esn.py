"""Chapter 4's image ESN (§4.5, Table 4.2) as ch4_table44 fits it: demonstrations that end at
the teacher's stop at the ball, the W_in input scaling chosen with the ridge by blocked
cross-validation on the demonstrations alone, and that choice the one the model file holds;
ch4_models rebuilds the demonstrations the way ch4_table44 records them."""

import numpy as np
import pytest

from khepera_experiments.ch4_table44 import DEMOS, demonstration, parse
from khepera_learning.esn import WARMUP_STEPS, Reservoir, select_ridge
from khepera_learning.model_io import read_npz
from lbd_training.dataset import load_demonstrations, sequences
from lbd_training.scripted_teacher import ball_demonstration_bag
from lbd_training.model_fitting import DEFAULTS, INPUT_SCALING_GRID, fit

# Scene 6 (set 1's 7th demonstration at --seed 0): the teacher stops at the ball by its IR
# reading and the noise starts it again; 400 steps recorded 242 zero commands between moves.
STOPPING_SCENE = 6


def commands(bag):
    (demo,) = load_demonstrations([bag], "image")
    return np.concatenate([e.Y for e in demo.episodes]) * 20


def test_a_demonstration_ends_at_the_teachers_first_stop(tmp_path):
    full = commands(ball_demonstration_bag(tmp_path / "full", 400, seed=STOPPING_SCENE))
    ended = commands(ball_demonstration_bag(tmp_path / "ended", 400, seed=STOPPING_SCENE, end_at_stop=True))
    stops = np.all(full == 0, axis=1)
    assert stops.sum() > 100  # the dwell the option removes
    assert not np.all(ended == 0, axis=1).any()  # the trailing stop is dropped by the dataset
    first_stop = int(np.argmax(stops))
    np.testing.assert_array_equal(ended, full[:first_stop])


def test_ch4_table44_records_demonstrations_ended_at_the_stop(tmp_path):
    args = parse(["--demo-steps", "400"])
    assert args.demos == DEMOS == 20
    bag = demonstration(tmp_path / "d", args, STOPPING_SCENE)
    assert not np.all(commands(bag) == 0, axis=1).any()


@pytest.fixture(scope="module")
def image_demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("image_demos")
    args = parse([])
    return sequences(load_demonstrations([demonstration(root / f"d{k}", args, k) for k in range(4)], "image"))


@pytest.mark.parametrize("kind", ["esn", "resn"])
def test_the_input_scaling_chosen_by_validation_is_the_one_the_model_holds(tmp_path, image_demos, kind):
    settings = dict(DEFAULTS["image"][kind], washout=0, ridge="auto")
    assert settings["input_scaling"] == "auto"
    f = fit(kind, *image_demos, 7, settings)
    st = f.settings
    # the selection redone here: each scaling of the same draw, its best blocked-CV ridge
    base = Reservoir.random(100, st["density"], 0.8, n_inputs=144, seed=7)
    curve, sels = [], []
    for c in INPUT_SCALING_GRID:
        r = Reservoir(base.w_in * c, base.w, base.density, base.spectral_radius, base.seed)
        sels.append(select_ridge(r, *image_demos, warmup=WARMUP_STEPS))
        curve.append(min(sels[-1].val_mse))
    best = int(np.argmin(curve))
    assert st["input_scaling_selection"] == "blocked-cv" and st["input_scaling_grid"] == list(INPUT_SCALING_GRID)
    np.testing.assert_allclose(st["input_scaling_val_mse"], curve, rtol=1e-9)
    assert st["input_scaling"] == INPUT_SCALING_GRID[best] and st["ridge"] == sels[best].ridge
    np.testing.assert_array_equal(f.model.reservoir.w_in, base.w_in * INPUT_SCALING_GRID[best])
    np.testing.assert_array_equal(f.model.reservoir.w, base.w)
    a = read_npz(f.save(tmp_path / "m.npz", "image", {}))
    np.testing.assert_array_equal(a["w_in"], base.w_in * INPUT_SCALING_GRID[best])


def test_unit_scaling_saturates_the_reservoir_on_the_camera_inputs(image_demos):
    """Why the scaling is a choice at all: Table 4.2's U[-1, 1] on 144 inputs near 0.33
    drives most reservoir states to |x| > 0.95; the grid's smaller values do not."""
    from khepera_learning.esn import run_states, warm_state

    X = np.concatenate(image_demos[0])
    base = Reservoir.random(100, 0.05, 0.8, n_inputs=144, seed=7)
    sat = []
    for c in (1.0, 0.1):
        r = Reservoir(base.w_in * c, base.w)
        sat.append(float(np.mean(np.abs(run_states(r, X, warm_state(r, X[0]))) > 0.95)))
    assert sat[0] > 0.3 and sat[1] < 0.02, sat


def test_ball_x_and_ir_esns_keep_table_4_2s_input_weights():
    for inputs in ("ir", "ball_x"):
        for kind in ("esn", "resn"):
            assert DEFAULTS[inputs][kind].get("input_scaling", 1.0) == 1.0
