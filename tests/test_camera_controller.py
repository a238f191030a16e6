"""A controller trained on the camera (chapter 4 task 2) runs in `ros2 run anticipation
controller`: the model file's meta says its inputs, the node subscribes to the camera,
runs the trainer's pre-processing and answers each proximity reading with the command
the model gives on the features of that step's frame, exactly as offline on the same
frames. Plus the pure frame/reading join and the loader's checks."""

import numpy as np
import pytest
from khepera_msgs.msg import Proximity, WheelSpeeds
from sensor_msgs.msg import Image

from anticipation.camera_inputs import CameraInputs
from anticipation.models import load_controller
from khepera_common.camera_features import CameraPipeline
from khepera_common.ros_msgs import COMMAND_QOS
from khepera_learning.esn import ESNModel, Reservoir
from khepera_learning.ffnn import FFNN
from khepera_learning.model_io import ModelFileError, save_ffnn
from ros_harness import SENSOR_QOS, NodeProcess, Probe


MS = 1_000_000  # stamps in ns: a 0.1 s step is 100 ms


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
    assert cam.reading(100 * MS, "r0") == [] and cam.waiting  # its frame is not in yet
    got = cam.frame(100 * MS, imgs[0])  # the frame of step 100 completes it
    assert [t for t, _ in got] == ["r0"] and np.array_equal(got[0][1], want[0])
    cam.frame(200 * MS, imgs[1])  # the frame first this time
    got = cam.reading(200 * MS, "r1")
    assert [t for t, _ in got] == ["r1"] and np.array_equal(got[0][1], want[1])


def test_a_late_frame_releases_the_reading_with_the_newest_earlier_one():
    imgs = frames(2)
    want = pipeline_features(imgs, "image")
    cam = CameraInputs("image")
    assert cam.release() == []  # nothing waiting
    assert cam.reading(50 * MS, "r") == [] and cam.release() == [("r", None)]  # no frame at all yet: None
    cam.frame(100 * MS, imgs[0])
    assert cam.reading(200 * MS, "a") == []
    assert [(t, f.tolist()) for t, f in cam.release()] == [("a", want[0].tolist())]  # timed out
    assert cam.reading(300 * MS, "b") == []
    got = cam.reading(400 * MS, "c")  # the next reading releases the older one
    assert [t for t, _ in got] == ["b"] and cam.waiting
    got = cam.frame(400 * MS, imgs[1])
    assert [t for t, _ in got] == ["c"] and np.array_equal(got[0][1], want[1])


def test_unknown_camera_inputs_are_refused():
    with pytest.raises(ValueError, match="camera inputs must be one of"):
        CameraInputs("ir")


def camera_model(path, inputs="image", n_inputs=144, seed=4):
    res = Reservoir.random(30, 0.1, 0.9, n_inputs=n_inputs, seed=seed)
    w_out = np.random.default_rng(seed).uniform(-0.3, 0.3, size=(2, res.n + 1))
    w_out[:, -1] = [0.3, 0.2]  # a bias: the robot moves, so the frames change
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
    save_ffnn(tmp_path / "ir.npz", FFNN(8, 0, 2), np.zeros(18))  # chapter 3 files: no "inputs"
    assert load_controller(tmp_path / "ir.npz").inputs == "ir"


def test_the_controller_node_drives_a_camera_model_as_offline(tmp_path):
    """The probe plays the robot in closed loop (the core simulator renders each step's
    frame; the step's proximity and image go out with the step's stamp, in either order)."""
    from khepera_common.model import CameraModel
    from khepera_common.ros_msgs import proximity_msg, image_msg
    from khepera_sim.camera import render_camera
    from khepera_sim.simulator import Simulator
    from khepera_common.world import load_world

    model = camera_model(tmp_path / "cam.npz")
    ctl = NodeProcess(
        "anticipation", "controller", params={"model_path": str(tmp_path / "cam.npz"), "camera_wait_s": 1.0}
    ).start()
    world = load_world("arena")
    sim, cam = Simulator(world, seed=3, speed_limit_units=20), CameraModel(width=80, height=60)
    frames_sent, got = [], []
    try:
        ctl.wait_for_log("camera/image_raw (image)", timeout=90)
        with Probe("camera_controller") as probe:
            prox_pub = probe.publisher(Proximity, "/khepera/proximity", SENSOR_QOS)
            img_pub = probe.publisher(Image, "/khepera/camera/image_raw", SENSOR_QOS)
            cmd = probe.subscribe(WheelSpeeds, "/khepera/wheel_cmd", COMMAND_QOS)
            for pub in (prox_pub, img_pub):
                probe.wait_for_subscribers(pub, timeout=90)
            probe.wait_for_publishers(cmd, timeout=90)
            # Handshake: a reading before any frame is answered with a stop and leaves the
            # model untouched; repeated until one comes back (the command link is up).
            k = 0
            while not probe.messages(cmd):
                assert k < 20, "the controller never answered a reading"
                prox_pub.publish(proximity_msg(-1.0 + 0.01 * k, "khepera/base_link", [0] * 8, [0.1] * 8))
                k += 1
                try:
                    probe.wait_until(lambda: probe.messages(cmd), timeout=3, what="a stop")
                except AssertionError:
                    pass
            assert all((m.left, m.right) == (0.0, 0.0) for m in probe.messages(cmd))
            probe.clear(cmd)
            for step in range(12):
                t = 0.1 * (step + 1)
                s = sim.robots[0]
                img = render_camera(s.pose, world.segments, sim.scene_circles(), cam, sim.model)
                frames_sent.append(img)
                msgs = [
                    proximity_msg(t, "khepera/base_link", s.proximity, [0.1] * 8),
                    image_msg(t, "khepera/camera", img),
                ]
                for m in msgs if step % 2 == 0 else msgs[::-1]:  # the frame first or last
                    (prox_pub if isinstance(m, Proximity) else img_pub).publish(m)
                probe.wait_until(
                    lambda: len(probe.messages(cmd)) > step, timeout=30, what=f"the command of step {step}"
                )
                c = probe.messages(cmd)[step]
                assert abs(c.header.stamp.sec + 1e-9 * c.header.stamp.nanosec - t) < 1e-6
                got.append((c.left, c.right))
                sim.set_command(0, c.left, c.right)
                sim.step()
    finally:
        ctl.stop()
    feats = pipeline_features(frames_sent, "image")
    x, want = model.initial_state(), []
    for f in feats:
        x, y = model.step(x, f)
        want.append(tuple(np.clip(np.rint(20.0 * y), -20, 20)))
    assert got == want
    assert len(set(got)) > 1  # the frames (and commands) changed
