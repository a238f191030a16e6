"""The anticipation package's pure parts: controllers and the anticipation module read from
model files (and the bad files they refuse), and the step joiner of the correction node."""

import numpy as np
import pytest

from anticipation.models import GoForwardController, load_controller
from anticipation.predictor import load_anticipation, prediction_stamp, save_anticipation
from anticipation.sync import Step, StepJoiner
from khepera_learning.esn import ESNModel, Reservoir
from khepera_learning.ffnn import FFNN
from khepera_learning.model_io import ModelFileError, save_ffnn, save_model

RAW = np.array([100, 150, 900, 300, 100, 100, 120, 100], dtype=float)


def ffnn_controller_file(path, hidden=2, seed=0, **meta):
    net = FFNN(8, hidden, 2)
    genome = net.init_genome(seed)
    save_ffnn(path, net, genome, in_scale=1 / 1023, out_scale=20.0, integer_outputs=True, **meta)
    return net, genome


def test_ffnn_controller_from_a_model_file(tmp_path):
    net, genome = ffnn_controller_file(tmp_path / "c.npz", hidden=4)
    ctl = load_controller(tmp_path / "c.npz")
    state, cmd = ctl.step(ctl.initial_state(), RAW)
    expected = np.clip(np.rint(20 * net.forward(genome, RAW / 1023)), -20, 20)
    assert cmd == tuple(expected) and all(float(c).is_integer() for c in cmd)
    assert state is None and ctl.kind == "ffnn"


def test_scaling_comes_from_the_file(tmp_path):
    net = FFNN(8, 0, 2)
    genome = net.init_genome(1)
    save_ffnn(
        tmp_path / "c.npz", net, genome, in_scale=[2 / 1023] * 8, in_offset=-1.0, out_scale=15.0, integer_outputs=False
    )
    _, cmd = load_controller(tmp_path / "c.npz", speed_limit=12.0).step(None, RAW)
    expected = np.clip(15 * net.forward(genome, RAW * 2 / 1023 - 1), -12, 12)
    assert cmd == pytest.approx(tuple(expected), abs=1e-12)


def test_esn_controller_keeps_its_state(tmp_path):
    res = Reservoir.random(20, density=0.2, spectral_radius=0.9, n_inputs=8, seed=4)
    w_out = np.random.default_rng(5).uniform(-1, 1, (2, 21))
    model = ESNModel(res, w_out, "tanh")
    model.save(tmp_path / "e.npz", in_scale=1 / 1023, out_scale=20.0, integer_outputs=False)
    ctl = load_controller(tmp_path / "e.npz")
    x = ctl.initial_state()
    U = np.array([RAW, RAW[::-1], RAW]) / 1023
    expected = 20 * model.run(U)
    for k in range(3):
        x, cmd = ctl.step(x, U[k] * 1023)
        assert cmd == pytest.approx(tuple(np.clip(expected[k], -20, 20)), abs=1e-9)


def test_go_forward_is_constant():
    ctl = GoForwardController(10, 9.5)
    assert ctl.step(None, RAW) == (None, (10.0, 9.5))


@pytest.mark.parametrize(
    "make,match",
    [
        (lambda p: None, "no such model file"),
        (lambda p: p.write_bytes(b""), "empty"),
        (lambda p: (ffnn_controller_file(p), p.write_bytes(p.read_bytes()[:200])), "truncated or corrupt"),
        (
            lambda p: save_model(p, "ffnn", {"genome": np.zeros(7)}, {"n_inputs": 8, "hidden": [2], "n_outputs": 2}),
            "wrong shape of array 'genome'",
        ),
        (lambda p: save_ffnn(p, FFNN(6, 2, 2), np.zeros(FFNN(6, 2, 2).n_weights)), "wrong input count"),
        (lambda p: save_ffnn(p, FFNN(8, 2, 3), np.zeros(FFNN(8, 2, 3).n_weights)), "wrong output count"),
        (lambda p: save_ffnn(p, FFNN(8, 0, 2), np.zeros(18), in_scale=[1, 2]), "'in_scale'"),
        (
            lambda p: save_model(
                p,
                "mpl",
                {"features": np.zeros((1, 1), int), "values": np.zeros((1, 1)), "outputs": np.zeros((1, 2))},
                {"n_inputs": 8, "s": 1, "tolerance": 1},
            ),
            "expected 'ffnn' or 'esn'",
        ),
    ],
)
def test_bad_controller_files_name_the_file(tmp_path, make, match):
    path = tmp_path / "bad.npz"
    make(path)
    with pytest.raises(ModelFileError, match=match) as info:
        load_controller(path)
    assert str(info.value).startswith(str(path))


def anticipation_file(path, period=0.1, slope=0.0151, hidden=0):
    net = FFNN(2, hidden, 1)
    # y = tanh(a (r - l) / 20): heading change ~ slope * (r - l) for out_scale 1.
    genome = np.array([-slope * 20, slope * 20, 0.0]) if hidden == 0 else net.init_genome(0)
    save_anticipation(path, net, genome, out_scale=1.0, control_period_s=period)
    return net, genome


def test_anticipation_model_predicts_the_heading_change(tmp_path):
    anticipation_file(tmp_path / "am.npz")
    am = load_anticipation(tmp_path / "am.npz", control_period_s=0.1)
    assert am.predict(10, 10) == 0.0
    assert am.predict(10, 11) == pytest.approx(np.tanh(0.0151), rel=1e-12)
    assert am.predict(11, 10) == pytest.approx(-np.tanh(0.0151), rel=1e-12)
    many = am.predict_many([[10, 11], [0, 20], [-5, 3]])
    assert many == pytest.approx([am.predict(10, 11), am.predict(0, 20), am.predict(-5, 3)], rel=1e-12)


def test_bad_anticipation_files(tmp_path):
    anticipation_file(tmp_path / "am.npz", period=0.25)
    with pytest.raises(ModelFileError, match="0.25 s control step"):
        load_anticipation(tmp_path / "am.npz", control_period_s=0.1)
    ffnn_controller_file(tmp_path / "ctl.npz")
    with pytest.raises(ModelFileError, match="wrong input count"):
        load_anticipation(tmp_path / "ctl.npz")
    save_ffnn(tmp_path / "two.npz", FFNN(2, 0, 2), np.zeros(6), out_scale=1.0)
    with pytest.raises(ModelFileError, match="wrong output count"):
        load_anticipation(tmp_path / "two.npz")
    save_ffnn(tmp_path / "noscale.npz", FFNN(2, 0, 1), np.zeros(3))
    with pytest.raises(ModelFileError, match="out_scale"):
        load_anticipation(tmp_path / "noscale.npz")


def test_prediction_stamp():
    assert prediction_stamp(1_000, "executed", 100) == 1_000
    assert prediction_stamp(1_000, "desired", 100) == 1_100
    with pytest.raises(ValueError, match="prediction input"):
        prediction_stamp(0, "planned", 1)


MS = 1_000_000


def test_joiner_releases_a_step_when_its_three_inputs_are_in():
    j = StepJoiner("stamp")
    assert j.add("observed", 100 * MS, 0.01) == []
    assert j.add("desired", 100 * MS, (10, 10)) == []
    # a stamp off by a few nanoseconds (float seconds upstream) is the same step
    assert j.add("predicted", 100 * MS + 3, 0.0) == [Step(100 * MS, (10, 10), 0.01, 0.0)]
    assert j.pending == 0
    # inputs of the next step in any order
    assert j.add("predicted", 200 * MS, 0.002) == []
    assert j.add("observed", 200 * MS, 0.001) == []
    [s] = j.add("desired", 200 * MS, (3, 4))
    assert s.complete and s.desired == (3, 4) and s.observed == 0.001


def test_joiner_releases_incomplete_steps_on_a_newer_command_or_timeout():
    j = StepJoiner("stamp")
    assert j.add("desired", 100 * MS, (1, 1), now_s=5.0) == []  # first step: nothing else comes
    [s] = j.add("desired", 200 * MS, (2, 2), now_s=5.1)
    assert s == Step(100 * MS, (1, 1), None, None) and not s.complete
    assert j.due(5.11, timeout_s=0.05) == []
    [s] = j.due(5.2, timeout_s=0.05)
    assert s.stamp_ns == 200 * MS
    # late inputs of released steps are dropped, not kept
    assert j.add("observed", 200 * MS, 0.3) == [] and j.add("predicted", 100 * MS, 0.3) == []
    assert j.dropped == 2 and j.pending == 0


def test_joiner_latest_mode_uses_each_input_once():
    j = StepJoiner("latest")
    assert j.add("observed", 7, 0.1) == [] and j.add("observed", 9, 0.2) == [] and j.add("predicted", 3, 0.05) == []
    assert j.add("desired", 100, (5, 5)) == [Step(100, (5, 5), 0.2, 0.05)]
    assert j.add("desired", 200, (6, 5)) == [Step(200, (6, 5), None, None)]
    with pytest.raises(ValueError):
        StepJoiner("nearest")
