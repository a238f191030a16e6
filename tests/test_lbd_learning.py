"""Demonstration datasets, the camera pre-processing, the trainer and the evaluator:
alignment at the control rate, episodes, the Table 4.3 report, model files the controller
loads, and clear errors on empty, truncated and wrong-topic bags and wrong model files."""

import json
import subprocess

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from khepera_common import ros_msgs as rm
from khepera_learning.model_io import load_model, save_model
from khepera_common import camera_features as cf
from lbd_recorder.bag_writer import BagWriter, BagWriterOptions, khepera_msg_dirs
from lbd_training.dataset import load_demonstration
from lbd_training.scripted_teacher import demonstration_bag

S = 1_000_000_000


def mark(bag, t, event, n):
    bag.write("/lbd/episode", t, serialize_message(String(data=json.dumps({"event": event, "episode": n}))))


def handmade_bag(path, marks=()):
    """Readings every 0.1 s from t = 1 s; commands received 30 ms after each reading."""
    with BagWriter(BagWriterOptions(path, msg_dirs=tuple(khepera_msg_dirs()))) as bag:
        bag.add_topic("/khepera/proximity", "khepera_msgs/msg/Proximity")
        bag.add_topic("/khepera/teacher_cmd", "khepera_msgs/msg/WheelSpeeds")
        bag.add_topic("/lbd/episode", "std_msgs/msg/String")
        for t, ev, n in marks:
            mark(bag, t, ev, n)
        for i in range(10):
            t = S + i * S // 10
            bag.write("/khepera/proximity", t, serialize_message(rm.proximity_msg(0, "b", [i * 100] * 8, [0.0] * 8)))
            cmd = (0, 0) if i in (0, 1, 9) else (i, -i)
            bag.write("/khepera/teacher_cmd", t + 30_000_000, serialize_message(rm.wheel_speeds_msg(0, "b", *cmd)))
    return path


def test_alignment_pairs_each_reading_with_the_command_that_followed_it(tmp_path):
    d = load_demonstration(handmade_bag(tmp_path / "b"))
    (ep,) = d.episodes
    # reading i is answered by command i (received 30 ms later, before reading i+1);
    # leading zeros (readings 0, 1) and the trailing zero (9) are trimmed
    assert np.allclose(ep.X[:, 0] * 1023, [200, 300, 400, 500, 600, 700, 800])
    assert np.allclose(ep.Y * 20, [[i, -i] for i in range(2, 9)])
    assert d.command_topic == "/khepera/teacher_cmd"


def test_episode_marks_cut_and_discard(tmp_path):
    marks = [
        (S + 150_000_000, "start", 1),
        (S + 450_000_000, "stop", 1),
        (S + 460_000_000, "start", 2),
        (S + 650_000_000, "discard", 2),
        (S + 660_000_000, "start", 3),
    ]
    d = load_demonstration(handmade_bag(tmp_path / "b", marks))
    assert [e.number for e in d.episodes] == [1, 3]
    assert np.allclose(d.episodes[0].Y[:, 0] * 20, [2, 3, 4])
    assert np.allclose(d.episodes[1].Y[:, 0] * 20, [7, 8])  # episode 3 runs to the end of the bag


def test_camera_pipeline_ball_x_and_144_inputs():
    img = np.full((240, 320, 3), 200, dtype=np.uint8)
    pipe = cf.CameraPipeline()
    feats, x = pipe(img)
    assert feats.shape == (144,) and x == cf.UNSEEN_X  # no ball: extreme left
    img[100:140, 250:290] = (220, 10, 10)  # a red blob on the right
    for _ in range(10):
        feats, x = pipe(img)
    assert 0.5 < x < 0.9
    # two reds either side of hue 0 average to red, not cyan
    hsb = np.zeros((1, 2, 3))
    hsb[0, :, 0], hsb[0, :, 1], hsb[0, :, 2] = [0.98, 0.02], 1.0, 1.0
    h = cf.pool_hsb(hsb, 1, 1)[0, 0, 0]
    assert min(h, 1 - h) < 1e-9


def run(cmd, *args):
    return subprocess.run(
        ["ros2", "run", "lbd_training", cmd, *map(str, args)], capture_output=True, text=True, timeout=300
    )


def one_line(done, label, *words):
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr
    line = [ln for ln in done.stderr.splitlines() if ln.startswith(f"{label}:")][-1]
    for w in words:
        assert w in line, line
    return line


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos")
    return [demonstration_bag(root / f"demo{k}", 150, seed=k) for k in range(3)]


def test_train_and_evaluate_from_the_command_line(tmp_path, demos):
    out = tmp_path / "models"
    done = run(
        "train",
        "--train",
        demos[0],
        demos[1],
        "--test",
        demos[2],
        "--model",
        "esn,nn,mpl",
        "--iterations",
        20,
        "--repetitions",
        3,
        "--out-dir",
        out,
    )
    assert done.returncode == 0, done.stderr
    assert "| controller | training average error | test average error |" in done.stdout
    assert "| ESN |" in done.stdout and "| NN |" in done.stdout and "| MPL |" in done.stdout
    assert load_model(out / "mpl.npz")[0] == "mpl"
    kind, arrays, meta = load_model(out / "esn.npz", expect_inputs=8)
    assert kind == "esn" and arrays["w_out"].shape == (2, 21) and arrays["w"].shape == (20, 20)
    assert meta["density"] == 0.1 and meta["spectral_radius"] == 0.9 and meta["out_scale"] == 20.0
    assert abs(meta["in_scale"] - 1 / 1023) < 1e-15 and meta["topics"][0] == "/khepera/proximity"
    report = json.loads((out / "report.json").read_text())
    assert len(report["esn/train"]) == 3
    # the controller node's loader takes it (8 IR inputs, 2 outputs)
    from anticipation.models import load_controller

    ctl = load_controller(out / "esn.npz")
    state, cmd = ctl.step(ctl.initial_state(), [100] * 8)
    assert all(float(c).is_integer() and -20 <= c <= 20 for c in cmd)
    # same seed -> same numbers
    again = run(
        "train",
        "--train",
        demos[0],
        demos[1],
        "--test",
        demos[2],
        "--model",
        "esn",
        "--repetitions",
        3,
        "--out",
        tmp_path / "again.npz",
    )
    assert again.returncode == 0, again.stderr
    assert np.array_equal(load_model(tmp_path / "again.npz")[1]["w_out"], arrays["w_out"])
    ev = run(
        "evaluate",
        "--model",
        out / "esn.npz",
        "--bags",
        demos[2],
        "--closed-loop",
        "--runs",
        3,
        "--steps",
        200,
        "--json",
        tmp_path / "ev.json",
    )
    assert ev.returncode == 0, ev.stderr
    res = json.loads((tmp_path / "ev.json").read_text())
    assert res["offline"]["bags"][str(demos[2])]["samples"] > 0
    assert len(res["closed_loop"]["trained"]["coverage_cells"]) == 3


def test_empty_truncated_and_wrong_topic_bags_are_named(tmp_path, demos):
    empty = tmp_path / "empty"
    with BagWriter(BagWriterOptions(empty, msg_dirs=tuple(khepera_msg_dirs()))) as bag:
        bag.add_topic("/khepera/proximity", "khepera_msgs/msg/Proximity")
    one_line(run("train", "--train", empty), "train", str(empty), "empty")
    wrong = tmp_path / "wrong"
    with BagWriter(BagWriterOptions(wrong, msg_dirs=tuple(khepera_msg_dirs()))) as bag:
        bag.add_topic("/other/proximity", "khepera_msgs/msg/Proximity")
        bag.write("/other/proximity", 1, serialize_message(rm.proximity_msg(0, "b", [0] * 8, [0.0] * 8)))
    one_line(run("train", "--train", wrong), "train", str(wrong), "/khepera/proximity", "/other/proximity")
    one_line(run("train", "--train", demos[0], "--robot", "other", "--model", "esn"), "train", "/other/proximity")
    cut = tmp_path / "cut"
    demonstration_bag(cut, 300, seed=5)
    mcap = next(cut.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    (cut / "metadata.yaml").unlink()
    one_line(run("train", "--train", cut), "train", str(cut), "recover")
    one_line(run("evaluate", "--model", tmp_path / "none.npz", "--bags", cut), "evaluate", "none.npz")
    one_line(run("train", "--train", tmp_path / "missing"), "train", "missing", "no such file")


def test_wrong_model_files_are_named(tmp_path, demos):
    bad = tmp_path / "bad_shape.npz"
    save_model(bad, "esn", {"w_in": np.zeros((20, 8)), "w": np.zeros((20, 19)), "w_out": np.zeros((2, 21))}, {})
    one_line(run("evaluate", "--model", bad, "--bags", demos[0]), "evaluate", str(bad), "'w'", "(20, 19)")
    image = tmp_path / "image.npz"
    save_model(image, "esn", {"w_in": np.zeros((5, 144)), "w": np.zeros((5, 5)), "w_out": np.zeros((2, 6))}, {})
    one_line(run("evaluate", "--model", image, "--closed-loop"), "evaluate", "144 inputs", "expected 8")
    text = tmp_path / "text.npz"
    text.write_text("not a model")
    one_line(run("evaluate", "--model", text, "--closed-loop"), "evaluate", str(text), "not an npz")


def test_corrections_keep_exactly_the_overridden_steps(tmp_path, demos):
    """Interactive correction: the learned controller drives, the teacher's overrides are
    recorded between marks, and the dataset keeps exactly those steps."""
    from lbd_training.scripted_teacher import correction_bag

    model = tmp_path / "m.npz"
    assert run("train", "--train", demos[0], "--model", "esn", "--repetitions", 1, "--out", model).returncode == 0
    bag, n_over, _ = correction_bag(model, tmp_path / "corr", 200, seed=3)
    assert n_over > 0
    d = load_demonstration(bag)
    assert d.n_samples == n_over
    assert d.command_topic == "/khepera/teacher_cmd"
