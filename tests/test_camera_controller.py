"""A controller trained on the camera (chapter 4 task 2) runs in `ros2 run anticipation
controller`: the model file's meta says its inputs, the node subscribes to the camera,
runs the trainer's pre-processing and answers each proximity reading with the command
the model gives on the features of that step's frame, exactly as offline on the same
frames. Plus the pure frame/reading join and the loader's checks."""
import numpy as np
import pytest
from khepera_msgs.msg import Proximity, WheelSpeeds
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from anticipation.camera_inputs import CameraInputs
from anticipation.models import load_controller
from khepera_common.camera_features import CameraPipeline
from khepera_common.ros_msgs import COMMAND_QOS, image_to_array
from khepera_learning.esn import ESNModel, Reservoir
from khepera_learning.ffnn import FFNN
from khepera_learning.model_io import ModelFileError, save_ffnn
from ros_harness import SENSOR_QOS, NodeProcess, Probe


MS = 1_000_000      # stamps in ns: a 0.1 s step is 100 ms


def frames(n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, size=(24, 32, 3), dtype=np.uint8) for _ in range(n)]


def pipeline_features(imgs, inputs):
    pipe = CameraPipeline()
    out = []
    for img in imgs:
        f144, bx = pipe(img)
        out.append(f144 if inputs == "image" else np.array([bx]))
    return out


@pytest.mark.parametrize("inputs", ["image", "ball_x"])
def test_a_reading_gets_the_frame_of_its_own_step(inputs):
    imgs = frames(3)
    want = pipeline_features(imgs, inputs)
    cam = CameraInputs(inputs)
    assert cam.reading(100 * MS, "r0") == [] and cam.waiting             # its frame is not in yet
    got = cam.frame(100 * MS, imgs[0])                                   # the frame of step 100 completes it
    assert [t for t, _ in got] == ["r0"] and np.array_equal(got[0][1], want[0])
    cam.frame(200 * MS, imgs[1])                                         # the frame first this time
    got = cam.reading(200 * MS, "r1")
    assert [t for t, _ in got] == ["r1"] and np.array_equal(got[0][1], want[1])


def test_a_late_frame_releases_the_reading_with_the_newest_earlier_one():
    imgs = frames(2)
    want = pipeline_features(imgs, "image")
    cam = CameraInputs("image")
    assert cam.release() == []                                     # nothing waiting
    assert cam.reading(50 * MS, "r") == [] and cam.release() == [("r", None)]   # no frame at all yet: None
    cam.frame(100 * MS, imgs[0])
    assert cam.reading(200 * MS, "a") == []
    assert [(t, f.tolist()) for t, f in cam.release()] == [("a", want[0].tolist())]   # timed out
    assert cam.reading(300 * MS, "b") == []
    got = cam.reading(400 * MS, "c")                                    # the next reading releases the older one
    assert [t for t, _ in got] == ["b"] and cam.waiting
    got = cam.frame(400 * MS, imgs[1])
    assert [t for t, _ in got] == ["c"] and np.array_equal(got[0][1], want[1])


def test_unknown_camera_inputs_are_refused():
    with pytest.raises(ValueError, match="camera inputs must be one of"):
        CameraInputs("ir")


def camera_model(path, inputs="image", n_inputs=144, seed=4):
    res = Reservoir.random(30, 0.1, 0.9, n_inputs=n_inputs, seed=seed)
    w_out = np.random.default_rng(seed).uniform(-0.3, 0.3, size=(2, res.n + 1))
    w_out[:, -1] = [0.3, 0.2]                   # a bias: the robot moves, so the frames change
    model = ESNModel(res, w_out)
    model.save(path, inputs=inputs, in_scale=1.0, in_offset=0.0, out_scale=20.0, integer_outputs=True)
    return model


def test_the_loader_takes_the_inputs_from_the_file(tmp_path):
    camera_model(tmp_path / "img.npz")
    ctl = load_controller(tmp_path / "img.npz")
    assert ctl.inputs == "image" and ctl.model.n_inputs == 144
    camera_model(tmp_path / "bx.npz", "ball_x", 1)
    assert load_controller(tmp_path / "bx.npz").inputs == "ball_x"
    camera_model(tmp_path / "wrong.npz", "image", 8)
    with pytest.raises(ModelFileError, match=r"wrong.npz: wrong input count.*takes 8 inputs, expected 144"):
        load_controller(tmp_path / "wrong.npz")
    save_ffnn(tmp_path / "odd.npz", FFNN(8, 0, 2), np.zeros(18), inputs="sonar")
    with pytest.raises(ModelFileError, match=r"odd.npz: meta key 'inputs' must be one of"):
        load_controller(tmp_path / "odd.npz")
    save_ffnn(tmp_path / "ir.npz", FFNN(8, 0, 2), np.zeros(18))       # chapter 3 files: no "inputs"
    assert load_controller(tmp_path / "ir.npz").inputs == "ir"


def test_the_controller_node_drives_a_camera_model_as_offline(tmp_path):
    model = camera_model(tmp_path / "cam.npz")
    sim = NodeProcess("khepera_sim", "sim", params={
        "world": "arena", "start_paused": True, "camera_width": 80, "camera_height": 60,
        "top_view_rate_hz": 0.0, "command_timeout_s": 30.0}).start()
    ctl = NodeProcess("anticipation", "controller", params={"model_path": str(tmp_path / "cam.npz")})
    try:
        # The controller starts after the sim's start-up step has gone out: it sees only the
        # steps below, each of which the probe sees too.
        sim.wait_for_log("simulating 1 robot")
        ctl.start()
        ctl.wait_for_log("camera/image_raw (image)")
        with Probe("camera_controller") as probe:
            img = probe.subscribe(Image, "/khepera/camera/image_raw", SENSOR_QOS)
            prox = probe.subscribe(Proximity, "/khepera/proximity", SENSOR_QOS)
            cmd = probe.subscribe(WheelSpeeds, "/khepera/wheel_cmd", COMMAND_QOS)
            for sub in (img, prox, cmd):
                probe.wait_for_publishers(sub)
            probe.wait_until(lambda: probe.node.count_subscribers("/khepera/camera/image_raw") >= 2,
                             what="the controller's camera subscription")
            for k in range(12):
                n = len(probe.messages(cmd))
                assert probe.call(Trigger, "/sim/step").success
                probe.wait_until(lambda: len(probe.messages(cmd)) > n, what=f"the command of step {k + 1}")
            frames_, cmds = probe.messages(img), probe.messages(cmd)
    finally:
        ctl.stop()
        sim.stop()
    key = lambda m: (m.header.stamp.sec, m.header.stamp.nanosec)     # noqa: E731
    answered = [key(m) for m in cmds]
    assert len(answered) >= 12 and len(set(answered)) == len(answered)   # one command per step
    # The sim's start-up step may have gone out before the controller was there: compare on
    # the steps it answered (each with that step's stamp).
    frames_ = [m for m in frames_ if key(m) in set(answered)]
    assert [key(m) for m in frames_] == answered
    feats = pipeline_features([image_to_array(m) for m in frames_], "image")
    x, want = model.initial_state(), []
    for f in feats:
        x, y = model.step(x, f)
        want.append(tuple(np.clip(np.rint(20.0 * y), -20, 20)))
    got = [(m.left, m.right) for m in cmds]
    assert got == want
    assert len(set(got)) > 1                                        # the frames (and commands) changed
