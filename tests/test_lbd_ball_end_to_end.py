"""Chapter 4 task 2 end to end, through the real nodes as separate processes: the scripted
find-and-reach teacher watches the sim's camera and proximity over DDS and presses its keys
in `teleop_keyboard` on a real pseudo-terminal; the teleop drives `ros2 run khepera_sim sim`;
`ros2 run lbd_recorder record` writes the bag (camera, proximity, teacher commands, episode
marks from the teleop's s/e keys); `ros2 run lbd_training train --inputs image` fits an ESN
on it; `ros2 run anticipation controller` with that model file then drives a fresh sim from
a start the teacher never showed (the ball behind the robot instead of on its right, from
another place) until the robot reaches the ball (ball_task.reached, the evaluation's
criterion), read from the sim's ground truth and ball topics."""

import json
import math
import os
import signal
import subprocess

import numpy as np
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Image

from khepera_common.camera_features import CameraPipeline
from khepera_common.ros_msgs import STATE_QOS, image_to_array, quaternion_yaw
from khepera_msgs.msg import Proximity, WheelSpeeds
from khepera_common.world import load_world
from lbd_recorder.bag_reader import read_topic
from lbd_training.ball_task import reached
from lbd_training.evaluate import ball_starts
from lbd_training.scripted_teacher import KEY_BYTES, TEACHER_SCALE_INDEX, PtyTeacher, ball_key
from ros_harness import COMMAND_QOS, SENSOR_QOS, NodeProcess, Probe
from test_teleop import PtyTeleop

ARENA = load_world("arena")
BALL = (ARENA.ball.x, ARENA.ball.y)
DEMO_START = ball_starts(BALL, 1, 0, distance=(0.20, 0.20), bearing_deg=270.0)[0]  # ball on its right
TEST_START = ball_starts(BALL, 1, 8, distance=(0.20, 0.20), bearing_deg=180.0)[0]  # ball behind it
MAX_DEMO_STEPS = 250  # 25 s: the teacher needs about 10 s from a ball on its right
STOPS_TO_END = 5  # the demonstration ends once the teacher has held stop this long
DRIVE_STEPS = 300  # 30 s for the learned controller (the teacher takes about 8 s)


def sim_params(start, seed):
    return {
        "world": "arena",
        "camera_width": 80,
        "camera_height": 60,
        "seed": seed,
        "start_poses": [float(v) for v in start],
    }


def stamp(m):
    return (m.header.stamp.sec, m.header.stamp.nanosec)


def teach(probe, tele, prox, imgs):
    """Press the teacher's key for every step whose frame and reading are both in, in step
    order, through one camera pipeline (the learner's), until it has held stop for
    STOPS_TO_END steps; returns the keys."""
    teacher, pipe, keys, done = PtyTeacher(tele.fd), CameraPipeline(), [], set()

    def step():
        readings = {stamp(m): m.raw for m in probe.messages(prox)}
        for m in probe.messages(imgs):
            s = stamp(m)
            if s in done or s not in readings:
                continue
            done.add(s)
            key = ball_key(pipe(image_to_array(m))[1], readings[s])
            teacher.press(KEY_BYTES[key])
            keys.append(key)
        return keys[-STOPS_TO_END:] == ["stop"] * STOPS_TO_END or len(keys) >= MAX_DEMO_STEPS

    probe.wait_until(step, timeout=MAX_DEMO_STEPS * 0.1 + 30, what="the teacher's demonstration")
    return keys


def record_demonstration(bag):
    topics = ["/khepera/proximity", "/khepera/camera/image_raw", "/khepera/teacher_cmd", "/khepera/ground_truth"]
    with (
        NodeProcess("khepera_sim", "sim", params=sim_params(DEMO_START, 3)),
        NodeProcess("lbd_recorder", "record", params={"output": str(bag), "topics": topics}) as rec,
        Probe("ball_e2e_teach") as probe,
    ):
        prox = probe.subscribe(Proximity, "/khepera/proximity", qos=SENSOR_QOS)
        imgs = probe.subscribe(Image, "/khepera/camera/image_raw", qos=SENSOR_QOS)
        teacher_cmd = probe.subscribe(WheelSpeeds, "/khepera/teacher_cmd", qos=COMMAND_QOS)
        probe.wait_for_publishers(imgs)
        rec.wait_for_log("recording /khepera/camera/image_raw")
        tele = PtyTeleop({})
        try:
            probe.wait_for_publishers(teacher_cmd)
            rec.wait_for_log("recording /khepera/teacher_cmd")
            probe.wait_until(lambda: "Khepera teleop" in tele.text(), what="the teleop's help")
            tele.send(b"+" * TEACHER_SCALE_INDEX)  # the teacher's speed scale
            tele.send(b"s")
            probe.wait_until(lambda: "episode start: episode 1 started" in tele.text(), what="the start mark")
            probe.clear(prox)
            probe.clear(imgs)
            keys = teach(probe, tele, prox, imgs)
            tele.send(b"e")
            probe.wait_until(lambda: "episode stop: episode 1 stopped" in tele.text(), what="the stop mark")
            tele.send(b"q")
            assert tele.wait() == 0
        finally:
            try:
                os.kill(tele.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        assert rec.stop() == 0
    return keys


def drive(model):
    """The controller node drives a fresh sim from TEST_START; (reached, steps, poses)."""
    with NodeProcess("khepera_sim", "sim", params=sim_params(TEST_START, 4)), Probe("ball_e2e_drive") as probe:
        truth = probe.subscribe(Odometry, "/khepera/ground_truth", qos=STATE_QOS)
        ball = probe.subscribe(PointStamped, "/sim/ball", qos=STATE_QOS)
        probe.wait_for_publishers(truth)
        with NodeProcess("anticipation", "controller", params={"model_path": str(model)}) as ctl:
            ctl.wait_for_log("controller")
            probe.clear(truth)

            def pose_and_ball():
                t, b = probe.messages(truth), probe.messages(ball)
                if not t or not b:
                    return None, None
                p = t[-1].pose.pose
                return ((p.position.x, p.position.y, quaternion_yaw(p.orientation)), (b[-1].point.x, b[-1].point.y))

            def done():
                pose, xy = pose_and_ball()
                return len(probe.messages(truth)) >= DRIVE_STEPS or (
                    pose is not None and reached(pose, xy, ARENA.ball.radius)
                )

            probe.wait_until(done, timeout=DRIVE_STEPS * 0.1 + 30, what="the controller's run")
            pose, xy = pose_and_ball()
            return reached(pose, xy, ARENA.ball.radius), len(probe.messages(truth)), pose


def test_teach_the_ball_by_keys_record_train_and_the_controller_reaches_it(tmp_path):
    assert math.dist(DEMO_START[:2], TEST_START[:2]) > 0.1  # a start it was not shown
    bag = tmp_path / "demo"
    keys = record_demonstration(bag)
    # the teacher searched to the left, turned to the ball, went to it and stopped there
    assert keys[-STOPS_TO_END:] == ["stop"] * STOPS_TO_END, keys
    assert {"left", "up", "stop"} <= set(keys), keys
    marks = [json.loads(m.data)["event"] for _, m in read_topic(bag, "/lbd/episode")]
    assert marks == ["start", "stop"]
    assert len(read_topic(bag, "/khepera/camera/image_raw")) >= len(keys) - 5

    model = tmp_path / "esn.npz"
    done = subprocess.run(
        [
            "ros2",
            "run",
            "lbd_training",
            "train",
            "--train",
            str(bag),
            "--inputs",
            "image",
            "--model",
            "esn",
            "--n",
            "100",
            "--density",
            "0.05",
            "--damping",
            "0.8",
            "--repetitions",
            "1",
            "--out",
            str(model),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert done.returncode == 0, done.stderr
    assert "| ESN |" in done.stdout

    ok, steps, pose = drive(model)
    print(
        f"ball e2e: demonstration {len(keys)} steps ({ {k: keys.count(k) for k in set(keys)} }); "
        f"controller {'reached' if ok else 'did not reach'} the ball after {steps} steps, at {np.round(pose, 3)}"
    )
    assert ok, (steps, pose)
