"""`train` and `evaluate` check their outputs and bounds before computing: an output that is
an input, an existing file without --overwrite, a folder that can't be made, an unknown
world, absurd step counts and NaN teacher commands each give one line and exit code 2,
and leave every file as it was. Real bags, real `ros2 run` subprocesses."""

import json
import subprocess

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from khepera_common import ros_msgs as rm
from lbd_recorder.bag_writer import BagWriter, BagWriterOptions, khepera_msg_dirs
from lbd_training.scripted_teacher import demonstration_bag

S = 1_000_000_000
QUICK = ("--model", "esn", "--repetitions", "1")


def run(cmd, *args, cwd=None):
    return subprocess.run(
        ["ros2", "run", "lbd_training", cmd, *map(str, args)], capture_output=True, text=True, timeout=300, cwd=cwd
    )


def one_line(done, label, *words):
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr + done.stdout
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith(f"{label}:")]
    assert len(lines) == 1, done.stderr
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return demonstration_bag(tmp_path_factory.mktemp("bags") / "demo", 120, seed=1)


@pytest.fixture(scope="module")
def model(tmp_path_factory, demo):
    path = tmp_path_factory.mktemp("models") / "esn.npz"
    done = run("train", "--train", demo, *QUICK, "--out", path)
    assert done.returncode == 0, done.stderr
    return path


def test_train_never_writes_over_its_input(tmp_path):
    demo = demonstration_bag(tmp_path / "demo", 120, seed=2)
    mcap = next(demo.glob("*.mcap"))
    before = {p.name: p.read_bytes() for p in demo.iterdir()}
    one_line(run("train", "--train", demo, *QUICK, "--out", mcap), "train", str(mcap), "input")
    one_line(run("train", "--train", demo, *QUICK, "--overwrite", "--out", mcap), "train", "input")
    one_line(run("train", "--train", demo, *QUICK, "--overwrite", "--report", demo / "metadata.yaml"), "train", "input")
    one_line(run("train", "--train", demo, *QUICK, "--out-dir", demo), "train", "input")
    assert {p.name: p.read_bytes() for p in demo.iterdir()} == before


def test_train_refuses_existing_outputs_unless_told(tmp_path, demo):
    model = tmp_path / "esn.npz"
    model.write_bytes(b"an older model")
    one_line(run("train", "--train", demo, *QUICK, "--out", model), "train", str(model), "exists", "--overwrite")
    assert model.read_bytes() == b"an older model"
    notes, notes_json = tmp_path / "notes.md", tmp_path / "notes.json"
    notes.write_text("my notes")
    one_line(
        run("train", "--train", demo, *QUICK, "--out", tmp_path / "new.npz", "--report", notes),
        "train",
        "notes.md",
        "exists",
    )
    notes.unlink()
    notes_json.write_text("{}")  # the report's .json beside it is an output too
    one_line(
        run("train", "--train", demo, *QUICK, "--out", tmp_path / "new.npz", "--report", notes),
        "train",
        "notes.json",
        "exists",
    )
    assert notes_json.read_text() == "{}" and not notes.exists() and not (tmp_path / "new.npz").exists()
    done = run("train", "--train", demo, *QUICK, "--out", model, "--overwrite")
    assert done.returncode == 0, done.stderr
    assert model.read_bytes()[:2] == b"PK"  # now an npz


def test_evaluate_checks_its_json_and_world_before_computing(tmp_path, demo, model):
    made = tmp_path / "new" / "folder" / "ev.json"
    done = run("evaluate", "--model", model, "--bags", demo, "--json", made)
    assert done.returncode == 0, done.stderr
    assert json.loads(made.read_text())["offline"]["bags"][str(demo)]["samples"] > 0
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    line = one_line(
        run("evaluate", "--model", model, "--closed-loop", "--json", blocker / "ev.json"), "evaluate", "not a folder"
    )
    assert "collision-free" not in line
    one_line(run("evaluate", "--model", model, "--bags", demo, "--json", made), "evaluate", "exists", "--overwrite")
    assert run("evaluate", "--model", model, "--bags", demo, "--json", made, "--overwrite").returncode == 0
    done = run("evaluate", "--model", model, "--closed-loop", "--world", "nosuch")
    one_line(done, "evaluate", "nosuch")
    assert "collision-free" not in done.stdout


@pytest.mark.parametrize("flag, value", [("--steps", 1_000_000_000), ("--runs", 10**9), ("--steps", 0)])
def test_evaluate_bounds_are_checked_up_front(model, flag, value):
    done = run("evaluate", "--model", model, "--closed-loop", flag, value)
    assert done.returncode == 2 and "Traceback" not in done.stderr and "MemoryError" not in done.stderr
    assert flag in done.stderr.splitlines()[-1]


def test_nan_teacher_commands_are_named(tmp_path):
    bag = tmp_path / "nan"
    with BagWriter(BagWriterOptions(bag, msg_dirs=tuple(khepera_msg_dirs()))) as w:
        w.add_topic("/khepera/proximity", "khepera_msgs/msg/Proximity")
        w.add_topic("/khepera/teacher_cmd", "khepera_msgs/msg/WheelSpeeds")
        for i in range(40):
            t = S + i * S // 10
            w.write("/khepera/proximity", t, serialize_message(rm.proximity_msg(0, "b", [i * 10] * 8, [0.0] * 8)))
            left = np.nan if i in (17, 30) else 5
            w.write("/khepera/teacher_cmd", t + 30_000_000, serialize_message(rm.wheel_speeds_msg(0, "b", left, 5)))
    line = one_line(
        run("train", "--train", bag, *QUICK, "--out", tmp_path / "m.npz"),
        "train",
        str(bag),
        "/khepera/teacher_cmd",
        "message 17",
        "2.730 s",
        "2 such",
    )
    assert "nan" in line
    assert not (tmp_path / "m.npz").exists()
