"""Model files: .npz, never pickled; every bad file -> ModelFileError naming the file and the problem."""

import json
import zipfile

import numpy as np
import pytest

from khepera_learning.esn import ESNModel, Reservoir
from khepera_learning.ffnn import FFNN
from khepera_learning.model_io import ModelFileError, load_ffnn, load_model, save_ffnn, save_model


@pytest.fixture
def ffnn_file(tmp_path):
    net = FFNN(8, 2, 2)
    g = net.init_genome(0)
    path = save_ffnn(tmp_path / "ctrl.npz", net, g, in_scale=1 / 1023, out_scale=20.0, integer_outputs=True)
    return path, net, g


def test_ffnn_round_trip(ffnn_file):
    path, net, g = ffnn_file
    net2, g2, meta = load_ffnn(path, expect_inputs=8)
    assert net2 == net and meta["out_scale"] == 20.0 and meta["integer_outputs"] is True
    np.testing.assert_array_equal(g2, g)
    kind, arrays, meta = load_model(path, expect_kind="ffnn")
    assert kind == "ffnn" and set(arrays) == {"genome"} and meta["hidden"] == [2]


def test_esn_round_trip(tmp_path):
    res = Reservoir.random(20, 0.1, 0.9, n_inputs=3, seed=4)
    model = ESNModel(res, np.random.default_rng(1).normal(size=(2, 21)))
    path = model.save(tmp_path / "esn.npz", topics=["proximity"], in_scale=0.5)
    m2, meta = ESNModel.load(path, expect_inputs=3)
    np.testing.assert_array_equal(m2.reservoir.w, res.w)
    np.testing.assert_array_equal(m2.w_out, model.w_out)
    assert meta["n"] == 20 and meta["density"] == 0.1 and meta["seed"] == 4 and meta["topics"] == ["proximity"]
    U = np.random.default_rng(2).uniform(-1, 1, (30, 3))
    np.testing.assert_array_equal(m2.run(U), model.run(U))
    # a reader without this package: plain numpy and json
    with np.load(path, allow_pickle=False) as z:
        doc = json.loads(str(z["meta_json"]))
        assert doc["kind"] == "esn" and z["w_out"].shape == (2, 21)


def test_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match=r"nope\.npz: no such model file"):
        load_model(tmp_path / "nope.npz")


def test_truncated_file(ffnn_file, tmp_path):
    path, _, _ = ffnn_file
    data = path.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match=r"cut\.npz: truncated or corrupt"):
        load_model(cut)


@pytest.mark.parametrize("content", [b"", b"hello, not a model\n", np.lib.format.MAGIC_PREFIX + b"junk"])
def test_not_an_npz(tmp_path, content):
    path = tmp_path / "junk.npz"
    path.write_bytes(content)
    with pytest.raises(ModelFileError, match=r"junk\.npz: not an npz model file"):
        load_model(path)


def test_pickle_containing_npz_is_refused(tmp_path):
    path = tmp_path / "evil.npz"
    np.savez(path, genome=np.zeros(24), meta_json=np.array([{"kind": "ffnn"}], dtype=object))
    with pytest.raises(ModelFileError, match=r"evil\.npz: array 'meta_json' holds a pickled object: refused"):
        load_model(path)


def test_npz_without_metadata(tmp_path):
    path = tmp_path / "bare.npz"
    np.savez(path, genome=np.zeros(24))
    with pytest.raises(ModelFileError, match=r"bare\.npz: missing array 'meta_json'"):
        load_model(path)


def test_missing_array(tmp_path):
    path = save_model(tmp_path / "m.npz", "esn", {"w_in": np.zeros((4, 8)), "w": np.zeros((4, 4))}, {"n": 4})
    with pytest.raises(ModelFileError, match=r"m\.npz: missing array 'w_out'"):
        load_model(path)


def test_wrong_shape(tmp_path):
    p = save_model(tmp_path / "f.npz", "ffnn", {"genome": np.zeros(20)}, dict(n_inputs=8, hidden=[2], n_outputs=2))
    with pytest.raises(ModelFileError, match=r"f\.npz: wrong shape of array 'genome': \(20,\), expected \(24,\)"):
        load_model(p)
    p = save_model(
        tmp_path / "e.npz",
        "esn",
        {"w_in": np.zeros((4, 8)), "w": np.zeros((4, 4)), "w_out": np.zeros((2, 4))},
        {"n": 4},
    )
    with pytest.raises(
        ModelFileError, match=r"e\.npz: wrong shape of array 'w_out': \(2, 4\), expected \(n_outputs, 5\)"
    ):
        load_model(p)
    p = save_model(
        tmp_path / "r.npz",
        "esn",
        {"w_in": np.zeros((4, 8)), "w": np.zeros((5, 5)), "w_out": np.zeros((2, 5))},
        {"n": 4},
    )
    with pytest.raises(ModelFileError, match=r"r\.npz: wrong shape of array 'w'"):
        load_model(p)


def test_wrong_input_count(ffnn_file):
    path, _, _ = ffnn_file
    with pytest.raises(
        ModelFileError, match=r"ctrl\.npz: wrong input count: the ffnn model takes 8 inputs, expected 144"
    ):
        load_model(path, expect_inputs=144)


def test_wrong_kind_and_unknown_kind(ffnn_file, tmp_path):
    path, _, _ = ffnn_file
    with pytest.raises(ModelFileError, match=r"ctrl\.npz: holds a 'ffnn' model, expected 'esn'"):
        load_model(path, expect_kind="esn")
    bad = tmp_path / "k.npz"
    doc = {"format": "khepera_learning.model", "format_version": 1, "kind": "svm", "meta": {}}
    np.savez(bad, meta_json=np.array(json.dumps(doc)))
    with pytest.raises(ModelFileError, match=r"k\.npz: unknown model kind 'svm'"):
        load_model(bad)


def test_save_refuses_object_arrays_and_writes_atomically(tmp_path):
    with pytest.raises(ValueError, match="numeric"):
        save_model(tmp_path / "x.npz", "ffnn", {"genome": np.array([None])}, {})
    assert not list(tmp_path.iterdir())
    p = save_model(tmp_path / "plain_name", "neat", {"nodes": np.zeros((3, 2))}, {"n_inputs": 8})
    assert p.name == "plain_name" and zipfile.is_zipfile(p)  # no ".npz" appended
    assert load_model(p, expect_inputs=8)[0] == "neat"
