"""The dataset's image and command line up in time: in a real bag (camera frames,
proximity readings and teacher commands at the control rate, written with the recorder's
BagWriter and read back), the command of step t is a known function of the image of step
t, and load_demonstration pairs every image row with exactly that command; a bag whose
commands come one step late is detected, and so is either one-step shift of the pairs."""

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from khepera_common import ros_msgs as rm
from khepera_common.camera_features import CameraPipeline
from lbd_recorder.bag_writer import BagWriter, BagWriterOptions, khepera_msg_dirs
from lbd_training.dataset import OUT_SCALE, load_demonstration

S = 1_000_000_000
PERIOD = S // 10
STEPS = 14


def frame(i):
    """Step i's image: a uniform grey whose level encodes i (80 x 60, the sim camera's)."""
    return np.full((60, 80, 3), 30 + 15 * i, dtype=np.uint8)


def command_of(img):
    """The teacher's command as a function of the image it answered: (k, -2k), k from the grey."""
    k = (int(img[0, 0, 0]) - 30) // 15 + 1
    return float(k), float(-2 * k)


def bag(path, command_delay_ns):
    """Frame i 10 ms before reading i, command_of(frame i) command_delay_ns after reading i."""
    with BagWriter(BagWriterOptions(path, msg_dirs=tuple(khepera_msg_dirs()))) as b:
        b.add_topic("/khepera/camera/image_raw", "sensor_msgs/msg/Image")
        b.add_topic("/khepera/proximity", "khepera_msgs/msg/Proximity")
        b.add_topic("/khepera/teacher_cmd", "khepera_msgs/msg/WheelSpeeds")
        for i in range(STEPS):
            t = S + i * PERIOD
            b.write(
                "/khepera/camera/image_raw",
                t - 10_000_000,
                serialize_message(rm.image_msg((t - 10_000_000) / S, "cam", frame(i))),
            )
            b.write("/khepera/proximity", t, serialize_message(rm.proximity_msg(t / S, "b", [100] * 8, [0.1] * 8)))
            left, right = command_of(frame(i))
            b.write(
                "/khepera/teacher_cmd",
                t + command_delay_ns,
                serialize_message(rm.wheel_speeds_msg((t + command_delay_ns) / S, "b", left, right)),
            )
    return path


def reference():
    """Per step: the pipeline's features of its frame (a fresh pipeline over the frames in
    order, whatever its filter does) and the command that answers it."""
    pipe = CameraPipeline()
    feats = np.array([pipe(frame(i))[0] for i in range(STEPS)])
    return feats, np.array([command_of(frame(i)) for i in range(STEPS)])


def misaligned(X, Y, feats, cmds) -> int:
    """Rows whose command is not the one that answers the image the row holds (the image
    found by its features, which differ from step to step)."""
    bad = 0
    for x, y in zip(X, Y):
        i = int(np.argmin(np.abs(feats - x).max(axis=1)))
        assert np.abs(feats[i] - x).max() < 1e-12, "a row holds no step's image"
        bad += not np.array_equal(y * OUT_SCALE, cmds[i])
    return bad


def test_each_image_is_paired_with_the_command_that_answered_it(tmp_path):
    feats, cmds = reference()
    assert len({tuple(f) for f in feats}) == STEPS  # every step's features differ
    (ep,) = load_demonstration(bag(tmp_path / "b", 30_000_000), inputs="image").episodes
    assert len(ep.X) == STEPS
    np.testing.assert_array_equal(ep.X, feats)  # image t in row t ...
    np.testing.assert_array_equal(ep.Y * OUT_SCALE, cmds)  # ... with command t
    assert misaligned(ep.X, ep.Y, feats, cmds) == 0
    # a one-step shift either way is caught by the same check
    assert misaligned(ep.X[1:], ep.Y[:-1], feats, cmds) == STEPS - 1
    assert misaligned(ep.X[:-1], ep.Y[1:], feats, cmds) == STEPS - 1


@pytest.mark.parametrize("delay_ms", [5, 95])
def test_any_delay_within_the_step_pairs_the_same(tmp_path, delay_ms):
    feats, cmds = reference()
    (ep,) = load_demonstration(bag(tmp_path / "b", delay_ms * 1_000_000), inputs="image").episodes
    assert misaligned(ep.X, ep.Y, feats, cmds) == 0


def test_commands_one_step_late_are_detected(tmp_path):
    """Commands that arrive after the next reading answer the previous image as far as
    the bag can tell: the check must see every row but the first as misaligned."""
    feats, cmds = reference()
    (ep,) = load_demonstration(bag(tmp_path / "b", PERIOD + 30_000_000), inputs="image").episodes
    assert misaligned(ep.X, ep.Y, feats, cmds) >= STEPS - 2
